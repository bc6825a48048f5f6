//! Curves: equivalent strain and damage at the probes P1–P9 (as the paper's Figs. 17–18), the
//! punch force against the stroke, and the energies against time; for one run
//! (`DIR/curves/`) or several on the same axes (`ecap-ecs compare`).

use super::RunDir;
use super::colormap::{CATEGORICAL, axis_label};
use super::maps::{ensure_fonts, write_png};
use anyhow::{Context, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// What the curves of one run are made of.
#[derive(Clone, Debug, Default)]
pub struct RunCurves {
    /// Legend label (the directory's name).
    pub label: String,
    /// Probes: name, eq_strain, damage (`None`: the probe had no particle).
    pub probes: Vec<(String, Option<f64>, Option<f64>)>,
    /// Series time (s).
    pub time: Vec<f64>,
    /// Punch displacement (m), if there is a punch.
    pub stroke: Option<Vec<f64>>,
    /// Punch force against its motion (N/m), if there is a punch.
    pub force: Option<Vec<f64>>,
    /// Kinetic, internal and elastic energy (J/m).
    pub ke: Vec<f64>,
    /// Internal energy (J/m).
    pub ie: Vec<f64>,
    /// Elastic energy (J/m), if in the series.
    pub el: Option<Vec<f64>>,
}

/// Reads the curves of a run from its summary and series.
pub fn load(rd: &RunDir) -> anyhow::Result<RunCurves> {
    let mut c = RunCurves {
        label: rd.label(),
        ..Default::default()
    };
    if let Some(s) = rd.summary()?
        && let Some(list) = s.get("probes").and_then(|p| p.as_array())
    {
        for p in list {
            c.probes.push((
                p.get("name")
                    .and_then(|v| v.as_str())
                    .unwrap_or("?")
                    .to_string(),
                p.get("eq_strain").and_then(|v| v.as_f64()),
                p.get("damage").and_then(|v| v.as_f64()),
            ));
        }
    }
    if let Some(t) = rd.series()? {
        let col = |n: &str| t.f64(n).map(|v| v.to_vec());
        c.time = col("time").unwrap_or_default();
        c.ke = col("kinetic_energy").unwrap_or_default();
        c.ie = col("internal_energy").unwrap_or_default();
        c.el = col("elastic_energy");
        c.stroke = col("punch_displacement");
        // The force of the material on the punch against the punch's motion (−y in a die).
        c.force = col("punch_fy");
    }
    if c.probes.is_empty() && c.time.is_empty() {
        bail!(
            "{}: nothing to plot: no probes in summary.json and no series.parquet",
            rd.path.display()
        );
    }
    Ok(c)
}

/// Writes `probes.png`, `punch_force.png` and `energies.png` of one run into `out` (default
/// `DIR/curves`).
pub fn render_run_curves(rd: &RunDir, out: Option<&Path>) -> anyhow::Result<Vec<PathBuf>> {
    let out = out.map_or_else(|| rd.path.join("curves"), Path::to_path_buf);
    write_curves(&[load(rd)?], &out)
}

/// Puts several runs on the same axes in `out`.
pub fn compare(rds: &[RunDir], out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut runs = rds.iter().map(load).collect::<anyhow::Result<Vec<_>>>()?;
    // Two directories of the same name (a/fe_can, b/fe_can): the full paths instead.
    let names: std::collections::BTreeSet<&str> = runs.iter().map(|r| r.label.as_str()).collect();
    if names.len() < runs.len() {
        for (r, d) in runs.iter_mut().zip(rds) {
            r.label = d.path.display().to_string();
        }
    }
    write_curves(&runs, out)
}

struct Line {
    label: String,
    colour: RGBColor,
    pts: Vec<(f64, f64)>,
    markers: bool,
}

fn colour(k: usize) -> RGBColor {
    let c = CATEGORICAL[k % CATEGORICAL.len()];
    RGBColor(c.0, c.1, c.2)
}

/// At most `n` points, evenly taken.
fn thin(pts: Vec<(f64, f64)>, n: usize) -> Vec<(f64, f64)> {
    if pts.len() <= n {
        return pts;
    }
    let k = pts.len().div_ceil(n);
    let last = *pts.last().expect("not empty");
    let mut v: Vec<_> = pts.into_iter().step_by(k).collect();
    if v.last() != Some(&last) {
        v.push(last);
    }
    v
}

fn perr<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e:?}")
}

