//! `coupler run`: the coupler side of the handshake (docs/design.md, "The handshake"): lock-step,
//! keyed by step number, sequential or parallel, every wait event-based with a timeout,
//! every stream recorded.

use crate::plane::{CleanUp, Plane, RunError, bit, control_json, serve_args, status_json};
use crate::record::{Entry, RecordStats, Recorder, field_bytes};
use crate::scene::{CouplingScheme, Scene};
use schemas::diagnostics::Described;
use schemas::solver::Role;
use schemas::wire::{Command, Control, PUBLISH_BED, PUBLISH_STATE, Status, StatusKind, untext};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use transport::ports::FieldSubscriber;
use transport::{RunPrefix, Stream};

/// Where the solver processes come from.
#[derive(Debug, Clone)]
pub struct Launch {
    pub fluid: PathBuf,
    pub particle: PathBuf,
    /// Where the solvers write checkpoints (`record.checkpoint_every`).
    pub checkpoint_dir: PathBuf,
    /// Restart: the checkpoint directory and step to continue from.
    pub restart: Option<(PathBuf, u64)>,
    /// End this leg after this step (before `run.steps`), with a checkpoint there, so that a
    /// long run is a chain of legs (`--until`).
    pub until: Option<u64>,
}

/// Time split as `summary.json` reports it (seconds).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Timing {
    /// Wall time of the stepping loop.
    pub wall: f64,
    pub fluid: f64,
    pub particle: f64,
    /// Step wall time not spent in either solver nor in recording: the coupling overhead.
    pub coupling: f64,
    /// Time the coupler spent copying samples into the recorder's queue (and waiting on it).
    pub recording: f64,
    /// Start-up (processes, connections, grid exchange) and shut-down, outside the loop.
    pub setup: f64,
}

impl Timing {
    fn per_step(&self, n: u64) -> Timing {
        let n = n.max(1) as f64;
        Timing {
            wall: self.wall / n,
            fluid: self.fluid / n,
            particle: self.particle / n,
            coupling: self.coupling / n,
            recording: self.recording / n,
            setup: self.setup,
        }
    }
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Summary {
    /// `running` (written at each checkpoint), `complete` or `failed`.
    pub state: String,
    /// The last step completed (a restarted leg counts from `from_step`).
    pub steps: u64,
    /// The step the run started from (0, or `--from` of a restart).
    pub from_step: u64,
    pub simulated_time: f64,
    pub scheme: String,
    pub roles: Vec<String>,
    pub totals: Timing,
    pub per_step: Timing,
    /// What the recorder wrote (once the recording is closed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record: Option<RecordStats>,
    /// Diagnostics of each solver's last completed step, by name (as in `status/<role>`).
    pub last_status: BTreeMap<String, serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The roles a scene runs.
pub fn roles(scene: &Scene) -> Vec<Role> {
    let mut r = Vec::new();
    if scene.has_fluid() {
        r.push(Role::Fluid);
    }
    if scene.has_particles() {
        r.push(Role::Particle);
    }
    r
}

/// The field streams of a scene (only those its models use).
pub fn streams(scene: &Scene) -> Vec<Stream> {
    let mut s = Vec::new();
    if scene.has_fluid() {
        s.push(Stream::FluidGrid);
        if !scene.fluid_outputs().is_empty() {
            s.push(Stream::FluidFields);
        }
        if scene.two_way() {
            s.push(Stream::ParticleFeedback);
        }
    }
    if scene.has_particles() {
        s.push(Stream::ParticleState);
        if scene.has_fluid() {
            s.push(Stream::BedStats);
        }
        if scene.two_way() {
            s.push(Stream::FluidBed);
        }
    }
    s
}

/// Topic of a role's status stream.
pub fn status_topic(role: Role) -> &'static str {
    match role {
        Role::Fluid => "status/fluid",
        Role::Particle => "status/particle",
    }
}

struct Driver<'a> {
    scene: &'a Scene,
    plane: Plane,
    streams: Vec<FieldSubscriber>,
    recorder: Recorder,
    timing: Timing,
    last_status: BTreeMap<String, serde_json::Value>,
    /// The diagnostic slots each solver described in its `Ready` status.
    slots: BTreeMap<Role, Vec<Described>>,
    progress: bool,
    steps_done: u64,
    /// First step (0, or the checkpoint's step on restart).
    start: u64,
    /// Last step of this leg (`Launch::until`).
    launch_until: Option<u64>,
    /// The run's output directory (summary.json).
    out: PathBuf,
    /// Started with the run (set-up time).
    clock: Instant,
}

