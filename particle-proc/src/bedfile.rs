//! Particles from a file (`[particles.bed] from = "FILE"`), in place of a generated bed: a
//! CSV with a header, or a LAMMPS data file of `atom_style sphere` (what `write_data` writes),
//! so that a bed made elsewhere, or a scene of a few particles (a binary collision, one
//! settling sphere), can be started from given positions.
//!
//! Both give positions, diameters, optionally velocities and angular velocities, and which
//! particles are fixed (the bed's bottom layer: no force, no motion). Lengths are in units of
//! the flow depth H_f, velocities in U_τ, as everywhere in a scene. The mass follows from the
//! scene's `physics.beta` (a LAMMPS file's density column is read and not used: its units are
//! the deck's). The particles keep the file's order (a LAMMPS file's sorted by atom ID), so
//! that index i of `particle/state` is the file's i-th particle.
//!
//! * CSV: `#` lines are comments; the first other line names the columns, in any order:
//!   `x, y, z` (required), `d` (default `physics.d_p`), `vx, vy, vz`, `wx, wy, wz` (default 0)
//!   and `fixed` (0 or 1, default 0). Unknown columns are refused (a typo would be lost).
//! * LAMMPS data: the header's `xlo xhi`, `ylo yhi`, `zlo zhi`, the `Atoms # sphere` section
//!   (`id type diameter density x y z [ix iy iz]`) and, if present, `Velocities`
//!   (`id vx vy vz wx wy wz`). Positions are taken relative to (xlo, ylo, zlo); the periodic
//!   lengths xhi − xlo and yhi − ylo must be the scene's `domain.lx`, `domain.ly`. The atom
//!   types listed in `bed.fixed_types` are fixed.

use crate::particles::Particles;
use crate::vec3::V3;
use schemas::ParamError;
use std::collections::BTreeMap;
use std::path::Path;

/// One particle as read, before the scene's checks.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Row {
    x: V3,
    d: f64,
    v: V3,
    omega: V3,
    fixed: bool,
}

/// The particles of a file and the periodic lengths it states (a LAMMPS box; a CSV states none).
#[derive(Debug, Clone, PartialEq)]
pub struct BedFile {
    rows: Vec<Row>,
    box_lengths: Option<[f64; 2]>,
}

fn bad(value: impl std::fmt::Display, allowed: impl Into<String>) -> ParamError {
    ParamError::new("bed.from", value, allowed)
}

impl BedFile {
    /// Reads `path`: `.csv` as CSV, `.data`, `.lmp`, `.lammps` or a name starting `data.` as
    /// a LAMMPS data file; `fixed_types` are the LAMMPS atom types held fixed, `d_p` the
    /// diameter of a CSV row without one.
    pub fn read(path: &Path, fixed_types: &[u32], d_p: f64) -> Result<Self, ParamError> {
        let shown = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| bad(format!("\"{shown}\": {e}"), "a readable file"))?;
        let name = path.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
        let ext = path.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default();
        let parsed = match ext.as_str() {
            "csv" => parse_csv(&text, d_p),
            "data" | "lmp" | "lammps" => parse_lammps(&text, fixed_types),
            _ if name.starts_with("data.") => parse_lammps(&text, fixed_types),
            _ => {
                return Err(bad(
                    format!("\"{shown}\""),
                    "a .csv file or a LAMMPS data file (.data, .lmp, .lammps or data.*)",
                ));
            }
        };
        parsed.map_err(|m| {
            bad(
                format!("\"{shown}\": {m}"),
                "a file of the format its name says (docs/physics.md, \"Particles from a file\")",
            )
        })
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The extreme diameters `(min, max)`.
    pub fn diameter_range(&self) -> (f64, f64) {
        self.rows.iter().fold((f64::INFINITY, 0.0), |(lo, hi), r| (lo.min(r.d), hi.max(r.d)))
    }

