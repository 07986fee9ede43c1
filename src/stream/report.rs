//! `report.json` (CONTRACTS §5): the rings' figures gathered as they pass,
//! latency and stage distributions, CPU and RSS.

use serde::Serialize;

use crate::mesh::ringlog::{LogEnds, RingEntry, RingFigures};
use crate::method::track::TrackStats;

/// `report.json`'s `flow_estimate`: Poiseuille friction per ring plus the
/// Borda–Carnot loss at each widening, at one flow rate.
#[derive(Debug, Clone, Serialize)]
pub struct FlowEstimateEntry {
    pub flow_ml_s: f64,
    pub dp_pa: f64,
    pub friction_pa: f64,
    pub expansion_pa: f64,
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

/// The rings of the report, as the first `count` lines of the ring log:
/// serialised by reading the log, not from memory.
#[derive(Debug, Clone)]
pub struct LogRings {
    pub log: std::path::PathBuf,
    pub count: usize,
}

impl Serialize for LogRings {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::{Error, SerializeSeq};
        let mut seq = s.serialize_seq(Some(self.count))?;
        for r in
            crate::mesh::ringlog::log_entries(&self.log, self.count).map_err(S::Error::custom)?
        {
            seq.serialize_element(&r.map_err(S::Error::custom)?)?;
        }
        seq.end()
    }
}

/// What the report says of the rings, gathered as they pass, in order:
/// memory independent of their number (but for one value per slice).
#[derive(Debug, Default)]
pub struct RingSummary {
    pub count: usize,
    pub cut_by_border: usize,
    pub minimum_area: Option<MinimumArea>,
    pub lag_slices: usize,
    /// The same over the rings the first ring-making slice finalised (the
    /// start-up: rings held back until the structure is known to be a
    /// tube) and over all later rings.
    pub start_lag_slices: usize,
    pub steady_lag_slices: usize,
    first_final: Option<usize>,
    pub gaps: Vec<GapEntry>,
    /// Per slice: the emission of the last ring it finalised, ms (NaN: none).
    last_emit_ms: Vec<f64>,
    last_arc_mm: Option<(usize, f64)>,
    sz_mm: f64,
    /// The rings' frame: back from it to the voxel frame, to find the
    /// slice a ring centre lies in.
    frame: crate::core::frame::WorldFrame,
}

impl RingSummary {
    /// For rings in `frame`, of a series with slice spacing `sz_mm`.
    /// `slices`: room to reserve for the per-slice emissions
    /// ([`crate::stream::per_slice_capacity`]).
    pub fn new(sz_mm: f64, frame: &crate::core::frame::WorldFrame, slices: usize) -> Self {
        RingSummary {
            sz_mm,
            frame: frame.clone(),
            last_emit_ms: Vec::with_capacity(slices),
            ..Default::default()
        }
    }

    /// Takes the next ring; `timed`: emitted by this run (its latency counts).
    pub fn add(&mut self, r: &RingEntry, timed: bool) {
        self.count += 1;
        self.cut_by_border += r.cut_by_border as usize;
        if self
            .minimum_area
            .as_ref()
            .is_none_or(|m| r.area_mm2 < m.area_mm2)
        {
            self.minimum_area = Some(MinimumArea {
                ring: r.index,
                center: r.center,
                arc_length_mm: r.arc_length_mm,
                area_mm2: r.area_mm2,
                equivalent_diameter_mm: r.equivalent_diameter_mm,
                left_out: Vec::new(),
            });
        }
        let voxel = self.frame.to_voxel(glam::DVec3::from_array(r.center));
        let centre_slice = (voxel.z / self.sz_mm).round().max(0.0) as usize;
        let lag = r.finalized_by_slice.saturating_sub(centre_slice);
        self.lag_slices = self.lag_slices.max(lag);
        let first = *self.first_final.get_or_insert(r.finalized_by_slice);
        if r.finalized_by_slice == first {
            self.start_lag_slices = self.start_lag_slices.max(lag);
        } else {
            self.steady_lag_slices = self.steady_lag_slices.max(lag);
        }
        if timed {
            let k = r.finalized_by_slice;
            if self.last_emit_ms.len() <= k {
                self.last_emit_ms.resize(k + 1, f64::NAN);
            }
            let e = &mut self.last_emit_ms[k];
            *e = if e.is_nan() {
                r.emitted_ms
            } else {
                e.max(r.emitted_ms)
            };
        }
        for g in &mut self.gaps {
            if r.arc_length_mm <= g.from_arc_mm + 1e-9 {
                g.last_ring_before = Some(r.index);
            }
            if g.first_ring_after.is_none() && r.arc_length_mm >= g.to_arc_mm - 1e-9 {
                g.first_ring_after = Some(r.index);
            }
        }
        self.last_arc_mm = Some((r.index, r.arc_length_mm));
    }

