//! Analytic tube phantoms: the project's own test data and the README's
//! built-in example. A phantom is a centerline curve with a rotation-
//! minimising frame and an elliptical section (semi-axes along the frame)
//! that may vary along it; it is voxelised into a series folder (CONTRACTS §1)
//! and knows its own truth (centerline, wall, areas) to check meshes against.

pub mod dicom;
pub mod evaluate;
pub mod nifti;
pub mod simulate;

use std::io::Write;
use std::path::Path;

use glam::DVec3;
use serde::Serialize;

use crate::core::error::{Error, Result};
use crate::intake::decode::Dtype;
use crate::intake::series::slice_name;
use crate::method::snake;

/// The shapes of phantom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Straight along z.
    Straight,
    /// Straight, 35° oblique to the slice normal.
    Oblique,
    /// Along z, then an arc that turns to nearly parallel to the slices.
    Curved,
    /// Along z, the radius narrowing smoothly to 40 %.
    Stenosis,
    /// Down z, a prostatic narrowing, then a bend towards the bulbar part.
    Urethra,
    /// Oblique, elliptical (slit-like) section, axes ratio `ellipse_ratio`.
    Elliptic,
}

impl Preset {
    /// Every preset.
    pub const ALL: [Preset; 6] = [
        Preset::Straight,
        Preset::Oblique,
        Preset::Curved,
        Preset::Stenosis,
        Preset::Urethra,
        Preset::Elliptic,
    ];
}

/// Everything that defines a phantom study.
#[derive(Debug, Clone, Serialize)]
pub struct PhantomSpec {
    pub preset: Preset,
    pub width: usize,
    pub height: usize,
    pub slices: usize,
    /// `[sx, sy, sz]` mm.
    pub spacing_mm: [f64; 3],
    /// `u8`: binary mask (255 = lumen); `i16`: CT in HU (lumen with
    /// contrast, tissue, noise, a disconnected bright structure); `u16`: the
    /// same CT values + [`CT_STORAGE_OFFSET_HU`].
    pub dtype: Dtype,
    /// Lumen radius (mm); for the elliptic preset the equivalent radius
    /// `sqrt(a·b)`, with `b/a = ellipse_ratio`.
    pub radius_mm: f64,
    /// Minor/major axis ratio of the elliptic preset.
    pub ellipse_ratio: f64,
    /// Random wall position noise of the mask (mm, uniform ±).
    pub boundary_noise_mm: f64,
    /// CT noise standard deviation (HU).
    pub noise_hu: f64,
    /// Add a disconnected bright structure (CT dtypes always have one).
    pub bright_structure: bool,
    /// Length (mm) of a stretch midway where the lumen is collapsed (radius
    /// 0), tapering to full over 3 mm either side; 0: none.
    pub collapse_mm: f64,
    pub seed: u64,
}

impl PhantomSpec {
    /// Defaults: 96 × 96 pixels of 0.6 mm, 90 slices of 1.0 mm, u8 mask, r = 3 mm.
    /// A `preset` phantom of `dtype` at `spacing_mm` on a grid of about
    /// `extent_mm` (pixel and slice counts rounded).
    pub fn sized(preset: Preset, spacing_mm: [f64; 3], dtype: Dtype, extent_mm: [f64; 3]) -> Self {
        let count = |a: usize| (extent_mm[a] / spacing_mm[a]).round() as usize;
        PhantomSpec {
            spacing_mm,
            dtype,
            width: count(0),
            height: count(1),
            slices: count(2),
            ..PhantomSpec::new(preset)
        }
    }

    pub fn new(preset: Preset) -> Self {
        PhantomSpec {
            preset,
            width: 96,
            height: 96,
            slices: 90,
            spacing_mm: [0.6, 0.6, 1.0],
            dtype: Dtype::U8,
            radius_mm: 3.0,
            ellipse_ratio: 0.45,
            boundary_noise_mm: 0.0,
            noise_hu: 20.0,
            bright_structure: false,
            collapse_mm: 0.0,
            seed: 1,
        }
    }

    pub fn spacing(&self) -> DVec3 {
        DVec3::from_array(self.spacing_mm)
    }

