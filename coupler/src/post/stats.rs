//! The statistics of bed fields (docs/physics.md, "Bed statistics"): transport formulas, plane
//! means, coarse graining (eq. 46), power-law fits and the scatter about them (eq. 47), and
//! standard errors of time series by block averages.

use schemas::CouplingGrid;

/// Wong & Parker (2006), q* = 4.93 (θ − θ_c)^1.6.
pub fn wong_parker(theta: f64, theta_c: f64) -> f64 {
    4.93 * (theta - theta_c).max(0.0).powf(1.6)
}

/// Meyer-Peter & Müller (1948), q* = 8 (θ − 0.047)^1.5.
pub fn mpm(theta: f64) -> f64 {
    8.0 * (theta - 0.047).max(0.0).powf(1.5)
}

/// Periodic box average along one axis: at each node, the weighted mean over the nodes
/// within half-width `a/2` (periodic distance), weights `w` (quadrature weights).
/// `f` and `out` are read and written with `stride` (a column of an x–y field).
pub fn box_filter(c: &[f64], w: &[f64], period: f64, a: f64, f: &[f64], stride: usize, out: &mut [f64]) {
    let n = c.len();
    for i in 0..n {
        let (mut s, mut sw) = (0.0, 0.0);
        for j in 0..n {
            let d = (c[j] - c[i]).abs();
            if d.min(period - d) <= 0.5 * a + 1e-12 {
                s += w[j] * f[j * stride];
                sw += w[j];
            }
        }
        out[i * stride] = s / sw;
    }
}

/// Eq. 46: box average of an x–y field (index i + nx j) over a_x × a_y centred at each node.
pub fn coarse_grain(g: &CouplingGrid, field: &[f64], ax: f64, ay: f64) -> Vec<f64> {
    let (nx, ny) = (g.nx(), g.ny());
    let mut tmp = vec![0.0; nx * ny];
    for j in 0..ny {
        box_filter(&g.x, &g.wx, g.lx, ax, &field[j * nx..(j + 1) * nx], 1, &mut tmp[j * nx..(j + 1) * nx]);
    }
    let mut out = vec![0.0; nx * ny];
    for i in 0..nx {
        box_filter(&g.y, &g.wy, g.ly, ay, &tmp[i..], nx, &mut out[i..]);
    }
    out
}

/// Area-weighted mean of an x–y field (the plane average ⟨·⟩ of the paper).
pub fn area_mean(g: &CouplingGrid, f: &[f64]) -> f64 {
    let nx = g.nx();
    let s: f64 = f.iter().enumerate().map(|(k, v)| v * g.wx[k % nx] * g.wy[k / nx]).sum();
    s / (g.lx * g.ly)
}

/// Least-squares power law q = a x^b in log space over the pairs with x > 0 and q > 0;
/// `None` with fewer than two such pairs.
pub fn power_law_fit(pairs: &[(f64, f64)]) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> =
        pairs.iter().filter(|(x, q)| *x > 0.0 && *q > 0.0).map(|(x, q)| (x.ln(), q.ln())).collect();
    if pts.len() < 2 || pts.iter().all(|p| p.0 == pts[0].0) {
        return None;
    }
    let (x, y): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
    let (ln_a, b) = schemas::verify::linear_fit(&x, &y);
    Some((ln_a.exp(), b))
}

/// Eq. 47 (docs/physics.md note: squared residuals): the RMS of y − a x^b over the pairs
/// with x > 0, the power law fitted in log space to the same pairs; also the share of pairs
/// with x ≤ 0 (sub-critical points, which a log-log fit cannot hold). `None` without a fit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitScatter {
    pub sigma: f64,
    pub a: f64,
    pub b: f64,
    pub subcritical_share: f64,
}

pub fn fit_scatter(pairs: &[(f64, f64)]) -> Option<FitScatter> {
    let above: Vec<(f64, f64)> = pairs.iter().copied().filter(|p| p.0 > 0.0).collect();
    let (a, b) = power_law_fit(&above)?;
    let s: f64 = above.iter().map(|(x, y)| (y - a * x.powf(b)).powi(2)).sum();
    let sigma = (s / above.len() as f64).sqrt();
    Some(FitScatter { sigma, a, b, subcritical_share: 1.0 - above.len() as f64 / pairs.len() as f64 })
}

/// RMS of the values about `centre` (w_bed about 0, Fig. 8b).
pub fn rms_about(values: impl Iterator<Item = f64>, centre: f64) -> f64 {
    let (s, n) = values.fold((0.0, 0usize), |(s, n), v| (s + (v - centre).powi(2), n + 1));
    (s / n.max(1) as f64).sqrt()
}

