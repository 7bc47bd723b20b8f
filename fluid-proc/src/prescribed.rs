//! The prescribed-flow backend: a steady, analytically known fluid on a uniform coupling
//! grid, for one-way scenes that need no SEM (settling in fluid at rest, particles in a
//! laminar or log-law channel). It receives no feedback and steps in O(1).
//!
//! Coordinates as everywhere: x streamwise, y spanwise (both periodic), z up; the flow is
//! `u = (U(z), 0, 0)` above the virtual wall `z_wall`, zero below. Dimensionless as
//! docs/physics.md: viscosity 1/Re_τ, wall shear stress τ_w = G·h with h = z_top − z_wall.

use schemas::diagnostics::Diagnostic;
use schemas::error::check;
use schemas::solver::{CoupledSolver, Diagnostics, Role, SolverError};
use schemas::{CouplingGrid, Domain, Field, FieldMask, FieldsMut, FieldsRef, ParamError};
use serde::{Deserialize, Serialize};

/// Von Kármán constant of the log law (Reichardt's fit uses it too).
const KAPPA: f64 = 0.41;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// u = 0 everywhere.
    Rest,
    /// Laminar open channel driven by G, free-slip top: U = Re_τ G (ζ h − ζ²/2), ζ = z − z_wall.
    Laminar,
    /// Reichardt's smooth-wall profile, U⁺(ζ⁺) = ln(1 + κζ⁺)/κ + 7.8 (1 − e^(−ζ⁺/11) − (ζ⁺/11) e^(−ζ⁺/3)),
    /// ζ⁺ = ζ Re_τ √(G h) (linear near the wall, log law beyond ζ⁺ ≈ 30).
    LogLaw,
}

/// The `[fluid.prescribed]` section of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PrescribedParams {
    /// Velocity profile (default `rest`).
    pub profile: Profile,
    /// The box, Re_τ and G (along x): the scene's `[domain]` (not a key of this section).
    #[serde(skip)]
    pub domain: Domain,
    /// Height of the virtual wall below which the fluid is at rest (default 0).
    pub z_wall: f64,
    /// Coupling-grid nodes (nx, ny, nz) (default 32 × 16 × 33).
    pub nodes: [usize; 3],
}

impl Default for PrescribedParams {
    fn default() -> Self {
        Self { profile: Profile::Rest, domain: Domain::default(), z_wall: 0.0, nodes: [32, 16, 33] }
    }
}

impl PrescribedParams {
    /// The one validation pass.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.domain.validate().map_err(|e| e.within("domain"))?;
        match self.domain.forcing.constant_gradient() {
            Some([gx, 0.0, 0.0]) if gx >= 0.0 => {}
            _ => {
                return Err(ParamError::new(
                    "domain.forcing",
                    format!("{:?}", self.domain.forcing),
                    "a pressure gradient G = (g, 0, 0) with g >= 0 (a prescribed flow is driven by a constant G along x)",
                ));
            }
        }
        for (name, n) in ["nodes[0]", "nodes[1]", "nodes[2]"].iter().zip(self.nodes) {
            check::int_in(name, n as i64, 2, 4096)?;
        }
        check::in_closed("z_wall", self.z_wall, 0.0, self.domain.lz * (1.0 - 1e-9))?;
        Ok(())
    }
}

/// A steady prescribed flow serving the fields a particle model requests.
#[derive(Debug, Clone)]
pub struct PrescribedFlow {
    params: PrescribedParams,
    grid: CouplingGrid,
    outputs: FieldMask,
}

impl PrescribedFlow {
    /// `outputs`: the fields the particle side needs (any subset of u, ∇p, ω, Du/Dt).
    pub fn new(params: PrescribedParams, outputs: FieldMask) -> Result<Self, ParamError> {
        params.validate()?;
        let fluid_fields =
            FieldMask::of(&[Field::Velocity, Field::PressureGradient, Field::Vorticity, Field::MaterialAcceleration]);
        if outputs.0 & !fluid_fields.0 != 0 {
            return Err(ParamError::new("outputs", format!("{outputs:?}"), format!("a subset of {fluid_fields:?}")));
        }
        let d = &params.domain;
        let grid = CouplingGrid::uniform(params.nodes, d.lx, d.ly, 0.0, d.lz)?;
        Ok(Self { params, grid, outputs })
    }

    /// U(z) and dU/dz.
    pub fn profile(&self, z: f64) -> (f64, f64) {
        let p = &self.params;
        let (h, re_tau) = (p.domain.lz - p.z_wall, p.domain.re_tau);
        let g = p.domain.forcing.constant_gradient().map_or(0.0, |g| g[0]);
        let zeta = z - p.z_wall;
        if zeta <= 0.0 {
            return (0.0, 0.0);
        }
        match p.profile {
            Profile::Rest => (0.0, 0.0),
            Profile::Laminar => (re_tau * g * (zeta * h - 0.5 * zeta * zeta), re_tau * g * (h - zeta)),
            Profile::LogLaw => {
                let u_tau = (g * h).sqrt();
                let scale = re_tau * u_tau; // ζ⁺ = ζ · scale
                let zp = zeta * scale;
                let e11 = (-zp / 11.0).exp();
                let e3 = (-zp / 3.0).exp();
                let up = (1.0 + KAPPA * zp).ln() / KAPPA + 7.8 * (1.0 - e11 - zp / 11.0 * e3);
                let dup = 1.0 / (1.0 + KAPPA * zp) + 7.8 * (e11 / 11.0 - e3 / 11.0 + zp / 33.0 * e3);
                (u_tau * up, u_tau * dup * scale)
            }
        }
    }
}

