//! A phantom's analytic truth: the tube's centreline, traced from the
//! preset's path, and its section (semi-axes) at every point of it.

use glam::DVec3;

use crate::intake::decode::Dtype;
use crate::method::snake;
use crate::phantom::pelvis::Pelvis;
use crate::phantom::{COLLAPSE_TAPER_MM, PhantomSpec, Preset};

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
    /// The pelvis preset's anatomy around the tube (bones, bladder).
    pub pelvis: Option<Pelvis>,
    /// Arc-length range of the centerline inside the volume, mm (for the
    /// pelvis preset: from the bladder neck).
    pub inside_s_mm: (f64, f64),
    /// Arc-length range over which the whole true cross-section lies within
    /// the span of the voxel centres (where a perpendicular section can
    /// exist at all, with a sample beyond its wall on every side), mm. A
    /// wall is only seen between two voxel centres: where the lumen reaches
    /// past the outermost centre, in the half voxel before the volume's
    /// face, no sample shows it closing there.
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

/// How far the pelvis preset's tube starts inside the bladder, above its
/// neck, mm (so that the two are one lumen).
const PELVIS_TUBE_IN_BLADDER_MM: f64 = 4.0;

/// The pelvis preset's bladder neck: 30 % down the volume, near the slice
/// plane's centre `(cx, cy)`, moved by up to ±8 mm in x and y with the
/// spec's seed (studies are framed on the urethra, never exactly).
fn pelvis_neck_mm(spec: &PhantomSpec, cx: f64, cy: f64) -> DVec3 {
    let h = spec.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let unit = |shift: u32| ((h >> shift) & 0xFFFF) as f64 / 65535.0 * 2.0 - 1.0;
    DVec3::new(
        cx + 8.0 * unit(0),
        cy + 8.0 * unit(16),
        0.3 * spec.extent_mm().z,
    )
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
        Preset::Pelvis => {
            // from inside the bladder, through its neck, down z; bending
            // forward (towards −y) below the pubis
            let neck = pelvis_neck_mm(spec, cx, cy);
            let bend_r = (0.3 * e.z).max(4.0 * r);
            let arc = 65f64.to_radians() * bend_r;
            PathPlan {
                start: neck - DVec3::Z * PELVIS_TUBE_IN_BLADDER_MM,
                dir: DVec3::Z,
                turn_axis: DVec3::X,
                turn: bend(PELVIS_TUBE_IN_BLADDER_MM + 0.3 * e.z, arc, bend_r),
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
                Preset::Pelvis => {
                    // prostatic narrowing to 55 % 12 mm below the neck
                    let mid = PELVIS_TUBE_IN_BLADDER_MM + 12.0;
                    let x = ((s - mid) / 7.0).abs();
                    let f = 1.0 - 0.45 * (1.0 - smoothstep(x));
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
        let mut truth = Self::from_path(spec, &pts, &radii);
        if spec.preset == Preset::Pelvis {
            truth.pelvis = Some(Pelvis::around(e, pelvis_neck_mm(spec, cx, cy)));
            truth.bright = None;
            // the urethra is the tube from the bladder neck on
            let neck = truth.neck_s_mm();
            truth.inside_s_mm.0 = truth.inside_s_mm.0.max(neck);
            truth.sectionable_s_mm.0 = truth.sectionable_s_mm.0.max(neck);
        }
        truth
    }

    /// Arc length of the tube's start inside the bladder, before the
    /// bladder neck (0 but for the pelvis preset), mm.
    pub fn neck_s_mm(&self) -> f64 {
        if self.pelvis.is_some() {
            PELVIS_TUBE_IN_BLADDER_MM
        } else {
            0.0
        }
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
        let in_centres = |q: DVec3| {
            let v = q / spec.spacing();
            v.x >= 0.0
                && v.y >= 0.0
                && v.z >= 0.0
                && v.x <= (spec.width - 1) as f64
                && v.y <= (spec.height - 1) as f64
                && v.z <= (spec.slices - 1) as f64
        };
        let whole = |t: &TubeSample| {
            (0..32).all(|k| {
                let a = std::f64::consts::TAU * k as f64 / 32.0;
                in_centres(t.pos + t.n1 * (t.a_mm * a.cos()) + t.n2 * (t.b_mm * a.sin()))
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
            pelvis: None,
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
