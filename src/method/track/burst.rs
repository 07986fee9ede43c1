//! A burst pipelined over two cores: when one slice lets the tracker place
//! node after node (a tube lying along the slices, the end of a study),
//! this thread goes on placing nodes while a second worker contours the
//! rings that became ready and, in ring order, checks, aligns and emits
//! them (`chain`); their outputs come back here, in order, to go out with
//! the gaps.
//!
//! The nodes form a chain (each is predicted from the one before), and so
//! do the rings' checks and alignment; the contours in between depend only
//! on the slice window and each ring's plane. The worker runs the rings'
//! chain from where this thread left it, and sends back with each ring the
//! chain as that ring left it: this thread always holds the chain as of
//! the last ring back (the state the plain loop retries from, should a
//! ring wait for a slice or the worker fail). The result is the one of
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
//! taking a ring back prunes; planning ahead of the pruning changes
//! nothing, for a pruned node lies behind every ring still to be planned.)
//!
//! Gaps go into the output in order with the rings: the rings still out
//! are taken back, their outputs put out, before a gap that a new node
//! found.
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
use crate::method::track::chain::{LOST_AFTER_DISCARDS, Planned, RingChain};
use crate::method::track::{Output, State, Tracker};

/// Nodes one call of [`Tracker::advance`] places before the rest of its
/// nodes are placed beside their rings' contours, the ready rings' too:
/// one a slice is the steady pace, two a burst's start (the slice that
/// lets a burst begin does not say so, and a burst's first nodes cost as
/// much as its later ones). A thread a slice would cost the steady pace
/// more than it gains (`viewer_50`: 20 % more CPU, p99 2.5–2.9 → 3.6–5.6
/// ms).
const BURST_AFTER_NODES: usize = 2;

/// What the worker made of a planned ring.
enum Made {
    /// The ring (or its discard, and the edge ring before it) made: its
    /// outputs and the chain as it left it.
    Emitted {
        outputs: Vec<Output>,
        chain: Box<RingChain>,
    },
    /// A slice it needs is not final: the chain as before it.
    NotReady,
    /// Not tried: a ring before it was not ready.
    Skipped,
}

