//! The `[particles]` section of a scene: serde input structs with documented defaults, one
//! validation pass into [`Config`], and the derived numbers of docs/physics.md ("Parameters and
//! derived numbers") that `coupler explain` prints.
//!
//! Every error is a [`ParamError`] naming the key path (`collision.e_n`), the value and the
//! allowed range; the caller prefixes the section with [`ParamError::within`].

use schemas::error::check;
use schemas::{Domain, ParamError};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Physical inputs (docs/physics.md, "Parameters"). Defaults: case EL3 of Table 2.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsParams {
    /// Particle diameter d_p in units of H_f (default 0.025).
    pub d_p: f64,
    /// Density ratio β = ρ_p/ρ_f (default 1.57, R = 0.57).
    pub beta: f64,
    /// Shields number Θ (default 0.0914, EL3).
    pub shields: f64,
}

impl Default for PhysicsParams {
    fn default() -> Self {
        Self { d_p: 0.025, beta: 1.57, shields: 0.0914 }
    }
}

/// Collision parameters (eqs. 30–41). Defaults: the paper's k_c = 507, e_n = 0.3,
/// μ_c = 0.4, ϑ_r = 0.06.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CollisionParams {
    /// Spring stiffness k_c (eq. 31).
    pub k_c: f64,
    /// Normal restitution e_n in (0, 1] (eq. 32), particle–particle.
    pub e_n: f64,
    /// Normal restitution against the walls (default: `e_n`).
    pub e_n_wall: Option<f64>,
    /// Friction coefficient μ_c (eq. 35).
    pub mu_c: f64,
    /// Rolling friction coefficient ϑ_r (eq. 41).
    pub rolling: f64,
    /// Largest admitted overlap as a fraction of d_p; beyond it a step stops (default 0.2).
    pub max_overlap: f64,
    /// Neighbour-list skin as a fraction of d_p (default 0.3).
    pub skin: f64,
}

impl Default for CollisionParams {
    fn default() -> Self {
        Self { k_c: 507.0, e_n: 0.3, e_n_wall: None, mu_c: 0.4, rolling: 0.06, max_overlap: 0.2, skin: 0.3 }
    }
}

/// Which forces and torques are on. A preset (Table 4) fills every switch; any switch given
/// explicitly overrides it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ModelParams {
    /// "EL3", "EL3a" … "EL3f" (Table 4), or "dry" (collisions and body force only).
    pub preset: Preset,
    /// Drag law: "d1" (eq. 9), "d2" (eq. 12), "schiller_naumann", "stokes", "none".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drag: Option<DragChoice>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub undisturbed: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lift: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub added_mass: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub body: Option<bool>,
    /// Tangential collision force (eq. 35).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tangential: Option<bool>,
    /// Solve eq. 7 (angular velocity); without it no torque is computed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotation: Option<bool>,
    /// Hydrodynamic torque T_h (eq. 36).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hydro_torque: Option<bool>,
    /// Rolling torque T_r (eq. 41).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rolling: Option<bool>,
    /// "two_way" (default), "one_way" or "dry" (no fluid at all); resolved by the scene from
    /// its sections.
    pub coupling: Coupling,
}

impl Default for ModelParams {
    fn default() -> Self {
        Self {
            preset: Preset::EL3,
            drag: None,
            undisturbed: None,
            lift: None,
            added_mass: None,
            body: None,
            tangential: None,
            rotation: None,
            hydro_torque: None,
            rolling: None,
            coupling: Coupling::TwoWay,
        }
    }
}

/// Deposition kernel (eqs. 1–3). Widths are full widths at half maximum in units of d_p.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DepositionParams {
    /// δ_x, δ_y, δ_z in d_p (paper: 9, 3, 1.2).
    pub widths: [f64; 3],
    /// Cut-off ratio ε of eq. 3 (G(r_c) = ε G(0)); default 1e-3.
    pub epsilon: f64,
    /// "direct" (default: the Gaussian of each particle onto the nodes) or "two_step" (a
    /// compact kernel, then the separable Gaussian as three 1-D passes on the grid).
    pub method: DepositionMethod,
}

impl Default for DepositionParams {
    fn default() -> Self {
        Self { widths: [9.0, 3.0, 1.2], epsilon: 1e-3, method: DepositionMethod::Direct }
    }
}

