//! Helpers shared by the integration tests.

use std::path::Path;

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
