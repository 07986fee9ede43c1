//! NIfTI-1 intake: a `.nii` or `.nii.gz` volume (a CT or a binary mask),
//! its header read with the `nifti` crate, and a phantom writer in that
//! format.
//!
//! [`read`] gives the whole volume in memory as f32 (scl_slope/scl_inter
//! applied), i fastest, and the rigid frame that maps the voxel frame of
//! DESIGN §3 (voxel `(i, j, k)` at `(i·sx, j·sy, k·sz)` mm) onto the file's
//! world frame (RAS+, mm): from the sform when `sform_code > 0`, else from
//! the qform, else the bare voxel grid. A sheared affine (as a tilted-gantry
//! CT converted without resampling gives) is refused: the method's voxel
//! frame has orthogonal axes.
//!
//! Only single-file NIfTI-1 is read (magic `n+1`); a `.hdr`/`.img` pair and
//! NIfTI-2 are refused with a message saying so.

use std::borrow::Cow;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use ::nifti::{Endianness, NiftiHeader};
use flate2::Compression;
use flate2::read::MultiGzDecoder;
use flate2::write::GzEncoder;
use glam::{DMat3, DQuat, DVec3};

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::intake::series::{Dtype, MIN_SPACING_MM};
use crate::phantom::{PhantomSpec, TubeTruth, render_slice};

/// Largest accepted |cosine| between two voxel axes of the affine (after
/// removing the spacing): 1e-3 is 0.057°. Float32 rounding of a rigid
/// affine stays far below it; a 1° gantry tilt is 17e-3.
pub const SHEAR_TOLERANCE: f64 = 1e-3;

/// Bytes of the NIfTI-1 header, and where single-file data may start
/// (header + the 4-byte extension flag).
const HEADER_BYTES: usize = 348;
const MIN_VOX_OFFSET: usize = 352;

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

