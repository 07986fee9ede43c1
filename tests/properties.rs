//! Property tests of the geometry invariants of `contour` and `ring`:
//! alignment recovers a known cyclic shift, resampling keeps the perimeter
//! and spaces the nodes equally, and the orientation and intersection
//! verdicts do not depend on where a section sits in space.
//!
//! Every expectation is derived analytically from how a case was built
//! (closed forms, or bounds proved in the comments), never from earlier output
//! of the code under test. `PROPTEST_CASES=n` overrides the case counts for a
//! longer search.

use std::f64::consts::TAU;

use glam::{DQuat, DVec3};
use lumenmesh::Plane;
use lumenmesh::contour::{resample_closed, signed_area};
use lumenmesh::ring::{Crossing, align, best_shift, check_crossing};
use proptest::prelude::*;

/// `cases` cases unless `PROPTEST_CASES` asks for another number.
fn config(cases: u32) -> ProptestConfig {
    let mut c = ProptestConfig::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = cases;
    }
    c
}

/// A rotation and a translation (mm).
#[derive(Debug, Clone, Copy)]
struct Rigid {
    rot: DQuat,
    shift_mm: DVec3,
}

impl Rigid {
    fn point(&self, p: DVec3) -> DVec3 {
        self.rot * p + self.shift_mm
    }

    fn plane(&self, pl: &Plane) -> Plane {
        Plane {
            origin: self.point(pl.origin),
            normal: self.rot * pl.normal,
            e1: self.rot * pl.e1,
            e2: self.rot * pl.e2,
        }
    }
}

/// A uniformly distributed rotation from three uniforms in [0, 1)
/// (Shoemake's subgroup algorithm).
fn rotation(u: [f64; 3]) -> DQuat {
    let (a, b) = ((1.0 - u[0]).sqrt(), u[0].sqrt());
    let (s1, c1) = (TAU * u[1]).sin_cos();
    let (s2, c2) = (TAU * u[2]).sin_cos();
    DQuat::from_xyzw(a * s1, a * c1, b * s2, b * c2).normalize()
}

/// A unit vector, uniform on the sphere, from two uniforms in [0, 1).
fn unit(u: f64, v: f64) -> DVec3 {
    let z = 2.0 * u - 1.0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (s, c) = (TAU * v).sin_cos();
    DVec3::new(r * c, r * s, z)
}

fn arb_rigid(half_extent_mm: f64) -> impl Strategy<Value = Rigid> {
    let h = half_extent_mm;
    ([0.0..1.0f64, 0.0..1.0, 0.0..1.0], [-h..h, -h..h, -h..h]).prop_map(|(u, t)| Rigid {
        rot: rotation(u),
        shift_mm: DVec3::from_array(t),
    })
}

/// Length of a 2-D vector.
fn norm2(v: [f64; 2]) -> f64 {
    v[0].hypot(v[1])
}

/// `sin(x) / x`, with its limit at 0.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-8 { 1.0 } else { x.sin() / x }
}

// ---------------------------------------------------------------------------
// 1. Alignment
// ---------------------------------------------------------------------------

/// The shape of a test ring in its own plane (mm).
#[derive(Debug, Clone)]
enum Shape {
    /// `r(α) = r0 (1 + Σ_h amp[h] cos((h + 1) α + phase[h]))`, `Σ|amp| < 0.45`.
    Star {
        r0_mm: f64,
        amp: [f64; 3],
        phase: [f64; 3],
    },
    /// `(a cos α, b sin α)`.
    Ellipse { a_mm: f64, b_mm: f64 },
}

impl Shape {
    fn at(&self, alpha: f64) -> [f64; 2] {
        match self {
            Shape::Star { r0_mm, amp, phase } => {
                let wobble: f64 = (0..3)
                    .map(|h| amp[h] * ((h + 1) as f64 * alpha + phase[h]).cos())
                    .sum();
                let r = r0_mm * (1.0 + wobble);
                [r * alpha.cos(), r * alpha.sin()]
            }
            Shape::Ellipse { a_mm, b_mm } => [a_mm * alpha.cos(), b_mm * alpha.sin()],
        }
    }
}

