//! One row of a verification suite (`verify [--json]` of every process): a measured quantity
//! against its reference, passing when |measured − reference| ≤ tolerance.

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Row {
    /// The case (`restitution`, `poiseuille_open`, `replay` …).
    pub case: String,
    pub quantity: String,
    pub measured: f64,
    pub reference: f64,
    pub tolerance: f64,
    pub pass: bool,
}

impl Row {
    pub fn new(
        case: impl Into<String>,
        quantity: impl Into<String>,
        measured: f64,
        reference: f64,
        tolerance: f64,
    ) -> Self {
        let pass = (measured - reference).abs() <= tolerance;
        Self { case: case.into(), quantity: quantity.into(), measured, reference, tolerance, pass }
    }
}

/// The rows as an aligned table.
pub fn table(rows: &[Row]) -> String {
    let mut s =
        format!("{:<30} {:<58} {:>13} {:>13} {:>10} pass\n", "case", "quantity", "measured", "reference", "tolerance");
    for r in rows {
        s += &format!(
            "{:<30} {:<58} {:>13.6e} {:>13.6e} {:>10.3e} {}\n",
            r.case, r.quantity, r.measured, r.reference, r.tolerance, r.pass
        );
    }
    s
}
