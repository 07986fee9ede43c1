//! Ring alignment (brute force over all N shifts), intersection checks and
//! the caliper widths: the per-ring work of the ring chain.
use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec3;
use lumenmesh::Plane;
use lumenmesh::ring;

fn circle(n: usize, z: f64, phase: f64) -> Vec<DVec3> {
    (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64 + phase;
            DVec3::new(3.0 * a.cos(), 3.0 * a.sin(), z)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let prev = circle(100, 0.0, 0.0);
    let cur = circle(100, 1.0, 1.3);
    c.bench_function("align_100_nodes", |b| {
        b.iter(|| {
            let mut r = cur.clone();
            ring::align(&prev, &mut r);
            r
        })
    });
    let p0 = Plane {
        origin: DVec3::ZERO,
        normal: DVec3::Z,
        e1: DVec3::X,
        e2: DVec3::Y,
    };
    let p1 = Plane {
        origin: DVec3::Z,
        ..p0
    };
    c.bench_function("crossing_check_100_nodes", |b| {
        b.iter(|| ring::check_crossing(&p0, &prev, &p1, &cur))
    });
    let flat: Vec<[f64; 2]> = cur.iter().map(|p| [p.x, p.y]).collect();
    // as the sectioner measures them: the directions worked out once
    let calipers = lumenmesh::contour::Calipers::default();
    c.bench_function("caliper_100_nodes", |b| {
        b.iter(|| calipers.widths_mm(&flat))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
