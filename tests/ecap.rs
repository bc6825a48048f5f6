//! The ECAP process: die builder, material refusal, schedules, and a reduced-resolution run.

mod common;

use bevy_ecs::schedule::{LogLevel, ScheduleBuildSettings};
use ecap_ecs::Simulation;
use ecap_ecs::components::BoundaryParticle;
use ecap_ecs::export::ColumnData;
use ecap_ecs::run::{RunOptions, run};
use ecap_ecs::scene::load_str;

/// Any crossing angle from 60° to 150° builds from a scene, with gap-free walls (consecutive
/// wall particles ≤ 1.05 dx apart along each wall) and the exit direction at Φ from the entry.
#[test]
fn die_builds_for_every_crossing_angle_without_gaps() {
    let text = std::fs::read_to_string(common::scene_path("verification/segal.ron")).unwrap();
    for phi in [60.0, 75.0, 90.0, 105.0, 120.0, 135.0, 150.0] {
        // The billet in the entry channel only: below y = 0 it would lie in the steel of a
        // die with Φ ≠ 90°, which the scene check refuses.
        let ov = vec![
            ("die.crossing_angle_deg".to_string(), format!("{phi}")),
            (
                "bodies.billet.shape.Rectangle.min".to_string(),
                "[-0.010, 0.0]".to_string(),
            ),
        ];
        let ls = load_str(&text, "segal.ron", &ov).unwrap();
        let d =
            ecap_ecs::die::build_die(ls.scene.die.as_ref().unwrap(), ls.scene.numerics.dx).unwrap();
        let angle = d.entry_dir.angle_to(d.exit_dir).abs().to_degrees();
        assert!(
            (180.0 - angle - phi).abs() < 1e-9,
            "Φ = {phi}: channels at {angle}°"
        );
        for run in &d.runs {
            let ps = &d.particles[run.range.clone()];
            for w in ps.windows(2) {
                let gap = (w[1].position - w[0].position).length();
                assert!(gap <= 1.05 * ls.scene.numerics.dx, "Φ = {phi}: gap {gap}");
            }
        }
        // The world gets the die's particles as boundary entities.
        let mut sim = Simulation::new(ls);
        let mut q = sim.world.query::<&BoundaryParticle>();
        assert!(q.iter(&sim.world).count() >= d.particles.len());
    }
}

/// The paper's magnesium damage set as printed is refused, naming the material, η and ε_f.
#[test]
fn printed_mg_damage_set_is_refused() {
    let text = std::fs::read_to_string(common::scene_path("mg_bare.ron")).unwrap();
    let bad = text.replace(
        "Library(\"pure_mg_cockcroft_latham\")",
        "Library(\"pure_mg_paper\")",
    );
    let e = load_str(&bad, "mg_bare.ron", &[]).unwrap_err().to_string();
    assert!(e.contains("pure_mg_paper"), "{e}");
    assert!(e.contains("η") && e.contains("ε_f"), "{e}");
    assert!(e.starts_with("mg_bare.ron:"), "{e}");
}

/// The schedules of the plate, segal and fe_can scenes, in order; no ambiguity between
/// systems that touch the same data in any shipped scene (bevy's detector set to error).
#[test]
fn schedules_are_as_planned_and_unambiguous() {
    let names = |rel: &str| -> Vec<&'static str> {
        let ls = common::load(rel, &[]);
        ecap_ecs::schedule::plan(&ls)
            .systems
            .iter()
            .map(|s| s.name)
            .collect()
    };
    assert_eq!(
        names("verification/oscillating_plate.ron"),
        [
            "time_step",
            "neighbors",
            "density",
            "strain_rate",
            "constitutive",
            "momentum",
            "integrate",
            "diagnostics"
        ]
    );
    assert_eq!(
        names("verification/segal.ron"),
        [
            "time_step",
            "move_boundaries",
            "neighbors",
            "density",
            "constitutive",
            "momentum",
            "wall_contact",
            "integrate",
            "wall_guard",
            "diagnostics"
        ]
    );
    assert_eq!(
        names("fe_can.ron"),
        [
            "time_step",
            "move_boundaries",
            "neighbors",
            "density",
            "bonded_rates",
            "constitutive",
            "damage_state",
            "damage",
            "momentum",
            "wall_contact",
            "bonded_forces",
            "repulsion",
            "integrate",
            "wall_guard",
            "diagnostics"
        ]
    );
    for (f, _) in ecap_ecs::shipped::SCENES {
        let ls = common::load(f, &[]);
        let mut sim = Simulation::new(ls);
        sim.schedule.set_build_settings(ScheduleBuildSettings {
            ambiguity_detection: LogLevel::Error,
            ..Default::default()
        });
        if let Err(e) = sim.schedule.initialize(&mut sim.world) {
            panic!("{f}: {}", e);
        }
    }
}

