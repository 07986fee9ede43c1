//! `report.json` (DESIGN §3) and the per-ring JSON of `rings.jsonl`.

use glam::DVec3;
use serde::Serialize;

use crate::ring::Ring;
use crate::track::TrackStats;

fn arr(v: DVec3) -> [f64; 3] {
    v.to_array()
}

/// One ring as written to `report.json` (without its nodes).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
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
    /// Closed along the image's side border (the lumen runs past the field
    /// of view): the part the image shows.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub cut_by_border: bool,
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
            cut_by_border: r.cut_by_border,
        }
    }
}

/// One line of `rings.jsonl`: the ring plus its N aligned nodes.
#[derive(Debug, Serialize, serde::Deserialize)]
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

#[derive(Debug, Clone, Serialize)]
pub struct GapEntry {
    /// The last centerline node before the gap and the first after it, mm.
    pub from: [f64; 3],
    pub to: [f64; 3],
    pub length_mm: f64,
    /// Centerline arc length at both ends, mm.
    pub from_arc_mm: f64,
    pub to_arc_mm: f64,
    /// The rings on either side (the mesh's quads between them span it).
    pub last_ring_before: Option<usize>,
    pub first_ring_after: Option<usize>,
}

/// The report's gaps, with the rings on either side.
pub fn gap_entries(gaps: &[crate::track::Gap], rings: &[RingEntry]) -> Vec<GapEntry> {
    gaps.iter()
        .map(|g| GapEntry {
            from: arr(g.from),
            to: arr(g.to),
            length_mm: (g.to - g.from).length(),
            from_arc_mm: g.from_arc_mm,
            to_arc_mm: g.to_arc_mm,
            last_ring_before: rings
                .iter()
                .rev()
                .find(|r| r.arc_length_mm <= g.from_arc_mm + 1e-9)
                .map(|r| r.index),
            first_ring_after: rings
                .iter()
                .find(|r| r.arc_length_mm >= g.to_arc_mm - 1e-9)
                .map(|r| r.index),
        })
        .collect()
}

#[derive(Debug, Clone, Default, Serialize)]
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

/// Time spent per pipeline stage, ms (totals over the run).
#[derive(Debug, Clone, Default, Serialize)]
pub struct StageTotals {
    /// Intake: waiting for, mapping and decoding slices (waiting included
    /// in live runs).
    pub intake_ms: f64,
    /// Smoothing slices into the window.
    pub window_ms: f64,
    /// GVF boxes, snake, sections, contours, alignment.
    pub track_ms: f64,
    /// Writing the ring log.
    pub sink_ms: f64,
    /// Writing mesh.vtk, mesh.stl, centerline.vtk.
    pub write_ms: f64,
}

