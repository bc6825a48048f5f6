//! Damage evolution (12), (13) and invalidation of failed particles.
//!
//! Per valid particle whose material has a [`DamageLaw`], after the return mapping of the
//! step has produced the plastic increment Δε_p (`Stress::dep`, already added to ε_p):
//!
//! - η = σ_m/σ_eq = −P/σ_eq, and η = 0 when σ_eq ≈ 0 (no deviatoric stress, no plastic flow);
//! - ε_f = [D₁ + D₂ exp(D₃η)][1 + D₄ ln max(ε̇*, 1)][1 + D₅T*]  (13), ε̇* = ε̇/ε̇₀ with the
//!   quasi-static rate of `Stress::eps_rate` and ε̇₀ of the material's Johnson-Cook set
//!   (1 s⁻¹ for an elastic material), T* of the material's fixed temperature;
//! - ΔD = D_c/(ε_f − ε_d) · Δε_p′  (12), where Δε_p′ is the part of this step's increment
//!   above the onset strain ε_d. The law is integrated in the plastic increment, not in dt,
//!   so at constant η, D = D_c(ε_p − ε_d)/(ε_f − ε_d) holds exactly and D reaches D_c when
//!   ε_p = ε_f, whatever the step size;
//! - with `numerics.damage_coupling` = `Uncoupled` D is an indicator only: it accumulates
//!   past D_c (unclamped), never softens the yield stress and never invalidates a particle;
//!   the first particle to reach D_c is kept as [`DamageLog::first_critical`];
//! - otherwise (the paper's coupled model), once D ≥ D_c the particle becomes **invalid** (D clamped to D_c): it leaves every SPH sum
//!   (from the next step on the pair passes leave it out of the listed pairs, with no list
//!   build: see `PairRec` in [`crate::systems::neighbors`]), keeps
//!   moving ballistically with its wall contact, and pushes valid material by the repulsion
//!   (19) of [`crate::systems::repulsion`], whose contact distance for it is
//!   `Damage::debris_r0` = min(dx, distance to its nearest particle at failure). Each
//!   invalidation is recorded in [`DamageLog`].
//!
//! **Decision (triaxiality sign)**, docs/physics.md §2.5: η = −P/σ_eq, the standard Johnson-Cook
//! convention (positive in tension). The paper's text says P/σ_eq; a law whose constants were
//! printed for that convention carries [`TriaxialitySign::Paper`] and converts inside
//! [`DamageLaw::fracture_strain`], so this system always passes the standard η.
//!
//! **Decision (triaxiality outside the declared range)**: the law is evaluated as written at
//! any η, with its floor ε_f,min when it has one. Clamping η to `triaxiality_range` would cap
//! ε_f under strong compression (η ≪ −1, e.g. under the punch or inside a can), which is the
//! very effect that keeps a canned core intact (paper §3.2). Where the written law gives
//! ε_f ≤ ε_d (only possible outside the range `materials::validate` checked, and without a
//! floor), [`DamageLaw::damage_rate`] returns +∞ and the particle fails at once rather than
//! gaining negative damage. [`DamageLog`] counts the plastic increments taken outside the
//! declared range and keeps the extreme η seen, so a run shows how far it extrapolated.
//!
//! References: G.R. Johnson, W.H. Cook, Eng. Fract. Mech. 21 (1985) 31 (fracture strain (13));
//! T. Børvik, O.S. Hopperstad, T. Berstad, M. Langseth, Eur. J. Mech. A/Solids 20 (2001) 685
//! (linear damage evolution (12) with onset strain and critical damage); the paper's §2.2 and
//! eqs. (12), (13).
//!
//! [`DamageLaw`]: crate::materials::DamageLaw
//! [`DamageLaw::fracture_strain`]: crate::materials::DamageLaw::fracture_strain
//! [`DamageLaw::damage_rate`]: crate::materials::DamageLaw::damage_rate
//! [`TriaxialitySign::Paper`]: crate::materials::TriaxialitySign::Paper

use crate::components::{Damage, Density, Kinematics, Material, Particle, Stress};
use crate::materials::{DamageLaw, MaterialSpec, StressState};
use crate::particle_table;
use crate::resources::{MaterialTable, NeighborList, SimClock, SimConfig};
use crate::systems::damage_state::DamageState;
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;
use serde::Serialize;

