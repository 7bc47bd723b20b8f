//! Spectral-element operators by sum factorisation on the box mesh (docs/physics.md, "Fluid").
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

use crate::gll::Gll;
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
    /// 1.0 for every x node (the weight of a row without x mass).
    ones: Vec<f64>,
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

/// One z plane of a fused operator (see [`Ops::fused`]).
struct PlaneTask<'a, 'b> {
    ops: &'a Ops,
    terms: &'b [Term<'a>],
    k: usize,
    out: &'b mut [f64],
}

/// Rows of an x term computed together (independent FMA chains sharing the matrix loads).
const X_ROWS: usize = 4;

impl Kernel for PlaneTask<'_, '_> {
    type Out = ();

    #[inline(always)]
    fn run<A: Arith>(self) {
        let PlaneTask { ops, terms, k, out } = self;
        let [nx, ny, _] = ops.mesh.dims();
        let w = &ops.mesh.axes;
        let row_c = |t: &Term<'_>, j: usize| {
            t.scale * if t.mass[1] { w[1].weights[j] } else { 1.0 } * if t.mass[2] { w[2].weights[k] } else { 1.0 }
        };
        let is_x = |t: &&Term<'_>| matches!(t.op, Some((0, _)));
        out.fill(0.0);
        // the y, z and identity terms with the same x weight: one pass per row, all their
        // source rows (of this plane for y, of ≤ 2N + 1 planes for z) in one sum
        let mut srcs: Vec<(f64, &[f64])> = Vec::new();
        for x_mass in [false, true] {
            let group: Vec<&Term<'_>> = terms.iter().filter(|t| !is_x(t) && t.mass[0] == x_mass).collect();
            if group.is_empty() {
                continue;
            }
            let wx = if x_mass { &w[0].weights[..] } else { &ops.ones[..] };
            for (j, row) in out.chunks_exact_mut(nx).enumerate() {
                srcs.clear();
                for t in &group {
                    let (c, f) = (row_c(t, j), t.f);
                    let line = |jj: usize, kk: usize| &f[nx * (jj + ny * kk)..nx * (jj + 1 + ny * kk)];
                    match t.op {
                        None => srcs.push((c, line(j, k))),
                        // plain loops: an iterator adaptor here is not inlined into the
                        // target-feature kernel
                        Some((1, op)) => {
                            let (idx, val) = op.row(j);
                            for (&g, &v) in idx.iter().zip(val) {
                                srcs.push((c * v, line(g, k)));
                            }
                        }
                        Some((_, op)) => {
                            let (idx, val) = op.row(k);
                            for (&g, &v) in idx.iter().zip(val) {
                                srcs.push((c * v, line(j, g)));
                            }
                        }
                    }
                }
                accumulate::<A>(row, 1.0, wx, &srcs);
            }
        }
        // x terms, X_ROWS rows at a time; they carry no x mass (their 1-D operator is along
        // x): the row weight is the operator's post factor
        let lanes = terms.iter().filter_map(|t| t.op).map(|(_, o)| o.lanes).max().unwrap_or(0);
        let (sin, sout) = (nx + 1, nx + 1 + lanes);
        let (mut xin, mut xout) = (vec![0.0; X_ROWS * sin], vec![0.0; X_ROWS * sout]);
        for t in terms.iter().filter(is_x) {
            let Some((_, op)) = t.op else { continue };
            debug_assert!(!t.mass[0]);
            let f = &t.f[nx * ny * k..nx * ny * (k + 1)];
            let mut j = 0;
            while j < ny {
                let rows = if j + X_ROWS <= ny {
                    x_rows::<A, X_ROWS>(op, &w[0], &f[nx * j..], &mut xin, &mut xout);
                    X_ROWS
                } else if j + X_ROWS / 2 <= ny {
                    x_rows::<A, { X_ROWS / 2 }>(op, &w[0], &f[nx * j..], &mut xin, &mut xout);
                    X_ROWS / 2
                } else {
                    x_rows::<A, 1>(op, &w[0], &f[nx * j..], &mut xin, &mut xout);
                    1
                };
                for r in 0..rows {
                    let row = &mut out[nx * (j + r)..nx * (j + r + 1)];
                    accumulate::<A>(row, row_c(t, j + r), &op.post, &[(1.0, &xout[r * sout..r * sout + nx])]);
                }
                j += rows;
            }
        }
    }
}

