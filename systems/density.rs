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
//! each pair visited once ([`crate::systems::neighbors::pair_pass_compact`], which also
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
//! in lanes ([`lanes`], see [`crate::systems::neighbors`]).
//!
//! References: J.J. Monaghan, Rep. Prog. Phys. 68 (2005) 1703, eq. (2.19); the paper's
//! eqs. (4), (5).

use crate::components::{Damage, Density, Kinematics, Material, Particle, StrainRate};
use crate::particle_table;
use crate::resources::{NeighborList, SimClock, SimConfig};
use crate::systems::neighbors::{PairRec, PairScratch, pack, pair_finish, pair_pass_compact};
use bevy_ecs::prelude::*;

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
    match (delta > 0.0, fuse) {
        #[cfg(target_arch = "x86_64")]
        (diff, true) if cfg.simd => {
            let wide = (cfg.avx2, cfg.avx512);
            if diff {
                lanes::sums::<true>(nl, &rec, k, &mut scr, wide)
            } else {
                lanes::sums::<false>(nl, &rec, k, &mut scr, wide)
            }
        }
        (true, true) => sums::<true, true>(nl, &rec, k, &mut scr),
        (true, false) => sums::<true, false>(nl, &rec, k, &mut scr),
        (false, true) => sums::<false, true>(nl, &rec, k, &mut scr),
        (false, false) => sums::<false, false>(nl, &rec, k, &mut scr),
    }
    // [continuity sum, diffusion sum, −Σ Vⱼ vᵢⱼ ⊗ ∇ᵢWᵢⱼ] per particle; the density (read
    // above as ρⁿ⁻¹) is updated only now.
    pair_finish(&scr, den, sr, |i, t, d, s| {
        let m = &mat[i];
        if !dmg[i].valid {
            d.drho = 0.0;
            d.p = m.c0 * m.c0 * (d.rho - m.rho0);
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
        d.p = m.c0 * m.c0 * (d.rho - m.rho0);
    });
}

/// Keeps the pairs inside the support with (W, (dW/dr)/r) in `nl.active`; continuity sums Σⱼ mⱼ vᵢⱼ·∇ᵢWᵢⱼ, with `DIFF` Σⱼ Vⱼ ψᵢⱼ·∇ᵢWᵢⱼ / (δ h c₀), and with
/// `GRAD` the velocity gradient −Σⱼ Vⱼ vᵢⱼ ⊗ ∇ᵢWᵢⱼ (row-major, see
/// [`crate::systems::strain_rate`]).
///
/// A pair outside the support (the skin of the list) is dropped before the arithmetic and
/// not kept (see [`pair_pass_compact`]).
fn sums<const DIFF: bool, const GRAD: bool>(
    nl: &mut NeighborList,
    rec: &[PairRec],
    k: crate::kernel::CubicSpline,
    scr: &mut PairScratch<[f64; 6]>,
) {
    let r2max = k.support2();
    let eps2 = 0.01 * k.h * k.h;
    pair_pass_compact(
        nl,
        rec.len(),
        scr,
        |i| rec[i],
        r2max,
        |ri, j| (ri.x - rec[j].x).length_squared(),
        |ri, j, r2, ai, aj| pair_sums::<DIFF, GRAD>(ri, &rec[j], r2, k, eps2, ai, aj),
    );
}

/// One pair's terms of [`sums`], added to both particles' sums: r² in, (W, (dW/dr)/r) out.
#[inline(always)]
fn pair_sums<const DIFF: bool, const GRAD: bool>(
    ri: &PairRec,
    rj: &PairRec,
    r2: f64,
    k: crate::kernel::CubicSpline,
    eps2: f64,
    ai: &mut [f64; 6],
    aj: &mut [f64; 6],
) -> (f64, f64) {
    let xij = ri.x - rj.x;
    let (w, f, inv_d) = if DIFF {
        k.w_f_and_inv(r2, eps2)
    } else {
        let (w, f) = k.w_and_f(r2);
        (w, f, 0.0)
    };
    let g = xij * f;
    let vij = ri.v - rj.v;
    let vg = vij.dot(g);
    ai[0] += rj.m * vg;
    aj[0] += ri.m * vg;
    if GRAD {
        let o = [vij.x * g.x, vij.x * g.y, vij.y * g.x, vij.y * g.y];
        for c in 0..4 {
            ai[2 + c] -= rj.vol * o[c];
            aj[2 + c] -= ri.vol * o[c];
        }
    }
    if DIFF {
        // Vⱼ ψᵢⱼ·∇ᵢW = 2 Vⱼ (ρⱼ − ρᵢ) xⱼᵢ·∇ᵢW/(r² + 0.01h²); for j the same with
        // i ↔ j, which flips the sign of (ρⱼ − ρᵢ) only.
        let t = -2.0 * (rj.rho - ri.rho) * xij.dot(g) * inv_d;
        ai[1] += rj.vol * t;
        aj[1] -= ri.vol * t;
    }
    (w, f)
}

