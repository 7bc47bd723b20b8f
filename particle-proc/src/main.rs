//! `particle-proc`: the process shell of the DEM solver. Subcommands: `verify` (the
//! verification suite), `explain` (derived numbers of a `[particles]` section), `bed`
//! (generate and save a bed). The coordinator adds `serve` (the IPC shell) here.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use particle_proc::params::ParticleParams;
use particle_proc::role::ParticleRole;
use particle_proc::verify::{self, Suite};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "particle-proc", about = "bedload DEM particle solver")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the verification cases; prints case, quantity, measured, reference, tolerance, pass.
    Verify {
        /// Print a JSON array of rows instead of a table.
        #[arg(long)]
        json: bool,
        /// Only the quick cases (smaller bed), as in the tests.
        #[arg(long)]
        quick: bool,
    },
    /// Print the derived numbers (Ga, θ_cr, t_c, Δt limit, …) of a `[particles]` TOML file.
    Explain {
        /// TOML holding the `[particles]` section keys at top level (defaults if omitted).
        params: Option<PathBuf>,
    },
    /// Generate the bed of a `[particles]` TOML file and save it.
    Bed {
        params: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Serve the particle role of a coupled run (started by `coupler run` when the scene's
    /// `executables.particle` names this program): reads `[particles]` of the effective scene.
    Serve(transport::shell::ServeArgs),
}

/// The `[domain]` and `[particles]` of an effective scene (the coupling mode resolved by the
/// coupler); the other sections are the coupler's.
#[derive(serde::Deserialize)]
struct DemScene {
    domain: schemas::Domain,
    particles: ParticleParams,
}

/// The DEM of an effective scene, served over the run's transport.
fn serve(args: &transport::shell::ServeArgs) -> Result<()> {
    let text = transport::shell::scene_text(args)?;
    let scene: DemScene = toml::from_str(&text).context("the effective scene's [domain] and [particles]")?;
    let params = ParticleParams { domain: scene.domain, ..scene.particles };
    // The DEM runs on its own pool of `threads` (ParticleParams).
    let mut role = ParticleRole::from_params(&params)?;
    match transport::shell::run(args, &mut role, &text) {
        // Already reported to the coupler through the status stream.
        Err(transport::TransportError::Solver { .. }) => std::process::exit(2),
        r => Ok(r?),
    }
}

fn load(path: &Option<PathBuf>) -> Result<ParticleParams> {
    Ok(match path {
        Some(p) => {
            let s = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&s).with_context(|| format!("parsing {}", p.display()))?
        }
        None => ParticleParams::default(),
    })
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Verify { json, quick } => {
            let suite = if quick { Suite::Quick } else { Suite::Full };
            let report = verify::run(suite, |name| eprintln!("running {name} ..."));
            let rows = report.rows;
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                println!(
                    "{:<44} {:<44} {:>14} {:>14} {:>10} pass",
                    "case", "quantity", "measured", "reference", "tolerance"
                );
                for r in &rows {
                    println!(
                        "{:<44} {:<44} {:>14.6e} {:>14.6e} {:>10.3e} {}",
                        r.case, r.quantity, r.measured, r.reference, r.tolerance, r.pass
                    );
                }
            }
            if !json {
                println!("\nphi profile of the settled bed (slab centre z, phi):");
                for (z, phi) in report.bed_profile.iter().filter(|(_, p)| *p > 0.0) {
                    println!("{z:.5} {phi:.4}");
                }
            }
            let failed = rows.iter().filter(|r| !r.pass).count();
            if failed > 0 {
                bail!("{failed} of {} verification rows failed", rows.len());
            }
            eprintln!("all {} rows pass", rows.len());
        }
        Command::Explain { params } => {
            let cfg = load(&params)?.validate().map_err(|e| anyhow::anyhow!(e.within("particles")))?;
            for (k, v) in cfg.derived().rows() {
                println!("{k:<16} {v:.6e}");
            }
        }
        Command::Serve(args) => serve(&args)?,
        Command::Bed { params, out } => {
            let cfg = load(&params)?.validate().map_err(|e| anyhow::anyhow!(e.within("particles")))?;
            let (bed, rep) = particle_proc::bedgen::generate(&cfg)?;
            bed.save(&out)?;
            eprintln!(
                "{} particles, settled in {} steps (t = {:.4}), saved to {}",
                bed.len(),
                rep.steps,
                rep.time,
                out.display()
            );
        }
    }
    Ok(())
}