#[derive(Debug, Serialize)]
pub struct Report {
    pub version: &'static str,
    pub series: String,
    /// `batch` (lumenmesh mesh) or `live` (lumenmesh watch): one pipeline.
    pub mode: &'static str,
    /// Coordinate frame of every point: DESIGN §1's voxel frame, mm.
    pub frame: &'static str,
    pub slices: usize,
    pub spacing_mm: [f64; 3],
    pub nodes_per_ring: usize,
    pub ring_spacing_mm: f64,
    pub rings: Vec<RingEntry>,
    /// Rings whose section runs past the image's side border, closed along
    /// it (each flagged `cut_by_border`).
    pub rings_cut_by_border: usize,
    pub discarded: Vec<DiscardEntry>,
    /// Where the lumen vanished (collapsed, slices without lumen) and was
    /// found again further along; the mesh bridges each gap between the two
    /// rings named.
    pub gaps: Vec<GapEntry>,
    pub centerline: Vec<[f64; 3]>,
    pub minimum_area: Option<MinimumArea>,
    pub centerline_length_mm: f64,
    /// Why the tracking of the lumen stopped.
    pub ended: String,
    /// Per slice: its arrival to the emission of the last ring it finalises.
    pub latency_ms: Latency,
    /// Largest number of slices between a ring's centre slice and the slice
    /// whose arrival made it final.
    pub lag_slices: usize,
    pub tracking: TrackStats,
    pub stage_ms: StageTotals,
    /// Per-slice time in each mesher stage, ms.
    pub stage_per_slice_ms: StagePerSlice,
    /// Per slice: `[window, track]` time spent on it, ms.
    pub slice_stage_ms: Vec<[f32; 2]>,
    /// Per slice (by index): its latency, ms, or null if it finalised no ring.
    pub slice_latency_ms: Vec<Option<f64>>,
    /// Arrival of each slice since the run started, ms.
    pub slice_arrival_ms: Vec<f64>,
    /// CPU time of the whole process (user + system), ms, where known.
    pub cpu_ms: Option<f64>,
    /// Peak resident memory of the process, MiB, where known.
    pub peak_rss_mib: Option<f64>,
    pub total_ms: f64,
    /// From the last slice's arrival to every output written, ms.
    pub tail_ms: f64,
    /// Present when the run resumed an interrupted one (`--resume`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resumed: Option<ResumeEntry>,
}

/// What a resumed run took over from the interrupted one.
#[derive(Debug, Clone, Serialize)]
pub struct ResumeEntry {
    /// Complete, checked rings found in `rings.jsonl`.
    pub rings_recovered: usize,
    /// Of those, how many this run recomputed and found identical.
    pub rings_verified: usize,
    /// What was cut off the log's end (a torn last line), if anything.
    pub dropped: Option<String>,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Distribution of the per-slice time of each mesher stage.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StagePerSlice {
    pub window: Latency,
    pub track: Latency,
}

/// Peak resident set of this process, MiB (Linux).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Latency percentiles of a set of samples (ms).
pub fn latency_of(mut samples: Vec<f64>) -> Latency {
    samples.sort_by(|a, b| a.total_cmp(b));
    Latency {
        p50: percentile(&samples, 0.5),
        p99: percentile(&samples, 0.99),
        max: samples.last().copied().unwrap_or(0.0),
    }
}

/// Per-slice latency: for each slice that finalises a ring, the emission
/// of the last such ring minus the slice's arrival; `None` for the others.
pub fn slice_latency(rings: &[RingEntry], arrival_ms: &[f64]) -> Vec<Option<f64>> {
    let mut last_emit: Vec<Option<f64>> = vec![None; arrival_ms.len()];
    for r in rings {
        if let Some(e) = last_emit.get_mut(r.finalized_by_slice) {
            *e = Some(e.map_or(r.emitted_ms, |x| x.max(r.emitted_ms)));
        }
    }
    last_emit
        .iter()
        .zip(arrival_ms)
        .map(|(e, a)| e.map(|e| e - a))
        .collect()
}

/// CPU time (user + system) of this process so far, ms (Linux).
pub fn cpu_time_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name, which is in parentheses.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    // USER_HZ is 100 on Linux.
    Some((utime + stime) * 10.0)
}

/// Largest slice lag over the rings.
pub fn lag_slices(rings: &[RingEntry], sz_mm: f64) -> usize {
    rings
        .iter()
        .map(|r| {
            r.finalized_by_slice
                .saturating_sub((r.center[2] / sz_mm).round().max(0.0) as usize)
        })
        .max()
        .unwrap_or(0)
}

pub fn minimum_area(rings: &[RingEntry]) -> Option<MinimumArea> {
    rings
        .iter()
        .min_by(|a, b| a.area_mm2.total_cmp(&b.area_mm2))
        .map(|r| MinimumArea {
            ring: r.index,
            center: r.center,
            arc_length_mm: r.arc_length_mm,
            area_mm2: r.area_mm2,
            equivalent_diameter_mm: r.equivalent_diameter_mm,
        })
}
