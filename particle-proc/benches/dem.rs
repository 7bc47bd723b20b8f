//! Throughput benchmark (not a test): particle-steps per second.
//!
//! 1. The LAMMPS anchor configuration (LAMMPS input deck `lammps-dense.in`, BENCHMARKS.md): fcc lattice at
//!    reduced density 1.3326 (φ ≈ 0.70), d = 1, mass 1, k_n = 2e5, γ_n = 50 (→ e_n = 0.883),
//!    Δt = 1e-4, random velocities at T = 100, skin 0.1, 100 warm-up + 1000 timed steps;
//!    normal only (gran/hooke, dampflag 0) and with friction μ = 0.5 (≈ gran/hooke/history).
//!    Differences: walls at z instead of periodic z; our tangential law is eq. 35, not a
//!    history spring.
//! 2. A settled bed of the paper's parameters: collisions only, and the full EL3 model with
//!    interpolation, bed surface and deposition every coupling step.
//!
//! 3. `build`: the neighbour-list build alone on the anchor box (ns per particle).
//!
//! Run: `cargo bench -p particle-proc --bench dem -- [n] [anchor|bed|build] [t1|t2]`.

use particle_proc::bedgen::{Rng, generate};
use particle_proc::neighbor::NeighborList;
use particle_proc::params::{Coupling, DepositionMethod, ParticleParams, Preset, Scheme};
use particle_proc::particles::Particles;
use particle_proc::role::ParticleRole;
use particle_proc::solver::{Dem, FluidSource};
use particle_proc::verify::threads::shear_fields;
use schemas::solver::CoupledSolver;
use schemas::{CouplingGrid, NodeFields};
use std::time::Instant;

fn lammps_box(n: usize, friction: bool, threads: usize, scheme: Scheme) -> Dem {
    let a = (4.0f64 / 1.3326).cbrt();
    let l = n as f64 * a;
    let mut p = ParticleParams::default();
    p.model.preset = Preset::Dry;
    p.model.coupling = Coupling::Dry;
    p.model.body = Some(false);
    p.model.tangential = Some(friction);
    p.model.rotation = Some(friction);
    p.model.rolling = Some(false);
    p.physics.d_p = 1.0;
    p.physics.beta = 1.9099; // mass π/6 · 1.9099 = 1.000
    p.collision.k_c = 2e5;
    // LAMMPS: F = −m_eff γ_n v_n with m_eff = 1/2 → η = 25 = 2ζ√(k m_eff) → ζ, e
    let zeta = 25.0 / (2.0 * (2e5f64 * 0.5).sqrt());
    p.collision.e_n = (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
    p.collision.mu_c = 0.5;
    p.collision.skin = 0.1;
    p.collision.max_overlap = 0.5;
    p.time.dt = Some(1e-4);
    p.time.scheme = scheme;
    (p.domain.lx, p.domain.ly, p.domain.lz, p.bed.n_particles) = (l, l, l + 0.5, Some(0));
    p.threads = threads;
    let cfg = p.validate().expect("anchor parameters");
    let basis = [[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]];
    let mut parts = Particles::default();
    let mut rng = Rng::new(4928459);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                for b in basis {
                    let x = [(i as f64 + b[0] + 0.25) * a, (j as f64 + b[1] + 0.25) * a, (k as f64 + b[2]) * a + 0.5];
                    parts.push(x, 1.0, cfg.beta, false);
                    let m = parts.len() - 1;
                    parts.v[m] = [0, 1, 2].map(|_| 2.0 * rng.uniform() - 1.0);
                }
            }
        }
    }
    // the deck's `velocity all create 100.0 … loop geom`: uniform components (its default
    // `dist uniform`), no net momentum (`mom yes`), scaled to T = 100 over 3N − 3 degrees of
    // freedom (mass 1)
    let np = parts.len() as f64;
    let mean = parts.v.iter().fold([0.0; 3], |s, v| [s[0] + v[0], s[1] + v[1], s[2] + v[2]]).map(|c| c / np);
    parts.v.iter_mut().for_each(|v| *v = [v[0] - mean[0], v[1] - mean[1], v[2] - mean[2]]);
    let sum2: f64 = parts.v.iter().map(|v| v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sum();
    let f = (100.0 * (3.0 * np - 3.0) / sum2).sqrt();
    parts.v.iter_mut().for_each(|v| *v = v.map(|c| c * f));
    Dem::new(cfg, parts).expect("anchor box")
}

/// CPU time of this process (user + system, all threads) from /proc/self/stat, in seconds:
/// the load-independent measure on a shared machine (LAMMPS prints its "CPU use" likewise).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // fields after the parenthesised command name; utime and stime are fields 14 and 15
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    // (field 3, the state, is the first after the parenthesis; ticks of 1/100 s)
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |k: usize| f.get(k).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
    (tick(11) + tick(12)) / 100.0
}

