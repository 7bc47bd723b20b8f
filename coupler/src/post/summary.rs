//! Several cases together: `cases.csv`, the paper's Fig. 3 (q* against the measured
//! ⟨θ_x⟩ − θ_cr with Wong & Parker and its factor-2 band, MPM and its 1948 flume data), the
//! Table 4 comparisons (relative changes of ⟨q_x⟩ and ⟨θ_x⟩ between the EL3-family cases the
//! paper compares, its value beside each) and `summary.json`.

use super::analyze::{AnalyzeError, CaseStats, Window, load_cases};
use super::svg::{Chart, Series};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Meyer-Peter & Müller (1948) flume data (Shields stress, q*), copied with its source header.
const MPM_DATA: &str = include_str!("../../data/Meyer-Peter_Muller_1948_data.csv");

/// The paper's comparisons of the EL3 family (§3.2, Table 4): (case, against, the paper's
/// relative change of ⟨q_x⟩ in %, or `None` where it says only "little change"). First each
/// case against EL3 — stated for EL3e, EL3b, EL3c; implied for EL3a (1.21 × 0.60), EL3f
/// (0.57 × EL3c ≈ EL3) and EL3d (1.15 × 0.57) by chaining the paper's pairwise changes —
/// then the pairs the paper states (EL3d against EL3a: "nearly the same").
pub const TABLE4: [(&str, &str, Option<f64>); 10] = [
    ("EL3a", "EL3", Some(-27.0)),
    ("EL3b", "EL3", Some(-68.0)),
    ("EL3c", "EL3", None),
    ("EL3d", "EL3", Some(-34.0)),
    ("EL3e", "EL3", Some(-40.0)),
    ("EL3f", "EL3", Some(-43.0)),
    ("EL3a", "EL3e", Some(21.0)),
    ("EL3f", "EL3c", Some(-43.0)),
    ("EL3d", "EL3f", Some(15.0)),
    ("EL3d", "EL3a", None),
];

/// Analyses the recordings (legs of one scene join into one case) over the window; writes
/// each case's outputs (into `out` for a single case, `out/<case>/` for several) and the
/// summary files into `out`.
pub fn analyze(paths: &[PathBuf], out: &Path, w: Window) -> Result<Vec<CaseStats>, AnalyzeError> {
    if paths.is_empty() {
        return Err(AnalyzeError { path: out.display().to_string(), what: "no recording given".into() });
    }
    let cases = load_cases(paths)?;
    let single = cases.len() == 1;
    let stats = cases
        .iter()
        .map(|c| c.analyze(w, &if single { out.to_path_buf() } else { out.join(c.name.replace(' ', "_")) }))
        .collect::<Result<Vec<_>, _>>()?;
    let io = |e: std::io::Error| AnalyzeError { path: out.display().to_string(), what: e.to_string() };
    std::fs::write(out.join("cases.csv"), cases_csv(&stats)).map_err(io)?;
    std::fs::write(out.join("flux_vs_shields.svg"), fig3(&stats).to_svg()).map_err(io)?;
    if stats.iter().any(|s| s.case == "EL3") && stats.len() > 1 {
        let (csv, md) = table4(&stats);
        std::fs::write(out.join("table4.csv"), csv).map_err(io)?;
        std::fs::write(out.join("table4.md"), md).map_err(io)?;
    }
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&stats).expect("serialises")).map_err(io)?;
    Ok(stats)
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(String::new, |v| v.to_string())
}

/// One row per case, the columns of `results/scaled/cases.csv`.
pub fn cases_csv(stats: &[CaseStats]) -> String {
    let mut s = String::from(
        "case,Theta,theta_cr,theta_x_viscous,theta_x_total,q_star,q_star_stderr,q_star_wong_parker,t_from,t_to,\
         wall_s,grid_points,n_particles,order\n",
    );
    for c in stats {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.case,
            c.theta,
            c.theta_cr,
            opt(c.theta_x_viscous),
            opt(c.theta_x_total),
            c.q_star,
            c.q_star_stderr,
            c.q_star_wong_parker,
            c.t_from,
            c.t_to,
            c.wall_s,
            c.grid_points,
            c.n_particles,
            c.order.map_or_else(String::new, |o| o.to_string())
        );
    }
    s
}

