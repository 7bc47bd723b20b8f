//! bedload's spectral-element fluid solver: the volume-filtered Navier–Stokes equations
//! (eqs. 42–43 of Guan et al. 2021; PHYSICS.md, "Fluid") on a box periodic in x and y.

pub mod fdm;
pub mod gll;
pub mod mesh;
pub mod ops;
