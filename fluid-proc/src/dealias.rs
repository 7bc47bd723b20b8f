//! 3/2 over-integration of the convective term (PHYSICS.md, "Time": optional dealiasing;
//! Deville, Fischer & Mund 2002, §6.4).
//!
//! Per element, u and its element-local gradient are interpolated to M = ⌈3(N+1)/2⌉
//! Gauss–Legendre points per direction, the product −(u·∇)u_c is formed there and tested
//! against the GLL basis with the fine quadrature (exact for the degree-3N integrand);
//! the element contributions are summed at shared nodes and divided by the assembled
//! mass: N(u) = W⁻¹ ∫ ℓ_i (−u·∇u) dV.

use crate::gll::{gauss_legendre, interpolation_matrix};
use crate::mesh::BoxMesh;
use crate::ops::Ops;
use crate::solver::Vec3;
use rayon::prelude::*;

#[derive(Debug, Clone)]
pub struct Dealias {
    m: usize,
    /// GLL → GL interpolation, M × (N+1), row-major.
    j: Vec<f64>,
    /// Its transpose, (N+1) × M.
    jt: Vec<f64>,
    /// J D̂: the derivative evaluated at the GL points, M × (N+1), and its transpose.
    jd: Vec<f64>,
    jdt: Vec<f64>,
    /// GL weights.
    wf: Vec<f64>,
}

/// Apply the m × n matrix `a` (row-major; `at` its n × m transpose, i.e. `a` column-major
/// is `at`) along direction `dir` of the 3-D array `input` of shape `dims` (x fastest);
/// `out` has `dims[dir]` → m. Each pass is a small GEMM on the column-major views.
fn along(a: &[f64], at: &[f64], m: usize, dims: [usize; 3], dir: usize, input: &[f64], out: &mut [f64]) {
    use faer::linalg::matmul::matmul;
    use faer::{Accum, MatMut, MatRef, Par};
    let [n0, n1, n2] = dims;
    let n = dims[dir];
    // `at` read column-major as n × m is `a` transposed; read as m × n it is `a`... so:
    // A (m × n) column-major = `at` viewed as (m, n) col-major; Aᵀ (n × m) = `a` col-major.
    let a_cm = MatRef::from_column_major_slice(at, m, n);
    let at_cm = MatRef::from_column_major_slice(a, n, m);
    match dir {
        0 => {
            let x = MatRef::from_column_major_slice(input, n0, n1 * n2);
            matmul(MatMut::from_column_major_slice_mut(out, m, n1 * n2), Accum::Replace, a_cm, x, 1.0, Par::Seq);
        }
        1 => {
            for k in 0..n2 {
                let x = MatRef::from_column_major_slice(&input[n0 * n1 * k..n0 * n1 * (k + 1)], n0, n1);
                let o = MatMut::from_column_major_slice_mut(&mut out[n0 * m * k..n0 * m * (k + 1)], n0, m);
                matmul(o, Accum::Replace, x, at_cm, 1.0, Par::Seq);
            }
        }
        _ => {
            let x = MatRef::from_column_major_slice(input, n0 * n1, n2);
            matmul(MatMut::from_column_major_slice_mut(out, n0 * n1, m), Accum::Replace, x, at_cm, 1.0, Par::Seq);
        }
    }
}

/// The tensor-product map A⊗A⊗A from n³ to m³ values (t1, t2: scratch).
#[allow(clippy::too_many_arguments)]
fn tensor3(a: &[f64], at: &[f64], m: usize, n: usize, input: &[f64], t1: &mut [f64], t2: &mut [f64], out: &mut [f64]) {
    along(a, at, m, [n, n, n], 0, input, &mut t1[..m * n * n]);
    along(a, at, m, [m, n, n], 1, &t1[..m * n * n], &mut t2[..m * m * n]);
    along(a, at, m, [m, m, n], 2, &t2[..m * m * n], out);
}

