//! Checks a mesh against a phantom's analytic truth: the figures that the
//! accuracy targets are stated in. Used by the tests, `lumenmesh demo` and
//! the benches; it only reads the truth the phantom itself defines.

use glam::DVec3;
use serde::Serialize;

use crate::core::geometry::line_angle_deg;
use crate::phantom::{TubeTruth, ellipse_signed_distance};
use crate::stream::mesher::MeshResult;

/// Accuracy of one mesh against its phantom.
#[derive(Debug, Clone, Serialize)]
pub struct Accuracy {
    pub rings: usize,
    pub discarded: usize,
    /// Rings closed along the image's border (the image shows part of the
    /// section): left out of the centre, wall, area and angle figures.
    pub cut_by_border: usize,
    /// Ring centres vs the true centerline (2 mm at each end ignored), mm.
    pub center_mean_mm: f64,
    pub center_max_mm: f64,
    /// Mesh vertices vs the true wall, mm.
    pub wall_mean_mm: f64,
    pub wall_p99_mm: f64,
    /// Ring area vs the true section, relative.
    pub area_median_rel: f64,
    pub area_max_rel: f64,
    /// Ring plane vs the true cross-section plane, degrees.
    pub angle_median_deg: f64,
    pub angle_max_deg: f64,
    /// Fraction of the true in-volume centerline covered by rings.
    pub coverage: f64,
    /// Fraction covered of the part of the centerline whose whole true
    /// cross-section lies inside the volume (near an oblique end of the
    /// volume a perpendicular section is cut off by the volume's edge).
    pub coverage_sectionable: f64,
    /// Distance from the minimum-area ring to the true narrowest point, mm.
    pub narrowest_offset_mm: f64,
    /// Consecutive ring pairs whose planes cross the other ring.
    pub crossings: usize,
    /// Quads whose normal points into the lumen.
    pub inward_quads: usize,
    /// Mean connecting-edge length over mean ring spacing.
    pub twist_ratio: f64,
}

/// One accuracy target of the method: a figure of [`Accuracy`] and its
/// limit. A NaN figure misses every bound.
pub struct Bound {
    /// Short name, as the sweeps' tables head their columns.
    pub name: &'static str,
    pub figure: fn(&Accuracy) -> f64,
    pub limit: f64,
    /// The figure must be at least the limit (else at most).
    pub at_least: bool,
}

impl Bound {
    const fn at_most(name: &'static str, figure: fn(&Accuracy) -> f64, limit: f64) -> Self {
        Bound {
            name,
            figure,
            limit,
            at_least: false,
        }
    }

    /// Whether `a` meets this bound.
    pub fn met_by(&self, a: &Accuracy) -> bool {
        let x = (self.figure)(a);
        if self.at_least {
            x >= self.limit
        } else {
            x <= self.limit
        }
    }
}

/// The bounds every phantom with a radius of 2.5 mm or more must meet
/// (`tests/accuracy.rs` asserts them, `examples/robustness.rs` tabulates
/// who misses which).
pub const BOUNDS: [Bound; 12] = [
    Bound::at_most("c_mean", |a| a.center_mean_mm, 0.25),
    Bound::at_most("c_max", |a| a.center_max_mm, 0.7),
    Bound::at_most("w_mean", |a| a.wall_mean_mm, 0.15),
    Bound::at_most("w_p99", |a| a.wall_p99_mm, 0.5),
    Bound::at_most("a_med", |a| a.area_median_rel, 0.03),
    Bound::at_most("a_max", |a| a.area_max_rel, 0.10),
    Bound::at_most("ang50", |a| a.angle_median_deg, 4.0),
    Bound::at_most("angmx", |a| a.angle_max_deg, 15.0),
    Bound {
        name: "csec",
        figure: |a| a.coverage_sectionable,
        limit: 0.95,
        at_least: true,
    },
    Bound::at_most("cross", |a| a.crossings as f64, 0.0),
    Bound::at_most("inward", |a| a.inward_quads as f64, 0.0),
    Bound::at_most("twist", |a| (a.twist_ratio - 1.0).abs(), 0.10),
];

/// The bound of a phantom that narrows: the minimum-area ring near the true
/// narrowest point, mm.
pub const NARROWEST_BOUND: Bound = Bound::at_most("narr", |a| a.narrowest_offset_mm, 2.0);

impl Accuracy {
    /// The names of the bounds this mesh misses (with [`NARROWEST_BOUND`]
    /// for a phantom that narrows); empty when it meets them all.
    pub fn missed_bounds(&self, narrowing: bool) -> Vec<&'static str> {
        let narrowest = narrowing.then_some(&NARROWEST_BOUND);
        BOUNDS
            .iter()
            .chain(narrowest)
            .filter(|b| !b.met_by(self))
            .map(|b| b.name)
            .collect()
    }
}

