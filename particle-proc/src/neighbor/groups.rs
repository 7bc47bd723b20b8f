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

/// Per slab: the pairs of each group with their list entries, and the mobile particles near a wall.
type SlabGroups = (Vec<Vec<([u32; 2], u32)>>, Vec<u32>);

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
    /// Derived from the freshly built `nl` of the particles `p`; within a group, pairs keep the
    /// list's order (rows in slab order, partners ascending).
    pub(super) fn of(nl: &NeighborList, p: &Particles) -> Self {
        let per_slab: Vec<SlabGroups> = (0..nl.slabs())
            .into_par_iter()
            .map(|s| {
                // each group's size first (no growing vectors below)
                let mut sizes = [0usize; GROUPS.len()];
                for (k, kind) in nl.rows(s).zip(nl.kinds(nl.rows(s))) {
                    let fixed_i = p.fixed[nl.order[k] as usize];
                    for e in nl.row(k) {
                        sizes[group_of(*kind, fixed_i, p.fixed[nl.list[e] as usize])] += 1;
                    }
                }
                let mut groups: Vec<_> = sizes.iter().map(|&m| Vec::with_capacity(m)).collect();
                let mut walls = Vec::new();
                for (k, kind) in nl.rows(s).zip(nl.kinds(nl.rows(s))) {
                    let i = nl.order[k];
                    let fixed_i = p.fixed[i as usize];
                    if !fixed_i && kind.near_wall {
                        walls.push(i);
                    }
                    for e in nl.row(k) {
                        let j = nl.list[e];
                        groups[group_of(*kind, fixed_i, p.fixed[j as usize])].push(([i, j], e as u32));
                    }
                }
                (groups, walls)
            })
            .collect();
        let total = nl.pairs();
        let mut g = Self {
            wall_start: vec![0],
            pairs: Vec::with_capacity(total),
            entry: Vec::with_capacity(total),
            ..Default::default()
        };
        for (groups, walls) in per_slab {
            let mut starts = [0u32; GROUPS.len() + 1];
            for (k, group) in groups.iter().enumerate() {
                starts[k] = g.pairs.len() as u32;
                g.pairs.extend(group.iter().map(|q| q.0));
                g.entry.extend(group.iter().map(|q| q.1));
            }
            starts[GROUPS.len()] = g.pairs.len() as u32;
            g.starts.push(starts);
            g.walls.extend_from_slice(&walls);
            g.wall_start.push(g.walls.len() as u32);
        }
        g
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
