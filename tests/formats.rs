//! Scanner formats in: a phantom written as DICOM gives the mesh of the
//! same phantom as a raw series, mapped into the DICOM patient frame; bad
//! DICOM input is a clear error naming the file.

mod common;
use common::{lumenmesh, ok, p, vtk_points};

use std::path::Path;
use std::process::Command;

const ORIGIN: [f64; 3] = [-120.5, -95.25, 310.0];

#[test]
fn dicom_phantom_gives_the_raw_mesh_in_the_patient_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (raw, dcm) = (dir.path().join("raw"), dir.path().join("dcm"));
    let common = [
        "--dtype", "i16", "--width", "72", "--height", "72", "--slices", "60",
    ];
    let mut a = vec!["phantom", "curved", "--out", p(&raw)];
    a.extend_from_slice(&common);
    ok(&a);
    let origin = format!("--origin-mm={},{},{}", ORIGIN[0], ORIGIN[1], ORIGIN[2]);
    let mut a = vec![
        "phantom",
        "curved",
        "--format",
        "dicom",
        &origin,
        "--out",
        p(&dcm),
    ];
    a.extend_from_slice(&common);
    ok(&a);
    // file names say nothing of the order
    let mut names: Vec<String> = std::fs::read_dir(&dcm)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".dcm"))
        .collect();
    assert_eq!(names.len(), 60);
    names.sort();
    assert!(!names.iter().any(|n| n.contains("slice")));

    let (out_raw, out_dcm) = (dir.path().join("out_raw"), dir.path().join("out_dcm"));
    ok(&["mesh", p(&raw), "--out", p(&out_raw)]);
    // the raw series' threshold is the phantom's; DICOM's comes from the user
    let thr = lumenmesh::phantom::CT_THRESHOLD_HU.to_string();
    ok(&["mesh", p(&dcm), "--out", p(&out_dcm), "--threshold", &thr]);
    let (a, b) = (
        vtk_points(&out_raw.join("mesh.vtk")),
        vtk_points(&out_dcm.join("mesh.vtk")),
    );
    assert_eq!(a.len(), b.len());
    assert!(a.len() > 4000);
    for (r, d) in a.iter().zip(&b) {
        for k in 0..3 {
            assert!(
                (r[k] + ORIGIN[k] - d[k]).abs() <= 1e-4,
                "{r:?} + origin vs {d:?}"
            );
        }
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dcm.join("report.json")).unwrap())
            .unwrap();
    assert!(
        report["frame"].as_str().unwrap().contains("LPS"),
        "{}",
        report["frame"]
    );
    assert_eq!(report["slices"], 60);
}

#[test]
fn dicom_without_threshold_and_truncated_file_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let dcm = dir.path().join("dcm");
    ok(&[
        "phantom",
        "straight",
        "--format",
        "dicom",
        "--dtype",
        "i16",
        "--width",
        "48",
        "--height",
        "48",
        "--slices",
        "20",
        "--out",
        p(&dcm),
    ]);
    let out = dir.path().join("out");
    let o = lumenmesh(&["mesh", p(&dcm), "--out", p(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && !err.contains("panicked"), "{err}");
    assert!(
        err.contains("--threshold") && err.contains(p(&dcm)),
        "{err}"
    );

    // cut one file in half
    let victim = std::fs::read_dir(&dcm)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "dcm"))
        .unwrap();
    let bytes = std::fs::read(&victim).unwrap();
    std::fs::write(&victim, &bytes[..bytes.len() / 2]).unwrap();
    let o = lumenmesh(&["mesh", p(&dcm), "--out", p(&out), "--threshold", "165"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && !err.contains("panicked"), "{err}");
    let name = victim.file_name().unwrap().to_string_lossy().into_owned();
    assert!(err.contains(&name), "error does not name {name}: {err}");
}