    /// Takes a gap (before the rings after it).
    pub fn add_gap(&mut self, g: &crate::method::track::Gap) {
        self.gaps.push(GapEntry {
            from: g.from.to_array(),
            to: g.to.to_array(),
            length_mm: (g.to - g.from).length(),
            from_arc_mm: g.from_arc_mm,
            to_arc_mm: g.to_arc_mm,
            last_ring_before: self
                .last_arc_mm
                .filter(|&(_, a)| a <= g.from_arc_mm + 1e-9)
                .map(|(i, _)| i),
            first_ring_after: None,
        });
    }

    /// The ring that slice `k` made final last: its emission, ms.
    pub fn last_emit_ms(&self, k: usize) -> Option<f64> {
        self.last_emit_ms.get(k).copied().filter(|e| !e.is_nan())
    }

    /// Per slice: the emission of the last ring it finalised minus its
    /// arrival, ms; `None` for a slice that finalised none.
    pub fn slice_latency(&self, arrival_ms: &[f64]) -> Vec<Option<f64>> {
        arrival_ms
            .iter()
            .enumerate()
            .map(|(k, a)| self.last_emit_ms(k).map(|e| e - a))
            .collect()
    }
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
    /// End rings not considered (cut by the volume's edge, closing caps and
    /// their domes' curved walls, tilted across their neighbour:
    /// `mesh::hex::domain::clean_ends`),
    /// one line per reason; the bladder's funnel is never in the log.
    pub left_out: Vec<String>,
}

impl MinimumArea {
    /// The narrowest ring of a ring set's clean part (its end rings that
    /// are no clean section left out, and said; `sigma_mm`: the smoothing
    /// σ the rings were made with, as `clean_ends` takes it).
    pub fn of_clean(set: &dyn RingFigures, sigma_mm: f64) -> Option<MinimumArea> {
        let (a, b, left_out) = crate::mesh::hex::domain::clean_ends(set, sigma_mm);
        (a..b)
            .map(|r| set.figures(r))
            .min_by(|x, y| x.area_mm2.total_cmp(&y.area_mm2))
            .map(|r| MinimumArea::of_ring(r, left_out))
    }

    /// [`MinimumArea::of_clean`] of the first `count` rings of a ring log,
    /// read through once without their nodes: memory does not grow with
    /// the log ([`LogEnds`]). Only where the end rules reach past the rings
    /// held at each end are all rings' figures read (still no nodes).
    pub fn of_log(
        log: &std::path::Path,
        count: usize,
        sigma_mm: f64,
    ) -> crate::core::error::Result<Option<MinimumArea>> {
        let ends = LogEnds::read(log, count)?;
        let (a, b, left_out) = crate::mesh::hex::domain::clean_ends(&ends, sigma_mm);
        Ok(match ends.narrowest_in(a, b) {
            Some(r) => r.map(|r| MinimumArea::of_ring(r, left_out)),
            None => {
                let all: Vec<RingEntry> =
                    crate::mesh::ringlog::log_entries(log, count)?.collect::<Result<_, _>>()?;
                MinimumArea::of_clean(&all, sigma_mm)
            }
        })
    }

    fn of_ring(r: &RingEntry, left_out: Vec<String>) -> MinimumArea {
        MinimumArea {
            ring: r.index,
            center: r.center,
            arc_length_mm: r.arc_length_mm,
            area_mm2: r.area_mm2,
            equivalent_diameter_mm: r.equivalent_diameter_mm,
            left_out,
        }
    }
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
    /// Coordinate frame of every point (mm): the voxel frame (CONTRACTS §2) for a
    /// raw series, the input's physical frame for DICOM and NIfTI.
    pub frame: String,
    pub slices: usize,
    pub spacing_mm: [f64; 3],
    pub nodes_per_ring: usize,
    pub ring_spacing_mm: f64,
    /// The smoothing σ the rings were made with (`field.sigma_mm`), mm:
    /// `lumenmesh flow` reads it to tell a closing cap's dome, whose
    /// sections the smoothing shrank, as the mesh run did.
    pub smoothing_sigma_mm: f64,
    /// Every ring (streamed from `rings.jsonl` when written: the report's
    /// memory does not grow with the study).
    pub rings: LogRings,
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
    /// Arrival is when the slice became visible in the folder (a live run
    /// with file-system events: the rename into place as inotify reports
    /// it; without them, when the polling loop saw it; a batch run: the
    /// file's modification time), so this is lumenmesh's own part.
    pub latency_ms: Latency,
    /// How arrivals were stamped: `"file-system events"`, `"polling"` or
    /// `"modification time"` (batch).
    pub arrival_stamp: &'static str,
    /// The writer's part, before arrival: per slice, from the file's
    /// modification time to when it became visible (the rest of the
    /// writer's write, an fsync where it makes one, and the rename), ms;
    /// and its distribution. `null` in batch runs, and per slice where its
    /// visibility is not known (see CONTRACTS §5).
    pub slice_writer_ms: Vec<Option<f64>>,
    pub writer_ms: Option<Latency>,
    /// Largest number of slices between a ring's centre slice and the slice
    /// whose arrival made it final.
    pub lag_slices: usize,
    /// `lag_slices` over the rings the first ring-making slice finalised
    /// (start-up: the first rings wait until the structure is known to be a
    /// tube), and over the rings after them.
    pub start_lag_slices: usize,
    pub steady_lag_slices: usize,
    pub tracking: TrackStats,
    /// Every lumen-like structure considered as the urethra, where it
    /// starts, how wide it is and where it stands: dropped (and why) or
    /// chosen (and by which rule); see `method::choose`. Positions in
    /// the output frame.
    pub selection: Vec<crate::method::choose::CandidateInfo>,
    /// The seed the choice was made by (`--seed`, `input.seed`), mm.
    pub seed: Option<[f64; 3]>,
    /// Why the `--export` formats were not written (the mesh outputs and
    /// this report were), or null.
    pub export_error: Option<String>,
    /// The OpenIGTLink live view (`--igtl`): clients that connected,
    /// snapshots sent, and snapshots dropped (replaced before a slow or
    /// stalled client took them); null without `--igtl`.
    pub viewer: Option<crate::stream::igtl::ViewerStats>,
    pub stage_ms: StageTotals,
    /// Per-slice time in each mesher stage, ms.
    pub stage_per_slice_ms: StagePerSlice,
    /// Per slice: `[window, track]` time spent on it, ms.
    pub slice_stage_ms: Vec<(f32, f32)>,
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
    /// The `--export` files written, with the time each took.
    pub exports: Vec<crate::export::ExportEntry>,
    /// Present when the run resumed an interrupted one (`--resume`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resumed: Option<ResumeEntry>,
    /// The 1-D pressure-drop estimate over the rings at the reference flow
    /// rate (`flow.reference_flow_ml_s`), as the live status line showed
    /// it; absent before any ring.
    pub flow_estimate: Option<FlowEstimateEntry>,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ringlog::{RingLine, RingSet, encode_line, tests::ring};

