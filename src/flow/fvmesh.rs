//! The hexahedral O-grid as a finite-volume mesh in OpenFOAM's layout, SI
//! units: cell centres and volumes, and one list of faces (internal faces
//! first, upper-triangular, then the inlet, outlet and wall patches) with
//! their owner and neighbour cells, area vectors and centres.
//!
//! The geometry is OpenFOAM's: a quad's area vector is ½ (p2 − p0) × (p3 − p1)
//! (exact for a warped quad too: it is the vector area of its boundary), its
//! centre the area-weighted centroid of the four triangles joining its edges
//! to its vertex average; a cell's volume and centre come from the pyramids
//! joining its faces to its vertex average.
//!
//! Why the area-weighted face centre rather than the plain vertex average:
//! the O-grid's quads are trapezoids (the wall layers grow radially), and a
//! trapezoid's vertex average is not its centroid; the interpolation to the
//! face and the pyramid centroids want the centroid. It costs four cross
//! products per face, done once.

use glam::DVec3;

use crate::mesh::hex::HexMesh;

/// Metres per millimetre: the hex mesh is in mm, the solver in SI.
const M_PER_MM: f64 = 1e-3;

/// Relative tolerance of a cell's closure: the sum of its outward area
/// vectors against the sum of their magnitudes. Exact arithmetic gives 0
/// (every edge is walked once each way); rounding leaves ~1e-15.
const CLOSURE_TOL: f64 = 1e-9;

/// The six faces of a hexahedron in VTK / OpenFOAM vertex order, each
/// oriented out of the cell: the face on ring `r` (reversed, so that it
/// points back), the face on ring `r + 1`, and the four lateral faces over
/// the quad's edges `e → e + 1`.
const HEX_FACES: [[usize; 4]; 6] = [
    [0, 3, 2, 1],
    [4, 5, 6, 7],
    [0, 1, 5, 4],
    [1, 2, 6, 5],
    [2, 3, 7, 6],
    [3, 0, 4, 7],
];

/// Which boundary a face is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Boundary {
    Inlet,
    Outlet,
    Wall,
}

/// The hex mesh as a finite-volume mesh in OpenFOAM's layout, SI units (m, m², m³):
/// internal faces first (owner < neighbour), then the boundary faces patch by patch.
#[derive(Debug, Clone)]
pub struct FvMesh {
    /// Per cell: its centre (volume-weighted pyramid centroids), m.
    pub cell_centre_m: Vec<DVec3>,
    /// Per cell: its volume, m³.
    pub cell_volume_m3: Vec<f64>,
    /// Per cell: the band (between ring b and ring b + 1) it lies in.
    pub cell_band: Vec<u32>,
    /// Per face: its owner cell; `neighbour[f]` for internal faces only (f < internal_faces).
    pub owner: Vec<u32>,
    /// Per internal face: its neighbour cell (greater than its owner).
    pub neighbour: Vec<u32>,
    /// Per face: area vector (|S| = area, m²), pointing from the owner to the neighbour (out of the domain on the boundary).
    pub face_area_m2: Vec<DVec3>,
    /// Per face: its centre (area-weighted centroid), m.
    pub face_centre_m: Vec<DVec3>,
    /// Number of internal faces: faces `0..internal_faces` are internal.
    pub internal_faces: usize,
    /// Boundary faces: `boundary[f - internal_faces]` says which patch face f is on.
    pub boundary: Vec<Boundary>,
    /// Per face: the ring it lies on (an internal face between bands r-1 and r lies on ring r; an inlet face on ring 0, an outlet face on the last ring), or u32::MAX for lateral and wall faces.
    pub face_ring: Vec<u32>,
    /// Number of rings of the hex mesh (bands = rings − 1).
    pub rings: usize,
}

