//! [`ParticleRole`]: the DEM solver as a [`CoupledSolver`] (docs/design.md, "The handshake").
//!
//! Each coupling step: φ is deposited at the current positions (bed surface z_b and, for
//! F_d1, φ at the particles), the hydrodynamic terms are refreshed with the new fluid fields,
//! and the DEM sub-steps run; `publish` deposits φ (eq. 4) and f_pf (eq. 44, the mean
//! F_d + F_l + F_am of the step with the minus sign).

use crate::coupling::BedSurface;
use crate::deposit::{Depositor, Kernel, Stencil, TwoStep};
use crate::error::DemError;
use crate::params::{Config, Coupling, ParticleParams, volume};
use crate::particles::Particles;
use crate::solver::{Dem, FluidSource, GridFluid};
use crate::vec3::V3;
use rayon::prelude::*;
use schemas::diagnostics::Diagnostic;
use schemas::solver::{CoupledSolver, Diagnostics, Role, SolverError};
use schemas::{CouplingGrid, Field, FieldMask, FieldsMut, FieldsRef};

/// 2-D bed statistics on the x–y nodes of the grid (`bed/stats`): index `i + nx j`.
#[derive(Debug, Clone, PartialEq)]
pub struct BedStats {
    /// Bed elevation z_b (φ = 0.1).
    pub zb: Vec<f64>,
    /// Flux q (eq. 45), components x, y, z.
    pub q: [Vec<f64>; 3],
}

pub struct ParticleRole {
    dem: Dem,
    grid: Option<CouplingGrid>,
    depositor: Option<Depositor>,
    two_step: Option<TwoStep>,
    /// φ at the current positions, when `phi_valid`.
    phi: Vec<f64>,
    phi_valid: bool,
    bed: Option<BedSurface>,
    /// Mean F_d + F_l + F_am per particle over the last coupling step.
    feedback: Vec<V3>,
}

impl std::fmt::Debug for ParticleRole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParticleRole").field("dem", &self.dem).field("grid", &self.grid.is_some()).finish()
    }
}

/// The diagnostic slots, in the order of [`ParticleRole::advance`]'s values (docs/design.md,
/// "Diagnostics"). Before the release only `time` is set.
pub const DIAGNOSTICS: [Diagnostic; 8] = [
    Diagnostic { name: "contacts", unit: "count", description: "most contacts in one DEM sub-step of the step" },
    Diagnostic { name: "max_overlap", unit: "1", description: "largest overlap over the smaller diameter of the pair" },
    Diagnostic {
        name: "kinetic_energy",
        unit: "U_tau^2 H^3",
        description: "translational and rotational energy of the mobile particles",
    },
    Diagnostic {
        name: "torque_held",
        unit: "count",
        description: "particle sub-steps at Re_r >= 100 (Table 1's last row held)",
    },
    Diagnostic { name: "neighbor_builds", unit: "count", description: "neighbour-list builds since the start" },
    Diagnostic { name: "substeps", unit: "count", description: "DEM sub-steps in this coupling step" },
    Diagnostic { name: "mobile", unit: "count", description: "particles free to move (not in the fixed layer)" },
    Diagnostic { name: "time", unit: "H/U_tau", description: "the DEM clock at the end of the step" },
];

fn serr(quantity: &str, value: f64, message: impl Into<String>) -> SolverError {
    SolverError::new(0, quantity, u64::MAX, value, message)
}

impl ParticleRole {
    /// A role for given particles (a loaded bed). Works without a grid for a dry scene.
    pub fn new(cfg: Config, particles: Particles) -> Result<Self, DemError> {
        let n = particles.len();
        Ok(Self {
            dem: Dem::new(cfg, particles)?,
            grid: None,
            depositor: None,
            two_step: None,
            phi: Vec::new(),
            phi_valid: false,
            bed: None,
            feedback: vec![[0.0; 3]; n],
        })
    }

    /// Validates `params`, generates the bed (seeded) and builds the role; the domain comes
    /// from the parameters (grid-free for a dry scene).
    pub fn from_params(params: &ParticleParams) -> Result<Self, DemError> {
        Self::from_config(params.validate()?)
    }