/// A NIfTI phantom (CT in HU as `.nii.gz`, and a u8 mask) gives the mesh of
/// the raw series, mapped by its sform (i → −x, j → −y, origin as written).
#[test]
fn nifti_phantoms_give_the_raw_mesh_in_their_frame() {
    for (dtype, threshold) in [("i16", Some("165")), ("u8", None)] {
        let dir = tempfile::tempdir().unwrap();
        let (raw, nii) = (dir.path().join("raw"), dir.path().join("nii"));
        let common = [
            "--dtype", dtype, "--width", "64", "--height", "64", "--slices", "50",
        ];
        let mut a = vec!["phantom", "oblique", "--out", p(&raw)];
        a.extend_from_slice(&common);
        ok(&a);
        let origin = format!("--origin-mm={},{},{}", ORIGIN[0], ORIGIN[1], ORIGIN[2]);
        let mut a = vec![
            "phantom",
            "oblique",
            "--format",
            "nifti",
            &origin,
            "--out",
            p(&nii),
        ];
        a.extend_from_slice(&common);
        ok(&a);
        let file = nii.join("phantom.nii.gz");
        let (out_raw, out_nii) = (dir.path().join("out_raw"), dir.path().join("out_nii"));
        ok(&["mesh", p(&raw), "--out", p(&out_raw)]);
        let mut a = vec!["mesh", p(&file), "--out", p(&out_nii)];
        if let Some(t) = threshold {
            a.extend_from_slice(&["--threshold", t]);
        }
        ok(&a);
        let (r, n) = (
            vtk_points(&out_raw.join("mesh.vtk")),
            vtk_points(&out_nii.join("mesh.vtk")),
        );
        assert_eq!(r.len(), n.len(), "{dtype}");
        assert!(r.len() > 3000);
        for (a, b) in r.iter().zip(&n) {
            let want = [ORIGIN[0] - a[0], ORIGIN[1] - a[1], ORIGIN[2] + a[2]];
            for k in 0..3 {
                assert!(
                    (want[k] - b[k]).abs() <= 1e-4,
                    "{dtype}: {a:?} → {want:?} vs {b:?}"
                );
            }
        }
    }
}

/// `watch` on a DICOM folder while the simulated scanner copies a DICOM
/// series into it file by file: the live mesh is the batch mesh.
#[test]
fn watch_on_a_dicom_folder_equals_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let (dcm, live) = (dir.path().join("dcm"), dir.path().join("live"));
    ok(&[
        "phantom",
        "urethra",
        "--format",
        "dicom",
        "--dtype",
        "i16",
        "--width",
        "64",
        "--height",
        "64",
        "--slices",
        "60",
        "--out",
        p(&dcm),
    ]);
    let (out_live, out_batch) = (dir.path().join("out_live"), dir.path().join("out_batch"));
    let watcher = Command::new(env!("CARGO_BIN_EXE_lumenmesh"))
        .args([
            "watch",
            p(&live),
            "--out",
            p(&out_live),
            "--threshold",
            "165",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    ok(&[
        "simulate",
        "--from",
        p(&dcm),
        "--to",
        p(&live),
        "--rate",
        "80",
    ]);
    let o = watcher.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    ok(&[
        "mesh",
        p(&dcm),
        "--out",
        p(&out_batch),
        "--threshold",
        "165",
    ]);
    let (a, b) = (
        vtk_points(&out_live.join("mesh.vtk")),
        vtk_points(&out_batch.join("mesh.vtk")),
    );
    assert!(a.len() > 3000);
    assert_eq!(a, b, "live DICOM mesh = batch DICOM mesh");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_live.join("report.json")).unwrap())
            .unwrap();
    assert_eq!(report["slices"], 60);
    assert_eq!(report["mode"], "live");
}

