//! The method over a stream of slices: [`Mesher`] joins the slice window
//! and the tracker and collects what they emit; [`mesh_study`] runs it all
//! on a study in memory.
//! Pure computation: it knows nothing of files or threads.

use std::time::Instant;

use glam::DVec3;
use ndarray::Array3;

use crate::core::config::Config;
use crate::core::error::{Error, Result};
use crate::core::frame::WorldFrame;
use crate::core::membership::Threshold;
use crate::field::{smoother::Layer, window::SliceWindow};
use crate::mesh::quad::QuadMesh;
use crate::method::choose::{CandidateInfo, Chooser};
use crate::method::ring::Ring;
use crate::method::sectioner::Discard;
use crate::method::track::{Output, TrackStats};

/// A study in memory: lumen membership (0..=255, see [`crate::core::membership::FULL`])
/// indexed `[[k, j, i]]`.
#[derive(Debug, Clone)]
pub struct Study {
    pub mask: Array3<u8>,
    /// Each voxel's level against the intensity window
    /// ([`crate::core::membership::Threshold::level`]), with the window;
    /// none for a mask.
    pub levels: Option<(Array3<u8>, Threshold)>,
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

/// Time spent in each stage of the mesher, ms (totals over the run).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// Smoothing slices into the window.
    pub window_ms: f64,
    /// Tracking: GVF boxes, snake, sections, contours, rings.
    pub track_ms: f64,
    /// Per slice: time in the window and in the tracker after it arrived.
    #[serde(skip)]
    pub per_slice_ms: Vec<(f32, f32)>,
}

/// Everything the method produced for a study.
#[derive(Debug, Clone)]
pub struct MeshResult {
    pub rings: Vec<Ring>,
    pub discarded: Vec<Discard>,
    /// The centerline nodes (one per section tried), mm.
    pub centerline: Vec<DVec3>,
    pub mesh: QuadMesh,
    pub stats: TrackStats,
    /// Every candidate structure considered and where it stands (the
    /// chosen one says why; `method::choose`).
    pub selection: Vec<CandidateInfo>,
    /// Why the tracking stopped.
    pub ended: String,
    pub times: StageTimes,
}

/// The method over a stream of slices: the slice window and the tracker,
/// fed one slice at a time. Batch and live runs both drive it.
pub struct Mesher {
    window: SliceWindow,
    tracker: Chooser,
    rings: Vec<Ring>,
    cfg: Config,
    spacing_mm: DVec3,
    discarded: Vec<Discard>,
    mesh: QuadMesh,
    /// Keep every ring in memory (for callers that want them back); a
    /// pipeline run keeps none: its ring log holds them.
    keep: bool,
    rings_out: usize,
    min_start_area_mm2: f64,
    slice_len: usize,
    times: StageTimes,
    scratch: Vec<Output>,
}

impl Mesher {
    /// A mesher for `width × height` slices of the given spacing.
    pub fn new(width: usize, height: usize, spacing_mm: DVec3, cfg: &Config) -> Self {
        let window = SliceWindow::new(
            width,
            height,
            spacing_mm,
            cfg.field.sigma_mm,
            cfg.stream.window_slices,
        );
        Self::with_window(window, width * height, spacing_mm, cfg)
    }

    fn with_window(window: SliceWindow, slice_len: usize, spacing_mm: DVec3, cfg: &Config) -> Self {
        Mesher {
            window,
            tracker: Chooser::new(cfg, spacing_mm, None, WorldFrame::voxel(), None),
            cfg: cfg.clone(),
            spacing_mm,
            rings: Vec::new(),
            discarded: Vec::new(),
            mesh: QuadMesh {
                nodes_per_ring: cfg.ring.nodes_per_ring,
                ..Default::default()
            },
            keep: true,
            rings_out: 0,
            min_start_area_mm2: cfg.input.min_start_area_mm2,
            slice_len,
            times: StageTimes::default(),
            scratch: Vec::new(),
        }
    }

    /// The seed (voxel frame, mm) that picks the structure to mesh, the
    /// output frame the candidates are reported in, and the intensity
    /// window the slices' levels are against (see [`Mesher::push_slice`]).
    /// Before any slice.
    pub fn select(&mut self, seed_mm: Option<DVec3>, frame: WorldFrame, window: Option<Threshold>) {
        self.tracker = Chooser::new(&self.cfg, self.spacing_mm, seed_mm, frame, window);
    }

