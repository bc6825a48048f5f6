//! Field maps: the particles of a frame coloured by a column, over the die walls (lines) and
//! the punch (grey), with a colour bar naming the field and its unit, the time and the stroke,
//! and the invalid (failed) particles as black crosses so that cracks show.
//!
//! The view keeps x and y at the same scale (mm on both axes). Without a window it is the
//! particles' bounding box (and the punch), padded; with several frames (`--all`, animations)
//! it is the union over the frames, and so is the colour range, so that frames compare.

use super::colormap::{CATEGORICAL, ColorMap, Rgb, axis_label, format_tick, nice_ticks};
use super::{FieldData, FieldKind, Frame, RunDir, field_data, stroke_at};
use crate::export::{ColumnData, Table};
use anyhow::{Context, bail};
use glam::DVec2;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};

/// Pixel margins of a map: title band, axis label areas, colour-bar band.
const TOP: u32 = 84;
const BOTTOM: u32 = 56;
const LEFT: u32 = 92;
const RIGHT: u32 = 210;
const PAD: u32 = 14;

/// How a map is drawn.
#[derive(Clone, Debug)]
pub struct MapOptions {
    /// Zoom window `[x0, x1, y0, y1]` in m (`None`: the particles, padded).
    pub window: Option<[f64; 4]>,
    /// Image width, px.
    pub width: u32,
    /// Image height, px (`None`: from the view's aspect ratio, x and y at the same scale).
    pub height: Option<u32>,
    /// Colour range in the display unit (`None`: from the data).
    pub range: Option<(f64, f64)>,
    /// Colour map (`None`: turbo, or cool–warm for signed fields).
    pub cmap: Option<ColorMap>,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            window: None,
            width: 1200,
            height: None,
            range: None,
            cmap: None,
        }
    }
}

/// What is drawn besides the particles: die walls, punch, other boundaries.
#[derive(Clone, Debug, Default)]
pub struct Scenery {
    /// Die wall surfaces (polylines, m), from `scene.json`.
    pub walls: Vec<Vec<DVec2>>,
    /// The punch's boundary particles at the start (m).
    pub punch: Vec<DVec2>,
    /// The punch's direction of travel.
    pub punch_dir: DVec2,
    /// Other boundary particles (m): fixed walls of non-ECAP scenes, or the die's particles
    /// when the die cannot be rebuilt (no `scene.json`).
    pub other: Vec<DVec2>,
    /// Particle spacing (m).
    pub dx: Option<f64>,
    /// The time series (for the stroke at a frame's time).
    pub series: Option<Table>,
    /// The probes of `summary.json` (name, x, y in m; radius in m), sampled from the final
    /// state: drawn on the last frame.
    pub probes: Vec<(String, DVec2)>,
    /// The probes' radius, m.
    pub probe_radius: Option<f64>,
    /// The last frame's number.
    pub last_frame: Option<usize>,
}

impl Scenery {
    /// Reads the scenery of a run directory (whatever of it is there).
    pub fn load(rd: &RunDir) -> anyhow::Result<Self> {
        let die = rd.die();
        let mut s = Scenery {
            walls: die.as_ref().map(|d| d.walls.clone()).unwrap_or_default(),
            punch_dir: die.as_ref().map_or(DVec2::NEG_Y, |d| d.entry_dir),
            dx: rd.dx(),
            series: rd.series()?,
            ..Default::default()
        };
        if let Ok(Some(sum)) = rd.summary()
            && let Some(list) = sum.get("probes").and_then(|p| p.as_array())
        {
            for p in list {
                if let (Some(n), Some(x), Some(y)) = (
                    p.get("name").and_then(|v| v.as_str()),
                    p.get("x").and_then(|v| v.as_f64()),
                    p.get("y").and_then(|v| v.as_f64()),
                ) {
                    s.probes.push((n.to_string(), DVec2::new(x, y)));
                }
            }
        }
        s.probe_radius = rd
            .scene()
            .and_then(|sc| sc.get("probes")?.get("radius")?.as_f64());
        s.last_frame = rd.frames.last().map(|f| f.number);
        if let Some(b) = rd.boundaries()
            && let (Some(ColumnData::Str(names)), Some(x), Some(y)) = (
                b.column("boundary").map(|c| &c.data),
                b.f64("x"),
                b.f64("y"),
            )
        {
            for i in 0..names.len() {
                let p = DVec2::new(x[i], y[i]);
                match names[i].as_str() {
                    "punch" => s.punch.push(p),
                    "die" if die.is_some() => {}
                    _ => s.other.push(p),
                }
            }
        }
        Ok(s)
    }
}

