//! The cubic-spline (M4) kernel in 2D, support 2h, normalisation 10/(7πh²).
//!
//! Reference: J.J. Monaghan, "Smoothed particle hydrodynamics", Rep. Prog. Phys. 68 (2005) 1703.

use glam::DVec2;

/// Cubic-spline kernel with smoothing length h.
#[derive(Clone, Copy, Debug)]
pub struct CubicSpline {
    /// Smoothing length h, m.
    pub h: f64,
    inv_h: f64,
    sigma: f64,
}

impl CubicSpline {
    /// Kernel of smoothing length `h` (2D).
    pub fn new(h: f64) -> Self {
        Self {
            h,
            inv_h: 1.0 / h,
            sigma: 10.0 / (7.0 * std::f64::consts::PI * h * h),
        }
    }

    /// Support radius 2h.
    pub fn support(&self) -> f64 {
        2.0 * self.h
    }

    /// W(r).
    #[inline(always)]
    pub fn w(&self, r: f64) -> f64 {
        let q = r * self.inv_h;
        if q < 1.0 {
            self.sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
        } else if q < 2.0 {
            let t = 2.0 - q;
            self.sigma * 0.25 * t * t * t
        } else {
            0.0
        }
    }

    /// dW/dr.
    #[inline(always)]
    pub fn dw_dr(&self, r: f64) -> f64 {
        let q = r * self.inv_h;
        let s = self.sigma * self.inv_h;
        if q < 1.0 {
            s * (-3.0 * q + 2.25 * q * q)
        } else if q < 2.0 {
            let t = 2.0 - q;
            -s * 0.75 * t * t
        } else {
            0.0
        }
    }

