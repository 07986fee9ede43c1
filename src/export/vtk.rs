//! Legacy VTK outputs every run writes: `mesh.vtk` (POLYDATA quads, mm),
//! `mesh.stl` (binary, two triangles per quad) and `centerline.vtk`
//! (polyline with area and equivalent diameter), streamed from the ring log.

use std::io::Write;
use std::path::Path;

use glam::DVec3;

use crate::core::error::Result;
use crate::core::files::write_atomic;
use crate::mesh::quad::{quad, quads};
use crate::mesh::ringlog::{RingEntry, RingLine, log_entries, log_rings_of};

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
    let quad_count = rings.saturating_sub(1) * n;
    let read = || log_rings_of(log, rings, n);
    let parse = |r: Result<RingLine>| -> Result<Vec<[f64; 3]>> { Ok(r?.nodes) };
    write_atomic(vtk, |w| {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(w, "lumenmesh quad mesh ({rings} rings x {n} nodes, mm)")?;
        writeln!(w, "ASCII\nDATASET POLYDATA")?;
        writeln!(w, "POINTS {} double", rings * n)?;
        for line in read().map_err(std::io::Error::other)? {
            for v in parse(line).map_err(std::io::Error::other)? {
                writeln!(w, "{:.9} {:.9} {:.9}", v[0], v[1], v[2])?;
            }
        }
        writeln!(w, "POLYGONS {} {}", quad_count, quad_count * 5)?;
        for [a, b, c, d] in quads(rings, n) {
            writeln!(w, "4 {a} {b} {c} {d}")?;
        }
        Ok(())
    })?;
    write_atomic(stl, |w| {
        let mut header = [0u8; 80];
        let text = b"lumenmesh binary STL, mm";
        header[..text.len()].copy_from_slice(text);
        w.write_all(&header)?;
        w.write_all(&((2 * quad_count) as u32).to_le_bytes())?;
        let mut prev: Option<Vec<DVec3>> = None;
        for line in read().map_err(std::io::Error::other)? {
            let cur: Vec<DVec3> = parse(line)
                .map_err(std::io::Error::other)?
                .into_iter()
                .map(DVec3::from_array)
                .collect();
            if let Some(p) = &prev {
                // the two rings in hand as rings 0 and 1 of a two-ring tube,
                // so that quad(1, i, n) gives the corners of this band's quads
                let pair = [p.as_slice(), cur.as_slice()];
                for i in 0..n {
                    // the quad as two triangles, (q0 q1 q2) and (q0 q2 q3)
                    let q = quad(1, i, n).map(|k| pair[k / n][k % n]);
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
/// diameter as point data: from the first `count` rings of the ring log,
/// streamed (memory independent of the study's length).
pub fn write_centerline_vtk(path: &Path, log: &Path, count: usize) -> Result<()> {
    let each = |w: &mut dyn Write, f: &dyn Fn(&RingEntry) -> String| -> std::io::Result<()> {
        for r in log_entries(log, count).map_err(std::io::Error::other)? {
            let r = r.map_err(std::io::Error::other)?;
            writeln!(w, "{}", f(&r))?;
        }
        Ok(())
    };
    write_atomic(path, |w| {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(w, "lumenmesh centerline (ring centres, mm)")?;
        writeln!(w, "ASCII\nDATASET POLYDATA")?;
        writeln!(w, "POINTS {count} double")?;
        each(w, &|r| {
            format!("{:.9} {:.9} {:.9}", r.center[0], r.center[1], r.center[2])
        })?;
        writeln!(w, "LINES 1 {}", count + 1)?;
        write!(w, "{count}")?;
        for k in 0..count {
            write!(w, " {k}")?;
        }
        writeln!(w)?;
        writeln!(w, "POINT_DATA {count}")?;
        writeln!(w, "SCALARS area_mm2 double 1\nLOOKUP_TABLE default")?;
        each(w, &|r| format!("{:.9}", r.area_mm2))?;
        writeln!(
            w,
            "SCALARS equivalent_diameter_mm double 1\nLOOKUP_TABLE default"
        )?;
        each(w, &|r| format!("{:.9}", r.equivalent_diameter_mm))?;
        Ok(())
    })
}
