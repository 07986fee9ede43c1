//! The tracker's unit tests.

use glam::DVec3;

use crate::method::track::growth::end_tangent;

#[test]
fn end_tangent_follows_a_circle() {
    let radius_mm = 15.0;
    let points: Vec<DVec3> = (0..6)
        .map(|index| {
            let angle = index as f64 / radius_mm;
            DVec3::new(radius_mm * angle.cos(), radius_mm * angle.sin(), 0.0)
        })
        .collect();
    let tangent = end_tangent(&points).unwrap();
    let angle = 5.0 / radius_mm;
    let want = DVec3::new(-angle.sin(), angle.cos(), 0.0);
    assert!(
        tangent.angle_between(want).to_degrees() < 0.5,
        "{tangent} vs {want}"
    );
    let line: Vec<DVec3> = (0..4)
        .map(|index| DVec3::new(0.0, 0.0, index as f64))
        .collect();
    assert!((end_tangent(&line).unwrap() - DVec3::Z).length() < 1e-12);
}

/// A tube of radius 2.5 mm along z that bends over 80° towards +x (so its
/// end lies nearly along the slices: the last slices place node after
/// node, a burst), as membership slices of 64 × 64 pixels of 0.6 mm and
/// 1 mm slices.
fn bending_tube() -> (Vec<Vec<u8>>, DVec3) {
    let spacing = DVec3::new(0.6, 0.6, 1.0);
    let (n, slices) = (64usize, 56usize);
    let (start, bend_at_mm, bend_radius_mm) = (DVec3::new(12.0, 19.0, 0.0), 18.0, 14.0);
    let turn = 80f64.to_radians();
    let mut line = Vec::new();
    let mut s = 0.0;
    while s < 120.0 {
        let p = if s < bend_at_mm {
            start + DVec3::Z * s
        } else {
            let a = ((s - bend_at_mm) / bend_radius_mm).min(turn);
            let arc = DVec3::new(1.0 - a.cos(), 0.0, a.sin()) * bend_radius_mm;
            let past = (s - bend_at_mm - turn * bend_radius_mm).max(0.0);
            start + DVec3::Z * bend_at_mm + arc + DVec3::new(turn.sin(), 0.0, turn.cos()) * past
        };
        line.push(p);
        s += 0.1;
    }
    let slices = (0..slices)
        .map(|k| {
            let mut m = vec![0u8; n * n];
            for j in 0..n {
                for i in 0..n {
                    let p = DVec3::new(i as f64, j as f64, k as f64) * spacing;
                    let near = line.iter().any(|c| (*c - p).length_squared() < 2.5 * 2.5);
                    m[j * n + i] = if near {
                        crate::core::membership::FULL
                    } else {
                        0
                    };
                }
            }
            m
        })
        .collect();
    (slices, spacing)
}

/// The ring worker of the first burst fails (a panic, injected in its
/// sectioner after two contours): the placing thread makes the rings still to come
/// itself, from the chain as of the last ring back, and the outputs are
/// those of one worker.
#[test]
fn a_failing_ring_worker_leaves_the_outputs_of_one() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    use crate::core::config::Config;
    use crate::field::window::SliceWindow;
    use crate::method::track::{Output, Tracker};

    let (slices, spacing) = bending_tube();
    let failed = Arc::new(AtomicBool::new(false));
    let run = |workers: usize, fail: bool| {
        let mut cfg = Config::default();
        cfg.stream.ring_workers = workers;
        let mut win = SliceWindow::new(64, 64, spacing, cfg.field.sigma_mm, 64);
        let mut tracker = Tracker::new(&cfg, spacing);
        if fail {
            tracker.fail_burst_worker = Some((2, failed.clone()));
        }
        let mut out = Vec::new();
        for s in &slices {
            win.push(s);
            tracker.advance(&win, &mut out);
        }
        win.finish();
        tracker.advance(&win, &mut out);
        let rings: Vec<_> = out
            .iter()
            .map(|o| match o {
                Output::Ring(r) => format!("ring {} {:?} {}", r.index, r.nodes, r.area_mm2),
                Output::Discard(d) => format!("discard {:?} {}", d.center, d.reason),
                Output::Gap(g) => format!("gap {g:?}"),
            })
            .collect();
        (rings, tracker.stats.pipelined_nodes)
    };
    let (one, _) = run(1, false);
    let (two, pipelined) = run(2, true);
    assert!(
        failed.load(Ordering::Relaxed),
        "the injected fault never fired"
    );
    assert!(pipelined >= 3, "{pipelined} nodes placed beside the worker");
    assert!(one.len() > 20, "{} outputs", one.len());
    assert_eq!(one, two);
}
