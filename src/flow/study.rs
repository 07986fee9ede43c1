//! `lumenmesh flow`: laminar flow through a finished mesh at each flow
//! rate asked for. Reads the output folder's ring log, adds the flow
//! extensions, builds the hex O-grid and its finite-volume mesh, solves
//! each flow rate (each from the previous one's solution), and writes
//! `OUT/flow/summary.json` and, per flow rate, `OUT/flow/q{Q}/profile.csv`.
//! Nothing of the mesh outputs is touched.

use std::path::Path;
use std::time::Instant;

use glam::DVec3;
use serde::Serialize;

use crate::core::config::{Config, FlowScheme};
use crate::core::error::{Error, Result};
use crate::core::files;
use crate::flow::case::{developed_inlet, ring_areas_m2, ring_pressures};
use crate::flow::estimate::{Fluid, estimate};
use crate::flow::extend::with_extensions;
use crate::flow::fvmesh::FvMesh;
use crate::flow::simple::{Convergence, FlowState, LaminarCase, Scheme, solve};
use crate::mesh::ringlog::{RingLine, RingSet};

/// Nodes per ring of the flow mesh: 32 gives an O-grid 8 + 2 × 8 = 24
/// cells across at the default 8 radial layers, within 1.4 % of
/// Hagen–Poiseuille on a straight pipe (`examples/flow_validation.rs`).
pub const FLOW_NODES_PER_RING: usize = 32;

