//! The CFD exports of the hexahedral O-grid mesh ([`crate::mesh::hex`]):
//!
//! - `openfoam`: a case folder whose `constant/polyMesh` holds the mesh in
//!   **metres** (OpenFOAM ASCII: internal faces in upper-triangular order,
//!   then the patches `inlet`, `outlet`, `wall`), with the `system` files
//!   `checkMesh -case DIR` needs;
//! - `plot3d`: a whole multi-block ASCII Plot3D grid, one block per O-grid
//!   block, mm, as `plot3dToFoam -noBlank` reads it;
//! - `vtu`: VTK XML UnstructuredGrid (ASCII), hexahedra (type 12), mm, with
//!   the wall distance and wall layer per point and the block per cell.
//!
//! Every file is written atomically (`*.tmp`, then rename).

use std::io::{self, Write};
use std::path::Path;

use glam::DVec3;

use crate::core::error::{Error, Result};
use crate::core::files::write_atomic;
use crate::mesh::hex::{HexMesh, PatchKind};

/// Metres per millimetre: OpenFOAM's meshes are in SI units.
const M_PER_MM: f64 = 1e-3;

fn foam_header(
    w: &mut dyn Write,
    class: &str,
    location: &str,
    object: &str,
    note: Option<&str>,
) -> io::Result<()> {
    writeln!(
        w,
        "/*--------------------------------*- C++ -*----------------------------------*\\"
    )?;
    writeln!(
        w,
        "  lumenmesh {}: hexahedral O-grid of the lumen",
        env!("CARGO_PKG_VERSION")
    )?;
    writeln!(
        w,
        "\\*---------------------------------------------------------------------------*/"
    )?;
    writeln!(w, "FoamFile\n{{")?;
    writeln!(w, "    version     2.0;")?;
    writeln!(w, "    format      ascii;")?;
    writeln!(w, "    class       {class};")?;
    if let Some(n) = note {
        writeln!(w, "    note        \"{n}\";")?;
    }
    writeln!(w, "    location    \"{location}\";")?;
    writeln!(w, "    object      {object};")?;
    writeln!(w, "}}")?;
    writeln!(
        w,
        "// * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * //\n"
    )
}

fn foam_footer(w: &mut dyn Write) -> io::Result<()> {
    writeln!(
        w,
        "\n// ************************************************************************* //"
    )
}

fn write_labels(
    path: &Path,
    object: &str,
    note: &str,
    labels: impl ExactSizeIterator<Item = u32>,
) -> Result<()> {
    write_atomic(path, |w| {
        foam_header(w, "labelList", "constant/polyMesh", object, Some(note))?;
        writeln!(w, "{}\n(", labels.len())?;
        for l in labels {
            writeln!(w, "{l}")?;
        }
        writeln!(w, ")")?;
        foam_footer(w)
    })
}

fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Writes an OpenFOAM case folder: `DIR/constant/polyMesh/{points, faces,
/// owner, neighbour, boundary}` (points in metres) and minimal
/// `DIR/system/{controlDict, fvSchemes, fvSolution}`, so that
/// `checkMesh -case DIR` runs as it is.
///
/// Faces: internal ones first, ordered by owner then neighbour, each
/// oriented from its owner (the lower cell) to its neighbour; then the
/// boundary faces patch by patch (`inlet`, `outlet`, `wall`), oriented out
/// of the domain. Errors: I/O, naming the file.
pub fn write_openfoam(hex: &HexMesh, dir: &Path) -> Result<()> {
    let _span = tracing::info_span!("write_openfoam").entered();
    let mesh_dir = dir.join("constant").join("polyMesh");
    let system = dir.join("system");
    create_dir(&mesh_dir)?;
    create_dir(&system)?;
    let internal: Vec<_> = hex.internal_faces().collect(); // dynamic allocation: once per export
    let n_boundary: usize = hex.patches().iter().map(|p| p.faces.len()).sum();
    let n_faces = internal.len() + n_boundary;
    let note = format!(
        "nPoints:{}  nCells:{}  nFaces:{}  nInternalFaces:{}",
        hex.points.len(),
        hex.cells.len(),
        n_faces,
        internal.len()
    );
    write_atomic(&mesh_dir.join("points"), |w| {
        foam_header(w, "vectorField", "constant/polyMesh", "points", None)?;
        writeln!(w, "{}\n(", hex.points.len())?;
        for p in &hex.points {
            let m = *p * M_PER_MM;
            writeln!(w, "({:e} {:e} {:e})", m.x, m.y, m.z)?;
        }
        writeln!(w, ")")?;
        foam_footer(w)
    })?;
    write_atomic(&mesh_dir.join("faces"), |w| {
        foam_header(w, "faceList", "constant/polyMesh", "faces", None)?;
        writeln!(w, "{n_faces}\n(")?;
        let boundary = hex.patches().into_iter().flat_map(|p| p.faces.iter());
        for f in internal.iter().map(|f| &f.vertices).chain(boundary) {
            writeln!(w, "4({} {} {} {})", f[0], f[1], f[2], f[3])?;
        }
        writeln!(w, ")")?;
        foam_footer(w)
    })?;
    let owners: Vec<u32> = internal
        .iter()
        .map(|f| f.owner)
        .chain(
            hex.patches()
                .into_iter()
                .flat_map(|p| p.cells.iter().copied()),
        )
        .collect();
    write_labels(&mesh_dir.join("owner"), "owner", &note, owners.into_iter())?;
    write_labels(
        &mesh_dir.join("neighbour"),
        "neighbour",
        &note,
        internal.iter().map(|f| f.neighbour),
    )?;
    write_atomic(&mesh_dir.join("boundary"), |w| {
        foam_header(w, "polyBoundaryMesh", "constant/polyMesh", "boundary", None)?;
        let patches = hex.patches();
        writeln!(w, "{}\n(", patches.len())?;
        let mut start = internal.len();
        for p in patches {
            writeln!(w, "    {}\n    {{", p.name)?;
            match p.kind {
                PatchKind::Patch => writeln!(w, "        type            patch;")?,
                PatchKind::Wall => {
                    writeln!(w, "        type            wall;")?;
                    writeln!(w, "        inGroups        List<word> 1(wall);")?;
                }
            }
            writeln!(w, "        nFaces          {};", p.faces.len())?;
            writeln!(w, "        startFace       {start};")?;
            writeln!(w, "    }}")?;
            start += p.faces.len();
        }
        writeln!(w, ")")?;
        foam_footer(w)
    })?;
    let dict = |object: &str, body: &str| -> Result<()> {
        write_atomic(&system.join(object), |w| {
            foam_header(w, "dictionary", "system", object, None)?;
            w.write_all(body.as_bytes())?;
            foam_footer(w)
        })
    };
    dict("controlDict", CONTROL_DICT)?;
    dict("fvSchemes", FV_SCHEMES)?;
    dict("fvSolution", FV_SOLUTION)
}

const CONTROL_DICT: &str = "application     simpleFoam;
startFrom       startTime;
startTime       0;
stopAt          endTime;
endTime         1000;
deltaT          1;
writeControl    timeStep;
writeInterval   100;
purgeWrite      0;
writeFormat     ascii;
writePrecision  8;
writeCompression off;
timeFormat      general;
timePrecision   6;
runTimeModifiable true;
";

const FV_SCHEMES: &str = "ddtSchemes
{
    default         steadyState;
}
gradSchemes
{
    default         Gauss linear;
}
divSchemes
{
    default         none;
    div(phi,U)      bounded Gauss linearUpwind grad(U);
    div((nuEff*dev2(T(grad(U))))) Gauss linear;
}
laplacianSchemes
{
    default         Gauss linear corrected;
}
interpolationSchemes
{
    default         linear;
}
snGradSchemes
{
    default         corrected;
}
wallDist
{
    method          meshWave;
}
";

const FV_SOLUTION: &str = "solvers
{
    p
    {
        solver          GAMG;
        smoother        GaussSeidel;
        tolerance       1e-7;
        relTol          0.05;
    }
    U
    {
        solver          smoothSolver;
        smoother        symGaussSeidel;
        tolerance       1e-8;
        relTol          0.1;
    }
}
SIMPLE
{
    nNonOrthogonalCorrectors 0;
    consistent      yes;
}
relaxationFactors
{
    equations
    {
        U               0.9;
    }
}
";

/// Writes the mesh as a whole multi-block ASCII Plot3D grid (mm): the
/// number of blocks, each block's point counts `ni nj nk` (ξ along the
/// tube, η around, ζ across), then per block all x, all y, all z with ξ
/// fastest, at full precision (17 significant digits). No blanking, so
/// `plot3dToFoam -noBlank` reads it (with `-scale 0.001` for metres).
/// Points shared by two blocks are written from the same value, so that
/// converters merging coincident points merge them exactly.
pub fn write_plot3d(hex: &HexMesh, path: &Path) -> Result<()> {
    let _span = tracing::info_span!("write_plot3d").entered();
    write_atomic(path, |w| {
        writeln!(w, "{}", hex.blocks.len())?;
        for b in &hex.blocks {
            writeln!(w, "{} {} {}", b.dims[0], b.dims[1], b.dims[2])?;
        }
        for b in &hex.blocks {
            for axis in 0..3 {
                for (k, &v) in b.points.iter().enumerate() {
                    let x = hex.points[v as usize][axis];
                    let sep = if k % 4 == 3 || k + 1 == b.points.len() {
                        "\n"
                    } else {
                        " "
                    };
                    write!(w, "{x:.16e}{sep}")?;
                }
            }
        }
        Ok(())
    })
}

