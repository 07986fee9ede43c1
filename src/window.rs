//! The streaming lumen field: a window of smoothed slices, built as the
//! membership slices arrive, that answers point samples in mm — or says the
//! data a sample needs has not arrived yet.
//!
//! The Gaussian smoothing is separable: each slice is smoothed in-plane as
//! it arrives (only around its lumen: the field is 0 far from it), and a
//! smoothed slice `k` is final once slice `k + R` has arrived (R = the
//! z-kernel's radius) or the acquisition has ended (then the last slice is
//! replicated, as the batch blur's border does). Final slices live in a
//! fixed-size ring buffer; older ones are dropped.

use glam::DVec3;
use std::collections::VecDeque;

use ringbuf::HeapRb;

use crate::series::FULL;
use crate::volume::{Field3, LumenField, NotReady};

/// A rectangle of one smoothed slice; values outside it are 0.
#[derive(Debug, Clone, Default)]
struct Rect {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
    data: Vec<f32>,
}

impl Rect {
    #[inline]
    fn get(&self, i: usize, j: usize) -> f32 {
        if i < self.x0 || j < self.y0 || i >= self.x0 + self.w || j >= self.y0 + self.h {
            return 0.0;
        }
        self.data[(j - self.y0) * self.w + (i - self.x0)]
    }
}

struct Layer {
    k: usize,
    rect: Rect,
}

fn kernel(sigma_vox: f64) -> Vec<f32> {
    if sigma_vox < 0.2 {
        return vec![1.0];
    }
    let r = (3.0 * sigma_vox).ceil() as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|t| (-(t as f64).powi(2) / (2.0 * sigma_vox * sigma_vox)).exp() as f32)
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|w| *w /= s);
    k
}

/// The window of smoothed slices.
pub struct SliceWindow {
    width: usize,
    height: usize,
    spacing_mm: DVec3,
    kx: Vec<f32>,
    ky: Vec<f32>,
    kz: Vec<f32>,
    /// In-plane smoothed slices not yet final (the z-kernel's support).
    pending: HeapRb<Layer>,
    /// Final smoothed slices, consecutive, oldest first, at most `capacity`.
    finals: VecDeque<Layer>,
    capacity: usize,
    arrived: usize,
    finalized: usize,
    total: Option<usize>,
    /// Replica of slice 0 for the z-blur's lower border.
    first: Option<Rect>,
    /// Scratch for the in-plane blur (made once).
    line: Vec<f32>,
}

impl SliceWindow {
    /// A window for `width × height` slices of the given spacing, smoothing
    /// σ (mm), holding the last `capacity` final slices.
    pub fn new(
        width: usize,
        height: usize,
        spacing_mm: DVec3,
        sigma_mm: f64,
        capacity: usize,
    ) -> Self {
        let sig = |a: usize| {
            if sigma_mm > 0.0 {
                sigma_mm / spacing_mm[a]
            } else {
                0.0
            }
        };
        let kz = kernel(sig(2));
        let rz = kz.len() / 2;
        SliceWindow {
            width,
            height,
            spacing_mm,
            kx: kernel(sig(0)),
            ky: kernel(sig(1)),
            pending: HeapRb::new(2 * rz + 1),
            finals: VecDeque::new(),
            capacity: capacity.max(2 * rz + 4),
            kz,
            arrived: 0,
            finalized: 0,
            total: None,
            first: None,
            line: Vec::new(),
        }
    }

    /// Slices pushed so far.
    pub fn arrived(&self) -> usize {
        self.arrived
    }

    /// Slices whose smoothed field is final.
    pub fn finalized(&self) -> usize {
        self.finalized
    }

    pub fn total(&self) -> Option<usize> {
        self.total
    }

    pub fn spacing_mm(&self) -> DVec3 {
        self.spacing_mm
    }

    /// `[nx, ny, nz]` as far as known (nz: slices arrived).
    pub fn dims(&self) -> [usize; 3] {
        [self.width, self.height, self.total.unwrap_or(self.arrived)]
    }

    fn rz(&self) -> usize {
        self.kz.len() / 2
    }