/// Mean of a time series and its standard error from `blocks` contiguous block means
/// (s/√B over the block means: correlated samples within a block, nearly independent
/// blocks); the error is NaN with fewer than two blocks.
pub fn block_mean(series: &[f64], blocks: usize) -> (f64, f64) {
    let n = series.len();
    let mean = series.iter().sum::<f64>() / n.max(1) as f64;
    let b = blocks.min(n);
    if b < 2 {
        return (mean, f64::NAN);
    }
    let means: Vec<f64> = (0..b)
        .map(|k| {
            let c = &series[k * n / b..(k + 1) * n / b];
            c.iter().sum::<f64>() / c.len() as f64
        })
        .collect();
    let m = means.iter().sum::<f64>() / b as f64;
    let var = means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (b - 1) as f64;
    (mean, (var / b as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coarse_graining_keeps_constants_and_the_mean() {
        // Non-uniform (GLL-like) weights: the box average of a constant is that constant,
        // and a box as wide as the domain gives the area mean everywhere.
        let g = CouplingGrid::new(
            vec![0.0, 0.1, 0.35, 0.6, 0.8],
            vec![0.0, 0.2, 0.5],
            vec![0.0, 1.0],
            (vec![0.1, 0.2, 0.25, 0.23, 0.22], vec![0.3, 0.3, 0.4], vec![0.5, 0.5]),
            1.0,
            1.0,
        )
        .unwrap();
        let c = vec![2.5; 15];
        assert!(coarse_grain(&g, &c, 0.3, 0.3).iter().all(|v| (v - 2.5).abs() < 1e-14));
        let f: Vec<f64> = (0..15).map(|k| (k * k) as f64).collect();
        let full = coarse_grain(&g, &f, 1.0, 1.0);
        let m = area_mean(&g, &f);
        assert!(full.iter().all(|v| (v - m).abs() < 1e-12 * m), "{full:?} vs {m}");
        // One-node boxes change nothing (w f / w: round-off only).
        let same = coarse_grain(&g, &f, 1e-6, 1e-6);
        assert!(same.iter().zip(&f).all(|(a, b)| (a - b).abs() <= 1e-15 * b.abs()), "{same:?}");
    }

    #[test]
    fn power_law_fit_recovers_an_exact_law() {
        let pairs: Vec<(f64, f64)> = (1..20).map(|i| 0.01 * i as f64).map(|x| (x, 4.93 * x.powf(1.6))).collect();
        let (a, b) = power_law_fit(&pairs).unwrap();
        assert!((a - 4.93).abs() < 1e-10 && (b - 1.6).abs() < 1e-12, "{a} {b}");
        assert!(power_law_fit(&[(0.1, 1.0)]).is_none());
    }

    #[test]
    fn scatter_is_about_the_fit_over_the_supercritical_points() {
        // each x twice, at y (1 ± ε) of an exact law: the log-space fit keeps the exponent and
        // takes a (1 − ε²)^½ (the mean of ln(1 ± ε)); σ is then the RMS about that law
        let eps = 1e-3;
        let mut pairs: Vec<(f64, f64)> = (1..=100)
            .flat_map(|i| [1.0 + eps, 1.0 - eps].map(|f| (0.001 * i as f64, f * 2.0 * (0.001 * i as f64).powf(1.5))))
            .collect();
        let f = fit_scatter(&pairs).unwrap();
        let a = 2.0 * (1.0 - eps * eps).sqrt();
        assert!((f.b - 1.5).abs() < 1e-12 && (f.a / a - 1.0).abs() < 1e-12, "{f:?}");
        let rms = (pairs.iter().map(|(x, y)| (y - a * x.powf(1.5)).powi(2)).sum::<f64>() / 200.0).sqrt();
        assert!((f.sigma / rms - 1.0).abs() < 1e-9, "{} vs {rms}", f.sigma);
        // sub-critical points are reported, not fitted
        pairs.extend([(-0.01, 0.1), (0.0, 0.2)].repeat(100));
        let g = fit_scatter(&pairs).unwrap();
        assert!((g.subcritical_share - 0.5).abs() < 1e-15 && g.sigma == f.sigma);
    }

    #[test]
    fn block_errors_follow_the_independent_case() {
        // blocks of a constant: no error; alternating block means ±1 over B blocks:
        // s = √(B/(B−1)), error s/√B
        assert_eq!(block_mean(&[3.0; 40], 8), (3.0, 0.0));
        let s: Vec<f64> = (0..40).map(|i| if (i / 5) % 2 == 0 { 1.0 } else { -1.0 }).collect();
        let (m, e) = block_mean(&s, 8);
        assert!(m.abs() < 1e-15 && (e - (8.0f64 / 7.0).sqrt() / 8f64.sqrt()).abs() < 1e-14, "{e}");
        assert!(block_mean(&[1.0], 8).1.is_nan());
    }

    #[test]
    fn transport_formulas_match_the_reference_table() {
        // bedload_formulas.csv (reference data): θ = 0.1 → MPM 9.761213e-02, WP 4.484234e-02.
        assert!((mpm(0.1) - 9.761213e-2).abs() < 1e-7);
        assert!((wong_parker(0.1, 0.047) - 4.484234e-2).abs() < 1e-7);
        assert_eq!(wong_parker(0.01, 0.047), 0.0);
    }
}
