//! Step and system benches of the paper scenes. Every world is built and warmed up (20 steps)
//! outside the timed part; only the schedule (or the one system) runs in the timed loop.
//! Throughput is set to the particle count, so Criterion's elements/s is particle-steps/s.
//! The timed loops run as the CLI runs a step, on a pool worker with the other workers kept
//! awake (`steps`, [`ecap_ecs::run::on_awake_pool`]).
//!
//! Groups:
//! - `scene_step/<scene>`: one full step of fe_can, al_can, mg_bare and segal (shipped
//!   scenes, paper resolution).
//! - `system/<name>`: each system of fe_can alone on the warmed-up world (`neighbors` is the
//!   skin check only, `neighbors_rebuild` a forced rebuild). Systems that advance state
//!   (density, constitutive) drift over the iterations; the timing does not depend on it.
//!   `strain_rate` is not scheduled in fe_can (its sum is taken in the density pass); the
//!   `system_plate/strain_rate` bench times it where the gradient correction is on.
//! - `schedule/*`: fe_can with the Verlet skin (default) against a rebuild every step; the
//!   table sorted into cell order (`cell_ordered`, see systems/reorder.rs); the pair sums
//!   in scalar loops (`scalar_pairs`, `numerics.simd = false`) and two at a time in SSE2
//!   lanes (`two_lanes`, `numerics.avx2 = false`) against the default (`skin`: four at a
//!   time where the processor has AVX2); on 1 and 2 threads (a rayon pool per variant,
//!   `install`ed around the timed loop).
//! - `skip/*`: fe_can with and without the damage and repulsion systems (the plan filtered):
//!   the time a system that the plan leaves out saves.
//! - `scaling/<particles>`: fe_can from dx = 0.5 mm (2,000 particles) to 0.05 mm (200,000),
//!   time per step; elements/s is particle-steps/s, which the scaling bar wants flat.
//!   Run it alone with `cargo bench --bench step -- scaling`.

use bevy_ecs::schedule::{IntoScheduleConfigs, Schedule, SingleThreadedExecutor};
use bevy_ecs::system::ScheduleSystem;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use ecap_ecs::Simulation;
use ecap_ecs::resources::NeighborList;
use ecap_ecs::run::on_awake_pool;
use ecap_ecs::scene::load_str;
use ecap_ecs::schedule::{self, SchedulePlan};
use ecap_ecs::systems::*;
use std::hint::black_box;
use std::time::Duration;

fn load(name: &str, overrides: &[(&str, &str)]) -> ecap_ecs::LoadedScene {
    let (file, text) = ecap_ecs::shipped::find(name).expect("shipped scene");
    let ov: Vec<(String, String)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    load_str(text, file, &ov).expect("scene loads")
}

/// Times `sim.step()` as the CLI runs it: on a worker of the rayon pool with the other
/// workers kept awake ([`ecap_ecs::run::on_awake_pool`]). Called from outside the pool, each
/// of the step's parallel loops would wake a sleeping worker first, a fixed cost per step
/// that the CLI does not pay.
fn steps(b: &mut criterion::Bencher, sim: &mut Simulation) {
    on_awake_pool(|| b.iter(|| black_box(sim.step()).unwrap()));
}

fn warm(mut sim: Simulation) -> Simulation {
    for _ in 0..20 {
        sim.step().expect("warm-up step");
    }
    sim
}

fn scene_steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("scene_step");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    for name in ["fe_can", "al_can", "mg_bare", "segal"] {
        let mut sim = warm(Simulation::new(load(name, &[])));
        g.throughput(Throughput::Elements(sim.particle_count() as u64));
        g.bench_function(name, |b| steps(b, &mut sim));
    }
    g.finish();
}

/// Runs `sys` alone on a warmed-up simulation's world.
fn bench_system<M>(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    sim: &mut Simulation,
    name: &str,
    sys: impl IntoScheduleConfigs<ScheduleSystem, M>,
    before: fn(&mut bevy_ecs::world::World),
) {
    let mut s = Schedule::default();
    s.set_executor(SingleThreadedExecutor::new());
    s.add_systems(sys);
    s.run(&mut sim.world);
    g.bench_function(name, |b| {
        on_awake_pool(|| {
            b.iter(|| {
                before(&mut sim.world);
                s.run(&mut sim.world)
            })
        })
    });
}

fn nothing(_: &mut bevy_ecs::world::World) {}

fn dirty(w: &mut bevy_ecs::world::World) {
    w.resource_mut::<NeighborList>().dirty = true;
}

