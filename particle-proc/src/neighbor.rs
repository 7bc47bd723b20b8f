//! Contact detection: a cell list (periodic in x, y; walls in z) builds a half Verlet list
//! with a skin; the list is rebuilt when a particle has moved more than half the skin since
//! the last build.
//!
//! **Slabs.** The cells are grouped into layers along the periodic axis with more cells; each
//! layer is a slab at least one cut-off wide, and their count S is 1, 2 or even. A pair is
//! listed once, in the row of its *owner*: the lower index when both particles are in one slab
//! (at the build), otherwise the particle of slab s for a partner in slab s + 1 (mod S; for
//! S = 2, the particle of slab 0). The rows of slab s then write only to particles of slabs s
//! and s + 1, so all even slabs can run at once, then all odd slabs ([`NeighborList::coloured`]):
//! every particle receives its pair contributions in an order fixed by the list, the same for
//! any number of threads, without atomics or per-pair buffers. Fixed–fixed pairs are left out
//! (fixed particles take no force).

use crate::params::Domain;
use crate::particles::Particles;
use crate::vec3::{V3, sub};
use rayon::prelude::*;
use std::ops::Range;

mod groups;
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
/// `order[k]` are `list[row_start[k]..row_start[k + 1]]`.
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

/// The cells −1, 0, +1 around each of `nc` cells along one axis, unique (small boxes have
/// < 3 cells): entry `c` holds the cells and their count.
fn around(nc: usize, periodic: bool) -> Vec<([usize; 3], usize)> {
    (0..nc)
        .map(|c| {
            let mut v = [usize::MAX; 3];
            let mut m = 0;
            for o in -1isize..=1 {
                let k = c as isize + o;
                let k = if periodic {
                    k.rem_euclid(nc as isize) as usize
                } else if k < 0 || k >= nc as isize {
                    continue;
                } else {
                    k as usize
                };
                if !v[..m].contains(&k) {
                    v[m] = k;
                    m += 1;
                }
            }
            (v, m)
        })
        .collect()
}

