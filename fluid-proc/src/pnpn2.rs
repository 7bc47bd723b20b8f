//! The PN–PN−2 splitting (Maday & Patera 1989; Maday, Patera & Rønquist 1990; Fischer 1997;
//! Nek5000's "PN-PN-2"): velocity on the GLL nodes of order N (continuous), pressure on the
//! Gauss–Legendre (GL) nodes of order N − 2 ((N − 1)³ per element, discontinuous between
//! elements), so that the discrete divergence constraint of the volume-filtered equations
//! (docs/physics.md, eq. 42: ∇·u = Q = −(1/φ_f) Dφ_f/Dt) holds in weak form, D u = Q̃, to the
//! tolerance of the pressure solve.
//!
//! Operators (all tensor products of 1-D element operators on the rectilinear box):
//! - D, the weak divergence: (D u)_i = ∫ q_i ∇·u by GL quadrature, q_i the Lagrange basis
//!   of the GL nodes of an element (exact: the integrand has degree 2N − 3), through the
//!   GLL→GL interpolation J and the GLL derivative matrix D̂: D_x = (W J D̂) ⊗ (W J) ⊗ (W J)
//!   per element, with the element Jacobians.
//! - Dᵀ, the weak gradient: (Dᵀ p)·v = ∫ p ∇·v, assembled at shared GLL nodes.
//! - B, the assembled diagonal GLL velocity mass, with the wall masks (no-slip: all
//!   components zero at that wall; free-slip: w = 0), and E = D B⁻¹ Dᵀ (masked B⁻¹).
//!
//! Since B and the masks are tensor products too, E is exactly separable:
//! E = Kx⊗My⊗Mz + Mx⊗Ky⊗Mz + Mx⊗My⊗Kz with K_d = (W J D̂) B_d⁻¹ (W J D̂)ᵀ and
//! M_d = (W J) B_d⁻¹ (W J)ᵀ (the z factors of the u, v mask in Mz, of the w mask in Kz).
//! Fast diagonalisation of these 1-D factors ([`Fdm::separable`]) is an exact inverse of E
//! and serves as the preconditioner of its PCG (`solver = fdm`; the PCG starts from the
//! FDM solution and checks its residual); `solver = pcg` uses Jacobi on diag(E). The only null vector of E on the periodic box with walls is the constant
//! pressure; right-hand sides are projected onto its complement.
//!
//! The pressure gradient at the GLL nodes (the coupling output ∇p) is the derivative of
//! each element's P_{N−2} pressure polynomial at its GLL nodes, averaged with the GLL
//! weights at nodes shared by elements (as [`crate::ops::Ops::deriv`] does for C0 fields).

use crate::fdm::Fdm;
use crate::gll::{Gll, derivative_matrix, gauss_legendre, interpolation_matrix};
use crate::mesh::{Axis, BoxMesh};
use crate::pcg::{self, SolveReport};
use crate::solver::Vec3;
use faer::Mat;
use rayon::prelude::*;

/// A sparse 1-D operator from the nodes of one axis to another node set of that axis
/// (compressed rows, exact zeros dropped).
#[derive(Debug, Clone)]
struct Op1 {
    rows: usize,
    cols: usize,
    ptr: Vec<usize>,
    idx: Vec<usize>,
    val: Vec<f64>,
}

impl Op1 {
    /// From a dense row-major `rows × cols` matrix.
    fn from_dense(rows: usize, cols: usize, a: &[f64]) -> Self {
        let (mut ptr, mut idx, mut val) = (vec![0], vec![], vec![]);
        for r in 0..rows {
            for c in 0..cols {
                if a[r * cols + c] != 0.0 {
                    idx.push(c);
                    val.push(a[r * cols + c]);
                }
            }
            ptr.push(idx.len());
        }
        Self { rows, cols, ptr, idx, val }
    }

    fn dense(&self) -> Vec<f64> {
        let mut a = vec![0.0; self.rows * self.cols];
        for r in 0..self.rows {
            for q in self.ptr[r]..self.ptr[r + 1] {
                a[r * self.cols + self.idx[q]] = self.val[q];
            }
        }
        a
    }

