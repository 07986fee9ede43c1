//! Robustness of the method on tube shapes the presets do not cover: custom
//! phantoms built with `TubeTruth::from_path`, meshed by the batch pipeline
//! and checked against their analytic truth and the bounds.
//!
//! `cargo run --release --example robustness [FILTER] [OUT_DIR]`
//!
//! One table line per case (the figures of `evaluate`, or the error), then,
//! for every case that misses a bound, where along the tube it goes wrong
//! (worst rings: arc length s, centre error, area vs true area, plane angle,
//! worst wall distance; discarded sections; coverage; where the tracker ran
//! and `result.ended`, why it stopped). After the table: the stop reasons
//! over all cases, and every case whose rings stop short of the part of the
//! tube whose sections fit in the volume. `FILTER` keeps only
//! the cases whose name contains it; `ROBUST_RINGS=1` also prints every
//! ring of every failing case; `ROBUST_ALL=1` prints the details of passing
//! cases too; `ROBUST_FIELD=1` adds the smoothed lumen field (a
//! `SliceWindow` fed every membership slice) across the wall at mid-tube; `ROBUST_RAMP=W` overrides `input.ramp_width` (diagnostic);
//! `ROBUST_THREADS` (default 2) cases run at once, each in its own process
//! (this program with `ROBUST_CHILD=<case>`), stopped after
//! `ROBUST_TIMEOUT` s (default 20; a stopped case is reported from the rings
//! it had emitted). `ROBUST_CHILD=<case> ROBUST_REPLAY=1` replays one case
//! with the slice window and `Tracker` alone (what a case without a mesh
//! also gets), `ROBUST_TRACE=1` printing the tracker's state after each
//! slice.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use glam::{DQuat, DVec3};
use lumenmesh::Config;
use lumenmesh::Dtype;
use lumenmesh::LumenField;
use lumenmesh::MeshResult;
use lumenmesh::SliceWindow;
use lumenmesh::line_angle_deg;
use lumenmesh::phantom::evaluate::{Accuracy, evaluate};
use lumenmesh::phantom::{
    PhantomSpec, Preset, TubeTruth, ellipse_signed_distance, write_series_of,
};
use lumenmesh::pipeline::run_batch;
use lumenmesh::{Output, Tracker};

/// Path sample distance, mm.
const DS: f64 = 0.05;
use lumenmesh::phantom::evaluate::bounds_text;
use lumenmesh::phantom::{
    COARSE_SPACING_MM as COARSE, FINE_SPACING_MM as FINE, MID_SPACING_MM as MID,
};

