//! Which structure is the urethra: every lumen-like structure of the study
//! is a candidate, tracked on its own, its rings held back until one is
//! chosen by the rules below; then only the chosen one's rings go out.
//! A pelvic CT holds bone in every slice (marrow lies inside any contrast
//! window) and a contrast-filled bladder above the urethra: the first
//! lumen a slice shows is rarely the urethra.
//!
//! Candidates come from the slices' lumen regions, followed from slice to
//! slice: a region that continues none of the previous slice's starts a
//! structure; a region whose area falls below a quarter of its
//! structure's largest over the last 3 mm, after a structure at least
//! [`BLADDER_MIN_RADIUS_MM`] wide, is a **bladder neck**: the tube leaving
//! it is a candidate of its own, starting there.
//!
//! The rules, in order (also in the README and, per run, `report.json`'s
//! `selection`):
//! 1. **Width and rim**: a candidate whose semi-minor axis at its start,
//!    or whose mean section radius once tracked, passes
//!    [`MAX_URETHRA_RADIUS_MM`] is dropped (femoral and sacral marrow, a
//!    bladder); so is one whose regions are rimmed by voxels brighter than
//!    the window over more than [`BONE_RIM_FRACTION`] of their edge
//!    (marrow inside its cortex, or the partial-volume band on its
//!    surface: with a window `LO:HI` that stops below cortex, whatever the
//!    bone's width; not with a seed, which may lie on a urethra rimmed by
//!    a stent or calcifications); one that closes inside the volume before
//!    it is a tube (twice as long as wide) is dropped.
//! 2. **Seed** (`--seed`, `input.seed`): the candidate that passes within
//!    [`SEED_REACH_MM`] of the seed is chosen, wherever along it the seed
//!    lies; none other is.
//! 3. **Bladder neck**: without a seed, a candidate leaving a bladder neck
//!    is chosen as soon as it is a tube.
//! 4. **Framing**: without a seed and before any bladder-like structure, a
//!    tube entering through the first slice within the middle half of the
//!    field of view, nearest its centre, is chosen at once (a study framed
//!    on the urethra); any other tube once it is twice as long as wide,
//!    if it is the only one left and no bladder-like structure (wide,
//!    starting inside the volume) has been seen.
//! 5. At the end of the acquisition, of the tubes left, the one nearest
//!    the centre of the field of view if it is less than half as far from
//!    it as the next; otherwise no choice: the run stops with an error
//!    listing the candidates and asking for `--seed`.

use glam::DVec3;

use crate::core::config::Config;
use crate::core::frame::WorldFrame;
use crate::core::membership::Threshold;
use crate::field::window::{Blob, BlobLevels, SliceWindow};
use crate::method::track::{Output, TrackStats, Tracker};

/// The widest urethra section the rules accept (semi-minor axis, mm): a
/// urethra is 1.5–4 mm in radius when it carries contrast; femoral marrow
/// is 8–12 mm, a bladder tens of mm.
pub const MAX_URETHRA_RADIUS_MM: f64 = 6.0;
/// A structure at least this wide (semi-minor axis, mm) whose regions then
/// fall to a quarter of their area is a bladder, and the fall its neck.
pub const BLADDER_MIN_RADIUS_MM: f64 = 8.0;
/// A structure whose regions' rims (rays out from their edges to the first
/// voxel outside the window, [`crate::field::window::RIM_REACH_MM`]) lie
/// above the intensity window over more than this fraction is bone:
/// marrow inside its cortex (rimmed all round), or the band of partial
/// volume on the cortex's outer surface, whose voxels between cortex and
/// tissue fall inside the window (rimmed on its cortex side: 41–45 % on
/// the pelvis phantoms). Contrast in a urethra or bladder lies in soft
/// tissue (0 %).
pub const BONE_RIM_FRACTION: f64 = 0.25;
/// The rim rule waits for this many pixels of rim, so that a speck is not
/// judged.
const BONE_RIM_MIN_PIXELS: usize = 12;
/// How near the seed a candidate's centre line must pass, mm.
pub const SEED_REACH_MM: f64 = 5.0;
/// The span over which a neck's fall in area is looked for, mm.
const NECK_SPAN_MM: f64 = 3.0;
/// A neck: a region of at most this fraction of its structure's largest.
const NECK_AREA_FRACTION: f64 = 0.25;
/// Rule 4's "middle half": the inscribed ellipse shrunk to this.
const FRAMED_FRACTION: f64 = 0.5;
/// A ring next to the neck whose area passes this many times the tube's
/// section there (the median area of its rings held when it was chosen)
/// is the bladder's funnel, not the urethra.
pub const FUNNEL_AREA_RATIO: f64 = 1.4;

/// Where a candidate stands.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "state", content = "why")]
pub enum Standing {
    Pending,
    Dropped(String),
    Chosen(String),
}

