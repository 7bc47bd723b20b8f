//! The DEM solver: eqs. 5–7 integrated with a second-order scheme.
//!
//! Per step `Δt` (positions x, velocities v, angular velocities ω, instantaneous accelerations
//! a, α from the end of the previous step):
//! 1. `x_{n+1} = x_n + Δt v_n + ½Δt² a_n`, predictors `v* = v_n + Δt a_n`, `ω* = ω_n + Δt α_n`;
//! 2. contacts over the step: impulse `J` and angular impulse `L` (see [`crate::contact`]),
//!    the hydrodynamic force at `(x_{n+1}, v*)` (trapezoid with the one at `n`);
//! 3. `v_{n+1} = v_n + [J + ½Δt (F_h,n + F_h,n+1) + Δt F_b]/m_eff`, the same for ω with `I_p`;
//! 4. `a_{n+1}`, `α_{n+1}` from the instantaneous forces at `(x_{n+1}, v_{n+1})`, with the
//!    onset force of pairs that will touch within the next step.
//!
//! Without velocity-dependent forces this is velocity Verlet; the contact impulses stay
//! second order through contact onset and release, and the contact constants are matched to
//! Δt so that a contact's decay and phase per step are exact ([`crate::contact::Spring`]).
//! The order is measured in `verify` (restitution vs steps per contact, Stokes settling
//! transient vs Δt). This is the default `time.scheme = Scheme::Impulse`; `Scheme::Verlet` (dry models
//! only) replaces steps 2–4 by one pass of point-sampled contact forces at the half-step
//! velocities and two half kicks (the `verlet` module): first order at contact onset and
//! release, one pair pass instead of two.
//!
//! Each pair is evaluated once and added to both particles in the slab-coloured passes of
//! [`crate::neighbor`], so every particle sums its contacts in an order fixed by the list and
//! 1 and N threads give bit-identical trajectories; reductions are exact (integer sums,
//! maxima, lowest indices).

use crate::contact::{Body, ContactLaw, ContactSum, ForceSum, Pair, PairImpulse, Spring, TurnSum, damping_ratio};
use crate::coupling::{BedSurface, interpolate, interpolate_vec, locate};
use crate::error::{DemError, StepError};
use crate::hydro::{C_M, Hydro, HydroForce, Sample};
use crate::neighbor::{NeighborList, min_image};
use crate::params::{Bounds, Config, Scheme, volume};
use crate::particles::Particles;
use crate::vec3::*;
use rayon::prelude::*;
use schemas::{CouplingGrid, Field, FieldsRef};

mod verlet;

/// Where the fluid quantities at the particles come from.
#[derive(Debug)]
pub enum FluidSource<'a> {
    /// No fluid (dry granular scene): hydrodynamic terms must be off.
    None,
    /// Fluid at rest everywhere; δ is the gap to the bottom wall.
    Quiescent,
    /// Fields on the coupling grid.
    Grid(GridFluid<'a>),
}

/// Fluid fields on the coupling grid plus what the particle side derived from its own φ.
#[derive(Debug)]
pub struct GridFluid<'a> {
    pub grid: &'a CouplingGrid,
    pub fields: FieldsRef<'a>,
    /// Deposited φ (needed by F_d1).
    pub phi: Option<&'a [f64]>,
    /// Bed surface (needed by F_d2 and lift).
    pub bed: Option<&'a BedSurface>,
}

/// The constants of one particle that its velocity updates read together: reciprocal
/// translational inertia 1/((β + C_m) V_p) (C_m only with added mass), reciprocal rotational
/// inertia 1/I_p, body force (its z component) and [`inv_slip_mass`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Inertia {
    inv_mass: f64,
    inv_inertia: f64,
    body: f64,
    inv_slip_mass: f64,
}

/// Accelerations a, α of one particle at the end of the last step (for the next drift).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Motion {
    acc: V3,
    alpha: V3,
}

/// The [`Motion`] of every particle, a and α in arrays of their own: α is read and written
/// only with rotation (a step then moves 48 bytes less per particle without it).
#[derive(Debug, Clone, Default)]
struct Motions {
    acc: Vec<V3>,
    alpha: Vec<V3>,
}

impl Motions {
    fn zeros(n: usize) -> Self {
        Self { acc: vec![[0.0; 3]; n], alpha: vec![[0.0; 3]; n] }
    }

    fn get(&self, i: usize) -> Motion {
        Motion { acc: self.acc[i], alpha: self.alpha[i] }
    }

    fn set(&mut self, i: usize, m: Motion) {
        (self.acc[i], self.alpha[i]) = (m.acc, m.alpha);
    }
}

/// Forces of one particle kept for the hydrodynamic terms, maintained only when one is on
/// (zero otherwise): instantaneous contact force and torque, hydrodynamic force, torque and
/// feedback part, all at the end of the last step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct HydroState {
    fc: V3,
    tc: V3,
    fh: V3,
    th: V3,
    ffb: V3,
    /// Feedback impulse accumulated since the last [`Dem::take_feedback`].
    fb_impulse: V3,
}

/// Counters of the last step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepStats {
    pub contacts: u64,
    /// Largest overlap relative to the smaller diameter of the pair.
    pub max_overlap: f64,
    pub torque_held: u64,
    pub neighbor_builds: u64,
    /// The step's drift ran inside the Verlet pass (see [`Dem::step`]).
    pub drift_in_pass: bool,
}

/// Accumulated wall time per phase of [`Dem::step`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timings {
    pub neighbors: std::time::Duration,
    /// Both contact passes (impulses, then the forces for the next drift).
    pub contacts: std::time::Duration,
    pub hydro: std::time::Duration,
    /// Drift, velocity update, accelerations and checks (a drift inside the Verlet pass is
    /// counted under `contacts`, with the closing phase).
    pub integrate: std::time::Duration,
}

/// Spring and dashpot constants of every contact, matched to the step length (see
/// [`Spring::matched`]); recomputed when the step length or the neighbour list changes.
#[derive(Debug, Clone, Default)]
struct Springs {
    dt: f64,
    builds: u64,
    /// Mobile particles of one mass: mobile pairs, pairs with a fixed particle and walls.
    uniform: Option<[Spring; 3]>,
    /// Otherwise per neighbour-list entry, and per particle for the walls.
    entry: Vec<Spring>,
    wall: Vec<Spring>,
}

/// Shared write access to per-particle (or per-entry) data in the slab-coloured passes.
struct Shared<T> {
    ptr: *mut T,
    len: usize,
}

// A copy is another handle on the same data (a loop takes one into a local, so that the
// compiler need not reload the pointer after each store through another).
impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Shared<T> {}

// SAFETY: the coloured passes give every element one writer at a time (see `at`).
unsafe impl<T: Send> Send for Shared<T> {}
unsafe impl<T: Send> Sync for Shared<T> {}

impl<T> Shared<T> {
    fn new(v: &mut [T]) -> Self {
        Self { ptr: v.as_mut_ptr(), len: v.len() }
    }

    /// # Safety
    /// `i` is in bounds (a particle, entry or slab index of the data it was made from), and no
    /// other reference to element `i` may be live: the caller runs in one slab's task of
    /// [`NeighborList::coloured`] and touches only particles of its own and the next slab, or
    /// entries of its own rows.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    unsafe fn at(&self, i: usize) -> &mut T {
        debug_assert!(i < self.len);
        // SAFETY: in bounds and exclusive by the caller's contract
        unsafe { &mut *self.ptr.add(i) }
    }

    /// Element `i` by value.
    ///
    /// # Safety
    /// As [`Shared::at`].
    #[inline(always)]
    unsafe fn get(&self, i: usize) -> T
    where
        T: Copy,
    {
        debug_assert!(i < self.len);
        // SAFETY: in bounds and without a concurrent writer by the caller's contract
        unsafe { *self.ptr.add(i) }
    }

    /// # Safety
    /// As [`Shared::at`], for every element of `r`.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice(&self, r: std::ops::Range<usize>) -> &mut [T] {
        assert!(r.start <= r.end && r.end <= self.len);
        // SAFETY: in bounds; exclusive by the caller's contract
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(r.start), r.end - r.start) }
    }
}

/// Where the impulse pass writes: the gaps of its rows, the contact sums, and per slab the
/// candidates of the force pass (row particle, entry or [`WALLS`]).
struct ImpulseOut {
    gaps: Shared<f64>,
    acc: Shared<ContactSum>,
    turn: Shared<TurnSum>,
    cands: Shared<Vec<(u32, u32)>>,
}

/// Where the closing passes of a step write ([`Dem::close_step`]): particle data by the
/// colouring, per-slab results by the slab's task.
struct CloseOut {
    /// Positions: read by the pair passes, written by the Verlet scheme's drift in phase 0
    /// when it runs inside the pass ([`Dem::drift_slab`]).
    x: Shared<V3>,
    v: Shared<V3>,
    w: Shared<V3>,
    hstate: Shared<HydroState>,
    acc: Shared<ContactSum>,
    /// The Verlet scheme's sums instead of `acc`.
    forces: Shared<ForceSum>,
    turns: Shared<TurnSum>,
    /// The Verlet scheme's torque sums instead of `turns`.
    torques: Shared<V3>,
    acc_lin: Shared<V3>,
    acc_ang: Shared<V3>,
    n_contacts: Shared<u32>,
    mobility: Shared<f64>,
    /// Per slab: largest squared speed, lowest-numbered non-finite velocity, the step's sums.
    v2: Shared<f64>,
    bad: Shared<Option<usize>>,
    sums: Shared<ForceSummary>,
    /// Per slab, the Verlet pass's overlaps (its task's pairs and walls).
    pass_sums: Shared<ForceSummary>,
    /// Per slab, with the Verlet scheme: the largest squared displacement the next drift will
    /// make, and that of a drift inside the pass with its lowest-numbered particle outside the domain.
    next2: Shared<f64>,
    drift: Shared<Drifted>,
}

/// The step's largest speed, lowest-numbered non-finite velocity and sums.
#[derive(Debug, Clone, Copy, Default)]
struct StepSummary {
    v_max: f64,
    bad: Option<usize>,
    forces: ForceSummary,
    /// Verlet: the largest displacement of the next drift (at this step's length).
    next_move: f64,
    /// A drift inside the pass: its lowest-numbered particle outside the domain, largest squared
    /// displacement.
    drift: Drifted,
}

/// Candidate entry standing for the walls of its particle.
const WALLS: u32 = u32::MAX;

/// Per-step buffers, kept between steps so that a step allocates nothing.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Contact sums per particle: of the impulse scheme, or of the Verlet scheme (`forces`);
    /// the other is empty.
    contacts: Vec<ContactSum>,
    forces: Vec<ForceSum>,
    /// Their angular part (written only by laws with tangential or rolling terms), of the
    /// impulse scheme or of the Verlet scheme (`torques`); the other is empty.
    turns: Vec<TurnSum>,
    torques: Vec<V3>,
    /// Candidates of the force pass per slab, recorded by the impulse pass.
    cands: Vec<Vec<(u32, u32)>>,
    /// Per slab: largest squared speed, lowest-numbered non-finite velocity and sums of the
    /// closing passes.
    slab_v2: Vec<f64>,
    slab_bad: Vec<Option<usize>>,
    slab_sums: Vec<ForceSummary>,
    /// Per slab: the overlaps of the Verlet pass, the largest squared displacement of the
    /// next drift, and a drift inside the pass's lowest-numbered particle outside and largest squared
    /// displacement ([`CloseOut`]).
    pass_sums: Vec<ForceSummary>,
    slab_next2: Vec<f64>,
    slab_drift: Vec<Drifted>,
    /// Hydrodynamic terms at the end of the step (all zero without hydrodynamics).
    hydro: Vec<HydroForce>,
}

/// What the force pass of a step found: the step's counters and the lowest-numbered particle
/// above the overlap limit. All exact reductions (sums of integers, maxima, lowest index), so
/// they do not depend on the thread count.
#[derive(Debug, Clone, Copy, Default)]
struct ForceSummary {
    contacts: u64,
    max_overlap: f64,
    torque_held: u64,
    /// The lowest-numbered particle above `collision.max_overlap` and its overlap.
    first_over: Option<(usize, f64)>,
}

