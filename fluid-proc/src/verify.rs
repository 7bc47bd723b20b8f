//! The `fluid-proc verify` suite: the quick verification cases of docs/validation.md ("Fluid
//! (SEM)"), each row measured vs reference with its tolerance ([`schemas::verify::Row`]:
//! a row passes when |measured − reference| ≤ tolerance).

use crate::cases::{self, Flow2d, fitted_slope, linear_slope};
use crate::error::FluidError;
use crate::params::Splitting::{PnPn, PnPn2};
use crate::params::{CoupledDilatation, SolverKind, WallBc};
use crate::reference::OS_GROWTH;

pub use schemas::verify::Row;

/// Progress callback: called with each row as it is measured.
pub fn run(mut report: impl FnMut(&Row)) -> Result<Vec<Row>, FluidError> {
    let mut rows = Vec::new();
    let mut push = |r: Row, rows: &mut Vec<Row>| {
        report(&r);
        rows.push(r);
    };
    // Laminar channels from rest to the steady state: the parabola is in the discrete
    // space for every N ≥ 2, so the error is round-off: 1e-12 relative (≈ 10⁴ ε).
    for (case, top, sp, ns) in [
        ("poiseuille_closed", WallBc::NoSlip, PnPn, vec![2, 5, 8]),
        ("poiseuille_open", WallBc::FreeSlip, PnPn, vec![2, 5, 8]),
        ("poiseuille_closed_pn_pn2", WallBc::NoSlip, PnPn2, vec![2, 8]),
        ("poiseuille_open_pn_pn2", WallBc::FreeSlip, PnPn2, vec![2, 8]),
    ] {
        for n in ns {
            let e = cases::laminar_channel_split(n, top, 400, sp)?;
            push(
                Row::new(case, format!("max |u - u_exact| / max u_exact, N={n}, stretched z"), e, 0.0, 1e-12),
                &mut rows,
            );
        }
    }
    // Spatial convergence: exponential in N. Reported: the error at the finest N (tolerance
    // = the level of a well-resolved spectral result) and the fitted decay rate
    // −d log10(err)/dN, required ≥ 0.5 decade per order (reference 1.5 ± 1).
    for (case, flow, el, orders, dt, t_end, fine_tol, dealias, sp) in [
        ("taylor_green_spatial", Flow2d::TaylorGreen, 2, vec![4, 6, 8, 10, 12], 1e-3, 0.5, 1e-9, false, PnPn),
        ("eddy_spatial", Flow2d::Eddy, 4, vec![6, 8, 10, 12], 1e-3, 0.1, 1e-3, true, PnPn),
        ("taylor_green_spatial_pn_pn2", Flow2d::TaylorGreen, 2, vec![4, 6, 8, 10, 12], 1e-3, 0.5, 1e-9, false, PnPn2),
    ] {
        let errs: Vec<f64> = orders
            .iter()
            .map(|&n| cases::flow2d_error(flow, n, el, 3, dt, t_end, dealias, sp))
            .collect::<Result<_, _>>()?;
        let ns: Vec<f64> = orders.iter().map(|&n| n as f64).collect();
        let lg: Vec<f64> = errs.iter().map(|e| e.log10()).collect();
        let rate = -linear_slope(&ns, &lg);
        let (n_fine, e_fine) = (*orders.last().expect("non-empty"), *errs.last().expect("non-empty"));
        push(
            Row::new(case, format!("max velocity error, N={n_fine}, {el}x{el} elements"), e_fine, 0.0, fine_tol),
            &mut rows,
        );
        let listed: Vec<String> = orders.iter().zip(&errs).map(|(n, e)| format!("N{n}:{e:.1e}")).collect();
        push(
            Row::new(case, format!("decades of error per unit N, fitted ({})", listed.join(" ")), rate, 1.5, 1.0),
            &mut rows,
        );
    }
    // Temporal convergence: fitted slope of log err vs log dt equals k for BDFk (±0.25:
    // the asymptotic range is entered from above). Spatial floors (≈ 1e-12 Taylor–Green at
    // N = 14 on 2×2; ≈ 1e-8 eddies at N = 14 on 6×6) lie below the finest temporal error.
    for (case, flow, n, el, t_end, dts, dealias) in [
        ("taylor_green_temporal", Flow2d::TaylorGreen, 14, 2, 1.0, [0.04, 0.02, 0.01], false),
        ("eddy_temporal", Flow2d::Eddy, 14, 6, 0.2, [0.004, 0.003, 0.002], false),
    ] {
        for k in 1..=3 {
            let errs: Vec<f64> = dts
                .iter()
                .map(|&dt| cases::flow2d_error(flow, n, el, k, dt, t_end, dealias, PnPn))
                .collect::<Result<_, _>>()?;
            let slope = fitted_slope(&dts, &errs);
            push(
                Row::new(
                    case,
                    format!("order of BDF{k}/EXT{k} (errors {:.2e} {:.2e} {:.2e})", errs[0], errs[1], errs[2]),
                    slope,
                    k as f64,
                    0.25,
                ),
                &mut rows,
            );
        }
    }
    // Orr–Sommerfeld growth rate: within 1e-4 relative (the requirement).
    let g = cases::orr_sommerfeld_growth(12, 2, 6, 0.01, 2.0, 12.0)?;
    push(
        Row::new(
            "orr_sommerfeld",
            "growth rate (energy, t = 2..12), N=12, 2x1x6 elements, dt=0.01",
            g,
            OS_GROWTH,
            1e-4 * OS_GROWTH,
        ),
        &mut rows,
    );
    // Variable φ_f: ∇·u = −(1/φ_f) Dφ_f/Dt (eq. 42); residual relative to max |Q|, bounded
    // by the spatial discretisation error (1e-5 at N = 12), and the velocity error.
    let (div, uerr) = cases::divergence_constraint(12, 2, 0.01, 1.0)?;
    push(Row::new("divergence_phi", "max |div u + (1/phi_f) Dphi_f/Dt| / max |Q|, N=12", div, 0.0, 1e-5), &mut rows);
    push(Row::new("divergence_phi", "max |u - u_exact| / max |u_exact|, N=12", uerr, 0.0, 1e-6), &mut rows);
    // PN–PN−2: the weak constraint D u = Q̃ holds at every step to the pressure-solve
    // tolerance (pcg_tol = 1e-10: residual ≤ 10 × 1e-10 of max |Q|), with the exact FDM
    // inverse of E as preconditioner (its start already meets the tolerance: 0 PCG
    // iterations, ≤ 1 allowed) and with Jacobi on diag(E) (a shorter run: 20 steps); the
    // velocity error is spectral as for PN–PN.
    let r = cases::divergence_case(12, 2, 0.01, 1.0, PnPn2, SolverKind::Fdm, CoupledDilatation::BackwardEuler)?;
    let case = "divergence_phi_pn_pn2";
    push(
        Row::new(
            case,
            format!(
                "max over steps of max|D u - Q~|/w / max |Q|, N=12, FDM-preconditioned PCG (residual {:.1e})",
                r.pressure.residual
            ),
            r.div_step,
            0.0,
            1e-9,
        ),
        &mut rows,
    );
    push(
        Row::new(case, "PCG iterations per step after the FDM start, max", r.pressure.iterations as f64, 0.0, 1.0),
        &mut rows,
    );
    push(Row::new(case, "max |u - u_exact| / max |u_exact|, N=12", r.u_error, 0.0, 1e-6), &mut rows);
    let j = cases::divergence_case(12, 2, 0.01, 0.2, PnPn2, SolverKind::Pcg, CoupledDilatation::BackwardEuler)?;
    push(
        Row::new(
            case,
            format!(
                "max over 20 steps of max|D u - Q~|/w / max |Q|, N=12, Jacobi-PCG ({} it, residual {:.1e})",
                j.pressure.iterations, j.pressure.residual
            ),
            j.div_step,
            0.0,
            1e-9,
        ),
        &mut rows,
    );
    Ok(rows)
}
