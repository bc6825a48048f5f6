//! Repulsion between invalid (failed) particles and valid material, the paper's eq. (19) in
//! role: invalid particles leave every SPH sum and only push valid neighbours away.
//!
//! aᵢ = max(k c_L,ᵢ² (r₀ − r)/dx² − 2ζ (√k c_L,ᵢ/dx) vᵢⱼ·n̂, 0) n̂  for r = |xᵢⱼ| < r₀,
//! xᵢⱼ = xᵢ − xⱼ, n̂ = xᵢⱼ/r,
//!
//! with i valid (any body), j invalid, r₀ = r₀,ⱼ and k = `numerics.wall_penalty`: the bounded
//! linear penalty of the walls and of body contact.
//!
//! The decisions, each measured in `docs/decisions/0014-debris-repulsion.md`
//! (docs/physics.md §2.6):
//!
//! - **Contact distance of fresh debris**: r₀,ⱼ = min(dx, distance from j to its nearest
//!   particle when it failed), set by [`crate::systems::damage`]. In a sheared, disordered
//!   band neighbours sit at 0.6–0.9 dx; with r₀ = dx the spring between a new debris particle
//!   and them would be born compressed and release energy that was never stored. The stiffness
//!   stays k c_L²/dx² (the wall's at r₀ = dx) when r₀ is shorter: a law (r₀ − r)/r₀² stiffens
//!   as 1/r₀² and pushes ω dt past the leap-frog limit.
//! - **Force law**: the paper's (19) is a Lennard-Jones force D̃[(r₀/r)^12 − (r₀/r)^4]xᵢⱼ/r²
//!   with r₀ = 2 particle diameters and D̃ = (max speed of the invalid particles)². At r₀ = 2dx
//!   the lattice neighbours of a failed particle sit at r₀/2, where the push is ≈ 4080 D̃/dx,
//!   and the r^−12 core exceeds the explicit step's stability wherever debris is squeezed
//!   below 0.8 r₀. The linear law has the same range and role, is stable at any overlap (its
//!   frequency √k c_L/r₀ stays below 2/dt) and conserves momentum with the reaction below.
//! - **Reaction on the debris**: the invalid particle j receives the opposite force,
//!   aⱼ −= (mᵢ/mⱼ) fᵢⱼ, so the pair conserves momentum and debris cannot fly through valid
//!   material: it is stopped by the material it hits instead of pushing a channel through it.
//!   The paper applies (19) to the valid particle and accepts that invalid particles do not
//!   conserve momentum; with the reaction, a debris particle is a rigid ball of radius r₀/2 for
//!   the material, which is what "no overlap between invalid particles and other particles"
//!   (paper §2.2) asks for.
//! - **Debris–debris force**: invalid particles also repel each other, with the same law at
//!   the reduced mass, Fᵢⱼ = μᵢⱼ k min(c_L,i, c_L,j)² (r₀ − r)/r₀² · xᵢⱼ/r (the body-contact
//!   form of [`crate::systems::body_contact`]), so Fᵢⱼ = −Fⱼᵢ. At r₀ = dx the lattice
//!   neighbours of a fresh crack sit at r = r₀ and feel nothing, so nothing is blasted apart;
//!   what the force stops is debris sinking into debris, which would leave the valid
//!   neighbours of a compacting failed patch without support, to fail in turn.
//! - **Debris dissipation**, `numerics.debris_damping` ζ, default 1: every contact of an
//!   invalid particle also has a dashpot along its normal, −2ζω (vᵢⱼ·n̂), ω = √k c_L/dx the
//!   spring's angular frequency, and the total push is never negative (no cohesion). The
//!   paper's repulsion is elastic, so debris would keep every bit of energy a contact gives it;
//!   fragments of a crushed ductile metal do not rebound elastically. With ζ = 1 a
//!   debris–debris contact lets go at ωt = 2 with a restitution coefficient e⁻² = 0.135
//!   (tested), and debris on valid material is damped more (ζ√(1 + mᵢ/mⱼ) for the pair). The
//!   dashpot's rate 2ζω dt ≈ 0.4 stays far inside the leap-frog limit. ζ = 0 gives the elastic
//!   law bit for bit.
//!
//! Pairs: the neighbour list keeps, beside the SPH and contact lists, the repulsion candidates
//! within [`range`] + skin (`NeighborList::{dstart, didx}`): every other particle, valid or
//! not, so that a failure needs no new lists; a valid particle takes its invalid candidates,
//! an invalid one all of them, and only the rows marked `NeighborList::near_debris` are
//! visited (see `docs/decisions/0009-contact-on-the-rows-that-can-act.md`). Each particle then
//! gathers its own acceleration, the reactions included, with no write to a neighbour.
//!
//! References: J.J. Monaghan, J. Comput. Phys. 110 (1994) 399 (repulsive boundary force);
//! the paper's eq. (19) and §2.2.

use crate::components::{Acceleration, Damage, Kinematics, Material, Particle};
use crate::particle_table;
use crate::resources::{ContactWork, NeighborList, SimConfig};
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

/// r₀ / dx. The paper sets the cut-off of (19) at "2 times the particle diameter" (2 dx);
/// that puts the lattice neighbours of a particle that has just failed at r₀/2, deep in the
/// (r₀/r)^12 core, where the push throws them out at tens of times the debris speed. With
/// r₀ = dx (Monaghan 1994: zero force at the particle spacing) the repulsion only stops debris
/// from closing in below one spacing (see `docs/decisions/0014-debris-repulsion.md`).
pub const R0_OVER_DX: f64 = 1.0;