struct Split {
    rate: f64,
    /// Particle-steps per CPU second.
    cpu_rate: f64,
    /// Particle-steps per second of the fastest 100-step block (the anchor only): less
    /// sensitive to other guests' load than the mean.
    best_block: Option<f64>,
    neighbors: f64,
    contacts: f64,
    hydro: f64,
    integrate: f64,
    deposition: f64,
    /// Touching contacts (each side counted) and listed pairs (each once, as LAMMPS counts a
    /// half list) per mobile particle at the end.
    touching: f64,
    pairs: f64,
    /// Neighbour-list builds during the timed steps.
    builds: u64,
}

fn report(name: &str, threads: usize, s: &Split) {
    let total = s.neighbors + s.contacts + s.hydro + s.integrate + s.deposition;
    let pct = |v: f64| 100.0 * v / total;
    println!(
        "| {name} | {threads} | {:.2} M | {} | {:.2} M | {:.1} / {:.1} | {:.0} % | {:.0} % | {:.0} % | {:.0} % | {:.0} % | {} |",
        s.rate / 1e6,
        s.best_block.map_or("–".to_string(), |b| format!("{:.2} M", b / 1e6)),
        s.cpu_rate / 1e6,
        s.touching,
        s.pairs,
        pct(s.neighbors),
        pct(s.contacts),
        pct(s.hydro),
        pct(s.integrate),
        pct(s.deposition),
        s.builds
    );
}

/// The split of `dem`'s timings since they were reset and its list builds since `builds0`.
fn split_of(dem: &Dem, builds0: u64, wall: f64, cpu: f64, psteps: f64, deposition: f64) -> Split {
    let t = dem.timings;
    Split {
        rate: psteps / wall,
        cpu_rate: psteps / cpu,
        best_block: None,
        neighbors: t.neighbors.as_secs_f64(),
        contacts: t.contacts.as_secs_f64(),
        hydro: t.hydro.as_secs_f64(),
        integrate: t.integrate.as_secs_f64(),
        deposition,
        touching: dem.stats.contacts as f64 / dem.particles().n_mobile() as f64,
        pairs: dem.neighbor_pairs() as f64 / dem.particles().n_mobile() as f64,
        builds: dem.stats.neighbor_builds - builds0,
    }
}

fn anchor(n: usize, friction: bool, threads: usize, scheme: Scheme) -> Split {
    let mut dem = lammps_box(n, friction, threads, scheme);
    for _ in 0..100 {
        dem.step(1e-4, &FluidSource::None).expect("warm-up");
    }
    dem.timings = Default::default();
    let builds0 = dem.stats.neighbor_builds;
    let (t0, c0) = (Instant::now(), cpu_seconds());
    let (steps, block) = (1000, 100);
    let mut best = f64::INFINITY;
    for _ in 0..steps / block {
        let tb = Instant::now();
        // one job of the solver's pool per block (as the deck's runs of 100 steps)
        dem.steps_with(block, 1e-4, &FluidSource::None, |_| {}).expect("anchor step");
        best = best.min(tb.elapsed().as_secs_f64());
    }
    let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
    let n = dem.particles().len();
    Split { best_block: Some((n * block) as f64 / best), ..split_of(&dem, builds0, wall, cpu, (n * steps) as f64, 0.0) }
}

/// The neighbour-list build alone (the `neighbours` column, per build): the anchor box after its
/// warm-up, built `reps` times on one thread; mean and fastest ns per particle.
fn list_builds(n: usize, reps: usize) -> (f64, f64) {
    let mut dem = lammps_box(n, false, 1, Scheme::Verlet);
    for _ in 0..100 {
        dem.step(1e-4, &FluidSource::None).expect("warm-up");
    }
    let (p, dom) = (dem.particles(), dem.cfg.bounds);
    let mut nl = NeighborList::new(dem.cfg.skin * dem.cfg.d_p).with_pair_groups();
    let (mut total, mut best) = (0.0, f64::INFINITY);
    for _ in 0..reps {
        let t = Instant::now();
        dem.install(|| nl.build(&p.x, p, &dom));
        let s = t.elapsed().as_secs_f64();
        (total, best) = (total + s, best.min(s));
    }
    let per = 1e9 / p.len() as f64;
    (total / reps as f64 * per, best * per)
}

fn bed_params(threads: usize, n: usize) -> ParticleParams {
    let mut p = particle_proc::verify::bed::bed_params(n);
    p.threads = threads;
    p
}

fn bed_collisions(bed: &Particles, threads: usize, steps: usize, scheme: Scheme) -> Split {
    let mut p = bed_params(threads, bed.len());
    p.model.preset = Preset::Dry;
    p.model.coupling = Coupling::Dry;
    p.time.scheme = scheme;
    let mut dem = Dem::new(p.validate().unwrap(), bed.clone()).unwrap();
    let dt = dem.cfg.dt;
    dem.step(dt, &FluidSource::None).unwrap();
    dem.timings = Default::default();
    let builds0 = dem.stats.neighbor_builds;
    let (t0, c0) = (Instant::now(), cpu_seconds());
    for _ in 0..steps {
        dem.step(dt, &FluidSource::None).expect("bed step");
    }
    let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
    split_of(&dem, builds0, wall, cpu, (dem.particles().n_mobile() * steps) as f64, 0.0)
}

