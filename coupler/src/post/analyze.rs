//! `coupler analyze RUN.mcap…`: the bedload statistics of runs against the paper (docs/
//! physics.md, "Bed statistics").
//!
//! Recordings of one scene are the legs of one run (joined by step); recordings of
//! different scenes are different cases. Per case, over a window in time after the release
//! of the frozen bed (`particles.time.release`; default t = 0.5–2, the paper's): the Einstein
//! number q* = ⟨q_x⟩ √Θ / d_p with its standard error from block averages; the measured
//! Shields stress ⟨θ_x⟩ = Θ ⟨τ_xz(z_b)⟩ (viscous, at the local bed surface: the paper's
//! "bed shear stress at the interface"), the same with the Reynolds stress −⟨u′w′⟩ there
//! added, and Θ G (L_z − ⟨z_b⟩) (the whole stress the flow above the bed carries, particles'
//! share included); the spin-up's drift; and the scatter of the local flux (eq. 47) under
//! coarse graining (eq. 46) and time averaging (eq. 48), with u_bed about its power-law fit
//! and w_bed about 0 (Figs. 7–9). [`super::summary`] puts the cases together (Fig. 3,
//! Table 4).

use super::png::Panel;
use super::stats::{FitScatter, area_mean, block_mean, coarse_grain, fit_scatter, mpm, rms_about, wong_parker};
use super::svg::{Chart, Series};
use crate::record::{parse_field_bytes, read_all, read_metadata};
use crate::scene::Scene;
use particle_proc::params::{Config, Preset};
use schemas::CouplingGrid;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use transport::Stream;

#[derive(Debug, thiserror::Error)]
#[error("analyze {path}: {what}")]
pub struct AnalyzeError {
    pub path: String,
    pub what: String,
}

fn fail(path: &Path, what: impl Into<String>) -> AnalyzeError {
    AnalyzeError { path: path.display().to_string(), what: what.into() }
}

/// The step and bulk velocity of a fluid advance's status: by name (`status/fluid` since the
/// diagnostics were named) or as slot 3 of the array older recordings hold. `None` for
/// other statuses (init and checkpoint statuses carry no diagnostics).
fn bulk_velocity(s: &serde_json::Value) -> Option<(u64, f64)> {
    let d = &s["diagnostics"];
    let zero = |v: &serde_json::Value| v.as_f64().is_none_or(|x| x == 0.0);
    let all_zero = match (d.as_object(), d.as_array()) {
        (Some(o), _) => o.values().all(zero),
        (None, Some(a)) => a.iter().all(zero),
        (None, None) => return None,
    };
    if s["kind"] != "done" || all_zero {
        return None;
    }
    let u = d.get("bulk_velocity").or_else(|| d.get(3)).and_then(|v| v.as_f64())?;
    Some((s["step"].as_u64()?, u))
}

/// The statistics window in time after release; `None` ends take the defaults.
#[derive(Debug, Clone, Copy, Default)]
pub struct Window {
    pub from: Option<f64>,
    pub to: Option<f64>,
}

/// Blocks of the standard errors (contiguous block means over the window).
const BLOCKS: usize = 8;

/// One `bed/stats` sample with the fluid's `bed/fluid` sample of the same step.
struct BedSample {
    step: u64,
    time: f64,
    zb: Vec<f64>,
    qx: Vec<f64>,
    /// τ_xz, u, w at z_b (two-way runs).
    fluid: Option<[Vec<f64>; 3]>,
}

/// One case: the legs of a run (recordings of one scene), joined by step.
pub struct Case {
    pub name: String,
    pub scene: Scene,
    pub recordings: Vec<PathBuf>,
    grid: CouplingGrid,
    bed: Vec<BedSample>,
    /// (time, bulk velocity) from `status/fluid`.
    bulk: Vec<(f64, f64)>,
    wall_s: f64,
}

/// The Table 2 name of an EL3-model case by its Θ, else the preset's name.
fn case_name(scene: &Scene, cfg: &Config) -> String {
    let preset = scene.particles.as_ref().map(|p| p.model.preset);
    let table2 = [(0.0229, "EL1"), (0.0457, "EL2"), (0.0914, "EL3"), (0.1554, "EL4")];
    match preset {
        Some(Preset::EL3) => table2
            .iter()
            .find(|(t, _)| (cfg.shields - t).abs() < 1e-9)
            .map_or_else(|| format!("EL3 Θ={}", cfg.shields), |(_, n)| n.to_string()),
        Some(p) => format!("{p:?}").replace("Dry", "dry"),
        None => "run".into(),
    }
}

