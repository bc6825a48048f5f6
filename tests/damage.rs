//! Damage (12), (13) and the repulsion (19) of invalid particles, through the real systems.

mod common;

use bevy_ecs::prelude::*;
use ecap_ecs::components::*;
use ecap_ecs::kernel::CubicSpline;
use ecap_ecs::materials::{MaterialSpec, TriaxialitySign, lookup};
use ecap_ecs::resources::*;
use ecap_ecs::schedule::plan;
use ecap_ecs::systems::damage::{DamageLog, damage};
use ecap_ecs::systems::repulsion::{R0_OVER_DX, repulsion};
use ecap_ecs::{Simulation, scene};
use glam::DVec2;

fn bundle(id: u32, mat: u16, spec: &MaterialSpec, x: DVec2, v: DVec2) -> ParticleBundle {
    let particle = Particle {
        body: 0,
        mass: spec.density * 1e-6,
        fixed: false,
        id,
    };
    ParticleBundle::new(particle, Material::from_spec(mat, spec), x, v)
}

/// ε_f of eq. (13) written out by hand (not through `DamageLaw::fracture_strain`), with η in
/// the standard convention −P/σ_eq and T* = 0.
fn eps_f_by_hand(spec: &MaterialSpec, eta: f64, rate_ratio: f64) -> f64 {
    let l = spec.damage.as_ref().unwrap();
    let x = match l.triaxiality_sign {
        TriaxialitySign::Standard => eta,
        TriaxialitySign::Paper => -eta,
    };
    let e = (l.d1 + l.d2 * (l.d3 * x).exp()) * (1.0 + l.d4 * rate_ratio.max(1.0).ln());
    l.min_fracture_strain.map_or(e, |f| e.max(f))
}

/// A world for the damage system alone: the materials, a clock, an empty neighbour list, a
/// damage log and the config at dx = 0.25 mm.
fn damage_world(entries: Vec<(String, MaterialSpec)>, damage_coupled: bool) -> World {
    let mut world = World::new();
    world.insert_resource(MaterialTable { entries });
    world.insert_resource(SimClock::default());
    world.insert_resource(NeighborList::default());
    world.init_resource::<DamageLog>();
    insert_config_coupled(&mut world, 2.5e-4, damage_coupled);
    world
}

/// docs/physics.md §9 "single-point damage": at constant η and a constant plastic increment per
/// step, D = D_c(ε_p − ε_d)/(ε_f − ε_d) and the particle becomes invalid when ε_p reaches
/// ε_f(η), to one increment; the event is logged (and the neighbour list is not marked for a
/// rebuild).
#[test]
fn single_point_damage_reaches_critical_exactly_at_fracture_strain() {
    let names = ["pure_mg_calibrated", "armco_iron_jc1985", "al2024_paper"];
    let specs: Vec<MaterialSpec> = names.iter().map(|n| lookup(n).unwrap()).collect();
    let entries = names.iter().zip(&specs);
    let mut world = damage_world(
        entries.map(|(n, s)| (n.to_string(), s.clone())).collect(),
        true,
    );

    // (material, η, σ_eq, rate ratio): tension, shear, compression, and a rate term.
    let seq = 150e6;
    let cases = [
        (0u16, 0.9, 1.0),
        (0, 1.0 / 3.0, 1.0),
        (0, 0.0, 1.0),
        (0, -1.0 / 3.0, 1.0),
        (0, -1.0, 1.0),
        (1, 1.0 / 3.0, 1.0),
        (1, -0.5, 50.0),
        (2, 0.5, 1.0),
        (2, -0.3, 1.0),
    ];
    let mut expected = vec![];
    for (k, &(m, eta, rate)) in cases.iter().enumerate() {
        let spec = &specs[m as usize];
        let mut b = bundle(
            k as u32,
            m,
            spec,
            DVec2::new(k as f64, -(k as f64)),
            DVec2::ZERO,
        );
        b.density.p = -eta * seq;
        b.stress.seq = seq;
        b.stress.eps_rate = rate; // ε̇₀ = 1 s⁻¹ for all three sets
        world.spawn(b);
        let ef = eps_f_by_hand(spec, eta, rate);
        assert!(ef > 0.0, "case {k}: ε_f = {ef}");
        expected.push(ef);
    }

    let mut sched = Schedule::default();
    sched.add_systems(damage);
    let dep = 1e-4;
    let dt = 1e-7;
    let n = cases.len();
    let mut failed_at = vec![None; n];
    let mut q = world.query::<(&Particle, &mut Stress, &Damage)>();
    for step in 0..200_000u64 {
        {
            let mut clock = world.resource_mut::<SimClock>();
            clock.step = step;
            clock.t = step as f64 * dt;
        }
        world.resource_mut::<NeighborList>().dirty = false;
        // What the return mapping would have done: Δε_p added to ε_p, at constant η.
        for (_, mut st, d) in q.iter_mut(&mut world) {
            st.dep = if d.valid { dep } else { 0.0 };
            st.eps_p += st.dep;
        }
        sched.run(&mut world);
        let mut newly = 0;
        for (p, st, d) in q.iter(&world) {
            let k = p.id as usize;
            let l = specs[cases[k].0 as usize].damage.as_ref().unwrap();
            if failed_at[k].is_none() {
                if d.valid {
                    // Linear in ε_p, exact in the increment.
                    let lin = l.critical_damage * (st.eps_p - l.onset_strain)
                        / (expected[k] - l.onset_strain);
                    assert!((d.d - lin).abs() < 1e-9, "case {k}: D {} vs {lin}", d.d);
                } else {
                    assert_eq!(d.d, l.critical_damage);
                    // Its debris contact distance is set: dx at most.
                    assert!(
                        d.debris_r0 > 0.0 && d.debris_r0 <= 2.5e-4,
                        "{}",
                        d.debris_r0
                    );
                    failed_at[k] = Some((step, st.eps_p));
                    newly += 1;
                }
            }
        }
        // A failure does not force a list build (the pair passes leave invalid particles
        // out by themselves).
        assert!(!world.resource::<NeighborList>().dirty, "step {step}");
        let _ = newly;
        if failed_at.iter().all(Option::is_some) {
            break;
        }
    }
    let log = world.resource::<DamageLog>();
    assert_eq!(log.events.len(), n);
    for (k, f) in failed_at.iter().enumerate() {
        let (step, eps_p) = f.unwrap_or_else(|| panic!("case {k} never failed"));
        let ef = expected[k];
        assert!(
            eps_p >= ef - 1e-9 && eps_p < ef + dep + 1e-9,
            "case {k}: invalid at ε_p = {eps_p}, ε_f = {ef}"
        );
        let e = log.events.iter().find(|e| e.particle == k as u32).unwrap();
        assert_eq!(e.step, step);
        assert_eq!(e.time, step as f64 * dt);
        assert_eq!(e.x, DVec2::new(k as f64, -(k as f64)));
        assert_eq!(e.body, 0);
        assert!((e.eta - cases[k].1).abs() < 1e-12);
        assert!((e.eps_f - ef).abs() < 1e-12 * ef);
        println!(
            "case {k} ({}, η = {:+.3}): ε_f = {ef:.6}, invalid at ε_p = {eps_p:.6}",
            names[cases[k].0 as usize], cases[k].1
        );
    }
    // The log is in time order; the first event is the smallest fracture strain.
    let first = log.first_invalid().unwrap();
    let kmin = (0..n)
        .min_by(|&a, &b| expected[a].total_cmp(&expected[b]))
        .unwrap();
    assert_eq!(first.particle, kmin as u32);
    assert_eq!(log.outside_range, 0);
}

