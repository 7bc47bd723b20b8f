//! Spectral-element operators by sum factorisation on the box mesh (PHYSICS.md, "Fluid").
//!
//! The mesh is a tensor product of 1-D element partitions, so every operator is a sum of
//! 1-D element operators applied along one axis, times the diagonal GLL mass of the other
//! two axes. Each 1-D pass applies an (N+1)×(N+1) matrix per element and sums the results
//! at shared (and periodic) nodes: that sum *is* the direct stiffness summation.
//!
//! Derivatives of C0 fields are discontinuous at element faces; [`Ops::deriv`] returns the
//! mass-weighted average of the element values there (Nek5000's `dssum` of `B ∂u`
//! followed by `B⁻¹`), so `W · deriv(p)` is exactly the weak gradient `∫ v ∂p`.
//!
//! Work is split over planes or plane chunks with rayon; every output value is computed by
//! one task in a fixed order, so results do not depend on the thread count.

use crate::mesh::BoxMesh;
use rayon::prelude::*;

/// Raw pointer shared by tasks that write disjoint index sets.
#[derive(Clone, Copy)]
struct SyncPtr(*mut f64);
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}
impl SyncPtr {
    fn get(self) -> *mut f64 {
        self.0
    }
}

/// The element matrices of the 1-D operators (row-major, (N+1)²).
#[derive(Debug, Clone)]
struct ElementMatrices {
    /// diag(ρ) D̂: the weighted derivative, Σ_e ∫ ℓ_a ∂f.
    wd: Vec<f64>,
    /// D̂ᵀ diag(ρ): its transpose, Σ_e ∫ ℓ_a' f.
    wdt: Vec<f64>,
    /// D̂ᵀ diag(ρ) D̂: the reference stiffness (times 2/h per element).
    k: Vec<f64>,
    /// The three matrices transposed (for the x pass, vectorised over the output node).
    wd_t: Vec<f64>,
    wdt_t: Vec<f64>,
    k_t: Vec<f64>,
}

/// Operators on scalar fields stored on the unique nodes of a [`BoxMesh`].
#[derive(Debug, Clone)]
pub struct Ops {
    pub mesh: BoxMesh,
    mats: ElementMatrices,
    /// Per axis, per element: 2 / h_e.
    inv_half_h: [Vec<f64>; 3],
    ones: [Vec<f64>; 3],
    /// Per axis: 1 / assembled weight.
    inv_weights: [Vec<f64>; 3],
}

/// Which 1-D element matrix a pass applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op1d {
    WeightedDeriv,
    WeightedDerivT,
    Stiffness,
}

impl Ops {
    pub fn new(mesh: BoxMesh) -> Self {
        let g = &mesh.gll;
        let np = g.np();
        let mut wd = vec![0.0; np * np];
        let mut wdt = vec![0.0; np * np];
        let mut k = vec![0.0; np * np];
        for a in 0..np {
            for b in 0..np {
                wd[a * np + b] = g.weights[a] * g.d[a * np + b];
                wdt[a * np + b] = g.d[b * np + a] * g.weights[b];
                k[a * np + b] = (0..np).map(|c| g.d[c * np + a] * g.weights[c] * g.d[c * np + b]).sum();
            }
        }
        let tr = |m: &[f64]| (0..np * np).map(|q| m[(q % np) * np + q / np]).collect::<Vec<f64>>();
        let (wd_t, wdt_t, k_t) = (tr(&wd), tr(&wdt), tr(&k));
        let inv_half_h = std::array::from_fn(|d| (0..mesh.axes[d].n_el).map(|e| 2.0 / mesh.axes[d].h(e)).collect());
        let ones = std::array::from_fn(|d| vec![1.0; mesh.axes[d].n_el]);
        let inv_weights = std::array::from_fn(|d| mesh.axes[d].weights.iter().map(|w| 1.0 / w).collect());
        Self { inv_weights, mesh, mats: ElementMatrices { wd, wdt, k, wd_t, wdt_t, k_t }, inv_half_h, ones }
    }

    pub fn n(&self) -> usize {
        self.mesh.n_nodes()
    }

