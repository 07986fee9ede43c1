//! One DICOM file: opening it, its transfer syntax, the tags a slice
//! needs, and its pixels decoded to HU.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use dicom_core::value::DicomValueType;
use dicom_core::{DicomValue, PrimitiveValue, Tag};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTable, InMemDicomObject, OpenFileOptions};
use glam::DVec3;

use crate::core::error::{Error, Result};
use crate::intake::decode::MIN_SPACING_MM;
use crate::intake::dicom::ORIENTATION_TOLERANCE;

/// Explicit VR Big Endian (retired from the standard, still met in archives).
pub(crate) const EXPLICIT_VR_BIG_ENDIAN: &str = "1.2.840.10008.1.2.2";

/// The transfer syntaxes read: uncompressed, native pixel data.
pub(crate) const READABLE_SYNTAXES: [(&str, &str); 3] = [
    (uids::IMPLICIT_VR_LITTLE_ENDIAN, "Implicit VR Little Endian"),
    (uids::EXPLICIT_VR_LITTLE_ENDIAN, "Explicit VR Little Endian"),
    (EXPLICIT_VR_BIG_ENDIAN, "Explicit VR Big Endian"),
];

/// What one file says about its slice.
#[derive(Debug, Clone)]
pub(crate) struct SliceMeta {
    pub(crate) rows: usize,
    pub(crate) columns: usize,
    /// PixelSpacing as stored: [row spacing (sy), column spacing (sx)].
    pub(crate) pixel_spacing: [f64; 2],
    /// Unit row and column directions (ImageOrientationPatient).
    pub(crate) row_dir: DVec3,
    pub(crate) col_dir: DVec3,
    pub(crate) position: DVec3,
    pub(crate) bits_allocated: u16,
    pub(crate) bits_stored: u16,
    pub(crate) signed: bool,
    pub(crate) slope: f64,
    pub(crate) intercept: f64,
    pub(crate) big_endian: bool,
    /// SpacingBetweenSlices, else SliceThickness: only for a single slice.
    pub(crate) nominal_spacing: Option<f64>,
}

/// One candidate file of a folder.
pub(crate) struct Entry {
    pub(crate) path: PathBuf,
    pub(crate) uid: String,
    pub(crate) meta: Result<SliceMeta>,
}

pub(crate) fn uid_label(uid: &str) -> Cow<'_, str> {
    if uid.is_empty() {
        Cow::Borrowed("(no SeriesInstanceUID)")
    } else {
        Cow::Borrowed(uid)
    }
}

/// The full text of an error and its sources (dicom-rs puts the cause of a
/// parse failure in the source chain).
pub(crate) fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let t = c.to_string();
        if !s.contains(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        cur = c.source();
    }
    s
}

/// The transfer syntax of an opened file.
pub(crate) struct SyntaxInfo {
    pub(crate) uid: String,
    pub(crate) readable: bool,
    pub(crate) big_endian: bool,
}

pub(crate) fn syntax_name(uid: &str) -> &'static str {
    if let Some((_, name)) = READABLE_SYNTAXES.iter().find(|(u, _)| *u == uid) {
        return name;
    }
    match uid {
        "1.2.840.10008.1.2.1.99" => "Deflated Explicit VR Little Endian",
        "1.2.840.10008.1.2.5" => "RLE Lossless",
        "1.2.840.10008.1.2.4.50" => "JPEG Baseline (Process 1)",
        "1.2.840.10008.1.2.4.51" => "JPEG Extended (Process 2 & 4)",
        "1.2.840.10008.1.2.4.57" => "JPEG Lossless, Non-Hierarchical (Process 14)",
        "1.2.840.10008.1.2.4.70" => "JPEG Lossless, First-Order Prediction",
        "1.2.840.10008.1.2.4.80" => "JPEG-LS Lossless",
        "1.2.840.10008.1.2.4.81" => "JPEG-LS Near-Lossless",
        "1.2.840.10008.1.2.4.90" => "JPEG 2000 (Lossless Only)",
        "1.2.840.10008.1.2.4.91" => "JPEG 2000",
        "1.2.840.10008.1.2.4.201" => "HTJ2K (Lossless Only)",
        "1.2.840.10008.1.2.4.202" => "HTJ2K (Lossless RPCL)",
        "1.2.840.10008.1.2.4.203" => "HTJ2K",
        _ if uid.starts_with("1.2.840.10008.1.2.4.") => "a compressed transfer syntax",
        _ => "an unknown transfer syntax",
    }
}