fn arb_shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        (
            1.0..10.0f64,
            [-0.15..0.15f64, -0.15..0.15, -0.15..0.15],
            [0.0..TAU, 0.0..TAU, 0.0..TAU],
        )
            .prop_map(|(r0_mm, amp, phase)| Shape::Star { r0_mm, amp, phase }),
        (1.0..10.0f64, 0.3..1.0f64).prop_map(|(a_mm, ratio)| Shape::Ellipse {
            a_mm,
            b_mm: a_mm * ratio
        }),
    ]
}

/// A closed planar ring placed rigidly in space, and the cyclic shift to
/// apply to it.
#[derive(Debug, Clone)]
struct RingCase {
    shape: Shape,
    phase: f64,
    /// Per-node angular jitter in units of the mean node spacing, |j| < 0.4,
    /// so node angles stay strictly increasing.
    jitter: Vec<f64>,
    place: Rigid,
    shift: usize,
}

impl RingCase {
    fn n(&self) -> usize {
        self.jitter.len()
    }

    fn normal(&self) -> DVec3 {
        self.place.rot * DVec3::Z
    }

    fn nodes(&self) -> Vec<DVec3> {
        let n = self.n() as f64;
        self.jitter
            .iter()
            .enumerate()
            .map(|(i, j)| {
                let [x, y] = self.shape.at(self.phase + TAU * (i as f64 + j) / n);
                self.place.point(DVec3::new(x, y, 0.0))
            })
            .collect()
    }
}

fn arb_ring() -> impl Strategy<Value = RingCase> {
    (8usize..200).prop_flat_map(|n| {
        (
            arb_shape(),
            0.0..TAU,
            prop::collection::vec(-0.4..0.4f64, n),
            arb_rigid(100.0),
            0..n,
        )
            .prop_map(|(shape, phase, jitter, place, shift)| RingCase {
                shape,
                phase,
                jitter,
                place,
                shift,
            })
    })
}

/// How the next ring of the tube differs from the previous one: a shift of
/// `axial_mm` along the normal (any size) plus a small displacement `e_i` of
/// each node (a rigid translation, a rotation about the centroid and per-node
/// noise) with `max |e_i| ≤ frac · G / 2`, `G` as in [`min_mean_gap`].
#[derive(Debug, Clone)]
struct Neighbour {
    axial_mm: f64,
    frac: f64,
    /// Shares of the displacement budget: translation, rotation, noise.
    split: [f64; 3],
    offset_dir: [f64; 2],
    rot_axis: [f64; 2],
    /// Per node: magnitude share in [0, 1) and direction.
    noise: Vec<[f64; 3]>,
}

fn arb_neighbour() -> impl Strategy<Value = Neighbour> {
    (
        0.0..2.0f64,
        0.0..0.9f64,
        [0.01..1.0f64, 0.01..1.0, 0.01..1.0],
        [0.0..1.0f64, 0.0..1.0],
        [0.0..1.0f64, 0.0..1.0],
        prop::collection::vec([0.0..1.0f64, 0.0..1.0, 0.0..1.0], 200),
    )
        .prop_map(
            |(axial_mm, frac, split, offset_dir, rot_axis, noise)| Neighbour {
                axial_mm,
                frac,
                split,
                offset_dir,
                rot_axis,
                noise,
            },
        )
}

