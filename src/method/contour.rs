//! Step 5 (second half), 6 and 8: the alpha shape of a section's lumen
//! region on spade's Delaunay triangulation, its outer boundary as a polygon
//! running counter-clockwise in the plane frame (clockwise seen looking along
//! the tangent, CONTRACTS §3), the correction of the smoothing's inward bias,
//! and arc-length resampling to N nodes. All in plane coordinates (mm).

use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

/// Why no contour could be made.
#[derive(Debug, Clone, PartialEq)]
pub enum ContourError {
    TooFewPoints,
    Triangulation(String),
    NoBoundary,
}

impl std::fmt::Display for ContourError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ContourError::TooFewPoints => write!(f, "too few lumen points for an alpha shape"),
            ContourError::Triangulation(e) => write!(f, "Delaunay triangulation failed: {e}"),
            ContourError::NoBoundary => write!(f, "alpha shape has no closed boundary"),
        }
    }
}

/// Signed area (mm², positive counter-clockwise) of a closed polygon.
pub fn signed_area(poly: &[[f64; 2]]) -> f64 {
    signed_area_by(poly.len(), |i| poly[i])
}

/// Perimeter (mm) of a closed polygon.
pub fn perimeter(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    (0..n).map(|i| dist(poly[i], poly[(i + 1) % n])).sum()
}

/// Area centroid of a closed polygon (falls back to the vertex mean for a
/// degenerate polygon).
pub fn centroid(poly: &[[f64; 2]]) -> [f64; 2] {
    let n = poly.len();
    let a = signed_area(poly);
    if a.abs() < 1e-12 {
        let s = poly
            .iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        return [s[0] / n as f64, s[1] / n as f64];
    }
    let (mut cx, mut cy) = (0.0, 0.0);
    for i in 0..n {
        let p = poly[i];
        let q = poly[(i + 1) % n];
        let w = p[0] * q[1] - q[0] * p[1];
        cx += (p[0] + q[0]) * w;
        cy += (p[1] + q[1]) * w;
    }
    [cx / (6.0 * a), cy / (6.0 * a)]
}

fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
}

/// The outer boundary of the alpha shape of `points`: the union of Delaunay
/// triangles whose circumradius is below `alpha_mm`. Returned
/// counter-clockwise, from its point that comes first in `points`. Holes
/// and smaller pieces are dropped.
pub fn alpha_shape_boundary(
    points: &[[f64; 2]],
    alpha_mm: f64,
) -> Result<Vec<[f64; 2]>, ContourError> {
    let keys: Vec<u32> = (0..points.len() as u32).collect();
    alpha_shape_boundary_keyed(points, &keys, alpha_mm)
}

/// A point to triangulate and its key (its place among all the points of
/// the section, [`alpha_shape_boundary_keyed`]).
struct Keyed {
    at: Point2<f64>,
    key: u32,
}

impl HasPosition for Keyed {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.at
    }
}

