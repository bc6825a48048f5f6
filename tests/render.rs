//! What users look at and load: field maps, curves, the animation and the ParaView files,
//! made from the files of short coarse runs (dx = 1 mm, 500 particles).

mod common;

use ecap_ecs::Simulation;
use ecap_ecs::export::read_table;
use ecap_ecs::render::{self, RunDir, curves, maps};
use ecap_ecs::run::{RunOptions, run};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// Runs a shipped scene coarsely into a fresh directory under the target's tmp dir.
fn coarse_run(scene: &str, tag: &str, until: f64, extra: &[(&str, &str)]) -> PathBuf {
    let dir =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("render-{tag}-{}", std::process::id()));
    // Left-overs of earlier test runs.
    if let Ok(rd) = std::fs::read_dir(env!("CARGO_TARGET_TMPDIR")) {
        for e in rd.flatten() {
            if e.file_name()
                .to_string_lossy()
                .starts_with(&format!("render-{tag}-"))
            {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let mut ov = vec![
        ("numerics.dx", "0.001"),
        ("output.frame_interval", "2e-4"),
        ("output.series_interval", "1e-5"),
    ];
    ov.extend_from_slice(extra);
    let ls = common::load(scene, &ov);
    let mut sim = Simulation::new(ls);
    let opts = RunOptions {
        out: Some(dir.clone()),
        until: Some(until),
        ..Default::default()
    };
    run(&mut sim, &opts).unwrap();
    dir
}

/// segal to 0.8 ms with every output the scene can ask for.
fn segal() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        coarse_run(
            "verification/segal.ron",
            "segal",
            8e-4,
            &[
                ("output.maps", r#"["eq_strain", "pressure"]"#),
                ("output.animations", r#"["eq_strain"]"#),
                ("output.curves", "true"),
                ("output.vtk", "true"),
            ],
        )
    })
}

/// mg_bare (a damage law) to 0.6 ms, nothing rendered by the run.
fn mg_bare() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| coarse_run("mg_bare.ron", "mg", 6e-4, &[]))
}

fn decode_png(p: &Path) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", p.display());
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Not blank: the grey-level variance and the number of distinct colours of the image.
fn variance_and_colours(rgb: &[u8]) -> (f64, usize) {
    let n = (rgb.len() / 3) as f64;
    let grey: Vec<f64> = rgb
        .chunks(3)
        .map(|c| (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0)
        .collect();
    let mean = grey.iter().sum::<f64>() / n;
    let var = grey.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / n;
    let colours: std::collections::HashSet<[u8; 3]> =
        rgb.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    (var, colours.len())
}

/// A frame rendered at a given size has that size, many colours and a spread of grey levels;
/// the particles' region is coloured, not white.
#[test]
fn map_png_has_the_size_asked_for_and_is_not_blank() {
    let rd = RunDir::open(segal()).unwrap();
    let out = segal().join("test-map.png");
    let opts = maps::MapOptions {
        width: 900,
        height: Some(640),
        ..Default::default()
    };
    let t = std::time::Instant::now();
    maps::render_one(&rd, "eq_strain", None, &opts, &out).unwrap();
    eprintln!("one frame rendered in {:.3} s", t.elapsed().as_secs_f64());
    let (w, h, rgb) = decode_png(&out);
    assert_eq!((w, h), (900, 640));
    let (var, colours) = variance_and_colours(&rgb);
    assert!(var > 200.0, "grey variance {var}");
    assert!(colours > 50, "{colours} colours");
    // Non-white pixels: the particles, the walls, the text.
    let ink = rgb.chunks(3).filter(|c| c != &[255, 255, 255]).count();
    assert!(ink as f64 > 0.05 * (w * h) as f64, "{ink} non-white pixels");
}

/// The scene's outputs: maps of the last frame for each `output.maps` field, the GIF with a
/// frame per written frame, the three curve files and the ParaView collection.
#[test]
fn scene_outputs_are_rendered_after_the_run() {
    let dir = segal();
    let rd = RunDir::open(dir).unwrap();
    let last = rd.frames.last().unwrap().number;
    for f in ["eq_strain", "pressure"] {
        let p = dir.join("maps").join(format!("{f}_{last:05}.png"));
        let (w, _, rgb) = decode_png(&p);
        assert_eq!(w, 1200);
        assert!(variance_and_colours(&rgb).0 > 100.0, "{}", p.display());
    }
    let gif = std::fs::File::open(dir.join("maps/eq_strain.gif")).unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut dec = opts.read_info(gif).unwrap();
    let mut n = 0;
    while dec.read_next_frame().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n, rd.frames.len(), "GIF frames");
    for c in ["probes.png", "punch_force.png", "energies.png"] {
        let (w, h, rgb) = decode_png(&dir.join("curves").join(c));
        assert!(w >= 1000 && h >= 600, "{c}: {w}×{h}");
        assert!(variance_and_colours(&rgb).1 > 5, "{c}");
    }
    assert!(dir.join("vtk/frames.pvd").is_file());
    assert!(dir.join("scene.json").is_file());
}

