//! Series intake (CONTRACTS §1): `series.toml` plus `slice_NNNNN.raw` files,
//! read through `memmap2` (or a DICOM or NIfTI source) and turned into
//! lumen membership by [`crate::intake::decode`].

use std::fs::File;
use std::path::{Path, PathBuf};

use memmap2::MmapOptions;
use serde::Deserialize;

use crate::core::config::InputConfig;
use crate::core::error::{Error, Result};
use crate::core::membership::Threshold;
use crate::intake::decode::{Decoder, Dtype, MASK_LABELS_MAX, MIN_SPACING_MM, membership};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SeriesToml {
    width: u64,
    height: u64,
    spacing: [f64; 3],
    dtype: Dtype,
    slices: Option<u64>,
    threshold: Option<Threshold>,
}

/// The validated description of a series folder.
#[derive(Debug, Clone)]
pub struct SeriesInfo {
    pub dir: PathBuf,
    pub width: usize,
    pub height: usize,
    /// Voxel spacing `[sx, sy, sz]` in mm.
    pub spacing_mm: [f64; 3],
    pub dtype: Dtype,
    /// Expected number of slices, if the series says.
    pub slices: Option<usize>,
    /// Lumen where the value lies in the threshold's window (one number:
    /// value ≥ it); `None`: any non-zero value.
    pub threshold: Option<Threshold>,
    /// Partial-volume ramp width around the threshold (0 = hard).
    pub ramp_width: f64,
    /// The frame the outputs are written in (the voxel frame for a raw
    /// series).
    pub frame: crate::core::frame::WorldFrame,
    /// Where the slices come from.
    pub source: Source,
    decoder: Decoder,
}

/// Where a series' slices come from.
#[derive(Debug, Clone)]
pub enum Source {
    /// `series.toml` + `slice_NNNNN.raw` (CONTRACTS §1).
    Raw,
    /// A DICOM CT series, one file per slice, sorted along the normal;
    /// values in HU.
    Dicom(std::sync::Arc<crate::intake::dicom::DicomSeries>),
    /// A NIfTI volume (`.nii`, `.nii.gz`), read whole.
    Nifti(std::sync::Arc<crate::intake::nifti::NiftiVolume>),
    /// A DICOM series arriving file by file (`lumenmesh watch`).
    DicomLive(std::sync::Arc<std::sync::Mutex<LiveDicom>>),
}

/// The files of a live DICOM series found so far, by slice index.
#[derive(Debug)]
pub struct LiveDicom {
    geom: crate::intake::dicom::LiveGeometry,
    seen: std::collections::HashSet<PathBuf>,
    found: std::collections::BTreeMap<usize, crate::intake::dicom::DicomSlice>,
    /// The last file that could not be read (it may still be being
    /// written: it is tried again at the next look).
    problem: Option<String>,
}

impl LiveDicom {
    /// Reads the files that appeared since the last call and files each
    /// under its slice index (from its position along the normal).
    fn refresh(&mut self, dir: &Path) -> Result<()> {
        for path in crate::intake::dicom::dicom_files(dir)? {
            if self.seen.contains(&path) {
                continue;
            }
            let s = match crate::intake::dicom::read_slice_file(&path) {
                Ok(s) => s,
                Err(e) => {
                    self.problem = Some(e.to_string());
                    continue;
                }
            };
            let f = &self.geom.frame;
            let along = (s.position - f.origin_mm).dot(f.rotation.z_axis);
            let k = (along / self.geom.spacing_mm[2]).round();
            if k < 0.0 {
                return Err(Error::bad_file(
                    &path,
                    "lies before the series' first slice along its normal",
                ));
            }
            let k = k as usize;
            self.geom.check_next(k, &s)?;
            self.seen.insert(path);
            self.found.insert(k, s);
        }
        Ok(())
    }
}

/// Name of slice `k` inside a series folder.
pub fn slice_name(k: usize) -> String {
    format!("slice_{k:05}.raw")
}

