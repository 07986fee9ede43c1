//! The streaming method: the GVF snake grown node by node along the lumen
//! as slices arrive, and each node's ring emitted as soon as it is final.
//!
//! A [`Tracker`] is a deterministic state machine over the slice window:
//! [`Tracker::advance`] does every step the data that has arrived allows
//! and stops at the first that needs a slice not yet final, to be retried
//! (from the same state, so with the same result) after the next slice.
//! Batch and live runs feed it the same slices in the same order, so they
//! give the same mesh whatever the timing.
//!
//! Per node: start at the lumen's first appearance; predict one `l_des`
//! along the tangent; settle by the GVF snake (eq. 5) in the normal plane,
//! on a GVF field computed over a small box around the node; move to the
//! centroid of the node's cross-section (a few passes). Per ring (once the
//! nodes `snake.tangent_half_width` ahead exist): centred tangent,
//! rotation-minimising frame, section, alpha-shape contour, orientation,
//! intersection prevention, alignment to the previous ring.
//!
//! The files: `start` finds where the lumen starts and judges whether it
//! is the tube or a blob, `growth` places the nodes (and finds the lumen
//! again across gaps), `emit` plans the rings of the ready nodes and
//! makes their contours (on two workers when a slice makes several
//! final), `chain` checks, aligns and emits them in order (with the extra
//! ring at the volume's edge), `burst` runs contours and chain on a second
//! worker beside the node placing, `edges` handles the volume's edges and
//! the end of the tracking.

use glam::DVec3;

use crate::core::config::Config;
use crate::field::window::SliceWindow;
use crate::method::gvf;
use crate::method::ring::Ring;
use crate::method::sectioner::{Discard, Sectioner};
use crate::method::track::chain::RingChain;

mod burst;
mod chain;
mod edges;
mod emit;
mod growth;
mod start;
#[cfg(test)]
mod tests;

/// What the tracker emits.
#[derive(Debug, Clone)]
pub enum Output {
    Ring(Ring),
    Discard(Discard),
    Gap(Gap),
}

/// A stretch where the lumen vanished (a collapsed urethra, slices without
/// lumen) and was found again further along: the mesh bridges it.
#[derive(Debug, Clone, PartialEq)]
pub struct Gap {
    /// The last node before the gap and the first after it, mm.
    pub from: DVec3,
    pub to: DVec3,
    /// Centerline arc length at both ends, mm (as the rings' `arc_length_mm`).
    pub from_arc_mm: f64,
    pub to_arc_mm: f64,
}

/// Where the tracker is in its run.
#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Looking for the lumen's first appearance, from this slice on.
    Searching {
        next_slice: usize,
    },
    Tracking,
    /// The tube has ended (or left the volume); rings still to flush.
    Ended,
    /// Every ring is out, or the acquisition ended with no lumen found.
    Done,
}

/// Counters for the report.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct TrackStats {
    /// The first slice with lumen, where the tracking of the tube started
    /// (the slices before it hold none, or only structures dropped as not
    /// the tube); `None` if no slice did.
    pub start_slice: Option<usize>,
    pub nodes: usize,
    pub snake_iterations: u64,
    pub gvf_boxes: usize,
    pub gvf_voxels: u64,
    /// Nodes placed in a burst while a second worker contoured and emitted
    /// the rings before them (`stream.ring_workers` 2; see `track::burst`).
    pub pipelined_nodes: usize,
}

