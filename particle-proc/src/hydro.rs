//! Hydrodynamic forces and torque on one particle (eqs. 8–22, 36–39), each switchable, from the
//! fluid quantities at its centre.
//!
//! Added mass is implicit (docs/physics.md): the particle's inertia is (β + C_m) V_p and only the
//! explicit part C_m V_p Du/Dt is a force here; the fluid gets C_m V_p (Du/Dt − dv/dt) with
//! the actual dv/dt of the step (see `solver`).

use crate::closures::{drag_factor, gap, hydro_torque, lift_coefficient};
use crate::params::{Model, volume};
use crate::vec3::*;
use std::f64::consts::PI;

/// Added-mass coefficient C_m (eq. 21).
pub const C_M: f64 = 0.5;

/// Fluid quantities at a particle centre (zero where the model does not need them).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    pub u: V3,
    /// ∇p without G (the model adds G, eq. 8 note).
    pub grad_p: V3,
    pub omega: V3,
    pub du_dt: V3,
    pub phi: f64,
    /// Distance of the particle bottom above the bed surface (may be negative).
    pub delta: f64,
}

/// The hydrodynamic part of eqs. 6–7 for one particle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HydroForce {
    /// F_un + F_d + F_l + C_m V_p Du/Dt.
    pub force: V3,
    /// F_d + F_l + C_m V_p Du/Dt: what is fed back to the fluid (eq. 44) apart from the
    /// −C_m V_p dv/dt part of F_am.
    pub feedback: V3,
    pub torque: V3,
    /// Re_r ≥ 100: Table 1's last row was held (docs/physics.md note).
    pub torque_held: bool,
}

/// Evaluates the enabled hydrodynamic terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hydro {
    pub model: Model,
    pub re_tau: f64,
    /// Imposed mean pressure gradient G.
    pub g: V3,
}

impl Hydro {
    pub fn force(&self, s: &Sample, v: V3, w: V3, d: f64, beta: f64) -> HydroForce {
        let m = &self.model;
        let vp = volume(d);
        let mut out = HydroForce::default();
        let rel = sub(s.u, v);
        let rel_n = norm(rel);
        let re = self.re_tau * rel_n * d; // eq. 11
        let dp = gap(s.delta, d);
        if m.undisturbed {
            out.force = add(out.force, scale(sub(self.g, s.grad_p), vp)); // eq. 8
        }
        if let Some(law) = m.drag {
            let f = scale(rel, 3.0 * PI * d / self.re_tau * drag_factor(law, re, s.phi, dp)); // eqs. 9, 12
            out.force = add(out.force, f);
            out.feedback = add(out.feedback, f);
        }
        if m.lift {
            let cl = lift_coefficient(re, dp);
            let f = scale(cross(rel, s.omega), PI / 8.0 * cl * d * d * (dp * d + 0.5 * d)); // eq. 16
            out.force = add(out.force, f);
            out.feedback = add(out.feedback, f);
        }
        if m.added_mass {
            let f = scale(s.du_dt, C_M * vp); // eq. 21, explicit part
            out.force = add(out.force, f);
            out.feedback = add(out.feedback, f);
        }
        if m.hydro_torque {
            let w_rel = sub(scale(s.omega, 0.5), w); // eq. 37
            let (t, held) = hydro_torque(w_rel, d, beta, self.re_tau);
            out.torque = t;
            out.torque_held = held;
        }
        out
    }
}
