//! The OpenFOAM reference case of a flow run: the same mesh, fluid, inlet
//! profile and boundary conditions as our laminar SIMPLE solve, written as
//! a `simpleFoam` case for OpenFOAM v1912 (Debian's package, the ESI line),
//! so that an independent solver can check the pressure drop
//! (`hil/flow_vs_openfoam.sh`).
//!
//! Why the polyMesh is written here and not by `export::openfoam`: `export`
//! and `flow` are peer layers and may not import one another
//! (`ARCHITECTURE.md`, `tests/layers.rs`). Both write the faces in the
//! order the hex mesh gives them ([`HexMesh::internal_faces`], then
//! [`HexMesh::patches`]), which is also [`FvMesh`](crate::flow::fvmesh::FvMesh)'s
//! order, so the inlet patch's faces are the inlet velocities' faces.
//!
//! Pressure: simpleFoam solves for the kinematic pressure p/ρ (m²/s²); the
//! case's `0/p` is kinematic and its results must be multiplied by ρ to
//! compare with ours (Pa).

use std::path::Path;

use glam::DVec3;

use crate::core::error::{Error, Result};
use crate::core::files::write_atomic;
use crate::export::openfoam::{foam_footer, foam_header, write_openfoam};
use crate::flow::simple::Scheme;
use crate::mesh::hex::HexMesh;

