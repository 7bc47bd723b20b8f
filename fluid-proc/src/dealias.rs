//! 3/2 over-integration of the convective term (docs/physics.md, "Time": optional dealiasing;
//! Deville, Fischer & Mund 2002, §6.4).
//!
//! Per element, u and its element-local gradient are interpolated to M = ⌈3(N+1)/2⌉
//! Gauss–Legendre points per direction, the product −(u·∇)u_c is formed there and tested
//! against the GLL basis with the fine quadrature (exact for the degree-3N integrand);
//! the element contributions are summed at shared nodes and divided by the assembled
//! mass: N(u) = W⁻¹ ∫ ℓ_i (−u·∇u) dV.
//!
//! Each interpolation is a sequence of small GEMMs (sum factorisation) run by one
//! register-blocked kernel, [`gemm`], on the machine's vector unit ([`crate::simd`]). Where
//! J and JD act on the same partial result they are stacked into one 2M × (N+1) operand, so
//! the data are loaded once for both. Elements are computed in parallel batches into
//! element buffers, then summed into the nodes z plane by z plane, each plane in element
//! order: the result does not depend on the thread count.

use crate::gll::{gauss_legendre, interpolation_matrix};
use crate::mesh::BoxMesh;
use crate::ops::Ops;
use crate::simd::{self, Arith, Kernel};
use crate::solver::Vec3;
use rayon::prelude::*;

#[derive(Debug, Clone)]
pub struct Dealias {
    /// N + 1.
    n: usize,
    /// Fine points per direction.
    m: usize,
    /// [J; JD] (J: GLL → GL interpolation, D the GLL derivative), 2M × (N+1), column-major.
    jjd_cm: Vec<f64>,
    /// [J; JD], row-major.
    jjd: Vec<f64>,
    /// J, row-major M × (N+1) (also Jᵀ column-major).
    j: Vec<f64>,
    /// Jᵀ, row-major (N+1) × M.
    jt: Vec<f64>,
    /// −ρ_a ρ_b ρ_c, the fine quadrature weights (M³, x fastest) with the sign of −(u·∇)u.
    neg_w: Vec<f64>,
    /// 1 / assembled mass at every unique node.
    inv_mass: Vec<f64>,
    /// Per axis: the unique node of local node a of element e at `e (N+1) + a`.
    glob: [Vec<usize>; 3],
}

/// `C[:, q] = Σ_k X[:, k] B[q, k]` for q < `nq`: X is `rows` × `nk` column-major with column
/// stride `ldx`, B row-major `nq` × `nk`, C column-major with column stride `ldc`.
/// Register blocks of 16 rows (then 8, 4, 2, 1) × 8 columns (then 4, 1): per k, L/8 vector
/// loads of X and Q broadcasts of B feed L/8 · Q independent FMA chains; 2 · rows · nk · nq
/// flops.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn gemm<A: Arith>(x: &[f64], ldx: usize, rows: usize, nk: usize, b: &[f64], nq: usize, c: &mut [f64], ldc: usize) {
    let mut g = Gemm { x, ldx, rows, nk, b, nq, c, ldc };
    let mut i = 0;
    while i + 16 <= rows {
        g.rows::<A, 16>(i);
        i += 16;
    }
    i = g.rows_if_fit::<A, 8>(i);
    i = g.rows_if_fit::<A, 4>(i);
    i = g.rows_if_fit::<A, 2>(i);
    g.rows_if_fit::<A, 1>(i);
}

/// The operands of [`gemm`].
struct Gemm<'a> {
    x: &'a [f64],
    ldx: usize,
    rows: usize,
    nk: usize,
    b: &'a [f64],
    nq: usize,
    c: &'a mut [f64],
    ldc: usize,
}

