//! The DEM particle solver of bedload (Guan, Salinas, Zgheib & Balachandar 2021): the
//! particle model of `docs/physics.md` (eqs. 1–41, 44–45), independent of IPC and of the fluid
//! solver.
//!
//! * [`params`]: the `[particles]` scene section, validation, derived numbers;
//! * [`particles`]: the state (structure of arrays), save/load;
//! * [`neighbor`], [`contact`]: cell-list contact detection, collision laws (eqs. 24–41);
//! * [`closures`], [`hydro`]: hydrodynamic forces and torque (eqs. 8–23, 36–39);
//! * [`coupling`], [`deposit`]: interpolation from and deposition onto the coupling grid
//!   (eqs. 1–4, 44, 45), bed surface z_b;
//! * [`solver`]: the integrator (second order) and the step;
//! * [`bedgen`]: the paper's bed generation; [`bedfile`]: particles from a CSV or LAMMPS data file;
//! * [`role`]: [`role::ParticleRole`], the `CoupledSolver` the process shell drives;
//! * [`verify`]: the verification suite behind `particle-proc verify`.

pub mod bedfile;
pub mod bedgen;
pub mod closures;
pub mod contact;
pub mod coupling;
pub mod deposit;
pub mod error;
pub mod hydro;
pub mod neighbor;
pub mod params;
pub mod particles;
pub mod role;
pub mod solver;
mod vec3;
pub mod verify;

pub use error::{DemError, StepError};
pub use params::{Config, ParticleParams};
pub use particles::Particles;
pub use solver::{Dem, FluidSource};