/// A view in m: `[x0, x1, y0, y1]`.
pub type View = [f64; 4];

fn bbox(points: impl Iterator<Item = DVec2>) -> Option<View> {
    let mut v = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    let mut any = false;
    for p in points {
        if p.is_finite() {
            any = true;
            v = [v[0].min(p.x), v[1].max(p.x), v[2].min(p.y), v[3].max(p.y)];
        }
    }
    any.then_some(v)
}

fn union(a: Option<View>, b: Option<View>) -> Option<View> {
    match (a, b) {
        (Some(a), Some(b)) => Some([
            a[0].min(b[0]),
            a[1].max(b[1]),
            a[2].min(b[2]),
            a[3].max(b[3]),
        ]),
        (a, None) => a,
        (None, b) => b,
    }
}

/// The punch's particles at a frame (m).
fn punch_at(sc: &Scenery, t: f64) -> Vec<DVec2> {
    let d = stroke_at(sc.series.as_ref(), t).unwrap_or(0.0);
    sc.punch.iter().map(|p| *p + sc.punch_dir * d).collect()
}

/// The default view of a frame: its particles and the punch's face.
fn frame_view(sc: &Scenery, f: &Frame) -> anyhow::Result<Option<View>> {
    let pos = f.positions()?;
    Ok(union(
        bbox(pos.into_iter()),
        bbox(punch_at(sc, f.time).into_iter()),
    ))
}

fn pad_view(v: View) -> View {
    let w = (v[1] - v[0]).max(v[3] - v[2]).max(1e-9);
    let p = 0.06 * w;
    [v[0] - p, v[1] + p, v[2] - p, v[3] + p]
}

/// The colour range of a field on a frame: min–max (from 0 for a field that starts near it),
/// symmetric about 0 at the 99.5th percentile of |v| for signed fields (so that a few
/// contact spikes do not wash the map out), the class indices for categorical ones.
pub fn auto_range(f: &FieldData, valid: &[bool]) -> (f64, f64) {
    let vals: Vec<f64> = f
        .values
        .iter()
        .zip(valid)
        .filter(|(v, ok)| **ok && v.is_finite())
        .map(|(v, _)| *v)
        .collect();
    let vals = if vals.is_empty() {
        f.values.iter().copied().filter(|v| v.is_finite()).collect()
    } else {
        vals
    };
    let (lo, hi) = match f.kind {
        FieldKind::Categorical => (0.0, (f.classes.len().max(1) - 1) as f64),
        FieldKind::Diverging => {
            let mut a: Vec<f64> = vals.iter().map(|v| v.abs()).collect();
            a.sort_by(f64::total_cmp);
            let m = a
                .get(((a.len() as f64 * 0.995) as usize).min(a.len().saturating_sub(1)))
                .copied()
                .unwrap_or(1.0);
            (-m, m)
        }
        FieldKind::Sequential => {
            let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !lo.is_finite() {
                (0.0, 1.0)
            } else if lo >= 0.0 && lo <= 0.25 * hi {
                (0.0, hi)
            } else {
                (lo, hi)
            }
        }
    };
    if hi > lo {
        (lo, hi)
    } else if lo == 0.0 {
        // A field that is still zero everywhere (the strain before the corner): the low end.
        (0.0, 1.0)
    } else {
        let d = 0.01 * lo.abs();
        (lo - d, hi + d)
    }
}

