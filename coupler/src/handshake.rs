//! The coupler side of the handshake (DESIGN.md, "The handshake"): lock-step, keyed by step
//! number, sequential or parallel, every wait event-based with a timeout, every stream
//! recorded.

use crate::record::{Entry, RecordError, RecordStats, Recorder, field_bytes};
use crate::scene::{Scene, Scheme};
use crate::supervise::{SuperviseError, Supervisor};
use schemas::solver::Role;
use schemas::wire::{Command, Control, PUBLISH_STATE, Status, StatusKind, untext};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use transport::ports::{FieldSubscriber, MessagePublisher, MessageSubscriber};
use transport::wait::{Waiter, Waker};
use transport::{Endpoint, RunPrefix, Stream, TransportError, Wake};

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("step {step}: {cause}")]
    Transport { step: u64, cause: TransportError },
    #[error("step {step}: {cause}")]
    Process { step: u64, cause: SuperviseError },
    #[error("step {step}: the {role} solver reported: {quantity}[{index}] = {value}: {message}")]
    Solver {
        step: u64,
        role: Role,
        quantity: String,
        index: u64,
        value: f64,
        message: String,
    },
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("{0}")]
    Io(String),
}

impl RunError {
    /// The step at which the run stopped, where one applies.
    pub fn step(&self) -> Option<u64> {
        match self {
            RunError::Transport { step, .. } | RunError::Process { step, .. } | RunError::Solver { step, .. } => {
                Some(*step)
            }
            _ => None,
        }
    }
}

/// Where the solver processes come from.
#[derive(Debug, Clone)]
pub struct Launch {
    /// Executable per role and whether it is this coupler (then it is run as `coupler serve`).
    pub fluid: PathBuf,
    pub particle: PathBuf,
    /// Directory for checkpoints written on request.
    pub checkpoint_dir: Option<PathBuf>,
}

/// Time per step, split as `summary.json` reports it (seconds, totals over the run).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Timing {
    pub wall: f64,
    pub fluid: f64,
    pub particle: f64,
    /// Step wall time not spent in either solver nor in recording: the coupling overhead.
    pub coupling: f64,
    /// Time the coupler spent copying samples into the recorder's queue (and waiting on it).
    pub recording: f64,
    /// Start-up (processes, connections, grid exchange) and shut-down, not in the per-step split.
    pub setup: f64,
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Summary {
    pub steps: u64,
    pub simulated_time: f64,
    pub scheme: String,
    pub roles: Vec<String>,
    pub totals: Timing,
    pub per_step: Timing,
    pub record: RecordStats,
    pub last_status: BTreeMap<String, Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

fn bit(role: Role) -> u32 {
    1 << role as u32
}

struct Ports {
    endpoint: Endpoint,
    waiter: Waiter,
    control: MessagePublisher<Control>,
    status: Vec<(Role, MessageSubscriber<Status>, Waker)>,
    streams: Vec<FieldSubscriber>,
}

/// Per-process facts needed to talk to it.
struct Coupling<'a> {
    scene: &'a Scene,
    ports: Ports,
    supervisor: Supervisor,
    recorder: Recorder,
    timeout: Duration,
    timing: Timing,
    last_status: BTreeMap<String, Vec<f64>>,
    record_fields: bool,
    progress: bool,
    setup_clock: Instant,
}

/// The roles a scene runs.
pub fn roles(scene: &Scene) -> Vec<Role> {
    let mut r = Vec::new();
    if scene.fluid.is_some() {
        r.push(Role::Fluid);
    }
    if scene.particles.is_some() {
        r.push(Role::Particle);
    }
    r
}

/// The field streams of a scene (only those its models use).
pub fn streams(scene: &Scene) -> Vec<Stream> {
    let mut s = Vec::new();
    if scene.fluid.is_some() && scene.particles.is_some() {
        s.push(Stream::FluidGrid);
        if !scene.fluid_outputs().is_empty() {
            s.push(Stream::FluidFields);
        }
        if scene.two_way() {
            s.push(Stream::ParticleFeedback);
        }
    }
    if scene.particles.is_some() {
        s.push(Stream::ParticleState);
    }
    s
}

