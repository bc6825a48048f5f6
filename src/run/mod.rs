//! The simulation driver: builds world and schedule from a scene, steps it, samples the time
//! series, writes frames and the summary, and stops cleanly on a blow-up.
//!
//! Its rooms: [`outputs`] (the files, opened and written), [`series`] (a series row as named
//! fields), [`watch`] (the quasi-static check, the punch force and the wall-crossing scan at
//! every sample), [`energy`] (the energy audit), [`summary`] (the typed `summary.json`),
//! [`checkpoint`] (restart files); [`run`] is the loop that steps and decides when to
//! sample, write a frame and write a checkpoint ([`Cadence`]).

pub mod checkpoint;
pub mod energy;
pub mod outputs;
pub mod series;
pub mod summary;
pub mod watch;

use crate::components::*;
use crate::measure;
use crate::resources::*;
use crate::scene::{LoadedScene, Scene};
use crate::schedule::{self, SchedulePlan};
use crate::setup;
pub use crate::state::State;

use bevy_ecs::prelude::*;
use bevy_ecs::schedule::ScheduleConfigs;
use bevy_ecs::system::ScheduleSystem;
use serde_json::Value;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// A running simulation.
pub struct Simulation {
    /// The ECS world (particles, boundaries, resources).
    pub world: World,
    /// The step schedule.
    pub schedule: Schedule,
    /// The scene.
    pub scene: LoadedScene,
    /// What the schedule runs.
    pub plan: SchedulePlan,
}

/// A deferred change to the schedule and world, applied by [`SimulationBuilder::build`].
type Extension = Box<dyn FnOnce(&mut Schedule, &mut World)>;

/// Builds a [`Simulation`], optionally with extra systems from outside the crate.
pub struct SimulationBuilder {
    scene: LoadedScene,
    extensions: Vec<Extension>,
    with_defaults: bool,
    profile: bool,
}

impl SimulationBuilder {
    /// Times every planned system (see [`schedule::SystemTimes`]).
    pub fn profile(mut self, on: bool) -> Self {
        self.profile = on;
        self
    }

    /// Adds systems to the step schedule; put them `.in_set(SphSet::X)`.
    pub fn add_systems<M>(
        mut self,
        systems: impl bevy_ecs::schedule::IntoScheduleConfigs<ScheduleSystem, M> + 'static,
    ) -> Self {
        let cfg: ScheduleConfigs<ScheduleSystem> = systems.into_configs();
        self.extensions.push(Box::new(move |s, _| {
            s.add_systems(cfg);
        }));
        self
    }

    /// Runs a closure on the world and schedule after set-up (insert resources, add
    /// components to every particle, …).
    pub fn configure(mut self, f: impl FnOnce(&mut Schedule, &mut World) + 'static) -> Self {
        self.extensions.push(Box::new(f));
        self
    }

    /// Registers a component that the added systems put on every particle, so that
    /// [`crate::systems::reorder`] moves it with the particle's other components (a scene with
    /// `numerics.reorder_every` > 0 and an unregistered particle component stops at its
    /// first reorder, naming the component).
    pub fn particle_component<T: Component<Mutability = bevy_ecs::component::Mutable> + Clone>(
        mut self,
    ) -> Self {
        self.extensions.push(Box::new(|_, world| {
            let mut cols = world
                .remove_resource::<crate::systems::reorder::ParticleColumns>()
                .unwrap_or_default();
            cols.register::<T>(world);
            world.insert_resource(cols);
        }));
        self
    }

    /// Leaves out the planned systems (benches assemble schedules by hand).
    pub fn without_default_systems(mut self) -> Self {
        self.with_defaults = false;
        self
    }