/// DEM time stepping.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TimeParams {
    /// DEM step Δt_p; default: the largest step allowed by `min_steps_per_contact`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// DEM sub-steps per coupling step; 0 = as many as the Δt limit needs (default).
    pub substeps: u32,
    /// Required t_c/Δt_p (docs/physics.md: ≥ 10).
    pub min_steps_per_contact: f64,
    /// Largest dashpot step η_n Δt_p/m_eff. The dashpot enters the position update
    /// explicitly, and those of a particle's contacts add up in a packing: sedimented beds
    /// blow up above ≈ 0.65 (e_n ≤ 0.03 at t_c/Δt_p = 10), so 0.5 by default; a binary
    /// impact is stable up to 2.
    pub max_dashpot: f64,
    /// How a step integrates the contacts: "impulse" (default) or "verlet" ([`Scheme`]).
    pub scheme: Scheme,
    /// Frozen-bed spin-up (paper §2): before this simulated time the bed is frozen — no
    /// particle moves and no contact is computed — but the fluid still feels it: φ (eq. 42)
    /// and the feedback of eq. 44 of every mobile particle held at rest. The particles are
    /// released at this time, which is t = 0 of the paper's statistics (default 0: no
    /// spin-up). The run checkpoints at the release step, so that a family of cases on the
    /// same bed and flow can start from one spin-up.
    pub release: f64,
}

impl Default for TimeParams {
    fn default() -> Self {
        Self {
            dt: None,
            substeps: 0,
            min_steps_per_contact: 10.0,
            max_dashpot: 0.5,
            scheme: Scheme::Impulse,
            release: 0.0,
        }
    }
}

/// Domain and bed generation (paper section 2: hexagonal fixed layer + sedimentation).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BedParams {
    pub seed: u64,
    /// The mean bed surface ⟨z_b⟩ wanted (φ = 0.1, docs/physics.md "Bed statistics"),
    /// from which the particle count follows with [`SURFACE_PACKING`] (default 0.31: the
    /// paper's flow depth 1 over L_z = 1.31).
    pub depth: f64,
    /// Explicit particle count (overrides `depth`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub n_particles: Option<usize>,
    /// Diameters uniform in d_p (1 ± polydispersity); default 0 (monodisperse).
    pub polydispersity: f64,
    /// Particles from a file instead of a generated bed: a `.csv` or a LAMMPS data file
    /// ([`crate::bedfile`]; a relative path starts at the scene file's directory). The count
    /// and the diameters are the file's: `n_particles` and `polydispersity` are refused with
    /// it, `depth` and `seed` unused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub from: Option<String>,
    /// The LAMMPS atom types of a `from` data file that are fixed (the bottom layer).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fixed_types: Vec<u32>,
}

impl Default for BedParams {
    fn default() -> Self {
        Self { seed: 1, depth: 0.31, n_particles: None, polydispersity: 0.0, from: None, fixed_types: Vec::new() }
    }
}

/// The `[particles]` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ParticleParams {
    /// The box, Re_τ and G: the scene's `[domain]` (not a key of `[particles]`).
    #[serde(skip)]
    pub domain: Domain,
    pub physics: PhysicsParams,
    pub collision: CollisionParams,
    pub model: ModelParams,
    pub deposition: DepositionParams,
    pub time: TimeParams,
    pub bed: BedParams,
    /// Rayon pool size (default 1).
    pub threads: usize,
}

/// A model preset (`model.preset`): the Table 4 cases, or collisions and body force only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Preset {
    EL3,
    EL3a,
    EL3b,
    EL3c,
    EL3d,
    EL3e,
    EL3f,
    #[serde(rename = "dry")]
    Dry,
}

/// `model.drag`: a drag law or none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DragChoice {
    D1,
    D2,
    SchillerNaumann,
    Stokes,
    None,
}

impl DragChoice {
    pub fn law(self) -> Option<DragLaw> {
        match self {
            DragChoice::D1 => Some(DragLaw::D1),
            DragChoice::D2 => Some(DragLaw::D2),
            DragChoice::SchillerNaumann => Some(DragLaw::SchillerNaumann),
            DragChoice::Stokes => Some(DragLaw::Stokes),
            DragChoice::None => None,
        }
    }
}

/// `deposition.method`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepositionMethod {
    /// The Gaussian of each particle onto the nodes (eqs. 1–3).
    Direct,
    /// A compact kernel, then the separable Gaussian as three 1-D passes on the grid.
    TwoStep,
}

/// Drag closures (eqs. 9–15).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DragLaw {
    /// F_d1, eqs. 9–11 (volume-fraction correction Φ).
    D1,
    /// F_d2, eqs. 12–15 (near-bed drag, corrected eq. 15).
    D2,
    /// Isolated sphere, C_D = 24/Re (1 + 0.15 Re^0.687) (matches the settling reference table).
    SchillerNaumann,
    /// Stokes drag, Φ = 1.
    Stokes,
}

/// Coupling mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Coupling {
    TwoWay,
    OneWay,
    Dry,
}

/// The switches of eqs. 6–7 after presets and overrides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Model {
    pub undisturbed: bool,
    pub drag: Option<DragLaw>,
    pub lift: bool,
    pub added_mass: bool,
    pub body: bool,
    pub tangential: bool,
    pub rotation: bool,
    pub hydro_torque: bool,
    pub rolling: bool,
    pub coupling: Coupling,
}

