//! The chooser's steps: following the slices' regions into structures
//! (and bladder necks), spawning candidates, and the rules of
//! [`super`] applied to them.

use std::f64::consts::PI;

use glam::{DVec2, DVec3};

use super::{
    BLADDER_MIN_RADIUS_MM, BONE_RIM_FRACTION, BONE_RIM_MIN_PIXELS, Candidate, CandidateInfo,
    Chooser, FRAMED_FRACTION, MAX_URETHRA_RADIUS_MM, NECK_AREA_FRACTION, NECK_SPAN_MM,
    SEED_REACH_MM, Standing, Structure,
};
use crate::field::window::{Blob, BlobLevels, SliceWindow};
use crate::method::track::{Output, Tracker};

/// A start this close to the centre (the inscribed ellipse is 1) is the
/// urethra at once when it is the first slice's only tube-wide region.
const LONE_FRAMED_FRACTION: f64 = 0.8;

/// A region's semi-minor axis, mm (a uniform ellipse's standard deviation
/// along an axis is half its semi-axis).
fn semi_minor_mm(blob: &Blob) -> f64 {
    2.0 * blob.sd_minor_mm
}

fn equivalent_radius_mm(blob: &Blob) -> f64 {
    (blob.area_mm2 / PI).sqrt()
}

/// How far `p` lies from the centre of the field of view, in half-widths
/// (the inscribed ellipse is 1).
fn off_centre(win: &SliceWindow, p: DVec3) -> f64 {
    let dims = win.dims();
    let sp = win.spacing_mm();
    let half = DVec2::new(
        0.5 * (dims[0] - 1) as f64 * sp.x,
        0.5 * (dims[1] - 1) as f64 * sp.y,
    );
    ((p.truncate() - half) / half.max(DVec2::splat(f64::MIN_POSITIVE))).length()
}

impl Chooser {
    /// Follows slice `k`'s regions into the structures of slice `k − 1`,
    /// spawning a candidate for each new structure and each bladder neck.
    pub(super) fn scan(&mut self, win: &SliceWindow, k: usize) {
        let iso = self.cfg.contour.iso_level;
        let min_area = self.cfg.input.min_start_area_mm2;
        let blobs: Vec<Blob> = win
            .blobs(k, iso)
            .into_iter()
            .filter(|b| b.area_mm2 >= min_area)
            .collect();
        self.any_lumen |= !blobs.is_empty();
        let span = (NECK_SPAN_MM / self.spacing_mm.z).ceil() as usize;
        let reach = self.spacing_mm.max_element();
        let mut next = Vec::with_capacity(blobs.len());
        for blob in blobs {
            let r = equivalent_radius_mm(&blob);
            let gap = |f: &super::Followed| {
                (f.blob.centroid_mm - blob.centroid_mm).truncate().length()
                    - equivalent_radius_mm(&f.blob)
                    - r
            };
            let prev = self
                .followed
                .iter()
                .filter(|f| gap(f) <= reach)
                .min_by(|a, b| gap(a).total_cmp(&gap(b)))
                .map(|f| f.structure);
            let structure = match prev {
                None => self.start_structure(win, k, &blob, None),
                Some(s) => {
                    let st = &self.structures[s];
                    let recent_max = st
                        .areas
                        .iter()
                        .filter(|(slice, _)| slice + span >= k)
                        .map(|a| a.1)
                        .fold(0.0, f64::max);
                    let neck = st.widest_mm >= BLADDER_MIN_RADIUS_MM
                        && blob.area_mm2 <= NECK_AREA_FRACTION * recent_max
                        && semi_minor_mm(&blob) <= MAX_URETHRA_RADIUS_MM;
                    if neck {
                        self.start_structure(win, k, &blob, Some(blob.centroid_mm))
                    } else {
                        s
                    }
                }
            };
            let st = &mut self.structures[structure];
            st.areas.retain(|(slice, _)| slice + span >= k);
            st.areas.push((k, blob.area_mm2));
            st.widest_mm = st.widest_mm.max(semi_minor_mm(&blob));
            self.bladder_seen |= st.started_inside && st.widest_mm >= BLADDER_MIN_RADIUS_MM;
            if let Some(l) = blob.levels {
                st.levels += l;
                self.judge_levels(structure);
            }
            next.push(super::Followed { blob, structure });
        }
        self.followed = next;
    }

