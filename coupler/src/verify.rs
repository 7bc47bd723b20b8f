//! `coupler verify`: both solvers' verification suites and the coupling cases of
//! docs/validation.md ("Coupling"), as one table of measured vs reference rows.
//!
//! The coupling cases run real processes (this executable in both roles): a replay of a
//! recorded DEM run must reproduce it bit for bit, a changed parameter must be caught at the
//! first step it affects, and one-way coupling must give identical results in both schemes.

use crate::handshake::{self, Launch};
use crate::replay::replay_recording;
use crate::scene::Scene;
use schemas::solver::Role;
use schemas::verify::Row;
use std::path::Path;

/// A small one-way DEM scene over a prescribed log-law flow (quick: ~200 particles, 10 steps).
pub fn dem_scene(scheme: &str, preset: &str) -> String {
    format!(
        r#"
[domain]
lx = 0.25
ly = 0.15
lz = 0.5

[run]
steps = 10
dt = 2e-4
scheme = "{scheme}"

[prescribed_flow]
profile = "log_law"
nodes = [10, 6, 21]
z_wall = 0.06

[particles.model]
preset = "{preset}"
coupling = "one_way"
[particles.bed]
depth = 0.06
"#
    )
}

fn run_scene(text: &str, out: &Path) -> Result<handshake::Summary, String> {
    let scene = Scene::parse(text, "verify").map_err(|e| e.to_string())?;
    let me = std::env::current_exe().map_err(|e| e.to_string())?;
    let launch =
        Launch { fluid: me.clone(), particle: me, checkpoint_dir: out.join("checkpoints"), restart: None, until: None };
    handshake::run(&scene, out, &launch, false).map_err(|e| e.to_string())
}

/// A failed case: a row that cannot pass, naming what went wrong.
fn failed(case: &str, what: String) -> Row {
    Row { case: case.into(), quantity: what, measured: f64::NAN, reference: 0.0, tolerance: 0.0, pass: false }
}

/// The coupling cases.
pub fn coupling_rows(work: &Path) -> Vec<Row> {
    let mut rows = Vec::new();
    let base = work.join("dem");
    match run_scene(&dem_scene("sequential", "EL3"), &base) {
        Err(e) => rows.push(failed("replay", format!("recording run failed: {e}"))),
        Ok(_) => {
            let rec = base.join("run.mcap");
            for (role, what) in [(Role::Particle, "DEM particle"), (Role::Fluid, "prescribed fluid")] {
                rows.push(match replay_recording(&rec, role, None, None) {
                    Ok(r) if r.samples_compared == 0 => failed("replay", format!("{what}: no sample to compare")),
                    Ok(r) => Row::new(
                        "replay",
                        format!("{what} streams: divergent samples of {}", r.samples_compared),
                        if r.divergence.is_some() { 1.0 } else { 0.0 },
                        0.0,
                        0.0,
                    ),
                    Err(e) => failed("replay", e.to_string()),
                });
            }
            let changed = work.join("changed.toml");
            let caught = std::fs::write(&changed, dem_scene("sequential", "EL3e"))
                .map_err(|e| e.to_string())
                .and_then(|_| replay_recording(&rec, Role::Particle, None, Some(changed)).map_err(|e| e.to_string()));
            match caught {
                Ok(r) => rows.push(Row::new(
                    "replay_changed",
                    "EL3 → EL3e (lift off): first divergent step (−1: none found)",
                    r.divergence.map_or(-1.0, |d| d.step as f64),
                    // The bed is generated without hydrodynamics, so the first step that
                    // feels lift is the first advance: outputs labelled step 1.
                    1.0,
                    0.0,
                )),
                Err(e) => rows.push(failed("replay_changed", e)),
            }
            let par = work.join("dem-parallel");
            match run_scene(&dem_scene("parallel", "EL3"), &par) {
                Ok(_) => {
                    let state = |d: &Path| -> Vec<Vec<u8>> {
                        crate::record::read_all(&d.join("run.mcap"))
                            .map(|m| m.into_iter().filter(|m| m.0 == "particle/state").map(|m| m.2).collect())
                            .unwrap_or_default()
                    };
                    let (a, b) = (state(&base), state(&par));
                    let differ = a.len() != b.len() || a.iter().zip(&b).any(|(x, y)| x != y);
                    rows.push(Row::new(
                        "schemes",
                        "one-way: sequential vs parallel particle/state samples differing",
                        if differ { 1.0 } else { 0.0 },
                        0.0,
                        0.0,
                    ));
                }
                Err(e) => rows.push(failed("schemes", e)),
            }
        }
    }
    rows
}

/// Which suites `verify` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Suites {
    All,
    Particle,
    Fluid,
    Coupling,
}

/// The chosen suites: the DEM's (`quick`: its CI-sized bed), the SEM's, the coupling cases.
pub fn run(which: Suites, quick: bool, work: &Path, mut progress: impl FnMut(&str)) -> Vec<Row> {
    let mut rows = Vec::new();
    let on = |s: Suites| which == Suites::All || which == s;
    let suite = if quick { particle_proc::verify::Suite::Quick } else { particle_proc::verify::Suite::Full };
    if on(Suites::Particle) {
        progress("particle solver (DEM)");
        rows.extend(particle_proc::verify::run(suite, |name| progress(name)).rows);
    }
    if on(Suites::Fluid) {
        progress("fluid solver (SEM)");
        match fluid_proc::verify::run(|r| progress(&r.case)) {
            Ok(fr) => rows.extend(fr),
            Err(e) => rows.push(failed("fluid", e.to_string())),
        }
    }
    if on(Suites::Coupling) {
        progress("coupling");
        rows.extend(coupling_rows(work));
    }
    rows
}