pub struct Dem {
    pub cfg: Config,
    /// The particles, readable through [`Dem::particles`]: only the solver changes them, so
    /// that their arrays keep one length and x, y stay in `[0, l_x) × [0, l_y)` (the pair
    /// passes rely on both).
    p: Particles,
    law: ContactLaw,
    hydro: Hydro,
    nl: NeighborList,
    /// `|r|² − reach²` of every listed pair at the end of the last step (the start of the
    /// next), so that a pair apart at both ends of a step costs one distance; written by the
    /// row's owner only. `gap_builds` is the list build it belongs to.
    gaps: Vec<f64>,
    gap_builds: u64,
    springs: Springs,
    scratch: Scratch,
    /// The solver's threads; a step runs inside it as one job (each hand-over from the caller's
    /// thread wakes the pool: tens of µs on a virtual machine).
    pool: std::sync::Arc<rayon::ThreadPool>,
    /// Per particle: the constants the velocity updates read ([`Inertia`]), the physical mass
    /// β V_p and the rotational inertia I_p.
    kin: Vec<Inertia>,
    mass_phys: Vec<f64>,
    inertia: Vec<f64>,
    /// The diameter when all particles have one (the pair loops then need no diameters).
    uniform_d: Option<f64>,
    motion: Motions,
    hstate: Vec<HydroState>,
    /// Touching contacts of each particle at the end of the last step.
    n_contacts: Vec<u32>,
    /// Slip mobility n_contacts / m_t of each particle (0 when fixed), see [`Body`]; kept only
    /// with tangential or rolling terms (their slip update alone reads it).
    mobility: Vec<f64>,
    x_old: Vec<V3>,
    v_pred: Vec<V3>,
    w_pred: Vec<V3>,
    /// Impulse scheme with the tangential law: each particle's velocity and angular velocity
    /// at the middle of the step under every term but the tangential ones (docs/physics.md
    /// D20), the slip that eq. 35's trapezoidal update reads ([`Dem::free_midpoints`]);
    /// empty otherwise. `normal_sums`: the step's normal contact impulses per particle.
    mid: Vec<(V3, V3)>,
    normal_sums: Vec<V3>,
    primed: bool,
    /// The largest displacement of a particle in the last drift (guesses the next one's).
    last_move: f64,
    /// Verlet: the step length of the last step and the largest displacement the next drift
    /// makes at that length (`None` before a first step, after priming or a restore).
    next_move: Option<(f64, f64)>,
    /// Largest speed of a mobile particle after the last velocity update.
    v_max: f64,
    /// The impulse pass records the force pass's candidates for speeds up to this factor times
    /// the last `v_max` (2; 0 makes every force pass scan all rows).
    candidate_speed_factor: f64,
    /// Verlet without hydrodynamic terms: drift inside the pass where the motion bounds allow
    /// (true; false drifts in a pass of its own every step).
    drift_in_pass: bool,
    pub time: f64,
    pub steps: u64,
    pub stats: StepStats,
    /// Wall time spent per phase since construction (cost split for the benchmark).
    pub timings: Timings,
    /// Time-accumulated torque-held count (Re_r ≥ 100).
    pub torque_held_total: u64,
}

impl std::fmt::Debug for Dem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dem").field("n", &self.p.len()).field("time", &self.time).field("steps", &self.steps).finish()
    }
}

const CHUNK: usize = 256;

/// The reciprocal 1/m_t of a particle's slip mass m_t = m/(1 + m r²/I) (m without
/// rotation); 0 when fixed, so that its slip mobility n_contacts / m_t is 0.
fn inv_slip_mass(fixed: bool, rotation: bool, m: f64, inertia: f64, r: f64) -> f64 {
    match (fixed, rotation) {
        (true, _) => 0.0,
        (false, true) => (1.0 + m * r * r / inertia) / m,
        (false, false) => 1.0 / m,
    }
}

/// n_contacts / m_t (see [`Body`]), from 1/m_t.
#[inline(always)]
fn slip_mobility(n_contacts: u32, inv_slip_mass: f64) -> f64 {
    n_contacts.max(1) as f64 * inv_slip_mass
}

impl ForceSummary {
    /// Adds particle `i`'s sums (`limit`: `collision.max_overlap`).
    #[inline(always)]
    fn add(&mut self, i: usize, c: &ContactSum, limit: f64) {
        self.contacts += c.n_contacts as u64;
        self.overlap(i, c.max_overlap, limit);
    }

    /// Counts an overlap `ov` of particle `i` (relative; `limit`: `collision.max_overlap`).
    #[inline(always)]
    fn overlap(&mut self, i: usize, ov: f64, limit: f64) {
        self.max_overlap = max(self.max_overlap, ov);
        if ov > limit {
            self.first_over = worst(self.first_over, Some((i, ov)));
        }
    }

    /// The sums of two parts (exact: integer sums, maxima, the lowest index).
    fn merge(a: Self, b: Self) -> Self {
        Self {
            contacts: a.contacts + b.contacts,
            max_overlap: a.max_overlap.max(b.max_overlap),
            torque_held: a.torque_held + b.torque_held,
            first_over: worst(a.first_over, b.first_over),
        }
    }
}

/// Of two particles above the overlap limit, the one of smaller index, with the larger of the
/// overlaps when both are one particle (the contacts of a particle may be counted in parts):
/// an order-free reduction.
fn worst(a: Option<(usize, f64)>, b: Option<(usize, f64)>) -> Option<(usize, f64)> {
    match (a, b) {
        (Some(a), Some(b)) if a.0 == b.0 => Some((a.0, a.1.max(b.1))),
        (Some(a), Some(b)) => Some(if a.0 < b.0 { a } else { b }),
        _ => a.or(b),
    }
}

/// The lowest index of the particles noted as failing a check (`usize::MAX`: none), kept
/// without a branch; an order-free reduction.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Lowest(usize);

impl Default for Lowest {
    fn default() -> Self {
        Self(usize::MAX)
    }
}

impl Lowest {
    #[inline(always)]
    fn note(&mut self, i: usize, ok: bool) {
        self.0 = self.0.min(if ok { usize::MAX } else { i });
    }

    fn get(self) -> Option<usize> {
        (self.0 != usize::MAX).then_some(self.0)
    }

    fn merge(a: Self, b: Self) -> Self {
        Self(a.0.min(b.0))
    }
}

/// Accelerations of one particle under the total force and torque (zero when fixed).
#[inline(always)]
fn accelerations(force: V3, torque: V3, fixed: bool, rotation: bool, k: &Inertia) -> Motion {
    if fixed {
        return Motion::default();
    }
    Motion {
        acc: scale(add(force, [0.0, 0.0, k.body]), k.inv_mass),
        alpha: if rotation { scale(torque, k.inv_inertia) } else { [0.0; 3] },
    }
}

/// A particle's impulse and angular impulse over a step `dt`: the contacts' (`contact`,
/// `turn`), the body force, and the trapezoidal hydrodynamic force and torque from the
/// step's start (`HydroState`) to its end (`HydroForce`) when the model has them.
#[inline(always)]
fn step_impulses(k: &Inertia, hydro: Option<(&HydroState, &HydroForce)>, dt: f64, contact: V3, turn: V3) -> (V3, V3) {
    let imp = add(contact, [0.0, 0.0, k.body * dt]);
    match hydro {
        Some((hs, h)) => (axpy(imp, 0.5 * dt, add(hs.fh, h.force)), axpy(turn, 0.5 * dt, add(hs.th, h.torque))),
        None => (imp, turn),
    }
}

/// What the closing passes do per particle: rotation, hydrodynamic terms, tangential or
/// rolling contact terms.
#[derive(Debug, Clone, Copy)]
struct Flags {
    rotation: bool,
    hydro: bool,
    turning: bool,
}

/// The largest squared speed and the lowest-numbered particle with a non-finite velocity of a
/// slab.
#[derive(Debug, Clone, Copy, Default)]
struct Speeds {
    v2: f64,
    lowest_bad: Lowest,
    /// Verlet: the largest squared displacement of the next drift.
    next2: f64,
}

impl Speeds {
    #[inline(always)]
    fn add(&mut self, i: usize, (v2, finite): (f64, bool)) {
        self.v2 = max(self.v2, v2); // a NaN is flagged below
        self.lowest_bad.note(i, finite);
    }

    /// # Safety
    /// Slab `sl`'s entries of `out` have no other writer (the slab's task).
    unsafe fn store(self, sl: usize, out: &CloseOut) {
        // SAFETY: by the caller's contract
        unsafe { (*out.v2.at(sl), *out.bad.at(sl), *out.next2.at(sl)) = (self.v2, self.lowest_bad.get(), self.next2) };
    }
}

/// Squared speed, and whether it and (with `rotation`) |ω|² are finite: false for a
/// non-finite component, or one beyond ~1e154 (a blow-up either way; both squares are ≥ 0,
/// so their sum is finite exactly when both are, up to an overflow of the sum beyond 1e308).
#[inline(always)]
fn speed_check(v: &V3, w: &V3, rotation: bool) -> (f64, bool) {
    let v2 = dot(*v, *v);
    (v2, if rotation { (v2 + dot(*w, *w)).is_finite() } else { v2.is_finite() })
}

/// The half kick of the Verlet scheme: `v += h a`, and `ω += h α` with `rotation`.
#[inline(always)]
fn half_kick(v: &mut V3, w: &mut V3, m: &Motion, h: f64, rotation: bool) {
    *v = axpy(*v, h, m.acc);
    if rotation {
        *w = axpy(*w, h, m.alpha);
    }
}

/// What a drift (or a part of one) found: the lowest-numbered particle outside the domain or
/// not finite, and the largest squared displacement. Order-free to merge (lowest index,
/// maximum).
#[derive(Debug, Clone, Copy, Default)]
struct Drifted {
    left: Lowest,
    move2: f64,
}

impl Drifted {
    /// Particle `i` moved by `√dx2`, to a position inside the domain or not.
    #[inline(always)]
    fn note(&mut self, i: usize, (dx2, inside): (f64, bool)) {
        self.move2 = max(self.move2, dx2); // (a NaN move is a position outside)
        self.left.note(i, inside);
    }

    fn merge(a: Self, b: Self) -> Self {
        Self { left: Lowest::merge(a.left, b.left), move2: a.move2.max(b.move2) }
    }
}

/// The displacement `Δt v + ½Δt² a` of a drift (one definition: the bound on the next drift's
/// motion computed at the end of a step is its exact value).
#[inline(always)]
fn drift_step(v: V3, a: V3, dt: f64) -> V3 {
    axpy(scale(v, dt), 0.5 * dt * dt, a)
}

/// The drift of one mobile particle: `x += Δt v + ½Δt² a` wrapped into the box, with `VERLET`
/// the opening half kick; returns the squared displacement and whether the new position is
/// finite and inside the domain.
#[inline(always)]
fn drift_particle<const VERLET: bool>(
    (x, v, w): (&mut V3, &mut V3, &mut V3),
    m: &Motion,
    dt: f64,
    dom: &Bounds,
    rotation: bool,
) -> (f64, bool) {
    let dx = drift_step(*v, m.acc, dt);
    let mut xn = add(*x, dx);
    (xn[0], xn[1]) = (wrap(xn[0], dom.lx), wrap(xn[1], dom.ly));
    *x = xn;
    if VERLET {
        half_kick(v, w, m, 0.5 * dt, rotation); // x_{n+1} = x_n + Δt v_{n+½}
    }
    // (wrapped, x and y are in [0, l) or NaN; a non-finite z fails the wall test)
    let xy_finite = !(xn[0] + xn[1]).is_nan();
    (dot(dx, dx), xy_finite & (xn[2] > dom.z0) & (xn[2] < dom.z1))
}

/// The half kick `v += h a`, `ω += h α` (with `ROT`) of the Verlet scheme for particle `i`
/// with its accelerations `m` (nothing with `h = None` or when `fixed`); its squared speed,
/// whether it is finite, and its new velocity (`None` when fixed).
#[inline(always)]
fn kick_particle<const ROT: bool>(
    i: usize,
    fixed: bool,
    h: Option<f64>,
    m: &Motion,
    out: &CloseOut,
) -> ((f64, bool), Option<V3>) {
    if fixed {
        return ((0.0, true), None);
    }
    // SAFETY: particle i of a slab this task finishes (phase 1)
    let (pv, pw) = unsafe { (out.v.at(i), out.w.at(i)) };
    // (in locals: the stores through the handles cannot change them)
    let (mut v, mut w) = (*pv, if ROT { *pw } else { [0.0; 3] });
    if let Some(h) = h {
        half_kick(&mut v, &mut w, m, h, ROT);
        *pv = v;
        if ROT {
            *pw = w;
        }
    }
    (speed_check(&v, &w, ROT), Some(v))
}

/// One chunk of particles (`first..first + x.len()`) of the drift in [`Dem::step`].
struct DriftChunk<'a> {
    first: usize,
    x: &'a mut [V3],
    x_old: &'a mut [V3],
    v_pred: &'a mut [V3],
    w_pred: &'a mut [V3],
    v: &'a mut [V3],
    w: &'a mut [V3],
}

