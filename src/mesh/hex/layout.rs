//! The O-grid index layout shared by every section: which section point is
//! which (ring nodes, loop layers, core block), the 2-D cells and their
//! shared edges, the structured blocks, each point's depth from the wall,
//! and the spring network the smoothing relaxes.

use crate::core::config::HexConfig;

/// Radial parameter of each loop layer, 0 at the core block's edge to 1
/// at the wall, heights growing by `wall_growth` from the wall inward.
pub(super) fn layer_params(cfg: &HexConfig) -> Vec<f64> {
    let l = cfg.radial_layers;
    let heights: Vec<f64> = (0..l).map(|j| cfg.wall_growth.powi(j as i32)).collect();
    let total: f64 = heights.iter().sum();
    let mut t = vec![0.0; l + 1];
    t[l] = 1.0;
    for k in (0..l).rev() {
        t[k] = t[k + 1] - heights[l - 1 - k] / total;
    }
    t[0] = 0.0;
    t
}

/// A quad and one of its edges (the edge from vertex `e` to `e + 1`).
pub(super) type QuadEdge = (u32, u8);

/// One structured block in a section: its name, (η, ζ) point counts and
/// section points, η fastest.
pub(super) type SectionBlock = (&'static str, [usize; 2], Vec<u32>);

/// The 2-D topology shared by every section.
#[derive(Debug, Clone)]
pub(super) struct OGridLayout {
    /// Ring nodes per section (N): section points `0..N` are the wall.
    pub(super) nodes: usize,
    /// Ring nodes along one side of the core block (N/4).
    pub(super) side_nodes: usize,
    /// Radial loop layers of cells between the core block and the wall.
    pub(super) layers: usize,
    /// Ring node at the core block's first corner.
    pub(super) first_corner: usize,
    /// How far the core's corners lean to the wall's normal (0..=1).
    pub(super) normal_blend: f64,
    /// Points of one section: the loop layers' rings, then the core
    /// block's interior.
    pub(super) points: usize,
    /// The 2-D cells, counter-clockwise: the core block's, then the loop
    /// layers' from the core outward.
    pub(super) quads: Vec<[u32; 4]>,
    /// Per quad: the block it belongs to (0 the core, 1–4 the sides).
    pub(super) quad_block: Vec<u8>,
    /// Per quad: the quads after it that share an edge (higher index first
    /// sorted), with the edge's position in this quad.
    pub(super) upper: Vec<Vec<QuadEdge>>,
    /// The quads on the wall and their wall edge, in ring-node order.
    pub(super) wall_edges: Vec<QuadEdge>,
    /// (η, ζ) sizes and the section points of each block, η fastest.
    pub(super) blocks: Vec<SectionBlock>,
    /// Per section point: layers of cells between it and the wall.
    pub(super) wall_depth: Vec<u16>,
    /// Smoothing neighbours in CSR form: for free point `j` (the points
    /// from `nodes` on), `springs[spring_start[j - nodes]..spring_start[j -
    /// nodes + 1]]` with a spring class.
    pub(super) spring_start: Vec<usize>,
    pub(super) springs: Vec<(u32, Spring)>,
}

/// What a smoothing spring joins, which sets its intended length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Spring {
    /// Between loop layers `k` and `k + 1`.
    Radial(usize),
    /// Along loop layer `k`.
    Around(usize),
    /// Inside the core block.
    Core,
}

impl OGridLayout {
    /// The layout of a section with `nodes` ring nodes (a multiple of 4),
    /// `layers` loop layers, the core's first corner at ring node
    /// `first_corner` and its corners' `normal_blend`.
    pub(super) fn new(nodes: usize, layers: usize, first_corner: usize, normal_blend: f64) -> Self {
        let side_nodes = nodes / 4;
        let points = (layers + 1) * nodes + (side_nodes - 1) * (side_nodes - 1);
        let mut lay = OGridLayout {
            nodes,
            side_nodes,
            layers,
            first_corner,
            normal_blend,
            points,
            quads: Vec::new(),
            quad_block: Vec::new(),
            upper: Vec::new(),
            wall_edges: Vec::new(),
            blocks: Vec::new(),
            wall_depth: Vec::new(),
            spring_start: Vec::new(),
            springs: Vec::new(),
        };
        (lay.quads, lay.quad_block) = lay.cell_quads();
        (lay.upper, lay.wall_edges) = lay.shared_and_wall_edges();
        lay.wall_depth = lay.wall_depths();
        lay.blocks = lay.structured_blocks();
        (lay.spring_start, lay.springs) = lay.smoothing_springs();
        lay
    }

