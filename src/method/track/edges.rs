//! The volume's edges and the end of the tracking: whether a point is in
//! the scanned volume, the nodes whose section the edge cuts (kept out of
//! the earlier rings' tangents), and ending the tracking. (The extra ring
//! at the last whole section between such a node and a whole one is the
//! rings' chain's: `chain`.)

use glam::DVec3;

use crate::field::volume::NotReady;
use crate::field::window::SliceWindow;
use crate::method::track::{State, Tracker};

impl Tracker {
    /// Ends the tracking, for the reason `why` (reported).
    pub(super) fn end(&mut self, why: String) {
        tracing::info!(nodes = self.nodes.len(), "tracking ended: {why}");
        // A start taken for the lumen at once that ends inside the volume
        // before any ring or gap went out, and short of a tube's length, is
        // judged as any other structure: nothing of it is in the log yet
        // (section discards may be in the report).
        if self.confirmed
            && self.chain.rings_out == 0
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
}
