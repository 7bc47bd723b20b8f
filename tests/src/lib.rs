//! Multi-process end-to-end tests live in `tests/*.rs`; `src/bin/stokes_tracers.rs` is a
//! minimal external particle solver that speaks the schema, used to show solver swapping.

pub mod scene_mutation;
