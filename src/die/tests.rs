//! Tests of the die: geometry, particles, signed distance and validation.

use super::*;

const W: f64 = 0.01;
const PHIS: [f64; 7] = [60.0, 75.0, 90.0, 105.0, 120.0, 135.0, 150.0];

fn spec(phi: f64, outer: OuterCorner) -> DieSpec {
    DieSpec {
        channel_width: W,
        crossing_angle_deg: phi,
        outer_corner: outer,
        inner_corner_radius: 0.0,
        exit_relief_deg: 3.0,
        exit_relief_start: 0.0,
        entry_length: 0.05,
        exit_length: 0.05,
        wall_layers: 1,
    }
}

fn outer_variants(phi: f64) -> Vec<OuterCorner> {
    vec![
        OuterCorner::Sharp,
        OuterCorner::Arc {
            psi_deg: (180.0 - phi) / 2.0,
        },
        OuterCorner::Arc { psi_deg: 3.0 },
        OuterCorner::Arc {
            psi_deg: 180.0 - phi,
        },
        OuterCorner::Radius { radius: W / 2.0 },
        OuterCorner::Radius { radius: W },
    ]
}

fn run_particles(g: &DieGeometry, wall: usize, layer: u32) -> &[WallParticle] {
    let run = g
        .runs
        .iter()
        .find(|r| r.wall == wall && r.layer == layer)
        .expect("run exists");
    &g.particles[run.range.clone()]
}

/// Requirements 1 and 3, plus: layer k lies at signed distance −k·dx.
#[test]
fn no_gaps_no_duplicates_normals_inward_layers_offset() {
    let dx = W / 8.0;
    for phi in PHIS {
        for outer in outer_variants(phi) {
            for (ri, rs) in [(0.0, 0.0), (0.002, 0.0), (0.0, 0.02), (0.003, 0.02)] {
                let mut s = spec(phi, outer);
                s.inner_corner_radius = ri;
                s.exit_relief_start = rs;
                s.wall_layers = 3;
                let g = build_die(&s, dx).unwrap();
                let ctx = format!("phi {phi} {outer:?} ri {ri} rs {rs}");
                assert_eq!(g.runs.len(), 6, "{ctx}");
                for run in &g.runs {
                    let ps = &g.particles[run.range.clone()];
                    assert!(ps.len() > 10, "{ctx}");
                    for pair in ps.windows(2) {
                        let d = pair[0].position.distance(pair[1].position);
                        assert!(d <= 1.05 * dx, "{ctx} run {run:?}: gap {d} at {pair:?}");
                    }
                }
                for (i, a) in g.particles.iter().enumerate() {
                    for b in &g.particles[i + 1..] {
                        let d = a.position.distance(b.position);
                        assert!(d >= 0.5 * dx, "{ctx}: {d} between {a:?} and {b:?}");
                    }
                }
                for p in &g.particles {
                    assert!((p.normal.length() - 1.0).abs() < 1e-12, "{ctx}: {p:?}");
                    let sd = g.signed_distance(p.position);
                    let sd_in = g.signed_distance(p.position + 0.5 * dx * p.normal);
                    assert!(sd_in > sd, "{ctx}: normal of {p:?} ({sd} -> {sd_in})");
                    let want = -f64::from(p.layer) * dx;
                    assert!((sd - want).abs() < 1e-9, "{ctx}: {p:?} sd {sd} want {want}");
                }
            }
        }
    }
}

/// Principal direction of a point set, oriented along `hint`.
fn fit_dir(pts: &[DVec2], hint: DVec2) -> DVec2 {
    assert!(pts.len() >= 3);
    let m = pts.iter().copied().sum::<DVec2>() / pts.len() as f64;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let d = *p - m;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let a = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let d = unit(a);
    if d.dot(hint) < 0.0 { -d } else { d }
}

fn angle_deg(u: DVec2, v: DVec2) -> f64 {
    signed_angle(u, v).abs().to_degrees()
}