/// One particle that became invalid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct InvalidationEvent {
    /// Particle id ([`Particle::id`]).
    pub particle: u32,
    /// Body index ([`Particle::body`]).
    pub body: u16,
    /// Step during which it failed.
    pub step: u64,
    /// Time at the start of that step, s (the time of the state the damage was evaluated on).
    pub time: f64,
    /// Position at that time, m.
    pub x: DVec2,
    /// Triaxiality η = −P/σ_eq of the failing increment.
    pub eta: f64,
    /// Equivalent plastic strain at failure.
    pub eps_p: f64,
    /// Fracture strain ε_f (13) of the failing increment (NaN for an isolated particle).
    pub eps_f: f64,
    /// Why it became invalid.
    pub cause: InvalidationCause,
    /// It had a free surface within its kernel when it failed: the Shepard sum of its
    /// same-body valid neighbours, Σⱼ Vⱼ Wᵢⱼ (itself included; ≈ 1 inside a body, ≈ ½ on a
    /// flat surface), was below [`FREE_SURFACE_SHEPARD`], and no particle of another body and
    /// no wall was within contact range (a body's face pressed on a can or a die wall is not
    /// free).
    pub at_free_surface: bool,
}

/// Shepard sum below which a failing particle is said to sit at a free surface
/// ([`InvalidationEvent::at_free_surface`]).
pub const FREE_SURFACE_SHEPARD: f64 = 0.8;

/// The distance from row `i` to its nearest other particle, and whether it sits at a free
/// surface ([`InvalidationEvent::at_free_surface`]); `was_valid(j)`: validity at the start of
/// the step. Brute force over all particles: called only for the rows that fail.
#[allow(clippy::too_many_arguments)]
fn surroundings(
    i: usize,
    kin: &[Kinematics],
    part: &[Particle],
    den: &[Density],
    was_valid: &(dyn Fn(usize) -> bool + Sync),
    near_wall: bool,
    kernel: crate::kernel::CubicSpline,
    dx: f64,
) -> (f64, bool) {
    let xi = kin[i].x;
    let support2 = kernel.support2();
    let contact2 = (1.5 * dx) * (1.5 * dx);
    let (nearest2, shepard, other2) = (0..kin.len())
        .into_par_iter()
        .filter(|&j| j != i)
        .map(|j| {
            let d2 = (kin[j].x - xi).length_squared();
            let same = part[j].body == part[i].body;
            let w = if same && was_valid(j) && d2 < support2 {
                part[j].mass / den[j].rho * kernel.w(d2.sqrt())
            } else {
                0.0
            };
            let other = if same || !was_valid(j) {
                f64::INFINITY
            } else {
                d2
            };
            (d2, w, other)
        })
        .reduce(
            || (f64::INFINITY, 0.0, f64::INFINITY),
            |a, b| (a.0.min(b.0), a.1 + b.1, a.2.min(b.2)),
        );
    let shepard = shepard + part[i].mass / den[i].rho * kernel.w(0.0);
    let free = shepard < FREE_SURFACE_SHEPARD && other2 > contact2 && !near_wall;
    (nearest2.sqrt(), free)
}

/// Why a particle became invalid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InvalidationCause {
    /// Its damage reached D_c (12).
    Damage,
    /// Fewer than [`MIN_SPH_NEIGHBOURS`] valid same-body neighbours were left within the list
    /// radius: a fragment too small for SPH sums to mean anything.
    Isolated,
}

/// A valid particle with fewer same-body SPH neighbours than this (within the list radius
/// 2h + skin, ≈ 38 in a full lattice, ≈ 20 on a flat free surface, ≈ 10 at a right-angled
/// corner, 4–6 in a one-particle-wide filament) becomes invalid ([`InvalidationCause::Isolated`]).
///
/// **Decision**: a dimer or trimer of valid particles among debris has degenerate SPH sums
/// (the cubic spline's ∇W → 0 as r → 0, so nothing keeps the pair apart: the pairing
/// instability). Measured in mg_bare at dx = 0.5 mm: a valid particle whose only close valid
/// neighbour approached from 0.61 dx to 0.19 dx within 40 µs was thrown at 3.4×10⁴ m/s
/// through the die's outer corner, stopping the run. FE codes delete elements that lose
/// their connectivity for the same reason.
pub const MIN_SPH_NEIGHBOURS: u32 = 4;