fn bad(path: &Path, m: impl Into<String>) -> Error {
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
    let stream_err = |e: std::io::Error| {
        bad(
            path,
            format!("cannot decompress the gzip stream (truncated or corrupt .nii.gz?): {e}"),
        )
    };
    // gzip is recognised by its magic, whatever the name says
    let mut gz = raw
        .starts_with(&[0x1f, 0x8b])
        .then(|| MultiGzDecoder::new(&raw[..]));
    let mut head = [0u8; HEADER_BYTES];
    let got = match &mut gz {
        Some(src) => read_full(src, &mut head).map_err(stream_err)?,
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
    let h = NiftiHeader::from_reader(&head[..])
        .map_err(|e| bad(path, format!("invalid NIfTI-1 header: {e}")))?;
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
    let body: Cow<[u8]> = match &mut gz {
        Some(src) => {
            // skip the extensions, then decompress no more than the header says
            let skip = offset - HEADER_BYTES as u64;
            let skipped =
                std::io::copy(&mut src.take(skip), &mut std::io::sink()).map_err(stream_err)?;
            let mut bytes = Vec::new();
            if skipped == skip {
                src.take(need as u64)
                    .read_to_end(&mut bytes)
                    .map_err(stream_err)?;
            }
            Cow::Owned(bytes)
        }
        None => Cow::Borrowed(raw.get(offset as usize..).unwrap_or_default()),
    };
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
    let (slope, inter) = if h.scl_slope != 0.0 && h.scl_slope.is_finite() {
        let inter = if h.scl_inter.is_finite() {
            h.scl_inter as f64
        } else {
            0.0
        };
        (h.scl_slope as f64, inter)
    } else {
        (1.0, 0.0)
    };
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

// ---------------------------------------------------------------------------
// Writer

/// The grid and the stored type of a volume to write.
struct Layout<'a> {
    dims: [usize; 3],
    spacing_mm: [f64; 3],
    frame: &'a WorldFrame,
    stored: NiftiDtype,
    scl_slope: f32,
    scl_inter: f32,
    big_endian: bool,
    description: &'a str,
}

/// The 348-byte header and the 4-byte extension flag of a single-file
/// NIfTI-1 volume with an sform and a qform (both code 1, scanner).
fn header_bytes(l: &Layout) -> Result<Vec<u8>> {
    let mut h = vec![0u8; MIN_VOX_OFFSET];
    let big = l.big_endian;
    let put_i16 = |h: &mut Vec<u8>, at: usize, v: i16| {
        let b = if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        h[at..at + 2].copy_from_slice(&b);
    };
    let put_i32 = |h: &mut Vec<u8>, at: usize, v: i32| {
        let b = if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        h[at..at + 4].copy_from_slice(&b);
    };
    let put_f32 = |h: &mut Vec<u8>, at: usize, v: f64| {
        let v = v as f32;
        let b = if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        h[at..at + 4].copy_from_slice(&b);
    };
    put_i32(&mut h, 0, HEADER_BYTES as i32);
    h[38] = b'r'; // "regular", as most writers set it
    put_i16(&mut h, 40, 3);
    for (q, &n) in l.dims.iter().enumerate() {
        let n = i16::try_from(n)
            .map_err(|_| Error::Config(format!("dimension {n} does not fit NIfTI-1 (≤ 32767)")))?;
        put_i16(&mut h, 42 + 2 * q, n);
    }
    for q in 4..8 {
        put_i16(&mut h, 40 + 2 * q, 1);
    }
    put_i16(&mut h, 70, l.stored.code());
    put_i16(&mut h, 72, (8 * l.stored.bytes()) as i16);
    // pixdim[0] = qfac: −1 when the voxel axes are a left-handed set
    let r = l.frame.rotation;
    let qfac = if r.determinant() < 0.0 { -1.0 } else { 1.0 };
    put_f32(&mut h, 76, qfac);
    for q in 0..3 {
        put_f32(&mut h, 80 + 4 * q, l.spacing_mm[q]);
    }
    for q in 3..7 {
        put_f32(&mut h, 80 + 4 * q, 1.0);
    }
    put_f32(&mut h, 108, MIN_VOX_OFFSET as f64);
    put_f32(&mut h, 112, l.scl_slope as f64);
    put_f32(&mut h, 116, l.scl_inter as f64);
    h[123] = 2 | 8; // mm, s
    let d = l.description.as_bytes();
    let n = d.len().min(79);
    h[148..148 + n].copy_from_slice(&d[..n]);
    put_i16(&mut h, 252, 1);
    put_i16(&mut h, 254, 1);
    // qform: the proper rotation (third column flipped by qfac)
    let proper = DMat3::from_cols(r.x_axis, r.y_axis, r.z_axis * qfac);
    let mut quat = DQuat::from_mat3(&proper).normalize();
    if quat.w < 0.0 {
        quat = -quat;
    }
    put_f32(&mut h, 256, quat.x);
    put_f32(&mut h, 260, quat.y);
    put_f32(&mut h, 264, quat.z);
    let o = l.frame.origin_mm;
    put_f32(&mut h, 268, o.x);
    put_f32(&mut h, 272, o.y);
    put_f32(&mut h, 276, o.z);
    // sform: rotation · diag(spacing), then the origin
    let c = [
        r.x_axis * l.spacing_mm[0],
        r.y_axis * l.spacing_mm[1],
        r.z_axis * l.spacing_mm[2],
    ];
    for (row, at) in [280usize, 296, 312].iter().enumerate() {
        for (q, col) in c.iter().enumerate() {
            put_f32(&mut h, at + 4 * q, col[row]);
        }
        put_f32(&mut h, at + 12, o[row]);
    }
    h[344..348].copy_from_slice(b"n+1\0");
    Ok(h)
}

fn is_gz_name(path: &Path) -> bool {
    path.to_string_lossy()
        .to_ascii_lowercase()
        .ends_with(".nii.gz")
}

/// Writes a volume slice by slice: `fill(k, bytes)` puts slice k's stored
/// bytes (in the layout's byte order) into `bytes`. `*.tmp`, then renamed.
fn write_volume(path: &Path, l: &Layout, fill: &mut dyn FnMut(usize, &mut Vec<u8>)) -> Result<()> {
    let name = path.to_string_lossy().to_ascii_lowercase();
    let gz = is_gz_name(path);
    if !gz && !name.ends_with(".nii") {
        return Err(bad(path, "a NIfTI file name must end in .nii or .nii.gz"));
    }
    crate::intake::dicom::check_rotation(&l.frame.rotation, false)?;
    let head = header_bytes(l)?;
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let file = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let io = |e: std::io::Error| Error::io(&tmp, e);
    let mut out: Box<dyn Write> = if gz {
        Box::new(GzEncoder::new(BufWriter::new(file), Compression::fast()))
    } else {
        Box::new(BufWriter::new(file))
    };
    out.write_all(&head).map_err(io)?;
    let mut bytes = Vec::with_capacity(l.dims[0] * l.dims[1] * l.stored.bytes());
    for k in 0..l.dims[2] {
        bytes.clear();
        fill(k, &mut bytes);
        out.write_all(&bytes).map_err(io)?;
    }
    out.flush().map_err(io)?;
    drop(out); // the gzip trailer is written when the encoder drops
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Writes a phantom as a `.nii` or `.nii.gz` volume (by the name's
/// extension) with an sform and a qform (code 1) that put voxel (0, 0, 0)
/// at `origin_mm` in the orientation of an axial DICOM series converted to
/// NIfTI: i towards −x, j towards −y, k towards +z (RAS+; rotation
/// diag(−1, −1, 1), a proper rotation).
///
/// CT specs: `i16` as i16 HU (rounded), `u16` as u16 stored HU + 1024 with
/// scl_inter −1024 (so that [`read`] gives HU again); a `u8` mask as u8
/// 0/255. The volume is written slice by slice as `*.tmp`, then renamed.
///
/// # Errors
/// The name does not end in `.nii`/`.nii.gz`; a dimension above 32767;
/// the file cannot be written.
pub fn write_phantom(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    path: &Path,
    origin_mm: [f64; 3],
) -> Result<()> {
    write_phantom_in(spec, truth, path, &phantom_frame(origin_mm))
}

/// The frame [`write_phantom`] writes a phantom in: i → −x, j → −y (as an
/// axial DICOM converted to NIfTI usually is), voxel (0, 0, 0) at `origin_mm`.
pub fn phantom_frame(origin_mm: [f64; 3]) -> WorldFrame {
    WorldFrame {
        name: "NIfTI sform (RAS+), mm".into(),
        rotation: DMat3::from_diagonal(DVec3::new(-1.0, -1.0, 1.0)),
        origin_mm: DVec3::from_array(origin_mm),
    }
}

/// As [`write_phantom`], in any orthonormal frame (left-handed ones too):
/// [`read`] gives back `frame` (to float32 precision).
///
/// # Errors
/// As [`write_phantom`]; a rotation that is not orthonormal
/// (`Error::Config`).
pub fn write_phantom_in(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    path: &Path,
    frame: &WorldFrame,
) -> Result<()> {
    let (stored, inter) = match spec.dtype {
        Dtype::U8 => (NiftiDtype::U8, 0.0),
        Dtype::I16 => (NiftiDtype::I16, 0.0),
        Dtype::U16 => (NiftiDtype::U16, -1024.0),
    };
    let description = format!("lumenmesh {:?} phantom", spec.preset);
    let layout = Layout {
        dims: [spec.width, spec.height, spec.slices],
        spacing_mm: spec.spacing_mm,
        frame,
        stored,
        scl_slope: 1.0,
        scl_inter: inter,
        big_endian: false,
        description: &description,
    };
    let mut vals = Vec::new();
    write_volume(path, &layout, &mut |k, bytes| {
        render_slice(spec, truth, k, &mut vals);
        for &v in &vals {
            match spec.dtype {
                Dtype::U8 => bytes.push(v.round().clamp(0.0, 255.0) as u8),
                Dtype::I16 => bytes
                    .extend_from_slice(&(v.round().clamp(-32768.0, 32767.0) as i16).to_le_bytes()),
                Dtype::U16 => bytes.extend_from_slice(
                    &((v + 1024.0).round().clamp(0.0, 65535.0) as u16).to_le_bytes(),
                ),
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::phantom::Preset;

    const ORIGIN: [f64; 3] = [-120.3, 85.25, -402.5];

    fn small_spec(dtype: Dtype) -> PhantomSpec {
        let mut spec = PhantomSpec::new(Preset::Straight);
        spec.width = 48;
        spec.height = 40;
        spec.slices = 30;
        spec.dtype = dtype;
        spec
    }

    fn assert_matches_phantom(v: &NiftiVolume, spec: &PhantomSpec, truth: &TubeTruth) {
        assert_eq!(v.dims, [spec.width, spec.height, spec.slices]);
        let mut vals = Vec::new();
        for k in 0..spec.slices {
            render_slice(spec, truth, k, &mut vals);
            for (p, (&want, &got)) in vals.iter().zip(v.slice(k)).enumerate() {
                assert_eq!(got as f64, want.round(), "slice {k} voxel {p}");
            }
        }
    }

    fn read_err(path: &Path) -> String {
        match read(path) {
            Ok(v) => panic!("read accepted a bad file ({:?})", v.dims),
            Err(e) => e.to_string(),
        }
    }

    /// Overwrites bytes of an uncompressed file.
    fn patch(path: &Path, at: usize, bytes: &[u8]) {
        let mut b = std::fs::read(path).unwrap();
        b[at..at + bytes.len()].copy_from_slice(bytes);
        std::fs::write(path, b).unwrap();
    }

    #[test]
    fn a_phantom_reads_back_as_nii_and_nii_gz() {
        let dir = tempfile::tempdir().unwrap();
        let spec = small_spec(Dtype::I16);
        let truth = TubeTruth::new(&spec);
        for name in ["ct.nii", "ct.nii.gz"] {
            let path = dir.path().join(name);
            write_phantom(&spec, &truth, &path, ORIGIN).unwrap();
            let v = read(&path).unwrap();
            assert_eq!(v.stored, NiftiDtype::I16);
            for (a, b) in v.spacing_mm.iter().zip(spec.spacing_mm) {
                assert!((a - b).abs() < 1e-6, "{:?}", v.spacing_mm);
            }
            // float32 in the header: -120.3 is kept to ~1e-5 mm
            assert!((v.frame.origin_mm - DVec3::from_array(ORIGIN)).length() < 1e-4);
            let flip = DMat3::from_diagonal(DVec3::new(-1.0, -1.0, 1.0));
            assert!(v.frame.rotation.abs_diff_eq(flip, 1e-7));
            assert!(v.frame.name.contains("sform"));
            assert!(!v.frame.mirrors());
            assert_matches_phantom(&v, &spec, &truth);
        }
        let plain = std::fs::metadata(dir.path().join("ct.nii")).unwrap().len();
        let packed = std::fs::metadata(dir.path().join("ct.nii.gz"))
            .unwrap()
            .len();
        assert!(packed < plain);
    }

    #[test]
    fn masks_and_scaled_u16_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::U8);
        spec.slices = 10;
        let truth = TubeTruth::new(&spec);
        let path = dir.path().join("mask.nii.gz");
        write_phantom(&spec, &truth, &path, ORIGIN).unwrap();
        let v = read(&path).unwrap();
        assert_eq!(v.stored, NiftiDtype::U8);
        assert!(v.data.iter().all(|&x| x == 0.0 || x == 255.0));
        assert!(v.data.contains(&255.0));
        assert_matches_phantom(&v, &spec, &truth);

        spec.dtype = Dtype::U16;
        let path = dir.path().join("ct16.nii");
        write_phantom(&spec, &truth, &path, ORIGIN).unwrap();
        let v = read(&path).unwrap();
        assert_eq!(v.stored, NiftiDtype::U16);
        assert_matches_phantom(&v, &spec, &truth);
    }

    #[test]
    fn the_qform_gives_the_same_frame_and_any_rigid_frame_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::I16);
        spec.slices = 5;
        let truth = TubeTruth::new(&spec);
        let turn = DMat3::from_quat(DQuat::from_axis_angle(
            DVec3::new(1.0, -2.0, 0.5).normalize(),
            2.5,
        ));
        let mirrored = DMat3::from_cols(turn.x_axis, turn.y_axis, -turn.z_axis);
        for rot in [turn, mirrored] {
            let frame = WorldFrame {
                name: String::new(),
                rotation: rot,
                origin_mm: DVec3::new(12.5, -30.0, 7.25),
            };
            let path = dir.path().join("oblique.nii");
            write_phantom_in(&spec, &truth, &path, &frame).unwrap();
            let v = read(&path).unwrap();
            assert!(
                v.frame.rotation.abs_diff_eq(rot, 1e-6),
                "{:?}",
                v.frame.rotation
            );
            assert!((v.frame.origin_mm - frame.origin_mm).length() < 1e-5);
            assert_eq!(v.frame.mirrors(), rot.determinant() < 0.0);
            // sform_code = 0: the qform says the same
            patch(&path, 254, &0i16.to_le_bytes());
            let q = read(&path).unwrap();
            assert!(q.frame.name.contains("qform"));
            assert!(
                q.frame.rotation.abs_diff_eq(rot, 1e-6),
                "{:?}",
                q.frame.rotation
            );
            assert!((q.frame.origin_mm - frame.origin_mm).length() < 1e-5);
            for (a, b) in q.spacing_mm.iter().zip(spec.spacing_mm) {
                assert!((a - b).abs() < 1e-6);
            }
            // neither: the bare grid
            patch(&path, 252, &0i16.to_le_bytes());
            let g = read(&path).unwrap();
            assert!(g.frame.rotation.abs_diff_eq(DMat3::IDENTITY, 0.0));
            assert_eq!(g.frame.origin_mm, DVec3::ZERO);
        }
    }

    #[test]
    fn scaling_big_endian_and_float_voxels_decode() {
        let dir = tempfile::tempdir().unwrap();
        let frame = WorldFrame::voxel();
        let vals: Vec<f32> = vec![-1.5, 0.0, 2.25, 1e6, f32::NAN, 7.0];
        let layout = Layout {
            dims: [3, 2, 1],
            spacing_mm: [0.5, 0.75, 2.0],
            frame: &frame,
            stored: NiftiDtype::F32,
            scl_slope: 2.0,
            scl_inter: 10.0,
            big_endian: true,
            description: "test",
        };
        let path = dir.path().join("be.nii");
        write_volume(&path, &layout, &mut |_, b| {
            for v in &vals {
                b.extend_from_slice(&v.to_be_bytes());
            }
        })
        .unwrap();
        let v = read(&path).unwrap();
        assert_eq!(v.dims, [3, 2, 1]);
        assert_eq!(v.spacing_mm, [0.5, 0.75, 2.0]);
        for (got, want) in v.data.iter().zip(&vals) {
            if want.is_nan() {
                assert!(got.is_nan());
            } else {
                assert_eq!(*got, want * 2.0 + 10.0);
            }
        }
    }

    #[test]
    fn bad_files_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::I16);
        spec.slices = 6;
        let truth = TubeTruth::new(&spec);
        let good = dir.path().join("good.nii");
        write_phantom(&spec, &truth, &good, ORIGIN).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let case = |name: &str, b: &[u8], expect: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, b).unwrap();
            let msg = read_err(&p);
            assert!(msg.contains(name), "{msg}");
            assert!(msg.contains(expect), "{name}: {msg}");
        };
        case("short_data.nii", &bytes[..bytes.len() - 100], "truncated");
        case("short_header.nii", &bytes[..100], "truncated");
        let mut b = bytes.clone();
        b[344..348].copy_from_slice(b"abcd");
        case("bad_magic.nii", &b, "magic");
        case("text.nii", &[b'x'; 400], "not a NIfTI-1 file");
        let mut b = bytes.clone();
        b[344..348].copy_from_slice(b"ni1\0");
        case("pair.nii", &b, ".hdr/.img");
        // four-dimensional, three volumes
        let mut b = bytes.clone();
        b[40..42].copy_from_slice(&4i16.to_le_bytes());
        b[48..50].copy_from_slice(&3i16.to_le_bytes());
        case("four_d.nii", &b, "3 volumes");
        // sheared sform: i has a y component
        let mut b = bytes.clone();
        b[296..300].copy_from_slice(&0.3f32.to_le_bytes());
        case("sheared.nii", &b, "sheared");
        // complex datatype
        let mut b = bytes.clone();
        b[70..72].copy_from_slice(&32i16.to_le_bytes());
        case("complex.nii", &b, "datatype code 32");
        // zero dimension
        let mut b = bytes.clone();
        b[44..46].copy_from_slice(&0i16.to_le_bytes());
        case("zero_dim.nii", &b, "dim[2]");
        // a truncated and a corrupt gzip stream
        let gz = dir.path().join("good.nii.gz");
        write_phantom(&spec, &truth, &gz, ORIGIN).unwrap();
        let zb = std::fs::read(&gz).unwrap();
        case("short.nii.gz", &zb[..zb.len() / 2], "truncated");
        let mut b = zb.clone();
        for x in &mut b[20..60] {
            *x ^= 0x5a;
        }
        let p = dir.path().join("corrupt.nii.gz");
        std::fs::write(&p, &b).unwrap();
        assert!(read_err(&p).contains("corrupt.nii.gz"));
        // a missing file
        let msg = read_err(&dir.path().join("absent.nii"));
        assert!(msg.contains("absent.nii"), "{msg}");
        // writer refusals
        let bad_name = dir.path().join("volume.img");
        assert!(write_phantom(&spec, &truth, &bad_name, ORIGIN).is_err());
    }
}
