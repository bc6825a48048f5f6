//! Penalty contact with walls and the punch (physics.md §2.6): boundary particles push
//! particles along their normal,
//!
//! aᵢ += Σ_b k c_L,ᵢ² (r₀ − d)/r₀² · w(t) n_b  for −r₀/2 < d = (xᵢ − x_b)·n_b < r₀,
//!
//! with k = `numerics.wall_penalty` (default 0.25), r₀ = `wall_range_over_dx`·dx (default
//! dx/2: a body's surface lies dx/2 beyond its outer particle centres), and a tangential hat
//! weight
//! w(t) = max(0, 1 − |t|/dx) of the offset t along the wall. On a straight wall of particles
//! spaced dx the hat weights sum to one at every tangential position, so the wall is smooth
//! (frictionless, as in the paper) instead of a row of bumps. The reaction on each boundary
//! is accumulated (the punch force).
//!
//! **Decision (penalty law)**: the paper's penalty is of the Lennard-Jones family (19). Its
//! (r₀/d)^12 core makes the penalty's own frequency exceed 2/dt once a particle penetrates
//! about 10 % of r₀ (an explicit step then amplifies the contact), so walls use a linear
//! spring of the same range instead: its frequency √k·c_L/r₀ stays below 2/dt for any
//! penetration (dt = C·h/c_L), and the penetration under ECAP loads (≈ 1 GPa on a dx = 0.25 mm
//! particle) is ~10⁻³ r₀. Particles more than r₀/2 behind a wall particle's surface ignore it,
//! so that at a convex (inner) corner a particle in one channel is not pushed by the extension
//! of the other channel's wall; a particle at a sharp corner of a wall (flagged at set-up)
//! pushes as a point along the line of centres, so its bisector normal does not reach
//! particles that are farther than r₀ from it.
//!
//! References: J.J. Monaghan, J. Comput. Phys. 110 (1994) 399 (repulsive boundary force);
//! the paper's eq. (19) and §2.2 ("penalty function method").

use crate::components::{Acceleration, Damage, Kinematics, Material, Particle};
use crate::particle_table;
use crate::resources::{Boundaries, BoundarySnapshot, NeighborList, SimConfig};
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

/// The linear penalty law shared by walls, body contact and the repulsion of invalid
/// particles: acceleration per unit stiffness (k c_L²) at gap `d` for range `r0`,
/// (r₀ − d)/r₀², zero at and beyond r₀.
#[inline(always)]
pub fn linear_penalty(d: f64, r0: f64) -> f64 {
    if d >= r0 { 0.0 } else { (r0 - d) / (r0 * r0) }
}

/// Adds the wall and punch penalty accelerations; records the reaction per boundary.
pub fn wall_contact(
    mut q: Query<(
        &Kinematics,
        &Particle,
        &Material,
        &Damage,
        &mut Acceleration,
    )>,
    nl: Res<NeighborList>,
    snap: Res<BoundarySnapshot>,
    cfg: Res<SimConfig>,
    mut bounds: ResMut<Boundaries>,
) {
    let Some((kin, part, mat, _dmg, mut acc)) = particle_table!(q) else {
        return;
    };
    let acc = acc.bypass_change_detection();
    let nb = bounds.0.len();
    let r0 = cfg.wall_range;
    let inv_dx = 1.0 / cfg.dx;
    let k_pen = cfg.wall_penalty;
    // Reactions summed per fixed chunk of rows and the chunks in order, so that the reported
    // force has the same bits on any number of threads and in every run (a rayon fold
    // splits where the scheduler does).
    const CHUNK: usize = 512;
    let partial: Vec<Vec<DVec2>> = acc
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, rows)| {
            let mut f = vec![DVec2::ZERO; nb];
            if nl.bcount.is_empty() {
                return f;
            }
            for (k, out) in rows.iter_mut().enumerate() {
                let i = c * CHUNK + k;
                if part[i].fixed {
                    continue;
                }
                let xi = kin[i].x;
                let dcoef = k_pen * mat[i].cl * mat[i].cl;
                for &b in nl.boundary(i) {
                    let b = b as usize;
                    let rel = xi - snap.x[b];
                    let (n, d, wt) = if snap.corner[b] {
                        // A sharp corner pushes as a point.
                        let r = rel.length();
                        if r >= r0 || r == 0.0 {
                            continue;
                        }
                        (rel / r, r, 1.0)
                    } else {
                        let n = snap.n[b];
                        let d = rel.dot(n);
                        if d >= r0 || d < -0.5 * r0 {
                            continue;
                        }
                        let t = (rel - d * n).length();
                        (n, d, 1.0 - t * inv_dx)
                    };
                    if wt <= 0.0 {
                        continue;
                    }
                    let a = dcoef * linear_penalty(d, r0) * wt * n;
                    out.a += a;
                    f[snap.boundary[b] as usize] -= part[i].mass * a;
                }
            }
            f
        })
        .collect();
    let mut forces = vec![DVec2::ZERO; nb];
    for p in partial {
        for (x, y) in forces.iter_mut().zip(p) {
            *x += y;
        }
    }
    for (info, f) in bounds.0.iter_mut().zip(forces) {
        info.force = f;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_penalty_is_repulsive_inside_range_and_zero_beyond() {
        assert_eq!(linear_penalty(1.0, 1.0), 0.0);
        assert_eq!(linear_penalty(1.5, 1.0), 0.0);
        assert!(linear_penalty(0.9, 1.0) > 0.0);
        assert!(linear_penalty(0.5, 1.0) > linear_penalty(0.9, 1.0));
        assert!((linear_penalty(-0.2, 1.0) - 1.2).abs() < 1e-15);
    }
}
