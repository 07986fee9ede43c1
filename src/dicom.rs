//! DICOM intake: a folder of single-frame CT (or any monochrome) slices,
//! read with the dicom-rs crates, and a phantom writer in that format.
//!
//! [`scan`] reads every DICOM file of a folder (any order, any names),
//! picks one series, sorts its slices along the slice normal and checks
//! that they stack into the voxel frame of DESIGN §3: the same grid on
//! every slice, one orientation, evenly spaced positions on one line.
//! [`DicomSeries::read_hu`] then gives one slice's values in HU. The world
//! frame is DICOM's patient frame (LPS, mm): voxel `(i, j, k)` (column,
//! row, sorted slice) lies at `origin + rotation · (i·sx, j·sy, k·sz)`.
//!
//! Only uncompressed transfer syntaxes are read (Implicit VR Little Endian,
//! Explicit VR Little Endian, Explicit VR Big Endian); a compressed series
//! is refused with its transfer syntax named, so that a user can convert it
//! (e.g. `gdcmconv --raw`, `dcmdjpeg`) rather than get a wrong image.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use dicom_core::smallvec::SmallVec;
use dicom_core::value::DicomValueType;
use dicom_core::{DataElement, DicomValue, PrimitiveValue, Tag, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTable, FileMetaTableBuilder, InMemDicomObject, OpenFileOptions};
use glam::{DMat3, DVec3};

use crate::error::{Error, Result};
use crate::frame::WorldFrame;
use crate::phantom::{LUMEN_HU, PhantomSpec, TISSUE_HU, TubeTruth, render_slice};
use crate::series::{Dtype, MIN_SPACING_MM};

/// Name of the world frame of a DICOM series, as `report.json` gives it.
pub const FRAME_NAME: &str = "DICOM patient LPS, mm";

/// Slice positions may deviate from an even spacing by this fraction of the
/// spacing or by [`SPACING_TOLERANCE_MM`], whichever is larger; the same
/// bound (relative to the finer pixel spacing) holds for the in-plane drift
/// of the slice positions off the line along the slice normal.
pub const SPACING_TOLERANCE_REL: f64 = 0.01;
/// See [`SPACING_TOLERANCE_REL`], mm.
pub const SPACING_TOLERANCE_MM: f64 = 0.01;
/// Largest accepted |cosine| between the two ImageOrientationPatient
/// directions (and largest deviation of their lengths from 1), and the
/// largest per-component difference of orientations between files.
pub const ORIENTATION_TOLERANCE: f64 = 1e-3;

/// Explicit VR Big Endian (retired from the standard, still met in archives).
const EXPLICIT_VR_BIG_ENDIAN: &str = "1.2.840.10008.1.2.2";

/// The transfer syntaxes read: uncompressed, native pixel data.
const READABLE_SYNTAXES: [(&str, &str); 3] = [
    (uids::IMPLICIT_VR_LITTLE_ENDIAN, "Implicit VR Little Endian"),
    (uids::EXPLICIT_VR_LITTLE_ENDIAN, "Explicit VR Little Endian"),
    (EXPLICIT_VR_BIG_ENDIAN, "Explicit VR Big Endian"),
];

/// A series found by [`scan`]: its files sorted along the slice normal and
/// the geometry they share.
#[derive(Debug, Clone)]
pub struct DicomSeries {
    /// The series' files, sorted by position along the slice normal
    /// (increasing), so that `files[k]` is slice `k`.
    pub files: Vec<PathBuf>,
    /// Columns (pixels along i).
    pub width: usize,
    /// Rows (pixels along j).
    pub height: usize,
    /// `[sx, sy, sz]` mm: column spacing (PixelSpacing's second value),
    /// row spacing (its first value), and the slice spacing measured from
    /// the slice positions (not SliceThickness).
    pub spacing_mm: [f64; 3],
    /// Voxel frame → patient frame (LPS, mm): origin = ImagePositionPatient
    /// of slice 0; rotation columns = row direction (increasing column
    /// index i), column direction (increasing row index j), slice normal
    /// (increasing k). Right-handed and orthonormal.
    pub frame: WorldFrame,
    /// SeriesInstanceUID of the series read.
    pub series_uid: String,
    /// Every series in the folder: (SeriesInstanceUID, number of files),
    /// largest first (files without a SeriesInstanceUID count under "").
    pub series_found: Vec<(String, usize)>,
    slices: Vec<SliceMeta>,
}

/// What one file says about its slice.
#[derive(Debug, Clone)]
struct SliceMeta {
    rows: usize,
    columns: usize,
    /// PixelSpacing as stored: [row spacing (sy), column spacing (sx)].
    pixel_spacing: [f64; 2],
    /// Unit row and column directions (ImageOrientationPatient).
    row_dir: DVec3,
    col_dir: DVec3,
    position: DVec3,
    bits_allocated: u16,
    bits_stored: u16,
    signed: bool,
    slope: f64,
    intercept: f64,
    big_endian: bool,
    /// SpacingBetweenSlices, else SliceThickness: only for a single slice.
    nominal_spacing: Option<f64>,
}

/// One candidate file of a folder.
struct Entry {
    path: PathBuf,
    uid: String,
    meta: Result<SliceMeta>,
}