impl SeriesInfo {
    /// Reads and validates `DIR/series.toml`.
    ///
    /// # Errors
    /// Missing or unreadable file, malformed TOML, unknown keys, zero or
    /// oversized dimensions, non-finite spacing or one below
    /// [`MIN_SPACING_MM`].
    pub fn open(dir: &Path, input: &InputConfig) -> Result<Self> {
        if dir.is_file() && Self::is_nifti(dir) {
            return Self::open_nifti(dir, input);
        }
        let path = dir.join("series.toml");
        if !path.exists() && Self::holds_dicom(dir) {
            return Self::open_dicom(dir, input, input.series_uid.as_deref());
        }
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        Self::from_toml(dir, &bytes, input)
    }

    /// Parses and validates the bytes of `DIR/series.toml` without touching
    /// the disk (`dir` names the folder in errors and is where the slices
    /// are looked for later). [`SeriesInfo::open`] reads the file and calls
    /// this; fuzzers call it directly.
    ///
    /// # Errors
    /// As [`SeriesInfo::open`], except I/O: every error names
    /// `DIR/series.toml`.
    pub fn from_toml(dir: &Path, bytes: &[u8], input: &InputConfig) -> Result<Self> {
        let path = dir.join("series.toml");
        let text =
            std::str::from_utf8(bytes).map_err(|_| Error::bad_file(&path, "not UTF-8 text"))?;
        let raw: SeriesToml = toml::from_str(text)
            .map_err(|e| Error::bad_file(&path, format!("invalid series description: {e}")))?;
        let bad = |m: String| Error::bad_file(&path, m);
        if raw.width == 0 || raw.height == 0 {
            return Err(bad(format!(
                "width and height must be > 0 (got {} × {})",
                raw.width, raw.height
            )));
        }
        // checked, not saturating: a limit of u64::MAX must not let an
        // overflowing width × height through
        let pixels = raw.width.checked_mul(raw.height);
        if pixels.is_none_or(|p| p > input.max_slice_pixels) {
            return Err(bad(format!(
                "a {} × {} slice exceeds the limit of {} pixels (input.max_slice_pixels)",
                raw.width, raw.height, input.max_slice_pixels
            )));
        }
        let slice_bytes = usize::try_from(raw.width)
            .ok()
            .zip(usize::try_from(raw.height).ok())
            .and_then(|(w, h)| w.checked_mul(h))
            .and_then(|p| p.checked_mul(raw.dtype.bytes()));
        if slice_bytes.is_none() {
            return Err(bad(format!(
                "a {} × {} {:?} slice is too large to address",
                raw.width, raw.height, raw.dtype
            )));
        }
        for (axis, s) in ["x", "y", "z"].iter().zip(raw.spacing) {
            if !(s.is_finite() && s >= MIN_SPACING_MM) {
                return Err(bad(format!(
                    "spacing along {axis} must be a number of mm ≥ {MIN_SPACING_MM} (got {s})"
                )));
            }
        }
        if raw.slices == Some(0) {
            return Err(bad("slices must be > 0 when given".into()));
        }
        Ok(SeriesInfo {
            dir: dir.to_path_buf(),
            width: raw.width as usize,
            height: raw.height as usize,
            spacing_mm: raw.spacing,
            dtype: raw.dtype,
            slices: raw.slices.map(|s| s as usize),
            threshold: input.threshold.or(raw.threshold),
            ramp_width: input.ramp_width,
            frame: crate::core::frame::WorldFrame::voxel(),
            source: Source::Raw,
            decoder: Decoder::new(
                raw.dtype,
                input.threshold.or(raw.threshold),
                input.ramp_width,
            ),
        })
    }

    /// Whether the series can be turned into lumen membership: CT values
    /// (DICOM, an intensity NIfTI volume) need a threshold; masks and raw
    /// series (whose `series.toml` may give one) do not. Checked before
    /// the first slice is read; opening a series (to copy it, say) does not
    /// need it.
    ///
    /// # Errors
    /// CT values without a threshold (`--threshold`, `input.threshold`).
    pub fn check_threshold(&self) -> Result<()> {
        if self.threshold.is_some() {
            return Ok(());
        }
        let what = match &self.source {
            Source::Raw => return Ok(()),
            Source::Nifti(v) if v.stored == crate::intake::nifti::NiftiDtype::U8 => return Ok(()),
            Source::Nifti(v) => format!("an intensity volume ({:?})", v.stored),
            Source::Dicom(_) | Source::DicomLive(_) => "a DICOM series holds CT values (HU)".into(),
        };
        Err(Error::bad_file(
            &self.dir,
            format!(
                "{what}: give the lumen threshold with --threshold VALUE (HU for CT) or input.threshold in the config"
            ),
        ))
    }