impl Gemm<'_> {
    /// Rows i..i + L if they exist; the next row.
    #[inline(always)]
    fn rows_if_fit<A: Arith, const L: usize>(&mut self, i: usize) -> usize {
        if i + L > self.rows {
            return i;
        }
        self.rows::<A, L>(i);
        i + L
    }

    /// Rows i..i + L, all columns.
    #[inline(always)]
    fn rows<A: Arith, const L: usize>(&mut self, i: usize) {
        let mut q = 0;
        while q + 8 <= self.nq {
            self.block::<A, L, 8>(i, q);
            q += 8;
        }
        if q + 4 <= self.nq {
            self.block::<A, L, 4>(i, q);
            q += 4;
        }
        while q < self.nq {
            self.block::<A, L, 1>(i, q);
            q += 1;
        }
    }

    /// Rows i..i + L, columns q..q + Q.
    #[inline(always)]
    fn block<A: Arith, const L: usize, const Q: usize>(&mut self, i: usize, q: usize) {
        let (nk, ldx) = (self.nk, self.ldx);
        let mut acc = [[0.0; L]; Q];
        let bq: [&[f64]; Q] = std::array::from_fn(|qq| &self.b[(q + qq) * nk..(q + qq + 1) * nk]);
        for k in 0..nk {
            let xv: &[f64; L] = self.x[k * ldx + i..k * ldx + i + L].try_into().expect("L rows");
            for (a, bq) in acc.iter_mut().zip(&bq) {
                let bv = bq[k];
                for l in 0..L {
                    a[l] = A::madd(xv[l], bv, a[l]);
                }
            }
        }
        for (qq, a) in acc.iter().enumerate() {
            let o = (q + qq) * self.ldc + i;
            self.c[o..o + L].copy_from_slice(a);
        }
    }
}

/// Scratch of one element (reused across the elements of a task).
struct Scratch {
    /// One velocity component on the element's GLL nodes, n³.
    loc: Vec<f64>,
    /// After the x pass: [J; JD] along x, 2M × n × n.
    xb: Vec<f64>,
    /// After the y pass: [J; JD] along y of the J-in-x part (M × 2M × n), J along y of the
    /// JD-in-x part (M × M × n).
    yb: Vec<f64>,
    ybd: Vec<f64>,
    /// Per component: u_c, ∂z u_c, ∂y u_c, ∂x u_c at the fine points (4 M³; the gradients
    /// in reference coordinates).
    fine: [Vec<f64>; 3],
    /// u_d (2/h_d) jac w: the velocity scaled for the product, 3 M³.
    us: Vec<f64>,
    /// The product at the fine points, and the back projection after x, y.
    prod: Vec<f64>,
    t1: Vec<f64>,
    t2: Vec<f64>,
}

impl Scratch {
    fn new(n: usize, m: usize) -> Self {
        let (m3, mn2) = (m * m * m, m * n * n);
        Self {
            loc: vec![0.0; n * n * n],
            xb: vec![0.0; 2 * mn2],
            yb: vec![0.0; 2 * m * m * n],
            ybd: vec![0.0; m * m * n],
            fine: std::array::from_fn(|_| vec![0.0; 4 * m3]),
            us: vec![0.0; 3 * m3],
            prod: vec![0.0; m3],
            t1: vec![0.0; n * m * m],
            t2: vec![0.0; n * n * m],
        }
    }
}

/// The convective contribution of one element: `out` (3 n³, component-major) =
/// ∫ ℓ_i (−u·∇u_c) over the element with the fine quadrature.
struct Element<'a> {
    d: &'a Dealias,
    mesh: &'a BoxMesh,
    u: &'a Vec3,
    el: usize,
    s: &'a mut Scratch,
    out: &'a mut [f64],
}

