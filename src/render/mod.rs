//! What users look at: field maps, curves and animations (PNG/GIF), made from the files a run
//! wrote (`frames/`, `series.parquet`, `summary.json`, `boundaries.parquet`, `scene.json`), so
//! that they work on any output directory after the fact.
//!
//! * [`maps`]: particles coloured by a frame column, the die walls and the punch, a colour bar.
//! * [`curves`]: strain and damage at the probes P1–P9, punch force against stroke, energies
//!   against time, for one run or several on the same axes.
//! * [`anim`]: a field over the stroke as a GIF.
//!
//! Nothing here runs while the simulation steps: [`after_run`] renders what the scene's
//! `output` asks for once the run has written its last frame.

pub mod anim;
pub mod colormap;
pub mod curves;
pub mod maps;

use crate::export::{ColumnData, Table, read_table};
use crate::scene::{MapFrames, OutputSpec, Scene};
use anyhow::{Context, bail};
use glam::DVec2;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The frame columns and derived fields a map can show: (name, unit as written, what it is).
/// `speed` is derived (|v|); the rest are the columns of `frames/frame_NNNNN.parquet`.
pub const MAP_FIELDS: &[(&str, &str, &str)] = &[
    ("id", "1", "particle id"),
    ("body", "", "body"),
    ("material", "", "material"),
    ("x", "m", "position x"),
    ("y", "m", "position y"),
    ("vx", "m/s", "velocity vₓ"),
    ("vy", "m/s", "velocity v_y"),
    ("speed", "m/s", "speed |v|"),
    ("rho", "kg/m^3", "density ρ"),
    ("pressure", "Pa", "pressure P"),
    ("sxx", "Pa", "stress σ_xx"),
    ("syy", "Pa", "stress σ_yy"),
    ("szz", "Pa", "stress σ_zz"),
    ("sxy", "Pa", "stress σ_xy"),
    ("tau_xx", "Pa", "deviatoric stress τ_xx"),
    ("tau_yy", "Pa", "deviatoric stress τ_yy"),
    ("tau_zz", "Pa", "deviatoric stress τ_zz"),
    ("tau_xy", "Pa", "deviatoric stress τ_xy"),
    ("seq", "Pa", "von Mises stress σ_eq"),
    ("eq_strain", "1", "equivalent plastic strain ε_p"),
    ("damage", "1", "damage D"),
    ("energy", "J/kg", "specific internal energy e"),
    ("valid", "", "valid (false: failed)"),
    ("debris_r0", "m", "debris contact distance r₀"),
];

/// Names of [`MAP_FIELDS`], for messages.
pub fn map_field_names() -> Vec<&'static str> {
    MAP_FIELDS.iter().map(|f| f.0).collect()
}

/// One frame file of a run.
#[derive(Clone, Debug)]
pub struct FrameFile {
    /// The frame number N of `frame_NNNNN.parquet`.
    pub number: usize,
    /// Its path.
    pub path: PathBuf,
}

/// A frame read back: the table and its metadata.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The frame number.
    pub number: usize,
    /// Simulated time, s (schema metadata `time_s`).
    pub time: f64,
    /// Step (schema metadata `step`).
    pub step: u64,
    /// Scene name (schema metadata `scene`).
    pub scene: String,
    /// The columns.
    pub table: Table,
}

impl Frame {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.table.rows()
    }

    /// Whether the frame has no particles.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Positions (m).
    pub fn positions(&self) -> anyhow::Result<Vec<DVec2>> {
        let x = self.f64_col("x")?;
        let y = self.f64_col("y")?;
        Ok(x.iter().zip(y).map(|(a, b)| DVec2::new(*a, *b)).collect())
    }

    /// The `valid` column (all true when absent).
    pub fn valid(&self) -> Vec<bool> {
        match self.table.column("valid").map(|c| &c.data) {
            Some(ColumnData::Bool(v)) => v.clone(),
            _ => vec![true; self.len()],
        }
    }

    fn f64_col(&self, name: &str) -> anyhow::Result<&[f64]> {
        self.table
            .f64(name)
            .with_context(|| format!("frame {}: no Float64 column `{name}`", self.number))
    }
}

