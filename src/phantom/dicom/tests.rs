//! The DICOM reader on series the phantom writer makes: geometry, HU,
//! every kind of bad file, live reading.

use super::*;
use crate::intake::dicom::file::{EXPLICIT_VR_BIG_ENDIAN, open_object};
use crate::intake::dicom::*;
use crate::phantom::fixtures;
use dicom_core::smallvec::SmallVec;

/// The writers' small phantom, square for DICOM.
fn small_spec(dtype: Dtype) -> PhantomSpec {
    fixtures::small_spec(48, 48, dtype)
}

const ORIGIN: [f64; 3] = fixtures::ORIGIN_MM;

fn identity_frame() -> WorldFrame {
    WorldFrame {
        name: FRAME_NAME.into(),
        rotation: DMat3::IDENTITY,
        origin_mm: DVec3::from_array(ORIGIN),
    }
}

fn name_of(p: &Path) -> String {
    file_name(p)
}

/// A small CT series (`small_spec`, i16, `slices` slices, Explicit VR
/// LE, the identity frame at ORIGIN) written into `dir`, each file's
/// data set passed through `edit` first; its files in slice order.
fn ct_series(
    dir: &Path,
    slices: usize,
    edit: &mut dyn FnMut(usize, &mut InMemDicomObject),
) -> Vec<PathBuf> {
    let mut spec = small_spec(Dtype::I16);
    spec.slices = slices;
    let truth = TubeTruth::new(&spec);
    write_series(
        &spec,
        &truth,
        dir,
        &identity_frame(),
        uids::EXPLICIT_VR_LITTLE_ENDIAN,
        edit,
    )
    .unwrap()
}

/// Every slice reads back as the phantom's rendered HU, rounded.
fn assert_slices_match(series: &DicomSeries, spec: &PhantomSpec, truth: &TubeTruth) {
    let (mut vals, mut hu) = (Vec::new(), Vec::new());
    for k in 0..spec.slices {
        render_slice(spec, truth, k, &mut vals);
        series.read_hu(k, &mut hu).unwrap();
        assert_eq!(hu.len(), spec.width * spec.height);
        for (p, (&want, &got)) in vals.iter().zip(&hu).enumerate() {
            let want = match spec.dtype {
                Dtype::U8 if want > 127.5 => LUMEN_HU,
                Dtype::U8 => TISSUE_HU,
                _ => want.round(),
            };
            assert_eq!(got as f64, want, "slice {k} pixel {p}");
        }
    }
}

#[test]
fn a_phantom_series_reads_back_sorted_with_its_geometry_and_hu() {
    let dir = tempfile::tempdir().unwrap();
    let spec = small_spec(Dtype::I16);
    let truth = TubeTruth::new(&spec);
    write_phantom(&spec, &truth, dir.path(), ORIGIN).unwrap();
    // a non-DICOM file and an extensionless DICOM file are handled
    std::fs::write(dir.path().join("notes.txt"), "not DICOM").unwrap();
    std::fs::write(dir.path().join("README"), "not DICOM either").unwrap();
    let mut names: Vec<PathBuf> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| has_extension(p, "dcm"))
        .collect();
    names.sort();
    std::fs::rename(&names[3], dir.path().join("IM_0004")).unwrap();

    assert!(holds_dicom(dir.path()));
    assert!(is_dicom_file(&dir.path().join("IM_0004")));
    assert!(!is_dicom_file(&dir.path().join("README")));
    let s = scan(dir.path(), None).unwrap();
    assert_eq!(s.files.len(), 30);
    assert_eq!((s.width, s.height), (48, 48));
    for (a, b) in s.spacing_mm.iter().zip(spec.spacing_mm) {
        assert!((a - b).abs() < 1e-9, "{:?}", s.spacing_mm);
    }
    assert!((s.frame.origin_mm - DVec3::from_array(ORIGIN)).length() < 1e-9);
    assert!(s.frame.rotation.abs_diff_eq(DMat3::IDENTITY, 1e-12));
    assert_eq!(s.frame.name, FRAME_NAME);
    assert!(!s.frame.mirrors());
    for w in s.slices.windows(2) {
        assert!(w[1].position.z > w[0].position.z);
    }
    // the names were shuffled: sorting by name is not sorting by position
    let mut by_name = s.files.clone();
    by_name.sort();
    assert_ne!(by_name, s.files);
    assert!(s.files.iter().any(|p| name_of(p) == "IM_0004"));
    assert_eq!(s.series_found.len(), 1);
    assert_slices_match(&s, &spec, &truth);
    // the frame maps voxel (i, j, k) onto slice k's IPP + i·sx·row + j·sy·col
    let p = s.frame.point(DVec3::new(3.0 * 0.6, 5.0 * 0.6, 7.0));
    let want = DVec3::from_array(ORIGIN) + DVec3::new(1.8, 3.0, 7.0);
    assert!((p - want).length() < 1e-9);
    let mut out = Vec::new();
    assert!(s.read_hu(30, &mut out).is_err());
}

