//! Lane types: one f64 equation written once, evaluated for one pair (`f64`), two pairs in
//! an SSE2 register ([`F64x2`]) or four in an AVX register ([`F64x4`]).
//!
//! The pair loops ([`crate::systems::lanes`]) and the kernel ([`crate::kernel`]) are generic
//! over [`Lane`]. Each lane holds one pair's value and every operation is the IEEE operation
//! of that lane alone, so a generic expression gives in every lane the bits that the same
//! expression gives in `f64`: `a + b + c` is `(a + b) + c` in every width, and there is no
//! fused multiply-add (it rounds once where `a * b + c` rounds twice, so it would change the
//! bits). The one place where the widths may differ is a piecewise function: the scalar
//! branches and evaluates only its piece, the lanes evaluate every piece and select
//! ([`Lane::either`]); each piece is the same expression, so the bits are the same.
//!
//! `f64::min`/`max` and the `minpd`/`maxpd` instructions disagree on NaN operands, so there is
//! no `min`/`max` here: nothing in the pair equations needs one.
//!
//! **Where a vector lane type may be used.** SSE2 is part of every x86-64 processor, so
//! [`F64x2`] works everywhere on x86-64. [`F64x4`] uses AVX instructions: a value of it is
//! made only in code that runs where the processor was found to have AVX2 (the four-lane rows
//! of [`crate::systems::lanes::row`], chosen by `SimConfig::avx2`, and tests that check for
//! AVX first). Its operations are `#[inline(always)]`, so in a function compiled with the
//! `avx2` target feature (or AVX-512VL, `numerics.avx512`) they become single instructions.

use std::ops::{Add, Div, Index, Mul, Neg, Sub};

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// One f64 per lane, with the IEEE arithmetic of each lane (see the module doc).
pub trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// Number of lanes.
    const N: usize;
    /// A truth value per lane: `bool` for `f64`, all-ones lanes for the vectors.
    type Mask: Copy;
    /// The running sum of a row's own terms: the row's `f64` sum itself for `f64`, two lanes
    /// for the vectors (four lanes are added into two, lower half first: the order in which
    /// two lanes add the same pairs).
    type Sum: Copy;
    /// One `T` per lane.
    type Per<T: Copy>: Copy + Index<usize, Output = T>;

    /// `x` in every lane.
    fn splat(x: f64) -> Self;
    /// Lane `l` holding `f(l)`.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    /// One `f(l)` per lane.
    fn per<T: Copy>(f: impl FnMut(usize) -> T) -> Self::Per<T>;
    /// The correctly rounded square root, lane by lane.
    fn sqrt(self) -> Self;
    /// `self.powf(n)` lane by lane (`f64::powf` of each lane).
    fn powf(self, n: f64) -> Self;
    /// `self < o`, lane by lane.
    fn lt(self, o: Self) -> Self::Mask;
    /// `a` where `m` is set, `b` elsewhere; both are computed, and `f64` does it without a
    /// branch (`std::hint::select_unpredictable`).
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// `a()` where `m` is set, `b()` elsewhere: `f64` branches and evaluates only the piece
    /// it needs, the vectors evaluate both and select.
    fn either<T: Blend<Self>>(m: Self::Mask, a: impl FnOnce() -> T, b: impl FnOnce() -> T) -> T;

    /// Field group `g` (four consecutive f64) of each lane's record, transposed: element `c`
    /// holds field `c` of every lane's record.
    fn gather<const G: usize>(r: Self::Per<&[[f64; 4]; G]>, g: usize) -> [Self; 4];
    /// Two consecutive f64 of each lane's pair `p`, as the first of every lane and the
    /// second of every lane.
    fn unzip(p: Self::Per<&[f64; 2]>) -> (Self, Self);
    /// Lane `l` of `a` and of `b` into `at(&mut dst[l])`, for `l < N` (`dst` holds at
    /// least `N` elements).
    fn zip_to<E>(a: Self, b: Self, dst: &mut [E], at: impl Fn(&mut E) -> &mut [f64; 2]);
    /// `rows[j[l]][c] += v[c]` (lane `l` of `v[c]`) for every lane `l` and every `c` with
    /// `live[c]`; the vectors add every `c` (a term that is not live is zero there, and a sum
    /// that receives only zeros stays +0).
    fn scatter_add<const K: usize>(
        v: [Self; K],
        rows: &mut [[f64; K]],
        j: Self::Per<usize>,
        live: [bool; K],
    );

    /// The empty row sum.
    fn sum_zero() -> Self::Sum;
    /// `*s += v` (each lane of `v` into the row sum).
    fn sum_add(s: &mut Self::Sum, v: Self);
    /// `*s -= v`.
    fn sum_sub(s: &mut Self::Sum, v: Self);
}