/// [`sums`] with the fused velocity gradient, the kept pairs of each row two at a time in
/// the two f64 lanes of an SSE2 register (`numerics.simd`; see
/// [`crate::systems::neighbors`]).
#[cfg(target_arch = "x86_64")]
mod lanes {
    use crate::kernel::x2::{add_to, gather2, hi, pair};
    use crate::resources::{ActivePair, NeighborList};
    use crate::systems::neighbors::{PairRec, PairScratch, pair_pass_compact_rows};
    use std::arch::x86_64::*;

    /// The continuity, velocity-gradient and (with `DIFF`) diffusion sums of every row;
    /// with `avx2` (`SimConfig::avx2`), four pairs at a time ([`row_sums4`], the same bits),
    /// with `avx512` too the same rows compiled for AVX-512VL ([`row_sums4_evex`]).
    pub fn sums<const DIFF: bool>(
        nl: &mut NeighborList,
        rec: &[PairRec],
        k: crate::kernel::CubicSpline,
        scr: &mut PairScratch<[f64; 6]>,
        (avx2, avx512): (bool, bool),
    ) {
        let eps2 = 0.01 * k.h * k.h;
        pair_pass_compact_rows(
            nl,
            rec.len(),
            scr,
            |i| rec[i],
            k.support2(),
            |ri, j| (ri.x - rec[j].x).length_squared(),
            // SAFETY: `avx512` is set only where the processor was found to have AVX2,
            // AVX-512F and AVX-512VL, `avx2` only where it has AVX2 (`SimConfig`); SSE2 is
            // part of every x86-64 target.
            |ri, row, ai, buf, lo| unsafe {
                if avx512 {
                    row_sums4_evex::<DIFF>(ri, rec, row, k, eps2, ai, buf, lo)
                } else if avx2 {
                    row_sums4::<DIFF>(ri, rec, row, k, eps2, ai, buf, lo)
                } else {
                    row_sums::<DIFF>(ri, rec, row, k, eps2, ai, buf, lo)
                }
            },
        );
    }