/// What the drift reads besides its chunk; `check`: test the displacement since the list's
/// build.
struct DriftContext<'a> {
    motion: &'a Motions,
    fixed: &'a [bool],
    nl: &'a NeighborList,
    dom: Bounds,
    dt: f64,
    rotation: bool,
    check: bool,
}

impl DriftChunk<'_> {
    /// `x_{n+1} = x_n + Δt v_n + ½Δt² a_n` (wrapped into the box), the start-of-step positions
    /// of the impulse scheme (`!VERLET`), the predictors v*, ω* of the hydrodynamic terms
    /// (`HYDRO`) and the opening half kick of the Verlet scheme. Returns what it found and
    /// whether a particle moved more than half the skin since the build (when checked).
    fn drift<const VERLET: bool, const HYDRO: bool>(self, cx: &DriftContext<'_>) -> (Drifted, bool) {
        // a plain loop with the invariants in locals (a closure call per particle cost tens of
        // instructions)
        let (dom, dt, rotation, check) = (cx.dom, cx.dt, cx.rotation, cx.check);
        let n = self.x.len();
        let part = self.first..self.first + n;
        let (fixed, acc, alpha) = (&cx.fixed[part.clone()], &cx.motion.acc[part.clone()], &cx.motion.alpha[part]);
        // one length for the loop below (no bounds checks in it)
        assert!(self.v.len() == n && self.w.len() == n);
        assert!((VERLET || self.x_old.len() == n) && (!HYDRO || (self.v_pred.len() == n && self.w_pred.len() == n)));
        let (mut res, mut displaced) = (Drifted::default(), false);
        for (k, x) in self.x.iter_mut().enumerate() {
            let i = self.first + k;
            if !VERLET {
                self.x_old[k] = *x; // the impulse pass's start of the step
            }
            if fixed[k] {
                if HYDRO {
                    (self.v_pred[k], self.w_pred[k]) = ([0.0; 3], [0.0; 3]);
                }
                continue;
            }
            let (v, w) = (&mut self.v[k], &mut self.w[k]);
            let m = &Motion { acc: acc[k], alpha: if rotation { alpha[k] } else { [0.0; 3] } };
            if HYDRO {
                self.v_pred[k] = axpy(*v, dt, m.acc);
                self.w_pred[k] = if rotation { axpy(*w, dt, m.alpha) } else { [0.0; 3] };
            }
            res.note(i, drift_particle::<VERLET>((x, v, w), m, dt, &dom, rotation));
            if check {
                displaced |= cx.nl.displaced(i, *x, &dom);
            }
        }
        (res, displaced)
    }
}

/// An empty neighbour list for the scheme of `cfg` (Verlet's pass reads grouped pairs).
fn list_for(cfg: &Config, skin: f64) -> NeighborList {
    let nl = NeighborList::new(skin);
    if cfg.scheme == Scheme::Verlet { nl.with_pair_groups() } else { nl }
}

/// `x` moved back into `[0, l)` (periodic); one shift for the steps of a drift.
#[inline(always)]
fn wrap(x: f64, l: f64) -> f64 {
    let y = if x < 0.0 {
        x + l
    } else if x >= l {
        x - l
    } else {
        return x;
    };
    // rounding can land on l itself; far outside (a non-finite or huge drift): the full remainder
    if (0.0..l).contains(&y) { y } else { wrap_far(y, l) }
}

/// [`wrap`]'s rare case, out of line (inline, the compiler evaluated it for every particle
/// of the drift loops): the remainder by a floor, its rounding at the ends corrected (to 0,
/// the same point within the rounding). Beyond 2⁵² l, where the remainder is not exact (a
/// blow-up), 0; a non-finite position becomes NaN, so the drift stops (its inside test relies
/// on NaN for x and y).
#[cold]
#[inline(never)]
fn wrap_far(y: f64, l: f64) -> f64 {
    if !y.is_finite() {
        return f64::NAN;
    }
    if y.abs() >= 4.5e15 * l {
        return 0.0;
    }
    let r = y - l * (y / l).floor();
    if r < l && r >= 0.0 { r } else { 0.0 }
}

impl Dem {
    /// A solver for `particles` under `cfg`; checks the particles against the domain.
    /// Positions are moved into the periodic box `[0, l_x) × [0, l_y)` (the pair passes rely
    /// on it, see [`RowKind::interior`](crate::neighbor::RowKind::interior)); the particle
    /// arrays must have one length.
    pub fn new(cfg: Config, mut particles: Particles) -> Result<Self, DemError> {
        let n = particles.len();
        let dom = cfg.bounds;
        let p = &particles;
        let lens = [p.v.len(), p.omega.len(), p.d.len(), p.beta.len(), p.fixed.len()];
        if lens.iter().any(|&l| l != n) {
            return Err(DemError::Data(format!(
                "particle arrays of unequal length: x {n}, v, omega, d, beta, fixed {lens:?}"
            )));
        }
        for x in &mut particles.x {
            (x[0], x[1]) = (wrap(x[0], dom.lx), wrap(x[1], dom.ly));
        }
        for i in 0..n {
            let (x, d) = (particles.x[i], particles.d[i]);
            if !(d.is_finite() && d > 0.0) {
                return Err(
                    StepError { index: i, quantity: "d", value: d, message: "diameter must be > 0".into() }.into()
                );
            }
            if !(particles.beta[i].is_finite() && particles.beta[i] > 0.0) {
                let value = particles.beta[i];
                return Err(StepError {
                    index: i,
                    quantity: "beta",
                    value,
                    message: "density ratio must be > 0".into(),
                }
                .into());
            }
            if !(x[2] > dom.z0 && x[2] < dom.z1 && x.iter().all(|c| c.is_finite())) {
                return Err(StepError {
                    index: i,
                    quantity: "z",
                    value: x[2],
                    message: format!("outside ({}, {})", dom.z0, dom.z1),
                }
                .into());
            }
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .build()
            .map_err(|e| DemError::Data(format!("thread pool: {e}")))?;
        let m = cfg.model;
        let law = ContactLaw {
            k: cfg.k_c,
            zeta: damping_ratio(cfg.e_n),
            zeta_wall: damping_ratio(cfg.e_n_wall),
            mu: cfg.mu_c,
            rolling: cfg.rolling,
            tangential: m.tangential,
            rolling_on: m.rolling && m.rotation,
            rotation: m.rotation,
        };
        let hydro = Hydro { model: m, re_tau: cfg.re_tau, g: cfg.g };
        let c_m = if m.added_mass { C_M } else { 0.0 };
        let mass_phys: Vec<f64> = (0..n).map(|i| particles.beta[i] * volume(particles.d[i])).collect();
        let inertia: Vec<f64> =
            (0..n).map(|i| std::f64::consts::PI / 60.0 * particles.beta[i] * particles.d[i].powi(5)).collect();
        let kin = (0..n)
            .map(|i| {
                let (d, beta, fixed) = (particles.d[i], particles.beta[i], particles.fixed[i]);
                Inertia {
                    inv_mass: 1.0 / ((beta + c_m) * volume(d)),
                    inv_inertia: 1.0 / inertia[i],
                    body: if m.body { -cfg.body_force(d, beta) } else { 0.0 },
                    inv_slip_mass: inv_slip_mass(fixed, m.rotation, mass_phys[i], inertia[i], 0.5 * d),
                }
            })
            .collect();
        let skin = cfg.skin * cfg.d_p;
        let verlet = cfg.scheme == Scheme::Verlet;
        let uniform_d = particles.d.first().copied().filter(|d0| particles.d.iter().all(|d| d == d0));
        Ok(Self {
            law,
            hydro,
            nl: list_for(&cfg, skin),
            gaps: Vec::new(),
            gap_builds: 0,
            springs: Springs { dt: f64::NAN, ..Default::default() },
            scratch: Scratch {
                contacts: vec![ContactSum::default(); if verlet { 0 } else { n }],
                forces: vec![ForceSum::default(); if verlet { n } else { 0 }],
                turns: vec![TurnSum::default(); if verlet { 0 } else { n }],
                torques: vec![[0.0; 3]; if verlet { n } else { 0 }],
                cands: Vec::new(),
                slab_v2: Vec::new(),
                slab_bad: Vec::new(),
                slab_sums: Vec::new(),
                pass_sums: Vec::new(),
                slab_next2: Vec::new(),
                slab_drift: Vec::new(),
                hydro: vec![HydroForce::default(); n],
            },
            pool: std::sync::Arc::new(pool),
            kin,
            mass_phys,
            inertia,
            uniform_d,
            motion: Motions::zeros(n),
            hstate: vec![HydroState::default(); n],
            n_contacts: vec![0; n],
            mobility: vec![0.0; n],
            x_old: particles.x.clone(),
            v_pred: particles.v.clone(),
            w_pred: particles.omega.clone(),
            mid: Vec::new(),
            normal_sums: Vec::new(),
            primed: false,
            last_move: 0.0,
            next_move: None,
            v_max: 0.0,
            candidate_speed_factor: 2.0,
            drift_in_pass: true,
            time: 0.0,
            steps: 0,
            stats: StepStats::default(),
            timings: Timings::default(),
            torque_held_total: 0,
            p: particles,
            cfg,
        })
    }

    /// The particles at the current time.
    pub fn particles(&self) -> &Particles {
        &self.p
    }

    /// The particles, giving up the solver.
    pub fn into_particles(self) -> Particles {
        self.p
    }

    /// Pairs in the neighbour list (each once).
    pub fn neighbor_pairs(&self) -> usize {
        self.nl.pairs()
    }

    pub fn threads(&self) -> usize {
        self.cfg.threads
    }

    /// Runs `f` inside this solver's thread pool.
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        self.pool.install(f)
    }

    /// Fluid quantities at particle `i` located at `x`.
    fn sample(&self, fluid: &FluidSource<'_>, i: usize, x: V3) -> Sample {
        let m = &self.cfg.model;
        match fluid {
            FluidSource::None => Sample::default(),
            FluidSource::Quiescent => {
                Sample { delta: x[2] - 0.5 * self.p.d[i] - self.cfg.bounds.z0, ..Default::default() }
            }
            FluidSource::Grid(gf) => {
                let g = gf.grid;
                let c = locate(g, x);
                let mut s = Sample { u: interpolate_vec(g, &c, &gf.fields, Field::Velocity), ..Default::default() };
                if m.undisturbed {
                    s.grad_p = interpolate_vec(g, &c, &gf.fields, Field::PressureGradient);
                }
                if m.needs_vorticity() {
                    s.omega = interpolate_vec(g, &c, &gf.fields, Field::Vorticity);
                }
                if m.added_mass {
                    s.du_dt = interpolate_vec(g, &c, &gf.fields, Field::MaterialAcceleration);
                }
                if let (true, Some(phi)) = (m.needs_phi(), gf.phi) {
                    s.phi = interpolate(g, &c, phi);
                }
                s.delta = match (m.needs_bed(), gf.bed) {
                    (true, Some(b)) => x[2] - 0.5 * self.p.d[i] - b.at(g, x[0], x[1]),
                    _ => x[2] - 0.5 * self.p.d[i] - g.z[0],
                };
                s
            }
        }
    }

    fn hydro_at(&self, fluid: &FluidSource<'_>, i: usize, x: V3, v: V3, w: V3) -> HydroForce {
        if self.p.fixed[i] || !self.cfg.model.hydrodynamic() || matches!(fluid, FluidSource::None) {
            return HydroForce::default();
        }
        let s = self.sample(fluid, i, x);
        self.hydro.force(&s, v, w, self.p.d[i], self.p.beta[i])
    }

    /// Particle `k` as a contact partner with contact radius `r`: its slip mobility and the
    /// velocities the tangential and rolling laws read, those of the step's start moved half
    /// way by the non-tangential terms (D20; [`Dem::free_midpoints`]).
    #[inline(always)]
    fn body_of(&self, k: usize, r: f64) -> Body {
        let (v, w) = self.mid.get(k).copied().unwrap_or((self.p.v[k], self.p.omega[k]));
        Body { r, v, w, slip_mobility: self.mobility[k] }
    }

    /// Reduced rotational inertia of a pair (a fixed partner's side: the mobile one's).
    #[inline(always)]
    fn i_red(&self, i: usize, j: usize) -> f64 {
        let (fi, fj) = (self.p.fixed[i], self.p.fixed[j]);
        let (a, b) = (self.inertia[i], self.inertia[j]);
        if fj {
            a
        } else if fi {
            b
        } else {
            a * b / (a + b)
        }
    }

