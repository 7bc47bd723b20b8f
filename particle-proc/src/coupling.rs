//! The fluid side as the particles see it: trilinear interpolation on the coupling grid
//! (the paper's 8-point rule, section 2.1.1), periodic in x and y, and the bed surface
//! z_b(x, y) where φ = 0.1 (docs/physics.md, "δ").

use schemas::{CouplingGrid, Field, FieldsRef};

/// The cell holding a point and its trilinear weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    pub i: [usize; 2],
    pub j: [usize; 2],
    pub k: [usize; 2],
    pub f: [f64; 3],
}

/// Index `i` with `c[i] − c[0] ≤ ξ < c[i+1] − c[0]` on a periodic axis of length `l`, and the
/// linear weight of the upper node.
#[inline]
fn periodic_axis(c: &[f64], l: f64, x: f64) -> ([usize; 2], f64) {
    let n = c.len();
    let xi = (x - c[0]).rem_euclid(l);
    let i = c.partition_point(|v| v - c[0] <= xi).saturating_sub(1).min(n - 1);
    let (lo, hi) = (c[i] - c[0], if i + 1 == n { l } else { c[i + 1] - c[0] });
    ([i, (i + 1) % n], ((xi - lo) / (hi - lo)).clamp(0.0, 1.0))
}

/// Same on the wall-bounded z axis (points outside are clamped to the walls).
#[inline]
fn wall_axis(c: &[f64], z: f64) -> ([usize; 2], f64) {
    let n = c.len();
    let z = z.clamp(c[0], c[n - 1]);
    let k = c.partition_point(|v| *v <= z).saturating_sub(1).min(n - 2);
    ([k, k + 1], ((z - c[k]) / (c[k + 1] - c[k])).clamp(0.0, 1.0))
}

/// Locates `x` on the grid.
#[inline]
pub fn locate(g: &CouplingGrid, x: [f64; 3]) -> Cell {
    let (i, fx) = periodic_axis(&g.x, g.lx, x[0]);
    let (j, fy) = periodic_axis(&g.y, g.ly, x[1]);
    let (k, fz) = wall_axis(&g.z, x[2]);
    Cell { i, j, k, f: [fx, fy, fz] }
}

/// Trilinear interpolation of one component (`n_nodes` values in grid order).
#[inline]
pub fn interpolate(g: &CouplingGrid, c: &Cell, v: &[f64]) -> f64 {
    let (nx, ny) = (g.nx(), g.ny());
    let mut s = 0.0;
    for (a, &k) in c.k.iter().enumerate() {
        let wz = if a == 0 { 1.0 - c.f[2] } else { c.f[2] };
        for (b, &j) in c.j.iter().enumerate() {
            let wy = if b == 0 { 1.0 - c.f[1] } else { c.f[1] };
            let row = nx * (j + ny * k);
            let (v0, v1) = (v[c.i[0] + row], v[c.i[1] + row]);
            s += wz * wy * ((1.0 - c.f[0]) * v0 + c.f[0] * v1);
        }
    }
    s
}

/// A 3-vector field interpolated at `c`, or zero when the payload does not carry it.
#[inline]
pub fn interpolate_vec(g: &CouplingGrid, c: &Cell, f: &FieldsRef<'_>, field: Field) -> [f64; 3] {
    match f.field(field) {
        Some(data) => {
            let n = f.n_nodes;
            [0, 1, 2].map(|k| interpolate(g, c, &data[k * n..(k + 1) * n]))
        }
        None => [0.0; 3],
    }
}

/// Bed elevation z_b on the x–y nodes: the highest upward crossing of φ = `level` in each
/// column (linear in z between nodes); the bottom wall where φ never reaches the level.
#[derive(Debug, Clone, PartialEq)]
pub struct BedSurface {
    pub zb: Vec<f64>,
}

impl BedSurface {
    pub const LEVEL: f64 = 0.1;

    pub fn flat(g: &CouplingGrid) -> Self {
        Self { zb: vec![g.z[0]; g.nx() * g.ny()] }
    }

