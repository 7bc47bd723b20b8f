//! The coupling contract: FluidRole inputs/outputs, checkpoints, determinism, bad input,
//! bed-level fields, constant flow rate, PCG vs FDM.

use fluid_proc::params::{BaseProfile, Domain, FluidParams, Forcing, Initial, SolverKind, Splitting, WallBc};
use fluid_proc::role::FluidRole;
use fluid_proc::{FluidError, FluidSolver};
use schemas::solver::CoupledSolver;
use schemas::{Field, FieldMask, NodeFields};

fn small(threads: usize) -> FluidParams {
    FluidParams {
        domain: Domain {
            lx: 2.0,
            ly: 1.0,
            lz: 1.0,
            re_tau: 100.0,
            forcing: Forcing::PressureGradient { g: [1.0, 0.0, 0.0] },
        },
        ex: 2,
        ey: 2,
        ez: 2,
        order: 5,
        z_stretch: 1.3,
        bottom: WallBc::NoSlip,
        top: WallBc::FreeSlip,
        initial: Initial::Perturbed { base: BaseProfile::Reichardt, amplitude: 0.1, seed: 7, floor: 0.0 },
        cfl_max: 1.0,
        threads,
        ..Default::default()
    }
}

fn all_outputs() -> FieldMask {
    FieldMask::of(&[Field::Velocity, Field::PressureGradient, Field::Vorticity, Field::MaterialAcceleration])
}

/// Two-way input: a smooth φ and f_pf on the coupling nodes.
fn feedback(role: &FluidRole, step: u64) -> NodeFields {
    let g = role.grid().unwrap().clone();
    let mut f = NodeFields::zeros(role.inputs(), g.n_nodes());
    let s = step as f64;
    for k in 0..g.nz() {
        for j in 0..g.ny() {
            for i in 0..g.nx() {
                let q = g.index(i, j, k);
                let (x, z) = (g.x[i], g.z[k]);
                f.component_mut(Field::VolumeFraction, 0).unwrap()[q] =
                    0.05 * (1.0 + (3.1 * x + 0.01 * s).sin()) * (1.0 - z);
                f.component_mut(Field::FeedbackForce, 0).unwrap()[q] = 0.2 * (x + 0.1 * s).cos() * z;
            }
        }
    }
    f
}

fn run(role: &mut FluidRole, from: u64, to: u64, dt: f64) {
    for step in from..to {
        let t = role.solver().state.t;
        let input =
            if role.inputs().is_empty() { NodeFields::zeros(FieldMask::EMPTY, 0) } else { feedback(role, step) };
        role.advance(step, t, dt, input.as_ref()).unwrap();
    }
}

#[test]
fn checkpoint_restart_continues_bit_for_bit() {
    restart_continues_bit_for_bit(small(1));
}

/// The same with PN–PN−2 (the GL pressure in the checkpoint).
#[test]
fn pn_pn2_checkpoint_restart_continues_bit_for_bit() {
    restart_continues_bit_for_bit(FluidParams { splitting: Splitting::PnPn2, ..small(1) });
}

fn restart_continues_bit_for_bit(p: FluidParams) {
    let cfg = p.validate().unwrap();
    let mut a = FluidRole::new(cfg.clone(), all_outputs(), true).unwrap();
    run(&mut a, 0, 4, 2e-3);
    let bytes = a.checkpoint();
    run(&mut a, 4, 8, 2e-3);
    let mut b = FluidRole::from_checkpoint(cfg, all_outputs(), true, &bytes).unwrap();
    run(&mut b, 4, 8, 2e-3);
    assert_eq!(a.solver().state, b.solver().state, "restart + continue differs from the uninterrupted run");
    let n = a.solver().n();
    let (mut pa, mut pb) = (NodeFields::zeros(all_outputs(), n), NodeFields::zeros(all_outputs(), n));
    a.publish(pa.as_mut()).unwrap();
    b.publish(pb.as_mut()).unwrap();
    assert_eq!(pa, pb);
    assert!(b.restore(&bytes[..bytes.len() - 3]).is_err());
}

#[test]
fn same_inputs_and_threads_give_identical_results() {
    for splitting in [Splitting::PnPn, Splitting::PnPn2] {
        for threads in [1, 2] {
            let mk = || {
                let p = FluidParams { splitting, ..small(threads) };
                let mut r = FluidRole::new(p.validate().unwrap(), all_outputs(), true).unwrap();
                run(&mut r, 0, 5, 2e-3);
                r.checkpoint()
            };
            assert_eq!(mk(), mk(), "{splitting:?}, threads = {threads}");
        }
    }
}

