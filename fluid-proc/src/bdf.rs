//! BDFk/EXTk coefficients for variable step sizes (docs/physics.md, "Time": k = 1…3).
//!
//! BDF: ∂u/∂t(t_{n+1}) ≈ Σ_{j=0..k} c_j u(t_{n+1−j}), the derivative of the Lagrange
//! interpolant through the k + 1 newest times. EXT: u(t_{n+1}) ≈ Σ_{j=0..k−1} e_j u(t_{n−j}),
//! the extrapolation of the interpolant through the k previous times. For a constant step
//! these are the classical BDF3 (11/6, −3, 3/2, −1/3)/Δt and EXT3 (3, −3, 1).

/// `c_j = ℓ_j'(τ_0)` for the nodes `tau` (`tau[0]` = the new time).
pub fn bdf(tau: &[f64]) -> Vec<f64> {
    let n = tau.len();
    let s: Vec<f64> = tau.iter().map(|t| t - tau[0]).collect();
    (0..n)
        .map(|j| {
            if j == 0 {
                (1..n).map(|m| 1.0 / (s[0] - s[m])).sum()
            } else {
                let mut v = 1.0 / (s[j] - s[0]);
                for m in 1..n {
                    if m != j {
                        v *= (s[0] - s[m]) / (s[j] - s[m]);
                    }
                }
                v
            }
        })
        .collect()
}

/// `e_j = ℓ_j(t)` for the nodes `tau` (the previous times, newest first).
pub fn ext(tau: &[f64], t: f64) -> Vec<f64> {
    let n = tau.len();
    (0..n).map(|j| (0..n).filter(|&m| m != j).map(|m| (t - tau[m]) / (tau[j] - tau[m])).product()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_step_gives_the_classical_coefficients() {
        let dt = 0.1;
        let c = bdf(&[0.3, 0.2, 0.1, 0.0]);
        for (a, b) in c.iter().zip([11.0 / 6.0, -3.0, 1.5, -1.0 / 3.0]) {
            assert!((a * dt - b).abs() < 1e-12, "{c:?}");
        }
        let e = ext(&[0.2, 0.1, 0.0], 0.3);
        for (a, b) in e.iter().zip([3.0, -3.0, 1.0]) {
            assert!((a - b).abs() < 1e-12, "{e:?}");
        }
    }

    /// Variable steps: BDF3/EXT3 are exact for cubics/quadratics (1e-10: round-off of
    /// coefficients of size 1/Δt ~ 10²).
    #[test]
    fn variable_steps_are_exact_for_polynomials() {
        let tau = [1.0, 0.93, 0.81, 0.7];
        let f = |t: f64| 2.0 - t + 3.0 * t * t - 0.5 * t.powi(3);
        let df = |t: f64| -1.0 + 6.0 * t - 1.5 * t * t;
        let c = bdf(&tau);
        let d: f64 = c.iter().zip(&tau).map(|(c, t)| c * f(*t)).sum();
        assert!((d - df(1.0)).abs() < 1e-10);
        let e = ext(&tau[1..], 1.0);
        let g = |t: f64| 1.0 + t - 2.0 * t * t;
        let x: f64 = e.iter().zip(&tau[1..]).map(|(e, t)| e * g(*t)).sum();
        assert!((x - g(1.0)).abs() < 1e-12);
    }
}
