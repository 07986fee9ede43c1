//! The pipeline: intake → field → mesher → sink, each on its own thread
//! (`stream::intake`, [`run_field`], [`run_mesher`], `stream::sink`), joined by
//! bounded channels (a full channel blocks its sender: back-pressure, never
//! a dropped slice). `lumenmesh mesh` (batch: every slice is already there)
//! and `lumenmesh watch` (live: slices appear as the scanner writes them)
//! run this same code; only the intake's wait for a slice differs.
//!
//! Shutdown is by disconnection: intake alone holds the stop signal; when
//! it stops (last slice, `END`, Ctrl-C, an error) it drops its sender, the
//! mesher finishes what it has and drops its own, the sink flushes.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender, bounded};
use glam::DVec3;

use crate::core::config::Config;
use crate::core::error::{Error, Result};
use crate::core::files;
use crate::export::{Export, ExportEntry, vtk};
use crate::field::smoother::{Layer, Smoother};
use crate::flow::estimate::{Fluid, RunningEstimate};
use crate::intake::series::SeriesInfo;
use crate::stream::igtl::IgtlServer;
pub use crate::stream::intake::Mode;
use crate::stream::intake::{
    IntakeEnd, IntakeStats, RunClock, SliceMsg, run_intake, wait_for_series,
};
use crate::stream::mesher::{MeshResult, Mesher};
use crate::stream::metrics::{self, LiveMetrics};
use crate::stream::report::{self, DiscardEntry, Report, StageTotals};
use crate::stream::ringlog::{Recovered, RingLog};
use crate::stream::sink::{SinkMsg, SinkSetup, SinkState, run_sink};

/// From the smoothing stage to the mesher.
enum FieldMsg {
    Slice {
        k: usize,
        arrival_ms: f64,
        layers: Vec<Layer>,
        levels: Option<Vec<u8>>,
    },
    End {
        total: usize,
        layers: Vec<Layer>,
    },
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
    pub exports: Vec<Export>,
    /// Serve the live figures (`/metrics`, the live page) on this
    /// `[HOST:]PORT` while the run lasts (`--metrics`, live runs).
    pub metrics: Option<String>,
    /// Serve the growing mesh over OpenIGTLink on this `[HOST:]PORT`
    /// (`--igtl`, live runs).
    pub igtl: Option<String>,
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
            metrics: None,
            igtl: None,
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

/// Runs the pipeline on a series folder and writes every output into
/// `out_dir`. `stop` (set by Ctrl-C) ends intake early; what arrived is
/// still meshed and written.
///
/// The steps: validate the config → open the series (waiting for it in a
/// live run) → open the ring log (or resume it) → spawn the four stages and
/// join them → write the meshes and exports from the log → the report.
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
    validate(cfg, opts)?;
    let clock = RunClock::start();
    let live = opts.metrics.as_ref().map(|_| LiveMetrics::new());
    let _server = match (&opts.metrics, &live) {
        (Some(spec), Some(m)) => {
            let server = metrics::serve(spec, m.clone())?;
            if opts.status {
                eprintln!(
                    "lumenmesh: metrics at http://{a}/metrics, live page at http://{a}/",
                    a = server.address
                );
            }
            Some(server)
        }
        _ => None,
    };
    let info = match opts.mode {
        Mode::Batch => SeriesInfo::open(series_dir, &cfg.input)?,
        Mode::Live => wait_for_series(series_dir, cfg, &opts.stop, opts.status)?,
    };
    info.check_threshold()?;
    files::prepare_out_dir(out_dir)?;
    let log_path = out_dir.join("rings.jsonl");
    let (mut log, recovered) = open_log(&log_path, opts.resume)?;
    let igtl = match &opts.igtl {
        Some(spec) => {
            let server = IgtlServer::start(spec, cfg.ring.nodes_per_ring, cfg.viewer.max_hz)?;
            if opts.status {
                eprintln!("lumenmesh: OpenIGTLink server on {}", server.address);
            }
            Some(server)
        }
        None => None,
    };
    let joined = run_stages(
        &info,
        cfg,
        opts,
        clock,
        (&mut log, &recovered),
        (live.clone(), igtl.as_ref()),
    );
    let viewer = igtl.map(|s| s.finish(std::time::Duration::from_millis(250)));
    let mut ran = collect(joined, series_dir)?;
    // A resumed run stopped before it caught up keeps the log's later rings.
    for r in recovered.entries.iter().skip(ran.sink.summary.count) {
        ran.sink.summary.add(r, false);
    }
    let tw = Instant::now();
    write_meshes(&log_path, out_dir, ran.sink.summary.count, cfg)?;
    // an export that fails still leaves the mesh and the report written
    let (exported, export_error) = match crate::export::write_all(
        &opts.exports,
        &log_path,
        ran.sink.summary.count,
        cfg.ring.nodes_per_ring,
        out_dir,
        cfg,
    ) {
        Ok(done) => (done, None),
        Err(e) => (Vec::new(), Some(e)),
    };
    let write_ms = tw.elapsed().as_secs_f64() * 1e3;
    let resumed = opts.resume.then(|| report::ResumeEntry {
        rings_recovered: recovered.entries.len(),
        rings_verified: ran.sink.verified,
        dropped: recovered.dropped.clone(),
    });
    let ctx = ReportContext {
        series_dir,
        keep_result: opts.keep_result,
        info: &info,
        cfg,
        mode: opts.mode,
        log_path,
        write_ms,
        resumed,
        exports: exported,
    };
    let mut report = build_report(&ctx, &mut ran);
    report.total_ms = clock.now_ms();
    report.tail_ms = report.total_ms - ran.last_arrival_ms;
    report.export_error = export_error.as_ref().map(|e| e.to_string());
    report.viewer = viewer;
    files::write_json(&out_dir.join("report.json"), &report)?;
    if let Some(e) = export_error {
        return Err(e);
    }
    // The final geometry, with the sink's emission times.
    let result = MeshResult {
        rings: std::mem::take(&mut ran.sink.rings),
        ..ran.result
    };
    Ok(RunOutcome {
        result,
        report,
        intake_error: ran.intake_error,
    })
}

