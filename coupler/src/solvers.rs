//! Builds the solver core for a role from the effective scene (what `coupler serve` runs).

use crate::scene::Scene;
use fluid_proc::params::Initial;
use fluid_proc::prescribed::PrescribedFlow;
use fluid_proc::role::FluidRole;
use particle_proc::role::ParticleRole;
use schemas::ParamError;
use schemas::solver::{CoupledSolver, Role};
use std::path::Path;

/// The in-process solver for `role`, as the scene configures it; `from_initial`: the run
/// starts from the scene's initial condition (false: a checkpoint will replace the state, so
/// a recorded initial field is not read).
pub fn build(scene: &Scene, role: Role, from_initial: bool) -> Result<Box<dyn CoupledSolver>, ParamError> {
    match role {
        Role::Fluid => {
            if let Some(p) = &scene.prescribed_flow {
                let flow =
                    PrescribedFlow::new(p.clone(), scene.fluid_outputs()).map_err(|e| e.within("prescribed_flow"))?;
                return Ok(Box::new(flow));
            }
            if let Some(f) = &scene.fluid {
                let cfg = f.validate()?;
                fits_in_memory("fluid", cfg.memory_estimate(), "fewer elements or a lower order")?;
                let initial = cfg.params.initial.clone();
                let mut role = FluidRole::new(cfg, scene.fluid_outputs(), scene.two_way())
                    .map_err(|e| ParamError::new("fluid", e, "a valid SEM set-up"))?;
                if let Initial::Field { path, step } = initial
                    && from_initial
                {
                    let recorded = crate::initial_field::read(Path::new(&path), step)?;
                    let u = recorded.onto(&role.solver().coupling_grid())?;
                    role.solver_mut()
                        .set_initial_velocity(u)
                        .map_err(|e| ParamError::new("fluid.initial", e, "a velocity the solver takes"))?;
                    eprintln!(
                        "fluid: initial velocity from {path}, step {} (t = {}), {} nodes onto {}",
                        recorded.step,
                        recorded.time,
                        recorded.grid.n_nodes(),
                        role.solver().coupling_grid().n_nodes()
                    );
                }
                return Ok(Box::new(role));
            }
            Err(ParamError::new("fluid", "absent", "a [fluid] or [prescribed_flow] section"))
        }
        Role::Particle => {
            if let Some(cfg) = scene.dem() {
                fits_in_memory("particles", cfg.memory_estimate(), "fewer particles or a smaller box")?;
                let role = ParticleRole::from_config(cfg.clone())
                    .map_err(|e| ParamError::new("particles", e, "a valid DEM set-up"))?;
                return Ok(Box::new(role));
            }
            if scene.external_particles.is_some() {
                return Err(ParamError::new(
                    "external_particles",
                    "present",
                    "an executable of its own (executables.particle), not the coupler",
                ));
            }
            Err(ParamError::new("particles", "absent", "a [particles] section"))
        }
    }
}

/// Refuses a solver (`what`: the scene's section) whose estimated memory exceeds what this
/// machine has available (`MemAvailable` of /proc/meminfo; no check where it cannot be
/// read), before allocating it; `advice` says how to shrink it.
fn fits_in_memory(what: &str, bytes: f64, advice: &str) -> Result<(), ParamError> {
    let available = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        let line = m.lines().find(|l| l.starts_with("MemAvailable:"))?;
        line.split_whitespace().nth(1)?.parse::<f64>().ok().map(|kb| kb * 1024.0)
    });
    match available {
        Some(a) if bytes > a => Err(ParamError::new(
            what,
            format!("≈ {:.1} GB of memory", bytes / 1e9),
            format!("at most the {:.1} GB this machine has available: {advice}", a / 1e9),
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::fits_in_memory;

    #[test]
    fn a_solver_larger_than_the_machine_is_refused_before_it_is_built() {
        let e = fits_in_memory("particles", 1e18, "fewer particles").unwrap_err();
        assert_eq!(e.key, "particles");
        assert!(e.value.contains("1000000000.0 GB") && e.allowed.contains("fewer particles"), "{e}");
        assert!(fits_in_memory("fluid", 1e6, "fewer elements").is_ok());
    }
}
