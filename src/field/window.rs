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

use crate::core::membership::{FULL, HALF};
use crate::field::volume::{Field3, LumenField, NotReady};

/// Side of the square tiles a smoothed slice is stored in, pixels. Only
/// tiles with lumen (membership ≥ ½) and their neighbours are smoothed and
/// kept; partial membership farther than a tile from any lumen (tissue noise
/// within the ramp) is not: it cannot move a wall, and it would make every
/// slice dense.
const TILE: usize = 16;
const TILE_PX: usize = TILE * TILE;

/// One smoothed slice, as tiles; values in absent tiles are 0.
#[derive(Debug, Clone, Default)]
struct Tiles {
    /// Tiles per row and per column.
    nx: usize,
    ny: usize,
    /// Per tile: 0 = absent, else 1 + its slot in `data`.
    slot: Vec<u32>,
    data: Vec<f32>,
}

impl Tiles {
    fn empty(width: usize, height: usize) -> Self {
        let (nx, ny) = (width.div_ceil(TILE), height.div_ceil(TILE));
        Tiles {
            nx,
            ny,
            slot: vec![0; nx * ny],
            data: Vec::new(),
        }
    }

    #[inline]
    fn get(&self, i: usize, j: usize) -> f32 {
        let (ti, tj) = (i / TILE, j / TILE);
        if ti >= self.nx || tj >= self.ny {
            return 0.0;
        }
        match self.slot[tj * self.nx + ti] {
            0 => 0.0,
            s => self.data[(s as usize - 1) * TILE_PX + (j % TILE) * TILE + i % TILE],
        }
    }

    fn tile(&self, t: usize) -> Option<&[f32]> {
        match self.slot.get(t).copied().unwrap_or(0) {
            0 => None,
            s => Some(&self.data[(s as usize - 1) * TILE_PX..s as usize * TILE_PX]),
        }
    }

    /// Adds a zeroed tile `t` and returns it.
    fn add(&mut self, t: usize) -> &mut [f32] {
        let s = self.data.len() / TILE_PX;
        self.data.resize(self.data.len() + TILE_PX, 0.0);
        self.slot[t] = s as u32 + 1;
        &mut self.data[s * TILE_PX..(s + 1) * TILE_PX]
    }

    fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

pub struct Layer {
    k: usize,
    rect: Tiles,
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

/// The smoothing side: in-plane smoothing as each slice arrives, and the
/// z-smoothing of a slice once its z-support has arrived. It hands out
/// final [`Layer`]s; a [`SliceWindow`] keeps them for sampling (on the same
/// thread, or on another one fed by a channel).
pub struct Smoother {
    width: usize,
    height: usize,
    kx: Vec<f32>,
    ky: Vec<f32>,
    kz: Vec<f32>,
    /// In-plane smoothed slices not yet final (the z-kernel's support).
    pending: HeapRb<Layer>,
    arrived: usize,
    finalized: usize,
    total: Option<usize>,
    /// Replica of slice 0 for the z-blur's lower border.
    first: Option<Tiles>,
    /// Scratch for the in-plane blur (made once).
    line: Vec<f32>,
}

/// The window of smoothed slices.
pub struct SliceWindow {
    width: usize,
    height: usize,
    spacing_mm: DVec3,
    /// The smoothing, when this window smooths its own slices.
    smoother: Option<Smoother>,
    /// Final smoothed slices, consecutive, oldest first, at most `capacity`.
    finals: VecDeque<Layer>,
    capacity: usize,
    arrived: usize,
    finalized: usize,
    total: Option<usize>,
}

impl Smoother {
    /// Smoothing with σ (mm) for `width × height` slices of this spacing.
    pub fn new(width: usize, height: usize, spacing_mm: DVec3, sigma_mm: f64) -> Self {
        let sig = |a: usize| {
            if sigma_mm > 0.0 {
                sigma_mm / spacing_mm[a]
            } else {
                0.0
            }
        };
        let kz = kernel(sig(2));
        let rz = kz.len() / 2;
        Smoother {
            width,
            height,
            kx: kernel(sig(0)),
            ky: kernel(sig(1)),
            pending: HeapRb::new(2 * rz + 1),
            kz,
            arrived: 0,
            finalized: 0,
            total: None,
            first: None,
            line: Vec::new(),
        }
    }