fn transpose(a: &[f64], rows: usize, cols: usize) -> Vec<f64> {
    (0..cols).flat_map(|c| (0..rows).map(move |r| a[r * cols + c])).collect()
}

impl Dealias {
    pub fn new(mesh: &BoxMesh) -> Self {
        let np = mesh.gll.np();
        let m = (3 * np).div_ceil(2);
        let (xf, wf) = gauss_legendre(m);
        let j = interpolation_matrix(&mesh.gll.nodes, &xf);
        let jt = transpose(&j, m, np);
        let jd: Vec<f64> =
            (0..m * np).map(|q| (0..np).map(|c| j[(q / np) * np + c] * mesh.gll.d[c * np + q % np]).sum()).collect();
        let jdt = transpose(&jd, m, np);
        Self { m, j, jt, jd, jdt, wf }
    }

    /// Flops per element of [`Dealias::convective`] (n = N + 1 nodes, m fine points per
    /// direction), per component: u and ∇u interpolated with shared partial passes (J or
    /// JD: 2 along x, 3 along y, 4 along z: 4mn³ + 6m²n² + 8m³n), the gradient scaling and
    /// the weighted product at the fine points (9m³), the projection back (2nm³ + 2n²m² +
    /// 2n³m): 3 (6mn³ + 8m²n² + 10m³n + 9m³).
    pub fn flops_per_element(&self) -> f64 {
        let m = self.m as f64;
        let n = (self.j.len() / self.m) as f64;
        3.0 * (6.0 * m * n.powi(3) + 8.0 * m * m * n * n + 10.0 * m.powi(3) * n + 9.0 * m.powi(3))
    }

