//! The row driver of the symmetric pair passes (density, momentum): one row's kept pairs,
//! four, two or one at a time, through a pass's pair equation written once over
//! [`crate::lanes::Lane`].
//!
//! A pass implements [`Pairs`] for one row (its particle i, the row's pairs, the block's
//! sums of the neighbours j): the pairs from `at` on, `L::N` of them, i's terms added to the
//! row's running sums, j's to theirs. [`row`] takes the row
//!
//! - four pairs at a time ([`Width::Avx2`], [`Width::Avx512`]) while four are left, i's
//!   four lane sums added into two-lane sums, the lower half then the upper: the order in
//!   which two lanes would add those four pairs; then
//! - two at a time ([`Width::Sse2`], and the rest of a four-lane row), the two lane sums
//!   added to i's sums once the pairs in twos are done (the only change of order from the
//!   scalar loop: results agree with [`Width::Scalar`] to round-off, `tests/simd.rs`); then
//! - the odd last pair, one at a time ([`Width::Scalar`]: the whole row, in the order of
//!   the list, each term added to i's sum directly).
//!
//! So four lanes give the two lanes' bits, and the AVX-512VL build of the four-lane rows
//! (the same instructions' arithmetic in the EVEX encoding, with its 32 vector registers)
//! gives them too. j's terms are added pair by pair; a row's neighbours are distinct, so
//! every sum of j receives the same terms in the same order in every width.

#[cfg(target_arch = "x86_64")]
use crate::lanes::{F64x2, F64x4};
use crate::lanes::{Lane, Width};

/// A pass's pair equation over one row: `pairs::<L>(at, sum)` takes the row's pairs
/// `at .. at + L::N`, one per lane, adds i's terms to `sum` (i's `K` sums, or the lane sums
/// standing for them, [`Lane::Sum`]) and j's to j's sums.
pub trait Pairs<const K: usize> {
    /// The pairs `at .. at + L::N` of the row.
    fn pairs<L: Lane>(&mut self, at: usize, sum: &mut [L::Sum; K]);
}

/// The `n` pairs of one row through `p`, `width` at a time (see the module doc); i's sums
/// end in `ai`.
#[inline(always)]
pub fn row<const K: usize, P: Pairs<K>>(width: Width, p: P, n: usize, ai: &mut [f64; K]) {
    match width {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Width::new` gives `Avx512` only where the processor was found to have
        // AVX2, AVX-512F and AVX-512VL (`SimConfig::avx512`).
        Width::Avx512 => unsafe { four_lanes_evex(p, n, ai) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Width::new` gives `Avx2` only where the processor was found to have AVX2
        // (`SimConfig::avx2`).
        Width::Avx2 => unsafe { four_lanes(p, n, ai) },
        #[cfg(target_arch = "x86_64")]
        Width::Sse2 => {
            let mut p = p;
            two_lanes(&mut p, 0, n, [F64x2::sum_zero(); K], ai)
        }
        _ => {
            let mut p = p;
            ones(&mut p, 0, n, ai)
        }
    }
}

/// Defines `$name`, the four-lane row compiled with the target features `$feat`: the plain
/// AVX2 build and the same row for AVX-512VL.
#[cfg(target_arch = "x86_64")]
macro_rules! four_lane_row {
    ($(#[$m:meta])* $name:ident, $feat:literal) => {
        $(#[$m])*
        #[target_feature(enable = $feat)]
        #[inline]
        fn $name<const K: usize, P: Pairs<K>>(mut p: P, n: usize, ai: &mut [f64; K]) {
            let mut sum = [F64x4::sum_zero(); K];
            let n4 = n / 4 * 4;
            let mut at = 0;
            while at < n4 {
                p.pairs::<F64x4>(at, &mut sum);
                at += 4;
            }
            two_lanes(&mut p, n4, n, sum, ai);
        }
    };
}

#[cfg(target_arch = "x86_64")]
four_lane_row!(
    /// Four pairs at a time in AVX lanes, then [`two_lanes`].
    four_lanes,
    "avx2"
);
#[cfg(target_arch = "x86_64")]
four_lane_row!(
    /// [`four_lanes`] compiled for AVX-512VL: the same bits.
    four_lanes_evex,
    "avx2,avx512f,avx512vl"
);

/// Pairs `from .. n` two at a time on from the lane sums `sum`, the lane sums then added
/// to `ai`, then the odd last pair by [`ones`].
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn two_lanes<const K: usize, P: Pairs<K>>(
    p: &mut P,
    from: usize,
    n: usize,
    mut sum: [F64x2; K],
    ai: &mut [f64; K],
) {
    let n2 = from + (n - from) / 2 * 2;
    let mut at = from;
    while at < n2 {
        p.pairs::<F64x2>(at, &mut sum);
        at += 2;
    }
    for c in 0..K {
        ai[c] += sum[c].lo() + sum[c].hi();
    }
    ones(p, n2, n, ai);
}

/// Pairs `from .. n` one at a time, each term added to `ai`.
#[inline(always)]
fn ones<const K: usize, P: Pairs<K>>(p: &mut P, from: usize, n: usize, ai: &mut [f64; K]) {
    for at in from..n {
        p.pairs::<f64>(at, ai);
    }
}
