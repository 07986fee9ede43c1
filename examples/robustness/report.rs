//! What is printed about a case: its table row, its per-ring figures, where
//! the tracking ran, the details of a failing case, the lumen field across
//! the wall, and what a case stopped at its time limit had emitted.

use std::fmt::Write as _;
use std::path::Path;

use glam::DVec3;
use lumenmesh::phantom::evaluate::Accuracy;
use lumenmesh::phantom::{TubeSample, TubeTruth, ellipse_signed_distance};
use lumenmesh::ring::Ring;
use lumenmesh::{Config, LumenField, MeshResult, SliceWindow, line_angle_deg};

use crate::cases::Case;
use crate::{CaseOut, config};

/// The header line of the table.
pub(crate) fn header() -> String {
    format!(
        "{:<40} {:>5} {:>4} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>5} {:>5} {:>5} {:>3} {:>4} {:>5}  fails",
        "case",
        "rings",
        "disc",
        "c_mean",
        "c_max",
        "w_mean",
        "w_p99",
        "a_med",
        "a_max",
        "ang50",
        "angmx",
        "cover",
        "csec",
        "narr",
        "x",
        "inw",
        "twist"
    )
}

/// The table line of a case: the figures of `evaluate` and the missed bounds.
pub(crate) fn row(name: &str, a: &Accuracy, narrowing: bool) -> String {
    let f = a.missed_bounds(narrowing);
    format!(
        "{:<40} {:>5} {:>4} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>5.2} {:>5.2} {:>5.3} {:>5.3} {:>5} {:>3} {:>4} {:>5.3}  {}",
        name,
        a.rings,
        a.discarded,
        a.center_mean_mm,
        a.center_max_mm,
        a.wall_mean_mm,
        a.wall_p99_mm,
        a.area_median_rel,
        a.area_max_rel,
        a.angle_median_deg,
        a.angle_max_deg,
        a.coverage,
        a.coverage_sectionable,
        if narrowing {
            format!("{:.2}", a.narrowest_offset_mm)
        } else {
            "-".into()
        },
        a.crossings,
        a.inward_quads,
        a.twist_ratio,
        if f.is_empty() {
            "ok".to_string()
        } else {
            f.join(",")
        }
    )
}

/// Per-ring figures as evaluate() computes them.
struct RingRow {
    index: usize,
    s: f64,
    evaluated: bool,
    c_err: f64,
    area: f64,
    true_area: f64,
    rel: f64,
    angle: f64,
    wall_max: f64,
    /// Signed (negative: inside the true lumen) distance of the worst node
    /// and its radial direction, world.
    wall_signed: f64,
    wall_dir: DVec3,
    inward: usize,
    /// Ring centre minus the true centre, world mm.
    offset: DVec3,
}

/// Every ring's figures, with the inward-facing quads of the band before it.
fn ring_rows(result: &MeshResult, truth: &TubeTruth) -> Vec<RingRow> {
    let (s0, s1) = truth.inside_s_mm;
    let n = result.mesh.nodes_per_ring;
    let mut inward = vec![0usize; result.rings.len()];
    let mesh = &result.mesh;
    for (qi, q) in mesh.quads.iter().enumerate() {
        let c: DVec3 = q.iter().map(|&k| mesh.vertices[k as usize]).sum::<DVec3>() / 4.0;
        let t = truth.samples[truth.nearest_index(c)];
        let radial = (c - t.pos) - t.tangent * (c - t.pos).dot(t.tangent);
        if mesh.quad_normal(q).dot(radial) <= 0.0 {
            // quad band qi / n joins rings (qi / n) and (qi / n + 1)
            inward[qi / n.max(1) + 1] += 1;
        }
    }
    result
        .rings
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let i = truth.nearest_index(r.center);
            let t = truth.samples[i];
            let l = truth.local_at(r.center, i);
            let true_area = truth.area_at(i);
            // the node farthest from the true wall: signed distance, direction
            let (wall_signed, wall_dir) = r
                .nodes
                .iter()
                .map(|v| {
                    let l = truth.local(*v);
                    let d = ellipse_signed_distance(l.u, l.v, l.sample.a_mm, l.sample.b_mm);
                    let radial = (l.sample.n1 * l.u + l.sample.n2 * l.v).normalize_or_zero();
                    (d, radial)
                })
                .fold((0.0f64, DVec3::ZERO), |acc, x| {
                    if x.0.abs() > acc.0.abs() { x } else { acc }
                });
            let wall_max = wall_signed.abs();
            RingRow {
                index: r.index,
                s: t.s_mm,
                evaluated: t.s_mm >= s0 + 2.0 && t.s_mm <= s1 - 2.0,
                c_err: (l.u * l.u + l.v * l.v).sqrt(),
                area: r.area_mm2,
                true_area,
                rel: (r.area_mm2 - true_area) / true_area,
                angle: line_angle_deg(r.plane.normal, t.tangent),
                wall_max,
                wall_signed,
                wall_dir,
                inward: inward[k],
                offset: r.center - t.pos - t.tangent * (r.center - t.pos).dot(t.tangent),
            }
        })
        .collect()
}

