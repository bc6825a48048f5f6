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
        /// Write a restart file, DIR/checkpoint.bin, every T simulated seconds.
        #[arg(long, value_name = "T")]
        checkpoint_every: Option<f64>,
        /// Continue the run in DIR from its last checkpoint, appending to its outputs (give
        /// the scene file and --set values it was started with; --steps and --until count
        /// from its start).
        #[arg(long, value_name = "DIR", conflicts_with = "out")]
        resume: Option<PathBuf>,
    },
    /// Print the systems a scene will run, in order, and why each optional one is on.
    Schedule {
        /// Scene file (RON).
        file: PathBuf,
        /// Override a scene value (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
    },
    /// Field maps (PNG) of a run's frames: particles coloured by a column, die and punch.
    Render {
        /// A run's output directory.
        dir: PathBuf,
        /// Frame column to show (repeatable): eq_strain, damage, pressure, seq, speed, body, ...
        #[arg(long, default_value = "eq_strain")]
        field: Vec<String>,
        /// Frame number (default: the last frame).
        #[arg(long, conflicts_with = "all")]
        frame: Option<usize>,
        /// Every frame, with one view and one colour range (numbered PNGs for a video).
        #[arg(long)]
        all: bool,
        /// Also an animated GIF over all frames (DIR/maps/<field>.gif).
        #[arg(long)]
        gif: bool,
        /// Zoom window x0,x1,y0,y1 in m (scene coordinates; the inner corner is the origin).
        #[arg(long, value_name = "x0,x1,y0,y1", allow_hyphen_values = true)]
        window: Option<String>,
        /// Colour range lo,hi in the field's display unit (MPa for stresses).
        #[arg(long, value_name = "lo,hi", allow_hyphen_values = true)]
        range: Option<String>,
        /// Colour map: turbo, viridis, coolwarm, gray (default: turbo, coolwarm for signed fields).
        #[arg(long)]
        cmap: Option<String>,
        /// Image size WxH in px (default: 1200 wide, height from the view).
        #[arg(long, value_name = "WxH")]
        size: Option<String>,
        /// Output directory (default: DIR/maps).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Curves (PNG) of a run: strain and damage at the probes, punch force, energies.
    Curves {
        /// A run's output directory.
        dir: PathBuf,
        /// Output directory (default: DIR/curves).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Several runs' curves on the same axes (e.g. the two can materials, as Fig. 18).
    Compare {
        /// Output directories of the runs.
        #[arg(required = true, num_args = 2..)]
        dirs: Vec<PathBuf>,
        /// Output directory (default: ./compare).
        #[arg(long, default_value = "compare")]
        out: PathBuf,
    },
    /// ParaView files of a run: DIR/vtk/frames.pvd and a .vtp per frame.
    ExportVtk {
        /// A run's output directory.
        dir: PathBuf,
        /// Output directory (default: DIR/vtk).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run a study: variants of a scene, their errors against a reference and wall times.
    Study(ecap_ecs::study::cli::StudyArgs),
    /// Run the verification cases and the paper's scenes; write docs/verification.md.
    Validate(ecap_ecs::study::validate::ValidateArgs),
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

/// `n` comma-separated finite numbers, or an error naming the option and the form.
fn numbers(s: &str, n: usize, opt: &str, form: &str) -> anyhow::Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("{opt} {s}: {e}; expected {form}"))?;
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        anyhow::bail!("{opt} {s}: expected {n} finite numbers: {form}");
    }
    Ok(v)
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
            checkpoint_every,
            resume,
        } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build_global()?;
            }
            let ls = load(&file, &set)?;
            let out = resume
                .clone()
                .or(out)
                .unwrap_or_else(|| PathBuf::from("out").join(&ls.scene.name));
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
                checkpoint_every,
                resume: resume.is_some(),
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
        Cmd::Render {
            dir,
            field,
            frame,
            all,
            gif,
            window,
            range,
            cmap,
            size,
            out,
        } => {
            use ecap_ecs::render::{
                RunDir, anim,
                colormap::{COLOR_MAPS, ColorMap},
                maps,
            };
            let rd = RunDir::open(&dir)?;
            let mut opts = maps::MapOptions::default();
            if let Some(w) = window {
                let v = numbers(&w, 4, "--window", "x0,x1,y0,y1 in m")?;
                if !(v[0] < v[1] && v[2] < v[3]) {
                    anyhow::bail!("--window {w}: need x0 < x1 and y0 < y1 (x0,x1,y0,y1 in m)");
                }
                opts.window = Some([v[0], v[1], v[2], v[3]]);
            }
            if let Some(r) = range {
                let v = numbers(&r, 2, "--range", "lo,hi")?;
                if v[0] >= v[1] {
                    anyhow::bail!("--range {r}: need lo < hi");
                }
                opts.range = Some((v[0], v[1]));
            }
            if let Some(c) = cmap {
                opts.cmap = Some(ColorMap::parse(&c).ok_or_else(|| {
                    anyhow::anyhow!(
                        "--cmap {c}: unknown colour map; allowed: {}",
                        COLOR_MAPS.join(", ")
                    )
                })?);
            }
            if let Some(sz) = size {
                let (w, h) = sz
                    .split_once(['x', 'X'])
                    .and_then(|(a, b)| {
                        Some((a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?))
                    })
                    .filter(|(w, h)| (400..=8000).contains(w) && (300..=8000).contains(h))
                    .ok_or_else(|| {
                        anyhow::anyhow!(
                            "--size {sz}: expected WxH in px, 400–8000 by 300–8000, e.g. 1600x1000"
                        )
                    })?;
                opts.width = w;
                opts.height = Some(h);
            }
            // Check every field on the chosen frame first: a bad name renders nothing.
            let first = rd.read_frame(rd.frame_file(frame)?)?;
            for f in &field {
                ecap_ecs::render::check_field(&first, f)?;
            }
            let numbers: Vec<usize> = if all {
                rd.frames.iter().map(|f| f.number).collect()
            } else {
                vec![first.number]
            };
            for f in &field {
                let files = maps::render_frames(&rd, f, &numbers, &opts, out.as_deref())?;
                for p in &files {
                    println!("{}", p.display());
                }
                if gif {
                    let path = out.as_ref().map(|o| o.join(format!("{f}.gif")));
                    let p = anim::render_gif(&rd, f, &opts, 5.0, path.as_deref())?;
                    println!("{}", p.display());
                }
            }
            if all {
                let o = out.clone().unwrap_or_else(|| dir.join("maps"));
                eprintln!(
                    "a video from the numbered PNGs: ffmpeg -framerate 5 -pattern_type glob -i '{}/{}_*.png' -pix_fmt yuv420p -vf 'pad=ceil(iw/2)*2:ceil(ih/2)*2' {}.mp4",
                    o.display(),
                    field[0],
                    field[0]
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Curves { dir, out } => {
            let rd = ecap_ecs::render::RunDir::open(&dir)?;
            for p in ecap_ecs::render::curves::render_run_curves(&rd, out.as_deref())? {
                println!("{}", p.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Compare { dirs, out } => {
            let rds = dirs
                .iter()
                .map(|d| ecap_ecs::render::RunDir::open(d))
                .collect::<anyhow::Result<Vec<_>>>()?;
            for p in ecap_ecs::render::curves::compare(&rds, &out)? {
                println!("{}", p.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::ExportVtk { dir, out } => {
            let rd = ecap_ecs::render::RunDir::open(&dir)?;
            let files = ecap_ecs::vtk::export_dir(&rd, out.as_deref())?;
            let pvd = files
                .iter()
                .find(|p| p.extension().is_some_and(|e| e == "pvd"));
            eprintln!(
                "{} files; open {} in ParaView",
                files.len(),
                pvd.map_or(String::new(), |p| p.display().to_string())
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Study(a) => ecap_ecs::study::cli::study(a),
        Cmd::Validate(a) => ecap_ecs::study::validate::validate(a),
        Cmd::Materials => {
            for (name, spec) in ecap_ecs::materials::library() {
                println!("{name}\n    {}", spec.source);
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
