//! The energy audit of `summary.json` (`energy`): the boundaries' work against kinetic plus
//! internal energy, on a case without external work (the flyer: energy conserved through an
//! impact and rebound) and on a short coarse ECAP run (the punch's work), whose work the
//! series' punch force and travel give independently.

mod common;

use ecap_ecs::run::{RunOptions, Simulation, run};
use serde_json::Value;

fn audit(rel: &str, overrides: &[(&str, &str)], opts: &RunOptions) -> (Value, Value) {
    let mut sim = Simulation::new(common::load(rel, overrides));
    let rep = run(&mut sim, opts).unwrap();
    assert!(rep.failure.is_none(), "{:?}", rep.failure);
    (rep.summary["energy"].clone(), rep.summary)
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"))
}

#[test]
fn flyer_conserves_energy_through_impact() {
    let (e, _) = audit("verification/flyer.ron", &[], &RunOptions::default());
    flyer_checks(&e);
    // At twice the shipped Courant number the internal energy booked with the end-of-step
    // stress alone created 7.1 % of the energy (½ΔσΔε more in every step, loading or
    // unloading); the trapezoidal rule keeps it within the 5 % (measured −1.2 %).
    let (e, _) = audit(
        "verification/flyer.ron",
        &[("numerics.cfl", "0.5")],
        &RunOptions::default(),
    );
    flyer_checks(&e);
}

fn flyer_checks(e: &Value) {
    // A fixed wall does no work: all the energy is the block's initial kinetic energy,
    // ½ m v₀², which contact turns into strain energy and back.
    assert_eq!(f(e, "external_work_j_per_m"), 0.0);
    assert!(f(e, "initial_j_per_m") > 0.0);
    assert!(f(e, "max_imbalance").abs() < 0.05, "{e}");
    assert_eq!(e["balanced"], Value::Bool(true));
    // Frictionless: no friction heat.
    assert_eq!(f(e, "friction_heat_j_per_m"), 0.0);
}

/// fe_can at dx = 1 mm to 1.2 ms with `extra` overrides: the audit and the run's directory.
fn fe_can_audit(extra: &[(&str, &str)]) -> (Value, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let opts = RunOptions {
        out: Some(dir.path().to_path_buf()),
        until: Some(1.2e-3),
        ..Default::default()
    };
    let mut set = vec![
        ("numerics.dx", "0.001"),
        ("output.maps", "[]"),
        ("output.curves", "false"),
    ];
    set.extend_from_slice(extra);
    (audit("fe_can.ron", &set, &opts).0, dir)
}

#[test]
fn punch_work_balances_internal_and_kinetic_energy_in_ecap() {
    let (e, dir) = fe_can_audit(&[]);
    let w = f(&e, "external_work_j_per_m");
    assert!(w > 0.0, "{e}");
    assert_eq!(f(&e["work_by_boundary_j_per_m"], "die"), 0.0);
    // Within 5 % over the whole run, as LS-DYNA's energy ratio or Abaqus' ETOTAL is read.
    assert!(f(&e, "max_imbalance").abs() < 0.05, "{e}");
    assert!(f(&e, "imbalance").abs() <= f(&e, "max_imbalance").abs());
    let (ke, ie) = (f(&e, "kinetic_j_per_m"), f(&e, "internal_j_per_m"));
    // The artificial stress (ε = 0.3) does work on the flow, which ends as plastic work in IE.
    let wr = f(&e, "artificial_stress_work_j_per_m");
    assert!(wr > 0.0, "{e}");
    // The penalty springs of die and punch hold some of the work.
    let ec = f(&e, "contact_energy_j_per_m");
    assert!(ec > 0.0, "{e}");
    assert!(((w + wr - ke - ie - ec) - f(&e, "unaccounted_j_per_m")).abs() <= 1e-9 * w);
    // Nearly all of it is dissipated (plastic work), little stored elastically.
    assert!(f(&e, "dissipated_j_per_m") > 0.9 * ie, "{e}");

    // The same work from the series, by trapezoids on the samples: the punch moves along −y
    // and the material pushes it along +y (`punch_fy` > 0), so its work on the material is
    // ∫ F_y d|d|.
    let t = ecap_ecs::export::read_table(&dir.path().join("series.parquet")).unwrap();
    let fy = t.f64("punch_fy").unwrap();
    let d = t.f64("punch_displacement").unwrap();
    let ws: f64 = (1..d.len())
        .map(|k| 0.5 * (fy[k] + fy[k - 1]) * (d[k] - d[k - 1]))
        .sum();
    assert!((ws - w).abs() < 0.02 * w, "series {ws} vs audit {w}");
}

/// With wall friction the heat of the friction, which no particle's internal energy receives,
/// is audited beside KE + IE: fe_can at dx = 1 mm, µ = 0.1, to 1.2 ms, where it is about half
/// the punch's work. The balance closes within 5 % with it and would miss by far more than
/// 5 % without it.
#[test]
fn friction_heat_closes_the_balance_with_wall_friction() {
    let (e, _dir) = fe_can_audit(&[("numerics.wall_friction", "0.1")]);
    let (w, ke, ie, q, wr, ec) = (
        f(&e, "external_work_j_per_m"),
        f(&e, "kinetic_j_per_m"),
        f(&e, "internal_j_per_m"),
        f(&e, "friction_heat_j_per_m"),
        f(&e, "artificial_stress_work_j_per_m"),
        f(&e, "contact_energy_j_per_m"),
    );
    assert!(q > 0.2 * w, "{e}");
    assert!(((w + wr - ke - ie - q - ec) - f(&e, "unaccounted_j_per_m")).abs() <= 1e-9 * w);
    assert!(f(&e, "max_imbalance").abs() < 0.05, "{e}");
    assert!((w - ke - ie) / w > 0.2, "{e}");
}

/// Where many particles fail, the debris contacts hold and dissipate a part of the work that
/// no particle's internal energy receives: fe_can at dx = 1 mm over the whole stroke (309
/// failed particles) balances within 5 % with the contact energy (measured +0.02 %) and would
/// miss by more than 5 % without it (+10.0 %).
#[test]
fn contact_energy_closes_the_balance_of_a_cracking_billet() {
    let dir = tempfile::tempdir().unwrap();
    let opts = RunOptions {
        out: Some(dir.path().to_path_buf()),
        ..Default::default()
    };
    let set = [
        ("numerics.dx", "0.001"),
        ("output.maps", "[]"),
        ("output.curves", "false"),
    ];
    let (e, _) = audit("fe_can.ron", &set, &opts);
    let (w, ke, ie, wr, ec) = (
        f(&e, "external_work_j_per_m"),
        f(&e, "kinetic_j_per_m"),
        f(&e, "internal_j_per_m"),
        f(&e, "artificial_stress_work_j_per_m"),
        f(&e, "contact_energy_j_per_m"),
    );
    assert!(f(&e, "max_imbalance").abs() < 0.05, "{e}");
    assert!((w + wr - ke - ie) / w > 0.05, "{e}");
    assert!(ec > 0.05 * w, "{e}");
}
