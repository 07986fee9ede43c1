//! The CFD domain: which rings of the ring log the hex mesh spans. Its ends
//! must be clean sections: not a ring the volume's edge cut, not a closing
//! cap (the lumen ends inside the volume: the last rings shrink), not a
//! ring tilted so far from its neighbour that their planes cross inside
//! the tube (where a tube leaves the volume through its side). Those end
//! rings are left out; then, while the mesh built on the rest has an
//! inverted cell, or a face past [`MAX_NON_ORTHOGONALITY_DEG`] or
//! [`MAX_SKEWNESS`], within the end quarters, the rings up to it are left
//! out too and the mesh is built again. What was left out, and why, is
//! returned for the report; an export never fails on a study that meshed
//! unless its middle cannot be meshed.

use glam::DVec3;
use serde::Serialize;

use super::{HexMesh, build::build_unchecked};
use crate::core::config::HexConfig;
use crate::core::error::{Error, Result};
use crate::mesh::ringlog::RingSet;

/// A closing cap: an end ring of less than this fraction of the median
/// area of the next rings.
pub const CAP_AREA_FRACTION: f64 = 0.6;
/// The rings an end ring's area is compared with.
const CAP_REFERENCE_RINGS: usize = 6;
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
/// closing caps, planes crossing the next ring's): the range of rings
/// kept, `first..last` (exclusive), and why the others were left out.
pub fn clean_ends(set: &RingSet) -> (usize, usize, Vec<String>) {
    let n = set.rings.len();
    let (mut a, mut b) = (0, n);
    let mut why = Vec::new();
    let limit = n / 4;
    let cut = |r: usize| set.rings[r].ring.cut_by_border;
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
    // closing caps
    let area = |r: usize| set.rings[r].ring.area_mm2;
    let median_of = |rs: Vec<usize>| {
        let mut v: Vec<f64> = rs.into_iter().map(area).collect();
        v.sort_by(|x, y| x.total_cmp(y));
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let mut k = 0;
    while k < limit && a + CAP_REFERENCE_RINGS < b {
        let reference = median_of((a + 1..=a + CAP_REFERENCE_RINGS).collect());
        if area(a) >= CAP_AREA_FRACTION * reference {
            break;
        }
        (a, k) = (a + 1, k + 1);
    }
    push_reason(&mut why, k, "start", "a closing cap (the lumen ends there)");
    let mut k = 0;
    while k < limit && b > a + CAP_REFERENCE_RINGS + 1 {
        let reference = median_of((b - 1 - CAP_REFERENCE_RINGS..b - 1).collect());
        if area(b - 1) >= CAP_AREA_FRACTION * reference {
            break;
        }
        (b, k) = (b - 1, k + 1);
    }
    push_reason(&mut why, k, "end", "a closing cap (the lumen ends there)");
    // planes crossing inside the tube
    let crossing = |r: usize, s: usize| {
        let (p, q) = (&set.rings[r].ring, &set.rings[s].ring);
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

fn push_reason(why: &mut Vec<String>, k: usize, end: &str, what: &str) {
    if k > 0 {
        why.push(format!("{k} ring(s) at the {end}: {what}"));
    }
}

/// The hex mesh of the CFD domain of `set` (see the module's text) and
/// what was left out.
///
/// # Errors
/// Fewer than two clean rings; a bad cell outside the end quarters (the
/// middle of the tube cannot be meshed: consecutive rings cross there);
/// the hex builder's own errors.
pub fn build_domain(set: &RingSet, cfg: &HexConfig) -> Result<(HexMesh, DomainTrim)> {
    let (mut a, mut b, mut reasons) = clean_ends(set);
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

    /// A tube along z of radius 3 mm whose lumen closes over its first
    /// three rings (radii 0.8, 1.6, 2.4 mm) and whose last ring is tilted
    /// 40° (the volume's side), 1 mm apart.
    fn closing_and_tilted() -> RingSet {
        let sections: Vec<_> = (0..30)
            .map(|r| {
                let radius = match r {
                    0 => 0.8,
                    1 => 1.6,
                    2 => 2.4,
                    _ => 3.0,
                };
                let t = if r == 29 {
                    let a = 40f64.to_radians();
                    DVec3::new(a.sin(), 0.0, a.cos())
                } else {
                    DVec3::Z
                };
                let u = DVec3::Y.cross(t).normalize();
                (DVec3::new(0.0, 0.0, r as f64), t, u, radius, radius)
            })
            .collect();
        let mut set = ring_set(32, &sections);
        for (line, &(_, _, _, a, b)) in set.rings.iter_mut().zip(&sections) {
            line.ring.area_mm2 = std::f64::consts::PI * a * b;
        }
        set
    }

    #[test]
    fn closing_caps_and_tilted_ends_are_left_out_and_said() {
        let set = closing_and_tilted();
        let (a, b, why) = clean_ends(&set);
        assert_eq!((a, b), (2, 29), "{why:?}");
        assert!(why.iter().any(|w| w.contains("closing cap")), "{why:?}");
        assert!(why.iter().any(|w| w.contains("tilted")), "{why:?}");
        let (hex, trim) = build_domain(&set, &HexConfig::default()).unwrap();
        assert_eq!((trim.first_ring, trim.last_ring), (2, 28));
        assert_eq!((trim.left_out_start, trim.left_out_end), (2, 1));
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
    fn a_clean_tube_keeps_every_ring() {
        let set = crate::mesh::hex::tests::cylinder(32, 20, 3.0, 19.0);
        let (hex, trim) = build_domain(&set, &HexConfig::default()).unwrap();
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