/// The map fields a scene may name are the columns of a written frame (plus `speed`).
#[test]
fn map_fields_are_the_frame_columns() {
    let rd = RunDir::open(mg_bare()).unwrap();
    let f = rd.read_frame(rd.frame_file(None).unwrap()).unwrap();
    let cols: Vec<String> = f.table.columns.iter().map(|c| c.name.clone()).collect();
    let mut fields: Vec<&str> = render::map_field_names();
    fields.retain(|n| *n != "speed");
    assert_eq!(cols, fields);
    for c in &f.table.columns {
        let known = render::MAP_FIELDS.iter().find(|m| m.0 == c.name).unwrap();
        assert!(
            c.unit == known.1 || (known.1.is_empty() && c.unit == "1"),
            "{}: {}",
            c.name,
            c.unit
        );
    }
}

/// A tiny reader of our `.vtp`: the XML head, then the appended raw block with a UInt64 byte
/// count before each array. Returns (points, time, arrays: name → (type, components, bytes)).
struct Vtp {
    points: usize,
    time: Option<f64>,
    arrays: Vec<(String, String, usize, Vec<u8>)>,
}

fn attr(tag: &str, name: &str) -> Option<String> {
    let k = format!(" {name}=\"");
    let i = tag.find(&k)? + k.len();
    Some(tag[i..i + tag[i..].find('"')?].to_string())
}

fn read_vtp(p: &Path) -> Vtp {
    let bytes = std::fs::read(p).unwrap();
    let marker = b"<AppendedData encoding=\"raw\">";
    let at = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .expect("appended data");
    let head = std::str::from_utf8(&bytes[..at]).unwrap();
    assert!(head.starts_with("<?xml"), "{}", &head[..40]);
    assert!(head.contains(
        "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">"
    ));
    let us = at
        + marker.len()
        + bytes[at + marker.len()..]
            .iter()
            .position(|b| *b == b'_')
            .unwrap();
    let data = &bytes[us + 1..];
    let piece = &head[head.find("<Piece").unwrap()..];
    let points: usize = attr(piece, "NumberOfPoints").unwrap().parse().unwrap();
    let time = head.find("Name=\"TimeValue\"").map(|i| {
        let rest = &head[i..];
        let a = rest.find('>').unwrap() + 1;
        let b = rest.find("</DataArray>").unwrap();
        rest[a..b].trim().parse::<f64>().unwrap()
    });
    let mut arrays = Vec::new();
    for tag in head.split("<DataArray").skip(1) {
        let tag = &tag[..tag.find('>').unwrap()];
        let Some(off) = attr(tag, "offset") else {
            continue;
        };
        let off: usize = off.parse().unwrap();
        let ty = attr(tag, "type").unwrap();
        let comps: usize = attr(tag, "NumberOfComponents").map_or(1, |c| c.parse().unwrap());
        let name = attr(tag, "Name").unwrap_or_default();
        let len = u64::from_le_bytes(data[off..off + 8].try_into().unwrap()) as usize;
        let size = match ty.as_str() {
            "Float64" | "Int64" => 8,
            "UInt32" | "Int32" => 4,
            "UInt16" => 2,
            "UInt8" => 1,
            t => panic!("type {t}"),
        };
        assert_eq!(len, points * comps * size, "{name}: {len} bytes");
        arrays.push((name, ty, comps, data[off + 8..off + 8 + len].to_vec()));
    }
    // After the last array: the closing tags.
    let tail = String::from_utf8_lossy(&data[data.len() - 40..]);
    assert!(
        tail.contains("</AppendedData>") && tail.contains("</VTKFile>"),
        "{tail}"
    );
    Vtp {
        points,
        time,
        arrays,
    }
}

