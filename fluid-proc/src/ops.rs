//! Spectral-element operators by sum factorisation on the box mesh (PHYSICS.md, "Fluid").
//!
//! The mesh is a tensor product of 1-D element partitions, so every operator is a sum of
//! 1-D element operators applied along one axis, times the diagonal GLL mass of the other
//! two axes. A 1-D operator applies an (N+1)×(N+1) matrix per element and sums the results
//! at shared (and periodic) nodes: that sum *is* the direct stiffness summation.
//!
//! Derivatives of C0 fields are discontinuous at element faces; [`Ops::deriv`] returns the
//! mass-weighted average of the element values there (Nek5000's `dssum` of `B ∂u`
//! followed by `B⁻¹`), so `W · deriv(p)` is exactly the weak gradient `∫ v ∂p`.
//!
//! Every operator is one fused pass ([`Ops::fused`]): the output is written once, z plane by
//! z plane, its 1-D terms and mass factors combined in registers (cost per operator in its
//! doc comment; the roofline in BENCHMARKS.md). The kernels run on the machine's vector
//! unit through [`crate::simd`]. Planes are rayon tasks; every output value is computed by
//! one task in a fixed order, so results do not depend on the thread count.

use crate::gll::{Gll, ORDER_MAX};
use crate::mesh::{Axis, BoxMesh};
use crate::simd::{self, Arith, Kernel};
use rayon::prelude::*;

/// Lanes of the kernels' register blocks: one AVX-512 vector of f64.
const LANES: usize = 8;

/// Which 1-D element matrix (row-major, (N+1)²).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// diag(ρ) D̂: the weighted derivative, Σ_e ∫ ℓ_a ∂f.
    WeightedDeriv,
    /// D̂ᵀ diag(ρ): its transpose, Σ_e ∫ ℓ_a' f.
    WeightedDerivT,
    /// D̂ᵀ diag(ρ) D̂: the reference stiffness (times 2/h per element).
    Stiffness,
}

fn element_matrix(g: &Gll, kind: Kind) -> Vec<f64> {
    let np = g.np();
    let (w, d) = (&g.weights, &g.d);
    (0..np * np)
        .map(|q| {
            let (a, b) = (q / np, q % np);
            match kind {
                Kind::WeightedDeriv => w[a] * d[a * np + b],
                Kind::WeightedDerivT => d[b * np + a] * w[b],
                Kind::Stiffness => (0..np).map(|c| d[c * np + a] * w[c] * d[c * np + b]).sum(),
            }
        })
        .collect()
}

/// An assembled 1-D operator along one axis:
/// `(A f)_g = post_g Σ_{(e, a): g(e, a) = g} s_e Σ_b M_ab f_{g(e, b)}`, in the two forms
/// the kernels use: element columns for the contiguous x rows, assembled rows (CSR) for the
/// strided y and z lines.
#[derive(Debug, Clone)]
struct AxisOp {
    np: usize,
    /// `np` rounded up to a multiple of [`LANES`].
    lanes: usize,
    /// Column b of M at `b * lanes`, zero-padded to `lanes` rows.
    cols: Vec<f64>,
    /// Per element: s_e.
    scale: Vec<f64>,
    /// Per unique node: post_g.
    post: Vec<f64>,
    /// The assembled rows, s_e and post_g folded in, shared-node entries merged (columns
    /// increasing): row g is `idx[ptr[g]..ptr[g + 1]]`, `val[..]`.
    ptr: Vec<usize>,
    idx: Vec<usize>,
    val: Vec<f64>,
}

impl AxisOp {
    fn new(axis: &Axis, m: &[f64], scale: Vec<f64>, post: Vec<f64>) -> Self {
        let np = axis.order + 1;
        let lanes = np.div_ceil(LANES) * LANES;
        let mut cols = vec![0.0; np * lanes];
        for b in 0..np {
            for a in 0..np {
                cols[b * lanes + a] = m[a * np + b];
            }
        }
        let mut rows: Vec<Vec<(usize, f64)>> = vec![vec![]; axis.n()];
        for e in 0..axis.n_el {
            for a in 0..np {
                for b in 0..np {
                    rows[axis.global(e, a)].push((axis.global(e, b), scale[e] * m[a * np + b]));
                }
            }
        }
        let (mut ptr, mut idx, mut val) = (vec![0], vec![], vec![]);
        for (g, mut r) in rows.into_iter().enumerate() {
            // stable: equal columns are summed in element order
            r.sort_by_key(|&(c, _)| c);
            let mut merged: Vec<(usize, f64)> = vec![];
            for (c, v) in r {
                match merged.last_mut() {
                    Some((lc, lv)) if *lc == c => *lv += v,
                    _ => merged.push((c, v)),
                }
            }
            idx.extend(merged.iter().map(|&(c, _)| c));
            val.extend(merged.iter().map(|&(_, v)| post[g] * v));
            ptr.push(idx.len());
        }
        Self { np, lanes, cols, scale, post, ptr, idx, val }
    }