/// An output directory of a run, opened for reading.
#[derive(Clone, Debug)]
pub struct RunDir {
    /// The directory.
    pub path: PathBuf,
    /// Its frames, by number.
    pub frames: Vec<FrameFile>,
}

impl RunDir {
    /// Opens an output directory; says what is missing when it is not one.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        if !path.exists() {
            bail!("{}: no such directory", path.display());
        }
        if !path.is_dir() {
            bail!(
                "{}: not a directory (expected a run's output directory)",
                path.display()
            );
        }
        let fdir = path.join("frames");
        let mut frames = Vec::new();
        if fdir.is_dir() {
            let rd = std::fs::read_dir(&fdir)
                .with_context(|| format!("cannot read {}", fdir.display()))?;
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().to_string();
                if let Some(n) = name
                    .strip_prefix("frame_")
                    .and_then(|s| s.strip_suffix(".parquet"))
                    .and_then(|s| s.parse::<usize>().ok())
                {
                    frames.push(FrameFile {
                        number: n,
                        path: e.path(),
                    });
                }
            }
        }
        frames.sort_by_key(|f| f.number);
        let has_any = !frames.is_empty()
            || path.join("series.parquet").is_file()
            || path.join("summary.json").is_file();
        if !has_any {
            bail!(
                "{}: not an ecap-ecs output directory: it has no frames/frame_NNNNN.parquet, no series.parquet and no summary.json (make one with `ecap-ecs scene FILE --out {}`)",
                path.display(),
                path.display()
            );
        }
        Ok(RunDir {
            path: path.to_path_buf(),
            frames,
        })
    }

    /// A label for legends: the directory's name.
    pub fn label(&self) -> String {
        self.path
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_else(|| self.path.display().to_string())
    }

    /// The frame of number `n` (`None`: the last).
    pub fn frame_file(&self, n: Option<usize>) -> anyhow::Result<&FrameFile> {
        if self.frames.is_empty() {
            bail!(
                "{}: no frames (frames/frame_NNNNN.parquet): the run wrote none yet",
                self.path.display()
            );
        }
        match n {
            None => Ok(self.frames.last().expect("not empty")),
            Some(n) => self.frames.iter().find(|f| f.number == n).with_context(|| {
                format!(
                    "{}: no frame {n}; the run has frames {}",
                    self.path.display(),
                    frame_ranges(&self.frames)
                )
            }),
        }
    }

    /// Reads a frame.
    pub fn read_frame(&self, f: &FrameFile) -> anyhow::Result<Frame> {
        let table = read_table(&f.path)?;
        let meta = |k: &str| {
            table
                .metadata
                .iter()
                .find(|(a, _)| a == k)
                .map(|(_, v)| v.clone())
        };
        let time = meta("time_s")
            .and_then(|s| s.parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        let step = meta("step").and_then(|s| s.parse().ok()).unwrap_or(0);
        let scene = meta("scene").unwrap_or_default();
        for c in ["x", "y"] {
            if table.f64(c).is_none() {
                bail!(
                    "{}: no Float64 column `{c}`: not a particle frame",
                    f.path.display()
                );
            }
        }
        Ok(Frame {
            number: f.number,
            time,
            step,
            scene,
            table,
        })
    }

    /// The time series, if the run wrote one.
    pub fn series(&self) -> anyhow::Result<Option<Table>> {
        let p = self.path.join("series.parquet");
        if !p.is_file() {
            return Ok(None);
        }
        Ok(Some(read_table(&p)?))
    }

    /// `summary.json`, if written.
    pub fn summary(&self) -> anyhow::Result<Option<Value>> {
        let p = self.path.join("summary.json");
        if !p.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&p).with_context(|| format!("{}", p.display()))?;
        let v = serde_json::from_str(&text).with_context(|| format!("{}", p.display()))?;
        Ok(Some(v))
    }

    /// The boundary particles (`boundaries.parquet`), if written.
    pub fn boundaries(&self) -> Option<Table> {
        read_table(&self.path.join("boundaries.parquet")).ok()
    }

    /// The scene the run was made from (`scene.json`), if written.
    pub fn scene(&self) -> Option<Value> {
        let text = std::fs::read_to_string(self.path.join("scene.json")).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// The die, rebuilt from `scene.json` (`None` without one, or without a die).
    pub fn die(&self) -> Option<crate::die::DieGeometry> {
        let sc = self.scene()?;
        let spec: crate::die::DieSpec = serde_json::from_value(sc.get("die")?.clone()).ok()?;
        let dx = sc.get("numerics")?.get("dx")?.as_f64()?;
        crate::die::build_die(&spec, dx).ok()
    }

    /// The particle spacing `numerics.dx` from `scene.json`.
    pub fn dx(&self) -> Option<f64> {
        self.scene()?.get("numerics")?.get("dx")?.as_f64()
    }
}