    /// Builds world and schedule.
    pub fn build(self) -> Simulation {
        let plan = schedule::plan(&self.scene);
        let time_scale = self
            .scene
            .scene
            .punch
            .as_ref()
            .map_or(1.0, |p| p.time_scale());
        let mut world = setup::build_world(&self.scene, time_scale);
        let mut sched = schedule::empty_schedule();
        if self.with_defaults {
            schedule::add_planned(&mut sched, &plan, &mut world, self.profile);
        }
        for ext in self.extensions {
            ext(&mut sched, &mut world);
        }
        Simulation {
            world,
            schedule: sched,
            scene: self.scene,
            plan,
        }
    }
}

impl Simulation {
    /// A builder for a loaded scene.
    pub fn builder(scene: LoadedScene) -> SimulationBuilder {
        SimulationBuilder {
            scene,
            extensions: Vec::new(),
            with_defaults: true,
            profile: false,
        }
    }

    /// A simulation with the planned systems.
    pub fn new(scene: LoadedScene) -> Self {
        Self::builder(scene).build()
    }

    /// Runs one step; returns the blow-up that stopped it, if any.
    pub fn step(&mut self) -> Result<(), BlowUp> {
        self.schedule.run(&mut self.world);
        match &self.world.resource::<SimError>().0 {
            Some(e) => Err(e.clone()),
            None => Ok(()),
        }
    }

    /// The clock.
    pub fn clock(&self) -> &SimClock {
        self.world.resource::<SimClock>()
    }

    /// Number of deformable particles.
    pub fn particle_count(&self) -> usize {
        self.world
            .resource::<Bodies>()
            .0
            .iter()
            .map(|b| b.particles)
            .sum()
    }

    /// Reads the particle state, in the order of the particles' ids (the table's rows may be
    /// in another order, see [`crate::systems::reorder`]).
    pub fn state(&mut self) -> State {
        let s = self.state_in_table_order();
        if s.id.is_sorted() {
            return s;
        }
        // Ids are the spawn order, so usually a permutation of 0..n: its inverse is the order
        // (the sort's, in one pass); any other set of ids is sorted.
        let n = s.id.len();
        let mut order = vec![usize::MAX; n];
        let permutation =
            s.id.iter()
                .enumerate()
                .all(|(k, &id)| match order.get_mut(id as usize) {
                    Some(o) if *o == usize::MAX => {
                        *o = k;
                        true
                    }
                    _ => false,
                });
        if !permutation {
            order = (0..n).collect();
            order.sort_unstable_by_key(|&k| s.id[k]);
        }
        fn pick<T: Clone>(v: &[T], order: &[usize]) -> Vec<T> {
            order.iter().map(|&k| v[k].clone()).collect()
        }
        State {
            id: pick(&s.id, &order),
            body: pick(&s.body, &order),
            material: pick(&s.material, &order),
            x: pick(&s.x, &order),
            v: pick(&s.v, &order),
            rho: pick(&s.rho, &order),
            p: pick(&s.p, &order),
            tau: pick(&s.tau, &order),
            seq: pick(&s.seq, &order),
            eps_p: pick(&s.eps_p, &order),
            damage: pick(&s.damage, &order),
            valid: pick(&s.valid, &order),
            debris_r0: pick(&s.debris_r0, &order),
            mass: pick(&s.mass, &order),
            e: pick(&s.e, &order),
        }
    }

