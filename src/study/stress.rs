//! The stability suite (`ecap-ecs validate --stress`, `tests/stability.rs`): the engine
//! pushed past its working range must either stay stable or stop with a diagnostic that
//! names step, time, particle, body and quantity (or refuse the scene at load), never finish
//! with nonsense.
//!
//! - the colliding rubber rings (`scenes/stress/rubber_rings.ron`) with and without the
//!   artificial stress;
//! - the punch-speed ladder on fe_can (`scenes/studies/punch_speed.ron`): 20 … 800 m/s with
//!   the ramp scaled to the same 10 mm of stroke, then 1,600 m/s (refused at load), each
//!   result against the 20 m/s run;
//! - the Courant number above the default (fe_can at C = 0.5, 0.8, 1.0, 2.0);
//! - Young's modulus scaled by 10⁻³ and 10³ (the elastic flyer against ρ c_L v₀, fe_can
//!   soft);
//! - a long stroke (fe_can, 48 of the die's 50 mm).
//!
//! A completed run passes when the energy audit shows no energy created beyond its 5 %
//! tolerance ([`crate::run::energy::TOLERANCE`]): energy lost is what the penalty springs
//! hold, energy created has no source but the integration.

use crate::run::{RunOptions, Simulation, run};
use crate::scene::{self, LoadedScene, MaterialEntry};
use glam::DVec2;
use serde_json::Value;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The ladder's speeds, m/s; the ramp time of each is [`ladder_ramp`].
pub const LADDER: &[f64] = &[20.0, 50.0, 100.0, 200.0, 400.0, 800.0];

/// The speed past the ladder, refused at load.
pub const LADDER_REFUSED: f64 = 1600.0;

/// A result that moves by more than this against the 20 m/s run is no longer quasi-static.
pub const LADDER_BAR: f64 = 0.03;

/// The ramp time of a ladder rung: the shipped 1 ms at 20 m/s, scaled as 1/v so that the
/// ramp covers the same 10 mm of the stroke at every speed.
pub fn ladder_ramp(v: f64) -> f64 {
    1.0e-3 * 20.0 / v
}

/// Overrides that replace every material of `ls` by its own specification with Young's
/// modulus times `k` (`--set materials.NAME={"Custom": ...}`).
pub fn scaled_modulus(ls: &LoadedScene, k: f64) -> anyhow::Result<Vec<(String, String)>> {
    ls.materials
        .iter()
        .map(|(name, spec)| {
            let mut s = spec.clone();
            s.youngs_modulus *= k;
            s.source = format!("{} (E × {k:e} for the stability suite)", s.source);
            Ok((
                format!("materials.{name}"),
                serde_json::to_string(&MaterialEntry::Custom(s))?,
            ))
        })
        .collect()
}

/// The elastic flyer (`verification/flyer.ron`) with Young's modulus times `k`: the
/// materials of [`scaled_modulus`], and its clock (end time, sampling, the measuring window)
/// scaled by 1/√k with the wave speed, so that the front and the release are where the
/// shipped scene measures them.
pub fn flyer_with_modulus(k: f64) -> anyhow::Result<Vec<(String, String)>> {
    let (file, text) = crate::shipped::find("verification/flyer.ron").expect("shipped");
    let ls = scene::load_str(text, file, &[])?;
    let t = 1.0 / k.sqrt();
    let mut ov = scaled_modulus(&ls, k)?;
    ov.push((
        "run.end_time".into(),
        format!("{:e}", ls.scene.run.end_time * t),
    ));
    if let Some(si) = ls.scene.output.series_interval {
        ov.push(("output.series_interval".into(), format!("{:e}", si * t)));
    }
    for (i, m) in ls.scene.measure.iter().enumerate() {
        if let scene::Measure::RegionMean { window, .. } = m {
            ov.push((
                format!("measure.{i}.RegionMean.window"),
                format!("[{:e}, {:e}]", window.0 * t, window.1 * t),
            ));
        }
    }
    Ok(ov)
}

