//! The smoothing of the streaming lumen field. The Gaussian is separable:
//! each slice is smoothed in-plane as it arrives (only around its lumen:
//! the field is 0 far from it), and a smoothed slice `k` is final once
//! slice `k + R` has arrived (R = the z-kernel's radius) or the
//! acquisition has ended (then the last slice is replicated, as the batch
//! blur's border does).

use glam::DVec3;
use ringbuf::HeapRb;

use crate::core::membership::{FULL, HALF};

/// Side of the square tiles a smoothed slice is stored in, pixels. Only
/// tiles with lumen (membership ≥ ½) and their neighbours are smoothed and
/// kept; partial membership farther than a tile from any lumen (tissue noise
/// within the ramp) is not: it cannot move a wall, and it would make every
/// slice dense.
pub(crate) const TILE: usize = 16;
pub(crate) const TILE_PX: usize = TILE * TILE;

/// Where pixel `(i, j)` of the image lies in [`Tiles`]' data when its tile
/// is in slot `s` (1 + the tile's place in the data, as `Tiles::slot`
/// holds it).
#[inline(always)]
fn in_slot(s: u32, i: usize, j: usize) -> usize {
    (s as usize - 1) * TILE_PX + (j % TILE) * TILE + i % TILE
}

/// One smoothed slice, as tiles; values in absent tiles are 0.
#[derive(Debug, Clone, Default)]
pub(crate) struct Tiles {
    /// Tiles per row and per column.
    nx: usize,
    ny: usize,
    /// Per tile: 0 = absent, else 1 + its slot in `data`.
    slot: Vec<u32>,
    data: Vec<f32>,
}

impl Tiles {
    pub(crate) fn empty(width: usize, height: usize) -> Self {
        let (nx, ny) = (width.div_ceil(TILE), height.div_ceil(TILE));
        Tiles {
            nx,
            ny,
            slot: vec![0; nx * ny],
            data: Vec::new(),
        }
    }

    #[inline]
    pub(crate) fn get(&self, i: usize, j: usize) -> f32 {
        let (ti, tj) = (i / TILE, j / TILE);
        if ti >= self.nx || tj >= self.ny {
            return 0.0;
        }
        match self.slot[tj * self.nx + ti] {
            0 => 0.0,
            s => self.data[in_slot(s, i, j)],
        }
    }

    /// The values at `(i0 + n, j)` for each `n` of `out`, as [`Tiles::get`]
    /// reads them, copied a tile's run at a time.
    pub(crate) fn read_row(&self, i0: usize, j: usize, out: &mut [f32]) {
        let tj = j / TILE;
        let mut i = i0;
        let mut rest = out;
        while !rest.is_empty() {
            let ti = i / TILE;
            let run = (TILE - i % TILE).min(rest.len());
            let (here, after) = rest.split_at_mut(run);
            let slot = if ti < self.nx && tj < self.ny {
                self.slot[tj * self.nx + ti]
            } else {
                0
            };
            match slot {
                0 => here.fill(0.0),
                s => {
                    let at = in_slot(s, i, j);
                    here.copy_from_slice(&self.data[at..at + run]);
                }
            }
            i += run;
            rest = after;
        }
    }

    /// The values at `(i[0..4], j)`, as [`Tiles::get`] reads them, with one
    /// tile look-up when the four lie in one tile (the common case of the
    /// cubic sampling's rows).
    #[inline]
    pub(crate) fn get4(&self, i: [usize; 4], j: usize) -> [f32; 4] {
        let (ti, tj) = (i[0] / TILE, j / TILE);
        if ti != i[3] / TILE || ti >= self.nx || tj >= self.ny {
            return [
                self.get(i[0], j),
                self.get(i[1], j),
                self.get(i[2], j),
                self.get(i[3], j),
            ];
        }
        match self.slot[tj * self.nx + ti] {
            0 => [0.0; 4],
            s => {
                let row = &self.data[in_slot(s, 0, j)..][..TILE];
                [
                    row[i[0] % TILE],
                    row[i[1] % TILE],
                    row[i[2] % TILE],
                    row[i[3] % TILE],
                ]
            }
        }
    }

    /// The values at `(i, j)` to `(i + 3, j)`, as [`Tiles::get`] reads
    /// them, for a pixel of the image at most `TILE − 4` into its tile
    /// (the four in one tile).
    #[inline(always)]
    pub(crate) fn run4(&self, i: usize, j: usize) -> [f32; 4] {
        match self.slot[(j / TILE) * self.nx + i / TILE] {
            0 => [0.0; 4],
            s => {
                let at = in_slot(s, i, j);
                let r = &self.data[at..at + 4];
                [r[0], r[1], r[2], r[3]]
            }
        }
    }

    pub(crate) fn tile(&self, t: usize) -> Option<&[f32]> {
        match self.slot.get(t).copied().unwrap_or(0) {
            0 => None,
            s => Some(&self.data[(s as usize - 1) * TILE_PX..s as usize * TILE_PX]),
        }
    }