/// One flow rate's result, as `summary.json` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct FlowRun {
    pub flow_ml_s: f64,
    pub model: &'static str,
    pub scheme: &'static str,
    /// The run's folder, relative to `flow/`.
    pub dir: String,
    pub converged: bool,
    pub iterations: usize,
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
    /// The 1-D estimate of the same drop (Poiseuille per ring plus
    /// Borda–Carnot at each widening), and its parts, Pa.
    pub estimate_dp_pa: f64,
    pub estimate_friction_pa: f64,
    pub estimate_expansion_pa: f64,
    /// The loss split of `dp_pa`: the frictional loss is the developed
    /// laminar (Poiseuille) friction of the rings' own sections
    /// (`estimate_friction_pa`); the minor loss is the rest of the drop
    /// once the change of kinetic pressure ½ρ(U_last² − U_first²) is taken
    /// off: what the narrowing, the widening after it and the bends cost
    /// beyond friction, Pa.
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
/// `progress(run, iteration, mass, momentum)` as it iterates.
///
/// # Errors
/// No ring log in `out_dir`; a flow rate that is not positive and finite;
/// the hex mesh cannot be built; a model other than laminar (k-ε is not
/// there yet); the outputs cannot be written.
pub fn run_flow(
    out_dir: &Path,
    flows_ml_s: &[f64],
    cfg: &Config,
    progress: &mut dyn FnMut(usize, usize, f64, f64),
) -> Result<FlowSummary> {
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
    let fc = &cfg.flow;
    let set = resample_rings(
        &read_rings(out_dir, cfg.ring.nodes_per_ring)?.without_cut_ends(),
        FLOW_NODES_PER_RING,
    );
    let spacing_mm = cfg.snake.spacing_mm;
    let [in_d, out_d] = fc.extension_diameters;
    let (extended, inlet_rings) = with_extensions(&set, in_d, out_d, spacing_mm)?;
    let hex = crate::mesh::hex::build(&extended, &cfg.hex)?;
    let mesh = FvMesh::from_hex(&hex);
    mesh.sanity_check()
        .map_err(|e| Error::Study(format!("flow mesh: {e}")))?;
    let urethra = inlet_rings..inlet_rings + set.rings.len();
    let flow_dir = out_dir.join("flow");
    std::fs::create_dir_all(&flow_dir).map_err(|e| Error::io(&flow_dir, e))?;
    let fluid = Fluid {
        density_kg_m3: fc.density_kg_m3,
        viscosity_pa_s: fc.viscosity_pa_s,
    };
    let scheme = match fc.scheme {
        FlowScheme::Hybrid => Scheme::Hybrid,
        FlowScheme::LinearUpwind => Scheme::LinearUpwind,
    };
    let mut state = FlowState::at_rest(&mesh);
    let mut runs = Vec::new();
    for (k, &q_ml_s) in flows_ml_s.iter().enumerate() {
        let t = Instant::now();
        let q_m3_s = q_ml_s * 1e-6;
        let case = LaminarCase {
            mesh: &mesh,
            density_kg_m3: fc.density_kg_m3,
            viscosity_pa_s: fc.viscosity_pa_s,
            inlet_velocity_m_s: developed_inlet(&mesh, &extended, q_m3_s),
            scheme,
            relax_velocity: fc.relax_velocity,
            relax_pressure: fc.relax_pressure,
            tolerance: fc.tolerance,
            max_iterations: fc.max_iterations as usize,
        };
        let conv = solve(&case, &mut state, &mut |it, m, u| progress(k, it, m, u));
        let p = ring_pressures(&mesh, &state);
        let dir = format!("q{q_ml_s}");
        let run_dir = flow_dir.join(&dir);
        std::fs::create_dir_all(&run_dir).map_err(|e| Error::io(&run_dir, e))?;
        write_profile(
            &run_dir.join("profile.csv"),
            &set,
            urethra.start,
            &p,
            &mesh,
            q_m3_s,
            fluid,
        )?;
        let est = estimate(&set, q_ml_s, fluid)?;
        runs.push(FlowRun {
            flow_ml_s: q_ml_s,
            model: "laminar",
            scheme: match scheme {
                Scheme::Hybrid => "hybrid",
                Scheme::LinearUpwind => "linear-upwind",
            },
            dir,
            converged: conv.converged,
            iterations: conv.iterations,
            mass_residual: conv.mass_residual,
            momentum_residual: conv.momentum_residual,
            dp_pa: p[urethra.start] - p[urethra.end - 1],
            dp_patches_pa: p[0] - p[p.len() - 1],
            reynolds_inlet: reynolds(&set, 0, q_m3_s, fluid),
            reynolds_narrowest: reynolds(&set, narrowest(&set), q_m3_s, fluid),
            estimate_dp_pa: est.dp_pa,
            estimate_friction_pa: est.friction_pa,
            estimate_expansion_pa: est.expansion_pa,
            loss_friction_pa: est.friction_pa,
            loss_minor_pa: (p[urethra.start] - p[urethra.end - 1])
                - est.friction_pa
                - est.kinetic_pa,
            wall_s: t.elapsed().as_secs_f64(),
            cells: mesh.cells(),
        });
        report_convergence(q_ml_s, &conv);
    }
    let summary = FlowSummary {
        density_kg_m3: fc.density_kg_m3,
        viscosity_pa_s: fc.viscosity_pa_s,
        rings: set.rings.len(),
        inlet_extension_rings: inlet_rings,
        outlet_extension_rings: extended.rings.len() - inlet_rings - set.rings.len(),
        runs,
    };
    files::write_json(&flow_dir.join("summary.json"), &summary)?;
    Ok(summary)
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

/// The ring (position in the set) with the smallest section.
fn narrowest(set: &RingSet) -> usize {
    (0..set.rings.len())
        .min_by(|&a, &b| {
            set.rings[a]
                .ring
                .area_mm2
                .total_cmp(&set.rings[b].ring.area_mm2)
        })
        .unwrap_or(0)
}

/// ρ U D_h / μ at ring `r` of the set, D_h = 4A/P.
fn reynolds(set: &RingSet, r: usize, q_m3_s: f64, fluid: Fluid) -> f64 {
    let e = &set.rings[r].ring;
    let area_m2 = e.area_mm2 * 1e-6;
    let dh_m = 4.0 * area_m2 / (e.perimeter_mm * 1e-3);
    fluid.density_kg_m3 * (q_m3_s / area_m2) * dh_m / fluid.viscosity_pa_s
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
                reynolds(set, k, q_m3_s, fluid)
            )?;
        }
        Ok(())
    })
}