    /// A ring log of rings with these areas (the first `cut` of them cut
    /// by the image's border), read back both ways.
    fn both_ways(areas: &[f64], cut: usize) -> (Option<MinimumArea>, Option<MinimumArea>, bool) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rings.jsonl");
        let mut text = String::new();
        for (i, &a) in areas.iter().enumerate() {
            let mut r = ring(i);
            r.area_mm2 = a;
            r.cut_by_border = i < cut;
            text += &encode_line(&RingLine::new(&r));
            text.push('\n');
        }
        std::fs::write(&path, text).unwrap();
        let set = RingSet::from_log(&path, areas.len(), 8).unwrap();
        let whole = MinimumArea::of_clean(&set, 0.5);
        let streamed = MinimumArea::of_log(&path, areas.len(), 0.5).unwrap();
        // whether the two ends answered, without reading the whole set
        let ends = LogEnds::read(&path, areas.len()).unwrap();
        let (a, b, _) = crate::mesh::hex::domain::clean_ends(&ends, 0.5);
        (whole, streamed, ends.narrowest_in(a, b).is_some())
    }

    fn same(w: &Option<MinimumArea>, s: &Option<MinimumArea>) {
        let key = |m: &Option<MinimumArea>| {
            m.as_ref()
                .map(|m| (m.ring, m.area_mm2.to_bits(), m.left_out.clone()))
        };
        assert_eq!(key(w), key(s));
    }

    /// The narrowest clean ring read through the log's two ends is the one
    /// of the whole set: short and long logs, closing caps at both ends,
    /// the narrowest in the middle, at an end, tied, and end rules that
    /// reach past the rings held (read whole then).
    #[test]
    fn the_narrowest_from_the_logs_ends_is_the_whole_sets() {
        let wavy = |n: usize| -> Vec<f64> {
            (0..n)
                .map(|i| 28.0 + 2.0 * (i as f64 * 0.37).sin())
                .collect()
        };
        let capped = |mut v: Vec<f64>| {
            let n = v.len();
            for (k, f) in [0.1, 0.3, 0.5].into_iter().enumerate() {
                v[k] *= f;
                v[n - 1 - k] *= f;
            }
            v
        };
        let mut middle = capped(wavy(1000));
        middle[517] = 9.0;
        let mut head = capped(wavy(1000));
        head[20] = 9.0;
        let mut tail = capped(wavy(1000));
        tail[990] = 9.0;
        let mut tied = wavy(1000);
        for k in [30, 400, 700, 980] {
            tied[k] = 5.0;
        }
        // (the narrowest ring where the log was made to have one: the
        // phantom's own answer, which both ways must give)
        for (areas, cut, by_ends, narrowest) in [
            (capped(wavy(50)), 0, true, None),
            (capped(wavy(130)), 0, true, None),
            (middle, 0, true, Some(517)),
            (head, 0, true, Some(20)),
            (tail, 0, true, Some(990)),
            (tied, 2, true, Some(30)),
            // 100 rings cut by the border: the rule reads past the head
            (wavy(1000), 100, false, None),
            (wavy(1000), 0, true, None),
        ] {
            let (w, s, answered) = both_ways(&areas, cut);
            assert!(w.is_some());
            same(&w, &s);
            if let Some(ring) = narrowest {
                assert_eq!(s.as_ref().map(|m| m.ring), Some(ring));
            }
            assert_eq!(answered, by_ends, "{} rings, {cut} cut", areas.len());
        }
    }
}
