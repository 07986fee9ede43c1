//! The NIfTI reader on volumes the writer makes: frames, scaling, byte
//! orders, and bad files.

use super::*;
use crate::intake::nifti::*;
use crate::phantom::fixtures;
use glam::DQuat;

const ORIGIN: [f64; 3] = fixtures::ORIGIN_MM;

/// The writers' small phantom, not square (rows and columns told apart).
fn small_spec(dtype: Dtype) -> PhantomSpec {
    fixtures::small_spec(48, 40, dtype)
}

fn assert_matches_phantom(v: &NiftiVolume, spec: &PhantomSpec, truth: &TubeTruth) {
    assert_eq!(v.dims, [spec.width, spec.height, spec.slices]);
    let mut vals = Vec::new();
    for k in 0..spec.slices {
        render_slice(spec, truth, k, &mut vals);
        for (p, (&want, &got)) in vals.iter().zip(v.slice(k)).enumerate() {
            assert_eq!(got as f64, want.round(), "slice {k} voxel {p}");
        }
    }
}

fn read_err(path: &Path) -> String {
    match read(path) {
        Ok(v) => panic!("read accepted a bad file ({:?})", v.dims),
        Err(e) => e.to_string(),
    }
}

/// Overwrites bytes of an uncompressed file.
fn patch(path: &Path, at: usize, bytes: &[u8]) {
    let mut b = std::fs::read(path).unwrap();
    b[at..at + bytes.len()].copy_from_slice(bytes);
    std::fs::write(path, b).unwrap();
}

#[test]
fn a_phantom_reads_back_as_nii_and_nii_gz() {
    let dir = tempfile::tempdir().unwrap();
    let spec = small_spec(Dtype::I16);
    let truth = TubeTruth::new(&spec);
    for name in ["ct.nii", "ct.nii.gz"] {
        let path = dir.path().join(name);
        write_phantom(&spec, &truth, &path, ORIGIN).unwrap();
        let v = read(&path).unwrap();
        assert_eq!(v.stored, NiftiDtype::I16);
        for (a, b) in v.spacing_mm.iter().zip(spec.spacing_mm) {
            assert!((a - b).abs() < 1e-6, "{:?}", v.spacing_mm);
        }
        // float32 in the header: -120.3 is kept to ~1e-5 mm
        assert!((v.frame.origin_mm - DVec3::from_array(ORIGIN)).length() < 1e-4);
        let flip = DMat3::from_diagonal(DVec3::new(-1.0, -1.0, 1.0));
        assert!(v.frame.rotation.abs_diff_eq(flip, 1e-7));
        assert!(v.frame.name.contains("sform"));
        assert!(!v.frame.mirrors());
        assert_matches_phantom(&v, &spec, &truth);
    }
    let plain = std::fs::metadata(dir.path().join("ct.nii")).unwrap().len();
    let packed = std::fs::metadata(dir.path().join("ct.nii.gz"))
        .unwrap()
        .len();
    assert!(packed < plain);
}

#[test]
fn masks_and_scaled_u16_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_spec(Dtype::U8);
    spec.slices = 10;
    let truth = TubeTruth::new(&spec);
    let path = dir.path().join("mask.nii.gz");
    write_phantom(&spec, &truth, &path, ORIGIN).unwrap();
    let v = read(&path).unwrap();
    assert_eq!(v.stored, NiftiDtype::U8);
    assert!(v.data.iter().all(|&x| x == 0.0 || x == 255.0));
    assert!(v.data.contains(&255.0));
    assert_matches_phantom(&v, &spec, &truth);

    spec.dtype = Dtype::U16;
    let path = dir.path().join("ct16.nii");
    write_phantom(&spec, &truth, &path, ORIGIN).unwrap();
    let v = read(&path).unwrap();
    assert_eq!(v.stored, NiftiDtype::U16);
    assert_matches_phantom(&v, &spec, &truth);
}

#[test]
fn the_qform_gives_the_same_frame_and_any_rigid_frame_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_spec(Dtype::I16);
    spec.slices = 5;
    let truth = TubeTruth::new(&spec);
    let turn = DMat3::from_quat(DQuat::from_axis_angle(
        DVec3::new(1.0, -2.0, 0.5).normalize(),
        2.5,
    ));
    let mirrored = DMat3::from_cols(turn.x_axis, turn.y_axis, -turn.z_axis);
    for rot in [turn, mirrored] {
        let frame = WorldFrame {
            name: String::new(),
            rotation: rot,
            origin_mm: DVec3::new(12.5, -30.0, 7.25),
        };
        let path = dir.path().join("oblique.nii");
        write_phantom_in(&spec, &truth, &path, &frame).unwrap();
        let v = read(&path).unwrap();
        assert!(
            v.frame.rotation.abs_diff_eq(rot, 1e-6),
            "{:?}",
            v.frame.rotation
        );
        assert!((v.frame.origin_mm - frame.origin_mm).length() < 1e-5);
        assert_eq!(v.frame.mirrors(), rot.determinant() < 0.0);
        // sform_code = 0: the qform says the same
        patch(&path, 254, &0i16.to_le_bytes());
        let q = read(&path).unwrap();
        assert!(q.frame.name.contains("qform"));
        assert!(
            q.frame.rotation.abs_diff_eq(rot, 1e-6),
            "{:?}",
            q.frame.rotation
        );
        assert!((q.frame.origin_mm - frame.origin_mm).length() < 1e-5);
        for (a, b) in q.spacing_mm.iter().zip(spec.spacing_mm) {
            assert!((a - b).abs() < 1e-6);
        }
        // neither: the bare grid
        patch(&path, 252, &0i16.to_le_bytes());
        let g = read(&path).unwrap();
        assert!(g.frame.rotation.abs_diff_eq(DMat3::IDENTITY, 0.0));
        assert_eq!(g.frame.origin_mm, DVec3::ZERO);
    }
}

