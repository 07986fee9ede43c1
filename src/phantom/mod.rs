//! Analytic tube phantoms: the project's own test data and the README's
//! built-in example. A phantom is a centerline curve with a rotation-
//! minimising frame and an elliptical section (semi-axes along the frame)
//! that may vary along it; it is voxelised into a series folder (CONTRACTS §1)
//! and knows its own truth (centerline, wall, areas) to check meshes against.

pub mod dicom;
pub mod evaluate;
pub mod nifti;
pub mod pelvis;
mod raw;
mod render;
mod rings;
pub mod simulate;
mod truth;

pub use crate::phantom::raw::{
    Narrowest, TruthFile, series_toml, write_series, write_series_of, write_truth,
};
pub use crate::phantom::render::{encode, render_slice, study, study_of, threshold};
pub use crate::phantom::rings::{pipe_rings, profile_rings, profile_rings_at};
pub use crate::phantom::truth::{Local, TubeSample, TubeTruth, ellipse_signed_distance};

use glam::DVec3;
use serde::Serialize;

use crate::core::error::{Error, Result};
use crate::intake::decode::Dtype;

/// The shapes of phantom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Straight along z.
    Straight,
    /// Straight, 35° oblique to the slice normal.
    Oblique,
    /// Along z, then an arc that turns to nearly parallel to the slices.
    Curved,
    /// Along z, the radius narrowing smoothly to 40 %.
    Stenosis,
    /// Down z, a prostatic narrowing, then a bend towards the bulbar part.
    Urethra,
    /// Oblique, elliptical (slit-like) section, axes ratio `ellipse_ratio`.
    Elliptic,
    /// A pelvic CT framed on the urethra: the urethra leaves a
    /// contrast-filled bladder at the bladder neck, narrows through the
    /// prostate and bends forward, among bones (femoral shafts, sacrum,
    /// ischia, pubis: cortex around marrow) in every slice
    /// (`phantom::pelvis`). CT only; its series.toml carries the window
    /// [`CT_THRESHOLD_HU`]:[`PELVIS_WINDOW_HI_HU`].
    Pelvis,
}

impl Preset {
    /// Every tube preset (the pelvis, a whole anatomy, is apart).
    pub const ALL: [Preset; 6] = [
        Preset::Straight,
        Preset::Oblique,
        Preset::Curved,
        Preset::Stenosis,
        Preset::Urethra,
        Preset::Elliptic,
    ];
}

/// Everything that defines a phantom study.
#[derive(Debug, Clone, Serialize)]
pub struct PhantomSpec {
    pub preset: Preset,
    pub width: usize,
    pub height: usize,
    pub slices: usize,
    /// `[sx, sy, sz]` mm.
    pub spacing_mm: [f64; 3],
    /// `u8`: binary mask (255 = lumen); `i16`: CT in HU (lumen with
    /// contrast, tissue, noise, a disconnected bright structure); `u16`: the
    /// same CT values + [`CT_STORAGE_OFFSET_HU`].
    pub dtype: Dtype,
    /// Lumen radius (mm); for the elliptic preset the equivalent radius
    /// `sqrt(a·b)`, with `b/a = ellipse_ratio`.
    pub radius_mm: f64,
    /// Minor/major axis ratio of the elliptic preset.
    pub ellipse_ratio: f64,
    /// Random wall position noise of the mask (mm, uniform ±).
    pub boundary_noise_mm: f64,
    /// CT noise standard deviation (HU).
    pub noise_hu: f64,
    /// Add a disconnected bright structure (CT dtypes always have one).
    pub bright_structure: bool,
    /// Length (mm) of a stretch midway where the lumen is collapsed (radius
    /// 0), tapering to full over 3 mm either side; 0: none.
    pub collapse_mm: f64,
    pub seed: u64,
}

impl PhantomSpec {
    /// Defaults: 96 × 96 pixels of 0.6 mm, 90 slices of 1.0 mm, u8 mask, r = 3 mm.
    /// A `preset` phantom of `dtype` at `spacing_mm` on a grid of about
    /// `extent_mm` (pixel and slice counts rounded).
    pub fn sized(preset: Preset, spacing_mm: [f64; 3], dtype: Dtype, extent_mm: [f64; 3]) -> Self {
        let count = |a: usize| (extent_mm[a] / spacing_mm[a]).round() as usize;
        PhantomSpec {
            spacing_mm,
            dtype,
            width: count(0),
            height: count(1),
            slices: count(2),
            ..PhantomSpec::new(preset)
        }
    }

    /// The pelvis: 256 × 208 pixels of 0.6 mm, 100 slices of 1.0 mm, CT
    /// (i16), r = 3 mm.
    pub fn new(preset: Preset) -> Self {
        let pelvis = preset == Preset::Pelvis;
        PhantomSpec {
            preset,
            width: if pelvis { 256 } else { 96 },
            height: if pelvis { 208 } else { 96 },
            slices: if pelvis { 100 } else { 90 },
            spacing_mm: [0.6, 0.6, 1.0],
            dtype: if pelvis { Dtype::I16 } else { Dtype::U8 },
            radius_mm: 3.0,
            ellipse_ratio: 0.45,
            boundary_noise_mm: 0.0,
            noise_hu: 20.0,
            bright_structure: false,
            collapse_mm: 0.0,
            seed: 1,
        }
    }

