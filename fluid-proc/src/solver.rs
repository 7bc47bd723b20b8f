//! The time stepper: BDFk/EXTk with the PN–PN splitting (high-order pressure boundary
//! condition; below) or the PN–PN−2 splitting (`splitting = pn_pn2`: GL pressure of order
//! N − 2, incremental pressure correction, D u = Q̃ to the solver tolerance; see
//! [`crate::pnpn2`] and `FluidSolver::pn_pn2`) for the volume-filtered Navier–Stokes
//! equations (eqs. 42–43; docs/physics.md):
//!
//!   ∇·u = Q := −(1/φ_f) Dφ_f/Dt,   ∂u/∂t + (u·∇)u = G − ∇p + ν∇²u + f_pf/φ_f.
//!
//! One step t_n → t_{n+1} (Tomboulides, Lee & Orszag 1997; Karniadakis, Israeli & Orszag
//! 1991), with BDF coefficients c_j (∂u/∂t ≈ Σ c_j u^{n+1−j}) and EXT coefficients e_j:
//! 1. F* = Σ e_j N(u^{n−j}) + G + f_pf/φ_f, N(u) = −(u·∇)u (optionally 3/2 over-integrated);
//!    H = −Σ_{j≥1} c_j u^{n+1−j}; u* = Σ e_j u^{n−j}.
//! 2. R = F* + H − ν ∇×∇×u* + ν∇Q (ν∇²u = ν∇Q − ν∇×ω). Pressure, weak form with the
//!    Neumann condition n·∇p = n·R built in (n·u^{n+1} = 0 on both walls):
//!    (∇q, ∇p) = (∇q, R) + c_0 (q, Q).
//! 3. Velocity: (c_0 W + ν K) u^{n+1} = W (F* + H − ∇p), with the wall conditions.
//!
//! Q uses Dφ_f/Dt of order m = `source_order` (default 1): (φ_f^{n+1} − φ_f^n)/Δt +
//! u^n·∇φ_f^{n+1}; for m > 1 the BDFm formula of φ_f and the EXTm velocity. Q is an explicit
//! source whose response is O(1) per step whatever Δt: the projection turns u·∇φ_f/φ_f into
//! a velocity of the same size, and the pressure c_0 Q moves the light particles of a bed by
//! an amount ∝ Q, hence ∂φ_f/∂t ∝ Q. With the EXT3 weights (3, −3, 1) on u or the BDF3
//! history (−3, 3/2, −1/3) on φ_f these per-step loops grow on the mesh-scale φ_f of a packed
//! bed (two-way runs blew up in 20–40 steps for any Δt); with m = 1 they do not. The price is
//! an O(Δt) error in Q alone.

use crate::bdf::{bdf, ext};
use crate::dealias::Dealias;
use crate::error::FluidError;
use crate::fdm::{Fdm, ZDirichlet};
use crate::ops::Ops;
use crate::params::{CoupledDilatation, FluidConfig, Forcing, SolverKind, Splitting, WallBc};
use crate::pcg::{self, SolveReport};
use crate::pnpn2::PnPn2;
use rayon::prelude::*;
use schemas::ParamError;
use std::sync::Arc;

pub type Vec3 = [Vec<f64>; 3];

/// The two-way coupling input of one step, at the nodes: φ_f = 1 − φ and f_pf (eq. 44).
#[derive(Debug, Clone, Copy)]
pub struct FeedbackInput<'a> {
    pub phi_f: &'a [f64],
    pub f_pf: [&'a [f64]; 3],
}

/// Diagnostics of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FluidStepStats {
    /// CFL number of the step (of the explicit convection velocity u^n).
    pub cfl: f64,
    /// The eq. 42 residual (Q = 0 for one-way): PN–PN, max |∇·u^{n+1} − Q^{n+1}| over the
    /// nodes; PN–PN−2, max |(D u^{n+1} − Q̃)_i| / w_i over the GL pressure nodes (the nodal
    /// values of the P_{N−2} projection of ∇·u − Q + ⟨Q⟩; [`PnPn2::residual`]).
    pub div_residual: f64,
    /// ½ ∫ |u|² dV.
    pub kinetic_energy: f64,
    /// (1/V) ∫ u dV.
    pub bulk_velocity: f64,
    /// Mean bed shear stress ν ⟨∂u/∂z⟩ at z0.
    pub wall_shear: f64,
    /// Pressure solve: iterations (0 for the direct FDM of PN–PN) and relative residual.
    pub pressure: SolveReport,
    /// Largest velocity-solve iteration count (0 for FDM).
    pub velocity_iterations: usize,
    /// Effective driving G_x (constant, or adjusted for a constant flow rate).
    pub g_x: f64,
}

