//! Particles from a file (`[particles.bed] from`): the shipped scenes of a few particles
//! against their closed forms, and a LAMMPS `write_data` file through the whole chain (the
//! coupler, the particle process, the recording).

mod common;

use common::*;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs a scene of the repository (its `bed.from` paths start at its directory, not the
/// working directory's) and returns its `particle/state` samples.
fn run_shipped(name: &str) -> Vec<(u64, Vec<Vec<f64>>)> {
    let dir = scratch(name);
    let (scene, out) = (repo().join(format!("scenes/{name}.toml")), dir.join("out"));
    let o = run_coupler(&["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}: {}", scene.display(), text(&o));
    states(&out)
}

/// The `particle/state` samples of a run: (step, nine arrays of STATE_LAYOUT).
fn states(out: &Path) -> Vec<(u64, Vec<Vec<f64>>)> {
    coupler::record::read_all(&out.join("run.mcap"))
        .unwrap()
        .into_iter()
        .filter(|m| m.0 == "particle/state")
        .map(|m| {
            let (h, v) = coupler::record::parse_field_bytes(&m.2).unwrap();
            let n = h.n_nodes as usize;
            (h.step, v.chunks(n).map(<[f64]>::to_vec).collect())
        })
        .collect()
}

/// Eqs. 30–32 in vacuum: the linear spring–dashpot's closed-form restitution is e_n (0.3 by
/// default). Tolerance 1 %: the impulse scheme's verified accuracy at ≥ 10 steps per contact
/// (particle-proc/VERIFICATION.md, `restitution_*`).
#[test]
fn two_spheres_from_a_csv_rebound_at_the_restitution_coefficient() {
    let s = run_shipped("two-spheres");
    let (first, last) = (&s[0].1, &s.last().unwrap().1);
    // the file's positions and velocities at step 0
    assert_eq!([first[0][0], first[0][1], first[3][0], first[3][1]], [0.2, 0.23, 0.5, -0.5]);
    assert_eq!(s.last().unwrap().0, 100);
    let (closing, separating) = (first[3][0] - first[3][1], last[3][1] - last[3][0]);
    let e = separating / closing;
    eprintln!("two spheres: restitution {e:.6} (closed form 0.3)");
    assert!((e - 0.3).abs() < 0.01 * 0.3, "restitution {e}, closed form 0.3");
    // head-on: no tangential or vertical motion, no spin
    for c in [4, 5, 6, 7, 8] {
        assert!(last[c].iter().all(|v| v.abs() < 1e-12), "component {c}: {:?}", last[c]);
    }
}

/// Schiller–Naumann terminal velocity, independent of the product's code: the root of
/// Re (1 + 0.15 Re^0.687) = Ga²/18 (buoyant weight = drag), Ga = Re_τ d_p/√Θ.
fn schiller_naumann_terminal_re(ga: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, ga * ga / 18.0);
    for _ in 0..100 {
        let re = 0.5 * (lo + hi);
        if re * (1.0 + 0.15 * re.powf(0.687)) < ga * ga / 18.0 {
            lo = re;
        } else {
            hi = re;
        }
    }
    0.5 * (lo + hi)
}

/// One sphere from a CSV settles in fluid at rest at Schiller & Naumann's terminal speed.
/// Tolerance 1e-4: after 0.1 time units (about 15 relaxation times of the drag-linearised
/// response, 6.8e-3 with added mass) the transient is below 1e-6; measured 1e-7.
#[test]
fn a_sphere_from_a_csv_settles_at_the_schiller_naumann_terminal_speed() {
    let s = run_shipped("settling-sphere");
    let (step, last) = s.last().unwrap();
    assert_eq!(*step, 1000);
    let (re_tau, d_p, shields) = (180.0, 0.025, 0.0914);
    let re_t = schiller_naumann_terminal_re(re_tau * d_p / f64::sqrt(shields));
    let re = -last[5][0] * d_p * re_tau;
    eprintln!("settling sphere: Re {re:.6}, |v| {:.6}; Schiller-Naumann Re_t {re_t:.6}", -last[5][0]);
    assert!((re / re_t - 1.0).abs() < 1e-4, "terminal Re {re}, Schiller-Naumann {re_t}");
    assert!(last[3][0].abs() < 1e-9 && last[4][0].abs() < 1e-9, "horizontal drift {} {}", last[3][0], last[4][0]);
}

/// A file LAMMPS's `write_data` wrote (particle-proc/data/lammps-sphere.data) starts a dry
/// run: the particle count `explain` prints, and the first recorded state is LAMMPS's atoms
/// relative to its box origin, in ID order, with the type-1 atoms fixed.
#[test]
fn a_lammps_data_file_starts_a_run_where_lammps_placed_the_atoms() {
    let dir = scratch("lammps-data");
    let data = repo().join("particle-proc/data/lammps-sphere.data");
    let body = format!(
        "[domain]\nlx = 0.5\nly = 0.25\nlz = 1.31\n[run]\nsteps = 5\ndt = 1e-4\n\
         [particles.model]\npreset = \"dry\"\n[particles.bed]\nfrom = \"{}\"\nfixed_types = [1]\n",
        data.display()
    );
    let scene = write(&dir, "scene.toml", &body);
    let o = run_coupler(&["explain", scene.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let n = text(&o).lines().find(|l| l.contains("n_particles")).map(str::to_string).unwrap_or_default();
    assert!(n.split_whitespace().any(|w| w == "6" || w == "6.000000e0"), "explain: {n}");
    let out = run_ok(&dir, "out", &body);
    let s = states(&out);
    let x0 = &s[0].1;
    // atoms 1, 4, 6 of the file: (-0.15, 0.1, 0.1125), (-0.1, 0.25, 0.6), (0.29 + 0.5, 0.29, 1)
    // from (xlo, ylo, zlo) = (-0.2, 0.05, 0.1), the last wrapped into lx = 0.5
    for (i, want) in [(0, [0.05, 0.05, 0.0125]), (3, [0.1, 0.2, 0.5]), (5, [0.49, 0.24, 0.9])] {
        let got = [x0[0][i], x0[1][i], x0[2][i]];
        assert!((0..3).all(|k| (got[k] - want[k]).abs() < 1e-12), "atom {}: {got:?}, want {want:?}", i + 1);
    }
    // the fixed type-1 atoms stay where they are; the others fall under gravity
    let last = &s.last().unwrap().1;
    assert_eq!([last[2][0], last[2][1]], [x0[2][0], x0[2][1]]);
    assert!(last[5][2] < 0.0, "atom 3 falls: vz {}", last[5][2]);
}

/// Bad `bed.from` input: the key, the value and what is allowed, before any process starts.
#[test]
fn a_bad_particle_file_is_refused_with_the_key_and_the_line() {
    let dir = scratch("bad-from");
    let csv = write(&dir, "p.csv", "x,y,z\n0.1,0.1,0.5\n0.2,0.1,abc\n");
    let body = |from: &Path, extra: &str| {
        format!(
            "[domain]\nlx = 0.5\nly = 0.25\nlz = 1.0\n[run]\nsteps = 5\ndt = 1e-4\n[particles.model]\npreset = \"dry\"\n\
             [particles.bed]\nfrom = \"{}\"\n{extra}",
            from.display()
        )
    };
    for (extra, want) in
        [("", "line 3: z = \"abc\" is not a number"), ("n_particles = 10\n", "particles.bed.n_particles")]
    {
        let scene = write(&dir, "scene.toml", &body(&csv, extra));
        let o = run_coupler(&["run", scene.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]);
        assert!(!o.status.success());
        assert!(text(&o).contains(want), "{want}: {}", text(&o));
    }
    let scene = write(&dir, "scene.toml", &body(&dir.join("missing.csv"), ""));
    let o = run_coupler(&["explain", scene.to_str().unwrap()]);
    assert!(!o.status.success() && text(&o).contains("particles.bed.from"), "{}", text(&o));
}
