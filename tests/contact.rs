//! Frictionless body–body contact (`systems/body_contact.rs`): two elastic steel blocks meet
//! head on and rebound without interpenetrating, sticking or losing momentum; a block pressed
//! onto another slides along its face without losing tangential velocity. Wall friction
//! (`systems/wall_contact.rs`, `numerics.wall_friction`): a block pressed onto a wall and
//! sliding takes Coulomb's µ times the normal impulse, and a block pulled along the wall
//! with less than µ times the pressing force sticks. Body friction
//! (`systems/body_contact.rs`, `numerics.body_friction`): the same two checks between two
//! blocks.

use bevy_ecs::prelude::*;
use ecap_ecs::components::{Acceleration, Particle};
use ecap_ecs::scene::load_str;
use ecap_ecs::{Simulation, SphSet};
use glam::DVec2;

const DX: f64 = 0.25e-3;

/// Steel-like elastic material (E = 200 GPa, ν = 0.3, ρ = 7850 kg/m³) and the bodies.
fn scene(name: &str, bodies: &str, end_time: f64) -> String {
    scene_with(name, bodies, "", "", end_time)
}

/// [`scene`] with `extra` scene fields (e.g. boundaries) and `numerics` fields after `dx`.
fn scene_with(name: &str, bodies: &str, extra: &str, numerics: &str, end_time: f64) -> String {
    format!(
        r#"Scene(
    name: "{name}",
    materials: {{ "steel": Custom(source: "test: steel-like elastic solid", density: 7850.0,
                                  youngs_modulus: 2.0e11, poisson_ratio: 0.3) }},
    bodies: [ {bodies} ],
    {extra}
    numerics: Numerics(dx: {DX}{numerics}),
    run: RunSpec(end_time: {end_time}),
)"#
    )
}

/// Mass-weighted centre and velocity of a body, and its momentum.
fn body_com(sim: &mut Simulation, body: u16) -> (DVec2, DVec2, DVec2, f64) {
    let st = sim.state();
    let (mut m, mut mx, mut mv) = (0.0, DVec2::ZERO, DVec2::ZERO);
    for i in 0..st.id.len() {
        if st.body[i] == body {
            m += st.mass[i];
            mx += st.mass[i] * st.x[i];
            mv += st.mass[i] * st.v[i];
        }
    }
    (mx / m, mv / m, mv, m)
}

#[test]
fn head_on_blocks_rebound_without_penetration_sticking_or_momentum_loss() {
    // 5 × 5 mm blocks (20 × 20 particles), faces 0.02 mm apart, closing at 2 × 5 m/s.
    let bodies = r#"
        BodySpec(name: "left", material: "steel",
                 shape: Rectangle(min: (-0.00501, 0.0), max: (-0.00001, 0.005)),
                 velocity: Uniform(vx: 5.0, vy: 0.0)),
        BodySpec(name: "right", material: "steel",
                 shape: Rectangle(min: (0.00001, 0.0), max: (0.00501, 0.005)),
                 velocity: Uniform(vx: -5.0, vy: 0.0)),"#;
    let ls = load_str(&scene("head_on", bodies, 1.0), "head_on", &[]).unwrap();
    let mut sim = Simulation::new(ls);
    assert!(sim.plan.has("body_contact"), "{}", sim.plan.describe());
    let cl = sim.scene.materials["steel"].longitudinal_sound_speed();
    let l = 5.0e-3;
    let st0 = sim.state();
    let p0: DVec2 = (0..st0.id.len()).map(|i| st0.mass[i] * st0.v[i]).sum();
    let p_scale: f64 = (0..st0.id.len())
        .map(|i| st0.mass[i] * st0.v[i].length())
        .sum();

    let (mut min_gap, mut t_contact, mut max_dp) = (f64::INFINITY, None::<f64>, 0.0f64);
    let mut t_end = f64::INFINITY;
    let mut steps = 0;
    while sim.clock().t < t_end {
        sim.step().unwrap();
        steps += 1;
        let st = sim.state();
        let (left, right): (Vec<usize>, Vec<usize>) =
            (0..st.id.len()).partition(|&i| st.body[i] == 0);
        let mut gap = f64::INFINITY;
        for &i in &left {
            for &j in &right {
                gap = gap.min((st.x[i] - st.x[j]).length());
            }
        }
        min_gap = min_gap.min(gap);
        // (a) no particle of one block beyond the other block's face.
        let max_left = left.iter().map(|&i| st.x[i].x).fold(f64::MIN, f64::max);
        let min_right = right.iter().map(|&i| st.x[i].x).fold(f64::MAX, f64::min);
        assert!(
            max_left < min_right,
            "step {steps}: left reaches x = {max_left:e} beyond right face {min_right:e}"
        );
        assert!(gap > 0.5 * DX, "step {steps}: gap {gap:e} m < dx/2");
        // (c) momentum.
        let p: DVec2 = (0..st.id.len()).map(|i| st.mass[i] * st.v[i]).sum();
        max_dp = max_dp.max((p - p0).length() / p_scale);
        if t_contact.is_none() && gap < DX {
            let t = sim.clock().t;
            t_contact = Some(t);
            t_end = t + 6.0 * l / cl;
        }
        assert!(steps < 20_000, "no contact");
    }
    let (_, v_left, _, _) = body_com(&mut sim, 0);
    let (_, v_right, _, _) = body_com(&mut sim, 1);
    let restitution = (v_right.x - v_left.x) / 10.0;
    eprintln!(
        "head-on: {steps} steps, contact at {:.3e} s, min gap {:.3} dx, restitution {restitution:.3}, \
         v_left {v_left}, v_right {v_right}, max |ΔP|/Σm|v| {max_dp:.2e}",
        t_contact.unwrap(),
        min_gap / DX
    );
    assert!(min_gap > 0.5 * DX);
    // (b) they separate: no sticking.
    assert!(restitution > 0.5, "restitution {restitution}");
    assert!(max_dp < 1e-9, "momentum drift {max_dp:e}");
}

