//! Building the hexahedral mesh from a ring set: the input checked, each
//! ring's section gridded in its plane and lifted back into space, the
//! sections stacked into cells, and the patches and blocks numbered.

use glam::{DVec2, DVec3};

use super::core_block::{choose_core, core_scale};
use super::frame::{RingFrame, ring_frames, walls_in_plane};
use super::layout::{OGridLayout, layer_params};
use super::section::section;
use super::{Block, HexMesh, Patch, PatchKind, lateral_face};
use crate::core::config::HexConfig;
use crate::core::error::{Error, Result};
use crate::mesh::ringlog::RingSet;

/// Builds the O-grid hexahedral mesh of a ring set (mm).
///
/// Errors: `Error::Config` if the parameters are out of range or the ring
/// node count is not a multiple of 4 (at least 8); `Error::Study` if there
/// are fewer than two rings, a ring is degenerate or runs clockwise about
/// its tangent, or a cell comes out inverted (non-positive Jacobian at a
/// corner), naming the cell and its rings.
pub fn build(set: &RingSet, p: &HexConfig) -> Result<HexMesh> {
    let mesh = build_unchecked(set, p)?;
    mesh.check_cells()?;
    Ok(mesh)
}

/// [`build`] without the final check of every cell's Jacobian (the CFD
/// domain looks at the bad cells itself: `domain::build_domain`).
pub(crate) fn build_unchecked(set: &RingSet, p: &HexConfig) -> Result<HexMesh> {
    let _span = tracing::info_span!("hex_build", rings = set.rings.len()).entered();
    check_input(set, p)?;
    let (rc, n) = (set.rings.len(), set.nodes_per_ring);
    let frames = ring_frames(set)?;
    let walls = walls_in_plane(set, &frames)?;
    let (first_corner, normal_blend) = choose_core(&walls, n / 4, core_scale(p));
    let lay = OGridLayout::new(n, p.radial_layers, first_corner, normal_blend);
    let points = section_points(set, &frames, &walls, &lay, p);
    let (cells, cell_block) = band_cells(&lay, rc);
    let (inlet, outlet) = end_patches(&cells, rc, lay.quads.len());
    let wall = wall_patch(&cells, &lay, rc);
    let blocks = blocks_along_tube(&lay, rc);
    let wall_layer = (0..rc)
        .flat_map(|_| lay.wall_depth.iter().copied())
        .collect();
    let mesh = HexMesh {
        points,
        cells,
        cell_block,
        blocks,
        inlet,
        outlet,
        wall,
        wall_layer,
        rings: rc,
        nodes_per_ring: n,
        radial_layers: p.radial_layers,
        points_per_section: lay.points,
        cells_per_section: lay.quads.len(),
        layout: lay,
    };
    Ok(mesh)
}

/// Checks the parameters, the ring node count (a multiple of 4, at least
/// 8), that there are two rings or more, and that every ring has its
/// nodes, all finite.
fn check_input(set: &RingSet, p: &HexConfig) -> Result<()> {
    p.validate()?;
    let n = set.nodes_per_ring;
    if n < 8 || !n.is_multiple_of(4) {
        return Err(Error::Config(format!(
            "hex mesh: {n} nodes per ring; the O-grid needs a multiple of 4 (at least 8): \
             the core block's sides carry N/4 ring nodes each"
        )));
    }
    let rc = set.rings.len();
    if rc < 2 {
        return Err(Error::Study(format!(
            "hex mesh: {rc} ring(s); a volume mesh needs at least two"
        )));
    }
    for (r, ring) in set.rings.iter().enumerate() {
        if ring.nodes.len() != n || ring.nodes.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::Study(format!(
                "hex mesh: ring {r} does not have {n} finite nodes"
            )));
        }
    }
    Ok(())
}

/// The mesh points (mm), section by section: each section gridded in its
/// ring's plane and lifted back into space.
fn section_points(
    set: &RingSet,
    frames: &[RingFrame],
    walls: &[Vec<DVec2>],
    lay: &OGridLayout,
    p: &HexConfig,
) -> Vec<DVec3> {
    let rc = set.rings.len();
    let t = layer_params(p);
    let mut points = Vec::with_capacity(rc * lay.points);
    let mut x = Vec::with_capacity(lay.points);
    for r in 0..rc {
        section(lay, &walls[r], &t, p, &mut x);
        lift_section(set, r, &frames[r], lay, &t, &x, &mut points);
    }
    points
}

