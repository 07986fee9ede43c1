//! Geometry every layer shares: the section plane and its frame.

use glam::DVec3;

/// A cross-section plane with an orthonormal in-plane frame; `e1 × e2 =
/// normal`, and `normal` is the centerline tangent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub origin: DVec3,
    pub normal: DVec3,
    pub e1: DVec3,
    pub e2: DVec3,
}

impl Plane {
    /// The plane through `origin` normal to the unit vector `normal`, with
    /// some in-plane frame (for sections whose frame does not matter).
    pub fn normal_to(origin: DVec3, normal: DVec3) -> Self {
        let e1 = any_perpendicular(normal);
        Plane {
            origin,
            normal,
            e1,
            e2: normal.cross(e1),
        }
    }

    /// World point (mm) of plane coordinates (mm).
    pub fn to_world(&self, x_mm: f64, y_mm: f64) -> DVec3 {
        self.origin + self.e1 * x_mm + self.e2 * y_mm
    }

    /// `Ax + By + Cz + D` of eq. (8) with `(A, B, C)` the unit normal: the
    /// signed distance in mm, positive ahead of the plane.
    pub fn signed_distance(&self, p: DVec3) -> f64 {
        (p - self.origin).dot(self.normal)
    }
}

/// A unit vector perpendicular to `t`.
pub fn any_perpendicular(t: DVec3) -> DVec3 {
    let helper = if t.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    (helper - t * helper.dot(t)).normalize()
}

/// The angle between two lines along the unit directions `a` and `b`,
/// degrees in [0, 90]: how far a section plane's normal is from the true
/// tangent, whichever way either points.
pub fn line_angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.dot(b).abs().min(1.0).acos().to_degrees()
}
