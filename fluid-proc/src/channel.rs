//! Turbulent-channel statistics (docs/validation.md, "turbulent channel, Re_τ = 180"): plane
//! (x–y) and time averages of u, v, w and their second moments at every z node, compared
//! in wall units with Moser, Kim & Mansour (1999).

use crate::reference::mkm180;
use crate::solver::FluidSolver;

/// Running sums of plane averages per z node.
#[derive(Debug, Clone, Default)]
pub struct ChannelStats {
    pub samples: usize,
    /// Σ over samples of the plane means of u, v, w, uu, vv, ww, uw per z node.
    sums: Vec<[f64; 7]>,
    /// Σ of the bottom-wall shear stress.
    tau_w: f64,
}

/// Mean profiles per z node: z, U, u_rms, v_rms, w_rms, −⟨u'w'⟩.
#[derive(Debug, Clone)]
pub struct Profiles {
    pub z: Vec<f64>,
    pub u: Vec<f64>,
    pub urms: Vec<f64>,
    pub vrms: Vec<f64>,
    pub wrms: Vec<f64>,
    pub uw: Vec<f64>,
    /// Mean bottom-wall shear stress and u_τ = √τ_w.
    pub tau_w: f64,
}

impl ChannelStats {
    pub fn sample(&mut self, s: &FluidSolver) {
        let [nx, ny, nz] = s.ops.mesh.dims();
        let ax = &s.ops.mesh.axes;
        let area = ax[0].length() * ax[1].length();
        if self.sums.is_empty() {
            self.sums = vec![[0.0; 7]; nz];
        }
        let u = &s.state.u;
        for k in 0..nz {
            let mut acc = [0.0; 7];
            for j in 0..ny {
                for i in 0..nx {
                    let q = i + nx * (j + ny * k);
                    let w = ax[0].weights[i] * ax[1].weights[j] / area;
                    let (a, b, c) = (u[0][q], u[1][q], u[2][q]);
                    for (t, v) in acc.iter_mut().zip([a, b, c, a * a, b * b, c * c, a * c]) {
                        *t += w * v;
                    }
                }
            }
            for (t, v) in self.sums[k].iter_mut().zip(acc) {
                *t += v;
            }
        }
        self.tau_w += s.wall_shear();
        self.samples += 1;
    }

    pub fn profiles(&self, s: &FluidSolver) -> Profiles {
        let n = self.samples.max(1) as f64;
        let m: Vec<[f64; 7]> = self.sums.iter().map(|r| r.map(|v| v / n)).collect();
        let var = |k: usize, a: usize, b: usize, c: usize| (m[k][c] - m[k][a] * m[k][b]).max(0.0).sqrt();
        let nz = m.len();
        Profiles {
            z: s.ops.mesh.axes[2].nodes.clone(),
            u: (0..nz).map(|k| m[k][0]).collect(),
            urms: (0..nz).map(|k| var(k, 0, 0, 3)).collect(),
            vrms: (0..nz).map(|k| var(k, 1, 1, 4)).collect(),
            wrms: (0..nz).map(|k| var(k, 2, 2, 5)).collect(),
            uw: (0..nz).map(|k| -(m[k][6] - m[k][0] * m[k][2])).collect(),
            tau_w: self.tau_w / n,
        }
    }
}

/// MKM value of column `col` (2 = U⁺, 3 = u_rms⁺, 4 = v_rms⁺ (wall-normal), 5 = w_rms⁺
/// (spanwise)) at y⁺ by linear interpolation; None beyond the centreline.
pub fn mkm_at(yplus: f64, col: usize) -> Option<f64> {
    let t = mkm180();
    let i = t.windows(2).position(|w| w[0][1] <= yplus && yplus <= w[1][1])?;
    let (a, b) = (&t[i], &t[i + 1]);
    let s = (yplus - a[1]) / (b[1] - a[1]);
    Some(a[col] + s * (b[col] - a[col]))
}
