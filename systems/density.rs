//! Continuity equation (5) and equation of state (4).
//!
//! dρᵢ/dt = Σⱼ mⱼ vᵢⱼ·∇ᵢWᵢⱼ,  P = c₀²(ρ − ρ₀),  c₀² = K/ρ₀.
//!
//! The rate is evaluated with the velocity of the last kick v^{n−½} at x^n and advances ρ over
//! the last drift, ρ^n = ρ^{n−1} + dt_{n−1} ρ̇ (see [`crate::systems::integrate`] for why), then
//! the EOS gives P^n for the momentum equation.
//!
//! With `numerics.density_diffusion` δ > 0, the δ-SPH diffusion term of Molteni & Colagrossi
//! (2009) is added: ρ̇ᵢ += δ h c₀ Σⱼ Vⱼ ψᵢⱼ·∇ᵢWᵢⱼ, ψᵢⱼ = 2(ρⱼ − ρᵢ)(xⱼ − xᵢ)/(rᵢⱼ² + 0.01h²).
//! It damps the particle-scale (checkerboard) pressure noise that shear bands produce — noise
//! that, with a damage law, reads as spurious hydrostatic tension (η > 1) in a zone that is in
//! compression. It is antisymmetric in the pair, so Σ mᵢ/ρᵢ² ρ̇ᵢ-weighted mass is not created.
//! The damage scenes run δ = 0.1, the Segal check none (docs/physics.md §2.2).
//!
//! Sums run over the same-body neighbours of the current list (invalid particles excluded),
//! each pair visited once ([`crate::systems::neighbors::pair_pass_compact_rows`], which also
//! keeps the pairs inside the support for the momentum pass): the continuity term vᵢⱼ·∇ᵢWᵢⱼ
//! and the diffusion term are the same for both particles of a pair up to the mass and sign,
//! so one kernel evaluation serves both.
//!
//! Without the gradient correction, the same pair loop also sums the velocity gradient of
//! [`crate::systems::strain_rate`] and writes the strain rate and spin: one pass over the pairs
//! for both. Its volumes Vⱼ = mⱼ/ρⱼ then use ρ before this step's density update, ρⁿ⁻¹ instead
//! of ρⁿ: a relative change of dt·ρ̇/ρ (≈ 1e-5 in the ECAP scenes) in each weight, first order
//! in dt like the scheme. With the correction on, the strain-rate system keeps its own pass
//! with ρⁿ. With the diffusion term, its 1/(r² + 0.01h²) and the kernel's 1/r come from one
//! division per pair ([`crate::kernel::CubicSpline::w_f_and_inv`]), equal to the two divisions'
//! up to the last bits. See `docs/decisions/0006-one-pass-for-density-and-strain-rate.md`.
//! With `numerics.simd` (default, x86-64) this pass takes the kept pairs two or four at a time
//! in SSE2 or AVX lanes: the pair equation ([`pair_sums`]) is written once over
//! [`crate::lanes::Lane`], the row driver [`crate::systems::lanes::row`] runs it one, two or
//! four pairs at a time, and `lanes.rs` beside this file loads a row's pairs into lanes.
//!
//! References: J.J. Monaghan, Rep. Prog. Phys. 68 (2005) 1703, eq. (2.19); the paper's
//! eqs. (4), (5).

use crate::components::{Damage, Density, Kinematics, Material, Particle, StrainRate};
use crate::lanes::{Lane, Width};
use crate::particle_table;
use crate::resources::{NeighborList, SimClock, SimConfig};
use crate::systems::neighbors::{PairRec, PairScratch, pack, pair_finish, pair_pass_compact_rows};
use bevy_ecs::prelude::*;

mod lanes;