/// What [`Lane::either`] selects between: one lane value or a tuple of them.
pub trait Blend<L: Lane>: Sized {
    /// `a` where `m` is set, `b` elsewhere, element by element.
    fn blend(m: L::Mask, a: Self, b: Self) -> Self;
}

impl<L: Lane> Blend<L> for L {
    #[inline(always)]
    fn blend(m: L::Mask, a: Self, b: Self) -> Self {
        L::select(m, a, b)
    }
}

impl<L: Lane> Blend<L> for (L, L) {
    #[inline(always)]
    fn blend(m: L::Mask, a: Self, b: Self) -> Self {
        (L::select(m, a.0, b.0), L::select(m, a.1, b.1))
    }
}

impl<L: Lane> Blend<L> for (L, L, L) {
    #[inline(always)]
    fn blend(m: L::Mask, a: Self, b: Self) -> Self {
        (
            L::select(m, a.0, b.0),
            L::select(m, a.1, b.1),
            L::select(m, a.2, b.2),
        )
    }
}

impl Lane for f64 {
    const N: usize = 1;
    type Mask = bool;
    type Sum = f64;
    type Per<T: Copy> = [T; 1];

    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn per<T: Copy>(mut f: impl FnMut(usize) -> T) -> [T; 1] {
        [f(0)]
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn powf(self, n: f64) -> Self {
        f64::powf(self, n)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> bool {
        self < o
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        std::hint::select_unpredictable(m, a, b)
    }
    #[inline(always)]
    fn either<T: Blend<Self>>(m: bool, a: impl FnOnce() -> T, b: impl FnOnce() -> T) -> T {
        if m { a() } else { b() }
    }
    #[inline(always)]
    fn gather<const G: usize>(r: [&[[f64; 4]; G]; 1], g: usize) -> [Self; 4] {
        r[0][g]
    }
    #[inline(always)]
    fn unzip(p: [&[f64; 2]; 1]) -> (Self, Self) {
        (p[0][0], p[0][1])
    }
    #[inline(always)]
    fn zip_to<E>(a: Self, b: Self, dst: &mut [E], at: impl Fn(&mut E) -> &mut [f64; 2]) {
        *at(&mut dst[0]) = [a, b];
    }
    #[inline(always)]
    fn scatter_add<const K: usize>(
        v: [Self; K],
        rows: &mut [[f64; K]],
        j: [usize; 1],
        live: [bool; K],
    ) {
        let row = &mut rows[j[0]];
        for c in 0..K {
            if live[c] {
                row[c] += v[c];
            }
        }
    }
    #[inline(always)]
    fn sum_zero() -> f64 {
        0.0
    }
    #[inline(always)]
    fn sum_add(s: &mut f64, v: Self) {
        *s += v;
    }
    #[inline(always)]
    fn sum_sub(s: &mut f64, v: Self) {
        *s -= v;
    }
}

/// Two f64 lanes in an SSE2 register, the first in the low lane.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct F64x2(pub __m128d);

/// Implements the arithmetic operators of a lane type by the intrinsics named (the `unsafe`
/// blocks are needed for AVX's, not for SSE2's, which x86-64 always has).
#[cfg(target_arch = "x86_64")]
macro_rules! lane_ops {
    ($t:ident, $add:ident, $sub:ident, $mul:ident, $div:ident, $xor:ident, $set1:ident) => {
        lane_ops!(@op $t, Add, add, $add);
        lane_ops!(@op $t, Sub, sub, $sub);
        lane_ops!(@op $t, Mul, mul, $mul);
        lane_ops!(@op $t, Div, div, $div);
        impl Neg for $t {
            type Output = Self;
            /// The sign flipped, as `-x` flips an f64's (not `0 − x`, which makes −0 +0).
            #[inline(always)]
            #[allow(unused_unsafe)]
            fn neg(self) -> Self {
                // SAFETY: see the type's doc (AVX where the type is F64x4).
                unsafe { $t($xor(self.0, $set1(-0.0))) }
            }
        }
    };
    (@op $t:ident, $tr:ident, $f:ident, $intr:ident) => {
        impl $tr for $t {
            type Output = Self;
            #[inline(always)]
            #[allow(unused_unsafe)]
            fn $f(self, o: Self) -> Self {
                // SAFETY: see the type's doc (AVX where the type is F64x4).
                unsafe { $t($intr(self.0, o.0)) }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
lane_ops!(
    F64x2,
    _mm_add_pd,
    _mm_sub_pd,
    _mm_mul_pd,
    _mm_div_pd,
    _mm_xor_pd,
    _mm_set1_pd
);

#[cfg(target_arch = "x86_64")]
impl F64x2 {
    /// The low lane.
    #[inline(always)]
    pub fn lo(self) -> f64 {
        // SAFETY: SSE2 is part of every x86-64 processor.
        unsafe { _mm_cvtsd_f64(self.0) }
    }

    /// The high lane.
    #[inline(always)]
    pub fn hi(self) -> f64 {
        // SAFETY: SSE2 is part of every x86-64 processor.
        unsafe { _mm_cvtsd_f64(_mm_unpackhi_pd(self.0, self.0)) }
    }

    /// The lanes, the low one first.
    #[inline(always)]
    pub fn to_array(self) -> [f64; 2] {
        [self.lo(), self.hi()]
    }

    /// `*p += self` on two consecutive f64, by one 16-byte load and store.
    #[inline(always)]
    fn add_to(self, p: &mut [f64]) {
        assert!(p.len() >= 2);
        // SAFETY: `p` holds at least two f64 (checked above); SSE2 is part of every x86-64
        // processor.
        unsafe { _mm_storeu_pd(p.as_mut_ptr(), _mm_add_pd(_mm_loadu_pd(p.as_ptr()), self.0)) }
    }
}

#[cfg(target_arch = "x86_64")]
impl Lane for F64x2 {
    const N: usize = 2;
    type Mask = __m128d;
    type Sum = F64x2;
    type Per<T: Copy> = [T; 2];

    #[inline(always)]
    fn splat(x: f64) -> Self {
        // SAFETY: SSE2 is part of every x86-64 processor.
        F64x2(unsafe { _mm_set1_pd(x) })
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let (a, b) = (f(0), f(1));
        // SAFETY: SSE2 is part of every x86-64 processor.
        F64x2(unsafe { _mm_set_pd(b, a) })
    }
    #[inline(always)]
    fn per<T: Copy>(mut f: impl FnMut(usize) -> T) -> [T; 2] {
        [f(0), f(1)]
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        // SAFETY: SSE2 is part of every x86-64 processor.
        F64x2(unsafe { _mm_sqrt_pd(self.0) })
    }
    #[inline(always)]
    fn powf(self, n: f64) -> Self {
        let [a, b] = self.to_array();
        Self::from_fn(|l| [a, b][l].powf(n))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> __m128d {
        // SAFETY: SSE2 is part of every x86-64 processor.
        unsafe { _mm_cmplt_pd(self.0, o.0) }
    }
    #[inline(always)]
    fn select(m: __m128d, a: Self, b: Self) -> Self {
        // SAFETY: SSE2 is part of every x86-64 processor.
        F64x2(unsafe { _mm_or_pd(_mm_and_pd(m, a.0), _mm_andnot_pd(m, b.0)) })
    }
    #[inline(always)]
    fn either<T: Blend<Self>>(m: __m128d, a: impl FnOnce() -> T, b: impl FnOnce() -> T) -> T {
        T::blend(m, a(), b())
    }
    #[inline(always)]
    fn gather<const G: usize>(r: [&[[f64; 4]; G]; 2], g: usize) -> [Self; 4] {
        // Each record's group as two 16-byte halves, interleaved into the lanes.
        let (x0, x1) = Self::unzip([half(&r[0][g], 0), half(&r[1][g], 0)]);
        let (x2, x3) = Self::unzip([half(&r[0][g], 1), half(&r[1][g], 1)]);
        [x0, x1, x2, x3]
    }
    #[inline(always)]
    fn unzip(p: [&[f64; 2]; 2]) -> (Self, Self) {
        // SAFETY: each reference is to two f64; SSE2 is part of every x86-64 processor.
        let (a, b) = unsafe { (_mm_loadu_pd(p[0].as_ptr()), _mm_loadu_pd(p[1].as_ptr())) };
        // SAFETY: SSE2 is part of every x86-64 processor.
        unsafe { (F64x2(_mm_unpacklo_pd(a, b)), F64x2(_mm_unpackhi_pd(a, b))) }
    }
    #[inline(always)]
    fn zip_to<E>(a: Self, b: Self, dst: &mut [E], at: impl Fn(&mut E) -> &mut [f64; 2]) {
        // SAFETY: SSE2 is part of every x86-64 processor.
        let v = unsafe { [_mm_unpacklo_pd(a.0, b.0), _mm_unpackhi_pd(a.0, b.0)] };
        for (l, v) in v.into_iter().enumerate() {
            // SAFETY: `at` gives two f64; SSE2 as above.
            unsafe { _mm_storeu_pd(at(&mut dst[l]).as_mut_ptr(), v) };
        }
    }
    #[inline(always)]
    fn scatter_add<const K: usize>(
        v: [Self; K],
        rows: &mut [[f64; K]],
        j: [usize; 2],
        _live: [bool; K],
    ) {
        for (l, &jl) in j.iter().enumerate() {
            let row = &mut rows[jl];
            let mut c = 0;
            // Two terms of the pair at a time, by one 16-byte add.
            while c + 2 <= K {
                let (u, z) = (v[c].0, v[c + 1].0);
                // SAFETY: SSE2 is part of every x86-64 processor.
                let uz = unsafe {
                    if l == 0 {
                        _mm_unpacklo_pd(u, z)
                    } else {
                        _mm_unpackhi_pd(u, z)
                    }
                };
                F64x2(uz).add_to(&mut row[c..]);
                c += 2;
            }
            if c < K {
                row[c] += v[c].to_array()[l];
            }
        }
    }
    #[inline(always)]
    fn sum_zero() -> F64x2 {
        // SAFETY: SSE2 is part of every x86-64 processor.
        F64x2(unsafe { _mm_setzero_pd() })
    }
    #[inline(always)]
    fn sum_add(s: &mut F64x2, v: Self) {
        *s = *s + v;
    }
    #[inline(always)]
    fn sum_sub(s: &mut F64x2, v: Self) {
        *s = *s - v;
    }
}

/// Half `k` (two f64) of a group of four.
#[inline(always)]
fn half(g: &[f64; 4], k: usize) -> &[f64; 2] {
    &g.as_chunks::<2>().0[k]
}

/// Four f64 lanes in an AVX register, the first in the lowest lane.
///
/// A value of this type is made only where the processor has AVX (see the module doc): that
/// is the safety argument of every `unsafe` block of its operations.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct F64x4(pub __m256d);

#[cfg(target_arch = "x86_64")]
lane_ops!(
    F64x4,
    _mm256_add_pd,
    _mm256_sub_pd,
    _mm256_mul_pd,
    _mm256_div_pd,
    _mm256_xor_pd,
    _mm256_set1_pd
);

#[cfg(target_arch = "x86_64")]
impl F64x4 {
    /// The lower two lanes (the first two pairs) and the upper two.
    #[inline(always)]
    pub fn halves(self) -> (F64x2, F64x2) {
        // SAFETY: see the type's doc.
        unsafe {
            (
                F64x2(_mm256_castpd256_pd128(self.0)),
                F64x2(_mm256_extractf128_pd::<1>(self.0)),
            )
        }
    }

    /// The lanes, the lowest first.
    #[inline(always)]
    pub fn to_array(self) -> [f64; 4] {
        let (l, h) = self.halves();
        [l.lo(), l.hi(), h.lo(), h.hi()]
    }

    /// The 4 × 4 transpose: `r[k]` holds four consecutive fields of record k; field c comes
    /// back with the four records in its lanes, the first in the lowest.
    #[inline(always)]
    fn transpose(r: [__m256d; 4]) -> [__m256d; 4] {
        // SAFETY: see the type's doc.
        unsafe {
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
    }

    /// Lane l of `a` and of `b` side by side, for l = 0..4: pair l's two values in one
    /// two-lane vector.
    #[inline(always)]
    fn zip(a: Self, b: Self) -> [F64x2; 4] {
        // SAFETY: see the type's doc.
        unsafe {
            let lo = _mm256_unpacklo_pd(a.0, b.0);
            let hi = _mm256_unpackhi_pd(a.0, b.0);
            [
                F64x2(_mm256_castpd256_pd128(lo)),
                F64x2(_mm256_castpd256_pd128(hi)),
                F64x2(_mm256_extractf128_pd::<1>(lo)),
                F64x2(_mm256_extractf128_pd::<1>(hi)),
            ]
        }
    }
}

#[cfg(target_arch = "x86_64")]
impl Lane for F64x4 {
    const N: usize = 4;
    type Mask = __m256d;
    type Sum = F64x2;
    type Per<T: Copy> = [T; 4];

    #[inline(always)]
    fn splat(x: f64) -> Self {
        // SAFETY: see the type's doc.
        F64x4(unsafe { _mm256_set1_pd(x) })
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let (a, b, c, d) = (f(0), f(1), f(2), f(3));
        // SAFETY: see the type's doc.
        F64x4(unsafe { _mm256_set_pd(d, c, b, a) })
    }
    #[inline(always)]
    fn per<T: Copy>(mut f: impl FnMut(usize) -> T) -> [T; 4] {
        [f(0), f(1), f(2), f(3)]
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        // SAFETY: see the type's doc.
        F64x4(unsafe { _mm256_sqrt_pd(self.0) })
    }
    #[inline(always)]
    fn powf(self, n: f64) -> Self {
        let a = self.to_array();
        Self::from_fn(|l| a[l].powf(n))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> __m256d {
        // SAFETY: see the type's doc.
        unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn select(m: __m256d, a: Self, b: Self) -> Self {
        // SAFETY: see the type's doc.
        F64x4(unsafe { _mm256_or_pd(_mm256_and_pd(m, a.0), _mm256_andnot_pd(m, b.0)) })
    }
    #[inline(always)]
    fn either<T: Blend<Self>>(m: __m256d, a: impl FnOnce() -> T, b: impl FnOnce() -> T) -> T {
        T::blend(m, a(), b())
    }
    #[inline(always)]
    fn gather<const G: usize>(r: [&[[f64; 4]; G]; 4], g: usize) -> [Self; 4] {
        // Each record's group by one 32-byte load, then transposed into fields.
        // SAFETY: each pointer is to four f64; AVX, see the type's doc.
        let [a, b, c, d] = unsafe {
            [
                _mm256_loadu_pd(r[0][g].as_ptr()),
                _mm256_loadu_pd(r[1][g].as_ptr()),
                _mm256_loadu_pd(r[2][g].as_ptr()),
                _mm256_loadu_pd(r[3][g].as_ptr()),
            ]
        };
        let [a, b, c, d] = Self::transpose([a, b, c, d]);
        [F64x4(a), F64x4(b), F64x4(c), F64x4(d)]
    }
    #[inline(always)]
    fn unzip(p: [&[f64; 2]; 4]) -> (Self, Self) {
        // SAFETY: each pointer is to two f64; AVX, see the type's doc.
        unsafe {
            let [l0, l1, l2, l3] = [
                _mm_loadu_pd(p[0].as_ptr()),
                _mm_loadu_pd(p[1].as_ptr()),
                _mm_loadu_pd(p[2].as_ptr()),
                _mm_loadu_pd(p[3].as_ptr()),
            ];
            // [a₀ b₀ a₂ b₂] and [a₁ b₁ a₃ b₃]: their low and high halves interleave to the
            // lanes.
            let x = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(l0), l2);
            let y = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(l1), l3);
            (
                F64x4(_mm256_unpacklo_pd(x, y)),
                F64x4(_mm256_unpackhi_pd(x, y)),
            )
        }
    }
    #[inline(always)]
    fn zip_to<E>(a: Self, b: Self, dst: &mut [E], at: impl Fn(&mut E) -> &mut [f64; 2]) {
        for (l, v) in Self::zip(a, b).into_iter().enumerate() {
            // SAFETY: `at` gives two f64; SSE2 is part of every x86-64 processor.
            unsafe { _mm_storeu_pd(at(&mut dst[l]).as_mut_ptr(), v.0) };
        }
    }
    #[inline(always)]
    fn scatter_add<const K: usize>(
        v: [Self; K],
        rows: &mut [[f64; K]],
        j: [usize; 4],
        _live: [bool; K],
    ) {
        let mut c = 0;
        // Four terms of each pair at a time, transposed, by one 32-byte add per pair.
        while c + 4 <= K {
            let t = Self::transpose([v[c].0, v[c + 1].0, v[c + 2].0, v[c + 3].0]);
            for (l, &jl) in j.iter().enumerate() {
                let p = &mut rows[jl][c..c + 4];
                // SAFETY: `p` holds four f64; AVX, see the type's doc.
                unsafe {
                    _mm256_storeu_pd(
                        p.as_mut_ptr(),
                        _mm256_add_pd(_mm256_loadu_pd(p.as_ptr()), t[l]),
                    )
                };
            }
            c += 4;
        }
        // Then two at a time, by one 16-byte add per pair.
        while c + 2 <= K {
            for (l, z) in Self::zip(v[c], v[c + 1]).into_iter().enumerate() {
                z.add_to(&mut rows[j[l]][c..]);
            }
            c += 2;
        }
        if c < K {
            let x = v[c].to_array();
            for (l, &jl) in j.iter().enumerate() {
                rows[jl][c] += x[l];
            }
        }
    }
    #[inline(always)]
    fn sum_zero() -> F64x2 {
        // SAFETY: SSE2 is part of every x86-64 processor.
        F64x2(unsafe { _mm_setzero_pd() })
    }
    #[inline(always)]
    fn sum_add(s: &mut F64x2, v: Self) {
        let (l, u) = v.halves();
        *s = *s + l + u;
    }
    #[inline(always)]
    fn sum_sub(s: &mut F64x2, v: Self) {
        let (l, u) = v.halves();
        *s = *s - l - u;
    }
}

/// How many pairs at a time the pair loops take (`numerics.simd`, `avx2`, `avx512`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Width {
    /// One pair at a time, in `f64`.
    Scalar,
    /// Two at a time in SSE2 lanes (then one).
    Sse2,
    /// Four at a time in AVX lanes (then two, then one).
    Avx2,
    /// The four-lane rows compiled for AVX-512VL (the EVEX encoding's 32 vector registers,
    /// which spill less; the same instructions' arithmetic, the same bits).
    Avx512,
}

impl Width {
    /// The width of `SimConfig`'s switches: `avx512` and `avx2` are set only where the
    /// processor has them; every x86-64 processor has SSE2; other platforms take one pair at
    /// a time.
    pub fn new(simd: bool, avx2: bool, avx512: bool) -> Self {
        if !simd || !cfg!(target_arch = "x86_64") {
            Width::Scalar
        } else if avx512 {
            Width::Avx512
        } else if avx2 {
            Width::Avx2
        } else {
            Width::Sse2
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    fn val(r: usize, g: usize, c: usize) -> f64 {
        (100 * r + 10 * g + c) as f64 + 0.25
    }

    /// The record loads and stores of the lane loops put each field of each record in its
    /// lane, for `L`: `gather` field by field, `unzip` and `zip_to` as inverses, and
    /// `scatter_add` as the scalar additions.
    fn loads_and_stores<L: Lane>(lanes: impl Fn(L) -> Vec<f64>) {
        let n = L::N;
        let recs: Vec<[[f64; 4]; 2]> = (0..n)
            .map(|r| std::array::from_fn(|g| std::array::from_fn(|c| val(r, g, c))))
            .collect();
        for g in 0..2 {
            let fields = L::gather(L::per(|r| &recs[r]), g);
            for (c, f) in fields.into_iter().enumerate() {
                let want: Vec<f64> = (0..n).map(|r| val(r, g, c)).collect();
                assert_eq!(lanes(f), want, "group {g} field {c}");
            }
        }
        let wf: Vec<[f64; 2]> = (0..n).map(|r| [val(r, 0, 0), val(r, 0, 1)]).collect();
        let (w, f) = L::unzip(L::per(|r| &wf[r]));
        assert_eq!(lanes(w), (0..n).map(|r| val(r, 0, 0)).collect::<Vec<_>>());
        assert_eq!(lanes(f), (0..n).map(|r| val(r, 0, 1)).collect::<Vec<_>>());
        let mut back = vec![[0.0; 2]; n];
        L::zip_to(w, f, &mut back, |p| p);
        assert_eq!(back, wf);
        // Seven terms: groups of four, two and one.
        let v: [L; 7] = std::array::from_fn(|c| L::from_fn(|l| val(l, 1, c)));
        let mut rows = vec![[1.5; 7]; 2 * n];
        let j = L::per(|l| 2 * l + 1);
        L::scatter_add(v, &mut rows, j, [true; 7]);
        for (r, row) in rows.iter().enumerate() {
            for (c, x) in row.iter().enumerate() {
                let want = if r % 2 == 1 {
                    1.5 + val(r / 2, 1, c)
                } else {
                    1.5
                };
                assert_eq!(*x, want, "row {r} term {c}");
            }
        }
    }

    #[test]
    fn record_loads_put_each_field_in_its_lane() {
        loads_and_stores::<f64>(|x| vec![x]);
        loads_and_stores::<F64x2>(|x| x.to_array().to_vec());
        if !std::arch::is_x86_feature_detected!("avx") {
            eprintln!("no AVX on this processor: the four-lane loads are not checked");
            return;
        }
        loads_and_stores::<F64x4>(|x| x.to_array().to_vec());
    }

    /// The operators are each lane's f64 operation, signed zeros and the sum order included.
    #[test]
    fn lane_arithmetic_is_the_f64_arithmetic() {
        fn check<L: Lane>(lanes: impl Fn(L) -> Vec<f64>) {
            // No NaN: its sign and payload may differ between run time and compile time.
            let a = [0.1, -0.0, 3.0, 1e300];
            let b = [0.2, 2.0, -7.0, 1e-300];
            let (x, y) = (L::from_fn(|l| a[l]), L::from_fn(|l| b[l]));
            let bits = |v: Vec<f64>| v.into_iter().map(f64::to_bits).collect::<Vec<_>>();
            let want = |f: fn(f64, f64) -> f64| {
                (0..L::N)
                    .map(|l| f(a[l], b[l]).to_bits())
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(lanes(x + y)), want(|a, b| a + b));
            assert_eq!(bits(lanes(x - y)), want(|a, b| a - b));
            assert_eq!(bits(lanes(x * y)), want(|a, b| a * b));
            assert_eq!(bits(lanes(x / y)), want(|a, b| a / b));
            assert_eq!(bits(lanes(-x)), want(|a, _| -a));
            assert_eq!(bits(lanes(x.sqrt())), want(|a, _| a.sqrt()));
            assert_eq!(bits(lanes(x.powf(1.5))), want(|a, _| a.powf(1.5)));
            let m = x.lt(y);
            assert_eq!(
                bits(lanes(L::select(m, x, y))),
                want(|a, b| if a < b { a } else { b })
            );
            let mut s = L::sum_zero();
            L::sum_add(&mut s, x);
            L::sum_sub(&mut s, y);
            let _ = s;
        }
        check::<f64>(|x| vec![x]);
        check::<F64x2>(|x| x.to_array().to_vec());
        if std::arch::is_x86_feature_detected!("avx") {
            check::<F64x4>(|x| x.to_array().to_vec());
        }
    }
}
