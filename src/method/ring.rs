//! Steps 7 and 9: intersection prevention between consecutive sections
//! (eq. 8) and alignment of each ring to the previous one by the cyclic shift
//! that minimises the sum of connecting edge lengths (brute force, O(n²)).

use glam::DVec3;

use crate::core::frame::WorldFrame;
use crate::core::geometry::Plane;

/// One accepted, aligned ring of the mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Ring {
    /// Position in the mesh (0, 1, 2, … over accepted rings).
    pub index: usize,
    pub plane: Plane,
    /// The N aligned nodes, mm.
    pub nodes: Vec<DVec3>,
    /// Area centroid of the contour, mm.
    pub center: DVec3,
    pub area_mm2: f64,
    pub perimeter_mm: f64,
    /// Smallest and largest width of the section (mm) across its centroid.
    pub min_diameter_mm: f64,
    pub max_diameter_mm: f64,
    /// Arc length of the centerline at this ring's node, mm.
    pub arc_length_mm: f64,
    /// The last slice whose data this ring depends on.
    pub finalized_by_slice: usize,
    /// Milliseconds since the run started when the ring was emitted: into
    /// the ring log, whose writer stamps it (`stream::sink`); 0 for a ring
    /// the method made in memory and nothing has logged yet.
    pub emitted_ms: f64,
    /// The section runs past the image's side border and its contour is
    /// closed along it: the part the image shows, not the whole lumen.
    pub cut_by_border: bool,
}

impl Ring {
    /// Diameter of the circle of the same area, mm.
    pub fn equivalent_diameter_mm(&self) -> f64 {
        2.0 * (self.area_mm2 / std::f64::consts::PI).sqrt()
    }
}

/// How two consecutive sections cross, if they do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Crossing {
    /// A node of the new contour lies behind the previous plane.
    NewBehindPrevious,
    /// A node of the previous contour lies ahead of the new plane.
    PreviousAheadOfNew,
}

impl Crossing {
    pub fn reason(self) -> &'static str {
        match self {
            Crossing::NewBehindPrevious => "contour crosses the previous accepted plane (eq. 8)",
            Crossing::PreviousAheadOfNew => "previous accepted contour crosses this plane (eq. 8)",
        }
    }
}

/// Intersection prevention (eq. 8): every node of the new contour must lie
/// strictly ahead of the previous plane, and every node of the previous
/// contour strictly behind the new plane.
pub fn check_crossing(
    prev_plane: &Plane,
    prev_nodes: &[DVec3],
    plane: &Plane,
    nodes: &[DVec3],
) -> Option<Crossing> {
    if nodes.iter().any(|p| prev_plane.signed_distance(*p) <= 0.0) {
        return Some(Crossing::NewBehindPrevious);
    }
    if prev_nodes.iter().any(|p| plane.signed_distance(*p) >= 0.0) {
        return Some(Crossing::PreviousAheadOfNew);
    }
    None
}

/// The cyclic shift `s` minimising `Σ_i |prev[i] − cur[(i + s) mod n]|`,
/// by brute force over all n shifts (the paper's O(n²) search), each sum
/// stopped once it reaches the best so far. Ties go to the smallest shift.
pub fn best_shift(prev: &[DVec3], cur: &[DVec3]) -> usize {
    let n = cur.len();
    // two rings of one study have `ring.nodes_per_ring` nodes each
    debug_assert_eq!(prev.len(), n);
    let mut best = (f64::INFINITY, 0);
    for s in 0..n {
        let mut sum = 0.0;
        // cur[(i + s) mod n] for i = 0, 1, …: the rotation read in order,
        // without a division per node
        let rotated = cur[s..].iter().chain(&cur[..s]);
        for (p, c) in prev.iter().zip(rotated) {
            sum += (*p - *c).length();
            if sum >= best.0 {
                break;
            }
        }
        if sum < best.0 {
            best = (sum, s);
        }
    }
    best.1
}

/// Re-indexes `cur` so that node i connects to `prev[i]` with the least
/// total edge length.
pub fn align(prev: &[DVec3], cur: &mut [DVec3]) {
    let s = best_shift(prev, cur);
    cur.rotate_left(s);
}