    /// Defines `$name`, the body below compiled with the target features `$feat`: the
    /// plain AVX2 build and the same rows for AVX-512VL (the EVEX encoding's 32 vector
    /// registers, which spill less; the same instructions' arithmetic, the same bits).
    macro_rules! four_lane_row_sums {
        ($(#[$m:meta])* $name:ident, $feat:literal) => {
            $(#[$m])*
            #[target_feature(enable = $feat)]
            #[inline]
            #[expect(
                clippy::too_many_arguments,
                reason = "the row's inputs, as the closure has them"
            )]
            fn $name<const DIFF: bool>(
                ri: &PairRec,
                rec: &[PairRec],
                row: &mut [ActivePair],
                k: crate::kernel::CubicSpline,
                eps2: f64,
                ai: &mut [f64; 6],
                buf: &mut [[f64; 6]],
                lo: usize,
            ) {
                use crate::kernel::x4::{gather, halves, quad, transpose, zip};
                let b = _mm256_set1_pd;
                let (xi, yi, vxi, vyi) = (b(ri.x.x), b(ri.x.y), b(ri.v.x), b(ri.v.y));
                // mᵢ and −Vᵢ, for j's terms.
                let (rhoi, mi, nvol) = (b(ri.rho), b(ri.m), b(-ri.vol));
                let mut acc = [_mm_setzero_pd(); 6];
                let n4 = row.len() / 4 * 4;
                let (quads, rest) = row.split_at_mut(n4);
                for e in quads.chunks_exact_mut(4) {
                    let j = [
                        e[0].j as usize,
                        e[1].j as usize,
                        e[2].j as usize,
                        e[3].j as usize,
                    ];
                    // The neighbours' records, 32 bytes at a time, transposed into fields.
                    let d = [
                        rec[j[0]].groups(),
                        rec[j[1]].groups(),
                        rec[j[2]].groups(),
                        rec[j[3]].groups(),
                    ];
                    let [xj, yj, vxj, vyj] = gather(d, 0);
                    let [mj, rhoj, volj, _] = gather(d, 1);
                    let r2 = quad(e[0].w, e[1].w, e[2].w, e[3].w);
                    let (w, f, inv_d) = if DIFF {
                        k.w_f_and_inv_x4(r2, eps2)
                    } else {
                        let (w, f) = k.w_and_f_x4(r2);
                        (w, f, _mm256_setzero_pd())
                    };
                    let xx = _mm256_sub_pd(xi, xj);
                    let xy = _mm256_sub_pd(yi, yj);
                    let gx = _mm256_mul_pd(xx, f);
                    let gy = _mm256_mul_pd(xy, f);
                    let vx = _mm256_sub_pd(vxi, vxj);
                    let vy = _mm256_sub_pd(vyi, vyj);
                    let vg = _mm256_add_pd(_mm256_mul_pd(vx, gx), _mm256_mul_pd(vy, gy));
                    let o = [
                        _mm256_mul_pd(vx, gx),
                        _mm256_mul_pd(vx, gy),
                        _mm256_mul_pd(vy, gx),
                        _mm256_mul_pd(vy, gy),
                    ];
                    let t = if DIFF {
                        let xg = _mm256_add_pd(_mm256_mul_pd(xx, gx), _mm256_mul_pd(xy, gy));
                        _mm256_mul_pd(
                            _mm256_mul_pd(_mm256_mul_pd(b(-2.0), _mm256_sub_pd(rhoj, rhoi)), xg),
                            inv_d,
                        )
                    } else {
                        _mm256_setzero_pd()
                    };
                    // i's terms, added lower half then upper, as [`pairs2`] adds two pairs a time.
                    let mut add = |k: usize, v: __m256d, sub: bool| {
                        let (l, u) = halves(v);
                        acc[k] = if sub {
                            _mm_sub_pd(_mm_sub_pd(acc[k], l), u)
                        } else {
                            _mm_add_pd(_mm_add_pd(acc[k], l), u)
                        };
                    };
                    add(0, _mm256_mul_pd(mj, vg), false);
                    for (c, oc) in o.iter().enumerate() {
                        add(2 + c, _mm256_mul_pd(volj, *oc), true);
                    }
                    if DIFF {
                        add(1, _mm256_mul_pd(volj, t), false);
                    }
                    for (l, v) in zip(w, f).into_iter().enumerate() {
                        // SAFETY: two f64 of the pair's record.
                        unsafe { _mm_storeu_pd(e[l].wf_mut().as_mut_ptr(), v) };
                    }
                    // j's terms [mᵢ vᵢⱼ·∇W, −Vᵢ t, −Vᵢ (vᵢⱼ ⊗ ∇W)]: bⱼ − Vᵢx is bⱼ + (−Vᵢ)x to the
                    // bit, so each pair's six go in as one four-lane and one two-lane add. Without
                    // `DIFF`, t is 0 and bⱼ[1] + (−0) is bⱼ[1].
                    let jt = transpose([
                        _mm256_mul_pd(mi, vg),
                        _mm256_mul_pd(nvol, t),
                        _mm256_mul_pd(nvol, o[0]),
                        _mm256_mul_pd(nvol, o[1]),
                    ]);
                    let jg = zip(_mm256_mul_pd(nvol, o[2]), _mm256_mul_pd(nvol, o[3]));
                    for l in 0..4 {
                        let p = buf[j[l] - lo].as_mut_ptr();
                        // SAFETY: the buffer row holds six f64: the first four, then the last two.
                        unsafe {
                            _mm256_storeu_pd(p, _mm256_add_pd(_mm256_loadu_pd(p), jt[l]));
                            add_to(p.add(4), jg[l]);
                        }
                    }
                }
                rest_of_row::<DIFF>(ri, rec, rest, k, eps2, acc, ai, buf, lo);
            }

        };
    }

