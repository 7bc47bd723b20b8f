//! The coupler's control plane, shared by `run` and `replay`: the control publisher, a status
//! subscriber and a waker per solver, the solver processes, and event-based waits for status
//! with a timeout and liveness checks.

use crate::scene::RoleSpec;
use crate::supervise::{SuperviseError, Supervisor};
use schemas::diagnostics::Described;
use schemas::solver::Role;
use schemas::wire::{Command, Control, Status, StatusKind, untext};
use std::path::{Path, PathBuf};
use std::time::Duration;
use transport::ports::{MessagePublisher, MessageSubscriber};
use transport::wait::{Waiter, Waker};
use transport::{Endpoint, RunPrefix, TransportError, Wake};

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// `step` is `None` at set-up (before the first step's handshake).
    #[error("{}: {cause}", at(.step))]
    Transport { step: Option<u64>, cause: TransportError },
    #[error("{}: {cause}", at(.step))]
    Process { step: Option<u64>, cause: SuperviseError },
    #[error("{}", solver_report(.step, .role, .quantity, .index, .value, .message))]
    Solver { step: u64, role: Role, quantity: String, index: u64, value: f64, message: String },
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error("{0}")]
    Io(String),
}

/// Where a run stopped: at a step, or at set-up (a restart's set-up is not "step 0").
fn at(step: &Option<u64>) -> String {
    step.map_or_else(|| "set-up".to_string(), |s| format!("step {s}"))
}

/// A solver's error as one sentence: the step, the role, the quantity (with its index when
/// it has one: `u64::MAX` means none) and value, and the solver's message without the step it
/// repeats.
fn solver_report(step: &u64, role: &Role, quantity: &str, index: &u64, value: &f64, message: &str) -> String {
    let at = if *index == u64::MAX { String::new() } else { format!("[{index}]") };
    let message = message.strip_prefix(&format!("step {step}: ")).unwrap_or(message);
    format!("step {step}: the {role} solver reported {quantity}{at} = {value:e}: {message}")
}

impl RunError {
    /// The step at which the run stopped, where one applies.
    pub fn step(&self) -> Option<u64> {
        match self {
            RunError::Transport { step, .. } | RunError::Process { step, .. } => *step,
            RunError::Solver { step, .. } => Some(*step),
            _ => None,
        }
    }
}

/// Removes a run's iceoryx2 files when dropped: on every exit of the function that holds it,
/// early errors included. Declare it right after the prefix, before the plane, so that it
/// drops last (after the supervisor has killed and waited for the solvers). A killed coupler
/// leaves its files to the next run's [`RunPrefix::clean_stale`].
pub struct CleanUp<'a>(pub &'a RunPrefix);

impl Drop for CleanUp<'_> {
    fn drop(&mut self) {
        if let Err(e) = self.0.clean_up() {
            eprintln!("coupler: warning: {e}");
        }
    }
}

/// The `targets` bit of a role.
pub fn bit(role: Role) -> u32 {
    1 << role as u32
}