    /// Reads the particle state in table-row order.
    pub fn state_in_table_order(&mut self) -> State {
        let mut s = State::default();
        let mut q = self.world.query::<(
            &Particle,
            &Material,
            &Kinematics,
            &Density,
            &Stress,
            &Damage,
            &Energy,
        )>();
        for (pa, ma, k, d, st, dm, en) in q.iter(&self.world) {
            s.id.push(pa.id);
            s.body.push(pa.body);
            s.material.push(ma.id);
            s.x.push(k.x);
            s.v.push(k.v);
            s.rho.push(d.rho);
            s.p.push(d.p);
            s.tau.push(st.tau);
            s.seq.push(st.seq);
            s.eps_p.push(st.eps_p);
            s.damage.push(dm.d);
            s.valid.push(dm.valid);
            s.debris_r0.push(dm.debris_r0);
            s.mass.push(pa.mass);
            s.e.push(en.e);
        }
        s
    }
}

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Output directory (`None`: write nothing).
    pub out: Option<PathBuf>,
    /// Stop after this many steps.
    pub steps: Option<u64>,
    /// Stop at this simulated time (s) instead of the scene's end time.
    pub until: Option<f64>,
    /// Show a progress bar.
    pub progress: bool,
    /// Set from outside (e.g. a Ctrl-C / SIGTERM handler) to stop the run cleanly after the
    /// current step: the last frame, the series and the summary are written as usual, with
    /// status `interrupted`.
    pub interrupt: Option<std::sync::Arc<AtomicBool>>,
    /// Write a checkpoint ([`checkpoint`]) into `out` every this many simulated seconds.
    pub checkpoint_every: Option<f64>,
    /// Continue the run in `out` from its checkpoint: the simulation must be freshly built
    /// from the scene that run was started with.
    pub resume: bool,
}

/// The outcome of a run.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// The summary written to `summary.json`.
    pub summary: Value,
    /// Blow-up that stopped the run, if any.
    pub failure: Option<BlowUp>,
}

/// Runs a simulation to its end (or a limit), writing outputs under `opts.out`.
pub fn run(sim: &mut Simulation, opts: &RunOptions) -> anyhow::Result<RunReport> {
    on_awake_pool(|| run_on_pool(sim, opts))
}

/// Runs `f` on a worker of the current rayon pool while the pool's other workers stay awake.
///
/// **Decision (speed)**: a step runs about twenty short parallel loops (50–300 µs each at
/// 8,000 particles). Started from outside the pool, each loop injects a job and wakes a pool
/// thread (a futex wake and a context switch; see `docs/decisions/0010-steps-on-an-awake-pool.md`);
/// between loops, idle workers fall asleep after a few dozen yields and the next loop waits
/// for the wake-up. So `f` runs on a worker, and every other worker runs a job that polls the pool
/// for work ([`rayon::yield_now`]) until `f` returns, yielding the core to the OS between polls.
/// It does not change what is computed: the pair passes are cut into the same blocks on any
/// number of threads.
pub fn on_awake_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let done = AtomicBool::new(false);
    rayon::scope(|s| {
        let main = rayon::current_thread_index();
        for _ in 1..rayon::current_num_threads() {
            let done = &done;
            s.spawn(move |_| {
                // A poller that lands on `f`'s own thread would block it: leave at once.
                if rayon::current_thread_index() == main {
                    return;
                }
                let mut idle = 0u32;
                while !done.load(Ordering::Acquire) {
                    match rayon::yield_now() {
                        Some(rayon::Yield::Executed) => idle = 0,
                        _ => {
                            idle += 1;
                            if idle.is_multiple_of(64) {
                                std::thread::yield_now();
                            } else {
                                std::hint::spin_loop();
                            }
                        }
                    }
                }
            });
        }
        let r = f();
        done.store(true, Ordering::Release);
        r
    })
}

/// When the loop samples the series and writes a frame.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Cadence {
    /// Time of the next series sample, s.
    pub next_sample: f64,
    /// Time of the next frame, s.
    pub next_frame: f64,
}

impl Cadence {
    /// Moves the next sample past `t` (`interval` `None`: every step).
    fn sampled(&mut self, t: f64, interval: Option<f64>) {
        match interval {
            Some(iv) => {
                while self.next_sample <= t {
                    self.next_sample += iv;
                }
            }
            None => self.next_sample = t,
        }
    }

    /// Moves the next frame past `t`.
    fn framed(&mut self, t: f64, interval: Option<f64>) {
        if let Some(iv) = interval {
            while self.next_frame <= t {
                self.next_frame += iv;
            }
        }
    }
}

