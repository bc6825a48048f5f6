//! `ecap-ecs validate`: runs the verification cases and the paper's scenes and writes
//! `docs/verification.md` from their summaries, each result beside its reference with the bar
//! and pass or miss, with the final frames' maps. The text between the tables is
//! `src/study/verification.md.in`; `{{name}}` marks where a generated part goes.
//! `--quick` runs coarse (die scenes at dx = 1 mm, the plate at H/dx = 10 to t = 0.3 s) and
//! writes elsewhere by default, so the shipped report stays the full one. `--stress` runs the
//! stability suite ([`super::stress`]) and rewrites only its part of the report, between
//! `<!-- stress -->` and `<!-- /stress -->` (`{{stress}}` in the template), which a plain
//! run keeps.

use crate::render::{RunDir, maps};
use crate::run::{RunOptions, Simulation, run};
use crate::scene;
use anyhow::Context;
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const TEMPLATE: &str = include_str!("verification.md.in");

/// `ecap-ecs validate ...`.
#[derive(clap::Args, Debug)]
pub struct ValidateArgs {
    /// Coarse runs (die scenes at dx = 1 mm, the plate at H/dx = 10 to t = 0.3 s): minutes,
    /// not hours; written to OUT/verification.md unless --doc is given.
    #[arg(long)]
    pub quick: bool,
    /// Directory of the runs (default: out/validate or out/validate-quick).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The report (default: docs/verification.md; with --quick or --only OUT/verification.md). Its
    /// figures go to a directory beside it, named after it.
    #[arg(long)]
    pub doc: Option<PathBuf>,
    /// README whose table between `<!-- validate -->` and `<!-- /validate -->` becomes the
    /// summary (default: README.md when it has the markers, not with --quick).
    #[arg(long)]
    pub readme: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Only these cases (flyer, plate, segal, fe_can, al_can, mg_bare, noise_1, noise_0.5,
    /// noise_0.25, or noise for the three; repeatable). The report then goes to
    /// OUT/verification.md unless --doc is given, and the README is left alone.
    #[arg(long)]
    pub only: Vec<String>,
    /// No progress.
    #[arg(long, short)]
    pub quiet: bool,
    /// The stability suite instead (rubber rings, punch-speed ladder, Courant number, soft and
    /// stiff materials, a long stroke; `src/study/stress.rs`): its tables replace the part
    /// of the report between `<!-- stress -->` and `<!-- /stress -->`, the rest is kept.
    /// With --quick the ladder runs at dx = 1 mm instead of 0.5 mm.
    #[arg(long)]
    pub stress: bool,
}

/// The markers of the stability suite's part of the report.
const STRESS_OPEN: &str = "<!-- stress -->";
const STRESS_CLOSE: &str = "<!-- /stress -->";

/// What the report holds where a part was not run.
const NOT_RUN: &str = "Not run: `ecap-ecs validate --stress` writes this part.";

/// The stability suite's part of an existing report, without its markers.
fn stress_part(doc: &Path) -> Option<String> {
    let old = std::fs::read_to_string(doc).ok()?;
    let i = old.find(STRESS_OPEN)? + STRESS_OPEN.len();
    let j = old[i..].find(STRESS_CLOSE)? + i;
    Some(old[i..j].trim().to_string())
}

/// `ecap-ecs validate --stress`.
fn stress(a: &ValidateArgs, out: &Path, doc: &Path) -> anyhow::Result<ExitCode> {
    let started = std::time::Instant::now();
    let ladder_dx = if a.quick { 0.001 } else { 0.0005 };
    let cases = super::stress::run_suite(&super::stress::SuiteOptions {
        out: out.to_path_buf(),
        ladder_dx,
        progress: !a.quiet,
    })?;
    let passed = cases.iter().filter(|c| c.pass()).count();
    let part = format!(
        "`ecap-ecs validate --stress{}`: {} runs, {:.0} s wall, {} worker thread(s), ecap-ecs {}.\n\n{}",
        if a.quick { " --quick" } else { "" },
        cases.len(),
        started.elapsed().as_secs_f64(),
        rayon::current_num_threads(),
        env!("CARGO_PKG_VERSION"),
        super::stress::tables(&cases, ladder_dx).trim_end()
    );
    let text = match std::fs::read_to_string(doc) {
        Ok(old) => match (old.find(STRESS_OPEN), old.find(STRESS_CLOSE)) {
            (Some(i), Some(j)) if i < j => {
                format!("{}{STRESS_OPEN}\n{part}\n{}", &old[..i], &old[j..])
            }
            _ => anyhow::bail!(
                "{}: no `{STRESS_OPEN}` … `{STRESS_CLOSE}` block for the stability suite",
                doc.display()
            ),
        },
        // No report yet: the template, with only this part run.
        Err(_) => {
            let mut t = TEMPLATE.replace("{{stress}}", &part);
            for k in ["header", "summary", "closed_form", "ecap", "figures"] {
                t = t.replace(
                    &format!("{{{{{k}}}}}"),
                    "Not run: `ecap-ecs validate` writes this part.",
                );
            }
            t
        }
    };
    if let Some(p) = doc.parent()
        && !p.as_os_str().is_empty()
    {
        std::fs::create_dir_all(p).with_context(|| format!("cannot create {}", p.display()))?;
    }
    std::fs::write(doc, text).with_context(|| format!("cannot write {}", doc.display()))?;
    println!("{}", doc.display());
    eprintln!(
        "{passed} of {} stress cases stable or stopped with a diagnostic",
        cases.len()
    );
    Ok(ExitCode::SUCCESS)
}

struct Case {
    id: &'static str,
    scene: &'static str,
    /// Overrides of every run of the case (the noise floor's dx).
    sets: &'static [(&'static str, &'static str)],
    /// Overrides of a quick run; `None`: the case is not run by `--quick`.
    quick: Option<&'static [(&'static str, &'static str)]>,
    /// Map fields of the last frame for the report.
    maps: &'static [&'static str],
}