/// [`alpha_shape_boundary`] of a part of a section's points: `keys[i]` is
/// point `i`'s place among all of them. Everything the result depends on
/// goes by the keys, not by the order of the triangulation's making (each
/// point's nudge, the order loops are followed in, the choice where two
/// loops meet at a point, the boundary's first point), so that leaving
/// out points the outer boundary does not depend on gives the same
/// boundary to the bit (`Sectioner` leaves out the region's pixels deep
/// inside it).
pub fn alpha_shape_boundary_keyed(
    points: &[[f64; 2]],
    keys: &[u32],
    alpha_mm: f64,
) -> Result<Vec<[f64; 2]>, ContourError> {
    if points.len() < 3 {
        return Err(ContourError::TooFewPoints);
    }
    // dynamic allocation: once per section (the triangulation). Each point
    // moved by a fixed sub-nanometre offset of its own: the section's grid
    // pixels are co-circular four by four, where Delaunay's in-circle test
    // would fall back to exact arithmetic for every square; nudged, the
    // fast floating-point test decides, and no triangle's circumradius
    // changes by more than the nudge.
    let pts: Vec<Keyed> = points
        .iter()
        .zip(keys)
        .map(|(p, &key)| {
            let (dx, dy) = nudge_mm(key as usize);
            Keyed {
                at: Point2::new(p[0] + dx, p[1] + dy),
                key,
            }
        })
        .collect();
    let tri = DelaunayTriangulation::<Keyed>::bulk_load(pts)
        .map_err(|e| ContourError::Triangulation(format!("{e:?}")))?;
    let alpha_2 = alpha_mm * alpha_mm;
    let mut kept = vec![false; tri.num_all_faces()];
    for face in tri.inner_faces() {
        let (_, r2) = face.circumcircle();
        kept[face.fix().index()] = r2 < alpha_2;
    }
    let key: Vec<u32> = tri.vertices().map(|v| v.data().key).collect();
    // Boundary edges, directed with the kept face on their left.
    let mut next: Vec<Vec<usize>> = vec![Vec::new(); tri.num_vertices()];
    let mut edges = 0usize;
    for face in tri.inner_faces() {
        if !kept[face.fix().index()] {
            continue;
        }
        for e in face.adjacent_edges() {
            let other = e.rev().face();
            let outside = other.is_outer() || !kept[other.fix().index()];
            if outside {
                next[e.from().fix().index()].push(e.to().fix().index());
                edges += 1;
            }
        }
    }
    if edges < 3 {
        return Err(ContourError::NoBoundary);
    }
    // where loops meet at a point, the one to the highest key goes first
    // (taken from the end); loops are started from the lowest key up
    let mut starts: Vec<usize> = Vec::new();
    for (v, out) in next.iter_mut().enumerate() {
        if !out.is_empty() {
            out.sort_unstable_by_key(|&t| key[t]);
            starts.push(v);
        }
    }
    starts.sort_unstable_by_key(|&v| key[v]);
    let pos: Vec<[f64; 2]> = tri
        .vertices()
        .map(|v| {
            let p = v.position();
            [p.x, p.y]
        })
        .collect();
    let mut best: Option<(f64, Vec<usize>)> = None;
    for start in starts {
        while let Some(mut cur) = next[start].pop() {
            let mut lp = vec![start];
            let mut guard = 0;
            while cur != start && guard <= edges {
                lp.push(cur);
                match next[cur].pop() {
                    Some(n) => cur = n,
                    None => break,
                }
                guard += 1;
            }
            if cur != start || lp.len() < 3 {
                continue;
            }
            let a = signed_area_by(lp.len(), |i| pos[lp[i]]);
            if a > 0.0 && best.as_ref().is_none_or(|b| a > b.0) {
                best = Some((a, lp));
            }
        }
    }
    let (_, mut lp) = best.ok_or(ContourError::NoBoundary)?;
    // from the point of the lowest key
    if let Some(first) = (0..lp.len()).min_by_key(|&i| key[lp[i]]) {
        lp.rotate_left(first);
    }
    Ok(lp.into_iter().map(|v| pos[v]).collect())
}

