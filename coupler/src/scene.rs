//! The scene file (TOML): types, defaults (written once, here) and the one validation pass
//! (DESIGN.md, "Determinism, checkpoints, errors").
//!
//! Every table denies unknown keys. Errors name the key path, the value and the allowed range.
//! The *effective* scene — after defaults, with the coupling field set resolved from the
//! chosen models — is what the solver processes read and what the recording stores.

use fluid_proc::prescribed::PrescribedParams;
use schemas::error::check;
use schemas::{Field, FieldMask, ParamError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The default scene, embedded so that `coupler run` works from a fresh clone.
pub const DEFAULT_SCENE: &str = include_str!("../../scenes/default.toml");

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("cannot read scene file {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("scene {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("scene {origin}: {error}")]
    Invalid { origin: String, error: ParamError },
}

/// Coupling scheme (DESIGN.md, "The handshake").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// Gauss–Seidel: particles advance on fields(n) and publish feedback(n+1); the fluid
    /// advances on feedback(n+1).
    Sequential,
    /// Jacobi: both advance at once on the other's step-n data.
    Parallel,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunParams {
    /// Coupling steps (default 100).
    pub steps: u64,
    /// Coupling time step Δt (default 5e-4).
    pub dt: f64,
    /// Coupling scheme (default sequential).
    pub scheme: Scheme,
    /// DEM sub-steps per coupling step (default 1).
    pub substeps: u32,
    /// Longest wait, in seconds, for any process before the run is stopped (default 60).
    pub timeout: f64,
}

impl Default for RunParams {
    fn default() -> Self {
        Self { steps: 100, dt: 5e-4, scheme: Scheme::Sequential, substeps: 1, timeout: 60.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordParams {
    /// Record the field streams every this many steps; 1 makes the recording replayable
    /// (default 1). Control, status and bed statistics are always recorded.
    pub fields_every: u64,
    /// Publish and record `particle/state` every this many steps (default 1).
    pub state_every: u64,
}

impl Default for RecordParams {
    fn default() -> Self {
        Self { fields_every: 1, state_every: 1 }
    }
}

/// Thread budget of each solver process (its rayon pool size).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Threads {
    pub fluid: usize,
    pub particle: usize,
}

impl Default for Threads {
    fn default() -> Self {
        Self { fluid: 1, particle: 1 }
    }
}

/// Executables for the solver roles; by default the coupler runs itself in that role.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Executables {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fluid: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub particle: Option<String>,
}

/// What travels between the solvers. Resolved from the models when not given.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CouplingParams {
    /// Fields the fluid publishes (names of [`Field`]: u, grad_p, omega, du_dt).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fields: Option<Vec<String>>,
    /// Whether the particles feed φ and f_pf back to the fluid.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub two_way: Option<bool>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FluidBackend {
    /// A steady analytic flow ([`fluid_proc::prescribed`]).
    Prescribed,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidSection {
    pub backend: FluidBackend,
    #[serde(default)]
    pub prescribed: PrescribedParams,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParticleBackend {
    /// Another executable speaking the schema (`executables.particle`); its own settings
    /// live in `[particles.external]`, which the coupler passes through unread.
    External,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticleSection {
    pub backend: ParticleBackend,
    /// Fields this solver needs (for external solvers; the DEM states its own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub needs: Option<Vec<String>>,
    /// Settings of an external solver, passed through.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub external: Option<toml::Table>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    #[serde(default)]
    pub run: RunParams,
    #[serde(default)]
    pub record: RecordParams,
    #[serde(default)]
    pub threads: Threads,
    #[serde(default)]
    pub executables: Executables,
    #[serde(default)]
    pub coupling: CouplingParams,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid: Option<FluidSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub particles: Option<ParticleSection>,
}

fn parse_field(key: &str, name: &str) -> Result<Field, ParamError> {
    Field::ALL
        .into_iter()
        .find(|f| f.name() == name)
        .ok_or_else(|| ParamError::new(key, name, "one of u, grad_p, omega, du_dt, phi, f_pf"))
}

fn fluid_fields() -> FieldMask {
    FieldMask::of(&[Field::Velocity, Field::PressureGradient, Field::Vorticity, Field::MaterialAcceleration])
}

impl Scene {
    /// Parses and validates; `origin` names the source in messages.
    pub fn parse(text: &str, origin: &str) -> Result<Self, SceneError> {
        let scene: Scene = toml::from_str(text)
            .map_err(|e| SceneError::Parse { origin: origin.to_string(), message: e.to_string() })?;
        scene.validated().map_err(|error| SceneError::Invalid { origin: origin.to_string(), error })
    }

    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| SceneError::Read { path: path.display().to_string(), source })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The one validation pass; resolves the coupling field set.
    fn validated(mut self) -> Result<Self, ParamError> {
        let r = &self.run;
        check::int_in("run.steps", r.steps as i64, 0, i64::MAX)?;
        check::positive("run.dt", r.dt)?;
        check::int_in("run.substeps", r.substeps as i64, 1, 100_000)?;
        check::in_closed("run.timeout", r.timeout, 0.1, 86_400.0)?;
        check::int_in("record.fields_every", self.record.fields_every as i64, 1, i64::MAX)?;
        check::int_in("threads.fluid", self.threads.fluid as i64, 1, 1024)?;
        check::int_in("threads.particle", self.threads.particle as i64, 1, 1024)?;
        if self.fluid.is_none() && self.particles.is_none() {
            return Err(ParamError::new("fluid", "absent", "a [fluid] or a [particles] section (or both)"));
        }
        if let Some(f) = &self.fluid {
            match f.backend {
                FluidBackend::Prescribed => f.prescribed.validate().map_err(|e| e.within("fluid.prescribed"))?,
            }
        }
        let (needs, two_way_default) = match &self.particles {
            None => (FieldMask::EMPTY, false),
            Some(p) => {
                if p.backend == ParticleBackend::External && self.executables.particle.is_none() {
                    return Err(ParamError::new(
                        "executables.particle",
                        "absent",
                        "a path: particles.backend = \"external\" needs an executable",
                    ));
                }
                let mut m = FieldMask::EMPTY;
                for (i, n) in p.needs.iter().flatten().enumerate() {
                    m = m.with(parse_field(&format!("particles.needs[{i}]"), n)?);
                }
                (m, true)
            }
        };
        let fields = match &self.coupling.fields {
            Some(names) => {
                let mut m = FieldMask::EMPTY;
                for (i, n) in names.iter().enumerate() {
                    m = m.with(parse_field(&format!("coupling.fields[{i}]"), n)?);
                }
                m
            }
            None => needs,
        };
        if fields.0 & !fluid_fields().0 != 0 {
            return Err(ParamError::new(
                "coupling.fields",
                format!("{fields:?}"),
                format!("a subset of {:?}", fluid_fields()),
            ));
        }
        if self.fluid.is_none() && !fields.is_empty() {
            return Err(ParamError::new("coupling.fields", format!("{fields:?}"), "empty without a [fluid] section"));
        }
        let fluid_takes_feedback = self.fluid.as_ref().is_some_and(|f| f.backend != FluidBackend::Prescribed);
        let two_way = self.coupling.two_way.unwrap_or(two_way_default && fluid_takes_feedback);
        if two_way && (self.fluid.is_none() || self.particles.is_none()) {
            return Err(ParamError::new(
                "coupling.two_way",
                true,
                "false unless both [fluid] and [particles] are present",
            ));
        }
        if two_way && matches!(self.fluid.as_ref().map(|f| f.backend), Some(FluidBackend::Prescribed)) {
            return Err(ParamError::new(
                "coupling.two_way",
                true,
                "false with fluid.backend = \"prescribed\" (a prescribed flow takes no feedback)",
            ));
        }
        self.coupling = CouplingParams {
            fields: Some(fields.fields().map(|f| f.name().to_string()).collect()),
            two_way: Some(two_way),
        };
        Ok(self)
    }

    /// The fields the fluid publishes (resolved).
    pub fn fluid_outputs(&self) -> FieldMask {
        let names = self.coupling.fields.as_deref().unwrap_or_default();
        FieldMask::of(&names.iter().filter_map(|n| parse_field("coupling.fields", n).ok()).collect::<Vec<_>>())
    }

    pub fn two_way(&self) -> bool {
        self.coupling.two_way.unwrap_or(false)
    }

    /// The effective scene as TOML (what the processes read and the recording stores).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a validated scene serialises")
    }

    /// FNV-1a of the effective scene: service attribute, so that processes of different
    /// scenes never connect.
    pub fn hash(&self) -> u64 {
        self.to_toml().bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        Scene::parse(text, "test").unwrap_err().to_string()
    }

    #[test]
    fn default_scene_parses_and_round_trips() {
        let s = Scene::parse(DEFAULT_SCENE, "default").unwrap();
        let again = Scene::parse(&s.to_toml(), "effective").unwrap();
        assert_eq!(s, again);
        assert_eq!(s.hash(), again.hash());
    }

    #[test]
    fn bad_scenes_name_the_key() {
        assert!(err("[run]\nsteps = 1\nbogus = 2\n[fluid]\nbackend='prescribed'").contains("unknown field `bogus`"));
        assert!(err("[run]\ndt = -1.0\n[fluid]\nbackend='prescribed'").contains("invalid `run.dt` = -1"));
        assert!(err("[run]\ndt = 'x'\n[fluid]\nbackend='prescribed'").contains("invalid type"));
        assert!(
            err("[fluid]\nbackend='prescribed'\n[fluid.prescribed]\nnodes=[1,2,2]")
                .contains("fluid.prescribed.nodes[0]")
        );
        assert!(err("[run]\n").contains("[fluid] or a [particles]"));
        assert!(err("[fluid]\nbackend='prescribed'\n[coupling]\nfields=['phi']").contains("coupling.fields"));
        assert!(err("[fluid\n").contains("scene test"));
    }
}
