//! Bad input fuzzed: the scene loader, `--set` overrides and the validator under proptest.
//! Every case ends in `Ok` or a clean error (a message naming the file, or the `--set`
//! override), never a panic. The cases are cheap — parse, override, validate, never run —
//! except the last property, which builds and steps the scenes the validator accepts.
//!
//! Cases: 40,000 text mutations + 40,000 number replacements + 30,000 `--set` overrides +
//! 500 accepted scenes built and stepped = 110,500.

use ecap_ecs::scene::{SceneError, load_str};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::Config;

/// The shipped scenes at a coarse spacing (cheap to validate), and a small plain scene.
fn bases() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (name, dx) in [
        ("fe_can.ron", "0.001"),
        ("mg_bare.ron", "0.0025"),
        ("verification/flyer.ron", "0.001"),
        ("verification/oscillating_plate.ron", "0.002"),
    ] {
        let (_, text) = ecap_ecs::shipped::find(name).expect("shipped scene");
        out.push((name.to_string(), set_dx(text, dx)));
    }
    out
}

/// The scene text with `dx: ...` in `numerics` replaced by `dx`.
fn set_dx(text: &str, dx: &str) -> String {
    let at = text.find("dx:").expect("numerics.dx");
    let end = at + text[at..].find([',', ')', '\n']).expect("end of dx");
    format!("{}dx: {dx}{}", &text[..at], &text[end..])
}

fn config(cases: u32) -> Config {
    Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    }
}

/// Loading must not panic; an error must name where it comes from.
fn check(text: &str, file: &str, overrides: &[(String, String)]) {
    match load_str(text, file, overrides) {
        Ok(_) => {}
        Err(e) => {
            let msg = e.to_string();
            match e {
                SceneError::Override { .. } => assert!(msg.starts_with("--set "), "{msg}"),
                _ => assert!(msg.starts_with(file), "{msg}"),
            }
        }
    }
}

/// Tokens a mutation inserts: syntax, keywords, odd numbers and names.
const TOKENS: &[&str] = &[
    "(",
    ")",
    "[",
    "]",
    "{",
    "}",
    ",",
    ":",
    "\"",
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "NaN",
    "inf",
    "-inf",
    "0.0",
    "-0.0",
    "Some(",
    "None",
    "true",
    "Sharp",
    "Arc(psi_deg: 400)",
    "Radius(radius: -1)",
    "Library(\"nope\")",
    "Custom(",
    "BodySpec(",
    "Rectangle(",
    "//",
    "/*",
    "é",
    "\u{0}",
    "dx: 0",
    "layers: 0",
    "name: \"\"",
    "r#\"",
    "'",
    "..",
    "x",
];

#[derive(Clone, Debug)]
enum Edit {
    Delete(Index, usize),
    Insert(Index, usize),
    Duplicate(Index, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<Index>(), 1usize..40).prop_map(|(i, n)| Edit::Delete(i, n)),
        (any::<Index>(), 0..TOKENS.len()).prop_map(|(i, t)| Edit::Insert(i, t)),
        (any::<Index>(), 1usize..200).prop_map(|(i, n)| Edit::Duplicate(i, n)),
    ]
}

/// `text` with the edits applied at character boundaries.
fn mutate(text: &str, edits: &[Edit]) -> String {
    let mut s = text.to_string();
    for e in edits {
        let bounds: Vec<usize> = s.char_indices().map(|(i, _)| i).chain([s.len()]).collect();
        let at = |i: &Index| bounds[i.index(bounds.len())];
        let upto = |from: usize, n: usize| {
            let k = bounds.partition_point(|&b| b < from);
            bounds[(k + n).min(bounds.len() - 1)]
        };
        match e {
            Edit::Delete(i, n) => {
                let a = at(i);
                s.replace_range(a..upto(a, *n), "");
            }
            Edit::Insert(i, t) => s.insert_str(at(i), TOKENS[*t]),
            Edit::Duplicate(i, n) => {
                let a = at(i);
                let piece = s[a..upto(a, *n)].to_string();
                s.insert_str(a, &piece);
            }
        }
    }
    s
}

/// Spans of the numeric literals of a text.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_alphanumeric());
        if starts {
            let j = i + text[i..]
                .find(|c: char| !(c.is_ascii_digit() || "+-.eE".contains(c)))
                .unwrap_or(text.len() - i);
            let a = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            out.push((a, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// Numbers a validator must sort out: any f64 (NaN, ±inf, subnormal), small integers,
/// zero and negative sizes, and values near the shipped ones.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|x| format!("{x:?}")),
        (-3i64..12).prop_map(|n| n.to_string()),
        (-1.0e-2..1.0e-1f64).prop_map(|x| format!("{x:e}")),
        (-12i32..12, -9i32..9).prop_map(|(m, e)| format!("{m}e{e}")),
        Just("1e400".to_string()),
        Just("-0.0".to_string()),
    ]
}

/// Every leaf path of a scene's JSON form (objects by field, lists by index and by name).
fn leaf_paths(v: &serde_json::Value, here: &str, out: &mut Vec<String>) {
    let join = |k: &str| {
        if here.is_empty() {
            k.to_string()
        } else {
            format!("{here}.{k}")
        }
    };
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                leaf_paths(x, &join(k), out);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                leaf_paths(x, &join(&i.to_string()), out);
                if let Some(n) = x.get("name").and_then(|n| n.as_str()) {
                    leaf_paths(x, &join(n), out);
                }
            }
            out.push(here.to_string());
        }
        _ => out.push(here.to_string()),
    }
}

