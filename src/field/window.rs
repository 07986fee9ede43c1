//! The streaming lumen field: a window of smoothed slices (made by the
//! [`Smoother`]), built as the membership slices arrive, that answers
//! point samples in mm — or says the data a sample needs has not arrived
//! yet. Final slices live in a window of fixed size; older ones are
//! dropped.

use glam::DVec3;
use std::collections::VecDeque;

use crate::field::smoother::{Layer, Smoother, TILE, Tiles};

use crate::field::volume::{Field3, LumenField, NotReady};

/// The window of smoothed slices.
pub struct SliceWindow {
    width: usize,
    height: usize,
    spacing_mm: DVec3,
    /// The smoothing, when this window smooths its own slices.
    smoother: Option<Smoother>,
    /// Final smoothed slices, consecutive, oldest first, at most `capacity`.
    finals: VecDeque<Layer>,
    /// Raw slices' levels against the intensity window
    /// ([`crate::core::membership::Threshold::level`]), by slice, for as
    /// long as someone hands them in: what a region's mean intensity and
    /// bright rim are read from.
    levels: VecDeque<(usize, Vec<u8>)>,
    capacity: usize,
    arrived: usize,
    finalized: usize,
    total: Option<usize>,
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
            levels: VecDeque::new(),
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

    /// Slice `k`'s levels against the intensity window (`width × height`,
    /// [`crate::core::membership::Threshold::level`]), kept until that
    /// slice is final and a later slice's levels come (the chooser reads a
    /// slice's regions as soon as it is final).
    pub fn accept_levels(&mut self, k: usize, levels: Vec<u8>) {
        // a slice's levels are read once, when it becomes final: those of
        // the slices final before this call have been
        while self
            .levels
            .front()
            .is_some_and(|(kk, _)| *kk < self.finalized)
        {
            self.levels.pop_front();
        }
        self.levels.push_back((k, levels));
    }

    /// Lets go of every slice's levels (nobody reads them any more).
    pub fn clear_levels(&mut self) {
        self.levels = VecDeque::new();
    }