/// One candidate structure, as `report.json` lists it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CandidateInfo {
    pub index: usize,
    /// Where its first region is, mm (output frame), and its slice.
    pub start: [f64; 3],
    pub start_slice: usize,
    /// The farthest slice its tracking reached (its first if never
    /// tracked): with `start_slice`, the slices it spans, also where the
    /// tube turns back across the slices at its end.
    pub last_slice: usize,
    /// Its width: twice the mean section radius tracked, or the first
    /// region's minor axis, mm.
    pub width_mm: f64,
    /// Its distance from the field of view's centre at its start, as a
    /// fraction of the half-width (the inscribed ellipse is 1).
    pub off_centre: f64,
    /// The mean intensity of its regions' voxels inside the window, in
    /// the series' intensity units (HU for CT), over the slices followed
    /// while choosing; `null` for a mask.
    pub mean_intensity: Option<f64>,
    /// The fraction of its regions' rims brighter than the window (bone
    /// cortex); `null` for a mask.
    pub bright_rim: Option<f64>,
    /// It leaves a bladder at this neck (mm, output frame).
    pub bladder_neck: Option<[f64; 3]>,
    /// Its first rings left out of the mesh as the bladder's funnel (wider
    /// than [`FUNNEL_AREA_RATIO`] times the tube's section next to the
    /// neck, within two widths of the neck).
    pub funnel_rings_left_out: usize,
    #[serde(flatten)]
    pub standing: Standing,
}

struct Candidate {
    tracker: Option<Tracker>,
    held: Vec<Output>,
    info: CandidateInfo,
    neck_mm: Option<DVec3>,
    enters_first_slice: bool,
}

/// A region of the last slice scanned and the structure it belongs to.
#[derive(Clone)]
struct Followed {
    blob: Blob,
    structure: usize,
}

/// A structure's recent region areas (slice, mm²), its widest section
/// and its regions' levels, summed.
#[derive(Default, Clone)]
struct Structure {
    areas: Vec<(usize, f64)>,
    widest_mm: f64,
    started_inside: bool,
    levels: BlobLevels,
}

/// The candidates and the choice among them. Driven as a [`Tracker`] is.
pub struct Chooser {
    cfg: Config,
    spacing_mm: DVec3,
    seed_mm: Option<DVec3>,
    frame: WorldFrame,
    /// The intensity window the slices' levels are against (none: a mask).
    window: Option<Threshold>,
    candidates: Vec<Candidate>,
    chosen: Option<usize>,
    followed: Vec<Followed>,
    structures: Vec<Structure>,
    next_slice: usize,
    bladder_seen: bool,
    why_not: Option<String>,
    /// Whether some slice held lumen at all.
    any_lumen: bool,
    /// Rings of the chosen candidate left out so far (its ring indices
    /// are shifted down by as many, so that the log stays 0, 1, 2, …).
    ring_shift: usize,
    /// While the end of the bladder's funnel is still to come: the tube's
    /// section next to the neck that a funnel ring passes
    /// [`FUNNEL_AREA_RATIO`] times (mm², fixed when the tube is chosen).
    funnel_section_mm2: Option<f64>,
    /// The tracking work of the candidates dropped so far.
    other_work: TrackStats,
}

impl Chooser {
    /// `seed_mm`: the seed in the voxel frame (mm); `frame`: the output
    /// frame, for what the report and the errors say; `window`: the
    /// intensity window the slices' levels are against, if they have one.
    pub fn new(
        cfg: &Config,
        spacing_mm: DVec3,
        seed_mm: Option<DVec3>,
        frame: WorldFrame,
        window: Option<Threshold>,
    ) -> Self {
        let mut cfg = cfg.clone();
        // intensities through a ramp: the wall voxels hold partial volume
        cfg.field.partial_volume = window.is_some() && cfg.input.ramp_width > 0.0;
        Chooser {
            cfg,
            spacing_mm,
            seed_mm,
            frame,
            window,
            candidates: Vec::new(),
            chosen: None,
            followed: Vec::new(),
            structures: Vec::new(),
            next_slice: 0,
            bladder_seen: false,
            why_not: None,
            any_lumen: false,
            ring_shift: 0,
            funnel_section_mm2: None,
            other_work: TrackStats::default(),
        }
    }

    /// Whether the slices' levels against the window are still wanted: a
    /// choice is pending and the study has intensities.
    pub fn wants_levels(&self) -> bool {
        self.chosen.is_none() && self.window.is_some()
    }

    /// Every candidate so far, for the report.
    pub fn candidates(&self) -> Vec<CandidateInfo> {
        self.candidates.iter().map(|c| c.info.clone()).collect()
    }

    /// The chosen tracker, once there is one.
    fn chosen_tracker(&self) -> Option<&Tracker> {
        self.chosen
            .and_then(|i| self.candidates[i].tracker.as_ref())
    }

    /// The chosen structure's centre line nodes (none before a choice).
    pub fn nodes(&self) -> &[DVec3] {
        self.chosen_tracker().map_or(&[], |t| t.nodes())
    }

    /// The chosen structure's centre line nodes, moved out (none before a
    /// choice): the tracking is over.
    pub fn take_nodes(&mut self) -> Vec<DVec3> {
        self.chosen
            .and_then(|i| self.candidates[i].tracker.as_mut())
            .map_or_else(Vec::new, Tracker::take_nodes)
    }