/// [`signed_area`] of the closed polygon of `n` points, point `i` at
/// `at(i)`.
fn signed_area_by(n: usize, at: impl Fn(usize) -> [f64; 2]) -> f64 {
    let mut a = 0.0;
    for i in 0..n {
        let (p, q) = (at(i), at((i + 1) % n));
        a += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * a
}

/// The largest nudge of a point before triangulation, mm.
const NUDGE_MM: f64 = 1e-9;

/// Point `i`'s fixed nudge (each axis within ±[`NUDGE_MM`]): a hash of its
/// index, so the same points give the same triangulation every time.
fn nudge_mm(i: usize) -> (f64, f64) {
    let mut z = (i as u64)
        .wrapping_add(1)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    let unit = |bits: u64| (bits & 0xFFFF_FFFF) as f64 / u32::MAX as f64 * 2.0 - 1.0;
    (NUDGE_MM * unit(z), NUDGE_MM * unit(z >> 32))
}

/// Resamples a closed polygon to `n` nodes equally spaced in arc length,
/// starting where the ray from the centroid along +x crosses it (so that
/// consecutive rings start at about the same angle in their frames).
pub fn resample_closed(poly: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let m = poly.len();
    let c = centroid(poly);
    // Find the start: the crossing of y = c.y with the largest x.
    let mut start_edge = 0;
    let mut start_t = 0.0;
    let mut best_x = f64::NEG_INFINITY;
    for i in 0..m {
        let p = poly[i];
        let q = poly[(i + 1) % m];
        let (dp, dq) = (p[1] - c[1], q[1] - c[1]);
        if (dp <= 0.0 && dq > 0.0) || (dp >= 0.0 && dq < 0.0) {
            let t = dp / (dp - dq);
            let x = p[0] + t * (q[0] - p[0]);
            if x > best_x {
                best_x = x;
                start_edge = i;
                start_t = t;
            }
        }
    }
    // Rotate the polygon so it starts at that crossing.
    let p0 = poly[start_edge];
    let q0 = poly[(start_edge + 1) % m];
    let first = [
        p0[0] + start_t * (q0[0] - p0[0]),
        p0[1] + start_t * (q0[1] - p0[1]),
    ];
    let mut ring = Vec::with_capacity(m + 2);
    ring.push(first);
    for k in 1..=m {
        ring.push(poly[(start_edge + k) % m]);
    }
    ring.push(first);
    let total: f64 = ring.windows(2).map(|w| dist(w[0], w[1])).sum();
    let mut out = Vec::with_capacity(n);
    let step = total / n as f64;
    let mut seg = 0;
    let mut seg_start = 0.0;
    for k in 0..n {
        let s = k as f64 * step;
        while seg + 1 < ring.len() - 1 && seg_start + dist(ring[seg], ring[seg + 1]) < s {
            seg_start += dist(ring[seg], ring[seg + 1]);
            seg += 1;
        }
        let l = dist(ring[seg], ring[seg + 1]);
        let t = if l > 0.0 {
            ((s - seg_start) / l).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (p, q) = (ring[seg], ring[seg + 1]);
        out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
    }
    out
}

/// Moves each node of a counter-clockwise ring outward by `σ²κ/2`, the
/// inward shift of the iso-line of a Gaussian-smoothed indicator at a wall of
/// curvature κ. κ comes from the circle through the nodes `span` apart on
/// either side.
pub fn correct_smoothing_bias(ring: &mut [[f64; 2]], sigma_mm: f64, span: usize) {
    let n = ring.len();
    if sigma_mm <= 0.0 || n < 3 {
        return;
    }
    let span = span.clamp(1, (n - 1) / 2);
    let orig = ring.to_vec();
    for i in 0..n {
        let a = orig[(i + n - span) % n];
        let b = orig[i];
        let c = orig[(i + span) % n];
        let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
        let denom = dist(a, b) * dist(b, c) * dist(a, c);
        if denom <= 0.0 {
            continue;
        }
        let kappa = 2.0 * cross / denom;
        // Outward normal of a counter-clockwise ring: tangent turned right.
        let t = [c[0] - a[0], c[1] - a[1]];
        let tl = (t[0] * t[0] + t[1] * t[1]).sqrt();
        if tl <= 0.0 {
            continue;
        }
        let nrm = [t[1] / tl, -t[0] / tl];
        // A shift larger than σ/2 would mean κ is not resolved; cap it.
        let shift = (0.5 * sigma_mm * sigma_mm * kappa).clamp(-0.5 * sigma_mm, 0.5 * sigma_mm);
        ring[i] = [b[0] + shift * nrm[0], b[1] + shift * nrm[1]];
    }
}

/// Directions [`Calipers`] measures the width along, 2° apart.
const CALIPER_DIRECTIONS: usize = 90;

/// The directions the caliper widths are measured along, worked out once
/// (by whoever measures many contours: the sectioner makes one).
#[derive(Debug, Clone)]
pub struct Calipers {
    cos: [f64; CALIPER_DIRECTIONS],
    sin: [f64; CALIPER_DIRECTIONS],
}

impl Default for Calipers {
    fn default() -> Self {
        let mut cos = [0f64; CALIPER_DIRECTIONS];
        let mut sin = [0f64; CALIPER_DIRECTIONS];
        for (d, (c, s)) in cos.iter_mut().zip(&mut sin).enumerate() {
            let angle = std::f64::consts::PI * d as f64 / CALIPER_DIRECTIONS as f64;
            (*c, *s) = (angle.cos(), angle.sin());
        }
        Calipers { cos, sin }
    }
}

impl Calipers {
    /// Min and max caliper width of a closed polygon (mm), over the 90
    /// directions. Each node is projected on all the directions at once
    /// (a loop over the directions, which vectorises), each direction's
    /// extremes kept as it goes: the same projections as one direction at
    /// a time, so the same widths.
    pub fn widths_mm(&self, nodes: &[[f64; 2]]) -> (f64, f64) {
        let (cos, sin) = (&self.cos, &self.sin);
        let mut lowest = [f64::INFINITY; CALIPER_DIRECTIONS];
        let mut highest = [f64::NEG_INFINITY; CALIPER_DIRECTIONS];
        for node in nodes {
            for d in 0..CALIPER_DIRECTIONS {
                let along = node[0] * cos[d] + node[1] * sin[d];
                // selects, not `f64::min`/`max` (whose NaN rule keeps the
                // loop scalar): the same for the nodes' finite values
                lowest[d] = if along < lowest[d] { along } else { lowest[d] };
                highest[d] = if along > highest[d] {
                    along
                } else {
                    highest[d]
                };
            }
        }
        let mut min_width_mm = f64::INFINITY;
        let mut max_width_mm = 0f64;
        for (hi, lo) in highest.iter().zip(&lowest) {
            min_width_mm = min_width_mm.min(hi - lo);
            max_width_mm = max_width_mm.max(hi - lo);
        }
        (min_width_mm, max_width_mm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn disc_points(r: f64, px: f64) -> Vec<[f64; 2]> {
        let mut pts = Vec::new();
        let n = (r / px).ceil() as i32 + 1;
        for j in -n..=n {
            for i in -n..=n {
                let p = [i as f64 * px + 0.013, j as f64 * px - 0.007];
                if (p[0] * p[0] + p[1] * p[1]).sqrt() <= r {
                    pts.push(p);
                }
            }
        }
        for k in 0..120 {
            let a = 2.0 * PI * k as f64 / 120.0;
            pts.push([r * a.cos(), r * a.sin()]);
        }
        pts
    }

    #[test]
    fn alpha_shape_of_a_disc_is_its_circle() {
        let pts = disc_points(3.0, 0.3);
        let b = alpha_shape_boundary(&pts, 2.5 * 0.3).unwrap();
        assert!(signed_area(&b) > 0.0);
        for p in &b {
            let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
            // Pixel centres within a sliver of the wall may become vertices.
            assert!((r - 3.0).abs() < 0.05 * 0.3, "boundary vertex at r = {r}");
        }
        let area = signed_area(&b);
        assert!((area - PI * 9.0).abs() / (PI * 9.0) < 0.005);
    }

    #[test]
    fn alpha_shape_bridges_narrow_notches_only() {
        // A square with a 1-px wide slot: alpha 2.5 px bridges it.
        let px = 1.0;
        let mut pts = Vec::new();
        for j in 0..20 {
            for i in 0..20 {
                if !(i == 10 && j > 5) {
                    pts.push([i as f64 * px, j as f64 * px]);
                }
            }
        }
        let b = alpha_shape_boundary(&pts, 2.5).unwrap();
        assert!((signed_area(&b) - 19.0 * 19.0).abs() < 1e-6);
        // With alpha below the slot's half-width the slot stays open.
        let b = alpha_shape_boundary(&pts, 0.8).unwrap();
        assert!(signed_area(&b) < 19.0 * 19.0 - 5.0);
    }

    #[test]
    fn resampling_keeps_perimeter_and_orientation() {
        let poly: Vec<[f64; 2]> = (0..37)
            .map(|k| {
                let a = 2.0 * PI * k as f64 / 37.0;
                [4.0 * a.cos() + 1.0, 2.0 * a.sin() - 3.0]
            })
            .collect();
        let r = resample_closed(&poly, 100);
        assert_eq!(r.len(), 100);
        assert!((perimeter(&r) - perimeter(&poly)).abs() / perimeter(&poly) < 0.01);
        assert!(signed_area(&r) > 0.0);
        let steps: Vec<f64> = (0..100).map(|i| dist(r[i], r[(i + 1) % 100])).collect();
        let mean = steps.iter().sum::<f64>() / 100.0;
        assert!(steps.iter().all(|s| (s - mean).abs() < 0.2 * mean));
        // starts on the +x side at the centroid's y
        let c = centroid(&poly);
        assert!((r[0][1] - c[1]).abs() < 1e-9 && r[0][0] > c[0]);
    }

    #[test]
    fn bias_correction_restores_a_shrunken_circle() {
        let (r_true, sigma) = (2.5, 0.6);
        let shrunk = r_true - sigma * sigma / (2.0 * r_true);
        let mut ring: Vec<[f64; 2]> = (0..100)
            .map(|k| {
                let a = 2.0 * PI * k as f64 / 100.0;
                [shrunk * a.cos(), shrunk * a.sin()]
            })
            .collect();
        correct_smoothing_bias(&mut ring, sigma, 6);
        for p in &ring {
            let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
            assert!((r - r_true).abs() < 0.01, "r = {r}");
        }
    }

    /// The caliper widths of a tilted ellipse: 2b and 2a within the 2°
    /// directions' reach, and bit for bit those of one direction at a time.
    #[test]
    fn caliper_widths_of_an_ellipse() {
        let (a, b, tilt): (f64, f64, f64) = (4.0, 1.5, 0.3);
        let nodes: Vec<[f64; 2]> = (0..100)
            .map(|k| {
                let t = 2.0 * PI * k as f64 / 100.0;
                let (x, y) = (a * t.cos(), b * t.sin());
                [
                    x * tilt.cos() - y * tilt.sin() + 7.0,
                    x * tilt.sin() + y * tilt.cos() - 2.0,
                ]
            })
            .collect();
        let (min_mm, max_mm) = Calipers::default().widths_mm(&nodes);
        assert!((min_mm - 2.0 * b).abs() < 0.02, "min {min_mm}");
        assert!((max_mm - 2.0 * a).abs() < 0.02, "max {max_mm}");
        let one_at_a_time = (0..90).fold((f64::INFINITY, 0f64), |(lo_w, hi_w), d| {
            let angle = PI * d as f64 / 90.0;
            let along = nodes
                .iter()
                .map(|n| n[0] * angle.cos() + n[1] * angle.sin());
            let w = along.clone().fold(f64::NEG_INFINITY, f64::max)
                - along.fold(f64::INFINITY, f64::min);
            (lo_w.min(w), hi_w.max(w))
        });
        assert_eq!(
            (min_mm.to_bits(), max_mm.to_bits()),
            (one_at_a_time.0.to_bits(), one_at_a_time.1.to_bits())
        );
    }
}
