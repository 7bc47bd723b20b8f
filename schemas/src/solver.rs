//! The contract between a solver core and its process shell (docs/design.md, "The handshake").
//!
//! The transport drives any [`CoupledSolver`]: it receives the peer's fields, calls
//! [`advance`](CoupledSolver::advance), lets the solver [`publish`](CoupledSolver::publish)
//! into a loaned sample and sends it. A solver therefore never sees IPC, and any solver that
//! implements this trait (in-process, or another executable speaking the wire schema) can be
//! swapped in.

use crate::{CouplingGrid, FieldMask, FieldsMut, FieldsRef};
use std::fmt;

/// Which side of the coupling a process plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(u32)]
pub enum Role {
    Fluid = 0,
    Particle = 1,
}

impl Role {
    pub const fn name(self) -> &'static str {
        match self {
            Role::Fluid => "fluid",
            Role::Particle => "particle",
        }
    }
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Role::Fluid),
            1 => Some(Role::Particle),
            _ => None,
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Number of diagnostic slots carried by a status message.
pub const N_DIAGNOSTICS: usize = 8;

/// Per-step diagnostics: named values, at most [`N_DIAGNOSTICS`]. Names are fixed per solver
/// (see [`CoupledSolver::diagnostics`]), so only the values travel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Diagnostics(pub [f64; N_DIAGNOSTICS]);

/// A failure at run time: names the step, the field or quantity, and the index.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("step {step}: {quantity}[{index}] = {value}: {message}")]
pub struct SolverError {
    pub step: u64,
    /// The field or quantity (`u`, `phi`, `overlap`, `z`, …).
    pub quantity: String,
    /// Node or particle index (`u64::MAX` when none applies).
    pub index: u64,
    pub value: f64,
    pub message: String,
}

impl SolverError {
    pub fn new(step: u64, quantity: impl Into<String>, index: u64, value: f64, message: impl Into<String>) -> Self {
        Self { step, quantity: quantity.into(), index, value, message: message.into() }
    }
}

/// `set_grid` of a solver that owns its grid (the fluid side): accepts only its own grid.
pub fn accept_own_grid(own: &CouplingGrid, offered: &CouplingGrid, step: u64) -> Result<(), SolverError> {
    if offered == own {
        Ok(())
    } else {
        Err(SolverError::new(
            step,
            "grid",
            u64::MAX,
            f64::NAN,
            "the fluid owns the coupling grid; a different one was offered",
        ))
    }
}

/// A solver core as a coupled process sees it.
pub trait CoupledSolver {
    fn role(&self) -> Role;

    /// Fields read from the peer every step (empty for one-way coupling on the fluid side).
    fn inputs(&self) -> FieldMask;

    /// Fields published every step (only what the peer's models need).
    fn outputs(&self) -> FieldMask;

    /// The diagnostic slots, in order: names, units and meanings (sent once, in the `Ready`
    /// status).
    fn diagnostics(&self) -> &'static [crate::diagnostics::Diagnostic];

    /// The coupling grid. The fluid side owns it; the particle side receives it through
    /// [`set_grid`](Self::set_grid) before step 0.
    fn grid(&self) -> Option<&CouplingGrid>;

    /// Accept the fluid's grid (particle side). The fluid side returns an error if the grid
    /// differs from its own.
    fn set_grid(&mut self, grid: CouplingGrid) -> Result<(), SolverError>;

    /// Advance the state from `t` to `t + dt` (one coupling step, sub-steps included), given
    /// the peer's fields.
    fn advance(&mut self, step: u64, t: f64, dt: f64, input: FieldsRef<'_>) -> Result<Diagnostics, SolverError>;

    /// Write the current outputs (mask [`outputs`](Self::outputs)) into `out`.
    fn publish(&mut self, out: FieldsMut<'_>) -> Result<(), SolverError>;

    /// Serialise the full state, such that `restore` + continue ≡ uninterrupted run.
    fn checkpoint(&self) -> Vec<u8>;

    fn restore(&mut self, bytes: &[u8]) -> Result<(), SolverError>;

    /// Length of the `particle/state` payload (0: this solver publishes none). The layout is
    /// [`STATE_LAYOUT`]: nine arrays of `n` values, `n = state_len / 9`.
    fn state_len(&self) -> usize {
        0
    }

    /// Writes the `particle/state` payload (`state_len` values).
    fn write_state(&self, _out: &mut [f64]) {}

    /// Length of the bed-statistics payload (0: none; known once the grid is set): arrays
    /// over the grid's x–y nodes, index `i + nx j` — [`BED_LAYOUT`] on the particle side
    /// (`bed/stats`), [`FLUID_BED_LAYOUT`] on the fluid side (`bed/fluid`).
    fn bed_stats_len(&self) -> usize {
        0
    }

    /// Writes the `bed/stats` payload (`bed_stats_len` values).
    fn write_bed_stats(&mut self, _out: &mut [f64]) {}
}

/// Layout of the `bed/stats` stream: bed elevation z_b (φ = 0.1) and the flux q (eq. 45),
/// each an array over the x–y nodes (the header's `n_nodes` holds nx·ny).
pub const BED_LAYOUT: [&str; 4] = ["z_b", "q_x", "q_y", "q_z"];

/// Layout of the `bed/fluid` stream: the bed elevation the fluid sees (φ = 0.1 crossing of
/// the φ it received), the shear stress τ_xz = (1/Re_τ)(∂u/∂z + ∂w/∂x) and u, w there.
pub const FLUID_BED_LAYOUT: [&str; 4] = ["z_b", "tau_xz", "u_bed", "w_bed"];

/// Layout of the `particle/state` stream: x, y, z, u, v, w, ω_x, ω_y, ω_z, each an array
/// over the particles (the header's `n_nodes` holds the particle count, `field_mask` 0).
pub const STATE_LAYOUT: [&str; 9] = ["x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz"];
