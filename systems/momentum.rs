//! Momentum equation (17) with Monaghan artificial viscosity and Gray–Monaghan–Swift
//! artificial stress, and the energy equation (18).
//!
//! dvᵢ/dt = Σⱼ mⱼ [σᵢ/ρᵢ² + σⱼ/ρⱼ² + (R̃ᵢ + R̃ⱼ) fᵢⱼⁿ − Πᵢⱼ I] · ∇ᵢWᵢⱼ,  σ = −P I + τ,
//! Πᵢⱼ = (−α c̄ μᵢⱼ + β μᵢⱼ²)/ρ̄ᵢⱼ for vᵢⱼ·xᵢⱼ < 0, μᵢⱼ = h vᵢⱼ·xᵢⱼ/(rᵢⱼ² + 0.01h²),
//! fᵢⱼ = W(rᵢⱼ)/W(dx), R̃ = R/ρ² from the tensile principal stresses (see constitutive);
//! deᵢ/dt = ½ Σⱼ mⱼ Πᵢⱼ vᵢⱼ·∇ᵢWᵢⱼ (the viscosity's heat), zero for an invalid particle,
//! and the power of the artificial stress ½ Σⱼ mⱼ vᵢⱼ·fᵢⱼⁿ(R̃ᵢ + R̃ⱼ)∇ᵢWᵢⱼ (`Energy::de_art`,
//! summed into [`ArtificialStressWork`] for the energy audit, not into e).
//!
//! The pressure and deviatoric work of (18), ½ Σⱼ mⱼ (Pᵢ/ρᵢ² + Pⱼ/ρⱼ²) vᵢⱼ·∇ᵢWᵢⱼ + τᵢ:ε̇ᵢ/ρᵢ,
//! are booked into e by the constitutive pass over the drift that made them, by the
//! trapezoidal rule ([`crate::systems::constitutive::drift_work`], docs/physics.md §2.7). An
//! extension that adds to de/dt (adiabatic heating, say) goes in
//! [`crate::schedule::SphSet::Energy`], after this system and the contacts.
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
    Acceleration, Damage, Density, Energy, Kinematics, Material, Particle, Stress,
};
use crate::lanes::{Lane, Width};
use crate::particle_table;
use crate::resources::{ArtificialStressWork, NeighborList, SimClock, SimConfig};
use crate::systems::neighbors::{PairScratch, pair_finish, pair_pass, pair_pass_active_rows};
use bevy_ecs::change_detection::ContiguousRef;
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

mod lanes;

