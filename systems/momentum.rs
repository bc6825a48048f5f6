//! Momentum equation (17) with Monaghan artificial viscosity and Gray–Monaghan–Swift
//! artificial stress, and the energy equation (18).
//!
//! dvᵢ/dt = Σⱼ mⱼ [σᵢ/ρᵢ² + σⱼ/ρⱼ² + (R̃ᵢ + R̃ⱼ) fᵢⱼⁿ − Πᵢⱼ I] · ∇ᵢWᵢⱼ,  σ = −P I + τ,
//! Πᵢⱼ = (−α c̄ μᵢⱼ + β μᵢⱼ²)/ρ̄ᵢⱼ for vᵢⱼ·xᵢⱼ < 0, μᵢⱼ = h vᵢⱼ·xᵢⱼ/(rᵢⱼ² + 0.01h²),
//! fᵢⱼ = W(rᵢⱼ)/W(dx), R̃ = R/ρ² from the tensile principal stresses (see constitutive);
//! deᵢ/dt = ½ Σⱼ mⱼ (Pᵢ/ρᵢ² + Pⱼ/ρⱼ² + Πᵢⱼ) vᵢⱼ·∇ᵢWᵢⱼ + τᵢ:ε̇ᵢ/ρᵢ
//! (plane strain: τ:ε̇ = τ_xx ε̇_xx + τ_yy ε̇_yy + 2τ_xy ε̇_xy), zero for an invalid particle.
//!
//! The deviatoric work τ:ε̇/ρ is added where each particle's pair sums are read back, not by
//! a system of its own: the stress, strain rate and density it reads are the same there, and
//! `½ Σ + τ:ε̇/ρ` is one addition either way (see
//! `docs/decisions/0008-deviatoric-work-in-the-momentum-pass.md`). An extension that adds to
//! de/dt (adiabatic heating, say) goes in [`crate::schedule::SphSet::Energy`], after this
//! system and the contacts.
//!
//! The paper's (17) writes a leading minus with σ; with σ = −P I + τ the sign above is the one
//! that makes pressure repulsive (Monaghan 2005, eq. (3.5) for P alone; docs/physics.md
//! §2.7). c̄ is the mean bulk sound speed c₀ of the pair.
//!
//! The per-neighbour data (x, v, σ/ρ², R̃, ρ, c₀, m, P/ρ²) are packed per particle into one
//! 128-byte record ([`PairData`]), so the pair loop touches two cache lines per neighbour
//! instead of six components; the viscosity term, needed by both (17) and (18), is computed
//! once per pair, and each pair is visited once
//! ([`crate::systems::neighbors::pair_pass`]): the bracket of (17) is symmetric and
//! ∇ⱼWⱼᵢ = −∇ᵢWᵢⱼ, so j receives −mᵢ/mⱼ times i's force term, and the same energy term
//! weighted by mᵢ. With `numerics.simd` (default, x86-64) the stored pairs go two or four at
//! a time through the lanes ([`lanes`], see [`crate::systems::neighbors`]); the scalar
//! [`pair_terms`] serves the rest (`simd: false`, other platforms, artificial-stress exponents
//! other than 4, a lone momentum system).
//!
//! The records are written by the constitutive pass ([`crate::systems::constitutive`], into
//! [`MomentumRecords`]) while it has each row's new stress in hand. The damage system between
//! the two writes only `Damage`. This system takes them if they are this step's and no column
//! they came from was written since through `Mut` (bevy's column summary ticks): an extension
//! in between that changes the stress, or a test, makes it pack its own
//! (`momentum_sees_stress_written_after_the_constitutive_pass`). The same expression either
//! way ([`PairData::of`]), so the same bits (see
//! `docs/decisions/0007-momentum-records-from-the-constitutive-pass.md`).
//!
//! **Kernel-gradient correction** (`numerics.gradient_correction`): the strain-rate system
//! then measures the velocity gradient with the corrected kernel gradient ∇̃ᵢWᵢⱼ = Cᵢ∇ᵢWᵢⱼ,
//! Cᵢ = Mᵢ⁻ᵀ (exact for linear fields at free surfaces too), and leaves Cᵢ in
//! [`NeighborList::lcorr`]. The stress term of (17) then uses the same gradient, in the
//! form of Bonet & Lok (1999): dvᵢ/dt = Σⱼ mⱼ [(σᵢ/ρᵢ²)Cᵢ + (σⱼ/ρⱼ²)Cⱼ]·∇ᵢWᵢⱼ, which is
//! still antisymmetric in the pair (linear momentum is conserved;
//! angular momentum only to the accuracy of the correction), and is the work-conjugate of the
//! corrected strain rate. Without it, the forces are the conjugate of the *plain* gradient
//! while the stress follows the corrected one: near a free surface Mₓₓ < 1, so the surface
//! rows transmit only Mₓₓ σ — a bending plate is too soft by a layer of ≈ 0.9 dx
//! (oscillating plate at H/dx = 10, ε = 0.3, α = β = 1: period +15.5 % with the plain stress
//! term, +9.4 % with the corrected one). The viscosity term Πᵢⱼ, the artificial stress and
//! the energy equation keep the plain gradient: the artificial stress is a pair repulsion against the tensile
//! instability, not a continuum stress, and it softens a bending plate on its tension side by
//! an amount that does not vanish with dx; corrected, it is amplified in the surface rows
//! where the bending stress peaks (plate period at H/dx = 10: 0.2789 s with it corrected,
//! 0.2725 s without artificial stress).
//!
//! References: J.J. Monaghan, Annu. Rev. Astron. Astrophys. 30 (1992) 543 (viscosity);
//! J.P. Gray, J.J. Monaghan, R.P. Swift, CMAME 190 (2001) 6641 (artificial stress);
//! J. Bonet, T.-S.L. Lok, CMAME 180 (1999) 97 (corrected kernel gradient in the momentum
//! equation).