    /// Physical extent of the volume (last voxel centre), mm.
    pub fn extent_mm(&self) -> DVec3 {
        DVec3::new(
            (self.width - 1) as f64,
            (self.height - 1) as f64,
            (self.slices - 1) as f64,
        ) * self.spacing()
    }
}

/// Length over which a collapsed stretch tapers to the full radius, mm.
pub const COLLAPSE_TAPER_MM: f64 = 3.0;

/// HU of the contrast-filled lumen, the surrounding tissue and the bright
/// structure of CT phantoms.
pub const LUMEN_HU: f64 = 300.0;
pub const TISSUE_HU: f64 = 30.0;
pub const BRIGHT_HU: f64 = 900.0;
/// The threshold written into CT phantoms' `series.toml`.
pub const CT_THRESHOLD_HU: f64 = 0.5 * (LUMEN_HU + TISSUE_HU);

/// The voxel spacings the phantoms are tested at, mm (`[sx, sy, sz]`):
/// fine, the paper's, the coarsest clinical one, and anisotropic in-plane.
pub const FINE_SPACING_MM: [f64; 3] = [0.5, 0.5, 0.8];
pub const MID_SPACING_MM: [f64; 3] = [0.6, 0.6, 1.0];
pub const COARSE_SPACING_MM: [f64; 3] = [0.7, 0.7, 1.5];
pub const MIXED_SPACING_MM: [f64; 3] = [0.55, 0.65, 1.25];

/// Offset of the phantoms' unsigned CT (`u16` raw and NIfTI slices, DICOM
/// files): stored = HU + 1024, so that HU from −1024 up are kept (the
/// DICOM files say so with RescaleIntercept −1024, NIfTI with scl_inter).
pub const CT_STORAGE_OFFSET_HU: f64 = 1024.0;

/// A CT value (HU) as the phantoms store it unsigned: offset by
/// [`CT_STORAGE_OFFSET_HU`], rounded, clamped to the u16 range.
pub(crate) fn ct_stored_u16(hu: f64) -> u16 {
    (hu + CT_STORAGE_OFFSET_HU).round().clamp(0.0, 65535.0) as u16
}

/// One sample of the analytic tube.
#[derive(Debug, Clone, Copy)]
pub struct TubeSample {
    pub s_mm: f64,
    pub pos: DVec3,
    pub tangent: DVec3,
    pub n1: DVec3,
    pub n2: DVec3,
    /// Semi-axes along `n1` and `n2`, mm.
    pub a_mm: f64,
    pub b_mm: f64,
}

/// The analytic tube of a phantom: dense samples (0.05 mm apart).
#[derive(Debug, Clone)]
pub struct TubeTruth {
    pub samples: Vec<TubeSample>,
    pub bright: Option<(DVec3, f64)>,
    /// Arc-length range of the centerline inside the volume, mm.
    pub inside_s_mm: (f64, f64),
    /// Arc-length range over which the whole true cross-section lies inside
    /// the volume (where a perpendicular section can exist at all), mm.
    pub sectionable_s_mm: (f64, f64),
}

/// Where a point sits relative to the tube.
#[derive(Debug, Clone, Copy)]
pub struct Local {
    pub s_mm: f64,
    /// Coordinates in the normal plane (along n1, n2), mm.
    pub u: f64,
    pub v: f64,
    /// Offset along the tangent (≈ 0 for points in the tube), mm.
    pub w: f64,
    pub sample: TubeSample,
}

