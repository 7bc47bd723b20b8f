//! Reference data of the verification cases, embedded from the copies in `src/reference/`
//! (each file keeps its source header; docs/validation.md lists them).

use crate::gll::lagrange_at;

/// `orr-sommerfeld/re7500.dat` (Nek5000 NekExamples os7000; Fischer, JCP 133, 1997).
pub const RE7500: &str = include_str!("reference/re7500.dat");
/// `analytic/eddy_uv_reference_values.csv`.
pub const EDDY_UV: &str = include_str!("reference/eddy_uv_reference_values.csv");
/// `channel/mkm180_summary.csv` (Moser, Kim & Mansour 1999, Re_τ = 178.12).
pub const MKM180: &str = include_str!("reference/mkm180_summary.csv");

/// Growth rate and frequency of the Re = 7500, α = 1 mode (`os_eigenvalues_check.txt`,
/// the Nek5000 constants).
pub const OS_GROWTH: f64 = 2.234975649e-3;
pub const OS_OMEGA: f64 = 0.2498915356;

fn numbers(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .filter_map(|l| {
            l.split(|c: char| c == ',' || c.is_whitespace()).filter(|s| !s.is_empty()).map(|s| s.parse().ok()).collect()
        })
        .collect()
}

/// The Orr–Sommerfeld eigenfunction on its Chebyshev–Gauss–Lobatto points y ∈ [0, 2],
/// interpolated by its Chebyshev (polynomial) interpolant.
#[derive(Debug, Clone)]
pub struct OsEigenfunction {
    y: Vec<f64>,
    cols: [Vec<f64>; 4],
}

impl OsEigenfunction {
    pub fn load() -> Self {
        let rows = numbers(RE7500);
        let y = rows.iter().map(|r| r[0]).collect();
        let cols = std::array::from_fn(|c| rows.iter().map(|r| r[c + 1]).collect());
        Self { y, cols }
    }

    pub fn points(&self) -> &[f64] {
        &self.y
    }

    /// (Re û, Im û, Re v̂, Im v̂) at wall-normal coordinate y ∈ [0, 2].
    pub fn at(&self, y: f64) -> (f64, f64, f64, f64) {
        let l = lagrange_at(&self.y, y);
        let v = |c: usize| self.cols[c].iter().zip(&l).map(|(a, b)| a * b).sum::<f64>();
        (v(0), v(1), v(2), v(3))
    }
}

/// Walsh's eddies with translation, exactly as the header of `eddy_uv_reference_values.csv`
/// gives them (Nek5000 short_tests/eddy): ν = 1/20, u0 = 1, v0 = 0.3.
pub fn eddy_uv(x: f64, y: f64, t: f64) -> [f64; 2] {
    let (nu, u0, v0) = (0.05, 1.0, 0.3);
    let (xi, eta) = (x - u0 * t, y - v0 * t);
    let e = (-25.0 * nu * t).exp();
    [
        u0 + e * (-(5.0 * eta).cos() + (3.0 * xi).sin() * (4.0 * eta).cos()),
        v0 + e * (-(5.0 * xi).sin() - 0.75 * (3.0 * xi).cos() * (4.0 * eta).sin()),
    ]
}

/// The rows (x, y, t, u, v, p) of the eddy reference table.
pub fn eddy_table() -> Vec<Vec<f64>> {
    numbers(EDDY_UV)
}

/// MKM Re_τ = 180 profiles: (y/h, y⁺, U⁺, u_rms⁺, v_rms⁺, w_rms⁺, uv⁺).
pub fn mkm180() -> Vec<Vec<f64>> {
    numbers(MKM180)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Our eddy formula reproduces the tabulated values (1e-14: the table's 16 digits).
    #[test]
    fn eddy_formula_matches_the_table() {
        let rows = eddy_table();
        assert!(rows.len() >= 8);
        for r in rows {
            let [u, v] = eddy_uv(r[0], r[1], r[2]);
            assert!((u - r[3]).abs() < 1e-14 && (v - r[4]).abs() < 1e-14, "{r:?}");
        }
    }

    /// The eigenfunction's 65 points lie within 1e-6 of the Chebyshev–Gauss–Lobatto points
    /// 1 − cos(πk/64), so its polynomial interpolant is well conditioned (a spectral
    /// representation); it vanishes at the walls.
    #[test]
    fn os_eigenfunction_is_on_chebyshev_points() {
        let os = OsEigenfunction::load();
        let m = os.points().len() - 1;
        assert_eq!(m, 64);
        for (k, y) in os.points().iter().enumerate() {
            assert!((y - (1.0 - (std::f64::consts::PI * k as f64 / m as f64).cos())).abs() < 1e-6, "k={k}");
        }
        let (a, b, c, d) = os.at(2.0);
        assert!(a.abs() + b.abs() + c.abs() + d.abs() < 1e-12);
        assert!(mkm180().len() > 60);
    }
}