/// Area vector (m², right-hand rule over the vertex order) and centre (m)
/// of a quad.
fn quad_geometry(p: [DVec3; 4]) -> (DVec3, DVec3) {
    let s = 0.5 * (p[2] - p[0]).cross(p[3] - p[1]);
    let mid = (p[0] + p[1] + p[2] + p[3]) / 4.0;
    let (mut sum_a, mut sum_ac) = (0.0, DVec3::ZERO);
    for (k, &a) in p.iter().enumerate() {
        let b = p[(k + 1) % 4];
        let w = (b - a).cross(mid - a).length();
        sum_a += w;
        sum_ac += w * (a + b + mid);
    }
    // A face of zero area has no centroid: its vertex average stands in
    // (the cell's volume check then reports the cell).
    let centre = if sum_a > 0.0 {
        sum_ac / (3.0 * sum_a)
    } else {
        mid
    };
    (s, centre)
}

/// Centre (m) and volume (m³) of a hexahedron from its eight corners: the
/// pyramids from its vertex average over its six outward faces.
fn cell_geometry(x: &[DVec3; 8]) -> (DVec3, f64) {
    let x0 = x.iter().sum::<DVec3>() / 8.0;
    let (mut v, mut vc) = (0.0, DVec3::ZERO);
    for f in HEX_FACES {
        let (s, xf) = quad_geometry(f.map(|k| x[k]));
        let pyramid = s.dot(xf - x0) / 3.0;
        v += pyramid;
        vc += pyramid * (0.75 * xf + 0.25 * x0);
    }
    // A flat cell has no centroid: its vertex average stands in, and the
    // sanity check reports its volume.
    let centre = if v != 0.0 && v.is_finite() {
        vc / v
    } else {
        x0
    };
    (centre, v)
}

impl FvMesh {
    /// The finite-volume mesh of a hex mesh, its millimetres turned into
    /// metres. Faces: the hex mesh's internal faces in its order (by owner,
    /// then neighbour), then the inlet, outlet and wall patches in theirs.
    /// A vertex index out of range (a hand-made, broken mesh) gives NaN
    /// geometry, which [`FvMesh::sanity_check`] reports.
    pub fn from_hex(hex: &HexMesh) -> FvMesh {
        let pts: Vec<DVec3> = hex.points.iter().map(|p| *p * M_PER_MM).collect();
        let point = |v: u32| pts.get(v as usize).copied().unwrap_or(DVec3::NAN);
        let c2 = hex.cells_per_section.max(1);
        let (cell_centre_m, cell_volume_m3): (Vec<DVec3>, Vec<f64>) = hex
            .cells
            .iter()
            .map(|c| cell_geometry(&c.map(point)))
            .unzip();
        let cell_band = (0..hex.cells.len()).map(|c| (c / c2) as u32).collect();
        let boundary_faces: usize = hex.patches().iter().map(|p| p.faces.len()).sum();
        let mut m = FvMesh {
            cell_centre_m,
            cell_volume_m3,
            cell_band,
            owner: Vec::with_capacity(boundary_faces),
            neighbour: Vec::new(),
            face_area_m2: Vec::with_capacity(boundary_faces),
            face_centre_m: Vec::with_capacity(boundary_faces),
            internal_faces: 0,
            boundary: Vec::with_capacity(boundary_faces),
            face_ring: Vec::with_capacity(boundary_faces),
            rings: hex.rings,
        };
        let push = |m: &mut FvMesh, vertices: [u32; 4], owner: u32, ring: u32| {
            let (s, xf) = quad_geometry(vertices.map(point));
            m.owner.push(owner);
            m.face_area_m2.push(s);
            m.face_centre_m.push(xf);
            m.face_ring.push(ring);
        };
        for f in hex.internal_faces() {
            // A neighbour in the next band is across the ring between the
            // bands; one in the same band is across a lateral face.
            let (bo, bn) = (f.owner as usize / c2, f.neighbour as usize / c2);
            let ring = if bn != bo { bn as u32 } else { u32::MAX };
            push(&mut m, f.vertices, f.owner, ring);
            m.neighbour.push(f.neighbour);
        }
        m.internal_faces = m.owner.len();
        let last_ring = hex.rings.saturating_sub(1) as u32;
        for (patch, kind, ring) in [
            (&hex.inlet, Boundary::Inlet, 0),
            (&hex.outlet, Boundary::Outlet, last_ring),
            (&hex.wall, Boundary::Wall, u32::MAX),
        ] {
            for (f, &c) in patch.faces.iter().zip(&patch.cells) {
                push(&mut m, *f, c, ring);
                m.boundary.push(kind);
            }
        }
        m
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.cell_volume_m3.len()
    }

