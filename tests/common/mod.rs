//! Helpers shared by the integration tests.
#![allow(dead_code)] // each test crate uses a part of it

use std::path::Path;
use std::process::{Command, Output};

/// The `lumenmesh` binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_lumenmesh");

/// Runs the binary with `args` (no backtraces in its errors) to its end.
pub fn lumenmesh(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run lumenmesh")
}

/// Runs the binary with `args`, which must succeed.
pub fn ok(args: &[&str]) {
    let o = lumenmesh(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

/// A path as a command-line argument.
pub fn p(path: &Path) -> &str {
    path.to_str().expect("temp paths are UTF-8")
}

/// What a run printed on stderr.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The POINTS of a legacy VTK file.
pub fn vtk_points(path: &Path) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(path).expect("mesh.vtk");
    let mut lines = text.lines();
    let header = lines
        .by_ref()
        .find(|l| l.starts_with("POINTS"))
        .expect("POINTS");
    let n: usize = header.split_whitespace().nth(1).unwrap().parse().unwrap();
    lines
        .take(n)
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Distance from `q` to the polyline `line`, and the radius interpolated at
/// the nearest point.
pub fn nearest_on_polyline(q: [f64; 3], line: &[[f64; 3]], radius: &[f64]) -> (f64, f64) {
    let mut best = (f64::INFINITY, f64::NAN);
    for i in 0..line.len() - 1 {
        let (a, b) = (line[i], line[i + 1]);
        let ab = sub(b, a);
        let t = (dot(sub(q, a), ab) / dot(ab, ab).max(1e-300)).clamp(0.0, 1.0);
        let c = [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]];
        let d = dot(sub(q, c), sub(q, c)).sqrt();
        if d < best.0 {
            best = (d, radius[i] + t * (radius[i + 1] - radius[i]));
        }
    }
    best
}

/// The phantom's analytic truth (`truth.json`): centerline points and the
/// equivalent radius at each.
pub fn truth_line(series: &Path) -> (Vec<[f64; 3]>, Vec<f64>) {
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(series.join("truth.json")).unwrap()).unwrap();
    let line = t["centerline"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let v: Vec<f64> = p
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let radius = t["radius"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    (line, radius)
}
