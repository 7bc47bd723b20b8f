//! Types shared by every bedload process: the coupling grid, the field sets exchanged on it,
//! the parameter-error type used by every validation pass, the wire messages and the
//! [`CoupledSolver`](solver::CoupledSolver) contract a solver process implements.
//!
//! No physics and no I/O live here (DESIGN.md, "Layout").

pub mod error;
pub mod fields;
pub mod grid;
pub mod solver;
pub mod wire;

pub use error::ParamError;
pub use fields::{Field, FieldMask, FieldsMut, FieldsRef, NodeFields};
pub use grid::CouplingGrid;

/// Version of the wire format; bumped on any change of a `#[repr(C)]` type or a field order.
pub const SCHEMA_VERSION: u32 = 1;