use crate::components::{
    Acceleration, Damage, Density, Energy, Kinematics, Material, Particle, StrainRate, Stress,
};
use crate::particle_table;
use crate::resources::{NeighborList, SimClock, SimConfig};
#[cfg(target_arch = "x86_64")]
use crate::systems::neighbors::pair_pass_active_rows;
use crate::systems::neighbors::{PairScratch, pair_finish, pair_pass, pair_pass_active};
use bevy_ecs::change_detection::ContiguousRef;
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

/// Monaghan viscosity Πᵢⱼ (zero for separating pairs).
///
/// Computed for every pair and selected, without a branch on the sign of vᵢⱼ·xᵢⱼ: in a
/// sheared flow approaching and separating pairs alternate at random, and a mispredicted
/// branch costs more than the arithmetic. One division: Π = hvₓ(βhvₓ − αc̄d)/(d²ρ̄) with
/// vₓ = vᵢⱼ·xᵢⱼ and d = r² + 0.01h², which is (−αc̄μ + βμ²)/ρ̄ with μ = hvₓ/d rearranged. See
/// `docs/decisions/0003-pair-passes-keep-the-pairs-inside-the-support.md`.
#[inline(always)]
pub fn viscosity(vij: DVec2, xij: DVec2, h: f64, c: f64, rho: f64, alpha: f64, beta: f64) -> f64 {
    let vx = vij.dot(xij);
    let d = xij.length_squared() + 0.01 * h * h;
    let hv = h * vx;
    let pv = hv * (beta * hv - alpha * c * d) / (d * d * rho);
    std::hint::select_unpredictable(vx < 0.0, pv, 0.0)
}

/// What a particle contributes to its neighbours' momentum and energy sums.
/// Aligned to 64 bytes, so that a record spans exactly two cache lines.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct PairData {
    /// (σ/ρ²)·C as a row-major 2×2 matrix, C the kernel-gradient correction (identity
    /// without it), so that the stress term of (17) is (Sᵢ + Sⱼ)∇ᵢWᵢⱼ.
    pub s: [f64; 4],
    /// Artificial stress R/ρ², row-major 2×2 (never corrected).
    pub art: [f64; 4],
    /// Density.
    pub rho: f64,
    /// Bulk sound speed.
    pub c0: f64,
    /// Mass.
    pub mass: f64,
    /// P/ρ².
    pub p: f64,
    /// Position.
    pub x: DVec2,
    /// Velocity.
    pub v: DVec2,
}

impl PairData {
    /// The record as four groups of four f64 (32 bytes each): `s`, `art`,
    /// [`rho`, `c0`, `mass`, `p`] and [`x`, `v`], for the lane loops' loads.
    #[inline(always)]
    pub fn groups(&self) -> &[[f64; 4]; 4] {
        // SAFETY: `repr(C)`, sixteen f64 in this order and no padding (asserted below).
        unsafe { &*(self as *const Self).cast::<[[f64; 4]; 4]>() }
    }
}