/// Writes a complete simpleFoam case into `dir` (created if missing):
/// `constant/polyMesh` (metres; patches `inlet`, `outlet`, `wall`),
/// `constant/{transportProperties, turbulenceProperties}` (Newtonian,
/// ν = μ/ρ; laminar), `system/{controlDict, fvSchemes, fvSolution,
/// decomposeParDict}` and the initial fields `0/U` (the inlet velocities
/// face by face, no slip on the wall, zero gradient at the outlet) and
/// `0/p` (kinematic, 0 at the outlet).
///
/// `inlet_velocity_m_s`: one velocity per face of `hex.inlet`, in its order
/// (that of [`crate::flow::case::developed_inlet`]). `max_iterations`: the
/// SIMPLE iterations simpleFoam may take (its `endTime`).
///
/// Time folders and `processor*` folders of an earlier run in `dir` are
/// removed, so that a later `postProcess -latestTime` reads this run.
///
/// # Errors
/// A velocity count other than the inlet's face count, or a non-finite
/// velocity (naming `0/U`); a density or viscosity that is not positive and
/// finite (naming `constant/transportProperties`); `max_iterations` 0
/// (naming `system/controlDict`); I/O, naming the file.
pub fn write_case(
    dir: &Path,
    hex: &HexMesh,
    inlet_velocity_m_s: &[DVec3],
    density_kg_m3: f64,
    viscosity_pa_s: f64,
    scheme: Scheme,
    max_iterations: usize,
) -> Result<()> {
    let _span = tracing::info_span!("write_foam_case").entered();
    let (zero, constant, system) = (dir.join("0"), dir.join("constant"), dir.join("system"));
    if inlet_velocity_m_s.len() != hex.inlet.faces.len() {
        return Err(Error::bad_file(
            zero.join("U"),
            format!(
                "{} inlet velocities for {} inlet faces",
                inlet_velocity_m_s.len(),
                hex.inlet.faces.len()
            ),
        ));
    }
    if let Some(i) = inlet_velocity_m_s.iter().position(|u| !u.is_finite()) {
        return Err(Error::bad_file(
            zero.join("U"),
            format!(
                "inlet face {i}: velocity {} is not finite",
                inlet_velocity_m_s[i]
            ),
        ));
    }
    let positive = |x: f64| x.is_finite() && x > 0.0;
    if !(positive(density_kg_m3) && positive(viscosity_pa_s)) {
        return Err(Error::bad_file(
            constant.join("transportProperties"),
            format!(
                "density {density_kg_m3} kg/m³ and viscosity {viscosity_pa_s} Pa·s must both be positive and finite"
            ),
        ));
    }
    if max_iterations == 0 {
        return Err(Error::bad_file(
            system.join("controlDict"),
            "max_iterations 0: simpleFoam needs at least one iteration",
        ));
    }
    let mesh_dir = constant.join("polyMesh");
    for d in [&zero, &mesh_dir, &system] {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    remove_earlier_results(dir)?;
    // the mesh (and minimal system files, rewritten below)
    write_openfoam(hex, dir)?;
    let nu = viscosity_pa_s / density_kg_m3;
    dict(
        &constant.join("transportProperties"),
        "constant",
        &format!("transportModel  Newtonian;\nnu              {nu:e};\n"),
    )?;
    dict(
        &constant.join("turbulenceProperties"),
        "constant",
        "simulationType  laminar;\n",
    )?;
    dict(
        &system.join("controlDict"),
        "system",
        &control_dict(max_iterations),
    )?;
    dict(&system.join("fvSchemes"), "system", &fv_schemes(scheme))?;
    dict(&system.join("fvSolution"), "system", FV_SOLUTION)?;
    dict(
        &system.join("decomposeParDict"),
        "system",
        &decompose_par_dict(hex),
    )?;
    write_u(&zero.join("U"), inlet_velocity_m_s)?;
    write_p(&zero.join("p"))
}

/// Removes what an earlier simpleFoam run left in `dir`: time folders
/// other than `0` (a name that parses as a positive number),
/// `processor*` and `postProcessing`. Only folders of those names are
/// touched; the case's own files are rewritten after.
fn remove_earlier_results(dir: &Path) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        if !path.is_dir() {
            continue;
        }
        let name = entry.file_name().to_string_lossy().into_owned();
        let time = name.parse::<f64>().is_ok_and(|t| t > 0.0);
        if time || name.starts_with("processor") || name == "postProcessing" {
            std::fs::remove_dir_all(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}

/// The file's name as its `FoamFile` object (the last path component).
fn object_of(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// A `dictionary` file with `body` as its content.
fn dict(path: &Path, location: &str, body: &str) -> Result<()> {
    let object = object_of(path);
    write_atomic(path, |w| {
        foam_header(w, "dictionary", location, &object, None)?;
        w.write_all(body.as_bytes())?;
        foam_footer(w)
    })
}

/// `system/controlDict`: one time step per SIMPLE iteration, at most
/// `max_iterations` of them. The write interval is the whole run: the
/// residual control ends a converged run early and writes its last
/// iteration, so the only time folder is the result.
fn control_dict(max_iterations: usize) -> String {
    format!(
        "application     simpleFoam;
startFrom       startTime;
startTime       0;
stopAt          endTime;
endTime         {max_iterations};
deltaT          1;
writeControl    timeStep;
writeInterval   {max_iterations};
purgeWrite      0;
writeFormat     ascii;
writePrecision  12;
writeCompression off;
timeFormat      general;
timePrecision   6;
runTimeModifiable false;
"
    )
}

/// `system/fvSchemes`, convection as near our `scheme` as OpenFOAM has.
fn fv_schemes(scheme: Scheme) -> String {
    let convection = match scheme {
        // Our hybrid is central below a cell Péclet number of 2 and upwind
        // above; at the urethra's flow rates the cell Péclet numbers are far
        // above 2 almost everywhere but in the wall layers, so upwind is
        // hybrid's nearest OpenFOAM scheme.
        Scheme::Hybrid => "bounded Gauss upwind",
        Scheme::LinearUpwind => "bounded Gauss linearUpwind grad(U)",
    };
    crate::export::openfoam::fv_schemes(convection)
}

/// `system/fvSolution`: plain SIMPLE with our under-relaxation (pressure
/// 0.3, velocity 0.7), one non-orthogonal correction (the O-grid's core
/// corners are skewed), and a residual control that ends the run once
/// both initial residuals are below 1e-5.
const FV_SOLUTION: &str = "solvers
{
    p
    {
        solver          PCG;
        preconditioner  DIC;
        tolerance       1e-8;
        relTol          0.05;
    }
    U
    {
        solver          smoothSolver;
        smoother        GaussSeidel;
        tolerance       1e-8;
        relTol          0.1;
    }
}
SIMPLE
{
    nNonOrthogonalCorrectors 1;
    residualControl
    {
        p               1e-5;
        U               1e-5;
    }
}
relaxationFactors
{
    fields
    {
        p               0.3;
    }
    equations
    {
        U               0.7;
    }
}
";

/// `system/decomposeParDict`: two subdomains by the `simple` method
/// (Debian's package has no scotch), cut across the mesh's longest extent
/// so that the two halves share one small section rather than a long seam.
fn decompose_par_dict(hex: &HexMesh) -> String {
    let (lo, hi) = hex.points.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let extent = hi - lo;
    let n = if extent.x >= extent.y && extent.x >= extent.z {
        "(2 1 1)"
    } else if extent.y >= extent.z {
        "(1 2 1)"
    } else {
        "(1 1 2)"
    };
    format!(
        "numberOfSubdomains 2;
method          simple;
simpleCoeffs
{{
    n               {n};
    delta           0.001;
}}
"
    )
}

/// `0/U`: at rest inside; the given velocity on each inlet face, in the
/// inlet patch's face order; no slip on the wall; zero gradient at the
/// outlet.
fn write_u(path: &Path, inlet: &[DVec3]) -> Result<()> {
    write_atomic(path, |w| {
        foam_header(w, "volVectorField", "0", "U", None)?;
        writeln!(w, "dimensions      [0 1 -1 0 0 0 0];\n")?;
        writeln!(w, "internalField   uniform (0 0 0);\n")?;
        writeln!(w, "boundaryField\n{{\n    inlet\n    {{")?;
        writeln!(w, "        type            fixedValue;")?;
        writeln!(
            w,
            "        value           nonuniform List<vector>\n{}\n(",
            inlet.len()
        )?;
        for u in inlet {
            // `{:e}` is the shortest text that reads back to the same f64
            writeln!(w, "({:e} {:e} {:e})", u.x, u.y, u.z)?;
        }
        writeln!(w, ")\n;\n    }}")?;
        writeln!(
            w,
            "    outlet\n    {{\n        type            zeroGradient;\n    }}"
        )?;
        writeln!(
            w,
            "    wall\n    {{\n        type            noSlip;\n    }}\n}}"
        )?;
        foam_footer(w)
    })
}

/// `0/p`: the kinematic pressure p/ρ (m²/s²), 0 at the outlet, zero
/// gradient at the inlet and the wall.
fn write_p(path: &Path) -> Result<()> {
    write_atomic(path, |w| {
        foam_header(w, "volScalarField", "0", "p", None)?;
        writeln!(w, "dimensions      [0 2 -2 0 0 0 0];\n")?;
        writeln!(w, "internalField   uniform 0;\n")?;
        writeln!(w, "boundaryField\n{{")?;
        writeln!(
            w,
            "    inlet\n    {{\n        type            zeroGradient;\n    }}"
        )?;
        writeln!(
            w,
            "    outlet\n    {{\n        type            fixedValue;\n        value           uniform 0;\n    }}"
        )?;
        writeln!(
            w,
            "    wall\n    {{\n        type            zeroGradient;\n    }}\n}}"
        )?;
        foam_footer(w)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::config::HexConfig;
    use crate::flow::case::developed_inlet;
    use crate::flow::fvmesh::FvMesh;
    use crate::mesh::hex::{build, tests::cylinder};

    /// The entries of a list that follows `marker` in `text`: a count
    /// line, `(`, one entry a line, `)`.
    fn list_after<'a>(text: &'a str, marker: &str) -> (usize, Vec<&'a str>) {
        let rest = &text[text.find(marker).unwrap() + marker.len()..];
        let mut lines = rest.lines().map(str::trim).filter(|l| !l.is_empty());
        let count = lines.next().unwrap().parse().unwrap();
        assert_eq!(lines.next(), Some("("));
        (count, lines.take_while(|l| *l != ")").collect())
    }

    /// A `(x y z)` entry.
    fn vector(entry: &str) -> DVec3 {
        let v: Vec<f64> = entry
            .trim_matches(|c| c == '(' || c == ')')
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        assert_eq!(v.len(), 3, "{entry}");
        DVec3::new(v[0], v[1], v[2])
    }

    /// The value of `key` in a dictionary file (`key value;`).
    fn entry<'a>(text: &'a str, key: &str) -> &'a str {
        text.lines()
            .map(str::trim)
            .find_map(|l| l.strip_prefix(key).filter(|r| r.starts_with(' ')))
            .unwrap()
            .trim()
            .trim_end_matches(';')
    }

    #[test]
    fn case_holds_the_inlet_profile_and_the_fluid() {
        // 10 mm long, 4 mm across: the decomposition cuts along z
        let set = cylinder(16, 5, 2.0, 10.0);
        let hex = build(&set, &HexConfig::default()).unwrap();
        let mesh = FvMesh::from_hex(&hex);
        let inlet = developed_inlet(&mesh, &set, 2e-6);
        assert_eq!(inlet.len(), hex.inlet.faces.len());
        let dir = tempfile::tempdir().unwrap();
        let (rho, mu) = (1015.0, 0.00084);
        // a stale result of an earlier run is removed
        std::fs::create_dir_all(dir.path().join("250")).unwrap();
        write_case(dir.path(), &hex, &inlet, rho, mu, Scheme::Hybrid, 777).unwrap();
        assert!(!dir.path().join("250").exists());
        for f in [
            "constant/polyMesh/points",
            "constant/polyMesh/faces",
            "constant/polyMesh/owner",
            "constant/polyMesh/neighbour",
            "constant/polyMesh/boundary",
            "system/controlDict",
            "system/fvSchemes",
            "system/fvSolution",
            "system/decomposeParDict",
            "constant/transportProperties",
            "constant/turbulenceProperties",
            "0/U",
            "0/p",
        ] {
            assert!(dir.path().join(f).is_file(), "{f}");
        }
        let read = |f: &str| std::fs::read_to_string(dir.path().join(f)).unwrap();

        let u = read("0/U");
        let (n, vectors) = list_after(&u, "nonuniform List<vector>");
        assert_eq!(n, inlet.len());
        assert_eq!(vectors.len(), inlet.len());
        for (text, given) in vectors.iter().zip(&inlet) {
            assert_eq!(vector(text), *given); // exact: `{:e}` round-trips
        }
        assert!(u.contains("noSlip"));

        let nu: f64 = entry(&read("constant/transportProperties"), "nu")
            .parse()
            .unwrap();
        assert!((nu - mu / rho).abs() <= 1e-15 * nu);
        assert_eq!(
            entry(&read("constant/turbulenceProperties"), "simulationType"),
            "laminar"
        );
        let control = read("system/controlDict");
        assert_eq!(entry(&control, "endTime"), "777");
        assert_eq!(entry(&control, "application"), "simpleFoam");
        assert_eq!(
            entry(&read("system/fvSchemes"), "div(phi,U)"),
            "bounded Gauss upwind"
        );
        assert_eq!(entry(&read("system/decomposeParDict"), "n"), "(1 1 2)");

        // the inlet patch is the first boundary patch, its faces the
        // hex mesh's inlet faces, in order
        let faces = read("constant/polyMesh/faces");
        let (nf, faces) = list_after(
            &faces,
            "// * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * //",
        );
        assert_eq!(nf, mesh.faces());
        let first_inlet = &faces[mesh.internal_faces..mesh.internal_faces + inlet.len()];
        for (text, f) in first_inlet.iter().zip(&hex.inlet.faces) {
            assert_eq!(*text, format!("4({} {} {} {})", f[0], f[1], f[2], f[3]));
        }
        let boundary = read("constant/polyMesh/boundary");
        assert!(boundary.contains(&format!("startFace       {};", mesh.internal_faces)));

        // wrong input is an error naming the file, not a panic
        let e = write_case(dir.path(), &hex, &inlet[1..], rho, mu, Scheme::Hybrid, 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("0/U"), "{e}");
        let e = write_case(dir.path(), &hex, &inlet, rho, 0.0, Scheme::LinearUpwind, 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("transportProperties"), "{e}");
    }
}
