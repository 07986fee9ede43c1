//! GVF over the region of interest of the paper-size urethra phantom.
use criterion::{Criterion, criterion_group, criterion_main};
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
    let mut g = c.benchmark_group("gvf");
    g.sample_size(10);
    g.bench_function("lumen_components_and_tube", |b| {
        b.iter(|| {
            let comps = lumen::components(&study.mask, 10);
            lumen::find_tube(comps, study.spacing_mm, cfg.snake.spacing_mm, 4)
        })
    });
    g.bench_function("lumen_field", |b| {
        b.iter(|| {
            lumen::lumen_field(
                &tube.component,
                &study.mask,
                study.spacing_mm,
                cfg.field.margin_mm,
                cfg.field.sigma_mm,
            )
        })
    });
    g.bench_function("gvf_60_iterations", |b| {
        b.iter(|| gvf::compute(&field, &cfg.gvf))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
