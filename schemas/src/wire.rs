//! The `#[repr(C)]` messages of every stream (docs/design.md, stream table). Field payloads are
//! `[f64]` slices laid out as [`NodeFields`](crate::NodeFields) with a [`FieldHeader`].

#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

/// User header of every field-carrying sample (`fluid/grid`, `fluid/fields`,
/// `particle/feedback`, `particle/state`, `bed/stats`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("bedload::FieldHeader"))]
#[repr(C)]
pub struct FieldHeader {
    pub step: u64,
    pub time: f64,
    pub schema_version: u32,
    pub field_mask: u32,
    pub n_nodes: u64,
}

/// Commands on the `control` stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Command {
    /// Exchange the grid and publish initial outputs (step 0).
    Init = 0,
    /// Advance one coupling step.
    Advance = 1,
    /// Write a checkpoint of the current state.
    Checkpoint = 2,
    /// Finish cleanly.
    Stop = 3,
}

impl Command {
    pub fn from_u32(v: u32) -> Option<Self> {
        [Command::Init, Command::Advance, Command::Checkpoint, Command::Stop].into_iter().find(|c| *c as u32 == v)
    }
}

/// [`Control::flags`] bit: publish `particle/state` after this command.
pub const PUBLISH_STATE: u32 = 1;
/// [`Control::flags`] bit: publish `bed/stats` after this command.
pub const PUBLISH_BED: u32 = 2;

#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("bedload::Control"))]
#[repr(C)]
pub struct Control {
    pub command: u32,
    /// Which solvers the command is for: bit `1 << role` (`Role::Fluid` = 0, `Role::Particle` = 1).
    pub targets: u32,
    /// [`PUBLISH_STATE`], [`PUBLISH_BED`]: also publish those streams after this command.
    pub flags: u32,
    /// The step being taken: from `time` to `time + dt` (Advance), or the current step.
    pub step: u64,
    /// The step number that the peer's input sample must carry for this advance (sequential:
    /// the particle side reads fields(n) and the fluid side feedback(n+1); parallel: both n).
    pub input_step: u64,
    pub time: f64,
    pub dt: f64,
}

/// Kinds of status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum StatusKind {
    Ready = 0,
    Done = 1,
    Error = 2,
    Stopped = 3,
}

impl StatusKind {
    pub fn from_u32(v: u32) -> Option<Self> {
        [StatusKind::Ready, StatusKind::Done, StatusKind::Error, StatusKind::Stopped]
            .into_iter()
            .find(|c| *c as u32 == v)
    }
}

/// Bytes of a status message's text: an error's message, or the `Ready` status's description
/// of the diagnostics ([`crate::diagnostics`]).
pub const MESSAGE_LEN: usize = 1024;

/// Fixed-capacity UTF-8 text, NUL padded.
pub type Text<const N: usize> = [u8; N];

/// Copy `s` into a NUL-padded buffer, cutting at a char boundary.
pub fn text<const N: usize>(s: &str) -> Text<N> {
    let mut b = [0u8; N];
    let mut n = s.len().min(N);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    b[..n].copy_from_slice(&s.as_bytes()[..n]);
    b
}

/// The text held by a NUL-padded buffer.
pub fn untext(b: &[u8]) -> String {
    let n = b.iter().position(|c| *c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..n]).into_owned()
}

#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("bedload::Status"))]
#[repr(C)]
pub struct Status {
    pub kind: u32,
    pub role: u32,
    pub step: u64,
    /// Wall time spent in the solver for this step, seconds.
    pub solve_seconds: f64,
    pub diagnostics: [f64; crate::solver::N_DIAGNOSTICS],
    /// For errors: the quantity, its index and value, and a message.
    pub error_quantity: Text<32>,
    pub error_index: u64,
    pub error_value: f64,
    /// An error's message; in the `Ready` status, the description of the diagnostic slots
    /// ([`crate::diagnostics::encode`]).
    pub message: Text<MESSAGE_LEN>,
}

impl Default for Status {
    fn default() -> Self {
        Self {
            kind: StatusKind::Done as u32,
            role: 0,
            step: 0,
            solve_seconds: 0.0,
            diagnostics: [0.0; crate::solver::N_DIAGNOSTICS],
            error_quantity: [0; 32],
            error_index: u64::MAX,
            error_value: 0.0,
            message: [0; MESSAGE_LEN],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_cuts_at_char_boundary() {
        let b: Text<4> = text("aéb"); // a (1) + é (2) + b (1)
        assert_eq!(untext(&b), "aéb");
        let b: Text<2> = text("aé");
        assert_eq!(untext(&b), "a");
        assert_eq!(Command::from_u32(3), Some(Command::Stop));
        assert_eq!(Command::from_u32(9), None);
    }
}
