//! The snake's growth, node by node: predicting the next node, settling it
//! by the GVF snake, centring it on its section, and finding the lumen
//! again across a gap.

use glam::DVec3;

use crate::core::geometry::Plane;
use crate::field::volume::{LumenField, NotReady};
use crate::field::window::SliceWindow;
use crate::method::gvf;
use crate::method::sectioner::SectionFault;
use crate::method::snake::{self, Settling};
use crate::method::track::{Gap, Output, Tracker};

/// Nodes in the fit that predicts the direction ahead of the last node.
const TANGENT_FIT_NODES: usize = 6;
/// Placement directions kept (of the last nodes): far more than the rings
/// ever lag behind the placed nodes.
const KEPT_TANGENTS: usize = 256;
/// Nodes whose section radius sets the size expected after a gap.
const RECENT_RADII: usize = 16;

/// A node placed: its position (mm), the direction it was placed along,
/// and whether no section could centre it (the volume's edge cut the first).
struct Placed {
    node: DVec3,
    tangent: DVec3,
    uncentred: bool,
}

/// A node moved onto the centroid of its section, pass after pass.
struct Centred {
    /// The node after the last pass that centred it, mm.
    node: DVec3,
    /// Half the section's largest width there, mm.
    radius_mm: f64,
    /// The pass whose section gave no centroid, and why; `None`: every
    /// pass centred the node.
    fault: Option<(u32, SectionFault)>,
}

impl Tracker {
    fn settling(&self, win: &SliceWindow) -> Settling {
        Settling {
            l_des_mm: self.cfg.snake.spacing_mm,
            iterations: self.cfg.snake.iterations,
            tolerance_mm: self.cfg.snake.tolerance_mm,
            max_step_mm: self.cfg.snake.step_fraction * win.spacing_mm().min_element(),
        }
    }

    /// Places the next node if the data allows. Returns whether it did (or
    /// ended the tracking).
    pub(super) fn place_next(&mut self, win: &SliceWindow) -> bool {
        let count = self.nodes.len();
        // No tube in this volume is longer than a few times its diagonal
        // box: past that the tracking is going round in circles.
        let dims = win.dims();
        let spacing = win.spacing_mm();
        let longest_mm = 4.0
            * (dims[0] as f64 * spacing.x
                + dims[1] as f64 * spacing.y
                + dims[2] as f64 * spacing.z);
        if count as f64 * self.cfg.snake.spacing_mm > longest_mm {
            self.end(format!(
                "node limit reached ({count} nodes, {longest_mm:.0} mm)"
            ));
            return true;
        }
        match self.try_place(win) {
            Ok(Some(placed)) => {
                self.add_node(placed);
                true
            }
            Ok(None) => true,
            Err(NotReady) => false,
        }
    }

    /// Appends a placed node, with its tangent and the section radius at it.
    fn add_node(&mut self, placed: Placed) {
        let index = self.nodes.len();
        self.placed_arc_mm += (placed.node - self.nodes[index - 1]).length();
        if placed.uncentred {
            self.uncentred.push(index);
        }
        self.nodes.push(placed.node);
        self.max_node_z_mm = self.max_node_z_mm.max(placed.node.z);
        self.push_tangent(placed.tangent);
        self.stats.nodes = self.nodes.len();
        self.sum_radius_mm += self.radius_mm;
        if !self.confirmed {
            self.node_radii.push(self.radius_mm);
        }
        if self.recent_radii.len() == RECENT_RADII {
            self.recent_radii.pop_front();
        }
        self.recent_radii.push_back(self.radius_mm);
    }

