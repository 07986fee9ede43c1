//! NIfTI-1 intake: a `.nii` or `.nii.gz` volume (a CT or a binary mask),
//! its header read with the `nifti` crate (the writer is
//! `crate::phantom::nifti`).
//!
//! [`read`] gives the whole volume in memory as f32 (scl_slope/scl_inter
//! applied), i fastest, and the rigid frame that maps the voxel frame of
//! CONTRACTS §2 (voxel `(i, j, k)` at `(i·sx, j·sy, k·sz)` mm) onto the file's
//! world frame (RAS+, mm): from the sform when `sform_code > 0`, else from
//! the qform, else the bare voxel grid. A sheared affine (as a tilted-gantry
//! CT converted without resampling gives) is refused: the method's voxel
//! frame has orthogonal axes.
//!
//! Only single-file NIfTI-1 is read (magic `n+1`); a `.hdr`/`.img` pair and
//! NIfTI-2 are refused with a message saying so.

use std::borrow::Cow;
use std::io::Read;
use std::path::Path;

use ::nifti::{Endianness, NiftiHeader};
use flate2::read::MultiGzDecoder;
use glam::{DMat3, DVec3};

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::intake::decode::MIN_SPACING_MM;

/// Largest accepted |cosine| between two voxel axes of the affine (after
/// removing the spacing): 1e-3 is 0.057°. Float32 rounding of a rigid
/// affine stays far below it; a 1° gantry tilt is 17e-3.
pub const SHEAR_TOLERANCE: f64 = 1e-3;

/// Bytes of the NIfTI-1 header, and where single-file data may start
/// (header + the 4-byte extension flag).
pub(crate) const HEADER_BYTES: usize = 348;
pub(crate) const MIN_VOX_OFFSET: usize = 352;

/// Stored voxel type of a NIfTI file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NiftiDtype {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F32,
    F64,
}

impl NiftiDtype {
    /// From the header's `datatype` code.
    pub fn from_code(code: i16) -> Option<Self> {
        Some(match code {
            2 => NiftiDtype::U8,
            4 => NiftiDtype::I16,
            8 => NiftiDtype::I32,
            16 => NiftiDtype::F32,
            64 => NiftiDtype::F64,
            256 => NiftiDtype::I8,
            512 => NiftiDtype::U16,
            768 => NiftiDtype::U32,
            1024 => NiftiDtype::I64,
            1280 => NiftiDtype::U64,
            _ => return None,
        })
    }

    pub fn code(self) -> i16 {
        match self {
            NiftiDtype::U8 => 2,
            NiftiDtype::I16 => 4,
            NiftiDtype::I32 => 8,
            NiftiDtype::F32 => 16,
            NiftiDtype::F64 => 64,
            NiftiDtype::I8 => 256,
            NiftiDtype::U16 => 512,
            NiftiDtype::U32 => 768,
            NiftiDtype::I64 => 1024,
            NiftiDtype::U64 => 1280,
        }
    }

    pub fn bytes(self) -> usize {
        match self {
            NiftiDtype::U8 | NiftiDtype::I8 => 1,
            NiftiDtype::U16 | NiftiDtype::I16 => 2,
            NiftiDtype::U32 | NiftiDtype::I32 | NiftiDtype::F32 => 4,
            NiftiDtype::U64 | NiftiDtype::I64 | NiftiDtype::F64 => 8,
        }
    }
}

/// A NIfTI volume in memory.
#[derive(Debug, Clone)]
pub struct NiftiVolume {
    /// `[nx, ny, nz]` voxels (a 2-D image has `nz = 1`).
    pub dims: [usize; 3],
    /// `[sx, sy, sz]` mm: the lengths of the affine's columns (sform), or
    /// pixdim (qform, no transform).
    pub spacing_mm: [f64; 3],
    /// Voxel frame → the file's world frame (RAS+, mm). Orthonormal; it
    /// mirrors (determinant −1) for the common left-handed NIfTI grids.
    pub frame: WorldFrame,
    /// `nx · ny · nz` values, i fastest, then j, then k, with scl_slope and
    /// scl_inter applied (no scaling when scl_slope is 0, as the standard
    /// says). NaN voxels of float files stay NaN.
    pub data: Vec<f32>,
    /// The stored voxel type (u8 for most masks and label maps).
    pub stored: NiftiDtype,
}

