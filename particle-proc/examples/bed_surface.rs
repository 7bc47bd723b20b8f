//! Measures the settled bed's surface: generates beds (the scene's generator, EL3 collision
//! model) and reports the mean bed elevation ⟨z_b⟩ (φ = 0.1 crossing of the deposited φ,
//! docs/physics.md "Bed statistics") against the solid depth N V_p/(L_x L_y), which gives the
//! packing `bedgen::SURFACE_PACKING` that turns a wanted ⟨z_b⟩ into a particle count.
//!
//! `cargo run --release -p particle-proc --example bed_surface -- LX LY N SEED...`

use particle_proc::params::{ParticleParams, volume};
use particle_proc::role::ParticleRole;
use schemas::{CouplingGrid, Domain};
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize| a[i].parse::<f64>().expect("LX LY N SEED...");
    let (lx, ly, n) = (num(0), num(1), num(2) as usize);
    println!("seed,n_particles,solid_depth,mean_zb,min_zb,max_zb,packing_to_zb,seconds");
    for seed in a[3..].iter().map(|s| s.parse::<u64>().expect("seed")) {
        let mut p = ParticleParams { domain: Domain::of_box(lx, ly, 1.31), ..Default::default() };
        (p.bed.seed, p.bed.n_particles) = (seed, Some(n));
        let cfg = p.validate().expect("parameters");
        let t0 = Instant::now();
        let mut role = ParticleRole::from_config(cfg.clone()).expect("bed");
        let secs = t0.elapsed().as_secs_f64();
        // about the paper's node spacing: Δx ≈ 0.04, Δy ≈ 0.013, Δz ≈ 0.005 near the bed
        let nodes = [(lx / 0.04).ceil() as usize, (ly / 0.013).ceil() as usize, 263];
        let grid = CouplingGrid::uniform(nodes, lx, ly, 0.0, 1.31).expect("grid");
        schemas::solver::CoupledSolver::set_grid(&mut role, grid).expect("grid");
        let zb = role.bed_stats().expect("bed statistics").zb;
        let mean = zb.iter().sum::<f64>() / zb.len() as f64;
        let (lo, hi) = zb.iter().fold((f64::INFINITY, 0.0f64), |(l, h), z| (l.min(*z), h.max(*z)));
        let solid = n as f64 * volume(cfg.d_p) / (lx * ly);
        println!("{seed},{n},{solid:.6},{mean:.6},{lo:.6},{hi:.6},{:.6},{secs:.1}", solid / mean);
    }
}
