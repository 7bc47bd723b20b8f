//! SEM benchmark (not a test): ns per grid point per time step, whole step and per
//! operator/solve, at N = 5, 7, 9 on two meshes with 1 and 2 threads, each operator's
//! fraction of its roofline; the Nek5000 anchor case (its figures in BENCHMARKS.md); the
//! paper-size mesh (memory and seconds per step); the error-vs-cost trade.
//!
//! Roofline of an operator: max(bytes / triad bandwidth, flops / FMA peak) per unique point,
//! with the bandwidth of a STREAM-like triad and the peak of an FMA microkernel measured in
//! the same run at the same thread count (see [`Roof`]).
//!
//! `cargo bench -p fluid-proc --bench sem -- [ops] [anchor] [paper] [trade]` (default: ops anchor).

use fluid_proc::FluidSolver;
use fluid_proc::cases::{self, Flow2d};
use fluid_proc::params::{BaseProfile, Domain, FluidParams, Forcing, Initial, Splitting, WallBc};
use fluid_proc::solver::Vec3;
use std::f64::consts::PI;
use std::time::Instant;

/// `reps` timings of `f`, seconds, sorted.
fn timings(reps: usize, mut f: impl FnMut()) -> Vec<f64> {
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v
}

/// Median of `reps` timings of `f`, seconds.
fn time(reps: usize, f: impl FnMut()) -> f64 {
    timings(reps, f)[reps / 2]
}

/// Best of `reps` timings of `f`, seconds: the operators' cost with the core to
/// themselves on a shared machine (other processes only ever add time).
fn best(reps: usize, f: impl FnMut()) -> f64 {
    timings(reps, f)[0]
}

/// The 1-minute load average (`uptime`), to print with every number.
fn load() -> f64 {
    let s = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    s.split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or(f64::NAN)
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
}

/// STREAM triad a = b + s c on 3 × 32 MB arrays, GB/s (24 bytes per element).
fn triad(threads: usize) -> f64 {
    use rayon::prelude::*;
    let n = 4 << 20;
    let pool = pool(threads);
    let (mut a, b, c) = (vec![0.0f64; n], vec![1.0f64; n], vec![2.0f64; n]);
    let t = pool.install(|| {
        time(9, || {
            a.par_chunks_mut(1 << 16).zip(b.par_chunks(1 << 16).zip(c.par_chunks(1 << 16))).for_each(|(a, (b, c))| {
                for i in 0..a.len() {
                    a[i] = b[i] + 3.0 * c[i];
                }
            })
        })
    });
    std::hint::black_box(&a);
    24.0 * n as f64 / t / 1e9
}

/// 10 independent chains of 8-wide FMAs per thread (AVX-512, 4-cycle latency, two FMA
/// ports: 8 chains in flight saturate both; on this guest 8–12 chains measured ≈ 100
/// GFLOP/s per core and 16 or more measured less), GFLOP/s over `threads` threads.
fn fma_peak(threads: usize) -> f64 {
    use rayon::prelude::*;
    const CHAINS: usize = 10;
    #[target_feature(enable = "avx512f")]
    fn chains(iters: usize) -> f64 {
        use std::arch::x86_64::*;
        // opaque values: a constant fixed point would let LLVM drop the loop
        let bb = std::hint::black_box;
        let (a, b) = (_mm512_set1_pd(bb(0.999_999_9)), _mm512_set1_pd(bb(1e-7)));
        let mut acc = [_mm512_set1_pd(bb(0.5)); CHAINS];
        for _ in 0..iters {
            for x in acc.iter_mut() {
                *x = _mm512_fmadd_pd(*x, a, b);
            }
        }
        acc.iter().map(|&x| _mm512_reduce_add_pd(x)).sum()
    }
    if !is_x86_feature_detected!("avx512f") {
        return f64::NAN;
    }
    let iters = 20_000_000;
    let t = pool(threads).install(|| {
        time(5, || {
            // SAFETY: the CPU has AVX-512F (checked above).
            let s: f64 = (0..threads).into_par_iter().map(|_| unsafe { chains(iters) }).sum();
            std::hint::black_box(s);
        })
    });
    (threads * iters * CHAINS * 8 * 2) as f64 / t / 1e9
}

