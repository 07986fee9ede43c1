//! DICOM intake: a folder of single-frame CT (or any monochrome) slices,
//! read with the dicom-rs crates (the writer is `crate::phantom::dicom`).
//!
//! [`scan`] reads every DICOM file of a folder (any order, any names),
//! picks one series, sorts its slices along the slice normal and checks
//! that they stack into the voxel frame of CONTRACTS §2: the same grid on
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

use dicom_core::value::DicomValueType;
use dicom_core::{DicomValue, PrimitiveValue, Tag};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTable, InMemDicomObject, OpenFileOptions};
use glam::{DMat3, DVec3};

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::intake::decode::MIN_SPACING_MM;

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
pub(crate) const EXPLICIT_VR_BIG_ENDIAN: &str = "1.2.840.10008.1.2.2";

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
    pub(crate) slices: Vec<SliceMeta>,
}

/// What one file says about its slice.
#[derive(Debug, Clone)]
pub(crate) struct SliceMeta {
    rows: usize,
    columns: usize,
    /// PixelSpacing as stored: [row spacing (sy), column spacing (sx)].
    pixel_spacing: [f64; 2],
    /// Unit row and column directions (ImageOrientationPatient).
    row_dir: DVec3,
    col_dir: DVec3,
    pub(crate) position: DVec3,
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
    let mut entries = Vec::new();
    for path in dicom_files(dir)? {
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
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

// ---------------------------------------------------------------------------
// Per-file intake, for a folder that fills while it is read

/// One DICOM slice read on its own by [`read_slice_file`]: its geometry
/// and its values in HU.
#[derive(Debug, Clone, PartialEq)]
pub struct DicomSlice {
    pub path: PathBuf,
    /// SeriesInstanceUID (never empty).
    pub series_uid: String,
    /// Columns (pixels along i).
    pub width: usize,
    /// Rows (pixels along j).
    pub height: usize,
    /// `[sx, sy]` mm: column spacing (PixelSpacing's second value), row
    /// spacing (its first value).
    pub pixel_spacing_mm: [f64; 2],
    /// Unit direction of increasing column index i (ImageOrientationPatient,
    /// normalised).
    pub row_dir: DVec3,
    /// Unit direction of increasing row index j.
    pub col_dir: DVec3,
    /// ImagePositionPatient, mm: the centre of pixel (0, 0).
    pub position: DVec3,
    /// `width × height` values, row-major (i fastest), rescale applied (see
    /// [`DicomSeries::read_hu`]).
    pub hu: Vec<f32>,
}

impl DicomSlice {
    fn grid(&self) -> SliceGrid {
        let [sx, sy] = self.pixel_spacing_mm;
        SliceGrid {
            rows: self.height,
            columns: self.width,
            pixel_spacing: [sy, sx],
            row_dir: self.row_dir,
            col_dir: self.col_dir,
        }
    }
}

/// Reads one DICOM file as a slice, with every check [`scan`] makes of a
/// file of the series it reads, for intake of a folder that fills while it
/// is read (use [`dicom_files`] to list the candidates; `path` is read
/// whatever its name).
///
/// # Errors
/// The file is unreadable, not DICOM, truncated (in its header or its
/// PixelData); a compressed or unknown transfer syntax (named); a missing
/// or invalid required tag (SeriesInstanceUID and those listed at
/// [`scan`]); SamplesPerPixel ≠ 1, BitsAllocated other than 8 or 16, a
/// multi-frame file. Every message names the file.
pub fn read_slice_file(path: &Path) -> Result<DicomSlice> {
    // dynamic allocation: once per slice (the file's bytes, its parsed data
    // set and the HU buffer)
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let (obj, ts) = open_object(path, &bytes, true)?;
    let series_uid = series_uid_of(&obj);
    let m = checked_meta(path, &obj, &ts, &series_uid)?;
    let mut hu = Vec::new();
    decode_pixels(path, &obj, &m, &mut hu)?;
    let [sy, sx] = m.pixel_spacing;
    Ok(DicomSlice {
        path: path.to_path_buf(),
        series_uid,
        width: m.columns,
        height: m.rows,
        pixel_spacing_mm: [sx, sy],
        row_dir: m.row_dir,
        col_dir: m.col_dir,
        position: m.position,
        hu,
    })
}

/// The voxel frame of a series that arrives slice by slice in acquisition
/// order, fixed by its first two slices ([`LiveGeometry::from_first_two`])
/// and checked against each further one ([`LiveGeometry::check_next`]).
#[derive(Debug, Clone)]
pub struct LiveGeometry {
    /// Columns (pixels along i).
    pub width: usize,
    /// Rows (pixels along j).
    pub height: usize,
    /// `[sx, sy, sz]` mm: column and row spacing, and the distance between
    /// the first two slices along the slice normal (always > 0).
    pub spacing_mm: [f64; 3],
    /// Voxel frame → patient frame (LPS, mm): origin = ImagePositionPatient
    /// of the first slice; rotation columns = row direction, column
    /// direction, and the direction of acquisition: the slice normal
    /// row × column when the second slice lies ahead of the first along
    /// it (right-handed, as [`scan`] gives), else −normal. Slices are not
    /// re-sorted while they arrive, so a series acquired against its normal
    /// gets a left-handed frame ([`WorldFrame::mirrors`] is true; the mesh
    /// writer then reverses the ring order to keep outward normals). The
    /// same series read whole by [`scan`] has the right-handed frame
    /// with the slices in reverse order.
    pub frame: WorldFrame,
    /// SeriesInstanceUID of the series.
    pub series_uid: String,
    /// Unit slice normal row × column (right-handed, whatever the order).
    normal: DVec3,
    first_position: DVec3,
    first_path: PathBuf,
    first_grid: SliceGrid,
}

impl LiveGeometry {
    /// The geometry of a series from its first two slices in acquisition
    /// order, `a` (slice 0) and `b` (slice 1).
    ///
    /// # Errors
    /// `b` has another SeriesInstanceUID, grid (Rows, Columns,
    /// PixelSpacing) or orientation than `a`; `b` lies at `a`'s position
    /// along the normal, or off the line along the normal through `a`
    /// (tolerances of [`SPACING_TOLERANCE_REL`]). Messages name `b`'s file
    /// and `a`'s.
    pub fn from_first_two(a: &DicomSlice, b: &DicomSlice) -> Result<LiveGeometry> {
        let first_grid = a.grid();
        check_uid(b, &a.series_uid, &a.path)?;
        b.grid()
            .check_same(&b.path, &first_grid, &a.path, "(first slice of the series)")?;
        let (row, col, normal) = first_grid.axes();
        let [sx, sy] = a.pixel_spacing_mm;
        let off = b.position - a.position;
        let along = off.dot(normal);
        let drift = (off - normal * along).length();
        let drift_tol = drift_tolerance_mm(sx, sy);
        if drift > drift_tol {
            return Err(Error::bad_file(
                &b.path,
                format!(
                    "slice position {} is {drift:.4} mm off the line along the slice normal through \
                     {} of {} (tolerance {drift_tol:.4} mm): a tilted-gantry or non-stacked series",
                    fmt_mm(b.position),
                    fmt_mm(a.position),
                    file_name(&a.path)
                ),
            ));
        }
        let sz = along.abs();
        if sz < MIN_SPACING_MM.max(SPACING_TOLERANCE_MM) {
            return Err(Error::bad_file(
                &b.path,
                format!(
                    "at the slice position of {} ({along:.4} mm apart along the normal): \
                     a duplicate slice, the slice spacing is unknown",
                    file_name(&a.path)
                ),
            ));
        }
        let direction = if along > 0.0 { normal } else { -normal };
        Ok(LiveGeometry {
            width: a.width,
            height: a.height,
            spacing_mm: [sx, sy, sz],
            frame: WorldFrame {
                name: FRAME_NAME.into(),
                rotation: DMat3::from_cols(row, col, direction),
                origin_mm: a.position,
            },
            series_uid: a.series_uid.clone(),
            normal,
            first_position: a.position,
            first_path: a.path.clone(),
            first_grid,
        })
    }

    /// Whether the slices arrive against the slice normal row × column (the
    /// frame is then left-handed, see [`LiveGeometry::frame`]).
    pub fn reversed(&self) -> bool {
        self.frame.mirrors()
    }

    /// Where ImagePositionPatient of slice `k` is expected, mm.
    pub fn expected_position(&self, k: usize) -> DVec3 {
        self.frame
            .point(DVec3::new(0.0, 0.0, k as f64 * self.spacing_mm[2]))
    }

    /// Checks that `s` is slice `k` (0-based, in acquisition order) of this
    /// series: same SeriesInstanceUID, grid and orientation as slice 0, and
    /// its position within the tolerances of [`SPACING_TOLERANCE_REL`] of
    /// [`LiveGeometry::expected_position`]`(k)`, both along the normal and
    /// across it.
    ///
    /// The expected positions step by the spacing of the first two slices,
    /// so a slice's error against them grows with `k` by `k` times the
    /// error of that spacing (mm rounding of the stored positions).
    ///
    /// # Errors
    /// Another series, grid or orientation; a position too far from the
    /// expected one along the normal (a missing, duplicate or out-of-order
    /// slice: the message says which slice index the position fits) or off
    /// the line along the normal. Messages name the file and the expected
    /// position.
    pub fn check_next(&self, k: usize, s: &DicomSlice) -> Result<()> {
        check_uid(s, &self.series_uid, &self.first_path)?;
        s.grid().check_same(
            &s.path,
            &self.first_grid,
            &self.first_path,
            "(first slice of the series)",
        )?;
        let [sx, sy, sz] = self.spacing_mm;
        let expected = self.expected_position(k);
        let off = s.position - expected;
        let along = off.dot(self.normal);
        let drift = (off - self.normal * along).length();
        let drift_tol = drift_tolerance_mm(sx, sy);
        if drift > drift_tol {
            return Err(Error::bad_file(
                &s.path,
                format!(
                    "slice position {} is {drift:.4} mm off the line along the slice normal \
                     (slice {k} expected at {}, tolerance {drift_tol:.4} mm): a shifted or \
                     tilted slice",
                    fmt_mm(s.position),
                    fmt_mm(expected)
                ),
            ));
        }
        let gap_tol = gap_tolerance_mm(sz);
        if along.abs() > gap_tol {
            let fits = (s.position - self.first_position).dot(self.frame.rotation.z_axis) / sz;
            return Err(Error::bad_file(
                &s.path,
                format!(
                    "slice position {} is {along:+.4} mm along the slice normal from where slice \
                     {k} is expected, {} (tolerance ±{gap_tol:.4} mm, spacing {sz:.4} mm); it \
                     lies at slice index {fits:.2} of the series begun by {}: a missing, \
                     duplicate or out-of-order slice?",
                    fmt_mm(s.position),
                    fmt_mm(expected),
                    file_name(&self.first_path)
                ),
            ));
        }
        Ok(())
    }
}

/// Checks that `s` belongs to the series `uid` of `first_path`.
fn check_uid(s: &DicomSlice, uid: &str, first_path: &Path) -> Result<()> {
    if s.series_uid == uid {
        return Ok(());
    }
    Err(Error::bad_file(
        &s.path,
        format!(
            "SeriesInstanceUID {} differs from {} of {} (first slice of the series): \
             another series in the folder",
            uid_label(&s.series_uid),
            uid_label(uid),
            file_name(first_path)
        ),
    ))
}

/// The DICOM file candidates of `dir`, sorted by name, as [`scan`] picks
/// them: regular files (or links to them) ending in `.dcm` (any case), and
/// any other file but `*.tmp` that carries the DICM preamble. Subfolders
/// are not searched. The files are not parsed: a `.dcm` that is not DICOM
/// is listed, and refused by [`read_slice_file`].
///
/// # Errors
/// The folder cannot be listed, or a file without the `.dcm` extension
/// cannot be opened to read its preamble.
pub fn dicom_files(dir: &Path) -> Result<Vec<PathBuf>> {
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
    let mut files = Vec::with_capacity(names.len());
    for path in names {
        if has_extension(&path, "dcm") || has_preamble(&path)? {
            files.push(path);
        }
    }
    Ok(files)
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

pub(crate) fn has_extension(path: &Path, ext: &str) -> bool {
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
fn checked_meta(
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

pub(crate) fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// Largest deviation of a slice gap from the spacing `sz_mm` accepted, mm
/// (see [`SPACING_TOLERANCE_REL`]).
fn gap_tolerance_mm(sz_mm: f64) -> f64 {
    (SPACING_TOLERANCE_REL * sz_mm).max(SPACING_TOLERANCE_MM)
}

/// Largest in-plane drift of a slice position off the line along the
/// normal accepted, mm (see [`SPACING_TOLERANCE_REL`]).
fn drift_tolerance_mm(sx_mm: f64, sy_mm: f64) -> f64 {
    (SPACING_TOLERANCE_REL * sx_mm.min(sy_mm)).max(SPACING_TOLERANCE_MM)
}

/// What every slice of one stack shares: its grid and orientation.
#[derive(Debug, Clone)]
struct SliceGrid {
    rows: usize,
    columns: usize,
    /// As stored: [row spacing (sy), column spacing (sx)].
    pixel_spacing: [f64; 2],
    row_dir: DVec3,
    col_dir: DVec3,
}

impl SliceMeta {
    fn grid(&self) -> SliceGrid {
        SliceGrid {
            rows: self.rows,
            columns: self.columns,
            pixel_spacing: self.pixel_spacing,
            row_dir: self.row_dir,
            col_dir: self.col_dir,
        }
    }
}

impl SliceGrid {
    /// Checks that the slice of `path` (with this grid) stacks with the one
    /// of `first_path`; the error names `path`, then `first_path` followed
    /// by `context`.
    fn check_same(
        &self,
        path: &Path,
        first: &SliceGrid,
        first_path: &Path,
        context: &str,
    ) -> Result<()> {
        let differs = |what: &str, a: String, b: String| {
            Error::bad_file(
                path,
                format!(
                    "{what} {a} differs from {b} in {} {context}",
                    file_name(first_path)
                ),
            )
        };
        if (self.rows, self.columns) != (first.rows, first.columns) {
            return Err(differs(
                "Rows × Columns",
                format!("{} × {}", self.rows, self.columns),
                format!("{} × {}", first.rows, first.columns),
            ));
        }
        let tol = |a: f64| 1e-6 * a.abs().max(1.0);
        if (0..2).any(|q| {
            (self.pixel_spacing[q] - first.pixel_spacing[q]).abs() > tol(first.pixel_spacing[q])
        }) {
            return Err(differs(
                "PixelSpacing",
                format!("{:?}", self.pixel_spacing),
                format!("{:?}", first.pixel_spacing),
            ));
        }
        if (self.row_dir - first.row_dir).abs().max_element() > ORIENTATION_TOLERANCE
            || (self.col_dir - first.col_dir).abs().max_element() > ORIENTATION_TOLERANCE
        {
            return Err(differs(
                "ImageOrientationPatient",
                format!("{:?} {:?}", self.row_dir, self.col_dir),
                format!("{:?} {:?}", first.row_dir, first.col_dir),
            ));
        }
        Ok(())
    }

    /// An exactly orthonormal, right-handed set from this orientation:
    /// (row direction, column direction, slice normal = row × column).
    fn axes(&self) -> (DVec3, DVec3, DVec3) {
        let row = self.row_dir;
        let col = (self.col_dir - row * row.dot(self.col_dir)).normalize();
        (row, col, row.cross(col))
    }
}

pub(crate) fn fmt_mm(p: DVec3) -> String {
    format!("({:.3}, {:.3}, {:.3}) mm", p.x, p.y, p.z)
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
    let first_grid = first.grid();
    for (path, m) in &slices[1..] {
        m.grid()
            .check_same(path, &first_grid, &first_path, "(same series)")?;
    }
    let (row, col, normal) = first_grid.axes();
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
    let gap_tol = gap_tolerance_mm(typical);
    let drift_tol = drift_tolerance_mm(sx, sy);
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
