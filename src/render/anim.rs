//! Animations: a field over the stroke, every frame of the run, as a looping GIF with one view
//! and one colour range (`DIR/maps/<field>.gif`). For a video, render the numbered PNGs with
//! `ecap-ecs render DIR --field F --all` and join them, e.g.
//! `ffmpeg -framerate 5 -pattern_type glob -i 'DIR/maps/F_*.png' -pix_fmt yuv420p F.mp4`.

use super::RunDir;
use super::maps::{MapOptions, render_all_rgb};
use anyhow::Context;
use std::path::{Path, PathBuf};

/// Renders every frame of `field` into a GIF at `path` (default `DIR/maps/<field>.gif`),
/// `fps` frames per second; returns the file.
pub fn render_gif(
    rd: &RunDir,
    field: &str,
    opts: &MapOptions,
    fps: f64,
    path: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    let path = path.map_or_else(
        || rd.path.join("maps").join(format!("{field}.gif")),
        Path::to_path_buf,
    );
    let (w, h, frames) = render_all_rgb(rd, field, opts)?;
    if w > u16::MAX as u32 || h > u16::MAX as u32 {
        anyhow::bail!("{w}×{h} px is too large for a GIF");
    }
    if let Some(d) = path.parent()
        && !d.as_os_str().is_empty()
    {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let file = std::fs::File::create(&path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    let mut enc = gif::Encoder::new(std::io::BufWriter::new(file), w as u16, h as u16, &[])
        .with_context(|| format!("{}: gif", path.display()))?;
    enc.set_repeat(gif::Repeat::Infinite)
        .with_context(|| format!("{}: gif", path.display()))?;
    let delay = (100.0 / fps.clamp(0.1, 50.0)).round() as u16;
    let n = frames.len();
    for (k, rgb) in frames.iter().enumerate() {
        let mut fr = gif::Frame::from_rgb_speed(w as u16, h as u16, rgb, 10);
        // Hold the last frame a little longer before the loop starts again.
        fr.delay = if k + 1 == n { delay * 3 } else { delay };
        enc.write_frame(&fr)
            .with_context(|| format!("{}: gif frame {k}", path.display()))?;
    }
    Ok(path)
}
