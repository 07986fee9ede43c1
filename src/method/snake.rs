//! Step 3: the GVF snake that moves to the centerline (eq. 5: α = β = 0,
//! Γ = 1, the 6-neighbour external force of eq. 4), one node at a time as
//! the snake grows (see `track`: each node is placed l_des ahead along the
//! tangent and moves only in its normal plane, so neighbour distances stay
//! near l_des), and the centerline geometry the later steps need: tangents
//! and a rotation-minimising frame.

use glam::DVec3;

use crate::core::geometry::any_perpendicular;
use crate::method::gvf::GvfField;

/// Unit tangents of a polyline by a centred difference over up to
/// `half_width` nodes each side (one-sided near the ends).
pub fn tangents(points: &[DVec3], half_width: usize) -> Vec<DVec3> {
    let n = points.len();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let a = i.saturating_sub(half_width);
        let b = (i + half_width).min(n - 1);
        let k = (i - a).min(b - i);
        let t = if k == half_width {
            // Weighted sum of symmetric differences: smoother than one chord.
            (1..=k)
                .map(|m| (points[i + m] - points[i - m]) / m as f64)
                .sum::<DVec3>()
        } else {
            // Near an end: the chord over the nodes there is (a short
            // one-sided difference would follow the noise of one node).
            points[b] - points[a]
        };
        out.push(t.normalize_or(DVec3::Z));
    }
    out
}

/// In-plane axes `(e1, e2)` at every node by double reflection (Wang et al.
/// 2008): a rotation-minimising frame, so consecutive rings do not spin.
/// `e1 × e2 = tangent`.
pub fn rotation_minimising_frame(points: &[DVec3], tangents: &[DVec3]) -> Vec<(DVec3, DVec3)> {
    let mut out: Vec<(DVec3, DVec3)> = Vec::with_capacity(points.len());
    for i in 0..points.len() {
        let t = tangents[i];
        let e1 = match i {
            0 => any_perpendicular(t),
            _ => reflect_frame(points[i - 1], tangents[i - 1], out[i - 1].0, points[i], t),
        };
        out.push((e1, t.cross(e1)));
    }
    out
}

/// One step of the double-reflection frame: the `e1` at `(p1, t1)` carried
/// from `e0` at `(p0, t0)` with the least rotation. Orthonormal to `t1`.
pub fn reflect_frame(p0: DVec3, t0: DVec3, e0: DVec3, p1: DVec3, t1: DVec3) -> DVec3 {
    let v1 = p1 - p0;
    let c1 = v1.dot(v1);
    let (r_l, t_l) = if c1 > 1e-18 {
        (
            e0 - v1 * (2.0 / c1 * v1.dot(e0)),
            t0 - v1 * (2.0 / c1 * v1.dot(t0)),
        )
    } else {
        (e0, t0)
    };
    let v2 = t1 - t_l;
    let c2 = v2.dot(v2);
    let r = if c2 > 1e-18 {
        r_l - v2 * (2.0 / c2 * v2.dot(r_l))
    } else {
        r_l
    };
    (r - t1 * r.dot(t1)).normalize_or(e0)
}

/// Arc length (mm) of a polyline.
pub fn length(points: &[DVec3]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).length()).sum()
}

/// How one node settles ([`settle`]), in physical units: derived from the
/// `[snake]` config and the slice spacing of the run (not itself a config
/// section).
#[derive(Debug, Clone, Copy)]
pub struct Settling {
    /// The desired node spacing l_des, mm.
    pub l_des_mm: f64,
    /// Iteration cap of one node's settling.
    pub iterations: u32,
    /// Settled once a move is shorter than this, mm.
    pub tolerance_mm: f64,
    /// Largest move of a node in one iteration, mm.
    pub max_step_mm: f64,
}

/// One node of the growing snake: moves it along `−V_ext` (eq. 5) within the
/// plane normal to `t` (so it does not slide along the axis) until it moves
/// less than the tolerance. `inside(p)` tells whether a point is in the lumen (outside the wall `V`
/// points back at it, so a move that would leave the lumen is halved until
/// it does not, or dropped); it may answer that
/// its data has not arrived, which stops the settling with that answer.
pub fn settle<E>(
    mut node: DVec3,
    t: DVec3,
    gvf: &GvfField,
    p: &Settling,
    inside: &mut dyn FnMut(DVec3) -> Result<bool, E>,
) -> Result<(DVec3, u32), E> {
    let gain = if gvf.max_magnitude > 0.0 {
        p.max_step_mm / gvf.max_magnitude
    } else {
        0.0
    };
    for it in 1..=p.iterations {
        let f = -gvf.external_force(node) * gain;
        let mut f = f - t * f.dot(t);
        if f.length() > p.max_step_mm {
            f *= p.max_step_mm / f.length();
        }
        let mut moved = false;
        for _ in 0..5 {
            if inside(node + f)? {
                node += f;
                moved = true;
                break;
            }
            f *= 0.5;
        }
        if !moved || f.length() < p.tolerance_mm {
            return Ok((node, it));
        }
    }
    Ok((node, p.iterations))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn helix(n: usize) -> Vec<DVec3> {
        (0..n)
            .map(|k| {
                let s = k as f64 * 0.05;
                DVec3::new(10.0 * s.cos(), 10.0 * s.sin(), 3.0 * s)
            })
            .collect()
    }

    #[test]
    fn tangents_of_a_circle_are_perpendicular_to_the_radius() {
        let pts: Vec<DVec3> = (0..60)
            .map(|k| {
                let a = 2.0 * PI * k as f64 / 200.0;
                DVec3::new(20.0 * a.cos(), 20.0 * a.sin(), 0.0)
            })
            .collect();
        let t = tangents(&pts, 2);
        for (p, ti) in pts.iter().zip(&t).skip(2).take(55) {
            assert!(p.normalize().dot(*ti).abs() < 1e-6);
            assert!((ti.length() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn frame_is_orthonormal_and_does_not_spin_on_a_straight_line() {
        let pts: Vec<DVec3> = (0..50)
            .map(|k| DVec3::new(0.3, 0.1, 1.0) * k as f64)
            .collect();
        let t = tangents(&pts, 2);
        let f = rotation_minimising_frame(&pts, &t);
        for ((e1, e2), ti) in f.iter().zip(&t) {
            assert!(
                e1.dot(*ti).abs() < 1e-9 && e2.dot(*ti).abs() < 1e-9 && e1.dot(*e2).abs() < 1e-9
            );
            assert!((e1.cross(*e2) - *ti).length() < 1e-9);
            assert!((*e1 - f[0].0).length() < 1e-9);
        }
        // On a helix the frame stays orthonormal.
        let h = helix(200);
        let th = tangents(&h, 2);
        for ((e1, e2), ti) in rotation_minimising_frame(&h, &th).iter().zip(&th) {
            assert!(e1.dot(*ti).abs() < 1e-9 && (e1.cross(*e2) - *ti).length() < 1e-9);
        }
    }
}
