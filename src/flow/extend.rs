//! Flow extensions, as vascular CFD puts them on a vessel's open ends: the
//! first and last rings extruded straight along their normals, so that
//! the inlet's profile has room to develop before the measured lumen and
//! the outlet's boundary condition sits away from it.

use glam::DVec3;

use crate::core::error::{Error, Result};
use crate::mesh::ringlog::{RingLine, RingSet};

/// The most rings one extension may add: a guard against a spacing so
/// small that the set would not fit in memory.
const MAX_RINGS_PER_END: usize = 10_000;

/// The ring set with straight extrusions of its first and last rings along their normals:
/// `inlet_diameters` and `outlet_diameters` equivalent diameters long (of that end ring), rings spaced about
/// `spacing_mm` apart (at least 2 rings each). The end ring's nodes are translated along the ring's normal
/// (backwards at the inlet, forwards at the outlet); indices and arc lengths continue the set's own
/// (the inlet's arc lengths negative). Returns the new set and how many rings were added at the inlet.
///
/// A length of 0 diameters adds no ring at that end. The spacing is the
/// length divided by the nearest whole number of steps (at least 2). The
/// normal is the ring's `normal` turned to point along the tube (towards
/// the next ring's centre), or that direction itself where the normal is
/// unusable. Ring indices: the set's own are kept, the outlet's continue
/// upwards and the inlet's downwards from the first ring's; indices are
/// unsigned, so where the first ring's index is smaller than the inlet's
/// ring count, every index is shifted up by the difference.
///
/// Errors: `Error::Study` if the set has fewer than 2 rings or an end ring
/// has no usable centre, direction or diameter; `Error::Config` if a length
/// is negative or not finite, the spacing is not positive and finite, or an
/// extension would need more than 10 000 rings.
pub fn with_extensions(
    set: &RingSet,
    inlet_diameters: f64,
    outlet_diameters: f64,
    spacing_mm: f64,
) -> Result<(RingSet, usize)> {
    let rc = set.rings.len();
    if rc < 2 {
        return Err(Error::Study(format!(
            "flow extensions: {rc} ring(s); extending a tube needs at least two"
        )));
    }
    for (end, d) in [("inlet", inlet_diameters), ("outlet", outlet_diameters)] {
        if !(d.is_finite() && d >= 0.0) {
            return Err(Error::Config(format!(
                "flow extensions: the {end} length is {d} diameters; it must be finite and ≥ 0"
            )));
        }
    }
    if !(spacing_mm.is_finite() && spacing_mm > 0.0) {
        return Err(Error::Config(format!(
            "flow extensions: ring spacing {spacing_mm} mm; it must be finite and > 0"
        )));
    }
    let (first, last) = (&set.rings[0], &set.rings[rc - 1]);
    // Along the tube at either end: from ring 0 to ring 1, and from the
    // last but one ring to the last.
    let inlet = End::new(
        "inlet",
        first,
        &set.rings[1],
        inlet_diameters,
        spacing_mm,
        1.0,
    )?;
    let outlet = End::new(
        "outlet",
        last,
        &set.rings[rc - 2],
        outlet_diameters,
        spacing_mm,
        -1.0,
    )?;

    let shift = inlet.count.saturating_sub(first.ring.index);
    let mut rings = Vec::with_capacity(rc + inlet.count + outlet.count);
    // Inlet: farthest first, so that the set still runs along the tube.
    for j in (1..=inlet.count).rev() {
        let index = first.ring.index + shift - j;
        rings.push(inlet.ring(first, -(j as f64), index));
    }
    rings.extend(set.rings.iter().map(|r| {
        let mut r = r.clone();
        r.ring.index += shift;
        r
    }));
    for j in 1..=outlet.count {
        let index = last.ring.index + shift + j;
        rings.push(outlet.ring(last, j as f64, index));
    }
    Ok((
        RingSet {
            nodes_per_ring: set.nodes_per_ring,
            rings,
        },
        inlet.count,
    ))
}

/// One end's extrusion: its unit direction along the tube, the step
/// between its rings (mm) and how many it adds.
struct End {
    direction: DVec3,
    step_mm: f64,
    count: usize,
}

