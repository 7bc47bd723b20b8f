//! The scene file (TOML): types, defaults (written once, here and in the solvers' parameter
//! types) and the one validation pass (docs/design.md, "Determinism, checkpoints, errors").
//!
//! Sections: `[run]`, `[record]`, `[executables]`, `[coupling]`, `[domain]` (the box, Re_τ and
//! the driving, which both solvers read: [`Domain`]), and the solvers: the fluid is `[fluid]`
//! (the SEM, [`FluidParams`]) or `[prescribed_flow]` (an analytic flow, [`PrescribedParams`]);
//! the particles are `[particles]` (the DEM, [`ParticleParams`]) or `[external_particles]`
//! (another executable, `executables.particle`, whose keys are passed through). Every table
//! denies unknown keys; errors name the key path, value and range.
//!
//! A scene is read once: one TOML parse into typed sections (closed choices are enums), the
//! keys that moved to `[domain]` migrated from older files ([`crate::migrate`]), then one
//! validation pass that also resolves the coupling and keeps the DEM's validated [`Config`].
//! The *effective* scene — after defaults, with the coupling resolved — is what the solver
//! processes read and what the recording stores; each role's [`RoleSpec`] is derived from it.

use fluid_proc::params::FluidParams;
use fluid_proc::prescribed::PrescribedParams;
use particle_proc::params::{Config, Coupling, ParticleParams};
use schemas::error::check;
use schemas::solver::Role;
use schemas::{Domain, Field, FieldMask, ParamError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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

/// Coupling scheme (docs/design.md, "The handshake").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CouplingScheme {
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
    pub scheme: CouplingScheme,
    /// Longest wait, in seconds, for any process during a step before the run is stopped
    /// (default 60).
    pub timeout: f64,
    /// Longest wait, in seconds, for the solvers to start (bed generation, mesh set-up)
    /// (default 600).
    pub setup_timeout: f64,
}

impl Default for RunParams {
    fn default() -> Self {
        Self { steps: 100, dt: 5e-4, scheme: CouplingScheme::Sequential, timeout: 60.0, setup_timeout: 600.0 }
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
    /// The box, Re_τ and the driving, for both solvers (copied into each solver section's
    /// `domain` by the validation pass).
    #[serde(default)]
    pub domain: Domain,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid: Option<FluidParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prescribed_flow: Option<PrescribedParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub particles: Option<ParticleParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub external_particles: Option<ExternalParticles>,
    /// The DEM's validated parameters (with `[particles]`), from the validation pass.
    #[serde(skip)]
    dem: Option<Config>,
    /// What the migration of an older scene file moved, one line per key, for the user.
    #[serde(skip)]
    pub notes: Vec<String>,
}

/// What one solver role is given: the fields it reads and publishes, whether it feeds back,
/// and whether the other solver takes part. Derived once from the effective scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RoleSpec {
    pub role: Role,
    pub inputs: FieldMask,
    pub outputs: FieldMask,
    pub two_way: bool,
    /// The other solver takes part (false for a dry granular or a pure-fluid scene).
    pub peer: bool,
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

impl Scene {
    /// Parses, migrates and validates; `origin` names the source in messages. File paths of
    /// the scene (`particles.bed.from`) are taken from the working directory.
    pub fn parse(text: &str, origin: &str) -> Result<Self, SceneError> {
        Self::parse_in(text, origin, None)
    }

