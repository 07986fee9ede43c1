//! The tracker's unit tests.

use glam::DVec3;

use crate::method::track::growth::end_tangent;

#[test]
fn end_tangent_follows_a_circle() {
    let radius_mm = 15.0;
    let points: Vec<DVec3> = (0..6)
        .map(|index| {
            let angle = index as f64 / radius_mm;
            DVec3::new(radius_mm * angle.cos(), radius_mm * angle.sin(), 0.0)
        })
        .collect();
    let tangent = end_tangent(&points).unwrap();
    let angle = 5.0 / radius_mm;
    let want = DVec3::new(-angle.sin(), angle.cos(), 0.0);
    assert!(
        tangent.angle_between(want).to_degrees() < 0.5,
        "{tangent} vs {want}"
    );
    let line: Vec<DVec3> = (0..4)
        .map(|index| DVec3::new(0.0, 0.0, index as f64))
        .collect();
    assert!((end_tangent(&line).unwrap() - DVec3::Z).length() < 1e-12);
}
