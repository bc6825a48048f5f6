//! Times the step from the particle state of a written frame: a way to profile late in a
//! stroke without running the stroke first.
//!
//! ```text
//! cargo run --profile dist --example from_frame -- SCENE [FRAME.parquet|-] [STEPS] [--set PATH=VALUE]...
//!     [--ab PATH=VALUE]... [--ab-threads N] [--block N]
//! ```
//!
//! The scene is built as usual and stepped 20 times; then, with a frame, every particle takes
//! the frame's position, velocity, density, pressure, deviatoric stress, plastic strain,
//! damage, validity and energy (matched by `id`), the clock its time, and the lists are
//! rebuilt; after 20 more steps, `STEPS` steps (default 1,000) are timed system by system,
//! then 50 forced list builds.
//!
//! **A/B in one process** (`--ab PATH=VALUE`, repeatable, with `--block N`, default 50): a
//! second world is built with these scene values on top of the `--set` ones and loaded
//! from the same frame; the two are stepped in alternating blocks of N steps (A, B, A, …)
//! and the median block of each system is printed for both, with the ratio B/A. Both
//! variants then see the same load on this shared machine, which a comparison of two runs
//! made minutes apart does not give. Example, the list skin:
//! `... from_frame -- fe_can.ron FRAME 2000 --set numerics.damage_coupling=Uncoupled --ab
//! numerics.skin_over_dx=0.5`. With `--ab-threads N`, B is stepped on a rayon pool of N
//! threads of its own (A on the global pool, `RAYON_NUM_THREADS`): thread scaling per system,
//! measured in one process; `--ab` values may be given too, or none.
//!
//! **Approximate restart**: a frame does not hold the stress and density rates or the
//! artificial stress, so the first steps after loading are a small transient. The debris
//! contact distances are loaded from the frame's `debris_r0` column (a frame without that
//! column gives the debris r₀ = dx, whose repulsion is born loaded and kicks its neighbours:
//! pass `--set numerics.damage_coupling=Uncoupled` with such frames). This is not a checkpoint: the run does not continue the original one
//! bit for bit.

use anyhow::{Context, Result, anyhow, bail};
use ecap_ecs::Simulation;
use ecap_ecs::components::{Damage, Density, Energy, Kinematics, Particle, Stress};
use ecap_ecs::export::{ColumnData, read_table};
use ecap_ecs::resources::{NeighborList, SimClock, SimConfig};
use ecap_ecs::schedule::SystemTimes;
use std::path::Path;
use std::time::Instant;

