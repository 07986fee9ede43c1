//! The hexahedral O-grid volume mesh of the lumen, for CFD: the rings of
//! the quad surface (DESIGN §1.10) filled section by section with the same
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

use crate::core::config::HexConfig;
use glam::{DVec2, DVec3};

use crate::core::error::{Error, Result};
use crate::mesh::ringlog::RingSet;

/// Radial parameter of each loop layer, 0 at the core block's edge to 1
/// at the wall, heights growing by `wall_growth` from the wall inward.
fn layer_params(cfg: &HexConfig) -> Vec<f64> {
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
    layout: Layout,
}

/// Mesh quality figures (vertex-average cell centres).
#[derive(Debug, Clone, Copy, PartialEq)]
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
}

/// The 2-D topology shared by every section.
#[derive(Debug, Clone)]
struct Layout {
    n: usize,
    m: usize,
    l: usize,
    /// Ring node at the core block's first corner.
    c0: usize,
    /// How far the core's corners lean to the wall's normal (0..=1).
    mu: f64,
    p2: usize,
    quads: Vec<[u32; 4]>,
    quad_block: Vec<u8>,
    /// Per quad: the quads after it that share an edge (higher index first
    /// sorted), with the edge's position in this quad.
    upper: Vec<Vec<(u32, u8)>>,
    /// The quads on the wall and their wall edge, in ring-node order.
    wall_edges: Vec<(u32, u8)>,
    /// (η, ζ) sizes and the section points of each block, η fastest.
    blocks: Vec<(&'static str, [usize; 2], Vec<u32>)>,
    depth: Vec<u16>,
    /// Smoothing neighbours in CSR form: for free point `j` (the points
    /// from `n` on), `nbr[off[j - n]..off[j - n + 1]]` with a spring class.
    off: Vec<usize>,
    nbr: Vec<(u32, Spring)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Spring {
    /// Between loop layers `k` and `k + 1`.
    Radial(usize),
    /// Along loop layer `k`.
    Around(usize),
    /// Inside the core block.
    Core,
}

impl Layout {
    fn new(n: usize, l: usize, c0: usize, mu: f64) -> Self {
        let m = n / 4;
        let p2 = (l + 1) * n + (m - 1) * (m - 1);
        let mut lay = Layout {
            n,
            m,
            l,
            c0,
            mu,
            p2,
            quads: Vec::new(),
            quad_block: Vec::new(),
            upper: Vec::new(),
            wall_edges: Vec::new(),
            blocks: Vec::new(),
            depth: vec![0; p2],
            off: Vec::new(),
            nbr: Vec::new(),
        };
        // Core cells, counter-clockwise in (a, b).
        for b in 0..m {
            for a in 0..m {
                lay.quads.push([
                    lay.core(a, b),
                    lay.core(a + 1, b),
                    lay.core(a + 1, b + 1),
                    lay.core(a, b + 1),
                ]);
                lay.quad_block.push(0);
            }
        }
        // Loop cells: outward (k) then around (i) is counter-clockwise.
        for k in 0..l {
            for i in 0..n {
                lay.quads.push([
                    lay.lp(k, i),
                    lay.lp(k + 1, i),
                    lay.lp(k + 1, i + 1),
                    lay.lp(k, i + 1),
                ]);
                lay.quad_block.push(1 + lay.side(i) as u8);
            }
        }
        // Edges: shared ones join a quad to a later one; the rest are wall.
        let mut seen = std::collections::HashMap::new();
        lay.upper = vec![Vec::new(); lay.quads.len()];
        for (q, quad) in lay.quads.iter().enumerate() {
            for e in 0..4 {
                let (a, b) = (quad[e], quad[(e + 1) % 4]);
                match seen.remove(&(a.min(b), a.max(b))) {
                    Some((q0, e0)) => lay.upper[q0 as usize].push((q as u32, e0)),
                    None => {
                        seen.insert((a.min(b), a.max(b)), (q as u32, e as u8));
                    }
                }
            }
        }
        for u in &mut lay.upper {
            u.sort_unstable();
        }
        let mut wall: Vec<(u32, u8)> = seen.into_values().collect();
        wall.sort_unstable_by_key(|&(q, e)| lay.quads[q as usize][e as usize]);
        lay.wall_edges = wall;
        // Depth from the wall.
        for k in 0..=l {
            for i in 0..n {
                let j = lay.lp(k, i) as usize;
                lay.depth[j] = (l - k) as u16;
            }
        }
        for b in 1..m {
            for a in 1..m {
                let ring = a.min(b).min(m - a).min(m - b);
                let j = lay.core(a, b) as usize;
                lay.depth[j] = (l + ring) as u16;
            }
        }
        // Blocks: the core (η = a, ζ = b), then each side (η along it, ζ
        // from the wall inward): both right-handed with ξ along the tube.
        let mut core = Vec::with_capacity((m + 1) * (m + 1));
        for b in 0..=m {
            for a in 0..=m {
                core.push(lay.core(a, b));
            }
        }
        lay.blocks.push(("core", [m + 1, m + 1], core));
        for (s, name) in ["side0", "side1", "side2", "side3"].into_iter().enumerate() {
            let mut pts = Vec::with_capacity((m + 1) * (l + 1));
            for d in 0..=l {
                for e in 0..=m {
                    pts.push(lay.lp(l - d, c0 + s * m + e));
                }
            }
            lay.blocks.push((name, [m + 1, l + 1], pts));
        }
        // Smoothing springs of the free points.
        let mut adj: Vec<Vec<(u32, Spring)>> = vec![Vec::new(); p2];
        let mut link = |a: u32, b: u32, s: Spring| {
            adj[a as usize].push((b, s));
            adj[b as usize].push((a, s));
        };
        for k in 0..l {
            for i in 0..n {
                link(lay.lp(k, i), lay.lp(k + 1, i), Spring::Radial(k));
                link(lay.lp(k, i), lay.lp(k, i + 1), Spring::Around(k));
            }
        }
        for b in 0..=m {
            for a in 0..=m {
                let on_edge = |a: usize, b: usize| a == 0 || b == 0 || a == m || b == m;
                if a < m && !(on_edge(a, b) && on_edge(a + 1, b) && (b == 0 || b == m)) {
                    link(lay.core(a, b), lay.core(a + 1, b), Spring::Core);
                }
                if b < m && !(on_edge(a, b) && on_edge(a, b + 1) && (a == 0 || a == m)) {
                    link(lay.core(a, b), lay.core(a, b + 1), Spring::Core);
                }
            }
        }
        lay.off.push(0);
        for a in adj.iter().skip(n) {
            lay.nbr.extend_from_slice(a);
            lay.off.push(lay.nbr.len());
        }
        lay
    }

    /// Section point of loop layer `k` (0 = the core's edge, `l` = the
    /// wall), ring node `i` (mod N).
    fn lp(&self, k: usize, i: usize) -> u32 {
        ((self.l - k) * self.n + i % self.n) as u32
    }

    /// Which side of the core ring node `i` faces (0..4).
    fn side(&self, i: usize) -> usize {
        ((i + self.n - self.c0) % self.n) / self.m
    }

    /// Section point `(a, b)` of the core block, `0..=m` each.
    fn core(&self, a: usize, b: usize) -> u32 {
        let m = self.m;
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
            Some(s) => self.lp(0, self.c0 + s),
            None => ((self.l + 1) * self.n + (b - 1) * (m - 1) + (a - 1)) as u32,
        }
    }

    /// The 2-D cell between loop layers `k` and `k + 1`, ring nodes `i` and
    /// `i + 1` (mod N).
    fn loop_quad(&self, k: usize, i: usize) -> usize {
        self.m * self.m + k * self.n + i % self.n
    }

    fn block_name(&self, b: u8) -> &'static str {
        self.blocks.get(b as usize).map_or("?", |x| x.0)
    }
}