    /// Candidate `i`'s mean intensity and bright rim from its structure's
    /// levels so far; the rim rule (1) on a pending candidate.
    fn judge_levels(&mut self, i: usize) {
        let (Some(window), l) = (self.window, self.structures[i].levels) else {
            return;
        };
        let seeded = self.seed_mm.is_some();
        let info = &mut self.candidates[i].info;
        if matches!(info.standing, Standing::Dropped(_)) && info.bright_rim.is_some() {
            // its figures stay those it was dropped on
            return;
        }
        if l.in_window > 0 {
            info.mean_intensity = window.level_value(l.level_sum / l.in_window as f64);
        }
        if l.rim == 0 {
            return;
        }
        let bright = l.rim_above as f64 / l.rim as f64;
        info.bright_rim = Some(bright);
        // with a seed the user has said which structure it is: a urethra
        // rimmed by something bright (a stent, calcifications) stays
        if info.standing == Standing::Pending
            && !seeded
            && l.rim >= BONE_RIM_MIN_PIXELS
            && bright > BONE_RIM_FRACTION
        {
            let why = format!(
                "{:.0} % of its rim is brighter than the window: bone marrow in its cortex",
                100.0 * bright
            );
            self.drop_candidate(i, why);
        }
    }

    /// A new structure from region `blob` of slice `k` (leaving a bladder
    /// at `neck_mm`, if given), and its candidate.
    fn start_structure(
        &mut self,
        win: &SliceWindow,
        k: usize,
        blob: &Blob,
        neck_mm: Option<DVec3>,
    ) -> usize {
        self.structures.push(Structure {
            areas: Vec::new(),
            widest_mm: 0.0,
            started_inside: k > 0 && neck_mm.is_none(),
            levels: BlobLevels::default(),
        });
        let half_width = semi_minor_mm(blob);
        let index = self.candidates.len();
        let standing = if half_width > MAX_URETHRA_RADIUS_MM {
            Standing::Dropped(format!(
                "{:.1} mm wide at its start: wider than a urethra (bone marrow, a bladder)",
                2.0 * half_width
            ))
        } else {
            Standing::Pending
        };
        let tracker = (standing == Standing::Pending)
            .then(|| Tracker::starting_on(&self.cfg, self.spacing_mm, k, blob.centroid_mm));
        self.candidates.push(Candidate {
            tracker,
            held: Vec::new(),
            info: CandidateInfo {
                index,
                start: self.frame.point(blob.centroid_mm).to_array(),
                start_slice: k,
                last_slice: k,
                width_mm: 2.0 * half_width,
                off_centre: off_centre(win, blob.centroid_mm),
                mean_intensity: None,
                bright_rim: None,
                bladder_neck: neck_mm.map(|n| self.frame.point(n).to_array()),
                funnel_rings_left_out: 0,
                standing,
            },
            neck_mm,
            enters_first_slice: k == 0,
        });
        self.structures.len() - 1
    }

    /// Rules 1–3 on candidate `i` after its tracker advanced.
    pub(super) fn judge(&mut self, i: usize) {
        let seed = self.seed_mm;
        let c = &mut self.candidates[i];
        let Some(t) = c.tracker.as_ref() else {
            return;
        };
        if let Some(z) = t.farthest_z_mm() {
            c.info.last_slice = (z / self.spacing_mm.z).round().max(0.0) as usize;
        }
        let r = t.width_radius_mm();
        if t.nodes().len() > 1 {
            c.info.width_mm = 2.0 * r;
        }
        if t.nodes().len() > 2 && r > MAX_URETHRA_RADIUS_MM {
            let why = format!(
                "its sections average {:.1} mm across: wider than a urethra",
                2.0 * r
            );
            self.drop_candidate(i, why);
            return;
        }
        let rings = c
            .held
            .iter()
            .filter(|o| matches!(o, Output::Ring(_)))
            .count();
        if t.is_done() && rings < 2 {
            let why = t.why_ended().unwrap_or("its tracking ended").to_string();
            self.drop_candidate(i, format!("no tube: {why}"));
            return;
        }
        if let Some(seed) = seed {
            let near = t
                .nodes()
                .iter()
                .map(|n| (*n - seed).length())
                .fold(f64::INFINITY, f64::min);
            if near <= SEED_REACH_MM {
                self.choose(i, format!("passes within {near:.1} mm of the seed"));
            } else if t.is_done() {
                self.drop_candidate(i, format!("passes no nearer than {near:.1} mm to the seed"));
            }
            return;
        }
        if c.neck_mm.is_some() && is_tube(t) {
            self.choose(i, "leaves the bladder at its neck".into());
        }
    }

    /// Rule 4: a tube the study is framed on.
    pub(super) fn choose_framed(&mut self) {
        if self.seed_mm.is_some() {
            return;
        }
        let pending: Vec<usize> = (0..self.candidates.len())
            .filter(|&i| self.candidates[i].info.standing == Standing::Pending)
            .collect();
        if !self.bladder_seen {
            let first: Vec<usize> = pending
                .iter()
                .copied()
                .filter(|&i| self.candidates[i].enters_first_slice)
                .collect();
            let nearest = first.iter().copied().min_by(|&a, &b| {
                let (x, y) = (&self.candidates[a].info, &self.candidates[b].info);
                x.off_centre.total_cmp(&y.off_centre)
            });
            if let Some(i) = nearest {
                let limit = if first.len() == 1 {
                    LONE_FRAMED_FRACTION
                } else {
                    FRAMED_FRACTION
                };
                let c = &self.candidates[i];
                let started = c.tracker.as_ref().is_some_and(|t| t.is_confirmed());
                if c.info.off_centre <= limit && started {
                    let why = format!(
                        "enters through the first slice {:.2} of the half-width from the centre of the field of view",
                        c.info.off_centre
                    );
                    self.choose(i, why);
                    return;
                }
            }
        }
        if let [i] = pending[..]
            && !self.bladder_seen
            && self.candidates[i].tracker.as_ref().is_some_and(is_tube)
        {
            self.choose(i, "the only tube-like structure".into());
        }
    }

