//! The volume's edges: where the lumen leaves the volume, nodes whose
//! section the edge cuts, the extra ring at the last whole section, and
//! the end of the tracking.

use glam::DVec3;

use crate::core::geometry::Plane;
use crate::field::volume::NotReady;
use crate::field::window::SliceWindow;
use crate::method::sectioner::SectionFault;
use crate::method::snake;
use crate::method::track::start::MIN_TUBE_ASPECT;
use crate::method::track::{LastNode, Output, State, Tracker};

/// The extra ring at the volume's edge is made only this far (a fraction of
/// the step between the two nodes) from the whole section's node.
const EDGE_RING_MIN_GAP: f64 = 0.4;

impl Tracker {
    pub(super) fn end(&mut self, why: String) {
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

    pub(super) fn in_volume(win: &SliceWindow, q: DVec3) -> Result<bool, NotReady> {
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

    /// The ring at the whole section nearest the volume's edge between the
    /// last node and this one: `entering` (sections become whole at this
    /// node) searches from this node back, else from the last node on.
    /// Returns its arc length past the last node (mm) and the plane.
    pub(super) fn edge_ring(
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
    pub(super) fn accept(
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
}