    pub fn spacing(&self) -> DVec3 {
        DVec3::from_array(self.spacing_mm)
    }

    /// Physical extent of the volume (last voxel centre), mm.
    pub fn extent_mm(&self) -> DVec3 {
        DVec3::new(
            (self.width - 1) as f64,
            (self.height - 1) as f64,
            (self.slices - 1) as f64,
        ) * self.spacing()
    }
}

/// Length over which a collapsed stretch tapers to the full radius, mm.
pub const COLLAPSE_TAPER_MM: f64 = 3.0;

/// HU of the contrast-filled lumen, the surrounding tissue and the bright
/// structure of CT phantoms.
pub const LUMEN_HU: f64 = 300.0;
pub const TISSUE_HU: f64 = 30.0;
pub const BRIGHT_HU: f64 = 900.0;
/// The threshold written into CT phantoms' `series.toml`.
pub const CT_THRESHOLD_HU: f64 = 0.5 * (LUMEN_HU + TISSUE_HU);
/// The upper end of the pelvis phantom's window: halfway from the contrast
/// to bone cortex.
pub const PELVIS_WINDOW_HI_HU: f64 = 0.5 * (LUMEN_HU + pelvis::CORTEX_HU);

/// The voxel spacings the phantoms are tested at, mm (`[sx, sy, sz]`):
/// fine, the paper's, the coarsest clinical one, and anisotropic in-plane.
pub const FINE_SPACING_MM: [f64; 3] = [0.5, 0.5, 0.8];
pub const MID_SPACING_MM: [f64; 3] = [0.6, 0.6, 1.0];
pub const COARSE_SPACING_MM: [f64; 3] = [0.7, 0.7, 1.5];
pub const MIXED_SPACING_MM: [f64; 3] = [0.55, 0.65, 1.25];

/// Offset of the phantoms' unsigned CT (`u16` raw and NIfTI slices, DICOM
/// files): stored = HU + 1024, so that HU from −1024 up are kept (the
/// DICOM files say so with RescaleIntercept −1024, NIfTI with scl_inter).
pub const CT_STORAGE_OFFSET_HU: f64 = 1024.0;

/// A CT value (HU) as the phantoms store it unsigned: offset by
/// [`CT_STORAGE_OFFSET_HU`], rounded, clamped to the u16 range.
pub(crate) fn ct_stored_u16(hu: f64) -> u16 {
    (hu + CT_STORAGE_OFFSET_HU).round().clamp(0.0, 65535.0) as u16
}

/// Checks that a rotation is orthonormal (and, if `right_handed`, proper).
pub(crate) fn check_rotation(r: &glam::DMat3, right_handed: bool) -> Result<()> {
    let cols = [r.x_axis, r.y_axis, r.z_axis];
    let unit = cols.iter().all(|c| (c.length() - 1.0).abs() < 1e-9);
    let orth = (0..3).all(|a| (a + 1..3).all(|b| cols[a].dot(cols[b]).abs() < 1e-9));
    if !(unit && orth && cols.iter().all(|c| c.is_finite())) {
        return Err(Error::Config(format!(
            "phantom frame rotation {r:?} is not orthonormal"
        )));
    }
    if right_handed && r.determinant() < 0.0 {
        return Err(Error::Config(
            "phantom frame rotation must be right-handed for DICOM (slice normal = row × column)"
                .into(),
        ));
    }
    Ok(())
}

/// Fixtures of the writers' tests (DICOM, NIfTI): one small phantom and
/// one origin, so that each reader test reads the same study.
#[cfg(test)]
pub(crate) mod fixtures {
    use super::*;

    /// A non-zero origin with fractional millimetres, mm.
    pub const ORIGIN_MM: [f64; 3] = [-120.3, 85.25, -402.5];

    /// The straight preset on a small `width` × `height` × 30 grid.
    pub fn small_spec(width: usize, height: usize, dtype: Dtype) -> PhantomSpec {
        let mut spec = PhantomSpec::new(Preset::Straight);
        spec.width = width;
        spec.height = height;
        spec.slices = 30;
        spec.dtype = dtype;
        spec
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_distance_is_exact_on_axes_and_circles() {
        assert!((ellipse_signed_distance(5.0, 0.0, 4.0, 2.0) - 1.0).abs() < 1e-9);
        assert!((ellipse_signed_distance(0.0, 1.0, 4.0, 2.0) + 1.0).abs() < 1e-9);
        assert!((ellipse_signed_distance(3.0, 4.0, 2.0, 2.0) - 3.0).abs() < 1e-12);
        // a point on the ellipse
        let t: f64 = 0.7;
        assert!(ellipse_signed_distance(4.0 * t.cos(), 2.0 * t.sin(), 4.0, 2.0).abs() < 1e-9);
    }

    #[test]
    fn every_preset_crosses_the_volume() {
        for p in Preset::ALL {
            let spec = PhantomSpec::new(p);
            let t = TubeTruth::new(&spec);
            let (s0, s1) = t.inside_s_mm;
            assert!(s1 - s0 > 40.0, "{p:?}: only {} mm inside", s1 - s0);
        }
    }
}
