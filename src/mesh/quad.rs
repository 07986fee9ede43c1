//! Step 10: the structured quad mesh. Ring `r`, node `i` is vertex `r*N + i`;
//! quad `(r,i) (r,i+1) (r+1,i+1) (r+1,i)`, indices mod N within a ring. With
//! the contour orientation of step 6 the normals point out of the lumen.

use glam::DVec3;

use crate::method::ring::Ring;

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
            let base = |ring: usize, i: usize| (ring * n + i % n) as u32;
            for i in 0..n {
                self.quads.push([
                    base(r - 1, i),
                    base(r - 1, i + 1),
                    base(r, i + 1),
                    base(r, i),
                ]);
            }
        }
    }

    pub fn rings(&self) -> usize {
        self.vertices
            .len()
            .checked_div(self.nodes_per_ring)
            .unwrap_or(0)
    }

    /// Unnormalised normal of a quad (the cross product of its diagonals).
    pub fn quad_normal(&self, q: &[u32; 4]) -> DVec3 {
        let v = |k: usize| self.vertices[q[k] as usize];
        (v(2) - v(0)).cross(v(3) - v(1))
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
        for (k, q) in self.quads.iter().enumerate() {
            let (r, i) = (k / n, k % n);
            let want = [
                r * n + i,
                r * n + (i + 1) % n,
                (r + 1) * n + (i + 1) % n,
                (r + 1) * n + i,
            ];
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
