//! The pair pass of the velocity-Verlet scheme ([`Scheme::Verlet`](crate::params::Scheme)).
//!
//! Per step `Δt`: `v_{n+½} = v_n + ½Δt a_n`, `x_{n+1} = x_n + Δt v_{n+½}` (the drift of
//! [`Dem`]), then one coloured pass over the listed pairs (as [`PairGroups`]: per group, a batch
//! of pairs tested for contact without a branch, then the touching ones) and the walls
//! evaluates the contact forces and torques at `(x_{n+1}, v_{n+½})` ([`ContactLaw::force`]),
//! and the closing phase
//! gives `a_{n+1}` and `v_{n+1} = v_{n+½} + ½Δt a_{n+1}` (the same for ω). This is LAMMPS'
//! `fix nve/sphere` with a granular pair style; its error at a contact's onset and release
//! is first order in Δt (the restitution rows of `verify` measure it).
//!
//! [`ContactLaw::force`]: crate::contact::ContactLaw::force
//! [`PairGroups`]: crate::neighbor::PairGroups

use super::{CloseOut, Dem, ForceSummary};
use crate::contact::{Body, ForceSum};
use crate::neighbor::{Sides, min_image};
use crate::vec3::*;

/// Pairs of one group tested for contact at a time: their entries in touch are collected
/// in a buffer of this length on the stack, then evaluated.
const BATCH: usize = 256;

/// Adds a contact's force `f` to a particle's sums.
#[inline(always)]
fn add_contact(a: &mut ForceSum, f: V3) {
    a.force = add(a.force, f);
    a.n_contacts += 1;
}

impl Dem {
    /// The Verlet pass over the pairs and walls of slab `s` (run by the closing phases of
    /// [`Dem::close_step`]): the forces and torques of every touching listed pair and wall at
    /// the current positions and (half-step) velocities into the sums of `out`, their overlaps
    /// into the slab's pass sums.
    pub(super) fn verlet_slab(&self, s: usize, dt: f64, out: &CloseOut) {
        let dt = (dt, 1.0 / dt);
        match (self.law.tangential || self.law.rolling_on, self.uniform_d.is_some()) {
            (true, true) => self.verlet_slab_of::<true, true>(s, dt, out),
            (true, false) => self.verlet_slab_of::<true, false>(s, dt, out),
            (false, true) => self.verlet_slab_of::<false, true>(s, dt, out),
            (false, false) => self.verlet_slab_of::<false, false>(s, dt, out),
        }
    }

    /// `TAN`: the law has tangential or rolling terms; `UNI`: one diameter for all.
    #[inline(always)]
    fn verlet_slab_of<const TAN: bool, const UNI: bool>(&self, s: usize, dt: (f64, f64), out: &CloseOut) {
        let (p, nl) = (&self.p, &self.nl);
        let groups = nl.pair_groups().expect("the Verlet scheme's list has pair groups");
        // the list's pairs index these arrays (`Dem::verlet_group`)
        let n = out.x.len; // (the particles' positions are in `out` during the pass)
        assert!(nl.built_for(n) && [p.d.len(), p.fixed.len()].iter().all(|&l| l == n));
        let mut sum = ForceSummary::default();
        for (g, range) in groups.groups(s) {
            let pairs = (&groups.pairs()[range.clone()], &groups.entries()[range]);
            match (g.wrap, g.sides) {
                (false, Sides::Both) => self.verlet_group::<TAN, UNI, false, true, true>(pairs, dt, out, &mut sum),
                (false, Sides::Row) => self.verlet_group::<TAN, UNI, false, true, false>(pairs, dt, out, &mut sum),
                (false, Sides::Partner) => self.verlet_group::<TAN, UNI, false, false, true>(pairs, dt, out, &mut sum),
                (true, Sides::Both) => self.verlet_group::<TAN, UNI, true, true, true>(pairs, dt, out, &mut sum),
                (true, Sides::Row) => self.verlet_group::<TAN, UNI, true, true, false>(pairs, dt, out, &mut sum),
                (true, Sides::Partner) => self.verlet_group::<TAN, UNI, true, false, true>(pairs, dt, out, &mut sum),
            }
        }
        for &i in groups.walls(s) {
            self.verlet_walls::<TAN>(i as usize, dt, out, &mut sum);
        }
        // SAFETY: slab s's entry, written by this task only
        unsafe { *out.pass_sums.at(s) = sum };
    }

