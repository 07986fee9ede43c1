//! The GVF snake from the band-centroid guess to convergence.
use criterion::{Criterion, criterion_group, criterion_main};
use lumenmesh::snake::{self, SnakeParams};
use lumenmesh::{gvf, lumen};

mod common;

fn bench(c: &mut Criterion) {
    let (study, cfg) = common::paper_size_urethra();
    let comps = lumen::components(&study.mask, 10);
    let tube = lumen::find_tube(comps, study.spacing_mm, cfg.snake.spacing_mm, 4).expect("tube");
    let field = lumen::lumen_field(
        &tube.component,
        &study.mask,
        study.spacing_mm,
        cfg.field.margin_mm,
        cfg.field.sigma_mm,
    );
    let g = gvf::compute(&field, &cfg.gvf);
    let start = snake::resample_uniform(
        &tube.guess_mm[2..tube.guess_mm.len() - 2],
        cfg.snake.spacing_mm,
    );
    let params = SnakeParams {
        l_des_mm: cfg.snake.spacing_mm,
        iterations: cfg.snake.iterations,
        tolerance_mm: cfg.snake.tolerance_mm,
        max_step_mm: cfg.snake.step_fraction * study.spacing_mm.min_element(),
        tangent_half_width: cfg.snake.tangent_half_width,
    };
    c.bench_function("snake_to_convergence", |b| {
        b.iter(|| snake::run(start.clone(), &g, &params, &|q| field.sample(q) >= 0.5))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