/// A curvature profile: a circular arc of radius `bend_r` and length `arc`
/// starting `from` mm along the path, straight elsewhere.
fn bend(from: f64, arc: f64, bend_r: f64) -> Box<dyn Fn(f64) -> f64> {
    Box::new(move |s: f64| {
        if (0.0..arc).contains(&(s - from)) {
            1.0 / bend_r
        } else {
            0.0
        }
    })
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Step along a phantom's path, mm.
const PATH_STEP_MM: f64 = 0.05;

/// A preset's path: a start point, a start direction, and a curvature
/// profile (turn rate per mm of arc length about a fixed axis).
struct PathPlan {
    start: DVec3,
    dir: DVec3,
    turn_axis: DVec3,
    turn: Box<dyn Fn(f64) -> f64>,
}

/// The path of `spec`'s preset, starting `margin` mm outside the volume;
/// `(cx, cy)` is the centre of the slice plane, mm.
fn path_plan(spec: &PhantomSpec, cx: f64, cy: f64, margin: f64) -> PathPlan {
    let e = spec.extent_mm();
    let r = spec.radius_mm;
    let straight = |start: DVec3, dir: DVec3| PathPlan {
        start,
        dir,
        turn_axis: DVec3::Y,
        turn: Box::new(|_| 0.0),
    };
    match spec.preset {
        Preset::Straight | Preset::Stenosis => straight(DVec3::new(cx, cy, -margin), DVec3::Z),
        Preset::Oblique | Preset::Elliptic => {
            let a = 35f64.to_radians();
            let d = DVec3::new(a.sin() * 0.8, a.sin() * 0.6, a.cos());
            let mid = DVec3::new(cx, cy, 0.5 * e.z);
            straight(mid - d * (0.5 * e.z / d.z + margin), d)
        }
        Preset::Curved => {
            // lead-in along z for 25 % of the depth, then a 75° arc.
            let lead = 0.25 * e.z;
            let bend_r = (0.55 * e.z).min(0.6 * e.x).max(4.0 * r);
            let arc = 75f64.to_radians() * bend_r;
            let x0 = cx - 0.35 * e.x;
            PathPlan {
                start: DVec3::new(x0, cy, -margin),
                dir: DVec3::Z,
                turn_axis: DVec3::Y,
                turn: bend(margin + lead, arc, bend_r),
            }
        }
        Preset::Urethra => {
            let lead = 0.55 * e.z;
            let bend_r = (0.35 * e.z).max(4.0 * r);
            let arc = 70f64.to_radians() * bend_r;
            PathPlan {
                start: DVec3::new(cx - 0.25 * e.x, cy, -margin),
                dir: DVec3::Z,
                turn_axis: DVec3::NEG_Y,
                turn: bend(margin + lead, arc, bend_r),
            }
        }
    }
}

/// The path's points, [`PATH_STEP_MM`] apart, while they stay within
/// `margin` mm of the volume of extent `e`.
fn trace_path(plan: &PathPlan, e: DVec3, margin: f64) -> Vec<DVec3> {
    let mut pts = Vec::new();
    let mut p = plan.start;
    let mut d = plan.dir;
    let mut s = 0.0;
    let limit = 4.0 * (e.x + e.y + e.z) + 2.0 * margin;
    let inside = |q: DVec3| {
        q.x >= -margin
            && q.y >= -margin
            && q.z >= -margin
            && q.x <= e.x + margin
            && q.y <= e.y + margin
            && q.z <= e.z + margin
    };
    while s < limit && inside(p) {
        pts.push(p);
        let k = (plan.turn)(s);
        // rotate d about the turn axis (⟂ to the path's plane) by k·ds
        let rot = glam::DQuat::from_axis_angle(plan.turn_axis, k * PATH_STEP_MM);
        d = (rot * d).normalize();
        p += d * PATH_STEP_MM;
        s += PATH_STEP_MM;
    }
    pts
}

/// The section's semi-axes at each of `count` path points: the preset's
/// narrowing or ellipse.
fn preset_radii(spec: &PhantomSpec, count: usize, margin: f64) -> Vec<(f64, f64)> {
    let (e, r) = (spec.extent_mm(), spec.radius_mm);
    (0..count)
        .map(|i| {
            let s = i as f64 * PATH_STEP_MM;
            match spec.preset {
                Preset::Stenosis => {
                    // narrowing to 40 % over 16 mm around the middle of the volume part
                    let mid = margin + 0.5 * e.z + 3.0;
                    let x = ((s - mid) / 8.0).abs();
                    let f = 1.0 - 0.6 * (1.0 - smoothstep(x));
                    (r * f, r * f)
                }
                Preset::Urethra => {
                    // prostatic narrowing to 55 % at 35 % of the depth
                    let mid = margin + 0.35 * e.z;
                    let x = ((s - mid) / 9.0).abs();
                    let f = 1.0 - 0.45 * (1.0 - smoothstep(x));
                    (r * f, r * f)
                }
                Preset::Elliptic => (r / spec.ellipse_ratio.sqrt(), r * spec.ellipse_ratio.sqrt()),
                _ => (r, r),
            }
        })
        .collect()
}

/// Collapses the lumen (radius 0) over `collapse_mm` midway along the path
/// (at the point nearest the volume's centre), tapering over
/// [`COLLAPSE_TAPER_MM`] either side.
fn collapse(spec: &PhantomSpec, pts: &[DVec3], radii: &mut [(f64, f64)]) {
    let centre = 0.5 * spec.extent_mm();
    let mid = (0..pts.len())
        .min_by(|&a, &b| {
            (pts[a] - centre)
                .length()
                .total_cmp(&(pts[b] - centre).length())
        })
        .map_or(0.0, |i| i as f64 * PATH_STEP_MM);
    for (i, ab) in radii.iter_mut().enumerate() {
        let x =
            ((i as f64 * PATH_STEP_MM - mid).abs() - 0.5 * spec.collapse_mm) / COLLAPSE_TAPER_MM;
        let f = smoothstep(x);
        *ab = (ab.0 * f, ab.1 * f);
    }
}

impl TubeTruth {
    /// Builds the analytic tube of a spec.
    pub fn new(spec: &PhantomSpec) -> Self {
        let e = spec.extent_mm();
        let r = spec.radius_mm;
        // Centre of the slice plane, off the voxel grid on purpose.
        let cx = 0.5 * e.x + 0.37 * spec.spacing_mm[0];
        let cy = 0.5 * e.y - 0.21 * spec.spacing_mm[1];
        let margin = 4.0 * r + 5.0;
        let pts = trace_path(&path_plan(spec, cx, cy, margin), e, margin);
        let mut radii = preset_radii(spec, pts.len(), margin);
        if spec.collapse_mm > 0.0 {
            collapse(spec, &pts, &mut radii);
        }
        Self::from_path(spec, &pts, &radii)
    }

    /// The tube along any dense path (points ≈ 0.05 mm apart, in mm) with
    /// semi-axes `(a, b)` per point, in the volume of `spec` (its preset is
    /// ignored). For phantoms beyond the presets.
    pub fn from_path(spec: &PhantomSpec, pts: &[DVec3], radii: &[(f64, f64)]) -> Self {
        let e = spec.extent_mm();
        let r = radii.iter().map(|x| x.0.max(x.1)).fold(0.0, f64::max);
        let s_at: Vec<f64> = std::iter::once(0.0)
            .chain(pts.windows(2).scan(0.0, |acc, w| {
                *acc += (w[1] - w[0]).length();
                Some(*acc)
            }))
            .collect();
        let tangents = snake::tangents(pts, 1);
        let frames = snake::rotation_minimising_frame(pts, &tangents);
        let samples: Vec<TubeSample> = (0..pts.len())
            .map(|i| TubeSample {
                s_mm: s_at[i],
                pos: pts[i],
                tangent: tangents[i],
                n1: frames[i].0,
                n2: frames[i].1,
                a_mm: radii[i].0,
                b_mm: radii[i].1,
            })
            .collect();
        let in_vol = |q: DVec3| {
            let v = q / spec.spacing();
            v.x >= -0.5
                && v.y >= -0.5
                && v.z >= -0.5
                && v.x <= spec.width as f64 - 0.5
                && v.y <= spec.height as f64 - 0.5
                && v.z <= spec.slices as f64 - 0.5
        };
        let first = samples.iter().position(|t| in_vol(t.pos)).unwrap_or(0);
        let last = samples.iter().rposition(|t| in_vol(t.pos)).unwrap_or(0);
        let whole = |t: &TubeSample| {
            (0..32).all(|k| {
                let a = std::f64::consts::TAU * k as f64 / 32.0;
                in_vol(t.pos + t.n1 * (t.a_mm * a.cos()) + t.n2 * (t.b_mm * a.sin()))
            })
        };
        let sec_first = samples.iter().position(whole).unwrap_or(first);
        let sec_last = samples.iter().rposition(whole).unwrap_or(last);
        let bright = (spec.bright_structure || spec.dtype != Dtype::U8).then(|| {
            // A sphere away from the tube: in the corner farthest from it.
            let rad = (0.12 * e.x.min(e.y)).max(2.0 * r);
            let corners = [
                DVec3::new(rad + 2.0, rad + 2.0, 0.5 * e.z),
                DVec3::new(e.x - rad - 2.0, rad + 2.0, 0.5 * e.z),
                DVec3::new(rad + 2.0, e.y - rad - 2.0, 0.5 * e.z),
                DVec3::new(e.x - rad - 2.0, e.y - rad - 2.0, 0.5 * e.z),
            ];
            let far = corners
                .iter()
                .copied()
                .max_by(|a, b| {
                    let da = samples
                        .iter()
                        .map(|t| (t.pos - *a).length())
                        .fold(f64::INFINITY, f64::min);
                    let db = samples
                        .iter()
                        .map(|t| (t.pos - *b).length())
                        .fold(f64::INFINITY, f64::min);
                    da.total_cmp(&db)
                })
                .unwrap_or(corners[0]);
            (far, rad)
        });
        TubeTruth {
            inside_s_mm: (samples[first].s_mm, samples[last].s_mm),
            sectionable_s_mm: (samples[sec_first].s_mm, samples[sec_last].s_mm),
            samples,
            bright,
        }
    }

    /// Index of the sample nearest to `p`, searching all samples.
    pub fn nearest_index(&self, p: DVec3) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, t) in self.samples.iter().enumerate() {
            let d = (t.pos - p).length_squared();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    /// Local coordinates of `p` relative to the sample `i` (nearest).
    pub fn local_at(&self, p: DVec3, i: usize) -> Local {
        let t = self.samples[i];
        let d = p - t.pos;
        Local {
            s_mm: t.s_mm,
            u: d.dot(t.n1),
            v: d.dot(t.n2),
            w: d.dot(t.tangent),
            sample: t,
        }
    }

    pub fn local(&self, p: DVec3) -> Local {
        self.local_at(p, self.nearest_index(p))
    }

    /// True cross-section area at arc length `s`, mm².
    pub fn area_at(&self, i: usize) -> f64 {
        let t = self.samples[i];
        std::f64::consts::PI * t.a_mm * t.b_mm
    }

    /// Membership of a point (1 inside the lumen).
    pub fn inside(&self, p: DVec3, i: usize) -> bool {
        let l = self.local_at(p, i);
        let (a, b) = (l.sample.a_mm, l.sample.b_mm);
        (l.u / a).powi(2) + (l.v / b).powi(2) <= 1.0
    }

    /// The narrowest sample inside the volume.
    pub fn narrowest(&self) -> usize {
        let (s0, s1) = self.inside_s_mm;
        (0..self.samples.len())
            .filter(|&i| self.samples[i].s_mm >= s0 && self.samples[i].s_mm <= s1)
            .min_by(|&a, &b| self.area_at(a).total_cmp(&self.area_at(b)))
            .unwrap_or(0)
    }
}

/// Signed distance from `(u, v)` to the ellipse with semi-axes `a` (u) and
/// `b` (v): negative inside.
pub fn ellipse_signed_distance(u: f64, v: f64, a: f64, b: f64) -> f64 {
    if (a - b).abs() < 1e-12 {
        return (u * u + v * v).sqrt() - a;
    }
    // Closest point by Newton on the angle parameter, from a good start.
    let (pu, pv) = (u.abs(), v.abs());
    let mut t = pv.atan2(pu * b / a);
    for _ in 0..30 {
        let (s, c) = t.sin_cos();
        let (x, y) = (a * c, b * s);
        let (dx, dy) = (-a * s, b * c);
        let f = (x - pu) * dx + (y - pv) * dy;
        let df = dx * dx + dy * dy + (x - pu) * (-a * c) + (y - pv) * (-b * s);
        if df.abs() < 1e-15 {
            break;
        }
        let step = f / df;
        t = (t - step).clamp(0.0, std::f64::consts::FRAC_PI_2);
        if step.abs() < 1e-12 {
            break;
        }
    }
    let d = ((a * t.cos() - pu).powi(2) + (b * t.sin() - pv).powi(2)).sqrt();
    if (pu / a).powi(2) + (pv / b).powi(2) <= 1.0 {
        -d
    } else {
        d
    }
}

/// SplitMix64: a tiny seeded generator for the phantom's noise.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Voxelises one slice `k` of a phantom into `out` (row-major raw values,
/// `width × height`, as f64 before the dtype's conversion).
pub fn render_slice(spec: &PhantomSpec, truth: &TubeTruth, k: usize, out: &mut Vec<f64>) {
    let sp = spec.spacing();
    let (w, h) = (spec.width, spec.height);
    out.clear();
    out.resize(w * h, 0.0);
    let z = k as f64 * sp.z;
    let rmax = truth
        .samples
        .iter()
        .map(|t| t.a_mm.max(t.b_mm))
        .fold(0.0, f64::max)
        + spec.boundary_noise_mm;
    let reach = rmax + sp.max_element();
    // nearest sample per pixel among the samples that reach this slice
    let mut best = vec![(f64::INFINITY, usize::MAX); w * h];
    for (i, t) in truth.samples.iter().enumerate() {
        if (t.pos.z - z).abs() > reach {
            continue;
        }
        let i0 = ((t.pos.x - reach) / sp.x).floor().max(0.0) as usize;
        let i1 = (((t.pos.x + reach) / sp.x).ceil().max(0.0) as usize).min(w - 1);
        let j0 = ((t.pos.y - reach) / sp.y).floor().max(0.0) as usize;
        let j1 = (((t.pos.y + reach) / sp.y).ceil().max(0.0) as usize).min(h - 1);
        if i0 > i1 || j0 > j1 {
            continue;
        }
        for j in j0..=j1 {
            for ii in i0..=i1 {
                let p = DVec3::new(ii as f64 * sp.x, j as f64 * sp.y, z);
                let d = (p - t.pos).length_squared();
                let b = &mut best[j * w + ii];
                if d < b.0 {
                    *b = (d, i);
                }
            }
        }
    }
    let ct = spec.dtype != Dtype::U8;
    let mut rng = Rng(spec.seed ^ (k as u64).wrapping_mul(0xA24B_AED4_963E_E407));
    for j in 0..h {
        for ii in 0..w {
            let p = DVec3::new(ii as f64 * sp.x, j as f64 * sp.y, z);
            let (_, idx) = best[j * w + ii];
            let mut frac = 0.0;
            if idx != usize::MAX {
                if ct {
                    // partial volume: 3×3×3 sub-samples near the wall
                    let l = truth.local_at(p, idx);
                    let dw = ellipse_signed_distance(l.u, l.v, l.sample.a_mm, l.sample.b_mm);
                    if dw.abs() < sp.length() {
                        let mut c = 0;
                        for a in [-1.0, 0.0, 1.0] {
                            for b in [-1.0, 0.0, 1.0] {
                                for cc in [-1.0, 0.0, 1.0] {
                                    let q = p + DVec3::new(a, b, cc) * sp / 3.0;
                                    c += truth.inside(q, idx) as usize;
                                }
                            }
                        }
                        frac = c as f64 / 27.0;
                    } else {
                        frac = (dw < 0.0) as u8 as f64;
                    }
                } else {
                    let l = truth.local_at(p, idx);
                    let dw = ellipse_signed_distance(l.u, l.v, l.sample.a_mm, l.sample.b_mm);
                    let jitter = if spec.boundary_noise_mm > 0.0 {
                        (2.0 * rng.uniform() - 1.0) * spec.boundary_noise_mm
                    } else {
                        0.0
                    };
                    frac = (dw <= jitter) as u8 as f64;
                }
            }
            let bright = truth.bright.is_some_and(|(c, r)| (p - c).length() <= r);
            out[j * w + ii] = if ct {
                let base = if bright { BRIGHT_HU } else { TISSUE_HU };
                base + frac * (LUMEN_HU - base) + spec.noise_hu * rng.gauss()
            } else if frac > 0.5 || bright {
                255.0
            } else {
                0.0
            };
        }
    }
}

/// The raw little-endian bytes of one rendered slice in the spec's dtype.
pub fn encode(spec: &PhantomSpec, vals: &[f64], bytes: &mut Vec<u8>) {
    bytes.clear();
    for v in vals {
        match spec.dtype {
            Dtype::U8 => bytes.push(v.round().clamp(0.0, 255.0) as u8),
            Dtype::I16 => {
                bytes.extend_from_slice(&(v.round().clamp(-32768.0, 32767.0) as i16).to_le_bytes())
            }
            Dtype::U16 => bytes.extend_from_slice(&ct_stored_u16(*v).to_le_bytes()),
        }
    }
}

/// The `series.toml` text of a phantom series.
pub fn series_toml(spec: &PhantomSpec) -> String {
    let dtype = match spec.dtype {
        Dtype::U8 => "u8",
        Dtype::U16 => "u16",
        Dtype::I16 => "i16",
    };
    let mut toml = format!(
        "width = {}\nheight = {}\nspacing = [{}, {}, {}]\ndtype = \"{dtype}\"\nslices = {}\n",
        spec.width,
        spec.height,
        spec.spacing_mm[0],
        spec.spacing_mm[1],
        spec.spacing_mm[2],
        spec.slices
    );
    if let Some(t) = threshold(spec) {
        toml.push_str(&format!("threshold = {t}\n"));
    }
    toml
}

/// The threshold a phantom's `series.toml` carries (CT dtypes only).
pub fn threshold(spec: &PhantomSpec) -> Option<f64> {
    match spec.dtype {
        Dtype::I16 => Some(CT_THRESHOLD_HU),
        Dtype::U16 => Some(CT_THRESHOLD_HU + CT_STORAGE_OFFSET_HU),
        Dtype::U8 => None,
    }
}

/// A phantom study in memory, decoded exactly as intake decodes the files
/// (for benches and tests that need no folder).
pub fn study(
    spec: &PhantomSpec,
    input: &crate::core::config::InputConfig,
) -> (crate::stream::mesher::Study, TubeTruth) {
    let truth = TubeTruth::new(spec);
    let mut mask = ndarray::Array3::<u8>::zeros((spec.slices, spec.height, spec.width));
    let (mut vals, mut bytes) = (Vec::new(), Vec::new());
    let thr = input.threshold.or(threshold(spec));
    for k in 0..spec.slices {
        render_slice(spec, &truth, k, &mut vals);
        encode(spec, &vals, &mut bytes);
        let mut slice = mask.index_axis_mut(ndarray::Axis(0), k);
        if let Some(out) = slice.as_slice_mut() {
            crate::intake::decode::decode_slice(&bytes, spec.dtype, thr, input.ramp_width, out);
        }
    }
    let study = crate::stream::mesher::Study {
        mask,
        spacing_mm: spec.spacing(),
        arrival_ms: vec![0.0; spec.slices],
    };
    (study, truth)
}

/// Dense truth written beside a phantom series.
#[derive(Debug, Serialize)]
pub struct TruthFile<'a> {
    pub spec: &'a PhantomSpec,
    /// The frame every point below is in (the series' own: the outputs of
    /// meshing it are in the same frame).
    pub frame: &'a str,
    /// Centerline inside the volume, every 0.5 mm, mm.
    pub centerline: Vec<[f64; 3]>,
    /// Equivalent radius sqrt(a·b) per centerline point, mm.
    pub radius: Vec<f64>,
    /// Semi-axes (along the frame's n1, n2) per centerline point, mm.
    pub semi_axes: Vec<[f64; 2]>,
    pub narrowest: Narrowest,
}

