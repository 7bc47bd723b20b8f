//! Stability at the extremes of the contact model: beds sedimented in fluid at rest (every
//! contact of a dense packing active) at the largest admitted step, for e_n → 0 (where the
//! dashpot bound `time.max_dashpot` sets the step, below t_c/10), e_n = 1, and an elastic
//! wall. The bed must form without a run-time error (overlap above collision.max_overlap,
//! non-finite values, particles leaving the domain) with a random packing fraction. Before
//! the dashpot bound, e_n ≤ 0.03 at t_c/Δt = 10 stopped with overlaps above 20 % of d_p.

use particle_proc::bedgen::generate;
use particle_proc::params::{Coupling, ParticleParams, Preset, Scheme, volume};

/// Packing fraction of the bed's interior (2 d_p above the wall to 2 d_p below its top) and
/// the bed height in d_p.
fn bed(e_n: f64, e_wall: Option<f64>) -> (f64, f64) {
    let mut p = ParticleParams::default();
    let d = p.physics.d_p;
    (p.domain.lx, p.domain.ly, p.domain.lz, p.bed.n_particles) = (10.0 * d, 10.0 * d, 0.6, Some(800));
    p.collision.e_n = e_n;
    p.collision.e_n_wall = e_wall;
    let cfg = p.validate().expect("extreme parameters are valid");
    assert_eq!(cfg.dt, cfg.derived().dt_limit, "the default step is the largest admitted");
    let (parts, _) = generate(&cfg).unwrap_or_else(|e| panic!("e_n = {e_n}: {e}"));
    let zs: Vec<f64> = parts.x.iter().map(|x| x[2]).collect();
    let top = zs.iter().cloned().fold(0.0, f64::max);
    let (z0, z1) = (2.0 * d, top - 2.0 * d);
    let vol: f64 = zs.iter().zip(&parts.d).filter(|(z, _)| **z > z0 && **z < z1).map(|(_, d)| volume(*d)).sum();
    (vol / (cfg.bounds.lx * cfg.bounds.ly * (z1 - z0)), top / d)
}

#[test]
fn beds_form_stably_at_the_restitution_extremes() {
    for (e, wall) in [(1e-4, None), (0.01, None), (1.0, None), (0.3, Some(1.0))] {
        let (phi, height) = bed(e, wall);
        eprintln!("e_n = {e}, wall {wall:?}: interior packing {phi:.3}, height {height:.1} d_p");
        // random packings: 0.55–0.64 (the range) with a margin for this small bed; an
        // elastic bed packs denser on the hexagonal fixed layer (partly ordered by it: 0.658–0.667
        // over seeds 1–6, e_n = 0.3 gives 0.634–0.641), still far from an fcc packing's 0.74
        let upper = if e == 1.0 { 0.68 } else { 0.66 };
        assert!((0.5..upper).contains(&phi), "e_n = {e}: packing {phi}");
        assert!(height < 12.0, "e_n = {e}: bed height {height} d_p");
    }
}

/// The velocity-Verlet scheme at the same extremes: a bed formed as above (in fluid, with the
/// default scheme) then run dry — collisions and body force, every dashpot explicit — for
/// 2 000 steps at the largest admitted step must stay a bed: no run-time error, its top within
/// 0.2 d_p of where it was.
#[test]
fn a_bed_stays_stable_under_the_verlet_scheme_at_the_restitution_extremes() {
    use particle_proc::solver::{Dem, FluidSource};
    for e in [1e-4, 0.01, 1.0] {
        let mut p = ParticleParams::default();
        let d = p.physics.d_p;
        (p.domain.lx, p.domain.ly, p.domain.lz, p.bed.n_particles) = (10.0 * d, 10.0 * d, 0.6, Some(800));
        p.collision.e_n = e;
        let (parts, _) = generate(&p.validate().expect("valid")).unwrap_or_else(|err| panic!("e_n = {e}: {err}"));
        let top = |x: &[[f64; 3]]| x.iter().map(|x| x[2]).fold(0.0, f64::max);
        let top0 = top(&parts.x);
        (p.model.preset, p.model.coupling, p.time.scheme) = (Preset::Dry, Coupling::Dry, Scheme::Verlet);
        let mut dem = Dem::new(p.validate().expect("valid dry Verlet"), parts).expect("bed");
        let dt = dem.cfg.dt;
        for s in 0..2000 {
            dem.step(dt, &FluidSource::None).unwrap_or_else(|err| panic!("e_n = {e}, step {s}: {err}"));
        }
        let top1 = top(&dem.particles().x);
        eprintln!("e_n = {e}: top {:.3} → {:.3} d_p", top0 / d, top1 / d);
        assert!((top1 - top0).abs() < 0.2 * d, "e_n = {e}: top moved from {top0} to {top1}");
    }
}

/// High Shields numbers (issue 16: Θ = 10 took > 90 s to settle its bed, Θ = 1e4 did not end,
/// the Stokes settling speed falling as 1/Θ): the bed settles under the body force of
/// Θ = `SETTLE_SHIELDS_MAX`, so Θ = 1e4 gives the very bed of Θ = 1, in the same steps.
#[test]
fn beds_of_high_shields_numbers_settle_as_at_the_cap() {
    use particle_proc::bedgen::SETTLE_SHIELDS_MAX;
    let bed_at = |shields: f64| {
        let mut p = ParticleParams::default();
        let d = p.physics.d_p;
        (p.domain.lx, p.domain.ly, p.domain.lz, p.bed.n_particles) = (6.0 * d, 6.0 * d, 0.3, Some(120));
        p.physics.shields = shields;
        generate(&p.validate().expect("valid")).unwrap_or_else(|e| panic!("Θ = {shields}: {e}"))
    };
    let (at_cap, r) = bed_at(SETTLE_SHIELDS_MAX);
    let (bed, report) = bed_at(1e4);
    assert_eq!(report, r);
    assert!(bed.x == at_cap.x, "Θ = 1e4: another bed than at Θ = {SETTLE_SHIELDS_MAX}");
}
