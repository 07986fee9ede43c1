//! The replay of one case with the slice window and `Tracker` alone, as the
//! mesher drives them: what a case without a mesh reports, and the
//! `ROBUST_TRACE=1` trace of the tracker's state after each slice.

use std::fmt::Write as _;
use std::path::Path;

use glam::DVec3;
use lumenmesh::phantom::TubeTruth;
use lumenmesh::{Output, SliceWindow, Tracker};

use crate::cases::Case;
use crate::config;
use crate::report::axis_offset;

/// `ROBUST_TRACE=1`: the tracker's state after each slice of a replay, on
/// stderr as it goes (a case that never ends shows where it loops).
fn trace_line(c: &Case, k: usize, tracker: &Tracker, out: &[Output], seen: usize) {
    let nodes = tracker.nodes();
    let (rings, discards) = out.iter().fold((0, 0), |(r, d), o| match o {
        Output::Ring(_) => (r + 1, d),
        Output::Discard(_) => (r, d + 1),
        Output::Gap(_) => (r, d),
    });
    let last = nodes.last().map_or(String::from("-"), |p| {
        format!(
            "({:.2},{:.2},{:.2}) s {:.1} off axis {:.2}",
            p.x,
            p.y,
            p.z,
            c.truth.samples[c.truth.nearest_index(*p)].s_mm,
            axis_offset(&c.truth, *p)
        )
    });
    eprintln!(
        "  trace after slice {k}: {} nodes, last {last}; {rings} rings, {discards} discards; ended: {}",
        nodes.len(),
        tracker.why_ended().unwrap_or("-")
    );
    let s_of = |p: DVec3| c.truth.samples[c.truth.nearest_index(p)].s_mm;
    for o in &out[seen.min(out.len())..] {
        match o {
            Output::Ring(r) => eprintln!(
                "    ring {} at ({:.1},{:.1},{:.1}) s {:.1}, area {:.2}",
                r.index,
                r.center.x,
                r.center.y,
                r.center.z,
                s_of(r.center),
                r.area_mm2
            ),
            Output::Discard(x) => eprintln!(
                "    discard at ({:.1},{:.1},{:.1}) s {:.1}: {}",
                x.center.x,
                x.center.y,
                x.center.z,
                s_of(x.center),
                x.reason
            ),
            Output::Gap(g) => {
                eprintln!("    gap from s {:.1} to s {:.1}", s_of(g.from), s_of(g.to))
            }
        }
    }
}

/// A case whose run gave no mesh, replayed with the tracker alone (the
/// slice window and `Tracker` driven slice by slice, as the mesher does):
/// where its nodes went, what each section gave, and why it stopped.
pub(crate) fn replay(c: &Case, series: &Path) -> (String, Option<(String, bool)>) {
    let (tracker, out) = match run_tracker(c, series) {
        Ok(x) => x,
        Err(e) => return (format!("    replay: {e}\n"), None),
    };
    let truth = &c.truth;
    let nodes = tracker.nodes();
    let why = tracker.why_ended().unwrap_or("(still tracking)");
    let mut d = String::new();
    let _ = writeln!(d, "    replay: {} nodes, ended: {why}", nodes.len());
    node_lines(&mut d, truth, nodes);
    output_lines(&mut d, truth, &out);
    (d, Some((replay_tracking(truth, nodes, why), true)))
}

/// Drives the slice window and the tracker over every slice of the series,
/// then finishes the window: the tracker and everything it emitted.
fn run_tracker(c: &Case, series: &Path) -> Result<(Tracker, Vec<Output>), String> {
    let trace = std::env::var("ROBUST_TRACE").is_ok();
    let cfg = config();
    let info = lumenmesh::SeriesInfo::open(series, &cfg.input).map_err(|e| e.to_string())?;
    let n = info.slices.unwrap_or_else(|| info.count_present());
    let sp = DVec3::from_array(info.spacing_mm);
    let mut win = SliceWindow::new(
        info.width,
        info.height,
        sp,
        cfg.field.sigma_mm,
        cfg.stream.window_slices,
    );
    let mut tracker = Tracker::new(&cfg, sp);
    let mut out = Vec::new();
    let mut membership = vec![0u8; info.width * info.height];
    for k in 0..n {
        info.read_slice(k, &mut membership)
            .map_err(|e| e.to_string())?;
        let seen = out.len();
        win.push(&membership);
        tracker.advance(&win, &mut out);
        if trace {
            trace_line(c, k, &tracker, &out, seen);
        }
    }
    let seen = out.len();
    win.finish();
    tracker.advance(&win, &mut out);
    if trace {
        trace_line(c, n, &tracker, &out, seen);
    }
    Ok((tracker, out))
}

/// The first twelve tracker nodes: position, arc length s, axis offset.
fn node_lines(d: &mut String, truth: &TubeTruth, nodes: &[DVec3]) {
    let s_of = |p: DVec3| truth.samples[truth.nearest_index(p)].s_mm;
    for (k, p) in nodes.iter().enumerate() {
        let _ = writeln!(
            d,
            "      node {k:2} at ({:.2},{:.2},{:.2}) s {:6.1} off axis {:.2}",
            p.x,
            p.y,
            p.z,
            s_of(*p),
            axis_offset(truth, *p)
        );
        if k == 11 && nodes.len() > 12 {
            let _ = writeln!(d, "      …");
            break;
        }
    }
}

/// What each section gave: rings, discards and gaps, at their arc length s.
fn output_lines(d: &mut String, truth: &TubeTruth, out: &[Output]) {
    let s_of = |p: DVec3| truth.samples[truth.nearest_index(p)].s_mm;
    for o in out {
        match o {
            Output::Ring(r) => {
                let _ = writeln!(
                    d,
                    "      ring {} at s {:.1}, area {:.2}",
                    r.index,
                    s_of(r.center),
                    r.area_mm2
                );
            }
            Output::Discard(x) => {
                let _ = writeln!(d, "      discard at s {:.1}: {}", s_of(x.center), x.reason);
            }
            Output::Gap(g) => {
                let _ = writeln!(
                    d,
                    "      gap from s {:.1} to s {:.1}",
                    s_of(g.from),
                    s_of(g.to)
                );
            }
        }
    }
}

/// The tracking line of a replayed case: where its nodes ran against the
/// sectionable part of the tube, and why it stopped.
fn replay_tracking(truth: &TubeTruth, nodes: &[DVec3], why: &str) -> String {
    let s_of = |p: DVec3| truth.samples[truth.nearest_index(p)].s_mm;
    let (q0, q1) = truth.sectionable_s_mm;
    let (n0, n1) = match (nodes.first(), nodes.last()) {
        (Some(a), Some(b)) => (s_of(*a), s_of(*b)),
        _ => (f64::NAN, f64::NAN),
    };
    let off0 = nodes.first().map_or(f64::NAN, |p| axis_offset(truth, *p));
    format!(
        "nodes {:4} s {n0:6.1} → {n1:6.1} (first node {off0:.1} mm off the axis)  no mesh; sectionable [{q0:6.1}, {q1:6.1}]  ended: {why}",
        nodes.len()
    )
}