pub(crate) type DicomFile = dicom_object::DefaultDicomObject;

/// Parses a DICOM Part 10 file held in `bytes`. With `pixels` false, or for
/// a transfer syntax that is not read, the data set is read up to (not
/// including) PixelData.
pub(crate) fn open_object(
    path: &Path,
    bytes: &[u8],
    pixels: bool,
) -> Result<(DicomFile, SyntaxInfo)> {
    let start = if bytes.len() >= 132 && &bytes[128..132] == b"DICM" {
        128
    } else if bytes.len() >= 4 && &bytes[..4] == b"DICM" {
        0
    } else {
        return Err(Error::bad_file(
            path,
            format!(
                "not a DICOM file: no DICM preamble ({} bytes; a DICOM Part 10 file has 128 bytes, then \"DICM\")",
                bytes.len()
            ),
        ));
    };
    let src = &bytes[start..];
    let meta = FileMetaTable::from_reader(src).map_err(|e| {
        Error::bad_file(
            path,
            format!(
                "invalid DICOM file meta group (truncated?): {}",
                error_chain(&e)
            ),
        )
    })?;
    let uid = meta.transfer_syntax().to_string();
    let readable = READABLE_SYNTAXES.iter().any(|(u, _)| *u == uid);
    let ts = SyntaxInfo {
        big_endian: uid == EXPLICIT_VR_BIG_ENDIAN,
        readable,
        uid,
    };
    let mut opts = OpenFileOptions::new().read_preamble(dicom_object::file::ReadPreamble::Never);
    if !(pixels && readable) {
        opts = opts.read_until(tags::PIXEL_DATA);
    }
    let obj = opts.from_reader(src).map_err(|e| {
        Error::bad_file(
            path,
            format!(
                "cannot parse the DICOM data set ({}; truncated or corrupt file?): {}",
                syntax_name(&ts.uid),
                error_chain(&e)
            ),
        )
    })?;
    Ok((obj, ts))
}

/// Reads one file of a folder: its series and what it says about its slice
/// (an error there is kept, and raised only if its series is chosen).
pub(crate) fn parse_entry(path: &Path, bytes: &[u8]) -> Result<Entry> {
    let (obj, ts) = match open_object(path, bytes, true) {
        Ok(x) => x,
        Err(full) => match open_object(path, bytes, false) {
            // the header reads: the file is truncated or broken in its pixel data
            Ok((obj, _)) => {
                return Ok(Entry {
                    path: path.to_path_buf(),
                    uid: series_uid_of(&obj),
                    meta: Err(full),
                });
            }
            Err(_) => return Err(full),
        },
    };
    let uid = series_uid_of(&obj);
    let meta = checked_meta(path, &obj, &ts, &uid);
    Ok(Entry {
        path: path.to_path_buf(),
        uid,
        meta,
    })
}

/// The checks of one fully parsed file (pixel data included) that [`scan`]
/// makes of every file of the series it reads: a SeriesInstanceUID (`uid`,
/// as [`series_uid_of`] gives it), the tags of [`slice_meta`], and all the
/// pixels there.
pub(crate) fn checked_meta(
    path: &Path,
    obj: &InMemDicomObject,
    ts: &SyntaxInfo,
    uid: &str,
) -> Result<SliceMeta> {
    if uid.is_empty() {
        return Err(missing(
            path,
            tags::SERIES_INSTANCE_UID,
            "SeriesInstanceUID",
        ));
    }
    let m = slice_meta(path, obj, ts)?;
    pixel_count(path, obj, &m)?;
    Ok(m)
}

pub(crate) fn series_uid_of(obj: &InMemDicomObject) -> String {
    obj.get(tags::SERIES_INSTANCE_UID)
        .map(|e| e.to_str().map(|s| s.trim().to_string()).unwrap_or_default())
        .unwrap_or_default()
}

pub(crate) fn missing(path: &Path, tag: Tag, name: &str) -> Error {
    Error::bad_file(path, format!("missing required tag {name} {tag}"))
}

pub(crate) fn element<'a>(
    path: &Path,
    obj: &'a InMemDicomObject,
    tag: Tag,
    name: &str,
) -> Result<&'a dicom_object::mem::InMemElement> {
    obj.get(tag).ok_or_else(|| missing(path, tag, name))
}

pub(crate) fn get_u16(path: &Path, obj: &InMemDicomObject, tag: Tag, name: &str) -> Result<u16> {
    element(path, obj, tag, name)?
        .to_int::<u16>()
        .map_err(|e| Error::bad_file(path, format!("{name} {tag} is empty or not a number: {e}")))
}

