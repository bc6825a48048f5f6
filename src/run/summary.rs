//! `summary.json`: the run's outcome as a typed record ([`Summary`]), serialised in field
//! order. Fields that a scene does not have are `null` (a punch, probes, a damage law), except
//! the per-body damage statistics and the profile's `system_seconds`, which are left out.

use super::Simulation;
use super::energy::EnergyReport;
use super::watch::Watch;
use crate::cracks::Crack;
use crate::resources::{BlowUp, Bodies, MaterialTable, NeighborList, SimConfig};
use crate::scene::DamageCoupling;
use crate::setup::Die;
use crate::state::State;
use crate::systems::damage::{DamageLog, InvalidationEvent, TRIAXIALITY_BIN_EDGES};
use crate::systems::wall_guard::WallGuard;
use glam::DVec2;
use serde::Serialize;
use serde::ser::{SerializeMap, Serializer};
use serde_json::Value;

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Reached its end time (or the end of the punch's stroke).
    Completed,
    /// Cut short by `--steps`, `--until` or `run.max_steps`.
    Stopped,
    /// Stopped by a blow-up ([`Summary::failure`]).
    Failed,
    /// Stopped by Ctrl-C or SIGTERM.
    Interrupted,
}

/// A list of named entries serialised as a JSON object in list order.
#[derive(Clone, Debug, Default)]
pub struct Named<T>(pub Vec<(String, T)>);

impl<T: Serialize> Serialize for Named<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// The run's outcome (`summary.json`).
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Scene name.
    pub scene: String,
    /// How the run ended.
    pub status: Status,
    /// The blow-up that stopped it.
    pub failure: Option<BlowUp>,
    /// Deformable particles.
    pub particles: usize,
    /// Steps completed.
    pub steps: u64,
    /// Simulated time at the end, s.
    pub final_time: f64,
    /// Wall-clock time of the stepping, s.
    pub wall_seconds: f64,
    /// particles × steps / wall_seconds.
    pub particle_steps_per_second: f64,
    /// Worker threads.
    pub threads: usize,
    /// Pair sums in SSE2 lanes.
    pub simd: bool,
    /// Four lanes (AVX2).
    pub avx2: bool,
    /// The four-lane loops compiled for AVX-512VL.
    pub avx512: bool,
    /// Neighbour-list builds.
    pub neighbor_rebuilds: u64,
    /// Sorts of the particle table.
    pub reorders: u64,
    /// Frames written.
    pub frames: usize,
    /// The scene's measurements (`measure:`).
    pub measured: Value,
    /// Per body, in scene order.
    pub bodies: Named<BodySummary>,
    /// The systems run, in order.
    pub schedule: Vec<&'static str>,
    /// The first invalidation.
    pub first_invalid: Option<EventSummary>,
    /// `numerics.damage_coupling`.
    pub damage_coupling: DamageCoupling,
    /// With uncoupled damage: the first particle to reach D_c.
    pub first_critical: Option<EventSummary>,
    /// Particles made invalid as isolated fragments (`null` without a damage log).
    pub isolated_invalid: Option<u64>,
    /// Connected groups of invalid particles.
    pub cracks: Option<Vec<Crack>>,
    /// Quasi-static time scale S.
    pub time_scale: f64,
    /// Largest KE/IE after the punch's ramp.
    pub max_ke_ie_ratio: f64,
    /// Largest punch force along its travel, N/m (`null` without a punch).
    pub peak_punch_force_n_per_m: Option<f64>,
    /// Particles ever found behind a die wall.
    pub wall_crossings: usize,
    /// What the wall guard did (`null` without a die).
    pub wall_guard: Option<WallGuardSummary>,
    /// The probes in the final state (`null` without probes or a die).
    pub probes: Option<Vec<Probe>>,
    /// Mean ε_p over the probes with particles.
    pub mean_probe_eq_strain: Option<f64>,
    /// The energy audit ([`super::energy`]).
    pub energy: EnergyReport,
    /// Seconds per planned system (`--profile` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub system_seconds: Option<Named<f64>>,
}