/// Monaghan viscosity Πᵢⱼ (zero for separating pairs).
///
/// Computed for every pair and selected, without a branch on the sign of vᵢⱼ·xᵢⱼ: in a
/// sheared flow approaching and separating pairs alternate at random, and a mispredicted
/// branch costs more than the arithmetic. One division: Π = hvₓ(βhvₓ − αc̄d)/(d²ρ̄) with
/// vₓ = vᵢⱼ·xᵢⱼ and d = r² + 0.01h², which is (−αc̄μ + βμ²)/ρ̄ with μ = hvₓ/d rearranged. See
/// `docs/decisions/0003-pair-passes-keep-the-pairs-inside-the-support.md`.
#[inline(always)]
pub fn viscosity<L: Lane>(
    vij: [L; 2],
    xij: [L; 2],
    h: f64,
    c: L,
    rho: L,
    alpha: f64,
    beta: f64,
) -> L {
    let b = L::splat;
    let vx = vij[0] * xij[0] + vij[1] * xij[1];
    let d = xij[0] * xij[0] + xij[1] * xij[1] + b(0.01 * h * h);
    let hv = b(h) * vx;
    let pv = hv * (b(beta) * hv - b(alpha) * c * d) / (d * d * rho);
    L::select(vx.lt(b(0.0)), pv, b(0.0))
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
    /// Unused: keeps the record sixteen f64, so that [`PairData::groups`] reads no padding.
    pub spare: f64,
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
    assert!(offset_of!(PairData, spare) == 88);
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
            spare: 0.0,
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
#[expect(clippy::too_many_arguments, reason = "a system's parameters")]
pub fn momentum(
    mut q: Query<(
        Ref<Kinematics>,
        Ref<Particle>,
        Ref<Material>,
        Ref<Density>,
        Ref<Stress>,
        &Damage,
        &mut Acceleration,
        &mut Energy,
    )>,
    nl: Res<NeighborList>,
    cfg: Res<SimConfig>,
    clock: Res<SimClock>,
    records: Option<Res<MomentumRecords>>,
    mut buf: Local<PairBuffer>,
    mut scr: Local<PairScratch<[f64; 4]>>,
    art_work: Option<ResMut<ArtificialStressWork>>,
) {
    let Some((kin, part, mat, den, st, dmg, mut acc, mut en)) = particle_table!(q) else {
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
        width: Width::new(cfg.simd, cfg.avx2, cfg.avx512),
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
            e.de_art = 0.0;
            return;
        }
        a.a = DVec2::new(t[0], t[1]);
        e.de = 0.5 * t[2];
        e.de_art = 0.5 * t[3];
    });
    if let Some(mut art_work) = art_work {
        art_work.power = match cfg.art_eps > 0.0 {
            true => crate::systems::ordered_sum(n, |i| part[i].mass * en[i].de_art),
            false => 0.0,
        };
    }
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
#[derive(Clone, Copy)]
struct PairConst {
    r2max: f64,
    h: f64,
    alpha: f64,
    beta: f64,
    inv_wdx: f64,
    art_n: f64,
    /// How many stored pairs at a time ([`Width::new`] of `numerics.simd`, `avx2`,
    /// `avx512`).
    width: Width,
}

/// Per particle [a_x, a_y, Σ energy term] over its pairs: with `STORED`, the pairs inside the
/// support that the density pass of this step kept, with their kernel values
/// ([`pair_pass_active_rows`], no distance test), `c.width` at a time where the artificial
/// stress is off or has n = 4 (one at a time otherwise); without, every listed pair, through
/// the kernel, one at a time.
fn sums<const ART: bool, const POW4: bool, const STORED: bool>(
    nl: &NeighborList,
    pd: &[PairData],
    k: crate::kernel::CubicSpline,
    c: &PairConst,
    scr: &mut PairScratch<[f64; 4]>,
) {
    if STORED {
        let width = match !ART || POW4 {
            true => c.width,
            false => Width::Scalar,
        };
        pair_pass_active_rows(
            nl,
            pd.len(),
            scr,
            |i| &pd[i],
            |&di, row, ai, buf, lo| {
                let r = lanes::Row::<ART, POW4> {
                    di: *di,
                    pd,
                    row,
                    buf,
                    lo,
                    c: *c,
                };
                crate::systems::lanes::row(width, r, row.len(), ai)
            },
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
                pair_terms::<f64, ART, POW4>(
                    &RecLanes::splat(di),
                    &RecLanes::splat(dj),
                    w,
                    f,
                    c,
                    ai,
                    std::slice::from_mut(aj),
                    [0],
                );
            },
        );
    }
}

/// A particle's [`PairData`], one particle per lane of `L` (or one particle in every lane).
#[derive(Clone, Copy)]
struct RecLanes<L> {
    s: [L; 4],
    art: [L; 4],
    rho: L,
    c0: L,
    mass: L,
    x: [L; 2],
    v: [L; 2],
}

impl<L: Lane> RecLanes<L> {
    /// `d` in every lane.
    #[inline(always)]
    fn splat(d: &PairData) -> Self {
        let b = L::splat;
        RecLanes {
            s: [b(d.s[0]), b(d.s[1]), b(d.s[2]), b(d.s[3])],
            art: [b(d.art[0]), b(d.art[1]), b(d.art[2]), b(d.art[3])],
            rho: b(d.rho),
            c0: b(d.c0),
            mass: b(d.mass),
            x: [b(d.x.x), b(d.x.y)],
            v: [b(d.v.x), b(d.v.y)],
        }
    }