    /// Number of faces, internal and boundary.
    pub fn faces(&self) -> usize {
        self.owner.len()
    }

    /// The inlet patch's faces, in order (the order inlet profiles are
    /// given in).
    pub fn inlet_faces(&self) -> impl Iterator<Item = usize> + '_ {
        (self.internal_faces..self.faces())
            .filter(|&f| self.boundary[f - self.internal_faces] == Boundary::Inlet)
    }

    /// Checks: every cell closed (the sum of its outward face area vectors ~ 0 relative to its area), positive volumes, owner/neighbour ranges. Err describes the first fault.
    ///
    /// Also checked: the per-cell and per-face lists' lengths, the rings and
    /// bands in range, and every figure finite.
    pub fn sanity_check(&self) -> Result<(), String> {
        let (nc, nf, ni) = (self.cells(), self.faces(), self.internal_faces);
        if self.cell_centre_m.len() != nc || self.cell_band.len() != nc {
            return Err(format!(
                "{nc} cell volumes but {} centres and {} bands",
                self.cell_centre_m.len(),
                self.cell_band.len()
            ));
        }
        if self.face_area_m2.len() != nf
            || self.face_centre_m.len() != nf
            || self.face_ring.len() != nf
        {
            return Err(format!(
                "{nf} face owners but {} area vectors, {} centres and {} rings",
                self.face_area_m2.len(),
                self.face_centre_m.len(),
                self.face_ring.len()
            ));
        }
        if ni > nf || self.neighbour.len() != ni || self.boundary.len() != nf - ni {
            return Err(format!(
                "{nf} faces, {ni} internal, but {} neighbours and {} boundary faces",
                self.neighbour.len(),
                self.boundary.len()
            ));
        }
        let bands = self.rings.saturating_sub(1);
        if let Some(c) = self.cell_band.iter().position(|&b| b as usize >= bands) {
            return Err(format!("cell {c} in band {} of {bands}", self.cell_band[c]));
        }
        for (f, &o) in self.owner.iter().enumerate() {
            if o as usize >= nc {
                return Err(format!("face {f}: owner {o} out of range ({nc} cells)"));
            }
            if f < ni {
                let n = self.neighbour[f];
                if n as usize >= nc || n <= o {
                    return Err(format!(
                        "internal face {f}: neighbour {n} not in {}..{nc} (owner {o})",
                        o + 1
                    ));
                }
            }
            let r = self.face_ring[f];
            if r != u32::MAX && r as usize >= self.rings {
                return Err(format!("face {f} on ring {r} of {}", self.rings));
            }
            if !self.face_area_m2[f].is_finite() || !self.face_centre_m[f].is_finite() {
                return Err(format!("face {f} has a non-finite area vector or centre"));
            }
        }
        for c in 0..nc {
            let v = self.cell_volume_m3[c];
            if !(v > 0.0 && v.is_finite() && self.cell_centre_m[c].is_finite()) {
                return Err(format!(
                    "cell {c} (band {}) has volume {v:.3e} m³ or a non-finite centre",
                    self.cell_band[c]
                ));
            }
        }
        // Closure: outward area vectors summed per cell (+S for the owner,
        // −S for the neighbour).
        let mut sum = vec![DVec3::ZERO; nc];
        let mut mag = vec![0.0; nc];
        let mut count = vec![0u32; nc];
        for (f, &s) in self.face_area_m2.iter().enumerate() {
            let o = self.owner[f] as usize;
            sum[o] += s;
            mag[o] += s.length();
            count[o] += 1;
            if f < ni {
                let n = self.neighbour[f] as usize;
                sum[n] -= s;
                mag[n] += s.length();
                count[n] += 1;
            }
        }
        for c in 0..nc {
            // A closed polyhedron has at least four faces.
            if count[c] < 4 {
                return Err(format!("cell {c} has {} faces", count[c]));
            }
            let open = sum[c].length();
            if open > CLOSURE_TOL * mag[c] || mag[c] <= 0.0 {
                return Err(format!(
                    "cell {c} (band {}) is not closed: its outward face areas sum to \
                     {open:.3e} m² of {:.3e} m²",
                    self.cell_band[c], mag[c]
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::*;
    use crate::core::config::HexConfig;
    use crate::mesh::hex::build;
    use crate::mesh::hex::tests::{cylinder, torus_arc};

    /// Area of the regular `n`-gon inscribed in a circle of `radius`: the
    /// cylinder's section as the mesh facets it.
    fn polygon_area(n: usize, radius: f64) -> f64 {
        0.5 * n as f64 * radius * radius * (2.0 * PI / n as f64).sin()
    }

    fn cylinder_mesh() -> (HexMesh, FvMesh) {
        let hex = build(&cylinder(32, 9, 3.0, 8.0), &HexConfig::default()).unwrap();
        let fv = FvMesh::from_hex(&hex);
        (hex, fv)
    }

    #[test]
    fn layout_follows_the_hex_mesh() {
        let (hex, fv) = cylinder_mesh();
        fv.sanity_check().unwrap();
        assert_eq!(fv.cells(), hex.cells.len());
        assert_eq!(fv.internal_faces, hex.internal_face_count());
        let boundary: usize = hex.patches().iter().map(|p| p.faces.len()).sum();
        assert_eq!(fv.faces(), fv.internal_faces + boundary);
        assert!((0..fv.internal_faces).all(|f| fv.owner[f] < fv.neighbour[f]));
        // Patches in order: inlet, outlet, wall.
        let b = &fv.boundary;
        let (ni, no) = (hex.inlet.faces.len(), hex.outlet.faces.len());
        assert!(b[..ni].iter().all(|&k| k == Boundary::Inlet));
        assert!(b[ni..ni + no].iter().all(|&k| k == Boundary::Outlet));
        assert!(b[ni + no..].iter().all(|&k| k == Boundary::Wall));
        let c2 = hex.cells_per_section;
        assert!((0..fv.cells()).all(|c| fv.cell_band[c] as usize == c / c2));
        assert_eq!(fv.rings, 9);
    }

    #[test]
    fn volume_is_the_hex_meshs_and_the_tubes() {
        let (hex, fv) = cylinder_mesh();
        let v: f64 = fv.cell_volume_m3.iter().sum();
        let want = hex.volume_mm3() * 1e-9;
        assert!(((v - want) / want).abs() < 1e-9, "{v} vs {want}");
        // Per cell too: the cylinder's faces are planar, so the pyramids
        // and the trilinear hexahedron enclose the same volume.
        for c in 0..fv.cells() {
            let h = hex.cell_volume_mm3(c) * 1e-9;
            assert!(((fv.cell_volume_m3[c] - h) / h).abs() < 1e-9, "cell {c}");
        }
        let (radius, len) = (3e-3, 8e-3);
        let exact = PI * radius * radius * len;
        let faceted = polygon_area(32, radius) * len;
        assert!(((v - faceted) / faceted).abs() < 1e-9);
        assert!(v < exact && exact - v <= (exact - faceted) * (1.0 + 1e-9));
    }

    #[test]
    fn cells_are_closed_and_faces_point_away_from_their_owner() {
        let bent = build(
            &torus_arc(16, 13, 2.0, 10.0, PI / 2.0),
            &HexConfig::default(),
        )
        .unwrap();
        for fv in [cylinder_mesh().1, FvMesh::from_hex(&bent)] {
            fv.sanity_check().unwrap();
            for f in 0..fv.faces() {
                let o = fv.owner[f] as usize;
                let s = fv.face_area_m2[f];
                assert!(
                    (fv.face_centre_m[f] - fv.cell_centre_m[o]).dot(s) > 0.0,
                    "face {f}"
                );
                if f < fv.internal_faces {
                    let n = fv.neighbour[f] as usize;
                    assert!((fv.cell_centre_m[n] - fv.face_centre_m[f]).dot(s) > 0.0);
                }
            }
        }
    }

    #[test]
    fn end_patches_are_the_end_sections() {
        let set = cylinder(32, 9, 3.0, 8.0);
        let (_, fv) = cylinder_mesh();
        let facet = polygon_area(32, 3.0) * 1e-6;
        let sum_of = |k: Boundary| -> DVec3 {
            (fv.internal_faces..fv.faces())
                .filter(|&f| fv.boundary[f - fv.internal_faces] == k)
                .map(|f| fv.face_area_m2[f])
                .sum()
        };
        for (k, ring, sign) in [(Boundary::Inlet, 0, -1.0), (Boundary::Outlet, 8, 1.0)] {
            let r = &set.rings[ring].ring;
            let normal = DVec3::from_array(r.normal);
            let s = sum_of(k);
            let want = sign * facet * normal;
            assert!((s - want).length() < 1e-9 * facet, "{k:?}: {s} vs {want}");
            // Against the ring's own area: within the polygon's deficit.
            let area = r.area_mm2 * 1e-6;
            assert!((s - sign * area * normal).length() <= (area - facet) * (1.0 + 1e-9));
        }
        // The wall's area vectors have no axial part on a cylinder.
        assert!(sum_of(Boundary::Wall).length() < 1e-9 * facet);
    }

    #[test]
    fn faces_on_each_ring_cover_its_section() {
        let set = cylinder(32, 9, 3.0, 8.0);
        let (_, fv) = cylinder_mesh();
        let facet = polygon_area(32, 3.0) * 1e-6;
        let c2 = fv.cells() / 8;
        for r in 0..9u32 {
            let on: Vec<usize> = (0..fv.faces()).filter(|&f| fv.face_ring[f] == r).collect();
            assert_eq!(on.len(), c2, "ring {r}");
            // Internal ring faces point along the tube, the inlet's back.
            let s: DVec3 = on.iter().map(|&f| fv.face_area_m2[f]).sum();
            let sign = if r == 0 { -1.0 } else { 1.0 };
            assert!(
                (s - sign * facet * DVec3::Z).length() < 1e-9 * facet,
                "ring {r}"
            );
            let area = set.rings[r as usize].ring.area_mm2 * 1e-6;
            assert!(area - s.length() <= (area - facet) * (1.0 + 1e-9));
            for &f in &on {
                // On the ring's plane, between the bands r − 1 and r.
                let z = fv.face_centre_m[f].z;
                assert!((z - r as f64 * 1e-3).abs() < 1e-12, "face {f} at {z}");
                if f < fv.internal_faces {
                    assert_eq!(fv.cell_band[fv.owner[f] as usize] + 1, r);
                    assert_eq!(fv.cell_band[fv.neighbour[f] as usize], r);
                }
            }
        }
        // Everything else is lateral or on the wall: its area has no z part.
        for f in (0..fv.faces()).filter(|&f| fv.face_ring[f] == u32::MAX) {
            assert!(fv.face_area_m2[f].z.abs() < 1e-18, "face {f}");
        }
    }

    #[test]
    fn a_trapezoids_centre_is_its_centroid() {
        // Trapezoid with parallel sides 2 and 4 mm, 1 apart: its centroid
        // is 4/9 of the way from the long side; the vertex average's is 1/2.
        let p = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(4.0, 0.0, 0.0),
            DVec3::new(3.0, 1.0, 0.0),
            DVec3::new(1.0, 1.0, 0.0),
        ];
        let (s, c) = quad_geometry(p);
        assert!((s - DVec3::new(0.0, 0.0, 3.0)).length() < 1e-15);
        assert!(
            (c - DVec3::new(2.0, 4.0 / 9.0, 0.0)).length() < 1e-14,
            "{c}"
        );
    }

    #[test]
    fn broken_meshes_are_reported() {
        let (_, fv) = cylinder_mesh();
        let mut open = fv.clone();
        open.face_area_m2[3] = -open.face_area_m2[3];
        assert!(open.sanity_check().unwrap_err().contains("not closed"));
        let mut flat = fv.clone();
        flat.cell_volume_m3[5] = 0.0;
        assert!(flat.sanity_check().unwrap_err().contains("cell 5"));
        let mut order = fv.clone();
        order.neighbour[0] = order.owner[0];
        assert!(
            order
                .sanity_check()
                .unwrap_err()
                .contains("internal face 0")
        );
        let mut range = fv.clone();
        let last = range.faces() - 1;
        range.owner[last] = range.cells() as u32;
        assert!(range.sanity_check().unwrap_err().contains("out of range"));
    }
}
