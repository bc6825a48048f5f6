//! The simulation driver: builds world and schedule from a scene, steps it, samples the time
//! series, writes frames and the summary, and stops cleanly on a blow-up.

use crate::components::*;
use crate::export::{ColumnData, SeriesWriter, Table, write_table};
use crate::measure;
use crate::resources::*;
use crate::scene::{LoadedScene, Quantity};
use crate::schedule::{self, SchedulePlan};
use crate::setup::{self, Tracked};

use bevy_ecs::prelude::*;
use bevy_ecs::schedule::ScheduleConfigs;
use bevy_ecs::system::ScheduleSystem;
use glam::DVec2;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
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

/// Per-particle state read back from the world (in id order from [`Simulation::state`]).
#[derive(Clone, Debug, Default)]
pub struct State {
    /// Particle id.
    pub id: Vec<u32>,
    /// Body index.
    pub body: Vec<u16>,
    /// Material index.
    pub material: Vec<u16>,
    /// Position.
    pub x: Vec<DVec2>,
    /// Velocity.
    pub v: Vec<DVec2>,
    /// Density.
    pub rho: Vec<f64>,
    /// Pressure.
    pub p: Vec<f64>,
    /// Deviatoric stress.
    pub tau: Vec<[f64; 4]>,
    /// von Mises stress.
    pub seq: Vec<f64>,
    /// Equivalent plastic strain.
    pub eps_p: Vec<f64>,
    /// Damage.
    pub damage: Vec<f64>,
    /// Validity.
    pub valid: Vec<bool>,
    /// Debris contact distance r₀ (0 while valid; [`crate::components::Damage::debris_r0`]).
    pub debris_r0: Vec<f64>,
    /// Mass.
    pub mass: Vec<f64>,
    /// Specific internal energy.
    pub e: Vec<f64>,
}

