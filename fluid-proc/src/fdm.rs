//! Fast diagonalisation (Lynch, Rice & Thomas 1964; Deville, Fischer & Mund 2002, §4.2.4):
//! the exact direct solver of the separable Helmholtz problem `(h1 K + h0 W) u = f` on the
//! box (docs/physics.md, "Solvers": the default).
//!
//! On a tensor-product box the assembled operator is
//! `h1 (Kx⊗Wy⊗Wz + Wx⊗Ky⊗Wz + Wx⊗Wy⊗Kz) + h0 Wx⊗Wy⊗Wz`. With the 1-D generalised
//! eigenproblems `K_d S_d = W_d S_d Λ_d`, `S_dᵀ W_d S_d = I` (faer's self-adjoint
//! eigensolver on `W^{-1/2} K W^{-1/2}`), its inverse is
//! `(Sx⊗Sy⊗Sz) (h1 (Λx⊕Λy⊕Λz) + h0)⁻¹ (Sx⊗Sy⊗Sz)ᵀ`: six dense matrix products (GEMMs).
//! Dirichlet nodes are removed from the z space (their rows of S are zero), so the solution
//! vanishes there. The null mode of the pure Neumann/periodic Poisson problem is dropped
//! (zero-mean solution).

use crate::mesh::{Axis, BoxMesh};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use rayon::prelude::*;

/// A 1-D generalised eigenbasis.
#[derive(Debug, Clone)]
struct Eig1d {
    /// n × m, zero rows at Dirichlet nodes.
    s: Mat<f64>,
    /// m × n, the transpose (kept contiguous for the GEMMs).
    st: Mat<f64>,
    lam: Vec<f64>,
}

impl Eig1d {
    fn new(axis: &Axis, gll: &crate::gll::Gll, dirichlet: [bool; 2]) -> Result<Self, faer::linalg::evd::EvdError> {
        let n = axis.n();
        let np = gll.np();
        let mut k = vec![0.0; n * n];
        for e in 0..axis.n_el {
            let s = 2.0 / axis.h(e);
            for a in 0..np {
                for b in 0..np {
                    let kab: f64 = (0..np).map(|c| gll.d[c * np + a] * gll.weights[c] * gll.d[c * np + b]).sum();
                    k[axis.global(e, a) * n + axis.global(e, b)] += s * kab;
                }
            }
        }
        let free: Vec<usize> =
            (0..n).filter(|&g| !((dirichlet[0] && g == 0) || (dirichlet[1] && g == n - 1))).collect();
        let m = free.len();
        let isw: Vec<f64> = free.iter().map(|&g| 1.0 / axis.weights[g].sqrt()).collect();
        let a = Mat::from_fn(m, m, |r, c| isw[r] * k[free[r] * n + free[c]] * isw[c]);
        let evd = a.self_adjoint_eigen(Side::Lower)?;
        let u = evd.U();
        let lam: Vec<f64> = (0..m).map(|i| evd.S().column_vector()[i]).collect();
        let lam = zero_null(lam);
        let mut s = Mat::zeros(n, m);
        for (r, &g) in free.iter().enumerate() {
            for c in 0..m {
                s[(g, c)] = isw[r] * u[(r, c)];
            }
        }
        let st = s.transpose().to_owned();
        Ok(Self { s, st, lam })
    }

    /// The generalised eigenproblem `K S = M S Λ`, `Sᵀ M S = I`, of a dense symmetric
    /// positive semi-definite `K` and a dense symmetric positive definite `M`, by
    /// `S = M^{-1/2} U` with `U Λ Uᵀ = M^{-1/2} K M^{-1/2}`. Eigenvalues below 1e-10 of the
    /// largest (the null modes of K, round-off away from 0) are set to exactly 0, so that
    /// the solve drops them. `None` if M is not positive definite.
    fn generalized(k: &Mat<f64>, m: &Mat<f64>) -> Result<Option<Self>, faer::linalg::evd::EvdError> {
        let n = m.nrows();
        let em = m.self_adjoint_eigen(Side::Lower)?;
        let (v, sm) = (em.U(), em.S().column_vector());
        let smax = (0..n).map(|i| sm[i]).fold(0.0, f64::max);
        if (0..n).any(|i| sm[i].is_nan() || sm[i] <= 1e-14 * smax) {
            return Ok(None);
        }
        let mis = Mat::from_fn(n, n, |r, c| (0..n).map(|q| v[(r, q)] * v[(c, q)] / sm[q].sqrt()).sum::<f64>());
        let a = &mis * k * &mis;
        let a = Mat::from_fn(n, n, |r, c| 0.5 * (a[(r, c)] + a[(c, r)]));
        let ea = a.self_adjoint_eigen(Side::Lower)?;
        let s = &mis * ea.U();
        let lam: Vec<f64> = (0..n).map(|i| ea.S().column_vector()[i]).collect();
        let st = s.transpose().to_owned();
        Ok(Some(Self { s, st, lam: zero_null(lam) }))
    }
}

