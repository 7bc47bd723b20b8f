//! The fluid side of the coupling: [`FluidRole`] implements
//! [`CoupledSolver`] for the SEM solver, so the process shell
//! can drive it over IPC (docs/design.md, "Processes and the coupling grid").
//!
//! One-way coupling: `inputs()` is empty, φ_f = 1 and f_pf = 0 at no cost. Two-way:
//! `inputs()` = {φ, f_pf} and each step uses φ_f = 1 − φ and f_pf (eqs. 42–44). Only the
//! requested outputs are computed (∇p, ω, Du/Dt on demand).

use crate::error::FluidError;
use crate::params::FluidConfig;
use crate::solver::{FeedbackInput, FluidSolver};
use schemas::diagnostics::Diagnostic;
use schemas::solver::{CoupledSolver, Diagnostics, Role, SolverError};
use schemas::{CouplingGrid, Field, FieldMask, FieldsMut, FieldsRef, ParamError};

/// The diagnostic slots, in the order `FluidRole` sends their values (docs/design.md,
/// "Diagnostics").
pub const DIAGNOSTICS: [Diagnostic; 8] = [
    Diagnostic { name: "cfl", unit: "1", description: "largest Courant number of the step (of u^n)" },
    Diagnostic { name: "div_residual", unit: "U_tau/H", description: "largest residual of eq. 42 (div u - Q)" },
    Diagnostic {
        name: "kinetic_energy",
        unit: "U_tau^2 H^3",
        description: "fluid kinetic energy, 1/2 of the integral of |u|^2",
    },
    Diagnostic { name: "bulk_velocity", unit: "U_tau", description: "volume mean of u_x" },
    Diagnostic {
        name: "wall_shear",
        unit: "U_tau^2",
        description: "mean viscous shear stress nu du/dz at the bottom wall",
    },
    Diagnostic { name: "p_residual", unit: "1", description: "relative residual of the pressure solve" },
    Diagnostic { name: "p_iterations", unit: "count", description: "pressure-solve iterations (0: direct)" },
    Diagnostic { name: "g_x", unit: "U_tau^2/H", description: "driving pressure gradient along x" },
];

/// Fields the fluid can publish.
pub const PUBLISHABLE: [Field; 4] =
    [Field::Velocity, Field::PressureGradient, Field::Vorticity, Field::MaterialAcceleration];

pub struct FluidRole {
    solver: FluidSolver,
    outputs: FieldMask,
    two_way: bool,
    grid: CouplingGrid,
    /// φ_f = 1 − φ of the current step (reused buffer).
    phi_f: Vec<f64>,
}

impl std::fmt::Debug for FluidRole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FluidRole")
            .field("outputs", &self.outputs)
            .field("two_way", &self.two_way)
            .field("solver", &self.solver)
            .finish()
    }
}

fn solver_error(step: u64, e: FluidError) -> SolverError {
    match e {
        FluidError::NonFinite { step, field, component, node, value, .. } => {
            SolverError::new(step, format!("{field}[{component}]"), node as u64, value, e.to_string())
        }
        FluidError::Cfl { step, cfl, node, .. } => SolverError::new(step, "cfl", node as u64, cfl, e.to_string()),
        FluidError::VolumeFraction { step, node, value } => {
            SolverError::new(step, "phi", node as u64, 1.0 - value, e.to_string())
        }
        FluidError::BedHeight { node, value, .. } => SolverError::new(step, "z_b", node as u64, value, e.to_string()),
        FluidError::TimeStep(dt) => SolverError::new(step, "dt", u64::MAX, dt, e.to_string()),
        other => SolverError::new(step, "fluid", u64::MAX, f64::NAN, other.to_string()),
    }
}

impl FluidRole {
    /// `outputs`: the fields the particle side requests (a subset of [`PUBLISHABLE`]);
    /// `two_way`: whether φ and f_pf are fed back.
    pub fn new(cfg: FluidConfig, outputs: FieldMask, two_way: bool) -> Result<Self, FluidError> {
        if let Some(f) = outputs.fields().find(|f| !PUBLISHABLE.contains(f)) {
            return Err(ParamError::new("fluid.outputs", f.name(), "u, grad_p, omega, du_dt").into());
        }
        let solver = FluidSolver::new(cfg)?;
        let grid = solver.coupling_grid();
        Ok(Self { solver, outputs, two_way, grid, phi_f: Vec::new() })
    }

    /// As [`new`](Self::new), then the state of a checkpoint (the `initial = checkpoint`
    /// case: the shell reads the file and passes its bytes).
    pub fn from_checkpoint(
        cfg: FluidConfig,
        outputs: FieldMask,
        two_way: bool,
        bytes: &[u8],
    ) -> Result<Self, FluidError> {
        let mut r = Self::new(cfg, outputs, two_way)?;
        r.solver.restore(bytes)?;
        Ok(r)
    }

    pub fn solver(&self) -> &FluidSolver {
        &self.solver
    }

    pub fn solver_mut(&mut self) -> &mut FluidSolver {
        &mut self.solver
    }

    pub fn config(&self) -> &FluidConfig {
        &self.solver.cfg
    }

    /// τ_xz, u, w at the bed elevation z_b(x, y) (on the nx × ny coupling columns).
    pub fn bed_fields(&self, zb: &[f64]) -> Result<crate::bed::BedFields, SolverError> {
        self.solver.bed_fields(zb).map_err(|e| solver_error(self.solver.state.step, e))
    }