const CASES: &[Case] = &[
    Case {
        id: "flyer",
        scene: "verification/flyer.ron",
        sets: &[],
        quick: Some(&[]),
        maps: &[],
    },
    Case {
        id: "plate",
        scene: "verification/oscillating_plate.ron",
        sets: &[],
        quick: Some(&[("numerics.dx", "0.002"), ("run.end_time", "0.3")]),
        maps: &["syy"],
    },
    Case {
        id: "segal",
        scene: "verification/segal.ron",
        sets: &[],
        quick: Some(&[("numerics.dx", "0.001")]),
        maps: &["eq_strain"],
    },
    Case {
        id: "fe_can",
        scene: "fe_can.ron",
        sets: &[],
        quick: Some(&[("numerics.dx", "0.001")]),
        maps: &["eq_strain", "damage"],
    },
    Case {
        id: "al_can",
        scene: "al_can.ron",
        sets: &[],
        quick: Some(&[("numerics.dx", "0.001")]),
        maps: &["eq_strain", "damage"],
    },
    Case {
        id: "mg_bare",
        scene: "mg_bare.ron",
        sets: &[],
        quick: Some(&[("numerics.dx", "0.001")]),
        maps: &["eq_strain", "damage"],
    },
    Case {
        id: "noise_1",
        scene: "verification/segal_noise.ron",
        sets: &[("numerics.dx", "0.001")],
        quick: Some(&[]),
        maps: &[],
    },
    Case {
        id: "noise_0.5",
        scene: "verification/segal_noise.ron",
        sets: &[("numerics.dx", "0.0005")],
        quick: None,
        maps: &[],
    },
    Case {
        id: "noise_0.25",
        scene: "verification/segal_noise.ron",
        sets: &[],
        quick: None,
        maps: &["damage"],
    },
];

/// The damage noise floor's bars (segal_noise.ron, steady window): the median and p99 of
/// the Cockcroft–Latham integral and the largest median of a third of the section, against
/// an exact 0.
const NOISE_BARS: (f64, f64, f64) = (0.01, 0.03, 0.02);

/// One line of the report: a result beside its reference.
#[derive(Clone)]
struct Check {
    case: &'static str,
    what: String,
    command: String,
    result: String,
    reference: String,
    bar: String,
    pass: Option<bool>,
}

struct Done {
    case: &'static Case,
    ls: scene::LoadedScene,
    summary: Value,
    dir: PathBuf,
    command: String,
}

/// The stress behind the front of a block of material `m` striking a rigid wall at its first
/// body's uniform speed v₀: ρ c_L v₀ (NaN without a uniform initial velocity).
pub(super) fn impact_stress(ls: &scene::LoadedScene, m: &crate::materials::MaterialSpec) -> f64 {
    let v0 = ls
        .scene
        .bodies
        .iter()
        .find_map(|b| match b.velocity {
            scene::InitialVelocity::Uniform { vx, vy } => Some(vx.hypot(vy)),
            _ => None,
        })
        .unwrap_or(f64::NAN);
    m.density * m.longitudinal_sound_speed() * v0
}

fn f(s: &Value, path: &str) -> Option<f64> {
    super::lookup(s, path).ok().flatten()
}

fn rel(v: f64, r: f64) -> f64 {
    (v - r) / r
}

fn pct(e: f64) -> String {
    format!("{:+.1} %", 100.0 * e).replace('-', "−")
}

fn mark(p: Option<bool>) -> &'static str {
    match p {
        Some(true) => "pass",
        Some(false) => "**miss**",
        None => "–",
    }
}

