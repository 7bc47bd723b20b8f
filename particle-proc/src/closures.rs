//! Hydrodynamic closures of docs/physics.md (eqs. 9–20, 36–39, Table 1), written so that every
//! one is finite at Re_p → 0, δ < 0 and Re_r ≥ 100.

use crate::params::DragLaw;
use std::f64::consts::PI;

/// Clipped non-dimensional gap δ' = max(δ/d_p, 0) (docs/physics.md: δ < 0 ⇒ δ' = 0).
#[inline]
pub fn gap(delta: f64, d: f64) -> f64 {
    if delta > 0.0 { delta / d } else { 0.0 }
}

/// Finite-Re factor of eq. 10: 1 + 0.15 Re^0.687 + 0.42/(1 + 42500 Re^−1.16), the last term
/// written as 0.42 Re^1.16/(Re^1.16 + 42500) so that it is finite at Re → 0.
#[inline]
pub fn re_factor_d1(re: f64) -> f64 {
    let r116 = re.powf(1.16);
    1.0 + 0.15 * re.powf(0.687) + 0.42 * r116 / (r116 + 42500.0)
}

/// Volume-fraction factor of eq. 10. The second branch is the first one at φ = 0.2,
/// (1 − 0.4)/0.8³ = 1.171875, which the paper rounds to 1.172; the unrounded value keeps Φ
/// continuous.
#[inline]
pub fn phi_factor(phi: f64) -> f64 {
    let p = phi.clamp(0.0, 0.2);
    (1.0 - 2.0 * p) / (1.0 - p).powi(3)
}

/// α_D, β_D of eqs. 14–15 (eq. 15 as corrected in docs/physics.md).
#[inline]
pub fn zeng_alpha_beta(dp: f64) -> (f64, f64) {
    let a = 0.15 - 0.046 * (1.0 - 0.16 * dp * dp) * (-0.7 * dp).exp();
    let b = 0.687 + 0.066 * (1.0 - 0.76 * dp * dp) * (-dp.powf(0.9)).exp();
    (a, b)
}

/// Drag factor f such that F_d = 3π d_p (u − v)/Re_τ · f (eqs. 9, 12–13 in the Re_p → 0-safe
/// form of docs/physics.md). `dp` is the clipped gap δ'.
#[inline]
pub fn drag_factor(law: DragLaw, re: f64, phi: f64, dp: f64) -> f64 {
    match law {
        DragLaw::Stokes => 1.0,
        DragLaw::SchillerNaumann => 1.0 + 0.15 * re.powf(0.687),
        DragLaw::D1 => phi_factor(phi) * re_factor_d1(re),
        DragLaw::D2 => {
            let wall = 1.0 + 0.138 * (-2.0 * dp).exp() + 9.0 / (16.0 * (1.0 + 2.0 * dp));
            let (a, b) = zeng_alpha_beta(dp);
            wall * (1.0 + a * re.powf(b))
        }
    }
}

/// Lift coefficient C_L of eqs. 17–20; → 3.663/0.1173^0.22 = 5.87 at Re_p → 0, δ' = 0.
#[inline]
pub fn lift_coefficient(re: f64, dp: f64) -> f64 {
    let alpha = -(-0.3 + 0.025 * re).exp();
    let beta = 0.8 + 0.01 * re;
    let lambda = (1.0 - (-dp).exp()) * (re / 250.0).powf(2.5);
    let dpb = if dp > 0.0 { dp.powf(beta) } else { 0.0 };
    3.663 / (re * re + 0.1173).powf(0.22)
        * (-0.5 * dp * (re / 250.0).powf(4.0 / 3.0)).exp()
        * ((alpha * dpb).exp() - lambda)
}