/// `ecap-ecs schedule` says why `wall_contact` runs, and with which friction.
#[test]
fn wall_contact_reason_names_the_friction() {
    let reason = |sets: &[(&str, &str)]| {
        let ls = common::load("fe_can.ron", sets);
        let plan = ecap_ecs::schedule::plan(&ls);
        let s = plan
            .systems
            .iter()
            .find(|s| s.name == "wall_contact")
            .unwrap();
        s.reason.clone().unwrap()
    };
    let off = reason(&[]);
    assert!(
        off.contains("\"die\"") && !off.contains("friction"),
        "{off}"
    );
    let on = reason(&[("numerics.wall_friction", "0.1")]);
    assert!(on.contains("Coulomb friction µ = 0.1"), "{on}");
}

/// `--profile` attributes each system's time to it: in every shipped scene the timing marks
/// run in plan order in the first step (a mark that runs late takes the time of the systems
/// before it).
#[test]
fn profile_marks_run_in_plan_order() {
    for (f, _) in ecap_ecs::shipped::SCENES {
        // 1 mm: a particle across the cans' 0.5 mm bottom walls (the scene check refuses
        // coarser).
        let ls = common::load(f, &[("numerics.dx", "0.001")]);
        let mut sim = Simulation::builder(ls).profile(true).build();
        sim.step().unwrap();
        let t = sim.world.resource::<ecap_ecs::schedule::SystemTimes>();
        let want: Vec<usize> = (0..t.names.len()).collect();
        assert_eq!(t.first_step_order, want, "{f}: marks of {:?}", t.names);
    }
}

/// A reduced-resolution Segal run (dx = 1 mm, 500 particles) completes the whole 40 mm stroke
/// in well under a minute in release mode, with no wall crossing, and its steady-zone strain
/// is within 20 % of 2/√3 (coarse: 10 particles across the channel; the paper-resolution
/// figure is in docs/verification.md).
#[test]
fn reduced_resolution_ecap_run_completes() {
    let (e, segal) = segal_probe_strain(&[("numerics.dx", "0.001"), ("probes.radius", "0.0021")]);
    assert!(
        (e - segal).abs() / segal < 0.2,
        "mean probe strain {e} vs {segal}"
    );
}

/// Runs segal's whole stroke with `overrides`, checks that it completed without a failure or
/// a wall crossing, and gives its `mean_probe_eq_strain` and Segal's 2/√3.
fn segal_probe_strain(overrides: &[(&str, &str)]) -> (f64, f64) {
    let ls = common::load("verification/segal.ron", overrides);
    let mut sim = Simulation::new(ls);
    let rep = run(&mut sim, &RunOptions::default()).unwrap();
    let s = &rep.summary;
    assert!(rep.failure.is_none(), "{:?}", rep.failure);
    assert_eq!(s["status"], "completed");
    assert_eq!(s["wall_crossings"], 0);
    (
        s["mean_probe_eq_strain"].as_f64().unwrap(),
        2.0 / 3f64.sqrt(),
    )
}

/// The Segal bar at the paper's resolution (dx = 0.25 mm, 8,000 particles, the whole
/// 40 mm stroke): the mean of the nine probes in the steady zone within 5 % of 2/√3
/// (1.108, −4.1 %; docs/verification.md). Long, so not in the default run:
/// `cargo test --release -- --ignored segal_steady_strain_within_5_percent`.
#[test]
#[ignore = "long: about 10 minutes on 2 threads"]
fn segal_steady_strain_within_5_percent() {
    let (e, segal) = segal_probe_strain(&[]);
    assert!(
        (e - segal).abs() / segal < 0.05,
        "mean probe strain {e} vs {segal}"
    );
}

