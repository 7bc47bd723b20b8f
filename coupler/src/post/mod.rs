//! Post-processing of recordings: bedload statistics against the paper and Wong & Parker
//! ([`analyze`]), VTK for ParaView ([`export`], [`vtk`]) and the plot writer ([`svg`]).

pub mod analyze;
pub mod export;
pub mod stats;
pub mod summary;
pub mod svg;
pub mod vtk;