#[derive(Debug, Serialize)]
pub struct Narrowest {
    pub point: [f64; 3],
    pub area_mm2: f64,
}

/// Writes a phantom series folder (`series.toml`, slices) and `truth.json`
/// into `dir`, calling `progress(k)` after each slice.
pub fn write_series(
    spec: &PhantomSpec,
    dir: &Path,
    progress: &mut dyn FnMut(usize),
) -> Result<TubeTruth> {
    let truth = TubeTruth::new(spec);
    write_series_of(spec, &truth, dir, progress)?;
    Ok(truth)
}

/// Writes the series folder and `truth.json` of a given tube (see
/// [`TubeTruth::from_path`]) in the volume of `spec`.
pub fn write_series_of(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    dir: &Path,
    progress: &mut dyn FnMut(usize),
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let toml = series_toml(spec);
    let p = dir.join("series.toml");
    std::fs::write(&p, toml).map_err(|e| Error::io(&p, e))?;
    let mut vals = Vec::new();
    let mut bytes = Vec::with_capacity(spec.width * spec.height * 2);
    for k in 0..spec.slices {
        render_slice(spec, truth, k, &mut vals);
        encode(spec, &vals, &mut bytes);
        let tmp = dir.join(format!("{}.tmp", slice_name(k)));
        let fin = dir.join(slice_name(k));
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        f.write_all(&bytes).map_err(|e| Error::io(&tmp, e))?;
        drop(f);
        std::fs::rename(&tmp, &fin).map_err(|e| Error::io(&fin, e))?;
        progress(k);
    }
    write_truth(spec, truth, dir, &crate::core::frame::WorldFrame::voxel())
}