#[test]
fn scaling_big_endian_and_float_voxels_decode() {
    let dir = tempfile::tempdir().unwrap();
    let frame = WorldFrame::voxel();
    let vals: Vec<f32> = vec![-1.5, 0.0, 2.25, 1e6, f32::NAN, 7.0];
    let layout = NiftiLayout {
        dims: [3, 2, 1],
        spacing_mm: [0.5, 0.75, 2.0],
        frame: &frame,
        stored: NiftiDtype::F32,
        scl_slope: 2.0,
        scl_inter: 10.0,
        big_endian: true,
        description: "test",
    };
    let path = dir.path().join("be.nii");
    write_volume(&path, &layout, &mut |_, b| {
        for v in &vals {
            b.extend_from_slice(&v.to_be_bytes());
        }
    })
    .unwrap();
    let v = read(&path).unwrap();
    assert_eq!(v.dims, [3, 2, 1]);
    assert_eq!(v.spacing_mm, [0.5, 0.75, 2.0]);
    for (got, want) in v.data.iter().zip(&vals) {
        if want.is_nan() {
            assert!(got.is_nan());
        } else {
            assert_eq!(*got, want * 2.0 + 10.0);
        }
    }
}

#[test]
fn bad_files_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_spec(Dtype::I16);
    spec.slices = 6;
    let truth = TubeTruth::new(&spec);
    let good = dir.path().join("good.nii");
    write_phantom(&spec, &truth, &good, ORIGIN).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let case = |name: &str, b: &[u8], expect: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, b).unwrap();
        let msg = read_err(&p);
        assert!(msg.contains(name), "{msg}");
        assert!(msg.contains(expect), "{name}: {msg}");
    };
    case("short_data.nii", &bytes[..bytes.len() - 100], "truncated");
    case("short_header.nii", &bytes[..100], "truncated");
    let mut b = bytes.clone();
    b[344..348].copy_from_slice(b"abcd");
    case("bad_magic.nii", &b, "magic");
    case("text.nii", &[b'x'; 400], "not a NIfTI-1 file");
    let mut b = bytes.clone();
    b[344..348].copy_from_slice(b"ni1\0");
    case("pair.nii", &b, ".hdr/.img");
    // four-dimensional, three volumes
    let mut b = bytes.clone();
    b[40..42].copy_from_slice(&4i16.to_le_bytes());
    b[48..50].copy_from_slice(&3i16.to_le_bytes());
    case("four_d.nii", &b, "3 volumes");
    // sheared sform: i has a y component
    let mut b = bytes.clone();
    b[296..300].copy_from_slice(&0.3f32.to_le_bytes());
    case("sheared.nii", &b, "sheared");
    // complex datatype
    let mut b = bytes.clone();
    b[70..72].copy_from_slice(&32i16.to_le_bytes());
    case("complex.nii", &b, "datatype code 32");
    // zero dimension
    let mut b = bytes.clone();
    b[44..46].copy_from_slice(&0i16.to_le_bytes());
    case("zero_dim.nii", &b, "dim[2]");
    // a truncated and a corrupt gzip stream
    let gz = dir.path().join("good.nii.gz");
    write_phantom(&spec, &truth, &gz, ORIGIN).unwrap();
    let zb = std::fs::read(&gz).unwrap();
    case("short.nii.gz", &zb[..zb.len() / 2], "truncated");
    let mut b = zb.clone();
    for x in &mut b[20..60] {
        *x ^= 0x5a;
    }
    let p = dir.path().join("corrupt.nii.gz");
    std::fs::write(&p, &b).unwrap();
    assert!(read_err(&p).contains("corrupt.nii.gz"));
    // a missing file
    let msg = read_err(&dir.path().join("absent.nii"));
    assert!(msg.contains("absent.nii"), "{msg}");
    // writer refusals
    let bad_name = dir.path().join("volume.img");
    assert!(write_phantom(&spec, &truth, &bad_name, ORIGIN).is_err());
}
