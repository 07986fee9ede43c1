//! The slice window (smoothing as slices arrive, a box read out of it) and
//! the GVF on a box around the lumen, cold and warm-started, on the
//! paper-size urethra.
use criterion::{Criterion, criterion_group, criterion_main};
use lumenmesh::gvf;

mod common;

fn bench(c: &mut Criterion) {
    let (study, cfg) = common::paper_size_urethra();
    let mut g = c.benchmark_group("gvf");
    g.sample_size(10);
    g.bench_function("window_push_151_slices", |b| {
        b.iter(|| common::window_of(&study, &cfg, cfg.stream.window_slices).finalized())
    });
    let w = common::window_of(&study, &cfg, 400);
    let res = lumenmesh::mesh_study(&study, &cfg).expect("mesh");
    let box_at = |q: glam::DVec3| common::box_around(&w, q, 6.0);
    let q = res.centerline[20];
    let b0 = box_at(q);
    let b1 = box_at(res.centerline[21]);
    let cold = gvf::compute_from(
        &b0,
        &cfg.gvf,
        cfg.gvf.iterations,
        None,
        Some(cfg.field.sigma_mm),
    );
    g.bench_function("gvf_box_cold", |b| {
        b.iter(|| {
            gvf::compute_from(
                &b1,
                &cfg.gvf,
                cfg.gvf.iterations,
                None,
                Some(cfg.field.sigma_mm),
            )
        })
    });
    g.bench_function("gvf_box_warm", |b| {
        b.iter(|| {
            gvf::compute_from(
                &b1,
                &cfg.gvf,
                cfg.gvf.warm_iterations,
                Some(&cold),
                Some(cfg.field.sigma_mm),
            )
        })
    });
    // the box as the tracker takes it from the window (the tiled slices)
    g.bench_function("window_extract_box", |b| {
        b.iter(|| box_at(res.centerline[21]))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
