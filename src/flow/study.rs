//! `lumenmesh flow`: flow through a finished mesh at each flow rate asked
//! for, laminar or k-ε (`flow.model`). Reads the output folder's ring log, adds the flow
//! extensions, builds the hex O-grid and its finite-volume mesh, solves
//! each flow rate (each from the previous one's solution), and writes
//! `OUT/flow/summary.json` and, per flow rate, `OUT/flow/q{Q}/profile.csv`,
//! `OUT/flow/q{Q}/fields.vtu` (cell p, U and wall shear stress, and k, ε,
//! νt and y⁺ for k-ε, for ParaView) and the OpenFOAM reference case of the same problem,
//! `OUT/flow/openfoam/q{Q}/` (`hil/flow_vs_openfoam.sh` runs it), and the
//! pictures of `flow::plots` (`pressure_along.svg`, `dp_vs_flow.svg`,
//! `q{Q}/sections.svg`).
//! Nothing of the mesh outputs is touched.

use std::path::Path;
use std::time::Instant;

use glam::DVec3;
use serde::Serialize;

use crate::core::config::{Config, FlowConfig, FlowModel, FlowScheme};
use crate::core::error::{Error, Result};
use crate::core::files;
use crate::export::vtu::{CellField, write_vtu_with};
use crate::flow::case::{
    developed_inlet, developed_turbulent_inlet, ring_areas_m2, ring_pressures, wall_shear_stress_pa,
};
use crate::flow::estimate::{Estimate, Fluid, estimate, reynolds};
use crate::flow::extend::with_extensions;
use crate::flow::foam_case::{FoamCase, FoamTurbulence, write_case};
use crate::flow::fvmesh::FvMesh;
use crate::flow::plots::{FitCurve, FlowPlots, RunPoint};
use crate::flow::simple::{Convergence, FlowState, LaminarCase, Scheme, solve, solve_k_epsilon};
use crate::flow::turbulence::{KEpsilon, Turbulence};
use crate::mesh::hex::HexMesh;
use crate::mesh::ringlog::{RingLine, RingSet};

/// One flow rate's result, as `summary.json` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct FlowRun {
    pub flow_ml_s: f64,
    pub model: &'static str,
    pub scheme: &'static str,
    /// The run's folder, relative to `flow/`.
    pub dir: String,
    /// The run's simpleFoam reference case (same mesh, fluid, inlet
    /// profile and boundary conditions), relative to `flow/`.
    pub openfoam_case: String,
    pub converged: bool,
    pub iterations: usize,
    /// Conjugate-gradient iterations of the pressure solves, per SIMPLE
    /// iteration (mean).
    pub pressure_cg_per_iteration: f64,
    pub mass_residual: f64,
    pub momentum_residual: f64,
    /// Area-weighted mean pressure at the first ring of the urethra minus
    /// at its last (the flow extensions left out), Pa.
    pub dp_pa: f64,
    /// The inlet patch's mean pressure minus the outlet's (extensions
    /// included), Pa.
    pub dp_patches_pa: f64,
    /// Reynolds numbers (hydraulic diameter 4A/P of the ring's section).
    pub reynolds_inlet: f64,
    pub reynolds_narrowest: f64,
    /// k-ε: the wall faces' first-cell y⁺, area-weighted mean and largest;
    /// `null` for laminar runs.
    pub y_plus_mean: Option<f64>,
    pub y_plus_max: Option<f64>,
    /// The 1-D estimate of the same drop (Poiseuille per ring plus
    /// Borda–Carnot at each widening), and its parts, Pa.
    pub estimate_dp_pa: f64,
    pub estimate_friction_pa: f64,
    pub estimate_expansion_pa: f64,
    /// The loss split of `dp_pa`: the frictional loss is the developed
    /// friction of the rings' own sections — laminar (Poiseuille,
    /// `estimate_friction_pa`) for a laminar run, turbulent (Colebrook's
    /// smooth-pipe friction factor at each ring's Reynolds number) for a
    /// k-ε run; the minor loss is the rest of the drop once the change of
    /// kinetic pressure ½ρ(U_last² − U_first²) is taken off: what the
    /// narrowing, the widening after it and the bends cost beyond
    /// friction, Pa.
    pub loss_friction_pa: f64,
    pub loss_minor_pa: f64,
    pub wall_s: f64,
    pub cells: usize,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct FlowSummary {
    pub density_kg_m3: f64,
    pub viscosity_pa_s: f64,
    /// Rings of the urethra mesh, and those the extensions added before it.
    pub rings: usize,
    pub inlet_extension_rings: usize,
    pub outlet_extension_rings: usize,
    /// Δp = a Q + b Q² over the converged runs (two or more).
    pub dp_fit: Option<DpFit>,
    pub runs: Vec<FlowRun>,
}

