//! Interpolation and deposition on stretched, periodic coupling grids.
//!
//! * Trilinear interpolation reproduces fields linear in each direction to round-off, on a
//!   stretched grid, also in the cells that cross the periodic faces (fields periodic and
//!   piecewise linear there).
//! * Deposition conserves volume, momentum and the flux integral to round-off: Σ φ w = Σ V_p,
//!   Σ f w = Σ F_p, Σ q w_x w_y = Σ v_p V_p, for particles across the periodic faces and
//!   against both walls.

use super::Row;
use crate::bedgen::Rng;
use crate::coupling::{interpolate, locate};
use crate::deposit::{Depositor, Kernel, Stencil, TwoStep};
use crate::params::volume;
use schemas::CouplingGrid;

/// A stretched grid: uneven spacing in x, y (periodic) and z (walls).
pub fn stretched_grid(n: [usize; 3], lx: f64, ly: f64, lz: f64) -> CouplingGrid {
    let axis = |n: usize, l: f64, periodic: bool| -> (Vec<f64>, Vec<f64>) {
        let m = if periodic { n } else { n - 1 };
        let s = |i: usize| {
            let t = i as f64 / m as f64;
            l * (t + 0.08 * (2.0 * std::f64::consts::PI * t).sin() / (2.0 * std::f64::consts::PI))
        };
        let c: Vec<f64> = (0..n).map(s).collect();
        // trapezoid weights (periodic: half the two neighbouring spacings)
        let w = (0..n)
            .map(|i| {
                let left = if i > 0 {
                    c[i] - c[i - 1]
                } else if periodic {
                    c[0] + l - c[n - 1]
                } else {
                    0.0
                };
                let right = if i + 1 < n {
                    c[i + 1] - c[i]
                } else if periodic {
                    c[0] + l - c[n - 1]
                } else {
                    0.0
                };
                0.5 * (left + right)
            })
            .collect();
        (c, w)
    };
    let (x, wx) = axis(n[0], lx, true);
    let (y, wy) = axis(n[1], ly, true);
    let (z, wz) = axis(n[2], lz, false);
    CouplingGrid::new(x, y, z, (wx, wy, wz), lx, ly).expect("valid stretched grid")
}

pub fn interpolation_rows() -> Vec<Row> {
    let g = stretched_grid([13, 9, 11], 1.3, 0.7, 0.9);
    let mut rng = Rng::new(3);
    // interior: f linear in each direction
    let f = |x: f64, y: f64, z: f64| (0.3 + 2.0 * x) * (1.5 - y) * (0.2 + z) + 0.7 * x * y * z - z;
    let mut v = vec![0.0; g.n_nodes()];
    for k in 0..g.nz() {
        for j in 0..g.ny() {
            for i in 0..g.nx() {
                v[g.index(i, j, k)] = f(g.x[i], g.y[j], g.z[k]);
            }
        }
    }
    let (x_last, y_last) = (g.x[g.nx() - 1], g.y[g.ny() - 1]);
    let mut err: f64 = 0.0;
    for _ in 0..2000 {
        let p = [rng.range(g.x[0], x_last), rng.range(g.y[0], y_last), rng.range(g.z[0], g.z[g.nz() - 1])];
        err = err.max((interpolate(&g, &locate(&g, p), &v) - f(p[0], p[1], p[2])).abs());
    }
    let mut rows = vec![Row::new("interpolation_linear_interior", "max abs error", err, 0.0, 1e-12)];
    // across the periodic faces: a periodic hat field, linear between its nodes
    let hx = |i: usize| (i as f64 * 1.7).sin();
    let mut h = vec![0.0; g.n_nodes()];
    for k in 0..g.nz() {
        for j in 0..g.ny() {
            for i in 0..g.nx() {
                h[g.index(i, j, k)] = hx(i) * (1.0 + j as f64) + g.z[k];
            }
        }
    }
    let mut err: f64 = 0.0;
    for _ in 0..500 {
        // points in the last cell in x (between x[nx−1] and x[0] + lx) and in y, any z
        let tx = rng.uniform();
        let ty = rng.uniform();
        let z = rng.range(g.z[0], g.z[g.nz() - 1]);
        let x = x_last + tx * (g.x[0] + g.lx - x_last) + 3.0 * g.lx; // also a far image
        let y = y_last + ty * (g.y[0] + g.ly - y_last) - g.ly;
        let (nx, ny) = (g.nx(), g.ny());
        let along_x = |j: f64| (1.0 - tx) * hx(nx - 1) * j + tx * hx(0) * j;
        let exact = (1.0 - ty) * along_x(ny as f64) + ty * along_x(1.0) + z;
        err = err.max((interpolate(&g, &locate(&g, [x, y, z]), &h) - exact).abs());
    }
    rows.push(Row::new("interpolation_linear_periodic_faces", "max abs error", err, 0.0, 1e-12));
    rows
}

/// Particles placed across both periodic faces and touching both walls.
fn edge_particles(g: &CouplingGrid, d: f64, n: usize, rng: &mut Rng) -> Vec<[f64; 3]> {
    let zt = g.z[g.nz() - 1];
    (0..n)
        .map(|k| {
            let x = if k % 2 == 0 { rng.range(-0.02, 0.02).rem_euclid(g.lx) } else { rng.range(0.0, g.lx) };
            let y = if k % 3 == 0 { rng.range(-0.02, 0.02).rem_euclid(g.ly) } else { rng.range(0.0, g.ly) };
            let z = match k % 4 {
                0 => g.z[0] + 0.5 * d,
                1 => zt - 0.5 * d,
                _ => rng.range(g.z[0] + 0.5 * d, zt - 0.5 * d),
            };
            [x, y, z]
        })
        .collect()
}