    /// W and ∇ᵢW for xᵢⱼ = xᵢ − xⱼ in one evaluation: zero beyond the support without a square
    /// root, and one branch on q for both.
    #[inline(always)]
    pub fn w_and_grad(&self, xij: DVec2) -> (f64, DVec2) {
        let r2 = xij.length_squared();
        let h2 = self.h * self.h;
        if r2 >= 4.0 * h2 || r2 == 0.0 {
            return (if r2 == 0.0 { self.sigma } else { 0.0 }, DVec2::ZERO);
        }
        let r = r2.sqrt();
        let q = r * self.inv_h;
        let s = self.sigma * self.inv_h;
        let (w, dw) = if q < 1.0 {
            (
                self.sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q),
                s * (-3.0 * q + 2.25 * q * q),
            )
        } else {
            let t = 2.0 - q;
            (self.sigma * 0.25 * t * t * t, -s * 0.75 * t * t)
        };
        (w, xij * (dw / r))
    }

    /// W and (dW/dr)/r for a pair at squared distance `r2` inside the support
    /// (0 < r2 < 4h², the caller's test): ∇ᵢWᵢⱼ = xᵢⱼ·(dW/dr)/r. The pair loops evaluate the
    /// kernel on the fly with this, which costs less than storing and re-reading W and ∇W
    /// for every listed pair.
    #[inline(always)]
    pub fn w_and_f(&self, r2: f64) -> (f64, f64) {
        let r = r2.sqrt();
        let q = r * self.inv_h;
        let s = self.sigma * self.inv_h;
        if q < 1.0 {
            (
                self.sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q),
                s * (-3.0 + 2.25 * q) * self.inv_h,
            )
        } else {
            let t = 2.0 - q;
            (self.sigma * 0.25 * t * t * t, -s * 0.75 * t * t / r)
        }
    }

    /// What both two-lane evaluations share, for two pairs at squared distances `r2`: r,
    /// t = 2 − q, the inner-piece mask (q < 1), the selected W and the inner piece's
    /// (dW/dr)/r, each with the scalar expressions (see [`Self::w_and_f_x2`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "sse2")]
    #[inline]
    fn pieces_x2(&self, r2: x2::F64x2) -> [x2::F64x2; 5] {
        use std::arch::x86_64::*;
        let b = _mm_set1_pd;
        let r = _mm_sqrt_pd(r2);
        let q = _mm_mul_pd(r, b(self.inv_h));
        let s = self.sigma * self.inv_h;
        let inner = _mm_cmplt_pd(q, b(1.0));
        // σ(1 − 1.5q² + 0.75q³), multiplied in the scalar form's order.
        let w_in = _mm_mul_pd(
            b(self.sigma),
            _mm_add_pd(
                _mm_sub_pd(b(1.0), _mm_mul_pd(_mm_mul_pd(b(1.5), q), q)),
                _mm_mul_pd(_mm_mul_pd(_mm_mul_pd(b(0.75), q), q), q),
            ),
        );
        let f_in = _mm_mul_pd(
            _mm_mul_pd(b(s), _mm_add_pd(b(-3.0), _mm_mul_pd(b(2.25), q))),
            b(self.inv_h),
        );
        let t = _mm_sub_pd(b(2.0), q);
        let w_out = _mm_mul_pd(_mm_mul_pd(_mm_mul_pd(b(self.sigma * 0.25), t), t), t);
        [r, t, inner, x2::select(inner, w_in, w_out), f_in]
    }

    /// [`Self::w_and_f`] for two pairs in the lanes of an SSE2 vector: both pieces computed
    /// and the pair's one selected, with the scalar expressions, so each lane holds the
    /// scalar function's values to the bit.
    ///
    /// # Safety
    /// The processor must have SSE2, which every x86-64 processor has.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "sse2")]
    #[inline]
    pub fn w_and_f_x2(&self, r2: x2::F64x2) -> (x2::F64x2, x2::F64x2) {
        use std::arch::x86_64::*;
        let [r, t, inner, w, f_in] = self.pieces_x2(r2);
        let s = self.sigma * self.inv_h;
        let f_out = _mm_div_pd(_mm_mul_pd(_mm_mul_pd(_mm_set1_pd(-s * 0.75), t), t), r);
        (w, x2::select(inner, f_in, f_out))
    }

    /// [`Self::w_f_and_inv`] for two pairs in the lanes of an SSE2 vector: both spline
    /// pieces computed and the pair's one selected, with the same expressions, so each lane
    /// holds the scalar function's values to the bit.
    ///
    /// # Safety
    /// The processor must have SSE2, which every x86-64 processor has.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "sse2")]
    #[inline]
    pub fn w_f_and_inv_x2(&self, r2: x2::F64x2, e2: f64) -> (x2::F64x2, x2::F64x2, x2::F64x2) {
        use std::arch::x86_64::*;
        let [r, t, inner, w, f_in] = self.pieces_x2(r2);
        let s = self.sigma * self.inv_h;
        let d = _mm_add_pd(r2, _mm_set1_pd(e2));
        // Inner piece: 1/d; outer piece: 1/(r d), from one division.
        let inv = _mm_div_pd(_mm_set1_pd(1.0), x2::select(inner, d, _mm_mul_pd(r, d)));
        let f_out = _mm_mul_pd(
            _mm_mul_pd(_mm_mul_pd(_mm_set1_pd(-s * 0.75), t), t),
            _mm_mul_pd(d, inv),
        );
        (
            w,
            x2::select(inner, f_in, f_out),
            x2::select(inner, inv, _mm_mul_pd(r, inv)),
        )
    }

    /// [`Self::pieces_x2`] for four pairs in AVX lanes, with the same expressions.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    #[inline]
    fn pieces_x4(&self, r2: x4::F64x4) -> [x4::F64x4; 5] {
        use std::arch::x86_64::*;
        let b = _mm256_set1_pd;
        let r = _mm256_sqrt_pd(r2);
        let q = _mm256_mul_pd(r, b(self.inv_h));
        let s = self.sigma * self.inv_h;
        let inner = _mm256_cmp_pd::<_CMP_LT_OQ>(q, b(1.0));
        let w_in = _mm256_mul_pd(
            b(self.sigma),
            _mm256_add_pd(
                _mm256_sub_pd(b(1.0), _mm256_mul_pd(_mm256_mul_pd(b(1.5), q), q)),
                _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(b(0.75), q), q), q),
            ),
        );
        let f_in = _mm256_mul_pd(
            _mm256_mul_pd(b(s), _mm256_add_pd(b(-3.0), _mm256_mul_pd(b(2.25), q))),
            b(self.inv_h),
        );
        let t = _mm256_sub_pd(b(2.0), q);
        let w_out = _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(b(self.sigma * 0.25), t), t), t);
        [r, t, inner, x4::select(inner, w_in, w_out), f_in]
    }

    /// [`Self::w_and_f_x2`] for four pairs in AVX lanes: each lane holds the scalar
    /// function's values to the bit.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn w_and_f_x4(&self, r2: x4::F64x4) -> (x4::F64x4, x4::F64x4) {
        use std::arch::x86_64::*;
        let [r, t, inner, w, f_in] = self.pieces_x4(r2);
        let s = self.sigma * self.inv_h;
        let f_out = _mm256_div_pd(
            _mm256_mul_pd(_mm256_mul_pd(_mm256_set1_pd(-s * 0.75), t), t),
            r,
        );
        (w, x4::select(inner, f_in, f_out))
    }

    /// [`Self::w_f_and_inv_x2`] for four pairs in AVX lanes: each lane holds the scalar
    /// function's values to the bit.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn w_f_and_inv_x4(&self, r2: x4::F64x4, e2: f64) -> (x4::F64x4, x4::F64x4, x4::F64x4) {
        use std::arch::x86_64::*;
        let [r, t, inner, w, f_in] = self.pieces_x4(r2);
        let s = self.sigma * self.inv_h;
        let d = _mm256_add_pd(r2, _mm256_set1_pd(e2));
        let inv = _mm256_div_pd(
            _mm256_set1_pd(1.0),
            x4::select(inner, d, _mm256_mul_pd(r, d)),
        );
        let f_out = _mm256_mul_pd(
            _mm256_mul_pd(_mm256_mul_pd(_mm256_set1_pd(-s * 0.75), t), t),
            _mm256_mul_pd(d, inv),
        );
        (
            w,
            x4::select(inner, f_in, f_out),
            x4::select(inner, inv, _mm256_mul_pd(r, inv)),
        )
    }

    /// W, (dW/dr)/r and 1/(r² + e2) for a pair at squared distance `r2` inside the support
    /// (0 ≤ r2 < 4h²), with one division per pair: the outer piece's 1/r and 1/(r² + e2)
    /// both come from 1/(r(r² + e2)). The density pass's diffusion term needs the second.
    /// The values differ from [`Self::w_and_f`]'s and a division's in the last bits only.
    #[inline(always)]
    pub fn w_f_and_inv(&self, r2: f64, e2: f64) -> (f64, f64, f64) {
        let r = r2.sqrt();
        let q = r * self.inv_h;
        let s = self.sigma * self.inv_h;
        let d = r2 + e2;
        if q < 1.0 {
            (
                self.sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q),
                s * (-3.0 + 2.25 * q) * self.inv_h,
                1.0 / d,
            )
        } else {
            let inv = 1.0 / (r * d);
            let t = 2.0 - q;
            (
                self.sigma * 0.25 * t * t * t,
                -s * 0.75 * t * t * (d * inv),
                r * inv,
            )
        }
    }

    /// Squared support radius 4h².
    #[inline(always)]
    pub fn support2(&self) -> f64 {
        4.0 * self.h * self.h
    }

    /// ∇ᵢWᵢⱼ for xᵢⱼ = xᵢ − xⱼ (zero at r = 0).
    #[inline(always)]
    pub fn grad(&self, xij: DVec2) -> DVec2 {
        let r = xij.length();
        if r <= 1e-12 * self.h {
            return DVec2::ZERO;
        }
        xij * (self.dw_dr(r) / r)
    }
}