    /// The 2-D cells and the block of each: the core block's cells, then
    /// the loop layers' from the core outward.
    fn cell_quads(&self) -> (Vec<[u32; 4]>, Vec<u8>) {
        let (n, m, l) = (self.nodes, self.side_nodes, self.layers);
        let mut quads = Vec::new();
        let mut quad_block = Vec::new();
        // Core cells, counter-clockwise in (a, b).
        for b in 0..m {
            for a in 0..m {
                quads.push([
                    self.core_point(a, b),
                    self.core_point(a + 1, b),
                    self.core_point(a + 1, b + 1),
                    self.core_point(a, b + 1),
                ]);
                quad_block.push(0);
            }
        }
        // Loop cells: outward (k) then around (i) is counter-clockwise.
        for k in 0..l {
            for i in 0..n {
                quads.push([
                    self.loop_point(k, i),
                    self.loop_point(k + 1, i),
                    self.loop_point(k + 1, i + 1),
                    self.loop_point(k, i + 1),
                ]);
                quad_block.push(1 + self.side(i) as u8);
            }
        }
        (quads, quad_block)
    }

    /// Per quad, the later quads sharing an edge with it ([`Self::upper`]),
    /// and the edges no two quads share: the wall's, in ring-node order.
    fn shared_and_wall_edges(&self) -> (Vec<Vec<QuadEdge>>, Vec<QuadEdge>) {
        // Edges: shared ones join a quad to a later one; the rest are wall.
        let mut seen = std::collections::HashMap::new();
        let mut upper = vec![Vec::new(); self.quads.len()];
        for (q, quad) in self.quads.iter().enumerate() {
            for e in 0..4 {
                let (a, b) = (quad[e], quad[(e + 1) % 4]);
                match seen.remove(&(a.min(b), a.max(b))) {
                    Some((q0, e0)) => upper[q0 as usize].push((q as u32, e0)),
                    None => {
                        seen.insert((a.min(b), a.max(b)), (q as u32, e as u8));
                    }
                }
            }
        }
        for u in &mut upper {
            u.sort_unstable();
        }
        let mut wall: Vec<QuadEdge> = seen.into_values().collect();
        wall.sort_unstable_by_key(|&(q, e)| self.quads[q as usize][e as usize]);
        (upper, wall)
    }

    /// Per section point: layers of cells between it and the wall (the
    /// core's interior counts on inward from its edge, ring by ring).
    fn wall_depths(&self) -> Vec<u16> {
        let (n, m, l) = (self.nodes, self.side_nodes, self.layers);
        let mut depth = vec![0; self.points];
        for k in 0..=l {
            for i in 0..n {
                let j = self.loop_point(k, i) as usize;
                depth[j] = (l - k) as u16;
            }
        }
        for b in 1..m {
            for a in 1..m {
                let ring = a.min(b).min(m - a).min(m - b);
                let j = self.core_point(a, b) as usize;
                depth[j] = (l + ring) as u16;
            }
        }
        depth
    }

