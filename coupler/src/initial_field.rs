//! The recorded velocity that `fluid.initial.kind = "field"` starts a fluid from: the
//! `fluid/grid` and a `fluid/fields` sample holding u, read from a recording and interpolated
//! onto the new mesh (`fluid_proc::regrid`). The shell's part of that initial condition: the
//! solver core only receives the velocity.

use crate::record::parse_field_bytes;
use fluid_proc::regrid::Regrid;
use schemas::fields::{Field, FieldMask};
use schemas::{CouplingGrid, ParamError};
use std::path::Path;

/// A velocity sample of a recording.
#[derive(Debug, Clone)]
pub struct RecordedVelocity {
    pub grid: CouplingGrid,
    pub step: u64,
    pub time: f64,
    pub u: [Vec<f64>; 3],
}

fn bad(value: impl std::fmt::Display, allowed: impl Into<String>) -> ParamError {
    ParamError::new("fluid.initial.path", value, allowed)
}

/// The velocity of `path` at `step` (`None`: the last `fluid/fields` sample that holds u).
pub fn read(path: &Path, step: Option<u64>) -> Result<RecordedVelocity, ParamError> {
    let shown = path.display();
    let bytes = std::fs::read(path).map_err(|e| bad(format!("{shown}: {e}"), "a readable recording"))?;
    let scanned = crate::scan::scan(&bytes);
    if let Some(d) = &scanned.damage {
        return Err(bad(
            format!("{shown}: damaged at byte {} of {}: {}", d.offset, scanned.len, d.cause),
            "an intact recording (`coupler recover` writes the intact part of a damaged one to a new file)",
        ));
    }
    let mut grid = None;
    let mut found: Option<(u64, f64, [Vec<f64>; 3])> = None;
    let mut last_step = None;
    for m in &scanned.messages {
        let topic = scanned.topic(m);
        if topic != "fluid/grid" && topic != "fluid/fields" {
            continue;
        }
        let (h, payload) = parse_field_bytes(m.data)
            .ok_or_else(|| bad(format!("{shown}: a malformed {topic} sample"), "a run's recording"))?;
        if topic == "fluid/grid" {
            grid = Some(
                CouplingGrid::from_wire(&payload)
                    .map_err(|e| bad(format!("{shown}: fluid/grid: {e}"), "a valid grid"))?,
            );
            continue;
        }
        let mask = FieldMask(h.field_mask);
        if !mask.contains(Field::Velocity) {
            continue;
        }
        last_step = Some(h.step);
        if step.is_none_or(|s| s == h.step) {
            let n = h.n_nodes as usize;
            if payload.len() < 3 * n {
                return Err(bad(format!("{shown}: fluid/fields at step {} cut short", h.step), "whole samples"));
            }
            // u is the first field of every mask that holds it (fields in bit order)
            found = Some((
                h.step,
                h.time,
                [payload[..n].to_vec(), payload[n..2 * n].to_vec(), payload[2 * n..3 * n].to_vec()],
            ));
            if step.is_some() {
                break;
            }
        }
    }
    let grid = grid.ok_or_else(|| bad(format!("{shown}: no fluid/grid"), "the recording of a run with a fluid"))?;
    let (step_found, time, u) = found.ok_or_else(|| match (step, last_step) {
        (Some(s), Some(l)) => bad(
            format!("step = {s}: no fluid/fields sample with u there"),
            format!("a recorded step (the last is {l}; record.fields_every sets them)"),
        ),
        _ => bad(
            format!("{shown}: no fluid/fields sample with u"),
            "a recording with record.fields_every > 0 and u among its fields",
        ),
    })?;
    if u[0].len() != grid.n_nodes() {
        return Err(bad(
            format!("{shown}: samples of {} nodes on a grid of {}", u[0].len(), grid.n_nodes()),
            "samples of the recorded grid",
        ));
    }
    Ok(RecordedVelocity { grid, step: step_found, time, u })
}

