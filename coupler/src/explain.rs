//! `coupler explain`: every number derived from a scene (docs/physics.md, "Parameters and derived
//! numbers"), and the time-step limits, before anything runs.

use crate::handshake::{roles, streams};
use crate::scene::Scene;
use serde_json::{Map, Value, json};

/// Turbulent centre-line velocity used for the fluid's CFL estimate, in u_τ (Re_τ = 180:
/// U_c⁺ ≈ 18.3 in Moser–Kim–Mansour; 20 leaves a margin).
const U_CFL: f64 = 20.0;

/// The derived numbers as a JSON object (keys as `--json` prints them).
pub fn explain(scene: &Scene) -> Value {
    let mut m = Map::new();
    let mut put = |k: &str, v: Value| {
        m.insert(k.to_string(), v);
    };
    put("dt", json!(scene.run.dt));
    put("steps", json!(scene.run.steps));
    put("simulated_time", json!(scene.run.dt * scene.run.steps as f64));
    put("scheme", json!(format!("{:?}", scene.run.scheme).to_lowercase()));
    put("processes", json!(roles(scene).iter().map(|r| r.name()).collect::<Vec<_>>()));
    put("streams", json!(streams(scene).iter().map(|s| s.name()).collect::<Vec<_>>()));
    put("coupling_fields", json!(scene.coupling.fields));
    put("two_way", json!(scene.two_way()));
    let mut re_tau = None;
    let mut grid_points = None;
    if let Some(f) = &scene.fluid {
        let cfg = f.validate().expect("validated scene");
        let d = cfg.derived();
        re_tau = Some(scene.domain.re_tau);
        grid_points = Some(d.grid_points);
        put("element_points", json!(d.element_points));
        put("fluid_memory_gb", json!(cfg.memory_estimate() / 1e9));
        put("min_spacing", json!(d.min_spacing));
        // an estimate, not a bound: the cross-stream fluctuations at the finest Δz are not in
        // it, and runs have tripped fluid.cfl_max at 0.51–0.9 × this Δt (issue 16)
        put("dt_cfl_estimate", json!(cfg.dt_limit([U_CFL, 0.0, 0.0])));
        put("dt_cfl_velocity", json!(U_CFL));
        put(
            "dt_cfl_note",
            json!(
                "an estimate (a uniform streamwise u = dt_cfl_velocity at the finest spacing), not a \
                 bound: runs have tripped fluid.cfl_max at 0.51-0.9 x dt_cfl_estimate; the run stops \
                 at the step it trips, naming the node"
            ),
        );
    }
    if let Some(p) = &scene.prescribed_flow {
        re_tau = Some(scene.domain.re_tau);
        grid_points = Some(p.nodes.iter().product::<usize>());
    }
    if let Some(cfg) = scene.dem() {
        let d = cfg.derived();
        re_tau = Some(scene.domain.re_tau);
        put("d_p", json!(cfg.d_p));
        put("Theta", json!(cfg.shields));
        put("Ga", json!(d.ga));
        put("theta_cr", json!(d.theta_cr));
        put("Theta/theta_cr", json!(d.shields_over_critical));
        put("t_c", json!(d.t_c));
        put("dt_dem", json!(d.dt));
        put("dt_dem_limit", json!(d.dt_limit));
        put("tau_p", json!(d.tau_p));
        put("n_particles", json!(d.n_particles));
        put("particle_memory_gb", json!(cfg.memory_estimate() / 1e9));
        put("expected_bed_surface", json!(d.expected_bed_surface));
        put("e_n", json!(cfg.e_n));
        put("e_n_in_fluid", json!(d.e_n_in_fluid));
        put("particle_fields", json!(cfg.model.fluid_fields().fields().map(|f| f.name()).collect::<Vec<_>>()));
    } else {
        for k in ["d_p", "Theta", "Ga", "theta_cr", "t_c", "n_particles"] {
            put(k, Value::Null);
        }
    }
    put("Re_tau", json!(re_tau));
    put("grid_points", json!(grid_points));
    Value::Object(m)
}

/// The same as aligned text lines.
pub fn explain_text(scene: &Scene) -> String {
    let v = explain(scene);
    let obj = v.as_object().expect("object");
    obj.iter()
        .map(|(k, v)| {
            let s = match v {
                Value::Number(n) if n.is_f64() => format!("{:.6e}", n.as_f64().unwrap()),
                Value::Null => "-".to_string(),
                other => other.to_string(),
            };
            format!("{k:<18} {s}\n")
        })
        .collect()
}