/// Canvas size and the view fitted into its plot area at equal x and y scale.
pub fn layout(view: View, opts: &MapOptions) -> (u32, u32, View) {
    let w = opts.width.max(LEFT + RIGHT + PAD + 100);
    let pw = (w - LEFT - RIGHT - PAD) as f64;
    let (dx, dy) = (
        (view[1] - view[0]).max(1e-12),
        (view[3] - view[2]).max(1e-12),
    );
    let ph = match opts.height {
        Some(h) => h.max(TOP + BOTTOM + PAD + 100) as f64 - (TOP + BOTTOM + PAD) as f64,
        None => (pw * dy / dx).clamp(0.45 * pw, 1.25 * pw).round(),
    };
    let h = (ph as u32) + TOP + BOTTOM + PAD;
    // Widen the short side so that a metre is as many pixels along x as along y.
    let scale = (pw / dx).min(ph / dy);
    let (cx, cy) = (0.5 * (view[0] + view[1]), 0.5 * (view[2] + view[3]));
    let (hx, hy) = (0.5 * pw / scale, 0.5 * ph / scale);
    (w, h, [cx - hx, cx + hx, cy - hy, cy + hy])
}

/// A frame ready to draw.
struct Prepared {
    frame: Frame,
    field: FieldData,
    pos: Vec<DVec2>,
    valid: Vec<bool>,
}

fn prepare(rd: &RunDir, number: usize, field: &str) -> anyhow::Result<Prepared> {
    let ff = rd.frame_file(Some(number))?;
    let frame = rd.read_frame(ff)?;
    let field = field_data(&frame, field).with_context(|| ff.path.display().to_string())?;
    let pos = frame.positions()?;
    let valid = frame.valid();
    Ok(Prepared {
        frame,
        field,
        pos,
        valid,
    })
}

/// Registers the embedded DejaVu Sans (regular and bold) as "sans-serif", once: no system
/// font is read.
pub fn ensure_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The bytes are the crate's embedded TTFs; a failure would be a broken build.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// Renders frames `numbers` of a field into `out_dir` (default `DIR/maps`) as
/// `<field>_NNNNN.png`, with one view and one colour range for all; returns the files.
pub fn render_frames(
    rd: &RunDir,
    field: &str,
    numbers: &[usize],
    opts: &MapOptions,
    out_dir: Option<&Path>,
) -> anyhow::Result<Vec<PathBuf>> {
    let out = out_dir.map_or_else(|| rd.path.join("maps"), Path::to_path_buf);
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let sc = Scenery::load(rd)?;
    let mut files = Vec::new();
    let frames = numbers
        .iter()
        .map(|n| prepare(rd, *n, field))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (range, view) = common_range_and_view(&sc, &frames, opts)?;
    for p in &frames {
        let (w, h, buf) = draw(&sc, p, view, range, opts)?;
        let path = out.join(format!("{field}_{:05}.png", p.frame.number));
        write_png(&path, w, h, &buf)?;
        files.push(path);
    }
    Ok(files)
}

/// Renders every frame of a field as RGB images of one size (for animations).
pub fn render_all_rgb(
    rd: &RunDir,
    field: &str,
    opts: &MapOptions,
) -> anyhow::Result<(u32, u32, Vec<Vec<u8>>)> {
    if rd.frames.is_empty() {
        bail!("{}: no frames to render", rd.path.display());
    }
    let sc = Scenery::load(rd)?;
    let frames = rd
        .frames
        .iter()
        .map(|f| prepare(rd, f.number, field))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (range, view) = common_range_and_view(&sc, &frames, opts)?;
    let mut out = Vec::new();
    let (mut w, mut h) = (0, 0);
    for p in &frames {
        let (a, b, buf) = draw(&sc, p, view, range, opts)?;
        (w, h) = (a, b);
        out.push(buf);
    }
    Ok((w, h, out))
}

fn common_range_and_view(
    sc: &Scenery,
    frames: &[Prepared],
    opts: &MapOptions,
) -> anyhow::Result<((f64, f64), View)> {
    let mut range: Option<(f64, f64)> = opts.range;
    let mut view: Option<View> = None;
    for p in frames {
        if opts.range.is_none() {
            let r = auto_range(&p.field, &p.valid);
            range = Some(range.map_or(r, |q| (q.0.min(r.0), q.1.max(r.1))));
        }
        view = union(view, frame_view(sc, &p.frame)?);
    }
    let view = match opts.window {
        Some(w) => w,
        None => pad_view(view.context("no particle positions")?),
    };
    Ok((range.unwrap_or((0.0, 1.0)), view))
}