pub(crate) fn grouped(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

fn checks(d: &Done) -> Vec<Check> {
    let s = &d.summary;
    let num = super::report::num;
    let mut out = Vec::new();
    let mut push =
        |what: &str, result: String, reference: String, bar: &str, pass: Option<bool>| {
            out.push(Check {
                case: d.case.id,
                what: what.to_string(),
                command: d.command.clone(),
                result,
                reference,
                bar: bar.to_string(),
                pass,
            })
        };
    match d.case.id {
        "flyer" => {
            let r = impact_stress(&d.ls, &d.ls.materials["steel"]);
            let v = f(s, "measured.contact_stress_pa");
            let e = v.map(|v| rel(v, r));
            push(
                "elastic flyer: stress behind the front",
                v.map_or("–".into(), |v| {
                    format!("σ = {:.3e} Pa ({})", v, pct(e.unwrap_or(f64::NAN)))
                }),
                format!("ρ c_L v₀ = {r:.4e} Pa"),
                "5 %",
                e.map(|e| e.abs() <= 0.05),
            );
        }
        "plate" => {
            let t_ref = 0.2541;
            let c0 = d.ls.materials["plate"].bulk_sound_speed();
            let a_ref = 0.01 * c0 * t_ref / (2.0 * std::f64::consts::PI);
            let t = f(s, "measured.tip_period_s");
            let a = f(s, "measured.tip_amplitude_m");
            push(
                "oscillating plate: period",
                t.map_or("–".into(), |t| {
                    format!("T = {} s ({})", num(t), pct(rel(t, t_ref)))
                }),
                "0.2541 s (thin plate)".into(),
                "3 %",
                t.map(|t| rel(t, t_ref).abs() <= 0.03),
            );
            push(
                "oscillating plate: amplitude",
                a.map_or("–".into(), |a| {
                    format!("A = {} m ({})", num(a), pct(rel(a, a_ref)))
                }),
                format!("V_f c₀/ω = {} m", num(a_ref)),
                "10 %",
                a.map(|a| rel(a, a_ref).abs() <= 0.10),
            );
        }
        "segal" => {
            let r = 2.0 / 3f64.sqrt();
            let v = f(s, "mean_probe_eq_strain");
            push(
                "Segal's ideal ECAP: steady strain",
                v.map_or("–".into(), |v| {
                    format!(
                        "{} ({}), KE/IE {}",
                        num(v),
                        pct(rel(v, r)),
                        f(s, "max_ke_ie_ratio").map_or("–".into(), |k| format!("{k:.3}"))
                    )
                }),
                "2/√3 = 1.155".into(),
                "5 %",
                v.map(|v| rel(v, r).abs() <= 0.05),
            );
        }
        id @ ("fe_can" | "al_can") => {
            let (paper, fe) = if id == "fe_can" {
                (1.31, 1.24)
            } else {
                (1.19, 1.13)
            };
            let v = f(s, "mean_probe_eq_strain");
            let core = f(s, "bodies.core.invalid").unwrap_or(0.0);
            let can = f(s, "bodies.can.invalid").unwrap_or(0.0);
            push(
                &format!("{id}: mean probe strain"),
                v.map_or("– (no probe holds material)".into(), |v| {
                    format!("{} ({} from the paper's SPH)", num(v), pct(rel(v, paper)))
                }),
                format!("paper: {paper} (FE {fe})"),
                "10 %",
                Some(v.is_some_and(|v| rel(v, paper).abs() <= 0.10)),
            );
            if id == "fe_can" {
                let dmax = f(s, "bodies.core.max_damage");
                push(
                    "fe_can: core intact",
                    format!(
                        "{} core particles failed, core D max {}",
                        grouped(core as u64),
                        dmax.map_or("–".into(), |d| format!("{d:.2}"))
                    ),
                    "no crack, core D < 0.16".into(),
                    "none failed",
                    Some(core == 0.0 && dmax.is_some_and(|d| d < 0.16)),
                );
            } else {
                push(
                    "al_can: can and core crack",
                    format!(
                        "{} core and {} can particles failed",
                        grouped(core as u64),
                        grouped(can as u64)
                    ),
                    "both crack".into(),
                    "both fail",
                    Some(core > 0.0 && can > 0.0),
                );
            }
        }
        "mg_bare" => {
            let n = f(s, "bodies.billet.invalid").unwrap_or(0.0);
            let dist = f(s, "first_invalid.distance_to_inner_corner");
            push(
                "bare Mg: cracks from the inner corner",
                format!(
                    "{} failed, the first {} from the inner corner",
                    grouped(n as u64),
                    dist.map_or("–".into(), |d| format!("{:.2} mm", 1e3 * d))
                ),
                "cracks from the inner corner".into(),
                "first within 3 mm",
                Some(dist.is_some_and(|d| d <= 0.003)),
            );
        }
        id if id.starts_with("noise_") => {
            let cl = &s["measured"]["cl_integral"];
            let g = |t: &str, k: &str| cl[t][k].as_f64();
            let thirds = ["floor", "middle", "inner"]
                .iter()
                .filter_map(|t| g(t, "median"))
                .fold(f64::NEG_INFINITY, f64::max);
            let (bm, bp, bt) = NOISE_BARS;
            let (med, p99) = (g("all", "median"), g("all", "p99"));
            push(
                &format!(
                    "damage noise floor at dx = {} mm: C-L integral, steady window",
                    id.trim_start_matches("noise_")
                ),
                match (med, p99) {
                    (Some(m), Some(p)) => {
                        format!("median {m:.3}, p99 {p:.3}, largest third's median {thirds:.3}")
                    }
                    _ => "– (no particle in the window)".into(),
                },
                "0 (exact; rigid-plastic FE ≤ 0.006)".into(),
                &format!("median ≤ {bm}, p99 ≤ {bp}, thirds ≤ {bt}"),
                Some(med.is_some_and(|m| m <= bm) && p99.is_some_and(|p| p <= bp) && thirds <= bt),
            );
        }
        _ => {}
    }
    out
}

fn summary_table(cs: &[Check]) -> String {
    let mut m = String::from("| case | result | reference | bar | |\n|---|---|---|---|---|\n");
    for c in cs {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} |",
            c.what,
            c.result,
            c.reference,
            c.bar,
            mark(c.pass)
        );
    }
    m
}

