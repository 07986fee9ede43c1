//! Pelvic CT (the `pelvis` preset): the urethra found among bones whose
//! marrow lies inside the contrast window and below a contrast-filled
//! bladder, automatically and by a seed, and meshed within the core
//! accuracy bounds from the bladder neck on; where the rules cannot
//! decide, an error that lists the candidates. Ground truth: the
//! phantom's own analytic tube and anatomy.

use glam::DVec3;
use lumenmesh::phantom::evaluate::{BOUNDS, evaluate};
use lumenmesh::phantom::{self, PhantomSpec, Preset, TubeTruth};
use lumenmesh::{Config, Dtype, MeshResult, mesh_study};

/// The pelvis at `spacing_mm`, seed `seed` (which moves the neck), noise
/// `noise_hu`, meshed in memory with `cfg`.
fn pelvis(
    spacing_mm: [f64; 3],
    seed: u64,
    noise_hu: f64,
    cfg: &Config,
) -> (lumenmesh::Result<MeshResult>, TubeTruth) {
    let extent = [153.0, 125.0, 100.0];
    let mut spec = PhantomSpec::sized(Preset::Pelvis, spacing_mm, Dtype::I16, extent);
    spec.seed = seed;
    spec.noise_hu = noise_hu;
    let (study, truth) = phantom::study(&spec, &cfg.input);
    (mesh_study(&study, cfg), truth)
}

/// The chosen candidate of a result and why.
fn chosen(r: &MeshResult) -> (&lumenmesh::CandidateInfo, String) {
    let c = r
        .selection
        .iter()
        .find(|c| matches!(c.standing, lumenmesh::Standing::Chosen(_)))
        .expect("a chosen candidate");
    let why = match &c.standing {
        lumenmesh::Standing::Chosen(w) => w.clone(),
        _ => unreachable!(),
    };
    (c, why)
}

fn assert_accurate(r: &MeshResult, truth: &TubeTruth, what: &str) {
    let acc = evaluate(r, truth);
    let missed: Vec<&str> = BOUNDS
        .iter()
        .filter(|b| !b.met_by(&acc))
        .map(|b| b.name)
        .collect();
    assert!(missed.is_empty(), "{what}: misses {missed:?}: {acc:#?}");
    // the narrowest ring is the prostatic narrowing, not the bladder neck
    assert!(
        acc.narrowest_offset_mm <= 2.0,
        "{what}: narrowest ring {:.1} mm off",
        acc.narrowest_offset_mm
    );
}

/// Without a seed: the bones (their marrow in the window) are dropped as
/// too wide, the bladder too, and the tube leaving the bladder at its neck
/// is chosen and meshed from there, on three spacings and noise levels,
/// and on four phantoms where the choice or the funnel went wrong, found
/// by a sweep of 120 seeds over random spacings (0.5–0.8 mm in-plane,
/// 0.6–1.5 mm slices) and noise (10–25 HU):
/// - seed 118: the band of partial volume on a femoral shaft's cortex
///   (cortex against tissue, inside the window) made a thin tube through
///   every slice, its rim 43 % bright, and the framing rule meshed it as
///   the urethra (centre error 47 mm) while the rim rule still asked for
///   more than half;
/// - seeds 152, 198, 202: the urethra narrows right after the neck, so
///   its mean section over its first two widths was small and its full
///   sections next to the neck (28 mm² where the mean's 1.4 times was
///   27.7) were left out as the bladder's funnel: coverage 0.92–0.93.
#[test]
fn the_urethra_is_found_below_the_bladder_among_bones() {
    let cfg = Config::default();
    for (spacing, seed, noise) in [
        ([0.6, 0.6, 1.0], 1, 20.0),
        ([0.5, 0.5, 0.8], 7, 12.0),
        ([0.7, 0.7, 1.25], 42, 25.0),
        ([0.79655, 0.766488203, 1.40613], 118, 23.1085),
        ([0.5072, 0.50334528, 1.45122], 152, 10.7305),
        ([0.66362, 0.6564130867999999, 1.37166], 198, 17.4355),
        ([0.62057, 0.6106532913999999, 1.2606], 202, 24.847),
    ] {
        let what = format!("{spacing:?} seed {seed} noise {noise} HU");
        let (r, truth) = pelvis(spacing, seed, noise, &cfg);
        let r = r.unwrap_or_else(|e| panic!("{what}: {e}"));
        let (c, why) = chosen(&r);
        assert!(why.contains("neck"), "{what}: chosen because {why}");
        // its extent in slices runs to where its tracking ended
        let last_z = r.rings.last().expect("rings").center.z;
        assert!(
            c.last_slice as f64 >= last_z / spacing[2] - 1.0,
            "{what}: last slice {} but rings reach z {last_z:.1} mm",
            c.last_slice
        );
        let neck_true = truth.pelvis.as_ref().unwrap().bladder.neck_mm();
        let neck = DVec3::from_array(c.bladder_neck.expect("a neck"));
        assert!(
            (neck - neck_true).length() <= 3.0,
            "{what}: neck {neck} vs {neck_true}"
        );
        let dropped_wide = r
            .selection
            .iter()
            .filter(
                |c| matches!(&c.standing, lumenmesh::Standing::Dropped(w) if w.contains("wider")),
            )
            .count();
        assert!(
            dropped_wide >= 3,
            "{what}: the femurs and sacrum: {:#?}",
            r.selection
        );
        assert_accurate(&r, &truth, &what);
    }
}

