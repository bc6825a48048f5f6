//! Stability under stress: the colliding rubber rings of Gray, Monaghan & Swift (CMAME 190
//! (2001) 6641, §5.3), `scenes/stress/rubber_rings.ron`, at dx = 1 mm.
//!
//! SPH's tensile instability clumps particles where the material is stretched. The rings are
//! stretched after the impact: with the artificial stress (ε = 0.5, n = 4, as GMS) each ring
//! must stay one connected piece and rebound; without it (ε = 0) the check must see the rings
//! torn, which is what GMS show and what a user of the check relies on.

use ecap_ecs::Simulation;
use ecap_ecs::components::{Kinematics, Particle};
use ecap_ecs::scene::load_str;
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

/// Connected pieces of a point set, two points linked within `link` (union–find over a cell
/// grid of that size).
fn pieces(x: &[DVec2], link: f64) -> usize {
    let cell = |p: DVec2| ((p.x / link).floor() as i64, (p.y / link).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, &p) in x.iter().enumerate() {
        grid.entry(cell(p)).or_default().push(i);
    }
    let mut parent: Vec<usize> = (0..x.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (i, &p) in x.iter().enumerate() {
        let (cx, cy) = cell(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &j in grid.get(&(cx + dx, cy + dy)).into_iter().flatten() {
                    if j > i && (x[j] - p).length() < link {
                        let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                        parent[a] = b;
                    }
                }
            }
        }
    }
    (0..x.len()).filter(|&i| root(&mut parent, i) == i).count()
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
/// reverses, keeping at least half the impact speed: measured 0.78); without it both are torn
/// into several pieces (measured 6–8 at 160–400 µs). The smallest same-body spacing is
/// printed, not asserted, since the 0.5 dx GMS report is not reached: with ε = 0.5 surface
/// particles in bending compression come to 0.38 dx while the rings are in contact and one
/// pair at the former contact point to 0.10 dx as they fly apart; without it clumped pairs
/// come to 0.02 dx.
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
    assert!(without.min_spacing < with.min_spacing);
}
