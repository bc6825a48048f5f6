//! Ghost (mirror) walls (`numerics.wall_model = Ghost`, `systems/ghost.rs`): a block
//! pre-compressed in a frictionless box keeps a uniform stress up to its wall rows; a block
//! pressed onto a frictionless wall slides along it without losing speed; a block bouncing on
//! a fixed wall keeps its energy and leaves the wall; the elastic flyer's contact stress; a
//! run is bit-identical on one and two threads; the default (`Penalty`) schedules no ghost
//! system.

use bevy_ecs::prelude::*;
use ecap_ecs::components::{Acceleration, Density, Kinematics, Material, Particle, Stress};
use ecap_ecs::run::{RunOptions, run};
use ecap_ecs::scene::load_str;
use ecap_ecs::{Simulation, SphSet};
use glam::DVec2;

mod common;

const DX: f64 = 0.25e-3;

/// Steel-like elastic material (E = 200 GPa, ν = 0.3, ρ = 7850 kg/m³).
fn scene(name: &str, bodies: &str, boundaries: &str, numerics: &str, end_time: f64) -> String {
    format!(
        r#"Scene(
    name: "{name}",
    materials: {{ "steel": Custom(source: "test: steel-like elastic solid", density: 7850.0,
                                  youngs_modulus: 2.0e11, poisson_ratio: 0.3) }},
    bodies: [ {bodies} ],
    boundaries: [ {boundaries} ],
    numerics: Numerics(dx: {DX}{numerics}),
    run: RunSpec(end_time: {end_time}),
)"#
    )
}

const E: f64 = 2.0e11;
const NU: f64 = 0.3;

/// σ_xx, σ_yy of the state's particles.
fn sigma(st: &ecap_ecs::run::State, i: usize) -> (f64, f64) {
    (st.tau[i][0] - st.p[i], st.tau[i][1] - st.p[i])
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// A 5 × 5 mm block (20 × 20 particles) in a box of four frictionless walls, compressed
/// along y by `strain` (its rows dx(1 − e) apart, ρ = ρ₀/(1 − e), the deviatoric stress of
/// uniaxial strain), run for `t_end`: per row band the mean σ_xx and σ_yy over the middle
/// columns, and the side columns' σ_xx over the middle rows.
struct BoxStress {
    interior: (f64, f64),
    bottom: [(f64, f64); 2],
    top: [(f64, f64); 2],
    sides: [f64; 2],
    vmax: f64,
}

fn precompressed_box(model: &str, extra: &str, strain: f64, t_end: f64) -> BoxStress {
    let (w, h) = (0.005, 0.005);
    let hc = h * (1.0 - strain);
    let bodies = r#"BodySpec(name: "block", material: "steel",
                    shape: Rectangle(min: (0.0, 0.0), max: (0.005, 0.005)))"#;
    let walls = format!(
        r#"BoundarySpec(name: "box", segments: [
             ((-0.002, 0.0), ({a}, 0.0)), (({w}, -0.002), ({w}, {b})),
             (({a}, {hc}), (-0.002, {hc})), ((0.0, {b}), (0.0, -0.002))], layers: 2)"#,
        a = w + 0.002,
        b = hc + 0.002,
    );
    let text = scene(
        "ghost_box",
        bodies,
        &walls,
        &format!(", wall_model: {model}{extra}"),
        1.0,
    );
    let ls = load_str(&text, "ghost_box", &[]).unwrap();
    let mut sim = Simulation::builder(ls).build();
    // Uniaxial strain ε_yy = −e: P from the EOS, τ = 2G·dev(ε).
    let g = E / (2.0 * (1.0 + NU));
    let tau = [
        2.0 * g * strain / 3.0,
        -4.0 * g * strain / 3.0,
        2.0 * g * strain / 3.0,
        0.0,
    ];
    let mut q = sim
        .world
        .query::<(&mut Kinematics, &mut Density, &mut Stress, &Material)>();
    for (mut k, mut d, mut s, m) in q.iter_mut(&mut sim.world) {
        k.x.y *= 1.0 - strain;
        d.rho = m.rho0 / (1.0 - strain);
        d.p = m.c0 * m.c0 * (d.rho - m.rho0);
        s.tau = tau;
    }
    while sim.clock().t < t_end {
        sim.step().unwrap();
    }
    let st = sim.state();
    let band = |lo: f64, hi: f64, xlo: f64, xhi: f64| {
        let (mut sx, mut sy) = (Vec::new(), Vec::new());
        for i in 0..st.x.len() {
            let x = st.x[i];
            if x.y > lo && x.y < hi && x.x > xlo && x.x < xhi {
                let (a, b) = sigma(&st, i);
                sx.push(a);
                sy.push(b);
            }
        }
        assert!(!sx.is_empty());
        (mean(&sx), mean(&sy))
    };
    let mid = (0.3 * w, 0.7 * w);
    let r = DX * (1.0 - strain);
    BoxStress {
        interior: band(0.3 * hc, 0.7 * hc, mid.0, mid.1),
        bottom: [band(0.0, r, mid.0, mid.1), band(r, 2.0 * r, mid.0, mid.1)],
        top: [
            band(hc - r, hc, mid.0, mid.1),
            band(hc - 2.0 * r, hc - r, mid.0, mid.1),
        ],
        sides: [
            band(0.3 * hc, 0.7 * hc, 0.0, DX).0,
            band(0.3 * hc, 0.7 * hc, w - DX, w).0,
        ],
        vmax: st.v.iter().map(|v| v.length()).fold(0.0, f64::max),
    }
}

