//! `coupler export RUN.mcap --vtk DIR`: every recorded field, feedback, bed and particle
//! sample as VTK files plus one `.pvd` time series per stream, for ParaView.

use crate::post::vtk::{Array, write_collection, write_points, write_rectilinear};
use crate::record::{RecordError, parse_field_bytes, read_all};
use schemas::solver::{BED_LAYOUT, FLUID_BED_LAYOUT, STATE_LAYOUT};
use schemas::{CouplingGrid, FieldMask};
use std::collections::BTreeMap;
use std::path::Path;
use transport::Stream;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("{0}")]
    Data(String),
    #[error("writing {path}: {source}")]
    Io { path: String, source: std::io::Error },
}

/// Field arrays of a sample: one [`Array`] per field, its components split.
fn field_arrays<'a>(mask: FieldMask, n: usize, payload: &'a [f64]) -> Vec<Array<'a>> {
    let mut out = Vec::new();
    let mut at = 0;
    for f in mask.fields() {
        let values = (0..f.components()).map(|c| &payload[(at + c) * n..(at + c + 1) * n]).collect();
        out.push(Array { name: f.name().to_string(), values });
        at += f.components();
    }
    out
}

/// Writes the VTK files; returns how many were written per stream.
pub fn export_vtk(recording: &Path, dir: &Path) -> Result<BTreeMap<String, usize>, ExportError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| ExportError::Io { path: path.clone(), source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let messages = read_all(recording)?;
    let mut grid = None;
    for (topic, _, data) in &messages {
        if topic == Stream::FluidGrid.name() {
            let (_, p) = parse_field_bytes(data).ok_or_else(|| ExportError::Data("bad fluid/grid sample".into()))?;
            grid = Some(CouplingGrid::from_wire(&p).map_err(|e| ExportError::Data(format!("fluid/grid: {e}")))?);
        }
    }
    let mut series: BTreeMap<String, Vec<(f64, String)>> = BTreeMap::new();
    for (topic, _, data) in &messages {
        let Some(stream) = Stream::from_name(topic) else { continue };
        if stream == Stream::FluidGrid {
            continue;
        }
        let (h, p) = parse_field_bytes(data).ok_or_else(|| ExportError::Data(format!("bad {topic} sample")))?;
        let n = h.n_nodes as usize;
        let stem = topic.replace('/', "_");
        let name = format!("{stem}_{:08}.{}", h.step, if stream == Stream::ParticleState { "vtp" } else { "vtr" });
        let path = dir.join(&name);
        let part = |c: usize| &p[c * n..(c + 1) * n];
        match stream {
            Stream::ParticleState => {
                let arrays = vec![
                    Array { name: "velocity".into(), values: (3..6).map(part).collect() },
                    Array { name: "angular_velocity".into(), values: (6..9).map(part).collect() },
                ];
                debug_assert_eq!(STATE_LAYOUT.len(), 9);
                write_points(&path, [part(0), part(1), part(2)], &arrays).map_err(io(&path))?;
            }
            Stream::BedStats | Stream::FluidBed => {
                let g = grid.as_ref().ok_or_else(|| ExportError::Data(format!("{topic} without fluid/grid")))?;
                let arrays: Vec<Array> = if stream == Stream::BedStats {
                    vec![
                        Array { name: BED_LAYOUT[0].into(), values: vec![part(0)] },
                        Array { name: "q".into(), values: (1..4).map(part).collect() },
                    ]
                } else {
                    FLUID_BED_LAYOUT
                        .iter()
                        .enumerate()
                        .map(|(c, name)| Array { name: name.to_string(), values: vec![part(c)] })
                        .collect()
                };
                write_rectilinear(&path, [&g.x, &g.y, &[0.0]], &arrays).map_err(io(&path))?;
            }
            _ => {
                let g = grid.as_ref().ok_or_else(|| ExportError::Data(format!("{topic} without fluid/grid")))?;
                let arrays = field_arrays(FieldMask(h.field_mask), n, &p);
                write_rectilinear(&path, [&g.x, &g.y, &g.z], &arrays).map_err(io(&path))?;
            }
        }
        series.entry(stem).or_default().push((h.time, name));
    }
    let mut counts = BTreeMap::new();
    for (stem, entries) in &series {
        let path = dir.join(format!("{stem}.pvd"));
        write_collection(&path, entries).map_err(io(&path))?;
        counts.insert(stem.clone(), entries.len());
    }
    Ok(counts)
}
