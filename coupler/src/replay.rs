//! `coupler replay`: feed a recording's `control` and the peer's streams to a live solver,
//! compare what it publishes with the recording bit for bit, report the first divergence
//! (docs/design.md, "Recording and replay").

use crate::handshake::{roles, streams};
use crate::plane::{CleanUp, Plane, RunError, bit, control_from_json, serve_args};
use crate::record::{field_bytes, parse_field_bytes, read_all, read_metadata};
use crate::scene::Scene;
use schemas::FieldMask;
use schemas::solver::{BED_LAYOUT, FLUID_BED_LAYOUT, Role, STATE_LAYOUT};
use schemas::wire::{Command, FieldHeader, StatusKind};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;
use transport::ports::{FieldPublisher, FieldSubscriber};
use transport::{RunPrefix, Stream};

/// The first difference between a replayed stream and its recording.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Divergence {
    pub step: u64,
    pub stream: String,
    /// Field and component (`u[0]`, `phi`, `z` …), or `header`/`length`/`missing`.
    pub field: String,
    pub index: u64,
    pub recorded: f64,
    pub replayed: f64,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "first divergence at step {}: {} {}[{}]: recorded {:e} ({:#018x}), replayed {:e} ({:#018x})",
            self.step,
            self.stream,
            self.field,
            self.index,
            self.recorded,
            self.recorded.to_bits(),
            self.replayed,
            self.replayed.to_bits()
        )
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplayReport {
    pub driven: String,
    pub steps: u64,
    pub samples_compared: u64,
    pub values_compared: u64,
    pub divergence: Option<Divergence>,
}

/// Names the value at flat `i` of a payload of stream `stream` with header `h`.
fn locate(stream: Stream, h: &FieldHeader, i: usize) -> (String, u64) {
    let n = (h.n_nodes as usize).max(1);
    let (comp, index) = (i / n, (i % n) as u64);
    if stream == Stream::ParticleState {
        return (STATE_LAYOUT.get(comp).unwrap_or(&"?").to_string(), index);
    }
    if stream == Stream::BedStats {
        return (BED_LAYOUT.get(comp).unwrap_or(&"?").to_string(), index);
    }
    if stream == Stream::FluidBed {
        return (FLUID_BED_LAYOUT.get(comp).unwrap_or(&"?").to_string(), index);
    }
    if stream == Stream::FluidGrid {
        return ("grid".to_string(), i as u64);
    }
    let mut left = comp;
    for f in FieldMask(h.field_mask).fields() {
        if left < f.components() {
            let name = if f.components() == 1 { f.name().to_string() } else { format!("{}[{left}]", f.name()) };
            return (name, index);
        }
        left -= f.components();
    }
    ("?".to_string(), index)
}

/// Compares a replayed sample with its recording, value by value, bit for bit.
fn compare(stream: Stream, step: u64, recorded: &[u8], h: &FieldHeader, payload: &[f64]) -> Option<Divergence> {
    let (rh, rp) = parse_field_bytes(recorded)?;
    let div = |field: &str, index: u64, a: f64, b: f64| Divergence {
        step,
        stream: stream.name().to_string(),
        field: field.to_string(),
        index,
        recorded: a,
        replayed: b,
    };
    if rh.field_mask != h.field_mask || rh.n_nodes != h.n_nodes || rh.time.to_bits() != h.time.to_bits() {
        return Some(div("header", 0, rh.time, h.time));
    }
    if rp.len() != payload.len() {
        return Some(div("length", 0, rp.len() as f64, payload.len() as f64));
    }
    let i = rp.iter().zip(payload).position(|(a, b)| a.to_bits() != b.to_bits())?;
    let (field, index) = locate(stream, &rh, i);
    Some(div(&field, index, rp[i], payload[i]))
}

/// Options of one replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub recording: PathBuf,
    pub drive: Role,
    /// The solver command (program and leading arguments); the coupler itself by default.
    pub solver: Option<Vec<String>>,
    /// Run the solver on this scene instead of the recorded one (to check that a change is
    /// caught).
    pub scene: Option<PathBuf>,
    /// Working directory for the scene file handed to the solver.
    pub work: PathBuf,
}

