//! Collision laws (eqs. 24–35, 40, 41) integrated over one DEM step.
//!
//! The integrator (see `solver`) needs, per contact and step `[t_n, t_n+1]`, the impulse of the
//! contact force and the angular impulse of the contact torques, plus the instantaneous force
//! and torque at `t_n+1` for the next position update. The normal force
//! `−(k_c δ + η_n δ̇) n` (eq. 30) jumps at contact onset and release (the dashpot term), so a
//! point-sampled rule is only first order there. Here its impulse is integrated along the
//! step with `δ(t)` linear between the two ends:
//! * dashpot: `∫ η_n δ̇ 1[δ>0] dt = η_n (δ⁺_{n+1} − δ⁺_n)` — exact for any path;
//! * spring: `k_c ∫ δ⁺ dt` by the trapezoid rule, cut at the zero crossing.
//!
//! Both are second order, also across onset and release, which is what makes the measured
//! restitution converge at second order (VERIFICATION.md). The instantaneous normal force
//! for the next position update is evaluated after the velocity update
//! ([`ContactLaw::normal_force`]): with a predicted velocity instead, the dashpot of a
//! particle with many contacts goes unstable at t_c/Δt ≈ 10.
//!
//! The tangential force (eq. 35) gets the impulse `min(μ_c |J_n|, η_t |v_t| τ_c / (1 + h/2))`
//! opposite the slip `v_t` at the start of the step, where `τ_c` is the part of the step in
//! contact and `h = η_t τ_c Σ n_k/m_t,k` (n_k the contacts of each side, m_t,k its slip mass
//! m/(1 + m r²/I)): the viscous branch is the trapezoidal (Crank–Nicolson) update of the
//! slip, shared among the contacts of a particle, so that it stays stable in a dense bed where
//! the explicit η_t = η_n damping would exceed 2/Δt. The rolling torque (eq. 41) gets
//! `min(ϑ_r |J_n| r_ij, I_red |ω_Δ|)`, the cap being the regularisation of PHYSICS.md (rolling
//! friction never reverses ω_Δ within a step). Their instantaneous values for the next
//! position update are these impulses over Δt.

use crate::vec3::*;

/// Coefficients of the collision model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactLaw {
    pub k: f64,
    /// Damping ratio ζ = −ln e / √(π² + ln² e) for particle–particle and particle–wall, so that
    /// η_n = 2 ζ √(k m_eff) is eq. 32.
    pub zeta: f64,
    pub zeta_wall: f64,
    pub mu: f64,
    pub rolling: f64,
    pub tangential: bool,
    pub rolling_on: bool,
    pub rotation: bool,
}

/// Damping ratio of the linear spring–dashpot for restitution `e` (eq. 32).
pub fn damping_ratio(e: f64) -> f64 {
    let l = e.ln();
    -l / (std::f64::consts::PI.powi(2) + l * l).sqrt()
}

/// One side of a contact as seen by the particle `i` that gathers it.
#[derive(Debug, Clone, Copy)]
pub struct Body {
    /// Radius at the contact (0 for a wall).
    pub r: f64,
    pub m: f64,
    pub inertia: f64,
    /// Velocity and angular velocity at the start of the step.
    pub v_start: V3,
    pub w_start: V3,
    /// n_contacts / m_t (0 for a wall or a fixed particle): the share of the slip mobility.
    pub slip_mobility: f64,
}

/// What one contact gives to particle `i`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactSum {
    pub impulse: V3,
    pub ang_impulse: V3,
    pub force: V3,
    pub torque: V3,
    /// Largest overlap at the end of the step relative to the smaller diameter, and the number
    /// of touching contacts.
    pub max_overlap: f64,
    pub n_contacts: u32,
}

/// Parameters of one contact.
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    /// Centre-to-contact-partner vector from `i` at the start and end of the step (for a wall:
    /// the foot point of the centre on the wall).
    pub r0: V3,
    pub r1: V3,
    /// Sum of radii (for a wall: the radius of `i`).
    pub reach: f64,
    /// Reduced mass m_i m_j/(m_i + m_j) (wall: m_i), reduced inertia, rolling radius r_ij.
    pub m_eff: f64,
    pub i_red: f64,
    pub r_roll: f64,
    pub zeta: f64,
}

/// `∫ δ⁺ dt` over a step of length `dt` with δ linear between `d0` and `d1`, and the fraction
/// of the step in contact.
#[inline(always)]
fn overlap_integral(d0: f64, d1: f64, dt: f64) -> (f64, f64) {
    if d0 >= 0.0 && d1 >= 0.0 {
        (0.5 * (d0 + d1) * dt, 1.0)
    } else if d0 <= 0.0 && d1 <= 0.0 {
        (0.0, 0.0)
    } else {
        let p = d0.max(d1);
        let c = p / (d1 - d0).abs();
        (0.5 * p * c * dt, c)
    }
}