/// The machine at one thread count: triad bandwidth (GB/s) and FMA peak (GFLOP/s).
#[derive(Clone, Copy)]
struct Roof {
    bw: f64,
    peak: f64,
}

impl Roof {
    /// The roofline time of an operator moving `bytes` and computing `flops` per point, ns.
    fn bound(self, bytes: f64, flops: f64) -> f64 {
        (bytes / self.bw).max(flops / self.peak)
    }
}

/// Least traffic and flops per unique point of each operator (bench doc: "what counts").
struct OpCost {
    name: &'static str,
    bytes: f64,
    flops: f64,
}

fn op_costs(s: &FluidSolver) -> [OpCost; 4] {
    let mesh = &s.ops.mesh;
    let nf = mesh.gll.order as f64;
    let [nx, ny, nz] = mesh.dims();
    let n = s.n() as f64;
    let n_el: usize = mesh.axes.iter().map(|a| a.n_el).product();
    let axis = 2.0 * (nf + 1.0).powi(2) / nf;
    let conv = fluid_proc::dealias::Dealias::new(mesh).flops_per_element() * n_el as f64 / n;
    [
        OpCost { name: "derivative (one axis)", bytes: 16.0, flops: axis },
        OpCost { name: "Helmholtz apply", bytes: 16.0, flops: 3.0 * axis + 12.0 },
        OpCost { name: "FDM solve", bytes: 16.0, flops: 4.0 * (nx + ny + nz) as f64 + 5.0 },
        OpCost { name: "convect (3/2)", bytes: 48.0, flops: conv },
    ]
}

fn channel(order: usize, el: [usize; 3], threads: usize, dealias: bool) -> FluidParams {
    FluidParams {
        domain: Domain {
            lx: 2.0 * PI,
            ly: PI,
            lz: 2.0,
            re_tau: 2800.0,
            forcing: Forcing::FlowRate { bulk_velocity: 1.0 },
        },
        ex: el[0],
        ey: el[1],
        ez: el[2],
        order,
        bottom: WallBc::NoSlip,
        top: WallBc::NoSlip,
        bdf_order: 3,
        dealias,
        initial: Initial::Perturbed { base: BaseProfile::Laminar, amplitude: 0.05, seed: 1, floor: 0.0 },
        cfl_max: 1.0,
        threads,
        ..Default::default()
    }
}

fn peak_rss_gib() -> f64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with("VmHWM"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(0.0)
        / (1024.0 * 1024.0)
}

