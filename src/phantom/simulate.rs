//! The simulated scanner: writes a series folder slice by slice at a steady
//! pace, atomically (`*.tmp`, then rename), as a scanner workstation does.
//! The source is a phantom (rendered ahead on a second thread) or an
//! existing series folder (copied file to file inside the kernel, one copy
//! a slice, as a scanner writes from its own memory: reading each file
//! into this process and writing it out again was a second copy, and the
//! simulator's CPU is taken from the mesher it shares the machine with).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::core::error::{Error, Result};
use crate::intake::series::{SeriesInfo, Source as SeriesSource, slice_name};
use crate::phantom::{self, PhantomSpec, TubeTruth};

/// Where the slices come from.
pub enum Source {
    Phantom(PhantomSpec),
    Series(Box<SeriesInfo>),
}

/// The pace of the simulated acquisition.
#[derive(Debug, Clone, Copy)]
pub struct Pace {
    pub slices_per_s: f64,
    /// Uniform random offset (±) of each slice's write time, ms.
    pub jitter_ms: f64,
    /// Slices to write (default: all the source has).
    pub count: Option<usize>,
    pub seed: u64,
}

/// What the simulator did.
#[derive(Debug, Clone)]
pub struct Written {
    pub slices: usize,
    pub elapsed_ms: f64,
    /// Largest delay of a write behind its schedule, ms.
    pub max_behind_ms: f64,
}

/// One slice for the writer.
enum SliceData {
    /// Rendered here (a phantom).
    Bytes(Vec<u8>),
    /// A source series' slice file, copied as it is.
    File(PathBuf),
}

fn write_atomic(dir: &Path, name: &str, data: &SliceData) -> Result<()> {
    let tmp = dir.join(format!("{name}.tmp"));
    let fin = dir.join(name);
    match data {
        SliceData::Bytes(bytes) => std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?,
        SliceData::File(src) => {
            let mut from = std::fs::File::open(src).map_err(|e| Error::io(src, e))?;
            // a new file of the default mode, as a scanner writes it (not
            // the source's, which `fs::copy` would give)
            let mut to = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
            // copy_file_range on Linux: page cache to page cache
            std::io::copy(&mut from, &mut to).map_err(|e| {
                Error::bad_file(&tmp, format!("cannot copy {} here: {e}", src.display()))
            })?;
        }
    }
    std::fs::rename(&tmp, &fin).map_err(|e| Error::io(&fin, e))
}

/// Runs the acquisition into `to` (created if needed). `progress(k)` after
/// each slice written.
///
/// # Errors
/// A rate or jitter out of range; a source slice that cannot be read; a
/// file that cannot be written.
pub fn run(
    source: &Source,
    to: &Path,
    pace: Pace,
    progress: &mut dyn FnMut(usize),
) -> Result<Written> {
    check_pace(pace)?;
    std::fs::create_dir_all(to).map_err(|e| Error::io(to, e))?;
    let available = match source {
        Source::Phantom(spec) => spec.slices,
        Source::Series(info) => info.slices.unwrap_or_else(|| info.count_present()),
    };
    let n = pace.count.unwrap_or(available).min(available);
    // A DICOM source is copied file by file, under the files' own names
    // (slice order: along the normal); a raw one gets its description
    // first, as a scanner announces the study.
    let dicom =
        matches!(source, Source::Series(info) if matches!(info.source, SeriesSource::Dicom(_)));
    if !dicom {
        let toml = series_toml(source, n)?.into_bytes();
        write_atomic(to, "series.toml", &SliceData::Bytes(toml))?;
    }
    let name_of = |k: usize| -> String {
        match source {
            Source::Series(info) if dicom => info
                .slice_path(k)
                .file_name()
                .map_or_else(|| slice_name(k), |n| n.to_string_lossy().into_owned()),
            _ => slice_name(k),
        }
    };
    let (tx, rx) = crossbeam_channel::bounded::<Result<SliceData>>(32);
    std::thread::scope(|scope| -> Result<Written> {
        scope.spawn(move || produce_slices(source, n, tx));
        write_paced(to, n, pace, rx, &name_of, progress)
    })
}