/// The full state that determines the future: restart from it ≡ uninterrupted run.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub step: u64,
    pub t: f64,
    pub u: Vec3,
    /// The pressure: at the GLL nodes (PN–PN) or the GL nodes of order N − 2 (PN–PN−2).
    pub p: Vec<f64>,
    /// u^{n−1}, u^{n−2} (newest first).
    pub u_hist: Vec<Vec3>,
    /// N(u^{n−1}), N(u^{n−2}).
    pub conv_hist: Vec<Vec3>,
    /// t_{n−1}, t_{n−2}.
    pub t_hist: Vec<f64>,
    /// φ_f^n, φ_f^{n−1}, … (two-way coupling only).
    pub phi_hist: Vec<Vec<f64>>,
    /// χ of the last step: p + χ is the pressure whose response to the imposed dilatation
    /// is backward Euler's ([`CoupledDilatation`]); empty when it is zero (one-way, BDF1,
    /// or `coupled_dilatation = bdf`).
    pub chi: Vec<f64>,
    /// The driving force G of the last step.
    pub g_eff: [f64; 3],
}

/// The SEM fluid solver.
pub struct FluidSolver {
    pub cfg: FluidConfig,
    pub ops: Ops,
    fdm_p: Fdm,
    fdm_uv: Fdm,
    fdm_w: Fdm,
    bc_uv: ZDirichlet,
    bc_w: ZDirichlet,
    diag_k: Option<Vec<f64>>,
    /// The PN–PN−2 operators (splitting = pn_pn2).
    pn2: Option<PnPn2>,
    dealias: Option<Dealias>,
    pool: Arc<rayon::ThreadPool>,
    pub state: State,
    /// Cached Stokes response to a unit G_x (constant flow rate), keyed by c_0.
    flow_green: Option<(f64, Vec<f64>)>,
    pub last: FluidStepStats,
}

impl std::fmt::Debug for FluidSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FluidSolver").field("dims", &self.ops.mesh.dims()).field("step", &self.state.step).finish()
    }
}

fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    y.par_iter_mut().zip(x.par_iter()).for_each(|(y, x)| *y += a * x);
}

fn zeros3(n: usize) -> Vec3 {
    [vec![0.0; n], vec![0.0; n], vec![0.0; n]]
}

/// The result of the pressure–velocity steps of one splitting.
struct Projected {
    u_new: Vec3,
    u_old: Vec3,
    p: Vec<f64>,
    pressure: SolveReport,
    velocity_iterations: usize,
}

