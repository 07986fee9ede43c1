//! The fully developed laminar profile of the inlet section, solved on the
//! mesh's own cells: the axial velocity of developed flow in a straight
//! duct of any section obeys `μ ∇²u = dp/dz` across the section with
//! `u = 0` on the wall (Poisson's problem; Hagen–Poiseuille's parabola in a
//! circle). Solved with the same finite-volume discretisation as the
//! momentum equation — the cells next to the inlet, their faces to each
//! other and to the wall, the over-relaxed orthogonal part implicit and the
//! non-orthogonal part by deferred correction — it is the profile the 3-D
//! solver itself keeps along a straight inlet: no development length is
//! spent turning an analytic profile into the discrete one. (An analytic
//! parabola at the inlet of a 24-across pipe showed up to 3.7 % excess
//! pressure gradient for 20 diameters at Re 1000; the discrete developed
//! gradient is within 0.1 % of Hagen–Poiseuille.)
//!
//! It holds where the inlet's first cells are a straight extrusion, as the
//! flow extensions make them.

// Face and cell loops index several parallel arrays by the same number.
#![allow(clippy::needless_range_loop)]

use glam::DVec3;

use crate::flow::discrete::FaceGeometry;
use crate::flow::fvmesh::{Boundary, FvMesh};
use crate::flow::linear::FaceMatrix;

/// Deferred non-orthogonal corrections of the section's Poisson problem.
const NONORTH_PASSES: usize = 4;

/// Per inlet face (in the order of the mesh's inlet faces): the developed
/// profile's shape at its owner cell, for a unit pressure gradient over a
/// unit viscosity (m²; positive inside, scaled by the caller). `None` where
/// the inlet's cells touch no wall (no section to solve on).
pub(crate) fn developed_shape(mesh: &FvMesh) -> Option<Vec<f64>> {
    let ni = mesh.internal_faces;
    let inlet: Vec<usize> = mesh.inlet_faces().collect();
    // local numbers in the mesh's cell order, so that each section face's
    // owner still precedes its neighbour (the DIC factor wants it)
    let mut cells: Vec<usize> = inlet.iter().map(|&f| mesh.owner[f] as usize).collect();
    cells.sort_unstable();
    cells.dedup();
    let mut local = vec![u32::MAX; mesh.cells()];
    for (i, &c) in cells.iter().enumerate() {
        local[c] = i as u32;
    }
    let n = cells.len();
    let g = FaceGeometry::new(mesh);
    // the section's faces: internal faces between two inlet cells, and the
    // inlet cells' wall faces
    let (mut lat, mut lat_owner, mut lat_neighbour) = (Vec::new(), Vec::new(), Vec::new());
    for f in 0..ni {
        let (o, nb) = (
            local[mesh.owner[f] as usize],
            local[mesh.neighbour[f] as usize],
        );
        if o != u32::MAX && nb != u32::MAX {
            lat.push(f);
            lat_owner.push(o);
            lat_neighbour.push(nb);
        }
    }
    let walls: Vec<usize> = (ni..mesh.faces())
        .filter(|&f| {
            mesh.boundary[f - ni] == Boundary::Wall && local[mesh.owner[f] as usize] != u32::MAX
        })
        .collect();
    if walls.is_empty() || n == 0 {
        return None;
    }
    let mut a = FaceMatrix::zeros(n, lat.len());
    for (i, &f) in lat.iter().enumerate() {
        let d = g.delta_coeff[f];
        a.upper[i] = -d;
        a.lower[i] = -d;
        a.diag[lat_owner[i] as usize] += d;
        a.diag[lat_neighbour[i] as usize] += d;
    }
    for &f in &walls {
        a.diag[local[mesh.owner[f] as usize] as usize] += g.delta_coeff[f];
    }
    let volume: Vec<f64> = cells.iter().map(|&c| mesh.cell_volume_m3[c]).collect();
    let mut u = vec![0.0; n];
    let mut grad = vec![DVec3::ZERO; n];
    let mut b = vec![0.0; n];
    for _ in 0..=NONORTH_PASSES {
        section_gradient(
            mesh,
            &g,
            (&lat, &lat_owner, &lat_neighbour),
            &walls,
            (&local, &volume),
            &u,
            &mut grad,
        );
        b.copy_from_slice(&volume);
        for (i, &f) in lat.iter().enumerate() {
            let (o, nb) = (lat_owner[i] as usize, lat_neighbour[i] as usize);
            let w = g.weight[f];
            let explicit = (grad[o] * w + grad[nb] * (1.0 - w)).dot(g.nonorth[f]);
            b[o] += explicit;
            b[nb] -= explicit;
        }
        a.solve_pcg(
            &lat_owner,
            &lat_neighbour,
            &mut u,
            &b,
            (1e-12, 0.0, 10 * n + 100),
            None,
        );
    }
    if !u.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(
        inlet
            .iter()
            .map(|&f| u[local[mesh.owner[f] as usize] as usize].max(0.0))
            .collect(),
    )
}