/// Replays; `Ok` carries the report whether or not the streams diverged.
pub fn replay(opts: &ReplayOptions) -> Result<ReplayReport, RunError> {
    let ioerr = |e: &dyn std::fmt::Display| RunError::Io(format!("replay {}: {e}", opts.recording.display()));
    let meta = read_metadata(&opts.recording)?;
    let recorded_scene = Scene::parse(meta.get("scene").ok_or_else(|| ioerr(&"no scene in metadata"))?, "recorded")
        .map_err(|e| ioerr(&e))?;
    let scene = match &opts.scene {
        Some(p) => Scene::load(p).map_err(|e| ioerr(&e))?,
        None => recorded_scene.clone(),
    };
    let role = opts.drive;
    if !roles(&recorded_scene).contains(&role) {
        return Err(ioerr(&format!("the recording has no {role} solver")));
    }
    let messages = read_all(&opts.recording)?;
    let mut controls = Vec::new();
    let mut stopped = false;
    let mut samples: BTreeMap<(String, u64), Vec<u8>> = BTreeMap::new();
    for (topic, _, data) in messages {
        if topic == "control" {
            let v: serde_json::Value = serde_json::from_slice(&data).map_err(|e| ioerr(&e))?;
            let c = control_from_json(&v).ok_or_else(|| ioerr(&format!("bad control message {v}")))?;
            stopped |= c.command == Command::Stop as u32;
            if c.targets & bit(role) != 0 {
                controls.push(c);
            }
        } else if let Some(stream) = Stream::from_name(&topic) {
            let (h, _) = parse_field_bytes(&data).ok_or_else(|| ioerr(&format!("bad {topic} sample")))?;
            samples.insert((stream.name().to_string(), h.step), data);
        }
    }
    let all_streams = streams(&recorded_scene);
    // What the driven solver consumes: the grid and fields, or the feedback.
    let consumed = [Stream::FluidGrid, Stream::FluidFields, Stream::ParticleFeedback];
    let fed: Vec<Stream> =
        all_streams.iter().copied().filter(|s| s.publisher() != role && consumed.contains(s)).collect();
    let checked: Vec<Stream> = all_streams.iter().copied().filter(|s| s.publisher() == role).collect();

    std::fs::create_dir_all(&opts.work).map_err(|e| ioerr(&e))?;
    let scene_path = opts.work.join("scene.toml");
    std::fs::write(&scene_path, scene.to_toml()).map_err(|e| ioerr(&e))?;
    let prefix = RunPrefix::unique();
    let clean_up = CleanUp(&prefix);
    let mut plane = Plane::open(
        &prefix,
        scene.hash(),
        &[role],
        (Duration::from_secs_f64(scene.run.timeout), Duration::from_secs_f64(scene.run.setup_timeout)),
    )?;
    let at0 = |cause| RunError::Transport { step: None, cause };
    let mut publishers = BTreeMap::new();
    for &s in &fed {
        let len = samples
            .iter()
            .find(|((t, _), _)| t == s.name())
            .map(|(_, d)| (d.len() - 32) / 8)
            .ok_or_else(|| ioerr(&format!("no {} samples recorded", s.name())))?;
        let svc = plane.endpoint.field_service(s).map_err(at0)?;
        publishers.insert(s, (FieldPublisher::new(svc, s.name(), len).map_err(at0)?, None::<u64>));
    }
    let mut subscribers = Vec::new();
    for &s in &checked {
        let svc = plane.endpoint.field_service(s).map_err(at0)?;
        subscribers.push((s, FieldSubscriber::new(&svc, s.name()).map_err(at0)?));
    }
    let (exe, mut args) = match &opts.solver {
        Some(cmd) if !cmd.is_empty() => (PathBuf::from(&cmd[0]), cmd[1..].to_vec()),
        _ => (std::env::current_exe().map_err(|e| ioerr(&e))?, Vec::new()),
    };
    args.extend(serve_args(
        &scene.role_spec(role),
        &prefix,
        &scene_path,
        scene.run.timeout.max(scene.run.setup_timeout),
        Some(&opts.work.join("checkpoints")),
    ));
    plane.supervisor.spawn(role, &exe, &args).map_err(|cause| RunError::Process { step: None, cause })?;

    let mut report = ReplayReport {
        driven: role.name().into(),
        steps: 0,
        samples_compared: 0,
        values_compared: 0,
        divergence: None,
    };
    let result = drive(&mut plane, &controls, &samples, &mut publishers, &subscribers, &mut report);
    match &result {
        Ok(()) if report.divergence.is_none() => {
            let _ = plane.supervisor.shutdown(Duration::from_secs(5));
        }
        _ => plane.abort(report.steps, Duration::from_millis(500)),
    }
    drop((plane, publishers, subscribers));
    drop(clean_up);
    result?;
    if !stopped && report.divergence.is_none() {
        // a run that failed or was killed: what was compared matches, but the recording does
        // not hold the run it promised, so the replay is not a success
        return Err(ioerr(&format!(
            "the recording ends at step {} without the run's stop (run.steps = {}): a run that failed or was \
             killed; {} steps, {} samples compared, identical up to there",
            report.steps, recorded_scene.run.steps, report.steps, report.samples_compared
        )));
    }
    Ok(report)
}