    fn row(&self, g: usize) -> (&[usize], &[f64]) {
        let r = self.ptr[g]..self.ptr[g + 1];
        (&self.idx[r.clone()], &self.val[r])
    }

    /// The assembled diagonal A_gg.
    fn diagonal(&self) -> Vec<f64> {
        (0..self.post.len())
            .map(|g| {
                let (idx, val) = self.row(g);
                idx.iter().zip(val).find(|&(&c, _)| c == g).map_or(0.0, |(_, v)| *v)
            })
            .collect()
    }
}

/// Operators on scalar fields stored on the unique nodes of a [`BoxMesh`].
#[derive(Debug, Clone)]
pub struct Ops {
    pub mesh: BoxMesh,
    /// Per axis: W⁻¹ diag(ρ)D̂ assembled, the derivative at the nodes.
    deriv: [AxisOp; 3],
    /// Per axis: D̂ᵀ diag(ρ) assembled.
    weighted_deriv_t: [AxisOp; 3],
    /// Per axis: (2/h_e) D̂ᵀ diag(ρ) D̂ assembled, the 1-D stiffness.
    stiffness: [AxisOp; 3],
    /// 1.0 for every x node (the mass factor of a row without x mass).
    ones: Vec<f64>,
    /// The mass factors of a z plane: 1, W_x, W_y, W_x W_y (index: x + 2 y).
    mass_planes: [Vec<f64>; 4],
}

/// One term of a fused operator: `scale · Π_{d ∈ mass} W_d · A f` (`op` = None: A = I).
#[derive(Clone, Copy)]
struct Term<'a> {
    f: &'a [f64],
    op: Option<(usize, &'a AxisOp)>,
    scale: f64,
    mass: [bool; 3],
}

const NO_MASS: [bool; 3] = [false; 3];

/// The mass of the two axes other than `d`.
fn mass_without(d: usize) -> [bool; 3] {
    std::array::from_fn(|e| e != d)
}

/// Most entries of an assembled 1-D row: two elements of N + 1 nodes sharing one.
const ROW_MAX: usize = 2 * ORDER_MAX + 1;

/// One z plane of a fused operator (see [`Ops::fused`]).
struct Plane<'a, 'b> {
    ops: &'a Ops,
    terms: &'b [Term<'a>],
    k: usize,
    out: &'b mut [f64],
}

/// Rows of an x term computed together (independent FMA chains sharing the matrix loads).
const X_ROWS: usize = 4;

impl Kernel for Plane<'_, '_> {
    type Out = ();

