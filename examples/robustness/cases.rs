//! The robustness cases: tube geometries built from path helpers, each
//! voxelised over every spacing × dtype, plus the urethra preset with noise
//! and the two-tube cases.

use glam::{DQuat, DVec3};
use lumenmesh::Dtype;
use lumenmesh::phantom::{
    COARSE_SPACING_MM as COARSE, FINE_SPACING_MM as FINE, MID_SPACING_MM as MID,
};
use lumenmesh::phantom::{PhantomSpec, Preset, TubeTruth};

/// Path sample distance, mm.
const DS: f64 = 0.05;

/// One robustness case.
pub(crate) struct Case {
    pub(crate) name: String,
    pub(crate) spec: PhantomSpec,
    /// The tube evaluate() compares against (the main tube).
    pub(crate) truth: TubeTruth,
    /// What is voxelised, when it is more than `truth` (case 10).
    pub(crate) render: Option<TubeTruth>,
    /// Check the narrowest-ring bound (≤ 2 mm) too.
    pub(crate) narrowing: bool,
}

/// A volume of about 60 × 60 × 90 mm.
fn spec(sp: [f64; 3], dtype: Dtype) -> PhantomSpec {
    PhantomSpec::sized(Preset::Straight, sp, dtype, [60.0, 60.0, 90.0])
}

/// The slice-plane centre, off the voxel grid on purpose (as the presets).
fn centre(spec: &PhantomSpec) -> (f64, f64) {
    let e = spec.extent_mm();
    (
        0.5 * e.x + 0.37 * spec.spacing_mm[0],
        0.5 * e.y - 0.21 * spec.spacing_mm[1],
    )
}
/// Whether `p` lies in the volume of `spec` grown by `m` mm.
fn in_box(spec: &PhantomSpec, p: DVec3, m: f64) -> bool {
    let e = spec.extent_mm();
    p.x >= -m && p.y >= -m && p.z >= -m && p.x <= e.x + m && p.y <= e.y + m && p.z <= e.z + m
}

/// The infinite line through `p0` along `dir`, clipped to the volume grown
/// by `m` mm.
fn line(spec: &PhantomSpec, p0: DVec3, dir: DVec3, m: f64) -> Vec<DVec3> {
    let d = dir.normalize();
    let n = (400.0 / DS) as i64;
    (-n..=n)
        .map(|k| p0 + d * (k as f64 * DS))
        .filter(|p| in_box(spec, *p, m))
        .collect()
}

/// A segment from `a` to `b`, samples DS apart (both ends kept).
fn segment(a: DVec3, b: DVec3) -> Vec<DVec3> {
    let n = ((b - a).length() / DS).round().max(1.0) as usize;
    (0..=n).map(|k| a.lerp(b, k as f64 / n as f64)).collect()
}

/// A planar path: from `start` along `dir`, turning about `axis` at the
/// rate `turn(s)` (rad/mm), until it leaves the volume grown by `m`.
fn turtle(
    spec: &PhantomSpec,
    start: DVec3,
    dir: DVec3,
    axis: DVec3,
    m: f64,
    turn: &dyn Fn(f64) -> f64,
) -> Vec<DVec3> {
    let mut pts = Vec::new();
    let (mut p, mut d, mut s) = (start, dir.normalize(), 0.0);
    while s < 1000.0 && in_box(spec, p, m) {
        pts.push(p);
        d = (DQuat::from_axis_angle(axis, turn(s) * DS) * d).normalize();
        p += d * DS;
        s += DS;
    }
    pts
}

/// Arc length of every sample.
fn arc(pts: &[DVec3]) -> Vec<f64> {
    let mut s = vec![0.0; pts.len()];
    for i in 1..pts.len() {
        s[i] = s[i - 1] + (pts[i] - pts[i - 1]).length();
    }
    s
}
/// The smooth 0 → 1 step 3x² − 2x³ over x in [0, 1], clamped outside.
fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Radius of a tube of radius `r`, length `len`, with hemispherical caps.
fn capped(s: f64, len: f64, r: f64) -> f64 {
    let d = s.min(len - s);
    if d >= r {
        r
    } else {
        (r * r - (r - d).powi(2)).max(0.0).sqrt().max(0.05)
    }
}
/// A circular section of radius `r` at every sample of `pts`.
fn circ(pts: &[DVec3], r: f64) -> Vec<(f64, f64)> {
    vec![(r, r); pts.len()]
}
/// The name tag of a spec's spacing: fine, mid, coarse (or other).
fn sp_tag(spec: &PhantomSpec) -> &'static str {
    match spec.spacing_mm {
        FINE => "fine",
        MID => "mid",
        COARSE => "coarse",
        _ => "other",
    }
}