/// The ring log of a finished output folder: its whole lines.
fn read_rings(out_dir: &Path, n: usize) -> Result<RingSet> {
    let log = out_dir.join("rings.jsonl");
    let text = std::fs::read_to_string(&log).map_err(|e| {
        Error::bad_file(
            &log,
            format!("not a finished mesh output folder (no ring log: {e})"),
        )
    })?;
    // a last line without its newline is torn (CONTRACTS §4)
    let count = text.matches('\n').count();
    if count < 2 {
        return Err(Error::bad_file(
            &log,
            format!("{count} ring(s): a flow needs a mesh of at least two rings"),
        ));
    }
    RingSet::from_log(&log, count, n)
}

/// The smoothing σ the mesh in `out_dir` was made with, mm: its
/// report.json's `smoothing_sigma_mm` (CONTRACTS §5), else — no report (a
/// run that did not finish), an older one without the field, or one that
/// cannot be read, which is said — `fallback_mm` (the config's).
fn mesh_sigma_mm(out_dir: &Path, fallback_mm: f64) -> f64 {
    #[derive(serde::Deserialize)]
    struct MeshRun {
        smoothing_sigma_mm: Option<f64>,
    }
    let path = out_dir.join("report.json");
    let Ok(file) = std::fs::File::open(&path) else {
        return fallback_mm;
    };
    match serde_json::from_reader::<_, MeshRun>(std::io::BufReader::new(file)) {
        Ok(MeshRun {
            smoothing_sigma_mm: Some(s),
        }) if s.is_finite() && s >= 0.0 => s,
        Ok(_) => fallback_mm,
        Err(e) => {
            eprintln!(
                "lumenmesh: {}: not read ({e}); the smoothing σ is the config's, {fallback_mm} mm",
                path.display()
            );
            fallback_mm
        }
    }
}

