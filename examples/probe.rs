//! Meshes one phantom and prints every ring's errors against the truth:
//! `cargo run --release --example probe PRESET SX SY SZ [u8|i16]`.

use lumenmesh::Config;
use lumenmesh::Dtype;
use lumenmesh::line_angle_deg;
use lumenmesh::phantom::{PhantomSpec, Preset, write_series};
use lumenmesh::pipeline::run_batch;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let preset = <Preset as clap::ValueEnum>::from_str(&a[1], true).expect("preset");
    let sp = [
        a[2].parse().unwrap(),
        a[3].parse().unwrap(),
        a[4].parse().unwrap(),
    ];
    let mut spec = PhantomSpec::new(preset);
    spec.spacing_mm = sp;
    spec.dtype = if a.get(5).map(|s| s.as_str()) == Some("i16") {
        Dtype::I16
    } else {
        Dtype::U8
    };
    spec.width = (58.0 / sp[0]) as usize;
    spec.height = (58.0 / sp[1]) as usize;
    spec.slices = (std::env::var("DEPTH")
        .ok()
        .and_then(|d| d.parse().ok())
        .unwrap_or(90.0)
        / sp[2]) as usize;
    let dir = std::path::Path::new("/tmp/lumenmesh-probe");
    let truth = write_series(&spec, &dir.join("series"), &mut |_| {}).unwrap();
    let o = run_batch(&dir.join("series"), &dir.join("out"), &Config::default()).unwrap();
    println!(
        "centerline nodes {} snake it {} discarded {} ended: {}",
        o.result.centerline.len(),
        o.result.stats.snake_iterations,
        o.result.discarded.len(),
        o.result.ended
    );
    for d in o.result.discarded.iter().take(10) {
        println!("discard {:?} {}", d.center, d.reason);
    }
    for r in &o.result.rings {
        let i = truth.nearest_index(r.center);
        let t = truth.samples[i];
        let l = truth.local_at(r.center, i);
        let ang = line_angle_deg(r.plane.normal, t.tangent);
        println!(
            "{:3} s {:6.1} c_err {:.3} area {:6.2} true {:6.2} ang {:5.2}",
            r.index,
            t.s_mm,
            (l.u * l.u + l.v * l.v).sqrt(),
            r.area_mm2,
            truth.area_at(i),
            ang
        );
    }
}