/// Requirement 2.
#[test]
fn exit_wall_makes_angle_phi_and_relief_deviates() {
    let dx = W / 10.0;
    for phi in PHIS {
        for ri in [0.0, 0.003] {
            let mut s = spec(phi, OuterCorner::Sharp);
            s.inner_corner_radius = ri;
            s.exit_relief_start = 0.025;
            s.exit_relief_deg = 3.0;
            let g = build_die(&s, dx).unwrap();
            let e = g.exit_dir;
            let margin = ri * 2.0 + dx;
            let inner = run_particles(&g, INNER_WALL, 0);
            let entry: Vec<DVec2> = inner
                .iter()
                .map(|p| p.position)
                .filter(|p| p.x.abs() < 1e-12 && p.y > margin)
                .collect();
            let pre: Vec<DVec2> = inner
                .iter()
                .map(|p| p.position)
                .filter(|p| {
                    let t = p.dot(e);
                    p.x > 1e-9 && t > margin && t < s.exit_relief_start - dx
                })
                .collect();
            let post: Vec<DVec2> = inner
                .iter()
                .map(|p| p.position)
                .filter(|p| p.x > 1e-9 && p.dot(e) > s.exit_relief_start + dx)
                .collect();
            let up = fit_dir(&entry, DVec2::Y);
            let d_pre = fit_dir(&pre, e);
            let d_post = fit_dir(&post, e);
            assert!((angle_deg(up, DVec2::Y)).abs() < 1e-9);
            let a = angle_deg(up, d_pre);
            assert!((a - phi).abs() < 0.1, "phi {phi} ri {ri}: {a}");
            let r = signed_angle(d_pre, d_post).to_degrees();
            // Counter-clockwise = away from the material (which is on the right).
            assert!((r - 3.0).abs() < 0.1, "phi {phi} ri {ri}: relief {r}");
        }
    }
    // Relief from the corner (default start 0): whole exit inner wall deflected.
    let g = build_die(&DieSpec::paper(), W / 10.0).unwrap();
    let pts: Vec<DVec2> = run_particles(&g, INNER_WALL, 0)
        .iter()
        .map(|p| p.position)
        .filter(|p| p.x > 1e-6)
        .collect();
    let d = fit_dir(&pts, g.exit_dir);
    assert!((signed_angle(g.exit_dir, d).to_degrees() - 3.0).abs() < 0.1);
}

/// Requirement 4.
#[test]
fn inside_outside_points() {
    for phi in PHIS {
        for outer in outer_variants(phi) {
            let s = spec(phi, outer);
            let g = build_die(&s, W / 8.0).unwrap();
            let c = DVec2::new(-W / 2.0, s.entry_length / 2.0);
            assert!(g.inside_channel(c));
            assert!((g.signed_distance(c) - W / 2.0).abs() < 1e-12);
            let n = right_normal(g.exit_dir);
            let mouth_mid = g.inner_corner + n * (W / 2.0);
            let p = mouth_mid + g.exit_dir * (3.0 * W);
            assert!(g.inside_channel(p), "phi {phi} {outer:?}");
            let sd = g.signed_distance(p);
            assert!(sd > 0.4 * W && sd < 0.6 * W, "phi {phi}: {sd}");
            // Behind the walls.
            assert!(!g.inside_channel(DVec2::new(-W - 1e-3, 0.02)));
            assert!(!g.inside_channel(DVec2::new(1e-3, 0.02)));
            assert!(!g.inside_channel(mouth_mid + g.exit_dir * (3.0 * W) + n * W));
            // Beyond the open ends the channel continues straight.
            assert!(g.inside_channel(DVec2::new(-W / 2.0, s.entry_length + W)));
            assert!(g.inside_channel(p + g.exit_dir * s.exit_length));
        }
    }
    let g = build_die(&spec(90.0, OuterCorner::Sharp), W / 8.0).unwrap();
    assert!(!g.inside_channel(DVec2::new(1e-3, 1e-3)));
    assert!(g.signed_distance(DVec2::new(1e-3, 1e-3)) < 0.0);
    // Below the exit outer wall: 1 mm into the steel.
    let sd = g.signed_distance(DVec2::new(0.02, -W - 1e-3));
    assert!((sd + 1e-3).abs() < 1e-12, "{sd}");
    // Beyond the sharp outer corner: distance to the corner point.
    let sd = g.signed_distance(DVec2::new(-W - 1e-3, -W - 1e-3));
    assert!((sd + 1e-3 * 2f64.sqrt()).abs() < 1e-12, "{sd}");
    // Behind a wall inside the die: not an open end. Beyond the end of the exit channel
    // and below its outer wall's line, the nearest point is the wall's open end: material
    // there has left the die (not counted as a wall crossing).
    let s_in = g.surface(DVec2::new(0.02, -W - 1e-3)).unwrap();
    assert!(s_in.distance < 0.0 && !s_in.open_end, "{s_in:?}");
    assert!((s_in.normal - DVec2::Y).length() < 1e-12, "{s_in:?}");
    let s_out = g.surface(DVec2::new(0.06 + 5e-3, -W - 3e-3)).unwrap();
    assert!(s_out.open_end, "{s_out:?}");
    // entry_rect and distance_to_inner_corner.
    let (lo, hi) = g.entry_rect();
    assert_eq!(lo, DVec2::new(-W, 0.0));
    assert_eq!(hi, DVec2::new(0.0, 0.05));
    assert!((g.distance_to_inner_corner(DVec2::new(3e-3, -4e-3)) - 5e-3).abs() < 1e-15);
}