/// `numerics.damage_coupling: Uncoupled`: the same law as an indicator. At constant η, D stays
/// linear in ε_p past D_c (it reaches 2 D_c at 2 ε_f), no particle becomes invalid, the lists
/// are never marked dirty, the first particle to reach D_c is kept as `first_critical` at the
/// increment where ε_p passes ε_f, and the plastic strain is binned by the η it was taken at.
#[test]
fn uncoupled_damage_is_an_unclamped_indicator() {
    use ecap_ecs::systems::damage::{TRIAXIALITY_BIN_EDGES, TRIAXIALITY_BINS};
    let spec = lookup("pure_mg_calibrated").unwrap();
    let mut world = damage_world(vec![("mg".to_string(), spec.clone())], false);
    let seq = 150e6;
    // η = −0.577 (the frictionless ECAP shear plane), 0 (pure shear), 1/3 (tension).
    let etas = [-1.0 / 3.0_f64.sqrt(), 0.0, 1.0 / 3.0];
    let ef: Vec<f64> = etas.iter().map(|&e| eps_f_by_hand(&spec, e, 1.0)).collect();
    for (k, &eta) in etas.iter().enumerate() {
        let mut b = bundle(k as u32, 0, &spec, DVec2::new(k as f64, 0.0), DVec2::ZERO);
        b.density.p = -eta * seq;
        b.stress.seq = seq;
        b.stress.eps_rate = 1.0;
        world.spawn(b);
    }
    let mut sched = Schedule::default();
    sched.add_systems(damage);
    let dep = 1e-4;
    let steps = (2.0 * ef[0] / dep).ceil() as u64 + 1;
    let mut q = world.query::<(&Particle, &mut Stress, &Damage)>();
    let kmin = (0..3).min_by(|&a, &b| ef[a].total_cmp(&ef[b])).unwrap();
    let mut crossed = None;
    for step in 0..steps {
        {
            let mut clock = world.resource_mut::<SimClock>();
            clock.step = step;
            clock.t = step as f64 * 1e-7;
        }
        for (_, mut st, _) in q.iter_mut(&mut world) {
            st.dep = dep;
            st.eps_p += dep;
        }
        sched.run(&mut world);
        assert!(!world.resource::<NeighborList>().dirty, "step {step}");
        for (p, st, d) in q.iter(&world) {
            let k = p.id as usize;
            assert!(d.valid, "uncoupled damage invalidated particle {k}");
            let l = spec.damage.as_ref().unwrap();
            let lin = l.critical_damage * (st.eps_p - l.onset_strain) / (ef[k] - l.onset_strain);
            assert!(
                (d.d - lin).abs() < 1e-9 * lin.max(1.0),
                "case {k}: D {} vs {lin}",
                d.d
            );
            if k == kmin && crossed.is_none() && d.d >= l.critical_damage {
                crossed = Some((step, st.eps_p));
            }
        }
    }
    let (ds, eps): (Vec<f64>, Vec<f64>) = q.iter(&world).map(|(_, st, d)| (d.d, st.eps_p)).unzip();
    // Past D_c: the slowest case (η = −0.577) ends at ≥ 2 D_c, the others far beyond.
    assert!(ds.iter().all(|&d| d >= 2.0 - 1e-6), "{ds:?}");
    let log = world.resource::<DamageLog>();
    assert!(log.events.is_empty() && log.first_invalid().is_none());
    let fc = log.first_critical.expect("first_critical");
    let (step, eps_at) = crossed.unwrap();
    assert_eq!((fc.particle, fc.step), (kmin as u32, step));
    assert!(eps_at >= ef[kmin] - 1e-9 && eps_at < ef[kmin] + dep + 1e-9);
    assert!((fc.eta - etas[kmin]).abs() < 1e-12 && (fc.eps_f - ef[kmin]).abs() < 1e-12);
    // Histogram: each case's whole plastic strain in the bin of its η.
    let h = &log.plastic_eta_hist_by_body[0];
    assert_eq!(h.len(), TRIAXIALITY_BINS);
    for &eta in &etas {
        let bin = TRIAXIALITY_BIN_EDGES.iter().filter(|&&e| eta >= e).count();
        assert!(
            (h[bin] - eps[0]).abs() < 1e-9,
            "bin {bin}: {} vs {}",
            h[bin],
            eps[0]
        );
    }
    assert!((h.iter().sum::<f64>() - 3.0 * eps[0]).abs() < 1e-9);
}

/// Uncoupled, where the written law gives ε_f ≤ ε_d (the paper's iron row far outside its
/// range, η = 4) the criterion is met at once: D reads D_c, finite, and stays there.
#[test]
fn uncoupled_damage_with_non_positive_fracture_strain_reads_critical() {
    let spec = lookup("pure_iron_paper").unwrap();
    assert!(eps_f_by_hand(&spec, 4.0, 1.0) < 0.0);
    let mut world = damage_world(vec![("fe".to_string(), spec.clone())], false);
    let mut b = bundle(0, 0, &spec, DVec2::ZERO, DVec2::ZERO);
    b.density.p = -4.0 * 300e6;
    b.stress.seq = 300e6;
    b.stress.eps_rate = 1.0;
    world.spawn(b);
    let mut sched = Schedule::default();
    sched.add_systems(damage);
    let mut q = world.query::<(&mut Stress, &Damage)>();
    for step in 0..3 {
        for (mut st, _) in q.iter_mut(&mut world) {
            st.dep = 1e-4;
            st.eps_p += 1e-4;
        }
        sched.run(&mut world);
        let (_, d) = q.single(&world).unwrap();
        assert!(d.valid, "step {step}");
        assert_eq!(
            d.d,
            spec.damage.as_ref().unwrap().critical_damage,
            "step {step}"
        );
    }
    assert!(world.resource::<DamageLog>().first_critical.is_some());
}

