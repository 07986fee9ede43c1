//! The CFD domain: which rings of the ring log the hex mesh spans. Its ends
//! must be clean sections: not a ring the volume's edge cut, not a closing
//! cap (the lumen ends inside the volume: the last rings shrink) nor a
//! ring of its dome, whose section the smoothing shrinks, not a ring
//! tilted so far from its neighbour that their planes cross inside the
//! tube (where a tube leaves the volume through its side). Those end rings
//! are left out; then, while the mesh built on the rest has an inverted
//! cell, or a face past [`MAX_NON_ORTHOGONALITY_DEG`] or [`MAX_SKEWNESS`],
//! within the end quarters, the rings up to it are left out too and the
//! mesh is built again. What was left out, and why, is returned for the
//! report; an export never fails on a study that meshed unless its middle
//! cannot be meshed.
//!
//! A closing cap's dome reaches past its last small ring: the wall there
//! curves along the tube (κ), and the smoothing `G_σ` moves such a wall
//! inward by σ²κ/2, which the contour's correction (of the curvature in
//! the section's plane) does not undo. Its sections are a few per cent
//! small although they hold most of the tube's area: after a cap, the
//! rings whose sections this shrinks by more than [`CURVED_WALL_SHRINK`]
//! of their area (κ from their and their neighbours' radii) are left out
//! too.

use glam::DVec3;
use serde::Serialize;

use super::{HexMesh, build::build_unchecked};
use crate::core::config::HexConfig;
use crate::core::error::{Error, Result};
use crate::mesh::ringlog::{RingFigures, RingSet};

/// A closing cap: an end ring of less than this fraction of the median
/// area of the next rings.
pub const CAP_AREA_FRACTION: f64 = 0.6;
/// The rings an end ring's area is compared with.
const CAP_REFERENCE_RINGS: usize = 6;
/// After a closing cap, a ring whose wall curves along the tube so that
/// the smoothing shrinks its section by more than this fraction of its
/// area (σ²κ/r) is the cap's dome. (On the random tubes' closing ends the
/// rings estimated under 1 % are as accurate as the tube's middle; those
/// over 1.5 %, 2.6–3.8 % smaller.)
pub const CURVED_WALL_SHRINK: f64 = 0.01;
/// Consecutive end rings whose planes' angle θ has `tan θ` past this
/// fraction of (ring spacing / ring radius) cross, or nearly, inside the
/// tube.
const CROSSING_MARGIN: f64 = 0.8;
/// Quality limits of the domain's faces (OpenFOAM's checkMesh warns at
/// 70° and 4).
pub const MAX_NON_ORTHOGONALITY_DEG: f64 = 60.0;
pub const MAX_SKEWNESS: f64 = 3.0;
/// Rebuilds after leaving out end rings with bad cells.
const MAX_REBUILDS: usize = 12;

/// The rings of the domain and what was left out.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DomainTrim {
    /// Indices (in the ring set given) of the domain's first and last ring.
    pub first_ring: usize,
    pub last_ring: usize,
    /// Rings left out at the start and at the end.
    pub left_out_start: usize,
    pub left_out_end: usize,
    /// Why, one line per reason.
    pub reasons: Vec<String>,
}