impl Model {
    /// The Table 4 cases (and "dry": collisions and body force only).
    pub fn preset(name: Preset) -> Self {
        let el3 = Model {
            undisturbed: true,
            drag: Some(DragLaw::D2),
            lift: true,
            added_mass: true,
            body: true,
            tangential: true,
            rotation: true,
            hydro_torque: true,
            rolling: true,
            coupling: Coupling::TwoWay,
        };
        let no_rot = Model { rotation: false, hydro_torque: false, rolling: false, ..el3 };
        match name {
            Preset::EL3 => el3,
            Preset::EL3a => Model { drag: Some(DragLaw::D1), lift: false, ..el3 },
            Preset::EL3b => no_rot,
            Preset::EL3c => Model { tangential: false, ..no_rot },
            Preset::EL3d => Model { tangential: false, lift: false, drag: Some(DragLaw::D1), ..no_rot },
            Preset::EL3e => Model { lift: false, ..el3 },
            Preset::EL3f => Model { tangential: false, lift: false, ..no_rot },
            Preset::Dry => Model {
                undisturbed: false,
                drag: None,
                lift: false,
                added_mass: false,
                hydro_torque: false,
                coupling: Coupling::Dry,
                ..el3
            },
        }
    }

    /// Any hydrodynamic force or torque on (the fluid is needed).
    pub fn hydrodynamic(&self) -> bool {
        self.undisturbed || self.drag.is_some() || self.lift || self.added_mass || self.hydro_torque
    }
    /// Vorticity is needed (lift, eq. 16, or torque, eq. 37).
    pub fn needs_vorticity(&self) -> bool {
        self.lift || self.hydro_torque
    }
    /// The bed surface (δ) is needed: F_d2 and lift (eqs. 12–20).
    pub fn needs_bed(&self) -> bool {
        self.lift || self.drag == Some(DragLaw::D2)
    }
    /// The volume fraction at particles is needed: F_d1 (eq. 10).
    pub fn needs_phi(&self) -> bool {
        self.drag == Some(DragLaw::D1)
    }
    /// The fluid fields the enabled terms read ("model only what a scene requires"): u for
    /// any hydrodynamic term, ∇p only for F_un (eq. 8), ω only for lift or torque, Du/Dt
    /// only for added mass (eq. 21); none for a dry scene.
    pub fn fluid_fields(&self) -> schemas::FieldMask {
        use schemas::{Field, FieldMask};
        if !self.hydrodynamic() || self.coupling == Coupling::Dry {
            return FieldMask::EMPTY;
        }
        let mut f = FieldMask::of(&[Field::Velocity]);
        if self.undisturbed {
            f = f.with(Field::PressureGradient);
        }
        if self.needs_vorticity() {
            f = f.with(Field::Vorticity);
        }
        if self.added_mass {
            f = f.with(Field::MaterialAcceleration);
        }
        f
    }
}

/// How a DEM step integrates the contacts (`time.scheme`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// Contact impulses integrated along the step with matched contact constants: second
    /// order through contact onset and release, exact decay and phase per step (two pair
    /// passes per step, `solver` and `contact` module docs). The default.
    Impulse,
    /// Velocity Verlet with the contact forces sampled at the step ends, as LAMMPS' `fix
    /// nve/sphere` with a granular pair style: one pair pass per step, first order at contact
    /// onset and release (the dashpot force jumps there). Only without hydrodynamic terms.
    Verlet,
}

impl Scheme {
    /// The name a scene uses (`time.scheme`).
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Impulse => "impulse",
            Scheme::Verlet => "verlet",
        }
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The DEM's box: periodic in x, y; walls at `z0`, `z1` (from the scene's [`Domain`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub lx: f64,
    pub ly: f64,
    pub z0: f64,
    pub z1: f64,
}

/// Most neighbour cells a box may hold (20 × the paper's 4π × 4π/3 × 1.31).
pub const MAX_CELLS: f64 = 5e7;

/// Resident memory of the particle solver per particle (state, contacts, neighbour lists,
/// the coupling grid's share), measured: 92 MB for the 25 711 particles of
/// `scenes/scaled/el3-n7.toml` (2 threads, two-way, on its 90 160-node grid).
pub const BYTES_PER_PARTICLE: f64 = 3.3e3;

/// Validated parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub re_tau: f64,
    pub d_p: f64,
    pub beta: f64,
    pub shields: f64,
    pub g: [f64; 3],
    pub k_c: f64,
    pub e_n: f64,
    pub e_n_wall: f64,
    pub mu_c: f64,
    pub rolling: f64,
    pub max_overlap: f64,
    pub skin: f64,
    pub model: Model,
    /// Deposition FWHM widths, absolute (δ_i of eq. 1).
    pub widths: [f64; 3],
    pub epsilon: f64,
    /// Two-step (separable) deposition instead of the direct one.
    pub two_step: bool,
    /// DEM step.
    pub dt: f64,
    pub substeps: u32,
    pub min_steps_per_contact: f64,
    /// End of the frozen-bed spin-up (`time.release`).
    pub release: f64,
    pub max_dashpot: f64,
    pub scheme: Scheme,
    pub bounds: Bounds,
    pub seed: u64,
    pub n_particles: usize,
    /// Diameters within d_p (1 ± polydispersity): the generator's, or a file's extremes.
    pub polydispersity: f64,
    /// The file the particles come from (`bed.from`), with its fixed atom types; `None`: a
    /// generated bed.
    pub bed_from: Option<(std::path::PathBuf, Vec<u32>)>,
    pub threads: usize,
}

