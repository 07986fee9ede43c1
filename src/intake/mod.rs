//! Intake: the series folder (`series.toml`, raw slices), DICOM and NIfTI
//! readers, and the live sources, all decoded to lumen membership.

pub mod decode;
pub mod dicom;
pub mod nifti;
pub mod series;