/// A narrow bone through every slice, centred enough in the field of view
/// to pass for a study framed on the urethra and no wider than one (a
/// coccyx-like shaft: marrow 3 mm in radius): its marrow lies in the
/// window, but its rim is cortex, brighter than the window, so it is
/// dropped as bone from its first slice and the urethra below the bladder
/// is still the one meshed, within the accuracy bounds — at 0.6 mm pixels
/// and at 0.3 mm, where the smoothed region's edge lies pixels inside the
/// raw one. Every candidate
/// reports its mean intensity and bright rim: the shaft's is its marrow's
/// HU raised by the partial volume of its cortex (nearer the marrow than
/// the window's top), the urethra's its contrast's lowered by that of soft
/// tissue. A seed on the shaft overrides the rim rule: the user has said
/// which structure it is.
#[test]
fn a_narrow_centred_bone_is_told_from_the_urethra_by_its_cortex() {
    for spacing in [[0.6, 0.6, 1.0], [0.3, 0.3, 1.0]] {
        narrow_shaft_case(spacing, None);
    }
    narrow_shaft_case([0.6, 0.6, 1.0], Some(50.0));
}

/// The pelvis at `spacing` with the narrow shaft, meshed without a seed
/// or (`seed_z_mm`) seeded on the shaft at that height.
fn narrow_shaft_case(spacing: [f64; 3], seed_z_mm: Option<f64>) {
    let mut cfg = Config::default();
    let extent = [153.0, 125.0, 100.0];
    let mut spec = PhantomSpec::sized(Preset::Pelvis, spacing, Dtype::I16, extent);
    spec.seed = 5;
    spec.noise_hu = 20.0;
    let mut truth = TubeTruth::new(&spec);
    let pelvis = truth.pelvis.as_mut().unwrap();
    let neck = pelvis.bladder.neck_mm();
    let shaft = lumenmesh::phantom::pelvis::Bone {
        name: "narrow_shaft",
        from_mm: [neck.x + 36.0, neck.y + 6.0, -5.0],
        to_mm: [neck.x + 36.0, neck.y + 6.0, extent[2] + 5.0],
        radius_mm: 4.5,
        cortex_mm: 1.5,
    };
    pelvis.bones.push(shaft);
    cfg.input.seed = seed_z_mm.map(|z| [shaft.from_mm[0], shaft.from_mm[1], z]);
    let what = format!("narrow shaft, {spacing:?}, seed {:?}", cfg.input.seed);
    let study = phantom::study_of(&spec, &truth, &cfg.input);
    let r = mesh_study(&study, &cfg).unwrap_or_else(|e| panic!("{what}: {e}"));
    let (c, why) = chosen(&r);
    let at_shaft = |c: &lumenmesh::CandidateInfo| {
        (c.start[0] - shaft.from_mm[0]).abs() < 2.0 && (c.start[1] - shaft.from_mm[1]).abs() < 2.0
    };
    if seed_z_mm.is_some() {
        assert!(why.contains("seed") && at_shaft(c), "{what}: chosen {c:#?}");
        return;
    }
    assert!(
        why.contains("neck"),
        "{what}: chosen because {why}: {:#?}",
        r.selection
    );
    let shaft_c = r
        .selection
        .iter()
        .find(|c| at_shaft(c))
        .expect("the shaft is a candidate");
    assert_eq!(shaft_c.start_slice, 0);
    assert!(
        matches!(&shaft_c.standing, lumenmesh::Standing::Dropped(w) if w.contains("rim")),
        "{what}: {shaft_c:#?}"
    );
    let marrow = shaft_c.mean_intensity.expect("a mean intensity");
    let marrow_hu = lumenmesh::phantom::pelvis::MARROW_HU;
    let top = lumenmesh::phantom::PELVIS_WINDOW_HI_HU;
    assert!(
        marrow >= marrow_hu - 10.0 && marrow < 0.5 * (marrow_hu + top),
        "{what}: marrow mean {marrow} HU"
    );
    let urethra = c.mean_intensity.expect("a mean intensity");
    let lumen = lumenmesh::phantom::LUMEN_HU;
    assert!(
        urethra <= lumen + 10.0 && urethra >= 0.8 * lumen,
        "{what}: urethra mean {urethra} HU"
    );
    assert!(c.bright_rim.unwrap() < 0.1, "{what}: {c:#?}");
    assert!(shaft_c.bright_rim.unwrap() > 0.9, "{what}: {shaft_c:#?}");
    for c in &r.selection {
        assert!(
            c.mean_intensity.is_some() && c.bright_rim.is_some(),
            "{what}: {c:#?}"
        );
    }
    assert_accurate(&r, &truth, &what);
}