/// Numbers derived from the parameters (docs/physics.md), for `coupler explain`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derived {
    /// Ga = Re_τ d_p / √Θ.
    pub ga: f64,
    /// θ_cr = ½[0.22 Ga^−0.6 + 0.06 exp(−17.77 Ga^−0.6)].
    pub theta_cr: f64,
    pub shields_over_critical: f64,
    /// Exact linear-spring contact time of the smallest particle pair, √(m_eff(π²+ln²e_n)/k_c).
    pub t_c: f64,
    /// Largest admitted DEM step, min(t_c / min_steps_per_contact, max_dashpot m_eff/η_n).
    pub dt_limit: f64,
    pub dt: f64,
    pub n_particles: usize,
    /// Stokes response time (β + C_m) d_p² Re_τ / 18 (C_m = ½ with added mass, else 0).
    pub tau_p: f64,
    /// The mean bed surface ⟨z_b⟩ the count gives, N V_p/(L_x L_y SURFACE_PACKING).
    pub expected_bed_surface: f64,
    /// The restitution a particle pair has in fluid: the dashpot of eq. 32 is set from the
    /// particle masses (the paper), while the inertia includes the added mass C_m V_p (eq.
    /// 21), so the damping ratio is ζ √(β/(β + C_m)) ([`restitution_with_inertia`]):
    /// 0.357 for e_n = 0.3 at β = 1.57. Equal to e_n without added mass.
    pub e_n_in_fluid: f64,
}

impl Derived {
    /// `(name, value)` pairs for printing.
    pub fn rows(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("Ga", self.ga),
            ("theta_cr", self.theta_cr),
            ("Theta/theta_cr", self.shields_over_critical),
            ("t_c", self.t_c),
            ("dt_limit", self.dt_limit),
            ("dt", self.dt),
            ("n_particles", self.n_particles as f64),
            ("tau_p", self.tau_p),
            ("expected_bed_surface", self.expected_bed_surface),
            ("e_n_in_fluid", self.e_n_in_fluid),
        ]
    }
}

/// Solid depth N V_p/(L_x L_y) per unit of the settled bed's mean surface ⟨z_b⟩, as the bed
/// generator makes it (EL3 collision model, monodisperse d_p = 0.025): 0.577, measured with
/// `examples/bed_surface.rs` on the scaled box 1.68 × 0.70 (26 736 particles, seed 1:
/// ⟨z_b⟩ = 0.3223). It turns `bed.depth` (a wanted ⟨z_b⟩) into a particle count. The
/// paper's 1.3 M particles under ⟨z_b⟩ ≈ 0.31–0.325 are 0.62–0.65 (their bulk packing).
pub const SURFACE_PACKING: f64 = 0.577;

/// Most DEM sub-steps under one coupling step (beyond, the coupling step is a typo, not a
/// setting: 10⁹ sub-steps is hours of one DEM step each).
const MAX_SUBSTEPS: f64 = 1e9;

/// Particle volume π d³/6.
pub fn volume(d: f64) -> f64 {
    PI / 6.0 * d * d * d
}

/// The largest admitted DEM step: t_c/min_steps (docs/physics.md note on t_c) and the dashpot
/// step η_n Δt/m_eff ≤ max_dashpot, both for the smallest particle pair (m_eff = m/2, e_n)
/// and the smallest particle on a wall (m_eff = m, e_n of the wall).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLimit {
    pub t_c: f64,
    pub contact: f64,
    pub dashpot: f64,
}

impl StepLimit {
    pub fn new(m_min: f64, k: f64, e: [f64; 2], min_steps: f64, max_dashpot: f64) -> Self {
        let sides = [(0.5 * m_min, e[0]), (m_min, e[1])];
        let t_c = sides.iter().map(|&(m, e)| contact_time(m, k, e)).fold(f64::INFINITY, f64::min);
        // η/m_eff = 2ζ√(k/m_eff) (eq. 32)
        let rate = |&(m, e): &(f64, f64)| 2.0 * crate::contact::damping_ratio(e) * (k / m).sqrt();
        // no dashpot (e_n = 1, where ζ = −0): no bound
        let bound = |s: &(f64, f64)| if rate(s) > 0.0 { max_dashpot / rate(s) } else { f64::INFINITY };
        let dashpot = sides.iter().map(bound).fold(f64::INFINITY, f64::min);
        Self { t_c, contact: t_c / min_steps, dashpot }
    }

