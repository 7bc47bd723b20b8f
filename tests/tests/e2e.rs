//! Multi-process end-to-end tests: the real coupler executable, real solver processes, real
//! iceoryx2 shared memory, real MCAP files read back by an independent reader.

mod common;

use common::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn coupled_run_records_every_stream_at_every_step() {
    let dir = scratch("record");
    let out = run_ok(&dir, "out", &tracer_scene(30, "sequential", 0.02));
    let json: serde_json::Value =
        serde_json::from_str(&python_mcap(STEPS_BY_TOPIC, &[out.join("run.mcap").to_str().unwrap()])).unwrap();
    let steps = |t: &str| -> Vec<u64> {
        json["steps"][t]
            .as_array()
            .unwrap_or_else(|| panic!("topic {t} missing"))
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect()
    };
    // Streams published every step 0..=30 (step 0 = initial outputs at init).
    let every: Vec<u64> = (0..=30).collect();
    assert_eq!(steps("fluid/fields"), every);
    assert_eq!(steps("particle/state"), every);
    assert_eq!(steps("fluid/grid"), vec![0]);
    // Status: ready, init, 30 advances, stopped; control: init, 30 advances, stop.
    assert_eq!(steps("status/fluid").len(), 33);
    assert_eq!(steps("status/particle").len(), 33);
    assert_eq!(steps("control").len(), 1 + 2 * 30 + 1);
    let meta = json["meta"]["bedload"].as_array().unwrap();
    for key in ["scene", "git_commit", "schema_version", "crate_versions", "scene_hash"] {
        assert!(meta.iter().any(|k| k == key), "metadata lacks {key}");
    }
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 30);
    for k in ["wall", "fluid", "particle", "coupling", "recording"] {
        assert!(summary["per_step"][k].as_f64().unwrap() >= 0.0, "summary per_step.{k}");
    }
}

