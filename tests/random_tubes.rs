//! Random tubes through the whole method: a generator of smooth random
//! centre lines (bends up to 90°, torsion, a narrowing to 40 % of the
//! radius, elliptic sections down to b/a = 0.5, ends closing inside the
//! volume or leaving it through any face, random anisotropic spacing),
//! each meshed and exported as the hex CFD domain, against its own
//! analytic truth: the core accuracy bounds, and the hex mesh valid and of
//! checkMesh-grade quality with its volume within 2 % of the analytic
//! lumen between its end rings.
//!
//! Cases: the seeds in `tests/random_tube_seeds.txt` (regressions: a seed
//! that failed and was fixed) and `RANDOM_TUBES` (default 6) fresh ones
//! from `RANDOM_TUBES_BASE` (default 1); `RANDOM_TUBES_KNOWN=1` adds the
//! seeds of `tests/random_tube_known_failures.txt`, which fail today.
//! Each case prints its seed and its figures (`RANDOM_TUBES_DEBUG=1`: and
//! its discarded sections, and per ring where it sits on the true tube,
//! its area error and its hex band's volume error); `RANDOM_TUBES=200
//! RANDOM_TUBES_BASE=1000 cargo test --release --test random_tubes --
//! --nocapture` is the long search (200 cases, about 50 s: 7 fail,
//! listed in the known failures; from `RANDOM_TUBES_BASE=5000`, 6 more).
//!
//! The known failures are u8 masks whose sections are a few tens of
//! voxels or fewer (throats 2–3 voxels across, or a narrow ellipse at a
//! coarse pixel): `the_u8_area_misses_are_the_masks_own` shows on twelve
//! of the thirteen that the mask itself, read in the rings' own planes,
//! misses the same bound, and the mesh is within 2 points of it (the
//! thirteenth, 5083, is at the bound: the mask 10.0 %, the mesh 10.3 %);
//! `a_u8_throats_area_error_is_the_masks_own` shows it slice by slice on
//! two throats that lie along z. Seed 5064 (hex volume at +2.00 % against
//! the 2 % bound) passes today, at the limit.
//!
//! For closing ends the bounds apply to the tube proper: the mesh's clean
//! part (`hex::domain::clean_ends`, as the CFD domain and the minimum take
//! it) against the true tube from one diameter beyond where its cap
//! reaches 80 % of its area. For open ends they apply to the whole surface
//! mesh (`mesh.vtk`) against the tube where its sections fit in the
//! volume, as the core bounds are read on every preset; the CFD domain's
//! trimming of tilted end rings there is checked by the hex figures.

use std::f64::consts::{FRAC_PI_2, PI};

use glam::{DQuat, DVec3};
use lumenmesh::hex::HexMesh;
use lumenmesh::hex::domain::{
    DomainTrim, MAX_NON_ORTHOGONALITY_DEG, MAX_SKEWNESS, build_domain, clean_ends,
};
use lumenmesh::phantom::evaluate::{Accuracy, BOUNDS, evaluate};
use lumenmesh::phantom::{PhantomSpec, Preset, TubeTruth, study_of};
use lumenmesh::{Config, Dtype, MeshResult, QuadMesh, RingLine, RingSet, mesh_study};

/// SplitMix64, seeded per case.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

/// One random tube: its grid and its analytic truth.
struct Case {
    spec: PhantomSpec,
    truth: TubeTruth,
    closed: bool,
    what: String,
}

/// A closing end's section reaches 80 % of its full area this far (mm)
/// from the end (smoothstep(x) = 0.8 at x = 0.7236 of the 4 mm taper).
/// The tube proper, where the bounds apply, begins one diameter beyond
/// that: a section plane nearer the cap cuts its curved end, the
/// sections there cross their neighbours and are discarded (eq. 8), and
/// neither the CFD domain nor the minimum takes them.
const CAP_PROPER_MM: f64 = 0.7236 * 4.0;

