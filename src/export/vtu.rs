//! The VTU export of the hexahedral O-grid mesh ([`crate::mesh::hex`]):
//! VTK XML UnstructuredGrid (ASCII), hexahedra (type 12), mm, with the wall
//! distance and wall layer per point and the block and band per cell.
//! Written atomically (`*.tmp`, then rename).

use std::io::{self, Write};
use std::path::Path;

use crate::core::error::Result;
use crate::core::files::write_atomic;
use crate::mesh::hex::{HexMesh, wall_distance_mm};

/// Writes the mesh as a VTK XML UnstructuredGrid (ASCII, mm): hexahedra
/// (cell type 12), point data `wall_distance_mm` and `wall_layer` (cells
/// between the point and the wall), cell data `block` (0 = core, 1–4 the
/// outer blocks) and `band` (the ring pair the cell joins).
pub fn write_vtu(hex: &HexMesh, path: &Path) -> Result<()> {
    write_vtu_with(hex, path, &[])
}

/// One cell array more for [`write_vtu_with`]: `components` values per
/// cell, cell by cell.
pub struct CellField<'a> {
    pub name: &'a str,
    pub components: usize,
    pub values: &'a [f64],
}

/// As [`write_vtu`], with `fields` as more cell data (a flow's pressure
/// and velocity, say).
pub fn write_vtu_with(hex: &HexMesh, path: &Path, fields: &[CellField<'_>]) -> Result<()> {
    let _span = tracing::info_span!("write_vtu").entered();
    let dist = wall_distance_mm(hex);
    write_atomic(path, |w| {
        writeln!(w, "<?xml version=\"1.0\"?>")?;
        writeln!(
            w,
            "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">"
        )?;
        writeln!(w, "<UnstructuredGrid>")?;
        writeln!(
            w,
            "<Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
            hex.points.len(),
            hex.cells.len()
        )?;
        writeln!(w, "<PointData Scalars=\"wall_distance_mm\">")?;
        array(w, "Float64", "wall_distance_mm", 1, dist.iter())?;
        array(w, "Int32", "wall_layer", 1, hex.wall_layer.iter())?;
        writeln!(w, "</PointData>")?;
        writeln!(w, "<CellData Scalars=\"block\">")?;
        array(w, "Int32", "block", 1, hex.cell_block.iter())?;
        let c2 = hex.cells_per_section;
        let bands: Vec<usize> = (0..hex.cells.len()).map(|c| c / c2).collect();
        array(w, "Int32", "band", 1, bands.iter())?;
        for f in fields {
            array(w, "Float64", f.name, f.components, f.values.iter())?;
        }
        writeln!(w, "</CellData>")?;
        writeln!(w, "<Points>")?;
        array(
            w,
            "Float64",
            "Points",
            3,
            hex.points.iter().flat_map(|p| p.to_array()),
        )?;
        writeln!(w, "</Points>")?;
        writeln!(w, "<Cells>")?;
        array(w, "Int64", "connectivity", 1, hex.cells.iter().flatten())?;
        array(
            w,
            "Int64",
            "offsets",
            1,
            (1..=hex.cells.len()).map(|c| 8 * c),
        )?;
        array(
            w,
            "UInt8",
            "types",
            1,
            std::iter::repeat_n(12u8, hex.cells.len()),
        )?;
        writeln!(w, "</Cells>")?;
        writeln!(w, "</Piece>")?;
        writeln!(w, "</UnstructuredGrid>")?;
        writeln!(w, "</VTKFile>")
    })
}

fn array<T: std::fmt::Display>(
    w: &mut dyn Write,
    ty: &str,
    name: &str,
    components: usize,
    values: impl IntoIterator<Item = T>,
) -> io::Result<()> {
    writeln!(
        w,
        "<DataArray type=\"{ty}\" Name=\"{name}\" NumberOfComponents=\"{components}\" format=\"ascii\">"
    )?;
    // Three points, or eight scalars, a line.
    let per_line = if components == 3 { 9 } else { 8 };
    for (k, v) in values.into_iter().enumerate() {
        if k > 0 {
            w.write_all(if k % per_line == 0 { b"\n" } else { b" " })?;
        }
        write!(w, "{v}")?;
    }
    writeln!(w, "\n</DataArray>")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::config::HexConfig;
    use crate::mesh::hex::{
        build,
        tests::{cylinder, numbers},
    };

    #[test]
    fn vtu_has_hexahedra_and_arrays() {
        let hex = build(&cylinder(16, 3, 2.0, 2.0), &HexConfig::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.vtu");
        write_vtu(&hex, &path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains(&format!(
            "NumberOfPoints=\"{}\" NumberOfCells=\"{}\"",
            hex.points.len(),
            hex.cells.len()
        )));
        for name in ["wall_distance_mm", "wall_layer", "block", "connectivity"] {
            assert!(text.contains(&format!("Name=\"{name}\"")), "{name}");
        }
        let types = text.split("Name=\"types\"").nth(1).unwrap();
        let types = &types[types.find('>').unwrap() + 1..types.find("</DataArray>").unwrap()];
        assert_eq!(numbers(types).len(), hex.cells.len());
        assert!(numbers(types).iter().all(|&t| t == 12.0));
        // The wall distance grows inward from 0 on the wall.
        let d = wall_distance_mm(&hex);
        assert!(d[..16].iter().all(|&x| x == 0.0));
        let core = hex.points_per_section - 1;
        assert!(d[core] > 0.5);
    }
}
