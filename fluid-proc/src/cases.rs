//! The verification cases of docs/validation.md ("Fluid (SEM)"), as functions returning measured
//! numbers; `verify` and the tests compare them with the references.

use crate::error::FluidError;
use crate::params::{CoupledDilatation, Domain, FluidParams, Forcing, Initial, SolverKind, Splitting, WallBc};
use crate::pcg::SolveReport;
use crate::reference;
use crate::solver::{FeedbackInput, FluidSolver, Vec3};
use std::f64::consts::PI;

fn solver(p: FluidParams) -> Result<FluidSolver, FluidError> {
    FluidSolver::new(p.validate()?)
}

/// Max nodal |a − b| over the components given.
fn max_err(a: &Vec3, b: &Vec3, comps: usize) -> f64 {
    (0..comps).map(|c| a[c].iter().zip(&b[c]).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)).fold(0.0, f64::max)
}

/// Least-squares slope of log(err) against log(h): the order of convergence.
pub fn fitted_slope(h: &[f64], err: &[f64]) -> f64 {
    let x: Vec<f64> = h.iter().map(|v| v.ln()).collect();
    let y: Vec<f64> = err.iter().map(|v| v.ln()).collect();
    linear_slope(&x, &y)
}

/// Least-squares slope of y against x.
pub fn linear_slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    sxy / sxx
}

/// Laminar channel driven by G = 1 from rest to the steady state: max |u − u_exact| /
/// max u_exact. `top` = no_slip (closed) or free_slip (open channel); z elements stretched.
pub fn laminar_channel(order: usize, top: WallBc, steps: usize) -> Result<f64, FluidError> {
    laminar_channel_split(order, top, steps, Splitting::PnPn)
}

/// [`laminar_channel`] with the given splitting.
pub fn laminar_channel_split(order: usize, top: WallBc, steps: usize, splitting: Splitting) -> Result<f64, FluidError> {
    let p = FluidParams {
        splitting,
        domain: Domain {
            lx: 2.0,
            ly: 1.0,
            lz: 1.0,
            re_tau: 1.0,
            forcing: Forcing::PressureGradient { g: [1.0, 0.0, 0.0] },
        },
        ex: 2,
        ey: 1,
        ez: 3,
        order,
        z_stretch: 1.5,
        bottom: WallBc::NoSlip,
        top,
        bdf_order: 2,
        initial: Initial::Rest,
        ..Default::default()
    };
    let mut s = solver(p)?;
    let cfg = s.cfg.clone();
    for _ in 0..steps {
        s.advance(0.05, None)?;
    }
    let exact = s.ops.mesh.sample(|_, _, z| crate::init::laminar_u(&cfg, z));
    let umax = exact.iter().cloned().fold(0.0, f64::max);
    let u = &s.state.u;
    let err = (0..s.n()).map(|q| (u[0][q] - exact[q]).abs().max(u[1][q].abs()).max(u[2][q].abs())).fold(0.0, f64::max);
    Ok(err / umax)
}

/// A 2-D periodic flow in x–y, uniform in z between free-slip walls.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Flow2d {
    /// Taylor–Green, u = −cos x sin y F, v = sin x cos y F, F = e^{−2νt}, ν = 1/20.
    TaylorGreen,
    /// Walsh's eddies with translation (Nek5000 eddy_uv): ν = 1/20, u0 = 1, v0 = 0.3.
    Eddy,
}

impl Flow2d {
    pub fn nu(self) -> f64 {
        0.05
    }
    pub fn exact(self, x: f64, y: f64, t: f64) -> [f64; 2] {
        match self {
            Flow2d::TaylorGreen => {
                let f = (-2.0 * self.nu() * t).exp();
                [-x.cos() * y.sin() * f, x.sin() * y.cos() * f]
            }
            Flow2d::Eddy => reference::eddy_uv(x, y, t),
        }
    }
}

/// Max velocity error at `t_end` of a 2-D flow on E × E × 1 elements of order N with BDFk,
/// step dt and the given splitting.
#[allow(clippy::too_many_arguments)]
pub fn flow2d_error(
    flow: Flow2d,
    order: usize,
    el: usize,
    bdf: usize,
    dt: f64,
    t_end: f64,
    dealias: bool,
    splitting: Splitting,
) -> Result<f64, FluidError> {
    let p = FluidParams {
        splitting,
        domain: Domain {
            lx: 2.0 * PI,
            ly: 2.0 * PI,
            lz: 1.0,
            re_tau: 1.0 / flow.nu(),
            forcing: Forcing::PressureGradient { g: [0.0; 3] },
        },
        ex: el,
        ey: el,
        ez: 1,
        order,
        bottom: WallBc::FreeSlip,
        top: WallBc::FreeSlip,
        bdf_order: bdf,
        dealias,
        initial: Initial::Rest,
        cfl_max: 0.8,
        ..Default::default()
    };
    let mut s = solver(p)?;
    let m = s.ops.mesh.clone();
    let field = |t: f64| -> Vec3 {
        [m.sample(|x, y, _| flow.exact(x, y, t)[0]), m.sample(|x, y, _| flow.exact(x, y, t)[1]), vec![0.0; m.n_nodes()]]
    };
    // exact start-up: the history u^{n−1}, u^{n−2} and their convective terms from the
    // exact solution, so that BDFk/EXTk runs at order k from the first step
    let times: Vec<f64> = (0..bdf).map(|j| -(j as f64) * dt).collect();
    s.set_history(&times, times.iter().map(|&t| field(t)).collect())?;
    let steps = (t_end / dt).round() as usize;
    for _ in 0..steps {
        s.advance(dt, None)?;
    }
    Ok(max_err(&s.state.u, &field(s.state.t), 2))
}

