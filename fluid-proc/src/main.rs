//! `fluid-proc`: the SEM fluid solver's command line. Subcommands: `verify` (the
//! verification suite). The process shell (`serve`) is added by the coordinator.

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "fluid-proc", version, about = "bedload spectral-element fluid solver")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the verification cases; print case, quantity, measured, reference, tolerance,
    /// pass per row. Exit status 1 if any row fails.
    Verify {
        /// Print a JSON array of row objects instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Verify { json } => verify(json),
    }
}

fn verify(json: bool) -> Result<()> {
    if !json {
        println!("{:<24} {:<78} {:>14} {:>14} {:>10} pass", "case", "quantity", "measured", "reference", "tolerance");
    }
    let rows = fluid_proc::verify::run(|r| {
        if !json {
            println!(
                "{:<24} {:<78} {:>14.6e} {:>14.6e} {:>10.2e} {}",
                r.case, r.quantity, r.measured, r.reference, r.tolerance, r.pass
            );
        }
    })?;
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    let failed = rows.iter().filter(|r| !r.pass).count();
    if failed > 0 {
        eprintln!("{failed} of {} rows failed", rows.len());
        std::process::exit(1);
    }
    Ok(())
}
