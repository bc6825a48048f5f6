//! Helpers shared by the integration tests.
#![allow(dead_code)]

use ecap_ecs::scene::{LoadedScene, load_str};
use std::path::{Path, PathBuf};

/// Path of a shipped scene.
pub fn scene_path(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(rel)
}

/// Loads a shipped scene with overrides.
pub fn load(rel: &str, overrides: &[(&str, &str)]) -> LoadedScene {
    let p = scene_path(rel);
    let text = std::fs::read_to_string(&p).unwrap();
    let ov: Vec<(String, String)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    load_str(&text, &p.display().to_string(), &ov).unwrap()
}

/// Two runs' states compared particle by particle (by id, which both must list alike): the
/// largest speed of `a`, the largest position difference and the largest velocity difference.
pub fn state_difference(a: &ecap_ecs::run::State, b: &ecap_ecs::run::State) -> (f64, f64, f64) {
    assert_eq!(a.id, b.id);
    let vmax = a.v.iter().map(|v| v.length()).fold(0.0, f64::max);
    let dxmax = (0..a.x.len())
        .map(|i| (a.x[i] - b.x[i]).length())
        .fold(0.0, f64::max);
    let dvmax = (0..a.v.len())
        .map(|i| (a.v[i] - b.v[i]).length())
        .fold(0.0, f64::max);
    (vmax, dxmax, dvmax)
}