    /// The next node: predicted one step along the last tangent, settled by
    /// the GVF snake, centred on its section. `Ok(Some)`: the new node;
    /// `Ok(None)`: the tube ended here.
    fn try_place(&mut self, win: &SliceWindow) -> Result<Option<Placed>, NotReady> {
        let count = self.nodes.len();
        let step_mm = self.cfg.snake.spacing_mm;
        let last = self.nodes[count - 1];
        let last_tangent = self.placed_tangent(count - 1);
        let predicted = last + last_tangent * step_mm;
        if !Self::in_volume(win, predicted)? {
            self.leave_volume();
            return Ok(None);
        }
        let field = self.gvf_around(win, predicted)?;
        let settled = self.settle(win, predicted, last_tangent, &field)?;
        // Sub-voxel centering on the section centroid, in the plane normal
        // to the predicted direction.
        let tangent = last_tangent;
        let min_cut_area_mm2 = self.min_cut_area_mm2();
        let centred =
            self.centre_on_sections(win, settled, tangent, self.radius_mm, min_cut_area_mm2);
        let uncentred = match centred.fault {
            None => false,
            Some((_, SectionFault::NotReady)) => return Err(NotReady),
            Some((_, SectionFault::NoLumen)) => return self.across_gap(win),
            Some((_, SectionFault::TooWide)) => {
                self.end("the lumen widens past section.half_extent_mm".into());
                return Ok(None);
            }
            // A section cut by the volume's edge: keep the snake's node.
            Some((pass, SectionFault::Truncated | SectionFault::Contour(_))) => pass == 0,
        };
        let node = centred.node;
        if (node - last).dot(last_tangent) < 0.25 * step_mm {
            self.end("the lumen turns back on itself".into());
            return Ok(None);
        }
        if !Self::in_volume(win, node)? {
            self.leave_volume();
            return Ok(None);
        }
        // Only now, with the node final, does the tracker's state change.
        self.radius_mm = centred.radius_mm;
        self.last_gvf = Some(field);
        Ok(Some(Placed {
            node,
            tangent: self.fit_tangent(node).unwrap_or(tangent),
            uncentred,
        }))
    }

    /// The GVF field (eq. 4) over a box around the predicted node `centre`,
    /// warm-started from the last box.
    fn gvf_around(&mut self, win: &SliceWindow, centre: DVec3) -> Result<gvf::GvfField, NotReady> {
        let spacing = win.spacing_mm();
        // The box holds the walls and the edge map's support around them:
        // the field diffuses inward from there to the axis.
        let half_box_mm = 1.2 * self.radius_mm
            + 2.0 * self.cfg.field.sigma_mm
            + spacing.max_element()
            + self.cfg.field.margin_mm;
        let dims = win.dims();
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        for axis in 0..3 {
            let top = dims[axis].saturating_sub(1) as f64;
            lo[axis] = ((centre[axis] - half_box_mm) / spacing[axis])
                .floor()
                .clamp(0.0, top) as usize;
            hi[axis] = ((centre[axis] + half_box_mm) / spacing[axis])
                .ceil()
                .clamp(0.0, top) as usize;
        }
        if win.total().is_none() && hi[2] + 1 >= win.finalized() {
            return Err(NotReady);
        }
        let field_box = win.extract_box(lo, hi)?;
        let iterations = if self.last_gvf.is_some() {
            self.cfg.gvf.warm_iterations
        } else {
            self.cfg.gvf.iterations
        };
        let field = gvf::compute_in(
            &mut self.gvf_scratch,
            &field_box,
            &self.cfg.gvf,
            iterations,
            self.last_gvf.as_ref(),
            Some(self.cfg.field.sigma_mm),
        );
        self.stats.gvf_boxes += 1;
        self.stats.gvf_voxels += field_box.data.len() as u64;
        Ok(field)
    }

    /// The GVF snake (eq. 5): `node` settled in the plane normal to
    /// `tangent` on `field`.
    fn settle(
        &mut self,
        win: &SliceWindow,
        node: DVec3,
        tangent: DVec3,
        field: &gvf::GvfField,
    ) -> Result<DVec3, NotReady> {
        let iso = self.cfg.contour.iso_level;
        let params = self.settling(win);
        let mut inside = |point: DVec3| win.value(point).map(|value| value >= iso);
        let (settled, iterations) = snake::settle(node, tangent, field, &params, &mut inside)?;
        self.stats.snake_iterations += iterations as u64;
        Ok(settled)
    }

    /// Moves `node` onto the centroid of its section normal to `tangent`,
    /// `snake.refine_passes` times (at least once), stopping at the first
    /// section without one; `radius_mm` stands until a pass centres it.
    /// A pass that moves the node by less than a section pixel ends the
    /// passes: the next one would cut the same plane (the node moves
    /// within it) on a grid shifted by less than a pixel, and only
    /// re-draw the grid's own jitter of the centroid (0.01–0.05 mm on the
    /// urethra phantom, where the second and third passes moved the node
    /// by a median 0.016 and 0.011 mm).
    fn centre_on_sections(
        &mut self,
        win: &SliceWindow,
        node: DVec3,
        tangent: DVec3,
        radius_mm: f64,
        min_cut_area_mm2: f64,
    ) -> Centred {
        let mut centred = Centred {
            node,
            radius_mm,
            fault: None,
        };
        for pass in 0..self.cfg.snake.refine_passes.max(1) {
            let plane = Plane::normal_to(centred.node, tangent);
            match self.sectioner.centroid(win, &plane, min_cut_area_mm2) {
                Ok((centroid, width_mm)) => {
                    let moved_to = plane.to_world(centroid[0], centroid[1]);
                    let moved_mm = (moved_to - centred.node).length();
                    centred.node = moved_to;
                    centred.radius_mm = 0.5 * width_mm;
                    if moved_mm < self.sectioner.pixel_mm() {
                        break;
                    }
                }
                Err(fault) => {
                    centred.fault = Some((pass, fault));
                    break;
                }
            }
        }
        centred
    }