/// What is wrong with the config or the options before any work starts.
fn validate(cfg: &Config, opts: &RunOptions) -> Result<()> {
    cfg.validate()?;
    if opts.exports.iter().any(|e| e.needs_hex()) && !cfg.ring.nodes_per_ring.is_multiple_of(4) {
        return Err(Error::Config(format!(
            "--export openfoam/plot3d/vtu: the O-grid needs ring.nodes_per_ring divisible by 4 (it is {})",
            cfg.ring.nodes_per_ring
        )));
    }
    Ok(())
}

/// A new ring log, or (`resume`) the existing one with its whole rings.
fn open_log(log_path: &Path, resume: bool) -> Result<(RingLog, Recovered)> {
    if !resume {
        return Ok((RingLog::create(log_path)?, Recovered::default()));
    }
    let (log, recovered) = RingLog::resume(log_path)?;
    eprintln!(
        "lumenmesh: resuming: {} ring(s) recovered from {}{}",
        recovered.entries.len(),
        log_path.display(),
        recovered
            .dropped
            .as_ref()
            .map_or(String::new(), |d| format!(" ({d})"))
    );
    Ok((log, recovered))
}

/// What each stage's thread returned (an `Err` where the thread itself
/// failed).
struct Joined {
    intake: Result<(Result<IntakeEnd>, IntakeStats)>,
    mesher: Result<Mesher>,
    sink: Result<Result<SinkState>>,
}