/// `G = min_{m≠0} (1/n) Σ_i (√(|p_i − p_{i+m}|² + d²) − d)`.
///
/// Why it bounds the displacement that alignment tolerates: let the next ring
/// be `q_i = p_i + d·n + e_i` with `|e_i| ≤ δ` and `p_i − p_{i+m} ⊥ n`. The
/// true pairing costs `Σ_i |d·n + e_i| ≤ n (d + δ)`; a pairing shifted by m
/// costs `Σ_i |p_i − p_{i+m} − d·n − e_{i+m}| ≥ Σ_i √(|p_i − p_{i+m}|² + d²) − nδ`.
/// So the true pairing is the unique minimum whenever `2δ < G`.
fn min_mean_gap(p: &[DVec3], d: f64) -> f64 {
    let n = p.len();
    (1..n)
        .map(|m| {
            (0..n)
                .map(|i| {
                    let a2 = p[i].distance_squared(p[(i + m) % n]);
                    // √(a² + d²) − d, written without cancellation.
                    a2 / ((a2 + d * d).sqrt() + d)
                })
                .sum::<f64>()
                / n as f64
        })
        .fold(f64::INFINITY, f64::min)
}

proptest! {
    #![proptest_config(config(256))]

    /// Re-indexing a ring by a known cyclic shift k (`cur[j] = prev[j − k]`)
    /// is undone exactly: the cost of shift k is 0 and every other shift
    /// pairs distinct points, so `best_shift` is k and `align` restores the
    /// original node order bit for bit.
    #[test]
    fn alignment_recovers_the_shift_of_an_identical_ring(case in arb_ring()) {
        let prev = case.nodes();
        let k = case.shift;
        let mut cur = prev.clone();
        cur.rotate_right(k);
        prop_assert_eq!(best_shift(&prev, &cur), k);
        align(&prev, &mut cur);
        prop_assert_eq!(cur, prev);
    }

    /// The neighbouring ring of a tube — the same ring moved along its normal
    /// by up to 2 mm and displaced by less than half the bound `G` of
    /// [`min_mean_gap`] (a rigid in-plane/out-of-plane offset, a tilt and
    /// per-node noise) — re-indexed by k is still aligned by shift k.
    #[test]
    fn alignment_recovers_the_shift_of_a_displaced_neighbour(
        case in arb_ring(),
        nb in arb_neighbour(),
    ) {
        let prev = case.nodes();
        let n = prev.len();
        let d = nb.axial_mm;
        let g = min_mean_gap(&prev, d);
        prop_assert!(g > 0.0);
        let budget = nb.frac * 0.5 * g;
        let w_sum: f64 = nb.split.iter().sum();
        let [w_off, w_rot, w_noise] = nb.split.map(|w| w / w_sum * budget);
        let centre = prev.iter().sum::<DVec3>() / n as f64;
        let r_max = prev.iter().map(|p| p.distance(centre)).fold(0.0, f64::max);
        // |R(θ)x − x| = 2 sin(θ/2)|x| ≤ θ|x| ≤ w_rot.
        let tilt = DQuat::from_axis_angle(unit(nb.rot_axis[0], nb.rot_axis[1]), w_rot / r_max);
        let offset = unit(nb.offset_dir[0], nb.offset_dir[1]) * w_off;
        let next: Vec<DVec3> = prev
            .iter()
            .zip(&nb.noise)
            .map(|(&p, e)| {
                let noise = unit(e[1], e[2]) * (e[0] * w_noise);
                centre + tilt * (p - centre) + offset + noise + case.normal() * d
            })
            .collect();
        // The premise of the bound, as built.
        let delta = prev
            .iter()
            .zip(&next)
            .map(|(&p, &q)| (q - p - case.normal() * d).length())
            .fold(0.0, f64::max);
        prop_assert!(2.0 * delta < g, "δ = {delta}, G = {g}");

        let k = case.shift;
        let mut cur = next.clone();
        cur.rotate_right(k);
        prop_assert_eq!(best_shift(&prev, &cur), k);
        align(&prev, &mut cur);
        prop_assert_eq!(cur, next);
    }
}

// ---------------------------------------------------------------------------
// 2. Resampling
// ---------------------------------------------------------------------------

