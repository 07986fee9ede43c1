use glam::DVec3;

use crate::method::track::end_tangent;

#[test]
fn end_tangent_follows_a_circle() {
    let r = 15.0;
    let pts: Vec<DVec3> = (0..6)
        .map(|k| {
            let a = k as f64 / r;
            DVec3::new(r * a.cos(), r * a.sin(), 0.0)
        })
        .collect();
    let t = end_tangent(&pts).unwrap();
    let a = 5.0 / r;
    let want = DVec3::new(-a.sin(), a.cos(), 0.0);
    assert!(t.angle_between(want).to_degrees() < 0.5, "{t} vs {want}");
    let line: Vec<DVec3> = (0..4).map(|k| DVec3::new(0.0, 0.0, k as f64)).collect();
    assert!((end_tangent(&line).unwrap() - DVec3::Z).length() < 1e-12);
}
