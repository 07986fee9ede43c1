//! One laminar flow problem on a ring set: the developed inlet profile,
//! the solve, and what a urologist reads off it — the area-weighted mean
//! pressure on every ring and the pressure drop between two rings.

use glam::{DVec2, DVec3};

use crate::flow::fvmesh::{Boundary, FvMesh};
use crate::flow::simple::FlowState;
use crate::mesh::ringlog::RingSet;

/// Distance from `p` to the closed polygon `poly` (2-D), mm or m alike.
fn distance_to_polygon(p: DVec2, poly: &[DVec2]) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let ab = b - a;
        let t = ((p - a).dot(ab) / ab.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
        best = best.min((p - (a + ab * t)).length());
    }
    best
}

/// The developed laminar inlet profile for a volume flow `flow_m3_s`: on
/// each inlet face, along the inward normal, the fully developed laminar
/// velocity of the inlet section, solved on the mesh's own section cells
/// (`flow::developed`: Hagen–Poiseuille's parabola in a circle, the
/// right profile of an ellipse or any other section), scaled so that the
/// faces carry exactly `flow_m3_s`. Where the section cannot be solved
/// (no wall next to the inlet), a parabola in the wall distance stands in.
/// In the order of the mesh's inlet faces.
pub fn developed_inlet(mesh: &FvMesh, set: &RingSet, flow_m3_s: f64) -> Vec<DVec3> {
    match crate::flow::developed::developed_shape(mesh) {
        Some(shape) => scaled_inlet(mesh, &shape, flow_m3_s),
        None => inlet_profile(mesh, set, flow_m3_s, &|x| {
            let y = 1.0 - x;
            1.0 - y * y
        }),
    }
}

/// The developed turbulent inlet profile: the 1/7 power law in the wall
/// distance, `u = U (δ/δ_max)^{1/7}` (Nikuradse's smooth pipes near
/// Re 10⁵; its bulk-to-centre ratio 0.82 is that of developed flow at
/// Re 10⁴–10⁵), scaled so that the faces carry exactly `flow_m3_s`. In the
/// order of the mesh's inlet faces.
pub fn developed_turbulent_inlet(mesh: &FvMesh, set: &RingSet, flow_m3_s: f64) -> Vec<DVec3> {
    inlet_profile(mesh, set, flow_m3_s, &|x| x.max(0.0).powf(1.0 / 7.0))
}

/// The inlet faces' velocities of `shape(δ/δ_max)` along the inward
/// normal, δ the face centre's distance to the first ring's wall, scaled
/// to carry `flow_m3_s`.
fn inlet_profile(
    mesh: &FvMesh,
    set: &RingSet,
    flow_m3_s: f64,
    shape: &dyn Fn(f64) -> f64,
) -> Vec<DVec3> {
    let first = &set.rings[0];
    let centre_m = DVec3::from_array(first.ring.center) * 1e-3;
    let normal = DVec3::from_array(first.ring.normal).normalize_or_zero();
    let e1 = crate::core::geometry::any_perpendicular(normal);
    let e2 = normal.cross(e1);
    let to_plane = |p: DVec3| {
        let d = p - centre_m;
        DVec2::new(d.dot(e1), d.dot(e2))
    };
    let wall: Vec<DVec2> = first
        .nodes
        .iter()
        .map(|n| to_plane(DVec3::from_array(*n) * 1e-3))
        .collect();
    let depth: Vec<f64> = mesh
        .inlet_faces()
        .map(|f| distance_to_polygon(to_plane(mesh.face_centre_m[f]), &wall))
        .collect();
    let depth_max = depth
        .iter()
        .cloned()
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let shape: Vec<f64> = depth.iter().map(|d| shape(d / depth_max)).collect();
    scaled_inlet(mesh, &shape, flow_m3_s)
}

/// The inlet faces' velocities along the inward normal of the speeds
/// `shape` (one per inlet face, in their order), scaled to carry
/// `flow_m3_s`.
fn scaled_inlet(mesh: &FvMesh, shape: &[f64], flow_m3_s: f64) -> Vec<DVec3> {
    // the flow the unscaled profile carries: Σ shape |S| (inward)
    let carried: f64 = mesh
        .inlet_faces()
        .zip(shape)
        .map(|(f, s)| s * mesh.face_area_m2[f].length())
        .sum();
    let scale = flow_m3_s / carried.max(f64::MIN_POSITIVE);
    mesh.inlet_faces()
        .zip(shape)
        .map(|(f, s)| -mesh.face_area_m2[f].normalize_or_zero() * (s * scale))
        .collect()
}

