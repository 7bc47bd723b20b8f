//! Bed generation as in the paper (section 2): a hexagonal layer of fixed particles on the
//! bottom wall, every second one lifted by U(d/2, d), then sedimentation of the rest, from a
//! loose jittered lattice, in fluid at rest (Stokes drag, body force, the scene's collision
//! model) until at rest. Seeded: the same seed gives the same bed.

use crate::error::DemError;
use crate::params::{Config, Coupling, DragLaw, Model};
use crate::particles::Particles;
use crate::solver::{Dem, FluidSource};
use crate::vec3::V3;
use schemas::ParamError;

/// SplitMix64: a small seeded generator (no external RNG crate needed).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
}

/// The fixed bottom layer: hexagonal, spacing ≥ d_max, an even number of rows so that it is
/// periodic; every second particle lifted by U(d/2, d).
pub fn hex_layer(cfg: &Config, rng: &mut Rng) -> Particles {
    let d = cfg.d_p;
    let d_max = d * (1.0 + cfg.polydispersity);
    let dom = cfg.bounds;
    let nx = ((dom.lx / d_max).floor() as usize).max(1);
    let mut ny = ((dom.ly / (d_max * 3f64.sqrt() / 2.0)).floor() as usize).max(2);
    ny -= ny % 2;
    let (ax, ay) = (dom.lx / nx as f64, dom.ly / ny as f64);
    let mut p = Particles::default();
    for j in 0..ny {
        for i in 0..nx {
            let x = (i as f64 + 0.5 * (j % 2) as f64) * ax;
            let lift = if (i + j * nx) % 2 == 1 { rng.range(0.5 * d, d) } else { 0.0 };
            p.push([x, (j as f64 + 0.5) * ay, dom.z0 + 0.5 * d + lift], d, cfg.beta, true);
        }
    }
    p
}

/// "At rest": rms speed of the mobile particles below this fraction of the Stokes settling
/// speed. The tangential law (eq. 35) has no static friction, so a bed creeps slowly (speed ≈
/// load/η_t) instead of freezing; a strict max-speed criterion would never be met.
pub const REST_RMS: f64 = 0.01;

/// A sedimentation under way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleProgress {
    pub time: f64,
    /// The time after which it stops whether at rest or not.
    pub time_max: f64,
    /// rms speed of the mobile particles relative to the Stokes settling speed (at rest below
    /// [`REST_RMS`]).
    pub speed: f64,
}

/// Outcome of a sedimentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleReport {
    pub steps: u64,
    pub time: f64,
    /// rms speed of the mobile particles at the end, relative to the Stokes settling speed.
    pub final_speed: f64,
}

/// Above this Shields number the bed settles under the body force of this one: the packing's
/// geometry does not depend on the weight (only the overlaps, weight/k, do), while the time
/// to settle grows as Θ (the Stokes settling speed falls as 1/Θ): Θ = 10 took > 90 s here,
/// Θ = 1e4 did not end. Every shipped scene has Θ ≤ 0.16, settled as before.
pub const SETTLE_SHIELDS_MAX: f64 = 1.0;

/// Generates the bed of `cfg` (hexagonal layer + sedimentation of `n_particles − layer`).
pub fn generate(cfg: &Config) -> Result<(Particles, SettleReport), DemError> {
    generate_with(cfg, &mut |_| {})
}

/// [`generate`], calling `progress` with the sedimentation's state every 200 steps.
pub fn generate_with(
    cfg: &Config,
    progress: &mut dyn FnMut(&SettleProgress),
) -> Result<(Particles, SettleReport), DemError> {
    let mut rng = Rng::new(cfg.seed);
    let mut p = hex_layer(cfg, &mut rng);
    let n_fixed = p.len();
    let n_rest = cfg.n_particles.saturating_sub(p.len());
    let d = cfg.d_p;
    let d_max = d * (1.0 + cfg.polydispersity);
    let dom = cfg.bounds;
    let s = 1.2 * d_max;
    let (nx, ny) = ((dom.lx / s).floor() as usize, (dom.ly / s).floor() as usize);
    let per_layer = (nx * ny).max(1);
    let layers = n_rest.div_ceil(per_layer);
    let z_start = dom.z0 + 2.0 * d + 0.5 * s;
    let top = z_start + layers as f64 * s;
    if top > dom.z1 - d_max {
        return Err(ParamError::new(
            "bed.n_particles",
            cfg.n_particles,
            format!("a count whose loose initial stack fits below bed.lz (needs lz >= {:.4})", top + d_max),
        )
        .into());
    }
    let (ax, ay) = (dom.lx / nx as f64, dom.ly / ny as f64);
    let jit = 0.5 * (s - d_max) * 0.9;
    for n in 0..n_rest {
        let (l, c) = (n / per_layer, n % per_layer);
        let (i, j) = (c % nx, c / nx);
        let di = d * (1.0 + cfg.polydispersity * rng.range(-1.0, 1.0));
        let x = [
            ((i as f64 + 0.5) * ax + rng.range(-jit, jit)).rem_euclid(dom.lx),
            ((j as f64 + 0.5) * ay + rng.range(-jit, jit)).rem_euclid(dom.ly),
            z_start + l as f64 * s + rng.range(-jit, jit),
        ];
        p.push(x, di, cfg.beta, false);
    }
    // in memory order along the solver's sweep, before and after the particles fall
    spatial_order(&mut p, n_fixed, cfg.d_p);
    let report = sediment(cfg, &mut p, progress)?;
    spatial_order(&mut p, n_fixed, cfg.d_p);
    Ok((p, report))
}

