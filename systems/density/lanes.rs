//! The density pass's row for the row driver ([`crate::systems::lanes`]): the neighbours'
//! records and the stored r² of `L::N` pairs into lanes, [`super::pair_sums`] on them, W and
//! (dW/dr)/r back into the pairs for the momentum pass.

use super::{RecLanes, pair_sums};
use crate::kernel::CubicSpline;
use crate::lanes::Lane;
use crate::resources::ActivePair;
use crate::systems::lanes::Pairs;
use crate::systems::neighbors::PairRec;

/// One row of the density pass.
pub(super) struct Row<'a, const DIFF: bool, const GRAD: bool> {
    /// Particle i's record.
    pub ri: PairRec,
    /// Every particle's record.
    pub rec: &'a [PairRec],
    /// The row's pairs inside the support: r² in `w` on entry, W and (dW/dr)/r on return.
    pub row: &'a mut [ActivePair],
    /// The block's sums, particle j's at `j - lo`.
    pub buf: &'a mut [[f64; 6]],
    /// The block's first row.
    pub lo: usize,
    /// The kernel.
    pub k: CubicSpline,
    /// 0.01h², the diffusion term's regularisation.
    pub eps2: f64,
}

impl<const DIFF: bool, const GRAD: bool> Pairs<6> for Row<'_, DIFF, GRAD> {
    #[inline(always)]
    fn pairs<L: Lane>(&mut self, at: usize, sum: &mut [L::Sum; 6]) {
        let e = &mut self.row[at..at + L::N];
        let j = L::per(|l| e[l].j as usize);
        let rj = RecLanes::<L>::gather(L::per(|l| &self.rec[j[l]]));
        let r2 = L::from_fn(|l| e[l].w);
        let lo = self.lo;
        let (w, f) = pair_sums::<L, DIFF, GRAD>(
            &RecLanes::splat(&self.ri),
            &rj,
            r2,
            self.k,
            self.eps2,
            sum,
            self.buf,
            L::per(|l| j[l] - lo),
        );
        L::zip_to(w, f, e, ActivePair::wf_mut);
    }
}