/// "0–12" or "0, 2, 5".
fn frame_ranges(frames: &[FrameFile]) -> String {
    let nums: Vec<usize> = frames.iter().map(|f| f.number).collect();
    let contiguous = nums.windows(2).all(|w| w[1] == w[0] + 1);
    match (nums.first(), nums.last()) {
        (Some(a), Some(b)) if contiguous => format!("{a}–{b}"),
        _ => nums
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// How a field is coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldKind {
    /// Low to high (turbo).
    Sequential,
    /// Around zero (cool–warm), symmetric range.
    Diverging,
    /// Named classes (body, material, valid).
    Categorical,
}

/// A field's values on a frame, in display units.
#[derive(Clone, Debug)]
pub struct FieldData {
    /// The field's name (a column or `speed`).
    pub name: String,
    /// What it is, for titles.
    pub label: String,
    /// Display unit (Pa shown as MPa, m as mm, J/kg as kJ/kg; "–" for dimensionless).
    pub unit: String,
    /// Numeric values in the display unit (for categorical fields: the class index).
    pub values: Vec<f64>,
    /// Class names of a categorical field.
    pub classes: Vec<String>,
    /// How to colour it.
    pub kind: FieldKind,
}

/// The allowed field names of a frame: its columns plus `speed`.
pub fn allowed_fields(frame: &Frame) -> Vec<String> {
    let mut v: Vec<String> = frame.table.columns.iter().map(|c| c.name.clone()).collect();
    if frame.table.f64("vx").is_some() && frame.table.f64("vy").is_some() {
        v.push("speed".into());
    }
    v
}

/// Checks a field name against a frame; the error lists the allowed ones.
pub fn check_field(frame: &Frame, name: &str) -> anyhow::Result<()> {
    let allowed = allowed_fields(frame);
    if allowed.iter().any(|a| a == name) {
        Ok(())
    } else {
        bail!(
            "unknown field `{name}`: a frame has the columns {} (and `speed` = |v|)",
            allowed
                .iter()
                .filter(|a| *a != "speed")
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// A field's values on a frame, scaled to its display unit.
pub fn field_data(frame: &Frame, name: &str) -> anyhow::Result<FieldData> {
    check_field(frame, name)?;
    let known = MAP_FIELDS.iter().find(|f| f.0 == name);
    let label = known.map_or(name.to_string(), |f| f.2.to_string());
    let file_unit = if name == "speed" {
        "m/s".to_string()
    } else {
        frame
            .table
            .column(name)
            .map(|c| c.unit.clone())
            .unwrap_or_default()
    };
    let (unit, scale) = display_unit(&file_unit);
    let diverging = matches!(
        name,
        "pressure"
            | "sxx"
            | "syy"
            | "szz"
            | "sxy"
            | "tau_xx"
            | "tau_yy"
            | "tau_zz"
            | "tau_xy"
            | "vx"
            | "vy"
    );
    let kind = if diverging {
        FieldKind::Diverging
    } else {
        FieldKind::Sequential
    };
    let mk = |values: Vec<f64>, classes: Vec<String>, kind| FieldData {
        name: name.to_string(),
        label: label.clone(),
        unit: unit.clone(),
        values,
        classes,
        kind,
    };
    if name == "speed" {
        let vx = frame.f64_col("vx")?;
        let vy = frame.f64_col("vy")?;
        let v = vx
            .iter()
            .zip(vy)
            .map(|(a, b)| a.hypot(*b) * scale)
            .collect();
        return Ok(mk(v, vec![], kind));
    }
    let col = frame.table.column(name).context("checked")?;
    Ok(match &col.data {
        ColumnData::F64(v) => mk(v.iter().map(|x| x * scale).collect(), vec![], kind),
        ColumnData::U32(v) => mk(v.iter().map(|x| *x as f64).collect(), vec![], kind),
        ColumnData::U16(v) => mk(v.iter().map(|x| *x as f64).collect(), vec![], kind),
        ColumnData::Bool(v) => mk(
            v.iter().map(|b| if *b { 1.0 } else { 0.0 }).collect(),
            vec!["false".into(), "true".into()],
            FieldKind::Categorical,
        ),
        ColumnData::Str(v) => {
            let mut classes: Vec<String> = Vec::new();
            let codes = v
                .iter()
                .map(|s| match classes.iter().position(|c| c == s) {
                    Some(k) => k as f64,
                    None => {
                        classes.push(s.clone());
                        (classes.len() - 1) as f64
                    }
                })
                .collect();
            mk(codes, classes, FieldKind::Categorical)
        }
    })
}

/// The unit a field is shown in and the factor from the file's unit.
pub fn display_unit(unit: &str) -> (String, f64) {
    match unit {
        "Pa" => ("MPa".into(), 1e-6),
        "m" => ("mm".into(), 1e3),
        "J/kg" => ("kJ/kg".into(), 1e-3),
        "kg/m^3" => ("kg/m³".into(), 1.0),
        "1" => ("–".into(), 1.0),
        "" => ("".into(), 1.0),
        u => (u.into(), 1.0),
    }
}

/// The punch displacement (m) at time `t` from the series (`punch_displacement`), linearly
/// interpolated; `None` without a punch.
pub fn stroke_at(series: Option<&Table>, t: f64) -> Option<f64> {
    let s = series?;
    let time = s.f64("time")?;
    let d = s.f64("punch_displacement")?;
    if time.is_empty() || !t.is_finite() {
        return None;
    }
    let k = time.partition_point(|&x| x <= t);
    if k == 0 {
        return Some(d[0]);
    }
    if k >= time.len() {
        return d.last().copied();
    }
    let (t0, t1) = (time[k - 1], time[k]);
    let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    Some(d[k - 1] + f * (d[k] - d[k - 1]))
}

/// Writes the resolved scene (after `--set`) as `DIR/scene.json`: the renderers rebuild the
/// die from it and read `numerics.dx` and the probes.
pub fn write_scene_json(dir: &Path, scene: &Scene) -> anyhow::Result<()> {
    let p = dir.join("scene.json");
    let text = serde_json::to_string_pretty(scene)?;
    std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))
}

/// Renders what the scene's `output` asks for (maps, animations, curves, ParaView files)
/// from the files a run wrote in `dir`. Called by [`crate::run::run`] after the summary.
pub fn after_run(dir: &Path, out: &OutputSpec, verbose: bool) -> anyhow::Result<()> {
    if out.maps.is_empty() && out.animations.is_empty() && !out.curves && !out.vtk {
        return Ok(());
    }
    let rd = RunDir::open(dir)?;
    let t0 = std::time::Instant::now();
    let mut written: Vec<PathBuf> = Vec::new();
    if !out.maps.is_empty() && !rd.frames.is_empty() {
        let numbers: Vec<usize> = match &out.map_frames {
            MapFrames::Last => vec![rd.frame_file(None)?.number],
            MapFrames::All => rd.frames.iter().map(|f| f.number).collect(),
            MapFrames::Frames(v) => v
                .iter()
                .copied()
                .filter(|n| rd.frames.iter().any(|f| f.number == *n))
                .collect(),
        };
        let opts = maps::MapOptions {
            window: out.map_window.map(|w| [w.0, w.1, w.2, w.3]),
            ..Default::default()
        };
        for field in &out.maps {
            written.extend(maps::render_frames(&rd, field, &numbers, &opts, None)?);
        }
    }
    for field in &out.animations {
        let opts = maps::MapOptions {
            window: out.map_window.map(|w| [w.0, w.1, w.2, w.3]),
            width: 900,
            ..Default::default()
        };
        written.push(anim::render_gif(&rd, field, &opts, 5.0, None)?);
    }
    if out.curves {
        written.extend(curves::render_run_curves(&rd, None)?);
    }
    if out.vtk {
        written.extend(crate::vtk::export_dir(&rd, None)?);
    }
    if verbose {
        eprintln!(
            "rendered {} files from {} in {:.1} s",
            written.len(),
            dir.display(),
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