/// One robustness case.
struct Case {
    name: String,
    spec: PhantomSpec,
    /// The tube evaluate() compares against (the main tube).
    truth: TubeTruth,
    /// What is voxelised, when it is more than `truth` (case 10).
    render: Option<TubeTruth>,
    /// Check the narrowest-ring bound (≤ 2 mm) too.
    narrowing: bool,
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

fn circ(pts: &[DVec3], r: f64) -> Vec<(f64, f64)> {
    vec![(r, r); pts.len()]
}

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

/// Every case of the brief, each over spacings × dtypes.
fn cases() -> Vec<Case> {
    let mut geoms: Vec<(String, bool, Geometry)> = Vec::new();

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
    out
}

fn header() -> String {
    format!(
        "{:<40} {:>5} {:>4} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>5} {:>5} {:>5} {:>3} {:>4} {:>5}  fails",
        "case",
        "rings",
        "disc",
        "c_mean",
        "c_max",
        "w_mean",
        "w_p99",
        "a_med",
        "a_max",
        "ang50",
        "angmx",
        "cover",
        "csec",
        "narr",
        "x",
        "inw",
        "twist"
    )
}

fn row(name: &str, a: &Accuracy, narrowing: bool) -> String {
    let f = a.missed_bounds(narrowing);
    format!(
        "{:<40} {:>5} {:>4} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>5.2} {:>5.2} {:>5.3} {:>5.3} {:>5} {:>3} {:>4} {:>5.3}  {}",
        name,
        a.rings,
        a.discarded,
        a.center_mean_mm,
        a.center_max_mm,
        a.wall_mean_mm,
        a.wall_p99_mm,
        a.area_median_rel,
        a.area_max_rel,
        a.angle_median_deg,
        a.angle_max_deg,
        a.coverage,
        a.coverage_sectionable,
        if narrowing {
            format!("{:.2}", a.narrowest_offset_mm)
        } else {
            "-".into()
        },
        a.crossings,
        a.inward_quads,
        a.twist_ratio,
        if f.is_empty() {
            "ok".to_string()
        } else {
            f.join(",")
        }
    )
}

/// Per-ring figures as evaluate() computes them.
struct RingRow {
    index: usize,
    s: f64,
    evaluated: bool,
    c_err: f64,
    area: f64,
    true_area: f64,
    rel: f64,
    angle: f64,
    wall_max: f64,
    /// Signed (negative: inside the true lumen) distance of the worst node
    /// and its radial direction, world.
    wall_signed: f64,
    wall_dir: DVec3,
    inward: usize,
    /// Ring centre minus the true centre, world mm.
    offset: DVec3,
}

fn ring_rows(result: &MeshResult, truth: &TubeTruth) -> Vec<RingRow> {
    let (s0, s1) = truth.inside_s_mm;
    let n = result.mesh.nodes_per_ring;
    let mut inward = vec![0usize; result.rings.len()];
    let mesh = &result.mesh;
    for (qi, q) in mesh.quads.iter().enumerate() {
        let c: DVec3 = q.iter().map(|&k| mesh.vertices[k as usize]).sum::<DVec3>() / 4.0;
        let t = truth.samples[truth.nearest_index(c)];
        let radial = (c - t.pos) - t.tangent * (c - t.pos).dot(t.tangent);
        if mesh.quad_normal(q).dot(radial) <= 0.0 {
            // quad band qi / n joins rings (qi / n) and (qi / n + 1)
            inward[qi / n.max(1) + 1] += 1;
        }
    }
    result
        .rings
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let i = truth.nearest_index(r.center);
            let t = truth.samples[i];
            let l = truth.local_at(r.center, i);
            let true_area = truth.area_at(i);
            // the node farthest from the true wall: signed distance, direction
            let (wall_signed, wall_dir) = r
                .nodes
                .iter()
                .map(|v| {
                    let l = truth.local(*v);
                    let d = ellipse_signed_distance(l.u, l.v, l.sample.a_mm, l.sample.b_mm);
                    let radial = (l.sample.n1 * l.u + l.sample.n2 * l.v).normalize_or_zero();
                    (d, radial)
                })
                .fold((0.0f64, DVec3::ZERO), |acc, x| {
                    if x.0.abs() > acc.0.abs() { x } else { acc }
                });
            let wall_max = wall_signed.abs();
            RingRow {
                index: r.index,
                s: t.s_mm,
                evaluated: t.s_mm >= s0 + 2.0 && t.s_mm <= s1 - 2.0,
                c_err: (l.u * l.u + l.v * l.v).sqrt(),
                area: r.area_mm2,
                true_area,
                rel: (r.area_mm2 - true_area) / true_area,
                angle: line_angle_deg(r.plane.normal, t.tangent),
                wall_max,
                wall_signed,
                wall_dir,
                inward: inward[k],
                offset: r.center - t.pos - t.tangent * (r.center - t.pos).dot(t.tangent),
            }
        })
        .collect()
}

fn ring_line(r: &RingRow) -> String {
    format!(
        "    ring {:3} s {:6.1}{} c_err {:.3} ({:+.2},{:+.2},{:+.2}) area {:6.2} true {:6.2} ({:+.1}%) ang {:5.2} wall_max {:+.3} at ({:+.1},{:+.1},{:+.1}){}",
        r.index,
        r.s,
        if r.evaluated { " " } else { "*" },
        r.c_err,
        r.offset.x,
        r.offset.y,
        r.offset.z,
        r.area,
        r.true_area,
        100.0 * r.rel,
        r.angle,
        r.wall_signed,
        r.wall_dir.x,
        r.wall_dir.y,
        r.wall_dir.z,
        if r.inward > 0 {
            format!(" inward {}", r.inward)
        } else {
            String::new()
        }
    )
}

/// Where the tracking ran and why it stopped: the first and last centerline
/// nodes and the ring range (truth arc length s) against the part of the
/// tube whose sections fit in the volume, and `result.ended`. The flag is
/// set when the rings stop more than 2 mm short of that range at either end.
fn tracking(c: &Case, result: &MeshResult) -> (String, bool) {
    let truth = &c.truth;
    let s_of = |p: DVec3| truth.samples[truth.nearest_index(p)].s_mm;
    let (q0, q1) = truth.sectionable_s_mm;
    let cl = &result.centerline;
    let (n0, n1) = match (cl.first(), cl.last()) {
        (Some(a), Some(b)) => (s_of(*a), s_of(*b)),
        _ => (f64::NAN, f64::NAN),
    };
    let (r0, r1) = result
        .rings
        .iter()
        .map(|r| s_of(r.center))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
            (lo.min(s), hi.max(s))
        });
    // the tube runs either way along the truth: gaps to the nearer ends
    let (lo, hi) = (r0.min(r1), r0.max(r1));
    let (g0, g1) = ((lo - q0).max(0.0), (q1 - hi).max(0.0));
    let short = !(g0 <= 2.0 && g1 <= 2.0);
    // how far the tracker started from the true axis (another structure?)
    let off0 = cl.first().map_or(f64::NAN, |p| axis_offset(truth, *p));
    let line = format!(
        "nodes {:4} s {:6.1} → {:6.1} (first node {:.1} mm off the axis)  rings s [{:6.1}, {:6.1}] of sectionable [{:6.1}, {:6.1}]  short {:5.1} / {:5.1} mm  ended: {}",
        cl.len(),
        n0,
        n1,
        off0,
        r0,
        r1,
        q0,
        q1,
        g0,
        g1,
        result.ended
    );
    (line, short)
}