fn closed_form_table(cs: &[Check]) -> String {
    let mut m = String::from(
        "| case | command | result | reference | bar | |\n|---|---|---|---|---|---|\n",
    );
    for c in cs
        .iter()
        .filter(|c| ["flyer", "plate", "segal"].contains(&c.case))
    {
        let _ = writeln!(
            m,
            "| {} | `{}` | {} | {} | {} | {} |",
            c.what,
            c.command,
            c.result,
            c.reference,
            c.bar,
            mark(c.pass)
        );
    }
    m
}

fn ecap_table(done: &[Done]) -> String {
    let mut m = String::from(
        "| scene | command | particles | steps | wall s | `mean_probe_eq_strain` | invalid (core or billet / can) | plastic strain at σ₁ > 0 | `max_ke_ie_ratio` | `first_invalid` | peak punch force (N/m) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for d in done
        .iter()
        .filter(|d| ["fe_can", "al_can", "mg_bare"].contains(&d.case.id))
    {
        let s = &d.summary;
        let main = if d.case.id == "mg_bare" {
            "billet"
        } else {
            "core"
        };
        let probes: Vec<f64> = s["probes"]
            .as_array()
            .map(|a| a.iter().filter_map(|p| p["eq_strain"].as_f64()).collect())
            .unwrap_or_default();
        let empty = s["probes"].as_array().map_or(0, |a| a.len()) - probes.len();
        let strain = f(s, "mean_probe_eq_strain").map_or("–".into(), |v| {
            let lo = probes.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = probes.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut t = format!("{v:.3} (probes {lo:.2}–{hi:.2}");
            if empty > 0 {
                let _ = write!(t, ", {empty} empty");
            }
            t + ")"
        });
        let inv = |b: &str| {
            Some(format!(
                "{} of {}",
                grouped(f(s, &format!("bodies.{b}.invalid"))? as u64),
                grouped(f(s, &format!("bodies.{b}.particles"))? as u64)
            ))
        };
        let invalid = match (inv(main), inv("can")) {
            (Some(a), Some(b)) => format!("{a} / {b}"),
            (Some(a), None) => a,
            _ => "–".into(),
        };
        let tens = f(s, &format!("bodies.{main}.plastic_sigma1_tensile_fraction"))
            .map_or("–".into(), |x| format!("{:.1} %", 100.0 * x));
        let fi = &s["first_invalid"];
        let first = if fi.is_null() {
            "none".to_string()
        } else {
            format!(
                "{}, {} from the inner corner, {} ms, η = {}",
                fi["body"].as_str().unwrap_or("?"),
                fi["distance_to_inner_corner"]
                    .as_f64()
                    .map_or("–".into(), |d| format!("{:.1} mm", 1e3 * d)),
                fi["time"]
                    .as_f64()
                    .map_or("–".into(), |t| format!("{:.2}", 1e3 * t)),
                fi["eta"]
                    .as_f64()
                    .map_or("–".into(), |e| format!("{e:+.2}"))
            )
        };
        let _ = writeln!(
            m,
            "| `{}` | `{}` | {} | {} | {:.0} | {strain} | {invalid} | {tens} | {} | {first} | {} |",
            d.case.id,
            d.command,
            grouped(s["particles"].as_u64().unwrap_or(0)),
            grouped(s["steps"].as_u64().unwrap_or(0)),
            s["wall_seconds"].as_f64().unwrap_or(f64::NAN),
            f(s, "max_ke_ie_ratio").map_or("–".into(), |k| format!("{k:.3}")),
            f(s, "peak_punch_force_n_per_m").map_or("–".into(), |p| format!("{p:.3e}")),
        );
    }
    m
}

/// `--only` names a case by its id; `noise` names the noise floor at every dx.
fn only_matches(only: &str, id: &str) -> bool {
    only == id || (only == "noise" && id.starts_with("noise_"))
}

/// The noise floor's table: the integral by third of the section at each dx.
fn noise_table(done: &[Done]) -> String {
    let mut m = String::from(
        "| dx (mm) | command | particles | wall s | floor third: median / p90 / p99 / max | middle | inner-corner third | all: median / p99 / max | exit strain, all: median |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    // The continuum's integral by third, on its streamlines (tools/ecap_fe).
    if let Some(e) = fe_entry("segal") {
        let t = &e["streamline_thirds"]["core"];
        let q = |th: &str| {
            ["cl_median", "cl_max"]
                .iter()
                .map(|k| t[th][*k].as_f64().map_or("–".into(), |x| format!("{x:.3}")))
                .collect::<Vec<_>>()
                .join(" / ")
        };
        let _ = writeln!(
            m,
            "| continuum | `tools/ecap_fe` segal, {} mesh, streamlines: median / max | | | {} | {} | {} | | |",
            e["mesh"]["mesh_name"].as_str().unwrap_or("?"),
            q("floor"),
            q("middle"),
            q("inner")
        );
    }
    let st = |v: &Value, keys: &[&str]| {
        keys.iter()
            .map(|k| v[*k].as_f64().map_or("–".into(), |x| format!("{x:.3}")))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    for d in done.iter().filter(|d| d.case.id.starts_with("noise_")) {
        let s = &d.summary;
        let cl = &s["measured"]["cl_integral"];
        let q = ["median", "p90", "p99", "max"];
        let _ = writeln!(
            m,
            "| {} | `{}` | {} | {:.0} | {} | {} | {} | {} | {} |",
            d.case.id.trim_start_matches("noise_"),
            d.command,
            grouped(s["particles"].as_u64().unwrap_or(0)),
            s["wall_seconds"].as_f64().unwrap_or(f64::NAN),
            st(&cl["floor"], &q),
            st(&cl["middle"], &q),
            st(&cl["inner"], &q),
            st(&cl["all"], &["median", "p99", "max"]),
            st(&s["measured"]["exit_strain"]["all"], &["median"]),
        );
    }
    m
}

/// The continuum reference of `tools/ecap_fe` (its `reference.json`), read at build time.
const FE_REFERENCE: &str = include_str!("../../tools/ecap_fe/reference.json");

/// The continuum reference's entry for a die scene: the finest converged frictionless entry
/// of its case at Φ = 90°, sharp corners, with the scene's can (segal: `segal`; mg_bare, fe_can,
/// al_can: the perfectly plastic `*_pp` cases, 1 mm cans).
fn fe_entry(scene: &str) -> Option<Value> {
    let (case, can) = match scene {
        "segal" | "noise_1" | "noise_0.5" | "noise_0.25" => ("segal", 0.0),
        "mg_bare" => ("mg_bare_pp", 0.0),
        "fe_can" => ("fe_can_pp", 0.001),
        "al_can" => ("al_can_pp", 0.001),
        _ => return None,
    };
    let v: Value = serde_json::from_str(FE_REFERENCE).ok()?;
    let num = |e: &Value, k: &str| e[k].as_f64().unwrap_or(0.0);
    v["entries"]
        .as_array()?
        .iter()
        .filter(|e| {
            e["case"] == case
                && num(e, "phi_deg") == 90.0
                && num(e, "psi_arc_deg") == 0.0
                && num(e, "friction_tresca_m") == 0.0
                && (num(e, "can_thickness") - can).abs() < 1e-9
                && e["converged_overall"] == true
        })
        .max_by_key(|e| e["mesh"]["n_elements"].as_u64().unwrap_or(0))
        .cloned()
}

/// The main body of a die scene: the core of a canned billet, else the billet.
fn main_body(d: &Done) -> &'static str {
    if d.ls.scene.bodies.iter().any(|b| b.name == "core") {
        "core"
    } else {
        "billet"
    }
}

/// The shear plane's stress state of a run (`measured.shear_plane`), for the main body.
fn plane(d: &Done, key: &str) -> Option<f64> {
    f(
        &d.summary,
        &format!("measured.shear_plane.bodies.{}.{key}", main_body(d)),
    )
}

/// The confinement checks across runs (docs/physics.md §5.1): each canned core's σ_m on the
/// shear plane within 10 % of the exit block's force balance with the engine's own flow
/// stresses, and its σ₁/σ_eq at least 0.15 below the bare billet's (a continuum solution,
/// perfectly plastic: −0.26 for iron against −0.002 bare).
fn confinement_checks(done: &[Done]) -> Vec<Check> {
    let bare = done
        .iter()
        .find(|d| d.case.id == "mg_bare")
        .and_then(|d| plane(d, "s1_ratio"));
    let mut out = Vec::new();
    if let Some(d) = done.iter().find(|d| d.case.id == "mg_bare") {
        let eta = plane(d, "eta");
        let fe =
            fe_entry("mg_bare").and_then(|e| e["shear_plane"]["core"]["plastic"]["eta"].as_f64());
        out.push(Check {
            case: d.case.id,
            what: "bare Mg: shear-plane η against the continuum".into(),
            command: d.command.clone(),
            result: eta.map_or("–".into(), |v| format!("{v:+.3}").replace('-', "−")),
            reference: fe.map_or("–".into(), |v| {
                format!("tools/ecap_fe (perfectly plastic) {v:+.3}").replace('-', "−")
            }),
            bar: "±0.1".into(),
            pass: match (eta, fe) {
                (Some(a), Some(b)) => Some((a - b).abs() <= 0.1),
                _ => None,
            },
        });
    }
    for d in done
        .iter()
        .filter(|d| ["fe_can", "al_can"].contains(&d.case.id))
    {
        let ratio = plane(d, "sigma_m_over_balance");
        let bal = f(&d.summary, "measured.shear_plane.balance_sigma_m_pa");
        out.push(Check {
            case: d.case.id,
            what: format!(
                "{}: core's shear-plane σ_m against the force balance",
                d.case.id
            ),
            command: d.command.clone(),
            result: match (plane(d, "sigma_m_pa"), ratio) {
                (Some(sm), Some(r)) => {
                    format!("{:.1} MPa ({})", sm / 1e6, pct(r - 1.0)).replace('-', "−")
                }
                _ => "–".into(),
            },
            reference: bal.map_or("–".into(), |b| {
                format!("−Σ f_b σ_eq,b/√3 = {:.1} MPa", b / 1e6).replace('-', "−")
            }),
            bar: "10 %".into(),
            pass: Some(ratio.is_some_and(|r| (r - 1.0).abs() <= 0.10)),
        });
        let s1 = plane(d, "s1_ratio");
        out.push(Check {
            case: d.case.id,
            what: format!("{}: the can lowers the core's σ₁/σ_eq", d.case.id),
            command: d.command.clone(),
            result: s1.map_or("–".into(), |v| format!("{v:+.3}").replace('-', "−")),
            reference: bare.map_or("bare billet: not run".into(), |b| {
                format!(
                    "bare billet {b:+.3}; continuum (perfectly plastic): iron −0.26, bare −0.002"
                )
                .replace('-', "−")
            }),
            bar: "0.15 below the bare".into(),
            pass: match (s1, bare) {
                (Some(v), Some(b)) => Some(v <= b - 0.15),
                _ => None,
            },
        });
    }
    out
}

/// The shear plane's stress state of every die run: per run the main body's medians (means
/// over the window's samples), the force balance, and the can's own state.
fn confinement_table(done: &[Done]) -> String {
    let mut m = String::from(
        "| scene | body | σ_m (MPa) | η | σ₁/σ_eq | σ_eq (MPa) | particles on the plane | force balance σ_m (MPa) | σ_m / balance | can: σ_m (MPa), η, σ₁/σ_eq, σ_eq (MPa) | continuum (tools/ecap_fe): σ_m (MPa), η, σ₁/σ_eq |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let g =
        |d: &Done, b: &str, k: &str| f(&d.summary, &format!("measured.shear_plane.bodies.{b}.{k}"));
    for d in done
        .iter()
        .filter(|d| !d.summary["measured"]["shear_plane"].is_null())
    {
        let b = main_body(d);
        let mpa = |v: Option<f64>| {
            v.map_or("–".into(), |v| {
                format!("{:.1}", v / 1e6).replace('-', "−")
            })
        };
        let r3 = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:+.3}").replace('-', "−"));
        let can = if g(d, "can", "sigma_m_pa").is_some() {
            format!(
                "{}, {}, {}, {}",
                mpa(g(d, "can", "sigma_m_pa")),
                r3(g(d, "can", "eta")),
                r3(g(d, "can", "s1_ratio")),
                mpa(g(d, "can", "seq_pa"))
            )
        } else {
            "–".into()
        };
        let fe = fe_entry(d.case.id).map_or("–".into(), |e| {
            let p = &e["shear_plane"]["core"]["plastic"];
            format!(
                "{}, {}, {} ({} mesh)",
                mpa(p["sigma_m"].as_f64()),
                r3(p["eta"].as_f64()),
                r3(p["s1_over_seq"].as_f64()),
                e["mesh"]["mesh_name"].as_str().unwrap_or("?")
            )
        });
        let _ = writeln!(
            m,
            "| `{}` | {b} | {} | {} | {} | {} | {} | {} | {} | {can} | {fe} |",
            d.case.id,
            mpa(g(d, b, "sigma_m_pa")),
            r3(g(d, b, "eta")),
            r3(g(d, b, "s1_ratio")),
            mpa(g(d, b, "seq_pa")),
            g(d, b, "particles").map_or("–".into(), |v| format!("{v:.0}")),
            mpa(f(&d.summary, "measured.shear_plane.balance_sigma_m_pa")),
            g(d, b, "sigma_m_over_balance").map_or("–".into(), |v| format!("{v:.2}")),
        );
    }
    m
}

/// Runs `ecap-ecs validate`.
pub fn validate(a: ValidateArgs) -> anyhow::Result<ExitCode> {
    if let Some(n) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()?;
    }
    let known: Vec<&str> = CASES.iter().map(|c| c.id).collect();
    if let Some(bad) = a
        .only
        .iter()
        .find(|o| !known.iter().any(|k| only_matches(o, k)))
    {
        anyhow::bail!(
            "--only {bad}: no such case; allowed: {}, noise (all three)",
            known.join(", ")
        );
    }
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from(match (a.stress, a.quick) {
            (true, true) => "out/validate-stress-quick",
            (true, false) => "out/validate-stress",
            (false, true) => "out/validate-quick",
            (false, false) => "out/validate",
        })
    });
    // A quick or partial run does not overwrite the shipped report or the README's table.
    let partial = a.quick || !a.only.is_empty();
    let doc = a.doc.clone().unwrap_or_else(|| {
        if partial {
            out.join("verification.md")
        } else {
            PathBuf::from("docs/verification.md")
        }
    });
    if a.stress {
        return stress(&a, &out, &doc);
    }
    let started = std::time::Instant::now();
    let mut done = Vec::new();
    let cases: Vec<&'static Case> = CASES
        .iter()
        .filter(|c| a.only.is_empty() || a.only.iter().any(|o| only_matches(o, c.id)))
        .filter(|c| !a.quick || c.quick.is_some())
        .collect();
    for (k, c) in cases.iter().enumerate() {
        let mut ov: Vec<(String, String)> = super::LEAN_OUTPUTS
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let quick = if a.quick { c.quick.unwrap_or(&[]) } else { &[] };
        let set: Vec<(String, String)> = c
            .sets
            .iter()
            .chain(quick)
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        ov.extend(set.iter().cloned());
        let (file, text) = crate::shipped::find(c.scene).expect("a shipped scene");
        let ls = scene::load_str(text, file, &ov)?;
        let name = file.rsplit('/').next().unwrap_or(file);
        let command = std::iter::once(format!("ecap-ecs scene {name}"))
            .chain(set.iter().map(|(k, v)| format!("--set {k}={v}")))
            .collect::<Vec<_>>()
            .join(" ");
        if !a.quiet {
            eprintln!("[{}/{}] {command}", k + 1, cases.len());
        }
        let dir = out.join(c.id);
        let mut sim = Simulation::new(ls.clone());
        let rep = run(
            &mut sim,
            &RunOptions {
                out: Some(dir.clone()),
                progress: !a.quiet,
                ..Default::default()
            },
        )?;
        done.push(Done {
            case: c,
            ls,
            summary: rep.summary,
            dir,
            command,
        });
    }
    let mut cs: Vec<Check> = done.iter().flat_map(checks).collect();
    cs.extend(confinement_checks(&done));
    // Figures beside the report: docs/verification/<case>_<field>.png.
    let stem = doc
        .file_stem()
        .map_or("verification".into(), |s| s.to_string_lossy().to_string());
    let fig_dir = doc.parent().unwrap_or(Path::new(".")).join(&stem);
    let mut figs = String::new();
    for d in &done {
        if d.case.maps.is_empty() {
            continue;
        }
        let rd = RunDir::open(&d.dir)?;
        let last = rd.frame_file(None)?.number;
        let mut links = Vec::new();
        for field in d.case.maps {
            let tmp = d.dir.join("maps");
            let files = maps::render_frames(
                &rd,
                field,
                &[last],
                &maps::MapOptions::default(),
                Some(&tmp),
            )?;
            let to = fig_dir.join(format!("{}_{field}.png", d.case.id));
            std::fs::create_dir_all(&fig_dir)
                .with_context(|| format!("cannot create {}", fig_dir.display()))?;
            std::fs::copy(&files[0], &to)
                .with_context(|| format!("cannot write {}", to.display()))?;
            links.push(format!(
                "![{} {field}]({stem}/{}_{field}.png)",
                d.case.id, d.case.id
            ));
        }
        let _ = writeln!(
            figs,
            "`{}`, last frame:\n\n{}\n",
            d.case.id,
            links.join("\n")
        );
    }
    let mode = if a.quick {
        "**Quick run** (`ecap-ecs validate --quick`): the die scenes at dx = 1 mm, the plate at \
         H/dx = 10 to t = 0.3 s; coarse figures, not the verification of the shipped scenes."
            .to_string()
    } else {
        "Full run (`ecap-ecs validate`): every scene as shipped.".to_string()
    };
    let passed = cs.iter().filter(|c| c.pass == Some(true)).count();
    let header = format!(
        "{mode} {} of {} checks pass; {} runs, {:.0} s wall, {} worker thread(s), ecap-ecs {}.",
        passed,
        cs.len(),
        done.len(),
        started.elapsed().as_secs_f64(),
        rayon::current_num_threads(),
        env!("CARGO_PKG_VERSION")
    );
    let text = TEMPLATE
        .replace("{{header}}", &header)
        .replace("{{summary}}", summary_table(&cs).trim_end())
        .replace("{{closed_form}}", closed_form_table(&cs).trim_end())
        .replace("{{ecap}}", ecap_table(&done).trim_end())
        .replace("{{noise}}", noise_table(&done).trim_end())
        .replace("{{confinement}}", confinement_table(&done).trim_end())
        .replace("{{figures}}", figs.trim_end())
        .replace(
            "{{stress}}",
            &stress_part(&doc).unwrap_or_else(|| NOT_RUN.to_string()),
        );
    if let Some(p) = doc.parent()
        && !p.as_os_str().is_empty()
    {
        std::fs::create_dir_all(p).with_context(|| format!("cannot create {}", p.display()))?;
    }
    std::fs::write(&doc, text).with_context(|| format!("cannot write {}", doc.display()))?;
    println!("{}", doc.display());
    // The README's summary table.
    let readme = a
        .readme
        .clone()
        .or_else(|| (!partial).then(|| PathBuf::from("README.md")));
    if let Some(r) = readme
        && let Ok(old) = std::fs::read_to_string(&r)
    {
        let (open, close) = ("<!-- validate -->", "<!-- /validate -->");
        match (old.find(open), old.find(close)) {
            (Some(i), Some(j)) if i < j => {
                // The README keeps the noise floor at the paper's dx only.
                let short: Vec<Check> = cs
                    .iter()
                    .filter(|c| !c.case.starts_with("noise_") || c.case == "noise_0.25")
                    .cloned()
                    .collect();
                let new = format!(
                    "{}{open}\n{}{}",
                    &old[..i],
                    summary_table(&short),
                    &old[j..]
                );
                std::fs::write(&r, new).with_context(|| format!("cannot write {}", r.display()))?;
                println!("{}", r.display());
            }
            _ if a.readme.is_some() => anyhow::bail!(
                "{}: no `{open}` … `{close}` block for the summary table",
                r.display()
            ),
            _ => {}
        }
    }
    // A miss is a result, not a failure of the command: the report says which.
    eprintln!("{passed} of {} checks pass", cs.len());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The continuum reference is strict JSON (serde_json refuses NaN and Infinity) and holds
    /// a converged frictionless entry for every die scene that validate compares, each
    /// reproducing its closed form: Segal's σ_m = −k within 5 %, the bare billet's
    /// η = −1/√3 within 0.05 and the iron can's section-mean σ_m within 10 % of the balance.
    #[test]
    fn continuum_reference_has_every_die_case_and_its_closed_forms() {
        for scene in ["segal", "mg_bare", "fe_can", "al_can"] {
            assert!(fe_entry(scene).is_some(), "{scene}: no entry");
        }
        let s = fe_entry("segal").unwrap();
        let k = 45.0e6 / 3f64.sqrt();
        let sm = s["shear_plane"]["core"]["plastic"]["sigma_m"]
            .as_f64()
            .unwrap();
        assert!((sm + k).abs() / k < 0.05, "segal σ_m {sm}");
        let b = fe_entry("mg_bare").unwrap();
        let eta = b["shear_plane"]["core"]["plastic"]["eta"].as_f64().unwrap();
        assert!((eta + 1.0 / 3f64.sqrt()).abs() < 0.05, "bare η {eta}");
        let fe = fe_entry("fe_can").unwrap();
        let bal = fe["force_balance_sigma_m"].as_f64().unwrap();
        let line = &fe["shear_plane_line"];
        let mean = line["sigma_m_line_mean"].as_f64().unwrap_or(f64::NAN);
        assert!(
            (mean - bal).abs() / bal.abs() < 0.10,
            "section mean {mean} against {bal}"
        );
    }
}
