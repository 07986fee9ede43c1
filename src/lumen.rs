//! Step 1 of the method: the lumen. Finds the tube among the 3-D connected
//! components of the mask (a disconnected bright structure or noise specks
//! are left out), its two ends, and a first centerline guess that the snake
//! starts from: the centroids of geodesic-distance bands from the first end.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::DVec3;
use ndarray::Array3;

use crate::series::{FULL, HALF};
use crate::volume::{Field3, gaussian_blur};

/// A 3-D connected lumen component.
#[derive(Debug, Clone)]
pub struct Component {
    /// Study voxel indices `[i, j, k]` of the component's voxels.
    pub voxels: Vec<[u32; 3]>,
    /// Inclusive bounding box, `min` and `max` as `[i, j, k]`.
    pub min: [usize; 3],
    pub max: [usize; 3],
}

impl Component {
    pub fn volume_mm3(&self, spacing_mm: DVec3) -> f64 {
        self.voxels.len() as f64 * spacing_mm.x * spacing_mm.y * spacing_mm.z
    }
}

/// The chosen tube: its component, geodesic length, and first guess of the
/// centerline, ordered from the end nearer slice 0.
#[derive(Debug, Clone)]
pub struct Tube {
    pub component: Component,
    pub length_mm: f64,
    /// Band centroids (mm), spaced about `band_mm` apart along the tube.
    pub guess_mm: Vec<DVec3>,
}

const NEIGHBOURS_26: usize = 26;

fn offsets_26() -> [[i32; 3]; NEIGHBOURS_26] {
    let mut out = [[0i32; 3]; NEIGHBOURS_26];
    let mut n = 0;
    for dk in -1..=1 {
        for dj in -1..=1 {
            for di in -1..=1 {
                if (di, dj, dk) != (0, 0, 0) {
                    out[n] = [di, dj, dk];
                    n += 1;
                }
            }
        }
    }
    out
}

/// 26-connected components of lumen voxels (membership ≥ half) with at
/// least `min_voxels` voxels, largest first.
pub fn components(mask: &Array3<u8>, min_voxels: usize) -> Vec<Component> {
    let (nz, ny, nx) = mask.dim();
    // dynamic allocation: once per study (visited flags)
    let mut seen = Array3::<bool>::from_elem((nz, ny, nx), false);
    let offs = offsets_26();
    let mut out = Vec::new();
    let mut stack: Vec<[u32; 3]> = Vec::new();
    for ((k, j, i), &m) in mask.indexed_iter() {
        if m < HALF || seen[[k, j, i]] {
            continue;
        }
        seen[[k, j, i]] = true;
        stack.clear();
        stack.push([i as u32, j as u32, k as u32]);
        let mut voxels = Vec::new();
        let mut lo = [i, j, k];
        let mut hi = [i, j, k];
        while let Some(v) = stack.pop() {
            voxels.push(v);
            for a in 0..3 {
                lo[a] = lo[a].min(v[a] as usize);
                hi[a] = hi[a].max(v[a] as usize);
            }
            for o in &offs {
                let ni = v[0] as i64 + o[0] as i64;
                let nj = v[1] as i64 + o[1] as i64;
                let nk = v[2] as i64 + o[2] as i64;
                if ni < 0
                    || nj < 0
                    || nk < 0
                    || ni >= nx as i64
                    || nj >= ny as i64
                    || nk >= nz as i64
                {
                    continue;
                }
                let (ni, nj, nk) = (ni as usize, nj as usize, nk as usize);
                if mask[[nk, nj, ni]] >= HALF && !seen[[nk, nj, ni]] {
                    seen[[nk, nj, ni]] = true;
                    stack.push([ni as u32, nj as u32, nk as u32]);
                }
            }
        }
        if voxels.len() >= min_voxels.max(1) {
            out.push(Component {
                voxels,
                min: lo,
                max: hi,
            });
        }
    }
    out.sort_by_key(|c| std::cmp::Reverse(c.voxels.len()));
    out
}