const STEP_MM: f64 = 0.05;

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The tube of `seed`: a path from near the volume's centre traced both
/// ways with a smooth curvature bump (total turn up to 90°) about an axis
/// that itself turns (torsion), a narrowing bump, an elliptic section, and
/// either closing ends inside the volume or open ends leaving it.
fn case(seed: u64) -> Case {
    let mut g = Rng(seed.wrapping_mul(0xD1B5_4A32_D192_ED03));
    let inplane = g.range(0.5, 0.8);
    let spacing = [inplane, inplane * g.range(0.9, 1.1), g.range(0.6, 1.5)];
    let dtype = if g.next() < 0.5 {
        Dtype::U8
    } else {
        Dtype::I16
    };
    let extent = [
        g.range(45.0, 60.0),
        g.range(45.0, 60.0),
        g.range(50.0, 70.0),
    ];
    let mut spec = PhantomSpec::sized(Preset::Straight, spacing, dtype, extent);
    spec.seed = seed;
    let e = spec.extent_mm();
    let r0 = g.range(2.6, 3.5);
    let ratio = g.range(0.5, 1.0);
    let narrow = g.range(0.4, 1.0);
    let closed = g.next() < 0.5;
    let turn = g.range(0.0, FRAC_PI_2);
    let torsion = g.range(-0.05, 0.05); // rad/mm of the turn axis about the tangent
    let start = 0.5 * e + DVec3::new(g.range(-5.0, 5.0), g.range(-5.0, 5.0), g.range(-5.0, 5.0));
    let tilt = g.range(0.0, 0.5);
    let az = g.range(0.0, 2.0 * PI);
    let dir = DVec3::new(tilt.sin() * az.cos(), tilt.sin() * az.sin(), tilt.cos());
    // the bend: a smooth curvature bump centred `bend_at` mm along the
    // forward half, `bend_len` long, turning by `turn` in all
    let (bend_at, bend_len) = (g.range(5.0, 20.0), g.range(12.0, 25.0));
    let half_len = if closed { g.range(18.0, 26.0) } else { 400.0 };
    let axis0 = dir.any_orthonormal_vector();
    let inside = |p: DVec3, m: f64| {
        p.x > -m && p.y > -m && p.z > -m && p.x < e.x + m && p.y < e.y + m && p.z < e.z + m
    };
    let margin = 4.0 * r0;
    let trace = |sign: f64| {
        let (mut p, mut d, mut axis) = (start, dir * sign, axis0);
        let mut pts = Vec::new();
        let mut s = 0.0;
        while s < half_len && inside(p, margin) {
            pts.push(p);
            let k = if sign > 0.0 {
                let x = (s - bend_at) / bend_len;
                if (0.0..=1.0).contains(&x) {
                    turn / bend_len * 1.5 * (1.0 - (2.0 * x - 1.0).powi(2))
                } else {
                    0.0
                }
            } else {
                0.0
            };
            axis = (DQuat::from_axis_angle(d, torsion * STEP_MM) * axis).normalize();
            let axis_perp = (axis - d * axis.dot(d)).normalize_or_zero();
            d = (DQuat::from_axis_angle(axis_perp, k * STEP_MM) * d).normalize();
            p += d * STEP_MM;
            s += STEP_MM;
        }
        pts
    };
    let back = trace(-1.0);
    let fwd = trace(1.0);
    let mut pts: Vec<DVec3> = back.into_iter().skip(1).rev().collect();
    let join = pts.len();
    pts.extend(fwd);
    let n = pts.len();
    let narrow_at = g.range(0.3, 0.7) * n as f64 * STEP_MM;
    let radii: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let s = i as f64 * STEP_MM;
            let x = ((s - narrow_at) / 8.0).abs();
            let f = 1.0 - (1.0 - narrow) * (1.0 - smoothstep(x));
            // closing ends: taper to 0 over the last 4 mm
            let to_end = (s.min((n - 1) as f64 * STEP_MM - s) / 4.0).min(1.0);
            let cap = if closed {
                smoothstep(to_end).sqrt()
            } else {
                1.0
            };
            let (a, b) = (r0 / ratio.sqrt(), r0 * ratio.sqrt());
            (a * f * cap, b * f * cap)
        })
        .collect();
    let mut truth = TubeTruth::from_path(&spec, &pts, &radii);
    if closed {
        // the bounds apply to the tube proper: its caps, where the
        // section falls under 80 % of its area, are no clean section
        let len = (n - 1) as f64 * STEP_MM;
        let end_mm = CAP_PROPER_MM + 2.0 * r0;
        let (lo, hi) = (end_mm, len - end_mm);
        truth.inside_s_mm = (truth.inside_s_mm.0.max(lo), truth.inside_s_mm.1.min(hi));
        truth.sectionable_s_mm = (
            truth.sectionable_s_mm.0.max(lo),
            truth.sectionable_s_mm.1.min(hi),
        );
    }
    let what = format!(
        "seed {seed}: {dtype:?} spacing {spacing:.2?}, r {r0:.2} mm, b/a {ratio:.2}, narrowing to {narrow:.2}, \
         turn {:.0}°, torsion {torsion:.3}/mm, {} ends, start tilt {:.0}° (join at sample {join})",
        turn.to_degrees(),
        if closed { "closed" } else { "open" },
        tilt.to_degrees()
    );
    Case {
        spec,
        truth,
        closed,
        what,
    }
}

