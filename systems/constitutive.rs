//! Constitutive update: J2 radial return (15), (16) against the Johnson-Cook yield stress
//! (9), then the Jaumann stress rate (6), in plane strain with τ_zz tracked.
//!
//! Per particle, with the strain rate and spin of the last kick's velocity:
//! 0. τ ← τ + dt_{n−1}·dτ/dt, the Jaumann rate of step 3 below (stress is advanced over the
//!    last drift, like the density; see [`crate::systems::integrate`]);
//! 1. σ_eq = √(3/2 (τ_xx² + τ_yy² + τ_zz² + 2τ_xy²)) (14);
//! 2. if σ_eq > Y: Δε_p = (σ_eq − Y)/(3G), τ ← τ·Y/σ_eq (all four components), ε_p += Δε_p;
//! 3. dτ/dt = 2G(ε̇ − ⅓δ tr ε̇) + Ωτ − τΩ (plane strain: ε̇_zz = 0, spin does not feed τ_zz);
//! 4. the Gray–Monaghan–Swift artificial stress Rᵢ/ρᵢ² from the tensile principal values of
//!    σ = −P I + τ: R′ = −ε σ′/ρ² where σ′ > 0, rotated back.
//!
//! The strain rate fed to the Johnson-Cook rate term is the equivalent deviatoric rate (10)
//! divided by the quasi-static time scale S (docs/physics.md §3); the rate ratio inside ln is
//! clamped at ≥ 1 (docs/physics.md §2.4, as LAMMPS MACHDYN and Radioss).
//!
//! References: Johnson & Cook (1983); Wilkins (1964) radial return; Gray, Monaghan & Swift,
//! CMAME 190 (2001) 6641 (artificial stress); the paper's eqs. (6), (9), (14)–(16).

use crate::components::{
    Damage, Density, Energy, Kinematics, Material, Particle, StrainRate, Stress,
};
use crate::materials::Plasticity;
use crate::particle_table;
use crate::resources::{MaterialTable, NeighborList, SimClock, SimConfig};
use crate::systems::momentum::{MomentumRecords, PairData};
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// von Mises equivalent stress (14) of τ = (xx, yy, zz, xy).
#[inline(always)]
pub fn von_mises(t: &[f64; 4]) -> f64 {
    (1.5 * (t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + 2.0 * t[3] * t[3])).sqrt()
}

/// Deviatoric part (xx, yy, zz, xy) of a plane-strain rate (xx, yy, xy) with ε̇_zz = 0.
#[inline(always)]
pub fn deviatoric(d: &[f64; 3]) -> [f64; 4] {
    deviatoric3d(&[d[0], d[1], 0.0, d[2]])
}

/// Deviatoric part of a rate (xx, yy, zz, xy).
#[inline(always)]
pub fn deviatoric3d(d: &[f64; 4]) -> [f64; 4] {
    let m = (d[0] + d[1] + d[2]) / 3.0;
    [d[0] - m, d[1] - m, d[2] - m, d[3]]
}

/// Equivalent strain rate (10) of the deviatoric rate: √(2/3 ε̇′:ε̇′).
#[inline(always)]
pub fn equivalent_rate(d: &[f64; 3]) -> f64 {
    let e = deviatoric(d);
    (2.0 / 3.0 * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + 2.0 * e[3] * e[3])).sqrt()
}

/// Jaumann rate (6): 2G ε̇′ + Ωτ − τΩ with Ω_xy = w, plane strain (ε̇_zz = 0).
#[inline(always)]
pub fn jaumann_rate(tau: &[f64; 4], d: &[f64; 3], w: f64, g: f64) -> [f64; 4] {
    jaumann_rate3d(tau, &[d[0], d[1], 0.0, d[2]], w, g)
}

/// Jaumann rate for a rate (xx, yy, zz, xy) with in-plane spin w (used by single-point tests
/// in states that are not plane strain, e.g. uniaxial compression).
#[inline(always)]
pub fn jaumann_rate3d(tau: &[f64; 4], d: &[f64; 4], w: f64, g: f64) -> [f64; 4] {
    let e = deviatoric3d(d);
    [
        2.0 * g * e[0] + 2.0 * w * tau[3],
        2.0 * g * e[1] - 2.0 * w * tau[3],
        2.0 * g * e[2],
        2.0 * g * e[3] + w * (tau[1] - tau[0]),
    ]
}

