//! The scene file (TOML): types, defaults (written once, here and in the solvers' parameter
//! types) and the one validation pass (DESIGN.md, "Determinism, checkpoints, errors").
//!
//! Sections: `[run]`, `[record]`, `[executables]`, `[coupling]`, and the solvers: the fluid is
//! `[fluid]` (the SEM, [`FluidParams`]) or `[prescribed_flow]` (an analytic flow,
//! [`PrescribedParams`]); the particles are `[particles]` (the DEM, [`ParticleParams`]) or
//! `[external_particles]` (another executable, `executables.particle`, whose keys are passed
//! through). Every table denies unknown keys; errors name the key path, value and range.
//! The *effective* scene — after defaults, with the coupling field set resolved from the
//! chosen models — is what the solver processes read and what the recording stores.

use fluid_proc::params::FluidParams;
use fluid_proc::prescribed::PrescribedParams;
use particle_proc::params::ParticleParams;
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
    /// Coupling (fluid) time step Δt (default 5e-4).
    pub dt: f64,
    /// Coupling scheme (default sequential).
    pub scheme: Scheme,
    /// Longest wait, in seconds, for any process during a step before the run is stopped
    /// (default 60).
    pub timeout: f64,
    /// Longest wait, in seconds, for the solvers to start (bed generation, mesh set-up)
    /// (default 600).
    pub setup_timeout: f64,
}

impl Default for RunParams {
    fn default() -> Self {
        Self { steps: 100, dt: 5e-4, scheme: Scheme::Sequential, timeout: 60.0, setup_timeout: 600.0 }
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
    /// Publish and record `bed/stats` (bed elevation, flux) every this many steps (default 1).
    pub bed_every: u64,
    /// Checkpoint both solvers every this many steps into `OUT/checkpoints` (default 0:
    /// never); `coupler run --restart OUT/checkpoints --from STEP` continues from one.
    pub checkpoint_every: u64,
}

impl Default for RecordParams {
    fn default() -> Self {
        Self { fields_every: 1, state_every: 1, bed_every: 1, checkpoint_every: 0 }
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

/// `[external_particles]`: another executable in the particle role.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalParticles {
    /// Fluid fields it needs (names of [`Field`]).
    #[serde(default)]
    pub needs: Vec<String>,
    /// Whether it feeds φ and f_pf back (default false).
    #[serde(default)]
    pub two_way: bool,
    /// Its own settings, passed through unread.
    #[serde(default)]
    pub settings: toml::Table,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    #[serde(default)]
    pub run: RunParams,
    #[serde(default)]
    pub record: RecordParams,
    #[serde(default)]
    pub executables: Executables,
    #[serde(default)]
    pub coupling: CouplingParams,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid: Option<FluidParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prescribed_flow: Option<PrescribedParams>,
    /// The DEM's `[particles]` table, kept as written (typed and validated in
    /// [`Scene::parse`]; see [`Scene::particles`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub particles: Option<toml::Table>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub external_particles: Option<ExternalParticles>,
}

/// The DEM section, typed (for the errors with line and column that `toml` gives).
#[derive(Deserialize)]
struct TypedParticles {
    particles: Option<ParticleParams>,
}

fn parse_field(key: &str, name: &str) -> Result<Field, ParamError> {
    Field::from_name(name).ok_or_else(|| ParamError::new(key, name, "one of u, grad_p, omega, du_dt, phi, f_pf"))
}

fn parse_fields(key: &str, names: &[String]) -> Result<FieldMask, ParamError> {
    names.iter().enumerate().try_fold(FieldMask::EMPTY, |m, (i, n)| Ok(m.with(parse_field(&format!("{key}[{i}]"), n)?)))
}

fn fluid_fields() -> FieldMask {
    FieldMask::of(&[Field::Velocity, Field::PressureGradient, Field::Vorticity, Field::MaterialAcceleration])
}

/// The fields the DEM's enabled models read, and whether it feeds back.
fn dem_needs(p: &ParticleParams) -> Result<(FieldMask, bool), ParamError> {
    let cfg = p.validate().map_err(|e| e.within("particles"))?;
    Ok((cfg.model.fluid_fields(), cfg.model.coupling == particle_proc::params::Coupling::TwoWay))
}

impl Scene {
    /// Parses and validates; `origin` names the source in messages.
    pub fn parse(text: &str, origin: &str) -> Result<Self, SceneError> {
        let perr = |e: toml::de::Error| SceneError::Parse { origin: origin.to_string(), message: e.to_string() };
        let scene: Scene = toml::from_str(text).map_err(perr)?;
        let dem = toml::from_str::<TypedParticles>(text).map_err(perr)?.particles;
        scene.validated(dem.as_ref()).map_err(|error| SceneError::Invalid { origin: origin.to_string(), error })
    }

    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| SceneError::Read { path: path.display().to_string(), source })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The DEM parameters (`None` without a `[particles]` section); their coupling mode is
    /// the one the scene resolved (written into the effective scene, so that a particle
    /// process reading `[particles]` alone sees it too).
    pub fn particles(&self) -> Option<ParticleParams> {
        let t = self.particles.as_ref()?;
        Some(toml::Value::Table(t.clone()).try_into().expect("validated in Scene::parse"))
    }