#[test]
fn replay_reproduces_both_solvers_and_catches_a_changed_parameter() {
    let dir = scratch("replay");
    let out = run_ok(&dir, "out", &tracer_scene(25, "sequential", 0.02));
    let mcap = out.join("run.mcap");
    let tracers = tracers();
    let o =
        run_coupler(&["replay", mcap.to_str().unwrap(), "--drive", "particle", "--solver", tracers.to_str().unwrap()]);
    assert!(o.status.success(), "particle replay: {}", text(&o));
    assert!(text(&o).contains("identical"), "{}", text(&o));
    let o = run_coupler(&["replay", mcap.to_str().unwrap(), "--drive", "fluid"]);
    assert!(o.status.success(), "fluid replay: {}", text(&o));
    // One parameter changed (τ) must be caught at the first step it affects.
    let changed = write(&dir, "changed.toml", &tracer_scene(25, "sequential", 0.021));
    let o = run_coupler(&[
        "replay",
        mcap.to_str().unwrap(),
        "--drive",
        "particle",
        "--solver",
        tracers.to_str().unwrap(),
        "--scene",
        changed.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("first divergence at step 1: particle/state"), "{t}");
}

#[test]
fn replay_reproduces_the_sem_fluid_bit_for_bit() {
    let dir = scratch("replay-sem");
    let out = run_ok(&dir, "out", &sem_tracer_scene(12));
    let mcap = out.join("run.mcap");
    let o = run_coupler(&["replay", mcap.to_str().unwrap(), "--drive", "fluid"]);
    assert!(o.status.success(), "fluid replay: {}", text(&o));
    assert!(text(&o).contains("12 steps"), "{}", text(&o));
    // A changed Re_τ is caught at the first step it affects: the initial profile, in wall units.
    let changed =
        write(&dir, "changed.toml", &sem_tracer_scene(12).replace("[domain]\n", "[domain]\nre_tau = 181.0\n"));
    let o = run_coupler(&["replay", mcap.to_str().unwrap(), "--drive", "fluid", "--scene", changed.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(text(&o).contains("first divergence at step 0: fluid/fields u[0]"), "{}", text(&o));
}

#[test]
fn one_way_coupling_is_identical_in_both_schemes() {
    // One-way: the fluid never reads the particles, so Jacobi and Gauss–Seidel consume the
    // same fields(n) — the recordings must agree bit for bit; the time per step differs.
    let dir = scratch("schemes");
    let mut states = Vec::new();
    for scheme in ["sequential", "parallel"] {
        let scene = write(&dir, &format!("{scheme}.toml"), &tracer_scene(40, scheme, 0.02));
        let out = dir.join(scheme);
        let o = run_coupler(&["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
        assert!(o.status.success(), "{}", text(&o));
        let s: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        println!(
            "{scheme}: {:.3} ms per step (coupling {:.3} ms)",
            1e3 * s["per_step"]["wall"].as_f64().unwrap(),
            1e3 * s["per_step"]["coupling"].as_f64().unwrap()
        );
        states.push(
            coupler::record::read_all(&out.join("run.mcap"))
                .unwrap()
                .into_iter()
                .filter(|m| m.0 == "particle/state")
                .map(|m| m.2)
                .collect::<Vec<_>>(),
        );
    }
    assert_eq!(states[0].len(), 41);
    assert!(states[0] == states[1], "one-way sequential and parallel runs differ");
}

/// Runs `body` (a scene without `[record]`) for 30 steps with checkpoints every 10, restarts
/// from step 20, and compares every stream of the restarted run with the uninterrupted one.
fn restart_matches(name: &str, body: String, streams: &[&str]) {
    let dir = scratch(name);
    let scene = write(&dir, "scene.toml", &(body + "\n[record]\ncheckpoint_every = 10\n"));
    let (full, part) = (dir.join("full"), dir.join("part"));
    let o = run_coupler(&["run", scene.to_str().unwrap(), "--out", full.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{name}: {}", text(&o));
    for step in [10, 20, 30] {
        for role in ["fluid", "particle"] {
            let f = full.join(format!("checkpoints/{role}-{step:08}.ckpt"));
            assert!(f.is_file(), "{name}: {role} checkpoint {step}");
        }
    }
    let ckpt = full.join("checkpoints");
    let (s, p, c) = (scene.to_str().unwrap(), part.to_str().unwrap(), ckpt.to_str().unwrap());
    let o = run_coupler(&["run", s, "--out", p, "--quiet", "--restart", c, "--from", "20"]);
    assert!(o.status.success(), "{name}: {}", text(&o));
    for topic in streams {
        let samples = |d: &std::path::Path| -> std::collections::BTreeMap<u64, Vec<u8>> {
            coupler::record::read_all(&d.join("run.mcap"))
                .unwrap()
                .into_iter()
                .filter(|m| m.0 == *topic)
                .map(|m| (coupler::record::parse_field_bytes(&m.2).unwrap().0.step, m.2))
                .collect()
        };
        let (a, b) = (samples(&full), samples(&part));
        assert_eq!(b.keys().copied().collect::<Vec<_>>(), (20..=30).collect::<Vec<_>>(), "{name}: {topic}");
        for (step, bytes) in &b {
            assert!(a[step] == *bytes, "{name}: {topic} differs at step {step} after restart");
        }
    }
}

/// A damaged checkpoint stops the restart with the file and the cause on stderr (not a bare
/// exit status).
#[test]
fn a_damaged_checkpoint_is_reported_with_its_cause() {
    let dir = scratch("bad-ckpt");
    let scene = write(&dir, "scene.toml", &(sem_tracer_scene(20) + "\n[record]\ncheckpoint_every = 10\n"));
    let full = dir.join("full");
    let o = run_coupler(&["run", scene.to_str().unwrap(), "--out", full.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let ckpt = full.join("checkpoints");
    let f = ckpt.join("fluid-00000010.ckpt");
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
    let (s, c) = (scene.to_str().unwrap(), ckpt.to_str().unwrap());
    let part = dir.join("part");
    let o = run_coupler(&["run", s, "--out", part.to_str().unwrap(), "--quiet", "--restart", c, "--from", "10"]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("fluid-00000010.ckpt") && t.contains("truncated"), "{t}");
    // a flipped bit fails the checksum; another role's file is named as such
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 1;
    std::fs::write(&f, &flipped).unwrap();
    let (o, pid) =
        run_coupler_pid(&["run", s, "--out", part.to_str().unwrap(), "--quiet", "--restart", c, "--from", "10"]);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("checksum mismatch"), "{t}");
    assert!(shm_files_of(pid).is_empty(), "a failed set-up leaves {:?}", shm_files_of(pid));
    // the child's cause reaches the coupler's own message (one line, at set-up, not "step 0"),
    // the summary, and the child's lines come whole, prefixed with its role
    let last = t.lines().rfind(|l| l.starts_with("coupler: error:")).unwrap_or_default();
    assert!(last.contains("set-up: the fluid solver") && last.contains("saying:") && last.contains("checksum"), "{t}");
    assert!(t.lines().any(|l| l.starts_with("[fluid] ") && l.contains("checksum mismatch")), "{t}");
    let summary = std::fs::read_to_string(part.join("summary.json")).unwrap();
    assert!(summary.contains("\"failed\"") && summary.contains("checksum mismatch"), "{summary}");
    std::fs::write(&f, std::fs::read(ckpt.join("particle-00000010.ckpt")).unwrap()).unwrap();
    let o = run_coupler(&["run", s, "--out", part.to_str().unwrap(), "--quiet", "--restart", c, "--from", "10"]);
    assert!(!o.status.success() && text(&o).contains("written by the particle solver"), "{}", text(&o));
    // a missing checkpoint is named, and its early exit leaves no shared memory
    let (o, pid) =
        run_coupler_pid(&["run", s, "--out", part.to_str().unwrap(), "--quiet", "--restart", c, "--from", "5"]);
    assert!(!o.status.success() && text(&o).contains("no fluid checkpoint"), "{}", text(&o));
    assert!(shm_files_of(pid).is_empty(), "an early exit leaves {:?}", shm_files_of(pid));
    // a restart past the run's end is refused, not a run of 0 steps
    let o = run_coupler(&["run", s, "--out", part.to_str().unwrap(), "--quiet", "--restart", c, "--from", "20"]);
    assert!(!o.status.success() && text(&o).contains("--from 20"), "{}", text(&o));
}

#[test]
fn restart_from_a_checkpoint_continues_bit_for_bit() {
    restart_matches("restart-tracers", tracer_scene(30, "sequential", 0.02), &["particle/state", "fluid/fields"]);
    restart_matches("restart-sem", sem_tracer_scene(30), &["particle/state", "fluid/fields"]);
    restart_matches("restart-dem", dem_scene(30, "EL3"), &["particle/state", "bed/stats"]);
}

#[test]
fn export_writes_vtk_that_vtk_reads() {
    let dir = scratch("vtk");
    let out = run_ok(&dir, "out", &tracer_scene(3, "sequential", 0.02));
    let vtk = dir.join("vtk");
    let o = run_coupler(&["export", out.join("run.mcap").to_str().unwrap(), "--vtk", vtk.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    // VTK's own readers: grid dimensions, a velocity value against the recording, the
    // particle count and one particle position.
    let script = r#"
import sys, vtk
r = vtk.vtkXMLRectilinearGridReader(); r.SetFileName(sys.argv[1] + "/fluid_fields_00000002.vtr"); r.Update()
g = r.GetOutput()
p = vtk.vtkXMLPolyDataReader(); p.SetFileName(sys.argv[1] + "/particle_state_00000002.vtp"); p.Update()
q = p.GetOutput()
print(*g.GetDimensions(), repr(g.GetPointData().GetArray("u").GetTuple3(700)[0]), q.GetNumberOfPoints(), repr(q.GetPoint(7)[2]))
"#;
    let got = python_with("vtk", script, &[vtk.to_str().unwrap()]);
    let f: Vec<&str> = got.split_whitespace().collect();
    assert_eq!(&f[..3], ["24", "12", "25"]);
    let rec = coupler::record::read_all(&out.join("run.mcap")).unwrap();
    let sample = |topic: &str| {
        let m = rec.iter().find(|m| m.0 == topic && coupler::record::parse_field_bytes(&m.2).unwrap().0.step == 2);
        coupler::record::parse_field_bytes(&m.unwrap().2).unwrap().1
    };
    assert_eq!(f[3].parse::<f64>().unwrap(), sample("fluid/fields")[700]);
    assert_eq!(f[4], "500");
    assert_eq!(f[5].parse::<f64>().unwrap(), sample("particle/state")[2 * 500 + 7]);
}

#[test]
fn dem_replay_swap_and_analysis() {
    let dir = scratch("dem");
    let out = run_ok(&dir, "out", &dem_scene(12, "EL3"));
    let mcap = out.join("run.mcap");
    // The DEM (particle-proc's core in the coupler's particle role) replays bit for bit …
    let o = run_coupler(&["replay", mcap.to_str().unwrap(), "--drive", "particle"]);
    assert!(o.status.success() && text(&o).contains("identical"), "{}", text(&o));
    // … and with lift switched off (EL3e) it diverges at the first coupled step.
    let changed = write(&dir, "el3e.toml", &dem_scene(12, "EL3e"));
    let o =
        run_coupler(&["replay", mcap.to_str().unwrap(), "--drive", "particle", "--scene", changed.to_str().unwrap()]);
    assert!(text(&o).contains("first divergence at step 1: particle/state"), "{}", text(&o));
    // analyze: q* against an independent computation from the recorded bed statistics.
    let an = dir.join("analysis");
    let o = run_coupler(&["analyze", mcap.to_str().unwrap(), "--out", an.to_str().unwrap(), "--from", "0"]);
    assert!(o.status.success(), "{}", text(&o));
    let a: serde_json::Value = serde_json::from_slice(&std::fs::read(an.join("analysis.json")).unwrap()).unwrap();
    let script = r#"
import sys, struct
from mcap.reader import make_reader
grid, qs = None, []
with open(sys.argv[1], "rb") as f:
    for _, ch, m in make_reader(f).iter_messages():
        if ch.topic not in ("fluid/grid", "bed/stats"): continue
        n = (len(m.data) - 32) // 8
        v = struct.unpack_from("<%dd" % n, m.data, 32)
        if ch.topic == "fluid/grid": grid = v
        else: qs.append(v)
nx, ny, nz = int(grid[0]), int(grid[1]), int(grid[2])
off = 5 + nx + ny + nz
wx, wy = grid[off:off + nx], grid[off + nx:off + nx + ny]
lx, ly, m = grid[3], grid[4], nx * ny
means = [sum(q[m + i + nx * j] * wx[i] * wy[j] for i in range(nx) for j in range(ny)) / (lx * ly) for q in qs]
print(repr(sum(means) / len(means)))
"#;
    let mean_q: f64 = python_mcap(script, &[mcap.to_str().unwrap()]).trim().parse().unwrap();
    let q_star = mean_q * 0.0914f64.sqrt() / 0.025;
    let got = a["q_star"].as_f64().unwrap();
    assert!((got - q_star).abs() <= 1e-12 * q_star.abs().max(1e-300), "q* {got} vs {q_star}");
    for f in ["flux.csv", "coarse_graining.csv", "time_averaging.csv", "flux_vs_shields.svg", "coarse_graining.svg"] {
        assert!(an.join(f).is_file(), "{f}");
    }
}

#[test]
fn solver_executables_swap_in_through_the_schema() {
    // The same scene served three ways: the coupler in both roles, particle-proc's own
    // executable in the particle role, fluid-proc's in the fluid role. Same schema, same
    // deterministic solvers: the recorded streams agree bit for bit.
    let dir = scratch("swap");
    let base = dem_scene(6, "EL3");
    let variants = [
        ("coupler", String::new()),
        ("particle-proc", format!("[executables]\nparticle = \"{}\"\n", sibling("particle-proc").display())),
        ("fluid-proc", format!("[executables]\nfluid = \"{}\"\n", sibling("fluid-proc").display())),
    ];
    let mut recorded = Vec::new();
    for (name, exes) in variants {
        let scene = write(&dir, &format!("{name}.toml"), &format!("{exes}{base}"));
        let out = dir.join(name);
        let o = run_coupler(&["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
        assert!(o.status.success(), "{name}: {}", text(&o));
        let msgs = coupler::record::read_all(&out.join("run.mcap")).unwrap();
        let streams: Vec<_> =
            msgs.into_iter().filter(|m| m.0 == "particle/state" || m.0 == "fluid/fields").map(|m| (m.0, m.2)).collect();
        assert_eq!(streams.len(), 2 * 7, "{name}");
        recorded.push((name, streams));
    }
    for (name, s) in &recorded[1..] {
        assert!(*s == recorded[0].1, "{name} differs from the coupler's own roles");
    }
}

#[test]
fn sigkill_of_either_solver_stops_the_run_cleanly() {
    for role in ["particle", "fluid"] {
        let dir = scratch(&format!("kill-{role}"));
        let scene = write(&dir, "scene.toml", &tracer_scene(1_000_000, "sequential", 0.02));
        let out = dir.join("out");
        let child = spawn_run(&scene, &out);
        // Let it step for a while, then kill the solver.
        let t0 = Instant::now();
        let pid = loop {
            if let Some(pid) = solver_pid(child.id(), role) {
                break pid;
            }
            assert!(t0.elapsed() < Duration::from_secs(10), "no {role} solver appeared");
            std::thread::sleep(Duration::from_millis(20));
        };
        std::thread::sleep(Duration::from_millis(700));
        let killed = Instant::now();
        assert!(Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap().success());
        let coupler_pid = child.id();
        let o = child.wait_with_output().unwrap();
        let took = killed.elapsed();
        let t = text(&o);
        assert!(!o.status.success(), "{role}: coupler must fail: {t}");
        assert!(took < Duration::from_secs(5), "{role}: coupler took {took:?} to stop");
        assert!(t.contains(&format!("the {role} solver")) && t.contains("SIGKILL") && t.contains("step "), "{t}");
        assert!(!t.contains("panicked"), "{t}");
        // The other solver is gone too, and the recording is readable up to the last step.
        let other = if role == "fluid" { "particle" } else { "fluid" };
        assert!(solver_pid(coupler_pid, other).is_none());
        let stale = shm_files_of(coupler_pid);
        assert!(stale.is_empty(), "{role}: stale shared memory left: {stale:?}");
        let json: serde_json::Value =
            serde_json::from_str(&python_mcap(STEPS_BY_TOPIC, &[out.join("run.mcap").to_str().unwrap()])).unwrap();
        assert!(json["steps"]["control"].as_array().unwrap().len() > 10, "{role}: recording too short");
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        assert!(summary["error"].as_str().unwrap().contains(role));
    }
    // A rerun on the same machine works: no stale shared memory in the way.
    let dir = scratch("kill-rerun");
    let scene = write(&dir, "scene.toml", &tracer_scene(5, "sequential", 0.02));
    let o = run_coupler(&["run", scene.to_str().unwrap(), "--out", dir.join("out").to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn two_runs_at_once_do_not_interfere() {
    let dir = scratch("concurrent");
    let children: Vec<_> = [0.02, 0.03]
        .iter()
        .enumerate()
        .map(|(i, tau)| {
            let scene = write(&dir, &format!("s{i}.toml"), &tracer_scene(60, "parallel", *tau));
            let out = dir.join(format!("out{i}"));
            Command::new(coupler())
                .args(["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
                .output_async()
        })
        .collect();
    for (i, c) in children.into_iter().enumerate() {
        let o = c.wait_with_output().unwrap();
        assert!(o.status.success(), "run {i}: {}", text(&o));
    }
    // Each recording is its own: replaying run 0's particle solver reproduces it exactly.
    let o = run_coupler(&[
        "replay",
        dir.join("out0/run.mcap").to_str().unwrap(),
        "--drive",
        "particle",
        "--solver",
        tracers().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

trait SpawnOutput {
    fn output_async(&mut self) -> std::process::Child;
}

impl SpawnOutput for Command {
    fn output_async(&mut self) -> std::process::Child {
        self.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
    }
}

#[test]
fn bad_scene_files_give_one_clear_message() {
    let dir = scratch("bad");
    let cases = [
        ("syntax", "[run\nsteps = 1", "TOML parse error"),
        ("unknown", "[run]\nstepz = 1\n[prescribed_flow]", "unknown field `stepz`"),
        ("type", "[run]\nsteps = 'many'\n[prescribed_flow]", "invalid type"),
        ("range", "[run]\ndt = 0.0\n[prescribed_flow]", "invalid `run.dt` = 0: allowed (0, 10]"),
        ("nested", "[prescribed_flow]\nnodes = [1, 4, 4]", "prescribed_flow.nodes[0]"),
        ("dem", "[particles.collision]\ne_n = 0.0", "invalid `particles.collision.e_n` = 0"),
    ];
    for (name, body, expect) in cases {
        let p = write(&dir, &format!("{name}.toml"), body);
        let o = run_coupler(&["run", p.to_str().unwrap(), "--out", dir.join(name).to_str().unwrap()]);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {t}");
        assert!(t.contains(expect), "{name}: expected `{expect}` in: {t}");
        assert!(!t.contains("panicked"), "{name}: {t}");
    }
    let o = run_coupler(&["run", dir.join("missing.toml").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("cannot read scene file"), "{}", text(&o));
}

/// A small two-way SEM + DEM scene (the default scene's box and bed) whose bed is frozen for
/// the first 10 steps.
fn frozen_scene(preset: &str) -> String {
    let base = include_str!("../../scenes/default.toml");
    let cut = base.find("[run]").unwrap();
    let fluid = base.find("[fluid]").unwrap();
    format!(
        "{}[run]\nsteps = 20\ndt = 1e-4\n[record]\nfields_every = 1\nstate_every = 1\nbed_every = 5\n\n{}",
        &base[..cut],
        &base[fluid..]
    )
    .replace("preset = \"EL3\"", &format!("preset = \"{preset}\""))
    .replace("release = 1.0", "release = 1e-3")
}

#[test]
fn a_frozen_bed_is_felt_then_released_and_seeds_its_family() {
    let dir = scratch("frozen");
    let scene = write(&dir, "el3.toml", &frozen_scene("EL3"));
    let full = run_ok(&dir, "full", &frozen_scene("EL3"));
    let samples = |d: &std::path::Path, topic: &str| -> std::collections::BTreeMap<u64, Vec<f64>> {
        coupler::record::read_all(&d.join("run.mcap"))
            .unwrap()
            .into_iter()
            .filter(|m| m.0 == topic)
            .map(|m| coupler::record::parse_field_bytes(&m.2).unwrap())
            .map(|(h, p)| (h.step, p))
            .collect()
    };
    let state = samples(&full, "particle/state");
    let n = state[&0].len() / 9;
    let positions = |s: u64| state[&s][..3 * n].to_vec();
    for s in 1..=10 {
        assert!(positions(s) == positions(0), "a particle moved at step {s}, before the release at step 10");
    }
    assert!(positions(20) != positions(10), "nothing moved after the release");
    // the fluid feels the frozen bed: φ and the drag of the particles held at rest
    let fb = samples(&full, "particle/feedback");
    let m = fb[&5].len() / 4;
    let f_max = fb[&5][m..2 * m].iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(f_max > 0.0 && fb[&5][..m].iter().any(|p| *p > 0.3), "no feedback of the frozen bed: {f_max}");
    // the release step is checkpointed without checkpoint_every
    for role in ["fluid", "particle"] {
        assert!(full.join(format!("checkpoints/{role}-00000010.ckpt")).is_file(), "{role} release checkpoint");
    }
    // two legs (--until, then --restart) give the uninterrupted run bit for bit
    let (s, leg1, leg2) = (scene.to_str().unwrap(), dir.join("leg1"), dir.join("leg2"));
    let o = run_coupler(&["run", s, "--out", leg1.to_str().unwrap(), "--quiet", "--until", "15"]);
    assert!(o.status.success(), "{}", text(&o));
    let ckpt = leg1.join("checkpoints");
    let o = run_coupler(&[
        "run",
        s,
        "--out",
        leg2.to_str().unwrap(),
        "--quiet",
        "--restart",
        ckpt.to_str().unwrap(),
        "--from",
        "15",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(samples(&leg2, "particle/state")[&20] == state[&20], "legs differ from the uninterrupted run");
    // replay crosses the release checkpoint and a leg's end (a checkpoint publishes nothing)
    for run in [&full, &leg1] {
        let o = run_coupler(&["replay", run.join("run.mcap").to_str().unwrap(), "--drive", "particle"]);
        assert!(o.status.success() && text(&o).contains("identical"), "{}: {}", run.display(), text(&o));
    }
    // a member of the family (no lift) starts from the EL3 release
    let el3e = write(&dir, "el3e.toml", &frozen_scene("EL3e"));
    let fam = dir.join("el3e");
    let (c, f) = (full.join("checkpoints"), fam.to_str().unwrap());
    let o = run_coupler(&[
        "run",
        el3e.to_str().unwrap(),
        "--out",
        f,
        "--quiet",
        "--restart",
        c.to_str().unwrap(),
        "--from",
        "10",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let fam_state = samples(&fam, "particle/state");
    assert!(fam_state[&10][..3 * n] == positions(10)[..], "the family member starts from another bed");
    assert!(fam_state[&20] != state[&20], "the model change is felt");
}

/// A SIGKILL of the coupler itself: while it runs, a second run into its `--out` is refused;
/// after the kill the recording is cut (strict readers and replay refuse it, naming the
/// damage), `coupler recover` rewrites every step up to the kill into a file that the
/// standard Python reader reads through its index, replay of that file compares every step
/// and still fails because the run never stopped, and the lock is not left stuck.
#[test]
fn a_killed_coupler_leaves_a_recording_that_recover_makes_whole() {
    let dir = scratch("kill-coupler");
    let scene = write(&dir, "scene.toml", &tracer_scene(1_000_000, "sequential", 0.02));
    let out = dir.join("out");
    let run = ["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
    let child = Command::new(coupler()).args(run).output_async();
    let t0 = Instant::now();
    let solver = loop {
        if let Some(pid) = solver_pid(child.id(), "particle") {
            break pid;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no particle solver appeared");
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(700));
    let o = run_coupler(&run);
    assert!(!o.status.success() && text(&o).contains("in use by a live run"), "{}", text(&o));
    let child_pid = child.id();
    assert!(Command::new("kill").args(["-9", &child_pid.to_string()]).status().unwrap().success());
    let _ = child.wait_with_output();
    let _ = Command::new("kill").args(["-9", &solver.to_string()]).status();
    let mcap = out.join("run.mcap");
    let replay = |file: &std::path::Path| {
        run_coupler(&["replay", file.to_str().unwrap(), "--drive", "particle", "--solver", tracers().to_str().unwrap()])
    };
    let o = replay(&mcap);
    assert!(!o.status.success() && text(&o).contains("is damaged at byte"), "{}", text(&o));
    let o = run_coupler(&["recover", mcap.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let fixed = out.join("run.recovered.mcap");
    let json: serde_json::Value =
        serde_json::from_str(&python_mcap(STEPS_BY_TOPIC, &[fixed.to_str().unwrap()])).unwrap();
    let steps =
        |t: &str| -> Vec<u64> { json["steps"][t].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect() };
    let state = steps("particle/state");
    assert!(state.len() > 10, "too few steps kept: {}", text(&o));
    assert_eq!(state, (0..state.len() as u64).collect::<Vec<_>>(), "every step up to the kill, none missing");
    // every complete step kept (both roles' advances) has its state; the particle half of
    // the step the kill cut may be kept too
    let last = *state.last().unwrap();
    let kept = text(&o);
    let to: u64 =
        kept.split(" to step ").nth(1).and_then(|r| r.split(' ').next()).and_then(|n| n.parse().ok()).unwrap();
    assert!(last == to || last == to + 1, "state to {last}: {kept}");
    let o = replay(&fixed);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("without the run's stop") && t.contains("identical up to there"), "{t}");
    // the killed run's lock is gone with it
    // and the next run removes the files the killed one left in /dev/shm
    let short = write(&dir, "short.toml", &tracer_scene(5, "sequential", 0.02));
    let o = run_coupler(&["run", short.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let stale = shm_files_of(child_pid);
    assert!(stale.is_empty(), "stale shared memory of the killed run left: {stale:?}");
}

/// Every JSON message of a recording checked against its channel's JSON Schema with the
/// Python `jsonschema` package; per topic, the diagnostics the schema names (with their
/// descriptions) and the last advance's values.
const JSON_SCHEMAS: &str = r#"
import sys, json
from mcap.reader import make_reader
from jsonschema import Draft202012Validator
out = {"checked": 0, "invalid": [], "schemas": {}, "last": {}}
with open(sys.argv[1], "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages():
        if channel.message_encoding != "json":
            continue
        s = json.loads(schema.data)
        m = json.loads(message.data)
        errors = [e.message for e in Draft202012Validator(s).iter_errors(m)]
        if errors:
            out["invalid"].append([channel.topic, errors[0]])
        out["checked"] += 1
        props = s["properties"].get("diagnostics", {}).get("properties", {})
        out["schemas"][channel.topic] = {"title": s["title"], "diagnostics": {k: v["description"] for k, v in props.items()}}
        if m.get("kind") == "done" and any(v != 0 for v in m.get("diagnostics", {}).values()):
            out["last"][channel.topic] = m["diagnostics"]
print(json.dumps(out))
"#;

#[test]
fn json_channels_carry_named_diagnostics_and_their_schemas() {
    let dir = scratch("diagnostics");
    let out = run_ok(&dir, "out", &sem_tracer_scene(6));
    let mcap = out.join("run.mcap");
    let json: serde_json::Value =
        serde_json::from_str(&python_with("jsonschema", JSON_SCHEMAS, &[mcap.to_str().unwrap()])).unwrap();
    // ready, init, 6 advances, stopped per role; control: init, 12 advances, stop
    assert_eq!(json["checked"], 2 * 9 + 14, "{json}");
    assert_eq!(json["invalid"], serde_json::json!([]), "messages outside their schema");
    assert_eq!(json["schemas"]["control"]["title"], "bedload.Control");
    let fluid = &json["schemas"]["status/fluid"];
    assert_eq!(fluid["title"], "bedload.Status.fluid");
    let names: Vec<&str> = fluid["diagnostics"].as_object().unwrap().keys().map(|k| k.as_str()).collect();
    for name in ["cfl", "div_residual", "kinetic_energy", "bulk_velocity", "wall_shear", "g_x"] {
        assert!(names.contains(&name), "status/fluid's schema lacks {name}: {names:?}");
    }
    assert_eq!(fluid["diagnostics"]["bulk_velocity"], "volume mean of u_x [U_tau]");
    // the external tracer solver described its own two slots over the wire
    let tracers = json["schemas"]["status/particle"]["diagnostics"].as_object().unwrap();
    assert_eq!(tracers.keys().collect::<Vec<_>>(), ["mean_u", "mean_z"]);
    // the values by name: a channel at Re_tau = 180 has a bulk velocity near 15.7 U_tau
    let u = json["last"]["status/fluid"]["bulk_velocity"].as_f64().unwrap();
    assert!((10.0..20.0).contains(&u), "bulk velocity {u}");
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["last_status"]["fluid"], json["last"]["status/fluid"]);
    assert!(summary["last_status"]["particle"]["mean_z"].as_f64().is_some(), "{summary}");
}

/// The repository's Python reader (`python/bedload`) on a DEM run: numpy arrays per stream
/// and step, checked against the scene, the grid and `analyze`; its example script draws the
/// q* history.
#[test]
fn python_reader_returns_each_stream_as_numpy_arrays() {
    let dir = scratch("python-reader");
    let out = run_ok(&dir, "out", &dem_scene(12, "EL3"));
    let an = dir.join("analysis");
    let o =
        run_coupler(&["analyze", out.join("run.mcap").to_str().unwrap(), "--out", an.to_str().unwrap(), "--from", "0"]);
    assert!(o.status.success(), "{}", text(&o));
    let analysis: serde_json::Value =
        serde_json::from_slice(&std::fs::read(an.join("analysis.json")).unwrap()).unwrap();
    let python = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../python");
    let script = r#"
import sys, json
sys.path.insert(0, sys.argv[2])
import numpy as np, bedload
r = bedload.Run(sys.argv[1])
g = r.grid()
nz, ny, nx = g["shape"]
f = r.fields()
p = r.particles()
b = r.bed()
series = r.bed_series()
d = r.diagnostics("particle")
print(json.dumps({
    "shape": [nz, ny, nx], "grid_len": [len(g["x"]), len(g["y"]), len(g["z"])],
    "weights": [float(g["wx"].sum()), float(g["wy"].sum()), float(g["lx"]), float(g["ly"])],
    "fields": {k: list(v.shape) for k, v in f.items() if hasattr(v, "shape")}, "fields_step": f["step"],
    "particles": len(p["x"]), "z_in_box": bool(((p["z"] > 0) & (p["z"] < g["z"][-1])).all()),
    "bed_shape": list(b["z_b"].shape), "bed_samples": len(series["step"]),
    "mean_q_x": float(series["q_x"].mean()),
    "diagnostics": sorted(k for k in d if k != "step"), "advances": len(d["step"]),
    "last": {k: float(v[-1]) for k, v in d.items() if k != "step"},
    "units": r.units("particle"), "scene_shields": r.scene["particles"]["physics"]["shields"],
}))
"#;
    let json: serde_json::Value =
        serde_json::from_str(&python_mcap(script, &[out.to_str().unwrap(), python.to_str().unwrap()])).unwrap();
    let shape: Vec<u64> = json["shape"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!(json["grid_len"], serde_json::json!([shape[2], shape[1], shape[0]]));
    // periodic x-y weights integrate to the box
    let w = |i: usize| json["weights"][i].as_f64().unwrap();
    assert!((w(0) - w(2)).abs() < 1e-12 && (w(1) - w(3)).abs() < 1e-12, "{}", json["weights"]);
    // the fields the EL3 models need, one (nz, ny, nx) array per component, at the last step
    for name in ["u", "grad_p", "omega", "du_dt"] {
        assert_eq!(json["fields"][name], serde_json::json!([3, shape[0], shape[1], shape[2]]), "{name}");
    }
    assert_eq!(json["fields_step"], 12);
    assert!(json["particles"].as_u64().unwrap() > 100 && json["z_in_box"] == true, "{json}");
    assert_eq!(json["bed_shape"], serde_json::json!([shape[1], shape[2]]));
    // the reader's plane-mean flux gives analyze's q* (same samples, same weights)
    let q_star = json["mean_q_x"].as_f64().unwrap() * json["scene_shields"].as_f64().unwrap().sqrt() / 0.025;
    let want = analysis["q_star"].as_f64().unwrap();
    assert!((q_star - want).abs() <= 1e-12 * want.abs().max(1e-300), "q* {q_star} vs analyze {want}");
    // the particle diagnostics by name, one value per advance, with their units
    assert_eq!(json["advances"], 12);
    assert!(json["diagnostics"].as_array().unwrap().iter().any(|n| n == "max_overlap"), "{json}");
    assert!(json["units"]["time"].as_str().unwrap().ends_with("[H/U_tau]"), "{}", json["units"]);
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["last_status"]["particle"]["time"].as_f64(), json["last"]["time"].as_f64());
    // the example script reproduces analyze's q* history as a PNG
    let png = dir.join("q.png");
    let example = python.join("examples/q_star_history.py");
    python_with("matplotlib", "", &[]);
    let o =
        Command::new("python3").arg(&example).args([out.to_str().unwrap(), png.to_str().unwrap()]).output().unwrap();
    let said = text(&o);
    assert!(png.is_file() && said.contains("mean q* ="), "{said}");
}

/// SIGTERM to a running coupler: a clean stop that names the signal, a summary that says
/// so, and a recording that reads whole.
#[test]
fn sigterm_stops_a_run_cleanly_and_says_so() {
    let dir = scratch("sigterm");
    let scene = write(&dir, "long.toml", &tracer_scene(2_000_000, "sequential", 0.02));
    let out = dir.join("out");
    let child = spawn_run(&scene, &out);
    let t0 = Instant::now();
    while !out.join("run.mcap").is_file() || t0.elapsed() < Duration::from_secs(1) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let killed = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(killed.success());
    let o = child.wait_with_output().unwrap();
    let said = text(&o);
    assert!(!o.status.success(), "{said}");
    assert!(said.contains("stopped by a termination signal (SIGINT or SIGTERM)"), "{said}");
    assert!(!said.contains("InterruptSignal"), "{said}");
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["state"], "failed");
    assert!(summary["error"].as_str().unwrap().contains("termination signal"), "{summary}");
    let json: serde_json::Value =
        serde_json::from_str(&python_mcap(STEPS_BY_TOPIC, &[out.join("run.mcap").to_str().unwrap()])).unwrap();
    assert!(json["steps"]["control"].as_array().unwrap().len() > 10, "{json}");
}
