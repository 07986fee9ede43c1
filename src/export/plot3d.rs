//! The Plot3D export of the hexahedral O-grid mesh ([`crate::mesh::hex`]):
//! a whole multi-block ASCII grid, one block per O-grid block, mm, as
//! `plot3dToFoam -noBlank` reads it. Written atomically (`*.tmp`, then
//! rename).

use std::path::Path;

use crate::core::error::Result;
use crate::core::files::write_atomic;
use crate::mesh::hex::HexMesh;

/// Writes the mesh as a whole multi-block ASCII Plot3D grid (mm): the
/// number of blocks, each block's point counts `ni nj nk` (ξ along the
/// tube, η around, ζ across), then per block all x, all y, all z with ξ
/// fastest, at full precision (17 significant digits). No blanking, so
/// `plot3dToFoam -noBlank` reads it (with `-scale 0.001` for metres).
/// Points shared by two blocks are written from the same value, so that
/// converters merging coincident points merge them exactly.
pub fn write_plot3d(hex: &HexMesh, path: &Path) -> Result<()> {
    let _span = tracing::info_span!("write_plot3d").entered();
    write_atomic(path, |w| {
        writeln!(w, "{}", hex.blocks.len())?;
        for b in &hex.blocks {
            writeln!(w, "{} {} {}", b.dims[0], b.dims[1], b.dims[2])?;
        }
        for b in &hex.blocks {
            for axis in 0..3 {
                for (k, &v) in b.points.iter().enumerate() {
                    let x = hex.points[v as usize][axis];
                    let sep = if k % 4 == 3 || k + 1 == b.points.len() {
                        "\n"
                    } else {
                        " "
                    };
                    write!(w, "{x:.16e}{sep}")?;
                }
            }
        }
        Ok(())
    })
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
    fn plot3d_blocks_hold_every_cell_and_exact_points() {
        let hex = build(&cylinder(16, 4, 2.0, 3.0), &HexConfig::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.p3d");
        write_plot3d(&hex, &path).unwrap();
        let v = numbers(&std::fs::read_to_string(&path).unwrap());
        let nb = v[0] as usize;
        assert_eq!(nb, 5);
        let dims: Vec<[usize; 3]> = (0..nb)
            .map(|b| [0, 1, 2].map(|k| v[1 + 3 * b + k] as usize))
            .collect();
        let cells: usize = dims
            .iter()
            .map(|d| (d[0] - 1) * (d[1] - 1) * (d[2] - 1))
            .sum();
        assert_eq!(cells, hex.cells.len());
        let mut at = 1 + 3 * nb;
        for (b, d) in hex.blocks.iter().zip(&dims) {
            let np = d[0] * d[1] * d[2];
            for axis in 0..3 {
                for (k, &p) in b.points.iter().enumerate() {
                    assert_eq!(v[at + axis * np + k], hex.points[p as usize][axis]);
                }
            }
            at += 3 * np;
        }
        assert_eq!(at, v.len());
    }
}