/// One ring's figures as a details line.
fn ring_line(r: &RingRow) -> String {
    format!(
        "    ring {:3} s {:6.1}{} c_err {:.3} ({:+.2},{:+.2},{:+.2}) area {:6.2} true {:6.2} ({:+.1}%) ang {:5.2} wall_max {:+.3} at ({:+.1},{:+.1},{:+.1}){}",
        r.index,
        r.s,
        if r.evaluated { " " } else { "*" },
        r.c_err,
        r.offset.x,
        r.offset.y,
        r.offset.z,
        r.area,
        r.true_area,
        100.0 * r.rel,
        r.angle,
        r.wall_signed,
        r.wall_dir.x,
        r.wall_dir.y,
        r.wall_dir.z,
        if r.inward > 0 {
            format!(" inward {}", r.inward)
        } else {
            String::new()
        }
    )
}

/// Where the tracking ran and why it stopped: the first and last centerline
/// nodes and the ring range (truth arc length s) against the part of the
/// tube whose sections fit in the volume, and `result.ended`. The flag is
/// set when the rings stop more than 2 mm short of that range at either end.
pub(crate) fn tracking(c: &Case, result: &MeshResult) -> (String, bool) {
    let truth = &c.truth;
    let s_of = |p: DVec3| truth.samples[truth.nearest_index(p)].s_mm;
    let (q0, q1) = truth.sectionable_s_mm;
    let cl = &result.centerline;
    let (n0, n1) = match (cl.first(), cl.last()) {
        (Some(a), Some(b)) => (s_of(*a), s_of(*b)),
        _ => (f64::NAN, f64::NAN),
    };
    let (r0, r1) = result
        .rings
        .iter()
        .map(|r| s_of(r.center))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
            (lo.min(s), hi.max(s))
        });
    // the tube runs either way along the truth: gaps to the nearer ends
    let (lo, hi) = (r0.min(r1), r0.max(r1));
    let (g0, g1) = ((lo - q0).max(0.0), (q1 - hi).max(0.0));
    let short = !(g0 <= 2.0 && g1 <= 2.0);
    // how far the tracker started from the true axis (another structure?)
    let off0 = cl.first().map_or(f64::NAN, |p| axis_offset(truth, *p));
    let line = format!(
        "nodes {:4} s {:6.1} → {:6.1} (first node {:.1} mm off the axis)  rings s [{:6.1}, {:6.1}] of sectionable [{:6.1}, {:6.1}]  short {:5.1} / {:5.1} mm  ended: {}",
        cl.len(),
        n0,
        n1,
        off0,
        r0,
        r1,
        q0,
        q1,
        g0,
        g1,
        result.ended
    );
    (line, short)
}

/// Distance of a point from the true axis, in its nearest section, mm.
pub(crate) fn axis_offset(truth: &TubeTruth, p: DVec3) -> f64 {
    let l = truth.local(p);
    (l.u * l.u + l.v * l.v).sqrt()
}

