//! The stress state and plastic increment the damage laws read, averaged at the kernel scale.
//!
//! With `numerics.damage_smoothing` s > 0, every valid particle gets the Shepard-normalised
//! kernel average of its same-body valid neighbours (itself included), with a cubic spline of
//! smoothing length ℓ = s·h:
//!
//! q̄ᵢ = Σⱼ Vⱼ W(rᵢⱼ, ℓ) qⱼ / Σⱼ Vⱼ W(rᵢⱼ, ℓ),  q ∈ {P, τ_xx, τ_yy, τ_zz, τ_xy, ε_p, Δε_p},
//!
//! and [`crate::systems::damage`] evaluates its criterion on the averaged stress
//! σ̄ = −P̄ I + τ̄ (η̄ = −P̄/σ̄_eq, σ̄₁/σ̄_eq) with the averaged plastic increment Δε̄_p.
//!
//! Why: the SPH pressure carries particle-scale (checkerboard) noise in a shear zone; a
//! damage law that reads each particle's own pressure sees it as spurious hydrostatic
//! tension (single particles at η ≫ 1 inside a zone that is in compression). An average over
//! the kernel removes the noise and leaves every field that varies on a scale larger than h
//! as it is (a linear field is reproduced exactly away from a surface). Averaging the plastic
//! increment too makes the damage increment nonlocal, the integral-type regularisation of
//! G. Pijaudier-Cabot & Z.P. Bažant (J. Eng. Mech. 113 (1987) 1512): a softening zone then has
//! a width set by ℓ, not by one row of particles (for SPH: "SPH as a nonlocal regularisation
//! method", CMAME 277 (2014) 281). The Shepard normalisation keeps the average unbiased at a
//! free surface, where the kernel is truncated.
//!
//! The flow is not changed: this system reads the stress and writes only [`DamageState`],
//! which only the damage system reads. It is scheduled only where some body has a damage
//! law and s > 0 (`ecap-ecs schedule FILE`). The denominator Σⱼ Vⱼ Wᵢⱼ (the Shepard sum,
//! ≈ 1 inside a body, ≈ ½ on a flat free surface) is kept as well: it tells whether a
//! failing particle sat at a surface.

use crate::components::{Damage, Density, Kinematics, Particle, Stress};
use crate::kernel::CubicSpline;
use crate::particle_table;
use crate::resources::{NeighborList, SimConfig};
use crate::systems::neighbors::{PairScratch, pair_finish, pair_pass, pair_pass_active_rows};
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// The averaged state of one particle (row order of the particle table, this step).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AveragedState {
    /// P̄, Pa.
    pub p: f64,
    /// τ̄ (τ_xx, τ_yy, τ_zz, τ_xy), Pa.
    pub tau: [f64; 4],
    /// ε̄_p.
    pub eps_p: f64,
    /// Δε̄_p of this step.
    pub dep: f64,
    /// Shepard sum Σⱼ Vⱼ W(rᵢⱼ, ℓ) over same-body valid particles, itself included.
    pub shepard: f64,
}

/// The averaged states of this step, written by [`damage_state`] before the damage system
/// runs (empty when the system is not scheduled).
#[derive(Resource, Clone, Debug, Default)]
pub struct DamageState {
    /// One per particle-table row.
    pub rows: Vec<AveragedState>,
}

/// Sums of one particle: Σ VW, Σ VW P, Σ VW τ (4), Σ VW ε_p, Σ VW Δε_p.
type Sums = [f64; 8];

/// What particle j brings to the sums of its neighbours, weighted by its volume:
/// Vⱼ [1, P, τ_xx, τ_yy, τ_zz, τ_xy, ε_p, Δε_p] (one cache line per neighbour).
#[inline(always)]
fn record(vol: f64, p: f64, s: &Stress) -> Sums {
    [
        vol,
        vol * p,
        vol * s.tau[0],
        vol * s.tau[1],
        vol * s.tau[2],
        vol * s.tau[3],
        vol * s.eps_p,
        vol * s.dep,
    ]
}

#[inline(always)]
fn add_weighted(a: &mut Sums, w: f64, q: &Sums) {
    for c in 0..8 {
        a[c] += w * q[c];
    }
}

/// Averages pressure, deviatoric stress, plastic strain and its increment over the kernel.
///
/// With the averaging kernel equal to the SPH kernel (s = 1, the ECAP scenes) the pairs and
/// their W are those the density pass kept inside the support this step (same body, both
/// valid, positions unchanged since); otherwise the listed pairs are measured again.
pub fn damage_state(
    mut q: Query<(&Kinematics, &Particle, &Density, &Stress, &Damage)>,
    nl: Res<NeighborList>,
    cfg: Res<SimConfig>,
    mut out: ResMut<DamageState>,
    mut scr: Local<PairScratch<Sums>>,
    mut recs: Local<Vec<Sums>>,
) {
    let Some((kin, part, den, st, dmg)) = particle_table!(q) else {
        return;
    };
    let n = kin.len();
    recs.resize(n, [0.0; 8]);
    recs.par_iter_mut().enumerate().for_each(|(i, r)| {
        *r = record(part[i].mass / den[i].rho, den[i].p, &st[i]);
    });
    let recs = &*recs;
    let same_kernel = cfg.damage_smoothing == cfg.kernel.h;
    let k = if same_kernel {
        cfg.kernel
    } else {
        CubicSpline::new(cfg.damage_smoothing)
    };
    if same_kernel && nl.active_fresh && nl.active_count.len() == n {
        pair_pass_active_rows(
            &nl,
            n,
            &mut scr,
            |i| i,
            |&i, kept, ai, buf, lo| {
                for e in kept {
                    let j = e.j as usize;
                    add_weighted(ai, e.w, &recs[j]);
                    add_weighted(&mut buf[j - lo], e.w, &recs[i]);
                }
            },
        );
    } else {
        let r2max = k.support2();
        // NaN for an invalid particle, so that its pairs fail the support test.
        let x = |i: usize| {
            if dmg[i].valid {
                kin[i].x
            } else {
                glam::DVec2::NAN
            }
        };
        pair_pass(
            &nl,
            n,
            &mut scr,
            |i| (i, x(i)),
            |&(i, xi), j, _, ai, aj| {
                let r2 = (xi - x(j)).length_squared();
                // Pairs across a bonded interface are not listed here (another material).
                if r2 >= r2max || r2.is_nan() || part[i].body != part[j].body {
                    return;
                }
                let w = k.w(r2.sqrt());
                add_weighted(ai, w, &recs[j]);
                add_weighted(aj, w, &recs[i]);
            },
        );
    }
    out.rows.resize(n, AveragedState::default());
    let mut unit = vec![(); n];
    let w0 = k.w(0.0);
    pair_finish(&scr, &mut out.rows, &mut unit, |i, t, o, _| {
        if !dmg[i].valid {
            *o = AveragedState::default();
            return;
        }
        let mut t = t;
        add_weighted(&mut t, w0, &recs[i]);
        let inv = 1.0 / t[0];
        *o = AveragedState {
            p: t[1] * inv,
            tau: [t[2] * inv, t[3] * inv, t[4] * inv, t[5] * inv],
            eps_p: t[6] * inv,
            dep: t[7] * inv,
            shepard: t[0],
        };
    });
}