/// Radial return (16): scales τ onto the yield surface Y; returns Δε_p = (σ_eq − Y)/(3G).
#[inline(always)]
pub fn radial_return(tau: &mut [f64; 4], y: f64, g: f64) -> f64 {
    let seq = von_mises(tau);
    if seq > y && seq > 0.0 {
        let f = y.max(0.0) / seq;
        for t in tau.iter_mut() {
            *t *= f;
        }
        (seq - y.max(0.0)) / (3.0 * g)
    } else {
        0.0
    }
}

/// Gray–Monaghan–Swift artificial stress R/ρ² (xx, yy, xy) for in-plane total stress.
#[inline(always)]
pub fn artificial_stress(sxx: f64, syy: f64, sxy: f64, rho: f64, eps: f64) -> [f64; 3] {
    let c = 0.5 * (sxx + syy);
    let r = (0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy).sqrt();
    let (s1, s2) = (c + r, c - r);
    if s1 <= 0.0 {
        return [0.0; 3];
    }
    // Principal direction θ of s1, without trigonometry: cos 2θ = (σxx − σyy)/(2r),
    // sin 2θ = σxy/r, and R = ½(r1 + r2) I + ½(r1 − r2) [cos 2θ, sin 2θ; sin 2θ, −cos 2θ].
    // An isotropic stress (r = 0) has every direction principal; there r1 = r2 or the
    // direction is immaterial, and (cos 2θ, sin 2θ) = (1, 0) is taken.
    let (c2, s2t) = if r > 0.0 {
        (0.5 * (sxx - syy) / r, sxy / r)
    } else {
        (1.0, 0.0)
    };
    let k = -eps / (rho * rho);
    let r1 = k * s1;
    let r2 = if s2 > 0.0 { k * s2 } else { 0.0 };
    let (m, d) = (0.5 * (r1 + r2), 0.5 * (r1 - r2));
    [m + d * c2, m - d * c2, d * s2t]
}

/// Return mapping, σ_eq, the Jaumann rate and the artificial stress of every particle; with
/// each row's new stress, its record for the momentum pass
/// ([`crate::systems::momentum::MomentumRecords`]; the decision is in
/// [`crate::systems::momentum`]).
#[expect(clippy::type_complexity, reason = "one query over the particle table")]
pub fn constitutive(
    mut q: Query<(
        &StrainRate,
        &Density,
        &Material,
        &Damage,
        &Kinematics,
        &Particle,
        &mut Stress,
        &mut Energy,
    )>,
    mats: Res<MaterialTable>,
    cfg: Res<SimConfig>,
    clock: Res<SimClock>,
    nl: Option<Res<NeighborList>>,
    mut records: Option<ResMut<MomentumRecords>>,
) {
    let Some((sr, den, mat, dmg, kin, part, mut st, mut en)) = particle_table!(q) else {
        return;
    };
    let st = st.bypass_change_detection();
    let en = en.bypass_change_detection();
    let n = st.len();
    let inv_s = 1.0 / cfg.time_scale;
    let art_eps = cfg.art_eps;
    let softens = cfg.damage_softens;
    let dt = clock.dt_prev;
    // Per material: the smallest yield stress an intact particle can have, A·(1 − T*ᵐ) (the
    // hardening and rate factors are ≥ A and ≥ 1); a trial stress at or below (1 − D) times
    // it is elastic, and the Johnson-Cook powers and logarithm are skipped.
    // The thermal factor 1 − T*ᵐ, fixed per material (no heating in the schedule): computed
    // here once instead of a power per particle and step, the same values
    // (see `docs/decisions/0009-contact-on-the-rows-that-can-act.md`).
    let (floor, thermal): (Vec<f64>, Vec<f64>) = mats
        .entries
        .iter()
        .map(|(_, spec)| match &spec.plasticity {
            Plasticity::JohnsonCook(jc) => {
                let th = jc.thermal_factor(spec.temperature);
                (jc.yield_stress_at(0.0, 0.0, 0.0, th), th)
            }
            Plasticity::Elastic => (f64::INFINITY, 1.0),
        })
        .unzip();
    let update = |i: usize, s: &mut Stress, e: &mut Energy| {
        let m = &mat[i];
        let spec = &mats.entries[m.id as usize].1;
        if !dmg[i].valid {
            s.dtau = [0.0; 4];
            s.dep = 0.0;
            s.art = [0.0; 3];
            return;
        }
        let tau0 = s.tau;
        s.dtau = jaumann_rate(&s.tau, &sr[i].d, sr[i].w, m.shear);
        for c in 0..4 {
            s.tau[c] += dt * s.dtau[c];
        }
        s.eps_rate = equivalent_rate(&sr[i].d) * inv_s;
        s.dep = 0.0;
        s.seq = von_mises(&s.tau);
        // Only coupled damage (`numerics.damage_coupling`) softens; uncoupled damage is an
        // indicator and eroding damage removes the particle at D_c without softening it first.
        let d = if softens { dmg[i].d } else { 0.0 };
        let intact = 1.0 - d.clamp(0.0, 1.0);
        if let Plasticity::JohnsonCook(jc) = &spec.plasticity
            && s.seq > intact * floor[m.id as usize]
        {
            // The power of ε_p again only where ε_p changed since it was last computed (the
            // same value; most particles above the floor are elastic in a given step).
            if s.hardening_at.to_bits() != s.eps_p.to_bits() {
                s.hardening_pow = s.eps_p.max(0.0).powf(jc.n);
                s.hardening_at = s.eps_p;
            }
            let y = jc.yield_stress_pow(s.hardening_pow, s.eps_rate, d, thermal[m.id as usize]);
            s.dep = radial_return(&mut s.tau, y, m.shear);
            s.eps_p += s.dep;
            if s.dep > 0.0 {
                s.seq = von_mises(&s.tau);
            }
        }
        if art_eps > 0.0 {
            let p = den[i].p;
            s.art = artificial_stress(-p + s.tau[0], -p + s.tau[1], s.tau[3], den[i].rho, art_eps);
        }
        e.e += drift_work(&tau0, &s.tau, &sr[i].d, &den[i], m, dt);
    };
    match records.as_deref_mut() {
        Some(rec) => {
            // Each row's momentum record while its new stress is at hand (the same
            // expression as the momentum system's own pack; see there).
            let lc = nl.as_deref().and_then(|nl| nl.correction(&cfg, n));
            rec.data.resize(n, PairData::default());
            st.par_iter_mut()
                .zip(en.par_iter_mut())
                .zip(rec.data.par_iter_mut())
                .enumerate()
                .for_each(|(i, ((s, e), r))| {
                    update(i, s, e);
                    *r = PairData::of(&kin[i], &part[i], &mat[i], &den[i], s, lc.map(|l| &l[i]));
                });
            rec.step = clock.step;
        }
        None => st
            .par_iter_mut()
            .zip(en.par_iter_mut())
            .enumerate()
            .for_each(|(i, (s, e))| update(i, s, e)),
    }
}

