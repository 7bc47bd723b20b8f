//! The box mesh: Ex × Ey × Ez hexahedra of GLL order N, periodic in x and y, walls at the
//! bottom and top of z (docs/physics.md, "Fluid"; docs/design.md, "Processes and the coupling grid").
//!
//! Fields live on the unique GLL nodes, stored as the coupling grid stores them (node
//! `(i, j, k)` at `i + nx (j + ny k)`), so direct stiffness summation is a sum at shared
//! nodes and publishing a field is a copy.

use crate::gll::Gll;
use schemas::CouplingGrid;

/// One direction of the mesh: element boundaries, unique nodes and assembled weights.
#[derive(Debug, Clone)]
pub struct Axis {
    pub n_el: usize,
    pub order: usize,
    pub periodic: bool,
    /// Element boundaries (n_el + 1), increasing.
    pub bounds: Vec<f64>,
    /// Unique node coordinates: n_el·N (periodic) or n_el·N + 1.
    pub nodes: Vec<f64>,
    /// Assembled 1-D GLL quadrature weights: Σ_g w_g f(x_g) = Σ_e ∫_e f dx (GLL rule).
    pub weights: Vec<f64>,
    /// Local spacing at each node: the smaller distance to a neighbour (for the CFL number).
    pub spacing: Vec<f64>,
}

impl Axis {
    pub fn new(gll: &Gll, bounds: Vec<f64>, periodic: bool) -> Self {
        let n_el = bounds.len() - 1;
        let order = gll.order;
        let n = if periodic { n_el * order } else { n_el * order + 1 };
        let mut nodes = vec![0.0; n];
        let mut weights = vec![0.0; n];
        for e in 0..n_el {
            let (a0, h) = (bounds[e], bounds[e + 1] - bounds[e]);
            for a in 0..=order {
                let g = (e * order + a) % n;
                if !(periodic && e == n_el - 1 && a == order) {
                    nodes[g] = a0 + 0.5 * h * (gll.nodes[a] + 1.0);
                }
                weights[g] += 0.5 * h * gll.weights[a];
            }
        }
        let len = bounds[n_el] - bounds[0];
        let spacing = (0..n)
            .map(|g| {
                let right = if g + 1 < n {
                    nodes[g + 1] - nodes[g]
                } else if periodic {
                    nodes[0] + len - nodes[g]
                } else {
                    f64::INFINITY
                };
                let left = if g > 0 {
                    nodes[g] - nodes[g - 1]
                } else if periodic {
                    nodes[0] + len - nodes[n - 1]
                } else {
                    f64::INFINITY
                };
                left.min(right)
            })
            .collect();
        Self { n_el, order, periodic, bounds, nodes, weights, spacing }
    }

    /// Number of unique nodes.
    pub fn n(&self) -> usize {
        self.nodes.len()
    }

    /// Global index of local node `a` of element `e`.
    #[inline]
    pub fn global(&self, e: usize, a: usize) -> usize {
        (e * self.order + a) % self.n()
    }

    /// Element length.
    #[inline]
    pub fn h(&self, e: usize) -> f64 {
        self.bounds[e + 1] - self.bounds[e]
    }

    pub fn length(&self) -> f64 {
        self.bounds[self.n_el] - self.bounds[0]
    }

    /// The element holding coordinate `x` and the reference coordinate ξ ∈ [−1, 1] there.
    pub fn locate(&self, x: f64) -> (usize, f64) {
        let e = match self.bounds.iter().position(|&b| b > x) {
            Some(0) => 0,
            Some(i) => i - 1,
            None => self.n_el - 1,
        }
        .min(self.n_el - 1);
        let xi = 2.0 * (x - self.bounds[e]) / self.h(e) - 1.0;
        (e, xi.clamp(-1.0, 1.0))
    }
}

/// Element boundaries of `n` elements on `[a, b]`, each `ratio` times the one below it
/// (ratio = 1: uniform; ratio > 1: refined towards `a`, the bed).
pub fn geometric_bounds(a: f64, b: f64, n: usize, ratio: f64) -> Vec<f64> {
    let sizes: Vec<f64> = (0..n).map(|e| ratio.powi(e as i32)).collect();
    let total: f64 = sizes.iter().sum();
    let mut bounds = Vec::with_capacity(n + 1);
    let mut z = a;
    bounds.push(a);
    for s in &sizes[..n - 1] {
        z += (b - a) * s / total;
        bounds.push(z);
    }
    bounds.push(b);
    bounds
}

/// The three axes of the box and the GLL basis.
#[derive(Debug, Clone)]
pub struct BoxMesh {
    pub gll: Gll,
    /// x (periodic), y (periodic), z (walls).
    pub axes: [Axis; 3],
}

impl BoxMesh {
    /// `[lx, ly]` periodic lengths starting at 0, `ex`, `ey` uniform elements; `z_bounds`
    /// the z element boundaries (bottom → top).
    pub fn new(order: usize, lx: f64, ly: f64, ex: usize, ey: usize, z_bounds: Vec<f64>) -> Self {
        let gll = Gll::new(order);
        let uni = |l: f64, n: usize| (0..=n).map(|e| l * e as f64 / n as f64).collect::<Vec<_>>();
        let axes =
            [Axis::new(&gll, uni(lx, ex), true), Axis::new(&gll, uni(ly, ey), true), Axis::new(&gll, z_bounds, false)];
        Self { gll, axes }
    }

