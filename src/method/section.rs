//! Step 4 (and the first half of step 5): the cross-section plane at a snake
//! node, sampled lazily by tricubic interpolation, and region growing from
//! the node's pixel, which keeps only the lumen component that holds the
//! centerline and yields its sub-pixel wall points (iso-level crossings).

use crate::core::geometry::Plane;
use glam::DVec3;

use crate::field::volume::{LumenField, NotReady};

/// The lumen region found in one section.
#[derive(Debug, Clone, Default)]
pub struct Region {
    /// Plane coordinates (mm) of the region's pixel centres.
    pub pixels_mm: Vec<[f64; 2]>,
    /// Each pixel's cell in the sampler's grid (beside `pixels_mm`).
    pub(crate) cells: Vec<usize>,
    /// Sub-pixel wall points: where the field crosses the iso-level between
    /// a region pixel and a 4-neighbour outside it.
    pub wall_mm: Vec<[f64; 2]>,
    /// The region reaches a pixel outside the scanned volume (before the
    /// first slice or past the last).
    pub truncated: bool,
    /// Wall points where the region meets the image's side border (the
    /// field is −∞ beside the image): the lumen runs on past the field of
    /// view, its contour is closed along the border.
    pub border_wall: usize,
    /// The region reaches the edge of the plane grid.
    pub at_extent: bool,
}

/// Why a section holds no usable lumen region.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SectionMiss {
    /// No lumen pixel near the node.
    NoLumen,
    /// A slice the section needs has not arrived yet.
    NotReady,
}

/// Largest half-width of a section grid, pixels (a 2049² grid, ~12 MB).
pub const MAX_HALF_PX: usize = 1024;

/// Reusable lazily-sampled plane grid (scratch buffers made once).
pub struct SectionSampler {
    side: usize,
    pixel_mm: f64,
    values: Vec<f32>,
    sampled: Vec<bool>,
    in_region: Vec<bool>,
    touched: Vec<usize>,
    stack: Vec<usize>,
    /// Per block of a wide seed search: no seed can be in it.
    seedless: Vec<bool>,
}

const UNSET: f32 = f32::NAN;

/// A seed search at least this many pixels wide first asks the field for
/// an upper bound over each block of the square it would sample (the
/// search after a gap), and skips the blocks no seed can be in; narrower
/// ones find their seed within a few pixels.
const WIDE_SEARCH_PX: usize = 8;

/// Pixels on a side of those blocks.
const SEED_BLOCK_PX: usize = 8;

/// How far above the iso-level the pixels around a deep pixel must lie
/// ([`SectionSampler::is_deep`]), in the field's units (0..1): then no
/// wall point lies within 5·10⁻⁴ pixel of them (a wall point's place
/// between a region pixel and its neighbour outside is (here − iso) /
/// (here − there), and the cubic's samples of a field in 0..1 lie within
/// −0.5..1.5), some 10⁵ times the points' nudge before triangulation.
const DEEP_MARGIN: f32 = 1e-3;

impl SectionSampler {
    /// A grid of `pixel_mm` pixels covering `[-half_extent_mm, half_extent_mm]²`.
    /// At most [`MAX_HALF_PX`] pixels each side of the centre: with very fine
    /// voxels the grid covers less than `half_extent_mm` rather than
    /// growing without bound.
    pub fn new(pixel_mm: f64, half_extent_mm: f64) -> Self {
        let half = ((half_extent_mm / pixel_mm).ceil() as usize).clamp(2, MAX_HALF_PX);
        let side = 2 * half + 1;
        let n = side * side;
        SectionSampler {
            side,
            pixel_mm,
            values: vec![UNSET; n],
            sampled: vec![false; n],
            in_region: vec![false; n],
            touched: Vec::new(),
            stack: Vec::new(),
            seedless: Vec::new(),
        }
    }

    pub fn pixel_mm(&self) -> f64 {
        self.pixel_mm
    }

    fn coords(&self, a: usize, b: usize) -> [f64; 2] {
        let c = (self.side / 2) as f64;
        [
            (a as f64 - c) * self.pixel_mm,
            (b as f64 - c) * self.pixel_mm,
        ]
    }

