//! In-process two-way coupling driver for stability diagnosis (no IPC).
//!
//! Prints per step: fluid CFL, kinetic energy, divergence residual, max |w| and its height,
//! the per-step growth of max |w|, max |f_pf/φ_f|, min φ_f, max |Δφ/Δt| (each with its z) and
//! the integrated f_pf,x. The Δt-independent blow-up of two-way runs (20–40 steps) came from
//! the divergence source Q of eq. 42 (MODE=nof still blows up, MODE=nophi does not); the
//! fluid's `source_order` (1 = stable default of the stab-fix patch, 3 = the former BDF3/EXT3
//! evaluation) selects how Q is discretised in time.
//!
//! `cargo run --release --example stab -p coupler -- SCENE [steps] [dt]`
//! Environment: MODE = full | nof (f_pf = 0) | nophi (φ = 0, f_pf kept) | frozenphi (φ of
//! step 1 kept); PROFILE = k (print z profiles every k steps).
//! Sequence as transport/src/serve.rs, sequential scheme: particle advances on fields(n),
//! publishes feedback(n+1); fluid advances on feedback(n+1), publishes fields(n+1).

use coupler::scene::Scene;
use fluid_proc::role::FluidRole;
use particle_proc::role::ParticleRole;
use schemas::solver::CoupledSolver;
use schemas::{Field, NodeFields};
use std::path::Path;