/// Every invalidation of the run, in the order they happened, plus how far the damage laws
/// were evaluated outside their declared triaxiality range.
#[derive(Resource, Clone, Debug, Default, Serialize)]
pub struct DamageLog {
    /// Invalidation events (within one step, in particle-id order).
    pub events: Vec<InvalidationEvent>,
    /// Plastic increments (particle-steps with Δε_p > 0 and a damage law) evaluated at an η
    /// outside the law's `triaxiality_range`.
    pub outside_range: u64,
    /// Smallest and largest η at which a plastic increment accumulated damage
    /// (`None` before the first one).
    pub eta_seen: Option<(f64, f64)>,
    /// Per body (index = [`Particle::body`]): the plastic strain that accumulated damage,
    /// Σ Δε_p; the same weighted by its triaxiality, Σ η Δε_p; and the part taken at η > 0
    /// (hydrostatic tension); and the part taken with a tensile largest principal stress
    /// (σ₁ > 0, what the Cockcroft–Latham criterion integrates). `summary.json` reports the
    /// Δε_p-weighted mean η and the two tensile fractions per body: they say how much the
    /// confinement (a can, the die) protected it.
    pub plastic_by_body: Vec<[f64; 4]>,
    /// Per body: the plastic strain that accumulated damage, Σ Δε_p, binned by the η it was
    /// taken at, bins bounded by [`TRIAXIALITY_BIN_EDGES`] (first bin below the first edge,
    /// last bin above the last).
    pub plastic_eta_hist_by_body: Vec<[f64; TRIAXIALITY_BINS]>,
    /// Particles made invalid as isolated ([`InvalidationCause::Isolated`]).
    pub isolated: u64,
    /// With uncoupled damage: the first particle whose D reached D_c (what would have been
    /// the first failure of a criterion run on this flow). `None` in coupled runs, whose
    /// first failure is [`DamageLog::first_invalid`].
    pub first_critical: Option<InvalidationEvent>,
}

/// Bin edges of the triaxiality histogram of plastic strain ([`DamageLog`]): the uniaxial
/// tension and compression values ±1/3, pure shear 0, and the range −1.5…−0.2 that confined
/// metal forming meets (the shear plane of frictionless ECAP sits near −1/√3 ≈ −0.58).
pub const TRIAXIALITY_BIN_EDGES: [f64; 11] = [
    -1.5,
    -1.0,
    -0.8,
    -0.7,
    -0.6,
    -0.5,
    -0.4,
    -1.0 / 3.0,
    -0.2,
    0.0,
    1.0 / 3.0,
];

/// Number of bins of the triaxiality histogram (one more than the edges).
pub const TRIAXIALITY_BINS: usize = TRIAXIALITY_BIN_EDGES.len() + 1;

/// Histogram bin of η: the number of edges at or below it.
#[inline(always)]
fn eta_bin(eta: f64) -> usize {
    TRIAXIALITY_BIN_EDGES.iter().filter(|&&e| eta >= e).count()
}

impl DamageLog {
    /// The first invalidation of the run (what `summary.json` reports as `first_invalid`).
    pub fn first_invalid(&self) -> Option<&InvalidationEvent> {
        self.events
            .iter()
            .find(|e| e.cause == InvalidationCause::Damage)
    }
}

/// Triaxiality η = σ_m/σ_eq = −P/σ_eq; 0 where σ_eq is negligible against the shear modulus
/// (no deviatoric stress, hence no plastic increment and no damage either).
#[inline(always)]
pub fn triaxiality(p: f64, seq: f64, shear: f64) -> f64 {
    if seq > 1e-12 * shear && seq > 0.0 {
        -p / seq
    } else {
        0.0
    }
}

/// Damage increment (12) of the Johnson-Cook criterion for one return-mapping increment
/// `dep` that ended at `eps_p`, at fixed η, rate ratio and T*: D_c/(ε_f − ε_d) times the part
/// of the increment above ε_d. Returns (ΔD, ε_f); ΔD is +∞ where the law gives ε_f ≤ ε_d.
/// (Other criteria: [`DamageLaw::increment`].)
#[inline(always)]
pub fn damage_increment(
    law: &DamageLaw,
    eps_p: f64,
    dep: f64,
    eta: f64,
    rate_ratio: f64,
    t_star: f64,
) -> (f64, f64) {
    let eps_f = law.fracture_strain(eta, rate_ratio, t_star);
    let above_onset = eps_p - (eps_p - dep).max(law.onset_strain);
    (
        law.damage_rate(eps_p, above_onset, eta, rate_ratio, t_star),
        eps_f,
    )
}