impl RecordedVelocity {
    /// The velocity on `dst` (the new mesh's coupling grid).
    pub fn onto(&self, dst: &CouplingGrid) -> Result<[Vec<f64>; 3], ParamError> {
        let map = Regrid::new(&self.grid, dst)?;
        Ok([map.apply(&self.u[0]), map.apply(&self.u[1]), map.apply(&self.u[2])])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{Entry, Recorder, field_bytes};
    use fluid_proc::mesh::BoxMesh;
    use schemas::wire::FieldHeader;
    use std::collections::BTreeMap;

    fn u_exact(x: f64, y: f64, z: f64) -> [f64; 3] {
        let (kx, ky) = (std::f64::consts::TAU / 1.0, std::f64::consts::TAU / 0.5);
        [z * (2.0 - z) * (1.0 + 0.1 * (kx * x).sin()), 0.05 * (ky * y).cos() * z, 0.02 * (kx * x).cos() * z * z]
    }

    /// A recording of an order-5 mesh's velocity (two samples, the second with u, ∇p and ω,
    /// the first with u only), read back and interpolated onto an order-8 mesh of other
    /// z grading: the last sample is taken by default, a named step on request, and the
    /// result matches the analytic field to the cubic interpolation's error (2e-4 here: h⁴
    /// of the order-5 spacing times the field's fourth derivatives, ~1e-4).
    #[test]
    fn a_recorded_velocity_lands_on_another_mesh() {
        let dir = std::env::temp_dir().join(format!("bedload-initial-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("src.mcap");
        let src = BoxMesh::new(5, 1.0, 0.5, 3, 2, vec![0.0, 0.4, 1.0]).coupling_grid();
        let rec = Recorder::start(&path, BTreeMap::new(), &["fluid/grid", "fluid/fields"]).unwrap();
        let h = |step: u64, mask: u32| FieldHeader {
            step,
            field_mask: mask,
            n_nodes: src.n_nodes() as u64,
            ..Default::default()
        };
        rec.record(Entry { topic: "fluid/grid", sim_time: 0.0, data: field_bytes(&h(0, 0), &src.to_wire()) }).unwrap();
        let mut u = [Vec::new(), Vec::new(), Vec::new()];
        for &z in &src.z {
            for &y in &src.y {
                for &x in &src.x {
                    u.iter_mut().zip(u_exact(x, y, z)).for_each(|(c, v)| c.push(v));
                }
            }
        }
        let one: Vec<f64> = u.concat();
        rec.record(Entry { topic: "fluid/fields", sim_time: 0.1, data: field_bytes(&h(10, 1), &one) }).unwrap();
        let mut three = u.concat().iter().map(|v| 2.0 * v).collect::<Vec<_>>();
        three.extend(vec![7.0; 6 * src.n_nodes()]);
        rec.record(Entry { topic: "fluid/fields", sim_time: 0.2, data: field_bytes(&h(20, 0b111), &three) }).unwrap();
        rec.finish().unwrap();

        let last = read(&path, None).unwrap();
        assert_eq!((last.step, last.u[0][5]), (20, 2.0 * u[0][5]));
        let first = read(&path, Some(10)).unwrap();
        assert_eq!(first.step, 10);
        let dst = BoxMesh::new(8, 1.0, 0.5, 2, 3, vec![0.0, 0.2, 0.5, 1.0]).coupling_grid();
        let on = first.onto(&dst).unwrap();
        let mut err: f64 = 0.0;
        let mut q = 0;
        for &z in &dst.z {
            for &y in &dst.y {
                for &x in &dst.x {
                    let e = u_exact(x, y, z);
                    (0..3).for_each(|c| err = err.max((on[c][q] - e[c]).abs()));
                    q += 1;
                }
            }
        }
        assert!(err < 2e-4, "max error {err:e}");

        let missing = read(&path, Some(15)).unwrap_err().to_string();
        assert!(
            missing.contains("fluid.initial.path")
                && missing.contains("step = 15")
                && missing.contains("the last is 20"),
            "{missing}"
        );
        let absent = read(&dir.join("none.mcap"), None).unwrap_err().to_string();
        assert!(absent.contains("none.mcap"), "{absent}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