    /// The tangent at `node`, to be the next node, from the fit through it
    /// and the last nodes of its stretch (none across a gap).
    fn fit_tangent(&self, node: DVec3) -> Option<DVec3> {
        let count = self.nodes.len();
        let from = count
            .saturating_sub(TANGENT_FIT_NODES - 1)
            .max(self.segment_start(count - 1));
        let mut recent: Vec<DVec3> = self.nodes[from..].to_vec();
        recent.push(node);
        end_tangent(&recent)
    }

    pub(super) fn push_tangent(&mut self, tangent: DVec3) {
        if self.placed_tangents.len() == KEPT_TANGENTS {
            self.placed_tangents.pop_front();
            self.tangent_base += 1;
        }
        self.placed_tangents.push_back(tangent);
    }

    /// The direction node `index` was placed along (one of the last nodes;
    /// an older one's is no longer kept, and the chord to it stands in).
    pub(super) fn placed_tangent(&self, index: usize) -> DVec3 {
        match index.checked_sub(self.tangent_base) {
            Some(kept) => self.placed_tangents[kept],
            None => {
                (self.nodes[index] - self.nodes[index.saturating_sub(1)]).normalize_or(DVec3::Z)
            }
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

    /// The first node of the stretch (between gaps) that node `index` is on.
    pub(super) fn segment_start(&self, index: usize) -> usize {
        self.segment_starts
            .iter()
            .rev()
            .find(|&&start| start <= index)
            .copied()
            .unwrap_or(0)
    }

    /// The last node of the stretch that node `index` is on (so far).
    pub(super) fn segment_end(&self, index: usize) -> usize {
        self.segment_starts
            .iter()
            .find(|&&start| start > index)
            .map_or(self.nodes.len() - 1, |&start| start - 1)
    }

    /// No lumen at the next node: looks for it again ahead along the last
    /// direction, up to `snake.max_gap_mm`, near where the line goes and of
    /// about the size it had. Found one step on, it is just the next node;
    /// further, a gap: reported, bridged, and the tracking goes on from
    /// there. Changes no state unless it finds the lumen.
    fn across_gap(&mut self, win: &SliceWindow) -> Result<Option<Placed>, NotReady> {
        let count = self.nodes.len();
        let last = self.nodes[count - 1];
        let tangent = self.placed_tangent(count - 1);
        let step_mm = self.cfg.snake.spacing_mm;
        let ref_radius_mm = self.ref_radius_mm();
        let full_area_mm2 = std::f64::consts::PI * ref_radius_mm * ref_radius_mm;
        // The areas (mm²) a section of the lumen found again may have.
        let areas_mm2 =
            self.cfg.input.min_start_area_mm2.min(0.25 * full_area_mm2)..=4.0 * full_area_mm2;
        let steps = (self.cfg.snake.max_gap_mm / step_mm).floor() as usize;
        // `edge`: the search met the volume's end; `at_edge`: right after
        // the last node, where the lumen may go on beyond the volume (met
        // further on, the lumen closed inside it).
        let (mut edge, mut at_edge) = (false, false);
        for step in 1..=steps {
            let probe = last + tangent * (step as f64 * step_mm);
            if !Self::in_volume(win, probe)? {
                (edge, at_edge) = (true, step == 1);
                break;
            }
            let Some(found) = self.lumen_near(win, probe, tangent, ref_radius_mm, &areas_mm2)?
            else {
                continue;
            };
            // Centre it on its section, as any node.
            let min_cut_area_mm2 = self.min_cut_area_mm2();
            let centred =
                self.centre_on_sections(win, found, tangent, ref_radius_mm, min_cut_area_mm2);
            let uncentred = match centred.fault {
                None => false,
                Some((_, SectionFault::NotReady)) => return Err(NotReady),
                Some((pass, _)) => pass == 0,
            };
            if !Self::in_volume(win, centred.node)? {
                (edge, at_edge) = (true, step == 1);
                break;
            }
            // The section there, centred, must still be the lumen's size
            // (not a sliver of it cut by the volume's edge).
            if !self.lumen_sized(win, centred.node, tangent, &areas_mm2)? {
                continue;
            }
            self.radius_mm = centred.radius_mm;
            if step > 1 {
                self.open_gap(last, centred.node);
            }
            return Ok(Some(Placed {
                node: centred.node,
                tangent,
                uncentred,
            }));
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

    /// The centroid (mm) of a lumen region of a size in `areas_mm2` near
    /// `probe` (within the recent radius and 2 mm) on the section normal
    /// to `tangent` there, if there is one.
    fn lumen_near(
        &mut self,
        win: &SliceWindow,
        probe: DVec3,
        tangent: DVec3,
        ref_radius_mm: f64,
        areas_mm2: &std::ops::RangeInclusive<f64>,
    ) -> Result<Option<DVec3>, NotReady> {
        let plane = Plane::normal_to(probe, tangent);
        match self.sectioner.find_near(win, &plane, ref_radius_mm + 2.0) {
            Ok((centroid, area_mm2)) if areas_mm2.contains(&area_mm2) => {
                Ok(Some(plane.to_world(centroid[0], centroid[1])))
            }
            Err(SectionFault::NotReady) => Err(NotReady),
            _ => Ok(None),
        }
    }

    /// Whether the lumen region at `node`, on the section normal to
    /// `tangent`, has a size in `areas_mm2`.
    fn lumen_sized(
        &mut self,
        win: &SliceWindow,
        node: DVec3,
        tangent: DVec3,
        areas_mm2: &std::ops::RangeInclusive<f64>,
    ) -> Result<bool, NotReady> {
        match self
            .sectioner
            .find_near(win, &Plane::normal_to(node, tangent), 0.0)
        {
            Ok((_, area_mm2)) if areas_mm2.contains(&area_mm2) => Ok(true),
            Err(SectionFault::NotReady) => Err(NotReady),
            _ => Ok(false),
        }
    }

    /// Records a gap from the last node to `to`, the node found beyond it
    /// (to be placed next): a new stretch starts there.
    fn open_gap(&mut self, last: DVec3, to: DVec3) {
        self.last_gvf = None; // the box moved away: a cold start
        self.segment_starts.push(self.nodes.len());
        self.new_gaps.push(Gap {
            from: last,
            to,
            from_arc_mm: self.placed_arc_mm,
            to_arc_mm: self.placed_arc_mm + (to - last).length(),
        });
    }

    /// Outputs the gaps found and not yet output.
    pub(super) fn flush_gaps(&mut self, out: &mut Vec<Output>) {
        self.gaps_out += self.new_gaps.len();
        out.extend(self.new_gaps.drain(..).map(Output::Gap));
    }
}

/// The tangent at the last of `points` from a least-squares quadratic through
/// them (node index as parameter): second-order, so it follows a bend, and
/// a fit, so one node's noise does not swing it. `None` for fewer than 2.
pub fn end_tangent(points: &[DVec3]) -> Option<DVec3> {
    let count = points.len();
    if count < 2 {
        return None;
    }
    if count == 2 {
        return (points[1] - points[0]).try_normalize();
    }
    // Parameter u = i - (count-1) ≤ 0; fit p(u) = a + b u + c u²; tangent ∝ b.
    let params: Vec<f64> = (0..count).map(|i| i as f64 - (count - 1) as f64).collect();
    // The normal equations' sums, named as in the algebra: s_k = Σ u^k,
    // y_k = Σ u^k p (per axis).
    let (mut s0, mut s1, mut s2, mut s3, mut s4) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for u in &params {
        s0 += 1.0;
        s1 += u;
        s2 += u * u;
        s3 += u * u * u;
        s4 += u * u * u * u;
    }
    let mut tangent = DVec3::ZERO;
    for axis in 0..3 {
        let (mut y0, mut y1, mut y2) = (0.0, 0.0, 0.0);
        for (u, point) in params.iter().zip(points) {
            y0 += point[axis];
            y1 += u * point[axis];
            y2 += u * u * point[axis];
        }
        // Cramer's rule on [[s0 s1 s2][s1 s2 s3][s2 s3 s4]] (a b c) = (y0 y1 y2), for b.
        let det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2);
        let det_b = s0 * (y1 * s4 - s3 * y2) - y0 * (s1 * s4 - s3 * s2) + s2 * (s1 * y2 - y1 * s2);
        if det.abs() < 1e-12 {
            return (points[count - 1] - points[count - 2]).try_normalize();
        }
        tangent[axis] = det_b / det;
    }
    tangent.try_normalize()
}