/// An ellipse `c + R(ψ) (a cos t, b sin t)` in a plane frame (mm), drawn
/// counter-clockwise, densely sampled, to be resampled to `n` nodes.
#[derive(Debug, Clone)]
struct EllipseCase {
    a_mm: f64,
    b_mm: f64,
    phase: f64,
    tilt: f64,
    centre_mm: [f64; 2],
    n: usize,
}

/// Dense input vertices per output node.
const DENSE_PER_NODE: usize = 40;

/// Trapezoid points for the ellipse integrals: the integrands are smooth and
/// periodic, so the rule converges geometrically (far below 1e-12 here).
const QUADRATURE_POINTS: usize = 4096;

impl EllipseCase {
    fn point(&self, t: f64) -> [f64; 2] {
        let (x, y) = (self.a_mm * t.cos(), self.b_mm * t.sin());
        let (s, c) = self.tilt.sin_cos();
        [
            self.centre_mm[0] + c * x - s * y,
            self.centre_mm[1] + s * x + c * y,
        ]
    }

    fn dense(&self) -> Vec<[f64; 2]> {
        let m = DENSE_PER_NODE * self.n;
        (0..m)
            .map(|j| self.point(self.phase + TAU * j as f64 / m as f64))
            .collect()
    }

    /// |dr/dt|.
    fn speed(&self, t: f64) -> f64 {
        (self.a_mm * t.sin()).hypot(self.b_mm * t.cos())
    }

    /// Perimeter `∮ ds` and `∮ κ² ds` (κ = ab / speed³).
    fn integrals(&self) -> (f64, f64) {
        let ab2 = (self.a_mm * self.b_mm).powi(2);
        let dt = TAU / QUADRATURE_POINTS as f64;
        (0..QUADRATURE_POINTS).fold((0.0, 0.0), |(p, k2), i| {
            let v = self.speed(i as f64 * dt);
            (p + v * dt, k2 + ab2 / v.powi(5) * dt)
        })
    }

    /// Largest curvature, at the ends of the major axis (1/mm).
    fn kappa_max(&self) -> f64 {
        self.a_mm / (self.b_mm * self.b_mm)
    }

    /// Distance from the centre to the ellipse along the frame's +x axis.
    fn reach_along_x(&self) -> f64 {
        let (s, c) = self.tilt.sin_cos();
        self.a_mm * self.b_mm / (self.b_mm * c).hypot(self.a_mm * s)
    }
}

fn arb_ellipse() -> impl Strategy<Value = EllipseCase> {
    (
        0.5..10.0f64,
        0.45..1.0f64,
        0.0..TAU,
        0.0..TAU,
        [-20.0..20.0f64, -20.0..20.0],
        48usize..400,
    )
        .prop_map(|(a_mm, ratio, phase, tilt, centre_mm, n)| EllipseCase {
            a_mm,
            b_mm: a_mm * ratio,
            phase,
            tilt,
            centre_mm,
            n,
        })
}