const _: () = {
    use std::mem::{offset_of, size_of};
    assert!(size_of::<PairData>() == 128);
    assert!(offset_of!(PairData, art) == 32);
    assert!(offset_of!(PairData, rho) == 64);
    assert!(offset_of!(PairData, c0) == 72);
    assert!(offset_of!(PairData, mass) == 80);
    assert!(offset_of!(PairData, p) == 88);
    assert!(offset_of!(PairData, x) == 96);
    assert!(offset_of!(PairData, v) == 112);
};

impl PairData {
    /// A particle's record from its columns: its stress, artificial stress and state as the
    /// pair loop reads them, with its gradient correction `lc` where the strain-rate system
    /// left one.
    #[inline(always)]
    pub fn of(
        kin: &Kinematics,
        part: &Particle,
        mat: &Material,
        den: &Density,
        st: &Stress,
        lc: Option<&[f64; 4]>,
    ) -> Self {
        let ri2 = 1.0 / (den.rho * den.rho);
        let t = &st.tau;
        let p = den.p;
        let s = [(-p + t[0]) * ri2, (-p + t[1]) * ri2, t[3] * ri2];
        let r = st.art;
        // The artificial stress keeps the plain gradient (see the module doc).
        let s = match lc {
            Some(lc) => times(&s, lc),
            None => [s[0], s[2], s[2], s[1]],
        };
        let art = [r[0], r[2], r[2], r[1]];
        PairData {
            s,
            art,
            rho: den.rho,
            c0: mat.c0,
            mass: part.mass,
            p: p * ri2,
            x: kin.x,
            v: kin.v,
        }
    }
}

/// Per-particle pair data of the current step (reused buffer).
#[derive(Resource, Default)]
pub struct PairBuffer(pub Vec<PairData>);

/// The records of [`PairData`] that the constitutive pass of step `step` wrote while it had
/// each row's new stress in hand (see [`momentum`]).
#[derive(Resource, Default)]
pub struct MomentumRecords {
    /// One per row.
    pub data: Vec<PairData>,
    /// `SimClock::step` when written.
    pub step: u64,
}

/// SPH acceleration and de/dt of every valid particle (overwrites `Acceleration` and
/// `Energy::de`).
#[expect(clippy::type_complexity, reason = "one query over the particle table")]
pub fn momentum(
    mut q: Query<(
        Ref<Kinematics>,
        Ref<Particle>,
        Ref<Material>,
        Ref<Density>,
        Ref<Stress>,
        &Damage,
        &StrainRate,
        &mut Acceleration,
        &mut Energy,
    )>,
    nl: Res<NeighborList>,
    cfg: Res<SimConfig>,
    clock: Res<SimClock>,
    records: Option<Res<MomentumRecords>>,
    mut buf: Local<PairBuffer>,
    mut scr: Local<PairScratch<[f64; 3]>>,
) {
    let Some((kin, part, mat, den, st, dmg, sr, mut acc, mut en)) = particle_table!(q) else {
        return;
    };
    let (kin, kt) = ContiguousRef::split(kin);
    let (part, pt) = ContiguousRef::split(part);
    let (mat, mt) = ContiguousRef::split(mat);
    let (den, dnt) = ContiguousRef::split(den);
    let (st, stt) = ContiguousRef::split(st);
    let acc = acc.bypass_change_detection();
    let en = en.bypass_change_detection();
    let n = kin.len();
    // The constitutive pass of this step left every row's record, unless a column it read
    // was written since (through `Mut`: an extension between the two, or a test).
    let written = [kt, pt, mt, dnt, stt]
        .iter()
        .any(|t| t.summary_tick_is_changed().unwrap_or(true));
    let passed = records
        .as_deref()
        .filter(|r| !written && r.step == clock.step && r.data.len() == n);
    let pd: &[PairData] = match passed {
        Some(r) => &r.data,
        None => {
            buf.0.resize(n, PairData::default());
            // With the gradient correction, the strain-rate system of this step left
            // C = M⁻ᵀ per particle.
            let lc = nl.correction(&cfg, n);
            buf.0.par_iter_mut().enumerate().for_each(|(i, d)| {
                *d = PairData::of(
                    &kin[i],
                    &part[i],
                    &mat[i],
                    &den[i],
                    &st[i],
                    lc.map(|l| &l[i]),
                );
            });
            &buf.0
        }
    };
    let k = cfg.kernel;
    let c = PairConst {
        r2max: k.support2(),
        h: k.h,
        alpha: cfg.alpha,
        beta: cfg.beta,
        inv_wdx: 1.0 / cfg.w_dx,
        art_n: cfg.art_n,
        simd: cfg.simd,
        avx2: cfg.avx2,
        avx512: cfg.avx512,
    };
    // powf costs tens of ns per pair; the usual n = 4 is two squarings.
    // The density pass of this step stored the kernel values; a schedule without it (or a
    // lone momentum system) evaluates them here.
    let stored = nl.active_fresh && nl.active_count.len() == n;
    match (cfg.art_eps > 0.0, cfg.art_n == 4.0, stored) {
        (true, true, true) => sums::<true, true, true>(&nl, pd, k, &c, &mut scr),
        (true, false, true) => sums::<true, false, true>(&nl, pd, k, &c, &mut scr),
        (false, _, true) => sums::<false, false, true>(&nl, pd, k, &c, &mut scr),
        (true, true, false) => sums::<true, true, false>(&nl, pd, k, &c, &mut scr),
        (true, false, false) => sums::<true, false, false>(&nl, pd, k, &c, &mut scr),
        (false, _, false) => sums::<false, false, false>(&nl, pd, k, &c, &mut scr),
    }
    pair_finish(&scr, acc, en, |i, t, a, e| {
        if !dmg[i].valid {
            a.a = DVec2::ZERO;
            e.de = 0.0;
            return;
        }
        a.a = DVec2::new(t[0], t[1]);
        let (tau, d) = (&st[i].tau, &sr[i].d);
        e.de = 0.5 * t[2] + (tau[0] * d[0] + tau[1] * d[1] + 2.0 * tau[3] * d[2]) / den[i].rho;
    });
}

