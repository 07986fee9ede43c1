//! The method end to end on a loaded study: lumen → GVF → snake → centroid
//! refinement → sections → contours → rings → mesh. Pure computation: it
//! knows nothing of files or threads; each accepted ring is handed to
//! `on_ring` the moment it is final.

use std::time::Instant;

use glam::DVec3;
use ndarray::Array3;

use crate::config::Config;
use crate::contour::{self, ContourError};
use crate::error::{Error, Result};
use crate::gvf;
use crate::lumen;
use crate::mesh::QuadMesh;
use crate::ring::{self, Ring};
use crate::section::{Plane, Region, SectionMiss, SectionSampler};
use crate::snake::{self, SnakeParams};
use crate::volume::Field3;

/// A study in memory: lumen membership (0..=255, see [`crate::series::FULL`])
/// indexed `[[k, j, i]]`.
#[derive(Debug, Clone)]
pub struct Study {
    pub mask: Array3<u8>,
    /// `(sx, sy, sz)` in mm.
    pub spacing_mm: DVec3,
    /// Milliseconds (since the run started) at which each slice arrived.
    pub arrival_ms: Vec<f64>,
}

impl Study {
    /// `[nx, ny, nz]`.
    pub fn dims(&self) -> [usize; 3] {
        let (nz, ny, nx) = self.mask.dim();
        [nx, ny, nz]
    }
}

/// A section left out of the mesh, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Discard {
    pub center: DVec3,
    pub reason: String,
}

/// Wall-clock time spent in each stage, ms.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    pub lumen_ms: f64,
    pub gvf_ms: f64,
    pub snake_ms: f64,
    pub refine_ms: f64,
    pub rings_ms: f64,
}

/// Everything the method produced for a study.
#[derive(Debug, Clone)]
pub struct MeshResult {
    pub rings: Vec<Ring>,
    pub discarded: Vec<Discard>,
    /// The final centerline nodes (one per section tried), mm.
    pub centerline: Vec<DVec3>,
    pub mesh: QuadMesh,
    pub snake_iterations: u32,
    pub snake_converged: bool,
    pub tube_length_mm: f64,
    pub roi_voxels: [usize; 3],
    pub times: StageTimes,
}

/// A contour in plane coordinates, counter-clockwise, N nodes.
#[derive(Debug, Clone)]
pub struct PlaneContour {
    pub nodes: Vec<[f64; 2]>,
    pub area_mm2: f64,
    pub perimeter_mm: f64,
    pub centroid: [f64; 2],
}

/// Why a section gave no contour.
#[derive(Debug, Clone, PartialEq)]
pub enum SectionFault {
    NoLumen,
    Truncated,
    TooWide,
    Contour(ContourError),
}

impl SectionFault {
    pub fn reason(&self) -> String {
        match self {
            SectionFault::NoLumen => "no lumen at the centerline node".into(),
            SectionFault::Truncated => "section leaves the scanned volume".into(),
            SectionFault::TooWide => {
                "lumen reaches the edge of the section (section.half_extent_mm)".into()
            }
            SectionFault::Contour(e) => format!("no contour: {e}"),
        }
    }
}

/// Sections a field and extracts contours; owns the reusable scratch.
pub struct Sectioner {
    sampler: SectionSampler,
    region: Region,
    points: Vec<[f64; 2]>,
    iso: f64,
    alpha_mm: f64,
    sigma_mm: f64,
    correct: bool,
    nodes_per_ring: usize,
}

impl Sectioner {
    pub fn new(cfg: &Config, spacing_mm: DVec3) -> Self {
        let finest = spacing_mm.min_element();
        let px = if cfg.section.pixel_mm > 0.0 {
            cfg.section.pixel_mm.min(finest)
        } else {
            0.5 * finest
        };
        Sectioner {
            sampler: SectionSampler::new(px, cfg.section.half_extent_mm),
            region: Region::default(),
            points: Vec::new(),
            iso: cfg.contour.iso_level,
            alpha_mm: cfg.contour.alpha_px * px,
            sigma_mm: cfg.field.sigma_mm,
            correct: cfg.contour.curvature_correction,
            nodes_per_ring: cfg.ring.nodes_per_ring,
        }
    }

    pub fn pixel_mm(&self) -> f64 {
        self.sampler.pixel_mm()
    }