/// What a case that was stopped at its time limit had emitted: the rings in
/// its `rings.jsonl` (centre s, distance from the true axis, area vs true,
/// plane angle), for the table, the details and the tracking summary.
pub(crate) fn timed_out(c: &Case, dir: &Path, secs: f64) -> CaseOut {
    let truth = &c.truth;
    let text = std::fs::read_to_string(dir.join("out").join("rings.jsonl")).unwrap_or_default();
    let mut rows: Vec<(usize, f64, f64, f64, f64, f64, DVec3)> = Vec::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let vec3 = |key: &str| {
            let a = v[key].as_array()?;
            Some(DVec3::new(
                a.first()?.as_f64()?,
                a.get(1)?.as_f64()?,
                a.get(2)?.as_f64()?,
            ))
        };
        let (Some(center), Some(normal), Some(area)) =
            (vec3("center"), vec3("normal"), v["area_mm2"].as_f64())
        else {
            continue;
        };
        let i = truth.nearest_index(center);
        let t = truth.samples[i];
        let ang = line_angle_deg(normal, t.tangent);
        let index = v["index"].as_u64().unwrap_or(0) as usize;
        rows.push((
            index,
            t.s_mm,
            axis_offset(truth, center),
            area,
            truth.area_at(i),
            ang,
            center,
        ));
    }
    let off = rows.iter().filter(|r| r.2 > 3.0).count();
    let (lo, hi) = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
            (lo.min(r.1), hi.max(r.1))
        });
    let (q0, q1) = truth.sectionable_s_mm;
    let row = format!(
        "{:<40} TIMEOUT: killed after {secs:.0} s, still tracking; {} rings emitted ({} centred > 3 mm off the true axis)",
        c.name,
        rows.len(),
        off
    );
    let mut d = format!(
        "  {}: timeout (killed after {secs:.0} s)\n    {} rings emitted before it, s [{lo:.1}, {hi:.1}] of sectionable [{q0:.1}, {q1:.1}]; {off} centred > 3 mm off the true axis\n",
        c.name,
        rows.len()
    );
    let n = rows.len();
    for (k, r) in rows.iter().enumerate() {
        if k < 4 || k + 4 >= n {
            let _ = writeln!(
                d,
                "    ring {:3} at ({:.1},{:.1},{:.1}) s {:6.1} off axis {:6.2} area {:7.2} true {:6.2} ang {:5.1}",
                r.0, r.6.x, r.6.y, r.6.z, r.1, r.2, r.3, r.4, r.5
            );
        } else if k == 4 {
            let _ = writeln!(d, "    …");
        }
    }
    let track = format!(
        "rings {n:4} s [{lo:6.1}, {hi:6.1}] of sectionable [{q0:6.1}, {q1:6.1}]  ended: (none: killed after {secs:.0} s, still tracking)"
    );
    (row, d, Some((track, true)))
}

/// Where along the tube a failing case goes wrong: the covered range and the
/// tracking, the discarded sections, the worst rings by each missed bound,
/// the bad bands, and the centerline at both ends.
pub(crate) fn details(c: &Case, result: &MeshResult, a: &Accuracy, all_rings: bool) -> String {
    let truth = &c.truth;
    let mut o = String::new();
    let rows = ring_rows(result, truth);
    let fails = a.missed_bounds(c.narrowing);
    details_head(&mut o, c, result, &rows, &fails);
    discarded_lines(&mut o, truth, result);
    worst_rings(&mut o, &rows, &fails);
    if fails.contains(&"inward") {
        inward_line(&mut o, &rows);
    }
    if fails.contains(&"cross") {
        crossing_line(&mut o, result);
    }
    if fails.contains(&"twist") {
        twist_line(&mut o, result);
    }
    centerline_ends(&mut o, truth, &result.centerline);
    if all_rings {
        for r in &rows {
            let _ = writeln!(o, "{}", ring_line(r));
        }
    }
    o
}

/// The first details lines: the missed bounds, the inside and sectionable
/// ranges against the rings' range, and the tracking line.
fn details_head(o: &mut String, c: &Case, result: &MeshResult, rows: &[RingRow], fails: &[&str]) {
    let truth = &c.truth;
    let (i0, i1) = truth.inside_s_mm;
    let (q0, q1) = truth.sectionable_s_mm;
    let (r0, r1) = (
        rows.iter().map(|r| r.s).fold(f64::INFINITY, f64::min),
        rows.iter().map(|r| r.s).fold(f64::NEG_INFINITY, f64::max),
    );
    let _ = writeln!(
        o,
        "  {}: fails {}\n    inside s [{i0:.1}, {i1:.1}]  sectionable [{q0:.1}, {q1:.1}]  rings cover s [{r0:.1}, {r1:.1}]  ({} rings, {} centerline nodes; '*' = not evaluated, within 2 mm of an end)",
        c.name,
        fails.join(","),
        rows.len(),
        result.centerline.len()
    );
    let (track, _) = tracking(c, result);
    let _ = writeln!(
        o,
        "    tracking: {}  ({} snake iterations, {} GVF boxes)",
        track, result.stats.snake_iterations, result.stats.gvf_boxes
    );
}

/// The discarded sections by reason, with their arc lengths s.
fn discarded_lines(o: &mut String, truth: &TubeTruth, result: &MeshResult) {
    let mut by: Vec<(String, Vec<f64>)> = Vec::new();
    for d in &result.discarded {
        let s = truth.samples[truth.nearest_index(d.center)].s_mm;
        match by.iter_mut().find(|(r, _)| *r == d.reason) {
            Some((_, v)) => v.push(s),
            None => by.push((d.reason.clone(), vec![s])),
        }
    }
    for (reason, ss) in by {
        let list: Vec<String> = ss.iter().take(12).map(|s| format!("{s:.1}")).collect();
        let _ = writeln!(
            o,
            "    discarded {} × \"{reason}\" at s {}{}",
            ss.len(),
            list.join(" "),
            if ss.len() > 12 { " …" } else { "" }
        );
    }
}

