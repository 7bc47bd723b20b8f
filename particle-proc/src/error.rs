//! Typed errors of the particle solver.

use schemas::ParamError;
use schemas::solver::SolverError;

/// A run-time failure of a DEM step: the particle index and the quantity (docs/design.md,
/// "Determinism, checkpoints, errors").
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("particle {index}: {quantity} = {value}: {message}")]
pub struct StepError {
    pub index: usize,
    /// `x`, `v`, `omega`, `overlap`, `z`, …
    pub quantity: &'static str,
    pub value: f64,
    pub message: String,
}

impl StepError {
    pub fn into_solver(self, step: u64) -> SolverError {
        SolverError::new(step, self.quantity, self.index as u64, self.value, self.message)
    }
}

/// Any error of the library.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemError {
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error(transparent)]
    Step(#[from] StepError),
    /// A saved bed or checkpoint that cannot be read.
    #[error("bad state data: {0}")]
    Data(String),
}