/// Spawns intake → field → mesher → sink on their own threads, joined by
/// bounded channels, and joins them in that order.
fn run_stages(
    info: &SeriesInfo,
    cfg: &Config,
    opts: &RunOptions,
    clock: RunClock,
    (log, recovered): (&mut RingLog, &Recovered),
    (live, igtl): (Option<Arc<LiveMetrics>>, Option<&IgtlServer>),
) -> Joined {
    let spacing = DVec3::from_array(info.spacing_mm);
    let cap = cfg.stream.channel_capacity;
    let (slice_tx, slice_rx) = bounded::<SliceMsg>(cap);
    let (field_tx, field_rx) = bounded::<FieldMsg>(cap);
    let (sink_tx, sink_rx) = bounded::<SinkMsg>(cap * 8);
    // slice buffers the field stage is done with, back to intake: a fresh
    // 0.25 MiB buffer per slice costs a page fault per 4 KiB on first write
    let (spare_tx, spare_rx) = bounded::<Vec<u8>>(cap + 2);
    let (mode, stop, keep) = (opts.mode, &*opts.stop, opts.keep_result);
    let setup = SinkSetup {
        recovered,
        frame: &info.frame,
        sz_mm: spacing.z,
        per_slice: super::per_slice_capacity(info.slices),
        t0: clock.t0,
        status: opts.status,
        keep,
        metrics: live.clone(),
        igtl,
        estimate: RunningEstimate::new(
            cfg.flow.reference_flow_ml_s,
            Fluid {
                density_kg_m3: cfg.flow.density_kg_m3,
                viscosity_pa_s: cfg.flow.viscosity_pa_s,
            },
        ),
    };
    // set while the mesher still chooses the structure: intake reads the
    // slices' levels against the window until then
    let levels_wanted = AtomicBool::new(true);
    let levels_wanted = &levels_wanted;
    std::thread::scope(|s| {
        let spawn = |name: &str| std::thread::Builder::new().name(name.into());
        let intake_h = spawn("intake").spawn_scoped(s, move || {
            let _span = tracing::info_span!("intake").entered();
            let mut stats = IntakeStats::default();
            stats
                .writer_ms
                .reserve_exact(super::per_slice_capacity(info.slices));
            let flags = (stop, levels_wanted);
            let chans = (slice_tx, spare_rx);
            let r = run_intake(info, cfg, mode, flags, clock, chans, &mut stats);
            (r, stats)
        });
        let live_field = live.clone();
        let field_h = spawn("field").spawn_scoped(s, move || {
            run_field(
                info,
                spacing,
                cfg,
                (slice_rx, field_tx, spare_tx),
                live_field,
            )
        });
        let mesher_h = spawn("mesher").spawn_scoped(s, move || {
            let chans = (field_rx, sink_tx);
            run_mesher(info, (spacing, cfg), (keep, levels_wanted), chans, live)
        });
        let sink_h = spawn("sink").spawn_scoped(s, move || run_sink(sink_rx, log, setup));
        let failed = |e: &str| Error::Study(format!("the {e} thread failed"));
        let intake = intake_h
            .map_err(|_| failed("intake"))
            .and_then(|h| h.join().map_err(|_| failed("intake")));
        let field = field_h
            .map_err(|_| failed("field"))
            .and_then(|h| h.join().map_err(|_| failed("field")));
        let mesher = mesher_h
            .map_err(|_| failed("mesher"))
            .and_then(|h| h.join().map_err(|_| failed("mesher")));
        let mesher = match (mesher, field) {
            (Ok(mut mesher), Ok(per_slice_ms)) => {
                mesher.add_window_time(&per_slice_ms);
                Ok(mesher)
            }
            (Err(e), _) | (_, Err(e)) => Err(e),
        };
        let sink = sink_h
            .map_err(|_| failed("sink"))
            .and_then(|h| h.join().map_err(|_| failed("sink")));
        Joined {
            intake,
            mesher,
            sink,
        }
    })
}

/// The field stage: smooths each slice as it arrives, sends on the layers
/// it makes final and hands the slice's buffer back to intake (`spare`);
/// returns its time per slice, ms.
fn run_field(
    info: &SeriesInfo,
    spacing: DVec3,
    cfg: &Config,
    (rx, tx, spare): (Receiver<SliceMsg>, Sender<FieldMsg>, Sender<Vec<u8>>),
    live: Option<Arc<LiveMetrics>>,
) -> Vec<f32> {
    let mut sm = Smoother::new(info.width, info.height, spacing, cfg.field.sigma_mm);
    let mut per_slice_ms = Vec::with_capacity(super::per_slice_capacity(info.slices));
    for msg in rx {
        let _span = tracing::debug_span!("smooth", k = msg.k).entered();
        let ts = Instant::now();
        let layers = sm.push(&msg.membership);
        // never waits: with intake's spares full (or intake gone) it is dropped
        let _ = spare.try_send(msg.membership);
        let ms = ts.elapsed().as_secs_f64() * 1e3;
        per_slice_ms.push(ms as f32);
        if let Some(m) = &live {
            m.busy(metrics::Stage::Smoothing, ms);
        }
        let out = FieldMsg::Slice {
            k: msg.k,
            arrival_ms: msg.arrival_ms,
            layers,
            levels: msg.levels,
        };
        if tx.send(out).is_err() {
            break;
        }
    }
    let total = sm.arrived();
    let _ = tx.send(FieldMsg::End {
        total,
        layers: sm.finish(),
    });
    per_slice_ms
}

