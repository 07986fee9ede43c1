//! Where the core block sits in a section: its four corners between the
//! centre and the wall, and the one choice of first corner and normal
//! blend made for the whole tube.

use glam::DVec2;

use crate::core::config::HexConfig;

/// Where the core's corners sit between the centre (0) and the wall (1).
pub(super) fn core_scale(p: &HexConfig) -> f64 {
    p.core_fraction * std::f64::consts::SQRT_2
}

/// The core block's corners in a section (centre at the origin): each
/// `1 − scale` of its distance to the centre in from its wall node,
/// `normal_blend` of the way along the wall's inward normal rather than
/// towards the centre (the normal keeps the lines from the corners
/// orthogonal to the wall in elongated sections). The normal is that of a
/// chord over ±N/16 nodes, so that contour noise does not move the corners.
/// `side_nodes` is the ring nodes a core side (N/4), `first_corner` the
/// ring node at the first corner.
pub(super) fn core_corners(
    wall: &[DVec2],
    side_nodes: usize,
    first_corner: usize,
    scale: f64,
    normal_blend: f64,
) -> [DVec2; 4] {
    let (m, s) = (side_nodes, scale);
    let n = wall.len();
    let h = (m / 4).max(1);
    std::array::from_fn(|j| {
        let i = (first_corner + j * m) % n;
        let w = wall[i];
        let d = wall[(i + h) % n] - wall[(i + n - h) % n];
        let inward = DVec2::new(-d.y, d.x).normalize_or_zero();
        (w * s).lerp(w + inward * ((1.0 - s) * w.length()), normal_blend)
    })
}

/// Smallest sine of a corner angle of a quadrilateral (negative: not
/// convex).
fn core_quality(k: &[DVec2; 4]) -> f64 {
    (0..4)
        .map(|j| {
            let a = k[(j + 1) % 4] - k[j];
            let b = k[(j + 3) % 4] - k[j];
            a.perp_dot(b) / (a.length() * b.length()).max(1e-300)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Whether `p` lies inside the closed polygon (even–odd rule).
fn inside(poly: &[DVec2], p: DVec2) -> bool {
    let n = poly.len();
    let mut odd = false;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            odd = !odd;
        }
    }
    odd
}

/// The core's first corner and its normal blend (see [`core_corners`]):
/// one choice for the whole tube, so that every section has the same
/// topology. The largest blend whose corners lie inside every ring with a
/// convex core (smallest corner sine ≥ 0.3) wins; among its first corners
/// the one giving the squarest core over all rings. `side_nodes` is the
/// ring nodes a core side, `scale` as in [`core_corners`]; returns the
/// first corner's ring node and the blend.
pub(super) fn choose_core(walls: &[Vec<DVec2>], side_nodes: usize, scale: f64) -> (usize, f64) {
    let (m, s) = (side_nodes, scale);
    let mut fallback = (0, f64::NEG_INFINITY);
    for blend in [1.0, 0.75, 0.5, 0.25, 0.0] {
        let mut best: Option<(usize, f64)> = None;
        for c in 0..m {
            let mut q = f64::INFINITY;
            let mut ok = true;
            for w in walls {
                let k = core_corners(w, m, c, s, blend);
                q = q.min(core_quality(&k));
                ok &= k.iter().all(|&p| inside(w, p));
            }
            if blend == 0.0 && q > fallback.1 + 1e-9 {
                fallback = (c, q);
            }
            if ok && q >= 0.3 && best.is_none_or(|b| q > b.1 + 1e-9) {
                best = Some((c, q));
            }
        }
        if let Some((c, _)) = best {
            return (c, blend);
        }
    }
    (fallback.0, 0.0)
}
