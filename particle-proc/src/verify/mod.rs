//! The verification suite behind `particle-proc verify`: each case measures a quantity and
//! compares it with a reference (exact solution, reference data file, rigid-body theory or
//! a conservation law). The integration tests run the quick cases; VERIFICATION.md holds the
//! latest full output.

pub mod bed;
pub mod coupling;
pub mod energy;
pub mod impact;
pub mod settling;
pub mod sliding;
pub mod threads;

use crate::params::{Coupling, ParticleParams, Preset, Scheme};

pub use schemas::verify::Row;

/// Parameters of a dry test box (paper's d_p, β, k_c) with restitution `e` and friction `mu`,
/// no body force, 12 d_p wide and high.
pub fn dry_params(e: f64, mu: f64) -> ParticleParams {
    let mut p = ParticleParams::default();
    p.model.preset = Preset::Dry;
    p.model.coupling = Coupling::Dry;
    p.model.body = Some(false);
    p.collision.e_n = e;
    p.collision.mu_c = mu;
    let l = 12.0 * p.physics.d_p;
    (p.domain.lx, p.domain.ly, p.domain.lz, p.bed.n_particles) = (l, l, l, Some(0));
    p
}

pub use schemas::verify::log_slope as fit_slope;

/// Which cases to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Suite {
    /// Everything, including the 20 000-particle bed (about a minute in release).
    Full,
    /// The quick cases (CI tests), with a smaller bed.
    Quick,
}

/// The suite's output: the rows, and the φ profile of the settled bed (slab centre z, φ).
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub rows: Vec<Row>,
    pub bed_profile: Vec<(f64, f64)>,
}

/// Runs the suite; `progress` receives each case's name before it runs.
pub fn run(suite: Suite, mut progress: impl FnMut(&str)) -> Report {
    let mut rows = Vec::new();
    let mut case = |name: &str, f: &dyn Fn() -> Vec<Row>| {
        progress(name);
        rows.extend(f());
    };
    case("restitution / contact_time", &impact::restitution_rows);
    case("restitution (verlet)", &impact::verlet_restitution_rows);
    case("oblique", &impact::oblique_rows);
    case("energy", &|| energy::energy_rows(1000, Scheme::Impulse, &[10.0, 20.0, 40.0]));
    case("energy (verlet)", &|| energy::energy_rows(1000, Scheme::Verlet, &[10.0, 20.0]));
    case("settling", &settling::settling_rows);
    case("sliding", &sliding::sliding_rows);
    case("interpolation", &coupling::interpolation_rows);
    case("deposition", &coupling::deposition_rows);
    case("threads", &threads::thread_rows);
    case("threads (verlet)", &threads::verlet_thread_rows);
    progress("bed");
    let (bed_rows, bed_profile) = bed::bed_rows_with_profile(if suite == Suite::Full { 20_000 } else { 3_000 });
    rows.extend(bed_rows);
    Report { rows, bed_profile }
}