    /// `out = Σ_e s_e M (f restricted to e)` along axis `ax`, summed at shared nodes.
    pub fn apply(&self, op: Op1d, ax: usize, f: &[f64], out: &mut [f64]) {
        let (m, mt, scale) = match op {
            Op1d::WeightedDeriv => (&self.mats.wd, &self.mats.wd_t, &self.ones[ax]),
            Op1d::WeightedDerivT => (&self.mats.wdt, &self.mats.wdt_t, &self.ones[ax]),
            Op1d::Stiffness => (&self.mats.k, &self.mats.k_t, &self.inv_half_h[ax]),
        };
        let [nx, ny, nz] = self.mesh.dims();
        let axis = &self.mesh.axes[ax];
        let np = self.mesh.gll.np();
        debug_assert_eq!(f.len(), nx * ny * nz);
        match ax {
            0 => out.par_chunks_mut(nx).zip(f.par_chunks(nx)).with_min_len(64).for_each(|(o, fr)| {
                o.fill(0.0);
                let mut loc = [0.0; crate::gll::ORDER_MAX + 1];
                for e in 0..axis.n_el {
                    let s = scale[e];
                    let base = e * axis.order;
                    // the last periodic element wraps its end node to node 0
                    let wrap = base + axis.order == nx;
                    loc[..np - 1].copy_from_slice(&fr[base..base + np - 1]);
                    loc[np - 1] = if wrap { fr[0] } else { fr[base + np - 1] };
                    let mut res = [0.0; crate::gll::ORDER_MAX + 1];
                    for (b, &v) in loc[..np].iter().enumerate() {
                        let col = &mt[b * np..(b + 1) * np];
                        res[..np].iter_mut().zip(col).for_each(|(r, c)| *r += c * v);
                    }
                    o[base..base + np - 1].iter_mut().zip(&res[..np - 1]).for_each(|(o, r)| *o += s * r);
                    let g = if wrap { 0 } else { base + np - 1 };
                    o[g] += s * res[np - 1];
                }
            }),
            _ => {
                // inner: contiguous length of one "line point"; lines along ax at stride inner.
                let (inner, n_axis, outer) = if ax == 1 { (nx, ny, nz) } else { (nx * ny, nz, 1) };
                let chunk =
                    if ax == 1 { inner } else { inner.div_ceil(4 * rayon::current_num_threads()).max(64).min(inner) };
                let n_chunks = inner.div_ceil(chunk);
                let ptr = SyncPtr(out.as_mut_ptr());
                (0..outer * n_chunks).into_par_iter().for_each(|item| {
                    let (o, c) = (item / n_chunks, item % n_chunks);
                    let (p0, p1) = (c * chunk, ((c + 1) * chunk).min(inner));
                    let off = o * inner * n_axis;
                    let out_base = ptr.get();
                    // SAFETY: task (o, c) writes only indices off + g·inner + p, p ∈ [p0, p1):
                    // disjoint between tasks, all within `out`.
                    let line = |g: usize| unsafe {
                        std::slice::from_raw_parts_mut(out_base.add(off + g * inner + p0), p1 - p0)
                    };
                    for g in 0..n_axis {
                        line(g).fill(0.0);
                    }
                    for e in 0..axis.n_el {
                        let s = scale[e];
                        for a in 0..np {
                            let dst = line(axis.global(e, a));
                            for b in 0..np {
                                let c = s * m[a * np + b];
                                let src =
                                    &f[off + axis.global(e, b) * inner + p0..off + axis.global(e, b) * inner + p1];
                                for (d, x) in dst.iter_mut().zip(src) {
                                    *d += c * x;
                                }
                            }
                        }
                    }
                });
            }
        }
    }

