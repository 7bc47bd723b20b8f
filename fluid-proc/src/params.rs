//! The `[fluid]` section of a scene: the SEM solver's parameters, their defaults, one
//! validation pass, and the derived numbers (grid size, Δt limit from the CFL number).
//!
//! Defaults are the paper's case (Guan et al. 2021, Table 2; docs/physics.md): Re_τ = 180, the
//! box 4π × 4π/3 × 1.31, 30 × 30 × 13 elements of order 11, no-slip bed, free-slip top,
//! BDF3/EXT3, 3/2 dealiasing, constant G = (1, 0, 0), fast diagonalisation.

use crate::gll::{ORDER_MAX, ORDER_MIN};
use crate::mesh::{BoxMesh, geometric_bounds};
use schemas::ParamError;
use schemas::error::check;
pub use schemas::{Domain, Forcing};
use serde::{Deserialize, Serialize};

/// Wall condition at the bottom or top of z.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallBc {
    /// u = v = w = 0.
    NoSlip,
    /// w = 0, ∂u/∂z = ∂v/∂z = 0.
    FreeSlip,
}

/// How the time derivative of the imposed dilatation Q (eq. 42) enters the pressure
/// gradient and Du/Dt sent to the particles ([`crate::solver::FluidSolver::pressure_gradient`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CoupledDilatation {
    /// Backward Euler, (Q^{n+1} − Q^n)/Δt: first order, and the weakest response of the BDF
    /// family to a mode alternating from step to step (2/Δt; BDF2 4/Δt, BDF3 6.7/Δt). The
    /// default: with the one-step lag of the partitioned coupling, BDF3's response to a
    /// packed bed's collective motion exceeds the particles' inertia and the released bed
    /// blows up (the lagged added-mass instability, docs/physics.md §5.2, D22).
    BackwardEuler,
    /// The fluid's own BDFk (the pressure of the projection, unchanged).
    Bdf,
}

/// Velocity–pressure splitting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Splitting {
    /// PN–PN with the high-order pressure boundary condition (Tomboulides, Lee & Orszag
    /// 1997; Karniadakis, Israeli & Orszag 1991).
    PnPn,
    /// PN–PN−2 (Maday & Patera 1989; Fischer 1997; Nek5000's "PN-PN-2"): pressure of order
    /// N − 2 on the Gauss–Legendre nodes, incremental pressure correction; the weak
    /// divergence constraint D u = Q̃ (eq. 42) holds to `pcg_tol` ([`crate::pnpn2`]).
    #[serde(rename = "pn_pn2")]
    PnPn2,
}

/// Pressure and velocity solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolverKind {
    /// Fast diagonalisation: exact direct solves (default).
    Fdm,
    /// Jacobi-preconditioned conjugate gradients, for comparison.
    Pcg,
}

/// Base profile of the laminar-type initial conditions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseProfile {
    /// The exact laminar solution under G (closed or open channel).
    Laminar,
    /// Reichardt's turbulent mean profile scaled to the wall units (a shorter transient).
    Reichardt,
}

/// Initial condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum Initial {
    Rest,
    /// The exact laminar profile for the forcing and wall conditions.
    Laminar,
    /// A base profile plus divergence-free streamwise-vortex and streak perturbations of
    /// relative amplitude `amplitude` (seeded: same seed ⇒ same field) that trigger
    /// turbulence at Re_τ = 180.
    Perturbed {
        base: BaseProfile,
        amplitude: f64,
        /// A non-negative integer (signed here so that a negative one is named by
        /// validation: serde loses the key inside this tagged table).
        seed: i64,
        /// Height of the flow's floor (default 0): at rest below it, the base profile and the
        /// perturbations over [floor, lz] above it — the surface of a bed that fills the
        /// bottom of the box (Reichardt's profile only).
        #[serde(default)]
        floor: f64,
    },
    /// The velocity of a recorded flow: the `fluid/fields` sample of a recording (`path`,
    /// relative to the working directory) at `step` (default: its last sample holding u),
    /// interpolated onto this mesh ([`crate::regrid`]) — another order, element count or z
    /// grading of the same box. The run starts at t = 0 from it; the file is read by the
    /// process shell (`coupler serve`), which hands the velocity to
    /// [`FluidSolver::set_initial_velocity`](crate::FluidSolver::set_initial_velocity).
    /// (A run continued bit for bit is `coupler run --restart`, not an initial condition.)
    Field {
        path: String,
        #[serde(default)]
        step: Option<u64>,
    },
}

