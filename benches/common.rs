//! Shared, seeded bench inputs: the urethra-like phantom at the size of the
//! paper's study (286 × 286 pixels, 151 slices, 0.6 × 0.6 × 1.0 mm).

#![allow(dead_code)]

use glam::DVec3;
use lumenmesh::Config;
use lumenmesh::Field3;
use lumenmesh::SliceWindow;
use lumenmesh::Study;
use lumenmesh::phantom::{self, PhantomSpec, Preset};

pub fn paper_size_urethra() -> (Study, Config) {
    let mut spec = PhantomSpec::new(Preset::Urethra);
    spec.width = 286;
    spec.height = 286;
    spec.slices = 151;
    let cfg = Config::default();
    let (study, _) = phantom::study(&spec, &cfg.input);
    (study, cfg)
}

/// The study pushed through a slice window holding `capacity` slices.
pub fn window_of(study: &Study, cfg: &Config, capacity: usize) -> SliceWindow {
    let [nx, ny, nz] = study.dims();
    let mut w = SliceWindow::new(nx, ny, study.spacing_mm, cfg.field.sigma_mm, capacity);
    for k in 0..nz {
        w.push(
            study
                .mask
                .index_axis(ndarray::Axis(0), k)
                .as_slice()
                .expect("contiguous"),
        );
    }
    w.finish();
    w
}

/// A box of the window's field ±`half_mm` around `q`, for the GVF.
pub fn box_around(w: &SliceWindow, q: DVec3, half_mm: f64) -> Field3 {
    let sp = w.spacing_mm();
    let lo = [0, 1, 2].map(|a| ((q[a] - half_mm) / sp[a]).floor().max(0.0) as usize);
    let hi = [0, 1, 2].map(|a| ((q[a] + half_mm) / sp[a]).ceil() as usize);
    w.extract_box(lo, hi).expect("final")
}
