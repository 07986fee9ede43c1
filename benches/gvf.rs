//! The slice window (smoothing as slices arrive) and the GVF on a box
//! around the lumen, cold and warm-started, on the paper-size urethra.
use criterion::{Criterion, criterion_group, criterion_main};
use lumenmesh::gvf;
use lumenmesh::window::SliceWindow;

mod common;

fn bench(c: &mut Criterion) {
    let (study, cfg) = common::paper_size_urethra();
    let [nx, ny, nz] = study.dims();
    let mut g = c.benchmark_group("gvf");
    g.sample_size(10);
    g.bench_function("window_push_151_slices", |b| {
        b.iter(|| {
            let mut w = SliceWindow::new(
                nx,
                ny,
                study.spacing_mm,
                cfg.field.sigma_mm,
                cfg.stream.window_slices,
            );
            for k in 0..nz {
                w.push(
                    study
                        .mask
                        .index_axis(ndarray::Axis(0), k)
                        .as_slice()
                        .expect("contiguous"),
                );
            }
            w.finish();
            w.finalized()
        })
    });
    let mut w = SliceWindow::new(
        nx,
        ny,
        study.spacing_mm,
        cfg.field.sigma_mm,
        cfg.stream.window_slices,
    );
    for k in 0..nz {
        w.push(
            study
                .mask
                .index_axis(ndarray::Axis(0), k)
                .as_slice()
                .expect("contiguous"),
        );
    }
    w.finish();
    let res = lumenmesh::mesher::mesh_study(&study, &cfg).expect("mesh");
    let q = res.centerline[20];
    let box_at = |q: glam::DVec3| {
        let half = 6.0;
        let lo = [0, 1, 2].map(|a| ((q[a] - half) / study.spacing_mm[a]).floor().max(0.0) as usize);
        let hi = [0, 1, 2].map(|a| ((q[a] + half) / study.spacing_mm[a]).ceil() as usize);
        w.extract_box(lo, hi).expect("final")
    };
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
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
