//! The fuzz harnesses: one function per `cargo fuzz` target, from the raw
//! input bytes to the library's answer. The targets in `fuzz_targets/` call
//! them, and so does `tests/fuzz_regressions.rs` (which includes this file
//! with `#[path]`), so a saved crash replays through exactly the same code.
//!
//! An `Err` is the right answer to bad input. A finding is a panic, an
//! abort, a blown memory or time limit, or a broken invariant, which these
//! functions turn into a panic: an error that does not name its file, or a
//! series accepted with a shape that cannot be addressed or smoothed.
//!
//! Nothing here touches the disk: `label` only names the input in errors
//! (the series folder, or the config file).

use std::path::Path;

use glam::DVec3;
use lumenmesh::Smoother;
use lumenmesh::{Config, InputConfig};
use lumenmesh::{Decoder, Dtype};
use lumenmesh::{Error, Result};
use lumenmesh::{FULL, HALF, Threshold};
use lumenmesh::{SeriesInfo, slice_name};

/// Largest slice, in bytes, that the harness decodes after fitting the
/// input to the series' size (the real intake has no such cap; it only
/// keeps each run fast).
const MAX_FITTED_BYTES: usize = 1 << 20;

/// `series_toml` target: `data` is the whole content of `LABEL/series.toml`.
///
/// It is validated under the default intake settings and under the most
/// permissive limit a config may set (so that the limit itself is tested);
/// each accepted series must pass [`sanity_check`]. Returns the first error.
pub fn series_toml(label: &Path, data: &[u8]) -> Result<()> {
    let path = label.join("series.toml");
    let permissive = InputConfig {
        max_slice_pixels: u64::MAX,
        ..InputConfig::default()
    };
    let mut first = Ok(());
    for input in [InputConfig::default(), permissive] {
        match SeriesInfo::from_toml(label, data, &input) {
            Ok(info) => sanity_check(&info, &input),
            Err(e) => {
                assert_names(&e, &path);
                if first.is_ok() {
                    first = Err(e);
                }
            }
        }
    }
    first
}

/// `slice_intake` target: `data` is `[mode][n][n bytes of series.toml]`
/// followed by the bytes of slice 0 (missing parts count as empty).
///
/// `mode % 4` picks the intake settings (threshold override and ramp, all
/// valid configs). The slice bytes are decoded as they are (wrong sizes
/// must be refused), then — when the series is small — once more cycled to
/// exactly one slice, and the membership is checked against the threshold
/// rule of CONTRACTS §1.
pub fn slice_intake(label: &Path, data: &[u8]) -> Result<()> {
    let mode = data.first().copied().unwrap_or(0);
    let n = data.get(1).copied().unwrap_or(0) as usize;
    let rest = data.get(2..).unwrap_or(&[]);
    let (header, slice) = rest.split_at(n.min(rest.len()));
    let input = intake_settings(mode);
    let info = SeriesInfo::from_toml(label, header, &input).inspect_err(|e| {
        assert_names(e, &label.join("series.toml"));
    })?;
    sanity_check(&info, &input);
    let path = label.join(slice_name(0));
    // Bounded by input.max_slice_pixels (the default, 16 Mi), checked above.
    let mut out = vec![0u8; info.width * info.height];
    let as_given = info.decode_slice_bytes(&path, slice, &mut out);
    match &as_given {
        Ok(()) => check_membership(&info, slice, &out),
        Err(e) => assert_names(e, &path),
    }
    let want = info.slice_bytes();
    if want <= MAX_FITTED_BYTES && slice.len() != want {
        let fitted: Vec<u8> = if slice.is_empty() {
            vec![0; want]
        } else {
            slice.iter().copied().cycle().take(want).collect()
        };
        info.decode_slice_bytes(&path, &fitted, &mut out)
            .unwrap_or_else(|e| panic!("a slice of exactly {want} bytes was refused: {e}"));
        check_membership(&info, &fitted, &out);
    }
    as_given
}

/// `config_toml` target: `data` is the whole content of the config file
/// `LABEL`. An accepted config must validate again, and its intake settings
/// must build a decoder whose membership follows the threshold rule for
/// every stored value of every dtype.
pub fn config_toml(label: &Path, data: &[u8]) -> Result<()> {
    let cfg = Config::from_toml(label, data).inspect_err(|e| assert_names(e, label))?;
    if let Err(e) = cfg.validate() {
        panic!("an accepted config fails validate(): {e}");
    }
    let every_u16: Vec<u8> = (0..=u16::MAX).flat_map(u16::to_le_bytes).collect();
    let every_u8: Vec<u8> = (0..=u8::MAX).collect();
    let mut out = vec![0u8; 1 << 16];
    for dtype in [Dtype::U8, Dtype::U16, Dtype::I16] {
        let bytes = if dtype == Dtype::U8 {
            &every_u8
        } else {
            &every_u16
        };
        let n = bytes.len() / dtype.bytes();
        for threshold in [
            cfg.input.threshold,
            cfg.input.threshold.or(Some(Threshold::above(0.0))),
        ] {
            Decoder::new(dtype, threshold, cfg.input.ramp_width).decode(bytes, &mut out[..n]);
            check_rule(dtype, threshold, bytes, &out[..n]);
        }
    }
    Ok(())
}