fn bed_full(bed: &Particles, threads: usize, couplings: usize, substeps: u32, two_step: bool) -> Split {
    let mut p = bed_params(threads, bed.len());
    p.deposition.method = if two_step { DepositionMethod::TwoStep } else { DepositionMethod::Direct };
    p.time.substeps = substeps;
    let mut role = ParticleRole::new(p.validate().unwrap(), bed.clone()).unwrap();
    let dom = role.config().bounds;
    let d = role.config().d_p;
    // a grid like the paper's: Δx ≈ 1.5 d, Δy ≈ 0.5 d, Δz ≈ 0.1 d near… uniform 0.2 d here
    let n = [(dom.lx / (1.5 * d)) as usize, (dom.ly / (0.5 * d)) as usize, (dom.z1 / (0.2 * d)) as usize + 1];
    let g = CouplingGrid::uniform(n, dom.lx, dom.ly, dom.z0, dom.z1).unwrap();
    role.set_grid(g.clone()).unwrap();
    let fields = shear_fields(&g, role.inputs());
    let dt = substeps as f64 * role.config().dt;
    let mut out = NodeFields::zeros(role.outputs(), g.n_nodes());
    let mut dep = 0.0;
    let builds0 = role.dem().stats.neighbor_builds;
    let (t0, c0) = (Instant::now(), cpu_seconds());
    for s in 0..couplings as u64 {
        role.advance(s, s as f64 * dt, dt, fields.as_ref()).expect("advance");
        let td = Instant::now();
        role.publish(out.as_mut()).expect("publish");
        dep += td.elapsed().as_secs_f64();
    }
    let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
    // deposition inside advance (φ for the bed surface) is counted in the remainder
    let mut s = split_of(
        role.dem(),
        builds0,
        wall,
        cpu,
        (role.dem().particles().n_mobile() * couplings * substeps as usize) as f64,
        dep,
    );
    s.integrate = wall - s.neighbors - s.contacts - s.hydro - dep;
    s
}

fn main() {
    // arguments: [n] [anchor|bed] [t1|t2] [impulse|verlet] [normal|friction] [b<N>] (all by default)
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let n: usize = args.iter().find_map(|s| s.parse().ok()).unwrap_or(20);
    if args.iter().any(|a| a == "build") {
        let (mean, best) = list_builds(n, 50);
        println!("neighbour-list build, anchor fcc n={n}, 1 thread: {mean:.1} ns per particle (fastest {best:.1})");
        return;
    }
    let only = |part: &str| !args.iter().any(|a| a == "anchor" || a == "bed") || args.iter().any(|a| a == part);
    println!(
        "| case | threads | particle-steps/s | best 100-step block | per CPU-second | contacts / listed pairs per particle | neighbours | contacts | hydrodynamics | integrate+rest | deposition | list builds |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    // t1 / t2: only that thread count
    let thread_counts: Vec<usize> = match args.iter().find_map(|a| a.strip_prefix('t').and_then(|t| t.parse().ok())) {
        Some(t) => vec![t],
        None => vec![1, 2],
    };
    let schemes: Vec<Scheme> = match [Scheme::Impulse, Scheme::Verlet]
        .into_iter()
        .filter(|s| args.iter().any(|a| a == s.name()))
        .collect::<Vec<_>>()
    {
        v if v.is_empty() => vec![Scheme::Impulse, Scheme::Verlet],
        v => v,
    };
    if only("anchor") {
        for &threads in &thread_counts {
            let laws =
                |law: &str| !args.iter().any(|a| a == "normal" || a == "friction") || args.iter().any(|a| a == law);
            for &sc in &schemes {
                if laws("normal") {
                    let name = format!("anchor fcc n={n} ({} particles), {}, normal only", 4 * n * n * n, sc.name());
                    report(&name, threads, &anchor(n, false, threads, sc));
                }
                if laws("friction") {
                    let name = format!("anchor fcc n={n}, {}, with friction + rotation", sc.name());
                    report(&name, threads, &anchor(n, true, threads, sc));
                }
            }
        }
    }
    if only("bed") {
        let t0 = Instant::now();
        // b<N>: a bed of N particles (20 000 by default)
        let nbed = args.iter().find_map(|a| a.strip_prefix('b').and_then(|t| t.parse().ok())).unwrap_or(20_000);
        let cfg = bed_params(2, nbed).validate().unwrap();
        let (bed, rep) = generate(&cfg).expect("bed");
        eprintln!(
            "bed of {} particles generated in {:.1} s ({} steps)",
            bed.len(),
            t0.elapsed().as_secs_f64(),
            rep.steps
        );
        for &threads in &thread_counts {
            for &sc in &schemes {
                let name = format!("settled bed {} particles, {sc}, collisions only (EL3 contact model)", bed.len());
                report(&name, threads, &bed_collisions(&bed, threads, 400, sc));
            }
            for two_step in [false, true] {
                let how = if two_step { "two-step" } else { "direct" };
                let name = format!(
                    "settled bed {} particles, EL3 all forces + interpolation + {how} deposition (10 sub-steps)",
                    bed.len()
                );
                report(&name, threads, &bed_full(&bed, threads, 20, 10, two_step));
            }
        }
    }
}
