//! Binary impacts against exact and rigid-body references.
//!
//! * Normal impact, particle–particle and particle–wall: the linear spring–dashpot gives the
//!   restitution e_n and the contact time t_c = √(m_eff(π² + ln² e_n)/k_c) exactly (eq. 32,
//!   docs/physics.md note). Contact onset and release are located by linear interpolation of the
//!   overlap between steps.
//! * Oblique impact on the wall with friction: rigid-body impact theory for a solid sphere
//!   (Maw, Barber & Fawcett 1976; Walton 1993): with ψ = v_t0/(μ J v_n0), sliding throughout
//!   for ψ ≥ 7/2 (v_t1 = v_t0 − μ J v_n0, ω r = (5/2) μ J v_n0) and ending in rolling otherwise
//!   (v_t1 = ω r = (5/7) v_t0). For a rigid contact J = 1 + e; eq. 35 takes μ|F_n|, so J is
//!   ∫|F_n| dt/(m v_n0) of the exact linear contact (1.45 at e_n = 0.3 instead of 1.3).

use super::{Row, dry_params, fit_slope};
use crate::params::{Scheme, contact_time, volume};
use crate::particles::Particles;
use crate::solver::{Dem, FluidSource};

/// Measured restitution and contact time (relative to the exact ones) of a normal impact at
/// `steps` steps per contact with the integration `scheme` (`time.scheme`); `phase` ∈ [0, 1)
/// sets where in a step the contact begins.
pub fn normal_impact(e: f64, steps: f64, wall: bool, phase: f64, scheme: Scheme) -> (f64, f64) {
    let mut p = dry_params(e, 0.0);
    p.time.scheme = scheme;
    p.model.tangential = Some(false);
    p.model.rotation = Some(false);
    let d = p.physics.d_p;
    let m = p.physics.beta * volume(d);
    let tc = if wall { contact_time(m, p.collision.k_c, e) } else { contact_time(0.5 * m, p.collision.k_c, e) };
    let dt = tc / steps;
    p.time.dt = Some(dt);
    p.time.min_steps_per_contact = 1.0;
    p.time.max_dashpot = 2.0; // one contact at a time
    let cfg = p.validate().expect("valid impact parameters");
    let v0 = 1.0;
    let mut parts = Particles::default();
    let zc = 0.5 * cfg.bounds.z1;
    // initial gap so that the first touch is `phase` of a step after the start
    let gap = (1.0 + phase) * dt * v0 * if wall { 1.0 } else { 2.0 };
    if wall {
        parts.push([0.5 * cfg.bounds.lx, 0.5 * cfg.bounds.ly, cfg.bounds.z0 + 0.5 * d + gap], d, cfg.beta, false);
        parts.v[0] = [0.0, 0.0, -v0];
    } else {
        let x0 = 0.5 * cfg.bounds.lx;
        parts.push([x0 - 0.5 * d - 0.5 * gap, 0.5 * cfg.bounds.ly, zc], d, cfg.beta, false);
        parts.push([x0 + 0.5 * d + 0.5 * gap, 0.5 * cfg.bounds.ly, zc], d, cfg.beta, false);
        parts.v[0] = [v0, 0.0, 0.0];
        parts.v[1] = [-v0, 0.0, 0.0];
    }
    let mut dem = Dem::new(cfg, parts).expect("impact set-up");
    let overlap = |dem: &Dem| {
        if wall {
            0.5 * d - (dem.particles().x[0][2] - dem.cfg.bounds.z0)
        } else {
            d - (dem.particles().x[1][0] - dem.particles().x[0][0])
        }
    };
    let (mut t_in, mut t_out) = (None, None);
    let mut prev = overlap(&dem);
    let max_steps = (20.0 * steps) as usize + 20;
    for _ in 0..max_steps {
        let t0 = dem.time;
        dem.step(dt, &FluidSource::None).expect("impact step");
        let now = overlap(&dem);
        if prev <= 0.0 && now > 0.0 && t_in.is_none() {
            t_in = Some(t0 + dt * (-prev) / (now - prev));
        }
        if prev > 0.0 && now <= 0.0 && t_in.is_some() {
            t_out = Some(t0 + dt * prev / (prev - now));
            break;
        }
        prev = now;
    }
    let rel_out = if wall { dem.particles().v[0][2] } else { dem.particles().v[1][0] - dem.particles().v[0][0] };
    let rel_in = if wall { v0 } else { 2.0 * v0 };
    let (t_in, t_out) = (t_in.unwrap_or(f64::NAN), t_out.unwrap_or(f64::NAN));
    (rel_out / rel_in, (t_out - t_in) / tc)
}