    /// The one validation pass; resolves the coupling field set.
    fn validated(mut self, dem: Option<&ParticleParams>) -> Result<Self, ParamError> {
        let r = &self.run;
        check::positive("run.dt", r.dt)?;
        check::in_closed("run.timeout", r.timeout, 0.1, 86_400.0)?;
        check::in_closed("run.setup_timeout", r.setup_timeout, 0.1, 86_400.0)?;
        check::int_in("record.fields_every", self.record.fields_every as i64, 1, i64::MAX)?;
        check::int_in("record.state_every", self.record.state_every as i64, 1, i64::MAX)?;
        check::int_in("record.bed_every", self.record.bed_every as i64, 1, i64::MAX)?;
        if self.fluid.is_some() && self.prescribed_flow.is_some() {
            return Err(ParamError::new("prescribed_flow", "present", "absent when [fluid] is given (one fluid)"));
        }
        if self.particles.is_some() && self.external_particles.is_some() {
            return Err(ParamError::new("external_particles", "present", "absent when [particles] is given"));
        }
        if let Some(f) = &self.fluid {
            f.validate()?;
        }
        if let Some(p) = &self.prescribed_flow {
            p.validate().map_err(|e| e.within("prescribed_flow"))?;
        }
        let has_fluid = self.fluid.is_some() || self.prescribed_flow.is_some();
        let (needs, feeds_back) = match (dem, &self.external_particles) {
            (Some(p), _) => dem_needs(p)?,
            (None, Some(x)) => {
                if self.executables.particle.is_none() {
                    return Err(ParamError::new(
                        "executables.particle",
                        "absent",
                        "a path: [external_particles] runs another executable",
                    ));
                }
                (parse_fields("external_particles.needs", &x.needs)?, x.two_way)
            }
            (None, None) if !has_fluid => {
                return Err(ParamError::new("fluid", "absent", "a fluid ([fluid] or [prescribed_flow]) or particles"));
            }
            (None, None) => (FieldMask::EMPTY, false),
        };
        let fields = match &self.coupling.fields {
            Some(names) => parse_fields("coupling.fields", names)?,
            None if has_fluid => needs,
            None => FieldMask::EMPTY,
        };
        if fields.0 & !fluid_fields().0 != 0 {
            let allowed = format!("a subset of {:?}", fluid_fields());
            return Err(ParamError::new("coupling.fields", format!("{fields:?}"), allowed));
        }
        if !has_fluid && !needs.is_empty() {
            return Err(ParamError::new(
                "fluid",
                "absent",
                format!("a fluid: the particle models need {needs:?} (or a dry model)"),
            ));
        }
        if needs.0 & !fields.0 != 0 {
            return Err(ParamError::new("coupling.fields", format!("{fields:?}"), format!("to include {needs:?}")));
        }
        let two_way = self.coupling.two_way.unwrap_or(feeds_back && self.fluid.is_some());
        if two_way && self.fluid.is_none() {
            return Err(ParamError::new(
                "coupling.two_way",
                true,
                "false without the SEM [fluid] (nothing takes feedback)",
            ));
        }
        if two_way && !feeds_back {
            return Err(ParamError::new("coupling.two_way", true, "false: the particle model feeds nothing back"));
        }
        let names = fields.fields().map(|f| f.name().to_string()).collect();
        self.coupling = CouplingParams { fields: Some(names), two_way: Some(two_way) };
        // The DEM's coupling mode as resolved: dry without a fluid, else two- or one-way.
        let mode = match (has_fluid, two_way) {
            (false, _) => "dry",
            (true, true) => "two_way",
            (true, false) => "one_way",
        };
        if let Some(t) = self.particles.as_mut() {
            let model = t.entry("model").or_insert_with(|| toml::Value::Table(Default::default()));
            if let Some(m) = model.as_table_mut() {
                m.insert("coupling".into(), toml::Value::String(mode.into()));
            }
        }
        Ok(self)
    }

    /// The fields the fluid publishes (resolved).
    pub fn fluid_outputs(&self) -> FieldMask {
        parse_fields("coupling.fields", self.coupling.fields.as_deref().unwrap_or_default()).unwrap_or_default()
    }

    pub fn two_way(&self) -> bool {
        self.coupling.two_way.unwrap_or(false)
    }

    pub fn has_fluid(&self) -> bool {
        self.fluid.is_some() || self.prescribed_flow.is_some()
    }

    pub fn has_particles(&self) -> bool {
        self.particles.is_some() || self.external_particles.is_some()
    }

    /// The effective scene as TOML (what the processes read and the recording stores).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a validated scene serialises")
    }

    /// FNV-1a of the effective scene: service attribute, so that processes of different
    /// scenes never connect.
    pub fn hash(&self) -> u64 {
        schemas::scene_hash(&self.to_toml())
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
    fn every_shipped_scene_validates() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                Scene::load(&p).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 10, "only {n} scenes");
    }

    #[test]
    fn bad_scenes_name_the_key() {
        let flow = "[prescribed_flow]\nprofile = 'laminar'\n";
        assert!(err(&format!("[run]\nsteps = 1\nbogus = 2\n{flow}")).contains("unknown field `bogus`"));
        assert!(err(&format!("[run]\ndt = -1.0\n{flow}")).contains("invalid `run.dt` = -1"));
        assert!(err(&format!("[run]\ndt = 'x'\n{flow}")).contains("invalid type"));
        assert!(err("[prescribed_flow]\nnodes=[1,2,2]").contains("prescribed_flow.nodes[0]"));
        assert!(err("[run]\n").contains("a fluid"));
        assert!(err(&format!("{flow}[coupling]\nfields=['phi']")).contains("coupling.fields"));
        assert!(err("[run\n").contains("scene test"));
        assert!(err("[fluid]\norder = 1").contains("fluid.order"));
        assert!(err("[particles]\n[particles.collision]\ne_n = 1.5").contains("particles.collision.e_n"));
        assert!(err("[particles]\n[particles.collision]\nbogus = 1").contains("unknown field `bogus`"));
    }
}
