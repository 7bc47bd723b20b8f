//! bedload's spectral-element fluid solver: the volume-filtered Navier–Stokes equations
//! (eqs. 42–43 of Guan et al. 2021; PHYSICS.md, "Fluid") on a box periodic in x and y.

// Index loops over nodes, components and elements read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod bdf;
pub mod bed;
pub mod cases;
pub mod channel;
pub mod checkpoint;
pub mod dealias;
pub mod error;
pub mod fdm;
pub mod gll;
pub mod init;
pub mod mesh;
pub mod ops;
pub mod params;
pub mod pcg;
pub mod prescribed;
pub mod reference;
pub mod role;
pub mod solver;
pub mod verify;

pub use error::FluidError;
pub use params::{FluidConfig, FluidParams};
pub use solver::{Coupling, FluidSolver, StepStats};