fn f64s(b: &[u8]) -> Vec<f64> {
    b.chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// Every `.vtp` parses back: one point per particle, every frame column as point data with
/// the right byte count, positions and strains equal to the Parquet frame's, the frame's
/// time; the `.pvd` lists every frame with its time.
#[test]
fn vtk_files_parse_back_and_the_pvd_lists_every_frame() {
    let dir = mg_bare();
    let rd = RunDir::open(dir).unwrap();
    let out = dir.join("vtk-test");
    let files = ecap_ecs::vtk::export_dir(&rd, Some(&out)).unwrap();
    assert_eq!(files.len(), rd.frames.len() + 2, "frames, pvd, boundaries");
    let pvd = std::fs::read_to_string(out.join("frames.pvd")).unwrap();
    assert!(pvd.contains("<VTKFile type=\"Collection\""));
    let sets: Vec<&str> = pvd.lines().filter(|l| l.contains("<DataSet")).collect();
    assert_eq!(sets.len(), rd.frames.len());
    for (ff, line) in rd.frames.iter().zip(&sets) {
        let f = rd.read_frame(ff).unwrap();
        let name = format!("frame_{:05}.vtp", ff.number);
        assert_eq!(attr(line, "file").unwrap(), name);
        let t: f64 = attr(line, "timestep").unwrap().parse().unwrap();
        assert!(
            (t - f.time).abs() <= 1e-12 * f.time.abs().max(1e-30),
            "{t} vs {}",
            f.time
        );
        let v = read_vtp(&out.join(&name));
        assert_eq!(v.points, f.len());
        assert_eq!(v.time, Some(f.time));
        for c in &f.table.columns {
            assert!(
                v.arrays.iter().any(|a| a.0 == c.name),
                "column {} missing",
                c.name
            );
        }
        let pts = v.arrays.iter().find(|a| a.0 == "Points").unwrap();
        assert_eq!(pts.2, 3);
        let xyz = f64s(&pts.3);
        let x = f.table.f64("x").unwrap();
        let y = f.table.f64("y").unwrap();
        for i in 0..f.len() {
            assert_eq!(
                (xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]),
                (x[i], y[i], 0.0)
            );
        }
        let e = v.arrays.iter().find(|a| a.0 == "eq_strain").unwrap();
        assert_eq!(f64s(&e.3), f.table.f64("eq_strain").unwrap());
        let valid = v.arrays.iter().find(|a| a.0 == "valid").unwrap();
        assert_eq!(valid.1, "UInt8");
    }
    let b = read_vtp(&out.join("boundaries.vtp"));
    assert_eq!(
        b.points,
        read_table(&dir.join("boundaries.parquet")).unwrap().rows()
    );
}

/// `compare` puts two runs on the same axes: three PNGs.
#[test]
fn compare_puts_two_runs_on_the_same_axes() {
    let a = RunDir::open(segal()).unwrap();
    let b = RunDir::open(mg_bare()).unwrap();
    let out = mg_bare().join("compare-test");
    let files = curves::compare(&[a, b], &out).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, ["probes.png", "punch_force.png", "energies.png"]);
    for p in &files {
        let (_, _, rgb) = decode_png(p);
        // Two runs: two line colours (tab10 blue and orange) at least.
        let blue = rgb.chunks(3).filter(|c| c == &[31, 119, 180]).count();
        let orange = rgb.chunks(3).filter(|c| c == &[255, 127, 14]).count();
        assert!(
            blue > 50 && orange > 50,
            "{}: {blue} blue, {orange} orange",
            p.display()
        );
    }
}

/// The command line: an unknown field is refused with the allowed columns, a missing or empty
/// directory says what is missing, each with exit code 2, and nothing is drawn; a good call
/// prints the file it wrote.
#[test]
fn render_command_refuses_bad_input_with_exit_code_2() {
    let exe = env!("CARGO_BIN_EXE_ecap-ecs");
    let dir = mg_bare();
    let o = Command::new(exe)
        .args(["render", dir.to_str().unwrap(), "--field", "strain"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("unknown field `strain`") && err.contains("eq_strain"),
        "{err}"
    );
    let missing = dir.join("no-such-run");
    let o = Command::new(exe)
        .args(["render", missing.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no such directory"));
    let empty = dir.join("empty-dir");
    std::fs::create_dir_all(&empty).unwrap();
    for sub in ["render", "curves", "export-vtk"] {
        let o = Command::new(exe)
            .args([sub, empty.to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{sub}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("not an ecap-ecs output directory"),
            "{sub}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let o = Command::new(exe)
        .args([
            "render",
            dir.to_str().unwrap(),
            "--field",
            "damage",
            "--frame",
            "99",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no frame 99"));
    let o = Command::new(exe)
        .args([
            "render",
            dir.to_str().unwrap(),
            "--field",
            "damage",
            "--field",
            "body",
            "--window",
            "-0.012,0.012,-0.012,0.012",
            "--out",
            dir.join("cli-maps").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let printed = String::from_utf8_lossy(&o.stdout);
    assert_eq!(printed.lines().count(), 2, "{printed}");
    for l in printed.lines() {
        assert!(Path::new(l).is_file(), "{l}");
    }
}

/// A scene naming a field that frames do not have is refused, naming the entry and the
/// allowed fields; so is an empty zoom window.
#[test]
fn scene_with_an_unknown_map_field_is_refused() {
    let text = std::fs::read_to_string(common::scene_path("fe_can.ron")).unwrap();
    let ov = vec![(
        "output.maps".to_string(),
        r#"["eq_strain", "strain"]"#.to_string(),
    )];
    let e = ecap_ecs::scene::load_str(&text, "fe_can.ron", &ov)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("output.maps.1") && e.contains("\"strain\""),
        "{e}"
    );
    assert!(e.contains("eq_strain, damage"), "{e}");
    let ov = vec![(
        "output.map_window".to_string(),
        "[0.01, -0.01, 0.0, 0.01]".to_string(),
    )];
    let e = ecap_ecs::scene::load_str(&text, "fe_can.ron", &ov)
        .unwrap_err()
        .to_string();
    assert!(e.contains("output.map_window"), "{e}");
}
