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
//! ([`ContactLaw::drift_force`]): with a predicted velocity instead, the dashpot of a
//! particle with many contacts goes unstable at t_c/Δt ≈ 10.
//!
//! The tangential force (eq. 35) gets the impulse `min(μ_c |J_n|, η_t |v_t| τ_c / (1 + h/2))`
//! opposite `v_t = v_tⁿ + ½ Δv_t,free`, the slip at the start of the step moved half way by
//! every other term of the step (normal contact impulses, body and hydrodynamic forces and
//! torque: the [`Body`] velocities, docs/physics.md D20), where `τ_c` is the part of the step
//! in contact and `h = η_t τ_c Σ n_k/m_t,k` (n_k the contacts of each side, m_t,k its slip
//! mass m/(1 + m r²/I)): the viscous branch is the trapezoidal (Crank–Nicolson) update of the
//! slip, J = −η_t τ_c (v_tⁿ + ½ Δv_t,free)/(1 + h/2), shared among the contacts of a
//! particle, so that it stays stable in a dense bed where the explicit η_t = η_n damping
//! would exceed 2/Δt, and a steady tangential load F slips at F/η_t exactly (with the start
//! slip alone it was (1 + h/2) F/η_t). η_t is eq. 32's η_n, not the matched one. The rolling torque (eq. 41) gets
//! `min(ϑ_r |J_n| r_ij, I_red |ω_Δ|)`, the cap being the regularisation of docs/physics.md (rolling
//! friction never reverses ω_Δ within a step). Their instantaneous values for the next
//! position update are these impulses over Δt.
//!
//! **Matched spring and dashpot.** For a contact in touch during whole steps, the scheme is a
//! linear two-step map of (δ, Δt δ̇) whose eigenvalues differ from the exact
//! `exp((−ζ ± i√(1−ζ²)) ω Δt)` by O(Δt²) — a damping exponent ζπ/√(1−ζ²) = 3.0 off by a few per
//! cent at e_n = 0.05, 10 steps per contact, is a 10 % error in e_n. [`Spring::matched`]
//! chooses the k and η the integrator uses so that the map's trace and determinant equal the
//! exact ones: the decay and the phase per step are then those of eq. 30 for any Δt, and the
//! contact constants differ from (k_c, eq. 32) by O(Δt²) (a few per cent at t_c/Δt = 10), so
//! the scheme still converges to the continuous model. This is the damped-oscillator form of
//! the frequency matching of Verlet (k' = 4 m sin²(ωΔt/2)/Δt², recovered for ζ = 0).
//!
//! **Onset.** The dashpot force jumps to η_n δ̇ at first touch. A pair apart at the end of a
//! step that will touch during the next one (free-flight prediction) contributes to the next
//! position update the force that moves it as the exact contact would over the part of the
//! step in touch, `(2/Δt²) ∫ (t_{n+1} − t) F(t) dt` ([`ContactLaw::drift_force`]); without it
//! the position lags by O(Δt² η_n δ̇/m) and the restitution at e_n = 0.05 and 10 steps per
//! contact varies by 9 % with the phase of the onset. Together: within 0.6 % for e_n ∈
//! [0.05, 0.99] at 10 steps per contact, every onset phase (VERIFICATION.md).

use crate::vec3::*;

/// Spring stiffness and dashpot coefficient of one contact, as the integrator uses them, and
/// the tangential dashpot η_t = η_n of eq. 32 (never matched: the slip update is
/// trapezoidal, its steady state exact with eq. 35's own coefficient).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Spring {
    pub k: f64,
    pub eta: f64,
    pub eta_t: f64,
}

impl Spring {
    /// eq. 30 with eq. 32: k_c and η_n = 2ζ√(k_c m_eff).
    pub fn exact(k: f64, m_eff: f64, zeta: f64) -> Self {
        let eta = 2.0 * zeta * (k * m_eff).sqrt();
        Self { k, eta, eta_t: eta }
    }