/// Connected pieces of a point set, two points linked within `link` (union–find over a cell
/// grid of that size).
pub fn pieces(x: &[DVec2], link: f64) -> usize {
    let cell = |p: DVec2| ((p.x / link).floor() as i64, (p.y / link).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, &p) in x.iter().enumerate() {
        grid.entry(cell(p)).or_default().push(i);
    }
    let mut parent: Vec<usize> = (0..x.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (i, &p) in x.iter().enumerate() {
        let (cx, cy) = cell(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &j in grid.get(&(cx + dx, cy + dy)).into_iter().flatten() {
                    if j > i && (x[j] - p).length() < link {
                        let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                        parent[a] = b;
                    }
                }
            }
        }
    }
    (0..x.len()).filter(|&i| root(&mut parent, i) == i).count()
}

/// What one case of the suite gave.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Case group: `rings`, `ladder`, `cfl`, `modulus`, `long`.
    pub group: &'static str,
    /// What was run.
    pub label: String,
    /// The command that reproduces it.
    pub command: String,
    /// The load-time refusal, if the scene was refused.
    pub refused: Option<String>,
    /// The run's summary (`Null` when refused).
    pub summary: Value,
    /// Extra figures of the case (the rings' pieces).
    pub note: String,
}

impl Outcome {
    fn f(&self, path: &str) -> Option<f64> {
        super::lookup(&self.summary, path).ok().flatten()
    }

    /// The run stopped with a diagnostic.
    pub fn stopped(&self) -> bool {
        self.summary["status"].as_str() == Some("failed")
    }

    /// Stable or diagnosed: refused at load, stopped with a diagnostic naming step, body and
    /// quantity, or completed without energy created beyond the audit's tolerance.
    pub fn pass(&self) -> bool {
        if self.refused.is_some() {
            return true;
        }
        if self.group == "rings" {
            // With the artificial stress each ring stays whole; without it the tensile
            // instability tears them (GMS 2001), which the check must see.
            let p = self.summary["pieces"].as_u64().unwrap_or(0);
            return !self.stopped()
                && if self.summary["expect_whole"].as_bool() == Some(true) {
                    p == 1
                } else {
                    p >= 3
                };
        }
        let fl = &self.summary["failure"];
        if self.stopped() {
            return fl["step"].as_u64().is_some()
                && fl["quantity"].as_str().is_some_and(|q| !q.is_empty())
                && fl["body"].as_str().is_some_and(|b| !b.is_empty());
        }
        self.summary["status"].as_str() == Some("completed")
            && self
                .f("energy.max_imbalance")
                .is_some_and(|m| m >= -crate::run::energy::TOLERANCE)
    }

    /// The outcome in words.
    pub fn outcome(&self) -> String {
        if let Some(r) = &self.refused {
            return format!("refused at load: `{r}`");
        }
        let fl = &self.summary["failure"];
        if self.stopped() {
            return format!(
                "stopped at step {}, t = {:.3} ms: `{}` = {} ({}body `{}`)",
                fl["step"].as_u64().unwrap_or(0),
                1e3 * fl["time"].as_f64().unwrap_or(f64::NAN),
                fl["quantity"].as_str().unwrap_or("?"),
                fl["value"]
                    .as_f64()
                    .map_or("–".into(), |v| format!("{v:.3e}")),
                fl["particle"]
                    .as_u64()
                    .map_or(String::new(), |p| format!("particle {p}, ")),
                fl["body"].as_str().unwrap_or("?"),
            );
        }
        format!(
            "{}, {} steps",
            self.summary["status"].as_str().unwrap_or("?"),
            super::validate::grouped(self.summary["steps"].as_u64().unwrap_or(0))
        )
    }
}

/// How to run the suite.
#[derive(Clone, Debug)]
pub struct SuiteOptions {
    /// Directory of the runs.
    pub out: PathBuf,
    /// The ladder's resolution, m (0.5 mm for the report, 1 mm for `--quick`).
    pub ladder_dx: f64,
    /// A line per case on stderr.
    pub progress: bool,
}

/// A shipped scene loaded with the lean outputs and `set`.
fn load(scene_name: &str, set: &[(String, String)]) -> Result<LoadedScene, scene::SceneError> {
    let (file, text) = crate::shipped::find(scene_name).expect("a shipped scene");
    let mut ov: Vec<(String, String)> = super::LEAN_OUTPUTS
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    ov.extend(set.iter().cloned());
    scene::load_str(text, file, &ov)
}