fn names(mask: u32) -> String {
    [Role::Fluid, Role::Particle]
        .iter()
        .filter(|r| mask & bit(**r) != 0)
        .map(|r| r.name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Arguments of a solver process: `serve --role R --prefix P --scene F --timeout T`, and its
/// role spec's flags (`--peer`, `--two-way`).
pub fn serve_args(
    spec: &RoleSpec,
    prefix: &RunPrefix,
    scene: &Path,
    timeout: f64,
    checkpoints: Option<&PathBuf>,
) -> Vec<String> {
    let role = spec.role;
    let mut args = vec![
        "serve".to_string(),
        "--role".into(),
        role.name().into(),
        "--prefix".into(),
        prefix.as_str().into(),
        "--scene".into(),
        scene.display().to_string(),
        "--timeout".into(),
        timeout.to_string(),
    ];
    if spec.peer {
        args.push("--peer".into());
    }
    if spec.two_way {
        args.push("--two-way".into());
    }
    if let Some(dir) = checkpoints {
        args.extend(["--checkpoint-dir".into(), dir.display().to_string()]);
    }
    args
}

/// The control message as recorded (JSON; every field, so that replay re-sends it exactly).
pub fn control_json(c: &Control) -> serde_json::Value {
    let command = Command::from_u32(c.command).map(|k| format!("{k:?}").to_lowercase()).unwrap_or_default();
    serde_json::json!({
        "command": command, "targets": c.targets, "flags": c.flags,
        "step": c.step, "input_step": c.input_step, "time": c.time, "dt": c.dt,
    })
}

/// Inverse of [`control_json`].
pub fn control_from_json(v: &serde_json::Value) -> Option<Control> {
    let command = ["init", "advance", "checkpoint", "stop"].iter().position(|c| v["command"] == *c)? as u32;
    Some(Control {
        command,
        targets: v["targets"].as_u64()? as u32,
        flags: v["flags"].as_u64()? as u32,
        step: v["step"].as_u64()?,
        input_step: v["input_step"].as_u64()?,
        time: v["time"].as_f64()?,
        dt: v["dt"].as_f64()?,
    })
}

/// The status message as recorded: the diagnostics by the names the solver gave in its
/// `Ready` status (`slots`; a value in a slot it did not describe, if not 0, as `slot<i>`).
/// Its schema is [`crate::json_schema::status`].
pub fn status_json(role: Role, s: &Status, slots: &[Described]) -> serde_json::Value {
    let kind = StatusKind::from_u32(s.kind).map(|k| format!("{k:?}").to_lowercase()).unwrap_or_default();
    let mut json = serde_json::json!({
        "kind": kind, "role": role.name(), "step": s.step, "solve_seconds": s.solve_seconds,
        "diagnostics": named_diagnostics(&s.diagnostics, slots),
    });
    if s.kind == StatusKind::Error as u32 {
        json["error"] = serde_json::json!({
            "quantity": untext(&s.error_quantity), "index": s.error_index,
            "value": s.error_value, "message": untext(&s.message),
        });
    }
    json
}

/// The diagnostic values as a JSON object keyed by the solver's names.
pub fn named_diagnostics(values: &[f64], slots: &[Described]) -> serde_json::Value {
    let mut map = serde_json::Map::new();
    for (i, v) in values.iter().enumerate() {
        match slots.get(i) {
            Some(d) => {
                map.insert(d.name.clone(), (*v).into());
            }
            None if *v != 0.0 => {
                map.insert(format!("slot{i}"), (*v).into());
            }
            None => {}
        }
    }
    map.into()
}

/// The statuses received during a wait, in arrival order.
pub type Statuses = Vec<(Role, Status)>;

pub struct Plane {
    pub endpoint: Endpoint,
    waiter: Waiter,
    control: MessagePublisher<Control>,
    status: Vec<(Role, MessageSubscriber<Status>, Waker)>,
    pub supervisor: Supervisor,
    /// Longest wait for a step's status, and for the solvers to start.
    pub timeout: Duration,
    pub setup_timeout: Duration,
}

impl std::fmt::Debug for Plane {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Plane").field("endpoint", &self.endpoint).finish()
    }
}

impl Plane {
    /// Creates the coupler's ports for `roles` (before any solver starts, so that theirs
    /// find ours: NOTES trap 6).
    pub fn open(
        prefix: &RunPrefix,
        scene_hash: u64,
        roles: &[Role],
        (timeout, setup_timeout): (Duration, Duration),
    ) -> Result<Self, RunError> {
        let at0 = |cause| RunError::Transport { step: None, cause };
        let endpoint = Endpoint::join(prefix, "coupler", scene_hash).map_err(at0)?;
        let waiter = Waiter::new(&endpoint, Wake::Coupler).map_err(at0)?;
        let control = MessagePublisher::new(endpoint.control_service().map_err(at0)?, "control").map_err(at0)?;
        let mut status = Vec::new();
        for &r in roles {
            let svc = endpoint.status_service(r).map_err(at0)?;
            let sub = MessageSubscriber::new(&svc, format!("status/{r}")).map_err(at0)?;
            status.push((r, sub, Waker::new(&endpoint, Wake::Solver(r)).map_err(at0)?));
        }
        Ok(Self { endpoint, waiter, control, status, supervisor: Supervisor::default(), timeout, setup_timeout })
    }

    /// Targets bits of every solver of the run.
    pub fn all(&self) -> u32 {
        self.status.iter().fold(0, |m, (r, _, _)| m | bit(*r))
    }

    /// Publishes a command and wakes its targets.
    pub fn send(&self, ctl: &Control) -> Result<(), RunError> {
        let at = |cause| RunError::Transport { step: Some(ctl.step), cause };
        self.control.send(*ctl).map_err(at)?;
        for (r, _, waker) in &self.status {
            if ctl.targets & bit(*r) != 0 {
                waker.wake().map_err(at)?;
            }
        }
        Ok(())
    }

    /// Waits until every role in `targets` reported `kind` at `step`. Returns every status
    /// received meanwhile (for recording). A solver's error, a dead process, a timeout or a
    /// signal end the wait with an error naming the process and the step.
    pub fn await_status(
        &mut self,
        targets: u32,
        kind: StatusKind,
        step: u64,
    ) -> Result<Statuses, (RunError, Statuses)> {
        let wait = if kind == StatusKind::Ready { self.setup_timeout } else { self.timeout };
        let mut pending = targets;
        let mut got = Vec::new();
        let what = format!("{kind:?} at step {step}");
        // the set-up's wait (Ready) is not a step's
        let step_of = |e_step: u64| (kind != StatusKind::Ready).then_some(e_step);
        while pending != 0 {
            let Plane { endpoint, waiter, status, supervisor, .. } = self;
            let mut died = None;
            let next = waiter.until(
                &what,
                wait,
                || {
                    for (r, sub, _) in status.iter() {
                        if pending & bit(*r) != 0
                            && let Some(s) = sub.receive()?
                        {
                            return Ok(Some((*r, s)));
                        }
                    }
                    Ok(None)
                },
                || {
                    if !endpoint.alive() {
                        return Err(TransportError::Interrupted);
                    }
                    supervisor.check().map_err(|e| {
                        died = Some(e);
                        TransportError::Interrupted
                    })
                },
            );
            let (role, s) = match (next, died) {
                (Ok(g), _) => g,
                (Err(_), Some(cause)) => return Err((RunError::Process { step: step_of(step), cause }, got)),
                (Err(TransportError::Timeout { what, waited }), None) => {
                    let what = format!("{what} (pending: {})", names(pending));
                    let cause = TransportError::Timeout { what, waited };
                    return Err((RunError::Transport { step: step_of(step), cause }, got));
                }
                (Err(cause), None) => return Err((RunError::Transport { step: step_of(step), cause }, got)),
            };
            got.push((role, s));
            match StatusKind::from_u32(s.kind) {
                Some(StatusKind::Error) => {
                    let e = RunError::Solver {
                        step: s.step,
                        role,
                        quantity: untext(&s.error_quantity),
                        index: s.error_index,
                        value: s.error_value,
                        message: untext(&s.message),
                    };
                    return Err((e, got));
                }
                Some(k) if k == kind && s.step == step => pending &= !bit(role),
                other => {
                    let what = format!("{role} solver sent {other:?} for step {} while {what} was expected", s.step);
                    return Err((
                        RunError::Transport { step: step_of(step), cause: TransportError::Protocol { what } },
                        got,
                    ));
                }
            }
        }
        Ok(got)
    }

    /// After a failure: tell the survivors to stop, give them `grace`, kill the rest.
    pub fn abort(&mut self, step: u64, grace: Duration) {
        let ctl = Control { command: Command::Stop as u32, targets: self.all(), step, ..Control::default() };
        let _ = self.send(&ctl);
        let _ = self.supervisor.shutdown(grace);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solver_reports_name_the_index_only_when_there_is_one() {
        let e = |index, message: &str| {
            RunError::Solver {
                step: 1,
                role: Role::Fluid,
                quantity: "cfl".into(),
                index,
                value: 1.668,
                message: message.into(),
            }
            .to_string()
        };
        assert_eq!(
            e(83096, "step 1: CFL 1.6680 at node 83096 exceeds 0.5"),
            "step 1: the fluid solver reported cfl[83096] = 1.668e0: CFL 1.6680 at node 83096 exceeds 0.5"
        );
        assert_eq!(e(u64::MAX, "too large"), "step 1: the fluid solver reported cfl = 1.668e0: too large");
    }
}
