//! `--export vts,vtp`: the quad surface as VTK XML, a StructuredGrid
//! (`.vts`) or PolyData (`.vtp`), ASCII, with the ring values of
//! [`POINT_DATA`] on the points. The helpers below write the parts the two
//! share (header, `DataArray`s, `PointData`).

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::Path;

use crate::core::error::Result;
use crate::core::files::write_atomic;
use crate::export::surface_checks::{POINT_DATA, check_surface};
use crate::mesh::quad::{quad_normal, quads};
use crate::mesh::ringlog::RingSet;

/// One ASCII VTK XML `DataArray` of `Float64`, `per_line` values a line.
fn data_array(
    w: &mut dyn Write,
    attrs: &str,
    components: usize,
    per_line: usize,
    values: impl Iterator<Item = f64>,
) -> io::Result<()> {
    let head = format!("type=\"Float64\"{attrs} NumberOfComponents=\"{components}\"");
    ascii_array(w, &head, per_line, values)
}

/// One ASCII VTK XML `DataArray` of `Int64`.
fn index_array(
    w: &mut dyn Write,
    name: &str,
    per_line: usize,
    values: impl Iterator<Item = usize>,
) -> io::Result<()> {
    ascii_array(
        w,
        &format!("type=\"Int64\" Name=\"{name}\""),
        per_line,
        values,
    )
}

/// An ASCII `DataArray` with the attributes `head`, `per_line` values a line.
fn ascii_array<T: std::fmt::Display>(
    w: &mut dyn Write,
    head: &str,
    per_line: usize,
    values: impl Iterator<Item = T>,
) -> io::Result<()> {
    writeln!(w, "        <DataArray {head} format=\"ascii\">")?;
    for (k, v) in values.enumerate() {
        if k > 0 && k % per_line == 0 {
            writeln!(w)?;
        }
        write!(w, " {v}")?;
    }
    writeln!(w)?;
    writeln!(w, "        </DataArray>")
}

/// The `PointData` of a VTK XML file: each of [`POINT_DATA`] per ring,
/// repeated on the `per_ring` points of the ring.
fn point_data(w: &mut dyn Write, set: &RingSet, per_ring: usize) -> io::Result<()> {
    writeln!(w, "      <PointData Scalars=\"area_mm2\">")?;
    let mut text = String::new(); // dynamic allocation: once per ring and array
    for (name, value) in POINT_DATA {
        writeln!(
            w,
            "        <DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"1\" format=\"ascii\">"
        )?;
        // one line per ring: its value, formatted once, on each of its points
        for l in &set.rings {
            text.clear();
            let _ = write!(text, " {}", value(&l.ring));
            for _ in 0..per_ring {
                w.write_all(text.as_bytes())?;
            }
            writeln!(w)?;
        }
        writeln!(w, "        </DataArray>")?;
    }
    writeln!(w, "      </PointData>")
}
/// The XML declaration, a comment saying what the file holds (ring and
/// node counts, mm, the point numbering: `closing` adds how the seam is
/// closed) and the opening `VTKFile` tag of type `kind`.
fn xml_head(w: &mut dyn Write, kind: &str, set: &RingSet, closing: &str) -> io::Result<()> {
    writeln!(w, "<?xml version=\"1.0\"?>")?;
    writeln!(
        w,
        "<!-- lumenmesh quad surface: {} rings x {} nodes, mm; ring r, node i \
         is point r*N+i{closing}; normals outward -->",
        set.rings.len(),
        set.nodes_per_ring
    )?;
    writeln!(
        w,
        "<VTKFile type=\"{kind}\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">"
    )
}

/// Writes the quad surface as a VTK XML StructuredGrid (`.vts`).
///
/// The surface is a structured grid of dimensions (N+1) × rings × 1: `i`
/// runs around the ring and `j` along the tube. Point `(i, j)` is node
/// `i mod N` of ring `j`: the column `i = N` repeats node 0, so that the
/// grid's cells close the tube (the seam's points are there twice; merge
/// coincident points to get CONTRACTS §3's vertex numbering back). Cell
/// `(i, j)` is quad `(j,i) (j,i+1) (j+1,i+1) (j+1,i)`: the normals point
/// out. Point data: `area_mm2`, `equivalent_diameter_mm`, `arc_length_mm`
/// of each point's ring.
pub fn write_vts(set: &RingSet, path: &Path) -> Result<()> {
    check_surface(set, path)?;
    let n = set.nodes_per_ring;
    let extent = format!("0 {n} 0 {} 0 0", set.rings.len() - 1);
    write_atomic(path, |w| {
        xml_head(w, "StructuredGrid", set, " (i < N) and i = N repeats i = 0")?;
        writeln!(w, "  <StructuredGrid WholeExtent=\"{extent}\">")?;
        writeln!(w, "    <Piece Extent=\"{extent}\">")?;
        point_data(w, set, n + 1)?;
        writeln!(w, "      <Points>")?;
        data_array(
            w,
            "",
            3,
            3,
            set.rings
                .iter()
                .flat_map(|l| (0..=n).flat_map(move |i| l.nodes[i % n])),
        )?;
        writeln!(w, "      </Points>")?;
        writeln!(w, "    </Piece>")?;
        writeln!(w, "  </StructuredGrid>")?;
        writeln!(w, "</VTKFile>")
    })
}

