//! Step 3: the GVF snake that moves to the centerline (eq. 5: α = β = 0,
//! Γ = 1, the 6-neighbour external force of eq. 4), its resampling to keep
//! neighbour distances in [0.5, 1.5]·l_des, and the centerline geometry the
//! later steps need: tangents and a rotation-minimising frame.

use glam::DVec3;

use crate::gvf::GvfField;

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
    let n = points.len();
    let mut out = Vec::with_capacity(n);
    if n == 0 {
        return out;
    }
    let t0 = tangents[0];
    let helper = if t0.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let mut r = (helper - t0 * helper.dot(t0)).normalize();
    out.push((r, t0.cross(r)));
    for i in 0..n - 1 {
        let v1 = points[i + 1] - points[i];
        let c1 = v1.dot(v1);
        let (ti, tn) = (tangents[i], tangents[i + 1]);
        let (r_l, t_l) = if c1 > 1e-18 {
            (
                r - v1 * (2.0 / c1 * v1.dot(r)),
                ti - v1 * (2.0 / c1 * v1.dot(ti)),
            )
        } else {
            (r, ti)
        };
        let v2 = tn - t_l;
        let c2 = v2.dot(v2);
        let mut rn = if c2 > 1e-18 {
            r_l - v2 * (2.0 / c2 * v2.dot(r_l))
        } else {
            r_l
        };
        // Re-orthonormalise against round-off.
        rn = (rn - tn * rn.dot(tn)).normalize_or(r);
        r = rn;
        out.push((r, tn.cross(r)));
    }
    out
}

/// Arc length (mm) of a polyline.
pub fn length(points: &[DVec3]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).length()).sum()
}