    /// Checks the particles against the box `lx × ly × lz` (periodic in x, y; walls at z = 0
    /// and lz) and returns them with density ratio `beta`, x and y wrapped into the box.
    pub fn particles(&self, lx: f64, ly: f64, lz: f64, beta: f64) -> Result<Particles, ParamError> {
        if let Some([bx, by]) = self.box_lengths {
            for (key, l, b) in [("domain.lx", lx, bx), ("domain.ly", ly, by)] {
                if (l - b).abs() > 1e-9 * l {
                    return Err(ParamError::new(
                        key,
                        l,
                        format!("the periodic length of the file of bed.from ({b}): the two periods must agree"),
                    ));
                }
            }
        }
        let mut p = Particles::default();
        for (i, r) in self.rows.iter().enumerate() {
            let at = || format!("particle {i} (z = {}, d = {})", r.x[2], r.d);
            // touching a wall is allowed, up to the round-off of a shifted LAMMPS origin
            let slack = 1e-9 * r.d;
            if r.x[2] - 0.5 * r.d < -slack || r.x[2] + 0.5 * r.d > lz + slack {
                return Err(bad(
                    at(),
                    format!("particles between the walls: d/2 <= z <= domain.lz - d/2 = {lz} - d/2"),
                ));
            }
            if r.fixed && (r.v != [0.0; 3] || r.omega != [0.0; 3]) {
                return Err(bad(at(), "a fixed particle at rest (fixed = 1 with a velocity)"));
            }
            p.push([r.x[0].rem_euclid(lx), r.x[1].rem_euclid(ly), r.x[2]], r.d, beta, r.fixed);
            p.v[i] = r.v;
            p.omega[i] = r.omega;
        }
        Ok(p)
    }
}

/// A number of a row, finite.
fn number(s: &str, what: &str, line: usize) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("line {line}: {what} = \"{}\" is not a number", s.trim()))?;
    if !v.is_finite() {
        return Err(format!("line {line}: {what} = {v} is not finite"));
    }
    Ok(v)
}

fn positive_diameter(d: f64, line: usize) -> Result<f64, String> {
    if d > 0.0 { Ok(d) } else { Err(format!("line {line}: diameter {d}: a positive diameter")) }
}

const CSV_COLUMNS: [&str; 11] = ["x", "y", "z", "d", "vx", "vy", "vz", "wx", "wy", "wz", "fixed"];

/// The CSV form (module doc); `d_p` is the diameter when there is no `d` column.
fn parse_csv(text: &str, d_p: f64) -> Result<BedFile, String> {
    let mut lines =
        text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let (hl, header) = lines.next().ok_or("no header line (x,y,z[,d,vx,vy,vz,wx,wy,wz,fixed])")?;
    let mut col = [None; CSV_COLUMNS.len()];
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    for (j, name) in names.iter().enumerate() {
        let k = CSV_COLUMNS
            .iter()
            .position(|c| c.eq_ignore_ascii_case(name))
            .ok_or_else(|| format!("line {hl}: column \"{name}\" is not one of {}", CSV_COLUMNS.join(", ")))?;
        if col[k].replace(j).is_some() {
            return Err(format!("line {hl}: column \"{name}\" twice"));
        }
    }
    if col[..3].iter().any(Option::is_none) {
        return Err(format!("line {hl}: the header \"{header}\" lacks one of x, y, z"));
    }
    let mut rows = Vec::new();
    for (line, l) in lines {
        let cells: Vec<&str> = l.split(',').collect();
        if cells.len() != names.len() {
            return Err(format!("line {line}: {} values for {} columns", cells.len(), names.len()));
        }
        let get = |k: usize, default: f64| col[k].map_or(Ok(default), |j| number(cells[j], CSV_COLUMNS[k], line));
        let v3 = |k: usize| -> Result<V3, String> { Ok([get(k, 0.0)?, get(k + 1, 0.0)?, get(k + 2, 0.0)?]) };
        let d = match col[3] {
            Some(j) => positive_diameter(number(cells[j], "d", line)?, line)?,
            None => d_p,
        };
        let fixed = match get(10, 0.0)? {
            0.0 => false,
            1.0 => true,
            f => return Err(format!("line {line}: fixed = {f}: 0 or 1")),
        };
        rows.push(Row { x: v3(0)?, d, v: v3(4)?, omega: v3(7)?, fixed });
    }
    if rows.is_empty() {
        return Err("no particle rows after the header".into());
    }
    Ok(BedFile { rows, box_lengths: None })
}