    /// In-plane smoothing of one membership slice around its lumen.
    fn smooth_in_plane(&mut self, membership: &[u8]) -> Rect {
        let (w, h) = (self.width, self.height);
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        for j in 0..h {
            let row = &membership[j * w..(j + 1) * w];
            if let Some(first) = row.iter().position(|&m| m > 0) {
                let last = row.iter().rposition(|&m| m > 0).unwrap_or(first);
                x0 = x0.min(first);
                x1 = x1.max(last);
                y0 = y0.min(j);
                y1 = y1.max(j);
            }
        }
        if x0 == usize::MAX {
            return Rect::default();
        }
        let (mx, my) = (self.kx.len() / 2 + 1, self.ky.len() / 2 + 1);
        let (x0, y0) = (x0.saturating_sub(mx), y0.saturating_sub(my));
        let (x1, y1) = ((x1 + mx).min(w - 1), (y1 + my).min(h - 1));
        let (rw, rh) = (x1 - x0 + 1, y1 - y0 + 1);
        let scale = 1.0 / FULL as f32;
        // dynamic allocation: once per slice (the rectangle)
        let mut tmp = vec![0f32; rw * rh];
        let rx = (self.kx.len() / 2) as isize;
        for j in 0..rh {
            let src = &membership[(y0 + j) * w..(y0 + j + 1) * w];
            for i in 0..rw {
                let mut acc = 0f32;
                for (t, wt) in self.kx.iter().enumerate() {
                    let gi = (x0 + i) as isize + t as isize - rx;
                    let gi = gi.clamp(0, w as isize - 1) as usize;
                    acc += wt * src[gi] as f32;
                }
                tmp[j * rw + i] = acc * scale;
            }
        }
        // y pass (replicated borders of the slice: read from the full
        // slice where the rectangle's border is not the image's).
        let ry = (self.ky.len() / 2) as isize;
        let mut out = vec![0f32; rw * rh];
        self.line.resize(rh, 0.0);
        for i in 0..rw {
            for j in 0..rh {
                let mut acc = 0f32;
                for (t, wt) in self.ky.iter().enumerate() {
                    let gj = (y0 + j) as isize + t as isize - ry;
                    let v = if gj < 0 || gj >= h as isize {
                        let gj = gj.clamp(0, h as isize - 1) as usize;
                        if gj >= y0 && gj < y0 + rh {
                            tmp[(gj - y0) * rw + i]
                        } else {
                            0.0
                        }
                    } else {
                        let gj = gj as usize;
                        if gj >= y0 && gj < y0 + rh {
                            tmp[(gj - y0) * rw + i]
                        } else {
                            0.0
                        }
                    };
                    acc += wt * v;
                }
                out[j * rw + i] = acc;
            }
        }
        Rect {
            x0,
            y0,
            w: rw,
            h: rh,
            data: out,
        }
    }