fn systems(c: &mut Criterion) {
    let mut g = c.benchmark_group("system");
    g.sample_size(20).measurement_time(Duration::from_secs(2));
    let mut sim = warm(Simulation::new(load("fe_can", &[])));
    g.throughput(Throughput::Elements(sim.particle_count() as u64));
    let s = &mut sim;
    bench_system(&mut g, s, "time_step", time_step::time_step, nothing);
    bench_system(&mut g, s, "neighbors", neighbors::neighbors, nothing);
    bench_system(&mut g, s, "neighbors_rebuild", neighbors::neighbors, dirty);
    bench_system(&mut g, s, "density", density::density, nothing);
    bench_system(&mut g, s, "strain_rate", strain_rate::strain_rate, nothing);
    bench_system(
        &mut g,
        s,
        "constitutive",
        constitutive::constitutive,
        nothing,
    );
    bench_system(&mut g, s, "damage", damage::damage, nothing);
    bench_system(&mut g, s, "momentum", momentum::momentum, nothing);
    bench_system(
        &mut g,
        s,
        "wall_contact",
        wall_contact::wall_contact,
        nothing,
    );
    bench_system(
        &mut g,
        s,
        "body_contact",
        body_contact::body_contact,
        nothing,
    );
    bench_system(&mut g, s, "repulsion", repulsion::repulsion, nothing);
    bench_system(&mut g, s, "integrate", integrate::integrate, nothing);
    bench_system(&mut g, s, "diagnostics", diagnostics::diagnostics, nothing);
    g.finish();

    let mut g = c.benchmark_group("system_plate");
    g.sample_size(20).measurement_time(Duration::from_secs(2));
    let mut plate = warm(Simulation::new(load("oscillating_plate", &[])));
    g.throughput(Throughput::Elements(plate.particle_count() as u64));
    let s = &mut plate;
    bench_system(&mut g, s, "density", density::density, nothing);
    bench_system(&mut g, s, "strain_rate", strain_rate::strain_rate, nothing);
    bench_system(&mut g, s, "momentum", momentum::momentum, nothing);
    g.finish();
}

fn schedules(c: &mut Criterion) {
    let mut g = c.benchmark_group("schedule");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    let mut sim = warm(Simulation::new(load("fe_can", &[])));
    g.throughput(Throughput::Elements(sim.particle_count() as u64));
    g.bench_function("skin", |b| steps(b, &mut sim));
    g.bench_function("rebuild_every_step", |b| {
        on_awake_pool(|| {
            b.iter(|| {
                dirty(&mut sim.world);
                black_box(sim.step()).unwrap()
            })
        })
    });
    // Storage order (systems/reorder.rs): the step on the table sorted into cell order once,
    // against `skin` (the set-up's lattice order).
    let mut sorted = warm(Simulation::new(load("fe_can", &[])));
    reorder::reorder_now(&mut sorted.world).expect("core components only");
    g.bench_function("cell_ordered", |b| steps(b, &mut sorted));
    // The pair sums without the SSE2 lanes (systems/neighbors.rs), against `skin`.
    let mut scalar = warm(Simulation::new(load(
        "fe_can",
        &[("numerics.simd", "false")],
    )));
    g.bench_function("scalar_pairs", |b| steps(b, &mut scalar));
    // Two pairs at a time (SSE2) where the default takes four (AVX2).
    let mut two = warm(Simulation::new(load(
        "fe_can",
        &[("numerics.avx2", "false")],
    )));
    g.bench_function("two_lanes", |b| steps(b, &mut two));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        g.bench_with_input(BenchmarkId::new("threads", threads), &threads, |b, _| {
            pool.install(|| steps(b, &mut sim))
        });
    }
    g.finish();
}

/// fe_can with the plan's systems except `drop`.
fn without(drop: &'static [&'static str]) -> Simulation {
    let ls = load("fe_can", &[]);
    let mut plan: SchedulePlan = schedule::plan(&ls);
    plan.systems.retain(|s| !drop.contains(&s.name));
    warm(
        Simulation::builder(ls)
            .without_default_systems()
            .configure(move |s, w| schedule::add_planned(s, &plan, w, false))
            .build(),
    )
}

fn skipped(c: &mut Criterion) {
    let mut g = c.benchmark_group("skip");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    for (name, drop) in [
        ("fe_can_full", &[][..]),
        ("fe_can_without_damage", &["damage", "repulsion"][..]),
    ] {
        let mut sim = without(drop);
        g.throughput(Throughput::Elements(sim.particle_count() as u64));
        g.bench_function(name, |b| steps(b, &mut sim));
    }
    g.finish();
}

fn scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("scaling");
    g.sample_size(10).measurement_time(Duration::from_secs(3));
    for dx in ["0.0005", "0.00025", "0.000125", "0.0000707", "0.00005"] {
        let mut sim = warm(Simulation::new(load("fe_can", &[("numerics.dx", dx)])));
        let n = sim.particle_count();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            steps(b, &mut sim)
        });
    }
    g.finish();
}

criterion_group!(benches, scene_steps, systems, schedules, skipped, scaling);
criterion_main!(benches);