/// One body's final state.
#[derive(Clone, Debug, Serialize)]
pub struct BodySummary {
    /// Particles.
    pub particles: usize,
    /// Invalid particles.
    pub invalid: usize,
    /// Largest D.
    pub max_damage: f64,
    /// Largest ε_p.
    pub max_eq_strain: f64,
    /// Triaxiality met by the plastic flow that accumulated damage, weighted by Δε_p.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plastic_mean_triaxiality: Option<f64>,
    /// Share of that plastic strain taken at η > 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plastic_tensile_fraction: Option<f64>,
    /// Share taken with σ₁ > 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plastic_sigma1_tensile_fraction: Option<f64>,
    /// That plastic strain binned by η.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plastic_triaxiality_histogram: Option<Histogram>,
    /// Particles whose D reached their law's D_c (where the body has a damage law).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub at_critical_damage: Option<usize>,
}

/// Fractions of a quantity per bin.
#[derive(Clone, Debug, Serialize)]
pub struct Histogram {
    /// Bin edges (first bin below the first edge, last above the last).
    pub edges: [f64; TRIAXIALITY_BIN_EDGES.len()],
    /// Fraction per bin.
    pub fraction: Vec<f64>,
}

/// An invalidation (or the first particle at D_c).
#[derive(Clone, Debug, Serialize)]
pub struct EventSummary {
    /// Body name.
    pub body: String,
    /// Particle id.
    pub particle: u32,
    /// Time, s.
    pub time: f64,
    /// Position x, m.
    pub x: f64,
    /// Position y, m.
    pub y: f64,
    /// Distance to the die's inner corner, m.
    pub distance_to_inner_corner: Option<f64>,
    /// Triaxiality.
    pub eta: f64,
    /// ε_p.
    pub eps_p: f64,
    /// ε_f.
    pub eps_f: f64,
    /// At a free surface when it failed (Shepard sum < 0.8, no other body or wall in
    /// contact range; see `InvalidationEvent::at_free_surface`).
    pub at_free_surface: bool,
}

/// What the wall guard did.
#[derive(Clone, Debug, Serialize)]
pub struct WallGuardSummary {
    /// Particle-steps put back on a wall.
    pub corrections: u64,
    /// Distinct particles put back.
    pub particles: usize,
    /// Deepest penetration, m.
    pub max_depth_m: f64,
    /// The first correction.
    pub first: Option<FirstCorrection>,
}

/// The wall guard's first correction.
#[derive(Clone, Debug, Serialize)]
pub struct FirstCorrection {
    /// Step.
    pub step: u64,
    /// Time, s.
    pub time: f64,
    /// Particle id.
    pub particle: u32,
    /// Depth, m.
    pub depth_m: f64,
}

/// A probe in the final state.
#[derive(Clone, Debug, Serialize)]
pub struct Probe {
    /// `P1`, `P2`, ...
    pub name: String,
    /// Centre x, m.
    pub x: f64,
    /// Centre y, m.
    pub y: f64,
    /// Mean ε_p of its particles (`null`: none).
    pub eq_strain: Option<f64>,
    /// Mean D of its particles.
    pub damage: Option<f64>,
    /// Valid particles of the probe's body within its radius.
    pub particles: usize,
}

/// What the driver knows at the end of a run that the world does not.
pub struct RunFacts {
    /// How it ended.
    pub status: Status,
    /// The blow-up that stopped it.
    pub failure: Option<BlowUp>,
    /// Wall-clock seconds of the stepping.
    pub wall: f64,
    /// Steps taken.
    pub steps_done: u64,
    /// Frames written.
    pub frames: usize,
    /// The scene's measurements.
    pub measured: Value,
    /// The energy audit.
    pub energy: EnergyReport,
    /// The watched quantities.
    pub watch: Watch,
    /// Whether the scene has a punch.
    pub punch: bool,
}

