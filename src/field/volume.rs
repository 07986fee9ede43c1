//! Voxel grids in physical space: a region of a study's volume, with its
//! spacing and where it sits, sampled in mm by trilinear or tricubic
//! interpolation; the `LumenField` trait that sections sample through.

use glam::DVec3;
use ndarray::Array3;

/// A scalar field on a box of voxels of a study volume.
///
/// `data[[k, j, i]]` is the value at voxel `(i + origin[0], j + origin[1],
/// k + origin[2])` of the study, whose centre is at `(i*sx, j*sy, k*sz)` mm.
#[derive(Debug, Clone)]
pub struct Field3 {
    pub data: Array3<f32>,
    /// Voxel spacing `(sx, sy, sz)` in mm.
    pub spacing_mm: DVec3,
    /// Study voxel index of `data[[0, 0, 0]]`, as `[i, j, k]`.
    pub origin: [usize; 3],
    /// Dimensions of the whole study, `[nx, ny, nz]`.
    pub study_dims: [usize; 3],
}

impl Field3 {
    /// `[nx, ny, nz]` of this box.
    pub fn dims(&self) -> [usize; 3] {
        let (nz, ny, nx) = self.data.dim();
        [nx, ny, nz]
    }

    /// Continuous study voxel coordinates of a point in mm.
    pub fn to_voxel(&self, p_mm: DVec3) -> DVec3 {
        p_mm / self.spacing_mm
    }

    /// Whether a point lies inside the scanned volume: within half a voxel
    /// of the outer voxel centres.
    pub fn in_study(&self, p_mm: DVec3) -> bool {
        let v = self.to_voxel(p_mm);
        let d = self.study_dims;
        (0..3).all(|a| v[a] >= -0.5 && v[a] <= d[a] as f64 - 0.5)
    }

    /// Trilinear value at `p_mm`. Outside the scanned volume: `NaN`. In the
    /// outer half voxel of the volume: linear extrapolation from the last
    /// two voxel layers. Inside the volume but outside this box: the nearest
    /// box value (the box is chosen so that the field is constant there).
    pub fn sample(&self, p_mm: DVec3) -> f64 {
        if !self.in_study(p_mm) {
            return f64::NAN;
        }
        let v = self.to_voxel(p_mm);
        let dims = self.dims();
        let mut idx = [0usize; 3];
        let mut frac = [0f64; 3];
        for a in 0..3 {
            let top = (dims[a] - 1) as f64;
            let mut local = v[a] - self.origin[a] as f64;
            // Extrapolate only where the box edge is the study's edge.
            let lo = if self.origin[a] == 0 { -0.5 } else { 0.0 };
            let hi = if self.origin[a] + dims[a] == self.study_dims[a] {
                top + 0.5
            } else {
                top
            };
            local = local.clamp(lo, hi);
            let i0 = (local.max(0.0).floor() as usize).min(dims[a].saturating_sub(2));
            idx[a] = i0;
            frac[a] = if dims[a] > 1 { local - i0 as f64 } else { 0.0 };
        }
        let get = |di: usize, dj: usize, dk: usize| -> f64 {
            let i = (idx[0] + di).min(dims[0] - 1);
            let j = (idx[1] + dj).min(dims[1] - 1);
            let k = (idx[2] + dk).min(dims[2] - 1);
            self.data[[k, j, i]] as f64
        };
        let [fx, fy, fz] = frac;
        let c00 = get(0, 0, 0) * (1.0 - fx) + get(1, 0, 0) * fx;
        let c10 = get(0, 1, 0) * (1.0 - fx) + get(1, 1, 0) * fx;
        let c01 = get(0, 0, 1) * (1.0 - fx) + get(1, 0, 1) * fx;
        let c11 = get(0, 1, 1) * (1.0 - fx) + get(1, 1, 1) * fx;
        let c0 = c00 * (1.0 - fy) + c10 * fy;
        let c1 = c01 * (1.0 - fy) + c11 * fy;
        c0 * (1.0 - fz) + c1 * fz
    }