/// Orr–Sommerfeld (plane Poiseuille, Re = 7500, α = 1): growth rate of the perturbation
/// energy between t1 and t2, from the eigenfunction of `re7500.dat`.
pub fn orr_sommerfeld_growth(order: usize, ex: usize, ez: usize, dt: f64, t1: f64, t2: f64) -> Result<f64, FluidError> {
    let re = 7500.0;
    let p = FluidParams {
        domain: Domain {
            lx: 2.0 * PI,
            ly: 1.0,
            lz: 2.0,
            re_tau: re,
            forcing: Forcing::PressureGradient { g: [2.0 / re, 0.0, 0.0] },
        },
        ex,
        ey: 1,
        ez,
        order,
        bottom: WallBc::NoSlip,
        top: WallBc::NoSlip,
        bdf_order: 3,
        dealias: true,
        initial: Initial::Rest,
        cfl_max: 0.8,
        ..Default::default()
    };
    let mut s = solver(p)?;
    let m = s.ops.mesh.clone();
    let os = reference::OsEigenfunction::load();
    let eps = 1e-5;
    let base = m.sample(|_, _, z| z * (2.0 - z));
    let u0 = [
        m.sample(|x, _, z| {
            let (ur, ui, _, _) = os.at(z);
            z * (2.0 - z) + eps * (ur * x.cos() - ui * x.sin())
        }),
        vec![0.0; m.n_nodes()],
        m.sample(|x, _, z| {
            let (_, _, vr, vi) = os.at(z);
            eps * (vr * x.cos() - vi * x.sin())
        }),
    ];
    s.set_history(&[0.0], vec![u0])?;
    let energy = |s: &FluidSolver| {
        let u = &s.state.u;
        let e: Vec<f64> = (0..s.n()).map(|q| (u[0][q] - base[q]).powi(2) + u[1][q].powi(2) + u[2][q].powi(2)).collect();
        s.ops.mesh.integrate(&e)
    };
    let n1 = (t1 / dt).round() as usize;
    let n2 = (t2 / dt).round() as usize;
    let mut e1 = 0.0;
    for step in 1..=n2 {
        s.advance(dt, None)?;
        if step == n1 {
            e1 = energy(&s);
        }
    }
    let e2 = energy(&s);
    Ok((e2 / e1).ln() / (2.0 * (n2 - n1) as f64 * dt))
}

/// Manufactured volume fraction φ_f = 1 − 2b − b sin x (1 − cos t) ∈ [1 − 4b, 1 − 2b]
/// (eq. 42; ∫φ_f dV is conserved, as it must be in a closed box), no forcing, free-slip
/// walls: returns (max |∇·u − Q| / max |Q|, max |u − u_exact| / max |u_exact|) at t_end,
/// where u_exact(x, t) = (C(t) − b cos x sin t)/φ_f solves ∂φ_f/∂t + ∂(φ_f u)/∂x = 0 with
/// zero mean momentum (the 1-D flow is irrotational, so the pressure balances the rest;
/// C(t) from ⟨u⟩ = 0).
pub fn divergence_constraint(order: usize, el: usize, dt: f64, t_end: f64) -> Result<(f64, f64), FluidError> {
    let r = divergence_case(order, el, dt, t_end, Splitting::PnPn, SolverKind::Fdm, CoupledDilatation::BackwardEuler)?;
    Ok((r.div_exact, r.u_error))
}

/// The measurements of [`divergence_case`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DivergenceReport {
    /// The residual against Q of the exact φ_f and the computed u at t_end, relative to
    /// max |Q| ([`FluidSolver::divergence_residual`]: nodal for PN–PN, GL-projected for
    /// PN–PN−2).
    pub div_exact: f64,
    /// The largest step residual ([`crate::FluidStepStats::div_residual`], against the Q of the
    /// step) over the run, relative to max |Q| at t_end.
    pub div_step: f64,
    /// max |u − u_exact| / max |u_exact| at t_end.
    pub u_error: f64,
    /// ∂p/∂x and Du/Dt as the particles get them ([`FluidSolver::pressure_gradient`],
    /// [`FluidSolver::material_acceleration`]) against the exact flow's, max-norm relative.
    pub grad_p_error: f64,
    pub du_dt_error: f64,
    /// The pressure solve: the largest iteration count and residual over the steps.
    pub pressure: SolveReport,
    /// Wall-clock seconds per step.
    pub seconds_per_step: f64,
}

