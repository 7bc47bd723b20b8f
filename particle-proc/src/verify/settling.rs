//! A sphere settling in fluid at rest (one-way).
//!
//! * Terminal Re vs Ga against `data/schiller_naumann_terminal_Re_vs_Ga.csv` (the project's
//!   reference table, Schiller & Naumann 1933, root of C_D Re² = 4/3 Ga²) with the
//!   matching drag law; the paper's F_d1 (eq. 9, φ = 0) against the root of its own balance
//!   f(Re) Re = Ga²/18 found here by bisection.
//! * The transient with Stokes drag and implicit added mass against the exact
//!   v(t) = w (1 − e^(−t/τ)), τ = (β + C_m) d² Re_τ/18: the error at t = 2τ vs Δt gives the
//!   integrator's order.

use super::{Row, fit_slope};
use crate::closures::drag_factor;
use crate::params::{Coupling, DragChoice, DragLaw, ParticleParams, Preset};
use crate::particles::Particles;
use crate::solver::{Dem, FluidSource};

const TABLE: &str = include_str!("../../data/schiller_naumann_terminal_Re_vs_Ga.csv");

/// `(Ga, Re_t)` rows of the reference table.
pub fn reference_table() -> Vec<(f64, f64)> {
    TABLE
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("Ga"))
        .filter_map(|l| {
            let mut it = l.split(',').map(|v| v.trim().parse::<f64>());
            Some((it.next()?.ok()?, it.next()?.ok()?))
        })
        .collect()
}

/// Terminal Re of a drag law: root of f(Re) Re = Ga²/18 (bisection to round-off).
pub fn terminal_re(law: DragLaw, ga: f64) -> f64 {
    let target = ga * ga / 18.0;
    let (mut lo, mut hi) = (0.0f64, target);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if drag_factor(law, mid, 0.0, 1e300) * mid < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

fn settling_params(ga: f64, law: DragChoice, added_mass: bool) -> ParticleParams {
    let mut p = ParticleParams::default();
    p.model.preset = Preset::EL3;
    p.model.coupling = Coupling::OneWay;
    p.model.drag = Some(law);
    (p.model.undisturbed, p.model.lift, p.model.added_mass, p.model.rotation) =
        (Some(false), Some(false), Some(added_mass), Some(false));
    let (re_tau, d) = (p.domain.re_tau, p.physics.d_p);
    p.physics.shields = (re_tau * d / ga).powi(2); // Ga = Re_τ d/√Θ
    p.bed.n_particles = Some(0);
    // no contacts occur: the Δt limits of the collision model do not apply
    p.time.min_steps_per_contact = 1e-6;
    p.time.max_dashpot = 1e6;
    p
}

/// Simulated settling: returns (time, speed) samples; the particle starts at rest near the top.
fn settle(p: &ParticleParams, dt: f64, t_end: f64, height: f64) -> Vec<(f64, f64)> {
    let mut p = p.clone();
    p.domain.lz = height;
    p.domain.lx = 12.0 * p.physics.d_p;
    p.domain.ly = p.domain.lx;
    p.time.dt = Some(dt);
    let cfg = p.validate().expect("valid settling parameters");
    let mut parts = Particles::default();
    parts.push([0.5 * cfg.bounds.lx, 0.5 * cfg.bounds.ly, cfg.bounds.z1 - cfg.d_p], cfg.d_p, cfg.beta, false);
    let mut dem = Dem::new(cfg, parts).expect("settling set-up");
    let mut out = vec![(0.0, 0.0)];
    let n = (t_end / dt).round() as usize;
    for _ in 0..n {
        dem.step(dt, &FluidSource::Quiescent).expect("settling step");
        out.push((dem.time, -dem.particles().v[0][2]));
    }
    out
}

/// Terminal Re measured with `law` at `ga`.
pub fn measured_terminal_re(ga: f64, law: DragChoice, re_ref: f64) -> f64 {
    let p = settling_params(ga, law, false);
    let (re_tau, d, beta) = (p.domain.re_tau, p.physics.d_p, p.physics.beta);
    let w = re_ref / (re_tau * d);
    let f = re_ref / (ga * ga / 18.0); // 1/drag factor at terminal speed
    let tau = beta * d * d * re_tau / 18.0 * f;
    let t_end = 40.0 * tau;
    let dt = (tau / 50.0).min(p.validate().unwrap().derived().dt_limit);
    let s = settle(&p, dt, t_end, w * t_end * 1.2 + 4.0 * d);
    s.last().unwrap().1 * re_tau * d
}

pub fn settling_rows() -> Vec<Row> {
    let mut rows = Vec::new();
    for (ga, re) in reference_table().into_iter().filter(|(g, _)| (1.0..=200.0).contains(g)) {
        let m = measured_terminal_re(ga, DragChoice::SchillerNaumann, re);
        // 1 % (the tolerance); the run lasts 40 response times, so the remaining
        // transient is far below it
        rows.push(Row::new(format!("settling_schiller_naumann_Ga{ga}"), "Re_t", m, re, 0.01 * re));
        let re1 = terminal_re(DragLaw::D1, ga);
        let m1 = measured_terminal_re(ga, DragChoice::D1, re1);
        rows.push(Row::new(format!("settling_d1_Ga{ga}"), "Re_t (eq. 9, phi = 0)", m1, re1, 0.01 * re1));
    }
    rows.extend(stokes_transient_rows());
    rows
}

/// Error of the Stokes transient at t = 2τ for Δt = τ/k.
pub fn stokes_transient_error(k: f64) -> f64 {
    let ga = 1.0;
    let p = settling_params(ga, DragChoice::Stokes, true);
    let (re_tau, d, beta) = (p.domain.re_tau, p.physics.d_p, p.physics.beta);
    let tau = (beta + 0.5) * d * d * re_tau / 18.0;
    let w = ga * ga / 18.0 / (re_tau * d);
    let s = settle(&p, tau / k, 2.0 * tau, 10.0 * d + 3.0 * w * tau);
    let (t, v) = *s.last().unwrap();
    (v - w * (1.0 - (-t / tau).exp())).abs() / w
}

pub fn stokes_transient_rows() -> Vec<Row> {
    let ks = [10.0, 20.0, 40.0, 80.0];
    let errs: Vec<f64> = ks.iter().map(|k| stokes_transient_error(*k)).collect();
    // 2e-3 at Δt = τ/10: a second-order error constant of ~0.1 (measured 1.16e-3)
    let mut rows =
        vec![Row::new("settling_stokes_transient_dt_tau/10", "|v - v_exact|/w at t = 2 tau", errs[0], 0.0, 2e-3)];
    // error ∝ Δt^p: second order within ±0.1
    rows.push(Row::new("settling_stokes_transient_order", "order in dt", -fit_slope(&ks, &errs), 2.0, 0.1));
    rows
}
