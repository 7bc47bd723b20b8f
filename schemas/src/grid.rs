//! The coupling grid (docs/design.md, "Processes and the coupling grid"): the unique GLL nodes of
//! the fluid mesh as a rectilinear grid, periodic in x and y, bounded by walls in z.
//!
//! Node `(i, j, k)` has flat index `i + nx (j + ny k)` (x fastest). Its quadrature weight is
//! `wx[i] wy[j] wz[k]`, so that `Σ f w ≈ ∫ f dV` over the box.

use crate::ParamError;

#[derive(Debug, Clone, PartialEq)]
pub struct CouplingGrid {
    /// x coordinates in `[0, lx)`, increasing; periodic (node `nx` is node 0 shifted by `lx`).
    pub x: Vec<f64>,
    /// y coordinates in `[0, ly)`, increasing; periodic.
    pub y: Vec<f64>,
    /// z coordinates from the bottom wall `z[0]` to the top wall `z[nz-1]`, increasing.
    pub z: Vec<f64>,
    pub wx: Vec<f64>,
    pub wy: Vec<f64>,
    pub wz: Vec<f64>,
    /// Periodic lengths.
    pub lx: f64,
    pub ly: f64,
}

impl CouplingGrid {
    /// Checks the invariants every consumer relies on.
    pub fn new(
        x: Vec<f64>,
        y: Vec<f64>,
        z: Vec<f64>,
        (wx, wy, wz): (Vec<f64>, Vec<f64>, Vec<f64>),
        lx: f64,
        ly: f64,
    ) -> Result<Self, ParamError> {
        fn increasing(key: &str, c: &[f64], w: &[f64], min_len: usize) -> Result<(), ParamError> {
            if c.len() < min_len || w.len() != c.len() {
                return Err(ParamError::new(key, c.len(), format!(">= {min_len} nodes with one weight each")));
            }
            if let Some(i) = (1..c.len()).find(|&i| !c[i].is_finite() || c[i] <= c[i - 1]) {
                return Err(ParamError::new(format!("{key}[{i}]"), c[i], "finite and strictly increasing"));
            }
            if let Some(i) = w.iter().position(|w| !(w.is_finite() && *w > 0.0)) {
                return Err(ParamError::new(format!("w{key}[{i}]"), w[i], "a finite weight > 0"));
            }
            Ok(())
        }
        increasing("x", &x, &wx, 2)?;
        increasing("y", &y, &wy, 2)?;
        increasing("z", &z, &wz, 2)?;
        if !lx.is_finite() || lx <= x[x.len() - 1] - x[0] {
            return Err(ParamError::new("lx", lx, format!("> x extent {}", x[x.len() - 1] - x[0])));
        }
        if !ly.is_finite() || ly <= y[y.len() - 1] - y[0] {
            return Err(ParamError::new("ly", ly, format!("> y extent {}", y[y.len() - 1] - y[0])));
        }
        Ok(Self { x, y, z, wx, wy, wz, lx, ly })
    }

    /// A uniform grid with trapezoidal weights (periodic in x, y): for tests and for the
    /// prescribed-flow backend.
    pub fn uniform(n: [usize; 3], lx: f64, ly: f64, z0: f64, z1: f64) -> Result<Self, ParamError> {
        let [nx, ny, nz] = n;
        if nx < 2 || ny < 2 || nz < 2 {
            return Err(ParamError::new("grid.n", format!("{n:?}"), "each >= 2"));
        }
        let (hx, hy, hz) = (lx / nx as f64, ly / ny as f64, (z1 - z0) / (nz - 1) as f64);
        let x = (0..nx).map(|i| i as f64 * hx).collect();
        let y = (0..ny).map(|j| j as f64 * hy).collect();
        let z: Vec<f64> = (0..nz).map(|k| z0 + k as f64 * hz).collect();
        let mut wz = vec![hz; nz];
        wz[0] = 0.5 * hz;
        wz[nz - 1] = 0.5 * hz;
        Self::new(x, y, z, (vec![hx; nx], vec![hy; ny], wz), lx, ly)
    }