impl NiftiVolume {
    /// Slice `k` (`nx · ny` values, i fastest).
    ///
    /// # Panics
    /// If `k ≥ nz` (a caller's bug, not an input problem).
    pub fn slice(&self, k: usize) -> &[f32] {
        let n = self.dims[0] * self.dims[1];
        &self.data[k * n..(k + 1) * n]
    }
}

pub(crate) fn bad(path: &Path, m: impl Into<String>) -> Error {
    Error::bad_file(path, m)
}

/// Reads into `buf` until it is full or the source ends; the byte count.
fn read_full(src: &mut dyn Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match src.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Reads a `.nii` or `.nii.gz` file (gzip is recognised by its content,
/// whatever the name says).
///
/// # Errors
/// The file is unreadable; not NIfTI-1 (bad magic or header size; NIfTI-2
/// and `.hdr`/`.img` pairs are named as such); truncated (header or data)
/// or a corrupt gzip stream; more than one volume (4-D and up), zero or
/// invalid dimensions, an unsupported datatype (complex, RGB); a sheared
/// or degenerate affine, a non-finite one, or a spacing below
/// [`MIN_SPACING_MM`]. Every message names the file.
pub fn read(path: &Path) -> Result<NiftiVolume> {
    let _span = tracing::debug_span!("nifti_read", path = %path.display()).entered();
    // dynamic allocation: the file's bytes, once per read (and the
    // decompressed data of a .nii.gz)
    let raw = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // gzip is recognised by its magic, whatever the name says
    let mut gz = raw
        .starts_with(&[0x1f, 0x8b])
        .then(|| MultiGzDecoder::new(&raw[..]));
    let h = read_header(path, &raw, gz.as_mut())?;
    let dims = dims_of(path, &h)?;
    let stored = NiftiDtype::from_code(h.datatype).ok_or_else(|| {
        bad(
            path,
            format!(
                "datatype code {} is not supported (integers and floats only; \
                 complex and RGB images are not)",
                h.datatype
            ),
        )
    })?;
    let (frame, spacing_mm) = frame_of(path, &h)?;
    if !(h.vox_offset.is_finite() && h.vox_offset >= MIN_VOX_OFFSET as f32) {
        return Err(bad(
            path,
            format!(
                "vox_offset {} is invalid (at least {MIN_VOX_OFFSET} for a .nii file)",
                h.vox_offset
            ),
        ));
    }
    let offset = h.vox_offset as u64;
    let count = dims[0]
        .checked_mul(dims[1])
        .and_then(|n| n.checked_mul(dims[2]));
    let need = count.and_then(|n| n.checked_mul(stored.bytes()));
    let (Some(count), Some(need)) = (count, need) else {
        return Err(bad(path, format!("dimensions {dims:?} are too large")));
    };
    let body = data_bytes(path, &raw, gz.as_mut(), offset, need)?;
    let Some(bytes) = body.get(..need) else {
        return Err(bad(
            path,
            format!(
                "truncated: holds {} of the {need} data bytes that {} × {} × {} {stored:?} voxels need",
                body.len(),
                dims[0],
                dims[1],
                dims[2]
            ),
        ));
    };
    let (slope, inter) = scaling(&h);
    let mut data = Vec::with_capacity(count);
    decode(
        bytes,
        stored,
        h.endianness == Endianness::Big,
        slope,
        inter,
        &mut data,
    );
    tracing::debug!(?dims, ?spacing_mm, ?stored, frame = %frame.name, "NIfTI volume");
    Ok(NiftiVolume {
        dims,
        spacing_mm,
        frame,
        data,
        stored,
    })
}

/// The gzip stream of a `.nii.gz` could not be read.
fn stream_error(path: &Path, e: std::io::Error) -> Error {
    bad(
        path,
        format!("cannot decompress the gzip stream (truncated or corrupt .nii.gz?): {e}"),
    )
}

/// The 348-byte header, from the file's bytes or the front of its gzip
/// stream (which it then leaves after the header).
fn read_header(
    path: &Path,
    raw: &[u8],
    gz: Option<&mut MultiGzDecoder<&[u8]>>,
) -> Result<NiftiHeader> {
    let mut head = [0u8; HEADER_BYTES];
    let got = match gz {
        Some(src) => read_full(src, &mut head).map_err(|e| stream_error(path, e))?,
        None => {
            let n = raw.len().min(HEADER_BYTES);
            head[..n].copy_from_slice(&raw[..n]);
            n
        }
    };
    if got < HEADER_BYTES {
        return Err(bad(
            path,
            format!("truncated: {got} bytes, shorter than the {HEADER_BYTES}-byte NIfTI-1 header"),
        ));
    }
    check_magic(path, &head)?;
    NiftiHeader::from_reader(&head[..])
        .map_err(|e| bad(path, format!("invalid NIfTI-1 header: {e}")))
}

/// The voxel data from `offset` on: borrowed from the file's bytes, or
/// decompressed (no more than the `need` bytes the header asks for).
fn data_bytes<'a>(
    path: &Path,
    raw: &'a [u8],
    gz: Option<&mut MultiGzDecoder<&[u8]>>,
    offset: u64,
    need: usize,
) -> Result<Cow<'a, [u8]>> {
    Ok(match gz {
        Some(src) => {
            // skip the extensions, then decompress no more than the header says
            let skip = offset - HEADER_BYTES as u64;
            let skipped = std::io::copy(&mut src.take(skip), &mut std::io::sink())
                .map_err(|e| stream_error(path, e))?;
            let mut bytes = Vec::new();
            if skipped == skip {
                src.take(need as u64)
                    .read_to_end(&mut bytes)
                    .map_err(|e| stream_error(path, e))?;
            }
            Cow::Owned(bytes)
        }
        None => Cow::Borrowed(raw.get(offset as usize..).unwrap_or_default()),
    })
}

