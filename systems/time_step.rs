//! Time step: dt = C·h / maxᵢ(c_L,i + |vᵢ|), docs/physics.md §2.8, with the longitudinal wave
//! speed c_L = √((K + 4G/3)/ρ₀) rather than the bulk speed c₀, and a force criterion
//! dt ≤ 0.25·√(h/|a|max) (Monaghan 1992).
//!
//! Valid and invalid (debris) particles both enter the maxima; fixed particles do not.
//!
//! A step that falls below `dt_collapse_fraction` of the first step's dt stops the run with
//! a diagnostic naming the particle that set it.
//!
//! References: J.J. Monaghan, Annu. Rev. Astron. Astrophys. 30 (1992) 543;
//! J.P. Gray, J.J. Monaghan, R.P. Swift, CMAME 190 (2001) 6641.

use crate::components::{Acceleration, Kinematics, Material, Particle};
use crate::particle_table;
use crate::resources::{BlowUp, Bodies, SimClock, SimConfig, SimError};
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// Sets `SimClock::dt` for the coming step.
pub fn time_step(
    mut q: Query<(&Kinematics, &Acceleration, &Material, &Particle)>,
    cfg: Res<SimConfig>,
    mut clock: ResMut<SimClock>,
    bodies: Res<Bodies>,
    mut err: ResMut<SimError>,
) {
    let Some((kin, acc, mat, part)) = particle_table!(q) else {
        return;
    };
    clock.dt_prev = clock.dt;
    let h = cfg.kernel.h;
    // The largest signal speed c_L + |v| and acceleration² over moving valid particles, with
    // their rows (one square root per particle, no division: dt follows from the maxima).
    let ((smax, si), (a2max, ai)) = (0..kin.len())
        .into_par_iter()
        .with_min_len(1024)
        .map(|i| {
            // Debris (invalid particles) counts too: it moves under wall, repulsion and
            // debris contact, and its speed and acceleration must be resolved as well.
            if part[i].fixed {
                return ((0.0, usize::MAX), (0.0, usize::MAX));
            }
            let s = mat[i].cl + kin[i].v.length();
            let a2 = acc[i].a.length_squared();
            // NaN ranks as the worst, so a blown-up particle is the one reported.
            let s = if s.is_nan() { f64::INFINITY } else { s };
            let a2 = if a2.is_nan() { f64::INFINITY } else { a2 };
            ((s, i), (a2, i))
        })
        .reduce(
            || ((0.0, usize::MAX), (0.0, usize::MAX)),
            |a, b| {
                (
                    if b.0.0 > a.0.0 { b.0 } else { a.0 },
                    if b.1.0 > a.1.0 { b.1 } else { a.1 },
                )
            },
        );
    let dt_cfl = if smax > 0.0 {
        cfg.cfl * h / smax
    } else {
        f64::INFINITY
    };
    let dt_force = if a2max > 0.0 {
        0.25 * (h / a2max.sqrt()).sqrt()
    } else {
        f64::INFINITY
    };
    let (dt, who) = if dt_force < dt_cfl {
        (dt_force, ai)
    } else {
        (dt_cfl, si)
    };
    if !dt.is_finite() {
        // Nothing moves (all fixed or invalid): keep the previous step.
        if clock.dt <= 0.0 {
            clock.dt = cfg.cfl * h / 1.0;
        }
        return;
    }
    if clock.step == 0 {
        clock.dt_first = dt;
    }
    if dt < cfg.dt_collapse_fraction * clock.dt_first && err.0.is_none() {
        err.0 = Some(BlowUp {
            step: clock.step,
            time: clock.t,
            particle: Some(part[who].id),
            body: bodies.0[part[who].body as usize].name.clone(),
            quantity: "dt".into(),
            value: dt,
            message: format!(
                "time step collapsed to {:.3e} s ({:.1e} of the first step's {:.3e} s); |v| = {:.3e} m/s, |a| = {:.3e} m/s²",
                dt,
                dt / clock.dt_first,
                clock.dt_first,
                kin[who].v.length(),
                acc[who].a.length()
            ),
        });
    }
    clock.dt = dt;
}