/// Hydrodynamic torque (eqs. 36–39, Table 1) for relative rotation `w_rel` = Ω/2 − ω_p.
/// Returns the torque and whether Re_r ≥ 100 (the last row of Table 1 is held there).
/// The Re_r < 1 row is written as the Stokes torque π d³ ω_rel/Re_τ (finite at ω_rel → 0).
#[inline]
pub fn hydro_torque(w_rel: [f64; 3], d: f64, beta: f64, re_tau: f64) -> ([f64; 3], bool) {
    let w = (w_rel[0] * w_rel[0] + w_rel[1] * w_rel[1] + w_rel[2] * w_rel[2]).sqrt();
    let re_r = d * d * w * re_tau / 4.0; // eq. 39
    let stokes = PI * d * d * d / re_tau;
    if re_r < 1.0 {
        return (w_rel.map(|c| stokes * c), false);
    }
    let (c1, c2, c3) = if re_r < 10.0 {
        (0.0, 16.0 * PI, 0.0418)
    } else if re_r < 20.0 {
        (5.32, 37.2, 0.0)
    } else if re_r < 50.0 {
        (6.44, 32.2, 0.0)
    } else {
        (6.45, 32.1, 0.0)
    };
    let ct = c1 / re_r.sqrt() + c2 / re_r + c3 * re_r; // eq. 38
    let ip = PI / 60.0 * beta * d.powi(5);
    let s = ip * 60.0 / (64.0 * PI) / beta * ct * w; // eq. 36
    (w_rel.map(|c| s * c), re_r >= 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_are_finite_and_match_the_formulas() {
        // Re_p → 0: every drag law tends to Stokes times its wall/φ factor.
        assert_eq!(drag_factor(DragLaw::SchillerNaumann, 0.0, 0.0, 0.0), 1.0);
        assert_eq!(drag_factor(DragLaw::D1, 0.0, 0.0, 0.0), 1.0);
        // D2 at δ' = 0: 1 + 0.138 + 9/16 (eq. 13).
        assert!((drag_factor(DragLaw::D2, 0.0, 0.0, gap(-0.3, 1.0)) - (1.138 + 0.5625)).abs() < 1e-15);
        // Far from the bed D2 becomes Schiller–Naumann (α_D → 0.15, β_D → 0.687; the wall term
        // 9/(16(1 + 2δ')) decays like 1/δ', hence 1e-5 at δ' = 1e6).
        let far = drag_factor(DragLaw::D2, 50.0, 0.0, 1e6);
        assert!((far / drag_factor(DragLaw::SchillerNaumann, 50.0, 0.0, 0.0) - 1.0).abs() < 1e-5);
        // C_L(Re → 0, δ' = 0) = 3.663/0.1173^0.22 = 5.87 (docs/physics.md).
        assert!((lift_coefficient(0.0, 0.0) - 3.663 / 0.1173f64.powf(0.22)).abs() < 1e-12);
        assert!((lift_coefficient(0.0, 0.0) - 5.87).abs() < 5e-3);
        assert!(lift_coefficient(1e-300, gap(-1.0, 1.0)).is_finite());
        // Torque: Stokes at ω → 0, finite and Table-1-held at Re_r ≥ 100.
        let (t, held) = hydro_torque([1e-300, 0.0, 0.0], 0.025, 1.57, 180.0);
        assert!(t[0].is_finite() && !held);
        let (t, held) = hydro_torque([1e6, 0.0, 0.0], 0.025, 1.57, 180.0);
        assert!(t[0].is_finite() && held);
    }

    #[test]
    fn values_at_fixed_points() {
        // Eq. 10 at Re_p = 100, φ = 0.1: (0.8/0.729)(1 + 0.15·100^0.687 + 0.42/(1 + 42500·100^−1.16)).
        let re: f64 = 100.0;
        let expect = 0.8 / 0.729 * (1.0 + 0.15 * re.powf(0.687) + 0.42 / (1.0 + 42500.0 * re.powf(-1.16)));
        assert!((drag_factor(DragLaw::D1, re, 0.1, 0.0) / expect - 1.0).abs() < 1e-14);
        // Eq. 15 corrected, δ' = 1: β_D = 0.687 + 0.066·0.24·e^−1.
        let (a, b) = zeng_alpha_beta(1.0);
        assert!((b - (0.687 + 0.066 * 0.24 * (-1.0f64).exp())).abs() < 1e-15);
        assert!((a - (0.15 - 0.046 * 0.84 * (-0.7f64).exp())).abs() < 1e-15);
        // Table 1, 10 ≤ Re_r < 20 row at Re_r = 16: C_t = 5.32/4 + 37.2/16.
        let (d, re_tau) = (0.025, 180.0);
        let w = 16.0 * 4.0 / (d * d * re_tau);
        let (t, _) = hydro_torque([0.0, 0.0, w], d, 1.57, re_tau);
        let ip = PI / 60.0 * 1.57 * d.powi(5);
        let expect = ip * 60.0 / (64.0 * PI) / 1.57 * (5.32 / 4.0 + 37.2 / 16.0) * w * w;
        assert!((t[2] / expect - 1.0).abs() < 1e-14);
    }

    #[test]
    fn continuous_where_the_formulas_are() {
        // Φ at φ = 0.2 ± ε (eq. 10): the two branches meet.
        let eps = 1e-9;
        let (lo, hi) = (drag_factor(DragLaw::D1, 5.0, 0.2 - eps, 0.0), drag_factor(DragLaw::D1, 5.0, 0.2 + eps, 0.0));
        assert!((lo - hi).abs() < 1e-8, "{lo} vs {hi}");
        assert!((phi_factor(0.2 + eps) - 1.172).abs() < 2e-4);
        // Re_r < 1 Stokes branch joins the 1 ≤ Re_r < 10 row up to its C_t3 term.
        let (d, re_tau) = (0.025, 180.0);
        let w1 = 4.0 / (d * d * re_tau);
        let (a, _) = hydro_torque([w1 * (1.0 - eps), 0.0, 0.0], d, 1.57, re_tau);
        let (b, _) = hydro_torque([w1 * (1.0 + eps), 0.0, 0.0], d, 1.57, re_tau);
        let ip = PI / 60.0 * 1.57 * d.powi(5);
        let c3_part = ip * 60.0 / (64.0 * PI) / 1.57 * 0.0418 * w1 * w1;
        // the Stokes part changes by 2ε relative across the jump
        assert!(((b[0] - a[0]) - c3_part).abs() < 1e-6 * c3_part.abs() + 4.0 * eps * a[0].abs());
        // δ → 0⁺ joins δ < 0 for D2 and lift.
        let re = 3.0;
        assert!(
            (drag_factor(DragLaw::D2, re, 0.0, gap(1e-12, 1.0)) - drag_factor(DragLaw::D2, re, 0.0, 0.0)).abs() < 1e-10
        );
        assert!((lift_coefficient(re, gap(1e-12, 1.0)) - lift_coefficient(re, 0.0)).abs() < 1e-8);
    }
}