/// [`normal_impact`] with the contact beginning at 0, ¼, ½ and ¾ of a step.
fn onset_phases(e: f64, steps: f64, wall: bool, scheme: Scheme) -> Vec<(f64, f64)> {
    [0.0, 0.25, 0.5, 0.75].iter().map(|ph| normal_impact(e, steps, wall, *ph, scheme)).collect()
}

/// Restitution and contact-time rows: within 1 % at 10, 20 and 40 steps per contact, the
/// worst of four onset phases (the contact may begin anywhere in a step), and the order of
/// convergence over 10…80 steps: at least 2, the integrator's order (the matched constants
/// make the in-contact map exact, so what is left is the onset and release, which converge
/// at 2–4).
pub fn restitution_rows() -> Vec<Row> {
    let mut rows = Vec::new();
    for wall in [false, true] {
        let kind = if wall { "wall" } else { "pair" };
        for e in [0.05, 0.3, 0.7, 0.99] {
            let ns = [10.0, 20.0, 40.0, 80.0];
            // per step count: the (restitution, contact time) of the worst phase of each
            let worst: Vec<(f64, f64)> = ns
                .iter()
                .map(|n| {
                    let res = onset_phases(e, *n, wall, Scheme::Impulse);
                    let worst_of = |f: fn(&(f64, f64), f64) -> f64| {
                        res.iter().map(|r| f(r, e)).max_by(|a, b| (a - 1.0).abs().total_cmp(&(b - 1.0).abs()))
                    };
                    (worst_of(|r, e| r.0 / e).unwrap_or(f64::NAN) * e, worst_of(|r, _| r.1).unwrap_or(f64::NAN))
                })
                .collect();
            for (k, &n) in ns[..3].iter().enumerate() {
                let (e_m, t_m) = worst[k];
                rows.push(Row::new(format!("restitution_{kind}_e{e}_n{n}"), "e_n (worst phase)", e_m, e, 0.01 * e));
                rows.push(Row::new(
                    format!("contact_time_{kind}_e{e}_n{n}"),
                    "t_c/t_c_exact (worst phase)",
                    t_m,
                    1.0,
                    0.01,
                ));
            }
            let err_e: Vec<f64> = worst.iter().map(|w| (w.0 / e - 1.0).abs()).collect();
            let err_t: Vec<f64> = worst.iter().map(|w| (w.1 - 1.0).abs()).collect();
            for (what, err) in [("restitution", &err_e), ("contact_time", &err_t)] {
                // errors at round-off carry no order
                let ok: Vec<(f64, f64)> =
                    ns.iter().zip(err.iter()).filter(|(_, e)| **e > 1e-9).map(|(n, e)| (*n, *e)).collect();
                if ok.len() >= 3 {
                    let (x, y): (Vec<f64>, Vec<f64>) = ok.into_iter().unzip();
                    rows.push(Row::at_least(
                        format!("{what}_{kind}_e{e}_order"),
                        "order (≥ 2)",
                        -fit_slope(&x, &y),
                        2.0,
                    ));
                }
            }
        }
    }
    rows
}

/// The velocity-Verlet scheme's restitution (`time.scheme = Scheme::Verlet`, the LAMMPS-like
/// trade of accuracy for one pair pass per step): its dashpot force jumps at onset and
/// release and is sampled at the step ends, so the error is first order in Δt and large at
/// low e_n (89 % at e_n = 0.05, 23 % at 0.3, 0.4 % at 0.99 at 10 steps per contact,
/// VERIFICATION.md). Rows: the order over 10…80 steps per contact, worst onset phase, at
/// least 0.9 (1 expected).
pub fn verlet_restitution_rows() -> Vec<Row> {
    let mut rows = Vec::new();
    let ns = [10.0, 20.0, 40.0, 80.0];
    for wall in [false, true] {
        let kind = if wall { "wall" } else { "pair" };
        for e in [0.05, 0.3, 0.7, 0.99] {
            let worst = |n: &f64| {
                onset_phases(e, *n, wall, Scheme::Verlet).iter().map(|r| (r.0 / e - 1.0).abs()).fold(0.0, f64::max)
            };
            let err: Vec<f64> = ns.iter().map(worst).collect();
            rows.push(Row::at_least(
                format!("restitution_verlet_{kind}_e{e}_order"),
                "order (≥ 0.9; first order at onset)",
                -fit_slope(&ns, &err),
                0.9,
            ));
        }
    }
    rows
}