/// A tube geometry in the volume of a spec: path samples and semi-axes.
type Geometry = Box<dyn Fn(&PhantomSpec) -> (Vec<DVec3>, Vec<(f64, f64)>)>;

/// Every (spacing, dtype) combination.
const COMBOS: [([f64; 3], Dtype); 6] = [
    (FINE, Dtype::U8),
    (FINE, Dtype::I16),
    (MID, Dtype::U8),
    (MID, Dtype::I16),
    (COARSE, Dtype::U8),
    (COARSE, Dtype::I16),
];

/// A straight tube of radius `r` through (cx + dx, cy, zc) along `dir`; zc
/// is `dz_frac` of a slice spacing above the slice nearest mid-depth (0: on
/// a slice, 0.5: midway between two).
fn straight(r: f64, dx: f64, dz_frac: f64, dir: DVec3) -> Geometry {
    Box::new(move |s: &PhantomSpec| {
        let (cx, cy) = centre(s);
        let sz = s.spacing_mm[2];
        let zc = ((0.5 * s.extent_mm().z / sz).round() + dz_frac) * sz;
        let pts = line(s, DVec3::new(cx + dx, cy, zc), dir, r + 5.0);
        let rr = circ(&pts, r);
        (pts, rr)
    })
}

/// Along z to z = `lead` mm, then an arc about y of radius `rb` through
/// `ang_deg`, then straight; semi-axes `ab`, starting at x = cx + `dx`.
fn bend(dx: f64, lead: f64, rb: f64, ang_deg: f64, ab: (f64, f64)) -> Geometry {
    Box::new(move |s: &PhantomSpec| {
        let (cx, cy) = centre(s);
        let m = ab.0.max(ab.1) + 5.0;
        let l0 = m + lead;
        let a = ang_deg.to_radians() * rb;
        let pts = turtle(
            s,
            DVec3::new(cx + dx, cy, -m),
            DVec3::Z,
            DVec3::Y,
            m,
            &|t| {
                if (l0..l0 + a).contains(&t) {
                    1.0 / rb
                } else {
                    0.0
                }
            },
        );
        let rr = vec![ab; pts.len()];
        (pts, rr)
    })
}

/// Every case of the brief: the geometries over spacings × dtypes, then the
/// urethra preset with noise (9) and the two-tube cases (10).
pub(crate) fn cases() -> Vec<Case> {
    let mut geoms: Vec<(String, bool, Geometry)> = Vec::new();
    path_geometries(&mut geoms);
    shaped_geometries(&mut geoms);

    let mut out = Vec::new();
    for (name, narrowing, g) in &geoms {
        for (sp, dt) in COMBOS {
            let s = spec(sp, dt);
            let (pts, radii) = g(&s);
            assert_eq!(pts.len(), radii.len());
            let truth = TubeTruth::from_path(&s, &pts, &radii);
            out.push(Case {
                name: format!("{name}:{}:{dt:?}", sp_tag(&s)),
                spec: s,
                truth,
                render: None,
                narrowing: *narrowing,
            });
        }
    }

    urethra_noise_cases(&mut out);
    two_tube_cases(&mut out);
    out
}