/// Runs a scene: spawns the solvers, drives the handshake, records to `out/run.mcap`,
/// writes `out/summary.json` and `out/scene.toml` (the effective scene). The summary is
/// written on failure too, and the recording stays readable up to the last complete step.
pub fn run(scene: &Scene, out: &Path, launch: &Launch, progress: bool) -> Result<Summary, RunError> {
    let io = |what: &str, e: std::io::Error| RunError::Io(format!("{what}: {e}"));
    let clock = Instant::now();
    std::fs::create_dir_all(out).map_err(|e| io(&format!("create {}", out.display()), e))?;
    let _lock = lock_out(out)?;
    let scene_path = out.join("scene.toml");
    std::fs::write(&scene_path, scene.to_toml()).map_err(|e| io("write the effective scene", e))?;
    for stale in RunPrefix::clean_stale() {
        eprintln!("coupler: removed the shared-memory files of a killed run ({stale})");
    }
    let prefix = RunPrefix::unique();
    let _clean_up = CleanUp(&prefix);
    let roles = roles(scene);
    let streams = streams(scene);

    // a restart's checkpoints exist before anything is started
    let mut restore = std::collections::HashMap::new();
    if let Some((dir, step)) = &launch.restart {
        for &r in &roles {
            let file = dir.join(transport::shell::checkpoint_name(r.name(), *step));
            if !file.is_file() {
                return Err(RunError::Io(format!("restart: no {r} checkpoint {}", file.display())));
            }
            restore.insert(r, file);
        }
    }

    let mut topics: Vec<&'static str> = vec!["control"];
    topics.extend(roles.iter().map(|r| status_topic(*r)));
    topics.extend(streams.iter().map(|s| s.name()));
    let recorder = Recorder::start(&out.join("run.mcap"), crate::metadata(scene), &topics)?;

    let mut plane = Plane::open(
        &prefix,
        scene.hash(),
        &roles,
        (Duration::from_secs_f64(scene.run.timeout), Duration::from_secs_f64(scene.run.setup_timeout)),
    )?;
    let mut subs = Vec::new();
    for &s in &streams {
        let svc = plane.endpoint.field_service(s).map_err(|cause| RunError::Transport { step: None, cause })?;
        subs.push(FieldSubscriber::new(&svc, s.name()).map_err(|cause| RunError::Transport { step: None, cause })?);
    }
    for &r in &roles {
        let exe = match r {
            Role::Fluid => &launch.fluid,
            Role::Particle => &launch.particle,
        };
        let mut args = serve_args(
            &scene.role_spec(r),
            &prefix,
            &scene_path,
            scene.run.timeout.max(scene.run.setup_timeout),
            Some(&launch.checkpoint_dir),
        );
        if let Some(file) = restore.get(&r) {
            args.extend(["--restore".into(), file.display().to_string()]);
        }
        plane.supervisor.spawn(r, exe, &args).map_err(|cause| RunError::Process { step: None, cause })?;
    }

    let start = launch.restart.as_ref().map_or(0, |r| r.1);
    let mut c = Driver {
        scene,
        plane,
        streams: subs,
        recorder,
        timing: Timing::default(),
        last_status: BTreeMap::new(),
        slots: BTreeMap::new(),
        progress,
        steps_done: start,
        start,
        launch_until: launch.until,
        out: out.to_path_buf(),
        clock,
    };
    let mut result = c.drive();
    if let Err(e) = &result {
        c.plane.abort(e.step().unwrap_or(c.steps_done), Duration::from_millis(500));
    } else {
        let problems = c.plane.supervisor.shutdown(Duration::from_secs(5));
        if !problems.is_empty() {
            result = Err(RunError::Io(problems.join("; ")));
        }
    }
    let record = c.recorder.close()?;
    let summary = c.summary(Some(record), result.as_ref().err());
    c.write_summary(&summary)?;
    result.map(|_| summary)
}

/// Takes `out/run.lock` for the run's lifetime: a second run into the same directory is
/// refused while the first lives. The lock is the OS's (flock), so a killed run leaves none
/// behind; the file holds the holder's pid for the message.
fn lock_out(out: &Path) -> Result<std::fs::File, RunError> {
    use std::io::{Read, Seek, Write};
    let path = out.join("run.lock");
    let io = |e: std::io::Error| RunError::Io(format!("lock {}: {e}", path.display()));
    let mut f =
        std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
    match f.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = f.read_to_string(&mut holder);
            return Err(RunError::Io(format!(
                "--out {} is in use by a live run (pid {}): choose another --out or wait for it to end",
                out.display(),
                holder.trim()
            )));
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
    }
    f.set_len(0).map_err(io)?;
    f.rewind().map_err(io)?;
    write!(f, "{}", std::process::id()).map_err(io)?;
    Ok(f)
}

