//! The `CoupledSolver` contract of `ParticleRole`: field masks per model, checkpoint/restart
//! bit-exactness, the dry grid-free scene, and typed errors on bad input.

use particle_proc::params::{Coupling, ParticleParams, Preset};
use particle_proc::particles::Particles;
use particle_proc::role::ParticleRole;
use particle_proc::verify::threads::{shear_fields, small_scene};
use schemas::solver::CoupledSolver;
use schemas::{CouplingGrid, Field, FieldMask, NodeFields};

fn masks(preset: Preset) -> (FieldMask, FieldMask) {
    let mut p = small_scene(1);
    p.model.preset = preset;
    p.bed.n_particles = Some(0);
    if preset == Preset::Dry {
        p.model.coupling = Coupling::Dry;
    }
    let r = ParticleRole::new(p.validate().unwrap(), Particles::default()).unwrap();
    (r.inputs(), r.outputs())
}

#[test]
fn inputs_are_exactly_what_the_models_need() {
    use Field::*;
    let all = FieldMask::of(&[Velocity, PressureGradient, Vorticity, MaterialAcceleration]);
    let feedback = FieldMask::of(&[VolumeFraction, FeedbackForce]);
    assert_eq!(masks(Preset::EL3), (all, feedback));
    // EL3a: no lift but hydrodynamic torque → vorticity still needed
    assert_eq!(masks(Preset::EL3a).0, all);
    // EL3c: no rotation, lift on → vorticity for the lift
    assert_eq!(masks(Preset::EL3c).0, all);
    // EL3d: neither lift nor rotation → no vorticity
    assert_eq!(masks(Preset::EL3d).0, FieldMask::of(&[Velocity, PressureGradient, MaterialAcceleration]));
    assert_eq!(masks(Preset::Dry), (FieldMask::EMPTY, FieldMask::EMPTY));
    let mut p = small_scene(1);
    (p.model.coupling, p.model.undisturbed, p.model.added_mass, p.bed.n_particles) =
        (Coupling::OneWay, Some(false), Some(false), Some(0));
    let r = ParticleRole::new(p.validate().unwrap(), Particles::default()).unwrap();
    assert_eq!((r.inputs(), r.outputs()), (FieldMask::of(&[Velocity, Vorticity]), FieldMask::EMPTY));
}

fn setup(p: &ParticleParams, bed: &Particles) -> (ParticleRole, CouplingGrid) {
    let mut role = ParticleRole::new(p.validate().unwrap(), bed.clone()).unwrap();
    let dom = role.config().bounds;
    let g = CouplingGrid::uniform([16, 16, 33], dom.lx, dom.ly, dom.z0, dom.z1).unwrap();
    role.set_grid(g.clone()).unwrap();
    (role, g)
}

fn small_bed(p: &ParticleParams) -> Particles {
    particle_proc::bedgen::generate(&p.validate().unwrap()).unwrap().0
}

/// Coupling steps `steps` of length 10 Δt_p.
fn run(r: &mut ParticleRole, fields: &NodeFields, steps: std::ops::Range<u64>) {
    let dt = 10.0 * r.config().dt;
    for s in steps {
        r.advance(s, s as f64 * dt, dt, fields.as_ref()).unwrap();
    }
}

#[test]
fn checkpoint_restart_continues_bit_for_bit() {
    let p = small_scene(1);
    let bed = small_bed(&p);
    let (mut a, g) = setup(&p, &bed);
    let fields = shear_fields(&g, a.inputs());
    let mut out_a = NodeFields::zeros(a.outputs(), g.n_nodes());
    run(&mut a, &fields, 0..3);
    let ck = a.checkpoint();
    run(&mut a, &fields, 3..6);
    a.publish(out_a.as_mut()).unwrap();
    // a fresh role (other initial velocities would not matter: restore replaces the state)
    let (mut b, _) = setup(&p, &bed);
    b.restore(&ck).unwrap();
    let mut out_b = NodeFields::zeros(b.outputs(), g.n_nodes());
    run(&mut b, &fields, 3..6);
    b.publish(out_b.as_mut()).unwrap();
    let bits = |v: Vec<f64>| v.into_iter().map(f64::to_bits).collect::<Vec<_>>();
    assert_eq!(bits(a.positions()), bits(b.positions()));
    assert_eq!(bits(a.velocities()), bits(b.velocities()));
    assert_eq!(bits(a.angular_velocities()), bits(b.angular_velocities()));
    assert_eq!(bits(out_a.data), bits(out_b.data));
    assert!(b.restore(&ck[..ck.len() - 1]).is_err());
}