/// Writes `DIR/truth.json`: the phantom's dense analytic truth, its points
/// mapped into `frame` (the frame the phantom's series is written in).
pub fn write_truth(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    dir: &Path,
    frame: &crate::core::frame::WorldFrame,
) -> Result<()> {
    let (s0, s1) = truth.inside_s_mm;
    let mut centerline = Vec::new();
    let mut radius = Vec::new();
    let mut semi_axes = Vec::new();
    for t in truth
        .samples
        .iter()
        .filter(|t| t.s_mm >= s0 && t.s_mm <= s1)
        .step_by(10)
    {
        centerline.push(frame.point(t.pos).to_array());
        radius.push((t.a_mm * t.b_mm).sqrt());
        semi_axes.push([t.a_mm, t.b_mm]);
    }
    let nw = truth.narrowest();
    let file = TruthFile {
        spec,
        frame: &frame.name,
        centerline,
        radius,
        semi_axes,
        narrowest: Narrowest {
            point: frame.point(truth.samples[nw].pos).to_array(),
            area_mm2: truth.area_at(nw),
        },
    };
    let p = dir.join("truth.json");
    let text =
        serde_json::to_string_pretty(&file).map_err(|e| Error::bad_file(&p, e.to_string()))?;
    std::fs::write(&p, text).map_err(|e| Error::io(&p, e))?;
    Ok(())
}

