//! Cell-ordered storage (`numerics.reorder_every`, systems/reorder.rs): a run whose particle
//! table is re-sorted agrees with the unsorted run to round-off, particle by particle, and a
//! particle component that the reorder does not know stops the run with its name.

mod common;

use bevy_ecs::prelude::*;
use ecap_ecs::Simulation;
use ecap_ecs::components::Particle;
use ecap_ecs::resources::NeighborList;

fn segal(reorder_every: &str) -> Simulation {
    let ls = common::load(
        "verification/segal.ron",
        &[
            ("numerics.dx", "0.001"),
            ("numerics.reorder_every", reorder_every),
        ],
    );
    Simulation::new(ls)
}

/// Segal at dx = 1 mm (500 particles), 6,000 steps (into the punch's ramp, the billet
/// compressed against the die), sorted every 100 steps, against the same run never sorted.
/// The table is really permuted (its rows are not in id order), yet `state()` gives every
/// particle's position within 1e-9 dx and velocity within 1e-9 of the largest speed of the
/// unsorted run, read by id: the same physics, summed in another order.
#[test]
fn reordered_run_agrees_with_the_unsorted_run_by_id() {
    let steps = 6_000;
    let mut a = segal("0");
    let mut b = segal("100");
    for _ in 0..steps {
        a.step().unwrap();
        b.step().unwrap();
    }
    // Sorted at steps 100, 200, …, 5,900; a sort that finds the order unchanged is not counted.
    let sorts = b.world.resource::<NeighborList>().reorders;
    assert!((1..=59).contains(&sorts), "{sorts} sorts");
    assert_eq!(a.world.resource::<NeighborList>().reorders, 0);
    let table_ids = b.state_in_table_order().id;
    assert!(
        !table_ids.is_sorted(),
        "the reorder left the table in id order"
    );
    let (sa, sb) = (a.state(), b.state());
    assert!(sb.id.is_sorted());
    let (vmax, dxmax, dvmax) = common::state_difference(&sa, &sb);
    let dx = 0.001;
    assert!(vmax > 1.0, "nothing moved: |v|max = {vmax}");
    assert!(dxmax < 1e-9 * dx, "positions differ by {dxmax} m");
    assert!(
        dvmax < 1e-9 * vmax,
        "velocities differ by {dvmax} of {vmax} m/s"
    );
}

/// A component an extension puts on every particle.
#[derive(Component, Clone, Copy, Debug)]
struct Tag(u32);

fn tagged(register: bool) -> Simulation {
    let ls = common::load(
        "verification/segal.ron",
        &[("numerics.dx", "0.001"), ("numerics.reorder_every", "5")],
    );
    let b = Simulation::builder(ls).configure(|_, world| {
        let tags: Vec<(Entity, u32)> = world
            .query::<(Entity, &Particle)>()
            .iter(world)
            .map(|(e, p)| (e, p.id))
            .collect();
        for (e, id) in tags {
            world.entity_mut(e).insert(Tag(id));
        }
    });
    if register {
        b.particle_component::<Tag>().build()
    } else {
        b.build()
    }
}

/// Unregistered, the extension's component stops the run at the first reorder (step 5), with
/// a message naming it and the way out; registered, it moves with its particle.
#[test]
fn an_unregistered_particle_component_stops_the_reorder_with_its_name() {
    let mut sim = tagged(false);
    let err = (0..10)
        .find_map(|_| sim.step().err())
        .expect("the run went on");
    assert_eq!(err.quantity, "reorder");
    assert_eq!(err.step, 5);
    assert!(
        err.message.contains("Tag") && err.message.contains("particle_component"),
        "{}",
        err.message
    );

    let mut sim = tagged(true);
    for _ in 0..10 {
        sim.step().unwrap();
    }
    assert_eq!(sim.world.resource::<NeighborList>().reorders, 1);
    let rows: Vec<(u32, u32)> = sim
        .world
        .query::<(&Particle, &Tag)>()
        .iter(&sim.world)
        .map(|(p, t)| (p.id, t.0))
        .collect();
    assert!(!rows.iter().map(|r| r.0).is_sorted(), "not reordered");
    assert!(rows.iter().all(|(id, tag)| id == tag));
}

/// `reorder` is planned only when the scene asks for it, just before `neighbors`, with the
/// period in its reason, and bevy's ambiguity detector (set to error) accepts the schedule.
#[test]
fn reorder_is_planned_before_the_neighbour_search_when_asked() {
    use bevy_ecs::schedule::{LogLevel, ScheduleBuildSettings};
    let plan = |every: &str| {
        ecap_ecs::schedule::plan(&common::load(
            "fe_can.ron",
            &[("numerics.reorder_every", every)],
        ))
    };
    assert!(!plan("0").has("reorder"));
    let p = plan("2000");
    let names: Vec<&str> = p.systems.iter().map(|s| s.name).collect();
    let k = names.iter().position(|n| *n == "reorder").unwrap();
    assert_eq!(names[k + 1], "neighbors");
    let reason = p.systems[k].reason.clone().unwrap();
    assert!(reason.contains("numerics.reorder_every = 2000"), "{reason}");
    let mut sim = Simulation::new(common::load(
        "fe_can.ron",
        &[("numerics.reorder_every", "2000")],
    ));
    sim.schedule.set_build_settings(ScheduleBuildSettings {
        ambiguity_detection: LogLevel::Error,
        ..Default::default()
    });
    if let Err(e) = sim.schedule.initialize(&mut sim.world) {
        panic!("{e}");
    }
}
