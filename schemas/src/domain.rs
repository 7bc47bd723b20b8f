//! The scene's `[domain]`: the box, Re_τ and the driving, one source of truth that both
//! solvers read (docs/physics.md, "Parameters and derived numbers").

use crate::ParamError;
use crate::error::check;
use serde::{Deserialize, Serialize};

/// How the flow is driven.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum Forcing {
    /// Constant mean pressure gradient G (the paper: G = (1, 0, 0)), a body force.
    PressureGradient { g: [f64; 3] },
    /// Constant flow rate: G_x adjusts every step so that the bulk velocity
    /// (1/V) ∫ u dV equals `bulk_velocity`.
    FlowRate { bulk_velocity: f64 },
}

impl Forcing {
    /// The constant G of a pressure-gradient forcing (`None` for a constant flow rate).
    pub fn constant_gradient(&self) -> Option<[f64; 3]> {
        match self {
            Forcing::PressureGradient { g } => Some(*g),
            Forcing::FlowRate { .. } => None,
        }
    }
}

/// The box, periodic in x and y with walls at z = 0 and z = `lz`; Re_τ (ν = 1/Re_τ); the
/// driving. Defaults: the paper's case (Table 2): 4π × 4π/3 × 1.31, Re_τ = 180, G = (1, 0, 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Domain {
    /// Streamwise period.
    pub lx: f64,
    /// Spanwise period.
    pub ly: f64,
    /// Height: the bottom wall (the bed's floor) at z = 0, the top at z = lz.
    pub lz: f64,
    /// Friction Reynolds number Re_τ.
    pub re_tau: f64,
    /// Driving of the flow.
    pub forcing: Forcing,
}

impl Default for Domain {
    fn default() -> Self {
        use std::f64::consts::PI;
        Self {
            lx: 4.0 * PI,
            ly: 4.0 * PI / 3.0,
            lz: 1.31,
            re_tau: 180.0,
            forcing: Forcing::PressureGradient { g: [1.0, 0.0, 0.0] },
        }
    }
}

impl Domain {
    /// The paper's box with other lengths.
    pub fn of_box(lx: f64, ly: f64, lz: f64) -> Self {
        Self { lx, ly, lz, ..Self::default() }
    }

    /// Keys relative to the section (`lx`; the caller adds `domain.` with
    /// [`ParamError::within`]).
    pub fn validate(&self) -> Result<&Self, ParamError> {
        check::positive("lx", self.lx)?;
        check::positive("ly", self.ly)?;
        check::positive("lz", self.lz)?;
        check::positive("re_tau", self.re_tau)?;
        match &self.forcing {
            Forcing::PressureGradient { g } => {
                if !g.iter().all(|c| c.is_finite()) {
                    return Err(ParamError::new("forcing.g", format!("{g:?}"), "finite components"));
                }
            }
            Forcing::FlowRate { bulk_velocity } => {
                check::positive("forcing.bulk_velocity", *bulk_velocity)?;
            }
        }
        Ok(self)
    }
}
