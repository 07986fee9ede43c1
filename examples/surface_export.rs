//! Writes the surface and table exports of a finished run from its ring
//! log, and times each writer:
//! `cargo run --release --example surface_export OUT [vts,vtp,ply,obj,csv,plot]`.
//! OUT is a `lumenmesh mesh` output folder (rings.jsonl, report.json); the
//! files go beside them under the names `--export` uses.

use std::path::Path;
use std::time::Instant;

use lumenmesh::{RingSet, write_export};

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("surface_export: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> lumenmesh::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let Some(out) = args.get(1) else {
        return Err(lumenmesh::Error::Config(
            "usage: surface_export OUT [vts,vtp,ply,obj,csv,plot]".into(),
        ));
    };
    let out = Path::new(out);
    let list = args
        .get(2)
        .map_or("vts,vtp,ply,obj,csv,plot", |s| s.as_str());
    let formats = lumenmesh::parse_list(list)?;

    let log = out.join("rings.jsonl");
    let text = std::fs::read_to_string(&log).map_err(|e| lumenmesh::Error::io(&log, e))?;
    // complete lines only: a last line without its newline is torn
    let count = text.matches('\n').count();
    let report = out.join("report.json");
    let n = std::fs::read_to_string(&report)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["nodes_per_ring"].as_u64())
        .map_or(100, |n| n as usize);

    let t = Instant::now();
    let set = RingSet::from_log(&log, count, n)?;
    println!(
        "read {count} rings x {n} nodes in {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    for e in formats {
        let path = out.join(e.file_name());
        if e.needs_hex() {
            println!("{}: not a surface or table export, skipped", e.name());
            continue;
        }
        let t = Instant::now();
        write_export(e, &set, None, &path)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
        println!(
            "{:5} {:>9.2} ms {:>10} bytes  {}",
            e.name(),
            ms,
            bytes,
            path.display()
        );
    }
    Ok(())
}