    /// [`parse`](Self::parse) with the scene's file paths taken from `base` (the scene file's
    /// directory) when relative; an existing file's path is made absolute, so that the
    /// effective scene (recorded, handed to the solver processes, read again by `--restart`
    /// and `replay`) names it from anywhere.
    fn parse_in(text: &str, origin: &str, base: Option<&Path>) -> Result<Self, SceneError> {
        let perr = |e: toml::de::Error| SceneError::Parse {
            origin: origin.to_string(),
            message: schemas::error::compact_numbers(&e.to_string()),
        };
        let invalid = |error| SceneError::Invalid { origin: origin.to_string(), error };
        let mut table: toml::Table = toml::from_str(text).map_err(perr)?;
        let notes = crate::migrate::domain_keys(&mut table).map_err(invalid)?;
        // From the text when nothing moved: its errors carry line and column.
        let mut scene: Scene =
            if notes.is_empty() { toml::from_str(text).map_err(perr)? } else { table.try_into().map_err(perr)? };
        scene.notes = notes;
        if let Some(from) = scene.particles.as_mut().and_then(|p| p.bed.from.as_mut()) {
            let joined = base.map_or_else(|| PathBuf::from(&*from), |b| b.join(&*from));
            *from = std::fs::canonicalize(&joined).unwrap_or(joined).display().to_string();
        }
        scene.validated().map_err(invalid)
    }

    /// Reads, parses and validates a scene file; its relative file paths start at its
    /// directory.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| SceneError::Read { path: path.display().to_string(), source })?;
        Self::parse_in(&text, &path.display().to_string(), Some(path.parent().unwrap_or(Path::new(""))))
    }

    /// The DEM's validated parameters (`None` without a `[particles]` section); their
    /// coupling mode is the one the scene resolved.
    pub fn dem(&self) -> Option<&Config> {
        self.dem.as_ref()
    }

