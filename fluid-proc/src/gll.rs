//! Gauss–Lobatto–Legendre (GLL) basis of order N on the reference interval [−1, 1]:
//! nodes, weights, the collocation derivative matrix and Lagrange interpolation matrices
//! (docs/physics.md, "Fluid": GLL nodes of order N = 2…16). Also Gauss–Legendre points for the
//! 3/2 over-integration of the convective term.

/// Supported polynomial orders.
pub const ORDER_MIN: usize = 2;
pub const ORDER_MAX: usize = 16;

/// The 1-D GLL basis of order `n` (n + 1 nodes).
#[derive(Debug, Clone)]
pub struct Gll {
    pub order: usize,
    /// Nodes ξ_0 = −1 < … < ξ_N = 1.
    pub nodes: Vec<f64>,
    /// Quadrature weights ρ_a (exact for polynomials of degree ≤ 2N − 1).
    pub weights: Vec<f64>,
    /// Derivative matrix, row-major: `d[a * (N+1) + b] = ℓ_b'(ξ_a)`.
    pub d: Vec<f64>,
}

/// Legendre P_n(x) and P_{n−1}(x) by the three-term recurrence.
fn legendre(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    if n == 0 {
        return (1.0, 0.0);
    }
    for k in 2..=n {
        let kf = k as f64;
        let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
        p0 = p1;
        p1 = p2;
    }
    (p1, p0)
}