/// Runs a scene: spawns the solvers, drives the handshake, records to `out/run.mcap`,
/// writes `out/summary.json`. The summary is written on failure too, and the recording
/// stays readable up to the last complete step.
pub fn run(scene: &Scene, out: &std::path::Path, launch: &Launch, progress: bool) -> Result<Summary, RunError> {
    let io = |what: &str, e: std::io::Error| RunError::Io(format!("{what}: {e}"));
    std::fs::create_dir_all(out).map_err(|e| io(&format!("create {}", out.display()), e))?;
    let scene_path = out.join("scene.toml");
    std::fs::write(&scene_path, scene.to_toml()).map_err(|e| io("write the effective scene", e))?;
    let prefix = RunPrefix::unique();
    let roles = roles(scene);
    let streams = streams(scene);

    let mut topics: Vec<&'static str> = vec!["control"];
    topics.extend(roles.iter().map(|r| match r {
        Role::Fluid => "status/fluid",
        Role::Particle => "status/particle",
    }));
    topics.extend(streams.iter().map(|s| s.name()));
    let recorder = Recorder::start(&out.join("run.mcap"), crate::metadata(scene), &topics)?;

    let at0 = |source| RunError::Transport { step: 0, cause: source };
    let endpoint = Endpoint::join(&prefix, "coupler", scene.hash()).map_err(at0)?;
    let waiter = Waiter::new(&endpoint, Wake::Coupler).map_err(at0)?;
    let control = MessagePublisher::new(endpoint.control_service().map_err(at0)?, "control").map_err(at0)?;
    let mut status = Vec::new();
    for &r in &roles {
        let sub =
            MessageSubscriber::new(&endpoint.status_service(r).map_err(at0)?, format!("status/{r}")).map_err(at0)?;
        status.push((r, sub, Waker::new(&endpoint, Wake::Solver(r)).map_err(at0)?));
    }
    let mut subs = Vec::new();
    for &s in &streams {
        subs.push(FieldSubscriber::new(&endpoint.field_service(s).map_err(at0)?, s.name()).map_err(at0)?);
    }
    let ports = Ports {
        endpoint,
        waiter,
        control,
        status,
        streams: subs,
    };

    let mut supervisor = Supervisor::default();
    for &r in &roles {
        let exe = match r {
            Role::Fluid => &launch.fluid,
            Role::Particle => &launch.particle,
        };
        let mut args = vec![
            "serve".to_string(),
            "--role".into(),
            r.name().into(),
            "--prefix".into(),
            prefix.as_str().into(),
            "--scene".into(),
            scene_path.display().to_string(),
            "--timeout".into(),
            scene.run.timeout.to_string(),
        ];
        if let Some(dir) = &launch.checkpoint_dir {
            args.extend(["--checkpoint-dir".into(), dir.display().to_string()]);
        }
        supervisor
            .spawn(r, exe, &args)
            .map_err(|source| RunError::Process { step: 0, cause: source })?;
    }

    let mut c = Coupling {
        scene,
        ports,
        supervisor,
        recorder,
        timeout: Duration::from_secs_f64(scene.run.timeout),
        timing: Timing::default(),
        last_status: BTreeMap::new(),
        record_fields: true,
        progress,
        setup_clock: Instant::now(),
    };
    let result = c.drive();
    let steps_done = match &result {
        Ok(n) => *n,
        Err(e) => e.step().unwrap_or(0),
    };
    if result.is_err() {
        // Stop the survivors at once; their state is not needed.
        let _ = c.send(
            Command::Stop,
            roles.iter().fold(0, |m, r| m | bit(*r)),
            steps_done,
            0,
            0.0,
            0.0,
        );
    }
    let problems = c.supervisor.shutdown(if result.is_ok() {
        Duration::from_secs(5)
    } else {
        Duration::from_millis(500)
    });
    c.timing.setup = c.setup_clock.elapsed().as_secs_f64() - c.timing.wall;
    let Coupling {
        recorder,
        timing,
        last_status,
        ..
    } = c;
    let record = recorder.finish()?;
    let n = steps_done.max(1) as f64;
    let mut summary = Summary {
        steps: steps_done,
        simulated_time: steps_done as f64 * scene.run.dt,
        scheme: format!("{:?}", scene.run.scheme).to_lowercase(),
        roles: roles.iter().map(|r| r.name().to_string()).collect(),
        per_step: Timing {
            wall: timing.wall / n,
            fluid: timing.fluid / n,
            particle: timing.particle / n,
            coupling: timing.coupling / n,
            recording: timing.recording / n,
            setup: timing.setup,
        },
        totals: timing,
        record,
        last_status,
        error: None,
    };
    let result = match result {
        Ok(_) if !problems.is_empty() => Err(RunError::Io(problems.join("; "))),
        r => r,
    };
    if let Err(e) = &result {
        summary.error = Some(e.to_string());
    }
    let json = serde_json::to_string_pretty(&summary).expect("summary serialises");
    std::fs::write(out.join("summary.json"), json).map_err(|e| io("write summary.json", e))?;
    result.map(|_| summary)
}

