//! Physics verification against exact solutions and reference data (docs/validation.md, "Fluid
//! (SEM)"). Each test prints its table; tolerances are justified where they are set.

use fluid_proc::cases::{self, Flow2d, fitted_slope};
use fluid_proc::params::{CoupledDilatation, SolverKind, Splitting, WallBc};
use fluid_proc::reference::OS_GROWTH;

/// The parabola lies in the discrete space for N ≥ 2: steady error at round-off
/// (1e-12 relative ≈ 10⁴ ε, the conditioning of the stretched-mesh solves).
#[test]
fn laminar_closed_and_open_channels_are_exact_to_round_off() {
    println!("{:>3} {:>12} {:>12}", "N", "closed", "open");
    for n in [2, 3, 5] {
        let c = cases::laminar_channel(n, WallBc::NoSlip, 400).unwrap();
        let o = cases::laminar_channel(n, WallBc::FreeSlip, 400).unwrap();
        println!("{n:>3} {c:>12.3e} {o:>12.3e}");
        assert!(c < 1e-12 && o < 1e-12, "N={n}: closed {c:e}, open {o:e}");
    }
}

fn spatial_table(flow: Flow2d, el: usize, orders: &[usize], t_end: f64, dealias: bool, sp: Splitting) -> Vec<f64> {
    println!("{flow:?}, {sp:?}: error vs N on {el}x{el} elements (BDF3, dt = 1e-3, t = {t_end})");
    let errs: Vec<f64> =
        orders.iter().map(|&n| cases::flow2d_error(flow, n, el, 3, 1e-3, t_end, dealias, sp).unwrap()).collect();
    for (n, e) in orders.iter().zip(&errs) {
        println!("  N = {n:>2}: {e:.3e}");
    }
    errs
}

/// Exponential convergence: the decay rate −Δlog10(err)/ΔN stays above 0.4 and does not
/// fall with N (it would for algebraic convergence, err ~ N^−p); observed ≈ 1 for
/// Taylor–Green, 0.48 → 0.59 for the eddies with wavenumbers up to 5.
fn assert_exponential(errs: &[f64], dn: f64) {
    let rates: Vec<f64> = errs.windows(2).map(|w| (w[0] / w[1]).log10() / dn).collect();
    println!("  rates (decades per unit N): {rates:.3?}");
    for (i, r) in rates.iter().enumerate() {
        assert!(*r >= 0.4, "{errs:?}");
        if i > 0 {
            assert!(*r >= 0.9 * rates[i - 1], "rate falls: {rates:?}");
        }
    }
}

/// Taylor–Green and the eddies: error vs N falls exponentially.
#[test]
fn taylor_green_and_eddy_converge_exponentially_in_n() {
    let tg = spatial_table(Flow2d::TaylorGreen, 2, &[4, 6, 8, 10], 0.5, false, Splitting::PnPn);
    assert_exponential(&tg, 2.0);
    assert!(tg[3] < 1e-7);
    let ed = spatial_table(Flow2d::Eddy, 4, &[6, 8, 10], 0.1, true, Splitting::PnPn);
    assert_exponential(&ed, 2.0);
}

/// PN–PN−2: the laminar channels reach the steady parabola to round-off (1e-12, as PN–PN:
/// the steady discrete problem is solved exactly, the pressure being a constant) and
/// Taylor–Green converges exponentially in N (1e-7 at N = 10 as PN–PN; measured 6.9e-9).
#[test]
fn pn_pn2_laminar_channels_and_taylor_green() {
    for n in [2, 3, 5] {
        let c = cases::laminar_channel_split(n, WallBc::NoSlip, 400, Splitting::PnPn2).unwrap();
        let o = cases::laminar_channel_split(n, WallBc::FreeSlip, 400, Splitting::PnPn2).unwrap();
        println!("PN-PN-2 laminar N = {n}: closed {c:.3e}, open {o:.3e}");
        assert!(c < 1e-12 && o < 1e-12, "N={n}: closed {c:e}, open {o:e}");
    }
    let tg = spatial_table(Flow2d::TaylorGreen, 2, &[4, 6, 8, 10], 0.5, false, Splitting::PnPn2);
    assert_exponential(&tg, 2.0);
    assert!(tg[3] < 1e-7);
}