    fn transpose(&self) -> Self {
        let a = self.dense();
        let t: Vec<f64> = (0..self.cols * self.rows).map(|q| a[(q % self.rows) * self.cols + q / self.rows]).collect();
        Self::from_dense(self.cols, self.rows, &t)
    }

    /// `A diag(s) Aᵀ` as a dense faer matrix.
    fn gram(&self, s: &[f64]) -> Mat<f64> {
        let a = self.dense();
        let n = self.cols;
        Mat::from_fn(self.rows, self.rows, |r, c| (0..n).map(|g| a[r * n + g] * s[g] * a[c * n + g]).sum::<f64>())
    }

    fn row(&self, r: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        (self.ptr[r]..self.ptr[r + 1]).map(|q| (self.idx[q], self.val[q]))
    }

    /// Apply along axis `ax` of the x-fastest array `f` of shape `dims` (`dims[ax]` =
    /// `cols`); the result has `dims[ax]` = `rows`. Each output value is computed by one
    /// task in a fixed order (results independent of the thread count).
    fn apply(&self, ax: usize, dims: [usize; 3], f: &[f64]) -> Vec<f64> {
        debug_assert_eq!(dims[ax], self.cols);
        debug_assert_eq!(f.len(), dims.iter().product::<usize>());
        let mut od = dims;
        od[ax] = self.rows;
        let mut out = vec![0.0; od.iter().product()];
        let [n0, n1, _] = dims;
        match ax {
            0 => out.par_chunks_mut(self.rows).zip(f.par_chunks(n0)).with_min_len(16).for_each(|(o, fr)| {
                for (r, o) in o.iter_mut().enumerate() {
                    *o = self.row(r).map(|(c, v)| v * fr[c]).sum();
                }
            }),
            1 => out.par_chunks_mut(n0 * self.rows).zip(f.par_chunks(n0 * n1)).for_each(|(o, fp)| {
                for r in 0..self.rows {
                    let orow = &mut o[r * n0..(r + 1) * n0];
                    for (c, v) in self.row(r) {
                        orow.iter_mut().zip(&fp[c * n0..(c + 1) * n0]).for_each(|(o, x)| *o += v * x);
                    }
                }
            }),
            _ => {
                let plane = n0 * n1;
                out.par_chunks_mut(plane).enumerate().for_each(|(r, o)| {
                    for (c, v) in self.row(r) {
                        o.iter_mut().zip(&f[c * plane..(c + 1) * plane]).for_each(|(o, x)| *o += v * x);
                    }
                })
            }
        }
        out
    }
}

/// `(ops[2] ⊗ ops[1] ⊗ ops[0]) f`: ops[d] along axis d, f of shape `dims`.
fn tensor(ops: [&Op1; 3], dims: [usize; 3], f: &[f64]) -> Vec<f64> {
    let a = ops[0].apply(0, dims, f);
    let d1 = [ops[0].rows, dims[1], dims[2]];
    let b = ops[1].apply(1, d1, &a);
    ops[2].apply(2, [d1[0], ops[1].rows, dims[2]], &b)
}

/// The 1-D operators of one axis: n GLL (unique) nodes, m = E (N − 1) GL nodes.
#[derive(Debug, Clone)]
struct AxisOps {
    /// m × n: (h/2) w_a J_ab, the weak GLL→GL interpolation.
    int_w: Op1,
    /// m × n: w_a (J D̂)_ab, the weak derivative (the Jacobians cancel).
    der_w: Op1,
    int_w_t: Op1,
    der_w_t: Op1,
    /// m × n: J, GLL→GL point values.
    int: Op1,
    /// n × m: GL→GLL values and derivatives of each element's polynomial, averaged with the
    /// GLL weights at shared nodes.
    to_gll: Op1,
    to_gll_der: Op1,
    /// m: the GL nodes and weights (h/2) w_a.
    nodes: Vec<f64>,
    weights: Vec<f64>,
    /// n: 1 / assembled GLL weight.
    inv_mass: Vec<f64>,
}