/// The `[fluid]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FluidParams {
    /// The box, Re_τ (ν = 1/Re_τ) and the driving: the scene's `[domain]`, shared with the
    /// particles (not a key of `[fluid]`).
    #[serde(skip)]
    pub domain: Domain,
    /// Elements in x, y, z (default 30, 30, 13).
    pub ex: usize,
    pub ey: usize,
    pub ez: usize,
    /// GLL order N, 2..=16 (default 11).
    pub order: usize,
    /// Ratio of successive z element heights, bottom to top (default 1: uniform; > 1
    /// refines towards the bed). Ignored when `z_bounds` is given.
    pub z_stretch: f64,
    /// Explicit z element boundaries (ez + 1 values from z0 to z1), optional.
    pub z_bounds: Option<Vec<f64>>,
    /// Bottom wall (default no_slip).
    pub bottom: WallBc,
    /// Top wall (default free_slip: the open channel).
    pub top: WallBc,
    /// BDF/EXT order k = 1..=3 (default 3).
    pub bdf_order: usize,
    /// Time order of the divergence source Q = −(1/φ_f) Dφ_f/Dt (eq. 42), 1..=bdf_order
    /// (default 1): 1 = (φ_f^{n+1} − φ_f^n)/Δt + u^n·∇φ_f, k > 1 = BDFk of φ_f with the EXTk
    /// velocity. Q acts with an O(1) gain per step whatever Δt, and the extrapolation
    /// weights of k > 1 make particle-coupled packed beds blow up in a few tens of steps;
    /// k > 1 is for smooth prescribed φ_f (temporal convergence studies).
    pub source_order: usize,
    /// The dilatation's time derivative in ∇p and Du/Dt as the particles get them (default
    /// backward_euler; the fluid's own velocity is the same either way).
    pub coupled_dilatation: CoupledDilatation,
    /// Splitting (default pn_pn).
    pub splitting: Splitting,
    /// 3/2 over-integration of the convective term (default true).
    pub dealias: bool,
    /// Linear solver (default fdm).
    pub solver: SolverKind,
    /// PCG relative residual tolerance (default 1e-10) and iteration cap (default 2000): of
    /// the PCG solves (`solver = pcg`) and, with `splitting = pn_pn2`, of the pressure
    /// operator E for either solver (1e-14..=0.1 there: the divergence constraint holds to
    /// this tolerance).
    pub pcg_tol: f64,
    pub pcg_max_iter: usize,
    /// Largest admissible CFL number of a step; a larger one is an error (default 0.5).
    pub cfl_max: f64,
    /// Initial condition (default laminar).
    pub initial: Initial,
    /// Rayon threads of the solver (default 1).
    pub threads: usize,
}

impl Default for FluidParams {
    fn default() -> Self {
        Self {
            domain: Domain::default(),
            ex: 30,
            ey: 30,
            ez: 13,
            order: 11,
            z_stretch: 1.0,
            z_bounds: None,
            bottom: WallBc::NoSlip,
            top: WallBc::FreeSlip,
            bdf_order: 3,
            source_order: 1,
            coupled_dilatation: CoupledDilatation::BackwardEuler,
            splitting: Splitting::PnPn,
            dealias: true,
            solver: SolverKind::Fdm,
            pcg_tol: 1e-10,
            pcg_max_iter: 2000,
            cfl_max: 0.5,
            initial: Initial::Laminar,
            threads: 1,
        }
    }
}

/// Parameters after validation: the only way to build a solver.
#[derive(Debug, Clone, PartialEq)]
pub struct FluidConfig {
    pub params: FluidParams,
    /// Viscosity 1/Re_τ.
    pub nu: f64,
    /// z element boundaries (resolved from `z_bounds` or `z_stretch`).
    pub z_bounds: Vec<f64>,
}

/// Numbers derived from a configuration (for `explain` and scene checks).
#[derive(Debug, Clone, PartialEq)]
pub struct MeshNumbers {
    /// Unique GLL nodes (the coupling grid): (Ex N) (Ey N) (Ez N + 1).
    pub grid_points: usize,
    /// Points counted per element, E (N+1)³ (Nek5000's count).
    pub element_points: usize,
    /// Smallest node spacing per direction.
    pub min_spacing: [f64; 3],
}

