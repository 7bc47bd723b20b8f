//! Typed errors of the fluid solver core.

use schemas::ParamError;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FluidError {
    #[error(transparent)]
    Param(#[from] ParamError),
    /// A non-finite value in a field, named with its component, node and the step.
    #[error("step {step}: non-finite {field}[{component}] at node {node} (x, y, z) = {coords:?}: {value}")]
    NonFinite { step: u64, field: &'static str, component: usize, node: usize, coords: [f64; 3], value: f64 },
    /// The CFL number of a step exceeds the configured limit.
    #[error("step {step}: CFL {cfl:.4} at node {node} exceeds the limit fluid.cfl_max = {limit} (reduce dt)")]
    Cfl { step: u64, cfl: f64, limit: f64, node: usize },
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
