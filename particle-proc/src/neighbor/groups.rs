//! The list's entries as flat (row particle, partner) pairs, per slab in groups by what the
//! pair pass needs to know of them: whether a partner may be in another periodic image, and
//! which sides are mobile. A pass over one group then has no test that differs from pair to
//! pair but the contact itself, and no loop that ends after a handful of entries (a row ends
//! after ≈ 6 on a dense bed, and its exit is a mispredicted branch almost every time).

use super::{NeighborList, RowKind};
use crate::particles::Particles;
use rayon::prelude::*;

/// Which sides of a pair take its force: both, or only the mobile one of a pair with a fixed
/// particle (fixed–fixed pairs are not listed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sides {
    Both,
    /// The partner is fixed.
    Row,
    /// The row particle is fixed.
    Partner,
}

/// What the pairs of one group share ([`PairGroups::groups`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Group {
    /// The row particle is not [`RowKind::interior`]: separations need [`super::min_image`].
    pub wrap: bool,
    pub sides: Sides,
}

const GROUPS: [Group; 6] = [
    Group { wrap: false, sides: Sides::Both },
    Group { wrap: false, sides: Sides::Row },
    Group { wrap: false, sides: Sides::Partner },
    Group { wrap: true, sides: Sides::Both },
    Group { wrap: true, sides: Sides::Row },
    Group { wrap: true, sides: Sides::Partner },
];

fn group_of(kind: RowKind, fixed_i: bool, fixed_j: bool) -> usize {
    let sides = match (fixed_i, fixed_j) {
        (false, false) => 0,
        (false, true) => 1,
        _ => 2,
    };
    3 * (!kind.interior) as usize + sides
}

/// The entries of a [`NeighborList`] as pairs grouped per slab (module doc), with the mobile
/// particles of each slab that may touch a wall. Derived from the list at its build and
/// read-only outside this module, like the list (the pair passes index particle arrays with
/// its entries unchecked).
#[derive(Debug, Clone, Default)]
pub struct PairGroups {
    /// Per slab, where each group starts in `pairs`, and the end.
    starts: Vec<[u32; GROUPS.len() + 1]>,
    pairs: Vec<[u32; 2]>,
    /// The list entry of each pair (per-entry constants are stored in list order).
    entry: Vec<u32>,
    /// Per slab, its mobile particles near a wall: `walls[wall_start[s]..wall_start[s + 1]]`.
    walls: Vec<u32>,
    wall_start: Vec<u32>,
}

impl PairGroups {
    /// Derived anew from the freshly built `nl` of the particles `p` (in the buffers of the
    /// last derivation); within a group, pairs keep the list's order (rows in slab order,
    /// partners in the row's order). Each group's size per slab first, then each slab fills its
    /// part of the arrays.
    pub(super) fn refill(&mut self, nl: &NeighborList, p: &Particles) {
        let any_fixed = p.fixed.iter().any(|&f| f);
        // the group of row k's entry e (without fixed particles, the row's kind alone)
        let group = |k: usize, kind: RowKind, e: usize| {
            let fixed = |i: u32| any_fixed && p.fixed[i as usize];
            group_of(kind, fixed(nl.order[k]), fixed(nl.list[e]))
        };
        let sizes: Vec<[u32; GROUPS.len()]> = (0..nl.slabs())
            .into_par_iter()
            .map(|s| {
                let mut sizes = [0; GROUPS.len()];
                for (k, &kind) in nl.rows(s).zip(nl.kinds(nl.rows(s))) {
                    if any_fixed {
                        nl.row(k).for_each(|e| sizes[group(k, kind, e)] += 1);
                    } else {
                        sizes[group_of(kind, false, false)] += nl.row(k).len() as u32;
                    }
                }
                sizes
            })
            .collect();
        self.starts.clear();
        let mut at = 0;
        for sz in &sizes {
            let mut st = [0; GROUPS.len() + 1];
            for (k, &m) in sz.iter().enumerate() {
                st[k] = at;
                at += m;
            }
            st[GROUPS.len()] = at;
            self.starts.push(st);
        }
        self.pairs.resize(at as usize, [0; 2]);
        self.entry.resize(at as usize, 0);
        // each slab's part of the arrays
        let (mut pairs, mut entry) = (&mut self.pairs[..], &mut self.entry[..]);
        let mut parts = Vec::with_capacity(nl.slabs());
        for st in &self.starts {
            let len = (st[GROUPS.len()] - st[0]) as usize;
            let (p0, p1) = std::mem::take(&mut pairs).split_at_mut(len);
            let (e0, e1) = std::mem::take(&mut entry).split_at_mut(len);
            parts.push((p0, e0, st));
            (pairs, entry) = (p1, e1);
        }
        let walls: Vec<Vec<u32>> = parts
            .into_par_iter()
            .enumerate()
            .map(|(s, (pairs, entry, st))| {
                let mut at = st.map(|q| (q - st[0]) as usize);
                let mut walls = Vec::new();
                for (k, &kind) in nl.rows(s).zip(nl.kinds(nl.rows(s))) {
                    let i = nl.order[k];
                    if !p.fixed[i as usize] && kind.near_wall {
                        walls.push(i);
                    }
                    let g0 = group_of(kind, false, false);
                    for e in nl.row(k) {
                        let g = if any_fixed { group(k, kind, e) } else { g0 };
                        (pairs[at[g]], entry[at[g]]) = ([i, nl.list[e]], e as u32);
                        at[g] += 1;
                    }
                }
                walls
            })
            .collect();
        self.walls.clear();
        self.wall_start.clear();
        self.wall_start.push(0);
        for w in walls {
            self.walls.extend_from_slice(&w);
            self.wall_start.push(self.walls.len() as u32);
        }
    }