    /// The contour of the lumen component at the plane origin.
    pub fn contour(&mut self, field: &Field3, plane: &Plane) -> Result<PlaneContour, SectionFault> {
        self.sampler
            .grow(field, plane, self.iso, &mut self.region)
            .map_err(|SectionMiss::NoLumen| SectionFault::NoLumen)?;
        if self.region.truncated {
            return Err(SectionFault::Truncated);
        }
        if self.region.at_extent {
            return Err(SectionFault::TooWide);
        }
        self.points.clear();
        self.points.extend_from_slice(&self.region.pixels_mm);
        self.points.extend_from_slice(&self.region.wall_mm);
        let outline = contour::alpha_shape_boundary(&self.points, self.alpha_mm)
            .map_err(SectionFault::Contour)?;
        let n = self.nodes_per_ring;
        let mut nodes = contour::resample_closed(&outline, n);
        if self.correct && self.sigma_mm > 0.0 {
            contour::correct_smoothing_bias(&mut nodes, self.sigma_mm, (n / 16).max(1));
            nodes = contour::resample_closed(&nodes, n);
        }
        Ok(PlaneContour {
            area_mm2: contour::signed_area(&nodes),
            perimeter_mm: contour::perimeter(&nodes),
            centroid: contour::centroid(&nodes),
            nodes,
        })
    }
}

fn plane_at(origin: DVec3, normal: DVec3, frame: (DVec3, DVec3)) -> Plane {
    Plane {
        origin,
        normal,
        e1: frame.0,
        e2: frame.1,
    }
}

fn any_frame(t: DVec3) -> (DVec3, DVec3) {
    let helper = if t.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let e1 = (helper - t * helper.dot(t)).normalize();
    (e1, t.cross(e1))
}

/// Min and max caliper width of a closed polygon (mm), over 90 directions.
fn caliper(nodes: &[[f64; 2]]) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = 0f64;
    for k in 0..90 {
        let a = std::f64::consts::PI * k as f64 / 90.0;
        let (c, s) = (a.cos(), a.sin());
        let (mut mn, mut mx) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in nodes {
            let d = p[0] * c + p[1] * s;
            mn = mn.min(d);
            mx = mx.max(d);
        }
        lo = lo.min(mx - mn);
        hi = hi.max(mx - mn);
    }
    (lo, hi)
}

/// Moves every node to the centroid of its section (within its plane).
fn refine(nodes: &mut [DVec3], field: &Field3, sect: &mut Sectioner, half_width: usize) {
    let t = snake::tangents(nodes, half_width);
    for (node, ti) in nodes.iter_mut().zip(&t) {
        let plane = plane_at(*node, *ti, any_frame(*ti));
        if let Ok(c) = sect.contour(field, &plane) {
            *node = plane.to_world(c.centroid[0], c.centroid[1]);
        }
    }
}

/// Extends the centerline past its last node by tracking: step one l_des
/// along the tangent, re-centre on the section's centroid, until the lumen
/// ends, leaves the volume, or `max_steps`.
fn extend(
    nodes: &mut Vec<DVec3>,
    field: &Field3,
    sect: &mut Sectioner,
    l_mm: f64,
    half_width: usize,
    max_steps: usize,
) {
    for _ in 0..max_steps {
        let n = nodes.len();
        if n < 2 {
            return;
        }
        let k = (2 * half_width).min(n - 1);
        let t = (nodes[n - 1] - nodes[n - 1 - k]).normalize_or_zero();
        if t == DVec3::ZERO {
            return;
        }
        let q = nodes[n - 1] + t * l_mm;
        let plane = plane_at(q, t, any_frame(t));
        match sect.contour(field, &plane) {
            Ok(c) => {
                let p = plane.to_world(c.centroid[0], c.centroid[1]);
                if (p - nodes[n - 1]).dot(t) < 0.25 * l_mm {
                    return;
                }
                nodes.push(p);
            }
            Err(_) => return,
        }
    }
}