#[test]
fn an_oblique_orientation_round_trips_as_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_spec(Dtype::U16);
    spec.slices = 12;
    let truth = TubeTruth::new(&spec);
    let rot = DMat3::from_quat(glam::DQuat::from_axis_angle(
        DVec3::new(1.0, 2.0, 3.0).normalize(),
        0.7,
    ));
    let frame = WorldFrame {
        name: FRAME_NAME.into(),
        rotation: rot,
        origin_mm: DVec3::from_array(ORIGIN),
    };
    write_phantom_in(&spec, &truth, dir.path(), &frame).unwrap();
    let s = scan(dir.path(), None).unwrap();
    assert!(s.frame.rotation.abs_diff_eq(rot, 1e-12));
    assert!((s.frame.origin_mm - frame.origin_mm).length() < 1e-9);
    assert!((s.spacing_mm[2] - 1.0).abs() < 1e-9);
    assert_slices_match(&s, &spec, &truth);
    // a left-handed rotation is refused for writing
    let mirrored = WorldFrame {
        rotation: DMat3::from_diagonal(DVec3::new(1.0, 1.0, -1.0)),
        ..frame
    };
    assert!(write_phantom_in(&spec, &truth, dir.path(), &mirrored).is_err());
}

#[test]
fn implicit_little_and_explicit_big_endian_read_the_same() {
    for ts in [uids::IMPLICIT_VR_LITTLE_ENDIAN, EXPLICIT_VR_BIG_ENDIAN] {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = small_spec(Dtype::I16);
        spec.slices = 6;
        let truth = TubeTruth::new(&spec);
        write_series(
            &spec,
            &truth,
            dir.path(),
            &identity_frame(),
            ts,
            &mut |_, _| {},
        )
        .unwrap();
        let s = scan(dir.path(), None).unwrap();
        assert_slices_match(&s, &spec, &truth);
    }
}

#[test]
fn a_mask_is_written_as_lumen_and_tissue_hu() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_spec(Dtype::U8);
    spec.slices = 8;
    let truth = TubeTruth::new(&spec);
    write_phantom(&spec, &truth, dir.path(), ORIGIN).unwrap();
    let s = scan(dir.path(), None).unwrap();
    assert_slices_match(&s, &spec, &truth);
}

#[test]
fn signed_and_eight_bit_pixels_decode() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_spec(Dtype::I16);
    spec.width = 4;
    spec.height = 2;
    spec.slices = 2;
    let truth = TubeTruth::new(&spec);
    // slice 0: signed 12-bit in 16 (sign-extended from bit 11); slice 1: 8-bit
    write_series(
        &spec,
        &truth,
        dir.path(),
        &identity_frame(),
        uids::EXPLICIT_VR_LITTLE_ENDIAN,
        &mut |k, o| {
            if k == 0 {
                let raw: Vec<u16> = [-5i16, 0, 7, -2048, 2047, 1, -1, 100]
                    .iter()
                    .map(|&v| (v as u16) & 0x0FFF)
                    .collect();
                put(
                    o,
                    tags::PIXEL_DATA,
                    VR::OW,
                    PrimitiveValue::U16(SmallVec::from_vec(raw)),
                );
                put(o, tags::BITS_STORED, VR::US, PrimitiveValue::from(12u16));
                put(o, tags::HIGH_BIT, VR::US, PrimitiveValue::from(11u16));
                put(
                    o,
                    tags::PIXEL_REPRESENTATION,
                    VR::US,
                    PrimitiveValue::from(1u16),
                );
                put(o, tags::RESCALE_SLOPE, VR::DS, PrimitiveValue::from("2"));
                put(
                    o,
                    tags::RESCALE_INTERCEPT,
                    VR::DS,
                    PrimitiveValue::from("10"),
                );
            } else {
                put(
                    o,
                    tags::PIXEL_DATA,
                    VR::OB,
                    PrimitiveValue::from(vec![0u8, 1, 2, 3, 250, 251, 252, 255]),
                );
                put(o, tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(8u16));
                put(o, tags::BITS_STORED, VR::US, PrimitiveValue::from(8u16));
                put(o, tags::HIGH_BIT, VR::US, PrimitiveValue::from(7u16));
                put(
                    o,
                    tags::RESCALE_INTERCEPT,
                    VR::DS,
                    PrimitiveValue::from("0"),
                );
            }
        },
    )
    .unwrap();
    let s = scan(dir.path(), None).unwrap();
    let mut hu = Vec::new();
    s.read_hu(0, &mut hu).unwrap();
    assert_eq!(hu, [0.0, 10.0, 24.0, -4086.0, 4104.0, 12.0, 8.0, 210.0]);
    s.read_hu(1, &mut hu).unwrap();
    assert_eq!(hu, [0.0, 1.0, 2.0, 3.0, 250.0, 251.0, 252.0, 255.0]);
}

