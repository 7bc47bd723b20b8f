//! Coupling benchmarks (not timed tests): handshake round trip, coupling and recording
//! overhead, on real processes. Run: `cargo bench -p bedload-tests --bench coupling`.
//! Prints markdown rows for BENCHMARKS.md.

use std::path::{Path, PathBuf};
use std::process::Command;

fn coupler() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_coupler-e2e"))
}

fn tracers() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_stokes-tracers"))
}

/// Runs a scene, returns its summary.json.
fn run(dir: &Path, name: &str, scene: &str) -> serde_json::Value {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, scene).unwrap();
    let out = dir.join(name);
    let o = Command::new(coupler())
        .args(["run", path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap()
}

fn scene(steps: u64, scheme: &str, nodes: [usize; 3], particles: Option<usize>, fields_every: u64) -> String {
    let mut s = format!(
        "[domain]\nlx = 1.0\nly = 1.0\nlz = 1.0\n[run]\nsteps = {steps}\ndt = 1e-4\nscheme = \"{scheme}\"\n[record]\nfields_every = {fields_every}\nstate_every = {fields_every}\n\
         [prescribed_flow]\nprofile = \"log_law\"\nnodes = {nodes:?}\n"
    );
    if let Some(n) = particles {
        s += &format!(
            "[executables]\nparticle = \"{}\"\n[external_particles]\nneeds = [\"u\"]\n[external_particles.settings]\nn = {n}\n",
            tracers().display()
        );
    }
    s
}

fn ms(v: &serde_json::Value, k: &str) -> f64 {
    1e3 * v["per_step"][k].as_f64().unwrap()
}

fn main() {
    let dir = std::env::temp_dir().join(format!("bedload-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    println!("| case | steps | ms/step | fluid | particle | coupling | recording |");
    println!("|---|---|---|---|---|---|---|");
    let row = |name: &str, s: &serde_json::Value| {
        println!(
            "| {name} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            s["steps"],
            ms(s, "wall"),
            ms(s, "fluid"),
            ms(s, "particle"),
            ms(s, "coupling"),
            ms(s, "recording")
        )
    };
    // Round trip coupler → solver → coupler with (almost) no work: the handshake cost.
    let s = run(&dir, "rt1", &scene(4000, "sequential", [2, 2, 2], None, 1));
    row("round trip, fluid only (2³ nodes)", &s);
    let s = run(&dir, "rt2", &scene(4000, "sequential", [2, 2, 2], Some(1), 1));
    row("round trip, fluid + particle, sequential", &s);
    let s = run(&dir, "rt2p", &scene(4000, "parallel", [2, 2, 2], Some(1), 1));
    row("round trip, fluid + particle, parallel", &s);
    // A large scene: 1.05 M nodes × u (3 comps) = 25 MB per fields sample, 1e5 particles.
    let big = [128, 64, 129];
    let rec = run(&dir, "big-rec", &scene(20, "sequential", big, Some(100_000), 1));
    row("1.06 M nodes, 1e5 particles, all recorded", &rec);
    let norec = run(&dir, "big-norec", &scene(20, "sequential", big, Some(100_000), 1_000_000));
    row("1.06 M nodes, 1e5 particles, fields not recorded", &norec);
    let mb = rec["record"]["bytes"].as_f64().unwrap() / 1e6 / rec["steps"].as_f64().unwrap();
    println!(
        "\nrecording: {mb:.1} MB/step; wall with/without = {:.3}/{:.3} ms per step ({:+.1} %)",
        ms(&rec, "wall"),
        ms(&norec, "wall"),
        100.0 * (ms(&rec, "wall") / ms(&norec, "wall") - 1.0)
    );

    // Real solvers on both sides (SEM fluid, DEM bed, one-way so that both schemes are the
    // same computation): the parallel scheme's speed-up and the thread split on 2 cores.
    println!("\n| SEM + DEM (one-way), scheme | threads fluid/particle | ms/step | fluid | particle | coupling |");
    println!("|---|---|---|---|---|---|");
    let mut seq1 = 0.0;
    for (scheme, tf, tp) in [("sequential", 1, 1), ("sequential", 2, 2), ("parallel", 1, 1), ("parallel", 2, 2)] {
        let s = run(&dir, &format!("sem-dem-{scheme}-{tf}"), &sem_dem(scheme, tf, tp));
        if scheme == "sequential" && tf == 1 {
            seq1 = ms(&s, "wall");
        }
        println!(
            "| {scheme} | {tf}/{tp} | {:.3} | {:.3} | {:.3} | {:.3} | (speed-up vs sequential 1/1: {:.2}×)",
            ms(&s, "wall"),
            ms(&s, "fluid"),
            ms(&s, "particle"),
            ms(&s, "coupling"),
            seq1 / ms(&s, "wall")
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A one-way SEM + DEM scene (a 0.5 × 0.25 box, 5 200 grid points, ~900 particles).
fn sem_dem(scheme: &str, threads_fluid: usize, threads_particle: usize) -> String {
    format!(
        "[domain]\nlx = 0.5\nly = 0.25\nlz = 1.1\n[run]\nsteps = 60\ndt = 1e-4\nscheme = \"{scheme}\"\n\
         [fluid]\nex = 4\ney = 2\nez = 5\norder = 5\nz_stretch = 1.3\nthreads = {threads_fluid}\n\
         [fluid.initial]\nkind = \"perturbed\"\nbase = \"reichardt\"\namplitude = 0.1\nseed = 1\n\
         [particles]\nthreads = {threads_particle}\n[particles.model]\npreset = \"EL3\"\ncoupling = \"one_way\"\n\
         [particles.bed]\ndepth = 0.1\n"
    )
}
