//! `--export` of the quad surface and the per-ring table: `vts` (VTK XML
//! StructuredGrid), `vtp` (VTK XML PolyData), `ply` (ASCII PLY), `obj`
//! (Wavefront OBJ), `csv` (one row per ring) and `plot` (SVG area profile).
//!
//! Every surface has DESIGN §3's topology: ring `r`, node `i` is vertex
//! `r·N + i`; quad `(r,i) (r,i+1) (r+1,i+1) (r+1,i)`, indices mod N, so the
//! vertices of each face run counter-clockwise seen from outside and the
//! normals point out of the lumen. Points are in the frame of the ring log
//! (report.json's `frame`), mm. Numbers are written in full precision (the
//! shortest decimal that reads back to the same `f64`).
//!
//! Each writer takes the [`RingSet`] and the file to write, writes it
//! atomically ([`write_atomic`]: a reader never sees half a file) and names
//! the file in its errors. A surface needs at least one ring of at least 3
//! nodes, all finite; a set of one ring gives its points and no face.

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::Path;

use glam::DVec3;

use crate::core::error::{Error, Result};
use crate::core::files::write_atomic;
use crate::mesh::ringlog::RingEntry;
use crate::mesh::ringlog::RingSet;

/// Half the base of the stencil of [`centerline_curvature_per_mm`], mm: the
/// curvature at a ring is that of the circle through its centre and the
/// centres at least this far before and after it along the centerline.
/// Over neighbouring rings (1 mm apart) a centre error of δ gives a
/// curvature error of about 2δ/h², h the ring spacing: 0.1 /mm for δ =
/// 0.05 mm, three times the curvature of the urethra phantom's bend; over
/// ±5 mm it is 0.004 /mm, while a bend of radius ≥ 15 mm is still resolved.
pub const CURVATURE_HALF_BASE_MM: f64 = 5.0;

/// The columns of [`write_csv`], in order.
pub const CSV_COLUMNS: [&str; 12] = [
    "index",
    "arc_length_mm",
    "center_x_mm",
    "center_y_mm",
    "center_z_mm",
    "area_mm2",
    "perimeter_mm",
    "equivalent_diameter_mm",
    "min_diameter_mm",
    "max_diameter_mm",
    "curvature_per_mm",
    "cut_by_border",
];

/// One figure of a ring.
type RingValue = fn(&RingEntry) -> f64;

/// The per-ring values every VTK export carries as point data (each ring's
/// value repeated on its nodes).
const POINT_DATA: [(&str, RingValue); 3] = [
    ("area_mm2", |r| r.area_mm2),
    ("equivalent_diameter_mm", |r| r.equivalent_diameter_mm),
    ("arc_length_mm", |r| r.arc_length_mm),
];

/// Refuses a set that cannot make a surface: no ring, fewer than 3 nodes,
/// a ring of the wrong size, a coordinate or point-data value not finite.
fn check_surface(set: &RingSet, path: &Path) -> Result<()> {
    if set.rings.is_empty() {
        return Err(Error::bad_file(path, "no rings to export"));
    }
    check_rings(set, path)
}

/// The checks of [`check_surface`] that do not need a ring.
fn check_rings(set: &RingSet, path: &Path) -> Result<()> {
    let n = set.nodes_per_ring;
    if n < 3 {
        return Err(Error::bad_file(
            path,
            format!("{n} nodes per ring: a ring needs at least 3"),
        ));
    }
    for (r, line) in set.rings.iter().enumerate() {
        let bad = |what: String| Error::bad_file(path, format!("ring {r}: {what}"));
        if line.nodes.len() != n {
            return Err(bad(format!("{} nodes, expected {n}", line.nodes.len())));
        }
        if let Some(i) = line
            .nodes
            .iter()
            .position(|p| !p.iter().all(|x| x.is_finite()))
        {
            return Err(bad(format!("node {i} is not finite: {:?}", line.nodes[i])));
        }
        if !line.ring.center.iter().all(|x| x.is_finite()) {
            return Err(bad(format!("centre is not finite: {:?}", line.ring.center)));
        }
        for (name, value) in POINT_DATA {
            let v = value(&line.ring);
            if !v.is_finite() {
                return Err(bad(format!("{name} is not finite: {v}")));
            }
        }
    }
    Ok(())
}

/// The quads of the surface, as vertex indices (DESIGN §3): ring-major,
/// `(rings − 1) · n` of them.
fn quads(rings: usize, n: usize) -> impl Iterator<Item = [usize; 4]> {
    (1..rings).flat_map(move |r| {
        let (a, b) = ((r - 1) * n, r * n);
        (0..n).map(move |i| {
            let j = (i + 1) % n;
            [a + i, a + j, b + j, b + i]
        })
    })
}

/// Unit normal of a quad (Newell's: the cross product of its diagonals),
/// outward for DESIGN §3's vertex order; zero for a degenerate quad.
fn quad_normal(p: [DVec3; 4]) -> DVec3 {
    (p[2] - p[0]).cross(p[3] - p[1]).normalize_or_zero()
}

/// One ASCII VTK XML `DataArray` of `Float64`, `per_line` values a line.
fn data_array(
    w: &mut dyn Write,
    attrs: &str,
    components: usize,
    per_line: usize,
    values: impl Iterator<Item = f64>,
) -> io::Result<()> {
    let head = format!("type=\"Float64\"{attrs} NumberOfComponents=\"{components}\"");
    ascii_array(w, &head, per_line, values)
}

/// One ASCII VTK XML `DataArray` of `Int64`.
fn index_array(
    w: &mut dyn Write,
    name: &str,
    per_line: usize,
    values: impl Iterator<Item = usize>,
) -> io::Result<()> {
    ascii_array(
        w,
        &format!("type=\"Int64\" Name=\"{name}\""),
        per_line,
        values,
    )
}

