//! `coupler analyze RUN.mcap`: bedload statistics of a run (PHYSICS.md, "Bed statistics"):
//! the flux time series and its Einstein number q* = ⟨q_x⟩ √Θ / d_p against Wong & Parker
//! and Meyer-Peter & Müller, and the scatter of the local flux under coarse graining over
//! boxes A = a_x × a_y (γ = A/d_p², eq. 46) and under time averaging (eq. 48).
//!
//! With the fluid's bed statistics (`bed/fluid`, two-way runs) the local Shields number is
//! θ̂_x = Θ τ_xz(z_b) and the scatter is eq. 47: σ = [1/N Σ (q̂* − q_fit(θ̂ − θ_cr))²]^½ with
//! q_fit a least-squares power law in log space, normalised by its value without averaging.
//! Without them (one-way runs) the scatter is taken about the spatial mean of q̂ at each time
//! (the fit at the nominal Θ), and labelled so.

use crate::record::{parse_field_bytes, read_all, read_metadata};
use crate::scene::Scene;
use crate::svg::{Chart, Series};
use schemas::CouplingGrid;
use std::fmt::Write as _;
use std::path::Path;
use transport::Stream;

/// Meyer-Peter & Müller (1948) flume data (Shields stress, q*), copied with its source header.
const MPM_DATA: &str = include_str!("../data/Meyer-Peter_Muller_1948_data.csv");

/// Wong & Parker (2006), q* = 4.93 (θ − θ_c)^1.6.
pub fn wong_parker(theta: f64, theta_c: f64) -> f64 {
    4.93 * (theta - theta_c).max(0.0).powf(1.6)
}

/// Meyer-Peter & Müller (1948), q* = 8 (θ − 0.047)^1.5.
pub fn mpm(theta: f64) -> f64 {
    8.0 * (theta - 0.047).max(0.0).powf(1.5)
}

/// Periodic box average along one axis: at each node, the weighted mean over the nodes
/// within half-width `a/2` (periodic distance), weights `w` (quadrature weights).
/// `f` and `out` are read and written with `stride` (a column of an x–y field).
pub fn box_filter(c: &[f64], w: &[f64], period: f64, a: f64, f: &[f64], stride: usize, out: &mut [f64]) {
    let n = c.len();
    for i in 0..n {
        let (mut s, mut sw) = (0.0, 0.0);
        for j in 0..n {
            let d = (c[j] - c[i]).abs();
            if d.min(period - d) <= 0.5 * a + 1e-12 {
                s += w[j] * f[j * stride];
                sw += w[j];
            }
        }
        out[i * stride] = s / sw;
    }
}

/// Box average of an x–y field (index i + nx j) over a_x × a_y.
pub fn coarse_grain(g: &CouplingGrid, field: &[f64], ax: f64, ay: f64) -> Vec<f64> {
    let (nx, ny) = (g.nx(), g.ny());
    let mut tmp = vec![0.0; nx * ny];
    for j in 0..ny {
        box_filter(&g.x, &g.wx, g.lx, ax, &field[j * nx..(j + 1) * nx], 1, &mut tmp[j * nx..(j + 1) * nx]);
    }
    let mut out = vec![0.0; nx * ny];
    for i in 0..nx {
        box_filter(&g.y, &g.wy, g.ly, ay, &tmp[i..], nx, &mut out[i..]);
    }
    out
}

/// Area-weighted mean of an x–y field.
fn area_mean(g: &CouplingGrid, f: &[f64]) -> f64 {
    let nx = g.nx();
    let s: f64 = f.iter().enumerate().map(|(k, v)| v * g.wx[k % nx] * g.wy[k / nx]).sum();
    s / (g.lx * g.ly)
}

/// Least-squares power law q = a x^b in log space over the pairs with x > 0 and q > 0;
/// `None` with fewer than two such pairs.
pub fn power_law_fit(pairs: &[(f64, f64)]) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> =
        pairs.iter().filter(|(x, q)| *x > 0.0 && *q > 0.0).map(|(x, q)| (x.ln(), q.ln())).collect();
    if pts.len() < 2 || pts.iter().all(|p| p.0 == pts[0].0) {
        return None;
    }
    let (x, y): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
    let (ln_a, b) = schemas::verify::linear_fit(&x, &y);
    Some((ln_a.exp(), b))
}