type Publishers = BTreeMap<Stream, (FieldPublisher, Option<u64>)>;

fn drive(
    plane: &mut Plane,
    controls: &[schemas::wire::Control],
    samples: &BTreeMap<(String, u64), Vec<u8>>,
    publishers: &mut Publishers,
    subscribers: &[(Stream, FieldSubscriber)],
    report: &mut ReplayReport,
) -> Result<(), RunError> {
    let me = plane.all();
    plane.await_status(me, StatusKind::Ready, 0).map_err(|(e, _)| e)?;
    for ctl in controls {
        let command = Command::from_u32(ctl.command).ok_or_else(|| RunError::Io("bad command".into()))?;
        // The peer's samples this command consumes: the grid at init, the input step at advance.
        for (stream, (publisher, last)) in publishers.iter_mut() {
            let want = match (command, *stream) {
                (Command::Init, Stream::FluidGrid) => Some(0),
                (Command::Advance, Stream::FluidFields | Stream::ParticleFeedback) => Some(ctl.input_step),
                _ => None,
            };
            let Some(want) = want.filter(|w| *last != Some(*w)) else {
                continue;
            };
            let data = samples.get(&(stream.name().to_string(), want)).ok_or_else(|| {
                RunError::Io(format!(
                    "the recording has no {} at step {want}: record with record.fields_every = 1 to replay",
                    stream.name()
                ))
            })?;
            let (mut h, p) = parse_field_bytes(data).ok_or_else(|| RunError::Io("bad sample".into()))?;
            // an older recording's samples are laid out as today's (`schemas::FIELDS_SINCE`)
            if (schemas::FIELDS_SINCE..=schemas::SCHEMA_VERSION).contains(&h.schema_version) {
                h.schema_version = schemas::SCHEMA_VERSION;
            }
            publisher
                .send_with(h, |out| {
                    out.copy_from_slice(&p);
                    Ok::<(), ()>(())
                })
                .map_err(|cause| RunError::Transport { step: Some(ctl.step), cause })?
                .expect("infallible fill");
            *last = Some(want);
        }
        plane.send(ctl)?;
        let (kind, out_step) = match command {
            Command::Init => (StatusKind::Done, 0),
            Command::Advance => (StatusKind::Done, ctl.step + 1),
            Command::Checkpoint => (StatusKind::Done, ctl.step),
            Command::Stop => (StatusKind::Stopped, ctl.step),
        };
        plane.await_status(me, kind, out_step).map_err(|(e, _)| e)?;
        for (stream, sub) in subscribers {
            let mut seen = false;
            while let Some(sample) =
                sub.receive().map_err(|cause| RunError::Transport { step: Some(out_step), cause })?
            {
                let h = *sample.user_header();
                seen |= h.step == out_step;
                let Some(recorded) = samples.get(&(stream.name().to_string(), h.step)) else {
                    continue;
                };
                report.samples_compared += 1;
                report.values_compared += sample.payload().len() as u64;
                if let Some(d) = compare(*stream, h.step, recorded, &h, sample.payload()) {
                    report.divergence = Some(d);
                    return Ok(());
                }
                // A bit-identical sample round-trips through the recorder's encoding too (its
                // schema version aside: an older recording's samples replay under today's).
                let version = u32::from_le_bytes(recorded[16..20].try_into().expect("a parsed header"));
                debug_assert_eq!(
                    &field_bytes(&FieldHeader { schema_version: version, ..h }, sample.payload()),
                    recorded
                );
            }
            // only init and advance publish (a checkpoint's step was published by its advance)
            let publishes = matches!(command, Command::Init | Command::Advance);
            if !seen && publishes && samples.contains_key(&(stream.name().to_string(), out_step)) {
                report.divergence = Some(Divergence {
                    step: out_step,
                    stream: stream.name().to_string(),
                    field: "missing".into(),
                    index: 0,
                    recorded: f64::NAN,
                    replayed: f64::NAN,
                });
                return Ok(());
            }
        }
        if command == Command::Advance {
            report.steps = ctl.step + 1;
        }
    }
    Ok(())
}

/// Runs [`replay`] with a fresh working directory next to the recording.
pub fn replay_recording(
    recording: &Path,
    drive: Role,
    solver: Option<Vec<String>>,
    scene: Option<PathBuf>,
) -> Result<ReplayReport, RunError> {
    let work = recording.with_extension(format!("replay-{}", drive.name()));
    replay(&ReplayOptions { recording: recording.to_path_buf(), drive, solver, scene, work })
}