/// An ASCII `DataArray` with the attributes `head`, `per_line` values a line.
fn ascii_array<T: std::fmt::Display>(
    w: &mut dyn Write,
    head: &str,
    per_line: usize,
    values: impl Iterator<Item = T>,
) -> io::Result<()> {
    writeln!(w, "        <DataArray {head} format=\"ascii\">")?;
    for (k, v) in values.enumerate() {
        if k > 0 && k % per_line == 0 {
            writeln!(w)?;
        }
        write!(w, " {v}")?;
    }
    writeln!(w)?;
    writeln!(w, "        </DataArray>")
}

/// The `PointData` of a VTK XML file: each of [`POINT_DATA`] per ring,
/// repeated on the `per_ring` points of the ring.
fn point_data(w: &mut dyn Write, set: &RingSet, per_ring: usize) -> io::Result<()> {
    writeln!(w, "      <PointData Scalars=\"area_mm2\">")?;
    let mut text = String::new(); // dynamic allocation: once per ring and array
    for (name, value) in POINT_DATA {
        writeln!(
            w,
            "        <DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"1\" format=\"ascii\">"
        )?;
        // one line per ring: its value, formatted once, on each of its points
        for l in &set.rings {
            text.clear();
            let _ = write!(text, " {}", value(&l.ring));
            for _ in 0..per_ring {
                w.write_all(text.as_bytes())?;
            }
            writeln!(w)?;
        }
        writeln!(w, "        </DataArray>")?;
    }
    writeln!(w, "      </PointData>")
}

fn xml_head(w: &mut dyn Write, kind: &str, set: &RingSet, closing: &str) -> io::Result<()> {
    writeln!(w, "<?xml version=\"1.0\"?>")?;
    writeln!(
        w,
        "<!-- lumenmesh quad surface: {} rings x {} nodes, mm; ring r, node i \
         is point r*N+i{closing}; normals outward -->",
        set.rings.len(),
        set.nodes_per_ring
    )?;
    writeln!(
        w,
        "<VTKFile type=\"{kind}\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">"
    )
}

/// Writes the quad surface as a VTK XML StructuredGrid (`.vts`).
///
/// The surface is a structured grid of dimensions (N+1) × rings × 1: `i`
/// runs around the ring and `j` along the tube. Point `(i, j)` is node
/// `i mod N` of ring `j`: the column `i = N` repeats node 0, so that the
/// grid's cells close the tube (the seam's points are there twice; merge
/// coincident points to get DESIGN §3's vertex numbering back). Cell
/// `(i, j)` is quad `(j,i) (j,i+1) (j+1,i+1) (j+1,i)`: the normals point
/// out. Point data: `area_mm2`, `equivalent_diameter_mm`, `arc_length_mm`
/// of each point's ring.
pub fn write_vts(set: &RingSet, path: &Path) -> Result<()> {
    check_surface(set, path)?;
    let n = set.nodes_per_ring;
    let extent = format!("0 {n} 0 {} 0 0", set.rings.len() - 1);
    write_atomic(path, |w| {
        xml_head(w, "StructuredGrid", set, " (i < N) and i = N repeats i = 0")?;
        writeln!(w, "  <StructuredGrid WholeExtent=\"{extent}\">")?;
        writeln!(w, "    <Piece Extent=\"{extent}\">")?;
        point_data(w, set, n + 1)?;
        writeln!(w, "      <Points>")?;
        data_array(
            w,
            "",
            3,
            3,
            set.rings
                .iter()
                .flat_map(|l| (0..=n).flat_map(move |i| l.nodes[i % n])),
        )?;
        writeln!(w, "      </Points>")?;
        writeln!(w, "    </Piece>")?;
        writeln!(w, "  </StructuredGrid>")?;
        writeln!(w, "</VTKFile>")
    })
}

/// Writes the quad surface as VTK XML PolyData (`.vtp`): the points and
/// quads of `mesh.vtk` (DESIGN §3), the point data of [`write_vts`], and
/// the unit outward normal of each quad as cell data `Normals`.
pub fn write_vtp(set: &RingSet, path: &Path) -> Result<()> {
    check_surface(set, path)?;
    let n = set.nodes_per_ring;
    let m = set.rings.len();
    let q = (m - 1) * n;
    write_atomic(path, |w| {
        xml_head(w, "PolyData", set, "")?;
        writeln!(w, "  <PolyData>")?;
        writeln!(
            w,
            "    <Piece NumberOfPoints=\"{}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" \
             NumberOfStrips=\"0\" NumberOfPolys=\"{q}\">",
            m * n
        )?;
        point_data(w, set, n)?;
        writeln!(w, "      <CellData Normals=\"Normals\">")?;
        data_array(
            w,
            " Name=\"Normals\"",
            3,
            3,
            quads(m, n).flat_map(|v| {
                let p = v.map(|k| set.node(k / n, k % n));
                quad_normal(p).to_array()
            }),
        )?;
        writeln!(w, "      </CellData>")?;
        writeln!(w, "      <Points>")?;
        data_array(
            w,
            "",
            3,
            3,
            set.rings
                .iter()
                .flat_map(|l| l.nodes.iter().flatten().copied()),
        )?;
        writeln!(w, "      </Points>")?;
        writeln!(w, "      <Polys>")?;
        index_array(w, "connectivity", 4, quads(m, n).flatten())?;
        index_array(w, "offsets", n, (1..=q).map(|k| 4 * k))?;
        writeln!(w, "      </Polys>")?;
        writeln!(w, "    </Piece>")?;
        writeln!(w, "  </PolyData>")?;
        writeln!(w, "</VTKFile>")
    })
}