/// Resident memory of the fluid solver per unique grid node (fields, BDF history, workspace),
/// measured: 119 MB at 90 160 nodes (`scenes/scaled/el3-n7.toml`, order 7, 2 threads).
pub const BYTES_PER_NODE: f64 = 1.32e3;

/// Most nodes along one axis (fdm.rs: dense n × n bases, an O(n³) eigensolve per axis); the
/// paper's mesh has 331.
pub const AXIS_NODES_MAX: usize = 4097;

impl FluidParams {
    /// Unique GLL nodes along x, y (periodic: E N) and z (E N + 1).
    pub fn axis_nodes(&self) -> [usize; 3] {
        [self.ex * self.order, self.ey * self.order, self.ez * self.order + 1]
    }

    /// The one validation pass; errors name the key (`fluid.<key>`), the value and the range.
    pub fn validate(&self) -> Result<FluidConfig, ParamError> {
        self.domain.validate().map_err(|e| e.within("domain"))?;
        self.validate_inner().map_err(|e| e.within("fluid"))
    }

    fn validate_inner(&self) -> Result<FluidConfig, ParamError> {
        let lz = self.domain.lz;
        for (k, v) in [("ex", self.ex), ("ey", self.ey), ("ez", self.ez)] {
            check::int_in(k, v as i64, 1, 100_000)?;
        }
        check::int_in("order", self.order as i64, ORDER_MIN as i64, ORDER_MAX as i64)?;
        check::int_in("bdf_order", self.bdf_order as i64, 1, 3)?;
        check::int_in("source_order", self.source_order as i64, 1, self.bdf_order as i64)?;
        check::in_left_open("cfl_max", self.cfl_max, 0.0, 2.0)?;
        check::int_in("threads", self.threads as i64, 1, 1024)?;
        check::in_left_open("pcg_tol", self.pcg_tol, 0.0, 1.0)?;
        check::int_in("pcg_max_iter", self.pcg_max_iter as i64, 1, 1_000_000)?;
        if self.splitting == Splitting::PnPn2 && !(self.pcg_tol >= 1e-14 && self.pcg_tol <= 0.1) {
            return Err(ParamError::new(
                "pcg_tol",
                self.pcg_tol,
                "a value in [1e-14, 0.1] with splitting = pn_pn2 (below 1e-14 the pressure solve cannot converge)",
            ));
        }
        let z_bounds = match &self.z_bounds {
            Some(b) => {
                if b.len() != self.ez + 1 {
                    return Err(ParamError::new(
                        "z_bounds",
                        format!("{} values", b.len()),
                        format!("exactly ez + 1 = {}", self.ez + 1),
                    ));
                }
                if b[0] != 0.0 || b[self.ez] != lz {
                    return Err(ParamError::new("z_bounds", format!("{b:?}"), format!("from 0 to domain.lz = {lz}")));
                }
                if let Some(i) = (1..b.len()).find(|&i| !(b[i] > b[i - 1] && b[i].is_finite())) {
                    return Err(ParamError::new(format!("z_bounds[{i}]"), b[i], "finite and strictly increasing"));
                }
                b.clone()
            }
            None => {
                check::in_closed("z_stretch", self.z_stretch, 0.05, 20.0)?;
                geometric_bounds(0.0, lz, self.ez, self.z_stretch)
            }
        };
        let h_min = (1..z_bounds.len()).map(|i| z_bounds[i] - z_bounds[i - 1]).fold(f64::INFINITY, f64::min);
        if h_min < 1e-6 * lz {
            let (key, value) = match &self.z_bounds {
                Some(_) => ("z_bounds", "given".to_string()),
                None => ("z_stretch", format!("{} with ez = {}", self.z_stretch, self.ez)),
            };
            return Err(ParamError::new(
                key,
                value,
                format!(
                    "z elements of at least 1e-6 of the height (smallest {h_min:e}): fewer elements (ez) or a \
                     milder z_stretch"
                ),
            ));
        }
        if let Initial::Field { path, .. } = &self.initial
            && path.trim().is_empty()
        {
            return Err(ParamError::new("initial.path", "\"\"", "the path of a recording with a fluid/fields sample"));
        }
        if let Initial::Perturbed { amplitude, floor, base, seed } = self.initial {
            if seed < 0 {
                return Err(ParamError::new("initial.seed", seed, "a non-negative integer"));
            }
            check::in_closed("initial.amplitude", amplitude, 0.0, 10.0)?;
            check::in_closed("initial.floor", floor, 0.0, 0.9 * lz)?;
            if floor > 0.0 && base != BaseProfile::Reichardt {
                return Err(ParamError::new("initial.floor", floor, "0 unless initial.base = \"reichardt\""));
            }
        }
        // The fast-diagonalisation solver holds dense bases per axis (fdm.rs): cap each axis.
        let axis_nodes = self.axis_nodes();
        for ((k, e, axis), n) in
            [("ex", self.ex, "x"), ("ey", self.ey, "y"), ("ez", self.ez, "z")].into_iter().zip(axis_nodes)
        {
            if n > AXIS_NODES_MAX {
                return Err(ParamError::new(
                    k,
                    format!("{e} (with order = {}: {n} nodes along {axis})", self.order),
                    format!(
                        "at most {AXIS_NODES_MAX} nodes per axis: the fast-diagonalisation solver stores dense n × n \
                         bases per axis and factors them in O(n³)"
                    ),
                ));
            }
        }
        // cap the grid well above the paper's 15.7 M unique nodes
        let nodes = axis_nodes.iter().map(|&n| n as f64).product::<f64>();
        if nodes > 5e8 {
            let gb = nodes * BYTES_PER_NODE / 1e9;
            return Err(ParamError::new(
                "ex·ey·ez",
                format!("{nodes:e} unique nodes (≈ {gb:.0} GB)"),
                "at most 5e8 nodes",
            ));
        }
        Ok(FluidConfig { params: self.clone(), nu: 1.0 / self.domain.re_tau, z_bounds })
    }
}

