//! The cell grid of a list build and its scan: particles binned into cells at least one
//! cut-off wide, numbered with the slab axis slowest and the other periodic axis fastest, so
//! that a slab's particles are contiguous in cell order and the three cells −1, 0, +1 along the
//! fastest axis are one run of members (two where the axis wraps).

use super::min_image;
use crate::params::Bounds;
use crate::particles::Particles;
use crate::vec3::{V3, sub};
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// The cells −1, 0, +1 around each of `nc` cells along one axis (wrapped when `periodic`,
/// clipped otherwise) as at most two runs of consecutive cells, each once (small grids have
/// < 3 cells): entry `c` holds the runs as (first, last) and their count.
fn runs(nc: usize, periodic: bool) -> Vec<([(usize, usize); 2], usize)> {
    (0..nc)
        .map(|c| {
            let mut cells: Vec<usize> = (-1isize..=1)
                .filter_map(|o| {
                    let k = c as isize + o;
                    if periodic {
                        Some(k.rem_euclid(nc as isize) as usize)
                    } else {
                        (0..nc as isize).contains(&k).then_some(k as usize)
                    }
                })
                .collect();
            cells.sort_unstable();
            cells.dedup();
            let mut r = [(0, 0); 2];
            let mut m = 0;
            for k in cells {
                if m > 0 && r[m - 1].1 + 1 == k {
                    r[m - 1].1 = k;
                } else {
                    r[m] = (k, k);
                    m += 1;
                }
            }
            (r, m)
        })
        .collect()
}

/// The member ranges (in cell order) a particle of one cell scans: the first `own` in its own
/// slab layer (3 z-layers × 2 runs at most in each of two layers); `wrap`: a partner may be in
/// another periodic image.
#[derive(Debug, Clone, Copy, Default)]
struct Stencil {
    ranges: [(u32, u32); 12],
    n: usize,
    own: usize,
    wrap: bool,
}

/// The rows of one slab ([`Cells::slab_rows`]): partner counts and partners in the list's
/// order, and as scanned, in cell order (each row's start, and the end); buffers kept between
/// builds.
#[derive(Debug, Clone, Default)]
pub(super) struct SlabRows {
    pub(super) lens: Vec<u32>,
    pub(super) list: Vec<u32>,
    cell_list: Vec<u32>,
    cell_start: Vec<u32>,
}

/// Particles binned into cells (module doc), with what the scan reads in cell order; the
/// buffers are kept from build to build.
#[derive(Debug, Clone, Default)]
pub(super) struct Cells {
    nc: [usize; 3],
    /// The slab axis (0 or 1, the slowest) and the other periodic axis (the fastest).
    a: usize,
    b: usize,
    /// Where each cell's members start in cell order, and the end.
    start: Vec<u32>,
    /// Particle indices in cell order (stable: ascending within a cell).
    members: Vec<u32>,
    /// Each particle's position in cell order.
    pos: Vec<u32>,
    /// Particle indices by slab, ascending within a slab: the list's order.
    pub(super) by_slab: Vec<u32>,
    /// Position and reach radius (d/2 + skin/2) in cell order.
    packed: Vec<[f64; 4]>,
    /// Fixed flags in cell order (empty when no particle is fixed).
    fixed: Vec<bool>,
    /// The binning's cell of each particle, and the sort's fill pointers.
    keys: Vec<u32>,
    fill: Vec<u32>,
    /// The runs of cells around each cell along the fastest axis and along z ([`runs`]).
    runs_b: Vec<([(usize, usize); 2], usize)>,
    runs_z: Vec<([(usize, usize); 2], usize)>,
}

