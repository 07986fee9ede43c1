//! The pipeline: intake → mesher → sink, each on its own thread, joined by
//! bounded channels (a full channel blocks its sender: back-pressure, never
//! a dropped slice). `lumenmesh mesh` (batch: every slice is already there)
//! and `lumenmesh watch` (live: slices appear as the scanner writes them)
//! run this same code; only the intake's wait for a slice differs.
//!
//! Shutdown is by disconnection: intake alone holds the stop signal; when
//! it stops (last slice, `END`, Ctrl-C, an error) it drops its sender, the
//! mesher finishes what it has and drops its own, the sink flushes.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, bounded};
use glam::DVec3;

use crate::core::config::Config;
use crate::core::error::{Error, Result};
use crate::core::files;
use crate::export::vtk;
use crate::intake::series::{SeriesInfo, slice_name};
use crate::mesh::ringlog::RingLine;
use crate::mesh::ringlog::nodes_crc;
use crate::method::ring::Ring;
use crate::method::sectioner::Discard;
use crate::method::track::Output;
use crate::stream::mesher::{MeshResult, Mesher};
use crate::stream::report::{self, DiscardEntry, Report, StageTotals};
use crate::stream::ringlog::{Recovered, RingLog};

/// How intake finds slices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Every slice is in the folder already (`lumenmesh mesh`).
    Batch,
    /// Slices appear while we run (`lumenmesh watch`).
    Live,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Batch => "batch",
            Mode::Live => "live",
        }
    }
}

/// One slice from intake: its membership and when it arrived.
struct SliceMsg {
    k: usize,
    membership: Vec<u8>,
    arrival_ms: f64,
}

/// From the smoothing stage to the mesher.
enum FieldMsg {
    Slice {
        k: usize,
        arrival_ms: f64,
        layers: Vec<crate::field::window::Layer>,
    },
    End {
        total: usize,
        layers: Vec<crate::field::window::Layer>,
    },
}

/// From the mesher to the sink.
enum SinkMsg {
    Arrived { k: usize, arrival_ms: f64 },
    Out(Output),
}

/// How a run goes: batch or live, and what it keeps.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub mode: Mode,
    /// Set (by Ctrl-C) to end intake early; what arrived is still meshed.
    pub stop: Arc<AtomicBool>,
    /// Print the live status line on stderr.
    pub status: bool,
    /// Keep every ring in memory for the caller ([`RunOutcome::result`]).
    pub keep_result: bool,
    /// Continue an interrupted run: keep the checked rings of
    /// `OUT/rings.jsonl`, recompute from the slices already there (checking
    /// that each recomputed ring equals the logged one) and append only the
    /// rings that follow.
    pub resume: bool,
    /// Formats to write beyond the default outputs (`--export`).
    pub exports: Vec<crate::export::Export>,
}

impl RunOptions {
    pub fn new(mode: Mode) -> Self {
        RunOptions {
            mode,
            stop: Arc::new(AtomicBool::new(false)),
            status: false,
            keep_result: false,
            resume: false,
            exports: Vec::new(),
        }
    }
}

/// What a run produced.
pub struct RunOutcome {
    pub result: MeshResult,
    pub report: Report,
    /// An input problem that stopped intake early (the outputs hold
    /// everything up to it).
    pub intake_error: Option<Error>,
}

/// Ends the intake loop: the slice count, or why it stopped early.
enum IntakeEnd {
    Complete,
    Stopped,
}