/// Fig. 3: each case at its measured ⟨θ_x⟩ − θ_cr (the nominal Θ − θ_cr when not measured).
pub fn fig3(stats: &[CaseStats]) -> Chart {
    let mpm_data: Vec<(f64, f64)> = MPM_DATA
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("ID"))
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.get(12)?.trim().parse::<f64>().ok()? - 0.047, f.get(13)?.trim().parse().ok()?))
        })
        .collect();
    let th: Vec<f64> = (0..=60).map(|i| 10f64.powf(-3.0 + 2.7 * i as f64 / 60.0)).collect();
    let wp = |f: f64| th.iter().map(|x| (*x, f * 4.93 * x.powf(1.6))).collect();
    let measured: Vec<(f64, f64)> =
        stats.iter().filter_map(|c| Some((c.theta_x_viscous? - c.theta_cr, c.q_star))).collect();
    let nominal: Vec<(f64, f64)> = stats.iter().map(|c| (c.theta - c.theta_cr, c.q_star)).collect();
    Chart {
        title: "Einstein number vs excess Shields stress (Fig. 3)".into(),
        x_label: "⟨θ_x⟩ − θ_cr".into(),
        y_label: "q* = ⟨q_x⟩ √Θ / d_p".into(),
        log_x: true,
        log_y: true,
        series: vec![
            Series {
                label: "Wong & Parker 4.93 (θ−θ_cr)^1.6".into(), points: wp(1.0), line: true, color: "#1f77b4"
            },
            Series { label: "× 2 and ÷ 2".into(), points: wp(2.0), line: true, color: "#aec7e8" },
            Series { label: String::new(), points: wp(0.5), line: true, color: "#aec7e8" },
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
            Series { label: "runs at the nominal Θ − θ_cr".into(), points: nominal, line: false, color: "#ff9896" },
            Series {
                label: "runs at the measured ⟨θ_x⟩ − θ_cr".into(),
                points: measured,
                line: false,
                color: "#d62728",
            },
        ],
    }
}

/// The Table 4 comparisons the paper makes, with ours where both cases were analysed.
pub fn table4(stats: &[CaseStats]) -> (String, String) {
    let find = |n: &str| stats.iter().find(|c| c.case == n);
    let mut csv = String::from(
        "case,against,q_change_percent,q_change_stderr_percent,paper_q_change_percent,theta_x_change_percent\n",
    );
    let mut md =
        String::from("| case | against | ⟨q_x⟩ change (ours) | paper | ⟨θ_x⟩ change (ours) |\n|---|---|---|---|---|\n");
    for (case, against, paper) in TABLE4 {
        let (Some(a), Some(b)) = (find(case), find(against)) else { continue };
        let dq = 100.0 * (a.q_star / b.q_star - 1.0);
        // error of a ratio of independent means
        let eq = 100.0 * a.q_star / b.q_star
            * ((a.q_star_stderr / a.q_star).powi(2) + (b.q_star_stderr / b.q_star).powi(2)).sqrt();
        let dt = match (a.theta_x_viscous, b.theta_x_viscous) {
            (Some(x), Some(y)) => Some(100.0 * (x / y - 1.0)),
            _ => None,
        };
        let p = paper.map_or_else(|| "little change".to_string(), |p| format!("{p:+.0} %"));
        let _ = writeln!(csv, "{case},{against},{dq},{eq},{},{}", opt(paper), opt(dt));
        let _ = writeln!(
            md,
            "| {case} | {against} | {dq:+.1} ± {eq:.1} % | {p} | {} |",
            dt.map_or_else(|| "–".into(), |d| format!("{d:+.1} %"))
        );
    }
    (csv, md)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn case(name: &str, q: f64, theta: f64) -> CaseStats {
        let mut c: CaseStats = serde_json::from_value(serde_json::json!({
            "case": name, "recordings": [], "release": 8.0, "t_from": 0.5, "t_to": 2.0, "samples": 10,
            "Theta": 0.0914, "theta_cr": 0.0227, "d_p": 0.025, "mean_q_x": 0.0, "q_star": q, "q_star_stderr": 0.01 * q,
            "theta_x_viscous": theta, "theta_x_viscous_stderr": 0.0, "theta_x_total": theta, "theta_x_balance": 0.09,
            "q_star_wong_parker": 0.0, "q_star_wong_parker_nominal": 0.0, "q_star_mpm": 0.0, "mean_bed_elevation": 0.31,
            "spin_up": null, "scatter_node": null, "note": "", "wall_s": 1.0, "grid_points": 1, "n_particles": 1, "order": 11
        }))
        .unwrap();
        c.case = name.into();
        c
    }

    #[test]
    fn table4_rows_are_the_papers_comparisons() {
        let stats = [case("EL3", 0.05, 0.07), case("EL3e", 0.03, 0.07), case("EL3b", 0.016, 0.0735)];
        let (csv, md) = table4(&stats);
        let rows: Vec<&str> = csv.lines().skip(1).collect();
        // EL3b and EL3e against EL3 (the pairs with EL3a, EL3c, EL3d, EL3f are absent)
        assert_eq!(rows.len(), 2, "{csv}");
        let b: Vec<f64> = rows[0].split(',').skip(2).filter_map(|v| v.parse().ok()).collect();
        assert!((b[0] + 68.0).abs() < 1e-9 && (b[2] + 68.0).abs() < 1e-12 && (b[3] - 5.0).abs() < 1e-9, "{rows:?}");
        assert!(md.contains("| EL3e | EL3 | -40.0 ± 0.8 % | -40 % |"), "{md}");
        assert!(cases_csv(&stats).lines().count() == 4);
    }
}