/// Renders one frame of a field into a PNG at `path` (own view and range unless given).
pub fn render_one(
    rd: &RunDir,
    field: &str,
    number: Option<usize>,
    opts: &MapOptions,
    path: &Path,
) -> anyhow::Result<()> {
    let n = rd.frame_file(number)?.number;
    let sc = Scenery::load(rd)?;
    let p = prepare(rd, n, field)?;
    let (range, view) = common_range_and_view(&sc, std::slice::from_ref(&p), opts)?;
    let (w, h, buf) = draw(&sc, &p, view, range, opts)?;
    write_png(path, w, h, &buf)
}

/// Writes an RGB8 buffer as a PNG.
pub fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> anyhow::Result<()> {
    if let Some(d) = path.parent()
        && !d.as_os_str().is_empty()
    {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let f =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut wr = enc
        .write_header()
        .with_context(|| format!("{}: png header", path.display()))?;
    wr.write_image_data(rgb)
        .with_context(|| format!("{}: png data", path.display()))?;
    wr.finish()
        .with_context(|| format!("{}: png end", path.display()))?;
    Ok(())
}

fn perr<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e:?}")
}

/// Clips segment a–b to the view (Liang–Barsky); `None` if outside.
fn clip(a: DVec2, b: DVec2, v: View) -> Option<(DVec2, DVec2)> {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-d.x, a.x - v[0]),
        (d.x, v[1] - a.x),
        (-d.y, a.y - v[2]),
        (d.y, v[3] - a.y),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1).then(|| (a + d * t0, a + d * t1))
}

fn mm(p: DVec2) -> (f64, f64) {
    (p.x * 1e3, p.y * 1e3)
}