/// Eigenvalues below 1e-10 of the largest set to exactly 0: the null modes of K, which
/// round-off leaves at ±1e-12 (the constant of a periodic or Neumann axis). Left there, the
/// 3-D null eigenvalue is ~1e-11, not 0, and the solve divides the part of a right-hand side
/// along the constant by it instead of dropping it: 1e16 times that part in the pressure,
/// with a non-constant spread of 1e4–1e5. Two-way coupling's ∫Q ≠ 0 fed that back, a loop
/// that blew up the frozen bed of the 1.68 × 1.40 box (results/scaled/README.md §8).
fn zero_null(lam: Vec<f64>) -> Vec<f64> {
    let lmax = lam.iter().fold(0.0, |a: f64, b| a.max(b.abs()));
    lam.into_iter().map(|l| if l.abs() < 1e-10 * lmax { 0.0 } else { l }).collect()
}

/// Boundary conditions of one scalar in z: Dirichlet (true) or natural (false) at
/// [bottom, top]. x and y are periodic.
pub type ZDirichlet = [bool; 2];

/// The fast-diagonalisation solver for one z boundary type.
#[derive(Debug, Clone)]
pub struct Fdm {
    dims: [usize; 3],
    mz: usize,
    ex: Eig1d,
    ey: Eig1d,
    ez: Eig1d,
    par: Par,
}

/// An eigen decomposition failed to converge (only possible for a degenerate mesh).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fast diagonalisation: 1-D eigenproblem of axis {axis} did not converge (or its mass is singular)")]
pub struct FdmError {
    pub axis: usize,
}

fn gemm(dst: MatMut<'_, f64>, lhs: MatRef<'_, f64>, rhs: MatRef<'_, f64>, par: Par) {
    matmul(dst, Accum::Replace, lhs, rhs, 1.0, par);
}

impl Fdm {
    pub fn new(mesh: &BoxMesh, z: ZDirichlet, threads: usize) -> Result<Self, FdmError> {
        let eig = |d: usize, bc: [bool; 2]| Eig1d::new(&mesh.axes[d], &mesh.gll, bc).map_err(|_| FdmError { axis: d });
        let ez = eig(2, z)?;
        let par = if threads > 1 { Par::rayon(threads) } else { Par::Seq };
        Ok(Self { dims: mesh.dims(), mz: ez.lam.len(), ex: eig(0, [false; 2])?, ey: eig(1, [false; 2])?, ez, par })
    }

    /// The exact solver of a separable operator `Kx⊗My⊗Mz + Mx⊗Ky⊗Mz + Mx⊗My⊗Kz` on an
    /// `m[0].nrows() × m[1].nrows() × m[2].nrows()` tensor grid (x fastest) from its dense
    /// 1-D factors (K symmetric positive semi-definite, M symmetric positive definite), e.g.
    /// the PN–PN−2 pressure operator E = D B⁻¹ Dᵀ ([`crate::pnpn2`]). [`solve`](Self::solve)
    /// with `h0 = 0, h1 = 1` then applies its (pseudo-)inverse, the common null mode of the
    /// three K dropped.
    pub fn separable(k: [Mat<f64>; 3], m: [Mat<f64>; 3], threads: usize) -> Result<Self, FdmError> {
        let eig = |d: usize| match Eig1d::generalized(&k[d], &m[d]) {
            Ok(Some(e)) => Ok(e),
            _ => Err(FdmError { axis: d }),
        };
        let [ex, ey, ez] = [eig(0)?, eig(1)?, eig(2)?];
        let par = if threads > 1 { Par::rayon(threads) } else { Par::Seq };
        let dims = [m[0].nrows(), m[1].nrows(), m[2].nrows()];
        Ok(Self { dims, mz: dims[2], ex, ey, ez, par })
    }