impl AxisOps {
    fn new(axis: &Axis, gll: &Gll) -> Self {
        let order = gll.order;
        let (np, mp) = (order + 1, order - 1);
        let (gx, gw) = gauss_legendre(mp);
        let j = interpolation_matrix(&gll.nodes, &gx); // mp × np
        let jd: Vec<f64> =
            (0..mp * np).map(|q| (0..np).map(|c| j[(q / np) * np + c] * gll.d[c * np + q % np]).sum()).collect();
        let l = interpolation_matrix(&gx, &gll.nodes); // np × mp
        let dgl = derivative_matrix(&gx);
        let ld: Vec<f64> =
            (0..np * mp).map(|q| (0..mp).map(|c| l[(q / mp) * mp + c] * dgl[c * mp + q % mp]).sum()).collect();
        let (n, m) = (axis.n(), axis.n_el * mp);
        let (mut int_w, mut der_w, mut int) = (vec![0.0; m * n], vec![0.0; m * n], vec![0.0; m * n]);
        let (mut to_gll, mut to_gll_der) = (vec![0.0; n * m], vec![0.0; n * m]);
        let (mut nodes, mut weights) = (vec![0.0; m], vec![0.0; m]);
        for e in 0..axis.n_el {
            let hh = 0.5 * axis.h(e);
            for a in 0..mp {
                let row = e * mp + a;
                nodes[row] = axis.bounds[e] + hh * (gx[a] + 1.0);
                weights[row] = hh * gw[a];
                for b in 0..np {
                    let col = axis.global(e, b);
                    int_w[row * n + col] += hh * gw[a] * j[a * np + b];
                    der_w[row * n + col] += gw[a] * jd[a * np + b];
                    int[row * n + col] += j[a * np + b];
                }
            }
            for a in 0..np {
                let g = axis.global(e, a);
                let share = hh * gll.weights[a] / axis.weights[g];
                for b in 0..mp {
                    to_gll[g * m + e * mp + b] += share * l[a * mp + b];
                    to_gll_der[g * m + e * mp + b] += share * ld[a * mp + b] / hh;
                }
            }
        }
        let int_w = Op1::from_dense(m, n, &int_w);
        let der_w = Op1::from_dense(m, n, &der_w);
        Self {
            int_w_t: int_w.transpose(),
            der_w_t: der_w.transpose(),
            int_w,
            der_w,
            int: Op1::from_dense(m, n, &int),
            to_gll: Op1::from_dense(n, m, &to_gll),
            to_gll_der: Op1::from_dense(n, m, &to_gll_der),
            nodes,
            weights,
            inv_mass: axis.weights.iter().map(|w| 1.0 / w).collect(),
        }
    }
}

/// Preconditioner of the PCG on E.
#[derive(Debug, Clone)]
enum Precond {
    /// The exact inverse of E by fast diagonalisation of its separable factors.
    Fdm(Box<Fdm>),
    /// 1 / diag(E).
    Jacobi(Vec<f64>),
}

/// The PN–PN−2 operators of one box mesh and wall configuration.
#[derive(Debug, Clone)]
pub struct PnPn2 {
    dims_u: [usize; 3],
    dims_p: [usize; 3],
    ax: [AxisOps; 3],
    /// Per velocity component: the masked 1 / B (0 at the Dirichlet nodes).
    inv_mass: Vec3,
    /// The 3-D GL weights (with the Jacobian): the weak form of the constant 1.
    weights: Vec<f64>,
    precond: Precond,
}

