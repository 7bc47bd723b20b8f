//! The quick verification cases of `particle-proc verify` as tests: every row must pass.
//! (References and tolerances are stated where the rows are built, in `src/verify/`.)

use particle_proc::params::Scheme;
use particle_proc::verify::{self, Row};

fn assert_rows(rows: Vec<Row>) {
    assert!(!rows.is_empty());
    let failed: Vec<&Row> = rows.iter().filter(|r| !r.pass).collect();
    assert!(failed.is_empty(), "failed rows: {failed:#?}");
}

#[test]
fn restitution_and_contact_time_match_the_linear_spring_dashpot() {
    assert_rows(verify::impact::restitution_rows());
}

#[test]
fn oblique_impacts_match_rigid_body_theory() {
    assert_rows(verify::impact::oblique_rows());
}

#[test]
fn energy_is_conserved_for_elastic_frictionless_collisions() {
    assert_rows(verify::energy::energy_rows(1000, Scheme::Impulse, &[10.0, 20.0, 40.0]));
}

#[test]
fn settling_reaches_the_terminal_reynolds_number_and_second_order_transient() {
    assert_rows(verify::settling::settling_rows());
}

#[test]
fn a_sphere_under_a_steady_tangential_load_slips_at_the_viscous_law() {
    assert_rows(verify::sliding::sliding_rows());
}

#[test]
fn interpolation_is_exact_for_multilinear_fields() {
    assert_rows(verify::coupling::interpolation_rows());
}

#[test]
fn deposition_conserves_volume_momentum_and_flux() {
    assert_rows(verify::coupling::deposition_rows());
}

#[test]
fn one_and_two_threads_are_bit_identical() {
    assert_rows(verify::threads::thread_rows());
}

/// The 20 000-particle bed runs in `verify` (VERIFICATION.md); CI settles a 3 000-particle one.
#[test]
fn a_settled_bed_has_random_close_packing_and_a_fixed_bottom_layer() {
    assert_rows(verify::bed::bed_rows(3000));
}

/// The velocity-Verlet scheme: first-order restitution, energy, 1 vs 2 threads.
#[test]
fn the_verlet_scheme_converges_at_first_order_conserves_energy_and_is_deterministic() {
    assert_rows(verify::impact::verlet_restitution_rows());
    assert_rows(verify::energy::energy_rows(1000, Scheme::Verlet, &[10.0, 20.0]));
    assert_rows(verify::threads::verlet_thread_rows());
}
