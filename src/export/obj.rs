//! `--export obj`: the quad surface as Wavefront OBJ.

use std::path::Path;

use crate::core::error::Result;
use crate::core::files::write_atomic;
use crate::export::surface_checks::check_surface;
use crate::mesh::quad::quads;
use crate::mesh::ringlog::RingSet;

/// Writes the quad surface as Wavefront OBJ (`.obj`): a comment header,
/// `v x y z` (mm) in CONTRACTS §3's order, then `f` quads with 1-based
/// indices, counter-clockwise seen from outside.
pub fn write_obj(set: &RingSet, path: &Path) -> Result<()> {
    check_surface(set, path)?;
    let n = set.nodes_per_ring;
    let m = set.rings.len();
    write_atomic(path, |w| {
        writeln!(w, "# lumenmesh quad surface (Wavefront OBJ)")?;
        writeln!(w, "# {m} rings x {n} nodes per ring, mm")?;
        writeln!(
            w,
            "# vertex r*{n}+i+1 is ring r, node i; {} quads, counter-clockwise seen from outside",
            (m - 1) * n
        )?;
        writeln!(w, "o lumen")?;
        for p in set.rings.iter().flat_map(|l| &l.nodes) {
            writeln!(w, "v {} {} {}", p[0], p[1], p[2])?;
        }
        for [a, b, c, d] in quads(m, n) {
            writeln!(w, "f {} {} {} {}", a + 1, b + 1, c + 1, d + 1)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::surface_fixture::{cylinder, empty, read, refusal, write_to_temp};

    #[test]
    fn obj_holds_every_vertex_and_outward_quad() {
        let (m, n) = (6, 8);
        let set = cylinder(m, n);
        let (_dir, obj) = write_to_temp(write_obj, &set, "mesh.obj");

        let text = read(&obj);
        assert!(text.starts_with("# lumenmesh"));
        let vs: Vec<&str> = text.lines().filter(|l| l.starts_with("v ")).collect();
        let fs: Vec<Vec<usize>> = text
            .lines()
            .filter_map(|l| l.strip_prefix("f "))
            .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
            .collect();
        assert_eq!(vs.len(), m * n);
        assert_eq!(fs.len(), (m - 1) * n);
        assert!(fs.iter().all(|f| f.len() == 4));
        assert_eq!(fs.iter().flatten().min(), Some(&1), "1-based");
        assert_eq!(fs.iter().flatten().max(), Some(&(m * n)));
        let zero_based: Vec<Vec<usize>> = fs
            .iter()
            .map(|f| f.iter().map(|k| k - 1).collect())
            .collect();
        // the PLY's faces, whose outward orientation its test checks
        let faces: Vec<Vec<usize>> = quads(m, n).map(|q| q.to_vec()).collect();
        assert_eq!(zero_based, faces, "OBJ faces = PLY faces");
        let vs: Vec<f64> = vs
            .iter()
            .flat_map(|l| l[2..].split(' ').map(|x| x.parse::<f64>().unwrap()))
            .collect();
        let want: Vec<f64> = set.rings.iter().flat_map(|l| l.nodes.concat()).collect();
        assert_eq!(vs, want, "vertices exact, in CONTRACTS §3's order");
    }

    #[test]
    fn bad_sets_are_refused_naming_the_file() {
        let e = refusal(write_obj, &empty(6), "mesh.obj");
        assert!(e.contains("no rings"), "{e}");
    }
}