/// Cases 1–5: straight tubes (along z, parallel to the slices), an S-bend,
/// a helix and a closed tube; (name, narrowing bound, geometry).
fn path_geometries(geoms: &mut Vec<(String, bool, Geometry)>) {
    // 1. straight along z, r = 2.5 (the bound's smallest) and r = 6.
    geoms.push((
        "1-straight-r2.5".into(),
        false,
        straight(2.5, 0.0, 0.0, DVec3::Z),
    ));
    geoms.push((
        "1-straight-r1.5".into(),
        false,
        straight(1.5, 0.0, 0.0, DVec3::Z),
    ));
    geoms.push((
        "1-straight-r6".into(),
        false,
        straight(6.0, 0.0, 0.0, DVec3::Z),
    ));

    // 2. parallel to the slices: along x at constant z (centre 0.3·sz off a
    //    slice; controls on a slice and midway), and the in-plane diagonal.
    for (tag, dz) in [("0.3sz", 0.3), ("on-slice", 0.0), ("midway", 0.5)] {
        geoms.push((
            format!("2-along-x-{tag}"),
            false,
            straight(3.0, 0.0, dz, DVec3::X),
        ));
    }
    geoms.push((
        "2-diagonal".into(),
        false,
        straight(3.0, 0.0, 0.3, DVec3::new(1.0, 1.0, 0.0)),
    ));

    // 3. S-shape up z: two opposite 60° bends of radius 15 mm.
    geoms.push((
        "3-s-bend".into(),
        false,
        Box::new(|s: &PhantomSpec| {
            let (cx, cy) = centre(s);
            let (m, rb, ang) = (8.0, 15.0, 60f64.to_radians());
            let lead = m + 25.0;
            let a = ang * rb;
            let x0 = cx - rb * (1.0 - ang.cos());
            let pts = turtle(s, DVec3::new(x0, cy, -m), DVec3::Z, DVec3::Y, m, &|t| {
                if (lead..lead + a).contains(&t) {
                    1.0 / rb
                } else if (lead + a..lead + 2.0 * a).contains(&t) {
                    -1.0 / rb
                } else {
                    0.0
                }
            });
            let rr = circ(&pts, 3.0);
            (pts, rr)
        }),
    ));

    // 4. helix about the z axis: radius 10 mm, pitch 30 mm.
    geoms.push((
        "4-helix".into(),
        false,
        Box::new(|s: &PhantomSpec| {
            let (cx, cy) = centre(s);
            let (hr, c, m) = (10.0, 30.0 / std::f64::consts::TAU, 8.0);
            let dt = DS / (hr * hr + c * c).sqrt();
            let e = s.extent_mm();
            let mut pts = Vec::new();
            let mut t = -m / c;
            while c * t <= e.z + m {
                pts.push(DVec3::new(cx + hr * t.cos(), cy + hr * t.sin(), c * t));
                t += dt;
            }
            let rr = circ(&pts, 3.0);
            (pts, rr)
        }),
    ));

    // 5. closed tube inside the volume: z = 20 … 70 mm, hemispherical ends.
    geoms.push((
        "5-closed-ends".into(),
        false,
        Box::new(|s: &PhantomSpec| {
            let (cx, cy) = centre(s);
            let pts = segment(DVec3::new(cx, cy, 20.0), DVec3::new(cx, cy, 70.0));
            let sa = arc(&pts);
            let len = *sa.last().unwrap();
            let rr = sa
                .iter()
                .map(|&x| (capped(x, len, 3.0), capped(x, len, 3.0)))
                .collect();
            (pts, rr)
        }),
    ));
}

/// Cases 6–8: stenoses, tubes by the border and elliptic sections; (name,
/// narrowing bound, geometry).
fn shaped_geometries(geoms: &mut Vec<(String, bool, Geometry)>) {
    // 6. stenosis to 40 % (over ±8 mm) with a 60° bend of radius 10 mm
    //    centred on it; and the same stenosis without the bend (control).
    for (name, ang_deg) in [("6-stenosis-bend60", 60.0), ("6-stenosis-nobend", 0.0)] {
        geoms.push((
            name.into(),
            true,
            Box::new(move |s: &PhantomSpec| {
                let (cx, cy) = centre(s);
                let (m, rb) = (8.0, 10.0);
                let mid = m + 40.0;
                let a = f64::to_radians(ang_deg) * rb;
                let dx = if ang_deg > 0.0 { -15.0 } else { 0.0 };
                let pts = turtle(
                    s,
                    DVec3::new(cx + dx, cy, -m),
                    DVec3::Z,
                    DVec3::Y,
                    m,
                    &|t| {
                        if (mid - 0.5 * a..mid + 0.5 * a).contains(&t) {
                            1.0 / rb
                        } else {
                            0.0
                        }
                    },
                );
                let rr = arc(&pts)
                    .iter()
                    .map(|&x| {
                        let f = 1.0 - 0.6 * (1.0 - smoothstep(((x - mid) / 8.0).abs()));
                        (3.0 * f, 3.0 * f)
                    })
                    .collect();
                (pts, rr)
            }),
        ));
    }

    // 7. close to the border: the wall 0.5 mm / 0.2 mm from x = 0.
    for gap in [0.5, 0.2] {
        geoms.push((
            format!("7-border-gap{gap}"),
            false,
            Box::new(move |s: &PhantomSpec| {
                let (_, cy) = centre(s);
                let zc = 0.5 * s.extent_mm().z;
                let pts = line(s, DVec3::new(3.0 + gap, cy, zc), DVec3::Z, 8.0);
                let rr = circ(&pts, 3.0);
                (pts, rr)
            }),
        ));
    }

    // 8. elliptic section b/a = 0.3 (equivalent radius 3), straight along z,
    //    and curved (along z to z = 25, a 75° arc of radius 20 mm) with the
    //    major axis in the bend plane or across it.
    let (ea, eb) = (3.0 / 0.3f64.sqrt(), 3.0 * 0.3f64.sqrt());
    geoms.push((
        "8-ellipse-straight".into(),
        false,
        Box::new(move |s: &PhantomSpec| {
            let (cx, cy) = centre(s);
            let zc = 0.5 * s.extent_mm().z;
            let pts = line(s, DVec3::new(cx, cy, zc), DVec3::Z, 10.0);
            let rr = vec![(ea, eb); pts.len()];
            (pts, rr)
        }),
    ));
    geoms.push((
        "8-ellipse-curved-inplane".into(),
        false,
        bend(-20.0, 25.0, 20.0, 75.0, (ea, eb)),
    ));
    geoms.push((
        "8-ellipse-curved-across".into(),
        false,
        bend(-20.0, 25.0, 20.0, 75.0, (eb, ea)),
    ));
    // control: the same bend with a circular section
    geoms.push((
        "8-circle-curved-control".into(),
        false,
        bend(-20.0, 25.0, 20.0, 75.0, (3.0, 3.0)),
    ));
}