    #[inline(always)]
    fn run<A: Arith>(self) {
        let Plane { ops, terms, k, out } = self;
        let [nx, ny, _] = ops.mesh.dims();
        let (nxy, w) = (nx * ny, &ops.mesh.axes);
        let lanes = terms.iter().filter_map(|t| t.op).map(|(_, o)| o.lanes).max().unwrap_or(0);
        let (sin, sout) = (nx + 1, nx + 1 + lanes);
        let (mut xin, mut xout) = (vec![0.0; X_ROWS * sin], vec![0.0; X_ROWS * sout]);
        let mut srcs: [(f64, &[f64]); ROW_MAX] = [(0.0, &[]); ROW_MAX];
        out.fill(0.0);
        for t in terms {
            let ck = t.scale * if t.mass[2] { w[2].weights[k] } else { 1.0 };
            let plane = |kk: usize| &t.f[nxy * kk..nxy * (kk + 1)];
            let row_c = |j: usize| ck * if t.mass[1] { w[1].weights[j] } else { 1.0 };
            let wx = if t.mass[0] { &w[0].weights[..] } else { &ops.ones[..] };
            match t.op {
                None => accumulate::<A>(out, ck, ops.mass_xy(t.mass), &[(1.0, plane(k))]),
                Some((2, op)) => {
                    let (idx, val) = op.row(k);
                    for (s, (&g, &v)) in srcs.iter_mut().zip(idx.iter().zip(val)) {
                        *s = (v, plane(g));
                    }
                    accumulate::<A>(out, ck, ops.mass_xy(t.mass), &srcs[..idx.len()]);
                }
                Some((1, op)) => {
                    let f = plane(k);
                    for (j, row) in out.chunks_exact_mut(nx).enumerate() {
                        let (idx, val) = op.row(j);
                        for (s, (&g, &v)) in srcs.iter_mut().zip(idx.iter().zip(val)) {
                            *s = (v, &f[nx * g..nx * (g + 1)]);
                        }
                        accumulate::<A>(row, row_c(j), wx, &srcs[..idx.len()]);
                    }
                }
                Some((_, op)) => {
                    // x terms carry no x mass (their 1-D operator is along x): the row
                    // weight is the operator's post factor
                    debug_assert!(!t.mass[0]);
                    let (f, wx) = (plane(k), &op.post[..]);
                    let mut j = 0;
                    while j + X_ROWS <= ny {
                        x_rows::<A, X_ROWS>(op, &w[0], &f[nx * j..], &mut xin, &mut xout);
                        for r in 0..X_ROWS {
                            let row = &mut out[nx * (j + r)..nx * (j + r + 1)];
                            accumulate::<A>(row, row_c(j + r), wx, &[(1.0, &xout[r * sout..r * sout + nx])]);
                        }
                        j += X_ROWS;
                    }
                    for j in j..ny {
                        x_rows::<A, 1>(op, &w[0], &f[nx * j..], &mut xin, &mut xout);
                        accumulate::<A>(&mut out[nx * j..nx * (j + 1)], row_c(j), wx, &[(1.0, &xout[..nx])]);
                    }
                }
            }
        }
    }
}

/// `out_i += c w_i Σ_s v_s src_s[i]`: 2 flops per source and point, one load per source
/// and vector, in register blocks of 4 vectors (independent FMA chains), then 2, 1, ½, ⅛.
#[inline(always)]
fn accumulate<A: Arith>(out: &mut [f64], c: f64, w: &[f64], srcs: &[(f64, &[f64])]) {
    let n = out.len();
    let mut i = 0;
    while i + 4 * LANES <= n {
        block::<A, { 4 * LANES }>(out, c, w, srcs, i);
        i += 4 * LANES;
    }
    if i + 2 * LANES <= n {
        block::<A, { 2 * LANES }>(out, c, w, srcs, i);
        i += 2 * LANES;
    }
    if i + LANES <= n {
        block::<A, LANES>(out, c, w, srcs, i);
        i += LANES;
    }
    if i + 4 <= n {
        block::<A, 4>(out, c, w, srcs, i);
        i += 4;
    }
    while i < n {
        block::<A, 1>(out, c, w, srcs, i);
        i += 1;
    }
}

#[inline(always)]
fn block<A: Arith, const L: usize>(out: &mut [f64], c: f64, w: &[f64], srcs: &[(f64, &[f64])], i: usize) {
    let mut acc = [0.0; L];
    for &(v, s) in srcs {
        let s: &[f64; L] = s[i..i + L].try_into().expect("L values");
        for l in 0..L {
            acc[l] = A::madd(v, s[l], acc[l]);
        }
    }
    let w: &[f64; L] = w[i..i + L].try_into().expect("L values");
    let r: &mut [f64; L] = (&mut out[i..i + L]).try_into().expect("L values");
    for l in 0..L {
        r[l] = A::madd(c * w[l], acc[l], r[l]);
    }
}

