//! Post-processing of recordings: bedload statistics against the paper and Wong & Parker
//! ([`analyze`], [`summary`], [`stats`]), VTK for ParaView ([`export`], [`vtk`]), the plot
//! writer ([`svg`]) and colour maps of bed fields ([`png`]).

pub mod analyze;
pub mod export;
pub mod png;
pub mod stats;
pub mod summary;
pub mod svg;
pub mod vtk;