    /// The constants that make one step of the integrator map a contact's (δ, Δt δ̇) with
    /// the exact eigenvalues of eq. 30 (module doc). With K = k Δt²/m_eff and C = η Δt/m_eff,
    /// the map has trace 2 − K − C + C²/2 + KC/4 and determinant 1 − C + C²/2 − KC/4; equal
    /// to T = 2 e^{−ζωΔt} cos(ω_d Δt) and D = e^{−2ζωΔt} when
    /// `−C³ + 4C² + (T + D − 7) C + 4 − 4D = 0` and `K = 3 − 2C + C² − (T + D)`, solved by
    /// Newton from the exact C. Falls back to [`exact`](Self::exact) for Δt = 0 or when no
    /// root with 0 ≤ C < 2, 0 < K < 4 is found (fewer than ≈ 2 steps per contact).
    pub fn matched(k: f64, m_eff: f64, zeta: f64, dt: f64) -> Self {
        let exact = Self::exact(k, m_eff, zeta);
        let w = (k / m_eff).sqrt() * dt;
        if !(w > 0.0 && w.is_finite() && zeta < 1.0) {
            return exact;
        }
        let t = 2.0 * (-zeta * w).exp() * (w * (1.0 - zeta * zeta).sqrt()).cos();
        let d = (-2.0 * zeta * w).exp();
        let mut c = 2.0 * zeta * w;
        for _ in 0..50 {
            let f = -c * c * c + 4.0 * c * c + (t + d - 7.0) * c + 4.0 - 4.0 * d;
            let df = -3.0 * c * c + 8.0 * c + t + d - 7.0;
            let step = f / df;
            c -= step;
            if step.abs() <= 1e-15 * c.abs().max(1e-300) {
                break;
            }
        }
        let kk = 3.0 - 2.0 * c + c * c - (t + d);
        if !((0.0..2.0).contains(&c) && kk > 0.0 && kk < 4.0) {
            return exact;
        }
        Self { k: kk * m_eff / (dt * dt), eta: c * m_eff / dt, eta_t: exact.eta }
    }
}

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

/// One side of a contact as seen by the particle `i` that gathers it, for
/// [`ContactLaw::impulse`] (the Verlet scheme's law reads a [`Touch`]).
#[derive(Debug, Clone, Copy)]
pub struct Body {
    /// Radius at the contact (0 for a wall).
    pub r: f64,
    /// The velocity and angular velocity the tangential and rolling laws read: the impulse
    /// scheme's start-of-step values moved half way by the step's non-tangential terms (D20),
    /// the Verlet scheme's half-step values.
    pub v: V3,
    pub w: V3,
    /// n_contacts / m_t (0 for a wall or a fixed particle): the share of the slip mobility.
    pub slip_mobility: f64,
}

/// The contact sums of one particle over a step: impulse, and the force for the next
/// position update (tangential mean from the impulse pass, normal force from the force pass).
/// One cache line, so that the normal law alone touches one line per particle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(64))]
pub struct ContactSum {
    pub impulse: V3,
    pub force: V3,
    /// Largest overlap at the end of the step relative to the smaller diameter, and the number
    /// of touching contacts.
    pub max_overlap: f64,
    pub n_contacts: u32,
}

/// The angular part of [`ContactSum`]: angular impulse and torque for the next position update
/// (tangential and rolling terms only).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TurnSum {
    pub ang_impulse: V3,
    pub torque: V3,
}

/// What one contact gives over a step: the impulse on `i` (−impulse on `j`), the angular
/// impulses on both, and for a pair in touch at the end of the step the mean tangential and
/// rolling force on `i` and torques (the impulses over Δt) for the next position update.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PairImpulse {
    pub impulse: V3,
    pub ang_i: V3,
    pub ang_j: V3,
    pub force: V3,
    pub torque_i: V3,
    pub torque_j: V3,
}

impl TurnSum {
    /// Adds a contact as side `i`.
    #[inline(always)]
    pub fn add_i(&mut self, c: &PairImpulse) {
        self.ang_impulse = add(self.ang_impulse, c.ang_i);
        self.torque = add(self.torque, c.torque_i);
    }

    /// Adds a contact as side `j`.
    #[inline(always)]
    pub fn add_j(&mut self, c: &PairImpulse) {
        self.ang_impulse = add(self.ang_impulse, c.ang_j);
        self.torque = add(self.torque, c.torque_j);
    }
}