/// Distance of a point from the true axis, in its nearest section, mm.
fn axis_offset(truth: &TubeTruth, p: DVec3) -> f64 {
    let l = truth.local(p);
    (l.u * l.u + l.v * l.v).sqrt()
}

/// What a case that was stopped at its time limit had emitted: the rings in
/// its `rings.jsonl` (centre s, distance from the true axis, area vs true,
/// plane angle), for the table, the details and the tracking summary.
fn timed_out(c: &Case, dir: &Path, secs: f64) -> CaseOut {
    let truth = &c.truth;
    let text = std::fs::read_to_string(dir.join("out").join("rings.jsonl")).unwrap_or_default();
    let mut rows: Vec<(usize, f64, f64, f64, f64, f64, DVec3)> = Vec::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let vec3 = |key: &str| {
            let a = v[key].as_array()?;
            Some(DVec3::new(
                a.first()?.as_f64()?,
                a.get(1)?.as_f64()?,
                a.get(2)?.as_f64()?,
            ))
        };
        let (Some(center), Some(normal), Some(area)) =
            (vec3("center"), vec3("normal"), v["area_mm2"].as_f64())
        else {
            continue;
        };
        let i = truth.nearest_index(center);
        let t = truth.samples[i];
        let ang = line_angle_deg(normal, t.tangent);
        let index = v["index"].as_u64().unwrap_or(0) as usize;
        rows.push((
            index,
            t.s_mm,
            axis_offset(truth, center),
            area,
            truth.area_at(i),
            ang,
            center,
        ));
    }
    let off = rows.iter().filter(|r| r.2 > 3.0).count();
    let (lo, hi) = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
            (lo.min(r.1), hi.max(r.1))
        });
    let (q0, q1) = truth.sectionable_s_mm;
    let row = format!(
        "{:<40} TIMEOUT: killed after {secs:.0} s, still tracking; {} rings emitted ({} centred > 3 mm off the true axis)",
        c.name,
        rows.len(),
        off
    );
    let mut d = format!(
        "  {}: timeout (killed after {secs:.0} s)\n    {} rings emitted before it, s [{lo:.1}, {hi:.1}] of sectionable [{q0:.1}, {q1:.1}]; {off} centred > 3 mm off the true axis\n",
        c.name,
        rows.len()
    );
    let n = rows.len();
    for (k, r) in rows.iter().enumerate() {
        if k < 4 || k + 4 >= n {
            let _ = writeln!(
                d,
                "    ring {:3} at ({:.1},{:.1},{:.1}) s {:6.1} off axis {:6.2} area {:7.2} true {:6.2} ang {:5.1}",
                r.0, r.6.x, r.6.y, r.6.z, r.1, r.2, r.3, r.4, r.5
            );
        } else if k == 4 {
            let _ = writeln!(d, "    …");
        }
    }
    let track = format!(
        "rings {n:4} s [{lo:6.1}, {hi:6.1}] of sectionable [{q0:6.1}, {q1:6.1}]  ended: (none: killed after {secs:.0} s, still tracking)"
    );
    (row, d, Some((track, true)))
}

