//! Where the lumen starts: its first appearance in the slices, the three
//! ways a start is placed (a tube crossing the slices, one more than 45°
//! from z, one lying along the slices), and the judgement whether what was
//! started on is the tube or a compact blob (bone, a bladder).

use glam::DVec3;

use crate::core::geometry::Plane;
use crate::core::geometry::any_perpendicular;
use crate::field::volume::NotReady;
use crate::field::window::{Blob, SliceWindow};
use crate::method::sectioner::{Discard, SectionFault};
use crate::method::track::{Output, Rejected, State, TrackStats, Tracker};

/// A structure that starts off the image's middle is a tube once its tracked
/// length reaches this many times its mean width; one that closes inside the
/// volume shorter than that (a sphere, a bladder: length about its width) is
/// not the lumen. Its rings are held back until then and it is dropped, and
/// the search for the lumen goes on past its first slice.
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
const ELONGATED_ASPECT: f64 = 4.0;
const ELONGATED_MIN_MM: f64 = 15.0;
/// How far apart (along z) the two first-appearance blobs that give the
/// starting direction are, mm.
const START_BASELINE_MM: f64 = 2.0;
/// Positions after the first (a width apart from the blob's end) tried for
/// a centred start of a tube lying along the slices.
const START_INWARD_TRIES: usize = 4;

/// A start: the first node (mm) and the unit direction it heads in.
type Start = (DVec3, DVec3);

impl Tracker {
    /// Looks for the lumen's first appearance in slice `next_slice` and
    /// starts tracking it there, or moves the search on to the next slice.
    /// Returns whether it progressed (not: the slices it needs are not
    /// final yet; retried from the same state).
    pub(super) fn search(&mut self, win: &SliceWindow, next_slice: usize) -> bool {
        if next_slice >= win.finalized() {
            return false;
        }
        let Some(blob) = self.first_appearance(win, next_slice) else {
            self.state = match self.start_on {
                // a candidate's region is not there (any more)
                Some(_) => State::Done,
                None => State::Searching {
                    next_slice: next_slice + 1,
                },
            };
            return true;
        };
        let lying = lies_along_slices(&blob);
        let Ok((node, tangent)) = self.start_of(win, next_slice, &blob, lying) else {
            return false;
        };
        self.begin(win, next_slice, &blob, lying, node, tangent);
        true
    }

    /// Of the regions of slice `slice` with lumen (past the noise-speck
    /// size, and not part of a structure already dropped), the nearest the
    /// image centre: a study is framed on the urethra; a bright structure
    /// beside it — bone — rarely is.
    fn first_appearance(&self, win: &SliceWindow, slice: usize) -> Option<Blob> {
        let iso = self.cfg.contour.iso_level;
        let min_area_mm2 = self.cfg.input.min_start_area_mm2;
        let blobs = win.blobs(slice, iso);
        if let Some((_, at)) = self.start_on {
            // a candidate: the region at its start point
            let off_mm = |blob: &Blob| (blob.centroid_mm - at).truncate().length();
            return blobs
                .into_iter()
                .filter(|blob| blob.area_mm2 >= min_area_mm2)
                .filter(|blob| off_mm(blob) <= 2.0 * blob.sd_major_mm + 1.0)
                .min_by(|x, y| off_mm(x).total_cmp(&off_mm(y)));
        }
        let centre_mm = image_centre_mm(win);
        let off_centre_mm = |blob: &Blob| (blob.centroid_mm - centre_mm).truncate().length();
        blobs
            .into_iter()
            .filter(|blob| blob.area_mm2 >= min_area_mm2 && !self.in_rejected(blob))
            .min_by(|x, y| off_centre_mm(x).total_cmp(&off_centre_mm(y)))
    }

    /// Which start fits the first appearance `blob` of slice `slice`: one
    /// function per kind of start.
    fn start_of(
        &mut self,
        win: &SliceWindow,
        slice: usize,
        blob: &Blob,
        lying: bool,
    ) -> Result<Start, NotReady> {
        if lying {
            return self.start_lying_along(win, blob);
        }
        match self.direction_across(win, slice, blob)? {
            Some(dir) if dir.z > std::f64::consts::FRAC_1_SQRT_2 => Ok(start_crossing(blob, dir)),
            Some(dir) if dir.z > 0.0 => self.start_oblique(win, blob, dir),
            // No second cut to aim by: along z, and the centroids turn the
            // tracking.
            _ => Ok((blob.centroid_mm, DVec3::Z)),
        }
    }