    /// Solve `(h1 K + h0 W) u = f` with u = 0 at the Dirichlet nodes; `f` is overwritten
    /// (used as scratch); `tmp` is scratch of the same size.
    pub fn solve(&self, f: &mut [f64], h0: f64, h1: f64, out: &mut [f64], tmp: &mut [f64]) {
        let [nx, ny, nz] = self.dims;
        let mz = self.mz;
        let par = self.par;
        // 1. T = Sxᵀ F, F as an nx × (ny nz) column-major matrix.
        gemm(
            MatMut::from_column_major_slice_mut(tmp, nx, ny * nz),
            self.ex.st.as_ref(),
            MatRef::from_column_major_slice(f, nx, ny * nz),
            par,
        );
        // 2. per z plane: T_k Sy.
        f.par_chunks_mut(nx * ny).zip(tmp.par_chunks(nx * ny)).for_each(|(o, t)| {
            gemm(
                MatMut::from_column_major_slice_mut(o, nx, ny),
                MatRef::from_column_major_slice(t, nx, ny),
                self.ey.s.as_ref(),
                Par::Seq,
            );
        });
        // 3. (nx ny) × nz times Sz (nz × mz).
        gemm(
            MatMut::from_column_major_slice_mut(&mut tmp[..nx * ny * mz], nx * ny, mz),
            MatRef::from_column_major_slice(f, nx * ny, nz),
            self.ez.s.as_ref(),
            par,
        );
        // 4. divide by the eigenvalues of the 3-D operator.
        let (lx, ly, lz) = (&self.ex.lam, &self.ey.lam, &self.ez.lam);
        tmp[..nx * ny * mz].par_chunks_mut(nx).enumerate().with_min_len(64).for_each(|(row, r)| {
            let (j, k) = (row % ny, row / ny);
            for (i, v) in r.iter_mut().enumerate() {
                let d = h1 * (lx[i] + ly[j] + lz[k]) + h0;
                // the null mode (d = 0 only for h0 = 0 and the constant) is set to zero
                *v = if d.abs() > 1e-13 * h1.abs().max(h0.abs()) { *v / d } else { 0.0 };
            }
        });
        // 5. back: times Szᵀ, Syᵀ per plane, Sx.
        gemm(
            MatMut::from_column_major_slice_mut(f, nx * ny, nz),
            MatRef::from_column_major_slice(&tmp[..nx * ny * mz], nx * ny, mz),
            self.ez.st.as_ref(),
            par,
        );
        tmp.par_chunks_mut(nx * ny).zip(f.par_chunks(nx * ny)).for_each(|(o, t)| {
            gemm(
                MatMut::from_column_major_slice_mut(o, nx, ny),
                MatRef::from_column_major_slice(t, nx, ny),
                self.ey.st.as_ref(),
                Par::Seq,
            );
        });
        gemm(
            MatMut::from_column_major_slice_mut(out, nx, ny * nz),
            self.ex.s.as_ref(),
            MatRef::from_column_major_slice(tmp, nx, ny * nz),
            par,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::geometric_bounds;
    use crate::ops::Ops;

    /// FDM inverts the matrix-free assembled operator: apply then solve returns the field
    /// to 1e-10 relative (condition number ~ N⁴/h² ~ 1e5 times round-off), for Dirichlet,
    /// mixed and pure-Neumann z conditions (the last on zero-mean data).
    #[test]
    fn fdm_inverts_the_assembled_helmholtz_operator() {
        let mesh = BoxMesh::new(6, 3.0, 2.0, 3, 2, geometric_bounds(0.0, 1.0, 3, 1.5));
        let ops = Ops::new(mesh.clone());
        let n = ops.n();
        for (bc, h0) in [([true, true], 5.0), ([true, false], 2.0), ([false, false], 0.0), ([false, false], 1.0)] {
            let fdm = Fdm::new(&mesh, bc, 1).unwrap();
            let nz = mesh.dims()[2];
            let nxy = n / nz;
            let mut u = mesh.sample(|x, y, z| (x * 2.0).sin() + (y * 3.1).cos() * z + z * z * x.cos());
            for p in 0..nxy {
                if bc[0] {
                    u[p] = 0.0;
                }
                if bc[1] {
                    u[p + nxy * (nz - 1)] = 0.0;
                }
            }
            if h0 == 0.0 {
                let mean = mesh.integrate(&u) / mesh.volume();
                u.iter_mut().for_each(|v| *v -= mean);
            }
            let (mut f, mut tmp, mut out) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            ops.helmholtz(&u, h0, 0.7, &mut f, &mut tmp);
            fdm.solve(&mut f, h0, 0.7, &mut out, &mut tmp);
            if h0 == 0.0 {
                let mean = mesh.integrate(&out) / mesh.volume();
                out.iter_mut().for_each(|v| *v -= mean);
            }
            let err = out.iter().zip(&u).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-10, "bc {bc:?} h0 {h0}: {err}");
        }
    }

    /// The null mode is dropped, not divided by round-off: the assembled constant source W 1
    /// (the part of an incompatible right-hand side along the null mode) solves to zero, on
    /// the two scaled EL3 meshes.
    #[test]
    fn the_null_mode_of_the_periodic_neumann_poisson_problem_is_dropped() {
        let zb = vec![0.0, 0.12, 0.22, 0.27, 0.30, 0.33, 0.36, 0.40, 0.46, 0.55, 0.68, 0.85, 1.06, 1.31];
        for (ly, ey) in [(0.70, 5), (1.40, 10)] {
            let mesh = BoxMesh::new(7, 1.68, ly, 4, ey, zb.clone());
            let fdm = Fdm::new(&mesh, [false, false], 1).unwrap();
            for lam in [&fdm.ex.lam, &fdm.ey.lam, &fdm.ez.lam] {
                assert_eq!(lam.iter().filter(|l| **l == 0.0).count(), 1, "one null mode per axis: {lam:?}");
            }
            // the assembled constant source: W 1, the tensor product of the axes' weights
            let [nx, ny, nz] = mesh.dims();
            let w = |d: usize, i: usize| mesh.axes[d].weights[i];
            let mut f: Vec<f64> =
                (0..nx * ny * nz).map(|p| w(0, p % nx) * w(1, p / nx % ny) * w(2, p / (nx * ny))).collect();
            let (mut tmp, mut out) = (vec![0.0; f.len()], vec![0.0; f.len()]);
            fdm.solve(&mut f, 0.0, 1.0, &mut out, &mut tmp);
            let max = out.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(max < 1e-10, "ly {ly}: the constant solved to {max:e}");
        }
    }
}
