//! The measures of the hexahedral mesh: Jacobians and volumes of its
//! cells, the check that none is inverted, the quality figures, the
//! invariants' check, and each point's distance to the wall.

use glam::DVec3;

use super::{HexMesh, HexQuality};
use crate::core::error::{Error, Result};

/// Trilinear Jacobian determinant of a hexahedron at `(u, v, w)` ∈ [0, 1]³.
fn jacobian(x: &[DVec3; 8], u: f64, v: f64, w: f64) -> f64 {
    const C: [[f64; 3]; 8] = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 1.0],
        [1.0, 1.0, 1.0],
        [0.0, 1.0, 1.0],
    ];
    let f = |c: f64, s: f64| if c > 0.5 { s } else { 1.0 - s };
    let g = |c: f64| if c > 0.5 { 1.0 } else { -1.0 };
    let (mut du, mut dv, mut dw) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
    for (a, c) in C.iter().enumerate() {
        du += x[a] * (g(c[0]) * f(c[1], v) * f(c[2], w));
        dv += x[a] * (f(c[0], u) * g(c[1]) * f(c[2], w));
        dw += x[a] * (f(c[0], u) * f(c[1], v) * g(c[2]));
    }
    du.dot(dv.cross(dw))
}

impl HexMesh {
    /// Volume of cell `c` (trilinear hexahedron, exact 2×2×2 Gauss), mm³.
    pub fn cell_volume_mm3(&self, c: usize) -> f64 {
        let x = self.cell_points(c);
        let (a, b) = (0.5 - 0.5 / 3f64.sqrt(), 0.5 + 0.5 / 3f64.sqrt());
        let mut v = 0.0;
        for u in [a, b] {
            for s in [a, b] {
                for w in [a, b] {
                    v += jacobian(&x, u, s, w);
                }
            }
        }
        v / 8.0
    }

    /// Smallest Jacobian determinant at the eight corners of cell `c`, mm³.
    pub fn min_corner_jacobian_mm3(&self, c: usize) -> f64 {
        let x = self.cell_points(c);
        let mut min = f64::INFINITY;
        for u in [0.0, 1.0] {
            for v in [0.0, 1.0] {
                for w in [0.0, 1.0] {
                    min = min.min(jacobian(&x, u, v, w));
                }
            }
        }
        min
    }

    /// Volume of the whole mesh, mm³.
    pub fn volume_mm3(&self) -> f64 {
        (0..self.cells.len()).map(|c| self.cell_volume_mm3(c)).sum()
    }

    /// Checks that no cell is inverted or flat: a positive Jacobian at every
    /// corner. The error names the first bad cell, its block and rings.
    pub fn check_cells(&self) -> Result<()> {
        for c in 0..self.cells.len() {
            let j = self.min_corner_jacobian_mm3(c);
            if j.is_nan() || j <= 0.0 {
                let r = c / self.cells_per_section;
                return Err(Error::Study(format!(
                    "hex mesh: cell {c} ({} block, between rings {r} and {}) is inverted: \
                     Jacobian {j:.3e} mm³ at a corner (do consecutive rings cross?)",
                    self.layout.block_name(self.cell_block[c]),
                    r + 1
                )));
            }
        }
        Ok(())
    }

    /// Quality figures: non-orthogonality, corner Jacobians, wall angles.
    pub fn quality(&self) -> HexQuality {
        let area = |f: &[u32; 4]| {
            let p = |k: usize| self.points[f[k] as usize];
            0.5 * (p(2) - p(0)).cross(p(3) - p(1))
        };
        let (mut non_orth, mut worst_non_orth, mut skew) = (0.0, 0, 0.0f64);
        for f in self.internal_faces() {
            let (angle, s) = self.face_quality(&f);
            skew = skew.max(s);
            if angle > non_orth {
                (non_orth, worst_non_orth) = (angle, f.owner);
            }
        }
        let min_j = (0..self.cells.len())
            .map(|c| self.min_corner_jacobian_mm3(c))
            .fold(f64::INFINITY, f64::min);
        // Wall node normals: the sum of the adjacent wall faces' areas.
        let mut nn = vec![DVec3::ZERO; self.points.len()];
        for f in &self.wall.faces {
            let s = area(f);
            for &v in f {
                nn[v as usize] += s;
            }
        }
        let (mut wall_angle, mut worst_wall) = (0.0, 0);
        for &c in &self.wall.cells {
            let cell = &self.cells[c as usize];
            // The radial edges of a wall cell run from vertex 0 to 1 and
            // from 3 to 2 (and the same on the next ring).
            for (a, b) in [(0, 1), (3, 2), (4, 5), (7, 6)] {
                let (pa, pb) = (cell[a] as usize, cell[b] as usize);
                let e = self.points[pb] - self.points[pa];
                let cos = (e.dot(nn[pb]) / (e.length() * nn[pb].length())).clamp(-1.0, 1.0);
                if cos.acos().to_degrees() > wall_angle {
                    (wall_angle, worst_wall) = (cos.acos().to_degrees(), c);
                }
            }
        }
        HexQuality {
            max_non_orthogonality_deg: non_orth,
            worst_non_orthogonal_cell: worst_non_orth,
            min_corner_jacobian_mm3: min_j,
            max_wall_edge_angle_deg: wall_angle,
            worst_wall_cell: worst_wall,
            max_skewness: skew,
        }
    }

