//! `fluid-proc`: the SEM fluid solver's command line. Subcommands: `verify` (the
//! verification suite), `channel` (the long turbulent-channel run) and `serve` (the fluid
//! role of a coupled run, SEM or prescribed flow, over the run's transport).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use fluid_proc::FluidSolver;
use fluid_proc::channel::{ChannelStats, mkm_at};
use fluid_proc::params::{BaseProfile, Domain, FluidParams, Forcing, Initial, WallBc};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
#[command(name = "fluid-proc", version, about = "bedload spectral-element fluid solver")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ChannelKind {
    /// No-slip walls at z = 0 and 2 (half height 1): the MKM configuration.
    Closed,
    /// No-slip bed at z = 0, free-slip top at z = 1 (the paper's open channel).
    Open,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the fluid role of a coupled run (started by `coupler run` when the scene's
    /// `executables.fluid` names this program): `[fluid]` (SEM) or `[prescribed_flow]` of
    /// the effective scene, publishing its `[coupling] fields`.
    Serve(transport::shell::ServeArgs),
    /// Run the verification cases; print case, quantity, measured, reference, tolerance,
    /// pass per row. Exit status 1 if any row fails.
    Verify {
        /// Print a JSON array of row objects instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Turbulent channel at Re_τ = 180 driven by G = 1: spin-up from a perturbed Reichardt
    /// profile, then x–y–t averaged profiles vs Moser–Kim–Mansour (CSV, SVG, summary).
    Channel {
        #[arg(long, value_enum, default_value = "closed")]
        kind: ChannelKind,
        #[arg(long, default_value_t = std::f64::consts::TAU)]
        lx: f64,
        #[arg(long, default_value_t = std::f64::consts::PI)]
        ly: f64,
        #[arg(long, default_value_t = 8)]
        ex: usize,
        #[arg(long, default_value_t = 6)]
        ey: usize,
        #[arg(long, default_value_t = 8)]
        ez: usize,
        #[arg(long, default_value_t = 5)]
        order: usize,
        /// Ratio of successive z element heights from the bed (mirrored for closed).
        #[arg(long, default_value_t = 1.0)]
        z_stretch: f64,
        #[arg(long, default_value_t = 1.5e-3)]
        dt: f64,
        /// End time (units H/u_τ).
        #[arg(long, default_value_t = 60.0)]
        t_end: f64,
        /// Averaging starts here.
        #[arg(long, default_value_t = 20.0)]
        t_avg: f64,
        #[arg(long, default_value_t = 1)]
        threads: usize,
        #[arg(long, default_value = "fluid-proc/results")]
        out: PathBuf,
    },
}

/// The fluid of an effective scene, served over the run's transport.
fn serve(args: &transport::shell::ServeArgs) -> Result<()> {
    use schemas::solver::CoupledSolver;
    let text = transport::shell::scene_text(args)?;
    let scene: toml::Table = toml::from_str(&text).context("parsing the scene")?;
    let domain: schemas::Domain = match scene.get("domain") {
        Some(d) => d.clone().try_into().context("[domain]")?,
        None => schemas::Domain::default(),
    };
    let mut outputs = schemas::FieldMask::EMPTY;
    for v in scene.get("coupling").and_then(|c| c.get("fields")).and_then(|v| v.as_array()).into_iter().flatten() {
        let name = v.as_str().unwrap_or_default();
        let f = schemas::Field::from_name(name).with_context(|| format!("coupling.fields: unknown field {name:?}"))?;
        outputs = outputs.with(f);
    }
    let mut solver: Box<dyn CoupledSolver> = if let Some(t) = scene.get("fluid") {
        let params: FluidParams = t.clone().try_into().context("[fluid]")?;
        let cfg = FluidParams { domain, ..params }.validate()?;
        Box::new(fluid_proc::role::FluidRole::new(cfg, outputs, args.two_way)?)
    } else if let Some(t) = scene.get("prescribed_flow") {
        let params: fluid_proc::prescribed::PrescribedParams = t.clone().try_into().context("[prescribed_flow]")?;
        let params = fluid_proc::prescribed::PrescribedParams { domain, ..params };
        Box::new(fluid_proc::prescribed::PrescribedFlow::new(params, outputs).map_err(|e| e.within("prescribed_flow"))?)
    } else {
        anyhow::bail!("the scene has neither [fluid] nor [prescribed_flow]");
    };
    match transport::shell::run(args, solver.as_mut(), &text) {
        // Already reported to the coupler through the status stream.
        Err(transport::TransportError::Solver { .. }) => std::process::exit(2),
        r => Ok(r?),
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve(args) => serve(&args),
        Command::Verify { json } => verify(json),
        Command::Channel { kind, lx, ly, ex, ey, ez, order, z_stretch, dt, t_end, t_avg, threads, out } => {
            channel(kind, [lx, ly], [ex, ey, ez], order, z_stretch, dt, t_end, t_avg, threads, out)
        }
    }
}

fn verify(json: bool) -> Result<()> {
    if !json {
        println!("{:<24} {:<100} {:>14} {:>14} {:>10} pass", "case", "quantity", "measured", "reference", "tolerance");
    }
    let rows = fluid_proc::verify::run(|r| {
        if !json {
            println!(
                "{:<24} {:<100} {:>14.6e} {:>14.6e} {:>10.2e} {}",
                r.case, r.quantity, r.measured, r.reference, r.tolerance, r.pass
            );
        }
    })?;
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    let failed = rows.iter().filter(|r| !r.pass).count();
    if failed > 0 {
        eprintln!("{failed} of {} rows failed", rows.len());
        std::process::exit(1);
    }
    Ok(())
}

/// z element boundaries: geometric from the bed; for the closed channel mirrored about
/// the centre so both walls are refined.
fn z_bounds(kind: ChannelKind, ez: usize, ratio: f64) -> Vec<f64> {
    match kind {
        ChannelKind::Open => fluid_proc::mesh::geometric_bounds(0.0, 1.0, ez, ratio),
        ChannelKind::Closed => {
            let half = fluid_proc::mesh::geometric_bounds(0.0, 1.0, ez / 2, ratio);
            let mut b = half.clone();
            b.extend(half.iter().rev().skip(1).map(|z| 2.0 - z));
            b
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn channel(
    kind: ChannelKind,
    l: [f64; 2],
    el: [usize; 3],
    order: usize,
    ratio: f64,
    dt: f64,
    t_end: f64,
    t_avg: f64,
    threads: usize,
    out: PathBuf,
) -> Result<()> {
    let name = match kind {
        ChannelKind::Closed => "closed",
        ChannelKind::Open => "open",
    };
    let zb = z_bounds(kind, el[2], ratio);
    let p = FluidParams {
        domain: Domain {
            lx: l[0],
            ly: l[1],
            lz: *zb.last().expect("bounds"),
            re_tau: 180.0,
            forcing: Forcing::PressureGradient { g: [1.0, 0.0, 0.0] },
        },
        ex: el[0],
        ey: el[1],
        ez: zb.len() - 1,
        order,
        z_bounds: Some(zb),
        bottom: WallBc::NoSlip,
        top: if kind == ChannelKind::Closed { WallBc::NoSlip } else { WallBc::FreeSlip },
        bdf_order: 3,
        dealias: true,
        initial: Initial::Perturbed { base: BaseProfile::Reichardt, amplitude: 0.3, seed: 2026, floor: 0.0 },
        cfl_max: 0.9,
        threads,
        ..Default::default()
    };
    let cfg = p.validate()?;
    let mut s = FluidSolver::new(cfg.clone())?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let steps = (t_end / dt).round() as usize;
    let mut stats = ChannelStats::default();
    let mut history = String::from("t,kinetic_energy,bulk_velocity,wall_shear,cfl\n");
    let start = Instant::now();
    for step in 1..=steps {
        let st = s.advance(dt, None).with_context(|| format!("step {step}"))?;
        if step % 20 == 0 {
            writeln!(
                history,
                "{:.4},{:.6e},{:.6e},{:.6e},{:.4}",
                s.state.t, st.kinetic_energy, st.bulk_velocity, st.wall_shear, st.cfl
            )?;
        }
        if s.state.t >= t_avg && step % 10 == 0 {
            stats.sample(&s);
        }
        if step % 1000 == 0 {
            let el_s = start.elapsed().as_secs_f64();
            eprintln!(
                "step {step}/{steps} t {:.2} Ub {:.3} tau_w {:.3} cfl {:.2} | {:.1} steps/s, ETA {:.0} s",
                s.state.t,
                st.bulk_velocity,
                st.wall_shear,
                st.cfl,
                step as f64 / el_s,
                (steps - step) as f64 * el_s / step as f64
            );
            std::fs::write(out.join(format!("channel_{name}_history.csv")), &history)?;
            if stats.samples > 0 {
                let run = Run { kind, name, el, order, dt, t_end: s.state.t, t_avg, threads, out: &out };
                write_outputs(&run, &s, &stats, &history, start.elapsed().as_secs_f64(), step)?;
            }
        }
    }
    let summary = write_outputs(
        &Run { kind, name, el, order, dt, t_end, t_avg, threads, out: &out },
        &s,
        &stats,
        &history,
        start.elapsed().as_secs_f64(),
        steps,
    )?;
    print!("{summary}");
    Ok(())
}

/// Settings of a channel run, for its output files.
struct Run<'a> {
    kind: ChannelKind,
    name: &'static str,
    el: [usize; 3],
    order: usize,
    dt: f64,
    t_end: f64,
    t_avg: f64,
    threads: usize,
    out: &'a std::path::Path,
}

/// Writes history, profiles (CSV), summary (markdown) and the plot (SVG) of the averages
/// so far; returns the summary.
fn write_outputs(
    r: &Run<'_>,
    s: &FluidSolver,
    stats: &ChannelStats,
    history: &str,
    wall: f64,
    steps: usize,
) -> Result<String> {
    let Run { kind, name, el, order, dt, t_end, t_avg, threads, out } = *r;
    let cfg = &s.cfg;
    let l = [cfg.params.domain.lx, cfg.params.domain.ly];
    std::fs::write(out.join(format!("channel_{name}_history.csv")), history)?;
    let pr = stats.profiles(s);
    let ut = pr.tau_w.sqrt();
    let nz = pr.z.len();
    // wall units from the bed (closed: the lower half, averaged with the mirrored upper half)
    let half = if kind == ChannelKind::Closed { nz / 2 + 1 } else { nz };
    let mut csv = String::from(
        "z,y_plus,U_plus,urms_plus,vrms_plus_spanwise,wrms_plus_wallnormal,uw_plus,mkm_U_plus,mkm_urms_plus,mkm_spanwise_rms_plus,mkm_wallnormal_rms_plus\n",
    );
    let mut dev = (0.0f64, 0.0f64, 0usize);
    for k in 0..half {
        let m =
            |a: &[f64], sign: f64| if kind == ChannelKind::Closed { 0.5 * (a[k] + sign * a[nz - 1 - k]) } else { a[k] };
        let yp = pr.z[k] * 180.0 * ut;
        let up = m(&pr.u, 1.0) / ut;
        let (ur, vr, wr, uw) =
            (m(&pr.urms, 1.0) / ut, m(&pr.vrms, 1.0) / ut, m(&pr.wrms, 1.0) / ut, m(&pr.uw, -1.0) / (ut * ut));
        let mk = |c| mkm_at(yp, c).map_or(String::new(), |v| format!("{v:.5}"));
        if let Some(mu) = mkm_at(yp, 2) {
            dev.0 = dev.0.max((up - mu).abs());
            dev.1 += (up - mu).powi(2);
            dev.2 += 1;
        }
        writeln!(
            csv,
            "{:.6},{yp:.4},{up:.5},{ur:.5},{vr:.5},{wr:.5},{uw:.5},{},{},{},{}",
            pr.z[k],
            mk(2),
            mk(3),
            mk(5),
            mk(4)
        )?;
    }
    std::fs::write(out.join(format!("channel_{name}_profiles.csv")), &csv)?;
    let d = cfg.derived();
    let summary = format!(
        "# Turbulent {name} channel, Re_τ = 180 (G = 1)\n\n\
         - mesh: {}×{}×{} elements, N = {order}, z bounds {:?}; {} unique points; Δx⁺,Δy⁺ mean {:.1}, {:.1}; first node z⁺ = {:.2}\n\
         - dt = {dt}, BDF3/EXT3, 3/2 dealiasing, t = 0..{t_end:.2}, averaging window t = {t_avg}..{t_end:.2} ({} samples, every 10 steps)\n\
         - initial: Reichardt profile + divergence-free perturbations (amplitude 0.3, seed 2026)\n\
         - wall time {wall:.0} s ({:.2} ms/step, threads = {threads}, shared machine)\n\
         - measured u_τ = {ut:.4} (τ_w = {:.4}); final bulk velocity {:.3}\n\
         - U⁺ vs MKM (y⁺ ≤ 178): max |ΔU⁺| = {:.2}, rms {:.2}\n",
        el[0],
        el[1],
        cfg.params.ez,
        cfg.z_bounds,
        d.grid_points,
        l[0] * 180.0 / (el[0] * order) as f64,
        l[1] * 180.0 / (el[1] * order) as f64,
        s.ops.mesh.axes[2].nodes[1] * 180.0,
        stats.samples,
        wall / steps as f64 * 1e3,
        pr.tau_w,
        s.last.bulk_velocity,
        dev.0,
        (dev.1 / dev.2.max(1) as f64).sqrt()
    );
    std::fs::write(out.join(format!("channel_{name}_summary.md")), &summary)?;
    std::fs::write(out.join(format!("channel_{name}.svg")), svg(&csv))?;
    Ok(summary)
}

/// A two-panel SVG: U⁺(y⁺) (log y⁺) and rms⁺(y⁺), ours (solid) vs MKM (dashed).
fn svg(csv: &str) -> String {
    let rows: Vec<Vec<f64>> =
        csv.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect()).collect();
    let mut s = String::from(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="900" height="400" font-family="sans-serif" font-size="12">"#,
    );
    let panel = |s: &mut String, x0: f64, title: &str, cols: &[(usize, &str, bool)], ymax: f64, logx: bool| {
        let (w, h, top) = (380.0, 300.0, 50.0);
        let xmap = |yp: f64| if logx { x0 + w * ((yp.max(0.1)).log10() + 1.0) / 4.0 } else { x0 + w * yp / 180.0 };
        let ymap = |v: f64| top + h - h * v / ymax;
        let _ = write!(
            s,
            r#"<rect x="{x0}" y="{top}" width="{w}" height="{h}" fill="none" stroke="black"/><text x="{}" y="30">{title}</text>"#,
            x0 + 10.0
        );
        for (c, color, dashed) in cols {
            let pts: Vec<String> = rows
                .iter()
                .filter(|r| r[*c].is_finite() && r[1] > 0.0)
                .map(|r| format!("{:.1},{:.1}", xmap(r[1]), ymap(r[*c])))
                .collect();
            let dash = if *dashed { r#" stroke-dasharray="5,4""# } else { "" };
            let _ = write!(
                s,
                r#"<polyline fill="none" stroke="{color}" stroke-width="1.5"{dash} points="{}"/>"#,
                pts.join(" ")
            );
        }
        let _ = write!(
            s,
            r#"<text x="{}" y="{}">y+ {}</text><text x="{}" y="{}">0</text><text x="{}" y="{}">{ymax}</text>"#,
            x0 + w / 2.0,
            top + h + 20.0,
            if logx { "(log, 0.1..1000)" } else { "(0..180)" },
            x0 - 12.0,
            top + h,
            x0 - 20.0,
            top + 10.0
        );
    };
    panel(&mut s, 40.0, "U+ : solid ours, dashed MKM 1999", &[(2, "black", false), (7, "black", true)], 22.0, true);
    panel(
        &mut s,
        500.0,
        "rms+: u (red), spanwise (blue), wall-normal (green); dashed MKM",
        &[
            (3, "red", false),
            (8, "red", true),
            (4, "blue", false),
            (9, "blue", true),
            (5, "green", false),
            (10, "green", true),
        ],
        3.5,
        false,
    );
    s.push_str("</svg>\n");
    s
}