/// Per ring of the mesh: the area-weighted mean pressure over the faces on
/// it (internal faces interpolated between their two cells; inlet faces
/// the owner's value, zero-gradient; outlet faces the fixed 0), Pa.
pub fn ring_pressures(mesh: &FvMesh, state: &FlowState) -> Vec<f64> {
    let mut sum = vec![0.0; mesh.rings];
    let mut area = vec![0.0; mesh.rings];
    for f in 0..mesh.faces() {
        let r = mesh.face_ring[f];
        if r == u32::MAX {
            continue;
        }
        let o = mesh.owner[f] as usize;
        let p = if f < mesh.internal_faces {
            let n = mesh.neighbour[f] as usize;
            // faces on a ring are (nearly) halfway between their cells
            0.5 * (state.pressure_pa[o] + state.pressure_pa[n])
        } else if mesh.boundary[f - mesh.internal_faces] == Boundary::Outlet {
            0.0
        } else {
            state.pressure_pa[o]
        };
        let a = mesh.face_area_m2[f].length();
        sum[r as usize] += p * a;
        area[r as usize] += a;
    }
    sum.iter()
        .zip(&area)
        .map(|(s, a)| if *a > 0.0 { s / a } else { f64::NAN })
        .collect()
}

/// Per ring of the mesh: the mean total pressure p + ½ρ|u|² over the faces
/// on it, weighted by their mass flux along the tube, Pa. Times the flow
/// rate, the fall of this mean from one ring to another is the mechanical
/// energy the flow dissipates between them (steady, incompressible, no
/// body force), whatever the profiles: what a loss is measured by. Face
/// values as [`ring_pressures`] takes them (the velocity the two cells'
/// mean; on the inlet and outlet the owner's).
pub fn ring_total_pressures(mesh: &FvMesh, state: &FlowState, density_kg_m3: f64) -> Vec<f64> {
    let mut energy = vec![0.0; mesh.rings];
    let mut mass = vec![0.0; mesh.rings];
    for f in 0..mesh.faces() {
        let r = mesh.face_ring[f];
        if r == u32::MAX {
            continue;
        }
        let o = mesh.owner[f] as usize;
        // faces on a ring point downstream, but for the inlet's (out of
        // the domain)
        let (p, u, along) = if f < mesh.internal_faces {
            let n = mesh.neighbour[f] as usize;
            (
                0.5 * (state.pressure_pa[o] + state.pressure_pa[n]),
                0.5 * (state.velocity_m_s[o] + state.velocity_m_s[n]),
                1.0,
            )
        } else if mesh.boundary[f - mesh.internal_faces] == Boundary::Outlet {
            (0.0, state.velocity_m_s[o], 1.0)
        } else {
            (state.pressure_pa[o], state.velocity_m_s[o], -1.0)
        };
        let m = along * state.mass_flux_kg_s[f];
        energy[r as usize] += m * (p + 0.5 * density_kg_m3 * u.length_squared());
        mass[r as usize] += m;
    }
    energy
        .iter()
        .zip(&mass)
        .map(|(e, m)| if *m != 0.0 { e / m } else { f64::NAN })
        .collect()
}

/// Per ring of the mesh: its section area, the summed area of the faces
/// on it, m².
pub fn ring_areas_m2(mesh: &FvMesh) -> Vec<f64> {
    let mut area = vec![0.0; mesh.rings];
    for f in 0..mesh.faces() {
        let r = mesh.face_ring[f];
        if r != u32::MAX {
            area[r as usize] += mesh.face_area_m2[f].length();
        }
    }
    area
}