/// Advances the fluid on the feedback and publishes its fields; `None` (after printing the
/// error) when the step fails.
fn fluid_step(
    fluid: &mut FluidRole,
    step: u64,
    t: f64,
    dt: f64,
    fb: &NodeFields,
    fields: &mut NodeFields,
) -> Option<schemas::solver::Diagnostics> {
    match fluid.advance(step, t, dt, fb.as_ref()) {
        Ok(d) => {
            fluid.publish(fields.as_mut()).expect("publish fields");
            Some(d)
        }
        Err(e) => {
            println!("fluid error: {e}");
            None
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scene = Scene::load(Path::new(&args[1])).expect("scene");
    let steps: u64 = args.get(2).map_or(scene.run.steps, |s| s.parse().unwrap());
    let dt: f64 = args.get(3).map_or(scene.run.dt, |s| s.parse().unwrap());
    let mode = std::env::var("MODE").unwrap_or_else(|_| "full".into());
    let profile: u64 = std::env::var("PROFILE").ok().map_or(0, |s| s.parse().unwrap());
    let fcfg = scene.fluid.as_ref().expect("[fluid]").validate().expect("fluid cfg");
    let mut fluid = FluidRole::new(fcfg, scene.fluid_outputs(), scene.two_way()).expect("fluid");
    let mut part = ParticleRole::from_config(scene.dem().expect("[particles]").clone()).expect("particles");
    let grid = fluid.grid().unwrap().clone();
    part.set_grid(grid.clone()).expect("grid");
    let n = grid.n_nodes();
    let (nx, ny, nz) = (grid.nx(), grid.ny(), grid.nz());
    let plane = nx * ny;
    let mut fields = NodeFields::zeros(fluid.outputs(), n);
    fluid.publish(fields.as_mut()).expect("publish fields 0");
    let mut fb = NodeFields::zeros(part.outputs(), n);
    let two_way = scene.two_way();
    let mut phi_prev: Option<Vec<f64>> = None;
    let mut phi_first: Option<Vec<f64>> = None;
    let mut wmax_prev = f64::NAN;
    eprintln!("nodes {nx} x {ny} x {nz}, particles {}, dt {dt}, mode {mode}", part.positions().len() / 3);
    println!("step cfl ke div wmax(z) growth  max|f/phi_f|(z) min_phi_f(z) max|dphi/dt|(z) sum_fpf_x");
    let mut t = 0.0;
    for step in 0..steps {
        if let Err(e) = part.advance(step, t, dt, fields.as_ref()) {
            println!("particle error: {e}");
            break;
        }
        part.publish(fb.as_mut()).expect("publish feedback");
        if !two_way {
            let Some(d) = fluid_step(&mut fluid, step, t, dt, &fb, &mut fields) else { break };
            t += dt;
            let u = &fluid.solver().state.u;
            let wm = u[2].iter().fold(0.0f64, |a, b| a.max(b.abs()));
            println!("{:4} {:.3e} {:.5e} {:.2e} {:.3e}", step + 1, d.0[0], d.0[2], d.0[1], wm);
            continue;
        }
        {
            let phi = fb.field_mut(Field::VolumeFraction).unwrap();
            match mode.as_str() {
                "nophi" => phi.fill(0.0),
                "frozenphi" => {
                    if let Some(p0) = &phi_first {
                        phi.copy_from_slice(p0);
                    } else {
                        phi_first = Some(phi.to_vec());
                    }
                }
                _ => {}
            }
        }
        if mode == "nof" {
            fb.field_mut(Field::FeedbackForce).unwrap().fill(0.0);
        }
        // feedback diagnostics
        let phi = fb.field(Field::VolumeFraction).unwrap().to_vec();
        let f = fb.field(Field::FeedbackForce).unwrap();
        let (mut fm, mut fk, mut pm, mut pk, mut dm, mut dk) = (0.0f64, 0, 1.0f64, 0, 0.0f64, 0);
        let mut sum_fx = 0.0;
        for node in 0..n {
            let k = node / plane;
            let (i, j) = (node % nx, (node / nx) % ny);
            let w = grid.wx[i] * grid.wy[j] * grid.wz[k];
            sum_fx += f[node] * w;
            let pf = 1.0 - phi[node];
            let mag = (0..3).map(|c| f[c * n + node].powi(2)).sum::<f64>().sqrt() / pf;
            if mag > fm {
                (fm, fk) = (mag, k);
            }
            if pf < pm {
                (pm, pk) = (pf, k);
            }
            if let Some(pp) = &phi_prev {
                let d = (phi[node] - pp[node]).abs() / dt;
                if d > dm {
                    (dm, dk) = (d, k);
                }
            }
        }
        phi_prev = Some(phi.clone());
        let Some(d) = fluid_step(&mut fluid, step, t, dt, &fb, &mut fields) else { break };
        t += dt;
        let u = &fluid.solver().state.u;
        let (mut wm, mut wk) = (0.0f64, 0);
        for (node, w) in u[2][..n].iter().enumerate() {
            if w.abs() > wm {
                (wm, wk) = (w.abs(), node / plane);
            }
        }
        let z = |k: usize| grid.z[k];
        println!(
            "{:4} {:.3e} {:.5e} {:.2e} {:.3e}({:.3}) {:6.3}  {:.3e}({:.3}) {:.3}({:.3}) {:.3e}({:.3}) {:.4e}",
            step + 1,
            d.0[0],
            d.0[2],
            d.0[1],
            wm,
            z(wk),
            wm / wmax_prev,
            fm,
            z(fk),
            pm,
            z(pk),
            dm,
            z(dk),
            sum_fx
        );
        wmax_prev = wm;
        if profile > 0 && (step + 1) % profile == 0 {
            println!(
                "  z-profile: k z  phi_mean  rms(u') rms(v) rms(w) max|w| mean(u) mean(f_x/phi_f) rms(f'_z/phi_f)"
            );
            for k in 0..nz {
                let r = k * plane..(k + 1) * plane;
                let mean = |a: &[f64]| a[r.clone()].iter().sum::<f64>() / plane as f64;
                let rms = |a: &[f64], m: f64| {
                    (a[r.clone()].iter().map(|x| (x - m).powi(2)).sum::<f64>() / plane as f64).sqrt()
                };
                let um = mean(&u[0]);
                let fx: Vec<f64> = (0..n).map(|p| if r.contains(&p) { f[p] / (1.0 - phi[p]) } else { 0.0 }).collect();
                let fz: Vec<f64> =
                    (0..n).map(|p| if r.contains(&p) { f[2 * n + p] / (1.0 - phi[p]) } else { 0.0 }).collect();
                let fzm = mean(&fz);
                println!(
                    "  {:3} {:.4} {:.4} {:.3e} {:.3e} {:.3e} {:.3e} {:.4} {:.3e} {:.3e}",
                    k,
                    z(k),
                    mean(&phi),
                    rms(&u[0], um),
                    rms(&u[1], mean(&u[1])),
                    rms(&u[2], mean(&u[2])),
                    u[2][r.clone()].iter().fold(0.0f64, |a, b| a.max(b.abs())),
                    um,
                    mean(&fx),
                    rms(&fz, fzm)
                );
            }
        }
    }
}