impl Ring {
    /// The ring in `frame`: nodes, centre and plane mapped; a mirroring
    /// frame also reverses the node order (node 0 kept first), so that the
    /// quads' normals still point out of the lumen.
    pub fn in_frame<'a>(&'a self, frame: &WorldFrame) -> std::borrow::Cow<'a, Ring> {
        let r = self;
        if frame.is_identity() {
            return std::borrow::Cow::Borrowed(r);
        }
        let mut out = r.clone();
        out.nodes = r.nodes.iter().map(|&p| frame.point(p)).collect();
        if frame.mirrors() && out.nodes.len() > 1 {
            out.nodes[1..].reverse();
        }
        out.center = frame.point(r.center);
        out.plane = Plane {
            origin: frame.point(r.plane.origin),
            normal: frame.direction(r.plane.normal),
            e1: frame.direction(r.plane.e1),
            e2: frame.direction(r.plane.e2),
        };
        std::borrow::Cow::Owned(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn circle(r: f64, z: f64, n: usize, phase: f64) -> Vec<DVec3> {
        (0..n)
            .map(|k| {
                let a = 2.0 * PI * k as f64 / n as f64 + phase;
                DVec3::new(r * a.cos(), r * a.sin(), z)
            })
            .collect()
    }

    #[test]
    fn alignment_finds_a_known_shift() {
        let prev = circle(3.0, 0.0, 100, 0.0);
        for shift in [0usize, 1, 37, 99] {
            let mut cur = circle(3.2, 1.0, 100, 0.0);
            cur.rotate_left(100 - shift);
            assert_eq!(best_shift(&prev, &cur), shift % 100);
            align(&prev, &mut cur);
            assert!((cur[0] - DVec3::new(3.2, 0.0, 1.0)).length() < 1e-12);
        }
    }

    /// The shift chosen is the definition's: the smallest shift of least
    /// total edge length, every sum taken whole (the search stops each sum
    /// once it reaches the best so far), on rings of many lengths and
    /// shapes, ties included.
    #[test]
    fn best_shift_is_the_least_total_length() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let total = |prev: &[DVec3], cur: &[DVec3], s: usize| -> f64 {
            let n = cur.len();
            (0..n).map(|i| (prev[i] - cur[(i + s) % n]).length()).sum()
        };
        for n in [1usize, 2, 3, 4, 5, 7, 8, 9, 31, 100, 101] {
            for case in 0..20 {
                let noisy = |c: &[DVec3], amount: f64, next: &mut dyn FnMut() -> f64| {
                    c.iter()
                        .map(|p| *p + DVec3::new(next(), next(), next()) * amount)
                        .collect::<Vec<_>>()
                };
                let prev = noisy(&circle(3.0, 0.0, n, 0.0), 0.3, &mut next);
                let mut cur = noisy(&circle(3.0, 1.0, n, next() * 6.0), 2.0 * next(), &mut next);
                if case == 0 {
                    // every shift ties: shift 0
                    cur = vec![DVec3::ONE; n];
                }
                let least = (0..n)
                    .map(|s| total(&prev, &cur, s))
                    .fold(f64::INFINITY, f64::min);
                let want = (0..n)
                    .find(|&s| total(&prev, &cur, s) == least)
                    .expect("a least shift");
                assert_eq!(best_shift(&prev, &cur), want, "n {n}, case {case}");
            }
        }
    }

    #[test]
    fn crossing_planes_are_detected() {
        let p0 = Plane {
            origin: DVec3::ZERO,
            normal: DVec3::Z,
            e1: DVec3::X,
            e2: DVec3::Y,
        };
        let ring0 = circle(3.0, 0.0, 20, 0.0);
        // Parallel plane 1 mm ahead: fine.
        let p1 = Plane {
            origin: DVec3::Z,
            ..p0
        };
        assert_eq!(
            check_crossing(&p0, &ring0, &p1, &circle(3.0, 1.0, 20, 0.0)),
            None
        );
        // Tilted by 30° about y: a 3 mm ring dips 1.5 mm, below the old plane.
        let n = DVec3::new(0.5, 0.0, 3f64.sqrt() / 2.0);
        let e1 = DVec3::Y.cross(n).normalize();
        let p2 = Plane {
            origin: DVec3::Z,
            normal: n,
            e1,
            e2: n.cross(e1),
        };
        let ring2: Vec<DVec3> = (0..20)
            .map(|k| {
                let a = 2.0 * PI * k as f64 / 20.0;
                p2.to_world(3.0 * a.cos(), 3.0 * a.sin())
            })
            .collect();
        assert_eq!(
            check_crossing(&p0, &ring0, &p2, &ring2),
            Some(Crossing::NewBehindPrevious)
        );
    }

    /// A mirroring frame (a slice order reversed) keeps the quads' normals
    /// outward: node 0 stays first and the others run the other way round.
    #[test]
    fn a_mirroring_frame_reverses_the_ring_order() {
        use crate::core::frame::WorldFrame;
        use glam::DMat3;
        let n = 8;
        let nodes: Vec<DVec3> = (0..n)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / n as f64;
                DVec3::new(a.cos(), a.sin(), 0.0)
            })
            .collect();
        let ring = Ring {
            index: 0,
            plane: Plane::normal_to(DVec3::ZERO, DVec3::Z),
            nodes: nodes.clone(),
            center: DVec3::ZERO,
            area_mm2: 0.0,
            perimeter_mm: 0.0,
            min_diameter_mm: 0.0,
            max_diameter_mm: 0.0,
            arc_length_mm: 0.0,
            finalized_by_slice: 0,
            emitted_ms: 0.0,
            cut_by_border: false,
        };
        let f = WorldFrame {
            name: "mirror".into(),
            rotation: DMat3::from_diagonal(DVec3::new(1.0, 1.0, -1.0)),
            origin_mm: DVec3::new(0.0, 0.0, 5.0),
        };
        assert!(f.mirrors());
        let w = ring.in_frame(&f);
        assert_eq!(w.nodes[0], f.point(nodes[0]));
        for k in 1..n {
            assert_eq!(w.nodes[k], f.point(nodes[n - k]), "node {k}");
        }
        assert_eq!(w.plane.normal, DVec3::NEG_Z);
        // in the identity frame the ring is not copied
        assert!(matches!(
            ring.in_frame(&WorldFrame::voxel()),
            std::borrow::Cow::Borrowed(_)
        ));
    }
}