/// Where along the tube a failing case goes wrong.
fn details(c: &Case, result: &MeshResult, a: &Accuracy, all_rings: bool) -> String {
    let truth = &c.truth;
    let mut o = String::new();
    let rows = ring_rows(result, truth);
    let fails = a.missed_bounds(c.narrowing);
    let (i0, i1) = truth.inside_s_mm;
    let (q0, q1) = truth.sectionable_s_mm;
    let (r0, r1) = (
        rows.iter().map(|r| r.s).fold(f64::INFINITY, f64::min),
        rows.iter().map(|r| r.s).fold(f64::NEG_INFINITY, f64::max),
    );
    let _ = writeln!(
        o,
        "  {}: fails {}\n    inside s [{i0:.1}, {i1:.1}]  sectionable [{q0:.1}, {q1:.1}]  rings cover s [{r0:.1}, {r1:.1}]  ({} rings, {} centerline nodes; '*' = not evaluated, within 2 mm of an end)",
        c.name,
        fails.join(","),
        rows.len(),
        result.centerline.len()
    );
    let (track, _) = tracking(c, result);
    let _ = writeln!(
        o,
        "    tracking: {}  ({} snake iterations, {} GVF boxes)",
        track, result.stats.snake_iterations, result.stats.gvf_boxes
    );
    if !result.discarded.is_empty() {
        let mut by: Vec<(String, Vec<f64>)> = Vec::new();
        for d in &result.discarded {
            let s = truth.samples[truth.nearest_index(d.center)].s_mm;
            match by.iter_mut().find(|(r, _)| *r == d.reason) {
                Some((_, v)) => v.push(s),
                None => by.push((d.reason.clone(), vec![s])),
            }
        }
        for (reason, ss) in by {
            let list: Vec<String> = ss.iter().take(12).map(|s| format!("{s:.1}")).collect();
            let _ = writeln!(
                o,
                "    discarded {} × \"{reason}\" at s {}{}",
                ss.len(),
                list.join(" "),
                if ss.len() > 12 { " …" } else { "" }
            );
        }
    }
    let mut worst = |label: &str, key: &dyn Fn(&RingRow) -> f64, only_eval: bool| {
        let mut v: Vec<&RingRow> = rows.iter().filter(|r| !only_eval || r.evaluated).collect();
        v.sort_by(|x, y| key(y).total_cmp(&key(x)));
        let _ = writeln!(o, "    worst by {label}:");
        for r in v.iter().take(4) {
            let _ = writeln!(o, "{}", ring_line(r));
        }
    };
    if fails.iter().any(|f| f.starts_with("c_")) {
        worst("centre error", &|r| r.c_err, true);
    }
    if fails.iter().any(|f| f.starts_with("a_")) {
        worst("relative area error", &|r| r.rel.abs(), true);
    }
    if fails.iter().any(|f| f.starts_with("ang")) {
        worst("plane angle", &|r| r.angle, true);
    }
    if fails.iter().any(|f| f.starts_with("w_")) {
        worst("worst wall distance", &|r| r.wall_max, false);
    }
    if fails.contains(&"inward") {
        let bad: Vec<String> = rows
            .iter()
            .filter(|r| r.inward > 0)
            .map(|r| {
                format!(
                    "{}→{} ({} quads, s {:.1})",
                    r.index - 1,
                    r.index,
                    r.inward,
                    r.s
                )
            })
            .collect();
        let _ = writeln!(o, "    inward quads between rings: {}", bad.join(", "));
    }
    if fails.contains(&"cross") {
        let mut bad = Vec::new();
        for w in result.rings.windows(2) {
            if lumenmesh::ring::check_crossing(&w[0].plane, &w[0].nodes, &w[1].plane, &w[1].nodes)
                .is_some()
            {
                bad.push(format!("{}→{}", w[0].index, w[1].index));
            }
        }
        let _ = writeln!(o, "    crossing ring pairs: {}", bad.join(", "));
    }
    if fails.contains(&"twist") {
        // per band: mean connecting edge over centre spacing
        let mut bands: Vec<(f64, usize, f64)> = result
            .rings
            .windows(2)
            .map(|w| {
                let e = w[0]
                    .nodes
                    .iter()
                    .zip(&w[1].nodes)
                    .map(|(p, q)| (*p - *q).length())
                    .sum::<f64>()
                    / w[0].nodes.len() as f64;
                let sp = (w[1].center - w[0].center).length();
                (e / sp, w[1].index, sp)
            })
            .collect();
        bands.sort_by(|x, y| (y.0 - 1.0).abs().total_cmp(&(x.0 - 1.0).abs()));
        let list: Vec<String> = bands
            .iter()
            .take(6)
            .map(|(r, i, sp)| format!("{}→{} {:.2} (spacing {:.2})", i - 1, i, r, sp))
            .collect();
        let _ = writeln!(o, "    worst bands edge/spacing: {}", list.join(", "));
    }
    // the centerline nodes at both ends: offset from the true axis, and the
    // angle of the chord to the next node vs the true tangent
    let cl = &result.centerline;
    if cl.len() >= 4 {
        let node = |k: usize| {
            let p = cl[k];
            let i = truth.nearest_index(p);
            let t = truth.samples[i];
            let q = p - t.pos;
            let off = q - t.tangent * q.dot(t.tangent);
            let nb = if k + 1 < cl.len() {
                cl[k + 1] - p
            } else {
                p - cl[k - 1]
            };
            let ang = line_angle_deg(nb.normalize(), t.tangent);
            format!(
                "s {:.1} off {:.2} ({:+.2},{:+.2},{:+.2}) chord {:.1}°",
                t.s_mm,
                off.length(),
                off.x,
                off.y,
                off.z,
                ang
            )
        };
        let n = cl.len();
        let first: Vec<String> = (0..4).map(node).collect();
        let last: Vec<String> = (n - 4..n).map(node).collect();
        let _ = writeln!(o, "    centerline start: {}", first.join(" | "));
        let _ = writeln!(o, "    centerline end:   {}", last.join(" | "));
    }
    if all_rings {
        for r in &rows {
            let _ = writeln!(o, "{}", ring_line(r));
        }
    }
    o
}