/// The manufactured φ_f case of [`divergence_constraint`] with the given splitting and
/// linear solver.
pub fn divergence_case(
    order: usize,
    el: usize,
    dt: f64,
    t_end: f64,
    splitting: Splitting,
    solver_kind: SolverKind,
    coupled_dilatation: CoupledDilatation,
) -> Result<DivergenceReport, FluidError> {
    let a = 0.1;
    let p = FluidParams {
        domain: Domain {
            lx: 2.0 * PI,
            ly: 1.0,
            lz: 1.0,
            re_tau: 10.0,
            forcing: Forcing::PressureGradient { g: [0.0; 3] },
        },
        ex: el,
        ey: 1,
        ez: 1,
        order,
        bottom: WallBc::FreeSlip,
        top: WallBc::FreeSlip,
        bdf_order: 3,
        source_order: 3,
        dealias: false,
        initial: Initial::Rest,
        splitting,
        solver: solver_kind,
        coupled_dilatation,
        ..Default::default()
    };
    let nu = 1.0 / p.domain.re_tau;
    let mut s = solver(p)?;
    let m = s.ops.mesh.clone();
    let n = m.n_nodes();
    let phi = |x: f64, t: f64| 1.0 - 2.0 * a - a * x.sin() * (1.0 - t.cos());
    let zero = vec![0.0; n];
    let steps = (t_end / dt).round() as usize;
    let (mut div_step, mut pressure) = (0.0, SolveReport::default());
    let clock = std::time::Instant::now();
    for _ in 0..steps {
        let t = s.state.t + dt;
        let phi_f = m.sample(|x, _, _| phi(x, t));
        let st = s.advance(dt, Some(FeedbackInput { phi_f: &phi_f, f_pf: [&zero, &zero, &zero] }))?;
        div_step = f64::max(div_step, st.div_residual);
        pressure.iterations = pressure.iterations.max(st.pressure.iterations);
        pressure.residual = pressure.residual.max(st.pressure.residual);
    }
    let seconds_per_step = clock.elapsed().as_secs_f64() / steps.max(1) as f64;
    let t = s.state.t;
    // C(t) = −a sin t ⟨cos x/φ⟩/⟨1/φ⟩ by the periodic trapezoid rule (spectral accuracy)
    let c_of = |t: f64| {
        let nq = 4096;
        let (mut s1, mut s2) = (0.0, 0.0);
        for i in 0..nq {
            let x = 2.0 * PI * i as f64 / nq as f64;
            s1 += x.cos() / phi(x, t);
            s2 += 1.0 / phi(x, t);
        }
        a * t.sin() * s1 / s2
    };
    let c = c_of(t);
    let u_at = |x: f64, c: f64, t: f64| (c - a * x.cos() * t.sin()) / phi(x, t);
    let exact = m.sample(|x, _, _| u_at(x, c, t));
    let uerr = s.state.u[0].iter().zip(&exact).map(|(u, e)| (u - e).abs()).fold(0.0, f64::max);
    let umax = exact.iter().map(|v| v.abs()).fold(0.0, f64::max);
    // Du/Dt = ∂u/∂t + u ∂u/∂x and ∂p/∂x = −Du/Dt + ν ∂²u/∂x² of the exact flow (central
    // differences of step 1e-4: error ~1e-8, far below the temporal errors measured)
    let e = 1e-4;
    let (cm, cp) = (c_of(t - e), c_of(t + e));
    let (mut dudt, mut gp) = (vec![0.0; n], vec![0.0; n]);
    for q in 0..n {
        let [x, _, _] = m.coords(q);
        let u = u_at(x, c, t);
        let ut = (u_at(x, cp, t + e) - u_at(x, cm, t - e)) / (2.0 * e);
        let (ul, ur) = (u_at(x - e, c, t), u_at(x + e, c, t));
        let ux = (ur - ul) / (2.0 * e);
        let uxx = (ur - 2.0 * u + ul) / (e * e);
        dudt[q] = ut + u * ux;
        gp[q] = -dudt[q] + nu * uxx;
    }
    let rel = |a: &[f64], e: &[f64]| {
        let d = a.iter().zip(e).map(|(a, e)| (a - e).abs()).fold(0.0, f64::max);
        d / e.iter().map(|v| v.abs()).fold(0.0, f64::max)
    };
    let grad_p_error = rel(&s.pressure_gradient()[0], &gp);
    let du_dt_error = rel(&s.material_acceleration()[0], &dudt);
    // Q from the exact φ_f and the computed u: −(∂φ/∂t + u ∂φ/∂x)/φ
    let qv: Vec<f64> = (0..n)
        .map(|p| {
            let [x, _, _] = m.coords(p);
            let dphidt = -a * x.sin() * t.sin();
            let dphidx = -a * x.cos() * (1.0 - t.cos());
            -(dphidt + s.state.u[0][p] * dphidx) / phi(x, t)
        })
        .collect();
    let qmax = qv.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let res = s.divergence_residual(Some(&qv));
    Ok(DivergenceReport {
        div_exact: res / qmax,
        div_step: div_step / qmax,
        u_error: uerr / umax,
        grad_p_error,
        du_dt_error,
        pressure,
        seconds_per_step,
    })
}