impl Kernel for Element<'_> {
    type Out = ();

    #[inline(always)]
    fn run<A: Arith>(self) {
        let Element { d, mesh, u, el, s, out } = self;
        let (n, m) = (d.n, d.m);
        let (mm, m3) = (m * m, m * m * m);
        let ax = &mesh.axes;
        let [nx, ny, _] = mesh.dims();
        let e = [el % ax[0].n_el, (el / ax[0].n_el) % ax[1].n_el, el / (ax[0].n_el * ax[1].n_el)];
        let h: [f64; 3] = std::array::from_fn(|a| ax[a].h(e[a]));
        let g: [&[usize]; 3] = std::array::from_fn(|a| &d.glob[a][e[a] * n..(e[a] + 1) * n]);
        for c in 0..3 {
            for (q, dst) in s.loc.chunks_exact_mut(n).enumerate() {
                let row = &u[c][nx * (g[1][q % n] + ny * g[2][q / n])..];
                dst.iter_mut().zip(g[0]).for_each(|(v, &i)| *v = row[i]);
            }
            // x: [J; JD] · loc, 2M × n²
            gemm::<A>(&d.jjd_cm, 2 * m, 2 * m, n, &s.loc, n * n, &mut s.xb, 2 * m);
            // y, per z slab: the J part through [J; JD], the JD part through J
            for k in 0..n {
                let xs = &s.xb[k * 2 * m * n..];
                gemm::<A>(xs, 2 * m, m, n, &d.jjd, 2 * m, &mut s.yb[k * 2 * mm..], m);
                gemm::<A>(&xs[m..], 2 * m, m, n, &d.j, m, &mut s.ybd[k * mm..], m);
            }
            // z: [u | ∂z u] from J J, ∂y u from J JD, ∂x u from JD J
            let f = &mut s.fine[c];
            gemm::<A>(&s.yb, 2 * mm, mm, n, &d.jjd, 2 * m, &mut f[..2 * m3], mm);
            gemm::<A>(&s.yb[mm..], 2 * mm, mm, n, &d.j, m, &mut f[2 * m3..3 * m3], mm);
            gemm::<A>(&s.ybd, mm, mm, n, &d.j, m, &mut f[3 * m3..], mm);
        }
        let jac = h[0] * h[1] * h[2] / 8.0;
        for a in 0..3 {
            let sc = jac * 2.0 / h[a];
            let us = &mut s.us[a * m3..(a + 1) * m3];
            us.iter_mut().zip(&s.fine[a][..m3]).zip(&d.neg_w).for_each(|((o, u), w)| *o = u * sc * w);
        }
        let (ux, uy, uz) = (&s.us[..m3], &s.us[m3..2 * m3], &s.us[2 * m3..]);
        for c in 0..3 {
            let f = &s.fine[c];
            let (gz, gy, gx) = (&f[m3..2 * m3], &f[2 * m3..3 * m3], &f[3 * m3..]);
            let grads = gx.iter().zip(gy).zip(gz);
            for (p, (((ux, uy), uz), ((gx, gy), gz))) in s.prod.iter_mut().zip(ux.iter().zip(uy).zip(uz).zip(grads)) {
                *p = A::madd(*uz, *gz, A::madd(*uy, *gy, ux * gx));
            }
            // back: Jᵀ along x, y (per fine z slab), z
            gemm::<A>(&d.j, n, n, m, &s.prod, mm, &mut s.t1, n);
            for k in 0..m {
                gemm::<A>(&s.t1[k * n * m..], n, n, m, &d.jt, n, &mut s.t2[k * n * n..], n);
            }
            gemm::<A>(&s.t2, n * n, n * n, m, &d.jt, n, &mut out[c * n * n * n..(c + 1) * n * n * n], n * n);
        }
    }
}

fn transpose(a: &[f64], rows: usize, cols: usize) -> Vec<f64> {
    (0..cols).flat_map(|c| (0..rows).map(move |r| a[r * cols + c])).collect()
}

/// Elements per batch of element buffers (3 (N+1)³ values each).
const BATCH: usize = 256;

impl Dealias {
    pub fn new(mesh: &BoxMesh) -> Self {
        let n = mesh.gll.np();
        let m = (3 * n).div_ceil(2);
        let (xf, wf) = gauss_legendre(m);
        let j = interpolation_matrix(&mesh.gll.nodes, &xf);
        let jd: Vec<f64> =
            (0..m * n).map(|q| (0..n).map(|c| j[(q / n) * n + c] * mesh.gll.d[c * n + q % n]).sum()).collect();
        let jjd = [&j[..], &jd[..]].concat();
        let jjd_cm = transpose(&jjd, 2 * m, n);
        let jt = transpose(&j, m, n);
        let neg_w = (0..m * m * m).map(|q| -wf[q % m] * wf[(q / m) % m] * wf[q / (m * m)]).collect();
        let [nx, ny, nz] = mesh.dims();
        let w = &mesh.axes;
        let inv_mass = (0..nx * ny * nz)
            .map(|p| 1.0 / (w[0].weights[p % nx] * w[1].weights[(p / nx) % ny] * w[2].weights[p / (nx * ny)]))
            .collect();
        let glob = std::array::from_fn(|d| (0..w[d].n_el * n).map(|q| w[d].global(q / n, q % n)).collect());
        Self { n, m, jjd_cm, jjd, j, jt, neg_w, inv_mass, glob }
    }

