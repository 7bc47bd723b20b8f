//! The pair pass of the velocity-Verlet scheme ([`Scheme::Verlet`](crate::params::Scheme)).
//!
//! Per step `Δt`: `v_{n+½} = v_n + ½Δt a_n`, `x_{n+1} = x_n + Δt v_{n+½}` (the drift of
//! [`Dem`]), then one coloured pass over the listed pairs (as [`PairGroups`]: per group, a batch
//! of pairs tested for contact without a branch, then the touching ones) and the walls
//! evaluates the contact forces and torques at `(x_{n+1}, v_{n+½})` ([`ContactLaw::force`],
//! [`ContactLaw::rolling_torque`]),
//! and the closing phase
//! gives `a_{n+1}` and `v_{n+1} = v_{n+½} + ½Δt a_{n+1}` (the same for ω). This is LAMMPS'
//! `fix nve/sphere` with a granular pair style; its error at a contact's onset and release
//! is first order in Δt (the restitution rows of `verify` measure it).
//!
//! [`ContactLaw::force`]: crate::contact::ContactLaw::force
//! [`ContactLaw::rolling_torque`]: crate::contact::ContactLaw::rolling_torque
//! [`PairGroups`]: crate::neighbor::PairGroups

use super::{CloseOut, Dem, ForceSummary};
use crate::contact::{ForceSum, Touch, TouchForce};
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
            let sum = &mut sum;
            match (g.wrap, g.sides) {
                (false, Sides::Both) => self.verlet_group::<TAN, UNI, false, true, true>(pairs, dt, out, sum),
                (false, Sides::Row) => self.verlet_group::<TAN, UNI, false, true, false>(pairs, dt, out, sum),
                (false, Sides::Partner) => self.verlet_group::<TAN, UNI, false, false, true>(pairs, dt, out, sum),
                (true, Sides::Both) => self.verlet_group::<TAN, UNI, true, true, true>(pairs, dt, out, sum),
                (true, Sides::Row) => self.verlet_group::<TAN, UNI, true, true, false>(pairs, dt, out, sum),
                (true, Sides::Partner) => self.verlet_group::<TAN, UNI, true, false, true>(pairs, dt, out, sum),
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
    /// touch (a test whose outcome only moves the buffer's end, no branch), then their forces:
    /// each pair's [`Touch`], the law, the results added to the sums.
    #[inline(never)]
    fn verlet_group<const TAN: bool, const UNI: bool, const WRAP: bool, const I: bool, const J: bool>(
        &self,
        (pairs, entries): (&[[u32; 2]], &[u32]),
        dt: (f64, f64),
        out: &CloseOut,
        sum: &mut ForceSummary,
    ) {
        let (x, d, dom) = (out.x, &self.p.d[..], &self.cfg.bounds);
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
        let (uniform_springs, rolling) = (self.springs.uniform.is_some(), self.law.rolling_on);
        for (b, batch) in pairs.chunks(BATCH).enumerate() {
            let mut n = 0;
            for (k, &[i, j]) in batch.iter().enumerate() {
                let (r, reach) = separation(i as usize, j as usize);
                // SAFETY: n ≤ k < BATCH
                unsafe { *touching.get_unchecked_mut(n) = k as u16 };
                n += (dot(r, r) < reach * reach) as usize;
            }
            let pair = |k: u16| {
                let [i, j] = batch[k as usize];
                let e = if uniform_springs { 0 } else { entries[b * BATCH + k as usize] as usize };
                (i as usize, j as usize, e)
            };
            for &k in &touching[..n] {
                let (i, j, e) = pair(k);
                let t = self.touch_of::<TAN, UNI, I, J>(i, j, e, separation(i, j), out);
                let c = self.law.force::<TAN>(&t, dt.0);
                let roll = if TAN && rolling { self.law.rolling_torque(&t, c.f_n, dt.1) } else { [0.0; 3] };
                self.add_pair::<TAN, UNI, I, J>((i, j), &c, roll, (reach_uni, inv_d_uni), out, sum);
            }
        }
    }

    /// The radii of the touching pair `i`, `j` (`UNI`: half the one diameter `reach`).
    #[inline(always)]
    fn radii<const UNI: bool>(&self, i: usize, j: usize, reach: f64) -> (f64, f64) {
        if UNI {
            (0.5 * reach, 0.5 * reach)
        } else {
            // SAFETY: i and j are particles (listed pairs; asserted by `verlet_slab_of`)
            unsafe { (0.5 * *self.p.d.get_unchecked(i), 0.5 * *self.p.d.get_unchecked(j)) }
        }
    }

    /// The touching pair `i`, `j` (entry `e`) at separation `r`, |r| < `reach`, as the law
    /// reads it, at the velocities of `out`; `TAN`, `UNI`, `I`, `J` as for
    /// [`Dem::verlet_group`].
    #[inline(always)]
    fn touch_of<const TAN: bool, const UNI: bool, const I: bool, const J: bool>(
        &self,
        i: usize,
        j: usize,
        e: usize,
        (r, reach): (V3, f64),
        out: &CloseOut,
    ) -> Touch {
        // SAFETY: i and j are particles of this slab or the next one: their velocities and
        // mobilities are written only by the closing phase of the task that owns them, after
        // its rows
        let (vi, vj) = unsafe { (out.v.get(i), out.v.get(j)) };
        // (a group with one fixed side: the spring for a fixed partner)
        let mut t = Touch { r, reach, dv: sub(vi, vj), spring: self.spring_of(e, !(I && J)), ..Default::default() };
        if TAN {
            let (ri, rj) = self.radii::<UNI>(i, j, reach);
            // SAFETY: as above
            let (wi, wj, mi, mj) = unsafe { (out.w.get(i), out.w.get(j), out.mobility.get(i), out.mobility.get(j)) };
            (t.ws, t.mobility) = (add(scale(wi, ri), scale(wj, rj)), mi + mj);
            if self.law.rolling_on {
                (t.wd, t.i_red, t.r_roll) = (sub(wi, wj), self.i_red(i, j), ri * rj / (ri + rj));
            }
        }
        t
    }

    /// The contact `c` (with rolling torque `roll` on `i`) of the pair `i`, `j`: its force and
    /// torques into the sums of the mobile sides (`I`: `i`, `J`: `j`), its overlap into the
    /// pass's `sum` (relative to the smaller diameter; `UNI`: one diameter for all, `uni` = it
    /// and its reciprocal).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn add_pair<const TAN: bool, const UNI: bool, const I: bool, const J: bool>(
        &self,
        (i, j): (usize, usize),
        c: &TouchForce,
        roll: V3,
        (d_uni, inv_d_uni): (f64, f64),
        out: &CloseOut,
        sum: &mut ForceSummary,
    ) {
        let (force, d) = (c.force, c.overlap);
        let (ri, rj) = self.radii::<UNI>(i, j, d_uni);
        let ov = if UNI { d * inv_d_uni } else { 0.5 * d / ri.min(rj) };
        sum.max_overlap = max(sum.max_overlap, ov);
        if ov > self.cfg.max_overlap {
            I.then(|| sum.overlap(i, ov, self.cfg.max_overlap));
            J.then(|| sum.overlap(j, ov, self.cfg.max_overlap));
        }
        let turn = c.turn;
        // SAFETY: i and j are particles of this slab or the next one (the colouring)
        unsafe {
            if I {
                add_contact(out.forces.at(i), force);
                if TAN {
                    let t = out.torques.at(i);
                    *t = add(*t, axpy(roll, ri, turn));
                }
            }
            if J {
                add_contact(out.forces.at(j), scale(force, -1.0));
                if TAN {
                    let t = out.torques.at(j);
                    *t = add(*t, sub(scale(turn, rj), roll));
                }
            }
        }
    }

    /// The walls touching the mobile particle `i`, into its sums.
    #[inline(never)]
    fn verlet_walls<const TAN: bool>(
        &self,
        i: usize,
        (dt, inv_dt): (f64, f64),
        out: &CloseOut,
        sum: &mut ForceSummary,
    ) {
        let dom = &self.cfg.bounds;
        // SAFETY: i is a particle of this slab: no other task writes it in this phase (this
        // task's drift came before); its velocities and mobility are written only by its
        // closing phase
        let (ri, zi, v, w, mobility) =
            unsafe { (0.5 * self.p.d[i], out.x.get(i)[2], out.v.get(i), out.w.get(i), out.mobility.get(i)) };
        for dz in [dom.z0 - zi, dom.z1 - zi] {
            if dz.abs() < ri {
                let spring = self.wall_spring(i);
                let t = Touch {
                    r: [0.0, 0.0, dz],
                    reach: ri,
                    dv: v,
                    ws: scale(w, ri),
                    wd: w,
                    mobility,
                    spring,
                    i_red: self.inertia[i],
                    r_roll: ri,
                };
                let c = self.law.force::<TAN>(&t, dt);
                sum.overlap(i, c.overlap / self.p.d[i], self.cfg.max_overlap);
                // SAFETY: i is a particle of this slab (the colouring)
                unsafe {
                    add_contact(out.forces.at(i), c.force);
                    if TAN {
                        let roll =
                            if self.law.rolling_on { self.law.rolling_torque(&t, c.f_n, inv_dt) } else { [0.0; 3] };
                        let tq = out.torques.at(i);
                        *tq = add(*tq, axpy(roll, ri, c.turn));
                    }
                }
            }
        }
    }
}