/// Per-operator and whole-step cost, ns per unique point, with the fraction of the roofline.
fn ops_table(roof: [Roof; 2]) {
    println!(
        "\n## Operators and step (ns per unique grid point: operators best of 25 (FDM 11, convect 7), step median of 5; in brackets the fraction of the roofline)\n"
    );
    println!(
        "| N | elements | points | threads | load | deriv x | deriv y | deriv z | Helmholtz apply | FDM solve | convect (3/2) | step |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut bounds = vec![];
    for el in [[4, 4, 4], [8, 6, 8]] {
        for order in [5, 7, 9] {
            for threads in [1, 2] {
                let r = roof[threads - 1];
                let cfg = channel(order, [el[0], el[2], el[1]], threads, true).validate().unwrap();
                let mut s = FluidSolver::new(cfg).unwrap();
                let n = s.n();
                let f = s.state.u[0].clone();
                let (mut out, mut tmp) = (vec![0.0; n], vec![0.0; n]);
                let per = |t: f64| t / n as f64 * 1e9;
                let d: Vec<f64> =
                    (0..3).map(|ax| per(s.install(|| best(25, || s.ops.deriv(ax, &f, &mut out))))).collect();
                let h = per(s.install(|| best(25, || s.ops.helmholtz(&f, 1.0, 0.01, &mut out, &mut tmp))));
                let fdm = FluidSolverFdm::new(&s);
                let fd = per(s.install(|| best(11, || fdm.solve(&s, &f))));
                let u: Vec3 = s.state.u.clone();
                let cv = per(s.install(|| best(7, || drop(s.convective(&u)))));
                for _ in 0..3 {
                    s.advance(1e-3, None).unwrap();
                }
                let st = per(time(5, || {
                    s.advance(1e-3, None).unwrap();
                }));
                let costs = op_costs(&s);
                let b: Vec<f64> = costs.iter().map(|c| r.bound(c.bytes, c.flops)).collect();
                let cell = |t: f64, b: f64| format!("{t:.1} ({:.0} %)", 100.0 * b / t);
                println!(
                    "| {order} | {}×{}×{} | {n} | {threads} | {:.1} | {} | {} | {} | {} | {} | {} | {st:.0} |",
                    el[0],
                    el[1],
                    el[2],
                    load(),
                    cell(d[0], b[0]),
                    cell(d[1], b[0]),
                    cell(d[2], b[0]),
                    cell(h, b[1]),
                    cell(fd, b[2]),
                    cell(cv, b[3]),
                );
                if threads == 1 {
                    bounds.push((order, el, costs, b, roof[1]));
                }
            }
        }
    }
    println!("\n### Rooflines (ns per point: max(bytes / triad, flops / FMA peak))\n");
    println!("| N | elements | operator | bytes/pt | flops/pt | roofline 1 thread | roofline 2 threads |");
    println!("|---|---|---|---|---|---|---|");
    for (order, el, costs, b1, r2) in bounds {
        for (c, b1) in costs.iter().zip(b1) {
            println!(
                "| {order} | {}×{}×{} | {} | {:.0} | {:.0} | {b1:.2} | {:.2} |",
                el[0],
                el[1],
                el[2],
                c.name,
                c.bytes,
                c.flops,
                r2.bound(c.bytes, c.flops)
            );
        }
    }
}

/// Runs one FDM Poisson solve on a copy of the field.
struct FluidSolverFdm {
    fdm: fluid_proc::fdm::Fdm,
}
impl FluidSolverFdm {
    fn new(s: &FluidSolver) -> Self {
        Self { fdm: fluid_proc::fdm::Fdm::new(&s.ops.mesh, [true, true], s.cfg.params.threads).unwrap() }
    }
    fn solve(&self, s: &FluidSolver, f: &[f64]) {
        let n = s.n();
        let (mut rhs, mut out, mut tmp) = (f.to_vec(), vec![0.0; n], vec![0.0; n]);
        self.fdm.solve(&mut rhs, 1.0, 0.01, &mut out, &mut tmp);
        std::hint::black_box(&out);
    }
}

/// The Nek5000 anchor: 8 × 6 × 8 elements (our x × z × y), N = 7, BDF3/EXT3, dt = 0.01,
/// 3/2 dealiasing, constant bulk velocity, Re_b = 2800.
fn anchor() {
    println!("\n## Nek5000 anchor case (384 elements, N = 7, BDF3, dealiased, dt = 0.01), load {:.2}\n", load());
    println!(
        "| threads | s/step mean / median / best of 20 | µs per point per step (median, 196 608 points) | Nek5000 µs | ratio Nek/ours |"
    );
    println!("|---|---|---|---|---|");
    for (threads, nek) in [(1, 1.34), (2, 0.67)] {
        let cfg = channel(7, [8, 8, 6], threads, true).validate().unwrap();
        let mut s = FluidSolver::new(cfg).unwrap();
        for _ in 0..5 {
            s.advance(0.01, None).unwrap();
        }
        let mut times: Vec<f64> = (0..20)
            .map(|_| {
                let t = Instant::now();
                s.advance(0.01, None).unwrap();
                t.elapsed().as_secs_f64()
            })
            .collect();
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        times.sort_by(f64::total_cmp);
        let (median, best) = (times[times.len() / 2], times[0]);
        let us = median / 196_608.0 * 1e6;
        println!("| {threads} | {mean:.4} / {median:.4} / {best:.4} | {us:.3} | {nek} | {:.2} |", nek / us);
    }
    // the comparison solver: Jacobi-PCG for pressure and velocity, relative tolerance 1e-8
    let p = FluidParams {
        solver: fluid_proc::params::SolverKind::Pcg,
        pcg_tol: 1e-8,
        pcg_max_iter: 5000,
        ..channel(7, [8, 8, 6], 1, true)
    };
    let mut s = FluidSolver::new(p.validate().unwrap()).unwrap();
    s.advance(0.01, None).unwrap();
    let t = Instant::now();
    let st = s.advance(0.01, None).unwrap();
    println!(
        "\nJacobi-PCG instead of FDM (1 thread, tol 1e-8): {:.2} s/step, pressure {} iterations (residual {:.1e}), velocity ≤ {} iterations",
        t.elapsed().as_secs_f64(),
        st.pressure.iterations,
        st.pressure.residual,
        st.velocity_iterations
    );
}

/// The paper's mesh: 30 × 30 × 13 elements, N = 11 (≈ 20.2 M points counted per element).
fn paper() {
    println!("\n## Paper mesh (30 × 30 × 13, N = 11, open channel, BDF3, dealiased)\n");
    for threads in [2] {
        let p = FluidParams {
            threads,
            initial: Initial::Perturbed { base: BaseProfile::Reichardt, amplitude: 0.1, seed: 3, floor: 0.0 },
            ..Default::default()
        };
        let cfg = p.validate().unwrap();
        let t0 = Instant::now();
        let mut s = FluidSolver::new(cfg.clone()).unwrap();
        let setup = t0.elapsed().as_secs_f64();
        let dt = 0.8 * cfg.dt_limit([20.0, 1.0, 1.0]);
        let mut times = vec![];
        for _ in 0..3 {
            let t = Instant::now();
            s.advance(dt, None).unwrap();
            times.push(t.elapsed().as_secs_f64());
        }
        println!(
            "threads {threads}: unique points {}, element points {}, setup {setup:.1} s, s/step {:?}, peak RSS {:.2} GiB, dt {dt:.2e}",
            s.n(),
            cfg.derived().element_points,
            times.iter().map(|t| (t * 100.0).round() / 100.0).collect::<Vec<_>>(),
            peak_rss_gib()
        );
    }
}

/// Error vs cost over N and Δt.
fn trade() {
    println!("\n## Error vs cost\n");
    println!("| case | N | elements | dt | error | wall s |");
    println!("|---|---|---|---|---|---|");
    for (n, dt) in [(6, 0.01), (8, 0.01), (10, 0.01), (12, 0.01), (12, 0.02), (12, 0.005)] {
        let t = Instant::now();
        let e = cases::flow2d_error(Flow2d::TaylorGreen, n, 2, 3, dt, 1.0, false, Splitting::PnPn).unwrap();
        println!(
            "| Taylor–Green (velocity, t = 1) | {n} | 2×2×1 | {dt} | {e:.2e} | {:.2} |",
            t.elapsed().as_secs_f64()
        );
    }
    for (n, ez, dt) in [(10, 6, 0.01), (12, 4, 0.01), (12, 6, 0.01), (12, 6, 0.005), (14, 6, 0.01)] {
        let t = Instant::now();
        let g = cases::orr_sommerfeld_growth(n, 2, ez, dt, 2.0, 12.0).unwrap();
        let rel = (g - fluid_proc::reference::OS_GROWTH) / fluid_proc::reference::OS_GROWTH;
        println!(
            "| Orr–Sommerfeld (growth rel. error, t = 2..12) | {n} | 2×1×{ez} | {dt} | {rel:.2e} | {:.2} |",
            t.elapsed().as_secs_f64()
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let want = |s: &str| args.is_empty() && (s == "ops" || s == "anchor") || args.iter().any(|a| a == s);
    let load0 = load();
    let roof = [Roof { bw: triad(1), peak: fma_peak(1) }, Roof { bw: triad(2), peak: fma_peak(2) }];
    println!(
        "load {load0:.2}; STREAM-like triad: {:.1} GB/s (1 thread), {:.1} GB/s (2 threads); FMA peak: {:.1} GFLOP/s (1 thread), {:.1} GFLOP/s (2 threads)",
        roof[0].bw, roof[1].bw, roof[0].peak, roof[1].peak
    );
    if want("ops") {
        ops_table(roof);
    }
    if want("anchor") {
        anchor();
    }
    if want("paper") {
        paper();
    }
    if want("trade") {
        trade();
    }
}