/// The die walls are impenetrable: a particle moved behind the outer wall of the entry
/// channel (half a spacing into the steel, moving into it) is put back on the surface in the
/// next step, its velocity into the wall removed, and the correction is counted.
#[test]
fn particle_behind_a_die_wall_is_put_back_and_counted() {
    use ecap_ecs::components::{Kinematics, Particle};
    use ecap_ecs::systems::wall_guard::WallGuard;
    let ls = common::load("verification/segal.ron", &[("numerics.dx", "0.001")]);
    let mut sim = Simulation::new(ls);
    sim.step().unwrap();
    let w = sim.scene.scene.die.as_ref().unwrap().channel_width;
    let dx = sim.scene.scene.numerics.dx;
    // The billet particle closest to the outer wall of the entry channel (x = −W), halfway
    // up the billet, moved 0.5 dx behind it.
    let mut q = sim.world.query::<(&Particle, &mut Kinematics)>();
    let (id, _) = q
        .iter(&sim.world)
        .filter(|(_, k)| k.x.y > 0.01)
        .map(|(p, k)| (p.id, k.x.x))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    for (p, mut k) in q.iter_mut(&mut sim.world) {
        if p.id == id {
            k.x.x = -w - 0.5 * dx;
            k.v = glam::DVec2::new(-3.0, -1.0);
        }
    }
    sim.step().unwrap();
    let die = &sim.world.resource::<ecap_ecs::setup::Die>().0;
    let (x, v) = q
        .iter(&sim.world)
        .find(|(p, _)| p.id == id)
        .map(|(_, k)| (k.x, k.v))
        .unwrap();
    assert!(
        die.signed_distance(x) >= 0.0,
        "still behind the wall at {x}"
    );
    assert!(v.x >= 0.0, "still moving into the wall: {v}");
    let g = sim.world.resource::<WallGuard>();
    assert_eq!(g.particles.len(), 1);
    assert!(
        g.max_depth > 0.3 * dx && g.max_depth < 0.7 * dx,
        "{}",
        g.max_depth
    );
}

/// A run gives the same bits on one and on two threads: the particle frames and the time
/// series, including the punch and die reactions (summed per fixed chunk of rows, not per
/// rayon split). fe_can at dx = 1 mm (~500 particles), 400 steps.
#[test]
fn runs_are_bit_identical_on_one_and_two_threads() {
    let out: Vec<_> = [1, 2]
        .iter()
        .map(|&threads| {
            let dir = tempfile::tempdir().unwrap();
            let ls = common::load("fe_can.ron", &[("numerics.dx", "0.001")]);
            let mut sim = Simulation::new(ls);
            let opts = RunOptions {
                out: Some(dir.path().to_path_buf()),
                steps: Some(400),
                ..Default::default()
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let rep = pool.install(|| run(&mut sim, &opts)).unwrap();
            assert!(rep.failure.is_none(), "{:?}", rep.failure);
            let read = |f: &str| ecap_ecs::export::read_table(&dir.path().join(f)).unwrap();
            (read("series.parquet"), read("frames/frame_00001.parquet"))
        })
        .collect();
    assert!(out[0].0.columns[0].data != ColumnData::F64(vec![]));
    assert!(
        out[0].0 == out[1].0,
        "series differ between 1 and 2 threads"
    );
    assert!(
        out[0].1 == out[1].1,
        "final frames differ between 1 and 2 threads"
    );
}

/// `--profile` with an output directory writes `profile.parquet`: one row per series row,
/// with the wall time, the list builds and each planned system's accumulated seconds, which
/// never decrease.
#[test]
fn profiled_run_writes_the_cost_timeline() {
    let dir = tempfile::tempdir().unwrap();
    let ls = common::load("fe_can.ron", &[("numerics.dx", "0.001")]);
    let mut sim = Simulation::builder(ls).profile(true).build();
    let opts = RunOptions {
        out: Some(dir.path().to_path_buf()),
        steps: Some(300),
        ..Default::default()
    };
    run(&mut sim, &opts).unwrap();
    let tl = ecap_ecs::export::read_table(&dir.path().join("profile.parquet")).unwrap();
    let series = ecap_ecs::export::read_table(&dir.path().join("series.parquet")).unwrap();
    let col = |t: &ecap_ecs::export::Table, name: &str| {
        t.f64(name)
            .unwrap_or_else(|| panic!("no Float64 column {name}"))
            .to_vec()
    };
    assert_eq!(col(&tl, "step"), col(&series, "step"));
    for name in [
        "wall",
        "list_builds",
        "density_s",
        "momentum_s",
        "neighbors_s",
    ] {
        let v = col(&tl, name);
        assert!(
            v.windows(2).all(|w| w[1] >= w[0]),
            "{name} decreases: {v:?}"
        );
    }
    assert!(*col(&tl, "momentum_s").last().unwrap() > 0.0);
    assert!(*col(&tl, "list_builds").last().unwrap() >= 1.0);
}