    /// For a live DICOM series, the last file that could not be read.
    pub fn live_problem(&self) -> Option<String> {
        match &self.source {
            Source::DicomLive(live) => live
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .problem
                .clone(),
            _ => None,
        }
    }

    /// Whether a folder without `series.toml` holds DICOM files.
    pub fn holds_dicom(dir: &Path) -> bool {
        crate::intake::dicom::holds_dicom(dir)
    }

    /// Whether a path names a NIfTI file (`.nii`, `.nii.gz`).
    pub fn is_nifti(path: &Path) -> bool {
        let name = path.to_string_lossy().to_ascii_lowercase();
        name.ends_with(".nii") || name.ends_with(".nii.gz")
    }

    /// A NIfTI volume: a mask (u8 values; without a threshold any non-zero
    /// value is lumen) or an intensity volume (CT in HU: the threshold
    /// comes from `input.threshold`, `--threshold`).
    ///
    /// # Errors
    /// As [`crate::intake::nifti::read`]; an intensity volume without a threshold.
    pub fn open_nifti(path: &Path, input: &InputConfig) -> Result<Self> {
        let v = crate::intake::nifti::read(path)?;
        let [nx, ny, nz] = v.dims;
        if (nx as u64).saturating_mul(ny as u64) > input.max_slice_pixels {
            return Err(Error::bad_file(
                path,
                format!("{nx} × {ny} pixels per slice exceeds input.max_slice_pixels"),
            ));
        }
        Ok(SeriesInfo {
            dir: path.to_path_buf(),
            width: nx,
            height: ny,
            spacing_mm: v.spacing_mm,
            dtype: Dtype::I16,
            slices: Some(nz),
            threshold: input.threshold,
            ramp_width: input.ramp_width,
            frame: v.frame.clone(),
            decoder: Decoder::new(Dtype::I16, input.threshold, input.ramp_width),
            source: Source::Nifti(std::sync::Arc::new(v)),
        })
    }

    /// A folder of DICOM files: the series `series_uid`, or the largest.
    /// Its values are HU: the lumen threshold comes from
    /// `input.threshold` (`--threshold`).
    ///
    /// # Errors
    /// As [`crate::intake::dicom::scan`]; no threshold given.
    pub fn open_dicom(dir: &Path, input: &InputConfig, series_uid: Option<&str>) -> Result<Self> {
        let threshold = input.threshold;
        let d = crate::intake::dicom::scan(dir, series_uid)?;
        Ok(SeriesInfo {
            dir: dir.to_path_buf(),
            width: d.width,
            height: d.height,
            spacing_mm: d.spacing_mm,
            dtype: Dtype::I16,
            slices: Some(d.files.len()),
            threshold,
            ramp_width: input.ramp_width,
            frame: d.frame.clone(),
            source: Source::Dicom(std::sync::Arc::new(d)),
            decoder: Decoder::new(Dtype::I16, threshold, input.ramp_width),
        })
    }

    /// Bytes of one slice file.
    pub fn slice_bytes(&self) -> usize {
        self.width * self.height * self.dtype.bytes()
    }

    /// The file slice `k` is read from.
    pub fn slice_path(&self, k: usize) -> PathBuf {
        match &self.source {
            Source::Raw => self.dir.join(slice_name(k)),
            Source::Dicom(d) => d
                .files
                .get(k)
                .cloned()
                .unwrap_or_else(|| self.dir.join(format!("(slice {k})"))),
            Source::Nifti(_) => self.dir.clone(),
            Source::DicomLive(live) => {
                // a live series grows between calls: the folder is listed
                // again only while slice k has not been found
                let mut l = live.lock().unwrap_or_else(|e| e.into_inner());
                if !l.found.contains_key(&k) {
                    let _ = l.refresh(&self.dir);
                }
                l.found
                    .get(&k)
                    .map(|s| s.path.clone())
                    .unwrap_or_else(|| self.dir.join(format!("(slice {k}: not arrived)")))
            }
        }
    }