impl PnPn2 {
    /// `dirichlet_uv`: no-slip at [bottom, top] (w is zero at both walls in any case);
    /// `fdm`: precondition E by its exact fast-diagonalisation inverse (else Jacobi).
    pub fn new(mesh: &BoxMesh, dirichlet_uv: [bool; 2], fdm: bool, threads: usize) -> Result<Self, crate::FluidError> {
        let ax: [AxisOps; 3] = std::array::from_fn(|d| AxisOps::new(&mesh.axes[d], &mesh.gll));
        let dims_u = mesh.dims();
        let dims_p: [usize; 3] = std::array::from_fn(|d| ax[d].weights.len());
        let nz = dims_u[2];
        let z_mask = |dir: [bool; 2]| -> Vec<f64> {
            (0..nz)
                .map(|k| if (dir[0] && k == 0) || (dir[1] && k == nz - 1) { 0.0 } else { ax[2].inv_mass[k] })
                .collect()
        };
        let (bz_uv, bz_w) = (z_mask(dirichlet_uv), z_mask([true, true]));
        let (bx, by) = (&ax[0].inv_mass, &ax[1].inv_mass);
        let inv_mass = [kron(bx, by, &bz_uv), kron(bx, by, &bz_uv), kron(bx, by, &bz_w)];
        let weights = kron(&ax[0].weights, &ax[1].weights, &ax[2].weights);
        // the separable factors of E (module notes)
        let k = [ax[0].der_w.gram(&ax[0].inv_mass), ax[1].der_w.gram(&ax[1].inv_mass), ax[2].der_w.gram(&bz_w)];
        let m = [ax[0].int_w.gram(&ax[0].inv_mass), ax[1].int_w.gram(&ax[1].inv_mass), ax[2].int_w.gram(&bz_uv)];
        let precond = if fdm {
            Precond::Fdm(Box::new(Fdm::separable(k, m, threads)?))
        } else {
            let diag = |a: &[Mat<f64>; 3]| -> [Vec<f64>; 3] {
                std::array::from_fn(|d| (0..a[d].nrows()).map(|i| a[d][(i, i)]).collect())
            };
            let (dk, dm) = (diag(&k), diag(&m));
            let e = kron(&dk[0], &dm[1], &dm[2]);
            let e: Vec<f64> = e
                .iter()
                .zip(kron(&dm[0], &dk[1], &dm[2]))
                .zip(kron(&dm[0], &dm[1], &dk[2]))
                .map(|((a, b), c)| 1.0 / (a + b + c))
                .collect();
            Precond::Jacobi(e)
        };
        Ok(Self { dims_u, dims_p, ax, inv_mass, weights, precond })
    }

    /// Pressure unknowns: Ex Ey Ez (N − 1)³, x fastest over the GL grid.
    pub fn n_p(&self) -> usize {
        self.weights.len()
    }

    /// Coordinates (x, y, z) of GL pressure node `i`.
    pub fn coords_p(&self, i: usize) -> [f64; 3] {
        let [mx, my, _] = self.dims_p;
        let ijk = [i % mx, (i / mx) % my, i / (mx * my)];
        std::array::from_fn(|d| self.ax[d].nodes[ijk[d]])
    }

    /// The 3-D GL quadrature weights (Σ w f = ∫ f dV for f ∈ P_{2N−3} per element).
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    fn ops_of(&self, c: usize, transpose: bool) -> [&Op1; 3] {
        std::array::from_fn(|d| match (d == c, transpose) {
            (true, false) => &self.ax[d].der_w,
            (false, false) => &self.ax[d].int_w,
            (true, true) => &self.ax[d].der_w_t,
            (false, true) => &self.ax[d].int_w_t,
        })
    }

    /// D u = (q_i, ∇·u) for every GL basis function q_i.
    pub fn div(&self, u: &Vec3) -> Vec<f64> {
        let mut out = tensor(self.ops_of(0, false), self.dims_u, &u[0]);
        for c in 1..3 {
            let t = tensor(self.ops_of(c, false), self.dims_u, &u[c]);
            out.par_iter_mut().zip(t.par_iter()).for_each(|(o, t)| *o += t);
        }
        out
    }

    /// Dᵀ p = (∇·v, p) for every GLL basis function v (unmasked).
    pub fn weak_grad(&self, p: &[f64]) -> Vec3 {
        std::array::from_fn(|c| tensor(self.ops_of(c, true), self.dims_p, p))
    }

    /// u_c += s B_c⁻¹ (Dᵀ p)_c (masked: the wall conditions of u are kept).
    pub fn add_grad(&self, u: &mut Vec3, s: f64, p: &[f64]) {
        let g = self.weak_grad(p);
        for c in 0..3 {
            u[c].par_iter_mut().zip(g[c].par_iter().zip(self.inv_mass[c].par_iter())).for_each(|(u, (g, b))| {
                *u += s * b * g;
            });
        }
    }

    /// E p = D B⁻¹ Dᵀ p (masked B⁻¹).
    pub fn apply_e(&self, p: &[f64]) -> Vec<f64> {
        let mut v = self.weak_grad(p);
        for c in 0..3 {
            v[c].par_iter_mut().zip(self.inv_mass[c].par_iter()).for_each(|(v, b)| *v *= b);
        }
        self.div(&v)
    }

