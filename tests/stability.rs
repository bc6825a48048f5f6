//! Stability under stress: the colliding rubber rings of Gray, Monaghan & Swift (CMAME 190
//! (2001) 6641, §5.3), `scenes/stress/rubber_rings.ron`, at dx = 1 mm; the punch-speed
//! ladder, the Courant number, soft and stiff materials and a long stroke on fe_can at
//! dx = 1 mm (`ecap_ecs::study::stress`, `ecap-ecs validate --stress`). Each must stay stable,
//! stop with a diagnostic naming step, time, body and quantity, or be refused at load.
//!
//! SPH's tensile instability clumps particles where the material is stretched. The rings are
//! stretched after the impact: with the artificial stress (ε = 0.5, n = 4, as GMS) each ring
//! must stay one connected piece and rebound; without it (ε = 0) the check must see the rings
//! torn, which is what GMS show and what a user of the check relies on.

use ecap_ecs::Simulation;
use ecap_ecs::components::{Kinematics, Particle};
use ecap_ecs::run::{RunOptions, run as run_to_end};
use ecap_ecs::scene::load_str;
use ecap_ecs::study::stress::{self, pieces};
use glam::DVec2;
use std::collections::HashMap;

const RINGS: &str = include_str!("../scenes/stress/rubber_rings.ron");
/// Each ring's initial speed toward the other, m/s (0.059 c₀).
const V0: f64 = 237.9;

/// The state the check reads: per body, its particles' positions and mean x-velocity.
fn bodies(sim: &mut Simulation) -> Vec<(Vec<DVec2>, f64)> {
    let mut q = sim.world.query::<(&Particle, &Kinematics)>();
    let mut out: Vec<(Vec<DVec2>, f64)> = vec![(Vec::new(), 0.0); 2];
    for (p, k) in q.iter(&sim.world) {
        let b = &mut out[p.body as usize];
        b.0.push(k.x);
        b.1 += k.v.x;
    }
    for b in &mut out {
        b.1 /= b.0.len() as f64;
    }
    out
}

/// The smallest distance between two particles of one body.
fn min_spacing(x: &[DVec2], dx: f64) -> f64 {
    let cell = |p: DVec2| ((p.x / dx).floor() as i64, (p.y / dx).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, &p) in x.iter().enumerate() {
        grid.entry(cell(p)).or_default().push(i);
    }
    let mut m = f64::INFINITY;
    for (i, &p) in x.iter().enumerate() {
        let (cx, cy) = cell(p);
        for ox in -1..=1 {
            for oy in -1..=1 {
                for &j in grid.get(&(cx + ox, cy + oy)).into_iter().flatten() {
                    if j != i {
                        m = m.min((x[j] - p).length());
                    }
                }
            }
        }
    }
    m
}

struct Outcome {
    /// The most pieces either ring was in at any checked step.
    most_pieces: usize,
    /// The smallest same-body spacing seen, in dx.
    min_spacing: f64,
    /// Each ring's mean x-velocity at the end, over V0, signed toward the other ring.
    final_approach: [f64; 2],
}

/// Runs the rings for 400 µs (the impact, the rebound and the rings flying apart) with the
/// artificial stress ε, checking every 250 steps.
fn run(eps: f64) -> Outcome {
    let dx = 0.001;
    let ls = load_str(
        RINGS,
        "rubber_rings.ron",
        &[("numerics.art_stress_eps".to_string(), eps.to_string())],
    )
    .unwrap();
    let end = ls.scene.run.end_time;
    let mut sim = Simulation::new(ls);
    let (mut most_pieces, mut min_sp) = (1, f64::INFINITY);
    let mut step = 0u64;
    while sim.clock().t < end {
        sim.step().expect("the rings run without a blow-up");
        step += 1;
        if step.is_multiple_of(250) || sim.clock().t >= end {
            for (x, _) in bodies(&mut sim) {
                most_pieces = most_pieces.max(pieces(&x, 1.5 * dx));
                min_sp = min_sp.min(min_spacing(&x, dx) / dx);
            }
        }
    }
    let b = bodies(&mut sim);
    Outcome {
        most_pieces,
        min_spacing: min_sp,
        final_approach: [b[0].1 / V0, -b[1].1 / V0],
    }
}

