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
use crate::intake::dicom::{FRAME_NAME, error_chain};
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
    let key = format!("{spec:?}|{:?}|{:?}", frame.origin_mm, frame.rotation);
    let study_uid = uid_from(&format!("{key}|study"));
    let series_uid = uid_from(&format!("{key}|series"));
    let frame_uid = uid_from(&format!("{key}|frame"));
    let [sx, sy, sz] = spec.spacing_mm;
    let (row, col) = (frame.rotation.x_axis, frame.rotation.y_axis);
    let iop = [row.x, row.y, row.z, col.x, col.y, col.z];
    let mut vals = Vec::new();
    let mut files = Vec::with_capacity(spec.slices);
    let mut buf = Vec::new();
    for k in 0..spec.slices {
        render_slice(spec, truth, k, &mut vals);
        let stored: Vec<u16> = vals
            .iter()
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
            .collect();
        let sop_uid = uid_from(&format!("{key}|sop|{k}"));
        let ipp = frame.point(DVec3::new(0.0, 0.0, k as f64 * sz));
        let mut obj = InMemDicomObject::new_empty();
        let s = |t: &str| PrimitiveValue::from(t);
        put(
            &mut obj,
            tags::SPECIFIC_CHARACTER_SET,
            VR::CS,
            s("ISO_IR 100"),
        );
        put(
            &mut obj,
            tags::IMAGE_TYPE,
            VR::CS,
            PrimitiveValue::Strs(
                ["DERIVED", "SECONDARY", "AXIAL"]
                    .iter()
                    .map(|x| x.to_string())
                    .collect(),
            ),
        );
        put(
            &mut obj,
            tags::SOP_CLASS_UID,
            VR::UI,
            s(uids::CT_IMAGE_STORAGE),
        );
        put(&mut obj, tags::SOP_INSTANCE_UID, VR::UI, s(&sop_uid));
        put(&mut obj, tags::MODALITY, VR::CS, s("CT"));
        put(&mut obj, tags::MANUFACTURER, VR::LO, s("lumenmesh phantom"));
        put(
            &mut obj,
            tags::SERIES_DESCRIPTION,
            VR::LO,
            s(&format!("{:?} phantom", spec.preset)),
        );
        put(&mut obj, tags::PATIENT_NAME, VR::PN, s("Phantom^Lumenmesh"));
        put(&mut obj, tags::PATIENT_ID, VR::LO, s("LUMENMESH-PHANTOM"));
        put(&mut obj, tags::SLICE_THICKNESS, VR::DS, s(&ds(sz)));
        put(&mut obj, tags::STUDY_INSTANCE_UID, VR::UI, s(&study_uid));
        put(&mut obj, tags::SERIES_INSTANCE_UID, VR::UI, s(&series_uid));
        put(&mut obj, tags::SERIES_NUMBER, VR::IS, s("1"));
        put(
            &mut obj,
            tags::INSTANCE_NUMBER,
            VR::IS,
            s(&(k + 1).to_string()),
        );
        put(
            &mut obj,
            tags::IMAGE_POSITION_PATIENT,
            VR::DS,
            ds_multi(&ipp.to_array()),
        );
        put(
            &mut obj,
            tags::IMAGE_ORIENTATION_PATIENT,
            VR::DS,
            ds_multi(&iop),
        );
        put(
            &mut obj,
            tags::FRAME_OF_REFERENCE_UID,
            VR::UI,
            s(&frame_uid),
        );
        put(
            &mut obj,
            tags::SAMPLES_PER_PIXEL,
            VR::US,
            PrimitiveValue::from(1u16),
        );
        put(
            &mut obj,
            tags::PHOTOMETRIC_INTERPRETATION,
            VR::CS,
            s("MONOCHROME2"),
        );
        put(
            &mut obj,
            tags::ROWS,
            VR::US,
            PrimitiveValue::from(spec.height as u16),
        );
        put(
            &mut obj,
            tags::COLUMNS,
            VR::US,
            PrimitiveValue::from(spec.width as u16),
        );
        put(&mut obj, tags::PIXEL_SPACING, VR::DS, ds_multi(&[sy, sx]));
        put(
            &mut obj,
            tags::BITS_ALLOCATED,
            VR::US,
            PrimitiveValue::from(16u16),
        );
        put(
            &mut obj,
            tags::BITS_STORED,
            VR::US,
            PrimitiveValue::from(16u16),
        );
        put(
            &mut obj,
            tags::HIGH_BIT,
            VR::US,
            PrimitiveValue::from(15u16),
        );
        put(
            &mut obj,
            tags::PIXEL_REPRESENTATION,
            VR::US,
            PrimitiveValue::from(0u16),
        );
        put(&mut obj, tags::WINDOW_CENTER, VR::DS, s("165"));
        put(&mut obj, tags::WINDOW_WIDTH, VR::DS, s("600"));
        put(
            &mut obj,
            tags::RESCALE_INTERCEPT,
            VR::DS,
            s(&ds(-CT_STORAGE_OFFSET_HU)),
        );
        put(&mut obj, tags::RESCALE_SLOPE, VR::DS, s("1"));
        put(&mut obj, tags::RESCALE_TYPE, VR::LO, s("HU"));
        put(
            &mut obj,
            tags::PIXEL_DATA,
            VR::OW,
            PrimitiveValue::U16(SmallVec::from_vec(stored)),
        );
        edit(k, &mut obj);
        let name = format!("{:016x}.dcm", hash64(&format!("{series_uid}|file|{k}")));
        let path = dir.join(name);
        write_object(obj, transfer_syntax, &path, &mut buf)?;
        files.push(path);
    }
    Ok(files)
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