#[derive(PartialEq)]
struct HeapItem(f32, u32);
impl Eq for HeapItem {}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for HeapItem {
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

/// Geodesic distances (mm, 26-neighbour paths) inside one component.
struct Geodesic<'a> {
    comp: &'a Component,
    dims: [usize; 3],
    /// Index into `comp.voxels` for each bounding-box voxel, or `u32::MAX`.
    slot: Vec<u32>,
    weights: [f32; NEIGHBOURS_26],
    offs: [[i32; 3]; NEIGHBOURS_26],
}

impl<'a> Geodesic<'a> {
    fn new(comp: &'a Component, spacing_mm: DVec3) -> Self {
        let dims = [
            comp.max[0] - comp.min[0] + 1,
            comp.max[1] - comp.min[1] + 1,
            comp.max[2] - comp.min[2] + 1,
        ];
        // dynamic allocation: once per candidate component
        let mut slot = vec![u32::MAX; dims[0] * dims[1] * dims[2]];
        for (n, v) in comp.voxels.iter().enumerate() {
            let i = v[0] as usize - comp.min[0];
            let j = v[1] as usize - comp.min[1];
            let k = v[2] as usize - comp.min[2];
            slot[(k * dims[1] + j) * dims[0] + i] = n as u32;
        }
        let offs = offsets_26();
        let mut weights = [0f32; NEIGHBOURS_26];
        for (w, o) in weights.iter_mut().zip(&offs) {
            let d = DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64) * spacing_mm;
            *w = d.length() as f32;
        }
        Geodesic {
            comp,
            dims,
            slot,
            weights,
            offs,
        }
    }

    fn distances(&self, sources: &[u32]) -> Vec<f32> {
        let mut dist = vec![f32::INFINITY; self.comp.voxels.len()];
        let mut heap = BinaryHeap::new();
        for &s in sources {
            dist[s as usize] = 0.0;
            heap.push(HeapItem(0.0, s));
        }
        while let Some(HeapItem(d, n)) = heap.pop() {
            if d > dist[n as usize] {
                continue;
            }
            let v = self.comp.voxels[n as usize];
            let li = v[0] as i64 - self.comp.min[0] as i64;
            let lj = v[1] as i64 - self.comp.min[1] as i64;
            let lk = v[2] as i64 - self.comp.min[2] as i64;
            for (o, w) in self.offs.iter().zip(&self.weights) {
                let (i, j, k) = (li + o[0] as i64, lj + o[1] as i64, lk + o[2] as i64);
                if i < 0 || j < 0 || k < 0 {
                    continue;
                }
                let (i, j, k) = (i as usize, j as usize, k as usize);
                if i >= self.dims[0] || j >= self.dims[1] || k >= self.dims[2] {
                    continue;
                }
                let m = self.slot[(k * self.dims[1] + j) * self.dims[0] + i];
                if m == u32::MAX {
                    continue;
                }
                let nd = d + w;
                if nd < dist[m as usize] {
                    dist[m as usize] = nd;
                    heap.push(HeapItem(nd, m));
                }
            }
        }
        dist
    }
}

fn argmax(d: &[f32]) -> u32 {
    let mut best = 0;
    for (n, v) in d.iter().enumerate() {
        if v.is_finite() && *v > d[best] {
            best = n;
        }
    }
    best as u32
}

/// Picks the tube among the components: the one with the longest geodesic
/// extent (a tube is long; a bright blob is not), among the `candidates`
/// largest. Returns `None` if there is no component.
pub fn find_tube(
    comps: Vec<Component>,
    spacing_mm: DVec3,
    band_mm: f64,
    candidates: usize,
) -> Option<Tube> {
    let mut best: Option<(f64, Component, Vec<f32>)> = None;
    for comp in comps.into_iter().take(candidates.max(1)) {
        let geo = Geodesic::new(&comp, spacing_mm);
        // The first voxel found in scan order has the lowest slice index.
        let seed = 0u32;
        let d0 = geo.distances(&[seed]);
        let e1 = argmax(&d0);
        let d1 = geo.distances(&[e1]);
        let e2 = argmax(&d1);
        let length = d1[e2 as usize] as f64;
        // Start at the end nearer slice 0 (the first to appear).
        let z1 = comp.voxels[e1 as usize][2];
        let z2 = comp.voxels[e2 as usize][2];
        let from_start = if z2 < z1 { geo.distances(&[e2]) } else { d1 };
        drop(geo);
        if best.as_ref().is_none_or(|b| length > b.0) {
            best = Some((length, comp, from_start));
        }
    }
    let (length_mm, component, dist) = best?;
    let nb = (length_mm / band_mm).floor() as usize + 1;
    let mut sums = vec![DVec3::ZERO; nb];
    let mut counts = vec![0usize; nb];
    for (v, d) in component.voxels.iter().zip(&dist) {
        if !d.is_finite() {
            continue;
        }
        let b = ((*d as f64 / band_mm) as usize).min(nb - 1);
        sums[b] += DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64) * spacing_mm;
        counts[b] += 1;
    }
    let guess_mm = sums
        .iter()
        .zip(&counts)
        .filter(|(_, c)| **c > 0)
        .map(|(s, c)| *s / *c as f64)
        .collect();
    Some(Tube {
        component,
        length_mm,
        guess_mm,
    })
}

