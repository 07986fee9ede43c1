//! The rings' chain: what each ring's checks and alignment take from the
//! rings before it, and the steps that read it, ring after ring in order —
//! the extra ring at the volume's edge, the crossing check (eq. 8), the
//! alignment to the previous ring, the count of sections discarded in a
//! row, and the ring's emission.
//!
//! [`RingChain`] holds that state and nothing of the node placing, so the
//! chain can run on another thread than the nodes: in a burst
//! (`track::burst`) the second worker contours *and* emits the rings, in
//! order, while the placing thread places the next nodes. Its result is the
//! plain loop's bit for bit: the same steps on the same contours in the
//! same order.

use glam::DVec3;

use crate::core::geometry::Plane;
use crate::field::volume::NotReady;
use crate::field::window::SliceWindow;
use crate::method::ring::{self, Ring};
use crate::method::sectioner::{Discard, PlaneContour, SectionFault, Sectioner};
use crate::method::snake;
use crate::method::track::Output;

/// Sections in a row discarded after which the tracking has lost the lumen.
pub(super) const LOST_AFTER_DISCARDS: usize = 12;
/// The extra ring at the volume's edge is made only this far (a fraction of
/// the step between the two nodes) from the whole section's node.
const EDGE_RING_MIN_STEP_FRACTION: f64 = 0.4;
/// Bisection steps that find the last whole section between two nodes.
const EDGE_BISECTIONS: usize = 6;

/// A ready node's ring to be: its index, node, tangent and plane, and the
/// step from the node before it (mm; 0 for the first).
#[derive(Debug, Clone)]
pub(super) struct Planned {
    pub(super) index: usize,
    pub(super) node: DVec3,
    pub(super) tangent: DVec3,
    pub(super) plane: Plane,
    pub(super) step_mm: f64,
}

pub(super) type Contour = Result<PlaneContour, SectionFault>;

/// The last node whose section was tried, for the edge rings.
#[derive(Debug, Clone, Copy)]
struct LastNode {
    /// Its position (mm), its ring's tangent and frame axis.
    position: DVec3,
    tangent: DVec3,
    e1: DVec3,
    /// Whether the volume's edge cut its section, and whether its ring
    /// went out.
    truncated: bool,
    accepted: bool,
}

/// What a ring takes from the rings before it.
#[derive(Debug, Clone, Default)]
pub(super) struct RingChain {
    /// The last ring output: the next is checked against it and aligned
    /// to it.
    prev_ring: Option<Ring>,
    /// Arc length of the centerline at the last ring node, mm.
    ring_arc_mm: f64,
    /// Rings output so far.
    pub(super) rings_out: usize,
    /// Sections discarded since the last accepted ring.
    pub(super) discards_in_row: usize,
    /// The last node whose section was tried.
    last_tried: Option<LastNode>,
}

impl RingChain {
    /// Makes the ring of planned node `p` from its `contour` (or its
    /// discard), and before it the extra ring at the volume's edge where
    /// one goes, `sectioner` cutting the edge ring's sections. `Err`: a
    /// slice it needs is not final; nothing changed.
    pub(super) fn emit(
        &mut self,
        sectioner: &mut Sectioner,
        win: &SliceWindow,
        p: &Planned,
        contour: Contour,
        out: &mut Vec<Output>,
    ) -> Result<(), NotReady> {
        if matches!(contour, Err(SectionFault::NotReady)) {
            return Err(NotReady);
        }
        self.ring_at_last_whole_section((sectioner, win), &contour, p, out)?;
        self.ring_arc_mm += p.step_mm;
        let truncated = matches!(contour, Err(SectionFault::Truncated));
        let accepted = match contour {
            Ok(contour) => self.accept_contour(win, p.plane, contour, self.ring_arc_mm, out),
            Err(fault) => {
                out.push(Output::Discard(Discard {
                    center: p.node,
                    reason: fault.reason(),
                }));
                self.discards_in_row += 1;
                false
            }
        };
        self.last_tried = Some(LastNode {
            position: p.node,
            tangent: p.tangent,
            e1: p.plane.e1,
            truncated,
            accepted,
        });
        Ok(())
    }