#[allow(clippy::too_many_arguments)]
fn intake(
    t0_wall: std::time::SystemTime,
    info: &SeriesInfo,
    cfg: &Config,
    mode: Mode,
    stop: &AtomicBool,
    t0: Instant,
    tx: Sender<SliceMsg>,
    busy_ms: &mut f64,
) -> Result<IntakeEnd> {
    // Batch: the folder must hold every promised slice, with no gap.
    let expected = match mode {
        Mode::Batch => {
            let present = info.count_present();
            match info.slices {
                Some(want) if present < want => {
                    return Err(Error::bad_file(
                        info.slice_path(present),
                        format!(
                            "missing: the series promises {want} slices but only {present} are present from slice 0"
                        ),
                    ));
                }
                Some(want) => Some(want),
                None => {
                    if present == 0 {
                        return Err(Error::bad_file(
                            info.slice_path(0),
                            "missing: the series holds no slice",
                        ));
                    }
                    for k in present + 1..present + 64 {
                        if info.slice_path(k).is_file() {
                            return Err(Error::bad_file(
                                info.slice_path(present),
                                format!("missing, but {} exists", slice_name(k)),
                            ));
                        }
                    }
                    Some(present)
                }
            }
        }
        Mode::Live => info.slices,
    };
    let end_file = info.dir.join("END");
    // Before the first slice the acquisition may not have started yet.
    let (start_timeout, timeout) = (
        Duration::from_millis(cfg.stream.start_timeout_ms),
        Duration::from_millis(cfg.stream.slice_timeout_ms),
    );
    let poll = Duration::from_millis(cfg.stream.poll_ms);
    let mut k = 0usize;
    loop {
        if expected.is_some_and(|n| k >= n) {
            return Ok(IntakeEnd::Complete);
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(IntakeEnd::Stopped);
        }
        let mut path = info.slice_path(k);
        if mode == Mode::Live {
            let wait_start = Instant::now();
            while !path.is_file() {
                if end_file.exists() {
                    // A last look: the slice may have landed just before
                    // END (a live DICOM series finds its files afresh).
                    path = info.slice_path(k);
                    if !path.is_file() {
                        return Ok(IntakeEnd::Complete);
                    }
                    break;
                }
                if stop.load(Ordering::Relaxed) {
                    return Ok(IntakeEnd::Stopped);
                }
                // The first slice: within the start time-out of the run's
                // start (which the wait for the series counts too).
                let (waited, limit, key, limit_ms) = if k == 0 {
                    let key = "stream.start_timeout_ms";
                    (
                        t0.elapsed(),
                        start_timeout,
                        key,
                        cfg.stream.start_timeout_ms,
                    )
                } else {
                    let key = "stream.slice_timeout_ms";
                    (
                        wait_start.elapsed(),
                        timeout,
                        key,
                        cfg.stream.slice_timeout_ms,
                    )
                };
                if waited > limit {
                    return Err(Error::bad_file(
                        &path,
                        format!(
                            "no new slice for {limit_ms} ms ({key}){}",
                            info.live_problem()
                                .map_or(String::new(), |p| format!("; last unreadable file: {p}"))
                        ),
                    ));
                }
                std::thread::sleep(poll);
                path = info.slice_path(k);
            }
            if matches!(info.source, crate::intake::series::Source::Raw) {
                wait_until_whole(&path, info.slice_bytes() as u64, poll, stop);
            }
        }
        let ts = Instant::now();
        let mut membership = vec![0u8; info.width * info.height];
        info.read_slice(k, &mut membership)?;
        // Arrival: when the file was complete (its modification time, the
        // writer renames it into place), so that a slice waiting behind a
        // busy mesher counts its wait; never before the run started.
        let seen_ms = t0.elapsed().as_secs_f64() * 1e3;
        let arrival_ms = std::fs::metadata(&path)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|m| m.duration_since(t0_wall).ok())
            .map_or(seen_ms, |d| (d.as_secs_f64() * 1e3).min(seen_ms));
        *busy_ms += ts.elapsed().as_secs_f64() * 1e3;
        if tx
            .send(SliceMsg {
                k,
                membership,
                arrival_ms,
            })
            .is_err()
        {
            // The mesher stopped (it failed): nothing more to do.
            return Ok(IntakeEnd::Stopped);
        }
        k += 1;
    }
}

