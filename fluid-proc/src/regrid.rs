//! A field carried from one rectilinear coupling grid onto another of the same box (another
//! order, element count or z grading): what `fluid.initial.kind = "field"` uses to start a run
//! from a recorded flow, as Nek5000 users start a fine run from a coarse one's field file.
//!
//! Separable cubic Lagrange interpolation: per direction, the four source nodes around the
//! target coordinate (wrapping across the periodic x and y ends, one-sided at the z walls).
//! The interpolant is exact for cubics in each coordinate and its error is O(h⁴) in the source
//! spacing h (`tests`: the order measured on a trigonometric field). A target node that
//! coincides with a source node takes its value, so the walls keep the source's boundary
//! values. The interpolated velocity is not discretely divergence-free on the new mesh; the
//! first projection step makes it so.

use schemas::{CouplingGrid, ParamError};

/// Four source indices and their Lagrange weights for one target coordinate.
type Stencil = ([usize; 4], [f64; 4]);

/// Cubic Lagrange weights at `t` on the abscissae `s`.
fn lagrange4(s: [f64; 4], t: f64) -> [f64; 4] {
    let mut w = [1.0; 4];
    for (a, wa) in w.iter_mut().enumerate() {
        for b in 0..4 {
            if b != a {
                *wa *= (t - s[b]) / (s[a] - s[b]);
            }
        }
    }
    w
}

/// Stencils of every target coordinate on the source axis `src` (periodic of length
/// `period`, or bounded by its end nodes when `period` is `None`).
fn stencils(src: &[f64], dst: &[f64], period: Option<f64>) -> Vec<Stencil> {
    let n = src.len() as isize;
    dst.iter()
        .map(|&t| {
            // the last source node at or below t (−1: below the first node, periodic only)
            let below = src.partition_point(|&s| s <= t) as isize - 1;
            let first = match period {
                Some(_) => below - 1,
                None => (below - 1).clamp(0, n - 4),
            };
            let mut idx = [0usize; 4];
            let mut abs = [0.0; 4];
            for m in 0..4 {
                let g = first + m as isize;
                let wrapped = g.rem_euclid(n);
                let shift = period.map_or(0.0, |l| (g.div_euclid(n)) as f64 * l);
                idx[m] = wrapped as usize;
                abs[m] = src[wrapped as usize] + shift;
            }
            (idx, lagrange4(abs, t))
        })
        .collect()
}

/// Applies the 1-D stencils along one axis of `n_src` source nodes (→ `st.len()` target
/// nodes); `inner` is the axis' stride and `outer` the extent of the slower axes.
fn apply(field: &[f64], st: &[Stencil], n_src: usize, inner: usize, outer: usize) -> Vec<f64> {
    let n_dst = st.len();
    let mut out = vec![0.0; inner * n_dst * outer];
    for o in 0..outer {
        for (d, (idx, w)) in st.iter().enumerate() {
            let dst = &mut out[(o * n_dst + d) * inner..(o * n_dst + d + 1) * inner];
            for m in 0..4 {
                let src = &field[(o * n_src + idx[m]) * inner..(o * n_src + idx[m] + 1) * inner];
                for (a, b) in dst.iter_mut().zip(src) {
                    *a += w[m] * b;
                }
            }
        }
    }
    out
}

/// The maps of one grid's fields onto another's.
#[derive(Debug, Clone)]
pub struct Regrid {
    src_dims: [usize; 3],
    dst_dims: [usize; 3],
    x: Vec<Stencil>,
    y: Vec<Stencil>,
    z: Vec<Stencil>,
}

impl Regrid {
    /// The map from `src` onto `dst`; both must span the same box (periodic lengths and
    /// z walls equal to 1e-9 relative) and have at least four nodes per direction.
    pub fn new(src: &CouplingGrid, dst: &CouplingGrid) -> Result<Self, ParamError> {
        let same = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        let pairs = [
            ("lx", src.lx, dst.lx),
            ("ly", src.ly, dst.ly),
            ("z of the bottom wall", src.z[0], dst.z[0]),
            ("z of the top wall", src.z[src.nz() - 1], dst.z[dst.nz() - 1]),
        ];
        for (name, a, b) in pairs {
            if !same(a, b) {
                return Err(ParamError::new(
                    "fluid.initial.path",
                    format!("a field whose {name} is {a}"),
                    format!("a field of this scene's box ({name} = {b})"),
                ));
            }
        }
        for (axis, n) in [("x", src.nx()), ("y", src.ny()), ("z", src.nz())] {
            if n < 4 {
                return Err(ParamError::new(
                    "fluid.initial.path",
                    format!("a field with {n} nodes in {axis}"),
                    "at least 4 nodes per direction (cubic interpolation)",
                ));
            }
        }
        Ok(Self {
            src_dims: [src.nx(), src.ny(), src.nz()],
            dst_dims: [dst.nx(), dst.ny(), dst.nz()],
            x: stencils(&src.x, &dst.x, Some(src.lx)),
            y: stencils(&src.y, &dst.y, Some(src.ly)),
            z: stencils(&src.z, &dst.z, None),
        })
    }