/// The seeds to run: the regressions, then the fresh ones.
/// The seeds of a seed file: a seed a line, a comment after `#`.
fn parse_seeds(text: &str) -> Vec<u64> {
    text.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .map(|l| l.parse().expect("a seed per line"))
        .collect()
}

const KNOWN_FAILURES: &str = include_str!("random_tube_known_failures.txt");

fn seeds() -> Vec<u64> {
    let mut v = parse_seeds(include_str!("random_tube_seeds.txt"));
    if std::env::var_os("RANDOM_TUBES_KNOWN").is_some() {
        v.extend(parse_seeds(KNOWN_FAILURES));
    }
    let count: u64 = std::env::var("RANDOM_TUBES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(6);
    let base: u64 = std::env::var("RANDOM_TUBES_BASE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    v.extend(base..base + count);
    v
}

/// The analytic lumen volume between the planes through two ring centres
/// (∫ A ds along the true centre line between their nearest samples), mm³.
fn lumen_volume_mm3(truth: &TubeTruth, from: DVec3, to: DVec3) -> f64 {
    let (i, j) = (truth.nearest_index(from), truth.nearest_index(to));
    let (i, j) = (i.min(j), i.max(j));
    (i..j)
        .map(|k| PI * truth.samples[k].a_mm * truth.samples[k].b_mm * STEP_MM)
        .sum()
}

/// `RANDOM_TUBES_DEBUG`: the discarded sections, the clean part `a..b`,
/// the domain's reasons and its rings ([`print_rings`]).
fn print_debug(
    c: &Case,
    r: &MeshResult,
    set: &RingSet,
    (a, b): (usize, usize),
    hex: Option<&(HexMesh, DomainTrim)>,
) {
    for d in &r.discarded {
        println!("discard at {:?}: {}", d.center, d.reason);
    }
    println!(
        "clean {a}..{b} of {}, truth s {:?}, first ring {:?}, last {:?}",
        r.rings.len(),
        c.truth.sectionable_s_mm,
        r.rings.first().map(|x| x.center),
        r.rings.last().map(|x| x.center)
    );
    if let Some((h, trim)) = hex {
        println!("domain: {:?}", trim.reasons);
        print_rings(&c.truth, set, h, trim);
    }
}

/// Per ring of the log, where it sits on the true
/// tube (arc length, distance to the nearer end of the path: a closing
/// tube's tip), its area against the truth, its plane's tilt from the true
/// normal plane, and for the domain's bands (`*`) the hex volume between it
/// and the next ring against the truth.
fn print_rings(truth: &TubeTruth, set: &RingSet, hex: &HexMesh, trim: &DomainTrim) {
    let len = truth.samples.last().map_or(0.0, |t| t.s_mm);
    let cells = hex.cells_per_section;
    for (r, line) in set.rings.iter().enumerate() {
        let ring = &line.ring;
        let c = DVec3::from_array(ring.center);
        let i = truth.nearest_index(c);
        let t = truth.samples[i];
        let tilt = DVec3::from_array(ring.normal)
            .dot(t.tangent)
            .abs()
            .min(1.0)
            .acos();
        let true_mm2 = truth.area_at(i);
        let band = if (trim.first_ring..trim.last_ring).contains(&r) {
            let k = (r - trim.first_ring) * cells;
            let v: f64 = (k..k + cells).map(|q| hex.cell_volume_mm3(q)).sum();
            let next = DVec3::from_array(set.rings[r + 1].ring.center);
            let want = lumen_volume_mm3(truth, c, next);
            format!(", band {:+.2} %", 100.0 * (v - want) / want)
        } else {
            String::new()
        };
        println!(
            "ring {r:3}{} s {:6.2} mm ({:5.2} from an end): area {:6.2} mm², true {:6.2} ({:+.2} %), tilt {:4.1}°{band}",
            if r >= trim.first_ring && r <= trim.last_ring {
                "*"
            } else {
                " "
            },
            t.s_mm,
            t.s_mm.min(len - t.s_mm),
            ring.area_mm2,
            true_mm2,
            100.0 * (ring.area_mm2 - true_mm2) / true_mm2,
            tilt.to_degrees(),
        );
    }
}

/// The core bounds' figures of case `c`'s mesh `r` (its ring log `set`):
/// of a closed tube the mesh's clean part, as the CFD domain and the
/// minimum take it (closing caps with their domes left out), against the
/// tube proper; of an open one the whole surface mesh, as mesh.vtk holds
/// it (the core bounds' reading), up to where the volume's edge cuts it.
/// With the clean part's ring range.
fn clean_accuracy(
    c: &Case,
    r: &MeshResult,
    set: &RingSet,
    cfg: &Config,
) -> (Accuracy, (usize, usize)) {
    let (a, b, _) = clean_ends(set, cfg.field.sigma_mm);
    let mut clean = r.clone();
    if c.closed {
        clean.rings = r.rings[a..b].to_vec();
        clean.mesh = QuadMesh::from_rings(&clean.rings);
    }
    (evaluate(&clean, &c.truth), (a, b))
}

/// The ring log of a mesh, as the hex export reads it.
fn ring_set(r: &MeshResult, cfg: &Config) -> RingSet {
    RingSet {
        nodes_per_ring: cfg.ring.nodes_per_ring,
        rings: r.rings.iter().map(RingLine::new).collect(),
    }
}

#[test]
fn random_tubes_mesh_within_the_bounds_and_export_a_clean_hex_domain() {
    let cfg = Config::default();
    let mut failures = Vec::new();
    for seed in seeds() {
        let c = case(seed);
        let study = study_of(&c.spec, &c.truth, &cfg.input);
        let r = match mesh_study(&study, &cfg) {
            Ok(r) => r,
            Err(e) => {
                failures.push(format!("{}: meshing failed: {e}", c.what));
                continue;
            }
        };
        let set = ring_set(&r, &cfg);
        let (acc, (a, b)) = clean_accuracy(&c, &r, &set, &cfg);
        let missed: Vec<&str> = BOUNDS
            .iter()
            .filter(|b| !b.met_by(&acc))
            .map(|b| b.name)
            .collect();
        let hex = build_domain(&set, &cfg.hex, cfg.field.sigma_mm);
        if std::env::var_os("RANDOM_TUBES_DEBUG").is_some() {
            print_debug(&c, &r, &set, (a, b), hex.as_ref().ok());
        }
        let line = match &hex {
            Ok((h, trim)) => {
                let q = h.quality();
                let first = DVec3::from_array(set.rings[trim.first_ring].ring.center);
                let last = DVec3::from_array(set.rings[trim.last_ring].ring.center);
                let want = lumen_volume_mm3(&c.truth, first, last);
                let vol_err = (h.volume_mm3() - want) / want;
                let mut bad = Vec::new();
                if q.max_non_orthogonality_deg > MAX_NON_ORTHOGONALITY_DEG {
                    bad.push("non-orthogonality");
                }
                if q.max_skewness > MAX_SKEWNESS {
                    bad.push("skewness");
                }
                if q.min_corner_jacobian_mm3.is_nan() || q.min_corner_jacobian_mm3 <= 0.0 {
                    bad.push("inverted");
                }
                if vol_err.abs() > 0.02 {
                    bad.push("volume");
                }
                if !bad.is_empty() {
                    failures.push(format!(
                        "{}: hex {bad:?}: {q:?}, volume {:+.2} %",
                        c.what,
                        100.0 * vol_err
                    ));
                }
                format!(
                    "hex non-orth {:.1}°, skew {:.2}, volume {:+.2} %, left out {}+{}",
                    q.max_non_orthogonality_deg,
                    q.max_skewness,
                    100.0 * vol_err,
                    trim.left_out_start,
                    trim.left_out_end
                )
            }
            Err(e) => {
                failures.push(format!("{}: hex export failed: {e}", c.what));
                "hex failed".into()
            }
        };
        if !missed.is_empty() {
            failures.push(format!("{}: misses {missed:?}: {acc:?}", c.what));
        }
        println!(
            "{} | {} rings, centre mean {:.3} mm, wall mean {:.3} mm, area median {:.2} %, tilt max {:.1}°, coverage {:.3}{} | {line}",
            c.what,
            acc.rings,
            acc.center_mean_mm,
            acc.wall_mean_mm,
            100.0 * acc.area_median_rel,
            acc.angle_max_deg,
            acc.coverage_sectionable,
            if c.closed { " (closed)" } else { "" }
        );
    }
    assert!(
        failures.is_empty(),
        "{} failing case(s):\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// The mask's own area error in each slice that the tube crosses once,
/// nearly along z (within 8°), where its true section is under
/// `narrow_mm2`: the mask's pixels against the exact cut of the analytic
/// tube by the slice (6 × 6 sub-samples a pixel), relative.
fn mask_errors(c: &Case, study: &lumenmesh::Study, narrow_mm2: f64) -> Vec<Option<f64>> {
    let sp = study.spacing_mm;
    let (nz, ny, nx) = study.mask.dim();
    let samples = &c.truth.samples;
    (0..nz)
        .map(|z| {
            let zc = z as f64 * sp.z;
            let mut hits = (1..samples.len())
                .filter(|&i| (samples[i - 1].pos.z - zc) * (samples[i].pos.z - zc) <= 0.0);
            let (Some(i0), None) = (hits.next(), hits.next()) else {
                return None;
            };
            let t = samples[i0];
            if t.tangent.z.abs() < 8f64.to_radians().cos() || c.truth.area_at(i0) >= narrow_mm2 {
                return None;
            }
            let reach = t.a_mm.max(t.b_mm) / t.tangent.z.abs() + 1.5;
            let (mut pixels, mut exact) = (0.0, 0.0);
            for y in 0..ny {
                for x in 0..nx {
                    let p = DVec3::new(x as f64 * sp.x, y as f64 * sp.y, zc);
                    if (p - t.pos).truncate().length() > reach {
                        continue;
                    }
                    pixels += f64::from(study.mask[[z, y, x]]) / 255.0;
                    let idx = c.truth.nearest_index(p);
                    let sub = (0..36)
                        .filter(|s| {
                            let (a, b) = ((s % 6) as f64, (s / 6) as f64);
                            let q =
                                p + DVec3::new((a + 0.5) / 6.0 - 0.5, (b + 0.5) / 6.0 - 0.5, 0.0)
                                    * sp;
                            c.truth.inside(q, idx)
                        })
                        .count();
                    exact += sub as f64 / 36.0;
                }
            }
            (exact > 0.0).then(|| (pixels - exact) / exact)
        })
        .collect()
}

/// The known u8 failures are the mask's own error, not the method's: at
/// the throats of seeds 1081 and 5009 (u8 masks whose narrowing lies
/// along z), the mask itself counts more than 10 % above the true
/// section in some slice, and every ring there is as far off as the two
/// slices it lies between (within 5 points of their range).
#[test]
fn a_u8_throats_area_error_is_the_masks_own() {
    let cfg = Config::default();
    for seed in [1081, 5009] {
        let c = case(seed);
        let study = study_of(&c.spec, &c.truth, &cfg.input);
        let errors = mask_errors(&c, &study, 12.0);
        let worst = errors.iter().flatten().fold(0f64, |m, e| m.max(*e));
        assert!(
            worst > 0.10,
            "seed {seed}: the mask's worst slice {worst:+.3}"
        );
        let r = mesh_study(&study, &cfg).expect("meshes");
        let mut checked = 0;
        for ring in &r.rings {
            let z = ring.center.z / study.spacing_mm.z;
            let at = |k: f64| errors.get(k as usize).copied().flatten();
            let (Some(e0), Some(e1)) = (at(z.floor()), at(z.ceil())) else {
                continue;
            };
            let i = c.truth.nearest_index(ring.center);
            let err = (ring.area_mm2 - c.truth.area_at(i)) / c.truth.area_at(i);
            let (lo, hi) = (e0.min(e1) - 0.05, e0.max(e1) + 0.05);
            assert!(
                (lo..=hi).contains(&err),
                "seed {seed}, ring {}: {err:+.3} against the slices' {e0:+.3}, {e1:+.3}",
                ring.index
            );
            checked += 1;
        }
        assert!(checked >= 3, "seed {seed}: {checked} rings at the throat");
    }
}

/// Known failures whose mesh misses an area bound where the mask's own
/// section is at the bound and not past it, so not claimed as the mask's
/// own: seed 5083 (the mesh's worst section 10.3 % off, the mask's
/// 10.0 %).
const AT_THE_AREA_BOUND: [u64; 1] = [5083];

/// The mask's own section in `ring`'s plane, and the mesh's: the area of
/// the plane's points (a 0.04 mm grid) whose nearest voxel is inside, and
/// the ring's area, each against the exact cut of the analytic tube by
/// that plane (sample `i`'s section), relative.
fn section_errors(
    c: &Case,
    study: &lumenmesh::Study,
    ring: &lumenmesh::ring::Ring,
    i: usize,
) -> (f64, f64) {
    const STEP_MM: f64 = 0.04;
    let sp = study.spacing_mm;
    let (nz, ny, nx) = study.mask.dim();
    let t = c.truth.samples[i];
    let reach = 1.5 * t.a_mm.max(t.b_mm) + 1.0;
    let n = (2.0 * reach / STEP_MM) as usize;
    let (mut mask, mut exact) = (0usize, 0usize);
    for a in 0..n {
        for b in 0..n {
            let (u, v) = (
                (a as f64 + 0.5) * STEP_MM - reach,
                (b as f64 + 0.5) * STEP_MM - reach,
            );
            let p = ring.center + ring.plane.e1 * u + ring.plane.e2 * v;
            exact += usize::from(c.truth.inside(p, i));
            let q = (p / sp).round();
            let inside_grid = q.x >= 0.0
                && q.y >= 0.0
                && q.z >= 0.0
                && (q.x as usize) < nx
                && (q.y as usize) < ny
                && (q.z as usize) < nz;
            mask += usize::from(
                inside_grid && study.mask[[q.z as usize, q.y as usize, q.x as usize]] > 127,
            );
        }
    }
    let exact_mm2 = exact as f64 * STEP_MM * STEP_MM;
    let mask_mm2 = mask as f64 * STEP_MM * STEP_MM;
    (
        (mask_mm2 - exact_mm2) / exact_mm2,
        (ring.area_mm2 - exact_mm2) / exact_mm2,
    )
}

/// The known failures' misses of the area bounds are the mask's own:
/// for every area bound a known failure's mesh misses (read as the main
/// test reads it), over the rings the bounds read the mask itself (each
/// point of a ring's plane taking its nearest voxel) misses the same bound,
/// its median section error over 3 % (`a_med`) or its worst over 10 %
/// (`a_max`), and the mesh's figure is within 2 points of the mask's. A
/// binary mask leaves a wall that runs along a row of voxels anywhere
/// within that row: at a section of a few tens of pixels that alone is
/// several per cent of its area.
#[test]
fn the_u8_area_misses_are_the_masks_own() {
    let cfg = Config::default();
    let abs_median_max = |v: &[f64]| {
        let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
        a.sort_by(f64::total_cmp);
        (a[a.len() / 2], a[a.len() - 1])
    };
    let mut claimed = 0;
    for seed in parse_seeds(KNOWN_FAILURES) {
        let c = case(seed);
        let study = study_of(&c.spec, &c.truth, &cfg.input);
        let r = mesh_study(&study, &cfg).expect("meshes");
        let (acc, _) = clean_accuracy(&c, &r, &ring_set(&r, &cfg), &cfg);
        let missed: Vec<&str> = BOUNDS
            .iter()
            .filter(|b| matches!(b.name, "a_med" | "a_max") && !b.met_by(&acc))
            .map(|b| b.name)
            .collect();
        if missed.is_empty() || AT_THE_AREA_BOUND.contains(&seed) {
            continue;
        }
        assert_eq!(c.spec.dtype, Dtype::U8, "seed {seed} misses {missed:?}");
        let (s0, s1) = c.truth.inside_s_mm;
        let (mut mask, mut mesh) = (Vec::new(), Vec::new());
        for ring in &r.rings {
            let i = c.truth.nearest_index(ring.center);
            let s = c.truth.samples[i].s_mm;
            // the rings the bounds read (`evaluate`)
            if ring.cut_by_border || s < s0 + 2.0 || s > s1 - 2.0 {
                continue;
            }
            let (m, e) = section_errors(&c, &study, ring, i);
            mask.push(m);
            mesh.push(e);
        }
        assert!(mesh.len() >= 10, "seed {seed}: {} rings", mesh.len());
        let (mask_med, mask_max) = abs_median_max(&mask);
        let (mesh_med, mesh_max) = abs_median_max(&mesh);
        println!(
            "seed {seed} {missed:?}: mask median {mask_med:.3}, worst {mask_max:.3}; mesh median {mesh_med:.3}, worst {mesh_max:.3}"
        );
        for bound in missed {
            let (of_mask, of_mesh, limit) = match bound {
                "a_med" => (mask_med, mesh_med, 0.03),
                _ => (mask_max, mesh_max, 0.10),
            };
            assert!(
                of_mask > limit,
                "seed {seed}: the mask's own {bound} {of_mask:.3} meets {limit}"
            );
            assert!(
                of_mesh <= of_mask + 0.02,
                "seed {seed}: the mesh's {bound} {of_mesh:.3} against the mask's {of_mask:.3}"
            );
        }
        claimed += 1;
    }
    println!("{claimed} known failures' area misses checked");
    assert!(claimed > 0, "no known failure misses an area bound");
}