/// Live: how long a raw slice shorter than a slice may go without growing
/// before it is read (and refused as truncated), and how long a series
/// description or first DICOM files that do not read are tried again
/// before the error stands, ms (for writers that do not rename into place).
const SETTLE_MS: u64 = 500;

/// A raw slice written in place, rather than renamed into place as the
/// series contract asks, can be seen before it is whole: waits while it is
/// short of `want` bytes and still growing (up to [`SETTLE_MS`] without
/// growth), so that such a writer works too and a truncated file is still
/// refused.
fn wait_until_whole(path: &Path, want: u64, poll: Duration, stop: &AtomicBool) {
    let mut last = None;
    let mut since = Instant::now();
    loop {
        let len = std::fs::metadata(path).map_or(0, |m| m.len());
        if len >= want || stop.load(Ordering::Relaxed) {
            return;
        }
        if last != Some(len) {
            last = Some(len);
            since = Instant::now();
        } else if since.elapsed() > Duration::from_millis(SETTLE_MS) {
            return;
        }
        std::thread::sleep(poll);
    }
}

/// The sink's record of the run: a summary per ring (the rings themselves
/// are in the log; kept in memory only when asked).
struct SinkState {
    summary: report::RingSummary,
    rings: Vec<Ring>,
    discarded: Vec<Discard>,
    arrival_ms: Vec<f64>,
    busy_ms: f64,
    /// Recovered rings that the resumed run recomputed and found equal.
    verified: usize,
}

/// Latency samples the live status line summarises (the last few hundred).
const STATUS_SAMPLES: usize = 512;

/// What the sink needs besides its channel and the log.
struct SinkSetup<'a> {
    /// Rings already in the log (`--resume`).
    recovered: &'a Recovered,
    /// The frame every written point is in.
    frame: &'a crate::core::frame::WorldFrame,
    sz_mm: f64,
    t0: Instant,
    /// Print the live status line.
    status: bool,
    /// Keep every ring (voxel frame) for the caller.
    keep: bool,
}

fn run_sink(rx: Receiver<SinkMsg>, log: &mut RingLog, setup: SinkSetup<'_>) -> Result<SinkState> {
    let SinkSetup {
        recovered,
        frame,
        sz_mm,
        t0,
        status,
        keep,
    } = setup;
    let mut st = SinkState {
        summary: report::RingSummary::new(sz_mm, frame),
        rings: Vec::new(),
        discarded: Vec::new(),
        arrival_ms: Vec::new(),
        busy_ms: 0.0,
        verified: 0,
    };
    let mut last_status = Instant::now();
    let mut printed = false;
    // slices up to this one have finalised every ring they could
    let mut last_final = 0;
    let mut recent: std::collections::VecDeque<f64> =
        std::collections::VecDeque::with_capacity(STATUS_SAMPLES);
    for msg in rx {
        match msg {
            SinkMsg::Arrived { k, arrival_ms } => {
                if st.arrival_ms.len() <= k {
                    st.arrival_ms.resize(k + 1, f64::NAN);
                }
                st.arrival_ms[k] = arrival_ms;
            }
            SinkMsg::Out(Output::Ring(mut r)) => {
                let _span = tracing::debug_span!("sink", ring = r.index).entered();
                let ts = Instant::now();
                r.emitted_ms = t0.elapsed().as_secs_f64() * 1e3;
                // The log, the report and every mesh file are in the
                // input's frame; `keep` holds the method's own (voxel) frame.
                let line = RingLine::new(&r.in_frame(frame));
                match recovered.node_crcs.get(r.index) {
                    // Resuming: the log has this ring already; it must be
                    // the one this run computes, or the log belongs to
                    // another series or configuration.
                    Some(&crc) => {
                        if nodes_crc(line.nodes.iter().copied()) != crc {
                            return Err(Error::bad_file(
                                log.path(),
                                format!(
                                    "cannot resume: ring {} of the log differs from the ring this run computes (was it written for another series or config?)",
                                    r.index
                                ),
                            ));
                        }
                        st.verified += 1;
                    }
                    None => log.append(&line)?,
                }
                st.busy_ms += ts.elapsed().as_secs_f64() * 1e3;
                if let Some(a) = st.arrival_ms.get(r.finalized_by_slice) {
                    if recent.len() == STATUS_SAMPLES {
                        recent.pop_front();
                    }
                    recent.push_back(r.emitted_ms - a);
                }
                st.summary.add(&line.ring, true);
                last_final = r.finalized_by_slice + 1;
                if keep {
                    st.rings.push(r);
                }
            }
            SinkMsg::Out(Output::Discard(d)) => st.discarded.push(d),
            SinkMsg::Out(Output::Gap(g)) => {
                tracing::info!(
                    "gap: no lumen for {:.1} mm after {:.1} mm",
                    g.to_arc_mm - g.from_arc_mm,
                    g.from_arc_mm
                );
                st.summary.add_gap(&crate::method::track::Gap {
                    from: frame.point(g.from),
                    to: frame.point(g.to),
                    ..g
                })
            }
        }
        if status && last_status.elapsed() > Duration::from_millis(250) {
            last_status = Instant::now();
            printed = true;
            let lat = report::latency_of(recent.iter().copied().collect());
            let lag = st.arrival_ms.len().saturating_sub(last_final);
            eprint!(
                "\rlumenmesh: slices in {:5}  rings out {:5}  lag {:3} slices  latency p50 {:6.1} ms  p99 {:6.1} ms ",
                st.arrival_ms.len(),
                st.summary.count,
                lag,
                lat.p50,
                lat.p99
            );
        }
    }
    if status && printed {
        eprintln!();
    }
    Ok(st)
}