impl ContactSum {
    /// Adds a contact as side `i`; `TAN`: the law has tangential or rolling terms (else only
    /// the impulse is non-zero).
    #[inline(always)]
    pub fn add_i<const TAN: bool>(&mut self, c: &PairImpulse) {
        self.impulse = add(self.impulse, c.impulse);
        if TAN {
            self.force = add(self.force, c.force);
        }
    }

    /// Adds a contact as side `j`.
    #[inline(always)]
    pub fn add_j<const TAN: bool>(&mut self, c: &PairImpulse) {
        self.impulse = sub(self.impulse, c.impulse);
        if TAN {
            self.force = sub(self.force, c.force);
        }
    }

    /// Counts a contact touching at the end of the step with relative overlap `ov`.
    #[inline(always)]
    pub fn touch(&mut self, ov: f64) {
        self.n_contacts += 1;
        self.max_overlap = self.max_overlap.max(ov);
    }
}

/// The contact sums of one particle in the velocity-Verlet scheme: force and touching contacts
/// (32 bytes; the overlaps go to the step's sums directly).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ForceSum {
    pub force: V3,
    pub n_contacts: u32,
}

/// A touching contact of `i` as the velocity-Verlet force law reads it, at the half-step
/// velocities ([`ContactLaw::force`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Touch {
    /// Separation from `i` to its partner, |r| < `reach`, the sum of the radii (a wall: to the
    /// foot point of the centre, and `i`'s radius).
    pub r: V3,
    pub reach: f64,
    /// v_i − v_j.
    pub dv: V3,
    /// r_i ω_i + r_j ω_j: the rotational part of the contact-point velocity, eq. 26, before × n.
    pub ws: V3,
    /// ω_i − ω_j (eq. 41; read only with rolling).
    pub wd: V3,
    /// Sum of the two sides' slip mobilities n_contacts/m_t (see [`Body`]).
    pub mobility: f64,
    pub spring: Spring,
    /// I_red and the rolling radius r_ij (read only with rolling).
    pub i_red: f64,
    pub r_roll: f64,
}

/// What a touching contact gives in the velocity-Verlet scheme: the force on `i` (−force on
/// `j`), the collision torque per radius `n × F_t` (eq. 40: r_i times it on `i`, r_j times it
/// on `j`), the magnitude |F_n| of the normal force, and the overlap.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TouchForce {
    pub force: V3,
    pub turn: V3,
    pub f_n: f64,
    pub overlap: f64,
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
    /// Spring and dashpot for the reduced mass m_i m_j/(m_i + m_j) (wall or fixed partner:
    /// m_i), reduced inertia, rolling radius r_ij.
    pub spring: Spring,
    pub i_red: f64,
    pub r_roll: f64,
}

/// The slip velocity at the contact point (eqs. 26, 27) with normal `n`: `dv` = v_i − v_j
/// and `ws` = r_i ω_i + r_j ω_j. The rotational part `ws × n` is normal to n, so the normal
/// part removed is (v_i − v_j)·n.
#[inline(always)]
fn slip_velocity(dv: V3, ws: V3, n: V3) -> V3 {
    axpy(add(dv, cross(ws, n)), -dot(dv, n), n)
}

/// Eq. 35 as a coefficient g of the slip: the tangential impulse over a time τ in touch is
/// `−g v_t`, `g = min(μ J_n, η τ |v_t| / c) / |v_t|` with `c = 1 + h/2` the shared trapezoidal
/// slip update of the module doc; 0 without slip (|v_t|² = `vt2` = 0). One division.
#[inline(always)]
fn slip_coefficient(mu_jn: f64, eta_tau: f64, vt2: f64, c: f64) -> f64 {
    let vt_n = vt2.sqrt();
    let g = min(mu_jn * c, eta_tau * vt_n) / (vt_n * c);
    if vt2 > 0.0 { g } else { 0.0 }
}