impl CoupledSolver for PrescribedFlow {
    fn role(&self) -> Role {
        Role::Fluid
    }
    fn inputs(&self) -> FieldMask {
        FieldMask::EMPTY
    }
    fn outputs(&self) -> FieldMask {
        self.outputs
    }
    fn diagnostics(&self) -> &'static [Diagnostic] {
        &[Diagnostic { name: "u_max", unit: "U_tau", description: "largest u_x of the prescribed profile" }]
    }
    fn grid(&self) -> Option<&CouplingGrid> {
        Some(&self.grid)
    }
    fn set_grid(&mut self, grid: CouplingGrid) -> Result<(), SolverError> {
        schemas::solver::accept_own_grid(&self.grid, &grid, 0)
    }
    fn advance(&mut self, _step: u64, _t: f64, _dt: f64, _input: FieldsRef<'_>) -> Result<Diagnostics, SolverError> {
        let mut d = Diagnostics::default();
        d.0[0] = self.grid.z.iter().map(|z| self.profile(*z).0).fold(0.0, f64::max);
        Ok(d)
    }
    fn publish(&mut self, mut out: FieldsMut<'_>) -> Result<(), SolverError> {
        let plane = self.grid.nx() * self.grid.ny();
        for f in out.mask.fields().collect::<Vec<_>>() {
            out.field_mut(f).expect("mask carries f").fill(0.0);
        }
        let profile: Vec<(f64, f64)> = self.grid.z.iter().map(|z| self.profile(*z)).collect();
        let fill = |dst: &mut [f64], value: &dyn Fn(usize) -> f64| {
            for (k, layer) in dst.chunks_mut(plane).enumerate() {
                layer.fill(value(k));
            }
        };
        if let Some(ux) = out.component_mut(Field::Velocity, 0) {
            fill(ux, &|k| profile[k].0);
        }
        // ω = ∇×(U(z), 0, 0) = (0, dU/dz, 0).
        if let Some(wy) = out.component_mut(Field::Vorticity, 1) {
            fill(wy, &|k| profile[k].1);
        }
        // ∇p = 0 (G is added by the particle side) and Du/Dt = 0 for a steady parallel flow.
        Ok(())
    }
    fn checkpoint(&self) -> Vec<u8> {
        Vec::new()
    }
    fn restore(&mut self, bytes: &[u8]) -> Result<(), SolverError> {
        if bytes.is_empty() {
            Ok(())
        } else {
            Err(SolverError::new(0, "checkpoint", u64::MAX, bytes.len() as f64, "a prescribed flow has no state"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flow(profile: Profile) -> PrescribedFlow {
        let p = PrescribedParams { profile, z_wall: 0.2, domain: Domain::of_box(1.0, 0.5, 1.2), ..Default::default() };
        PrescribedFlow::new(p, FieldMask::of(&[Field::Velocity, Field::Vorticity])).unwrap()
    }

    #[test]
    fn laminar_profile_satisfies_the_momentum_balance() {
        // ν U'' = −G and ν U'(z_wall) = G h: the exact open-channel solution.
        let f = flow(Profile::Laminar);
        let (h, nu) = (1.0, 1.0 / 180.0);
        let eps = 1e-4;
        let z = 0.7;
        let d2 = (f.profile(z + eps).0 - 2.0 * f.profile(z).0 + f.profile(z - eps).0) / (eps * eps);
        assert!((nu * d2 + 1.0).abs() < 1e-5, "ν U'' = {}", nu * d2);
        assert!((nu * f.profile(0.2 + 1e-12).1 - h).abs() < 1e-9);
        assert!(f.profile(1.2).1.abs() < 1e-12, "free-slip top");
    }

    #[test]
    fn log_law_has_unit_wall_shear_and_log_slope() {
        let f = flow(Profile::LogLaw);
        // ν dU/dz at the wall = u_τ² = G h = 1.
        assert!((f.profile(0.2 + 1e-9).1 / 180.0 - 1.0).abs() < 1e-6);
        // In the log region dU⁺/d ln ζ⁺ → 1/κ (Reichardt's tail decays like e^(−ζ⁺/11)).
        let (z1, z2) = (0.2 + 200.0 / 180.0 * 0.5, 0.2 + 400.0 / 180.0 * 0.5);
        let slope = (f.profile(z2).0 - f.profile(z1).0) / ((z2 - 0.2) / (z1 - 0.2)).ln();
        assert!((slope * KAPPA - 1.0).abs() < 0.02, "slope {slope}");
    }

    #[test]
    fn publishes_only_requested_fields_and_rejects_bad_input() {
        let mut f = flow(Profile::Laminar);
        let n = f.grid().unwrap().n_nodes();
        let mut out = schemas::NodeFields::zeros(f.outputs(), n);
        f.publish(out.as_mut()).unwrap();
        let g = f.grid().unwrap().clone();
        let k = g.nz() - 1;
        let top = out.component(Field::Velocity, 0).unwrap()[g.index(3, 2, k)];
        assert!((top - f.profile(g.z[k]).0).abs() < 1e-12 && top > 0.0);
        assert!(out.component(Field::Vorticity, 0).unwrap().iter().all(|v| *v == 0.0));
        let bad = PrescribedParams { nodes: [1, 4, 4], ..Default::default() };
        assert_eq!(PrescribedFlow::new(bad, FieldMask::EMPTY).unwrap_err().key, "nodes[0]");
        let bad = FieldMask::of(&[Field::VolumeFraction]);
        assert_eq!(PrescribedFlow::new(PrescribedParams::default(), bad).unwrap_err().key, "outputs");
    }
}