/// Writes the quad surface as ASCII PLY (`.ply`): vertices `x y z` (double,
/// mm) in DESIGN §3's order, faces as lists of 4 vertex indices (0-based),
/// counter-clockwise seen from outside.
pub fn write_ply(set: &RingSet, path: &Path) -> Result<()> {
    check_surface(set, path)?;
    let n = set.nodes_per_ring;
    let m = set.rings.len();
    write_atomic(path, |w| {
        writeln!(w, "ply\nformat ascii 1.0")?;
        writeln!(
            w,
            "comment lumenmesh quad surface: {m} rings x {n} nodes, mm; vertex r*{n}+i is ring r, node i"
        )?;
        writeln!(
            w,
            "comment faces counter-clockwise seen from outside (normals outward)"
        )?;
        writeln!(w, "element vertex {}", m * n)?;
        writeln!(w, "property double x\nproperty double y\nproperty double z")?;
        writeln!(w, "element face {}", (m - 1) * n)?;
        writeln!(w, "property list uchar int vertex_indices\nend_header")?;
        for p in set.rings.iter().flat_map(|l| &l.nodes) {
            writeln!(w, "{} {} {}", p[0], p[1], p[2])?;
        }
        for [a, b, c, d] in quads(m, n) {
            writeln!(w, "4 {a} {b} {c} {d}")?;
        }
        Ok(())
    })
}

/// Writes the quad surface as Wavefront OBJ (`.obj`): a comment header,
/// `v x y z` (mm) in DESIGN §3's order, then `f` quads with 1-based
/// indices, counter-clockwise seen from outside.
pub fn write_obj(set: &RingSet, path: &Path) -> Result<()> {
    check_surface(set, path)?;
    let n = set.nodes_per_ring;
    let m = set.rings.len();
    write_atomic(path, |w| {
        writeln!(w, "# lumenmesh quad surface (Wavefront OBJ)")?;
        writeln!(w, "# {m} rings x {n} nodes per ring, mm")?;
        writeln!(
            w,
            "# vertex r*{n}+i+1 is ring r, node i; {} quads, counter-clockwise seen from outside",
            (m - 1) * n
        )?;
        writeln!(w, "o lumen")?;
        for p in set.rings.iter().flat_map(|l| &l.nodes) {
            writeln!(w, "v {} {} {}", p[0], p[1], p[2])?;
        }
        for [a, b, c, d] in quads(m, n) {
            writeln!(w, "f {} {} {} {}", a + 1, b + 1, c + 1, d + 1)?;
        }
        Ok(())
    })
}

/// The (unsigned) curvature of the centerline through `centers` at each of
/// them, 1/mm: the Menger curvature `2 |a × b| / (|a| |b| |a + b|)` of the
/// circle through the centre and the nearest centres at least
/// `half_base_mm` before and after it (along the polyline of the centres).
/// Exact on a circular arc whatever the spacing; a straight stretch gives
/// 0. `None` where the stencil does not fit — the ends, within
/// `half_base_mm` of the first or last centre — or is degenerate.
pub fn centerline_curvature_per_mm(centers: &[DVec3], half_base_mm: f64) -> Vec<Option<f64>> {
    let mut s = Vec::with_capacity(centers.len()); // dynamic allocation: once per export
    let mut acc = 0.0;
    for (k, c) in centers.iter().enumerate() {
        if k > 0 {
            acc += (*c - centers[k - 1]).length();
        }
        s.push(acc);
    }
    // a tolerance, so that rings exactly `half_base_mm` apart qualify
    let h = half_base_mm - 1e-9 * (1.0 + half_base_mm.abs());
    (0..centers.len())
        .map(|r| {
            let before = s[..r].partition_point(|&x| s[r] - x >= h);
            let a = before.checked_sub(1)?;
            let b = r + 1 + s[r + 1..].partition_point(|&x| x - s[r] < h);
            let c = *centers.get(b)?;
            let (u, v) = (centers[r] - centers[a], c - centers[r]);
            let den = u.length() * v.length() * (c - centers[a]).length();
            (den > 0.0).then(|| 2.0 * u.cross(v).length() / den)
        })
        .collect()
}

/// Writes the per-ring table (`.csv`): a header of [`CSV_COLUMNS`], then one
/// row per ring, numbers in full precision. `curvature_per_mm` is
/// [`centerline_curvature_per_mm`] over the ring centres with
/// [`CURVATURE_HALF_BASE_MM`], empty where it is not defined (within that
/// distance of either end); `cut_by_border` is 1 for a ring closed along
/// the image border (the part the image shows), else 0. No ring: the
/// header alone.
pub fn write_csv(set: &RingSet, path: &Path) -> Result<()> {
    if !set.rings.is_empty() {
        check_rings(set, path)?;
    }
    let centers: Vec<DVec3> = set
        .rings
        .iter()
        .map(|l| DVec3::from_array(l.ring.center))
        .collect();
    let curvature = centerline_curvature_per_mm(&centers, CURVATURE_HALF_BASE_MM);
    write_atomic(path, |w| {
        writeln!(w, "{}", CSV_COLUMNS.join(","))?;
        for (l, k) in set.rings.iter().zip(&curvature) {
            let r = &l.ring;
            let k = k.map_or(String::new(), |k| k.to_string());
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{},{},{k},{}",
                r.index,
                r.arc_length_mm,
                r.center[0],
                r.center[1],
                r.center[2],
                r.area_mm2,
                r.perimeter_mm,
                r.equivalent_diameter_mm,
                r.min_diameter_mm,
                r.max_diameter_mm,
                r.cut_by_border as u8
            )?;
        }
        Ok(())
    })
}