/// Requirement 5, and the outer corner for other angles.
#[test]
fn segal_shear_plane() {
    let mut s = spec(90.0, OuterCorner::Sharp);
    s.exit_relief_deg = 0.0;
    let g = build_die(&s, W / 8.0).unwrap();
    let (a, b) = g.shear_plane();
    assert!(a.distance(DVec2::ZERO) < 1e-15);
    assert_eq!(b, DVec2::new(-W, -W));
    assert_eq!(g.exit_dir, DVec2::X);
    // Φ = 120°: exit 30° below horizontal; the outer corner is on both outer walls.
    let g = build_die(&spec(120.0, OuterCorner::Sharp), W / 8.0).unwrap();
    let e = g.exit_dir;
    assert!(e.distance(DVec2::new(30f64.to_radians().cos(), -0.5)) < 1e-15);
    let (_, b) = g.shear_plane();
    assert!((b.x + W).abs() < 1e-15);
    assert!((b.dot(right_normal(e)) - W).abs() < 1e-15);
    assert!((angle_deg(DVec2::Y, e) - 120.0).abs() < 1e-12);
}

/// Outer-corner constructions: Iwahashi arc radius and Ψ, tangent radius, equivalence of
/// Ψ = 180 − Φ with the radius-W arc.
#[test]
fn outer_corner_arcs() {
    for phi in PHIS {
        let psi = (180.0 - phi) / 3.0;
        let g = build_die(&spec(phi, OuterCorner::Arc { psi_deg: psi }), W / 8.0).unwrap();
        let arc = g.outer_corner_arc.unwrap();
        let want_r = W / ((phi + psi).to_radians() / 2.0).sin();
        assert!((arc.radius - want_r).abs() < 1e-15);
        assert!((arc.angle_deg - psi).abs() < 1e-9);
        assert!(arc.center.length() < 1e-15);
        assert!((arc.start.x + W).abs() < 1e-15);
        assert!((arc.end.dot(right_normal(g.exit_dir)) - W).abs() < 1e-15);
        // Radius-W tangent arc equals the Ψ = 180 − Φ Iwahashi arc.
        let a = build_die(
            &spec(
                phi,
                OuterCorner::Arc {
                    psi_deg: 180.0 - phi,
                },
            ),
            W / 8.0,
        )
        .unwrap();
        let b = build_die(&spec(phi, OuterCorner::Radius { radius: W }), W / 8.0).unwrap();
        let (pa, pb) = (&a.particles, &b.particles);
        assert_eq!(pa.len(), pb.len());
        for (x, y) in pa.iter().zip(pb) {
            assert!(x.position.distance(y.position) < 1e-12);
        }
        let arc = b.outer_corner_arc.unwrap();
        assert!((arc.angle_deg - (180.0 - phi)).abs() < 1e-9);
        assert!((arc.radius - W).abs() < 1e-15);
        // Ψ = 0 is the sharp corner.
        let a = build_die(&spec(phi, OuterCorner::Arc { psi_deg: 0.0 }), W / 8.0).unwrap();
        let b = build_die(&spec(phi, OuterCorner::Sharp), W / 8.0).unwrap();
        assert!(a.outer_corner_arc.is_none());
        assert_eq!(a.particles, b.particles);
    }
    let mut s = spec(90.0, OuterCorner::Sharp);
    s.inner_corner_radius = 0.002;
    let g = build_die(&s, W / 8.0).unwrap();
    let arc = g.inner_corner_arc.unwrap();
    assert!(g.inner_corner.length() < 1e-15);
    assert!((arc.radius - 0.002).abs() < 1e-15);
    // Relief from the corner: arc between x = 0 and the 3° deflected wall.
    assert!((arc.angle_deg - 93.0).abs() < 1e-9);
    assert!(arc.start.x.abs() < 1e-15 && arc.start.y > 0.0);
    // The rounded corner gives material the place of the sharp steel corner.
    assert!(g.inside_channel(DVec2::new(1e-4, 1e-4)));
    s.inner_corner_radius = 0.0;
    let g = build_die(&s, W / 8.0).unwrap();
    assert!(!g.inside_channel(DVec2::new(1e-4, 1e-4)));
}

