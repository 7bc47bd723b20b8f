//! Deposition onto the coupling grid with the anisotropic Gaussian of eq. 1,
//! σ_i = δ_i/(2√(2 ln 2)), cut off at r_c (eq. 3), periodic in x and y, mirrored at the
//! bottom and top walls (image particles at 2 z_wall − z_p).
//!
//! The kernel is separable, so each particle's discrete weights are normalised per axis:
//! Σ_i g_x,i w_x,i = 1 and likewise for y and z, which makes Σ_nodes G w = 1 to round-off
//! (docs/physics.md, "Normalise each particle's discrete weights"). Hence ∫φ = N_p V_p (eq. 4),
//! Σ f_pf w = −Σ F (eq. 44) and the z-integral of eq. 45 is exactly 1.
//!
//! Deposition is a gather over z-planes: each plane sums the particles that touch it in
//! particle order, so the result does not depend on the thread count.

use rayon::prelude::*;
use schemas::CouplingGrid;

/// The Gaussian of eq. 1 with its cut-off (eq. 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kernel {
    pub sigma: [f64; 3],
    pub rc: [f64; 3],
}

impl Kernel {
    /// From the full widths at half maximum δ_i and the cut-off ratio ε.
    pub fn new(widths: [f64; 3], epsilon: f64) -> Self {
        let s = 2.0 * (2.0 * std::f64::consts::LN_2).sqrt();
        let r = (-epsilon.ln() / std::f64::consts::LN_2).sqrt();
        Self { sigma: widths.map(|w| w / s), rc: widths.map(|w| 0.5 * w * r) }
    }
}

/// Normalised 1-D weights of one particle on one axis: `Σ g[n] w[idx[n]] = 1`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AxisWeights {
    pub idx: Vec<u32>,
    pub g: Vec<f64>,
}

impl AxisWeights {
    fn normalise(mut self, w: &[f64]) -> Self {
        let s: f64 = self.idx.iter().zip(&self.g).map(|(i, g)| g * w[*i as usize]).sum();
        for g in &mut self.g {
            *g /= s;
        }
        self
    }
    /// The weights as runs of consecutive nodes: (first node, weights). A periodic axis has
    /// two runs where the kernel wraps, otherwise one.
    fn runs(&self) -> impl Iterator<Item = (usize, &[f64])> + '_ {
        let mut k = 0;
        std::iter::from_fn(move || {
            let start = k;
            k += 1;
            while k < self.idx.len() && self.idx[k] == self.idx[k - 1] + 1 {
                k += 1;
            }
            (start < self.idx.len()).then(|| (self.idx[start] as usize, &self.g[start..k]))
        })
    }

    /// Weight of node `i` (0 when untouched).
    pub fn at(&self, i: usize) -> f64 {
        self.idx.iter().position(|v| *v as usize == i).map_or(0.0, |n| self.g[n])
    }
}

/// Weights of the nodes within `rc` of `x` on a periodic axis (all images).
fn periodic_axis(c: &[f64], w: &[f64], l: f64, x: f64, sigma: f64, rc: f64) -> AxisWeights {
    let c0 = c[0];
    let xi = (x - c0).rem_euclid(l);
    let mut acc: Vec<(u32, f64)> = Vec::new();
    let m_max = (rc / l).ceil() as i64 + 1;
    for m in -m_max..=m_max {
        // nodes with |c_i − c0 + m l − ξ| ≤ rc
        let (lo, hi) = (xi - rc - m as f64 * l, xi + rc - m as f64 * l);
        let a = c.partition_point(|v| v - c0 < lo);
        let b = c.partition_point(|v| v - c0 <= hi);
        for (i, ci) in c.iter().enumerate().take(b).skip(a) {
            let d = ci - c0 + m as f64 * l - xi;
            acc.push((i as u32, (-0.5 * d * d / (sigma * sigma)).exp()));
        }
    }
    acc.sort_by_key(|e| e.0);
    let mut out = AxisWeights::default();
    for (i, g) in acc {
        if out.idx.last() == Some(&i) {
            *out.g.last_mut().unwrap() += g;
        } else {
            out.idx.push(i);
            out.g.push(g);
        }
    }
    out.normalise(w)
}

/// Weights on the wall-bounded axis with the two mirror images.
fn wall_axis(c: &[f64], w: &[f64], z: f64, sigma: f64, rc: f64) -> AxisWeights {
    let (z0, z1) = (c[0], c[c.len() - 1]);
    let a = c.partition_point(|v| *v < z - rc);
    let b = c.partition_point(|v| *v <= z + rc);
    let mut out = AxisWeights::default();
    for (i, ci) in c.iter().enumerate().take(b).skip(a) {
        let mut g = 0.0;
        for s in [z, 2.0 * z0 - z, 2.0 * z1 - z] {
            let d = ci - s;
            if d.abs() <= rc {
                g += (-0.5 * d * d / (sigma * sigma)).exp();
            }
        }
        out.idx.push(i as u32);
        out.g.push(g);
    }
    out.normalise(w)
}