/// Helpers of the two-lane (SSE2) pair loops ([`crate::systems::neighbors`]).
#[cfg(target_arch = "x86_64")]
pub mod x2 {
    use std::arch::x86_64::*;

    /// Two f64 lanes.
    pub type F64x2 = __m128d;

    /// The upper lane.
    ///
    /// # Safety
    /// The processor must have SSE2, which every x86-64 processor has.
    #[target_feature(enable = "sse2")]
    #[inline]
    pub fn hi(v: F64x2) -> f64 {
        _mm_cvtsd_f64(_mm_unpackhi_pd(v, v))
    }

    /// Two f64 lanes holding `lo` (the first pair's value) and `hi` (the second's).
    ///
    /// # Safety
    /// The processor must have SSE2, which every x86-64 processor has.
    #[target_feature(enable = "sse2")]
    #[inline]
    pub fn pair(lo: f64, hi: f64) -> F64x2 {
        _mm_set_pd(hi, lo)
    }

    /// Two consecutive f64 at `a` and at `b` (the same field pair of two records), as the
    /// first field of both in the lanes and the second of both: the values [`pair`] would
    /// gather one by one, by one 16-byte load per record.
    ///
    /// # Safety
    /// Each pointer must be to two initialised, consecutive f64.
    #[target_feature(enable = "sse2")]
    #[inline]
    pub unsafe fn gather2(a: *const f64, b: *const f64) -> (F64x2, F64x2) {
        // SAFETY: the caller's.
        let (a, b) = unsafe { (_mm_loadu_pd(a), _mm_loadu_pd(b)) };
        (_mm_unpacklo_pd(a, b), _mm_unpackhi_pd(a, b))
    }

