//! What the driver watches at every series sample, for the summary: the quasi-static check
//! (KE/IE after the punch's ramp), the peak punch force, and the particles ever found behind
//! a die wall (the wall-crossing scan).

use super::series::{BodySample, Sample};
use crate::resources::{BlowUp, Bodies, Boundaries};
use crate::setup::Die;
use crate::state::State;
use bevy_ecs::world::World;
use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// The watched quantities so far.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Watch {
    /// End of the punch's speed ramp, s (0 without a punch).
    ramp: f64,
    /// Index of the punch in [`Boundaries`].
    punch: Option<usize>,
    /// Largest KE/IE after the ramp.
    pub max_ke_ie: f64,
    /// KE/IE of the last sample (`None` while IE is 0).
    pub ke_ie: Option<f64>,
    /// Largest |punch force| along its travel, N/m.
    pub peak_punch: f64,
    /// Ids of the particles ever found behind a die wall.
    pub crossed: BTreeSet<u32>,
}

impl Watch {
    /// Watches a run with punch ramp `ramp` (s) and the punch at `punch` in [`Boundaries`].
    pub fn new(ramp: f64, punch: Option<usize>) -> Self {
        Self {
            ramp,
            punch,
            ..Self::default()
        }
    }

    /// Takes one sample: `s` of the state `st` of `world`.
    pub fn observe(&mut self, world: &World, st: &State, s: &Sample) {
        let (ke, ie) = (s.kinetic_energy, s.internal_energy);
        if s.time > self.ramp && ie > 0.0 {
            self.max_ke_ie = self.max_ke_ie.max(ke / ie);
        }
        self.ke_ie = (ie > 0.0).then(|| ke / ie);
        if let Some(k) = self.punch {
            let b = &world.resource::<Boundaries>().0[k];
            let dir = b.motion.as_ref().map_or(DVec2::NEG_Y, |m| m.dir);
            self.peak_punch = self.peak_punch.max(-b.force.dot(dir)).max(b.force.dot(dir));
        }
        if let Some(die) = world.get_resource::<Die>() {
            self.crossed.extend(behind_walls(die, st));
        }
    }
}

impl Watch {
    /// The quasi-static stop: with a punch, a sample after its ramp whose KE/IE exceeds
    /// `bound` (`run.max_ke_ie_ratio`, docs/physics.md §3) is a run whose inertia is no longer
    /// small against the plastic work. The diagnostic names the body with the most kinetic
    /// energy.
    pub fn above_quasi_static(
        &self,
        s: &Sample,
        bound: Option<f64>,
        bodies: &Bodies,
    ) -> Option<BlowUp> {
        let bound = bound?;
        let (ke, ie) = (s.kinetic_energy, s.internal_energy);
        if self.punch.is_none() || s.time <= self.ramp || ie <= 0.0 || ke / ie <= bound {
            return None;
        }
        Some(run_stop(
            s,
            bodies,
            |b| b.kinetic_energy,
            "ke_ie",
            ke / ie,
            format!(
                "kinetic energy {ke:.4e} J/m is {:.3} of the internal energy {ie:.4e} J/m after the \
                 punch's ramp, above run.max_ke_ie_ratio = {bound}: the run is no longer \
                 quasi-static (docs/physics.md §3); lower punch.simulated_speed",
                ke / ie
            ),
        ))
    }
}

/// A stop on a quantity of the whole run rather than of a particle: the sample's step and
/// time, no particle, and the body with the largest `by` of its sample named.
pub fn run_stop(
    s: &Sample,
    bodies: &Bodies,
    by: impl Fn(&BodySample) -> f64,
    quantity: &str,
    value: f64,
    message: String,
) -> BlowUp {
    let body = s
        .bodies
        .iter()
        .enumerate()
        .max_by(|a, b| by(a.1).total_cmp(&by(b.1)))
        .and_then(|(k, _)| bodies.0.get(k))
        .map_or(String::new(), |b| b.name.clone());
    BlowUp {
        step: s.step,
        time: s.time,
        particle: None,
        body,
        quantity: quantity.into(),
        value,
        message,
    }
}

/// Ids of the particles behind a die wall, not beyond the open end of the entry or exit
/// channel (where material that left the die is not "behind" it). In parallel: the nearest
/// wall point of every particle is most of a sample's cost, and the set does not depend on
/// the order.
pub fn behind_walls(die: &Die, st: &State) -> Vec<u32> {
    use rayon::prelude::*;
    (0..st.id.len())
        .into_par_iter()
        .with_min_len(512)
        .filter(|&i| {
            die.0
                .surface(st.x[i])
                .is_some_and(|s| s.distance < 0.0 && !s.open_end)
        })
        .map(|i| st.id[i])
        .collect()
}