/// `line[i0 + n] += f g[n]` for each run `(i0, g)` of x weights (contiguous, so the loop
/// vectorises).
#[inline(always)]
fn add_runs(line: &mut [f64], runs: &[(usize, &[f64])], f: f64) {
    for &(i0, g) in runs {
        for (d, gx) in line[i0..i0 + g.len()].iter_mut().zip(g) {
            *d += gx * f;
        }
    }
}

/// The three normalised axis weights of one particle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stencil {
    pub x: AxisWeights,
    pub y: AxisWeights,
    pub z: AxisWeights,
}

/// Deposition on one grid with one kernel.
#[derive(Debug, Clone)]
pub struct Depositor {
    pub kernel: Kernel,
    /// Effective cut-off per axis: at least the largest node spacing, so that a narrow
    /// kernel still touches the nodes around the particle.
    rc: [f64; 3],
}

fn max_spacing(c: &[f64], l: Option<f64>) -> f64 {
    let mut h = c.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    if let Some(l) = l {
        h = h.max(c[0] + l - c[c.len() - 1]);
    }
    h
}

impl Depositor {
    pub fn new(g: &CouplingGrid, kernel: Kernel) -> Self {
        let h = [max_spacing(&g.x, Some(g.lx)), max_spacing(&g.y, Some(g.ly)), max_spacing(&g.z, None)];
        Self { kernel, rc: [0, 1, 2].map(|a| kernel.rc[a].max(h[a])) }
    }

    pub fn stencil(&self, g: &CouplingGrid, p: [f64; 3]) -> Stencil {
        let (s, r) = (self.kernel.sigma, self.rc);
        Stencil {
            x: periodic_axis(&g.x, &g.wx, g.lx, p[0], s[0], r[0]),
            y: periodic_axis(&g.y, &g.wy, g.ly, p[1], s[1], r[1]),
            z: wall_axis(&g.z, &g.wz, p[2].clamp(g.z[0], g.z[g.nz() - 1]), s[2], r[2]),
        }
    }

    /// Deposits `ncomp` values per particle (`vals[p·ncomp + c]`) onto the 3-D nodes:
    /// `out[c·n_nodes + node] = Σ_p G_p(node) vals[p, c]`, G normalised as above.
    pub fn deposit(&self, g: &CouplingGrid, st: &[Stencil], vals: &[f64], ncomp: usize, out: &mut [f64]) {
        let (nx, ny, nz) = (g.nx(), g.ny(), g.nz());
        let (plane, n) = (nx * ny, g.n_nodes());
        assert_eq!(out.len(), ncomp * n, "output sized for {ncomp} components");
        // particles per z-plane, with their z weight there
        let mut count = vec![0usize; nz + 1];
        for s in st {
            for k in &s.z.idx {
                count[*k as usize + 1] += 1;
            }
        }
        for k in 0..nz {
            count[k + 1] += count[k];
        }
        let mut fill = count.clone();
        let mut entries = vec![(0u32, 0.0f64); count[nz]];
        for (p, s) in st.iter().enumerate() {
            for (k, gz) in s.z.idx.iter().zip(&s.z.g) {
                entries[fill[*k as usize]] = (p as u32, *gz);
                fill[*k as usize] += 1;
            }
        }
        let planes: Vec<Vec<f64>> = (0..nz)
            .into_par_iter()
            .map(|k| {
                let mut buf = vec![0.0; ncomp * plane];
                let mut runs = Vec::new();
                for &(p, gz) in &entries[count[k]..count[k + 1]] {
                    let s = &st[p as usize];
                    let v = &vals[p as usize * ncomp..(p as usize + 1) * ncomp];
                    runs.clear();
                    runs.extend(s.x.runs());
                    for (j, gy) in s.y.idx.iter().zip(&s.y.g) {
                        let row = nx * *j as usize;
                        for (c, vc) in v.iter().enumerate() {
                            add_runs(&mut buf[c * plane + row..c * plane + row + nx], &runs, gy * gz * vc);
                        }
                    }
                }
                buf
            })
            .collect();
        for (k, buf) in planes.iter().enumerate() {
            for c in 0..ncomp {
                out[c * n + k * plane..c * n + (k + 1) * plane].copy_from_slice(&buf[c * plane..(c + 1) * plane]);
            }
        }
    }

    /// 2-D deposition on the x–y nodes, the z-integral of the 3-D one (eq. 45):
    /// `out[c·nx·ny + i + nx j] = Σ_p g_x g_y vals[p, c]`.
    pub fn deposit_xy(&self, g: &CouplingGrid, st: &[Stencil], vals: &[f64], ncomp: usize) -> Vec<f64> {
        let (nx, plane) = (g.nx(), g.nx() * g.ny());
        let mut out = vec![0.0; ncomp * plane];
        let mut runs = Vec::new();
        for (p, s) in st.iter().enumerate() {
            let v = &vals[p * ncomp..(p + 1) * ncomp];
            runs.clear();
            runs.extend(s.x.runs());
            for (j, gy) in s.y.idx.iter().zip(&s.y.g) {
                let row = nx * *j as usize;
                for (c, vc) in v.iter().enumerate() {
                    add_runs(&mut out[c * plane + row..c * plane + row + nx], &runs, gy * vc);
                }
            }
        }
        out
    }
}