#[test]
fn precompressed_block_in_a_ghost_box_has_uniform_stress_up_to_its_wall_rows() {
    // e = 10⁻³: σ_yy = −(K + 4G/3) e = −269 MPa, σ_xx = σ_zz = −(K − 2G/3) e = −115 MPa, a
    // uniform equilibrium that a frictionless box holds as it is. Run for 2 µs (two transits
    // of a longitudinal wave across the block).
    let strain = 1e-3;
    let k = E / (3.0 * (1.0 - 2.0 * NU));
    let g = E / (2.0 * (1.0 + NU));
    let syy = -(k + 4.0 * g / 3.0) * strain;
    let sxx = -(k - 2.0 * g / 3.0) * strain;
    for (model, extra) in [
        ("Penalty", ""),
        ("Ghost", ", ghost_wall_range_over_dx: 0.5"),
        ("Ghost", ""),
    ] {
        let b = precompressed_box(model, extra, strain, 2.0e-6);
        eprintln!(
            "{model}{extra}: interior σxx {:.1} σyy {:.1} MPa; bottom rows σyy {:.1} / {:.1}, σxx {:.1} / {:.1}; top rows σyy {:.1} / {:.1}; side columns σxx {:.1} / {:.1}; max speed {:.3} m/s",
            b.interior.0 / 1e6,
            b.interior.1 / 1e6,
            b.bottom[0].1 / 1e6,
            b.bottom[1].1 / 1e6,
            b.bottom[0].0 / 1e6,
            b.bottom[1].0 / 1e6,
            b.top[0].1 / 1e6,
            b.top[1].1 / 1e6,
            b.sides[0] / 1e6,
            b.sides[1] / 1e6,
            b.vmax
        );
        if model == "Penalty" || !extra.is_empty() {
            continue;
        }
        // The interior keeps the imposed state (1 %), and the wall rows are within 2 % of it.
        assert!(
            (b.interior.1 / syy - 1.0).abs() < 0.01,
            "σyy {}",
            b.interior.1
        );
        assert!(
            (b.interior.0 / sxx - 1.0).abs() < 0.01,
            "σxx {}",
            b.interior.0
        );
        for (name, row) in [
            ("bottom 0", b.bottom[0]),
            ("bottom 1", b.bottom[1]),
            ("top 0", b.top[0]),
            ("top 1", b.top[1]),
        ] {
            assert!(
                (row.1 / b.interior.1 - 1.0).abs() < 0.02,
                "{name}: σyy {} against {}",
                row.1,
                b.interior.1
            );
            assert!(
                (row.0 / b.interior.0 - 1.0).abs() < 0.02,
                "{name}: σxx {} against {}",
                row.0,
                b.interior.0
            );
        }
        for s in b.sides {
            assert!(
                (s / b.interior.0 - 1.0).abs() < 0.02,
                "side column σxx {s} against {}",
                b.interior.0
            );
        }
        // At rest: the state was an equilibrium (a wave of 269 MPa carries 5.9 m/s).
        assert!(b.vmax < 0.05, "max speed {}", b.vmax);
    }
}