/// The four worst rings by each kind of missed bound: centre, area, plane
/// angle (evaluated rings only) and wall distance (all rings).
fn worst_rings(o: &mut String, rows: &[RingRow], fails: &[&str]) {
    let mut worst = |label: &str, key: &dyn Fn(&RingRow) -> f64, only_eval: bool| {
        let mut v: Vec<&RingRow> = rows.iter().filter(|r| !only_eval || r.evaluated).collect();
        v.sort_by(|x, y| key(y).total_cmp(&key(x)));
        let _ = writeln!(o, "    worst by {label}:");
        for r in v.iter().take(4) {
            let _ = writeln!(o, "{}", ring_line(r));
        }
    };
    if fails.iter().any(|f| f.starts_with("c_")) {
        worst("centre error", &|r| r.c_err, true);
    }
    if fails.iter().any(|f| f.starts_with("a_")) {
        worst("relative area error", &|r| r.rel.abs(), true);
    }
    if fails.iter().any(|f| f.starts_with("ang")) {
        worst("plane angle", &|r| r.angle, true);
    }
    if fails.iter().any(|f| f.starts_with("w_")) {
        worst("worst wall distance", &|r| r.wall_max, false);
    }
}

/// The ring pairs joined by inward-facing quads.
fn inward_line(o: &mut String, rows: &[RingRow]) {
    let bad: Vec<String> = rows
        .iter()
        .filter(|r| r.inward > 0)
        .map(|r| {
            format!(
                "{}→{} ({} quads, s {:.1})",
                r.index - 1,
                r.index,
                r.inward,
                r.s
            )
        })
        .collect();
    let _ = writeln!(o, "    inward quads between rings: {}", bad.join(", "));
}

/// The consecutive ring pairs that cross.
fn crossing_line(o: &mut String, result: &MeshResult) {
    let mut bad = Vec::new();
    for w in result.rings.windows(2) {
        if lumenmesh::ring::check_crossing(&w[0].plane, &w[0].nodes, &w[1].plane, &w[1].nodes)
            .is_some()
        {
            bad.push(format!("{}→{}", w[0].index, w[1].index));
        }
    }
    let _ = writeln!(o, "    crossing ring pairs: {}", bad.join(", "));
}

/// The six bands whose mean connecting edge over centre spacing is farthest
/// from 1 (twisted bands).
fn twist_line(o: &mut String, result: &MeshResult) {
    // per band: mean connecting edge over centre spacing
    let mut bands: Vec<(f64, usize, f64)> = result
        .rings
        .windows(2)
        .map(|w| {
            let e = w[0]
                .nodes
                .iter()
                .zip(&w[1].nodes)
                .map(|(p, q)| (*p - *q).length())
                .sum::<f64>()
                / w[0].nodes.len() as f64;
            let sp = (w[1].center - w[0].center).length();
            (e / sp, w[1].index, sp)
        })
        .collect();
    bands.sort_by(|x, y| (y.0 - 1.0).abs().total_cmp(&(x.0 - 1.0).abs()));
    let list: Vec<String> = bands
        .iter()
        .take(6)
        .map(|(r, i, sp)| format!("{}→{} {:.2} (spacing {:.2})", i - 1, i, r, sp))
        .collect();
    let _ = writeln!(o, "    worst bands edge/spacing: {}", list.join(", "));
}

/// The four centerline nodes at each end (when there are at least four):
/// offset from the true axis, and the angle of the chord to the next node
/// vs the true tangent.
fn centerline_ends(o: &mut String, truth: &TubeTruth, cl: &[DVec3]) {
    if cl.len() < 4 {
        return;
    }
    let node = |k: usize| {
        let p = cl[k];
        let i = truth.nearest_index(p);
        let t = truth.samples[i];
        let q = p - t.pos;
        let off = q - t.tangent * q.dot(t.tangent);
        let nb = if k + 1 < cl.len() {
            cl[k + 1] - p
        } else {
            p - cl[k - 1]
        };
        let ang = line_angle_deg(nb.normalize(), t.tangent);
        format!(
            "s {:.1} off {:.2} ({:+.2},{:+.2},{:+.2}) chord {:.1}°",
            t.s_mm,
            off.length(),
            off.x,
            off.y,
            off.z,
            ang
        )
    };
    let n = cl.len();
    let first: Vec<String> = (0..4).map(node).collect();
    let last: Vec<String> = (n - 4..n).map(node).collect();
    let _ = writeln!(o, "    centerline start: {}", first.join(" | "));
    let _ = writeln!(o, "    centerline end:   {}", last.join(" | "));
}

