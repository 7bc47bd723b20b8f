//! Builds the solver core for a role from the effective scene (what `coupler serve` runs).

use crate::scene::{FluidBackend, ParticleBackend, Scene};
use fluid_proc::prescribed::PrescribedFlow;
use schemas::ParamError;
use schemas::solver::{CoupledSolver, Role};

/// The in-process solver for `role`, as the scene configures it.
pub fn build(scene: &Scene, role: Role) -> Result<Box<dyn CoupledSolver>, ParamError> {
    match role {
        Role::Fluid => {
            let f = scene.fluid.as_ref().ok_or_else(|| ParamError::new("fluid", "absent", "a [fluid] section"))?;
            match f.backend {
                FluidBackend::Prescribed => Ok(Box::new(
                    PrescribedFlow::new(f.prescribed.clone(), scene.fluid_outputs())
                        .map_err(|e| e.within("fluid.prescribed"))?,
                )),
            }
        }
        Role::Particle => {
            let p = scene
                .particles
                .as_ref()
                .ok_or_else(|| ParamError::new("particles", "absent", "a [particles] section"))?;
            match p.backend {
                ParticleBackend::External => Err(ParamError::new(
                    "particles.backend",
                    "external",
                    "an in-process backend here; an external solver runs as its own executable",
                )),
            }
        }
    }
}
