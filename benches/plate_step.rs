//! One schedule step of the oscillating plate (1,250 particles at H/dx = 10, and 5,000 at
//! H/dx = 20); the world is built and warmed up in setup, only `Simulation::step` is timed.
//! Throughput in particle-steps per second = particles / (time per step). The steps run as the
//! CLI runs them, on a pool worker with the other workers kept awake.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ecap_ecs::Simulation;
use ecap_ecs::run::on_awake_pool;
use ecap_ecs::scene::load_str;
use std::hint::black_box;

fn plate(dx: &str) -> Simulation {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/verification/oscillating_plate.ron"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let ls = load_str(&text, path, &[("numerics.dx".into(), dx.into())]).unwrap();
    let mut sim = Simulation::new(ls);
    for _ in 0..20 {
        sim.step().unwrap();
    }
    sim
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("plate_step");
    for (name, dx) in [("h_dx_10", "0.002"), ("h_dx_20", "0.001")] {
        let mut sim = plate(dx);
        g.throughput(Throughput::Elements(sim.particle_count() as u64));
        g.bench_function(name, |b| {
            on_awake_pool(|| b.iter(|| black_box(sim.step()).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
