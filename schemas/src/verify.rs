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

    /// A lower bound: passes when measured ≥ reference (tolerance 0).
    pub fn at_least(case: impl Into<String>, quantity: impl Into<String>, measured: f64, reference: f64) -> Self {
        let pass = measured >= reference;
        Self { case: case.into(), quantity: quantity.into(), measured, reference, tolerance: 0.0, pass }
    }
}

/// Least-squares line y ≈ a + b x: `(a, b)`.
pub fn linear_fit(x: &[f64], y: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    let b = sxy / sxx;
    (my - b * mx, b)
}

/// Least-squares slope of log y against log x: the order of a convergence study.
pub fn log_slope(x: &[f64], y: &[f64]) -> f64 {
    let (lx, ly): (Vec<f64>, Vec<f64>) = x.iter().zip(y).map(|(a, b)| (a.ln(), b.ln())).unzip();
    linear_fit(&lx, &ly).1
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_recover_exact_laws() {
        let (a, b) = linear_fit(&[0.0, 1.0, 2.0], &[1.0, 3.0, 5.0]);
        assert!((a - 1.0).abs() < 1e-15 && (b - 2.0).abs() < 1e-15);
        let h = [0.1, 0.05, 0.025];
        let e: Vec<f64> = h.iter().map(|h: &f64| 3.0 * h.powi(3)).collect();
        assert!((log_slope(&h, &e) - 3.0).abs() < 1e-12);
        assert!(Row::at_least("c", "q", 2.0, 1.5).pass && !Row::at_least("c", "q", 1.0, 1.5).pass);
    }
}