    fn levels_of(&self, k: usize) -> Option<&[u8]> {
        let first = self.levels.front()?.0;
        let (kk, l) = self.levels.get(k.checked_sub(first)?)?;
        (*kk == k).then_some(l.as_slice())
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

    /// How many final slices the window holds at the most.
    pub fn capacity(&self) -> usize {
        self.capacity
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
        let rows = data
            .as_slice_mut()
            .expect("a new array is in standard layout")
            .chunks_exact_mut(dims[0]);
        for (n, row) in rows.enumerate() {
            let (j, k) = (n % dims[1], n / dims[1]);
            if let Some(r) = self.layer(lo[2] + k) {
                r.read_row(lo[0], lo[1] + j, row);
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
    /// What the raw slice's levels say of it, where the window has them.
    pub levels: Option<BlobLevels>,
}

/// A region's raw intensities against the window
/// ([`crate::core::membership::Threshold::level`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BlobLevels {
    /// Sum and count of the levels of its pixels inside the window.
    pub level_sum: f64,
    pub in_window: usize,
    /// Its rim: the pixels just outside it (4-neighbours of its edge
    /// pixels), and how many of them start a ray that ends above the
    /// window ([`blob_levels`]): a region rimmed by brighter-than-lumen
    /// voxels is marrow in its cortex, not contrast in soft tissue.
    pub rim: usize,
    pub rim_above: usize,
}

impl std::ops::AddAssign for BlobLevels {
    /// The levels of two regions together (a structure's over its slices).
    fn add_assign(&mut self, l: BlobLevels) {
        self.level_sum += l.level_sum;
        self.in_window += l.in_window;
        self.rim += l.rim;
        self.rim_above += l.rim_above;
    }
}

/// How far past a region's edge its rim rays look for what encloses it,
/// mm: past the smoothing's band (the smoothed region's edge may lie a
/// pixel or two inside the raw one) and a partial-volume voxel.
pub const RIM_REACH_MM: f64 = 2.0;

/// [`BlobLevels`] of the region `pixels` (indices into `w × h`, pixels
/// `spacing_mm` apart) of a slice with these `levels`; `inside` says
/// whether a pixel is in it. From each edge pixel a ray goes out along each
/// axis where the next pixel is outside the region (one ray per such
/// pixel); up to [`RIM_REACH_MM`] it passes over voxels inside the window
/// (marrow or contrast left out by the smoothing, partial volume) and
/// ends on the first voxel outside it: above the window (cortex) or below
/// (soft tissue). A ray that meets neither within its reach is counted
/// as not above.
fn blob_levels(
    pixels: &[usize],
    levels: &[u8],
    (w, h): (usize, usize),
    spacing_mm: (f64, f64),
    inside: impl Fn(usize) -> bool,
) -> BlobLevels {
    use crate::core::membership::{LEVEL_ABOVE, LEVEL_BELOW};
    let reach = |px_mm: f64| (RIM_REACH_MM / px_mm.max(1e-6)).ceil().max(2.0) as isize;
    let (reach_x, reach_y) = (reach(spacing_mm.0), reach(spacing_mm.1));
    let mut b = BlobLevels::default();
    let mut rim_seen = std::collections::HashSet::new();
    for &n in pixels {
        let l = levels[n];
        if l != LEVEL_BELOW && l != LEVEL_ABOVE {
            b.level_sum += l as f64;
            b.in_window += 1;
        }
        let (i, j) = ((n % w) as isize, (n / w) as isize);
        for (di, dj) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
            let at = |step: isize| {
                let (a, c) = (i + di * step, j + dj * step);
                (a >= 0 && c >= 0 && a < w as isize && c < h as isize)
                    .then(|| c as usize * w + a as usize)
            };
            let Some(first) = at(1) else { continue };
            if inside(first) || !rim_seen.insert(first) {
                continue;
            }
            b.rim += 1;
            let reach = if di != 0 { reach_x } else { reach_y };
            let ends_above = (1..=reach)
                .map_while(at)
                .map(|m| levels[m])
                .find(|&l| l == LEVEL_ABOVE || l == LEVEL_BELOW)
                == Some(LEVEL_ABOVE);
            b.rim_above += ends_above as usize;
        }
    }
    b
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
            let mut members: Vec<usize> = Vec::new();
            while let Some(n) = stack.pop() {
                let (i, j) = (n % w, n / w);
                px.push((i as f64 * sp.x, j as f64 * sp.y));
                members.push(n);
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
                levels: self.levels_of(k).map(|l| {
                    let px = (sp.x, sp.y);
                    blob_levels(&members, l, (w, h), px, |m| r.get(m % w, m / w) >= iso)
                }),
            });
        }
        out.sort_by(|a, b| b.area_mm2.total_cmp(&a.area_mm2));
        out
    }
}

/// Where a tricubic sample at voxel coordinate `v` along an axis of `n`
/// voxels starts: `v` clamped to the voxels' span, its floor `base` (the
/// sample reads the taps `base − 1 ..= base + 2`, each clamped into the
/// axis) and the fraction past it. [`SliceWindow::upper_bound`] reads
/// the same taps.
fn tap_origin(v: f64, n: usize) -> (i64, f64) {
    let local = v.clamp(-0.5, (n - 1) as f64 + 0.5);
    // the floor by truncation, one down for a negative non-integer: the
    // same integer as `floor`, without its call into libm (the baseline
    // x86-64 has no rounding instruction), once per axis and sample
    let t = local as i64;
    let f = if (t as f64) > local { t - 1 } else { t };
    (f, local - f as f64)
}

impl SliceWindow {
    /// Voxels per axis; along z the promised slices, or, while they are
    /// not known, a count past any slice.
    fn voxel_dims(&self) -> [usize; 3] {
        [
            self.width,
            self.height,
            self.total.unwrap_or(usize::MAX / 2),
        ]
    }
}