/// The two-step form (docs/physics.md, "Cost"): a compact kernel (trilinear hat onto the 8 nodes
/// around the particle, normalised like the Gaussian), then the Gaussian applied on the grid
/// as three 1-D passes. The 1-D filter of a node b is the normalised Gaussian stencil of a
/// point at b times w_b, so each pass keeps Σ f w exactly: conservative like the direct form,
/// with the kernel widened by the hat (variance + h²/6 per axis). O(kernel width) per node and
/// pass instead of O(kernel volume) per particle.
#[derive(Debug, Clone)]
pub struct TwoStep {
    /// Per axis and target node a: the (b, K_ab) it gathers from.
    rows: [Vec<Vec<(u32, f64)>>; 3],
}

fn gather_rows(n: usize, w: &[f64], stencil_at: impl Fn(usize) -> AxisWeights) -> Vec<Vec<(u32, f64)>> {
    let mut rows = vec![Vec::new(); n];
    for (b, wb) in w.iter().enumerate().take(n) {
        let s = stencil_at(b);
        for (a, g) in s.idx.iter().zip(&s.g) {
            rows[*a as usize].push((b as u32, g * wb));
        }
    }
    rows
}

impl TwoStep {
    pub fn new(g: &CouplingGrid, dep: &Depositor) -> Self {
        let (s, r) = (dep.kernel.sigma, dep.rc);
        let rows = [
            gather_rows(g.nx(), &g.wx, |b| periodic_axis(&g.x, &g.wx, g.lx, g.x[b], s[0], r[0])),
            gather_rows(g.ny(), &g.wy, |b| periodic_axis(&g.y, &g.wy, g.ly, g.y[b], s[1], r[1])),
            gather_rows(g.nz(), &g.wz, |b| wall_axis(&g.z, &g.wz, g.z[b], s[2], r[2])),
        ];
        Self { rows }
    }

    /// The compact (hat) stencil of a particle at `p`.
    pub fn hat_stencil(g: &CouplingGrid, p: [f64; 3]) -> Stencil {
        let c = crate::coupling::locate(g, p);
        let axis = |idx: [usize; 2], f: f64, w: &[f64]| {
            AxisWeights { idx: vec![idx[0] as u32, idx[1] as u32], g: vec![1.0 - f, f] }.normalise(w)
        };
        Stencil { x: axis(c.i, c.f[0], &g.wx), y: axis(c.j, c.f[1], &g.wy), z: axis(c.k, c.f[2], &g.wz) }
    }

    /// Deposits like [`Depositor::deposit`] (same layout of `vals` and `out`).
    pub fn deposit(
        &self,
        g: &CouplingGrid,
        dep: &Depositor,
        positions: &[[f64; 3]],
        vals: &[f64],
        ncomp: usize,
        out: &mut [f64],
    ) {
        let st: Vec<Stencil> = positions.par_iter().map(|p| Self::hat_stencil(g, *p)).collect();
        let n = g.n_nodes();
        let mut tmp = vec![0.0; ncomp * n];
        dep.deposit(g, &st, vals, ncomp, &mut tmp);
        let (nx, ny) = (g.nx(), g.ny());
        let plane = nx * ny;
        for c in 0..ncomp {
            let (a, b) = (&mut tmp[c * n..(c + 1) * n], &mut out[c * n..(c + 1) * n]);
            // x: lines of nx
            b.par_chunks_mut(nx).zip(a.par_chunks(nx)).for_each(|(o, i)| {
                for (t, row) in o.iter_mut().zip(&self.rows[0]) {
                    *t = row.iter().map(|(s, k)| k * i[*s as usize]).sum();
                }
            });
            // y: within each plane, lines of nx at stride nx
            a.par_chunks_mut(plane).zip(b.par_chunks(plane)).for_each(|(o, i)| {
                for (t, row) in self.rows[1].iter().enumerate() {
                    let line = &mut o[t * nx..(t + 1) * nx];
                    line.fill(0.0);
                    for (s, k) in row {
                        for (x, v) in line.iter_mut().zip(&i[*s as usize * nx..(*s as usize + 1) * nx]) {
                            *x += k * v;
                        }
                    }
                }
            });
            // z: whole planes
            b.par_chunks_mut(plane).enumerate().for_each(|(t, o)| {
                o.fill(0.0);
                for (s, k) in &self.rows[2][t] {
                    for (x, v) in o.iter_mut().zip(&a[*s as usize * plane..(*s as usize + 1) * plane]) {
                        *x += k * v;
                    }
                }
            });
        }
    }
}