/// `ROBUST_FIELD=1`: the smoothed lumen field the method works on, sampled
/// across the wall of the middle truth sample along ±n1 and ±n2, beside the
/// truth and the nearest ring — whether a wall error is already in the field
/// or comes from the contour stage.
fn field_profile(c: &Case, series: &Path, result: &MeshResult) -> String {
    let cfg = config();
    let mut o = String::new();
    let info = match lumenmesh::SeriesInfo::open(series, &cfg.input) {
        Ok(i) => i,
        Err(e) => return format!("    field: {e}\n"),
    };
    // The field the tracker samples: every membership slice, decoded as
    // intake decodes it, pushed into a slice window that holds them all.
    let n = info.slices.unwrap_or_else(|| info.count_present());
    let mut field = SliceWindow::new(
        info.width,
        info.height,
        DVec3::from_array(info.spacing_mm),
        cfg.field.sigma_mm,
        n.max(cfg.stream.window_slices),
    );
    let mut membership = vec![0u8; info.width * info.height];
    for k in 0..n {
        if let Err(e) = info.read_slice(k, &mut membership) {
            return format!("    field: {e}\n");
        }
        field.push(&membership);
    }
    field.finish();
    // NaN: outside the volume (every slice is final after `finish`)
    let value = |p: DVec3| field.value(p).unwrap_or(f64::NAN);
    let (s0, s1) = c.truth.inside_s_mm;
    let mid = 0.5 * (s0 + s1);
    let i = c
        .truth
        .samples
        .iter()
        .position(|t| t.s_mm >= mid)
        .unwrap_or(0);
    let t = c.truth.samples[i];
    let ring = result.rings.iter().min_by(|a, b| {
        (a.center - t.pos)
            .length()
            .total_cmp(&(b.center - t.pos).length())
    });
    let _ = writeln!(
        o,
        "    field across the wall at s {:.1} (centre {:.2},{:.2},{:.2}); iso {}:",
        t.s_mm, t.pos.x, t.pos.y, t.pos.z, cfg.contour.iso_level
    );
    for (label, dir, r_true) in [
        ("+n1", t.n1, t.a_mm),
        ("-n1", -t.n1, t.a_mm),
        ("+n2", t.n2, t.b_mm),
        ("-n2", -t.n2, t.b_mm),
    ] {
        // field crossing of the iso level along the ray, and the ring's reach
        let mut cross = f64::NAN;
        let mut prev = value(t.pos);
        let mut d = 0.0;
        while d < r_true + 3.0 {
            d += 0.01;
            let v = value(t.pos + dir * d);
            if prev >= cfg.contour.iso_level && v < cfg.contour.iso_level {
                cross = d - 0.01 + 0.01 * (prev - cfg.contour.iso_level) / (prev - v);
                break;
            }
            prev = v;
        }
        let ring_r = ring.map_or(f64::NAN, |r| {
            r.nodes
                .iter()
                .map(|p| {
                    let q = *p - t.pos;
                    let radial = q - t.tangent * q.dot(t.tangent);
                    (radial.normalize_or_zero().dot(dir), radial.length())
                })
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .map_or(f64::NAN, |x| x.1)
        });
        let vals: Vec<String> = [-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0]
            .iter()
            .map(|off| format!("{:.2}", value(t.pos + dir * (r_true + off))))
            .collect();
        let _ = writeln!(
            o,
            "      {label} ({:+.2},{:+.2},{:+.2}): true wall {:.2}  field iso at {:.2}  ring node at {:.2}   field at wall{{-1,-.5,-.25,0,+.25,+.5,+1}} = {}",
            dir.x,
            dir.y,
            dir.z,
            r_true,
            cross,
            ring_r,
            vals.join(" ")
        );
    }
    o
}

/// The default configuration; `ROBUST_RAMP=W` overrides `input.ramp_width`
/// (a diagnostic: W = 270 HU, the phantoms' lumen–tissue contrast, keeps
/// membership equal to the partial-volume fraction).
fn config() -> Config {
    let mut c = Config::default();
    if let Some(w) = std::env::var("ROBUST_RAMP")
        .ok()
        .and_then(|w| w.parse().ok())
    {
        c.input.ramp_width = w;
    }
    c
}