    /// The masked inverse mass of component `c` at the GLL nodes.
    pub fn inv_mass(&self, c: usize) -> &[f64] {
        &self.inv_mass[c]
    }

    /// Q̃ = (q_i, Q − ⟨Q⟩) for Q at the GLL nodes (interpolated to the GL nodes; ⟨Q⟩ its GL
    /// mean, removed so that Q̃ is compatible with D: Σ_i (D u)_i = ∮ u·n = 0 here).
    pub fn weak_source(&self, q: &[f64]) -> Vec<f64> {
        let ax = &self.ax;
        let qg = tensor([&ax[0].int, &ax[1].int, &ax[2].int], self.dims_u, q);
        let vol: f64 = self.weights.iter().sum();
        let mean = pcg::dot(&qg, &self.weights) / vol;
        qg.iter().zip(&self.weights).map(|(q, w)| w * (q - mean)).collect()
    }

    /// max_i |(D u − Q̃)_i| / w_i: the divergence residual at the GL nodes, i.e. the nodal
    /// values of the L² projection of ∇·u − (Q − ⟨Q⟩) onto P_{N−2} (the GL mass is exact
    /// there).
    pub fn residual(&self, u: &Vec3, q_weak: Option<&[f64]>) -> f64 {
        let du = self.div(u);
        let w = &self.weights;
        match q_weak {
            Some(q) => du.iter().zip(q).zip(w).map(|((d, q), w)| ((d - q) / w).abs()).fold(0.0, f64::max),
            None => du.iter().zip(w).map(|(d, w)| (d / w).abs()).fold(0.0, f64::max),
        }
    }

    /// Solve E x = f by PCG (f projected onto the complement of the constant null vector;
    /// x returned with zero GL mean). Jacobi: from x = 0. FDM: from x = FDM⁻¹ f, the exact
    /// solution up to round-off, so PCG only checks its residual (0 iterations unless that
    /// is above `tol`).
    pub fn solve(&self, f: &[f64], tol: f64, max_iter: usize) -> (Vec<f64>, SolveReport) {
        let n = f.len();
        let mean = f.iter().sum::<f64>() / n as f64;
        let f: Vec<f64> = f.iter().map(|v| v - mean).collect();
        let apply = |p: &[f64], ep: &mut [f64]| ep.copy_from_slice(&self.apply_e(p));
        let mut x = vec![0.0; n];
        let report = match &self.precond {
            Precond::Fdm(fdm) => {
                // Fdm::solve overwrites its input: copy r first
                let (mut rr, mut tmp) = (vec![0.0; n], vec![0.0; n]);
                let mut precond = |r: &[f64], z: &mut [f64]| {
                    rr.copy_from_slice(r);
                    fdm.solve(&mut rr, 0.0, 1.0, z, &mut tmp);
                };
                precond(&f, &mut x);
                pcg::cg(apply, precond, &f, &mut x, tol, max_iter)
            }
            Precond::Jacobi(inv) => pcg::cg(
                apply,
                |r, z| z.par_iter_mut().zip(r.par_iter().zip(inv.par_iter())).for_each(|(z, (r, m))| *z = r * m),
                &f,
                &mut x,
                tol,
                max_iter,
            ),
        };
        let vol: f64 = self.weights.iter().sum();
        let xm = pcg::dot(&x, &self.weights) / vol;
        x.par_iter_mut().for_each(|v| *v -= xm);
        (x, report)
    }

    /// ∇p at the GLL nodes: the derivative of each element's pressure polynomial, averaged
    /// with the GLL weights at shared nodes.
    pub fn gradient(&self, p: &[f64]) -> Vec3 {
        let ax = &self.ax;
        std::array::from_fn(|c| {
            let ops: [&Op1; 3] = std::array::from_fn(|d| if d == c { &ax[d].to_gll_der } else { &ax[d].to_gll });
            tensor(ops, self.dims_p, p)
        })
    }
}

