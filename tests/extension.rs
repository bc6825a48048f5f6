//! An experimental system added from outside the crate, through the builder only: a uniform
//! body force (gravity) joins `SphSet::Contact`, after the momentum equation has overwritten
//! the accelerations and before integration.

mod common;

use bevy_ecs::prelude::*;
use ecap_ecs::components::{Acceleration, Particle};
use ecap_ecs::{Simulation, SphSet};

#[derive(Resource)]
struct Gravity(f64);

fn gravity(mut q: Query<(&Particle, &mut Acceleration)>, g: Res<Gravity>) {
    for (p, mut a) in q.iter_mut() {
        if !p.fixed {
            a.a.y -= g.0;
        }
    }
}

#[test]
fn extension_system_runs_in_its_set() {
    let ls = common::load("verification/flyer.ron", &[]);
    let mut sim = Simulation::builder(ls)
        .configure(|_, world| world.insert_resource(Gravity(1.0e6)))
        .add_systems(gravity.in_set(SphSet::Contact))
        .build();
    let vy0: f64 = sim.state().v.iter().map(|v| v.y).sum();
    for _ in 0..10 {
        sim.step().unwrap();
    }
    let st = sim.state();
    let vy: f64 = st.v.iter().map(|v| v.y).sum::<f64>() / st.v.len() as f64;
    let t = sim.clock().t;
    // Internal forces cancel in the mean; the wall pushes only along x.
    assert!(vy0.abs() < 1e-12);
    assert!(
        (vy + 1.0e6 * t).abs() < 1e-3 * 1.0e6 * t,
        "mean vy {vy} vs {}",
        -1.0e6 * t
    );
}

/// Halves every deviatoric stress through `Mut`, as an extension between the constitutive
/// update and the momentum equation might (a softening model, say).
fn soften(mut q: Query<&mut ecap_ecs::components::Stress>) {
    for mut s in q.iter_mut() {
        for t in s.tau.iter_mut() {
            *t *= 0.5;
        }
    }
}

/// The momentum system reads the per-particle records that the constitutive pass wrote,
/// unless a column they came from was written since: with a stress-changing extension in
/// `SphSet::Damage` (between the two), a run must give the same bits as a run in which the
/// momentum system always packs its records itself (the records resource removed). If it
/// used the constitutive pass's records, it would miss the halving.
#[test]
fn momentum_sees_stress_written_after_the_constitutive_pass() {
    let run = |records: bool| {
        let ls = common::load(
            "verification/oscillating_plate.ron",
            &[("numerics.dx", "0.004")],
        );
        let mut sim = Simulation::builder(ls)
            .add_systems(soften.in_set(SphSet::Damage))
            .build();
        if !records {
            sim.world
                .remove_resource::<ecap_ecs::systems::momentum::MomentumRecords>();
        }
        for _ in 0..30 {
            sim.step().unwrap();
        }
        sim.state()
    };
    let (a, b) = (run(true), run(false));
    assert_eq!(a.x, b.x);
    assert_eq!(a.v, b.v);
    assert_eq!(a.tau, b.tau);
    // And the extension did act: without it, the plate's stresses differ.
    let ls = common::load(
        "verification/oscillating_plate.ron",
        &[("numerics.dx", "0.004")],
    );
    let mut plain = Simulation::new(ls);
    for _ in 0..30 {
        plain.step().unwrap();
    }
    assert_ne!(plain.state().tau, a.tau);
}