/// Appends section `r`'s points to `points`, from its in-plane grid `x`:
/// the ring's own nodes as they are, the others in the ring's plane,
/// lifted off it by the wall nodes' off-plane offset faded to 0 at the
/// core's edge (`t`: the loop layers' radial parameters), so that a ring
/// that is not flat is followed by its first layers.
fn lift_section(
    set: &RingSet,
    r: usize,
    f: &RingFrame,
    lay: &OGridLayout,
    t: &[f64],
    x: &[DVec2],
    points: &mut Vec<DVec3>,
) {
    let n = lay.nodes;
    // Off-plane offset of the wall nodes, faded to 0 at the core's edge.
    let off: Vec<f64> = (0..n)
        .map(|i| (set.node(r, i) - f.centre).dot(f.tangent))
        .collect();
    for (j, q) in x.iter().enumerate() {
        if j < n {
            points.push(set.node(r, j));
            continue;
        }
        let d = lay.wall_depth[j] as usize;
        let lift = if d < lay.layers {
            off[j % n] * t[lay.layers - d]
        } else {
            0.0
        };
        points.push(f.centre + f.e1 * q.x + f.e2 * q.y + f.tangent * lift);
    }
}

/// The hexahedra band by band (each 2-D cell of ring `r` joined to the same
/// one of ring `r + 1`), and the block of each.
fn band_cells(lay: &OGridLayout, rc: usize) -> (Vec<[u32; 8]>, Vec<u8>) {
    let (p2, c2) = (lay.points, lay.quads.len());
    let mut cells = Vec::with_capacity((rc - 1) * c2);
    let mut cell_block = Vec::with_capacity((rc - 1) * c2);
    for r in 0..rc - 1 {
        let (b0, b1) = ((r * p2) as u32, ((r + 1) * p2) as u32);
        for (q, quad) in lay.quads.iter().enumerate() {
            cells.push([
                b0 + quad[0],
                b0 + quad[1],
                b0 + quad[2],
                b0 + quad[3],
                b1 + quad[0],
                b1 + quad[1],
                b1 + quad[2],
                b1 + quad[3],
            ]);
            cell_block.push(lay.quad_block[q]);
        }
    }
    (cells, cell_block)
}

/// The inlet (the first ring's faces) and outlet (the last ring's) patches,
/// oriented out of the domain; `c2` is the cells of one band.
fn end_patches(cells: &[[u32; 8]], rc: usize, c2: usize) -> (Patch, Patch) {
    let cell_of = |r: usize, q: usize| (r * c2 + q) as u32;
    let mut inlet = Patch {
        name: "inlet",
        kind: PatchKind::Patch,
        faces: Vec::with_capacity(c2),
        cells: Vec::with_capacity(c2),
    };
    let mut outlet = inlet.clone();
    outlet.name = "outlet";
    for q in 0..c2 {
        let a = &cells[q];
        inlet.faces.push([a[0], a[3], a[2], a[1]]);
        inlet.cells.push(cell_of(0, q));
        let b = &cells[(rc - 2) * c2 + q];
        outlet.faces.push([b[4], b[5], b[6], b[7]]);
        outlet.cells.push(cell_of(rc - 2, q));
    }
    (inlet, outlet)
}

/// The wall patch: band by band, the faces over the wall edges of the
/// section's quads, in ring-node order.
fn wall_patch(cells: &[[u32; 8]], lay: &OGridLayout, rc: usize) -> Patch {
    let (n, c2) = (lay.nodes, lay.quads.len());
    let cell_of = |r: usize, q: usize| (r * c2 + q) as u32;
    let mut wall = Patch {
        name: "wall",
        kind: PatchKind::Wall,
        faces: Vec::with_capacity((rc - 1) * n),
        cells: Vec::with_capacity((rc - 1) * n),
    };
    for r in 0..rc - 1 {
        for &(q, e) in &lay.wall_edges {
            let c = cell_of(r, q as usize);
            wall.faces.push(lateral_face(&cells[c as usize], e));
            wall.cells.push(c);
        }
    }
    wall
}

/// The section's blocks stacked along the tube into the mesh's structured
/// blocks (ξ along the tube).
fn blocks_along_tube(lay: &OGridLayout, rc: usize) -> Vec<Block> {
    let p2 = lay.points;
    lay.blocks
        .iter()
        .map(|(name, [nj, nk], pts)| {
            // ξ (the section) fastest, then η, then ζ.
            let mut points = Vec::with_capacity(rc * nj * nk);
            for &j in pts {
                points.extend((0..rc).map(|r| (r * p2) as u32 + j));
            }
            Block {
                name,
                dims: [rc, *nj, *nk],
                points,
            }
        })
        .collect()
}
