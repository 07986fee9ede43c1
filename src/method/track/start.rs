//! Where the lumen starts: its first appearance in the slices, the start
//! strategies, and the judgement whether a start is the tube or a blob.

use glam::DVec3;

use crate::core::geometry::Plane;
use crate::core::geometry::any_perpendicular;
use crate::field::volume::NotReady;
use crate::field::window::SliceWindow;
use crate::method::sectioner::{Discard, SectionFault};
use crate::method::track::{Output, Rejected, State, TrackStats, Tracker};

/// A structure that starts off the image's middle is a tube once its tracked
/// length reaches this many times its mean width; one that closes inside the volume shorter than that (a
/// sphere, a bladder: length about its width) is not the lumen. Its rings
/// are held back until then and it is dropped, and the search for the lumen
/// goes on past its first slice.
pub(super) const MIN_TUBE_ASPECT: f64 = 2.0;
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
/// Positions after the first (a width apart from the blob's end) tried for
/// a centred start of a tube lying along the slices.
const START_INWARD_TRIES: usize = 4;

impl Tracker {
    pub(super) fn search(&mut self, win: &SliceWindow, next_slice: usize) -> bool {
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
    pub(super) fn reject(&mut self, out: &mut Vec<Output>) {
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
    pub(super) fn window_runs_out(&self, win: &SliceWindow) -> bool {
        let Some(start) = self.stats.start_slice else {
            return false;
        };
        let reach_mm =
            2.0 * self.ref_radius_mm() + 2.0 * self.cfg.field.sigma_mm + self.cfg.field.margin_mm;
        let below = ((reach_mm / self.spacing_mm.z).ceil() as usize + 2).min(win.capacity() / 2);
        win.finalized() + below >= start + win.capacity()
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
}