    /// Whether the structure to mesh is still being chosen: until it is,
    /// the slices' levels ([`Mesher::push_slice`]) are read; after, not.
    pub fn wants_levels(&self) -> bool {
        self.tracker.wants_levels()
    }

    /// Whether to keep every ring and the mesh in memory (default: yes).
    pub fn keep_rings(&mut self, keep: bool) {
        self.keep = keep;
    }

    /// Room for `slices` slices' stage times (see
    /// [`crate::stream::per_slice_capacity`]).
    pub(crate) fn reserve_slices(&mut self, slices: usize) {
        self.times.per_slice_ms.reserve_exact(slices);
    }

    /// Hands slice `k`'s levels to the window while the choice wants them.
    fn take_levels(&mut self, k: usize, levels: Option<Vec<u8>>) {
        if let Some(l) = levels.filter(|l| l.len() == self.slice_len && self.wants_levels()) {
            self.window.accept_levels(k, l);
        }
    }

    /// Advances the tracking; once the choice is made, the window lets go
    /// of the levels it held for it.
    fn advance(&mut self) {
        self.tracker.advance(&self.window, &mut self.scratch);
        if !self.wants_levels() {
            self.window.clear_levels();
        }
    }

    fn collect(&mut self, out: &mut Vec<Output>) {
        for o in self.scratch.drain(..) {
            match &o {
                Output::Ring(r) => {
                    self.rings_out += 1;
                    if self.keep {
                        self.mesh.push_ring(&r.nodes);
                        self.rings.push(r.clone());
                    }
                }
                Output::Discard(d) => self.discarded.push(d.clone()),
                // the sink reports gaps (`report.json`)
                Output::Gap(_) => {}
            }
            out.push(o);
        }
    }

    /// Adds the next slice (membership, `width × height`, and where the
    /// study has intensities its levels against the window, see
    /// [`Mesher::select`]) and appends to `out` every ring or discard that
    /// it makes final.
    pub fn push_slice(
        &mut self,
        membership: &[u8],
        levels: Option<&[u8]>,
        out: &mut Vec<Output>,
    ) -> Result<()> {
        if membership.len() != self.slice_len {
            return Err(Error::Study(format!(
                "slice {} has {} values, expected {}",
                self.window.arrived(),
                membership.len(),
                self.slice_len
            )));
        }
        let t0 = Instant::now();
        let levels = levels.filter(|_| self.wants_levels()).map(<[u8]>::to_vec);
        self.take_levels(self.window.arrived(), levels);
        self.window.push(membership);
        let t1 = Instant::now();
        self.advance();
        let (dw, dt) = (
            (t1 - t0).as_secs_f64() * 1e3,
            t1.elapsed().as_secs_f64() * 1e3,
        );
        self.times.window_ms += dw;
        self.times.track_ms += dt;
        self.times.per_slice_ms.push((dw as f32, dt as f32));
        self.collect(out);
        Ok(())
    }

    /// A mesher whose slices are smoothed elsewhere (a [`crate::field::smoother::Smoother`]
    /// on another thread) and handed over with [`Mesher::push_layers`].
    pub fn receiving(width: usize, height: usize, spacing_mm: DVec3, cfg: &Config) -> Self {
        let window = SliceWindow::receiving(width, height, spacing_mm, cfg.stream.window_slices);
        Self::with_window(window, width * height, spacing_mm, cfg)
    }

    /// Slice `arrived − 1` has arrived (with its levels, where read),
    /// making `layers` final; appends to `out` every ring or discard this
    /// makes final.
    pub fn push_layers(
        &mut self,
        arrived: usize,
        (layers, levels): (Vec<Layer>, Option<Vec<u8>>),
        out: &mut Vec<Output>,
    ) {
        let t1 = Instant::now();
        self.take_levels(arrived - 1, levels);
        self.window.accept(arrived, layers);
        self.advance();
        let dt = t1.elapsed().as_secs_f64() * 1e3;
        self.times.track_ms += dt;
        self.times.per_slice_ms.push((0.0, dt as f32));
        self.collect(out);
    }