/// Pressure from the EOS and the density rate (and, without the gradient correction, the
/// strain rate and spin).
pub fn density(
    mut q: Query<(
        &Kinematics,
        &Particle,
        &Material,
        &Damage,
        &mut Density,
        &mut StrainRate,
    )>,
    mut nl: ResMut<NeighborList>,
    clock: Res<SimClock>,
    cfg: Res<SimConfig>,
    mut scr: Local<PairScratch<[f64; 6]>>,
    mut rec: Local<Vec<PairRec>>,
) {
    let Some((kin, part, mat, dmg, mut den, mut sr)) = particle_table!(q) else {
        return;
    };
    let den = den.bypass_change_detection();
    let sr = sr.bypass_change_detection();
    let fuse = !cfg.gradient_correction;
    let dt = clock.dt_prev;
    let delta = cfg.density_diffusion;
    let k = cfg.kernel;
    let h = k.h;
    pack(kin, part, den, dmg, &mut rec);
    let nl = &mut *nl;
    // The lanes take the fused pass; with the gradient correction it is one pair at a time.
    let width = match fuse {
        true => Width::new(cfg.simd, cfg.avx2, cfg.avx512),
        false => Width::Scalar,
    };
    match (delta > 0.0, fuse) {
        (true, true) => sums::<true, true>(nl, &rec, k, &mut scr, width),
        (true, false) => sums::<true, false>(nl, &rec, k, &mut scr, width),
        (false, true) => sums::<false, true>(nl, &rec, k, &mut scr, width),
        (false, false) => sums::<false, false>(nl, &rec, k, &mut scr, width),
    }
    // [continuity sum, diffusion sum, −Σ Vⱼ vᵢⱼ ⊗ ∇ᵢWᵢⱼ] per particle; the density (read
    // above as ρⁿ⁻¹) is updated only now.
    pair_finish(&scr, den, sr, |i, t, d, s| {
        let m = &mat[i];
        if !dmg[i].valid {
            d.drho = 0.0;
            d.p = m.pressure(d.rho);
            if fuse {
                *s = StrainRate::default();
            }
            return;
        }
        if fuse {
            s.d = [t[2], t[5], 0.5 * (t[3] + t[4])];
            s.w = 0.5 * (t[3] - t[4]);
        }
        let sum = t[0] + delta * h * m.c0 * t[1];
        d.drho = sum;
        d.rho += dt * sum;
        d.p = m.pressure(d.rho);
    });
}

/// Keeps the pairs inside the support with (W, (dW/dr)/r) in `nl.active`; continuity sums
/// Σⱼ mⱼ vᵢⱼ·∇ᵢWᵢⱼ, with `DIFF` Σⱼ Vⱼ ψᵢⱼ·∇ᵢWᵢⱼ / (δ h c₀), and with `GRAD` the velocity
/// gradient −Σⱼ Vⱼ vᵢⱼ ⊗ ∇ᵢWᵢⱼ (row-major, see [`crate::systems::strain_rate`]); each row's
/// kept pairs `width` at a time ([`crate::systems::lanes::row`]).
///
/// A pair outside the support (the skin of the list) is dropped before the arithmetic and
/// not kept (see [`pair_pass_compact_rows`]).
fn sums<const DIFF: bool, const GRAD: bool>(
    nl: &mut NeighborList,
    rec: &[PairRec],
    k: crate::kernel::CubicSpline,
    scr: &mut PairScratch<[f64; 6]>,
    width: Width,
) {
    let eps2 = 0.01 * k.h * k.h;
    pair_pass_compact_rows(
        nl,
        rec.len(),
        scr,
        |i| rec[i],
        k.support2(),
        |ri, j| (ri.x - rec[j].x).length_squared(),
        |ri, row, ai, buf, lo| {
            let n = row.len();
            let r = lanes::Row::<DIFF, GRAD> {
                ri: *ri,
                rec,
                row,
                buf,
                lo,
                k,
                eps2,
            };
            crate::systems::lanes::row(width, r, n, ai)
        },
    );
}

/// A particle's [`PairRec`] fields, one particle per lane of `L` (or one particle in every
/// lane).
#[derive(Clone, Copy)]
struct RecLanes<L> {
    x: L,
    y: L,
    vx: L,
    vy: L,
    m: L,
    rho: L,
    vol: L,
}

