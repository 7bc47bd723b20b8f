//! The solver side of the handshake: one loop that drives any [`CoupledSolver`].
//!
//! Step numbering: the initial outputs are step 0; advancing step `n` (t_n → t_{n+1})
//! publishes outputs labelled `n + 1`. The coupler's `Control::input_step` says which peer
//! sample an advance consumes (sequential: particle fields(n), fluid feedback(n+1); parallel:
//! both n), so the solver never guesses.

use crate::TransportError;
use crate::ports::{FieldPublisher, FieldSubscriber, MessagePublisher, MessageSubscriber, check_header};
use crate::services::{Endpoint, RunPrefix, Stream, Wake};
use crate::wait::{Waiter, Waker};
use schemas::solver::{CoupledSolver, Diagnostics, Role, SolverError};
use schemas::wire::{Command, Control, FieldHeader, PUBLISH_BED, PUBLISH_STATE, Status, StatusKind, text};
use schemas::{CouplingGrid, FieldsMut, FieldsRef, NodeFields};
use std::time::{Duration, Instant};

/// How a solver process joins a run.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub prefix: RunPrefix,
    pub scene_hash: u64,
    /// Longest wait for any message before giving up.
    pub timeout: Duration,
    /// Whether the other solver takes part (false for a dry granular or a pure-fluid scene).
    pub with_peer: bool,
}

fn peer(role: Role) -> Role {
    match role {
        Role::Fluid => Role::Particle,
        Role::Particle => Role::Fluid,
    }
}

/// The stream a role publishes its per-step outputs on, and the one it reads.
pub fn output_stream(role: Role) -> Stream {
    match role {
        Role::Fluid => Stream::FluidFields,
        Role::Particle => Stream::ParticleFeedback,
    }
}

/// The stream a role publishes its bed statistics on.
pub fn bed_stream(role: Role) -> Stream {
    match role {
        Role::Fluid => Stream::FluidBed,
        Role::Particle => Stream::BedStats,
    }
}

pub fn input_stream(role: Role) -> Stream {
    output_stream(peer(role))
}

struct Session<'a> {
    solver: &'a mut dyn CoupledSolver,
    endpoint: Endpoint,
    waiter: Waiter,
    opts: &'a ServeOptions,
    role: Role,
    control: MessageSubscriber<Control>,
    status: MessagePublisher<Status>,
    wake_coupler: Waker,
    wake_peer: Option<Waker>,
    input: Option<FieldSubscriber>,
    grid_in: Option<FieldSubscriber>,
    /// Kept alive for the whole run: a dropped publisher takes its undelivered samples along.
    grid_out: Option<FieldPublisher>,
    output: Option<FieldPublisher>,
    state: Option<FieldPublisher>,
    bed: Option<FieldPublisher>,
}

/// Joins the run, reports ready, and serves commands until `Stop`. `on_checkpoint` stores a
/// checkpoint (the shell decides where; the solver core never touches files).
pub fn serve(
    solver: &mut dyn CoupledSolver,
    opts: &ServeOptions,
    on_checkpoint: &mut dyn FnMut(u64, Vec<u8>) -> std::io::Result<()>,
) -> Result<(), TransportError> {
    let role = solver.role();
    let endpoint = Endpoint::join(&opts.prefix, role.name(), opts.scene_hash)?;
    // The listener first: events for a listener that does not exist yet are lost (trap 6).
    let waiter = Waiter::new(&endpoint, Wake::Solver(role))?;
    let control = MessageSubscriber::new(&endpoint.control_service()?, "control")?;
    let input = if solver.inputs().is_empty() {
        None
    } else {
        let s = input_stream(role);
        Some(FieldSubscriber::new(&endpoint.field_service(s)?, s.name())?)
    };
    let grid_in = if role == Role::Particle && opts.with_peer {
        Some(FieldSubscriber::new(&endpoint.field_service(Stream::FluidGrid)?, Stream::FluidGrid.name())?)
    } else {
        None
    };
    let status = MessagePublisher::new(endpoint.status_service(role)?, format!("status/{role}"))?;
    let wake_coupler = Waker::new(&endpoint, Wake::Coupler)?;
    let wake_peer = if opts.with_peer { Some(Waker::new(&endpoint, Wake::Solver(peer(role)))?) } else { None };
    let mut session = Session {
        solver,
        endpoint,
        waiter,
        opts,
        role,
        control,
        status,
        wake_coupler,
        wake_peer,
        input,
        grid_in,
        grid_out: None,
        output: None,
        state: None,
        bed: None,
    };
    session.report_ready()?;
    session.run(on_checkpoint)
}