/// The cells a particle of one cell scans in the build: member ranges, the first `own` in its
/// own slab layer (3 × 3 at most in each of two layers).
#[derive(Debug, Clone, Copy, Default)]
struct Stencil {
    ranges: [(u32, u32); 18],
    n: usize,
    own: usize,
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
    pub fn displaced(&self, i: usize, x: V3, dom: &Domain) -> bool {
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
    pub fn needs_rebuild(&self, p: &Particles, dom: &Domain) -> bool {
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
    pub fn build_at_reference(&mut self, x_ref: &[V3], p: &Particles, dom: &Domain) {
        self.build(x_ref, p, dom);
        self.moved = f64::INFINITY;
    }

    /// Rebuild at the positions `x` of the particles `p` (normally `p.x`; a restart passes the
    /// reference positions of the list it continues): pairs with centre distance
    /// < (d_i + d_j)/2 + skin, each once (module doc). The list depends on `x`, the
    /// diameters, fixed flags, skin and domain only.
    pub fn build(&mut self, x: &[V3], p: &Particles, dom: &Domain) {
        let n = p.len();
        let d_max = p.d.iter().cloned().fold(0.0, f64::max);
        let cut = d_max + self.skin;
        self.reach_max = d_max + 2.0 * self.skin;
        let ls = [dom.lx, dom.ly, dom.z1 - dom.z0];
        let mut nc = ls.map(|l| ((l / cut).floor() as usize).max(1));
        // slabs along the periodic axis with more cells
        let a = if nc[1] >= nc[0] { 1 } else { 0 };
        nc[a] = slab_count(nc[a]);
        let slabs = nc[a];
        let h = [ls[0] / nc[0] as f64, ls[1] / nc[1] as f64, ls[2] / nc[2] as f64];
        let cell_of = |x: V3| -> [usize; 3] {
            let cx = ((x[0] / h[0]).floor() as isize).rem_euclid(nc[0] as isize) as usize;
            let cy = ((x[1] / h[1]).floor() as isize).rem_euclid(nc[1] as isize) as usize;
            let cz = (((x[2] - dom.z0) / h[2]).floor().max(0.0) as usize).min(nc[2] - 1);
            [cx, cy, cz]
        };
        let idx = |c: [usize; 3]| c[0] + nc[0] * (c[1] + nc[1] * c[2]);
        let ncell = nc[0] * nc[1] * nc[2];
        // counting sorts (stable: index order) of the particles into cells and into slabs
        let cells: Vec<[usize; 3]> = x.par_iter().map(|x| cell_of(*x)).collect();
        let sort = |keys: &mut dyn Iterator<Item = usize>, nk: usize| -> (Vec<u32>, Vec<u32>) {
            let keys: Vec<usize> = keys.collect();
            let mut start = vec![0u32; nk + 1];
            for &c in &keys {
                start[c + 1] += 1;
            }
            for c in 0..nk {
                start[c + 1] += start[c];
            }
            let mut fill = start.clone();
            let mut members = vec![0u32; keys.len()];
            for (i, &c) in keys.iter().enumerate() {
                members[fill[c] as usize] = i as u32;
                fill[c] += 1;
            }
            (start, members)
        };
        let (cstart, members) = sort(&mut cells.iter().map(|c| idx(*c)), ncell);
        let (slab_start, order) = sort(&mut cells.iter().map(|c| c[a]), slabs);
        // positions and reach radii (d/2 + skin/2) in cell order: the scans below read memory in order
        let packed: Vec<[f64; 4]> = members
            .iter()
            .map(|&m| {
                let xm = x[m as usize];
                [xm[0], xm[1], xm[2], 0.5 * (p.d[m as usize] + self.skin)]
            })
            .collect();
        let b = 1 - a;
        let (around_b, around_z) = (around(nc[b], true), around(nc[2], false));
        let any_fixed = p.fixed.iter().any(|&f| f);
        // a particle more than two cells from both periodic faces scans cells of its own image
        // only (cell indices c ± 1 without wrap, separations below L/2): `min_image` would
        // return the plain difference
        let far = [2.0 * h[0], 2.0 * h[1]];
        // per slab: the rows of its particles (in `order`), as row lengths and partners
        let per_slab: Vec<(Vec<u32>, Vec<u32>)> = (0..slabs)
            .into_par_iter()
            .map(|s| {
                let mine = &order[slab_start[s] as usize..slab_start[s + 1] as usize];
                // the own layer (partners of higher index) and the next one (all partners),
                // except that with 2 slabs slab 0 owns the pairs across
                let next = match slabs {
                    1 => None,
                    2 if s == 1 => None,
                    _ => Some((s + 1) % slabs),
                };
                // per cell (kb, kz) of this layer: the member ranges of the cells it scans, the
                // first `own` of them in its own layer
                let stencils: Vec<Stencil> = (0..nc[b] * nc[2])
                    .map(|cell| {
                        let (cb, cz) = (cell % nc[b], cell / nc[b]);
                        let mut st = Stencil::default();
                        for (la, own) in [(s, true)].into_iter().chain(next.map(|l| (l, false))) {
                            let ((zs, nz), (bs, nb)) = (around_z[cz], around_b[cb]);
                            for &kz in &zs[..nz] {
                                for &kb in &bs[..nb] {
                                    let mut c = [0; 3];
                                    (c[a], c[b], c[2]) = (la, kb, kz);
                                    let c = idx(c);
                                    st.ranges[st.n] = (cstart[c], cstart[c + 1]);
                                    st.n += 1;
                                }
                            }
                            if own {
                                st.own = st.n;
                            }
                        }
                        st
                    })
                    .collect();
                let (mut lens, mut list) = (Vec::with_capacity(mine.len()), Vec::with_capacity(8 * mine.len()));
                for &i in mine {
                    let iu = i as usize;
                    let (xi, ci, fixed_i) = (x[iu], cells[iu], any_fixed && p.fixed[iu]);
                    let ri = 0.5 * (p.d[iu] + self.skin);
                    let interior =
                        xi[0] > far[0] && xi[0] < dom.lx - far[0] && xi[1] > far[1] && xi[1] < dom.ly - far[1];
                    let before = list.len();
                    let st = &stencils[ci[b] + nc[b] * ci[2]];
                    for (k, &(c0, c1)) in st.ranges[..st.n].iter().enumerate() {
                        let own = k < st.own;
                        let cell = c0 as usize..c1 as usize;
                        for (&j, q) in members[cell.clone()].iter().zip(&packed[cell]) {
                            if (own && j <= i) || (fixed_i && p.fixed[j as usize]) {
                                continue;
                            }
                            let xj = [q[0], q[1], q[2]];
                            let r = if interior { sub(xj, xi) } else { min_image(xi, xj, dom.lx, dom.ly) };
                            let reach = ri + q[3];
                            if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] < reach * reach {
                                list.push(j);
                            }
                        }
                    }
                    // ascending partners: neighbouring accesses in memory order
                    list[before..].sort_unstable();
                    lens.push((list.len() - before) as u32);
                }
                (lens, list)
            })
            .collect();
        self.row_start.clear();
        self.row_start.reserve(n + 1);
        self.row_start.push(0);
        self.list.clear();
        for (lens, list) in &per_slab {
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
        self.kind = order
            .par_iter()
            .map(|&i| {
                let (xi, ri) = (x[i as usize], 0.5 * p.d[i as usize] + h_skin);
                RowKind {
                    interior: xi[0] > m && xi[0] < dom.lx - m && xi[1] > m && xi[1] < dom.ly - m,
                    near_wall: xi[2] - dom.z0 < ri || dom.z1 - xi[2] < ri,
                }
            })
            .collect();
        (self.slabs, self.slab_start, self.order) = (slabs, slab_start, order);
        if self.groups.is_some() {
            self.groups = Some(PairGroups::of(self, p));
        }
        self.moved = 0.0;
        let extent = [dom.lx, dom.ly, dom.z0.abs(), dom.z1.abs()].into_iter().fold(0.0, f64::max);
        self.ulp_slack = 4.0 * f64::EPSILON * extent;
        self.x_ref = x.to_vec();
        self.builds += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bedgen::Rng;

    /// A box `0.9 l × l × 3` of 40 l² polydisperse particles (d in [0.5, 1)) at random, every
    /// `fixed_every`-th fixed.
    pub(super) fn random_box(l: f64, seed: u64, fixed_every: usize) -> (Domain, Particles) {
        let dom = Domain { lx: l * 0.9, ly: l, z0: 0.0, z1: 3.0 };
        let mut rng = Rng::new(seed);
        let mut p = Particles::default();
        for k in 0..(40.0 * l * l) as usize {
            let x = [rng.uniform() * dom.lx, rng.uniform() * dom.ly, 0.3 + 2.4 * rng.uniform()];
            p.push(x, 0.5 + 0.5 * rng.uniform(), 1.0, k % fixed_every == 0);
        }
        (dom, p)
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
