//! Jacobi-preconditioned conjugate gradients on the matrix-free assembled Helmholtz
//! operator `h1 K + h0 W` (docs/physics.md, "Solvers": the iterative solver kept for
//! comparison with the fast diagonalisation). Reductions are summed per fixed-size chunk
//! and then in chunk order, so results do not depend on the thread count.

use crate::fdm::ZDirichlet;
use crate::ops::Ops;
use rayon::prelude::*;

/// Iterations and final relative residual ‖r‖₂ / ‖f‖₂ of one solve.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SolveReport {
    pub iterations: usize,
    pub residual: f64,
}

const CHUNK: usize = 4096;

/// Deterministic dot product.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let parts: Vec<f64> =
        a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)).map(|(x, y)| x.iter().zip(y).map(|(x, y)| x * y).sum()).collect();
    parts.iter().sum()
}

/// Zero the Dirichlet z planes of `v`.
pub fn mask(v: &mut [f64], nxy: usize, bc: ZDirichlet) {
    let n = v.len();
    if bc[0] {
        v[..nxy].fill(0.0);
    }
    if bc[1] {
        v[n - nxy..].fill(0.0);
    }
}

/// Solve `(h1 K + h0 W) u = f` with u = 0 on the Dirichlet planes; `u` holds the initial
/// guess on entry. For the singular pure-Neumann problem (h0 = 0, no Dirichlet plane) the
/// right-hand side is projected to zero sum and the zero-mean solution is returned.
#[allow(clippy::too_many_arguments)]
pub fn solve(
    ops: &Ops,
    diag_k: &[f64],
    bc: ZDirichlet,
    f: &[f64],
    h0: f64,
    h1: f64,
    u: &mut [f64],
    tol: f64,
    max_iter: usize,
) -> SolveReport {
    let n = ops.n();
    let nxy = n / ops.mesh.dims()[2];
    let singular = h0 == 0.0 && !bc[0] && !bc[1];
    let mut rhs = f.to_vec();
    mask(&mut rhs, nxy, bc);
    if singular {
        let mean = rhs.iter().sum::<f64>() / n as f64;
        rhs.iter_mut().for_each(|v| *v -= mean);
    }
    let mut w = vec![1.0; n];
    ops.mul_mass(&mut w, None);
    let minv: Vec<f64> = diag_k.iter().zip(&w).map(|(k, w)| 1.0 / (h1 * k + h0 * w)).collect();
    let mut tmp = vec![0.0; n];
    mask(u, nxy, bc);
    let report = cg(
        |p, ap| {
            ops.helmholtz(p, h0, h1, ap, &mut tmp);
            mask(ap, nxy, bc);
        },
        |r, z| z.par_iter_mut().zip(r.par_iter().zip(minv.par_iter())).for_each(|(z, (r, m))| *z = r * m),
        &rhs,
        u,
        tol,
        max_iter,
    );
    if singular {
        let mean = ops.mesh.integrate(u) / ops.mesh.volume();
        u.iter_mut().for_each(|v| *v -= mean);
    }
    report
}

/// Preconditioned conjugate gradients on a symmetric positive (semi-)definite operator:
/// `apply(p, A p)`, `precond(r, M⁻¹ r)`; `u` holds the initial guess on entry. Stops when
/// ‖r‖₂ / ‖f‖₂ ≤ `tol` or after `max_iter` iterations. For a singular operator `f` must be
/// in its range (the caller projects it).
pub fn cg(
    mut apply: impl FnMut(&[f64], &mut [f64]),
    mut precond: impl FnMut(&[f64], &mut [f64]),
    f: &[f64],
    u: &mut [f64],
    tol: f64,
    max_iter: usize,
) -> SolveReport {
    let n = f.len();
    let (mut r, mut ap, mut z) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    apply(u, &mut ap);
    r.par_iter_mut().zip(f.par_iter().zip(ap.par_iter())).for_each(|(r, (f, a))| *r = f - a);
    let fnorm = dot(f, f).sqrt().max(f64::MIN_POSITIVE);
    precond(&r, &mut z);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut report = SolveReport { iterations: 0, residual: dot(&r, &r).sqrt() / fnorm };
    while report.residual > tol && report.iterations < max_iter {
        apply(&p, &mut ap);
        let alpha = rz / dot(&p, &ap);
        u.par_iter_mut().zip(p.par_iter()).for_each(|(u, p)| *u += alpha * p);
        r.par_iter_mut().zip(ap.par_iter()).for_each(|(r, a)| *r -= alpha * a);
        precond(&r, &mut z);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        p.par_iter_mut().zip(z.par_iter()).for_each(|(p, z)| *p = z + beta * *p);
        report.iterations += 1;
        report.residual = dot(&r, &r).sqrt() / fnorm;
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fdm::Fdm;
    use crate::mesh::{BoxMesh, geometric_bounds};

    /// PCG and FDM solve the same problem: agreement to 1e-8 relative at tol 1e-12.
    #[test]
    fn pcg_agrees_with_fast_diagonalisation() {
        let mesh = BoxMesh::new(5, 2.0, 1.0, 2, 2, geometric_bounds(0.0, 1.0, 3, 1.2));
        let ops = Ops::new(mesh.clone());
        let n = ops.n();
        let dk = ops.stiffness_diagonal();
        for (bc, h0) in [([true, true], 3.0), ([false, false], 0.0)] {
            let mut f = mesh.sample(|x, y, z| (3.0 * x).sin() * (6.0 * y).cos() + z - 0.5);
            let mut u = vec![0.0; n];
            let rep = solve(&ops, &dk, bc, &f, h0, 0.5, &mut u, 1e-12, 5000);
            assert!(rep.residual <= 1e-12 && rep.iterations > 5, "{rep:?}");
            let (mut out, mut tmp) = (vec![0.0; n], vec![0.0; n]);
            if h0 == 0.0 {
                let m = f.iter().sum::<f64>() / n as f64;
                f.iter_mut().for_each(|v| *v -= m);
            }
            Fdm::new(&mesh, bc, 1).unwrap().solve(&mut f, h0, 0.5, &mut out, &mut tmp);
            if h0 == 0.0 {
                let m = mesh.integrate(&out) / mesh.volume();
                out.iter_mut().for_each(|v| *v -= m);
            }
            let scale = out.iter().map(|v| v.abs()).fold(0.0, f64::max);
            let err = out.iter().zip(&u).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-8 * scale, "{bc:?}: {err} (scale {scale})");
        }
    }
}
