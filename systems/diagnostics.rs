//! Blow-up detection after each step: a non-finite position, velocity, density or stress, a
//! density outside (0.2, 5)·ρ₀, a valid particle leaving the domain, or any particle (debris
//! too) moving faster than its material's longitudinal wave speed c_L stops the run with a
//! diagnostic naming the step, time, particle, body and quantity.
//!
//! **Decision (speed limit)**: nothing in these runs moves near c_L (ECAP punches at
//! 10–20 m/s; debris leaves the exit at tens of m/s; the flyer plate hits at 10 m/s), so a
//! particle faster than c_L is a blown-up solution (docs/physics.md §2.8). Debris may leave
//! the domain, so without this check a runaway debris particle would fly on while the lists
//! are rebuilt every step over an ever larger box, and the run would go on for hours instead
//! of stopping with its reason (see `docs/decisions/0014-debris-repulsion.md`).

use crate::components::{Damage, Density, Kinematics, Material, Particle, Stress};
use crate::particle_table;
use crate::resources::{BlowUp, Bodies, Domain, SimClock, SimError};
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// Checks every particle; the first problem found is recorded in [`SimError`].
pub fn diagnostics(
    mut q: Query<(
        &Kinematics,
        &Density,
        &Stress,
        &Particle,
        &Material,
        &Damage,
    )>,
    clock: Res<SimClock>,
    bodies: Res<Bodies>,
    domain: Res<Domain>,
    mut err: ResMut<SimError>,
) {
    if err.0.is_some() {
        return;
    }
    let Some((kin, den, st, part, mat, dmg)) = particle_table!(q) else {
        return;
    };
    // The first bad row, as the minimum over the bad rows (a plain reduction): criterion
    // `system/diagnostics` 93 µs with rayon's `find_first`, 68 µs with a minimum over all
    // rows; nothing is found on every step but the last.
    let bad = (0..kin.len())
        .into_par_iter()
        .with_min_len(1024)
        .filter(|&i| {
            let k = &kin[i];
            !(k.x.is_finite()
                && k.v.is_finite()
                && den[i].rho.is_finite()
                && st[i].tau.iter().all(|t| t.is_finite()))
                || k.v.length_squared() > mat[i].cl * mat[i].cl
                || (dmg[i].valid
                    && (den[i].rho < 0.2 * mat[i].rho0
                        || den[i].rho > 5.0 * mat[i].rho0
                        || k.x.x < domain.min.x
                        || k.x.y < domain.min.y
                        || k.x.x > domain.max.x
                        || k.x.y > domain.max.y))
        })
        .min();
    if let Some(i) = bad {
        let k = &kin[i];
        let (quantity, value, message) = if !k.x.is_finite() {
            ("x", k.x.x + k.x.y, "position is not finite".to_string())
        } else if !k.v.is_finite() {
            ("v", k.v.x + k.v.y, "velocity is not finite".to_string())
        } else if !den[i].rho.is_finite() {
            ("rho", den[i].rho, "density is not finite".to_string())
        } else if !st[i].tau.iter().all(|t| t.is_finite()) {
            ("tau", st[i].seq, "stress is not finite".to_string())
        } else if k.v.length_squared() > mat[i].cl * mat[i].cl {
            (
                "v",
                k.v.length(),
                format!(
                    "speed {:.4e} m/s exceeds the longitudinal wave speed c_L = {:.4e} m/s of its material{}",
                    k.v.length(),
                    mat[i].cl,
                    if dmg[i].valid {
                        ""
                    } else {
                        " (an invalid particle)"
                    }
                ),
            )
        } else if den[i].rho < 0.2 * mat[i].rho0 || den[i].rho > 5.0 * mat[i].rho0 {
            (
                "rho",
                den[i].rho,
                format!("density left (0.2, 5)·ρ₀ = {} kg/m³", mat[i].rho0),
            )
        } else {
            (
                "x",
                k.x.length(),
                format!(
                    "particle left the domain [{:.4}, {:.4}]×[{:.4}, {:.4}] m at ({:.5}, {:.5})",
                    domain.min.x, domain.max.x, domain.min.y, domain.max.y, k.x.x, k.x.y
                ),
            )
        };
        err.0 = Some(BlowUp {
            step: clock.step,
            time: clock.t,
            particle: Some(part[i].id),
            body: bodies.0[part[i].body as usize].name.clone(),
            quantity: quantity.into(),
            value,
            message,
        });
    }
}