proptest! {
    #![proptest_config(config(256))]

    /// Resampling a dense polygon of an ellipse to n nodes keeps its
    /// perimeter P up to the chord error, and spaces the nodes equally.
    ///
    /// With h = P/n, κ the largest curvature, h_d = a·2π/M the longest dense
    /// arc and σ_d = κ h_d²/8 the largest gap between the dense polygon and
    /// the ellipse: an arc of length s and curvature ≤ κ (κs ≤ π) has a
    /// chord ≥ s·sinc(κs/2) (Schur), so the dense polygon keeps ≥
    /// sinc(κh_d/2) of every arc; output nodes lie on it, equally spaced by
    /// P_d/n ≤ h along it, so every output chord c satisfies
    /// `h·(sinc(κh_d/2)·sinc(κh/2) − 4σ_d/h) ≤ c ≤ h` (the 4 instead of 2
    /// covers the arcs cut at the ends), and so does their sum P_out/n.
    /// Beyond the bound, the deficit 1 − P_out/P must match its second-order
    /// value `(h² + 2h_d²)·⟨κ²⟩/24`, ⟨κ²⟩ the arc-length mean of κ², within
    /// 5 % (the neglected terms are O((κh)²) of it: under 1 % seen in 10⁵
    /// cases). The first node lies where the +x ray from the centre meets the
    /// curve, and the output stays counter-clockwise.
    #[test]
    fn resampling_keeps_the_perimeter_and_spaces_nodes_equally(e in arb_ellipse()) {
        let out = resample_closed(&e.dense(), e.n);
        prop_assert_eq!(out.len(), e.n);

        let (perimeter_mm, kappa2_integral) = e.integrals();
        let kappa = e.kappa_max();
        let h = perimeter_mm / e.n as f64;
        let h_dense = e.a_mm * TAU / (DENSE_PER_NODE * e.n) as f64;
        let sag_dense = kappa * h_dense * h_dense / 8.0;
        prop_assert!(kappa * h <= 0.7, "outside the asymptotic range: κh = {}", kappa * h);
        let lower = sinc(0.5 * kappa * h_dense) * sinc(0.5 * kappa * h) - 4.0 * sag_dense / h;
        let upper = 1.0 + 1e-9;

        let chords: Vec<f64> = (0..e.n)
            .map(|i| {
                let (p, q) = (out[i], out[(i + 1) % e.n]);
                norm2([q[0] - p[0], q[1] - p[1]])
            })
            .collect();
        for (i, c) in chords.iter().enumerate() {
            let rel = c / h;
            prop_assert!(
                (lower..=upper).contains(&rel),
                "chord {i}: {c} mm = {rel} h, allowed [{lower}, {upper}]"
            );
        }
        let p_out: f64 = chords.iter().sum();
        let deficit = 1.0 - p_out / perimeter_mm;
        prop_assert!(deficit >= -1e-9 && deficit <= 1.0 - lower, "deficit {deficit}");
        let mean_kappa2 = kappa2_integral / perimeter_mm;
        let h_d_mean = perimeter_mm / (DENSE_PER_NODE * e.n) as f64;
        let predicted = (h * h + 2.0 * h_d_mean * h_d_mean) * mean_kappa2 / 24.0;
        prop_assert!(
            (deficit - predicted).abs() <= 0.05 * predicted,
            "deficit {deficit}, second-order prediction {predicted}"
        );

        // The start: on the centre's horizontal, on the +x side, within the
        // dense polygon's gap to the curve (radial gap ≤ σ_d / cos ≤ 1.5 σ_d
        // for b/a ≥ 0.45).
        let start = [out[0][0] - e.centre_mm[0], out[0][1] - e.centre_mm[1]];
        prop_assert!(start[1].abs() < 1e-6, "start off the centre line: {:?}", start);
        let gap = e.reach_along_x() - start[0];
        prop_assert!(gap > -1e-9 && gap < 2.0 * sag_dense + 1e-9, "start gap {gap}");

        prop_assert!(signed_area(&out) > 0.0);
    }
}

// ---------------------------------------------------------------------------
// 3. Invariance under rigid motion
// ---------------------------------------------------------------------------

/// A star-shaped polygon about `centre_mm`: vertex i at angle
/// `phase + 2π (i + jitter_i)/N` (|jitter| < 0.4, N ≥ 4, so consecutive
/// angles differ by less than π) and radius `radii_mm[i]`.
#[derive(Debug, Clone)]
struct StarPolygon {
    centre_mm: [f64; 2],
    phase: f64,
    jitter: Vec<f64>,
    radii_mm: Vec<f64>,
}

impl StarPolygon {
    fn angle(&self, i: usize) -> f64 {
        self.phase + TAU * (i as f64 + self.jitter[i]) / self.jitter.len() as f64
    }

    fn vertices(&self) -> Vec<[f64; 2]> {
        (0..self.jitter.len())
            .map(|i| {
                let (s, c) = self.angle(i).sin_cos();
                let r = self.radii_mm[i];
                [self.centre_mm[0] + r * c, self.centre_mm[1] + r * s]
            })
            .collect()
    }