/// With the artificial stress each ring stays one piece and rebounds (its mean velocity
/// reverses, keeping at least half the impact speed) and no two particles of a ring come
/// closer than 0.5 dx, GMS's report; without it both are torn into several pieces and
/// clumped pairs come far closer. Measured (h = 1.2 dx, every 250 steps): with ε = 0.5 one
/// piece, −0.76 v₀, closest pair 0.61 dx; without, up to 6 pieces, 0.013 dx.
#[test]
fn rubber_rings_rebound_whole_with_artificial_stress_and_tear_without() {
    let with = run(0.5);
    let without = run(0.0);
    eprintln!(
        "ε = 0.5: pieces ≤ {}, min spacing {:.3} dx, final approach speed {:?} v0",
        with.most_pieces, with.min_spacing, with.final_approach
    );
    eprintln!(
        "ε = 0:   pieces ≤ {}, min spacing {:.3} dx, final approach speed {:?} v0",
        without.most_pieces, without.min_spacing, without.final_approach
    );
    assert_eq!(
        with.most_pieces, 1,
        "a ring broke with the artificial stress"
    );
    for a in with.final_approach {
        assert!(a < -0.5, "no rebound: approach speed {a} v0 at the end");
    }
    assert!(
        without.most_pieces >= 3,
        "without the artificial stress the rings were expected torn (GMS 2001), got {} pieces",
        without.most_pieces
    );
    assert!(
        with.min_spacing >= 0.5,
        "with the artificial stress two particles of a ring came to {:.3} dx",
        with.min_spacing
    );
    assert!(without.min_spacing < 0.5, "{}", without.min_spacing);
}

/// fe_can at dx = 1 mm with `set`, run to its end; the summary.
fn fe_can(set: &[(&str, String)]) -> Result<serde_json::Value, String> {
    let mut ov: Vec<(String, String)> = vec![("numerics.dx".into(), "0.001".into())];
    ov.extend(set.iter().map(|(k, v)| (k.to_string(), v.clone())));
    let (file, text) = ecap_ecs::shipped::find("fe_can.ron").unwrap();
    let ls = load_str(text, file, &ov).map_err(|e| e.to_string())?;
    let mut sim = Simulation::new(ls);
    Ok(run_to_end(&mut sim, &RunOptions::default())
        .unwrap()
        .summary)
}

/// The blow-up of a stopped run, checked to name step, time, body and quantity.
fn diagnostic(s: &serde_json::Value) -> &serde_json::Value {
    assert_eq!(
        s["status"], "failed",
        "expected a stop with a diagnostic: {s}"
    );
    let f = &s["failure"];
    assert!(f["step"].as_u64().unwrap() > 0, "{f}");
    assert!(f["time"].as_f64().unwrap() > 0.0, "{f}");
    assert!(!f["body"].as_str().unwrap().is_empty(), "{f}");
    assert!(!f["message"].as_str().unwrap().is_empty(), "{f}");
    f
}

/// A ramp that outlasts the stroke is refused at load, naming the field, its value and the
/// largest ramp allowed: the shipped 1 ms ramp at 100 m/s covers 50 mm of the 40 mm stroke.
#[test]
fn ramp_outlasting_the_stroke_is_refused_at_load() {
    let e = fe_can(&[("punch.simulated_speed", "100".into())]).unwrap_err();
    assert!(e.contains("punch.ramp_time = 0.001"), "{e}");
    assert!(e.contains("2·stroke/simulated_speed = 8.0000e-4 s"), "{e}");
    let e = fe_can(&[("punch.simulated_speed", "1600".into())]).unwrap_err();
    assert!(e.contains("punch.simulated_speed = 1600"), "{e}");
}