/// One return mapping of a particle carrying D = 0.5 under a deviatoric trial stress far
/// above yield (pure shear τ_xy = 400 MPa), with invalidation and softening as given:
/// (σ_eq after it, the Johnson-Cook yield stress at the step's ε_p read with damage `d`, Δε_p).
fn returned(damage_coupled: bool, damage_softens: bool, d: f64) -> (f64, f64, f64) {
    use ecap_ecs::systems::constitutive::constitutive;
    let spec = lookup("pure_mg_calibrated").unwrap();
    let jc = spec.johnson_cook().unwrap().clone();
    let mut world = World::new();
    world.insert_resource(MaterialTable {
        entries: vec![("mg".to_string(), spec.clone())],
    });
    world.insert_resource(SimClock::default());
    insert_config_with(&mut world, 2.5e-4, damage_coupled, damage_softens);
    let mut b = bundle(0, 0, &spec, DVec2::ZERO, DVec2::ZERO);
    b.stress.tau = [0.0, 0.0, 0.0, 400e6];
    b.stress.eps_p = 0.2;
    b.damage.d = 0.5;
    world.spawn(b);
    let mut sched = Schedule::default();
    sched.add_systems(constitutive);
    sched.run(&mut world);
    let mut q = world.query::<&Stress>();
    let st = q.single(&world).unwrap();
    // The return maps onto the yield stress at the ε_p the step started from.
    let y = jc.yield_stress(0.2, st.eps_rate, d, spec.temperature);
    (st.seq, y, st.dep)
}

/// Uncoupled damage does not soften: the return mapping of a particle carrying D = 0.5 brings
/// σ_eq to the intact Johnson-Cook yield stress; coupled, to the softened one of (9).
#[test]
fn uncoupled_damage_does_not_soften_the_yield_stress() {
    for coupled in [true, false] {
        let (seq, y, dep) = returned(coupled, coupled, if coupled { 0.5 } else { 0.0 });
        assert!(dep > 0.0);
        assert!(
            (seq - y).abs() < 1e-6 * y,
            "coupled {coupled}: σ_eq {seq} vs Y {y}"
        );
    }
}

/// Eroding damage removes a particle at D_c without softening it first: the return mapping
/// of a particle carrying D = 0.5 brings σ_eq to the intact Johnson-Cook yield stress, as an
/// uncoupled law does, while the plan keeps the repulsion of the particles that will fail.
#[test]
fn eroding_damage_does_not_soften_and_plans_the_repulsion() {
    let (seq, y, dep) = returned(true, false, 0.0);
    assert!(dep > 0.0);
    assert!((seq - y).abs() < 1e-6 * y, "σ_eq {seq} vs intact Y {y}");

    let ls = mini_mg("Erosion");
    let p = plan(&ls);
    assert!(p.has("damage") && p.has("repulsion"), "{}", p.describe());
    let s = p.systems.iter().find(|s| s.name == "damage").unwrap();
    assert!(
        s.reason.as_deref().unwrap().contains("eroding"),
        "{:?}",
        s.reason
    );
}

/// An uncoupled damage law plans the damage system (with the reason saying so) but no
/// repulsion, since no particle can become invalid.
#[test]
fn uncoupled_damage_plans_damage_without_repulsion() {
    let ls = mini_mg("Uncoupled");
    let p = plan(&ls);
    assert!(p.has("damage") && !p.has("repulsion"), "{}", p.describe());
    let s = p.systems.iter().find(|s| s.name == "damage").unwrap();
    assert!(
        s.reason.as_deref().unwrap().contains("uncoupled"),
        "{:?}",
        s.reason
    );
    let mut sim = Simulation::new(ls);
    for _ in 0..5 {
        sim.step().unwrap();
    }
}

