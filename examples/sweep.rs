//! Meshes every phantom preset over a grid of spacings and dtypes and prints
//! the accuracy figures against each phantom's analytic truth, one line per
//! case: `cargo run --release --example sweep [OUT_DIR]`
//! (`SWEEP_NOISE_HU`, `SWEEP_CT_ONLY`, `SWEEP_SPACINGS`: see `main`).

use lumenmesh::Config;
use lumenmesh::Dtype;
use lumenmesh::phantom::evaluate::{Accuracy, evaluate};
use lumenmesh::phantom::{PhantomSpec, Preset, write_series};
use lumenmesh::pipeline::run_batch;

fn main() {
    // LUMENMESH_CONFIG=file.toml sweeps with that config instead of the defaults.
    let cfg = match std::env::var("LUMENMESH_CONFIG") {
        Ok(p) => Config::from_file(std::path::Path::new(&p)).expect("config"),
        Err(_) => Config::default(),
    };
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "/tmp/lumenmesh-sweep".into());
    let presets = Preset::ALL;
    let spacings = spacings();
    // SWEEP_NOISE_HU=σ: CT noise (default the phantom's, 20 HU); SWEEP_CT_ONLY=1: i16 only.
    let noise_hu: Option<f64> = std::env::var("SWEEP_NOISE_HU")
        .ok()
        .map(|v| v.parse().expect("SWEEP_NOISE_HU: a number of HU"));
    let dtypes: &[Dtype] = if std::env::var_os("SWEEP_CT_ONLY").is_some() {
        &[Dtype::I16]
    } else {
        &[Dtype::U8, Dtype::I16]
    };
    print_header();
    for p in presets {
        for &sp in &spacings {
            for &dt in dtypes {
                let mut spec = PhantomSpec::new(p);
                if let Some(n) = noise_hu {
                    spec.noise_hu = n;
                }
                spec.spacing_mm = sp;
                spec.dtype = dt;
                // keep the physical size about the same across spacings
                spec.width = (58.0 / sp[0]) as usize;
                spec.height = (58.0 / sp[1]) as usize;
                spec.slices = (90.0 / sp[2]) as usize;
                let dir = std::path::Path::new(&out).join(format!("{p:?}-{}-{:?}", sp[2], dt));
                let truth = write_series(&spec, &dir.join("series"), &mut |_| {}).expect("phantom");
                match run_batch(&dir.join("series"), &dir.join("out"), &cfg) {
                    Ok(o) => {
                        let a = evaluate(&o.result, &truth);
                        print_row(p, sp, dt, &a);
                    }
                    Err(e) => println!("{p:?} {sp:?} {dt:?}: error {e}"),
                }
            }
        }
    }
}

/// The spacings to sweep: `SWEEP_SPACINGS="sx,sy,sz;sx,sy,sz…"`, or the
/// test spacings of the phantoms.
fn spacings() -> Vec<[f64; 3]> {
    match std::env::var("SWEEP_SPACINGS") {
        Ok(v) => v
            .split(';')
            .map(|t| {
                let c: Vec<f64> = t
                    .split(',')
                    .map(|x| x.trim().parse().expect("SWEEP_SPACINGS: numbers"))
                    .collect();
                [c[0], c[1], c[2]]
            })
            .collect(),
        Err(_) => vec![
            lumenmesh::phantom::FINE_SPACING_MM,
            lumenmesh::phantom::MID_SPACING_MM,
            lumenmesh::phantom::COARSE_SPACING_MM,
            lumenmesh::phantom::MIXED_SPACING_MM,
        ],
    }
}

/// The table's column heads.
fn print_header() {
    println!(
        "{:<9} {:<16} {:<4} {:>5} {:>4} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>5} {:>5} {:>5} {:>3} {:>5}",
        "preset",
        "spacing",
        "type",
        "rings",
        "disc",
        "c_mean",
        "c_max",
        "w_mean",
        "w_p99",
        "a_med",
        "a_max",
        "ang50",
        "angmx",
        "cover",
        "csec",
        "narr",
        "x",
        "twist"
    );
}

/// One case's line of the table.
fn print_row(p: Preset, sp: [f64; 3], dt: Dtype, a: &Accuracy) {
    println!(
        "{:<9} {:<16} {:<4} {:>5} {:>4} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>5.2} {:>5.2} {:>5.3} {:>5.3} {:>5.2} {:>3} {:>5.3}",
        format!("{p:?}"),
        format!("{sp:?}"),
        format!("{dt:?}"),
        a.rings,
        a.discarded,
        a.center_mean_mm,
        a.center_max_mm,
        a.wall_mean_mm,
        a.wall_p99_mm,
        a.area_median_rel,
        a.area_max_rel,
        a.angle_median_deg,
        a.angle_max_deg,
        a.coverage,
        a.coverage_sectionable,
        a.narrowest_offset_mm,
        a.crossings + a.inward_quads,
        a.twist_ratio
    );
}