/// With a seed anywhere along the urethra (here two thirds down it), that
/// tube is meshed from its start; a seed on a femoral shaft, which is no
/// tube of a urethra's width, stops the run with the candidates listed.
#[test]
fn a_seed_picks_the_tube_it_lies_on() {
    let mut cfg = Config::default();
    let (_, truth) = pelvis([0.6, 0.6, 1.0], 3, 20.0, &cfg);
    let (s0, s1) = truth.inside_s_mm;
    let on = truth
        .samples
        .iter()
        .find(|t| t.s_mm >= s0 + 0.66 * (s1 - s0))
        .unwrap()
        .pos;
    cfg.input.seed = Some((on + DVec3::new(1.0, -1.0, 0.5)).to_array());
    let (r, truth) = pelvis([0.6, 0.6, 1.0], 3, 20.0, &cfg);
    let r = r.unwrap_or_else(|e| panic!("seeded: {e}"));
    let (_, why) = chosen(&r);
    assert!(why.contains("seed"), "chosen because {why}");
    assert_accurate(&r, &truth, "seeded");
    let femur = truth.pelvis.as_ref().unwrap().bones[0];
    cfg.input.seed = Some([femur.from_mm[0], femur.from_mm[1], 50.0]);
    let Err(err) = pelvis([0.6, 0.6, 1.0], 3, 20.0, &cfg).0 else {
        panic!("a seed on a femoral shaft gave a mesh");
    };
    let text = err.to_string();
    assert!(
        text.contains("--seed") && text.contains("candidate"),
        "{text}"
    );
}

/// The seed is in the output frame: a DICOM pelvis (patient LPS, a
/// non-zero origin) seeded on its urethra from its own truth.json (in the
/// same frame) meshes that tube, and `report.json` says the seed chose it.
#[test]
fn a_seed_in_patient_coordinates_picks_the_urethra_of_a_dicom_study() {
    use std::process::Command;
    let dir = tempfile::tempdir().unwrap();
    let dcm = dir.path().join("dcm");
    let bin = env!("CARGO_BIN_EXE_lumenmesh");
    let ok = |args: &[&str]| {
        let o = Command::new(bin).args(args).output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
    ok(&[
        "phantom",
        "pelvis",
        "--out",
        &p(&dcm),
        "--format",
        "dicom",
        "--slices",
        "70",
        "--origin-mm=-120.5,80.25,-400",
    ]);
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dcm.join("truth.json")).unwrap()).unwrap();
    let line = truth["centerline"].as_array().unwrap();
    let at = &line[2 * line.len() / 3];
    let seed = format!(
        "--seed={},{},{}",
        at[0].as_f64().unwrap(),
        at[1].as_f64().unwrap(),
        at[2].as_f64().unwrap()
    );
    let out = dir.path().join("out");
    ok(&[
        "mesh",
        &p(&dcm),
        "--out",
        &p(&out),
        "--threshold",
        "165:800",
        &seed,
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let chosen: Vec<_> = report["selection"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["state"] == "chosen")
        .collect();
    assert_eq!(chosen.len(), 1, "{report:#}");
    assert!(
        chosen[0]["why"].as_str().unwrap().contains("seed"),
        "{:?}",
        chosen[0]
    );
    assert!(report["seed"].is_array());
    // its rings lie on the true centre line (LPS)
    let pts: Vec<[f64; 3]> = line
        .iter()
        .map(|v| {
            [
                v[0].as_f64().unwrap(),
                v[1].as_f64().unwrap(),
                v[2].as_f64().unwrap(),
            ]
        })
        .collect();
    for r in report["rings"].as_array().unwrap() {
        let c: Vec<f64> = r["center"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let d = pts
            .iter()
            .map(|q| ((q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2) + (q[2] - c[2]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!(d < 1.0, "ring at {c:?} is {d:.2} mm from the urethra");
    }
}