/// Downward acceleration pressing a block onto the floor, m/s² (≈ 0.8 MPa under 2.5 mm).
const PRESS_G: f64 = 4.0e4;

#[derive(Resource, Clone, Copy)]
struct Load(f64);

fn press(load: Res<Load>, mut q: Query<(&Particle, &mut Acceleration)>) {
    for (_, mut a) in q.iter_mut() {
        a.a.y -= load.0;
    }
}

#[test]
fn block_slides_along_a_frictionless_ghost_wall_without_losing_speed() {
    // A 2.5 × 2.5 mm block on the floor y = 0 (its bottom row at dx/2), pressed with
    // PRESS_G and sliding at 10 m/s over 4 dx.
    let v0 = 10.0;
    let t_end = 4.0 * DX / v0;
    let block = format!(
        r#"BodySpec(name: "block", material: "steel",
                    shape: Rectangle(min: (0.001, 0.0), max: (0.0035, 0.0025)),
                    velocity: Uniform(vx: {v0}, vy: 0.0))"#
    );
    let floor =
        r#"BoundarySpec(name: "floor", segments: [((-0.002, 0.0), (0.012, 0.0))], layers: 2)"#;
    let text = scene("ghost_slide", &block, floor, ", wall_model: Ghost", 1.0);
    let ls = load_str(&text, "ghost_slide", &[]).unwrap();
    let mut sim = Simulation::builder(ls)
        .add_systems(press.in_set(SphSet::Repulsion))
        .build();
    sim.world.insert_resource(Load(PRESS_G));
    let mass: f64 = sim.state().mass.iter().sum();
    let (mut impulse, mut min_y, mut gravity) = (DVec2::ZERO, f64::INFINITY, 0.0);
    while sim.clock().t < t_end {
        let t0 = sim.clock().t;
        sim.step().unwrap();
        let dt = sim.clock().t - t0;
        impulse += sim.world.resource::<ecap_ecs::resources::Boundaries>().0[0].force * dt;
        gravity += mass * PRESS_G * dt;
        let st = sim.state();
        min_y = st.x.iter().map(|x| x.y).fold(min_y, f64::min);
    }
    let st = sim.state();
    let p: DVec2 = (0..st.x.len()).map(|i| st.mass[i] * st.v[i]).sum();
    let vx = p.x / mass;
    eprintln!(
        "v_x {vx:.5} m/s, wall impulse ({:.4e}, {:.4e}) N·s/m, weight impulse {gravity:.4e}, p_y {:.4e}, lowest particle {:.3} dx",
        impulse.x,
        impulse.y,
        p.y,
        min_y / DX
    );
    // Frictionless: the tangential speed within 1 %, the wall's tangential impulse under 1 %
    // of its normal one.
    assert!((vx / v0 - 1.0).abs() < 0.01, "v_x {vx}");
    assert!(
        (impulse.x / impulse.y).abs() < 0.01,
        "impulse ratio {}",
        impulse.x / impulse.y
    );
    // Normal momentum balance: the block's momentum is the wall's push less the weight
    // (to 10⁻⁶ of the weight's impulse); the wall carries most of the weight.
    assert!(
        (p.y - (-impulse.y - gravity)).abs() < 1e-6 * gravity,
        "p_y {} against {}",
        p.y,
        -impulse.y - gravity
    );
    assert!(-impulse.y > 0.5 * gravity, "wall impulse {}", impulse.y);
    assert!(
        min_y > 0.3 * DX,
        "block sank into the wall: {} dx",
        min_y / DX
    );
}

/// The energy audit and the final state of a 5 × 5 mm block dropped at `v` m/s onto the
/// floor, its bottom row at dx/2, run for 4 µs (contact lasts ≈ 2 × 5 mm / c_L = 1.7 µs).
fn bounce(model: &str, numerics: &str) -> (serde_json::Value, f64) {
    let block = r#"BodySpec(name: "block", material: "steel",
                    shape: Rectangle(min: (0.0, 0.0), max: (0.005, 0.005)),
                    velocity: Uniform(vx: 0.0, vy: -5.0))"#;
    let floor =
        r#"BoundarySpec(name: "floor", segments: [((-0.003, 0.0), (0.008, 0.0))], layers: 2)"#;
    let text = scene(
        "ghost_bounce",
        block,
        floor,
        &format!(", wall_model: {model}{numerics}"),
        4.0e-6,
    );
    let ls = load_str(&text, "ghost_bounce", &[]).unwrap();
    let mut sim = Simulation::new(ls);
    let rep = run(&mut sim, &RunOptions::default()).unwrap();
    assert!(rep.failure.is_none(), "{:?}", rep.failure);
    let st = sim.state();
    let m: f64 = st.mass.iter().sum();
    let vy = (0..st.x.len()).map(|i| st.mass[i] * st.v[i].y).sum::<f64>() / m;
    (rep.summary["energy"].clone(), vy)
}

