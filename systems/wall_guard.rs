//! Impenetrable die walls: after the drift, a particle found behind a die wall surface is put
//! back on the surface and loses its velocity into the wall,
//!
//! xᵢ ← q (+10⁻⁶ dx n),  vᵢ ← vᵢ − min(0, vᵢ·n) n,
//!
//! with q the nearest surface point and n the surface normal into the channel
//! ([`crate::die::DieGeometry::surface`]). Every correction is counted in [`WallGuard`] and
//! reported in `summary.json` (`wall_guard`), so a run shows how often the penalty alone
//! (systems/wall_contact.rs) would have let a particle through (docs/physics.md §2.6).
//!
//! **Decision**: the wall penalty is a spring of range r₀ = dx/2 whose particles ignore
//! material more than r₀/2 behind them (so that the wall of one channel does not reach into
//! the other at the inner corner), so a particle driven hard enough could pass. A rigid die
//! is impenetrable, so the guard enforces it as a constraint (the particle-reflection wall of
//! SPH and DEM codes) instead of stiffening the penalty for everyone, which would shorten the
//! time step. It is a safety net: in the shipped paper-resolution runs it never acts.
//! Debris that flies out of a channel's open end is not behind a wall, and `wall_crossings`
//! does not count it (see [`crate::die::SurfacePoint::open_end`]).
//!
//! Cost: only particles that lie behind a listed die particle's own surface within one
//! spacing are tested against the exact surface (a handful per step at most).

use crate::components::{Kinematics, Particle};
use crate::particle_table;
use crate::resources::{Boundaries, BoundarySnapshot, NeighborList, SimClock, SimConfig};
use crate::setup::Die;
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

/// What the guard did so far.
#[derive(Resource, Clone, Debug, Default)]
pub struct WallGuard {
    /// Corrections (particle-steps put back on the surface).
    pub corrections: u64,
    /// Distinct particles ever corrected (ids).
    pub particles: std::collections::BTreeSet<u32>,
    /// Deepest penetration corrected, m.
    pub max_depth: f64,
    /// The first correction: (step, time, particle id, depth).
    pub first: Option<(u64, f64, u32, f64)>,
}

/// Puts particles found behind a die wall back on its surface.
#[expect(
    clippy::too_many_arguments,
    reason = "a system's parameters are its data"
)]
pub fn wall_guard(
    mut q: Query<(&Particle, &mut Kinematics)>,
    die: Option<Res<Die>>,
    nl: Res<NeighborList>,
    snap: Res<BoundarySnapshot>,
    bounds: Res<Boundaries>,
    cfg: Res<SimConfig>,
    clock: Res<SimClock>,
    mut guard: ResMut<WallGuard>,
) {
    let Some(die) = die else {
        return;
    };
    let Some(die_idx) = bounds.0.iter().position(|b| b.name == "die") else {
        return;
    };
    let Some((part, mut kin)) = particle_table!(q) else {
        return;
    };
    if nl.bcount.len() != part.len() || nl.near_wall.len() != part.len() {
        return;
    }
    let kin = kin.bypass_change_detection();
    let dx = cfg.dx;
    let geo = &die.0;
    let hits: Vec<(usize, f64)> = kin
        .par_iter_mut()
        .enumerate()
        .filter_map(|(i, k)| {
            // Only rows with a boundary particle within one spacing plus the skin at the
            // build can be behind a die particle within one spacing now.
            if part[i].fixed || !nl.near_wall[i] {
                return None;
            }
            // Cheap test: behind the surface of a listed die particle within one spacing.
            let behind = nl.boundary(i).iter().any(|&b| {
                let b = b as usize;
                let rel = k.x - snap.x[b];
                snap.boundary[b] as usize == die_idx
                    && rel.length_squared() < dx * dx
                    && rel.dot(snap.n[b]) < 0.0
            });
            if !behind {
                return None;
            }
            let s = geo.surface(k.x)?;
            if s.distance >= 0.0 || s.open_end || s.normal == DVec2::ZERO {
                return None;
            }
            // On the surface, a millionth of a spacing inside.
            k.x = s.point + 1e-6 * dx * s.normal;
            let vn = k.v.dot(s.normal);
            if vn < 0.0 {
                k.v -= vn * s.normal;
            }
            Some((i, -s.distance))
        })
        .collect();
    for (i, depth) in hits {
        guard.corrections += 1;
        guard.particles.insert(part[i].id);
        guard.max_depth = guard.max_depth.max(depth);
        if guard.first.is_none() {
            guard.first = Some((clock.step, clock.t, part[i].id, depth));
        }
    }
}
