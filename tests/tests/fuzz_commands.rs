//! Fuzzing through the command line (issue 17): small scenes mutated one or two keys at a
//! time, structure-aware (every leaf of the scene, hostile values), into `explain`, and where
//! `explain` accepts them into `run`, `--restart` from the run's checkpoint, `replay` of the
//! particle role, `export` and `analyze`. The property: every command ends by itself (a wall
//! limit per command), with status 0 or 1 and, for 1, a `coupler: error:` line; never a
//! panic, a signal, a hang or a success that did not run (a run's summary says `complete`).
//! Bounded: `cases` below, outside the fast tier — `cargo test --profile test-opt -p
//! bedload-tests --test fuzz_commands -- --ignored` (CI runs it); more with
//! `BEDLOAD_FUZZ_CASES=N`. The seed is fixed so that CI is reproducible; a failure prints the
//! scene.

mod common;

use bedload_tests::scene_mutation::{leaves, parent, value};
use common::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Hostile values for any leaf.
const VALUES: [&str; 14] =
    ["-1", "0", "1", "2", "0.5", "1e-9", "1e300", "nan", "inf", "100000", "\"x\"", "true", "[]", "-0.0"];

/// Plausible changes: a numeric leaf scaled by one of these (integers rounded).
const FACTORS: [f64; 8] = [0.5, 2.0, 0.1, 10.0, 0.9, 1.1, 3.0, 0.3];

/// Two bases covering both solvers and both coupling directions at a size that runs in a
/// second or two: the SEM fluid with tracers, and the DEM bed under a prescribed flow.
fn bases() -> [String; 2] {
    let ck = "\n[record]\ncheckpoint_every = 2\n";
    [sem_tracer_scene(4) + ck, dem_scene(4, "EL3") + ck]
}

/// `base` with the leaves `keys[k % n]` set to `VALUES[v]`, or for `v` past them, scaled by
/// `FACTORS[v − VALUES.len()]` where the leaf is a number.
fn mutate(base: &str, ms: &[(usize, usize)]) -> String {
    let mut t: toml::Table = base.parse().expect("the bases parse");
    for &(k, v) in ms {
        let keys = leaves(&t);
        let (table, leaf) = parent(&mut t, &keys[k % keys.len()]);
        let new = match (v.checked_sub(VALUES.len()).map(|f| FACTORS[f]), &table[&leaf]) {
            (None, _) => value(VALUES[v]),
            (Some(f), toml::Value::Float(x)) => toml::Value::Float(x * f),
            (Some(f), toml::Value::Integer(i)) => toml::Value::Integer((*i as f64 * f).round() as i64),
            (Some(_), _) => value(VALUES[v % VALUES.len()]),
        };
        table.insert(leaf, new);
    }
    toml::to_string(&t).expect("serialises")
}

/// Runs the coupler with `args` for at most `limit`: Ok(true) on status 0, Ok(false) on status
/// 1 with an error line, Err naming what broke the property.
fn command(args: &[&str], limit: Duration) -> Result<bool, String> {
    let mut child = Command::new(coupler())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    while child.try_wait().map_err(|e| e.to_string())?.is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("`coupler {}` still running after {limit:?}", args.join(" ")));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = child.wait_with_output().map_err(|e| e.to_string())?;
    let t = text(&o);
    let what = format!("`coupler {}`", args.join(" "));
    if t.contains("panicked") {
        return Err(format!("{what} panicked: {t}"));
    }
    match o.status.code() {
        Some(0) => Ok(true),
        Some(1) if t.contains("coupler: error:") => Ok(false),
        Some(1) => Err(format!("{what} failed without an error line: {t}")),
        other => Err(format!("{what} ended with {other:?} (a signal or an unexpected status): {t}")),
    }
}

/// The chain of commands on one mutated scene; returns how far it went: 0 refused by
/// `explain`, 1 refused at run time, 2 ran (and then went through the other commands).
fn chain(dir: &Path, scene: &str) -> Result<usize, String> {
    let limit = Duration::from_secs(30);
    let s = write(dir, "scene.toml", scene);
    let s = s.to_str().unwrap();
    if !command(&["explain", s], limit)? {
        return Ok(0);
    }
    let (run, again) = (dir.join("run"), dir.join("again"));
    let (r, a) = (run.to_str().unwrap(), again.to_str().unwrap());
    if !command(&["run", s, "--out", r, "--quiet", "--until", "3"], limit)? {
        return Ok(1);
    }
    let summary = std::fs::read_to_string(run.join("summary.json")).map_err(|e| e.to_string())?;
    if !summary.contains("\"complete\"") {
        return Err(format!("a run that exited 0 without a complete summary: {summary}"));
    }
    let ck = run.join("checkpoints");
    if ck.join("fluid-00000002.ckpt").is_file() {
        let c = ck.to_str().unwrap();
        command(&["run", s, "--out", a, "--quiet", "--restart", c, "--from", "2", "--until", "3"], limit)?;
    }
    let mcap = run.join("run.mcap");
    let m = mcap.to_str().unwrap();
    command(&["replay", m, "--drive", "particle"], limit)?;
    command(&["export", m, "--vtk", dir.join("vtk").to_str().unwrap()], limit)?;
    command(&["analyze", m, "--out", dir.join("an").to_str().unwrap(), "--from", "0"], limit)?;
    Ok(2)
}

#[test]
#[ignore]
fn mutated_scenes_through_every_command_end_cleanly() {
    let cases = std::env::var("BEDLOAD_FUZZ_CASES").ok().and_then(|n| n.parse().ok()).unwrap_or(16);
    // a failing case may be a hang (the wall limit each time): shrink it a few steps only
    let config = Config { cases, failure_persistence: None, max_shrink_iters: 4, ..Config::default() };
    let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[17; 32]);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let strategy = (0..2usize, prop::collection::vec((any::<usize>(), 0..VALUES.len() + FACTORS.len()), 1..3));
    let root = scratch("fuzz-commands");
    let bases = bases();
    let n = std::sync::atomic::AtomicUsize::new(0);
    let reached = std::sync::Mutex::new([0usize; 3]);
    let result = runner.run(&strategy, |(base, ms)| {
        let dir = root.join(format!("case{}", n.fetch_add(1, std::sync::atomic::Ordering::Relaxed)));
        std::fs::create_dir_all(&dir).unwrap();
        let scene = mutate(&bases[base], &ms);
        let stage = chain(&dir, &scene).map_err(|e| TestCaseError::fail(format!("{e}\nscene:\n{scene}")))?;
        reached.lock().unwrap()[stage] += 1;
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    let [refused, stopped, ran] = *reached.lock().unwrap();
    eprintln!("{cases} scenes: {refused} refused by explain, {stopped} stopped at run time, {ran} ran through");
    // the property is worth something only if scenes reach the run
    assert!(ran + stopped >= cases as usize / 4, "too few scenes reached `run`");
}