/// Downward acceleration pressing the upper block onto the lower one, m/s²: a contact pressure
/// ρ g H = 7850 · 4×10⁴ · 2.5×10⁻³ ≈ 0.8 MPa.
const PRESS_G: f64 = 4.0e4;

/// Acceleration of one body: pressing it down (−y) and pulling it along +x, m/s².
#[derive(Resource, Clone, Copy)]
struct Load {
    body: u16,
    down: f64,
    along: f64,
}

fn load_body(load: Res<Load>, mut q: Query<(&Particle, &mut Acceleration)>) {
    for (p, mut a) in q.iter_mut() {
        if p.body == load.body {
            a.a.y -= load.down;
            a.a.x += load.along;
        }
    }
}

/// What a block on another block did: the tangential momentum it lost over its normal
/// impulse (the effective friction coefficient), its slide in dx, its final velocity, the closest its
/// bottom row came to the base's top row in dx, and the steps taken.
struct BodySlide {
    mu_eff: f64,
    slid_dx: f64,
    v: DVec2,
    min_gap_dx: f64,
    steps: u32,
}

/// Lower block 10 × 2.5 mm clamped over its two bottom rows; upper block 2.5 × 2.5 mm resting
/// on it (faces touching: particle rows dx apart), pressed with `PRESS_G`, pulled along with
/// `along`, moving at `v0`, for `t_end`, with body friction `mu`.
fn body_slide(mu: f64, v0: f64, along: f64, t_end: f64) -> BodySlide {
    let bodies = format!(
        r#"
        BodySpec(name: "base", material: "steel",
                 shape: Rectangle(min: (0.0, -0.0025), max: (0.010, 0.0)),
                 fixed: [Rect(min: (-0.001, -0.003), max: (0.011, -0.002))]),
        BodySpec(name: "slider", material: "steel",
                 shape: Rectangle(min: (0.001, 0.0), max: (0.0035, 0.0025)),
                 velocity: Uniform(vx: {v0}, vy: 0.0)),"#
    );
    let text = scene_with("slide", &bodies, "", &format!(", body_friction: {mu}"), 1.0);
    let ls = load_str(&text, "slide", &[]).unwrap();
    let mut sim = Simulation::builder(ls)
        .add_systems(load_body.in_set(SphSet::Repulsion))
        .build();
    sim.world.insert_resource(Load {
        body: 1,
        down: PRESS_G,
        along,
    });
    let (x0, _, p0, m) = body_com(&mut sim, 1);
    let (mut min_gap, mut steps) = (f64::INFINITY, 0);
    while sim.clock().t < t_end {
        sim.step().unwrap();
        steps += 1;
        if steps % 10 == 0 {
            let st = sim.state();
            let base_top = (0..st.id.len())
                .filter(|&i| st.body[i] == 0)
                .map(|i| st.x[i].y)
                .fold(f64::MIN, f64::max);
            let slider_bottom = (0..st.id.len())
                .filter(|&i| st.body[i] == 1)
                .map(|i| st.x[i].y)
                .fold(f64::MAX, f64::min);
            min_gap = min_gap.min(slider_bottom - base_top);
        }
    }
    let t = sim.clock().t;
    let (x1, v1, p1, _) = body_com(&mut sim, 1);
    // Friction takes µ·(normal impulse) of tangential momentum (plus the pull's); the normal
    // impulse is the press's M g t plus the vertical momentum gained.
    let mu_eff = (p0.x + m * along * t - p1.x) / (m * PRESS_G * t + p1.y - p0.y);
    BodySlide {
        mu_eff,
        slid_dx: (x1.x - x0.x) / DX,
        v: v1,
        min_gap_dx: min_gap / DX,
        steps,
    }
}