    fn diagnostics(&self) -> Diagnostics {
        let s = &self.solver.last;
        Diagnostics([
            s.cfl,
            s.div_residual,
            s.kinetic_energy,
            s.bulk_velocity,
            s.wall_shear,
            s.pressure.residual,
            s.pressure.iterations as f64,
            s.g_x,
        ])
    }
}

impl CoupledSolver for FluidRole {
    fn role(&self) -> Role {
        Role::Fluid
    }

    fn inputs(&self) -> FieldMask {
        if self.two_way { FieldMask::of(&[Field::VolumeFraction, Field::FeedbackForce]) } else { FieldMask::EMPTY }
    }

    fn outputs(&self) -> FieldMask {
        self.outputs
    }

    fn diagnostics(&self) -> &'static [Diagnostic] {
        &DIAGNOSTICS
    }

    fn grid(&self) -> Option<&CouplingGrid> {
        Some(&self.grid)
    }

    fn set_grid(&mut self, grid: CouplingGrid) -> Result<(), SolverError> {
        schemas::solver::accept_own_grid(&self.grid, &grid, self.solver.state.step)
    }

    fn advance(&mut self, step: u64, t: f64, dt: f64, input: FieldsRef<'_>) -> Result<Diagnostics, SolverError> {
        let now = self.solver.state.t;
        if (t - now).abs() > 1e-9 * now.abs().max(1.0) {
            return Err(SolverError::new(step, "t", u64::MAX, t, format!("the fluid state is at t = {now}")));
        }
        let n = self.solver.n();
        let result = if self.two_way {
            let need = self.inputs();
            if input.mask.0 & need.0 != need.0 || input.n_nodes != n {
                return Err(SolverError::new(
                    step,
                    "input",
                    u64::MAX,
                    input.n_nodes as f64,
                    format!("need {need:?} on {n} nodes, got {:?} on {}", input.mask, input.n_nodes),
                ));
            }
            let phi = input.field(Field::VolumeFraction).expect("mask checked");
            if let Some(node) = phi.iter().position(|v| !v.is_finite()) {
                return Err(SolverError::new(step, "phi", node as u64, phi[node], "non-finite volume fraction"));
            }
            self.phi_f.clear();
            self.phi_f.extend(phi.iter().map(|p| 1.0 - p));
            let f = |c| input.component(Field::FeedbackForce, c).expect("mask checked");
            let c = FeedbackInput { phi_f: &self.phi_f, f_pf: [f(0), f(1), f(2)] };
            self.solver.advance(dt, Some(c))
        } else {
            self.solver.advance(dt, None)
        };
        result.map_err(|e| solver_error(step, e))?;
        Ok(self.diagnostics())
    }

    fn publish(&mut self, mut out: FieldsMut<'_>) -> Result<(), SolverError> {
        let step = self.solver.state.step;
        if out.n_nodes != self.solver.n() {
            return Err(SolverError::new(
                step,
                "n_nodes",
                u64::MAX,
                out.n_nodes as f64,
                format!("the coupling grid has {} nodes", self.solver.n()),
            ));
        }
        if let Some(f) = out.mask.fields().find(|f| !self.outputs.contains(*f)) {
            return Err(SolverError::new(
                step,
                f.name(),
                u64::MAX,
                f64::NAN,
                format!("not among the outputs {:?}", self.outputs),
            ));
        }
        for f in out.mask.fields().collect::<Vec<_>>() {
            let v = match f {
                Field::Velocity => self.solver.state.u.clone(),
                Field::PressureGradient => self.solver.pressure_gradient(),
                Field::Vorticity => self.solver.vorticity(),
                Field::MaterialAcceleration => self.solver.material_acceleration(),
                _ => unreachable!("outputs are publishable fields"),
            };
            for (c, comp) in v.iter().enumerate() {
                if let Some(node) = comp.iter().position(|x| !x.is_finite()) {
                    return Err(SolverError::new(
                        step,
                        format!("{}[{c}]", f.name()),
                        node as u64,
                        comp[node],
                        "non-finite output",
                    ));
                }
                out.component_mut(f, c).expect("mask holds f").copy_from_slice(comp);
            }
        }
        Ok(())
    }

    fn checkpoint(&self) -> Vec<u8> {
        self.solver.checkpoint()
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), SolverError> {
        self.solver.restore(bytes).map_err(|e| solver_error(self.solver.state.step, e))
    }

    /// `bed/fluid` (two-way only: the fluid knows φ): z_b, τ_xz, u, w on the x–y nodes.
    fn bed_stats_len(&self) -> usize {
        if self.two_way { schemas::solver::FLUID_BED_LAYOUT.len() * self.grid.nx() * self.grid.ny() } else { 0 }
    }

    /// z_b is the φ = 0.1 crossing of the φ of the last step (φ_f history, so that a
    /// restored run gives the same), no particles before the first step.
    fn write_bed_stats(&mut self, out: &mut [f64]) {
        let m = self.grid.nx() * self.grid.ny();
        let phi: Vec<f64> = match self.solver.state.phi_hist.first() {
            Some(phi_f) => phi_f.iter().map(|v| 1.0 - v).collect(),
            None => vec![0.0; self.grid.n_nodes()],
        };
        let zb = self.grid.level_crossing(&phi, 0.1);
        out[..m].copy_from_slice(&zb);
        match self.bed_fields(&zb) {
            Ok(b) => {
                for (c, v) in [&b.tau_xz, &b.u, &b.w].into_iter().enumerate() {
                    out[(1 + c) * m..(2 + c) * m].copy_from_slice(v);
                }
            }
            // z_b lies in [z0, z1] by construction; should the evaluation still fail, the
            // sample says so rather than carrying stale numbers.
            Err(_) => out[m..].fill(f64::NAN),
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