/// Ticks of an axis over `[lo, hi]`: a step of 1, 2 or 5 × 10^k giving
/// about `target` intervals, the ticks inside the range, and the decimals
/// their labels need.
fn ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, usize) {
    let raw = (hi - lo) / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|f| f * mag)
        .find(|&s| s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag);
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    ((first..=last).map(|k| k as f64 * step).collect(), decimals)
}

/// A value range to plot: `[0, a nice top]` for quantities that are ≥ 0,
/// the top at least a quarter above `max`: a strip free for the labels.
fn zero_based(max: f64) -> (f64, f64) {
    let top = if max > 0.0 { max * 1.25 } else { 1.0 };
    let (t, _) = ticks(0.0, top, 5);
    let step = t.get(1).copied().unwrap_or(top);
    (0.0, (top / step).ceil() * step)
}

/// One panel of the plot: a frame, the y ticks and grid lines, the curve.
struct Panel<'a> {
    top_px: f64,
    height_px: f64,
    y_range: (f64, f64),
    y_label: &'a str,
    color: &'a str,
}

/// Plot area and x scale shared by the two panels.
struct Frame {
    left_px: f64,
    width_px: f64,
    x_range: (f64, f64),
}

impl Frame {
    fn x(&self, s: f64) -> f64 {
        let (a, b) = self.x_range;
        self.left_px + (s - a) / (b - a) * self.width_px
    }
}

impl Panel<'_> {
    fn y(&self, v: f64) -> f64 {
        let (a, b) = self.y_range;
        self.top_px + self.height_px - (v - a) / (b - a) * self.height_px
    }

    /// Frame, grid, ticks, y label and the curve through `points`
    /// (`(arc length, value, cut by border)`), broken at `breaks`.
    fn draw(&self, svg: &mut String, f: &Frame, points: &[(f64, f64, bool)], breaks: &[bool]) {
        let (x0, x1) = (f.left_px, f.left_px + f.width_px);
        let (y0, y1) = (self.top_px, self.top_px + self.height_px);
        let (yt, yd) = ticks(self.y_range.0, self.y_range.1, 5);
        for v in yt {
            let y = self.y(v);
            let _ = writeln!(
                svg,
                "<line x1=\"{x0:.1}\" y1=\"{y:.1}\" x2=\"{x1:.1}\" y2=\"{y:.1}\" stroke=\"#ddd\"/>\
                 <line x1=\"{:.1}\" y1=\"{y:.1}\" x2=\"{x0:.1}\" y2=\"{y:.1}\" stroke=\"#000\"/>\
                 <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{v:.yd$}</text>",
                x0 - 5.0,
                x0 - 8.0,
                y + 4.0
            );
        }
        let (xt, _) = ticks(f.x_range.0, f.x_range.1, 8);
        for s in xt {
            let x = f.x(s);
            let _ = writeln!(
                svg,
                "<line x1=\"{x:.1}\" y1=\"{y0:.1}\" x2=\"{x:.1}\" y2=\"{y1:.1}\" stroke=\"#eee\"/>\
                 <line x1=\"{x:.1}\" y1=\"{y1:.1}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#000\"/>",
                y1 + 5.0
            );
        }
        let _ = writeln!(
            svg,
            "<rect x=\"{x0:.1}\" y=\"{y0:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"#000\"/>",
            f.width_px, self.height_px
        );
        let (cx, cy) = (x0 - 58.0, 0.5 * (y0 + y1));
        let _ = writeln!(
            svg,
            "<text x=\"{cx:.1}\" y=\"{cy:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 {cx:.1} {cy:.1})\">{}</text>",
            self.y_label
        );
        // the curve, one polyline per stretch between gaps
        let mut d = String::new();
        for (k, &(s, v, _)) in points.iter().enumerate() {
            let cmd = if k == 0 || breaks[k] { 'M' } else { 'L' };
            let _ = write!(d, "{cmd}{:.2},{:.2} ", f.x(s), self.y(v));
        }
        let _ = writeln!(
            svg,
            "<path d=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.6\"/>",
            d.trim_end(),
            self.color
        );
        for &(s, v, cut) in points {
            let _ = writeln!(
                svg,
                "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"{}\" fill=\"{}\" stroke=\"{}\"/>",
                f.x(s),
                self.y(v),
                if cut { 3.0 } else { 1.6 },
                if cut { "#fff" } else { self.color },
                if cut { "#888" } else { self.color },
            );
        }
    }
}

