//! Bed-level 2-D fields for a given bed elevation z_b(x, y) (docs/physics.md, "Bed statistics"):
//! the fluid shear stress τ_xz = ν(∂u/∂z + ∂w/∂x) and the velocities u, w there, by the
//! element's own polynomial in z (spectral interpolation) on every (x, y) node column.

use crate::error::FluidError;
use crate::gll::lagrange_at;
use crate::solver::FluidSolver;

/// Fields on the (x, y) nodes of the coupling grid, index i + nx j.
#[derive(Debug, Clone, PartialEq)]
pub struct BedFields {
    pub tau_xz: Vec<f64>,
    pub u: Vec<f64>,
    pub w: Vec<f64>,
}

impl FluidSolver {
    /// τ_xz, u, w at z = z_b(x_i, y_j) (`zb` of length nx·ny, each within [z0, z1]).
    pub fn bed_fields(&self, zb: &[f64]) -> Result<BedFields, FluidError> {
        let [nx, ny, _] = self.ops.mesh.dims();
        if zb.len() != nx * ny {
            return Err(FluidError::InputLength { field: "z_b", len: zb.len(), expected: nx * ny });
        }
        let az = &self.ops.mesh.axes[2];
        let (z0, z1) = (az.bounds[0], az.bounds[az.n_el]);
        if let Some(node) = zb.iter().position(|z| !(z.is_finite() && *z >= z0 && *z <= z1)) {
            return Err(FluidError::BedHeight { node, value: zb[node], z0, z1 });
        }
        let n = self.n();
        let (mut dudz, mut dwdx) = (vec![0.0; n], vec![0.0; n]);
        self.install(|| {
            self.ops.deriv(2, &self.state.u[0], &mut dudz);
            self.ops.deriv(0, &self.state.u[2], &mut dwdx);
        });
        let nu = self.cfg.nu;
        let gll = &self.ops.mesh.gll;
        let mut out = BedFields { tau_xz: vec![0.0; nx * ny], u: vec![0.0; nx * ny], w: vec![0.0; nx * ny] };
        for (col, &z) in zb.iter().enumerate() {
            let (e, xi) = az.locate(z);
            let l = lagrange_at(&gll.nodes, xi);
            let at = |f: &[f64]| (0..gll.np()).map(|a| l[a] * f[col + nx * ny * az.global(e, a)]).sum::<f64>();
            out.tau_xz[col] = nu * (at(&dudz) + at(&dwdx));
            out.u[col] = at(&self.state.u[0]);
            out.w[col] = at(&self.state.u[2]);
        }
        Ok(out)
    }
}
