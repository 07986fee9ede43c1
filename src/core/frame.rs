//! The physical frame the outputs are written in. The method works in the
//! voxel frame of CONTRACTS §2 (voxel `(i, j, k)` at `(i·sx, j·sy, k·sz)` mm);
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

impl Default for WorldFrame {
    fn default() -> Self {
        WorldFrame::voxel()
    }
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

    /// A point of this frame (mm) back in the voxel frame (mm): the map is
    /// rigid, so the transpose inverts its rotation.
    pub fn to_voxel(&self, p: DVec3) -> DVec3 {
        self.rotation.transpose() * (p - self.origin_mm)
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
        // and back: (-2, 1, 3) from the origin is voxel-frame a
        assert!((f.to_voxel(f.origin_mm + DVec3::new(-2.0, 1.0, 3.0)) - a).length() < 1e-12);
        assert!((f.to_voxel(f.point(b)) - b).length() < 1e-12);
    }
}
