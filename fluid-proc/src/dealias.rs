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
    /// GL weights.
    wf: Vec<f64>,
}

/// `out[i + m (b + nb c)] = Σ_a A[i][a] in[a + na (b + nb c)]` then the same along the
/// second and third index: the tensor-product map A⊗A⊗A from na³ to m³ values.
fn tensor3(a: &[f64], m: usize, na: usize, input: &[f64], t1: &mut [f64], t2: &mut [f64], out: &mut [f64]) {
    for c in 0..na {
        for b in 0..na {
            let src = &input[na * (b + na * c)..na * (b + 1 + na * c)];
            let dst = &mut t1[m * (b + na * c)..m * (b + 1 + na * c)];
            for i in 0..m {
                let row = &a[i * na..(i + 1) * na];
                dst[i] = row.iter().zip(src).map(|(x, y)| x * y).sum();
            }
        }
    }
    for c in 0..na {
        for jj in 0..m {
            let dst = &mut t2[m * (jj + m * c)..m * (jj + 1 + m * c)];
            dst.fill(0.0);
            for b in 0..na {
                let w = a[jj * na + b];
                let src = &t1[m * (b + na * c)..m * (b + 1 + na * c)];
                dst.iter_mut().zip(src).for_each(|(d, s)| *d += w * s);
            }
        }
    }
    for kk in 0..m {
        let dst = &mut out[m * m * kk..m * m * (kk + 1)];
        dst.fill(0.0);
        for c in 0..na {
            let w = a[kk * na + c];
            let src = &t2[m * m * c..m * m * (c + 1)];
            dst.iter_mut().zip(src).for_each(|(d, s)| *d += w * s);
        }
    }
}

impl Dealias {
    pub fn new(mesh: &BoxMesh) -> Self {
        let np = mesh.gll.np();
        let m = (3 * np).div_ceil(2);
        let (xf, wf) = gauss_legendre(m);
        Self {
            m,
            j: interpolation_matrix(&mesh.gll.nodes, &xf),
            wf,
        }
    }