/// The intake settings of `slice_intake`'s mode byte (each a valid config).
fn intake_settings(mode: u8) -> InputConfig {
    let d = InputConfig::default();
    let input = match mode % 4 {
        0 => d,
        1 => InputConfig {
            threshold: Some(Threshold::above(100.0)),
            ramp_width: 0.0,
            ..d
        },
        2 => InputConfig {
            threshold: Threshold::new(-0.5, 300.25).ok(),
            ramp_width: f64::MIN_POSITIVE,
            ..d
        },
        _ => InputConfig {
            threshold: None,
            ramp_width: 1e300,
            ..d
        },
    };
    let cfg = Config {
        input,
        ..Config::default()
    };
    if let Err(e) = cfg.validate() {
        panic!("harness bug: intake settings {mode} are not a valid config: {e}");
    }
    cfg.input
}

/// Every error the intake gives for a file must be typed and name it.
fn assert_names(e: &Error, file: &Path) {
    match e {
        Error::BadFile { path, .. } | Error::Io { path, .. } if path == file => {}
        other => panic!(
            "error does not name {}: {other:?} ({other})",
            file.display()
        ),
    }
}

/// The invariants of an accepted series, given the settings it passed: what
/// intake and the first stage rely on without checking again.
pub fn sanity_check(info: &SeriesInfo, input: &InputConfig) {
    assert!(info.width > 0 && info.height > 0, "empty slice accepted");
    let pixels = (info.width as u64).checked_mul(info.height as u64);
    assert!(
        pixels.is_some_and(|p| p <= input.max_slice_pixels),
        "{} × {} slice accepted over the limit of {} pixels",
        info.width,
        info.height,
        input.max_slice_pixels
    );
    let bytes = info
        .width
        .checked_mul(info.height)
        .and_then(|p| p.checked_mul(info.dtype.bytes()));
    assert!(
        bytes == Some(info.slice_bytes()),
        "{} × {} {:?} slice accepted but its size in bytes overflows usize",
        info.width,
        info.height,
        info.dtype
    );
    for s in info.spacing_mm {
        assert!(s.is_finite() && s > 0.0, "spacing {s} mm accepted");
    }
    assert!(
        info.threshold
            .is_none_or(|t| t.lo.is_finite() && t.lo < t.hi && !t.hi.is_nan()),
        "threshold {:?} accepted",
        info.threshold
    );
    assert!(info.slices != Some(0), "a series of 0 slices accepted");
    // What the pipeline does first with a series: set up the smoothing at
    // the largest σ a config may ask for. Its kernels and its window of
    // pending slices are sized by σ / spacing, and must stay small.
    let smoother = Smoother::new(
        info.width,
        info.height,
        DVec3::from_array(info.spacing_mm),
        5.0,
    );
    assert!(
        smoother.rz() <= 1 << 16,
        "z-kernel of {} slices",
        smoother.rz()
    );
}

/// Membership of an accepted slice follows the threshold rule.
fn check_membership(info: &SeriesInfo, bytes: &[u8], out: &[u8]) {
    assert_eq!(bytes.len(), out.len() * info.dtype.bytes());
    check_rule(info.dtype, info.threshold, bytes, out);
}

/// CONTRACTS §1: lumen where LO ≤ value ≤ HI (one number: value ≥ it);
/// without a threshold, any non-zero value (a mask), wholly.
fn check_rule(dtype: Dtype, threshold: Option<Threshold>, bytes: &[u8], out: &[u8]) {
    for (i, &m) in out.iter().enumerate() {
        let v = match dtype {
            Dtype::U8 => bytes[i] as f64,
            Dtype::U16 => u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]) as f64,
            Dtype::I16 => i16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]) as f64,
        };
        let ok = match threshold {
            None => m == if v != 0.0 { FULL } else { 0 },
            Some(t) => (m >= HALF) == (t.lo <= v && v <= t.hi),
        };
        assert!(
            ok,
            "{dtype:?} value {v} (threshold {threshold:?}) got membership {m}"
        );
    }
}