    /// An internal face's non-orthogonality (degrees) and skewness.
    fn face_quality(&self, f: &super::InternalFace) -> (f64, f64) {
        let centre = |c: u32| {
            self.cells[c as usize]
                .iter()
                .map(|&v| self.points[v as usize])
                .sum::<DVec3>()
                / 8.0
        };
        let p = |k: usize| self.points[f.vertices[k] as usize];
        let s = 0.5 * (p(2) - p(0)).cross(p(3) - p(1));
        let fc = (p(0) + p(1) + p(2) + p(3)) / 4.0;
        let (co, cn) = (centre(f.owner), centre(f.neighbour));
        let d = cn - co;
        let cos = (d.dot(s) / (d.length() * s.length())).clamp(-1.0, 1.0);
        let t = (fc - co).dot(s) / d.dot(s);
        let skew = if t.is_finite() {
            (fc - (co + d * t)).length() / d.length()
        } else {
            f64::INFINITY
        };
        (cos.acos().to_degrees(), skew)
    }

    /// The bands (cells between rings `r` and `r + 1`) holding an inverted
    /// cell or a face past `max_non_orth_deg` or `max_skew`, in order.
    pub fn bad_bands(&self, max_non_orth_deg: f64, max_skew: f64) -> Vec<usize> {
        let c2 = self.cells_per_section;
        let mut bad = vec![false; self.rings.saturating_sub(1)];
        for c in 0..self.cells.len() {
            let j = self.min_corner_jacobian_mm3(c);
            if j.is_nan() || j <= 0.0 {
                bad[c / c2] = true;
            }
        }
        for f in self.internal_faces() {
            let (angle, skew) = self.face_quality(&f);
            if !(angle <= max_non_orth_deg && skew <= max_skew) {
                bad[f.owner as usize / c2] = true;
                bad[f.neighbour as usize / c2] = true;
            }
        }
        (0..bad.len()).filter(|&r| bad[r]).collect()
    }

    /// Checks the invariants: counts, index ranges, blocks covering every
    /// cell, patch sizes. Returns a description of the first fault.
    pub fn sanity_check(&self) -> std::result::Result<(), String> {
        let (p2, c2, n) = (
            self.points_per_section,
            self.cells_per_section,
            self.nodes_per_ring,
        );
        if self.points.len() != self.rings * p2 || self.wall_layer.len() != self.points.len() {
            return Err(format!(
                "{} points for {} sections of {p2}",
                self.points.len(),
                self.rings
            ));
        }
        if self.cells.len() != (self.rings - 1) * c2 || self.cell_block.len() != self.cells.len() {
            return Err(format!(
                "{} cells for {} bands of {c2}",
                self.cells.len(),
                self.rings - 1
            ));
        }
        let np = self.points.len() as u32;
        if let Some(c) = self.cells.iter().position(|c| c.iter().any(|&v| v >= np)) {
            return Err(format!("cell {c} has a vertex out of range"));
        }
        let block_cells: usize = self
            .blocks
            .iter()
            .map(|b| b.dims.iter().map(|d| d - 1).product::<usize>())
            .sum();
        if block_cells != self.cells.len() {
            return Err(format!(
                "blocks hold {block_cells} cells, the mesh {}",
                self.cells.len()
            ));
        }
        for b in &self.blocks {
            if b.points.len() != b.dims.iter().product::<usize>() {
                return Err(format!("block {} has the wrong point count", b.name));
            }
        }
        for (p, want) in [
            (&self.inlet, c2),
            (&self.outlet, c2),
            (&self.wall, n * (self.rings - 1)),
        ] {
            if p.faces.len() != want || p.cells.len() != want {
                return Err(format!(
                    "patch {} has {} faces, expected {want}",
                    p.name,
                    p.faces.len()
                ));
            }
        }
        Ok(())
    }
}

/// Distance from every point to its own ring's wall polygon, mm.
pub fn wall_distance_mm(hex: &HexMesh) -> Vec<f64> {
    let (n, p2) = (hex.nodes_per_ring, hex.points_per_section);
    let mut out = Vec::with_capacity(hex.points.len());
    for r in 0..hex.rings {
        let ring = &hex.points[r * p2..r * p2 + n];
        for j in 0..p2 {
            if j < n {
                out.push(0.0);
                continue;
            }
            let x = hex.points[r * p2 + j];
            let d = (0..n)
                .map(|i| segment_distance(x, ring[i], ring[(i + 1) % n]))
                .fold(f64::INFINITY, f64::min);
            out.push(d);
        }
    }
    out
}

/// Distance from `x` to the segment from `a` to `b`, mm.
fn segment_distance(x: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let u = ((x - a).dot(ab) / ab.length_squared().max(1e-300)).clamp(0.0, 1.0);
    (x - (a + ab * u)).length()
}