impl LumenField for SliceWindow {
    /// From the range of the stored voxels every point of the box reads
    /// (its taps), widened by [`crate::field::volume::CUBIC_OVERSHOOT`];
    /// `None` while one of those slices is not final.
    fn upper_bound(&self, lo_mm: DVec3, hi_mm: DVec3) -> Option<f64> {
        if self.total == Some(0) {
            return None;
        }
        let dims = self.voxel_dims();
        let (lo_v, hi_v) = (lo_mm / self.spacing_mm, hi_mm / self.spacing_mm);
        // the taps `value` reads at the box's corners: base − 1 ..= base + 2
        let taps = |a: usize| {
            let tap = |v: f64, d: i64| (tap_origin(v, dims[a]).0 + d).clamp(0, dims[a] as i64 - 1);
            (tap(lo_v[a], -1) as usize, tap(hi_v[a], 2) as usize)
        };
        let ((i0, i1), (j0, j1), (k0, k1)) = (taps(0), taps(1), taps(2));
        if k1 >= self.finalized || !(lo_v.is_finite() && hi_v.is_finite()) {
            return None;
        }
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        // a slice that left the window makes its points NaN: no bound
        // is needed there
        for layer in (k0..=k1).filter_map(|k| self.layer(k)) {
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let v = layer.get(i, j);
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
        }
        (lo <= hi).then(|| {
            let (lo, hi) = (f64::from(lo), f64::from(hi));
            // and a margin far above the rounding of `value`'s sums
            lo + crate::field::volume::CUBIC_OVERSHOOT * (hi - lo) + 1e-9 * (1.0 + hi.abs())
        })
    }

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
        let dims = self.voxel_dims();
        for a in 0..3 {
            (base[a], frac[a]) = tap_origin(v[a], dims[a]);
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
        let taps = |a: usize| {
            let at = |d: i64| clampi(base[a] + d, dims[a]);
            [at(-1), at(0), at(1), at(2)]
        };
        let (ti, tj) = (taps(0), taps(1));
        // the four columns in one tile, none clamped (most samples): each
        // row read as one run, with no check per row
        let i0 = base[0] - 1;
        let run = i0 >= 0 && i0 as usize + 3 < self.width && (i0 as usize) % TILE <= TILE - 4;
        let mut acc = 0.0;
        for (k, wk) in taps(2).into_iter().zip(wz) {
            let Some(layer) = self.layer(k) else {
                // dropped from the window: no data there any more
                return Ok(f64::NAN);
            };
            for (j, wj) in tj.into_iter().zip(wy) {
                let row = if run {
                    layer.run4(i0 as usize, j)
                } else {
                    layer.get4(ti, j)
                };
                let mut line = 0.0;
                for (v, wi) in row.into_iter().zip(wx) {
                    line += wi * v as f64;
                }
                acc += wk * wj * line;
            }
        }
        Ok(acc)
    }
}