/// Case 9: the urethra preset with boundary noise (masks) or CT noise (CT).
fn urethra_noise_cases(out: &mut Vec<Case>) {
    // 9. the urethra preset with strong boundary noise (masks), and with CT
    //    noise 60 HU (CT).
    for (sp, dt) in COMBOS {
        let mut s = spec(sp, dt);
        s.preset = Preset::Urethra;
        let tag = if dt == Dtype::U8 {
            s.boundary_noise_mm = 0.5;
            "9-urethra-wall0.5"
        } else {
            s.noise_hu = 60.0;
            "9-urethra-hu60"
        };
        let truth = TubeTruth::new(&s);
        out.push(Case {
            name: format!("{tag}:{}:{dt:?}", sp_tag(&s)),
            spec: s,
            truth,
            render: None,
            narrowing: true,
        });
    }
}

/// Case 10: the main tube with a second, shorter tube beside it, and the
/// main tube alone as the control.
fn two_tube_cases(out: &mut Vec<Case>) {
    // 10. the main tube plus a shorter, disconnected parallel one 8 mm away
    //     (both r = 3: 2 mm of tissue between the walls). The truth is the
    //     main tube; the second is only voxelised. Control: the main alone.
    for main in ["straight", "urethra"] {
        for (sp, dt) in COMBOS {
            let mut s = spec(sp, dt);
            let (cx, cy) = centre(&s);
            let (truth, second) = if main == "straight" {
                let zc = 0.5 * s.extent_mm().z;
                let pts = line(&s, DVec3::new(cx - 4.0, cy, zc), DVec3::Z, 8.0);
                let t = TubeTruth::from_path(&s, &pts, &circ(&pts, 3.0));
                let p2 = segment(
                    DVec3::new(cx + 4.0, cy, 25.0),
                    DVec3::new(cx + 4.0, cy, 65.0),
                );
                (t, p2)
            } else {
                s.preset = Preset::Urethra;
                let t = TubeTruth::new(&s);
                // beside the urethra's straight lead, in +x
                let (x, y) = (t.samples[0].pos.x + 8.0, t.samples[0].pos.y);
                let p2 = segment(DVec3::new(x, y, 8.0), DVec3::new(x, y, 40.0));
                (t, p2)
            };
            let sa = arc(&second);
            let len = *sa.last().unwrap();
            let r2: Vec<_> = sa
                .iter()
                .map(|&x| (capped(x, len, 3.0), capped(x, len, 3.0)))
                .collect();
            let t2 = TubeTruth::from_path(&s, &second, &r2);
            let mut samples = truth.samples.clone();
            samples.extend_from_slice(&t2.samples);
            let render = TubeTruth {
                samples,
                bright: truth.bright,
                pelvis: None,
                inside_s_mm: truth.inside_s_mm,
                sectionable_s_mm: truth.sectionable_s_mm,
            };
            // control: the main tube alone
            out.push(Case {
                name: format!("10-control-{main}-alone:{}:{dt:?}", sp_tag(&s)),
                spec: s.clone(),
                truth: truth.clone(),
                render: None,
                narrowing: main == "urethra",
            });
            out.push(Case {
                name: format!("10-two-tubes-{main}:{}:{dt:?}", sp_tag(&s)),
                spec: s,
                truth,
                render: Some(render),
                narrowing: main == "urethra",
            });
        }
    }
}