/// Loads a frame's particle state into `sim`.
fn load_frame(sim: &mut Simulation, path: &Path) -> Result<()> {
    let frame = read_table(path)?;
    let time: f64 = frame
        .metadata
        .iter()
        .find(|(k, _)| k == "time_s")
        .ok_or_else(|| anyhow!("{}: no time_s metadata", path.display()))?
        .1
        .parse()?;
    let column = |name: &str| {
        frame
            .column(name)
            .map(|c| &c.data)
            .ok_or_else(|| anyhow!("{}: no column {name}", path.display()))
    };
    let col = |name: &str| match column(name)? {
        ColumnData::F64(v) => Ok(v.clone()),
        _ => bail!("{}: column {name} is not Float64", path.display()),
    };
    let ColumnData::U32(id) = column("id")? else {
        bail!("{}: column id is not UInt32", path.display());
    };
    let ColumnData::Bool(valid) = column("valid")? else {
        bail!("{}: column valid is not Boolean", path.display());
    };
    let (x, y, vx, vy) = (col("x")?, col("y")?, col("vx")?, col("vy")?);
    let (rho, p, e) = (col("rho")?, col("pressure")?, col("energy")?);
    let tau = [
        col("tau_xx")?,
        col("tau_yy")?,
        col("tau_zz")?,
        col("tau_xy")?,
    ];
    let (seq, eps, dmg) = (col("seq")?, col("eq_strain")?, col("damage")?);
    // A frame without a `debris_r0` column: the debris then takes r₀ = dx.
    let r0 = match column("debris_r0") {
        Ok(_) => Some(col("debris_r0")?),
        Err(_) => None,
    };
    let n = sim.particle_count();
    if id.len() != n {
        bail!("frame has {} particles, the scene {n}", id.len());
    }
    let mut row_of = vec![usize::MAX; n];
    for (k, &i) in id.iter().enumerate() {
        *row_of
            .get_mut(i as usize)
            .ok_or_else(|| anyhow!("frame id {i} out of range"))? = k;
    }
    let dx = sim.world.resource::<SimConfig>().dx;
    let mut q = sim.world.query::<(
        &Particle,
        &mut Kinematics,
        &mut Density,
        &mut Stress,
        &mut Damage,
        &mut Energy,
    )>();
    for (pa, mut kin, mut den, mut st, mut dm, mut en) in q.iter_mut(&mut sim.world) {
        let k = row_of[pa.id as usize];
        kin.x = glam::DVec2::new(x[k], y[k]);
        kin.v = glam::DVec2::new(vx[k], vy[k]);
        den.rho = rho[k];
        den.p = p[k];
        den.drho = 0.0;
        st.tau = [tau[0][k], tau[1][k], tau[2][k], tau[3][k]];
        st.dtau = [0.0; 4];
        st.seq = seq[k];
        st.eps_p = eps[k];
        dm.d = dmg[k];
        dm.valid = valid[k];
        dm.debris_r0 = match &r0 {
            Some(r0) => r0[k],
            None if valid[k] => 0.0,
            None => dx,
        };
        en.e = e[k];
    }
    sim.world.resource_mut::<SimClock>().t = time;
    sim.world.resource_mut::<NeighborList>().dirty = true;
    Ok(())
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let mut pos = Vec::new();
    let mut sets = Vec::new();
    let mut ab_sets = Vec::new();
    let mut block = 50usize;
    let mut ab_threads: Option<usize> = None;
    while let Some(a) = args.next() {
        if a == "--set" || a == "--ab" {
            let kv = args.next().ok_or_else(|| anyhow!("{a} needs PATH=VALUE"))?;
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| anyhow!("{a} {kv}: expected PATH=VALUE"))?;
            let to = if a == "--set" {
                &mut sets
            } else {
                &mut ab_sets
            };
            to.push((k.to_string(), v.to_string()));
        } else if a == "--ab-threads" {
            let b = args.next().ok_or_else(|| anyhow!("--ab-threads needs N"))?;
            let n: usize = b.parse().with_context(|| format!("--ab-threads {b}"))?;
            if n == 0 {
                bail!("--ab-threads 0: a pool needs at least one thread");
            }
            ab_threads = Some(n);
        } else if a == "--block" {
            let b = args.next().ok_or_else(|| anyhow!("--block needs N"))?;
            block = b.parse().with_context(|| format!("--block {b}"))?;
            if block == 0 {
                bail!("--block 0: a block must have at least one step");
            }
        } else {
            pos.push(a);
        }
    }
    let scene = pos.first().ok_or_else(|| {
        anyhow!("usage: from_frame SCENE [FRAME|-] [STEPS] [--set PATH=VALUE]...")
    })?;
    let (file, text) = match ecap_ecs::shipped::find(scene) {
        Some((f, t)) if !Path::new(scene).is_file() => (f.to_string(), t.to_string()),
        _ => (
            scene.clone(),
            std::fs::read_to_string(scene).with_context(|| scene.clone())?,
        ),
    };
    let loaded = ecap_ecs::scene::load_str(&text, &file, &sets)?;
    let frame = pos.get(1).filter(|f| *f != "-");
    let steps: usize = pos.get(2).map_or(Ok(1000), |s| s.parse())?;
    let mut sim = Simulation::builder(loaded).profile(true).build();
    let mut sim_b = if ab_sets.is_empty() && ab_threads.is_none() {
        None
    } else {
        let all: Vec<_> = sets.iter().chain(&ab_sets).cloned().collect();
        let lb = ecap_ecs::scene::load_str(&text, &file, &all)?;
        Some(Simulation::builder(lb).profile(true).build())
    };
    // On a pool worker with the other workers awake, as `ecap-ecs scene` runs the steps
    // (`run::on_awake_pool`): stepping from outside the pool would add a thread wake-up to
    // every parallel loop.
    let advance = |sim: &mut Simulation, k: usize| -> Result<()> {
        ecap_ecs::run::on_awake_pool(|| {
            for _ in 0..k {
                sim.step().map_err(|e| anyhow!("{e}"))?;
            }
            Ok(())
        })
    };
    advance(&mut sim, 20)?;
    if let Some(f) = frame {
        load_frame(&mut sim, Path::new(f))?;
        advance(&mut sim, 20)?;
    }
    if let Some(sb) = sim_b.as_mut() {
        // B on a pool of its own with `--ab-threads`: thread scaling measured in one process.
        let pool_b = ab_threads
            .map(|n| rayon::ThreadPoolBuilder::new().num_threads(n).build())
            .transpose()?;
        let advance_b = |sim: &mut Simulation, k: usize| -> Result<()> {
            match &pool_b {
                Some(p) => p.install(|| advance(sim, k)),
                None => advance(sim, k),
            }
        };
        advance_b(sb, 20)?;
        if let Some(f) = frame {
            load_frame(sb, Path::new(f))?;
            advance_b(sb, 20)?;
        }
        let mut label: Vec<String> = ab_sets.iter().map(|(k, v)| format!("{k}={v}")).collect();
        if let Some(n) = ab_threads {
            label.push(format!("{n} threads (A: {})", rayon::current_num_threads()));
        }
        return ab(&mut sim, sb, steps, block, &label, &advance, &advance_b);
    }
    let before = sim.world.resource::<SystemTimes>().seconds.clone();
    let builds = sim.world.resource::<NeighborList>().rebuilds;
    let start = Instant::now();
    advance(&mut sim, steps)?;
    let wall = start.elapsed().as_secs_f64();
    let times = sim.world.resource::<SystemTimes>();
    let nl = sim.world.resource::<NeighborList>();
    println!(
        "{steps} steps from t = {:.4e} s: {:.3} ms per step, {} listed pairs, {} list builds",
        sim.clock().t,
        wall / steps as f64 * 1e3,
        nl.pairs.len(),
        nl.rebuilds - builds
    );
    for (k, name) in times.names.iter().enumerate() {
        let ms = (times.seconds[k] - before[k]) / steps as f64 * 1e3;
        println!("  {name:<16} {ms:8.3} ms per step");
    }
    // A forced list build in this state, alone (as criterion's `system/neighbors_rebuild`).
    let mut s = bevy_ecs::schedule::Schedule::default();
    s.set_executor(bevy_ecs::schedule::SingleThreadedExecutor::new());
    s.add_systems(ecap_ecs::systems::neighbors::neighbors);
    let builds = 50;
    let start = Instant::now();
    for _ in 0..builds {
        sim.world.resource_mut::<NeighborList>().dirty = true;
        s.run(&mut sim.world);
    }
    println!(
        "  a forced list build: {:.3} ms",
        start.elapsed().as_secs_f64() / builds as f64 * 1e3
    );
    Ok(())
}