/// Runs the pipeline on a series folder and writes every output into
/// `out_dir`. `stop` (set by Ctrl-C) ends intake early; what arrived is
/// still meshed and written.
///
/// # Errors
/// The series or the output folder is unusable, or no mesh could be made.
/// A bad slice met midway stops intake; everything before it is meshed and
/// written, and the problem is returned in [`RunOutcome::intake_error`].
pub fn run(
    series_dir: &Path,
    out_dir: &Path,
    cfg: &Config,
    opts: &RunOptions,
) -> Result<RunOutcome> {
    let RunOptions {
        mode,
        ref stop,
        status,
        keep_result,
        resume,
        ref exports,
    } = *opts;
    cfg.validate()?;
    if exports.iter().any(|e| e.needs_hex()) && !cfg.ring.nodes_per_ring.is_multiple_of(4) {
        return Err(Error::Config(format!(
            "--export openfoam/plot3d/vtu: the O-grid needs ring.nodes_per_ring divisible by 4 (it is {})",
            cfg.ring.nodes_per_ring
        )));
    }
    let t0 = Instant::now();
    let t0_wall = std::time::SystemTime::now();
    let info = match mode {
        Mode::Batch => SeriesInfo::open(series_dir, &cfg.input)?,
        Mode::Live => wait_for_series(series_dir, cfg, stop, opts.status)?,
    };
    info.check_threshold()?;
    files::prepare_out_dir(out_dir)?;
    let log_path = out_dir.join("rings.jsonl");
    let (mut log, recovered) = if resume {
        RingLog::resume(&log_path)?
    } else {
        (RingLog::create(&log_path)?, Recovered::default())
    };
    if resume {
        eprintln!(
            "lumenmesh: resuming: {} ring(s) recovered from {}{}",
            recovered.entries.len(),
            log_path.display(),
            recovered
                .dropped
                .as_ref()
                .map_or(String::new(), |d| format!(" ({d})"))
        );
    }
    let spacing = DVec3::from_array(info.spacing_mm);
    let cap = cfg.stream.channel_capacity;
    let (slice_tx, slice_rx) = bounded::<SliceMsg>(cap);
    let (sink_tx, sink_rx) = bounded::<SinkMsg>(cap * 8);
    let (intake_res, mesher_res, sink_res) = std::thread::scope(|s| {
        let info_ref = &info;
        let stop_ref = &**stop;
        let intake_h = std::thread::Builder::new()
            .name("intake".into())
            .spawn_scoped(s, move || {
                let _span = tracing::info_span!("intake").entered();
                let mut busy = 0.0;
                let r = intake(
                    t0_wall, info_ref, cfg, mode, stop_ref, t0, slice_tx, &mut busy,
                );
                (r, busy)
            });
        let (field_tx, field_rx) = bounded::<FieldMsg>(cap);
        let field_h = std::thread::Builder::new()
            .name("field".into())
            .spawn_scoped(s, move || {
                let mut sm = crate::field::window::Smoother::new(
                    info_ref.width,
                    info_ref.height,
                    spacing,
                    cfg.field.sigma_mm,
                );
                let mut per_slice = Vec::new();
                for msg in slice_rx {
                    let _span = tracing::debug_span!("smooth", k = msg.k).entered();
                    let ts = Instant::now();
                    let layers = sm.push(&msg.membership);
                    per_slice.push((ts.elapsed().as_secs_f64() * 1e3) as f32);
                    if field_tx
                        .send(FieldMsg::Slice {
                            k: msg.k,
                            arrival_ms: msg.arrival_ms,
                            layers,
                        })
                        .is_err()
                    {
                        break;
                    }
                }
                let total = sm.arrived();
                let _ = field_tx.send(FieldMsg::End {
                    total,
                    layers: sm.finish(),
                });
                per_slice
            });
        let mesher_h = std::thread::Builder::new()
            .name("mesher".into())
            .spawn_scoped(s, move || {
                let mut m = Mesher::receiving(info_ref.width, info_ref.height, spacing, cfg);
                m.keep_rings(keep_result);
                let clock = || t0.elapsed().as_secs_f64() * 1e3;
                let mut out = Vec::new();
                for msg in field_rx {
                    match msg {
                        FieldMsg::Slice {
                            k,
                            arrival_ms,
                            layers,
                        } => {
                            let _span = tracing::debug_span!("track", k).entered();
                            if sink_tx.send(SinkMsg::Arrived { k, arrival_ms }).is_err() {
                                break;
                            }
                            m.push_layers(k + 1, layers, &clock, &mut out);
                        }
                        FieldMsg::End { total, layers } => {
                            m.finish_layers(total, layers, &clock, &mut out)
                        }
                    }
                    for o in out.drain(..) {
                        if sink_tx.send(SinkMsg::Out(o)).is_err() {
                            break;
                        }
                    }
                }
                (Ok::<(), Error>(()), m)
            });
        let log_ref = &mut log;
        let recovered_ref = &recovered;
        let sink_h = std::thread::Builder::new()
            .name("sink".into())
            .spawn_scoped(s, move || {
                let setup = SinkSetup {
                    recovered: recovered_ref,
                    frame: &info_ref.frame,
                    sz_mm: spacing.z,
                    t0,
                    status,
                    keep: keep_result,
                };
                run_sink(sink_rx, log_ref, setup)
            });
        let join = |e: &str| Error::Study(format!("the {e} thread failed"));
        let i = intake_h
            .map_err(|_| join("intake"))
            .and_then(|h| h.join().map_err(|_| join("intake")));
        let f = field_h
            .map_err(|_| join("field"))
            .and_then(|h| h.join().map_err(|_| join("field")));
        let m = mesher_h
            .map_err(|_| join("mesher"))
            .and_then(|h| h.join().map_err(|_| join("mesher")));
        let m = match (m, f) {
            (Ok((r, mut mesher)), Ok(per_slice)) => {
                mesher.add_window_time(&per_slice);
                Ok((r, mesher))
            }
            (Err(e), _) | (_, Err(e)) => Err(e),
        };
        let k = sink_h
            .map_err(|_| join("sink"))
            .and_then(|h| h.join().map_err(|_| join("sink")));
        (i, m, k)
    });
    let (intake_r, intake_ms) = intake_res?;
    let (mesher_r, mesher) = mesher_res?;
    let mut st = sink_res??;
    mesher_r?;
    let intake_error = intake_r.err();
    let mut result = match mesher.into_result() {
        Ok(r) => r,
        Err(e) => {
            // A bad slice explains an empty result better than "no lumen".
            return Err(intake_error.unwrap_or(match e {
                Error::Study(m) => Error::Study(format!("{}: {m}", series_dir.display())),
                other => other,
            }));
        }
    };
    // Latency is this run's: of the rings it computed.
    // (Per-slice series are moved into the report, not copied: the end of
    // a long study must not double them.)
    let arrival: Vec<f64> = std::mem::take(&mut st.arrival_ms);
    let per_slice_ms = std::mem::take(&mut result.times.per_slice_ms);
    let times = &result.times;
    let slice_latency = st.summary.slice_latency(&arrival);
    let resumed = resume.then(|| report::ResumeEntry {
        rings_recovered: recovered.entries.len(),
        rings_verified: st.verified,
        dropped: recovered.dropped.clone(),
    });
    // A resumed run stopped before it caught up keeps the log's later rings.
    for r in recovered.entries.iter().skip(st.summary.count) {
        st.summary.add(r, false);
    }
    let ring_count = st.summary.count;
    let tw = Instant::now();
    let n = cfg.ring.nodes_per_ring;
    vtk::write_mesh_from_log(
        &out_dir.join("rings.jsonl"),
        &out_dir.join("mesh.vtk"),
        &out_dir.join("mesh.stl"),
        ring_count,
        n,
    )?;
    vtk::write_centerline_vtk(&out_dir.join("centerline.vtk"), &log_path, ring_count)?;
    let exported = crate::export::write_all(exports, &log_path, ring_count, n, out_dir, cfg)?;
    let write_ms = tw.elapsed().as_secs_f64() * 1e3;

    let lat = report::latency_of(slice_latency.iter().flatten().copied().collect());
    let per_slice = report::StagePerSlice {
        window: report::latency_of(per_slice_ms.iter().map(|p| p.0 as f64).collect()),
        track: report::latency_of(per_slice_ms.iter().map(|p| p.1 as f64).collect()),
    };
    let last_arrival = arrival.iter().cloned().fold(0.0, f64::max);
    let mut report = Report {
        version: env!("CARGO_PKG_VERSION"),
        series: series_dir.display().to_string(),
        mode: mode.name(),
        frame: info.frame.name.clone(),
        slices: arrival.len(),
        spacing_mm: info.spacing_mm,
        nodes_per_ring: n,
        ring_spacing_mm: cfg.snake.spacing_mm,
        rings: report::LogRings {
            log: log_path.clone(),
            count: ring_count,
        },
        rings_cut_by_border: st.summary.cut_by_border,
        discarded: st
            .discarded
            .iter()
            .map(|d| DiscardEntry {
                center: info.frame.point(d.center).to_array(),
                reason: d.reason.clone(),
            })
            .collect(),
        gaps: std::mem::take(&mut st.summary.gaps),
        centerline: result
            .centerline
            .iter()
            .map(|p| info.frame.point(*p).to_array())
            .collect(),
        minimum_area: st.summary.minimum_area.take(),
        centerline_length_mm: crate::method::snake::length(&result.centerline),
        ended: result.ended.clone(),
        latency_ms: lat,
        lag_slices: st.summary.lag_slices,
        start_lag_slices: st.summary.start_lag_slices,
        steady_lag_slices: st.summary.steady_lag_slices,
        tracking: result.stats,
        stage_ms: StageTotals {
            intake_ms,
            window_ms: times.window_ms,
            track_ms: times.track_ms,
            sink_ms: st.busy_ms,
            write_ms,
        },
        stage_per_slice_ms: per_slice,
        slice_stage_ms: per_slice_ms,
        slice_latency_ms: slice_latency,
        slice_arrival_ms: arrival,
        cpu_ms: report::cpu_time_ms(),
        peak_rss_mib: report::peak_rss_mib(),
        total_ms: 0.0,
        tail_ms: 0.0,
        resumed,
        exports: exported,
    };
    report.total_ms = t0.elapsed().as_secs_f64() * 1e3;
    report.tail_ms = report.total_ms - last_arrival;
    files::write_json(&out_dir.join("report.json"), &report)?;
    // The final geometry, with the sink's emission times.
    let result = MeshResult {
        rings: st.rings,
        ..result
    };
    Ok(RunOutcome {
        result,
        report,
        intake_error,
    })
}