/// Values a `--set` may carry: numbers, strings, words, lists, objects, junk.
fn set_value() -> impl Strategy<Value = String> {
    prop_oneof![
        number(),
        Just("\"steel\"".to_string()),
        Just("X".to_string()),
        Just("Bonded".to_string()),
        Just("null".to_string()),
        Just("[]".to_string()),
        Just("[0.0, 0.01]".to_string()),
        Just("[-0.05, 1e300]".to_string()),
        Just("{}".to_string()),
        Just("(min: (0, 0), max: (0, 0))".to_string()),
        Just("Sharp".to_string()),
        Just("Arc(psi_deg: 1e9)".to_string()),
        Just("true".to_string()),
        any::<String>(),
    ]
}

proptest! {
    #![proptest_config(config(40_000))]

    /// Text mutations (deletions, inserted tokens, duplicated pieces) of the shipped scenes.
    #[test]
    fn mutated_text_loads_or_is_refused(
        base in 0usize..4,
        edits in prop::collection::vec(edit(), 1..4),
    ) {
        let (file, text) = &bases()[base];
        check(&mutate(text, &edits), file, &[]);
    }

    /// Every number of a shipped scene replaced, one to four at a time: the validator's cases.
    #[test]
    fn replaced_numbers_load_or_are_refused(
        base in 0usize..4,
        subs in prop::collection::vec((any::<Index>(), number()), 1..5),
    ) {
        let (file, text) = &bases()[base];
        let mut s = text.clone();
        for (i, value) in &subs {
            let spans = numbers(&s);
            let (a, b) = spans[i.index(spans.len())];
            s.replace_range(a..b, value);
        }
        check(&s, file, &[]);
    }
}

proptest! {
    #![proptest_config(config(30_000))]

    /// `--set` on real paths (and a few invented ones) with any kind of value.
    #[test]
    fn overrides_apply_or_are_refused(
        base in 0usize..4,
        sets in prop::collection::vec((any::<Index>(), set_value(), any::<bool>()), 1..4),
    ) {
        let (file, text) = &bases()[base];
        let scene = load_str(text, file, &[]).expect("base scene").scene;
        let mut paths = Vec::new();
        leaf_paths(&serde_json::to_value(&scene).unwrap(), "", &mut paths);
        paths.extend(["numerics.dz", "bodies.9.name", "die.wall_layers.x", "", "."].map(String::from));
        let ov: Vec<(String, String)> = sets
            .iter()
            .map(|(i, v, raw)| {
                let p = &paths[i.index(paths.len())];
                if *raw {
                    // Through the command-line parser, as `--set PATH=VALUE`.
                    ecap_ecs::scene::parse_override(&format!("{p}={v}"))
                        .unwrap_or_else(|_| (p.clone(), v.clone()))
                } else {
                    (p.clone(), v.clone())
                }
            })
            .collect();
        check(text, file, &ov);
    }
}

/// At most 20,000 particles of each kind, so that a case builds and steps in milliseconds (the
/// validator lets a user ask for up to 10⁷).
fn small(ls: &ecap_ecs::LoadedScene) -> bool {
    let sc = &ls.scene;
    let dx = sc.numerics.dx;
    let bodies: f64 = sc
        .bodies
        .iter()
        .map(|b| {
            let (lo, hi) = b.shape.bounds();
            (hi.0 - lo.0) * (hi.1 - lo.1) / (dx * dx)
        })
        .sum();
    let walls: f64 = sc
        .boundaries
        .iter()
        .flat_map(|b| {
            b.segments
                .iter()
                .map(|(p, q)| ((q.0 - p.0).hypot(q.1 - p.1), b.layers))
        })
        .map(|(len, layers)| len * f64::from(layers) / dx)
        .sum();
    let die = sc.die.as_ref().map_or(0.0, |d| {
        2.0 * (d.entry_length + d.exit_length + 4.0 * d.channel_width) * f64::from(d.wall_layers)
            / dx
    });
    bodies < 2e4 && walls < 2e4 && die < 2e4
}

proptest! {
    #![proptest_config(config(500))]

    /// A scene the validator accepts builds and takes two steps without a panic (a blow-up
    /// is a clean error).
    #[test]
    fn accepted_scenes_build_and_step(
        base in 0usize..4,
        subs in prop::collection::vec((any::<Index>(), number()), 1..3),
    ) {
        let (file, text) = &bases()[base];
        let mut s = text.clone();
        for (i, value) in &subs {
            let spans = numbers(&s);
            let (a, b) = spans[i.index(spans.len())];
            s.replace_range(a..b, value);
        }
        if let Some(ls) = load_str(&s, file, &[]).ok().filter(small) {
            let mut sim = ecap_ecs::Simulation::new(ls);
            for _ in 0..2 {
                if sim.step().is_err() {
                    break;
                }
            }
        }
    }
}