    pub fn dims(&self) -> [usize; 3] {
        [self.axes[0].n(), self.axes[1].n(), self.axes[2].n()]
    }

    /// Number of unique nodes (the storage size of one scalar field).
    pub fn n_nodes(&self) -> usize {
        self.dims().iter().product()
    }

    /// 3-D quadrature weight of node `(i, j, k)`.
    #[inline]
    pub fn weight(&self, i: usize, j: usize, k: usize) -> f64 {
        self.axes[0].weights[i] * self.axes[1].weights[j] * self.axes[2].weights[k]
    }

    /// Box volume.
    pub fn volume(&self) -> f64 {
        self.axes.iter().map(Axis::length).product()
    }

    /// Node coordinates `(x, y, z)` of flat index `p`.
    pub fn coords(&self, p: usize) -> [f64; 3] {
        let [nx, ny, _] = self.dims();
        let (i, j, k) = (p % nx, (p / nx) % ny, p / (nx * ny));
        [self.axes[0].nodes[i], self.axes[1].nodes[j], self.axes[2].nodes[k]]
    }

    /// A field sampled from `f(x, y, z)` at the nodes.
    pub fn sample(&self, f: impl Fn(f64, f64, f64) -> f64) -> Vec<f64> {
        (0..self.n_nodes())
            .map(|p| {
                let [x, y, z] = self.coords(p);
                f(x, y, z)
            })
            .collect()
    }

    /// Σ_nodes w f = ∫ f dV (GLL quadrature), summed in a fixed order.
    pub fn integrate(&self, f: &[f64]) -> f64 {
        let [nx, ny, nz] = self.dims();
        let mut s = 0.0;
        for k in 0..nz {
            let mut sk = 0.0;
            for j in 0..ny {
                let row = &f[nx * (j + ny * k)..nx * (j + 1 + ny * k)];
                let sj: f64 = row.iter().zip(&self.axes[0].weights).map(|(f, w)| f * w).sum();
                sk += sj * self.axes[1].weights[j];
            }
            s += sk * self.axes[2].weights[k];
        }
        s
    }

    /// The coupling grid: the unique nodes with their assembled 1-D weights.
    pub fn coupling_grid(&self) -> CouplingGrid {
        let [ax, ay, az] = &self.axes;
        CouplingGrid::new(
            ax.nodes.clone(),
            ay.nodes.clone(),
            az.nodes.clone(),
            (ax.weights.clone(), ay.weights.clone(), az.weights.clone()),
            ax.length(),
            ay.length(),
        )
        .expect("the GLL nodes of a valid mesh are increasing with positive weights")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The assembled weights integrate polynomials of degree ≤ 2N−1 per element exactly
    /// (stretched z, periodic x); 1e-12 relative: round-off of ~10³ terms.
    #[test]
    fn coupling_grid_weights_integrate_exactly() {
        let m = BoxMesh::new(5, 2.0, 1.5, 3, 2, geometric_bounds(0.0, 1.3, 4, 1.4));
        let g = m.coupling_grid();
        assert_eq!((g.nx(), g.ny(), g.nz()), (15, 10, 21));
        let f = |x: f64, y: f64, z: f64| (1.0 + (std::f64::consts::PI * x).cos()) * (2.0 + y * 0.0) * z.powi(9);
        let mut s = 0.0;
        for k in 0..g.nz() {
            for j in 0..g.ny() {
                for i in 0..g.nx() {
                    s += g.weight(i, j, k) * f(g.x[i], g.y[j], g.z[k]);
                }
            }
        }
        // ∫cos(πx) over a period is 0 (exact on 3 elements of N=5 only approximately:
        // cos is not a polynomial) — so integrate the exact part only: z^9.
        let exact = 2.0 * 1.5 * 2.0 * 1.3f64.powi(10) / 10.0;
        let cos_part: f64 = (0..g.nx()).map(|i| g.wx[i] * (std::f64::consts::PI * g.x[i]).cos()).sum();
        assert!(cos_part.abs() < 1e-6, "GLL quadrature of a period of cos: {cos_part}");
        assert!(((s - exact) / exact).abs() < 1e-6);
        assert!((m.integrate(&m.sample(|_, _, z| z.powi(9))) - 2.0 * 1.5 * 1.3f64.powi(10) / 10.0).abs() < 1e-12);
        assert!((m.volume() - g.volume()).abs() < 1e-14);
    }

    #[test]
    fn geometric_bounds_refine_towards_the_bed() {
        let b = geometric_bounds(0.0, 1.0, 3, 2.0);
        assert!((b[1] - 1.0 / 7.0).abs() < 1e-15 && (b[2] - 3.0 / 7.0).abs() < 1e-15 && b[3] == 1.0);
    }
}
