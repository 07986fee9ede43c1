//! One cross-section: plane sampling, region growing, alpha shape,
//! resampling and bias correction, at nodes along the urethra phantom.
use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec3;
use lumenmesh::lumen;
use lumenmesh::mesher::Sectioner;
use lumenmesh::section::Plane;
use lumenmesh::snake;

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
    let nodes = snake::resample_uniform(
        &tube.guess_mm[2..tube.guess_mm.len() - 2],
        cfg.snake.spacing_mm,
    );
    let t = snake::tangents(&nodes, 2);
    let frames = snake::rotation_minimising_frame(&nodes, &t);
    let planes: Vec<Plane> = (0..nodes.len())
        .map(|i| Plane {
            origin: nodes[i],
            normal: t[i],
            e1: frames[i].0,
            e2: frames[i].1,
        })
        .collect();
    let mut sect = Sectioner::new(&cfg, study.spacing_mm);
    let mut k = 0;
    c.bench_function("section_contour", |b| {
        b.iter(|| {
            k = (k + 1) % planes.len();
            sect.contour(&field, &planes[k])
                .map(|c| c.area_mm2)
                .unwrap_or(0.0)
        })
    });
    let _ = DVec3::ZERO;
}

criterion_group!(benches, bench);
criterion_main!(benches);