impl Summary {
    /// The summary of the final state `st` of `sim`.
    pub fn of(sim: &Simulation, st: &State, facts: RunFacts) -> Self {
        let world = &sim.world;
        let sc = &sim.scene.scene;
        let cfg = world.resource::<SimConfig>();
        let nl = world.resource::<NeighborList>();
        let n = sim.particle_count();
        let damage_log = world.get_resource::<DamageLog>();
        let die = world.get_resource::<Die>();
        let names: Vec<String> = world
            .resource::<Bodies>()
            .0
            .iter()
            .map(|b| b.name.clone())
            .collect();
        let event = |e: &InvalidationEvent| EventSummary {
            body: names[e.body as usize].clone(),
            particle: e.particle,
            time: e.time,
            x: e.x.x,
            y: e.x.y,
            distance_to_inner_corner: die.map(|d| d.0.distance_to_inner_corner(e.x)),
            eta: e.eta,
            eps_p: e.eps_p,
            eps_f: e.eps_f,
            at_free_surface: e.at_free_surface,
        };
        // Cracks: the connected groups of invalid particles (src/cracks.rs).
        let cracks = damage_log.map(|l| {
            crate::cracks::find_cracks(
                &st.id,
                &st.body,
                &st.x,
                &st.valid,
                &l.events,
                &names,
                die.map(|d| &d.0),
                cfg.dx,
            )
        });
        let (probes, mean_probe_eq_strain) = match probe_report(sim, st) {
            Some((p, m)) => (Some(p), m),
            None => (None, None),
        };
        let w = facts.wall;
        Summary {
            scene: sc.name.clone(),
            status: facts.status,
            failure: facts.failure,
            particles: n,
            steps: sim.clock().step,
            final_time: sim.clock().t,
            wall_seconds: w,
            particle_steps_per_second: if w > 0.0 {
                (n as f64) * (facts.steps_done as f64) / w
            } else {
                0.0
            },
            threads: rayon::current_num_threads(),
            simd: cfg.simd,
            avx2: cfg.avx2,
            avx512: cfg.avx512,
            neighbor_rebuilds: nl.rebuilds,
            reorders: nl.reorders,
            frames: facts.frames,
            measured: facts.measured,
            bodies: body_summaries(sim, st),
            schedule: sim.plan.systems.iter().map(|s| s.name).collect(),
            first_invalid: damage_log.and_then(|l| l.first_invalid()).map(event),
            damage_coupling: sc.numerics.damage_coupling,
            first_critical: damage_log
                .and_then(|l| l.first_critical.as_ref())
                .map(event),
            isolated_invalid: damage_log.map(|l| l.isolated),
            cracks,
            time_scale: cfg.time_scale,
            max_ke_ie_ratio: facts.watch.max_ke_ie,
            peak_punch_force_n_per_m: facts.punch.then_some(facts.watch.peak_punch),
            wall_crossings: facts.watch.crossed.len(),
            wall_guard: world.get_resource::<WallGuard>().map(|g| WallGuardSummary {
                corrections: g.corrections,
                particles: g.particles.len(),
                max_depth_m: g.max_depth,
                first: g
                    .first
                    .map(|(step, time, particle, depth_m)| FirstCorrection {
                        step,
                        time,
                        particle,
                        depth_m,
                    }),
            }),
            probes,
            mean_probe_eq_strain,
            energy: facts.energy,
            system_seconds: world
                .get_resource::<crate::schedule::SystemTimes>()
                .map(|t| {
                    Named(
                        t.names
                            .iter()
                            .zip(&t.seconds)
                            .map(|(n, s)| (n.to_string(), *s))
                            .collect(),
                    )
                }),
        }
    }
}

