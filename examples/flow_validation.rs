//! Verification of the laminar solver on a straight pipe, the way CFD
//! people do it: the pressure drop against Hagen–Poiseuille (computed from
//! the mesh's own section areas) on three O-grids, each twice as fine
//! across as the last, then the observed order of convergence and Roache's
//! grid convergence index (GCI, safety factor 1.25) of the finest level,
//! all of the ratio Δp / Hagen–Poiseuille. The inlet carries the section's
//! discrete developed profile (`developed_inlet`), so the pipe needs no
//! development length.
//!
//! `cargo run --release --example flow_validation [RE]` (default Re 100;
//! D 6 mm, L 30 mm, μ 1 mPa·s, ρ 1000 kg/m³, the developed inlet profile).

use std::time::Instant;

use lumenmesh::{FlowState, FvMesh, HexConfig, LaminarCase, Scheme, hex, phantom, solve};

/// One refinement level: nodes per ring, radial layers, rings.
struct Level {
    nodes: usize,
    layers: usize,
    rings: usize,
}

fn main() {
    let re: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(100.0);
    let (radius_mm, len_mm, rho, mu) = (3.0, 30.0, 1000.0, 1e-3);
    let levels = [
        Level {
            nodes: 16,
            layers: 4,
            rings: 16,
        },
        Level {
            nodes: 32,
            layers: 8,
            rings: 31,
        },
        Level {
            nodes: 64,
            layers: 16,
            rings: 61,
        },
    ];
    println!(
        "Re {re}: straight pipe D {} mm, L {len_mm} mm",
        2.0 * radius_mm
    );
    println!(
        "{:>6} {:>8} {:>8} {:>12} {:>12} {:>8} {:>6} {:>7}",
        "across", "cells", "iters", "dp_pa", "hp_pa", "err_%", "conv", "wall_s"
    );
    let mut dps = Vec::new();
    for lv in &levels {
        let t = Instant::now();
        let set = phantom::pipe_rings(lv.nodes, lv.rings, radius_mm, len_mm);
        let cfg = HexConfig {
            radial_layers: lv.layers,
            ..HexConfig::default()
        };
        let mesh = match hex::build(&set, &cfg) {
            Ok(h) => FvMesh::from_hex(&h),
            Err(e) => {
                eprintln!("flow_validation: {e}");
                std::process::exit(1);
            }
        };
        let area = lumenmesh::ring_areas_m2(&mesh);
        let mid = lv.rings / 2;
        let u_mean = re * mu / (rho * 2.0 * radius_mm * 1e-3);
        let q = u_mean * area[mid];
        let case = LaminarCase {
            mesh: &mesh,
            density_kg_m3: rho,
            viscosity_pa_s: mu,
            inlet_velocity_m_s: lumenmesh::developed_inlet(&mesh, &set, q),
            scheme: Scheme::LinearUpwind,
            relax_velocity: 0.7,
            relax_pressure: 0.3,
            tolerance: 1e-5,
            max_iterations: 20_000,
        };
        let mut st = FlowState::at_rest(&mesh);
        let conv = solve(&case, &mut st, &mut |_, _, _, _| {});
        let p = lumenmesh::ring_pressures(&mesh, &st);
        // the middle half of the pipe: away from the inlet and outlet
        let (a, b) = (lv.rings / 4, lv.rings - 1 - lv.rings / 4);
        let length_m = (b - a) as f64 * len_mm / (lv.rings - 1) as f64 * 1e-3;
        let mean_area = area[a..=b].iter().sum::<f64>() / (b - a + 1) as f64;
        let hp = 8.0 * std::f64::consts::PI * mu * q * length_m / (mean_area * mean_area);
        // per unit length, so that levels compare
        let dp = p[a] - p[b];
        dps.push((dp / length_m, hp / length_m));
        println!(
            "{:>6} {:>8} {:>8} {:>12.6} {:>12.6} {:>+8.3} {:>6} {:>7.1}",
            lv.nodes / 4 + 2 * lv.layers,
            mesh.cells(),
            conv.iterations,
            dp,
            hp,
            100.0 * (dp - hp) / hp,
            conv.converged,
            t.elapsed().as_secs_f64()
        );
    }
    // observed order and GCI of the ratio Δp / Hagen–Poiseuille (each
    // level against its own section's areas) from the three levels
    // (refinement ratio 2)
    let ratio: Vec<f64> = dps.iter().map(|(dp, hp)| dp / hp).collect();
    let (f3, f2, f1) = (ratio[0], ratio[1], ratio[2]);
    let spread = 100.0 * ratio.iter().map(|r| (r - 1.0).abs()).fold(0.0, f64::max);
    if (f3 - f2) * (f2 - f1) <= 0.0 {
        println!(
            "Δp/HP oscillates with refinement (no observed order); largest error {spread:.3} %"
        );
        return;
    }
    let order = ((f3 - f2) / (f2 - f1)).abs().ln() / 2f64.ln();
    let gci = 1.25 * ((f2 - f1) / f1).abs() / (2f64.powf(order) - 1.0);
    println!(
        "observed order {order:.2}; GCI (fine) {:.3} %; Richardson extrapolation of Δp/HP {:.5}; largest error {spread:.3} %",
        100.0 * gci,
        f1 + (f1 - f2) / (2f64.powf(order) - 1.0),
    );
}