    /// Tricubic (Catmull-Rom) value at `p_mm`, same domain rules as
    /// [`Field3::sample`]. Its error is O(h⁴) where trilinear is O(h²):
    /// trilinear interpolation of a smooth convex profile shifts the
    /// iso-line inward by about h²κ/12, which the contours cannot afford.
    pub fn sample_cubic(&self, p_mm: DVec3) -> f64 {
        if !self.in_study(p_mm) {
            return f64::NAN;
        }
        let v = self.to_voxel(p_mm);
        let dims = self.dims();
        let mut base = [0i64; 3];
        let mut frac = [0f64; 3];
        for a in 0..3 {
            let top = (dims[a] - 1) as f64;
            let local = (v[a] - self.origin[a] as f64).clamp(-0.5, top + 0.5);
            let f = local.floor();
            base[a] = f as i64;
            frac[a] = local - f;
        }
        let (wx, wy, wz) = (
            catmull_rom(frac[0]),
            catmull_rom(frac[1]),
            catmull_rom(frac[2]),
        );
        // Indices outside the box repeat the edge; at the study's edge that
        // extrapolates the last layers, elsewhere the field is constant.
        let clampi = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
        let mut acc = 0.0;
        for (dk, wk) in wz.iter().enumerate() {
            let k = clampi(base[2] + dk as i64 - 1, dims[2]);
            for (dj, wj) in wy.iter().enumerate() {
                let j = clampi(base[1] + dj as i64 - 1, dims[1]);
                let row = self.data.slice(ndarray::s![k, j, ..]);
                let mut line = 0.0;
                for (di, wi) in wx.iter().enumerate() {
                    let i = clampi(base[0] + di as i64 - 1, dims[0]);
                    line += wi * row[i] as f64;
                }
                acc += wk * wj * line;
            }
        }
        acc
    }
}