/// The A/B mode of `--ab`: `a` and `b` stepped in alternating blocks of `block` steps, then
/// the median block per system (ms per step) of each, and b/a.
fn ab(
    a: &mut Simulation,
    b: &mut Simulation,
    steps: usize,
    block: usize,
    label: &[String],
    advance: &dyn Fn(&mut Simulation, usize) -> Result<()>,
    advance_b: &dyn Fn(&mut Simulation, usize) -> Result<()>,
) -> Result<()> {
    // A system planned in one variant only (say `reorder`) is shown with "-" for the other.
    let names_ab = [
        a.world.resource::<SystemTimes>().names.clone(),
        b.world.resource::<SystemTimes>().names.clone(),
    ];
    let mut names: Vec<&'static str> = names_ab[0].clone();
    for n in &names_ab[1] {
        if !names.contains(n) {
            names.push(n);
        }
    }
    // Per variant: per block, [whole step, system 0, system 1, …] in ms per step.
    let mut rows: [Vec<Vec<f64>>; 2] = [Vec::new(), Vec::new()];
    let pairs = (steps / block / 2).max(1);
    for _ in 0..pairs {
        for (v, sim) in [&mut *a, &mut *b].into_iter().enumerate() {
            let before = sim.world.resource::<SystemTimes>().seconds.clone();
            let t0 = Instant::now();
            [advance, advance_b][v](sim, block)?;
            let mut r = vec![t0.elapsed().as_secs_f64()];
            let after = &sim.world.resource::<SystemTimes>().seconds;
            r.extend(names.iter().map(|n| {
                names_ab[v]
                    .iter()
                    .position(|m| m == n)
                    .map_or(f64::NAN, |k| after[k] - before[k])
            }));
            rows[v].push(r.iter().map(|s| s / block as f64 * 1e3).collect());
        }
    }
    let median = |v: usize, k: usize| {
        let mut c: Vec<f64> = rows[v].iter().map(|r| r[k]).collect();
        c.sort_by(f64::total_cmp);
        c[c.len() / 2]
    };
    println!(
        "A/B: {pairs} blocks of {block} steps each, from t = {:.4e} s; B = A with {}",
        a.clock().t,
        label.join(", ")
    );
    println!("  {:<16} {:>9} {:>9} {:>7}", "ms per step", "A", "B", "B/A");
    for (k, name) in std::iter::once("whole step")
        .chain(names.iter().copied())
        .enumerate()
    {
        let (x, y) = (median(0, k), median(1, k));
        let show = |t: f64| {
            if t.is_nan() {
                format!("{:>9}", "-")
            } else {
                format!("{t:9.4}")
            }
        };
        println!("  {name:<16} {} {} {:7.3}", show(x), show(y), y / x);
    }
    Ok(())
}