/// The symmetric tensor `s` (xx, yy, xy) times the row-major 2×2 matrix `c`, row-major.
#[inline(always)]
fn times(s: &[f64; 3], c: &[f64; 4]) -> [f64; 4] {
    [
        s[0] * c[0] + s[2] * c[2],
        s[0] * c[1] + s[2] * c[3],
        s[2] * c[0] + s[1] * c[2],
        s[2] * c[1] + s[1] * c[3],
    ]
}

/// Constants of the momentum pair loop.
struct PairConst {
    r2max: f64,
    h: f64,
    alpha: f64,
    beta: f64,
    inv_wdx: f64,
    art_n: f64,
    /// The stored pairs in SSE2 lanes ([`lanes`]).
    #[cfg_attr(
        not(target_arch = "x86_64"),
        expect(dead_code, reason = "x86-64 lanes only")
    )]
    simd: bool,
    /// The lanes four pairs at a time (AVX2, found on this processor at set-up).
    #[cfg_attr(
        not(target_arch = "x86_64"),
        expect(dead_code, reason = "x86-64 lanes only")
    )]
    avx2: bool,
    /// The four-lane rows compiled for AVX-512VL (found on this processor at set-up).
    #[cfg_attr(
        not(target_arch = "x86_64"),
        expect(dead_code, reason = "x86-64 lanes only")
    )]
    avx512: bool,
}

/// Per particle [a_x, a_y, Σ energy term] over its pairs: with `STORED`, the pairs inside the
/// support that the density pass of this step kept, with their kernel values
/// ([`pair_pass_active`], no distance test); otherwise every listed pair, through the kernel.
fn sums<const ART: bool, const POW4: bool, const STORED: bool>(
    nl: &NeighborList,
    pd: &[PairData],
    k: crate::kernel::CubicSpline,
    c: &PairConst,
    scr: &mut PairScratch<[f64; 3]>,
) {
    #[cfg(target_arch = "x86_64")]
    if STORED && c.simd && (!ART || POW4) {
        pair_pass_active_rows(
            nl,
            pd.len(),
            scr,
            |i| &pd[i],
            // SAFETY: `avx512` is set only where the processor was found to have AVX2,
            // AVX-512F and AVX-512VL, `avx2` only where it has AVX2 (`SimConfig`); SSE2 is
            // part of every x86-64 target.
            |&di, row, ai, buf, lo| unsafe {
                if c.avx512 {
                    lanes::row4_evex::<ART>(di, pd, row, c, ai, buf, lo)
                } else if c.avx2 {
                    lanes::row4::<ART>(di, pd, row, c, ai, buf, lo)
                } else {
                    lanes::row::<ART>(di, pd, row, c, ai, buf, lo)
                }
            },
        );
        return;
    }
    if STORED {
        pair_pass_active(
            nl,
            pd.len(),
            scr,
            |i| &pd[i],
            |&di, j, w, f, ai, aj| pair_terms::<ART, POW4>(di, &pd[j], w, f, c, ai, aj),
        );
    } else {
        pair_pass(
            nl,
            pd.len(),
            scr,
            |i| &pd[i],
            |&di, j, _, ai, aj| {
                let dj = &pd[j];
                let r2 = (di.x - dj.x).length_squared();
                if r2 >= c.r2max {
                    return;
                }
                let (w, f) = k.w_and_f(r2);
                pair_terms::<ART, POW4>(di, dj, w, f, c, ai, aj)
            },
        );
    }
}