    /// N(u) = −(u·∇)u, over-integrated.
    pub fn convective(&self, ops: &Ops, u: &Vec3) -> Vec3 {
        let mesh = &ops.mesh;
        let g = &mesh.gll;
        let np = g.np();
        let m = self.m;
        let [nx, ny, _] = mesh.dims();
        let ax = &mesh.axes;
        let (ex, ey, ez) = (ax[0].n_el, ax[1].n_el, ax[2].n_el);
        let n_el = ex * ey * ez;
        let jt: Vec<f64> = (0..np)
            .flat_map(|a| (0..m).map(move |i| (a, i)))
            .map(|(a, i)| self.j[i * np + a])
            .collect();
        let np3 = np * np * np;
        let m3 = m * m * m;
        let mut acc = [
            vec![0.0; mesh.n_nodes()],
            vec![0.0; mesh.n_nodes()],
            vec![0.0; mesh.n_nodes()],
        ];
        let batch = 64;
        for b0 in (0..n_el).step_by(batch) {
            let locals: Vec<Vec<f64>> = (b0..(b0 + batch).min(n_el))
                .into_par_iter()
                .map(|el| {
                    let (e0, e1, e2) = (el % ex, (el / ex) % ey, el / (ex * ey));
                    let idx = |a: usize, b: usize, c: usize| {
                        ax[0].global(e0, a) + nx * (ax[1].global(e1, b) + ny * ax[2].global(e2, c))
                    };
                    let scale = [2.0 / ax[0].h(e0), 2.0 / ax[1].h(e1), 2.0 / ax[2].h(e2)];
                    let jac = ax[0].h(e0) * ax[1].h(e1) * ax[2].h(e2) / 8.0;
                    let (mut t1, mut t2) = (vec![0.0; m * np * np], vec![0.0; m * m * np]);
                    let mut loc = vec![0.0; np3];
                    let mut dl = vec![0.0; np3];
                    let mut uf = vec![vec![0.0; m3]; 3];
                    let mut gf = vec![vec![0.0; m3]; 9];
                    for c in 0..3 {
                        for cc in 0..np {
                            for bb in 0..np {
                                for aa in 0..np {
                                    loc[aa + np * (bb + np * cc)] = u[c][idx(aa, bb, cc)];
                                }
                            }
                        }
                        tensor3(&self.j, m, np, &loc, &mut t1, &mut t2, &mut uf[c]);
                        for d in 0..3 {
                            for cc in 0..np {
                                for bb in 0..np {
                                    for aa in 0..np {
                                        let (ii, stride) = match d {
                                            0 => (aa, 1),
                                            1 => (bb, np),
                                            _ => (cc, np * np),
                                        };
                                        let base = aa + np * (bb + np * cc) - ii * stride;
                                        let row = &g.d[ii * np..(ii + 1) * np];
                                        dl[aa + np * (bb + np * cc)] =
                                            scale[d] * (0..np).map(|q| row[q] * loc[base + q * stride]).sum::<f64>();
                                    }
                                }
                            }
                            tensor3(&self.j, m, np, &dl, &mut t1, &mut t2, &mut gf[3 * c + d]);
                        }
                    }
                    let mut out = vec![0.0; 3 * np3];
                    let mut prod = vec![0.0; m3];
                    let (mut s1, mut s2) = (vec![0.0; np * m * m], vec![0.0; np * np * m]);
                    for c in 0..3 {
                        for q in 0..m3 {
                            let (i, jj, kk) = (q % m, (q / m) % m, q / (m * m));
                            let w = jac * self.wf[i] * self.wf[jj] * self.wf[kk];
                            prod[q] = -w
                                * (uf[0][q] * gf[3 * c][q] + uf[1][q] * gf[3 * c + 1][q] + uf[2][q] * gf[3 * c + 2][q]);
                        }
                        tensor3(&jt, np, m, &prod, &mut s1, &mut s2, &mut out[c * np3..(c + 1) * np3]);
                    }
                    out
                })
                .collect();
            for (off, out) in locals.iter().enumerate() {
                let el = b0 + off;
                let (e0, e1, e2) = (el % ex, (el / ex) % ey, el / (ex * ey));
                for c in 0..3 {
                    for cc in 0..np {
                        for bb in 0..np {
                            for aa in 0..np {
                                let gidx =
                                    ax[0].global(e0, aa) + nx * (ax[1].global(e1, bb) + ny * ax[2].global(e2, cc));
                                acc[c][gidx] += out[c * np3 + aa + np * (bb + np * cc)];
                            }
                        }
                    }
                }
            }
        }
        let mut winv = vec![1.0; mesh.n_nodes()];
        ops.mul_mass(&mut winv, None);
        for a in acc.iter_mut() {
            a.par_iter_mut().zip(winv.par_iter()).for_each(|(v, w)| *v /= w);
        }
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::geometric_bounds;

    /// For a velocity that is a polynomial of degree ≤ N in each element, the dealiased
    /// term equals the L2 projection of the exact −(u·∇)u; for a low-degree field whose
    /// product stays of degree ≤ N it equals the nodal value: u = (z, x z, 1) (degree 2),
    /// −(u·∇)u = (−1, −(z² + x), 0)·... checked at N = 6 to 1e-12.
    #[test]
    fn over_integration_is_exact_for_resolved_products() {
        let mesh = BoxMesh::new(6, 2.0, 1.0, 1, 1, geometric_bounds(0.0, 1.0, 2, 1.3));
        // periodic directions need periodic fields: use u independent of x, y
        let u = [
            mesh.sample(|_, _, z| z * z),
            mesh.sample(|_, _, z| 1.0 - z),
            mesh.sample(|_, _, z| z * (1.0 - z)),
        ];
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