/// Catmull-Rom weights of the four samples around a point at fraction `t`
/// past the second one.
pub fn catmull_rom(t: f64) -> [f64; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

/// The data a sample needs has not arrived (yet).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotReady;

/// A smoothed lumen field that can be sampled in mm: a whole box
/// ([`Field3`]) or the streaming window of slices.
pub trait LumenField {
    /// Tricubic value at `p_mm`; `NaN` outside the scanned volume, or −∞
    /// beside the image (outside its width or height, within its slices)
    /// where a field knows the difference; `Err(NotReady)` while a slice it
    /// needs is not final.
    fn value(&self, p_mm: DVec3) -> Result<f64, NotReady>;

    /// An upper bound of [`LumenField::value`] over every point of the
    /// axis-aligned box `lo_mm..=hi_mm`, where a field knows one cheaply
    /// and every such point's value is ready; `None` otherwise (the
    /// default). Lets a search skip a region no lumen can be in without
    /// sampling it.
    fn upper_bound(&self, _lo_mm: DVec3, _hi_mm: DVec3) -> Option<f64> {
        None
    }
}

/// How far a tricubic (Catmull–Rom) value can lie past its taps' range:
/// its weights' positive part sums to at most 1.125 on each axis (at
/// t = ½), so to at most ((1.125 + 0.125)³ + 1) / 2 ≈ 1.477 over the
/// 64 taps. A value is at most `min + CUBIC_OVERSHOOT × (max − min)` of
/// its taps.
pub const CUBIC_OVERSHOOT: f64 = 1.5;

impl LumenField for Field3 {
    fn value(&self, p_mm: DVec3) -> Result<f64, NotReady> {
        Ok(self.sample_cubic(p_mm))
    }
}

/// Separable Gaussian smoothing in place, σ in mm (per-axis in voxels from
/// the spacing), with replicated borders: a tube leaving the box keeps going.
pub fn gaussian_blur(data: &mut Array3<f32>, spacing_mm: DVec3, sigma_mm: f64) {
    if sigma_mm <= 0.0 {
        return;
    }
    let (nz, ny, nx) = data.dim();
    let dims = [nx, ny, nz];
    // dynamic allocation: once per call (one line buffer per axis)
    for axis in 0..3 {
        let s = sigma_mm / spacing_mm[axis];
        if s < 0.2 {
            continue;
        }
        let r = (3.0 * s).ceil() as isize;
        let mut kernel: Vec<f32> = (-r..=r)
            .map(|t| (-(t as f64).powi(2) / (2.0 * s * s)).exp() as f32)
            .collect();
        let sum: f32 = kernel.iter().sum();
        kernel.iter_mut().for_each(|w| *w /= sum);
        let n = dims[axis];
        let mut line = vec![0f32; n];
        let mut out = vec![0f32; n];
        let ndarray_axis = 2 - axis;
        for mut lane in data.lanes_mut(ndarray::Axis(ndarray_axis)) {
            for (l, v) in line.iter_mut().zip(lane.iter()) {
                *l = *v;
            }
            for (c, o) in out.iter_mut().enumerate() {
                let mut acc = 0f32;
                for (t, w) in kernel.iter().enumerate() {
                    let src = (c as isize + t as isize - r).clamp(0, n as isize - 1) as usize;
                    acc += w * line[src];
                }
                *o = acc;
            }
            for (v, o) in lane.iter_mut().zip(out.iter()) {
                *v = *o;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trilinear_is_exact_on_linear_fields() {
        let sp = DVec3::new(0.5, 0.7, 1.3);
        let data = Array3::from_shape_fn((5, 6, 7), |(k, j, i)| {
            (2.0 * i as f64 * sp.x - 1.0 * j as f64 * sp.y + 0.5 * k as f64 * sp.z) as f32
        });
        let f = Field3 {
            data,
            spacing_mm: sp,
            origin: [0, 0, 0],
            study_dims: [7, 6, 5],
        };
        let p = DVec3::new(1.23, 2.1, 3.3);
        let want = 2.0 * p.x - p.y + 0.5 * p.z;
        assert!((f.sample(p) - want).abs() < 1e-4);
        assert!(f.sample(DVec3::new(-1.0, 0.0, 0.0)).is_nan());
        assert!((f.sample_cubic(p) - want).abs() < 1e-4);
    }

    #[test]
    fn cubic_is_exact_on_quadratics_where_trilinear_is_not() {
        let sp = DVec3::new(0.7, 0.6, 1.5);
        let q = |p: DVec3| 0.3 * p.x * p.x - 0.2 * p.y * p.z + 0.1 * p.z * p.z;
        let data = Array3::from_shape_fn((8, 8, 8), |(k, j, i)| {
            q(DVec3::new(i as f64, j as f64, k as f64) * sp) as f32
        });
        let f = Field3 {
            data,
            spacing_mm: sp,
            origin: [0, 0, 0],
            study_dims: [8, 8, 8],
        };
        let p = DVec3::new(2.45, 2.05, 5.2);
        assert!(
            (f.sample_cubic(p) - q(p)).abs() < 1e-3,
            "{} vs {}",
            f.sample_cubic(p),
            q(p)
        );
        assert!((f.sample(p) - q(p)).abs() > 1e-2);
    }

    #[test]
    fn blur_keeps_mass_and_constants() {
        let sp = DVec3::new(0.6, 0.6, 1.2);
        let mut c = Array3::from_elem((8, 9, 10), 0.75f32);
        gaussian_blur(&mut c, sp, 0.8);
        assert!(c.iter().all(|v| (v - 0.75).abs() < 1e-5));
        let mut d = Array3::zeros((21, 21, 21));
        d[[10, 10, 10]] = 1.0f32;
        gaussian_blur(&mut d, sp, 0.8);
        let total: f32 = d.iter().sum();
        assert!((total - 1.0).abs() < 1e-4);
        // variance along x equals σ² (in mm²)
        let var_x: f64 = d
            .indexed_iter()
            .map(|((_, _, i), v)| ((i as f64 - 10.0) * sp.x).powi(2) * *v as f64)
            .sum();
        assert!((var_x - 0.64).abs() < 0.02, "var_x {var_x}");
    }
}