/// Oblique impact on the bottom wall: returns (v_t1/v_t0, ω r / v_t0, rebound angle tan).
pub fn oblique_impact(tan_in: f64, e: f64, mu: f64, steps: f64) -> (f64, f64, f64) {
    let mut p = dry_params(e, mu);
    p.collision.rolling = 0.0;
    let d = p.physics.d_p;
    let m = p.physics.beta * volume(d);
    let tc = contact_time(m, p.collision.k_c, e);
    let dt = tc / steps;
    p.time.dt = Some(dt);
    p.time.min_steps_per_contact = 1.0;
    p.time.max_dashpot = 2.0; // one contact at a time
    let cfg = p.validate().expect("valid oblique parameters");
    let vn = 1.0;
    let vt = tan_in * vn;
    let mut parts = Particles::default();
    parts.push([0.5 * cfg.bounds.lx, 0.5 * cfg.bounds.ly, cfg.bounds.z0 + 0.5 * d + 0.5 * dt * vn], d, cfg.beta, false);
    parts.v[0] = [vt, 0.0, -vn];
    let mut dem = Dem::new(cfg, parts).expect("oblique set-up");
    let mut touched = false;
    for _ in 0..(20.0 * steps) as usize {
        dem.step(dt, &FluidSource::None).expect("oblique step");
        let gap = dem.particles().x[0][2] - dem.cfg.bounds.z0 - 0.5 * d;
        if gap < 0.0 {
            touched = true;
        } else if touched {
            break;
        }
    }
    let v = dem.particles().v[0];
    let w = dem.particles().omega[0];
    // ω_y > 0 for a sphere sliding in +x on a floor below it
    (v[0] / vt, w[1] * 0.5 * d / vt, v[0] / v[2])
}

/// ∫|F_n| dt / (m v_n0) of the exact linear spring–dashpot contact, from its analytic solution
/// δ(t) = v_n0/ω_d e^(−ζω₀t) sin(ω_d t) (F_n = −m δ''; Simpson's rule on 20 000 intervals).
/// It exceeds 1 + e because the force turns attractive before release; eq. 35 bounds the
/// friction by μ|F_n|, so this is the friction impulse of a contact that slides throughout.
pub fn abs_normal_impulse(e: f64) -> f64 {
    let zeta = crate::contact::damping_ratio(e);
    let (w0, a) = (1.0, zeta);
    let wd = (1.0 - zeta * zeta).sqrt() * w0;
    let tc = std::f64::consts::PI / wd;
    // δ'' for v_n0 = 1, ω₀ = 1
    let acc = |t: f64| {
        let (s, c) = ((wd * t).sin(), (wd * t).cos());
        (-a * t).exp() * ((a * a - wd * wd) / wd * s - 2.0 * a * c)
    };
    let n = 20_000;
    let h = tc / n as f64;
    (0..=n)
        .map(|k| {
            let wgt = if k == 0 || k == n {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            wgt * acc(k as f64 * h).abs()
        })
        .sum::<f64>()
        * h
        / 3.0
}

/// Rigid-body theory for the same impact with friction impulse μ ∫|F_n| dt
/// ([`abs_normal_impulse`]): (v_t1/v_t0, ω r / v_t0, tan of the rebound angle).
pub fn rigid_body(tan_in: f64, e: f64, mu: f64) -> (f64, f64, f64) {
    let psi = tan_in / (mu * abs_normal_impulse(e));
    let (vt1, wr) = if psi >= 3.5 { (1.0 - 1.0 / psi, 2.5 / psi) } else { (5.0 / 7.0, 5.0 / 7.0) };
    (vt1, wr, vt1 * tan_in / e)
}

pub fn oblique_rows() -> Vec<Row> {
    let (e, mu) = (0.3, 0.4);
    let mut rows = Vec::new();
    for tan_in in [0.25, 0.5, 1.0, 3.0, 5.0, 10.0] {
        let m = oblique_impact(tan_in, e, mu, 100.0);
        let r = rigid_body(tan_in, e, mu);
        let psi = tan_in / (mu * abs_normal_impulse(e));
        let regime = if psi >= 3.5 { "sliding" } else { "rolling" };
        // Tolerance 1 % of v_t0 (2 % within 1 of the regime change at ψ = 7/2): at 100 steps
        // per contact the discretisation is ~1e-4; in the rolling regime the viscous stick
        // (η_t = η_n) leaves a residual slip of order e^(−7ζπ) at release.
        let tol = if (psi - 3.5).abs() < 1.0 { 0.02 } else { 0.01 };
        let case = format!("oblique_{regime}_tan{tan_in}");
        rows.push(Row::new(case.clone(), "v_t1/v_t0", m.0, r.0, tol));
        rows.push(Row::new(case.clone(), "omega r/v_t0", m.1, r.1, tol));
        rows.push(Row::new(case, "tan rebound angle", m.2, r.2, tol * r.2.abs().max(1.0)));
    }
    rows
}