/// Live: waits for `series.toml` to appear (the scanner writes it first).
fn wait_for_series(
    dir: &Path,
    cfg: &Config,
    stop: &AtomicBool,
    status: bool,
) -> Result<SeriesInfo> {
    let t = Instant::now();
    let path = dir.join("series.toml");
    let mut told = false;
    // A description or first files that do not read yet may still be being
    // written (a writer that does not rename into place): tried again until
    // they read, or have read the same way for SETTLE_MS.
    let mut failing_since: Option<Instant> = None;
    let mut settle = |r: Result<SeriesInfo>| -> Option<Result<SeriesInfo>> {
        match r {
            Err(e)
                if failing_since.get_or_insert_with(Instant::now).elapsed()
                    < Duration::from_millis(SETTLE_MS) =>
            {
                tracing::debug!("series not readable yet: {e}");
                None
            }
            r => Some(r),
        }
    };
    loop {
        if path.is_file() {
            if let Some(r) = settle(SeriesInfo::open(dir, &cfg.input)) {
                return r;
            }
        }
        // A DICOM series has no description: its first two files (the
        // earliest written) give its grid, spacing and frame.
        else if let Ok(mut files) = crate::intake::dicom::dicom_files(dir)
            && files.len() >= 2
        {
            let mtime = |p: &std::path::PathBuf| {
                std::fs::metadata(p)
                    .and_then(|m| m.modified())
                    .unwrap_or(std::time::SystemTime::UNIX_EPOCH)
            };
            files.sort_by_key(|p| (mtime(p), p.clone()));
            let r = SeriesInfo::open_dicom_live(dir, &files[0], &files[1], &cfg.input);
            if let Some(r) = settle(r) {
                return r;
            }
        }
        if stop.load(Ordering::Relaxed)
            || t.elapsed() > Duration::from_millis(cfg.stream.start_timeout_ms)
        {
            return Err(Error::bad_file(
                &path,
                format!(
                    "missing: no series description (nor two DICOM files) appeared within {} ms (stream.start_timeout_ms)",
                    cfg.stream.start_timeout_ms
                ),
            ));
        }
        if status && !told && t.elapsed() > Duration::from_secs(1) {
            told = true;
            eprintln!(
                "lumenmesh: waiting for the acquisition to start in {} (series.toml or DICOM files; up to {:.1} s, stream.start_timeout_ms)",
                dir.display(),
                cfg.stream.start_timeout_ms as f64 / 1000.0
            );
        }
        std::thread::sleep(Duration::from_millis(cfg.stream.poll_ms));
    }
}

/// `lumenmesh mesh`: the pipeline on a complete series folder.
pub fn run_batch(series_dir: &Path, out_dir: &Path, cfg: &Config) -> Result<RunOutcome> {
    let opts = RunOptions {
        keep_result: true,
        ..RunOptions::new(Mode::Batch)
    };
    let o = run(series_dir, out_dir, cfg, &opts)?;
    match o.intake_error {
        Some(e) => Err(e),
        None => Ok(o),
    }
}