pub(crate) fn get_u16_opt(
    path: &Path,
    obj: &InMemDicomObject,
    tag: Tag,
    name: &str,
) -> Result<Option<u16>> {
    match obj.get(tag) {
        None => Ok(None),
        Some(e) if e.header().len.0 == 0 => Ok(None),
        Some(_) => get_u16(path, obj, tag, name).map(Some),
    }
}

pub(crate) fn get_f64s(
    path: &Path,
    obj: &InMemDicomObject,
    tag: Tag,
    name: &str,
    count: usize,
) -> Result<Vec<f64>> {
    let v = element(path, obj, tag, name)?
        .to_multi_float64()
        .map_err(|e| {
            Error::bad_file(path, format!("{name} {tag} is not a list of numbers: {e}"))
        })?;
    if v.len() != count || v.iter().any(|x| !x.is_finite()) {
        return Err(Error::bad_file(
            path,
            format!("{name} {tag} must hold {count} finite numbers (got {v:?})"),
        ));
    }
    Ok(v)
}

pub(crate) fn get_f64_opt(
    path: &Path,
    obj: &InMemDicomObject,
    tag: Tag,
    name: &str,
) -> Result<Option<f64>> {
    match obj.get(tag) {
        None => Ok(None),
        Some(e) if e.header().len.0 == 0 => Ok(None),
        Some(e) => {
            let v = e.to_float64().map_err(|err| {
                Error::bad_file(path, format!("{name} {tag} is not a number: {err}"))
            })?;
            if v.is_finite() {
                Ok(Some(v))
            } else {
                Err(Error::bad_file(path, format!("{name} {tag} is not finite")))
            }
        }
    }
}

/// Validates the tags of one file that the voxel frame and the decoding
/// need.
pub(crate) fn slice_meta(
    path: &Path,
    obj: &InMemDicomObject,
    ts: &SyntaxInfo,
) -> Result<SliceMeta> {
    check_image_kind(path, obj, ts)?;
    let rows = get_u16(path, obj, tags::ROWS, "Rows")? as usize;
    let columns = get_u16(path, obj, tags::COLUMNS, "Columns")? as usize;
    if rows == 0 || columns == 0 {
        return Err(Error::bad_file(
            path,
            format!("an empty image ({columns} × {rows})"),
        ));
    }
    let format = pixel_format(path, obj)?;
    let plane = plane_geometry(path, obj)?;
    let slope = get_f64_opt(path, obj, tags::RESCALE_SLOPE, "RescaleSlope")?.unwrap_or(1.0);
    if slope == 0.0 {
        return Err(Error::bad_file(path, "RescaleSlope is 0"));
    }
    let intercept =
        get_f64_opt(path, obj, tags::RESCALE_INTERCEPT, "RescaleIntercept")?.unwrap_or(0.0);
    let nominal_spacing = get_f64_opt(
        path,
        obj,
        tags::SPACING_BETWEEN_SLICES,
        "SpacingBetweenSlices",
    )?
    .or(get_f64_opt(
        path,
        obj,
        tags::SLICE_THICKNESS,
        "SliceThickness",
    )?)
    .filter(|&s| s >= MIN_SPACING_MM);
    if obj.get(tags::PIXEL_DATA).is_none() {
        return Err(missing(path, tags::PIXEL_DATA, "PixelData"));
    }
    Ok(SliceMeta {
        rows,
        columns,
        pixel_spacing: plane.pixel_spacing,
        row_dir: plane.row_dir,
        col_dir: plane.col_dir,
        position: plane.position,
        bits_allocated: format.bits_allocated,
        bits_stored: format.bits_stored,
        signed: format.signed,
        slope,
        intercept,
        big_endian: ts.big_endian,
        nominal_spacing,
    })
}

