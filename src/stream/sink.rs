//! The sink thread: appends each ring to the ring log as it comes (in the
//! input's frame, flushed per ring), checks the rings a resumed run
//! recomputes against the log, gathers the report's figures as rings pass,
//! and prints the live status line.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use crossbeam_channel::Receiver;

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::flow::estimate::RunningEstimate;
use crate::mesh::ringlog::{RingLine, nodes_crc};
use crate::method::ring::Ring;
use crate::method::sectioner::Discard;
use crate::method::track::{Gap, Output};
use crate::stream::report::{self, RingSummary};
use crate::stream::ringlog::{Recovered, RingLog};

/// From the mesher to the sink.
pub(crate) enum SinkMsg {
    Arrived { k: usize, arrival_ms: f64 },
    Out(Output),
}

/// The sink's record of the run: a summary per ring (the rings themselves
/// are in the log; kept in memory only when asked).
pub(crate) struct SinkState {
    pub summary: RingSummary,
    pub rings: Vec<Ring>,
    pub discarded: Vec<Discard>,
    pub arrival_ms: Vec<f64>,
    pub busy_ms: f64,
    /// Recovered rings that the resumed run recomputed and found equal.
    pub verified: usize,
    /// The 1-D pressure-drop estimate over the rings so far.
    pub estimate: RunningEstimate,
}

/// Latency samples the live status line summarises (the last few hundred).
const STATUS_SAMPLES: usize = 512;

/// How often the live status line is redrawn at most, ms.
const STATUS_PERIOD_MS: u64 = 250;

/// How often the OpenIGTLink status text is refreshed at most, ms (the
/// snapshots go out at most `viewer.max_hz` times a second; the last one
/// carries the final text).
const VIEWER_STATUS_PERIOD_MS: u64 = 100;

/// What the sink needs besides its channel and the log.
pub(crate) struct SinkSetup<'a> {
    /// Rings already in the log (`--resume`).
    pub recovered: &'a Recovered,
    /// The frame every written point is in.
    pub frame: &'a WorldFrame,
    pub sz_mm: f64,
    /// Room to reserve for the per-slice series
    /// ([`crate::stream::per_slice_capacity`]).
    pub per_slice: usize,
    pub t0: Instant,
    /// Print the live status line.
    pub status: bool,
    /// Keep every ring (voxel frame) for the caller.
    pub keep: bool,
    /// The 1-D estimate to update as rings pass (no ring yet).
    pub estimate: RunningEstimate,
    /// The live figures to update (`--metrics`).
    pub metrics: Option<std::sync::Arc<crate::stream::metrics::LiveMetrics>>,
    /// The OpenIGTLink server to hand each ring to (`--igtl`).
    pub igtl: Option<&'a crate::stream::igtl::IgtlServer>,
}

/// The live status line: slices in, rings out, lag and recent latency.
struct StatusLine {
    last: Instant,
    printed: bool,
    /// Slices up to this one have finalised every ring they could.
    last_final: usize,
    recent_ms: VecDeque<f64>,
}

impl StatusLine {
    fn new() -> Self {
        StatusLine {
            last: Instant::now(),
            printed: false,
            last_final: 0,
            recent_ms: VecDeque::with_capacity(STATUS_SAMPLES),
        }
    }

    fn add_latency(&mut self, ms: f64) {
        if self.recent_ms.len() == STATUS_SAMPLES {
            self.recent_ms.pop_front();
        }
        self.recent_ms.push_back(ms);
    }

    /// What the status says now: slices in, rings out, lag, latency, the
    /// narrowest ring so far.
    fn text(&self, st: &SinkState) -> String {
        let lat = report::latency_of(self.recent_ms.iter().copied().collect());
        let lag = st.arrival_ms.len().saturating_sub(self.last_final);
        let narrowest = st.summary.minimum_area.as_ref().map_or(String::new(), |m| {
            format!(
                "; narrowest ring {} ({:.2} mm², {:.1} mm along)",
                m.ring, m.area_mm2, m.arc_length_mm
            )
        });
        format!(
            "slices in {}, rings out {}, lag {} slices, latency p50 {:.1} ms, p99 {:.1} ms{narrowest}",
            st.arrival_ms.len(),
            st.summary.count,
            lag,
            lat.p50,
            lat.p99
        )
    }

    /// Redraws the line if it is due.
    fn show(&mut self, st: &SinkState) {
        if self.last.elapsed() <= Duration::from_millis(STATUS_PERIOD_MS) {
            return;
        }
        self.last = Instant::now();
        self.printed = true;
        let lat = report::latency_of(self.recent_ms.iter().copied().collect());
        let lag = st.arrival_ms.len().saturating_sub(self.last_final);
        let dp = st.estimate.dp_pa().map_or(String::new(), |dp| {
            format!("  Δp({} ml/s) ≈ {dp:.0} Pa", st.estimate.flow_ml_s())
        });
        eprint!(
            "\rlumenmesh: slices in {:5}  rings out {:5}  lag {:3} slices  latency p50 {:6.1} ms  p99 {:6.1} ms{dp} ",
            st.arrival_ms.len(),
            st.summary.count,
            lag,
            lat.p50,
            lat.p99
        );
    }
}

