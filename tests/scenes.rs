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
