//! The verification suite behind `particle-proc verify`: each case measures a quantity and
//! compares it with a reference (exact solution, reference data file or formula).

/// One verification row.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Row {
    pub case: String,
    pub quantity: String,
    pub measured: f64,
    pub reference: f64,
    pub tolerance: f64,
    pub pass: bool,
}
