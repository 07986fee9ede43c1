//! Per-file intake, for a folder that fills while it is read: one slice
//! at a time, checked against the geometry of the first two.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::intake::decode::MIN_SPACING_MM;
use crate::intake::dicom::file::{
    checked_meta, decode_pixels, open_object, series_uid_of, uid_label,
};
use crate::intake::dicom::{
    FRAME_NAME, SPACING_TOLERANCE_MM, SliceGrid, drift_tolerance_mm, file_name, fmt_mm,
    gap_tolerance_mm,
};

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
    pub(crate) fn grid(&self) -> SliceGrid {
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
    #[cfg(test)]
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
pub(crate) fn check_uid(s: &DicomSlice, uid: &str, first_path: &Path) -> Result<()> {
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
