//! Restart files (`DIR/checkpoint.bin`): everything a run needs to continue bit for bit.
//!
//! A checkpoint holds every component of every particle in table-row order (the order the
//! pair passes sum in), every boundary particle, the clock, the boundaries' travel and force,
//! the neighbour lists with the positions they were built at (so the next rebuild comes at
//! the same step), the damage log and the wall guard's record, and the driver's own state:
//! the next sample and frame times, the frames written, the series rows, the measurements'
//! samples, the watched quantities and the energy audit. Whatever else the systems keep
//! between steps is derived from these (the boundary snapshot, the interface rows of a
//! bonded scene: rebuilt from the lists) or scratch rewritten every step.
//!
//! One piece of system state is not reachable from outside its system: the damage system
//! checks for isolated fragments after a list rebuild or a failure, and a continued run
//! checks once more in its first step. That check changes nothing when no valid particle
//! has fewer than [`MIN_SPH_NEIGHBOURS`] listed neighbours within the list radius, so a
//! checkpoint is written only in such a state ([`isolation_check_is_idle`]); otherwise the
//! next step tries again.
//!
//! The file is postcard (serde) with a header naming the format and its version, written
//! atomically: a temporary file, synced, renamed over the last checkpoint
//! (docs/checkpoints.md says why postcard).

use super::Cadence;
use super::Simulation;
use super::energy::EnergyAudit;
use super::watch::Watch;
use crate::components::*;
use crate::resources::{Boundaries, NeighborList, SimClock, SimConfig};
use crate::systems::damage::{
    DamageLog, InvalidationCause, InvalidationEvent, MIN_SPH_NEIGHBOURS, TRIAXIALITY_BINS,
};
use crate::systems::wall_guard::WallGuard;
use anyhow::Context as _;
use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The first bytes of a checkpoint file.
const MAGIC: &[u8; 12] = b"ecap-ecs-ckp";
/// The version of the layout below; a file of another version is refused.
pub const VERSION: u32 = 1;
/// The file name of the checkpoint in an output directory.
pub const FILE: &str = "checkpoint.bin";

/// The driver's state at a checkpoint.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct DriverState {
    /// Next sample and frame times.
    pub cadence: Cadence,
    /// Frames written.
    pub frames: usize,
    /// Steps taken since the run started.
    pub steps_done: u64,
    /// Wall-clock seconds of the stepping so far.
    pub wall: f64,
    /// Simulated seconds between checkpoints and the time of the next one.
    pub checkpoint_every: Option<f64>,
    /// Time of the next checkpoint, s.
    pub next_checkpoint: f64,
    /// The watched quantities.
    pub watch: Watch,
    /// The energy audit.
    pub audit: EnergyAudit,
    /// The measurements' samples.
    pub measure_samples: Vec<Vec<(f64, f64)>>,
    /// The series rows written so far.
    pub series_rows: Vec<Vec<f64>>,
}

/// The particle table, one vector per component, in row order.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct Particles {
    particle: Vec<Particle>,
    material: Vec<Material>,
    kinematics: Vec<Kinematics>,
    acceleration: Vec<Acceleration>,
    density: Vec<Density>,
    strain_rate: Vec<StrainRate>,
    stress: Vec<Stress>,
    damage: Vec<Damage>,
    energy: Vec<Energy>,
}

/// A boundary's state: velocity, displacement, force.
type BoundaryState = (DVec2, DVec2, DVec2);

/// [`InvalidationEvent`] as stored.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Event {
    particle: u32,
    body: u16,
    step: u64,
    time: f64,
    x: DVec2,
    eta: f64,
    eps_p: f64,
    eps_f: f64,
    isolated: bool,
    at_free_surface: bool,
}

impl From<&InvalidationEvent> for Event {
    fn from(e: &InvalidationEvent) -> Self {
        let InvalidationEvent {
            particle,
            body,
            step,
            time,
            x,
            eta,
            eps_p,
            eps_f,
            cause,
            at_free_surface,
        } = *e;
        Self {
            particle,
            body,
            step,
            time,
            x,
            eta,
            eps_p,
            eps_f,
            isolated: cause == InvalidationCause::Isolated,
            at_free_surface,
        }
    }
}

impl From<&Event> for InvalidationEvent {
    fn from(e: &Event) -> Self {
        Self {
            particle: e.particle,
            body: e.body,
            step: e.step,
            time: e.time,
            x: e.x,
            eta: e.eta,
            eps_p: e.eps_p,
            eps_f: e.eps_f,
            cause: if e.isolated {
                InvalidationCause::Isolated
            } else {
                InvalidationCause::Damage
            },
            at_free_surface: e.at_free_surface,
        }
    }
}

/// [`DamageLog`] as stored.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Log {
    events: Vec<Event>,
    outside_range: u64,
    eta_seen: Option<(f64, f64)>,
    plastic_by_body: Vec<[f64; 4]>,
    plastic_eta_hist_by_body: Vec<[f64; TRIAXIALITY_BINS]>,
    isolated: u64,
    first_critical: Option<Event>,
}