impl SliceWindow {
    /// The plain form of [`LumenField::value`]'s tricubic sum, voxel by
    /// voxel, kept as its reference.
    #[cfg(test)]
    fn value_reference(&self, p_mm: DVec3) -> f64 {
        let v = p_mm / self.spacing_mm;
        let dims = [
            self.width,
            self.height,
            self.total.unwrap_or(usize::MAX / 2),
        ];
        let (mut base, mut frac) = ([0i64; 3], [0f64; 3]);
        for a in 0..3 {
            let local = v[a].clamp(-0.5, (dims[a] - 1) as f64 + 0.5);
            base[a] = local.floor() as i64;
            frac[a] = local - local.floor();
        }
        let w = frac.map(crate::field::volume::catmull_rom);
        let clampi = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
        let mut acc = 0.0;
        for (dk, wk) in w[2].iter().enumerate() {
            let layer = self
                .layer(clampi(base[2] + dk as i64 - 1, dims[2]))
                .unwrap();
            for (dj, wj) in w[1].iter().enumerate() {
                let j = clampi(base[1] + dj as i64 - 1, dims[1]);
                let mut line = 0.0;
                for (di, wi) in w[0].iter().enumerate() {
                    line += wi * layer.get(clampi(base[0] + di as i64 - 1, dims[0]), j) as f64;
                }
                acc += wk * wj * line;
            }
        }
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::membership::FULL;
    use crate::field::volume::gaussian_blur;
    use ndarray::Array3;

    /// The upper bound over a box holds for every point sampled in it
    /// (corners, faces, random points, past the volume's faces), is not
    /// given while a slice it needs is not final, and is below the
    /// contour's iso-level away from the lumen (so the search after a gap
    /// can skip such squares).
    #[test]
    fn the_upper_bound_holds_over_its_box() {
        let (nx, ny, nz) = (40, 36, 24);
        let sp = DVec3::new(0.6, 0.6, 1.0);
        let mut w = SliceWindow::new(nx, ny, sp, 0.7, 64);
        let slice = |k: usize| -> Vec<u8> {
            let mut m = vec![0u8; nx * ny];
            for j in 0..ny {
                for i in 0..nx {
                    let (x, y) = (i as f64 * sp.x, j as f64 * sp.y);
                    let (cx, cy) = (8.0 + 0.4 * k as f64, 10.0);
                    let r = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
                    m[j * nx + i] = if r < 2.0 {
                        FULL
                    } else if r < 2.4 {
                        90
                    } else {
                        0
                    };
                }
            }
            m
        };
        for k in 0..12 {
            w.push(&slice(k));
        }
        // slice 11's support is not final yet: no bound there
        let not_final = w.finalized() as f64 * sp.z;
        assert!(
            w.upper_bound(DVec3::ZERO, DVec3::new(5.0, 5.0, not_final))
                .is_none()
        );
        for k in 12..nz {
            w.push(&slice(k));
        }
        w.finish();
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let mut unit = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let extent = DVec3::new(nx as f64, ny as f64, nz as f64) * sp;
        let (mut checked, mut below_iso) = (0, 0);
        for _ in 0..300 {
            let a = DVec3::new(unit(), unit(), unit()) * (extent + 4.0) - 2.0;
            let size = DVec3::new(unit(), unit(), unit()) * 6.0;
            let (lo, hi) = (a, a + size);
            let Some(bound) = w.upper_bound(lo, hi) else {
                continue;
            };
            below_iso += (bound < 0.5) as usize;
            let corner = |c: usize| {
                DVec3::new(
                    if c & 1 == 0 { lo.x } else { hi.x },
                    if c & 2 == 0 { lo.y } else { hi.y },
                    if c & 4 == 0 { lo.z } else { hi.z },
                )
            };
            let points = (0..8)
                .map(corner)
                .chain((0..60).map(|_| lo + DVec3::new(unit(), unit(), unit()) * size));
            for p in points {
                let v = w.value(p).unwrap();
                assert!(
                    v.is_nan() || v <= bound,
                    "{v} at {p} above the bound {bound} of {lo}..{hi}"
                );
                checked += 1;
            }
        }
        assert!(checked > 5000, "{checked} points checked");
        assert!(
            below_iso > 50,
            "only {below_iso} boxes bounded below the iso-level"
        );
    }

    /// A membership volume of `dims` (x, y, z) voxels of `sp`, `f` of each
    /// voxel's position (mm) and its indices `(i, j)`.
    fn membership_volume(
        dims: (usize, usize, usize),
        sp: DVec3,
        f: impl Fn(DVec3, usize, usize) -> u8,
    ) -> Array3<u8> {
        let (nx, ny, nz) = dims;
        Array3::from_shape_fn((nz, ny, nx), |(k, j, i)| {
            f(DVec3::new(i as f64, j as f64, k as f64) * sp, i, j)
        })
    }

    /// The whole-volume Gaussian blur of `m` (the plain reference), each
    /// voxel checked against the streamed smoothing `w` holds; `count` of
    /// the voxels the count is asked of.
    fn assert_equals_the_blur(
        w: &SliceWindow,
        m: &Array3<u8>,
        sp: DVec3,
        sigma_mm: f64,
        count: impl Fn(usize, usize, f32) -> bool,
    ) -> usize {
        let mut reference = m.mapv(|v| v as f32 / FULL as f32);
        gaussian_blur(&mut reference, sp, sigma_mm);
        let mut counted = 0;
        for ((k, j, i), &want) in reference.indexed_iter() {
            let got = w.layer(k).unwrap().get(i, j);
            assert!((got - want).abs() < 1e-5, "({i},{j},{k}): {got} vs {want}");
            counted += usize::from(count(i, j, want));
        }
        counted
    }

    /// The same on slices wide enough for tiles whose blur reaches no
    /// image border (the smoother's contiguous path), beside tiles at the
    /// borders: a tube in the middle that wanders across tile borders, a
    /// blob in a corner.
    #[test]
    fn streamed_smoothing_equals_the_blur_inside_and_at_the_borders() {
        let (nx, ny, nz) = (75, 53, 11);
        let sp = DVec3::new(0.5, 0.45, 0.9);
        let m = membership_volume((nx, ny, nz), sp, |p, i, j| {
            let c = DVec3::new(14.0 + 0.4 * p.z, 11.0 + 0.2 * p.z, 0.0);
            let r = ((p.x - c.x).powi(2) + (p.y - c.y).powi(2)).sqrt();
            if r < 4.0 || (i >= 72 && j <= 2) {
                FULL
            } else if r < 4.6 {
                90 + (i % 7) as u8 * 20
            } else {
                0
            }
        });
        let mut w = SliceWindow::new(nx, ny, sp, 0.8, 64);
        for k in 0..nz {
            w.push(m.index_axis(ndarray::Axis(0), k).as_slice().unwrap());
        }
        w.finish();
        let inside =
            assert_equals_the_blur(&w, &m, sp, 0.8, |i, _, v| (20..55).contains(&i) && v > 0.5);
        assert!(inside > 500, "{inside} lumen voxels away from the borders");
    }

    /// The window's streamed smoothing equals the whole-volume Gaussian blur
    /// (the plain reference) everywhere, borders included.
    #[test]
    fn streamed_smoothing_equals_whole_volume_blur() {
        let (nx, ny, nz) = (23, 19, 17);
        let sp = DVec3::new(0.6, 0.7, 1.1);
        let m = membership_volume((nx, ny, nz), sp, |p, i, j| {
            let c = DVec3::new(6.0 + 0.3 * p.z, 6.5, 0.0);
            let r = ((p.x - c.x).powi(2) + (p.y - c.y).powi(2)).sqrt();
            // a tube touching the image's left border, and an isolated blob
            if r < 3.0 || p.x < 0.7 || (i == 20 && j == 15) {
                FULL
            } else if r < 3.5 {
                100
            } else {
                0
            }
        });
        let mut w = SliceWindow::new(nx, ny, sp, 0.7, 64);
        for k in 0..nz {
            w.push(m.index_axis(ndarray::Axis(0), k).as_slice().unwrap());
            // nothing is final before its z-support has arrived
            assert!(w.finalized() <= (k + 1).saturating_sub(w.smoother.as_ref().unwrap().rz()));
        }
        w.finish();
        assert_eq!(w.finalized(), nz);
        assert_equals_the_blur(&w, &m, sp, 0.7, |_, _, _| false);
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
        // the row-wise sampling equals the voxel-by-voxel one everywhere,
        // across tile borders and at the image's edges
        for n in 0..4000 {
            let t = |m: usize, span: f64| ((n * m) % 997) as f64 / 997.0 * span - 0.5;
            let p = DVec3::new(t(31, nx as f64), t(57, ny as f64), t(83, nz as f64)) * sp;
            assert_eq!(
                w.value(p).unwrap().to_bits(),
                w.value_reference(p).to_bits(),
                "{p}"
            );
        }
    }
}
