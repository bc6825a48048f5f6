//! Conservation properties of the core schedule on a free elastic-plastic body.

use ecap_ecs::Simulation;
use ecap_ecs::components::Kinematics;
use ecap_ecs::scene::load_str;
use glam::DVec2;

/// A free steel block with a swirling, stretching initial velocity field and Johnson-Cook
/// plasticity, no walls: every force is a pair force inside the body.
const FREE_BLOCK: &str = r#"
Scene(
    name: "free_block",
    materials: {
        "steel": Custom(
            source: "test",
            density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3,
            plasticity: JohnsonCook(a: 300e6, b: 500e6, n: 0.3, c: 0.0, m: 1.0, t_room: 293.0, t_melt: 1800.0),
        ),
    },
    bodies: [ BodySpec(name: "block", material: "steel",
        shape: Rectangle(min: (0.0, 0.0), max: (0.005, 0.004))) ],
    numerics: Numerics(dx: 0.00025),
    run: RunSpec(end_time: 1.0),
)
"#;

fn block() -> Simulation {
    let ls = load_str(FREE_BLOCK, "free_block.ron", &[]).unwrap();
    let mut sim = Simulation::new(ls);
    // A non-uniform velocity field: rotation + shear + stretch + noise, up to ~60 m/s.
    let mut q = sim.world.query::<&mut Kinematics>();
    for (k, mut kin) in q.iter_mut(&mut sim.world).enumerate() {
        let p = kin.x - DVec2::new(0.0025, 0.002);
        let noise = ((k as f64) * 12.9898).sin() * 3.0;
        kin.v = DVec2::new(
            -p.y * 1e4 + p.x * 5e3 + noise,
            p.x * 1e4 + p.y * 2e3 - noise,
        );
    }
    sim
}

fn momentum(sim: &mut Simulation) -> (DVec2, f64) {
    let st = sim.state();
    let mut p = DVec2::ZERO;
    let mut scale = 0.0;
    for i in 0..st.id.len() {
        p += st.mass[i] * st.v[i];
        scale += st.mass[i] * st.v[i].length();
    }
    (p, scale)
}

/// Linear momentum of a free body changes only by round-off (relative 1e-12 of Σ m|v| per
/// step), through plastic flow, artificial viscosity and artificial stress.
#[test]
fn linear_momentum_of_free_body_is_conserved() {
    let mut sim = block();
    let (p0, scale) = momentum(&mut sim);
    let steps = 300;
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let (p1, _) = momentum(&mut sim);
    let st = sim.state();
    assert!(
        st.eps_p.iter().cloned().fold(0.0, f64::max) > 0.0,
        "the test must reach plasticity"
    );
    let rel = (p1 - p0).length() / scale;
    assert!(rel < 1e-12 * steps as f64, "momentum drift {rel:e}");
}

/// Mass is carried by particles: the total is exactly constant; the deviator stays traceless
/// (τ_xx + τ_yy + τ_zz = 0 to 1e-9 of σ_eq) through elastic-plastic flow.
#[test]
fn mass_conserved_and_deviator_traceless() {
    let mut sim = block();
    let m0: f64 = sim.state().mass.iter().sum();
    for _ in 0..200 {
        sim.step().unwrap();
    }
    let st = sim.state();
    let m1: f64 = st.mass.iter().sum();
    assert_eq!(m0, m1);
    let mut worst: f64 = 0.0;
    for (t, s) in st.tau.iter().zip(&st.seq) {
        if *s > 1e3 {
            worst = worst.max((t[0] + t[1] + t[2]).abs() / s);
        }
    }
    assert!(worst < 1e-9, "trace/σ_eq = {worst:e}");
}

/// A uniform-stretch velocity field gives the imposed strain rate with the right sign
/// (docs/physics.md §2.3 sign decision), and density falls under expansion: in the interior within
/// 1 % with the plain SPH sum (the lattice quadrature gives 1.0067), everywhere including the
/// free surfaces to 1e-9 with the gradient correction.
#[test]
fn uniform_stretch_gives_imposed_rate_with_right_sign() {
    stretch(false);
    stretch(true);
}