/// The growing snake and its rings.
pub struct Tracker {
    cfg: Config,
    state: State,
    sectioner: Sectioner,
    /// The second ring worker's own sectioner (made at the first burst).
    helper_sectioner: Option<Sectioner>,
    /// Tests only: the next burst's worker fails after this many contours
    /// (`Sectioner::fail_after`).
    #[cfg(test)]
    fail_burst_worker: Option<(usize, std::sync::Arc<std::sync::atomic::AtomicBool>)>,
    /// Placed centerline nodes and their tangent estimate at placement.
    nodes: Vec<DVec3>,
    /// The largest z of the nodes placed, mm.
    max_node_z_mm: f64,
    /// (The tangents of the last few hundred nodes only, from node
    /// `tangent_base` on: memory does not grow with the study.)
    placed_tangents: std::collections::VecDeque<DVec3>,
    tangent_base: usize,
    /// Arc length of the centerline at the last node, mm.
    placed_arc_mm: f64,
    /// Section radius at the last nodes placed (mm): the size the lumen is
    /// expected to have again after a gap.
    recent_radii: std::collections::VecDeque<f64>,
    /// First node of each stretch between gaps (0 first): tangents and
    /// direction fits do not reach across a gap.
    segment_starts: Vec<usize>,
    /// Gaps found and not yet output.
    new_gaps: Vec<Gap>,
    /// Next node whose ring is to be made.
    next_ring: usize,
    /// Frame at the last ring node (e1, tangent, position).
    ring_frame: Option<(DVec3, DVec3, DVec3)>,
    /// Largest section radius seen lately (mm): sizes the GVF box.
    radius_mm: f64,
    /// What each ring's checks and alignment take from the rings before
    /// it: the previous ring, the rings out, the discards in a row (in a
    /// burst, as of the last ring the worker sent back).
    chain: RingChain,
    /// The last GVF box: the warm start of the next.
    last_gvf: Option<gvf::GvfField>,
    /// The GVF's buffers, kept from box to box.
    gvf_scratch: gvf::GvfScratch,
    pub stats: TrackStats,
    /// Why the tracking stopped, once it has.
    why_ended: Option<String>,
    /// The tracking stopped at the volume's edge, not where the structure
    /// closes.
    ended_at_edge: bool,
    /// The structure tracked is known to be a tube (see [`Tracker::judge_tube`]):
    /// until then no ring or gap is output.
    confirmed: bool,
    /// The sum of the section radii placed so far on this structure, mm
    /// (their mean is its width; one oblique cut does not swing it).
    sum_radius_mm: f64,
    /// The section radius at each node while the structure is not yet
    /// confirmed (the start region's for the first), mm: how near a region
    /// must be to a node of a dropped structure to be part of it.
    node_radii: Vec<f64>,
    /// Gaps output so far.
    gaps_out: usize,
    /// Nodes (of the last ones, from the next ring's on) whose section the
    /// volume's edge cut, so that no section centred them: the snake's
    /// point, off the axis. They steer no earlier ring's tangent.
    uncentred: Vec<usize>,
    /// Compact structures tracked and dropped: their later slices' regions
    /// are not started on again.
    rejected: Vec<Rejected>,
    /// Voxel spacing of the study, mm.
    spacing_mm: DVec3,
    /// A candidate's tracker ([`Tracker::starting_on`]): it starts on the
    /// region of this slice nearest this point (mm), and once it drops
    /// the structure it searches no further.
    start_on: Option<(usize, DVec3)>,
}

/// A compact structure (bone, a bladder) the tracking started on and
/// dropped.
#[derive(Debug, Clone)]
struct Rejected {
    /// Its nodes and the section radius at each, mm.
    nodes: Vec<(DVec3, f64)>,
}

impl Tracker {
    /// A tracker for a study of voxel spacing `spacing_mm` (mm), searching
    /// from its first slice.
    pub fn new(cfg: &Config, spacing_mm: DVec3) -> Self {
        Tracker {
            cfg: cfg.clone(),
            state: State::Searching { next_slice: 0 },
            sectioner: Sectioner::new(cfg, spacing_mm),
            helper_sectioner: None,
            #[cfg(test)]
            fail_burst_worker: None,
            nodes: Vec::new(),
            max_node_z_mm: f64::NEG_INFINITY,
            placed_tangents: std::collections::VecDeque::new(),
            tangent_base: 0,
            placed_arc_mm: 0.0,
            recent_radii: std::collections::VecDeque::new(),
            segment_starts: vec![0],
            new_gaps: Vec::new(),
            next_ring: 0,
            ring_frame: None,
            radius_mm: 3.0,
            chain: RingChain::default(),
            last_gvf: None,
            gvf_scratch: gvf::GvfScratch::default(),
            stats: TrackStats::default(),
            why_ended: None,
            ended_at_edge: false,
            confirmed: false,
            sum_radius_mm: 0.0,
            node_radii: Vec::new(),
            gaps_out: 0,
            uncentred: Vec::new(),
            rejected: Vec::new(),
            spacing_mm,
            start_on: None,
        }
    }