    /// The impulse pass over the rows of slab `s` (run by [`NeighborList::coloured`]): every
    /// listed pair and the walls over the step `dt` into the sums of `out`; refreshes the
    /// pairs' gaps and records the force pass's candidates for speeds up to `v_bound`.
    fn impulse_rows(&self, s: usize, dt: f64, v_bound: f64, out: &ImpulseOut) {
        if self.law.tangential || self.law.rolling_on {
            self.impulse_rows_of::<true>(s, dt, v_bound, out)
        } else {
            self.impulse_rows_of::<false>(s, dt, v_bound, out)
        }
    }

    /// [`Dem::impulse_rows`] with `TAN` = the law has tangential or rolling terms.
    #[inline(always)]
    fn impulse_rows_of<const TAN: bool>(&self, s: usize, dt: f64, v_bound: f64, out: &ImpulseOut) {
        let (p, nl, dom) = (&self.p, &self.nl, &self.cfg.bounds);
        let (x, d, x_old) = (&p.x[..], &p.d[..], &self.x_old[..]);
        // SAFETY: this slab's candidate list
        let cands = unsafe { out.cands.at(s) };
        cands.clear();
        let onset = 2.0 * v_bound * dt;
        for k in nl.rows(s) {
            let i = nl.order()[k] as usize;
            let (ri, xi) = (0.5 * d[i], x[i]);
            let (z_old, z_new) = (x_old[i][2], xi[2]);
            let gap_new = (z_new - dom.z0).min(dom.z1 - z_new);
            if !p.fixed[i] && gap_new.min((z_old - dom.z0).min(dom.z1 - z_old)) < ri + v_bound * dt {
                if gap_new < ri + v_bound * dt {
                    cands.push((i as u32, WALLS));
                }
                self.wall_impulses::<TAN>(i, dt, out);
            }
            let row = nl.row(k);
            // SAFETY: the entries of this slab's rows
            let gaps = unsafe { out.gaps.slice(row.clone()) };
            let interior = nl.kinds(k..k + 1)[0].interior;
            for (m, (&j, g)) in nl.list()[row.clone()].iter().zip(gaps).enumerate() {
                let (e, j) = (row.start + m, j as usize);
                let rj = 0.5 * d[j];
                let reach = ri + rj;
                let r1 = if interior { sub(x[j], xi) } else { min_image(xi, x[j], dom.lx, dom.ly) };
                let g1 = dot(r1, r1) - reach * reach;
                let g0 = std::mem::replace(g, g1);
                if g1 < onset * (2.0 * reach + onset) {
                    cands.push((i as u32, e as u32));
                }
                if g0 < 0.0 || g1 < 0.0 {
                    self.pair_impulse::<TAN>(i, j, e, r1, dt, out);
                }
            }
        }
    }

    /// Adds a contact's impulse to particle `m` (side `i` or `j`) unless it is fixed.
    #[inline(always)]
    fn add_impulse<const TAN: bool>(&self, m: usize, c: &PairImpulse, as_i: bool, out: &ImpulseOut) {
        if self.p.fixed[m] {
            return;
        }
        // SAFETY: m is a particle of this slab or the next one (the colouring)
        let (a, t) = unsafe { (out.acc.at(m), out.turn.at(m)) };
        if as_i {
            a.add_i::<TAN>(c);
        } else {
            a.add_j::<TAN>(c);
        }
        if TAN {
            if as_i { t.add_i(c) } else { t.add_j(c) }
        }
    }

    /// The listed pair `i`, `j` (entry `e`, separation `r1` at the end of the step) over the
    /// step.
    #[inline(always)]
    fn pair_of(&self, i: usize, j: usize, e: usize, r1: V3) -> Pair {
        let (d, dom) = (&self.p.d, &self.cfg.bounds);
        Pair {
            r0: min_image(self.x_old[i], self.x_old[j], dom.lx, dom.ly),
            r1,
            reach: 0.5 * (d[i] + d[j]),
            spring: self.pair_spring(e, i, j),
            i_red: self.i_red(i, j),
            r_roll: d[i] * d[j] / (2.0 * (d[i] + d[j])),
        }
    }

    /// The impulse of the listed pair `i`, `j` (entry `e`, separation `r1` at the end of the
    /// step) touching during the step.
    #[inline(never)]
    fn pair_impulse<const TAN: bool>(&self, i: usize, j: usize, e: usize, r1: V3, dt: f64, out: &ImpulseOut) {
        let (ri, rj) = (0.5 * self.p.d[i], 0.5 * self.p.d[j]);
        let bodies = || (self.body_of(i, ri), self.body_of(j, rj));
        if let Some(c) = self.law.impulse::<TAN>(&self.pair_of(i, j, e, r1), bodies, dt) {
            self.add_impulse::<TAN>(i, &c, true, out);
            self.add_impulse::<TAN>(j, &c, false, out);
        }
    }