/// a ⊗ b ⊗ c on the x-fastest grid (a along x).
fn kron(a: &[f64], b: &[f64], c: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(a.len() * b.len() * c.len());
    for z in c {
        for y in b {
            out.extend(a.iter().map(|x| x * y * z));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::geometric_bounds;

    fn mesh(n: usize) -> BoxMesh {
        BoxMesh::new(n, 2.0, 1.5, 2, 3, geometric_bounds(0.0, 1.0, 2, 1.4))
    }

    fn field(m: &BoxMesh, f: impl Fn(f64, f64, f64) -> [f64; 3]) -> Vec3 {
        std::array::from_fn(|c| m.sample(|x, y, z| f(x, y, z)[c]))
    }

    fn dotv(a: &Vec3, b: &Vec3) -> f64 {
        (0..3).map(|c| pcg::dot(&a[c], &b[c])).sum()
    }

    /// ⟨q, D u⟩ = ⟨Dᵀ q, u⟩ for arbitrary fields: 1e-13 relative (round-off).
    #[test]
    fn weak_gradient_is_the_transpose_of_the_weak_divergence() {
        let m = mesh(6);
        let op = PnPn2::new(&m, [true, false], true, 1).unwrap();
        let u = field(&m, |x, y, z| [(x + 0.2).sin() * z, (3.0 * y).cos() + x * z * z, (x - y).sin() * (1.0 + z)]);
        let q: Vec<f64> = (0..op.n_p()).map(|i| ((i * 7919) % 101) as f64 / 101.0 - 0.4).collect();
        let lhs = pcg::dot(&q, &op.div(&u));
        let rhs = dotv(&op.weak_grad(&q), &u);
        assert!(((lhs - rhs) / lhs.abs().max(rhs.abs())).abs() < 1e-13, "{lhs} vs {rhs}");
    }

    /// For u of degree ≤ N per direction in every element (here global polynomials that
    /// vanish at the periodic ends, so the nodal field is continuous and periodic),
    /// (D u)_i = w_i (∇·u)(x_i) at the GL nodes, with ∇·u evaluated analytically: the GL
    /// quadrature of q_i ∇·u (degree 2N − 3) is exact. 1e-11 relative (round-off of the
    /// derivative matrices, entries ~N²).
    #[test]
    fn weak_divergence_is_exact_for_polynomials() {
        for n in [2, 5, 8] {
            let m = mesh(n);
            let op = PnPn2::new(&m, [false, false], false, 1).unwrap();
            let (lx, ly) = (2.0, 1.5);
            let nm2 = n as i32 - 2;
            let px = |x: f64| x * (lx - x) * (x - 0.3).powi(nm2);
            let dpx = |x: f64| {
                let tail = if nm2 == 0 { 0.0 } else { x * (lx - x) * nm2 as f64 * (x - 0.3).powi(nm2 - 1) };
                (lx - 2.0 * x) * (x - 0.3).powi(nm2) + tail
            };
            let py = |y: f64| y * (ly - y);
            let dpy = |y: f64| ly - 2.0 * y;
            let pz = |z: f64| z.powi(n as i32) + 0.5 * z;
            let dpz = |z: f64| n as f64 * z.powi(n as i32 - 1) + 0.5;
            let u = field(&m, |x, y, z| [px(x) * py(y) * z, py(y) * (1.0 - z * z), px(x) * pz(z)]);
            let du = op.div(&u);
            let mut err: f64 = 0.0;
            let mut scale: f64 = 0.0;
            for i in 0..op.n_p() {
                let [x, y, z] = op.coords_p(i);
                let exact = dpx(x) * py(y) * z + dpy(y) * (1.0 - z * z) + px(x) * dpz(z);
                err = err.max((du[i] / op.weights()[i] - exact).abs());
                scale = scale.max(exact.abs());
            }
            assert!(err < 1e-11 * scale, "N = {n}: {err} (scale {scale})");
        }
    }

    /// E = D B⁻¹ Dᵀ, assembled column by column on a small mesh (N = 4, 2×3×2): symmetric
    /// to 1e-13, positive semi-definite, and its only null vector is the constant pressure
    /// (smallest eigenvalue < 1e-12 λ_max with a constant eigenvector, the next > 1e-4
    /// λ_max), for no-slip/free-slip and free-slip/free-slip walls. The separable
    /// fast-diagonalisation preconditioner inverts it (residual 1e-12 from its start) and Jacobi-PCG
    /// reaches the same solution.
    #[test]
    fn pressure_operator_is_spd_up_to_the_constant() {
        let m = mesh(4);
        for walls in [[true, false], [false, false], [true, true]] {
            let op = PnPn2::new(&m, walls, true, 1).unwrap();
            let np = op.n_p();
            let cols: Vec<Vec<f64>> = (0..np)
                .map(|j| {
                    let mut e = vec![0.0; np];
                    e[j] = 1.0;
                    op.apply_e(&e)
                })
                .collect();
            let emax = cols.iter().flatten().fold(0.0, |a: f64, b| a.max(b.abs()));
            let asym = (0..np).flat_map(|i| (0..np).map(move |j| (i, j))).map(|(i, j)| (cols[j][i] - cols[i][j]).abs());
            assert!(asym.fold(0.0, f64::max) < 1e-13 * emax);
            let e = Mat::from_fn(np, np, |i, j| cols[j][i]);
            let evd = e.self_adjoint_eigen(faer::Side::Lower).unwrap();
            let lam: Vec<f64> = (0..np).map(|i| evd.S().column_vector()[i]).collect();
            let lmax = lam[np - 1];
            assert!(lam[0].abs() < 1e-12 * lmax && lam[1] > 1e-4 * lmax, "{walls:?}: {} {}", lam[0], lam[1]);
            let v0: Vec<f64> = (0..np).map(|i| evd.U()[(i, 0)]).collect();
            let spread = v0.iter().fold(0.0, |a: f64, b| a.max((b - v0[0]).abs()));
            assert!(spread < 1e-10, "{walls:?}: null vector not constant ({spread})");
            // solves: FDM-preconditioned vs Jacobi
            let f: Vec<f64> = (0..np).map(|i| ((i * 31) % 17) as f64 - 8.0).collect();
            let (x1, r1) = op.solve(&f, 1e-12, 50);
            assert!(r1.iterations <= 1 && r1.residual <= 1e-12, "{r1:?}");
            let jac = PnPn2::new(&m, walls, false, 1).unwrap();
            let (x2, r2) = jac.solve(&f, 1e-12, 5000);
            assert!(r2.residual <= 1e-12 && r2.iterations > 5, "{r2:?}");
            let xs = x1.iter().fold(0.0, |a: f64, b| a.max(b.abs()));
            assert!(x1.iter().zip(&x2).all(|(a, b)| (a - b).abs() < 1e-9 * xs));
        }
    }

    /// The pressure gradient at the GLL nodes is exact for pressures of degree ≤ N − 2 per
    /// direction (sampled at the GL nodes; periodic with its derivative, so that the
    /// averages at shared nodes are of equal values): 1e-11 relative.
    #[test]
    fn gradient_at_gll_nodes_is_exact_for_polynomial_pressures() {
        let m = mesh(7);
        let op = PnPn2::new(&m, [true, true], false, 1).unwrap();
        let (px, dpx) = (|x: f64| (x * (2.0 - x)).powi(2), |x: f64| 2.0 * x * (2.0 - x) * (2.0 - 2.0 * x));
        let (py, dpy) = (|y: f64| (y * (1.5 - y)).powi(2), |y: f64| 2.0 * y * (1.5 - y) * (1.5 - 2.0 * y));
        let p = |x: f64, y: f64, z: f64| px(x) * (1.0 + z) + py(y) * z.powi(5) + px(x) * py(y);
        let dp = |x: f64, y: f64, z: f64| {
            [dpx(x) * (1.0 + z + py(y)), dpy(y) * (z.powi(5) + px(x)), px(x) + 5.0 * py(y) * z.powi(4)]
        };
        let pv: Vec<f64> = (0..op.n_p())
            .map(|i| {
                let [x, y, z] = op.coords_p(i);
                p(x, y, z)
            })
            .collect();
        let g = op.gradient(&pv);
        let ex = field(&m, dp);
        for c in 0..3 {
            let scale = ex[c].iter().fold(0.0, |a: f64, b| a.max(b.abs()));
            let err = g[c].iter().zip(&ex[c]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-11 * scale, "component {c}: {err} (scale {scale})");
        }
    }
}