/// The mesher stage: feeds the smoothed layers to the [`Mesher`] and sends
/// on what it emits (and each slice's arrival, for the latency); clears
/// `levels_wanted` once the structure is chosen.
fn run_mesher(
    info: &SeriesInfo,
    (spacing, cfg): (DVec3, &Config),
    (keep, levels_wanted): (bool, &AtomicBool),
    (rx, tx): (Receiver<FieldMsg>, Sender<SinkMsg>),
    live: Option<Arc<LiveMetrics>>,
) -> Mesher {
    let mut m = Mesher::receiving(info.width, info.height, spacing, cfg);
    m.select(
        cfg.input
            .seed
            .map(|s| info.frame.to_voxel(DVec3::from_array(s))),
        info.frame.clone(),
        info.threshold,
    );
    m.keep_rings(keep);
    m.reserve_slices(super::per_slice_capacity(info.slices));
    let mut out = Vec::new();
    for msg in rx {
        match msg {
            FieldMsg::Slice {
                k,
                arrival_ms,
                layers,
                levels,
            } => {
                let _span = tracing::debug_span!("track", k).entered();
                if tx.send(SinkMsg::Arrived { k, arrival_ms }).is_err() {
                    break;
                }
                let ts = Instant::now();
                m.push_layers(k + 1, (layers, levels), &mut out);
                levels_wanted.store(m.wants_levels(), Ordering::Relaxed);
                if let Some(live) = &live {
                    live.busy(metrics::Stage::Tracking, ts.elapsed().as_secs_f64() * 1e3);
                }
            }
            FieldMsg::End { total, layers } => m.finish_layers(total, layers, &mut out),
        }
        for o in out.drain(..) {
            if tx.send(SinkMsg::Out(o)).is_err() {
                break;
            }
        }
    }
    m
}

/// A joined run: the mesher's result and the sink's record.
struct Ran {
    result: MeshResult,
    sink: SinkState,
    intake_ms: f64,
    intake: IntakeStats,
    intake_error: Option<Error>,
    last_arrival_ms: f64,
}

/// The stages' results, or the error that explains an empty result best.
fn collect(joined: Joined, series_dir: &Path) -> Result<Ran> {
    let (intake_r, intake) = joined.intake?;
    let intake_ms = intake.busy_ms;
    let mesher = joined.mesher?;
    let sink = joined.sink??;
    let intake_error = intake_r.err();
    let result = match mesher.into_result() {
        Ok(r) => r,
        Err(e) => {
            // A bad slice explains an empty result better than "no lumen".
            return Err(intake_error.unwrap_or(match e {
                Error::Study(m) => Error::Study(format!("{}: {m}", series_dir.display())),
                other => other,
            }));
        }
    };
    let last_arrival_ms = sink.arrival_ms.iter().cloned().fold(0.0, f64::max);
    Ok(Ran {
        result,
        sink,
        intake_ms,
        intake,
        intake_error,
        last_arrival_ms,
    })
}

/// `mesh.vtk`, `mesh.stl` and `centerline.vtk`, from the first `rings`
/// lines of the ring log (the `--export` formats follow, apart: their
/// failure leaves these and the report written).
fn write_meshes(log_path: &Path, out_dir: &Path, rings: usize, cfg: &Config) -> Result<()> {
    let n = cfg.ring.nodes_per_ring;
    vtk::write_mesh_from_log(
        log_path,
        &out_dir.join("mesh.vtk"),
        &out_dir.join("mesh.stl"),
        rings,
        n,
    )?;
    vtk::write_centerline_vtk(&out_dir.join("centerline.vtk"), log_path, rings)
}

/// What the report says of the run besides what the stages gathered.
struct ReportContext<'a> {
    series_dir: &'a Path,
    /// The caller keeps the result (`RunOptions::keep_result`): its centre
    /// line is copied into the report, not moved.
    keep_result: bool,
    info: &'a SeriesInfo,
    cfg: &'a Config,
    mode: Mode,
    log_path: PathBuf,
    write_ms: f64,
    resumed: Option<report::ResumeEntry>,
    exports: Vec<ExportEntry>,
}