    /// A live DICOM series from its first two files (consecutive slices, in
    /// acquisition order): the grid, spacing and frame they give.
    ///
    /// # Errors
    /// As [`crate::intake::dicom::read_slice_file`] and
    /// [`crate::intake::dicom::LiveGeometry::from_first_two`]; no threshold given.
    pub fn open_dicom_live(
        dir: &Path,
        first: &Path,
        second: &Path,
        input: &InputConfig,
    ) -> Result<Self> {
        let threshold = input.threshold;
        let (a, b) = (
            crate::intake::dicom::read_slice_file(first)?,
            crate::intake::dicom::read_slice_file(second)?,
        );
        let geom = crate::intake::dicom::LiveGeometry::from_first_two(&a, &b)?;
        Ok(SeriesInfo {
            dir: dir.to_path_buf(),
            width: geom.width,
            height: geom.height,
            spacing_mm: geom.spacing_mm,
            dtype: Dtype::I16,
            slices: None,
            threshold,
            ramp_width: input.ramp_width,
            frame: geom.frame.clone(),
            decoder: Decoder::new(Dtype::I16, threshold, input.ramp_width),
            source: Source::DicomLive(std::sync::Arc::new(std::sync::Mutex::new(LiveDicom {
                geom,
                seen: Default::default(),
                found: Default::default(),
                problem: None,
            }))),
        })
    }

    /// Number of consecutive slices present from slice 0, and whether a
    /// later slice exists past a gap (a missing slice in the numbering).
    pub fn count_present(&self) -> usize {
        match &self.source {
            Source::Dicom(d) => return d.files.len(),
            Source::Nifti(v) => return v.dims[2],
            Source::DicomLive(live) => {
                let l = live.lock().unwrap_or_else(|e| e.into_inner());
                return (0..).take_while(|k| l.found.contains_key(k)).count();
            }
            Source::Raw => {}
        }
        let mut k = 0;
        while self.slice_path(k).is_file() {
            k += 1;
        }
        k
    }

    /// Maps slice `k` and writes its lumen membership (0..=255 for 0..1,
    /// row-major) to `out`, which must hold `width × height` values.
    ///
    /// # Errors
    /// The file is missing, unreadable, or not exactly one slice long.
    pub fn read_slice(&self, k: usize, out: &mut [u8]) -> Result<()> {
        self.read_slice_levels(k, out, None)
    }

    /// [`SeriesInfo::read_slice`], and with `levels` (`width × height`
    /// values) each value's level against the window too
    /// ([`Threshold::level`]: below, across, above it); a series without
    /// a threshold (a mask) has none, and `levels` is left alone. Every
    /// value of `out` is written, so a buffer can be reused unzeroed.
    ///
    /// # Errors
    /// As [`SeriesInfo::read_slice`].
    pub fn read_slice_levels(
        &self,
        k: usize,
        out: &mut [u8],
        mut levels: Option<&mut [u8]>,
    ) -> Result<()> {
        // every value of `out` is written (intake reuses its buffers): the
        // raw decode writes all of a slice checked to be whole; the others
        // start from zero
        if !matches!(self.source, Source::Raw) {
            out.fill(0);
        }
        let (t, w) = (self.threshold, self.ramp_width);
        let mut put_levels = |values: &mut dyn Iterator<Item = f64>| {
            if let (Some(t), Some(l)) = (t, levels.as_deref_mut()) {
                for (o, v) in l.iter_mut().zip(values) {
                    *o = t.level(v);
                }
            }
        };
        match &self.source {
            Source::Dicom(d) => {
                let mut hu = Vec::new();
                d.read_hu(k, &mut hu)?;
                for (o, &v) in out.iter_mut().zip(&hu) {
                    *o = membership(v as f64, t, w);
                }
                put_levels(&mut hu.iter().map(|&v| v as f64));
                return Ok(());
            }
            Source::Nifti(v) => {
                if k >= v.dims[2] {
                    return Err(Error::bad_file(
                        &self.dir,
                        format!("slice {k} requested of {}", v.dims[2]),
                    ));
                }
                for (o, &x) in out.iter_mut().zip(v.slice(k)) {
                    *o = membership(x as f64, t, w);
                }
                put_levels(&mut v.slice(k).iter().map(|&x| x as f64));
                return Ok(());
            }
            Source::DicomLive(live) => {
                let mut l = live.lock().unwrap_or_else(|e| e.into_inner());
                if !l.found.contains_key(&k) {
                    l.refresh(&self.dir)?;
                }
                let Some(s) = l.found.remove(&k) else {
                    return Err(Error::bad_file(
                        &self.dir,
                        format!("slice {k} of the live DICOM series has not arrived"),
                    ));
                };
                for (o, &v) in out.iter_mut().zip(&s.hu) {
                    *o = membership(v as f64, t, w);
                }
                put_levels(&mut s.hu.iter().map(|&v| v as f64));
                return Ok(());
            }
            Source::Raw => {}
        }
        let path = self.slice_path(k);
        let file = File::open(&path).map_err(|e| Error::io(&path, e))?;
        let len = file.metadata().map_err(|e| Error::io(&path, e))?.len();
        self.check_slice_len(&path, len)?;
        // SAFETY: the series contract says a `.raw` file is complete once it
        // exists (writers write `*.tmp` and rename) and is never modified
        // afterwards, so the mapping is not changed under us. (A live writer
        // that writes in place is waited for until the file has its size,
        // see `pipeline::wait_until_whole`; one that sizes the file first
        // and fills it afterwards breaks the contract and is not detected.)
        // `populate`: the whole (small) file is mapped in one call instead of
        // a page fault per 4 KiB page as the decoder reads it.
        let map =
            unsafe { MmapOptions::new().populate().map(&file) }.map_err(|e| Error::io(&path, e))?;
        self.decode_slice_bytes(&path, &map, out)?;
        if let Some(l) = levels {
            self.decoder.decode_levels(&map, l);
        }
        Ok(())
    }

