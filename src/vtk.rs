//! ParaView files: each frame as VTK XML PolyData (`.vtp`, one vertex per particle, every
//! frame column as point data, appended raw binary, little-endian, UInt64 block headers) and a
//! `.pvd` collection with the frames' times, converted from the written Parquet frames, so any
//! output directory can be opened after the fact (`ecap-ecs export-vtk DIR`).
//!
//! Layout: `DIR/vtk/frames.pvd` (open this in ParaView: File → Open, then Apply),
//! `DIR/vtk/frame_NNNNN.vtp`, and `DIR/vtk/boundaries.vtp` (die, punch at its start, walls).
//! String columns (`body`, `material`, `boundary`) become Int32 class indices whose names, with
//! the columns' units, are listed in an XML comment at the top of each file; `valid` is UInt8
//! (1 valid, 0 failed); `velocity` is added as a 3-component vector for glyphs. Each frame
//! carries its time as the field-data array `TimeValue`.

use crate::export::{ColumnData, Table};
use crate::render::{Frame, RunDir};
use anyhow::Context;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The appended-data block under construction.
#[derive(Default)]
struct Appended {
    data: Vec<u8>,
}

impl Appended {
    /// Appends one array (a UInt64 byte count, then the bytes); returns its offset.
    fn push(&mut self, bytes: &[u8]) -> usize {
        let off = self.data.len();
        self.data.extend((bytes.len() as u64).to_le_bytes());
        self.data.extend(bytes);
        off
    }
}

fn f64_bytes(v: impl Iterator<Item = f64>) -> Vec<u8> {
    v.flat_map(|x| x.to_le_bytes()).collect()
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace("--", "- -")
}