/// Draws one frame: returns (width, height, RGB8 pixels).
fn draw(
    sc: &Scenery,
    p: &Prepared,
    view: View,
    range: (f64, f64),
    opts: &MapOptions,
) -> anyhow::Result<(u32, u32, Vec<u8>)> {
    ensure_fonts();
    let (w, h, view) = layout(view, opts);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr)?;
        let ph = h - TOP - BOTTOM - PAD;
        let pw = w - LEFT - RIGHT - PAD;
        // A left margin keeps the rotated "y [mm]" inside the image.
        let chart_area = root
            .clone()
            .shrink((12, TOP), (LEFT - 12 + pw, ph + BOTTOM));
        let bar_area = root.clone().shrink((LEFT + pw + 24, TOP), (RIGHT - 24, ph));
        let (x0, x1, y0, y1) = (view[0] * 1e3, view[1] * 1e3, view[2] * 1e3, view[3] * 1e3);
        let mut chart = ChartBuilder::on(&chart_area)
            .x_label_area_size(BOTTOM)
            .y_label_area_size(LEFT - 12)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(perr)?;
        let label_font = ("sans-serif", 17).into_font();
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x [mm]")
            .y_desc("y [mm]")
            .label_style(label_font.clone())
            .axis_desc_style(("sans-serif", 18).into_font())
            .x_labels(8)
            .y_labels(8)
            .x_label_formatter(&axis_label)
            .y_label_formatter(&axis_label)
            .draw()
            .map_err(perr)?;
        let scale = pw as f64 / (view[1] - view[0]); // px per m
        let dx = sc.dx.unwrap_or_else(|| estimate_spacing(&p.pos));
        let r_px = (0.71 * dx * scale).max(1.0);
        let cmap = opts.cmap.unwrap_or(match p.field.kind {
            FieldKind::Diverging => ColorMap::CoolWarm,
            _ => ColorMap::Turbo,
        });
        let colour = |v: f64| -> RGBColor {
            match p.field.kind {
                FieldKind::Categorical => {
                    rgb(CATEGORICAL[(v.max(0.0) as usize) % CATEGORICAL.len()])
                }
                _ => rgb(cmap.at((v - range.0) / (range.1 - range.0))),
            }
        };
        let inside = |q: DVec2| {
            let m = 2.0 * dx;
            q.x >= view[0] - m && q.x <= view[1] + m && q.y >= view[2] - m && q.y <= view[3] + m
        };
        // Other boundary particles (fixed walls of non-ECAP scenes).
        let bsize = (0.5 * dx * scale).max(1.0);
        chart
            .draw_series(sc.other.iter().filter(|q| inside(**q)).map(|q| {
                let (cx, cy) = mm(*q);
                let hs = bsize / scale * 1e3;
                Rectangle::new(
                    [(cx - hs, cy - hs), (cx + hs, cy + hs)],
                    RGBColor(150, 150, 150).filled(),
                )
            }))
            .map_err(perr)?;
        // Valid particles, coloured.
        let ri = r_px.round().max(1.0) as i32;
        chart
            .draw_series(
                (0..p.pos.len())
                    .filter(|&i| p.valid[i] && inside(p.pos[i]))
                    .map(|i| Circle::new(mm(p.pos[i]), ri, colour(p.field.values[i]).filled())),
            )
            .map_err(perr)?;
        // Invalid particles: black crosses.
        let cross = (r_px * 0.75).max(2.5).round() as i32;
        let n_invalid = p.valid.iter().filter(|v| !**v).count();
        chart
            .draw_series(
                (0..p.pos.len())
                    .filter(|&i| !p.valid[i] && inside(p.pos[i]))
                    .map(|i| {
                        Cross::new(
                            mm(p.pos[i]),
                            cross,
                            BLACK.stroke_width(1 + u32::from(cross > 4)),
                        )
                    }),
            )
            .map_err(perr)?;
        // Die walls.
        let wall_style = RGBColor(25, 25, 25).stroke_width(3);
        for wl in &sc.walls {
            for s in wl.windows(2) {
                if let Some((a, b)) = clip(s[0], s[1], view) {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![mm(a), mm(b)],
                            wall_style,
                        )))
                        .map_err(perr)?;
                }
            }
        }
        // The punch: its face and the ram above it, to the top of the view.
        let punch = punch_at(sc, p.frame.time);
        if let Some(b) = bbox(punch.iter().copied()) {
            let hd = 0.5 * dx;
            let lo = DVec2::new((b[0] - hd).max(view[0]), (b[2] - hd).max(view[2]));
            let hi = DVec2::new((b[1] + hd).min(view[1]), view[3]);
            if lo.x < hi.x && lo.y < hi.y {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [mm(lo), mm(hi)],
                        RGBColor(160, 160, 160).filled(),
                    )))
                    .map_err(perr)?;
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [mm(lo), mm(hi)],
                        RGBColor(60, 60, 60).stroke_width(2),
                    )))
                    .map_err(perr)?;
            }
        }
        // The probes P1–P9 where summary.json sampled them: on the final state only.
        if sc.last_frame == Some(p.frame.number) {
            let pr = (sc.probe_radius.unwrap_or(dx) * scale).max(4.0).round() as i32;
            for (name, q) in sc.probes.iter().filter(|(_, q)| inside(*q)) {
                chart
                    .draw_series(std::iter::once(Circle::new(
                        mm(*q),
                        pr,
                        WHITE.stroke_width(3),
                    )))
                    .map_err(perr)?;
                chart
                    .draw_series(std::iter::once(Circle::new(
                        mm(*q),
                        pr,
                        BLACK.stroke_width(1),
                    )))
                    .map_err(perr)?;
                chart
                    .draw_series(std::iter::once(Text::new(
                        name.clone(),
                        mm(*q + DVec2::new(0.0, (pr as f64 + 3.0) / scale)),
                        ("sans-serif", 13)
                            .into_font()
                            .color(&BLACK)
                            .pos(Pos::new(HPos::Center, VPos::Bottom)),
                    )))
                    .map_err(perr)?;
            }
        }
        // Title: the field, then where the run is.
        let f = &p.frame;
        let unit = if p.field.unit.is_empty() {
            String::new()
        } else {
            format!(" [{}]", p.field.unit)
        };
        let scene = if f.scene.is_empty() {
            "run".to_string()
        } else {
            f.scene.clone()
        };
        let title = format!("{scene}: {}{unit}", p.field.label);
        root.draw(&Text::new(
            title,
            (LEFT as i32, 14),
            ("sans-serif", 26)
                .into_font()
                .style(FontStyle::Bold)
                .color(&BLACK),
        ))
        .map_err(perr)?;
        let mut info = format!(
            "frame {} · t = {:.4} ms · step {}",
            f.number,
            f.time * 1e3,
            f.step
        );
        if let Some(s) = stroke_at(sc.series.as_ref(), f.time)
            && !sc.punch.is_empty()
        {
            info.push_str(&format!(" · stroke {:.2} mm", s * 1e3));
        }
        info.push_str(&format!(" · {} particles, {n_invalid} invalid", f.len()));
        root.draw(&Text::new(
            info,
            (LEFT as i32, 50),
            ("sans-serif", 19).into_font().color(&RGBColor(40, 40, 40)),
        ))
        .map_err(perr)?;
        draw_bar(
            &bar_area,
            p,
            range,
            cmap,
            n_invalid,
            !sc.walls.is_empty(),
            !punch.is_empty(),
        )?;
        root.present().map_err(perr)?;
    }
    Ok((w, h, buf))
}