impl ContactLaw {
    /// Adds the contact of `i` with `j` over a step `dt` to `acc` (eqs. 24–35, 40, 41);
    /// returns the overlap at the end of the step (0 when apart).
    #[inline(always)]
    pub fn add(&self, pair: &Pair, i: &Body, j: &Body, dt: f64, acc: &mut ContactSum) -> f64 {
        let dist0 = norm(pair.r0);
        let dist1 = norm(pair.r1);
        let d0 = pair.reach - dist0;
        let d1 = pair.reach - dist1;
        if d0 <= 0.0 && d1 <= 0.0 {
            return 0.0;
        }
        let k = self.k;
        let eta = 2.0 * pair.zeta * (k * pair.m_eff).sqrt(); // eq. 32, η_t = η_n
        let n1 = scale(pair.r1, 1.0 / dist1); // eq. 25
        let nm = add(scale(pair.r0, 1.0 / dist0), n1);
        let nm = scale(nm, 1.0 / norm(nm));
        let (s, frac) = overlap_integral(d0, d1, dt);
        let jn = k * s + eta * (d1.max(0.0) - d0.max(0.0));
        let mut imp = scale(nm, -jn);
        let mut ang = [0.0; 3];
        if frac > 0.0 && (self.tangential || self.rolling_on) {
            // eq. 26 at the start of the step
            let rot = cross(add(scale(i.w_start, i.r), scale(j.w_start, j.r)), nm);
            let vij = add(sub(i.v_start, j.v_start), rot);
            let vt = axpy(vij, -dot(vij, nm), nm); // eq. 27
            let vt_n = norm(vt);
            if self.tangential && vt_n > 0.0 {
                let tau = frac * dt;
                let h = eta * tau * (i.slip_mobility + j.slip_mobility);
                let jt = (self.mu * jn.abs()).min(eta * vt_n * tau / (1.0 + 0.5 * h)); // eq. 35
                let jt_v = scale(vt, -jt / vt_n);
                imp = add(imp, jt_v);
                if self.rotation {
                    ang = add(ang, scale(cross(nm, jt_v), i.r)); // eq. 40
                }
            }
            if self.rolling_on {
                let wd = sub(i.w_start, j.w_start);
                let wd_n = norm(wd);
                if wd_n > 0.0 {
                    let lr = (self.rolling * jn.abs() * pair.r_roll).min(pair.i_red * wd_n); // eq. 41
                    ang = axpy(ang, -lr / wd_n, wd);
                }
            }
        }
        acc.impulse = add(acc.impulse, imp);
        acc.ang_impulse = add(acc.ang_impulse, ang);
        if d1 > 0.0 {
            acc.n_contacts += 1;
            if dt > 0.0 {
                // tangential and rolling for the next position update: their mean over the step
                acc.force = axpy(acc.force, 1.0 / dt, add(imp, scale(nm, jn)));
                acc.torque = axpy(acc.torque, 1.0 / dt, ang);
            }
        }
        d1.max(0.0)
    }

    /// Instantaneous normal force on `i` (eq. 30) at separation `r` (from `i` to its partner)
    /// and relative velocity `v_ij` = v_i − v_j; evaluated with the end-of-step velocities, which
    /// keeps the dashpot stable in dense packings.
    #[inline(always)]
    pub fn normal_force(&self, r: V3, reach: f64, m_eff: f64, zeta: f64, v_ij: V3) -> V3 {
        let dist = norm(r);
        let d = reach - dist;
        if d <= 0.0 {
            return [0.0; 3];
        }
        let n = scale(r, 1.0 / dist);
        let eta = 2.0 * zeta * (self.k * m_eff).sqrt();
        scale(n, -(self.k * d + eta * dot(v_ij, n)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlap_integral_is_exact_for_linear_overlap() {
        // δ(t) = −0.5 + t on [0, 1]: ∫ δ⁺ = ∫_{0.5}^{1} (t − 0.5) dt = 1/8, contact half the step.
        let (s, c) = overlap_integral(-0.5, 0.5, 1.0);
        assert!((s - 0.125).abs() < 1e-15 && (c - 0.5).abs() < 1e-15);
        let (s, c) = overlap_integral(0.2, -0.6, 2.0);
        // δ = 0.2 − 0.4 t, zero at t = 0.5: ∫ = 0.2·0.5/2 = 0.05, fraction 0.25.
        assert!((s - 0.05).abs() < 1e-15 && (c - 0.25).abs() < 1e-15);
        assert_eq!(overlap_integral(-0.1, -0.2, 1.0), (0.0, 0.0));
    }

    #[test]
    fn damping_ratio_gives_the_restitution_back() {
        for e in [0.05f64, 0.3, 0.7, 0.99] {
            let z = damping_ratio(e);
            let back = (-z * std::f64::consts::PI / (1.0 - z * z).sqrt()).exp();
            assert!((back - e).abs() < 1e-14, "{e}: {back}");
        }
        assert_eq!(damping_ratio(1.0), 0.0);
    }
}
