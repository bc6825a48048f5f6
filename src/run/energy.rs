//! The energy audit of a run (`summary.json` → `energy`), in the manner of LS-DYNA's
//! `glstat` energy ratio and Abaqus' ALLWK against ALLIE + ALLKE: the work the boundaries did
//! on the material, W = −Σ_steps F_b·Δd_b (F_b the force of the material on boundary b in the
//! step, Δd_b its travel in the step; a fixed wall does none), against the change of kinetic
//! plus internal energy, KE + IE − E₀ (E₀ at the first sample).
//!
//! Internal energy integrates (18): the pressure work, the deviatoric work (stored elastic
//! energy plus plastic dissipation), each over a drift by the trapezoidal rule, and the heat
//! of the artificial viscosity. The part of it that is stored elastically is the series'
//! `elastic_energy`; the rest is dissipated. The heat of Coulomb friction at walls and
//! between bodies, which no particle's internal energy receives, is integrated beside it
//! (Q = Σ_steps dt·[`FrictionHeat`], LS-DYNA's sliding-interface energy), and so is the work
//! the artificial stress does on the flow (W_R = Σ_steps dt·[`ArtificialStressWork`], a
//! numerical source, as a finite-element code reports its hourglass energy), and so is the
//! energy the contacts' normal forces take from the material (E_c = Σ_steps dt·[`ContactWork`]:
//! what the penalty springs hold and the debris dashpots dissipate; with Q, LS-DYNA's
//! sliding-interface energy): the balance is W + W_R + E₀ = KE + IE + Q + E_c. What it leaves
//! unaccounted is the wall guard's corrections, the energy of particles since they failed
//! and the time-integration error.
//!
//! The imbalance at a sample is that remainder over E₀ + W (LS-DYNA's 1 − energy ratio;
//! positive: energy lost). Its largest magnitude is taken over the samples where E₀ + W has
//! reached 1 % of its final value, so the first steps of the ramp, where both sides are
//! nearly zero, do not dominate it.

use super::series::Sample;
use super::summary::Named;
use crate::resources::{
    ArtificialStressWork, BlowUp, Bodies, Boundaries, ContactWork, FrictionHeat, SimClock,
};
use bevy_ecs::world::World;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// The largest imbalance a run may show and still pass the audit.
pub const TOLERANCE: f64 = 0.05;

/// Share of the final E₀ + W below which a sample does not enter the largest imbalance.
const SIGNIFICANT: f64 = 0.01;

/// The audit's running state.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct EnergyAudit {
    /// Work of each boundary on the material so far, J/m.
    work: Vec<f64>,
    /// Each boundary's displacement after the last step, m.
    displacement: Vec<DVec2>,
    /// KE + IE at the first sample, J/m.
    initial: Option<f64>,
    /// Heat of friction so far, Q, J/m.
    #[serde(default)]
    friction: f64,
    /// Work of the artificial stress on the flow so far, J/m.
    #[serde(default)]
    artificial: f64,
    /// Energy the contacts' normal forces took from the material so far, J/m.
    #[serde(default)]
    contact: f64,
    /// Per sample: (time, W, KE + IE + Q + E_c − W_R).
    samples: Vec<(f64, f64, f64)>,
    /// The last sample's energies: kinetic, internal, elastic.
    last: (f64, f64, f64),
}

/// The audit as reported.
#[derive(Clone, Debug, Serialize)]
pub struct EnergyReport {
    /// Work of all boundaries on the material, W, J/m.
    pub external_work_j_per_m: f64,
    /// W per boundary, J/m.
    pub work_by_boundary_j_per_m: Named<f64>,
    /// KE + IE at the start, E₀, J/m.
    pub initial_j_per_m: f64,
    /// Kinetic energy at the end, J/m.
    pub kinetic_j_per_m: f64,
    /// Internal energy at the end, J/m.
    pub internal_j_per_m: f64,
    /// The part of it stored elastically, J/m.
    pub elastic_j_per_m: f64,
    /// The part dissipated (plastic work and artificial viscosity), J/m.
    pub dissipated_j_per_m: f64,
    /// Heat of Coulomb friction at walls and between bodies, Q, J/m (not in IE).
    pub friction_heat_j_per_m: f64,
    /// Work of the artificial stress on the flow, W_R, J/m (a numerical source).
    pub artificial_stress_work_j_per_m: f64,
    /// Energy the contacts' normal forces took from the material, E_c, J/m: what the
    /// penalty springs hold and the debris dashpots dissipated.
    pub contact_energy_j_per_m: f64,
    /// W + W_R + E₀ − KE − IE − Q − E_c at the end, J/m: the wall guard's corrections, the
    /// energy of particles since they failed, the integration error.
    pub unaccounted_j_per_m: f64,
    /// Unaccounted over E₀ + W at the end.
    pub imbalance: f64,
    /// The largest |imbalance| over the run, signed.
    pub max_imbalance: f64,
    /// When it occurred, s.
    pub max_imbalance_time_s: f64,
    /// |max_imbalance| ≤ 5 %.
    pub balanced: bool,
}