    /// Whether the sections discarded in a row since the last ring reached
    /// [`LOST_AFTER_DISCARDS`]: the lumen is lost (no ring can follow).
    /// (Only a ring's own discard can complete the run: the extra ring at
    /// the volume's edge is discarded only after an accepted ring, the
    /// first of a run.)
    pub(super) fn lost_the_lumen(&self) -> bool {
        self.discards_in_row >= LOST_AFTER_DISCARDS
    }

    /// Orients, checks (eq. 8), aligns and emits the ring of a contour.
    /// Returns whether it was accepted.
    fn accept_contour(
        &mut self,
        win: &SliceWindow,
        plane: Plane,
        contour: PlaneContour,
        arc_mm: f64,
        out: &mut Vec<Output>,
    ) -> bool {
        let mut world: Vec<DVec3> = contour
            .nodes
            .iter()
            .map(|xy| plane.to_world(xy[0], xy[1]))
            .collect();
        let center = plane.to_world(contour.centroid[0], contour.centroid[1]);
        if let Some(prev) = &self.prev_ring {
            if let Some(crossing) = ring::check_crossing(&prev.plane, &prev.nodes, &plane, &world) {
                out.push(Output::Discard(Discard {
                    center,
                    reason: crossing.reason().into(),
                }));
                self.discards_in_row += 1;
                return false;
            }
            ring::align(&prev.nodes, &mut world);
        }
        let (min_diameter_mm, max_diameter_mm) = contour.caliper_mm;
        let made = Ring {
            index: self.rings_out,
            plane,
            nodes: world,
            center,
            area_mm2: contour.area_mm2,
            perimeter_mm: contour.perimeter_mm,
            min_diameter_mm,
            max_diameter_mm,
            arc_length_mm: arc_mm,
            finalized_by_slice: win.arrived().saturating_sub(1),
            // stamped by the ring log's writer when the ring reaches it
            emitted_ms: 0.0,
            cut_by_border: contour.cut_by_border,
        };
        self.rings_out += 1;
        self.discards_in_row = 0;
        self.prev_ring = Some(made.clone());
        out.push(Output::Ring(made));
        true
    }

    /// Where the sections start or stop being whole (the volume's edge
    /// cuts them), one more ring at the last whole position between the
    /// last node tried and planned node `p`, whose section gave `contour`,
    /// found by bisection: the mesh reaches as close to the edge as the
    /// data allows.
    fn ring_at_last_whole_section(
        &mut self,
        (sectioner, win): (&mut Sectioner, &SliceWindow),
        contour: &Contour,
        p: &Planned,
        out: &mut Vec<Output>,
    ) -> Result<(), NotReady> {
        let (last, entering) = match (contour, self.last_tried) {
            (Ok(_), Some(last)) if self.prev_ring.is_none() && last.truncated => (last, true),
            (Err(SectionFault::Truncated), Some(last)) if last.accepted => (last, false),
            _ => return Ok(()),
        };
        let found = edge_ring(sectioner, win, last, (p.node, p.tangent), entering)?;
        if let Some((past_last_mm, plane)) = found {
            let arc_mm = self.ring_arc_mm + past_last_mm;
            // contoured and accepted only if whole and crossing nothing
            if let Ok(contour) = sectioner.contour(win, &plane) {
                self.accept_contour(win, plane, contour, arc_mm, out);
            }
        }
        Ok(())
    }
}

/// The ring at the whole section nearest the volume's edge between the
/// last node and this one (`node`, `tangent`): `entering` (sections become
/// whole at this node) searches from this node back, else from the last
/// node on. Returns its arc length past the last node (mm) and the plane.
fn edge_ring(
    sectioner: &mut Sectioner,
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
        match sectioner.has_contour(win, &plane_at(mid)) {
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
    Ok((gap_mm > EDGE_RING_MIN_STEP_FRACTION * step_mm).then(|| (past_last_mm, plane_at(whole))))
}
