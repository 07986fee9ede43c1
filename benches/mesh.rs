//! The whole method on the paper-size urethra phantom (in memory: no file
//! I/O), the figure to compare with the paper's "under 2 minutes".
use criterion::{Criterion, criterion_group, criterion_main};

mod common;

fn bench(c: &mut Criterion) {
    let (study, cfg) = common::paper_size_urethra();
    let mut g = c.benchmark_group("mesh");
    g.sample_size(10);
    g.bench_function("urethra_286x286x151", |b| {
        b.iter(|| lumenmesh::mesh_study(&study, &cfg).expect("mesh"))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
