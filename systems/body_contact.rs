//! Frictionless penalty contact between particles of different deformable bodies (specimen ↔
//! can, block ↔ block; docs/physics.md §1, §2.1 and §2.6: SPH sums stay inside a body, pairs
//! across bodies go to contact). The force is the linear penalty used for the walls (see
//! [`crate::systems::wall_contact`] for why not the Lennard-Jones core of eq. (19)): for a pair
//! i, j of different bodies,
//!
//! Fᵢⱼ = μᵢⱼ Dᵢⱼ (r₀ − r)/r₀² · nᵢⱼ = −Fⱼᵢ,  r = |xᵢⱼ| < r₀ = dx,
//!
//! aᵢ += Σⱼ Fᵢⱼ / mᵢ, with
//! - Dᵢⱼ = k · min(c_L,i, c_L,j)² (k = `numerics.wall_penalty`): the softer body sets the scale,
//!   so the contact is never stiffer than the material it presses on;
//! - μᵢⱼ = mᵢmⱼ/(mᵢ + mⱼ), the reduced mass: the relative motion of the pair then obeys
//!   d̈ = D·penalty, which is the wall law exactly (a wall is a body of infinite mass). Its
//!   frequency ω² = D/r₀² gives ω·dt = √k·C·(h/dx)·c_L,min/c_L,max ≤ 0.375√k at C = 0.25,
//!   h = 1.5 dx, whatever the mass ratio and the overlap (a linear spring does not stiffen).
//! - nᵢⱼ = (qᵢ^p n̂ᵢ − qⱼ^p n̂ⱼ)/|…|, where n̂ᵢ = −∇c/|∇c| at xᵢ is the normal of the *other*
//!   bodies' surface seen from i (c = Σ_k (m_k/ρ_k) W over i's contact candidates, pointing
//!   from them toward i) and qᵢ = |∇c|·h its quality (≈ 0.5 in front of a flat face, less near
//!   the other body's corner); p = 32 lets the side that sees the fuller, flatter face set the
//!   normal, so a particle near a corner does not tilt the normal of a flat face.
//!   The gap is the distance of centres r, so bodies laid out one spacing apart feel nothing
//!   whatever their normals (a gap measured along a tilted normal, with a tangential hat
//!   weight as for the walls, gives particles near the core's corners a start-up kick of
//!   ~10¹⁰ m/s² in the canned scenes); the normal only sets the direction, so the force has no
//!   tangential part. Where neither side has a normal, the line of centres is used.
//!
//! Why the smoothing normal (measured in `tests/contact.rs`, a steel block pressed at 0.8 MPa
//! and sliding 4 dx at 10 m/s on another): along the bare line of centres a particle sees one
//! partner at distance d when aligned and two at √(d² + dx²/4) when offset by dx/2, so the face
//! is a row of bumps; the slider rattles over them, loses 11 % of its tangential velocity and
//! hits an effective friction coefficient (tangential impulse / normal impulse) of 0.27. With
//! the normal above it keeps its speed within 1 % and |μ_eff| < 0.02
//! (`pressed_block_slides_without_friction`).
//!
//! By default only the normal, repulsive part exists: no tangential force (frictionless, as
//! the paper's §2.2 states for every contact) and no attraction (the force is cut at d = r₀, so
//! nothing sticks). nᵢⱼ = −nⱼᵢ, d and t are the same seen from either side, and each particle
//! sees the pair once from its own (symmetric) candidate list, so Fᵢⱼ = −Fⱼᵢ bit for bit and
//! linear momentum is conserved to round-off. Angular momentum is not exactly conserved where
//! nᵢⱼ differs from the line of centres (as for any smoothed-normal contact).
//!
//! **Body friction** (`numerics.body_friction` µ > 0; the paper's contacts are frictionless):
//! each pair in contact also pushes against its sliding velocity
//! v_t = vᵢⱼ − (vᵢⱼ·ê)ê (ê the unit pair direction, vᵢⱼ = vᵢ − vⱼ) with Coulomb's µ times the
//! pair's normal force |Fⁿᵢⱼ|,
//!
//! Fᵢⱼ −= min(µ |Fⁿᵢⱼ|, μᵢⱼ |v_t| / (2 N dt)) v_t/|v_t|,  N = [`FRICTION_PARTNERS`],
//!
//! the cap being a regularised stick as for the walls: the pair's own relative motion obeys
//! μᵢⱼ v̇_t = −F_t, so one pair alone at most halves its sliding in a step, and a particle with
//! up to N partners at most halves its own. It is antisymmetric bit for bit like the normal
//! part (v_t and ê change sign together), so momentum stays conserved to round-off. The heat
//! it makes is not added to any particle's internal energy. With µ = 0 the frictionless loop
//! runs: the same bits as a scene without the option.
//!
//! References: J.J. Monaghan, J. Comput. Phys. 110 (1994) 399 (repulsive boundary force);
//! the paper's eq. (19) and §2.2 ("penalty function method", frictionless contact);
//! J. Campbell, R. Vignjevic, L. Libersky, Comput. Methods Appl. Mech. Engrg. 184 (2000) 49
//! (contact between SPH bodies, normals from the kernel-weighted particle distribution).