/// The end rings that are not clean sections (cut by the volume's edge,
/// closing caps and their domes' curved walls, planes crossing the next
/// ring's): the range of rings kept, `first..last` (exclusive), and why the
/// others were left out. `sigma_mm` is the smoothing σ the rings were made
/// with (`field.sigma_mm`), which shrinks the sections of a curved wall.
pub fn clean_ends(set: &dyn RingFigures, sigma_mm: f64) -> (usize, usize, Vec<String>) {
    let n = set.count();
    let (mut a, mut b) = (0, n);
    let mut why = Vec::new();
    let limit = n / 4;
    let cut = |r: usize| set.figures(r).cut_by_border;
    let count = |from: &mut usize, step: &dyn Fn(usize) -> bool| {
        let mut k = 0;
        while k < limit && step(*from) {
            k += 1;
            *from += 1;
        }
        k
    };
    // cut by the volume's edge
    let k = count(&mut a, &|r| cut(r));
    push_reason(&mut why, k, "start", "cut by the volume's edge");
    let mut back = 0;
    let k = count(&mut back, &|r| cut(n - 1 - r));
    b -= back;
    push_reason(&mut why, k, "end", "cut by the volume's edge");
    // closing caps and their domes
    let (cap, dome) = closing_cap(set, &|k| a + k, b - a, limit, sigma_mm);
    a += cap + dome;
    push_cap_reasons(&mut why, (cap, dome), "start");
    let (cap, dome) = closing_cap(set, &|k| b - 1 - k, b - a, limit, sigma_mm);
    b -= cap + dome;
    push_cap_reasons(&mut why, (cap, dome), "end");
    // planes crossing inside the tube
    let crossing = |r: usize, s: usize| {
        let (p, q) = (set.figures(r), set.figures(s));
        let (np, nq) = (DVec3::from_array(p.normal), DVec3::from_array(q.normal));
        let gap = (DVec3::from_array(q.center) - DVec3::from_array(p.center)).length();
        let radius = 0.5 * p.max_diameter_mm.max(q.max_diameter_mm);
        let cos = np.dot(nq).clamp(-1.0, 1.0);
        let tan = (1.0 - cos * cos).max(0.0).sqrt() / cos.max(1e-9);
        tan * radius >= CROSSING_MARGIN * gap
    };
    let mut k = 0;
    while k < limit && a + 2 < b && crossing(a, a + 1) {
        (a, k) = (a + 1, k + 1);
    }
    push_reason(
        &mut why,
        k,
        "start",
        "tilted across the next ring (their planes cross in the lumen)",
    );
    let mut k = 0;
    while k < limit && b > a + 2 && crossing(b - 2, b - 1) {
        (b, k) = (b - 1, k + 1);
    }
    push_reason(
        &mut why,
        k,
        "end",
        "tilted across the ring before (their planes cross in the lumen)",
    );
    (a, b, why)
}

