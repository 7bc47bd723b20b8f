//! A sphere resting on the bottom wall under a steady tangential load, against the closed
//! form of eq. 35's viscous branch (docs/physics.md D20).
//!
//! The load is the undisturbed-flow force of eq. 8 in fluid at rest, F = G_x V_p (no drag, lift
//! or added mass), at a fifth of Coulomb's limit μ_c F_n (F_n the submerged weight), so the
//! contact stays in the viscous branch F_t = −η_t s with η_t = η_n of the wall contact
//! (eq. 32) and s the slip of the contact point. Then
//! ds/dt = F/m − η_t s (1/m + r²/I) (the rotational term only with eq. 7), i.e.
//! s(t) = s_∞ (1 − e^(−t/τ_s)), s_∞ = F/(η_t (1 + m r²/I)), τ_s = m/(η_t (1 + m r²/I)):
//! without rotation s_∞ = F/η_t, with it F/(3.5 η_t) for a solid sphere. The tangential
//! update of the impulse scheme is trapezoidal in the slip, so both the steady slip and the
//! transient converge at second order in Δt.

use super::{Row, fit_slope};
use crate::contact::damping_ratio;
use crate::params::{Coupling, DragChoice, ParticleParams, Preset, contact_time, volume};
use crate::particles::Particles;
use crate::solver::{Dem, FluidSource};
use schemas::Forcing;

/// The sliding sphere's parameters: EL3's particle and contact constants, F_un and the body
/// force only, the load F = 0.2 μ_c F_n, Δt = t_c/`steps` of the wall contact.
fn sliding_params(rotation: bool, steps: f64) -> (ParticleParams, f64) {
    let mut p = ParticleParams::default();
    p.model.preset = Preset::EL3;
    p.model.coupling = Coupling::OneWay;
    p.model.drag = Some(DragChoice::None);
    (p.model.undisturbed, p.model.lift, p.model.added_mass, p.model.body) =
        (Some(true), Some(false), Some(false), Some(true));
    (p.model.tangential, p.model.rotation, p.model.hydro_torque, p.model.rolling) =
        (Some(true), Some(rotation), Some(false), Some(false));
    p.bed.n_particles = Some(0);
    let d = p.physics.d_p;
    let l = 12.0 * d;
    (p.domain.lx, p.domain.ly, p.domain.lz) = (l, l, l);
    let f_n = volume(d) / (p.physics.shields * d); // the submerged weight (params::body_force)
    let load = 0.2 * p.collision.mu_c * f_n;
    p.domain.forcing = Forcing::PressureGradient { g: [load / volume(d), 0.0, 0.0] };
    let m = p.physics.beta * volume(d);
    p.time.dt = Some(contact_time(m, p.collision.k_c, p.collision.e_n) / steps);
    p.time.min_steps_per_contact = 1.0;
    p.time.max_dashpot = 2.0;
    (p, load)
}

/// The closed form's (s_∞, τ_s) of the sliding sphere (module doc).
fn closed_form(rotation: bool, steps: f64) -> (f64, f64) {
    let (p, load) = sliding_params(rotation, steps);
    let cfg = p.validate().expect("valid sliding parameters");
    let d = cfg.d_p;
    let (r, m) = (0.5 * d, cfg.beta * volume(d));
    let inertia = 0.1 * m * d * d;
    let eta = 2.0 * damping_ratio(cfg.e_n_wall) * (cfg.k_c * m).sqrt();
    let c = 1.0 + if rotation { m * r * r / inertia } else { 0.0 };
    (load / (eta * c), m / (eta * c))
}

/// The slip s(t) of the contact point, sampled every step for `t_end`.
fn slide(rotation: bool, steps: f64, t_end: f64) -> Vec<(f64, f64)> {
    let (p, _) = sliding_params(rotation, steps);
    let cfg = p.validate().expect("valid sliding parameters");
    let d = cfg.d_p;
    let r = 0.5 * d;
    let dt = cfg.dt;
    let f_n = volume(d) / (cfg.shields * d);
    let mut parts = Particles::default();
    // at the equilibrium overlap, so that the normal contact starts at rest
    parts.push([0.5 * cfg.bounds.lx, 0.5 * cfg.bounds.ly, cfg.bounds.z0 + r - f_n / cfg.k_c], d, cfg.beta, false);
    let mut dem = Dem::new(cfg, parts).expect("sliding set-up");
    let mut out = vec![(0.0, 0.0)];
    for _ in 0..(t_end / dt).round() as usize {
        dem.step(dt, &FluidSource::Quiescent).expect("sliding step");
        let (v, w) = (dem.particles().v[0], dem.particles().omega[0]);
        out.push((dem.time, v[0] - r * w[1]));
    }
    out
}

/// Steady slip after 40 τ_s at 10, 20 and 40 steps per contact, with and without rotation
/// (tolerance 1 %; the trapezoidal slip update's steady state is exact, so the rows show
/// round-off), and the order of the transient's error, max_n |s_n − s(t_n)|/s_∞ over the
/// step ends of 10 τ_s, at 20–160 steps per contact (≥ 1.8: second order; τ_s is only
/// 0.42 t_c without rotation and 0.12 t_c with it, so coarser steps are not yet asymptotic).
pub fn sliding_rows() -> Vec<Row> {
    let mut rows = Vec::new();
    for rotation in [false, true] {
        let name = if rotation { "sliding_rolling" } else { "sliding" };
        for steps in [10.0, 20.0, 40.0] {
            let (s_inf, tau) = closed_form(rotation, steps);
            let hist = slide(rotation, steps, 40.0 * tau);
            let steady = hist.last().expect("samples").1;
            rows.push(Row::new(
                format!("{name}_steps{steps}"),
                "steady slip / (F/(eta_t(1+m r^2/I)))",
                steady / s_inf,
                1.0,
                0.01,
            ));
        }
        let resolutions = [20.0, 40.0, 80.0, 160.0];
        let errs: Vec<f64> = resolutions
            .iter()
            .map(|&steps| {
                let (s_inf, tau) = closed_form(rotation, steps);
                let hist = slide(rotation, steps, 10.0 * tau);
                hist.iter().map(|&(t, s)| (s - s_inf * (1.0 - (-t / tau).exp())).abs() / s_inf).fold(0.0, f64::max)
            })
            .collect();
        let order = -fit_slope(&resolutions, &errs);
        rows.push(Row::new(format!("{name}_transient"), "order of the max slip error over 10 tau_s", order, 2.0, 0.2));
    }
    rows
}