    pub fn dt(&self) -> f64 {
        self.contact.min(self.dashpot)
    }

    fn describe(&self, min_steps: f64, max_dashpot: f64) -> String {
        let dash = if self.dashpot.is_finite() { format!("{:.6e}", self.dashpot) } else { "∞".into() };
        format!(
            "<= {:.6e}: t_c/{min_steps} = {:.6e} (t_c = {:.6e}) and {max_dashpot}·m_eff/η_n = {dash} \
             (time.max_dashpot: the dashpots of a packing's contacts add up)",
            self.dt(),
            self.contact,
            self.t_c
        )
    }
}

/// The restitution of a linear spring–dashpot pair whose dashpot was set for e (eq. 32) and
/// whose inertia is `ratio` times the mass it was set with: ζ' = ζ/√ratio,
/// e' = exp(−π ζ'/√(1 − ζ'²)).
pub fn restitution_with_inertia(e: f64, ratio: f64) -> f64 {
    let z = crate::contact::damping_ratio(e) / ratio.sqrt();
    (-std::f64::consts::PI * z / (1.0 - z * z).sqrt()).exp()
}

/// Exact contact duration of the linear spring–dashpot (docs/physics.md note on t_c).
pub fn contact_time(m_eff: f64, k: f64, e: f64) -> f64 {
    let l = e.ln();
    (m_eff * (PI * PI + l * l) / k).sqrt()
}

/// Critical Shields number (docs/physics.md; Soulsby–Whitehouse form quoted by the paper).
pub fn theta_cr(ga: f64) -> f64 {
    let a = ga.powf(-0.6);
    0.5 * (0.22 * a + 0.06 * (-17.77 * a).exp())
}

