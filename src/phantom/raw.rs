//! The raw series writer: a phantom as a series folder (CONTRACTS §1:
//! `series.toml` and `slice_NNNNN.raw`) with its `truth.json`.

use std::io::Write;
use std::path::Path;

use serde::Serialize;

use crate::core::error::{Error, Result};
use crate::intake::decode::Dtype;
use crate::intake::series::slice_name;
use crate::phantom::{PhantomSpec, TubeTruth, encode, render_slice, threshold};

/// The `series.toml` text of a phantom series.
pub fn series_toml(spec: &PhantomSpec) -> String {
    let dtype = match spec.dtype {
        Dtype::U8 => "u8",
        Dtype::U16 => "u16",
        Dtype::I16 => "i16",
    };
    let mut toml = format!(
        "width = {}\nheight = {}\nspacing = [{}, {}, {}]\ndtype = \"{dtype}\"\nslices = {}\n",
        spec.width,
        spec.height,
        spec.spacing_mm[0],
        spec.spacing_mm[1],
        spec.spacing_mm[2],
        spec.slices
    );
    match threshold(spec) {
        Some(t) if t.hi.is_finite() => {
            toml.push_str(&format!("threshold = [{}, {}]\n", t.lo, t.hi));
        }
        Some(t) => toml.push_str(&format!("threshold = {}\n", t.lo)),
        None => {}
    }
    toml
}

/// Dense truth written beside a phantom series.
#[derive(Debug, Serialize)]
pub struct TruthFile<'a> {
    pub spec: &'a PhantomSpec,
    /// The frame every point below is in (the series' own: the outputs of
    /// meshing it are in the same frame).
    pub frame: &'a str,
    /// Centerline inside the volume, every 0.5 mm, mm.
    pub centerline: Vec<[f64; 3]>,
    /// Equivalent radius sqrt(a·b) per centerline point, mm.
    pub radius: Vec<f64>,
    /// Semi-axes (along the frame's n1, n2) per centerline point, mm.
    pub semi_axes: Vec<[f64; 2]>,
    pub narrowest: Narrowest,
    /// The pelvis preset's bladder neck, where the centerline above starts
    /// (the tube runs on into the bladder), mm; `null` for the others.
    pub bladder_neck: Option<[f64; 3]>,
    /// The pelvis preset's bones: name, axis ends (mm), outer radius and
    /// cortex (mm).
    pub bones: Vec<TruthBone>,
}

#[derive(Debug, Serialize)]
pub struct TruthBone {
    pub name: &'static str,
    pub from: [f64; 3],
    pub to: [f64; 3],
    pub radius_mm: f64,
    pub cortex_mm: f64,
}

#[derive(Debug, Serialize)]
pub struct Narrowest {
    pub point: [f64; 3],
    pub area_mm2: f64,
}

/// Writes a phantom series folder (`series.toml`, slices) and `truth.json`
/// into `dir`, calling `progress(k)` after each slice.
pub fn write_series(
    spec: &PhantomSpec,
    dir: &Path,
    progress: &mut dyn FnMut(usize),
) -> Result<TubeTruth> {
    let truth = TubeTruth::new(spec);
    write_series_of(spec, &truth, dir, progress)?;
    Ok(truth)
}

/// Writes the series folder and `truth.json` of a given tube (see
/// [`TubeTruth::from_path`]) in the volume of `spec`.
pub fn write_series_of(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    dir: &Path,
    progress: &mut dyn FnMut(usize),
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let toml = series_toml(spec);
    let p = dir.join("series.toml");
    std::fs::write(&p, toml).map_err(|e| Error::io(&p, e))?;
    let mut vals = Vec::new();
    let mut bytes = Vec::with_capacity(spec.width * spec.height * 2);
    for k in 0..spec.slices {
        render_slice(spec, truth, k, &mut vals);
        encode(spec, &vals, &mut bytes);
        let tmp = dir.join(format!("{}.tmp", slice_name(k)));
        let fin = dir.join(slice_name(k));
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        f.write_all(&bytes).map_err(|e| Error::io(&tmp, e))?;
        drop(f);
        std::fs::rename(&tmp, &fin).map_err(|e| Error::io(&fin, e))?;
        progress(k);
    }
    write_truth(spec, truth, dir, &crate::core::frame::WorldFrame::voxel())
}

/// Writes `DIR/truth.json`: the phantom's dense analytic truth, its points
/// mapped into `frame` (the frame the phantom's series is written in).
pub fn write_truth(
    spec: &PhantomSpec,
    truth: &TubeTruth,
    dir: &Path,
    frame: &crate::core::frame::WorldFrame,
) -> Result<()> {
    let (s0, s1) = truth.inside_s_mm;
    let mut centerline = Vec::new();
    let mut radius = Vec::new();
    let mut semi_axes = Vec::new();
    for t in truth
        .samples
        .iter()
        .filter(|t| t.s_mm >= s0 && t.s_mm <= s1)
        .step_by(10)
    {
        centerline.push(frame.point(t.pos).to_array());
        radius.push((t.a_mm * t.b_mm).sqrt());
        semi_axes.push([t.a_mm, t.b_mm]);
    }
    let nw = truth.narrowest();
    let file = TruthFile {
        spec,
        frame: &frame.name,
        centerline,
        radius,
        semi_axes,
        narrowest: Narrowest {
            point: frame.point(truth.samples[nw].pos).to_array(),
            area_mm2: truth.area_at(nw),
        },
        bladder_neck: truth
            .pelvis
            .as_ref()
            .map(|p| frame.point(p.bladder.neck_mm()).to_array()),
        bones: truth.pelvis.as_ref().map_or(Vec::new(), |p| {
            p.bones
                .iter()
                .map(|b| TruthBone {
                    name: b.name,
                    from: frame.point(glam::DVec3::from_array(b.from_mm)).to_array(),
                    to: frame.point(glam::DVec3::from_array(b.to_mm)).to_array(),
                    radius_mm: b.radius_mm,
                    cortex_mm: b.cortex_mm,
                })
                .collect()
        }),
    };
    let p = dir.join("truth.json");
    let text =
        serde_json::to_string_pretty(&file).map_err(|e| Error::bad_file(&p, e.to_string()))?;
    std::fs::write(&p, text).map_err(|e| Error::io(&p, e))?;
    Ok(())
}