fn command(scene_name: &str, set: &[(String, String)]) -> String {
    let name = scene_name.rsplit('/').next().unwrap_or(scene_name);
    std::iter::once(format!("ecap-ecs scene {name}"))
        .chain(set.iter().map(|(k, v)| {
            if v.starts_with('{') {
                format!("--set '{k}=…E × k…'")
            } else {
                format!("--set {k}={v}")
            }
        }))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Runs one case into `dir`.
pub fn run_case(
    group: &'static str,
    label: &str,
    scene_name: &str,
    set: &[(String, String)],
    dir: &Path,
) -> anyhow::Result<Outcome> {
    let command = command(scene_name, set);
    let (refused, summary) = match load(scene_name, set) {
        Err(e) => (Some(e.to_string()), Value::Null),
        Ok(ls) => {
            let mut sim = Simulation::new(ls);
            let rep = run(
                &mut sim,
                &RunOptions {
                    out: Some(dir.to_path_buf()),
                    ..Default::default()
                },
            )?;
            (None, rep.summary)
        }
    };
    Ok(Outcome {
        group,
        label: label.to_string(),
        command,
        refused,
        summary,
        note: String::new(),
    })
}

fn set(pairs: &[(&str, String)]) -> Vec<(String, String)> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

/// The rings with artificial stress ε to their end, the most pieces either ring was in (link
/// 1.5 dx, checked every 250 steps) and each ring's final mean x-velocity over its initial
/// speed, signed toward the other ring.
pub fn rings(eps: f64) -> anyhow::Result<(usize, [f64; 2], Option<crate::resources::BlowUp>, u64)> {
    let ls = load(
        "stress/rubber_rings.ron",
        &set(&[("numerics.art_stress_eps", eps.to_string())]),
    )?;
    let dx = ls.scene.numerics.dx;
    let end = ls.scene.run.end_time;
    let v0 = ls
        .scene
        .bodies
        .iter()
        .find_map(|b| match b.velocity {
            scene::InitialVelocity::Uniform { vx, .. } => Some(vx.abs()),
            _ => None,
        })
        .unwrap_or(1.0);
    let mut sim = Simulation::new(ls);
    let (mut most, mut step) = (1usize, 0u64);
    let by_body = |sim: &mut Simulation| {
        let st = sim.state();
        let mut out: Vec<(Vec<DVec2>, f64)> = vec![(Vec::new(), 0.0); 2];
        for i in 0..st.id.len() {
            let b = &mut out[st.body[i] as usize];
            b.0.push(st.x[i]);
            b.1 += st.v[i].x;
        }
        for b in &mut out {
            b.1 /= b.0.len().max(1) as f64;
        }
        out
    };
    while sim.clock().t < end {
        if let Err(e) = sim.step() {
            return Ok((most, [f64::NAN; 2], Some(e), step));
        }
        step += 1;
        if step.is_multiple_of(250) || sim.clock().t >= end {
            for (x, _) in by_body(&mut sim) {
                most = most.max(pieces(&x, 1.5 * dx));
            }
        }
    }
    let b = by_body(&mut sim);
    Ok((most, [b[0].1 / v0, -b[1].1 / v0], None, step))
}

/// Runs the suite.
pub fn run_suite(o: &SuiteOptions) -> anyhow::Result<Vec<Outcome>> {
    let mut out = Vec::new();
    let say = |s: &str| {
        if o.progress {
            eprintln!("[stress] {s}");
        }
    };
    // The rings.
    for eps in [0.5, 0.0] {
        say(&format!("rubber rings, ε = {eps}"));
        let t = std::time::Instant::now();
        let (most, approach, fail, steps) = rings(eps)?;
        let mut summary = serde_json::json!({
            "status": if fail.is_some() { "failed" } else { "completed" },
            "failure": fail,
            "steps": steps,
            "pieces": most,
            "expect_whole": eps > 0.0,
        });
        summary["wall_seconds"] = t.elapsed().as_secs_f64().into();
        out.push(Outcome {
            group: "rings",
            label: format!("rubber rings, ε = {eps}"),
            command: format!(
                "ecap-ecs scene stress/rubber_rings.ron --set numerics.art_stress_eps={eps}"
            ),
            refused: None,
            summary,
            note: format!(
                "pieces per ring ≤ {most}; final mean velocity {} / {} v₀ toward the other ring",
                format!("{:+.2}", approach[0]).replace('-', "−"),
                format!("{:+.2}", approach[1]).replace('-', "−")
            ),
        });
    }
    // The ladder.
    let dx = o.ladder_dx.to_string();
    for &v in LADDER.iter().chain([&LADDER_REFUSED]) {
        say(&format!("fe_can at {v} m/s, dx = {dx} m"));
        let s = set(&[
            ("numerics.dx", dx.clone()),
            ("punch.simulated_speed", v.to_string()),
            ("punch.ramp_time", format!("{:e}", ladder_ramp(v))),
        ]);
        out.push(run_case(
            "ladder",
            &format!("{v} m/s"),
            "fe_can.ron",
            &s,
            &o.out.join(format!("ladder_{v}")),
        )?);
    }
    // A fixed 1 ms ramp at 100 m/s outlasts the stroke.
    out.push(run_case(
        "ladder",
        "100 m/s, 1 ms ramp",
        "fe_can.ron",
        &set(&[
            ("numerics.dx", dx.clone()),
            ("punch.simulated_speed", "100".into()),
        ]),
        &o.out.join("ladder_100_fixed_ramp"),
    )?);
    // The Courant number.
    for c in ["0.5", "0.8", "1.0", "2.0"] {
        say(&format!("fe_can at C = {c}"));
        out.push(run_case(
            "cfl",
            &format!("C = {c}"),
            "fe_can.ron",
            &set(&[("numerics.dx", "0.001".into()), ("numerics.cfl", c.into())]),
            &o.out.join(format!("cfl_{c}")),
        )?);
    }
    // Young's modulus.
    for (scene_name, k) in [
        ("verification/flyer.ron", 1e-3),
        ("verification/flyer.ron", 1e3),
        ("fe_can.ron", 1e-3),
    ] {
        say(&format!("{scene_name} with E × {k:e}"));
        let s = if scene_name == "fe_can.ron" {
            let mut s = set(&[("numerics.dx", "0.001".to_string())]);
            let ls = load(scene_name, &s)?;
            s.extend(scaled_modulus(&ls, k)?);
            s
        } else {
            flyer_with_modulus(k)?
        };
        let name = scene_name.rsplit('/').next().unwrap_or(scene_name);
        let mut c = run_case(
            "modulus",
            &format!("{} with E × {k:e}", name.trim_end_matches(".ron")),
            scene_name,
            &s,
            &o.out
                .join(format!("modulus_{}_{k:e}", name.trim_end_matches(".ron"))),
        )?;
        if let (Some(sig), Ok(ls)) = (c.f("measured.contact_stress_pa"), load(scene_name, &s)) {
            let m = ls.materials.values().next().expect("a material");
            let r = super::validate::impact_stress(&ls, m);
            c.note = format!(
                "σ = {sig:.3e} Pa against ρ c_L v₀ = {r:.3e} Pa ({})",
                format!("{:+.1} %", 100.0 * (sig - r) / r).replace('-', "−")
            );
        }
        out.push(c);
    }
    // A long stroke.
    say("fe_can, 48 mm stroke");
    out.push(run_case(
        "long",
        "fe_can, 48 mm stroke",
        "fe_can.ron",
        &set(&[
            ("numerics.dx", "0.001".into()),
            ("punch.stroke", "0.048".into()),
        ]),
        &o.out.join("long"),
    )?);
    Ok(out)
}

fn rel_text(v: Option<f64>, r: Option<f64>) -> (String, Option<f64>) {
    match (v, r) {
        (Some(v), Some(r)) if r != 0.0 => {
            let e = (v - r) / r;
            (
                format!(
                    "{} ({})",
                    super::report::num(v),
                    format!("{:+.1} %", 100.0 * e).replace('-', "−")
                ),
                Some(e),
            )
        }
        (Some(v), _) => (super::report::num(v), None),
        _ => ("–".into(), None),
    }
}

/// The speed from which a quasi-static result moves by more than [`LADDER_BAR`] against the
/// 20 m/s run, and which results.
pub fn ladder_onset(cases: &[Outcome]) -> Option<(String, Vec<&'static str>)> {
    let rungs: Vec<&Outcome> = cases
        .iter()
        .filter(|c| c.group == "ladder" && c.refused.is_none())
        .collect();
    let base = rungs.first()?;
    for c in &rungs[1..] {
        let mut moved = Vec::new();
        if c.stopped() {
            moved.push("stopped");
        }
        for (name, path) in LADDER_QUANTITIES {
            let e = rel_text(c.f(path), base.f(path)).1;
            if e.is_some_and(|e| e.abs() > LADDER_BAR) {
                moved.push(*name);
            }
        }
        if !moved.is_empty() {
            return Some((c.label.clone(), moved));
        }
    }
    None
}

const LADDER_QUANTITIES: &[(&str, &str)] = &[
    ("strain", "mean_probe_eq_strain"),
    ("punch force", "peak_punch_force_n_per_m"),
    ("core invalid", "bodies.core.invalid"),
    ("can invalid", "bodies.can.invalid"),
    ("KE/IE", "max_ke_ie_ratio"),
];

/// The report's tables (markdown).
pub fn tables(cases: &[Outcome], ladder_dx: f64) -> String {
    let mut m = String::new();
    let passed = cases.iter().filter(|c| c.pass()).count();
    let _ = writeln!(
        m,
        "{passed} of {} cases stable or stopped with a diagnostic.\n",
        cases.len()
    );
    // The ladder.
    let base = cases.iter().find(|c| c.group == "ladder");
    let _ = writeln!(
        m,
        "Punch-speed ladder, fe_can at dx = {} mm, ramp t_r = 1 ms · 20 m/s / v (each value \
         against the 20 m/s run; a stopped run's values are those of its stroke so far):\n",
        1e3 * ladder_dx
    );
    m.push_str(
        "| v | outcome | mean probe strain | peak punch force (N/m) | core / can invalid | `max_ke_ie_ratio` | wall s |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for c in cases.iter().filter(|c| c.group == "ladder") {
        let col = |p: &str| rel_text(c.f(p), base.and_then(|b| b.f(p))).0;
        if c.refused.is_some() {
            let _ = writeln!(m, "| {} | {} | | | | | |", c.label, c.outcome());
            continue;
        }
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} / {} | {} | {:.0} |",
            c.label,
            c.outcome(),
            col("mean_probe_eq_strain"),
            col("peak_punch_force_n_per_m"),
            col("bodies.core.invalid"),
            col("bodies.can.invalid"),
            c.f("max_ke_ie_ratio")
                .map_or("–".into(), |k| format!("{k:.3}")),
            c.f("wall_seconds").unwrap_or(f64::NAN),
        );
    }
    match ladder_onset(cases) {
        Some((v, what)) => {
            let _ = writeln!(
                m,
                "\nThe first rung that moves by more than {:.0} % against 20 m/s: {v} ({}).",
                100.0 * LADDER_BAR,
                what.join(", ")
            );
        }
        None => {
            let _ = writeln!(m, "\nNo rung moves by more than 3 % against 20 m/s.");
        }
    }
    // The rest.
    m.push_str("\n| case | command | outcome | figures | |\n|---|---|---|---|---|\n");
    for c in cases.iter().filter(|c| c.group != "ladder") {
        let figures = if !c.note.is_empty() {
            c.note.clone()
        } else if c.refused.is_some() {
            String::new()
        } else {
            let mut f = Vec::new();
            if let Some(v) = c.f("mean_probe_eq_strain") {
                f.push(format!("strain {v:.3}"));
            }
            if let Some(k) = c.f("max_ke_ie_ratio") {
                f.push(format!("KE/IE {k:.3}"));
            }
            if let Some(e) = c.f("energy.max_imbalance") {
                f.push(format!("energy audit {:+.1} %", 100.0 * e).replace('-', "−"));
            }
            f.join(", ")
        };
        let _ = writeln!(
            m,
            "| {} | `{}` | {} | {} | {} |",
            c.label,
            c.command,
            c.outcome(),
            figures,
            if c.pass() { "pass" } else { "**miss**" }
        );
    }
    m
}