/// Reads the recordings and groups them into cases (by scene hash, in order of appearance).
pub fn load_cases(paths: &[PathBuf]) -> Result<Vec<Case>, AnalyzeError> {
    let mut cases: Vec<(String, Case)> = Vec::new();
    for path in paths {
        let meta = read_metadata(path).map_err(|e| fail(path, format!("not a readable bedload recording: {e}")))?;
        let text = meta.get("scene").ok_or_else(|| fail(path, "no scene in the recording's metadata"))?;
        let scene = Scene::parse(text, "recorded").map_err(|e| fail(path, e.to_string()))?;
        let Some(cfg) = scene.dem() else { return Err(fail(path, "the run has no DEM particles")) };
        let hash = meta.get("scene_hash").cloned().unwrap_or_else(|| format!("{:016x}", scene.hash()));
        let messages = read_all(path).map_err(|e| fail(path, e.to_string()))?;
        let mut grid = None;
        let mut bed = Vec::new();
        let mut fluid_bed = BTreeMap::new();
        let mut bulk = Vec::new();
        for (topic, _, data) in &messages {
            if topic == "status/fluid" {
                let Ok(s) = serde_json::from_slice::<serde_json::Value>(data) else { continue };
                if let Some((step, u)) = bulk_velocity(&s) {
                    bulk.push((step as f64 * scene.run.dt, u));
                }
                continue;
            }
            let Some((h, p)) = parse_field_bytes(data) else { continue };
            if topic == Stream::FluidGrid.name() {
                grid = Some(CouplingGrid::from_wire(&p).map_err(|e| fail(path, e.to_string()))?);
            } else if topic == Stream::BedStats.name() {
                bed.push((h.step, h.time, p));
            } else if topic == Stream::FluidBed.name() {
                fluid_bed.insert(h.step, p);
            }
        }
        let grid = grid.ok_or_else(|| fail(path, "no fluid/grid in the recording (a run without a fluid)"))?;
        if bed.is_empty() {
            return Err(fail(path, "no bed/stats samples (record.bed_every; or the recording is cut short)"));
        }
        let m = grid.nx() * grid.ny();
        let samples = bed.into_iter().map(|(step, time, p)| {
            let fluid = fluid_bed
                .get(&step)
                .map(|f: &Vec<f64>| [f[m..2 * m].to_vec(), f[2 * m..3 * m].to_vec(), f[3 * m..4 * m].to_vec()]);
            BedSample { step, time, zb: p[..m].to_vec(), qx: p[m..2 * m].to_vec(), fluid }
        });
        let wall_s = std::fs::read(path.with_file_name("summary.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .and_then(|s| s["totals"]["wall"].as_f64())
            .unwrap_or(f64::NAN);
        match cases.iter_mut().find(|(h, _)| *h == hash) {
            Some((_, c)) => {
                if c.grid.n_nodes() != grid.n_nodes() {
                    return Err(fail(path, "a leg of the same scene on another grid"));
                }
                c.bed.extend(samples);
                c.bulk.extend(bulk);
                c.recordings.push(path.clone());
                c.wall_s += wall_s;
            }
            None => {
                let name = case_name(&scene, cfg);
                let case =
                    Case { name, scene, recordings: vec![path.clone()], grid, bed: samples.collect(), bulk, wall_s };
                cases.push((hash, case));
            }
        }
    }
    let mut out: Vec<Case> = cases.into_iter().map(|(_, c)| c).collect();
    for c in &mut out {
        // legs joined by step; a step recorded twice (overlapping legs: a leg restarted from
        // a checkpoint before the end of the last) counts once, the sample with the fluid's
        // bed statistics first (a leg cut short may lack them). A restart continues bit for
        // bit, so a step whose two samples differ is two runs of one scene (e.g. two
        // releases from one spin-up with different binaries), which are not legs.
        c.bed.sort_by_key(|b| (b.step, b.fluid.is_none()));
        if let Some(w) = c.bed.windows(2).find(|w| w[0].step == w[1].step && (w[0].zb != w[1].zb || w[0].qx != w[1].qx))
        {
            let files: Vec<String> = c.recordings.iter().map(|p| p.display().to_string()).collect();
            return Err(fail(
                &c.recordings[0],
                format!(
                    "recordings of one scene ({}) differ at step {}, which more than one of them holds: two \
                     runs, not legs of one; analyze each alone",
                    files.join(", "),
                    w[0].step
                ),
            ));
        }
        c.bed.dedup_by_key(|b| b.step);
        c.bulk.sort_by(|a, b| a.0.total_cmp(&b.0));
        c.bulk.dedup_by(|a, b| a.0 == b.0);
    }
    // the same name twice (e.g. another resolution): numbered
    for i in 1..out.len() {
        let k = out[..i]
            .iter()
            .filter(|c| c.name == out[i].name || c.name.starts_with(&format!("{}#", out[i].name)))
            .count();
        if k > 0 {
            out[i].name = format!("{}#{}", out[i].name, k + 1);
        }
    }
    Ok(out)
}

/// The spin-up's stationarity (paper §2; docs/physics.md): the relative change of the bulk
/// velocity and of the bed shear stress ⟨τ_xz(z_b)⟩ between the two time units before release.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SpinUp {
    pub frozen_time: f64,
    pub bulk_velocity: f64,
    pub bulk_drift: f64,
    pub bed_shear: f64,
    pub bed_shear_drift: f64,
    /// Both drifts below 1 %.
    pub stationary: bool,
}

/// Eq. 47 and its relatives at one averaging (Figs. 7d, 8, 9).
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Scatter {
    pub q: Option<FitScatter>,
    pub u_bed: Option<FitScatter>,
    pub w_bed: f64,
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct CaseStats {
    pub case: String,
    pub recordings: Vec<String>,
    pub release: f64,
    /// The window actually covered, in time after release.
    pub t_from: f64,
    pub t_to: f64,
    pub samples: usize,
    #[serde(rename = "Theta")]
    pub theta: f64,
    pub theta_cr: f64,
    pub d_p: f64,
    pub mean_q_x: f64,
    pub q_star: f64,
    pub q_star_stderr: f64,
    /// Θ ⟨τ_xz(z_b)⟩, viscous, at the local bed surface (Fig. 3's abscissa + θ_cr).
    pub theta_x_viscous: Option<f64>,
    pub theta_x_viscous_stderr: Option<f64>,
    /// Θ ⟨τ_xz − u′w′⟩ at z_b: the fluid's viscous and Reynolds stress at the interface.
    pub theta_x_total: Option<f64>,
    /// Θ G_x (L_z − ⟨z_b⟩): all the stress the flow above the bed carries (fluid and
    /// particles), from the momentum balance.
    pub theta_x_balance: f64,
    /// Wong & Parker at the measured (viscous) ⟨θ_x⟩, else at the nominal Θ.
    pub q_star_wong_parker: f64,
    pub q_star_wong_parker_nominal: f64,
    pub q_star_mpm: f64,
    pub mean_bed_elevation: f64,
    pub spin_up: Option<SpinUp>,
    pub scatter_node: Option<Scatter>,
    pub note: String,
    pub wall_s: f64,
    pub grid_points: usize,
    pub n_particles: usize,
    pub order: Option<usize>,
}

/// One averaging of the scatter: γ (or T), the aspect ratio, and the three σ normalised.
struct Curve {
    label: String,
    points: Vec<(f64, [f64; 3])>,
}

impl Case {
    fn cfg(&self) -> &Config {
        self.scene.dem().expect("a case has particles")
    }

    /// Samples whose time after release lies in the window (defaults: 0.5–2 after a
    /// release, else the second half of the run).
    fn window(&self, w: Window) -> Result<(f64, f64, Vec<&BedSample>), AnalyzeError> {
        let release = self.cfg().release;
        let t_end = self.bed.last().map_or(0.0, |b| b.time) - release;
        let (from, to) = if release > 0.0 {
            (w.from.unwrap_or(0.5), w.to.unwrap_or(2.0))
        } else {
            (w.from.unwrap_or(0.5 * t_end), w.to.unwrap_or(f64::INFINITY))
        };
        if from >= to {
            return Err(fail(
                &self.recordings[0],
                format!("the window --from {from} after --to {to}: allowed from < to"),
            ));
        }
        let inside: Vec<&BedSample> =
            self.bed.iter().filter(|b| b.time - release >= from - 1e-9 && b.time - release <= to + 1e-9).collect();
        if inside.is_empty() {
            let t0 = self.bed.first().map_or(0.0, |b| b.time) - release;
            return Err(fail(
                &self.recordings[0],
                format!(
                    "the window t = {from}–{to} after release holds no bed sample: the run's samples span \
                     t = {t0:.4}–{t_end:.4} after release (t_release = {release})"
                ),
            ));
        }
        let (a, b) = (inside[0].time - release, inside[inside.len() - 1].time - release);
        Ok((a, b, inside))
    }

    /// The run's history at the bed samples: bulk velocity (the fluid's status of that step),
    /// ⟨τ_xz(z_b)⟩, the bed-surface Reynolds stress −⟨u′w′⟩ and rms u′ (u′, w′ about their
    /// plane means: turbulence that decays shows here first) and ⟨z_b⟩ — the spin-up's
    /// approach to a stationary flow.
    fn history(&self) -> String {
        let mut s = String::from(
            "step,time,time_after_release,bulk_velocity,bed_shear,bed_reynolds_stress,bed_u_rms,mean_z_b\n",
        );
        let release = self.cfg().release;
        let g = &self.grid;
        for b in &self.bed {
            let k = self.bulk.partition_point(|p| p.0 < b.time - 1e-12);
            let bulk = self.bulk.get(k).filter(|p| (p.0 - b.time).abs() < 1e-9).map_or(f64::NAN, |p| p.1);
            let (tau, rs, rms) = b.fluid.as_ref().map_or((f64::NAN, f64::NAN, f64::NAN), |f| {
                let mu = area_mean(g, &f[1]);
                let u2: Vec<f64> = f[1].iter().map(|u| (u - mu) * (u - mu)).collect();
                let tau = area_mean(g, &f[0]);
                (tau, total_stress(g, f) - tau, area_mean(g, &u2).sqrt())
            });
            let _ = writeln!(
                s,
                "{},{},{},{bulk},{tau},{rs},{rms},{}",
                b.step,
                b.time,
                b.time - release,
                area_mean(g, &b.zb)
            );
        }
        s
    }

    /// The bulk velocity and the bed shear ⟨τ_xz(z_b)⟩ over time, each relative to its last
    /// value, so that a drift shows on one axis.
    fn history_chart(&self) -> Chart {
        let release = self.cfg().release;
        let shear: Vec<(f64, f64)> = self
            .bed
            .iter()
            .filter_map(|b| Some((b.time - release, area_mean(&self.grid, &b.fluid.as_ref()?[0]))))
            .collect();
        let bulk: Vec<(f64, f64)> = self.bulk.iter().map(|p| (p.0 - release, p.1)).collect();
        let rel = |s: &[(f64, f64)]| -> Vec<(f64, f64)> {
            let last = s.last().map_or(1.0, |p| p.1);
            s.iter().map(|p| (p.0, p.1 / last)).collect()
        };
        Chart {
            title: format!("{}: spin-up and run (relative to the last value)", self.name),
            x_label: "t after release (H/u_τ)".into(),
            y_label: "value / last value".into(),
            log_x: false,
            log_y: false,
            series: vec![
                Series { label: "bulk velocity".into(), points: rel(&bulk), line: true, color: "#1f77b4" },
                Series {
                    label: "bed shear ⟨τ_xz(z_b)⟩".into(), points: rel(&shear), line: true, color: "#d62728"
                },
            ],
        }
    }

    fn spin_up(&self) -> Option<SpinUp> {
        let r = self.cfg().release;
        if r < 2.0 {
            return None;
        }
        let halves = |series: &[(f64, f64)]| {
            let mean = |a: f64, b: f64| {
                let v: Vec<f64> = series.iter().filter(|p| p.0 > a && p.0 <= b).map(|p| p.1).collect();
                (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            };
            let (first, last) = (mean(r - 2.0, r - 1.0)?, mean(r - 1.0, r)?);
            Some((0.5 * (first + last), (last - first).abs() / (0.5 * (first + last)).abs()))
        };
        let shear: Vec<(f64, f64)> =
            self.bed.iter().filter_map(|b| Some((b.time, area_mean(&self.grid, &b.fluid.as_ref()?[0])))).collect();
        let (u, du) = halves(&self.bulk)?;
        let (s, ds) = halves(&shear)?;
        Some(SpinUp {
            frozen_time: r,
            bulk_velocity: u,
            bulk_drift: du,
            bed_shear: s,
            bed_shear_drift: ds,
            stationary: du < 0.01 && ds < 0.01,
        })
    }

    /// The statistics over the window, and the per-case outputs written into `out`.
    pub fn analyze(&self, w: Window, out: &Path) -> Result<CaseStats, AnalyzeError> {
        let io = |e: std::io::Error| fail(out, e.to_string());
        std::fs::create_dir_all(out).map_err(io)?;
        let cfg = self.cfg();
        let (g, release) = (&self.grid, cfg.release);
        let (theta, d_p, theta_cr) = (cfg.shields, cfg.d_p, cfg.derived().theta_cr);
        let q_scale = theta.sqrt() / d_p;
        // time series over the whole run
        let mut csv =
            String::from("step,time,time_after_release,mean_z_b,mean_q_x,q_star,theta_x_viscous,theta_x_total\n");
        let mut series = Vec::new();
        for b in &self.bed {
            let (mq, mz) = (area_mean(g, &b.qx), area_mean(g, &b.zb));
            let (tv, tt) = b
                .fluid
                .as_ref()
                .map_or((f64::NAN, f64::NAN), |f| (theta * area_mean(g, &f[0]), theta * total_stress(g, f)));
            let _ = writeln!(csv, "{},{},{},{mz},{mq},{},{tv},{tt}", b.step, b.time, b.time - release, mq * q_scale);
            series.push((b.time - release, mq * q_scale));
        }
        std::fs::write(out.join("flux.csv"), csv).map_err(io)?;
        std::fs::write(out.join("history.csv"), self.history()).map_err(io)?;
        std::fs::write(out.join("history.svg"), self.history_chart().to_svg()).map_err(io)?;

        let (t_from, t_to, win) = self.window(w).map_err(|mut e| {
            let end = self.bed.last().map_or(0.0, |b| b.time);
            if end < release {
                e.what += &format!(
                    "; the run ends at t = {end:.4}, before the release at {release}: its spin-up so far is in {}",
                    out.join("history.csv").display()
                );
            }
            e
        })?;
        let q_means: Vec<f64> = win.iter().map(|b| area_mean(g, &b.qx)).collect();
        let (mean_q, q_err) = block_mean(&q_means, BLOCKS);
        let mean_zb = win.iter().map(|b| area_mean(g, &b.zb)).sum::<f64>() / win.len() as f64;
        let with_fluid = win.iter().all(|b| b.fluid.is_some());
        let (tv, tv_err, tt) = if with_fluid {
            let v: Vec<f64> = win.iter().map(|b| theta * area_mean(g, &b.fluid.as_ref().unwrap()[0])).collect();
            let (m, e) = block_mean(&v, BLOCKS);
            let t =
                win.iter().map(|b| theta * total_stress(g, b.fluid.as_ref().unwrap())).sum::<f64>() / win.len() as f64;
            (Some(m), Some(e), Some(t))
        } else {
            (None, None, None)
        };
        let g_x = self.scene.domain.forcing.constant_gradient().map_or(f64::NAN, |g| g[0]);
        let fluid_cfg = self.scene.fluid.as_ref();
        let mut note = String::new();
        if release == 0.0 {
            note += "no frozen-bed spin-up (particles.time.release = 0): a flow started over a bed at rest is a transient, not the paper's statistics; ";
        }
        if !with_fluid {
            note += "no fluid bed statistics (one-way run): θ_x not measured, the scatter is about the spatial mean of q at each time; ";
        }
        let (scatter_node, grained, averaged) = self.scatter(&win, theta_cr, q_scale, with_fluid);
        write_scatter(out, &grained, &averaged).map_err(io)?;
        // Fig. 6: the bed coloured by elevation, u_bed and w_bed at the window's last instant
        let last = win[win.len() - 1];
        let (nx, ny) = (g.nx(), g.ny());
        let mut panels = vec![Panel { values: &last.zb, nx, ny }];
        if let Some([_, u, w]) = &last.fluid {
            panels.extend([Panel { values: u, nx, ny }, Panel { values: w, nx, ny }]);
        }
        let scale = (600 / (nx * panels.len())).clamp(1, 8);
        std::fs::write(out.join("bed_snapshot.png"), super::png::panels(&panels, scale)).map_err(io)?;
        let stats = CaseStats {
            case: self.name.clone(),
            recordings: self.recordings.iter().map(|p| p.display().to_string()).collect(),
            release,
            t_from,
            t_to,
            samples: win.len(),
            theta,
            theta_cr,
            d_p,
            mean_q_x: mean_q,
            q_star: mean_q * q_scale,
            q_star_stderr: q_err * q_scale,
            theta_x_viscous: tv,
            theta_x_viscous_stderr: tv_err,
            theta_x_total: tt,
            theta_x_balance: theta * g_x * (self.scene.domain.lz - mean_zb),
            q_star_wong_parker: wong_parker(tv.unwrap_or(theta), theta_cr),
            q_star_wong_parker_nominal: wong_parker(theta, theta_cr),
            q_star_mpm: mpm(tv.unwrap_or(theta)),
            mean_bed_elevation: mean_zb,
            spin_up: self.spin_up(),
            scatter_node,
            note: note.trim_end_matches("; ").to_string(),
            wall_s: self.wall_s,
            grid_points: g.n_nodes(),
            n_particles: cfg.n_particles,
            order: fluid_cfg.map(|f| f.order),
        };
        let time = Chart {
            title: format!("{}: Einstein number over time", self.name),
            x_label: "t after release (H/u_τ)".into(),
            y_label: "q* = ⟨q_x⟩ √Θ / d_p".into(),
            log_x: false,
            log_y: false,
            series: vec![Series { label: "q*(t)".into(), points: series, line: true, color: "#1f77b4" }],
        };
        std::fs::write(out.join("q_star_time.svg"), time.to_svg()).map_err(io)?;
        let json = serde_json::to_string_pretty(&stats).expect("serialises");
        std::fs::write(out.join("analysis.json"), json).map_err(io)?;
        Ok(stats)
    }

    /// σ of q̂* about its power law in θ̂ − θ_cr (eq. 47), of û_bed about its own, of ŵ_bed
    /// about 0, at the node (no averaging), under coarse graining (aspect ratios 1, 3, 1/3)
    /// and time averaging, normalised by the node values. One-way runs: σ of q̂ about its
    /// spatial mean.
    fn scatter(
        &self,
        win: &[&BedSample],
        theta_cr: f64,
        q_scale: f64,
        with_fluid: bool,
    ) -> (Option<Scatter>, Vec<Curve>, Curve) {
        let (g, theta, d_p) = (&self.grid, self.cfg().shields, self.cfg().d_p);
        // eq. 47 for q̂* and û_bed, ŵ_bed about 0, of fields [q, τ, u, w] per sample
        let fits = |fields: &[[&[f64]; 4]]| -> Scatter {
            let pairs = |k: usize, scale: f64| -> Vec<(f64, f64)> {
                fields
                    .iter()
                    .flat_map(|f| f[1].iter().zip(f[k]).map(move |(t, v)| (theta * t - theta_cr, scale * v)))
                    .collect()
            };
            Scatter {
                q: fit_scatter(&pairs(0, q_scale)),
                u_bed: fit_scatter(&pairs(2, 1.0)),
                w_bed: rms_about(fields.iter().flat_map(|f| f[3].iter().copied()), 0.0),
            }
        };
        let sigma = |fields: &[[&[f64]; 4]]| -> [f64; 3] {
            if !with_fluid {
                let s = fields.iter().flat_map(|f| {
                    let m = area_mean(g, f[0]);
                    f[0].iter().map(move |q| (q - m) * q_scale)
                });
                return [rms_about(s, 0.0), f64::NAN, f64::NAN];
            }
            let f = fits(fields);
            let s = |p: Option<FitScatter>| p.map_or(f64::NAN, |p| p.sigma);
            [s(f.q), s(f.u_bed), f.w_bed]
        };
        let fields_of = |b: &BedSample| -> [Vec<f64>; 4] {
            match &b.fluid {
                Some([t, u, w]) if with_fluid => [b.qx.clone(), t.clone(), u.clone(), w.clone()],
                _ => [b.qx.clone(), vec![], vec![], vec![]],
            }
        };
        let raw: Vec<[Vec<f64>; 4]> = win.iter().map(|b| fields_of(b)).collect();
        fn view(v: &[[Vec<f64>; 4]]) -> Vec<[&[f64]; 4]> {
            v.iter().map(|f| [f[0].as_slice(), f[1].as_slice(), f[2].as_slice(), f[3].as_slice()]).collect()
        }
        let base = sigma(&view(&raw));
        let node = with_fluid.then(|| fits(&view(&raw)));
        let norm = |s: [f64; 3]| [s[0] / base[0], s[1] / base[1], s[2] / base[2]];
        let node_gamma = g.lx / g.nx() as f64 * g.ly / g.ny() as f64 / (d_p * d_p);
        let mut curves = Vec::new();
        for aspect in [1.0, 3.0, 1.0 / 3.0] {
            let mut points = vec![(node_gamma, [1.0; 3])];
            for gamma in [3.0f64, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0, 30000.0] {
                let (ax, ay) = ((gamma * aspect).sqrt() * d_p, (gamma / aspect).sqrt() * d_p);
                if gamma <= node_gamma || ax > g.lx || ay > g.ly {
                    continue;
                }
                let grained: Vec<[Vec<f64>; 4]> = raw
                    .iter()
                    .map(|f| {
                        std::array::from_fn(|k| if f[k].is_empty() { vec![] } else { coarse_grain(g, &f[k], ax, ay) })
                    })
                    .collect();
                points.push((gamma, norm(sigma(&view(&grained)))));
            }
            curves.push(Curve { label: format!("a_x/a_y = {aspect:.2}"), points });
        }
        let dt_sample = if win.len() > 1 { win[1].time - win[0].time } else { 0.0 };
        let mut tpoints = Vec::new();
        let mut k = 1;
        while k <= win.len() / 2 || k == 1 {
            let averaged: Vec<[Vec<f64>; 4]> = raw
                .chunks(k)
                .filter(|c| c.len() == k)
                .map(|c| {
                    std::array::from_fn(|f| {
                        let n = c[0][f].len();
                        (0..n).map(|i| c.iter().map(|s| s[f][i]).sum::<f64>() / k as f64).collect()
                    })
                })
                .collect();
            tpoints.push((k as f64 * dt_sample, norm(sigma(&view(&averaged)))));
            k *= 2;
        }
        (node, curves, Curve { label: "a_x = a_y = node".into(), points: tpoints })
    }
}

/// Θ-free stress at the interface: ⟨τ_xz⟩ − ⟨u′w′⟩ over the bed surface, u′, w′ about their
/// plane means (the Reynolds stress of the bed-surface velocities).
fn total_stress(g: &CouplingGrid, f: &[Vec<f64>; 3]) -> f64 {
    let (mu, mw) = (area_mean(g, &f[1]), area_mean(g, &f[2]));
    let uw: Vec<f64> = f[1].iter().zip(&f[2]).map(|(u, w)| (u - mu) * (w - mw)).collect();
    area_mean(g, &f[0]) - area_mean(g, &uw)
}

fn write_scatter(out: &Path, grained: &[Curve], averaged: &Curve) -> std::io::Result<()> {
    let mut cg = String::from("gamma,aspect,sigma_q,sigma_u_bed,sigma_w_bed\n");
    for c in grained {
        for (gamma, s) in &c.points {
            let _ = writeln!(cg, "{gamma},{},{},{},{}", c.label.trim_start_matches("a_x/a_y = "), s[0], s[1], s[2]);
        }
    }
    std::fs::write(out.join("coarse_graining.csv"), cg)?;
    let mut ta = String::from("window_time,sigma_q,sigma_u_bed,sigma_w_bed\n");
    for (t, s) in &averaged.points {
        let _ = writeln!(ta, "{t},{},{},{}", s[0], s[1], s[2]);
    }
    std::fs::write(out.join("time_averaging.csv"), ta)?;
    let colors = ["#1f77b4", "#d62728", "#2ca02c"];
    let names = ["q̂*", "û_bed", "ŵ_bed"];
    let chart = |title: &str, x: &str, log_x: bool, series: Vec<Series>| Chart {
        title: title.into(),
        x_label: x.into(),
        y_label: "σ / σ(no averaging)".into(),
        log_x,
        log_y: true,
        series,
    };
    let grain = chart(
        "Scatter under coarse graining (eq. 46–47)",
        "γ = A / d_p²",
        true,
        grained
            .iter()
            .zip(colors)
            .map(|(c, color)| Series {
                label: format!("q̂*, {}", c.label),
                points: c.points.iter().map(|(x, s)| (*x, s[0])).collect(),
                line: true,
                color,
            })
            .chain((1..3).map(|k| Series {
                label: format!("{}, a_x/a_y = 1", names[k]),
                points: grained[0].points.iter().map(|(x, s)| (*x, s[k])).collect(),
                line: true,
                color: ["#9467bd", "#8c564b"][k - 1],
            }))
            .collect(),
    );
    std::fs::write(out.join("coarse_graining.svg"), grain.to_svg())?;
    let tavg = chart(
        "Scatter under time averaging (eq. 48)",
        "T (H/u_τ)",
        true,
        (0..3)
            .map(|k| Series {
                label: names[k].into(),
                points: averaged.points.iter().filter(|(t, _)| *t > 0.0).map(|(t, s)| (*t, s[k])).collect(),
                line: true,
                color: colors[k],
            })
            .collect(),
    );
    std::fs::write(out.join("time_averaging.svg"), tavg.to_svg())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{Entry, Recorder, field_bytes};
    use schemas::wire::FieldHeader;

    const SCENE: &str = "[domain]\nlx = 1.0\nly = 0.5\nlz = 1.31\n[run]\ndt = 0.01\nsteps = 400\n\
        [fluid]\nex = 2\ney = 2\nez = 2\norder = 2\n[particles.time]\nrelease = 2.0\n\
        [particles.bed]\nn_particles = 10\n";

    /// A recording of bed samples every 10 steps in `steps`, with known plane means:
    /// ⟨q_x⟩ = q0 ± a alternating, τ_xz = τ0 + cos 2πx, u = 3 + cos 2πx, w = 0.2 cos 2πx (so
    /// ⟨u′w′⟩ = 0.1 on the 4-node period), z_b = 0.31, bulk velocity 15.
    fn leg(path: &Path, steps: std::ops::RangeInclusive<u64>, q0: f64, tau0: f64) {
        let scene = Scene::parse(SCENE, "test").unwrap();
        let g = CouplingGrid::uniform([4, 3, 5], 1.0, 0.5, 0.0, 1.31).unwrap();
        let topics = ["fluid/grid", "bed/stats", "bed/fluid", "status/fluid"];
        let rec = Recorder::start(path, crate::metadata(&scene), &topics).unwrap();
        let h = |step: u64| FieldHeader { step, time: step as f64 * 0.01, ..Default::default() };
        rec.record(Entry { topic: "fluid/grid", sim_time: 0.0, data: field_bytes(&h(0), &g.to_wire()) }).unwrap();
        let m = 12;
        let c: Vec<f64> = (0..m).map(|k| (std::f64::consts::TAU * g.x[k % 4]).cos()).collect();
        for step in steps.filter(|s| s % 10 == 0) {
            let q = q0 + if (step / 10) % 2 == 0 { 0.3 * q0 } else { -0.3 * q0 };
            let mut bed = vec![0.31; m];
            bed.extend(c.iter().map(|c| q * (1.0 + 0.5 * c)));
            bed.extend(vec![0.0; 2 * m]);
            let mut fluid = vec![0.31; m];
            fluid.extend(c.iter().map(|c| tau0 + c));
            fluid.extend(c.iter().map(|c| 3.0 + c));
            fluid.extend(c.iter().map(|c| 0.2 * c));
            let t = step as f64 * 0.01;
            rec.record(Entry { topic: "bed/stats", sim_time: t, data: field_bytes(&h(step), &bed) }).unwrap();
            rec.record(Entry { topic: "bed/fluid", sim_time: t, data: field_bytes(&h(step), &fluid) }).unwrap();
            // the older recordings' form (an array) and today's (named) read alike
            let status = if step % 2 == 0 {
                serde_json::json!({"kind": "done", "step": step, "diagnostics": [0.1, 0.0, 1.0, 15.0, 1.0, 0.0, 0.0, 1.0]})
            } else {
                serde_json::json!({"kind": "done", "step": step, "diagnostics": {"cfl": 0.1, "bulk_velocity": 15.0}})
            };
            rec.record(Entry { topic: "status/fluid", sim_time: t, data: status.to_string().into_bytes() }).unwrap();
        }
        rec.finish().unwrap();
    }

    #[test]
    fn legs_join_and_the_window_is_after_release() {
        let dir = std::env::temp_dir().join(format!("bedload-analyze-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (a, b) = (dir.join("a.mcap"), dir.join("b.mcap"));
        leg(&a, 0..=200, 0.02, 0.08);
        leg(&b, 200..=400, 0.02, 0.08);
        let cases = load_cases(&[a.clone(), b.clone()]).unwrap();
        assert_eq!(cases.len(), 1, "one scene: legs of one run");
        assert_eq!(cases[0].bed.len(), 41, "step 200 of both legs counts once");
        let s = cases[0].analyze(Window::default(), &dir.join("out")).unwrap();
        // t = 2.5 … 4.0 (release at 2): 16 samples, the ±30 % alternation averages out
        assert_eq!((s.samples, s.t_from, s.t_to), (16, 0.5, 2.0));
        let theta: f64 = 0.0914;
        let q_star = 0.02 * theta.sqrt() / 0.025;
        assert!((s.q_star - q_star).abs() < 1e-12 * q_star, "{} vs {q_star}", s.q_star);
        assert!((s.theta_x_viscous.unwrap() - theta * 0.08).abs() < 1e-14);
        assert!((s.theta_x_total.unwrap() - theta * (0.08 - 0.1)).abs() < 1e-14);
        assert!((s.theta_x_balance - theta).abs() < 1e-14, "G (L_z − ⟨z_b⟩) = 1");
        assert_eq!(s.case, "EL3");
        let spin = s.spin_up.unwrap();
        assert!(spin.stationary && spin.bulk_drift == 0.0 && spin.bed_shear_drift.abs() < 1e-14);
        // blocks of two samples average the alternation out: no error left
        assert!(s.q_star_stderr < 1e-12 * q_star, "{}", s.q_star_stderr);
        for f in
            ["flux.csv", "history.csv", "coarse_graining.csv", "time_averaging.csv", "analysis.json", "q_star_time.svg"]
        {
            assert!(dir.join("out").join(f).is_file(), "{f}");
        }
        let history = std::fs::read_to_string(dir.join("out/history.csv")).unwrap();
        let row: Vec<f64> = history.lines().nth(2).unwrap().split(',').map(|v| v.parse().unwrap()).collect();
        // the recorded ⟨u′w′⟩ = 0.1 on the 4-node period: Reynolds stress −0.1; rms u′ = 1/√2
        assert!(row[3] == 15.0 && (row[4] - 0.08).abs() < 1e-15 && (row[7] - 0.31).abs() < 1e-15, "{history}");
        assert!((row[5] + 0.1).abs() < 1e-12 && (row[6] - 0.5f64.sqrt()).abs() < 1e-12, "{history}");
        // two runs of one scene over the same steps (different flux): refused, not joined
        let d = dir.join("d.mcap");
        leg(&d, 200..=400, 0.03, 0.08);
        let e = load_cases(&[a.clone(), d.clone()]).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("differ at step 200") && e.contains("analyze each alone"), "{e}");
        // a spin-up leg alone: no sample after release, and the message says where its history is
        let c = dir.join("c.mcap");
        leg(&c, 0..=150, 0.02, 0.08);
        let e = load_cases(&[c]).unwrap()[0].analyze(Window::default(), &dir.join("c")).unwrap_err().to_string();
        assert!(e.contains("before the release at 2") && dir.join("c/history.csv").is_file(), "{e}");
        // a window outside the run says where the run is
        let e = cases[0].analyze(Window { from: Some(5.0), to: Some(6.0) }, &dir.join("out")).unwrap_err().to_string();
        assert!(e.contains("holds no bed sample") && e.contains("t = -2.0000–2.0000 after release"), "{e}");
        let e = cases[0].analyze(Window { from: Some(1.5), to: Some(1.0) }, &dir.join("out")).unwrap_err().to_string();
        assert!(e.contains("--from 1.5 after --to 1"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
