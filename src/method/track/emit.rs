//! Making the rings of the placed nodes: each ready node's plane (centred
//! tangent, rotation-minimising frame) in order, their contours — on two
//! workers when a slice makes several rings final at once, for the
//! sections are independent — and then, in order again, the rings' chain
//! (`chain`: the checks and the alignment that each ring takes from the
//! one before it), here; in a burst (`burst`) the second worker runs the
//! chain too.
//!
//! The contours depend only on the slice window and the plane, so the
//! rings are the same whether one worker or two made them: the live mesh
//! stays the batch mesh vertex by vertex.

use glam::DVec3;

use crate::core::geometry::{Plane, any_perpendicular};
use crate::field::volume::NotReady;
use crate::field::window::SliceWindow;
use crate::method::sectioner::Sectioner;
use crate::method::snake;
use crate::method::track::chain::{Contour, LOST_AFTER_DISCARDS, Planned};
use crate::method::track::{Output, State, Tracker};

impl Tracker {
    /// Makes the rings of every node whose neighbours
    /// `snake.tangent_half_width` ahead exist (of every node, once the
    /// tracking has ended). Returns whether it made any.
    pub(super) fn emit_rings(&mut self, win: &SliceWindow, out: &mut Vec<Output>) -> bool {
        let half_width = self.cfg.snake.tangent_half_width;
        let ready_end = if self.state == State::Ended {
            self.nodes.len()
        } else {
            self.nodes.len().saturating_sub(half_width)
        };
        if self.next_ring >= ready_end {
            return false;
        }
        let planned = self.plan_rings(ready_end);
        let contours = self.contours_of(win, &planned);
        let mut any = false;
        for (p, contour) in planned.into_iter().zip(contours) {
            if self.emit_ring(win, p, contour, out).is_err() {
                break;
            }
            any = true;
        }
        any
    }

    /// The planes of the rings `next_ring..end`, each frame turned on from
    /// the one before (as [`Tracker::ring_emitted`] will keep them).
    fn plan_rings(&self, end: usize) -> Vec<Planned> {
        self.plan_rings_from(self.next_ring, self.ring_frame, end)
    }

    /// The planes of the rings `from..end`, the first frame turned on from
    /// `frame` (e1, tangent, node of the ring before `from`).
    pub(super) fn plan_rings_from(
        &self,
        from: usize,
        mut frame: Option<(DVec3, DVec3, DVec3)>,
        end: usize,
    ) -> Vec<Planned> {
        (from..end)
            .map(|index| {
                let tangent = self.ring_tangent(index);
                let node = self.nodes[index];
                let e1 = match frame {
                    None => any_perpendicular(tangent),
                    Some((prev_e1, prev_tangent, prev_node)) => {
                        snake::reflect_frame(prev_node, prev_tangent, prev_e1, node, tangent)
                    }
                };
                frame = Some((e1, tangent, node));
                let step_mm = if index > 0 {
                    (node - self.nodes[index - 1]).length()
                } else {
                    0.0
                };
                Planned {
                    index,
                    node,
                    tangent,
                    step_mm,
                    plane: Plane {
                        origin: node,
                        normal: tangent,
                        e1,
                        e2: tangent.cross(e1),
                    },
                }
            })
            .collect()
    }

    /// The contours of the planned planes, in order: on this thread alone,
    /// or, for several with `stream.ring_workers` 2, every other one on a
    /// second worker with its own sectioner.
    fn contours_of(&mut self, win: &SliceWindow, planned: &[Planned]) -> Vec<Contour> {
        if planned.len() < 2 || self.cfg.stream.ring_workers < 2 {
            return contours(&mut self.sectioner, win, planned, 0, 1);
        }
        let (cfg, spacing) = (&self.cfg, self.spacing_mm);
        let helper = self
            .helper_sectioner
            .get_or_insert_with(|| Sectioner::new(cfg, spacing));
        let main = &mut self.sectioner;
        let (even, odd) = std::thread::scope(|s| {
            let odd = s.spawn(|| {
                let _span = tracing::debug_span!("rings_worker").entered();
                contours(helper, win, planned, 1, 2)
            });
            (contours(main, win, planned, 0, 2), odd.join())
        });
        let odd = odd.unwrap_or_else(|_| {
            // the worker panicked: make its share here instead, and a
            // fresh sectioner for the next burst
            self.helper_sectioner = None;
            contours(&mut self.sectioner, win, planned, 1, 2)
        });
        let mut merged = Vec::with_capacity(planned.len());
        let mut odd = odd.into_iter();
        for e in even {
            merged.push(e);
            merged.extend(odd.next());
        }
        merged
    }

    /// Makes the ring of planned node `p` from its `contour` (or its
    /// discard), and before it the extra ring at the volume's edge where
    /// one goes (`chain::RingChain::emit`). `Err`: a slice it needs is not
    /// final; nothing changed.
    pub(super) fn emit_ring(
        &mut self,
        win: &SliceWindow,
        p: Planned,
        contour: Contour,
        out: &mut Vec<Output>,
    ) -> Result<(), NotReady> {
        self.chain
            .emit(&mut self.sectioner, win, &p, contour, out)?;
        self.ring_emitted(&p);
        Ok(())
    }

    /// The tracker's side of a ring the chain has made (or discarded): the
    /// next ring's frame turns on from this one's, the uncentred nodes
    /// behind it are forgotten, and a lost lumen ends the tracking.
    pub(super) fn ring_emitted(&mut self, p: &Planned) {
        self.forget_uncentred(p.index);
        self.ring_frame = Some((p.plane.e1, p.tangent, p.node));
        self.next_ring += 1;
        if self.chain.lost_the_lumen() && self.state == State::Tracking {
            self.end(format!(
                "lost the lumen: {LOST_AFTER_DISCARDS} sections in a row discarded"
            ));
        }
    }

    /// The centred tangent of ring `index`: over the nodes within
    /// `snake.tangent_half_width` of it on its stretch, but for those the
    /// volume's edge cut ahead of it; the placement direction where that
    /// leaves no other node.
    fn ring_tangent(&self, index: usize) -> DVec3 {
        let half_width = self.cfg.snake.tangent_half_width;
        let first = index
            .saturating_sub(half_width)
            .max(self.segment_start(index));
        let last = self.before_uncentred(index, (index + half_width).min(self.segment_end(index)));
        if last > first {
            snake::tangents(&self.nodes[first..=last], half_width)[index - first]
        } else {
            self.placed_tangent(index)
        }
    }
}

/// The contours of `planned[first]`, `planned[first + step]`, … by one
/// sectioner, in order.
fn contours(
    sectioner: &mut Sectioner,
    win: &SliceWindow,
    planned: &[Planned],
    first: usize,
    step: usize,
) -> Vec<Contour> {
    planned
        .iter()
        .skip(first)
        .step_by(step)
        .map(|p| sectioner.contour(win, &p.plane))
        .collect()
}