    /// The acquisition ended with `total` slices, `layers` the last final.
    pub fn finish_layers(&mut self, total: usize, layers: Vec<Layer>, out: &mut Vec<Output>) {
        let t1 = Instant::now();
        self.window.accept_end(total, layers);
        self.advance();
        self.times.track_ms += t1.elapsed().as_secs_f64() * 1e3;
        self.collect(out);
    }

    /// Adds time spent smoothing elsewhere to this mesher's record.
    pub fn add_window_time(&mut self, per_slice_ms: &[f32]) {
        for (slot, ms) in self.times.per_slice_ms.iter_mut().zip(per_slice_ms) {
            slot.0 = *ms;
        }
        self.times.window_ms += per_slice_ms.iter().map(|x| *x as f64).sum::<f64>();
    }

    /// The acquisition has ended: flushes every remaining ring.
    pub fn finish(&mut self, out: &mut Vec<Output>) {
        let t0 = Instant::now();
        self.window.finish();
        let t1 = Instant::now();
        self.advance();
        self.times.window_ms += (t1 - t0).as_secs_f64() * 1e3;
        self.times.track_ms += t1.elapsed().as_secs_f64() * 1e3;
        self.collect(out);
    }

    /// The result, after [`Mesher::finish`].
    ///
    /// # Errors
    /// No lumen was found, or fewer than two sections gave a ring.
    pub fn into_result(mut self) -> Result<MeshResult> {
        if let Some(why) = self.tracker.why_no_choice() {
            return Err(Error::Study(why.to_string()));
        }
        let node_count = self.tracker.nodes().len();
        if node_count == 0 && self.tracker.rejected() > 0 {
            return Err(Error::Study(format!(
                "no tube found: {} structure(s) were dropped as not the urethra ({}): nothing to mesh",
                self.tracker.rejected(),
                self.tracker
                    .candidates()
                    .iter()
                    .map(|c| format!("[{}] {:?}", c.index, c.standing))
                    .collect::<Vec<_>>()
                    .join("; ")
            )));
        }
        if node_count == 0 {
            return Err(Error::Study(format!(
                "no slice holds a lumen region of at least {:.1} mm² (input.min_start_area_mm2): nothing to mesh",
                self.min_start_area_mm2
            )));
        }
        if self.rings_out < 2 {
            return Err(Error::Study(format!(
                "only {} of {} sections gave a contour: no mesh (first reason: {})",
                self.rings_out,
                node_count,
                self.discarded.first().map_or("none", |d| d.reason.as_str())
            )));
        }
        let (stats, selection) = (self.tracker.stats(), self.tracker.candidates());
        let ended = self
            .tracker
            .why_ended()
            .unwrap_or("the acquisition ended")
            .to_string();
        Ok(MeshResult {
            rings: self.rings,
            discarded: self.discarded,
            // moved, not copied: a long study's centre line once in memory
            centerline: self.tracker.take_nodes(),
            mesh: self.mesh,
            stats,
            selection,
            ended,
            times: self.times,
        })
    }
}

/// Runs the method on a study in memory, slice by slice (no threads).
pub fn mesh_study(study: &Study, cfg: &Config) -> Result<MeshResult> {
    cfg.validate()?;
    let [nx, ny, nz] = study.dims();
    let mut m = Mesher::new(nx, ny, study.spacing_mm, cfg);
    // a study in memory is in the voxel frame
    m.select(
        cfg.input.seed.map(DVec3::from_array),
        WorldFrame::voxel(),
        study.levels.as_ref().map(|l| l.1),
    );
    let mut out = Vec::new();
    for k in 0..nz {
        let slice = study.mask.index_axis(ndarray::Axis(0), k);
        let owned;
        let data = match slice.as_slice() {
            Some(d) => d,
            None => {
                owned = slice.iter().copied().collect::<Vec<u8>>();
                &owned
            }
        };
        let levels = study
            .levels
            .as_ref()
            .map(|(l, _)| l.index_axis(ndarray::Axis(0), k));
        m.push_slice(data, levels.as_ref().and_then(|l| l.to_slice()), &mut out)?;
        out.clear();
    }
    m.finish(&mut out);
    m.into_result()
}
