//! Initial velocity fields: rest, the exact laminar profile, and laminar or Reichardt
//! profiles with divergence-free perturbations that trigger turbulence at Re_τ = 180.

use crate::mesh::BoxMesh;
use crate::params::{BaseProfile, FluidConfig, Forcing, WallBc};

/// The laminar profile shape s(z) with ν s'' = −1 (so u = G s) for the wall conditions;
/// zero for two free-slip walls (no steady laminar state exists).
pub fn laminar_shape(cfg: &FluidConfig, z: f64) -> f64 {
    let p = &cfg.params;
    let (h, nu) = (p.domain.lz, cfg.nu);
    let (a, b) = (z, p.domain.lz - z);
    match (p.bottom, p.top) {
        (WallBc::NoSlip, WallBc::NoSlip) => a * b / (2.0 * nu),
        (WallBc::NoSlip, WallBc::FreeSlip) => a * (2.0 * h - a) / (2.0 * nu),
        (WallBc::FreeSlip, WallBc::NoSlip) => b * (2.0 * h - b) / (2.0 * nu),
        (WallBc::FreeSlip, WallBc::FreeSlip) => 0.0,
    }
}

/// Mean of the laminar shape over z (analytic: h²/(12ν) closed, h²/(3ν) open).
fn laminar_shape_mean(cfg: &FluidConfig) -> f64 {
    let p = &cfg.params;
    let h = p.domain.lz;
    match (p.bottom, p.top) {
        (WallBc::NoSlip, WallBc::NoSlip) => h * h / (12.0 * cfg.nu),
        (WallBc::FreeSlip, WallBc::FreeSlip) => 0.0,
        _ => h * h / (3.0 * cfg.nu),
    }
}

/// The laminar streamwise velocity at height z for the configured forcing.
pub fn laminar_u(cfg: &FluidConfig, z: f64) -> f64 {
    let s = laminar_shape(cfg, z);
    match cfg.params.domain.forcing {
        Forcing::PressureGradient { g } => g[0] * s,
        Forcing::FlowRate { bulk_velocity } => {
            let m = laminar_shape_mean(cfg);
            if m > 0.0 { bulk_velocity * s / m } else { bulk_velocity }
        }
    }
}

/// Reichardt's mean profile in wall units (u_τ = 1, ν = 1/Re_τ), by distance to the
/// nearest no-slip wall; the bottom one at `floor` (at rest below it).
pub fn reichardt_u(cfg: &FluidConfig, z: f64, floor: f64) -> f64 {
    let p = &cfg.params;
    let mut d = f64::INFINITY;
    if p.bottom == WallBc::NoSlip {
        if z <= floor && floor > 0.0 {
            return 0.0;
        }
        d = d.min(z - floor);
    }
    if p.top == WallBc::NoSlip {
        d = d.min(p.domain.lz - z);
    }
    if !d.is_finite() {
        return 0.0;
    }
    let yp = d / cfg.nu;
    let kappa = 0.41;
    (1.0 + kappa * yp).ln() / kappa + 7.8 * (1.0 - (-yp / 11.0).exp() - yp / 11.0 * (-yp / 3.0).exp())
}

/// SplitMix64: a small seeded generator, so that a seed fixes the field.
struct SplitMix(u64);
impl SplitMix {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Velocity of the configured initial condition (`Field` starts at rest here; the shell then
/// sets the recorded velocity).
pub fn initial_velocity(cfg: &FluidConfig, mesh: &BoxMesh) -> [Vec<f64>; 3] {
    use crate::params::Initial;
    let p = &cfg.params;
    let zero = || vec![0.0; mesh.n_nodes()];
    match &p.initial {
        Initial::Rest | Initial::Field { .. } => [zero(), zero(), zero()],
        Initial::Laminar => [mesh.sample(|_, _, z| laminar_u(cfg, z)), zero(), zero()],
        Initial::Perturbed { base, amplitude, seed, floor } => {
            let base_u = |z: f64| match base {
                BaseProfile::Laminar => laminar_u(cfg, z),
                BaseProfile::Reichardt => reichardt_u(cfg, z, *floor),
            };
            let u_ref = mesh.axes[2].nodes.iter().map(|&z| base_u(z).abs()).fold(0.0, f64::max).max(1.0);
            let (h, z0) = (p.domain.lz - floor, *floor);
            // f(ζ) = ζ²(h−ζ)²/h⁴·16 over [floor, lz], 0 below: value and slope vanish at both
            // ends (no-slip).
            let f = |z: f64| {
                let a = ((z - z0) / h).max(0.0);
                16.0 * a * a * (1.0 - a) * (1.0 - a)
            };
            let df = |z: f64| {
                let a = ((z - z0) / h).max(0.0);
                16.0 * 2.0 * a * (1.0 - a) * (1.0 - 2.0 * a) / h
            };
            // validated non-negative (FluidParams::validate)
            let mut rng = SplitMix(*seed as u64);
            let (two_pi_x, two_pi_y) =
                (2.0 * std::f64::consts::PI / p.domain.lx, 2.0 * std::f64::consts::PI / p.domain.ly);
            // Modes: streamwise rolls (v, w) from ψ = f sin(βy + θ) and oblique x–z waves
            // (u, w) from φ = f cos(αx + θ₁) sin(βy + θ₂); each exactly divergence-free.
            let modes: Vec<(f64, f64, f64, f64, f64)> = (1..=3)
                .flat_map(|a| (1..=3).map(move |b| (a as f64, b as f64)))
                .map(|(a, b)| {
                    (
                        a * two_pi_x,
                        b * two_pi_y,
                        rng.next_f64() * std::f64::consts::TAU,
                        rng.next_f64() * std::f64::consts::TAU,
                        rng.next_f64() - 0.5,
                    )
                })
                .collect();
            let amp = amplitude * u_ref;
            let mut u = [zero(), zero(), zero()];
            for q in 0..mesh.n_nodes() {
                let [x, y, z] = mesh.coords(q);
                let (mut du, mut dv, mut dw) = (base_u(z), 0.0, 0.0);
                for &(al, be, t1, t2, c) in &modes {
                    let s = amp * c / modes.len() as f64 * 4.0;
                    dv += s * df(z) * (be * y + t2).sin();
                    dw += -s * be * f(z) * (be * y + t2).cos();
                    du += s * df(z) * (al * x + t1).cos() * (be * y + t2).sin();
                    dw += s * al * f(z) * (al * x + t1).sin() * (be * y + t2).sin();
                }
                u[0][q] = du;
                u[1][q] = dv;
                u[2][q] = dw;
            }
            u
        }
    }
}
