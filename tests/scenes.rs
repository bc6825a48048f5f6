//! Every scene under `scenes/` loads and steps a few steps (as PySPH runs each example once);
//! `scenes/studies/` holds study files, checked in `tests/study.rs`.

mod common;

use ecap_ecs::Simulation;
use std::path::Path;

fn ron_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n == "studies") {
                continue;
            }
            ron_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "ron") {
            out.push(p);
        }
    }
}

#[test]
fn every_scene_loads_and_steps() {
    let mut files = Vec::new();
    ron_files(&common::scene_path(""), &mut files);
    assert!(files.len() >= 2, "found {files:?}");
    for f in files {
        let ls = ecap_ecs::scene::load_file(&f).unwrap_or_else(|e| panic!("{e}"));
        let mut sim = Simulation::new(ls);
        for _ in 0..3 {
            sim.step()
                .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        }
        assert_eq!(sim.clock().step, 3);
        assert!(sim.clock().t > 0.0);
    }
}

/// A shipped scene's name resolves to the shipped scene from any directory, also from one that
/// holds a directory of that name (the output of an earlier `--out fe_can`): only an existing
/// file is read as a scene.
#[test]
fn shipped_name_resolves_past_a_directory_of_that_name() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("fe_can")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ecap-ecs"))
        .args(["schedule", "fe_can"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("bonded_forces") && text.contains("damage"),
        "{text}"
    );
}

/// The message of a shipped scene refused with `overrides`.
fn refused(rel: &str, overrides: &[(&str, &str)]) -> String {
    let p = common::scene_path(rel);
    let text = std::fs::read_to_string(&p).unwrap();
    let ov: Vec<(String, String)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    match ecap_ecs::scene::load_str(&text, rel, &ov) {
        Ok(_) => panic!("{rel} {overrides:?} was accepted"),
        Err(e) => e.to_string(),
    }
}

fn assert_has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "{msg:?} should contain {p:?}");
    }
    assert!(msg.contains(" (after --set):"), "{msg}");
}

/// Geometric nonsense is refused before a run, naming the field, the value and what is
/// allowed: bodies overlapping each other, a wall or the die; dx too coarse for the channel
/// or for a can's wall; a punch outside the die or with nothing to press; zero and negative
/// sizes and moduli.
#[test]
fn geometric_nonsense_is_refused() {
    // The core pushed into the can's left wall.
    let m = refused(
        "fe_can.ron",
        &[("bodies.core.shape.Rectangle.min", "[-0.0095, -0.0095]")],
    );
    assert_has(
        &m,
        &["bodies.0.shape", "do not overlap", "inside body `can`"],
    );
    // The billet half outside the entry channel, in the die's steel.
    let m = refused(
        "mg_bare.ron",
        &[("bodies.billet.shape.Rectangle.min", "[-0.012, -0.010]")],
    );
    assert_has(&m, &["bodies.0.shape", "inside the die's channel"]);
    // The flyer across its wall.
    let m = refused(
        "verification/flyer.ron",
        &[("bodies.flyer.shape.Rectangle.min", "[-0.001, -0.015]")],
    );
    assert_has(
        &m,
        &["boundaries.0.segments.0", "clear of the bodies", "`flyer`"],
    );
    // Fewer than four particles across the channel.
    let m = refused("mg_bare.ron", &[("numerics.dx", "0.003")]);
    assert_has(
        &m,
        &[
            "numerics.dx = 0.003",
            "channel_width/4 = 0.0025",
            "four particles",
        ],
    );
    // No particle across a can wall 0.1 mm thick at dx = 0.25 mm.
    let m = refused(
        "fe_can.ron",
        &[(
            "bodies.can.shape.RectangleWithHole.hole.min",
            "[-0.0099, -0.0095]",
        )],
    );
    assert_has(&m, &["bodies.1.shape.hole", "left wall", "holds none"]);
    // The billet sticks out of a shortened die: the punch would start outside it.
    let m = refused("mg_bare.ron", &[("die.entry_length", "0.035")]);
    assert_has(&m, &["punch = starting at y = ", "inside the die"]);
    // The billet in the exit channel: nothing under the punch.
    let m = refused(
        "mg_bare.ron",
        &[
            ("bodies.billet.shape.Rectangle.min", "[0.005, -0.009]"),
            ("bodies.billet.shape.Rectangle.max", "[0.04, -0.001]"),
            ("probes", "null"),
        ],
    );
    assert_has(&m, &["punch", "a body in the die's entry channel"]);
    // A stroke past the outer corner.
    let m = refused("mg_bare.ron", &[("punch.stroke", "0.06")]);
    assert_has(&m, &["punch.stroke = 0.06", "above the die's outer corner"]);
    // Zero and negative sizes and moduli.
    let m = refused(
        "mg_bare.ron",
        &[("bodies.billet.shape.Rectangle.max", "[-0.010, 0.04]")],
    );
    assert_has(&m, &["bodies.0.shape", "min < max"]);
    let m = refused("mg_bare.ron", &[("die.channel_width", "-0.01")]);
    assert_has(&m, &["die.channel_width = -0.01", "> 0"]);
    let m = refused(
        "verification/flyer.ron",
        &[("materials.steel.Custom.youngs_modulus", "0")],
    );
    assert_has(&m, &["materials.steel.youngs_modulus = 0", "> 0 (Pa)"]);
    let m = refused(
        "verification/flyer.ron",
        &[("materials.steel.Custom.density", "-7850")],
    );
    assert_has(&m, &["materials.steel.density = -7850", "> 0 (kg/m³)"]);
}

/// A damage law without its constants is refused with the material's field and line.
#[test]
fn damage_criterion_without_constants_is_refused() {
    let p = common::scene_path("verification/flyer.ron");
    let text = std::fs::read_to_string(&p).unwrap().replace(
        "poisson_ratio: 0.3,",
        "poisson_ratio: 0.3,\n            damage: DamageLaw(criterion: JohnsonCook),",
    );
    let e = ecap_ecs::scene::load_str(&text, "flyer.ron", &[])
        .unwrap_err()
        .to_string();
    let line = text
        .lines()
        .position(|l| l.contains("poisson_ratio: 0.3"))
        .unwrap();
    assert!(
        e.starts_with(&format!(
            "flyer.ron:{}: materials.steel.damage.d1 = 0 with d2 = 0:",
            line + 2
        )),
        "{e}"
    );
    let cl = text.replace(
        "DamageLaw(criterion: JohnsonCook)",
        "DamageLaw(criterion: CockcroftLatham(c: 0.0))",
    );
    let e = ecap_ecs::scene::load_str(&cl, "flyer.ron", &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("materials.steel.damage.criterion.CockcroftLatham.c = 0"),
        "{e}"
    );
}