    pub fn nx(&self) -> usize {
        self.x.len()
    }
    pub fn ny(&self) -> usize {
        self.y.len()
    }
    pub fn nz(&self) -> usize {
        self.z.len()
    }
    pub fn n_nodes(&self) -> usize {
        self.nx() * self.ny() * self.nz()
    }
    /// Flat index of node `(i, j, k)`.
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.nx() * (j + self.ny() * k)
    }
    /// Quadrature weight of node `(i, j, k)`.
    #[inline]
    pub fn weight(&self, i: usize, j: usize, k: usize) -> f64 {
        self.wx[i] * self.wy[j] * self.wz[k]
    }
    /// Box volume `lx ly (z_top − z_bottom)`.
    pub fn volume(&self) -> f64 {
        self.lx * self.ly * (self.z[self.nz() - 1] - self.z[0])
    }

    /// Per x–y column (index `i + nx j`), the highest z at which `field` (a node field) falls
    /// through `level` going up, linear in z between nodes: the bed surface z_b of a
    /// volume fraction at φ = 0.1 (docs/physics.md, "Bed statistics"). `z[0]` where the column
    /// never reaches `level`, the top where it is still at or above it there.
    pub fn level_crossing(&self, field: &[f64], level: f64) -> Vec<f64> {
        let (plane, nz) = (self.nx() * self.ny(), self.nz());
        (0..plane)
            .map(|c| {
                let at = |k: usize| field[c + plane * k];
                if at(nz - 1) >= level {
                    return self.z[nz - 1];
                }
                (0..nz - 1).rev().find(|&k| at(k) >= level && at(k + 1) < level).map_or(self.z[0], |k| {
                    let (lo, hi) = (at(k), at(k + 1));
                    self.z[k] + (lo - level) / (lo - hi) * (self.z[k + 1] - self.z[k])
                })
            })
            .collect()
    }

    /// Flattened form for the wire: `[nx, ny, nz, lx, ly, x.., y.., z.., wx.., wy.., wz..]`.
    pub fn to_wire(&self) -> Vec<f64> {
        let mut v = vec![self.nx() as f64, self.ny() as f64, self.nz() as f64, self.lx, self.ly];
        for a in [&self.x, &self.y, &self.z, &self.wx, &self.wy, &self.wz] {
            v.extend_from_slice(a);
        }
        v
    }

    /// Inverse of [`to_wire`](Self::to_wire); validates.
    pub fn from_wire(v: &[f64]) -> Result<Self, ParamError> {
        if v.len() < 5 {
            return Err(ParamError::new("fluid/grid.len", v.len(), ">= 5"));
        }
        let (nx, ny, nz) = (v[0] as usize, v[1] as usize, v[2] as usize);
        let need = 5 + 2 * (nx + ny + nz);
        if v.len() != need {
            return Err(ParamError::new("fluid/grid.len", v.len(), format!("exactly {need}")));
        }
        let mut at = 5;
        let mut take = |n: usize| {
            let s = v[at..at + n].to_vec();
            at += n;
            s
        };
        let (x, y, z) = (take(nx), take(ny), take(nz));
        let (wx, wy, wz) = (take(nx), take(ny), take(nz));
        Self::new(x, y, z, (wx, wy, wz), v[3], v[4])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_weights_integrate_the_box_volume() {
        let g = CouplingGrid::uniform([8, 6, 5], 2.0, 1.5, 0.0, 1.0).unwrap();
        let mut s = 0.0;
        for k in 0..g.nz() {
            for j in 0..g.ny() {
                for i in 0..g.nx() {
                    s += g.weight(i, j, k);
                }
            }
        }
        assert!((s - g.volume()).abs() < 1e-14);
        assert_eq!(g.index(1, 2, 3), 1 + 8 * (2 + 6 * 3));
    }

    #[test]
    fn level_crossing_finds_the_highest_fall_through() {
        let g = CouplingGrid::uniform([2, 2, 5], 1.0, 1.0, 0.0, 1.0).unwrap();
        // Column a: 0.6, 0.6, 0.3, 0.0, 0.0 → crosses 0.1 between z = 0.5 and 0.75, at 2/3.
        // Column b: a second, higher layer 0.6, 0.0, 0.0, 0.2, 0.0 → the crossing above 0.2.
        let (a, b) = ([0.6, 0.6, 0.3, 0.0, 0.0], [0.6, 0.0, 0.0, 0.2, 0.0]);
        let f: Vec<f64> = (0..5).flat_map(|k| [a[k], b[k], a[k], b[k]]).collect();
        let zb = g.level_crossing(&f, 0.1);
        assert!((zb[0] - (0.5 + 0.25 * 2.0 / 3.0)).abs() < 1e-15, "{zb:?}");
        assert!((zb[1] - (0.75 + 0.25 * 0.5)).abs() < 1e-15, "{zb:?}");
        assert_eq!(zb[2..], zb[..2]);
        assert_eq!(g.level_crossing(&[0.0; 20], 0.1), vec![0.0; 4]);
        assert_eq!(g.level_crossing(&[0.5; 20], 0.1), vec![1.0; 4]);
    }

    #[test]
    fn wire_round_trip_and_rejects_bad_lengths() {
        let g = CouplingGrid::uniform([4, 3, 3], 1.0, 1.0, 0.0, 1.0).unwrap();
        assert_eq!(CouplingGrid::from_wire(&g.to_wire()).unwrap(), g);
        let mut w = g.to_wire();
        w.pop();
        assert_eq!(CouplingGrid::from_wire(&w).unwrap_err().key, "fluid/grid.len");
    }
}
