//! Steps 4 to 8 on one plane: [`Sectioner`] turns a section plane into a
//! contour (region growing, alpha shape, orientation, bias correction,
//! resampling), or says why it gave none.

use glam::DVec3;

use crate::core::config::Config;
use crate::core::geometry::Plane;
use crate::field::volume::LumenField;
use crate::method::contour::{self, ContourError};
use crate::method::section::{Region, SectionMiss, SectionSampler};

/// A section left out of the mesh, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Discard {
    pub center: DVec3,
    pub reason: String,
}

/// A contour in plane coordinates, counter-clockwise, N nodes.
#[derive(Debug, Clone)]
pub struct PlaneContour {
    pub nodes: Vec<[f64; 2]>,
    pub area_mm2: f64,
    pub perimeter_mm: f64,
    pub centroid: [f64; 2],
    /// Min and max caliper width of the contour (mm, [`contour::Calipers`]):
    /// made with the contour, on the worker that made it.
    pub caliper_mm: (f64, f64),
    /// Closed along the image's side border: the lumen runs on past the
    /// field of view there (the ring is the part the image shows).
    pub cut_by_border: bool,
}

/// The largest share (num, den) of a section's wall that may lie on the
/// image's border for its contour to be closed along it; past that the
/// section is cut off like one leaving the slices.
const BORDER_SHARE_MAX: (usize, usize) = (1, 3);

/// The α (pixels) past which the region's deep pixels are left out of the
/// alpha shape ([`SectionSampler::is_deep`]): a pixel's half diagonal
/// (0.707) is what the outer boundary's independence of them needs, with
/// a margin far above the points' nudge. (`contour.alpha_px` is at least
/// 1.)
const DEEP_ALPHA_MIN_PX: f64 = 0.75;

/// Why a section gave no contour.
#[derive(Debug, Clone, PartialEq)]
pub enum SectionFault {
    NoLumen,
    /// The data has not arrived yet (streaming): try again later.
    NotReady,
    Truncated,
    TooWide,
    Contour(ContourError),
}

impl SectionFault {
    pub fn reason(&self) -> String {
        match self {
            SectionFault::NoLumen => "no lumen at the centerline node".into(),
            SectionFault::NotReady => "the slices this section needs have not arrived".into(),
            SectionFault::Truncated => "section leaves the scanned volume".into(),
            SectionFault::TooWide => {
                "lumen reaches the edge of the section (section.half_extent_mm)".into()
            }
            SectionFault::Contour(e) => format!("no contour: {e}"),
        }
    }
}

/// Sections a field and extracts contours; owns the reusable scratch.
pub struct Sectioner {
    sampler: SectionSampler,
    region: Region,
    points: Vec<[f64; 2]>,
    /// Each of `points`' place among the region's pixels and wall points.
    keys: Vec<u32>,
    /// Whether the region's deep pixels are left out of the alpha shape:
    /// where α exceeds [`DEEP_ALPHA_MIN_PX`].
    leave_out_deep: bool,
    /// The caliper widths' directions, worked out once.
    calipers: contour::Calipers,
    iso: f64,
    alpha_mm: f64,
    sigma_mm: f64,
    correct: bool,
    nodes_per_ring: usize,
    /// Tests only: panic in the contour after this many more, setting the
    /// flag first (a failing ring worker).
    #[cfg(test)]
    pub(crate) fail_after: Option<(usize, std::sync::Arc<std::sync::atomic::AtomicBool>)>,
}

/// The σ the contour's smoothing correction takes (mm): the smoothing's,
/// and for intensity series the voxel's own box blur in the slice plane
/// too ([`crate::core::config::FieldConfig::partial_volume`]).
pub fn correction_sigma_mm(cfg: &Config, spacing_mm: DVec3) -> f64 {
    let sigma = cfg.field.sigma_mm;
    if cfg.field.partial_volume && sigma > 0.0 {
        let box_var = (spacing_mm.x * spacing_mm.x + spacing_mm.y * spacing_mm.y) / 24.0;
        (sigma * sigma + box_var).sqrt()
    } else {
        sigma
    }
}

impl Sectioner {
    pub fn new(cfg: &Config, spacing_mm: DVec3) -> Self {
        let finest = spacing_mm.min_element();
        let px = if cfg.section.pixel_mm > 0.0 {
            cfg.section.pixel_mm.min(finest)
        } else {
            0.5 * finest
        };
        Sectioner {
            sampler: SectionSampler::new(px, cfg.section.half_extent_mm),
            region: Region::default(),
            points: Vec::new(),
            keys: Vec::new(),
            leave_out_deep: cfg.contour.alpha_px > DEEP_ALPHA_MIN_PX,
            calipers: contour::Calipers::default(),
            iso: cfg.contour.iso_level,
            alpha_mm: cfg.contour.alpha_px * px,
            sigma_mm: correction_sigma_mm(cfg, spacing_mm),
            correct: cfg.contour.curvature_correction,
            nodes_per_ring: cfg.ring.nodes_per_ring,
            #[cfg(test)]
            fail_after: None,
        }
    }