/// The header's value scaling (scl_slope, scl_inter); none when the slope
/// is 0 or not finite, as the standard says.
fn scaling(h: &NiftiHeader) -> (f64, f64) {
    if h.scl_slope != 0.0 && h.scl_slope.is_finite() {
        let inter = if h.scl_inter.is_finite() {
            h.scl_inter as f64
        } else {
            0.0
        };
        (h.scl_slope as f64, inter)
    } else {
        (1.0, 0.0)
    }
}

fn check_magic(path: &Path, head: &[u8; HEADER_BYTES]) -> Result<()> {
    let size_le = i32::from_le_bytes([head[0], head[1], head[2], head[3]]);
    let size_be = i32::from_be_bytes([head[0], head[1], head[2], head[3]]);
    if size_le == 540 || size_be == 540 {
        return Err(bad(
            path,
            "a NIfTI-2 file: only NIfTI-1 is read (convert it, e.g. with nibabel)",
        ));
    }
    let magic = &head[344..348];
    if size_le != 348 && size_be != 348 {
        return Err(bad(
            path,
            format!(
                "not a NIfTI-1 file: header size {size_le} (348 expected), magic {:?}",
                String::from_utf8_lossy(magic)
            ),
        ));
    }
    match magic {
        b"n+1\0" => Ok(()),
        b"ni1\0" => Err(bad(
            path,
            "the header of a .hdr/.img pair: only single-file .nii / .nii.gz is read",
        )),
        _ => Err(bad(
            path,
            format!(
                "not a NIfTI-1 file: bad magic {:?} (\"n+1\" expected)",
                String::from_utf8_lossy(magic)
            ),
        )),
    }
}