/// One ring in its plane: centre, unit tangent, in-plane axes.
struct Frame {
    c: DVec3,
    t: DVec3,
    e1: DVec3,
    e2: DVec3,
}

impl Frame {
    fn to_plane(&self, p: DVec3) -> DVec2 {
        let d = p - self.c;
        DVec2::new(d.dot(self.e1), d.dot(self.e2))
    }
}

fn frames(set: &RingSet) -> Result<Vec<Frame>> {
    let rc = set.rings.len();
    let centre = |r: usize| DVec3::from_array(set.rings[r].ring.center);
    (0..rc)
        .map(|r| {
            let c = centre(r);
            let ahead = centre((r + 1).min(rc - 1)) - centre(r.saturating_sub(1));
            let mut t = DVec3::from_array(set.rings[r].ring.normal).normalize_or_zero();
            if t == DVec3::ZERO || !t.is_finite() {
                t = ahead.normalize_or_zero();
            }
            if t.dot(ahead) < 0.0 {
                t = -t;
            }
            if t == DVec3::ZERO || !c.is_finite() {
                return Err(Error::Study(format!(
                    "hex mesh: ring {r} has no usable centre or normal"
                )));
            }
            let d0 = set.node(r, 0) - c;
            let e1 = (d0 - t * d0.dot(t)).normalize_or_zero();
            if e1 == DVec3::ZERO {
                return Err(Error::Study(format!(
                    "hex mesh: ring {r}'s first node lies on its centre's normal"
                )));
            }
            Ok(Frame {
                c,
                t,
                e1,
                e2: t.cross(e1),
            })
        })
        .collect()
}

/// The core block's corners in a section (centre at the origin): each
/// `1 − s` of its distance to the centre in from its wall node, `mu` of the
/// way along the wall's inward normal rather than towards the centre (the
/// normal keeps the lines from the corners orthogonal to the wall in
/// elongated sections). The normal is that of a chord over ±N/16 nodes, so
/// that contour noise does not move the corners.
fn core_corners(wall: &[DVec2], m: usize, c0: usize, s: f64, mu: f64) -> [DVec2; 4] {
    let n = wall.len();
    let h = (m / 4).max(1);
    std::array::from_fn(|j| {
        let i = (c0 + j * m) % n;
        let w = wall[i];
        let d = wall[(i + h) % n] - wall[(i + n - h) % n];
        let inward = DVec2::new(-d.y, d.x).normalize_or_zero();
        (w * s).lerp(w + inward * ((1.0 - s) * w.length()), mu)
    })
}