    /// The in-plane smoothed slice `k` among `pending`, with the borders
    /// replicated (slice 0 below, the last slice past the end).
    fn pending_rect<'a>(
        pending: (&'a [Layer], &'a [Layer]),
        first: Option<&'a Rect>,
        total: Option<usize>,
        k: isize,
    ) -> Option<&'a Rect> {
        let k = if k < 0 { return first } else { k as usize };
        let k = match total {
            Some(n) if k >= n => n - 1,
            _ => k,
        };
        pending
            .0
            .iter()
            .chain(pending.1)
            .find(|l| l.k == k)
            .map(|l| &l.rect)
    }

    /// The final smoothing of slice `k` (all of its z-support present).
    fn finalize(&mut self, k: usize) {
        let rz = self.rz() as isize;
        let (first, total) = (self.first.as_ref(), self.total);
        let pending = self.pending.as_slices();
        let get = |k: isize| Self::pending_rect(pending, first, total, k);
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
        for t in -rz..=rz {
            if let Some(r) = get(k as isize + t).filter(|r| r.w > 0) {
                x0 = x0.min(r.x0);
                y0 = y0.min(r.y0);
                x1 = x1.max(r.x0 + r.w - 1);
                y1 = y1.max(r.y0 + r.h - 1);
            }
        }
        let rect = if x0 == usize::MAX {
            Rect::default()
        } else {
            let (rw, rh) = (x1 - x0 + 1, y1 - y0 + 1);
            let mut data = vec![0f32; rw * rh];
            for (t, wt) in (-rz..=rz).zip(self.kz.iter()) {
                if let Some(r) = get(k as isize + t).filter(|r| r.w > 0) {
                    for j in 0..r.h {
                        let dst = (r.y0 + j - y0) * rw + (r.x0 - x0);
                        for (d, s) in data[dst..dst + r.w]
                            .iter_mut()
                            .zip(&r.data[j * r.w..(j + 1) * r.w])
                        {
                            *d += wt * s;
                        }
                    }
                }
            }
            Rect {
                x0,
                y0,
                w: rw,
                h: rh,
                data,
            }
        };
        if self.finals.len() == self.capacity {
            self.finals.pop_front();
        }
        self.finals.push_back(Layer { k, rect });
        self.finalized = k + 1;
    }

    /// Adds the next slice's membership (`width × height`, 0..=255).
    pub fn push(&mut self, membership: &[u8]) {
        let rect = self.smooth_in_plane(membership);
        let k = self.arrived;
        if k == 0 {
            self.first = Some(rect.clone());
        }
        self.pending.push_overwrite(Layer { k, rect });
        self.arrived += 1;
        let rz = self.rz();
        if self.arrived > rz {
            let ready = self.arrived - 1 - rz;
            while self.finalized <= ready {
                self.finalize(self.finalized);
            }
        }
    }

    /// The acquisition has ended: every slice becomes final.
    pub fn finish(&mut self) {
        if self.arrived == 0 {
            self.total = Some(0);
            return;
        }
        self.total = Some(self.arrived);
        while self.finalized < self.arrived {
            self.finalize(self.finalized);
        }
    }

    fn layer(&self, k: usize) -> Option<&Rect> {
        let first = self.finals.front()?.k;
        self.finals.get(k.checked_sub(first)?).map(|l| &l.rect)
    }

    /// A box of the final field (study voxel indices `lo..=hi`), for the
    /// GVF. Not ready while a slice of it is not final; slices that left the
    /// window read as 0.
    pub fn extract_box(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Field3, NotReady> {
        if hi[2] >= self.finalized {
            return Err(NotReady);
        }
        let dims = [hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1];
        let mut data = ndarray::Array3::<f32>::zeros((dims[2], dims[1], dims[0]));
        for k in 0..dims[2] {
            if let Some(r) = self.layer(lo[2] + k) {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        data[[k, j, i]] = r.get(lo[0] + i, lo[1] + j);
                    }
                }
            }
        }
        let nz = self.total.unwrap_or(usize::MAX / 2);
        Ok(Field3 {
            data,
            spacing_mm: self.spacing_mm,
            origin: lo,
            study_dims: [self.width, self.height, nz],
        })
    }
}

/// A 4-connected lumen region of one smoothed slice.
#[derive(Debug, Clone)]
pub struct Blob {
    pub area_mm2: f64,
    /// Centroid in mm (z: the slice's).
    pub centroid_mm: DVec3,
    /// Principal axes in the slice plane: (major unit vector, major and
    /// minor standard deviations in mm).
    pub major: DVec3,
    pub sd_major_mm: f64,
    pub sd_minor_mm: f64,
    /// The region's extreme points along `major`, mm.
    pub ends_mm: (DVec3, DVec3),
}

