//! The physical frame the outputs are written in. The method works in the
//! voxel frame of DESIGN §3 (voxel `(i, j, k)` at `(i·sx, j·sy, k·sz)` mm);
//! a [`WorldFrame`] maps that onto the input's own frame (patient LPS for
//! DICOM, the sform/qform frame for NIfTI, the voxel frame itself for a raw
//! series), so that the mesh overlays the image in 3D Slicer or ParaView.
//! The map is rigid (orthonormal direction cosines): lengths, areas and
//! angles are the same in both frames.

use glam::{DMat3, DVec3};

/// `world = origin_mm + rotation · voxel_frame_point`.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldFrame {
    /// What the frame is, as `report.json` names it.
    pub name: String,
    /// Columns: the world directions of the voxel axes i, j, k (unit,
    /// orthogonal; a left-handed set, as a reversed slice order gives, is
    /// allowed).
    pub rotation: DMat3,
    /// World position of voxel (0, 0, 0), mm.
    pub origin_mm: DVec3,
}

impl WorldFrame {
    /// The voxel frame itself (raw series).
    pub fn voxel() -> Self {
        WorldFrame {
            name: "voxel frame: (i*sx, j*sy, k*sz) mm".into(),
            rotation: DMat3::IDENTITY,
            origin_mm: DVec3::ZERO,
        }
    }

    pub fn is_identity(&self) -> bool {
        self.rotation == DMat3::IDENTITY && self.origin_mm == DVec3::ZERO
    }

    /// A point of the voxel frame (mm) in this frame (mm).
    pub fn point(&self, p: DVec3) -> DVec3 {
        self.origin_mm + self.rotation * p
    }

    /// A direction (unit vector) of the voxel frame in this frame.
    pub fn direction(&self, d: DVec3) -> DVec3 {
        self.rotation * d
    }

    /// Whether the voxel axes map to a left-handed set in this frame (the
    /// mesh's orientation, outward normals, must then be kept by reversing
    /// the node order of each ring).
    pub fn mirrors(&self) -> bool {
        self.rotation.determinant() < 0.0
    }
}

impl WorldFrame {
    /// A ring in this frame: nodes, centre and plane mapped; a mirroring
    /// frame also reverses the node order (node 0 kept first), so that the
    /// quads' normals still point out of the lumen.
    pub fn ring<'a>(
        &self,
        r: &'a crate::method::ring::Ring,
    ) -> std::borrow::Cow<'a, crate::method::ring::Ring> {
        if self.is_identity() {
            return std::borrow::Cow::Borrowed(r);
        }
        let mut out = r.clone();
        out.nodes = r.nodes.iter().map(|&p| self.point(p)).collect();
        if self.mirrors() && out.nodes.len() > 1 {
            out.nodes[1..].reverse();
        }
        out.center = self.point(r.center);
        out.plane = crate::method::section::Plane {
            origin: self.point(r.plane.origin),
            normal: self.direction(r.plane.normal),
            e1: self.direction(r.plane.e1),
            e2: self.direction(r.plane.e2),
        };
        std::borrow::Cow::Owned(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rigid_frame_keeps_lengths_and_maps_the_origin() {
        let r = DMat3::from_cols(DVec3::Y, DVec3::NEG_X, DVec3::Z);
        let f = WorldFrame {
            name: "test".into(),
            rotation: r,
            origin_mm: DVec3::new(-120.0, 35.5, 7.0),
        };
        assert_eq!(f.point(DVec3::ZERO), f.origin_mm);
        let (a, b) = (DVec3::new(1.0, 2.0, 3.0), DVec3::new(-4.0, 0.5, 9.0));
        assert!(((f.point(a) - f.point(b)).length() - (a - b).length()).abs() < 1e-12);
        assert_eq!(f.direction(DVec3::X), DVec3::Y);
        assert!(!f.mirrors());
        assert!(WorldFrame::voxel().is_identity());
        assert_eq!(f.point(a), f.origin_mm + DVec3::new(-2.0, 1.0, 3.0));
    }

    /// A mirroring frame (a slice order reversed) keeps the quads' normals
    /// outward: node 0 stays first and the others run the other way round.
    #[test]
    fn a_mirroring_frame_reverses_the_ring_order() {
        use crate::method::ring::Ring;
        use crate::method::section::Plane;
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
        let w = f.ring(&ring);
        assert_eq!(w.nodes[0], f.point(nodes[0]));
        for k in 1..n {
            assert_eq!(w.nodes[k], f.point(nodes[n - k]), "node {k}");
        }
        assert_eq!(w.plane.normal, DVec3::NEG_Z);
        // in the identity frame the ring is not copied
        assert!(matches!(
            WorldFrame::voxel().ring(&ring),
            std::borrow::Cow::Borrowed(_)
        ));
    }
}