impl ParticleParams {
    /// The one validation pass.
    pub fn validate(&self) -> Result<Config, ParamError> {
        let domain = self.domain.validate().map_err(|e| e.within("domain"))?;
        let p = &self.physics;
        let re_tau = domain.re_tau;
        let d_p = check::positive("physics.d_p", p.d_p)?;
        let beta = check::positive("physics.beta", p.beta)?;
        if beta == 1.0 {
            // eq. 22: Θ = u_τ²/(R g d_p) with R = β − 1 (a neutrally buoyant particle has none)
            return Err(ParamError::new(
                "physics.beta",
                beta,
                "a positive value other than 1 (the Shields number Θ is defined with R = β − 1, eq. 22)",
            ));
        }
        let shields = check::positive("physics.shields", p.shields)?;
        let c = &self.collision;
        let k_c = check::positive("collision.k_c", c.k_c)?;
        let e_n = check::in_left_open("collision.e_n", c.e_n, 0.0, 1.0)?;
        let e_n_wall = match c.e_n_wall {
            Some(e) => check::in_left_open("collision.e_n_wall", e, 0.0, 1.0)?,
            None => e_n,
        };
        let mu_c = check::non_negative("collision.mu_c", c.mu_c)?;
        let rolling = check::non_negative("collision.rolling", c.rolling)?;
        let max_overlap = check::in_left_open("collision.max_overlap", c.max_overlap, 0.0, 1.0)?;
        let skin = check::in_left_open("collision.skin", c.skin, 0.0, 2.0)?;

        let m = &self.model;
        let mut model = Model::preset(m.preset);
        if let Some(d) = m.drag {
            model.drag = d.law();
        }
        let set = |slot: &mut bool, v: Option<bool>| {
            if let Some(v) = v {
                *slot = v
            }
        };
        set(&mut model.undisturbed, m.undisturbed);
        set(&mut model.lift, m.lift);
        set(&mut model.added_mass, m.added_mass);
        set(&mut model.body, m.body);
        set(&mut model.tangential, m.tangential);
        set(&mut model.rotation, m.rotation);
        set(&mut model.hydro_torque, m.hydro_torque);
        set(&mut model.rolling, m.rolling);
        model.coupling = m.coupling;
        if !model.rotation {
            model.hydro_torque = false;
            model.rolling = false;
        }
        if model.coupling == Coupling::Dry && model.hydrodynamic() {
            return Err(ParamError::new(
                "model.coupling",
                "\"dry\"",
                "a model without hydrodynamic forces (use preset \"dry\" or switch them off)",
            ));
        }

        let dep = &self.deposition;
        for (i, w) in dep.widths.iter().enumerate() {
            check::positive(&format!("deposition.widths[{i}]"), *w)?;
        }
        let epsilon = check::in_left_open("deposition.epsilon", dep.epsilon, 0.0, 0.5)?;
        let widths = dep.widths.map(|w| w * d_p);
        let two_step = dep.method == DepositionMethod::TwoStep;
        // F_un (eq. 8) takes the constant G of the driving
        let g = match domain.forcing.constant_gradient() {
            Some(g) => g,
            None if model.undisturbed => {
                return Err(ParamError::new(
                    "domain.forcing",
                    format!("{:?}", domain.forcing),
                    "a pressure gradient while particles.model.undisturbed is on (F_un of eq. 8 takes a constant G)",
                ));
            }
            None => [0.0; 3],
        };

        let b = &self.bed;
        let (lx, ly, lz) = (domain.lx, domain.ly, domain.lz);
        let mut polydispersity = check::in_closed("bed.polydispersity", b.polydispersity, 0.0, 0.5)?;
        let file = match &b.from {
            Some(path) => {
                let with_file = |key: &str, value: String| {
                    ParamError::new(
                        key,
                        value,
                        "unset with bed.from (the file gives the particles and their diameters)",
                    )
                };
                if let Some(n) = b.n_particles {
                    return Err(with_file("bed.n_particles", n.to_string()));
                }
                if polydispersity != 0.0 {
                    return Err(with_file("bed.polydispersity", polydispersity.to_string()));
                }
                let f = crate::bedfile::BedFile::read(std::path::Path::new(path), &b.fixed_types, d_p)?;
                let (lo, hi) = f.diameter_range();
                polydispersity = (hi / d_p - 1.0).max(1.0 - lo / d_p);
                if polydispersity > 0.5 {
                    return Err(ParamError::new(
                        "physics.d_p",
                        d_p,
                        format!("within a factor 1 ± 0.5 of the diameters of bed.from ({lo} to {hi})"),
                    ));
                }
                f.particles(lx, ly, lz, beta)?;
                Some((path.into(), f.len()))
            }
            None if !b.fixed_types.is_empty() => {
                return Err(ParamError::new(
                    "bed.fixed_types",
                    format!("{:?}", b.fixed_types),
                    "empty without bed.from (the atom types of a LAMMPS data file)",
                ));
            }
            None => None,
        };
        let d_max = d_p * (1.0 + polydispersity);
        let cutoff = d_max * (1.0 + skin);
        for (key, l) in [("domain.lx", lx), ("domain.ly", ly)] {
            if l < 2.0 * cutoff {
                return Err(ParamError::new(key, l, format!(">= 2 (d_max + skin) = {}", 2.0 * cutoff)));
            }
        }
        if lz < 2.0 * d_max {
            return Err(ParamError::new("domain.lz", lz, format!(">= 2 d_max = {}", 2.0 * d_max)));
        }
        // the neighbour cells (of about the cut-off) tile the whole box and are swept at every
        // rebuild: lz = 1e5 made 1.3e8 of them and a set-up that did not end
        let cells = [lx, ly, lz].iter().map(|l| (l / cutoff).floor().max(1.0)).product::<f64>();
        if cells > MAX_CELLS {
            return Err(ParamError::new(
                "domain",
                format!("{lx} × {ly} × {lz} ({cells:e} neighbour cells of d_max (1 + skin) = {cutoff})"),
                format!("at most {MAX_CELLS:e} cells (the paper's box has 2.6e6): a smaller box"),
            ));
        }
        let n_particles = match (b.n_particles, &file) {
            (_, Some((_, n))) => *n,
            (Some(n), None) => n,
            (None, None) => {
                let depth = check::non_negative("bed.depth", b.depth)?;
                if depth > lz {
                    return Err(ParamError::new("bed.depth", depth, format!("<= domain.lz = {lz}")));
                }
                (SURFACE_PACKING * lx * ly * depth / volume(d_p)).round() as usize
            }
        };
        if n_particles > u32::MAX as usize / 2 {
            return Err(ParamError::new("bed.n_particles", n_particles, format!("<= {}", u32::MAX / 2)));
        }

        let t = &self.time;
        let min_steps = check::positive("time.min_steps_per_contact", t.min_steps_per_contact)?;
        let max_dashpot = check::positive("time.max_dashpot", t.max_dashpot)?;
        let d_min = d_p * (1.0 - polydispersity);
        let m_min = beta * volume(d_min);
        let lim = StepLimit::new(m_min, k_c, [e_n, e_n_wall], min_steps, max_dashpot);
        let dt = match t.dt {
            Some(dt) => {
                let dt = check::positive("time.dt", dt)?;
                if dt > lim.dt() {
                    return Err(ParamError::new("time.dt", dt, lim.describe(min_steps, max_dashpot)));
                }
                dt
            }
            None => lim.dt(),
        };
        let scheme = t.scheme;
        if scheme == Scheme::Verlet && model.hydrodynamic() {
            return Err(ParamError::new(
                "time.scheme",
                "\"verlet\"",
                "\"impulse\" while a hydrodynamic term is on (verlet: models with collisions and body force only)",
            ));
        }
        let threads = if self.threads == 0 { 1 } else { self.threads };
        check::int_in("threads", threads as i64, 1, 1024)?;

        Ok(Config {
            re_tau,
            d_p,
            beta,
            shields,
            g,
            k_c,
            e_n,
            e_n_wall,
            mu_c,
            rolling,
            max_overlap,
            skin,
            model,
            widths,
            epsilon,
            two_step,
            dt,
            substeps: t.substeps,
            release: check::non_negative("time.release", t.release)?,
            min_steps_per_contact: min_steps,
            max_dashpot,
            scheme,
            bounds: Bounds { lx, ly, z0: 0.0, z1: lz },
            seed: b.seed,
            n_particles,
            polydispersity,
            bed_from: file.map(|(path, _)| (path, b.fixed_types.clone())),
            threads,
        })
    }
}

