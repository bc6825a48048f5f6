//! The bonded body interface (`numerics.body_interface: Bonded`): bodies of different
//! materials as one continuum, the SPH sums running across the interface.
//!
//! The core's sums stay inside each body (the same lists, the same bits as a scene without
//! the interface); these two systems add the terms of the pairs across it, taken from the
//! neighbour list's other-body candidates ([`NeighborList::cross`]), each particle summing
//! its own side (no scatter):
//!
//! - [`bonded_rates`], after the density pass and before the return mapping: the velocity
//!   gradient Lᵢ += −Σⱼ Vⱼ vᵢⱼ ⊗ ∇ᵢWᵢⱼ (so the strain rate and spin of an interface particle
//!   see the other body's velocity), and the continuity equation in its volume form
//!   dρᵢ/dt += ρᵢ Σⱼ Vⱼ vᵢⱼ·∇ᵢWᵢⱼ = −ρᵢ (∇·v)ᵢ, integrated over the same step as the density
//!   pass; the mass form Σⱼ mⱼ vᵢⱼ·∇ᵢWᵢⱼ of eq. (5) would count an iron neighbour's mass in a
//!   magnesium particle's density (4.4 times its own);
//! - [`bonded_forces`], with the contacts: the momentum and energy terms of the pair in the
//!   form dvᵢ/dt += Σⱼ mⱼ [(σᵢ + σⱼ)/(ρᵢρⱼ) + (Rᵢ + Rⱼ)/(ρᵢρⱼ) fᵢⱼⁿ − Πᵢⱼ I]·∇ᵢWᵢⱼ,
//!   deᵢ/dt += ½ Σⱼ mⱼ Πᵢⱼ vᵢⱼ·∇ᵢWᵢⱼ and the artificial stress's power (the pressure and
//!   deviatoric work of the interface pairs reach e through the density and strain rate
//!   above, in the constitutive pass's drift work). The form of eq. (17),
//!   σᵢ/ρᵢ² + σⱼ/ρⱼ², is not zero for a uniform stress across a density jump (a magnesium
//!   particle next to iron feels (ρ_Fe/ρ_Mg)² times its due share of the iron side): measured
//!   in `tests/bonded.rs`, it blows a steel–magnesium pair apart within 6 µs. The form
//!   (σᵢ + σⱼ)/(ρᵢρⱼ) (Colagrossi & Landrini, J. Comput. Phys. 191 (2003) 448, for
//!   multiphase flow) gives (2σ/ρᵢ) Σⱼ Vⱼ∇ᵢWᵢⱼ ≈ 0 for a uniform σ on either side, and is
//!   still antisymmetric in the pair, so momentum is conserved.
//!
//! Scheduled only with `Bonded` and more than one body; body contact is then not
//! scheduled (a bonded interface neither slides nor opens).

use crate::components::{
    Acceleration, Damage, Density, Energy, Kinematics, Material, Particle, StrainRate, Stress,
};
use crate::particle_table;
use crate::resources::{NeighborList, SimClock, SimConfig};
use crate::systems::momentum::viscosity;
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

/// The rows with an other-body candidate in the current lists (the only rows with pairs
/// across the interface), found again after each list build.
#[derive(Default)]
pub struct InterfaceRows {
    /// `NeighborList::rebuilds` when `rows` was found.
    at: Option<u64>,
    rows: Vec<u32>,
}

impl InterfaceRows {
    fn of(&mut self, nl: &NeighborList) -> &[u32] {
        if self.at != Some(nl.rebuilds) {
            self.rows.clear();
            self.rows
                .extend((0..nl.ccount.len() as u32).filter(|&i| nl.ccount[i as usize] > 0));
            self.at = Some(nl.rebuilds);
        }
        &self.rows
    }
}

/// Visits row `i`'s pairs across the interface inside the kernel support (both valid):
/// `pair(j, xᵢⱼ, vᵢⱼ, W, (dW/dr)/r)`. Returns whether there was one.
#[inline(always)]
fn cross_pairs(
    i: usize,
    nl: &NeighborList,
    kin: &[Kinematics],
    dmg: &[Damage],
    k: crate::kernel::CubicSpline,
    mut pair: impl FnMut(usize, DVec2, DVec2, f64, f64),
) -> bool {
    let r2max = k.support2();
    let (xi, vi) = (kin[i].x, kin[i].v);
    let mut any = false;
    for &j in nl.cross(i) {
        let j = j as usize;
        let xij = xi - kin[j].x;
        let r2 = xij.length_squared();
        if !dmg[j].valid || r2 >= r2max {
            continue;
        }
        any = true;
        let (w, f) = k.w_and_f(r2);
        pair(j, xij, vi - kin[j].v, w, f);
    }
    any
}