/// A closing cap at one end: `ring(k)` is the `k`-th of the `avail` rings
/// kept so far, counted from that end inward. Returns the cap's rings (end
/// rings under [`CAP_AREA_FRACTION`] of the median area of the
/// [`CAP_REFERENCE_RINGS`] after them), then, if there is a cap, its
/// dome's: the rings after it while the smoothing shrinks their section by
/// more than [`CURVED_WALL_SHRINK`] ([`wall_shrink`]). Each count stays
/// under `limit`, and two rings at least are kept.
fn closing_cap(
    set: &dyn RingFigures,
    ring: &dyn Fn(usize) -> usize,
    avail: usize,
    limit: usize,
    sigma_mm: f64,
) -> (usize, usize) {
    let area = |k: usize| set.figures(ring(k)).area_mm2;
    let reference = |k: usize| {
        let mut v: Vec<f64> = (k + 1..=k + CAP_REFERENCE_RINGS).map(area).collect();
        v.sort_by(|x, y| x.total_cmp(y));
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let mut cap = 0;
    while cap < limit
        && cap + CAP_REFERENCE_RINGS < avail
        && area(cap) < CAP_AREA_FRACTION * reference(cap)
    {
        cap += 1;
    }
    if cap == 0 {
        return (0, 0);
    }
    let mut k = cap;
    while k - cap < limit
        && k + 3 <= avail
        && wall_shrink(set, [ring(k - 1), ring(k), ring(k + 1)], sigma_mm) > CURVED_WALL_SHRINK
    {
        k += 1;
    }
    (cap, k - cap)
}

/// The fraction of its area by which the smoothing `G_σ` shrinks the
/// section of the middle one of three consecutive rings where the wall
/// curves along the tube: σ²κ/r (an inward shift σ²κ/2 all round a section
/// of radius r), κ the curvature of the profile of the rings' equivalent
/// radii along their centres, positive for a convex wall (a dome).
/// Infinite for a degenerate ring.
fn wall_shrink(set: &dyn RingFigures, rings: [usize; 3], sigma_mm: f64) -> f64 {
    let radius = |k: usize| (set.figures(rings[k]).area_mm2 / std::f64::consts::PI).sqrt();
    let centre = |k: usize| DVec3::from_array(set.figures(rings[k]).center);
    let (d0, d1) = (
        (centre(1) - centre(0)).length(),
        (centre(2) - centre(1)).length(),
    );
    let r = radius(1);
    if !(r > 0.0 && d0 > 0.0 && d1 > 0.0) {
        return f64::INFINITY;
    }
    let (slope0, slope1) = ((r - radius(0)) / d0, (radius(2) - r) / d1);
    let second = 2.0 * (slope1 - slope0) / (d0 + d1);
    let slope = 0.5 * (slope0 + slope1);
    let curvature = -second / (1.0 + slope * slope).powf(1.5);
    sigma_mm * sigma_mm * curvature / r
}

fn push_cap_reasons(why: &mut Vec<String>, (cap, dome): (usize, usize), end: &str) {
    push_reason(why, cap, end, "a closing cap (the lumen ends there)");
    push_reason(
        why,
        dome,
        end,
        "a closing cap's dome (its wall curves along the tube: the smoothing shrinks the section)",
    );
}

fn push_reason(why: &mut Vec<String>, k: usize, end: &str, what: &str) {
    if k > 0 {
        why.push(format!("{k} ring(s) at the {end}: {what}"));
    }
}

/// The hex mesh of the CFD domain of `set` (see the module's text) and
/// what was left out; `sigma_mm` as for [`clean_ends`].
///
/// # Errors
/// Fewer than two clean rings; a bad cell outside the end quarters (the
/// middle of the tube cannot be meshed: consecutive rings cross there);
/// the hex builder's own errors.
pub fn build_domain(
    set: &RingSet,
    cfg: &HexConfig,
    sigma_mm: f64,
) -> Result<(HexMesh, DomainTrim)> {
    let (mut a, mut b, mut reasons) = clean_ends(set, sigma_mm);
    for _ in 0..=MAX_REBUILDS {
        if b < a + 2 {
            return Err(Error::Study(format!(
                "hex mesh: fewer than two clean rings are left ({})",
                reasons.join("; ")
            )));
        }
        let sub = RingSet {
            nodes_per_ring: set.nodes_per_ring,
            rings: set.rings[a..b].to_vec(),
        };
        let hex = build_unchecked(&sub, cfg)?;
        let bad = hex.bad_bands(MAX_NON_ORTHOGONALITY_DEG, MAX_SKEWNESS);
        let bands = b - a - 1;
        let (front, back): (Vec<usize>, Vec<usize>) = bad.iter().partition(|&&r| r < bands / 2);
        let quarter = bands.div_ceil(4).max(1);
        // done: nothing bad, or a bad cell in the middle, which no end
        // trimming helps (the cell check then says whether it is inverted)
        if bad.is_empty() || bad.iter().any(|&r| r >= quarter && r + quarter < bands) {
            hex.check_cells()?;
            let trim = DomainTrim {
                first_ring: a,
                last_ring: b - 1,
                left_out_start: a,
                left_out_end: set.rings.len() - b,
                reasons,
            };
            return Ok((hex, trim));
        }
        if let Some(&r) = front.iter().max() {
            reasons.push(format!(
                "{} ring(s) at the start: cells between them failed the quality limits \
                 (inverted, non-orthogonality > {MAX_NON_ORTHOGONALITY_DEG}° or skewness > {MAX_SKEWNESS})",
                r + 1
            ));
            a += r + 1;
        }
        if let Some(&r) = back.iter().min() {
            reasons.push(format!(
                "{} ring(s) at the end: cells between them failed the quality limits \
                 (inverted, non-orthogonality > {MAX_NON_ORTHOGONALITY_DEG}° or skewness > {MAX_SKEWNESS})",
                bands - r
            ));
            b -= bands - r;
        }
    }
    Err(Error::Study(format!(
        "hex mesh: still bad cells near the ends after {MAX_REBUILDS} trims ({})",
        reasons.join("; ")
    )))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::hex::tests::ring_set;

    fn smoothstep(x: f64) -> f64 {
        let x = x.clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    }

    /// Rings 1 mm apart along z of radius `radius(z)`, the last one tilted
    /// `tilt_deg` (the volume's side).
    fn tube(radius: &dyn Fn(f64) -> f64, tilt_deg: f64) -> RingSet {
        let sections: Vec<_> = (0..30)
            .map(|r| {
                let z = r as f64;
                let t = if r == 29 {
                    let a = tilt_deg.to_radians();
                    DVec3::new(a.sin(), 0.0, a.cos())
                } else {
                    DVec3::Z
                };
                let u = DVec3::Y.cross(t).normalize();
                (DVec3::new(0.0, 0.0, z), t, u, radius(z), radius(z))
            })
            .collect();
        ring_set(32, &sections)
    }

    /// A tube of radius 3 mm whose lumen closes over its first 4.5 mm (the
    /// random tubes' cap: the area a smoothstep of the distance from the
    /// tip, 0.5 mm before ring 0) and whose last ring is tilted 40°.
    fn closing_and_tilted() -> RingSet {
        tube(&|z| 3.0 * smoothstep((z + 0.5) / 4.0).sqrt(), 40.0)
    }

    #[test]
    fn closing_caps_their_domes_and_tilted_ends_are_left_out_and_said() {
        let set = closing_and_tilted();
        // rings 0 and 1 (4 % and 32 % of the tube's area) are the cap;
        // rings 2 and 3 (68 %, 96 %) its dome, the smoothing (σ 0.6 mm)
        // shrinking them by 3 % and 4 %; ring 29 is tilted across ring 28
        let (a, b, why) = clean_ends(&set, 0.6);
        assert_eq!((a, b), (4, 29), "{why:?}");
        let said = |start: &str| why.iter().any(|w| w.starts_with(start));
        assert!(
            said("2 ring(s) at the start: a closing cap (the"),
            "{why:?}"
        );
        assert!(
            said("2 ring(s) at the start: a closing cap's dome"),
            "{why:?}"
        );
        assert!(said("1 ring(s) at the end: tilted"), "{why:?}");
        let (hex, trim) = build_domain(&set, &HexConfig::default(), 0.6).unwrap();
        assert_eq!((trim.first_ring, trim.last_ring), (4, 28));
        assert_eq!((trim.left_out_start, trim.left_out_end), (4, 1));
        let q = hex.quality();
        assert!(
            q.max_non_orthogonality_deg <= MAX_NON_ORTHOGONALITY_DEG,
            "{q:?}"
        );
        assert!(q.max_skewness <= MAX_SKEWNESS, "{q:?}");
        assert!(q.min_corner_jacobian_mm3 > 0.0, "{q:?}");
        // the tilted ring alone gives an inverted or distorted end band:
        // without the trimming the domain's quality limits fail there
        let whole = crate::mesh::hex::build::build_unchecked(&set, &HexConfig::default()).unwrap();
        assert!(
            !whole
                .bad_bands(MAX_NON_ORTHOGONALITY_DEG, MAX_SKEWNESS)
                .is_empty()
        );
    }

    #[test]
    fn a_domes_rings_shrink_with_the_smoothing() {
        let set = closing_and_tilted();
        // σ 0.3 mm shrinks ring 2 by 0.8 %: a clean section
        assert_eq!(clean_ends(&set, 0.3).0, 2);
        assert_eq!(clean_ends(&set, 0.0).0, 2);
        // the same dome seen from the other end
        let back = RingSet {
            nodes_per_ring: set.nodes_per_ring,
            rings: set.rings[..29].iter().rev().cloned().collect(),
        };
        let (a, b, why) = clean_ends(&back, 0.6);
        assert_eq!((a, b), (0, 25), "{why:?}");
    }

    #[test]
    fn a_narrowing_at_an_end_is_no_dome() {
        // the tube narrows to half its radius at ring 0 over 8 mm (where it
        // leaves the volume): its first five rings, under 0.6 of the next
        // rings' area, pass for a cap, but the wall after them curves too
        // gently for a dome (σ 0.6 mm shrinks ring 5 by 0.5 %)
        let set = tube(&|z| 3.0 * (1.0 - 0.5 * (1.0 - smoothstep(z / 8.0))), 0.0);
        let (a, b, why) = clean_ends(&set, 0.6);
        assert_eq!((a, b), (5, 30), "{why:?}");
        assert!(!why.iter().any(|w| w.contains("dome")), "{why:?}");
    }

    #[test]
    fn a_clean_tube_keeps_every_ring() {
        let set = crate::mesh::hex::tests::cylinder(32, 20, 3.0, 19.0);
        let (hex, trim) = build_domain(&set, &HexConfig::default(), 0.5).unwrap();
        assert_eq!(
            (trim.left_out_start, trim.left_out_end),
            (0, 0),
            "{:?}",
            trim.reasons
        );
        assert!(trim.reasons.is_empty());
        assert_eq!(hex.rings, 20);
    }
}