/// A LAMMPS atom ID (a positive integer).
fn atom_id(s: &str, line: usize) -> Result<u64, String> {
    s.parse::<u64>().ok().filter(|i| *i > 0).ok_or_else(|| format!("line {line}: atom ID {s}: a positive integer"))
}

/// The LAMMPS data form (module doc).
fn parse_lammps(text: &str, fixed_types: &[u32]) -> Result<BedFile, String> {
    // the first line is the title; a `#` starts a comment anywhere
    let lines: Vec<(usize, &str)> =
        text.lines().enumerate().skip(1).map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim())).collect();
    let full: Vec<&str> = text.lines().collect();
    let mut n_atoms = None;
    let mut lo_hi = [None; 3];
    let mut k = 0;
    // header: until the first section keyword
    while k < lines.len() {
        let (line, l) = lines[k];
        let w: Vec<&str> = l.split_whitespace().collect();
        if w.is_empty() {
            k += 1;
            continue;
        }
        if w.len() == 2 && w[1] == "atoms" {
            n_atoms = Some(w[0].parse::<usize>().map_err(|_| format!("line {line}: \"{l}\": a count of atoms"))?);
        } else if w.len() == 4 && w[3].ends_with("hi") {
            let axis = ["xhi", "yhi", "zhi"].iter().position(|a| *a == w[3]);
            if let Some(a) = axis {
                lo_hi[a] = Some((number(w[0], w[2], line)?, number(w[1], w[3], line)?));
            }
        } else if w.len() == 6 && w[3..] == ["xy", "xz", "yz"] {
            return Err(format!("line {line}: a triclinic box: an orthogonal one (the scene's box)"));
        } else if w[0].chars().next().is_some_and(|c| c.is_ascii_alphabetic()) {
            break; // a section keyword
        }
        k += 1;
    }
    let n = n_atoms.ok_or("no \"N atoms\" line in the header")?;
    let (Some(x), Some(y), Some(z)) = (lo_hi[0], lo_hi[1], lo_hi[2]) else {
        return Err("the header lacks one of the \"xlo xhi\", \"ylo yhi\", \"zlo zhi\" lines".into());
    };
    let origin = [x.0, y.0, z.0];
    let lengths = [x.1 - x.0, y.1 - y.0];
    // sections: a keyword line, a blank line, then rows until the next keyword
    // by atom ID (IDs need not be contiguous: a deck that deleted atoms leaves gaps)
    let mut atoms: BTreeMap<u64, Row> = BTreeMap::new();
    let mut velocities: BTreeMap<u64, (V3, V3)> = BTreeMap::new();
    let mut saw_atoms = false;
    while k < lines.len() {
        let (line, keyword) = lines[k];
        k += 1;
        if keyword.is_empty() {
            continue;
        }
        let section = keyword.split_whitespace().next().unwrap_or("");
        let rows_start = k;
        while k < lines.len() && !lines[k].1.chars().next().is_some_and(|c| c.is_ascii_alphabetic()) {
            k += 1;
        }
        let rows = lines[rows_start..k].iter().filter(|(_, l)| !l.is_empty());
        match section {
            "Atoms" => {
                let style = full[line - 1].split('#').nth(1).map(str::trim).unwrap_or("");
                if !style.is_empty() && style != "sphere" {
                    return Err(format!(
                        "line {line}: Atoms # {style}: atom_style sphere (id type diameter density x y z)"
                    ));
                }
                for &(row, l) in rows {
                    let w: Vec<&str> = l.split_whitespace().collect();
                    if w.len() != 7 && w.len() != 10 {
                        return Err(format!(
                            "line {row}: {} values: atom_style sphere has 7 (id type diameter density x y z) or 10 (and ix iy iz)",
                            w.len()
                        ));
                    }
                    let id = atom_id(w[0], row)?;
                    let ty = w[1]
                        .parse::<u32>()
                        .map_err(|_| format!("line {row}: atom type {}: a positive integer", w[1]))?;
                    let d = positive_diameter(number(w[2], "diameter", row)?, row)?;
                    number(w[3], "density", row)?;
                    let mut x = [number(w[4], "x", row)?, number(w[5], "y", row)?, number(w[6], "z", row)?];
                    if w.len() == 10 {
                        for a in 0..2 {
                            let image =
                                w[7 + a].parse::<i64>().map_err(|_| format!("line {row}: image flag {}", w[7 + a]))?;
                            x[a] += image as f64 * lengths[a];
                        }
                    }
                    for a in 0..3 {
                        x[a] -= origin[a];
                    }
                    let r = Row { x, d, v: [0.0; 3], omega: [0.0; 3], fixed: fixed_types.contains(&ty) };
                    if atoms.insert(id, r).is_some() {
                        return Err(format!("line {row}: atom ID {id} twice"));
                    }
                }
                saw_atoms = true;
            }
            "Velocities" => {
                for &(row, l) in rows {
                    let w: Vec<&str> = l.split_whitespace().collect();
                    if w.len() != 7 {
                        return Err(format!(
                            "line {row}: {} values: atom_style sphere velocities are id vx vy vz wx wy wz",
                            w.len()
                        ));
                    }
                    let id = atom_id(w[0], row)?;
                    let f = |j: usize, what: &str| number(w[j], what, row);
                    let vw = ([f(1, "vx")?, f(2, "vy")?, f(3, "vz")?], [f(4, "wx")?, f(5, "wy")?, f(6, "wz")?]);
                    if velocities.insert(id, vw).is_some() {
                        return Err(format!("line {row}: velocities of atom ID {id} twice"));
                    }
                }
            }
            _ => {} // Masses, Pair Coeffs, Bonds, ...: nothing of a sphere bed
        }
    }
    if !saw_atoms {
        return Err("no Atoms section".into());
    }
    if atoms.len() != n {
        return Err(format!("the header says {n} atoms, the Atoms section has {}", atoms.len()));
    }
    for (id, (v, w)) in velocities {
        let r = atoms.get_mut(&id).ok_or_else(|| format!("Velocities of atom ID {id}, which is not in Atoms"))?;
        (r.v, r.omega) = (v, w);
    }
    Ok(BedFile { rows: atoms.into_values().collect(), box_lengths: Some(lengths) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("bedload-bedfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn a_csv_gives_positions_diameters_velocities_and_the_fixed_flag_in_file_order() {
        let p = write(
            "two.csv",
            "# two spheres\nz, x, y, vx, fixed, d\n0.5, 0.1, 0.2, 1.5, 0, 0.03\n0.0125, 1.2, -0.1, 0, 1, 0.025\n",
        );
        let f = BedFile::read(&p, &[], 0.025).unwrap();
        assert_eq!(f.len(), 2);
        let parts = f.particles(1.0, 0.5, 1.31, 1.57).unwrap();
        assert_eq!(parts.x[0], [0.1, 0.2, 0.5]);
        assert_eq!(parts.v[0], [1.5, 0.0, 0.0]);
        assert_eq!(parts.d, vec![0.03, 0.025]);
        // x and y wrapped into the periodic box
        assert!((parts.x[1][0] - 0.2).abs() < 1e-15 && (parts.x[1][1] - 0.4).abs() < 1e-15);
        assert_eq!(parts.fixed, vec![false, true]);
        assert_eq!(parts.beta, vec![1.57; 2]);
        // without a d column every particle has d_p
        let p = write("nod.csv", "x,y,z\n0.1,0.1,0.1\n");
        assert_eq!(BedFile::read(&p, &[], 0.025).unwrap().particles(1.0, 1.0, 1.0, 2.0).unwrap().d, vec![0.025]);
    }

    /// The file LAMMPS's own `write_data` wrote from `data/lammps-sphere.in` (6 spheres of two
    /// types in a box from (−0.2, 0.05, 0.1), one with an image flag).
    #[test]
    fn a_lammps_write_data_file_reads_as_lammps_placed_it() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/lammps-sphere.data");
        let f = BedFile::read(&path, &[1], 0.025).unwrap();
        let p = f.particles(0.5, 0.25, 1.31, 1.57).unwrap();
        assert_eq!(p.len(), 6);
        let close = |a: [f64; 3], b: [f64; 3]| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-12);
        // create_atoms positions relative to (xlo, ylo, zlo) = (−0.2, 0.05, 0.1)
        assert!(close(p.x[0], [0.05, 0.05, 0.0125]), "{:?}", p.x[0]);
        assert!(close(p.x[3], [0.1, 0.2, 0.5]), "{:?}", p.x[3]);
        // atom 6: x = 0.29 + 1 image of 0.5, from xlo = −0.2: 0.99, wrapped to 0.49
        assert!(close(p.x[5], [0.49, 0.24, 0.9]), "{:?}", p.x[5]);
        assert_eq!(p.d, vec![0.025, 0.025, 0.03, 0.03, 0.03, 0.03]);
        assert_eq!(p.fixed, vec![true, true, false, false, false, false]);
        assert_eq!(p.v[2], [0.5, -0.25, 0.125]);
        assert_eq!(p.omega[3], [1.0, 2.0, -3.0]);
        // the periods must be the scene's
        let e = f.particles(0.6, 0.25, 1.31, 1.57).unwrap_err().to_string();
        assert!(e.contains("domain.lx") && e.contains("0.5"), "{e}");
    }

    #[test]
    fn bad_files_name_the_line_and_what_is_allowed() {
        let cases = [
            ("a.csv", "x,y,q\n1,2,3\n", "column \"q\""),
            ("b.csv", "x,y\n1,2\n", "lacks one of x, y, z"),
            ("c.csv", "x,y,z\n1,2\n", "line 2: 2 values for 3 columns"),
            ("d.csv", "x,y,z\n1,nan,0.5\n", "line 2: y = NaN is not finite"),
            ("e.csv", "x,y,z,d\n0,0,0.5,-1\n", "line 2: diameter -1"),
            ("f.csv", "x,y,z,fixed\n0,0,0.5,2\n", "fixed = 2"),
            ("g.txt", "x,y,z\n", "a .csv file or a LAMMPS data file"),
            (
                "h.data",
                "title\n\n2 atoms\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms # sphere\n\n1 1 0.1 1 0.5 0.5 0.5\n",
                "the header says 2 atoms, the Atoms section has 1",
            ),
            (
                "i.data",
                "title\n\n1 atoms\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms # atomic\n\n1 1 0.5 0.5 0.5\n",
                "Atoms # atomic",
            ),
        ];
        for (name, text, want) in cases {
            let e = BedFile::read(&write(name, text), &[], 0.025).unwrap_err().to_string();
            assert!(e.contains("bed.from") && e.contains(want), "{name}: {e}");
        }
        let f = BedFile::read(&write("wall.csv", "x,y,z\n0.1,0.1,0.01\n"), &[], 0.025).unwrap();
        let e = f.particles(1.0, 1.0, 1.0, 1.57).unwrap_err().to_string();
        assert!(e.contains("particle 0") && e.contains("between the walls"), "{e}");
    }
}