    /// The area as a fan of triangles about the centre:
    /// `½ Σ r_i r_{i+1} sin(α_{i+1} − α_i)`, positive since every angle step
    /// is in (0, π).
    fn fan_area(&self) -> f64 {
        let n = self.jitter.len();
        (0..n)
            .map(|i| {
                let j = (i + 1) % n;
                let step = self.angle(j) - self.angle(i) + if j == 0 { TAU } else { 0.0 };
                0.5 * self.radii_mm[i] * self.radii_mm[j] * step.sin()
            })
            .sum()
    }
}

fn arb_star_polygon() -> impl Strategy<Value = StarPolygon> {
    (4usize..100).prop_flat_map(|n| {
        (
            [-20.0..20.0f64, -20.0..20.0],
            0.0..TAU,
            prop::collection::vec(-0.4..0.4f64, n),
            prop::collection::vec(0.5..10.0f64, n),
        )
            .prop_map(|(centre_mm, phase, jitter, radii_mm)| StarPolygon {
                centre_mm,
                phase,
                jitter,
                radii_mm,
            })
    })
}

/// The expected verdict of two consecutive sections, from their construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Clear,
    NewBehind,
    PreviousAhead,
}

/// Two consecutive sections in a canonical frame. The previous one: plane
/// z = 0 (normal +z, frame x, y), a circle of radius `r0_mm` about the
/// origin. The new one: origin (0, 0, d), normal tilted by β towards azimuth
/// γ, `n1 = (sin β cos γ, sin β sin γ, cos β)`, with frame
/// `e1 = (cos β cos γ, cos β sin γ, −sin β)` (steepest descent),
/// `e2 = n1 × e1 = (−sin γ, cos γ, 0)`, and a circle of radius `r1_mm`.
///
/// A new node at frame angle α has signed distance `d − r1 sin β cos α` to
/// the previous plane; a previous node at angle α has `r0 sin β cos(α − γ)
/// − d cos β` to the new plane. Hence the margins of [`Self::margins`].
#[derive(Debug, Clone)]
struct SectionPair {
    kind: Kind,
    r0_mm: f64,
    r1_mm: f64,
    beta: f64,
    gamma: f64,
    d_mm: f64,
    phase0: f64,
    phase1: f64,
    n0: usize,
    n1: usize,
    motion: Rigid,
}

impl SectionPair {
    fn angles(n: usize, phase: f64) -> impl Iterator<Item = f64> {
        (0..n).map(move |i| phase + TAU * i as f64 / n as f64)
    }

    /// `max_i cos(α_i − γ)` over the previous nodes and `max_i cos α_i` over
    /// the new ones.
    fn cos_maxima(n0: usize, phase0: f64, gamma: f64, n1: usize, phase1: f64) -> (f64, f64) {
        let c0 = Self::angles(n0, phase0)
            .map(|a| (a - gamma).cos())
            .fold(f64::NEG_INFINITY, f64::max);
        let c1 = Self::angles(n1, phase1)
            .map(f64::cos)
            .fold(f64::NEG_INFINITY, f64::max);
        (c0, c1)
    }

    /// (`min` signed distance of the new nodes to the previous plane, `max`
    /// signed distance of the previous nodes to the new plane), in closed form.
    fn margins(&self) -> (f64, f64) {
        let (c0, c1) = Self::cos_maxima(self.n0, self.phase0, self.gamma, self.n1, self.phase1);
        let (sb, cb) = self.beta.sin_cos();
        (
            self.d_mm - self.r1_mm * sb * c1,
            self.r0_mm * sb * c0 - self.d_mm * cb,
        )
    }

