//! `--export ply`: the quad surface as ASCII PLY.

use std::path::Path;

use crate::core::error::Result;
use crate::core::files::write_atomic;
use crate::export::surface_checks::check_surface;
use crate::mesh::quad::quads;
use crate::mesh::ringlog::RingSet;

/// Writes the quad surface as ASCII PLY (`.ply`): vertices `x y z` (double,
/// mm) in CONTRACTS §3's order, faces as lists of 4 vertex indices (0-based),
/// counter-clockwise seen from outside.
pub fn write_ply(set: &RingSet, path: &Path) -> Result<()> {
    check_surface(set, path)?;
    let n = set.nodes_per_ring;
    let m = set.rings.len();
    write_atomic(path, |w| {
        writeln!(w, "ply\nformat ascii 1.0")?;
        writeln!(
            w,
            "comment lumenmesh quad surface: {m} rings x {n} nodes, mm; vertex r*{n}+i is ring r, node i"
        )?;
        writeln!(
            w,
            "comment faces counter-clockwise seen from outside (normals outward)"
        )?;
        writeln!(w, "element vertex {}", m * n)?;
        writeln!(w, "property double x\nproperty double y\nproperty double z")?;
        writeln!(w, "element face {}", (m - 1) * n)?;
        writeln!(w, "property list uchar int vertex_indices\nend_header")?;
        for p in set.rings.iter().flat_map(|l| &l.nodes) {
            writeln!(w, "{} {} {}", p[0], p[1], p[2])?;
        }
        for [a, b, c, d] in quads(m, n) {
            writeln!(w, "4 {a} {b} {c} {d}")?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::surface_fixture::{R_MM, cylinder, empty, read, refusal, write_to_temp};
    use glam::DVec3;
    use std::f64::consts::TAU;

    /// Signed volume of faces (fan-triangulated) plus fans from each end
    /// ring's centre that close the tube: > 0 iff the normals point out.
    fn capped_volume(points: &[DVec3], faces: &[Vec<usize>], set: &RingSet) -> f64 {
        let n = set.nodes_per_ring;
        let m = set.rings.len();
        let tet = |a: DVec3, b: DVec3, c: DVec3| a.dot(b.cross(c)) / 6.0;
        let mut v = 0.0;
        for f in faces {
            for k in 1..f.len() - 1 {
                v += tet(points[f[0]], points[f[k]], points[f[k + 1]]);
            }
        }
        let (c0, c1) = (
            DVec3::from_array(set.rings[0].ring.center),
            DVec3::from_array(set.rings[m - 1].ring.center),
        );
        for i in 0..n {
            let j = (i + 1) % n;
            v += tet(c0, points[j], points[i]);
            v += tet(c1, points[(m - 1) * n + i], points[(m - 1) * n + j]);
        }
        v
    }
    #[test]
    fn ply_holds_every_vertex_and_outward_quad() {
        let (m, n) = (6, 8);
        let set = cylinder(m, n);
        let (_dir, ply) = write_to_temp(write_ply, &set, "mesh.ply");
        // the exact volume of the prism on a regular n-gon
        let prism = 0.5 * n as f64 * R_MM * R_MM * (TAU / n as f64).sin() * (m - 1) as f64;

        let text = read(&ply);
        let (head, body) = text.split_once("end_header\n").unwrap();
        assert!(head.starts_with("ply\nformat ascii 1.0\n"));
        assert!(head.contains(&format!("element vertex {}\n", m * n)));
        assert!(head.contains(&format!("element face {}\n", (m - 1) * n)));
        let lines: Vec<&str> = body.lines().collect();
        assert_eq!(lines.len(), m * n + (m - 1) * n);
        let points: Vec<DVec3> = lines[..m * n]
            .iter()
            .map(|l| {
                let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
                DVec3::new(v[0], v[1], v[2])
            })
            .collect();
        for (k, p) in points.iter().enumerate() {
            assert_eq!(*p, set.node(k / n, k % n), "vertex {k} exact");
        }
        let faces: Vec<Vec<usize>> = lines[m * n..]
            .iter()
            .map(|l| {
                let v: Vec<usize> = l.split(' ').map(|x| x.parse().unwrap()).collect();
                assert_eq!(v[0], 4, "quads");
                v[1..].to_vec()
            })
            .collect();
        assert_eq!(faces[0], [0, 1, n + 1, n]);
        assert_eq!(faces[n - 1], [n - 1, 0, n, 2 * n - 1], "the seam closes");
        let v = capped_volume(&points, &faces, &set);
        assert!((v - prism).abs() < 1e-9 * prism, "volume {v} vs {prism}");
        let design: Vec<Vec<usize>> = quads(m, n).map(|q| q.to_vec()).collect();
        assert_eq!(faces, design, "CONTRACTS §3's quads");
    }

    #[test]
    fn bad_sets_are_refused_naming_the_file() {
        let e = refusal(write_ply, &empty(6), "mesh.ply");
        assert!(e.contains("no rings"), "{e}");
        let mut set = cylinder(3, 6);
        set.rings[2].nodes[4][1] = f64::NAN;
        let e = refusal(write_ply, &set, "mesh.ply");
        assert!(e.contains("ring 2: node 4 is not finite"), "{e}");
    }
}