impl State {
    /// Value of a quantity for particle `i`.
    pub fn get(&self, q: Quantity, i: usize) -> f64 {
        match q {
            Quantity::X => self.x[i].x,
            Quantity::Y => self.x[i].y,
            Quantity::Vx => self.v[i].x,
            Quantity::Vy => self.v[i].y,
            Quantity::Sxx => -self.p[i] + self.tau[i][0],
            Quantity::Syy => -self.p[i] + self.tau[i][1],
            Quantity::Sxy => self.tau[i][3],
            Quantity::Pressure => self.p[i],
            Quantity::Seq => self.seq[i],
            Quantity::EqStrain => self.eps_p[i],
            Quantity::Damage => self.damage[i],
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
    pub interrupt: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

/// The outcome of a run.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// The summary written to `summary.json`.
    pub summary: Value,
    /// Blow-up that stopped the run, if any.
    pub failure: Option<BlowUp>,
}

fn frame_table(st: &State, sim: &Simulation, t: f64, step: u64) -> Table {
    let bodies = sim.world.resource::<Bodies>();
    let mats = sim.world.resource::<MaterialTable>();
    let mut tb = Table::new();
    let f = |v: &dyn Fn(usize) -> f64| ColumnData::F64((0..st.id.len()).map(v).collect());
    tb.push("id", "1", ColumnData::U32(st.id.clone()));
    tb.push(
        "body",
        "1",
        ColumnData::Str(
            st.body
                .iter()
                .map(|b| bodies.0[*b as usize].name.clone())
                .collect(),
        ),
    );
    tb.push(
        "material",
        "1",
        ColumnData::Str(
            st.material
                .iter()
                .map(|m| mats.entries[*m as usize].0.clone())
                .collect(),
        ),
    );
    tb.push("x", "m", f(&|i| st.x[i].x));
    tb.push("y", "m", f(&|i| st.x[i].y));
    tb.push("vx", "m/s", f(&|i| st.v[i].x));
    tb.push("vy", "m/s", f(&|i| st.v[i].y));
    tb.push("rho", "kg/m^3", f(&|i| st.rho[i]));
    tb.push("pressure", "Pa", f(&|i| st.p[i]));
    tb.push("sxx", "Pa", f(&|i| -st.p[i] + st.tau[i][0]));
    tb.push("syy", "Pa", f(&|i| -st.p[i] + st.tau[i][1]));
    tb.push("szz", "Pa", f(&|i| -st.p[i] + st.tau[i][2]));
    tb.push("sxy", "Pa", f(&|i| st.tau[i][3]));
    tb.push("tau_xx", "Pa", f(&|i| st.tau[i][0]));
    tb.push("tau_yy", "Pa", f(&|i| st.tau[i][1]));
    tb.push("tau_zz", "Pa", f(&|i| st.tau[i][2]));
    tb.push("tau_xy", "Pa", f(&|i| st.tau[i][3]));
    tb.push("seq", "Pa", f(&|i| st.seq[i]));
    tb.push("eq_strain", "1", f(&|i| st.eps_p[i]));
    tb.push("damage", "1", f(&|i| st.damage[i]));
    tb.push("energy", "J/kg", f(&|i| st.e[i]));
    tb.push("valid", "1", ColumnData::Bool(st.valid.clone()));
    tb.push("debris_r0", "m", f(&|i| st.debris_r0[i]));
    tb.metadata = vec![
        ("scene".into(), sim.scene.scene.name.clone()),
        ("time_s".into(), format!("{t:e}")),
        ("step".into(), step.to_string()),
    ];
    tb
}

/// Column names and units of the time series.
fn series_columns(sim: &Simulation) -> Vec<(String, String)> {
    let mut c: Vec<(String, String)> = vec![
        ("time".into(), "s".into()),
        ("step".into(), "1".into()),
        ("dt".into(), "s".into()),
        ("kinetic_energy".into(), "J/m".into()),
        ("internal_energy".into(), "J/m".into()),
        ("elastic_energy".into(), "J/m".into()),
    ];
    for b in &sim.world.resource::<Bodies>().0 {
        c.push((format!("{}_kinetic_energy", b.name), "J/m".into()));
        c.push((format!("{}_internal_energy", b.name), "J/m".into()));
        c.push((format!("{}_elastic_energy", b.name), "J/m".into()));
        c.push((format!("{}_max_eq_strain", b.name), "1".into()));
        c.push((format!("{}_invalid", b.name), "1".into()));
    }
    for b in &sim.world.resource::<Boundaries>().0 {
        c.push((format!("{}_fx", b.name), "N/m".into()));
        c.push((format!("{}_fy", b.name), "N/m".into()));
        c.push((format!("{}_displacement", b.name), "m".into()));
    }
    for (name, _) in &sim.world.resource::<Tracked>().0 {
        for (s, u) in [
            ("x", "m"),
            ("y", "m"),
            ("vx", "m/s"),
            ("vy", "m/s"),
            ("sxx", "Pa"),
            ("syy", "Pa"),
            ("eq_strain", "1"),
        ] {
            c.push((format!("{name}_{s}"), u.into()));
        }
    }
    c
}

fn series_row(sim: &Simulation, st: &State) -> Vec<f64> {
    let clock = sim.world.resource::<SimClock>();
    let bodies = &sim.world.resource::<Bodies>().0;
    let nb = bodies.len();
    let mut ke = vec![0.0; nb];
    let mut ie = vec![0.0; nb];
    let mut el = vec![0.0; nb];
    let mut mx = vec![0.0f64; nb];
    let mut inv = vec![0.0; nb];
    // 1/(4G) and 1/(2K) per material, for the stored elastic energy.
    let moduli: Vec<(f64, f64)> = sim
        .world
        .resource::<MaterialTable>()
        .entries
        .iter()
        .map(|(_, m)| (0.25 / m.shear_modulus(), 0.5 / m.bulk_modulus()))
        .collect();
    for i in 0..st.id.len() {
        let b = st.body[i] as usize;
        ke[b] += 0.5 * st.mass[i] * st.v[i].length_squared();
        ie[b] += st.mass[i] * st.e[i];
        if st.valid[i] {
            let (g4, k2) = moduli[st.material[i] as usize];
            let t = &st.tau[i];
            let tt = t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + 2.0 * t[3] * t[3];
            el[b] += st.mass[i] / st.rho[i] * (tt * g4 + st.p[i] * st.p[i] * k2);
        }
        mx[b] = mx[b].max(st.eps_p[i]);
        if !st.valid[i] {
            inv[b] += 1.0;
        }
    }
    let mut row = vec![
        clock.t,
        clock.step as f64,
        clock.dt,
        ke.iter().sum(),
        ie.iter().sum(),
        el.iter().sum(),
    ];
    for b in 0..nb {
        row.extend([ke[b], ie[b], el[b], mx[b], inv[b]]);
    }
    for b in &sim.world.resource::<Boundaries>().0 {
        row.extend([b.force.x, b.force.y, b.displacement.length()]);
    }
    for (_, i) in &sim.world.resource::<Tracked>().0 {
        let i = *i;
        row.extend([
            st.x[i].x,
            st.x[i].y,
            st.v[i].x,
            st.v[i].y,
            st.get(Quantity::Sxx, i),
            st.get(Quantity::Syy, i),
            st.eps_p[i],
        ]);
    }
    row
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
    use std::sync::atomic::{AtomicBool, Ordering};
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

fn run_on_pool(sim: &mut Simulation, opts: &RunOptions) -> anyhow::Result<RunReport> {
    let sc = sim.scene.scene.clone();
    let stroke_end = sc.punch.as_ref().map_or(f64::INFINITY, |p| p.stroke_time());
    let end = opts.until.unwrap_or(sc.run.end_time).min(stroke_end);
    let ramp = sc.punch.as_ref().map_or(0.0, |p| p.ramp_time);
    let punch_idx = sim
        .world
        .resource::<Boundaries>()
        .0
        .iter()
        .position(|b| b.name == "punch");
    let mut max_ke_ie: f64 = 0.0;
    let mut peak_punch: f64 = 0.0;
    let mut crossed = std::collections::BTreeSet::new();
    let max_steps = opts.steps.or(sc.run.max_steps).unwrap_or(u64::MAX);
    let frames_dir = opts.out.as_ref().map(|o| o.join("frames"));
    if let Some(d) = &frames_dir {
        std::fs::create_dir_all(d)
            .map_err(|e| anyhow::anyhow!("cannot create output directory {}: {e}", d.display()))?;
    }
    let cols = series_columns(sim);
    let col_refs: Vec<(&str, &str)> = cols.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
    let mut series = match &opts.out {
        Some(o) => Some(SeriesWriter::create(
            &o.join("series.parquet"),
            &col_refs,
            vec![("scene".into(), sc.name.clone())],
        )?),
        None => None,
    };
    if let Some(o) = &opts.out {
        write_boundaries(sim, &o.join("boundaries.parquet"))?;
        crate::render::write_scene_json(o, &sc)?;
    }
    // With --profile: the cost over the run, one row per series row (see docs/performance.md).
    let mut timeline = match (&opts.out, sim.world.get_resource::<schedule::SystemTimes>()) {
        (Some(o), Some(times)) => {
            let mut c: Vec<(String, String)> = [
                ("step", "1"),
                ("time", "s"),
                ("wall", "s"),
                ("list_builds", "1"),
                ("pairs", "1"),
                ("valid", "1"),
            ]
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
            c.extend(
                times
                    .names
                    .iter()
                    .map(|n| (format!("{n}_s"), "s".to_string())),
            );
            let refs: Vec<(&str, &str)> = c.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
            Some(SeriesWriter::create(
                &o.join("profile.parquet"),
                &refs,
                vec![("scene".into(), sc.name.clone())],
            )?)
        }
        _ => None,
    };
    let mut sampler = measure::Sampler::new(&sc, &cols);
    let n = sim.particle_count();
    // The punch's whole stroke, when the run goes that far (else the bar shows the time).
    let stroke_total = sc
        .punch
        .as_ref()
        .filter(|p| end >= p.stroke_time() * (1.0 - 1e-9))
        .map(|p| p.stroke);
    let mut progress = crate::progress::Progress::new(opts.progress, end, stroke_total);
    let mut ke_ie = None;

    let mut frame_no = 0usize;
    let mut next_frame = 0.0;
    let mut next_sample = 0.0;
    let start = Instant::now();
    let mut failure = None;
    let mut steps_done = 0u64;
    let write_frame = |sim: &Simulation, st: &State, no: usize| -> anyhow::Result<()> {
        if let Some(d) = &frames_dir {
            let c = sim.world.resource::<SimClock>();
            write_table(
                &d.join(format!("frame_{no:05}.parquet")),
                &frame_table(st, sim, c.t, c.step),
            )?;
        }
        Ok(())
    };

    loop {
        let t = sim.clock().t;
        let interrupted = opts
            .interrupt
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
        let finished =
            t >= end * (1.0 - 1e-12) || steps_done >= max_steps || failure.is_some() || interrupted;
        let want_sample = t >= next_sample || finished;
        let want_frame = frames_dir.is_some()
            && (finished
                || sc.output.frame_interval.is_some_and(|_| t >= next_frame)
                || frame_no == 0);
        if want_sample || want_frame {
            let st = sim.state();
            if want_sample {
                let row = series_row(sim, &st);
                // KE/IE after the ramp (quasi-static check), punch force, wall crossings.
                if t > ramp && row[4] > 0.0 {
                    max_ke_ie = max_ke_ie.max(row[3] / row[4]);
                }
                ke_ie = (row[4] > 0.0).then(|| row[3] / row[4]);
                if let Some(k) = punch_idx {
                    let b = &sim.world.resource::<Boundaries>().0[k];
                    let dir = b.motion.as_ref().map_or(DVec2::NEG_Y, |m| m.dir);
                    peak_punch = peak_punch.max(-b.force.dot(dir)).max(b.force.dot(dir));
                }
                if let Some(die) = sim.world.get_resource::<setup::Die>() {
                    // Behind a wall, not beyond the open end of the entry or exit channel
                    // (where material that left the die is not "behind" it). In parallel:
                    // the nearest wall point of every particle is most of a sample's cost,
                    // and the set does not depend on the order.
                    use rayon::prelude::*;
                    let behind: Vec<u32> = (0..st.id.len())
                        .into_par_iter()
                        .with_min_len(512)
                        .filter(|&i| {
                            die.0
                                .surface(st.x[i])
                                .is_some_and(|s| s.distance < 0.0 && !s.open_end)
                        })
                        .map(|i| st.id[i])
                        .collect();
                    crossed.extend(behind);
                }
                sampler.sample(&row, &st);
                if let Some(s) = series.as_mut() {
                    s.push_row(&row)?;
                }
                if let Some(tl) = timeline.as_mut() {
                    let nl = sim.world.resource::<NeighborList>();
                    let times = sim.world.resource::<schedule::SystemTimes>();
                    let mut r = vec![
                        sim.clock().step as f64,
                        t,
                        start.elapsed().as_secs_f64(),
                        nl.rebuilds as f64,
                        nl.pairs.len() as f64,
                        st.valid.iter().filter(|v| **v).count() as f64,
                    ];
                    r.extend(&times.seconds);
                    tl.push_row(&r)?;
                }
                match sc.output.series_interval {
                    Some(iv) => {
                        while next_sample <= t {
                            next_sample += iv;
                        }
                    }
                    None => next_sample = t,
                }
            }
            if want_frame {
                write_frame(sim, &st, frame_no)?;
                frame_no += 1;
                if let Some(iv) = sc.output.frame_interval {
                    while next_frame <= t {
                        next_frame += iv;
                    }
                }
                if let Some(s) = series.as_mut() {
                    s.flush()?;
                }
                if let Some(s) = timeline.as_mut() {
                    s.flush()?;
                }
            }
        }
        if finished {
            break;
        }
        if let Err(e) = sim.step() {
            failure = Some(e);
        }
        steps_done += 1;
        if steps_done.is_multiple_of(64) {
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
                ke_ie,
            });
        }
    }
    progress.finish();
    let wall = start.elapsed().as_secs_f64();
    if let Some(s) = series {
        s.finish()?;
    }
    if let Some(s) = timeline {
        s.finish()?;
    }

    let st = sim.state();
    let clock = sim.clock().clone();
    let nl = sim.world.resource::<NeighborList>();
    let mut bodies = serde_json::Map::new();
    let damage_log = sim
        .world
        .get_resource::<crate::systems::damage::DamageLog>();
    let plastic = damage_log.map_or(&[][..], |l| &l.plastic_by_body[..]);
    let hist = damage_log.map_or(&[][..], |l| &l.plastic_eta_hist_by_body[..]);
    // D_c of each material's damage law (None: no law).
    let critical: Vec<Option<f64>> = sim
        .world
        .resource::<crate::resources::MaterialTable>()
        .entries
        .iter()
        .map(|(_, spec)| spec.damage.as_ref().map(|l| l.critical_damage))
        .collect();
    for (bi, b) in sim.world.resource::<Bodies>().0.iter().enumerate() {
        let idx: Vec<usize> = (0..st.id.len())
            .filter(|&i| st.body[i] as usize == bi)
            .collect();
        let mut entry = json!({
            "particles": idx.len(),
            "invalid": idx.iter().filter(|&&i| !st.valid[i]).count(),
            "max_damage": idx.iter().map(|&i| st.damage[i]).fold(0.0, f64::max),
            "max_eq_strain": idx.iter().map(|&i| st.eps_p[i]).fold(0.0, f64::max),
        });
        // Where the body has a damage law: the triaxiality its plastic flow met, weighted by
        // the plastic increment, and the share of plastic strain taken in hydrostatic tension.
        if let Some(&[sum, eta_sum, tensile, sigma1_tensile]) = plastic.get(bi)
            && sum > 0.0
        {
            entry["plastic_mean_triaxiality"] = json!(eta_sum / sum);
            entry["plastic_tensile_fraction"] = json!(tensile / sum);
            entry["plastic_sigma1_tensile_fraction"] = json!(sigma1_tensile / sum);
        }
        if let Some(h) = hist.get(bi) {
            let total: f64 = h.iter().sum();
            if total > 0.0 {
                entry["plastic_triaxiality_histogram"] = json!({
                    "edges": crate::systems::damage::TRIAXIALITY_BIN_EDGES,
                    "fraction": h.iter().map(|x| x / total).collect::<Vec<_>>(),
                });
            }
        }
        // Particles whose D reached their law's D_c: the invalid ones of a coupled run, the
        // would-be failures of an uncoupled one.
        if idx
            .iter()
            .any(|&i| critical[st.material[i] as usize].is_some())
        {
            entry["at_critical_damage"] = json!(
                idx.iter()
                    .filter(|&&i| critical[st.material[i] as usize]
                        .is_some_and(|dc| st.damage[i] >= dc))
                    .count()
            );
        }
        bodies.insert(b.name.clone(), entry);
    }
    let probes = probe_report(sim, &st);
    let event_json = |e: &crate::systems::damage::InvalidationEvent| {
        let die = sim.world.get_resource::<setup::Die>();
        json!({
            "body": sim.world.resource::<Bodies>().0[e.body as usize].name,
            "particle": e.particle,
            "time": e.time,
            "x": e.x.x,
            "y": e.x.y,
            "distance_to_inner_corner": die.map(|d| d.0.distance_to_inner_corner(e.x)),
            "eta": e.eta,
            "eps_p": e.eps_p,
            "eps_f": e.eps_f,
        })
    };
    let first_invalid = damage_log.and_then(|l| l.first_invalid()).map(event_json);
    let first_critical = damage_log
        .and_then(|l| l.first_critical.as_ref())
        .map(event_json);
    // Cracks: the connected groups of invalid particles (src/cracks.rs).
    let cracks = damage_log.map(|l| {
        let names: Vec<String> = sim
            .world
            .resource::<Bodies>()
            .0
            .iter()
            .map(|b| b.name.clone())
            .collect();
        crate::cracks::find_cracks(
            &st.id,
            &st.body,
            &st.x,
            &st.valid,
            &l.events,
            &names,
            sim.world.get_resource::<setup::Die>().map(|d| &d.0),
            sim.world.resource::<SimConfig>().dx,
        )
    });
    let was_interrupted = opts
        .interrupt
        .as_ref()
        .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
    let status = if failure.is_some() {
        "failed"
    } else if was_interrupted {
        "interrupted"
    } else if clock.t >= sc.run.end_time.min(stroke_end) * (1.0 - 1e-12) {
        "completed"
    } else {
        "stopped"
    };
    let summary = json!({
        "scene": sc.name,
        "status": status,
        "failure": failure,
        "particles": n,
        "steps": clock.step,
        "final_time": clock.t,
        "wall_seconds": wall,
        "particle_steps_per_second": if wall > 0.0 { (n as f64) * (steps_done as f64) / wall } else { 0.0 },
        "threads": rayon::current_num_threads(),
        "simd": sim.world.resource::<SimConfig>().simd,
        "avx2": sim.world.resource::<SimConfig>().avx2,
        "avx512": sim.world.resource::<SimConfig>().avx512,
        "neighbor_rebuilds": nl.rebuilds,
        "reorders": nl.reorders,
        "frames": frame_no,
        "measured": sampler.finish(),
        "bodies": bodies,
        "schedule": sim.plan.systems.iter().map(|s| s.name).collect::<Vec<_>>(),
        "first_invalid": first_invalid,
        "damage_coupling": sc.numerics.damage_coupling,
        "first_critical": first_critical,
        "isolated_invalid": damage_log.map(|l| l.isolated),
        "cracks": cracks,
        "time_scale": sim.world.resource::<SimConfig>().time_scale,
        "max_ke_ie_ratio": max_ke_ie,
        "peak_punch_force_n_per_m": punch_idx.map(|_| peak_punch),
        "wall_crossings": crossed.len(),
        "wall_guard": sim.world.get_resource::<crate::systems::wall_guard::WallGuard>().map(|g| serde_json::json!({
            "corrections": g.corrections,
            "particles": g.particles.len(),
            "max_depth_m": g.max_depth,
            "first": g.first.map(|(step, time, particle, depth)| serde_json::json!({
                "step": step, "time": time, "particle": particle, "depth_m": depth,
            })),
        })),
        "probes": probes.0,
        "mean_probe_eq_strain": probes.1,
    });
    let mut summary = summary;
    if let Some(t) = sim.world.get_resource::<schedule::SystemTimes>() {
        let m: serde_json::Map<String, Value> = t
            .names
            .iter()
            .zip(&t.seconds)
            .map(|(n, s)| (n.to_string(), json!(s)))
            .collect();
        summary["system_seconds"] = Value::Object(m);
    }
    if let Some(o) = &opts.out {
        let p = o.join("summary.json");
        std::fs::write(&p, serde_json::to_string_pretty(&summary)?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", p.display()))?;
        // Maps, animations, curves and ParaView files from the written files, after the
        // stepping; a failure to draw does not fail the run.
        if let Err(e) = crate::render::after_run(o, &sc.output, opts.progress) {
            eprintln!("warning: rendering the outputs of {}: {e:#}", o.display());
        }
    }
    Ok(RunReport { summary, failure })
}

/// The probes of the scene in the final state: (list, mean of eq_strain over probes with data).
fn probe_report(sim: &Simulation, st: &State) -> (Value, Option<f64>) {
    let (Some(spec), Some(die)) = (
        &sim.scene.scene.probes,
        sim.world.get_resource::<setup::Die>(),
    ) else {
        return (Value::Null, None);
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
        let (eq, dm) = if n > 0 {
            vals.push(e / n as f64);
            (json!(e / n as f64), json!(d / n as f64))
        } else {
            (Value::Null, Value::Null)
        };
        list.push(json!({"name": format!("P{}", k + 1), "x": p.x, "y": p.y, "eq_strain": eq, "damage": dm, "particles": n}));
    }
    let mean = (!vals.is_empty()).then(|| vals.iter().sum::<f64>() / vals.len() as f64);
    (Value::Array(list), mean)
}

fn write_boundaries(sim: &mut Simulation, path: &Path) -> anyhow::Result<()> {
    let names: Vec<String> = sim
        .world
        .resource::<Boundaries>()
        .0
        .iter()
        .map(|b| b.name.clone())
        .collect();
    let mut q = sim.world.query::<&BoundaryParticle>();
    let ps: Vec<BoundaryParticle> = q.iter(&sim.world).copied().collect();
    let mut tb = Table::new();
    tb.push(
        "boundary",
        "1",
        ColumnData::Str(
            ps.iter()
                .map(|p| names[p.boundary as usize].clone())
                .collect(),
        ),
    );
    tb.push(
        "x",
        "m",
        ColumnData::F64(ps.iter().map(|p| p.x.x).collect()),
    );
    tb.push(
        "y",
        "m",
        ColumnData::F64(ps.iter().map(|p| p.x.y).collect()),
    );
    tb.push(
        "nx",
        "1",
        ColumnData::F64(ps.iter().map(|p| p.normal.x).collect()),
    );
    tb.push(
        "ny",
        "1",
        ColumnData::F64(ps.iter().map(|p| p.normal.y).collect()),
    );
    write_table(path, &tb)?;
    Ok(())
}
