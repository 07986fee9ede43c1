//! The anatomy around the urethra in a pelvic CT, for the `pelvis`
//! preset: bones as cortical shells (1,300 HU) around marrow (220 HU,
//! inside any sensible contrast window) — two femoral shafts and the
//! sacrum–coccyx crossing every slice, the ischia beside the urethra in
//! the lower half, the pubic bone lying along the slices in front of it —
//! and a contrast-filled bladder above the urethra, which leaves it at the
//! bladder neck. Everything is analytic, so a test knows which voxel is
//! what; the urethra itself is the phantom's tube ([`crate::phantom::TubeTruth`]).
//!
//! Sizes follow an adult pelvis scaled to the field of view (a study framed
//! on the urethra): femoral shafts 13 mm in radius with 3.5 mm of cortex,
//! the bladder tens of mm wide.

use glam::DVec3;

/// HU of bone cortex and of marrow.
pub const CORTEX_HU: f64 = 1300.0;
pub const MARROW_HU: f64 = 220.0;

/// A bone: a capsule (a segment with a radius) of cortex around marrow.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Bone {
    pub name: &'static str,
    /// The segment's ends, mm.
    pub from_mm: [f64; 3],
    pub to_mm: [f64; 3],
    /// Outer radius and cortex thickness, mm.
    pub radius_mm: f64,
    pub cortex_mm: f64,
}

impl Bone {
    /// Distance from `p` to the bone's axis segment, mm.
    fn axis_distance_mm(&self, p: DVec3) -> f64 {
        let (a, b) = (
            DVec3::from_array(self.from_mm),
            DVec3::from_array(self.to_mm),
        );
        let ab = b - a;
        let t = ((p - a).dot(ab) / ab.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
        (p - (a + ab * t)).length()
    }
}

/// The bladder: an ellipsoid of contrast.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Bladder {
    pub centre_mm: [f64; 3],
    pub semi_axes_mm: [f64; 3],
}

impl Bladder {
    /// `(x/a)² + (y/b)² + (z/c)² − 1` about the centre: < 0 inside.
    fn level(&self, p: DVec3) -> f64 {
        let q = (p - DVec3::from_array(self.centre_mm)) / DVec3::from_array(self.semi_axes_mm);
        q.length_squared() - 1.0
    }

    /// The bladder neck: its lowest point (largest z), mm.
    pub fn neck_mm(&self) -> DVec3 {
        DVec3::from_array(self.centre_mm) + DVec3::Z * self.semi_axes_mm[2]
    }
}

/// What surrounds the urethra in a pelvic phantom.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Pelvis {
    pub bones: Vec<Bone>,
    pub bladder: Bladder,
}

/// What a point is, for the renderer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tissue {
    Soft,
    Marrow,
    Cortex,
    Bladder,
}

impl Pelvis {
    /// The anatomy of a volume of extent `e` (mm) whose urethra leaves the
    /// bladder at `neck` (mm) heading +z and bends towards −y (anterior)
    /// lower down.
    pub fn around(e: DVec3, neck: DVec3) -> Self {
        let (cx, cy) = (neck.x, neck.y);
        let femur_r = (0.09 * e.x).clamp(7.0, 13.0);
        let z_all = (-5.0, e.z + 5.0);
        let vertical = |name, x: f64, y: f64, z: (f64, f64), r: f64, cortex: f64| Bone {
            name,
            from_mm: [x, y, z.0],
            to_mm: [x, y, z.1],
            radius_mm: r,
            cortex_mm: cortex,
        };
        let femur_dx = 0.5 * e.x - femur_r - 4.0;
        let bones = vec![
            vertical("femur_right", cx - femur_dx, cy, z_all, femur_r, 3.5),
            vertical("femur_left", cx + femur_dx, cy, z_all, femur_r, 3.5),
            vertical("sacrum_coccyx", cx, cy + 0.5 * e.y - 14.0, z_all, 9.0, 2.5),
            vertical(
                "ischium_right",
                cx - 0.24 * e.x,
                cy + 0.15 * e.y,
                (0.5 * e.z, e.z + 5.0),
                6.0,
                2.0,
            ),
            vertical(
                "ischium_left",
                cx + 0.24 * e.x,
                cy + 0.15 * e.y,
                (0.5 * e.z, e.z + 5.0),
                6.0,
                2.0,
            ),
            Bone {
                name: "pubis",
                from_mm: [cx - 0.3 * e.x, cy - 0.5 * e.y + 12.0, 0.42 * e.z],
                to_mm: [cx + 0.3 * e.x, cy - 0.5 * e.y + 12.0, 0.42 * e.z],
                radius_mm: 7.0,
                cortex_mm: 2.5,
            },
        ];
        let semi = [
            (0.2 * e.x).clamp(12.0, 30.0),
            (0.18 * e.y).clamp(10.0, 24.0),
            (0.14 * e.z).clamp(8.0, 18.0),
        ];
        let bladder = Bladder {
            centre_mm: [cx, cy, neck.z - semi[2]],
            semi_axes_mm: semi,
        };
        Pelvis { bones, bladder }
    }

    /// What the point `p` (mm) is.
    pub fn tissue(&self, p: DVec3) -> Tissue {
        for b in &self.bones {
            let d = b.axis_distance_mm(p);
            if d <= b.radius_mm - b.cortex_mm {
                return Tissue::Marrow;
            }
            if d <= b.radius_mm {
                return Tissue::Cortex;
            }
        }
        if self.bladder.level(p) <= 0.0 {
            Tissue::Bladder
        } else {
            Tissue::Soft
        }
    }

