//! The end of a study whose tube turns to lie along the slices (the
//! curved preset, 512 × 512 × 100 at 0.6 × 0.6 × 1.0 mm, as `hil/`'s
//! `burst_50`): the time from the last slice's arrival to the last ring,
//! which is that slice's latency in a live run. Every node left is placed
//! then, one after the other; with `stream.ring_workers` 2 their rings are
//! contoured and emitted beside them on a second worker. In memory, one
//! thread feeding the window (no intake or smoothing thread).
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use lumenmesh::phantom::{self, PhantomSpec, Preset};
use lumenmesh::{Config, Dtype, Output, SliceWindow, Study, Tracker};

fn curved_512() -> (Study, Config) {
    let mut spec = PhantomSpec::new(Preset::Curved);
    spec.width = 512;
    spec.height = 512;
    spec.slices = 100;
    spec.spacing_mm = [0.6, 0.6, 1.0];
    spec.dtype = Dtype::I16;
    let cfg = Config::default();
    let (study, _) = phantom::study(&spec, &cfg.input);
    (study, cfg)
}

fn slice(study: &Study, k: usize) -> &[u8] {
    study
        .mask
        .index_axis(ndarray::Axis(0), k)
        .to_slice()
        .expect("contiguous")
}

/// The window and tracker after every slice but the last.
fn all_but_last(study: &Study, cfg: &Config) -> (SliceWindow, Tracker) {
    let [nx, ny, nz] = study.dims();
    let mut w = SliceWindow::new(
        nx,
        ny,
        study.spacing_mm,
        cfg.field.sigma_mm,
        cfg.stream.window_slices,
    );
    let mut t = Tracker::new(cfg, study.spacing_mm);
    let mut out = Vec::new();
    for k in 0..nz - 1 {
        w.push(slice(study, k));
        t.advance(&w, &mut out);
    }
    (w, t)
}

/// The last slice and the end: returns the rings they made.
#[inline(never)]
fn last_slice(study: &Study, w: &mut SliceWindow, t: &mut Tracker) -> usize {
    let nz = study.dims()[2];
    let mut out = Vec::new();
    w.push(slice(study, nz - 1));
    t.advance(w, &mut out);
    w.finish();
    t.advance(w, &mut out);
    out.iter().filter(|o| matches!(o, Output::Ring(_))).count()
}

fn bench(c: &mut Criterion) {
    let (study, cfg) = curved_512();
    let mut g = c.benchmark_group("burst");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(4));
    for workers in [1, 2] {
        let mut cfg = cfg.clone();
        cfg.stream.ring_workers = workers;
        g.bench_function(format!("curved_512_last_slice_{workers}_workers"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let (mut w, mut t) = all_but_last(&study, &cfg);
                    let t0 = Instant::now();
                    let rings = last_slice(&study, &mut w, &mut t);
                    total += t0.elapsed();
                    assert!(rings > 20, "the last slice made {rings} rings");
                }
                total
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