    /// The pairs `(i, j)` of one group with their list entries: `WRAP`, partners may be in
    /// another periodic image; `I`, `J`: which sides are mobile. Per batch, first the pairs in
    /// touch (a test whose outcome only moves the buffer's end, no branch), then their forces.
    #[inline(never)]
    fn verlet_group<const TAN: bool, const UNI: bool, const WRAP: bool, const I: bool, const J: bool>(
        &self,
        (pairs, entries): (&[[u32; 2]], &[u32]),
        dt: (f64, f64),
        out: &CloseOut,
        sum: &mut ForceSummary,
    ) {
        let (x, d, dom) = (out.x, &self.p.d[..], &self.cfg.domain);
        let reach_uni = self.uniform_d.unwrap_or(0.0);
        // (one diameter: the overlap relative to it by a product)
        let inv_d_uni = 1.0 / reach_uni;
        // SAFETY (the unchecked loads): the pairs were built for these particles (asserted by
        // the caller), so they are particle indices; no other task writes their positions in
        // this phase (the colouring), and this task's drift of them came before
        let separation = |i: usize, j: usize| {
            let (xi, xj) = unsafe { (x.get(i), x.get(j)) };
            let r = if WRAP { min_image(xi, xj, dom.lx, dom.ly) } else { sub(xj, xi) };
            let reach = if UNI { reach_uni } else { unsafe { 0.5 * (d.get_unchecked(i) + d.get_unchecked(j)) } };
            (r, reach)
        };
        let mut touching = [0u16; BATCH];
        for (b, batch) in pairs.chunks(BATCH).enumerate() {
            let mut n = 0;
            for (k, &[i, j]) in batch.iter().enumerate() {
                let (r, reach) = separation(i as usize, j as usize);
                // SAFETY: n ≤ k < BATCH
                unsafe { *touching.get_unchecked_mut(n) = k as u16 };
                n += (dot(r, r) < reach * reach) as usize;
            }
            for &k in &touching[..n] {
                let k = k as usize;
                let [i, j] = batch[k];
                let (i, j) = (i as usize, j as usize);
                let (r, reach) = separation(i, j);
                let e = if self.springs.uniform.is_some() { 0 } else { entries[b * BATCH + k] as usize };
                self.verlet_pair::<TAN, UNI, I, J>(i, j, e, (r, reach, inv_d_uni), dt, out, sum);
            }
        }
    }

    /// Particle `k` as a contact partner with contact radius `r`, at the velocities of `out`.
    #[inline(always)]
    fn body_in(&self, k: usize, r: f64, out: &CloseOut) -> Body {
        // SAFETY: k is a particle of this slab or the next one; velocities and mobilities are
        // written only by the closing phase of the task that owns them, after its rows
        unsafe { Body { r, v: *out.v.at(k), w: *out.w.at(k), slip_mobility: *out.mobility.at(k) } }
    }

    /// The touching pair `i`, `j` (entry `e`) at separation `r`, |r| < `reach`, over a step
    /// `dt` (with its reciprocal): its force and torques into the sums of the mobile sides
    /// (`I`: `i`, `J`: `j`), its overlap into the pass's `sum` (relative to the smaller
    /// diameter; `UNI`: one diameter for all, its reciprocal `inv_d_uni`).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn verlet_pair<const TAN: bool, const UNI: bool, const I: bool, const J: bool>(
        &self,
        i: usize,
        j: usize,
        e: usize,
        (r, reach, inv_d_uni): (V3, f64, f64),
        dt: (f64, f64),
        out: &CloseOut,
        sum: &mut ForceSummary,
    ) {
        let d = &self.p.d;
        // SAFETY: i and j are particles (listed pairs; asserted by `verlet_slab_of`)
        // (one diameter: the sum of the radii, so that the two sides' torques are one product)
        let (di, dj) = if UNI { (reach, reach) } else { unsafe { (*d.get_unchecked(i), *d.get_unchecked(j)) } };
        let (ri, rj) = (0.5 * di, 0.5 * dj);
        let dist = dot(r, r).sqrt();
        let roll = || (self.i_red(i, j), di * dj / (2.0 * (di + dj)));
        let bodies = || (self.body_in(i, ri, out), self.body_in(j, rj, out));
        // (a group with one fixed side: the spring for a fixed partner)
        let spring = self.spring_of(e, !(I && J));
        let c = self.law.force::<TAN>(r, dist, reach - dist, spring, roll, bodies, dt);
        let ov = if UNI { (reach - dist) * inv_d_uni } else { (reach - dist) / di.min(dj) };
        sum.max_overlap = max(sum.max_overlap, ov);
        if ov > self.cfg.max_overlap {
            I.then(|| sum.overlap(i, ov, self.cfg.max_overlap));
            J.then(|| sum.overlap(j, ov, self.cfg.max_overlap));
        }
        // SAFETY: i and j are particles of this slab or the next one (the colouring)
        unsafe {
            if I {
                add_contact(out.forces.at(i), c.force);
                if TAN {
                    let t = out.torques.at(i);
                    *t = add(*t, c.torque_i);
                }
            }
            if J {
                add_contact(out.forces.at(j), scale(c.force, -1.0));
                if TAN {
                    let t = out.torques.at(j);
                    *t = add(*t, c.torque_j);
                }
            }
        }
    }

    /// The walls touching the mobile particle `i`, into its sums.
    #[inline(never)]
    fn verlet_walls<const TAN: bool>(&self, i: usize, dt: (f64, f64), out: &CloseOut, sum: &mut ForceSummary) {
        let dom = &self.cfg.domain;
        // SAFETY: i is a particle of this slab: no other task writes it in this phase (this
        // task's drift came before)
        let (ri, zi) = (0.5 * self.p.d[i], unsafe { out.x.get(i)[2] });
        let wall = Body { r: 0.0, v: [0.0; 3], w: [0.0; 3], slip_mobility: 0.0 };
        let roll = || (self.inertia[i], ri);
        for w in [dom.z0 - zi, dom.z1 - zi] {
            let dist = w.abs();
            if dist < ri {
                let bodies = || (self.body_in(i, ri, out), wall);
                let c = self.law.force::<TAN>([0.0, 0.0, w], dist, ri - dist, self.wall_spring(i), roll, bodies, dt);
                sum.overlap(i, (ri - dist) / self.p.d[i], self.cfg.max_overlap);
                // SAFETY: i is a particle of this slab (the colouring)
                unsafe {
                    add_contact(out.forces.at(i), c.force);
                    if TAN {
                        let t = out.torques.at(i);
                        *t = add(*t, c.torque_i);
                    }
                }
            }
        }
    }
}