impl Coupling<'_> {
    fn send(
        &self,
        command: Command,
        targets: u32,
        step: u64,
        input_step: u64,
        time: f64,
        dt: f64,
    ) -> Result<(), RunError> {
        let out_step = if command == Command::Advance { step + 1 } else { step };
        let ctl = Control {
            command: command as u32,
            targets,
            substeps: self.scene.run.substeps,
            flags: if out_step % self.scene.record.state_every == 0 {
                PUBLISH_STATE
            } else {
                0
            },
            step,
            input_step,
            time,
            dt,
        };
        let at = |source| RunError::Transport { step, cause: source };
        self.ports.control.send(ctl).map_err(at)?;
        let json = serde_json::json!({
            "command": format!("{command:?}").to_lowercase(), "targets": targets, "substeps": ctl.substeps,
            "step": step, "input_step": input_step, "time": time, "dt": dt,
        });
        self.recorder.record(Entry {
            topic: "control",
            sim_time: time,
            data: json.to_string().into_bytes(),
        })?;
        for (r, _, waker) in &self.ports.status {
            if targets & bit(*r) != 0 {
                waker.wake().map_err(at)?;
            }
        }
        Ok(())
    }

    /// Waits for a status of `kind` at `step` from every role in `targets`; drains and
    /// records the field streams meanwhile.
    fn await_status(&mut self, targets: u32, kind: StatusKind, step: u64) -> Result<(), RunError> {
        let mut pending = targets;
        let what = format!("{:?} at step {step}", kind);
        let timeout = self.timeout;
        while pending != 0 {
            let Coupling { ports, supervisor, .. } = self;
            let mut died = None;
            let got = ports.waiter.until(
                &what,
                timeout,
                || {
                    for (r, sub, _) in &ports.status {
                        if pending & bit(*r) != 0 {
                            if let Some(s) = sub.receive()? {
                                return Ok(Some((*r, s)));
                            }
                        }
                    }
                    Ok(None)
                },
                || {
                    if !ports.endpoint.alive() {
                        return Err(TransportError::Interrupted);
                    }
                    supervisor.check().map_err(|e| {
                        died = Some(e);
                        TransportError::Interrupted
                    })
                },
            );
            let got = match (got, died) {
                (Ok(g), _) => g,
                (Err(_), Some(source)) => return Err(RunError::Process { step, cause: source }),
                (Err(TransportError::Timeout { what, waited }), None) => {
                    return Err(RunError::Transport {
                        step,
                        cause: TransportError::Timeout {
                            what: format!("{what} (pending: {})", names(pending)),
                            waited,
                        },
                    });
                }
                (Err(source), None) => return Err(RunError::Transport { step, cause: source }),
            };
            let (role, s) = got;
            self.record_status(role, &s)?;
            match StatusKind::from_u32(s.kind) {
                Some(StatusKind::Error) => {
                    return Err(RunError::Solver {
                        step: s.step,
                        role,
                        quantity: untext(&s.error_quantity),
                        index: s.error_index,
                        value: s.error_value,
                        message: untext(&s.message),
                    });
                }
                Some(k) if k == kind && s.step == step => {
                    pending &= !bit(role);
                    self.timing.fluid += if role == Role::Fluid { s.solve_seconds } else { 0.0 };
                    self.timing.particle += if role == Role::Particle { s.solve_seconds } else { 0.0 };
                    if kind == StatusKind::Done {
                        self.last_status.insert(role.name().to_string(), s.diagnostics.to_vec());
                    }
                }
                other => {
                    return Err(RunError::Transport {
                        step,
                        cause: TransportError::Protocol {
                            what: format!(
                                "{role} solver sent {other:?} for step {} while {what} was expected",
                                s.step
                            ),
                        },
                    });
                }
            }
            self.drain(step)?;
        }
        self.drain(step)
    }

    fn record_status(&self, role: Role, s: &Status) -> Result<(), RunError> {
        let kind = StatusKind::from_u32(s.kind)
            .map(|k| format!("{k:?}").to_lowercase())
            .unwrap_or_default();
        let mut json = serde_json::json!({
            "kind": kind, "role": role.name(), "step": s.step, "solve_seconds": s.solve_seconds,
            "diagnostics": s.diagnostics.to_vec(),
        });
        if s.kind == StatusKind::Error as u32 {
            json["error"] = serde_json::json!({
                "quantity": untext(&s.error_quantity), "index": s.error_index,
                "value": s.error_value, "message": untext(&s.message),
            });
        }
        let topic = match role {
            Role::Fluid => "status/fluid",
            Role::Particle => "status/particle",
        };
        self.recorder.record(Entry {
            topic,
            sim_time: s.step as f64 * self.scene.run.dt,
            data: json.to_string().into_bytes(),
        })?;
        Ok(())
    }

    /// Receives every pending field sample and queues it for recording (or drops it when
    /// fields are recorded on a schedule and this step is off it).
    fn drain(&mut self, step: u64) -> Result<(), RunError> {
        let t0 = Instant::now();
        for sub in &self.ports.streams {
            while let Some(sample) = sub
                .receive()
                .map_err(|source| RunError::Transport { step, cause: source })?
            {
                let h = *sample.user_header();
                let keep =
                    self.record_fields && (h.step % self.scene.record.fields_every == 0 || sub.name() == "fluid/grid");
                if keep {
                    let data = field_bytes(&h, sample.payload());
                    drop(sample);
                    self.recorder.record(Entry {
                        topic: sub.name(),
                        sim_time: h.time,
                        data,
                    })?;
                }
            }
        }
        self.timing.recording += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// The whole handshake; returns the number of steps completed.
    fn drive(&mut self) -> Result<u64, RunError> {
        let all = self.ports.status.iter().fold(0, |m, (r, _, _)| m | bit(*r));
        self.await_status(all, StatusKind::Ready, 0)?;
        self.send(Command::Init, all, 0, 0, 0.0, 0.0)?;
        self.await_status(all, StatusKind::Done, 0)?;
        let (dt, steps) = (self.scene.run.dt, self.scene.run.steps);
        let has = |r: Role| all & bit(r) != 0;
        let started = Instant::now();
        let mut last_print = Instant::now();
        for step in 0..steps {
            let t0 = Instant::now();
            let before = (self.timing.fluid, self.timing.particle, self.timing.recording);
            let time = step as f64 * dt;
            match self.scene.run.scheme {
                Scheme::Sequential => {
                    if has(Role::Particle) {
                        self.send(Command::Advance, bit(Role::Particle), step, step, time, dt)?;
                        self.await_status(bit(Role::Particle), StatusKind::Done, step + 1)?;
                    }
                    if has(Role::Fluid) {
                        let input = if self.scene.two_way() { step + 1 } else { step };
                        self.send(Command::Advance, bit(Role::Fluid), step, input, time, dt)?;
                        self.await_status(bit(Role::Fluid), StatusKind::Done, step + 1)?;
                    }
                }
                Scheme::Parallel => {
                    self.send(Command::Advance, all, step, step, time, dt)?;
                    self.await_status(all, StatusKind::Done, step + 1)?;
                }
            }
            let wall = t0.elapsed().as_secs_f64();
            let solvers = match self.scene.run.scheme {
                Scheme::Sequential => (self.timing.fluid - before.0) + (self.timing.particle - before.1),
                Scheme::Parallel => (self.timing.fluid - before.0).max(self.timing.particle - before.1),
            };
            self.timing.coupling += (wall - solvers - (self.timing.recording - before.2)).max(0.0);
            if self.progress && (last_print.elapsed() > Duration::from_secs(1) || step + 1 == steps) {
                last_print = Instant::now();
                let rate = (step + 1) as f64 / started.elapsed().as_secs_f64();
                let eta = (steps - step - 1) as f64 / rate;
                eprintln!(
                    "step {:>7}/{steps}  t = {:.5}  {:.1} steps/s  ETA {:.0} s",
                    step + 1,
                    (step + 1) as f64 * dt,
                    rate,
                    eta
                );
            }
        }
        self.timing.wall = started.elapsed().as_secs_f64();
        self.send(Command::Stop, all, steps, steps, steps as f64 * dt, 0.0)?;
        self.await_status(all, StatusKind::Stopped, steps)?;
        Ok(steps)
    }
}

fn names(mask: u32) -> String {
    [Role::Fluid, Role::Particle]
        .iter()
        .filter(|r| mask & bit(**r) != 0)
        .map(|r| r.name())
        .collect::<Vec<_>>()
        .join(", ")
}