/// Reference strain rate ε̇₀ of a material's rate terms: its Johnson-Cook ε̇₀, or 1 s⁻¹
/// (docs/physics.md §2.4) for an elastic material.
fn ref_rate(spec: &MaterialSpec) -> f64 {
    spec.johnson_cook().map_or(1.0, |jc| jc.ref_strain_rate)
}

/// Per-thread accumulation of one damage pass.
#[derive(Default)]
struct Pass {
    /// (row, η, ε_f, cause) of particles that failed in this step.
    failed: Vec<(usize, f64, f64, InvalidationCause)>,
    outside: u64,
    eta: Option<(f64, f64)>,
    /// Σ Δε_p, Σ η Δε_p, Σ_{η>0} Δε_p per body.
    by_body: Vec<[f64; 4]>,
    /// Σ Δε_p per triaxiality bin per body.
    hist: Vec<[f64; TRIAXIALITY_BINS]>,
}

impl Pass {
    /// Adds one plastic increment Δε_p of body `b`, read at η and σ₁/σ_eq, to the statistics.
    fn record(&mut self, b: usize, law: &DamageLaw, eta: f64, s1_ratio: f64, dep: f64) {
        let (lo, hi) = law.triaxiality_range;
        self.outside += u64::from(eta < lo || eta > hi);
        self.eta = Some(
            self.eta
                .map_or((eta, eta), |(a, b)| (a.min(eta), b.max(eta))),
        );
        if self.by_body.len() <= b {
            self.by_body.resize(b + 1, [0.0; 4]);
        }
        let sums = &mut self.by_body[b];
        sums[0] += dep;
        sums[1] += eta * dep;
        if eta > 0.0 {
            sums[2] += dep;
        }
        if s1_ratio > 0.0 {
            sums[3] += dep;
        }
        if self.hist.len() <= b {
            self.hist.resize(b + 1, [0.0; TRIAXIALITY_BINS]);
        }
        self.hist[b][eta_bin(eta)] += dep;
    }

    /// Adds the step's statistics to the run's log; returns the failures.
    fn into_log(self, log: &mut DamageLog) -> Vec<(usize, f64, f64, InvalidationCause)> {
        log.outside_range += self.outside;
        if log.plastic_by_body.len() < self.by_body.len() {
            log.plastic_by_body.resize(self.by_body.len(), [0.0; 4]);
        }
        for (a, b) in log.plastic_by_body.iter_mut().zip(&self.by_body) {
            for k in 0..4 {
                a[k] += b[k];
            }
        }
        add_hist(&mut log.plastic_eta_hist_by_body, &self.hist);
        if let Some((a, b)) = self.eta {
            log.eta_seen = Some(
                log.eta_seen
                    .map_or((a, b), |(lo, hi)| (lo.min(a), hi.max(b))),
            );
        }
        self.failed
    }

    fn merge(mut self, o: Pass) -> Pass {
        self.failed.extend(o.failed);
        self.outside += o.outside;
        self.eta = match (self.eta, o.eta) {
            (Some(a), Some(b)) => Some((a.0.min(b.0), a.1.max(b.1))),
            (a, b) => a.or(b),
        };
        if self.by_body.len() < o.by_body.len() {
            self.by_body.resize(o.by_body.len(), [0.0; 4]);
        }
        for (a, b) in self.by_body.iter_mut().zip(&o.by_body) {
            for k in 0..4 {
                a[k] += b[k];
            }
        }
        add_hist(&mut self.hist, &o.hist);
        self
    }
}

/// Adds the per-body histograms `b` into `a`, growing `a` to as many bodies.
fn add_hist(a: &mut Vec<[f64; TRIAXIALITY_BINS]>, b: &[[f64; TRIAXIALITY_BINS]]) {
    if a.len() < b.len() {
        a.resize(b.len(), [0.0; TRIAXIALITY_BINS]);
    }
    for (x, y) in a.iter_mut().zip(b) {
        for k in 0..TRIAXIALITY_BINS {
            x[k] += y[k];
        }
    }
}

/// State of the isolated-fragment check kept between steps.
#[derive(Default)]
pub struct IsolationScratch {
    /// `NeighborList::rebuilds` at the last check.
    last_rebuild: Option<u64>,
    /// Some particle failed since the last check.
    pending: bool,
    /// Same-body neighbour count per particle.
    counts: Vec<u32>,
    /// The rows that failed by damage in this step.
    failed_now: Vec<bool>,
}