/// The ring set with every ring resampled to `n` nodes by arc length from
/// its node 0 (so consecutive rings stay aligned): the flow mesh need not
/// be as fine around the tube as the surface mesh.
pub fn resample_rings(set: &RingSet, n: usize) -> RingSet {
    if n == set.nodes_per_ring {
        return RingSet {
            nodes_per_ring: n,
            rings: set.rings.clone(),
        };
    }
    let rings = set
        .rings
        .iter()
        .map(|line| {
            let pts: Vec<DVec3> = line.nodes.iter().map(|p| DVec3::from_array(*p)).collect();
            let m = pts.len();
            let seg: Vec<f64> = (0..m)
                .map(|i| (pts[(i + 1) % m] - pts[i]).length())
                .collect();
            let total: f64 = seg.iter().sum();
            let mut nodes = Vec::with_capacity(n);
            let (mut i, mut walked) = (0usize, 0.0);
            for k in 0..n {
                let target = total * k as f64 / n as f64;
                while i + 1 < m && walked + seg[i] < target {
                    walked += seg[i];
                    i += 1;
                }
                let t = ((target - walked) / seg[i].max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
                nodes.push((pts[i] + (pts[(i + 1) % m] - pts[i]) * t).to_array());
            }
            RingLine {
                ring: line.ring.clone(),
                nodes,
            }
        })
        .collect();
    RingSet {
        nodes_per_ring: n,
        rings,
    }
}

/// Runs every flow rate of `flows_ml_s` on the mesh of `out_dir`;
/// `progress` as it iterates.
///
/// # Errors
/// No ring log in `out_dir`; a flow rate that is not positive and finite;
/// the hex mesh cannot be built; the outputs cannot be written.
pub fn run_flow(
    out_dir: &Path,
    flows_ml_s: &[f64],
    cfg: &Config,
    progress: &mut dyn FnMut(&FlowProgress),
) -> Result<FlowSummary> {
    check_flows(flows_ml_s)?;
    let domain = FlowDomain::new(out_dir, cfg)?;
    let flow_dir = out_dir.join("flow");
    std::fs::create_dir_all(&flow_dir).map_err(|e| Error::io(&flow_dir, e))?;
    let mut state = FlowState::at_rest(&domain.mesh);
    let mut runs = Vec::new();
    let mut plots = FlowPlots::new(
        &domain.hex,
        &domain.extended,
        domain.urethra.clone(),
        &domain.set,
    )?;
    for (k, &q_ml_s) in flows_ml_s.iter().enumerate() {
        let mut dp_pa = f64::NAN;
        let urethra = domain.urethra.clone();
        let run = domain.run(&flow_dir, q_ml_s, cfg, &mut state, &mut |it, m, u, st| {
            // the drop so far, every DP_EVERY iterations (it costs a pass
            // over the faces)
            if it == 1 || it.is_multiple_of(DP_EVERY) {
                let p = ring_pressures(&domain.mesh, st);
                dp_pa = p[urethra.start] - p[urethra.end - 1];
            }
            progress(&FlowProgress {
                run: k,
                flow_ml_s: q_ml_s,
                iteration: it,
                mass_residual: m,
                momentum_residual: u,
                dp_pa,
            })
        })?;
        let point = RunPoint {
            flow_ml_s: run.flow_ml_s,
            dp_pa: run.dp_pa,
            converged: run.converged,
            model: run.model,
        };
        plots.add_run(&flow_dir.join(&run.dir), point, &domain.mesh, &state)?;
        runs.push(run);
    }
    let fc = &cfg.flow;
    let summary = FlowSummary {
        density_kg_m3: fc.density_kg_m3,
        viscosity_pa_s: fc.viscosity_pa_s,
        rings: domain.set.rings.len(),
        inlet_extension_rings: domain.urethra.start,
        outlet_extension_rings: domain.extended.rings.len() - domain.urethra.end,
        dp_fit: DpFit::of(&runs),
        runs,
    };
    files::write_json(&flow_dir.join("summary.json"), &summary)?;
    let fit = summary.dp_fit.as_ref().map(|f| FitCurve {
        a_pa_per_ml_s: f.a_pa_per_ml_s,
        b_pa_per_ml_s2: f.b_pa_per_ml_s2,
        r_squared: f.r_squared,
    });
    plots.write_summaries(&flow_dir, fit)?;
    Ok(summary)
}

/// How often the progress's pressure drop is brought up to date, SIMPLE
/// iterations.
const DP_EVERY: usize = 20;

/// Where a flow run stands, after each SIMPLE iteration.
#[derive(Debug, Clone, Copy)]
pub struct FlowProgress {
    /// The run's index in the flow rates.
    pub run: usize,
    pub flow_ml_s: f64,
    pub iteration: usize,
    pub mass_residual: f64,
    pub momentum_residual: f64,
    /// The urethra's pressure drop so far (as `dp_pa`), Pa: brought up to
    /// date every 20 iterations.
    pub dp_pa: f64,
}

/// At least one flow rate, each positive and finite.
fn check_flows(flows_ml_s: &[f64]) -> Result<()> {
    if flows_ml_s.is_empty() {
        return Err(Error::Config(
            "--flow-ml-s: give at least one flow rate".into(),
        ));
    }
    if let Some(q) = flows_ml_s.iter().find(|q| !(q.is_finite() && **q > 0.0)) {
        return Err(Error::Config(format!(
            "--flow-ml-s: {q} is not a flow rate (ml/s, > 0)"
        )));
    }
    Ok(())
}

/// The flow domain of a mesh: its rings (resampled), the rings with the
/// flow extensions, the hex O-grid on them and its finite-volume mesh.
struct FlowDomain {
    set: RingSet,
    extended: RingSet,
    hex: HexMesh,
    mesh: FvMesh,
    /// The urethra's rings among the extended set's.
    urethra: std::ops::Range<usize>,
    fluid: Fluid,
    scheme: Scheme,
    /// The developed laminar inlet profile for 1 m³/s (it scales with the
    /// flow: solved once for every flow rate), m/s.
    laminar_inlet_per_m3_s: Vec<glam::DVec3>,
}

impl FlowDomain {
    fn new(out_dir: &Path, cfg: &Config) -> Result<Self> {
        let fc = &cfg.flow;
        // the CFD domain's clean ends (no ring cut by the volume's edge, no
        // closing cap nor its dome, no end ring tilted across its neighbour)
        let all = read_rings(out_dir, cfg.ring.nodes_per_ring)?;
        let sigma_mm = mesh_sigma_mm(out_dir, cfg.field.sigma_mm);
        let (first, last, left_out) = crate::mesh::hex::domain::clean_ends(&all, sigma_mm);
        for why in &left_out {
            eprintln!("lumenmesh: flow domain: {why}: left out");
        }
        let clean = RingSet {
            nodes_per_ring: all.nodes_per_ring,
            rings: all.rings[first..last].to_vec(),
        };
        let set = resample_rings(&clean, fc.nodes_per_ring);
        let [in_d, out_d] = fc.extension_diameters;
        let (extended, inlet_rings) = with_extensions(&set, in_d, out_d, cfg.snake.spacing_mm)?;
        let hex = crate::mesh::hex::build(&extended, &cfg.hex)?;
        let mesh = FvMesh::from_hex(&hex);
        mesh.sanity_check()
            .map_err(|e| Error::Study(format!("flow mesh: {e}")))?;
        Ok(FlowDomain {
            laminar_inlet_per_m3_s: developed_inlet(&mesh, &extended, 1.0),
            urethra: inlet_rings..inlet_rings + set.rings.len(),
            set,
            extended,
            hex,
            mesh,
            fluid: Fluid {
                density_kg_m3: fc.density_kg_m3,
                viscosity_pa_s: fc.viscosity_pa_s,
            },
            scheme: match fc.scheme {
                FlowScheme::Hybrid => Scheme::Hybrid,
                FlowScheme::LinearUpwind => Scheme::LinearUpwind,
            },
        })
    }

    /// The model of flow rate `q_ml_s`: the config's, or for `auto` k-ε
    /// where the inlet's or the narrowest ring's Reynolds number passes
    /// `flow.transition_re` (`rings_re`: the rings' largest, which is the
    /// narrowest ring's unless a flattened ring has a longer perimeter).
    fn model_at(&self, q_ml_s: f64, rings_re: f64, fc: &FlowConfig) -> FlowModel {
        match fc.model {
            FlowModel::Auto => {
                let inlet_re = reynolds(&self.set.rings[0].ring, q_ml_s, self.fluid);
                if inlet_re.max(rings_re) > fc.transition_re {
                    FlowModel::KEpsilon
                } else {
                    FlowModel::Laminar
                }
            }
            m => m,
        }
    }

    /// The k-ε inputs at volume flow `q_m3_s` over the inlet faces
    /// `inlet` (their count): uniform k and ε from the config's intensity
    /// and mixing length, at the first ring's mean speed and hydraulic
    /// diameter.
    fn turbulence(&self, q_m3_s: f64, inlet: usize, fc: &FlowConfig) -> Turbulence {
        let first = &self.extended.rings[0].ring;
        let area_m2 = first.area_mm2 * 1e-6;
        let d_h_m = 4.0 * first.area_mm2 / first.perimeter_mm.max(f64::MIN_POSITIVE) * 1e-3;
        Turbulence::uniform(
            KEpsilon::default(),
            inlet,
            q_m3_s / area_m2,
            fc.turbulence_intensity,
            fc.mixing_length_diameters * d_h_m,
            fc.relax_turbulence,
        )
    }

    /// One flow rate: its OpenFOAM case, the solve from `state` (the
    /// previous rate's solution), its profile and its summary entry.
    fn run(
        &self,
        flow_dir: &Path,
        q_ml_s: f64,
        cfg: &Config,
        state: &mut FlowState,
        progress: &mut dyn FnMut(usize, f64, f64, &FlowState),
    ) -> Result<FlowRun> {
        let (fc, mesh, urethra) = (&cfg.flow, &self.mesh, &self.urethra);
        let t = Instant::now();
        let q_m3_s = q_ml_s * 1e-6;
        let (set, fluid) = (&self.set, self.fluid);
        let est = estimate(set, q_ml_s, fluid)?;
        let model = self.model_at(q_ml_s, est.reynolds_max, fc);
        let turbulent = model == FlowModel::KEpsilon;
        let case = LaminarCase {
            mesh,
            density_kg_m3: fc.density_kg_m3,
            viscosity_pa_s: fc.viscosity_pa_s,
            inlet_velocity_m_s: if turbulent {
                developed_turbulent_inlet(mesh, &self.extended, q_m3_s)
            } else {
                self.laminar_inlet_per_m3_s
                    .iter()
                    .map(|u| *u * q_m3_s)
                    .collect()
            },
            scheme: self.scheme,
            relax_velocity: fc.relax_velocity,
            relax_pressure: fc.relax_pressure,
            tolerance: fc.tolerance,
            max_iterations: fc.max_iterations as usize,
        };
        let turb = turbulent.then(|| self.turbulence(q_m3_s, case.inlet_velocity_m_s.len(), fc));
        let openfoam_case = format!("openfoam/q{q_ml_s}");
        write_case(
            &flow_dir.join(&openfoam_case),
            &FoamCase {
                hex: &self.hex,
                inlet_velocity_m_s: &case.inlet_velocity_m_s,
                density_kg_m3: fc.density_kg_m3,
                viscosity_pa_s: fc.viscosity_pa_s,
                scheme: self.scheme,
                relax_velocity: fc.relax_velocity,
                relax_pressure: fc.relax_pressure,
                max_iterations: case.max_iterations,
                turbulence: turb.as_ref().map(|t| FoamTurbulence {
                    inlet_k_m2_s2: &t.inlet_k_m2_s2,
                    inlet_epsilon_m2_s3: &t.inlet_epsilon_m2_s3,
                    relax: t.relax,
                }),
            },
        )?;
        let conv = match &turb {
            Some(turb) => solve_k_epsilon(&case, turb, state, progress),
            None => solve(&case, state, progress),
        };
        report_convergence(q_ml_s, &conv);
        let p = ring_pressures(mesh, state);
        let dir = format!("q{q_ml_s}");
        let run_dir = flow_dir.join(&dir);
        std::fs::create_dir_all(&run_dir).map_err(|e| Error::io(&run_dir, e))?;
        write_profile(
            &run_dir.join("profile.csv"),
            set,
            urethra.start,
            &p,
            mesh,
            q_m3_s,
            fluid,
        )?;
        self.write_fields(&run_dir.join("fields.vtu"), state, fc)?;
        Ok(self.summary_of(
            q_ml_s,
            turbulent,
            &conv,
            &p,
            &est,
            state,
            t.elapsed().as_secs_f64(),
            openfoam_case,
        ))
    }

    /// A run's `summary.json` entry from its solve and ring pressures `p`.
    #[allow(clippy::too_many_arguments)]
    fn summary_of(
        &self,
        q_ml_s: f64,
        turbulent: bool,
        conv: &Convergence,
        p: &[f64],
        est: &Estimate,
        state: &FlowState,
        wall_s: f64,
        openfoam_case: String,
    ) -> FlowRun {
        let (mesh, urethra, set, fluid) = (&self.mesh, &self.urethra, &self.set, self.fluid);
        let dp_pa = p[urethra.start] - p[urethra.end - 1];
        let friction_pa = if turbulent {
            est.friction_turbulent_pa
        } else {
            est.friction_pa
        };
        let y_plus = state.turbulence.as_ref().and_then(|t| t.wall_y_plus(mesh));
        FlowRun {
            flow_ml_s: q_ml_s,
            model: if turbulent { "k-epsilon" } else { "laminar" },
            scheme: match self.scheme {
                Scheme::Hybrid => "hybrid",
                Scheme::LinearUpwind => "linear-upwind",
            },
            dir: format!("q{q_ml_s}"),
            openfoam_case,
            converged: conv.converged,
            iterations: conv.iterations,
            pressure_cg_per_iteration: conv.pressure_iterations as f64
                / conv.iterations.max(1) as f64,
            mass_residual: conv.mass_residual,
            momentum_residual: conv.momentum_residual,
            dp_pa,
            dp_patches_pa: p[0] - p[p.len() - 1],
            reynolds_inlet: reynolds(&set.rings[0].ring, q_ml_s, fluid),
            reynolds_narrowest: est.reynolds_narrowest,
            y_plus_mean: y_plus.map(|y| y.0),
            y_plus_max: y_plus.map(|y| y.1),
            estimate_dp_pa: est.dp_pa,
            estimate_friction_pa: est.friction_pa,
            estimate_expansion_pa: est.expansion_pa,
            loss_friction_pa: friction_pa,
            loss_minor_pa: dp_pa - friction_pa - est.kinetic_pa,
            wall_s,
            cells: mesh.cells(),
        }
    }

    /// `fields.vtu`: cell p, U and wall shear stress; k, ε, νt and the
    /// wall cells' y⁺ of a k-ε run.
    fn write_fields(&self, path: &Path, state: &FlowState, fc: &FlowConfig) -> Result<()> {
        let mesh = &self.mesh;
        let u: Vec<f64> = state
            .velocity_m_s
            .iter()
            .flat_map(|v| v.to_array())
            .collect();
        let tau = wall_shear_stress_pa(mesh, state, fc.viscosity_pa_s, fc.density_kg_m3);
        let scalar = |name, values| CellField {
            name,
            components: 1,
            values,
        };
        let mut fields = vec![
            scalar("p_pa", &state.pressure_pa),
            CellField {
                name: "U_m_s",
                components: 3,
                values: &u,
            },
            scalar("wall_shear_stress_pa", &tau),
        ];
        let y_plus;
        if let Some(t) = &state.turbulence {
            // per cell: its wall faces' largest y⁺, 0 off the wall
            let mut y = vec![0.0; mesh.cells()];
            for f in mesh.internal_faces..mesh.faces() {
                let c = mesh.owner[f] as usize;
                y[c] = f64::max(y[c], t.y_plus[f - mesh.internal_faces]);
            }
            y_plus = y;
            fields.push(scalar("k_m2_s2", &t.k_m2_s2));
            fields.push(scalar("epsilon_m2_s3", &t.epsilon_m2_s3));
            fields.push(scalar("nut_m2_s", &t.nut_m2_s));
            fields.push(scalar("y_plus", &y_plus));
        }
        write_vtu_with(&self.hex, path, &fields)
    }
}

/// The pressure drop's fit over the flow rates, Δp = a Q + b Q² (least
/// squares through the origin): `a` the viscous part, `b` the inertial
/// one, as a stenosis's Δp(Q) is usually described. Present with two or
/// more converged flow rates.
#[derive(Debug, Clone, Serialize)]
pub struct DpFit {
    /// Pa per (ml/s).
    pub a_pa_per_ml_s: f64,
    /// Pa per (ml/s)².
    pub b_pa_per_ml_s2: f64,
    /// The coefficient of determination of the fit.
    pub r_squared: f64,
}

impl DpFit {
    fn of(runs: &[FlowRun]) -> Option<DpFit> {
        let pts: Vec<(f64, f64)> = runs
            .iter()
            .filter(|r| r.converged)
            .map(|r| (r.flow_ml_s, r.dp_pa))
            .collect();
        Self::fit(&pts)
    }

    /// The least-squares fit of `(q, dp)` points, q in ml/s and dp in Pa;
    /// `None` with fewer than two points or flow rates that do not tell a
    /// from b.
    pub fn fit(pts: &[(f64, f64)]) -> Option<DpFit> {
        if pts.len() < 2 {
            return None;
        }
        // normal equations of min Σ (a q + b q² − dp)²
        let (mut s2, mut s3, mut s4, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &(q, dp) in pts {
            s2 += q * q;
            s3 += q * q * q;
            s4 += q * q * q * q;
            y1 += q * dp;
            y2 += q * q * dp;
        }
        let det = s2 * s4 - s3 * s3;
        if det.abs() <= f64::EPSILON * s2 * s4 {
            return None;
        }
        let a = (y1 * s4 - y2 * s3) / det;
        let b = (s2 * y2 - s3 * y1) / det;
        let mean = pts.iter().map(|p| p.1).sum::<f64>() / pts.len() as f64;
        let ss_tot: f64 = pts.iter().map(|p| (p.1 - mean).powi(2)).sum();
        let ss_res: f64 = pts
            .iter()
            .map(|&(q, dp)| (a * q + b * q * q - dp).powi(2))
            .sum();
        Some(DpFit {
            a_pa_per_ml_s: a,
            b_pa_per_ml_s2: b,
            r_squared: if ss_tot > 0.0 {
                1.0 - ss_res / ss_tot
            } else {
                1.0
            },
        })
    }
}

/// A run that did not converge says so on stderr too (and in the summary).
fn report_convergence(q_ml_s: f64, c: &Convergence) {
    if !c.converged {
        eprintln!(
            "lumenmesh: flow {q_ml_s} ml/s NOT CONVERGED after {} iterations (mass residual {:.2e}, momentum {:.2e})",
            c.iterations, c.mass_residual, c.momentum_residual
        );
    }
}

/// `profile.csv`: a row per ring of the urethra mesh (`set`, whose first
/// ring is ring `first` of the flow mesh).
fn write_profile(
    path: &Path,
    set: &RingSet,
    first: usize,
    p: &[f64],
    mesh: &FvMesh,
    q_m3_s: f64,
    fluid: Fluid,
) -> Result<()> {
    let area = ring_areas_m2(mesh);
    files::write_atomic(path, |w| {
        writeln!(
            w,
            "ring,arc_length_mm,area_mm2,p_mean_pa,u_mean_m_s,reynolds"
        )?;
        for (k, line) in set.rings.iter().enumerate() {
            let (e, r) = (&line.ring, first + k);
            writeln!(
                w,
                "{},{},{},{},{},{}",
                e.index,
                e.arc_length_mm,
                area[r] * 1e6,
                p[r],
                q_m3_s / area[r],
                reynolds(e, q_m3_s * 1e6, fluid)
            )?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    /// The σ of the closing caps' domes is the mesh run's, from its
    /// report, and the config's only where the report does not say.
    #[test]
    fn the_domes_sigma_is_the_mesh_runs() {
        let dir = tempfile::tempdir().unwrap();
        let report = dir.path().join("report.json");
        assert_eq!(super::mesh_sigma_mm(dir.path(), 0.5), 0.5, "no report");
        std::fs::write(
            &report,
            r#"{"nodes_per_ring": 32, "smoothing_sigma_mm": 0.7}"#,
        )
        .unwrap();
        assert_eq!(super::mesh_sigma_mm(dir.path(), 0.5), 0.7);
        std::fs::write(&report, r#"{"nodes_per_ring": 32}"#).unwrap();
        assert_eq!(
            super::mesh_sigma_mm(dir.path(), 0.5),
            0.5,
            "an older report"
        );
        std::fs::write(&report, "{torn").unwrap();
        assert_eq!(super::mesh_sigma_mm(dir.path(), 0.4), 0.4, "a torn report");
    }

    use super::*;

    fn run_at(q: f64, dp: f64, converged: bool) -> FlowRun {
        FlowRun {
            flow_ml_s: q,
            model: "laminar",
            scheme: "hybrid",
            dir: String::new(),
            openfoam_case: String::new(),
            converged,
            iterations: 1,
            pressure_cg_per_iteration: 0.0,
            mass_residual: 0.0,
            momentum_residual: 0.0,
            dp_pa: dp,
            dp_patches_pa: dp,
            reynolds_inlet: 0.0,
            reynolds_narrowest: 0.0,
            y_plus_mean: None,
            y_plus_max: None,
            estimate_dp_pa: 0.0,
            estimate_friction_pa: 0.0,
            estimate_expansion_pa: 0.0,
            loss_friction_pa: 0.0,
            loss_minor_pa: 0.0,
            wall_s: 0.0,
            cells: 0,
        }
    }

    /// Drops that are exactly a Q + b Q² give back a and b and R² = 1; a
    /// run that did not converge is left out; one rate gives no fit.
    #[test]
    fn the_fit_recovers_a_viscous_and_an_inertial_part() {
        let (a, b) = (3.5, 0.8);
        let mut runs: Vec<FlowRun> = [2.0, 5.0, 10.0, 15.0, 20.0]
            .iter()
            .map(|&q| run_at(q, a * q + b * q * q, true))
            .collect();
        runs.push(run_at(7.0, 1e6, false));
        let fit = DpFit::of(&runs).unwrap();
        assert!((fit.a_pa_per_ml_s - a).abs() < 1e-9, "{fit:?}");
        assert!((fit.b_pa_per_ml_s2 - b).abs() < 1e-9, "{fit:?}");
        assert!((fit.r_squared - 1.0).abs() < 1e-12, "{fit:?}");
        assert!(DpFit::of(&runs[..1]).is_none());
    }

    /// Resampling keeps node 0, spaces the nodes evenly by arc length on
    /// the ring's polygon, and keeps each ring's figures.
    #[test]
    fn resampling_keeps_node_zero_and_the_spacing() {
        let set = crate::mesh::hex::tests::cylinder(100, 3, 3.0, 2.0);
        let r = resample_rings(&set, 32);
        assert_eq!(r.nodes_per_ring, 32);
        for (a, b) in set.rings.iter().zip(&r.rings) {
            assert_eq!(a.nodes[0], b.nodes[0]);
            assert_eq!(a.ring.index, b.ring.index);
            assert_eq!(b.nodes.len(), 32);
            let n: Vec<DVec3> = b.nodes.iter().map(|p| DVec3::from_array(*p)).collect();
            let d: Vec<f64> = (0..32).map(|i| (n[(i + 1) % 32] - n[i]).length()).collect();
            let (lo, hi) = d
                .iter()
                .fold((f64::MAX, 0f64), |(l, h), &x| (l.min(x), h.max(x)));
            assert!(hi / lo < 1.01, "spacing {lo}..{hi}");
        }
    }
}