/// PN–PN−2 on the manufactured φ_f case (eq. 42): every step keeps the weak constraint
/// D u = Q̃ to the pressure-solver tolerance (pcg_tol = 1e-10; the residual relative to
/// max |Q| ≤ 10 × 1e-10) with the FDM-preconditioned PCG (≤ 1 iteration: its start, the
/// FDM inverse of E applied to the right-hand side, is exact to round-off) and with
/// Jacobi-PCG (N = 6: tens of iterations); the velocity error falls with N as for PN–PN (< 1e-6 at N = 12; PN–PN
/// 2.2e-7, measured 2.0e-7).
#[test]
fn pn_pn2_divergence_holds_to_the_solver_tolerance() {
    let mut last = 1.0;
    for (n, kind) in [(6, SolverKind::Pcg), (6, SolverKind::Fdm), (9, SolverKind::Fdm), (12, SolverKind::Fdm)] {
        let r =
            cases::divergence_case(n, 2, 0.01, 1.0, Splitting::PnPn2, kind, CoupledDilatation::BackwardEuler).unwrap();
        println!("N = {n:>2} {kind:?}: {r:?}");
        assert!(r.div_step <= 1e-9 && r.pressure.residual <= 1e-10, "{r:?}");
        match kind {
            SolverKind::Fdm => {
                assert!(r.pressure.iterations <= 1, "{r:?}");
                assert!(r.u_error <= last, "{r:?}");
                last = r.u_error;
            }
            SolverKind::Pcg => assert!(r.pressure.iterations > 10, "{r:?}"),
        }
    }
    assert!(last < 1e-6);
}

/// BDFk/EXTk: the fitted slope of log err vs log dt is k ± 0.25 (Taylor–Green at N = 14,
/// spatial floor ≈ 1e-12, far below the finest temporal error).
#[test]
fn taylor_green_temporal_order_is_k() {
    let dts = [0.04, 0.02, 0.01];
    for k in 1..=3 {
        let errs: Vec<f64> = dts
            .iter()
            .map(|&dt| cases::flow2d_error(Flow2d::TaylorGreen, 14, 2, k, dt, 1.0, false, Splitting::PnPn).unwrap())
            .collect();
        let s = fitted_slope(&dts, &errs);
        println!("BDF{k}: errors {:.3e} {:.3e} {:.3e}  slope {s:.3}", errs[0], errs[1], errs[2]);
        assert!((s - k as f64).abs() < 0.25, "BDF{k}: slope {s}");
    }
}

/// Orr–Sommerfeld, Re = 7500, α = 1: growth rate within 1e-4 relative (the issue).
#[test]
fn orr_sommerfeld_growth_rate_within_1e4() {
    let g = cases::orr_sommerfeld_growth(12, 2, 6, 0.01, 2.0, 12.0).unwrap();
    let rel = (g - OS_GROWTH) / OS_GROWTH;
    println!("growth {g:.10e} reference {OS_GROWTH:.10e} relative error {rel:.3e}");
    assert!(rel.abs() < 1e-4);
}

/// Variable φ_f (eq. 42): ∇·u = −(1/φ_f)Dφ_f/Dt and u = u_exact, converging with N; at
/// N = 12 the residual is below 1e-5 of max |Q| and u below 1e-6 (spatial error level).
#[test]
fn divergence_follows_the_volume_fraction() {
    let mut last = (1.0, 1.0);
    for n in [6, 9, 12] {
        let (div, uerr) = cases::divergence_constraint(n, 2, 0.01, 1.0).unwrap();
        println!("N = {n:>2}: |div u - Q|/|Q| = {div:.3e}, |u - u_exact|/|u| = {uerr:.3e}");
        assert!(div < last.0 && uerr < last.1);
        last = (div, uerr);
    }
    assert!(last.0 < 1e-5 && last.1 < 1e-6, "{last:?}");
}