use crate::components::{Acceleration, Damage, Density, Kinematics, Material, Particle};
use crate::kernel::CubicSpline;
use crate::particle_table;
use crate::resources::{NeighborList, SimClock, SimConfig};
use crate::systems::wall_contact::{coulomb_friction, linear_penalty};
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

/// Contact partners a particle on a flat face of another body has within r₀ (one across, two
/// diagonal when pressed): the stick cap of body friction divides a pair's share by it.
pub const FRICTION_PARTNERS: f64 = 3.0;

/// |∇c|·h below which the other bodies' colour field gives no normal (far from them ~0, at a
/// flat face one spacing away ~0.5).
const NORMAL_THRESHOLD: f64 = 0.05;

/// Exponent p of the weight (|∇c|·h)^p each side's normal gets in the pair normal: the side
/// that sees the fuller (flatter) face dominates, so a particle near the other body's corner
/// does not tilt the normal of a flat face.
const QUALITY_EXPONENT: i32 = 32;

/// Normal of the *other* bodies' surface as seen from particle `i`: the unit vector −∇c/|∇c|
/// at xᵢ of the colour field c = Σ_k (m_k/ρ_k) W of the contact candidates (pointing from
/// them toward `i`), times the quality weight (|∇c|·h)^p; zero when they are too far or too
/// sparse to define one.
#[inline(always)]
fn other_body_normal(
    i: usize,
    nl: &NeighborList,
    kin: &[Kinematics],
    part: &[Particle],
    den: &[Density],
    dmg: &[Damage],
    kernel: &CubicSpline,
) -> DVec2 {
    let xi = kin[i].x;
    let mut g = DVec2::ZERO;
    for &j in nl.cross(i) {
        let j = j as usize;
        if !dmg[j].valid {
            continue;
        }
        let xij = xi - kin[j].x;
        let r = xij.length();
        if r > 0.0 && r < kernel.support() {
            g += (part[j].mass / den[j].rho) * (kernel.dw_dr(r) / r) * xij;
        }
    }
    let len = g.length();
    let q = len * kernel.h;
    if q > NORMAL_THRESHOLD {
        -g / len * q.powi(QUALITY_EXPONENT)
    } else {
        DVec2::ZERO
    }
}

/// Direction times weighted penalty of the pair force Fᵢⱼ/(μᵢⱼDᵢⱼ); zero outside the contact
/// zone. `rel` = xᵢ − xⱼ; `ni`, `nj` the weighted other-body normals at i and j. Antisymmetric in
/// (i, j) bit for bit.
#[inline(always)]
pub fn pair_direction(rel: DVec2, ni: DVec2, nj: DVec2, r0: f64) -> DVec2 {
    let r2 = rel.length_squared();
    if r2 >= r0 * r0 || r2 == 0.0 {
        return DVec2::ZERO;
    }
    let r = r2.sqrt();
    let nn = ni - nj;
    // The gap is the distance of centres, so particles placed one spacing apart feel nothing
    // whatever the normal; the smoothed normal gives only the direction (no tangential force).
    let e = if nn.length_squared() > 1e-6 * (ni.length_squared() + nj.length_squared())
        && nn.dot(rel) > 0.0
    {
        nn.normalize()
    } else {
        rel / r
    };
    linear_penalty(r, r0) * e
}

