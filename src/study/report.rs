//! A study's outputs: `study.parquet`, `study.md` and `study.png`.

use super::analysis::{Analysis, RefKind};
use super::{ErrorKind, LoadedStudy, Reference, Row};
use crate::export::{ColumnData, Table};
use crate::render::colormap::CATEGORICAL;
use crate::render::maps::{ensure_fonts, write_png};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// A number with four significant digits, scientific outside 10⁻⁴–10⁶.
pub fn num(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0".into();
    }
    let a = x.abs();
    if !(1e-4..1e6).contains(&a) {
        return format!("{x:.3e}");
    }
    let digits = (3 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{x:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn err_text(kind: ErrorKind, e: f64) -> String {
    match kind {
        ErrorKind::Relative => format!("{:+.2} %", 100.0 * e).replace('-', "−"),
        ErrorKind::Absolute => format!("{e:+.3e}"),
    }
}

/// The rows as a table: variant, axes, shown values, run size and speed, and per quantity its
/// value, reference, error, observed order and Pareto flag.
pub fn table(ls: &LoadedStudy, rows: &[Row], an: &Analysis) -> Table {
    let mut t = Table::new();
    let f = |v: Vec<f64>| ColumnData::F64(v);
    t.push(
        "variant",
        "1",
        ColumnData::U32(rows.iter().map(|r| r.variant.index as u32).collect()),
    );
    t.push(
        "label",
        "1",
        ColumnData::Str(rows.iter().map(|r| r.variant.label.clone()).collect()),
    );
    for (k, a) in ls.study.vary.axes().iter().enumerate() {
        let col = |sh: bool| -> ColumnData {
            let vals: Vec<&super::Val> = rows
                .iter()
                .map(|r| {
                    if sh {
                        &r.variant.shown[k]
                    } else {
                        &r.variant.values[k]
                    }
                })
                .collect();
            if vals.iter().all(|v| v.as_f64().is_some()) {
                ColumnData::F64(
                    vals.iter()
                        .map(|v| v.as_f64().unwrap_or(f64::NAN))
                        .collect(),
                )
            } else {
                ColumnData::Str(vals.iter().map(|v| v.to_string()).collect())
            }
        };
        t.push(&a.path, "", col(false));
        if a.shown.is_some() {
            t.push(&a.name(), "", col(true));
        }
    }
    t.push(
        "status",
        "1",
        ColumnData::Str(rows.iter().map(|r| r.status.clone()).collect()),
    );
    t.push(
        "particles",
        "1",
        ColumnData::U32(rows.iter().map(|r| r.particles as u32).collect()),
    );
    t.push(
        "steps",
        "1",
        ColumnData::U32(rows.iter().map(|r| r.steps as u32).collect()),
    );
    t.push(
        "final_time",
        "s",
        f(rows.iter().map(|r| r.final_time).collect()),
    );
    t.push(
        "wall_seconds",
        "s",
        f(rows.iter().map(|r| r.wall_seconds).collect()),
    );
    t.push(
        "particle_steps_per_second",
        "1/s",
        f(rows.iter().map(|r| r.particle_steps_per_second).collect()),
    );
    let nan =
        |v: &[Option<f64>]| ColumnData::F64(v.iter().map(|x| x.unwrap_or(f64::NAN)).collect());
    for (qi, q) in ls.study.quantities.iter().enumerate() {
        let qa = &an.quantities[qi];
        let values: Vec<Option<f64>> = rows.iter().map(|r| r.values[qi]).collect();
        t.push(&q.name, &q.unit, nan(&values));
        t.push(
            &format!("{}_reference", q.name),
            &q.unit,
            nan(&qa.reference),
        );
        let eu = match q.error {
            ErrorKind::Relative => "1",
            ErrorKind::Absolute => q.unit.as_str(),
        };
        t.push(&format!("{}_error", q.name), eu, nan(&qa.error));
        t.push(&format!("{}_order", q.name), "1", nan(&qa.order));
        t.push(
            &format!("{}_pareto", q.name),
            "1",
            ColumnData::Bool(qa.pareto.clone()),
        );
    }
    t.metadata = vec![
        ("study".into(), ls.study.name.clone()),
        ("study_file".into(), ls.file.clone()),
        ("scene".into(), ls.scene_file.clone()),
        ("fingerprint".into(), ls.fingerprint()),
    ];
    t
}

/// The study as Markdown: what was varied, the table, each quantity's reference and order.
pub fn markdown(ls: &LoadedStudy, rows: &[Row], an: &Analysis) -> String {
    let s = &ls.study;
    let mut m = String::new();
    let _ = writeln!(m, "# Study `{}`\n", s.name);
    if !s.description.is_empty() {
        let _ = writeln!(m, "{}\n", s.description);
    }
    let _ = writeln!(
        m,
        "Scene `{}`; every variant with {}; `ecap-ecs study {}`.\n",
        ls.scene_file,
        if s.set.is_empty() {
            "the scene's values".to_string()
        } else {
            s.set
                .iter()
                .map(|(k, v)| format!("`{k}={v}`"))
                .collect::<Vec<_>>()
                .join(", ")
        },
        ls.file
    );
    let axes = s.vary.axes();
    let mut head: Vec<String> = axes.iter().map(|a| a.name()).collect();
    for a in axes {
        if a.shown.is_some() {
            head.push(format!("`{}`", a.path));
        }
    }
    head.extend(["particles", "steps", "wall s", "particle-steps/s"].map(String::from));
    for q in &s.quantities {
        let u = if q.unit.is_empty() || q.unit == "1" {
            String::new()
        } else {
            format!(" ({})", q.unit)
        };
        head.push(format!("{}{u}", q.name));
        if q.reference != Reference::None {
            head.push("error".into());
        }
        if s.spacing.is_some() {
            head.push("order".into());
        }
    }
    let _ = writeln!(m, "| {} |", head.join(" | "));
    let _ = writeln!(m, "|{}", "---|".repeat(head.len()));
    for (i, r) in rows.iter().enumerate() {
        let mut c: Vec<String> = r.variant.shown.iter().map(|v| v.to_string()).collect();
        for (k, a) in axes.iter().enumerate() {
            if a.shown.is_some() {
                c.push(r.variant.values[k].to_string());
            }
        }
        c.push(r.particles.to_string());
        c.push(if r.status == "completed" {
            r.steps.to_string()
        } else {
            format!("{} ({})", r.steps, r.status)
        });
        c.push(format!("{:.1}", r.wall_seconds));
        c.push(format!("{:.3e}", r.particle_steps_per_second));
        for (qi, q) in s.quantities.iter().enumerate() {
            let qa = &an.quantities[qi];
            c.push(r.values[qi].map_or("–".into(), num));
            if q.reference != Reference::None {
                let star = if qa.pareto[i] { " ★" } else { "" };
                c.push(qa.error[i].map_or("–".into(), |e| err_text(q.error, e) + star));
            }
            if s.spacing.is_some() {
                c.push(qa.order[i].map_or(String::new(), |p| format!("{p:.2}")));
            }
        }
        let _ = writeln!(m, "| {} |", c.join(" | "));
    }
    let _ = write!(
        m,
        "\n★: on the Pareto front of |error| against wall seconds (no other variant is both \
         faster and closer)."
    );
    if let Some(sp) = &s.spacing {
        let _ = write!(
            m,
            " `order`: p in error ∝ hᵖ between the row and the next coarser along `{sp}`."
        );
    }
    let _ = writeln!(m, "\n");
    let _ = writeln!(m, "## References\n");
    for (qi, q) in s.quantities.iter().enumerate() {
        let qa = &an.quantities[qi];
        let what = match &q.reference {
            Reference::None => "none (values only)".to_string(),
            Reference::Exact { value, source } => {
                format!("{} (closed form: {source})", num(*value))
            }
            Reference::Published { value, source } => {
                format!("{} (published: {source})", num(*value))
            }
            Reference::Finest => "the finest run".into(),
            Reference::Richardson { .. } => "Richardson extrapolation of the finest runs".into(),
        };
        let _ = writeln!(m, "- **{}** (`{}`): {what}", q.name, q.path);
        for (g, kind) in an.groups.iter().zip(&qa.kinds) {
            let at = if g.label.is_empty() {
                String::new()
            } else {
                format!(" at {}", g.label)
            };
            let r = g.rows.first().and_then(|&i| qa.reference[i]);
            match kind {
                RefKind::Richardson { order, observed } => {
                    let _ = writeln!(
                        m,
                        "  - {}{at}: {} with {} order {order:.2}",
                        q.name,
                        r.map_or("–".into(), num),
                        if *observed { "observed" } else { "given" }
                    );
                }
                RefKind::NoRichardson(why) => {
                    let _ = writeln!(
                        m,
                        "  - {}{at}: no extrapolation ({why}); the finest run, {}, is the reference",
                        q.name,
                        r.map_or("–".into(), num)
                    );
                }
                RefKind::Finest if !g.label.is_empty() => {
                    let _ = writeln!(m, "  - {at}: {}", r.map_or("–".into(), num));
                }
                _ => {}
            }
        }
        if let Some(t) = q.tolerance {
            let pass = rows
                .iter()
                .enumerate()
                .filter(|(i, _)| qa.error[*i].is_some_and(|e| e.abs() <= t))
                .map(|(_, r)| r.variant.label.clone())
                .collect::<Vec<_>>();
            let _ = writeln!(
                m,
                "  - within the bar {}: {}",
                err_text(q.error, t).trim_start_matches('+'),
                if pass.is_empty() {
                    "none".to_string()
                } else {
                    pass.join(", ")
                }
            );
        }
    }
    m
}

fn perr<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e:?}")
}