    fn planes(&self) -> (Plane, Plane) {
        let prev = Plane {
            origin: DVec3::ZERO,
            normal: DVec3::Z,
            e1: DVec3::X,
            e2: DVec3::Y,
        };
        let (sb, cb) = self.beta.sin_cos();
        let (sg, cg) = self.gamma.sin_cos();
        let normal = DVec3::new(sb * cg, sb * sg, cb);
        let e1 = DVec3::new(cb * cg, cb * sg, -sb);
        let new = Plane {
            origin: DVec3::new(0.0, 0.0, self.d_mm),
            normal,
            e1,
            e2: normal.cross(e1),
        };
        (prev, new)
    }

    fn rings(&self, prev: &Plane, new: &Plane) -> (Vec<DVec3>, Vec<DVec3>) {
        let ring = |pl: &Plane, r: f64, n: usize, phase: f64| -> Vec<DVec3> {
            Self::angles(n, phase)
                .map(|a| pl.to_world(r * a.cos(), r * a.sin()))
                .collect()
        };
        (
            ring(prev, self.r0_mm, self.n0, self.phase0),
            ring(new, self.r1_mm, self.n1, self.phase1),
        )
    }
}

fn arb_section_pair() -> impl Strategy<Value = SectionPair> {
    let deg = TAU / 360.0;
    (
        prop_oneof![
            Just(Kind::Clear),
            Just(Kind::NewBehind),
            Just(Kind::PreviousAhead)
        ],
        0.5..10.0f64,
        0.5..1.5f64,
        0.2..0.6f64,
        0.0..1.0f64,
        0.0..TAU,
        0.0..1.0f64,
        [0.0..TAU, 0.0..TAU],
        8usize..64,
        8usize..64,
        arb_rigid(200.0),
    )
        .prop_map(
            move |(
                kind,
                r0_mm,
                ratio_any,
                ratio_small,
                beta_u,
                gamma,
                d_u,
                [phase0, phase1],
                n0,
                n1,
                motion,
            )| {
                // Tilt: any up to 40° (0 gives parallel planes), at least 10°
                // where a previous node must poke ahead of the new plane.
                let beta = match kind {
                    Kind::PreviousAhead => (10.0 + 30.0 * beta_u) * deg,
                    _ => 40.0 * beta_u * deg,
                };
                let r1_mm = r0_mm
                    * match kind {
                        Kind::PreviousAhead => ratio_small,
                        _ => ratio_any,
                    };
                let (c0, c1) = SectionPair::cos_maxima(n0, phase0, gamma, n1, phase1);
                // Thresholds of d: new nodes ahead of the previous plane iff
                // d > dip; previous nodes behind the new plane iff d > poke.
                let dip = r1_mm * beta.sin() * c1;
                let poke = r0_mm * beta.tan() * c0;
                let pad = 0.01 * r0_mm;
                let (lo, hi) = match kind {
                    Kind::Clear => {
                        let lo = 1.1 * dip.max(poke) + pad;
                        (lo, lo + 5.0)
                    }
                    Kind::NewBehind => (-r0_mm, 0.9 * dip - pad),
                    Kind::PreviousAhead => (1.1 * dip + pad, 0.9 * poke),
                };
                SectionPair {
                    kind,
                    r0_mm,
                    r1_mm,
                    beta,
                    gamma,
                    d_mm: lo + d_u * (hi - lo),
                    phase0,
                    phase1,
                    n0,
                    n1,
                    motion,
                }
            },
        )
}

