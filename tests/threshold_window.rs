//! The lumen threshold as a window, end to end: `threshold = [LO, HI]` in
//! series.toml and `--threshold LO:HI` on the command line. A window whose
//! high end lies above every stored value meshes exactly as the one-sided
//! threshold does; one whose high end cuts into the contrast loses lumen;
//! an empty or malformed window is refused naming where it came from.

mod common;
use common::{lumenmesh, p, stderr};

use std::fs;
use std::path::{Path, PathBuf};

/// A small straight CT phantom (i16, 64 × 64 × 40) in `DIR/series`.
fn ct_phantom(dir: &Path) -> PathBuf {
    let series = dir.join("series");
    let o = lumenmesh(&[
        "phantom",
        "straight",
        "--out",
        p(&series),
        "--slices",
        "40",
        "--width",
        "64",
        "--height",
        "64",
        "--dtype",
        "i16",
    ]);
    assert!(o.status.success(), "phantom: {}", stderr(&o));
    series
}

/// The series' `threshold = …` line replaced by `line`.
fn set_threshold(series: &Path, line: &str) {
    let path = series.join("series.toml");
    let text: String = fs::read_to_string(&path)
        .unwrap()
        .lines()
        .map(|l| {
            if l.starts_with("threshold =") {
                line
            } else {
                l
            }
        })
        .flat_map(|l| [l, "\n"])
        .collect();
    fs::write(path, text).unwrap();
}

/// `mesh SERIES --out OUT extra…`: its mesh.vtk, or the error text.
fn mesh(series: &Path, out: &Path, extra: &[&str]) -> Result<String, String> {
    let mut args = vec!["mesh", p(series), "--out", p(out)];
    args.extend_from_slice(extra);
    let o = lumenmesh(&args);
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "panic:\n{err}");
    if o.status.success() {
        Ok(fs::read_to_string(out.join("mesh.vtk")).unwrap())
    } else {
        Err(err)
    }
}

/// The phantom's threshold is 165 HU (contrast 300, tissue 30, noise 20
/// HU): a window up to 30,000 HU changes nothing, vertex by vertex, from
/// series.toml or from the command line.
#[test]
fn a_window_above_every_value_meshes_as_the_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let series = ct_phantom(dir.path());
    let one = mesh(&series, &dir.path().join("one"), &[]).expect("one-sided");
    let cli = mesh(
        &series,
        &dir.path().join("cli"),
        &["--threshold", "165:30000"],
    )
    .expect("cli");
    assert_eq!(one, cli);
    set_threshold(&series, "threshold = [165, 30000]");
    let toml = mesh(&series, &dir.path().join("toml"), &[]).expect("series.toml window");
    assert_eq!(one, toml);
}

/// A window whose high end lies below the contrast (165–250 HU, the
/// contrast at 300 ± 20) holds only the partial-volume wall: no tube of
/// the phantom's size is left to mesh as it was.
#[test]
fn a_window_below_the_contrast_leaves_the_lumen_out() {
    let dir = tempfile::tempdir().unwrap();
    let series = ct_phantom(dir.path());
    let one = mesh(&series, &dir.path().join("one"), &[]).expect("one-sided");
    match mesh(
        &series,
        &dir.path().join("low"),
        &["--threshold", "165:250"],
    ) {
        Ok(low) => assert_ne!(one, low, "the window's high end was ignored"),
        Err(err) => assert!(err.contains("error:"), "{err}"),
    }
}

#[test]
fn empty_and_malformed_windows_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let series = ct_phantom(dir.path());
    for bad in ["800:165", "5:5", "165:x", "abc"] {
        let err = mesh(&series, &dir.path().join("o"), &["--threshold", bad]).unwrap_err();
        assert!(
            err.contains("--threshold") || err.contains("threshold"),
            "{bad}: {err}"
        );
    }
    set_threshold(&series, "threshold = [800, 165]");
    let err = mesh(&series, &dir.path().join("o2"), &[]).unwrap_err();
    assert!(
        err.contains("series.toml") && err.contains("empty"),
        "{err}"
    );
    set_threshold(&series, "threshold = [1, 2, 3]");
    let err = mesh(&series, &dir.path().join("o3"), &[]).unwrap_err();
    assert!(err.contains("series.toml"), "{err}");
}