    /// Slices the smoothing's z-kernel reaches on either side.
    pub fn rz(&self) -> usize {
        self.kz.len() / 2
    }

    /// In-plane smoothing of one membership slice, tile by tile, only
    /// where there is lumen within a tile's reach.
    fn smooth_in_plane(&mut self, membership: &[u8]) -> Tiles {
        let (w, h) = (self.width, self.height);
        let mut out = Tiles::empty(w, h);
        let (nx, ny) = (out.nx, out.ny);
        let mut occupied = vec![false; nx * ny];
        for j in 0..h {
            let row = &membership[j * w..(j + 1) * w];
            for (ti, chunk) in row.chunks(TILE).enumerate() {
                if !occupied[(j / TILE) * nx + ti] && chunk.iter().any(|&m| m >= HALF) {
                    occupied[(j / TILE) * nx + ti] = true;
                }
            }
        }
        let scale = 1.0 / FULL as f32;
        let (rx, ry) = (self.kx.len() / 2, self.ky.len() / 2);
        // x pass over the tile's columns, for its rows and ry rows either side
        // (image borders replicated); then the y pass into the tile.
        let rows = TILE + 2 * ry;
        let mut tmp = std::mem::take(&mut self.line);
        tmp.resize(rows * TILE + TILE + 2 * rx, 0.0);
        let near = |ti: usize, tj: usize| {
            (tj.saturating_sub(1)..=(tj + 1).min(ny - 1)).any(|b| {
                (ti.saturating_sub(1)..=(ti + 1).min(nx - 1)).any(|a| occupied[b * nx + a])
            })
        };
        let active = (0..nx * ny).filter(|t| near(t % nx, t / nx)).count();
        // dynamic allocation: once per slice, exactly the tiles needed
        out.data.reserve_exact(active * TILE_PX);
        for tj in 0..ny {
            for ti in 0..nx {
                if !near(ti, tj) {
                    continue;
                }
                let (x0, y0) = (ti * TILE, tj * TILE);
                let (xpass, line) = tmp.split_at_mut(rows * TILE);
                for r in 0..rows {
                    let gj = ((y0 + r) as isize - ry as isize).clamp(0, h as isize - 1) as usize;
                    let src = &membership[gj * w..(gj + 1) * w];
                    for (n, l) in line.iter_mut().enumerate() {
                        let gi =
                            ((x0 + n) as isize - rx as isize).clamp(0, w as isize - 1) as usize;
                        *l = src[gi] as f32 * scale;
                    }
                    let o = &mut xpass[r * TILE..(r + 1) * TILE];
                    o.fill(0.0);
                    for (t, wt) in self.kx.iter().enumerate() {
                        for (a, v) in o.iter_mut().zip(&line[t..t + TILE]) {
                            *a += wt * v;
                        }
                    }
                }
                let tile = out.add(tj * nx + ti);
                for j in 0..TILE {
                    let o = &mut tile[j * TILE..(j + 1) * TILE];
                    for (t, wt) in self.ky.iter().enumerate() {
                        for (a, v) in o.iter_mut().zip(&xpass[(j + t) * TILE..(j + t + 1) * TILE]) {
                            *a += wt * v;
                        }
                    }
                }
            }
        }
        self.line = tmp;
        out
    }

    /// The in-plane smoothed slice `k` among `pending`, with the borders
    /// replicated (slice 0 below, the last slice past the end).
    fn pending_rect<'a>(
        pending: (&'a [Layer], &'a [Layer]),
        first: Option<&'a Tiles>,
        total: Option<usize>,
        k: isize,
    ) -> Option<&'a Tiles> {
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
    fn finalize(&mut self, k: usize) -> Layer {
        let rz = self.rz() as isize;
        let (first, total) = (self.first.as_ref(), self.total);
        let pending = self.pending.as_slices();
        let get = |k: isize| Self::pending_rect(pending, first, total, k);
        let mut out = Tiles::empty(self.width, self.height);
        let n = out.slot.len();
        let any = |t: usize| {
            (-rz..=rz).any(|dz| get(k as isize + dz).is_some_and(|l| l.tile(t).is_some()))
        };
        // dynamic allocation: once per slice, exactly the tiles needed
        out.data
            .reserve_exact((0..n).filter(|&t| any(t)).count() * TILE_PX);
        for t in 0..n {
            if !any(t) {
                continue;
            }
            let tile = out.add(t);
            for (dz, wt) in (-rz..=rz).zip(self.kz.iter()) {
                if let Some(src) = get(k as isize + dz).and_then(|l| l.tile(t)) {
                    for (a, v) in tile.iter_mut().zip(src) {
                        *a += wt * v;
                    }
                }
            }
        }
        self.finalized = k + 1;
        Layer { k, rect: out }
    }