impl FluidConfig {
    pub fn mesh(&self) -> BoxMesh {
        let p = &self.params;
        BoxMesh::new(p.order, p.domain.lx, p.domain.ly, p.ex, p.ey, self.z_bounds.clone())
    }

    pub fn derived(&self) -> MeshNumbers {
        let p = &self.params;
        let n = p.order;
        let mesh = self.mesh();
        let min_spacing = std::array::from_fn(|d| mesh.axes[d].spacing.iter().copied().fold(f64::INFINITY, f64::min));
        MeshNumbers {
            grid_points: p.axis_nodes().iter().product(),
            element_points: p.ex * p.ey * p.ez * (n + 1).pow(3),
            min_spacing,
        }
    }

    /// The solver's memory in bytes, estimated: [`BYTES_PER_NODE`] per unique node, and the
    /// fast-diagonalisation bases (three solvers, S and Sᵀ per axis, and the construction's
    /// four dense matrices of the largest axis).
    pub fn memory_estimate(&self) -> f64 {
        let n = self.params.axis_nodes().map(|n| n as f64);
        let squares = n.map(|n| n * n);
        let dense = 3.0 * 2.0 * squares.iter().sum::<f64>() + 4.0 * squares.iter().copied().fold(0.0, f64::max);
        BYTES_PER_NODE * n.iter().product::<f64>() + 8.0 * dense
    }