/// Distance from every point to its own ring's wall polygon, mm.
pub fn wall_distance_mm(hex: &HexMesh) -> Vec<f64> {
    let (n, p2) = (hex.nodes_per_ring, hex.points_per_section);
    let mut out = Vec::with_capacity(hex.points.len());
    for r in 0..hex.rings {
        let ring = &hex.points[r * p2..r * p2 + n];
        for j in 0..p2 {
            if j < n {
                out.push(0.0);
                continue;
            }
            let x = hex.points[r * p2 + j];
            let d = (0..n)
                .map(|i| segment_distance(x, ring[i], ring[(i + 1) % n]))
                .fold(f64::INFINITY, f64::min);
            out.push(d);
        }
    }
    out
}

fn segment_distance(x: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let u = ((x - a).dot(ab) / ab.length_squared().max(1e-300)).clamp(0.0, 1.0);
    (x - (a + ab * u)).length()
}

/// Writes the mesh as a VTK XML UnstructuredGrid (ASCII, mm): hexahedra
/// (cell type 12), point data `wall_distance_mm` and `wall_layer` (cells
/// between the point and the wall), cell data `block` (0 = core, 1–4 the
/// outer blocks) and `band` (the ring pair the cell joins).
pub fn write_vtu(hex: &HexMesh, path: &Path) -> Result<()> {
    let _span = tracing::info_span!("write_vtu").entered();
    let dist = wall_distance_mm(hex);
    write_atomic(path, |w| {
        writeln!(w, "<?xml version=\"1.0\"?>")?;
        writeln!(
            w,
            "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">"
        )?;
        writeln!(w, "<UnstructuredGrid>")?;
        writeln!(
            w,
            "<Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
            hex.points.len(),
            hex.cells.len()
        )?;
        writeln!(w, "<PointData Scalars=\"wall_distance_mm\">")?;
        array(w, "Float64", "wall_distance_mm", 1, dist.iter())?;
        array(w, "Int32", "wall_layer", 1, hex.wall_layer.iter())?;
        writeln!(w, "</PointData>")?;
        writeln!(w, "<CellData Scalars=\"block\">")?;
        array(w, "Int32", "block", 1, hex.cell_block.iter())?;
        let c2 = hex.cells_per_section;
        let bands: Vec<usize> = (0..hex.cells.len()).map(|c| c / c2).collect();
        array(w, "Int32", "band", 1, bands.iter())?;
        writeln!(w, "</CellData>")?;
        writeln!(w, "<Points>")?;
        array(
            w,
            "Float64",
            "Points",
            3,
            hex.points.iter().flat_map(|p| p.to_array()),
        )?;
        writeln!(w, "</Points>")?;
        writeln!(w, "<Cells>")?;
        array(w, "Int64", "connectivity", 1, hex.cells.iter().flatten())?;
        array(
            w,
            "Int64",
            "offsets",
            1,
            (1..=hex.cells.len()).map(|c| 8 * c),
        )?;
        array(
            w,
            "UInt8",
            "types",
            1,
            std::iter::repeat_n(12u8, hex.cells.len()),
        )?;
        writeln!(w, "</Cells>")?;
        writeln!(w, "</Piece>")?;
        writeln!(w, "</UnstructuredGrid>")?;
        writeln!(w, "</VTKFile>")
    })
}