    /// Rule 5, once every candidate's tracking has ended.
    pub(super) fn choose_at_end(&mut self) {
        let pending: Vec<usize> = (0..self.candidates.len())
            .filter(|&i| self.candidates[i].info.standing == Standing::Pending)
            .collect();
        if pending.iter().any(|&i| {
            self.candidates[i]
                .tracker
                .as_ref()
                .is_some_and(|t| !t.is_done())
        }) {
            return;
        }
        let mut tubes: Vec<usize> = pending
            .iter()
            .copied()
            .filter(|&i| {
                let c = &self.candidates[i];
                c.held
                    .iter()
                    .filter(|o| matches!(o, Output::Ring(_)))
                    .count()
                    >= 2
            })
            .collect();
        tubes.sort_by(|&a, &b| {
            let (x, y) = (&self.candidates[a].info, &self.candidates[b].info);
            x.off_centre.total_cmp(&y.off_centre)
        });
        let decided = match tubes[..] {
            [] => false,
            [only] => {
                self.choose(only, "the only tube-like structure left".into());
                true
            }
            [a, b, ..] if self.seed_mm.is_none() => {
                let (x, y) = (
                    self.candidates[a].info.off_centre,
                    self.candidates[b].info.off_centre,
                );
                if x < 0.5 * y {
                    self.choose(a, format!("nearest the centre of the field of view ({x:.2} vs {y:.2} of the half-width)"));
                    true
                } else {
                    false
                }
            }
            _ => false,
        };
        if !decided && self.any_lumen {
            self.why_not = Some(self.no_choice_message());
        }
    }

    /// Chooses candidate `i`; the others' tracking stops.
    fn choose(&mut self, i: usize, why: String) {
        self.candidates[i].info.standing = Standing::Chosen(why);
        self.chosen = Some(i);
        for j in 0..self.candidates.len() {
            if j != i && self.candidates[j].info.standing == Standing::Pending {
                self.drop_candidate(j, format!("not followed: candidate {i} was chosen"));
            }
        }
    }

    /// Drops candidate `i` (`why` it is not the urethra): its tracker's
    /// work is kept for the counters, its held rings are let go.
    fn drop_candidate(&mut self, i: usize, why: String) {
        let c = &mut self.candidates[i];
        c.info.standing = Standing::Dropped(why);
        if let Some(t) = c.tracker.take() {
            super::add_work(&mut self.other_work, &t.stats);
        }
        c.held.clear();
    }

    /// The error when no candidate could be chosen.
    fn no_choice_message(&self) -> String {
        let mut text = match self.seed_mm {
            Some(seed) => format!(
                "no tube-like structure passes within {SEED_REACH_MM} mm of the seed {:?} mm",
                self.frame
                    .point(seed)
                    .to_array()
                    .map(|v| (v * 10.0).round() / 10.0)
            ),
            None if self
                .candidates
                .iter()
                .all(|c| matches!(c.info.standing, Standing::Dropped(_))) =>
            {
                "no tube found: every lumen-like structure was dropped as not the urethra"
                    .to_string()
            }
            None => "the rules cannot tell which structure is the urethra".to_string(),
        };
        text.push_str(&format!("; {} candidate(s):", self.candidates.len()));
        for c in &self.candidates {
            let i = &c.info;
            let standing = match &i.standing {
                Standing::Pending => "a tube".to_string(),
                Standing::Dropped(w) => format!("dropped: {w}"),
                Standing::Chosen(w) => format!("chosen: {w}"),
            };
            let mean = i
                .mean_intensity
                .map_or(String::new(), |m| format!(", mean intensity {m:.0}"));
            text.push_str(&format!(
                " [{}] at ({:.1}, {:.1}, {:.1}) mm, slices {}–{}, {:.1} mm wide, {:.2} off centre{mean}, {standing};",
                i.index, i.start[0], i.start[1], i.start[2], i.start_slice, i.last_slice, i.width_mm, i.off_centre
            ));
        }
        text.push_str(" pass --seed X,Y,Z (mm, the output frame) on the urethra");
        text
    }
}

/// A tube: tracked twice as far as it is wide.
fn is_tube(t: &Tracker) -> bool {
    t.is_confirmed() && t.nodes().len() >= 3 && t.reach() >= 4.0 * t.width_radius_mm()
}