    /// Record `d[l]` in lane `l`, 32 bytes at a time ([`Lane::gather`]); the artificial
    /// stress only with `art`.
    #[inline(always)]
    fn gather(d: L::Per<&PairData>, art: bool) -> Self {
        let g = L::per(|l| d[l].groups());
        let [x, y, vx, vy] = L::gather(g, 3);
        let [rho, c0, mass, _] = L::gather(g, 2);
        RecLanes {
            s: L::gather(g, 0),
            art: match art {
                true => L::gather(g, 1),
                false => [L::splat(0.0); 4],
            },
            rho,
            c0,
            mass,
            x: [x, y],
            v: [vx, vy],
        }
    }
}

/// The pair's terms of (17) and (18), one pair per lane of `L` (i the row's particle, j the
/// lane's neighbour, W and (dW/dr)/r of the pair): i's added to `sum`, j's to `bj[j]`.
///
/// j's force terms go in as (−mᵢ)f: bⱼ − mᵢf is bⱼ + (−mᵢ)f to the bit.
#[expect(
    clippy::too_many_arguments,
    reason = "the pair's inputs and both particles' sums"
)]
#[inline(always)]
fn pair_terms<L: Lane, const ART: bool, const POW4: bool>(
    di: &RecLanes<L>,
    dj: &RecLanes<L>,
    w: L,
    f: L,
    c: &PairConst,
    sum: &mut [L::Sum; 4],
    bj: &mut [[f64; 4]],
    j: L::Per<usize>,
) {
    let b = L::splat;
    let xij = [di.x[0] - dj.x[0], di.x[1] - dj.x[1]];
    let (gx, gy) = (xij[0] * f, xij[1] * f);
    // (Sᵢ + Sⱼ) + fⁿ(R̃ᵢ + R̃ⱼ), fⁿ = (W/W(dx))ⁿ, n = 4 as two squarings.
    let fa = if ART {
        let x = w * b(c.inv_wdx);
        if POW4 {
            let x2 = x * x;
            x2 * x2
        } else {
            x.powf(c.art_n)
        }
    } else {
        b(0.0)
    };
    let mut t = [b(0.0); 4];
    let vij = [di.v[0] - dj.v[0], di.v[1] - dj.v[1]];
    // The power of the artificial stress on the pair, vᵢⱼ·fⁿ(R̃ᵢ + R̃ⱼ)∇ᵢWᵢⱼ per mᵢmⱼ.
    let mut ea = b(0.0);
    for (k, tk) in t.iter_mut().enumerate() {
        *tk = di.s[k] + dj.s[k];
        if ART {
            let a = fa * (di.art[k] + dj.art[k]);
            *tk = *tk + a;
            ea = ea + vij[k / 2] * a * [gx, gy][k % 2];
        }
    }
    let [mut sxx, sxy, syx, mut syy] = t;
    let pv = viscosity(
        vij,
        xij,
        c.h,
        b(0.5) * (di.c0 + dj.c0),
        b(0.5) * (di.rho + dj.rho),
        c.alpha,
        c.beta,
    );
    sxx = sxx - pv;
    syy = syy - pv;
    let fx = sxx * gx + sxy * gy;
    let fy = syx * gx + syy * gy;
    let e = pv * (vij[0] * gx + vij[1] * gy);
    L::sum_add(&mut sum[0], dj.mass * fx);
    L::sum_add(&mut sum[1], dj.mass * fy);
    L::sum_add(&mut sum[2], dj.mass * e);
    if ART {
        L::sum_add(&mut sum[3], dj.mass * ea);
    }
    let nmi = -di.mass;
    L::scatter_add(
        [nmi * fx, nmi * fy, di.mass * e, di.mass * ea],
        bj,
        j,
        [true, true, true, ART],
    );
}