    /// The one validation pass: gives each solver section the domain, resolves the coupling
    /// field set and mode, and keeps the DEM's [`Config`].
    fn validated(mut self) -> Result<Self, ParamError> {
        self.domain.validate().map_err(|e| e.within("domain"))?;
        if let Some(f) = self.fluid.as_mut() {
            f.domain = self.domain.clone();
        }
        if let Some(p) = self.prescribed_flow.as_mut() {
            p.domain = self.domain.clone();
        }
        if let Some(p) = self.particles.as_mut() {
            p.domain = self.domain.clone();
        }
        let r = &self.run;
        // nondimensional (H_f / u_τ): a step beyond 10 is a typo, not a setting
        check::in_left_open("run.dt", r.dt, 0.0, 10.0)?;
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
        let has_particles = self.particles.is_some() || self.external_particles.is_some();
        let mut dem = match &self.particles {
            Some(p) => Some(p.validate().map_err(|e| e.within("particles"))?),
            None => None,
        };
        let (needs, feeds_back) = match (&dem, &self.external_particles) {
            (Some(cfg), _) => (cfg.model.fluid_fields(), cfg.model.coupling == Coupling::TwoWay),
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
            // a pure-fluid scene records its velocity like any other (fluid/fields)
            None if has_fluid && !has_particles => FieldMask::of(&[Field::Velocity]),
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
        // The DEM's coupling mode as resolved: dry without a fluid, else two- or one-way
        // (written into the effective scene, so that a process reading it sees the same).
        let mode = match (has_fluid, two_way) {
            (false, _) => Coupling::Dry,
            (true, true) => Coupling::TwoWay,
            (true, false) => Coupling::OneWay,
        };
        if let (Some(p), Some(cfg)) = (self.particles.as_mut(), dem.as_mut()) {
            p.model.coupling = mode;
            cfg.model.coupling = mode;
            // the sub-steps must fit the DEM step limit now, not at the release hours later
            cfg.substeps(self.run.dt).map_err(|e| e.within("particles"))?;
        }
        self.dem = dem;
        Ok(self)
    }

    /// The first step the bed runs released (`particles.time.release` > 0): the first n whose
    /// start time n Δt reaches the release. The coupler checkpoints at its start, the last
    /// frozen state, from which a family of cases starts.
    pub fn release_step(&self) -> Option<u64> {
        let r = self.dem()?.release;
        (r > 0.0).then(|| (r / self.run.dt * (1.0 - 1e-12)).ceil() as u64)
    }

    /// What `role` is given (its streams and peer), from the resolved coupling.
    pub fn role_spec(&self, role: Role) -> RoleSpec {
        let (fields, feedback) = (self.fluid_outputs(), Self::feedback_fields(self.two_way()));
        let (inputs, outputs) = match role {
            Role::Fluid => (feedback, fields),
            Role::Particle => (fields, feedback),
        };
        RoleSpec { role, inputs, outputs, two_way: self.two_way(), peer: self.has_fluid() && self.has_particles() }
    }

    fn feedback_fields(two_way: bool) -> FieldMask {
        if two_way { FieldMask::of(&[Field::VolumeFraction, Field::FeedbackForce]) } else { FieldMask::EMPTY }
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
        for d in [dir.clone(), dir.join("scaled")] {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "toml") {
                    let s = Scene::load(&p).unwrap_or_else(|e| panic!("{e}"));
                    assert!(s.notes.is_empty(), "{}: written in an older form: {:?}", p.display(), s.notes);
                    n += 1;
                }
            }
        }
        assert!(n >= 24, "only {n} scenes");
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
        assert!(err("[domain]\nlx = -1.0\n[particles]\n").contains("invalid `domain.lx` = -1"));
        assert!(err("[particles.time]\nscheme = 'leapfrog'").contains("unknown variant `leapfrog`"));
        // one box for both solvers: two sections that disagree are named both
        let e = err("[fluid]\nlx = 0.5\n[particles.bed]\nlx = 0.6\n");
        assert!(e.contains("`particles.bed.lx` = 0.6") && e.contains("`fluid.lx` = 0.5"), "{e}");
        let e = err("[domain]\nre_tau = 180.0\n[fluid]\nre_tau = 395.0\n");
        assert!(e.contains("`fluid.re_tau` = 395") && e.contains("`domain.re_tau` = 180"), "{e}");
        // a DEM box too small for its neighbour list names the domain key
        assert!(err("[domain]\nlx = 0.01\n[particles]\n").contains("invalid `domain.lx` = 0.01"));
    }

    #[test]
    fn an_old_scene_migrates_to_the_same_effective_scene() {
        let old = "[fluid]\nlx = 0.5\nly = 0.25\nz0 = 0.0\nz1 = 1.1\nex = 4\ney = 2\nez = 5\norder = 5\n\
                   [particles.bed]\nlx = 0.5\nly = 0.25\nlz = 1.1\ndepth = 0.1\n";
        // the old depth's count (bulk packing 0.6) is pinned
        let n = (0.6 * 0.5 * 0.25 * 0.1 / particle_proc::params::volume(0.025)).round();
        let new = format!(
            "[domain]\nlx = 0.5\nly = 0.25\nlz = 1.1\n[fluid]\nex = 4\ney = 2\nez = 5\norder = 5\n\
             [particles.bed]\ndepth = 0.1\nn_particles = {n}\n"
        );
        let (a, b) = (Scene::parse(old, "old").unwrap(), Scene::parse(&new, "new").unwrap());
        assert_eq!(a.to_toml(), b.to_toml());
        assert_eq!(a.notes.len(), 8, "{:?}", a.notes);
        assert!(b.notes.is_empty());
        // both solvers see the one domain
        assert_eq!(a.fluid.as_ref().unwrap().domain, a.domain);
        assert_eq!(a.dem().unwrap().bounds.z1, 1.1);
    }

    #[test]
    fn role_specs_follow_the_resolved_coupling() {
        let s = Scene::parse(DEFAULT_SCENE, "default").unwrap();
        let (f, p) = (s.role_spec(Role::Fluid), s.role_spec(Role::Particle));
        assert!(f.peer && p.peer && f.two_way && p.two_way);
        assert_eq!((f.outputs, f.inputs), (p.inputs, p.outputs));
        assert_eq!(p.inputs, s.dem().unwrap().model.fluid_fields());
        let fluid = Scene::parse(include_str!("../../scenes/channel-re180.toml"), "channel").unwrap();
        assert_eq!(fluid.role_spec(Role::Fluid).outputs, FieldMask::of(&[Field::Velocity]));
        assert!(!fluid.role_spec(Role::Fluid).peer);
        let dry = Scene::parse(include_str!("../../scenes/dry-bed.toml"), "dry").unwrap();
        let p = dry.role_spec(Role::Particle);
        assert!(!p.peer && !p.two_way && p.inputs.is_empty() && p.outputs.is_empty());
    }
}
