//! The `coupler` command line (docs/design.md, "The user's commands"); `main.rs` only calls [`main`].

use crate::handshake::{self, Launch};
use crate::scene::{DEFAULT_SCENE, Scene};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use schemas::solver::Role;
use std::path::PathBuf;
use std::process::ExitCode;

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
        /// Restart from the checkpoints in this directory (`<role>-<step>.ckpt`)…
        #[arg(long, requires = "from")]
        restart: Option<PathBuf>,
        /// …written at this step; the run continues to `run.steps`.
        #[arg(long, requires = "restart")]
        from: Option<u64>,
        /// End this leg after this step (checkpointed there; continue with `--restart
        /// OUT/checkpoints --from STEP`).
        #[arg(long)]
        until: Option<u64>,
        /// Output directory: run.mcap, summary.json, scene.toml.
        #[arg(long, default_value = "runs/latest")]
        out: PathBuf,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Print every derived number of a scene (Ga, θ_cr, Θ/θ_cr, t_c, Δt limits, grid points…).
    Explain {
        scene: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Run both solvers' verification suites and the coupling cases: measured vs reference.
    /// Exit status non-zero when any row fails.
    Verify {
        #[arg(long)]
        json: bool,
        /// The DEM's quick cases (CI-sized bed) instead of the full suite.
        #[arg(long)]
        quick: bool,
        /// Which suites.
        #[arg(long, value_enum, default_value = "all")]
        suite: crate::verify::Suites,
        /// Scratch directory for the coupling cases' runs.
        #[arg(long, default_value = "runs/verify")]
        work: PathBuf,
    },
    /// Bedload statistics of runs: q* and the measured Shields stress vs Wong & Parker / MPM
    /// (Fig. 3), the Table 4 comparisons, coarse graining and time averaging of the scatter;
    /// CSV, SVG plots and JSON in --out. Recordings of one scene are legs of one run.
    Analyze {
        #[arg(required = true)]
        recordings: Vec<PathBuf>,
        #[arg(long, default_value = "runs/analysis")]
        out: PathBuf,
        /// Average from this time after the release of the frozen bed (default 0.5; without
        /// a spin-up: the second half of the run).
        #[arg(long)]
        from: Option<f64>,
        /// …to this time after release (default 2).
        #[arg(long)]
        to: Option<f64>,
    },
    /// Write a recording's fields, feedback, bed statistics and particles as VTK files
    /// (`.vtr`, `.vtp`, one `.pvd` series per stream) for ParaView.
    Export {
        recording: PathBuf,
        #[arg(long)]
        vtk: PathBuf,
    },
    /// Drive one solver with a recording's inputs; compare its streams with the recording bit
    /// for bit. Exit status 0 only when identical.
    Replay {
        recording: PathBuf,
        #[arg(long, value_enum)]
        drive: RoleArg,
        /// The solver command (program and leading arguments, split at spaces); default: this
        /// coupler in that role.
        #[arg(long)]
        solver: Option<String>,
        /// Run the solver on this scene instead of the recorded one.
        #[arg(long)]
        scene: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Rewrite a recording cut short (a killed coupler) or damaged into a valid MCAP file with
    /// every message before the damage; says where the damage is and how many steps it kept.
    Recover {
        recording: PathBuf,
        /// Output file (default: RECORDING with the extension `recovered.mcap`).
        out: Option<PathBuf>,
    },
    /// Serve one solver role of a run (started by `coupler run`; not for direct use).
    Serve(transport::shell::ServeArgs),
}

/// Loads a scene (the embedded default without a path) and prints what a migration moved.
fn load(scene: &Option<PathBuf>) -> Result<Scene> {
    let s = match scene {
        Some(p) => Scene::load(p)?,
        None => Scene::parse(DEFAULT_SCENE, "default (embedded)")?,
    };
    for n in &s.notes {
        eprintln!("note: {n}");
    }
    Ok(s)
}

fn launch(scene: &Scene, out: &std::path::Path) -> Result<Launch> {
    let me = std::env::current_exe().context("locating the coupler executable")?;
    let pick = |given: &Option<String>| given.as_ref().map(PathBuf::from).unwrap_or_else(|| me.clone());
    Ok(Launch {
        fluid: pick(&scene.executables.fluid),
        particle: pick(&scene.executables.particle),
        checkpoint_dir: out.join("checkpoints"),
        restart: None,
        until: None,
    })
}

fn serve(args: &transport::shell::ServeArgs) -> Result<()> {
    let text = transport::shell::scene_text(args)?;
    let scene = Scene::parse(&text, &args.scene.display().to_string())?;
    let role = match args.role.as_str() {
        "fluid" => Role::Fluid,
        "particle" => Role::Particle,
        other => anyhow::bail!("--role {other}: allowed fluid, particle"),
    };
    for n in &scene.notes {
        eprintln!("note: {n}");
    }
    // Each solver runs on its own pool of `threads` (its section's key).
    let mut solver = crate::solvers::build(&scene, role, args.restore.is_none())?;
    match transport::shell::run(args, solver.as_mut(), &text) {
        // Already reported to the coupler through the status stream, which prints it once.
        Err(transport::TransportError::Solver { .. }) => std::process::exit(2),
        r => r.with_context(|| format!("{role} solver")),
    }
}

/// Parses the command line, runs the command, maps errors to a message and exit status 1.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Cmd::Run { scene, out, quiet, restart, from, until } => (|| {
            let scene = load(&scene)?;
            if let Some(fluid_proc::params::Initial::Field { path, .. }) = scene.fluid.as_ref().map(|f| &f.initial)
                && restart.is_none()
                && !std::path::Path::new(path).is_file()
            {
                anyhow::bail!(
                    "invalid `fluid.initial.path` = {path:?}: allowed an existing recording (run the scene that \
                     writes it first; relative paths are from the working directory)"
                );
            }
            let mut l = launch(&scene, &out)?;
            l.restart = restart.zip(from);
            if let Some(f) = from {
                anyhow::ensure!(
                    f < scene.run.steps,
                    "--from {f}: allowed a step before run.steps = {} (nothing is left to run)",
                    scene.run.steps
                );
            }
            if let (Some(u), Some(f)) = (until, from) {
                anyhow::ensure!(u > f, "--until {u}: allowed a step after --from {f}");
            }
            l.until = until;
            let summary = handshake::run(&scene, &out, &l, !quiet)?;
            let p = &summary.per_step;
            let span = match summary.from_step {
                0 => format!("{} steps", summary.steps),
                f => format!("steps {f} to {} ({})", summary.steps, summary.steps.saturating_sub(f)),
            };
            println!(
                "{span} in {:.2} s ({:.3} ms/step: fluid {:.3}, particle {:.3}, coupling {:.3}, recording {:.3}); wrote {}",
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
        Cmd::Explain { scene, json } => (|| {
            let scene = load(&scene)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&crate::explain::explain(&scene))?);
            } else {
                print!("{}", crate::explain::explain_text(&scene));
            }
            Ok(())
        })(),
        Cmd::Verify { json, quick, suite, work } => (|| {
            let rows = crate::verify::run(suite, quick, &work, |name| eprintln!("running {name} ..."));
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", schemas::verify::table(&rows));
            }
            let failed = rows.iter().filter(|r| !r.pass).count();
            anyhow::ensure!(failed == 0, "{failed} of {} verification rows failed", rows.len());
            eprintln!("all {} rows pass", rows.len());
            Ok(())
        })(),
        Cmd::Analyze { recordings, out, from, to } => (|| {
            let window = crate::post::analyze::Window { from, to };
            let stats = crate::post::summary::analyze(&recordings, &out, window)?;
            match stats.as_slice() {
                [one] => println!("{}", serde_json::to_string_pretty(one)?),
                many => print!("{}", crate::post::summary::cases_csv(many)),
            }
            println!("wrote cases.csv, flux_vs_shields.svg and each case's CSV and plots to {}", out.display());
            Ok(())
        })(),
        Cmd::Export { recording, vtk } => (|| {
            for (series, n) in crate::post::export::export_vtk(&recording, &vtk)? {
                println!("{series}: {n} files, {}", vtk.join(format!("{series}.pvd")).display());
            }
            Ok(())
        })(),
        Cmd::Replay { recording, drive, solver, scene, json } => (|| {
            let solver = solver.map(|s| s.split_whitespace().map(String::from).collect());
            let report = crate::replay::replay_recording(&recording, drive.into(), solver, scene)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                println!(
                    "replayed {} solver: {} steps, {} samples, {} values compared",
                    report.driven, report.steps, report.samples_compared, report.values_compared
                );
            }
            match &report.divergence {
                None => {
                    if !json {
                        println!("identical: every recorded {} stream reproduced bit for bit", report.driven);
                    }
                    Ok(())
                }
                Some(d) => anyhow::bail!("{d}"),
            }
        })(),
        Cmd::Recover { recording, out } => (|| {
            let out = out.unwrap_or_else(|| recording.with_extension("recovered.mcap"));
            let r = crate::record::recover(&recording, &out)?;
            let Some(d) = &r.damage else {
                println!("{} is intact ({} messages): nothing to recover", recording.display(), r.messages);
                return Ok(());
            };
            let steps = match r.steps {
                Some((a, b)) => format!("the advances from step {a} to step {} ({} steps)", b + 1, b - a + 1),
                None => "no complete step".into(),
            };
            println!(
                "{}: damaged at byte {}: {}\nkept {} messages, {steps}; wrote {}",
                recording.display(),
                d.offset,
                d.cause,
                r.messages,
                out.display()
            );
            Ok(())
        })(),
        Cmd::Serve(args) => serve(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coupler: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