    /// Flops per element of [`Dealias::convective`] (n = N + 1 nodes, m fine points per
    /// direction), per component: u and ∇u interpolated with shared partial passes ([J; JD]
    /// along x, [J; JD] and J along y, [J; JD], J, J along z: 4mn³ + 6m²n² + 8m³n), the
    /// product at the fine points (7m³ with the scaled velocity), the projection back
    /// (2nm³ + 2n²m² + 2n³m): 3 (6mn³ + 8m²n² + 10m³n + 7m³).
    pub fn flops_per_element(&self) -> f64 {
        let (n, m) = (self.n as f64, self.m as f64);
        3.0 * (6.0 * m * n.powi(3) + 8.0 * m * m * n * n + 10.0 * m.powi(3) * n + 7.0 * m.powi(3))
    }

    /// N(u) = −(u·∇)u, over-integrated.
    pub fn convective(&self, ops: &Ops, u: &Vec3) -> Vec3 {
        let mesh = &ops.mesh;
        let (n, ax) = (self.n, &mesh.axes);
        let n3 = n * n * n;
        let [nx, ny, _] = mesh.dims();
        let (ex, ey) = (ax[0].n_el, ax[1].n_el);
        let n_el = ex * ey * ax[2].n_el;
        let mut acc = [vec![0.0; mesh.n_nodes()], vec![0.0; mesh.n_nodes()], vec![0.0; mesh.n_nodes()]];
        let mut buf = vec![0.0; BATCH.min(n_el) * 3 * n3];
        for b0 in (0..n_el).step_by(BATCH) {
            let len = BATCH.min(n_el - b0);
            buf[..len * 3 * n3].par_chunks_mut(3 * n3).enumerate().for_each_init(
                || Scratch::new(n, self.m),
                |s, (i, out)| simd::run(Element { d: self, mesh, u, el: b0 + i, s, out }),
            );
            // sum into the nodes plane by plane (the elements of the ≤ 2 z layers holding
            // the plane, in order); divide by the mass after the last batch
            let last = b0 + len == n_el;
            let (order, ez) = (ax[2].order, ax[2].n_el);
            let [a0, a1, a2] = &mut acc;
            let planes = a0.par_chunks_mut(nx * ny).zip(a1.par_chunks_mut(nx * ny)).zip(a2.par_chunks_mut(nx * ny));
            planes.enumerate().for_each(|(k, ((p0, p1), p2))| {
                let mut planes = [p0, p1, p2];
                for e2 in k.saturating_sub(1) / order..(k / order + 1).min(ez) {
                    let kc = k - e2 * order;
                    let layer = e2 * ex * ey..(e2 + 1) * ex * ey;
                    for el in layer.start.max(b0)..layer.end.min(b0 + len) {
                        let gx = &self.glob[0][(el % ex) * n..(el % ex + 1) * n];
                        let gy = &self.glob[1][((el / ex) % ey) * n..((el / ex) % ey + 1) * n];
                        let out = &buf[(el - b0) * 3 * n3..(el - b0 + 1) * 3 * n3];
                        for (c, plane) in planes.iter_mut().enumerate() {
                            let src = &out[c * n3 + kc * n * n..c * n3 + (kc + 1) * n * n];
                            for (srow, &j) in src.chunks_exact(n).zip(gy) {
                                let row = &mut plane[nx * j..nx * (j + 1)];
                                srow.iter().zip(gx).for_each(|(v, &i)| row[i] += v);
                            }
                        }
                    }
                }
                if last {
                    let w = &self.inv_mass[k * nx * ny..(k + 1) * nx * ny];
                    for plane in planes {
                        plane.iter_mut().zip(w).for_each(|(v, w)| *v *= w);
                    }
                }
            });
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
    /// The sum-factorised term equals the direct evaluation of the same quadrature (each
    /// fine-point value summed from all element nodes, no shared passes) on non-polynomial
    /// fields: 1e-12 of the largest value (round-off of the reordered sums), N = 3 and 6,
    /// one and two elements per axis.
    #[test]
    fn sum_factorisation_matches_direct_quadrature() {
        for (order, ex) in [(3, 2), (6, 1)] {
            let mesh = BoxMesh::new(order, 2.0, 1.0, ex, 2, geometric_bounds(0.0, 1.0, 2, 1.3));
            let ops = Ops::new(mesh.clone());
            let d = Dealias::new(&mesh);
            let len = mesh.n_nodes();
            let u: Vec3 = std::array::from_fn(|c| (0..len).map(|p| ((p * 7 + c * 13) as f64 * 0.37).sin()).collect());
            let fast = d.convective(&ops, &u);
            let (n, m) = (d.n, d.m);
            let (j, jd) = (&d.j, &d.jjd[m * n..]);
            let (_, wf) = gauss_legendre(m);
            let ax = &mesh.axes;
            let [nx, ny, _] = mesh.dims();
            let mut direct: Vec3 = std::array::from_fn(|_| vec![0.0; len]);
            for el in 0..ax[0].n_el * ax[1].n_el * ax[2].n_el {
                let e = [el % ax[0].n_el, (el / ax[0].n_el) % ax[1].n_el, el / (ax[0].n_el * ax[1].n_el)];
                let h: [f64; 3] = std::array::from_fn(|a| ax[a].h(e[a]));
                let node = |a: usize, b: usize, c: usize| {
                    ax[0].global(e[0], a) + nx * (ax[1].global(e[1], b) + ny * ax[2].global(e[2], c))
                };
                for (p, q, r) in (0..m * m * m).map(|i| (i % m, (i / m) % m, i / (m * m))) {
                    let (mut uf, mut g) = ([0.0; 3], [[0.0; 3]; 3]);
                    for (a, b, c) in (0..n * n * n).map(|i| (i % n, (i / n) % n, i / (n * n))) {
                        let (ja, jb, jc) = (j[p * n + a], j[q * n + b], j[r * n + c]);
                        let dir = [jd[p * n + a] * jb * jc, ja * jd[q * n + b] * jc, ja * jb * jd[r * n + c]];
                        for comp in 0..3 {
                            let v = u[comp][node(a, b, c)];
                            uf[comp] += ja * jb * jc * v;
                            for dd in 0..3 {
                                g[comp][dd] += dir[dd] * v * 2.0 / h[dd];
                            }
                        }
                    }
                    let w = h[0] * h[1] * h[2] / 8.0 * wf[p] * wf[q] * wf[r];
                    for (a, b, c) in (0..n * n * n).map(|i| (i % n, (i / n) % n, i / (n * n))) {
                        let t = j[p * n + a] * j[q * n + b] * j[r * n + c] * w;
                        for comp in 0..3 {
                            direct[comp][node(a, b, c)] -= t * (0..3).map(|dd| uf[dd] * g[comp][dd]).sum::<f64>();
                        }
                    }
                }
            }
            let mut mass = vec![1.0; len];
            ops.mul_mass(&mut mass, None);
            for comp in 0..3 {
                direct[comp].iter_mut().zip(&mass).for_each(|(v, w)| *v /= w);
                let scale = direct[comp].iter().fold(0.0, |a: f64, v| a.max(v.abs()));
                let err = fast[comp].iter().zip(&direct[comp]).fold(0.0, |a: f64, (x, y)| a.max((x - y).abs()));
                assert!(err <= 1e-12 * scale, "N = {order}, component {comp}: {err:e} of {scale:e}");
            }
        }
    }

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