    /// Whether some boundary of the anatomy lies within `reach_mm` of `p`
    /// (where partial volume needs sub-samples).
    pub fn near_boundary(&self, p: DVec3, reach_mm: f64) -> bool {
        let bone = self.bones.iter().any(|b| {
            let d = b.axis_distance_mm(p);
            (d - b.radius_mm).abs() <= reach_mm || (d - b.radius_mm + b.cortex_mm).abs() <= reach_mm
        });
        // the ellipsoid's level changes by about 2 d / a over a distance d
        let a_min = self
            .bladder
            .semi_axes_mm
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        bone || self.bladder.level(p).abs() <= 2.5 * reach_mm / a_min
    }

    /// The distance from `p` to the nearest bone's outer surface, mm
    /// (negative inside a bone).
    pub fn bone_clearance_mm(&self, p: DVec3) -> f64 {
        self.bones
            .iter()
            .map(|b| b.axis_distance_mm(p) - b.radius_mm)
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tissues_are_where_the_anatomy_puts_them() {
        let e = DVec3::new(160.0, 130.0, 110.0);
        let neck = DVec3::new(80.0, 65.0, 33.0);
        let pelvis = Pelvis::around(e, neck);
        let femur = pelvis.bones[0];
        let axis = DVec3::from_array(femur.from_mm).truncate().extend(50.0);
        assert_eq!(pelvis.tissue(axis), Tissue::Marrow);
        let shell = axis + DVec3::X * (femur.radius_mm - 0.5 * femur.cortex_mm);
        assert_eq!(pelvis.tissue(shell), Tissue::Cortex);
        assert_eq!(
            pelvis.tissue(axis + DVec3::X * (femur.radius_mm + 1.0)),
            Tissue::Soft
        );
        // femoral shafts inside the field of view, in every slice
        for b in &pelvis.bones[..2] {
            let x = b.from_mm[0];
            assert!(x - b.radius_mm > 0.0 && x + b.radius_mm < e.x, "{b:?}");
            assert!(b.from_mm[2] < 0.0 && b.to_mm[2] > e.z);
        }
        // the bladder sits on the neck, above it
        assert_eq!(pelvis.tissue(neck - DVec3::Z * 1.0), Tissue::Bladder);
        assert_eq!(pelvis.tissue(neck + DVec3::Z * 1.0), Tissue::Soft);
        assert!((pelvis.bladder.neck_mm() - neck).length() < 1e-9);
        assert!(pelvis.near_boundary(neck, 0.5));
        assert!(!pelvis.near_boundary(DVec3::from_array(pelvis.bladder.centre_mm), 0.5));
    }

    /// The rendered pelvis: each tissue's HU where the anatomy says, the
    /// urethra clear of every bone, and the phantom's window leaving the
    /// cortex out but not the marrow (which is what makes a femoral shaft
    /// a candidate tube).
    #[test]
    fn the_rendered_pelvis_holds_each_tissue_and_a_free_urethra() {
        use crate::phantom::{
            LUMEN_HU, PhantomSpec, Preset, TISSUE_HU, TubeTruth, render_slice, threshold,
        };
        for (seed, width, height) in [(1, 256, 208), (7, 300, 240), (42, 220, 200)] {
            let mut spec = PhantomSpec::new(Preset::Pelvis);
            (spec.seed, spec.width, spec.height) = (seed, width, height);
            let truth = TubeTruth::new(&spec);
            let pelvis = truth.pelvis.as_ref().unwrap();
            let r_max = spec.radius_mm;
            for t in &truth.samples {
                let clear = pelvis.bone_clearance_mm(t.pos);
                assert!(
                    clear > r_max + 2.0,
                    "seed {seed}: the urethra at {:?} is {clear:.1} mm from bone",
                    t.pos
                );
            }
            let sp = spec.spacing();
            let k = 60;
            let mut vals = Vec::new();
            render_slice(&spec, &truth, k, &mut vals);
            let hu_at = |p: DVec3| {
                let (i, j) = ((p.x / sp.x).round() as usize, (p.y / sp.y).round() as usize);
                vals[j * spec.width + i]
            };
            let z = k as f64 * sp.z;
            let tol = 5.0 * spec.noise_hu;
            let femur = pelvis.bones[0];
            let axis = DVec3::new(femur.from_mm[0], femur.from_mm[1], z);
            assert!((hu_at(axis) - MARROW_HU).abs() < tol);
            let shell = axis + DVec3::X * (femur.radius_mm - 0.5 * femur.cortex_mm);
            assert!((hu_at(shell) - CORTEX_HU).abs() < tol + 0.2 * CORTEX_HU);
            let soft = axis + DVec3::X * (femur.radius_mm + 3.0);
            assert!((hu_at(soft) - TISSUE_HU).abs() < tol);
            // the urethra's centre in this slice is contrast
            let on_axis = truth
                .samples
                .iter()
                .min_by(|a, b| (a.pos.z - z).abs().total_cmp(&(b.pos.z - z).abs()))
                .unwrap();
            assert!((hu_at(on_axis.pos) - LUMEN_HU).abs() < tol);
            let window = threshold(&spec).unwrap();
            assert!(window.contains(MARROW_HU) && window.contains(LUMEN_HU));
            assert!(!window.contains(CORTEX_HU) && !window.contains(TISSUE_HU));
        }
    }
}