    /// Adds a zeroed tile `t` and returns it.
    pub(crate) fn add(&mut self, t: usize) -> &mut [f32] {
        let s = self.data.len() / TILE_PX;
        self.data.resize(self.data.len() + TILE_PX, 0.0);
        self.slot[t] = s as u32 + 1;
        &mut self.data[s * TILE_PX..(s + 1) * TILE_PX]
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

pub struct Layer {
    pub(crate) k: usize,
    pub(crate) rect: Tiles,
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
        // a tile's largest membership: the column maxima of a band of
        // TILE rows (a vertical max, which vectorises), then one
        // horizontal max per tile of the band
        let mut band_max = vec![0u8; w];
        for (tj, band) in membership.chunks(TILE * w).enumerate() {
            band_max.fill(0);
            for row in band.chunks_exact(w) {
                for (m, &v) in band_max.iter_mut().zip(row) {
                    *m = (*m).max(v);
                }
            }
            let tiles = &mut occupied[tj * nx..][..nx];
            for (t, chunk) in tiles.iter_mut().zip(band_max.chunks(TILE)) {
                *t = chunk.iter().fold(0u8, |a, &m| a.max(m)) >= HALF;
            }
        }
        let scale = 1.0 / FULL as f32;
        let (rx, ry) = (self.kx.len() / 2, self.ky.len() / 2);
        // x pass over the tile's columns, for its rows and ry rows either side
        // (image borders replicated); then the y pass into the tile.
        let rows = TILE + 2 * ry;
        let mut tmp = std::mem::take(&mut self.line);
        tmp.resize(rows * TILE + TILE + 2 * rx, 0.0);
        // the occupied tiles and their eight neighbours
        let mut near = vec![false; nx * ny];
        for (t, _) in occupied.iter().enumerate().filter(|(_, o)| **o) {
            let (ti, tj) = (t % nx, t / nx);
            for b in tj.saturating_sub(1)..=(tj + 1).min(ny - 1) {
                for a in ti.saturating_sub(1)..=(ti + 1).min(nx - 1) {
                    near[b * nx + a] = true;
                }
            }
        }
        let active = near.iter().filter(|n| **n).count();
        // dynamic allocation: once per slice, exactly the tiles needed
        out.data.reserve_exact(active * TILE_PX);
        for tj in 0..ny {
            for ti in 0..nx {
                if !near[tj * nx + ti] {
                    continue;
                }
                let (x0, y0) = (ti * TILE, tj * TILE);
                let (xpass, line) = tmp.split_at_mut(rows * TILE);
                // the tile's columns and rx either side lie inside the
                // image (no border to replicate): one contiguous run a row
                let inside = x0 >= rx && x0 + TILE + rx <= w;
                let line = &mut line[..TILE + 2 * rx];
                for r in 0..rows {
                    let gj = ((y0 + r) as isize - ry as isize).clamp(0, h as isize - 1) as usize;
                    let src = &membership[gj * w..(gj + 1) * w];
                    if inside {
                        let run = &src[x0 - rx..x0 + TILE + rx];
                        for (l, &v) in line.iter_mut().zip(run) {
                            *l = v as f32 * scale;
                        }
                    } else {
                        for (n, l) in line.iter_mut().enumerate() {
                            let gi =
                                ((x0 + n) as isize - rx as isize).clamp(0, w as isize - 1) as usize;
                            *l = src[gi] as f32 * scale;
                        }
                    }
                    // summed in a local row (registers), tap after tap:
                    // the same sums in the same order as in place
                    let mut acc = [0f32; TILE];
                    for (t, wt) in self.kx.iter().enumerate() {
                        for (a, v) in acc.iter_mut().zip(&line[t..t + TILE]) {
                            *a += wt * v;
                        }
                    }
                    xpass[r * TILE..(r + 1) * TILE].copy_from_slice(&acc);
                }
                let tile = out.add(tj * nx + ti);
                for j in 0..TILE {
                    let mut acc = [0f32; TILE];
                    for (t, wt) in self.ky.iter().enumerate() {
                        for (a, v) in acc
                            .iter_mut()
                            .zip(&xpass[(j + t) * TILE..(j + t + 1) * TILE])
                        {
                            *a += wt * v;
                        }
                    }
                    tile[j * TILE..(j + 1) * TILE].copy_from_slice(&acc);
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
        // the z-support's slices, one look-up each
        let support: Vec<Option<&Tiles>> = (-rz..=rz)
            .map(|dz| Self::pending_rect(pending, first, total, k as isize + dz))
            .collect();
        let mut out = Tiles::empty(self.width, self.height);
        let n = out.slot.len();
        let any = |t: usize| support.iter().flatten().any(|l| l.tile(t).is_some());
        // dynamic allocation: once per slice, exactly the tiles needed
        out.data
            .reserve_exact((0..n).filter(|&t| any(t)).count() * TILE_PX);
        for t in 0..n {
            if !any(t) {
                continue;
            }
            let tile = out.add(t);
            for (layer, wt) in support.iter().zip(self.kz.iter()) {
                if let Some(src) = layer.and_then(|l| l.tile(t)) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_read_is_the_values_get_reads() {
        // 3 × 2 tiles, two absent, every value distinct; rows that start
        // anywhere, cross tiles and run past the last tile or row
        let (nx, ny) = (3, 2);
        let slot = vec![1, 0, 2, 3, 4, 0];
        let data = (0..4 * TILE_PX).map(|v| v as f32 + 0.5).collect();
        let tiles = Tiles { nx, ny, slot, data };
        for j in [0, 5, TILE, 2 * TILE - 1, 2 * TILE + 3] {
            for i0 in 0..3 * TILE + 4 {
                for len in [0, 1, 7, TILE, TILE + 9, 2 * TILE + 5] {
                    let mut row = vec![f32::NAN; len];
                    tiles.read_row(i0, j, &mut row);
                    for (n, v) in row.iter().enumerate() {
                        assert_eq!(
                            v.to_bits(),
                            tiles.get(i0 + n, j).to_bits(),
                            "({}, {j}) read from {i0}",
                            i0 + n
                        );
                    }
                }
            }
        }
    }
}
