//! Verification cases with closed-form answers (docs/physics.md §9), run through the CLI's own
//! driver. Release mode (`cargo test --release`) keeps these to seconds.

mod common;

use ecap_ecs::run::{RunOptions, run};
use ecap_ecs::{Simulation, materials::MaterialSpec};

fn measured(rel: &str, overrides: &[(&str, &str)], until: Option<f64>) -> serde_json::Value {
    let ls = common::load(rel, overrides);
    let mut sim = Simulation::new(ls);
    let rep = run(
        &mut sim,
        &RunOptions {
            until,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(rep.failure.is_none(), "{:?}", rep.failure);
    rep.summary["measured"].clone()
}

/// Elastic flyer on a rigid wall: the stress behind the front is ρ c_L v₀ within 5 %.
#[test]
fn flyer_contact_stress_is_rho_cl_v0() {
    let ls = common::load("verification/flyer.ron", &[]);
    let steel: &MaterialSpec = &ls.materials["steel"];
    let expected = steel.density * steel.longitudinal_sound_speed() * 10.0;
    let m = measured("verification/flyer.ron", &[], None);
    let got = m["contact_stress_pa"].as_f64().unwrap();
    let err = (got - expected).abs() / expected;
    assert!(
        err < 0.05,
        "contact stress {got:e} Pa vs ρ c_L v₀ = {expected:e} Pa ({:.1} %)",
        err * 100.0
    );
}

/// Exact first-mode period of the plate (thin-plate theory, plane strain), s.
const PLATE_PERIOD: f64 = 0.2541;

fn plate_period(dx: &str) -> f64 {
    // Until the first return through the rest position (half a period) plus a margin: the
    // period estimator then uses 2 × the first crossing time.
    let m = measured(
        "verification/oscillating_plate.ron",
        &[("numerics.dx", dx)],
        Some(0.18),
    );
    m["tip_period_s"].as_f64().unwrap()
}

/// The oscillating plate at H/dx = 10 (1,250 particles) with the shipped numerics (ε = 0.1,
/// α = β = 2): 0.2734 s (+7.6 %). At this resolution the error is the discretisation's: the
/// corrected kernel gradient in the momentum equation as well as in the strain rate
/// (Bonet–Lok form, see `systems/momentum.rs`) gives +7.6 % (+15.4 % with the plain stress
/// term at ε = 0.3); a Bloch-wave analysis of the linearised scheme on an infinite plate (no
/// clamp, no artificial terms) gives +4.6 % against thin-plate theory, the clamp ≈ 2 %
/// (halving when L doubles). This test guards that accuracy: within 20 %, and the plate must
/// be *too soft* (a stiffer-than-theory result would mean a different error).
#[test]
fn plate_period_at_h_dx_10() {
    let t = plate_period("0.002");
    let err = (t - PLATE_PERIOD) / PLATE_PERIOD;
    assert!(
        err > 0.0 && err < 0.20,
        "period {t} s ({:+.1} %)",
        err * 100.0
    );
}

/// The bar on the shipped scene (H/dx = 20, 5,000 particles), over its first two
/// crossings of the rest position (to t = 0.3 s, 52,000 steps; about 2 minutes on two
/// threads): period within 3 % of 0.2541 s (measured 0.2610 s, +2.7 %; the whole 0.55 s of
/// `ecap-ecs scene oscillating_plate.ron` gives 0.2610 s as well, four crossings) and amplitude
/// within 10 % of V_f c₀/ω (measured 0.02313 m, +0.3 %).
#[test]
fn plate_period_within_3_percent() {
    let m = measured("verification/oscillating_plate.ron", &[], Some(0.3));
    let t = m["tip_period_s"].as_f64().unwrap();
    let a = m["tip_amplitude_m"].as_f64().unwrap();
    // V_f c₀/ω with c₀ = √(K/ρ) of the scene's material (57.03 m/s) and ω = 2π/0.2541 s.
    let ls = common::load("verification/oscillating_plate.ron", &[]);
    let c0 = ls.materials["plate"].bulk_sound_speed();
    assert!((c0 - 57.03).abs() < 0.01, "c₀ = {c0} m/s");
    let a_ref = 0.01 * c0 * PLATE_PERIOD / (2.0 * std::f64::consts::PI);
    assert!(
        (t - PLATE_PERIOD).abs() / PLATE_PERIOD < 0.03,
        "period {t} s ({:+.2} %)",
        (t / PLATE_PERIOD - 1.0) * 100.0
    );
    assert!(
        (a - a_ref).abs() / a_ref < 0.10,
        "amplitude {a} m against {a_ref} m"
    );
}

/// Convergence: the period error at H/dx = 20 is at most 0.6 × the error at H/dx = 10
/// (measured with the shipped numerics: +2.7 % vs +7.6 %). About 3 minutes in release mode:
/// `cargo test --release -- --ignored plate_period_converges_first_order`.
#[test]
#[ignore = "long: about 3 minutes"]
fn plate_period_converges_first_order() {
    let e10 = plate_period("0.002") / PLATE_PERIOD - 1.0;
    let e20 = plate_period("0.001") / PLATE_PERIOD - 1.0;
    assert!(
        e20 > 0.0 && e20 < 0.6 * e10,
        "error {e10} at H/dx 10, {e20} at H/dx 20"
    );
}

/// The corrected momentum equation (`numerics.gradient_correction`, Bonet–Lok form) stays
/// antisymmetric in the pair: after a few steps of the plate (bending, with the clamp's fixed
/// particles in the sums), Σ mᵢ aᵢ over all particles vanishes to round-off.
#[test]
fn corrected_momentum_conserves_linear_momentum() {
    use ecap_ecs::components::{Acceleration, Particle};
    let ls = common::load("verification/oscillating_plate.ron", &[]);
    assert!(ls.scene.numerics.gradient_correction);
    let mut sim = Simulation::new(ls);
    for _ in 0..20 {
        sim.step().unwrap();
    }
    let mut q = sim.world.query::<(&Particle, &Acceleration)>();
    let (mut sum, mut scale) = (glam::DVec2::ZERO, 0.0);
    for (p, a) in q.iter(&sim.world) {
        sum += p.mass * a.a;
        scale += p.mass * a.a.length();
    }
    assert!(scale > 0.0);
    assert!(
        sum.length() < 1e-10 * scale,
        "Σ m a = {sum} (Σ m |a| = {scale})"
    );
}

/// The series' `elastic_energy` is the stored elastic energy: on the elastic plate
/// (H/dx = 10, the shipped numerics) kinetic plus elastic energy stays within 10 % of the
/// initial kinetic energy over the first 0.1 s (measured: 0.1621–0.1697 J/m against
/// 0.1626 J/m; the artificial stress does some work, see
/// docs/decisions/0013-oscillating-plate-numerics.md), and a quarter period in it holds most
/// of the energy. A wrong factor in the formula (1/2G for 1/4G, or K for 1/2K) breaks both.
#[test]
fn plate_mechanical_energy_is_kinetic_plus_elastic() {
    let dir = tempfile::tempdir().unwrap();
    let ls = common::load(
        "verification/oscillating_plate.ron",
        &[("numerics.dx", "0.002")],
    );
    let mut sim = Simulation::new(ls);
    let rep = run(
        &mut sim,
        &RunOptions {
            until: Some(0.1),
            out: Some(dir.path().to_path_buf()),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(rep.failure.is_none(), "{:?}", rep.failure);
    let series = ecap_ecs::export::read_table(&dir.path().join("series.parquet")).unwrap();
    let col = |name: &str| {
        series
            .f64(name)
            .unwrap_or_else(|| panic!("no Float64 column {name}"))
            .to_vec()
    };
    let (t, ke, el) = (col("time"), col("kinetic_energy"), col("elastic_energy"));
    assert_eq!(
        col("plate_elastic_energy"),
        el,
        "one body: the total is the body's"
    );
    let e0 = ke[0];
    assert!(e0 > 0.1, "initial kinetic energy {e0} J/m");
    for k in 0..t.len() {
        let e = ke[k] + el[k];
        assert!(
            (e - e0).abs() < 0.10 * e0,
            "t = {} s: kinetic {} + elastic {} J/m against {e0}",
            t[k],
            ke[k],
            el[k]
        );
    }
    // Near the first extreme (T/4 ≈ 0.07 s) the energy is mostly elastic.
    let k = t.iter().position(|&x| x >= 0.068).unwrap();
    assert!(
        el[k] > 0.8 * (ke[k] + el[k]),
        "t = {}: elastic {} kinetic {}",
        t[k],
        el[k],
        ke[k]
    );
}