pub fn deposition_rows() -> Vec<Row> {
    let g = stretched_grid([24, 16, 20], 0.6, 0.3, 0.2);
    let d = 0.025;
    // the paper's feedback widths 9, 3, 1.2 d_p (x, y, z)
    let dep = Depositor::new(&g, Kernel::new([9.0 * d, 3.0 * d, 1.2 * d], 1e-3));
    let mut rng = Rng::new(11);
    let xs = edge_particles(&g, d, 400, &mut rng);
    let st: Vec<Stencil> = xs.iter().map(|p| dep.stencil(&g, *p)).collect();
    let vp: Vec<f64> = xs.iter().map(|_| volume(d * rng.range(0.8, 1.2))).collect();
    let force: Vec<f64> = (0..3 * xs.len()).map(|_| rng.range(-1.0, 1.0)).collect();
    let n = g.n_nodes();
    let mut phi = vec![0.0; n];
    dep.deposit(&g, &st, &vp, 1, &mut phi);
    let mut f = vec![0.0; 3 * n];
    dep.deposit(&g, &st, &force, 3, &mut f);
    let w: Vec<f64> = (0..n).map(|c| g.weight(c % g.nx(), (c / g.nx()) % g.ny(), c / (g.nx() * g.ny()))).collect();
    let integral = |a: &[f64]| a.iter().zip(&w).map(|(a, w)| a * w).sum::<f64>();
    let vol: f64 = vp.iter().sum();
    let mut rows =
        vec![Row::new("deposition_volume", "sum(phi w)/sum(V_p) - 1", integral(&phi) / vol - 1.0, 0.0, 1e-12)];
    for c in 0..3 {
        let total: f64 = (0..xs.len()).map(|p| force[3 * p + c]).sum();
        let scale: f64 = (0..xs.len()).map(|p| force[3 * p + c].abs()).sum();
        rows.push(Row::new(
            format!("deposition_momentum_{}", ["x", "y", "z"][c]),
            "|sum(f w) - sum(F)|/sum|F|",
            (integral(&f[c * n..(c + 1) * n]) - total).abs() / scale,
            0.0,
            1e-12,
        ));
    }
    // flux (eq. 45): z-integral is 1, so Σ q w_x w_y = Σ v V_p
    let vv: Vec<f64> = (0..xs.len()).flat_map(|p| [force[3 * p] * vp[p], 0.0, 0.0]).collect();
    let q = dep.deposit_xy(&g, &st, &vv, 3);
    let qi: f64 = (0..g.nx() * g.ny()).map(|c| q[c] * g.wx[c % g.nx()] * g.wy[c / g.nx()]).sum();
    let total: f64 = (0..xs.len()).map(|p| vv[3 * p]).sum();
    let scale: f64 = (0..xs.len()).map(|p| vv[3 * p].abs()).sum();
    rows.push(Row::new(
        "deposition_flux_q",
        "|sum(q w) - sum(v V_p)|/sum|v V_p|",
        (qi - total).abs() / scale,
        0.0,
        1e-12,
    ));
    // the two-step form: conservative to round-off as well, and close to the direct form
    let ts = TwoStep::new(&g, &dep);
    let mut phi2 = vec![0.0; n];
    ts.deposit(&g, &dep, &xs, &vp, 1, &mut phi2);
    let mut f2 = vec![0.0; 3 * n];
    ts.deposit(&g, &dep, &xs, &force, 3, &mut f2);
    rows.push(Row::new(
        "deposition_two_step_volume",
        "sum(phi w)/sum(V_p) - 1",
        integral(&phi2) / vol - 1.0,
        0.0,
        1e-12,
    ));
    let total: f64 = (0..xs.len()).map(|p| force[3 * p]).sum();
    let scale: f64 = (0..xs.len()).map(|p| force[3 * p].abs()).sum();
    rows.push(Row::new(
        "deposition_two_step_momentum_x",
        "|sum(f w) - sum(F)|/sum|F|",
        (integral(&f2[..n]) - total).abs() / scale,
        0.0,
        1e-12,
    ));
    let l2 = |a: &[f64]| a.iter().zip(&w).map(|(a, w)| a * a * w).sum::<f64>().sqrt();
    let diff: Vec<f64> = phi.iter().zip(&phi2).map(|(a, b)| a - b).collect();
    // the hat widens the kernel by h²/6 in variance per axis (here h/σ ≈ 0.3–0.8): a
    // difference of a few per cent is expected; 20 % flags a broken filter
    rows.push(Row::new(
        "deposition_two_step_vs_direct",
        "||phi_2 - phi||/||phi|| (w-weighted L2)",
        l2(&diff) / l2(&phi),
        0.0,
        0.2,
    ));
    // the kernel is a Gaussian of the stated widths: FWHM of one particle's x weights
    let mid = dep.stencil(&g, [0.3, 0.15, 0.1]);
    let s2: f64 = mid
        .x
        .idx
        .iter()
        .zip(&mid.x.g)
        .map(|(i, gx)| {
            let dx = g.x[*i as usize] - 0.3;
            gx * g.wx[*i as usize] * dx * dx
        })
        .sum();
    let fwhm = 2.0 * (2.0 * std::f64::consts::LN_2).sqrt() * s2.sqrt();
    // second moment on a grid of spacing ≈ 0.025 (≈ δ_x/9): quadrature error well below 2 %
    rows.push(Row::new("deposition_kernel_width_x", "FWHM / (9 d_p)", fwhm / (9.0 * d), 1.0, 0.02));
    rows
}
