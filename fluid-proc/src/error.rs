//! Typed errors of the fluid solver core.

use schemas::ParamError;

/// The advice of a CFL stop. The PN–PN pressure solve is exact up to round-off except for
/// the part of its right-hand side along the null mode (∫Q of eq. 42 not zero), so its
/// residual measures that part: 1e-8–1e-5 of the right-hand side in stable two-way runs, and
/// growing 1.5× per step to order 1 in the loop that the undropped null mode of the FDM made
/// (results/scaled/README.md §8; fixed). Above 0.1 the advice names a growing divergence
/// source instead of Δt.
fn cfl_advice(p_residual: f64) -> String {
    if p_residual > 0.1 {
        format!(
            "the previous step's pressure solve left a residual of {p_residual:.2} of its right-hand side: the \
             two-way divergence source Q of eq. 42 is growing, which a smaller dt does not cure \
             (docs/physics.md, \"Divergence source\")"
        )
    } else {
        "reduce dt".to_string()
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FluidError {
    #[error(transparent)]
    Param(#[from] ParamError),
    /// A non-finite value in a field, named with its component, node and the step.
    #[error("step {step}: non-finite {field}[{component}] at node {node} (x, y, z) = {coords:?}: {value}")]
    NonFinite { step: u64, field: &'static str, component: usize, node: usize, coords: [f64; 3], value: f64 },
    /// The CFL number of a step exceeds the configured limit. `p_residual` is the previous
    /// step's pressure-solve residual: its advice tells a flow that is too fast for Δt from a
    /// growing divergence source, which a smaller Δt does not cure.
    #[error("step {step}: CFL {cfl:.4} at node {node} exceeds the limit fluid.cfl_max = {limit} ({})", cfl_advice(*.p_residual))]
    Cfl { step: u64, cfl: f64, limit: f64, node: usize, p_residual: f64 },
    /// An input array of the wrong size.
    #[error("input `{field}` has {len} values, expected {expected}")]
    InputLength { field: &'static str, len: usize, expected: usize },
    /// A volume fraction φ_f outside (0, 1].
    #[error("step {step}: fluid volume fraction phi_f at node {node} = {value}: allowed (0, 1]")]
    VolumeFraction { step: u64, node: usize, value: f64 },
    /// A bed elevation outside the box.
    #[error("bed elevation z_b at (x, y) node {node} = {value}: allowed [{z0}, {z1}]")]
    BedHeight { node: usize, value: f64, z0: f64, z1: f64 },
    /// The PN–PN−2 pressure solve stopped above its tolerance.
    #[error(
        "step {step}: PN-PN-2 pressure solve (E = D B^-1 D^T) reached residual {residual:e} after {iterations} \
         iterations, above fluid.pcg_tol = {tol:e} (raise fluid.pcg_max_iter or fluid.pcg_tol)"
    )]
    PressureNotConverged { step: u64, iterations: usize, residual: f64, tol: f64 },
    #[error("time step dt = {0}: allowed a finite value > 0")]
    TimeStep(f64),
    #[error("fast diagonalisation setup: {0}")]
    Fdm(#[from] crate::fdm::FdmError),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cfl_stop_names_the_growing_divergence_source() {
        let cfl =
            |p_residual| FluidError::Cfl { step: 43, cfl: 0.657, limit: 0.5, node: 55131, p_residual }.to_string();
        assert!(cfl(2e-5).ends_with("(reduce dt)"), "{}", cfl(2e-5));
        let grown = cfl(1.4);
        assert!(grown.contains("residual of 1.40") && grown.contains("divergence source Q"), "{grown}");
        assert!(!grown.contains("reduce dt"), "{grown}");
    }
}