impl Gll {
    /// The basis of order `n`; `n` must lie in `ORDER_MIN..=ORDER_MAX` (checked by the
    /// parameter validation; orders up to 40 are numerically fine).
    pub fn new(n: usize) -> Self {
        assert!(n >= 1, "GLL order {n}");
        let np = n + 1;
        let mut nodes = vec![0.0; np];
        for (i, x) in nodes.iter_mut().enumerate() {
            // Chebyshev–Gauss–Lobatto start, Newton on (x P_N − P_{N−1}) = 0, whose interior
            // roots are those of P_N' (Canuto et al., Spectral Methods, §2.3).
            let mut xi = -(std::f64::consts::PI * i as f64 / n as f64).cos();
            for _ in 0..100 {
                let (pn, pm) = legendre(n, xi);
                let dx = (xi * pn - pm) / (np as f64 * pn);
                xi -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            *x = xi;
        }
        nodes[0] = -1.0;
        nodes[n] = 1.0;
        for i in 0..np / 2 {
            // enforce the exact symmetry of the node set
            let s = 0.5 * (nodes[n - i] - nodes[i]);
            nodes[i] = -s;
            nodes[n - i] = s;
        }
        if np % 2 == 1 {
            nodes[n / 2] = 0.0;
        }
        let weights = nodes
            .iter()
            .map(|&x| {
                let (pn, _) = legendre(n, x);
                2.0 / ((n * np) as f64 * pn * pn)
            })
            .collect();
        let d = derivative_matrix(&nodes);
        Self { order: n, nodes, weights, d }
    }

    pub fn np(&self) -> usize {
        self.order + 1
    }
}

/// Barycentric weights λ_j = 1 / Π_{k≠j} (x_j − x_k).
fn barycentric_weights(x: &[f64]) -> Vec<f64> {
    (0..x.len()).map(|j| 1.0 / (0..x.len()).filter(|&k| k != j).map(|k| x[j] - x[k]).product::<f64>()).collect()
}

/// Collocation derivative matrix of the Lagrange basis on nodes `x` (row-major), with the
/// diagonal by the negative-sum rule so that constants differentiate to zero exactly.
pub fn derivative_matrix(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let lam = barycentric_weights(x);
    let mut d = vec![0.0; n * n];
    for i in 0..n {
        let mut s = 0.0;
        for j in 0..n {
            if i != j {
                let v = lam[j] / lam[i] / (x[i] - x[j]);
                d[i * n + j] = v;
                s += v;
            }
        }
        d[i * n + i] = -s;
    }
    d
}

/// Values of the Lagrange basis on nodes `x` at the point `y`: `ℓ_j(y)`.
pub fn lagrange_at(x: &[f64], y: f64) -> Vec<f64> {
    let lam = barycentric_weights(x);
    if let Some(j) = x.iter().position(|&xj| xj == y) {
        let mut v = vec![0.0; x.len()];
        v[j] = 1.0;
        return v;
    }
    let t: Vec<f64> = x.iter().zip(&lam).map(|(&xj, &l)| l / (y - xj)).collect();
    let s: f64 = t.iter().sum();
    t.into_iter().map(|v| v / s).collect()
}

/// Interpolation matrix from nodes `x` to points `y` (row-major, `y.len() × x.len()`).
pub fn interpolation_matrix(x: &[f64], y: &[f64]) -> Vec<f64> {
    y.iter().flat_map(|&yi| lagrange_at(x, yi)).collect()
}

/// Gauss–Legendre points and weights (m points, exact to degree 2m − 1).
pub fn gauss_legendre(m: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x = vec![0.0; m];
    let mut w = vec![0.0; m];
    for i in 0..m {
        let mut xi = -(std::f64::consts::PI * (i as f64 + 0.75) / (m as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (pm, pm1) = legendre(m, xi);
            dp = m as f64 * (pm1 - xi * pm) / (1.0 - xi * xi);
            let dx = pm / dp;
            xi -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let (pm, pm1) = legendre(m, xi);
        dp = if dp.is_finite() { m as f64 * (pm1 - xi * pm) / (1.0 - xi * xi) } else { dp };
        x[i] = xi;
        w[i] = 2.0 / ((1.0 - xi * xi) * dp * dp);
    }
    (x, w)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Quadrature exactness: ∫x^p dx over [−1,1] for p ≤ 2N − 1 (GLL) and ≤ 2m − 1 (GL);
    /// tolerance 1e-14, round-off of O(N) terms of size ≤ 2.
    #[test]
    fn quadratures_are_exact_to_their_degree() {
        for n in ORDER_MIN..=ORDER_MAX {
            let g = Gll::new(n);
            for p in 0..2 * n {
                let q: f64 = g.nodes.iter().zip(&g.weights).map(|(x, w)| w * x.powi(p as i32)).sum();
                let exact = if p % 2 == 1 { 0.0 } else { 2.0 / (p as f64 + 1.0) };
                assert!((q - exact).abs() < 1e-14, "GLL N={n} p={p}: {q} vs {exact}");
            }
            let (x, w) = gauss_legendre(n);
            for p in 0..2 * n {
                let q: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(p as i32)).sum();
                let exact = if p % 2 == 1 { 0.0 } else { 2.0 / (p as f64 + 1.0) };
                assert!((q - exact).abs() < 1e-14, "GL m={n} p={p}: {q} vs {exact}");
            }
        }
    }

    /// The derivative matrix differentiates x^p, p ≤ N, exactly (1e-11: the entries grow
    /// like N², and x^p' is O(N) near the ends).
    #[test]
    fn derivative_matrix_is_exact_for_polynomials() {
        for n in ORDER_MIN..=ORDER_MAX {
            let g = Gll::new(n);
            let np = n + 1;
            for p in 0..=n {
                for a in 0..np {
                    let du: f64 = (0..np).map(|b| g.d[a * np + b] * g.nodes[b].powi(p as i32)).sum();
                    let exact = if p == 0 { 0.0 } else { p as f64 * g.nodes[a].powi(p as i32 - 1) };
                    assert!((du - exact).abs() < 1e-11, "N={n} p={p} a={a}: {du} vs {exact}");
                }
            }
        }
    }

    #[test]
    fn interpolation_reproduces_polynomials() {
        let g = Gll::new(7);
        let y = [-0.93, -0.2, 0.0, 0.51, 1.0];
        let m = interpolation_matrix(&g.nodes, &y);
        for (r, &yi) in y.iter().enumerate() {
            let v: f64 = (0..8).map(|b| m[r * 8 + b] * g.nodes[b].powi(7)).sum();
            assert!((v - yi.powi(7)).abs() < 1e-14);
        }
    }
}