/// `R` consecutive x rows of `op` (the contiguous axis; row r starts at `f[r nx]`): per
/// element the (N+1)-vector `s_e M f_e`, vectorised over the output node (column b of M
/// times the broadcast f_b, the R rows as independent chains), written with the shared
/// node summed (post is left to the caller): 2(N+1)²/N flops per point. `xin`, `xout` are
/// scratch of R rows of nx + 1 and nx + 1 + lanes; row r of the result is
/// `xout[r (nx + 1 + lanes)..][..nx]`.
#[inline(always)]
fn x_rows<A: Arith, const R: usize>(op: &AxisOp, axis: &Axis, f: &[f64], xin: &mut [f64], xout: &mut [f64]) {
    let n = axis.n();
    let (np, lanes) = (op.np, op.lanes);
    let (sin, sout) = (n + 1, n + 1 + lanes);
    for r in 0..R {
        let (src, dst) = (&f[r * n..(r + 1) * n], &mut xin[r * sin..(r + 1) * sin]);
        dst[..n].copy_from_slice(src);
        // the last periodic element ends at node 0
        dst[n] = src[0];
        xout[r * sout] = 0.0;
    }
    for e in 0..axis.n_el {
        let base = e * axis.order;
        let s = op.scale[e];
        for c in (0..lanes).step_by(LANES) {
            let mut acc = [[0.0; LANES]; R];
            for b in 0..np {
                let col: &[f64; LANES] = op.cols[b * lanes + c..b * lanes + c + LANES].try_into().expect("lanes");
                for (r, a) in acc.iter_mut().enumerate() {
                    let v = xin[r * sin + base + b];
                    for l in 0..LANES {
                        a[l] = A::madd(col[l], v, a[l]);
                    }
                }
            }
            // lanes past N write zeros the next element overwrites; node 0 of the element
            // keeps the previous element's end value
            for (r, a) in acc.iter().enumerate() {
                let o = r * sout + base + c;
                let dst: &mut [f64; LANES] = (&mut xout[o..o + LANES]).try_into().expect("lanes");
                let prev = if c == 0 { dst[0] } else { 0.0 };
                for l in 0..LANES {
                    dst[l] = s * a[l];
                }
                dst[0] += prev;
            }
        }
    }
    for r in 0..R {
        if axis.periodic {
            xout[r * sout] += xout[r * sout + n];
        }
    }
}

impl Ops {
    pub fn new(mesh: BoxMesh) -> Self {
        let op = |d: usize, kind: Kind| {
            let axis = &mesh.axes[d];
            let m = element_matrix(&mesh.gll, kind);
            let scale = (0..axis.n_el).map(|e| if kind == Kind::Stiffness { 2.0 / axis.h(e) } else { 1.0 }).collect();
            let post = axis.weights.iter().map(|w| if kind == Kind::WeightedDeriv { 1.0 / w } else { 1.0 }).collect();
            AxisOp::new(axis, &m, scale, post)
        };
        let deriv = std::array::from_fn(|d| op(d, Kind::WeightedDeriv));
        let weighted_deriv_t = std::array::from_fn(|d| op(d, Kind::WeightedDerivT));
        let stiffness = std::array::from_fn(|d| op(d, Kind::Stiffness));
        let ones = vec![1.0; mesh.axes[0].n()];
        let [nx, ny, _] = mesh.dims();
        let (wx, wy) = (&mesh.axes[0].weights, &mesh.axes[1].weights);
        let mass_planes = std::array::from_fn(|m| {
            (0..nx * ny)
                .map(|p| if m & 1 == 1 { wx[p % nx] } else { 1.0 } * if m & 2 == 2 { wy[p / nx] } else { 1.0 })
                .collect()
        });
        Self { mesh, deriv, weighted_deriv_t, stiffness, ones, mass_planes }
    }

    /// The x–y mass factors of a term, per point of a z plane.
    fn mass_xy(&self, mass: [bool; 3]) -> &[f64] {
        &self.mass_planes[mass[0] as usize + 2 * mass[1] as usize]
    }

    pub fn n(&self) -> usize {
        self.mesh.n_nodes()
    }

    /// `out = Σ_terms` in one pass over the output, z plane by z plane (one rayon task per
    /// plane): an x term runs [`x_rows`] on the rows, a y term combines the rows of the
    /// plane, a z term the whole plane from ≤ 2N + 1 planes (held in L2 while the task
    /// walks its planes), each in register blocks; the mass factors are applied on the way.
    /// Every output is written once; its value does not depend on the thread count.
    fn fused(&self, terms: &[Term<'_>], out: &mut [f64]) {
        let [nx, ny, _] = self.mesh.dims();
        debug_assert!(terms.iter().all(|t| t.f.len() == out.len()) && out.len() == self.n());
        out.par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(k, plane)| simd::run(Plane { ops: self, terms, k, out: plane }));
    }