impl End {
    /// The extrusion of end ring `ring`, whose neighbour in the set is
    /// `next`; `sign` is +1 where the tube runs from `ring` to `next`
    /// (the inlet), −1 where it runs from `next` to `ring` (the outlet).
    fn new(
        end: &str,
        ring: &RingLine,
        next: &RingLine,
        diameters: f64,
        spacing_mm: f64,
        sign: f64,
    ) -> Result<End> {
        let r = &ring.ring;
        let centre = DVec3::from_array(r.center);
        let along = sign * (DVec3::from_array(next.ring.center) - centre);
        let mut direction = DVec3::from_array(r.normal).normalize_or_zero();
        if direction == DVec3::ZERO || !direction.is_finite() {
            direction = along.normalize_or_zero();
        }
        if direction.dot(along) < 0.0 {
            direction = -direction;
        }
        if direction == DVec3::ZERO || !direction.is_finite() || !centre.is_finite() {
            return Err(Error::Study(format!(
                "flow extensions: the {end} ring (index {}) has no usable centre or normal",
                r.index
            )));
        }
        if diameters == 0.0 {
            return Ok(End {
                direction,
                step_mm: 0.0,
                count: 0,
            });
        }
        let diameter = if r.equivalent_diameter_mm.is_finite() && r.equivalent_diameter_mm > 0.0 {
            r.equivalent_diameter_mm
        } else {
            // The diameter of the circle of the ring's area.
            (4.0 * r.area_mm2 / std::f64::consts::PI).sqrt()
        };
        if !(diameter.is_finite() && diameter > 0.0) {
            return Err(Error::Study(format!(
                "flow extensions: the {end} ring (index {}) has no usable diameter",
                r.index
            )));
        }
        let length = diameters * diameter;
        let steps = (length / spacing_mm).round().max(2.0);
        if steps > MAX_RINGS_PER_END as f64 {
            return Err(Error::Config(format!(
                "flow extensions: the {end} extension ({length:.3} mm at {spacing_mm} mm spacing) \
                 would add {steps:.0} rings, more than {MAX_RINGS_PER_END}"
            )));
        }
        Ok(End {
            direction,
            step_mm: length / steps,
            count: steps as usize,
        })
    }