impl Config {
    /// Derived numbers (docs/physics.md, "Parameters and derived numbers").
    pub fn derived(&self) -> Derived {
        let ga = self.re_tau * self.d_p / self.shields.sqrt();
        let th = theta_cr(ga);
        let d_min = self.d_p * (1.0 - self.polydispersity);
        let m_min = self.beta * volume(d_min);
        let lim =
            StepLimit::new(m_min, self.k_c, [self.e_n, self.e_n_wall], self.min_steps_per_contact, self.max_dashpot);
        let c_m = if self.model.added_mass { 0.5 } else { 0.0 };
        Derived {
            ga,
            theta_cr: th,
            shields_over_critical: self.shields / th,
            t_c: lim.t_c,
            dt_limit: lim.dt(),
            dt: self.dt,
            n_particles: self.n_particles,
            tau_p: (self.beta + c_m) * self.d_p * self.d_p * self.re_tau / 18.0,
            expected_bed_surface: self.n_particles as f64 * volume(self.d_p)
                / (self.bounds.lx * self.bounds.ly * SURFACE_PACKING),
            e_n_in_fluid: restitution_with_inertia(self.e_n, (self.beta + c_m) / self.beta),
        }
    }

    /// The particle solver's memory in bytes, estimated: [`BYTES_PER_PARTICLE`] per particle.
    pub fn memory_estimate(&self) -> f64 {
        BYTES_PER_PARTICLE * self.n_particles as f64
    }

    /// The DEM sub-steps under a coupling step `dt` (`time.substeps`, or as many as the step
    /// limit needs) and their length; `Err` with the allowed range when the length exceeds
    /// the limit (too few explicit sub-steps).
    pub fn substeps(&self, dt: f64) -> Result<(usize, f64), ParamError> {
        let needed = (dt / self.dt * (1.0 - 1e-12)).ceil().max(1.0);
        if self.substeps == 0 && (needed > MAX_SUBSTEPS || needed.is_nan()) {
            return Err(ParamError::new(
                "time.substeps",
                format!("{needed:e} (derived)"),
                format!("at most {MAX_SUBSTEPS:e} DEM sub-steps per coupling step: run.dt = {dt:e} is too long"),
            ));
        }
        let n = if self.substeps > 0 { self.substeps as usize } else { needed as usize };
        let h = dt / n as f64;
        let limit = self.derived().dt_limit;
        if !(h > 0.0 && h <= limit * (1.0 + 1e-12)) {
            return Err(ParamError::new(
                "time.substeps",
                n,
                format!(
                    "at least {:e} for the coupling step {dt:e}: the DEM step dt/{n} = {h:.6e} is outside (0, {limit:.6e}] \
                     (t_c/{}, time.max_dashpot)",
                    (dt / limit).ceil(),
                    self.min_steps_per_contact
                ),
            ));
        }
        Ok((n, h))
    }