    /// Why the chosen structure's tracking stopped.
    pub fn why_ended(&self) -> Option<&str> {
        self.chosen_tracker().and_then(|t| t.why_ended())
    }

    /// The chosen tracker's counters, plus every candidate's tracking work
    /// (the dropped ones' and those still pending).
    pub fn stats(&self) -> TrackStats {
        let mut s = self.chosen_tracker().map(|t| t.stats).unwrap_or_default();
        add_work(&mut s, &self.other_work);
        for (i, c) in self.candidates.iter().enumerate() {
            if Some(i) != self.chosen
                && let Some(t) = &c.tracker
            {
                add_work(&mut s, &t.stats);
            }
        }
        s
    }

    /// Candidates dropped so far.
    pub fn rejected(&self) -> usize {
        self.candidates
            .iter()
            .filter(|c| matches!(c.info.standing, Standing::Dropped(_)))
            .count()
    }

    /// Whether any slice held a lumen region big enough to start on.
    pub fn found_lumen(&self) -> bool {
        self.any_lumen
    }

    /// Why no candidate was chosen, once the acquisition has ended
    /// without a choice: the candidates and the remedy.
    pub fn why_no_choice(&self) -> Option<&str> {
        self.why_not.as_deref()
    }

    /// Does every step the arrived data allows.
    pub fn advance(&mut self, win: &SliceWindow, out: &mut Vec<Output>) {
        if let Some(i) = self.chosen {
            let c = &mut self.candidates[i];
            if let Some(t) = c.tracker.as_mut() {
                t.advance(win, &mut c.held);
                if let Some(z) = t.farthest_z_mm() {
                    c.info.last_slice = (z / self.spacing_mm.z).round().max(0.0) as usize;
                }
            }
            self.forward(i, out);
            return;
        }
        while self.next_slice < win.finalized() {
            self.scan(win, self.next_slice);
            self.next_slice += 1;
        }
        for i in 0..self.candidates.len() {
            let c = &mut self.candidates[i];
            if c.info.standing != Standing::Pending {
                continue;
            }
            if let Some(t) = c.tracker.as_mut() {
                t.advance(win, &mut c.held);
            }
            self.judge(i);
            if self.chosen.is_some() {
                break;
            }
        }
        if self.chosen.is_none() {
            self.choose_framed();
        }
        if self.chosen.is_none() && win.total().is_some_and(|n| self.next_slice >= n) {
            self.choose_at_end();
        }
        if let Some(i) = self.chosen {
            // the chosen one's held rings go out in order
            let c = &self.candidates[i];
            self.funnel_section_mm2 = c.neck_mm.map(|_| {
                // the median of the rings held now (its first two widths or
                // so), which neither a funnel ring or two nor a narrowing
                // right after them swings
                median_ring_area(&c.held).unwrap_or_else(|| {
                    let r = c.tracker.as_ref().map_or(0.0, |t| t.width_radius_mm());
                    std::f64::consts::PI * r * r
                })
            });
            self.forward(i, out);
        }
    }

    /// Sends on the chosen candidate's held outputs: the bladder's funnel
    /// left out, the ring indices shifted past it.
    fn forward(&mut self, i: usize, out: &mut Vec<Output>) {
        let c = &mut self.candidates[i];
        let (r_mm, neck) = (
            c.tracker.as_ref().map_or(0.0, |t| t.width_radius_mm()),
            c.neck_mm,
        );
        let funnel_reach_mm = 4.0 * r_mm + 2.0 * self.cfg.field.sigma_mm;
        for o in c.held.drain(..) {
            match o {
                Output::Ring(mut r) => {
                    let funnel = self.funnel_section_mm2.is_some_and(|section_mm2| {
                        neck.is_some_and(|n| (r.center - n).length() <= funnel_reach_mm)
                            && r.area_mm2 > FUNNEL_AREA_RATIO * section_mm2
                    });
                    if funnel {
                        self.ring_shift += 1;
                        c.info.funnel_rings_left_out += 1;
                        continue;
                    }
                    self.funnel_section_mm2 = None;
                    r.index -= self.ring_shift;
                    out.push(Output::Ring(r));
                }
                other => out.push(other),
            }
        }
    }
}

/// The median area of the rings among `held` (mm²), if there are three
/// or more.
fn median_ring_area(held: &[Output]) -> Option<f64> {
    let mut areas: Vec<f64> = held
        .iter()
        .filter_map(|o| match o {
            Output::Ring(r) => Some(r.area_mm2),
            _ => None,
        })
        .collect();
    areas.sort_by(f64::total_cmp);
    (areas.len() >= 3).then(|| areas[areas.len() / 2])
}

/// Adds `w`'s tracking work (snake iterations, GVF boxes and voxels,
/// pipelined nodes) to `s`.
fn add_work(s: &mut TrackStats, w: &TrackStats) {
    s.snake_iterations += w.snake_iterations;
    s.gvf_boxes += w.gvf_boxes;
    s.gvf_voxels += w.gvf_voxels;
    s.pipelined_nodes += w.pipelined_nodes;
}

mod rules;