impl From<&DamageLog> for Log {
    fn from(l: &DamageLog) -> Self {
        let DamageLog {
            events,
            outside_range,
            eta_seen,
            plastic_by_body,
            plastic_eta_hist_by_body,
            isolated,
            first_critical,
        } = l;
        Self {
            events: events.iter().map(Event::from).collect(),
            outside_range: *outside_range,
            eta_seen: *eta_seen,
            plastic_by_body: plastic_by_body.clone(),
            plastic_eta_hist_by_body: plastic_eta_hist_by_body.clone(),
            isolated: *isolated,
            first_critical: first_critical.as_ref().map(Event::from),
        }
    }
}

impl From<&Log> for DamageLog {
    fn from(l: &Log) -> Self {
        Self {
            events: l.events.iter().map(InvalidationEvent::from).collect(),
            outside_range: l.outside_range,
            eta_seen: l.eta_seen,
            plastic_by_body: l.plastic_by_body.clone(),
            plastic_eta_hist_by_body: l.plastic_eta_hist_by_body.clone(),
            isolated: l.isolated,
            first_critical: l.first_critical.as_ref().map(InvalidationEvent::from),
        }
    }
}

/// [`WallGuard`] as stored.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Guard {
    corrections: u64,
    particles: BTreeSet<u32>,
    max_depth: f64,
    first: Option<(u64, f64, u32, f64)>,
}

/// A checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The scene as run (JSON), to check that a continued run is the same one.
    scene: String,
    clock: SimClock,
    particles: Particles,
    boundary_particles: Vec<BoundaryParticle>,
    boundaries: Vec<BoundaryState>,
    neighbors: NeighborList,
    damage_log: Option<Log>,
    wall_guard: Option<Guard>,
    /// The driver's state.
    pub driver: DriverState,
}

/// The scene of `sim` as compared between a checkpoint and a continued run.
fn scene_text(sim: &Simulation) -> anyhow::Result<String> {
    Ok(serde_json::to_string(&sim.scene.scene)?)
}

impl Checkpoint {
    /// The checkpoint of `sim` with the driver's state `driver`.
    pub fn of(sim: &mut Simulation, driver: DriverState) -> anyhow::Result<Self> {
        let world = &mut sim.world;
        let cols = world
            .get_resource::<crate::systems::reorder::ParticleColumns>()
            .map_or(0, |c| c.columns.len());
        anyhow::ensure!(
            cols <= 9,
            "cannot checkpoint: the particles carry {cols} registered components, a \
             checkpoint holds the 9 of the engine"
        );
        let mut p = Particles::default();
        let mut q = world.query::<(
            &Particle,
            &Material,
            &Kinematics,
            &Acceleration,
            &Density,
            &StrainRate,
            &Stress,
            &Damage,
            &Energy,
        )>();
        for (a, b, c, d, e, f, g, h, i) in q.iter(world) {
            p.particle.push(*a);
            p.material.push(*b);
            p.kinematics.push(*c);
            p.acceleration.push(*d);
            p.density.push(*e);
            p.strain_rate.push(*f);
            p.stress.push(*g);
            p.damage.push(*h);
            p.energy.push(*i);
        }
        let mut bq = world.query::<&BoundaryParticle>();
        let boundary_particles = bq.iter(world).copied().collect();
        let scene = scene_text(sim)?;
        let g = sim.world.get_resource::<WallGuard>();
        Ok(Self {
            scene,
            clock: sim.world.resource::<SimClock>().clone(),
            particles: p,
            boundary_particles,
            boundaries: sim
                .world
                .resource::<Boundaries>()
                .0
                .iter()
                .map(|b| (b.velocity, b.displacement, b.force))
                .collect(),
            neighbors: sim.world.resource::<NeighborList>().clone(),
            damage_log: sim.world.get_resource::<DamageLog>().map(Log::from),
            wall_guard: g.map(|g| Guard {
                corrections: g.corrections,
                particles: g.particles.clone(),
                max_depth: g.max_depth,
                first: g.first,
            }),
            driver,
        })
    }

    /// Writes the checkpoint to `dir/checkpoint.bin` atomically (temporary file, fsync,
    /// rename, directory sync).
    pub fn write(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        let path = dir.join(FILE);
        let tmp = dir.join(format!("{FILE}.tmp"));
        let body = postcard::to_stdvec(self).context("encoding the checkpoint")?;
        let write = || -> std::io::Result<()> {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(MAGIC)?;
            f.write_all(&VERSION.to_le_bytes())?;
            f.write_all(&body)?;
            f.sync_all()?;
            std::fs::rename(&tmp, &path)?;
            std::fs::File::open(dir)?.sync_all()
        };
        write().with_context(|| format!("cannot write {}", path.display()))?;
        Ok(path)
    }

