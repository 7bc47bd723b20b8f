//! Contact detection: a cell list (periodic in x, y; walls in z) builds a half Verlet list
//! with a skin; the list is rebuilt when a particle has moved more than half the skin since
//! the last build.
//!
//! **Slabs.** The cells are grouped into layers along the periodic axis with more cells; each
//! layer is a slab at least one cut-off wide, and their count S is 1, 2 or even. A pair is
//! listed once, in the row of its *owner*: the one earlier in cell order (the cells numbered
//! slab by slab) when both particles are in one slab (at the build), otherwise the particle of
//! slab s for a partner in slab s + 1 (mod S; for S = 2, the particle of slab 0). The rows of slab s then write only to particles of slabs s
//! and s + 1, so all even slabs can run at once, then all odd slabs ([`NeighborList::coloured`]):
//! every particle receives its pair contributions in an order fixed by the list, the same for
//! any number of threads, without atomics or per-pair buffers. Fixed–fixed pairs are left out
//! (fixed particles take no force).

use crate::params::Bounds;
use crate::particles::Particles;
use crate::vec3::V3;
use rayon::prelude::*;
use std::ops::Range;

mod cells;
mod groups;
use cells::{Cells, SlabRows};
pub use groups::{Group, PairGroups, Sides};

/// Minimum-image difference `b − a` in a periodic x–y box.
#[inline(always)]
pub fn min_image(a: V3, b: V3, lx: f64, ly: f64) -> V3 {
    // one test per axis in the common case (both in the same image)
    let wrap = |d: f64, l: f64| if d.abs() > 0.5 * l { d - l.copysign(d) } else { d };
    [wrap(b[0] - a[0], lx), wrap(b[1] - a[1], ly), b[2] - a[2]]
}

/// A half neighbour list in slab order (module doc): slab `s` holds the particles
/// `order[slab_start[s]..slab_start[s + 1]]` (ascending index); the partners of the particle
/// `order[k]` are `list[row_start[k]..row_start[k + 1]]` (in cell order).
#[derive(Debug, Clone, Default)]
pub struct NeighborList {
    slabs: usize,
    slab_start: Vec<u32>,
    order: Vec<u32>,
    row_start: Vec<u32>,
    /// Per position in `order`.
    kind: Vec<RowKind>,
    list: Vec<u32>,
    /// Positions at the last build.
    x_ref: Vec<V3>,
    skin: f64,
    /// Largest centre distance of a listed pair while the list is valid: d_max + skin at the
    /// build, plus half the skin for each side's motion since.
    reach_max: f64,
    pub builds: u64,
    /// Upper bound on any particle's displacement since the build: the sum of the steps'
    /// largest displacements ([`NeighborList::add_motion`]); ∞ when unknown (after a build at
    /// other than the current positions, [`NeighborList::build_at_reference`]).
    moved: f64,
    /// The rounding of one step's position update, added to `moved` per step.
    ulp_slack: f64,
    /// The entries as grouped pairs, derived at each build when asked for
    /// ([`NeighborList::with_pair_groups`]).
    groups: Option<PairGroups>,
    /// The cells of the last build, and per slab its rows' lengths and partners (buffers
    /// reused from build to build).
    cells: Cells,
    slab_rows: Vec<SlabRows>,
}

/// What a row's particle needs while the list is valid (it moves by at most half the skin
/// from where the list was built; decided with a whole skin).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RowKind {
    /// Every partner is in the particle's own periodic image (it is farther than any listed
    /// pair's reach from the periodic faces): the separation is `x_j − x_i`, the value
    /// [`min_image`] gives, without the image tests.
    pub interior: bool,
    /// The particle may touch a wall.
    pub near_wall: bool,
}

/// Slab count for `nc` cell layers: 1, 2, even, and a multiple of 4 from 8 layers on (equal
/// halves per colour on two threads).
fn slab_count(nc: usize) -> usize {
    match nc {
        0 | 1 => 1,
        2 | 3 => 2,
        m if m >= 8 => m / 4 * 4,
        m => m / 2 * 2,
    }
}

impl NeighborList {
    pub fn new(skin: f64) -> Self {
        Self { skin, slabs: 1, ..Default::default() }
    }

    /// Derives the [`PairGroups`] at every build (for the pair pass of the Verlet scheme).
    pub fn with_pair_groups(mut self) -> Self {
        self.groups = Some(PairGroups::default());
        self
    }