    /// A tracker of one candidate structure: it starts on the lumen region
    /// of slice `slice` nearest `centroid_mm` (within the region's width),
    /// and ends (without searching on) if that region is gone or the
    /// structure proves compact.
    pub fn starting_on(cfg: &Config, spacing_mm: DVec3, slice: usize, centroid_mm: DVec3) -> Self {
        let mut t = Tracker::new(cfg, spacing_mm);
        t.start_on = Some((slice, centroid_mm));
        t.state = State::Searching { next_slice: slice };
        t
    }

    /// Whether the tracker has nothing more to do.
    pub fn is_done(&self) -> bool {
        self.state == State::Done
    }

    /// Whether the structure is known to be a tube (its rings go out).
    pub fn is_confirmed(&self) -> bool {
        self.confirmed
    }

    /// The mean section radius of the nodes placed so far, mm (the start
    /// region's before the second node).
    pub fn width_radius_mm(&self) -> f64 {
        if self.nodes.len() > 1 {
            self.mean_radius_mm()
        } else {
            self.node_radii.first().copied().unwrap_or(0.0)
        }
    }

    /// How far the tracking has gone from its first node, mm.
    pub fn reach(&self) -> f64 {
        self.reach_mm()
    }

    /// How many compact structures were tracked and dropped as not the tube.
    pub fn rejected(&self) -> usize {
        self.rejected.len()
    }

    /// The centerline nodes placed so far.
    pub fn nodes(&self) -> &[DVec3] {
        &self.nodes
    }

    /// The nodes, moved out, capacity trimmed: the tracking is over.
    pub fn take_nodes(&mut self) -> Vec<DVec3> {
        let mut nodes = std::mem::take(&mut self.nodes);
        nodes.shrink_to_fit();
        nodes
    }

    /// The largest z of the nodes placed so far (mm): how far across the
    /// slices the tracking reached, also where the tube turns back.
    pub fn farthest_z_mm(&self) -> Option<f64> {
        (!self.nodes.is_empty()).then_some(self.max_node_z_mm)
    }

    /// Why the tracking stopped, once it has.
    pub fn why_ended(&self) -> Option<&str> {
        self.why_ended.as_deref()
    }

    /// Does every step the arrived data allows.
    pub fn advance(&mut self, win: &SliceWindow, out: &mut Vec<Output>) {
        let mut placed_here = 0;
        loop {
            let progressed = match self.state {
                State::Searching { next_slice } => self.search(win, next_slice),
                State::Tracking => {
                    let placed = self.place_next(win);
                    self.judge_tube(win);
                    if !self.confirmed {
                        placed
                    } else {
                        self.flush_gaps(out);
                        placed_here += usize::from(placed);
                        if placed && self.may_pipeline(win, placed_here) {
                            // the ready rings too go to the second worker
                            self.track_burst(win, out);
                            if self.state == State::Tracking {
                                // no node can be placed, every ready ring
                                // is out (or waits for a slice)
                                return;
                            }
                            true
                        } else {
                            let emitted = self.emit_rings(win, out);
                            placed || emitted
                        }
                    }
                }
                State::Ended if !self.confirmed => {
                    self.judge_at_end(out);
                    true
                }
                State::Ended => {
                    let emitted = self.emit_rings(win, out);
                    if self.next_ring >= self.nodes.len() {
                        self.state = State::Done;
                    }
                    emitted
                }
                State::Done => false,
            };
            if !progressed {
                if win.total().is_some()
                    && self.state != State::Done
                    && !matches!(self.state, State::Tracking)
                {
                    // acquisition over and nothing left to find
                    if let State::Searching { .. } = self.state {
                        self.state = State::Done;
                    }
                }
                return;
            }
        }
    }
}
