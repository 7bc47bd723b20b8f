//! `stokes-tracers`: a minimal *external* particle solver. It is not the DEM: point particles
//! with Stokes drag of response time τ and a settling velocity w_s, fluid velocity sampled at
//! the nearest coupling node, no collisions. It exists to show that any executable speaking
//! the schema can take the particle role (`executables.particle` in a scene).
//!
//! Model (per particle, fluid velocity u frozen over a sub-step h):
//! dv/dt = (u − w_s e_z − v)/τ, solved exactly: v ← v∞ + (v − v∞) e^(−h/τ),
//! x ← x + v∞ h + (v − v∞) τ (1 − e^(−h/τ)), v∞ = u − w_s e_z. Periodic in x, y; the walls
//! stop a particle (z clamped, w = 0). Two-way: φ and f_pf = (m/τ)(v∞ − v)… deposited at
//! the nearest node, divided by its quadrature weight (conservative by construction).
//! Settings in the scene's `[external_particles.settings]`: n, tau, w_s, seed, z0, z1 (release band).

use anyhow::{Context, Result, bail};
use clap::Parser;
use schemas::diagnostics::Diagnostic;
use schemas::solver::{CoupledSolver, Diagnostics, Role, SolverError};
use schemas::{CouplingGrid, Field, FieldMask, FieldsMut, FieldsRef};
use serde::Deserialize;

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(clap::Subcommand)]
enum Cmd {
    /// Serve the particle role of a run (the only command).
    Serve(transport::shell::ServeArgs),
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Params {
    n: usize,
    tau: f64,
    w_s: f64,
    seed: u64,
    z0: f64,
    z1: f64,
    /// Particle volume (for φ and the feedback mass).
    volume: f64,
    density_ratio: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self { n: 1000, tau: 0.05, w_s: 0.5, seed: 1, z0: 0.3, z1: 0.9, volume: 1e-5, density_ratio: 2.65 }
    }
}

struct Tracers {
    p: Params,
    two_way: bool,
    grid: Option<CouplingGrid>,
    /// x, y, z, u, v, w per particle (SoA).
    s: [Vec<f64>; 6],
    /// Last sub-step's drag per particle, for the feedback.
    drag: [Vec<f64>; 3],
}

/// splitmix64: a tiny seeded generator, enough for initial positions.
fn uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// Index of the nearest coordinate in a sorted array (periodic when `period` is given).
fn nearest(c: &[f64], x: f64, period: Option<f64>) -> usize {
    let i = c.partition_point(|v| *v < x);
    let cand = [i.saturating_sub(1), i.min(c.len() - 1)];
    let mut best = cand[0];
    for k in cand {
        if (c[k] - x).abs() < (c[best] - x).abs() {
            best = k;
        }
    }
    if let Some(l) = period
        && i == c.len()
        && (x - l - c[0]).abs() < (c[best] - x).abs()
    {
        return 0;
    }
    best
}

impl Tracers {
    fn node(&self, i: usize) -> usize {
        let g = self.grid.as_ref().expect("grid set before stepping");
        let (x, y, z) = (self.s[0][i], self.s[1][i], self.s[2][i]);
        g.index(nearest(&g.x, x, Some(g.lx)), nearest(&g.y, y, Some(g.ly)), nearest(&g.z, z, None))
    }
}