/// Variable steps (Δt alternating h, h/2): BDF3/EXT3 with variable-step coefficients keeps
/// order 3 (fitted slope 3 ± 0.3 over h = 0.04, 0.02, 0.01) on Taylor–Green at N = 14.
#[test]
fn variable_step_bdf3_keeps_third_order() {
    use fluid_proc::FluidSolver;
    use fluid_proc::params::{Domain, FluidParams, Forcing, Initial};
    use std::f64::consts::PI;
    let hs = [0.04, 0.02, 0.01];
    let errs: Vec<f64> = hs
        .iter()
        .map(|&h| {
            let p = FluidParams {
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
                order: 14,
                bottom: WallBc::FreeSlip,
                top: WallBc::FreeSlip,
                dealias: false,
                initial: Initial::Rest,
                cfl_max: 0.9,
                ..Default::default()
            };
            let mut s = FluidSolver::new(p.validate().unwrap()).unwrap();
            let m = s.ops.mesh.clone();
            let field = |t: f64| {
                let f = (-0.1 * t).exp();
                [
                    m.sample(|x, y, _| -x.cos() * y.sin() * f),
                    m.sample(|x, y, _| x.sin() * y.cos() * f),
                    vec![0.0; m.n_nodes()],
                ]
            };
            let times = [0.0, -h / 2.0, -1.5 * h];
            s.set_history(&times, times.iter().map(|&t| field(t)).collect()).unwrap();
            let mut k = 0;
            while s.state.t < 1.5 - 1e-12 {
                s.advance(if k % 2 == 0 { h } else { h / 2.0 }, None).unwrap();
                k += 1;
            }
            let ex = field(s.state.t);
            (0..2)
                .map(|c| s.state.u[c].iter().zip(&ex[c]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
                .fold(0.0, f64::max)
        })
        .collect();
    let slope = fitted_slope(&hs, &errs);
    println!("variable-step BDF3: errors {errs:?}, slope {slope:.3}");
    assert!((slope - 3.0).abs() < 0.3, "{errs:?}");
}

/// The pressure gradient and Du/Dt sent to the particles on the manufactured φ_f case
/// (eq. 42, N = 12, Δt = 0.04, 0.02, 0.01 to t = 1), against the exact flow's: with
/// `coupled_dilatation = backward_euler` (the default) they converge at first order in Δt
/// (fitted slope 1 ± 0.1; measured 0.995 and 1.005, errors 2.6e-2 → 6.5e-3 and 3.0e-2 →
/// 7.5e-3); with `bdf` they are ≥ 20× smaller at every Δt and fall faster until the spatial
/// floor (slope > 1.5 from Δt = 0.04 to 0.02; measured 2.2 for ∇p, 6.6e-5 → 1.4e-5, which
/// then levels off at 1.2e-5, and 2.0 for Du/Dt, 5.4e-4 → 1.4e-4 → 3.4e-5); the velocity
/// is the same bit for bit.
#[test]
fn coupled_pressure_converges_at_the_chosen_order() {
    let dts = [0.04, 0.02, 0.01];
    let run = |d| dts.map(|dt| cases::divergence_case(12, 2, dt, 1.0, Splitting::PnPn, SolverKind::Fdm, d).unwrap());
    let (be, bdf) = (run(CoupledDilatation::BackwardEuler), run(CoupledDilatation::Bdf));
    for (name, r) in [("backward Euler", &be), ("BDF3", &bdf)] {
        let gp: Vec<f64> = r.iter().map(|r| r.grad_p_error).collect();
        let a: Vec<f64> = r.iter().map(|r| r.du_dt_error).collect();
        println!(
            "{name}: grad p {gp:?} slope {:.3}; Du/Dt {a:?} slope {:.3}",
            fitted_slope(&dts, &gp),
            fitted_slope(&dts, &a)
        );
    }
    for (b, k) in be.iter().zip(&bdf) {
        assert_eq!((b.u_error, b.div_step), (k.u_error, k.div_step), "the velocity depends on the option");
    }
    let slope = |r: &[cases::DivergenceReport; 3], f: fn(&cases::DivergenceReport) -> f64| {
        fitted_slope(&dts, &r.iter().map(f).collect::<Vec<_>>())
    };
    for f in [|r: &cases::DivergenceReport| r.grad_p_error, |r: &cases::DivergenceReport| r.du_dt_error] {
        assert!((slope(&be, f) - 1.0).abs() < 0.1, "backward Euler slope {}", slope(&be, f));
        let before_floor = (f(&bdf[0]) / f(&bdf[1])).log2();
        assert!(before_floor > 1.5, "BDF slope {before_floor} from dt = 0.04 to 0.02");
        assert!(be.iter().zip(&bdf).all(|(b, k)| f(k) < f(b) / 20.0), "BDF not below backward Euler");
    }
}
