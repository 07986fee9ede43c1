//! The DICOM phantom writer: a phantom as a CT series of `.dcm` files that
//! [`crate::intake::dicom::scan`] reads back in the frame it was written in.

use std::path::{Path, PathBuf};

use dicom_core::smallvec::SmallVec;
use dicom_core::{DataElement, PrimitiveValue, Tag, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
use glam::{DMat3, DVec3};

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::intake::decode::Dtype;
use crate::intake::dicom::FRAME_NAME;
use crate::intake::dicom::file::error_chain;
use crate::phantom::{
    CT_STORAGE_OFFSET_HU, LUMEN_HU, PhantomSpec, TISSUE_HU, TubeTruth, check_rotation, render_slice,
};

/// Writes a phantom as a CT series of `.dcm` files into `dir` (created if
/// needed): Explicit VR Little Endian, 16-bit unsigned stored values with
/// RescaleIntercept −1024 and RescaleSlope 1 (stored = HU + 1024, so HU
/// from −1024 to 64511 are kept; rounded to whole HU), axial orientation
/// (ImageOrientationPatient 1\0\0\0\1\0), voxel (0, 0, 0) at `origin_mm`
/// (ImagePositionPatient of the first slice), slices 1 sz apart along +z.
///
/// CT specs (`i16`, `u16`) are written in HU as [`render_slice`] gives
/// them. A `u8` mask spec is written as CT-like values: lumen (255) as
/// [`LUMEN_HU`], background (0) as [`TISSUE_HU`], so that the CT phantoms'
/// threshold [`crate::phantom::CT_THRESHOLD_HU`] separates them.
///
/// File names are random-looking hex names (derived from the series UID and
/// the slice index), so their order says nothing of the slice order. UIDs
/// (`2.25.…`) derive from the spec and the origin: writing the same phantom
/// twice gives the same UIDs, two different phantoms different ones. Each
/// file is written as `*.tmp` and renamed.
///
/// # Errors
/// The folder or a file cannot be written; a spec the format cannot hold
/// (more than 65535 rows or columns).
pub fn write_phantom(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    dir: &Path,
    origin_mm: [f64; 3],
) -> Result<()> {
    write_phantom_in(spec, truth, dir, &phantom_frame(origin_mm))
}

/// The frame [`write_phantom`] writes a phantom in: the patient axes, voxel
/// (0, 0, 0) at `origin_mm`.
pub fn phantom_frame(origin_mm: [f64; 3]) -> WorldFrame {
    WorldFrame {
        name: FRAME_NAME.into(),
        rotation: DMat3::IDENTITY,
        origin_mm: DVec3::from_array(origin_mm),
    }
}

/// As [`write_phantom`], in any right-handed orientation: voxel `(i, j, k)`
/// at `frame.point((i·sx, j·sy, k·sz))`, so that [`scan`] gives back
/// `frame` (ImageOrientationPatient = the first two rotation columns,
/// ImagePositionPatient of slice k = `frame.point((0, 0, k·sz))`).
///
/// # Errors
/// As [`write_phantom`]; a rotation that is not orthonormal and
/// right-handed (`Error::Config`).
pub fn write_phantom_in(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    dir: &Path,
    frame: &WorldFrame,
) -> Result<()> {
    write_series(
        spec,
        truth,
        dir,
        frame,
        uids::EXPLICIT_VR_LITTLE_ENDIAN,
        &mut |_, _| {},
    )
    .map(|_| ())
}

/// 64-bit FNV-1a of a text key, mixed by SplitMix64.
fn hash64(key: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in key.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h = h.wrapping_add(0x9E37_79B9_7F4A_7C15);
    h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 31)
}

/// A UID under the `2.25` root (a UUID-derived decimal, PS3.5 §B.2).
fn uid_from(key: &str) -> String {
    let hi = hash64(&format!("{key}#hi")) as u128;
    let lo = hash64(&format!("{key}#lo")) as u128;
    // keep it below 2^127 so that it is a valid UUID-sized integer
    format!("2.25.{}", ((hi << 64) | lo) >> 1)
}

/// A DS (decimal string) value: at most 16 characters.
fn ds(v: f64) -> String {
    let v = if v == 0.0 { 0.0 } else { v }; // no "-0"
    let s = format!("{v}");
    if s.len() <= 16 {
        return s;
    }
    for prec in (1..=15).rev() {
        let s = format!("{v:.prec$}");
        let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
        if s.len() <= 16 {
            return s;
        }
    }
    format!("{v:.6e}")
}

