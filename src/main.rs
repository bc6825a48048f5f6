//! `ecap-ecs`: command-line front end.

use clap::{Parser, Subcommand};
use ecap_ecs::run::{RunOptions, Simulation, run};
use ecap_ecs::scene;
use serde_json::Value;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "ecap-ecs",
    version,
    about = "SPH simulation of equal-channel angular pressing (ECAP), bare or canned"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scene file.
    Scene {
        /// Scene file (RON).
        file: PathBuf,
        /// Output directory (default: out/<scene name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Stop after N steps.
        #[arg(long)]
        steps: Option<u64>,
        /// Stop at simulated time T (s).
        #[arg(long)]
        until: Option<f64>,
        /// Override a scene value: --set numerics.dx=0.0005 (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Time every system; print the shares and write `system_seconds` to summary.json.
        #[arg(long)]
        profile: bool,
    },
    /// Print the systems a scene will run, in order, and why each optional one is on.
    Schedule {
        /// Scene file (RON).
        file: PathBuf,
        /// Override a scene value (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
    },
    /// List the shipped material library.
    Materials,
    /// List the scenes shipped inside the binary.
    Scenes,
}

/// Reads a scene: an existing file, or else the shipped scene of that name (a directory of
/// the same name, such as the output of an earlier `--out fe_can`, is not a scene file).
fn load(file: &PathBuf, set: &[String]) -> anyhow::Result<scene::LoadedScene> {
    let overrides = set
        .iter()
        .map(|s| scene::parse_override(s))
        .collect::<Result<Vec<_>, _>>()?;
    let name = file.display().to_string();
    let text = if file.is_file() {
        std::fs::read_to_string(file).map_err(|e| scene::SceneError::Io {
            file: name.clone(),
            message: e.to_string(),
        })?
    } else if let Some((_, text)) = ecap_ecs::shipped::find(&name) {
        text.to_string()
    } else {
        let known: Vec<&str> = ecap_ecs::shipped::SCENES.iter().map(|s| s.0).collect();
        anyhow::bail!(
            "{name}: no such file, and no shipped scene of that name (shipped: {known:?})"
        );
    };
    Ok(scene::load_str(&text, &name, &overrides)?)
}

fn main() -> ExitCode {
    match real_main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn real_main() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Scene {
            file,
            out,
            steps,
            until,
            set,
            quiet,
            threads,
            profile,
        } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build_global()?;
            }
            let ls = load(&file, &set)?;
            let out = out.unwrap_or_else(|| PathBuf::from("out").join(&ls.scene.name));
            let mut sim = Simulation::builder(ls).profile(profile).build();
            // Ctrl-C or SIGTERM stops the run cleanly after the current step.
            let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let f = flag.clone();
            ctrlc::set_handler(move || f.store(true, std::sync::atomic::Ordering::Relaxed))?;
            let opts = RunOptions {
                out: Some(out.clone()),
                steps,
                until,
                progress: !quiet,
                interrupt: Some(flag.clone()),
            };
            let report = run(&mut sim, &opts)?;
            let s = &report.summary;
            if !quiet {
                eprintln!(
                    "{}: {} particles, {} steps, t = {:.4e} s, {:.1} s wall, {:.3e} particle-steps/s",
                    s["scene"].as_str().unwrap_or(""),
                    s["particles"],
                    s["steps"],
                    s["final_time"].as_f64().unwrap_or(0.0),
                    s["wall_seconds"].as_f64().unwrap_or(0.0),
                    s["particle_steps_per_second"].as_f64().unwrap_or(0.0)
                );
                eprintln!("measured: {}", s["measured"]);
                eprintln!("outputs in {}", out.display());
            }
            if let Some(Value::Object(m)) = s.get("system_seconds") {
                let total: f64 = m.values().filter_map(|v| v.as_f64()).sum();
                eprintln!("system time shares ({total:.2} s in systems):");
                for (name, v) in m {
                    let v = v.as_f64().unwrap_or(0.0);
                    eprintln!(
                        "  {name:<16} {v:>9.3} s {:>6.1} %",
                        100.0 * v / total.max(1e-300)
                    );
                }
            }
            if flag.load(std::sync::atomic::Ordering::Relaxed) {
                eprintln!(
                    "interrupted: outputs written so far are in {}",
                    out.display()
                );
                return Ok(ExitCode::from(130));
            }
            if let Some(f) = report.failure {
                eprintln!("error: run stopped: {f}");
                eprintln!("outputs written so far are in {}", out.display());
                return Ok(ExitCode::from(1));
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Schedule { file, set } => {
            let ls = load(&file, &set)?;
            let plan = ecap_ecs::schedule::plan(&ls);
            print!("{}", plan.describe());
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Scenes => {
            for (f, text) in ecap_ecs::shipped::SCENES {
                let desc = scene::load_str(text, f, &[])
                    .map(|l| l.scene.description)
                    .unwrap_or_default();
                println!("{f:<38} {desc}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Materials => {
            for (name, spec) in ecap_ecs::materials::library() {
                println!("{name}\n    {}", spec.source);
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