/// The ladder past the quasi-static range: at 200 m/s (ramp scaled to 0.1 ms) KE/IE after the
/// ramp is far above 0.1 (0.94 at dx = 1 mm without the bound), and the run stops at the
/// first sample after the ramp with quantity `ke_ie` (no particle) naming the bound; without
/// the bound the same run completes with that ratio in its summary. At 20 m/s the run passes
/// the ramp and the next 0.5 ms without a stop (KE/IE 0.03).
#[test]
fn fast_punch_stops_on_ke_ie_and_slow_punch_does_not() {
    let ramp = format!("{:e}", stress::ladder_ramp(200.0));
    let fast = [
        ("punch.simulated_speed", "200".to_string()),
        ("punch.ramp_time", ramp),
    ];
    let s = fe_can(&fast).unwrap();
    let f = diagnostic(&s);
    assert_eq!(f["quantity"], "ke_ie", "{f}");
    assert!(f["particle"].is_null(), "{f}");
    assert!(f["value"].as_f64().unwrap() > 0.1, "{f}");
    assert!(
        f["time"].as_f64().unwrap() > stress::ladder_ramp(200.0),
        "{f}"
    );
    assert!(
        f["message"]
            .as_str()
            .unwrap()
            .contains("run.max_ke_ie_ratio = 0.1"),
        "{f}"
    );
    let mut free = fast.to_vec();
    free.push(("run.max_ke_ie_ratio", "null".into()));
    let s = fe_can(&free).unwrap();
    assert_eq!(s["status"], "completed", "{s}");
    assert!(s["max_ke_ie_ratio"].as_f64().unwrap() > 0.1);
    let s = fe_can(&[("run.end_time", "1.5e-3".into())]).unwrap();
    assert_eq!(s["status"], "completed", "{}", s["failure"]);
    let k = s["max_ke_ie_ratio"].as_f64().unwrap();
    assert!(k > 0.0 && k < 0.1, "KE/IE {k}");
}

/// The Courant number: above 1 refused at load; at 0.8 and 1.0 the time integration makes
/// energy and the run stops once the punch's ramp is over with the audit's `energy`
/// diagnostic (measured at dx = 1 mm: C = 0.8 at 1.45 ms, C = 1.0 at 1.0 ms with 43 % of the
/// work created; before the check, C = 0.8 completed with 19 % created and C = 1.0 stopped at
/// 2.2 ms with a can particle leaving the domain); at 0.5 it completes with no energy created
/// beyond the audit's 5 % (measured −0.5 %).
#[test]
fn courant_number_above_the_default_is_refused_stopped_or_stable() {
    let e = fe_can(&[("numerics.cfl", "2.0".into())]).unwrap_err();
    assert!(e.contains("numerics.cfl = 2"), "{e}");
    for c in ["0.8", "1.0"] {
        let s = fe_can(&[("numerics.cfl", c.into())]).unwrap();
        let f = diagnostic(&s);
        assert!(
            ["x", "v", "rho", "tau", "dt", "energy"].contains(&f["quantity"].as_str().unwrap()),
            "C = {c}: {f}"
        );
    }
    let s = fe_can(&[("numerics.cfl", "0.5".into())]).unwrap();
    assert_eq!(s["status"], "completed", "{}", s["failure"]);
    let m = s["energy"]["max_imbalance"].as_f64().unwrap();
    assert!(m >= -0.05, "energy created: {m}");
}