/// `NO_DAMAGE` with its body made of a magnesium with a damage law, loaded with
/// `numerics.damage_coupling` set to `coupling`.
fn mini_mg(coupling: &str) -> scene::LoadedScene {
    let text = NO_DAMAGE
        .replace(
            r#""steel": Custom"#,
            r#""mg": Library("pure_mg_calibrated"), "steel": Custom"#,
        )
        .replace(r#"material: "steel""#, r#"material: "mg""#);
    let overrides = [("numerics.damage_coupling".to_string(), coupling.to_string())];
    scene::load_str(&text, "mini.ron", &overrides).unwrap()
}

const NO_DAMAGE: &str = r#"
Scene(
    name: "mini",
    materials: { "steel": Custom(source: "test", density: 7800.0, youngs_modulus: 2e11, poisson_ratio: 0.3) },
    bodies: [ BodySpec(name: "b", material: "steel", shape: Rectangle(min: (0.0, 0.0), max: (0.004, 0.004))) ],
    numerics: Numerics(dx: 0.001),
    run: RunSpec(end_time: 1e-6),
)
"#;

#[test]
fn no_damage_law_plans_neither_damage_nor_repulsion() {
    let ls = scene::load_str(NO_DAMAGE, "mini.ron", &[]).unwrap();
    let p = plan(&ls);
    assert!(!p.has("damage") && !p.has("repulsion"), "{}", p.describe());
    // A material with a damage law that no body uses does not switch them on either.
    let unused = NO_DAMAGE.replace(
        r#""steel": Custom"#,
        r#""mg": Library("pure_mg_calibrated"), "steel": Custom"#,
    );
    let ls = scene::load_str(&unused, "mini.ron", &[]).unwrap();
    assert!(!plan(&ls).has("damage"));
}

#[test]
fn damage_law_plans_both_with_reason_and_steps() {
    let text = NO_DAMAGE
        .replace(
            r#""steel": Custom"#,
            r#""mg": Library("pure_mg_calibrated"), "steel": Custom"#,
        )
        .replace(r#"material: "steel""#, r#"material: "mg""#);
    let ls = scene::load_str(&text, "mini.ron", &[]).unwrap();
    let p = plan(&ls);
    for name in ["damage", "repulsion"] {
        let s = p.systems.iter().find(|s| s.name == name).expect(name);
        assert!(
            s.reason.as_deref().unwrap().contains("mg"),
            "{:?}",
            s.reason
        );
    }
    let at = |n: &str| p.systems.iter().position(|s| s.name == n).unwrap();
    assert!(at("constitutive") < at("damage") && at("damage") < at("momentum"));
    assert!(at("momentum") < at("repulsion") && at("repulsion") < at("integrate"));
    // The planned systems find their resources.
    let mut sim = Simulation::new(ls);
    for _ in 0..5 {
        sim.step().unwrap();
    }
    assert!(sim.world.resource::<DamageLog>().events.is_empty());
}

fn repulsion_world(dx: f64) -> World {
    let mut world = World::new();
    insert_config(&mut world, dx);
    world.insert_resource(ecap_ecs::resources::NeighborList::default());
    world.insert_resource(ecap_ecs::resources::BoundarySnapshot::default());
    world
}

/// The repulsion as the schedule runs it: after the neighbour lists that give its pairs.
fn repulsion_schedule() -> Schedule {
    let mut sched = Schedule::default();
    sched.add_systems((ecap_ecs::systems::neighbors::neighbors, repulsion).chain());
    sched
}

fn insert_config(world: &mut World, dx: f64) {
    insert_config_coupled(world, dx, true);
}

fn insert_config_coupled(world: &mut World, dx: f64, damage_coupled: bool) {
    insert_config_with(world, dx, damage_coupled, damage_coupled);
}

/// The config with invalidation (`damage_coupled`) and softening chosen apart: both for
/// `Coupled`, neither for `Uncoupled`, invalidation alone for `Erosion`.
fn insert_config_with(world: &mut World, dx: f64, damage_coupled: bool, damage_softens: bool) {
    let h = 1.5 * dx;
    let kernel = CubicSpline::new(h);
    world.insert_resource(SimConfig {
        dx,
        kernel,
        cfl: 0.25,
        alpha: 1.0,
        beta: 1.0,
        art_eps: 0.0,
        art_n: 4.0,
        w_dx: kernel.w(dx),
        skin: 0.0,
        wall_penalty: 1.0,
        wall_range: 0.5 * dx,
        wall_friction: 0.0,
        body_friction: 0.0,
        time_scale: 1.0,
        gradient_correction: false,
        debris_damping: 0.0,
        density_diffusion: 0.0,
        damage_smoothing: 0.0,
        damage_time_window: 0.0,
        damage_coupled,
        damage_softens,
        debris: damage_coupled,
        dt_collapse_fraction: 1e-3,
        reorder_every: 0,
        simd: true,
        avx2: false,
        avx512: false,
    });
}

fn accelerations(world: &mut World) -> Vec<DVec2> {
    let mut q = world.query::<(&Particle, &Acceleration)>();
    let mut v: Vec<(u32, DVec2)> = q.iter(world).map(|(p, a)| (p.id, a.a)).collect();
    v.sort_by_key(|x| x.0);
    v.into_iter().map(|x| x.1).collect()
}

/// Repulsion: a valid particle closer than r₀ to an invalid one is pushed straight away from
/// it with k c_L² (r₀ − r)/r₀², one beyond r₀ feels nothing, the invalid particle takes the
/// reaction, and two invalid particles push each other with the reduced-mass law.
#[test]
fn repulsion_pushes_valid_particles_within_r0_only() {
    let dx = 2.5e-4;
    let r0 = R0_OVER_DX * dx;
    let mut world = repulsion_world(dx);
    let spec = lookup("pure_mg_calibrated").unwrap();
    let dir = DVec2::new(1.0, 1.0).normalize();
    let xj = DVec2::new(0.01, 0.02);
    let vj = DVec2::new(3.0, 4.0); // |v| = 5 m/s → D̃ = 25 m²/s²
    // 0: invalid; 1: valid at r₀/2; 2: valid at 0.99 r₀; 3: valid at 1.01 r₀;
    // 4: invalid at 0.6 r₀ from 0, farther than r₀ from every valid particle.
    let pts = [
        (xj, vj, false),
        (xj + 0.5 * r0 * dir, DVec2::ZERO, true),
        (xj + 0.99 * r0 * DVec2::Y, DVec2::ZERO, true),
        (xj + 1.01 * r0 * DVec2::X, DVec2::ZERO, true),
        (xj - 0.6 * r0 * dir, DVec2::ZERO, false),
    ];
    for (k, (x, v, valid)) in pts.iter().enumerate() {
        let mut b = bundle(k as u32, 0, &spec, *x, *v);
        b.damage.valid = *valid;
        b.particle.mass *= 1.0 + k as f64; // unequal masses, to check the reaction ratio
        world.spawn(b);
    }
    repulsion_schedule().run(&mut world);
    let a = accelerations(&mut world);

    let cl = spec.longitudinal_sound_speed();
    let lj = |r: f64| 1.0 * cl * cl * (r0 - r) / (r0 * r0);
    let a1 = lj(0.5 * r0) * dir;
    assert!(
        (a[1] - a1).length() < 1e-9 * a1.length(),
        "{} vs {a1}",
        a[1]
    );
    assert!(a[1].dot(dir) > 0.0);
    let a2 = lj(0.99 * r0) * DVec2::Y;
    assert!(a2.y > 0.0 && (a[2] - a2).length() < 1e-9 * a2.length());
    assert_eq!(a[3], DVec2::ZERO);
    // Debris 0 and 4 (masses m and 5m, 0.6 r₀ apart): F = μ k c_L² (r₀ − r)/r₀², μ = 5m/6.
    let a4 = -lj(0.6 * r0) / 6.0 * dir;
    assert!(
        (a[4] - a4).length() < 1e-9 * a4.length(),
        "{} vs {a4}",
        a[4]
    );
    // Reaction: m₀a₀ = −(m₁a₁ + m₂a₂ + m₄a₄); masses are (1, 2, 3, 4, 5)·m.
    let r = -(2.0 * a1 + 3.0 * a2 + 5.0 * a4);
    assert!((a[0] - r).length() < 1e-9 * r.length(), "{} vs {r}", a[0]);
}

/// Coincident debris (three invalid particles at one point, e.g. pressed onto one spot of a
/// wall) is pushed apart with no net force: the accelerations weighted by mass sum to zero,
/// the outer two move in opposite directions. With one direction for every pair of such a
/// clump, the clump would accelerate as one, by ≈ 2.5 km/s per step at the paper's resolution
/// (see docs/decisions/0014-debris-repulsion.md).
#[test]
fn coincident_debris_is_pushed_apart_without_net_force() {
    let dx = 2.5e-4;
    let mut world = repulsion_world(dx);
    let spec = lookup("pure_mg_calibrated").unwrap();
    let x0 = DVec2::new(0.01, 0.02);
    for k in 0..3u32 {
        let mut b = bundle(k, 0, &spec, x0, DVec2::ZERO);
        b.damage.valid = false;
        b.particle.mass *= 1.0 + f64::from(k);
        world.spawn(b);
    }
    repulsion_schedule().run(&mut world);
    let a = accelerations(&mut world);
    let mut q = world.query::<&Particle>();
    let mut m: Vec<(u32, f64)> = q.iter(&world).map(|p| (p.id, p.mass)).collect();
    m.sort_by_key(|x| x.0);
    let net: DVec2 = (0..3).map(|k| m[k].1 * a[k]).sum();
    let scale = (0..3).map(|k| m[k].1 * a[k].length()).fold(0.0, f64::max);
    assert!(scale > 0.0, "coincident debris felt nothing");
    assert!(
        net.length() < 1e-12 * scale,
        "net force {net} against {scale} (accelerations {a:?})"
    );
    let (first, last) = (a[0], a[2]);
    assert!(
        first.dot(last) < 0.0,
        "{first} and {last} point the same way"
    );
}

/// Debris that failed closer than dx to a neighbour keeps that distance as its contact
/// distance: a valid particle beyond it feels nothing, one inside it feels the law with the
/// shorter r₀ and the usual stiffness (the spring is born unloaded).
#[test]
fn fresh_debris_contact_distance_is_its_nearest_spacing() {
    let dx = 2.5e-4;
    let r0 = R0_OVER_DX * dx;
    let mut world = repulsion_world(dx);
    let spec = lookup("pure_mg_calibrated").unwrap();
    let xj = DVec2::new(0.01, 0.02);
    let short = 0.7 * r0;
    let pts = [
        (xj, false),
        (xj + 0.8 * r0 * DVec2::X, true),
        (xj + 0.5 * r0 * DVec2::Y, true),
    ];
    for (k, (x, valid)) in pts.iter().enumerate() {
        let mut b = bundle(k as u32, 0, &spec, *x, DVec2::ZERO);
        b.damage.valid = *valid;
        if !valid {
            b.damage.debris_r0 = short;
        }
        world.spawn(b);
    }
    repulsion_schedule().run(&mut world);
    let a = accelerations(&mut world);
    let cl = spec.longitudinal_sound_speed();
    assert_eq!(a[1], DVec2::ZERO);
    // The stiffness stays k c_L²/dx²; only the contact distance is shorter.
    let a2 = cl * cl * (short - 0.5 * r0) / (dx * dx) * DVec2::Y;
    assert!(
        (a[2] - a2).length() < 1e-9 * a2.length(),
        "{} vs {a2}",
        a[2]
    );
}

/// A fragment of fewer than `MIN_SPH_NEIGHBOURS` same-body neighbours (here a body of two
/// particles) becomes invalid as isolated at the first list build; a full block does not, and
/// the isolated particles do not count as the first (damage) failure.
#[test]
fn isolated_fragments_become_invalid_blocks_do_not() {
    use ecap_ecs::systems::damage::{InvalidationCause, MIN_SPH_NEIGHBOURS};
    assert_eq!(MIN_SPH_NEIGHBOURS, 4);
    let text = r#"
Scene(
    name: "fragments",
    materials: { "mg": Library("pure_mg_calibrated") },
    bodies: [
        BodySpec(name: "block", material: "mg", shape: Rectangle(min: (0.0, 0.0), max: (0.004, 0.004))),
        BodySpec(name: "pair", material: "mg", shape: Rectangle(min: (0.01, 0.0), max: (0.012, 0.001))),
    ],
    numerics: Numerics(dx: 0.001),
    run: RunSpec(end_time: 1e-6),
)
"#;
    let ls = scene::load_str(text, "fragments.ron", &[]).unwrap();
    let mut sim = Simulation::new(ls);
    sim.step().unwrap();
    let log = sim.world.resource::<DamageLog>();
    assert_eq!(log.isolated, 2, "{:?}", log.events);
    assert!(
        log.events
            .iter()
            .all(|e| e.cause == InvalidationCause::Isolated)
    );
    assert!(log.first_invalid().is_none());
    let mut q = sim.world.query::<(&Particle, &Damage)>();
    for (p, d) in q.iter(&sim.world) {
        assert_eq!(d.valid, p.body == 0, "particle {} of body {}", p.id, p.body);
    }
}

/// Coefficient of restitution of a head-on contact under `numerics.debris_damping` ζ: two
/// particles (`valid` says whether the second is valid material or debris) approach at
/// 2 m/s and are integrated through the contact with the accelerations of neighbours +
/// repulsion (leap-frog, dt = ω⁻¹/50). Returns (separation speed) / (approach speed).
fn restitution(zeta: f64, second_valid: bool) -> f64 {
    let dx = 2.5e-4;
    let mut world = repulsion_world(dx);
    world.resource_mut::<SimConfig>().debris_damping = zeta;
    let spec = lookup("pure_mg_calibrated").unwrap();
    let x0 = DVec2::new(0.01, 0.02);
    let v_in = 2.0;
    for (k, (x, v, valid)) in [
        (x0, DVec2::X * 0.5 * v_in, false),
        (
            x0 + 1.01 * dx * DVec2::X,
            -DVec2::X * 0.5 * v_in,
            second_valid,
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let mut b = bundle(k as u32, 0, &spec, x, v);
        b.damage.valid = valid;
        world.spawn(b);
    }
    let omega = spec.longitudinal_sound_speed() / dx; // √k c_L/dx with k = 1
    let dt = 0.02 / omega;
    let mut sched = repulsion_schedule();
    let mut touched = false;
    for _ in 0..20_000 {
        {
            let mut q = world.query::<&mut Acceleration>();
            for mut a in q.iter_mut(&mut world) {
                a.a = DVec2::ZERO;
            }
        }
        sched.run(&mut world);
        let mut q = world.query::<(&mut Kinematics, &Acceleration)>();
        for (mut k, a) in q.iter_mut(&mut world) {
            k.v += dt * a.a;
            let v = k.v;
            k.x += dt * v;
        }
        let mut q = world.query::<(&Particle, &Kinematics)>();
        let mut s: Vec<(u32, DVec2, DVec2)> =
            q.iter(&world).map(|(p, k)| (p.id, k.x, k.v)).collect();
        s.sort_by_key(|e| e.0);
        let gap = (s[1].1 - s[0].1).x;
        touched |= gap < R0_OVER_DX * dx;
        if touched && gap > R0_OVER_DX * dx {
            return (s[1].2 - s[0].2).x / v_in;
        }
        if touched && (s[1].2 - s[0].2).x.abs() < 1e-6 * v_in {
            return 0.0; // came to rest in contact
        }
    }
    panic!("the contact did not end");
}

/// Debris contacts with ζ = 0 (the paper's elastic repulsion) give back the approach speed
/// (e = 1 within 2 %). With the default ζ = 1 the debris–debris contact is a critically
/// damped spring whose force never pulls: it lets go when k x + c ẋ = 0, at ωt = 2, with
/// e = e⁻² = 0.135 (closed form; tolerance 0.01 for the time step). Debris on valid material
/// is damped more (the dashpot is sized for the valid particle alone, so the pair's relative
/// motion has ζ√(1 + mᵢ/mⱼ) = √2 here): e below that.
#[test]
fn debris_contact_damping_removes_the_rebound() {
    for valid in [false, true] {
        let e0 = restitution(0.0, valid);
        assert!((e0 - 1.0).abs() < 0.02, "ζ = 0, valid {valid}: e = {e0}");
    }
    let e_dd = restitution(1.0, false);
    let closed = (-2.0f64).exp();
    assert!(
        (e_dd - closed).abs() < 0.01,
        "ζ = 1, debris–debris: e = {e_dd}, closed form {closed}"
    );
    let e_dv = restitution(1.0, true);
    assert!(
        (0.0..e_dd).contains(&e_dv),
        "ζ = 1, debris–valid: e = {e_dv}"
    );
    let spec: ecap_ecs::scene::Numerics = ron::from_str("Numerics(dx: 0.001)").expect("defaults");
    assert_eq!(spec.debris_damping, 1.0);
}

/// A particle that fails between two list builds leaves the SPH sums at once, as a list built
/// without it would: segal (dx = 1 mm) is run in two copies to a forced build at step 3,000,
/// one particle in the middle of the billet is made invalid after step 3,001 in both, and
/// one copy rebuilds its lists at the next step while the other keeps the lists of step 301. The
/// rebuilt list holds the same pairs in the same order less the invalid particle's (nothing
/// crossed a cell in one step), so the two copies must agree to the bit over the next steps:
/// positions, velocities, densities and stresses with `==`. The copy that kept its lists must
/// not have rebuilt them (else the test proves nothing).
#[test]
fn an_invalid_particle_leaves_the_pair_sums_without_a_rebuild() {
    let load = || {
        common::load(
            "verification/segal.ron",
            &[("numerics.dx", "0.001"), ("numerics.reorder_every", "0")],
        )
    };
    let mut a = Simulation::new(load());
    let mut b = Simulation::new(load());
    for step in 0..3001 {
        if step == 3000 {
            a.world.resource_mut::<NeighborList>().dirty = true;
            b.world.resource_mut::<NeighborList>().dirty = true;
        }
        a.step().unwrap();
        b.step().unwrap();
    }
    // The particle nearest the billet's centre.
    let s = a.state_in_table_order();
    let c = s.x.iter().copied().sum::<DVec2>() / s.x.len() as f64;
    let row = (0..s.x.len())
        .min_by(|&i, &j| (s.x[i] - c).length().total_cmp(&(s.x[j] - c).length()))
        .unwrap();
    for sim in [&mut a, &mut b] {
        let mut q = sim.world.query::<&mut Damage>();
        let mut rows: Vec<Mut<Damage>> = q.iter_mut(&mut sim.world).collect();
        rows[row].valid = false;
    }
    b.world.resource_mut::<NeighborList>().dirty = true;
    let built = a.world.resource::<NeighborList>().rebuilds;
    for _ in 0..5 {
        a.step().unwrap();
        b.step().unwrap();
    }
    assert_eq!(
        a.world.resource::<NeighborList>().rebuilds,
        built,
        "the copy that keeps its lists rebuilt them"
    );
    assert!(b.world.resource::<NeighborList>().rebuilds > built);
    let (sa, sb) = (a.state_in_table_order(), b.state_in_table_order());
    assert!(sa.v.iter().any(|v| v.length() > 1.0), "nothing moved");
    assert_eq!(sa.x, sb.x, "positions differ");
    assert_eq!(sa.v, sb.v, "velocities differ");
    assert_eq!(sa.rho, sb.rho, "densities differ");
    assert_eq!(sa.tau, sb.tau, "stresses differ");
}

/// A particle that fails between two list builds is pushed by, and pushes, its neighbours at
/// once: the lists keep every particle within the repulsion's range plus the skin, and the
/// failure marks the rows to visit (`NeighborList::mark_failed`, as the damage system does).
/// The accelerations equal those of lists built with the particles already invalid.
#[test]
fn a_failure_between_builds_is_repelled_at_once() {
    let dx = 2.5e-4;
    let r0 = R0_OVER_DX * dx;
    let spec = lookup("pure_mg_calibrated").unwrap();
    let dir = DVec2::new(1.0, 1.0).normalize();
    let xj = DVec2::new(0.01, 0.02);
    let pts = [
        (xj, false),
        (xj + 0.5 * r0 * dir, true),
        (xj + 0.99 * r0 * DVec2::Y, true),
        (xj + 1.01 * r0 * DVec2::X, true),
        (xj - 0.6 * r0 * dir, false),
    ];
    let world_with = |valid_at_start: bool| {
        let mut world = repulsion_world(dx);
        for (k, (x, valid)) in pts.iter().enumerate() {
            let mut b = bundle(k as u32, 0, &spec, *x, DVec2::ZERO);
            b.damage.valid = *valid || valid_at_start;
            b.particle.mass *= 1.0 + k as f64;
            world.spawn(b);
        }
        world
    };
    let mut reference = world_with(false);
    repulsion_schedule().run(&mut reference);
    let expected = accelerations(&mut reference);
    assert!(expected[1].length() > 0.0);

    let mut world = world_with(true);
    let mut sched = repulsion_schedule();
    sched.run(&mut world);
    assert!(accelerations(&mut world).iter().all(|a| *a == DVec2::ZERO));
    let built = world.resource::<NeighborList>().rebuilds;
    {
        let mut q = world.query::<(&Particle, &mut Damage)>();
        for (p, mut d) in q.iter_mut(&mut world) {
            d.valid = pts[p.id as usize].1;
        }
    }
    let rows: Vec<usize> = {
        let mut q = world.query::<(&Particle, &Damage)>();
        q.iter(&world)
            .enumerate()
            .filter(|(_, (_, d))| !d.valid)
            .map(|(r, _)| r)
            .collect()
    };
    for r in rows {
        world.resource_mut::<NeighborList>().mark_failed(r);
    }
    sched.run(&mut world);
    assert_eq!(world.resource::<NeighborList>().rebuilds, built);
    assert_eq!(accelerations(&mut world), expected);
}

/// The damage log's sums (plastic strain per body, per triaxiality bin, η weighted) have the
/// same bits on 1, 2 and 3 threads: 8,000 particles with increments and triaxialities of
/// every size, three steps of the damage system alone. (A rayon fold over the rows added
/// where the scheduler split them, which differed between thread counts.)
#[test]
fn the_damage_log_has_the_same_bits_on_any_thread_count() {
    let spec = lookup("pure_mg_calibrated").unwrap();
    let logs: Vec<DamageLog> = [1, 2, 3]
        .iter()
        .map(|&threads| {
            let mut world = damage_world(vec![("mg".to_string(), spec.clone())], false);
            for i in 0..8000u32 {
                let s = (i as f64 * 0.731).sin();
                let mut b = bundle(i, 0, &spec, DVec2::new(i as f64, 0.0), DVec2::ZERO);
                b.density.p = -1.2 * s * 150e6;
                b.stress.seq = 150e6;
                b.stress.eps_rate = 1.0 + 1e3 * s * s;
                world.spawn(b);
            }
            let mut sched = Schedule::default();
            sched.add_systems(damage);
            let mut q = world.query::<(&Particle, &mut Stress)>();
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for step in 0..3 {
                for (p, mut st) in q.iter_mut(&mut world) {
                    st.dep = 1e-5 * (1.0 + (p.id as f64 * 1.37 + step as f64).cos()).powi(3);
                    st.eps_p += st.dep;
                }
                pool.install(|| sched.run(&mut world));
            }
            world.resource::<DamageLog>().clone()
        })
        .collect();
    let bits = |l: &DamageLog| {
        let mut b: Vec<u64> = l.plastic_by_body[0].iter().map(|v| v.to_bits()).collect();
        b.extend(l.plastic_eta_hist_by_body[0].iter().map(|v| v.to_bits()));
        let (lo, hi) = l.eta_seen.unwrap();
        b.extend([lo.to_bits(), hi.to_bits(), l.outside_range]);
        b
    };
    assert!(logs[0].plastic_by_body[0][0] > 0.0 && logs[0].outside_range > 0);
    for (k, l) in logs.iter().enumerate().skip(1) {
        assert_eq!(bits(l), bits(&logs[0]), "{} threads against 1", k + 1);
    }
}

/// The frames hold each particle's debris contact distance (`debris_r0`, m): 0 while valid,
/// in (0, dx] once invalid, equal to the run's own value. mg_bare at dx = 1 mm (500
/// particles) to t = 0.8 ms, by which its shear zone has failed.
#[test]
fn frames_hold_the_debris_contact_distance() {
    use ecap_ecs::export::{ColumnData, read_table};
    use ecap_ecs::run::{RunOptions, run};
    let dir = tempfile::tempdir().unwrap();
    let ls = common::load("mg_bare.ron", &[("numerics.dx", "0.001")]);
    let mut sim = Simulation::new(ls);
    let opts = RunOptions {
        out: Some(dir.path().to_path_buf()),
        until: Some(8e-4),
        ..Default::default()
    };
    let rep = run(&mut sim, &opts).unwrap();
    assert!(rep.failure.is_none(), "{:?}", rep.failure);
    let mut frames: Vec<_> = std::fs::read_dir(dir.path().join("frames"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    frames.sort();
    let t = read_table(frames.last().unwrap()).unwrap();
    let col = |n: &str| &t.column(n).unwrap_or_else(|| panic!("no column {n}")).data;
    let (ColumnData::U32(id), ColumnData::Bool(valid), ColumnData::F64(r0)) =
        (col("id"), col("valid"), col("debris_r0"))
    else {
        panic!("column types");
    };
    let mut q = sim.world.query::<(&Particle, &Damage)>();
    let own: std::collections::HashMap<u32, f64> = q
        .iter(&sim.world)
        .map(|(p, d)| (p.id, d.debris_r0))
        .collect();
    let mut invalid = 0;
    for k in 0..id.len() {
        assert_eq!(r0[k].to_bits(), own[&id[k]].to_bits(), "particle {}", id[k]);
        if valid[k] {
            assert_eq!(r0[k], 0.0, "valid particle {}", id[k]);
        } else {
            invalid += 1;
            assert!(
                r0[k] > 0.0 && r0[k] <= 1e-3,
                "particle {}: {}",
                id[k],
                r0[k]
            );
        }
    }
    assert!(invalid > 0, "no particle failed");
}

/// The stress state of a damage criterion against closed forms: uniaxial tension (η = 1/3,
/// σ₁ = σ_eq), pure shear (η = 0, σ₁/σ_eq = 1/√3), the frictionless ECAP shear plane of
/// slip-line theory (P = k, τ_xy = k: η = −1/√3 and σ₁ = 0) and plane-strain compression
/// under a back pressure (σ₁ < 0).
#[test]
fn stress_state_closed_forms() {
    use ecap_ecs::materials::StressState;
    use ecap_ecs::systems::constitutive::von_mises;
    let g = 17e9;
    let s = 100e6;
    let state = |p: f64, tau: [f64; 4]| StressState::of(p, &tau, von_mises(&tau), g);
    let t = state(-s / 3.0, [2.0 * s / 3.0, -s / 3.0, -s / 3.0, 0.0]);
    assert!(
        (t.eta - 1.0 / 3.0).abs() < 1e-12 && (t.s1_ratio - 1.0).abs() < 1e-12,
        "{t:?}"
    );
    let k = s / 3f64.sqrt();
    let sh = state(0.0, [0.0, 0.0, 0.0, k]);
    assert!(sh.eta.abs() < 1e-12 && (sh.s1_ratio - 1.0 / 3f64.sqrt()).abs() < 1e-12);
    let sp = state(k, [0.0, 0.0, 0.0, k]);
    assert!(
        (sp.eta + 1.0 / 3f64.sqrt()).abs() < 1e-12 && sp.s1_ratio.abs() < 1e-12,
        "{sp:?}"
    );
    let bp = state(2.0 * k, [0.0, 0.0, 0.0, k]);
    assert!(bp.s1_ratio < -0.5, "{bp:?}");
    // No deviatoric stress: no state.
    assert_eq!(state(50e6, [0.0; 4]), StressState::default());
}

/// The normalised Cockcroft–Latham and the cut-off criteria on single points, through the
/// damage system: at a constant state D = ⟨σ₁/σ_eq⟩(ε_p − ε_d)/C, so a particle fails when
/// ε_p reaches ε_d + C/(σ₁/σ_eq), to one increment; with σ₁ ≤ 0 it never gains damage. The
/// cut-off law gains none below η_c and follows (12)–(13) above it; Cockcroft–Latham with the
/// cut-off (`pure_mg_cockcroft_latham_cutoff`) follows the plain integral above η_c = −1/3 and
/// gains none below it, also where σ₁ > 0 there.
#[test]
fn cockcroft_latham_and_cutoff_single_points() {
    use ecap_ecs::materials::{DamageCriterion, PURE_MG_TENSILE_FRACTURE_STRAIN};
    let cl = lookup("pure_mg_cockcroft_latham").unwrap();
    let c = PURE_MG_TENSILE_FRACTURE_STRAIN;
    assert_eq!(
        cl.damage.as_ref().unwrap().criterion,
        DamageCriterion::CockcroftLatham { c }
    );
    let mut cut = lookup("pure_mg_calibrated").unwrap();
    cut.damage.as_mut().unwrap().criterion =
        DamageCriterion::TriaxialityCutoff { eta_c: -1.0 / 3.0 };
    let clc = lookup("pure_mg_cockcroft_latham_cutoff").unwrap();
    assert_eq!(
        clc.damage.as_ref().unwrap().criterion,
        DamageCriterion::CockcroftLathamCutoff {
            c,
            eta_c: -1.0 / 3.0
        }
    );
    let mut world = damage_world(
        vec![
            ("cl".to_string(), cl.clone()),
            ("cut".to_string(), cut.clone()),
            ("clc".to_string(), clc.clone()),
        ],
        true,
    );
    let s = 100e6;
    let k = s / 3f64.sqrt();
    // (material, P, τ, expected failure strain or None)
    let onset = cl.damage.as_ref().unwrap().onset_strain;
    let tension = [2.0 * s / 3.0, -s / 3.0, -s / 3.0, 0.0];
    let cases: [(u16, f64, [f64; 4], Option<f64>); 10] = [
        // uniaxial tension: σ₁/σ_eq = 1
        (
            0,
            -s / 3.0,
            [2.0 * s / 3.0, -s / 3.0, -s / 3.0, 0.0],
            Some(onset + c),
        ),
        // pure shear: σ₁/σ_eq = 1/√3
        (0, 0.0, [0.0, 0.0, 0.0, k], Some(onset + c * 3f64.sqrt())),
        // the ECAP shear plane (σ₁ = 0) and compression: never
        (0, k, [0.0, 0.0, 0.0, k], None),
        (0, 2.0 * k, [0.0, 0.0, 0.0, k], None),
        // cut-off law: η = −0.577 < −1/3, never; η = 0: ε_f of (13)
        (1, k, [0.0, 0.0, 0.0, k], None),
        (
            1,
            0.0,
            [0.0, 0.0, 0.0, k],
            Some(eps_f_by_hand(&cut, 0.0, 1.0)),
        ),
        // the tension deviator under a mean compression of s/2: η = −1/2 < −1/3 with
        // σ₁/σ_eq = 1/6 > 0. Plain Cockcroft–Latham fails at 6C, with the cut-off never.
        (0, s / 2.0, tension, Some(onset + 6.0 * c)),
        (2, s / 2.0, tension, None),
        // with the cut-off, above η_c: uniaxial tension and pure shear as the plain integral
        (2, -s / 3.0, tension, Some(onset + c)),
        (2, 0.0, [0.0, 0.0, 0.0, k], Some(onset + c * 3f64.sqrt())),
    ];
    for (i, (m, p, tau, _)) in cases.iter().enumerate() {
        let spec = [&cl, &cut, &clc][*m as usize];
        let mut b = bundle(i as u32, *m, spec, DVec2::new(i as f64, 0.0), DVec2::ZERO);
        b.density.p = *p;
        b.stress.tau = *tau;
        b.stress.seq = ecap_ecs::systems::constitutive::von_mises(tau);
        b.stress.eps_rate = 1.0;
        world.spawn(b);
    }
    let mut sched = Schedule::default();
    sched.add_systems(damage);
    let dep = 1e-4;
    let mut failed_at = vec![None; cases.len()];
    let mut q = world.query::<(&Particle, &mut Stress, &Damage)>();
    for step in 0..20_000u64 {
        world.resource_mut::<SimClock>().step = step;
        for (_, mut st, d) in q.iter_mut(&mut world) {
            st.dep = if d.valid { dep } else { 0.0 };
            st.eps_p += st.dep;
        }
        sched.run(&mut world);
        for (p, st, d) in q.iter(&world) {
            let i = p.id as usize;
            if failed_at[i].is_none() && !d.valid {
                failed_at[i] = Some(st.eps_p);
            }
            if cases[i].3.is_none() {
                assert_eq!(
                    d.d, 0.0,
                    "case {i} gained damage without tension / below η_c"
                );
            }
        }
    }
    for (i, case) in cases.iter().enumerate() {
        match (case.3, failed_at[i]) {
            (Some(ef), Some(at)) => assert!(
                at >= ef - 1e-9 && at < ef + dep + 1e-9,
                "case {i}: failed at ε_p = {at}, expected {ef}"
            ),
            (None, None) => {}
            (e, a) => panic!("case {i}: expected failure at {e:?}, got {a:?}"),
        }
    }
}

/// The kernel-averaged stress state of `damage_state` (numerics.damage_smoothing): a uniform
/// pressure and deviator come back exactly (Shepard normalisation, at the free surface too),
/// a particle-scale checkerboard of pressure (±50 MPa on alternate lattice sites) is reduced
/// at least fivefold inside the body, and a linear field is reproduced away from the surface.
#[test]
fn damage_state_averages_at_the_kernel_scale() {
    // s = 1 takes the pairs and W the density pass kept; s = 0.7 measures the pairs again.
    for s in [1.0, 0.7] {
        damage_state_averages(s);
    }
}

fn damage_state_averages(smoothing: f64) {
    use ecap_ecs::systems::damage_state::{DamageState, damage_state};
    let dx = 0.25e-3;
    let text = format!(
        r#"Scene(
    name: "avg",
    materials: {{ "mg": Library("pure_mg_cockcroft_latham") }},
    bodies: [ BodySpec(name: "b", material: "mg",
                       shape: Rectangle(min: (0.0, 0.0), max: (0.005, 0.005))) ],
    numerics: Numerics(dx: {dx}, damage_smoothing: {smoothing}),
    run: RunSpec(end_time: 1.0),
)"#
    );
    let ls = scene::load_str(&text, "avg", &[]).unwrap();
    let mut sim = Simulation::new(ls);
    assert!(sim.plan.has("damage_state"), "{}", sim.plan.describe());
    sim.step().unwrap();
    let mut sched = Schedule::default();
    sched.add_systems(damage_state);
    let set = |sim: &mut Simulation, f: &dyn Fn(DVec2) -> (f64, [f64; 4])| {
        let mut q = sim
            .world
            .query::<(&Kinematics, &mut Density, &mut Stress)>();
        for (k, mut d, mut s) in q.iter_mut(&mut sim.world) {
            let (p, tau) = f(k.x);
            d.p = p;
            s.tau = tau;
        }
    };
    let read = |sim: &mut Simulation| -> Vec<(DVec2, f64, [f64; 4])> {
        let rows = sim.world.resource::<DamageState>().rows.clone();
        let mut q = sim.world.query::<&Kinematics>();
        q.iter(&sim.world)
            .zip(rows)
            .map(|(k, a)| (k.x, a.p, a.tau))
            .collect()
    };
    let tau0 = [20e6, -10e6, -10e6, 5e6];
    set(&mut sim, &|_| (100e6, tau0));
    sched.run(&mut sim.world);
    for (x, p, tau) in read(&mut sim) {
        assert!((p - 100e6).abs() < 1e-6, "{x}: {p}");
        for c in 0..4 {
            assert!((tau[c] - tau0[c]).abs() < 1e-6);
        }
    }
    // Checkerboard on the lattice sites (i + j even / odd).
    let site = |x: DVec2| ((x.x / dx).floor() as i64 + (x.y / dx).floor() as i64).rem_euclid(2);
    set(&mut sim, &|x| {
        (100e6 + if site(x) == 0 { 50e6 } else { -50e6 }, tau0)
    });
    sched.run(&mut sim.world);
    let inner = |x: DVec2| x.min_element() > 3.0 * dx && x.max_element() < 0.005 - 3.0 * dx;
    let worst = read(&mut sim)
        .into_iter()
        .filter(|r| inner(r.0))
        .map(|r| (r.1 - 100e6).abs())
        .fold(0.0, f64::max);
    println!(
        "checkerboard ±50 MPa -> largest deviation inside {:.2} MPa",
        worst / 1e6
    );
    assert!(worst < 10e6, "{worst}");
    // A linear field is reproduced inside the body.
    set(&mut sim, &|x| (1e10 * x.x, tau0));
    sched.run(&mut sim.world);
    for (x, p, _) in read(&mut sim).into_iter().filter(|r| inner(r.0)) {
        assert!((p - 1e10 * x.x).abs() < 1e-6 * 1e10 * 0.005, "{x}: {p}");
    }
}