/// Eq. 47: RMS residual of q̂ about the power-law fit in (θ̂ − θ_cr); points below θ_cr are
/// fitted with q_fit = 0.
fn fit_scatter(q: &[Vec<f64>], theta: &[Vec<f64>], theta_cr: f64) -> f64 {
    let pairs: Vec<(f64, f64)> =
        q.iter().zip(theta).flat_map(|(q, t)| t.iter().zip(q).map(|(t, q)| (t - theta_cr, *q))).collect();
    let Some((a, b)) = power_law_fit(&pairs) else { return f64::NAN };
    let s: f64 = pairs.iter().map(|(x, q)| (q - if *x > 0.0 { a * x.powf(b) } else { 0.0 }).powi(2)).sum();
    (s / pairs.len().max(1) as f64).sqrt()
}

/// RMS deviation of fields from their per-time area means.
fn scatter(g: &CouplingGrid, fields: &[Vec<f64>]) -> f64 {
    let mut s = 0.0;
    let mut n = 0usize;
    for f in fields {
        let m = area_mean(g, f);
        s += f.iter().map(|v| (v - m).powi(2)).sum::<f64>();
        n += f.len();
    }
    (s / n.max(1) as f64).sqrt()
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Analysis {
    pub samples: usize,
    pub averaged_from_time: f64,
    #[serde(rename = "Theta")]
    pub theta: f64,
    pub theta_cr: f64,
    pub d_p: f64,
    pub mean_q_x: f64,
    pub q_star: f64,
    pub q_star_wong_parker_theta_cr: f64,
    pub q_star_wong_parker_0047: f64,
    pub q_star_mpm: f64,
    pub mean_bed_elevation: f64,
    /// ⟨θ_x⟩ = Θ ⟨τ_xz(z_b)⟩ from the fluid's bed statistics (two-way runs).
    pub mean_local_theta: Option<f64>,
    pub scatter_note: &'static str,
}

#[derive(Debug, thiserror::Error)]
#[error("analyze {path}: {what}")]
pub struct AnalyzeError {
    path: String,
    what: String,
}

/// Analyses a recording; writes CSV, SVG and `analysis.json` into `out`.
pub fn analyze(recording: &Path, out: &Path, from_time: Option<f64>) -> Result<Analysis, AnalyzeError> {
    let err = |what: String| AnalyzeError { path: recording.display().to_string(), what };
    let meta = read_metadata(recording).map_err(|e| err(e.to_string()))?;
    let scene = Scene::parse(meta.get("scene").ok_or_else(|| err("no scene".into()))?, "recorded")
        .map_err(|e| err(e.to_string()))?;
    let cfg = scene.dem().ok_or_else(|| err("the run has no DEM particles".into()))?;
    let derived = cfg.derived();
    let (theta, d_p) = (cfg.shields, cfg.d_p);
    let messages = read_all(recording).map_err(|e| err(e.to_string()))?;
    let mut grid = None;
    let mut bed = Vec::new();
    let mut fluid_bed = std::collections::BTreeMap::new();
    for (topic, _, data) in &messages {
        let Some((h, p)) = parse_field_bytes(data) else { continue };
        if topic == Stream::FluidGrid.name() {
            grid = Some(CouplingGrid::from_wire(&p).map_err(|e| err(e.to_string()))?);
        } else if topic == Stream::BedStats.name() {
            bed.push((h.step, h.time, p));
        } else if topic == Stream::FluidBed.name() {
            fluid_bed.insert(h.step, p);
        }
    }
    let g = grid.ok_or_else(|| err("no fluid/grid in the recording".into()))?;
    if bed.is_empty() {
        return Err(err("no bed/stats samples (record.bed_every)".into()));
    }
    let m = g.nx() * g.ny();
    let t_end = bed.last().map_or(0.0, |b| b.1);
    let t_from = from_time.unwrap_or(0.5 * t_end);
    std::fs::create_dir_all(out).map_err(|e| err(e.to_string()))?;

    let mut csv = String::from("step,time,mean_z_b,mean_q_x,q_star\n");
    let (mut sum_q, mut sum_z, mut count) = (0.0, 0.0, 0usize);
    let mut series = Vec::new();
    let mut window: Vec<Vec<f64>> = Vec::new();
    // Local θ̂_x = Θ τ_xz(z_b) at the same steps, when the fluid recorded it.
    let mut theta_window: Vec<Vec<f64>> = Vec::new();
    for (step, time, p) in &bed {
        let (zb, qx) = (&p[..m], &p[m..2 * m]);
        let (mq, mz) = (area_mean(&g, qx), area_mean(&g, zb));
        let qs = mq * theta.sqrt() / d_p;
        let _ = writeln!(csv, "{step},{time},{mz},{mq},{qs}");
        series.push((*time, qs));
        if *time >= t_from {
            sum_q += mq;
            sum_z += mz;
            count += 1;
            window.push(qx.to_vec());
            if let Some(fb) = fluid_bed.get(step) {
                theta_window.push(fb[m..2 * m].iter().map(|t| theta * t).collect());
            }
        }
    }
    std::fs::write(out.join("flux.csv"), csv).map_err(|e| err(e.to_string()))?;
    let n = count.max(1) as f64;
    let mean_q = sum_q / n;
    let a = Analysis {
        samples: count,
        averaged_from_time: t_from,
        theta,
        theta_cr: derived.theta_cr,
        d_p,
        mean_q_x: mean_q,
        q_star: mean_q * theta.sqrt() / d_p,
        q_star_wong_parker_theta_cr: wong_parker(theta, derived.theta_cr),
        q_star_wong_parker_0047: wong_parker(theta, 0.047),
        q_star_mpm: mpm(theta),
        mean_bed_elevation: sum_z / n,
        mean_local_theta: (!theta_window.is_empty())
            .then(|| theta_window.iter().map(|t| area_mean(&g, t)).sum::<f64>() / theta_window.len() as f64),
        scatter_note: if theta_window.len() == window.len() && !window.is_empty() {
            "eq. 47: q* about the power-law fit in (theta_x - theta_cr), theta_x = Theta tau_xz(z_b)"
        } else {
            "scatter of q_x about its spatial mean at each time (local theta not recorded)"
        },
    };
    let with_theta = theta_window.len() == window.len() && !window.is_empty();
    let q_scale = theta.sqrt() / d_p;
    let sigma = |q: &[Vec<f64>], t: &[Vec<f64>]| {
        if with_theta {
            let qs: Vec<Vec<f64>> = q.iter().map(|v| v.iter().map(|x| x * q_scale).collect()).collect();
            fit_scatter(&qs, t, derived.theta_cr)
        } else {
            scatter(&g, q)
        }
    };

    // Coarse graining (eq. 46) and time averaging (eq. 48) of the scatter.
    let base = sigma(&window, &theta_window);
    let mut cg = String::from("gamma,aspect,a_x,a_y,sigma,sigma_normalised\n");
    let mut curves: Vec<Series> = Vec::new();
    for (aspect, color) in [(1.0, "#1f77b4"), (3.0, "#d62728"), (1.0 / 3.0, "#2ca02c")] {
        let mut pts = Vec::new();
        for gamma in [1.0f64, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0] {
            let (ax, ay) = ((gamma * aspect).sqrt() * d_p, (gamma / aspect).sqrt() * d_p);
            if ax > g.lx || ay > g.ly {
                continue;
            }
            let grained: Vec<Vec<f64>> = window.iter().map(|q| coarse_grain(&g, q, ax, ay)).collect();
            let grained_t: Vec<Vec<f64>> = theta_window.iter().map(|t| coarse_grain(&g, t, ax, ay)).collect();
            let s = sigma(&grained, &grained_t);
            let _ = writeln!(cg, "{gamma},{aspect},{ax},{ay},{s},{}", s / base);
            pts.push((gamma, s / base));
        }
        curves.push(Series { label: format!("a_x/a_y = {aspect:.2}"), points: pts, line: true, color });
    }
    std::fs::write(out.join("coarse_graining.csv"), cg).map_err(|e| err(e.to_string()))?;
    let mut ta = String::from("window_samples,window_time,sigma,sigma_normalised\n");
    let dt_sample = if bed.len() > 1 { bed[1].1 - bed[0].1 } else { 0.0 };
    let mut tpts = Vec::new();
    let mut k = 1;
    while k <= window.len() {
        let average = |w: &[Vec<f64>]| -> Vec<Vec<f64>> {
            w.chunks(k)
                .filter(|c| c.len() == k)
                .map(|c| (0..m).map(|i| c.iter().map(|q| q[i]).sum::<f64>() / k as f64).collect())
                .collect()
        };
        let s = sigma(&average(&window), &average(&theta_window));
        let _ = writeln!(ta, "{k},{},{s},{}", k as f64 * dt_sample, s / base);
        tpts.push((k as f64 * dt_sample, s / base));
        k *= 2;
    }
    std::fs::write(out.join("time_averaging.csv"), ta).map_err(|e| err(e.to_string()))?;

    // Plots.
    let mpm_data: Vec<(f64, f64)> = MPM_DATA
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("ID"))
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.get(12)?.trim().parse::<f64>().ok()? - 0.047, f.get(13)?.trim().parse().ok()?))
        })
        .collect();
    let th: Vec<f64> = (1..=60).map(|i| 0.005 * i as f64).collect();
    let flux = Chart {
        title: "Einstein number vs excess Shields stress".into(),
        x_label: "θ − θ_cr".into(),
        y_label: "q*".into(),
        log_x: true,
        log_y: true,
        series: vec![
            Series {
                label: "Wong & Parker 4.93 (θ−θ_cr)^1.6".into(),
                points: th.iter().map(|x| (*x, 4.93 * x.powf(1.6))).collect(),
                line: true,
                color: "#1f77b4",
            },
            Series {
                label: "MPM 8 (θ−θ_cr)^1.5".into(),
                points: th.iter().map(|x| (*x, 8.0 * x.powf(1.5))).collect(),
                line: true,
                color: "#7f7f7f",
            },
            Series {
                label: "MPM 1948 flume data (θ_cr = 0.047)".into(),
                points: mpm_data,
                line: false,
                color: "#bcbd22",
            },
            Series {
                label: "this run (Θ − θ_cr(Ga))".into(),
                points: vec![(theta - derived.theta_cr, a.q_star)],
                line: false,
                color: "#d62728",
            },
        ],
    };
    let time = Chart {
        title: "Einstein number over time".into(),
        x_label: "t (H/u_τ)".into(),
        y_label: "q* = ⟨q_x⟩ √Θ / d_p".into(),
        log_x: false,
        log_y: false,
        series: vec![Series { label: "q*(t)".into(), points: series, line: true, color: "#1f77b4" }],
    };
    let grain = Chart {
        title: "Scatter of q̂ under coarse graining".into(),
        x_label: "γ = A / d_p²".into(),
        y_label: "σ / σ(no averaging)".into(),
        log_x: true,
        log_y: false,
        series: curves,
    };
    let tavg = Chart {
        title: "Scatter of q̂ under time averaging".into(),
        x_label: "T".into(),
        y_label: "σ / σ(no averaging)".into(),
        log_x: false,
        log_y: false,
        series: vec![Series { label: "a_x = a_y = node".into(), points: tpts, line: true, color: "#1f77b4" }],
    };
    for (name, c) in
        [("flux_vs_shields", flux), ("q_star_time", time), ("coarse_graining", grain), ("time_averaging", tavg)]
    {
        std::fs::write(out.join(format!("{name}.svg")), c.to_svg()).map_err(|e| err(e.to_string()))?;
    }
    let json = serde_json::to_string_pretty(&a).expect("serialises");
    std::fs::write(out.join("analysis.json"), json).map_err(|e| err(e.to_string()))?;
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coarse_graining_keeps_constants_and_the_mean() {
        // Non-uniform (GLL-like) weights: the box average of a constant is that constant,
        // and a box as wide as the domain gives the area mean everywhere.
        let g = CouplingGrid::new(
            vec![0.0, 0.1, 0.35, 0.6, 0.8],
            vec![0.0, 0.2, 0.5],
            vec![0.0, 1.0],
            (vec![0.1, 0.2, 0.25, 0.23, 0.22], vec![0.3, 0.3, 0.4], vec![0.5, 0.5]),
            1.0,
            1.0,
        )
        .unwrap();
        let c = vec![2.5; 15];
        assert!(coarse_grain(&g, &c, 0.3, 0.3).iter().all(|v| (v - 2.5).abs() < 1e-14));
        let f: Vec<f64> = (0..15).map(|k| (k * k) as f64).collect();
        let full = coarse_grain(&g, &f, 1.0, 1.0);
        let m = area_mean(&g, &f);
        assert!(full.iter().all(|v| (v - m).abs() < 1e-12 * m), "{full:?} vs {m}");
        // One-node boxes change nothing (w f / w: round-off only).
        let same = coarse_grain(&g, &f, 1e-6, 1e-6);
        assert!(same.iter().zip(&f).all(|(a, b)| (a - b).abs() <= 1e-15 * b.abs()), "{same:?}");
    }

    #[test]
    fn power_law_fit_recovers_an_exact_law() {
        let pairs: Vec<(f64, f64)> = (1..20).map(|i| 0.01 * i as f64).map(|x| (x, 4.93 * x.powf(1.6))).collect();
        let (a, b) = power_law_fit(&pairs).unwrap();
        assert!((a - 4.93).abs() < 1e-10 && (b - 1.6).abs() < 1e-12, "{a} {b}");
        assert!(power_law_fit(&[(0.1, 1.0)]).is_none());
    }

    #[test]
    fn transport_formulas_match_the_reference_table() {
        // bedload_formulas.csv (reference data): θ = 0.1 → MPM 9.761213e-02, WP 4.484234e-02.
        assert!((mpm(0.1) - 9.761213e-2).abs() < 1e-7);
        assert!((wong_parker(0.1, 0.047) - 4.484234e-2).abs() < 1e-7);
        assert_eq!(wong_parker(0.01, 0.047), 0.0);
    }
}
