//! The iceoryx2 transport of bedload (docs/design.md, "Processes", "The handshake").
//!
//! - [`services`]: every service of a run under a per-run prefix, built by one function each
//!   so that all processes agree on QoS; schema version and scene hash as service attributes.
//! - [`wait`]: event-based waits with deadlines (never spinning), robust to spurious wake-ups.
//! - [`serve`]: the solver side of the handshake, driving any
//!   [`CoupledSolver`](schemas::solver::CoupledSolver).
//!
//! The traps of `NOTES-iceoryx2-mcap.md` are handled here once: subscribers refresh their
//! connections before every receive, publishers before every send and check the number of
//! receivers, no safe overflow, back-pressure `RetryUntilDelivered`, explicit slice sizes,
//! QoS sized explicitly, listeners created before the ports peers use to detect a process.

pub mod checkpoint_file;
pub mod ports;
pub mod serve;
pub mod services;
pub mod shell;
pub mod wait;

pub use services::{Endpoint, RunPrefix, Stream, Wake};

use std::time::Duration;

/// Everything that can go wrong on the wire.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("iceoryx2: {what}: {detail}")]
    Ipc { what: String, detail: String },
    #[error("timed out after {waited:?} waiting for {what}")]
    Timeout { what: String, waited: Duration },
    #[error("{what}")]
    Protocol { what: String },
    #[error("{role} solver failed: {error}")]
    Solver { role: schemas::solver::Role, error: schemas::solver::SolverError },
    /// SIGINT or SIGTERM (iceoryx2's handler takes both; `Endpoint::alive` turns false).
    #[error("stopped by a termination signal (SIGINT or SIGTERM)")]
    Interrupted,
}

impl TransportError {
    pub(crate) fn ipc(what: impl Into<String>, detail: impl std::fmt::Debug) -> Self {
        TransportError::Ipc { what: what.into(), detail: format!("{detail:?}") }
    }
    pub(crate) fn protocol(what: impl Into<String>) -> Self {
        TransportError::Protocol { what: what.into() }
    }
}