/// One step of the damage law's time window: the exponential sums `w` (P, τ, weight) take
/// the new state with weight `a` and the old with 1 − a; returns the windowed (P, τ), the
/// sums divided by the summed weights (the first step's state itself, whatever a).
fn windowed(w: &mut [f64; 6], a: f64, p: f64, tau: [f64; 4]) -> (f64, [f64; 4]) {
    let new = [p, tau[0], tau[1], tau[2], tau[3], 1.0];
    for k in 0..6 {
        w[k] = (1.0 - a) * w[k] + a * new[k];
    }
    if w[5] <= 0.0 {
        return (p, tau);
    }
    let g = 1.0 / w[5];
    (w[0] * g, [w[1] * g, w[2] * g, w[3] * g, w[4] * g])
}

/// Accumulates damage (12), (13) from this step's plastic increment and invalidates the
/// particles that reach D_c.
#[allow(clippy::too_many_arguments)] // a system's parameters are its data
pub fn damage(
    mut q: Query<(
        &Particle,
        &Material,
        &Kinematics,
        &Density,
        &Stress,
        &mut Damage,
    )>,
    averaged: Option<Res<DamageState>>,
    mats: Res<MaterialTable>,
    clock: Res<SimClock>,
    mut nl: ResMut<NeighborList>,
    mut log: ResMut<DamageLog>,
    cfg: Res<SimConfig>,
    mut scratch: Local<IsolationScratch>,
) {
    let dx = cfg.dx;
    let Some((part, mat, kin, den, st, mut dmg)) = particle_table!(q) else {
        return;
    };
    let dmg = dmg.bypass_change_detection();
    let coupled = cfg.damage_coupled;
    // Each fixed chunk of rows sums into its own `Pass` and the chunks are merged in order, so
    // that the log's sums have the same bits on any number of threads (a rayon fold adds
    // where the scheduler splits).
    const CHUNK: usize = 1024;
    // With `numerics.damage_smoothing` the law reads the kernel-averaged stress state and
    // plastic increment of `damage_state` (systems/damage_state.rs), else the particle's own.
    let averaged = averaged
        .as_deref()
        .filter(|a| cfg.damage_smoothing > 0.0 && a.rows.len() == dmg.len());
    // With `numerics.damage_time_window` τ_w the law reads the stress low-passed over the
    // last drift's interval: weight a = 1 − exp(−Δt/τ_w) for the new value.
    let window = (cfg.damage_time_window > 0.0)
        .then(|| 1.0 - (-clock.dt_prev / cfg.damage_time_window).exp());
    let one = |acc: &mut Pass, i: usize, d: &mut Damage| {
        let s = &st[i];
        let (mut p, mut tau, mut seq, eps_p, dep) = if let Some(avg) = averaged {
            let a = &avg.rows[i];
            let seq = crate::systems::constitutive::von_mises(&a.tau);
            (a.p, a.tau, seq, a.eps_p, a.dep)
        } else {
            (den[i].p, s.tau, s.seq, s.eps_p, s.dep)
        };
        if !d.valid {
            return;
        }
        if let Some(a) = window {
            (p, tau) = windowed(&mut d.window, a, p, tau);
            seq = crate::systems::constitutive::von_mises(&tau);
        }
        if dep <= 0.0 {
            return;
        }
        let state = StressState::of(p, &tau, seq, mat[i].shear);
        let spec = &mats.entries[mat[i].id as usize].1;
        let Some(law) = spec.damage.as_ref() else {
            return;
        };
        let eta = state.eta;
        let ratio = s.eps_rate / ref_rate(spec);
        let (dd, eps_f) = law.increment(eps_p, dep, state, ratio, spec.homologous_temperature());
        acc.record(part[i].body as usize, law, eta, state.s1_ratio, dep);
        let before = d.d;
        if !coupled {
            // Where the written law gives ε_f ≤ ε_d (ΔD = +∞) the criterion is met at
            // once: D reads D_c, not +∞ (which summary.json could not even write).
            d.d = if dd.is_finite() {
                d.d + dd
            } else {
                d.d.max(law.critical_damage)
            };
            if before < law.critical_damage && d.d >= law.critical_damage {
                acc.failed.push((i, eta, eps_f, InvalidationCause::Damage));
            }
        } else {
            d.d += dd;
            if d.d >= law.critical_damage {
                d.d = law.critical_damage;
                d.valid = false;
                acc.failed.push((i, eta, eps_f, InvalidationCause::Damage));
            }
        }
    };
    let passes: Vec<Pass> = dmg
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, rows)| {
            let mut acc = Pass::default();
            for (k, d) in rows.iter_mut().enumerate() {
                one(&mut acc, c * CHUNK + k, d);
            }
            acc
        })
        .collect();
    let mut failed = passes
        .into_iter()
        .fold(Pass::default(), Pass::merge)
        .into_log(&mut log);
    let event = |&(i, eta, eps_f, cause): &(usize, f64, f64, InvalidationCause),
                 at_free_surface: bool| InvalidationEvent {
        particle: part[i].id,
        body: part[i].body,
        step: clock.step,
        time: clock.t,
        x: kin[i].x,
        eta,
        eps_p: st[i].eps_p,
        eps_f,
        cause,
        at_free_surface,
    };
    let near_wall = |i: usize| nl.near_wall.get(i).copied().unwrap_or(false);
    if !coupled {
        // Indicator only: keep the first particle to reach D_c (lowest id within the step),
        // invalidate nothing, and leave isolated fragments alone as a scene without damage
        // does (there is no repulsion system to push them).
        if log.first_critical.is_none()
            && let Some(f) = failed.iter().min_by_key(|f| part[f.0].id)
        {
            let valid = |j: usize| dmg[j].valid;
            let (_, free) =
                surroundings(f.0, kin, part, den, &valid, near_wall(f.0), cfg.kernel, dx);
            log.first_critical = Some(event(f, free));
        }
        return;
    }
    isolated_fragments(
        &mut scratch,
        &nl,
        &cfg,
        part,
        kin,
        dmg,
        &mut failed,
        &mut log,
    );
    if failed.is_empty() {
        return;
    }
    // Debris contact distance: dx, or the distance to the nearest particle now if closer, so
    // the repulsion of the new debris starts unloaded (a spring born compressed at 0.7 dx in a
    // disordered shear band kicks its neighbours by ~10² m/s per step). Brute force over all
    // particles: only rows that failed in this step, few.
    let mut failing = vec![false; dmg.len()];
    for f in &failed {
        failing[f.0] = true;
    }
    let mut surface = Vec::with_capacity(failed.len());
    for &(i, _, _, _) in &failed {
        let valid = |j: usize| dmg[j].valid || failing[j];
        let (nearest, free) = surroundings(i, kin, part, den, &valid, near_wall(i), cfg.kernel, dx);
        surface.push(free);
        dmg[i].debris_r0 = nearest.min(dx);
    }
    let start = log.events.len();
    log.events
        .extend(failed.iter().zip(&surface).map(|(f, &s)| event(f, s)));
    log.events[start..].sort_by_key(|e| e.particle);
    // The pair passes drop the new invalid particles from the next sums by themselves
    // (their NaN position in `PairRec`, systems/neighbors.rs; salva #28); the repulsion
    // starts visiting them and their candidates, and the next step checks for isolated
    // fragments.
    for &(i, _, _, _) in &failed {
        nl.mark_failed(i);
    }
    scratch.pending = true;
}