/// Eq. 41 as a coefficient q of ω_Δ: the rolling impulse on `i` is `−q ω_Δ`,
/// `q = min(limit, cap |ω_Δ|) / |ω_Δ|` with `limit` = ϑ_r J_n r_ij and `cap` = I_red (the
/// regularisation of docs/physics.md; in force form J_n = |F_n| and `cap` = I_red/Δt, the torque
/// that stops ω_Δ within a step); 0 when |ω_Δ|² = `wd2` = 0.
#[inline(always)]
fn rolling_coefficient(limit: f64, cap: f64, wd2: f64) -> f64 {
    let wd_n = wd2.sqrt();
    let q = min(limit, cap * wd_n) / wd_n;
    if wd2 > 0.0 { q } else { 0.0 }
}

/// Magnitude of the normal force of eq. 30 along −n: overlap `d`, approach rate `u` = δ̇.
#[inline(always)]
fn normal_force(d: f64, u: f64, s: Spring) -> f64 {
    s.k * d + s.eta * u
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
    /// The contact of `i` with `j` over a step `dt` (eqs. 24–35, 40, 41); `None` when apart
    /// over the whole step. The torques on `j` follow from those on `i`: the tangential one
    /// with `j`'s radius (contact point −r_j n, force −F_t), the rolling one reversed. `TAN`
    /// must be `self.tangential || self.rolling_on` (the normal law alone needs no bodies).
    #[inline(always)]
    pub fn impulse<const TAN: bool>(
        &self,
        pair: &Pair,
        bodies: impl FnOnce() -> (Body, Body),
        dt: f64,
    ) -> Option<PairImpulse> {
        let dist0 = norm(pair.r0);
        let dist1 = norm(pair.r1);
        let d0 = pair.reach - dist0;
        let d1 = pair.reach - dist1;
        if d0 <= 0.0 && d1 <= 0.0 {
            return None;
        }
        let Spring { k, eta, eta_t } = pair.spring; // eq. 32
        let n1 = scale(pair.r1, 1.0 / dist1); // eq. 25
        let nm = add(scale(pair.r0, 1.0 / dist0), n1);
        let nm = scale(nm, 1.0 / norm(nm));
        let (s, frac) = overlap_integral(d0, d1, dt);
        let jn = k * s + eta * (d1.max(0.0) - d0.max(0.0));
        let mut c = PairImpulse { impulse: scale(nm, -jn), ..Default::default() };
        if TAN && frac > 0.0 {
            let (i, j) = bodies();
            let roll = || (pair.i_red, pair.r_roll);
            let (jt, ang_i, ang_j) = self.turn_impulses(nm, &i, &j, jn.abs(), eta_t, frac * dt, roll);
            if let Some(jt) = jt {
                c.impulse = add(c.impulse, jt);
            }
            (c.ang_i, c.ang_j) = (ang_i, ang_j);
        }
        if TAN && d1 > 0.0 && dt > 0.0 {
            // tangential and rolling for the next position update: their mean over the step
            c.force = scale(axpy(c.impulse, jn, nm), 1.0 / dt);
            c.torque_i = scale(c.ang_i, 1.0 / dt);
            c.torque_j = scale(c.ang_j, 1.0 / dt);
        }
        Some(c)
    }

    /// The instantaneous contact force of a touching pair `c` for the velocity-Verlet scheme
    /// (bodies at the half step): normal eq. 30, tangential eq. 35 with the slip shared among
    /// the contacts as in [`ContactLaw::impulse`] (h = η_t Δt Σ n_k/m_t,k), the collision
    /// torque of eq. 40 per radius. `TAN` as for [`ContactLaw::impulse`]; the rolling torque
    /// is [`ContactLaw::rolling_torque`], for the laws that have it.
    #[inline(always)]
    pub fn force<const TAN: bool>(&self, c: &Touch, dt: f64) -> TouchForce {
        let dist = dot(c.r, c.r).sqrt();
        let n = scale(c.r, 1.0 / dist);
        let d = c.reach - dist;
        let u = dot(c.dv, n);
        let f_n = normal_force(d, u, c.spring);
        let mut out = TouchForce { force: scale(n, -f_n), turn: [0.0; 3], f_n: f_n.abs(), overlap: d };
        if TAN {
            let vt = slip_velocity(c.dv, c.ws, n);
            let h_half = 0.5 * c.spring.eta_t * dt * c.mobility;
            let g = slip_coefficient(self.mu * out.f_n, c.spring.eta_t, dot(vt, vt), 1.0 + h_half);
            let ft = scale(vt, if self.tangential { -g } else { 0.0 });
            out.force = add(out.force, ft);
            if self.rotation {
                out.turn = cross(n, ft); // eq. 40
            }
        }
        out
    }

    /// The rolling torque on `i` (eq. 41, its opposite on `j`) of a touching pair `c` with
    /// normal force `f_n` in magnitude, capped at the `I_red |ω_Δ|/Δt` that stops ω_Δ within a
    /// step (`inv_dt` = 1/Δt).
    #[inline(always)]
    pub fn rolling_torque(&self, c: &Touch, f_n: f64, inv_dt: f64) -> V3 {
        scale(c.wd, -rolling_coefficient(self.rolling * f_n * c.r_roll, c.i_red * inv_dt, dot(c.wd, c.wd)))
    }

    /// The tangential impulse on `i` (eq. 35; `None` without tangential friction or slip) and
    /// the angular impulses on `i` and `j` (eqs. 40, 41) of a contact with normal `n` (from
    /// `i` to `j`) in touch for `tau` under a normal impulse of magnitude `jn`, with the slip
    /// at the bodies' velocities (eqs. 26, 27) and the shared trapezoidal slip update of the
    /// module doc; `roll` gives I_red and the rolling radius r_ij.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn turn_impulses(
        &self,
        n: V3,
        i: &Body,
        j: &Body,
        jn: f64,
        eta: f64,
        tau: f64,
        roll: impl FnOnce() -> (f64, f64),
    ) -> (Option<V3>, V3, V3) {
        let (mut jt_v, mut ang_i, mut ang_j) = (None, [0.0; 3], [0.0; 3]);
        let vt = slip_velocity(sub(i.v, j.v), add(scale(i.w, i.r), scale(j.w, j.r)), n);
        let vt2 = dot(vt, vt);
        if self.tangential && vt2 > 0.0 {
            let c = 1.0 + 0.5 * eta * tau * (i.slip_mobility + j.slip_mobility);
            let jt = scale(vt, -slip_coefficient(self.mu * jn, eta * tau, vt2, c)); // eq. 35
            if self.rotation {
                let t = cross(n, jt); // eq. 40
                (ang_i, ang_j) = (scale(t, i.r), scale(t, j.r));
            }
            jt_v = Some(jt);
        }
        if self.rolling_on {
            let wd = sub(i.w, j.w);
            let wd2 = dot(wd, wd);
            if wd2 > 0.0 {
                let (i_red, r_roll) = roll();
                let q = rolling_coefficient(self.rolling * jn * r_roll, i_red, wd2); // eq. 41
                ang_i = axpy(ang_i, -q, wd);
                ang_j = axpy(ang_j, q, wd);
            }
        }
        (jt_v, ang_i, ang_j)
    }

    /// Normal force on `i` (eq. 30) for the next position update, at separation `r` (from
    /// `i` to its partner, `dist` = |r|) and relative velocity `v_ij` = v_i − v_j, evaluated with the
    /// end-of-step velocities (which keeps the dashpot stable in dense packings). A pair apart
    /// but closing so fast that it touches within the next step `dt` gets the onset force of
    /// the module doc: with approach speed u, gap g and s = dt − g/u the time in touch,
    /// `(2/dt²) ∫₀ˢ (s − σ)(k u σ + η u) dσ = (2/dt²)(k u s³/6 + η u s²/2)`.
    #[inline(always)]
    pub fn drift_force(&self, r: V3, dist: f64, reach: f64, s: Spring, v_ij: V3, dt: f64) -> V3 {
        let d = reach - dist;
        let n = scale(r, 1.0 / dist);
        let u = dot(v_ij, n);
        if d > 0.0 {
            return scale(n, -normal_force(d, u, s));
        }
        if u <= 0.0 || -d >= u * dt {
            return [0.0; 3];
        }
        let t = dt + d / u;
        scale(n, -(2.0 / (dt * dt)) * u * t * t * (s.k * t / 6.0 + 0.5 * s.eta))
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

    #[test]
    fn matched_spring_gives_the_exact_eigenvalues_per_step() {
        // the in-contact map of (δ, Δt δ̇) (module doc) with the matched constants
        let map = |s: Spring, m: f64, dt: f64| {
            let (kk, c) = (s.k * dt * dt / m, s.eta * dt / m);
            let tr = 2.0 - kk - c + 0.5 * c * c + 0.25 * kk * c;
            let det = 1.0 - c + 0.5 * c * c - 0.25 * kk * c;
            (tr, det)
        };
        for e in [0.05f64, 0.3, 0.7, 0.99] {
            let z = damping_ratio(e);
            for steps in [10.0, 20.0, 80.0] {
                let (k, m) = (3.0e3f64, 0.7);
                let w = (k / m).sqrt();
                let dt = std::f64::consts::PI / (w * (1.0 - z * z).sqrt()) / steps;
                let s = Spring::matched(k, m, z, dt);
                let (tr, det) = map(s, m, dt);
                let tr_exact = 2.0 * (-z * w * dt).exp() * (w * dt * (1.0 - z * z).sqrt()).cos();
                let det_exact = (-2.0 * z * w * dt).exp();
                assert!((tr - tr_exact).abs() < 1e-13 && (det - det_exact).abs() < 1e-13, "{e} {steps}");
                // an O(Δt²) change of eq. 30–32's constants
                let ex = Spring::exact(k, m, z);
                assert!((s.k / ex.k - 1.0).abs() < 2.0 / steps / steps * 10.0, "{e} {steps}: {s:?} {ex:?}");
            }
        }
        // ζ = 0: Verlet's frequency matching k' = 4 m sin²(ωΔt/2)/Δt²
        let (k, m, dt) = (2.0f64, 0.5, 0.3);
        let s = Spring::matched(k, m, 0.0, dt);
        let verlet = 4.0 * m * (0.5 * (k / m).sqrt() * dt).sin().powi(2) / (dt * dt);
        assert!((s.k - verlet).abs() < 1e-13 && s.eta == 0.0, "{s:?} vs {verlet}");
        assert_eq!(Spring::matched(k, m, 0.3, 0.0), Spring::exact(k, m, 0.3));
    }

    #[test]
    fn drift_force_includes_the_onset_within_the_next_step() {
        let law = ContactLaw {
            k: 1.0,
            zeta: 0.0,
            zeta_wall: 0.0,
            mu: 0.0,
            rolling: 0.0,
            tangential: false,
            rolling_on: false,
            rotation: false,
        };
        let s = Spring { k: 2.0, eta: 3.0, eta_t: 3.0 };
        // gap 0.1, closing at u = 1, dt = 0.4: in touch for t = 0.3 of the step
        let f = law.drift_force([1.1, 0.0, 0.0], 1.1, 1.0, s, [1.0, 0.0, 0.0], 0.4);
        let t: f64 = 0.3;
        let expect = -(2.0 / 0.16) * (2.0 * t.powi(3) / 6.0 + 3.0 * t * t / 2.0);
        assert!((f[0] - expect).abs() < 1e-13 && f[1] == 0.0 && f[2] == 0.0, "{f:?} vs {expect}");
        // apart, opening, or too far to touch within the step: nothing
        assert_eq!(law.drift_force([1.1, 0.0, 0.0], 1.1, 1.0, s, [-1.0, 0.0, 0.0], 0.4), [0.0; 3]);
        assert_eq!(law.drift_force([1.5, 0.0, 0.0], 1.5, 1.0, s, [1.0, 0.0, 0.0], 0.4), [0.0; 3]);
        // in touch: eq. 30
        let f = law.drift_force([0.9, 0.0, 0.0], 0.9, 1.0, s, [0.5, 0.0, 0.0], 0.4);
        assert!((f[0] + (2.0 * 0.1 + 3.0 * 0.5)).abs() < 1e-13);
    }
}