    /// Reads `dir/checkpoint.bin`.
    pub fn read(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join(FILE);
        let bytes = std::fs::read(&path).with_context(|| {
            format!(
                "cannot read {} (a run writes it with --checkpoint-every T)",
                path.display()
            )
        })?;
        let head = MAGIC.len() + 4;
        anyhow::ensure!(
            bytes.len() >= head && &bytes[..MAGIC.len()] == MAGIC,
            "{}: not an ecap-ecs checkpoint",
            path.display()
        );
        let version = u32::from_le_bytes(bytes[MAGIC.len()..head].try_into()?);
        anyhow::ensure!(
            version == VERSION,
            "{}: checkpoint format {version}, this ecap-ecs reads format {VERSION}",
            path.display()
        );
        postcard::from_bytes(&bytes[head..])
            .with_context(|| format!("{}: damaged checkpoint", path.display()))
    }

    /// Puts the checkpoint's state into `sim`, a simulation freshly built from the same scene.
    pub fn restore(&self, sim: &mut Simulation, origin: &Path) -> anyhow::Result<()> {
        anyhow::ensure!(
            scene_text(sim)? == self.scene,
            "{}: the checkpoint is of another scene (or other --set values) than {}; \
             resume with the scene file and --set values of the run that wrote it",
            origin.display(),
            sim.scene.scene.name
        );
        let world = &mut sim.world;
        let p = &self.particles;
        let mut q = world.query::<(
            &mut Particle,
            &mut Material,
            &mut Kinematics,
            &mut Acceleration,
            &mut Density,
            &mut StrainRate,
            &mut Stress,
            &mut Damage,
            &mut Energy,
        )>();
        let n = q.iter(world).len();
        anyhow::ensure!(
            n == p.particle.len(),
            "{}: the checkpoint has {} particles, the scene {n}",
            origin.display(),
            p.particle.len()
        );
        for (k, (mut a, mut b, mut c, mut d, mut e, mut f, mut g, mut h, mut i)) in
            q.iter_mut(world).enumerate()
        {
            *a = p.particle[k];
            *b = p.material[k];
            *c = p.kinematics[k];
            *d = p.acceleration[k];
            *e = p.density[k];
            *f = p.strain_rate[k];
            *g = p.stress[k];
            *h = p.damage[k];
            *i = p.energy[k];
        }
        let mut bq = world.query::<&mut BoundaryParticle>();
        anyhow::ensure!(
            bq.iter(world).len() == self.boundary_particles.len(),
            "{}: the checkpoint has {} boundary particles, the scene {}",
            origin.display(),
            self.boundary_particles.len(),
            bq.iter(world).len()
        );
        for (mut b, s) in bq.iter_mut(world).zip(&self.boundary_particles) {
            *b = *s;
        }
        *world.resource_mut::<SimClock>() = self.clock.clone();
        for (b, &(v, d, f)) in world
            .resource_mut::<Boundaries>()
            .0
            .iter_mut()
            .zip(&self.boundaries)
        {
            b.velocity = v;
            b.displacement = d;
            b.force = f;
        }
        *world.resource_mut::<NeighborList>() = self.neighbors.clone();
        if let Some(l) = &self.damage_log {
            world.insert_resource(DamageLog::from(l));
        }
        if let (Some(g), Some(mut w)) = (&self.wall_guard, world.get_resource_mut::<WallGuard>()) {
            *w = WallGuard {
                corrections: g.corrections,
                particles: g.particles.clone(),
                max_depth: g.max_depth,
                first: g.first,
            };
        }
        Ok(())
    }
}

/// Whether the damage system's isolated-fragment check, run once more by a continued run in
/// its first step, would find nothing: no valid, free particle has fewer than
/// [`MIN_SPH_NEIGHBOURS`] valid listed same-body neighbours within the list radius. Always
/// true where particles cannot fail (no coupled damage).
pub fn isolation_check_is_idle(sim: &mut Simulation) -> bool {
    let world = &mut sim.world;
    let cfg = world.resource::<SimConfig>().clone();
    if !cfg.damage_coupled || world.get_resource::<DamageLog>().is_none() {
        return true;
    }
    let mut q = world.query::<(&Particle, &Kinematics, &Damage)>();
    let rows: Vec<(bool, DVec2, bool)> = q
        .iter(world)
        .map(|(p, k, d)| (p.fixed, k.x, d.valid))
        .collect();
    let nl = world.resource::<NeighborList>();
    if nl.start.len() != rows.len() + 1 {
        return true;
    }
    let r2 = cfg.list_radius() * cfg.list_radius();
    let mut counts = vec![0u32; rows.len()];
    for i in 0..rows.len() {
        if !rows[i].2 {
            continue;
        }
        for &j in &nl.pairs[nl.start[i] as usize..nl.start[i + 1] as usize] {
            let j = j as usize;
            if rows[j].2 && (rows[i].1 - rows[j].1).length_squared() < r2 {
                counts[i] += 1;
                counts[j] += 1;
            }
        }
    }
    !(0..rows.len()).any(|i| rows[i].2 && !rows[i].0 && counts[i] < MIN_SPH_NEIGHBOURS)
}
