//! The files of a run's output directory, opened and written: `frames/frame_NNNNN.parquet`,
//! `series.parquet`, `profile.parquet` (with `--profile`), `boundaries.parquet` and
//! `scene.json`. Every Parquet file is written whole and atomically
//! ([`crate::export::write_table`]), so a run stopped at any point leaves readable files.

use super::Simulation;
use crate::components::BoundaryParticle;
use crate::export::{ColumnData, SeriesWriter, Table, write_table};
use crate::resources::{Bodies, Boundaries, MaterialTable, NeighborList, SimClock};
use crate::schedule::SystemTimes;
use crate::state::State;
use std::path::{Path, PathBuf};

/// The open outputs of a run (nothing open when the run writes nothing).
pub struct Outputs {
    /// `DIR/frames`.
    frames_dir: Option<PathBuf>,
    /// `DIR/series.parquet`.
    series: Option<SeriesWriter>,
    /// `DIR/profile.parquet`: the cost over the run, one row per series row
    /// (docs/performance.md).
    timeline: Option<SeriesWriter>,
    /// Frames written so far (the number of the next one).
    pub frames: usize,
}

/// The columns of `profile.parquet` before the per-system times.
const TIMELINE_COLUMNS: [(&str, &str); 6] = [
    ("step", "1"),
    ("time", "s"),
    ("wall", "s"),
    ("list_builds", "1"),
    ("pairs", "1"),
    ("valid", "1"),
];

fn refs(cols: &[(String, String)]) -> Vec<(&str, &str)> {
    cols.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect()
}

impl Outputs {
    /// Opens the outputs under `out` (`None`: none): creates `frames/`, starts the series
    /// with columns `cols` (and the profile where the world is timed), writes
    /// `boundaries.parquet` and `scene.json`. A run that continues another from a checkpoint
    /// (`continued`: the series rows it had written) keeps the first two files as the
    /// first run wrote them and starts the series with those rows.
    pub fn open(
        sim: &mut Simulation,
        out: Option<&Path>,
        cols: &[(String, String)],
        continued: Option<&[Vec<f64>]>,
    ) -> anyhow::Result<Self> {
        let Some(o) = out else {
            return Ok(Self {
                frames_dir: None,
                series: None,
                timeline: None,
                frames: 0,
            });
        };
        let frames_dir = o.join("frames");
        std::fs::create_dir_all(&frames_dir).map_err(|e| {
            anyhow::anyhow!(
                "cannot create output directory {}: {e}",
                frames_dir.display()
            )
        })?;
        let meta = vec![("scene".into(), sim.scene.scene.name.clone())];
        let series = SeriesWriter::create_with_rows(
            &o.join("series.parquet"),
            &refs(cols),
            meta.clone(),
            continued.unwrap_or_default(),
        )?;
        if continued.is_none() {
            write_boundaries(sim, &o.join("boundaries.parquet"))?;
            crate::render::write_scene_json(o, &sim.scene.scene)?;
        }
        let timeline = match sim.world.get_resource::<SystemTimes>() {
            Some(times) => {
                let mut c: Vec<(String, String)> = TIMELINE_COLUMNS
                    .iter()
                    .map(|(a, b)| (a.to_string(), b.to_string()))
                    .collect();
                c.extend(
                    times
                        .names
                        .iter()
                        .map(|n| (format!("{n}_s"), "s".to_string())),
                );
                Some(SeriesWriter::create(
                    &o.join("profile.parquet"),
                    &refs(&c),
                    meta,
                )?)
            }
            None => None,
        };
        Ok(Self {
            frames_dir: Some(frames_dir),
            series: Some(series),
            timeline,
            frames: 0,
        })
    }

    /// Whether frames are written.
    pub fn writes_frames(&self) -> bool {
        self.frames_dir.is_some()
    }

    /// Appends a series row (and, with `--profile`, a timeline row).
    pub fn push_sample(
        &mut self,
        sim: &Simulation,
        st: &State,
        row: &[f64],
        wall: f64,
    ) -> anyhow::Result<()> {
        if let Some(s) = self.series.as_mut() {
            s.push_row(row)?;
        }
        if let Some(tl) = self.timeline.as_mut() {
            let nl = sim.world.resource::<NeighborList>();
            let times = sim.world.resource::<SystemTimes>();
            let mut r = vec![
                sim.clock().step as f64,
                sim.clock().t,
                wall,
                nl.rebuilds as f64,
                nl.pairs.len() as f64,
                st.valid.iter().filter(|v| **v).count() as f64,
            ];
            r.extend(&times.seconds);
            tl.push_row(&r)?;
        }
        Ok(())
    }

    /// Writes the next frame and makes the series durable.
    pub fn write_frame(&mut self, sim: &Simulation, st: &State) -> anyhow::Result<()> {
        if let Some(d) = &self.frames_dir {
            let c = sim.world.resource::<SimClock>();
            write_table(
                &d.join(format!("frame_{:05}.parquet", self.frames)),
                &frame_table(st, sim, c.t, c.step),
            )?;
        }
        self.frames += 1;
        self.flush()
    }

    /// Makes the series and the timeline durable.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        if let Some(s) = self.series.as_mut() {
            s.flush()?;
        }
        if let Some(s) = self.timeline.as_mut() {
            s.flush()?;
        }
        Ok(())
    }

    /// The series rows so far.
    pub fn series_rows(&self) -> Vec<Vec<f64>> {
        let Some(s) = &self.series else {
            return Vec::new();
        };
        let cols: Vec<&[f64]> = s
            .table()
            .columns
            .iter()
            .map(|c| match &c.data {
                ColumnData::F64(v) => &v[..],
                _ => &[][..],
            })
            .collect();
        (0..s.rows())
            .map(|r| cols.iter().map(|c| c[r]).collect())
            .collect()
    }

    /// Flushes and closes the series and the timeline.
    pub fn finish(self) -> anyhow::Result<()> {
        if let Some(s) = self.series {
            s.finish()?;
        }
        if let Some(s) = self.timeline {
            s.finish()?;
        }
        Ok(())
    }
}

/// The particle state `st` as a frame table.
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

/// `boundaries.parquet`: every boundary particle's boundary, position and normal.
fn write_boundaries(sim: &mut Simulation, path: &Path) -> anyhow::Result<()> {
    let names = sim.world.resource::<Boundaries>().names();
    let mut q = sim.world.query::<&BoundaryParticle>();
    let ps: Vec<BoundaryParticle> = q.iter(&sim.world).copied().collect();
    let mut tb = Table::new();
    let f = |v: &dyn Fn(&BoundaryParticle) -> f64| ColumnData::F64(ps.iter().map(v).collect());
    tb.push(
        "boundary",
        "1",
        ColumnData::Str(
            ps.iter()
                .map(|p| names[p.boundary as usize].clone())
                .collect(),
        ),
    );
    tb.push("x", "m", f(&|p| p.x.x));
    tb.push("y", "m", f(&|p| p.x.y));
    tb.push("nx", "1", f(&|p| p.normal.x));
    tb.push("ny", "1", f(&|p| p.normal.y));
    write_table(path, &tb)?;
    Ok(())
}