/// A file lumenmesh can read at all: an uncompressed transfer syntax, one
/// grey channel, one frame.
fn check_image_kind(path: &Path, obj: &InMemDicomObject, ts: &SyntaxInfo) -> Result<()> {
    let bad = |m: String| Error::bad_file(path, m);
    if !ts.readable {
        return Err(bad(format!(
            "transfer syntax {} ({}) is not supported: lumenmesh reads uncompressed \
             Implicit VR Little Endian, Explicit VR Little Endian and Explicit VR Big Endian \
             (decompress the series first, e.g. with `gdcmconv --raw` or `dcmdjpeg`)",
            ts.uid,
            syntax_name(&ts.uid)
        )));
    }
    let samples = get_u16(path, obj, tags::SAMPLES_PER_PIXEL, "SamplesPerPixel")?;
    if samples != 1 {
        return Err(bad(format!(
            "SamplesPerPixel is {samples}: only single-channel (grey) images are read"
        )));
    }
    if let Some(e) = obj.get(tags::PHOTOMETRIC_INTERPRETATION) {
        let p = e.to_str().map(|s| s.trim().to_string()).unwrap_or_default();
        if !p.is_empty() && p != "MONOCHROME2" && p != "MONOCHROME1" {
            return Err(bad(format!(
                "PhotometricInterpretation {p} is not supported (MONOCHROME1/2 only)"
            )));
        }
    }
    if let Some(e) = obj.get(tags::NUMBER_OF_FRAMES) {
        let frames = e.to_int::<i64>().unwrap_or(1);
        if frames > 1 {
            return Err(bad(format!(
                "a multi-frame file ({frames} frames): only single-frame slices are read"
            )));
        }
    }
    Ok(())
}

/// How a file stores its pixels.
struct PixelFormat {
    bits_allocated: u16,
    bits_stored: u16,
    signed: bool,
}

/// The pixel format: 8- or 16-bit words, the stored bits low-aligned.
fn pixel_format(path: &Path, obj: &InMemDicomObject) -> Result<PixelFormat> {
    let bad = |m: String| Error::bad_file(path, m);
    let bits_allocated = get_u16(path, obj, tags::BITS_ALLOCATED, "BitsAllocated")?;
    if bits_allocated != 8 && bits_allocated != 16 {
        return Err(bad(format!(
            "BitsAllocated is {bits_allocated}: only 8- and 16-bit pixels are read"
        )));
    }
    let bits_stored =
        get_u16_opt(path, obj, tags::BITS_STORED, "BitsStored")?.unwrap_or(bits_allocated);
    if bits_stored == 0 || bits_stored > bits_allocated {
        return Err(bad(format!(
            "BitsStored {bits_stored} does not fit BitsAllocated {bits_allocated}"
        )));
    }
    if let Some(high) = get_u16_opt(path, obj, tags::HIGH_BIT, "HighBit")?
        && high != bits_stored - 1
    {
        return Err(bad(format!(
            "HighBit {high} with BitsStored {bits_stored}: only HighBit = BitsStored − 1 is read"
        )));
    }
    let repr = get_u16(path, obj, tags::PIXEL_REPRESENTATION, "PixelRepresentation")?;
    if repr > 1 {
        return Err(bad(format!(
            "PixelRepresentation {repr} (must be 0, unsigned, or 1, signed)"
        )));
    }
    Ok(PixelFormat {
        bits_allocated,
        bits_stored,
        signed: repr == 1,
    })
}

/// Where a slice lies in the patient frame.
struct PlaneGeometry {
    /// As stored: [row spacing (sy), column spacing (sx)], mm.
    pixel_spacing: [f64; 2],
    row_dir: DVec3,
    col_dir: DVec3,
    position: DVec3,
}

/// PixelSpacing, ImageOrientationPatient (checked orthonormal) and
/// ImagePositionPatient.
fn plane_geometry(path: &Path, obj: &InMemDicomObject) -> Result<PlaneGeometry> {
    let bad = |m: String| Error::bad_file(path, m);
    let ps = get_f64s(path, obj, tags::PIXEL_SPACING, "PixelSpacing", 2)?;
    if ps.iter().any(|&s| s < MIN_SPACING_MM) {
        return Err(bad(format!(
            "PixelSpacing {ps:?} mm: each spacing must be ≥ {MIN_SPACING_MM} mm"
        )));
    }
    let iop = get_f64s(
        path,
        obj,
        tags::IMAGE_ORIENTATION_PATIENT,
        "ImageOrientationPatient",
        6,
    )?;
    let row = DVec3::new(iop[0], iop[1], iop[2]);
    let col = DVec3::new(iop[3], iop[4], iop[5]);
    if (row.length() - 1.0).abs() > ORIENTATION_TOLERANCE
        || (col.length() - 1.0).abs() > ORIENTATION_TOLERANCE
        || row.normalize().dot(col.normalize()).abs() > ORIENTATION_TOLERANCE
    {
        return Err(bad(format!(
            "ImageOrientationPatient {iop:?} is not two orthogonal unit vectors"
        )));
    }
    let ipp = get_f64s(
        path,
        obj,
        tags::IMAGE_POSITION_PATIENT,
        "ImagePositionPatient",
        3,
    )?;
    Ok(PlaneGeometry {
        pixel_spacing: [ps[0], ps[1]],
        row_dir: row.normalize(),
        col_dir: col.normalize(),
        position: DVec3::new(ipp[0], ipp[1], ipp[2]),
    })
}

