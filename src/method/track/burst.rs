//! A burst pipelined over two cores: when one slice lets the tracker place
//! node after node (a tube lying along the slices, the end of a study),
//! this thread goes on placing nodes while a second worker contours the
//! rings that became ready, and the rings are checked, aligned and emitted
//! here in ring order as their contours come back.
//!
//! The nodes form a chain (each is predicted from the one before), and so
//! do the rings' checks and alignment; the contours in between depend only
//! on the slice window and each ring's plane. The result is the one of
//! the plain loop in [`Tracker::advance`] bit for bit, because a ring's
//! fate reaches back to the placing of nodes in two ways only, and the
//! burst never lets either happen while a ring is still out:
//! - a run of [`LOST_AFTER_DISCARDS`] discarded sections ends the
//!   tracking: nodes are placed ahead of the worker only while even every
//!   ring still out being discarded (twice: with the extra ring at the
//!   volume's edge before it) could not complete that run;
//! - [`Tracker::end`] tells a structure that closes before its first ring
//!   from a tube: the burst starts only after a ring went out.
//!
//! (Planning reads the nodes the volume's edge left uncentred, which
//! emitting prunes; planning ahead of the pruning changes nothing, for a
//! pruned node lies behind every ring still to be planned.)
//!
//! Gaps go into the output in order with the rings: the rings still out
//! are emitted before a gap that a new node found.
//!
//! While the burst lasts, this thread is pinned to its core and the worker
//! kept off it (`core::affinity`): on the burst study, unpinned, the worker was
//! woken on the placing thread's core and shared it for 10 ms while the
//! other core stood idle, each node placement taking 2 ms instead of 0.4.

use std::collections::VecDeque;

use crossbeam_channel::{Receiver, Sender};

use crate::core::affinity;
use crate::field::window::SliceWindow;
use crate::method::sectioner::Sectioner;
use crate::method::track::emit::{Contour, Planned};
use crate::method::track::growth::LOST_AFTER_DISCARDS;
use crate::method::track::{Output, State, Tracker};

/// Nodes one call of [`Tracker::advance`] places before the rest of its
/// nodes are placed beside their rings' contours, the ready rings' too:
/// one a slice is the steady pace, two a burst's start (the slice that
/// lets a burst begin does not say so, and a burst's first nodes cost as
/// much as its later ones). A thread a slice would cost the steady pace
/// more than it gains (`viewer_50`: 20 % more CPU, p99 2.5–2.9 → 3.6–5.6
/// ms).
const BURST_AFTER_NODES: usize = 2;

/// The two ends of the worker's queues, and the rings sent down them whose
/// contours have not come back yet (in order: one worker, first in first
/// out).
struct Queue<'a> {
    planes: Sender<Planned>,
    contours: &'a Receiver<Contour>,
    out: VecDeque<Planned>,
    /// A ring could not be made yet (a slice it needs is not final): no
    /// further ring is planned in this burst; the plain loop retries it.
    blocked: bool,
}

impl Tracker {
    /// Whether a burst may begin, `placed_here` nodes into this call: at
    /// [`BURST_AFTER_NODES`] (the first node once the acquisition has
    /// ended), rings go to a second worker, and one ring has gone out
    /// already (see the module's doc).
    pub(super) fn may_pipeline(&self, win: &SliceWindow, placed_here: usize) -> bool {
        // Once the acquisition has ended every node left is placed in
        // this call: a burst from the first.
        let after = if win.total().is_some() {
            1
        } else {
            BURST_AFTER_NODES
        };
        placed_here >= after && self.may_pipeline_at_all()
    }

    fn may_pipeline_at_all(&self) -> bool {
        self.cfg.stream.ring_workers >= 2
            && self.confirmed
            && self.rings_out > 0
            && self.state == State::Tracking
    }