impl Cells {
    /// Bins the particles `p` at `x` into cells of at least `cut` (slabs along the periodic
    /// axis with more cells, their count by `slab_count`), in the buffers of the last binning.
    pub(super) fn bin(&mut self, x: &[V3], p: &Particles, dom: &Bounds, cut: f64, skin: f64) {
        let ls = [dom.lx, dom.ly, dom.z1 - dom.z0];
        let mut nc = ls.map(|l| ((l / cut).floor() as usize).max(1));
        let a = if nc[1] >= nc[0] { 1 } else { 0 };
        let b = 1 - a;
        nc[a] = super::slab_count(nc[a]);
        (self.nc, self.a, self.b) = (nc, a, b);
        (self.runs_b, self.runs_z) = (runs(nc[b], true), runs(nc[2], false));
        let inv_h = [0, 1, 2].map(|k| nc[k] as f64 / ls[k]);
        let cell_of = |x: &V3| -> u32 {
            // x, y in [0, l) (`NeighborList::build`): the cell by the product, clamped, as
            // x·nc/l rounds up to nc just below l (a particle there belongs to the last cell;
            // wrapped to the first, a stencil without periodic images would miss its pairs)
            let c = [0, 1].map(|k| ((x[k] * inv_h[k]).floor().max(0.0) as usize).min(nc[k] - 1));
            let cz = (((x[2] - dom.z0) * inv_h[2]).floor().max(0.0) as usize).min(nc[2] - 1);
            (c[b] + nc[b] * (cz + nc[2] * c[a])) as u32
        };
        self.keys.clear();
        self.keys.par_extend(x.par_iter().with_min_len(4096).map(cell_of));
        // a counting sort, stable (index order within a cell)
        let start = &mut self.start;
        start.clear();
        start.resize(nc.iter().product::<usize>() + 1, 0);
        for &c in &self.keys {
            start[c as usize + 1] += 1;
        }
        for c in 1..start.len() {
            start[c] += start[c - 1];
        }
        self.fill.clear();
        self.fill.extend_from_slice(start);
        self.members.resize(x.len(), 0);
        for (i, &c) in self.keys.iter().enumerate() {
            let f = &mut self.fill[c as usize];
            self.members[*f as usize] = i as u32;
            *f += 1;
        }
        self.pos.resize(x.len(), 0);
        for (m, &i) in self.members.iter().enumerate() {
            self.pos[i as usize] = m as u32;
        }
        // by slab (a cell's slab: its index over the cells per layer), index order within
        let per_layer = (nc[b] * nc[2]) as u32;
        self.fill.clear();
        self.fill.extend((0..nc[a]).map(|s| start[s * per_layer as usize]));
        self.by_slab.resize(x.len(), 0);
        for (i, &c) in self.keys.iter().enumerate() {
            let f = &mut self.fill[(c / per_layer) as usize];
            self.by_slab[*f as usize] = i as u32;
            *f += 1;
        }
        self.packed.clear();
        self.packed.extend(self.members.iter().map(|&m| {
            let (xm, dm) = (x[m as usize], p.d[m as usize]);
            [xm[0], xm[1], xm[2], 0.5 * (dm + skin)]
        }));
        self.fixed.clear();
        if p.fixed.iter().any(|&f| f) {
            self.fixed.extend(self.members.iter().map(|&m| p.fixed[m as usize]));
        }
    }

    /// Slab count (cell layers along the slab axis).
    pub(super) fn slabs(&self) -> usize {
        self.nc[self.a]
    }

    /// Positions in cell order of slab `s`'s particles.
    pub(super) fn slab(&self, s: usize) -> std::ops::Range<usize> {
        let per_layer = self.nc[self.b] * self.nc[2];
        self.start[s * per_layer] as usize..self.start[(s + 1) * per_layer] as usize
    }

    fn index(&self, ca: usize, cb: usize, cz: usize) -> usize {
        cb + self.nc[self.b] * (cz + self.nc[2] * ca)
    }