#[test]
fn bed_stats_are_on_the_xy_nodes_and_flux_integrates_to_the_momentum() {
    let p = small_scene(1);
    let bed = small_bed(&p);
    let (mut r, g) = setup(&p, &bed);
    let fields = shear_fields(&g, r.inputs());
    run(&mut r, &fields, 0..3);
    let st = r.bed_stats().unwrap();
    assert_eq!(st.zb.len(), g.nx() * g.ny());
    // the bed surface (φ = 0.1) lies inside the particle column
    let top = bed.x.iter().map(|x| x[2]).fold(0.0, f64::max);
    assert!(st.zb.iter().all(|z| *z > 0.0 && *z < top + bed.d[0]), "{:?}", &st.zb[..4]);
    // Σ q w_x w_y = Σ v_x V_p to round-off (eq. 45 with the normalised kernel)
    let qi: f64 = (0..g.nx() * g.ny()).map(|c| st.q[0][c] * g.wx[c % g.nx()] * g.wy[c / g.nx()]).sum();
    let v = r.velocities();
    let vp = particle_proc::params::volume(bed.d[0]);
    let total: f64 = (0..bed.len()).map(|i| v[3 * i] * vp).sum();
    let scale: f64 = (0..bed.len()).map(|i| v[3 * i].abs() * vp).sum();
    assert!((qi - total).abs() <= 1e-12 * scale, "{qi} vs {total}");
    assert!(total > 0.0, "the shear flow moves the bed surface downstream");
}

#[test]
fn a_dry_scene_runs_without_a_grid() {
    let mut p = small_scene(1);
    p.model.preset = Preset::Dry;
    p.model.coupling = Coupling::Dry;
    p.bed.n_particles = Some(300);
    let mut r = ParticleRole::from_params(&p).unwrap();
    let dt = 5.0 * r.config().dt;
    let empty = NodeFields::zeros(FieldMask::EMPTY, 0);
    for s in 0..4 {
        let d = r.advance(s, s as f64 * dt, dt, empty.as_ref()).unwrap();
        assert_eq!(d.0[5], 5.0, "sub-steps");
    }
    assert!(r.grid().is_none());
}

#[test]
fn bad_run_time_input_gives_typed_errors() {
    let p = small_scene(1);
    let mut bed = Particles::default();
    let d = p.physics.d_p;
    bed.push([0.1, 0.1, 0.2], d, p.physics.beta, false);
    bed.push([0.1 + 0.5 * d, 0.1, 0.2], d, p.physics.beta, false); // 50 % overlap
    let (mut r, g) = setup(&p, &bed);
    let mut fields = shear_fields(&g, r.inputs());
    let dt = r.config().dt;
    let e = r.advance(7, 0.0, dt, fields.as_ref()).unwrap_err();
    assert_eq!((e.step, e.quantity.as_str(), e.index), (7, "overlap", 0));
    // a non-finite fluid value names the field and the node
    fields.component_mut(Field::Vorticity, 1).unwrap()[42] = f64::NAN;
    let e = r.advance(8, 0.0, dt, fields.as_ref()).unwrap_err();
    assert_eq!((e.quantity.as_str(), e.index), ("omega", 42));
    // a coupling step whose sub-step exceeds t_c/10 is refused
    let mut p2 = p.clone();
    p2.time.substeps = 1;
    let (mut r2, _) = setup(&p2, &Particles::default());
    let e = r2.advance(0, 0.0, 100.0 * dt, shear_fields(&g, r2.inputs()).as_ref()).unwrap_err();
    assert_eq!(e.quantity, "dt");
    // a particle shot through the top wall
    let mut bed = Particles::default();
    bed.push([0.1, 0.1, 0.39], d, p.physics.beta, false);
    bed.v[0] = [0.0, 0.0, 1e6];
    let (mut r3, _) = setup(&p, &bed);
    let e = r3.advance(0, 0.0, dt, shear_fields(&g, r3.inputs()).as_ref()).unwrap_err();
    assert_eq!((e.quantity.as_str(), e.index), ("z", 0));
    // a particle with a non-positive diameter is refused at set-up
    let mut bad = Particles::default();
    bad.push([0.1, 0.1, 0.2], -1.0, 1.5, false);
    let err = ParticleRole::new(p.validate().unwrap(), bad).unwrap_err().to_string();
    assert!(err.contains("particle 0") && err.contains("d = -1"), "{err}");
}

#[test]
fn saved_beds_load_back_bit_for_bit() {
    let p = small_scene(1);
    let mut c = p.validate().unwrap();
    c.n_particles = 400;
    let bed = particle_proc::bedgen::generate(&c).unwrap().0;
    let path = std::env::temp_dir().join(format!("bedload-bed-{}.bin", std::process::id()));
    bed.save(&path).unwrap();
    let back = Particles::load(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(bed.to_bytes(), back.to_bytes());
    assert!(Particles::from_bytes(b"garbage").is_err());
}
