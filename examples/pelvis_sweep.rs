//! The pelvis preset over many seeds (each moves the bladder neck and the
//! urethra's course), each with its own random spacing (0.5–0.8 mm
//! in-plane, 0.6–1.5 mm slices) and noise (10–25 HU), meshed without a
//! seed and checked against its analytic truth: the core bounds and the
//! narrowest ring at the prostatic narrowing. One line per case, then the
//! count of cases that miss.
//!
//! `cargo run --release --example pelvis_sweep [COUNT] [FIRST_SEED]`
//! (default 120 from seed 100). `PELVIS_FOV=1` also draws the field of
//! view (120–180 × 100–150 × 90–120 mm), `PELVIS_U16=1` writes unsigned
//! 16-bit CT (stored HU + 1024), `PELVIS_THRESHOLD=VALUE|LO:HI` replaces
//! the series' window.

use lumenmesh::phantom::evaluate::evaluate;
use lumenmesh::phantom::{self, PhantomSpec, Preset};
use lumenmesh::{Config, Dtype, Standing, mesh_study};

/// xorshift64, seeded per case: the case's spacing, noise and extent.
struct Draw(u64);
impl Draw {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % 10_000) as f64 / 10_000.0
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let count: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(120);
    let first: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let mut cfg = Config::default();
    if let Ok(t) = std::env::var("PELVIS_THRESHOLD") {
        match t.parse() {
            Ok(t) => cfg.input.threshold = Some(t),
            Err(e) => {
                eprintln!("PELVIS_THRESHOLD: {e}");
                std::process::exit(2);
            }
        }
    }
    let fov = std::env::var_os("PELVIS_FOV").is_some();
    let dtype = if std::env::var_os("PELVIS_U16").is_some() {
        Dtype::U16
    } else {
        Dtype::I16
    };
    let mut missed = 0;
    for seed in first..first + count {
        let mut d = Draw(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let inplane = 0.5 + 0.3 * d.next();
        let slice = 0.6 + 0.9 * d.next();
        let noise = 10.0 + 15.0 * d.next();
        let spacing = [inplane, inplane * (0.95 + 0.1 * d.next()), slice];
        let extent = if fov {
            [
                120.0 + 60.0 * d.next(),
                100.0 + 50.0 * d.next(),
                90.0 + 30.0 * d.next(),
            ]
        } else {
            [153.0, 125.0, 100.0]
        };
        let mut spec = PhantomSpec::sized(Preset::Pelvis, spacing, dtype, extent);
        spec.seed = seed;
        spec.noise_hu = noise;
        let (study, truth) = phantom::study(&spec, &cfg.input);
        let what = format!("seed {seed} spacing {spacing:.2?} noise {noise:.0} HU");
        let r = match mesh_study(&study, &cfg) {
            Ok(r) => r,
            Err(e) => {
                missed += 1;
                println!("{what}: no mesh: {e}");
                continue;
            }
        };
        let acc = evaluate(&r, &truth);
        let misses = acc.missed_bounds(true);
        let why = r
            .selection
            .iter()
            .find_map(|c| match &c.standing {
                Standing::Chosen(w) => Some(w.as_str()),
                _ => None,
            })
            .unwrap_or("");
        missed += usize::from(!misses.is_empty());
        println!(
            "{what}: {} rings, centre mean {:.3} mm, wall mean {:.3} mm, area median {:.2} %, \
             coverage {:.3}, narrowest {:.1} mm off; chosen: {why}{}",
            acc.rings,
            acc.center_mean_mm,
            acc.wall_mean_mm,
            100.0 * acc.area_median_rel,
            acc.coverage_sectionable,
            acc.narrowest_offset_mm,
            if misses.is_empty() {
                String::new()
            } else {
                format!(" | MISSES {misses:?}")
            }
        );
    }
    println!("{missed} of {count} cases miss a bound");
}