    /// Multiply by the 3-D mass, leaving out axis `skip` (or none).
    pub fn mul_mass(&self, f: &mut [f64], skip: Option<usize>) {
        let [nx, ny, _] = self.mesh.dims();
        let w = &self.mesh.axes;
        f.par_chunks_mut(nx).enumerate().with_min_len(64).for_each(|(row, r)| {
            let (j, k) = (row % ny, row / ny);
            let wyz = if skip == Some(1) { 1.0 } else { w[1].weights[j] }
                * if skip == Some(2) { 1.0 } else { w[2].weights[k] };
            if skip == Some(0) {
                r.iter_mut().for_each(|v| *v *= wyz);
            } else {
                r.iter_mut().zip(&w[0].weights).for_each(|(v, wx)| *v *= wx * wyz);
            }
        });
    }

    /// ∂f/∂x_ax at the nodes (mass-weighted average at element faces): one fused pass,
    /// 2(N+1)²/N flops and 16 bytes (read f, write out) per point.
    pub fn deriv(&self, ax: usize, f: &[f64], out: &mut [f64]) {
        self.fused(&[Term { f, op: Some((ax, &self.deriv[ax])), scale: 1.0, mass: NO_MASS }], out);
    }

    /// Gradient of a scalar.
    pub fn grad(&self, f: &[f64], out: &mut [Vec<f64>; 3]) {
        for (d, o) in out.iter_mut().enumerate() {
            self.deriv(d, f, o);
        }
    }

    /// ∇·u, one fused pass (`_tmp`: unused scratch of the callers' interface).
    pub fn div(&self, u: &[Vec<f64>; 3], out: &mut [f64], _tmp: &mut [f64]) {
        let terms: [Term<'_>; 3] =
            std::array::from_fn(|d| Term { f: &u[d], op: Some((d, &self.deriv[d])), scale: 1.0, mass: NO_MASS });
        self.fused(&terms, out);
    }

    /// ω = ∇×u, one fused pass per component (`_tmp`: unused scratch).
    pub fn curl(&self, u: &[Vec<f64>; 3], out: &mut [Vec<f64>; 3], _tmp: &mut [f64]) {
        // ω_c = ∂_a u_b − ∂_b u_a for (c, a, b) cyclic.
        for (c, a, b) in [(0, 1, 2), (1, 2, 0), (2, 0, 1)] {
            let terms = [
                Term { f: &u[b], op: Some((a, &self.deriv[a])), scale: 1.0, mass: NO_MASS },
                Term { f: &u[a], op: Some((b, &self.deriv[b])), scale: -1.0, mass: NO_MASS },
            ];
            self.fused(&terms, &mut out[c]);
        }
    }

    /// Assembled Helmholtz operator `h1 K f + h0 W f` (K the stiffness of −∇², W the mass),
    /// without boundary conditions: `h1 Σ_d (⊗_{e≠d} W_e) K_d f + h0 W f` in one fused pass,
    /// 6(N+1)²/N + 12 flops and 16 bytes (read f, write out) per point (`_tmp`: unused
    /// scratch of the callers' interface).
    pub fn helmholtz(&self, f: &[f64], h0: f64, h1: f64, out: &mut [f64], _tmp: &mut [f64]) {
        let mut terms: Vec<Term<'_>> =
            (0..3).map(|d| Term { f, op: Some((d, &self.stiffness[d])), scale: h1, mass: mass_without(d) }).collect();
        if h0 != 0.0 {
            terms.push(Term { f, op: None, scale: h0, mass: [true; 3] });
        }
        self.fused(&terms, out);
    }

    /// Weak divergence `(∇q, v)` for every test function q: Σ_d (∂q/∂x_d, v_d), one fused
    /// pass (`_tmp`: unused scratch).
    pub fn weak_div(&self, v: &[Vec<f64>; 3], out: &mut [f64], _tmp: &mut [f64]) {
        let terms: [Term<'_>; 3] = std::array::from_fn(|d| Term {
            f: &v[d],
            op: Some((d, &self.weighted_deriv_t[d])),
            scale: 1.0,
            mass: mass_without(d),
        });
        self.fused(&terms, out);
    }