impl EnergyAudit {
    /// Starts the audit of `world`.
    pub fn new(world: &World) -> Self {
        let b = &world.resource::<Boundaries>().0;
        Self {
            work: vec![0.0; b.len()],
            displacement: b.iter().map(|b| b.displacement).collect(),
            ..Self::default()
        }
    }

    /// Adds the boundaries' work in the step just taken.
    #[inline]
    pub fn after_step(&mut self, world: &World) {
        if let Some(c) = world.get_resource::<SimClock>() {
            if let Some(q) = world.get_resource::<FrictionHeat>() {
                self.friction += (q.walls + q.bodies) * c.dt;
            }
            if let Some(a) = world.get_resource::<ArtificialStressWork>() {
                self.artificial += a.power * c.dt;
            }
            if let Some(w) = world.get_resource::<ContactWork>() {
                self.contact += w.power * c.dt;
            }
        }
        let b = &world.resource::<Boundaries>().0;
        for ((w, d), b) in self.work.iter_mut().zip(&mut self.displacement).zip(b) {
            *w -= b.force.dot(b.displacement - *d);
            *d = b.displacement;
        }
    }

    /// Takes a series sample.
    pub fn sample(&mut self, s: &Sample) {
        let e = s.kinetic_energy + s.internal_energy;
        self.initial.get_or_insert(e);
        self.samples.push((
            s.time,
            self.work.iter().sum(),
            e + self.friction + self.contact - self.artificial,
        ));
        self.last = (s.kinetic_energy, s.internal_energy, s.elastic_energy);
    }

    /// The energy-creation stop: a sample at which KE + IE + Q exceed the work put in
    /// (W + W_R + E₀) by more than `bound` (`run.max_energy_created`) times E₀ + W is a run
    /// whose time integration makes energy (a Courant number near its limit, say): its
    /// results are not the scene's. Checked from `from` s (the end of the punch's ramp,
    /// where W is no longer near zero). The diagnostic names the body with the most internal
    /// energy.
    pub fn created_beyond(
        &self,
        s: &Sample,
        bound: Option<f64>,
        from: f64,
        bodies: &Bodies,
    ) -> Option<BlowUp> {
        let bound = bound?;
        let &(t, w, e) = self.samples.last()?;
        let e0 = self.initial.unwrap_or(0.0);
        let input = e0 + w;
        if t <= from || input <= 0.0 {
            return None;
        }
        let created = (e - e0 - w) / input;
        if created <= bound {
            return None;
        }
        Some(super::watch::run_stop(
            s,
            bodies,
            |b| b.internal_energy,
            "energy",
            created,
            format!(
                "kinetic + internal energy, friction heat and contact energy less the artificial \
                 stress's work, {e:.4e} J/m, exceed the work put in, {input:.4e} J/m, by {:.1} % \
                 of it, above run.max_energy_created = {bound}: the time integration is making \
                 energy; lower numerics.cfl",
                100.0 * created
            ),
        ))
    }

    /// The report (`names`: the boundaries').
    pub fn report(&self, names: &[String]) -> EnergyReport {
        let e0 = self.initial.unwrap_or(0.0);
        let w: f64 = self.work.iter().sum();
        let (ke, ie, el) = self.last;
        let (q, a, c) = (self.friction, self.artificial, self.contact);
        let unaccounted = w + a + e0 - ke - ie - q - c;
        let ratio = |w: f64, e: f64| {
            let r = e0 + w;
            if r != 0.0 { (w + e0 - e) / r } else { 0.0 }
        };
        let final_ref = (e0 + w).abs();
        let (max_imbalance, max_imbalance_time_s) = self
            .samples
            .iter()
            .filter(|(_, w, _)| (e0 + w).abs() >= SIGNIFICANT * final_ref)
            .map(|&(t, w, e)| (ratio(w, e), t))
            .fold(
                (0.0f64, 0.0),
                |m, x| if x.0.abs() > m.0.abs() { x } else { m },
            );
        EnergyReport {
            external_work_j_per_m: w,
            work_by_boundary_j_per_m: Named(
                names
                    .iter()
                    .cloned()
                    .zip(self.work.iter().copied())
                    .collect(),
            ),
            initial_j_per_m: e0,
            kinetic_j_per_m: ke,
            internal_j_per_m: ie,
            elastic_j_per_m: el,
            dissipated_j_per_m: ie - el,
            friction_heat_j_per_m: q,
            artificial_stress_work_j_per_m: a,
            contact_energy_j_per_m: c,
            unaccounted_j_per_m: unaccounted,
            imbalance: ratio(w, ke + ie + q + c - a),
            max_imbalance,
            max_imbalance_time_s,
            balanced: max_imbalance.abs() <= TOLERANCE,
        }
    }
}