/// Where the run ends: `(end time, end of the punch's stroke)`, s.
fn end_times(sc: &Scene, opts: &RunOptions) -> (f64, f64) {
    let stroke_end = sc.punch.as_ref().map_or(f64::INFINITY, |p| p.stroke_time());
    (
        opts.until.unwrap_or(sc.run.end_time).min(stroke_end),
        stroke_end,
    )
}

fn run_on_pool(sim: &mut Simulation, opts: &RunOptions) -> anyhow::Result<RunReport> {
    let sc = sim.scene.scene.clone();
    let (end, stroke_end) = end_times(&sc, opts);
    let punch_idx = sim
        .world
        .resource::<Boundaries>()
        .0
        .iter()
        .position(|b| b.name == "punch");
    let max_steps = opts.steps.or(sc.run.max_steps).unwrap_or(u64::MAX);
    if let Some(every) = opts.checkpoint_every {
        anyhow::ensure!(
            every.is_finite() && every > 0.0,
            "--checkpoint-every {every}: the interval must be a positive number of simulated seconds"
        );
    }
    // A new run's driver state, or the one of the checkpoint it continues.
    let (mut d, continued) = match (&opts.out, opts.resume) {
        (Some(o), true) => {
            let ck = checkpoint::Checkpoint::read(o)?;
            ck.restore(sim, &o.join(checkpoint::FILE))?;
            (ck.driver, true)
        }
        (None, true) => anyhow::bail!("resuming a run needs its output directory"),
        _ => (
            checkpoint::DriverState {
                watch: watch::Watch::new(sc.punch.as_ref().map_or(0.0, |p| p.ramp_time), punch_idx),
                audit: energy::EnergyAudit::new(&sim.world),
                next_checkpoint: opts.checkpoint_every.unwrap_or(0.0),
                ..Default::default()
            },
            false,
        ),
    };
    if opts.checkpoint_every.is_some() {
        d.checkpoint_every = opts.checkpoint_every;
    }
    let cols = series::columns(&sim.world);
    let rows = std::mem::take(&mut d.series_rows);
    let mut out = outputs::Outputs::open(
        sim,
        opts.out.as_deref(),
        &cols,
        continued.then_some(&rows[..]),
    )?;
    drop(rows);
    out.frames = d.frames;
    let mut sampler = measure::Sampler::new(&sc, &cols);
    sampler.set_samples(std::mem::take(&mut d.measure_samples));
    // The punch's whole stroke, when the run goes that far (else the bar shows the time).
    let stroke_total = sc
        .punch
        .as_ref()
        .filter(|p| end >= p.stroke_time() * (1.0 - 1e-9))
        .map(|p| p.stroke);
    let mut progress = crate::progress::Progress::new(opts.progress, end, stroke_total);
    let start = Instant::now();
    let wall_before = d.wall;
    let mut failure = None;
    let interrupted = || {
        opts.interrupt
            .as_ref()
            .is_some_and(|f| f.load(Ordering::Relaxed))
    };

    loop {
        let t = sim.clock().t;
        let finished = t >= end * (1.0 - 1e-12)
            || d.steps_done >= max_steps
            || failure.is_some()
            || interrupted();
        let want_sample = t >= d.cadence.next_sample || finished;
        let want_frame = out.writes_frames()
            && (finished
                || sc
                    .output
                    .frame_interval
                    .is_some_and(|_| t >= d.cadence.next_frame)
                || out.frames == 0);
        if want_sample || want_frame {
            let st = sim.state();
            let mut stop = None;
            if want_sample {
                let sample = series::Sample::of(&sim.world, &st);
                let row = sample.row();
                d.watch.observe(&sim.world, &st, &sample);
                if !finished {
                    stop = d.watch.above_quasi_static(
                        &sample,
                        sc.run.max_ke_ie_ratio,
                        sim.world.resource::<Bodies>(),
                    );
                }
                d.audit.sample(&sample);
                if !finished && stop.is_none() {
                    let ramp = sc.punch.as_ref().map_or(0.0, |p| p.ramp_time);
                    stop = d.audit.created_beyond(
                        &sample,
                        sc.run.max_energy_created,
                        ramp,
                        sim.world.resource::<Bodies>(),
                    );
                }
                sampler.sample(&row, &st);
                out.push_sample(sim, &st, &row, start.elapsed().as_secs_f64())?;
                d.cadence.sampled(t, sc.output.series_interval);
            }
            // A quasi-static stop ends the run here, with this state as its last frame.
            if want_frame || (stop.is_some() && out.writes_frames()) {
                out.write_frame(sim, &st)?;
                d.cadence.framed(t, sc.output.frame_interval);
            }
            if stop.is_some() {
                failure = stop;
                break;
            }
        }
        if finished {
            break;
        }
        if let (Some(every), Some(dir)) = (d.checkpoint_every, &opts.out)
            && t >= d.next_checkpoint
            && checkpoint::isolation_check_is_idle(sim)
        {
            while d.next_checkpoint <= t {
                d.next_checkpoint += every;
            }
            d.frames = out.frames;
            d.wall = wall_before + start.elapsed().as_secs_f64();
            let mut state = d.clone();
            state.measure_samples = sampler.samples().to_vec();
            state.series_rows = out.series_rows();
            checkpoint::Checkpoint::of(sim, state)?.write(dir)?;
        }
        if let Err(e) = sim.step() {
            failure = Some(e);
        }
        d.audit.after_step(&sim.world);
        d.steps_done += 1;
        if d.steps_done.is_multiple_of(64) {
            let c = sim.clock();
            let stroke = punch_idx.map(|k| {
                sim.world.resource::<Boundaries>().0[k]
                    .displacement
                    .length()
            });
            progress.update(&crate::progress::Status {
                step: c.step,
                t: c.t,
                dt: c.dt,
                stroke,
                ke_ie: d.watch.ke_ie,
            });
        }
    }
    progress.finish();
    let wall = wall_before + start.elapsed().as_secs_f64();
    let frames = out.frames;
    out.finish()?;

    let st = sim.state();
    let status = if failure.is_some() {
        summary::Status::Failed
    } else if interrupted() {
        summary::Status::Interrupted
    } else if sim.clock().t >= sc.run.end_time.min(stroke_end) * (1.0 - 1e-12) {
        summary::Status::Completed
    } else {
        summary::Status::Stopped
    };
    let names = sim.world.resource::<Boundaries>().names();
    let body_names: Vec<String> = sc.bodies.iter().map(|b| b.name.clone()).collect();
    let facts = summary::RunFacts {
        status,
        failure: failure.clone(),
        wall,
        steps_done: d.steps_done,
        frames,
        measured: sampler.finish(
            sim.world
                .get_resource::<crate::setup::Die>()
                .map(|d| (&st, &body_names[..], &d.0)),
        ),
        energy: d.audit.report(&names),
        watch: d.watch,
        punch: punch_idx.is_some(),
    };
    let summary = serde_json::to_value(summary::Summary::of(sim, &st, facts))?;
    if let Some(o) = &opts.out {
        write_atomically(
            &o.join("summary.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        // Maps, animations, curves and ParaView files from the written files, after the
        // stepping; a failure to draw does not fail the run.
        if let Err(e) = crate::render::after_run(o, &sc.output, opts.progress) {
            eprintln!("warning: rendering the outputs of {}: {e:#}", o.display());
        }
    }
    Ok(RunReport { summary, failure })
}

/// Writes `text` to `path` through a temporary file renamed over it, so a reader (or a run
/// killed meanwhile) sees the old file or the new one, never part of one.
fn write_atomically(path: &std::path::Path, text: String) -> anyhow::Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}
