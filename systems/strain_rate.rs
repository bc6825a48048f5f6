//! Strain rate (7) and spin (8) from the SPH velocity gradient.
//!
//! ∂v^α/∂x^β|ᵢ ≈ −Σⱼ (mⱼ/ρⱼ) vᵢⱼ^α ∂Wᵢⱼ/∂xᵢ^β with vᵢⱼ = vᵢ − vⱼ.
//! ε̇ = ½(L + Lᵀ), Ω = ½(L − Lᵀ); plane strain: ε̇_zz = 0.
//!
//! **Decision (sign)**, docs/physics.md §2.3: the paper's (7), (8) print no minus sign; with
//! vᵢⱼ = vᵢ − vⱼ the minus is needed for a uniform stretch to give the imposed rate (tested
//! below).
//!
//! Without the gradient correction the sum is taken in the density system's pair loop (one
//! pass over the pairs for both, see [`crate::systems::density`]) and this system has nothing
//! left to do; with it, this system sums L and M in its own pass with the updated density.
//!
//! References: Libersky & Petschek (1991); Gray, Monaghan & Swift, CMAME 190 (2001) 6641.

use crate::components::{Damage, Density, Kinematics, Particle, StrainRate};
use crate::particle_table;
use crate::resources::{NeighborList, SimConfig};
use crate::systems::neighbors::{PairRec, PairScratch, pack, pair_finish, pair_pass};
use bevy_ecs::prelude::*;

/// Velocity gradient L (row α = velocity component, column β = derivative) from the sums
/// Sₗ = −Σⱼ Vⱼ vᵢⱼ ⊗ ∇ᵢWᵢⱼ (`t[0..4]`, row-major) and, with `correct`,
/// M = −Σⱼ Vⱼ xᵢⱼ ⊗ ∇ᵢWᵢⱼ (`t[4..8]`).
///
/// With `correct`, L is multiplied by M⁻¹ (Randles & Libersky 1996; Bonet & Lok 1999):
/// M = I inside a full lattice, but near a free surface the truncated kernel makes M < I and
/// the plain sum under-estimates the strain rate, which makes thin bodies too soft in
/// bending. The correction makes L exact for any linear velocity field.
#[inline(always)]
pub fn velocity_gradient(t: &[f64; 8], correct: bool) -> [[f64; 2]; 2] {
    let l = [[t[0], t[1]], [t[2], t[3]]];
    if correct && let Some(inv) = correction_inverse(t) {
        let mut c = [[0.0; 2]; 2];
        for a in 0..2 {
            for b in 0..2 {
                c[a][b] = l[a][0] * inv[0][b] + l[a][1] * inv[1][b];
            }
        }
        return c;
    }
    l
}

/// M⁻¹ from the sums of [`velocity_gradient`] (`t[4..8]`), or `None` for a particle with too
/// few neighbours (det M ≤ 0.1), which keeps the plain gradient.
#[inline(always)]
pub fn correction_inverse(t: &[f64; 8]) -> Option<[[f64; 2]; 2]> {
    let m = [[t[4], t[5]], [t[6], t[7]]];
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    (det > 0.1).then(|| {
        [
            [m[1][1] / det, -m[0][1] / det],
            [-m[1][0] / det, m[0][0] / det],
        ]
    })
}

/// The corrected kernel gradient of a particle as a matrix C (row-major) with
/// ∇̃ᵢWᵢⱼ = C ∇ᵢWᵢⱼ: C = M⁻ᵀ, since Lᵢ = Σⱼ Vⱼ vⱼᵢ ⊗ (∇ᵢWᵢⱼ)·M⁻¹ = Σⱼ Vⱼ vⱼᵢ ⊗ M⁻ᵀ∇ᵢWᵢⱼ;
/// the identity where M is singular.
#[inline(always)]
pub fn corrected_gradient_matrix(t: &[f64; 8]) -> [f64; 4] {
    match correction_inverse(t) {
        Some(inv) => [inv[0][0], inv[1][0], inv[0][1], inv[1][1]],
        None => [1.0, 0.0, 0.0, 1.0],
    }
}

/// Strain rate and spin of every valid particle.
pub fn strain_rate(
    mut q: Query<(&Kinematics, &Particle, &Density, &Damage, &mut StrainRate)>,
    mut nl: ResMut<NeighborList>,
    cfg: Res<SimConfig>,
    mut scr: Local<PairScratch<[f64; 8]>>,
    mut rec: Local<Vec<PairRec>>,
) {
    let Some((kin, part, den, dmg, mut sr)) = particle_table!(q) else {
        return;
    };
    let sr = sr.bypass_change_detection();
    let correct = cfg.gradient_correction;
    if !correct {
        // Summed and written by the density pass.
        return;
    }
    pack(kin, part, den, dmg, &mut rec);
    sums::<true>(&nl, &rec, cfg.kernel, &mut scr);
    // The momentum equation of this step uses the same corrected kernel gradient.
    let mut lcorr = std::mem::take(&mut nl.lcorr);
    lcorr.resize(kin.len(), [1.0, 0.0, 0.0, 1.0]);
    pair_finish(&scr, sr, &mut lcorr, |i, t, out, c| {
        *c = corrected_gradient_matrix(&t);
        if !dmg[i].valid {
            *out = StrainRate::default();
            return;
        }
        let l = velocity_gradient(&t, correct);
        out.d = [l[0][0], l[1][1], 0.5 * (l[0][1] + l[1][0])];
        out.w = 0.5 * (l[0][1] - l[1][0]);
    });
    nl.lcorr = lcorr;
}

/// The sums of [`velocity_gradient`]. vᵢⱼ ⊗ ∇ᵢWᵢⱼ and xᵢⱼ ⊗ ∇ᵢWᵢⱼ are the same seen from
/// j (both factors change sign), so each pair adds them to both particles, weighted by the
/// other's volume.
fn sums<const CORRECT: bool>(
    nl: &NeighborList,
    rec: &[PairRec],
    k: crate::kernel::CubicSpline,
    scr: &mut PairScratch<[f64; 8]>,
) {
    let r2max = k.support2();
    pair_pass(
        nl,
        rec.len(),
        scr,
        |i| rec[i],
        |ri, j, _, ai, aj| {
            let rj = &rec[j];
            let xij = ri.x - rj.x;
            let r2 = xij.length_squared();
            // A pair with an invalid particle has a NaN distance (see `PairRec`).
            if r2 >= r2max || r2.is_nan() {
                return;
            }
            let (_, f) = k.w_and_f(r2);
            let g = xij * f;
            let vij = ri.v - rj.v;
            let o = [vij.x * g.x, vij.x * g.y, vij.y * g.x, vij.y * g.y];
            for c in 0..4 {
                ai[c] -= rj.vol * o[c];
                aj[c] -= ri.vol * o[c];
            }
            if CORRECT {
                let o = [xij.x * g.x, xij.x * g.y, xij.y * g.x, xij.y * g.y];
                for c in 0..4 {
                    ai[4 + c] -= rj.vol * o[c];
                    aj[4 + c] -= ri.vol * o[c];
                }
            }
        },
    );
}