#[test]
fn pressed_block_slides_without_friction() {
    // Sliding at 10 m/s over 1 mm = 4 dx.
    let v_t = 10.0;
    let s = body_slide(0.0, v_t, 0.0, 4.0 * DX / v_t);
    eprintln!(
        "slide: {} steps, slid {:.2} dx, v_x {:.5} m/s (from {v_t}), effective friction {:.2e}, \
         min face gap {:.3} dx, v_y {:.3e}",
        s.steps, s.slid_dx, s.v.x, s.mu_eff, s.min_gap_dx, s.v.y
    );
    assert!(
        s.min_gap_dx > 0.5,
        "faces closer than dx/2: {} dx",
        s.min_gap_dx
    );
    assert!(
        (s.v.x - v_t).abs() < 0.01 * v_t,
        "tangential velocity {} vs {v_t}",
        s.v.x
    );
    // Along the bare line of centres this run loses 11 % of v_x (μ_eff = 0.27).
    assert!(s.mu_eff.abs() < 0.02, "effective friction {}", s.mu_eff);
    assert!(s.slid_dx > 3.9, "slid {} dx", s.slid_dx);
}

#[test]
fn block_sliding_on_a_block_takes_coulomb_friction() {
    // `numerics.body_friction`: sliding at 10 m/s over 4 dx, every contact slips, so the
    // slider loses µ times its normal impulse (the frictionless contact itself takes < 0.02).
    // The normal impulse is measured: the slider, set down with unloaded contacts, bounces,
    // and over this short window it is ≈ 1.3 M g t.
    let t_end = 4.0 * DX / 10.0;
    for mu in [0.1, 0.3] {
        let s = body_slide(mu, 10.0, 0.0, t_end);
        eprintln!(
            "body friction µ = {mu}: effective {:.4}, slid {:.2} dx, v_x {:.4} m/s, min gap {:.3} dx",
            s.mu_eff, s.slid_dx, s.v.x, s.min_gap_dx
        );
        assert!(
            (s.mu_eff - mu).abs() < 0.05 * mu,
            "µ = {mu}: effective friction {}",
            s.mu_eff
        );
        assert!(
            s.min_gap_dx > 0.5,
            "faces closer than dx/2: {} dx",
            s.min_gap_dx
        );
    }
}

#[test]
fn block_pulled_on_a_block_below_the_friction_limit_sticks() {
    // Pulled along with half µ g, a block at rest on another stays put; with twice µ g it
    // slides at (2 − 1) µ g.
    let (mu, t_end) = (0.3, 1.0e-4);
    let stick = body_slide(mu, 0.0, 0.5 * mu * PRESS_G, t_end);
    let slip = body_slide(mu, 0.0, 2.0 * mu * PRESS_G, t_end);
    eprintln!(
        "on a block, pulled at 0.5 µg: slid {:.2e} dx, v_x {:.2e} m/s; at 2 µg: slid {:.3} dx, \
         v_x {:.4} m/s",
        stick.slid_dx, stick.v.x, slip.slid_dx, slip.v.x
    );
    // Without friction the half-µg pull would move the block ½ a t² = 0.12 dx.
    let free = 0.5 * 0.5 * mu * PRESS_G * t_end * t_end / DX;
    assert!(
        stick.slid_dx.abs() < 0.05 * free,
        "stuck block slid {} dx (free: {free} dx)",
        stick.slid_dx
    );
    let v_expected = mu * PRESS_G * t_end;
    assert!(
        (slip.v.x - v_expected).abs() < 0.1 * v_expected,
        "sliding block: v_x {} against {v_expected}",
        slip.v.x
    );
}

#[test]
fn body_contact_is_planned_only_for_several_bodies() {
    let path = ecap_ecs::scene::scenes_dir().join("verification/oscillating_plate.ron");
    let ls = ecap_ecs::scene::load_file(&path).unwrap();
    let plan = ecap_ecs::schedule::plan(&ls);
    assert!(!plan.has("body_contact"), "{}", plan.describe());
}

/// What a block on a wall did: the ratio of the wall's tangential to normal impulse, the
/// block's slide in dx, its final v_x, and the closest approach of its particles to the wall
/// surface y = 0 in dx.
struct Slide {
    impulse_ratio: f64,
    slid_dx: f64,
    vx: f64,
    min_y_dx: f64,
}