/// `--export` of the surface formats and the per-ring table: each file is
/// there, with the counts of the mesh.
#[test]
fn surface_exports_have_the_mesh_counts() {
    let dir = tempfile::tempdir().unwrap();
    let (raw, out) = (dir.path().join("raw"), dir.path().join("out"));
    ok(&[
        "phantom",
        "curved",
        "--width",
        "64",
        "--height",
        "64",
        "--slices",
        "50",
        "--out",
        p(&raw),
    ]);
    ok(&[
        "mesh",
        p(&raw),
        "--out",
        p(&out),
        "--export",
        "vts,vtp,ply,obj,csv,plot",
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let rings = report["rings"].as_array().unwrap().len();
    let n = report["nodes_per_ring"].as_u64().unwrap() as usize;
    let exports = report["exports"].as_array().unwrap();
    assert_eq!(exports.len(), 6);
    let text = |f: &str| std::fs::read_to_string(out.join(f)).unwrap();
    let ply = text("surface.ply");
    assert!(
        ply.contains(&format!("element vertex {}", rings * n)),
        "ply header"
    );
    assert!(
        ply.contains(&format!("element face {}", (rings - 1) * n)),
        "ply header"
    );
    let obj = text("surface.obj");
    assert_eq!(
        obj.lines().filter(|l| l.starts_with("v ")).count(),
        rings * n
    );
    assert_eq!(
        obj.lines().filter(|l| l.starts_with("f ")).count(),
        (rings - 1) * n
    );
    let on_wall = |what: &str, pts: Vec<[f64; 3]>| assert_on_wall(&raw, what, pts, rings * n);
    let numbers = |l: &str| -> [f64; 3] {
        let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
        [v[0], v[1], v[2]]
    };
    on_wall(
        "obj",
        obj.lines()
            .filter_map(|l| l.strip_prefix("v "))
            .map(numbers)
            .collect(),
    );
    on_wall(
        "ply",
        ply.lines()
            .skip_while(|l| *l != "end_header")
            .skip(1)
            .take(rings * n)
            .map(numbers)
            .collect(),
    );
    let csv = text("rings.csv");
    assert_eq!(csv.lines().count(), rings + 1, "header + one row per ring");
    assert!(csv.lines().next().unwrap().contains("area_mm2"));
    for f in ["surface.vts", "surface.vtp"] {
        assert!(text(f).contains("<VTKFile"), "{f}");
    }
    assert!(text("area_profile.svg").contains("<svg"));
    let o = lumenmesh(&["mesh", p(&raw), "--out", p(&out), "--export", "vtp,stl2"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("stl2") && !err.contains("panicked"),
        "{err}"
    );
}

/// The vertices `pts` of a surface export (`count` of them) lie on the
/// phantom's analytic wall, within the bounds of the accuracy tests: mean
/// ≤ 0.15 mm, p99 ≤ 0.5 mm.
fn assert_on_wall(series: &Path, what: &str, pts: Vec<[f64; 3]>, count: usize) {
    let (line, radius) = common::truth_line(series);
    assert_eq!(pts.len(), count, "{what} vertices");
    let mut err: Vec<f64> = pts
        .iter()
        .map(|&q| {
            let (d, r) = common::nearest_on_polyline(q, &line, &radius);
            (d - r).abs()
        })
        .collect();
    err.sort_by(f64::total_cmp);
    let mean = err.iter().sum::<f64>() / err.len() as f64;
    let p99 = err[(err.len() - 1) * 99 / 100];
    assert!(
        mean <= 0.15 && p99 <= 0.5,
        "{what}: wall mean {mean:.3} p99 {p99:.3} mm"
    );
}

/// `--export openfoam,plot3d,vtu`: the OpenFOAM case, the Plot3D grid and
/// the VTU hex mesh are written (checkMesh and plot3dToFoam judge them in
/// `tests/cfd/check_openfoam.sh`, run by CI).
#[test]
fn hex_exports_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let (raw, out) = (dir.path().join("raw"), dir.path().join("out"));
    ok(&[
        "phantom",
        "straight",
        "--width",
        "64",
        "--height",
        "64",
        "--slices",
        "30",
        "--out",
        p(&raw),
    ]);
    ok(&[
        "mesh",
        p(&raw),
        "--out",
        p(&out),
        "--export",
        "openfoam,plot3d,vtu",
    ]);
    for f in ["points", "faces", "owner", "neighbour", "boundary"] {
        let path = out.join("openfoam/constant/polyMesh").join(f);
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(text.contains("FoamFile"), "{f} has no FoamFile header");
    }
    for f in ["controlDict", "fvSchemes", "fvSolution"] {
        assert!(out.join("openfoam/system").join(f).is_file(), "{f}");
    }
    let boundary =
        std::fs::read_to_string(out.join("openfoam/constant/polyMesh/boundary")).unwrap();
    for patch in ["inlet", "outlet", "wall"] {
        assert!(boundary.contains(patch), "patch {patch}");
    }
    let p3d = std::fs::read_to_string(out.join("mesh.p3d")).unwrap();
    assert_eq!(
        p3d.split_whitespace().next(),
        Some("5"),
        "five O-grid blocks"
    );
    let vtu = std::fs::read_to_string(out.join("mesh.vtu")).unwrap();
    assert!(vtu.contains("UnstructuredGrid"));
    // 98 nodes per ring do not split into the O-grid's four sides
    let cfg = dir.path().join("n98.toml");
    std::fs::write(&cfg, "[ring]\nnodes_per_ring = 98\n").unwrap();
    let o = lumenmesh(&[
        "mesh",
        p(&raw),
        "--out",
        p(&out),
        "--export",
        "vtu",
        "--config",
        p(&cfg),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("divisible by 4") && !err.contains("panicked"),
        "{err}"
    );
}