    pub fn from_phi(g: &CouplingGrid, phi: &[f64], level: f64) -> Self {
        Self { zb: g.level_crossing(phi, level) }
    }

    /// z_b at (x, y), bilinear on the x–y nodes.
    pub fn at(&self, g: &CouplingGrid, x: f64, y: f64) -> f64 {
        let (i, fx) = periodic_axis(&g.x, g.lx, x);
        let (j, fy) = periodic_axis(&g.y, g.ly, y);
        let nx = g.nx();
        let v = |a: usize, b: usize| self.zb[a + nx * b];
        (1.0 - fy) * ((1.0 - fx) * v(i[0], j[0]) + fx * v(i[1], j[0]))
            + fy * ((1.0 - fx) * v(i[0], j[1]) + fx * v(i[1], j[1]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stretched() -> CouplingGrid {
        let x = vec![0.0, 0.3, 0.5, 1.1, 1.6];
        let y = vec![0.1, 0.4, 0.9];
        let z = vec![0.0, 0.05, 0.2, 0.6, 1.0];
        let w = |c: &Vec<f64>| vec![1.0; c.len()];
        CouplingGrid::new(x.clone(), y.clone(), z.clone(), (w(&x), w(&y), w(&z)), 2.0, 1.2).unwrap()
    }

    #[test]
    fn trilinear_is_exact_for_fields_linear_in_each_direction() {
        let g = stretched();
        // f = (1 + 2x)(3 − y)(0.5 + z) + xyz: linear in each direction separately.
        let f = |x: f64, y: f64, z: f64| (1.0 + 2.0 * x) * (3.0 - y) * (0.5 + z) + x * y * z;
        let mut v = vec![0.0; g.n_nodes()];
        for k in 0..g.nz() {
            for j in 0..g.ny() {
                for i in 0..g.nx() {
                    v[g.index(i, j, k)] = f(g.x[i], g.y[j], g.z[k]);
                }
            }
        }
        for p in [[0.2, 0.2, 0.01], [1.3, 0.7, 0.9], [0.5, 0.4, 0.2], [1.59, 0.85, 0.999]] {
            let c = locate(&g, p);
            let e = (interpolate(&g, &c, &v) - f(p[0], p[1], p[2])).abs();
            assert!(e < 1e-13, "{p:?}: {e}");
        }
        // Across the periodic face the cell joins the last node to the first one shifted by l.
        let c = locate(&g, [1.8 + 2.0 * 3.0, 0.2, 0.3]);
        assert_eq!((c.i, (c.f[0] - 0.5).abs() < 1e-12), ([4, 0], true));
        let c = locate(&g, [0.05, 1.25, 0.3]);
        assert_eq!(c.j, [2, 0]);
        assert!((c.f[1] - (1.25 - 0.1 - 0.8) / 0.4).abs() < 1e-12);
    }

    #[test]
    fn bed_surface_finds_the_highest_crossing() {
        let g = CouplingGrid::uniform([4, 4, 11], 1.0, 1.0, 0.0, 1.0).unwrap();
        let mut phi = vec![0.0; g.n_nodes()];
        for k in 0..g.nz() {
            for c in 0..16 {
                // φ = 0.6 below z = 0.3, linear to 0 at z = 0.5, and a lower dip (ignored).
                let z = g.z[k];
                phi[c + 16 * k] = if z <= 0.3 {
                    if (z - 0.1).abs() < 1e-9 { 0.05 } else { 0.6 }
                } else {
                    (0.6 * (0.5 - z) / 0.2).max(0.0)
                };
            }
        }
        let b = BedSurface::from_phi(&g, &phi, 0.1);
        // φ = 0.1 at z = 0.5 − 0.2/6 on the line 0.6 → 0 between 0.3 and 0.5 (nodes at 0.4, 0.5).
        let expect = 0.4 + (0.3 - 0.1) / 0.3 * 0.1;
        assert!((b.at(&g, 0.37, 0.91) - expect).abs() < 1e-12, "{}", b.at(&g, 0.37, 0.91));
    }
}
