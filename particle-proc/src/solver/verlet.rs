//! The pair pass of the velocity-Verlet scheme ([`Scheme::Verlet`](crate::params::Scheme)).
//!
//! Per step `Δt`: `v_{n+½} = v_n + ½Δt a_n`, `x_{n+1} = x_n + Δt v_{n+½}` (the drift of
//! [`Dem`]), then one coloured pass over the listed pairs and the walls evaluates the contact
//! forces and torques at `(x_{n+1}, v_{n+½})` ([`ContactLaw::force`]), and the closing phase
//! gives `a_{n+1}` and `v_{n+1} = v_{n+½} + ½Δt a_{n+1}` (the same for ω). This is LAMMPS'
//! `fix nve/sphere` with a granular pair style; its error at a contact's onset and release
//! is first order in Δt (the restitution rows of `verify` measure it).
//!
//! [`ContactLaw::force`]: crate::contact::ContactLaw::force

use super::{CloseOut, Dem};
use crate::contact::{Body, ContactSum, PairForce};
use crate::neighbor::min_image;
use crate::vec3::*;
use std::ops::Range;

/// The contact sums of one row particle, gathered locally and added to its entry once.
#[derive(Default)]
struct RowSum {
    force: V3,
    torque: V3,
    n_contacts: u32,
    max_overlap: f64,
}

impl RowSum {
    #[inline(always)]
    fn add(&mut self, c: &PairForce, ov: f64) {
        self.force = add(self.force, c.force);
        self.torque = add(self.torque, c.torque_i);
        self.n_contacts += 1;
        self.max_overlap = max(self.max_overlap, ov);
    }

    /// Into the particle's entry (which the rows of other particles add to as well).
    #[inline(always)]
    fn store<const TAN: bool>(&self, i: usize, out: &CloseOut) {
        // SAFETY: i is a particle of this slab (the colouring)
        let (a, t) = unsafe { (out.acc.at(i), out.turns.at(i)) };
        add_contacts(a, self.force, self.n_contacts, self.max_overlap);
        if TAN {
            t.torque = add(t.torque, self.torque);
        }
    }
}

#[inline(always)]
fn add_contacts(a: &mut ContactSum, f: V3, n: u32, ov: f64) {
    a.force = add(a.force, f);
    a.n_contacts += n;
    a.max_overlap = max(a.max_overlap, ov);
}

impl Dem {
    /// The Verlet pass over the rows of slab `s` (run by the closing phases of
    /// [`Dem::close_step`]): the forces and torques of every touching listed pair and wall at
    /// the current positions and (half-step) velocities into the sums of `out`.
    pub(super) fn verlet_rows(&self, s: usize, dt: f64, out: &CloseOut) {
        let dt = (dt, 1.0 / dt);
        match (self.law.tangential || self.law.rolling_on, self.uniform_d.is_some()) {
            (true, true) => self.verlet_rows_of::<true, true>(s, dt, out),
            (true, false) => self.verlet_rows_of::<true, false>(s, dt, out),
            (false, true) => self.verlet_rows_of::<false, true>(s, dt, out),
            (false, false) => self.verlet_rows_of::<false, false>(s, dt, out),
        }
    }

    /// `TAN`: the law has tangential or rolling terms; `UNI`: one diameter for all.
    #[inline(always)]
    fn verlet_rows_of<const TAN: bool, const UNI: bool>(&self, s: usize, dt: (f64, f64), out: &CloseOut) {
        let (p, nl) = (&self.p, &self.nl);
        // the list's entries index these arrays (`Dem::verlet_scan`, `Dem::verlet_pair`)
        assert!(nl.built_for(p.len()) && [p.x.len(), p.d.len(), p.fixed.len()].iter().all(|&l| l == p.len()));
        let rows = nl.rows(s);
        let starts = &nl.row_starts()[rows.start..rows.end + 1];
        let kinds = nl.kinds(rows.clone());
        for ((&i, w), kind) in nl.order()[rows].iter().zip(starts.windows(2)).zip(kinds) {
            let (i, row) = (i as usize, w[0] as usize..w[1] as usize);
            let mut sum = RowSum::default();
            let fixed = p.fixed[i];
            if !fixed && kind.near_wall {
                self.verlet_walls::<TAN>(i, dt, out, &mut sum);
            }
            if kind.interior {
                self.verlet_scan::<TAN, UNI, false>(i, row, dt, out, &mut sum);
            } else {
                self.verlet_scan::<TAN, UNI, true>(i, row, dt, out, &mut sum);
            }
            if !fixed {
                sum.store::<TAN>(i, out);
            }
        }
    }