type Fmt<'a> = &'a dyn Fn(&f64) -> String;

#[allow(clippy::too_many_arguments)]
fn panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    xdesc: &str,
    ydesc: &str,
    lines: &[Line],
    xrange: Option<(f64, f64)>,
    xfmt: Option<Fmt<'_>>,
    yfmt: Option<Fmt<'_>>,
    legend: SeriesLabelPosition,
) -> anyhow::Result<()> {
    let all = lines
        .iter()
        .flat_map(|l| l.pts.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in all {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    if !x0.is_finite() {
        area.draw(&Text::new(
            format!("{title}: no data"),
            (40, 40),
            ("sans-serif", 20).into_font(),
        ))
        .map_err(perr)?;
        return Ok(());
    }
    if let Some((a, b)) = xrange {
        (x0, x1) = (a, b);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = 0.06 * (y1 - y0).abs().max(1e-12 * y1.abs().max(1e-300));
    let (y0, y1) = if y1 > y0 {
        (y0 - pad, y1 + pad)
    } else {
        (y0 - 1.0, y1 + 1.0)
    };
    let y0 = if y0 < 0.0 && lines.iter().all(|l| l.pts.iter().all(|p| p.1 >= 0.0)) {
        0.0
    } else {
        y0
    };
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22).into_font().style(FontStyle::Bold))
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(perr)?;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(xdesc)
        .y_desc(ydesc)
        .label_style(("sans-serif", 16).into_font())
        .axis_desc_style(("sans-serif", 17).into_font())
        .light_line_style(WHITE)
        .bold_line_style(RGBColor(225, 225, 225));
    match xfmt {
        Some(f) => mesh
            .x_label_formatter(f)
            .x_labels(((x1 - x0).round() as usize + 1).min(12)),
        None => mesh.x_label_formatter(&axis_label),
    };
    match yfmt {
        Some(f) => mesh.y_label_formatter(f),
        None => mesh.y_label_formatter(&axis_label),
    };
    mesh.draw().map_err(perr)?;
    for l in lines {
        let c = l.colour;
        chart
            .draw_series(LineSeries::new(l.pts.iter().copied(), c.stroke_width(2)))
            .map_err(perr)?
            .label(l.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(3)));
        if l.markers {
            chart
                .draw_series(l.pts.iter().map(|p| Circle::new(*p, 5, c.filled())))
                .map_err(perr)?;
        }
    }
    if lines.iter().any(|l| !l.label.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(120, 120, 120))
            .label_font(("sans-serif", 16).into_font())
            .position(legend)
            .draw()
            .map_err(perr)?;
    }
    Ok(())
}

fn render(
    path: &Path,
    (w, h): (u32, u32),
    f: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    ensure_fonts();
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr)?;
        f(&root)?;
        root.present().map_err(perr)?;
    }
    write_png(path, w, h, &buf)
}