    /// Acceleration scale of the body force: F_b = V_p (β_i − 1)/(β − 1) · 1/(Θ d_p) e_g, which
    /// is eq. 22 for the reference particle and scales with volume and density otherwise.
    pub fn body_force(&self, d: f64, beta_i: f64) -> f64 {
        volume(d) * (beta_i - 1.0) / ((self.beta - 1.0) * self.shields * self.d_p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn el3_derived_numbers_match_table_2() {
        let c = ParticleParams::default().validate().unwrap();
        let d = c.derived();
        // Table 2 prints Ga and θ_cr to three significant figures.
        assert!((d.ga - 14.9).abs() < 0.05, "Ga = {}", d.ga);
        assert!((d.theta_cr - 0.0227).abs() < 5e-5, "theta_cr = {}", d.theta_cr);
        assert!(d.t_c / d.dt >= 10.0 - 1e-12);
        // the dashpot of the particle masses under the added-mass inertia (β + ½)/β
        assert!((d.e_n_in_fluid - 0.357).abs() < 5e-4, "e_n in fluid = {}", d.e_n_in_fluid);
        assert!((restitution_with_inertia(0.3, 1.0) - 0.3).abs() < 1e-14);
    }

    #[test]
    fn bad_inputs_name_key_value_and_range() {
        let mut p = ParticleParams::default();
        p.collision.e_n = 1.5;
        assert_eq!(p.validate().unwrap_err().to_string(), "invalid `collision.e_n` = 1.5: allowed (0, 1]");
        let mut p = ParticleParams::default();
        p.physics.d_p = -1.0;
        assert_eq!(p.validate().unwrap_err().key, "physics.d_p");
        let mut p = ParticleParams::default();
        p.collision.mu_c = -0.1;
        assert_eq!(p.validate().unwrap_err().key, "collision.mu_c");
        // a box of more neighbour cells than the solver sweeps in reasonable time
        let mut p = ParticleParams::default();
        p.domain.lz = 1e5;
        let e = p.validate().unwrap_err();
        assert!(e.key == "domain" && e.value.contains("neighbour cells"), "{e}");
        // neutrally buoyant: no Shields number (before: a NaN body force, a bed that never settled)
        let mut p = ParticleParams::default();
        p.physics.beta = 1.0;
        let e = p.validate().unwrap_err();
        assert!(e.key == "physics.beta" && e.allowed.contains("R = β − 1"), "{e}");
        let mut p = ParticleParams::default();
        p.time.dt = Some(1.0);
        let e = p.validate().unwrap_err();
        assert_eq!(e.key, "time.dt");
        assert!(e.allowed.contains("t_c/10"), "{e}");
        // e_n → 0: the dashpot bounds the step below t_c/10, and says so
        let mut p = ParticleParams::default();
        p.collision.e_n = 0.01;
        let cfg = p.validate().unwrap();
        let m = cfg.beta * volume(cfg.d_p);
        let eta = 2.0 * crate::contact::damping_ratio(0.01) * (cfg.k_c * 0.5 * m).sqrt();
        assert!((cfg.dt * eta / (0.5 * m) - 0.5).abs() < 1e-12 && cfg.dt < cfg.derived().t_c / 10.0);
        p.time.dt = Some(1.1 * cfg.dt);
        let e = p.validate().unwrap_err();
        assert!(e.key == "time.dt" && e.allowed.contains("time.max_dashpot"), "{e}");
        p.time.max_dashpot = 0.0;
        assert_eq!(p.validate().unwrap_err().key, "time.max_dashpot");
        // closed choices are enums: an unknown name fails at the parse, naming the choices
        let e = toml::from_str::<ParticleParams>("[model]\npreset = \"EL9\"").unwrap_err().to_string();
        assert!(e.contains("unknown variant `EL9`") && e.contains("EL3f"), "{e}");
        let e = toml::from_str::<ParticleParams>("[model]\ndrag = \"magic\"").unwrap_err().to_string();
        assert!(e.contains("unknown variant `magic`") && e.contains("schiller_naumann"), "{e}");
        let e = toml::from_str::<ParticleParams>("[time]\nscheme = \"leapfrog\"").unwrap_err().to_string();
        assert!(e.contains("unknown variant `leapfrog`") && e.contains("`impulse` or `verlet`"), "{e}");
        // the Verlet scheme only without hydrodynamic terms
        let mut p = ParticleParams::default();
        p.time.scheme = Scheme::Verlet;
        let e = p.validate().unwrap_err();
        assert!(e.key == "time.scheme" && e.allowed.contains("hydrodynamic"), "{e}");
        p.model.preset = Preset::Dry;
        p.model.coupling = Coupling::Dry;
        assert_eq!(p.validate().expect("dry verlet").scheme, Scheme::Verlet);
        // the box is the scene's [domain]: its keys keep their path inside a section
        let mut p = ParticleParams::default();
        p.domain.lx = 0.01;
        let e = p.validate().unwrap_err().within("particles");
        assert_eq!(e.key, "domain.lx", "{e}");
        assert!(toml::from_str::<ParticleParams>("[bed]\nlx = 1.0").is_err());
    }

    #[test]
    fn toml_rejects_unknown_keys_and_fills_defaults() {
        let p: ParticleParams = toml::from_str("[collision]\ne_n = 0.5\n[model]\npreset = \"EL3b\"").unwrap();
        let c = p.validate().unwrap();
        assert_eq!(c.e_n, 0.5);
        assert!(!c.model.rotation && c.model.tangential && c.model.lift);
        assert!(toml::from_str::<ParticleParams>("[collision]\nk = 1").is_err());
    }

    #[test]
    fn presets_follow_table_4() {
        use Preset::*;
        let m = Model::preset;
        assert_eq!(m(EL3a).drag, Some(DragLaw::D1));
        assert!(!m(EL3a).lift && m(EL3a).rotation);
        assert!(!m(EL3c).tangential && !m(EL3c).rotation && m(EL3c).lift);
        assert!(!m(EL3d).lift && m(EL3d).drag == Some(DragLaw::D1) && !m(EL3d).tangential);
        assert!(!m(EL3e).lift && m(EL3e).rotation && m(EL3e).tangential);
        assert!(!m(EL3f).lift && !m(EL3f).tangential && !m(EL3f).rotation);
        assert!(!m(Dry).hydrodynamic());
    }
}
