#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod components;
pub mod cracks;
pub mod die;
pub mod error;
pub mod export;
pub mod kernel;
pub mod lanes;
pub mod materials;
pub mod measure;
pub mod progress;
pub mod render;
pub mod resources;
pub mod run;
pub mod scene;
pub mod schedule;
pub mod setup;
pub mod shipped;
pub mod state;
pub mod study;
mod table;
pub mod vtk;

#[path = "../systems/mod.rs"]
pub mod systems;

pub use run::{RunOptions, Simulation};
pub use scene::{LoadedScene, Scene, SceneError};
pub use schedule::SphSet;