    /// Smooths the next slice's membership (`width × height`, 0..=255);
    /// returns the slices this makes final.
    pub fn push(&mut self, membership: &[u8]) -> Vec<Layer> {
        let rect = self.smooth_in_plane(membership);
        let k = self.arrived;
        if k == 0 {
            self.first = Some(rect.clone());
        }
        self.pending.push_overwrite(Layer { k, rect });
        self.arrived += 1;
        let rz = self.rz();
        let mut out = Vec::new();
        if self.arrived > rz {
            let ready = self.arrived - 1 - rz;
            while self.finalized <= ready {
                out.push(self.finalize(self.finalized));
            }
        }
        out
    }

    /// The acquisition has ended: the remaining slices become final.
    pub fn finish(&mut self) -> Vec<Layer> {
        self.total = Some(self.arrived);
        let mut out = Vec::new();
        while self.finalized < self.arrived {
            out.push(self.finalize(self.finalized));
        }
        out
    }

    pub fn arrived(&self) -> usize {
        self.arrived
    }
}

impl SliceWindow {
    /// A window for `width × height` slices of the given spacing, smoothing
    /// σ (mm) itself, holding the last `capacity` final slices.
    pub fn new(
        width: usize,
        height: usize,
        spacing_mm: DVec3,
        sigma_mm: f64,
        capacity: usize,
    ) -> Self {
        let smoother = Smoother::new(width, height, spacing_mm, sigma_mm);
        let mut w = Self::receiving(
            width,
            height,
            spacing_mm,
            capacity.max(2 * smoother.rz() + 4),
        );
        w.smoother = Some(smoother);
        w
    }

    /// A window that is handed final layers by a [`Smoother`] elsewhere
    /// (see [`SliceWindow::accept`]).
    pub fn receiving(width: usize, height: usize, spacing_mm: DVec3, capacity: usize) -> Self {
        SliceWindow {
            width,
            height,
            spacing_mm,
            smoother: None,
            finals: VecDeque::new(),
            capacity: capacity.max(8),
            arrived: 0,
            finalized: 0,
            total: None,
        }
    }

    /// Slice `arrived − 1` has arrived; `layers` are the slices it made
    /// final, in order.
    pub fn accept(&mut self, arrived: usize, layers: Vec<Layer>) {
        self.arrived = arrived;
        for l in layers {
            self.finalized = l.k + 1;
            if self.finals.len() == self.capacity {
                self.finals.pop_front();
            }
            self.finals.push_back(l);
        }
    }

    /// The acquisition ended with `total` slices; `layers` are the last ones.
    pub fn accept_end(&mut self, total: usize, layers: Vec<Layer>) {
        self.accept(total, layers);
        self.total = Some(total);
    }

    /// Slices pushed so far.
    pub fn arrived(&self) -> usize {
        self.arrived
    }

    /// Slices whose smoothed field is final.
    /// How many final slices the window holds at the most.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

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

    /// Adds (and smooths) the next slice's membership (`width × height`,
    /// 0..=255). Only for a window made with [`SliceWindow::new`].
    pub fn push(&mut self, membership: &[u8]) {
        if let Some(sm) = self.smoother.as_mut() {
            let layers = sm.push(membership);
            let n = sm.arrived();
            self.accept(n, layers);
        }
    }

    /// The acquisition has ended: every slice becomes final.
    pub fn finish(&mut self) {
        if let Some(sm) = self.smoother.as_mut() {
            let layers = sm.finish();
            let n = sm.arrived();
            self.accept_end(n, layers);
        } else {
            self.total = Some(self.arrived);
        }
    }

