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
//! transient vs Δt).
//!
//! Parallel loops are gathers per particle with a fixed summation order (neighbour rows are
//! sorted by index), so 1 and N threads give bit-identical trajectories; reductions are
//! exact (integer sums, maxima, first indices).

use crate::contact::{Body, ContactLaw, ContactSum, Pair, Spring, damping_ratio};
use crate::coupling::{BedSurface, interpolate, interpolate_vec, locate};
use crate::error::{DemError, StepError};
use crate::hydro::{C_M, Hydro, HydroForce, Sample};
use crate::neighbor::{NeighborList, min_image};
use crate::params::{Config, volume};
use crate::particles::Particles;
use crate::vec3::*;
use rayon::prelude::*;
use schemas::{CouplingGrid, Field, FieldsRef};
use std::sync::atomic::{AtomicU64, Ordering};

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

/// Per-particle integrator state besides [`Particles`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Dyn {
    acc: V3,
    alpha: V3,
    /// Instantaneous contact force and torque, hydrodynamic force, torque and feedback part,
    /// all at the end of the last step.
    fc: V3,
    tc: V3,
    fh: V3,
    th: V3,
    ffb: V3,
    /// Feedback impulse accumulated since the last [`Dem::take_feedback`].
    fb_impulse: V3,
    /// Touching contacts at the end of the last step.
    n_contacts: u32,
}

/// Counters of the last step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepStats {
    pub contacts: u64,
    /// Largest overlap relative to the smaller diameter of the pair.
    pub max_overlap: f64,
    pub torque_held: u64,
    pub neighbor_builds: u64,
}

/// Accumulated wall time per phase of [`Dem::step`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timings {
    pub neighbors: std::time::Duration,
    /// Both contact passes (impulses, then instantaneous normal forces).
    pub contacts: std::time::Duration,
    pub hydro: std::time::Duration,
    /// Drift, velocity update and checks.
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

/// See [`Dem::dist2`]; `builds` is the neighbour-list build it belongs to.
#[derive(Debug, Default)]
struct EntryDist2 {
    bits: Vec<AtomicU64>,
    builds: u64,
}

impl EntryDist2 {
    #[inline(always)]
    fn get(&self, e: usize) -> f64 {
        f64::from_bits(self.bits[e].load(Ordering::Relaxed))
    }

    #[inline(always)]
    fn set(&self, e: usize, v: f64) {
        self.bits[e].store(v.to_bits(), Ordering::Relaxed);
    }
}

/// Per-step buffers, kept between steps so that a step allocates nothing.
#[derive(Debug, Clone, Default)]
struct Scratch {
    contacts: Vec<ContactSum>,
    /// Hydrodynamic terms at the end of the step (all zero without hydrodynamics).
    hydro: Vec<HydroForce>,
    v_new: Vec<V3>,
    w_new: Vec<V3>,
}

/// What the force pass of a step found: the step's counters and the first particle with a
/// non-finite velocity. All exact reductions (sums of integers, maxima, first index), so
/// they do not depend on the thread count.
#[derive(Debug, Clone, Copy, Default)]
struct ForceSummary {
    contacts: u64,
    max_overlap: f64,
    torque_held: u64,
    first_over: Option<usize>,
}

pub struct Dem {
    pub cfg: Config,
    pub p: Particles,
    law: ContactLaw,
    hydro: Hydro,
    nl: NeighborList,
    /// Squared centre distance of every neighbour-list entry at the end of the last step
    /// (the start of the next), so that a pair apart at both ends of a step costs one
    /// distance; written by the row's owner only (relaxed atomics: plain loads and stores).
    dist2: EntryDist2,
    springs: Springs,
    scratch: Scratch,
    pool: rayon::ThreadPool,
    /// Translational inertia (β + C_m) V_p (C_m only with added mass), rotational I_p, body force.
    mass: Vec<f64>,
    mass_phys: Vec<f64>,
    inertia: Vec<f64>,
    body: Vec<V3>,
    dynm: Vec<Dyn>,
    /// Slip mobility n_contacts / m_t of each particle (0 when fixed), see [`Body`].
    mobility: Vec<f64>,
    x_old: Vec<V3>,
    v_pred: Vec<V3>,
    w_pred: Vec<V3>,
    primed: bool,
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

/// n_contacts / m_t with the slip mass m_t = m/(1 + m r²/I) (m without rotation); 0 when fixed.
#[inline]
fn slip_mobility(n_contacts: u32, fixed: bool, rotation: bool, m: f64, inertia: f64, r: f64) -> f64 {
    if fixed {
        return 0.0;
    }
    let m_t = if rotation { m / (1.0 + m * r * r / inertia) } else { m };
    n_contacts.max(1) as f64 / m_t
}

/// The smaller of two optional particle indices (an order-free reduction).
fn first(a: Option<usize>, b: Option<usize>) -> Option<usize> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        _ => a.or(b),
    }
}

