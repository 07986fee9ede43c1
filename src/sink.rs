//! Outputs: the ring log (`rings.jsonl`, appended and flushed per ring),
//! `mesh.vtk` (legacy VTK POLYDATA quads), `mesh.stl` (binary, two
//! triangles per quad), `centerline.vtk` (polyline with area and equivalent
//! diameter) and `report.json`. Whole files are written under a temporary
//! name and renamed, so a reader never sees half a file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::mesh::QuadMesh;
use crate::report::RingLine;
use crate::ring::Ring;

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

/// Legacy VTK POLYDATA of the quad mesh (points in mm).
pub fn write_mesh_vtk(path: &Path, mesh: &QuadMesh) -> Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(
            w,
            "lumenmesh quad mesh ({} rings x {} nodes, mm)",
            mesh.rings(),
            mesh.nodes_per_ring
        )?;
        writeln!(w, "ASCII\nDATASET POLYDATA")?;
        writeln!(w, "POINTS {} double", mesh.vertices.len())?;
        for v in &mesh.vertices {
            writeln!(w, "{:.9} {:.9} {:.9}", v.x, v.y, v.z)?;
        }
        writeln!(w, "POLYGONS {} {}", mesh.quads.len(), mesh.quads.len() * 5)?;
        for q in &mesh.quads {
            writeln!(w, "4 {} {} {} {}", q[0], q[1], q[2], q[3])?;
        }
        Ok(())
    })
}

/// Binary STL, two triangles per quad, facet normals outward.
pub fn write_mesh_stl(path: &Path, mesh: &QuadMesh) -> Result<()> {
    write_atomic(path, |w| {
        let mut header = [0u8; 80];
        let text = b"lumenmesh binary STL, mm";
        header[..text.len()].copy_from_slice(text);
        w.write_all(&header)?;
        let tris: Vec<[u32; 3]> = mesh.triangles().collect();
        w.write_all(&(tris.len() as u32).to_le_bytes())?;
        for t in &tris {
            let [a, b, c] = t.map(|k| mesh.vertices[k as usize]);
            let n = (b - a).cross(c - a).normalize_or_zero();
            for v in [n, a, b, c] {
                for x in [v.x, v.y, v.z] {
                    w.write_all(&(x as f32).to_le_bytes())?;
                }
            }
            w.write_all(&[0, 0])?;
        }
        Ok(())
    })
}

/// The centerline through the ring centres, with area and equivalent
/// diameter as point data.
pub fn write_centerline_vtk(path: &Path, rings: &[Ring]) -> Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(w, "lumenmesh centerline (ring centres, mm)")?;
        writeln!(w, "ASCII\nDATASET POLYDATA")?;
        writeln!(w, "POINTS {} double", rings.len())?;
        for r in rings {
            writeln!(w, "{:.9} {:.9} {:.9}", r.center.x, r.center.y, r.center.z)?;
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
            writeln!(w, "{:.9}", r.equivalent_diameter_mm())?;
        }
        Ok(())
    })
}

/// Any serialisable value as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| Error::bad_file(path, e.to_string()))?;
    write_atomic(path, |w| w.write_all(text.as_bytes()))
}
