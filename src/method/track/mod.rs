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
//! nodes `hw` ahead exist): centred tangent, rotation-minimising frame,
//! section, alpha-shape contour, orientation, intersection prevention,
//! alignment to the previous ring.

use glam::DVec3;

use crate::core::config::Config;
use crate::core::geometry::Plane;
use crate::core::geometry::any_perpendicular;
use crate::field::volume::{LumenField, NotReady};
use crate::field::window::SliceWindow;
use crate::method::gvf;
use crate::method::ring::{self, Ring};
use crate::method::sectioner::{Discard, SectionFault, Sectioner};
use crate::method::snake::{self, SnakeParams};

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

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Looking for the lumen's first appearance, from this slice on.
    Searching {
        next_slice: usize,
    },
    Tracking,
    /// The tube has ended (or left the volume); rings still to flush.
    Ended,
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
}

/// The growing snake and its rings.
pub struct Tracker {
    cfg: Config,
    state: State,
    sect: Sectioner,
    /// Placed centerline nodes and their tangent estimate at placement.
    nodes: Vec<DVec3>,
    /// (The tangents of the last [`KEPT_TANGENTS`] nodes only, from node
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
    frame: Option<(DVec3, DVec3, DVec3)>,
    prev: Option<Ring>,
    arc_mm: f64,
    /// Largest section radius seen lately (mm): sizes the GVF box.
    radius_mm: f64,
    rings: usize,
    /// Sections discarded since the last accepted ring.
    discards_in_row: usize,
    /// The last node whose section was tried.
    last: Option<LastNode>,
    /// The last GVF box: the warm start of the next.
    gvf: Option<gvf::GvfField>,
    pub stats: TrackStats,
    why_ended: Option<String>,
    /// The tracking stopped at the volume's edge, not where the structure
    /// closes.
    ended_at_edge: bool,
    /// The structure tracked is known to be a tube (see [`MIN_TUBE_ASPECT`]):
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
    spacing_mm: DVec3,
}

/// A compact structure (bone, a bladder) the tracking started on and
/// dropped.
#[derive(Debug, Clone)]
struct Rejected {
    /// Its nodes and the section radius at each, mm.
    nodes: Vec<(DVec3, f64)>,
}

/// A structure that starts off the image's middle is a tube once its tracked
/// length reaches this many times its mean width; one that closes inside the volume shorter than that (a
/// sphere, a bladder: length about its width) is not the lumen. Its rings
/// are held back until then and it is dropped, and the search for the lumen
/// goes on past its first slice.
const MIN_TUBE_ASPECT: f64 = 2.0;
/// A start whose region's centroid lies inside the ellipse inscribed in the
/// image, shrunk to this fraction, is taken for the lumen at once (no rings
/// held back); one farther out (towards a corner) must reach
/// [`MIN_TUBE_ASPECT`] first.
const TRUSTED_CENTRE_FRACTION: f64 = 0.8;

/// A first appearance elongated past this ratio of its principal widths, and
/// longer than [`ELONGATED_MIN_MM`], is a tube lying along the slices: it
/// starts in-plane. (A flat or slit-like section crossing the slices is
/// rarely more than 4:1, and short.)
const ELONGATED: f64 = 4.0;
const ELONGATED_MIN_MM: f64 = 15.0;
/// How far apart (along z) the two first-appearance blobs that give the
/// starting direction are, mm.
const START_BASELINE_MM: f64 = 2.0;
/// The extra ring at the volume's edge is made only this far (a fraction of
/// the step between the two nodes) from the whole section's node.
const EDGE_RING_MIN_GAP: f64 = 0.4;
/// Positions after the first (a width apart from the blob's end) tried for
/// a centred start of a tube lying along the slices.
const START_INWARD_TRIES: usize = 4;
/// Sections in a row discarded after which the tracking has lost the lumen.
const LOST_AFTER_DISCARDS: usize = 12;

impl Tracker {
    pub fn new(cfg: &Config, spacing_mm: DVec3) -> Self {
        Tracker {
            cfg: cfg.clone(),
            state: State::Searching { next_slice: 0 },
            sect: Sectioner::new(cfg, spacing_mm),
            nodes: Vec::new(),
            placed_tangents: std::collections::VecDeque::new(),
            tangent_base: 0,
            placed_arc_mm: 0.0,
            recent_radii: std::collections::VecDeque::new(),
            segment_starts: vec![0],
            new_gaps: Vec::new(),
            next_ring: 0,
            frame: None,
            prev: None,
            arc_mm: 0.0,
            radius_mm: 3.0,
            rings: 0,
            discards_in_row: 0,
            last: None,
            gvf: None,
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
        }
    }

    /// How many compact structures were tracked and dropped as not the tube.
    pub fn rejected(&self) -> usize {
        self.rejected.len()
    }

    /// The centerline nodes placed so far.
    pub fn nodes(&self) -> &[DVec3] {
        &self.nodes
    }

    /// Why the tracking stopped, once it has.
    pub fn why_ended(&self) -> Option<&str> {
        self.why_ended.as_deref()
    }