/// Stores the end-of-step forces of one particle and its accelerations a, α.
#[allow(clippy::too_many_arguments)]
#[inline]
fn store_forces(
    d: &mut Dyn,
    c: &ContactSum,
    h: &HydroForce,
    fixed: bool,
    rotation: bool,
    body: V3,
    mass: f64,
    inertia: f64,
) {
    d.fc = c.force;
    d.tc = c.torque;
    d.fh = h.force;
    d.th = h.torque;
    d.ffb = h.feedback;
    d.n_contacts = c.n_contacts;
    if fixed {
        d.acc = [0.0; 3];
        d.alpha = [0.0; 3];
    } else {
        d.acc = scale(add(add(c.force, h.force), body), 1.0 / mass);
        d.alpha = if rotation { scale(add(c.torque, h.torque), 1.0 / inertia) } else { [0.0; 3] };
    }
}

impl Dem {
    /// A solver for `particles` under `cfg`; checks the particles against the domain.
    pub fn new(cfg: Config, particles: Particles) -> Result<Self, DemError> {
        let n = particles.len();
        let dom = cfg.domain;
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
            if !(x[2] > dom.z0 && x[2] < dom.z1) || !x.iter().all(|c| c.is_finite()) {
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
        let mass = (0..n).map(|i| (particles.beta[i] + c_m) * volume(particles.d[i])).collect();
        let inertia =
            (0..n).map(|i| std::f64::consts::PI / 60.0 * particles.beta[i] * particles.d[i].powi(5)).collect();
        let body = (0..n)
            .map(|i| if m.body { [0.0, 0.0, -cfg.body_force(particles.d[i], particles.beta[i])] } else { [0.0; 3] })
            .collect();
        let skin = cfg.skin * cfg.d_p;
        Ok(Self {
            law,
            hydro,
            nl: NeighborList::new(skin),
            dist2: EntryDist2::default(),
            springs: Springs { dt: f64::NAN, ..Default::default() },
            scratch: Scratch {
                contacts: vec![ContactSum::default(); n],
                hydro: vec![HydroForce::default(); n],
                v_new: vec![[0.0; 3]; n],
                w_new: vec![[0.0; 3]; n],
            },
            pool,
            mass,
            mass_phys,
            inertia,
            body,
            dynm: vec![Dyn::default(); n],
            mobility: vec![0.0; n],
            x_old: particles.x.clone(),
            v_pred: particles.v.clone(),
            w_pred: particles.omega.clone(),
            primed: false,
            time: 0.0,
            steps: 0,
            stats: StepStats::default(),
            timings: Timings::default(),
            torque_held_total: 0,
            p: particles,
            cfg,
        })
    }

    /// Entries of the neighbour list (each pair is listed from both sides).
    pub fn neighbor_entries(&self) -> usize {
        self.nl.list.len()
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
                Sample { delta: x[2] - 0.5 * self.p.d[i] - self.cfg.domain.z0, ..Default::default() }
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

    /// Particle `k` as a contact partner with contact radius `r`.
    #[inline(always)]
    fn body_of(&self, k: usize, r: f64) -> Body {
        let p = &self.p;
        let (m, inertia) = (self.mass_phys[k], self.inertia[k]);
        Body { r, m, inertia, v_start: p.v[k], w_start: p.omega[k], slip_mobility: self.mobility[k] }
    }

    /// All contacts of particle `i` over the current step (walls included).
    fn contacts_of(&self, i: usize, dt: f64) -> ContactSum {
        let mut acc = ContactSum::default();
        if self.p.fixed[i] {
            return acc;
        }
        let p = &self.p;
        let dom = &self.cfg.domain;
        let ri = 0.5 * p.d[i];
        let bi = self.body_of(i, ri);
        let first = self.nl.start[i] as usize;
        for (e, &j) in self.nl.neighbors(i).iter().enumerate() {
            let j = j as usize;
            let rj = 0.5 * p.d[j];
            let r1 = min_image(p.x[i], p.x[j], dom.lx, dom.ly);
            let (s0, s1) = (self.dist2.get(first + e), dot(r1, r1));
            self.dist2.set(first + e, s1);
            let reach2 = (ri + rj) * (ri + rj);
            if s0 >= reach2 && s1 >= reach2 {
                continue; // apart over the whole step
            }
            let r0 = min_image(self.x_old[i], self.x_old[j], dom.lx, dom.ly);
            let bj = self.body_of(j, rj);
            let pair = Pair {
                r0,
                r1,
                reach: ri + rj,
                spring: self.pair_spring(first + e, j),
                i_red: if p.fixed[j] { bi.inertia } else { bi.inertia * bj.inertia / (bi.inertia + bj.inertia) },
                r_roll: p.d[i] * p.d[j] / (2.0 * (p.d[i] + p.d[j])),
            };
            let ov = self.law.add(&pair, &bi, &bj, dt, &mut acc);
            acc.max_overlap = acc.max_overlap.max(ov / p.d[i].min(p.d[j]));
        }
        let wall = Body {
            r: 0.0,
            m: f64::INFINITY,
            inertia: f64::INFINITY,
            v_start: [0.0; 3],
            w_start: [0.0; 3],
            slip_mobility: 0.0,
        };
        let (z_old, z_new) = (self.x_old[i][2], p.x[i][2]);
        for (r0, r1) in [
            ([0.0, 0.0, dom.z0 - z_old], [0.0, 0.0, dom.z0 - z_new]),
            ([0.0, 0.0, dom.z1 - z_old], [0.0, 0.0, dom.z1 - z_new]),
        ] {
            if r0[2].abs() >= ri && r1[2].abs() >= ri {
                continue;
            }
            let pair = Pair { r0, r1, reach: ri, spring: self.wall_spring(i), i_red: bi.inertia, r_roll: ri };
            let ov = self.law.add(&pair, &bi, &wall, dt, &mut acc);
            acc.max_overlap = acc.max_overlap.max(ov / p.d[i]);
        }
        acc
    }

    /// Normal contact force on `i` for the next position update at the current positions and
    /// velocities, onset forces of pairs closing within `dt` included
    /// ([`ContactLaw::drift_force`]); `v_max` bounds every particle's speed.
    fn drift_force_of(&self, i: usize, dt: f64, v_max: f64) -> V3 {
        let p = &self.p;
        if p.fixed[i] {
            return [0.0; 3];
        }
        let dom = &self.cfg.domain;
        // a partner closes at most at |v_i| + v_max: farther than that times dt, no onset
        let reach_add = (norm(p.v[i]) + v_max) * dt;
        let first = self.nl.start[i] as usize;
        let mut f = [0.0; 3];
        for (e, &j) in self.nl.neighbors(i).iter().enumerate() {
            let j = j as usize;
            let reach = 0.5 * (p.d[i] + p.d[j]);
            let s = self.dist2.get(first + e);
            if s >= (reach + reach_add) * (reach + reach_add) {
                continue;
            }
            let r = min_image(p.x[i], p.x[j], dom.lx, dom.ly);
            let v_ij = sub(p.v[i], p.v[j]);
            if s >= reach * reach && dot(v_ij, r) <= 0.0 {
                continue; // apart and opening
            }
            f = add(f, self.law.drift_force(r, reach, self.pair_spring(first + e, j), v_ij, dt));
        }
        let ri = 0.5 * p.d[i];
        for r in [[0.0, 0.0, dom.z0 - p.x[i][2]], [0.0, 0.0, dom.z1 - p.x[i][2]]] {
            if r[2].abs() < ri + v_max * dt {
                f = add(f, self.law.drift_force(r, ri, self.wall_spring(i), p.v[i], dt));
            }
        }
        f
    }

    /// Makes [`Dem::dist2`] hold the squared distances at the start-of-step positions `x_old`
    /// (after a rebuild of the list, a prime or a restore).
    fn refresh_dist2(&mut self) {
        let (nl, x, dom) = (&self.nl, &self.x_old, &self.cfg.domain);
        let bits: Vec<AtomicU64> = self.pool.install(|| {
            (0..x.len())
                .into_par_iter()
                .with_min_len(CHUNK)
                .flat_map_iter(|i| {
                    nl.neighbors(i).iter().map(move |&j| {
                        let r = min_image(x[i], x[j as usize], dom.lx, dom.ly);
                        AtomicU64::new(dot(r, r).to_bits())
                    })
                })
                .collect()
        });
        self.dist2 = EntryDist2 { bits, builds: nl.builds };
    }

    /// Contact constants of neighbour-list entry `e` (partner `j`).
    #[inline(always)]
    fn pair_spring(&self, e: usize, j: usize) -> Spring {
        match &self.springs.uniform {
            Some(u) => u[self.p.fixed[j] as usize],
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
        let (m, fixed) = (&self.mass_phys, &self.p.fixed);
        let mut mobile = (0..m.len()).filter(|&i| !fixed[i]).map(|i| m[i]);
        let m0 = mobile.next().unwrap_or(1.0);
        let uniform = mobile.all(|mi| mi == m0);
        let m_eff = |i: usize, j: usize| if fixed[j] { m[i] } else { m[i] * m[j] / (m[i] + m[j]) };
        self.springs = if uniform {
            Springs {
                dt,
                builds: self.nl.builds,
                uniform: Some([
                    Spring::matched(k, 0.5 * m0, zeta, dt),
                    Spring::matched(k, m0, zeta, dt),
                    Spring::matched(k, m0, zeta_wall, dt),
                ]),
                ..Default::default()
            }
        } else {
            let nl = &self.nl;
            let entry = self.pool.install(|| {
                (0..m.len())
                    .into_par_iter()
                    .with_min_len(CHUNK)
                    .flat_map_iter(|i| {
                        nl.neighbors(i).iter().map(move |&j| Spring::matched(k, m_eff(i, j as usize), zeta, dt))
                    })
                    .collect()
            });
            let wall = m.iter().map(|&mi| Spring::matched(k, mi, zeta_wall, dt)).collect();
            Springs { dt, builds: self.nl.builds, uniform: None, entry, wall }
        };
    }

    /// The force pass after the velocity update: adds the normal contact forces for the next
    /// position update (for a step of the matched length, onset forces included) to the
    /// contact sums in the scratch buffers, stores the end-of-step forces and a, α, the slip
    /// mobilities, and sums up the step. `v_max` bounds the speed of every mobile particle.
    fn finish_forces(&mut self, v_max: f64) -> ForceSummary {
        let (mut dynm, mut mobility, mut sc) =
            (std::mem::take(&mut self.dynm), std::mem::take(&mut self.mobility), std::mem::take(&mut self.scratch));
        let this = &*self;
        let dt = this.springs.dt;
        let rot = this.cfg.model.rotation;
        let max_ov = this.cfg.max_overlap;
        let (body, mass, inertia, fixed, mass_phys, d) =
            (&this.body, &this.mass, &this.inertia, &this.p.fixed, &this.mass_phys, &this.p.d);
        let summary = this.pool.install(|| {
            (&mut dynm, &mut mobility, &mut sc.contacts, &sc.hydro)
                .into_par_iter()
                .enumerate()
                .with_min_len(CHUNK)
                .map(|(i, (dy, mob, c, h))| {
                    c.force = add(c.force, this.drift_force_of(i, dt, v_max));
                    store_forces(dy, c, h, fixed[i], rot, body[i], mass[i], inertia[i]);
                    *mob = slip_mobility(c.n_contacts, fixed[i], rot, mass_phys[i], inertia[i], 0.5 * d[i]);
                    ForceSummary {
                        contacts: c.n_contacts as u64,
                        max_overlap: c.max_overlap,
                        torque_held: h.torque_held as u64,
                        first_over: (c.max_overlap > max_ov).then_some(i),
                    }
                })
                .reduce(ForceSummary::default, |a, b| ForceSummary {
                    contacts: a.contacts + b.contacts,
                    max_overlap: a.max_overlap.max(b.max_overlap),
                    torque_held: a.torque_held + b.torque_held,
                    first_over: first(a.first_over, b.first_over),
                })
        });
        (self.dynm, self.mobility, self.scratch) = (dynm, mobility, sc);
        summary
    }

    /// Largest speed of a mobile particle (an exact maximum: independent of the thread count).
    fn max_speed(&self) -> f64 {
        let (v, fixed) = (&self.p.v, &self.p.fixed);
        self.pool.install(|| {
            (0..v.len())
                .into_par_iter()
                .with_min_len(CHUNK)
                .filter(|&i| !fixed[i])
                .map(|i| norm(v[i]))
                .reduce(|| 0.0, f64::max)
        })
    }

    fn rebuild_if_needed(&mut self) {
        let dom = self.cfg.domain;
        let (nl, p) = (&mut self.nl, &self.p);
        self.pool.install(|| {
            if nl.needs_rebuild(p, &dom) {
                nl.build(p, &dom);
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
        self.refresh_dist2();
        let mut sc = std::mem::take(&mut self.scratch);
        let this = &*self;
        this.pool.install(|| {
            (&mut sc.contacts, &mut sc.hydro).into_par_iter().enumerate().with_min_len(CHUNK).for_each(|(i, (c, h))| {
                *c = this.contacts_of(i, 0.0);
                *h = this.hydro_at(fluid, i, this.p.x[i], this.p.v[i], this.p.omega[i]);
            })
        });
        self.scratch = sc;
        self.finish_forces(self.max_speed());
        self.primed = true;
    }

    /// Re-evaluates the hydrodynamic terms at the current state with new fluid fields.
    pub fn refresh_hydro(&mut self, fluid: &FluidSource<'_>) {
        if !self.primed {
            return self.prime(fluid);
        }
        let n = self.p.len();
        let this = &*self;
        let hs: Vec<HydroForce> = this.pool.install(|| {
            (0..n)
                .into_par_iter()
                .with_min_len(CHUNK)
                .map(|i| this.hydro_at(fluid, i, this.p.x[i], this.p.v[i], this.p.omega[i]))
                .collect()
        });
        for (i, h) in hs.iter().enumerate() {
            let cs = ContactSum { force: self.dynm[i].fc, torque: self.dynm[i].tc, ..Default::default() };
            self.set_forces(i, &cs, h);
        }
    }

    fn set_forces(&mut self, i: usize, c: &ContactSum, h: &HydroForce) {
        let (fixed, rot) = (self.p.fixed[i], self.cfg.model.rotation);
        store_forces(&mut self.dynm[i], c, h, fixed, rot, self.body[i], self.mass[i], self.inertia[i]);
    }

    /// One DEM step of length `dt`: drift (pass 1), neighbour list, hydrodynamic terms
    /// (pass 2, when enabled), contact impulses and velocity update (pass 3, into separate
    /// buffers: the contacts read the neighbours' start-of-step velocities), forces for the
    /// next drift (pass 4).
    pub fn step(&mut self, dt: f64, fluid: &FluidSource<'_>) -> Result<(), StepError> {
        if !self.primed {
            self.prime(fluid);
        }
        let t_start = std::time::Instant::now();
        let dom = self.cfg.domain;
        let rotation = self.cfg.model.rotation;
        // 1. drift and predictors; the first particle outside the domain or not finite
        let left = {
            let dynm = &self.dynm;
            let fixed = &self.p.fixed;
            let (x, v, w) = (&mut self.p.x, &self.p.v, &self.p.omega);
            let (xo, vp, wp) = (&mut self.x_old, &mut self.v_pred, &mut self.w_pred);
            self.pool.install(|| {
                (x, xo, vp, wp)
                    .into_par_iter()
                    .enumerate()
                    .with_min_len(CHUNK)
                    .map(|(i, (x, xo, vp, wp))| {
                        *xo = *x;
                        if fixed[i] {
                            *vp = [0.0; 3];
                            *wp = [0.0; 3];
                            return None;
                        }
                        let a = dynm[i].acc;
                        let mut xn = add(*x, axpy(scale(v[i], dt), 0.5 * dt * dt, a));
                        xn[0] = xn[0].rem_euclid(dom.lx);
                        xn[1] = xn[1].rem_euclid(dom.ly);
                        // rem_euclid can round up to l itself
                        if xn[0] >= dom.lx {
                            xn[0] = 0.0;
                        }
                        if xn[1] >= dom.ly {
                            xn[1] = 0.0;
                        }
                        *x = xn;
                        *vp = axpy(v[i], dt, a);
                        *wp = if rotation { axpy(w[i], dt, dynm[i].alpha) } else { [0.0; 3] };
                        (!(xn.iter().all(|c| c.is_finite()) && xn[2] > dom.z0 && xn[2] < dom.z1)).then_some(i)
                    })
                    .reduce(|| None, first)
            })
        };
        if let Some(i) = left {
            let x = self.p.x[i];
            let (quantity, value) =
                if x.iter().all(|c| c.is_finite()) { ("z", x[2]) } else { ("x", x[0] + x[1] + x[2]) };
            return Err(StepError {
                index: i,
                quantity,
                value,
                message: format!("particle left the domain ({}, {}) or is not finite", dom.z0, dom.z1),
            });
        }
        let t0 = std::time::Instant::now();
        // 2. neighbours
        self.rebuild_if_needed();
        if self.dist2.builds != self.nl.builds || self.dist2.bits.len() != self.nl.list.len() {
            self.refresh_dist2();
        }
        self.match_springs(dt);
        let t1 = std::time::Instant::now();
        // 3. hydrodynamic terms at (x_{n+1}, v*)
        let mut sc = std::mem::take(&mut self.scratch);
        let mut dynm = std::mem::take(&mut self.dynm);
        let this = &*self;
        if this.cfg.model.hydrodynamic() {
            this.pool.install(|| {
                sc.hydro.par_iter_mut().enumerate().with_min_len(CHUNK).for_each(|(i, h)| {
                    *h = this.hydro_at(fluid, i, this.p.x[i], this.v_pred[i], this.w_pred[i]);
                })
            });
        }
        let t2 = std::time::Instant::now();
        // 4. contact impulses and velocity update; the largest new speed, the first non-finite
        let c_m_v = this.cfg.model.added_mass;
        let (mass, inertia, body, fixed, d) = (&this.mass, &this.inertia, &this.body, &this.p.fixed, &this.p.d);
        let (v, w) = (&this.p.v, &this.p.omega);
        let (v_max, bad) = this.pool.install(|| {
            (&mut sc.contacts, &sc.hydro, &mut sc.v_new, &mut sc.w_new, &mut dynm)
                .into_par_iter()
                .enumerate()
                .with_min_len(CHUNK)
                .map(|(i, (c, h, vn, wn, dy))| {
                    *c = this.contacts_of(i, dt);
                    if fixed[i] {
                        (*vn, *wn) = (v[i], w[i]);
                        return (0.0, None);
                    }
                    let imp = add(add(c.impulse, scale(add(dy.fh, h.force), 0.5 * dt)), scale(body[i], dt));
                    *vn = axpy(v[i], 1.0 / mass[i], imp);
                    let mut fbi = scale(add(dy.ffb, h.feedback), 0.5 * dt);
                    if c_m_v {
                        fbi = axpy(fbi, -C_M * volume(d[i]), sub(*vn, v[i])); // −C_m V_p dv/dt (eq. 21)
                    }
                    dy.fb_impulse = add(dy.fb_impulse, fbi);
                    *wn = if rotation {
                        let ang = add(c.ang_impulse, scale(add(dy.th, h.torque), 0.5 * dt));
                        axpy(w[i], 1.0 / inertia[i], ang)
                    } else {
                        w[i]
                    };
                    let finite = vn.iter().chain(wn.iter()).all(|c| c.is_finite());
                    (norm(*vn), (!finite).then_some(i))
                })
                .reduce(|| (0.0, None), |a, b| (a.0.max(b.0), first(a.1, b.1)))
        });
        std::mem::swap(&mut self.p.v, &mut sc.v_new);
        std::mem::swap(&mut self.p.omega, &mut sc.w_new);
        (self.scratch, self.dynm) = (sc, dynm);
        // 5. forces for the next drift
        let summary = self.finish_forces(v_max);
        let t3 = std::time::Instant::now();
        self.timings.neighbors += t1 - t0;
        self.timings.hydro += t2 - t1;
        self.timings.contacts += t3 - t2;
        self.timings.integrate += t0 - t_start;
        self.stats = StepStats {
            contacts: summary.contacts,
            max_overlap: summary.max_overlap,
            torque_held: summary.torque_held,
            neighbor_builds: self.nl.builds,
        };
        self.torque_held_total += summary.torque_held;
        self.time += dt;
        self.steps += 1;
        if let Some(i) = summary.first_over {
            return Err(StepError {
                index: i,
                quantity: "overlap",
                value: self.scratch.contacts[i].max_overlap,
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

    /// The feedback impulse per particle since the last call, divided by `dt`: the mean
    /// F_d + F_l + F_am over the interval (eq. 44 before the minus sign and the kernel).
    pub fn take_feedback(&mut self, dt: f64) -> Vec<V3> {
        self.dynm.iter_mut().map(|d| scale(std::mem::take(&mut d.fb_impulse), 1.0 / dt)).collect()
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
        let (p, dom) = (&self.p, &self.cfg.domain);
        let mut e = 0.0;
        for i in 0..p.len() {
            for &j in self.nl.neighbors(i) {
                let j = j as usize;
                let dij = 0.5 * (p.d[i] + p.d[j]) - norm(min_image(p.x[i], p.x[j], dom.lx, dom.ly));
                if dij > 0.0 {
                    // each pair is seen from both sides (fixed rows are empty: count once there)
                    e += if p.fixed[j] { 0.5 } else { 0.25 } * self.cfg.k_c * dij * dij;
                }
            }
            let r = 0.5 * p.d[i];
            for gap in [p.x[i][2] - dom.z0, dom.z1 - p.x[i][2]] {
                if r > gap && !p.fixed[i] {
                    e += 0.5 * self.cfg.k_c * (r - gap) * (r - gap);
                }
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
        for d in &self.dynm {
            for v in [d.acc, d.alpha, d.fc, d.tc, d.fh, d.th, d.ffb, d.fb_impulse] {
                for c in v {
                    b.extend_from_slice(&c.to_le_bytes());
                }
            }
            b.extend_from_slice(&(d.n_contacts as f64).to_le_bytes());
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
        let need = 8 * 3 + 1 + p.len() * 8 * 25;
        if rest.len() < need {
            return Err(DemError::Data(format!(
                "checkpoint truncated: {} bytes after particles, need {need}",
                rest.len()
            )));
        }
        let mut at = 0;
        let mut f = || {
            let v = f64::from_le_bytes(rest[at..at + 8].try_into().unwrap());
            at += 8;
            v
        };
        self.time = f();
        self.steps = f().to_bits();
        self.torque_held_total = f().to_bits();
        let primed = rest[24] != 0;
        at = 25;
        let mut f = || {
            let v = f64::from_le_bytes(rest[at..at + 8].try_into().unwrap());
            at += 8;
            v
        };
        for d in self.dynm.iter_mut() {
            let mut v = [[0.0; 3]; 8];
            for c in v.iter_mut().flatten() {
                *c = f();
            }
            let [acc, alpha, fc, tc, fh, th, ffb, fb_impulse] = v;
            *d = Dyn { acc, alpha, fc, tc, fh, th, ffb, fb_impulse, n_contacts: f() as u32 };
        }
        self.p = p;
        self.primed = primed;
        let rot = self.cfg.model.rotation;
        self.mobility = (0..self.p.len())
            .map(|i| {
                slip_mobility(
                    self.dynm[i].n_contacts,
                    self.p.fixed[i],
                    rot,
                    self.mass_phys[i],
                    self.inertia[i],
                    0.5 * self.p.d[i],
                )
            })
            .collect();
        // derived per-entry data belongs to the old list: rebuilt from the restored state
        self.nl = NeighborList::new(self.cfg.skin * self.cfg.d_p);
        self.dist2 = EntryDist2::default();
        self.springs = Springs { dt: f64::NAN, ..Default::default() };
        self.rebuild_if_needed();
        Ok(&rest[need..])
    }
}
