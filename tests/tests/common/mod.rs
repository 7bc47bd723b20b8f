//! Shared helpers of the end-to-end tests: the binaries under test, scratch directories,
//! scene files, and the independent Python MCAP reader.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

pub fn coupler() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_coupler-e2e"))
}

pub fn tracers() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_stokes-tracers"))
}

/// A binary of another workspace package, built next to ours by `cargo test --workspace`
/// (the README's test command: those packages have integration tests, so Cargo builds
/// their binaries into the same directory).
pub fn sibling(name: &str) -> PathBuf {
    let p = coupler().with_file_name(name);
    assert!(
        p.is_file(),
        "{} not built: run the workspace tests (cargo test --workspace --profile test-opt)",
        p.display()
    );
    p
}

/// A fresh scratch directory per test, removed when the test passes (kept, for a look, when
/// it fails: the guard drops while the thread panics). Recordings of the kill tests run to
/// hundreds of MB each; left behind they fill a CI machine's disk.
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

pub fn scratch(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("bedload-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// A one-way scene: prescribed log-law flow, the external Stokes-tracer particle solver.
pub fn tracer_scene(steps: u64, scheme: &str, tau: f64) -> String {
    format!(
        r#"
[domain]
lx = 1.0
ly = 1.0
lz = 1.0

[run]
steps = {steps}
dt = 1e-3
scheme = "{scheme}"
timeout = 20.0

[executables]
particle = "{exe}"

[prescribed_flow]
profile = "log_law"
nodes = [24, 12, 25]

[external_particles]
needs = ["u"]
[external_particles.settings]
n = 500
tau = {tau}
"#,
        exe = tracers().display()
    )
}

/// A one-way scene with the SEM fluid (a small perturbed channel) and the Stokes tracers.
pub fn sem_tracer_scene(steps: u64) -> String {
    format!(
        r#"
[domain]
lx = 1.0
ly = 0.5
lz = 1.0

[run]
steps = {steps}
dt = 3e-4
timeout = 30.0

[executables]
particle = "{exe}"

[fluid]
ex = 4
ey = 2
ez = 4
order = 5
[fluid.initial]
kind = "perturbed"
base = "reichardt"
amplitude = 0.1
seed = 3

[external_particles]
needs = ["u"]
[external_particles.settings]
n = 300
"#,
        exe = tracers().display()
    )
}

/// A one-way DEM scene (a thin bed of ~200 particles) over a prescribed log-law flow: the
/// one `coupler verify` uses.
pub fn dem_scene(steps: u64, preset: &str) -> String {
    coupler::verify::dem_scene("sequential", preset).replace("steps = 10\n", &format!("steps = {steps}\n"))
}

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Writes `body` as `DIR/NAME.toml`, runs it into `DIR/NAME` and asserts success; returns
/// the output directory.
pub fn run_ok(dir: &Path, name: &str, body: &str) -> PathBuf {
    let scene = write(dir, &format!("{name}.toml"), body);
    let out = dir.join(name);
    let o = run_coupler(&["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{name}: {}", text(&o));
    out
}

pub fn run_coupler(args: &[&str]) -> Output {
    Command::new(coupler()).args(args).output().expect("coupler starts")
}

/// Runs the coupler and returns its output and pid (for [`shm_files_of`]).
pub fn run_coupler_pid(args: &[&str]) -> (Output, u32) {
    let child = Command::new(coupler()).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn();
    let child = child.expect("coupler starts");
    let pid = child.id();
    (child.wait_with_output().expect("coupler ends"), pid)
}

/// The files in `/dev/shm` of the runs of the coupler with pid `pid` (its run prefixes are
/// `bl<pid>x<hex>_`).
pub fn shm_files_of(pid: u32) -> Vec<String> {
    let lead = format!("bl{pid}x");
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| Some(e.ok()?.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with(&lead))
        .collect()
}

pub fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// Runs a Python script with the `mcap` package (installing it if missing) and returns its
/// stdout; the reader is independent of this project's code.
pub fn python_mcap(script: &str, args: &[&str]) -> String {
    python_with("mcap", script, args)
}

/// Runs a Python script that imports `package` (installed with pip if missing).
pub fn python_with(package: &str, script: &str, args: &[&str]) -> String {
    let has = Command::new("python3").args(["-c", &format!("import {package}")]).status().is_ok_and(|s| s.success());
    if !has {
        let ok = Command::new("python3")
            .args(["-m", "pip", "install", "--quiet", package])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "the Python `{package}` package is needed (pip install {package})");
    }
    let o = Command::new("python3").arg("-c").arg(script).args(args).output().expect("python3 runs");
    assert!(o.status.success(), "python reader failed: {}", text(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Per topic: the sorted list of `step` values (field streams: from the 32-byte header;
/// JSON streams: the `step` key), read with the Python `mcap` package.
pub const STEPS_BY_TOPIC: &str = r#"
import sys, json, struct
from mcap.reader import make_reader
steps = {}
with open(sys.argv[1], "rb") as f:
    r = make_reader(f)
    for schema, channel, message in r.iter_messages():
        if channel.message_encoding == "json":
            s = json.loads(message.data)["step"]
        else:
            s = struct.unpack_from("<Q", message.data, 0)[0]
        steps.setdefault(channel.topic, []).append(s)
    meta = {m.name: sorted(m.metadata.keys()) for m in r.iter_metadata()}
print(json.dumps({"steps": steps, "meta": meta}))
"#;

/// As [`STEPS_BY_TOPIC`], with the Python `mcap` package's stream reader, which reads records
/// in order and needs no footer: on a file cut while a chunk was open it reads every closed
/// chunk, then stops at the open one (reported as `"stopped"`).
pub const STREAM_STEPS_BY_TOPIC: &str = r#"
import sys, json, struct
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message
steps, topics, stopped = {}, {}, None
try:
    for rec in StreamReader(open(sys.argv[1], "rb")).records:
        if isinstance(rec, Channel):
            topics[rec.id] = (rec.topic, rec.message_encoding)
        elif isinstance(rec, Message):
            topic, enc = topics[rec.channel_id]
            s = json.loads(rec.data)["step"] if enc == "json" else struct.unpack_from("<Q", rec.data, 0)[0]
            steps.setdefault(topic, []).append(s)
except Exception as e:
    stopped = f"{type(e).__name__}: {e}"
print(json.dumps({"steps": steps, "stopped": stopped}))
"#;

/// The child of `parent` serving `role`, found through /proc.
pub fn solver_pid(parent: u32, role: &str) -> Option<u32> {
    let children = std::fs::read_to_string(format!("/proc/{parent}/task/{parent}/children")).ok()?;
    children.split_whitespace().filter_map(|p| p.parse().ok()).find(|pid: &u32| {
        std::fs::read(format!("/proc/{pid}/cmdline"))
            .map(|c| String::from_utf8_lossy(&c).replace('\0', " ").contains(&format!("--role {role}")))
            .unwrap_or(false)
    })
}

/// `coupler run SCENE --out OUT --quiet` started in the background, its output piped.
pub fn spawn_run(scene: &Path, out: &Path) -> std::process::Child {
    Command::new(coupler())
        .args(["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("coupler starts")
}
