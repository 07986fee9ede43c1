//! Outputs: the ring log (`rings.jsonl`, appended and flushed per ring),
//! `mesh.vtk` (legacy VTK POLYDATA quads), `mesh.stl` (binary, two
//! triangles per quad), `centerline.vtk` (polyline with area and equivalent
//! diameter) and `report.json`. Whole files are written under a temporary
//! name and renamed, so a reader never sees half a file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use glam::DVec3;

use crate::report::{RingEntry, RingLine};
use crate::ring::Ring;

/// The files every run writes into its output folder.
pub const OUTPUT_FILES: [&str; 5] = [
    "mesh.vtk",
    "mesh.stl",
    "centerline.vtk",
    "report.json",
    "rings.jsonl",
];

/// Creates the output folder, or explains why it cannot be one.
pub fn prepare_out_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::bad_file(
            dir,
            "output path exists and is not a folder",
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Writes a file atomically: `path.tmp`, then rename.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = PathBuf::from(format!("{}.tmp", path.display()));
    let file = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let mut w = BufWriter::new(file);
    fill(&mut w).map_err(|e| Error::io(&tmp, e))?;
    let file = w
        .into_inner()
        .map_err(|e| Error::io(&tmp, e.into_error()))?;
    file.sync_all().map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// The append-only ring log, one JSON object per line, flushed per ring.
pub struct RingLog {
    path: PathBuf,
    file: BufWriter<File>,
}

impl RingLog {
    /// Starts a new log (truncating an old one).
    pub fn create(path: &Path) -> Result<Self> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        Ok(RingLog {
            path: path.to_path_buf(),
            file: BufWriter::new(file),
        })
    }

    pub fn append(&mut self, ring: &Ring) -> Result<()> {
        let line = serde_json::to_string(&RingLine::new(ring))
            .map_err(|e| Error::bad_file(&self.path, e.to_string()))?;
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.write_all(b"\n"))
            .and_then(|_| self.file.flush())
            .map_err(|e| Error::io(&self.path, e))
    }
}

/// Writes `mesh.vtk` (legacy VTK POLYDATA, quads, mm) and `mesh.stl`
/// (binary, two triangles per quad, normals outward) from the ring log, one
/// line at a time: memory stays bounded however long the study. `rings` is
/// the number of rings the log holds, `n` the nodes per ring.
pub fn write_mesh_from_log(
    log: &Path,
    vtk: &Path,
    stl: &Path,
    rings: usize,
    n: usize,
) -> Result<()> {
    let quads = rings.saturating_sub(1) * n;
    let read = || -> Result<std::io::Lines<std::io::BufReader<File>>> {
        let f = File::open(log).map_err(|e| Error::io(log, e))?;
        Ok(std::io::BufRead::lines(std::io::BufReader::new(f)))
    };
    let parse = |line: std::io::Result<String>| -> Result<Vec<[f64; 3]>> {
        let line = line.map_err(|e| Error::io(log, e))?;
        let r: RingLine = serde_json::from_str(&line)
            .map_err(|e| Error::bad_file(log, format!("bad ring line: {e}")))?;
        if r.nodes.len() != n {
            return Err(Error::bad_file(
                log,
                format!(
                    "ring {} has {} nodes, expected {n}",
                    r.ring.index,
                    r.nodes.len()
                ),
            ));
        }
        Ok(r.nodes)
    };
    write_atomic(vtk, |w| {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(w, "lumenmesh quad mesh ({rings} rings x {n} nodes, mm)")?;
        writeln!(w, "ASCII\nDATASET POLYDATA")?;
        writeln!(w, "POINTS {} double", rings * n)?;
        for line in read().map_err(std::io::Error::other)?.take(rings) {
            for v in parse(line).map_err(std::io::Error::other)? {
                writeln!(w, "{:.9} {:.9} {:.9}", v[0], v[1], v[2])?;
            }
        }
        writeln!(w, "POLYGONS {} {}", quads, quads * 5)?;
        for r in 1..rings {
            for i in 0..n {
                let (a, b) = ((r - 1) * n, r * n);
                writeln!(
                    w,
                    "4 {} {} {} {}",
                    a + i,
                    a + (i + 1) % n,
                    b + (i + 1) % n,
                    b + i
                )?;
            }
        }
        Ok(())
    })?;
    write_atomic(stl, |w| {
        let mut header = [0u8; 80];
        let text = b"lumenmesh binary STL, mm";
        header[..text.len()].copy_from_slice(text);
        w.write_all(&header)?;
        w.write_all(&((2 * quads) as u32).to_le_bytes())?;
        let mut prev: Option<Vec<DVec3>> = None;
        for line in read().map_err(std::io::Error::other)?.take(rings) {
            let cur: Vec<DVec3> = parse(line)
                .map_err(std::io::Error::other)?
                .into_iter()
                .map(DVec3::from_array)
                .collect();
            if let Some(p) = &prev {
                for i in 0..n {
                    // quad (r-1,i) (r-1,i+1) (r,i+1) (r,i) as two triangles
                    let q = [p[i], p[(i + 1) % n], cur[(i + 1) % n], cur[i]];
                    for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                        let nrm = (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero();
                        for v in [nrm, t[0], t[1], t[2]] {
                            for x in [v.x, v.y, v.z] {
                                w.write_all(&(x as f32).to_le_bytes())?;
                            }
                        }
                        w.write_all(&[0, 0])?;
                    }
                }
            }
            prev = Some(cur);
        }
        Ok(())
    })
}

/// The centerline through the ring centres, with area and equivalent
/// diameter as point data.
pub fn write_centerline_vtk(path: &Path, rings: &[RingEntry]) -> Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(w, "lumenmesh centerline (ring centres, mm)")?;
        writeln!(w, "ASCII\nDATASET POLYDATA")?;
        writeln!(w, "POINTS {} double", rings.len())?;
        for r in rings {
            writeln!(
                w,
                "{:.9} {:.9} {:.9}",
                r.center[0], r.center[1], r.center[2]
            )?;
        }
        writeln!(w, "LINES 1 {}", rings.len() + 1)?;
        write!(w, "{}", rings.len())?;
        for k in 0..rings.len() {
            write!(w, " {k}")?;
        }
        writeln!(w)?;
        writeln!(w, "POINT_DATA {}", rings.len())?;
        writeln!(w, "SCALARS area_mm2 double 1\nLOOKUP_TABLE default")?;
        for r in rings {
            writeln!(w, "{:.9}", r.area_mm2)?;
        }
        writeln!(
            w,
            "SCALARS equivalent_diameter_mm double 1\nLOOKUP_TABLE default"
        )?;
        for r in rings {
            writeln!(w, "{:.9}", r.equivalent_diameter_mm)?;
        }
        Ok(())
    })
}

/// Any serialisable value as pretty JSON, atomically (streamed: no copy of
/// the whole text in memory).
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(w, value).map_err(std::io::Error::other)
    })
}
