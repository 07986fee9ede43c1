//! `report.json` (DESIGN §3) and the per-ring JSON of `rings.jsonl`.

use glam::DVec3;
use serde::Serialize;

use crate::mesher::{MeshResult, StageTimes};
use crate::ring::Ring;

fn arr(v: DVec3) -> [f64; 3] {
    v.to_array()
}

/// One ring as written to `report.json` (without its nodes).
#[derive(Debug, Serialize)]
pub struct RingEntry {
    pub index: usize,
    pub center: [f64; 3],
    pub normal: [f64; 3],
    pub area_mm2: f64,
    pub perimeter_mm: f64,
    pub equivalent_diameter_mm: f64,
    pub min_diameter_mm: f64,
    pub max_diameter_mm: f64,
    pub arc_length_mm: f64,
    pub finalized_by_slice: usize,
    pub emitted_ms: f64,
}

impl RingEntry {
    pub fn new(r: &Ring) -> Self {
        RingEntry {
            index: r.index,
            center: arr(r.center),
            normal: arr(r.plane.normal),
            area_mm2: r.area_mm2,
            perimeter_mm: r.perimeter_mm,
            equivalent_diameter_mm: r.equivalent_diameter_mm(),
            min_diameter_mm: r.min_diameter_mm,
            max_diameter_mm: r.max_diameter_mm,
            arc_length_mm: r.arc_length_mm,
            finalized_by_slice: r.finalized_by_slice,
            emitted_ms: r.emitted_ms,
        }
    }
}

/// One line of `rings.jsonl`: the ring plus its N aligned nodes.
#[derive(Debug, Serialize)]
pub struct RingLine {
    #[serde(flatten)]
    pub ring: RingEntry,
    pub nodes: Vec<[f64; 3]>,
}

impl RingLine {
    pub fn new(r: &Ring) -> Self {
        RingLine {
            ring: RingEntry::new(r),
            nodes: r.nodes.iter().map(|p| arr(*p)).collect(),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct DiscardEntry {
    pub center: [f64; 3],
    pub reason: String,
}

#[derive(Debug, Serialize)]
pub struct Latency {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

/// The narrowest ring: where a urologist looks for the obstruction.
#[derive(Debug, Serialize)]
pub struct MinimumArea {
    pub ring: usize,
    pub center: [f64; 3],
    pub arc_length_mm: f64,
    pub area_mm2: f64,
    pub equivalent_diameter_mm: f64,
}

#[derive(Debug, Serialize)]
pub struct Report {
    pub version: &'static str,
    pub series: String,
    /// Coordinate frame of every point: DESIGN §1's voxel frame, mm.
    pub frame: &'static str,
    pub slices: usize,
    pub spacing_mm: [f64; 3],
    pub nodes_per_ring: usize,
    pub ring_spacing_mm: f64,
    pub rings: Vec<RingEntry>,
    pub discarded: Vec<DiscardEntry>,
    pub centerline: Vec<[f64; 3]>,
    pub minimum_area: Option<MinimumArea>,
    pub centerline_length_mm: f64,
    pub latency_ms: Latency,
    pub lag_slices: usize,
    pub snake_iterations: u32,
    pub snake_converged: bool,
    pub roi_voxels: [usize; 3],
    pub stage_ms: StageTimes,
    pub read_ms: f64,
    pub write_ms: f64,
    pub total_ms: f64,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Per-slice latency: from a slice's arrival to the emission of the last
/// ring it finalises (slices that finalise no ring have no sample).
pub fn latency(rings: &[Ring], arrival_ms: &[f64]) -> Latency {
    let mut last_emit = vec![f64::NAN; arrival_ms.len()];
    for r in rings {
        if let Some(e) = last_emit.get_mut(r.finalized_by_slice) {
            *e = if e.is_nan() {
                r.emitted_ms
            } else {
                e.max(r.emitted_ms)
            };
        }
    }
    let mut lat: Vec<f64> = last_emit
        .iter()
        .zip(arrival_ms)
        .filter(|(e, _)| !e.is_nan())
        .map(|(e, a)| e - a)
        .collect();
    lat.sort_by(|a, b| a.total_cmp(b));
    Latency {
        p50: percentile(&lat, 0.5),
        p99: percentile(&lat, 0.99),
        max: lat.last().copied().unwrap_or(0.0),
    }
}

impl Report {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        series: String,
        spacing_mm: [f64; 3],
        arrival_ms: &[f64],
        ring_spacing_mm: f64,
        res: &MeshResult,
        read_ms: f64,
        write_ms: f64,
        total_ms: f64,
    ) -> Self {
        let min = res
            .rings
            .iter()
            .min_by(|a, b| a.area_mm2.total_cmp(&b.area_mm2));
        let lag = res
            .rings
            .iter()
            .map(|r| {
                r.finalized_by_slice
                    .saturating_sub((r.center.z / spacing_mm[2]).round().max(0.0) as usize)
            })
            .max()
            .unwrap_or(0);
        Report {
            version: env!("CARGO_PKG_VERSION"),
            series,
            frame: "voxel frame: (i*sx, j*sy, k*sz) mm",
            slices: arrival_ms.len(),
            spacing_mm,
            nodes_per_ring: res.mesh.nodes_per_ring,
            ring_spacing_mm,
            rings: res.rings.iter().map(RingEntry::new).collect(),
            discarded: res
                .discarded
                .iter()
                .map(|d| DiscardEntry {
                    center: arr(d.center),
                    reason: d.reason.clone(),
                })
                .collect(),
            centerline: res.centerline.iter().map(|p| arr(*p)).collect(),
            minimum_area: min.map(|r| MinimumArea {
                ring: r.index,
                center: arr(r.center),
                arc_length_mm: r.arc_length_mm,
                area_mm2: r.area_mm2,
                equivalent_diameter_mm: r.equivalent_diameter_mm(),
            }),
            centerline_length_mm: crate::snake::length(&res.centerline),
            latency_ms: latency(&res.rings, arrival_ms),
            lag_slices: lag,
            snake_iterations: res.snake_iterations,
            snake_converged: res.snake_converged,
            roi_voxels: res.roi_voxels,
            stage_ms: res.times.clone(),
            read_ms,
            write_ms,
            total_ms,
        }
    }
}