/// Smallest sine of a corner angle of a quadrilateral (negative: not
/// convex).
fn core_quality(k: &[DVec2; 4]) -> f64 {
    (0..4)
        .map(|j| {
            let a = k[(j + 1) % 4] - k[j];
            let b = k[(j + 3) % 4] - k[j];
            a.perp_dot(b) / (a.length() * b.length()).max(1e-300)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Whether `p` lies inside the closed polygon (even–odd rule).
fn inside(poly: &[DVec2], p: DVec2) -> bool {
    let n = poly.len();
    let mut odd = false;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            odd = !odd;
        }
    }
    odd
}

/// The core's first corner and its normal blend (see [`core_corners`]):
/// one choice for the whole tube, so that every section has the same
/// topology. The largest blend whose corners lie inside every ring with a
/// convex core (smallest corner sine ≥ 0.3) wins; among its first corners
/// the one giving the squarest core over all rings.
fn choose_core(walls: &[Vec<DVec2>], m: usize, s: f64) -> (usize, f64) {
    let mut fallback = (0, f64::NEG_INFINITY);
    for mu in [1.0, 0.75, 0.5, 0.25, 0.0] {
        let mut best: Option<(usize, f64)> = None;
        for c in 0..m {
            let mut q = f64::INFINITY;
            let mut ok = true;
            for w in walls {
                let k = core_corners(w, m, c, s, mu);
                q = q.min(core_quality(&k));
                ok &= k.iter().all(|&p| inside(w, p));
            }
            if mu == 0.0 && q > fallback.1 + 1e-9 {
                fallback = (c, q);
            }
            if ok && q >= 0.3 && best.is_none_or(|b| q > b.1 + 1e-9) {
                best = Some((c, q));
            }
        }
        if let Some((c, _)) = best {
            return (c, mu);
        }
    }
    (fallback.0, 0.0)
}

fn quad_ok(p: &[DVec2], q: &[u32; 4]) -> bool {
    (0..4).all(|e| {
        let o = p[q[e] as usize];
        let a = p[q[(e + 1) % 4] as usize] - o;
        let b = p[q[(e + 3) % 4] as usize] - o;
        a.perp_dot(b) > 0.0
    })
}

/// The 2-D grid of one section in its plane (the ring's nodes first).
/// `scratch` is reused from section to section.
/// Where the core's corners sit between the centre (0) and the wall (1).
fn core_scale(p: &HexConfig) -> f64 {
    p.core_fraction * std::f64::consts::SQRT_2
}

fn section(lay: &Layout, wall: &[DVec2], t: &[f64], p: &HexConfig, x: &mut Vec<DVec2>) {
    let (n, m, l) = (lay.n, lay.m, lay.l);
    x.clear();
    x.resize(lay.p2, DVec2::ZERO);
    // Core corners inside the wall; straight sides.
    let corner = core_corners(wall, m, lay.c0, core_scale(p), lay.mu);
    for j in 0..4 {
        for e in 0..m {
            let u = e as f64 / m as f64;
            let i = lay.c0 + j * m + e;
            x[lay.lp(0, i) as usize] = corner[j].lerp(corner[(j + 1) % 4], u);
        }
    }
    for i in 0..n {
        x[lay.lp(l, i) as usize] = wall[i];
    }
    // Transfinite interpolation: radially between the core's edge and the
    // wall at the clustered parameters, and a Coons patch over the core.
    for k in 1..l {
        for i in 0..n {
            let (a, b) = (x[lay.lp(0, i) as usize], wall[i]);
            x[lay.lp(k, i) as usize] = a.lerp(b, t[k]);
        }
    }
    let pt = |x: &[DVec2], a: usize, b: usize| x[lay.core(a, b) as usize];
    for b in 1..m {
        for a in 1..m {
            let (u, v) = (a as f64 / m as f64, b as f64 / m as f64);
            let coons = (1.0 - v) * pt(x, a, 0)
                + v * pt(x, a, m)
                + (1.0 - u) * pt(x, 0, b)
                + u * pt(x, m, b)
                - ((1.0 - u) * (1.0 - v) * pt(x, 0, 0)
                    + u * (1.0 - v) * pt(x, m, 0)
                    + u * v * pt(x, m, m)
                    + (1.0 - u) * v * pt(x, 0, m));
            x[lay.core(a, b) as usize] = coons;
        }
    }
    if p.smoothing_iterations == 0 {
        return;
    }
    // Spring weights: 1 / the intended length, so a straight line of
    // springs keeps the clustering (force balance w·h = const).
    let mean_len = |f: &dyn Fn(usize) -> f64| (0..n).map(f).sum::<f64>() / n as f64;
    let radial_mm = mean_len(&|i| (wall[i] - x[lay.lp(0, i) as usize]).length()).max(1e-12);
    let core_mm = mean_len(&|i| (x[lay.lp(0, i + 1) as usize] - x[lay.lp(0, i) as usize]).length())
        .max(1e-12);
    let wall_mm = mean_len(&|i| (wall[(i + 1) % n] - wall[i]).length()).max(1e-12);
    let weight = |s: Spring| match s {
        Spring::Radial(k) => 1.0 / ((t[k + 1] - t[k]) * radial_mm),
        Spring::Around(k) => 1.0 / ((1.0 - t[k]) * core_mm + t[k] * wall_mm),
        Spring::Core => 1.0 / core_mm,
    };
    // Outward wall normals (counter-clockwise ring), of the chord over ±2
    // nodes: steadier than the neighbours' at a sharp corner of the wall.
    let normal: Vec<DVec2> = (0..n)
        .map(|i| {
            let d = wall[(i + 2) % n] - wall[(i + n - 2) % n];
            DVec2::new(d.y, -d.x).normalize_or_zero()
        })
        .collect();
    // dynamic allocation: three times per section
    let w: Vec<f64> = lay.nbr.iter().map(|&(_, s)| weight(s)).collect();
    let tfi = x.clone();
    let valid = |x: &[DVec2]| lay.quads.iter().all(|q| quad_ok(x, q));
    smooth(lay, &w, wall, &normal, x, p.smoothing_iterations, true);
    if valid(x) {
        return;
    }
    // Near a sharp corner of the wall (a section closed along the image's
    // border) the wall normals converge: smooth without them, longer. With
    // a convex wall the converged spring network cannot fold (Tutte).
    x.copy_from_slice(&tfi);
    smooth(
        lay,
        &w,
        wall,
        &normal,
        x,
        4 * p.smoothing_iterations.max(50),
        false,
    );
    if valid(x) {
        tracing::debug!("hex mesh: a section kept without the wall orthogonality");
    } else if valid(&tfi) {
        tracing::warn!(
            "hex mesh: smoothing folded a cell of a section; it keeps its interpolation"
        );
        x.copy_from_slice(&tfi);
    }
}

/// Gauss–Seidel sweeps of the spring network (`w`: the weight of each
/// spring of `lay.nbr`) over the free points; with `orthogonal`, after each
/// sweep the layers near the wall are drawn onto the wall's normals.
fn smooth(
    lay: &Layout,
    w: &[f64],
    wall: &[DVec2],
    normal: &[DVec2],
    x: &mut [DVec2],
    sweeps: usize,
    orthogonal: bool,
) {
    let (n, l) = (lay.n, lay.l);
    // The first layer off the wall goes onto the wall's normal, the next
    // ones over three quarters of the layers are drawn towards it less and
    // less (cubic fade), so that the lines across the layers turn to the
    // normal gradually.
    let reach = if orthogonal && l >= 2 {
        (3 * l / 4).clamp(1, l - 1)
    } else {
        0
    };
    for _ in 0..sweeps {
        for j in n..lay.p2 {
            let (mut sum, mut wsum) = (DVec2::ZERO, 0.0);
            for s in lay.off[j - n]..lay.off[j - n + 1] {
                sum += w[s] * x[lay.nbr[s].0 as usize];
                wsum += w[s];
            }
            x[j] = sum / wsum;
        }
        for d in 1..=reach {
            let beta = (1.0 - (d - 1) as f64 / reach as f64).powi(3);
            let k = l - d;
            for i in 0..n {
                let j = lay.lp(k, i) as usize;
                let h = (wall[i] - x[j]).dot(normal[i]);
                if h <= 0.0 {
                    continue;
                }
                // Kept only where it folds none of the point's four cells
                // (where the normals converge, at a sharp corner).
                let old = x[j];
                x[j] = old.lerp(wall[i] - normal[i] * h, beta);
                let folds = [(k - 1, i + n - 1), (k - 1, i), (k, i + n - 1), (k, i)]
                    .iter()
                    .any(|&(kk, ii)| !quad_ok(x, &lay.quads[lay.loop_quad(kk, ii)]));
                if folds {
                    x[j] = old;
                }
            }
        }
    }
}

/// Trilinear Jacobian determinant of a hexahedron at `(u, v, w)` ∈ [0, 1]³.
fn jacobian(x: &[DVec3; 8], u: f64, v: f64, w: f64) -> f64 {
    const C: [[f64; 3]; 8] = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 1.0],
        [1.0, 1.0, 1.0],
        [0.0, 1.0, 1.0],
    ];
    let f = |c: f64, s: f64| if c > 0.5 { s } else { 1.0 - s };
    let g = |c: f64| if c > 0.5 { 1.0 } else { -1.0 };
    let (mut du, mut dv, mut dw) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
    for (a, c) in C.iter().enumerate() {
        du += x[a] * (g(c[0]) * f(c[1], v) * f(c[2], w));
        dv += x[a] * (f(c[0], u) * g(c[1]) * f(c[2], w));
        dw += x[a] * (f(c[0], u) * f(c[1], v) * g(c[2]));
    }
    du.dot(dv.cross(dw))
}