/// Writes the quad surface as VTK XML PolyData (`.vtp`): the points and
/// quads of `mesh.vtk` (CONTRACTS §3), the point data of [`write_vts`], and
/// the unit outward normal of each quad as cell data `Normals`.
pub fn write_vtp(set: &RingSet, path: &Path) -> Result<()> {
    check_surface(set, path)?;
    let n = set.nodes_per_ring;
    let m = set.rings.len();
    let q = (m - 1) * n;
    write_atomic(path, |w| {
        xml_head(w, "PolyData", set, "")?;
        writeln!(w, "  <PolyData>")?;
        writeln!(
            w,
            "    <Piece NumberOfPoints=\"{}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" \
             NumberOfStrips=\"0\" NumberOfPolys=\"{q}\">",
            m * n
        )?;
        point_data(w, set, n)?;
        writeln!(w, "      <CellData Normals=\"Normals\">")?;
        data_array(
            w,
            " Name=\"Normals\"",
            3,
            3,
            quads(m, n).flat_map(|v| {
                let p = v.map(|k| set.node(k / n, k % n));
                quad_normal(p).normalize_or_zero().to_array()
            }),
        )?;
        writeln!(w, "      </CellData>")?;
        writeln!(w, "      <Points>")?;
        data_array(
            w,
            "",
            3,
            3,
            set.rings
                .iter()
                .flat_map(|l| l.nodes.iter().flatten().copied()),
        )?;
        writeln!(w, "      </Points>")?;
        writeln!(w, "      <Polys>")?;
        index_array(w, "connectivity", 4, quads(m, n).flatten())?;
        index_array(w, "offsets", n, (1..=q).map(|k| 4 * k))?;
        writeln!(w, "      </Polys>")?;
        writeln!(w, "    </Piece>")?;
        writeln!(w, "  </PolyData>")?;
        writeln!(w, "</VTKFile>")
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::surface_fixture::{cylinder, empty, read, refusal, write_to_temp};
    use glam::DVec3;
    use std::f64::consts::TAU;

    /// The numbers of a VTK XML `DataArray` whose opening tag contains `tag`.
    fn xml_array(text: &str, tag: &str) -> Vec<f64> {
        let at = text.find(tag).unwrap_or_else(|| panic!("no {tag}"));
        let start = at + text[at..].find('>').unwrap() + 1;
        let end = start + text[start..].find("</DataArray>").unwrap();
        text[start..end]
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect()
    }

    #[test]
    fn vts_is_an_n_plus_one_by_rings_grid_closed_by_its_last_column() {
        let (m, n) = (5, 7);
        let set = cylinder(m, n);
        let (_dir, path) = write_to_temp(write_vts, &set, "mesh.vts");
        let text = read(&path);
        assert!(text.contains(&format!("WholeExtent=\"0 {n} 0 {} 0 0\"", m - 1)));
        let pts = xml_array(&text, "NumberOfComponents=\"3\"");
        assert_eq!(pts.len(), 3 * (n + 1) * m);
        for j in 0..m {
            for i in 0..=n {
                let k = 3 * (j * (n + 1) + i);
                assert_eq!(pts[k..k + 3], set.rings[j].nodes[i % n], "point ({i}, {j})");
            }
        }
        for (name, value) in POINT_DATA {
            let a = xml_array(&text, &format!("Name=\"{name}\""));
            assert_eq!(a.len(), (n + 1) * m, "{name}");
            for (k, v) in a.iter().enumerate() {
                assert_eq!(*v, value(&set.rings[k / (n + 1)].ring), "{name}[{k}]");
            }
        }
        assert!(text.trim_end().ends_with("</VTKFile>"));
    }

    #[test]
    fn vtp_has_the_mesh_topology_and_outward_cell_normals() {
        let (m, n) = (4, 9);
        let set = cylinder(m, n);
        let (_dir, path) = write_to_temp(write_vtp, &set, "mesh.vtp");
        let text = read(&path);
        let q = (m - 1) * n;
        assert!(text.contains(&format!(
            "NumberOfPoints=\"{}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{q}\"",
            m * n
        )));
        let conn = xml_array(&text, "Name=\"connectivity\"");
        let offsets = xml_array(&text, "Name=\"offsets\"");
        assert_eq!(conn.len(), 4 * q);
        assert_eq!(offsets.len(), q);
        assert_eq!(offsets.last(), Some(&(4.0 * q as f64)));
        let want: Vec<f64> = quads(m, n).flatten().map(|k| k as f64).collect();
        assert_eq!(conn, want);
        let normals = xml_array(&text, "Name=\"Normals\"");
        assert_eq!(normals.len(), 3 * q);
        for (c, nrm) in normals.chunks(3).enumerate() {
            let nrm = DVec3::from_slice(nrm);
            // the quad's middle, radially from the axis
            let i = c % n;
            let a = TAU * (i as f64 + 0.5) / n as f64;
            let radial = DVec3::new(a.cos(), a.sin(), 0.0);
            assert!(nrm.dot(radial) > 1.0 - 1e-12, "cell {c}: {nrm}");
        }
        for (name, _) in POINT_DATA {
            assert_eq!(
                xml_array(&text, &format!("Name=\"{name}\"")).len(),
                m * n,
                "{name}"
            );
        }
    }

    #[test]
    fn bad_sets_are_refused_naming_the_file() {
        for write in [write_vts, write_vtp] {
            let e = refusal(write, &empty(6), "mesh.vtp");
            assert!(e.contains("no rings"), "{e}");
        }
        let mut set = cylinder(3, 6);
        set.rings[1].nodes.pop();
        let e = refusal(write_vtp, &set, "mesh.vtp");
        assert!(e.contains("ring 1: 5 nodes, expected 6"), "{e}");
        // a single ring: its points, no face
        let (_dir, path) = write_to_temp(write_vtp, &cylinder(1, 6), "mesh.vtp");
        assert!(read(&path).contains("NumberOfPolys=\"0\""));
    }
}