/// One case's table row, its details (empty when it passes) and its
/// tracking line with the short-coverage flag (None on an error).
type CaseOut = (String, String, Option<(String, bool)>);

fn run_case(c: &Case, root: &Path, all_rings: bool) -> CaseOut {
    let dir = case_dir(root, c);
    let series = dir.join("series");
    let t0 = Instant::now();
    if let Err(e) = write_series_of(
        &c.spec,
        c.render.as_ref().unwrap_or(&c.truth),
        &series,
        &mut |_| {},
    ) {
        return (
            format!("{:<40} phantom error: {e}", c.name),
            String::new(),
            None,
        );
    }
    let res = run_batch(&series, &dir.join("out"), &config());
    let secs = t0.elapsed().as_secs_f64();
    match res {
        Ok(o) => {
            if let Err(e) = o.result.mesh.sanity_check() {
                eprintln!("{}: mesh sanity check: {e}", c.name);
            }
            let a = evaluate(&o.result, &c.truth);
            let mut d = if a.missed_bounds(c.narrowing).is_empty()
                && std::env::var("ROBUST_ALL").is_err()
            {
                String::new()
            } else {
                details(c, &o.result, &a, all_rings)
            };
            if std::env::var("ROBUST_FIELD").is_ok() {
                if d.is_empty() {
                    d = format!("  {}: ok\n", c.name);
                }
                d.push_str(&field_profile(c, &series, &o.result));
            }
            eprintln!("  done {} in {secs:.1} s", c.name);
            (
                row(&c.name, &a, c.narrowing),
                d,
                Some(tracking(c, &o.result)),
            )
        }
        Err(e) => {
            eprintln!("  done {} in {secs:.1} s (error)", c.name);
            // The error says no mesh; the tracker itself says why it stopped.
            let (d, t) = replay(c, &series);
            (
                format!("{:<40} ERROR: {e}", c.name),
                format!("  {}: error: {e}\n{d}", c.name),
                t,
            )
        }
    }
}

/// `ROBUST_TRACE=1`: the tracker's state after each slice of a replay, on
/// stderr as it goes (a case that never ends shows where it loops).
fn trace_line(c: &Case, k: usize, tracker: &Tracker, out: &[Output], seen: usize) {
    let nodes = tracker.nodes();
    let (rings, discards) = out.iter().fold((0, 0), |(r, d), o| match o {
        Output::Ring(_) => (r + 1, d),
        Output::Discard(_) => (r, d + 1),
        Output::Gap(_) => (r, d),
    });
    let last = nodes.last().map_or(String::from("-"), |p| {
        format!(
            "({:.2},{:.2},{:.2}) s {:.1} off axis {:.2}",
            p.x,
            p.y,
            p.z,
            c.truth.samples[c.truth.nearest_index(*p)].s_mm,
            axis_offset(&c.truth, *p)
        )
    });
    eprintln!(
        "  trace after slice {k}: {} nodes, last {last}; {rings} rings, {discards} discards; ended: {}",
        nodes.len(),
        tracker.why_ended().unwrap_or("-")
    );
    let s_of = |p: DVec3| c.truth.samples[c.truth.nearest_index(p)].s_mm;
    for o in &out[seen.min(out.len())..] {
        match o {
            Output::Ring(r) => eprintln!(
                "    ring {} at ({:.1},{:.1},{:.1}) s {:.1}, area {:.2}",
                r.index,
                r.center.x,
                r.center.y,
                r.center.z,
                s_of(r.center),
                r.area_mm2
            ),
            Output::Discard(x) => eprintln!(
                "    discard at ({:.1},{:.1},{:.1}) s {:.1}: {}",
                x.center.x,
                x.center.y,
                x.center.z,
                s_of(x.center),
                x.reason
            ),
            Output::Gap(g) => {
                eprintln!("    gap from s {:.1} to s {:.1}", s_of(g.from), s_of(g.to))
            }
        }
    }
}