/// Error against wall time, log–log, one panel per quantity with a reference: every variant a
/// labelled point, the Pareto front a line.
pub fn plot(ls: &LoadedStudy, rows: &[Row], an: &Analysis, path: &Path) -> anyhow::Result<()> {
    ensure_fonts();
    let qs: Vec<usize> = (0..ls.study.quantities.len())
        .filter(|&q| ls.study.quantities[q].reference != Reference::None)
        .collect();
    let panels = qs.len().max(1);
    let (pw, h) = (900u32, 680u32);
    let w = pw * panels as u32;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr)?;
        let areas = root.split_evenly((1, panels));
        if qs.is_empty() {
            areas[0]
                .draw(&Text::new(
                    format!("{}: no quantity has a reference", ls.study.name),
                    (40, 40),
                    ("sans-serif", 20).into_font(),
                ))
                .map_err(perr)?;
        }
        for (area, &qi) in areas.iter().zip(&qs) {
            let q = &ls.study.quantities[qi];
            let qa = &an.quantities[qi];
            let scale = if q.error == ErrorKind::Relative {
                100.0
            } else {
                1.0
            };
            let pts: Vec<(usize, f64, f64)> = (0..rows.len())
                .filter_map(|i| {
                    let e = qa.error[i]?.abs() * scale;
                    let t = rows[i].wall_seconds;
                    (e > 0.0 && t > 0.0).then_some((i, t, e))
                })
                .collect();
            let title = format!("{}: {}", ls.study.name, q.name);
            if pts.is_empty() {
                area.draw(&Text::new(
                    format!("{title}: no non-zero error to show"),
                    (40, 40),
                    ("sans-serif", 20).into_font(),
                ))
                .map_err(perr)?;
                continue;
            }
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for &(_, t, e) in &pts {
                (x0, x1, y0, y1) = (x0.min(t), x1.max(t), y0.min(e), y1.max(e));
            }
            let (x0, x1) = (x0 / 1.6, x1 * 1.6);
            let (y0, y1) = (y0 / 1.6, y1 * 1.6);
            let ydesc = match q.error {
                ErrorKind::Relative => format!("|error| of {} (%)", q.name),
                ErrorKind::Absolute => format!("|error| of {} ({})", q.name, q.unit),
            };
            let mut chart = ChartBuilder::on(area)
                .caption(
                    &title,
                    ("sans-serif", 22).into_font().style(FontStyle::Bold),
                )
                .margin(16)
                .x_label_area_size(50)
                .y_label_area_size(80)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(perr)?;
            chart
                .configure_mesh()
                .x_desc("wall seconds")
                .y_desc(ydesc)
                .label_style(("sans-serif", 16).into_font())
                .axis_desc_style(("sans-serif", 17).into_font())
                .x_label_formatter(&|v| num(*v))
                .y_label_formatter(&|v| num(*v))
                .light_line_style(RGBColor(240, 240, 240))
                .bold_line_style(RGBColor(215, 215, 215))
                .draw()
                .map_err(perr)?;
            // The Pareto front, cheapest first.
            let mut front: Vec<(f64, f64)> = pts
                .iter()
                .filter(|p| qa.pareto[p.0])
                .map(|p| (p.1, p.2))
                .collect();
            front.sort_by(|a, b| a.0.total_cmp(&b.0));
            let fc = RGBColor(200, 60, 40);
            chart
                .draw_series(LineSeries::new(front.iter().copied(), fc.stroke_width(2)))
                .map_err(perr)?
                .label("Pareto front")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], fc.stroke_width(3))
                });
            for (k, g) in an.groups.iter().enumerate() {
                let c = CATEGORICAL[k % CATEGORICAL.len()];
                let c = RGBColor(c.0, c.1, c.2);
                let gp: Vec<&(usize, f64, f64)> =
                    pts.iter().filter(|p| g.rows.contains(&p.0)).collect();
                let s = chart
                    .draw_series(gp.iter().map(|p| Circle::new((p.1, p.2), 6, c.filled())))
                    .map_err(perr)?;
                if !g.label.is_empty() {
                    s.label(g.label.clone())
                        .legend(move |(x, y)| Circle::new((x + 11, y), 6, c.filled()));
                }
                for p in gp {
                    let r = &rows[p.0];
                    let label = r
                        .variant
                        .shown
                        .iter()
                        .zip(ls.study.vary.axes())
                        .filter(|(_, a)| {
                            an.groups.len() == 1 || Some(&a.path) == ls.study.spacing.as_ref()
                        })
                        .map(|(v, a)| format!("{}={v}", a.name()))
                        .collect::<Vec<_>>()
                        .join(" ");
                    chart
                        .draw_series(std::iter::once(
                            EmptyElement::at((p.1, p.2))
                                + Text::new(label, (9, -20), ("sans-serif", 15).into_font()),
                        ))
                        .map_err(perr)?;
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(120, 120, 120))
                .label_font(("sans-serif", 15).into_font())
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(perr)?;
        }
        root.present().map_err(perr)?;
    }
    write_png(path, w, h, &buf)
}
