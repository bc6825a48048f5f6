//! The momentum pass's row for the row driver ([`crate::systems::lanes`]): the neighbours'
//! records and the stored W and (dW/dr)/r of `L::N` pairs into lanes, then
//! [`super::pair_terms`] on them.

use super::{PairConst, PairData, RecLanes, pair_terms};
use crate::lanes::Lane;
use crate::resources::ActivePair;
use crate::systems::lanes::Pairs;

/// One row of the momentum pass (`ART`: with the artificial stress, `POW4`: n = 4).
pub(super) struct Row<'a, const ART: bool, const POW4: bool> {
    /// Particle i's record.
    pub di: PairData,
    /// Every particle's record.
    pub pd: &'a [PairData],
    /// The row's stored pairs, with their kernel values.
    pub row: &'a [ActivePair],
    /// The block's sums, particle j's at `j - lo`.
    pub buf: &'a mut [[f64; 4]],
    /// The block's first row.
    pub lo: usize,
    /// The pair loop's constants.
    pub c: PairConst,
}

impl<const ART: bool, const POW4: bool> Pairs<4> for Row<'_, ART, POW4> {
    #[inline(always)]
    fn pairs<L: Lane>(&mut self, at: usize, sum: &mut [L::Sum; 4]) {
        let e = &self.row[at..at + L::N];
        let j = L::per(|l| e[l].j as usize);
        let dj = RecLanes::<L>::gather(L::per(|l| &self.pd[j[l]]), ART);
        let (w, f) = L::unzip(L::per(|l| e[l].wf()));
        let lo = self.lo;
        pair_terms::<L, ART, POW4>(
            &RecLanes::splat(&self.di),
            &dj,
            w,
            f,
            &self.c,
            sum,
            self.buf,
            L::per(|l| j[l] - lo),
        );
    }
}