#[test]
fn inputs_and_outputs_follow_the_requested_masks() {
    let cfg = small(1).validate().unwrap();
    let one_way = FluidRole::new(cfg.clone(), FieldMask::of(&[Field::Velocity]), false).unwrap();
    assert!(one_way.inputs().is_empty());
    assert_eq!(one_way.outputs(), FieldMask::of(&[Field::Velocity]));
    let two_way = FluidRole::new(cfg.clone(), FieldMask::of(&[Field::Velocity]), true).unwrap();
    assert_eq!(two_way.inputs(), FieldMask::of(&[Field::VolumeFraction, Field::FeedbackForce]));
    assert!(FluidRole::new(cfg.clone(), FieldMask::of(&[Field::VolumeFraction]), false).is_err());
    let g = one_way.grid().unwrap().clone();
    let p = &cfg.params;
    assert_eq!((g.nx(), g.ny(), g.nz()), (p.ex * p.order, p.ey * p.order, p.ez * p.order + 1));
    let vol: f64 = g.wx.iter().sum::<f64>() * g.wy.iter().sum::<f64>() * g.wz.iter().sum::<f64>();
    assert!((vol - g.volume()).abs() < 1e-13);
    // publishing a field that was not requested is an error
    let mut r = one_way;
    let mut out = NodeFields::zeros(FieldMask::of(&[Field::Vorticity]), g.n_nodes());
    assert!(r.publish(out.as_mut()).is_err());
}

#[test]
fn bad_input_names_the_field_step_and_node() {
    let mut r = FluidRole::new(small(1).validate().unwrap(), all_outputs(), true).unwrap();
    let mut input = feedback(&r, 0);
    input.component_mut(Field::FeedbackForce, 1).unwrap()[17] = f64::NAN;
    let e = r.advance(0, 0.0, 1e-3, input.as_ref()).unwrap_err();
    assert_eq!((e.step, e.quantity.as_str(), e.index), (1, "f_pf[1]", 17));
    let mut input = feedback(&r, 0);
    input.component_mut(Field::VolumeFraction, 0).unwrap()[3] = 1.5;
    assert_eq!(r.advance(0, 0.0, 1e-3, input.as_ref()).unwrap_err().quantity, "phi");
    // a CFL above the limit
    let e = r.advance(0, 0.0, 10.0, feedback(&r, 0).as_ref()).unwrap_err();
    assert_eq!(e.quantity, "cfl");
    assert!(e.value > 1.0);
    // wrong time
    assert_eq!(r.advance(0, 5.0, 1e-3, feedback(&r, 0).as_ref()).unwrap_err().quantity, "t");
}

/// Laminar closed channel: the bed fields at z_b are the exact profile (polynomial in the
/// element: 1e-12) and τ_xz = ν ∂u/∂z = G (H/2 − z_b).
#[test]
fn bed_fields_of_the_laminar_channel_are_exact() {
    let p = FluidParams { top: WallBc::NoSlip, initial: Initial::Laminar, ..small(1) };
    let cfg = p.validate().unwrap();
    let s = FluidSolver::new(cfg.clone()).unwrap();
    let g = s.ops.mesh.coupling_grid();
    let zb: Vec<f64> = (0..g.nx() * g.ny()).map(|c| 0.05 + 0.3 * ((c % 7) as f64 / 7.0)).collect();
    let b = s.bed_fields(&zb).unwrap();
    for (c, &z) in zb.iter().enumerate() {
        let u = fluid_proc::init::laminar_u(&cfg, z);
        assert!((b.u[c] - u).abs() < 1e-12 && b.w[c].abs() < 1e-14);
        assert!((b.tau_xz[c] - (0.5 - z)).abs() < 1e-12, "{} vs {}", b.tau_xz[c], 0.5 - z);
    }
    assert!(matches!(s.bed_fields(&vec![2.0; zb.len()]), Err(FluidError::BedHeight { .. })));
}