fn stretch(correct: bool) {
    let ov = vec![(
        "numerics.gradient_correction".to_string(),
        correct.to_string(),
    )];
    let ls = load_str(FREE_BLOCK, "free_block.ron", &ov).unwrap();
    let mut sim = Simulation::new(ls);
    let rate = 100.0;
    let mut q = sim.world.query::<&mut Kinematics>();
    for mut kin in q.iter_mut(&mut sim.world) {
        kin.v = DVec2::new(rate * kin.x.x, 0.0);
    }
    // One step: its strain rate is evaluated with the imposed (exactly linear) field.
    sim.step().unwrap();
    let mut q = sim.world.query::<(
        &Kinematics,
        &ecap_ecs::components::StrainRate,
        &ecap_ecs::components::Density,
    )>();
    let mut checked = 0;
    for (k, sr, d) in q.iter(&sim.world) {
        let interior = k.x.x > 0.0012 && k.x.x < 0.0038 && k.x.y > 0.0012 && k.x.y < 0.0028;
        let tol = if correct { 1e-9 } else { 1e-2 };
        if interior || correct {
            assert!(
                (sr.d[0] - rate).abs() < tol * rate,
                "ε̇_xx = {} at {}",
                sr.d[0],
                k.x
            );
            assert!(sr.d[1].abs() < tol * rate && sr.d[2].abs() < tol * rate);
            assert!(d.drho < 0.0);
            checked += 1;
        }
    }
    assert!(checked > 20);
}

/// A valid particle thrown out of the domain stops the run at that step, and the diagnostic
/// names the step, the particle, its body and the quantity.
#[test]
fn blow_up_names_step_particle_body_and_quantity() {
    use ecap_ecs::components::Particle;
    let mut sim = block();
    for _ in 0..5 {
        sim.step().expect("the free block steps cleanly");
    }
    let mut q = sim.world.query::<(&Particle, &mut Kinematics)>();
    for (p, mut k) in q.iter_mut(&mut sim.world) {
        if p.id == 7 {
            k.x = DVec2::new(10.0, 10.0);
            k.v = DVec2::ZERO;
        }
    }
    let step = sim.clock().step;
    let e = sim
        .step()
        .expect_err("a particle 10 m away must stop the run");
    assert_eq!(e.particle, Some(7), "{e:?}");
    assert_eq!(e.body, "block");
    assert_eq!(e.quantity, "x");
    assert_eq!(e.step, step + 1, "{e:?}");
    assert!(e.message.contains("left the domain"), "{}", e.message);
}

/// A particle faster than its material's longitudinal wave speed stops the run (debris
/// included, which may leave the domain): the diagnostic names the particle and quantity `v`.
#[test]
fn supersonic_particle_stops_the_run() {
    use ecap_ecs::components::{Damage, Material, Particle};
    let mut sim = block();
    sim.step().expect("the free block steps cleanly");
    let mut q = sim
        .world
        .query::<(&Particle, &Material, &mut Damage, &mut Kinematics)>();
    for (p, m, mut d, mut k) in q.iter_mut(&mut sim.world) {
        if p.id == 12 {
            d.valid = false;
            k.v = DVec2::new(1.5 * m.cl, 0.0);
        }
    }
    let e = sim
        .step()
        .expect_err("a particle at 1.5 c_L must stop the run");
    assert_eq!(e.particle, Some(12), "{e:?}");
    assert_eq!(e.quantity, "v", "{e:?}");
    assert!(
        e.message.contains("longitudinal wave speed"),
        "{}",
        e.message
    );
}

/// A non-finite density stops the run at the next step with a named particle and quantity.
#[test]
fn non_finite_state_stops_the_run() {
    use ecap_ecs::components::{Density, Particle};
    let mut sim = block();
    sim.step().expect("the free block steps cleanly");
    let mut q = sim.world.query::<(&Particle, &mut Density)>();
    for (p, mut d) in q.iter_mut(&mut sim.world) {
        if p.id == 40 {
            d.rho = f64::NAN;
        }
    }
    let e = sim.step().expect_err("a NaN density must stop the run");
    assert!(e.particle.is_some(), "{e:?}");
    assert!(
        ["x", "v", "rho", "tau"].contains(&e.quantity.as_str()),
        "{e:?}"
    );
    assert!(!e.value.is_finite() || e.quantity == "rho", "{e:?}");
}