/// Requirement 6.
#[test]
fn bad_input_is_reported() {
    let dx = W / 8.0;
    let cases: Vec<(DieSpec, f64, &str, &str)> = vec![
        (
            spec(45.0, OuterCorner::Sharp),
            dx,
            "die.crossing_angle_deg = 45",
            "allowed 60..=150",
        ),
        (
            DieSpec {
                channel_width: 0.0,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.channel_width = 0",
            "allowed finite and > 0",
        ),
        (
            DieSpec {
                channel_width: -0.01,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.channel_width = -0.01",
            "allowed finite and > 0",
        ),
        (
            DieSpec {
                wall_layers: 0,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.wall_layers = 0",
            "allowed 1..=64",
        ),
        (
            spec(90.0, OuterCorner::Sharp),
            0.0,
            "numerics.dx = 0",
            "allowed 0 < dx <= die.channel_width/4 = 0.0025",
        ),
        (
            spec(90.0, OuterCorner::Sharp),
            -1e-3,
            "numerics.dx = -0.001",
            "allowed 0 < dx",
        ),
        (
            spec(90.0, OuterCorner::Sharp),
            0.003,
            "numerics.dx = 0.003",
            "allowed 0 < dx <= die.channel_width/4 = 0.0025",
        ),
        (
            spec(90.0, OuterCorner::Radius { radius: 0.015 }),
            dx,
            "die.outer_corner.radius = 0.015",
            "allowed 0..=channel_width = 0.01",
        ),
        (
            spec(90.0, OuterCorner::Arc { psi_deg: 100.0 }),
            dx,
            "die.outer_corner.psi_deg = 100",
            "allowed 0..=(180 - crossing_angle_deg) = 90",
        ),
        (
            DieSpec {
                inner_corner_radius: 0.1,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.inner_corner_radius = 0.1",
            "allowed 0..=",
        ),
        (
            DieSpec {
                inner_corner_radius: 0.015,
                exit_relief_start: 0.01,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.inner_corner_radius = 0.015",
            "allowed 0..=0.01",
        ),
        (
            DieSpec {
                exit_relief_deg: 12.0,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.exit_relief_deg = 12",
            "allowed 0..=10",
        ),
        (
            DieSpec {
                exit_relief_start: 0.06,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.exit_relief_start = 0.06",
            "allowed 0 <= value < exit_length = 0.05",
        ),
        (
            DieSpec {
                entry_length: 0.005,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.entry_length = 0.005",
            "allowed >= channel_width = 0.01",
        ),
        (
            DieSpec {
                crossing_angle_deg: f64::NAN,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.crossing_angle_deg = NaN",
            "allowed 60..=150",
        ),
        (
            DieSpec {
                exit_length: f64::INFINITY,
                ..spec(90.0, OuterCorner::Sharp)
            },
            dx,
            "die.exit_length = inf",
            "allowed >=",
        ),
        (
            spec(90.0, OuterCorner::Sharp),
            f64::NAN,
            "numerics.dx = NaN",
            "allowed",
        ),
        (
            spec(90.0, OuterCorner::Sharp),
            1e-9,
            "numerics.dx = 0.000000001",
            "allowed >= ",
        ),
    ];
    for (s, dx, head, allowed) in cases {
        let err = build_die(&s, dx).expect_err(head);
        let msg = err.to_string();
        assert!(msg.starts_with(head), "{msg:?} should start with {head:?}");
        assert!(msg.contains(allowed), "{msg:?} should contain {allowed:?}");
    }
}

/// Random valid specifications: every build succeeds and keeps the spacing, normal and
/// layer-offset properties (small corner radii, relief kinks close to the arc, tiny Ψ).
#[test]
fn randomised_valid_specs() {
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for case in 0..400 {
        let phi = 60.0 + 90.0 * rnd();
        let outer = match case % 3 {
            0 => OuterCorner::Sharp,
            1 => OuterCorner::Arc {
                psi_deg: (180.0 - phi) * rnd() * rnd(),
            },
            _ => OuterCorner::Radius {
                radius: W * rnd() * rnd(),
            },
        };
        let dx = W / (4.0 + 8.0 * rnd());
        let mut s = spec(phi, outer);
        s.exit_relief_deg = if case % 5 == 0 { 0.0 } else { 10.0 * rnd() };
        s.exit_relief_start = if case % 2 == 0 { 0.0 } else { 0.03 * rnd() };
        s.wall_layers = 1 + (case % 9) as u32;
        let kinked = s.exit_relief_deg > 0.0 && s.exit_relief_start > 0.0;
        let alpha = if s.exit_relief_deg > 0.0 && !kinked {
            phi - s.exit_relief_deg
        } else {
            phi
        };
        let room = if kinked { s.exit_relief_start } else { 0.05 };
        s.inner_corner_radius = if case % 7 < 3 {
            0.0
        } else {
            room * (alpha.to_radians() / 2.0).tan() * rnd()
        };
        let ctx = format!("case {case}: {s:?} dx {dx}");
        let g = build_die(&s, dx).unwrap_or_else(|e| panic!("{ctx}: {e}"));
        for run in &g.runs {
            for pair in g.particles[run.range.clone()].windows(2) {
                let d = pair[0].position.distance(pair[1].position);
                assert!(d <= 1.05 * dx, "{ctx}: gap {d} in {run:?}");
            }
        }
        let layer0: Vec<&WallParticle> = g.particles.iter().filter(|p| p.layer == 0).collect();
        for (i, a) in layer0.iter().enumerate() {
            for b in &layer0[i + 1..] {
                let d = a.position.distance(b.position);
                assert!(d >= 0.5 * dx, "{ctx}: {d} between {a:?} and {b:?}");
            }
        }
        for p in &g.particles {
            let sd = g.signed_distance(p.position);
            assert!(
                g.signed_distance(p.position + 0.5 * dx * p.normal) > sd,
                "{ctx}"
            );
            let want = -f64::from(p.layer) * dx;
            assert!((sd - want).abs() < 1e-9, "{ctx}: {p:?} sd {sd}");
        }
    }
}

/// Requirement 7.
#[test]
fn paper_die_particle_count() {
    let s = DieSpec::paper();
    let dx = 0.25e-3;
    let g = build_die(&s, dx).unwrap();
    let w = s.channel_width;
    let inner = s.entry_length + s.exit_length / 3f64.to_radians().cos();
    let outer = (s.entry_length + w) + (s.exit_length + w);
    let want = (inner + outer) / dx;
    let got = g.particles.len() as f64;
    assert!((got / want - 1.0).abs() < 0.02, "{got} vs {want}");
    assert!(g.particles.iter().all(|p| p.layer == 0));
    // Drawing polylines match the wall lengths.
    let len = |pl: &Vec<DVec2>| pl.windows(2).map(|w| w[0].distance(w[1])).sum::<f64>();
    assert!((len(&g.walls[INNER_WALL]) - inner).abs() < 1e-12);
    assert!((len(&g.walls[OUTER_WALL]) - outer).abs() < 1e-12);
}

/// Serde: defaults, the enum forms, unknown fields rejected.
#[test]
fn spec_serde() {
    let text = "(channel_width: 0.01, crossing_angle_deg: 90, outer_corner: Arc(psi_deg: 20), \
                entry_length: 0.06, exit_length: 0.06, wall_layers: 2)";
    let s: DieSpec = ron::from_str(text).unwrap();
    assert_eq!(s.exit_relief_deg, 3.0);
    assert_eq!(s.exit_relief_start, 0.0);
    assert_eq!(s.inner_corner_radius, 0.0);
    assert_eq!(s.outer_corner, OuterCorner::Arc { psi_deg: 20.0 });
    let back: DieSpec = ron::from_str(&ron::to_string(&s).unwrap()).unwrap();
    assert_eq!(back, s);
    let bad = text.replace("wall_layers: 2", "wall_layers: 2, colour: 3");
    assert!(ron::from_str::<DieSpec>(&bad).is_err());
    let bad = text.replace("Arc(psi_deg: 20)", "Arc(psi: 20)");
    assert!(ron::from_str::<DieSpec>(&bad).is_err());
    let sharp = text.replace("Arc(psi_deg: 20)", "Sharp");
    let s: DieSpec = ron::from_str(&sharp).unwrap();
    assert_eq!(s.outer_corner, OuterCorner::Sharp);
}
