//! A phantom rendered slice by slice: the mask or CT values of each voxel
//! from the analytic truth, their stored bytes, and a whole study in
//! memory.

use glam::DVec3;

use crate::core::membership::Threshold;
use crate::intake::decode::Dtype;
use crate::phantom::pelvis::{CORTEX_HU, MARROW_HU, Pelvis, Tissue};
use crate::phantom::{
    BRIGHT_HU, CT_STORAGE_OFFSET_HU, CT_THRESHOLD_HU, LUMEN_HU, PELVIS_WINDOW_HI_HU, PhantomSpec,
    Preset, TISSUE_HU, TubeTruth, ct_stored_u16, ellipse_signed_distance,
};

/// SplitMix64: a tiny seeded generator for the phantom's noise.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Voxelises one slice `k` of a phantom into `out` (row-major raw values,
/// `width × height`, as f64 before the dtype's conversion).
pub fn render_slice(spec: &PhantomSpec, truth: &TubeTruth, k: usize, out: &mut Vec<f64>) {
    let sp = spec.spacing();
    let (w, h) = (spec.width, spec.height);
    out.clear();
    out.resize(w * h, 0.0);
    let z = k as f64 * sp.z;
    let rmax = truth
        .samples
        .iter()
        .map(|t| t.a_mm.max(t.b_mm))
        .fold(0.0, f64::max)
        + spec.boundary_noise_mm;
    let reach = rmax + sp.max_element();
    // nearest sample per pixel among the samples that reach this slice
    let mut best = vec![(f64::INFINITY, usize::MAX); w * h];
    for (i, t) in truth.samples.iter().enumerate() {
        if (t.pos.z - z).abs() > reach {
            continue;
        }
        let i0 = ((t.pos.x - reach) / sp.x).floor().max(0.0) as usize;
        let i1 = (((t.pos.x + reach) / sp.x).ceil().max(0.0) as usize).min(w - 1);
        let j0 = ((t.pos.y - reach) / sp.y).floor().max(0.0) as usize;
        let j1 = (((t.pos.y + reach) / sp.y).ceil().max(0.0) as usize).min(h - 1);
        if i0 > i1 || j0 > j1 {
            continue;
        }
        for j in j0..=j1 {
            for ii in i0..=i1 {
                let p = DVec3::new(ii as f64 * sp.x, j as f64 * sp.y, z);
                let d = (p - t.pos).length_squared();
                let b = &mut best[j * w + ii];
                if d < b.0 {
                    *b = (d, i);
                }
            }
        }
    }
    let ct = spec.dtype != Dtype::U8;
    let mut rng = Rng(spec.seed ^ (k as u64).wrapping_mul(0xA24B_AED4_963E_E407));
    for j in 0..h {
        for ii in 0..w {
            let p = DVec3::new(ii as f64 * sp.x, j as f64 * sp.y, z);
            let (_, idx) = best[j * w + ii];
            let mut frac = 0.0;
            if idx != usize::MAX {
                if ct {
                    // partial volume: 3×3×3 sub-samples near the wall
                    let l = truth.local_at(p, idx);
                    let dw = ellipse_signed_distance(l.u, l.v, l.sample.a_mm, l.sample.b_mm);
                    if dw.abs() < sp.length() {
                        let mut c = 0;
                        for a in [-1.0, 0.0, 1.0] {
                            for b in [-1.0, 0.0, 1.0] {
                                for cc in [-1.0, 0.0, 1.0] {
                                    let q = p + DVec3::new(a, b, cc) * sp / 3.0;
                                    c += truth.inside(q, idx) as usize;
                                }
                            }
                        }
                        frac = c as f64 / 27.0;
                    } else {
                        frac = (dw < 0.0) as u8 as f64;
                    }
                } else {
                    let l = truth.local_at(p, idx);
                    let dw = ellipse_signed_distance(l.u, l.v, l.sample.a_mm, l.sample.b_mm);
                    let jitter = if spec.boundary_noise_mm > 0.0 {
                        (2.0 * rng.uniform() - 1.0) * spec.boundary_noise_mm
                    } else {
                        0.0
                    };
                    frac = (dw <= jitter) as u8 as f64;
                }
            }
            let bright = truth.bright.is_some_and(|(c, r)| (p - c).length() <= r);
            out[j * w + ii] = if ct {
                let base = match &truth.pelvis {
                    Some(pelvis) => anatomy_hu(pelvis, p, sp),
                    None if bright => BRIGHT_HU,
                    None => TISSUE_HU,
                };
                base + frac * (LUMEN_HU - base) + spec.noise_hu * rng.gauss()
            } else if frac > 0.5
                || bright
                || truth
                    .pelvis
                    .as_ref()
                    .is_some_and(|pv| pv.tissue(p) == Tissue::Bladder)
            {
                255.0
            } else {
                0.0
            };
        }
    }
}