/// Orders the particles from `first` on by cell of size `h` along y, then z, then x: the
/// solver sweeps its slabs along a periodic axis (y in a square box), so a slab's particles and
/// their partners in the next slab then lie together in memory. The particles before `first`
/// (the fixed layer) keep their order.
pub fn spatial_order(p: &mut Particles, first: usize, h: f64) {
    let key = |x: V3| [x[1], x[2], x[0]].map(|c| (c / h).floor() as i64);
    let mut idx: Vec<usize> = (first..p.len()).collect();
    idx.sort_by_key(|&i| key(p.x[i])); // stable: index order inside a cell
    let perm: Vec<usize> = (0..first).chain(idx).collect();
    fn apply<T: Copy>(v: &mut Vec<T>, perm: &[usize]) {
        *v = perm.iter().map(|&i| v[i]).collect();
    }
    apply(&mut p.x, &perm);
    apply(&mut p.v, &perm);
    apply(&mut p.omega, &perm);
    apply(&mut p.d, &perm);
    apply(&mut p.beta, &perm);
    apply(&mut p.fixed, &perm);
}

/// Lets the mobile particles settle in fluid at rest until at rest ([`REST_RMS`], checked every
/// 200 steps), under the body force of Θ ≤ [`SETTLE_SHIELDS_MAX`].
pub fn sediment(
    cfg: &Config,
    p: &mut Particles,
    progress: &mut dyn FnMut(&SettleProgress),
) -> Result<SettleReport, DemError> {
    let mut c = cfg.clone();
    c.shields = c.shields.min(SETTLE_SHIELDS_MAX);
    c.model = Model {
        undisturbed: false,
        drag: Some(DragLaw::Stokes),
        lift: false,
        added_mass: false,
        body: true,
        hydro_torque: cfg.model.rotation,
        coupling: Coupling::OneWay,
        ..cfg.model
    };
    let w_s = c.body_force(c.d_p, c.beta) * c.re_tau / (3.0 * std::f64::consts::PI * c.d_p);
    let t_max = 50.0 * (c.bounds.z1 - c.bounds.z0) / w_s + 200.0 * c.derived().tau_p;
    let mut dem = Dem::new(c, std::mem::take(p))?;
    let dt = dem.cfg.dt;
    let n_mobile = dem.particles().n_mobile().max(1) as f64;
    let mut speed = f64::INFINITY;
    while dem.time < t_max && speed >= REST_RMS {
        for _ in 0..200 {
            dem.step(dt, &FluidSource::Quiescent)?;
        }
        let v2: f64 = (0..dem.particles().len())
            .filter(|i| !dem.particles().fixed[*i])
            .map(|i| crate::vec3::dot(dem.particles().v[i], dem.particles().v[i]))
            .sum();
        speed = (v2 / n_mobile).sqrt() / w_s;
        progress(&SettleProgress { time: dem.time, time_max: t_max, speed });
    }
    let report = SettleReport { steps: dem.steps, time: dem.time, final_speed: speed };
    *p = dem.into_particles();
    for (v, w) in p.v.iter_mut().zip(p.omega.iter_mut()) {
        *v = [0.0; 3];
        *w = [0.0; 3];
    }
    Ok(report)
}

/// Volume fraction profile over horizontal slabs `[z_k, z_k + h)` (exact sphere–slab volumes).
pub fn phi_profile(p: &Particles, lx: f64, ly: f64, z0: f64, h: f64, n: usize) -> Vec<f64> {
    let mut v = vec![0.0; n];
    for i in 0..p.len() {
        let (zc, r) = (p.x[i][2], 0.5 * p.d[i]);
        // ∫ π (r² − (z − zc)²) dz between a and b, clipped to the sphere
        let cap = |a: f64, b: f64| {
            let (a, b) = ((a - zc).max(-r), (b - zc).min(r));
            if b <= a { 0.0 } else { std::f64::consts::PI * (r * r * (b - a) - (b * b * b - a * a * a) / 3.0) }
        };
        let k0 = (((zc - r - z0) / h).floor().max(0.0)) as usize;
        let k1 = (((zc + r - z0) / h).floor() as usize).min(n.saturating_sub(1));
        for (k, vk) in v.iter_mut().enumerate().take(k1 + 1).skip(k0) {
            *vk += cap(z0 + k as f64 * h, z0 + (k + 1) as f64 * h);
        }
    }
    let slab = lx * ly * h;
    v.iter().map(|x| x / slab).collect()
}

/// Mean φ of the bed interior: slabs from 3 d above the wall to 2 d below the highest slab
/// with φ ≥ 0.3, and the profile itself (slab height d/4).
pub fn interior_packing(p: &Particles, cfg: &Config) -> (f64, Vec<f64>) {
    let d = cfg.d_p;
    let h = 0.25 * d;
    let n = ((cfg.bounds.z1 - cfg.bounds.z0) / h).ceil() as usize;
    let prof = phi_profile(p, cfg.bounds.lx, cfg.bounds.ly, cfg.bounds.z0, h, n);
    let top = prof.iter().rposition(|v| *v >= 0.3).unwrap_or(0);
    let (k0, k1) = ((3.0 * d / h) as usize, top.saturating_sub((2.0 * d / h) as usize));
    let mean = if k1 > k0 { prof[k0..k1].iter().sum::<f64>() / (k1 - k0) as f64 } else { f64::NAN };
    (mean, prof)
}
