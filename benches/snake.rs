//! One node of the growing GVF snake settling from 1 mm off the axis.
use criterion::{Criterion, criterion_group, criterion_main};
use lumenmesh::gvf;
use lumenmesh::snake::{self, Settling};
use lumenmesh::{LumenField, NotReady};

mod common;

fn bench(c: &mut Criterion) {
    let (study, cfg) = common::paper_size_urethra();
    let w = common::window_of(&study, &cfg, 400);
    let res = lumenmesh::mesh_study(&study, &cfg).expect("mesh");
    let (p, t) = (
        res.centerline[20],
        (res.centerline[21] - res.centerline[19]).normalize(),
    );
    let g = gvf::compute(&common::box_around(&w, p, 6.0), &cfg.gvf);
    let params = Settling {
        l_des_mm: cfg.snake.spacing_mm,
        iterations: cfg.snake.iterations,
        tolerance_mm: cfg.snake.tolerance_mm,
        max_step_mm: cfg.snake.step_fraction * study.spacing_mm.min_element(),
    };
    let start = p + lumenmesh::any_perpendicular(t);
    c.bench_function("settle_one_node", |b| {
        b.iter(|| {
            let mut inside =
                |q: glam::DVec3| -> Result<bool, NotReady> { w.value(q).map(|v| v >= 0.5) };
            snake::settle(start, t, &g, &params, &mut inside)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
