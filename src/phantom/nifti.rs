//! The NIfTI-1 writer: a volume as `.nii` or `.nii.gz` with an sform and
//! a qform, and the phantoms written that way, which
//! [`crate::intake::nifti::read`] reads back in the frame they were
//! written in.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use flate2::Compression;
use flate2::write::GzEncoder;
use glam::{DMat3, DQuat, DVec3};

use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::intake::decode::Dtype;
use crate::intake::nifti::{HEADER_BYTES, MIN_VOX_OFFSET, NiftiDtype, bad};
use crate::phantom::{
    CT_STORAGE_OFFSET_HU, PhantomSpec, TubeTruth, check_rotation, ct_stored_u16, render_slice,
};

/// The grid and the stored type of a volume to write.
pub(crate) struct NiftiLayout<'a> {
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
pub(crate) fn header_bytes(l: &NiftiLayout) -> Result<Vec<u8>> {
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
pub(crate) fn write_volume(
    path: &Path,
    l: &NiftiLayout,
    fill: &mut dyn FnMut(usize, &mut Vec<u8>),
) -> Result<()> {
    let name = path.to_string_lossy().to_ascii_lowercase();
    let gz = is_gz_name(path);
    if !gz && !name.ends_with(".nii") {
        return Err(bad(path, "a NIfTI file name must end in .nii or .nii.gz"));
    }
    check_rotation(&l.frame.rotation, false)?;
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
/// CT specs: `i16` as i16 HU (rounded), `u16` as u16 stored HU + [`CT_STORAGE_OFFSET_HU`]
/// with scl_inter −1024 (so that [`read`] gives HU again); a `u8` mask as u8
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
        Dtype::U16 => (NiftiDtype::U16, -CT_STORAGE_OFFSET_HU as f32),
    };
    let description = format!("lumenmesh {:?} phantom", spec.preset);
    let layout = NiftiLayout {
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
                Dtype::U16 => bytes.extend_from_slice(&ct_stored_u16(v).to_le_bytes()),
            }
        }
    })
}

#[cfg(test)]
mod tests;