/// Isolated fragments (docs/physics.md §2.5), checked in the step after a failure and whenever
/// the lists were rebuilt: a valid particle with fewer than [`MIN_SPH_NEIGHBOURS`] valid
/// same-body neighbours within the list radius, counted over the listed pairs (a failure does
/// not rebuild the lists), becomes invalid and joins `failed`. Validity is taken as it was at
/// the start of this step: a row that failed by damage in this step still counts as its
/// neighbours' neighbour, as in a list built at the start of the step.
#[allow(clippy::too_many_arguments)]
fn isolated_fragments(
    scratch: &mut IsolationScratch,
    nl: &NeighborList,
    cfg: &SimConfig,
    part: &[Particle],
    kin: &[Kinematics],
    dmg: &mut [Damage],
    failed: &mut Vec<(usize, f64, f64, InvalidationCause)>,
    log: &mut DamageLog,
) {
    let check = scratch.last_rebuild != Some(nl.rebuilds) || scratch.pending;
    if check && nl.start.len() == dmg.len() + 1 {
        scratch.last_rebuild = Some(nl.rebuilds);
        scratch.pending = false;
        let IsolationScratch {
            counts, failed_now, ..
        } = &mut *scratch;
        failed_now.clear();
        failed_now.resize(dmg.len(), false);
        for f in failed.iter() {
            failed_now[f.0] = true;
        }
        let was_valid = |j: usize| dmg[j].valid || failed_now[j];
        let r2 = cfg.list_radius() * cfg.list_radius();
        counts.clear();
        counts.resize(dmg.len(), 0);
        for i in 0..dmg.len() {
            if !was_valid(i) {
                continue;
            }
            let row = &nl.pairs[nl.start[i] as usize..nl.start[i + 1] as usize];
            for &j in row {
                let j = j as usize;
                if was_valid(j) && (kin[i].x - kin[j].x).length_squared() < r2 {
                    counts[i] += 1;
                    counts[j] += 1;
                }
            }
        }
        // Rows that failed by damage in this step are already invalid.
        for i in 0..dmg.len() {
            if dmg[i].valid && !part[i].fixed && counts[i] < MIN_SPH_NEIGHBOURS {
                dmg[i].valid = false;
                failed.push((i, f64::NAN, f64::NAN, InvalidationCause::Isolated));
                log.isolated += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::materials::lookup;

    /// The time window is a first-order low-pass normalised from its start: the first
    /// state is read as it is, a constant stays constant, and a step reaches 1 − e^(−t/τ).
    #[test]
    fn time_window_is_a_normalised_first_order_low_pass() {
        let (tau_w, dt): (f64, f64) = (1.0e-5, 1.0e-8);
        let a = 1.0 - (-dt / tau_w).exp();
        let mut w = [0.0; 6];
        let (p, t) = windowed(&mut w, a, 7.0, [1.0, 2.0, 3.0, 4.0]);
        assert_eq!((p, t), (7.0, [1.0, 2.0, 3.0, 4.0]));
        for _ in 0..100 {
            let (p, _) = windowed(&mut w, a, 7.0, [1.0, 2.0, 3.0, 4.0]);
            assert!((p - 7.0).abs() < 1e-12, "{p}");
        }
        // From a long constant 0, a unit step: after t = τ it reads 1 − 1/e.
        let mut w = [0.0; 6];
        for _ in 0..100_000 {
            windowed(&mut w, a, 0.0, [0.0; 4]);
        }
        let mut p = 0.0;
        for _ in 0..1000 {
            p = windowed(&mut w, a, 1.0, [0.0; 4]).0;
        }
        let exact = 1.0 - (-1.0f64).exp();
        assert!((p - exact).abs() < 1e-6, "{p} against {exact}");
    }

    fn law(name: &str) -> DamageLaw {
        lookup(name).and_then(|m| m.damage).expect("damage law")
    }

    #[test]
    fn triaxiality_sign_and_zero_guard() {
        // Tension (P < 0) is positive η in the standard convention.
        assert_eq!(triaxiality(-100e6, 300e6, 17e9), 1.0 / 3.0);
        assert_eq!(triaxiality(200e6, 100e6, 17e9), -2.0);
        assert_eq!(triaxiality(50e6, 0.0, 17e9), 0.0);
        assert_eq!(triaxiality(50e6, 1e-3, 17e9), 0.0);
    }

    /// An increment that straddles ε_d only counts the part above ε_d.
    #[test]
    fn increment_straddling_onset_counts_part_above_onset() {
        let mut l = law("armco_iron_jc1985");
        l.onset_strain = 0.1;
        let ef = l.fracture_strain(0.0, 1.0, 0.0);
        let (dd, _) = damage_increment(&l, 0.15, 0.1, 0.0, 1.0, 0.0);
        assert!((dd - 0.05 / (ef - 0.1)).abs() < 1e-15, "{dd}");
        let (dd, _) = damage_increment(&l, 0.09, 0.05, 0.0, 1.0, 0.0);
        assert_eq!(dd, 0.0);
    }

    /// Where the written law is ≤ ε_d (outside its validated range, no floor) the particle
    /// fails at once instead of healing.
    #[test]
    fn non_positive_fracture_strain_fails_at_once() {
        let l = law("pure_iron_paper");
        let eta = 4.0; // far outside (−1, 1): −2.20 + 5.43 e^{−1.88} < 0
        assert!(l.fracture_strain(eta, 1.0, 0.0) < 0.0);
        let (dd, _) = damage_increment(&l, 0.5, 1e-4, eta, 1.0, 0.0);
        assert_eq!(dd, f64::INFINITY);
    }
}