    /// Largest Δt with CFL ≤ cfl_max for a uniform velocity of magnitude `u` along each
    /// direction: Δt = cfl_max / Σ_d (u / Δx_d,min).
    pub fn dt_limit(&self, u: [f64; 3]) -> f64 {
        let s = self.derived().min_spacing;
        let rate: f64 = (0..3).map(|d| u[d].abs() / s[d]).sum();
        if rate > 0.0 { self.params.cfl_max / rate } else { f64::INFINITY }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_give_the_paper_grid() {
        let c = FluidParams::default().validate().unwrap();
        let d = c.derived();
        assert_eq!(d.grid_points, 330 * 330 * 144);
        assert_eq!(d.element_points, 30 * 30 * 13 * 12 * 12 * 12);
        assert!((d.element_points as f64 - 20.2e6).abs() < 0.1e6);
        assert!(c.dt_limit([20.0, 0.0, 0.0]) > 0.0);
    }

    #[test]
    fn bad_input_names_key_value_and_range() {
        let p = FluidParams { order: 17, ..Default::default() };
        let e = p.validate().unwrap_err();
        assert_eq!((e.key.as_str(), e.value.as_str()), ("fluid.order", "17"));
        assert_eq!(e.allowed, "an integer in 2..=16");
        let domain = |lx, re_tau| Domain { lx, re_tau, ..Domain::default() };
        let bad_lx = FluidParams { domain: domain(-1.0, 180.0), ..Default::default() };
        assert_eq!(bad_lx.validate().unwrap_err().key, "domain.lx");
        assert_eq!(FluidParams { ez: 0, ..Default::default() }.validate().unwrap_err().key, "fluid.ez");
        assert_eq!(FluidParams { cfl_max: 5.0, ..Default::default() }.validate().unwrap_err().key, "fluid.cfl_max");
        let bad_re = FluidParams { domain: domain(1.0, f64::NAN), ..Default::default() };
        assert_eq!(bad_re.validate().unwrap_err().key, "domain.re_tau");
        assert_eq!(
            FluidParams { ez: 100, z_stretch: 20.0, ..Default::default() }.validate().unwrap_err().key,
            "fluid.z_stretch"
        );
        let zb = FluidParams { ez: 2, z_bounds: Some(vec![0.0, 2.0, 1.31]), ..Default::default() };
        assert_eq!(zb.validate().unwrap_err().key, "fluid.z_bounds[2]");
        let pn2 = FluidParams { splitting: Splitting::PnPn2, pcg_tol: 1e-16, ..Default::default() };
        let e = pn2.validate().unwrap_err();
        assert_eq!((e.key.as_str(), e.value.as_str()), ("fluid.pcg_tol", "0.0000000000000001"));
        assert!(e.allowed.contains("[1e-14, 0.1]"), "{}", e.allowed);
        assert!(FluidParams { splitting: Splitting::PnPn2, ..Default::default() }.validate().is_ok());
        // meshes `explain` accepted and the solver could not build (issue 16): an allocation
        // panic (order 16, ez = 2000: a dense 32 001² basis along z) and an abort (ex = 100 000)
        let e = FluidParams { order: 16, ez: 2000, z_stretch: 1.0, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.key, "fluid.ez");
        assert!(e.value.contains("32001 nodes along z") && e.allowed.contains("at most 4097"), "{e}");
        let e = FluidParams { ex: 100_000, ..Default::default() }.validate().unwrap_err();
        assert!(e.key == "fluid.ex" && e.value.contains("along x"), "{e}");
    }

    /// The memory estimate grows with the nodes and with the square of the longest axis.
    #[test]
    fn memory_estimate_counts_nodes_and_dense_bases() {
        let small = FluidParams { ex: 4, ey: 5, ez: 13, order: 7, ..Default::default() }.validate().unwrap();
        let e = small.memory_estimate();
        let nodes = small.derived().grid_points as f64;
        assert!(e > BYTES_PER_NODE * nodes && e < 1.1 * BYTES_PER_NODE * nodes, "{e}");
        let long = FluidParams { ex: 4, ey: 5, ez: 256, order: 16, ..Default::default() }.validate().unwrap();
        let nz = (256 * 16 + 1) as f64;
        assert!(long.memory_estimate() > 8.0 * 10.0 * nz * nz, "{}", long.memory_estimate());
    }

    #[test]
    fn unknown_keys_are_rejected_and_defaults_filled() {
        let p: FluidParams = serde_json::from_str(r#"{"order": 7}"#).unwrap();
        assert_eq!(p.order, 7);
        assert_eq!(p.ex, 30);
        assert!(serde_json::from_str::<FluidParams>(r#"{"ordr": 7}"#).is_err());
        // the box, Re_τ and the driving are the scene's [domain]
        assert!(serde_json::from_str::<FluidParams>(r#"{"lx": 7}"#).is_err());
        assert!(serde_json::from_str::<FluidParams>(r#"{"bottom": "sticky"}"#).is_err());
        let p: FluidParams = serde_json::from_str(r#"{"splitting": "pn_pn2"}"#).unwrap();
        assert_eq!(p.splitting, Splitting::PnPn2);
        assert!(serde_json::from_str::<FluidParams>(r#"{"splitting": "pn_pn3"}"#).is_err());
    }
}
