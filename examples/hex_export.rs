//! Builds the hexahedral O-grid mesh from a finished run's ring log and
//! writes its CFD exports beside it, until `lumenmesh mesh --export` does:
//!
//! `cargo run --release --example hex_export -- OUT [KEY=VALUE …]`
//!
//! reads `OUT/rings.jsonl` (every complete line; N from the first ring),
//! writes `OUT/openfoam/` (case folder, metres), `OUT/mesh.p3d` (Plot3D,
//! mm) and `OUT/mesh.vtu` (mm), and prints one JSON object: counts, volume,
//! quality figures and the time of each step. `KEY=VALUE` set `HexConfig`
//! fields (e.g. `radial_layers=10 wall_growth=1.2`).

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use lumenmesh::hex::build;
use lumenmesh::{Export, HexConfig, RingSet, write_export};

fn run(args: &[String]) -> lumenmesh::Result<serde_json::Value> {
    let Some(out) = args.first() else {
        return Err(lumenmesh::Error::Config(
            "usage: hex_export OUT [KEY=VALUE …]".into(),
        ));
    };
    let out = Path::new(out);
    let toml_text: String = args[1..].iter().map(|kv| format!("{kv}\n")).collect();
    let params: HexConfig = toml::from_str(&toml_text)
        .map_err(|e| lumenmesh::Error::Config(format!("hex parameters: {e}")))?;
    let log = out.join("rings.jsonl");
    let text = std::fs::read_to_string(&log).map_err(|e| lumenmesh::Error::io(&log, e))?;
    // Complete lines only: a line without its newline is torn.
    let count = text.matches('\n').count();
    let n = text
        .lines()
        .next()
        .and_then(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .and_then(|v| v["nodes"].as_array().map(Vec::len))
        .unwrap_or(100);
    let t = Instant::now();
    let set = RingSet::from_log(&log, count, n)?;
    let read_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let hex = build(&set, &params)?;
    let build_ms = t.elapsed().as_secs_f64() * 1e3;
    hex.sanity_check().map_err(lumenmesh::Error::Study)?;
    let timed = |f: &dyn Fn() -> lumenmesh::Result<()>| -> lumenmesh::Result<f64> {
        let t = Instant::now();
        f()?;
        Ok(t.elapsed().as_secs_f64() * 1e3)
    };
    let write = |e: Export| write_export(e, &set, Some(&hex), &out.join(e.file_name()));
    let openfoam_ms = timed(&|| write(Export::OpenFoam))?;
    let plot3d_ms = timed(&|| write(Export::Plot3d))?;
    let vtu_ms = timed(&|| write(Export::Vtu))?;
    let q = hex.quality();
    let where_is = |c: u32| {
        let c = c as usize;
        serde_json::json!({
            "cell": c,
            "band": c / hex.cells_per_section,
            "block": hex.blocks[hex.cell_block[c] as usize].name,
            "wall_layer": hex.cells[c].iter().map(|&v| hex.wall_layer[v as usize]).min(),
        })
    };
    Ok(serde_json::json!({
        "rings": hex.rings,
        "nodes_per_ring": n,
        "points": hex.points.len(),
        "cells": hex.cells.len(),
        "cells_per_section": hex.cells_per_section,
        "internal_faces": hex.internal_face_count(),
        "volume_mm3": hex.volume_mm3(),
        "max_non_orthogonality_deg": q.max_non_orthogonality_deg,
        "max_wall_edge_angle_deg": q.max_wall_edge_angle_deg,
        "min_corner_jacobian_mm3": q.min_corner_jacobian_mm3,
        "worst_non_orthogonal_cell": where_is(q.worst_non_orthogonal_cell),
        "worst_wall_cell": where_is(q.worst_wall_cell),
        "params": params,
        "ms": {
            "read": read_ms,
            "build": build_ms,
            "openfoam": openfoam_ms,
            "plot3d": plot3d_ms,
            "vtu": vtu_ms,
        },
    }))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(v) => {
            println!("{v}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("hex_export: error: {e}");
            ExitCode::FAILURE
        }
    }
}