    fn value<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
        a: usize,
        b: usize,
    ) -> Result<f32, NotReady> {
        let n = b * self.side + a;
        if !self.sampled[n] {
            let [x, y] = self.coords(a, b);
            self.values[n] = field.value(plane.to_world(x, y))? as f32;
            self.sampled[n] = true;
            self.touched.push(n);
        }
        Ok(self.values[n])
    }

    /// Marks in `seedless` the blocks ([`SEED_BLOCK_PX`] pixels a side,
    /// from the square's corner) of the seed search's square (`seed_px`
    /// pixels each side of the centre) whose every point, all of it ready,
    /// the field bounds below `iso`: the search would find no seed there.
    /// Returns whether that is every block.
    fn mark_seedless<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
        iso: f64,
        seed_px: usize,
    ) -> bool {
        let c = self.side / 2;
        let (first, last) = (c - seed_px, c + seed_px);
        let blocks = (last - first) / SEED_BLOCK_PX + 1;
        self.seedless.clear();
        // a hair wider: a pixel's point, computed on its own, may round
        // past the corners' box
        let eps = DVec3::splat(1e-6);
        for bb in 0..blocks {
            for ba in 0..blocks {
                let a0 = first + ba * SEED_BLOCK_PX;
                let b0 = first + bb * SEED_BLOCK_PX;
                let (a1, b1) = (
                    (a0 + SEED_BLOCK_PX - 1).min(last),
                    (b0 + SEED_BLOCK_PX - 1).min(last),
                );
                let corners = [(a0, b0), (a1, b0), (a0, b1), (a1, b1)].map(|(a, b)| {
                    let [x, y] = self.coords(a, b);
                    plane.to_world(x, y)
                });
                let (min, max) = corners
                    .iter()
                    .fold((corners[0], corners[0]), |(mn, mx), p| {
                        (mn.min(*p), mx.max(*p))
                    });
                // in f32, as the seed test compares (rounding to f32 keeps
                // the order, so no sample can reach `iso` there either)
                let none = field
                    .upper_bound(min - eps, max + eps)
                    .is_some_and(|b| (b as f32) < iso as f32);
                self.seedless.push(none);
            }
        }
        self.seedless.iter().all(|&s| s)
    }

    /// Whether `cell` and its eight neighbours all belong to the region
    /// grown last, each at least [`DEEP_MARGIN`] above `iso`: a pixel
    /// deep inside the region, which the alpha shape's outer boundary
    /// does not depend on when α exceeds a pixel's half diagonal
    /// (`Sectioner` leaves such pixels out of the triangulation: most of
    /// its work). Why, for any set `D` of deep pixels left out at once:
    /// - Every other point lies outside the closed 3 × 3 square around a
    ///   deep pixel `p`: wall points sit on grid lines, on the way from a
    ///   region pixel to a 4-neighbour outside, and the margin keeps them
    ///   off the square's pixels. So the triangles at `p` lie in the four
    ///   pixel squares around it (the circles through three corners of
    ///   such a square reach the grid lines only inside the 3 × 3 square):
    ///   circumradius a half diagonal, kept.
    /// - Left out, `D` leaves a cavity, the union of those triangles,
    ///   triangulated anew; every triangle outside it stays (its empty
    ///   circle stays empty). Each edge of the cavity joins two of the
    ///   square's pixels: a square's diagonal, with the square's other
    ///   half beyond it, or a side, beyond which the next point along the
    ///   grid line (a pixel, wall or border point within one pixel) makes
    ///   the triangle there no wider than a half diagonal either: the
    ///   cavity is ringed by kept triangles.
    /// - None of the square's pixels is on the outer boundary (a triangle
    ///   there wider than α would need an empty circle of radius > 1
    ///   pixel through a pixel whose eight neighbours, and the next point
    ///   beyond each side, are points).
    ///
    /// So whatever the cavity's new triangles are, they make at most holes
    /// (loops turning clockwise) and islands inside the outer boundary,
    /// which stays the same edge for edge (the sectioner's test checks it
    /// to the bit).
    pub(crate) fn is_deep(&self, cell: usize, iso: f64) -> bool {
        let (a, b) = (cell % self.side, cell / self.side);
        if a == 0 || b == 0 || a + 1 >= self.side || b + 1 >= self.side {
            return false;
        }
        let floor = iso as f32 + DEEP_MARGIN;
        (b - 1..=b + 1).all(|bb| {
            let row = bb * self.side + a - 1..=bb * self.side + a + 1;
            self.in_region[row.clone()].iter().all(|&r| r)
                && self.values[row].iter().all(|&v| v >= floor)
        })
    }

    fn reset(&mut self) {
        for &n in &self.touched {
            self.sampled[n] = false;
            self.in_region[n] = false;
        }
        self.touched.clear();
    }

    /// Grows the lumen region (field ≥ `iso`, 4-connected) from the pixel at
    /// the plane origin, or from the nearest lumen pixel within 3 pixels
    /// (the tests' entry; the sectioner chooses its own seed distance).
    #[cfg(test)]
    pub fn grow<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
        iso: f64,
        out: &mut Region,
    ) -> Result<(), SectionMiss> {
        self.grow_near(field, plane, iso, 3, out)
    }

    /// Grows the lumen region (field ≥ `iso`, 4-connected) from the pixel at
    /// the plane origin, or from the nearest lumen pixel within `seed_px`
    /// pixels (Chebyshev) of it.
    pub fn grow_near<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
        iso: f64,
        seed_px: usize,
        out: &mut Region,
    ) -> Result<(), SectionMiss> {
        self.reset();
        out.pixels_mm.clear();
        out.cells.clear();
        out.wall_mm.clear();
        out.truncated = false;
        out.border_wall = 0;
        out.at_extent = false;
        let c = self.side / 2;
        let seed_px = seed_px.min(c);
        let wide = seed_px >= WIDE_SEARCH_PX;
        if wide && self.mark_seedless(field, plane, iso, seed_px) {
            return Err(SectionMiss::NoLumen);
        }
        let first = c - seed_px;
        let blocks = 2 * seed_px / SEED_BLOCK_PX + 1;
        let iso = iso as f32;
        let mut seed = None;
        'search: for r in 0..=seed_px {
            for db in -(r as isize)..=(r as isize) {
                for da in -(r as isize)..=(r as isize) {
                    if da.unsigned_abs().max(db.unsigned_abs()) != r {
                        continue;
                    }
                    let (a, b) = ((c as isize + da) as usize, (c as isize + db) as usize);
                    let block =
                        ((b - first) / SEED_BLOCK_PX) * blocks + (a - first) / SEED_BLOCK_PX;
                    if wide && self.seedless[block] {
                        continue;
                    }
                    let v = self
                        .value(field, plane, a, b)
                        .map_err(|NotReady| SectionMiss::NotReady)?;
                    if v >= iso {
                        seed = Some((a, b));
                        break 'search;
                    }
                }
            }
        }
        let Some((sa, sb)) = seed else {
            return Err(SectionMiss::NoLumen);
        };
        let side = self.side;
        self.stack.clear();
        self.stack.push(sb * side + sa);
        self.in_region[sb * side + sa] = true;
        while let Some(n) = self.stack.pop() {
            let (a, b) = (n % side, n / side);
            let here = self.values[n];
            out.pixels_mm.push(self.coords(a, b));
            out.cells.push(n);
            let neighbours = [
                (a as isize - 1, b as isize),
                (a as isize + 1, b as isize),
                (a as isize, b as isize - 1),
                (a as isize, b as isize + 1),
            ];
            for (na, nb) in neighbours {
                if na < 0 || nb < 0 || na >= side as isize || nb >= side as isize {
                    out.at_extent = true;
                    continue;
                }
                let (na, nb) = (na as usize, nb as usize);
                let m = nb * side + na;
                if self.in_region[m] {
                    continue;
                }
                let v = self
                    .value(field, plane, na, nb)
                    .map_err(|NotReady| SectionMiss::NotReady)?;
                if v.is_nan() {
                    out.truncated = true;
                } else if v == f32::NEG_INFINITY {
                    // The image's border lies between the two pixels.
                    out.border_wall += 1;
                    let p = self.coords(a, b);
                    let q = self.coords(na, nb);
                    out.wall_mm.push([0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])]);
                } else if v >= iso {
                    self.in_region[m] = true;
                    self.stack.push(m);
                } else {
                    // Iso crossing on the segment from this pixel to the neighbour.
                    let t = ((here - iso) / (here - v)) as f64;
                    let p = self.coords(a, b);
                    let q = self.coords(na, nb);
                    out.wall_mm
                        .push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use ndarray::Array3;

    #[test]
    fn region_of_an_oblique_slab_cut_is_connected_and_walled() {
        // Field: 1 inside a cylinder of radius 3 mm along z, 0 outside,
        // plus a separate blob that the region must not include.
        let sp = DVec3::new(0.5, 0.5, 0.5);
        let n = 40;
        let mut data = Array3::<f32>::zeros((n, n, n));
        for ((k, j, i), v) in data.indexed_iter_mut() {
            let p = DVec3::new(i as f64, j as f64, k as f64) * sp;
            let r = ((p.x - 10.0).powi(2) + (p.y - 10.0).powi(2)).sqrt();
            let blob = ((p.x - 17.0).powi(2) + (p.y - 17.0).powi(2)).sqrt();
            *v = (r <= 3.0 || blob <= 1.5) as u8 as f32;
        }
        let f = crate::field::volume::Field3 {
            data,
            spacing_mm: sp,
            origin: [0, 0, 0],
            study_dims: [n, n, n],
        };
        let plane = Plane {
            origin: DVec3::new(10.0, 10.0, 10.0),
            normal: DVec3::Z,
            e1: DVec3::X,
            e2: DVec3::Y,
        };
        let mut s = SectionSampler::new(0.25, 12.0);
        let mut reg = Region::default();
        s.grow(&f, &plane, 0.5, &mut reg).unwrap();
        assert!(!reg.truncated && !reg.at_extent);
        let area = reg.pixels_mm.len() as f64 * 0.25 * 0.25;
        assert!(
            (area - std::f64::consts::PI * 9.0).abs() < 2.5,
            "area {area}"
        );
        for w in &reg.wall_mm {
            let r = (w[0] * w[0] + w[1] * w[1]).sqrt();
            assert!((r - 3.0).abs() < 0.5, "wall point at r = {r}");
        }
        // Re-use the sampler at a plane away from the lumen: no region.
        let off = Plane {
            origin: DVec3::new(3.0, 3.0, 10.0),
            ..plane
        };
        assert_eq!(
            s.grow(&f, &off, 0.5, &mut reg).unwrap_err(),
            SectionMiss::NoLumen
        );
    }

    /// The search past a lumen's end skips the blocks the field's upper
    /// bound rules out, and finds what a search that samples every pixel
    /// finds: the same outcome, region and wall, on a window whose tube
    /// ends part way, for planes on the tube, past its end, beside it and
    /// tilted, at narrow and wide seed searches.
    #[test]
    fn skipping_blocks_finds_what_sampling_every_pixel_finds() {
        use crate::core::membership::FULL;
        use crate::field::volume::{LumenField, NotReady};
        use crate::field::window::SliceWindow;
        /// The window's values, without its bound: every pixel sampled.
        struct EveryPixel<'a>(&'a SliceWindow);
        impl LumenField for EveryPixel<'_> {
            fn value(&self, p_mm: DVec3) -> Result<f64, NotReady> {
                self.0.value(p_mm)
            }
        }
        let (nx, ny, nz) = (64, 60, 40);
        let sp = DVec3::new(0.6, 0.6, 1.0);
        let mut w = SliceWindow::new(nx, ny, sp, 0.7, 64);
        for k in 0..nz {
            let mut m = vec![0u8; nx * ny];
            // a tube drifting in x that ends at slice 25
            if k < 25 {
                for j in 0..ny {
                    for i in 0..nx {
                        let (x, y) = (i as f64 * sp.x, j as f64 * sp.y);
                        let r = ((x - 12.0 - 0.3 * k as f64).powi(2) + (y - 18.0).powi(2)).sqrt();
                        m[j * nx + i] = if r < 2.5 { FULL } else { 0 };
                    }
                }
            }
            w.push(&m);
        }
        w.finish();
        let every = EveryPixel(&w);
        let (mut fast, mut slow) = (
            SectionSampler::new(0.2, 12.0),
            SectionSampler::new(0.2, 12.0),
        );
        let (mut a, mut b) = (Region::default(), Region::default());
        let mut compared = (0, 0);
        // at 24.4–24.8 mm the section cuts the tube's closing end
        for z in [5.0, 20.0, 24.0, 24.4, 24.6, 24.8, 26.0, 30.0, 36.0] {
            for x in [8.0, 15.0, 19.0, 26.0] {
                for tilt in [0.0, 0.4] {
                    let normal = DVec3::new(tilt, 0.0, 1.0).normalize();
                    let plane = Plane::normal_to(DVec3::new(x, 18.0, z), normal);
                    for seed_px in [4, 8, 20, 40] {
                        let ra = fast.grow_near(&w, &plane, 0.5, seed_px, &mut a);
                        let rb = slow.grow_near(&every, &plane, 0.5, seed_px, &mut b);
                        let at = format!("z {z}, x {x}, tilt {tilt}, seed {seed_px}");
                        assert_eq!(ra, rb, "{at}");
                        assert_eq!(a.pixels_mm, b.pixels_mm, "{at}");
                        assert_eq!(a.wall_mm, b.wall_mm, "{at}");
                        assert_eq!(
                            (a.truncated, a.border_wall, a.at_extent),
                            (b.truncated, b.border_wall, b.at_extent),
                            "{at}"
                        );
                        if ra.is_ok() {
                            compared.0 += 1
                        } else {
                            compared.1 += 1
                        }
                    }
                }
            }
        }
        // both outcomes were met: lumen found, and none near
        assert!(compared.0 > 20 && compared.1 > 20, "{compared:?}");
    }
}