fn dims_of(path: &Path, h: &NiftiHeader) -> Result<[usize; 3]> {
    let nd = h.dim[0] as usize;
    if !(1..=7).contains(&nd) {
        return Err(bad(
            path,
            format!(
                "dim[0] = {} (the number of dimensions must be 1 to 7)",
                h.dim[0] as i16
            ),
        ));
    }
    // dimensions are i16 in the standard: a "large" u16 is negative
    let d = |i: usize| -> Result<usize> {
        let v = h.dim[i] as i16;
        if v <= 0 {
            return Err(bad(path, format!("dim[{i}] = {v} (must be > 0)")));
        }
        Ok(v as usize)
    };
    let nx = d(1)?;
    let ny = if nd >= 2 { d(2)? } else { 1 };
    let nz = if nd >= 3 { d(3)? } else { 1 };
    for t in 4..=nd {
        let v = h.dim[t] as i16;
        if v > 1 {
            let what = if t == 4 {
                "volumes (time points)"
            } else {
                "components"
            };
            return Err(bad(
                path,
                format!(
                    "a {nd}-D image with {v} {what} along dim[{t}]: only a single 3-D volume is read"
                ),
            ));
        }
    }
    Ok([nx, ny, nz])
}

/// Metres, millimetres or micrometres to millimetres (unknown: mm).
fn unit_to_mm(xyzt_units: u8) -> f64 {
    match xyzt_units & 0x07 {
        1 => 1000.0,
        3 => 1e-3,
        _ => 1.0,
    }
}

/// The rotation of a qform quaternion (b, c, d; a ≥ 0 implied), as
/// nifti1_io's `quatern_to_mat44`.
fn quatern_rotation(b: f64, c: f64, d: f64) -> DMat3 {
    let (mut b, mut c, mut d) = (b, c, d);
    let mut a = 1.0 - (b * b + c * c + d * d);
    if a < 1e-7 {
        // a 180° rotation (or rounding past it): renormalise (b, c, d)
        let s = 1.0 / (b * b + c * c + d * d).sqrt();
        b *= s;
        c *= s;
        d *= s;
        a = 0.0;
    } else {
        a = a.sqrt();
    }
    DMat3::from_cols(
        DVec3::new(
            a * a + b * b - c * c - d * d,
            2.0 * (b * c + a * d),
            2.0 * (b * d - a * c),
        ),
        DVec3::new(
            2.0 * (b * c - a * d),
            a * a + c * c - b * b - d * d,
            2.0 * (c * d + a * b),
        ),
        DVec3::new(
            2.0 * (b * d + a * c),
            2.0 * (c * d - a * b),
            a * a + d * d - c * c - b * b,
        ),
    )
}