/// A 2.5 × 2.5 mm steel block resting on the floor y = 0 (its bottom row at dx/2, the wall
/// penalty's range), pressed with `PRESS_G`, pulled along with `along` and moving at `v0`,
/// for `t_end`, with wall friction `mu`.
fn wall_slide(mu: f64, v0: f64, along: f64, t_end: f64) -> Slide {
    let block = format!(
        r#"BodySpec(name: "block", material: "steel",
                    shape: Rectangle(min: (0.001, 0.0), max: (0.0035, 0.0025)),
                    velocity: Uniform(vx: {v0}, vy: 0.0)),"#
    );
    let floor = r#"boundaries: [ BoundarySpec(name: "floor",
                   segments: [((-0.002, 0.0), (0.012, 0.0))], layers: 2) ],"#;
    let text = scene_with(
        "wall_slide",
        &block,
        floor,
        &format!(", wall_friction: {mu}"),
        1.0,
    );
    let ls = load_str(&text, "wall_slide", &[]).unwrap();
    let mut sim = Simulation::builder(ls)
        .add_systems(load_body.in_set(SphSet::Repulsion))
        .build();
    sim.world.insert_resource(Load {
        body: 0,
        down: PRESS_G,
        along,
    });
    let (x0, _, _, _) = body_com(&mut sim, 0);
    let (mut impulse, mut min_y) = (DVec2::ZERO, f64::INFINITY);
    while sim.clock().t < t_end {
        let t0 = sim.clock().t;
        sim.step().unwrap();
        let dt = sim.clock().t - t0;
        impulse += sim.world.resource::<ecap_ecs::resources::Boundaries>().0[0].force * dt;
        let st = sim.state();
        min_y = st.x.iter().map(|x| x.y).fold(min_y, f64::min);
    }
    let (x1, v1, _, _) = body_com(&mut sim, 0);
    Slide {
        impulse_ratio: impulse.x / impulse.y,
        slid_dx: (x1.x - x0.x) / DX,
        vx: v1.x,
        min_y_dx: min_y / DX,
    }
}

#[test]
fn block_sliding_on_a_wall_takes_coulomb_friction() {
    // Sliding at 10 m/s over 4 dx: the tangential speed stays far above the stick cap, so
    // every contact slips and the wall's tangential impulse is µ times its normal impulse
    // (the force on the wall points down and along +x, with the slide).
    let t_end = 4.0 * DX / 10.0;
    for mu in [0.0, 0.1, 0.3] {
        let s = wall_slide(mu, 10.0, 0.0, t_end);
        eprintln!(
            "µ = {mu}: impulse ratio {:.4}, slid {:.2} dx, v_x {:.4} m/s, lowest particle {:.3} dx",
            s.impulse_ratio, s.slid_dx, s.vx, s.min_y_dx
        );
        // The ratio is tangential over normal, the normal impulse being negative (down).
        let ratio = -s.impulse_ratio;
        if mu == 0.0 {
            assert!(ratio.abs() < 0.02, "frictionless wall: ratio {ratio}");
        } else {
            assert!(
                (ratio - mu).abs() < 0.05 * mu,
                "µ = {mu}: tangential/normal impulse {ratio}"
            );
        }
        // Lost v_x ≈ µ g t (1.2 m/s at µ = 0.3).
        let lost = 10.0 - s.vx;
        assert!(
            (lost - mu * PRESS_G * t_end).abs() < 0.1 * mu * PRESS_G * t_end + 2e-3,
            "µ = {mu}: v_x lost {lost}"
        );
        assert!(
            s.min_y_dx > 0.3,
            "block sank into the wall: {} dx",
            s.min_y_dx
        );
    }
}

#[test]
fn block_pulled_below_the_friction_limit_sticks() {
    // Pulled along with half µ g, a block at rest stays put (the capped friction leaves an
    // elastic creep of a few mm/s); pulled with twice µ g it slides at (2 − 1) µ g.
    let (mu, t_end) = (0.3, 1.0e-4);
    let stick = wall_slide(mu, 0.0, 0.5 * mu * PRESS_G, t_end);
    let slip = wall_slide(mu, 0.0, 2.0 * mu * PRESS_G, t_end);
    eprintln!(
        "pulled at 0.5 µg: slid {:.2e} dx, v_x {:.2e} m/s; at 2 µg: slid {:.3} dx, v_x {:.4} m/s",
        stick.slid_dx, stick.vx, slip.slid_dx, slip.vx
    );
    // Without friction the half-µg pull would move the block ½ a t² = 0.12 dx.
    let free = 0.5 * 0.5 * mu * PRESS_G * t_end * t_end / DX;
    assert!(
        stick.slid_dx.abs() < 0.05 * free,
        "stuck block slid {} dx (free: {free} dx)",
        stick.slid_dx
    );
    let v_expected = mu * PRESS_G * t_end;
    assert!(
        (slip.vx - v_expected).abs() < 0.1 * v_expected,
        "sliding block: v_x {} against {v_expected}",
        slip.vx
    );
}
