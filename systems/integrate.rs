//! Leap-frog integration (paper §2.2, docs/physics.md §2.8) in its kick–drift form:
//!
//! v^{n+½} = v^{n−½} + a^n dt,  x^{n+1} = x^n + v^{n+½} dt,  e^{n+1} = e^n + ė^n dt,
//!
//! and, at the start of the next step (density and constitutive systems), ρ and τ advance
//! over the same drift with rates evaluated from v^{n+½}. The stress is a state variable fed
//! by the velocity, so it must see the velocity after the kick: updating it with the rate of
//! the velocity before the kick makes the (v, τ) pair a forward-Euler oscillator, which grows
//! by √(1 + ω²dt²) per step and blows up the high-frequency modes (seen on the oscillating
//! plate). Fixed (clamped) particles keep zero velocity. The clock advances by dt.
//!
//! Reference: J.J. Monaghan, Rep. Prog. Phys. 68 (2005) 1703, §7.

use crate::components::{Acceleration, Damage, Energy, Kinematics, Particle};
use crate::particle_table;
use crate::resources::{ContactWork, SimClock};
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

/// Advances positions, velocities and energies by one step.
pub fn integrate(
    mut q: Query<(
        &Particle,
        &Acceleration,
        &Damage,
        &mut Kinematics,
        &mut Energy,
    )>,
    mut clock: ResMut<SimClock>,
    mut contact: Option<ResMut<ContactWork>>,
) {
    let dt = clock.dt;
    if let Some((part, acc, dmg, mut kin, mut en)) = particle_table!(q) {
        let kin = kin.bypass_change_detection();
        let en = en.bypass_change_detection();
        kin.par_iter_mut()
            .zip(en.par_iter_mut())
            .enumerate()
            .for_each(|(i, (k, e))| {
                if part[i].fixed {
                    k.v = DVec2::ZERO;
                } else {
                    k.v += acc[i].a * dt;
                    k.x += k.v * dt;
                }
                if dmg[i].valid {
                    e.e += e.de * dt;
                }
            });
        // The contacts' share of this kick's change of kinetic energy, with the kick's mean
        // velocity v̄ = v^{n+½} − ½a dt (see [`ContactWork`]).
        if let Some(w) = contact.as_deref_mut() {
            let n = kin.len();
            w.power = if w.accel.len() == n {
                let ca = &w.accel;
                let moved = crate::systems::ordered_sum(n, |i| {
                    part[i].mass * ca[i].dot(kin[i].v - 0.5 * dt * acc[i].a)
                });
                w.boundary_power - moved
            } else {
                0.0
            };
            w.accel.fill(DVec2::ZERO);
            w.boundary_power = 0.0;
        }
    }
    clock.t += dt;
    clock.step += 1;
}