    /// `*p += v` on two consecutive f64.
    ///
    /// # Safety
    /// `p` must be to two initialised, consecutive f64 that nothing else accesses.
    #[target_feature(enable = "sse2")]
    #[inline]
    pub unsafe fn add_to(p: *mut f64, v: F64x2) {
        // SAFETY: the caller's.
        unsafe { _mm_storeu_pd(p, _mm_add_pd(_mm_loadu_pd(p), v)) }
    }

    /// Lane by lane, `a` where the mask `m` is set, else `z`.
    ///
    /// # Safety
    /// The processor must have SSE2, which every x86-64 processor has.
    #[target_feature(enable = "sse2")]
    #[inline]
    pub fn select(m: F64x2, a: F64x2, z: F64x2) -> F64x2 {
        _mm_or_pd(_mm_and_pd(m, a), _mm_andnot_pd(m, z))
    }
}

/// Four-lane (AVX) helpers for the pair loops that take pairs four at a time
/// (`numerics.avx2`): each lane holds one pair's value, computed with the same expressions
/// as the two-lane code, so the four lanes give the two-lane code's bits.
#[cfg(target_arch = "x86_64")]
pub mod x4 {
    use std::arch::x86_64::*;

    /// Four f64 lanes.
    pub type F64x4 = __m256d;