    four_lane_row_sums!(
        /// [`row_sums`] over four pairs at a time in the lanes of an AVX register, then as
        /// [`row_sums`]: the same bits. Each lane computes its pair's terms with [`pairs2`]'s
        /// expressions; i's four lane sums are added into [`pairs2`]'s two, the lower half then
        /// the upper (the order in which [`pairs2`] would have added those four pairs); j's are
        /// added pair by pair.
        ///
        /// # Safety
        /// The processor must have AVX2.
        row_sums4,
        "avx2"
    );
    four_lane_row_sums!(
        /// [`row_sums4`] compiled for AVX-512VL: the same bits.
        ///
        /// # Safety
        /// The processor must have AVX2, AVX-512F and AVX-512VL.
        row_sums4_evex,
        "avx2,avx512f,avx512vl"
    );

    /// One row's kept pairs (r² in `w` on entry, W and (dW/dr)/r on return): pairs two by
    /// two, the odd last one by the scalar expressions. The kernel values are
    /// [`crate::kernel::CubicSpline::w_f_and_inv`]'s to the bit and every term is the scalar
    /// expression; i's sums are kept per lane and added at the row's end (the only change of
    /// order), j's are added pair by pair.
    #[target_feature(enable = "sse2")]
    #[inline]
    #[expect(
        clippy::too_many_arguments,
        reason = "the row's inputs, as the closure has them"
    )]
    fn row_sums<const DIFF: bool>(
        ri: &PairRec,
        rec: &[PairRec],
        row: &mut [ActivePair],
        k: crate::kernel::CubicSpline,
        eps2: f64,
        ai: &mut [f64; 6],
        buf: &mut [[f64; 6]],
        lo: usize,
    ) {
        rest_of_row::<DIFF>(ri, rec, row, k, eps2, [_mm_setzero_pd(); 6], ai, buf, lo);
    }

    /// The rest of a row from the lane sums `acc` so far: its pairs two by two
    /// ([`pairs2`]), i's lane sums added to `ai`, then the odd last pair (if any) by the
    /// scalar expressions.
    #[target_feature(enable = "sse2")]
    #[inline]
    #[expect(
        clippy::too_many_arguments,
        reason = "the row's inputs, as the closure has them"
    )]
    fn rest_of_row<const DIFF: bool>(
        ri: &PairRec,
        rec: &[PairRec],
        rest: &mut [ActivePair],
        k: crate::kernel::CubicSpline,
        eps2: f64,
        mut acc: [__m128d; 6],
        ai: &mut [f64; 6],
        buf: &mut [[f64; 6]],
        lo: usize,
    ) {
        let n2 = rest.len() / 2 * 2;
        let (pairs, tail) = rest.split_at_mut(n2);
        pairs2::<DIFF>(ri, rec, pairs, k, eps2, &mut acc, buf, lo);
        for c in 0..6 {
            ai[c] += _mm_cvtsd_f64(acc[c]) + hi(acc[c]);
        }
        for e in tail {
            let j = e.j as usize;
            let (w, f) =
                super::pair_sums::<DIFF, true>(ri, &rec[j], e.w, k, eps2, ai, &mut buf[j - lo]);
            e.w = w;
            e.f = f;
        }
    }

    /// The pairs of `pairs` (an even number) two at a time: i's terms added to the lane
    /// sums `acc`, j's to `buf`, W and (dW/dr)/r written back.
    #[target_feature(enable = "sse2")]
    #[inline]
    #[expect(
        clippy::too_many_arguments,
        reason = "the row's inputs, as the closure has them"
    )]
    fn pairs2<const DIFF: bool>(
        ri: &PairRec,
        rec: &[PairRec],
        pairs: &mut [ActivePair],
        k: crate::kernel::CubicSpline,
        eps2: f64,
        acc: &mut [__m128d; 6],
        buf: &mut [[f64; 6]],
        lo: usize,
    ) {
        let b = _mm_set1_pd;
        let (xi, yi, vxi, vyi) = (b(ri.x.x), b(ri.x.y), b(ri.v.x), b(ri.v.y));
        // mᵢ and −Vᵢ, for j's terms.
        let (rhoi, mi, nvol) = (b(ri.rho), b(ri.m), b(-ri.vol));
        for e in pairs.chunks_exact_mut(2) {
            let (j1, j2) = (e[0].j as usize, e[1].j as usize);
            let (g1, g2) = (rec[j1].groups(), rec[j2].groups());
            // The two neighbours' fields, 16 bytes of a record at a time.
            // SAFETY: each pointer is to two consecutive f64 of a record.
            let field = |g: usize, o: usize| unsafe {
                gather2(g1[g].as_ptr().add(o), g2[g].as_ptr().add(o))
            };
            let (xj, yj) = field(0, 0);
            let (vxj, vyj) = field(0, 2);
            let (mj, rhoj) = field(1, 0);
            let (volj, _) = field(1, 2);
            let (w, f, inv_d) = if DIFF {
                k.w_f_and_inv_x2(pair(e[0].w, e[1].w), eps2)
            } else {
                let (w, f) = k.w_and_f_x2(pair(e[0].w, e[1].w));
                (w, f, _mm_setzero_pd())
            };
            let xx = _mm_sub_pd(xi, xj);
            let xy = _mm_sub_pd(yi, yj);
            let gx = _mm_mul_pd(xx, f);
            let gy = _mm_mul_pd(xy, f);
            let vx = _mm_sub_pd(vxi, vxj);
            let vy = _mm_sub_pd(vyi, vyj);
            let vg = _mm_add_pd(_mm_mul_pd(vx, gx), _mm_mul_pd(vy, gy));
            acc[0] = _mm_add_pd(acc[0], _mm_mul_pd(mj, vg));
            let o = [
                _mm_mul_pd(vx, gx),
                _mm_mul_pd(vx, gy),
                _mm_mul_pd(vy, gx),
                _mm_mul_pd(vy, gy),
            ];
            for c in 0..4 {
                acc[2 + c] = _mm_sub_pd(acc[2 + c], _mm_mul_pd(volj, o[c]));
            }
            // Vⱼ ψᵢⱼ·∇ᵢW (see `sums`); zero without the diffusion term.
            let t = if DIFF {
                let xg = _mm_add_pd(_mm_mul_pd(xx, gx), _mm_mul_pd(xy, gy));
                let t = _mm_mul_pd(
                    _mm_mul_pd(_mm_mul_pd(b(-2.0), _mm_sub_pd(rhoj, rhoi)), xg),
                    inv_d,
                );
                acc[1] = _mm_add_pd(acc[1], _mm_mul_pd(volj, t));
                t
            } else {
                _mm_setzero_pd()
            };
            // SAFETY: two f64 of each pair's record.
            unsafe {
                _mm_storeu_pd(e[0].wf_mut().as_mut_ptr(), _mm_unpacklo_pd(w, f));
                _mm_storeu_pd(e[1].wf_mut().as_mut_ptr(), _mm_unpackhi_pd(w, f));
            }
            // j's terms [mᵢ vᵢⱼ·∇W, −Vᵢ t, −Vᵢ (vᵢⱼ ⊗ ∇W)], as in [`row_sums4`]: three
            // two-lane adds per pair.
            let v = [
                (_mm_mul_pd(mi, vg), _mm_mul_pd(nvol, t)),
                (_mm_mul_pd(nvol, o[0]), _mm_mul_pd(nvol, o[1])),
                (_mm_mul_pd(nvol, o[2]), _mm_mul_pd(nvol, o[3])),
            ];
            for (j, upper) in [(j1, false), (j2, true)] {
                let p = buf[j - lo].as_mut_ptr();
                for (c, &(u, z)) in v.iter().enumerate() {
                    let uz = if upper {
                        _mm_unpackhi_pd(u, z)
                    } else {
                        _mm_unpacklo_pd(u, z)
                    };
                    // SAFETY: the buffer row holds six f64.
                    unsafe { add_to(p.add(2 * c), uz) };
                }
            }
        }
    }
}