fn scan_err(dir: &Path, uid: Option<&str>) -> String {
    match scan(dir, uid) {
        Ok(s) => panic!("scan accepted a bad series ({} files)", s.files.len()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_truncated_file_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let files = ct_series(dir.path(), 5, &mut |_, _| {});
    let bytes = std::fs::read(&files[2]).unwrap();
    std::fs::write(&files[2], &bytes[..bytes.len() - 1000]).unwrap();
    let msg = scan_err(dir.path(), None);
    assert!(msg.contains(&name_of(&files[2])), "{msg}");
    assert!(msg.contains("truncated"), "{msg}");
    // truncated in its header
    std::fs::write(&files[2], &bytes[..200]).unwrap();
    let msg = scan_err(dir.path(), None);
    assert!(msg.contains(&name_of(&files[2])), "{msg}");
    // and a file truncated after the scan fails read_hu by name
    std::fs::write(&files[2], &bytes).unwrap();
    let s = scan(dir.path(), None).unwrap();
    let k = s.files.iter().position(|p| p == &files[2]).unwrap();
    std::fs::write(&files[2], &bytes[..bytes.len() - 10]).unwrap();
    let mut out = Vec::new();
    let msg = s.read_hu(k, &mut out).unwrap_err().to_string();
    assert!(msg.contains(&name_of(&files[2])), "{msg}");
    // a .dcm that is not DICOM at all
    std::fs::write(&files[2], b"hello").unwrap();
    let msg = scan_err(dir.path(), None);
    assert!(
        msg.contains(&name_of(&files[2])) && msg.contains("DICM"),
        "{msg}"
    );
}

#[test]
fn missing_tags_are_named_with_the_file() {
    for (tag, name) in [
        (tags::PIXEL_SPACING, "PixelSpacing"),
        (tags::IMAGE_POSITION_PATIENT, "ImagePositionPatient"),
        (tags::ROWS, "Rows"),
        (tags::PIXEL_DATA, "PixelData"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let files = ct_series(dir.path(), 4, &mut |k, o| {
            if k == 1 {
                o.remove_element(tag);
            }
        });
        let msg = scan_err(dir.path(), None);
        assert!(msg.contains(&name_of(&files[1])), "{msg}");
        assert!(msg.contains(name), "{msg}");
    }
}

#[test]
fn unsupported_pixel_formats_are_refused() {
    let cases: [(Tag, PrimitiveValue, &str); 3] = [
        (
            tags::SAMPLES_PER_PIXEL,
            PrimitiveValue::from(3u16),
            "SamplesPerPixel",
        ),
        (
            tags::BITS_ALLOCATED,
            PrimitiveValue::from(32u16),
            "BitsAllocated",
        ),
        (tags::PIXEL_SPACING, ds_multi(&[0.6, 0.7]), "PixelSpacing"),
    ];
    for (tag, value, name) in cases {
        let dir = tempfile::tempdir().unwrap();
        let files = ct_series(dir.path(), 3, &mut |k, o| {
            if k == 2 {
                let vr = if tag == tags::PIXEL_SPACING {
                    VR::DS
                } else {
                    VR::US
                };
                put(o, tag, vr, value.clone());
            }
        });
        let msg = scan_err(dir.path(), None);
        assert!(msg.contains(&name_of(&files[2])), "{msg}");
        assert!(msg.contains(name), "{msg}");
    }
}

#[test]
fn two_series_in_one_folder_pick_the_larger_or_the_requested() {
    let dir = tempfile::tempdir().unwrap();
    let mut a = small_spec(Dtype::I16);
    a.slices = 10;
    let mut b = small_spec(Dtype::I16);
    b.slices = 6;
    b.seed = 7;
    let (ta, tb) = (TubeTruth::new(&a), TubeTruth::new(&b));
    write_phantom(&a, &ta, dir.path(), ORIGIN).unwrap();
    write_phantom(&b, &tb, dir.path(), [0.0, 0.0, 50.0]).unwrap();
    let s = scan(dir.path(), None).unwrap();
    assert_eq!(s.files.len(), 10);
    assert_eq!(s.series_found.len(), 2);
    assert_eq!(s.series_found[0], (s.series_uid.clone(), 10));
    let other = s.series_found[1].0.clone();
    let s2 = scan(dir.path(), Some(&other)).unwrap();
    assert_eq!(s2.files.len(), 6);
    assert_eq!(s2.series_uid, other);
    assert!((s2.frame.origin_mm - DVec3::new(0.0, 0.0, 50.0)).length() < 1e-9);
    assert_slices_match(&s2, &b, &tb);
    let msg = scan_err(dir.path(), Some("1.2.3.4"));
    assert!(msg.contains("1.2.3.4"), "{msg}");
    assert!(msg.contains(&s.series_uid) && msg.contains(&other), "{msg}");
    assert!(msg.contains("10 files") && msg.contains("6 files"), "{msg}");
    let dir_name = name_of(dir.path());
    assert!(msg.contains(&dir_name), "{msg}");
    // an empty folder
    let empty = tempfile::tempdir().unwrap();
    let msg = scan_err(empty.path(), None);
    assert!(msg.contains(&name_of(empty.path())), "{msg}");
}

#[test]
fn a_compressed_transfer_syntax_is_refused_by_uid() {
    let dir = tempfile::tempdir().unwrap();
    let files = ct_series(dir.path(), 3, &mut |_, _| {});
    // rewrite slice 1 with a JPEG Baseline file meta
    let bytes = std::fs::read(&files[1]).unwrap();
    let (obj, _) = open_object(&files[1], &bytes, true).unwrap();
    let mut buf = Vec::new();
    write_object(
        obj.into_inner(),
        uids::JPEG_BASELINE8_BIT,
        &files[1],
        &mut buf,
    )
    .unwrap();
    let msg = scan_err(dir.path(), None);
    assert!(msg.contains(&name_of(&files[1])), "{msg}");
    assert!(msg.contains("1.2.840.10008.1.2.4.50"), "{msg}");
    assert!(msg.contains("JPEG Baseline"), "{msg}");
}

#[test]
fn uneven_missing_or_duplicate_slices_are_refused_naming_the_files() {
    let mut spec = small_spec(Dtype::I16);
    spec.slices = 8;
    let truth = TubeTruth::new(&spec);
    let write = |dir: &Path, edit: &mut dyn FnMut(usize, &mut InMemDicomObject)| {
        write_series(
            &spec,
            &truth,
            dir,
            &identity_frame(),
            uids::EXPLICIT_VR_LITTLE_ENDIAN,
            edit,
        )
        .unwrap()
    };
    let ipp = |z: f64| ds_multi(&[ORIGIN[0], ORIGIN[1], z]);
    // slice 5 moved by half a spacing
    let dir = tempfile::tempdir().unwrap();
    let files = write(dir.path(), &mut |k, o| {
        if k == 5 {
            put(
                o,
                tags::IMAGE_POSITION_PATIENT,
                VR::DS,
                ipp(ORIGIN[2] + 5.5),
            );
        }
    });
    let msg = scan_err(dir.path(), None);
    assert!(msg.contains("uneven"), "{msg}");
    assert!(
        msg.contains(&name_of(&files[4])) && msg.contains(&name_of(&files[5])),
        "{msg}"
    );
    // a missing slice
    let dir = tempfile::tempdir().unwrap();
    let files = write(dir.path(), &mut |_, _| {});
    std::fs::remove_file(&files[3]).unwrap();
    let msg = scan_err(dir.path(), None);
    assert!(
        msg.contains(&name_of(&files[2])) && msg.contains(&name_of(&files[4])),
        "{msg}"
    );
    // two files at one position
    let dir = tempfile::tempdir().unwrap();
    let files = write(dir.path(), &mut |k, o| {
        if k == 6 {
            put(
                o,
                tags::IMAGE_POSITION_PATIENT,
                VR::DS,
                ipp(ORIGIN[2] + 5.0),
            );
        }
    });
    let msg = scan_err(dir.path(), None);
    assert!(
        msg.contains(&name_of(&files[5])) && msg.contains(&name_of(&files[6])),
        "{msg}"
    );
    // a slice shifted in-plane (tilted gantry)
    let dir = tempfile::tempdir().unwrap();
    let files = write(dir.path(), &mut |k, o| {
        if k == 2 {
            put(
                o,
                tags::IMAGE_POSITION_PATIENT,
                VR::DS,
                ds_multi(&[ORIGIN[0] + 0.5, ORIGIN[1], ORIGIN[2] + 2.0]),
            );
        }
    });
    let msg = scan_err(dir.path(), None);
    assert!(msg.contains(&name_of(&files[2])), "{msg}");
}

#[test]
fn decimal_strings_fit_sixteen_characters() {
    for v in [
        0.1 + 0.2,
        -123.456_789_012_345,
        1e-20,
        7.0,
        -0.0,
        2.0f64.sqrt() * 1e6,
    ] {
        let s = ds(v);
        assert!(s.len() <= 16, "{s}");
        let back: f64 = s.parse().unwrap();
        assert!((back - v).abs() <= 1e-9 * v.abs().max(1.0), "{v} → {s}");
    }
}

/// A phantom written to a temp dir, its scan, and its slices read one
/// by one in position order.
fn live_phantom(
    slices: usize,
    origin: [f64; 3],
) -> (tempfile::TempDir, PhantomSpec, DicomSeries, Vec<DicomSlice>) {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_spec(Dtype::I16);
    spec.slices = slices;
    let truth = TubeTruth::new(&spec);
    write_phantom(&spec, &truth, dir.path(), origin).unwrap();
    let series = scan(dir.path(), None).unwrap();
    let read: Vec<DicomSlice> = series
        .files
        .iter()
        .map(|p| read_slice_file(p).unwrap())
        .collect();
    (dir, spec, series, read)
}

fn err_text<T: std::fmt::Debug>(r: Result<T>) -> String {
    match r {
        Ok(v) => panic!("accepted: {v:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn slices_read_one_by_one_rebuild_the_scanned_geometry_and_hu() {
    let (_dir, spec, series, slices) = live_phantom(8, ORIGIN);
    let mut hu = Vec::new();
    for (k, s) in slices.iter().enumerate() {
        series.read_hu(k, &mut hu).unwrap();
        assert_eq!(s.hu, hu, "slice {k}");
        assert_eq!((s.width, s.height), (series.width, series.height));
        assert_eq!(s.series_uid, series.series_uid);
        assert_eq!(s.path, series.files[k]);
        assert_eq!(
            s.pixel_spacing_mm,
            [series.spacing_mm[0], series.spacing_mm[1]]
        );
    }
    let g = LiveGeometry::from_first_two(&slices[0], &slices[1]).unwrap();
    assert!(!g.reversed() && !g.frame.mirrors());
    assert_eq!((g.width, g.height), (series.width, series.height));
    assert_eq!(g.series_uid, series.series_uid);
    for q in 0..3 {
        assert!((g.spacing_mm[q] - spec.spacing_mm[q]).abs() < 1e-9, "{g:?}");
    }
    assert!(g.frame.rotation.abs_diff_eq(series.frame.rotation, 1e-12));
    assert!((g.frame.origin_mm - series.frame.origin_mm).length() < 1e-9);
    assert_eq!(g.frame.name, FRAME_NAME);
    for (k, s) in slices.iter().enumerate() {
        g.check_next(k, s).unwrap();
        assert!((g.expected_position(k) - s.position).length() < 1e-6);
    }
}

#[test]
fn a_slice_at_the_wrong_index_or_shifted_is_refused_naming_the_file() {
    let (_dir, _spec, _series, slices) = live_phantom(8, ORIGIN);
    let g = LiveGeometry::from_first_two(&slices[0], &slices[1]).unwrap();
    // slice 6 arriving as slice 5 (slice 5 missing)
    let msg = err_text(g.check_next(5, &slices[6]));
    assert!(msg.contains(&name_of(&slices[6].path)), "{msg}");
    assert!(msg.contains("slice 5 is expected"), "{msg}");
    assert!(msg.contains(&fmt_mm(g.expected_position(5))), "{msg}");
    assert!(msg.contains("slice index 6.00"), "{msg}");
    // a duplicate of slice 4 arriving as slice 5
    let msg = err_text(g.check_next(5, &slices[4]));
    assert!(msg.contains("slice index 4.00"), "{msg}");
    // shifted in-plane by 1 mm: off the line
    let mut shifted = slices[5].clone();
    shifted.position.x += 1.0;
    let msg = err_text(g.check_next(5, &shifted));
    assert!(msg.contains(&name_of(&shifted.path)), "{msg}");
    assert!(msg.contains("off the line"), "{msg}");
    assert!(msg.contains(&fmt_mm(g.expected_position(5))), "{msg}");
    // within the tolerance passes
    shifted.position = slices[5].position + DVec3::new(0.002, 0.0, 0.004);
    g.check_next(5, &shifted).unwrap();
    // another grid or orientation
    let mut other = slices[5].clone();
    other.width += 1;
    let msg = err_text(g.check_next(5, &other));
    assert!(msg.contains("Rows × Columns"), "{msg}");
    assert!(msg.contains(&name_of(&slices[0].path)), "{msg}");
    let mut tilted = slices[5].clone();
    tilted.row_dir = DVec3::new(1.0, 0.1, 0.0).normalize();
    let msg = err_text(g.check_next(5, &tilted));
    assert!(msg.contains("ImageOrientationPatient"), "{msg}");
    // the first two: duplicate or off-line second slice
    let msg = err_text(LiveGeometry::from_first_two(&slices[0], &slices[0]));
    assert!(msg.contains("duplicate"), "{msg}");
    let mut off = slices[1].clone();
    off.position.y -= 0.5;
    let msg = err_text(LiveGeometry::from_first_two(&slices[0], &off));
    assert!(
        msg.contains(&name_of(&off.path)) && msg.contains("off the line"),
        "{msg}"
    );
}

#[test]
fn a_series_arriving_against_the_normal_gets_a_reversed_direction() {
    let (_dir, spec, series, slices) = live_phantom(8, ORIGIN);
    let n = slices.len();
    // slice 1 then slice 0
    let g = LiveGeometry::from_first_two(&slices[1], &slices[0]).unwrap();
    assert!(g.spacing_mm[2] > 0.0);
    assert!((g.spacing_mm[2] - spec.spacing_mm[2]).abs() < 1e-9);
    assert!(g.reversed() && g.frame.mirrors());
    let normal = series.frame.rotation.z_axis;
    assert!((g.frame.rotation.z_axis + normal).length() < 1e-12);
    assert!((g.frame.rotation.x_axis - series.frame.rotation.x_axis).length() < 1e-12);
    assert!((g.frame.origin_mm - slices[1].position).length() < 1e-9);
    g.check_next(0, &slices[1]).unwrap();
    g.check_next(1, &slices[0]).unwrap();
    // slice 2 lies ahead along the normal, i.e. behind in this order
    let msg = err_text(g.check_next(2, &slices[2]));
    assert!(msg.contains(&name_of(&slices[2].path)), "{msg}");
    assert!(msg.contains("slice index -1.00"), "{msg}");
    // the whole series in reverse order is consistent
    let g = LiveGeometry::from_first_two(&slices[n - 1], &slices[n - 2]).unwrap();
    assert!(g.reversed());
    for k in 0..n {
        g.check_next(k, &slices[n - 1 - k]).unwrap();
        // voxel (0, 0, k) maps onto the k-th acquired slice's position
        let p = g
            .frame
            .point(DVec3::new(0.0, 0.0, k as f64 * g.spacing_mm[2]));
        assert!((p - slices[n - 1 - k].position).length() < 1e-6);
    }
    // …and its frame is scan's with the slice axis flipped at the far end
    let far = series
        .frame
        .point(DVec3::new(0.0, 0.0, (n - 1) as f64 * spec.spacing_mm[2]));
    assert!((g.frame.origin_mm - far).length() < 1e-6);
}

#[test]
fn a_slice_of_another_series_is_refused_naming_both_files() {
    let (_dir, _spec, _series, slices) = live_phantom(4, ORIGIN);
    let (_dir2, _spec2, series2, other) = live_phantom(4, [0.0, 0.0, 50.0]);
    assert_ne!(series2.series_uid, slices[0].series_uid);
    let g = LiveGeometry::from_first_two(&slices[0], &slices[1]).unwrap();
    let msg = err_text(g.check_next(2, &other[2]));
    assert!(msg.contains(&name_of(&other[2].path)), "{msg}");
    assert!(msg.contains("SeriesInstanceUID"), "{msg}");
    assert!(msg.contains(&series2.series_uid), "{msg}");
    assert!(msg.contains(&name_of(&slices[0].path)), "{msg}");
    let msg = err_text(LiveGeometry::from_first_two(&slices[0], &other[1]));
    assert!(msg.contains(&name_of(&other[1].path)), "{msg}");
    assert!(msg.contains("SeriesInstanceUID"), "{msg}");
}

#[test]
fn a_slice_file_is_checked_like_scan_checks_it() {
    let dir = tempfile::tempdir().unwrap();
    let files = ct_series(dir.path(), 3, &mut |k, obj| {
        if k == 1 {
            obj.remove_element(tags::SERIES_INSTANCE_UID);
        }
        if k == 2 {
            obj.remove_element(tags::IMAGE_POSITION_PATIENT);
        }
    });
    let msg = err_text(read_slice_file(&files[1]));
    assert!(
        msg.contains(&name_of(&files[1])) && msg.contains("SeriesInstanceUID"),
        "{msg}"
    );
    let msg = err_text(read_slice_file(&files[2]));
    assert!(
        msg.contains(&name_of(&files[2])) && msg.contains("ImagePositionPatient"),
        "{msg}"
    );
    let bytes = std::fs::read(&files[0]).unwrap();
    std::fs::write(&files[0], &bytes[..bytes.len() - 1000]).unwrap();
    let msg = err_text(read_slice_file(&files[0]));
    assert!(
        msg.contains(&name_of(&files[0])) && msg.contains("truncated"),
        "{msg}"
    );
    std::fs::write(&files[0], b"hello").unwrap();
    let msg = err_text(read_slice_file(&files[0]));
    assert!(
        msg.contains(&name_of(&files[0])) && msg.contains("DICM"),
        "{msg}"
    );
}

#[test]
fn dicom_files_lists_the_candidates_by_name_as_scan_does() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = small_spec(Dtype::I16);
    spec.slices = 3;
    let truth = TubeTruth::new(&spec);
    write_phantom(&spec, &truth, dir.path(), ORIGIN).unwrap();
    let written = dicom_files(dir.path()).unwrap();
    assert_eq!(written.len(), 3);
    let mut dcm = written.clone();
    let d = dir.path();
    std::fs::rename(&dcm[0], d.join("IM_0001")).unwrap();
    std::fs::rename(&dcm[1], d.join("B.DCM")).unwrap();
    // a slice still being written, and files that are not DICOM
    std::fs::copy(&dcm[2], d.join("C.dcm.tmp")).unwrap();
    std::fs::write(d.join("README"), "not DICOM").unwrap();
    std::fs::create_dir(d.join("sub.dcm")).unwrap();
    dcm = dicom_files(d).unwrap();
    let names: Vec<String> = dcm.iter().map(|p| name_of(p)).collect();
    let mut want = vec!["B.DCM".to_string(), "IM_0001".into(), name_of(&written[2])];
    want.sort();
    assert_eq!(names, want);
    let scanned: std::collections::BTreeSet<_> = scan(d, None).unwrap().files.into_iter().collect();
    assert_eq!(scanned, dcm.iter().cloned().collect());
    for p in &dcm {
        read_slice_file(p).unwrap();
    }
    assert!(dicom_files(&d.join("absent")).is_err());
}