/// The specific work of the last drift, J/kg, by the trapezoidal rule (Belytschko, Liu &
/// Moran, *Nonlinear Finite Elements*, 2000, §6.2.3): the pressure work
/// ½(Pⁿ⁻¹ + Pⁿ)(1/ρⁿ⁻¹ − 1/ρⁿ) over the density change of the drift (ρⁿ⁻¹ = ρⁿ − dt ρ̇) and
/// the deviatoric work ½(τⁿ⁻¹ + τⁿ):ε̇ dt/ρⁿ (plane strain: τ:ε̇ = τ_xx ε̇_xx + τ_yy ε̇_yy +
/// 2τ_xy ε̇_xy). The end-point stress alone, Pⁿ and τⁿ, books ½ΔP Δρ/ρ² + ½Δτ:Δε/ρ more in
/// every step, positive whether the particle loads or unloads: energy created in every
/// elastic oscillation, in proportion to ω dt (docs/physics.md §2.7).
#[inline(always)]
pub fn drift_work(
    tau0: &[f64; 4],
    tau: &[f64; 4],
    d: &[f64; 3],
    den: &Density,
    mat: &Material,
    dt: f64,
) -> f64 {
    let rho_prev = den.rho - dt * den.drho;
    let p_prev = mat.pressure(rho_prev);
    let pressure = 0.5 * (p_prev + den.p) * (den.rho - rho_prev) / (rho_prev * den.rho);
    let t = |c: usize| 0.5 * (tau0[c] + tau[c]);
    let deviatoric = (t(0) * d[0] + t(1) * d[1] + 2.0 * t(3) * d[2]) * dt / den.rho;
    pressure + deviatoric
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::materials::JohnsonCook;

    /// Over one elastic cycle in 20 steps (ω dt = 0.31) a linear-elastic particle gets back
    /// all the work it stored: the trapezoidal drift work sums to zero to within 10⁻³ of the
    /// peak stored energy (measured 2×10⁻⁷), where the end-of-step stress alone books 0.98
    /// times the peak energy more per cycle.
    #[test]
    fn drift_work_returns_an_elastic_cycle() {
        let (rho0, c0, g, n) = (1000.0, 1000.0, 1e9, 20);
        let mat = Material {
            id: 0,
            rho0,
            c0,
            cl: c0,
            shear: g,
        };
        let (amp, gamma_amp, dt) = (1e-3, 1e-3, 1e-6);
        let (mut trapezoid, mut endpoint) = (0.0, 0.0);
        let state = |k: usize| {
            let s = (2.0 * std::f64::consts::PI * k as f64 / n as f64).sin();
            (rho0 * (1.0 + amp * s), gamma_amp * s)
        };
        for k in 1..=n {
            let ((r0, g0), (r1, g1)) = (state(k - 1), state(k));
            let den = Density {
                rho: r1,
                drho: (r1 - r0) / dt,
                p: mat.pressure(r1),
            };
            // Shear: τ_xy = G γ, ε̇_xy = γ̇/2.
            let (t0, t1) = ([0.0, 0.0, 0.0, g * g0], [0.0, 0.0, 0.0, g * g1]);
            let d = [0.0, 0.0, 0.5 * (g1 - g0) / dt];
            trapezoid += drift_work(&t0, &t1, &d, &den, &mat, dt);
            endpoint += den.p * (r1 - r0) / (r0 * r1) + 2.0 * t1[3] * d[2] * dt / r1;
        }
        let peak = 0.5 * c0 * c0 * amp * amp + 0.5 * g * gamma_amp * gamma_amp / rho0;
        assert!(trapezoid.abs() < 1e-3 * peak, "{trapezoid} of {peak}");
        assert!(endpoint > 0.5 * peak, "{endpoint} of {peak}");
    }

    fn mg() -> JohnsonCook {
        JohnsonCook {
            a: 45e6,
            b: 110e6,
            n: 0.16,
            c: 0.059,
            m: 1.49,
            t_room: 293.0,
            t_melt: 923.0,
            ref_strain_rate: 1.0,
        }
    }

    /// Drives one material point with a constant velocity gradient, using the same functions
    /// as the system (radial return, then Jaumann rate, then explicit update).
    fn drive(
        d: [f64; 4],
        w: f64,
        dt: f64,
        steps: usize,
        g: f64,
        jc: &JohnsonCook,
    ) -> ([f64; 4], f64) {
        let mut tau = [0.0; 4];
        let mut eps_p = 0.0;
        for _ in 0..steps {
            let y = jc.yield_stress(eps_p, 0.0, 0.0, 293.0);
            eps_p += radial_return(&mut tau, y, g);
            let r = jaumann_rate3d(&tau, &d, w, g);
            for k in 0..4 {
                tau[k] += dt * r[k];
            }
        }
        let y = jc.yield_stress(eps_p, 0.0, 0.0, 293.0);
        eps_p += radial_return(&mut tau, y, g);
        (tau, eps_p)
    }

    /// Uniaxial (isochoric) compression: σ_eq follows A + Bε_pⁿ within 1 %, and ε_p equals
    /// the imposed equivalent strain minus the elastic part Y/(3G), within 1 %.
    #[test]
    fn uniaxial_compression_follows_johnson_cook() {
        let jc = mg();
        let g = 16.7e9;
        // Isochoric uniaxial compression along y: ε̇_yy = −r, ε̇_xx = ε̇_zz = r/2; the
        // equivalent strain is |ε_yy|.
        let r = 1.0;
        let dt = 1e-5;
        let steps = 50_000; // imposed ε_yy = −0.5
        let (tau, eps_p) = drive([0.5 * r, -r, 0.5 * r, 0.0], 0.0, dt, steps, g, &jc);
        let total_eq = r * dt * steps as f64;
        let seq = von_mises(&tau);
        let expect = jc.a + jc.b * eps_p.powf(jc.n);
        assert!(
            (seq - expect).abs() / expect < 0.01,
            "σ_eq {seq} vs {expect}"
        );
        let plastic_expected = total_eq - seq / (3.0 * g);
        assert!(
            (eps_p - plastic_expected).abs() / plastic_expected < 0.01,
            "ε_p {eps_p} vs {plastic_expected}"
        );
        // Deviator stays traceless.
        assert!((tau[0] + tau[1] + tau[2]).abs() < 1e-6 * seq);
    }

    /// Simple shear v_x = γ̇ y: the Jaumann rate rotates the stress; σ_eq still follows the
    /// hardening curve within 1 %, ε_p matches the equivalent strain γ/√3 − Y/(3G) within 1 %,
    /// and the deviator stays traceless.
    #[test]
    fn simple_shear_follows_johnson_cook() {
        let jc = mg();
        let g = 16.7e9;
        let gd = 1.0;
        let dt = 1e-5;
        let steps = 60_000; // γ = 0.6
        // v_x = γ̇ y: L = [[0, γ̇], [0, 0]] → ε̇_xy = γ̇/2, Ω_xy = γ̇/2.
        let (tau, eps_p) = drive([0.0, 0.0, 0.0, 0.5 * gd], 0.5 * gd, dt, steps, g, &jc);
        let seq = von_mises(&tau);
        let expect = jc.a + jc.b * eps_p.powf(jc.n);
        assert!(
            (seq - expect).abs() / expect < 0.01,
            "σ_eq {seq} vs {expect}"
        );
        let gamma = gd * dt * steps as f64;
        let plastic_expected = gamma / 3f64.sqrt() - seq / (3.0 * g);
        assert!(
            (eps_p - plastic_expected).abs() / plastic_expected < 0.01,
            "ε_p {eps_p} vs {plastic_expected}"
        );
        assert!((tau[0] + tau[1] + tau[2]).abs() < 1e-6 * seq);
    }

    /// Rigid rotation: the Jaumann rate turns a pre-stress without changing σ_eq (1e-4).
    #[test]
    fn rigid_rotation_keeps_invariants() {
        let om = 10.0; // rad/s, v = ω × r → L = [[0, −ω], [ω, 0]]
        let d = [0.0, 0.0, 0.0];
        let w = 0.5 * (-om - om);
        let mut tau = [100e6, -60e6, -40e6, 30e6];
        let s0 = von_mises(&tau);
        let dt = 1e-6;
        for _ in 0..((std::f64::consts::FRAC_PI_2 / om / dt) as usize) {
            let r = jaumann_rate(&tau, &d, w, 1e10);
            for k in 0..4 {
                tau[k] += dt * r[k];
            }
        }
        assert!((von_mises(&tau) - s0).abs() / s0 < 1e-4);
        // A quarter turn swaps τ_xx and τ_yy and flips τ_xy.
        assert!((tau[0] + 60e6).abs() < 1e4 * 60.0, "{tau:?}");
        assert!((tau[3] + 30e6).abs() < 1e4 * 60.0, "{tau:?}");
    }

    #[test]
    fn artificial_stress_only_for_tension() {
        assert_eq!(artificial_stress(-1e6, -2e6, 0.0, 1000.0, 0.3), [0.0; 3]);
        let r = artificial_stress(1e6, -1e6, 0.0, 1000.0, 0.3);
        assert!((r[0] + 0.3e6 / 1e6).abs() < 1e-12 && r[1].abs() < 1e-12);
        // Rotated 45°: pure shear σxy = 1 MPa has principal tension 1 MPa along (1,1).
        let r = artificial_stress(0.0, 0.0, 1e6, 1000.0, 0.3);
        assert!(
            (r[0] - r[1]).abs() < 1e-12 && (r[2] + 0.15).abs() < 1e-9,
            "{r:?}"
        );
    }

    /// The trigonometry-free form equals Gray et al.'s rotation R = Qᵀ diag(R₁, R₂) Q with
    /// θ from atan2, for stresses of every sign combination and orientation.
    #[test]
    fn artificial_stress_matches_the_rotated_principal_form() {
        let by_angle = |sxx: f64, syy: f64, sxy: f64, rho: f64, eps: f64| {
            let c = 0.5 * (sxx + syy);
            let r = (0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy).sqrt();
            let (s1, s2) = (c + r, c - r);
            if s1 <= 0.0 {
                return [0.0; 3];
            }
            let th = 0.5 * (2.0 * sxy).atan2(sxx - syy);
            let (sn, cs) = th.sin_cos();
            let k = -eps / (rho * rho);
            let (r1, r2) = (k * s1, if s2 > 0.0 { k * s2 } else { 0.0 });
            [
                r1 * cs * cs + r2 * sn * sn,
                r1 * sn * sn + r2 * cs * cs,
                (r1 - r2) * sn * cs,
            ]
        };
        let mut n = 0;
        for a in -4..=4 {
            for b in -4..=4 {
                for c in -4..=4 {
                    let (sxx, syy, sxy) = (a as f64 * 1.3e6, b as f64 * 0.7e6, c as f64 * 0.9e6);
                    let want = by_angle(sxx, syy, sxy, 7800.0, 0.3);
                    let got = artificial_stress(sxx, syy, sxy, 7800.0, 0.3);
                    let scale = want.iter().map(|v| v.abs()).fold(1e-30, f64::max);
                    for k in 0..3 {
                        assert!(
                            (got[k] - want[k]).abs() <= 1e-12 * scale,
                            "σ = ({sxx}, {syy}, {sxy}): {got:?} vs {want:?}"
                        );
                    }
                    n += (want != [0.0; 3]) as usize;
                }
            }
        }
        assert!(n > 100, "only {n} tensile cases");
    }
}