/// Coulomb friction force of one pair (to be subtracted from Fᵢⱼ): min(µ|Fⁿ|, `stick`·|v_t|)
/// along the sliding velocity v_t, the part of `vrel` = vᵢ − vⱼ across the normal force
/// `fnorm` = Fⁿᵢⱼ; `stick` = μᵢⱼ/(2 N dt). Antisymmetric in (i, j) bit for bit.
#[inline(always)]
pub fn friction(fnorm: DVec2, vrel: DVec2, mu: f64, stick: f64) -> DVec2 {
    let fl = fnorm.length();
    if fl == 0.0 {
        return DVec2::ZERO;
    }
    coulomb_friction(fnorm / fl, fl, vrel, mu, stick)
}

/// The contact distance r₀ of body contact: one particle spacing.
pub fn range(dx: f64) -> f64 {
    dx
}

/// Adds the body–body penalty accelerations.
pub fn body_contact(
    mut q: Query<(
        &Kinematics,
        &Particle,
        &Material,
        &Density,
        &Damage,
        &mut Acceleration,
    )>,
    nl: Res<NeighborList>,
    cfg: Res<SimConfig>,
    clock: Res<SimClock>,
    mut scratch: Local<ContactScratch>,
    mut heat: ResMut<crate::resources::FrictionHeat>,
    mut work: Option<ResMut<crate::resources::ContactWork>>,
) {
    let Some((kin, part, mat, den, dmg, mut acc)) = particle_table!(q) else {
        return;
    };
    heat.bodies = 0.0;
    if nl.ccount.len() != kin.len() {
        return;
    }
    let acc = acc.bypass_change_detection();
    let kernel = cfg.kernel;
    let r0 = range(cfg.dx);
    let k = cfg.wall_penalty;
    let mu = cfg.body_friction;
    // The stick cap's 1/(2 N dt), 0 before the first step has a size.
    let stick = if clock.dt > 0.0 {
        0.5 / (FRICTION_PARTNERS * clock.dt)
    } else {
        0.0
    };
    // Only the particles with a contact candidate within r₀ plus the skin at the last list
    // build take part: no other row can have one within r₀ now (the build's skin bound), so
    // the same rows find a neighbour within r₀ as a test of every row would
    // (see `docs/decisions/0009-contact-on-the-rows-that-can-act.md`).
    let rows = &nl.contact_rows;
    let ContactScratch {
        normals,
        found,
        close_rows,
        forces,
    } = &mut *scratch;
    // Only the close rows' candidates within r₀ read their normal, and such a candidate
    // is a close row too (within r₀ of i now, so within r₀ + skin at the build), whose
    // entry is written below: the other entries may keep stale values, and the vector is
    // not cleared each step.
    normals.resize(kin.len(), DVec2::ZERO);
    // A normal is needed only where some other-body particle is within r₀ (the pair force is
    // zero beyond it, and a pair within r₀ is within r₀ for both sides).
    rows.par_iter()
        .map(|&i| {
            let i = i as usize;
            let xi = kin[i].x;
            // Candidates that failed since the lists were built are left out (a failure
            // does not rebuild them; see `PairRec` in systems/neighbors.rs).
            let close = dmg[i].valid
                && nl.cross(i).iter().any(|&j| {
                    dmg[j as usize].valid && (xi - kin[j as usize].x).length_squared() < r0 * r0
                });
            if close {
                (
                    other_body_normal(i, &nl, kin, part, den, dmg, &kernel),
                    true,
                )
            } else {
                (DVec2::ZERO, false)
            }
        })
        .collect_into_vec(found);
    // Only a row with a candidate within r₀ can feel a force (the pair force is zero
    // beyond r₀), so the force loop runs over those rows alone.
    close_rows.clear();
    for (&i, &(n, close)) in rows.iter().zip(found.iter()) {
        normals[i as usize] = n;
        if close {
            close_rows.push(i);
        }
    }
    let rows = &*close_rows;
    let normals = &*normals;
    rows.par_iter()
        .map(|&i| {
            let i = i as usize;
            let (xi, mi, ci, ni) = (kin[i].x, part[i].mass, mat[i].cl, normals[i]);
            let (mut f, mut fsum) = (DVec2::ZERO, DVec2::ZERO);
            let mut q = 0.0;
            for &j in nl.cross(i) {
                let j = j as usize;
                if !dmg[j].valid {
                    continue;
                }
                let e = pair_direction(xi - kin[j].x, ni, normals[j], r0);
                if e == DVec2::ZERO {
                    continue;
                }
                let mj = part[j].mass;
                let c = ci.min(mat[j].cl);
                let red = mi * mj / (mi + mj);
                let fnorm = red * (k * c * c) * e;
                f += fnorm;
                fsum += fnorm;
                if mu > 0.0 {
                    let vrel = kin[i].v - kin[j].v;
                    let ff = friction(fnorm, vrel, mu, red * stick);
                    f -= ff;
                    // Each pair is visited from both sides: half its heat from each.
                    q += 0.5 * ff.dot(vrel);
                }
            }
            (f / mi, q, fsum / mi)
        })
        .collect_into_vec(forces);
    let mut spare = Vec::new();
    let ca = crate::resources::ContactWork::rows_of(work.as_deref_mut(), &mut spare, kin.len());
    let mut total = 0.0;
    for (&i, (f, q, an)) in rows.iter().zip(forces.iter()) {
        acc[i as usize].a += *f;
        ca[i as usize] += *an;
        total += q;
    }
    heat.bodies = total;
}