/// The Gauss gradient over the section's cells of a field that does not
/// change along the inlet's straight extrusion: its faces along the axis
/// carry the cell's own value, so only the faces between section cells
/// and the wall's (zero) contribute beyond the cell's value.
fn section_gradient(
    mesh: &FvMesh,
    g: &FaceGeometry,
    (lat, owner, neighbour): (&[usize], &[u32], &[u32]),
    walls: &[usize],
    (local, volume): (&[u32], &[f64]),
    u: &[f64],
    out: &mut [DVec3],
) {
    out.iter_mut().for_each(|v| *v = DVec3::ZERO);
    // Σ S (u_f − u_P): the closed cell's Σ S = 0 takes the axial faces'
    // share
    for (i, &f) in lat.iter().enumerate() {
        let (o, n) = (owner[i] as usize, neighbour[i] as usize);
        let w = g.weight[f];
        let uf = w * u[o] + (1.0 - w) * u[n];
        out[o] += mesh.face_area_m2[f] * (uf - u[o]);
        out[n] -= mesh.face_area_m2[f] * (uf - u[n]);
    }
    for &f in walls {
        let o = local[mesh.owner[f] as usize] as usize;
        out[o] -= mesh.face_area_m2[f] * u[o];
    }
    for (v, vol) in out.iter_mut().zip(volume) {
        *v /= *vol;
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use glam::DVec3;

    use super::*;
    use crate::core::config::HexConfig;
    use crate::mesh::hex::{build, tests::ring_set};

    /// A straight duct of elliptic section, semi-axes `a`, `b` mm.
    fn elliptic_duct(a: f64, b: f64) -> FvMesh {
        let sections: Vec<_> = (0..6)
            .map(|r| (DVec3::new(0.0, 0.0, r as f64), DVec3::Z, DVec3::X, a, b))
            .collect();
        let cfg = HexConfig {
            radial_layers: 8,
            ..HexConfig::default()
        };
        FvMesh::from_hex(&build(&ring_set(64, &sections), &cfg).unwrap())
    }

    /// The flow a shape carries through the inlet, m³/s per (Pa/m ÷ Pa·s).
    fn carried(mesh: &FvMesh, shape: &[f64]) -> f64 {
        mesh.inlet_faces()
            .zip(shape)
            .map(|(f, s)| s * mesh.face_area_m2[f].length())
            .sum()
    }

    /// Saint-Venant's ellipse: developed flow `Q = π a³ b³ G / (4 μ (a² +
    /// b²))` for a pressure gradient G, and the centre speed `G a² b² /
    /// (2 μ (a² + b²))`: an elliptic urethra's inlet gets the ellipse's own
    /// profile.
    #[test]
    fn an_elliptic_section_carries_saint_venants_flow() {
        for (a_mm, b_mm) in [(3.0, 3.0), (4.0, 2.0)] {
            let mesh = elliptic_duct(a_mm, b_mm);
            let shape = developed_shape(&mesh).unwrap();
            let (a, b) = (a_mm * 1e-3, b_mm * 1e-3);
            let want = PI * a.powi(3) * b.powi(3) / (4.0 * (a * a + b * b));
            let got = carried(&mesh, &shape);
            assert!(
                ((got - want) / want).abs() < 0.01,
                "{a_mm}×{b_mm} mm: Q {got:.4e} vs {want:.4e} m³/s per unit gradient"
            );
            let peak = shape.iter().cloned().fold(0.0, f64::max);
            let want_peak = a * a * b * b / (2.0 * (a * a + b * b));
            assert!(
                ((peak - want_peak) / want_peak).abs() < 0.02,
                "{a_mm}×{b_mm} mm: centre {peak:.4e} vs {want_peak:.4e} m²"
            );
            assert!(shape.iter().all(|s| *s > 0.0));
        }
    }
}
