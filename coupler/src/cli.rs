//! The `coupler` command line (DESIGN.md, "The user's commands"); `main.rs` only calls [`main`].

use crate::handshake::{self, Launch};
use crate::scene::{DEFAULT_SCENE, Scene};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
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
    /// Print every derived number of a scene (Ga, θ_cr, Θ/θ_cr, t_c, Δt limits, grid points…).
    Explain {
        scene: Option<PathBuf>,
        #[arg(long)]
        json: bool,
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
    let (mut solver, threads) = crate::roles::build(&scene, role)?;
    rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().context("thread pool")?;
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

/// Parses the command line, runs the command, maps errors to a message and exit status 1.
pub fn main() -> ExitCode {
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
        Cmd::Explain { scene, json } => (|| {
            let scene = load(&scene)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&crate::explain::explain(&scene))?);
            } else {
                print!("{}", crate::explain::explain_text(&scene));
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
        Cmd::Serve { role, prefix, scene, timeout, checkpoint_dir } => {
            serve(role.into(), &prefix, &scene, timeout, checkpoint_dir)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coupler: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
