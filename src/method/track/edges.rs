//! The volume's edges and the end of the tracking: whether a point is in
//! the scanned volume, the nodes whose section the edge cuts (kept out of
//! the earlier rings' tangents), the extra ring at the last whole section
//! between such a node and a whole one, and ending the tracking.

use glam::DVec3;

use crate::core::geometry::Plane;
use crate::field::volume::NotReady;
use crate::field::window::SliceWindow;
use crate::method::sectioner::{PlaneContour, SectionFault};
use crate::method::snake;
use crate::method::track::{LastNode, Output, State, Tracker};

/// The extra ring at the volume's edge is made only this far (a fraction of
/// the step between the two nodes) from the whole section's node.
const EDGE_RING_MIN_STEP_FRACTION: f64 = 0.4;
/// Bisection steps that find the last whole section between two nodes.
const EDGE_BISECTIONS: usize = 6;

impl Tracker {
    /// Ends the tracking, for the reason `why` (reported).
    pub(super) fn end(&mut self, why: String) {
        tracing::info!(nodes = self.nodes.len(), "tracking ended: {why}");
        // A start taken for the lumen at once that ends inside the volume
        // before any ring or gap went out, and short of a tube's length, is
        // judged as any other structure: nothing of it is in the log yet
        // (section discards may be in the report).
        if self.confirmed
            && self.rings_out == 0
            && self.gaps_out == 0
            && !self.ended_at_edge
            && self.reach_mm() < self.tube_length_mm()
        {
            self.confirmed = false;
        }
        self.why_ended = Some(why);
        self.state = State::Ended;
    }

    /// Ends the tracking where the lumen leaves the scanned volume (cut
    /// off by it, so kept whatever its length).
    pub(super) fn leave_volume(&mut self) {
        self.ended_at_edge = true;
        self.end("the lumen leaves the scanned volume".into());
    }

    /// Whether the point `point` (mm) lies in the scanned volume: within
    /// half a voxel of its voxels. `Err`: past the slices final so far,
    /// while more may come.
    pub(super) fn in_volume(win: &SliceWindow, point: DVec3) -> Result<bool, NotReady> {
        let voxel = point / win.spacing_mm();
        let dims = win.dims();
        if voxel.x < -0.5
            || voxel.y < -0.5
            || voxel.z < -0.5
            || voxel.x > dims[0] as f64 - 0.5
            || voxel.y > dims[1] as f64 - 0.5
        {
            return Ok(false);
        }
        match win.total() {
            Some(slices) => Ok(voxel.z <= slices as f64 - 0.5),
            None if voxel.z > win.finalized() as f64 - 1.0 => Err(NotReady),
            None => Ok(true),
        }
    }

    /// The end of ring `index`'s tangent window, `window_end`, moved back
    /// to before the first node ahead of the ring that no section centred
    /// (where the lumen leaves the volume): such nodes steer no earlier
    /// ring's tangent. (Where it enters, the first whole node keeps them: a
    /// window on its far side alone tilts its ring more than they do.)
    pub(super) fn before_uncentred(&self, index: usize, window_end: usize) -> usize {
        match self
            .uncentred
            .iter()
            .find(|&&cut| cut > index && cut <= window_end)
        {
            Some(&cut) => cut - 1,
            None => window_end,
        }
    }

    /// Forgets the uncentred nodes too far behind ring `index` to matter
    /// any more.
    pub(super) fn forget_uncentred(&mut self, index: usize) {
        let half_width = self.cfg.snake.tangent_half_width;
        self.uncentred.retain(|&cut| cut + half_width >= index);
    }

    /// Where the sections start or stop being whole (the volume's edge
    /// cuts them), one more ring at the last whole position between the
    /// last node tried and this one (`node`, `tangent`, whose section gave
    /// `contour`), found by bisection: the mesh reaches as close to the
    /// edge as the data allows.
    pub(super) fn ring_at_last_whole_section(
        &mut self,
        win: &SliceWindow,
        contour: &Result<PlaneContour, SectionFault>,
        (node, tangent): (DVec3, DVec3),
        now_ms: &dyn Fn() -> f64,
        out: &mut Vec<Output>,
    ) -> Result<(), NotReady> {
        let (last, entering) = match (contour, self.last_tried) {
            (Ok(_), Some(last)) if self.prev_ring.is_none() && last.truncated => (last, true),
            (Err(SectionFault::Truncated), Some(last)) if last.accepted => (last, false),
            _ => return Ok(()),
        };
        if let Some((past_last_mm, plane)) = self.edge_ring(win, last, (node, tangent), entering)? {
            let arc_mm = self.ring_arc_mm + past_last_mm;
            self.accept(win, plane, arc_mm, now_ms, out);
        }
        Ok(())
    }

    /// The ring at the whole section nearest the volume's edge between the
    /// last node and this one: `entering` (sections become whole at this
    /// node) searches from this node back, else from the last node on.
    /// Returns its arc length past the last node (mm) and the plane.
    fn edge_ring(
        &mut self,
        win: &SliceWindow,
        last: LastNode,
        (node, tangent): (DVec3, DVec3),
        entering: bool,
    ) -> Result<Option<(f64, Plane)>, NotReady> {
        // The whole section's ring moved along its own normal towards the
        // other node (whose section is cut, and whose node no section
        // centred): its node and tangent are the ones to trust, and a tilt
        // or a sideways shift between two rings this close would fold or
        // skew the cells between them.
        let normal = if entering { tangent } else { last.tangent };
        // How far the two nodes are apart along that normal, mm.
        let depth_mm = (node - last.position).dot(normal).max(0.0);
        // The plane's origin a fraction of the way from the last node.
        let origin_at = |fraction: f64| {
            if entering {
                node - normal * ((1.0 - fraction) * depth_mm)
            } else {
                last.position + normal * (fraction * depth_mm)
            }
        };
        let plane_at = |fraction: f64| {
            let origin = origin_at(fraction);
            let e1 = snake::reflect_frame(last.position, last.tangent, last.e1, origin, normal);
            Plane {
                origin,
                normal,
                e1,
                e2: normal.cross(e1),
            }
        };
        // (whole, cut): the fractions known to give a whole and a cut section.
        let (mut whole, mut cut) = if entering { (1.0, 0.0) } else { (0.0, 1.0) };
        for _ in 0..EDGE_BISECTIONS {
            let mid = 0.5 * (whole + cut);
            match self.sectioner.has_contour(win, &plane_at(mid)) {
                Ok(_) => whole = mid,
                Err(SectionFault::NotReady) => return Err(NotReady),
                Err(_) => cut = mid,
            }
        }
        // Worth a ring only if it is not close on top of a node's: cells
        // between rings much nearer than their spacing are thin slabs that a
        // lateral shift skews (a hex O-grid's non-orthogonality).
        // (its distance from the whole ring, against the step)
        let gap_mm = depth_mm * (if entering { 1.0 - whole } else { whole });
        let step_mm = (node - last.position).length();
        let past_last_mm = if entering {
            step_mm - (1.0 - whole) * depth_mm
        } else {
            whole * depth_mm
        };
        Ok((gap_mm > EDGE_RING_MIN_STEP_FRACTION * step_mm)
            .then(|| (past_last_mm, plane_at(whole))))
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
        if let Ok(contour) = self.sectioner.contour(win, &plane) {
            self.accept_contour(win, plane, contour, arc_mm, now_ms, out);
        }
    }
}
