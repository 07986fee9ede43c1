//! The hexahedral O-grid volume mesh of the lumen, for CFD: the rings of
//! the quad surface (CONTRACTS §3) filled section by section with the same
//! structured 2-D "butterfly" grid — a core block, a quadrilateral whose
//! sides carry N/4 ring nodes each, and four blocks joining its edge to the
//! wall with radial layers clustered towards the wall — and the sections
//! stacked along the tube, so that the cells join ring `r` to ring `r + 1`.
//!
//! Each section is built in its ring's plane (the plane normal to the
//! centerline): transfinite interpolation first, then Gauss–Seidel sweeps of
//! a weighted Laplace smoothing (a spring network with the wall fixed, whose
//! spring weights keep the wall clustering), with the first layer of points
//! kept on the wall's normal so that the wall cells stay orthogonal. With a
//! convex wall the smoothed grid is a valid embedding (Tutte's theorem); any
//! section whose smoothing would fold a cell keeps its interpolated grid.
//! Every hexahedron's Jacobian is checked at its eight corners before the
//! mesh is returned.
//!
//! Numbering: point `r·P + j` is point `j` of section `r` (`P` points a
//! section), and points `0..N` of a section are its ring's nodes, so ring
//! `r`, node `i` is point `r·P + i`. Cell `r·C + q` is 2-D cell `q` of the
//! band between rings `r` and `r + 1`. Cells list their vertices in the
//! right-handed order of VTK's and OpenFOAM's hexahedron: 0–3 the face on
//! ring `r`, counter-clockwise seen from ring `r + 1`, and 4–7 the same
//! nodes on ring `r + 1`.

mod build;
mod core_block;
pub mod domain;
mod frame;
mod layout;
mod quality;
mod section;
mod smooth;
#[cfg(test)]
pub(crate) mod tests;

use glam::DVec3;

use layout::OGridLayout;

pub use build::build;
pub(crate) use frame::{RingFrame, ring_frames};
pub use quality::wall_distance_mm;

/// One structured block of the mesh (for Plot3D): `dims` points along
/// (ξ along the tube, η around, ζ across), and the mesh point of each,
/// ξ fastest: block point `(i, j, k)` is `points[i + ni·(j + nj·k)]`.
/// Every block is right-handed.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    pub name: &'static str,
    pub dims: [usize; 3],
    pub points: Vec<u32>,
}

/// What kind of boundary a patch is (OpenFOAM's `patch` or `wall`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PatchKind {
    Patch,
    Wall,
}

/// A boundary patch: faces (vertex lists whose right-hand normal points
/// out of the domain) and the cell each belongs to.
#[derive(Debug, Clone, PartialEq)]
pub struct Patch {
    pub name: &'static str,
    pub kind: PatchKind,
    pub faces: Vec<[u32; 4]>,
    pub cells: Vec<u32>,
}

/// The structured hexahedral volume mesh of the lumen, mm.
#[derive(Debug, Clone)]
pub struct HexMesh {
    pub points: Vec<DVec3>,
    /// Hexahedra in VTK / OpenFOAM vertex order (right-handed).
    pub cells: Vec<[u32; 8]>,
    /// Per cell: the block it belongs to (an index into `blocks`).
    pub cell_block: Vec<u8>,
    /// Core block, then the four outer blocks in order around the tube.
    pub blocks: Vec<Block>,
    /// The faces on the first ring.
    pub inlet: Patch,
    /// The faces on the last ring.
    pub outlet: Patch,
    /// The lumen wall: the quads of the surface mesh.
    pub wall: Patch,
    /// Per point: layers of cells between it and the wall (0 on the wall).
    pub wall_layer: Vec<u16>,
    pub rings: usize,
    pub nodes_per_ring: usize,
    pub radial_layers: usize,
    /// Points of one section, cells of one band between two rings.
    pub points_per_section: usize,
    pub cells_per_section: usize,
    /// The 2-D topology of every section.
    layout: OGridLayout,
}

/// Mesh quality figures (vertex-average cell centres).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HexQuality {
    /// Largest angle between an internal face's normal and the line joining
    /// its two cell centres, degrees (OpenFOAM's non-orthogonality).
    pub max_non_orthogonality_deg: f64,
    /// The owner cell of that face.
    pub worst_non_orthogonal_cell: u32,
    /// Smallest Jacobian determinant at any cell corner, mm³.
    pub min_corner_jacobian_mm3: f64,
    /// Largest angle between a cell edge that ends on the wall and the
    /// wall's normal there, degrees.
    pub max_wall_edge_angle_deg: f64,
    /// The cell of that edge.
    pub worst_wall_cell: u32,
    /// Largest face skewness: the distance from an internal face's centre
    /// to where the line joining its two cell centres crosses the face's
    /// plane, over that line's length (as OpenFOAM's checkMesh measures
    /// it).
    pub max_skewness: f64,
}

/// The face of a hexahedron over edge `e` of its 2-D quad (the edge from
/// vertex `e` to `e + 1`), oriented out of the cell.
fn lateral_face(c: &[u32; 8], e: u8) -> [u32; 4] {
    let (a, b) = (e as usize, (e as usize + 1) % 4);
    [c[a], c[b], c[b + 4], c[a + 4]]
}

/// An internal face: owner cell, neighbour cell (higher), vertices oriented
/// from the owner to the neighbour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InternalFace {
    pub owner: u32,
    pub neighbour: u32,
    pub vertices: [u32; 4],
}

impl HexMesh {
    /// The eight corner points of cell `c`.
    pub fn cell_points(&self, c: usize) -> [DVec3; 8] {
        self.cells[c].map(|v| self.points[v as usize])
    }

    /// The three boundary patches: inlet, outlet, wall.
    pub fn patches(&self) -> [&Patch; 3] {
        [&self.inlet, &self.outlet, &self.wall]
    }

    /// Every internal face, in OpenFOAM's upper-triangular order: by owner,
    /// then by neighbour.
    pub fn internal_faces(&self) -> impl Iterator<Item = InternalFace> + '_ {
        let c2 = self.cells_per_section;
        let bands = self.rings - 1;
        (0..bands * c2).flat_map(move |o| {
            let (r, q) = (o / c2, o % c2);
            let cell = &self.cells[o];
            let lateral = self.layout.upper[q]
                .iter()
                .map(move |&(q2, e)| InternalFace {
                    owner: o as u32,
                    neighbour: (r * c2) as u32 + q2,
                    vertices: lateral_face(cell, e),
                });
            let top = (r + 1 < bands).then(|| InternalFace {
                owner: o as u32,
                neighbour: (o + c2) as u32,
                vertices: [cell[4], cell[5], cell[6], cell[7]],
            });
            lateral.chain(top)
        })
    }

    /// Number of internal faces.
    pub fn internal_face_count(&self) -> usize {
        let per_band: usize = self.layout.upper.iter().map(Vec::len).sum();
        (self.rings - 1) * per_band + (self.rings - 2) * self.cells_per_section
    }
}