    /// The rows of slab `s`'s particles in the list's order (ascending index, [`Cells::by_slab`])
    /// into `out`: per particle its partner count, and the partners in cell order — every
    /// particle of its own layer later in cell order and every particle of the next layer (none
    /// for the last of 2 slabs: slab 0's scan of layer 1 covers both sides), within the reach
    /// (d_i + d_j)/2 + skin, fixed–fixed pairs left out. Scanned cell by cell, then reordered.
    pub(super) fn slab_rows(&self, s: usize, dom: &Bounds, out: &mut SlabRows) {
        let (nc, a, b) = (self.nc, self.a, self.b);
        let slabs = nc[a];
        let next = match slabs {
            1 => None,
            2 if s == 1 => None,
            _ => Some((s + 1) % slabs),
        };
        let rows = self.slab(s);
        let (starts, list) = (&mut out.cell_start, &mut out.cell_list);
        starts.clear();
        starts.push(0);
        list.clear();
        list.reserve(8 * rows.len());
        for (cz, &(zr, nz)) in self.runs_z.iter().enumerate() {
            for (cb, &(br, nb)) in self.runs_b.iter().enumerate() {
                // the cell's stencil: member ranges of the runs in each z-layer around it
                let mut st = Stencil {
                    // no periodic image in reach: the runs along b do not wrap and the next layer
                    // is not across the face, so that every separation along b and along a is
                    // below 2h ≤ L/2 from 4 cells (and slabs) on: the plain difference is the
                    // minimum image (with each particle in the cell of its position)
                    wrap: !(nc[b] >= 4 && (1..nc[b] - 1).contains(&cb) && slabs >= 4 && s + 1 < slabs),
                    ..Default::default()
                };
                for (layer, own) in [(s, true)].into_iter().chain(next.map(|l| (l, false))) {
                    for &(z0, z1) in &zr[..nz] {
                        for kz in z0..=z1 {
                            for &(b0, b1) in &br[..nb] {
                                let (c0, c1) = (self.index(layer, b0, kz), self.index(layer, b1, kz));
                                st.ranges[st.n] = (self.start[c0], self.start[c1 + 1]);
                                st.n += 1;
                            }
                        }
                    }
                    if own {
                        st.own = st.n;
                    }
                }
                let c = self.index(s, cb, cz);
                for m in self.start[c] as usize..self.start[c + 1] as usize {
                    let before = list.len();
                    let n = self.scan(m, &st, dom, list);
                    // SAFETY: `scan` initialised the n entries after `before`
                    unsafe { list.set_len(before + n) };
                    starts.push(list.len() as u32);
                }
            }
        }
        // the rows in index order
        out.lens.clear();
        out.list.clear();
        for &i in &self.by_slab[rows.clone()] {
            let m = self.pos[i as usize] as usize - rows.start;
            let row = starts[m] as usize..starts[m + 1] as usize;
            out.lens.push(row.len() as u32);
            out.list.extend_from_slice(&list[row]);
        }
    }

    /// The partners of the particle at position `m` in cell order (of a cell with stencil
    /// `st`), written into `list`'s spare capacity; their count.
    fn scan(&self, m: usize, st: &Stencil, dom: &Bounds, list: &mut Vec<u32>) -> usize {
        // own-layer ranges from m + 1 on: each pair of one layer once
        let mut ranges = st.ranges;
        for r in &mut ranges[..st.own] {
            r.0 = r.0.max(m as u32 + 1).min(r.1);
        }
        let ranges = &ranges[..st.n];
        let cands = ranges.iter().map(|r| (r.1 - r.0) as usize).sum();
        list.reserve(cands);
        let out = &mut list.spare_capacity_mut()[..cands];
        let fixed_i = self.fixed.get(m).copied().unwrap_or(false);
        match (st.wrap, fixed_i) {
            (false, false) => self.scan_ranges::<false, false>(m, ranges, dom, out),
            (false, true) => self.scan_ranges::<false, true>(m, ranges, dom, out),
            (true, false) => self.scan_ranges::<true, false>(m, ranges, dom, out),
            (true, true) => self.scan_ranges::<true, true>(m, ranges, dom, out),
        }
    }

    /// [`Cells::scan`] over `ranges` (holding at most `out.len()` members): `WRAP`, separations
    /// by [`min_image`]; `FIXED`, the particle is fixed (fixed partners left out). Each
    /// candidate is written and kept by moving the end (no branch).
    #[inline(always)]
    fn scan_ranges<const WRAP: bool, const FIXED: bool>(
        &self,
        m: usize,
        ranges: &[(u32, u32)],
        dom: &Bounds,
        out: &mut [MaybeUninit<u32>],
    ) -> usize {
        let qi = self.packed[m];
        let (xi, ri) = ([qi[0], qi[1], qi[2]], qi[3]);
        let mut n = 0;
        for &(lo, hi) in ranges {
            let cell = lo as usize..hi as usize;
            let fixed = if FIXED { &self.fixed[cell.clone()] } else { &[][..] };
            for (k, (q, &j)) in self.packed[cell.clone()].iter().zip(&self.members[cell]).enumerate() {
                let xj = [q[0], q[1], q[2]];
                let r = if WRAP { min_image(xi, xj, dom.lx, dom.ly) } else { sub(xj, xi) };
                let reach = ri + q[3];
                let close = r[0] * r[0] + r[1] * r[1] + r[2] * r[2] < reach * reach;
                // SAFETY: n counts kept candidates, fewer than the candidates visited, fewer
                // than out.len() (the ranges' total length)
                unsafe { out.get_unchecked_mut(n).write(j) };
                n += (close && !(FIXED && fixed[k])) as usize;
            }
        }
        n
    }
}