impl Driver<'_> {
    /// The summary as it stands: `record` once the recording is closed (`None` while the run
    /// goes), `state` running, complete or failed.
    fn summary(&self, record: Option<RecordStats>, error: Option<&RunError>) -> Summary {
        let mut totals = self.timing.clone();
        totals.setup = self.clock.elapsed().as_secs_f64() - totals.wall;
        let state = match (error, &record) {
            (Some(_), _) => "failed",
            (None, None) => "running",
            (None, Some(_)) => "complete",
        };
        Summary {
            state: state.into(),
            steps: self.steps_done,
            from_step: self.start,
            simulated_time: self.steps_done as f64 * self.scene.run.dt,
            scheme: format!("{:?}", self.scene.run.scheme).to_lowercase(),
            roles: roles(self.scene).iter().map(|r| r.name().to_string()).collect(),
            per_step: totals.per_step(self.steps_done.saturating_sub(self.start)),
            totals,
            record,
            last_status: self.last_status.clone(),
            error: error.map(|e| e.to_string()),
        }
    }

    /// Writes `out/summary.json` (through a temporary file: a reader never sees half of it).
    fn write_summary(&self, summary: &Summary) -> Result<(), RunError> {
        let json = serde_json::to_string_pretty(summary).expect("summary serialises");
        let (tmp, path) = (self.out.join("summary.json.tmp"), self.out.join("summary.json"));
        std::fs::write(&tmp, json)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|e| RunError::Io(format!("write {}: {e}", path.display())))
    }

    fn control(&self, command: Command, targets: u32, step: u64, input_step: u64) -> Control {
        let out_step = if command == Command::Advance { step + 1 } else { step };
        Control {
            command: command as u32,
            targets,
            flags: (if out_step % self.scene.record.state_every == 0 { PUBLISH_STATE } else { 0 })
                | (if out_step % self.scene.record.bed_every == 0 { PUBLISH_BED } else { 0 }),
            step,
            input_step,
            time: step as f64 * self.scene.run.dt,
            dt: if command == Command::Advance { self.scene.run.dt } else { 0.0 },
        }
    }

    fn send(&self, ctl: Control) -> Result<(), RunError> {
        self.plane.send(&ctl)?;
        let data = control_json(&ctl).to_string().into_bytes();
        self.recorder.record(Entry { topic: "control", sim_time: ctl.time, data })?;
        Ok(())
    }

    fn record_status(&mut self, got: &[(Role, Status)]) -> Result<(), RunError> {
        for (role, s) in got {
            if s.kind == StatusKind::Ready as u32 {
                self.describe(*role, s)?;
            }
            let slots = self.slots.get(role).map_or(&[][..], Vec::as_slice);
            let json = status_json(*role, s, slots);
            let sim_time = s.step as f64 * self.scene.run.dt;
            if s.kind == StatusKind::Done as u32 {
                match role {
                    Role::Fluid => self.timing.fluid += s.solve_seconds,
                    Role::Particle => self.timing.particle += s.solve_seconds,
                }
                // the diagnostics of an advance (init and checkpoint statuses carry none)
                if s.diagnostics.iter().any(|d| *d != 0.0) {
                    self.last_status.insert(role.name().to_string(), json["diagnostics"].clone());
                }
            }
            let data = json.to_string().into_bytes();
            self.recorder.record(Entry { topic: status_topic(*role), sim_time, data })?;
        }
        Ok(())
    }

    /// Takes the diagnostic slots a solver describes in its `Ready` status, and gives its
    /// status channel their schema.
    fn describe(&mut self, role: Role, s: &Status) -> Result<(), RunError> {
        let slots = schemas::diagnostics::decode(&untext(&s.message)).map_err(|e| RunError::Transport {
            step: None,
            cause: transport::TransportError::Protocol { what: format!("the {role} solver's Ready status: {e}") },
        })?;
        let schema = crate::json_schema::status(role, &slots).to_string().into_bytes();
        self.recorder.describe(status_topic(role), crate::json_schema::status_name(role), schema)?;
        self.slots.insert(role, slots);
        Ok(())
    }

    /// Waits for `kind` at `step` from `targets`, records the statuses and drains the
    /// field streams into the recorder.
    fn await_status(&mut self, targets: u32, kind: StatusKind, step: u64) -> Result<(), RunError> {
        let (got, err) = match self.plane.await_status(targets, kind, step) {
            Ok(got) => (got, None),
            Err((e, got)) => (got, Some(e)),
        };
        self.record_status(&got)?;
        self.drain(step)?;
        err.map_or(Ok(()), Err)
    }

    /// Receives every pending field sample and queues it for recording (or drops it when
    /// fields are recorded on a schedule and this step is off it).
    fn drain(&mut self, step: u64) -> Result<(), RunError> {
        let t0 = Instant::now();
        for sub in &self.streams {
            while let Some(sample) = sub.receive().map_err(|cause| RunError::Transport { step: Some(step), cause })? {
                let h = *sample.user_header();
                let scheduled = h.step % self.scene.record.fields_every == 0;
                // Only the full fields are on `fields_every`; the grid, the state and the bed
                // statistics have their own schedules (on the solver side).
                if scheduled
                    || sub.name() != Stream::FluidFields.name() && sub.name() != Stream::ParticleFeedback.name()
                {
                    let data = field_bytes(&h, sample.payload());
                    drop(sample);
                    self.recorder.record(Entry { topic: sub.name(), sim_time: h.time, data })?;
                }
            }
        }
        self.timing.recording += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// The whole handshake; returns the number of steps completed.
    fn drive(&mut self) -> Result<u64, RunError> {
        let all = self.plane.all();
        let start = self.start;
        self.await_status(all, StatusKind::Ready, 0)?;
        self.send(self.control(Command::Init, all, start, start))?;
        self.await_status(all, StatusKind::Done, start)?;
        let steps = self.launch_until.map_or(self.scene.run.steps, |u| u.min(self.scene.run.steps));
        let release = self.scene.release_step();
        let has = |r: Role| all & bit(r) != 0;
        let started = Instant::now();
        let mut last_print = Instant::now();
        for step in start..steps {
            let t0 = Instant::now();
            let before = (self.timing.fluid, self.timing.particle, self.timing.recording);
            match self.scene.run.scheme {
                CouplingScheme::Sequential => {
                    if has(Role::Particle) {
                        self.send(self.control(Command::Advance, bit(Role::Particle), step, step))?;
                        self.await_status(bit(Role::Particle), StatusKind::Done, step + 1)?;
                    }
                    if has(Role::Fluid) {
                        let input = if self.scene.two_way() { step + 1 } else { step };
                        self.send(self.control(Command::Advance, bit(Role::Fluid), step, input))?;
                        self.await_status(bit(Role::Fluid), StatusKind::Done, step + 1)?;
                    }
                }
                CouplingScheme::Parallel => {
                    self.send(self.control(Command::Advance, all, step, step))?;
                    self.await_status(all, StatusKind::Done, step + 1)?;
                }
            }
            self.steps_done = step + 1;
            let every = self.scene.record.checkpoint_every;
            let leg_end = step + 1 == steps && steps < self.scene.run.steps;
            if every > 0 && (step + 1) % every == 0 || release == Some(step + 1) || leg_end {
                self.send(self.control(Command::Checkpoint, all, step + 1, step + 1))?;
                self.await_status(all, StatusKind::Done, step + 1)?;
                // the summary follows the checkpoints: a killed run leaves one as recent
                self.write_summary(&self.summary(None, None))?;
            }
            let wall = t0.elapsed().as_secs_f64();
            let (fluid, particle) = (self.timing.fluid - before.0, self.timing.particle - before.1);
            let solvers = match self.scene.run.scheme {
                CouplingScheme::Sequential => fluid + particle,
                CouplingScheme::Parallel => fluid.max(particle),
            };
            self.timing.coupling += (wall - solvers - (self.timing.recording - before.2)).max(0.0);
            // per step, so that a run stopped by an error still reports its loop time
            self.timing.wall += wall;
            if self.progress && (last_print.elapsed() > Duration::from_secs(1) || step + 1 == steps) {
                last_print = Instant::now();
                let rate = (step + 1 - start) as f64 / started.elapsed().as_secs_f64();
                let eta = (steps - step - 1) as f64 / rate;
                let t = (step + 1) as f64 * self.scene.run.dt;
                eprintln!("step {:>7}/{steps}  t = {t:.5}  {rate:.1} steps/s  ETA {eta:.0} s", step + 1);
            }
        }
        self.send(self.control(Command::Stop, all, steps, steps))?;
        self.await_status(all, StatusKind::Stopped, steps)?;
        Ok(steps)
    }
}