/// Constant flow rate in the closed channel: the bulk velocity is held at the target every
/// step (1e-12) and the steady driving is the laminar G = 12 ν U_b / H² (1e-9 relative).
#[test]
fn constant_flow_rate_holds_the_bulk_velocity() {
    let p = flow_rate_channel();
    let mut s = FluidSolver::new(p.validate().unwrap()).unwrap();
    let mut st = s.advance(0.02, None).unwrap();
    for _ in 0..600 {
        st = s.advance(0.02, None).unwrap();
        assert!((st.bulk_velocity - 0.4).abs() < 1e-12);
    }
    let g_lam = 12.0 * 1.0 * 0.4;
    assert!(((st.g_x - g_lam) / g_lam).abs() < 1e-9, "G = {} vs {g_lam}", st.g_x);
}

/// The closed channel at U_b = 0.4 from rest (ν = 1, BDF2).
fn flow_rate_channel() -> FluidParams {
    FluidParams {
        domain: Domain { re_tau: 1.0, forcing: Forcing::FlowRate { bulk_velocity: 0.4 }, ..small(1).domain },
        top: WallBc::NoSlip,
        initial: Initial::Rest,
        bdf_order: 2,
        ..small(1)
    }
}

/// PCG reproduces the FDM step (pressure and velocity solved to 1e-12 relative) and
/// reports its iterations.
#[test]
fn pcg_and_fdm_steps_agree() {
    let mut a = FluidSolver::new(small(1).validate().unwrap()).unwrap();
    let mut b =
        FluidSolver::new(FluidParams { solver: SolverKind::Pcg, pcg_tol: 1e-12, ..small(1) }.validate().unwrap())
            .unwrap();
    for _ in 0..3 {
        a.advance(2e-3, None).unwrap();
        let st = b.advance(2e-3, None).unwrap();
        assert!(st.pressure.iterations > 0 && st.pressure.residual <= 1e-12);
    }
    let umax = a.state.u[0].iter().map(|v| v.abs()).fold(0.0, f64::max);
    for c in 0..3 {
        let d = a.state.u[c].iter().zip(&b.state.u[c]).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(d < 1e-9 * umax, "component {c}: {d}");
    }
}

/// The published fields of Taylor–Green (exact: p = −¼(cos 2x + cos 2y)F², ω_z = 2 cos x
/// cos y F, Du/Dt = −2νu − ∇p) at step 0 (momentum form) and after 5 steps (BDF form);
/// tolerance 1e-6 of the O(1) fields (spatial error at N = 12 on 2×2 elements is ~1e-9;
/// the BDF3 derivative error at Δt = 1e-3 ~1e-8).
#[test]
fn published_fields_match_taylor_green() {
    published_fields_of_taylor_green(Splitting::PnPn);
}

/// The same with PN–PN−2: ∇p from the GL pressure polynomials at the GLL nodes.
#[test]
fn pn_pn2_published_fields_match_taylor_green() {
    published_fields_of_taylor_green(Splitting::PnPn2);
}

fn published_fields_of_taylor_green(splitting: Splitting) {
    use std::f64::consts::PI;
    let p = FluidParams {
        splitting,
        domain: Domain {
            lx: 2.0 * PI,
            ly: 2.0 * PI,
            lz: 1.0,
            re_tau: 20.0,
            forcing: Forcing::PressureGradient { g: [0.0; 3] },
        },
        ex: 2,
        ey: 2,
        ez: 1,
        order: 12,
        bottom: WallBc::FreeSlip,
        top: WallBc::FreeSlip,
        initial: Initial::Rest,
        dealias: false,
        ..small(1)
    };
    let mut s = FluidSolver::new(p.validate().unwrap()).unwrap();
    let m = s.ops.mesh.clone();
    let nu = 0.05;
    let f = |t: f64| (-2.0 * nu * t).exp();
    let u = |t: f64| {
        [
            m.sample(|x, y, _| -x.cos() * y.sin() * f(t)),
            m.sample(|x, y, _| x.sin() * y.cos() * f(t)),
            vec![0.0; m.n_nodes()],
        ]
    };
    s.set_history(&[0.0], vec![u(0.0)]).unwrap();
    let check = |s: &FluidSolver, t: f64| {
        let max = |a: &[f64], e: &[f64]| a.iter().zip(e).map(|(a, e)| (a - e).abs()).fold(0.0, f64::max);
        let gp = s.pressure_gradient();
        let f2 = f(t) * f(t);
        let gpx = m.sample(|x, _, _| 0.5 * (2.0 * x).sin() * f2);
        let gpy = m.sample(|_, y, _| 0.5 * (2.0 * y).sin() * f2);
        assert!(max(&gp[0], &gpx) < 1e-6 && max(&gp[1], &gpy) < 1e-6, "grad p at t = {t}");
        let w = s.vorticity();
        assert!(max(&w[2], &m.sample(|x, y, _| 2.0 * x.cos() * y.cos() * f(t))) < 1e-6, "vorticity at t = {t}");
        let a = s.material_acceleration();
        let uu = u(t);
        let ax: Vec<f64> = (0..m.n_nodes()).map(|q| -2.0 * nu * uu[0][q] - gpx[q]).collect();
        let ay: Vec<f64> = (0..m.n_nodes()).map(|q| -2.0 * nu * uu[1][q] - gpy[q]).collect();
        assert!(
            max(&a[0], &ax) < 1e-6 && max(&a[1], &ay) < 1e-6,
            "Du/Dt at t = {t}: {} {}",
            max(&a[0], &ax),
            max(&a[1], &ay)
        );
    };
    check(&s, 0.0);
    for _ in 0..5 {
        s.advance(1e-3, None).unwrap();
    }
    check(&s, s.state.t);
}