/// Checks that a rotation is orthonormal (and, if `right_handed`, proper).
pub(crate) fn check_rotation(r: &glam::DMat3, right_handed: bool) -> Result<()> {
    let cols = [r.x_axis, r.y_axis, r.z_axis];
    let unit = cols.iter().all(|c| (c.length() - 1.0).abs() < 1e-9);
    let orth = (0..3).all(|a| (a + 1..3).all(|b| cols[a].dot(cols[b]).abs() < 1e-9));
    if !(unit && orth && cols.iter().all(|c| c.is_finite())) {
        return Err(Error::Config(format!(
            "phantom frame rotation {r:?} is not orthonormal"
        )));
    }
    if right_handed && r.determinant() < 0.0 {
        return Err(Error::Config(
            "phantom frame rotation must be right-handed for DICOM (slice normal = row × column)"
                .into(),
        ));
    }
    Ok(())
}

/// Fixtures of the writers' tests (DICOM, NIfTI): one small phantom and
/// one origin, so that each reader test reads the same study.
#[cfg(test)]
pub(crate) mod fixtures {
    use super::*;

    /// A non-zero origin with fractional millimetres, mm.
    pub const ORIGIN_MM: [f64; 3] = [-120.3, 85.25, -402.5];

    /// The straight preset on a small `width` × `height` × 30 grid.
    pub fn small_spec(width: usize, height: usize, dtype: Dtype) -> PhantomSpec {
        let mut spec = PhantomSpec::new(Preset::Straight);
        spec.width = width;
        spec.height = height;
        spec.slices = 30;
        spec.dtype = dtype;
        spec
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_distance_is_exact_on_axes_and_circles() {
        assert!((ellipse_signed_distance(5.0, 0.0, 4.0, 2.0) - 1.0).abs() < 1e-9);
        assert!((ellipse_signed_distance(0.0, 1.0, 4.0, 2.0) + 1.0).abs() < 1e-9);
        assert!((ellipse_signed_distance(3.0, 4.0, 2.0, 2.0) - 3.0).abs() < 1e-12);
        // a point on the ellipse
        let t: f64 = 0.7;
        assert!(ellipse_signed_distance(4.0 * t.cos(), 2.0 * t.sin(), 4.0, 2.0).abs() < 1e-9);
    }

    #[test]
    fn every_preset_crosses_the_volume() {
        for p in Preset::ALL {
            let spec = PhantomSpec::new(p);
            let t = TubeTruth::new(&spec);
            let (s0, s1) = t.inside_s_mm;
            assert!(s1 - s0 > 40.0, "{p:?}: only {} mm inside", s1 - s0);
        }
    }
}