    /// Does every step the arrived data allows; `now_ms()` stamps rings.
    pub fn advance(&mut self, win: &SliceWindow, now_ms: &dyn Fn() -> f64, out: &mut Vec<Output>) {
        loop {
            let progressed = match self.state {
                State::Searching { next_slice } => self.search(win, next_slice),
                State::Tracking => {
                    let placed = self.place_next(win);
                    if !self.confirmed && self.state == State::Tracking {
                        let need_mm = MIN_TUBE_ASPECT * 2.0 * self.mean_radius_mm();
                        self.confirmed = (self.nodes.len() >= 3 && self.reach_mm() >= need_mm)
                            // Judged no longer than the window keeps the
                            // slices its first rings need.
                            || self.window_runs_out(win);
                        if !self.confirmed
                            && self.placed_arc_mm > 3.0 * need_mm.max(self.reach_mm())
                        {
                            // Thrice the length a tube would have needed and
                            // still no farther: going round inside a blob.
                            self.end(format!(
                                "the nodes wander within {:.1} mm of the first",
                                self.reach_mm()
                            ));
                        }
                    }
                    if !self.confirmed {
                        placed
                    } else {
                        self.gaps_out += self.new_gaps.len();
                        out.extend(self.new_gaps.drain(..).map(Output::Gap));
                        let emitted = self.emit_rings(win, now_ms, out);
                        placed || emitted
                    }
                }
                State::Ended if !self.confirmed => {
                    if self.ended_at_edge {
                        // Cut off by the volume: as much tube as there is.
                        self.confirmed = true;
                        self.gaps_out += self.new_gaps.len();
                        out.extend(self.new_gaps.drain(..).map(Output::Gap));
                    } else {
                        self.reject(out);
                    }
                    true
                }
                State::Ended => {
                    let emitted = self.emit_rings(win, now_ms, out);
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

    fn search(&mut self, win: &SliceWindow, next_slice: usize) -> bool {
        if next_slice >= win.finalized() {
            return false;
        }
        let iso = self.cfg.contour.iso_level;
        let min_area = self.cfg.input.min_start_area_mm2;
        let blobs = win.blobs(next_slice, iso);
        // Of the regions of the first slice with lumen (past the noise-speck
        // size), the nearest the image centre: a study is framed on the
        // urethra; a bright structure beside it — bone — rarely is.
        let d = win.dims();
        let sp = win.spacing_mm();
        let centre = DVec3::new((d[0] - 1) as f64 * sp.x, (d[1] - 1) as f64 * sp.y, 0.0) * 0.5;
        let off_centre =
            |b: &crate::field::window::Blob| (b.centroid_mm - centre).truncate().length();
        let Some(b) = blobs
            .into_iter()
            .filter(|b| b.area_mm2 >= min_area && !self.in_rejected(b))
            .min_by(|x, y| off_centre(x).total_cmp(&off_centre(y)))
        else {
            self.state = State::Searching {
                next_slice: next_slice + 1,
            };
            return true;
        };
        let length_mm = (b.ends_mm.1 - b.ends_mm.0).length();
        let elongated =
            b.sd_major_mm > ELONGATED * b.sd_minor_mm.max(1e-9) && length_mm > ELONGATED_MIN_MM;
        let (start, dir) = if elongated {
            // The tube lies along the slices: start at one end of the blob,
            // half a width in, heading along it — centred on its section
            // once the slices above have arrived (the first blob is the
            // tube's underside, not its axis).
            // Half a standard deviation of its width in from the end (the
            // rings reach close to where the tube leaves the image); where
            // that section is cut (the blob runs out through an image
            // corner), a width further in, a few times, before the blob's
            // own point stands (off the axis: a tilted first step).
            let e1 = any_perpendicular(b.major);
            let mut start = None;
            for j in 0..=START_INWARD_TRIES {
                let inward = if j == 0 { 0.5 } else { 2.0 * j as f64 };
                let p = b.ends_mm.0 + b.major * (inward * b.sd_minor_mm);
                let plane = Plane {
                    origin: p,
                    normal: b.major,
                    e1,
                    e2: b.major.cross(e1),
                };
                match self.sect.centroid(win, &plane, f64::INFINITY) {
                    Ok((c, _)) => {
                        start = Some(plane.to_world(c[0], c[1]));
                        break;
                    }
                    Err(SectionFault::NotReady) => return false,
                    Err(_) => {}
                }
            }
            let first = b.ends_mm.0 + b.major * (2.0 * b.sd_minor_mm);
            (start.unwrap_or(first), b.major)
        } else {
            // The tube crosses the slices: its direction from the centroid
            // of this blob to that of the blob it becomes a few slices on
            // (an oblique cut's centroid lies on the axis).
            let sz = win.spacing_mm().z;
            let ahead = next_slice + ((START_BASELINE_MM / sz).ceil() as usize).max(1);
            let last = win.total().map(|n| n.saturating_sub(1));
            let ahead = last.map_or(ahead, |l| ahead.min(l));
            if ahead >= win.finalized() {
                return false; // wait for those slices
            }
            let later = win
                .blobs(ahead, iso)
                .into_iter()
                .filter(|c| c.area_mm2 >= min_area)
                .min_by(|x, y| {
                    let dx = (x.centroid_mm - b.centroid_mm).truncate().length();
                    let dy = (y.centroid_mm - b.centroid_mm).truncate().length();
                    dx.total_cmp(&dy)
                });
            let dir = later
                .filter(|c| {
                    ahead > next_slice
                        && (c.centroid_mm - b.centroid_mm).truncate().length()
                            < 4.0 * (ahead - next_slice) as f64 * sz
                })
                .and_then(|c| (c.centroid_mm - b.centroid_mm).try_normalize());
            match dir {
                Some(d) if d.z > std::f64::consts::FRAC_1_SQRT_2 => (b.centroid_mm, d),
                // More than 45° from z the first cut is a long oblique
                // ellipse, and the section normal to the axis there reaches
                // below the slice: start up the axis where that section
                // clears it (its radius: half the cut's minor width),
                // centred on it.
                Some(d) if d.z > 0.0 => {
                    let r = 2.0 * b.sd_minor_mm;
                    let lift = (r * (1.0 - d.z * d.z).sqrt() + self.cfg.field.sigma_mm) / d.z;
                    let p = b.centroid_mm + d * lift;
                    let plane = Plane::normal_to(p, d);
                    match self.sect.centroid(win, &plane, f64::INFINITY) {
                        Ok((c, _)) => (plane.to_world(c[0], c[1]), d),
                        Err(SectionFault::NotReady) => return false,
                        Err(_) => match Self::in_volume(win, p) {
                            Ok(true) => (p, d),
                            // (a short volume, or the start at its side)
                            Ok(false) => (b.centroid_mm, d),
                            Err(NotReady) => return false,
                        },
                    }
                }
                // No second cut to aim by: along z, and the centroids turn
                // the tracking.
                _ => (b.centroid_mm, DVec3::Z),
            }
        };
        // A study is framed on the urethra: a start in the image's middle is
        // the lumen; one farther out (bone in a corner) has to show it is a
        // tube before its rings go out (see MIN_TUBE_ASPECT).
        let off = (b.centroid_mm - centre).truncate()
            / glam::DVec2::new(0.5 * d[0] as f64 * sp.x, 0.5 * d[1] as f64 * sp.y);
        self.confirmed = off.length() <= TRUSTED_CENTRE_FRACTION;
        self.radius_mm = (b.area_mm2 / std::f64::consts::PI).sqrt();
        self.node_radii.push(if elongated {
            2.0 * b.sd_minor_mm
        } else {
            self.radius_mm
        });
        self.nodes.push(start);
        self.push_tangent(dir);
        self.stats.nodes = 1;
        self.stats.start_slice = Some(next_slice);
        self.state = State::Tracking;
        true
    }

    /// Drops the structure tracked so far (it closed inside the volume
    /// before it was [`MIN_TUBE_ASPECT`] times as long as wide), reports it
    /// as a discard, and searches again from the slice after its first.
    fn reject(&mut self, out: &mut Vec<Output>) {
        let start = self.stats.start_slice.unwrap_or(0);
        let n = self.nodes.len().max(1) as f64;
        let centre = self.nodes.iter().copied().sum::<DVec3>() / n;
        let why = self.why_ended.take().unwrap_or_default();
        tracing::info!(
            start_slice = start,
            length_mm = self.reach_mm(),
            "dropped a compact structure: {why}"
        );
        out.push(Output::Discard(Discard {
            center: centre,
            reason: format!(
                "a compact structure, not the tube: {:.1} mm long and {:.1} mm wide, from slice {start} ({why}); skipped",
                self.reach_mm(),
                2.0 * self.mean_radius_mm()
            ),
        }));
        let mut fresh = Tracker::new(&self.cfg, self.spacing_mm);
        fresh.stats = TrackStats {
            start_slice: None,
            nodes: 0,
            ..self.stats
        };
        fresh.rejected = std::mem::take(&mut self.rejected);
        let radii = std::mem::take(&mut self.node_radii);
        fresh.rejected.push(Rejected {
            nodes: self.nodes.iter().copied().zip(radii).collect(),
        });
        fresh.state = State::Searching {
            next_slice: start + 1,
        };
        *self = fresh;
    }

    /// Whether the first slice of the structure not yet confirmed is about
    /// to leave the window, with the slices its first rings' sections reach
    /// below it (at most half the window).
    fn window_runs_out(&self, win: &SliceWindow) -> bool {
        let Some(start) = self.stats.start_slice else {
            return false;
        };
        let reach_mm =
            2.0 * self.ref_radius_mm() + 2.0 * self.cfg.field.sigma_mm + self.cfg.field.margin_mm;
        let below = ((reach_mm / self.spacing_mm.z).ceil() as usize + 2).min(win.capacity() / 2);
        win.finalized() + below >= start + win.capacity()
    }

    /// The mean section radius of the nodes placed after the first, mm.
    fn mean_radius_mm(&self) -> f64 {
        self.sum_radius_mm / self.nodes.len().saturating_sub(1).max(1) as f64
    }

    /// How far the tracking has gone from its first node, mm: the length of
    /// a tube, but no more than the width of a blob the nodes wander in.
    fn reach_mm(&self) -> f64 {
        let first = self.nodes.first().copied().unwrap_or_default();
        self.nodes
            .iter()
            .map(|&p| (p - first).length())
            .fold(0.0, f64::max)
    }

    /// Is this region part of a structure already dropped?
    fn in_rejected(&self, b: &crate::field::window::Blob) -> bool {
        let margin = self.cfg.snake.spacing_mm + self.spacing_mm.max_element();
        self.rejected.iter().any(|r| {
            r.nodes
                .iter()
                .any(|&(p, radius)| (p - b.centroid_mm).length() <= radius + margin)
        })
    }

    fn snake_params(&self, win: &SliceWindow) -> SnakeParams {
        SnakeParams {
            l_des_mm: self.cfg.snake.spacing_mm,
            iterations: self.cfg.snake.iterations,
            tolerance_mm: self.cfg.snake.tolerance_mm,
            max_step_mm: self.cfg.snake.step_fraction * win.spacing_mm().min_element(),
            tangent_half_width: self.cfg.snake.tangent_half_width,
        }
    }

    fn end(&mut self, why: String) {
        tracing::info!(nodes = self.nodes.len(), "tracking ended: {why}");
        // A start taken for the lumen at once that ends inside the volume
        // before any ring or gap went out, and short of a tube's length, is
        // judged as any other structure: nothing of it is in the log yet
        // (section discards may be in the report).
        if self.confirmed
            && self.rings == 0
            && self.gaps_out == 0
            && !self.ended_at_edge
            && self.reach_mm() < MIN_TUBE_ASPECT * 2.0 * self.mean_radius_mm()
        {
            self.confirmed = false;
        }
        self.why_ended = Some(why);
        self.state = State::Ended;
    }

    /// Places the next node if the data allows. Returns whether it did (or
    /// ended the tracking).
    fn place_next(&mut self, win: &SliceWindow) -> bool {
        let n = self.nodes.len();
        // No tube in this volume is longer than a few times its diagonal
        // box: past that the tracking is going round in circles.
        let d = win.dims();
        let sp = win.spacing_mm();
        let longest_mm = 4.0 * (d[0] as f64 * sp.x + d[1] as f64 * sp.y + d[2] as f64 * sp.z);
        if n as f64 * self.cfg.snake.spacing_mm > longest_mm {
            self.end(format!(
                "node limit reached ({n} nodes, {longest_mm:.0} mm)"
            ));
            return true;
        }
        match self.try_place(win) {
            Ok(Some(Placed { q, t, uncentred })) => {
                self.placed_arc_mm += (q - self.nodes[n - 1]).length();
                if uncentred {
                    self.uncentred.push(n);
                }
                self.nodes.push(q);
                self.push_tangent(t);
                self.stats.nodes = self.nodes.len();
                self.sum_radius_mm += self.radius_mm;
                if !self.confirmed {
                    self.node_radii.push(self.radius_mm);
                }
                if self.recent_radii.len() == RECENT_RADII {
                    self.recent_radii.pop_front();
                }
                self.recent_radii.push_back(self.radius_mm);
                true
            }
            Ok(None) => true,
            Err(NotReady) => false,
        }
    }

    fn in_volume(win: &SliceWindow, q: DVec3) -> Result<bool, NotReady> {
        let v = q / win.spacing_mm();
        let d = win.dims();
        if v.x < -0.5
            || v.y < -0.5
            || v.z < -0.5
            || v.x > d[0] as f64 - 0.5
            || v.y > d[1] as f64 - 0.5
        {
            return Ok(false);
        }
        match win.total() {
            Some(n) => Ok(v.z <= n as f64 - 0.5),
            None if v.z > win.finalized() as f64 - 1.0 => Err(NotReady),
            None => Ok(true),
        }
    }

    /// `Ok(Some)`: the new node; `Ok(None)`: the tube ended here.
    fn try_place(&mut self, win: &SliceWindow) -> Result<Option<Placed>, NotReady> {
        let n = self.nodes.len();
        let l = self.cfg.snake.spacing_mm;
        let last = self.nodes[n - 1];
        let t_last = self.placed_tangent(n - 1);
        let mut q = last + t_last * l;
        if !Self::in_volume(win, q)? {
            self.ended_at_edge = true;
            self.end("the lumen leaves the scanned volume".into());
            return Ok(None);
        }
        // The GVF snake (eq. 5), on a box around the predicted node.
        let sp = win.spacing_mm();
        // The box holds the walls and the edge map's support around them:
        // the field diffuses inward from there to the axis.
        let half = 1.2 * self.radius_mm
            + 2.0 * self.cfg.field.sigma_mm
            + sp.max_element()
            + self.cfg.field.margin_mm;
        let d = win.dims();
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        for a in 0..3 {
            let top = d[a].saturating_sub(1) as f64;
            lo[a] = ((q[a] - half) / sp[a]).floor().clamp(0.0, top) as usize;
            hi[a] = ((q[a] + half) / sp[a]).ceil().clamp(0.0, top) as usize;
        }
        if win.total().is_none() && hi[2] + 1 >= win.finalized() {
            return Err(NotReady);
        }
        let field_box = win.extract_box(lo, hi)?;
        let its = if self.gvf.is_some() {
            self.cfg.gvf.warm_iterations
        } else {
            self.cfg.gvf.iterations
        };
        let g = gvf::compute_from(
            &field_box,
            &self.cfg.gvf,
            its,
            self.gvf.as_ref(),
            Some(self.cfg.field.sigma_mm),
        );
        self.stats.gvf_boxes += 1;
        self.stats.gvf_voxels += field_box.data.len() as u64;
        let iso = self.cfg.contour.iso_level;
        let params = self.snake_params(win);
        let mut inside = |p: DVec3| win.value(p).map(|v| v >= iso);
        let (settled, its) = snake::settle(q, t_last, &g, &params, &mut inside)?;
        self.stats.snake_iterations += its as u64;
        q = settled;
        // Sub-voxel centering on the section centroid, in the plane normal
        // to the predicted direction.
        let t = t_last;
        let mut radius = self.radius_mm;
        let min_cut_area = self.min_cut_area_mm2();
        let mut uncentred = false;
        for pass in 0..self.cfg.snake.refine_passes.max(1) {
            let plane = Plane::normal_to(q, t);
            match self.sect.centroid(win, &plane, min_cut_area) {
                Ok((c, width)) => {
                    q = plane.to_world(c[0], c[1]);
                    radius = 0.5 * width;
                }
                Err(SectionFault::NotReady) => return Err(NotReady),
                Err(SectionFault::NoLumen) => return self.across_gap(win),
                Err(SectionFault::TooWide) => {
                    self.end("the lumen widens past section.half_extent_mm".into());
                    return Ok(None);
                }
                // A section cut by the volume's edge: keep the snake's node.
                Err(SectionFault::Truncated) | Err(SectionFault::Contour(_)) => {
                    uncentred = pass == 0;
                    break;
                }
            }
        }
        if (q - last).dot(t_last) < 0.25 * l {
            self.end("the lumen turns back on itself".into());
            return Ok(None);
        }
        if !Self::in_volume(win, q)? {
            self.ended_at_edge = true;
            self.end("the lumen leaves the scanned volume".into());
            return Ok(None);
        }
        // Only now, with the node final, does the tracker's state change.
        self.radius_mm = radius;
        self.gvf = Some(g);
        let from = n
            .saturating_sub(TANGENT_FIT_NODES - 1)
            .max(self.segment_start(n - 1));
        let mut recent: Vec<DVec3> = self.nodes[from..].to_vec();
        recent.push(q);
        Ok(Some(Placed {
            q,
            t: end_tangent(&recent).unwrap_or(t),
            uncentred,
        }))
    }

    fn push_tangent(&mut self, t: DVec3) {
        if self.placed_tangents.len() == KEPT_TANGENTS {
            self.placed_tangents.pop_front();
            self.tangent_base += 1;
        }
        self.placed_tangents.push_back(t);
    }

    /// The direction node `i` was placed along (one of the last nodes; an
    /// older one's is no longer kept, and the chord to it stands in).
    fn placed_tangent(&self, i: usize) -> DVec3 {
        match i.checked_sub(self.tangent_base) {
            Some(k) => self.placed_tangents[k],
            None => (self.nodes[i] - self.nodes[i.saturating_sub(1)]).normalize_or(DVec3::Z),
        }
    }

    /// The radius the lumen had lately (mm): the largest over the last nodes.
    fn ref_radius_mm(&self) -> f64 {
        self.recent_radii
            .iter()
            .copied()
            .fold(self.radius_mm, f64::max)
    }

    /// A section cut by the image's border steers a node only while the
    /// image shows at least half the lumen's recent area.
    fn min_cut_area_mm2(&self) -> f64 {
        0.5 * std::f64::consts::PI * self.ref_radius_mm().powi(2)
    }

    /// The first node of the stretch (between gaps) that node `i` is on.
    fn segment_start(&self, i: usize) -> usize {
        self.segment_starts
            .iter()
            .rev()
            .find(|&&s| s <= i)
            .copied()
            .unwrap_or(0)
    }

    /// The last node of the stretch that node `i` is on (so far).
    fn segment_end(&self, i: usize) -> usize {
        self.segment_starts
            .iter()
            .find(|&&s| s > i)
            .map_or(self.nodes.len() - 1, |&s| s - 1)
    }

    /// No lumen at the next node: looks for it again ahead along the last
    /// direction, up to `snake.max_gap_mm`, near where the line goes and of
    /// about the size it had. Found one step on, it is just the next node;
    /// further, a gap: reported, bridged, and the tracking goes on from
    /// there. Changes no state unless it finds the lumen.
    fn across_gap(&mut self, win: &SliceWindow) -> Result<Option<Placed>, NotReady> {
        let n = self.nodes.len();
        let last = self.nodes[n - 1];
        let t = self.placed_tangent(n - 1);
        let l = self.cfg.snake.spacing_mm;
        let r_ref = self.ref_radius_mm();
        let full = std::f64::consts::PI * r_ref * r_ref;
        let (min_area, max_area) = (
            self.cfg.input.min_start_area_mm2.min(0.25 * full),
            4.0 * full,
        );
        let steps = (self.cfg.snake.max_gap_mm / l).floor() as usize;
        // `edge`: the search met the volume's end; `at_edge`: right after
        // the last node, where the lumen may go on beyond the volume (met
        // further on, the lumen closed inside it).
        let (mut edge, mut at_edge) = (false, false);
        for k in 1..=steps {
            let c = last + t * (k as f64 * l);
            if !Self::in_volume(win, c)? {
                (edge, at_edge) = (true, k == 1);
                break;
            }
            let plane = Plane::normal_to(c, t);
            let found = match self.sect.find_near(win, &plane, r_ref + 2.0) {
                Ok((cen, area)) if (min_area..=max_area).contains(&area) => {
                    plane.to_world(cen[0], cen[1])
                }
                Err(SectionFault::NotReady) => return Err(NotReady),
                _ => continue,
            };
            // Centre it on its section, as any node.
            let mut q = found;
            let mut radius = r_ref;
            let mut uncentred = false;
            for pass in 0..self.cfg.snake.refine_passes.max(1) {
                let plane = Plane::normal_to(q, t);
                match self.sect.centroid(win, &plane, self.min_cut_area_mm2()) {
                    Ok((c, width)) => {
                        q = plane.to_world(c[0], c[1]);
                        radius = 0.5 * width;
                    }
                    Err(SectionFault::NotReady) => return Err(NotReady),
                    Err(_) => {
                        uncentred = pass == 0;
                        break;
                    }
                }
            }
            if !Self::in_volume(win, q)? {
                (edge, at_edge) = (true, k == 1);
                break;
            }
            // The section there, centred, must still be the lumen's size
            // (not a sliver of it cut by the volume's edge).
            match self.sect.find_near(win, &Plane::normal_to(q, t), 0.0) {
                Ok((_, area)) if (min_area..=max_area).contains(&area) => {}
                Err(SectionFault::NotReady) => return Err(NotReady),
                _ => continue,
            }
            self.radius_mm = radius;
            if k > 1 {
                self.gvf = None; // the box moved away: a cold start
                self.segment_starts.push(n);
                self.new_gaps.push(Gap {
                    from: last,
                    to: q,
                    from_arc_mm: self.placed_arc_mm,
                    to_arc_mm: self.placed_arc_mm + (q - last).length(),
                });
            }
            return Ok(Some(Placed { q, t, uncentred }));
        }
        self.ended_at_edge = at_edge;
        self.end(if edge || steps == 0 {
            "the lumen ends (no lumen ahead of the last node)".into()
        } else {
            format!(
                "the lumen ends (no lumen within snake.max_gap_mm = {} mm ahead of the last node)",
                self.cfg.snake.max_gap_mm
            )
        });
        Ok(None)
    }

    /// Counts a discarded section; too many in a row means the lumen is lost
    /// (no ring can follow), and the tracking ends there.
    fn note_discard(&mut self) {
        self.discards_in_row += 1;
        if self.discards_in_row >= LOST_AFTER_DISCARDS && self.state == State::Tracking {
            self.end(format!(
                "lost the lumen: {LOST_AFTER_DISCARDS} sections in a row discarded"
            ));
        }
    }

    /// Makes the rings of every node whose neighbours `hw` ahead exist.
    fn emit_rings(
        &mut self,
        win: &SliceWindow,
        now_ms: &dyn Fn() -> f64,
        out: &mut Vec<Output>,
    ) -> bool {
        let hw = self.cfg.snake.tangent_half_width;
        let ended = self.state == State::Ended;
        let mut any = false;
        while self.next_ring < self.nodes.len() && (ended || self.next_ring + hw < self.nodes.len())
        {
            let i = self.next_ring;
            let a = i.saturating_sub(hw).max(self.segment_start(i));
            let mut b = (i + hw).min(self.segment_end(i));
            // Nodes ahead that the sections could not centre (where the
            // lumen leaves the volume) steer no earlier ring's tangent. (Where
            // it enters, the first whole node keeps them: a window on its
            // far side alone tilts its ring more than they do.)
            self.uncentred.retain(|&u| u + hw >= i);
            if let Some(&u) = self.uncentred.iter().find(|&&u| u > i && u <= b) {
                b = u - 1;
            }
            let t = if b > a {
                snake::tangents(&self.nodes[a..=b], hw)[i - a]
            } else {
                self.placed_tangent(i)
            };
            let p = self.nodes[i];
            let e1 = match self.frame {
                None => any_perpendicular(t),
                Some((r, ti, pi)) => snake::reflect_frame(pi, ti, r, p, t),
            };
            let plane = Plane {
                origin: p,
                normal: t,
                e1,
                e2: t.cross(e1),
            };
            let c = match self.sect.contour(win, &plane) {
                Err(SectionFault::NotReady) => return any,
                other => other,
            };
            // Where the sections start or stop being whole (the volume's
            // edge cuts them), one more ring at the last whole position
            // between the two nodes, found by bisection: the mesh reaches as
            // close to the edge as the data allows.
            let step = if i > 0 {
                (p - self.nodes[i - 1]).length()
            } else {
                0.0
            };
            let edge = match (&c, self.last) {
                (Ok(_), Some(last)) if self.prev.is_none() && last.truncated => Some((last, true)),
                (Err(SectionFault::Truncated), Some(last)) if last.accepted => Some((last, false)),
                _ => None,
            };
            if let Some((last, entering)) = edge {
                match self.edge_ring(win, last, (p, t), entering) {
                    Err(NotReady) => return any,
                    Ok(Some((past_last_mm, pl))) => {
                        let arc = self.arc_mm + past_last_mm;
                        self.accept(win, pl, arc, now_ms, out);
                    }
                    Ok(None) => {}
                }
            }
            if i > 0 {
                self.arc_mm += step;
            }
            self.frame = Some((e1, t, p));
            self.next_ring += 1;
            any = true;
            let truncated = matches!(c, Err(SectionFault::Truncated));
            let accepted = match c {
                Ok(c) => self.accept_contour(win, plane, c, self.arc_mm, now_ms, out),
                Err(f) => {
                    out.push(Output::Discard(Discard {
                        center: p,
                        reason: f.reason(),
                    }));
                    self.note_discard();
                    false
                }
            };
            self.last = Some(LastNode {
                p,
                t,
                e1,
                truncated,
                accepted,
            });
        }
        any
    }

    /// The ring at the whole section nearest the volume's edge between the
    /// last node and this one: `entering` (sections become whole at this
    /// node) searches from this node back, else from the last node on.
    /// Returns its arc length past the last node (mm) and the plane.
    fn edge_ring(
        &mut self,
        win: &SliceWindow,
        last: LastNode,
        (p, t): (DVec3, DVec3),
        entering: bool,
    ) -> Result<Option<(f64, Plane)>, NotReady> {
        // The whole section's ring moved along its own normal towards the
        // other node (whose section is cut, and whose node no section
        // centred): its node and tangent are the ones to trust, and a tilt
        // or a sideways shift between two rings this close would fold or
        // skew the cells between them.
        let n = if entering { t } else { last.t };
        let h = (p - last.p).dot(n).max(0.0);
        let origin_at = |f: f64| {
            if entering {
                p - n * ((1.0 - f) * h)
            } else {
                last.p + n * (f * h)
            }
        };
        let plane_at = |f: f64| {
            let o = origin_at(f);
            let e1 = snake::reflect_frame(last.p, last.t, last.e1, o, n);
            Plane {
                origin: o,
                normal: n,
                e1,
                e2: n.cross(e1),
            }
        };
        // (whole, cut): the fractions known to give a whole and a cut section.
        let (mut whole, mut cut) = if entering { (1.0, 0.0) } else { (0.0, 1.0) };
        for _ in 0..6 {
            let mid = 0.5 * (whole + cut);
            match self.sect.contour(win, &plane_at(mid)) {
                Ok(_) => whole = mid,
                Err(SectionFault::NotReady) => return Err(NotReady),
                Err(_) => cut = mid,
            }
        }
        // Worth a ring only if it is not close on top of a node's: cells
        // between rings much nearer than their spacing are thin slabs that a
        // lateral shift skews (a hex O-grid's non-orthogonality).
        // (its distance from the whole ring, against the step)
        let gap = h * (if entering { 1.0 - whole } else { whole });
        let step = (p - last.p).length();
        let past_last_mm = if entering {
            step - (1.0 - whole) * h
        } else {
            whole * h
        };
        Ok((gap > EDGE_RING_MIN_GAP * step).then(|| (past_last_mm, plane_at(whole))))
    }

    /// Contours a plane and accepts the ring if it is whole and crosses
    /// nothing (used for the extra ring at the volume's edge).
    fn accept(
        &mut self,
        win: &SliceWindow,
        plane: Plane,
        arc_mm: f64,
        now_ms: &dyn Fn() -> f64,
        out: &mut Vec<Output>,
    ) {
        if let Ok(c) = self.sect.contour(win, &plane) {
            self.accept_contour(win, plane, c, arc_mm, now_ms, out);
        }
    }

    /// Orients, checks (eq. 8), aligns and emits the ring of a contour.
    /// Returns whether it was accepted.
    fn accept_contour(
        &mut self,
        win: &SliceWindow,
        plane: Plane,
        c: crate::method::sectioner::PlaneContour,
        arc_mm: f64,
        now_ms: &dyn Fn() -> f64,
        out: &mut Vec<Output>,
    ) -> bool {
        let mut world: Vec<DVec3> = c.nodes.iter().map(|q| plane.to_world(q[0], q[1])).collect();
        let center = plane.to_world(c.centroid[0], c.centroid[1]);
        if let Some(prev) = &self.prev {
            if let Some(x) = ring::check_crossing(&prev.plane, &prev.nodes, &plane, &world) {
                out.push(Output::Discard(Discard {
                    center,
                    reason: x.reason().into(),
                }));
                self.note_discard();
                return false;
            }
            ring::align(&prev.nodes, &mut world);
        }
        let (dmin, dmax) = caliper_of(&c.nodes);
        let r = Ring {
            index: self.rings,
            plane,
            nodes: world,
            center,
            area_mm2: c.area_mm2,
            perimeter_mm: c.perimeter_mm,
            min_diameter_mm: dmin,
            max_diameter_mm: dmax,
            arc_length_mm: arc_mm,
            finalized_by_slice: win.arrived().saturating_sub(1),
            emitted_ms: now_ms(),
            cut_by_border: c.cut_by_border,
        };
        self.rings += 1;
        self.discards_in_row = 0;
        self.prev = Some(r.clone());
        out.push(Output::Ring(r));
        true
    }
}

/// A node placed: its position, the direction it was placed along, and
/// whether no section could centre it (the volume's edge cut the first).
struct Placed {
    q: DVec3,
    t: DVec3,
    uncentred: bool,
}

/// The last node whose section was tried, for the edge rings.
#[derive(Debug, Clone, Copy)]
struct LastNode {
    p: DVec3,
    t: DVec3,
    e1: DVec3,
    truncated: bool,
    accepted: bool,
}

/// Nodes in the fit that predicts the direction ahead of the last node.
const TANGENT_FIT_NODES: usize = 6;
/// Placement directions kept (of the last nodes): far more than the rings
/// ever lag behind the placed nodes.
const KEPT_TANGENTS: usize = 256;
/// Nodes whose section radius sets the size expected after a gap.
const RECENT_RADII: usize = 16;

/// The tangent at the last of `pts` from a least-squares quadratic through
/// them (node index as parameter): second-order, so it follows a bend, and
/// a fit, so one node's noise does not swing it. `None` for fewer than 2.
pub fn end_tangent(pts: &[DVec3]) -> Option<DVec3> {
    let m = pts.len();
    if m < 2 {
        return None;
    }
    if m == 2 {
        return (pts[1] - pts[0]).try_normalize();
    }
    // Parameter u = i - (m-1) ≤ 0; fit p(u) = a + b u + c u²; tangent ∝ b.
    let us: Vec<f64> = (0..m).map(|i| i as f64 - (m - 1) as f64).collect();
    let (mut s0, mut s1, mut s2, mut s3, mut s4) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for u in &us {
        s0 += 1.0;
        s1 += u;
        s2 += u * u;
        s3 += u * u * u;
        s4 += u * u * u * u;
    }
    let mut t = DVec3::ZERO;
    for a in 0..3 {
        let (mut y0, mut y1, mut y2) = (0.0, 0.0, 0.0);
        for (u, p) in us.iter().zip(pts) {
            y0 += p[a];
            y1 += u * p[a];
            y2 += u * u * p[a];
        }
        // Cramer's rule on [[s0 s1 s2][s1 s2 s3][s2 s3 s4]] (a b c) = (y0 y1 y2), for b.
        let det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2);
        let db = s0 * (y1 * s4 - s3 * y2) - y0 * (s1 * s4 - s3 * s2) + s2 * (s1 * y2 - y1 * s2);
        if det.abs() < 1e-12 {
            return (pts[m - 1] - pts[m - 2]).try_normalize();
        }
        t[a] = db / det;
    }
    t.try_normalize()
}

/// Min and max caliper width of a closed polygon (mm), over 90 directions.
pub fn caliper_of(nodes: &[[f64; 2]]) -> (f64, f64) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn end_tangent_follows_a_circle() {
        let r = 15.0;
        let pts: Vec<DVec3> = (0..6)
            .map(|k| {
                let a = k as f64 / r;
                DVec3::new(r * a.cos(), r * a.sin(), 0.0)
            })
            .collect();
        let t = end_tangent(&pts).unwrap();
        let a = 5.0 / r;
        let want = DVec3::new(-a.sin(), a.cos(), 0.0);
        assert!(t.angle_between(want).to_degrees() < 0.5, "{t} vs {want}");
        let line: Vec<DVec3> = (0..4).map(|k| DVec3::new(0.0, 0.0, k as f64)).collect();
        assert!((end_tangent(&line).unwrap() - DVec3::Z).length() < 1e-12);
    }
}
