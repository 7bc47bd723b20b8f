//! VTK XML output for ParaView (docs/design.md, "Outputs a user expects"): coupling-grid fields as
//! rectilinear grids (`.vtr`), particles as point clouds (`.vtp`), one `.pvd` collection per
//! series so that ParaView sees the time steps. Data are raw little-endian appended arrays
//! (`header_type="UInt64"`), so files are compact and written in one pass.

use std::io::Write;
use std::path::Path;

/// A named array: one slice per component, each over the points.
#[derive(Debug)]
pub struct Array<'a> {
    pub name: String,
    pub values: Vec<&'a [f64]>,
}

impl Array<'_> {
    fn len(&self) -> usize {
        self.values.first().map_or(0, |v| v.len())
    }
}

/// Builds an XML file with appended raw data.
struct Appended {
    offsets: u64,
    blobs: Vec<Vec<u8>>,
}

impl Appended {
    fn new() -> Self {
        Self { offsets: 0, blobs: Vec::new() }
    }

    /// Interleaves the components and returns the DataArray element.
    fn array(&mut self, name: &str, components: &[&[f64]]) -> String {
        let n = components.first().map_or(0, |c| c.len());
        let mut blob = Vec::with_capacity(8 + 8 * n * components.len());
        blob.extend_from_slice(&((8 * n * components.len()) as u64).to_le_bytes());
        for i in 0..n {
            for c in components {
                blob.extend_from_slice(&c[i].to_le_bytes());
            }
        }
        let e = format!(
            "<DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"{}\" format=\"appended\" offset=\"{}\"/>\n",
            components.len(),
            self.offsets
        );
        self.offsets += blob.len() as u64;
        self.blobs.push(blob);
        e
    }

    fn finish(self, path: &Path, kind: &str, body: &str) -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
        write!(
            f,
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"{kind}\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n{body}<AppendedData encoding=\"raw\">\n_"
        )?;
        for b in &self.blobs {
            f.write_all(b)?;
        }
        write!(f, "\n</AppendedData>\n</VTKFile>\n")?;
        f.flush()
    }
}

/// A rectilinear grid with point data (`.vtr`).
pub fn write_rectilinear(path: &Path, coords: [&[f64]; 3], arrays: &[Array<'_>]) -> std::io::Result<()> {
    let [x, y, z] = coords;
    let n = x.len() * y.len() * z.len();
    let extent = format!("0 {} 0 {} 0 {}", x.len() - 1, y.len() - 1, z.len() - 1);
    let mut a = Appended::new();
    let mut body = format!("<RectilinearGrid WholeExtent=\"{extent}\">\n<Piece Extent=\"{extent}\">\n<PointData>\n");
    for arr in arrays {
        assert_eq!(arr.len(), n, "array {} has {} values for {n} points", arr.name, arr.len());
        body += &a.array(&arr.name, &arr.values);
    }
    body += "</PointData>\n<Coordinates>\n";
    body += &a.array("x", &[x]);
    body += &a.array("y", &[y]);
    body += &a.array("z", &[z]);
    body += "</Coordinates>\n</Piece>\n</RectilinearGrid>\n";
    a.finish(path, "RectilinearGrid", &body)
}

/// A point cloud with point data (`.vtp`).
pub fn write_points(path: &Path, xyz: [&[f64]; 3], arrays: &[Array<'_>]) -> std::io::Result<()> {
    let n = xyz[0].len();
    let mut a = Appended::new();
    let mut body = format!("<PolyData>\n<Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"0\">\n<PointData>\n");
    for arr in arrays {
        assert_eq!(arr.len(), n, "array {} has {} values for {n} points", arr.name, arr.len());
        body += &a.array(&arr.name, &arr.values);
    }
    body += "</PointData>\n<Points>\n";
    body += &a.array("position", &xyz);
    body += "</Points>\n</Piece>\n</PolyData>\n";
    a.finish(path, "PolyData", &body)
}

/// A `.pvd` collection: `(time, file name)` pairs.
pub fn write_collection(path: &Path, entries: &[(f64, String)]) -> std::io::Result<()> {
    let mut s = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\">\n<Collection>\n");
    for (t, f) in entries {
        s += &format!("<DataSet timestep=\"{t:e}\" file=\"{f}\"/>\n");
    }
    s += "</Collection>\n</VTKFile>\n";
    std::fs::write(path, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appended_arrays_have_correct_offsets_and_sizes() {
        let dir = std::env::temp_dir().join(format!("bedload-vtk-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (x, y, z) = ([0.0, 1.0], [0.0, 2.0, 3.0], [0.5]);
        let u: Vec<f64> = (0..6).map(|i| i as f64).collect();
        let p = dir.join("g.vtr");
        write_rectilinear(&p, [&x, &y, &z], &[Array { name: "u".into(), values: vec![&u] }]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("WholeExtent=\"0 1 0 2 0 0\""));
        // Offsets: u (8 + 48), x (8 + 16), y (8 + 24), z.
        for off in ["offset=\"0\"", "offset=\"56\"", "offset=\"80\"", "offset=\"112\""] {
            assert!(text.contains(off), "missing {off}");
        }
        let start = bytes.windows(2).position(|w| w == b"\n_").unwrap() + 2;
        assert_eq!(u64::from_le_bytes(bytes[start..start + 8].try_into().unwrap()), 48);
        assert_eq!(f64::from_le_bytes(bytes[start + 16..start + 24].try_into().unwrap()), 1.0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