/// Resamples a polyline to nodes `spacing_mm` apart along its arc length,
/// keeping both ends (the last step may be shorter... it is spread evenly).
pub fn resample_uniform(points: &[DVec3], spacing_mm: f64) -> Vec<DVec3> {
    if points.len() < 2 {
        return points.to_vec();
    }
    let total = length(points);
    let segments = ((total / spacing_mm).round() as usize).max(1);
    let step = total / segments as f64;
    let mut out = Vec::with_capacity(segments + 1);
    out.push(points[0]);
    let mut seg = 0;
    let mut seg_start = 0.0;
    for k in 1..segments {
        let s = k as f64 * step;
        while seg + 2 < points.len() && seg_start + (points[seg + 1] - points[seg]).length() < s {
            seg_start += (points[seg + 1] - points[seg]).length();
            seg += 1;
        }
        let l = (points[seg + 1] - points[seg]).length();
        let t = if l > 0.0 {
            ((s - seg_start) / l).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(points[seg].lerp(points[seg + 1], t));
    }
    out.push(points[points.len() - 1]);
    out
}

/// The paper's snake resampling: merges neighbours closer than 0.5·l_des
/// and inserts a node between neighbours farther than 1.5·l_des.
pub fn keep_spacing(points: &mut Vec<DVec3>, l_des_mm: f64) {
    let mut i = 0;
    while i + 1 < points.len() {
        let d = (points[i + 1] - points[i]).length();
        if d < 0.5 * l_des_mm && points.len() > 2 {
            let m = points[i].lerp(points[i + 1], 0.5);
            // Keep the end nodes where they are.
            if i == 0 {
                points.remove(1);
            } else if i + 2 == points.len() {
                points.remove(i);
            } else {
                points[i] = m;
                points.remove(i + 1);
            }
        } else if d > 1.5 * l_des_mm {
            let m = points[i].lerp(points[i + 1], 0.5);
            points.insert(i + 1, m);
        } else {
            i += 1;
        }
    }
}

/// Snake parameters in physical units.
#[derive(Debug, Clone, Copy)]
pub struct SnakeParams {
    pub l_des_mm: f64,
    pub iterations: u32,
    pub tolerance_mm: f64,
    /// Largest move of a node in one iteration, mm.
    pub max_step_mm: f64,
    pub tangent_half_width: usize,
}

/// Outcome of a snake run.
#[derive(Debug, Clone)]
pub struct SnakeResult {
    pub nodes: Vec<DVec3>,
    pub iterations: u32,
    pub converged: bool,
}

/// Moves the nodes along `−V_ext` (eq. 5), within the plane normal to the
/// local tangent so that they do not slide along the axis, until no node
/// moves more than the tolerance. The end nodes move in their plane too.
///
/// `inside(p)` tells whether a point is in the lumen. Outside the wall `V`
/// points back at the wall, so `−V` would push a node that crossed it ever
/// farther out; a move that would leave the lumen is halved until it does
/// not (or dropped).
pub fn run(
    mut nodes: Vec<DVec3>,
    gvf: &GvfField,
    p: &SnakeParams,
    inside: &dyn Fn(DVec3) -> bool,
) -> SnakeResult {
    // Scale so that the strongest force in the field moves a node by
    // `max_step_mm`: eq. (5) in voxel units, made spacing-independent.
    let gain = if gvf.max_magnitude > 0.0 {
        p.max_step_mm / gvf.max_magnitude
    } else {
        0.0
    };
    let mut converged = false;
    let mut it = 0;
    while it < p.iterations {
        it += 1;
        let t = tangents(&nodes, p.tangent_half_width);
        let mut largest = 0f64;
        for (node, ti) in nodes.iter_mut().zip(&t) {
            let f = -gvf.external_force(*node) * gain;
            let f = f - *ti * f.dot(*ti);
            let mut f = if f.length() > p.max_step_mm {
                f * (p.max_step_mm / f.length())
            } else {
                f
            };
            let mut tries = 0;
            while !inside(*node + f) && tries < 4 {
                f *= 0.5;
                tries += 1;
            }
            if inside(*node + f) {
                *node += f;
                largest = largest.max(f.length());
            }
        }
        keep_spacing(&mut nodes, p.l_des_mm);
        // Tangent errors let a little of the force through along the axis;
        // respacing now and then keeps that from bunching the nodes.
        if it % 10 == 0 {
            remove_folds(&mut nodes, MAX_TURN_RAD);
            nodes = resample_uniform(&nodes, p.l_des_mm);
        }
        if largest < p.tolerance_mm {
            converged = true;
            break;
        }
    }
    remove_folds(&mut nodes, MAX_TURN_RAD);
    SnakeResult {
        nodes,
        iterations: it,
        converged,
    }
}

/// Largest turn between consecutive centerline segments that a tube can
/// make within one node spacing (a real bend turns a few degrees).
pub const MAX_TURN_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// Drops interior nodes where the polyline turns by more than `max_turn_rad`
/// (a zigzag or a fold, never a real bend at node spacing), repeatedly.
pub fn remove_folds(points: &mut Vec<DVec3>, max_turn_rad: f64) {
    let cos_max = max_turn_rad.cos();
    loop {
        let mut worst: Option<(f64, usize)> = None;
        for i in 1..points.len().saturating_sub(1) {
            let a = (points[i] - points[i - 1]).normalize_or_zero();
            let b = (points[i + 1] - points[i]).normalize_or_zero();
            let c = a.dot(b);
            if c < cos_max && worst.is_none_or(|w| c < w.0) {
                worst = Some((c, i));
            }
        }
        match worst {
            Some((_, i)) if points.len() > 3 => {
                points.remove(i);
            }
            _ => return,
        }
    }
}

/// One pass of `[1, 2, 1] / 4` smoothing on the interior nodes.
pub fn smooth(points: &mut [DVec3]) {
    if points.len() < 3 {
        return;
    }
    let orig = points.to_vec();
    for i in 1..points.len() - 1 {
        points[i] = (orig[i - 1] + orig[i] * 2.0 + orig[i + 1]) * 0.25;
    }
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

    #[test]
    fn spacing_rules_hold_after_keep_spacing() {
        let mut pts = vec![
            DVec3::ZERO,
            DVec3::new(0.0, 0.0, 0.2),
            DVec3::new(0.0, 0.0, 1.2),
            DVec3::new(0.0, 0.0, 5.0),
            DVec3::new(0.0, 0.0, 5.3),
            DVec3::new(0.0, 0.0, 6.0),
        ];
        keep_spacing(&mut pts, 1.0);
        for w in pts.windows(2) {
            let d = (w[1] - w[0]).length();
            assert!((0.5..=1.5).contains(&d), "neighbour distance {d}");
        }
        assert_eq!(pts[0], DVec3::ZERO);
        assert_eq!(*pts.last().unwrap(), DVec3::new(0.0, 0.0, 6.0));
    }

    #[test]
    fn folds_are_removed_and_bends_kept() {
        let mut bend: Vec<DVec3> = (0..40)
            .map(|k| {
                let a = k as f64 / 12.0;
                DVec3::new(12.0 * (1.0 - a.cos()), 0.0, 12.0 * a.sin())
            })
            .collect();
        let n = bend.len();
        remove_folds(&mut bend, MAX_TURN_RAD);
        assert_eq!(bend.len(), n);
        let mut zig = vec![
            DVec3::ZERO,
            DVec3::Z,
            DVec3::new(0.0, 0.0, 2.0),
            DVec3::new(0.0, 0.0, 1.5),
            DVec3::new(0.0, 0.0, 3.0),
            DVec3::new(0.0, 0.0, 4.0),
        ];
        remove_folds(&mut zig, MAX_TURN_RAD);
        for w in zig.windows(2) {
            assert!(w[1].z > w[0].z, "{zig:?}");
        }
    }

    #[test]
    fn uniform_resampling_keeps_length_and_ends() {
        let h = helix(100);
        let r = resample_uniform(&h, 0.7);
        assert!((length(&r) - length(&h)).abs() < 0.01 * length(&h));
        assert_eq!(r[0], h[0]);
        assert_eq!(*r.last().unwrap(), *h.last().unwrap());
        let step = length(&h) / (r.len() - 1) as f64;
        for w in r.windows(2) {
            assert!(((w[1] - w[0]).length() - step).abs() < 0.01);
        }
    }
}
