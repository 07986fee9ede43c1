//! `--export LIST`: the formats beyond the default outputs, written at the
//! end of a run from the ring log (so in the output frame, mm, unless a
//! format says otherwise): the hexahedral O-grid volume mesh for CFD
//! (`openfoam`, `plot3d`, `vtu`), the quad surface (`vts`, `vtp`, `ply`,
//! `obj`), the per-ring table (`csv`) and the area profile (`plot`).

pub mod csv;
pub mod obj;
pub mod openfoam;
pub mod plot;
pub mod plot3d;
pub mod ply;
mod surface_checks;
#[cfg(test)]
mod surface_fixture;
pub mod vtk;
pub mod vtkxml;
pub mod vtu;

use std::path::Path;
use std::str::FromStr;

use crate::core::error::{Error, Result};
use crate::mesh::ringlog::RingSet;

/// One export format of `--export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Export {
    OpenFoam,
    Plot3d,
    Vtu,
    Vts,
    Vtp,
    Ply,
    Obj,
    Csv,
    Plot,
}

impl Export {
    pub const ALL: [Export; 9] = [
        Export::OpenFoam,
        Export::Plot3d,
        Export::Vtu,
        Export::Vts,
        Export::Vtp,
        Export::Ply,
        Export::Obj,
        Export::Csv,
        Export::Plot,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Export::OpenFoam => "openfoam",
            Export::Plot3d => "plot3d",
            Export::Vtu => "vtu",
            Export::Vts => "vts",
            Export::Vtp => "vtp",
            Export::Ply => "ply",
            Export::Obj => "obj",
            Export::Csv => "csv",
            Export::Plot => "plot",
        }
    }

    /// Whether the format needs the hexahedral volume mesh.
    pub fn needs_hex(self) -> bool {
        matches!(self, Export::OpenFoam | Export::Plot3d | Export::Vtu)
    }
}

impl FromStr for Export {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Export::ALL
            .into_iter()
            .find(|e| e.name() == s.trim())
            .ok_or_else(|| {
                let names: Vec<&str> = Export::ALL.iter().map(|e| e.name()).collect();
                Error::Config(format!(
                    "--export: unknown format {s:?} (known: {})",
                    names.join(", ")
                ))
            })
    }
}

/// Parses a comma-separated `--export` list (duplicates dropped, order kept).
pub fn parse_list(list: &str) -> Result<Vec<Export>> {
    let mut out = Vec::new();
    for item in list.split(',').filter(|s| !s.trim().is_empty()) {
        let e: Export = item.parse()?;
        if !out.contains(&e) {
            out.push(e);
        }
    }
    Ok(out)
}

/// One file (or folder) `--export` wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ExportEntry {
    pub format: &'static str,
    pub path: String,
    pub ms: f64,
    /// For the hex formats: the rings the CFD domain spans (ring-log
    /// indices), the end rings left out and why, and the mesh's quality.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cfd_domain: Option<CfdDomain>,
}

/// The CFD domain a hex export was built on.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CfdDomain {
    #[serde(flatten)]
    pub trim: crate::mesh::hex::domain::DomainTrim,
    pub quality: crate::mesh::hex::HexQuality,
}

impl Export {
    /// What the format is written as, inside the output folder.
    pub fn file_name(self) -> &'static str {
        match self {
            Export::OpenFoam => "openfoam",
            Export::Plot3d => "mesh.p3d",
            Export::Vtu => "mesh.vtu",
            Export::Vts => "surface.vts",
            Export::Vtp => "surface.vtp",
            Export::Ply => "surface.ply",
            Export::Obj => "surface.obj",
            Export::Csv => "rings.csv",
            Export::Plot => "area_profile.svg",
        }
    }
}

/// Writes every export of the list into `out_dir` from the first `count`
/// rings of the ring log (`n` nodes each); the hexahedral mesh is built
/// once for the formats that need it.
pub fn write_all(
    exports: &[Export],
    log: &Path,
    count: usize,
    n: usize,
    out_dir: &Path,
    cfg: &crate::core::config::Config,
) -> Result<Vec<ExportEntry>> {
    if exports.is_empty() {
        return Ok(Vec::new());
    }
    let set = RingSet::from_log(log, count, n)?;
    let mut done = Vec::new();
    let mut hex = None;
    let mut domain = None;
    for &e in exports {
        let t = std::time::Instant::now();
        let path = out_dir.join(e.file_name());
        if e.needs_hex() && hex.is_none() {
            let (h, trim) =
                crate::mesh::hex::domain::build_domain(&set, &cfg.hex, cfg.field.sigma_mm)?;
            tracing::info!(
                "hex mesh built in {:.0} ms",
                t.elapsed().as_secs_f64() * 1e3
            );
            for why in &trim.reasons {
                eprintln!("lumenmesh: CFD domain: {why}: left out");
            }
            domain = Some(CfdDomain {
                trim,
                quality: h.quality(),
            });
            hex = Some(h);
        }
        write_export(e, &set, hex.as_ref(), &path)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        tracing::info!("export {}: {} in {ms:.0} ms", e.name(), path.display());
        done.push(ExportEntry {
            format: e.name(),
            path: path.display().to_string(),
            ms,
            cfd_domain: e.needs_hex().then(|| domain.clone()).flatten(),
        });
    }
    Ok(done)
}

/// Writes one export of `set` (and, for the hex formats, of `hex`) to
/// `path`.
///
/// # Errors
/// A hex format without its hex mesh; the writer's own errors (a ring set
/// it cannot hold, a file that cannot be written).
pub fn write_export(
    e: Export,
    set: &RingSet,
    hex: Option<&crate::mesh::hex::HexMesh>,
    path: &Path,
) -> Result<()> {
    use crate::export::{csv, obj, openfoam, plot, plot3d, ply, vtkxml, vtu};
    let hex = || hex.ok_or_else(|| Error::Study("the hexahedral mesh was not built".into()));
    match e {
        Export::Vts => vtkxml::write_vts(set, path),
        Export::Vtp => vtkxml::write_vtp(set, path),
        Export::Ply => ply::write_ply(set, path),
        Export::Obj => obj::write_obj(set, path),
        Export::Csv => csv::write_csv(set, path),
        Export::Plot => plot::write_plot(set, path),
        Export::OpenFoam => openfoam::write_openfoam(hex()?, path),
        Export::Plot3d => plot3d::write_plot3d(hex()?, path),
        Export::Vtu => vtu::write_vtu(hex()?, path),
    }
}