/// A case whose run gave no mesh, replayed with the tracker alone (the
/// slice window and `Tracker` driven slice by slice, as the mesher does):
/// where its nodes went, what each section gave, and why it stopped.
fn replay(c: &Case, series: &Path) -> (String, Option<(String, bool)>) {
    let trace = std::env::var("ROBUST_TRACE").is_ok();
    let cfg = config();
    let info = match lumenmesh::SeriesInfo::open(series, &cfg.input) {
        Ok(i) => i,
        Err(e) => return (format!("    replay: {e}\n"), None),
    };
    let n = info.slices.unwrap_or_else(|| info.count_present());
    let sp = DVec3::from_array(info.spacing_mm);
    let mut win = SliceWindow::new(
        info.width,
        info.height,
        sp,
        cfg.field.sigma_mm,
        cfg.stream.window_slices,
    );
    let mut tracker = Tracker::new(&cfg, sp);
    let clock = || 0.0;
    let mut out = Vec::new();
    let mut membership = vec![0u8; info.width * info.height];
    for k in 0..n {
        if let Err(e) = info.read_slice(k, &mut membership) {
            return (format!("    replay: {e}\n"), None);
        }
        let seen = out.len();
        win.push(&membership);
        tracker.advance(&win, &clock, &mut out);
        if trace {
            trace_line(c, k, &tracker, &out, seen);
        }
    }
    let seen = out.len();
    win.finish();
    tracker.advance(&win, &clock, &mut out);
    if trace {
        trace_line(c, n, &tracker, &out, seen);
    }
    let truth = &c.truth;
    let s_of = |p: DVec3| truth.samples[truth.nearest_index(p)].s_mm;
    let nodes = tracker.nodes();
    let why = tracker.why_ended().unwrap_or("(still tracking)");
    let mut d = String::new();
    let _ = writeln!(d, "    replay: {} nodes, ended: {why}", nodes.len());
    for (k, p) in nodes.iter().enumerate() {
        let _ = writeln!(
            d,
            "      node {k:2} at ({:.2},{:.2},{:.2}) s {:6.1} off axis {:.2}",
            p.x,
            p.y,
            p.z,
            s_of(*p),
            axis_offset(truth, *p)
        );
        if k == 11 && nodes.len() > 12 {
            let _ = writeln!(d, "      …");
            break;
        }
    }
    for o in &out {
        match o {
            Output::Ring(r) => {
                let _ = writeln!(
                    d,
                    "      ring {} at s {:.1}, area {:.2}",
                    r.index,
                    s_of(r.center),
                    r.area_mm2
                );
            }
            Output::Discard(x) => {
                let _ = writeln!(d, "      discard at s {:.1}: {}", s_of(x.center), x.reason);
            }
            Output::Gap(g) => {
                let _ = writeln!(
                    d,
                    "      gap from s {:.1} to s {:.1}",
                    s_of(g.from),
                    s_of(g.to)
                );
            }
        }
    }
    let (q0, q1) = truth.sectionable_s_mm;
    let (n0, n1) = match (nodes.first(), nodes.last()) {
        (Some(a), Some(b)) => (s_of(*a), s_of(*b)),
        _ => (f64::NAN, f64::NAN),
    };
    let off0 = nodes.first().map_or(f64::NAN, |p| axis_offset(truth, *p));
    let line = format!(
        "nodes {:4} s {n0:6.1} → {n1:6.1} (first node {off0:.1} mm off the axis)  no mesh; sectionable [{q0:6.1}, {q1:6.1}]  ended: {why}",
        nodes.len()
    );
    (d, Some((line, true)))
}

fn case_dir(root: &Path, c: &Case) -> PathBuf {
    root.join(c.name.replace(':', "_"))
}

