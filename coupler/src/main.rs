//! `coupler`: the user's entry point (DESIGN.md, "The user's commands").

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use coupler::handshake::{self, Launch};
use coupler::scene::{DEFAULT_SCENE, Scene};
use schemas::solver::Role;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "coupler",
    version,
    about = "bedload: SEM fluid + DEM particles, coupled over iceoryx2, recorded to MCAP"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum RoleArg {
    Fluid,
    Particle,
}

impl From<RoleArg> for Role {
    fn from(r: RoleArg) -> Role {
        match r {
            RoleArg::Fluid => Role::Fluid,
            RoleArg::Particle => Role::Particle,
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scene (the embedded default scene when none is given).
    Run {
        scene: Option<PathBuf>,
        /// Output directory: run.mcap, summary.json, scene.toml.
        #[arg(long, default_value = "runs/latest")]
        out: PathBuf,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Serve one solver role of a run (started by `coupler run`; not for direct use).
    Serve {
        #[arg(long, value_enum)]
        role: RoleArg,
        #[arg(long)]
        prefix: String,
        #[arg(long)]
        scene: PathBuf,
        #[arg(long, default_value_t = 60.0)]
        timeout: f64,
        #[arg(long)]
        checkpoint_dir: Option<PathBuf>,
    },
}

fn load(scene: &Option<PathBuf>) -> Result<Scene> {
    Ok(match scene {
        Some(p) => Scene::load(p)?,
        None => Scene::parse(DEFAULT_SCENE, "default (embedded)")?,
    })
}

fn launch(scene: &Scene) -> Result<Launch> {
    let me = std::env::current_exe().context("locating the coupler executable")?;
    let pick = |given: &Option<String>| given.as_ref().map(PathBuf::from).unwrap_or_else(|| me.clone());
    Ok(Launch {
        fluid: pick(&scene.executables.fluid),
        particle: pick(&scene.executables.particle),
        checkpoint_dir: None,
    })
}

fn serve(role: Role, prefix: &str, scene: &PathBuf, timeout: f64, checkpoint_dir: Option<PathBuf>) -> Result<()> {
    let scene = Scene::load(scene)?;
    let threads = match role {
        Role::Fluid => scene.threads.fluid,
        Role::Particle => scene.threads.particle,
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .context("thread pool")?;
    let mut solver = coupler::roles::build(&scene, role)?;
    let opts = transport::serve::ServeOptions {
        prefix: transport::RunPrefix::parse(prefix)?,
        scene_hash: scene.hash(),
        timeout: Duration::from_secs_f64(timeout),
        with_peer: handshake::roles(&scene).len() == 2,
    };
    let mut store = |step: u64, bytes: Vec<u8>| -> std::io::Result<()> {
        let Some(dir) = &checkpoint_dir else {
            return Err(std::io::Error::other("no --checkpoint-dir given"));
        };
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join(format!("{}-{step:08}.ckpt", role.name())), bytes)
    };
    transport::serve::serve(solver.as_mut(), &opts, &mut store).with_context(|| format!("{role} solver"))?;
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Cmd::Run { scene, out, quiet } => (|| {
            let scene = load(&scene)?;
            let l = launch(&scene)?;
            let summary = handshake::run(&scene, &out, &l, !quiet)?;
            let p = &summary.per_step;
            println!(
                "{} steps in {:.2} s ({:.3} ms/step: fluid {:.3}, particle {:.3}, coupling {:.3}, recording {:.3}); wrote {}",
                summary.steps,
                summary.totals.wall,
                1e3 * p.wall,
                1e3 * p.fluid,
                1e3 * p.particle,
                1e3 * p.coupling,
                1e3 * p.recording,
                out.join("run.mcap").display()
            );
            Ok(())
        })(),
        Cmd::Serve {
            role,
            prefix,
            scene,
            timeout,
            checkpoint_dir,
        } => serve(role.into(), &prefix, &scene, timeout, checkpoint_dir),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coupler: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
