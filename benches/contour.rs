//! One cross-section at nodes along the urethra phantom: the full contour
//! (region growing, alpha shape, resampling, bias correction) and the cheap
//! centroid used to centre nodes.
use criterion::{Criterion, criterion_group, criterion_main};
use lumenmesh::Plane;
use lumenmesh::Sectioner;
use lumenmesh::snake;

mod common;

fn bench(c: &mut Criterion) {
    let (study, cfg) = common::paper_size_urethra();
    let w = common::window_of(&study, &cfg, 400);
    let res = lumenmesh::mesh_study(&study, &cfg).expect("mesh");
    let nodes = res.centerline;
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
            sect.contour(&w, &planes[k])
                .map(|c| c.area_mm2)
                .unwrap_or(0.0)
        })
    });
    c.bench_function("section_centroid", |b| {
        b.iter(|| {
            k = (k + 1) % planes.len();
            sect.centroid(&w, &planes[k], 0.0)
                .map(|c| c.1)
                .unwrap_or(0.0)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