/// Writes the area profile along the lumen as an SVG picture (`.svg`): two
/// panels over a shared axis of arc length (mm), the cross-section area
/// (mm²) above and the equivalent diameter (mm) below, one marker per ring
/// (rings cut by the image border hollow and grey: their area is the part
/// the image shows), the curve broken across gaps (a step over 2.5 times
/// the median ring spacing: where the lumen was lost), shaded grey. The narrowest ring — the first of least area,
/// report.json's `minimum_area` — is marked in both panels and labelled
/// with its area, diameter, arc length and index.
pub fn write_plot(set: &RingSet, path: &Path) -> Result<()> {
    if set.rings.is_empty() {
        return Err(Error::bad_file(path, "no rings to plot"));
    }
    check_rings(set, path)?;
    let rings: Vec<&RingEntry> = set.rings.iter().map(|l| &l.ring).collect();
    let min = rings.iter().enumerate().fold(
        0,
        |m, (k, r)| if r.area_mm2 < rings[m].area_mm2 { k } else { m },
    );
    let mut steps: Vec<f64> = rings
        .windows(2)
        .map(|w| (w[1].arc_length_mm - w[0].arc_length_mm).abs())
        .collect();
    steps.sort_by(f64::total_cmp);
    let median = steps.get(steps.len() / 2).copied().unwrap_or(0.0);
    let breaks: Vec<bool> = std::iter::once(false)
        .chain(rings.windows(2).map(|w| {
            median > 0.0 && (w[1].arc_length_mm - w[0].arc_length_mm).abs() > 2.5 * median
        }))
        .collect();

    let s_lo = rings
        .iter()
        .map(|r| r.arc_length_mm)
        .fold(f64::MAX, f64::min);
    let s_hi = rings
        .iter()
        .map(|r| r.arc_length_mm)
        .fold(f64::MIN, f64::max);
    let x_range = if s_hi - s_lo > 1e-9 {
        (s_lo, s_hi)
    } else {
        (s_lo - 1.0, s_hi + 1.0)
    };
    let (width, height) = (960.0, 700.0);
    let frame = Frame {
        left_px: 90.0,
        width_px: 830.0,
        x_range,
    };
    let area = Panel {
        top_px: 80.0,
        height_px: 250.0,
        y_range: zero_based(rings.iter().map(|r| r.area_mm2).fold(0.0, f64::max)),
        y_label: "area (mm²)",
        color: "#1f5fa8",
    };
    let diameter = Panel {
        top_px: 370.0,
        height_px: 250.0,
        y_range: zero_based(
            rings
                .iter()
                .map(|r| r.equivalent_diameter_mm)
                .fold(0.0, f64::max),
        ),
        y_label: "equivalent diameter (mm)",
        color: "#2a8a3e",
    };

    let mut svg = String::new(); // dynamic allocation: one picture per export
    let _ = writeln!(
        svg,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" \
         viewBox=\"0 0 {width} {height}\" font-family=\"sans-serif\" font-size=\"12\">"
    );
    let _ = writeln!(
        svg,
        "<rect width=\"100%\" height=\"100%\" fill=\"#fff\"/>\n\
         <text x=\"{}\" y=\"32\" text-anchor=\"middle\" font-size=\"18\" font-weight=\"bold\">\
         Lumen area profile along the centerline</text>\n\
         <text x=\"{}\" y=\"54\" text-anchor=\"middle\" fill=\"#555\">{} rings, {} nodes per ring</text>",
        width / 2.0,
        width / 2.0,
        rings.len(),
        set.nodes_per_ring
    );
    // gaps first, behind the curves: a grey band in both panels
    for (k, _) in breaks.iter().enumerate().filter(|(_, b)| **b) {
        let (xa, xb) = (
            frame.x(rings[k - 1].arc_length_mm),
            frame.x(rings[k].arc_length_mm),
        );
        let (xa, xb) = (xa.min(xb), xa.max(xb));
        for panel in [&area, &diameter] {
            let _ = writeln!(
                svg,
                "<rect x=\"{xa:.2}\" y=\"{:.1}\" width=\"{:.2}\" height=\"{:.1}\" fill=\"#eee\"/>",
                panel.top_px,
                xb - xa,
                panel.height_px
            );
        }
        let _ = writeln!(
            svg,
            "<text x=\"{:.2}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"#777\">gap</text>",
            0.5 * (xa + xb),
            area.top_px + area.height_px - 8.0
        );
    }
    let pick = |f: RingValue| -> Vec<(f64, f64, bool)> {
        rings
            .iter()
            .map(|r| (r.arc_length_mm, f(r), r.cut_by_border))
            .collect()
    };
    area.draw(&mut svg, &frame, &pick(|r| r.area_mm2), &breaks);
    diameter.draw(
        &mut svg,
        &frame,
        &pick(|r| r.equivalent_diameter_mm),
        &breaks,
    );

    // x tick labels and title, under the lower panel
    let y_axis = diameter.top_px + diameter.height_px;
    let (xt, xd) = ticks(x_range.0, x_range.1, 8);
    for s in xt {
        let _ = writeln!(
            svg,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{s:.xd$}</text>",
            frame.x(s),
            y_axis + 20.0
        );
    }
    let _ = writeln!(
        svg,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">arc length along the centerline (mm)</text>",
        frame.left_px + 0.5 * frame.width_px,
        y_axis + 44.0
    );

    // the narrowest ring
    let m = rings[min];
    let xm = frame.x(m.arc_length_mm);
    let _ = writeln!(
        svg,
        "<line x1=\"{xm:.2}\" y1=\"{:.1}\" x2=\"{xm:.2}\" y2=\"{y_axis:.1}\" stroke=\"#c0392b\" stroke-dasharray=\"5 4\"/>",
        area.top_px
    );
    let anchor_right = xm < frame.left_px + 0.6 * frame.width_px;
    let (dx, anchor) = if anchor_right {
        (10.0, "start")
    } else {
        (-10.0, "end")
    };
    for (panel, v, label) in [
        (
            &area,
            m.area_mm2,
            format!(
                "minimum area {:.2} mm² at {:.1} mm (ring {})",
                m.area_mm2, m.arc_length_mm, m.index
            ),
        ),
        (
            &diameter,
            m.equivalent_diameter_mm,
            format!("equivalent diameter {:.2} mm", m.equivalent_diameter_mm),
        ),
    ] {
        let y = panel.y(v);
        // in the free strip at the top, beside the dashed line
        let ty = panel.top_px + 18.0;
        let _ = writeln!(
            svg,
            "<circle cx=\"{xm:.2}\" cy=\"{y:.2}\" r=\"5\" fill=\"none\" stroke=\"#c0392b\" stroke-width=\"2\"/>\n\
             <text x=\"{:.1}\" y=\"{ty:.1}\" text-anchor=\"{anchor}\" fill=\"#c0392b\" font-weight=\"bold\" \
             stroke=\"#fff\" stroke-width=\"4\" paint-order=\"stroke\">{label}</text>",
            xm + dx
        );
    }
    if rings.iter().any(|r| r.cut_by_border) {
        let _ = writeln!(
            svg,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"#fff\" stroke=\"#888\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" fill=\"#555\">cut by the image border (area of the part shown)</text>",
            frame.left_px + 8.0,
            height - 16.0,
            frame.left_px + 16.0,
            height - 12.0
        );
    }
    svg.push_str("</svg>\n");
    write_atomic(path, |w| w.write_all(svg.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ringlog::RingLine;
    use std::f64::consts::{PI, TAU};

    const R_MM: f64 = 3.0;

    /// A ring of `n` nodes of radius `R_MM` about `center` in the plane of
    /// (`e1`, `e2`), counter-clockwise about `e1 × e2` (the tangent).
    fn ring(index: usize, center: DVec3, e1: DVec3, e2: DVec3, n: usize, s: f64) -> RingLine {
        let nodes = (0..n)
            .map(|i| {
                let a = TAU * i as f64 / n as f64;
                (center + R_MM * (a.cos() * e1 + a.sin() * e2)).to_array()
            })
            .collect();
        let area = 28.0 + 0.125 * index as f64 + if index == 3 { -5.5 } else { 0.0 };
        RingLine {
            ring: RingEntry {
                index,
                center: center.to_array(),
                normal: e1.cross(e2).to_array(),
                area_mm2: area,
                perimeter_mm: 18.8 + 0.1 / 3.0,
                equivalent_diameter_mm: (4.0 * area / PI).sqrt(),
                min_diameter_mm: 5.9,
                max_diameter_mm: 6.1,
                arc_length_mm: s,
                finalized_by_slice: index + 10,
                emitted_ms: index as f64,
                cut_by_border: index == 1,
            },
            nodes,
        }
    }

    /// A straight cylinder along +z: `m` rings 1 mm apart, `n` nodes.
    fn cylinder(m: usize, n: usize) -> RingSet {
        RingSet {
            nodes_per_ring: n,
            rings: (0..m)
                .map(|r| {
                    let z = r as f64;
                    ring(r, DVec3::new(1.5, -2.0, z), DVec3::X, DVec3::Y, n, z)
                })
                .collect(),
        }
    }

    fn read(path: &Path) -> String {
        std::fs::read_to_string(path).unwrap()
    }

    /// Signed volume of faces (fan-triangulated) plus fans from each end
    /// ring's centre that close the tube: > 0 iff the normals point out.
    fn capped_volume(points: &[DVec3], faces: &[Vec<usize>], set: &RingSet) -> f64 {
        let n = set.nodes_per_ring;
        let m = set.rings.len();
        let tet = |a: DVec3, b: DVec3, c: DVec3| a.dot(b.cross(c)) / 6.0;
        let mut v = 0.0;
        for f in faces {
            for k in 1..f.len() - 1 {
                v += tet(points[f[0]], points[f[k]], points[f[k + 1]]);
            }
        }
        let (c0, c1) = (
            DVec3::from_array(set.rings[0].ring.center),
            DVec3::from_array(set.rings[m - 1].ring.center),
        );
        for i in 0..n {
            let j = (i + 1) % n;
            v += tet(c0, points[j], points[i]);
            v += tet(c1, points[(m - 1) * n + i], points[(m - 1) * n + j]);
        }
        v
    }

    #[test]
    fn ply_and_obj_hold_every_vertex_and_outward_quad() {
        let (m, n) = (6, 8);
        let set = cylinder(m, n);
        let dir = tempfile::tempdir().unwrap();
        let ply = dir.path().join("mesh.ply");
        let obj = dir.path().join("mesh.obj");
        write_ply(&set, &ply).unwrap();
        write_obj(&set, &obj).unwrap();
        // the exact volume of the prism on a regular n-gon
        let prism = 0.5 * n as f64 * R_MM * R_MM * (TAU / n as f64).sin() * (m - 1) as f64;

        let text = read(&ply);
        let (head, body) = text.split_once("end_header\n").unwrap();
        assert!(head.starts_with("ply\nformat ascii 1.0\n"));
        assert!(head.contains(&format!("element vertex {}\n", m * n)));
        assert!(head.contains(&format!("element face {}\n", (m - 1) * n)));
        let lines: Vec<&str> = body.lines().collect();
        assert_eq!(lines.len(), m * n + (m - 1) * n);
        let points: Vec<DVec3> = lines[..m * n]
            .iter()
            .map(|l| {
                let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
                DVec3::new(v[0], v[1], v[2])
            })
            .collect();
        for (k, p) in points.iter().enumerate() {
            assert_eq!(*p, set.node(k / n, k % n), "vertex {k} exact");
        }
        let faces: Vec<Vec<usize>> = lines[m * n..]
            .iter()
            .map(|l| {
                let v: Vec<usize> = l.split(' ').map(|x| x.parse().unwrap()).collect();
                assert_eq!(v[0], 4, "quads");
                v[1..].to_vec()
            })
            .collect();
        assert_eq!(faces[0], [0, 1, n + 1, n]);
        assert_eq!(faces[n - 1], [n - 1, 0, n, 2 * n - 1], "the seam closes");
        let v = capped_volume(&points, &faces, &set);
        assert!((v - prism).abs() < 1e-9 * prism, "volume {v} vs {prism}");

        let text = read(&obj);
        assert!(text.starts_with("# lumenmesh"));
        let vs: Vec<&str> = text.lines().filter(|l| l.starts_with("v ")).collect();
        let fs: Vec<Vec<usize>> = text
            .lines()
            .filter_map(|l| l.strip_prefix("f "))
            .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
            .collect();
        assert_eq!(vs.len(), m * n);
        assert_eq!(fs.len(), (m - 1) * n);
        assert!(fs.iter().all(|f| f.len() == 4));
        assert_eq!(fs.iter().flatten().min(), Some(&1), "1-based");
        assert_eq!(fs.iter().flatten().max(), Some(&(m * n)));
        let zero_based: Vec<Vec<usize>> = fs
            .iter()
            .map(|f| f.iter().map(|k| k - 1).collect())
            .collect();
        assert_eq!(zero_based, faces, "OBJ faces = PLY faces");
    }

    /// The numbers of a VTK XML `DataArray` whose opening tag contains `tag`.
    fn xml_array(text: &str, tag: &str) -> Vec<f64> {
        let at = text.find(tag).unwrap_or_else(|| panic!("no {tag}"));
        let start = at + text[at..].find('>').unwrap() + 1;
        let end = start + text[start..].find("</DataArray>").unwrap();
        text[start..end]
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect()
    }

    #[test]
    fn vts_is_an_n_plus_one_by_rings_grid_closed_by_its_last_column() {
        let (m, n) = (5, 7);
        let set = cylinder(m, n);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.vts");
        write_vts(&set, &path).unwrap();
        let text = read(&path);
        assert!(text.contains(&format!("WholeExtent=\"0 {n} 0 {} 0 0\"", m - 1)));
        let pts = xml_array(&text, "NumberOfComponents=\"3\"");
        assert_eq!(pts.len(), 3 * (n + 1) * m);
        for j in 0..m {
            for i in 0..=n {
                let k = 3 * (j * (n + 1) + i);
                assert_eq!(pts[k..k + 3], set.rings[j].nodes[i % n], "point ({i}, {j})");
            }
        }
        for (name, value) in POINT_DATA {
            let a = xml_array(&text, &format!("Name=\"{name}\""));
            assert_eq!(a.len(), (n + 1) * m, "{name}");
            for (k, v) in a.iter().enumerate() {
                assert_eq!(*v, value(&set.rings[k / (n + 1)].ring), "{name}[{k}]");
            }
        }
        assert!(text.trim_end().ends_with("</VTKFile>"));
    }

    #[test]
    fn vtp_has_the_mesh_topology_and_outward_cell_normals() {
        let (m, n) = (4, 9);
        let set = cylinder(m, n);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.vtp");
        write_vtp(&set, &path).unwrap();
        let text = read(&path);
        let q = (m - 1) * n;
        assert!(text.contains(&format!(
            "NumberOfPoints=\"{}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{q}\"",
            m * n
        )));
        let conn = xml_array(&text, "Name=\"connectivity\"");
        let offsets = xml_array(&text, "Name=\"offsets\"");
        assert_eq!(conn.len(), 4 * q);
        assert_eq!(offsets.len(), q);
        assert_eq!(offsets.last(), Some(&(4.0 * q as f64)));
        let want: Vec<f64> = quads(m, n).flatten().map(|k| k as f64).collect();
        assert_eq!(conn, want);
        let normals = xml_array(&text, "Name=\"Normals\"");
        assert_eq!(normals.len(), 3 * q);
        for (c, nrm) in normals.chunks(3).enumerate() {
            let nrm = DVec3::from_slice(nrm);
            // the quad's middle, radially from the axis
            let i = c % n;
            let a = TAU * (i as f64 + 0.5) / n as f64;
            let radial = DVec3::new(a.cos(), a.sin(), 0.0);
            assert!(nrm.dot(radial) > 1.0 - 1e-12, "cell {c}: {nrm}");
        }
        for (name, _) in POINT_DATA {
            assert_eq!(
                xml_array(&text, &format!("Name=\"{name}\"")).len(),
                m * n,
                "{name}"
            );
        }
    }

    #[test]
    fn csv_has_one_row_per_ring_in_full_precision() {
        let (m, n) = (14, 6);
        let set = cylinder(m, n);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rings.csv");
        write_csv(&set, &path).unwrap();
        let text = read(&path);
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(head, CSV_COLUMNS);
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), m);
        let col = |name: &str| CSV_COLUMNS.iter().position(|c| *c == name).unwrap();
        for (r, row) in rows.iter().enumerate() {
            let e = &set.rings[r].ring;
            assert_eq!(row.len(), CSV_COLUMNS.len());
            assert_eq!(row[col("index")], r.to_string());
            let area: f64 = row[col("area_mm2")].parse().unwrap();
            assert_eq!(area, e.area_mm2, "area read back exactly");
            let p: f64 = row[col("perimeter_mm")].parse().unwrap();
            assert_eq!(p, e.perimeter_mm, "a value with no short decimal, exact");
            let cz: f64 = row[col("center_z_mm")].parse().unwrap();
            assert_eq!(cz, e.center[2]);
            assert_eq!(row[col("cut_by_border")], if r == 1 { "1" } else { "0" });
            // a straight centerline: 0 inside, empty within 5 mm of the ends
            let k = row[col("curvature_per_mm")];
            if r < 5 || r + 5 >= m {
                assert_eq!(k, "", "ring {r}");
            } else {
                assert_eq!(k.parse::<f64>().unwrap(), 0.0, "ring {r}");
            }
        }
        // no ring: the header alone
        let empty = RingSet {
            nodes_per_ring: n,
            rings: Vec::new(),
        };
        write_csv(&empty, &path).unwrap();
        assert_eq!(read(&path), format!("{}\n", CSV_COLUMNS.join(",")));
    }

    #[test]
    fn curvature_of_a_circular_arc_is_one_over_its_radius() {
        let bend_mm = 20.0;
        // centres 0.8 mm apart along the arc, then unevenly spaced
        let arc: Vec<DVec3> = (0..60)
            .map(|k| {
                let t = 0.8 * k as f64 / bend_mm + 0.01 * (k as f64 * 1.7).sin();
                DVec3::new(bend_mm * t.cos(), 2.0, bend_mm * t.sin())
            })
            .collect();
        let k = centerline_curvature_per_mm(&arc, CURVATURE_HALF_BASE_MM);
        let defined: Vec<f64> = k.iter().flatten().copied().collect();
        assert!(defined.len() > 40);
        for v in &defined {
            assert!((v - 1.0 / bend_mm).abs() < 1e-9, "{v}");
        }
        assert!(k[0].is_none() && k[59].is_none(), "ends undefined");
        // neighbours only (a half base below the spacing): also exact
        let k1 = centerline_curvature_per_mm(&arc, 0.1);
        assert!(k1[0].is_none() && k1[59].is_none());
        assert!(
            k1[1..59]
                .iter()
                .all(|v| (v.unwrap() - 1.0 / bend_mm).abs() < 1e-9)
        );
        // the CSV: the bend of a tube of rings along the arc
        let n = 8;
        let set = RingSet {
            nodes_per_ring: n,
            rings: arc
                .iter()
                .enumerate()
                .map(|(r, c)| {
                    let t = c.z.atan2(c.x);
                    let tangent = DVec3::new(-t.sin(), 0.0, t.cos());
                    ring(r, *c, DVec3::Y.cross(tangent), DVec3::Y, n, r as f64)
                })
                .collect(),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rings.csv");
        write_csv(&set, &path).unwrap();
        let kc = CSV_COLUMNS
            .iter()
            .position(|c| *c == "curvature_per_mm")
            .unwrap();
        let got: Vec<f64> = read(&path)
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').nth(kc).unwrap().parse().ok())
            .collect();
        assert_eq!(got.len(), defined.len());
        assert!(got.iter().all(|v| (v - 1.0 / bend_mm).abs() < 1e-9));
    }

    #[test]
    fn plot_marks_and_labels_the_narrowest_ring() {
        let set = cylinder(12, 6);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("area_profile.svg");
        write_plot(&set, &path).unwrap();
        let svg = read(&path);
        assert!(svg.starts_with("<?xml") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<svg").count(), 1);
        assert_eq!(svg.matches("<text").count(), svg.matches("</text>").count());
        // ring 3 is the narrowest (see `ring`)
        let a3 = set.rings[3].ring.area_mm2;
        assert!(svg.contains(&format!("minimum area {a3:.2} mm² at 3.0 mm (ring 3)")));
        assert!(svg.contains("area (mm²)") && svg.contains("equivalent diameter (mm)"));
        assert!(svg.contains("arc length along the centerline (mm)"));
        assert!(svg.contains("cut by the image border"), "ring 1 is cut");
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        assert!(!svg.contains(">gap</text>"));
        // a gap of 6 mm after ring 5: the curves break there, shaded
        let mut gap = cylinder(12, 6);
        for l in &mut gap.rings[6..] {
            l.ring.arc_length_mm += 6.0;
        }
        write_plot(&gap, &path).unwrap();
        let svg = read(&path);
        assert_eq!(svg.matches(">gap</text>").count(), 1);
        let curves: Vec<&str> = svg
            .lines()
            .filter(|l| l.starts_with("<path d=\"M"))
            .collect();
        assert_eq!(curves.len(), 2);
        assert!(
            curves.iter().all(|c| c.matches('M').count() == 2),
            "{curves:?}"
        );
        // one ring: still a picture
        let one = cylinder(1, 6);
        write_plot(&one, &path).unwrap();
        assert!(read(&path).contains("(ring 0)"));
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let (t, d) = ticks(0.0, 47.3, 5);
        assert_eq!(t, [0.0, 10.0, 20.0, 30.0, 40.0]);
        assert_eq!(d, 0);
        let (t, d) = ticks(0.0, 0.9, 5);
        assert_eq!(t.len(), 5);
        assert_eq!(d, 1);
        assert_eq!(zero_based(28.4), (0.0, 40.0));
        assert_eq!(zero_based(5.2), (0.0, 8.0));
    }

    #[test]
    fn bad_sets_are_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.vtp");
        let empty = RingSet {
            nodes_per_ring: 6,
            rings: Vec::new(),
        };
        for write in [write_vts, write_vtp, write_ply, write_obj, write_plot] {
            let e = write(&empty, &path).unwrap_err().to_string();
            assert!(e.contains("mesh.vtp") && e.contains("no rings"), "{e}");
        }
        let mut set = cylinder(3, 6);
        set.rings[1].nodes.pop();
        let e = write_vtp(&set, &path).unwrap_err().to_string();
        assert!(e.contains("mesh.vtp") && e.contains("ring 1: 5 nodes, expected 6"));
        let mut set = cylinder(3, 6);
        set.rings[2].nodes[4][1] = f64::NAN;
        let e = write_ply(&set, &path).unwrap_err().to_string();
        assert!(e.contains("ring 2: node 4 is not finite"), "{e}");
        let mut set = cylinder(3, 6);
        set.rings[0].ring.area_mm2 = f64::INFINITY;
        let e = write_csv(&set, &path).unwrap_err().to_string();
        assert!(e.contains("ring 0: area_mm2 is not finite"), "{e}");
        assert!(!path.exists(), "nothing written");
        // a single ring: its points, no face
        write_vtp(&cylinder(1, 6), &path).unwrap();
        assert!(read(&path).contains("NumberOfPolys=\"0\""));
    }
}