impl<L: Lane> RecLanes<L> {
    /// `r` in every lane.
    #[inline(always)]
    fn splat(r: &PairRec) -> Self {
        let b = L::splat;
        RecLanes {
            x: b(r.x.x),
            y: b(r.x.y),
            vx: b(r.v.x),
            vy: b(r.v.y),
            m: b(r.m),
            rho: b(r.rho),
            vol: b(r.vol),
        }
    }

    /// Record `r[l]` in lane `l`, 32 bytes at a time ([`Lane::gather`]).
    #[inline(always)]
    fn gather(r: L::Per<&PairRec>) -> Self {
        let [x, y, vx, vy] = L::gather(L::per(|l| r[l].groups()), 0);
        let [m, rho, vol, _] = L::gather(L::per(|l| r[l].groups()), 1);
        RecLanes {
            x,
            y,
            vx,
            vy,
            m,
            rho,
            vol,
        }
    }
}

/// One pair per lane of `L` (i the row's particle, j the lane's neighbour at squared
/// distance `r2`): i's terms of [`sums`] added to `sum`, j's to `bj[j]`; returns (W, (dW/dr)/r).
///
/// j's terms are added as mᵢ vᵢⱼ·∇W and (−Vᵢ)x: bⱼ − Vᵢx is bⱼ + (−Vᵢ)x to the bit. Without
/// `DIFF` the lanes add j's diffusion term as (−Vᵢ)·0, which leaves its sum +0, as `f64`,
/// which does not add it, leaves it.
#[expect(
    clippy::too_many_arguments,
    reason = "the pair's inputs and both particles' sums"
)]
#[inline(always)]
fn pair_sums<L: Lane, const DIFF: bool, const GRAD: bool>(
    ri: &RecLanes<L>,
    rj: &RecLanes<L>,
    r2: L,
    k: crate::kernel::CubicSpline,
    eps2: f64,
    sum: &mut [L::Sum; 6],
    bj: &mut [[f64; 6]],
    j: L::Per<usize>,
) -> (L, L) {
    let zero = L::splat(0.0);
    let (w, f, inv_d) = if DIFF {
        k.w_f_and_inv(r2, eps2)
    } else {
        let (w, f) = k.w_and_f(r2);
        (w, f, zero)
    };
    let (xx, xy) = (ri.x - rj.x, ri.y - rj.y);
    let (gx, gy) = (xx * f, xy * f);
    let (vx, vy) = (ri.vx - rj.vx, ri.vy - rj.vy);
    let vg = vx * gx + vy * gy;
    L::sum_add(&mut sum[0], rj.m * vg);
    let o = [vx * gx, vx * gy, vy * gx, vy * gy];
    if GRAD {
        for c in 0..4 {
            L::sum_sub(&mut sum[2 + c], rj.vol * o[c]);
        }
    }
    // Vⱼ ψᵢⱼ·∇ᵢW = 2 Vⱼ (ρⱼ − ρᵢ) xⱼᵢ·∇ᵢW/(r² + 0.01h²); for j the same with i ↔ j, which
    // flips the sign of (ρⱼ − ρᵢ) only.
    let t = if DIFF {
        let xg = xx * gx + xy * gy;
        let t = L::splat(-2.0) * (rj.rho - ri.rho) * xg * inv_d;
        L::sum_add(&mut sum[1], rj.vol * t);
        t
    } else {
        zero
    };
    // j's terms [mᵢ vᵢⱼ·∇W, −Vᵢ t, −Vᵢ (vᵢⱼ ⊗ ∇W)].
    let nvol = -ri.vol;
    L::scatter_add(
        [
            ri.m * vg,
            nvol * t,
            nvol * o[0],
            nvol * o[1],
            nvol * o[2],
            nvol * o[3],
        ],
        bj,
        j,
        [true, DIFF, GRAD, GRAD, GRAD, GRAD],
    );
    (w, f)
}