    /// Decodes the bytes of one slice file (`path` names it in errors) into
    /// lumen membership as [`SeriesInfo::read_slice`] does, without the
    /// disk; fuzzers call it directly.
    ///
    /// # Errors
    /// `bytes` is not exactly one slice long.
    pub fn decode_slice_bytes(&self, path: &Path, bytes: &[u8], out: &mut [u8]) -> Result<()> {
        self.check_slice_len(path, bytes.len() as u64)?;
        if self.threshold.is_none() && self.dtype != Dtype::U8 {
            self.check_mask_values(path, bytes)?;
        }
        self.decoder.decode(bytes, out);
        Ok(())
    }

    /// Without a threshold, a 16-bit slice must be a mask (or a label map):
    /// no negative value and at most [`MASK_LABELS_MAX`] distinct non-zero
    /// values; otherwise it holds intensities (CT), and every tissue voxel
    /// would count as lumen.
    fn check_mask_values(&self, path: &Path, bytes: &[u8]) -> Result<()> {
        let mut labels: Vec<i32> = Vec::new();
        for c in bytes.chunks_exact(2) {
            let raw = u16::from_le_bytes([c[0], c[1]]);
            let v = match self.dtype {
                Dtype::I16 => raw as i16 as i32,
                _ => raw as i32,
            };
            if v == 0 || labels.contains(&v) {
                continue;
            }
            labels.push(v);
            if v < 0 || labels.len() > MASK_LABELS_MAX {
                labels.sort_unstable();
                let shown: Vec<String> = labels.iter().take(6).map(|v| v.to_string()).collect();
                let why = if v < 0 {
                    format!("a negative value ({v})")
                } else {
                    format!("more than {MASK_LABELS_MAX} distinct non-zero values")
                };
                return Err(Error::bad_file(
                    path,
                    format!(
                        "{} slice without a lumen threshold holds {why} (values such as {}): \
                         an intensity series (CT) needs one: `threshold` in series.toml, \
                         --threshold VALUE or input.threshold in the config (without one, \
                         only a mask's non-zero values are lumen)",
                        format!("{:?}", self.dtype).to_lowercase(),
                        shown.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    fn check_slice_len(&self, path: &Path, len: u64) -> Result<()> {
        let want = self.slice_bytes() as u64;
        if len != want {
            return Err(Error::bad_file(
                path,
                format!(
                    "slice is {len} bytes, expected {want} ({} × {} {:?})",
                    self.width, self.height, self.dtype
                ),
            ));
        }
        Ok(())
    }
}