/// `ROBUST_FIELD=1`: the smoothed lumen field the method works on, sampled
/// across the wall of the middle truth sample along ±n1 and ±n2, beside the
/// truth and the nearest ring — whether a wall error is already in the field
/// or comes from the contour stage.
pub(crate) fn field_profile(c: &Case, series: &Path, result: &MeshResult) -> String {
    let cfg = config();
    let mut o = String::new();
    let field = match membership_field(series, &cfg) {
        Ok(f) => f,
        Err(e) => return format!("    field: {e}\n"),
    };
    // NaN: outside the volume (every slice is final after `finish`)
    let value = |p: DVec3| field.value(p).unwrap_or(f64::NAN);
    let (s0, s1) = c.truth.inside_s_mm;
    let mid = 0.5 * (s0 + s1);
    let i = c
        .truth
        .samples
        .iter()
        .position(|t| t.s_mm >= mid)
        .unwrap_or(0);
    let t = c.truth.samples[i];
    let ring = result.rings.iter().min_by(|a, b| {
        (a.center - t.pos)
            .length()
            .total_cmp(&(b.center - t.pos).length())
    });
    let iso = cfg.contour.iso_level;
    let _ = writeln!(
        o,
        "    field across the wall at s {:.1} (centre {:.2},{:.2},{:.2}); iso {}:",
        t.s_mm, t.pos.x, t.pos.y, t.pos.z, iso
    );
    for (label, dir, r_true) in [
        ("+n1", t.n1, t.a_mm),
        ("-n1", -t.n1, t.a_mm),
        ("+n2", t.n2, t.b_mm),
        ("-n2", -t.n2, t.b_mm),
    ] {
        let cross = iso_crossing(&value, &t, dir, r_true, iso);
        let ring_r = ring.map_or(f64::NAN, |r| ring_reach(r, &t, dir));
        let vals: Vec<String> = [-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0]
            .iter()
            .map(|off| format!("{:.2}", value(t.pos + dir * (r_true + off))))
            .collect();
        let _ = writeln!(
            o,
            "      {label} ({:+.2},{:+.2},{:+.2}): true wall {:.2}  field iso at {:.2}  ring node at {:.2}   field at wall{{-1,-.5,-.25,0,+.25,+.5,+1}} = {}",
            dir.x,
            dir.y,
            dir.z,
            r_true,
            cross,
            ring_r,
            vals.join(" ")
        );
    }
    o
}

/// The field the tracker samples: every membership slice of the series,
/// decoded as intake decodes it, pushed into a slice window that holds them
/// all, finished.
fn membership_field(series: &Path, cfg: &Config) -> Result<SliceWindow, String> {
    let info = lumenmesh::SeriesInfo::open(series, &cfg.input).map_err(|e| e.to_string())?;
    let n = info.slices.unwrap_or_else(|| info.count_present());
    let mut field = SliceWindow::new(
        info.width,
        info.height,
        DVec3::from_array(info.spacing_mm),
        cfg.field.sigma_mm,
        n.max(cfg.stream.window_slices),
    );
    let mut membership = vec![0u8; info.width * info.height];
    for k in 0..n {
        info.read_slice(k, &mut membership)
            .map_err(|e| e.to_string())?;
        field.push(&membership);
    }
    field.finish();
    Ok(field)
}

/// Distance from the truth sample's centre along `dir` at which the field
/// first falls through the iso level (NaN: not within the true wall + 3 mm).
fn iso_crossing(
    value: &dyn Fn(DVec3) -> f64,
    t: &TubeSample,
    dir: DVec3,
    r_true: f64,
    iso: f64,
) -> f64 {
    let mut prev = value(t.pos);
    let mut d = 0.0;
    while d < r_true + 3.0 {
        d += 0.01;
        let v = value(t.pos + dir * d);
        if prev >= iso && v < iso {
            return d - 0.01 + 0.01 * (prev - iso) / (prev - v);
        }
        prev = v;
    }
    f64::NAN
}

/// The radial distance from the truth sample's axis of the ring node that
/// points most along `dir`.
fn ring_reach(ring: &Ring, t: &TubeSample, dir: DVec3) -> f64 {
    ring.nodes
        .iter()
        .map(|p| {
            let q = *p - t.pos;
            let radial = q - t.tangent * q.dot(t.tangent);
            (radial.normalize_or_zero().dot(dir), radial.length())
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map_or(f64::NAN, |x| x.1)
}