/// Per cell: the wall shear stress (μ + ρ νt,w) |u_t| / d on its wall
/// faces (area-weighted over them; u_t the cell velocity's part along the
/// wall, d the cell centre's distance to the face, νt,w the k-ε wall
/// function's eddy viscosity, 0 in laminar flow), Pa; 0 in cells off the
/// wall.
pub fn wall_shear_stress_pa(
    mesh: &FvMesh,
    state: &FlowState,
    viscosity_pa_s: f64,
    density_kg_m3: f64,
) -> Vec<f64> {
    let mut tau_area = vec![0.0; mesh.cells()];
    let mut area = vec![0.0; mesh.cells()];
    for f in mesh.internal_faces..mesh.faces() {
        if mesh.boundary[f - mesh.internal_faces] != Boundary::Wall {
            continue;
        }
        let o = mesh.owner[f] as usize;
        let s = mesh.face_area_m2[f];
        let n = s.normalize_or_zero();
        let u = state.velocity_m_s[o];
        let tangential = u - n * u.dot(n);
        let d = (mesh.face_centre_m[f] - mesh.cell_centre_m[o]).dot(n);
        let nut_w = state
            .turbulence
            .as_ref()
            .map_or(0.0, |t| t.boundary_nut_m2_s[f - mesh.internal_faces]);
        if d > 0.0 {
            let mu_w = viscosity_pa_s + density_kg_m3 * nut_w;
            tau_area[o] += mu_w * tangential.length() / d * s.length();
            area[o] += s.length();
        }
    }
    tau_area
        .iter()
        .zip(&area)
        .map(|(t, a)| if *a > 0.0 { t / a } else { 0.0 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::config::HexConfig;
    use crate::flow::estimate::colebrook_smooth;
    use crate::flow::simple::{LaminarCase, Scheme, solve, solve_k_epsilon};
    use crate::flow::turbulence::{KEpsilon, Turbulence};
    use crate::mesh::hex::{build, tests::cylinder};

    /// Laminar flow in a straight pipe against Hagen–Poiseuille from the
    /// mesh's own section areas: Δp/L = 8 π μ Q / A², on an O-grid 24 cells
    /// across at Re 100 and 1000, within 1 % over the whole pipe but its
    /// first and last two diameters (the inlet carries the discrete
    /// developed profile: no development length). The three-level
    /// refinement study is `examples/flow_validation.rs`.
    #[test]
    fn straight_pipe_gives_hagen_poiseuille() {
        let (radius_mm, len_mm) = (3.0, 30.0);
        let set = cylinder(32, 31, radius_mm, len_mm);
        let hex_cfg = HexConfig {
            radial_layers: 8,
            ..HexConfig::default()
        };
        let hex = build(&set, &hex_cfg).unwrap();
        let mesh = FvMesh::from_hex(&hex);
        let (rho, mu) = (1000.0, 1e-3);
        let area = ring_areas_m2(&mesh);
        let a_mid = area[15];
        let d_m = 2.0 * radius_mm * 1e-3;
        for (re, scheme) in [
            (100.0, Scheme::Hybrid),
            (100.0, Scheme::LinearUpwind),
            (1000.0, Scheme::LinearUpwind),
        ] {
            // Re = ρ U D / μ
            let u_mean = re * mu / (rho * d_m);
            let q = u_mean * a_mid;
            let case = LaminarCase {
                mesh: &mesh,
                density_kg_m3: rho,
                viscosity_pa_s: mu,
                inlet_velocity_m_s: developed_inlet(&mesh, &set, q),
                scheme,
                relax_velocity: 0.7,
                relax_pressure: 0.3,
                tolerance: 1e-4,
                max_iterations: 3000,
            };
            let mut st = FlowState::at_rest(&mesh);
            let conv = solve(&case, &mut st, &mut |_, _, _, _| {});
            assert!(conv.converged, "{scheme:?}: {conv:?}");
            let p = ring_pressures(&mesh, &st);
            let (a, b) = (3, 27);
            let length_m = (b - a) as f64 * len_mm / 30.0 * 1e-3;
            let mean_area = area[a..=b].iter().sum::<f64>() / (b - a + 1) as f64;
            let want = 8.0 * std::f64::consts::PI * mu * q * length_m / (mean_area * mean_area);
            let got = p[a] - p[b];
            let err = (got - want) / want;
            assert!(
                err.abs() < 0.01,
                "Re {re} {scheme:?}: Δp {got:.6} Pa vs Hagen–Poiseuille {want:.6} Pa ({:+.2} %)",
                100.0 * err
            );
            // the total pressure stands above the static by the Poiseuille
            // profile's kinetic pressure, α ½ρU² with α = 2 (the 24-cell
            // section's flux-weighted mean comes within 1 %)
            let pt = ring_total_pressures(&mesh, &st, rho);
            let kinetic = pt[15] - p[15];
            let want_kinetic = 2.0 * 0.5 * rho * (q / a_mid).powi(2);
            assert!(
                ((kinetic - want_kinetic) / want_kinetic).abs() < 0.03,
                "{scheme:?}: total − static {kinetic:.3e} Pa vs α ½ρU² {want_kinetic:.3e} Pa"
            );
            // the wall shear stress of Poiseuille flow, 4 μ U / R, on the
            // wall cells of the middle section (first order in the wall
            // cell's height: within 10 %)
            let tau = wall_shear_stress_pa(&mesh, &st, mu, rho);
            let c2 = hex.cells_per_section;
            let mid: Vec<f64> = (15 * c2..16 * c2)
                .map(|c| tau[c])
                .filter(|t| *t > 0.0)
                .collect();
            let tau_mean = mid.iter().sum::<f64>() / mid.len() as f64;
            let tau_want = 4.0 * mu * (q / a_mid) / (radius_mm * 1e-3);
            assert!(
                ((tau_mean - tau_want) / tau_want).abs() < 0.1,
                "{scheme:?}: wall shear {tau_mean:.5} Pa vs {tau_want:.5} Pa"
            );
        }
    }

    /// Developed turbulent flow in a smooth pipe at Re 10,000 (30 D long,
    /// 12 cells across): the friction factor of the last third within 5 %
    /// of Colebrook's, the first cell above the sublayer (log-law wall),
    /// the centreline faster than the bulk by about a fifth. The 60 D
    /// study at Re 5,000–20,000 is `examples/turbulent_pipe.rs`.
    #[test]
    fn turbulent_pipe_friction_follows_colebrook() {
        let (d_m, rho, mu, re) = (0.006, 1000.0, 1e-3, 10_000.0);
        let rings = 61;
        let set = cylinder(16, rings, 3.0, 180.0);
        let cfg = HexConfig {
            radial_layers: 4,
            wall_growth: 1.0,
            ..HexConfig::default()
        };
        let hex = build(&set, &cfg).unwrap();
        let mesh = FvMesh::from_hex(&hex);
        let u_bulk = re * mu / (rho * d_m);
        let inlet = developed_turbulent_inlet(&mesh, &set, u_bulk * ring_areas_m2(&mesh)[0]);
        let model = KEpsilon::default();
        let turb = Turbulence::uniform(model, inlet.len(), u_bulk, 0.05, 0.07 * d_m, 0.7);
        let case = LaminarCase {
            mesh: &mesh,
            density_kg_m3: rho,
            viscosity_pa_s: mu,
            inlet_velocity_m_s: inlet,
            scheme: Scheme::LinearUpwind,
            relax_velocity: 0.7,
            relax_pressure: 0.3,
            tolerance: 1e-4,
            max_iterations: 2000,
        };
        let mut st = FlowState::at_rest(&mesh);
        let conv = solve_k_epsilon(&case, &turb, &mut st, &mut |_, _, _, _| {});
        assert!(conv.converged, "{conv:?}");
        let p = ring_pressures(&mesh, &st);
        let (a, b) = (40, 55);
        let grad = (p[a] - p[b]) / ((b - a) as f64 * 0.003);
        let f = grad * d_m / (0.5 * rho * u_bulk * u_bulk);
        let want = colebrook_smooth(re);
        assert!(
            ((f - want) / want).abs() < 0.05,
            "f {f:.5} vs Colebrook {want:.5}"
        );
        let fields = st.turbulence.as_ref().unwrap();
        let (y_mean, _) = fields.wall_y_plus(&mesh).unwrap();
        assert!(y_mean > model.y_plus_lam(), "y+ {y_mean}");
        let c2 = hex.cells_per_section;
        let uc = (50 * c2..51 * c2)
            .map(|c| st.velocity_m_s[c].length())
            .fold(0.0, f64::max);
        assert!((1.1..1.3).contains(&(uc / u_bulk)), "Uc/Ub {}", uc / u_bulk);
        assert!(fields.k_m2_s2.iter().all(|k| *k > 0.0 && k.is_finite()));
    }
}