/// The body-contact system's buffers, kept across steps (no allocation per step).
#[derive(Default)]
pub struct ContactScratch {
    /// The weighted other-body normal of each particle (valid at the contact rows only).
    normals: Vec<DVec2>,
    /// Per contact row: its normal and whether a candidate is within r₀.
    found: Vec<(DVec2, bool)>,
    /// The rows with a candidate within r₀.
    close_rows: Vec<u32>,
    /// The contact acceleration of each close row, its share of the friction heat (W/m) and
    /// its normal part.
    forces: Vec<(DVec2, f64, DVec2)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_force_is_antisymmetric_and_repulsive() {
        let r0 = 1.0;
        let (ni, nj) = (DVec2::new(0.0, 1.0), DVec2::new(0.05, -0.99).normalize());
        let rel = DVec2::new(0.3, 0.8);
        let a = pair_direction(rel, ni, nj, r0);
        let b = pair_direction(-rel, nj, ni, r0);
        assert!(a.y > 0.0, "{a}");
        assert_eq!(a, -b);
        // Line of centres when no normal is known.
        let c = pair_direction(rel, DVec2::ZERO, DVec2::ZERO, r0);
        assert!(c.perp_dot(rel).abs() < 1e-12 && c.dot(rel) > 0.0);
        assert_eq!(c, -pair_direction(-rel, DVec2::ZERO, DVec2::ZERO, r0));
    }

    #[test]
    fn friction_opposes_sliding_is_capped_and_antisymmetric() {
        let fnorm = DVec2::new(0.0, 2.0);
        // Sliding along +x with a normal component: only the tangential part is opposed.
        let vrel = DVec2::new(3.0, -1.0);
        let f = friction(fnorm, vrel, 0.3, 100.0);
        assert_eq!(f, DVec2::new(0.3 * 2.0, 0.0));
        assert_eq!(friction(-fnorm, -vrel, 0.3, 100.0), -f);
        // Capped by the stick: stick·|v_t|.
        let g = friction(fnorm, vrel, 0.3, 0.1);
        assert!((g.x - 0.3).abs() < 1e-15 && g.y == 0.0, "{g}");
        // No sliding, or no normal force: nothing.
        assert_eq!(friction(fnorm, DVec2::new(0.0, 4.0), 0.3, 1.0), DVec2::ZERO);
        assert_eq!(friction(DVec2::ZERO, vrel, 0.3, 1.0), DVec2::ZERO);
    }

    #[test]
    fn no_force_at_or_beyond_one_spacing_and_only_normal_force() {
        let (ni, nj) = (DVec2::Y, -DVec2::Y);
        // Touching at one spacing (how bodies are laid out): no force, whatever the normal.
        assert_eq!(
            pair_direction(DVec2::new(0.0, 1.0), ni, nj, 1.0),
            DVec2::ZERO
        );
        let tilted = DVec2::new(0.3, 1.0).normalize();
        assert_eq!(
            pair_direction(DVec2::new(0.0, 1.0), tilted, -tilted, 1.0),
            DVec2::ZERO
        );
        assert_eq!(
            pair_direction(DVec2::new(0.2, 1.1), ni, nj, 1.0),
            DVec2::ZERO
        );
        // Inside the range, an offset pair is pushed along the face normal only.
        let f = pair_direction(DVec2::new(0.4, 0.8), ni, nj, 1.0);
        assert!(f.x == 0.0 && f.y > 0.0, "{f}");
    }
}