/// Reads the DICOM files of `dir` and returns the series `series_uid`, or
/// the one with the most files when `None` (ties: the smallest UID).
///
/// Files ending in `.dcm` (any case) must be DICOM Part 10 files; any other
/// file is read when it carries the `DICM` preamble and ignored otherwise
/// (`*.tmp` files, which writers rename when complete, are ignored).
/// Subfolders are not searched. Every file of every series is parsed, and
/// those of the chosen series in full (pixel data included), so a truncated
/// or inconsistent series is refused here, before any slice is processed.
///
/// # Errors
/// The folder is unreadable or holds no DICOM file; a `.dcm` file is not
/// DICOM or a file's header cannot be parsed; the requested series is
/// absent (the message lists the series found with their file counts).
/// In the chosen series: a truncated file; a compressed or unknown
/// transfer syntax (named); a missing or invalid required tag (Rows,
/// Columns, PixelSpacing, ImagePositionPatient, ImageOrientationPatient,
/// BitsAllocated, PixelRepresentation, SamplesPerPixel, PixelData);
/// SamplesPerPixel ≠ 1, BitsAllocated other than 8 or 16, multi-frame
/// files; files that disagree on Rows, Columns, PixelSpacing or
/// orientation; two slices at one position, slices off the line along the
/// normal, or uneven spacing (the two files are named). Every message
/// names the file (or the folder).
pub fn scan(dir: &Path, series_uid: Option<&str>) -> Result<DicomSeries> {
    let _span = tracing::debug_span!("dicom_scan", dir = %dir.display()).entered();
    let mut names: Vec<PathBuf> = Vec::new();
    let listing = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for item in listing {
        let item = item.map_err(|e| Error::io(dir, e))?;
        let path = item.path();
        let is_file =
            item.file_type().map_err(|e| Error::io(&path, e))?.is_file() || path.is_file();
        if is_file && !has_extension(&path, "tmp") {
            names.push(path);
        }
    }
    names.sort();
    let mut entries = Vec::new();
    for path in names {
        let bytes = if has_extension(&path, "dcm") {
            std::fs::read(&path).map_err(|e| Error::io(&path, e))?
        } else if has_preamble(&path)? {
            std::fs::read(&path).map_err(|e| Error::io(&path, e))?
        } else {
            continue;
        };
        entries.push(parse_entry(&path, &bytes)?);
    }
    if entries.is_empty() {
        return Err(Error::bad_file(
            dir,
            "no DICOM files (*.dcm, or files with the DICM preamble) in this folder",
        ));
    }
    let mut groups: BTreeMap<String, Vec<Entry>> = BTreeMap::new();
    for e in entries {
        groups.entry(e.uid.clone()).or_default().push(e);
    }
    let mut series_found: Vec<(String, usize)> =
        groups.iter().map(|(u, v)| (u.clone(), v.len())).collect();
    series_found.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    let chosen = match series_uid {
        Some(want) => {
            if !groups.contains_key(want) {
                let list: Vec<String> = series_found
                    .iter()
                    .map(|(u, n)| format!("{} ({n} files)", uid_label(u)))
                    .collect();
                return Err(Error::bad_file(
                    dir,
                    format!(
                        "no series with SeriesInstanceUID {want}; this folder holds: {}",
                        list.join(", ")
                    ),
                ));
            }
            want.to_string()
        }
        None => series_found[0].0.clone(),
    };
    let group = groups.remove(&chosen).unwrap_or_default();
    let mut slices = Vec::with_capacity(group.len());
    for e in group {
        let meta = e.meta?;
        slices.push((e.path, meta));
    }
    let series = assemble(dir, chosen, slices, series_found)?;
    tracing::debug!(
        files = series.files.len(),
        width = series.width,
        height = series.height,
        spacing_mm = ?series.spacing_mm,
        "DICOM series"
    );
    Ok(series)
}

impl DicomSeries {
    /// Number of slices.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// Whether the series has no slice (never, for a series from [`scan`]).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// Reads slice `k` (in sorted order) into `out` (cleared, then
    /// `width × height` values, row-major: i fastest), in HU: the stored
    /// values (signed or unsigned as PixelRepresentation says, masked to
    /// BitsStored) times RescaleSlope plus RescaleIntercept (1 and 0 when
    /// absent). For a series that is not CT the values are the modality's
    /// own units after the rescale.
    ///
    /// # Errors
    /// `k` out of range; the file is unreadable, truncated (e.g. PixelData
    /// shorter than Rows × Columns), or no longer matches what [`scan`]
    /// found (its grid or position changed). Messages name the file.
    pub fn read_hu(&self, k: usize, out: &mut Vec<f32>) -> Result<()> {
        let Some(path) = self.files.get(k) else {
            return Err(Error::Study(format!(
                "slice {k} requested from a DICOM series of {} slices",
                self.files.len()
            )));
        };
        // dynamic allocation: once per slice (the file's bytes and its
        // parsed data set)
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let (obj, ts) = open_object(path, &bytes, true)?;
        let meta = slice_meta(path, &obj, &ts)?;
        let known = &self.slices[k];
        if meta.rows != known.rows
            || meta.columns != known.columns
            || (meta.position - known.position).length() > SPACING_TOLERANCE_MM
        {
            return Err(Error::bad_file(
                path,
                "the file changed since the series was scanned (its grid or position differs)",
            ));
        }
        decode_pixels(path, &obj, &meta, out)
    }
}