#[test]
fn block_bouncing_on_a_ghost_wall_keeps_its_energy_and_leaves_the_wall() {
    let f = |e: &serde_json::Value, k: &str| e[k].as_f64().unwrap();
    for (model, numerics) in [("Penalty", ""), ("Ghost", ""), ("Ghost", ", cfl: 0.1")] {
        let (e, vy) = bounce(model, numerics);
        eprintln!(
            "{model}{numerics}: imbalance {:.4}, max {:.4}, work {}, rebound v_y {vy:.3} m/s",
            f(&e, "imbalance"),
            f(&e, "max_imbalance"),
            f(&e, "external_work_j_per_m")
        );
        // A fixed frictionless wall does no work.
        assert_eq!(f(&e, "external_work_j_per_m"), 0.0);
        // The block leaves the wall (a unilateral wall does not hold it).
        assert!(vy > 2.0, "{model}: rebound speed {vy}");
        if model == "Ghost" && numerics.contains("cfl") {
            // The images' power balances in the wall's frame (systems/ghost.rs); what the
            // audit sees is the time integration of the impact, first order in dt: −0.62 %
            // at the default C = 0.25, −0.22 % at C = 0.1, −0.11 % at C = 0.05 (measured).
            assert!(f(&e, "imbalance").abs() < 0.005, "{e}");
        }
        assert!(f(&e, "max_imbalance").abs() < 0.03, "{e}");
    }
}

#[test]
fn flyer_on_a_ghost_wall_gives_the_contact_stress() {
    // σ = ρ c_L v₀ = 4.597e8 Pa (scenes/verification/flyer.ron), within 5 %.
    let ls = common::load(
        "verification/flyer.ron",
        &[("numerics.wall_model", "Ghost")],
    );
    let mut sim = Simulation::new(ls);
    let rep = run(&mut sim, &RunOptions::default()).unwrap();
    assert!(rep.failure.is_none());
    let s = rep.summary["measured"]["contact_stress_pa"]
        .as_f64()
        .unwrap();
    eprintln!("flyer, ghost wall: contact stress {s:.4e} Pa");
    assert!((s / 4.597e8 - 1.0).abs() < 0.05, "{s}");
}

#[test]
fn ghost_walls_give_the_same_bits_on_one_and_two_threads() {
    let ls = || {
        common::load(
            "verification/segal.ron",
            &[("numerics.dx", "0.001"), ("numerics.wall_model", "Ghost")],
        )
    };
    let run_on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = Simulation::new(ls());
            for _ in 0..400 {
                sim.step().unwrap();
            }
            let f = sim.world.resource::<ecap_ecs::resources::Boundaries>().0[1].force;
            (sim.state(), f)
        })
    };
    let (a, fa) = run_on(1);
    let (b, fb) = run_on(2);
    assert_eq!(fa, fb);
    assert!(fa.length() > 0.0, "the punch pushes");
    for i in 0..a.x.len() {
        assert_eq!(a.x[i], b.x[i]);
        assert_eq!(a.v[i], b.v[i]);
        assert_eq!(a.p[i], b.p[i]);
        assert_eq!(a.tau[i], b.tau[i]);
    }
}

#[test]
fn the_penalty_default_plans_no_ghost_system_and_ghost_plans_three() {
    let plan =
        |ov: &[(&str, &str)]| ecap_ecs::schedule::plan(&common::load("verification/segal.ron", ov));
    let p = plan(&[]);
    assert!(!p.has("ghost_images") && !p.has("ghost_rates") && !p.has("ghost_forces"));
    let g = plan(&[("numerics.wall_model", "Ghost")]);
    assert!(g.has("ghost_images") && g.has("ghost_rates") && g.has("ghost_forces"));
    assert!(g.has("wall_contact") && g.has("wall_guard"));
}