/// The frame and spacing of a header (see [`NiftiVolume::frame`]).
fn frame_of(path: &Path, h: &NiftiHeader) -> Result<(WorldFrame, [f64; 3])> {
    let unit = unit_to_mm(h.xyzt_units);
    let (cols, origin, name) = if h.sform_code > 0 {
        let (x, y, z) = (h.srow_x, h.srow_y, h.srow_z);
        let col = |q: usize| DVec3::new(x[q] as f64, y[q] as f64, z[q] as f64) * unit;
        ([col(0), col(1), col(2)], col(3), "NIfTI sform (RAS+), mm")
    } else if h.qform_code > 0 {
        let (b, c, d) = (h.quatern_b as f64, h.quatern_c as f64, h.quatern_d as f64);
        if !(b.is_finite() && c.is_finite() && d.is_finite()) {
            return Err(bad(path, "the qform quaternion is not finite"));
        }
        let r = quatern_rotation(b, c, d);
        let qfac = if h.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
        let s = |q: usize| (h.pixdim[q] as f64).abs() * unit;
        let origin = DVec3::new(h.quatern_x as f64, h.quatern_y as f64, h.quatern_z as f64) * unit;
        (
            [r.x_axis * s(1), r.y_axis * s(2), r.z_axis * (qfac * s(3))],
            origin,
            "NIfTI qform (RAS+), mm",
        )
    } else {
        let s = |q: usize| (h.pixdim[q] as f64).abs() * unit;
        (
            [DVec3::X * s(1), DVec3::Y * s(2), DVec3::Z * s(3)],
            DVec3::ZERO,
            "NIfTI voxel grid (no sform or qform), mm",
        )
    };
    if !(cols.iter().all(|c| c.is_finite()) && origin.is_finite()) {
        return Err(bad(path, "the affine (sform/qform) is not finite"));
    }
    let spacing = cols.map(|c| c.length());
    for (axis, s) in ["i", "j", "k"].iter().zip(spacing) {
        if s < MIN_SPACING_MM {
            return Err(bad(
                path,
                format!(
                    "voxel spacing along {axis} is {s} mm in the {} (must be ≥ {MIN_SPACING_MM} mm)",
                    name.split(' ').nth(1).unwrap_or("header")
                ),
            ));
        }
    }
    let u = [
        cols[0] / spacing[0],
        cols[1] / spacing[1],
        cols[2] / spacing[2],
    ];
    for (a, b) in [(0, 1), (0, 2), (1, 2)] {
        let cos = u[a].dot(u[b]);
        if cos.abs() > SHEAR_TOLERANCE {
            let axes = ["i", "j", "k"];
            return Err(bad(
                path,
                format!(
                    "sheared affine: voxel axes {} and {} are {:.3}° apart, not 90° (tolerance {:.3}°); \
                     resample the image to an orthogonal grid first (e.g. a tilted-gantry CT)",
                    axes[a],
                    axes[b],
                    cos.clamp(-1.0, 1.0).acos().to_degrees(),
                    SHEAR_TOLERANCE.asin().to_degrees()
                ),
            ));
        }
    }
    // exactly orthonormal, keeping the handedness
    let e0 = u[0];
    let e1 = (u[1] - e0 * e0.dot(u[1])).normalize();
    let mut e2 = e0.cross(e1);
    if e2.dot(u[2]) < 0.0 {
        e2 = -e2;
    }
    Ok((
        WorldFrame {
            name: name.into(),
            rotation: DMat3::from_cols(e0, e1, e2),
            origin_mm: origin,
        },
        spacing,
    ))
}

/// Stored values to f32 with the scaling.
fn decode(bytes: &[u8], t: NiftiDtype, big: bool, slope: f64, inter: f64, out: &mut Vec<f32>) {
    macro_rules! conv {
        ($ty:ty, $n:expr) => {
            out.extend(bytes.chunks_exact($n).map(|c| {
                let mut a = [0u8; $n];
                a.copy_from_slice(c);
                let v = if big {
                    <$ty>::from_be_bytes(a)
                } else {
                    <$ty>::from_le_bytes(a)
                };
                (v as f64 * slope + inter) as f32
            }))
        };
    }
    match t {
        NiftiDtype::U8 => out.extend(bytes.iter().map(|&v| (v as f64 * slope + inter) as f32)),
        NiftiDtype::I8 => out.extend(
            bytes
                .iter()
                .map(|&v| (v as i8 as f64 * slope + inter) as f32),
        ),
        NiftiDtype::U16 => conv!(u16, 2),
        NiftiDtype::I16 => conv!(i16, 2),
        NiftiDtype::U32 => conv!(u32, 4),
        NiftiDtype::I32 => conv!(i32, 4),
        NiftiDtype::U64 => conv!(u64, 8),
        NiftiDtype::I64 => conv!(i64, 8),
        NiftiDtype::F32 => conv!(f32, 4),
        NiftiDtype::F64 => conv!(f64, 8),
    }
}