/// `report.json` of a joined run (its total and tail times set by the
/// caller). Per-slice series are moved into the report, not copied: the
/// end of a long study must not double them.
fn build_report(ctx: &ReportContext<'_>, ran: &mut Ran) -> Report {
    let (info, cfg, st) = (ctx.info, ctx.cfg, &mut ran.sink);
    let result = &mut ran.result;
    // Latency is this run's: of the rings it computed.
    let arrival: Vec<f64> = std::mem::take(&mut st.arrival_ms);
    let per_slice_ms = std::mem::take(&mut result.times.per_slice_ms);
    let slice_latency = st.summary.slice_latency(&arrival);
    let lat = report::latency_of(slice_latency.iter().flatten().copied().collect());
    let per_slice = report::StagePerSlice {
        window: report::latency_of(per_slice_ms.iter().map(|p| p.0 as f64).collect()),
        track: report::latency_of(per_slice_ms.iter().map(|p| p.1 as f64).collect()),
    };
    let frame = &info.frame;
    Report {
        version: env!("CARGO_PKG_VERSION"),
        series: ctx.series_dir.display().to_string(),
        mode: ctx.mode.name(),
        frame: frame.name.clone(),
        slices: arrival.len(),
        spacing_mm: info.spacing_mm,
        nodes_per_ring: cfg.ring.nodes_per_ring,
        ring_spacing_mm: cfg.snake.spacing_mm,
        smoothing_sigma_mm: cfg.field.sigma_mm,
        rings: report::LogRings {
            log: ctx.log_path.clone(),
            count: st.summary.count,
        },
        rings_cut_by_border: st.summary.cut_by_border,
        discarded: st
            .discarded
            .iter()
            .map(|d| DiscardEntry {
                center: frame.point(d.center).to_array(),
                reason: d.reason.clone(),
            })
            .collect(),
        gaps: std::mem::take(&mut st.summary.gaps),
        centerline_length_mm: crate::method::snake::length(&result.centerline),
        // mapped in place (the same layout: the allocation is reused), of
        // a copy where the caller keeps the result
        centerline: if ctx.keep_result {
            result.centerline.clone()
        } else {
            std::mem::take(&mut result.centerline)
        }
        .into_iter()
        .map(|p| frame.point(p).to_array())
        .collect(),
        // the narrowest ring of the clean part (the live status line's
        // running minimum may have been an end cap)
        minimum_area: report::MinimumArea::of_log(
            &ctx.log_path,
            st.summary.count,
            cfg.field.sigma_mm,
        )
        .ok()
        .flatten()
        .or(st.summary.minimum_area.take()),
        ended: result.ended.clone(),
        latency_ms: lat,
        arrival_stamp: match (ctx.mode, ran.intake.events) {
            (Mode::Batch, _) => "modification time",
            (Mode::Live, true) => "file-system events",
            (Mode::Live, false) => "polling",
        },
        writer_ms: (ctx.mode == Mode::Live)
            .then(|| report::latency_of(ran.intake.writer_ms.iter().flatten().copied().collect())),
        slice_writer_ms: std::mem::take(&mut ran.intake.writer_ms),
        lag_slices: st.summary.lag_slices,
        start_lag_slices: st.summary.start_lag_slices,
        steady_lag_slices: st.summary.steady_lag_slices,
        tracking: result.stats,
        selection: result.selection.clone(),
        export_error: None,
        viewer: None,
        seed: cfg.input.seed,
        stage_ms: StageTotals {
            intake_ms: ran.intake_ms,
            window_ms: result.times.window_ms,
            track_ms: result.times.track_ms,
            sink_ms: st.busy_ms,
            write_ms: ctx.write_ms,
        },
        stage_per_slice_ms: per_slice,
        slice_stage_ms: per_slice_ms,
        slice_latency_ms: slice_latency,
        slice_arrival_ms: arrival,
        cpu_ms: report::cpu_time_ms(),
        peak_rss_mib: report::peak_rss_mib(),
        total_ms: 0.0,
        tail_ms: 0.0,
        resumed: ctx.resumed.clone(),
        flow_estimate: st.estimate.dp_pa().map(|dp_pa| report::FlowEstimateEntry {
            flow_ml_s: st.estimate.flow_ml_s(),
            dp_pa,
            friction_pa: st.estimate.friction_pa,
            expansion_pa: st.estimate.expansion_pa,
        }),
        exports: ctx.exports.clone(),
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