/// The elastic flyer with Young's modulus times 10⁻³ and 10³ (its clock scaled by 1/√k with
/// the wave speed): stable, and the stress behind the front still ρ c_L v₀ of the scaled
/// material within the flyer's 5 %.
#[test]
fn soft_and_stiff_flyer_stay_stable_and_keep_rho_cl_v0() {
    for k in [1e-3, 1e3] {
        let (file, text) = ecap_ecs::shipped::find("verification/flyer.ron").unwrap();
        let ov = stress::flyer_with_modulus(k).unwrap();
        let ls = load_str(text, file, &ov).unwrap();
        let m = ls.materials.values().next().unwrap().clone();
        let v0 = 10.0;
        let mut sim = Simulation::new(ls);
        let s = run_to_end(&mut sim, &RunOptions::default())
            .unwrap()
            .summary;
        assert_eq!(s["status"], "completed", "E × {k}: {}", s["failure"]);
        let sig = s["measured"]["contact_stress_pa"].as_f64().unwrap();
        let r = m.density * m.longitudinal_sound_speed() * v0;
        eprintln!("E × {k:e}: σ = {sig:.4e} Pa, ρ c_L v₀ = {r:.4e} Pa");
        assert!(
            ((sig - r) / r).abs() < 0.05,
            "E × {k}: σ = {sig}, ρ c_L v₀ = {r}"
        );
    }
}

/// fe_can with Young's modulus times 10⁻³ (c_L ≈ 200 m/s, the punch at a tenth of it):
/// stopped with a diagnostic or stable.
#[test]
fn soft_fe_can_stops_with_a_diagnostic_or_stays_stable() {
    let (file, text) = ecap_ecs::shipped::find("fe_can.ron").unwrap();
    let ov0 = vec![("numerics.dx".to_string(), "0.001".to_string())];
    let ls = load_str(text, file, &ov0).unwrap();
    let mut ov = ov0.clone();
    ov.extend(stress::scaled_modulus(&ls, 1e-3).unwrap());
    let ls = load_str(text, file, &ov).unwrap();
    let mut sim = Simulation::new(ls);
    let s = run_to_end(&mut sim, &RunOptions::default())
        .unwrap()
        .summary;
    eprintln!("{}", s["failure"]);
    if s["status"] == "failed" {
        diagnostic(&s);
    } else {
        assert_eq!(s["status"], "completed");
        assert!(s["energy"]["max_imbalance"].as_f64().unwrap() >= -0.05);
    }
}

/// A long stroke: 48 mm of the 50 mm billet at dx = 1 mm, stable, no particle behind a die
/// wall, the energy audit reported (measured: 41,386 steps, 6.7 % of the work lost, none
/// created).
#[test]
#[ignore = "about a minute: fe_can to a 48 mm stroke"]
fn long_stroke_stays_stable() {
    let s = fe_can(&[("punch.stroke", "0.048".into())]).unwrap();
    assert_eq!(s["status"], "completed", "{}", s["failure"]);
    assert_eq!(s["wall_crossings"], 0);
    let m = s["energy"]["max_imbalance"].as_f64().unwrap();
    assert!(m >= -0.05, "energy created: {m}");
}

/// The whole ladder at dx = 1 mm: every rung stable or stopped with `ke_ie`, 1,600 m/s
/// refused at load, and the first rung past the 3 % bar found.
#[test]
#[ignore = "about a minute: the punch-speed ladder at dx = 1 mm"]
fn punch_speed_ladder_stops_or_refuses() {
    let out = std::env::temp_dir().join(format!("ecap-ladder-{}", std::process::id()));
    let mut cases = Vec::new();
    for &v in stress::LADDER.iter().chain([&stress::LADDER_REFUSED]) {
        let set = vec![
            ("numerics.dx".to_string(), "0.001".to_string()),
            ("punch.simulated_speed".to_string(), v.to_string()),
            (
                "punch.ramp_time".to_string(),
                format!("{:e}", stress::ladder_ramp(v)),
            ),
        ];
        let c = stress::run_case(
            "ladder",
            &format!("{v} m/s"),
            "fe_can.ron",
            &set,
            &out.join(v.to_string()),
        )
        .unwrap();
        eprintln!("{v} m/s: {}", c.outcome());
        assert!(c.pass(), "{v} m/s: {}", c.outcome());
        cases.push(c);
    }
    assert!(cases.last().unwrap().refused.is_some());
    assert!(cases.iter().any(|c| c.stopped()));
    let (v, what) = stress::ladder_onset(&cases).expect("a rung past the bar");
    eprintln!("first past 3 %: {v} ({what:?})");
    let _ = std::fs::remove_dir_all(&out);
}