    /// N(u) = −(u·∇)u, over-integrated.
    pub fn convective(&self, ops: &Ops, u: &Vec3) -> Vec3 {
        let mesh = &ops.mesh;
        let np = mesh.gll.np();
        let m = self.m;
        let [nx, ny, _] = mesh.dims();
        let ax = &mesh.axes;
        let (ex, ey, ez) = (ax[0].n_el, ax[1].n_el, ax[2].n_el);
        let n_el = ex * ey * ez;
        let (np3, m3) = (np * np * np, m * m * m);
        let node = |el: usize, a: usize, b: usize, c: usize| {
            let (e0, e1, e2) = (el % ex, (el / ex) % ey, el / (ex * ey));
            ax[0].global(e0, a) + nx * (ax[1].global(e1, b) + ny * ax[2].global(e2, c))
        };
        let mut acc = [vec![0.0; mesh.n_nodes()], vec![0.0; mesh.n_nodes()], vec![0.0; mesh.n_nodes()]];
        let batch = 64;
        for b0 in (0..n_el).step_by(batch) {
            let locals: Vec<Vec<f64>> = (b0..(b0 + batch).min(n_el))
                .into_par_iter()
                .map(|el| {
                    let (e0, e1, e2) = (el % ex, (el / ex) % ey, el / (ex * ey));
                    let scale = [2.0 / ax[0].h(e0), 2.0 / ax[1].h(e1), 2.0 / ax[2].h(e2)];
                    let jac = ax[0].h(e0) * ax[1].h(e1) * ax[2].h(e2) / 8.0;
                    let (mut t1, mut t2) = (vec![0.0; m * m * np], vec![0.0; m * m * np]);
                    let mut loc = vec![0.0; np3];
                    let (mut a0, mut b0) = (vec![0.0; m * np * np], vec![0.0; m * np * np]);
                    let (mut a1, mut b1, mut c1) =
                        (vec![0.0; m * m * np], vec![0.0; m * m * np], vec![0.0; m * m * np]);
                    let mut uf = vec![vec![0.0; m3]; 3];
                    let mut gf = vec![vec![0.0; m3]; 9];
                    let (j, jt, jd, jdt) = (&self.j[..], &self.jt[..], &self.jd[..], &self.jdt[..]);
                    for c in 0..3 {
                        for q in 0..np3 {
                            loc[q] = u[c][node(el, q % np, (q / np) % np, q / (np * np))];
                        }
                        // shared partial interpolations: J or JD along x, then y, then z
                        along(j, jt, m, [np, np, np], 0, &loc, &mut a0);
                        along(jd, jdt, m, [np, np, np], 0, &loc, &mut b0);
                        along(j, jt, m, [m, np, np], 1, &a0, &mut a1);
                        along(jd, jdt, m, [m, np, np], 1, &a0, &mut c1);
                        along(j, jt, m, [m, np, np], 1, &b0, &mut b1);
                        along(j, jt, m, [m, m, np], 2, &a1, &mut uf[c]);
                        along(jd, jdt, m, [m, m, np], 2, &a1, &mut gf[3 * c + 2]);
                        along(j, jt, m, [m, m, np], 2, &c1, &mut gf[3 * c + 1]);
                        along(j, jt, m, [m, m, np], 2, &b1, &mut gf[3 * c]);
                        for d in 0..3 {
                            gf[3 * c + d].iter_mut().for_each(|v| *v *= scale[d]);
                        }
                    }
                    let mut out = vec![0.0; 3 * np3];
                    let mut prod = vec![0.0; m3];
                    for c in 0..3 {
                        for q in 0..m3 {
                            let w = jac * self.wf[q % m] * self.wf[(q / m) % m] * self.wf[q / (m * m)];
                            prod[q] = -w
                                * (uf[0][q] * gf[3 * c][q] + uf[1][q] * gf[3 * c + 1][q] + uf[2][q] * gf[3 * c + 2][q]);
                        }
                        tensor3(&self.jt, &self.j, np, m, &prod, &mut t1, &mut t2, &mut out[c * np3..(c + 1) * np3]);
                    }
                    out
                })
                .collect();
            for (off, out) in locals.iter().enumerate() {
                for c in 0..3 {
                    for q in 0..np3 {
                        acc[c][node(b0 + off, q % np, (q / np) % np, q / (np * np))] += out[c * np3 + q];
                    }
                }
            }
        }
        let mut w = vec![1.0; mesh.n_nodes()];
        ops.mul_mass(&mut w, None);
        for a in acc.iter_mut() {
            a.par_iter_mut().zip(w.par_iter()).for_each(|(v, w)| *v /= w);
        }
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::geometric_bounds;

    /// The over-integrated term is W⁻¹ times the exact Galerkin projection; when the
    /// product −(u·∇)u is itself a polynomial of degree ≤ N per element it therefore equals
    /// the nodal values: u = (z², 1 − z, z − z²) (degree 2, products of degree 3 ≤ N = 6),
    /// on stretched z elements; 1e-12 (round-off).
    #[test]
    fn over_integration_is_exact_for_resolved_products() {
        let mesh = BoxMesh::new(6, 2.0, 1.0, 1, 1, geometric_bounds(0.0, 1.0, 2, 1.3));
        // periodic directions need periodic fields: use u independent of x, y
        let u = [mesh.sample(|_, _, z| z * z), mesh.sample(|_, _, z| 1.0 - z), mesh.sample(|_, _, z| z * (1.0 - z))];
        let ops = Ops::new(mesh.clone());
        let n = Dealias::new(&mesh).convective(&ops, &u);
        // −(u·∇)u_c = −w ∂_z u_c (only z-dependence): w = z − z², u_z: (2z, −1, 1 − 2z)
        let ex = [
            mesh.sample(|_, _, z| -(z - z * z) * 2.0 * z),
            mesh.sample(|_, _, z| z - z * z),
            mesh.sample(|_, _, z| -(z - z * z) * (1.0 - 2.0 * z)),
        ];
        for c in 0..3 {
            let err = n[c].iter().zip(&ex[c]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-12, "component {c}: {err}");
        }
    }
}