/// Per body: counts, maxima and, where it has a damage law, how its plastic flow was loaded.
fn body_summaries(sim: &Simulation, st: &State) -> Named<BodySummary> {
    let world = &sim.world;
    let damage_log = world.get_resource::<DamageLog>();
    let plastic = damage_log.map_or(&[][..], |l| &l.plastic_by_body[..]);
    let hist = damage_log.map_or(&[][..], |l| &l.plastic_eta_hist_by_body[..]);
    // D_c of each material's damage law (None: no law).
    let critical: Vec<Option<f64>> = world
        .resource::<MaterialTable>()
        .entries
        .iter()
        .map(|(_, spec)| spec.damage.as_ref().map(|l| l.critical_damage))
        .collect();
    let mut out = Vec::new();
    for (bi, b) in world.resource::<Bodies>().0.iter().enumerate() {
        let idx: Vec<usize> = (0..st.id.len())
            .filter(|&i| st.body[i] as usize == bi)
            .collect();
        let mut entry = BodySummary {
            particles: idx.len(),
            invalid: idx.iter().filter(|&&i| !st.valid[i]).count(),
            max_damage: idx.iter().map(|&i| st.damage[i]).fold(0.0, f64::max),
            max_eq_strain: idx.iter().map(|&i| st.eps_p[i]).fold(0.0, f64::max),
            plastic_mean_triaxiality: None,
            plastic_tensile_fraction: None,
            plastic_sigma1_tensile_fraction: None,
            plastic_triaxiality_histogram: None,
            at_critical_damage: None,
        };
        // Where the body has a damage law: the triaxiality its plastic flow met, weighted by
        // the plastic increment, and the share of plastic strain taken in hydrostatic tension.
        if let Some(&[sum, eta_sum, tensile, sigma1_tensile]) = plastic.get(bi)
            && sum > 0.0
        {
            entry.plastic_mean_triaxiality = Some(eta_sum / sum);
            entry.plastic_tensile_fraction = Some(tensile / sum);
            entry.plastic_sigma1_tensile_fraction = Some(sigma1_tensile / sum);
        }
        if let Some(h) = hist.get(bi) {
            let total: f64 = h.iter().sum();
            if total > 0.0 {
                entry.plastic_triaxiality_histogram = Some(Histogram {
                    edges: TRIAXIALITY_BIN_EDGES,
                    fraction: h.iter().map(|x| x / total).collect(),
                });
            }
        }
        // Particles whose D reached their law's D_c: the invalid ones of a coupled run, the
        // would-be failures of an uncoupled one.
        if idx
            .iter()
            .any(|&i| critical[st.material[i] as usize].is_some())
        {
            entry.at_critical_damage = Some(
                idx.iter()
                    .filter(|&&i| {
                        critical[st.material[i] as usize].is_some_and(|dc| st.damage[i] >= dc)
                    })
                    .count(),
            );
        }
        out.push((b.name.clone(), entry));
    }
    Named(out)
}

/// The probes of the scene in the final state and the mean ε_p over the probes with
/// particles (`None` without probes or a die).
fn probe_report(sim: &Simulation, st: &State) -> Option<(Vec<Probe>, Option<f64>)> {
    let (Some(spec), Some(die)) = (&sim.scene.scene.probes, sim.world.get_resource::<Die>()) else {
        return None;
    };
    let g = &die.0;
    let body = sim
        .world
        .resource::<Bodies>()
        .0
        .iter()
        .position(|b| b.name == spec.body)
        .expect("probe body validated") as u16;
    // Across the exit channel, from its inner wall toward the outer wall.
    let across = DVec2::new(g.exit_dir.y, -g.exit_dir.x);
    let w = g.spec.channel_width;
    let mut list = Vec::new();
    let mut vals = Vec::new();
    for k in 0..spec.count {
        let f = if spec.count > 1 {
            k as f64 / (spec.count - 1) as f64
        } else {
            0.0
        };
        let s = spec.first + f * (spec.last - spec.first);
        let p = g.inner_corner + g.exit_dir * s + across * (spec.lateral * w);
        let (mut e, mut d, mut n) = (0.0, 0.0, 0usize);
        for i in 0..st.id.len() {
            if st.body[i] == body && st.valid[i] && (st.x[i] - p).length() <= spec.radius {
                e += st.eps_p[i];
                d += st.damage[i];
                n += 1;
            }
        }
        let (eq_strain, damage) = if n > 0 {
            vals.push(e / n as f64);
            (Some(e / n as f64), Some(d / n as f64))
        } else {
            (None, None)
        };
        list.push(Probe {
            name: format!("P{}", k + 1),
            x: p.x,
            y: p.y,
            eq_strain,
            damage,
            particles: n,
        });
    }
    let mean = (!vals.is_empty()).then(|| vals.iter().sum::<f64>() / vals.len() as f64);
    Some((list, mean))
}