    /// The entries `row` of particle `i`; `WRAP`: partners may be in another periodic image.
    #[inline(always)]
    fn verlet_scan<const TAN: bool, const UNI: bool, const WRAP: bool>(
        &self,
        i: usize,
        row: Range<usize>,
        dt: (f64, f64),
        out: &CloseOut,
        sum: &mut RowSum,
    ) {
        let (x, d, dom) = (&self.p.x[..], &self.p.d[..], &self.cfg.domain);
        let (xi, ri) = (x[i], 0.5 * d[i]);
        let list = &self.nl.list()[row.clone()];
        let reach_uni = self.uniform_d.unwrap_or(0.0);
        for (e, &j) in row.zip(list) {
            let j = j as usize;
            // SAFETY: the list was built for these particles (asserted by the caller), so its
            // entries are particle indices
            let (xj, dj) = unsafe { (*x.get_unchecked(j), if UNI { 0.0 } else { *d.get_unchecked(j) }) };
            let reach = if UNI { reach_uni } else { ri + 0.5 * dj };
            let r = if WRAP { min_image(xi, xj, dom.lx, dom.ly) } else { sub(xj, xi) };
            let r2 = dot(r, r);
            if r2 < reach * reach {
                let [rx, ry, rz] = r;
                self.verlet_pair::<TAN>(i, j, e, rx, ry, rz, r2.sqrt(), reach, dt.0, dt.1, out, sum);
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

    /// The touching pair `i`, `j` (entry `e`) at separation `r = (rx, ry, rz)`, `dist` =
    /// |r| < `reach`, over a step `dt` (reciprocal `inv_dt`): its force and torques into `i`'s
    /// row sum and `j`'s entry. The numbers come one by one, passed in registers (an array
    /// would be written to the stack for every entry of the scan).
    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn verlet_pair<const TAN: bool>(
        &self,
        i: usize,
        j: usize,
        e: usize,
        rx: f64,
        ry: f64,
        rz: f64,
        dist: f64,
        reach: f64,
        dt: f64,
        inv_dt: f64,
        out: &CloseOut,
        sum: &mut RowSum,
    ) {
        let (d, fixed) = (&self.p.d, &self.p.fixed);
        // SAFETY: i and j are particles (listed partners; asserted by `verlet_rows_of`)
        let (di, dj, fixed_j) = unsafe { (*d.get_unchecked(i), *d.get_unchecked(j), *fixed.get_unchecked(j)) };
        let (ri, rj) = (0.5 * di, 0.5 * dj);
        let roll = || (self.i_red(i, j), di * dj / (2.0 * (di + dj)));
        let bodies = || (self.body_in(i, ri, out), self.body_in(j, rj, out));
        let r = [rx, ry, rz];
        let c = self.law.force::<TAN>(r, dist, reach - dist, self.pair_spring(e, i, j), roll, bodies, (dt, inv_dt));
        let ov = (reach - dist) / di.min(dj);
        sum.add(&c, ov);
        if fixed_j {
            return;
        }
        // SAFETY: j is a particle of this slab or the next one (the colouring)
        let (a, t) = unsafe { (out.acc.at(j), out.turns.at(j)) };
        add_contacts(a, scale(c.force, -1.0), 1, ov);
        if TAN {
            t.torque = add(t.torque, c.torque_j);
        }
    }

    /// The walls touching the mobile particle `i`, into its row sum.
    #[inline(never)]
    fn verlet_walls<const TAN: bool>(&self, i: usize, dt: (f64, f64), out: &CloseOut, sum: &mut RowSum) {
        let dom = &self.cfg.domain;
        let (ri, zi) = (0.5 * self.p.d[i], self.p.x[i][2]);
        let wall = Body { r: 0.0, v: [0.0; 3], w: [0.0; 3], slip_mobility: 0.0 };
        let roll = || (self.inertia[i], ri);
        for w in [dom.z0 - zi, dom.z1 - zi] {
            let dist = w.abs();
            if dist < ri {
                let bodies = || (self.body_in(i, ri, out), wall);
                let c = self.law.force::<TAN>([0.0, 0.0, w], dist, ri - dist, self.wall_spring(i), roll, bodies, dt);
                sum.add(&c, (ri - dist) / self.p.d[i]);
            }
        }
    }
}