    /// The groups of slab `s`: what they share and where they lie in [`PairGroups::pairs`].
    pub fn groups(&self, s: usize) -> impl Iterator<Item = (Group, std::ops::Range<usize>)> + '_ {
        let st = &self.starts[s];
        GROUPS.iter().enumerate().map(move |(k, &g)| (g, st[k] as usize..st[k + 1] as usize))
    }

    /// Row particle and partner of every pair; every entry is a particle index of the list's
    /// particles.
    #[inline(always)]
    pub fn pairs(&self) -> &[[u32; 2]] {
        &self.pairs
    }

    /// The list entry of every pair (as [`PairGroups::pairs`]).
    #[inline(always)]
    pub fn entries(&self) -> &[u32] {
        &self.entry
    }

    /// The mobile particles of slab `s` that may touch a wall while the list is valid.
    pub fn walls(&self, s: usize) -> &[u32] {
        &self.walls[self.wall_start[s] as usize..self.wall_start[s + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every entry once, in its slab, in the group of its row's kind and fixed flags, with its
    /// entry index; the walls are the mobile near-wall rows.
    #[test]
    fn groups_hold_every_entry_once_where_it_belongs() {
        for l in [1.5, 2.5, 7.0, 12.0] {
            let (dom, p) = super::super::tests::random_box(l, 11, 5);
            let mut nl = NeighborList::new(0.1).with_pair_groups();
            nl.build(&p.x, &p, &dom);
            let g = nl.pair_groups().unwrap();
            let mut seen = vec![false; nl.pairs()];
            // the row of every entry
            let mut row_of = vec![0; nl.pairs()];
            for k in 0..nl.order().len() {
                nl.row(k).for_each(|e| row_of[e] = k);
            }
            for s in 0..nl.slabs() {
                let mut expect_walls = Vec::new();
                for k in nl.rows(s) {
                    let i = nl.order()[k];
                    if !p.fixed[i as usize] && nl.kinds(k..k + 1)[0].near_wall {
                        expect_walls.push(i);
                    }
                }
                assert_eq!(g.walls(s), &expect_walls[..], "l = {l}, slab {s}");
                for (group, range) in g.groups(s) {
                    for q in range {
                        let ([i, j], e) = (g.pairs()[q], g.entries()[q] as usize);
                        assert!(!std::mem::replace(&mut seen[e], true), "entry {e} twice");
                        let k = row_of[e];
                        assert!(nl.rows(s).contains(&k), "entry {e} outside slab {s}");
                        assert_eq!((nl.order()[k], nl.list()[e]), (i, j));
                        let kind = nl.kinds(k..k + 1)[0];
                        assert_eq!(GROUPS[group_of(kind, p.fixed[i as usize], p.fixed[j as usize])], group);
                    }
                }
            }
            assert!(seen.iter().all(|&s| s), "l = {l}: an entry in no group");
        }
    }
}
