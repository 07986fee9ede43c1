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

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::intake::dicom::file::{
    Entry, SliceMeta, decode_pixels, open_object, parse_entry, slice_meta, uid_label,
};

pub(crate) mod file;
mod live;

pub use live::{DicomSlice, LiveGeometry, read_slice_file};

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

pub(crate) fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// Largest deviation of a slice gap from the spacing `sz_mm` accepted, mm
/// (see [`SPACING_TOLERANCE_REL`]).
pub(crate) fn gap_tolerance_mm(sz_mm: f64) -> f64 {
    (SPACING_TOLERANCE_REL * sz_mm).max(SPACING_TOLERANCE_MM)
}

/// Largest in-plane drift of a slice position off the line along the
/// normal accepted, mm (see [`SPACING_TOLERANCE_REL`]).
pub(crate) fn drift_tolerance_mm(sx_mm: f64, sy_mm: f64) -> f64 {
    (SPACING_TOLERANCE_REL * sx_mm.min(sy_mm)).max(SPACING_TOLERANCE_MM)
}

/// What every slice of one stack shares: its grid and orientation.
#[derive(Debug, Clone)]
pub(crate) struct SliceGrid {
    pub(crate) rows: usize,
    pub(crate) columns: usize,
    /// As stored: [row spacing (sy), column spacing (sx)].
    pub(crate) pixel_spacing: [f64; 2],
    pub(crate) row_dir: DVec3,
    pub(crate) col_dir: DVec3,
}

impl SliceMeta {
    pub(crate) fn grid(&self) -> SliceGrid {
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
    pub(crate) fn check_same(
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
    pub(crate) fn axes(&self) -> (DVec3, DVec3, DVec3) {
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
pub(crate) fn assemble(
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
    check_stacking(&slices, normal, sz, [sx, sy])?;
    let p0 = slices[0].1.position;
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

/// Checks that slices sorted along `normal` stack into one voxel grid:
/// no two at one position, even gaps (within the tolerance of the median
/// gap), every position on the line along the normal through the first.
/// `sz` is the mean gap, `[sx, sy]` the pixel spacing, mm.
fn check_stacking(
    slices: &[(PathBuf, SliceMeta)],
    normal: DVec3,
    sz: f64,
    [sx, sy]: [f64; 2],
) -> Result<()> {
    let along = |m: &SliceMeta| m.position.dot(normal);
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
    for (path, m) in slices {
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
    Ok(())
}