    fn layer(&self, k: usize) -> Option<&Tiles> {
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
        if r.is_empty() {
            return Vec::new();
        }
        let iso = iso as f32;
        let (w, h) = (self.width, self.height);
        let mut seen = vec![false; w * h];
        let mut out = Vec::new();
        let sp = self.spacing_mm;
        let mut stack = Vec::new();
        for start in 0..w * h {
            if seen[start] || r.get(start % w, start / w) < iso {
                continue;
            }
            seen[start] = true;
            stack.clear();
            stack.push(start);
            let mut px: Vec<(f64, f64)> = Vec::new();
            while let Some(n) = stack.pop() {
                let (i, j) = (n % w, n / w);
                px.push((i as f64 * sp.x, j as f64 * sp.y));
                let nb = [
                    (i.wrapping_sub(1), j),
                    (i + 1, j),
                    (i, j.wrapping_sub(1)),
                    (i, j + 1),
                ];
                for (a, b) in nb {
                    if a < w && b < h {
                        let m = b * w + a;
                        if !seen[m] && r.get(a, b) >= iso {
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
        if self.total == Some(0) {
            return Ok(f64::NAN); // an acquisition that brought no slice
        }
        let v = p_mm / self.spacing_mm;
        let (nx, ny) = (self.width as f64, self.height as f64);
        if v.z < -0.5 {
            return Ok(f64::NAN);
        }
        if let Some(n) = self.total
            && v.z > n as f64 - 0.5
        {
            return Ok(f64::NAN);
        }
        if v.x < -0.5 || v.y < -0.5 || v.x > nx - 0.5 || v.y > ny - 0.5 {
            // beside the image, within its slices: no lumen seen there
            return Ok(f64::NEG_INFINITY);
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
            crate::field::volume::catmull_rom(frac[0]),
            crate::field::volume::catmull_rom(frac[1]),
            crate::field::volume::catmull_rom(frac[2]),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::volume::gaussian_blur;
    use ndarray::Array3;

    /// The window's streamed smoothing equals the whole-volume Gaussian blur
    /// (the plain reference) everywhere, borders included.
    #[test]
    fn streamed_smoothing_equals_whole_volume_blur() {
        let (nx, ny, nz) = (23, 19, 17);
        let sp = DVec3::new(0.6, 0.7, 1.1);
        let mut m = Array3::<u8>::zeros((nz, ny, nx));
        for ((k, j, i), v) in m.indexed_iter_mut() {
            let p = DVec3::new(i as f64, j as f64, k as f64) * sp;
            let c = DVec3::new(6.0 + 0.3 * p.z, 6.5, 0.0);
            let r = ((p.x - c.x).powi(2) + (p.y - c.y).powi(2)).sqrt();
            // a tube touching the image's left border, and an isolated blob
            *v = if r < 3.0 || p.x < 0.7 || (i == 20 && j == 15) {
                FULL
            } else if r < 3.5 {
                100
            } else {
                0
            };
        }
        let mut w = SliceWindow::new(nx, ny, sp, 0.7, 64);
        for k in 0..nz {
            w.push(m.index_axis(ndarray::Axis(0), k).as_slice().unwrap());
            // nothing is final before its z-support has arrived
            assert!(w.finalized() <= (k + 1).saturating_sub(w.smoother.as_ref().unwrap().rz()));
        }
        w.finish();
        assert_eq!(w.finalized(), nz);
        let mut reference = m.mapv(|v| v as f32 / FULL as f32);
        gaussian_blur(&mut reference, sp, 0.7);
        for ((k, j, i), want) in reference.indexed_iter() {
            let got = w.layer(k).unwrap().get(i, j);
            assert!((got - want).abs() < 1e-5, "({i},{j},{k}): {got} vs {want}");
        }
        // Sampling answers NotReady for slices not final, values otherwise.
        let mut w2 = SliceWindow::new(nx, ny, sp, 0.7, 64);
        for k in 0..6 {
            w2.push(m.index_axis(ndarray::Axis(0), k).as_slice().unwrap());
        }
        assert_eq!(w2.value(DVec3::new(5.0, 5.0, 5.5 * sp.z)), Err(NotReady));
        assert!(
            w2.value(DVec3::new(5.0, 5.0, 0.5 * sp.z))
                .unwrap()
                .is_finite()
        );
        // beside the image: −∞ (no lumen seen); before the first slice: NaN
        assert_eq!(
            w2.value(DVec3::new(-1.0, 5.0, 0.5)).unwrap(),
            f64::NEG_INFINITY
        );
        assert!(w2.value(DVec3::new(5.0, 5.0, -sp.z)).unwrap().is_nan());
    }
}
