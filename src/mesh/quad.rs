//! Step 10: the structured quad mesh. Ring `r`, node `i` is vertex `r*N + i`;
//! the quads are those of [`quad`] (CONTRACTS §3), and this module is the one
//! place that says so: the mesh here, `mesh.vtk`, `mesh.stl` and the surface
//! exports all take their faces from [`quad`] / [`quads`] and their normals
//! from [`quad_normal`]. With the contour orientation of step 6 the normals
//! point out of the lumen.

use glam::DVec3;

use crate::method::ring::Ring;

/// The quad joining ring `r - 1` to ring `r` (`r ≥ 1`) at node `i < n`, as
/// vertex indices (vertex `r·n + i` is ring `r`, node `i`): CONTRACTS §3's
/// `(r-1,i) (r-1,i+1) (r,i+1) (r,i)`, node indices mod `n` so that the last
/// quad of a band closes the seam. Counter-clockwise seen from outside for
/// counter-clockwise rings.
pub fn quad(r: usize, i: usize, n: usize) -> [usize; 4] {
    debug_assert!(r >= 1 && i < n, "quad({r}, {i}, {n})");
    let (a, b) = ((r - 1) * n, r * n);
    let j = (i + 1) % n;
    [a + i, a + j, b + j, b + i]
}

/// Every quad of a tube of `rings` rings of `n` nodes, ring-major (the band
/// between rings 0 and 1 first, node 0 first in a band): `(rings − 1) · n`
/// quads, none for fewer than 2 rings.
pub fn quads(rings: usize, n: usize) -> impl Iterator<Item = [usize; 4]> {
    (1..rings).flat_map(move |r| (0..n).map(move |i| quad(r, i, n)))
}

/// Unnormalised normal of the quad with corners `p` in [`quad`]'s order:
/// the cross product of its diagonals, `(p2 − p0) × (p3 − p1)` (twice the
/// vector area for a planar quad; outward for CONTRACTS §3's order). Callers
/// that need a unit normal normalise it (`normalize_or_zero`: a degenerate
/// quad gets zero, not NaN).
pub fn quad_normal(p: [DVec3; 4]) -> DVec3 {
    (p[2] - p[0]).cross(p[3] - p[1])
}

/// A quad surface mesh of a tube.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QuadMesh {
    pub nodes_per_ring: usize,
    pub vertices: Vec<DVec3>,
    pub quads: Vec<[u32; 4]>,
}

impl QuadMesh {
    /// Builds the mesh from aligned rings, all with the same node count.
    pub fn from_rings(rings: &[Ring]) -> Self {
        let n = rings.first().map_or(0, |r| r.nodes.len());
        let mut mesh = QuadMesh {
            nodes_per_ring: n,
            ..Default::default()
        };
        for r in rings {
            mesh.push_ring(&r.nodes);
        }
        mesh
    }

    /// Appends one ring (and the band of quads joining it to the last one).
    pub fn push_ring(&mut self, nodes: &[DVec3]) {
        let n = self.nodes_per_ring;
        debug_assert_eq!(nodes.len(), n);
        let r = self.rings();
        self.vertices.extend_from_slice(nodes);
        if r > 0 {
            for i in 0..n {
                self.quads.push(quad(r, i, n).map(|k| k as u32));
            }
        }
    }

    pub fn rings(&self) -> usize {
        self.vertices
            .len()
            .checked_div(self.nodes_per_ring)
            .unwrap_or(0)
    }

    /// Unnormalised normal of one of the mesh's quads: [`quad_normal`] of
    /// its corners.
    pub fn quad_normal(&self, q: &[u32; 4]) -> DVec3 {
        quad_normal(q.map(|k| self.vertices[k as usize]))
    }

    /// Checks the topology invariants: every quad joins two consecutive
    /// rings, indices in range. Returns a description of the first fault.
    pub fn sanity_check(&self) -> Result<(), String> {
        let n = self.nodes_per_ring;
        if n == 0 {
            return if self.vertices.is_empty() {
                Ok(())
            } else {
                Err("vertices without rings".into())
            };
        }
        if !self.vertices.len().is_multiple_of(n) {
            return Err(format!(
                "{} vertices is not a whole number of {n}-node rings",
                self.vertices.len()
            ));
        }
        let rings = self.rings();
        if self.quads.len() != rings.saturating_sub(1) * n {
            return Err(format!(
                "{} quads for {rings} rings of {n}",
                self.quads.len()
            ));
        }
        for (k, (q, want)) in self.quads.iter().zip(quads(rings, n)).enumerate() {
            if q.iter().zip(want).any(|(a, b)| *a as usize != b) {
                return Err(format!("quad {k} is {q:?}, expected {want:?}"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::Plane;
    use std::f64::consts::PI;

    #[test]
    fn quads_follow_design_topology_and_close_the_seam() {
        let n = 5;
        assert_eq!(quad(1, 0, n), [0, 1, 6, 5]);
        assert_eq!(quad(1, n - 1, n), [4, 0, 5, 9], "the seam closes");
        assert_eq!(quad(3, 2, n), [12, 13, 18, 17]);
        let all: Vec<[usize; 4]> = quads(4, n).collect();
        assert_eq!(all.len(), 3 * n);
        assert_eq!(all[n], quad(2, 0, n), "ring-major");
        assert_eq!(quads(1, n).count(), 0);
        assert_eq!(quads(0, n).count(), 0);
    }

    #[test]
    fn counter_clockwise_rings_give_outward_normals() {
        let n = 12;
        let rings: Vec<Ring> = (0..3)
            .map(|r| {
                let plane = Plane {
                    origin: DVec3::Z * r as f64,
                    normal: DVec3::Z,
                    e1: DVec3::X,
                    e2: DVec3::Y,
                };
                let nodes = (0..n)
                    .map(|k| {
                        let a = 2.0 * PI * k as f64 / n as f64;
                        plane.to_world(2.0 * a.cos(), 2.0 * a.sin())
                    })
                    .collect();
                Ring {
                    index: r,
                    plane,
                    nodes,
                    center: plane.origin,
                    area_mm2: 0.0,
                    perimeter_mm: 0.0,
                    min_diameter_mm: 0.0,
                    max_diameter_mm: 0.0,
                    arc_length_mm: r as f64,
                    finalized_by_slice: 0,
                    emitted_ms: 0.0,
                    cut_by_border: false,
                }
            })
            .collect();
        let m = QuadMesh::from_rings(&rings);
        m.sanity_check().unwrap();
        assert_eq!(m.quads.len(), 2 * n);
        for q in &m.quads {
            let c: DVec3 = q.iter().map(|&v| m.vertices[v as usize]).sum::<DVec3>() / 4.0;
            let radial = DVec3::new(c.x, c.y, 0.0);
            assert!(m.quad_normal(q).dot(radial) > 0.0);
        }
    }
}