fn array<T: std::fmt::Display>(
    w: &mut dyn Write,
    ty: &str,
    name: &str,
    components: usize,
    values: impl IntoIterator<Item = T>,
) -> io::Result<()> {
    writeln!(
        w,
        "<DataArray type=\"{ty}\" Name=\"{name}\" NumberOfComponents=\"{components}\" format=\"ascii\">"
    )?;
    // Three points, or eight scalars, a line.
    let per_line = if components == 3 { 9 } else { 8 };
    for (k, v) in values.into_iter().enumerate() {
        if k > 0 {
            w.write_all(if k % per_line == 0 { b"\n" } else { b" " })?;
        }
        write!(w, "{v}")?;
    }
    writeln!(w, "\n</DataArray>")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::config::HexConfig;
    use crate::mesh::hex::{build, tests::cylinder};

    fn numbers(text: &str) -> Vec<f64> {
        text.split_whitespace()
            .map(|t| t.parse::<f64>().unwrap())
            .collect()
    }

    /// The body of an OpenFOAM list file: the count and the entries.
    fn foam_list(path: &Path) -> (usize, Vec<String>) {
        let text = std::fs::read_to_string(path).unwrap();
        let body = &text[text.find("// * *").unwrap()..];
        let body = &body[body.find('\n').unwrap()..];
        let mut lines = body.lines().map(str::trim).filter(|l| !l.is_empty());
        let count: usize = lines.next().unwrap().parse().unwrap();
        assert_eq!(lines.next(), Some("("));
        let items: Vec<String> = lines
            .take_while(|l| *l != ")")
            .map(str::to_string)
            .collect();
        (count, items)
    }

    #[test]
    fn openfoam_case_is_consistent() {
        let hex = build(&cylinder(16, 5, 2.0, 4.0), &HexConfig::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        write_openfoam(&hex, dir.path()).unwrap();
        let pm = dir.path().join("constant/polyMesh");
        let (np, pts) = foam_list(&pm.join("points"));
        assert_eq!(np, hex.points.len());
        assert_eq!(pts.len(), np);
        let first = numbers(pts[0].trim_matches(|c| c == '(' || c == ')'));
        for (a, b) in first.iter().zip(hex.points[0].to_array()) {
            assert!((a - b * 1e-3).abs() < 1e-15);
        }
        let (nf, faces) = foam_list(&pm.join("faces"));
        let (no, owner) = foam_list(&pm.join("owner"));
        let (nn, nbr) = foam_list(&pm.join("neighbour"));
        assert_eq!(nf, faces.len());
        assert_eq!(no, nf);
        assert_eq!(nn, nbr.len());
        assert_eq!(nn, hex.internal_face_count());
        assert!(faces.iter().all(|f| f.starts_with("4(")));
        // Upper-triangular: owner < neighbour, sorted by (owner, neighbour).
        let own: Vec<u32> = owner.iter().map(|s| s.parse().unwrap()).collect();
        let nei: Vec<u32> = nbr.iter().map(|s| s.parse().unwrap()).collect();
        let pairs: Vec<(u32, u32)> = own.iter().copied().zip(nei.iter().copied()).collect();
        assert!(pairs.iter().all(|(o, n)| o < n));
        assert!(pairs.windows(2).all(|w| w[0] < w[1]));
        // Every cell has six faces.
        let mut count = vec![0; hex.cells.len()];
        for &o in &own {
            count[o as usize] += 1;
        }
        for &n in &nei {
            count[n as usize] += 1;
        }
        assert!(count.iter().all(|&k| k == 6));
        let boundary = std::fs::read_to_string(pm.join("boundary")).unwrap();
        for name in ["inlet", "outlet", "wall"] {
            assert!(boundary.contains(name));
        }
        assert!(boundary.contains(&format!("startFace       {nn};")));
        for f in ["controlDict", "fvSchemes", "fvSolution"] {
            assert!(dir.path().join("system").join(f).is_file());
        }
    }

    #[test]
    fn plot3d_blocks_hold_every_cell_and_exact_points() {
        let hex = build(&cylinder(16, 4, 2.0, 3.0), &HexConfig::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.p3d");
        write_plot3d(&hex, &path).unwrap();
        let v = numbers(&std::fs::read_to_string(&path).unwrap());
        let nb = v[0] as usize;
        assert_eq!(nb, 5);
        let dims: Vec<[usize; 3]> = (0..nb)
            .map(|b| [0, 1, 2].map(|k| v[1 + 3 * b + k] as usize))
            .collect();
        let cells: usize = dims
            .iter()
            .map(|d| (d[0] - 1) * (d[1] - 1) * (d[2] - 1))
            .sum();
        assert_eq!(cells, hex.cells.len());
        let mut at = 1 + 3 * nb;
        for (b, d) in hex.blocks.iter().zip(&dims) {
            let np = d[0] * d[1] * d[2];
            for axis in 0..3 {
                for (k, &p) in b.points.iter().enumerate() {
                    assert_eq!(v[at + axis * np + k], hex.points[p as usize][axis]);
                }
            }
            at += 3 * np;
        }
        assert_eq!(at, v.len());
    }

    #[test]
    fn vtu_has_hexahedra_and_arrays() {
        let hex = build(&cylinder(16, 3, 2.0, 2.0), &HexConfig::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.vtu");
        write_vtu(&hex, &path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains(&format!(
            "NumberOfPoints=\"{}\" NumberOfCells=\"{}\"",
            hex.points.len(),
            hex.cells.len()
        )));
        for name in ["wall_distance_mm", "wall_layer", "block", "connectivity"] {
            assert!(text.contains(&format!("Name=\"{name}\"")), "{name}");
        }
        let types = text.split("Name=\"types\"").nth(1).unwrap();
        let types = &types[types.find('>').unwrap() + 1..types.find("</DataArray>").unwrap()];
        assert_eq!(numbers(types).len(), hex.cells.len());
        assert!(numbers(types).iter().all(|&t| t == 12.0));
        // The wall distance grows inward from 0 on the wall.
        let d = wall_distance_mm(&hex);
        assert!(d[..16].iter().all(|&x| x == 0.0));
        let core = hex.points_per_section - 1;
        assert!(d[core] > 0.5);
    }
}