/// Where the first node(s) give no section (it leaves the volume), moves
/// the end node to the farthest point, between the last failing and the
/// first good node, whose section is still whole (bisection), so that the
/// mesh reaches as close to the volume's edge as the data allows.
fn reach_valid_ends(
    nodes: &mut Vec<DVec3>,
    field: &Field3,
    sect: &mut Sectioner,
    half_width: usize,
) {
    for _ in 0..2 {
        let t = snake::tangents(nodes, half_width);
        let ok = |sect: &mut Sectioner, p: DVec3, t: DVec3| {
            sect.contour(field, &plane_at(p, t, any_frame(t))).is_ok()
        };
        let first = (0..nodes.len().min(8)).find(|&i| ok(sect, nodes[i], t[i]));
        if let Some(i) = first.filter(|&i| i > 0) {
            let (bad, good) = (nodes[i - 1], nodes[i]);
            let (mut lo, mut hi) = (0.0, 1.0); // fraction from good towards bad
            for _ in 0..6 {
                let mid = 0.5 * (lo + hi);
                if ok(sect, good.lerp(bad, mid), t[i]) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let end = good.lerp(bad, lo);
            nodes.drain(..i);
            // Keep the new end only if it adds length worth a ring.
            if lo > 0.1 {
                nodes.insert(0, end);
            }
        }
        nodes.reverse();
    }
}

/// Index of the study slice past which no data changes a ring with these
/// nodes: trilinear support plus the smoothing kernel.
fn last_slice(nodes: &[DVec3], spacing_mm: DVec3, sigma_mm: f64, nz: usize) -> usize {
    let zmax = nodes.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
    let k = (zmax / spacing_mm.z).floor().max(0.0) as usize
        + 1
        + (3.0 * sigma_mm / spacing_mm.z).ceil() as usize;
    k.min(nz - 1)
}

/// Runs the method on a study. `clock` gives the milliseconds since the run
/// started; `on_ring` receives each accepted ring as soon as it is final.
///
/// # Errors
/// The study holds no lumen component large enough to be a tube, or no
/// section of it gave a ring.
pub fn mesh_study(
    study: &Study,
    cfg: &Config,
    clock: &dyn Fn() -> f64,
    on_ring: &mut dyn FnMut(&Ring) -> Result<()>,
) -> Result<MeshResult> {
    let sp = study.spacing_mm;
    let dims = study.dims();
    let mut times = StageTimes::default();
    let l = cfg.snake.spacing_mm;
    let hw = cfg.snake.tangent_half_width;

    // 1. The tube among the lumen components.
    let t0 = Instant::now();
    let voxel_mm3 = sp.x * sp.y * sp.z;
    let min_voxels = (cfg.input.min_component_mm3 / voxel_mm3).ceil() as usize;
    let comps = lumen::components(&study.mask, min_voxels);
    let tube = lumen::find_tube(comps, sp, l, 4).ok_or_else(|| {
        Error::Study(format!(
            "no slice holds a lumen component of at least {} mm³: nothing to mesh",
            cfg.input.min_component_mm3
        ))
    })?;
    let field = lumen::lumen_field(
        &tube.component,
        &study.mask,
        sp,
        cfg.field.margin_mm,
        cfg.field.sigma_mm,
    );
    times.lumen_ms = ms(t0);

    // 2. GVF over the region of interest.
    let t0 = Instant::now();
    let gvf_field = gvf::compute(&field, &cfg.gvf);
    times.gvf_ms = ms(t0);

    // 3. The snake, from the band centroids (their two end bands dropped:
    //    near an end the bands are caps, not slabs).
    let t0 = Instant::now();
    let trim = 2usize;
    let guess: Vec<DVec3> = if tube.guess_mm.len() > 2 * trim + 2 {
        tube.guess_mm[trim..tube.guess_mm.len() - trim].to_vec()
    } else {
        tube.guess_mm.clone()
    };
    let start = snake::resample_uniform(&guess, l);
    let params = SnakeParams {
        l_des_mm: l,
        iterations: cfg.snake.iterations,
        tolerance_mm: cfg.snake.tolerance_mm,
        max_step_mm: cfg.snake.step_fraction * sp.min_element(),
        tangent_half_width: hw,
    };
    let iso = cfg.contour.iso_level;
    let dbg = std::env::var("LM_DEBUG").is_ok();
    if dbg {
        eprintln!(
            "start z: {:?}",
            start
                .iter()
                .map(|p| (p.z * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
    }
    let snake_out = snake::run(start, &gvf_field, &params, &|q| field.sample(q) >= iso);
    if dbg {
        eprintln!(
            "snake z: {:?}",
            snake_out
                .nodes
                .iter()
                .map(|p| (p.z * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
    }
    times.snake_ms = ms(t0);

    // 4. Sub-voxel centering: centroid passes, and tracking to the ends.
    let t0 = Instant::now();
    let mut sect = Sectioner::new(cfg, sp);
    let mut nodes = snake_out.nodes.clone();
    let max_steps = (tube.length_mm / l).ceil() as usize + 10;
    for pass in 0..cfg.snake.refine_passes.max(1) {
        if cfg.snake.refine_passes > 0 {
            refine(&mut nodes, &field, &mut sect, hw);
        }
        if pass == 0 {
            extend(&mut nodes, &field, &mut sect, l, hw, max_steps);
            nodes.reverse();
            extend(&mut nodes, &field, &mut sect, l, hw, max_steps);
            nodes.reverse();
        }
        snake::remove_folds(&mut nodes, snake::MAX_TURN_RAD);
        snake::smooth(&mut nodes);
        nodes = snake::resample_uniform(&nodes, l);
        if dbg {
            eprintln!(
                "pass {pass} z: {:?}",
                nodes
                    .iter()
                    .map(|p| (p.z * 10.0).round() / 10.0)
                    .collect::<Vec<_>>()
            );
        }
    }
    reach_valid_ends(&mut nodes, &field, &mut sect, hw);
    times.refine_ms = ms(t0);

    // 5–10. Sections, contours, orientation, discards, alignment, mesh.
    let t0 = Instant::now();
    let tangents = snake::tangents(&nodes, hw);
    let frames = snake::rotation_minimising_frame(&nodes, &tangents);
    let mut rings: Vec<Ring> = Vec::new();
    let mut discarded = Vec::new();
    let mut arc = 0.0;
    let mut mesh = QuadMesh {
        nodes_per_ring: cfg.ring.nodes_per_ring,
        ..Default::default()
    };
    for (i, node) in nodes.iter().enumerate() {
        if i > 0 {
            arc += (*node - nodes[i - 1]).length();
        }
        let plane = plane_at(*node, tangents[i], frames[i]);
        let c = match sect.contour(&field, &plane) {
            Ok(c) => c,
            Err(f) => {
                discarded.push(Discard {
                    center: *node,
                    reason: f.reason(),
                });
                continue;
            }
        };
        let mut world: Vec<DVec3> = c.nodes.iter().map(|p| plane.to_world(p[0], p[1])).collect();
        let center = plane.to_world(c.centroid[0], c.centroid[1]);
        if let Some(prev) = rings.last() {
            if let Some(x) = ring::check_crossing(&prev.plane, &prev.nodes, &plane, &world) {
                discarded.push(Discard {
                    center,
                    reason: x.reason().into(),
                });
                continue;
            }
            ring::align(&prev.nodes, &mut world);
        }
        let (dmin, dmax) = caliper(&c.nodes);
        let r = Ring {
            index: rings.len(),
            plane,
            finalized_by_slice: last_slice(&world, sp, cfg.field.sigma_mm, dims[2]),
            nodes: world,
            center,
            area_mm2: c.area_mm2,
            perimeter_mm: c.perimeter_mm,
            min_diameter_mm: dmin,
            max_diameter_mm: dmax,
            arc_length_mm: arc,
            emitted_ms: clock(),
        };
        mesh.push_ring(&r.nodes);
        on_ring(&r)?;
        rings.push(r);
    }
    times.rings_ms = ms(t0);
    if rings.len() < 2 {
        return Err(Error::Study(format!(
            "only {} of {} sections gave a contour: no mesh (first reason: {})",
            rings.len(),
            nodes.len(),
            discarded.first().map_or("none", |d| d.reason.as_str())
        )));
    }
    Ok(MeshResult {
        rings,
        discarded,
        centerline: nodes,
        mesh,
        snake_iterations: snake_out.iterations,
        snake_converged: snake_out.converged,
        tube_length_mm: tube.length_mm,
        roi_voxels: field.dims(),
        times,
    })
}

fn ms(t0: Instant) -> f64 {
    t0.elapsed().as_secs_f64() * 1e3
}
