//! The physics systems, one per file, in pipeline order (see [`crate::schedule::SphSet`]).

pub mod body_contact;
pub mod bonded;
pub mod boundaries;
pub mod constitutive;
pub mod damage;
pub mod damage_state;
pub mod density;
pub mod diagnostics;
pub mod ghost;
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

/// Σ `f(i)` over the rows `0..n`, summed per fixed chunk of rows and the chunks in order, so
/// that a reported total has the same bits on any number of threads (a rayon sum splits where
/// the scheduler does).
pub fn ordered_sum(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    use rayon::prelude::*;
    const CHUNK: usize = 512;
    let parts: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(n)).map(&f).sum())
        .collect();
    parts.into_iter().sum()
}