    /// The section grid's pixel size, mm.
    pub fn pixel_mm(&self) -> f64 {
        self.sampler.pixel_mm()
    }

    fn region<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
        seed_px: usize,
    ) -> Result<(), SectionFault> {
        self.sampler
            .grow_near(field, plane, self.iso, seed_px, &mut self.region)
            .map_err(|m| match m {
                SectionMiss::NoLumen => SectionFault::NoLumen,
                SectionMiss::NotReady => SectionFault::NotReady,
            })?;
        if self.region.truncated {
            return Err(SectionFault::Truncated);
        }
        if self.region.at_extent {
            return Err(SectionFault::TooWide);
        }
        Ok(())
    }

    /// A region cut by the image's border is used (closed along it) while
    /// the border holds a small share of its wall; past that it is cut off.
    fn check_border(&self) -> Result<(), SectionFault> {
        let (num, den) = BORDER_SHARE_MAX;
        if self.region.border_wall * den > self.region.wall_mm.len() * num {
            return Err(SectionFault::Truncated);
        }
        Ok(())
    }

    /// The lumen region nearest the plane origin within `radius_mm`: its
    /// centroid (plane coordinates, mm) and area (mm²). For finding the
    /// lumen again after a gap.
    pub fn find_near<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
        radius_mm: f64,
    ) -> Result<([f64; 2], f64), SectionFault> {
        let px_mm = self.sampler.pixel_mm();
        let seed_px = (radius_mm / px_mm).ceil().max(3.0) as usize;
        self.region(field, plane, seed_px)?;
        let px = &self.region.pixels_mm;
        let n = px.len() as f64;
        let c = px
            .iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n]);
        Ok((c, n * px_mm * px_mm))
    }

    /// Centroid and largest width of the lumen region at the plane origin
    /// (plane coordinates, mm): the region's pixels, no contour. Cheap, for
    /// centering nodes; rings use [`Sectioner::contour`]. A region cut by
    /// the image's border counts only if the image shows at least
    /// `min_cut_area_mm2` of it (else its centroid would steer a node along
    /// the border after a lumen that leaves the image).
    pub fn centroid<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
        min_cut_area_mm2: f64,
    ) -> Result<([f64; 2], f64), SectionFault> {
        self.region(field, plane, 3)?;
        self.check_border()?;
        let px_mm = self.sampler.pixel_mm();
        if self.region.border_wall > 0
            && (self.region.pixels_mm.len() as f64) * px_mm * px_mm < min_cut_area_mm2
        {
            return Err(SectionFault::Truncated);
        }
        let px = &self.region.pixels_mm;
        let n = px.len() as f64;
        let c = px
            .iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n]);
        let reach = self
            .region
            .wall_mm
            .iter()
            .map(|w| ((w[0] - c[0]).powi(2) + (w[1] - c[1]).powi(2)).sqrt())
            .fold(0.0, f64::max);
        Ok((c, 2.0 * reach))
    }

    /// Whether the plane gives a contour ([`Sectioner::contour`] is `Ok`),
    /// without making the ring of it: for searches that only ask.
    pub fn has_contour<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
    ) -> Result<(), SectionFault> {
        self.outline(field, plane).map(|_| ())
    }

    /// The alpha-shape outline of the lumen component at the plane origin
    /// (plane coordinates, mm), and whether the image's border closes it.
    fn outline<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
    ) -> Result<(Vec<[f64; 2]>, bool), SectionFault> {
        self.region(field, plane, 3)?;
        self.check_border()?;
        let border = self.region.border_wall > 0;
        self.gather_points(self.leave_out_deep);
        let outline = contour::alpha_shape_boundary_keyed(&self.points, &self.keys, self.alpha_mm)
            .map_err(SectionFault::Contour)?;
        Ok((outline, border))
    }

    /// The region's pixels and wall points to triangulate into `points`,
    /// each keyed by its place among all of them; with `leave_out_deep`,
    /// not the pixels deep inside the region (`SectionSampler::is_deep`):
    /// they leave the outer boundary as it is and are most of the
    /// triangulation's work.
    fn gather_points(&mut self, leave_out_deep: bool) {
        self.points.clear();
        self.keys.clear();
        let reg = &self.region;
        for (i, (p, &cell)) in reg.pixels_mm.iter().zip(&reg.cells).enumerate() {
            if !(leave_out_deep && self.sampler.is_deep(cell, self.iso)) {
                self.points.push(*p);
                self.keys.push(i as u32);
            }
        }
        let n = reg.pixels_mm.len();
        for (i, p) in reg.wall_mm.iter().enumerate() {
            self.points.push(*p);
            self.keys.push((n + i) as u32);
        }
    }

    /// The contour of the lumen component at the plane origin.
    pub fn contour<F: LumenField + ?Sized>(
        &mut self,
        field: &F,
        plane: &Plane,
    ) -> Result<PlaneContour, SectionFault> {
        #[cfg(test)]
        if let Some((left, failed)) = &mut self.fail_after {
            if *left == 0 {
                failed.store(true, std::sync::atomic::Ordering::Relaxed);
                panic!("a ring worker's fault, injected by a test");
            }
            *left -= 1;
        }
        let (outline, border) = self.outline(field, plane)?;
        let n = self.nodes_per_ring;
        let mut nodes = contour::resample_closed(&outline, n);
        if self.correct && self.sigma_mm > 0.0 {
            contour::correct_smoothing_bias(&mut nodes, self.sigma_mm, (n / 16).max(1));
            nodes = contour::resample_closed(&nodes, n);
        }
        Ok(PlaneContour {
            area_mm2: contour::signed_area(&nodes),
            perimeter_mm: contour::perimeter(&nodes),
            centroid: contour::centroid(&nodes),
            caliper_mm: self.calipers.widths_mm(&nodes),
            nodes,
            cut_by_border: border,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::volume::Field3;
    use ndarray::Array3;

    /// A lumpy tube along z with a few pin-holes of tissue in it and beside
    /// it: regions with wavy walls, holes and thin bridges; on the side
    /// x > centre, the field no higher than `cap` (a plateau at the
    /// iso-level puts wall points right beside region pixels).
    fn lumpy_tube(sp: DVec3, n: usize, cap: f32) -> Field3 {
        let c = n as f64 * sp.x / 2.0;
        let data = Array3::from_shape_fn((n, n, n), |(k, j, i)| {
            let p = DVec3::new(i as f64, j as f64, k as f64) * sp;
            let (dx, dy) = (p.x - c, p.y - c);
            let th = dy.atan2(dx);
            let r = (dx * dx + dy * dy).sqrt();
            let wall = 3.0 + 0.6 * (3.0 * th + 0.4 * p.z).sin() + 0.25 * (7.0 * th - p.z).cos();
            let hole = ((i * 7 + j * 13 + k * 5) % 97 == 0) as u8 as f32;
            let tube = (1.0 / (1.0 + ((r - wall) / 0.3).exp())) as f32;
            let v = (tube - 0.8 * hole).max(0.0);
            if dx > 0.0 { v.min(cap) } else { v }
        });
        Field3 {
            data,
            spacing_mm: sp,
            origin: [0, 0, 0],
            study_dims: [n, n, n],
        }
    }

    /// Leaving out the region's deep pixels gives the outer boundary the
    /// whole region gives, to the bit: oblique sections of a lumpy tube,
    /// whole and with a plateau at the iso-level, five α from the least
    /// that leaves them out.
    #[test]
    fn the_deep_pixels_left_out_leave_the_outline_as_it_is() {
        let sp = DVec3::new(0.5, 0.5, 0.6);
        let (mut compared, mut left_out) = (0, 0);
        let alphas_px = [DEEP_ALPHA_MIN_PX + 0.01, 1.0, 1.2, 2.5, 4.0];
        let runs = [1.0, 0.5, 0.5005]
            .map(|cap| (cap, lumpy_tube(sp, 36, cap)))
            .into_iter()
            .flat_map(|(cap, f)| alphas_px.map(|a| (cap, a, f.clone())));
        for (cap, alpha_px, f) in runs {
            let mut cfg = Config::default();
            cfg.contour.alpha_px = alpha_px;
            let mut s = Sectioner::new(&cfg, sp);
            for t in 0..24 {
                let a = t as f64 * 0.37;
                let normal = DVec3::new(0.35 * a.cos(), 0.35 * a.sin(), 1.0).normalize();
                let e1 = normal.cross(DVec3::Y).normalize();
                let plane = Plane {
                    origin: DVec3::new(9.0, 9.0, 5.0 + 0.4 * t as f64),
                    normal,
                    e1,
                    e2: normal.cross(e1),
                };
                if s.region(&f, &plane, 3).is_err() {
                    continue;
                }
                // the points `outline` triangulates, and all of them
                s.gather_points(true);
                let (part, part_keys) = (s.points.clone(), s.keys.clone());
                s.gather_points(false);
                let (all, all_keys) = (s.points.clone(), s.keys.clone());
                assert!(all_keys.iter().copied().eq(0..all.len() as u32));
                let whole = contour::alpha_shape_boundary_keyed(&all, &all_keys, s.alpha_mm);
                let rim = contour::alpha_shape_boundary_keyed(&part, &part_keys, s.alpha_mm);
                let bits = |r: &Result<Vec<[f64; 2]>, _>| {
                    r.as_ref()
                        .map(|v| v.iter().map(|p| p.map(f64::to_bits)).collect::<Vec<_>>())
                        .ok()
                };
                let at = format!("cap {cap}, α {alpha_px} px, section {t}");
                assert_eq!(bits(&whole), bits(&rim), "{at}");
                assert!(whole.is_ok(), "{at}");
                compared += 1;
                left_out += all.len() - part.len();
            }
        }
        assert!(compared >= 300, "{compared} sections compared");
        assert!(left_out > 20 * compared, "{left_out} points left out");
    }
}