/// The raw little-endian bytes of one rendered slice in the spec's dtype.
pub fn encode(spec: &PhantomSpec, vals: &[f64], bytes: &mut Vec<u8>) {
    bytes.clear();
    bytes.reserve(vals.len() * spec.dtype.bytes());
    for v in vals {
        match spec.dtype {
            Dtype::U8 => bytes.push(v.round().clamp(0.0, 255.0) as u8),
            Dtype::I16 => {
                bytes.extend_from_slice(&(v.round().clamp(-32768.0, 32767.0) as i16).to_le_bytes())
            }
            Dtype::U16 => bytes.extend_from_slice(&ct_stored_u16(*v).to_le_bytes()),
        }
    }
}

/// The threshold a phantom's `series.toml` carries (CT dtypes only).
pub fn threshold(spec: &PhantomSpec) -> Option<Threshold> {
    let offset = match spec.dtype {
        Dtype::I16 => 0.0,
        Dtype::U16 => CT_STORAGE_OFFSET_HU,
        Dtype::U8 => return None,
    };
    let hi = if spec.preset == Preset::Pelvis {
        PELVIS_WINDOW_HI_HU + offset
    } else {
        f64::INFINITY
    };
    Some(Threshold {
        lo: CT_THRESHOLD_HU + offset,
        hi,
    })
}

/// The HU of the pelvis's anatomy at `p` (no lumen of the urethra):
/// averaged over 3 × 3 × 3 sub-samples of the voxel near a boundary.
fn anatomy_hu(pelvis: &Pelvis, p: DVec3, spacing: DVec3) -> f64 {
    let hu = |q: DVec3| match pelvis.tissue(q) {
        Tissue::Soft => TISSUE_HU,
        Tissue::Marrow => MARROW_HU,
        Tissue::Cortex => CORTEX_HU,
        Tissue::Bladder => LUMEN_HU,
    };
    if !pelvis.near_boundary(p, 0.5 * spacing.length()) {
        return hu(p);
    }
    let mut sum = 0.0;
    for a in [-1.0, 0.0, 1.0] {
        for b in [-1.0, 0.0, 1.0] {
            for c in [-1.0, 0.0, 1.0] {
                sum += hu(p + DVec3::new(a, b, c) * spacing / 3.0);
            }
        }
    }
    sum / 27.0
}

/// A phantom study in memory, decoded exactly as intake decodes the files
/// (for benches and tests that need no folder).
pub fn study(
    spec: &PhantomSpec,
    input: &crate::core::config::InputConfig,
) -> (crate::stream::mesher::Study, TubeTruth) {
    let truth = TubeTruth::new(spec);
    (study_of(spec, &truth, input), truth)
}

/// The study of any tube `truth` on `spec`'s grid, decoded as intake
/// decodes the files (for tubes beyond the presets).
pub fn study_of(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    input: &crate::core::config::InputConfig,
) -> crate::stream::mesher::Study {
    let dims = (spec.slices, spec.height, spec.width);
    let mut mask = ndarray::Array3::<u8>::zeros(dims);
    let thr = input.threshold.or(threshold(spec));
    let mut levels = thr.map(|t| (ndarray::Array3::<u8>::zeros(dims), t));
    let (mut vals, mut bytes) = (Vec::new(), Vec::new());
    let decoder = crate::intake::decode::Decoder::new(spec.dtype, thr, input.ramp_width);
    for k in 0..spec.slices {
        render_slice(spec, truth, k, &mut vals);
        encode(spec, &vals, &mut bytes);
        let mut slice = mask.index_axis_mut(ndarray::Axis(0), k);
        if let Some(out) = slice.as_slice_mut() {
            decoder.decode(&bytes, out);
        }
        if let Some((l, _)) = levels.as_mut()
            && let Some(out) = l.index_axis_mut(ndarray::Axis(0), k).as_slice_mut()
        {
            decoder.decode_levels(&bytes, out);
        }
    }
    crate::stream::mesher::Study {
        mask,
        levels,
        spacing_mm: spec.spacing(),
        arrival_ms: vec![0.0; spec.slices],
    }
}
