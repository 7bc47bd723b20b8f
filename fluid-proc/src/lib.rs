//! bedload's spectral-element fluid solver: the volume-filtered Navier–Stokes equations
//! (eqs. 42–43 of Guan et al. 2021; docs/physics.md, "Fluid") on a box periodic in x and y.
//!
//! Entry points:
//! - [`params::FluidParams`] (the `[fluid]` scene section, serde, `deny_unknown_fields`) →
//!   [`FluidParams::validate`] → [`FluidConfig`] (+ [`FluidConfig::derived`],
//!   [`FluidConfig::dt_limit`]);
//! - [`FluidSolver::new`] / [`FluidSolver::advance`] (one step, optional [`FeedbackInput`]
//!   φ_f, f_pf) / [`FluidSolver::coupling_grid`] / outputs (`pressure_gradient`,
//!   `vorticity`, `material_acceleration`, `bed_fields`) / `checkpoint`, `restore`;
//! - [`role::FluidRole`]: the [`schemas::solver::CoupledSolver`] implementation;
//! - [`verify::run`]: the verification suite of `fluid-proc verify`.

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
pub mod pnpn2;
pub mod prescribed;
pub mod reference;
pub mod regrid;
pub mod role;
mod simd;
pub mod solver;
pub mod verify;

pub use error::FluidError;
pub use params::{FluidConfig, FluidParams};
pub use solver::{FeedbackInput, FluidSolver, FluidStepStats};
