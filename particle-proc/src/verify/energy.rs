//! Energy conservation: e_n = 1, μ_c = 0, no body force, ≥ 1000 particles in a periodic box
//! (elastic walls at top and bottom). Kinetic plus contact-elastic energy must stay constant;
//! the drift falls with Δt at the integrator's order.

use super::{Row, dry_params, fit_slope};
use crate::bedgen::Rng;
use crate::params::{Scheme, contact_time, volume};
use crate::particles::Particles;
use crate::solver::{Dem, FluidSource};

/// Relative energy change after 300 contact times and the number of collisions (total
/// contact duration / t_c), at `steps` steps per contact with the integration `scheme`.
pub fn energy_drift(n: usize, steps: f64, scheme: Scheme) -> (f64, f64) {
    let mut p = dry_params(1.0, 0.0);
    p.time.scheme = scheme;
    p.model.tangential = Some(false);
    let d = p.physics.d_p;
    let phi = 0.2;
    let l = (n as f64 * volume(d) / phi).cbrt();
    (p.domain.lx, p.domain.ly, p.domain.lz) = (l, l, l);
    let m = p.physics.beta * volume(d);
    let tc = contact_time(0.5 * m, p.collision.k_c, 1.0);
    let dt = tc / steps;
    p.time.dt = Some(dt);
    let cfg = p.validate().expect("valid energy-box parameters");
    // jittered cubic lattice, Gaussian velocities (seeded)
    let per = (n as f64).cbrt().ceil() as usize;
    let a = l / per as f64;
    let mut rng = Rng::new(7);
    let mut parts = Particles::default();
    let gauss =
        |rng: &mut Rng| (-2.0 * (1.0 - rng.uniform()).ln()).sqrt() * (2.0 * std::f64::consts::PI * rng.uniform()).cos();
    for k in 0..n {
        let (i, j, kz) = (k % per, (k / per) % per, k / (per * per));
        let jit = 0.4 * (a - d);
        let x = [
            (i as f64 + 0.5) * a + rng.range(-jit, jit),
            (j as f64 + 0.5) * a + rng.range(-jit, jit),
            (kz as f64 + 0.5) * a + rng.range(-jit, jit),
        ];
        parts.push(x, d, cfg.beta, false);
        parts.v[k] = [gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)];
    }
    let mut dem = Dem::new(cfg, parts).expect("energy box");
    let e0 = dem.kinetic_energy() + dem.contact_energy();
    let t_end = 300.0 * tc;
    let mut contact_time_sum = 0.0;
    while dem.time < t_end {
        dem.step(dt, &FluidSource::None).expect("energy step");
        contact_time_sum += dem.stats.contacts as f64 * dt;
    }
    let e1 = dem.kinetic_energy() + dem.contact_energy();
    // each pair contact is counted from both sides
    ((e1 - e0).abs() / e0, 0.5 * contact_time_sum / tc)
}

/// Energy rows of `n` particles with the integration `scheme` (the Verlet rows are named
/// `energy_verlet_…`); `ns`: the steps per contact, at least two.
pub fn energy_rows(n: usize, scheme: Scheme, ns: &[f64]) -> Vec<Row> {
    let res: Vec<(f64, f64)> = ns.iter().map(|s| energy_drift(n, *s, scheme)).collect();
    let name =
        if scheme == Scheme::Impulse { format!("energy_n{n}") } else { format!("energy_{}_n{n}", scheme.name()) };
    let mut rows = Vec::new();
    for (s, (drift, coll)) in ns.iter().zip(&res) {
        // 1e-6 relative per collision: 4× the measured 2.5e-7 (impulse) and 11× the 9.2e-8
        // (Verlet) at 10 steps; the drift falls at fourth order to a round-off floor of ~1e-9
        // (VERIFICATION.md)
        rows.push(Row::new(format!("{name}_steps{s}"), "|dE|/E per collision", drift / coll, 0.0, 1e-6));
    }
    rows.push(Row::at_least(
        name.clone(),
        format!("collisions at {} steps (>= 2 per particle)", ns[1]),
        res[1].1,
        2.0 * n as f64,
    ));
    // order between the first two step counts (above the round-off floor)
    let order = -fit_slope(&ns[..2], &[res[0].0 / res[0].1, res[1].0 / res[1].1]);
    rows.push(Row::at_least(
        format!("{name}_order"),
        format!("order of drift per collision, {} to {} steps", ns[0], ns[1]),
        order,
        2.0,
    ));
    rows
}