/// The smoothed lumen field of one component over its bounding box plus a
/// margin: the membership of the component's voxels and of their 26
/// neighbours (which carry the partial-volume fringe), 0 elsewhere, then
/// blurred with σ (mm). Both the GVF edge map and the contours come from it.
pub fn lumen_field(
    comp: &Component,
    mask: &Array3<u8>,
    spacing_mm: DVec3,
    margin_mm: f64,
    sigma_mm: f64,
) -> Field3 {
    let (nz, ny, nx) = mask.dim();
    let study_dims = [nx, ny, nz];
    let mut lo = [0usize; 3];
    let mut dims = [0usize; 3];
    for a in 0..3 {
        let m = ((margin_mm + 3.0 * sigma_mm) / spacing_mm[a]).ceil() as usize + 1;
        lo[a] = comp.min[a].saturating_sub(m);
        let hi = (comp.max[a] + m).min(study_dims[a] - 1);
        dims[a] = hi - lo[a] + 1;
    }
    // dynamic allocation: once per study (the region of interest)
    let mut data = Array3::<f32>::zeros((dims[2], dims[1], dims[0]));
    let offs = offsets_26();
    let scale = 1.0 / FULL as f32;
    for v in &comp.voxels {
        let (i, j, k) = (v[0] as i64, v[1] as i64, v[2] as i64);
        for o in offs.iter().chain(std::iter::once(&[0, 0, 0])) {
            let (gi, gj, gk) = (i + o[0] as i64, j + o[1] as i64, k + o[2] as i64);
            if gi < 0 || gj < 0 || gk < 0 || gi >= nx as i64 || gj >= ny as i64 || gk >= nz as i64 {
                continue;
            }
            let (gi, gj, gk) = (gi as usize, gj as usize, gk as usize);
            data[[gk - lo[2], gj - lo[1], gi - lo[0]]] = mask[[gk, gj, gi]] as f32 * scale;
        }
    }
    gaussian_blur(&mut data, spacing_mm, sigma_mm);
    Field3 {
        data,
        spacing_mm,
        origin: lo,
        study_dims,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_the_long_tube_over_a_bigger_blob() {
        // A thin tube along x (length 40) and a 12³ cube (1728 voxels > 40*9).
        let mut m = Array3::<u8>::zeros((20, 20, 60));
        for i in 5..45 {
            for j in 2..5 {
                for k in 2..5 {
                    m[[k, j, i]] = FULL;
                }
            }
        }
        for k in 6..18 {
            for j in 7..19 {
                for i in 46..58 {
                    m[[k, j, i]] = FULL;
                }
            }
        }
        let comps = components(&m, 1);
        assert_eq!(comps.len(), 2);
        let tube = find_tube(comps, DVec3::ONE, 1.0, 4).unwrap();
        assert_eq!(tube.component.voxels.len(), 40 * 9);
        assert!((tube.length_mm - 39.0).abs() < 1.5, "{}", tube.length_mm);
        // guess runs along x through the tube's axis
        let first = tube.guess_mm[3];
        assert!((first.y - 3.0).abs() < 0.6 && (first.z - 3.0).abs() < 0.6);
        // Away from the end caps the bands are slabs across the tube.
        let n = tube.guess_mm.len();
        for w in tube.guess_mm[3..n - 2].windows(2) {
            assert!((w[1].x - w[0].x).abs() > 0.5);
        }
    }
}