impl CoupledSolver for Tracers {
    fn role(&self) -> Role {
        Role::Particle
    }
    fn inputs(&self) -> FieldMask {
        FieldMask::of(&[Field::Velocity])
    }
    fn outputs(&self) -> FieldMask {
        if self.two_way { FieldMask::of(&[Field::VolumeFraction, Field::FeedbackForce]) } else { FieldMask::EMPTY }
    }
    fn diagnostics(&self) -> &'static [Diagnostic] {
        &[
            Diagnostic { name: "mean_z", unit: "H", description: "mean tracer height" },
            Diagnostic { name: "mean_u", unit: "U_tau", description: "mean tracer u_x" },
        ]
    }
    fn grid(&self) -> Option<&CouplingGrid> {
        self.grid.as_ref()
    }
    fn set_grid(&mut self, grid: CouplingGrid) -> Result<(), SolverError> {
        let mut rng = self.p.seed;
        let zmax = grid.z[grid.nz() - 1];
        // Seeded release, unless a checkpoint was restored.
        let fresh = if self.s[0].is_empty() { self.p.n } else { 0 };
        for _ in 0..fresh {
            self.s[0].push(uniform(&mut rng) * grid.lx);
            self.s[1].push(uniform(&mut rng) * grid.ly);
            self.s[2].push((self.p.z0 + (self.p.z1 - self.p.z0) * uniform(&mut rng)).min(zmax));
            for c in 3..6 {
                self.s[c].push(0.0);
            }
            for d in &mut self.drag {
                d.push(0.0);
            }
        }
        self.grid = Some(grid);
        Ok(())
    }
    fn advance(&mut self, step: u64, _t: f64, dt: f64, input: FieldsRef<'_>) -> Result<Diagnostics, SolverError> {
        let g = self.grid.clone().ok_or_else(|| SolverError::new(step, "grid", u64::MAX, f64::NAN, "no grid"))?;
        let (z_lo, z_hi) = (g.z[0], g.z[g.nz() - 1]);
        let h = dt;
        let decay = (-h / self.p.tau).exp();
        for i in 0..self.p.n {
            let k = self.node(i);
            let u: [f64; 3] = std::array::from_fn(|c| input.component(Field::Velocity, c).expect("mask checked")[k]);
            let vinf = [u[0], u[1], u[2] - self.p.w_s];
            for (c, &vinf) in vinf.iter().enumerate() {
                let v = self.s[3 + c][i];
                self.drag[c][i] = (vinf - v) / self.p.tau;
                self.s[c][i] += vinf * h + (v - vinf) * self.p.tau * (1.0 - decay);
                self.s[3 + c][i] = vinf + (v - vinf) * decay;
            }
            self.s[0][i] = self.s[0][i].rem_euclid(g.lx);
            self.s[1][i] = self.s[1][i].rem_euclid(g.ly);
            if self.s[2][i] <= z_lo || self.s[2][i] >= z_hi {
                self.s[2][i] = self.s[2][i].clamp(z_lo, z_hi);
                self.s[5][i] = 0.0;
            }
            if let Some(c) = (0..6).find(|c| !self.s[*c][i].is_finite()) {
                return Err(SolverError::new(
                    step,
                    ["x", "y", "z", "u", "v", "w"][c],
                    i as u64,
                    self.s[c][i],
                    "non-finite",
                ));
            }
        }
        let n = self.p.n.max(1) as f64;
        let mut d = Diagnostics::default();
        d.0[0] = self.s[2].iter().sum::<f64>() / n;
        d.0[1] = self.s[3].iter().sum::<f64>() / n;
        Ok(d)
    }
    fn publish(&mut self, mut out: FieldsMut<'_>) -> Result<(), SolverError> {
        let Some(g) = self.grid.clone() else { return Ok(()) };
        out.data.fill(0.0);
        let m = self.p.volume * self.p.density_ratio;
        for i in 0..self.p.n {
            let k = self.node(i);
            let (ii, jk) = (k % g.nx(), k / g.nx());
            let w = g.weight(ii, jk % g.ny(), jk / g.ny());
            out.component_mut(Field::VolumeFraction, 0).expect("two-way")[k] += self.p.volume / w;
            for c in 0..3 {
                out.component_mut(Field::FeedbackForce, c).expect("two-way")[k] -= m * self.drag[c][i] / w;
            }
        }
        Ok(())
    }
    /// Positions, velocities and the last drag (the feedback published after a restore
    /// depends on it), little-endian.
    fn checkpoint(&self) -> Vec<u8> {
        self.s.iter().chain(&self.drag).flatten().flat_map(|v| v.to_le_bytes()).collect()
    }
    fn restore(&mut self, bytes: &[u8]) -> Result<(), SolverError> {
        if bytes.len() != 9 * 8 * self.p.n {
            return Err(SolverError::new(0, "checkpoint", u64::MAX, bytes.len() as f64, "wrong length"));
        }
        let mut vals = bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")));
        for a in self.s.iter_mut().chain(&mut self.drag) {
            *a = (0..self.p.n).map(|_| vals.next().expect("length checked")).collect();
        }
        Ok(())
    }
    fn state_len(&self) -> usize {
        9 * self.p.n
    }
    fn write_state(&self, out: &mut [f64]) {
        let n = self.p.n;
        for c in 0..6 {
            out[c * n..(c + 1) * n].copy_from_slice(&self.s[c]);
        }
        out[6 * n..].fill(0.0);
    }
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("stokes-tracers: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let Cmd::Serve(args) = Cli::parse().command;
    let text = transport::shell::scene_text(&args)?;
    let scene: toml::Table = toml::from_str(&text).context("parsing the scene")?;
    let section = scene
        .get("external_particles")
        .and_then(|p| p.get("settings"))
        .cloned()
        .context("the scene has no [external_particles.settings] table")?;
    let p: Params = section.try_into().context("[external_particles.settings]")?;
    if !p.tau.is_finite() || p.tau <= 0.0 || p.n == 0 {
        bail!("[external_particles.settings]: tau must be > 0 and n >= 1 (tau = {}, n = {})", p.tau, p.n);
    }
    let mut solver = Tracers { p, two_way: args.two_way, grid: None, s: Default::default(), drag: Default::default() };
    transport::shell::run(&args, &mut solver, &text)?;
    Ok(())
}