impl Session<'_> {
    fn check_alive(&self) -> Result<(), TransportError> {
        if !self.endpoint.alive() {
            return Err(TransportError::Interrupted);
        }
        if std::os::unix::process::parent_id() == 1 {
            return Err(TransportError::protocol(format!("{} solver: the coupler is gone", self.role)));
        }
        Ok(())
    }

    fn report(&self, kind: StatusKind, step: u64, seconds: f64, d: Diagnostics) -> Result<(), TransportError> {
        let status = Status {
            kind: kind as u32,
            role: self.role as u32,
            step,
            solve_seconds: seconds,
            diagnostics: d.0,
            ..Status::default()
        };
        self.status.send(status)?;
        self.wake_coupler.wake()
    }

    /// The `Ready` status: its message describes the diagnostic slots (docs/design.md,
    /// "Diagnostics").
    fn report_ready(&self) -> Result<(), TransportError> {
        let description = schemas::diagnostics::encode(self.solver.diagnostics())
            .map_err(|e| TransportError::protocol(format!("{} solver: its diagnostics: {e}", self.role)))?;
        let status = Status {
            kind: StatusKind::Ready as u32,
            role: self.role as u32,
            message: text(&description),
            ..Status::default()
        };
        self.status.send(status)?;
        self.wake_coupler.wake()
    }

    fn report_error(&self, e: &SolverError) {
        let status = Status {
            kind: StatusKind::Error as u32,
            role: self.role as u32,
            step: e.step,
            error_quantity: text(&e.quantity),
            error_index: e.index,
            error_value: e.value,
            message: text(&e.message),
            ..Status::default()
        };
        // Best effort: the error itself is returned to the caller either way.
        let _ = self.status.send(status).and_then(|_| self.wake_coupler.wake());
    }

    fn solver_error(&self, e: SolverError) -> TransportError {
        self.report_error(&e);
        TransportError::Solver { role: self.role, error: e }
    }

    fn run(
        &mut self,
        on_checkpoint: &mut dyn FnMut(u64, Vec<u8>) -> std::io::Result<()>,
    ) -> Result<(), TransportError> {
        loop {
            let me = 1u32 << (self.role as u32);
            let ctl = self.waiter.until(
                "a control command",
                // The coupler owns the step timeouts (it waits on the slower peer meanwhile);
                // this only guards against a coupler that hangs. Its death is seen at once.
                self.opts.timeout * 4,
                || {
                    while let Some(c) = self.control.receive()? {
                        if c.targets & me != 0 {
                            return Ok(Some(c));
                        }
                    }
                    Ok(None)
                },
                || self.check_alive(),
            )?;
            let command = Command::from_u32(ctl.command)
                .ok_or_else(|| TransportError::protocol(format!("unknown control command {}", ctl.command)))?;
            match command {
                Command::Init => self.init(&ctl)?,
                Command::Advance => self.advance(&ctl)?,
                Command::Checkpoint => {
                    let bytes = self.solver.checkpoint();
                    on_checkpoint(ctl.step, bytes).map_err(|e| {
                        self.solver_error(SolverError::new(ctl.step, "checkpoint", u64::MAX, f64::NAN, e.to_string()))
                    })?;
                    self.report(StatusKind::Done, ctl.step, 0.0, Diagnostics::default())?;
                }
                Command::Stop => {
                    self.report(StatusKind::Stopped, ctl.step, 0.0, Diagnostics::default())?;
                    return Ok(());
                }
            }
        }
    }

    /// Grid exchange and the step-0 outputs.
    fn init(&mut self, ctl: &Control) -> Result<(), TransportError> {
        match self.role {
            Role::Fluid => {
                let wire = self
                    .solver
                    .grid()
                    .ok_or_else(|| TransportError::protocol("the fluid solver has no coupling grid"))?
                    .to_wire();
                let publisher = FieldPublisher::new(
                    self.endpoint.field_service(Stream::FluidGrid)?,
                    Stream::FluidGrid.name(),
                    wire.len(),
                )?;
                let header = FieldHeader { schema_version: schemas::SCHEMA_VERSION, ..FieldHeader::default() };
                publisher
                    .send_with(header, |p| {
                        p.copy_from_slice(&wire);
                        Ok::<(), ()>(())
                    })?
                    .expect("infallible fill");
                self.grid_out = Some(publisher);
            }
            Role::Particle => {
                if let Some(grid_in) = &self.grid_in {
                    let sample = self.waiter.until(
                        "the coupling grid",
                        self.opts.timeout,
                        || grid_in.receive(),
                        || self.check_alive(),
                    )?;
                    check_header(grid_in.name(), &sample)?;
                    let grid = CouplingGrid::from_wire(sample.payload())
                        .map_err(|e| TransportError::protocol(format!("fluid/grid: {e}")))?;
                    self.solver.set_grid(grid).map_err(|e| self.solver_error(e))?;
                }
            }
        }
        let outputs = self.solver.outputs();
        if !outputs.is_empty() {
            let n = self
                .solver
                .grid()
                .ok_or_else(|| {
                    TransportError::protocol(format!("{} solver publishes fields but has no grid", self.role))
                })?
                .n_nodes();
            let stream = output_stream(self.role);
            self.output = Some(FieldPublisher::new(
                self.endpoint.field_service(stream)?,
                stream.name(),
                outputs.components() * n,
            )?);
        }
        for (stream, len) in
            [(Stream::ParticleState, self.solver.state_len()), (bed_stream(self.role), self.solver.bed_stats_len())]
        {
            if len > 0 {
                let publisher = Some(FieldPublisher::new(self.endpoint.field_service(stream)?, stream.name(), len)?);
                match stream {
                    Stream::ParticleState => self.state = publisher,
                    _ => self.bed = publisher,
                }
            }
        }
        // Step 0, or the step of the checkpoint a restarted run continues from.
        self.publish(ctl.step, ctl.time, ctl.flags)?;
        self.report(StatusKind::Done, ctl.step, 0.0, Diagnostics::default())
    }

    fn publish(&mut self, step: u64, time: f64, flags: u32) -> Result<(), TransportError> {
        let header = |n: usize| FieldHeader {
            step,
            time,
            schema_version: schemas::SCHEMA_VERSION,
            field_mask: 0,
            n_nodes: n as u64,
        };
        if let (Some(state), true) = (&self.state, flags & PUBLISH_STATE != 0) {
            let solver = &*self.solver;
            let n = state.len() / schemas::solver::STATE_LAYOUT.len();
            state
                .send_with(header(n), |p| {
                    solver.write_state(p);
                    Ok::<(), ()>(())
                })?
                .expect("infallible fill");
        }
        if let (Some(bed), true) = (&self.bed, flags & PUBLISH_BED != 0) {
            let solver = &mut *self.solver;
            let layout = match self.role {
                Role::Fluid => schemas::solver::FLUID_BED_LAYOUT.len(),
                Role::Particle => schemas::solver::BED_LAYOUT.len(),
            };
            let n = bed.len() / layout;
            bed.send_with(header(n), |p| {
                solver.write_bed_stats(p);
                Ok::<(), ()>(())
            })?
            .expect("infallible fill");
        }
        let Some(output) = &self.output else {
            return Ok(());
        };
        let mask = self.solver.outputs();
        let n_nodes = output.len() / mask.components();
        let header = FieldHeader {
            step,
            time,
            schema_version: schemas::SCHEMA_VERSION,
            field_mask: mask.0,
            n_nodes: n_nodes as u64,
        };
        let solver = &mut *self.solver;
        let result = output.send_with(header, |p| solver.publish(FieldsMut { mask, n_nodes, data: p }))?;
        result.map_err(|e| self.solver_error(e))?;
        if let Some(w) = &self.wake_peer {
            w.wake()?;
        }
        Ok(())
    }

    fn advance(&mut self, ctl: &Control) -> Result<(), TransportError> {
        let start = Instant::now();
        let mask = self.solver.inputs();
        let diagnostics = match &self.input {
            None => self.solver.advance(ctl.step, ctl.time, ctl.dt, NodeFields { mask, n_nodes: 0, data: &[] }),
            Some(input) => {
                let want = ctl.input_step;
                let sample = self.waiter.until(
                    &format!("{} step {want}", input.name()),
                    self.opts.timeout,
                    || {
                        while let Some(s) = input.receive()? {
                            let h = check_header(input.name(), &s)?;
                            if h.step == want {
                                return Ok(Some(s));
                            }
                            if h.step > want {
                                return Err(TransportError::protocol(format!(
                                    "{}: got step {} while waiting for step {want}",
                                    input.name(),
                                    h.step
                                )));
                            }
                        }
                        Ok(None)
                    },
                    || self.check_alive(),
                )?;
                let h = *sample.user_header();
                if h.field_mask & mask.0 != mask.0 {
                    return Err(TransportError::protocol(format!(
                        "{} step {want}: carries {:?}, this solver needs {mask:?}",
                        input.name(),
                        schemas::FieldMask(h.field_mask)
                    )));
                }
                let view = FieldsRef::wrap(schemas::FieldMask(h.field_mask), h.n_nodes as usize, sample.payload())
                    .map_err(|e| TransportError::protocol(format!("{} step {want}: {e}", input.name())))?;
                self.solver.advance(ctl.step, ctl.time, ctl.dt, view)
            }
        };
        let diagnostics = diagnostics.map_err(|e| self.solver_error(e))?;
        self.publish(ctl.step + 1, ctl.time + ctl.dt, ctl.flags)?;
        self.report(StatusKind::Done, ctl.step + 1, start.elapsed().as_secs_f64(), diagnostics)
    }
}
