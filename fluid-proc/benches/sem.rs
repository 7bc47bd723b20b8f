//! SEM benchmark (not a test): ns per grid point per time step, whole step and per
//! operator/solve, at N = 5, 7, 9 on two meshes with 1 and 2 threads; a STREAM-like triad
//! for the bandwidth roofline; the Nek5000 anchor case (../shared/anchors/README.md); the
//! paper-size mesh (memory and seconds per step); the error-vs-cost trade.
//!
//! `cargo bench -p fluid-proc --bench sem -- [ops] [anchor] [paper] [trade]` (default: ops anchor).

use fluid_proc::FluidSolver;
use fluid_proc::cases::{self, Flow2d};
use fluid_proc::params::{BaseProfile, FluidParams, Forcing, Initial, WallBc};
use fluid_proc::solver::Vec3;
use std::f64::consts::PI;
use std::time::Instant;

/// Median of `reps` timings of `f`, seconds.
fn time(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[reps / 2]
}

/// STREAM triad a = b + s c on 3 × 32 MB arrays, GB/s (24 bytes per element).
fn triad(threads: usize) -> f64 {
    use rayon::prelude::*;
    let n = 4 << 20;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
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

fn channel(order: usize, el: [usize; 3], threads: usize, dealias: bool) -> FluidParams {
    FluidParams {
        re_tau: 2800.0,
        lx: 2.0 * PI,
        ly: PI,
        z0: 0.0,
        z1: 2.0,
        ex: el[0],
        ey: el[1],
        ez: el[2],
        order,
        bottom: WallBc::NoSlip,
        top: WallBc::NoSlip,
        bdf_order: 3,
        dealias,
        forcing: Forcing::FlowRate { bulk_velocity: 1.0 },
        initial: Initial::Perturbed { base: BaseProfile::Laminar, amplitude: 0.05, seed: 1 },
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

/// Per-operator and whole-step cost, ns per unique point.
fn ops_table(bw1: f64, bw2: f64) {
    println!(
        "\n## Operators and step (ns per unique grid point; roofline = 16 B/point (read input, write output) at the triad bandwidth)\n"
    );
    println!(
        "| N | elements | points | threads | deriv x | deriv y | deriv z | Helmholtz apply | FDM solve | convect (3/2) | step | deriv z % roofline | Helmholtz % roofline |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for el in [[4, 4, 4], [8, 6, 8]] {
        for order in [5, 7, 9] {
            for threads in [1, 2] {
                let bw = if threads == 1 { bw1 } else { bw2 };
                let cfg = channel(order, [el[0], el[2], el[1]], threads, true).validate().unwrap();
                let mut s = FluidSolver::new(cfg).unwrap();
                let n = s.n();
                let f = s.state.u[0].clone();
                let (mut out, mut tmp) = (vec![0.0; n], vec![0.0; n]);
                let per = |t: f64| t / n as f64 * 1e9;
                let d: Vec<f64> =
                    (0..3).map(|ax| per(s.install(|| time(7, || s.ops.deriv(ax, &f, &mut out))))).collect();
                let h = per(s.install(|| time(7, || s.ops.helmholtz(&f, 1.0, 0.01, &mut out, &mut tmp))));
                let fdm = FluidSolverFdm::new(&s);
                let fd = per(s.install(|| time(7, || fdm.solve(&s, &f))));
                let u: Vec3 = s.state.u.clone();
                let cv = per(s.install(|| time(3, || drop(s.convective(&u)))));
                for _ in 0..3 {
                    s.advance(1e-3, None).unwrap();
                }
                let st = per(time(5, || {
                    s.advance(1e-3, None).unwrap();
                }));
                // roofline: the least traffic of the operator, read f + write out = 16 B/point,
                // at the triad bandwidth (the implementation moves more: unfused passes)
                let roof_d = 16.0 / bw;
                let roof_h = 16.0 / bw;
                println!(
                    "| {order} | {}×{}×{} | {n} | {threads} | {:.1} | {:.1} | {:.1} | {h:.1} | {fd:.1} | {cv:.1} | {st:.0} | {:.0} % | {:.0} % |",
                    el[0],
                    el[1],
                    el[2],
                    d[0],
                    d[1],
                    d[2],
                    100.0 * roof_d / d[2],
                    100.0 * roof_h / h
                );
            }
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
    println!("\n## Nek5000 anchor case (384 elements, N = 7, BDF3, dealiased, dt = 0.01)\n");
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
            initial: Initial::Perturbed { base: BaseProfile::Reichardt, amplitude: 0.1, seed: 3 },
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
        let e = cases::flow2d_error(Flow2d::TaylorGreen, n, 2, 3, dt, 1.0, false).unwrap();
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
    let (bw1, bw2) = (triad(1), triad(2));
    println!("STREAM-like triad: {bw1:.1} GB/s (1 thread), {bw2:.1} GB/s (2 threads)");
    if want("ops") {
        ops_table(bw1, bw2);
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