    /// A tube lying along the slices: start at one end of the blob, heading
    /// along it — centred on its section once the slices above have arrived
    /// (the first blob is the tube's underside, not its axis). Half a
    /// standard deviation of its width in from the end (the rings reach
    /// close to where the tube leaves the image); where that section is cut
    /// (the blob runs out through an image corner), a width further in, a
    /// few times, before the blob's own point stands (off the axis: a
    /// tilted first step).
    fn start_lying_along(&mut self, win: &SliceWindow, blob: &Blob) -> Result<Start, NotReady> {
        let e1 = any_perpendicular(blob.major);
        let mut start = None;
        for try_index in 0..=START_INWARD_TRIES {
            // How far in from the end, in standard deviations of the width.
            let inward = if try_index == 0 {
                0.5
            } else {
                2.0 * try_index as f64
            };
            let origin = blob.ends_mm.0 + blob.major * (inward * blob.sd_minor_mm);
            let plane = Plane {
                origin,
                normal: blob.major,
                e1,
                e2: blob.major.cross(e1),
            };
            match self.sectioner.centroid(win, &plane, f64::INFINITY) {
                Ok((centroid, _)) => {
                    start = Some(plane.to_world(centroid[0], centroid[1]));
                    break;
                }
                Err(SectionFault::NotReady) => return Err(NotReady),
                Err(_) => {}
            }
        }
        let uncentred = blob.ends_mm.0 + blob.major * (2.0 * blob.sd_minor_mm);
        Ok((start.unwrap_or(uncentred), blob.major))
    }

    /// For a tube crossing the slices: its direction from the centroid of
    /// `blob` (in slice `slice`) to that of the blob it becomes a few slices
    /// on (an oblique cut's centroid lies on the axis); `None` if there is
    /// no such blob near enough.
    fn direction_across(
        &self,
        win: &SliceWindow,
        slice: usize,
        blob: &Blob,
    ) -> Result<Option<DVec3>, NotReady> {
        let iso = self.cfg.contour.iso_level;
        let min_area_mm2 = self.cfg.input.min_start_area_mm2;
        let slice_mm = win.spacing_mm().z;
        let ahead = slice + ((START_BASELINE_MM / slice_mm).ceil() as usize).max(1);
        let last_slice = win.total().map(|slices| slices.saturating_sub(1));
        let ahead = last_slice.map_or(ahead, |last| ahead.min(last));
        if ahead >= win.finalized() {
            return Err(NotReady); // wait for those slices
        }
        let later = win
            .blobs(ahead, iso)
            .into_iter()
            .filter(|later| later.area_mm2 >= min_area_mm2)
            .min_by(|x, y| {
                let dx = (x.centroid_mm - blob.centroid_mm).truncate().length();
                let dy = (y.centroid_mm - blob.centroid_mm).truncate().length();
                dx.total_cmp(&dy)
            });
        Ok(later
            .filter(|later| {
                ahead > slice
                    && (later.centroid_mm - blob.centroid_mm).truncate().length()
                        < 4.0 * (ahead - slice) as f64 * slice_mm
            })
            .and_then(|later| (later.centroid_mm - blob.centroid_mm).try_normalize()))
    }

    /// A tube more than 45° from z: the first cut is a long oblique
    /// ellipse, and the section normal to the axis there reaches below the
    /// slice. Start up the axis `dir` where that section clears it (its
    /// radius: half the cut's minor width), centred on it.
    fn start_oblique(
        &mut self,
        win: &SliceWindow,
        blob: &Blob,
        dir: DVec3,
    ) -> Result<Start, NotReady> {
        let section_radius_mm = 2.0 * blob.sd_minor_mm;
        let lift_mm =
            (section_radius_mm * (1.0 - dir.z * dir.z).sqrt() + self.cfg.field.sigma_mm) / dir.z;
        let lifted = blob.centroid_mm + dir * lift_mm;
        let plane = Plane::normal_to(lifted, dir);
        match self.sectioner.centroid(win, &plane, f64::INFINITY) {
            Ok((centroid, _)) => Ok((plane.to_world(centroid[0], centroid[1]), dir)),
            Err(SectionFault::NotReady) => Err(NotReady),
            Err(_) => match Self::in_volume(win, lifted)? {
                true => Ok((lifted, dir)),
                // (a short volume, or the start at its side)
                false => Ok((blob.centroid_mm, dir)),
            },
        }
    }

    /// Starts tracking at `node`, heading along `tangent`, on the first
    /// appearance `blob` of slice `slice`.
    fn begin(
        &mut self,
        win: &SliceWindow,
        slice: usize,
        blob: &Blob,
        lying: bool,
        node: DVec3,
        tangent: DVec3,
    ) {
        self.confirmed = is_trusted_start(win, blob);
        self.radius_mm = (blob.area_mm2 / std::f64::consts::PI).sqrt();
        self.node_radii.push(if lying {
            2.0 * blob.sd_minor_mm
        } else {
            self.radius_mm
        });
        self.nodes.push(node);
        self.max_node_z_mm = self.max_node_z_mm.max(node.z);
        self.push_tangent(tangent);
        self.stats.nodes = 1;
        self.stats.start_slice = Some(slice);
        self.state = State::Tracking;
    }

    /// Tube or blob, while tracking a structure not yet confirmed: it is
    /// the tube once its nodes reach [`Tracker::tube_length_mm`] from the
    /// first (or when its first slice is about to leave the window, so no
    /// ring is lost); nodes that wander thrice that far without reaching
    /// it end the tracking (and [`Tracker::judge_at_end`] drops it).
    pub(super) fn judge_tube(&mut self, win: &SliceWindow) {
        if self.confirmed || self.state != State::Tracking {
            return;
        }
        let need_mm = self.tube_length_mm();
        self.confirmed = (self.nodes.len() >= 3 && self.reach_mm() >= need_mm)
            // Judged no longer than the window keeps the
            // slices its first rings need.
            || self.window_runs_out(win);
        if !self.confirmed && self.placed_arc_mm > 3.0 * need_mm.max(self.reach_mm()) {
            // Thrice the length a tube would have needed and
            // still no farther: going round inside a blob.
            self.end(format!(
                "the nodes wander within {:.1} mm of the first",
                self.reach_mm()
            ));
        }
    }