/// The colour bar (or class legend) and the symbol legend, in pixel coordinates.
fn draw_bar(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    p: &Prepared,
    range: (f64, f64),
    cmap: ColorMap,
    n_invalid: usize,
    walls: bool,
    punch: bool,
) -> anyhow::Result<()> {
    let (aw, ah) = area.dim_in_pixel();
    let (aw, ah) = (aw as i32, ah as i32);
    let font = ("sans-serif", 17).into_font().color(&BLACK);
    let left = Pos::new(HPos::Left, VPos::Center);
    let mut y_legend;
    if p.field.kind == FieldKind::Categorical {
        area.draw(&Text::new(
            p.field.name.clone(),
            (0, 8),
            ("sans-serif", 19).into_font().style(FontStyle::Bold),
        ))
        .map_err(perr)?;
        let mut y = 44;
        for (k, c) in p.field.classes.iter().enumerate() {
            area.draw(&Rectangle::new(
                [(0, y - 9), (18, y + 9)],
                rgb(CATEGORICAL[k % CATEGORICAL.len()]).filled(),
            ))
            .map_err(perr)?;
            area.draw(&Text::new(c.clone(), (28, y), font.clone().pos(left)))
                .map_err(perr)?;
            y += 28;
        }
        y_legend = y + 16;
    } else {
        let name_unit = if p.field.unit.is_empty() {
            p.field.name.clone()
        } else {
            format!("{} [{}]", p.field.name, p.field.unit)
        };
        area.draw(&Text::new(
            name_unit,
            (0, 6),
            ("sans-serif", 18).into_font().style(FontStyle::Bold),
        ))
        .map_err(perr)?;
        let (bx0, bx1) = (0, 28);
        let (by0, by1) = (38, (ah - 150).max(140));
        let n = (by1 - by0).max(1);
        for k in 0..n {
            let x = 1.0 - k as f64 / n as f64;
            area.draw(&Rectangle::new(
                [(bx0, by0 + k), (bx1, by0 + k + 1)],
                rgb(cmap.at(x)).filled(),
            ))
            .map_err(perr)?;
        }
        area.draw(&Rectangle::new(
            [(bx0, by0), (bx1, by1)],
            BLACK.stroke_width(1),
        ))
        .map_err(perr)?;
        let ticks = nice_ticks(range.0, range.1, 6);
        let step = if ticks.len() > 1 {
            ticks[1] - ticks[0]
        } else {
            range.1 - range.0
        };
        for t in &ticks {
            let fy = (t - range.0) / (range.1 - range.0);
            let y = by1 - (fy * (by1 - by0) as f64).round() as i32;
            area.draw(&PathElement::new(
                vec![(bx1, y), (bx1 + 6, y)],
                BLACK.stroke_width(1),
            ))
            .map_err(perr)?;
            area.draw(&Text::new(
                format_tick(*t, step),
                (bx1 + 10, y),
                font.clone().pos(left),
            ))
            .map_err(perr)?;
        }
        // The data's own extremes, which a clipped range does not show.
        let vals = p
            .field
            .values
            .iter()
            .zip(&p.valid)
            .filter(|(v, ok)| **ok && v.is_finite());
        let (mn, mx) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (v, _)| {
            (a.min(*v), b.max(*v))
        });
        let mut y = by1 + 24;
        if mn.is_finite() {
            for (k, v) in [("max (valid)", mx), ("min (valid)", mn)] {
                area.draw(&Text::new(
                    format!("{k} {}", short(v)),
                    (0, y),
                    font.clone().pos(left),
                ))
                .map_err(perr)?;
                y += 24;
            }
        }
        y_legend = y + 8;
    }
    // Symbols.
    if n_invalid > 0 || p.field.kind != FieldKind::Categorical {
        area.draw(&Cross::new((9, y_legend), 6, BLACK.stroke_width(2)))
            .map_err(perr)?;
        area.draw(&Text::new(
            format!("invalid ({n_invalid})"),
            (28, y_legend),
            font.clone().pos(left),
        ))
        .map_err(perr)?;
        y_legend += 26;
    }
    if walls && y_legend < ah - 10 {
        area.draw(&PathElement::new(
            vec![(0, y_legend), (20, y_legend)],
            RGBColor(25, 25, 25).stroke_width(3),
        ))
        .map_err(perr)?;
        area.draw(&Text::new(
            "die wall",
            (28, y_legend),
            font.clone().pos(left),
        ))
        .map_err(perr)?;
        y_legend += 26;
    }
    if punch && y_legend < ah - 10 {
        area.draw(&Rectangle::new(
            [(0, y_legend - 8), (20, y_legend + 8)],
            RGBColor(160, 160, 160).filled(),
        ))
        .map_err(perr)?;
        area.draw(&Text::new("punch", (28, y_legend), font.clone().pos(left)))
            .map_err(perr)?;
    }
    let _ = aw;
    Ok(())
}