proptest! {
    #![proptest_config(config(256))]

    /// The signed area of a counter-clockwise star-shaped polygon equals its
    /// fan area, is unchanged by a rotation and translation of the plane, and
    /// changes sign under a reflection (across a random line) or a reversal
    /// of the vertex order.
    #[test]
    fn signed_area_is_rigid_invariant_and_flips_under_reflection(
        poly in arb_star_polygon(),
        theta in 0.0..TAU,
        shift in [-100.0..100.0f64, -100.0..100.0],
        mirror_angle in 0.0..TAU,
        mirror_point in [-50.0..50.0f64, -50.0..50.0],
    ) {
        let v = poly.vertices();
        let truth = poly.fan_area();
        prop_assert!(truth > 0.0);
        let (s, c) = theta.sin_cos();
        let moved: Vec<[f64; 2]> = v
            .iter()
            .map(|p| [c * p[0] - s * p[1] + shift[0], s * p[0] + c * p[1] + shift[1]])
            .collect();
        // Reflection across the line through `mirror_point` with direction u:
        // p' = m + 2((p − m)·u)u − (p − m).
        let u = [mirror_angle.cos(), mirror_angle.sin()];
        let mirrored: Vec<[f64; 2]> = moved
            .iter()
            .map(|p| {
                let q = [p[0] - mirror_point[0], p[1] - mirror_point[1]];
                let along = q[0] * u[0] + q[1] * u[1];
                [
                    mirror_point[0] + 2.0 * along * u[0] - q[0],
                    mirror_point[1] + 2.0 * along * u[1] - q[1],
                ]
            })
            .collect();
        let mut reversed = moved.clone();
        reversed.reverse();

        // Shoelace rounding: N products of coordinates of size ≤ L.
        let extent = |p: &[[f64; 2]]| p.iter().map(|q| norm2(*q)).fold(0.0, f64::max);
        let l = extent(&v).max(extent(&moved)).max(extent(&mirrored));
        let tol = 1e-14 * v.len() as f64 * l * l;
        for (what, poly, sign) in [
            ("original", &v, 1.0),
            ("moved", &moved, 1.0),
            ("mirrored", &mirrored, -1.0),
            ("reversed", &reversed, -1.0),
        ] {
            let a = signed_area(poly);
            prop_assert!(
                (a - sign * truth).abs() <= tol,
                "{what}: area {a}, expected {} (tol {tol})",
                sign * truth
            );
            prop_assert_eq!(a > 0.0, sign > 0.0, "{} orientation", what);
        }
    }

    /// `check_crossing` of two consecutive circular sections gives the verdict
    /// that follows from the closed-form node distances (parallel or mildly
    /// tilted planes far enough apart: clear; the new ring dipping behind the
    /// previous plane: `NewBehindPrevious`; a wider previous ring poking
    /// ahead of a tilted new plane: `PreviousAheadOfNew`), and the same
    /// verdict after moving both planes and rings by one random rotation and
    /// translation.
    #[test]
    fn crossing_verdict_is_analytic_and_rigid_invariant(pair in arb_section_pair()) {
        let (ahead, poke) = pair.margins();
        // The construction keeps every node a clear distance from the other
        // plane, so rounding in the moved frame cannot flip a verdict.
        // (`poke` is not looked at once a new node is behind.)
        let margin = 1e-3 * pair.r0_mm;
        prop_assert!(
            ahead < -margin || (ahead > margin && poke.abs() > margin),
            "margins {ahead}, {poke}"
        );
        let expected = if ahead <= 0.0 {
            Some(Crossing::NewBehindPrevious)
        } else if poke >= 0.0 {
            Some(Crossing::PreviousAheadOfNew)
        } else {
            None
        };
        let built = match pair.kind {
            Kind::Clear => None,
            Kind::NewBehind => Some(Crossing::NewBehindPrevious),
            Kind::PreviousAhead => Some(Crossing::PreviousAheadOfNew),
        };
        prop_assert_eq!(expected, built, "construction of {:?}", pair.kind);

        let (p0, p1) = pair.planes();
        let (ring0, ring1) = pair.rings(&p0, &p1);
        prop_assert_eq!(check_crossing(&p0, &ring0, &p1, &ring1), expected);

        let m = pair.motion;
        let (q0, q1) = (m.plane(&p0), m.plane(&p1));
        let moved0: Vec<DVec3> = ring0.iter().map(|&p| m.point(p)).collect();
        let moved1: Vec<DVec3> = ring1.iter().map(|&p| m.point(p)).collect();
        prop_assert_eq!(check_crossing(&q0, &moved0, &q1, &moved1), expected);
    }
}
