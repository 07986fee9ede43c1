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

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::intake::series::{Dtype, MIN_SPACING_MM};
use crate::phantom::{LUMEN_HU, PhantomSpec, TISSUE_HU, TubeTruth, render_slice};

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

fn file_name(p: &Path) -> String {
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

fn fmt_mm(p: DVec3) -> String {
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

    /// A small CT series (`small_spec`, i16, `slices` slices, Explicit VR
    /// LE, the identity frame at ORIGIN) written into `dir`, each file's
    /// data set passed through `edit` first; its files in slice order.
    fn ct_series(
        dir: &Path,
        slices: usize,
        edit: &mut dyn FnMut(usize, &mut InMemDicomObject),
    ) -> Vec<PathBuf> {
        let mut spec = small_spec(Dtype::I16);
        spec.slices = slices;
        let truth = TubeTruth::new(&spec);
        write_series(
            &spec,
            &truth,
            dir,
            &identity_frame(),
            uids::EXPLICIT_VR_LITTLE_ENDIAN,
            edit,
        )
        .unwrap()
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
        assert_eq!(s.files.len(), 30);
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
            Ok(s) => panic!("scan accepted a bad series ({} files)", s.files.len()),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_truncated_file_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let files = ct_series(dir.path(), 5, &mut |_, _| {});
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
            let files = ct_series(dir.path(), 4, &mut |k, o| {
                if k == 1 {
                    o.remove_element(tag);
                }
            });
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
            let files = ct_series(dir.path(), 3, &mut |k, o| {
                if k == 2 {
                    let vr = if tag == tags::PIXEL_SPACING {
                        VR::DS
                    } else {
                        VR::US
                    };
                    put(o, tag, vr, value.clone());
                }
            });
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
        assert_eq!(s.files.len(), 10);
        assert_eq!(s.series_found.len(), 2);
        assert_eq!(s.series_found[0], (s.series_uid.clone(), 10));
        let other = s.series_found[1].0.clone();
        let s2 = scan(dir.path(), Some(&other)).unwrap();
        assert_eq!(s2.files.len(), 6);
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
        let files = ct_series(dir.path(), 3, &mut |_, _| {});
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

    /// A phantom written to a temp dir, its scan, and its slices read one
    /// by one in position order.
    fn live_phantom(
        slices: usize,
        origin: [f64; 3],
    ) -> (tempfile::TempDir, PhantomSpec, DicomSeries, Vec<DicomSlice>) {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::I16);
        spec.slices = slices;
        let truth = TubeTruth::new(&spec);
        write_phantom(&spec, &truth, dir.path(), origin).unwrap();
        let series = scan(dir.path(), None).unwrap();
        let read: Vec<DicomSlice> = series
            .files
            .iter()
            .map(|p| read_slice_file(p).unwrap())
            .collect();
        (dir, spec, series, read)
    }

    fn err_text<T: std::fmt::Debug>(r: Result<T>) -> String {
        match r {
            Ok(v) => panic!("accepted: {v:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn slices_read_one_by_one_rebuild_the_scanned_geometry_and_hu() {
        let (_dir, spec, series, slices) = live_phantom(8, ORIGIN);
        let mut hu = Vec::new();
        for (k, s) in slices.iter().enumerate() {
            series.read_hu(k, &mut hu).unwrap();
            assert_eq!(s.hu, hu, "slice {k}");
            assert_eq!((s.width, s.height), (series.width, series.height));
            assert_eq!(s.series_uid, series.series_uid);
            assert_eq!(s.path, series.files[k]);
            assert_eq!(
                s.pixel_spacing_mm,
                [series.spacing_mm[0], series.spacing_mm[1]]
            );
        }
        let g = LiveGeometry::from_first_two(&slices[0], &slices[1]).unwrap();
        assert!(!g.reversed() && !g.frame.mirrors());
        assert_eq!((g.width, g.height), (series.width, series.height));
        assert_eq!(g.series_uid, series.series_uid);
        for q in 0..3 {
            assert!((g.spacing_mm[q] - spec.spacing_mm[q]).abs() < 1e-9, "{g:?}");
        }
        assert!(g.frame.rotation.abs_diff_eq(series.frame.rotation, 1e-12));
        assert!((g.frame.origin_mm - series.frame.origin_mm).length() < 1e-9);
        assert_eq!(g.frame.name, FRAME_NAME);
        for (k, s) in slices.iter().enumerate() {
            g.check_next(k, s).unwrap();
            assert!((g.expected_position(k) - s.position).length() < 1e-6);
        }
    }

    #[test]
    fn a_slice_at_the_wrong_index_or_shifted_is_refused_naming_the_file() {
        let (_dir, _spec, _series, slices) = live_phantom(8, ORIGIN);
        let g = LiveGeometry::from_first_two(&slices[0], &slices[1]).unwrap();
        // slice 6 arriving as slice 5 (slice 5 missing)
        let msg = err_text(g.check_next(5, &slices[6]));
        assert!(msg.contains(&name_of(&slices[6].path)), "{msg}");
        assert!(msg.contains("slice 5 is expected"), "{msg}");
        assert!(msg.contains(&fmt_mm(g.expected_position(5))), "{msg}");
        assert!(msg.contains("slice index 6.00"), "{msg}");
        // a duplicate of slice 4 arriving as slice 5
        let msg = err_text(g.check_next(5, &slices[4]));
        assert!(msg.contains("slice index 4.00"), "{msg}");
        // shifted in-plane by 1 mm: off the line
        let mut shifted = slices[5].clone();
        shifted.position.x += 1.0;
        let msg = err_text(g.check_next(5, &shifted));
        assert!(msg.contains(&name_of(&shifted.path)), "{msg}");
        assert!(msg.contains("off the line"), "{msg}");
        assert!(msg.contains(&fmt_mm(g.expected_position(5))), "{msg}");
        // within the tolerance passes
        shifted.position = slices[5].position + DVec3::new(0.002, 0.0, 0.004);
        g.check_next(5, &shifted).unwrap();
        // another grid or orientation
        let mut other = slices[5].clone();
        other.width += 1;
        let msg = err_text(g.check_next(5, &other));
        assert!(msg.contains("Rows × Columns"), "{msg}");
        assert!(msg.contains(&name_of(&slices[0].path)), "{msg}");
        let mut tilted = slices[5].clone();
        tilted.row_dir = DVec3::new(1.0, 0.1, 0.0).normalize();
        let msg = err_text(g.check_next(5, &tilted));
        assert!(msg.contains("ImageOrientationPatient"), "{msg}");
        // the first two: duplicate or off-line second slice
        let msg = err_text(LiveGeometry::from_first_two(&slices[0], &slices[0]));
        assert!(msg.contains("duplicate"), "{msg}");
        let mut off = slices[1].clone();
        off.position.y -= 0.5;
        let msg = err_text(LiveGeometry::from_first_two(&slices[0], &off));
        assert!(
            msg.contains(&name_of(&off.path)) && msg.contains("off the line"),
            "{msg}"
        );
    }

    #[test]
    fn a_series_arriving_against_the_normal_gets_a_reversed_direction() {
        let (_dir, spec, series, slices) = live_phantom(8, ORIGIN);
        let n = slices.len();
        // slice 1 then slice 0
        let g = LiveGeometry::from_first_two(&slices[1], &slices[0]).unwrap();
        assert!(g.spacing_mm[2] > 0.0);
        assert!((g.spacing_mm[2] - spec.spacing_mm[2]).abs() < 1e-9);
        assert!(g.reversed() && g.frame.mirrors());
        let normal = series.frame.rotation.z_axis;
        assert!((g.frame.rotation.z_axis + normal).length() < 1e-12);
        assert!((g.frame.rotation.x_axis - series.frame.rotation.x_axis).length() < 1e-12);
        assert!((g.frame.origin_mm - slices[1].position).length() < 1e-9);
        g.check_next(0, &slices[1]).unwrap();
        g.check_next(1, &slices[0]).unwrap();
        // slice 2 lies ahead along the normal, i.e. behind in this order
        let msg = err_text(g.check_next(2, &slices[2]));
        assert!(msg.contains(&name_of(&slices[2].path)), "{msg}");
        assert!(msg.contains("slice index -1.00"), "{msg}");
        // the whole series in reverse order is consistent
        let g = LiveGeometry::from_first_two(&slices[n - 1], &slices[n - 2]).unwrap();
        assert!(g.reversed());
        for k in 0..n {
            g.check_next(k, &slices[n - 1 - k]).unwrap();
            // voxel (0, 0, k) maps onto the k-th acquired slice's position
            let p = g
                .frame
                .point(DVec3::new(0.0, 0.0, k as f64 * g.spacing_mm[2]));
            assert!((p - slices[n - 1 - k].position).length() < 1e-6);
        }
        // …and its frame is scan's with the slice axis flipped at the far end
        let far = series
            .frame
            .point(DVec3::new(0.0, 0.0, (n - 1) as f64 * spec.spacing_mm[2]));
        assert!((g.frame.origin_mm - far).length() < 1e-6);
    }

    #[test]
    fn a_slice_of_another_series_is_refused_naming_both_files() {
        let (_dir, _spec, _series, slices) = live_phantom(4, ORIGIN);
        let (_dir2, _spec2, series2, other) = live_phantom(4, [0.0, 0.0, 50.0]);
        assert_ne!(series2.series_uid, slices[0].series_uid);
        let g = LiveGeometry::from_first_two(&slices[0], &slices[1]).unwrap();
        let msg = err_text(g.check_next(2, &other[2]));
        assert!(msg.contains(&name_of(&other[2].path)), "{msg}");
        assert!(msg.contains("SeriesInstanceUID"), "{msg}");
        assert!(msg.contains(&series2.series_uid), "{msg}");
        assert!(msg.contains(&name_of(&slices[0].path)), "{msg}");
        let msg = err_text(LiveGeometry::from_first_two(&slices[0], &other[1]));
        assert!(msg.contains(&name_of(&other[1].path)), "{msg}");
        assert!(msg.contains("SeriesInstanceUID"), "{msg}");
    }

    #[test]
    fn a_slice_file_is_checked_like_scan_checks_it() {
        let dir = tempfile::tempdir().unwrap();
        let files = ct_series(dir.path(), 3, &mut |k, obj| {
            if k == 1 {
                obj.remove_element(tags::SERIES_INSTANCE_UID);
            }
            if k == 2 {
                obj.remove_element(tags::IMAGE_POSITION_PATIENT);
            }
        });
        let msg = err_text(read_slice_file(&files[1]));
        assert!(
            msg.contains(&name_of(&files[1])) && msg.contains("SeriesInstanceUID"),
            "{msg}"
        );
        let msg = err_text(read_slice_file(&files[2]));
        assert!(
            msg.contains(&name_of(&files[2])) && msg.contains("ImagePositionPatient"),
            "{msg}"
        );
        let bytes = std::fs::read(&files[0]).unwrap();
        std::fs::write(&files[0], &bytes[..bytes.len() - 1000]).unwrap();
        let msg = err_text(read_slice_file(&files[0]));
        assert!(
            msg.contains(&name_of(&files[0])) && msg.contains("truncated"),
            "{msg}"
        );
        std::fs::write(&files[0], b"hello").unwrap();
        let msg = err_text(read_slice_file(&files[0]));
        assert!(
            msg.contains(&name_of(&files[0])) && msg.contains("DICM"),
            "{msg}"
        );
    }

    #[test]
    fn dicom_files_lists_the_candidates_by_name_as_scan_does() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::I16);
        spec.slices = 3;
        let truth = TubeTruth::new(&spec);
        write_phantom(&spec, &truth, dir.path(), ORIGIN).unwrap();
        let written = dicom_files(dir.path()).unwrap();
        assert_eq!(written.len(), 3);
        let mut dcm = written.clone();
        let d = dir.path();
        std::fs::rename(&dcm[0], d.join("IM_0001")).unwrap();
        std::fs::rename(&dcm[1], d.join("B.DCM")).unwrap();
        // a slice still being written, and files that are not DICOM
        std::fs::copy(&dcm[2], d.join("C.dcm.tmp")).unwrap();
        std::fs::write(d.join("README"), "not DICOM").unwrap();
        std::fs::create_dir(d.join("sub.dcm")).unwrap();
        dcm = dicom_files(d).unwrap();
        let names: Vec<String> = dcm.iter().map(|p| name_of(p)).collect();
        let mut want = vec!["B.DCM".to_string(), "IM_0001".into(), name_of(&written[2])];
        want.sort();
        assert_eq!(names, want);
        let scanned: std::collections::BTreeSet<_> =
            scan(d, None).unwrap().files.into_iter().collect();
        assert_eq!(scanned, dcm.iter().cloned().collect());
        for p in &dcm {
            read_slice_file(p).unwrap();
        }
        assert!(dicom_files(&d.join("absent")).is_err());
    }
}