impl FluidSolver {
    /// A solver at t = 0 with the configured initial condition (`field` starts at rest; the
    /// shell then calls [`set_initial_velocity`](Self::set_initial_velocity)).
    pub fn new(cfg: FluidConfig) -> Result<Self, FluidError> {
        let threads = cfg.params.threads;
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| {
            FluidError::Param(schemas::ParamError::new("fluid.threads", threads, format!("a pool that can start: {e}")))
        })?;
        let pool = Arc::new(pool);
        let mesh = cfg.mesh();
        let bc_uv = [cfg.params.bottom == WallBc::NoSlip, cfg.params.top == WallBc::NoSlip];
        let bc_w = [true, true];
        let (fdm_p, fdm_uv, fdm_w) = pool.install(|| -> Result<_, FluidError> {
            Ok((
                Fdm::new(&mesh, [false, false], threads)?,
                Fdm::new(&mesh, bc_uv, threads)?,
                Fdm::new(&mesh, bc_w, threads)?,
            ))
        })?;
        let pn2 = match cfg.params.splitting {
            Splitting::PnPn => None,
            Splitting::PnPn2 => {
                let fdm = cfg.params.solver == SolverKind::Fdm;
                Some(pool.install(|| PnPn2::new(&mesh, bc_uv, fdm, threads))?)
            }
        };
        let n_p = pn2.as_ref().map_or(mesh.n_nodes(), PnPn2::n_p);
        let u = crate::init::initial_velocity(&cfg, &mesh);
        let ops = Ops::new(mesh);
        let diag_k = (cfg.params.solver == SolverKind::Pcg).then(|| ops.stiffness_diagonal());
        let dealias = cfg.params.dealias.then(|| Dealias::new(&ops.mesh));
        let g_eff = match cfg.params.domain.forcing {
            Forcing::PressureGradient { g } => g,
            Forcing::FlowRate { .. } => [0.0; 3],
        };
        let state = State {
            step: 0,
            t: 0.0,
            u,
            p: vec![0.0; n_p],
            u_hist: vec![],
            conv_hist: vec![],
            t_hist: vec![],
            phi_hist: vec![],
            chi: vec![],
            g_eff,
        };
        let mut s = Self {
            cfg,
            ops,
            fdm_p,
            fdm_uv,
            fdm_w,
            bc_uv,
            bc_w,
            diag_k,
            pn2,
            dealias,
            pool,
            state,
            flow_green: None,
            last: FluidStepStats::default(),
        };
        s.state.p = s.install(|| s.instantaneous_pressure());
        Ok(s)
    }

    /// Replaces the velocity of a solver that has not stepped (the `field` initial condition)
    /// and recomputes the initial pressure from it.
    pub fn set_initial_velocity(&mut self, u: Vec3) -> Result<(), FluidError> {
        let n = self.n();
        if self.state.step != 0 || !self.state.u_hist.is_empty() {
            return Err(ParamError::new(
                "fluid.initial",
                format!("set at step {}", self.state.step),
                "before the first step",
            )
            .into());
        }
        for (c, comp) in u.iter().enumerate() {
            if comp.len() != n {
                return Err(FluidError::InputLength { field: "initial velocity", len: comp.len(), expected: n });
            }
            if let Some(q) = comp.iter().position(|v| !v.is_finite()) {
                return Err(ParamError::new(
                    "fluid.initial.path",
                    format!("velocity[{c}] = {} at node {q}", comp[q]),
                    "a finite recorded velocity",
                )
                .into());
            }
        }
        self.state.u = u;
        self.state.p = self.install(|| self.instantaneous_pressure());
        Ok(())
    }

    /// The pressure of the current velocity without time history (for the initial state):
    /// (∇q, ∇p) = (∇q, N(u) + G − ν∇×∇×u), the divergence of the momentum equation with
    /// ∂(∇·u)/∂t = 0 and its normal component on the walls. PN–PN−2: the discrete
    /// counterpart, D ∂u/∂t = 0 with B ∂u/∂t = B (N(u) + G) − νK u + Dᵀ p (masked), i.e.
    /// E p = −D B⁻¹ (B (N(u) + G) − νK u).
    fn instantaneous_pressure(&self) -> Vec<f64> {
        if let Some(pn2) = &self.pn2 {
            return self.instantaneous_pressure_pn2(pn2);
        }
        let n = self.n();
        let mut r = self.convective(&self.state.u);
        let mut tmp = vec![0.0; n];
        let mut om = zeros3(n);
        self.ops.curl(&self.state.u, &mut om, &mut tmp);
        let mut cc = zeros3(n);
        self.ops.curl(&om, &mut cc, &mut tmp);
        for d in 0..3 {
            let g = self.state.g_eff[d];
            r[d].par_iter_mut().zip(cc[d].par_iter()).for_each(|(r, c)| *r += g - self.cfg.nu * c);
        }
        let mut rhs = vec![0.0; n];
        self.ops.weak_div(&r, &mut rhs, &mut tmp);
        let mut p = vec![0.0; n];
        self.helmholtz_solve([false, false], &mut rhs, 0.0, 1.0, &mut p, &mut tmp);
        p
    }

    fn instantaneous_pressure_pn2(&self, pn2: &PnPn2) -> Vec<f64> {
        let n = self.n();
        let mut r = self.convective(&self.state.u);
        let mut ku = vec![0.0; n];
        let mut tmp = vec![0.0; n];
        for d in 0..3 {
            let g = self.state.g_eff[d];
            r[d].par_iter_mut().for_each(|r| *r += g);
            self.ops.mul_mass(&mut r[d], None);
            self.ops.helmholtz(&self.state.u[d], 0.0, self.cfg.nu, &mut ku, &mut tmp);
            r[d].par_iter_mut().zip(ku.par_iter().zip(pn2.inv_mass(d).par_iter())).for_each(|(r, (k, b))| {
                *r = b * (*r - k);
            });
        }
        let f: Vec<f64> = pn2.div(&r).iter().map(|v| -v).collect();
        pn2.solve(&f, self.cfg.params.pcg_tol, self.cfg.params.pcg_max_iter).0
    }

    pub fn n(&self) -> usize {
        self.ops.n()
    }

    /// Unknowns of the pressure: the GLL nodes (PN–PN) or the GL nodes (PN–PN−2).
    pub fn n_pressure(&self) -> usize {
        self.pn2.as_ref().map_or(self.n(), PnPn2::n_p)
    }

    /// The coupling grid: the unique GLL nodes (nx = Ex N, ny = Ey N, nz = Ez N + 1) with
    /// their assembled 1-D quadrature weights (Σ f w = the GLL quadrature of ∫ f dV).
    pub fn coupling_grid(&self) -> schemas::CouplingGrid {
        self.ops.mesh.coupling_grid()
    }

    /// Run `f` on the solver's thread pool.
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        self.pool.install(f)
    }

    /// Flat node index → (x, y, z).
    pub fn coords(&self, node: usize) -> [f64; 3] {
        self.ops.mesh.coords(node)
    }

    /// CFL number dt Σ_d |u_d|/Δx_d, maximised over the nodes, and where.
    pub fn cfl(&self, dt: f64) -> (f64, usize) {
        let [nx, ny, _] = self.ops.mesh.dims();
        let inv = |d: usize| self.ops.mesh.axes[d].spacing.iter().map(|h| 1.0 / h).collect::<Vec<f64>>();
        let (ix, iy, iz) = (inv(0), inv(1), inv(2));
        let u = &self.state.u;
        // per z plane: (max, node), then the planes in order (deterministic)
        let planes: Vec<(f64, usize)> = (0..self.n() / (nx * ny))
            .into_par_iter()
            .map(|k| {
                let (mut best, mut at) = (0.0, k * nx * ny);
                for j in 0..ny {
                    let row = nx * (j + ny * k);
                    for i in 0..nx {
                        let p = row + i;
                        let c = u[0][p].abs() * ix[i] + u[1][p].abs() * iy[j] + u[2][p].abs() * iz[k];
                        if c > best || c.is_nan() {
                            best = c;
                            at = p;
                        }
                    }
                }
                (best, at)
            })
            .collect();
        let (best, at) = planes.into_iter().fold((0.0, 0), |acc, x| if x.0 > acc.0 || x.0.is_nan() { x } else { acc });
        (best * dt, at)
    }

    /// N(u) = −(u·∇)u at the nodes.
    pub fn convective(&self, u: &Vec3) -> Vec3 {
        if let Some(d) = &self.dealias {
            return d.convective(&self.ops, u);
        }
        let n = self.n();
        let mut out = zeros3(n);
        let mut g = vec![0.0; n];
        for c in 0..3 {
            for d in 0..3 {
                self.ops.deriv(d, &u[c], &mut g);
                out[c].par_iter_mut().zip(g.par_iter().zip(u[d].par_iter())).for_each(|(o, (g, ud))| *o -= ud * g);
            }
        }
        out
    }

    fn helmholtz_solve(
        &self,
        bc: ZDirichlet,
        rhs: &mut [f64],
        h0: f64,
        h1: f64,
        out: &mut [f64],
        tmp: &mut [f64],
    ) -> SolveReport {
        match &self.diag_k {
            None => {
                let fdm = if bc == [false, false] && h0 == 0.0 {
                    &self.fdm_p
                } else if bc == self.bc_w {
                    &self.fdm_w
                } else if bc == self.bc_uv {
                    &self.fdm_uv
                } else {
                    unreachable!("boundary types are p, uv, w")
                };
                fdm.solve(rhs, h0, h1, out, tmp);
                SolveReport::default()
            }
            Some(dk) => {
                let p = &self.cfg.params;
                pcg::solve(&self.ops, dk, bc, rhs, h0, h1, out, p.pcg_tol, p.pcg_max_iter)
            }
        }
    }

    fn check_coupling(&self, c: &FeedbackInput<'_>) -> Result<(), FluidError> {
        let n = self.n();
        let step = self.state.step + 1;
        for (field, a) in [("phi_f", c.phi_f), ("f_pf[0]", c.f_pf[0]), ("f_pf[1]", c.f_pf[1]), ("f_pf[2]", c.f_pf[2])] {
            if a.len() != n {
                return Err(FluidError::InputLength { field, len: a.len(), expected: n });
            }
        }
        if let Some(node) = c.phi_f.iter().position(|v| !(*v > 0.0 && *v <= 1.0)) {
            return Err(FluidError::VolumeFraction { step, node, value: c.phi_f[node] });
        }
        for comp in 0..3 {
            if let Some(node) = c.f_pf[comp].iter().position(|v| !v.is_finite()) {
                let value = c.f_pf[comp][node];
                return Err(FluidError::NonFinite {
                    step,
                    field: "f_pf",
                    component: comp,
                    node,
                    coords: self.coords(node),
                    value,
                });
            }
        }
        Ok(())
    }

    /// Take one step of size `dt`; `coupling` = None is one-way (φ_f = 1, f_pf = 0).
    pub fn advance(&mut self, dt: f64, coupling: Option<FeedbackInput<'_>>) -> Result<FluidStepStats, FluidError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(FluidError::TimeStep(dt));
        }
        if let Some(c) = &coupling {
            self.check_coupling(c)?;
        }
        let (cfl, node) = self.cfl(dt);
        if cfl.is_nan() || cfl > self.cfg.params.cfl_max {
            return Err(FluidError::Cfl { step: self.state.step + 1, cfl, limit: self.cfg.params.cfl_max, node });
        }
        let pool = self.pool.clone();
        let mut stats = pool.install(|| self.step_inner(dt, coupling))?;
        stats.cfl = cfl;
        self.last = stats;
        Ok(stats)
    }

    fn step_inner(&mut self, dt: f64, coupling: Option<FeedbackInput<'_>>) -> Result<FluidStepStats, FluidError> {
        let n = self.n();
        let nu = self.cfg.nu;
        let kmax = self.cfg.params.bdf_order;
        let k = kmax.min(1 + self.state.u_hist.len());
        let t_new = self.state.t + dt;
        let mut tau = vec![t_new, self.state.t];
        tau.extend_from_slice(&self.state.t_hist[..k - 1]);
        let c = bdf(&tau);
        let e = ext(&tau[1..], t_new);
        let conv = self.convective(&self.state.u);
        let st = &self.state;
        let u_at = |j: usize| if j == 0 { &st.u } else { &st.u_hist[j - 1] };
        let conv_at = |j: usize| if j == 0 { &conv } else { &st.conv_hist[j - 1] };

        // F*, H, u*
        let mut fstar = zeros3(n);
        let mut h = zeros3(n);
        let mut ustar = zeros3(n);
        for d in 0..3 {
            fstar[d].fill(st.g_eff[d]);
            for j in 0..k {
                axpy(&mut fstar[d], e[j], &conv_at(j)[d]);
                axpy(&mut ustar[d], e[j], &u_at(j)[d]);
                axpy(&mut h[d], -c[j + 1], &u_at(j)[d]);
            }
            if let Some(cp) = &coupling {
                fstar[d]
                    .par_iter_mut()
                    .zip(cp.f_pf[d].par_iter().zip(cp.phi_f.par_iter()))
                    .for_each(|(f, (s, phi))| *f += s / phi);
            }
        }

        // Q = −(1/φ_f) Dφ_f/Dt (eq. 42), of order m = source_order (module notes): the
        // velocity of u·∇φ_f is u^n for m = 1, u* for m = k, else the EXTm extrapolation
        let m = self.cfg.params.source_order.min(k);
        let u_src = match (coupling.is_some(), m) {
            (false, _) => None,
            (true, 1) => Some(st.u.clone()),
            (true, m) if m == k => None, // u* itself
            (true, m) => {
                let em = ext(&tau[1..m + 1], t_new);
                let mut v = zeros3(n);
                for d in 0..3 {
                    for j in 0..m {
                        axpy(&mut v[d], em[j], &u_at(j)[d]);
                    }
                }
                Some(v)
            }
        };
        let mut tmp = vec![0.0; n];
        let q = coupling.as_ref().map(|cp| {
            if self.state.phi_hist.is_empty() {
                self.state.phi_hist.push(cp.phi_f.to_vec());
            }
            let kp = m.min(self.state.phi_hist.len());
            let cph = if kp == k { c.clone() } else { bdf(&tau[..kp + 1]) };
            let mut dphi: Vec<f64> = cp.phi_f.iter().map(|v| cph[0] * v).collect();
            for j in 0..kp {
                axpy(&mut dphi, cph[j + 1], &self.state.phi_hist[j]);
            }
            let mut g = zeros3(n);
            self.ops.grad(cp.phi_f, &mut g);
            let uc = u_src.as_ref().unwrap_or(&ustar);
            for d in 0..3 {
                dphi.par_iter_mut().zip(uc[d].par_iter().zip(g[d].par_iter())).for_each(|(q, (u, g))| *q += u * g);
            }
            dphi.par_iter_mut().zip(cp.phi_f.par_iter()).for_each(|(q, phi)| *q = -*q / phi);
            dphi
        });

        let Projected { mut u_new, u_old, p, pressure, velocity_iterations } = if self.pn2.is_none() {
            self.pn_pn(&c, &fstar, &h, ustar, q.as_deref(), &mut tmp)
        } else {
            self.pn_pn2(c[0], &fstar, &h, ustar, q.as_deref(), &mut tmp)
        };
        let chi = match q.as_deref() {
            Some(q) if k > 1 && self.cfg.params.coupled_dilatation == CoupledDilatation::BackwardEuler => {
                self.euler_dilatation(c[0], dt, &u_old, &h, q, &mut tmp)
            }
            _ => vec![],
        };

        // constant flow rate: add δ u_G with δ fixing the bulk velocity
        let mut g_eff = self.state.g_eff;
        if let Forcing::FlowRate { bulk_velocity } = self.cfg.params.domain.forcing {
            let key = c[0];
            if self.flow_green.as_ref().map(|(k, _)| *k) != Some(key) {
                let mut f1 = vec![1.0; n];
                self.ops.mul_mass(&mut f1, None);
                let mut ug = vec![0.0; n];
                self.helmholtz_solve(self.bc_uv, &mut f1, c[0], nu, &mut ug, &mut tmp);
                self.flow_green = Some((key, ug));
            }
            let ug = &self.flow_green.as_ref().expect("set above").1;
            let vol = self.ops.mesh.volume();
            let ub = self.ops.mesh.integrate(&u_new[0]) / vol;
            let ubg = self.ops.mesh.integrate(ug) / vol;
            let delta = (bulk_velocity - ub) / ubg;
            axpy(&mut u_new[0], delta, ug);
            g_eff[0] += delta;
        }

        // shift the histories
        let st = &mut self.state;
        st.u = u_new;
        st.p = p;
        st.u_hist.insert(0, u_old);
        st.conv_hist.insert(0, conv);
        st.t_hist.insert(0, st.t);
        st.u_hist.truncate(kmax - 1);
        st.conv_hist.truncate(kmax - 1);
        st.t_hist.truncate(kmax - 1);
        if let Some(cp) = &coupling {
            st.phi_hist.insert(0, cp.phi_f.to_vec());
            st.phi_hist.truncate(kmax);
        }
        st.chi = chi;
        st.t = t_new;
        st.step += 1;
        st.g_eff = g_eff;

        // non-finite velocity stops the run, naming component and node
        for comp in 0..3 {
            if let Some(node) = self.state.u[comp].iter().position(|v| !v.is_finite()) {
                let value = self.state.u[comp][node];
                return Err(FluidError::NonFinite {
                    step: self.state.step,
                    field: "u",
                    component: comp,
                    node,
                    coords: self.coords(node),
                    value,
                });
            }
        }
        if self.pn2.is_some() && (pressure.residual.is_nan() || pressure.residual > self.cfg.params.pcg_tol) {
            return Err(FluidError::PressureNotConverged {
                step: self.state.step,
                iterations: pressure.iterations,
                residual: pressure.residual,
                tol: self.cfg.params.pcg_tol,
            });
        }
        let div_residual = self.divergence_residual(q.as_deref());
        Ok(FluidStepStats {
            cfl: 0.0,
            div_residual,
            kinetic_energy: self.kinetic_energy(),
            bulk_velocity: self.ops.mesh.integrate(&self.state.u[0]) / self.ops.mesh.volume(),
            wall_shear: self.wall_shear(),
            pressure,
            velocity_iterations,
            g_x: g_eff[0],
        })
    }

    /// χ with K χ = (∇v, u^n/Δt − H) + (1/Δt − c_0)(v, Q) (`u` = u^n), K the Neumann
    /// Laplacian of the pressure solve and H = −Σ_j c_j u^{n+1−j} the BDFk history: p + χ is the pressure of
    /// the same step had the dilatation's time derivative been backward Euler's,
    /// (Q^{n+1} − Q^n)/Δt, instead of BDFk's, c_0 Q^{n+1} + Σ_j c_j ∇·u^{n+1−j}
    /// ([`CoupledDilatation`]). The velocity does not depend on it.
    fn euler_dilatation(&self, c0: f64, dt: f64, u: &Vec3, h: &Vec3, q: &[f64], tmp: &mut [f64]) -> Vec<f64> {
        let n = self.n();
        let mut v = zeros3(n);
        for d in 0..3 {
            v[d].par_iter_mut().zip(u[d].par_iter().zip(h[d].par_iter())).for_each(|(v, (u, h))| *v = u / dt - h);
        }
        let mut rhs = vec![0.0; n];
        self.ops.weak_div(&v, &mut rhs, tmp);
        let mut wq = q.to_vec();
        self.ops.mul_mass(&mut wq, None);
        axpy(&mut rhs, 1.0 / dt - c0, &wq);
        let mut chi = vec![0.0; n];
        self.helmholtz_solve([false, false], &mut rhs, 0.0, 1.0, &mut chi, tmp);
        chi
    }

    /// PN–PN (module notes, steps 2–3): the pressure Poisson problem with the high-order
    /// Neumann condition, then the velocity Helmholtz problems. `ustar` is the EXTk velocity
    /// (its storage is reused for u^n).
    fn pn_pn(
        &mut self,
        c: &[f64],
        fstar: &Vec3,
        h: &Vec3,
        ustar: Vec3,
        q: Option<&[f64]>,
        tmp: &mut [f64],
    ) -> Projected {
        let n = self.n();
        let nu = self.cfg.nu;
        // R = F* + H − ν∇×∇×u* + ν∇Q
        let mut om = zeros3(n);
        self.ops.curl(&ustar, &mut om, tmp);
        let mut cc = zeros3(n);
        self.ops.curl(&om, &mut cc, tmp);
        let mut r = om; // reuse
        for d in 0..3 {
            r[d].par_iter_mut()
                .zip(fstar[d].par_iter().zip(h[d].par_iter().zip(cc[d].par_iter())))
                .for_each(|(r, (f, (h, cc)))| *r = f + h - nu * cc);
        }
        if let Some(q) = q {
            let mut gq = cc; // reuse
            self.ops.grad(q, &mut gq);
            for d in 0..3 {
                axpy(&mut r[d], nu, &gq[d]);
            }
        }

        // pressure: (∇q, ∇p) = (∇q, R) + c0 (q, Q)
        let mut rhs = vec![0.0; n];
        self.ops.weak_div(&r, &mut rhs, tmp);
        if let Some(q) = q {
            let mut wq = q.to_vec();
            self.ops.mul_mass(&mut wq, None);
            axpy(&mut rhs, c[0], &wq);
        }
        let rhs_p = rhs.clone();
        let mut p = std::mem::take(&mut self.state.p);
        let mut pressure = self.helmholtz_solve([false, false], &mut rhs, 0.0, 1.0, &mut p, tmp);
        if self.diag_k.is_none() {
            // residual of the direct solve, ‖K p − P f‖₂/‖f‖₂ with P f the part of f the solve
            // keeps: the FDM drops the component along the null mode (the constant, normalised
            // in M), so that K p = f − w Σf/Σw with w = M 1 the nodal mass (round-off if exact)
            let mut kp = vec![0.0; n];
            self.ops.helmholtz(&p, 0.0, 1.0, &mut kp, tmp);
            let total_mass: f64 = self.ops.mesh.axes.iter().map(|a| a.weights.iter().sum::<f64>()).product();
            let mut null_part = vec![rhs_p.iter().sum::<f64>() / total_mass; n];
            self.ops.mul_mass(&mut null_part, None);
            let res: Vec<f64> = kp.iter().zip(&rhs_p).zip(&null_part).map(|((a, b), w)| a - (b - w)).collect();
            let fnorm = pcg::dot(&rhs_p, &rhs_p).sqrt().max(f64::MIN_POSITIVE);
            pressure.residual = pcg::dot(&res, &res).sqrt() / fnorm;
        }

        // velocity: (c0 W + νK) u = W (F* + H − ∇p)
        let mut gp = r; // reuse
        self.ops.grad(&p, &mut gp);
        let (u_new, u_old, velocity_iterations) =
            self.velocity_solves(c[0], fstar, h, Some(&gp), None, ustar, &mut rhs, tmp);
        Projected { u_new, u_old, p, pressure, velocity_iterations }
    }

    /// PN–PN−2 ([`crate::pnpn2`]), incremental pressure correction (Fischer 1997):
    /// (c0 B + νK) û = B (F* + H) + Dᵀ p^n with the wall conditions, then
    /// E δp = c0 (Q̃ − D û) (E = D B⁻¹ Dᵀ, PCG to `pcg_tol`; the mean of the right-hand
    /// side, orthogonal to E's range, is projected out), u^{n+1} = û + B⁻¹ Dᵀ δp / c0 and
    /// p^{n+1} = p^n + δp: D u^{n+1} = Q̃ to the solver tolerance. Q̃ = (q, Q − ⟨Q⟩) by GL
    /// quadrature (⟨Q⟩, zero for the exact Q in a closed box, is removed for compatibility).
    fn pn_pn2(&mut self, c0: f64, fstar: &Vec3, h: &Vec3, park: Vec3, q: Option<&[f64]>, tmp: &mut [f64]) -> Projected {
        let pn2 = self.pn2.as_ref().expect("PN-PN-2 solver");
        let gw = pn2.weak_grad(&self.state.p);
        let mut rhs = vec![0.0; self.n()];
        let (mut u_new, u_old, velocity_iterations) =
            self.velocity_solves(c0, fstar, h, None, Some(&gw), park, &mut rhs, tmp);
        let pn2 = self.pn2.as_ref().expect("PN-PN-2 solver");
        let du = pn2.div(&u_new);
        let f: Vec<f64> = match q.map(|q| pn2.weak_source(q)) {
            Some(qw) => du.iter().zip(&qw).map(|(d, q)| c0 * (q - d)).collect(),
            None => du.iter().map(|d| -c0 * d).collect(),
        };
        let (dp, pressure) = pn2.solve(&f, self.cfg.params.pcg_tol, self.cfg.params.pcg_max_iter);
        pn2.add_grad(&mut u_new, 1.0 / c0, &dp);
        let mut p = std::mem::take(&mut self.state.p);
        axpy(&mut p, 1.0, &dp);
        Projected { u_new, u_old, p, pressure, velocity_iterations }
    }

    /// Velocity: (c0 W + νK) u = W (F* + H − g) + w per component, `g` a pressure gradient
    /// at the nodes, `w` an assembled weak term, with the wall conditions; the current
    /// velocity is the PCG initial guess. Returns (u^{n+1}, u^n, the largest iteration
    /// count); `park` is storage for u^n, `rhs` scratch.
    #[allow(clippy::too_many_arguments)]
    fn velocity_solves(
        &mut self,
        c0: f64,
        fstar: &Vec3,
        h: &Vec3,
        strong: Option<&Vec3>,
        weak: Option<&Vec3>,
        mut park: Vec3,
        rhs: &mut [f64],
        tmp: &mut [f64],
    ) -> (Vec3, Vec3, usize) {
        let nu = self.cfg.nu;
        let mut u_new = std::mem::replace(&mut self.state.u, zeros3(0));
        let mut velocity_iterations = 0;
        for d in 0..3 {
            match strong {
                Some(gp) => rhs
                    .par_iter_mut()
                    .zip(fstar[d].par_iter().zip(h[d].par_iter().zip(gp[d].par_iter())))
                    .for_each(|(r, (f, (h, g)))| *r = f + h - g),
                None => {
                    rhs.par_iter_mut().zip(fstar[d].par_iter().zip(h[d].par_iter())).for_each(|(r, (f, h))| *r = f + h)
                }
            }
            self.ops.mul_mass(rhs, None);
            if let Some(w) = weak {
                rhs.par_iter_mut().zip(w[d].par_iter()).for_each(|(r, w)| *r += w);
            }
            let bc = if d == 2 { self.bc_w } else { self.bc_uv };
            // initial guess (PCG): the current velocity; the old u^n is kept for the history
            let mut out = u_new[d].clone();
            let rep = self.helmholtz_solve(bc, rhs, c0, nu, &mut out, tmp);
            velocity_iterations = velocity_iterations.max(rep.iterations);
            std::mem::swap(&mut u_new[d], &mut out);
            // `out` now holds u^n[d]
            park[d] = out;
        }
        (u_new, park, velocity_iterations)
    }

    /// Replace the state by velocities `u[j]` at times `t[j]` (newest first; `t[0]` becomes
    /// the current time, the others the BDF/EXT history, their convective terms computed
    /// here). For exact start-up of convergence studies and for initial fields.
    pub fn set_history(&mut self, t: &[f64], u: Vec<Vec3>) -> Result<(), FluidError> {
        let n = self.n();
        let kmax = self.cfg.params.bdf_order;
        for (j, f) in u.iter().enumerate() {
            for (comp, c) in f.iter().enumerate() {
                if c.len() != n {
                    return Err(FluidError::InputLength { field: "u", len: c.len(), expected: n });
                }
                if let Some(node) = c.iter().position(|v| !v.is_finite()) {
                    return Err(FluidError::NonFinite {
                        step: j as u64,
                        field: "u",
                        component: comp,
                        node,
                        coords: self.coords(node),
                        value: c[node],
                    });
                }
            }
        }
        if t.len() != u.len() || t.is_empty() || t.len() > kmax {
            return Err(FluidError::InputLength { field: "history", len: u.len(), expected: t.len().clamp(1, kmax) });
        }
        let mut it = u.into_iter();
        self.state.u = it.next().expect("non-empty");
        self.state.u_hist = it.collect();
        self.state.conv_hist = self.install(|| self.state.u_hist.iter().map(|f| self.convective(f)).collect());
        self.state.t = t[0];
        self.state.t_hist = t[1..].to_vec();
        self.state.p = self.install(|| self.instantaneous_pressure());
        Ok(())
    }

    /// The divergence residual of eq. 42 for Q at the GLL nodes (None: Q = 0), as in
    /// [`FluidStepStats::div_residual`]: max |∇·u − Q| at the nodes (PN–PN), or max |(D u − Q̃)_i|
    /// / w_i at the GL nodes (PN–PN−2).
    pub fn divergence_residual(&self, q: Option<&[f64]>) -> f64 {
        if let Some(pn2) = &self.pn2 {
            return pn2.residual(&self.state.u, q.map(|q| pn2.weak_source(q)).as_deref());
        }
        let n = self.n();
        let (mut div, mut tmp) = (vec![0.0; n], vec![0.0; n]);
        self.ops.div(&self.state.u, &mut div, &mut tmp);
        match q {
            Some(q) => div.iter().zip(q).map(|(d, q)| (d - q).abs()).fold(0.0, f64::max),
            None => div.iter().map(|d| d.abs()).fold(0.0, f64::max),
        }
    }

    /// ½ ∫ |u|² dV.
    pub fn kinetic_energy(&self) -> f64 {
        let u = &self.state.u;
        let e: Vec<f64> =
            (0..self.n()).map(|p| 0.5 * (u[0][p] * u[0][p] + u[1][p] * u[1][p] + u[2][p] * u[2][p])).collect();
        self.ops.mesh.integrate(&e)
    }

    /// ν ⟨∂u/∂z⟩ on the bottom wall (area mean).
    pub fn wall_shear(&self) -> f64 {
        let n = self.n();
        let mut g = vec![0.0; n];
        self.ops.deriv(2, &self.state.u[0], &mut g);
        let [nx, ny, _] = self.ops.mesh.dims();
        let ax = &self.ops.mesh.axes;
        let mut s = 0.0;
        for j in 0..ny {
            let row: f64 = (0..nx).map(|i| g[i + nx * j] * ax[0].weights[i]).sum();
            s += row * ax[1].weights[j];
        }
        self.cfg.nu * s / (ax[0].length() * ax[1].length())
    }

    /// ∇p at the nodes as the particles get it (eq. 8): the periodic pressure without the
    /// imposed G, plus ∇χ of a coupled step ([`State::chi`], [`CoupledDilatation`]). PN–PN−2:
    /// the derivative of each element's P_{N−2} pressure at the GLL nodes, averaged with the
    /// GLL weights at shared nodes ([`PnPn2::gradient`]).
    pub fn pressure_gradient(&self) -> Vec3 {
        self.install(|| {
            let mut g = self.grad_p();
            self.add_grad_chi(&mut g, 1.0);
            g
        })
    }

    fn grad_p(&self) -> Vec3 {
        match &self.pn2 {
            Some(pn2) => pn2.gradient(&self.state.p),
            None => {
                let mut g = zeros3(self.n());
                self.ops.grad(&self.state.p, &mut g);
                g
            }
        }
    }

    /// g += a ∇χ (nothing when χ is zero).
    fn add_grad_chi(&self, g: &mut Vec3, a: f64) {
        if self.state.chi.is_empty() {
            return;
        }
        let mut gc = zeros3(self.n());
        self.ops.grad(&self.state.chi, &mut gc);
        for d in 0..3 {
            axpy(&mut g[d], a, &gc[d]);
        }
    }

    /// ω = ∇×u at the nodes.
    pub fn vorticity(&self) -> Vec3 {
        let mut w = zeros3(self.n());
        let mut tmp = vec![0.0; self.n()];
        self.install(|| self.ops.curl(&self.state.u, &mut w, &mut tmp));
        w
    }

    /// Du/Dt = ∂u/∂t + (u·∇)u at t_n as the particles get it (eq. 21), ∂u/∂t by the BDF
    /// formula on the stored history minus ∇χ of a coupled step (the dilatational part by
    /// backward Euler, [`CoupledDilatation`]); before the first step, from the momentum
    /// equation: Du/Dt = G − ∇p − ν∇×∇×u.
    pub fn material_acceleration(&self) -> Vec3 {
        self.install(|| {
            let st = &self.state;
            let mut a = self.convective(&st.u);
            for v in a.iter_mut() {
                v.par_iter_mut().for_each(|x| *x = -*x);
            }
            let k = self.cfg.params.bdf_order.min(st.u_hist.len());
            if k == 0 {
                let n = self.n();
                let (mut om, mut cc, mut tmp) = (zeros3(n), zeros3(n), vec![0.0; n]);
                self.ops.curl(&st.u, &mut om, &mut tmp);
                self.ops.curl(&om, &mut cc, &mut tmp);
                let gp = self.grad_p();
                for d in 0..3 {
                    let g = st.g_eff[d];
                    a[d] = (0..n).map(|q| g - gp[d][q] - self.cfg.nu * cc[d][q]).collect();
                }
            } else {
                let mut tau = vec![st.t];
                tau.extend_from_slice(&st.t_hist[..k]);
                let c = bdf(&tau);
                for d in 0..3 {
                    axpy(&mut a[d], c[0], &st.u[d]);
                    for j in 0..k {
                        axpy(&mut a[d], c[j + 1], &st.u_hist[j][d]);
                    }
                }
                self.add_grad_chi(&mut a, -1.0);
            }
            a
        })
    }
}