/// `out_i += c w_i Σ_s v_s src_s[i]`: 2 flops per source and point, one load per source
/// and vector. Register blocks of 4 vectors (2 if the row is shorter, 1 for a short tail),
/// the last one shifted back to end at the row's end (its lanes before `i` are left out),
/// with two interleaved partial sums over the sources: 8 independent FMA chains.
#[inline(always)]
fn accumulate<A: Arith>(out: &mut [f64], c: f64, w: &[f64], srcs: &[(f64, &[f64])]) {
    let n = out.len();
    let mut i = 0;
    while i < n {
        let r = n - i;
        i += if r >= 4 * LANES || (r > 2 * LANES && n >= 4 * LANES) {
            block::<A, { 4 * LANES }>(out, c, w, srcs, i.min(n - 4 * LANES), i);
            r.min(4 * LANES)
        } else if r > LANES && n >= 2 * LANES {
            block::<A, { 2 * LANES }>(out, c, w, srcs, i.min(n - 2 * LANES), i);
            r.min(2 * LANES)
        } else if n >= LANES {
            block::<A, LANES>(out, c, w, srcs, i.min(n - LANES), i);
            r.min(LANES)
        } else {
            block::<A, 1>(out, c, w, srcs, i, i);
            1
        };
    }
}

/// Lanes `start..start + L` of [`accumulate`], written from `from` on.
#[inline(always)]
fn block<A: Arith, const L: usize>(
    out: &mut [f64],
    c: f64,
    w: &[f64],
    srcs: &[(f64, &[f64])],
    start: usize,
    from: usize,
) {
    let (mut a0, mut a1) = ([0.0; L], [0.0; L]);
    let lanes = |s: &[f64]| -> [f64; L] { s[start..start + L].try_into().expect("L values") };
    let mut pairs = srcs.chunks_exact(2);
    for p in &mut pairs {
        let ((v0, s0), (v1, s1)) = (p[0], p[1]);
        let (s0, s1) = (lanes(s0), lanes(s1));
        for l in 0..L {
            a0[l] = A::madd(v0, s0[l], a0[l]);
            a1[l] = A::madd(v1, s1[l], a1[l]);
        }
    }
    if let [(v, s)] = pairs.remainder() {
        let s = lanes(s);
        for l in 0..L {
            a0[l] = A::madd(*v, s[l], a0[l]);
        }
    }
    let w = lanes(w);
    let r: &mut [f64; L] = (&mut out[start..start + L]).try_into().expect("L values");
    for l in 0..L {
        let new = A::madd(c * w[l], a0[l] + a1[l], r[l]);
        r[l] = if start + l >= from { new } else { r[l] };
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
        Self { mesh, deriv, weighted_deriv_t, stiffness, ones }
    }

    pub fn n(&self) -> usize {
        self.mesh.n_nodes()
    }

    /// `out = Σ_terms` in one pass over the output, z plane by z plane (one rayon task per
    /// plane, its planes held in L1/L2): per row, one register-blocked sum over the source
    /// rows of all y, z and identity terms (rows of the plane for y, of ≤ 2N + 1 planes for
    /// z, which stay in L2 while the task walks its planes), coefficients and mass factors
    /// folded in; then the x terms by [`x_rows`]. Every output plane is written to memory
    /// once; its values do not depend on the thread count.
    fn fused(&self, terms: &[Term<'_>], out: &mut [f64]) {
        let [nx, ny, _] = self.mesh.dims();
        debug_assert!(terms.iter().all(|t| t.f.len() == out.len()) && out.len() == self.n());
        out.par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(k, plane)| simd::run(PlaneTask { ops: self, terms, k, out: plane }));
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