/// The sink loop, until the mesher's sender drops.
///
/// # Errors
/// The log cannot be written; a resumed run computes a ring that differs
/// from the logged one (the log is of another series or config).
pub(crate) fn run_sink(
    rx: Receiver<SinkMsg>,
    log: &mut RingLog,
    setup: SinkSetup<'_>,
) -> Result<SinkState> {
    let mut st = SinkState {
        summary: RingSummary::new(setup.sz_mm, setup.frame, setup.per_slice),
        rings: Vec::new(),
        discarded: Vec::new(),
        arrival_ms: Vec::with_capacity(setup.per_slice),
        busy_ms: 0.0,
        verified: 0,
        estimate: setup.estimate.clone(),
    };
    let mut line = StatusLine::new();
    let m = setup.metrics.clone();
    // the slice whose rings are coming out, and its last ring's emission:
    // its latency is final once a later slice's ring comes (or at the end)
    let mut open_slice: Option<(usize, f64)> = None;
    let mut viewer_due = Instant::now();
    for msg in rx {
        match msg {
            SinkMsg::Arrived { k, arrival_ms } => {
                if st.arrival_ms.len() <= k {
                    st.arrival_ms.resize(k + 1, f64::NAN);
                }
                st.arrival_ms[k] = arrival_ms;
                if let Some(m) = &m {
                    m.slice_arrived();
                    m.lag(st.arrival_ms.len().saturating_sub(line.last_final));
                }
            }
            SinkMsg::Out(Output::Ring(r)) => {
                let (k, arc_mm, area_mm2) = (r.finalized_by_slice, r.arc_length_mm, r.area_mm2);
                let busy = st.busy_ms;
                let emitted_ms = on_ring(r, log, &setup, &mut st, &mut line)?;
                if let Some(m) = &m {
                    m.ring_out(arc_mm, area_mm2);
                    m.busy(crate::stream::metrics::Stage::Sink, st.busy_ms - busy);
                    if let Some((j, e)) = open_slice.filter(|(j, _)| *j != k)
                        && let Some(a) = st.arrival_ms.get(j)
                    {
                        m.slice_latency(j, e - a);
                    }
                    open_slice = Some((k, emitted_ms));
                }
            }
            SinkMsg::Out(Output::Discard(d)) => {
                if let Some(m) = &m {
                    m.discarded();
                }
                st.discarded.push(d);
            }
            SinkMsg::Out(Output::Gap(g)) => on_gap(g, setup.frame, &mut st),
        }
        if setup.status {
            line.show(&st);
        }
        if let Some(igtl) = setup.igtl
            && viewer_due.elapsed() >= Duration::from_millis(VIEWER_STATUS_PERIOD_MS)
        {
            viewer_due = Instant::now();
            igtl.set_status(line.text(&st));
        }
    }
    if let Some(igtl) = setup.igtl {
        igtl.set_status(line.text(&st));
    }
    if let (Some(m), Some((j, e))) = (&m, open_slice)
        && let Some(a) = st.arrival_ms.get(j)
    {
        m.slice_latency(j, e - a);
    }
    if setup.status && line.printed {
        eprintln!();
    }
    Ok(st)
}

/// One ring: stamped, logged (or, resuming, checked against the log) and
/// summarised.
fn on_ring(
    mut r: Ring,
    log: &mut RingLog,
    setup: &SinkSetup<'_>,
    st: &mut SinkState,
    status: &mut StatusLine,
) -> Result<f64> {
    let _span = tracing::debug_span!("sink", ring = r.index).entered();
    let ts = Instant::now();
    r.emitted_ms = setup.t0.elapsed().as_secs_f64() * 1e3;
    // The log, the report and every mesh file are in the input's frame;
    // `keep` holds the method's own (voxel) frame.
    let mut line = RingLine::new(&r.in_frame(setup.frame));
    // the 1-D estimate up to this ring goes into its log line
    st.estimate.add(&line.ring);
    line.ring.estimate_dp_pa = st.estimate.dp_pa();
    match setup.recovered.node_crcs.get(r.index) {
        // Resuming: the log has this ring already; it must be the one this
        // run computes, or the log belongs to another series or config.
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
    if let Some(igtl) = setup.igtl {
        igtl.add_ring(&line.nodes, line.ring.center, line.ring.area_mm2);
    }
    st.busy_ms += ts.elapsed().as_secs_f64() * 1e3;
    if let Some(a) = st.arrival_ms.get(r.finalized_by_slice) {
        status.add_latency(r.emitted_ms - a);
    }
    st.summary.add(&line.ring, true);
    status.last_final = r.finalized_by_slice + 1;
    let emitted_ms = r.emitted_ms;
    if setup.keep {
        st.rings.push(r);
    }
    Ok(emitted_ms)
}

/// A gap in the lumen: logged and summarised in the output frame.
fn on_gap(g: Gap, frame: &WorldFrame, st: &mut SinkState) {
    tracing::info!(
        "gap: no lumen for {:.1} mm after {:.1} mm",
        g.to_arc_mm - g.from_arc_mm,
        g.from_arc_mm
    );
    st.summary.add_gap(&Gap {
        from: frame.point(g.from),
        to: frame.point(g.to),
        ..g
    })
}
