//! The bonded body interface (`numerics.body_interface: Bonded`): SPH sums run across the
//! bodies, each particle with its own material. A steel block pulled away from a magnesium-
//! like block drags it along as one continuum (the interface never opens), where the penalty
//! contact lets the two separate; and each particle's density stays at its own material's ρ₀
//! (the continuity equation in its velocity-divergence form does not mix the two materials'
//! masses).

use ecap_ecs::Simulation;
use ecap_ecs::scene::load_str;

const DX: f64 = 0.25e-3;

fn scene(interface: &str) -> String {
    format!(
        r#"Scene(
    name: "bonded_{interface}",
    materials: {{
        "steel": Custom(source: "test: steel-like elastic solid", density: 7850.0,
                        youngs_modulus: 2.0e11, poisson_ratio: 0.3),
        "soft": Custom(source: "test: magnesium-like elastic solid", density: 1780.0,
                       youngs_modulus: 4.5e10, poisson_ratio: 0.35),
    }},
    bodies: [
        BodySpec(name: "left", material: "steel",
                 shape: Rectangle(min: (-0.005, 0.0), max: (0.0, 0.005)),
                 velocity: Uniform(vx: -2.0, vy: 0.0)),
        BodySpec(name: "right", material: "soft",
                 shape: Rectangle(min: (0.0, 0.0), max: (0.005, 0.005))),
    ],
    numerics: Numerics(dx: {DX}, body_interface: {interface}),
    run: RunSpec(end_time: 1.0),
)"#
    )
}

/// (gap between the bodies' facing edges, the right body's mean vx, largest |ρ/ρ₀ − 1|).
fn pull(interface: &str, time: f64) -> (f64, f64, f64) {
    let ls = load_str(&scene(interface), "bonded", &[]).unwrap();
    let mut sim = Simulation::new(ls);
    assert_eq!(
        sim.plan.has("body_contact"),
        interface == "Contact",
        "{}",
        sim.plan.describe()
    );
    let rho0 = [7850.0, 1780.0];
    let mut worst = 0.0f64;
    while sim.clock().t < time {
        sim.step().unwrap();
        let st = sim.state();
        for i in 0..st.id.len() {
            worst = worst.max((st.rho[i] / rho0[st.body[i] as usize] - 1.0).abs());
        }
    }
    let st = sim.state();
    let left_max = (0..st.id.len())
        .filter(|&i| st.body[i] == 0)
        .map(|i| st.x[i].x)
        .fold(f64::NEG_INFINITY, f64::max);
    let right: Vec<usize> = (0..st.id.len()).filter(|&i| st.body[i] == 1).collect();
    let right_min = right
        .iter()
        .map(|&i| st.x[i].x)
        .fold(f64::INFINITY, f64::min);
    let vx = right.iter().map(|&i| st.v[i].x).sum::<f64>() / right.len() as f64;
    (right_min - left_max, vx, worst)
}

#[test]
fn bonded_bodies_move_as_one_and_keep_their_own_densities() {
    // 20 µs: a longitudinal wave crosses the 5 mm steel block ~3.5 times.
    let t = 20e-6;
    let (gap_c, vx_c, rho_c) = pull("Contact", t);
    let (gap_b, vx_b, rho_b) = pull("Bonded", t);
    println!("contact: gap {gap_c:.3e} m, right vx {vx_c:.3} m/s, max |ρ/ρ₀−1| {rho_c:.2e}");
    println!("bonded:  gap {gap_b:.3e} m, right vx {vx_b:.3} m/s, max |ρ/ρ₀−1| {rho_b:.2e}");
    // Contact: the steel block leaves at 2 m/s (40 µm in 20 µs, less its rebound of the
    // contact spring); the soft block stays near rest.
    assert!(gap_c > DX + 20e-6, "contact gap {gap_c}");
    assert!(vx_c.abs() < 0.2, "contact: right block moved at {vx_c} m/s");
    // Bonded: the interface stays closed (one lattice spacing, stretched elastically by
    // less than 10 %) and the soft block is dragged along to the left.
    assert!(gap_b < 1.1 * DX, "bonded gap {gap_b}");
    assert!(vx_b < -0.5, "bonded: right block at {vx_b} m/s");
    // Both materials keep their own reference densities to within elastic strains (< 1 %).
    assert!(rho_b < 1e-2 && rho_c < 1e-2, "{rho_b} {rho_c}");
}
