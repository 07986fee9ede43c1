//! Shared, seeded bench inputs: the urethra-like phantom at the size of the
//! paper's study (286 × 286 pixels, 151 slices, 0.6 × 0.6 × 1.0 mm).

#![allow(dead_code)]

use lumenmesh::Config;
use lumenmesh::mesher::Study;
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
