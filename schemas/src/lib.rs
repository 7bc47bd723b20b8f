//! Types shared by every bedload process: the coupling grid, the field sets exchanged on it,
//! the parameter-error type used by every validation pass, the wire messages and the
//! [`CoupledSolver`](solver::CoupledSolver) contract a solver process implements.
//!
//! No physics and no I/O live here (docs/design.md, "Layout").

pub mod diagnostics;
pub mod domain;
pub mod error;
pub mod fields;
pub mod grid;
pub mod solver;
pub mod verify;
pub mod wire;

pub use domain::{Domain, Forcing};
pub use error::ParamError;
pub use fields::{Field, FieldMask, FieldsMut, FieldsRef, NodeFields};
pub use grid::CouplingGrid;

/// FNV-1a (64 bit) of an effective scene's text: a service attribute, so that processes
/// started for different scenes never connect.
pub fn scene_hash(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// Version of the wire format; bumped on any change of a `#[repr(C)]` type or a field order.
/// 2: the status message grew to 1 024 bytes of text (the `Ready` status describes the
/// diagnostics); the field samples are laid out as in version 1.
pub const SCHEMA_VERSION: u32 = 2;

/// The oldest version whose field samples (`FieldHeader` and payload) read as this one's: a
/// recording of it replays (`coupler replay` re-sends its samples under [`SCHEMA_VERSION`]).
pub const FIELDS_SINCE: u32 = 1;
