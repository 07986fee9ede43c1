//! Decoding one 512 × 512 i16 CT slice into lumen membership: by integer
//! arithmetic (`Decoder::decode`) against the 65,536-entry table
//! (`Decoder::decode_by_table`), on the urethra and pelvis phantoms.
use criterion::{Criterion, criterion_group, criterion_main};
use lumenmesh::phantom::{self, PhantomSpec, Preset, TubeTruth};
use lumenmesh::{Config, Decoder, Dtype};

fn slice_bytes(preset: Preset, k: usize) -> (Vec<u8>, Decoder) {
    let mut spec = PhantomSpec::new(preset);
    spec.width = 512;
    spec.height = 512;
    spec.dtype = Dtype::I16;
    let truth = TubeTruth::new(&spec);
    let (mut vals, mut bytes) = (Vec::new(), Vec::new());
    phantom::render_slice(&spec, &truth, k, &mut vals);
    phantom::encode(&spec, &vals, &mut bytes);
    let ramp_width = Config::default().input.ramp_width;
    let d = Decoder::new(Dtype::I16, phantom::threshold(&spec), ramp_width);
    assert!(d.by_arithmetic(), "{preset:?}: the table serves");
    (bytes, d)
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("decode");
    for (name, preset, k) in [
        ("urethra", Preset::Urethra, 60),
        ("pelvis", Preset::Pelvis, 40),
    ] {
        let (bytes, d) = slice_bytes(preset, k);
        let mut out = vec![0u8; bytes.len() / 2];
        g.bench_function(format!("{name}_512_i16_arithmetic"), |b| {
            b.iter(|| d.decode(&bytes, &mut out))
        });
        g.bench_function(format!("{name}_512_i16_table"), |b| {
            b.iter(|| d.decode_by_table(&bytes, &mut out))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