/// Point-data arrays of a table's columns (all but the skipped ones).
fn point_arrays(t: &Table, skip: &[&str], ap: &mut Appended, xml: &mut String, notes: &mut String) {
    for c in &t.columns {
        if skip.contains(&c.name.as_str()) {
            continue;
        }
        let name = xml_escape(&c.name);
        let (ty, bytes): (&str, Vec<u8>) = match &c.data {
            ColumnData::F64(v) => ("Float64", f64_bytes(v.iter().copied())),
            ColumnData::U32(v) => ("UInt32", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            ColumnData::U16(v) => ("UInt16", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            ColumnData::Bool(v) => ("UInt8", v.iter().map(|b| u8::from(*b)).collect()),
            ColumnData::Str(v) => {
                let mut classes: Vec<&str> = Vec::new();
                let codes: Vec<u8> = v
                    .iter()
                    .flat_map(|s| {
                        let k = match classes.iter().position(|c| c == s) {
                            Some(k) => k,
                            None => {
                                classes.push(s);
                                classes.len() - 1
                            }
                        } as i32;
                        k.to_le_bytes()
                    })
                    .collect();
                let list: Vec<String> = classes
                    .iter()
                    .enumerate()
                    .map(|(k, c)| format!("{k} = {}", xml_escape(c)))
                    .collect();
                let _ = writeln!(notes, "  {name}: {}", list.join(", "));
                ("Int32", codes)
            }
        };
        let off = ap.push(&bytes);
        let unit = if c.unit.is_empty() {
            String::new()
        } else {
            format!(" (unit {})", xml_escape(&c.unit))
        };
        let _ = writeln!(
            xml,
            "        <DataArray type=\"{ty}\" Name=\"{name}\" format=\"appended\" offset=\"{off}\"/>"
        );
        if !unit.is_empty() {
            let _ = writeln!(notes, "  {name}{unit}");
        }
    }
}

/// Writes points (x, y, 0) with vertex cells and the given point data as a `.vtp`.
fn write_polydata(
    path: &Path,
    x: &[f64],
    y: &[f64],
    table: &Table,
    time: Option<f64>,
    extra_vectors: &[(&str, &[f64], &[f64])],
) -> anyhow::Result<()> {
    let n = x.len();
    let mut ap = Appended::default();
    let mut pd = String::new();
    let mut notes = String::new();
    point_arrays(table, &[], &mut ap, &mut pd, &mut notes);
    for (name, a, b) in extra_vectors {
        let off = ap.push(&f64_bytes(
            a.iter().zip(*b).flat_map(|(p, q)| [*p, *q, 0.0]),
        ));
        let _ = writeln!(
            pd,
            "        <DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"3\" format=\"appended\" offset=\"{off}\"/>"
        );
    }
    let pts = ap.push(&f64_bytes(x.iter().zip(y).flat_map(|(p, q)| [*p, *q, 0.0])));
    let conn = ap.push(
        &(0..n as i64)
            .flat_map(|k| k.to_le_bytes())
            .collect::<Vec<u8>>(),
    );
    let offs = ap.push(
        &(1..=n as i64)
            .flat_map(|k| k.to_le_bytes())
            .collect::<Vec<u8>>(),
    );
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str("<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n");
    if !notes.is_empty() {
        let _ = writeln!(
            s,
            "<!-- written by ecap-ecs; string columns as class indices, units:\n{notes}-->"
        );
    }
    s.push_str("  <PolyData>\n");
    if let Some(t) = time {
        let _ = writeln!(
            s,
            "    <FieldData>\n      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{t:e}</DataArray>\n    </FieldData>"
        );
    }
    let _ = writeln!(
        s,
        "    <Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"{n}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">"
    );
    s.push_str("      <PointData>\n");
    s.push_str(&pd);
    s.push_str("      </PointData>\n");
    let _ = writeln!(
        s,
        "      <Points>\n        <DataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\" format=\"appended\" offset=\"{pts}\"/>\n      </Points>"
    );
    let _ = writeln!(
        s,
        "      <Verts>\n        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"appended\" offset=\"{conn}\"/>\n        <DataArray type=\"Int64\" Name=\"offsets\" format=\"appended\" offset=\"{offs}\"/>\n      </Verts>"
    );
    s.push_str("    </Piece>\n  </PolyData>\n  <AppendedData encoding=\"raw\">\n   _");
    let mut bytes = s.into_bytes();
    bytes.extend(&ap.data);
    bytes.extend(b"\n  </AppendedData>\n</VTKFile>\n");
    write_atomic(path, &bytes)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot rename to {}", path.display()))
}

/// Writes one frame as a `.vtp`.
pub fn write_frame(frame: &Frame, path: &Path) -> anyhow::Result<()> {
    let x = frame.table.f64("x").context("frame without x")?;
    let y = frame.table.f64("y").context("frame without y")?;
    let mut extra: Vec<(&str, &[f64], &[f64])> = Vec::new();
    if let (Some(vx), Some(vy)) = (frame.table.f64("vx"), frame.table.f64("vy")) {
        extra.push(("velocity", vx, vy));
    }
    write_polydata(path, x, y, &frame.table, Some(frame.time), &extra)
}

/// Converts every frame of a run into `out` (default `DIR/vtk`): `frame_NNNNN.vtp`, the
/// `frames.pvd` collection, and `boundaries.vtp`; returns the files written.
pub fn export_dir(rd: &RunDir, out: Option<&Path>) -> anyhow::Result<Vec<PathBuf>> {
    if rd.frames.is_empty() {
        anyhow::bail!(
            "{}: no frames (frames/frame_NNNNN.parquet) to convert",
            rd.path.display()
        );
    }
    let out = out.map_or_else(|| rd.path.join("vtk"), Path::to_path_buf);
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut files = Vec::new();
    let mut pvd = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for ff in &rd.frames {
        let f = rd.read_frame(ff)?;
        let name = format!("frame_{:05}.vtp", ff.number);
        let p = out.join(&name);
        write_frame(&f, &p)?;
        let _ = writeln!(
            pvd,
            "    <DataSet timestep=\"{:e}\" group=\"\" part=\"0\" file=\"{name}\"/>",
            f.time
        );
        files.push(p);
    }
    pvd.push_str("  </Collection>\n</VTKFile>\n");
    let pp = out.join("frames.pvd");
    write_atomic(&pp, pvd.as_bytes())?;
    files.push(pp);
    if let Some(b) = rd.boundaries()
        && let (Some(x), Some(y)) = (b.f64("x"), b.f64("y"))
    {
        let p = out.join("boundaries.vtp");
        write_polydata(&p, x, y, &b, None, &[])?;
        files.push(p);
    }
    Ok(files)
}