    /// The walls the mobile particle `i` touches during the step, as pairs.
    #[inline(always)]
    fn wall_pairs(&self, i: usize) -> impl Iterator<Item = Pair> + '_ {
        let dom = &self.cfg.bounds;
        let ri = 0.5 * self.p.d[i];
        let (z_old, z_new) = (self.x_old[i][2], self.p.x[i][2]);
        [(dom.z0 - z_old, dom.z0 - z_new), (dom.z1 - z_old, dom.z1 - z_new)]
            .into_iter()
            .filter(move |(w0, w1)| w0.abs() < ri || w1.abs() < ri)
            .map(move |(w0, w1)| Pair {
                r0: [0.0, 0.0, w0],
                r1: [0.0, 0.0, w1],
                reach: ri,
                spring: self.wall_spring(i),
                i_red: self.inertia[i],
                r_roll: ri,
            })
    }

    /// The walls' impulses on the mobile particle `i` near one.
    #[inline(never)]
    fn wall_impulses<const TAN: bool>(&self, i: usize, dt: f64, out: &ImpulseOut) {
        let ri = 0.5 * self.p.d[i];
        let wall = Body { r: 0.0, v: [0.0; 3], w: [0.0; 3], slip_mobility: 0.0 };
        for pair in self.wall_pairs(i) {
            if let Some(c) = self.law.impulse::<TAN>(&pair, || (self.body_of(i, ri), wall), dt) {
                self.add_impulse::<TAN>(i, &c, true, out);
            }
        }
    }

    /// The normal impulses (eq. 30 along the step, positions only) of slab `s`'s rows — every
    /// touching listed pair and wall — into the per-particle sums `jn` (run by
    /// [`NeighborList::coloured`]; the gaps are read, not refreshed).
    fn normal_rows(&self, s: usize, dt: f64, jn: &Shared<V3>) {
        let (p, nl, dom) = (&self.p, &self.nl, &self.cfg.bounds);
        let no_bodies = || -> (Body, Body) { unreachable!("the normal law reads no bodies") };
        // SAFETY: m is a particle of this slab or the next one (the colouring)
        let add_to = |m: usize, imp: V3| {
            if !p.fixed[m] {
                let a = unsafe { jn.at(m) };
                *a = add(*a, imp);
            }
        };
        for k in nl.rows(s) {
            let i = nl.order()[k] as usize;
            if !p.fixed[i] {
                for pair in self.wall_pairs(i) {
                    if let Some(c) = self.law.impulse::<false>(&pair, no_bodies, dt) {
                        add_to(i, c.impulse);
                    }
                }
            }
            let row = nl.row(k);
            let interior = nl.kinds(k..k + 1)[0].interior;
            let xi = p.x[i];
            for (m, (&j, &g0)) in nl.list()[row.clone()].iter().zip(&self.gaps[row.clone()]).enumerate() {
                let j = j as usize;
                let reach = 0.5 * (p.d[i] + p.d[j]);
                let r1 = if interior { sub(p.x[j], xi) } else { min_image(xi, p.x[j], dom.lx, dom.ly) };
                if (g0 < 0.0 || dot(r1, r1) < reach * reach)
                    && let Some(c) = self.law.impulse::<false>(&self.pair_of(i, j, row.start + m, r1), no_bodies, dt)
                {
                    add_to(i, c.impulse);
                    add_to(j, scale(c.impulse, -1.0));
                }
            }
        }
    }

    /// D20 (docs/physics.md): the slip eq. 35's trapezoidal update needs is the mean of the
    /// step's start and end, and the end moves with every other term of the step — the
    /// normal contact impulses, the body force and the hydrodynamic force and torque (as
    /// [`Dem::update_velocity`] applies them). Stores v + ½Δv_free, ω + ½Δω_free per particle
    /// in `mid`, which [`Dem::body_of`] hands to the tangential law; under a steady tangential
    /// load F the slip is then F/η_t, where the start-of-step slip alone gives (1 + h/2) F/η_t.
    /// (The rolling torques of the other contacts are left out of Δω_free.)
    fn free_midpoints(&mut self, dt: f64, hydro: &[HydroForce]) {
        let n = self.p.len();
        self.normal_sums.clear();
        self.normal_sums.resize(n, [0.0; 3]);
        let jn = Shared::new(&mut self.normal_sums);
        let this = &*self;
        this.nl.coloured(&this.pool, |s| this.normal_rows(s, dt, &jn));
        let mut mid = std::mem::take(&mut self.mid);
        mid.resize(n, ([0.0; 3], [0.0; 3]));
        let this = &*self;
        let (hydro_on, rotation) = (this.cfg.model.hydrodynamic(), this.cfg.model.rotation);
        this.pool.install(|| {
            mid.par_iter_mut().enumerate().with_min_len(CHUNK).for_each(|(i, m)| {
                let (v, w) = (this.p.v[i], this.p.omega[i]);
                if this.p.fixed[i] {
                    *m = (v, w);
                    return;
                }
                let k = &this.kin[i];
                let h = hydro_on.then(|| (&this.hstate[i], &hydro[i]));
                let (imp, ang) = step_impulses(k, h, dt, this.normal_sums[i], [0.0; 3]);
                let w_mid = if rotation { axpy(w, 0.5 * k.inv_inertia, ang) } else { w };
                *m = (axpy(v, 0.5 * k.inv_mass, imp), w_mid);
            })
        });
        self.mid = mid;
    }

    /// The force pass (run by [`NeighborList::coloured`]): normal contact forces for the next
    /// position update at the current positions and velocities, onset forces of pairs closing
    /// within `dt` included ([`ContactLaw::drift_force`]), and the touching contacts, into
    /// the sums of `out`; `v_max` bounds the speed of the rows' particles and partners. Over the candidates the impulse pass
    /// recorded when `v_max` is within their bound, else over all rows of slab `s` (the same
    /// sums: the candidates hold every pair and wall the test below can accept, in row order).
    fn force_rows(&self, s: usize, dt: f64, v_max: f64, cands: Option<&[(u32, u32)]>, out: &CloseOut) {
        let (p, nl) = (&self.p, &self.nl);
        let mut row_of = usize::MAX;
        let mut reach_add = 0.0;
        let mut visit = |i: usize, e: u32| {
            if i != row_of {
                // a partner closes at most at |v_i| + v_max: farther than that times dt, no onset
                // SAFETY: velocities of this slab and the next are written by no other task
                (row_of, reach_add) = (i, (norm(unsafe { *out.v.at(i) }) + v_max) * dt);
            }
            if e == WALLS {
                self.force_walls(i, dt, v_max, out);
            } else {
                self.force_pair(i, e as usize, dt, reach_add, out);
            }
        };
        match cands {
            Some(c) => c.iter().for_each(|&(i, e)| visit(i as usize, e)),
            None => {
                for k in nl.rows(s) {
                    let i = nl.order()[k] as usize;
                    if !p.fixed[i] {
                        visit(i, WALLS);
                    }
                    nl.row(k).for_each(|e| visit(i, e as u32));
                }
            }
        }
    }

    /// The walls' part of [`Dem::force_rows`] for the mobile particle `i`.
    #[inline(always)]
    fn force_walls(&self, i: usize, dt: f64, v_max: f64, out: &CloseOut) {
        let (p, dom) = (&self.p, &self.cfg.bounds);
        // SAFETY: i is a particle of this slab (positions are not written in this pass)
        let (ri, zi) = (0.5 * p.d[i], unsafe { out.x.get(i)[2] });
        // SAFETY: particle of this slab
        let (ai, vi) = unsafe { (out.acc.at(i), *out.v.at(i)) };
        for w in [dom.z0 - zi, dom.z1 - zi] {
            if w.abs() < ri + v_max * dt {
                let f = self.law.drift_force([0.0, 0.0, w], w.abs(), ri, self.wall_spring(i), vi, dt);
                ai.force = add(ai.force, f);
                if w.abs() < ri {
                    ai.touch((ri - w.abs()) / p.d[i]);
                }
            }
        }
    }

    /// Entry `e` (row particle `i`) of [`Dem::force_rows`].
    #[inline(always)]
    fn force_pair(&self, i: usize, e: usize, dt: f64, reach_add: f64, out: &CloseOut) {
        let (p, dom) = (&self.p, &self.cfg.bounds);
        let j = self.nl.list()[e] as usize;
        let reach = 0.5 * p.d[i] + 0.5 * p.d[j]; // as the gap was written
        let g = self.gaps[e];
        if g >= reach_add * (2.0 * reach + reach_add) {
            return;
        }
        // SAFETY: particles of this slab or the next (positions are not written in this pass)
        let r = unsafe { min_image(out.x.get(i), out.x.get(j), dom.lx, dom.ly) };
        // SAFETY: i and j are particles of this slab or the next one
        let v_ij = unsafe { sub(*out.v.at(i), *out.v.at(j)) };
        if g >= 0.0 && dot(v_ij, r) <= 0.0 {
            return; // apart and opening
        }
        let dist = norm(r);
        let f = self.law.drift_force(r, dist, reach, self.pair_spring(e, i, j), v_ij, dt);
        let ov = (reach - dist).max(0.0) / p.d[i].min(p.d[j]);
        for (m, f) in [(i, f), (j, scale(f, -1.0))] {
            if !p.fixed[m] {
                // SAFETY: i and j are particles of this slab or the next one
                let am = unsafe { out.acc.at(m) };
                am.force = add(am.force, f);
                if g < 0.0 {
                    am.touch(ov);
                }
            }
        }
    }

    /// Makes [`Dem::gaps`] hold the gaps at the start-of-step positions `x_old` (after a
    /// rebuild of the list, a prime or a restore).
    fn refresh_gaps(&mut self) {
        let (nl, x, d, dom) = (&self.nl, &self.x_old, &self.p.d, &self.cfg.bounds);
        self.gaps = self.pool.install(|| {
            nl.entry_pairs()
                .map(|(i, j)| {
                    let r = min_image(x[i], x[j], dom.lx, dom.ly);
                    let reach = 0.5 * d[i] + 0.5 * d[j]; // as the impulse pass writes it
                    dot(r, r) - reach * reach
                })
                .collect()
        });
        self.gap_builds = nl.builds;
    }

    /// Contact constants of neighbour-list entry `e` (pair `i`, `j`).
    #[inline(always)]
    fn pair_spring(&self, e: usize, i: usize, j: usize) -> Spring {
        self.spring_of(e, self.p.fixed[i] || self.p.fixed[j])
    }

    /// Contact constants of neighbour-list entry `e`, a pair with a fixed particle or not.
    #[inline(always)]
    fn spring_of(&self, e: usize, with_fixed: bool) -> Spring {
        match &self.springs.uniform {
            Some(u) => u[with_fixed as usize],
            None => self.springs.entry[e],
        }
    }

    #[inline(always)]
    fn wall_spring(&self, i: usize) -> Spring {
        match &self.springs.uniform {
            Some(u) => u[2],
            None => self.springs.wall[i],
        }
    }

    /// Matches the contact constants to a step `dt` (no-op when neither `dt` nor the list
    /// changed). The reduced mass of a pair with a fixed particle is the mobile one's mass
    /// (the fixed particle does not move; LAMMPS does the same for frozen atoms).
    fn match_springs(&mut self, dt: f64) {
        let sp = &self.springs;
        let uniform_ok = sp.uniform.is_some();
        if sp.dt.to_bits() == dt.to_bits() && (uniform_ok || sp.builds == self.nl.builds) {
            return;
        }
        let (k, zeta, zeta_wall) = (self.law.k, self.law.zeta, self.law.zeta_wall);
        // the matched constants make the impulse scheme's map exact; Verlet uses eq. 32's
        let verlet = self.cfg.scheme == Scheme::Verlet;
        let spring = |m: f64, z: f64| if verlet { Spring::exact(k, m, z) } else { Spring::matched(k, m, z, dt) };
        let (m, fixed) = (&self.mass_phys, &self.p.fixed);
        let mut mobile = (0..m.len()).filter(|&i| !fixed[i]).map(|i| m[i]);
        let m0 = mobile.next().unwrap_or(1.0);
        let uniform = mobile.all(|mi| mi == m0);
        let m_eff = |i: usize, j: usize| match (fixed[i], fixed[j]) {
            (_, true) => m[i],
            (true, _) => m[j],
            _ => m[i] * m[j] / (m[i] + m[j]),
        };
        self.springs = if uniform {
            Springs {
                dt,
                builds: self.nl.builds,
                uniform: Some([spring(0.5 * m0, zeta), spring(m0, zeta), spring(m0, zeta_wall)]),
                ..Default::default()
            }
        } else {
            let nl = &self.nl;
            let entry = self.pool.install(|| nl.entry_pairs().map(|(i, j)| spring(m_eff(i, j), zeta)).collect());
            let wall = m.iter().map(|&mi| spring(mi, zeta_wall)).collect();
            Springs { dt, builds: self.nl.builds, uniform: None, entry, wall }
        };
    }

    /// The end of a step, in the two phases of the coloured force pass: the velocity update
    /// (with `update` = the step length; `None` when priming), the force pass (normal contact
    /// forces for the next position update, onset forces included, and the touching
    /// contacts, [`Dem::force_rows`]) and the accelerations a, α, slip mobilities and sums.
    /// A slab's pairs reach only its own and the next slab, so phase 0 (even slabs) updates
    /// the velocities of both before its rows, and phase 1 (odd slabs) finishes both after
    /// its rows, when no other task adds to them. The speed bound of a slab's rows is the
    /// largest speed in the two slabs; the force pass visits the recorded candidates when
    /// `recorded` is the speed they were recorded for and the bound is within it. With
    /// `drift` (the Verlet scheme without hydrodynamic terms, a step `update`), phase 0 first
    /// drifts both slabs ([`Dem::drift_slab`]).
    fn close_step(&mut self, update: Option<f64>, recorded: Option<f64>, drift: bool) -> StepSummary {
        // (the particle count before the positions are taken out)
        let n = self.p.len();
        let (mut x, mut motion, mut hstate, mut n_contacts, mut mobility, mut sc) = (
            std::mem::take(&mut self.p.x),
            std::mem::take(&mut self.motion),
            std::mem::take(&mut self.hstate),
            std::mem::take(&mut self.n_contacts),
            std::mem::take(&mut self.mobility),
            std::mem::take(&mut self.scratch),
        );
        let slabs = self.nl.slabs();
        let verlet = self.cfg.scheme == Scheme::Verlet;
        debug_assert!(!drift || (verlet && !self.cfg.model.hydrodynamic()), "a drift in the pass is Verlet's, dry");
        // the passes below index these by particle without bounds checks (`Shared::at`)
        let per_particle = [
            x.len(),
            self.p.v.len(),
            self.p.omega.len(),
            hstate.len(),
            if verlet { sc.forces.len() } else { sc.contacts.len() },
            if verlet { sc.torques.len() } else { sc.turns.len() },
            motion.acc.len(),
            motion.alpha.len(),
            n_contacts.len(),
            mobility.len(),
        ];
        assert!(self.nl.built_for(n) && per_particle.iter().all(|&l| l == n), "particle arrays of {n} particles");
        sc.slab_v2.resize(slabs, 0.0);
        sc.slab_bad.resize(slabs, None);
        sc.slab_sums.resize(slabs, ForceSummary::default());
        sc.pass_sums.clear();
        sc.pass_sums.resize(slabs, ForceSummary::default());
        sc.slab_next2.resize(slabs, 0.0);
        sc.slab_drift.clear();
        sc.slab_drift.resize(slabs, Drifted::default());
        let out = CloseOut {
            x: Shared::new(&mut x),
            v: Shared::new(&mut self.p.v),
            w: Shared::new(&mut self.p.omega),
            hstate: Shared::new(&mut hstate),
            acc: Shared::new(&mut sc.contacts),
            forces: Shared::new(&mut sc.forces),
            turns: Shared::new(&mut sc.turns),
            torques: Shared::new(&mut sc.torques),
            acc_lin: Shared::new(&mut motion.acc),
            acc_ang: Shared::new(&mut motion.alpha),
            n_contacts: Shared::new(&mut n_contacts),
            mobility: Shared::new(&mut mobility),
            v2: Shared::new(&mut sc.slab_v2),
            bad: Shared::new(&mut sc.slab_bad),
            sums: Shared::new(&mut sc.slab_sums),
            pass_sums: Shared::new(&mut sc.pass_sums),
            next2: Shared::new(&mut sc.slab_next2),
            drift: Shared::new(&mut sc.slab_drift),
        };
        let this = &*self;
        let (cands, hydro) = (&sc.cands, &sc.hydro);
        let dt = this.springs.dt;
        let m = &this.cfg.model;
        let flags = Flags {
            rotation: m.rotation,
            hydro: m.hydrodynamic(),
            turning: this.law.tangential || this.law.rolling_on,
        };
        this.nl.coloured(&this.pool, |s| {
            let both = if slabs == 1 { &[s][..] } else { &[s, (s + 1) % slabs][..] };
            if s % 2 == 0 {
                for &sl in both {
                    if let (true, Some(dt)) = (drift, update) {
                        this.drift_slab(sl, dt, &out);
                    }
                    if !verlet {
                        this.velocity_slab(sl, update, hydro, &out);
                    }
                }
            }
            if verlet {
                this.verlet_slab(s, dt, &out);
            } else {
                // SAFETY: written in phase 0 (by this task or, for phase 1, by its neighbours)
                let v_max = both.iter().map(|&sl| unsafe { *out.v2.at(sl) }).fold(0.0, f64::max).sqrt();
                let use_recorded = recorded.is_some_and(|b| v_max <= b);
                this.force_rows(s, dt, v_max, use_recorded.then(|| &cands[s][..]), &out);
            }
            if s % 2 == 1 || slabs == 1 {
                for &sl in both {
                    this.finish_slab(sl, update, hydro, flags, &out);
                }
            }
        });
        let summary = StepSummary {
            v_max: sc.slab_v2.iter().cloned().fold(0.0, f64::max).sqrt(),
            bad: sc.slab_bad.iter().flatten().min().copied(),
            forces: sc
                .slab_sums
                .iter()
                .chain(&sc.pass_sums)
                .copied()
                .fold(ForceSummary::default(), ForceSummary::merge),
            next_move: sc.slab_next2.iter().cloned().fold(0.0, f64::max).sqrt(),
            drift: sc.slab_drift.iter().copied().fold(Drifted::default(), Drifted::merge),
        };
        (self.p.x, self.motion, self.hstate, self.n_contacts, self.mobility, self.scratch) =
            (x, motion, hstate, n_contacts, mobility, sc);
        summary
    }

    /// The closing phase of slab `sl` ([`Dem::close_step`]): [`Dem::finish_particle`] for each
    /// of its particles, and with the Verlet scheme the closing half kick of a step `kick`
    /// (none when priming); stores
    /// the slab's sums (and, with Verlet, its speeds), through [`Dem::finish_slab_of`].
    fn finish_slab(&self, sl: usize, kick: Option<f64>, hydro: &[HydroForce], flags: Flags, out: &CloseOut) {
        match (self.cfg.scheme == Scheme::Verlet, flags.hydro) {
            (true, true) => self.finish_slab_with::<true, true>(sl, kick, hydro, flags, out),
            (true, false) => self.finish_slab_with::<true, false>(sl, kick, hydro, flags, out),
            (false, true) => self.finish_slab_with::<false, true>(sl, kick, hydro, flags, out),
            (false, false) => self.finish_slab_with::<false, false>(sl, kick, hydro, flags, out),
        }
    }

    /// [`Dem::finish_slab`] with the scheme and the hydrodynamic terms known: the rest of the
    /// flags made constants too.
    #[inline(always)]
    fn finish_slab_with<const VERLET: bool, const HYDRO: bool>(
        &self,
        sl: usize,
        kick: Option<f64>,
        hydro: &[HydroForce],
        flags: Flags,
        out: &CloseOut,
    ) {
        match (flags.rotation, flags.turning) {
            (true, true) => self.finish_slab_of::<VERLET, HYDRO, true, true>(sl, kick, hydro, out),
            (true, false) => self.finish_slab_of::<VERLET, HYDRO, true, false>(sl, kick, hydro, out),
            (false, true) => self.finish_slab_of::<VERLET, HYDRO, false, true>(sl, kick, hydro, out),
            (false, false) => self.finish_slab_of::<VERLET, HYDRO, false, false>(sl, kick, hydro, out),
        }
    }

    /// [`Dem::finish_slab`] for the Verlet scheme or not, with hydrodynamic terms or not, with
    /// rotation (`ROT`) or not, with tangential or rolling terms (`TURN`) or not. Not
    /// inlined, so that the compiler sees `self` unchanged across the loop and keeps its fields
    /// in registers.
    #[inline(never)]
    fn finish_slab_of<const VERLET: bool, const HYDRO: bool, const ROT: bool, const TURN: bool>(
        &self,
        sl: usize,
        kick: Option<f64>,
        hydro: &[HydroForce],
        out: &CloseOut,
    ) {
        let (mut sum, mut speeds) = (ForceSummary::default(), Speeds::default());
        let half = kick.map(|dt| 0.5 * dt);
        let fixed = &self.p.fixed[..];
        // the list's rows index these arrays unchecked (`finish_particle` as well)
        let n = out.x.len;
        assert!(self.nl.built_for(n) && fixed.len() == n && self.kin.len() == n);
        for &i in &self.nl.order()[self.nl.rows(sl)] {
            let i = i as usize;
            // SAFETY: i is a particle (the list is built for the particles, asserted above)
            let fixed = unsafe { *fixed.get_unchecked(i) };
            let m = self.finish_particle::<VERLET, HYDRO, ROT, TURN>(i, fixed, hydro, out, &mut sum);
            if VERLET {
                // the closing half kick with the new accelerations, and the next drift's move
                let (speed, v) = kick_particle::<ROT>(i, fixed, half, &m, out);
                speeds.add(i, speed);
                if let (Some(dt), Some(v)) = (kick, v) {
                    let dx = drift_step(v, m.acc, dt);
                    speeds.next2 = max(speeds.next2, dot(dx, dx));
                }
            }
        }
        // SAFETY: slab sl's entries: written by this task only
        unsafe {
            *out.sums.at(sl) = sum;
            if VERLET {
                speeds.store(sl, out);
            }
        }
    }

    /// The velocity updates of slab `sl` (phase 0 of the impulse scheme, [`Dem::close_step`])
    /// and its speeds; not inlined, as [`Dem::finish_slab`].
    #[inline(never)]
    fn velocity_slab(&self, sl: usize, dt: Option<f64>, hydro: &[HydroForce], out: &CloseOut) {
        let mut speeds = Speeds::default();
        for &i in &self.nl.order()[self.nl.rows(sl)] {
            speeds.add(i as usize, self.update_velocity(i as usize, dt, hydro, out));
        }
        // SAFETY: slab sl's entries: written by this task only
        unsafe { speeds.store(sl, out) };
    }

    /// The velocity update of particle `i` over a step `dt` (in place: the impulses are in),
    /// or nothing with `dt = None`; its squared speed and whether it is finite.
    #[inline(always)]
    fn update_velocity(&self, i: usize, dt: Option<f64>, hydro: &[HydroForce], out: &CloseOut) -> (f64, bool) {
        // SAFETY: particle i of a slab of this task (phase 0)
        let (v, w) = unsafe { (out.v.at(i), out.w.at(i)) };
        let Some(dt) = dt.filter(|_| !self.p.fixed[i]) else {
            return (if self.p.fixed[i] { 0.0 } else { dot(*v, *v) }, true);
        };
        let m = &self.cfg.model;
        let (c, tu) = unsafe { (&*out.acc.at(i), &*out.turns.at(i)) };
        let k = &self.kin[i];
        let hydro_on = m.hydrodynamic();
        let hs = unsafe { out.hstate.at(i) };
        let (imp, ang) = step_impulses(k, hydro_on.then(|| (&*hs, &hydro[i])), dt, c.impulse, tu.ang_impulse);
        let v_old = *v;
        *v = axpy(v_old, k.inv_mass, imp);
        if hydro_on {
            let h = &hydro[i];
            let mut fbi = scale(add(hs.ffb, h.feedback), 0.5 * dt);
            if m.added_mass {
                fbi = axpy(fbi, -C_M * volume(self.p.d[i]), sub(*v, v_old)); // −C_m V_p dv/dt (eq. 21)
            }
            hs.fb_impulse = add(hs.fb_impulse, fbi);
        }
        if m.rotation {
            *w = axpy(*w, k.inv_inertia, ang);
        }
        speed_check(v, w, self.cfg.model.rotation)
    }

    /// The drift of slab `sl`'s particles (Verlet, without hydrodynamic terms) inside the
    /// pass: phase 0 of [`Dem::close_step`] moves slabs s and s + 1 before the rows of s, which
    /// read them (s − 1's rows, which read s as well, run in phase 1). Stores the slab's
    /// lowest-numbered particle outside the domain or not finite and its largest squared
    /// displacement.
    fn drift_slab(&self, sl: usize, dt: f64, out: &CloseOut) {
        if self.cfg.model.rotation {
            self.drift_slab_of::<true>(sl, dt, out)
        } else {
            self.drift_slab_of::<false>(sl, dt, out)
        }
    }

    /// [`Dem::drift_slab`] with rotation (`ROT`) or not.
    #[inline(never)]
    fn drift_slab_of<const ROT: bool>(&self, sl: usize, dt: f64, out: &CloseOut) {
        let dom = self.cfg.bounds;
        // handles and slices in locals: the stores below cannot change them
        let (x, v, w, acc, alpha) = (out.x, out.v, out.w, out.acc_lin, out.acc_ang);
        let (order, fixed) = (&self.nl.order()[self.nl.rows(sl)], &self.p.fixed[..]);
        assert!(self.nl.built_for(x.len) && fixed.len() == x.len, "the list's rows index the particles");
        let mut res = Drifted::default();
        for &i in order {
            let i = i as usize;
            // SAFETY: i is a particle (the list is built for the particles, asserted above)
            if unsafe { *fixed.get_unchecked(i) } {
                continue;
            }
            // SAFETY: particle i of a slab this task drifts in phase 0, before any row reads it
            let (xvw, m) = unsafe {
                let alpha = if ROT { alpha.get(i) } else { [0.0; 3] };
                ((x.at(i), v.at(i), w.at(i)), Motion { acc: acc.get(i), alpha })
            };
            res.note(i, drift_particle::<true>(xvw, &m, dt, &dom, ROT));
        }
        // SAFETY: slab sl's entry, written by this task only
        unsafe { *out.drift.at(sl) = res };
    }

    /// Stores the end-of-step forces of particle `i` (`fixed` or not), its a, α (also
    /// returned) and, with tangential or rolling terms, its slip mobility; clears its contact
    /// sums for the next step, and adds its part of the step's sums to `sum`. The constants as
    /// for [`Dem::finish_slab_of`].
    #[inline(always)]
    fn finish_particle<const VERLET: bool, const HYDRO: bool, const ROT: bool, const TURN: bool>(
        &self,
        i: usize,
        fixed: bool,
        hydro: &[HydroForce],
        out: &CloseOut,
        sum: &mut ForceSummary,
    ) -> Motion {
        let (rot, turning, hydro_on) = (ROT, TURN, HYDRO);
        // SAFETY: particle i of a slab this task finishes (phase 1), no other task adds to it;
        // its sums are taken (cleared for the next step)
        let (force, n_contacts) = if VERLET {
            let c = std::mem::take(unsafe { out.forces.at(i) });
            sum.contacts += c.n_contacts as u64; // its overlaps are in the pass's sums
            (c.force, c.n_contacts)
        } else {
            let c = std::mem::take(unsafe { out.acc.at(i) });
            sum.add(i, &c, self.cfg.max_overlap);
            (c.force, c.n_contacts)
        };
        let torque = match (turning, VERLET) {
            (false, _) => [0.0; 3],
            (true, true) => std::mem::take(unsafe { out.torques.at(i) }),
            (true, false) => std::mem::take(unsafe { out.turns.at(i) }).torque,
        };
        let hs = unsafe { out.hstate.at(i) };
        let h = if hydro_on { hydro[i] } else { HydroForce::default() };
        let (f, t) = if hydro_on {
            (hs.fc, hs.tc, hs.fh, hs.th, hs.ffb) = (force, torque, h.force, h.torque, h.feedback);
            sum.torque_held += h.torque_held as u64;
            (add(force, h.force), add(torque, h.torque))
        } else {
            (force, torque)
        };
        // SAFETY: i is a particle (as for `fixed`, `finish_slab_of`)
        let k = unsafe { self.kin.get_unchecked(i) };
        let m = accelerations(f, t, fixed, rot, k);
        unsafe {
            *out.acc_lin.at(i) = m.acc;
            if rot {
                *out.acc_ang.at(i) = m.alpha;
            }
            *out.n_contacts.at(i) = n_contacts;
            if turning {
                *out.mobility.at(i) = slip_mobility(n_contacts, k.inv_slip_mass);
            }
        }
        m
    }

    fn rebuild_if_needed(&mut self) {
        let dom = self.cfg.bounds;
        let (nl, p) = (&mut self.nl, &self.p);
        self.pool.install(|| {
            if nl.needs_rebuild(p, &dom) {
                nl.build(&p.x, p, &dom);
            }
        });
    }

    /// Instantaneous forces at the current state (start of a run, after a restore, or when the
    /// fluid fields change at a coupling step): a_n, α_n and the stored hydrodynamic terms.
    pub fn prime(&mut self, fluid: &FluidSource<'_>) {
        self.rebuild_if_needed();
        self.match_springs(if self.springs.dt.is_nan() { self.cfg.dt } else { self.springs.dt });
        self.x_old.clone_from(&self.p.x);
        self.v_pred.clone_from(&self.p.v);
        self.w_pred.clone_from(&self.p.omega);
        self.refresh_gaps();
        let mut sc = std::mem::take(&mut self.scratch);
        let this = &*self;
        this.pool.install(|| {
            sc.hydro.par_iter_mut().enumerate().with_min_len(CHUNK).for_each(|(i, h)| {
                *h = this.hydro_at(fluid, i, this.p.x[i], this.p.v[i], this.p.omega[i]);
            })
        });
        sc.contacts.fill(ContactSum::default());
        sc.forces.fill(ForceSum::default());
        sc.turns.fill(TurnSum::default());
        sc.torques.fill([0.0; 3]);
        self.scratch = sc;
        self.v_max = self.close_step(None, None, false).v_max;
        self.next_move = None;
        self.primed = true;
    }

    /// Re-evaluates the hydrodynamic terms at the current state with new fluid fields.
    pub fn refresh_hydro(&mut self, fluid: &FluidSource<'_>) {
        if !self.primed {
            return self.prime(fluid);
        }
        if !self.cfg.model.hydrodynamic() {
            return; // no term depends on the fluid
        }
        self.next_move = None; // the accelerations change below
        let n = self.p.len();
        let this = &*self;
        let hs: Vec<HydroForce> = this.pool.install(|| {
            (0..n)
                .into_par_iter()
                .with_min_len(CHUNK)
                .map(|i| this.hydro_at(fluid, i, this.p.x[i], this.p.v[i], this.p.omega[i]))
                .collect()
        });
        let rot = self.cfg.model.rotation;
        for (i, h) in hs.iter().enumerate() {
            let st = &mut self.hstate[i];
            (st.fh, st.th, st.ffb) = (h.force, h.torque, h.feedback);
            let (f, t) = (add(st.fc, h.force), add(st.tc, h.torque));
            self.motion.set(i, accelerations(f, t, self.p.fixed[i], rot, &self.kin[i]));
        }
    }

    /// One DEM step of length `dt`, run inside the solver's thread pool: drift, neighbour list,
    /// hydrodynamic terms (when enabled), contact impulses (coloured pair pass, reading the
    /// start-of-step velocities), velocity update in place, forces for the next drift (coloured
    /// pair pass over the candidates the impulse pass recorded) and accelerations. The Verlet
    /// scheme without hydrodynamic terms drifts inside its pair pass (phase 0, each slab just
    /// before the rows that read it) on the steps where the motion since the list's build plus
    /// a bound on this step's cannot require a new list.
    pub fn step(&mut self, dt: f64, fluid: &FluidSource<'_>) -> Result<(), StepError> {
        self.steps_with(1, dt, fluid, |_| {})
    }

    /// `n` steps of length `dt` as one job of the thread pool, calling `each` after every step
    /// (sub-stepping within a coupling step: one hand-over instead of `n`).
    pub fn steps_with(
        &mut self,
        n: usize,
        dt: f64,
        fluid: &FluidSource<'_>,
        mut each: impl FnMut(&Self) + Send,
    ) -> Result<(), StepError> {
        let pool = std::sync::Arc::clone(&self.pool);
        pool.install(|| {
            for _ in 0..n {
                self.step_in_pool(dt, fluid)?;
                each(self);
            }
            Ok(())
        })
    }

    /// [`Dem::step`] on a thread of the pool.
    fn step_in_pool(&mut self, dt: f64, fluid: &FluidSource<'_>) -> Result<(), StepError> {
        if !self.primed {
            self.prime(fluid);
        }
        let t_start = std::time::Instant::now();
        let dom = self.cfg.bounds;
        let rotation = self.cfg.model.rotation;
        // 1. drift and predictors; the lowest-numbered particle outside the domain or not finite, and
        // whether one moved far enough for a new neighbour list
        let hydro_on = self.cfg.model.hydrodynamic();
        let verlet = self.cfg.scheme == Scheme::Verlet;
        // a Verlet step without hydrodynamic terms drifts inside the pass when no particle can
        // move far enough for a new list: by the bound on the motion since the build and this
        // step's largest displacement, known exactly from the last step's end at this length
        // (taken: valid for this step only, and unknown if the step stops early)
        let next_move = self.next_move.take();
        let fused = verlet
            && self.drift_in_pass
            && !hydro_on
            && self.nl.built_for(self.p.len())
            && next_move.is_some_and(|(h, m)| h.to_bits() == dt.to_bits() && !self.nl.may_be_displaced(m));
        let (drift, displaced, checked) = if fused {
            (Drifted::default(), false, true)
        } else {
            let (motion, fixed, nl) = (&self.motion, &self.p.fixed, &self.nl);
            let listed = nl.built_for(fixed.len());
            // the exact displacement test only where the bound on the motion since the build
            // (with this step's motion guessed from the last one's) does not rule it out
            let check = listed && nl.may_be_displaced(1.5 * self.last_move);
            let (x, v, w) = (&mut self.p.x, &mut self.p.v, &mut self.p.omega);
            let (xo, vp, wp) = (&mut self.x_old, &mut self.v_pred, &mut self.w_pred);
            let (drift, displaced) = self.pool.install(|| {
                (
                    x.par_chunks_mut(CHUNK),
                    xo.par_chunks_mut(CHUNK),
                    vp.par_chunks_mut(CHUNK),
                    wp.par_chunks_mut(CHUNK),
                    v.par_chunks_mut(CHUNK),
                    w.par_chunks_mut(CHUNK),
                )
                    .into_par_iter()
                    .enumerate()
                    .map(|(c, (x, x_old, v_pred, w_pred, v, w))| {
                        let ch = DriftChunk { first: c * CHUNK, x, x_old, v_pred, w_pred, v, w };
                        let ctx = DriftContext { motion, fixed, nl, dom, dt, rotation, check };
                        match (verlet, hydro_on) {
                            (true, true) => ch.drift::<true, true>(&ctx),
                            (true, false) => ch.drift::<true, false>(&ctx),
                            (false, true) => ch.drift::<false, true>(&ctx),
                            (false, false) => ch.drift::<false, false>(&ctx),
                        }
                    })
                    .reduce(|| (Drifted::default(), false), |a, b| (Drifted::merge(a.0, b.0), a.1 || b.1))
            });
            (drift, displaced, check)
        };
        if !fused {
            self.drifted(drift)?;
        }
        let t0 = std::time::Instant::now();
        // 2. neighbours: rebuilt when a particle moved more than half the skin since the last
        // build (tested above, or here when this step moved more than guessed)
        let moved = !self.nl.built_for(self.p.len())
            || displaced
            || (!checked && self.nl.may_be_displaced(0.0) && {
                let (nl, p) = (&self.nl, &self.p);
                self.pool.install(|| nl.needs_rebuild(p, &dom))
            });
        if moved {
            let (nl, p) = (&mut self.nl, &self.p);
            self.pool.install(|| nl.build(&p.x, p, &dom));
        }
        if !verlet && (self.gap_builds != self.nl.builds || self.gaps.len() != self.nl.list().len()) {
            self.refresh_gaps();
        }
        self.match_springs(dt);
        let t1 = std::time::Instant::now();
        // 3. hydrodynamic terms at (x_{n+1}, v*)
        let mut sc = std::mem::take(&mut self.scratch);
        let this = &*self;
        if hydro_on {
            this.pool.install(|| {
                sc.hydro.par_iter_mut().enumerate().with_min_len(CHUNK).for_each(|(i, h)| {
                    *h = this.hydro_at(fluid, i, this.p.x[i], this.v_pred[i], this.w_pred[i]);
                })
            });
        }
        let t2 = std::time::Instant::now();
        // 4. contact impulses (the tangential law at the free mid-step slip, D20), and the
        // force pass's candidates for speeds up to a bound
        let v_bound = self.candidate_speed_factor * self.v_max;
        if !verlet && self.law.tangential {
            self.free_midpoints(dt, &sc.hydro);
        }
        if !verlet {
            sc.cands.resize_with(self.nl.slabs(), Vec::new);
            let out = ImpulseOut {
                gaps: Shared::new(&mut self.gaps),
                acc: Shared::new(&mut sc.contacts),
                turn: Shared::new(&mut sc.turns),
                cands: Shared::new(&mut sc.cands),
            };
            let this = &*self;
            this.nl.coloured(&this.pool, |s| this.impulse_rows(s, dt, v_bound, &out));
        }
        self.scratch = sc;
        // 5. velocity update, forces for the next drift, accelerations (Verlet: the forces and
        // the closing half kick)
        let closed = self.close_step(Some(dt), (!verlet).then_some(v_bound), fused);
        self.v_max = closed.v_max;
        if fused {
            // a particle outside the domain stops the step after its pass (the state is the
            // step's end, its time and counters not advanced)
            self.drifted(closed.drift)?;
        }
        self.next_move = verlet.then_some((dt, closed.next_move));
        let (summary, bad) = (closed.forces, closed.bad);
        let t3 = std::time::Instant::now();
        self.timings.neighbors += t1 - t0;
        self.timings.hydro += t2 - t1;
        // the velocity update and accelerations (and a Verlet drift inside the pass) run inside
        // the force pass's phases
        self.timings.contacts += t3 - t2;
        self.timings.integrate += t0 - t_start;
        self.stats = StepStats {
            contacts: summary.contacts,
            max_overlap: summary.max_overlap,
            torque_held: summary.torque_held,
            neighbor_builds: self.nl.builds,
            drift_in_pass: fused,
        };
        self.torque_held_total += summary.torque_held;
        self.time += dt;
        self.steps += 1;
        if let Some((i, value)) = summary.first_over {
            return Err(StepError {
                index: i,
                quantity: "overlap",
                value,
                message: format!("overlap / d_p above collision.max_overlap = {}", self.cfg.max_overlap),
            });
        }
        if let Some(i) = bad {
            return Err(StepError {
                index: i,
                quantity: "v",
                value: norm(self.p.v[i]),
                message: "non-finite velocity".into(),
            });
        }
        Ok(())
    }

    /// After a drift: the bound on the motion since the build (unknown after a particle left
    /// or is not finite: the drift moved the others all the same), and the error for the
    /// lowest-numbered particle that left.
    fn drifted(&mut self, Drifted { left, move2 }: Drifted) -> Result<(), StepError> {
        let left = left.get();
        self.last_move = move2.sqrt();
        self.nl.add_motion(if left.is_some() { f64::INFINITY } else { self.last_move });
        let Some(i) = left else { return Ok(()) };
        let (x, dom) = (self.p.x[i], self.cfg.bounds);
        let (quantity, value) = if x.iter().all(|c| c.is_finite()) { ("z", x[2]) } else { ("x", x[0] + x[1] + x[2]) };
        Err(StepError {
            index: i,
            quantity,
            value,
            message: format!("particle left the domain ({}, {}) or is not finite", dom.z0, dom.z1),
        })
    }

    /// The feedback of a frozen bed (`time.release`, paper §2): F_d + F_l + C_m V_p Du/Dt
    /// (eq. 44 less the −C_m V_p dv/dt part, which is 0) of each particle held at rest where
    /// it is; nothing of the fixed layer (which feels no hydrodynamic force). Nothing moves.
    pub fn frozen_feedback(&self, fluid: &FluidSource<'_>) -> Vec<V3> {
        let n = self.p.len();
        self.pool.install(|| {
            (0..n)
                .into_par_iter()
                .with_min_len(CHUNK)
                .map(|i| self.hydro_at(fluid, i, self.p.x[i], [0.0; 3], [0.0; 3]).feedback)
                .collect()
        })
    }

    /// The feedback impulse per particle since the last call, divided by `dt`: the mean
    /// F_d + F_l + F_am over the interval (eq. 44 before the minus sign and the kernel).
    pub fn take_feedback(&mut self, dt: f64) -> Vec<V3> {
        self.hstate.iter_mut().map(|d| scale(std::mem::take(&mut d.fb_impulse), 1.0 / dt)).collect()
    }

    /// Kinetic energy, translational + rotational, of the mobile particles (physical mass).
    pub fn kinetic_energy(&self) -> f64 {
        (0..self.p.len())
            .filter(|i| !self.p.fixed[*i])
            .map(|i| {
                0.5 * self.mass_phys[i] * dot(self.p.v[i], self.p.v[i])
                    + 0.5 * self.inertia[i] * dot(self.p.omega[i], self.p.omega[i])
            })
            .sum()
    }

    /// Elastic energy stored in the contacts at the current positions (½ k δ² per contact).
    pub fn contact_energy(&mut self) -> f64 {
        self.rebuild_if_needed();
        let (p, dom, nl) = (&self.p, &self.cfg.bounds, &self.nl);
        let spring = |delta: f64| if delta > 0.0 { 0.5 * self.cfg.k_c * delta * delta } else { 0.0 };
        let mut e = 0.0;
        for k in 0..nl.order().len() {
            let i = nl.order()[k] as usize;
            for &j in &nl.list()[nl.row(k)] {
                let j = j as usize;
                e += spring(0.5 * (p.d[i] + p.d[j]) - norm(min_image(p.x[i], p.x[j], dom.lx, dom.ly)));
            }
            if !p.fixed[i] {
                let r = 0.5 * p.d[i];
                e += spring(r - (p.x[i][2] - dom.z0)) + spring(r - (dom.z1 - p.x[i][2]));
            }
        }
        e
    }

    /// Full state as bytes (checkpoint): particles, integrator state, time, counters.
    pub fn state_bytes(&self) -> Vec<u8> {
        let mut b = self.p.to_bytes();
        b.extend_from_slice(&self.time.to_le_bytes());
        b.extend_from_slice(&self.steps.to_le_bytes());
        b.extend_from_slice(&self.torque_held_total.to_le_bytes());
        b.push(self.primed as u8);
        for (i, (d, nc)) in self.hstate.iter().zip(&self.n_contacts).enumerate() {
            let m = self.motion.get(i);
            for v in [m.acc, m.alpha, d.fc, d.tc, d.fh, d.th, d.ffb, d.fb_impulse] {
                for c in v {
                    b.extend_from_slice(&c.to_le_bytes());
                }
            }
            b.extend_from_slice(&(*nc as f64).to_le_bytes());
        }
        // the neighbour list's reference positions: the pair order of the sums depends on them
        let xr = self.nl.reference();
        b.push(xr.is_some() as u8);
        for c in xr.unwrap_or(&[]).iter().flatten() {
            b.extend_from_slice(&c.to_le_bytes());
        }
        b
    }

    /// Inverse of [`state_bytes`](Self::state_bytes); returns the bytes after the state.
    pub fn restore_bytes<'b>(&mut self, b: &'b [u8]) -> Result<&'b [u8], DemError> {
        let (p, rest) = Particles::from_bytes(b)?;
        if p.len() != self.p.len() || p.d != self.p.d || p.beta != self.p.beta || p.fixed != self.p.fixed {
            return Err(DemError::Data(
                "checkpoint holds other particles (count, diameters, densities or fixed flags)".into(),
            ));
        }
        let n = p.len();
        let listed = rest.get(8 * 3 + 1 + n * 8 * 25).copied();
        let need = 8 * 3 + 1 + n * 8 * 25 + 1 + if listed == Some(1) { n * 24 } else { 0 };
        if rest.len() < need {
            return Err(DemError::Data(format!(
                "checkpoint truncated: {} bytes after particles, need {need}",
                rest.len()
            )));
        }
        let mut at = 0;
        let mut f = |skip: usize| {
            at += skip;
            let v = f64::from_le_bytes(rest[at..at + 8].try_into().unwrap());
            at += 8;
            v
        };
        self.time = f(0);
        self.steps = f(0).to_bits();
        self.torque_held_total = f(0).to_bits();
        let primed = rest[24] != 0;
        for i in 0..self.hstate.len() {
            let mut v = [[0.0; 3]; 8];
            for (k, c) in v.iter_mut().flatten().enumerate() {
                // the primed flag byte before the first particle
                *c = f((i == 0 && k == 0) as usize);
            }
            let [acc, alpha, fc, tc, fh, th, ffb, fb_impulse] = v;
            self.motion.set(i, Motion { acc, alpha });
            self.hstate[i] = HydroState { fc, tc, fh, th, ffb, fb_impulse };
            self.n_contacts[i] = f(0) as u32;
        }
        // after the list flag byte
        let x_ref: Option<Vec<V3>> =
            (listed == Some(1)).then(|| (0..n).map(|k| [f((k == 0) as usize), f(0), f(0)]).collect());
        self.p = p;
        let dom = self.cfg.bounds;
        for x in &mut self.p.x {
            (x[0], x[1]) = (wrap(x[0], dom.lx), wrap(x[1], dom.ly));
        }
        (self.primed, self.next_move) = (primed, None);
        self.mobility =
            self.n_contacts.iter().zip(&self.kin).map(|(&n, k)| slip_mobility(n, k.inv_slip_mass)).collect();
        // the list of the checkpointed run (built at its reference positions), so that the pairs
        // are summed in the same order; derived per-entry data follows from it
        self.nl = list_for(&self.cfg, self.cfg.skin * self.cfg.d_p);
        if let Some(x_ref) = x_ref {
            let (nl, p, dom) = (&mut self.nl, &self.p, self.cfg.bounds);
            self.pool.install(|| nl.build_at_reference(&x_ref, p, &dom));
        }
        self.gaps = Vec::new();
        self.springs = Springs { dt: f64::NAN, ..Default::default() };
        Ok(&rest[need..])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::threads::{dense_box, dense_box_of, state_bits};

    /// The force pass over the candidates the impulse pass recorded and over every row give
    /// the same sums: a dense frictional box with walls, run both ways, is bit-identical.
    #[test]
    fn recorded_candidates_and_the_full_scan_agree_bit_for_bit() {
        let run = |factor: f64| {
            let mut dem = dense_box(1, Scheme::Impulse);
            dem.candidate_speed_factor = factor;
            let dt = dem.cfg.dt;
            for _ in 0..300 {
                dem.step(dt, &FluidSource::None).expect("box step");
            }
            (state_bits(&dem), dem.stats.contacts)
        };
        let (recorded, full) = (run(2.0), run(0.0));
        assert!(recorded.1 > 0, "the box has contacts");
        assert!(recorded == full, "candidate pass and full scan differ");
    }

    /// `steps` steps of `dem`: the steps with a neighbour rebuild, and how many drifted inside
    /// the pass.
    fn steps_noting_rebuilds(dem: &mut Dem, steps: usize) -> (Vec<usize>, usize) {
        let (dt, mut rebuilt, mut in_pass) = (dem.cfg.dt, Vec::new(), 0);
        for k in 0..steps {
            let nb = dem.nl.builds;
            dem.step(dt, &FluidSource::None).expect("box step");
            (dem.nl.builds > nb).then(|| rebuilt.push(k));
            in_pass += dem.stats.drift_in_pass as usize;
        }
        (rebuilt, in_pass)
    }

    /// A step that two particles fail stops naming the lower index, in both schemes, with the
    /// Verlet drift inside the pass and in its own: two particles shot through the top wall,
    /// and two with a non-finite velocity, one near each end of the slab order (the slabs'
    /// results merge by the lowest index, not by the order of visit).
    #[test]
    fn a_failing_step_names_the_lowest_numbered_particle() {
        for scheme in [Scheme::Impulse, Scheme::Verlet] {
            for inside in [true, false] {
                for bad in [[0.0, 0.0, 1e6], [f64::NAN, 0.0, 0.0]] {
                    let mut dem = dense_box_of(2, scheme, [6, 7], 300);
                    dem.drift_in_pass = inside;
                    steps_noting_rebuilds(&mut dem, 20);
                    let (nl, fixed) = (&dem.nl, &dem.p.fixed);
                    let mobile_in = |s: usize| nl.order()[nl.rows(s)].iter().map(|&i| i as usize).find(|&i| !fixed[i]);
                    let (a, b) = (mobile_in(nl.slabs() - 1).unwrap(), mobile_in(0).unwrap());
                    let (lo, hi) = (a.min(b), a.max(b));
                    (dem.p.v[lo], dem.p.v[hi]) = (bad, bad);
                    let e = dem.step(dem.cfg.dt, &FluidSource::None).unwrap_err();
                    let case = format!("{scheme}, drift inside {inside}, v = {bad:?}: {e:?}");
                    assert!(e.index == lo && hi > lo, "{case}, expected {lo} (not {hi})");
                }
            }
        }
    }

    /// The drift inside the Verlet pass and in a pass of its own give the same run bit for
    /// bit, with the neighbour rebuilds on the same steps; most steps drift inside the pass.
    /// Boxes of 2 and more slabs (phase 0 drifts both, or its own and the next; a valid box is
    /// at least two cut-offs wide, so it has two slabs at least).
    #[test]
    fn drift_inside_the_verlet_pass_changes_nothing() {
        for (size, n, slabs) in [([3, 3], 63, 2), ([6, 7], 300, 4)] {
            let run = |inside: bool| {
                let mut dem = dense_box_of(2, Scheme::Verlet, size, n);
                dem.drift_in_pass = inside;
                let (rebuilt, in_pass) = steps_noting_rebuilds(&mut dem, 400);
                (state_bits(&dem), rebuilt, in_pass, dem.nl.slabs())
            };
            let ((a, ra, na, sa), (b, rb, nb, _)) = (run(true), run(false));
            assert_eq!(sa, slabs, "{size:?}: slabs");
            assert!(ra.len() >= 2 && ra == rb, "{size:?}: rebuilds {ra:?} vs {rb:?}");
            assert!(na > 200 && nb == 0, "{size:?}: steps drifting in the pass: {na}, {nb}");
            assert!(a == b, "{size:?}: the runs differ");
        }
    }

    /// A Verlet run restored from a checkpoint continues bit for bit, with its neighbour
    /// rebuilds on the same steps (the restored list tests every particle's displacement each
    /// step until its first rebuild, the running one only when its motion bound admits one).
    #[test]
    fn verlet_checkpoint_restart_continues_bit_for_bit() {
        let mut a = dense_box(2, Scheme::Verlet);
        let dt = a.cfg.dt;
        for _ in 0..100 {
            a.step(dt, &FluidSource::None).expect("box step");
        }
        let saved = a.state_bytes();
        let mut b = dense_box(1, Scheme::Verlet);
        assert!(b.restore_bytes(&saved).expect("restore").is_empty());
        let ((rebuilt_a, _), (rebuilt_b, _)) = (steps_noting_rebuilds(&mut a, 200), steps_noting_rebuilds(&mut b, 200));
        assert!(rebuilt_a.len() >= 2 && rebuilt_a == rebuilt_b, "rebuilds {rebuilt_a:?} vs {rebuilt_b:?}");
        assert!(a.stats.contacts > 0 && state_bits(&a) == state_bits(&b), "restart differs");
    }

    /// The touching contacts of the mobile sides (pairs and walls) and the largest overlap of
    /// each mobile particle, relative to the smaller diameter, counted over all pairs at the
    /// current positions.
    fn direct_count(dem: &Dem) -> (u64, Vec<f64>) {
        let (p, dom) = (&dem.p, &dem.cfg.bounds);
        let (mut contacts, mut ov) = (0, vec![0.0f64; p.len()]);
        for i in 0..p.len() {
            let ri = 0.5 * p.d[i];
            for w in [p.x[i][2] - dom.z0, dom.z1 - p.x[i][2]] {
                if w < ri && !p.fixed[i] {
                    (contacts, ov[i]) = (contacts + 1, ov[i].max((ri - w) / p.d[i]));
                }
            }
            for j in i + 1..p.len() {
                let (dist, reach) = (norm(min_image(p.x[i], p.x[j], dom.lx, dom.ly)), ri + 0.5 * p.d[j]);
                if dist < reach {
                    let o = (reach - dist) / p.d[i].min(p.d[j]);
                    for m in [i, j].into_iter().filter(|&m| !p.fixed[m]) {
                        (contacts, ov[m]) = (contacts + 1, ov[m].max(o));
                    }
                }
            }
        }
        (contacts, ov)
    }

    /// The step's counters are those of a direct count at the end of the step, and the overlap
    /// stop names the lowest-numbered particle above the limit with its largest overlap, in both schemes:
    /// a dense box with walls and every ninth particle fixed, on 2 threads (the contacts of a
    /// particle are summed in two slabs' tasks). Overlaps within 10⁻¹² (the reach is summed
    /// in another order here).
    #[test]
    fn step_counters_and_the_overlap_stop_match_a_direct_count() {
        for scheme in [Scheme::Impulse, Scheme::Verlet] {
            let b = dense_box(2, scheme);
            let (cfg, mut parts) = (b.cfg.clone(), b.into_particles());
            for k in (0..parts.len()).step_by(9) {
                (parts.fixed[k], parts.v[k]) = (true, [0.0; 3]);
            }
            let mut dem = Dem::new(cfg, parts).expect("box");
            let dt = dem.cfg.dt;
            for _ in 0..60 {
                dem.step(dt, &FluidSource::None).expect("box step");
            }
            let (contacts, ov) = direct_count(&dem);
            let max = ov.iter().cloned().fold(0.0, f64::max);
            assert!(contacts > 100 && dem.stats.contacts == contacts, "{scheme}: {} vs {contacts}", dem.stats.contacts);
            assert!((dem.stats.max_overlap - max).abs() <= 1e-12 * max, "{scheme}: {} vs {max}", dem.stats.max_overlap);
            // a limit below the largest overlaps: the next steps stop
            let limit = 0.5 * max;
            dem.cfg.max_overlap = limit;
            let e = (0..20).find_map(|_| dem.step(dt, &FluidSource::None).err()).expect("an overlap stop");
            let (_, ov) = direct_count(&dem);
            let first = ov.iter().position(|&o| o > limit).expect("a particle above the limit");
            let above = ov.iter().filter(|&&o| o > limit).count();
            assert!(above >= 2 && e.quantity == "overlap" && e.index == first, "{scheme}: {e:?}, expected {first}");
            assert!((e.value - ov[first]).abs() <= 1e-12 * ov[first], "{scheme}: {} vs {}", e.value, ov[first]);
        }
    }

    /// The periodic wrap lands in [0, l) for one shift, a rounding onto l and positions many
    /// box lengths away; a non-finite coordinate stays non-finite (the drift then stops).
    #[test]
    fn wrap_lands_in_the_box() {
        let l = 3.7;
        for (x, want) in
            [(1.2, 1.2), (-0.5, 3.2), (4.0, 0.3), (-1e-17, 0.0), (-5.0 * l - 0.25, l - 0.25), (7.0 * l + 0.5, 0.5)]
        {
            let y = wrap(x, l);
            assert!((0.0..l).contains(&y) && (y - want).abs() < 1e-12, "wrap({x}) = {y}, want {want}");
        }
        assert!([f64::NAN, f64::INFINITY, f64::NEG_INFINITY].iter().all(|&x| wrap(x, l).is_nan()));
        for x in [1e17, -1e17, 3e300] {
            assert!((0.0..l).contains(&wrap(x, l)), "wrap({x}) = {}", wrap(x, l));
        }
    }

    /// Positions outside the periodic box are moved into it (the pair passes' image shortcut
    /// relies on it): a particle given at x < 0 still meets one approaching it across the
    /// periodic face, in both schemes; particle arrays of unequal length are an error.
    #[test]
    fn positions_are_wrapped_into_the_box_and_arrays_checked() {
        for scheme in [Scheme::Impulse, Scheme::Verlet] {
            let mut p = crate::verify::dry_params(0.3, 0.0);
            p.time.scheme = scheme;
            let cfg = p.validate().expect("valid box");
            let (d, l) = (cfg.d_p, cfg.bounds.lx);
            // the largest listed pair distance (`RowKind::interior`)
            let reach = d + 2.0 * cfg.skin * cfg.d_p;
            let mut parts = Particles::default();
            // 1.1 d apart across the face: the first (the row's owner) 0.5 d farther than `reach`
            // from it, the second given at x < 0 (a missed contact would overlap by 0.5 d)
            parts.push([l - reach - 0.5 * d, 0.5 * l, 0.5 * l], d, cfg.beta, false);
            parts.push([0.6 * d - reach, 0.5 * l, 0.5 * l], d, cfg.beta, true);
            parts.v[0] = [1.0, 0.0, 0.0];
            let mut dem = Dem::new(cfg.clone(), parts.clone()).expect("box");
            assert_eq!(dem.p.x[1][0], (0.6 * d - reach) + l);
            let dt = dem.cfg.dt;
            while dem.time < 0.2 * d {
                dem.step(dt, &FluidSource::None).expect("step");
            }
            assert!(dem.p.v[0][0] < -0.2, "{scheme}: no rebound, v = {:?}", dem.p.v[0]);
            parts.v.pop();
            assert!(matches!(Dem::new(cfg, parts), Err(DemError::Data(_))));
        }
    }
}