    /// The end ring moved `steps` steps along the tube (negative: back),
    /// with index `index`.
    fn ring(&self, ring: &RingLine, steps: f64, index: usize) -> RingLine {
        let d = self.step_mm * steps;
        let offset = self.direction * d;
        let moved = |p: [f64; 3]| (DVec3::from_array(p) + offset).to_array();
        let mut out = ring.clone();
        out.ring.index = index;
        out.ring.center = moved(ring.ring.center);
        out.ring.normal = self.direction.to_array();
        out.ring.arc_length_mm = ring.ring.arc_length_mm + d;
        out.ring.cut_by_border = false;
        out.nodes = ring.nodes.iter().map(|&p| moved(p)).collect();
        out
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::*;
    use crate::core::config::HexConfig;
    use crate::flow::fvmesh::FvMesh;
    use crate::mesh::hex::build;
    use crate::mesh::hex::tests::{cylinder, torus_arc};

    fn centre(r: &RingLine) -> DVec3 {
        DVec3::from_array(r.ring.center)
    }

    #[test]
    fn a_cylinder_extends_straight() {
        // Radius 2 mm (diameter 4), rings 2 mm apart along z from z = 0.
        let set = cylinder(16, 5, 2.0, 8.0);
        let (ext, added) = with_extensions(&set, 2.0, 3.0, 1.0).unwrap();
        assert_eq!(added, 8, "8 mm at 1 mm");
        assert_eq!(ext.rings.len(), 8 + 5 + 12);
        assert_eq!(ext.nodes_per_ring, 16);
        for (k, r) in ext.rings.iter().enumerate() {
            let c = centre(r);
            // On the axis line x = 1, y = −2.
            assert!(
                (c.x - 1.0).abs() < 1e-12 && (c.y + 2.0).abs() < 1e-12,
                "{k}: {c}"
            );
            let z = if k < 8 {
                k as f64 - 8.0
            } else if k < 13 {
                2.0 * (k - 8) as f64
            } else {
                8.0 + (k - 12) as f64
            };
            assert!((c.z - z).abs() < 1e-12, "ring {k} at {}", c.z);
            assert_eq!(r.ring.index, k, "indices consecutive");
            assert!(!r.ring.cut_by_border);
            assert_eq!(r.ring.area_mm2, set.rings[0].ring.area_mm2);
            assert_eq!(r.ring.normal, [0.0, 0.0, 1.0]);
        }
        // The added rings are the end rings translated.
        for i in 0..16 {
            let d = ext.node(0, i) - set.node(0, i);
            assert!((d - DVec3::new(0.0, 0.0, -8.0)).length() < 1e-12);
            let d = ext.node(24, i) - set.node(4, i);
            assert!((d - DVec3::new(0.0, 0.0, 12.0)).length() < 1e-12);
        }
        // Arc lengths continue the set's (the fixture's run 0, 1, …, 4).
        assert_eq!(ext.rings[0].ring.arc_length_mm, -8.0);
        assert_eq!(ext.rings[7].ring.arc_length_mm, -1.0);
        assert_eq!(ext.rings[8].ring.arc_length_mm, 0.0);
        assert_eq!(ext.rings[24].ring.arc_length_mm, 4.0 + 12.0);
        // Spacing rounded to a whole number of steps, at least 2.
        let (ext, added) = with_extensions(&set, 2.0, 0.1, 3.0).unwrap();
        assert_eq!(added, 3);
        let step = centre(&ext.rings[1]).z - centre(&ext.rings[0]).z;
        assert!((step - 8.0 / 3.0).abs() < 1e-12);
        assert_eq!(ext.rings.len(), 3 + 5 + 2, "0.4 mm outlet: 2 rings");
        // No length: no ring.
        let (ext, added) = with_extensions(&set, 0.0, 0.0, 1.0).unwrap();
        assert_eq!((added, ext.rings.len()), (0, 5));
    }

    #[test]
    fn indices_stay_when_there_is_room_below() {
        let mut set = cylinder(16, 3, 2.0, 4.0);
        for r in &mut set.rings {
            r.ring.index += 10;
        }
        let (ext, added) = with_extensions(&set, 1.0, 1.0, 2.0).unwrap();
        assert_eq!(added, 2);
        let idx: Vec<usize> = ext.rings.iter().map(|r| r.ring.index).collect();
        assert_eq!(idx, (8..15).collect::<Vec<_>>());
    }

    #[test]
    fn the_extended_set_meshes() {
        let set = cylinder(16, 5, 2.0, 8.0);
        let (ext, _) = with_extensions(&set, 2.0, 3.0, 1.0).unwrap();
        let hex = build(&ext, &HexConfig::default()).unwrap();
        hex.sanity_check().unwrap();
        hex.check_cells().unwrap();
        let facet = 0.5 * 16.0 * 4.0 * (2.0 * PI / 16.0).sin();
        let want = facet * (8.0 + 8.0 + 12.0);
        assert!(((hex.volume_mm3() - want) / want).abs() < 1e-9);
        FvMesh::from_hex(&hex).sanity_check().unwrap();
    }

    #[test]
    fn a_bent_set_extends_along_its_end_normals() {
        // Quarter bend of radius 12 mm: starts along +z at the origin,
        // ends along +x at (12, 0, 12).
        let set = torus_arc(16, 9, 2.0, 12.0, PI / 2.0);
        let (ext, added) = with_extensions(&set, 2.0, 2.0, 1.0).unwrap();
        assert_eq!(added, 8);
        let n = ext.rings.len();
        assert_eq!(n, 8 + 9 + 8);
        for k in 0..8 {
            let c = centre(&ext.rings[k]);
            let want = DVec3::new(0.0, 0.0, k as f64 - 8.0);
            assert!((c - want).length() < 1e-9, "inlet {k}: {c}");
            let c = centre(&ext.rings[17 + k]);
            let want = DVec3::new(12.0 + (k + 1) as f64, 0.0, 12.0);
            assert!((c - want).length() < 1e-9, "outlet {k}: {c}");
        }
        let hex = build(&ext, &HexConfig::default()).unwrap();
        hex.check_cells().unwrap();
        FvMesh::from_hex(&hex).sanity_check().unwrap();
    }

    #[test]
    fn normals_pointing_back_are_turned() {
        let mut set = cylinder(16, 5, 2.0, 8.0);
        for r in &mut set.rings {
            r.ring.normal = [0.0, 0.0, -1.0];
        }
        let (ext, added) = with_extensions(&set, 1.0, 1.0, 1.0).unwrap();
        assert!(centre(&ext.rings[0]).z < -3.9);
        assert!(centre(&ext.rings[added + 5 + 3]).z > 11.9);
        assert_eq!(ext.rings[0].ring.normal, [0.0, 0.0, 1.0]);
        // An unusable normal falls back on the direction to the next ring.
        set.rings[0].ring.normal = [0.0; 3];
        let (ext, _) = with_extensions(&set, 1.0, 0.0, 1.0).unwrap();
        assert!((centre(&ext.rings[0]) - DVec3::new(1.0, -2.0, -4.0)).length() < 1e-12);
    }

    #[test]
    fn bad_arguments_are_refused() {
        let set = cylinder(16, 5, 2.0, 8.0);
        let config = |r: Result<(RingSet, usize)>| match r {
            Err(Error::Config(m)) => m,
            other => panic!("expected a config error, got {other:?}"),
        };
        assert!(config(with_extensions(&set, -1.0, 1.0, 1.0)).contains("inlet length"));
        assert!(config(with_extensions(&set, 1.0, f64::NAN, 1.0)).contains("outlet length"));
        assert!(config(with_extensions(&set, f64::INFINITY, 1.0, 1.0)).contains("inlet"));
        for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(config(with_extensions(&set, 1.0, 1.0, s)).contains("spacing"));
        }
        assert!(config(with_extensions(&set, 1.0, 1.0, 1e-9)).contains("more than"));
        let one = RingSet {
            nodes_per_ring: 16,
            rings: set.rings[..1].to_vec(),
        };
        match with_extensions(&one, 1.0, 1.0, 1.0) {
            Err(Error::Study(m)) => assert!(m.contains("at least two"), "{m}"),
            other => panic!("expected a study error, got {other:?}"),
        }
        let mut flat = cylinder(16, 5, 2.0, 8.0);
        flat.rings[4].ring.equivalent_diameter_mm = 0.0;
        flat.rings[4].ring.area_mm2 = 0.0;
        assert!(matches!(
            with_extensions(&flat, 1.0, 1.0, 1.0),
            Err(Error::Study(_))
        ));
    }
}
