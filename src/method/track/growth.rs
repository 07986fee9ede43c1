//! The snake's growth: placing the next node, settling it, centring it,
//! the gaps, and the rings made of the placed nodes.

use glam::DVec3;

use crate::core::geometry::Plane;
use crate::core::geometry::any_perpendicular;
use crate::field::volume::{LumenField, NotReady};
use crate::field::window::SliceWindow;
use crate::method::gvf;
use crate::method::ring::{self, Ring};
use crate::method::sectioner::{Discard, SectionFault};
use crate::method::snake::{self, SnakeParams};
use crate::method::track::{Gap, LastNode, Output, State, Tracker};

/// Sections in a row discarded after which the tracking has lost the lumen.
const LOST_AFTER_DISCARDS: usize = 12;

impl Tracker {
    fn snake_params(&self, win: &SliceWindow) -> SnakeParams {
        SnakeParams {
            l_des_mm: self.cfg.snake.spacing_mm,
            iterations: self.cfg.snake.iterations,
            tolerance_mm: self.cfg.snake.tolerance_mm,
            max_step_mm: self.cfg.snake.step_fraction * win.spacing_mm().min_element(),
            tangent_half_width: self.cfg.snake.tangent_half_width,
        }
    }

    /// Places the next node if the data allows. Returns whether it did (or
    /// ended the tracking).
    pub(super) fn place_next(&mut self, win: &SliceWindow) -> bool {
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

    pub(super) fn push_tangent(&mut self, t: DVec3) {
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
    pub(super) fn ref_radius_mm(&self) -> f64 {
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
    pub(super) fn emit_rings(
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

    /// Orients, checks (eq. 8), aligns and emits the ring of a contour.
    /// Returns whether it was accepted.
    pub(super) fn accept_contour(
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