    /// Places every node the data allows, each ready ring's contour made on
    /// a second worker meanwhile, and emits those rings in order. Returns
    /// with no ring out, when no node can be placed or the tracking ended
    /// (the plain loop then flushes the last rings).
    pub(super) fn track_burst(
        &mut self,
        win: &SliceWindow,
        now_ms: &dyn Fn() -> f64,
        out: &mut Vec<Output>,
    ) {
        let mut helper = self
            .helper_sectioner
            .take()
            .unwrap_or_else(|| Sectioner::new(&self.cfg, self.spacing_mm));
        let (plan_tx, plan_rx) = crossbeam_channel::unbounded::<Planned>();
        let (done_tx, done_rx) = crossbeam_channel::unbounded::<Contour>();
        // this thread pinned to its core, the worker kept off it, while the
        // burst lasts (`core::affinity`); this one pinned only once the
        // worker is spawned, which would inherit its pin
        let here = affinity::shared_cpu();
        let mut pinned = None;
        let joined = std::thread::scope(|s| {
            let worker = s.spawn(move || {
                let _span = tracing::debug_span!("burst_worker").entered();
                let _pinned = here.and_then(affinity::pin_away_from);
                for p in plan_rx {
                    if done_tx.send(helper.contour(win, &p.plane)).is_err() {
                        break;
                    }
                }
                helper
            });
            pinned = here.and_then(affinity::pin_to);
            let mut queue = Queue {
                planes: plan_tx,
                contours: &done_rx,
                out: VecDeque::new(),
                blocked: false,
            };
            self.burst_loop(win, now_ms, out, &mut queue);
            drop(queue);
            worker.join()
        });
        drop(pinned);
        // a worker that panicked leaves its sectioner behind: the next
        // burst makes a fresh one
        self.helper_sectioner = joined.ok();
    }

    fn burst_loop(
        &mut self,
        win: &SliceWindow,
        now_ms: &dyn Fn() -> f64,
        out: &mut Vec<Output>,
        queue: &mut Queue<'_>,
    ) {
        loop {
            self.emit_returned(win, now_ms, out, queue, false);
            // ended: the last rings all at once, in the plain loop
            if self.state == State::Tracking && !queue.blocked {
                self.send_ready_rings(queue);
            }
            if self.discards_in_row + 2 * queue.out.len() >= LOST_AFTER_DISCARDS {
                self.emit_returned(win, now_ms, out, queue, true);
            }
            let before = self.nodes.len();
            if self.state != State::Tracking || !self.place_next(win) {
                break;
            }
            self.stats.pipelined_nodes += self.nodes.len().saturating_sub(before);
            if !self.new_gaps.is_empty() {
                self.emit_returned(win, now_ms, out, queue, true);
                self.flush_gaps(out);
            }
        }
        self.emit_returned(win, now_ms, out, queue, true);
    }

    /// Plans the rings the placed nodes made ready that are not planned
    /// yet, and sends them to the worker.
    fn send_ready_rings(&self, queue: &mut Queue<'_>) {
        let ready_end = self
            .nodes
            .len()
            .saturating_sub(self.cfg.snake.tangent_half_width);
        let (from, frame) = match queue.out.back() {
            Some(p) => (p.index + 1, Some((p.plane.e1, p.tangent, p.node))),
            None => (self.next_ring, self.ring_frame),
        };
        for p in self.plan_rings_from(from, frame, ready_end) {
            queue.out.push_back(p.clone());
            // a failed send: the worker is gone, and `emit_returned`
            // makes this ring's contour here
            let _gone = queue.planes.send(p).is_err();
        }
    }

    /// Emits, in order, the rings whose contours have come back (`wait`:
    /// every ring still out, waiting for each). A ring that cannot be made
    /// yet blocks the burst's rings: the contours of the ones after it are
    /// dropped, to be made again.
    fn emit_returned(
        &mut self,
        win: &SliceWindow,
        now_ms: &dyn Fn() -> f64,
        out: &mut Vec<Output>,
        queue: &mut Queue<'_>,
        wait: bool,
    ) {
        while !queue.out.is_empty() {
            let contour = if wait {
                queue.contours.recv().ok()
            } else {
                match queue.contours.try_recv() {
                    Ok(c) => Some(c),
                    Err(crossbeam_channel::TryRecvError::Empty) => return,
                    Err(crossbeam_channel::TryRecvError::Disconnected) => None,
                }
            };
            let Some(p) = queue.out.pop_front() else {
                return;
            };
            if queue.blocked {
                continue;
            }
            // the worker gone (it panicked): the contour made here
            let contour = contour.unwrap_or_else(|| self.sectioner.contour(win, &p.plane));
            if self.emit_ring(win, p, contour, now_ms, out).is_err() {
                queue.blocked = true;
            }
        }
    }
}