/// Whether [`scan`] would read `path` as a DICOM file: a `.dcm` name (any
/// case), or any other name but `*.tmp` with the 128-byte preamble and
/// `DICM`. Unreadable files count as not DICOM here.
pub fn is_dicom_file(path: &Path) -> bool {
    if has_extension(path, "tmp") || !path.is_file() {
        return false;
    }
    has_extension(path, "dcm") || has_preamble(path).unwrap_or(false)
}

/// Whether a folder holds at least one file that [`scan`] reads (see
/// [`is_dicom_file`]); for telling a DICOM folder from a raw series.
pub fn holds_dicom(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|rd| rd.flatten().any(|e| is_dicom_file(&e.path())))
}

fn has_extension(path: &Path, ext: &str) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext))
}

/// Whether a file starts with the 128-byte preamble and `DICM`.
fn has_preamble(path: &Path) -> Result<bool> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut head = [0u8; 132];
    let mut got = 0;
    while got < head.len() {
        match f.read(&mut head[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(Error::io(path, e)),
        }
    }
    Ok(got == head.len() && &head[128..132] == b"DICM")
}

fn uid_label(uid: &str) -> Cow<'_, str> {
    if uid.is_empty() {
        Cow::Borrowed("(no SeriesInstanceUID)")
    } else {
        Cow::Borrowed(uid)
    }
}

/// The full text of an error and its sources (dicom-rs puts the cause of a
/// parse failure in the source chain).
fn error_chain(e: &dyn std::error::Error) -> String {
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
struct SyntaxInfo {
    uid: String,
    readable: bool,
    big_endian: bool,
}

fn syntax_name(uid: &str) -> &'static str {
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

type DicomFile = dicom_object::DefaultDicomObject;

/// Parses a DICOM Part 10 file held in `bytes`. With `pixels` false, or for
/// a transfer syntax that is not read, the data set is read up to (not
/// including) PixelData.
fn open_object(path: &Path, bytes: &[u8], pixels: bool) -> Result<(DicomFile, SyntaxInfo)> {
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
fn parse_entry(path: &Path, bytes: &[u8]) -> Result<Entry> {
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
    let meta = if uid.is_empty() {
        Err(missing(
            path,
            tags::SERIES_INSTANCE_UID,
            "SeriesInstanceUID",
        ))
    } else {
        slice_meta(path, &obj, &ts).and_then(|m| {
            // a full parse succeeded: check that the pixels are all there
            pixel_count(path, &obj, &m).map(|_| m)
        })
    };
    Ok(Entry {
        path: path.to_path_buf(),
        uid,
        meta,
    })
}

fn series_uid_of(obj: &InMemDicomObject) -> String {
    obj.get(tags::SERIES_INSTANCE_UID)
        .map(|e| e.to_str().map(|s| s.trim().to_string()).unwrap_or_default())
        .unwrap_or_default()
}

fn missing(path: &Path, tag: Tag, name: &str) -> Error {
    Error::bad_file(path, format!("missing required tag {name} {tag}"))
}

fn element<'a>(
    path: &Path,
    obj: &'a InMemDicomObject,
    tag: Tag,
    name: &str,
) -> Result<&'a dicom_object::mem::InMemElement> {
    obj.get(tag).ok_or_else(|| missing(path, tag, name))
}

fn get_u16(path: &Path, obj: &InMemDicomObject, tag: Tag, name: &str) -> Result<u16> {
    element(path, obj, tag, name)?
        .to_int::<u16>()
        .map_err(|e| Error::bad_file(path, format!("{name} {tag} is empty or not a number: {e}")))
}

fn get_u16_opt(path: &Path, obj: &InMemDicomObject, tag: Tag, name: &str) -> Result<Option<u16>> {
    match obj.get(tag) {
        None => Ok(None),
        Some(e) if e.header().len.0 == 0 => Ok(None),
        Some(_) => get_u16(path, obj, tag, name).map(Some),
    }
}