/// The bounds as one line of text (`c_mean≤0.25 … csec≥0.95 …`).
pub fn bounds_text() -> String {
    BOUNDS
        .iter()
        .chain([&NARROWEST_BOUND])
        .map(|b| {
            format!(
                "{}{}{}",
                b.name,
                if b.at_least { "≥" } else { "≤" },
                b.limit
            )
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let idx = ((v.len() - 1) as f64 * q).round() as usize;
    v[idx]
}

/// Compares a mesh with the phantom it was made from.
pub fn evaluate(result: &MeshResult, truth: &TubeTruth) -> Accuracy {
    let (s0, s1) = truth.inside_s_mm;
    let rings = &result.rings;
    let mut center_err = Vec::new();
    let mut area_err = Vec::new();
    let mut angle = Vec::new();
    let mut s_of_ring = Vec::new();
    for r in rings {
        let i = truth.nearest_index(r.center);
        let t = truth.samples[i];
        s_of_ring.push(t.s_mm);
        if r.cut_by_border || t.s_mm < s0 + 2.0 || t.s_mm > s1 - 2.0 {
            continue;
        }
        let l = truth.local_at(r.center, i);
        center_err.push((l.u * l.u + l.v * l.v).sqrt());
        let true_area = truth.area_at(i);
        area_err.push((r.area_mm2 - true_area).abs() / true_area);
        angle.push(line_angle_deg(r.plane.normal, t.tangent));
    }
    let mut wall = Vec::new();
    let n = result.mesh.nodes_per_ring.max(1);
    for (k, v) in result.mesh.vertices.iter().enumerate() {
        if rings.get(k / n).is_some_and(|r| r.cut_by_border) {
            continue;
        }
        let l = truth.local(*v);
        wall.push(ellipse_signed_distance(l.u, l.v, l.sample.a_mm, l.sample.b_mm).abs());
    }
    let span = (
        s_of_ring.iter().cloned().reduce(f64::min),
        s_of_ring.iter().cloned().reduce(f64::max),
    );
    let cover = |(lo, hi): (f64, f64)| match span {
        (Some(a), Some(b)) => ((b.min(hi) - a.max(lo)) / (hi - lo)).clamp(0.0, 1.0),
        _ => 0.0,
    };
    let narrowest = truth.samples[truth.narrowest()].pos;
    let min_ring = rings
        .iter()
        .filter(|r| !r.cut_by_border)
        .min_by(|a, b| a.area_mm2.total_cmp(&b.area_mm2));
    let narrowest_offset_mm = min_ring.map_or(f64::NAN, |r| (r.center - narrowest).length());
    let mut crossings = 0;
    let mut edge_sum = 0.0;
    let mut edge_n = 0usize;
    let mut spacing_sum = 0.0;
    for w in rings.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if crate::method::ring::check_crossing(&a.plane, &a.nodes, &b.plane, &b.nodes).is_some() {
            crossings += 1;
        }
        for (p, q) in a.nodes.iter().zip(&b.nodes) {
            edge_sum += (*p - *q).length();
            edge_n += 1;
        }
        spacing_sum += (b.center - a.center).length();
    }
    let mesh = &result.mesh;
    let mut inward = 0;
    for q in &mesh.quads {
        // beside a ring cut by the border the wall is the border, not the lumen's
        if q.iter()
            .any(|&k| rings.get(k as usize / n).is_some_and(|r| r.cut_by_border))
        {
            continue;
        }
        let c: DVec3 = q.iter().map(|&k| mesh.vertices[k as usize]).sum::<DVec3>() / 4.0;
        let i = truth.nearest_index(c);
        let t = truth.samples[i];
        let radial = (c - t.pos) - t.tangent * (c - t.pos).dot(t.tangent);
        if mesh.quad_normal(q).dot(radial) <= 0.0 {
            inward += 1;
        }
    }
    let pairs = rings.len().saturating_sub(1).max(1) as f64;
    Accuracy {
        rings: rings.len(),
        discarded: result.discarded.len(),
        cut_by_border: rings.iter().filter(|r| r.cut_by_border).count(),
        center_mean_mm: center_err.iter().sum::<f64>() / center_err.len().max(1) as f64,
        center_max_mm: center_err.iter().cloned().fold(0.0, f64::max),
        wall_mean_mm: wall.iter().sum::<f64>() / wall.len().max(1) as f64,
        wall_p99_mm: percentile(wall, 0.99),
        area_median_rel: percentile(area_err.clone(), 0.5),
        area_max_rel: area_err.iter().cloned().fold(0.0, f64::max),
        angle_median_deg: percentile(angle.clone(), 0.5),
        angle_max_deg: angle.iter().cloned().fold(0.0, f64::max),
        coverage: cover((s0, s1)),
        coverage_sectionable: cover(truth.sectionable_s_mm),
        narrowest_offset_mm,
        crossings,
        inward_quads: inward,
        twist_ratio: if edge_n > 0 {
            (edge_sum / edge_n as f64) / (spacing_sum / pairs)
        } else {
            f64::NAN
        },
    }
}
