//! A settled random bed (paper section 2): packing fraction of the interior, fixed bottom
//! layer, the φ profile.

use super::Row;
use crate::bedgen::{Rng, generate, hex_layer, interior_packing};
use crate::params::{ParticleParams, volume};

/// Parameters of a bed of `n` particles about 12 d_p deep in a square box.
pub fn bed_params(n: usize) -> ParticleParams {
    let mut p = ParticleParams::default();
    let d = p.physics.d_p;
    let area = n as f64 * volume(d) / (0.6 * 12.0 * d);
    let l = area.sqrt();
    let per_layer = ((l / (1.2 * d)).floor()).powi(2);
    let layers = (n as f64 / per_layer).ceil();
    (p.domain.lx, p.domain.ly, p.domain.lz, p.bed.n_particles) = (l, l, 4.0 * d + 1.2 * d * (layers + 2.0), Some(n));
    p
}

/// Rows, and the φ profile (slab centre, φ) for the report.
pub fn bed_rows_with_profile(n: usize) -> (Vec<Row>, Vec<(f64, f64)>) {
    let p = bed_params(n);
    let cfg = p.validate().expect("valid bed parameters");
    let (bed, report) = generate(&cfg).expect("bed generation");
    let (phi, prof) = interior_packing(&bed, &cfg);
    let h = 0.25 * cfg.d_p;
    let profile = prof.iter().enumerate().map(|(k, v)| ((k as f64 + 0.5) * h, *v)).collect();
    let n_fixed = bed.fixed.iter().filter(|f| **f).count();
    // the fixed layer is the hexagonal layer as generated (same seed): it never moved
    let layer = hex_layer(&cfg, &mut Rng::new(cfg.seed));
    let moved = (0..layer.len()).filter(|&i| !bed.fixed[i] || bed.x[i] != layer.x[i]).count();
    let rows = vec![
        Row::at_least(format!("bed_n{n}"), "particles", bed.len() as f64, 20_000f64.min(n as f64)),
        // 0.55–0.64: random (loose to close) packing of frictional spheres (the range)
        Row::new(format!("bed_n{n}_packing"), "interior phi", phi, 0.595, 0.045),
        Row::new(format!("bed_n{n}_fixed_layer"), "fixed particles moved or freed", moved as f64, 0.0, 0.0),
        Row::new(
            format!("bed_n{n}_fixed_layer"),
            "fixed particles (hexagonal layer)",
            n_fixed as f64,
            layer.len() as f64,
            0.0,
        ),
        Row::new(
            format!("bed_n{n}_at_rest"),
            "rms speed / Stokes settling speed",
            report.final_speed,
            0.0,
            crate::bedgen::REST_RMS,
        ),
    ];
    (rows, profile)
}

pub fn bed_rows(n: usize) -> Vec<Row> {
    bed_rows_with_profile(n).0
}