    /// Tube or blob, once the tracking of a structure not yet confirmed has
    /// ended: one cut off by the volume is as much tube as there is (and
    /// its gaps go out); one that closed inside the volume is dropped.
    pub(super) fn judge_at_end(&mut self, out: &mut Vec<Output>) {
        if self.ended_at_edge {
            self.confirmed = true;
            self.flush_gaps(out);
        } else {
            self.reject(out);
        }
    }

    /// The tracked length (mm) that makes a structure a tube:
    /// [`MIN_TUBE_ASPECT`] times its mean width.
    pub(super) fn tube_length_mm(&self) -> f64 {
        MIN_TUBE_ASPECT * 2.0 * self.mean_radius_mm()
    }

    /// Drops the structure tracked so far (it closed inside the volume
    /// before it was [`MIN_TUBE_ASPECT`] times as long as wide), reports it
    /// as a discard, and searches again from the slice after its first.
    fn reject(&mut self, out: &mut Vec<Output>) {
        let start = self.stats.start_slice.unwrap_or(0);
        let node_count = self.nodes.len().max(1) as f64;
        let centre = self.nodes.iter().copied().sum::<DVec3>() / node_count;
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
        fresh.state = match self.start_on {
            // a candidate's tracker searches no further
            Some(_) => State::Done,
            None => State::Searching {
                next_slice: start + 1,
            },
        };
        fresh.start_on = self.start_on;
        if self.start_on.is_some() {
            fresh.why_ended = Some(format!("dropped as compact ({why})"));
        }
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
        let below_slices =
            ((reach_mm / self.spacing_mm.z).ceil() as usize + 2).min(win.capacity() / 2);
        win.finalized() + below_slices >= start + win.capacity()
    }

    /// The mean section radius of the nodes placed after the first, mm.
    pub(super) fn mean_radius_mm(&self) -> f64 {
        self.sum_radius_mm / self.nodes.len().saturating_sub(1).max(1) as f64
    }

    /// How far the tracking has gone from its first node, mm: the length of
    /// a tube, but no more than the width of a blob the nodes wander in.
    pub(super) fn reach_mm(&self) -> f64 {
        let first = self.nodes.first().copied().unwrap_or_default();
        self.nodes
            .iter()
            .map(|&node| (node - first).length())
            .fold(0.0, f64::max)
    }

    /// Is this region part of a structure already dropped?
    fn in_rejected(&self, blob: &Blob) -> bool {
        let margin_mm = self.cfg.snake.spacing_mm + self.spacing_mm.max_element();
        self.rejected.iter().any(|structure| {
            structure.nodes.iter().any(|&(node, radius_mm)| {
                (node - blob.centroid_mm).length() <= radius_mm + margin_mm
            })
        })
    }
}

/// A first appearance more than [`ELONGATED_ASPECT`] : 1 and longer than
/// [`ELONGATED_MIN_MM`]: a tube lying along the slices.
fn lies_along_slices(blob: &Blob) -> bool {
    let length_mm = (blob.ends_mm.1 - blob.ends_mm.0).length();
    blob.sd_major_mm > ELONGATED_ASPECT * blob.sd_minor_mm.max(1e-9) && length_mm > ELONGATED_MIN_MM
}

/// A tube crossing the slices within 45° of z: it starts at its first
/// region's centroid (on the axis), heading along `dir`.
fn start_crossing(blob: &Blob, dir: DVec3) -> Start {
    (blob.centroid_mm, dir)
}

/// The image's centre in the slice plane (z = 0), mm.
fn image_centre_mm(win: &SliceWindow) -> DVec3 {
    let dims = win.dims();
    let spacing = win.spacing_mm();
    DVec3::new(
        (dims[0] - 1) as f64 * spacing.x,
        (dims[1] - 1) as f64 * spacing.y,
        0.0,
    ) * 0.5
}

/// A study is framed on the urethra: a start in the image's middle (inside
/// the inscribed ellipse shrunk to [`TRUSTED_CENTRE_FRACTION`]) is the
/// lumen; one farther out (bone in a corner) has to show it is a tube
/// before its rings go out (see [`MIN_TUBE_ASPECT`]).
fn is_trusted_start(win: &SliceWindow, blob: &Blob) -> bool {
    let dims = win.dims();
    let spacing = win.spacing_mm();
    let off = (blob.centroid_mm - image_centre_mm(win)).truncate()
        / glam::DVec2::new(
            0.5 * dims[0] as f64 * spacing.x,
            0.5 * dims[1] as f64 * spacing.y,
        );
    off.length() <= TRUSTED_CENTRE_FRACTION
}