    /// One scalar field of the source grid (grid order, `i + nx (j + ny k)`) on the target.
    pub fn apply(&self, field: &[f64]) -> Vec<f64> {
        let [sx, sy, sz] = self.src_dims;
        let [_, dy, dz] = self.dst_dims;
        assert_eq!(field.len(), sx * sy * sz, "a field of the source grid");
        let f = apply(field, &self.z, sz, sx * sy, 1);
        let f = apply(&f, &self.y, sy, sx, dz);
        apply(&f, &self.x, sx, 1, dy * dz)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::BoxMesh;

    fn grid(order: usize, e: [usize; 3]) -> CouplingGrid {
        let zb: Vec<f64> = (0..=e[2]).map(|k| 1.3 * (k as f64 / e[2] as f64).powf(1.3)).collect();
        BoxMesh::new(order, 1.7, 0.7, e[0], e[1], zb).coupling_grid()
    }

    fn sample(g: &CouplingGrid, f: impl Fn(f64, f64, f64) -> f64) -> Vec<f64> {
        let mut v = Vec::with_capacity(g.n_nodes());
        for &z in &g.z {
            for &y in &g.y {
                for &x in &g.x {
                    v.push(f(x, y, z));
                }
            }
        }
        v
    }

    /// A cubic in z is reproduced to round-off (a cubic in x or y is not periodic, so only
    /// the wall-bounded direction can be tested for exactness), and a grid onto itself is
    /// the identity.
    #[test]
    fn exact_for_cubics_in_z_and_at_shared_nodes() {
        let (src, dst) = (grid(5, [3, 2, 4]), grid(7, [3, 2, 4]));
        let f = |_: f64, _: f64, z: f64| 1.0 + z - 0.4 * z * z + 0.1 * z * z * z;
        let out = Regrid::new(&src, &dst).unwrap().apply(&sample(&src, f));
        let exact = sample(&dst, f);
        let err = out.iter().zip(&exact).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-12, "max error {err:e}");
        // onto itself: the identity
        let g = sample(&src, |x, y, z| (x * 3.0).sin() * (y * 9.0).cos() + z);
        let same = Regrid::new(&src, &src).unwrap().apply(&g);
        let err = same.iter().zip(&g).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-13, "identity error {err:e}");
    }

    /// A smooth periodic field, interpolated from grids of 2, 4 and 8 elements per direction
    /// (order 4) onto a fixed order-7 grid: the maximum error falls at the cubic rate,
    /// observed order 3.5–4.5 between successive doublings (the asymptotic 4 within the
    /// spread of a non-uniform GLL spacing).
    #[test]
    fn error_falls_at_fourth_order() {
        let f = |x: f64, y: f64, z: f64| {
            (2.0 * std::f64::consts::PI * x / 1.7).sin() * (2.0 * std::f64::consts::PI * y / 0.7).cos() * (1.0 + z).ln()
        };
        let dst = grid(7, [3, 3, 3]);
        let exact = sample(&dst, f);
        let errs: Vec<f64> = [2usize, 4, 8]
            .iter()
            .map(|&e| {
                let src = grid(4, [e, e, e]);
                let out = Regrid::new(&src, &dst).unwrap().apply(&sample(&src, f));
                out.iter().zip(&exact).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
            })
            .collect();
        for w in errs.windows(2) {
            let order = (w[0] / w[1]).log2();
            assert!((3.5..=4.5).contains(&order), "errors {errs:?}: order {order}");
        }
    }

    #[test]
    fn another_box_is_refused() {
        let src = grid(5, [3, 2, 4]);
        let dst = BoxMesh::new(5, 1.6, 0.7, 3, 2, vec![0.0, 0.5, 1.3]).coupling_grid();
        let e = Regrid::new(&src, &dst).unwrap_err().to_string();
        assert!(e.contains("fluid.initial.path") && e.contains("lx"), "{e}");
    }
}
