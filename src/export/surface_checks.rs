//! What the surface and table exports share: the checks a ring set passes
//! before any of them is written, and the per-ring values those checks
//! cover (the point data of the VTK files).
//!
//! The writers are one module per format: [`vtkxml`](super::vtkxml) (`vts`,
//! `vtp`), [`ply`](super::ply), [`obj`](super::obj), [`csv`](super::csv)
//! (one row per ring) and [`plot`](super::plot) (SVG area profile). Every
//! surface has CONTRACTS §3's topology, [`crate::mesh::quad::quad`]: ring `r`,
//! node `i` is vertex `r·N + i`, so the vertices of each face run
//! counter-clockwise seen from outside and the normals point out of the
//! lumen. Points are in the frame of the ring log (report.json's `frame`),
//! mm. Numbers are written in full precision (the shortest decimal that
//! reads back to the same `f64`).
//!
//! Each writer takes the [`RingSet`] and the file to write, writes it
//! atomically ([`write_atomic`](crate::core::files::write_atomic): a reader
//! never sees half a file) and names the file in its errors. A surface
//! needs at least one ring of at least 3 nodes, all finite; a set of one
//! ring gives its points and no face.

use std::path::Path;

use crate::core::error::{Error, Result};
use crate::mesh::ringlog::RingEntry;
use crate::mesh::ringlog::RingSet;

/// One figure of a ring.
pub(crate) type RingValue = fn(&RingEntry) -> f64;

/// The per-ring values every VTK export carries as point data (each ring's
/// value repeated on its nodes).
pub(crate) const POINT_DATA: [(&str, RingValue); 3] = [
    ("area_mm2", |r| r.area_mm2),
    ("equivalent_diameter_mm", |r| r.equivalent_diameter_mm),
    ("arc_length_mm", |r| r.arc_length_mm),
];

/// Refuses a set that cannot make a surface: no ring, fewer than 3 nodes,
/// a ring of the wrong size, a coordinate or point-data value not finite.
pub(crate) fn check_surface(set: &RingSet, path: &Path) -> Result<()> {
    if set.rings.is_empty() {
        return Err(Error::bad_file(path, "no rings to export"));
    }
    check_rings(set, path)
}

/// The checks of [`check_surface`] that do not need a ring.
pub(crate) fn check_rings(set: &RingSet, path: &Path) -> Result<()> {
    let n = set.nodes_per_ring;
    if n < 3 {
        return Err(Error::bad_file(
            path,
            format!("{n} nodes per ring: a ring needs at least 3"),
        ));
    }
    for (r, line) in set.rings.iter().enumerate() {
        let bad = |what: String| Error::bad_file(path, format!("ring {r}: {what}"));
        if line.nodes.len() != n {
            return Err(bad(format!("{} nodes, expected {n}", line.nodes.len())));
        }
        if let Some(i) = line
            .nodes
            .iter()
            .position(|p| !p.iter().all(|x| x.is_finite()))
        {
            return Err(bad(format!("node {i} is not finite: {:?}", line.nodes[i])));
        }
        if !line.ring.center.iter().all(|x| x.is_finite()) {
            return Err(bad(format!("centre is not finite: {:?}", line.ring.center)));
        }
        for (name, value) in POINT_DATA {
            let v = value(&line.ring);
            if !v.is_finite() {
                return Err(bad(format!("{name} is not finite: {v}")));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::surface_fixture::cylinder;

    #[test]
    fn bad_sets_are_refused_naming_the_file() {
        let path = Path::new("out/mesh.vtp");
        let empty = RingSet {
            nodes_per_ring: 6,
            rings: Vec::new(),
        };
        let e = check_surface(&empty, path).unwrap_err().to_string();
        assert!(e.contains("mesh.vtp") && e.contains("no rings"), "{e}");
        check_rings(&empty, path).unwrap();
        let e = check_rings(&cylinder(2, 2), path).unwrap_err().to_string();
        assert!(
            e.contains("2 nodes per ring: a ring needs at least 3"),
            "{e}"
        );
        let mut set = cylinder(3, 6);
        set.rings[1].nodes.pop();
        let e = check_surface(&set, path).unwrap_err().to_string();
        assert!(e.contains("mesh.vtp") && e.contains("ring 1: 5 nodes, expected 6"));
        let mut set = cylinder(3, 6);
        set.rings[2].nodes[4][1] = f64::NAN;
        let e = check_surface(&set, path).unwrap_err().to_string();
        assert!(e.contains("ring 2: node 4 is not finite"), "{e}");
        let mut set = cylinder(3, 6);
        set.rings[1].ring.center[0] = f64::NAN;
        let e = check_rings(&set, path).unwrap_err().to_string();
        assert!(e.contains("ring 1: centre is not finite"), "{e}");
        let mut set = cylinder(3, 6);
        set.rings[0].ring.area_mm2 = f64::INFINITY;
        let e = check_rings(&set, path).unwrap_err().to_string();
        assert!(e.contains("ring 0: area_mm2 is not finite"), "{e}");
        check_surface(&cylinder(1, 6), path).unwrap();
    }
}
