//! Penalty contact with walls and the punch (docs/physics.md §2.6): boundary particles push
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
//! **Wall friction** (`numerics.wall_friction` µ > 0; the paper's walls are frictionless): each
//! contact also pushes against the particle's sliding velocity relative to the wall particle,
//! v_t = vᵢ − v_b − ((vᵢ − v_b)·n) n, with Coulomb's µ times the contact's normal
//! acceleration a_n,
//!
//! aᵢ −= min(µ a_n, w(t) |v_t| / (2 dt)) v_t/|v_t|,
//!
//! the cap being a regularised stick: friction alone at most halves the sliding speed in a
//! step instead of reversing it (the hat weights of one wall sum to one, so a particle on a
//! flat wall is capped at |v_t|/(2 dt) in all). The friction's reaction goes into the
//! boundary's force like the normal one (the punch force then includes the friction on its
//! face). The heat it makes, Σ mᵢ a_f·(vᵢ − v_b), is not added to any particle's internal
//! energy: it goes to [`FrictionHeat`], which the energy audit integrates. With µ = 0 the
//! frictionless loop runs: the same bits as a scene without the option.
//!
//! References: J.J. Monaghan, J. Comput. Phys. 110 (1994) 399 (repulsive boundary force);
//! the paper's eq. (19) and §2.2 ("penalty function method").

use crate::components::{Acceleration, Damage, Kinematics, Material, Particle};
use crate::particle_table;
use crate::resources::{
    Boundaries, BoundarySnapshot, ContactWork, FrictionHeat, NeighborList, SimClock, SimConfig,
};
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

/// The regularised Coulomb friction shared by wall and body contact: the part of `vrel`
/// across the unit normal `n`, v_t, opposed with min(µ·`normal`, `stick`·|v_t|) along
/// v_t/|v_t| (the value to subtract; zero without sliding). `normal` is the contact's normal
/// force or acceleration, `stick` the same per unit sliding speed that at most halves the
/// sliding in a step. Odd in (n, vrel) together, so a pair's two sides cancel bit for bit.
#[inline(always)]
pub fn coulomb_friction(n: DVec2, normal: f64, vrel: DVec2, mu: f64, stick: f64) -> DVec2 {
    let vt = vrel - vrel.dot(n) * n;
    let s = vt.length();
    if s == 0.0 {
        return DVec2::ZERO;
    }
    vt * ((mu * normal).min(stick * s) / s)
}

/// Adds the wall and punch penalty accelerations; records the reaction per boundary.
#[expect(clippy::too_many_arguments, reason = "a system's parameters")]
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
    clock: Res<SimClock>,
    mut bounds: ResMut<Boundaries>,
    mut heat: ResMut<FrictionHeat>,
    mut work: Option<ResMut<ContactWork>>,
) {
    let Some((kin, part, mat, _dmg, mut acc)) = particle_table!(q) else {
        return;
    };
    let acc = acc.bypass_change_detection();
    let law = Law {
        r0: cfg.wall_range,
        inv_dx: 1.0 / cfg.dx,
        k_pen: cfg.wall_penalty,
        mu: cfg.wall_friction,
        half_inv_dt: if clock.dt > 0.0 { 0.5 / clock.dt } else { 0.0 },
    };
    let nb = bounds.0.len();
    let mut spare = Vec::new();
    let ca = ContactWork::rows_of(work.as_deref_mut(), &mut spare, kin.len());
    let (forces, q, w) = if law.mu > 0.0 {
        contacts::<true>(kin, part, mat, acc, ca, &nl, &snap, &law, nb)
    } else {
        contacts::<false>(kin, part, mat, acc, ca, &nl, &snap, &law, nb)
    };
    heat.walls = q;
    if let Some(work) = work.as_deref_mut() {
        work.boundary_power += w;
    }
    for (info, f) in bounds.0.iter_mut().zip(forces) {
        info.force = f;
    }
}

/// The farthest a boundary particle can be from a particle it acts on, m: √(r₀² + dx²), as a
/// face pushes within r₀ along its normal and one spacing along the face, a corner within
/// r₀; it covers the wall guard's test of the die particles within one spacing.
pub fn reach(cfg: &SimConfig) -> f64 {
    (cfg.wall_range * cfg.wall_range + cfg.dx * cfg.dx).sqrt()
}

/// Constants of the contact law.
struct Law {
    r0: f64,
    inv_dx: f64,
    k_pen: f64,
    mu: f64,
    half_inv_dt: f64,
}

/// Adds the contact accelerations (with `FRICTION`, the tangential ones too) and returns the
/// reaction on each of the `nb` boundaries, the friction's heat and the normal forces' power
/// on the boundaries' motion, Σ mᵢ a_n·v_b, W/m; each row's normal acceleration into `ca`.
#[expect(clippy::too_many_arguments, reason = "the particle table's columns")]
fn contacts<const FRICTION: bool>(
    kin: &[Kinematics],
    part: &[Particle],
    mat: &[Material],
    acc: &mut [Acceleration],
    ca: &mut [DVec2],
    nl: &NeighborList,
    snap: &BoundarySnapshot,
    law: &Law,
    nb: usize,
) -> (Vec<DVec2>, f64, f64) {
    let (r0, inv_dx, k_pen) = (law.r0, law.inv_dx, law.k_pen);
    // Reactions summed per fixed chunk of rows and the chunks in order, so that the reported
    // force has the same bits on any number of threads and in every run (a rayon fold
    // splits where the scheduler does).
    const CHUNK: usize = 512;
    let partial: Vec<(Vec<DVec2>, f64, f64)> = acc
        .par_chunks_mut(CHUNK)
        .zip(ca.par_chunks_mut(CHUNK))
        .enumerate()
        .map(|(c, (rows, ca))| {
            let mut f = vec![DVec2::ZERO; nb];
            let (mut heat, mut moving) = (0.0, 0.0);
            if nl.bcount.is_empty() || nl.near_wall.len() != nl.bcount.len() {
                return (f, heat, moving);
            }
            for (k, (out, ca)) in rows.iter_mut().zip(ca.iter_mut()).enumerate() {
                let i = c * CHUNK + k;
                // Only the rows with a boundary particle within the laws' reach plus the
                // skin at the build can feel one (the build's skin bound); the others add
                // nothing to the sums.
                if part[i].fixed || !nl.near_wall[i] {
                    continue;
                }
                let (xi, vi) = (kin[i].x, kin[i].v);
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
                    let an = dcoef * linear_penalty(d, r0) * wt;
                    let mut a = an * n;
                    *ca += a;
                    moving += part[i].mass * a.dot(snap.v[b]);
                    if FRICTION {
                        let vrel = vi - snap.v[b];
                        let af = coulomb_friction(n, an, vrel, law.mu, wt * law.half_inv_dt);
                        a -= af;
                        heat += part[i].mass * af.dot(vrel);
                    }
                    out.a += a;
                    f[snap.boundary[b] as usize] -= part[i].mass * a;
                }
            }
            (f, heat, moving)
        })
        .collect();
    let mut forces = vec![DVec2::ZERO; nb];
    let (mut heat, mut moving) = (0.0, 0.0);
    for (p, q, w) in partial {
        for (x, y) in forces.iter_mut().zip(p) {
            *x += y;
        }
        heat += q;
        moving += w;
    }
    (forces, heat, moving)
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