/// The pair's terms of (17) and (18), added to both particles' sums.
#[inline(always)]
fn pair_terms<const ART: bool, const POW4: bool>(
    di: &PairData,
    dj: &PairData,
    w: f64,
    f: f64,
    c: &PairConst,
    ai: &mut [f64; 3],
    aj: &mut [f64; 3],
) {
    let h = c.h;
    {
        let xij = di.x - dj.x;
        let g = xij * f;
        let mut sxx = di.s[0] + dj.s[0];
        let mut sxy = di.s[1] + dj.s[1];
        let mut syx = di.s[2] + dj.s[2];
        let mut syy = di.s[3] + dj.s[3];
        if ART {
            let x = w * c.inv_wdx;
            let f = if POW4 {
                let x2 = x * x;
                x2 * x2
            } else {
                x.powf(c.art_n)
            };
            sxx += f * (di.art[0] + dj.art[0]);
            sxy += f * (di.art[1] + dj.art[1]);
            syx += f * (di.art[2] + dj.art[2]);
            syy += f * (di.art[3] + dj.art[3]);
        }
        let vij = di.v - dj.v;
        let pv = viscosity(
            vij,
            xij,
            h,
            0.5 * (di.c0 + dj.c0),
            0.5 * (di.rho + dj.rho),
            c.alpha,
            c.beta,
        );
        sxx -= pv;
        syy -= pv;
        let fx = sxx * g.x + sxy * g.y;
        let fy = syx * g.x + syy * g.y;
        let e = (di.p + dj.p + pv) * vij.dot(g);
        let (mi, mj) = (di.mass, dj.mass);
        ai[0] += mj * fx;
        ai[1] += mj * fy;
        ai[2] += mj * e;
        aj[0] -= mi * fx;
        aj[1] -= mi * fy;
        aj[2] += mi * e;
    }
}

/// The stored-pair loop of [`pair_terms`] two pairs at a time, in the two f64 lanes of an
/// SSE2 register (see the module doc).
#[cfg(target_arch = "x86_64")]
mod lanes {
    use super::{PairConst, PairData, pair_terms};
    use crate::kernel::x2::{add_to, gather2, hi};
    use crate::resources::ActivePair;
    use std::arch::x86_64::*;

    /// [`pair_terms`] over one row's stored pairs (`ART`: with the artificial stress, n = 4):
    /// pairs two by two, the odd last one by the scalar code. Each lane computes a pair's
    /// terms with the scalar expressions; i's sums are kept per lane and added at the row's
    /// end (the only change of order), j's are added pair by pair.
    #[target_feature(enable = "sse2")]
    #[inline]
    pub fn row<const ART: bool>(
        di: &PairData,
        pd: &[PairData],
        row: &[ActivePair],
        c: &PairConst,
        ai: &mut [f64; 3],
        buf: &mut [[f64; 3]],
        lo: usize,
    ) {
        rest_of_row::<ART>(di, pd, row, c, [_mm_setzero_pd(); 3], ai, buf, lo);
    }