    /// The grouped pairs, when derived ([`NeighborList::with_pair_groups`]).
    #[inline(always)]
    pub fn pair_groups(&self) -> Option<&PairGroups> {
        self.groups.as_ref()
    }

    /// Slab count (module doc).
    #[inline(always)]
    pub fn slabs(&self) -> usize {
        self.slabs
    }

    /// The particles in slab order: row `k` belongs to particle `order()[k]`.
    #[inline(always)]
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// The partners of all rows, row after row; every entry is the index of a particle the list
    /// was built for (the pair loops index particle arrays with them unchecked), which is why
    /// the list is read-only outside this module.
    #[inline(always)]
    pub fn list(&self) -> &[u32] {
        &self.list
    }

    /// Positions in `order` of the particles of slab `s`.
    #[inline(always)]
    pub fn rows(&self, s: usize) -> Range<usize> {
        self.slab_start[s] as usize..self.slab_start[s + 1] as usize
    }

    /// Entries of the row at position `k` of `order`.
    #[inline(always)]
    pub fn row(&self, k: usize) -> Range<usize> {
        self.row_start[k] as usize..self.row_start[k + 1] as usize
    }

    /// Pairs in the list.
    pub fn pairs(&self) -> usize {
        self.list.len()
    }

    /// Runs `f(s)` for every slab `s`: the even slabs in parallel, then the odd ones. With the
    /// ownership rule of the module doc, the calls running at once write to disjoint particles.
    pub fn coloured(&self, pool: &rayon::ThreadPool, f: impl Fn(usize) + Sync + Send) {
        for parity in 0..2 {
            let tasks = (self.slabs - parity).div_ceil(2);
            pool.install(|| (0..tasks).into_par_iter().with_max_len(1).for_each(|k| f(parity + 2 * k)));
        }
    }