/// PN–PN−2 with two-way coupling (φ_f and f_pf varying in space and time) and with a
/// constant flow rate: every step keeps the weak constraint D u = Q̃ (eq. 42) to the
/// pressure tolerance (absolute 1e-9 for Q ~ 1 here at pcg_tol = 1e-10), where PN–PN's
/// nodal residual of the same run is > 1e-6; the flow-rate correction (an x-independent
/// u_G, D u_G = 0) keeps it and holds the bulk velocity (1e-12), and the steady G is the
/// laminar one (1e-9 relative).
#[test]
fn pn_pn2_steps_keep_the_weak_divergence() {
    let mut pn2 = FluidRole::new(
        FluidParams { splitting: Splitting::PnPn2, ..small(1) }.validate().unwrap(),
        all_outputs(),
        true,
    )
    .unwrap();
    let mut pn = FluidRole::new(small(1).validate().unwrap(), all_outputs(), true).unwrap();
    for step in 0..6 {
        for r in [&mut pn2, &mut pn] {
            let t = r.solver().state.t;
            r.advance(step, t, 2e-3, feedback(r, step).as_ref()).unwrap();
        }
        let (a, b) = (pn2.solver().last, pn.solver().last);
        assert!(a.div_residual < 1e-9 && a.pressure.residual <= 1e-10, "step {step}: {a:?}");
        assert!(b.div_residual > 1e-6, "step {step}: {b:?}");
        // PN–PN's direct solve is exact on what it keeps: its residual is round-off even though
        // this source's ∫Q is not 0 (the dropped null-mode part is not counted)
        assert!(b.pressure.residual <= 1e-10, "step {step}: {b:?}");
    }
    let p = FluidParams { splitting: Splitting::PnPn2, ..flow_rate_channel() };
    let mut s = FluidSolver::new(p.validate().unwrap()).unwrap();
    let mut st = s.advance(0.02, None).unwrap();
    for _ in 0..600 {
        st = s.advance(0.02, None).unwrap();
        assert!((st.bulk_velocity - 0.4).abs() < 1e-12 && st.div_residual < 1e-9, "{st:?}");
    }
    let g_lam = 12.0 * 1.0 * 0.4;
    assert!(((st.g_x - g_lam) / g_lam).abs() < 1e-9, "G = {} vs {g_lam}", st.g_x);
}

/// A PN–PN−2 pressure solve that stops above its tolerance (here: one Jacobi-PCG
/// iteration allowed) is an error naming the step, the residual and the keys to change.
#[test]
fn pn_pn2_unconverged_pressure_is_an_error() {
    let p = FluidParams { splitting: Splitting::PnPn2, solver: SolverKind::Pcg, pcg_max_iter: 1, ..small(1) };
    let mut s = FluidSolver::new(p.validate().unwrap()).unwrap();
    let e = s.advance(2e-3, None).unwrap_err();
    assert!(matches!(e, FluidError::PressureNotConverged { step: 1, iterations: 1, .. }), "{e:?}");
    assert!(e.to_string().contains("fluid.pcg_max_iter"), "{e}");
}