    /// Reads the particles of `bed.from`, or generates the bed (seeded), of validated
    /// parameters and builds the role.
    pub fn from_config(cfg: Config) -> Result<Self, DemError> {
        if let Some((path, fixed_types)) = &cfg.bed_from {
            let b = cfg.bounds;
            let particles =
                crate::bedfile::BedFile::read(path, fixed_types, cfg.d_p)?.particles(b.lx, b.ly, b.z1, cfg.beta)?;
            return Self::new(cfg, particles);
        }
        // a long sedimentation says how far it is (every 10 s)
        let mut said = std::time::Instant::now();
        let (particles, _) = crate::bedgen::generate_with(&cfg, &mut |s| {
            if said.elapsed().as_secs_f64() >= 10.0 {
                said = std::time::Instant::now();
                eprintln!(
                    "particle: settling the bed: t = {:.3} (stops by {:.3}), rms speed {:.3} of the settling \
                     speed (at rest below {})",
                    s.time,
                    s.time_max,
                    s.speed,
                    crate::bedgen::REST_RMS
                );
            }
        })?;
        Self::new(cfg, particles)
    }

    pub fn dem(&self) -> &Dem {
        &self.dem
    }
    pub fn config(&self) -> &Config {
        &self.dem.cfg
    }

    /// Positions `[x0, y0, z0, x1, …]`.
    pub fn positions(&self) -> Vec<f64> {
        self.dem.particles().x.iter().flatten().copied().collect()
    }
    pub fn velocities(&self) -> Vec<f64> {
        self.dem.particles().v.iter().flatten().copied().collect()
    }
    pub fn angular_velocities(&self) -> Vec<f64> {
        self.dem.particles().omega.iter().flatten().copied().collect()
    }

    fn stencils(&self) -> Vec<Stencil> {
        let (g, dep) = (self.grid.as_ref().unwrap(), self.depositor.as_ref().unwrap());
        let x = &self.dem.particles().x;
        self.dem.install(|| x.par_iter().with_min_len(64).map(|p| dep.stencil(g, *p)).collect())
    }

    /// Deposits `ncomp` values per particle onto the nodes with the configured method.
    fn deposit(&self, vals: &[f64], ncomp: usize, out: &mut [f64]) {
        let (g, dep) = (self.grid.as_ref().unwrap(), self.depositor.as_ref().unwrap());
        match &self.two_step {
            Some(ts) => self.dem.install(|| ts.deposit(g, dep, &self.dem.particles().x, vals, ncomp, out)),
            None => {
                let st = self.stencils();
                self.dem.install(|| dep.deposit(g, &st, vals, ncomp, out));
            }
        }
    }

    fn update_phi(&mut self) {
        if self.phi_valid || self.grid.is_none() {
            return;
        }
        let vals: Vec<f64> = self.dem.particles().d.iter().map(|d| volume(*d)).collect();
        let mut phi = vec![0.0; self.grid.as_ref().unwrap().n_nodes()];
        self.deposit(&vals, 1, &mut phi);
        self.phi = phi;
        self.phi_valid = true;
    }

    /// Bed elevation and flux on the x–y nodes (`bed/stats`); `None` without a grid.
    pub fn bed_stats(&mut self) -> Option<BedStats> {
        self.grid.as_ref()?;
        self.update_phi();
        let st = self.stencils();
        let p = self.dem.particles();
        let vals: Vec<f64> = (0..p.len()).flat_map(|i| p.v[i].map(|c| c * volume(p.d[i]))).collect();
        let (g, dep) = (self.grid.as_ref().unwrap(), self.depositor.as_ref().unwrap());
        let q = dep.deposit_xy(g, &st, &vals, 3);
        let plane = g.nx() * g.ny();
        let zb = BedSurface::from_phi(g, &self.phi, BedSurface::LEVEL).zb;
        Some(BedStats { zb, q: [0, 1, 2].map(|c| q[c * plane..(c + 1) * plane].to_vec()) })
    }

    fn substeps(&self, dt: f64) -> Result<(usize, f64), SolverError> {
        self.dem.cfg.substeps(dt).map_err(|e| serr("dt", dt, e.to_string()))
    }
}

impl CoupledSolver for ParticleRole {
    fn role(&self) -> Role {
        Role::Particle
    }