fn ds_multi(vals: &[f64]) -> PrimitiveValue {
    PrimitiveValue::Strs(vals.iter().map(|&v| ds(v)).collect())
}

fn put(obj: &mut InMemDicomObject, tag: Tag, vr: VR, value: PrimitiveValue) {
    obj.put(DataElement::new(tag, vr, value));
}

/// Writes a phantom series (see [`write_phantom_in`]) with a given transfer
/// syntax, letting `edit(k, object)` change each slice's data set before it
/// is written (tests use it to write broken series). Returns the files in
/// slice order.
fn write_series(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    dir: &Path,
    frame: &WorldFrame,
    transfer_syntax: &str,
    edit: &mut dyn FnMut(usize, &mut InMemDicomObject),
) -> Result<Vec<PathBuf>> {
    check_rotation(&frame.rotation, true)?;
    if spec.width > u16::MAX as usize || spec.height > u16::MAX as usize {
        return Err(Error::Config(format!(
            "a {} × {} phantom does not fit DICOM's 16-bit Rows/Columns",
            spec.width, spec.height
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let ids = SeriesIds::of(spec, frame);
    let mut vals = Vec::new();
    let mut files = Vec::with_capacity(spec.slices);
    let mut buf = Vec::new();
    for k in 0..spec.slices {
        render_slice(spec, truth, k, &mut vals);
        let mut obj = InMemDicomObject::new_empty();
        put_identity(&mut obj, spec, &ids, k);
        put_geometry(&mut obj, spec, frame, &ids, k);
        put_pixels(&mut obj, spec, stored_values(spec, &vals));
        edit(k, &mut obj);
        let name = format!("{:016x}.dcm", hash64(&format!("{}|file|{k}", ids.series)));
        let path = dir.join(name);
        write_object(obj, transfer_syntax, &path, &mut buf)?;
        files.push(path);
    }
    Ok(files)
}

/// The UIDs of a phantom series, derived from the spec and the frame (the
/// same phantom gets the same UIDs, two different ones different UIDs).
struct SeriesIds {
    key: String,
    study: String,
    series: String,
    frame: String,
}

impl SeriesIds {
    fn of(spec: &PhantomSpec, frame: &WorldFrame) -> Self {
        let key = format!("{spec:?}|{:?}|{:?}", frame.origin_mm, frame.rotation);
        SeriesIds {
            study: uid_from(&format!("{key}|study")),
            series: uid_from(&format!("{key}|series")),
            frame: uid_from(&format!("{key}|frame")),
            key,
        }
    }
}

/// The stored values of one rendered slice: HU + the storage offset; a
/// mask's lumen and background as lumen and tissue HU.
fn stored_values(spec: &PhantomSpec, vals: &[f64]) -> Vec<u16> {
    vals.iter()
        .map(|&v| {
            let hu = match spec.dtype {
                Dtype::U8 => {
                    if v > 127.5 {
                        LUMEN_HU
                    } else {
                        TISSUE_HU
                    }
                }
                Dtype::I16 | Dtype::U16 => v,
            };
            (hu.round() + CT_STORAGE_OFFSET_HU).clamp(0.0, 65535.0) as u16
        })
        .collect()
}

fn text(t: &str) -> PrimitiveValue {
    PrimitiveValue::from(t)
}

/// Patient, study, series and instance: who and what slice `k` is.
fn put_identity(obj: &mut InMemDicomObject, spec: &PhantomSpec, ids: &SeriesIds, k: usize) {
    let image_type = ["DERIVED", "SECONDARY", "AXIAL"].map(String::from);
    let elements = [
        (tags::SPECIFIC_CHARACTER_SET, VR::CS, text("ISO_IR 100")),
        (
            tags::IMAGE_TYPE,
            VR::CS,
            PrimitiveValue::Strs(image_type.into_iter().collect()),
        ),
        (tags::SOP_CLASS_UID, VR::UI, text(uids::CT_IMAGE_STORAGE)),
        (
            tags::SOP_INSTANCE_UID,
            VR::UI,
            text(&uid_from(&format!("{}|sop|{k}", ids.key))),
        ),
        (tags::MODALITY, VR::CS, text("CT")),
        (tags::MANUFACTURER, VR::LO, text("lumenmesh phantom")),
        (
            tags::SERIES_DESCRIPTION,
            VR::LO,
            text(&format!("{:?} phantom", spec.preset)),
        ),
        (tags::PATIENT_NAME, VR::PN, text("Phantom^Lumenmesh")),
        (tags::PATIENT_ID, VR::LO, text("LUMENMESH-PHANTOM")),
        (tags::STUDY_INSTANCE_UID, VR::UI, text(&ids.study)),
        (tags::SERIES_INSTANCE_UID, VR::UI, text(&ids.series)),
        (tags::SERIES_NUMBER, VR::IS, text("1")),
        (tags::INSTANCE_NUMBER, VR::IS, text(&(k + 1).to_string())),
    ];
    for (tag, vr, value) in elements {
        put(obj, tag, vr, value);
    }
}

/// Where slice `k` lies: its position, orientation, spacing and frame of
/// reference.
fn put_geometry(
    obj: &mut InMemDicomObject,
    spec: &PhantomSpec,
    frame: &WorldFrame,
    ids: &SeriesIds,
    k: usize,
) {
    let [sx, sy, sz] = spec.spacing_mm;
    let (row, col) = (frame.rotation.x_axis, frame.rotation.y_axis);
    let iop = [row.x, row.y, row.z, col.x, col.y, col.z];
    let ipp = frame.point(DVec3::new(0.0, 0.0, k as f64 * sz));
    let elements = [
        (tags::SLICE_THICKNESS, VR::DS, text(&ds(sz))),
        (
            tags::IMAGE_POSITION_PATIENT,
            VR::DS,
            ds_multi(&ipp.to_array()),
        ),
        (tags::IMAGE_ORIENTATION_PATIENT, VR::DS, ds_multi(&iop)),
        (tags::FRAME_OF_REFERENCE_UID, VR::UI, text(&ids.frame)),
        (tags::PIXEL_SPACING, VR::DS, ds_multi(&[sy, sx])),
    ];
    for (tag, vr, value) in elements {
        put(obj, tag, vr, value);
    }
}

/// The image pixel module: 16-bit unsigned stored values, HU by the
/// rescale, and the pixels themselves.
fn put_pixels(obj: &mut InMemDicomObject, spec: &PhantomSpec, stored: Vec<u16>) {
    let us = |v: u16| PrimitiveValue::from(v);
    let elements = [
        (tags::SAMPLES_PER_PIXEL, VR::US, us(1)),
        (
            tags::PHOTOMETRIC_INTERPRETATION,
            VR::CS,
            text("MONOCHROME2"),
        ),
        (tags::ROWS, VR::US, us(spec.height as u16)),
        (tags::COLUMNS, VR::US, us(spec.width as u16)),
        (tags::BITS_ALLOCATED, VR::US, us(16)),
        (tags::BITS_STORED, VR::US, us(16)),
        (tags::HIGH_BIT, VR::US, us(15)),
        (tags::PIXEL_REPRESENTATION, VR::US, us(0)),
        (tags::WINDOW_CENTER, VR::DS, text("165")),
        (tags::WINDOW_WIDTH, VR::DS, text("600")),
        (
            tags::RESCALE_INTERCEPT,
            VR::DS,
            text(&ds(-CT_STORAGE_OFFSET_HU)),
        ),
        (tags::RESCALE_SLOPE, VR::DS, text("1")),
        (tags::RESCALE_TYPE, VR::LO, text("HU")),
        (
            tags::PIXEL_DATA,
            VR::OW,
            PrimitiveValue::U16(SmallVec::from_vec(stored)),
        ),
    ];
    for (tag, vr, value) in elements {
        put(obj, tag, vr, value);
    }
}

/// Writes one data set as a DICOM Part 10 file (`*.tmp`, then renamed).
fn write_object(
    obj: InMemDicomObject,
    transfer_syntax: &str,
    path: &Path,
    buf: &mut Vec<u8>,
) -> Result<()> {
    let meta = FileMetaTableBuilder::new()
        .transfer_syntax(transfer_syntax)
        .media_storage_sop_class_uid(uids::CT_IMAGE_STORAGE)
        .implementation_class_uid(uid_from("lumenmesh implementation"))
        .implementation_version_name("LUMENMESH_0_1");
    let file = obj
        .with_meta(meta)
        .map_err(|e| Error::bad_file(path, format!("cannot build the DICOM file meta: {e}")))?;
    buf.clear();
    file.write_all(&mut *buf)
        .map_err(|e| Error::bad_file(path, format!("cannot encode DICOM: {}", error_chain(&e))))?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, &buf).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests;