fn write_curves(runs: &[RunCurves], out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut files = Vec::new();
    // Probes.
    if runs.iter().any(|r| !r.probes.is_empty()) {
        let p = out.join("probes.png");
        let n = runs
            .iter()
            .map(|r| r.probes.len())
            .max()
            .unwrap_or(1)
            .max(1);
        render(&p, (1500, 620), |root| {
            let parts = root.split_evenly((1, 2));
            for (k, (title, ylab)) in [
                ("equivalent plastic strain at the probes", "ε_p"),
                ("damage at the probes", "D"),
            ]
            .iter()
            .enumerate()
            {
                let lines: Vec<Line> = runs
                    .iter()
                    .enumerate()
                    .map(|(i, r)| {
                        let pts: Vec<(f64, f64)> = r
                            .probes
                            .iter()
                            .enumerate()
                            .filter_map(|(j, pr)| {
                                let v = if k == 0 { pr.1 } else { pr.2 };
                                v.map(|v| ((j + 1) as f64, v))
                            })
                            .collect();
                        let mean = (!pts.is_empty())
                            .then(|| pts.iter().map(|p| p.1).sum::<f64>() / pts.len() as f64);
                        Line {
                            label: match mean {
                                Some(m) => format!("{} (mean {m:.3})", r.label),
                                None => format!("{} (no data)", r.label),
                            },
                            colour: colour(i),
                            pts,
                            markers: true,
                        }
                    })
                    .collect();
                let names: Vec<String> = runs
                    .iter()
                    .find(|r| r.probes.len() == n)
                    .map(|r| r.probes.iter().map(|p| p.0.clone()).collect())
                    .unwrap_or_default();
                let fmt = move |v: &f64| {
                    let j = v.round() as usize;
                    if (v - v.round()).abs() < 1e-6 && j >= 1 {
                        names.get(j - 1).cloned().unwrap_or_else(|| format!("P{j}"))
                    } else {
                        String::new()
                    }
                };
                panel(
                    &parts[k],
                    title,
                    "probe (exit channel, from the inner corner out)",
                    ylab,
                    &lines,
                    Some((0.5, n as f64 + 0.5)),
                    Some(&fmt),
                    None,
                    if k == 0 {
                        SeriesLabelPosition::LowerRight
                    } else {
                        SeriesLabelPosition::UpperRight
                    },
                )?;
            }
            Ok(())
        })?;
        files.push(p);
    }
    // Punch force against stroke.
    if runs.iter().any(|r| r.force.is_some() && r.stroke.is_some()) {
        let p = out.join("punch_force.png");
        render(&p, (1100, 700), |root| {
            let lines: Vec<Line> = runs
                .iter()
                .enumerate()
                .filter_map(|(i, r)| {
                    let (s, f) = (r.stroke.as_ref()?, r.force.as_ref()?);
                    let pts = s.iter().zip(f).map(|(s, f)| (s * 1e3, f * 1e-6)).collect();
                    Some(Line {
                        label: r.label.clone(),
                        colour: colour(i),
                        pts: thin(pts, 4000),
                        markers: false,
                    })
                })
                .collect();
            panel(
                root,
                "punch force against stroke",
                "stroke [mm]",
                "force per thickness [kN/mm]",
                &lines,
                None,
                None,
                None,
                SeriesLabelPosition::LowerRight,
            )
        })?;
        files.push(p);
    }
    // Energies against time.
    if runs.iter().any(|r| !r.time.is_empty()) {
        let p = out.join("energies.png");
        render(&p, (1500, 1000), |root| {
            let parts = root.split_evenly((2, 2));
            let series = |get: &dyn Fn(&RunCurves) -> Option<Vec<f64>>, log: bool| -> Vec<Line> {
                runs.iter()
                    .enumerate()
                    .filter_map(|(i, r)| {
                        let v = get(r)?;
                        let pts: Vec<(f64, f64)> = r
                            .time
                            .iter()
                            .zip(&v)
                            .filter(|(_, y)| !log || (**y > 0.0 && y.is_finite()))
                            .map(|(t, y)| (t * 1e3, if log { y.log10() } else { *y }))
                            .collect();
                        Some(Line {
                            label: r.label.clone(),
                            colour: colour(i),
                            pts: thin(pts, 4000),
                            markers: false,
                        })
                    })
                    .collect()
            };
            let ke = series(&|r| Some(r.ke.clone()), false);
            let ie = series(&|r| Some(r.ie.clone()), false);
            let el = series(&|r| r.el.clone(), false);
            let ratio = series(
                &|r| {
                    Some(
                        r.ke.iter()
                            .zip(&r.ie)
                            .map(|(k, i)| if *i > 0.0 { k / i } else { f64::NAN })
                            .collect(),
                    )
                },
                true,
            );
            let pow10 = |v: &f64| significant(10f64.powf(*v));
            let ul = || SeriesLabelPosition::UpperLeft;
            let ur = SeriesLabelPosition::UpperRight;
            panel(
                &parts[0],
                "kinetic energy KE",
                "time [ms]",
                "J/m",
                &ke,
                None,
                None,
                None,
                ul(),
            )?;
            panel(
                &parts[1],
                "internal energy IE",
                "time [ms]",
                "J/m",
                &ie,
                None,
                None,
                None,
                ul(),
            )?;
            panel(
                &parts[2],
                "elastic energy",
                "time [ms]",
                "J/m",
                &el,
                None,
                None,
                None,
                ul(),
            )?;
            panel(
                &parts[3],
                "KE/IE (log scale)",
                "time [ms]",
                "KE/IE",
                &ratio,
                None,
                None,
                Some(&pow10),
                ur,
            )?;
            Ok(())
        })?;
        files.push(p);
    }
    Ok(files)
}

/// Two significant figures.
fn significant(v: f64) -> String {
    if !(1e-3..1e4).contains(&v.abs()) {
        return format!("{v:.1e}");
    }
    let d = (1 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.d$}")
}