/// The two ends of the worker's queues, and the rings sent down them that
/// have not come back yet (in order: one worker, first in first out).
struct Queue<'a> {
    planes: Sender<Planned>,
    made: &'a Receiver<Made>,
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
            && self.chain.rings_out > 0
            && self.state == State::Tracking
    }

    /// Places every node the data allows while a second worker contours
    /// and emits, in order, the rings they make ready, and puts those
    /// rings' outputs out in order. Returns with no ring out, when no node
    /// can be placed or the tracking ended (the plain loop then flushes
    /// the last rings).
    pub(super) fn track_burst(&mut self, win: &SliceWindow, out: &mut Vec<Output>) {
        let mut helper = self
            .helper_sectioner
            .take()
            .unwrap_or_else(|| Sectioner::new(&self.cfg, self.spacing_mm));
        #[cfg(test)]
        if let Some(fault) = self.fail_burst_worker.take() {
            helper.fail_after = Some(fault);
        }
        let (plan_tx, plan_rx) = crossbeam_channel::unbounded::<Planned>();
        let (done_tx, done_rx) = crossbeam_channel::unbounded::<Made>();
        let chain = self.chain.clone();
        // this thread pinned to its core, the worker kept off it, while the
        // burst lasts (`core::affinity`); this one pinned only once the
        // worker has moved off its core (see `wait_until_off`)
        let here = affinity::shared_cpu();
        let (off_tx, off_rx) = crossbeam_channel::bounded::<()>(0);
        let mut pinned = None;
        let joined = std::thread::scope(|s| {
            let worker = s.spawn(move || {
                let _span = tracing::debug_span!("burst_worker").entered();
                let _pinned = here.and_then(affinity::pin_away_from);
                drop(off_tx);
                ring_worker(&mut helper, chain, win, (plan_rx, done_tx));
                helper
            });
            if here.is_some() {
                wait_until_off(&off_rx);
                pinned = here.and_then(affinity::pin_to);
            }
            let mut queue = Queue {
                planes: plan_tx,
                made: &done_rx,
                out: VecDeque::new(),
                blocked: false,
            };
            self.burst_loop(win, out, &mut queue);
            drop(queue);
            worker.join()
        });
        drop(pinned);
        // a worker that panicked leaves its sectioner behind: the next
        // burst makes a fresh one
        self.helper_sectioner = joined.ok();
    }

    fn burst_loop(&mut self, win: &SliceWindow, out: &mut Vec<Output>, queue: &mut Queue<'_>) {
        loop {
            while self.take_returned(win, out, queue, false) {}
            // ended: the last rings all at once, in the plain loop
            if self.state == State::Tracking && !queue.blocked {
                self.send_ready_rings(queue);
            }
            // the rings out could complete a run of discards: taken in, one
            // at a time, until they cannot
            while self.chain.discards_in_row + 2 * queue.out.len() >= LOST_AFTER_DISCARDS
                && self.take_returned(win, out, queue, true)
            {}
            let before = self.nodes.len();
            if self.state != State::Tracking || !self.place_next(win) {
                break;
            }
            self.stats.pipelined_nodes += self.nodes.len().saturating_sub(before);
            if !self.new_gaps.is_empty() {
                while self.take_returned(win, out, queue, true) {}
                self.flush_gaps(out);
            }
        }
        while self.take_returned(win, out, queue, true) {}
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
            // a failed send: the worker is gone, and `take_returned`
            // makes this ring here, contour and chain
            let _gone = queue.planes.send(p).is_err();
        }
    }

    /// Takes in the next ring back, if one is out (`wait`: waiting for
    /// it; else only if it is back). Returns whether one came in. A ring
    /// that cannot be made yet blocks the burst's rings: the ones after it
    /// come back untried, to be made again.
    fn take_returned(
        &mut self,
        win: &SliceWindow,
        out: &mut Vec<Output>,
        queue: &mut Queue<'_>,
        wait: bool,
    ) -> bool {
        if queue.out.is_empty() {
            return false;
        }
        let made = if wait {
            queue.made.recv().ok()
        } else {
            match queue.made.try_recv() {
                Ok(m) => Some(m),
                Err(crossbeam_channel::TryRecvError::Empty) => return false,
                Err(crossbeam_channel::TryRecvError::Disconnected) => None,
            }
        };
        let Some(p) = queue.out.pop_front() else {
            return false;
        };
        match made {
            Some(Made::Emitted { outputs, chain }) => {
                out.extend(outputs);
                self.chain = *chain;
                self.ring_emitted(&p);
            }
            Some(Made::NotReady) => queue.blocked = true,
            Some(Made::Skipped) => {}
            // the worker gone (it panicked): the ring made here, from the
            // chain as of the last ring back
            None if !queue.blocked => {
                let contour = self.sectioner.contour(win, &p.plane);
                if self.emit_ring(win, p, contour, out).is_err() {
                    queue.blocked = true;
                }
            }
            None => {}
        }
        true
    }
}

/// Waits until the worker, just spawned, has pinned itself off this
/// thread's core (it drops its end of `off` then, or when it fails).
/// A new thread may be queued on its parent's core; had this thread gone
/// on (or pinned itself) first, the worker would have waited there for
/// this thread's time slice to end: 1.2–2.3 ms, in one burst of two on
/// the burst study. Blocking here lets it run at once; where it started
/// on the other core, this costs its start-up, 0.03–0.1 ms.
fn wait_until_off(off: &Receiver<()>) {
    let _ = off.recv();
}

/// The worker of a burst: contours each planned ring that comes down
/// `planned` and runs the rings' chain on it, from `chain` on, sending back
/// what it made; after a ring that waits for a slice, the rest untried.
fn ring_worker(
    sectioner: &mut Sectioner,
    mut chain: RingChain,
    win: &SliceWindow,
    (planned, made): (Receiver<Planned>, Sender<Made>),
) {
    let mut blocked = false;
    for p in planned {
        let m = if blocked {
            Made::Skipped
        } else {
            let contour = sectioner.contour(win, &p.plane);
            let mut outputs = Vec::new();
            match chain.emit(sectioner, win, &p, contour, &mut outputs) {
                Ok(()) => Made::Emitted {
                    outputs,
                    chain: Box::new(chain.clone()),
                },
                Err(_) => {
                    blocked = true;
                    Made::NotReady
                }
            }
        };
        if made.send(m).is_err() {
            break;
        }
    }
}
