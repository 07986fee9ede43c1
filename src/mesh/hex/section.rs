//! The 2-D grid of one section in its ring's plane: the core block's edge
//! and the wall fixed, transfinite interpolation in between, then the
//! smoothing of [`super::smooth`].

use glam::DVec2;

use super::core_block::{core_corners, core_scale};
use super::layout::OGridLayout;
use super::smooth::smooth_section;
use crate::core::config::HexConfig;

/// The 2-D grid of one section in its plane (mm, the ring's nodes first):
/// `wall` the ring's nodes in the plane, `t` the loop layers' radial
/// parameters ([`super::layout::layer_params`]). `x` is reused from section
/// to section.
pub(super) fn section(
    lay: &OGridLayout,
    wall: &[DVec2],
    t: &[f64],
    p: &HexConfig,
    x: &mut Vec<DVec2>,
) {
    interpolate(lay, wall, t, p, x);
    if p.smoothing_iterations == 0 {
        return;
    }
    smooth_section(lay, wall, t, p, x);
}

/// The interpolated grid: the core's corners inside the wall with straight
/// sides between them, the loop layers radially between the core's edge and
/// the wall at the clustered parameters, and a Coons patch over the core.
fn interpolate(lay: &OGridLayout, wall: &[DVec2], t: &[f64], p: &HexConfig, x: &mut Vec<DVec2>) {
    let (n, m, l) = (lay.nodes, lay.side_nodes, lay.layers);
    x.clear();
    x.resize(lay.points, DVec2::ZERO);
    // Core corners inside the wall; straight sides.
    let corner = core_corners(wall, m, lay.first_corner, core_scale(p), lay.normal_blend);
    for j in 0..4 {
        for e in 0..m {
            let u = e as f64 / m as f64;
            let i = lay.first_corner + j * m + e;
            x[lay.loop_point(0, i) as usize] = corner[j].lerp(corner[(j + 1) % 4], u);
        }
    }
    for i in 0..n {
        x[lay.loop_point(l, i) as usize] = wall[i];
    }
    // Transfinite interpolation: radially between the core's edge and the
    // wall at the clustered parameters, and a Coons patch over the core.
    for k in 1..l {
        for i in 0..n {
            let (a, b) = (x[lay.loop_point(0, i) as usize], wall[i]);
            x[lay.loop_point(k, i) as usize] = a.lerp(b, t[k]);
        }
    }
    let pt = |x: &[DVec2], a: usize, b: usize| x[lay.core_point(a, b) as usize];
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
            x[lay.core_point(a, b) as usize] = coons;
        }
    }
}