/// The interface terms of the velocity gradient and the continuity equation.
pub fn bonded_rates(
    mut q: Query<(
        &Kinematics,
        &Particle,
        &Material,
        &Damage,
        &mut Density,
        &mut StrainRate,
    )>,
    nl: Res<NeighborList>,
    cfg: Res<SimConfig>,
    clock: Res<SimClock>,
    mut rows: Local<InterfaceRows>,
) {
    let Some((kin, part, mat, dmg, mut den, mut sr)) = particle_table!(q) else {
        return;
    };
    if nl.ccount.len() != kin.len() {
        return;
    }
    let rows = rows.of(&nl);
    let k = cfg.kernel;
    let dt = clock.dt_prev;
    // Per row: the cross-pair velocity gradient (row-major) and Σ Vⱼ vᵢⱼ·∇ᵢWᵢⱼ.
    let sums: Vec<Option<([f64; 4], f64)>> = rows
        .par_iter()
        .map(|&i| {
            let i = i as usize;
            if !dmg[i].valid || nl.cross(i).is_empty() {
                return None;
            }
            let mut l = [0.0; 4];
            let mut div = 0.0;
            let any = cross_pairs(i, &nl, kin, dmg, k, |j, xij, vij, _, f| {
                let g = xij * f;
                let vol = part[j].mass / den[j].rho;
                l[0] -= vol * vij.x * g.x;
                l[1] -= vol * vij.x * g.y;
                l[2] -= vol * vij.y * g.x;
                l[3] -= vol * vij.y * g.y;
                div += vol * vij.dot(g);
            });
            any.then_some((l, div))
        })
        .collect();
    let den = den.bypass_change_detection();
    let sr = sr.bypass_change_detection();
    for (&i, s) in rows.iter().zip(sums) {
        let i = i as usize;
        let Some((l, div)) = s else {
            continue;
        };
        let rate = den[i].rho * div;
        add_rates(&mut den[i], &mut sr[i], &mat[i], dt, rate, &l);
    }
}

/// Adds pairs' terms found after the density and strain-rate pass to a particle: `drho` to
/// its density rate and, over the last drift `dt`, to its density and pressure; the velocity
/// gradient `l` (xx, xy, yx, yy) to its strain rate and spin. The bonded interface and the
/// ghost walls both add theirs this way.
pub(crate) fn add_rates(
    d: &mut Density,
    s: &mut StrainRate,
    mat: &Material,
    dt: f64,
    drho: f64,
    l: &[f64; 4],
) {
    d.drho += drho;
    d.rho += dt * drho;
    d.p = mat.pressure(d.rho);
    s.d[0] += l[0];
    s.d[1] += l[3];
    s.d[2] += 0.5 * (l[1] + l[2]);
    s.w += 0.5 * (l[1] - l[2]);
}

/// The interface terms of the momentum (17) and energy (18) equations.
#[allow(clippy::type_complexity)]
pub fn bonded_forces(
    mut q: Query<(
        &Kinematics,
        &Particle,
        &Material,
        &Density,
        &Stress,
        &Damage,
        &mut Acceleration,
        &mut Energy,
    )>,
    nl: Res<NeighborList>,
    cfg: Res<SimConfig>,
    mut rows: Local<InterfaceRows>,
    mut art_work: Option<ResMut<crate::resources::ArtificialStressWork>>,
) {
    let Some((kin, part, mat, den, st, dmg, mut acc, mut en)) = particle_table!(q) else {
        return;
    };
    if nl.ccount.len() != kin.len() {
        return;
    }
    let rows = rows.of(&nl);
    let k = cfg.kernel;
    let h = k.h;
    let art = cfg.art_eps > 0.0;
    let inv_wdx = 1.0 / cfg.w_dx;
    // σ and R of a particle (row-major xx, xy, yx, yy).
    let sigma = |i: usize| {
        let (p, t) = (den[i].p, &st[i].tau);
        [t[0] - p, t[3], t[3], t[1] - p]
    };
    let r_of = |i: usize| {
        let (a, rho2) = (&st[i].art, den[i].rho * den[i].rho);
        [a[0] * rho2, a[2] * rho2, a[2] * rho2, a[1] * rho2]
    };
    let terms: Vec<Option<(DVec2, f64, f64)>> = rows
        .par_iter()
        .map(|&i| {
            let i = i as usize;
            if !dmg[i].valid || nl.cross(i).is_empty() {
                return None;
            }
            let rhoi = den[i].rho;
            let (si, ri) = (sigma(i), r_of(i));
            let mut a = DVec2::ZERO;
            let mut de = 0.0;
            let mut de_art = 0.0;
            let any = cross_pairs(i, &nl, kin, dmg, k, |j, xij, vij, w, f| {
                let g = xij * f;
                let rhoj = den[j].rho;
                let inv = 1.0 / (rhoi * rhoj);
                let sj = sigma(j);
                let mut s = [0.0; 4];
                for c in 0..4 {
                    s[c] = (si[c] + sj[c]) * inv;
                }
                if art {
                    let x = w * inv_wdx;
                    let fa = if cfg.art_n == 4.0 {
                        let x2 = x * x;
                        x2 * x2
                    } else {
                        x.powf(cfg.art_n)
                    };
                    let rj = r_of(j);
                    let mut ag = DVec2::ZERO;
                    for c in 0..4 {
                        let t = fa * (ri[c] + rj[c]) * inv;
                        s[c] += t;
                        ag[c / 2] += t * g[c % 2];
                    }
                    de_art += 0.5 * part[j].mass * vij.dot(ag);
                }
                let pv = viscosity(
                    [vij.x, vij.y],
                    [xij.x, xij.y],
                    h,
                    0.5 * (mat[i].c0 + mat[j].c0),
                    0.5 * (rhoi + rhoj),
                    cfg.alpha,
                    cfg.beta,
                );
                s[0] -= pv;
                s[3] -= pv;
                let mj = part[j].mass;
                a += mj * DVec2::new(s[0] * g.x + s[1] * g.y, s[2] * g.x + s[3] * g.y);
                de += 0.5 * mj * pv * vij.dot(g);
            });
            any.then_some((a, de, de_art))
        })
        .collect();
    let acc = acc.bypass_change_detection();
    let en = en.bypass_change_detection();
    for (&i, t) in rows.iter().zip(terms) {
        let i = i as usize;
        if let Some((a, de, de_art)) = t {
            acc[i].a += a;
            en[i].de += de;
            en[i].de_art += de_art;
            if let Some(art_work) = art_work.as_deref_mut() {
                art_work.power += part[i].mass * de_art;
            }
        }
    }
}