    fn inputs(&self) -> FieldMask {
        self.dem.cfg.model.fluid_fields()
    }

    fn outputs(&self) -> FieldMask {
        match self.dem.cfg.model.coupling {
            Coupling::TwoWay => FieldMask::of(&[Field::VolumeFraction, Field::FeedbackForce]),
            _ => FieldMask::EMPTY,
        }
    }

    fn diagnostics(&self) -> &'static [Diagnostic] {
        &DIAGNOSTICS
    }

    fn grid(&self) -> Option<&CouplingGrid> {
        self.grid.as_ref()
    }

    fn set_grid(&mut self, grid: CouplingGrid) -> Result<(), SolverError> {
        let dom = self.dem.cfg.bounds;
        let (lz0, lz1) = (grid.z[0], grid.z[grid.nz() - 1]);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        if !(close(grid.lx, dom.lx) && close(grid.ly, dom.ly) && close(lz0, dom.z0) && close(lz1, dom.z1)) {
            return Err(serr(
                "grid",
                grid.lx,
                format!(
                    "grid box {} x {} x [{lz0}, {lz1}] differs from the particle domain {} x {} x [{}, {}]",
                    grid.lx, grid.ly, dom.lx, dom.ly, dom.z0, dom.z1
                ),
            ));
        }
        let cfg = &self.dem.cfg;
        let dep = Depositor::new(&grid, Kernel::new(cfg.widths, cfg.epsilon));
        self.two_step = cfg.two_step.then(|| TwoStep::new(&grid, &dep));
        self.depositor = Some(dep);
        self.grid = Some(grid);
        self.phi_valid = false;
        Ok(())
    }

    fn advance(&mut self, step: u64, t: f64, dt: f64, input: FieldsRef<'_>) -> Result<Diagnostics, SolverError> {
        let need = self.inputs();
        let with_step = |mut e: SolverError| {
            e.step = step;
            e
        };
        if !need.is_empty() {
            if self.grid.is_none() {
                return Err(with_step(serr("grid", 0.0, "no coupling grid set before the first advance")));
            }
            if let Some(f) = need.fields().find(|f| !input.mask.contains(*f)) {
                return Err(with_step(serr(
                    f.name(),
                    0.0,
                    format!("input {:?} lacks a field the model needs ({:?})", input.mask, need),
                )));
            }
            let n = self.grid.as_ref().unwrap().n_nodes();
            if input.n_nodes != n {
                return Err(with_step(serr(
                    "n_nodes",
                    input.n_nodes as f64,
                    format!("input has {} nodes, grid {n}", input.n_nodes),
                )));
            }
            if let Some((f, c, node)) = input.first_non_finite() {
                let v = input.component(f, c).unwrap()[node];
                return Err(SolverError::new(step, f.name(), node as u64, v, "non-finite fluid field"));
            }
        }
        let m = self.dem.cfg.model;
        let frozen = t < self.dem.cfg.release * (1.0 - 1e-12);
        // the frozen bed does not step: no DEM limit applies to dt
        let (nsub, h) = if frozen { (0, dt) } else { self.substeps(dt).map_err(with_step)? };
        if !need.is_empty() && (m.needs_bed() || m.needs_phi()) {
            self.update_phi();
            self.bed = Some(BedSurface::from_phi(self.grid.as_ref().unwrap(), &self.phi, BedSurface::LEVEL));
        }
        let fluid = if need.is_empty() {
            FluidSource::None
        } else {
            FluidSource::Grid(GridFluid {
                grid: self.grid.as_ref().unwrap(),
                fields: input,
                phi: m.needs_phi().then_some(self.phi.as_slice()),
                bed: self.bed.as_ref(),
            })
        };
        if frozen {
            // the fluid feels the bed (φ, eq. 44's drag, lift and added mass at rest); the
            // particles stay where they are, the DEM's clock follows the run's
            self.feedback = self.dem.frozen_feedback(&fluid);
            self.dem.time = t + dt;
            let mut d = [0.0; 8];
            d[7] = self.dem.time;
            return Ok(Diagnostics(d));
        }
        self.dem.refresh_hydro(&fluid);
        let mut contacts = 0.0f64;
        let mut max_ov = 0.0f64;
        let mut held = 0.0;
        self.dem
            .steps_with(nsub, h, &fluid, |d| {
                contacts = contacts.max(d.stats.contacts as f64);
                max_ov = max_ov.max(d.stats.max_overlap);
                held += d.stats.torque_held as f64;
            })
            .map_err(|e| e.into_solver(step))?;
        self.feedback = self.dem.take_feedback(dt);
        self.phi_valid = false;
        let mobile = self.dem.particles().n_mobile() as f64;
        Ok(Diagnostics([
            contacts,
            max_ov,
            self.dem.kinetic_energy(),
            held,
            self.dem.stats.neighbor_builds as f64,
            nsub as f64,
            mobile,
            self.dem.time,
        ]))
    }

    fn publish(&mut self, out: FieldsMut<'_>) -> Result<(), SolverError> {
        let mask = self.outputs();
        if mask.is_empty() {
            return Ok(());
        }
        let Some(g) = self.grid.as_ref() else {
            return Err(serr("grid", 0.0, "publish before set_grid"));
        };
        let n = g.n_nodes();
        if out.n_nodes != n || !mask.fields().all(|f| out.mask.contains(f)) {
            return Err(serr(
                "payload",
                out.n_nodes as f64,
                format!("publish needs {mask:?} on {n} nodes, got {:?} on {}", out.mask, out.n_nodes),
            ));
        }
        // φ and f_pf in one pass: they are adjacent in bit order, so their 4 components are
        // contiguous in the payload
        let p = self.dem.particles();
        let vals: Vec<f64> = (0..p.len())
            .flat_map(|i| [volume(p.d[i]), -self.feedback[i][0], -self.feedback[i][1], -self.feedback[i][2]])
            .collect();
        let at = out.mask.offset(Field::VolumeFraction).unwrap() * n;
        let block = &mut out.data[at..at + 4 * n];
        self.deposit(&vals, 4, block);
        self.phi.clear();
        self.phi.extend_from_slice(&block[..n]);
        self.phi_valid = true;
        Ok(())
    }

    fn checkpoint(&self) -> Vec<u8> {
        let mut b = self.dem.state_bytes();
        for f in &self.feedback {
            for c in f {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), SolverError> {
        let rest = self.dem.restore_bytes(bytes).map_err(|e| serr("checkpoint", bytes.len() as f64, e.to_string()))?;
        let n = self.dem.particles().len();
        if rest.len() != n * 24 {
            return Err(serr(
                "checkpoint",
                rest.len() as f64,
                format!("feedback block of {} bytes, need {}", rest.len(), n * 24),
            ));
        }
        let f = |k: usize| f64::from_le_bytes(rest[8 * k..8 * k + 8].try_into().unwrap());
        self.feedback = (0..n).map(|i| [f(3 * i), f(3 * i + 1), f(3 * i + 2)]).collect();
        self.phi_valid = false;
        Ok(())
    }

    /// `particle/state`: x, y, z, v, ω as nine arrays over the particles (STATE_LAYOUT).
    fn state_len(&self) -> usize {
        9 * self.dem.particles().len()
    }

    fn write_state(&self, out: &mut [f64]) {
        let p = self.dem.particles();
        let n = p.len();
        for (block, field) in [&p.x, &p.v, &p.omega].into_iter().enumerate() {
            for (i, a) in field.iter().enumerate() {
                for c in 0..3 {
                    out[(3 * block + c) * n + i] = a[c];
                }
            }
        }
    }

    /// `bed/stats`: z_b and the flux q (eq. 45) on the x–y nodes (BED_LAYOUT).
    fn bed_stats_len(&self) -> usize {
        self.grid.as_ref().map_or(0, |g| 4 * g.nx() * g.ny())
    }

    fn write_bed_stats(&mut self, out: &mut [f64]) {
        if let Some(b) = self.bed_stats() {
            let m = b.zb.len();
            out[..m].copy_from_slice(&b.zb);
            for (c, q) in b.q.iter().enumerate() {
                out[(1 + c) * m..(2 + c) * m].copy_from_slice(q);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagnostics_fit_the_ready_status() {
        let text = schemas::diagnostics::encode(&DIAGNOSTICS).unwrap();
        assert_eq!(schemas::diagnostics::decode(&text).unwrap().len(), DIAGNOSTICS.len());
    }
}