/// Builds the O-grid hexahedral mesh of a ring set (mm).
///
/// Errors: `Error::Config` if the parameters are out of range or the ring
/// node count is not a multiple of 4 (at least 8); `Error::Study` if there
/// are fewer than two rings, a ring is degenerate or runs clockwise about
/// its tangent, or a cell comes out inverted (non-positive Jacobian at a
/// corner), naming the cell and its rings.
pub fn build(set: &RingSet, p: &HexConfig) -> Result<HexMesh> {
    let _span = tracing::info_span!("hex_build", rings = set.rings.len()).entered();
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
    let fr = frames(set)?;
    let walls: Vec<Vec<DVec2>> = (0..rc)
        .map(|r| (0..n).map(|i| fr[r].to_plane(set.node(r, i))).collect())
        .collect();
    for (r, w) in walls.iter().enumerate() {
        let area2: f64 = (0..n).map(|i| w[i].perp_dot(w[(i + 1) % n])).sum();
        if area2 <= 0.0 {
            return Err(Error::Study(format!(
                "hex mesh: ring {r} runs clockwise about its tangent (DESIGN §1.6); \
                 its cells would be inverted"
            )));
        }
    }
    let (c0, mu) = choose_core(&walls, n / 4, core_scale(p));
    let lay = Layout::new(n, p.radial_layers, c0, mu);
    let t = layer_params(p);
    let p2 = lay.p2;
    let c2 = lay.quads.len();
    let mut points = Vec::with_capacity(rc * p2);
    let mut x = Vec::with_capacity(p2);
    for r in 0..rc {
        section(&lay, &walls[r], &t, p, &mut x);
        let f = &fr[r];
        // Off-plane offset of the wall nodes, faded to 0 at the core's edge.
        let off: Vec<f64> = (0..n).map(|i| (set.node(r, i) - f.c).dot(f.t)).collect();
        for (j, q) in x.iter().enumerate() {
            if j < n {
                points.push(set.node(r, j));
                continue;
            }
            let d = lay.depth[j] as usize;
            let lift = if d < lay.l {
                off[j % n] * t[lay.l - d]
            } else {
                0.0
            };
            points.push(f.c + f.e1 * q.x + f.e2 * q.y + f.t * lift);
        }
    }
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
    let blocks = lay
        .blocks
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
        .collect();
    let wall_layer = (0..rc).flat_map(|_| lay.depth.iter().copied()).collect();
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
        points_per_section: p2,
        cells_per_section: c2,
        layout: lay,
    };
    mesh.check_cells()?;
    Ok(mesh)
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

    /// Volume of cell `c` (trilinear hexahedron, exact 2×2×2 Gauss), mm³.
    pub fn cell_volume_mm3(&self, c: usize) -> f64 {
        let x = self.cell_points(c);
        let (a, b) = (0.5 - 0.5 / 3f64.sqrt(), 0.5 + 0.5 / 3f64.sqrt());
        let mut v = 0.0;
        for u in [a, b] {
            for s in [a, b] {
                for w in [a, b] {
                    v += jacobian(&x, u, s, w);
                }
            }
        }
        v / 8.0
    }

    /// Smallest Jacobian determinant at the eight corners of cell `c`, mm³.
    pub fn min_corner_jacobian_mm3(&self, c: usize) -> f64 {
        let x = self.cell_points(c);
        let mut min = f64::INFINITY;
        for u in [0.0, 1.0] {
            for v in [0.0, 1.0] {
                for w in [0.0, 1.0] {
                    min = min.min(jacobian(&x, u, v, w));
                }
            }
        }
        min
    }

    /// Volume of the whole mesh, mm³.
    pub fn volume_mm3(&self) -> f64 {
        (0..self.cells.len()).map(|c| self.cell_volume_mm3(c)).sum()
    }

    /// Checks that no cell is inverted or flat: a positive Jacobian at every
    /// corner. The error names the first bad cell, its block and rings.
    pub fn check_cells(&self) -> Result<()> {
        for c in 0..self.cells.len() {
            let j = self.min_corner_jacobian_mm3(c);
            if j.is_nan() || j <= 0.0 {
                let r = c / self.cells_per_section;
                return Err(Error::Study(format!(
                    "hex mesh: cell {c} ({} block, between rings {r} and {}) is inverted: \
                     Jacobian {j:.3e} mm³ at a corner (do consecutive rings cross?)",
                    self.layout.block_name(self.cell_block[c]),
                    r + 1
                )));
            }
        }
        Ok(())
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

    /// Quality figures: non-orthogonality, corner Jacobians, wall angles.
    pub fn quality(&self) -> HexQuality {
        let centre = |c: u32| {
            self.cells[c as usize]
                .iter()
                .map(|&v| self.points[v as usize])
                .sum::<DVec3>()
                / 8.0
        };
        let area = |f: &[u32; 4]| {
            let p = |k: usize| self.points[f[k] as usize];
            0.5 * (p(2) - p(0)).cross(p(3) - p(1))
        };
        let (mut non_orth, mut worst_non_orth) = (0.0, 0);
        for f in self.internal_faces() {
            let d = centre(f.neighbour) - centre(f.owner);
            let s = area(&f.vertices);
            let cos = (d.dot(s) / (d.length() * s.length())).clamp(-1.0, 1.0);
            if cos.acos().to_degrees() > non_orth {
                (non_orth, worst_non_orth) = (cos.acos().to_degrees(), f.owner);
            }
        }
        let min_j = (0..self.cells.len())
            .map(|c| self.min_corner_jacobian_mm3(c))
            .fold(f64::INFINITY, f64::min);
        // Wall node normals: the sum of the adjacent wall faces' areas.
        let mut nn = vec![DVec3::ZERO; self.points.len()];
        for f in &self.wall.faces {
            let s = area(f);
            for &v in f {
                nn[v as usize] += s;
            }
        }
        let (mut wall_angle, mut worst_wall) = (0.0, 0);
        for &c in &self.wall.cells {
            let cell = &self.cells[c as usize];
            // The radial edges of a wall cell run from vertex 0 to 1 and
            // from 3 to 2 (and the same on the next ring).
            for (a, b) in [(0, 1), (3, 2), (4, 5), (7, 6)] {
                let (pa, pb) = (cell[a] as usize, cell[b] as usize);
                let e = self.points[pb] - self.points[pa];
                let cos = (e.dot(nn[pb]) / (e.length() * nn[pb].length())).clamp(-1.0, 1.0);
                if cos.acos().to_degrees() > wall_angle {
                    (wall_angle, worst_wall) = (cos.acos().to_degrees(), c);
                }
            }
        }
        HexQuality {
            max_non_orthogonality_deg: non_orth,
            worst_non_orthogonal_cell: worst_non_orth,
            min_corner_jacobian_mm3: min_j,
            max_wall_edge_angle_deg: wall_angle,
            worst_wall_cell: worst_wall,
        }
    }

    /// Checks the invariants: counts, index ranges, blocks covering every
    /// cell, patch sizes. Returns a description of the first fault.
    pub fn sanity_check(&self) -> std::result::Result<(), String> {
        let (p2, c2, n) = (
            self.points_per_section,
            self.cells_per_section,
            self.nodes_per_ring,
        );
        if self.points.len() != self.rings * p2 || self.wall_layer.len() != self.points.len() {
            return Err(format!(
                "{} points for {} sections of {p2}",
                self.points.len(),
                self.rings
            ));
        }
        if self.cells.len() != (self.rings - 1) * c2 || self.cell_block.len() != self.cells.len() {
            return Err(format!(
                "{} cells for {} bands of {c2}",
                self.cells.len(),
                self.rings - 1
            ));
        }
        let np = self.points.len() as u32;
        if let Some(c) = self.cells.iter().position(|c| c.iter().any(|&v| v >= np)) {
            return Err(format!("cell {c} has a vertex out of range"));
        }
        let block_cells: usize = self
            .blocks
            .iter()
            .map(|b| b.dims.iter().map(|d| d - 1).product::<usize>())
            .sum();
        if block_cells != self.cells.len() {
            return Err(format!(
                "blocks hold {block_cells} cells, the mesh {}",
                self.cells.len()
            ));
        }
        for b in &self.blocks {
            if b.points.len() != b.dims.iter().product::<usize>() {
                return Err(format!("block {} has the wrong point count", b.name));
            }
        }
        for (p, want) in [
            (&self.inlet, c2),
            (&self.outlet, c2),
            (&self.wall, n * (self.rings - 1)),
        ] {
            if p.faces.len() != want || p.cells.len() != want {
                return Err(format!(
                    "patch {} has {} faces, expected {want}",
                    p.name,
                    p.faces.len()
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::mesh::ringlog::{RingEntry, RingLine};
    use std::f64::consts::PI;

    /// A ring set from centres, tangents and semi-axes: ellipse `(a, b)`
    /// in the plane ⟂ `t` with axes `u`, `t × u`, nodes counter-clockwise
    /// about `t`, node 0 on `u`.
    pub(crate) fn ring_set(n: usize, sections: &[(DVec3, DVec3, DVec3, f64, f64)]) -> RingSet {
        let rings = sections
            .iter()
            .enumerate()
            .map(|(r, &(c, t, u, a, b))| {
                let v = t.cross(u);
                let nodes = (0..n)
                    .map(|i| {
                        let th = 2.0 * PI * i as f64 / n as f64;
                        (c + u * (a * th.cos()) + v * (b * th.sin())).to_array()
                    })
                    .collect();
                RingLine {
                    ring: RingEntry {
                        index: r,
                        center: c.to_array(),
                        normal: t.to_array(),
                        area_mm2: PI * a * b,
                        perimeter_mm: 0.0,
                        equivalent_diameter_mm: 2.0 * (a * b).sqrt(),
                        min_diameter_mm: 2.0 * a.min(b),
                        max_diameter_mm: 2.0 * a.max(b),
                        arc_length_mm: r as f64,
                        finalized_by_slice: 0,
                        emitted_ms: 0.0,
                        cut_by_border: false,
                    },
                    nodes,
                }
            })
            .collect();
        RingSet {
            nodes_per_ring: n,
            rings,
        }
    }

    /// Rings of radius `radius` along z, `len` mm long.
    pub(crate) fn cylinder(n: usize, rings: usize, radius: f64, len: f64) -> RingSet {
        let s: Vec<_> = (0..rings)
            .map(|r| {
                let z = len * r as f64 / (rings - 1) as f64;
                (DVec3::new(1.0, -2.0, z), DVec3::Z, DVec3::X, radius, radius)
            })
            .collect();
        ring_set(n, &s)
    }

    /// Rings along an arc of radius `bend` (in the x–z plane, about the
    /// y axis), swept by `angle` radians, with tube radius `radius`.
    pub(crate) fn torus_arc(n: usize, rings: usize, radius: f64, bend: f64, angle: f64) -> RingSet {
        let s: Vec<_> = (0..rings)
            .map(|r| {
                let phi = angle * r as f64 / (rings - 1) as f64;
                let c = DVec3::new(bend * (1.0 - phi.cos()), 0.0, bend * phi.sin());
                let t = DVec3::new(phi.sin(), 0.0, phi.cos());
                let u = DVec3::new(phi.cos(), 0.0, -phi.sin());
                (c, t, u, radius, radius)
            })
            .collect();
        ring_set(n, &s)
    }

    /// Volume enclosed by the polygon prisms between consecutive rings of a
    /// straight tube: what the hex mesh must fill exactly.
    fn polygon_area(n: usize, radius: f64) -> f64 {
        0.5 * n as f64 * radius * radius * (2.0 * PI / n as f64).sin()
    }

    #[test]
    fn cylinder_volume_cells_and_patches() {
        let (n, rings, radius, len) = (100, 41, 3.0, 40.0);
        let set = cylinder(n, rings, radius, len);
        let p = HexConfig::default();
        let hex = build(&set, &p).unwrap();
        hex.sanity_check().unwrap();
        let exact = PI * radius * radius * len;
        let v = hex.volume_mm3();
        assert!(((v - exact) / exact).abs() < 0.005, "volume {v} vs {exact}");
        // The hex mesh fills the faceted tube exactly.
        let faceted = polygon_area(n, radius) * len;
        assert!(((v - faceted) / faceted).abs() < 1e-9, "{v} vs {faceted}");
        assert!((0..hex.cells.len()).all(|c| hex.cell_volume_mm3(c) > 0.0));
        let m = n / 4;
        let per_section = m * m + n * p.radial_layers;
        assert_eq!(hex.cells_per_section, per_section);
        assert_eq!(hex.cells.len(), per_section * (rings - 1));
        assert_eq!(hex.inlet.faces.len(), per_section);
        assert_eq!(hex.outlet.faces.len(), per_section);
        assert_eq!(hex.wall.faces.len(), n * (rings - 1));
        // Ring r, node i is point r·P + i.
        for r in [0, 17, rings - 1] {
            for i in [0, 33, n - 1] {
                assert_eq!(hex.points[r * hex.points_per_section + i], set.node(r, i));
            }
        }
        // Cells orthogonal at the wall; OpenFOAM's non-orthogonality (with
        // vertex-average centres) far below its 70° warning.
        let q = hex.quality();
        assert!(q.min_corner_jacobian_mm3 > 0.0);
        assert!(q.max_wall_edge_angle_deg < 1.0, "{q:?}");
        assert!(q.max_non_orthogonality_deg < 25.0, "{q:?}");
    }

    #[test]
    fn faces_point_out_of_their_cells_and_close_every_cell() {
        let set = cylinder(16, 4, 2.0, 3.0);
        let hex = build(&set, &HexConfig::default()).unwrap();
        let centre = |c: u32| hex.cell_points(c as usize).iter().sum::<DVec3>() / 8.0;
        let fc = |f: &[u32; 4]| f.iter().map(|&v| hex.points[v as usize]).sum::<DVec3>() / 4.0;
        let area = |f: &[u32; 4]| {
            let p = |k: usize| hex.points[f[k] as usize];
            0.5 * (p(2) - p(0)).cross(p(3) - p(1))
        };
        // Sum of outward face areas of every cell is zero (closed cells).
        let mut closure = vec![DVec3::ZERO; hex.cells.len()];
        let mut count = vec![0usize; hex.cells.len()];
        let mut last = (0u32, 0u32);
        let internal: Vec<_> = hex.internal_faces().collect();
        assert_eq!(internal.len(), hex.internal_face_count());
        for f in &internal {
            assert!(f.owner < f.neighbour);
            assert!((f.owner, f.neighbour) > last || last == (0, 0));
            last = (f.owner, f.neighbour);
            let s = area(&f.vertices);
            assert!(s.dot(centre(f.neighbour) - centre(f.owner)) > 0.0);
            closure[f.owner as usize] += s;
            closure[f.neighbour as usize] -= s;
            count[f.owner as usize] += 1;
            count[f.neighbour as usize] += 1;
        }
        for p in hex.patches() {
            for (f, &c) in p.faces.iter().zip(&p.cells) {
                let s = area(f);
                assert!(s.dot(fc(f) - centre(c)) > 0.0, "{} face points in", p.name);
                closure[c as usize] += s;
                count[c as usize] += 1;
            }
        }
        assert!(count.iter().all(|&k| k == 6));
        assert!(closure.iter().all(|s| s.length() < 1e-9));
    }

    #[test]
    fn torus_bend_has_positive_cells_and_its_volume() {
        // Tube radius 3 mm on a bend of 12 mm radius, 90°.
        let (n, rings, radius, bend, angle) = (100, 61, 3.0, 12.0, PI / 2.0);
        let set = torus_arc(n, rings, radius, bend, angle);
        let hex = build(&set, &HexConfig::default()).unwrap();
        hex.sanity_check().unwrap();
        assert!((0..hex.cells.len()).all(|c| hex.cell_volume_mm3(c) > 0.0));
        // Pappus: area × length of the centre's path.
        let exact = PI * radius * radius * bend * angle;
        let v = hex.volume_mm3();
        assert!(((v - exact) / exact).abs() < 0.02, "volume {v} vs {exact}");
        let q = hex.quality();
        assert!(q.min_corner_jacobian_mm3 > 0.0);
        assert!(q.max_wall_edge_angle_deg < 2.0, "{q:?}");
        assert!(q.max_non_orthogonality_deg < 25.0, "{q:?}");
    }

    #[test]
    fn elliptic_section_meshes_with_a_rectangular_core() {
        let s: Vec<_> = (0..11)
            .map(|r| (DVec3::Z * r as f64, DVec3::Z, DVec3::X, 4.5, 2.0))
            .collect();
        let set = ring_set(100, &s);
        let hex = build(&set, &HexConfig::default()).unwrap();
        // Node 0 is on the major axis: the core's corners sit near the
        // diagonals (nodes 12–13 of the 25 a side), not on the axes.
        assert!((10..=15).contains(&hex.layout.c0), "{}", hex.layout.c0);
        let exact = PI * 4.5 * 2.0 * 10.0;
        assert!(((hex.volume_mm3() - exact) / exact).abs() < 0.005);
        let q = hex.quality();
        assert!(q.max_wall_edge_angle_deg < 1.0, "{q:?}");
        assert!(q.max_non_orthogonality_deg < 45.0, "{q:?}");
    }

    /// `n` points evenly spaced by arc length along a closed polygon.
    fn resample(poly: &[DVec3], n: usize) -> Vec<[f64; 3]> {
        let m = poly.len();
        let seg: Vec<f64> = (0..m)
            .map(|i| (poly[(i + 1) % m] - poly[i]).length())
            .collect();
        let total: f64 = seg.iter().sum();
        let (mut out, mut i, mut acc) = (Vec::with_capacity(n), 0, 0.0);
        for k in 0..n {
            let s = total * k as f64 / n as f64;
            while acc + seg[i] < s {
                acc += seg[i];
                i += 1;
            }
            let u = (s - acc) / seg[i].max(1e-300);
            out.push(poly[i].lerp(poly[(i + 1) % m], u).to_array());
        }
        out
    }

    #[test]
    fn sections_with_sharp_corners_stay_valid() {
        // A circle turning into a rounded square (superellipse, exponent up
        // to 8), then cut more and more by a chord (as the image border
        // cuts a section, DESIGN §4): nodes by arc length, as the rings
        // are. No cell may fold, and the faces stay usable.
        let n = 100;
        let rings: Vec<RingLine> = (0..31)
            .map(|r| {
                let e = 2.0 + 6.0 * (r as f64 / 15.0).min(1.0);
                let cut = -3.0 + 1.5 * ((r as f64 - 15.0) / 15.0).max(0.0);
                let z = r as f64 * 0.8;
                let poly: Vec<DVec3> = (0..2000)
                    .map(|i| {
                        let th = 2.0 * PI * i as f64 / 2000.0;
                        let (c, s) = (th.cos(), th.sin());
                        let k = (c.abs().powf(e) + s.abs().powf(e)).powf(-1.0 / e);
                        DVec3::new((3.0 * k * c).max(cut), 3.0 * k * s, z)
                    })
                    .collect();
                let nodes = resample(&poly, n);
                let centre = DVec3::new(0.5 * (cut + 3.0), 0.0, z);
                let mut line = ring_set(n, &[(centre, DVec3::Z, DVec3::X, 1.0, 1.0)])
                    .rings
                    .remove(0);
                line.nodes = nodes;
                line.ring.index = r;
                line
            })
            .collect();
        let set = RingSet {
            nodes_per_ring: n,
            rings,
        };
        let hex = build(&set, &HexConfig::default()).unwrap();
        hex.sanity_check().unwrap();
        let q = hex.quality();
        assert!(q.min_corner_jacobian_mm3 > 0.0, "{q:?}");
        assert!(q.max_non_orthogonality_deg < 60.0, "{q:?}");
    }

    #[test]
    fn wall_layers_cluster_towards_the_wall() {
        let p = HexConfig::default();
        let t = layer_params(&p);
        assert_eq!(t.len(), p.radial_layers + 1);
        assert!(t[0] == 0.0 && t[p.radial_layers] == 1.0);
        let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(h.windows(2).all(|w| w[0] > w[1]));
        assert!(
            (h[0] / h[h.len() - 1] - p.wall_growth.powi(p.radial_layers as i32 - 1)).abs() < 1e-9
        );
    }

    #[test]
    fn wrong_inputs_are_clear_errors() {
        let set = cylinder(102, 3, 2.0, 2.0);
        let e = build(&set, &HexConfig::default()).unwrap_err();
        assert!(
            matches!(e, Error::Config(ref m) if m.contains("multiple of 4")),
            "{e}"
        );
        let set = cylinder(100, 3, 2.0, 2.0);
        let bad = HexConfig {
            core_fraction: 0.9,
            ..HexConfig::default()
        };
        assert!(matches!(build(&set, &bad), Err(Error::Config(_))));
        // Clockwise rings.
        let mut set = cylinder(100, 3, 2.0, 2.0);
        for r in &mut set.rings {
            r.nodes[1..].reverse();
        }
        let e = build(&set, &HexConfig::default()).unwrap_err();
        assert!(e.to_string().contains("clockwise"), "{e}");
        // Crossing rings: the middle one behind the first.
        let mut set = cylinder(100, 3, 2.0, 2.0);
        for v in &mut set.rings[1].nodes {
            v[2] = -0.5;
        }
        set.rings[1].ring.center[2] = -0.5;
        let e = build(&set, &HexConfig::default()).unwrap_err();
        assert!(e.to_string().contains("inverted"), "{e}");
    }

    #[test]
    fn params_toml_round_trip_and_reject_unknown_keys() {
        let p: HexConfig = toml::from_str("radial_layers = 6\nwall_growth = 1.2").unwrap();
        assert_eq!(p.radial_layers, 6);
        assert_eq!(p.core_fraction, HexConfig::default().core_fraction);
        assert!(toml::from_str::<HexConfig>("layers = 6").is_err());
    }
}