/// The stored samples of a slice, as they come out of the parser.
pub(crate) enum Samples<'a> {
    Words(&'a [u16]),
    Bytes(&'a [u8]),
}

pub(crate) fn samples<'a>(
    path: &Path,
    obj: &'a InMemDicomObject,
    m: &SliceMeta,
) -> Result<Samples<'a>> {
    let e = element(path, obj, tags::PIXEL_DATA, "PixelData")?;
    match e.value() {
        DicomValue::Primitive(PrimitiveValue::U16(v)) => Ok(Samples::Words(v)),
        DicomValue::Primitive(PrimitiveValue::U8(v)) => Ok(Samples::Bytes(v)),
        DicomValue::Primitive(PrimitiveValue::Empty) => Err(Error::bad_file(
            path,
            "PixelData (7FE0,0010) is empty (truncated file?)",
        )),
        DicomValue::PixelSequence(_) => Err(Error::bad_file(
            path,
            "PixelData is encapsulated (compressed) although the transfer syntax is not",
        )),
        other => Err(Error::bad_file(
            path,
            format!(
                "PixelData of an unexpected type ({:?}, BitsAllocated {})",
                other.value_type(),
                m.bits_allocated
            ),
        )),
    }
}

/// Checks that PixelData holds `rows × columns` pixels (one trailing pad
/// byte allowed) and returns that count.
pub(crate) fn pixel_count(path: &Path, obj: &InMemDicomObject, m: &SliceMeta) -> Result<usize> {
    let n = m.rows * m.columns;
    let bytes = match samples(path, obj, m)? {
        Samples::Words(w) => w.len() * 2,
        Samples::Bytes(b) => b.len(),
    };
    let need = n * (m.bits_allocated as usize / 8);
    if bytes < need {
        return Err(Error::bad_file(
            path,
            format!(
                "PixelData holds {bytes} bytes, {need} expected for {} × {} pixels of {} bits (truncated file?)",
                m.columns, m.rows, m.bits_allocated
            ),
        ));
    }
    if bytes > need + 1 {
        return Err(Error::bad_file(
            path,
            format!(
                "PixelData holds {bytes} bytes, {need} expected for {} × {} pixels of {} bits \
                 (more than one frame?)",
                m.columns, m.rows, m.bits_allocated
            ),
        ));
    }
    Ok(n)
}

/// Decodes the pixels of a parsed slice into HU (see `read_hu`).
pub(crate) fn decode_pixels(
    path: &Path,
    obj: &InMemDicomObject,
    m: &SliceMeta,
    out: &mut Vec<f32>,
) -> Result<()> {
    let n = pixel_count(path, obj, m)?;
    let bits = m.bits_stored as u32;
    let mask: u32 = if bits >= 32 {
        u32::MAX
    } else {
        (1u32 << bits) - 1
    };
    let sign_bit = 1u32 << (bits - 1);
    let (slope, intercept) = (m.slope, m.intercept);
    let value = |raw: u32| -> f32 {
        let v = raw & mask;
        let v = if m.signed && v & sign_bit != 0 {
            v as i64 - (1i64 << bits)
        } else {
            v as i64
        };
        (v as f64 * slope + intercept) as f32
    };
    out.clear();
    out.reserve(n);
    match (samples(path, obj, m)?, m.bits_allocated) {
        (Samples::Words(w), 16) => out.extend(w[..n].iter().map(|&s| value(s as u32))),
        // 8-bit pixels in OW words: the words' little-endian bytes are the
        // pixels in order (PS3.5 §8.1.1, also for Big Endian's swapped OW)
        (Samples::Words(w), _) => out.extend(
            w.iter()
                .flat_map(|s| s.to_le_bytes())
                .take(n)
                .map(|b| value(b as u32)),
        ),
        (Samples::Bytes(b), 16) => out.extend(b[..2 * n].chunks_exact(2).map(|c| {
            let raw = if m.big_endian {
                u16::from_be_bytes([c[0], c[1]])
            } else {
                u16::from_le_bytes([c[0], c[1]])
            };
            value(raw as u32)
        })),
        (Samples::Bytes(b), _) => out.extend(b[..n].iter().map(|&s| value(s as u32))),
    }
    Ok(())
}