    /// The rest of a row from the lane sums `acc` so far: its pairs two by two
    /// ([`pairs2`]), i's lane sums added to `ai`, then the odd last pair (if any) by the
    /// scalar code.
    #[target_feature(enable = "sse2")]
    #[inline]
    #[expect(
        clippy::too_many_arguments,
        reason = "the row's inputs, as the closure has them"
    )]
    fn rest_of_row<const ART: bool>(
        di: &PairData,
        pd: &[PairData],
        rest: &[ActivePair],
        c: &PairConst,
        mut acc: [__m128d; 3],
        ai: &mut [f64; 3],
        buf: &mut [[f64; 3]],
        lo: usize,
    ) {
        let n2 = rest.len() / 2 * 2;
        let (pairs, tail) = rest.split_at(n2);
        pairs2::<ART>(di, pd, pairs, c, &mut acc, buf, lo);
        for k in 0..3 {
            ai[k] += _mm_cvtsd_f64(acc[k]) + hi(acc[k]);
        }
        for e in tail {
            let j = e.j as usize;
            pair_terms::<ART, true>(di, &pd[j], e.w, e.f, c, ai, &mut buf[j - lo]);
        }
    }

    /// Defines `$name`, the body below compiled with the target features `$feat`: the
    /// plain AVX2 build and the same rows for AVX-512VL (the EVEX encoding's 32 vector
    /// registers, which spill less; the same instructions' arithmetic, the same bits).
    macro_rules! four_lane_row {
        ($(#[$m:meta])* $name:ident, $feat:literal) => {
            $(#[$m])*
            #[target_feature(enable = $feat)]
            #[inline]
            pub fn $name<const ART: bool>(
                di: &PairData,
                pd: &[PairData],
                row: &[ActivePair],
                c: &PairConst,
                ai: &mut [f64; 3],
                buf: &mut [[f64; 3]],
                lo: usize,
            ) {
                use crate::kernel::x4::{gather, halves, lanes, unzip, zip};
                let b = _mm256_set1_pd;
                let (s0, s1, s2, s3) = (b(di.s[0]), b(di.s[1]), b(di.s[2]), b(di.s[3]));
                let (r0, r1, r2, r3) = (b(di.art[0]), b(di.art[1]), b(di.art[2]), b(di.art[3]));
                let (xi, yi, vxi, vyi) = (b(di.x.x), b(di.x.y), b(di.v.x), b(di.v.y));
                let (rhoi, c0i, pi) = (b(di.rho), b(di.c0), b(di.p));
                let half = b(0.5);
                let h = b(c.h);
                let eps = b(0.01 * c.h * c.h);
                let (alpha, beta, iw) = (b(c.alpha), b(c.beta), b(c.inv_wdx));
                // mᵢ and −mᵢ, for j's terms.
                let (mi, nmi) = (b(di.mass), b(-di.mass));
                let mut acc = [_mm_setzero_pd(); 3];
                let n4 = row.len() / 4 * 4;
                for e in row[..n4].chunks_exact(4) {
                    let j = [
                        e[0].j as usize,
                        e[1].j as usize,
                        e[2].j as usize,
                        e[3].j as usize,
                    ];
                    // The neighbours' records, 32 bytes at a time, transposed into fields.
                    let d = [
                        pd[j[0]].groups(),
                        pd[j[1]].groups(),
                        pd[j[2]].groups(),
                        pd[j[3]].groups(),
                    ];
                    let [xj, yj, vxj, vyj] = gather(d, 3);
                    let [rhoj, c0j, mj, pj] = gather(d, 2);
                    let sj = gather(d, 0);
                    let aj = if ART {
                        gather(d, 1)
                    } else {
                        [_mm256_setzero_pd(); 4]
                    };
                    let (w, f) = unzip([e[0].wf(), e[1].wf(), e[2].wf(), e[3].wf()]);
                    let xx = _mm256_sub_pd(xi, xj);
                    let xy = _mm256_sub_pd(yi, yj);
                    let gx = _mm256_mul_pd(xx, f);
                    let gy = _mm256_mul_pd(xy, f);
                    let x = _mm256_mul_pd(w, iw);
                    let x2 = _mm256_mul_pd(x, x);
                    let f4 = _mm256_mul_pd(x2, x2);
                    let t = |si: __m256d, k: usize, ri: __m256d| {
                        let s = _mm256_add_pd(si, sj[k]);
                        if ART {
                            _mm256_add_pd(s, _mm256_mul_pd(f4, _mm256_add_pd(ri, aj[k])))
                        } else {
                            s
                        }
                    };
                    let mut sxx = t(s0, 0, r0);
                    let sxy = t(s1, 1, r1);
                    let syx = t(s2, 2, r2);
                    let mut syy = t(s3, 3, r3);
                    let vx = _mm256_sub_pd(vxi, vxj);
                    let vy = _mm256_sub_pd(vyi, vyj);
                    let vdx = _mm256_add_pd(_mm256_mul_pd(vx, xx), _mm256_mul_pd(vy, xy));
                    let dd = _mm256_add_pd(
                        _mm256_add_pd(_mm256_mul_pd(xx, xx), _mm256_mul_pd(xy, xy)),
                        eps,
                    );
                    let hv = _mm256_mul_pd(h, vdx);
                    let cm = _mm256_mul_pd(half, _mm256_add_pd(c0i, c0j));
                    let rm = _mm256_mul_pd(half, _mm256_add_pd(rhoi, rhoj));
                    let num = _mm256_mul_pd(
                        hv,
                        _mm256_sub_pd(
                            _mm256_mul_pd(beta, hv),
                            _mm256_mul_pd(_mm256_mul_pd(alpha, cm), dd),
                        ),
                    );
                    let pv = _mm256_div_pd(num, _mm256_mul_pd(_mm256_mul_pd(dd, dd), rm));
                    let pv = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(vdx, _mm256_setzero_pd()), pv);
                    sxx = _mm256_sub_pd(sxx, pv);
                    syy = _mm256_sub_pd(syy, pv);
                    let fx = _mm256_add_pd(_mm256_mul_pd(sxx, gx), _mm256_mul_pd(sxy, gy));
                    let fy = _mm256_add_pd(_mm256_mul_pd(syx, gx), _mm256_mul_pd(syy, gy));
                    let en = _mm256_mul_pd(
                        _mm256_add_pd(_mm256_add_pd(pi, pj), pv),
                        _mm256_add_pd(_mm256_mul_pd(vx, gx), _mm256_mul_pd(vy, gy)),
                    );
                    for (k, v) in [fx, fy, en].into_iter().enumerate() {
                        let (l, u) = halves(_mm256_mul_pd(mj, v));
                        acc[k] = _mm_add_pd(_mm_add_pd(acc[k], l), u);
                    }
                    // j's terms, −mᵢ f and +mᵢ e: bⱼ − mᵢf is bⱼ + (−mᵢ)f to the bit, so the force
                    // goes in as one two-lane add per pair.
                    let fxy = zip(_mm256_mul_pd(nmi, fx), _mm256_mul_pd(nmi, fy));
                    let en = lanes(_mm256_mul_pd(mi, en));
                    for l in 0..4 {
                        let bj = &mut buf[j[l] - lo];
                        // SAFETY: the buffer row holds three f64; the first two are added to.
                        unsafe { add_to(bj.as_mut_ptr(), fxy[l]) };
                        bj[2] += en[l];
                    }
                }
                rest_of_row::<ART>(di, pd, &row[n4..], c, acc, ai, buf, lo);
            }

        };
    }

    four_lane_row!(
        /// [`row`] over four pairs at a time in the lanes of an AVX register, then as [`row`]:
        /// the same bits. Each lane computes its pair's terms with [`pairs2`]'s expressions, and
        /// i's four lane sums are added into [`pairs2`]'s two, the lower half then the upper
        /// (the order in which [`pairs2`] would have added those four pairs); j's are added pair
        /// by pair.
        ///
        /// # Safety
        /// The processor must have AVX2.
        row4,
        "avx2"
    );
    four_lane_row!(
        /// [`row4`] compiled for AVX-512VL: the same bits.
        ///
        /// # Safety
        /// The processor must have AVX2, AVX-512F and AVX-512VL.
        row4_evex,
        "avx2,avx512f,avx512vl"
    );

    /// The pairs of `pairs` (an even number) two at a time, i's terms added to the lane sums
    /// `acc`, j's to `buf`.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn pairs2<const ART: bool>(
        di: &PairData,
        pd: &[PairData],
        pairs: &[ActivePair],
        c: &PairConst,
        acc: &mut [__m128d; 3],
        buf: &mut [[f64; 3]],
        lo: usize,
    ) {
        let b = _mm_set1_pd;
        let (s0, s1, s2, s3) = (b(di.s[0]), b(di.s[1]), b(di.s[2]), b(di.s[3]));
        let (r0, r1, r2, r3) = (b(di.art[0]), b(di.art[1]), b(di.art[2]), b(di.art[3]));
        let (xi, yi, vxi, vyi) = (b(di.x.x), b(di.x.y), b(di.v.x), b(di.v.y));
        let (rhoi, c0i, pi) = (b(di.rho), b(di.c0), b(di.p));
        let half = b(0.5);
        let h = b(c.h);
        let eps = b(0.01 * c.h * c.h);
        let (alpha, beta, iw) = (b(c.alpha), b(c.beta), b(c.inv_wdx));
        let (mi, nmi) = (b(di.mass), b(-di.mass));
        let [mut ax, mut ay, mut ae] = *acc;
        for e in pairs.chunks_exact(2) {
            let (j1, j2) = (e[0].j as usize, e[1].j as usize);
            let (g1, g2) = (pd[j1].groups(), pd[j2].groups());
            // The two neighbours' fields, 16 bytes of a record at a time.
            // SAFETY: each pointer is to two consecutive f64 of a record.
            let field = |g: usize, o: usize| unsafe {
                gather2(g1[g].as_ptr().add(o), g2[g].as_ptr().add(o))
            };
            // SAFETY: as `field`, W and f of each stored pair.
            let (w, f) = unsafe { gather2(e[0].wf().as_ptr(), e[1].wf().as_ptr()) };
            let (xj, yj) = field(3, 0);
            let (vxj, vyj) = field(3, 2);
            let (rhoj, c0j) = field(2, 0);
            let (mj, pj) = field(2, 2);
            let (sj0, sj1) = field(0, 0);
            let (sj2, sj3) = field(0, 2);
            let sj = [sj0, sj1, sj2, sj3];
            let aj = if ART {
                let (a0, a1) = field(1, 0);
                let (a2, a3) = field(1, 2);
                [a0, a1, a2, a3]
            } else {
                [_mm_setzero_pd(); 4]
            };
            let xx = _mm_sub_pd(xi, xj);
            let xy = _mm_sub_pd(yi, yj);
            let gx = _mm_mul_pd(xx, f);
            let gy = _mm_mul_pd(xy, f);
            // (Sᵢ + Sⱼ) + fⁿ(R̃ᵢ + R̃ⱼ), fⁿ = (W/W(dx))⁴ as two squarings.
            let x = _mm_mul_pd(w, iw);
            let x2 = _mm_mul_pd(x, x);
            let f4 = _mm_mul_pd(x2, x2);
            let t = |si: __m128d, k: usize, ri: __m128d| {
                let s = _mm_add_pd(si, sj[k]);
                if ART {
                    _mm_add_pd(s, _mm_mul_pd(f4, _mm_add_pd(ri, aj[k])))
                } else {
                    s
                }
            };
            let mut sxx = t(s0, 0, r0);
            let sxy = t(s1, 1, r1);
            let syx = t(s2, 2, r2);
            let mut syy = t(s3, 3, r3);
            let vx = _mm_sub_pd(vxi, vxj);
            let vy = _mm_sub_pd(vyi, vyj);
            // Viscosity, as `super::viscosity`.
            let vdx = _mm_add_pd(_mm_mul_pd(vx, xx), _mm_mul_pd(vy, xy));
            let d = _mm_add_pd(_mm_add_pd(_mm_mul_pd(xx, xx), _mm_mul_pd(xy, xy)), eps);
            let hv = _mm_mul_pd(h, vdx);
            let cm = _mm_mul_pd(half, _mm_add_pd(c0i, c0j));
            let rm = _mm_mul_pd(half, _mm_add_pd(rhoi, rhoj));
            let num = _mm_mul_pd(
                hv,
                _mm_sub_pd(_mm_mul_pd(beta, hv), _mm_mul_pd(_mm_mul_pd(alpha, cm), d)),
            );
            let pv = _mm_div_pd(num, _mm_mul_pd(_mm_mul_pd(d, d), rm));
            let pv = _mm_and_pd(_mm_cmplt_pd(vdx, _mm_setzero_pd()), pv);
            sxx = _mm_sub_pd(sxx, pv);
            syy = _mm_sub_pd(syy, pv);
            let fx = _mm_add_pd(_mm_mul_pd(sxx, gx), _mm_mul_pd(sxy, gy));
            let fy = _mm_add_pd(_mm_mul_pd(syx, gx), _mm_mul_pd(syy, gy));
            let en = _mm_mul_pd(
                _mm_add_pd(_mm_add_pd(pi, pj), pv),
                _mm_add_pd(_mm_mul_pd(vx, gx), _mm_mul_pd(vy, gy)),
            );
            ax = _mm_add_pd(ax, _mm_mul_pd(mj, fx));
            ay = _mm_add_pd(ay, _mm_mul_pd(mj, fy));
            ae = _mm_add_pd(ae, _mm_mul_pd(mj, en));
            // j's terms, as in [`row4`]: bⱼ + (−mᵢ)f as one two-lane add per pair.
            let (nfx, nfy) = (_mm_mul_pd(nmi, fx), _mm_mul_pd(nmi, fy));
            let en = _mm_mul_pd(mi, en);
            let b1 = &mut buf[j1 - lo];
            // SAFETY: the buffer row holds three f64; the first two are added to.
            unsafe { add_to(b1.as_mut_ptr(), _mm_unpacklo_pd(nfx, nfy)) };
            b1[2] += _mm_cvtsd_f64(en);
            let b2 = &mut buf[j2 - lo];
            // SAFETY: as for `b1`.
            unsafe { add_to(b2.as_mut_ptr(), _mm_unpackhi_pd(nfx, nfy)) };
            b2[2] += hi(en);
        }
        *acc = [ax, ay, ae];
    }
}
