//! The physics systems, one per file, in pipeline order (see [`crate::schedule::SphSet`]).

pub mod body_contact;
pub mod bonded;
pub mod boundaries;
pub mod constitutive;
pub mod damage;
pub mod damage_state;
pub mod density;
pub mod diagnostics;
pub mod integrate;
pub mod lanes;
pub mod momentum;
pub mod neighbors;
pub mod reorder;
pub mod repulsion;
pub mod strain_rate;
pub mod time_step;
pub mod wall_contact;
pub mod wall_guard;