/// The largest contact distance of the repulsion, m: r₀ = `R0_OVER_DX`·dx (a fresh debris
/// particle's own r₀ is at most this).
pub fn range(dx: f64) -> f64 {
    R0_OVER_DX * dx
}

/// Adds the repulsion (19) of invalid particles to valid particles, and its reaction to the
/// invalid ones.
pub fn repulsion(
    mut q: Query<(
        &Kinematics,
        &Particle,
        &Material,
        &Damage,
        &mut Acceleration,
    )>,
    cfg: Res<SimConfig>,
    nl: Res<NeighborList>,
    mut work: Option<ResMut<ContactWork>>,
) {
    let Some((kin, part, mat, dmg, mut acc)) = particle_table!(q) else {
        return;
    };
    if dmg.iter().all(|d| d.valid) {
        return;
    }
    let acc = acc.bypass_change_detection();
    let r0 = range(cfg.dx);
    let k = cfg.wall_penalty;

    // Acceleration of a valid particle with wave speed `cl` at xᵢⱼ, moving at vᵢⱼ relative
    // to an invalid one whose contact distance is `r0`.
    let dx2 = cfg.dx * cfg.dx;
    // 2ζω / c_L with ω = √k c_L/dx, the spring's angular frequency.
    let damp = 2.0 * cfg.debris_damping * k.sqrt() / cfg.dx;
    // `apart`: the direction of xᵢⱼ for coincident points, which have none of their own;
    // the two particles of a pair must be given opposite ones (see the debris–debris loop).
    let pair = |xij: DVec2, vij: DVec2, cl: f64, r0: f64, apart: DVec2| -> Option<DVec2> {
        let r2 = xij.length_squared();
        if r2 >= r0 * r0 {
            return None;
        }
        let r = r2.sqrt();
        let dir = if r > 0.0 { xij / r } else { apart };
        // Stiffness k c_L²/dx² whatever r₀: a shorter contact distance must not make the
        // spring stiffer (ω dt would approach the leap-frog limit 2 at r₀ ≈ 0.3 dx). The
        // dashpot acts along the normal; the total never pulls (no cohesion).
        let push = k * cl * cl * (r0 - r) / dx2 - damp * cl * vij.dot(dir);
        Some(push.max(0.0) * dir)
    };
    // r₀ of debris row j (dx unless it failed closer than dx to a neighbour).
    let r0_of = |j: usize| {
        let r = dmg[j].debris_r0;
        if r > 0.0 { r.min(r0) } else { r0 }
    };
    // Candidates from the neighbour list: every particle within the range plus the skin,
    // of which a valid particle takes the invalid ones and an invalid particle all; only the
    // rows marked `near_debris` (invalid, or with an invalid candidate) are visited. A
    // particle that failed in this step's damage system is in them at once; its contact
    // distance is its nearest spacing at this step's positions, so it exerts no force yet.
    if nl.dstart.len() != kin.len() + 1 || nl.near_debris.len() != kin.len() {
        return;
    }
    // Each particle gathers its own acceleration: the push on a valid particle; on an
    // invalid one the reactions of the valid particles it pushes (aⱼ −= (mᵢ/mⱼ) fᵢⱼ, the
    // same fᵢⱼ bit for bit) and the debris–debris force with the reduced mass.
    let push = |i: usize| -> DVec2 {
        if !nl.near_debris[i] || part[i].fixed {
            return DVec2::ZERO;
        }
        let row = nl.debris(i);
        let (xi, vi) = (kin[i].x, kin[i].v);
        let mut a = DVec2::ZERO;
        if dmg[i].valid {
            for &j in row {
                let j = j as usize;
                if dmg[j].valid {
                    continue;
                }
                // The reaction below evaluates the same xᵢⱼ (valid minus invalid), so one
                // fixed direction for coincident points is antisymmetric already.
                if let Some(f) = pair(xi - kin[j].x, vi - kin[j].v, mat[i].cl, r0_of(j), DVec2::X) {
                    a += f;
                }
            }
        } else {
            let mi = part[i].mass;
            for &j in row {
                let j = j as usize;
                if dmg[j].valid {
                    if part[j].fixed {
                        continue;
                    }
                    if let Some(f) =
                        pair(kin[j].x - xi, kin[j].v - vi, mat[j].cl, r0_of(i), DVec2::X)
                    {
                        a -= (part[j].mass / mi) * f;
                    }
                } else {
                    let cl = mat[i].cl.min(mat[j].cl);
                    // Each of the pair evaluates its own xᵢⱼ: coincident debris is pushed
                    // apart along ±x by row order. One direction for both would push them
                    // together along +x, the force never relaxing while they coincide, and a
                    // coincident clump would accelerate as one.
                    let apart = if i < j { DVec2::X } else { -DVec2::X };
                    let r0 = r0_of(i).min(r0_of(j));
                    if let Some(f) = pair(xi - kin[j].x, vi - kin[j].v, cl, r0, apart) {
                        let mj = part[j].mass;
                        a += (mj / (mi + mj)) * f;
                    }
                }
            }
        }
        a
    };
    // Each row's push also into the contacts' acceleration, whose work the kick books
    // ([`ContactWork`]).
    let mut spare = Vec::new();
    let ca = ContactWork::rows_of(work.as_deref_mut(), &mut spare, kin.len());
    acc.par_iter_mut()
        .zip(ca.par_iter_mut())
        .enumerate()
        .for_each(|(i, (out, ca))| {
            let a = push(i);
            out.a += a;
            *ca += a;
        });
}
