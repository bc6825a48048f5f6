//! Moving boundaries: places every boundary particle at x₀ + displacement of its boundary and
//! gives it the boundary's velocity. A boundary with a speed program (the punch) takes its
//! displacement and velocity from the program at the end of the coming step, t + dt (the
//! program is integrated in closed form, so the stroke has no drift).
//!
//! Only scheduled when a scene has a moving boundary.

use crate::components::BoundaryParticle;
use crate::resources::{Boundaries, SimClock};
use bevy_ecs::prelude::*;

/// Moves boundary particles with their boundary.
pub fn move_boundaries(
    mut q: Query<&mut BoundaryParticle>,
    mut bounds: ResMut<Boundaries>,
    clock: Res<SimClock>,
) {
    let t = clock.t + clock.dt;
    // A boundary at rest that has not moved (a fixed wall) keeps its particles as they are:
    // the die's thousands of wall particles are then read, not rewritten, every step.
    let mut moved = Vec::with_capacity(bounds.0.len());
    for b in bounds.0.iter_mut() {
        let (d0, v0) = (b.displacement, b.velocity);
        match &b.motion {
            Some(m) => {
                b.displacement = m.dir * m.program.displacement(t);
                b.velocity = m.dir * m.program.speed(t);
            }
            None => b.displacement += b.velocity * clock.dt,
        }
        moved.push(b.displacement != d0 || b.velocity != v0);
    }
    for mut p in q.iter_mut() {
        if !moved[p.boundary as usize] {
            continue;
        }
        let info = &bounds.0[p.boundary as usize];
        p.x = p.x0 + info.displacement;
        p.v = info.velocity;
    }
}
