//! The hostile-user campaign of issue 17 as a bounded test (outside the fast tier: run with
//! `cargo test --profile test-opt -p bedload-tests --test campaign -- --ignored`; about two
//! minutes here). Kills of the coupler and of each solver at spread-out times, and damaged
//! recordings into every command that reads one. Figures: docs/validation.md, "Recordings
//! that survive".

mod common;

use common::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn kill(pid: u32) {
    let _ = Command::new("kill").args(["-9", &pid.to_string()]).stderr(Stdio::null()).status();
}

/// 12 kills each of the coupler, the particle and the fluid solver, 0.3–1.4 s into a run:
/// every kill ends the run (a solver's with a message naming it), and every recording is
/// read whole (by `recover` after a coupler kill) by the Python reader, every step up to
/// the last one kept, none missing.
#[test]
#[ignore]
fn kills_at_any_time_leave_a_readable_recording() {
    let dir = scratch("campaign-kills");
    let scene = write(&dir, "scene.toml", &tracer_scene(1_000_000, "sequential", 0.02));
    let mut report = Vec::new();
    for (k, target) in ["coupler", "particle", "fluid"].iter().cycle().take(36).enumerate() {
        let out = dir.join(format!("out{k}"));
        let child = spawn_run(&scene, &out);
        let t0 = Instant::now();
        let solvers = loop {
            if let (Some(f), Some(p)) = (solver_pid(child.id(), "fluid"), solver_pid(child.id(), "particle")) {
                break [f, p];
            }
            assert!(t0.elapsed() < Duration::from_secs(10), "kill {k}: no solvers appeared");
            std::thread::sleep(Duration::from_millis(10));
        };
        std::thread::sleep(Duration::from_millis(300 + 100 * (k as u64 % 12)));
        let victim = match *target {
            "coupler" => child.id(),
            "fluid" => solvers[0],
            _ => solvers[1],
        };
        let killed = Instant::now();
        kill(victim);
        let o = child.wait_with_output().unwrap();
        let took = killed.elapsed();
        solvers.iter().for_each(|&p| kill(p));
        let t = text(&o);
        assert!(!o.status.success(), "kill {k} ({target}): the run must fail");
        assert!(!t.contains("panicked"), "kill {k} ({target}): {t}");
        let mcap = out.join("run.mcap");
        let read = if *target == "coupler" {
            // a standard reader, without recovery, reads every step up to the kill (the open
            // chunk holds at most the last step's messages)
            let raw: serde_json::Value =
                serde_json::from_str(&python_mcap(STREAM_STEPS_BY_TOPIC, &[mcap.to_str().unwrap()])).unwrap();
            let raw_state = raw["steps"]["particle/state"].as_array().map_or(0, |s| s.len());
            let r = run_coupler(&["recover", mcap.to_str().unwrap()]);
            assert!(r.status.success(), "kill {k}: recover: {}", text(&r));
            let kept = out.join("run.recovered.mcap");
            let fixed: serde_json::Value =
                serde_json::from_str(&python_mcap(STEPS_BY_TOPIC, &[kept.to_str().unwrap()])).unwrap();
            let fixed_state = fixed["steps"]["particle/state"].as_array().unwrap().len();
            assert!(
                raw_state + 1 >= fixed_state,
                "kill {k}: the raw file read {raw_state} steps, recovered {fixed_state}"
            );
            kept
        } else {
            assert!(t.contains(&format!("the {target} solver")) && t.contains("SIGKILL"), "kill {k}: {t}");
            mcap
        };
        let json: serde_json::Value =
            serde_json::from_str(&python_mcap(STEPS_BY_TOPIC, &[read.to_str().unwrap()])).unwrap();
        let state: Vec<u64> =
            json["steps"]["particle/state"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
        assert_eq!(state, (0..state.len() as u64).collect::<Vec<_>>(), "kill {k} ({target}): steps missing");
        report.push(format!(
            "{target} {:.2}s {} steps {:.3}s",
            t0.elapsed().as_secs_f64(),
            state.len(),
            took.as_secs_f64()
        ));
        // each run's recording is 100-700 MB: 36 of them kept would take 20 GB
        let _ = std::fs::remove_dir_all(&out);
    }
    eprintln!("{}", report.join("\n"));
}

/// 26 damaged copies of a DEM recording (cuts at 1–99 %, flipped bits, an unfinished chunk,
/// an empty and a foreign file) into `export`, `analyze`, `replay` and `recover`: 104 calls,
/// each an error naming the byte offset (or, for `recover`, a file kept), never a panic or a
/// success on a damaged file.
#[test]
#[ignore]
fn damaged_recordings_into_every_command() {
    let dir = scratch("campaign-damage");
    let out = run_ok(&dir, "out", &dem_scene(12, "EL3"));
    let good = std::fs::read(out.join("run.mcap")).unwrap();
    let mut cases: Vec<(String, Vec<u8>)> = Vec::new();
    for pct in [1, 5, 10, 20, 33, 50, 66, 80, 90, 95, 99] {
        cases.push((format!("cut at {pct} %"), good[..good.len() * pct / 100].to_vec()));
    }
    for k in 1..=12 {
        let mut b = good.clone();
        let i = b.len() * k / 13;
        b[i] ^= 0x20;
        cases.push((format!("bit flipped at byte {i}"), b));
    }
    cases.push(("empty".into(), Vec::new()));
    cases.push(("not MCAP".into(), b"PK\x03\x04 a zip file, not a recording".to_vec()));
    cases.push(("magic only".into(), good[..8].to_vec()));
    let mut calls = 0;
    for (k, (what, bytes)) in cases.iter().enumerate() {
        let f = dir.join(format!("bad{k}.mcap"));
        std::fs::write(&f, bytes).unwrap();
        let p = f.to_str().unwrap();
        for cmd in [
            vec!["export", p, "--vtk", dir.join(format!("vtk{k}")).to_str().unwrap()],
            vec!["analyze", p, "--out", dir.join(format!("an{k}")).to_str().unwrap(), "--from", "0"],
            vec!["replay", p, "--drive", "particle"],
        ] {
            let o = run_coupler(&cmd);
            let t = text(&o);
            calls += 1;
            assert!(!o.status.success(), "{what}: {} succeeded on a damaged file: {t}", cmd[0]);
            assert!(!t.contains("panicked"), "{what}: {}: {t}", cmd[0]);
            assert!(t.contains("damaged at byte") || t.contains("is empty"), "{what}: {}: {t}", cmd[0]);
        }
        let o = run_coupler(&["recover", p, dir.join(format!("fixed{k}.mcap")).to_str().unwrap()]);
        calls += 1;
        let t = text(&o);
        assert!(!t.contains("panicked"), "{what}: recover: {t}");
        if o.status.success() {
            assert!(t.contains("damaged at byte") && t.contains("kept"), "{what}: recover: {t}");
        } else {
            assert!(t.contains("damaged at byte"), "{what}: recover: {t}");
        }
    }
    assert!(calls >= 100, "{calls} calls");
}