impl SliceWindow {
    /// Lumen regions (smoothed field ≥ `iso`) of final slice `k`, largest
    /// first; empty if the slice is not final or held no lumen.
    pub fn blobs(&self, k: usize, iso: f64) -> Vec<Blob> {
        let Some(r) = self.layer(k) else {
            return Vec::new();
        };
        if r.w == 0 {
            return Vec::new();
        }
        let iso = iso as f32;
        let mut seen = vec![false; r.w * r.h];
        let mut out = Vec::new();
        let sp = self.spacing_mm;
        let mut stack = Vec::new();
        for start in 0..r.w * r.h {
            if seen[start] || r.data[start] < iso {
                continue;
            }
            seen[start] = true;
            stack.clear();
            stack.push(start);
            let mut px: Vec<(f64, f64)> = Vec::new();
            while let Some(n) = stack.pop() {
                let (i, j) = (n % r.w, n / r.w);
                px.push(((r.x0 + i) as f64 * sp.x, (r.y0 + j) as f64 * sp.y));
                let nb = [
                    (i.wrapping_sub(1), j),
                    (i + 1, j),
                    (i, j.wrapping_sub(1)),
                    (i, j + 1),
                ];
                for (a, b) in nb {
                    if a < r.w && b < r.h {
                        let m = b * r.w + a;
                        if !seen[m] && r.data[m] >= iso {
                            seen[m] = true;
                            stack.push(m);
                        }
                    }
                }
            }
            let n = px.len() as f64;
            let (mx, my) = (
                px.iter().map(|p| p.0).sum::<f64>() / n,
                px.iter().map(|p| p.1).sum::<f64>() / n,
            );
            let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
            for p in &px {
                let (dx, dy) = (p.0 - mx, p.1 - my);
                sxx += dx * dx;
                syy += dy * dy;
                sxy += dx * dy;
            }
            let (sxx, syy, sxy) = (sxx / n, syy / n, sxy / n);
            let tr = sxx + syy;
            let det = sxx * syy - sxy * sxy;
            let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
            let (l1, l2) = (0.5 * tr + disc, (0.5 * tr - disc).max(0.0));
            let major = if sxy.abs() > 1e-12 {
                DVec3::new(l1 - syy, sxy, 0.0).normalize()
            } else if sxx >= syy {
                DVec3::X
            } else {
                DVec3::Y
            };
            let proj = |p: &(f64, f64)| (p.0 - mx) * major.x + (p.1 - my) * major.y;
            let lo = px.iter().map(proj).fold(f64::INFINITY, f64::min);
            let hi = px.iter().map(proj).fold(f64::NEG_INFINITY, f64::max);
            let c = DVec3::new(mx, my, k as f64 * sp.z);
            out.push(Blob {
                area_mm2: n * sp.x * sp.y,
                centroid_mm: c,
                major,
                sd_major_mm: l1.sqrt(),
                sd_minor_mm: l2.sqrt(),
                ends_mm: (c + major * lo, c + major * hi),
            });
        }
        out.sort_by(|a, b| b.area_mm2.total_cmp(&a.area_mm2));
        out
    }
}

impl LumenField for SliceWindow {
    fn value(&self, p_mm: DVec3) -> Result<f64, NotReady> {
        let v = p_mm / self.spacing_mm;
        let (nx, ny) = (self.width as f64, self.height as f64);
        if v.x < -0.5 || v.y < -0.5 || v.z < -0.5 || v.x > nx - 0.5 || v.y > ny - 0.5 {
            return Ok(f64::NAN);
        }
        if let Some(n) = self.total
            && v.z > n as f64 - 0.5
        {
            return Ok(f64::NAN);
        }
        let mut base = [0i64; 3];
        let mut frac = [0f64; 3];
        let dims = [
            self.width,
            self.height,
            self.total.unwrap_or(usize::MAX / 2),
        ];
        for a in 0..3 {
            let top = (dims[a] - 1) as f64;
            let local = v[a].clamp(-0.5, top + 0.5);
            let f = local.floor();
            base[a] = f as i64;
            frac[a] = local - f;
        }
        // The highest slice the cubic needs must be final.
        let kmax = (base[2] + 2).clamp(0, dims[2] as i64 - 1) as usize;
        if kmax >= self.finalized {
            return Err(NotReady);
        }
        let (wx, wy, wz) = (
            crate::volume::catmull_rom(frac[0]),
            crate::volume::catmull_rom(frac[1]),
            crate::volume::catmull_rom(frac[2]),
        );
        let clampi = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
        let mut acc = 0.0;
        for (dk, wk) in wz.iter().enumerate() {
            let k = clampi(base[2] + dk as i64 - 1, dims[2]);
            let Some(layer) = self.layer(k) else {
                // dropped from the window: no data there any more
                return Ok(f64::NAN);
            };
            for (dj, wj) in wy.iter().enumerate() {
                let j = clampi(base[1] + dj as i64 - 1, dims[1]);
                let mut line = 0.0;
                for (di, wi) in wx.iter().enumerate() {
                    let i = clampi(base[0] + di as i64 - 1, dims[0]);
                    line += wi * layer.get(i, j) as f64;
                }
                acc += wk * wj * line;
            }
        }
        Ok(acc)
    }
}
