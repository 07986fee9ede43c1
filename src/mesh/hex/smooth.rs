//! The weighted Laplace smoothing of a section's grid: Gauss–Seidel sweeps
//! of a spring network with the wall fixed, whose spring weights keep the
//! wall clustering, the first layers drawn onto the wall's normals; and the
//! fallbacks when that would fold a cell.

use glam::DVec2;

use super::layout::{OGridLayout, Spring};
use crate::core::config::HexConfig;

/// Whether the 2-D quad `q` of the points `p` is strictly convex and
/// counter-clockwise (every corner turns left).
pub(super) fn quad_ok(p: &[DVec2], q: &[u32; 4]) -> bool {
    (0..4).all(|e| {
        let o = p[q[e] as usize];
        let a = p[q[(e + 1) % 4] as usize] - o;
        let b = p[q[(e + 3) % 4] as usize] - o;
        a.perp_dot(b) > 0.0
    })
}

/// Smooths the interpolated grid `x` of a section in place: with the wall
/// orthogonality first; if that folds a cell, again from the interpolation
/// without it and longer; if that folds one too, the section keeps its
/// interpolated grid (when that is valid).
pub(super) fn smooth_section(
    lay: &OGridLayout,
    wall: &[DVec2],
    t: &[f64],
    p: &HexConfig,
    x: &mut [DVec2],
) {
    let w = spring_weights(lay, wall, t, x);
    let normal = wall_normals(wall);
    let tfi = x.to_vec();
    let valid = |x: &[DVec2]| lay.quads.iter().all(|q| quad_ok(x, q));
    relax_springs(lay, &w, wall, &normal, x, p.smoothing_iterations, true);
    if valid(x) {
        return;
    }
    // Near a sharp corner of the wall (a section closed along the image's
    // border) the wall normals converge: smooth without them, longer. With
    // a convex wall the converged spring network cannot fold (Tutte).
    x.copy_from_slice(&tfi);
    relax_springs(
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

/// The weight of each spring of `lay.springs`: 1 / its intended length
/// (mm), from the mean radial, core-edge and wall spacings of the
/// interpolated grid `x`, so that a straight line of springs keeps the
/// clustering (force balance w·h = const).
fn spring_weights(lay: &OGridLayout, wall: &[DVec2], t: &[f64], x: &[DVec2]) -> Vec<f64> {
    let n = lay.nodes;
    let mean_len = |f: &dyn Fn(usize) -> f64| (0..n).map(f).sum::<f64>() / n as f64;
    let radial_mm = mean_len(&|i| (wall[i] - x[lay.loop_point(0, i) as usize]).length()).max(1e-12);
    let core_mm = mean_len(&|i| {
        (x[lay.loop_point(0, i + 1) as usize] - x[lay.loop_point(0, i) as usize]).length()
    })
    .max(1e-12);
    let wall_mm = mean_len(&|i| (wall[(i + 1) % n] - wall[i]).length()).max(1e-12);
    let weight = |s: Spring| match s {
        Spring::Radial(k) => 1.0 / ((t[k + 1] - t[k]) * radial_mm),
        Spring::Around(k) => 1.0 / ((1.0 - t[k]) * core_mm + t[k] * wall_mm),
        Spring::Core => 1.0 / core_mm,
    };
    lay.springs.iter().map(|&(_, s)| weight(s)).collect()
}

/// Outward unit wall normals (counter-clockwise ring), of the chord over ±2
/// nodes: steadier than the neighbours' at a sharp corner of the wall.
fn wall_normals(wall: &[DVec2]) -> Vec<DVec2> {
    let n = wall.len();
    (0..n)
        .map(|i| {
            let d = wall[(i + 2) % n] - wall[(i + n - 2) % n];
            DVec2::new(d.y, -d.x).normalize_or_zero()
        })
        .collect()
}

/// Gauss–Seidel sweeps of the spring network (`w`: the weight of each
/// spring of `lay.springs`) over the free points; with `orthogonal`, after
/// each sweep the layers near the wall are drawn onto the wall's normals.
fn relax_springs(
    lay: &OGridLayout,
    w: &[f64],
    wall: &[DVec2],
    normal: &[DVec2],
    x: &mut [DVec2],
    sweeps: usize,
    orthogonal: bool,
) {
    let (n, l) = (lay.nodes, lay.layers);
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
        for j in n..lay.points {
            let (mut sum, mut wsum) = (DVec2::ZERO, 0.0);
            for s in lay.spring_start[j - n]..lay.spring_start[j - n + 1] {
                sum += w[s] * x[lay.springs[s].0 as usize];
                wsum += w[s];
            }
            x[j] = sum / wsum;
        }
        for d in 1..=reach {
            let beta = (1.0 - (d - 1) as f64 / reach as f64).powi(3);
            let k = l - d;
            for i in 0..n {
                let j = lay.loop_point(k, i) as usize;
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