fn check_pace(pace: Pace) -> Result<()> {
    if !(pace.slices_per_s.is_finite() && pace.slices_per_s > 0.0) {
        return Err(Error::Config(format!(
            "rate must be > 0 slices/s (got {})",
            pace.slices_per_s
        )));
    }
    if !(pace.jitter_ms.is_finite() && pace.jitter_ms >= 0.0) {
        return Err(Error::Config(format!(
            "jitter must be ≥ 0 ms (got {})",
            pace.jitter_ms
        )));
    }
    Ok(())
}

/// The series description of a raw acquisition of `n` slices: the
/// phantom's, or the source series' with its slice count set to `n`.
fn series_toml(source: &Source, n: usize) -> Result<String> {
    Ok(match source {
        Source::Phantom(spec) => {
            let mut s = spec.clone();
            s.slices = n;
            phantom::series_toml(&s)
        }
        Source::Series(info) => {
            let src = info.dir.join("series.toml");
            let text = std::fs::read_to_string(&src).map_err(|e| Error::io(&src, e))?;
            let mut lines: Vec<String> = text
                .lines()
                .filter(|l| !l.trim_start().starts_with("slices"))
                .map(String::from)
                .collect();
            lines.push(format!("slices = {n}"));
            lines.join("\n") + "\n"
        }
    })
}

/// The producer thread: renders the first `n` slices' bytes (or names a
/// source series' slice files) ahead of the writer, until the writer
/// stops listening.
fn produce_slices(source: &Source, n: usize, tx: crossbeam_channel::Sender<Result<SliceData>>) {
    let truth = match source {
        Source::Phantom(spec) => Some(TubeTruth::new(spec)),
        Source::Series(_) => None,
    };
    let (mut vals, mut bytes) = (Vec::new(), Vec::new());
    for k in 0..n {
        let item = match source {
            Source::Phantom(spec) => {
                if let Some(t) = &truth {
                    phantom::render_slice(spec, t, k, &mut vals);
                }
                phantom::encode(spec, &vals, &mut bytes);
                Ok(SliceData::Bytes(std::mem::take(&mut bytes)))
            }
            // the copy itself says if the source cannot be read
            Source::Series(info) => Ok(SliceData::File(info.slice_path(k))),
        };
        if tx.send(item).is_err() {
            return;
        }
    }
}

/// A uniform random number in [-1, 1) (xorshift64*), seeded.
fn jitter_source(seed: u64) -> impl FnMut() -> f64 {
    let mut rng = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    move || {
        rng ^= rng >> 12;
        rng ^= rng << 25;
        rng ^= rng >> 27;
        let u = (rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
        2.0 * u - 1.0
    }
}

/// The writer: each slice at its due time (period plus jitter, never
/// before the previous one), then `END`.
fn write_paced(
    to: &Path,
    n: usize,
    pace: Pace,
    rx: crossbeam_channel::Receiver<Result<SliceData>>,
    name_of: &dyn Fn(usize) -> String,
    progress: &mut dyn FnMut(usize),
) -> Result<Written> {
    let period = 1.0 / pace.slices_per_s;
    let mut jitter = jitter_source(pace.seed);
    let t0 = Instant::now();
    let mut max_behind = 0f64;
    let mut last_due = 0f64;
    for k in 0..n {
        let data = rx
            .recv()
            .map_err(|_| Error::Study("slice source stopped early".into()))??;
        let due = (k as f64 * period + jitter() * pace.jitter_ms * 1e-3).max(last_due);
        last_due = due;
        let now = t0.elapsed().as_secs_f64();
        if due > now {
            std::thread::sleep(Duration::from_secs_f64(due - now));
        } else {
            max_behind = max_behind.max((now - due) * 1e3);
        }
        write_atomic(to, &name_of(k), &data)?;
        progress(k);
    }
    write_atomic(to, "END", &SliceData::Bytes(Vec::new()))?;
    Ok(Written {
        slices: n,
        elapsed_ms: t0.elapsed().as_secs_f64() * 1e3,
        max_behind_ms: max_behind,
    })
}
