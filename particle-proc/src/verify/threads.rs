//! Determinism: the full EL3 model (every force and torque, interpolation, bed surface,
//! deposition, sub-steps) on a settled bed under a shear flow, 1 thread vs 2 threads, must
//! give bit-identical particle states and published fields; and a dense dry box with
//! friction, rolling and walls under the velocity-Verlet scheme, likewise.

use super::{Row, dry_params};
use crate::bedgen::Rng;
use crate::params::{ParticleParams, Scheme};
use crate::particles::Particles;
use crate::role::ParticleRole;
use crate::solver::{Dem, FluidSource};
use schemas::solver::CoupledSolver;
use schemas::{CouplingGrid, Field, NodeFields};

/// A small EL3 scene: 16 d_p square, ~1500 particles.
pub fn small_scene(threads: usize) -> ParticleParams {
    let mut p = ParticleParams::default();
    let d = p.physics.d_p;
    (p.domain.lx, p.domain.ly, p.domain.lz, p.bed.n_particles) = (16.0 * d, 16.0 * d, 0.4, Some(1500));
    p.threads = threads;
    p
}

/// Shear flow u = (U(z), 0, 0), U = 8 (z − 0.1)⁺/0.3, with its vorticity and a mild pressure
/// gradient and material acceleration, on a uniform grid matching the scene.
pub fn shear_fields(g: &CouplingGrid, mask: schemas::FieldMask) -> NodeFields {
    let mut f = NodeFields::zeros(mask, g.n_nodes());
    for k in 0..g.nz() {
        for j in 0..g.ny() {
            for i in 0..g.nx() {
                let c = g.index(i, j, k);
                let z = g.z[k];
                let (u, du) = if z > 0.1 { (8.0 * (z - 0.1) / 0.3, 8.0 / 0.3) } else { (0.0, 0.0) };
                f.component_mut(Field::Velocity, 0).unwrap()[c] = u * (1.0 + 0.1 * (6.0 * g.y[j]).sin());
                if let Some(v) = f.component_mut(Field::Vorticity, 1) {
                    v[c] = du;
                }
                if let Some(v) = f.component_mut(Field::PressureGradient, 0) {
                    v[c] = 0.2 * (3.0 * g.x[i]).cos();
                }
                if let Some(v) = f.component_mut(Field::MaterialAcceleration, 2) {
                    v[c] = 0.5 * (5.0 * g.x[i]).sin();
                }
            }
        }
    }
    f
}

/// Runs `steps` coupling steps; returns the final state and published outputs.
pub fn run_scene(threads: usize, steps: u64) -> (Vec<f64>, Vec<f64>) {
    let mut role = ParticleRole::from_params(&small_scene(threads)).expect("small scene");
    let dom = role.config().bounds;
    let g = CouplingGrid::uniform([16, 16, 33], dom.lx, dom.ly, dom.z0, dom.z1).expect("grid");
    role.set_grid(g.clone()).expect("grid accepted");
    let fields = shear_fields(&g, role.inputs());
    let dt = 10.0 * role.config().dt;
    let mut out = NodeFields::zeros(role.outputs(), g.n_nodes());
    for s in 0..steps {
        role.advance(s, s as f64 * dt, dt, fields.as_ref()).expect("advance");
        role.publish(out.as_mut()).expect("publish");
    }
    let mut state = role.positions();
    state.extend(role.velocities());
    state.extend(role.angular_velocities());
    (state, out.data)
}

pub fn thread_rows() -> Vec<Row> {
    let (s1, o1) = run_scene(1, 20);
    let (s2, o2) = run_scene(2, 20);
    let diff = |a: &[f64], b: &[f64]| {
        a.iter().zip(b).filter(|(x, y)| x.to_bits() != y.to_bits()).count() as f64
            + (a.len() as f64 - b.len() as f64).abs()
    };
    vec![
        Row::new("threads_1_vs_2_state", "values differing in bits (x, v, omega)", diff(&s1, &s2), 0.0, 0.0),
        Row::new("threads_1_vs_2_published", "values differing in bits (phi, f_pf)", diff(&o1, &o2), 0.0, 0.0),
    ]
}

/// A dense dry box with friction, rolling resistance and both walls: 300 particles of
/// diameters 0.9–1.0 d_p with random velocities in a 6 × 7 × 5 d_p box (e_n = 0.3, μ = 0.4).
pub fn dense_box(threads: usize, scheme: Scheme) -> Dem {
    dense_box_of(threads, scheme, [6, 7], 300)
}

/// [`dense_box`] of `nx × ny × 5` d_p with `n` particles in layers of `nx × ny`.
pub fn dense_box_of(threads: usize, scheme: Scheme, [nx, ny]: [usize; 2], n: usize) -> Dem {
    let mut p = dry_params(0.3, 0.4);
    p.model.rolling = Some(true);
    p.collision.max_overlap = 0.5;
    p.time.scheme = scheme;
    p.threads = threads;
    let d = p.physics.d_p;
    (p.domain.lx, p.domain.ly, p.domain.lz) = (nx as f64 * d, ny as f64 * d, 5.0 * d);
    let cfg = p.validate().expect("valid box");
    let mut rng = Rng::new(11);
    let mut parts = Particles::default();
    for k in 0..n {
        let (i, j, l) = (k % nx, (k / nx) % ny, k / (nx * ny));
        let x = [(i as f64 + 0.5) * d, (j as f64 + 0.5) * d, (0.55 + 0.62 * l as f64) * d];
        parts.push(x, d * (0.9 + 0.1 * rng.uniform()), cfg.beta, false);
        parts.v[k] = [0, 1, 2].map(|_| rng.range(-1.0, 1.0));
    }
    Dem::new(cfg, parts).expect("box")
}

/// The bits of positions, velocities and angular velocities.
pub fn state_bits(dem: &Dem) -> Vec<u64> {
    let p = dem.particles();
    p.x.iter().chain(&p.v).chain(&p.omega).flatten().map(|c| c.to_bits()).collect()
}

/// [`dense_box`] with the Verlet scheme, 300 steps on 1 and 2 threads.
pub fn verlet_thread_rows() -> Vec<Row> {
    let run = |threads: usize| {
        let mut dem = dense_box(threads, Scheme::Verlet);
        let dt = dem.cfg.dt;
        for _ in 0..300 {
            dem.step(dt, &FluidSource::None).expect("box step");
        }
        (state_bits(&dem), dem.stats.contacts)
    };
    let ((s1, c1), (s2, _)) = (run(1), run(2));
    let differ = s1.iter().zip(&s2).filter(|(a, b)| a != b).count() + s1.len().abs_diff(s2.len());
    vec![
        Row::at_least("threads_verlet_box_contacts", "touching contacts at the end (> 0)", c1 as f64, 1.0),
        Row::new("threads_verlet_1_vs_2_state", "values differing in bits (x, v, omega)", differ as f64, 0.0, 0.0),
    ]
}