fn get_f64s(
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

fn get_f64_opt(path: &Path, obj: &InMemDicomObject, tag: Tag, name: &str) -> Result<Option<f64>> {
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
fn slice_meta(path: &Path, obj: &InMemDicomObject, ts: &SyntaxInfo) -> Result<SliceMeta> {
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
    let rows = get_u16(path, obj, tags::ROWS, "Rows")? as usize;
    let columns = get_u16(path, obj, tags::COLUMNS, "Columns")? as usize;
    if rows == 0 || columns == 0 {
        return Err(bad(format!("an empty image ({columns} × {rows})")));
    }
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
    let slope = get_f64_opt(path, obj, tags::RESCALE_SLOPE, "RescaleSlope")?.unwrap_or(1.0);
    if slope == 0.0 {
        return Err(bad("RescaleSlope is 0".into()));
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
        pixel_spacing: [ps[0], ps[1]],
        row_dir: row.normalize(),
        col_dir: col.normalize(),
        position: DVec3::new(ipp[0], ipp[1], ipp[2]),
        bits_allocated,
        bits_stored,
        signed: repr == 1,
        slope,
        intercept,
        big_endian: ts.big_endian,
        nominal_spacing,
    })
}

/// The stored samples of a slice, as they come out of the parser.
enum Samples<'a> {
    Words(&'a [u16]),
    Bytes(&'a [u8]),
}

fn samples<'a>(path: &Path, obj: &'a InMemDicomObject, m: &SliceMeta) -> Result<Samples<'a>> {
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
fn pixel_count(path: &Path, obj: &InMemDicomObject, m: &SliceMeta) -> Result<usize> {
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
fn decode_pixels(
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

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// Sorts the slices of one series along the normal and checks that they
/// stack into one voxel grid.
fn assemble(
    dir: &Path,
    series_uid: String,
    mut slices: Vec<(PathBuf, SliceMeta)>,
    series_found: Vec<(String, usize)>,
) -> Result<DicomSeries> {
    let Some((first_path, first)) = slices.first().cloned() else {
        return Err(Error::bad_file(dir, "the series has no files"));
    };
    for (path, m) in &slices[1..] {
        let differs = |what: &str, a: String, b: String| {
            Error::bad_file(
                path,
                format!(
                    "{what} {a} differs from {b} in {} (same series)",
                    file_name(&first_path)
                ),
            )
        };
        if (m.rows, m.columns) != (first.rows, first.columns) {
            return Err(differs(
                "Rows × Columns",
                format!("{} × {}", m.rows, m.columns),
                format!("{} × {}", first.rows, first.columns),
            ));
        }
        let tol = |a: f64| 1e-6 * a.abs().max(1.0);
        if (0..2).any(|q| {
            (m.pixel_spacing[q] - first.pixel_spacing[q]).abs() > tol(first.pixel_spacing[q])
        }) {
            return Err(differs(
                "PixelSpacing",
                format!("{:?}", m.pixel_spacing),
                format!("{:?}", first.pixel_spacing),
            ));
        }
        if (m.row_dir - first.row_dir).abs().max_element() > ORIENTATION_TOLERANCE
            || (m.col_dir - first.col_dir).abs().max_element() > ORIENTATION_TOLERANCE
        {
            return Err(differs(
                "ImageOrientationPatient",
                format!("{:?} {:?}", m.row_dir, m.col_dir),
                format!("{:?} {:?}", first.row_dir, first.col_dir),
            ));
        }
    }
    // an exactly orthonormal, right-handed frame from the first file's IOP
    let row = first.row_dir;
    let col = (first.col_dir - row * row.dot(first.col_dir)).normalize();
    let normal = row.cross(col);
    let along = |m: &SliceMeta| m.position.dot(normal);
    slices.sort_by(|a, b| along(&a.1).total_cmp(&along(&b.1)));
    let [sy, sx] = first.pixel_spacing;
    let sz = if slices.len() == 1 {
        first.nominal_spacing.ok_or_else(|| {
            Error::bad_file(
                &first_path,
                "a single slice without SpacingBetweenSlices or SliceThickness: \
                 its slice spacing is unknown",
            )
        })?
    } else {
        let d0 = along(&slices[0].1);
        let d1 = along(&slices[slices.len() - 1].1);
        (d1 - d0) / (slices.len() - 1) as f64
    };
    // gaps are checked against the median gap, so that the error names the
    // pair around a missing or misplaced slice; the spacing reported is the
    // mean (all gaps within the tolerance of the median)
    let mut gaps: Vec<f64> = slices
        .windows(2)
        .map(|w| along(&w[1].1) - along(&w[0].1))
        .collect();
    gaps.sort_by(f64::total_cmp);
    let typical = gaps.get(gaps.len() / 2).copied().unwrap_or(sz);
    let gap_tol = (SPACING_TOLERANCE_REL * typical).max(SPACING_TOLERANCE_MM);
    let drift_tol = (SPACING_TOLERANCE_REL * sx.min(sy)).max(SPACING_TOLERANCE_MM);
    let p0 = slices[0].1.position;
    for w in slices.windows(2) {
        let (pa, a) = (&w[0].0, &w[0].1);
        let (pb, b) = (&w[1].0, &w[1].1);
        let gap = along(b) - along(a);
        if gap < gap_tol.min(0.5 * typical) {
            return Err(Error::bad_file(
                pb,
                format!(
                    "{} and {} are at the same slice position ({:.4} mm apart along the normal): \
                     duplicate slices or two stacks in one series",
                    file_name(pa),
                    file_name(pb),
                    gap
                ),
            ));
        }
        if (gap - typical).abs() > gap_tol {
            return Err(Error::bad_file(
                pb,
                format!(
                    "uneven slice spacing: {} and {} are {gap:.4} mm apart, the series' usual \
                     (median) spacing is {typical:.4} mm (tolerance ±{gap_tol:.4} mm; a missing \
                     or misplaced slice?)",
                    file_name(pa),
                    file_name(pb),
                ),
            ));
        }
    }
    for (path, m) in &slices {
        let off = m.position - p0;
        let drift = (off - normal * off.dot(normal)).length();
        if drift > drift_tol {
            return Err(Error::bad_file(
                path,
                format!(
                    "slice position is {drift:.4} mm off the line along the slice normal through {} \
                     (tolerance {drift_tol:.4} mm): a tilted-gantry or non-stacked series",
                    file_name(&slices[0].0)
                ),
            ));
        }
    }
    let frame = WorldFrame {
        name: FRAME_NAME.into(),
        rotation: DMat3::from_cols(row, col, normal),
        origin_mm: p0,
    };
    let (files, slices): (Vec<PathBuf>, Vec<SliceMeta>) = slices.into_iter().unzip();
    Ok(DicomSeries {
        files,
        width: first.columns,
        height: first.rows,
        spacing_mm: [sx, sy, sz],
        frame,
        series_uid,
        series_found,
        slices,
    })
}

// ---------------------------------------------------------------------------
// Phantom writer

/// Stored value offset of the phantom's CT: stored = HU + 1024, unsigned.
const STORED_OFFSET_HU: f64 = 1024.0;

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
    let frame = WorldFrame {
        name: FRAME_NAME.into(),
        rotation: DMat3::IDENTITY,
        origin_mm: DVec3::from_array(origin_mm),
    };
    write_phantom_in(spec, truth, dir, &frame)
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

/// Checks that a rotation is orthonormal (and, if `right_handed`, proper).
pub(crate) fn check_rotation(r: &DMat3, right_handed: bool) -> Result<()> {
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
                (hu.round() + STORED_OFFSET_HU).clamp(0.0, 65535.0) as u16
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
            s(&ds(-STORED_OFFSET_HU)),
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
mod tests {
    use super::*;
    use crate::phantom::Preset;

    fn small_spec(dtype: Dtype) -> PhantomSpec {
        let mut spec = PhantomSpec::new(Preset::Straight);
        spec.width = 48;
        spec.height = 48;
        spec.slices = 30;
        spec.dtype = dtype;
        spec
    }

    const ORIGIN: [f64; 3] = [-120.3, 85.25, -402.5];

    fn identity_frame() -> WorldFrame {
        WorldFrame {
            name: FRAME_NAME.into(),
            rotation: DMat3::IDENTITY,
            origin_mm: DVec3::from_array(ORIGIN),
        }
    }

    fn name_of(p: &Path) -> String {
        file_name(p)
    }

    /// Every slice reads back as the phantom's rendered HU, rounded.
    fn assert_slices_match(series: &DicomSeries, spec: &PhantomSpec, truth: &TubeTruth) {
        let (mut vals, mut hu) = (Vec::new(), Vec::new());
        for k in 0..spec.slices {
            render_slice(spec, truth, k, &mut vals);
            series.read_hu(k, &mut hu).unwrap();
            assert_eq!(hu.len(), spec.width * spec.height);
            for (p, (&want, &got)) in vals.iter().zip(&hu).enumerate() {
                let want = match spec.dtype {
                    Dtype::U8 if want > 127.5 => LUMEN_HU,
                    Dtype::U8 => TISSUE_HU,
                    _ => want.round(),
                };
                assert_eq!(got as f64, want, "slice {k} pixel {p}");
            }
        }
    }

    #[test]
    fn a_phantom_series_reads_back_sorted_with_its_geometry_and_hu() {
        let dir = tempfile::tempdir().unwrap();
        let spec = small_spec(Dtype::I16);
        let truth = TubeTruth::new(&spec);
        write_phantom(&spec, &truth, dir.path(), ORIGIN).unwrap();
        // a non-DICOM file and an extensionless DICOM file are handled
        std::fs::write(dir.path().join("notes.txt"), "not DICOM").unwrap();
        std::fs::write(dir.path().join("README"), "not DICOM either").unwrap();
        let mut names: Vec<PathBuf> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| has_extension(p, "dcm"))
            .collect();
        names.sort();
        std::fs::rename(&names[3], dir.path().join("IM_0004")).unwrap();

        assert!(holds_dicom(dir.path()));
        assert!(is_dicom_file(&dir.path().join("IM_0004")));
        assert!(!is_dicom_file(&dir.path().join("README")));
        let s = scan(dir.path(), None).unwrap();
        assert_eq!(s.len(), 30);
        assert_eq!((s.width, s.height), (48, 48));
        for (a, b) in s.spacing_mm.iter().zip(spec.spacing_mm) {
            assert!((a - b).abs() < 1e-9, "{:?}", s.spacing_mm);
        }
        assert!((s.frame.origin_mm - DVec3::from_array(ORIGIN)).length() < 1e-9);
        assert!(s.frame.rotation.abs_diff_eq(DMat3::IDENTITY, 1e-12));
        assert_eq!(s.frame.name, FRAME_NAME);
        assert!(!s.frame.mirrors());
        for w in s.slices.windows(2) {
            assert!(w[1].position.z > w[0].position.z);
        }
        // the names were shuffled: sorting by name is not sorting by position
        let mut by_name = s.files.clone();
        by_name.sort();
        assert_ne!(by_name, s.files);
        assert!(s.files.iter().any(|p| name_of(p) == "IM_0004"));
        assert_eq!(s.series_found.len(), 1);
        assert_slices_match(&s, &spec, &truth);
        // the frame maps voxel (i, j, k) onto slice k's IPP + i·sx·row + j·sy·col
        let p = s.frame.point(DVec3::new(3.0 * 0.6, 5.0 * 0.6, 7.0));
        let want = DVec3::from_array(ORIGIN) + DVec3::new(1.8, 3.0, 7.0);
        assert!((p - want).length() < 1e-9);
        let mut out = Vec::new();
        assert!(s.read_hu(30, &mut out).is_err());
    }

    #[test]
    fn an_oblique_orientation_round_trips_as_the_frame() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::U16);
        spec.slices = 12;
        let truth = TubeTruth::new(&spec);
        let rot = DMat3::from_quat(glam::DQuat::from_axis_angle(
            DVec3::new(1.0, 2.0, 3.0).normalize(),
            0.7,
        ));
        let frame = WorldFrame {
            name: FRAME_NAME.into(),
            rotation: rot,
            origin_mm: DVec3::from_array(ORIGIN),
        };
        write_phantom_in(&spec, &truth, dir.path(), &frame).unwrap();
        let s = scan(dir.path(), None).unwrap();
        assert!(s.frame.rotation.abs_diff_eq(rot, 1e-12));
        assert!((s.frame.origin_mm - frame.origin_mm).length() < 1e-9);
        assert!((s.spacing_mm[2] - 1.0).abs() < 1e-9);
        assert_slices_match(&s, &spec, &truth);
        // a left-handed rotation is refused for writing
        let mirrored = WorldFrame {
            rotation: DMat3::from_diagonal(DVec3::new(1.0, 1.0, -1.0)),
            ..frame
        };
        assert!(write_phantom_in(&spec, &truth, dir.path(), &mirrored).is_err());
    }

    #[test]
    fn implicit_little_and_explicit_big_endian_read_the_same() {
        for ts in [uids::IMPLICIT_VR_LITTLE_ENDIAN, EXPLICIT_VR_BIG_ENDIAN] {
            let dir = tempfile::tempdir().unwrap();
            let mut spec = small_spec(Dtype::I16);
            spec.slices = 6;
            let truth = TubeTruth::new(&spec);
            write_series(
                &spec,
                &truth,
                dir.path(),
                &identity_frame(),
                ts,
                &mut |_, _| {},
            )
            .unwrap();
            let s = scan(dir.path(), None).unwrap();
            assert_slices_match(&s, &spec, &truth);
        }
    }

    #[test]
    fn a_mask_is_written_as_lumen_and_tissue_hu() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::U8);
        spec.slices = 8;
        let truth = TubeTruth::new(&spec);
        write_phantom(&spec, &truth, dir.path(), ORIGIN).unwrap();
        let s = scan(dir.path(), None).unwrap();
        assert_slices_match(&s, &spec, &truth);
    }

    #[test]
    fn signed_and_eight_bit_pixels_decode() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::I16);
        spec.width = 4;
        spec.height = 2;
        spec.slices = 2;
        let truth = TubeTruth::new(&spec);
        // slice 0: signed 12-bit in 16 (sign-extended from bit 11); slice 1: 8-bit
        write_series(
            &spec,
            &truth,
            dir.path(),
            &identity_frame(),
            uids::EXPLICIT_VR_LITTLE_ENDIAN,
            &mut |k, o| {
                if k == 0 {
                    let raw: Vec<u16> = [-5i16, 0, 7, -2048, 2047, 1, -1, 100]
                        .iter()
                        .map(|&v| (v as u16) & 0x0FFF)
                        .collect();
                    put(
                        o,
                        tags::PIXEL_DATA,
                        VR::OW,
                        PrimitiveValue::U16(SmallVec::from_vec(raw)),
                    );
                    put(o, tags::BITS_STORED, VR::US, PrimitiveValue::from(12u16));
                    put(o, tags::HIGH_BIT, VR::US, PrimitiveValue::from(11u16));
                    put(
                        o,
                        tags::PIXEL_REPRESENTATION,
                        VR::US,
                        PrimitiveValue::from(1u16),
                    );
                    put(o, tags::RESCALE_SLOPE, VR::DS, PrimitiveValue::from("2"));
                    put(
                        o,
                        tags::RESCALE_INTERCEPT,
                        VR::DS,
                        PrimitiveValue::from("10"),
                    );
                } else {
                    put(
                        o,
                        tags::PIXEL_DATA,
                        VR::OB,
                        PrimitiveValue::from(vec![0u8, 1, 2, 3, 250, 251, 252, 255]),
                    );
                    put(o, tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(8u16));
                    put(o, tags::BITS_STORED, VR::US, PrimitiveValue::from(8u16));
                    put(o, tags::HIGH_BIT, VR::US, PrimitiveValue::from(7u16));
                    put(
                        o,
                        tags::RESCALE_INTERCEPT,
                        VR::DS,
                        PrimitiveValue::from("0"),
                    );
                }
            },
        )
        .unwrap();
        let s = scan(dir.path(), None).unwrap();
        let mut hu = Vec::new();
        s.read_hu(0, &mut hu).unwrap();
        assert_eq!(hu, [0.0, 10.0, 24.0, -4086.0, 4104.0, 12.0, 8.0, 210.0]);
        s.read_hu(1, &mut hu).unwrap();
        assert_eq!(hu, [0.0, 1.0, 2.0, 3.0, 250.0, 251.0, 252.0, 255.0]);
    }

    fn scan_err(dir: &Path, uid: Option<&str>) -> String {
        match scan(dir, uid) {
            Ok(s) => panic!("scan accepted a bad series ({} files)", s.len()),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_truncated_file_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::I16);
        spec.slices = 5;
        let truth = TubeTruth::new(&spec);
        let files = write_series(
            &spec,
            &truth,
            dir.path(),
            &identity_frame(),
            uids::EXPLICIT_VR_LITTLE_ENDIAN,
            &mut |_, _| {},
        )
        .unwrap();
        let bytes = std::fs::read(&files[2]).unwrap();
        std::fs::write(&files[2], &bytes[..bytes.len() - 1000]).unwrap();
        let msg = scan_err(dir.path(), None);
        assert!(msg.contains(&name_of(&files[2])), "{msg}");
        assert!(msg.contains("truncated"), "{msg}");
        // truncated in its header
        std::fs::write(&files[2], &bytes[..200]).unwrap();
        let msg = scan_err(dir.path(), None);
        assert!(msg.contains(&name_of(&files[2])), "{msg}");
        // and a file truncated after the scan fails read_hu by name
        std::fs::write(&files[2], &bytes).unwrap();
        let s = scan(dir.path(), None).unwrap();
        let k = s.files.iter().position(|p| p == &files[2]).unwrap();
        std::fs::write(&files[2], &bytes[..bytes.len() - 10]).unwrap();
        let mut out = Vec::new();
        let msg = s.read_hu(k, &mut out).unwrap_err().to_string();
        assert!(msg.contains(&name_of(&files[2])), "{msg}");
        // a .dcm that is not DICOM at all
        std::fs::write(&files[2], b"hello").unwrap();
        let msg = scan_err(dir.path(), None);
        assert!(
            msg.contains(&name_of(&files[2])) && msg.contains("DICM"),
            "{msg}"
        );
    }

    #[test]
    fn missing_tags_are_named_with_the_file() {
        for (tag, name) in [
            (tags::PIXEL_SPACING, "PixelSpacing"),
            (tags::IMAGE_POSITION_PATIENT, "ImagePositionPatient"),
            (tags::ROWS, "Rows"),
            (tags::PIXEL_DATA, "PixelData"),
        ] {
            let dir = tempfile::tempdir().unwrap();
            let mut spec = small_spec(Dtype::I16);
            spec.slices = 4;
            let truth = TubeTruth::new(&spec);
            let files = write_series(
                &spec,
                &truth,
                dir.path(),
                &identity_frame(),
                uids::EXPLICIT_VR_LITTLE_ENDIAN,
                &mut |k, o| {
                    if k == 1 {
                        o.remove_element(tag);
                    }
                },
            )
            .unwrap();
            let msg = scan_err(dir.path(), None);
            assert!(msg.contains(&name_of(&files[1])), "{msg}");
            assert!(msg.contains(name), "{msg}");
        }
    }

    #[test]
    fn unsupported_pixel_formats_are_refused() {
        let cases: [(Tag, PrimitiveValue, &str); 3] = [
            (
                tags::SAMPLES_PER_PIXEL,
                PrimitiveValue::from(3u16),
                "SamplesPerPixel",
            ),
            (
                tags::BITS_ALLOCATED,
                PrimitiveValue::from(32u16),
                "BitsAllocated",
            ),
            (tags::PIXEL_SPACING, ds_multi(&[0.6, 0.7]), "PixelSpacing"),
        ];
        for (tag, value, name) in cases {
            let dir = tempfile::tempdir().unwrap();
            let mut spec = small_spec(Dtype::I16);
            spec.slices = 3;
            let truth = TubeTruth::new(&spec);
            let files = write_series(
                &spec,
                &truth,
                dir.path(),
                &identity_frame(),
                uids::EXPLICIT_VR_LITTLE_ENDIAN,
                &mut |k, o| {
                    if k == 2 {
                        let vr = if tag == tags::PIXEL_SPACING {
                            VR::DS
                        } else {
                            VR::US
                        };
                        put(o, tag, vr, value.clone());
                    }
                },
            )
            .unwrap();
            let msg = scan_err(dir.path(), None);
            assert!(msg.contains(&name_of(&files[2])), "{msg}");
            assert!(msg.contains(name), "{msg}");
        }
    }

    #[test]
    fn two_series_in_one_folder_pick_the_larger_or_the_requested() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = small_spec(Dtype::I16);
        a.slices = 10;
        let mut b = small_spec(Dtype::I16);
        b.slices = 6;
        b.seed = 7;
        let (ta, tb) = (TubeTruth::new(&a), TubeTruth::new(&b));
        write_phantom(&a, &ta, dir.path(), ORIGIN).unwrap();
        write_phantom(&b, &tb, dir.path(), [0.0, 0.0, 50.0]).unwrap();
        let s = scan(dir.path(), None).unwrap();
        assert_eq!(s.len(), 10);
        assert_eq!(s.series_found.len(), 2);
        assert_eq!(s.series_found[0], (s.series_uid.clone(), 10));
        let other = s.series_found[1].0.clone();
        let s2 = scan(dir.path(), Some(&other)).unwrap();
        assert_eq!(s2.len(), 6);
        assert_eq!(s2.series_uid, other);
        assert!((s2.frame.origin_mm - DVec3::new(0.0, 0.0, 50.0)).length() < 1e-9);
        assert_slices_match(&s2, &b, &tb);
        let msg = scan_err(dir.path(), Some("1.2.3.4"));
        assert!(msg.contains("1.2.3.4"), "{msg}");
        assert!(msg.contains(&s.series_uid) && msg.contains(&other), "{msg}");
        assert!(msg.contains("10 files") && msg.contains("6 files"), "{msg}");
        let dir_name = name_of(dir.path());
        assert!(msg.contains(&dir_name), "{msg}");
        // an empty folder
        let empty = tempfile::tempdir().unwrap();
        let msg = scan_err(empty.path(), None);
        assert!(msg.contains(&name_of(empty.path())), "{msg}");
    }

    #[test]
    fn a_compressed_transfer_syntax_is_refused_by_uid() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::I16);
        spec.slices = 3;
        let truth = TubeTruth::new(&spec);
        let files = write_series(
            &spec,
            &truth,
            dir.path(),
            &identity_frame(),
            uids::EXPLICIT_VR_LITTLE_ENDIAN,
            &mut |_, _| {},
        )
        .unwrap();
        // rewrite slice 1 with a JPEG Baseline file meta
        let bytes = std::fs::read(&files[1]).unwrap();
        let (obj, _) = open_object(&files[1], &bytes, true).unwrap();
        let mut buf = Vec::new();
        write_object(
            obj.into_inner(),
            uids::JPEG_BASELINE8_BIT,
            &files[1],
            &mut buf,
        )
        .unwrap();
        let msg = scan_err(dir.path(), None);
        assert!(msg.contains(&name_of(&files[1])), "{msg}");
        assert!(msg.contains("1.2.840.10008.1.2.4.50"), "{msg}");
        assert!(msg.contains("JPEG Baseline"), "{msg}");
    }

    #[test]
    fn uneven_missing_or_duplicate_slices_are_refused_naming_the_files() {
        let mut spec = small_spec(Dtype::I16);
        spec.slices = 8;
        let truth = TubeTruth::new(&spec);
        let write = |dir: &Path, edit: &mut dyn FnMut(usize, &mut InMemDicomObject)| {
            write_series(
                &spec,
                &truth,
                dir,
                &identity_frame(),
                uids::EXPLICIT_VR_LITTLE_ENDIAN,
                edit,
            )
            .unwrap()
        };
        let ipp = |z: f64| ds_multi(&[ORIGIN[0], ORIGIN[1], z]);
        // slice 5 moved by half a spacing
        let dir = tempfile::tempdir().unwrap();
        let files = write(dir.path(), &mut |k, o| {
            if k == 5 {
                put(
                    o,
                    tags::IMAGE_POSITION_PATIENT,
                    VR::DS,
                    ipp(ORIGIN[2] + 5.5),
                );
            }
        });
        let msg = scan_err(dir.path(), None);
        assert!(msg.contains("uneven"), "{msg}");
        assert!(
            msg.contains(&name_of(&files[4])) && msg.contains(&name_of(&files[5])),
            "{msg}"
        );
        // a missing slice
        let dir = tempfile::tempdir().unwrap();
        let files = write(dir.path(), &mut |_, _| {});
        std::fs::remove_file(&files[3]).unwrap();
        let msg = scan_err(dir.path(), None);
        assert!(
            msg.contains(&name_of(&files[2])) && msg.contains(&name_of(&files[4])),
            "{msg}"
        );
        // two files at one position
        let dir = tempfile::tempdir().unwrap();
        let files = write(dir.path(), &mut |k, o| {
            if k == 6 {
                put(
                    o,
                    tags::IMAGE_POSITION_PATIENT,
                    VR::DS,
                    ipp(ORIGIN[2] + 5.0),
                );
            }
        });
        let msg = scan_err(dir.path(), None);
        assert!(
            msg.contains(&name_of(&files[5])) && msg.contains(&name_of(&files[6])),
            "{msg}"
        );
        // a slice shifted in-plane (tilted gantry)
        let dir = tempfile::tempdir().unwrap();
        let files = write(dir.path(), &mut |k, o| {
            if k == 2 {
                put(
                    o,
                    tags::IMAGE_POSITION_PATIENT,
                    VR::DS,
                    ds_multi(&[ORIGIN[0] + 0.5, ORIGIN[1], ORIGIN[2] + 2.0]),
                );
            }
        });
        let msg = scan_err(dir.path(), None);
        assert!(msg.contains(&name_of(&files[2])), "{msg}");
    }

    #[test]
    fn decimal_strings_fit_sixteen_characters() {
        for v in [
            0.1 + 0.2,
            -123.456_789_012_345,
            1e-20,
            7.0,
            -0.0,
            2.0f64.sqrt() * 1e6,
        ] {
            let s = ds(v);
            assert!(s.len() <= 16, "{s}");
            let back: f64 = s.parse().unwrap();
            assert!((back - v).abs() <= 1e-9 * v.abs().max(1.0), "{v} → {s}");
        }
    }
}