/// Runs one case in a child process (this program with `ROBUST_CHILD`),
/// stopping it after `timeout` s: a case that never ends cannot hold up the
/// rest, and what it emitted is still reported.
fn run_child(c: &Case, exe: &Path, root: &Path, timeout: f64) -> CaseOut {
    let dir = case_dir(root, c);
    let result = dir.join("result.txt");
    let _ = std::fs::remove_file(&result);
    let mut child = match std::process::Command::new(exe)
        .arg("")
        .arg(root)
        .env("ROBUST_CHILD", &c.name)
        .stdin(std::process::Stdio::null())
        .spawn()
    {
        Ok(ch) => ch,
        Err(e) => return (format!("{:<40} ERROR: {e}", c.name), String::new(), None),
    };
    let t0 = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(st)) => break Some(st),
            Ok(None) if t0.elapsed().as_secs_f64() > timeout => {
                // our own child, by its handle
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            Ok(None) => std::thread::sleep(std::time::Duration::from_millis(20)),
            Err(e) => {
                return (format!("{:<40} ERROR: {e}", c.name), String::new(), None);
            }
        }
    };
    let Some(status) = status else {
        eprintln!("  TIMEOUT {} after {timeout} s", c.name);
        return timed_out(c, &dir, t0.elapsed().as_secs_f64());
    };
    let text = std::fs::read_to_string(&result).unwrap_or_default();
    let mut lines = text.splitn(3, '\n');
    let (Some(row), Some(track)) = (lines.next(), lines.next()) else {
        return (
            format!("{:<40} ERROR: the case process ended with {status}", c.name),
            format!("  {}: the case process ended with {status}\n", c.name),
            None,
        );
    };
    let d = lines.next().unwrap_or("").to_string();
    let t = track
        .split_once('\t')
        .filter(|(_, l)| !l.is_empty())
        .map(|(f, l)| (l.to_string(), f == "1"));
    (row.to_string(), d, t)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let filter = args.get(1).cloned().unwrap_or_default();
    let root = PathBuf::from(
        args.get(2)
            .cloned()
            .unwrap_or_else(|| "/tmp/lumenmesh-robustness".into()),
    );
    let all_rings = std::env::var("ROBUST_RINGS").is_ok();
    let threads: usize = std::env::var("ROBUST_THREADS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(2)
        .max(1);
    // A child: one case, its output into the case folder.
    if let Ok(name) = std::env::var("ROBUST_CHILD") {
        let Some(c) = cases().into_iter().find(|c| c.name == name) else {
            eprintln!("no case {name}");
            std::process::exit(2);
        };
        if std::env::var("ROBUST_REPLAY").is_ok() {
            // the tracker alone on the case's series (written if missing)
            let series = case_dir(&root, &c).join("series");
            if !series.join("series.toml").is_file()
                && let Err(e) = write_series_of(
                    &c.spec,
                    c.render.as_ref().unwrap_or(&c.truth),
                    &series,
                    &mut |_| {},
                )
            {
                eprintln!("{e}");
                std::process::exit(1);
            }
            let (d, t) = replay(&c, &series);
            print!("{d}");
            if let Some((line, _)) = t {
                println!("    {line}");
            }
            return;
        }
        let (row, d, t) = run_case(&c, &root, all_rings);
        let (short, line) = t.map_or((false, String::new()), |(l, s)| (s, l));
        let text = format!("{row}\n{}\t{line}\n{d}", u8::from(short));
        let path = case_dir(&root, &c).join("result.txt");
        if let Err(e) = std::fs::write(&path, text) {
            eprintln!("{}: {e}", path.display());
            std::process::exit(1);
        }
        return;
    }
    let timeout: f64 = std::env::var("ROBUST_TIMEOUT")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(20.0);
    let cases: Vec<Case> = cases()
        .into_iter()
        .filter(|c| c.name.contains(&filter))
        .collect();
    eprintln!(
        "{} cases, {threads} at a time (each in its own process, stopped after {timeout} s), in {}",
        cases.len(),
        root.display()
    );
    // The children run a private copy of this program: a rebuild of the
    // example while we run (which replaces the file) changes nothing.
    let exe = root.join("robustness-bin");
    let copied = std::fs::create_dir_all(&root)
        .and_then(|_| std::fs::copy("/proc/self/exe", &exe))
        .or_else(|_| std::fs::copy(std::env::current_exe()?, &exe));
    if let Err(e) = copied {
        eprintln!("cannot copy this program to {}: {e}", exe.display());
        std::process::exit(1);
    }
    let t0 = Instant::now();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<CaseOut>>> = Mutex::new(vec![None; cases.len()]);
    std::thread::scope(|sc| {
        for _ in 0..threads {
            sc.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    if k >= cases.len() {
                        break;
                    }
                    let r = run_child(&cases[k], &exe, &root, timeout);
                    results.lock().unwrap()[k] = Some(r);
                }
            });
        }
    });
    let results = results.into_inner().unwrap();
    println!("{}", header());
    for (line, _, _) in results.iter().flatten() {
        println!("{line}");
    }
    let failing: Vec<&String> = results
        .iter()
        .flatten()
        .map(|(_, d, _)| d)
        .filter(|d| !d.is_empty())
        .collect();
    println!(
        "\nbounds: {}\n{} of {} cases miss a bound or error out ({:.0} s)",
        bounds_text(),
        failing.len(),
        results.len(),
        t0.elapsed().as_secs_f64()
    );
    // Why the tracking stopped, over every case; and every case whose rings
    // stop short of the sectionable part of the tube.
    let mut why: Vec<(String, usize)> = Vec::new();
    for (_, _, t) in results.iter().flatten() {
        if let Some((line, _)) = t {
            let reason = line.split("ended: ").nth(1).unwrap_or("").to_string();
            match why.iter_mut().find(|(r, _)| *r == reason) {
                Some((_, n)) => *n += 1,
                None => why.push((reason, 1)),
            }
        }
    }
    println!("\ntracking ended (cases per reason):");
    for (r, n) in &why {
        println!("  {n:4} × {r}");
    }
    println!("cases whose rings stop > 2 mm short of the sectionable tube (short at start / end):");
    for (r, c) in results.iter().zip(&cases) {
        if let Some((_, _, Some((line, true)))) = r {
            println!("  {:<40} {line}", c.name);
        }
    }
    for d in failing {
        print!("\n{d}");
    }
}