    /// Diagonal of the assembled stiffness K (for Jacobi preconditioning).
    pub fn stiffness_diagonal(&self) -> Vec<f64> {
        let diag1: Vec<Vec<f64>> = self.stiffness.iter().map(AxisOp::diagonal).collect();
        let [nx, ny, _] = self.mesh.dims();
        let w = &self.mesh.axes;
        (0..self.n())
            .map(|p| {
                let (i, j, k) = (p % nx, (p / nx) % ny, p / (nx * ny));
                diag1[0][i] * w[1].weights[j] * w[2].weights[k]
                    + w[0].weights[i] * diag1[1][j] * w[2].weights[k]
                    + w[0].weights[i] * w[1].weights[j] * diag1[2][k]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::geometric_bounds;
    use std::f64::consts::PI;

    /// The unfused reference (the operators' previous code path): `out = Σ_e s_e M f_e`
    /// along axis `ax`, element by element, summed at shared nodes.
    fn reference_apply(o: &Ops, kind: Kind, ax: usize, f: &[f64], out: &mut [f64]) {
        let dims = o.mesh.dims();
        let axis = &o.mesh.axes[ax];
        let np = o.mesh.gll.np();
        let m = element_matrix(&o.mesh.gll, kind);
        let stride = [1, dims[0], dims[0] * dims[1]][ax];
        out.fill(0.0);
        for p in (0..f.len()).filter(|p| (p / stride).is_multiple_of(dims[ax])) {
            for e in 0..axis.n_el {
                let s = if kind == Kind::Stiffness { 2.0 / axis.h(e) } else { 1.0 };
                for a in 0..np {
                    for b in 0..np {
                        out[p + axis.global(e, a) * stride] += s * m[a * np + b] * f[p + axis.global(e, b) * stride];
                    }
                }
            }
        }
    }

    /// A reproducible field of uniform values in [−1, 1).
    fn random_field(n: usize, seed: u64) -> Vec<f64> {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    /// The fused operators equal the composition of the reference axis operators, mass
    /// products and sums on random fields, to 1e-13 of the largest value (round-off of the
    /// reordered sums), for N = 2, 5, 7, 9, 12 on meshes with one (periodic wrap) to four
    /// elements per axis and stretched z.
    #[test]
    fn fused_operators_match_the_reference_composition() {
        for (n, ex, ey, ez) in [(2, 3, 2, 2), (5, 4, 3, 3), (7, 1, 2, 3), (9, 2, 1, 2), (12, 2, 2, 1)] {
            let o = Ops::new(BoxMesh::new(n, 2.0 * PI, 2.0, ex, ey, geometric_bounds(0.0, 1.5, ez, 1.3)));
            let len = o.n();
            let f = random_field(len, n as u64);
            let v = [random_field(len, 11), random_field(len, 12), random_field(len, 13)];
            let close = |new: &[f64], reference: &[f64], what: &str| {
                let scale = reference.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
                let err = new.iter().zip(reference).fold(0.0, |m: f64, (a, b)| m.max((a - b).abs()));
                assert!(err <= 1e-13 * scale, "N = {n}, {what}: {err:e} of {scale:e}");
            };
            let (mut out, mut tmp) = (vec![0.0; len], vec![0.0; len]);
            let (h0, h1) = (3.7, 0.013);
            let mut reference = vec![0.0; len];
            for d in 0..3 {
                reference_apply(&o, Kind::Stiffness, d, &f, &mut tmp);
                o.mul_mass(&mut tmp, Some(d));
                reference.iter_mut().zip(&tmp).for_each(|(r, t)| *r += h1 * t);
            }
            tmp.copy_from_slice(&f);
            o.mul_mass(&mut tmp, None);
            reference.iter_mut().zip(&tmp).for_each(|(r, t)| *r += h0 * t);
            o.helmholtz(&f, h0, h1, &mut out, &mut tmp);
            close(&out, &reference, "Helmholtz");
            for d in 0..3 {
                reference_apply(&o, Kind::WeightedDeriv, d, &f, &mut reference);
                let [nx, ny, _] = o.mesh.dims();
                let w = &o.mesh.axes[d].weights;
                for (p, r) in reference.iter_mut().enumerate() {
                    *r /= w[[p % nx, (p / nx) % ny, p / (nx * ny)][d]];
                }
                o.deriv(d, &f, &mut out);
                close(&out, &reference, "derivative");
            }
            reference.fill(0.0);
            for d in 0..3 {
                reference_apply(&o, Kind::WeightedDerivT, d, &v[d], &mut tmp);
                o.mul_mass(&mut tmp, Some(d));
                reference.iter_mut().zip(&tmp).for_each(|(r, t)| *r += t);
            }
            o.weak_div(&v, &mut out, &mut tmp);
            close(&out, &reference, "weak divergence");
        }
    }

    fn ops(n: usize) -> Ops {
        Ops::new(BoxMesh::new(n, 2.0 * PI, 2.0, 3, 2, geometric_bounds(0.0, 1.5, 3, 1.3)))
    }

    /// Derivatives of a field polynomial of degree ≤ N per element in z and periodic
    /// trigonometric in x, y converge spectrally: 1e-7 at N = 12 for sin(x) on 3 elements.
    #[test]
    fn derivatives_match_exact_values() {
        let o = ops(12);
        let f = o.mesh.sample(|x, y, z| x.sin() * (PI * y).cos() * z.powi(3));
        let mut out = vec![0.0; o.n()];
        for (d, exact) in [
            (
                0,
                Box::new(|x: f64, y: f64, z: f64| x.cos() * (PI * y).cos() * z.powi(3))
                    as Box<dyn Fn(f64, f64, f64) -> f64>,
            ),
            (1, Box::new(|x: f64, y: f64, z: f64| -PI * x.sin() * (PI * y).sin() * z.powi(3))),
            (2, Box::new(|x: f64, y: f64, z: f64| 3.0 * x.sin() * (PI * y).cos() * z * z)),
        ] {
            o.deriv(d, &f, &mut out);
            let ex = o.mesh.sample(exact);
            let err = out.iter().zip(&ex).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-7, "axis {d}: {err}");
        }
    }

    /// Green's identity: (∇q, ∇f) = qᵀ K f, and the weak gradient is the transpose of the
    /// weak divergence: qᵀ W ∂f = −(∂q, f) + boundary terms. Checked with random-ish fields:
    /// 1e-11 relative (round-off).
    #[test]
    fn stiffness_and_weak_operators_are_consistent() {
        let o = ops(6);
        let n = o.n();
        let q = o.mesh.sample(|x, y, z| (x + 0.3).sin() * (2.0 * y).cos() + z * z);
        let f = o.mesh.sample(|x, y, z| (x + 1.0).cos() * (2.0 * y).cos() * (1.0 + z.powi(3)));
        let mut kf = vec![0.0; n];
        let mut tmp = vec![0.0; n];
        o.helmholtz(&f, 0.0, 1.0, &mut kf, &mut tmp);
        let qkf: f64 = q.iter().zip(&kf).map(|(a, b)| a * b).sum();
        let mut gf = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        for (d, g) in gf.iter_mut().enumerate() {
            reference_apply(&o, Kind::WeightedDeriv, d, &f, g);
        }
        let mut gq = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        o.grad(&q, &mut gq);
        // symmetric: qᵀKf = fᵀKq
        let mut kq = vec![0.0; n];
        o.helmholtz(&q, 0.0, 1.0, &mut kq, &mut tmp);
        let fkq: f64 = f.iter().zip(&kq).map(|(a, b)| a * b).sum();
        assert!(((qkf - fkq) / qkf).abs() < 1e-11, "{qkf} vs {fkq}");
        // constants are in the kernel of K (periodic x, y; natural BC in z)
        let one = vec![1.0; n];
        o.helmholtz(&one, 0.0, 1.0, &mut kq, &mut tmp);
        assert!(kq.iter().all(|v| v.abs() < 1e-10));
        // the weak divergence is the transpose of the weighted derivative:
        // fᵀ weak_div(v) = Σ_d (W ∂_d f)ᵀ v_d
        let mut wdiv = vec![0.0; n];
        o.weak_div(&gq, &mut wdiv, &mut tmp);
        let lhs: f64 = f.iter().zip(&wdiv).map(|(a, b)| a * b).sum();
        let mut rhs = 0.0;
        for d in 0..3 {
            o.mul_mass(&mut gf[d], Some(d));
            rhs += gf[d].iter().zip(&gq[d]).map(|(a, b)| a * b).sum::<f64>();
        }
        assert!(((lhs - rhs) / rhs).abs() < 1e-11, "{lhs} vs {rhs}");
    }
}
