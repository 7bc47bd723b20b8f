//! The process shell every solver executable shares: the `serve` arguments the coupler
//! passes, restoring from a checkpoint, storing checkpoints, and [`serve`](crate::serve::serve).

use crate::serve::{ServeOptions, serve};
use crate::{RunPrefix, TransportError, checkpoint_file};
use schemas::solver::CoupledSolver;
use std::path::PathBuf;
use std::time::Duration;

/// `serve --role R --prefix P --scene FILE --timeout S [--peer] [--two-way] [--checkpoint-dir D]
/// [--restore F]`: the coupler's role spec (peer, two-way) comes with the arguments, so that a
/// solver never derives it from the scene.
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// `fluid` or `particle`.
    #[arg(long)]
    pub role: String,
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    pub prefix: String,
    /// The effective scene (TOML) written by the coupler.
    #[arg(long)]
    pub scene: PathBuf,
    /// The other solver takes part (absent for a dry granular or a pure-fluid scene).
    #[arg(long)]
    pub peer: bool,
    /// The particles feed φ and f_pf back to the fluid.
    #[arg(long)]
    pub two_way: bool,
    /// Longest wait for any message, seconds (a guard: the coupler owns the step timeouts).
    #[arg(long, default_value_t = 600.0)]
    pub timeout: f64,
    /// Where `checkpoint` commands write `<role>-<step>.ckpt`.
    #[arg(long)]
    pub checkpoint_dir: Option<PathBuf>,
    /// A checkpoint to restore before joining the run.
    #[arg(long)]
    pub restore: Option<PathBuf>,
}

/// Reads the scene text given on the command line (the hash covers exactly these bytes).
pub fn scene_text(args: &ServeArgs) -> Result<String, TransportError> {
    std::fs::read_to_string(&args.scene)
        .map_err(|e| TransportError::Protocol { what: format!("reading the scene {}: {e}", args.scene.display()) })
}

/// Restores `solver` if asked to, then serves the run until `stop`. `scene_text` is the
/// effective scene as read.
pub fn run(args: &ServeArgs, solver: &mut dyn CoupledSolver, scene_text: &str) -> Result<(), TransportError> {
    if args.role != solver.role().name() {
        return Err(TransportError::Protocol {
            what: format!("--role {}: this executable serves the {} role", args.role, solver.role()),
        });
    }
    let scene_hash = schemas::scene_hash(scene_text);
    if let Some(path) = &args.restore {
        let bad = |what: String| TransportError::Protocol { what: format!("checkpoint {}: {what}", path.display()) };
        let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot be read: {e}")))?;
        let (envelope, state) = checkpoint_file::open(&bytes).map_err(bad)?;
        if let Some(e) = &envelope {
            if e.role != args.role {
                return Err(bad(format!("written by the {} solver, not the {} one", e.role, args.role)));
            }
            if e.scene_hash != scene_hash {
                // a family member restarts from another case's checkpoint: said, not refused
                eprintln!(
                    "note: checkpoint {} (step {}) was written by another scene (hash {:016x}, this one {scene_hash:016x})",
                    path.display(),
                    e.step,
                    e.scene_hash
                );
            }
        }
        // not a `Solver` error: the status stream that reports those does not exist yet
        solver.restore(state).map_err(|error| bad(format!("cannot be restored: {}", error.message)))?;
    }
    let opts = ServeOptions {
        prefix: RunPrefix::parse(&args.prefix)?,
        scene_hash,
        timeout: Duration::from_secs_f64(args.timeout),
        with_peer: args.peer,
    };
    let role = solver.role();
    let dir = args.checkpoint_dir.clone();
    let mut store = |step: u64, bytes: Vec<u8>| -> std::io::Result<()> {
        let dir = dir.as_ref().ok_or_else(|| std::io::Error::other("no --checkpoint-dir given"))?;
        std::fs::create_dir_all(dir)?;
        let envelope = checkpoint_file::Envelope { role: role.name().into(), step, scene_hash };
        std::fs::write(dir.join(checkpoint_name(role.name(), step)), checkpoint_file::seal(&envelope, &bytes))
    };
    serve(solver, &opts, &mut store)
}

/// File name of a role's checkpoint at `step`.
pub fn checkpoint_name(role: &str, step: u64) -> String {
    format!("{role}-{step:08}.ckpt")
}