/// A value in few characters.
fn short(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
    .replace('-', "−")
}

/// The typical particle spacing: the median nearest-neighbour distance of a sample.
fn estimate_spacing(pos: &[DVec2]) -> f64 {
    if pos.len() < 2 {
        return 1e-3;
    }
    let step = (pos.len() / 200).max(1);
    let mut d: Vec<f64> = (0..pos.len())
        .step_by(step)
        .map(|i| {
            pos.iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, q)| (*q - pos[i]).length())
                .filter(|l| *l > 0.0)
                .fold(f64::INFINITY, f64::min)
        })
        .filter(|v| v.is_finite())
        .collect();
    if d.is_empty() {
        return 1e-3;
    }
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_keeps_equal_scale() {
        let opts = MapOptions::default();
        let (w, h, v) = layout([-0.01, 0.04, -0.01, 0.01], &opts);
        let pw = (w - LEFT - RIGHT - PAD) as f64;
        let ph = (h - TOP - BOTTOM - PAD) as f64;
        let sx = pw / (v[1] - v[0]);
        let sy = ph / (v[3] - v[2]);
        assert!((sx - sy).abs() / sx < 1e-9, "{sx} {sy}");
        assert!(v[0] <= -0.01 && v[1] >= 0.04 && v[2] <= -0.01 && v[3] >= 0.01);
        let fixed = MapOptions {
            height: Some(700),
            ..Default::default()
        };
        let (w2, h2, _) = layout([-0.01, 0.04, -0.01, 0.01], &fixed);
        assert_eq!((w2, h2), (1200, 700));
    }

    #[test]
    fn clipping() {
        let v = [0.0, 1.0, 0.0, 1.0];
        let (a, b) = clip(DVec2::new(-1.0, 0.5), DVec2::new(2.0, 0.5), v).unwrap();
        assert!((a.x - 0.0).abs() < 1e-12 && (b.x - 1.0).abs() < 1e-12);
        assert!(clip(DVec2::new(2.0, 2.0), DVec2::new(3.0, 3.0), v).is_none());
    }
}