    /// The structured blocks: the core (η = a, ζ = b), then each side (η
    /// along it, ζ from the wall inward): both right-handed with ξ along
    /// the tube.
    fn structured_blocks(&self) -> Vec<SectionBlock> {
        let (m, l) = (self.side_nodes, self.layers);
        let mut blocks = Vec::new();
        let mut core = Vec::with_capacity((m + 1) * (m + 1));
        for b in 0..=m {
            for a in 0..=m {
                core.push(self.core_point(a, b));
            }
        }
        blocks.push(("core", [m + 1, m + 1], core));
        for (s, name) in ["side0", "side1", "side2", "side3"].into_iter().enumerate() {
            let mut pts = Vec::with_capacity((m + 1) * (l + 1));
            for d in 0..=l {
                for e in 0..=m {
                    pts.push(self.loop_point(l - d, self.first_corner + s * m + e));
                }
            }
            blocks.push((name, [m + 1, l + 1], pts));
        }
        blocks
    }

    /// The smoothing springs of the free points, in CSR form
    /// ([`Self::spring_start`], [`Self::springs`]): along and across the
    /// loop layers, and the core's grid lines except along its edge (the
    /// edge's points move with the loop layers' springs).
    fn smoothing_springs(&self) -> (Vec<usize>, Vec<(u32, Spring)>) {
        let (n, m, l) = (self.nodes, self.side_nodes, self.layers);
        let mut adj: Vec<Vec<(u32, Spring)>> = vec![Vec::new(); self.points];
        let mut link = |a: u32, b: u32, s: Spring| {
            adj[a as usize].push((b, s));
            adj[b as usize].push((a, s));
        };
        for k in 0..l {
            for i in 0..n {
                link(
                    self.loop_point(k, i),
                    self.loop_point(k + 1, i),
                    Spring::Radial(k),
                );
                link(
                    self.loop_point(k, i),
                    self.loop_point(k, i + 1),
                    Spring::Around(k),
                );
            }
        }
        for b in 0..=m {
            for a in 0..=m {
                let on_edge = |a: usize, b: usize| a == 0 || b == 0 || a == m || b == m;
                if a < m && !(on_edge(a, b) && on_edge(a + 1, b) && (b == 0 || b == m)) {
                    link(
                        self.core_point(a, b),
                        self.core_point(a + 1, b),
                        Spring::Core,
                    );
                }
                if b < m && !(on_edge(a, b) && on_edge(a, b + 1) && (a == 0 || a == m)) {
                    link(
                        self.core_point(a, b),
                        self.core_point(a, b + 1),
                        Spring::Core,
                    );
                }
            }
        }
        let mut start = vec![0];
        let mut springs = Vec::new();
        for a in adj.iter().skip(n) {
            springs.extend_from_slice(a);
            start.push(springs.len());
        }
        (start, springs)
    }

    /// Section point of loop layer `k` (0 = the core's edge, `layers` = the
    /// wall), ring node `i` (mod N).
    pub(super) fn loop_point(&self, k: usize, i: usize) -> u32 {
        ((self.layers - k) * self.nodes + i % self.nodes) as u32
    }

    /// Which side of the core ring node `i` faces (0..4).
    fn side(&self, i: usize) -> usize {
        ((i + self.nodes - self.first_corner) % self.nodes) / self.side_nodes
    }

    /// Section point `(a, b)` of the core block, `0..=side_nodes` each.
    pub(super) fn core_point(&self, a: usize, b: usize) -> u32 {
        let m = self.side_nodes;
        let along = if b == 0 {
            Some(a)
        } else if a == m {
            Some(m + b)
        } else if b == m {
            Some(3 * m - a)
        } else if a == 0 {
            Some(4 * m - b)
        } else {
            None
        };
        match along {
            Some(s) => self.loop_point(0, self.first_corner + s),
            None => ((self.layers + 1) * self.nodes + (b - 1) * (m - 1) + (a - 1)) as u32,
        }
    }

    /// The 2-D cell between loop layers `k` and `k + 1`, ring nodes `i` and
    /// `i + 1` (mod N).
    pub(super) fn loop_quad(&self, k: usize, i: usize) -> usize {
        self.side_nodes * self.side_nodes + k * self.nodes + i % self.nodes
    }

    /// The name of block `b`, `"?"` if there is none.
    pub(super) fn block_name(&self, b: u8) -> &'static str {
        self.blocks.get(b as usize).map_or("?", |x| x.0)
    }
}