    /// Row particle and partner of every entry, in entry order.
    pub fn entry_pairs(&self) -> impl ParallelIterator<Item = (usize, usize)> + '_ {
        (0..self.order.len()).into_par_iter().with_min_len(256).flat_map_iter(move |k| {
            let i = self.order[k] as usize;
            self.list[self.row(k)].iter().map(move |&j| (i, j as usize))
        })
    }

    /// Built for `n` particles.
    pub fn built_for(&self, n: usize) -> bool {
        self.x_ref.len() == n
    }

    /// Particle `i` at `x` has moved more than half the skin since the last build.
    #[inline(always)]
    pub fn displaced(&self, i: usize, x: V3, dom: &Bounds) -> bool {
        let d = min_image(self.x_ref[i], x, dom.lx, dom.ly);
        4.0 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) > self.skin * self.skin
    }

    /// Adds the largest displacement of a particle in one step to the bound on the motion
    /// since the build (∞: unknown), with the rounding of the positions' update (at most half
    /// an ulp of the largest coordinate per component and step, taken as 4 ε max(L)).
    pub fn add_motion(&mut self, step: f64) {
        self.moved += step + self.ulp_slack;
    }

    /// The motion bound, plus `ahead` for motion still to come, admits a particle displaced by
    /// more than half the skin ([`NeighborList::displaced`]); false only when none can be (with a
    /// margin of 10⁻³ of the skin for the rounding of the bound's own sum).
    pub fn may_be_displaced(&self, ahead: f64) -> bool {
        let bound = 2.0 * (self.moved + ahead);
        bound.is_nan() || bound >= 0.999 * self.skin
    }

    /// What the rows `rows` (positions in `order`) need while the list is valid.
    #[inline(always)]
    pub fn kinds(&self, rows: Range<usize>) -> &[RowKind] {
        &self.kind[rows]
    }

    /// Largest displacement since the last build exceeds half the skin (or never built). Fixed
    /// particles are tested too (they stay at their reference positions, except after a
    /// restore, whose list is tested this way before use).
    pub fn needs_rebuild(&self, p: &Particles, dom: &Bounds) -> bool {
        if !self.built_for(p.len()) {
            return true;
        }
        (0..p.len()).into_par_iter().with_min_len(4096).any(|i| self.displaced(i, p.x[i], dom))
    }

    /// Positions at the last build (`None` before the first).
    pub fn reference(&self) -> Option<&[V3]> {
        (!self.x_ref.is_empty()).then_some(&self.x_ref[..])
    }

    /// [`NeighborList::build`] at the reference positions `x_ref` of a checkpointed list, the
    /// particles being elsewhere by an unknown amount (so the displacement is tested every step
    /// until the next build).
    pub fn build_at_reference(&mut self, x_ref: &[V3], p: &Particles, dom: &Bounds) {
        self.build(x_ref, p, dom);
        self.moved = f64::INFINITY;
    }

    /// Rebuild at the positions `x` of the particles `p` (normally `p.x`; a restart passes the
    /// reference positions of the list it continues): pairs with centre distance
    /// < (d_i + d_j)/2 + skin, each once (module doc). The list depends on `x`, the
    /// diameters, fixed flags, skin and domain only. The positions' x and y must lie in
    /// `[0, l_x) × [0, l_y)`, as the solver keeps them (the cells of a position decide whether
    /// its separations need the minimum image).
    pub fn build(&mut self, x: &[V3], p: &Particles, dom: &Bounds) {
        let n = p.len();
        let d_max = p.d.iter().cloned().fold(0.0, f64::max);
        let cut = d_max + self.skin;
        self.reach_max = d_max + 2.0 * self.skin;
        let cells = &mut self.cells;
        cells.bin(x, p, dom, cut, self.skin);
        let slabs = cells.slabs();
        let cells = &self.cells;
        let per_slab = &mut self.slab_rows;
        per_slab.resize_with(slabs, Default::default);
        per_slab.par_iter_mut().enumerate().for_each(|(s, rows)| cells.slab_rows(s, dom, rows));
        self.slab_start.clear();
        self.slab_start.extend((0..slabs).map(|s| cells.slab(s).start as u32).chain([n as u32]));
        self.row_start.clear();
        self.row_start.reserve(n + 1);
        self.row_start.push(0);
        self.list.clear();
        for SlabRows { lens, list, .. } in &self.slab_rows[..slabs] {
            self.list.extend_from_slice(list);
            for l in lens {
                let last = *self.row_start.last().unwrap();
                self.row_start.push(last + l);
            }
        }
        // from the build positions, with the particle's motion while the list is valid (half
        // the skin; a whole one here, so that no rounding matters) and the reach for its
        // partners'
        let (m, h_skin) = (self.reach_max + self.skin, self.skin);
        // the list's order (the old order's buffer kept for the next binning)
        std::mem::swap(&mut self.order, &mut self.cells.by_slab);
        self.kind.clear();
        self.kind.par_extend(self.order.par_iter().map(|&i| {
            let (xi, ri) = (x[i as usize], 0.5 * p.d[i as usize] + h_skin);
            RowKind {
                interior: xi[0] > m && xi[0] < dom.lx - m && xi[1] > m && xi[1] < dom.ly - m,
                near_wall: xi[2] - dom.z0 < ri || dom.z1 - xi[2] < ri,
            }
        }));
        self.slabs = slabs;
        if let Some(mut g) = self.groups.take() {
            g.refill(self, p);
            self.groups = Some(g);
        }
        self.moved = 0.0;
        let extent = [dom.lx, dom.ly, dom.z0.abs(), dom.z1.abs()].into_iter().fold(0.0, f64::max);
        self.ulp_slack = 4.0 * f64::EPSILON * extent;
        self.x_ref.clear();
        self.x_ref.extend_from_slice(x);
        self.builds += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bedgen::Rng;

    /// A box `0.9 l × l × 3` of 40 l² polydisperse particles (d in [0.5, 1)) at random, every
    /// `fixed_every`-th fixed.
    pub(super) fn random_box(l: f64, seed: u64, fixed_every: usize) -> (Bounds, Particles) {
        let dom = Bounds { lx: l * 0.9, ly: l, z0: 0.0, z1: 3.0 };
        let mut rng = Rng::new(seed);
        let mut p = Particles::default();
        for k in 0..(40.0 * l * l) as usize {
            let x = [rng.uniform() * dom.lx, rng.uniform() * dom.ly, 0.3 + 2.4 * rng.uniform()];
            p.push(x, 0.5 + 0.5 * rng.uniform(), 1.0, k % fixed_every == 0);
        }
        (dom, p)
    }

    /// A particle just below the periodic face (where x·n/l rounds up to n) pairs with one just
    /// above the opposite face, in a box of 6 × 6 cells whose interior cells take plain
    /// differences (the position is one `wrap` gives for −2⁻⁵⁰).
    #[test]
    fn a_particle_just_below_a_periodic_face_keeps_its_partner_across_it() {
        let dom = Bounds { lx: 6.6, ly: 7.5, z0: 0.0, z1: 3.0 };
        let below = 7.5 - 2f64.powi(-50);
        assert_eq!(below * (6.0 / 7.5), 6.0, "the case rounds up");
        for (a, b) in [([3.3, below, 1.5], [3.3, 0.1, 1.5]), ([3.3, 0.1, 1.5], [3.3, below, 1.5])] {
            let mut p = Particles::default();
            p.push(a, 1.0, 1.0, false);
            p.push(b, 1.0, 1.0, false);
            let mut nl = NeighborList::new(0.1);
            nl.build(&p.x, &p, &dom);
            assert_eq!((nl.slabs(), nl.pairs()), (6, 1), "{a:?} {b:?}");
        }
    }

    /// A list rebuilt in the buffers of an earlier build (another box, more or fewer particles,
    /// fixed ones or none) is the list a fresh build gives.
    #[test]
    fn a_rebuild_in_used_buffers_equals_a_fresh_build() {
        let mut none_fixed = random_box(12.0, 4, 2);
        none_fixed.1.fixed.fill(false);
        let boxes = [random_box(7.0, 3, 5), none_fixed, random_box(2.5, 5, 3), random_box(7.0, 6, 4)];
        let mut used = NeighborList::new(0.1).with_pair_groups();
        for (dom, p) in &boxes {
            used.build(&p.x, p, dom);
            let mut fresh = NeighborList::new(0.1).with_pair_groups();
            fresh.build(&p.x, p, dom);
            assert_eq!((used.order(), used.list(), used.slabs()), (fresh.order(), fresh.list(), fresh.slabs()));
            assert_eq!(
                (&used.row_start, &used.slab_start, &used.kind),
                (&fresh.row_start, &fresh.slab_start, &fresh.kind)
            );
            let (g, h) = (used.pair_groups().unwrap(), fresh.pair_groups().unwrap());
            assert_eq!((g.pairs(), g.entries()), (h.pairs(), h.entries()));
            for s in 0..fresh.slabs() {
                assert!(g.groups(s).eq(h.groups(s)) && g.walls(s) == h.walls(s), "slab {s}");
            }
        }
    }

    /// Every pair within the cut-off once, owned as the module doc says, for box sizes giving
    /// 1, 2, 3 (→ 2) and many cell layers.
    #[test]
    fn half_list_holds_every_close_pair_once_with_a_colourable_owner() {
        for l in [1.5, 2.5, 3.5, 7.0, 12.0] {
            let (dom, p) = random_box(l, 7, 7);
            let mut nl = NeighborList::new(0.1);
            nl.build(&p.x, &p, &dom);
            let mut seen = std::collections::HashSet::new();
            let slab_of: Vec<usize> = {
                let mut s = vec![0; p.len()];
                for sl in 0..nl.slabs {
                    for k in nl.rows(sl) {
                        s[nl.order[k] as usize] = sl;
                    }
                }
                s
            };
            for k in 0..nl.order.len() {
                let i = nl.order[k] as usize;
                for &j in &nl.list[nl.row(k)] {
                    let (a, b) = (i.min(j as usize), i.max(j as usize));
                    assert!(seen.insert((a, b)), "pair {a} {b} twice (l = {l})");
                    // rows of slab s write to slabs s and s + 1 only
                    let (si, sj) = (slab_of[i], slab_of[j as usize]);
                    assert!(si == sj || sj == (si + 1) % nl.slabs, "l = {l}: slabs {si} {sj} of {}", nl.slabs);
                }
            }
            assert!(nl.slabs == 1 || nl.slabs.is_multiple_of(2));
            for i in 0..p.len() {
                for j in i + 1..p.len() {
                    let r = min_image(p.x[i], p.x[j], dom.lx, dom.ly);
                    let close = r.iter().map(|c| c * c).sum::<f64>().sqrt() < 0.5 * (p.d[i] + p.d[j]) + 0.1;
                    let listed = seen.contains(&(i, j));
                    assert_eq!(listed, close && !(p.fixed[i] && p.fixed[j]), "l = {l}: {i} {j}");
                }
            }
        }
    }
}
