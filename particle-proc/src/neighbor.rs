//! Contact detection: a cell list (periodic in x, y; walls in z) builds a full Verlet list
//! with a skin; the list is rebuilt when a particle has moved more than half the skin since
//! the last build. Every particle gathers its own neighbours in a fixed order (cells in a
//! fixed order, particles by index inside a cell), so the list does not depend on the
//! thread count.

use crate::params::Domain;
use crate::particles::Particles;
use crate::vec3::V3;
use rayon::prelude::*;

/// Minimum-image difference `b − a` in a periodic x–y box.
#[inline(always)]
pub fn min_image(a: V3, b: V3, lx: f64, ly: f64) -> V3 {
    let mut dx = b[0] - a[0];
    let mut dy = b[1] - a[1];
    if dx > 0.5 * lx {
        dx -= lx;
    } else if dx < -0.5 * lx {
        dx += lx;
    }
    if dy > 0.5 * ly {
        dy -= ly;
    } else if dy < -0.5 * ly {
        dy += ly;
    }
    [dx, dy, b[2] - a[2]]
}

/// A full neighbour list in CSR form: the neighbours of `i` are `list[start[i]..start[i+1]]`.
#[derive(Debug, Clone, Default)]
pub struct NeighborList {
    pub start: Vec<u32>,
    pub list: Vec<u32>,
    /// Positions at the last build.
    x_ref: Vec<V3>,
    skin: f64,
    pub builds: u64,
}

impl NeighborList {
    pub fn new(skin: f64) -> Self {
        Self { skin, ..Default::default() }
    }

    pub fn neighbors(&self, i: usize) -> &[u32] {
        &self.list[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// Largest displacement since the last build exceeds half the skin (or never built).
    pub fn needs_rebuild(&self, p: &Particles, dom: &Domain) -> bool {
        if self.x_ref.len() != p.len() {
            return true;
        }
        let lim2 = 0.25 * self.skin * self.skin;
        p.x.par_iter().zip(self.x_ref.par_iter()).with_min_len(4096).any(|(a, b)| {
            let d = min_image(*b, *a, dom.lx, dom.ly);
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > lim2
        })
    }

    /// Rebuild: pairs with centre distance < (d_i + d_j)/2 + skin; fixed–fixed pairs and rows of
    /// fixed particles are left out (fixed particles take no force).
    pub fn build(&mut self, p: &Particles, dom: &Domain) {
        let n = p.len();
        let d_max = p.d.iter().cloned().fold(0.0, f64::max);
        let cell = d_max + self.skin;
        let ncx = ((dom.lx / cell).floor() as usize).max(1);
        let ncy = ((dom.ly / cell).floor() as usize).max(1);
        let ncz = (((dom.z1 - dom.z0) / cell).floor() as usize).max(1);
        let (hx, hy, hz) = (dom.lx / ncx as f64, dom.ly / ncy as f64, (dom.z1 - dom.z0) / ncz as f64);
        let cell_of = |x: V3| -> (usize, usize, usize) {
            let cx = ((x[0] / hx).floor() as isize).rem_euclid(ncx as isize) as usize;
            let cy = ((x[1] / hy).floor() as isize).rem_euclid(ncy as isize) as usize;
            let cz = (((x[2] - dom.z0) / hz).floor().max(0.0) as usize).min(ncz - 1);
            (cx, cy, cz)
        };
        let ncell = ncx * ncy * ncz;
        let idx = |c: (usize, usize, usize)| c.0 + ncx * (c.1 + ncy * c.2);
        // Counting sort of particles into cells (stable: index order inside a cell).
        let cells: Vec<u32> = p.x.par_iter().map(|x| idx(cell_of(*x)) as u32).collect();
        let mut cstart = vec![0u32; ncell + 1];
        for c in &cells {
            cstart[*c as usize + 1] += 1;
        }
        for c in 0..ncell {
            cstart[c + 1] += cstart[c];
        }
        let mut fill = cstart.clone();
        let mut members = vec![0u32; n];
        for (i, c) in cells.iter().enumerate() {
            members[fill[*c as usize] as usize] = i as u32;
            fill[*c as usize] += 1;
        }
        // Neighbour cell offsets, unique modulo the cell counts (small boxes have < 3 cells).
        let offsets = |nc: usize, c: usize, periodic: bool| -> Vec<usize> {
            let mut v: Vec<usize> = Vec::with_capacity(3);
            for o in -1isize..=1 {
                let k = c as isize + o;
                let k = if periodic {
                    k.rem_euclid(nc as isize) as usize
                } else if k < 0 || k >= nc as isize {
                    continue;
                } else {
                    k as usize
                };
                if !v.contains(&k) {
                    v.push(k);
                }
            }
            v
        };
        let skin = self.skin;
        let rows: Vec<Vec<u32>> = (0..n)
            .into_par_iter()
            .with_min_len(512)
            .map(|i| {
                if p.fixed[i] {
                    return Vec::new();
                }
                let xi = p.x[i];
                let (cx, cy, cz) = cell_of(xi);
                let mut row = Vec::with_capacity(16);
                for kz in offsets(ncz, cz, false) {
                    for ky in offsets(ncy, cy, true) {
                        for kx in offsets(ncx, cx, true) {
                            let c = idx((kx, ky, kz));
                            for &j in &members[cstart[c] as usize..cstart[c + 1] as usize] {
                                let ju = j as usize;
                                if ju == i {
                                    continue;
                                }
                                let r = min_image(xi, p.x[ju], dom.lx, dom.ly);
                                let cut = 0.5 * (p.d[i] + p.d[ju]) + skin;
                                if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] < cut * cut {
                                    row.push(j);
                                }
                            }
                        }
                    }
                }
                // index order: the gather's summation order does not depend on the cells
                row.sort_unstable();
                row
            })
            .collect();
        self.start.clear();
        self.start.reserve(n + 1);
        self.start.push(0);
        self.list.clear();
        for r in &rows {
            self.list.extend_from_slice(r);
            self.start.push(self.list.len() as u32);
        }
        self.x_ref.clone_from(&p.x);
        self.builds += 1;
    }
}
