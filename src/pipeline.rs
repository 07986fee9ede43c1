//! Running the method on a series folder: intake, the mesher, the sinks.
//! Batch mode reads every slice, then meshes; each ring goes to the ring log
//! the moment the mesher emits it.

use std::path::Path;
use std::time::Instant;

use glam::DVec3;
use ndarray::Array3;

use crate::config::Config;
use crate::error::{Error, Result};
use crate::mesher::{self, MeshResult, Study};
use crate::report::Report;
use crate::series::SeriesInfo;
use crate::sink;

/// Reads every slice of a series into a study. `progress(done, total)`
/// is called after each slice.
///
/// # Errors
/// A slice is missing, unreadable or of the wrong size; the series promises
/// more slices than there are; there are none.
pub fn load_study(
    info: &SeriesInfo,
    t0: Instant,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Study> {
    let present = info.count_present();
    let n = match info.slices {
        Some(want) if present < want => {
            return Err(Error::bad_file(
                info.slice_path(present),
                format!(
                    "missing: the series promises {want} slices but only {present} are present from slice 0"
                ),
            ));
        }
        Some(want) => want,
        None => present,
    };
    if n == 0 {
        return Err(Error::bad_file(
            info.slice_path(0),
            "missing: the series holds no slice",
        ));
    }
    // A slice past a gap in the numbering means one is missing.
    if info.slices.is_none() {
        for k in n + 1..n + 64 {
            if info.slice_path(k).is_file() {
                return Err(Error::bad_file(
                    info.slice_path(n),
                    format!("missing, but {} exists", crate::series::slice_name(k)),
                ));
            }
        }
    }
    let (w, h) = (info.width, info.height);
    let mut mask = Array3::<u8>::zeros((n, h, w));
    let mut arrival_ms = Vec::with_capacity(n);
    for k in 0..n {
        let mut slice = mask.index_axis_mut(ndarray::Axis(0), k);
        let buf = slice
            .as_slice_mut()
            .ok_or_else(|| Error::Study("slice buffer is not contiguous".into()))?;
        info.read_slice(k, buf)?;
        arrival_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        progress(k + 1, n);
    }
    Ok(Study {
        mask,
        spacing_mm: DVec3::from_array(info.spacing_mm),
        arrival_ms,
    })
}

/// What a run produced.
pub struct RunOutcome {
    pub result: MeshResult,
    pub report: Report,
}

/// `lumenmesh mesh`: reads the series, meshes it, writes every output.
pub fn run_batch(
    series_dir: &Path,
    out_dir: &Path,
    cfg: &Config,
    progress: &mut dyn FnMut(&str),
) -> Result<RunOutcome> {
    cfg.validate()?;
    let t0 = Instant::now();
    let info = SeriesInfo::open(series_dir, &cfg.input)?;
    sink::prepare_out_dir(out_dir)?;
    let mut last_pct = usize::MAX;
    let study = load_study(&info, t0, &mut |done, total| {
        let pct = done * 100 / total;
        if pct / 10 != last_pct / 10 || done == total {
            last_pct = pct;
            progress(&format!("reading slices: {done}/{total}"));
        }
    })?;
    let read_ms = t0.elapsed().as_secs_f64() * 1e3;
    progress("meshing");
    let mut log = sink::RingLog::create(&out_dir.join("rings.jsonl"))?;
    let clock = || t0.elapsed().as_secs_f64() * 1e3;
    let result =
        mesher::mesh_study(&study, cfg, &clock, &mut |r| log.append(r)).map_err(|e| match e {
            Error::Study(m) => Error::Study(format!("{}: {m}", series_dir.display())),
            other => other,
        })?;
    drop(log);
    let tw = Instant::now();
    sink::write_mesh_vtk(&out_dir.join("mesh.vtk"), &result.mesh)?;
    sink::write_mesh_stl(&out_dir.join("mesh.stl"), &result.mesh)?;
    sink::write_centerline_vtk(&out_dir.join("centerline.vtk"), &result.rings)?;
    let write_ms = tw.elapsed().as_secs_f64() * 1e3;
    let report = Report::new(
        series_dir.display().to_string(),
        info.spacing_mm,
        &study.arrival_ms,
        cfg.snake.spacing_mm,
        &result,
        read_ms,
        write_ms,
        clock(),
    );
    sink::write_json(&out_dir.join("report.json"), &report)?;
    Ok(RunOutcome { result, report })
}