    /// Four f64 lanes holding the four pairs' values, the first in the lowest lane.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn quad(a: f64, b: f64, c: f64, d: f64) -> F64x4 {
        _mm256_set_pd(d, c, b, a)
    }

    /// The lower two lanes (the first two pairs) and the upper two, as two-lane vectors.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn halves(v: F64x4) -> (super::x2::F64x2, super::x2::F64x2) {
        (_mm256_castpd256_pd128(v), _mm256_extractf128_pd::<1>(v))
    }

    /// Lane by lane, `a` where the mask `m` is set, else `z`.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn select(m: F64x4, a: F64x4, z: F64x4) -> F64x4 {
        _mm256_or_pd(_mm256_and_pd(m, a), _mm256_andnot_pd(m, z))
    }

    /// The 4 × 4 transpose: `r[k]` holds four consecutive fields of neighbour k (a 32-byte
    /// group of its record, loaded at once); field c comes back with the four neighbours in
    /// its lanes, the first in the lowest: the values [`quad`] would gather one by one.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn transpose(r: [F64x4; 4]) -> [F64x4; 4] {
        let t0 = _mm256_unpacklo_pd(r[0], r[1]);
        let t1 = _mm256_unpackhi_pd(r[0], r[1]);
        let t2 = _mm256_unpacklo_pd(r[2], r[3]);
        let t3 = _mm256_unpackhi_pd(r[2], r[3]);
        [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ]
    }

    /// Field group `g` (four consecutive f64) of four records, transposed ([`transpose`]).
    ///
    /// # Safety
    /// The processor must have AVX.
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn gather<const N: usize>(d: [&[[f64; 4]; N]; 4], g: usize) -> [F64x4; 4] {
        // SAFETY: each pointer is to four initialised, consecutive f64 of a record.
        let l = |k: usize| unsafe { _mm256_loadu_pd(d[k][g].as_ptr()) };
        transpose([l(0), l(1), l(2), l(3)])
    }

    /// W and (dW/dr)/r of four stored pairs ([`crate::resources::ActivePair::wf`]), each in
    /// the lanes, by two 16-byte loads per pair of pairs.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn unzip(p: [&[f64; 2]; 4]) -> (F64x4, F64x4) {
        // SAFETY: each pointer is to two initialised, consecutive f64.
        let l = |k: usize| unsafe { _mm_loadu_pd(p[k].as_ptr()) };
        // [w₀ f₀ w₂ f₂] and [w₁ f₁ w₃ f₃]: their low and high halves interleave to the lanes.
        let a = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(l(0)), l(2));
        let b = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(l(1)), l(3));
        (_mm256_unpacklo_pd(a, b), _mm256_unpackhi_pd(a, b))
    }

    /// Lane l of `a` and of `b` side by side, for l = 0..4: pair l's two values in one
    /// two-lane vector, as one 16-byte store or add takes them.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn zip(a: F64x4, b: F64x4) -> [super::x2::F64x2; 4] {
        let lo = _mm256_unpacklo_pd(a, b);
        let hi = _mm256_unpackhi_pd(a, b);
        [
            _mm256_castpd256_pd128(lo),
            _mm256_castpd256_pd128(hi),
            _mm256_extractf128_pd::<1>(lo),
            _mm256_extractf128_pd::<1>(hi),
        ]
    }

    /// The four lanes as scalars, the first pair's first.
    ///
    /// # Safety
    /// The processor must have AVX.
    #[target_feature(enable = "avx")]
    #[inline]
    pub fn lanes(v: F64x4) -> [f64; 4] {
        let (l, h) = halves(v);
        [
            _mm_cvtsd_f64(l),
            super::x2::hi(l),
            _mm_cvtsd_f64(h),
            super::x2::hi(h),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two-lane kernel gives each lane the scalar function's values to the bit, over the
    /// support (both pieces, the piece boundary q = 1, r = 0) and for lanes of either piece.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn two_lane_kernel_equals_the_scalar_kernel_bit_for_bit() {
        use std::arch::x86_64::*;
        let k = CubicSpline::new(0.375e-3);
        let e2 = 0.01 * k.h * k.h;
        let n = 4_001;
        let r2s: Vec<f64> = (0..n)
            .map(|i| k.support2() * i as f64 / n as f64)
            .chain([
                k.h * k.h,
                k.h * k.h * (1.0 - 1e-15),
                k.h * k.h * (1.0 + 1e-15),
            ])
            .collect();
        let lanes = |v: __m128d| {
            let mut o = [0.0; 2];
            // SAFETY: `o` holds two f64; SSE2 is part of every x86-64 target.
            unsafe { _mm_storeu_pd(o.as_mut_ptr(), v) };
            o
        };
        for (a, &r2a) in r2s.iter().enumerate() {
            // Pair each distance with one from the other end of the range: mixed pieces.
            let r2b = r2s[r2s.len() - 1 - a];
            // SAFETY: SSE2 is part of every x86-64 target.
            let (w, f, inv) = unsafe { k.w_f_and_inv_x2(_mm_set_pd(r2b, r2a), e2) };
            // SAFETY: as above.
            let (w2, f2) = unsafe { k.w_and_f_x2(_mm_set_pd(r2b, r2a)) };
            for (l, r2) in [r2a, r2b].into_iter().enumerate() {
                let (sw, sf, sinv) = k.w_f_and_inv(r2, e2);
                assert_eq!(lanes(w)[l].to_bits(), sw.to_bits(), "W at r² = {r2}");
                assert_eq!(lanes(f)[l].to_bits(), sf.to_bits(), "f at r² = {r2}");
                assert_eq!(lanes(inv)[l].to_bits(), sinv.to_bits(), "1/d at r² = {r2}");
                let (sw, sf) = k.w_and_f(r2);
                assert_eq!(lanes(w2)[l].to_bits(), sw.to_bits(), "W at r² = {r2}");
                if r2 > 0.0 {
                    assert_eq!(lanes(f2)[l].to_bits(), sf.to_bits(), "f at r² = {r2}");
                }
            }
        }
    }

    /// The record loads of the lane loops put each field of each record in its lane:
    /// `x4::gather` as `quad` field by field, `x4::unzip` and `x4::zip` as inverses of each
    /// other, `x2::gather2` as `pair`, `x2::add_to` as two scalar additions.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn record_loads_put_each_field_in_its_lane() {
        use std::arch::x86_64::*;
        let val = |r: usize, g: usize, c: usize| (100 * r + 10 * g + c) as f64 + 0.25;
        let recs: Vec<[[f64; 4]; 2]> = (0..4)
            .map(|r| std::array::from_fn(|g| std::array::from_fn(|c| val(r, g, c))))
            .collect();
        let two = |v: __m128d| {
            let mut o = [0.0; 2];
            // SAFETY: `o` holds two f64; SSE2 is part of every x86-64 target.
            unsafe { _mm_storeu_pd(o.as_mut_ptr(), v) };
            o
        };
        for (g, (g0, g1)) in recs[0].iter().zip(&recs[1]).enumerate() {
            for c in [0, 2] {
                // SAFETY: pointers to two consecutive f64 of a record; SSE2 as above.
                let (a, b) = unsafe { x2::gather2(g0[c..].as_ptr(), g1[c..].as_ptr()) };
                assert_eq!(two(a), [val(0, g, c), val(1, g, c)]);
                assert_eq!(two(b), [val(0, g, c + 1), val(1, g, c + 1)]);
            }
        }
        let mut acc = [1.0, 2.0, 3.0];
        // SAFETY: `acc` holds two f64 at its start; SSE2 as above.
        unsafe { x2::add_to(acc.as_mut_ptr(), _mm_set_pd(0.5, 0.25)) };
        assert_eq!(acc, [1.25, 2.5, 3.0]);
        if !std::arch::is_x86_feature_detected!("avx") {
            eprintln!("no AVX on this processor: the four-lane loads are not checked");
            return;
        }
        let four = |v: __m256d| {
            let mut o = [0.0; 4];
            // SAFETY: `o` holds four f64; AVX was found above.
            unsafe { _mm256_storeu_pd(o.as_mut_ptr(), v) };
            o
        };
        let d = [&recs[0], &recs[1], &recs[2], &recs[3]];
        for g in 0..2 {
            // SAFETY: AVX was found above.
            let fields = unsafe { x4::gather(d, g) };
            for (c, f) in fields.into_iter().enumerate() {
                assert_eq!(
                    four(f),
                    std::array::from_fn(|r| val(r, g, c)),
                    "group {g} field {c}"
                );
            }
        }
        let wf: Vec<[f64; 2]> = (0..4).map(|r| [val(r, 0, 0), val(r, 0, 1)]).collect();
        // SAFETY: AVX was found above.
        let (w, f) = unsafe { x4::unzip([&wf[0], &wf[1], &wf[2], &wf[3]]) };
        assert_eq!(four(w), std::array::from_fn(|r| val(r, 0, 0)));
        assert_eq!(four(f), std::array::from_fn(|r| val(r, 0, 1)));
        // SAFETY: AVX was found above.
        let back = unsafe { x4::zip(w, f) };
        for (r, v) in back.into_iter().enumerate() {
            assert_eq!(two(v), wf[r], "pair {r}");
        }
    }

    /// The four-lane kernel gives each lane the scalar function's values to the bit (as the
    /// two-lane test; skipped where the processor has no AVX).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn four_lane_kernel_equals_the_scalar_kernel_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx") {
            eprintln!("no AVX on this processor: nothing to check");
            return;
        }
        let k = CubicSpline::new(0.375e-3);
        let e2 = 0.01 * k.h * k.h;
        let n = 4_001;
        let r2s: Vec<f64> = (0..n)
            .map(|i| k.support2() * i as f64 / n as f64)
            .chain([
                k.h * k.h,
                k.h * k.h * (1.0 - 1e-15),
                k.h * k.h * (1.0 + 1e-15),
            ])
            .collect();
        let m = r2s.len();
        for a in 0..m {
            // Lanes from both ends and the middle of the range: mixed pieces.
            let r = [
                r2s[a],
                r2s[m - 1 - a],
                r2s[(a + m / 2) % m],
                r2s[(a * 7) % m],
            ];
            // SAFETY: the processor has AVX (checked above).
            let (w, f, inv, w2, f2) = unsafe {
                let v = x4::quad(r[0], r[1], r[2], r[3]);
                let (w, f, inv) = k.w_f_and_inv_x4(v, e2);
                let (w2, f2) = k.w_and_f_x4(v);
                (
                    x4::lanes(w),
                    x4::lanes(f),
                    x4::lanes(inv),
                    x4::lanes(w2),
                    x4::lanes(f2),
                )
            };
            for (l, &r2) in r.iter().enumerate() {
                let (sw, sf, sinv) = k.w_f_and_inv(r2, e2);
                assert_eq!(w[l].to_bits(), sw.to_bits(), "W at r² = {r2}");
                assert_eq!(f[l].to_bits(), sf.to_bits(), "f at r² = {r2}");
                assert_eq!(inv[l].to_bits(), sinv.to_bits(), "1/d at r² = {r2}");
                let (sw, sf) = k.w_and_f(r2);
                assert_eq!(w2[l].to_bits(), sw.to_bits(), "W at r² = {r2}");
                if r2 > 0.0 {
                    assert_eq!(f2[l].to_bits(), sf.to_bits(), "f at r² = {r2}");
                }
            }
        }
    }

    /// Σⱼ Vⱼ Wᵢⱼ = 1 on a full lattice (kernel normalisation), to 1 %: at h = 1.5 dx the M4
    /// kernel's lattice sum is 1.0034 (quadrature error), while a wrong normalisation constant
    /// (1D/3D ones, or 1/(πh²)) is off by more than 25 %.
    #[test]
    fn kernel_partition_of_unity_on_lattice() {
        let dx = 0.1;
        let k = CubicSpline::new(1.5 * dx);
        let mut sum = 0.0;
        for i in -6..=6 {
            for j in -6..=6 {
                let r = DVec2::new(i as f64 * dx, j as f64 * dx).length();
                sum += dx * dx * k.w(r);
            }
        }
        assert!((sum - 1.0).abs() < 1e-2, "Σ V W = {sum}");
    }

    /// The continuous integral ∫W dA = 1 (radial quadrature), to 1e-6.
    #[test]
    fn kernel_integrates_to_one() {
        let k = CubicSpline::new(0.7);
        let n = 20000;
        let dr = k.support() / n as f64;
        let s: f64 = (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                2.0 * std::f64::consts::PI * r * k.w(r) * dr
            })
            .sum();
        assert!((s - 1.0).abs() < 1e-6, "∫W = {s}");
    }

    /// −Σⱼ Vⱼ (fᵢ − fⱼ) ∇ᵢW reproduces the gradient of a linear field on a full lattice, to
    /// 1 % (measured 0.7 % at h = 1.5 dx: the lattice sum −Σ V x⊗∇W is 1.0067 I), with the
    /// right sign and direction.
    #[test]
    fn linear_field_gradient_on_lattice() {
        let dx = 0.01;
        let k = CubicSpline::new(1.5 * dx);
        let g = DVec2::new(3.0, -2.0);
        let f = |x: DVec2| 1.0 + g.dot(x);
        let xi = DVec2::new(0.0123, -0.004);
        let mut grad = DVec2::ZERO;
        for i in -6..=6 {
            for j in -6..=6 {
                let xj = xi + DVec2::new(i as f64 * dx, j as f64 * dx);
                let xij = xi - xj;
                grad -= dx * dx * (f(xi) - f(xj)) * k.grad(xij);
            }
        }
        assert!((grad - g).length() / g.length() < 1e-2, "grad = {grad}");
    }

    /// The fused evaluation agrees with `w` and `grad` to round-off, inside and beyond support.
    #[test]
    fn fused_evaluation_matches() {
        let k = CubicSpline::new(0.3);
        for &(x, y) in &[
            (0.01, 0.02),
            (0.2, -0.1),
            (0.35, 0.3),
            (0.59, 0.0),
            (0.7, 0.1),
        ] {
            let v = DVec2::new(x, y);
            let (w, g) = k.w_and_grad(v);
            assert!((w - k.w(v.length())).abs() < 1e-12 * k.w(0.0));
            assert!((g - k.grad(v)).length() < 1e-12 * (1.0 + k.grad(v).length()));
        }
    }

    /// The on-the-fly form (W, (dW/dr)/r) agrees with `w` and `grad` inside the support.
    #[test]
    fn w_and_f_matches() {
        let k = CubicSpline::new(0.3);
        for &(x, y) in &[
            (0.001, 0.0),
            (0.01, 0.02),
            (0.2, -0.1),
            (0.35, 0.3),
            (0.59, 0.0),
        ] {
            let v = DVec2::new(x, y);
            let (w, f) = k.w_and_f(v.length_squared());
            assert!((w - k.w(v.length())).abs() < 1e-12 * k.w(0.0));
            assert!((v * f - k.grad(v)).length() < 1e-12 * (1.0 + k.grad(v).length()));
        }
    }

    /// dW/dr is the derivative of W (central differences, 1e-6 relative).
    #[test]
    fn derivative_matches_finite_difference() {
        let k = CubicSpline::new(1.0);
        for &r in &[0.1, 0.5, 0.99, 1.01, 1.5, 1.9] {
            let e = 1e-6;
            let fd = (k.w(r + e) - k.w(r - e)) / (2.0 * e);
            assert!((fd - k.dw_dr(r)).abs() < 1e-6 * k.dw_dr(r).abs().max(1.0));
        }
    }
}