    /// Multiply `f` node-wise by `g(node index along ax)`.
    fn scale_along(&self, ax: usize, f: &mut [f64], g: impl Fn(usize) -> f64 + Sync) {
        let [nx, ny, _] = self.mesh.dims();
        f.par_chunks_mut(nx).enumerate().with_min_len(64).for_each(|(row, r)| {
            let (j, k) = (row % ny, row / ny);
            match ax {
                0 => r.iter_mut().enumerate().for_each(|(i, v)| *v *= g(i)),
                1 => r.iter_mut().for_each(|v| *v *= g(j)),
                _ => r.iter_mut().for_each(|v| *v *= g(k)),
            }
        });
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

    /// ∂f/∂x_ax at the nodes (mass-weighted average at element faces).
    pub fn deriv(&self, ax: usize, f: &[f64], out: &mut [f64]) {
        self.apply(Op1d::WeightedDeriv, ax, f, out);
        let w = &self.inv_weights[ax];
        self.scale_along(ax, out, |g| w[g]);
    }

    /// Gradient of a scalar.
    pub fn grad(&self, f: &[f64], out: &mut [Vec<f64>; 3]) {
        for (d, o) in out.iter_mut().enumerate() {
            self.deriv(d, f, o);
        }
    }

    /// ∇·u (tmp: one scratch field).
    pub fn div(&self, u: &[Vec<f64>; 3], out: &mut [f64], tmp: &mut [f64]) {
        self.deriv(0, &u[0], out);
        for d in 1..3 {
            self.deriv(d, &u[d], tmp);
            out.par_iter_mut().zip(tmp.par_iter()).for_each(|(o, t)| *o += t);
        }
    }

    /// ω = ∇×u (tmp: one scratch field).
    pub fn curl(&self, u: &[Vec<f64>; 3], out: &mut [Vec<f64>; 3], tmp: &mut [f64]) {
        // ω_c = ∂_a u_b − ∂_b u_a for (c, a, b) cyclic.
        for (c, a, b) in [(0, 1, 2), (1, 2, 0), (2, 0, 1)] {
            self.deriv(a, &u[b], &mut out[c]);
            self.deriv(b, &u[a], tmp);
            out[c].par_iter_mut().zip(tmp.par_iter()).for_each(|(o, t)| *o -= t);
        }
    }

    /// Assembled Helmholtz operator `h1 K f + h0 W f` (K the stiffness of −∇², W the mass),
    /// without boundary conditions (tmp: one scratch field).
    pub fn helmholtz(&self, f: &[f64], h0: f64, h1: f64, out: &mut [f64], tmp: &mut [f64]) {
        out.fill(0.0);
        for d in 0..3 {
            self.apply(Op1d::Stiffness, d, f, tmp);
            self.mul_mass(tmp, Some(d));
            out.par_iter_mut().zip(tmp.par_iter()).for_each(|(o, t)| *o += h1 * t);
        }
        if h0 != 0.0 {
            tmp.copy_from_slice(f);
            self.mul_mass(tmp, None);
            out.par_iter_mut().zip(tmp.par_iter()).for_each(|(o, t)| *o += h0 * t);
        }
    }

    /// Weak divergence `(∇q, v)` for every test function q: Σ_d (∂q/∂x_d, v_d) (tmp: one
    /// scratch field).
    pub fn weak_div(&self, v: &[Vec<f64>; 3], out: &mut [f64], tmp: &mut [f64]) {
        out.fill(0.0);
        for d in 0..3 {
            self.apply(Op1d::WeightedDerivT, d, &v[d], tmp);
            self.mul_mass(tmp, Some(d));
            out.par_iter_mut().zip(tmp.par_iter()).for_each(|(o, t)| *o += t);
        }
    }

    /// Diagonal of the assembled stiffness K (for Jacobi preconditioning).
    pub fn stiffness_diagonal(&self) -> Vec<f64> {
        let np = self.mesh.gll.np();
        let diag1: Vec<Vec<f64>> = (0..3)
            .map(|d| {
                let ax = &self.mesh.axes[d];
                let mut v = vec![0.0; ax.n()];
                for e in 0..ax.n_el {
                    for a in 0..np {
                        v[ax.global(e, a)] += self.inv_half_h[d][e] * self.mats.k[a * np + a];
                    }
                }
                v
            })
            .collect();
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
            o.apply(Op1d::WeightedDeriv, d, &f, g);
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
