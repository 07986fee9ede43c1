//! Area bias of the contour stage on a z-aligned disc, by stage:
//! `cargo run --release --example bias`.
use glam::DVec3;
use lumenmesh::Config;
use lumenmesh::Plane;
use lumenmesh::Sectioner;
use lumenmesh::{Field3, gaussian_blur};
use ndarray::Array3;

fn main() {
    let r = 3.0;
    for h in [0.5, 0.6, 0.7] {
        for sigma in [0.0, 0.3, 0.5, 0.7] {
            let mut cfg = Config::default();
            cfg.field.sigma_mm = sigma;
            let mut errs = Vec::new();
            for off in 0..8 {
                let o = off as f64 / 8.0 * h;
                let n = (14.0 / h) as usize;
                let c = DVec3::new(7.0 + o, 7.0 + 0.37 * o, 0.0);
                let mut data = Array3::<f32>::zeros((5, n, n));
                for ((k, j, i), v) in data.indexed_iter_mut() {
                    let p = DVec3::new(i as f64 * h, j as f64 * h, k as f64);
                    // 4x4 supersampled partial volume
                    let mut cnt = 0;
                    for a in 0..4 {
                        for b in 0..4 {
                            let q = p + DVec3::new(
                                (a as f64 - 1.5) / 4.0 * h,
                                (b as f64 - 1.5) / 4.0 * h,
                                0.0,
                            );
                            if ((q.x - c.x).powi(2) + (q.y - c.y).powi(2)).sqrt() <= r {
                                cnt += 1;
                            }
                        }
                    }
                    *v = if std::env::var("BIN").is_ok() {
                        (((p.x - c.x).powi(2) + (p.y - c.y).powi(2)).sqrt() <= r) as u8 as f32
                    } else {
                        cnt as f32 / 16.0
                    };
                }
                let sp = DVec3::new(h, h, 1.0);
                gaussian_blur(&mut data, sp, sigma);
                let f = Field3 {
                    data,
                    spacing_mm: sp,
                    origin: [0, 0, 0],
                    study_dims: [n, n, 5],
                };
                let mut s = Sectioner::new(&cfg, sp);
                let plane = Plane {
                    origin: DVec3::new(c.x, c.y, 2.0),
                    normal: DVec3::Z,
                    e1: DVec3::X,
                    e2: DVec3::Y,
                };
                let ct = s.contour(&f, &plane).unwrap();
                errs.push(ct.area_mm2 / (std::f64::consts::PI * r * r) - 1.0);
            }
            let mean = errs.iter().sum::<f64>() / errs.len() as f64;
            let spread = errs.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                - errs.iter().cloned().fold(f64::INFINITY, f64::min);
            println!(
                "h {h} sigma {sigma}: mean area err {:+.4} spread {:.4}",
                mean, spread
            );
        }
    }
}
