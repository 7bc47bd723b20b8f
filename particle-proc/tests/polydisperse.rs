//! Polydisperse particles (per-pair contact constants, see `contact::Spring::matched`):
//! a binary impact of unequal spheres against the exact linear spring–dashpot, and a
//! polydisperse bed formed with 1 and 2 threads, bit for bit.

use particle_proc::bedgen::generate;
use particle_proc::params::{ParticleParams, contact_time, volume};
use particle_proc::particles::Particles;
use particle_proc::solver::{Dem, FluidSource};
use particle_proc::verify::dry_params;

/// Restitution of a head-on impact of spheres of diameters d and `ratio` d at `steps` steps
/// per contact (exact: e_n, with t_c of the reduced mass).
fn unequal_impact(e: f64, ratio: f64, steps: f64) -> f64 {
    let mut p = dry_params(e, 0.0);
    (p.model.tangential, p.model.rotation) = (Some(false), Some(false));
    let d = p.physics.d_p;
    let (m1, m2) = (p.physics.beta * volume(d), p.physics.beta * volume(ratio * d));
    let tc = contact_time(m1 * m2 / (m1 + m2), p.collision.k_c, e);
    let dt = tc / steps;
    (p.time.dt, p.time.min_steps_per_contact, p.time.max_dashpot) = (Some(dt), 1.0, 2.0);
    let cfg = p.validate().expect("valid impact parameters");
    let mut parts = Particles::default();
    let (x0, y, z) = (0.5 * cfg.bounds.lx, 0.5 * cfg.bounds.ly, 0.5 * cfg.bounds.z1);
    let gap = 1.3 * dt * 2.0;
    parts.push([x0 - 0.5 * d - 0.5 * gap, y, z], d, cfg.beta, false);
    parts.push([x0 + 0.5 * ratio * d + 0.5 * gap, y, z], ratio * d, cfg.beta, false);
    (parts.v[0], parts.v[1]) = ([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]);
    let mut dem = Dem::new(cfg, parts).expect("impact set-up");
    let reach = 0.5 * (1.0 + ratio) * d;
    let mut touched = false;
    for _ in 0..(40.0 * steps) as usize {
        dem.step(dt, &FluidSource::None).expect("impact step");
        let apart = dem.particles().x[1][0] - dem.particles().x[0][0] > reach;
        if !apart {
            touched = true;
        } else if touched {
            break;
        }
    }
    assert!(touched, "no contact");
    (dem.particles().v[1][0] - dem.particles().v[0][0]) / 2.0
}

#[test]
fn unequal_spheres_rebound_with_the_restitution_at_10_steps_per_contact() {
    for e in [0.05, 0.3, 0.9] {
        for ratio in [1.5, 3.0] {
            let got = unequal_impact(e, ratio, 10.0);
            assert!((got / e - 1.0).abs() < 0.01, "e_n = {e}, d ratio {ratio}: {got}");
        }
    }
}

fn poly_bed(threads: usize) -> Particles {
    let mut p = ParticleParams::default();
    let d = p.physics.d_p;
    (p.domain.lx, p.domain.ly, p.domain.lz, p.bed.n_particles) = (10.0 * d, 10.0 * d, 0.8, Some(600));
    p.bed.polydispersity = 0.2;
    p.threads = threads;
    generate(&p.validate().expect("polydisperse parameters")).expect("polydisperse bed").0
}

#[test]
fn a_polydisperse_bed_forms_identically_on_1_and_2_threads() {
    let (a, b) = (poly_bed(1), poly_bed(2));
    let bits = |p: &Particles| p.x.iter().chain(&p.v).flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert!(a.d.iter().any(|&x| (x / a.d[0] - 1.0).abs() > 0.05), "diameters vary");
    assert_eq!(bits(&a), bits(&b));
}
