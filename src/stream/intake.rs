//! The intake thread: finds each next slice of the series (at once in a
//! batch run, by polling the folder in a live one), reads it into lumen
//! membership and sends it on with the time it arrived. It alone holds the
//! stop signal: when it returns, its sender drops and the stages after it
//! drain and finish.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use crossbeam_channel::{Receiver, Sender};

use crate::core::config::Config;
use crate::core::error::{Error, Result};
use crate::intake::dicom::dicom_files;
use crate::intake::series::{SeriesInfo, Source, slice_name};

/// How intake finds slices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Every slice is in the folder already (`lumenmesh mesh`).
    Batch,
    /// Slices appear while we run (`lumenmesh watch`).
    Live,
}

impl Mode {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Mode::Batch => "batch",
            Mode::Live => "live",
        }
    }
}

/// What intake measured besides the slices.
#[derive(Debug, Default)]
pub(crate) struct IntakeStats {
    /// Time spent waiting for, mapping and decoding slices, ms.
    pub busy_ms: f64,
    /// Per slice: the writer's part of its latency, ms — from the file's
    /// modification time to when it became visible in the folder (the
    /// rename into place, as the file system reported it); `None` in batch
    /// runs.
    pub writer_ms: Vec<Option<f64>>,
    /// Whether slices' arrivals were stamped by file-system events
    /// (inotify) rather than by the polling loop.
    pub events: bool,
}

/// Live: when each file of the series folder became visible, as the file
/// system reports it (inotify on Linux, through `notify`): the rename of
/// a slice into place, or its creation. Without events (a file system
/// that gives none), the polling loop's own sightings stand in.
///
/// Only names in the folder are held: a name renamed away (a writer's
/// temporary file) or removed is forgotten, and a slice's name is
/// forgotten once read, so the map holds the slices not yet read and the
/// folder's other files, never one entry per slice of the study. A
/// writer far ahead of the mesher (a replay at full speed) would still make
/// that one entry per slice waiting: past [`ARRIVALS_HELD`] names, further
/// sightings are dropped, and those slices' arrivals are their files'
/// modification times, as without events (never later than their
/// visibility: the latency is not under-stated). The same holds where the
/// file system says it lost events. A slice the polling loop saw before
/// its event came is remembered, so that the late event is not held.
struct Arrivals {
    rx: crossbeam_channel::Receiver<Sighting>,
    seen: std::collections::HashMap<std::ffi::OsString, Instant>,
    /// Slices read before their event came, oldest first (at most
    /// [`LATE_HELD`]: an event comes within milliseconds or not at all, so
    /// the oldest are the ones whose event was lost).
    late: std::collections::VecDeque<std::ffi::OsString>,
    /// Sightings dropped because `seen` was full, or lost by the file
    /// system (its queue overflowed).
    dropped: usize,
    /// Kept alive while the events are wanted (`None`: polling).
    watcher: Option<notify::RecommendedWatcher>,
}

/// Most names [`Arrivals`] holds: about 1,000 slices waiting to be read
/// (20 s of a 50 slices/s acquisition, where a live mesher lags by tens),
/// about 0.1 MiB.
const ARRIVALS_HELD: usize = 1024;

/// Most names of slices read before their event came that [`Arrivals`]
/// remembers.
const LATE_HELD: usize = 64;

/// What the file-system events say of one name in the folder.
enum Sighting {
    /// It came into place (created, or renamed to it) at that instant.
    Into(std::ffi::OsString, Instant),
    /// It left the folder (renamed away, or removed).
    Gone(std::ffi::OsString),
    /// The file system lost events (it asks for a rescan).
    Lost,
}

/// The sightings one event makes, in order.
fn sightings(ev: &notify::Event, now: Instant) -> Vec<Sighting> {
    use notify::{
        EventKind,
        event::{ModifyKind, RenameMode},
    };
    let name = |i: usize| {
        ev.paths
            .get(i)
            .and_then(|p| p.file_name())
            .map(|n| n.to_owned())
    };
    let into = |i: usize| name(i).map(|n| Sighting::Into(n, now));
    let gone = |i: usize| name(i).map(Sighting::Gone);
    // a rename whose side the watcher does not say (other systems than
    // Linux): by whether the path is there now
    let either = |i: usize| match ev.paths.get(i).is_some_and(|p| p.exists()) {
        true => into(i),
        false => gone(i),
    };
    if ev.need_rescan() {
        return vec![Sighting::Lost];
    }
    match ev.kind {
        EventKind::Modify(ModifyKind::Name(RenameMode::Both)) => {
            gone(0).into_iter().chain(into(1)).collect()
        }
        EventKind::Modify(ModifyKind::Name(RenameMode::From)) | EventKind::Remove(_) => {
            (0..ev.paths.len()).filter_map(gone).collect()
        }
        EventKind::Modify(ModifyKind::Name(RenameMode::Any | RenameMode::Other)) => {
            (0..ev.paths.len()).filter_map(either).collect()
        }
        EventKind::Create(_) | EventKind::Modify(ModifyKind::Name(_)) => {
            (0..ev.paths.len()).filter_map(into).collect()
        }
        _ => Vec::new(),
    }
}

impl Arrivals {
    fn watch(dir: &Path) -> Self {
        use notify::{RecursiveMode, Watcher};
        let (tx, rx) = crossbeam_channel::unbounded();
        let handler = move |ev: notify::Result<notify::Event>| {
            let now = Instant::now();
            let Ok(ev) = ev else { return };
            for s in sightings(&ev, now) {
                let _ = tx.send(s);
            }
        };
        let watcher = notify::recommended_watcher(handler)
            .and_then(|mut w| w.watch(dir, RecursiveMode::NonRecursive).map(|_| w))
            .map_err(|e| {
                tracing::warn!("no file-system events for {}: {e}; polling", dir.display())
            })
            .ok();
        Arrivals {
            rx,
            seen: std::collections::HashMap::new(),
            late: std::collections::VecDeque::new(),
            dropped: 0,
            watcher,
        }
    }

    fn events(&self) -> bool {
        self.watcher.is_some()
    }

    fn note(&mut self, s: Sighting) {
        match s {
            Sighting::Into(name, t) => {
                if let Some(k) = self.late.iter().position(|n| *n == name) {
                    // read already: the polling loop saw it first
                    self.late.remove(k);
                } else if self.seen.len() < ARRIVALS_HELD || self.seen.contains_key(&name) {
                    self.seen.entry(name).or_insert(t);
                } else {
                    self.dropped += 1;
                }
            }
            Sighting::Gone(name) => {
                self.seen.remove(&name);
            }
            Sighting::Lost => self.dropped += 1,
        }
    }

    /// Waits up to `timeout` for the next event (at once if one came).
    fn wait(&mut self, timeout: Duration) {
        if let Ok(s) = self.rx.recv_timeout(timeout) {
            self.note(s);
        }
        self.drain();
    }

    fn drain(&mut self) {
        while let Ok(s) = self.rx.try_recv() {
            self.note(s);
        }
    }

    /// When `path` became visible: `Some` if an event said so, or if it
    /// cannot have been dropped (then its event is late, and now, when the
    /// polling loop saw it, stands in); `None` if its sighting may have
    /// been dropped (then the file's modification time stands in).
    fn visible(&mut self, path: &Path) -> Option<Instant> {
        self.drain();
        let name = path.file_name()?;
        if let Some(t) = self.seen.remove(name) {
            return Some(t);
        }
        // its event has not come, or was dropped: not to be held if it comes
        if self.late.len() >= LATE_HELD {
            self.late.pop_front();
        }
        self.late.push_back(name.to_owned());
        (self.dropped == 0).then(Instant::now)
    }

    /// Names held (slices not yet read, the folder's other files).
    #[cfg(test)]
    fn held(&self) -> usize {
        self.seen.len()
    }
}

/// One slice from intake: its membership and when it arrived.
pub(crate) struct SliceMsg {
    pub k: usize,
    pub membership: Vec<u8>,
    /// Its levels against the intensity window, while the mesher asks for
    /// them (it is still choosing the structure) and the series has one.
    pub levels: Option<Vec<u8>>,
    pub arrival_ms: f64,
}

/// Why the intake loop ended without an error.
pub(crate) enum IntakeEnd {
    /// Every slice arrived (the promised count, or `END`).
    Complete,
    /// Ctrl-C, or the mesher stopped.
    Stopped,
}

/// The run's clock: its start, as an `Instant` (for durations) and as wall
/// time (to compare with the files' modification times).
#[derive(Debug, Clone, Copy)]
pub(crate) struct RunClock {
    pub t0: Instant,
    pub t0_wall: SystemTime,
}

impl RunClock {
    pub fn start() -> Self {
        RunClock {
            t0: Instant::now(),
            t0_wall: SystemTime::now(),
        }
    }

    /// Milliseconds since the run started.
    pub fn now_ms(&self) -> f64 {
        self.t0.elapsed().as_secs_f64() * 1e3
    }
}

/// Live: how long a raw slice shorter than a slice may go without growing
/// before it is read (and refused as truncated), and how long a series
/// description or first DICOM files that do not read are tried again
/// before the error stands, ms (for writers that do not rename into place).
const SETTLE_MS: u64 = 500;

/// Live: waits for the series to start: `series.toml` (the scanner writes
/// it first) or the first two files of a DICOM series.
///
/// # Errors
/// Neither appears within `stream.start_timeout_ms`; what appeared does not
/// read as a series.
pub(crate) fn wait_for_series(
    dir: &Path,
    cfg: &Config,
    stop: &AtomicBool,
    status: bool,
) -> Result<SeriesInfo> {
    let t = Instant::now();
    let path = dir.join("series.toml");
    let mut told = false;
    // A description or first files that do not read yet may still be being
    // written (a writer that does not rename into place): tried again until
    // they read, or have read the same way for SETTLE_MS.
    let mut failing_since: Option<Instant> = None;
    let mut settle = |r: Result<SeriesInfo>| -> Option<Result<SeriesInfo>> {
        match r {
            Err(e)
                if failing_since.get_or_insert_with(Instant::now).elapsed()
                    < Duration::from_millis(SETTLE_MS) =>
            {
                tracing::debug!("series not readable yet: {e}");
                None
            }
            r => Some(r),
        }
    };
    loop {
        if path.is_file() {
            if let Some(r) = settle(SeriesInfo::open(dir, &cfg.input)) {
                return r;
            }
        }
        // A DICOM series has no description: its first two files (the
        // earliest written) give its grid, spacing and frame.
        else if let Ok(mut files) = dicom_files(dir)
            && files.len() >= 2
        {
            let mtime = |p: &PathBuf| {
                std::fs::metadata(p)
                    .and_then(|m| m.modified())
                    .unwrap_or(std::time::SystemTime::UNIX_EPOCH)
            };
            files.sort_by_key(|p| (mtime(p), p.clone()));
            let r = SeriesInfo::open_dicom_live(dir, &files[0], &files[1], &cfg.input);
            if let Some(r) = settle(r) {
                return r;
            }
        }
        if stop.load(Ordering::Relaxed)
            || t.elapsed() > Duration::from_millis(cfg.stream.start_timeout_ms)
        {
            return Err(Error::bad_file(
                &path,
                format!(
                    "missing: no series description (nor two DICOM files) appeared within {} ms (stream.start_timeout_ms)",
                    cfg.stream.start_timeout_ms
                ),
            ));
        }
        if status && !told && t.elapsed() > Duration::from_secs(1) {
            told = true;
            eprintln!(
                "lumenmesh: waiting for the acquisition to start in {} (series.toml or DICOM files; up to {:.1} s, stream.start_timeout_ms)",
                dir.display(),
                cfg.stream.start_timeout_ms as f64 / 1000.0
            );
        }
        std::thread::sleep(Duration::from_millis(cfg.stream.poll_ms));
    }
}

/// The intake loop: sends slice 0, 1, … until the series is complete, the
/// run is stopped (`stop`) or the mesher has gone, each with its levels
/// against the window while `levels_wanted` is set, decoding into the
/// buffers the field stage hands back (`spare`) where there are any; adds
/// the time spent reading to `busy_ms`.
///
/// # Errors
/// A batch folder that lacks a promised slice; a live slice that does not
/// come within its time-out; a slice that cannot be read (named).
pub(crate) fn run_intake(
    info: &SeriesInfo,
    cfg: &Config,
    mode: Mode,
    (stop, levels_wanted): (&AtomicBool, &AtomicBool),
    clock: RunClock,
    (tx, spare): (Sender<SliceMsg>, Receiver<Vec<u8>>),
    stats: &mut IntakeStats,
) -> Result<IntakeEnd> {
    let expected = match mode {
        Mode::Batch => Some(batch_slice_count(info)?),
        Mode::Live => info.slices,
    };
    let mut arrivals = (mode == Mode::Live).then(|| Arrivals::watch(&info.dir));
    stats.events = arrivals.as_ref().is_some_and(Arrivals::events);
    let mut k = 0usize;
    loop {
        if expected.is_some_and(|n| k >= n) {
            return Ok(IntakeEnd::Complete);
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(IntakeEnd::Stopped);
        }
        let (path, visible) = match (mode, arrivals.as_mut()) {
            (Mode::Live, Some(arr)) => match wait_for_slice(info, cfg, k, stop, clock, arr)? {
                Some(found) => found,
                None if stop.load(Ordering::Relaxed) => return Ok(IntakeEnd::Stopped),
                None => return Ok(IntakeEnd::Complete),
            },
            _ => (info.slice_path(k), None),
        };
        let ts = Instant::now();
        let slice_len = info.width * info.height;
        // every byte is written by the read (SeriesInfo::read_slice_levels)
        let mut membership = spare
            .try_recv()
            .ok()
            .filter(|b| b.len() == slice_len)
            .unwrap_or_else(|| vec![0u8; slice_len]);
        let mut levels = (info.threshold.is_some() && levels_wanted.load(Ordering::Relaxed))
            .then(|| vec![0u8; membership.len()]);
        info.read_slice_levels(k, &mut membership, levels.as_deref_mut())?;
        let (arrival_ms, writer_ms) = match visible {
            Some(v) => {
                let visible_ms = (v.saturating_duration_since(clock.t0)).as_secs_f64() * 1e3;
                let modified_ms = modified_ms(&path, clock).unwrap_or(visible_ms);
                (visible_ms, Some((visible_ms - modified_ms).max(0.0)))
            }
            None => (arrival_ms(&path, clock), None),
        };
        stats.writer_ms.push(writer_ms);
        stats.busy_ms += ts.elapsed().as_secs_f64() * 1e3;
        let msg = SliceMsg {
            k,
            membership,
            levels,
            arrival_ms,
        };
        if tx.send(msg).is_err() {
            // The mesher stopped (it failed): nothing more to do.
            return Ok(IntakeEnd::Stopped);
        }
        k += 1;
    }
}

/// Batch: the folder must hold every promised slice, with no gap; without a
/// promised count, the slices from 0 on that are there (and none after a
/// missing one).
fn batch_slice_count(info: &SeriesInfo) -> Result<usize> {
    let present = info.count_present();
    match info.slices {
        Some(want) if present < want => Err(Error::bad_file(
            info.slice_path(present),
            format!(
                "missing: the series promises {want} slices but only {present} are present from slice 0"
            ),
        )),
        Some(want) => Ok(want),
        None => {
            if present == 0 {
                return Err(Error::bad_file(
                    info.slice_path(0),
                    "missing: the series holds no slice",
                ));
            }
            for k in present + 1..present + 64 {
                if info.slice_path(k).is_file() {
                    return Err(Error::bad_file(
                        info.slice_path(present),
                        format!("missing, but {} exists", slice_name(k)),
                    ));
                }
            }
            Ok(present)
        }
    }
}

/// Live: waits for slice `k` to appear (and, for a raw slice, to be
/// whole). `None` when the acquisition ended first (`END`) or the run was
/// stopped.
///
/// # Errors
/// No slice within `stream.start_timeout_ms` of the run's start (slice 0)
/// or within `stream.slice_timeout_ms` of the wait's start (later slices).
fn wait_for_slice(
    info: &SeriesInfo,
    cfg: &Config,
    k: usize,
    stop: &AtomicBool,
    clock: RunClock,
    arrivals: &mut Arrivals,
) -> Result<Option<(PathBuf, Option<Instant>)>> {
    let end_file = info.dir.join("END");
    let poll = Duration::from_millis(cfg.stream.poll_ms);
    let wait_start = Instant::now();
    let mut path = info.slice_path(k);
    while !path.is_file() {
        if end_file.exists() {
            // A last look: the slice may have landed just before END (a
            // live DICOM series finds its files afresh).
            path = info.slice_path(k);
            if !path.is_file() {
                return Ok(None);
            }
            break;
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        // The first slice: within the start time-out of the run's start
        // (which the wait for the series counts too).
        let (waited, key, limit_ms) = if k == 0 {
            (
                clock.t0.elapsed(),
                "stream.start_timeout_ms",
                cfg.stream.start_timeout_ms,
            )
        } else {
            (
                wait_start.elapsed(),
                "stream.slice_timeout_ms",
                cfg.stream.slice_timeout_ms,
            )
        };
        if waited > Duration::from_millis(limit_ms) {
            return Err(Error::bad_file(
                &path,
                format!(
                    "no new slice for {limit_ms} ms ({key}){}",
                    info.live_problem()
                        .map_or(String::new(), |p| format!("; last unreadable file: {p}"))
                ),
            ));
        }
        // woken by the file system's event, or after a poll period
        arrivals.wait(poll);
        path = info.slice_path(k);
    }
    // visible: when the file system said the file came into place, else
    // now (the polling loop saw it), or not known (Arrivals::visible)
    let visible = arrivals.visible(&path);
    if matches!(info.source, Source::Raw) {
        wait_until_whole(&path, info.slice_bytes() as u64, poll, stop);
    }
    Ok(Some((path, visible)))
}

/// Arrival of a slice: when its file was complete (its modification time:
/// the writer renames it into place), so that a slice waiting behind a busy
/// mesher counts its wait; never before the run started, never after now.
fn arrival_ms(path: &Path, clock: RunClock) -> f64 {
    let seen_ms = clock.now_ms();
    modified_ms(path, clock).map_or(seen_ms, |m| m.min(seen_ms))
}

/// A file's modification time on the run's clock, ms (`None` before the
/// run started or unreadable).
fn modified_ms(path: &Path, clock: RunClock) -> Option<f64> {
    std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|m| m.duration_since(clock.t0_wall).ok())
        .map(|d| d.as_secs_f64() * 1e3)
}

/// A raw slice written in place, rather than renamed into place as the
/// series contract asks, can be seen before it is whole: waits while it is
/// short of `want` bytes and still growing (up to [`SETTLE_MS`] without
/// growth), so that such a writer works too and a truncated file is still
/// refused.
fn wait_until_whole(path: &Path, want: u64, poll: Duration, stop: &AtomicBool) {
    let mut last = None;
    let mut since = Instant::now();
    loop {
        let len = std::fs::metadata(path).map_or(0, |m| m.len());
        if len >= want || stop.load(Ordering::Relaxed) {
            return;
        }
        if last != Some(len) {
            last = Some(len);
            since = Instant::now();
        } else if since.elapsed() > Duration::from_millis(SETTLE_MS) {
            return;
        }
        std::thread::sleep(poll);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Arrivals fed by the test's own sightings (no watcher).
    fn without_events() -> Arrivals {
        Arrivals {
            rx: crossbeam_channel::never(),
            seen: std::collections::HashMap::new(),
            late: std::collections::VecDeque::new(),
            dropped: 0,
            watcher: None,
        }
    }

    /// Waits until the events of `n` renames into place have come in.
    fn settle(arrivals: &mut Arrivals, names: &[String]) {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            arrivals.wait(Duration::from_millis(20));
            if names
                .iter()
                .all(|n| arrivals.seen.contains_key(std::ffi::OsStr::new(n)))
            {
                return;
            }
        }
        panic!("the events of {} renames did not all come", names.len());
    }

    #[test]
    fn a_writers_temporary_names_are_not_held() {
        let dir = tempfile::tempdir().unwrap();
        let mut arrivals = Arrivals::watch(dir.path());
        if !arrivals.events() {
            eprintln!("no file-system events here: nothing to check");
            return;
        }
        // the simulator's way: write `NAME.tmp`, rename it to `NAME`
        let names: Vec<String> = (0..200).map(|k| format!("slice_{k:05}.raw")).collect();
        for n in &names {
            let tmp = dir.path().join(format!("{n}.tmp"));
            std::fs::write(&tmp, [1u8, 2, 3]).unwrap();
            std::fs::rename(&tmp, dir.path().join(n)).unwrap();
        }
        std::fs::write(dir.path().join("series.toml"), "x").unwrap();
        std::fs::write(dir.path().join("scratch"), "x").unwrap();
        std::fs::remove_file(dir.path().join("scratch")).unwrap();
        settle(&mut arrivals, &names);
        // a little longer, for the last events of the removal
        arrivals.wait(Duration::from_millis(100));
        // the slices not read yet and series.toml: no temporary name, and
        // not the removed file
        assert_eq!(arrivals.held(), names.len() + 1);
        for n in &names {
            assert!(arrivals.visible(&dir.path().join(n)).is_some(), "{n}");
        }
        assert_eq!(arrivals.held(), 1, "only series.toml is left");
    }

    #[test]
    fn a_backlog_past_the_cap_falls_back_to_modification_times() {
        let mut arrivals = without_events();
        let t0 = Instant::now();
        let name = |k: usize| format!("slice_{k:05}.raw");
        // before any drop, an unseen name is one whose event is late: now
        assert!(arrivals.visible(Path::new("late.raw")).is_some());
        let n = ARRIVALS_HELD + 100;
        for k in 0..n {
            arrivals.note(Sighting::Into(name(k).into(), t0));
        }
        assert_eq!(arrivals.held(), ARRIVALS_HELD);
        assert_eq!(arrivals.dropped, 100);
        assert_eq!(arrivals.visible(Path::new(&name(0))), Some(t0));
        // dropped: not known, the caller takes the modification time
        assert_eq!(arrivals.visible(Path::new(&name(n - 1))), None);
        // a held name sighted again keeps its first sighting
        arrivals.note(Sighting::Into(name(1).into(), Instant::now()));
        assert_eq!(arrivals.visible(Path::new(&name(1))), Some(t0));
        // a slice read before its event came: the late event is not held
        let held = arrivals.held();
        arrivals.note(Sighting::Into(name(n - 1).into(), Instant::now()));
        assert_eq!(arrivals.held(), held);
        // events the file system lost count as dropped
        let dropped = arrivals.dropped;
        arrivals.note(Sighting::Lost);
        assert_eq!(arrivals.dropped, dropped + 1);
    }

    #[test]
    fn a_slice_seen_before_its_event_leaves_nothing_held() {
        let mut arrivals = without_events();
        for k in 0..3 * ARRIVALS_HELD {
            let n = format!("slice_{k:05}.raw");
            // the polling loop read it (now stands in), then its event came
            assert!(arrivals.visible(Path::new(&n)).is_some());
            arrivals.note(Sighting::Into(n.into(), Instant::now()));
        }
        assert_eq!(arrivals.held(), 0);
        assert_eq!(arrivals.dropped, 0);
    }

    /// Slices whose events were lost fill the names read before their
    /// event; past [`LATE_HELD`] the oldest are forgotten, not those
    /// whose event is still on its way (which, forgotten, would be held
    /// for good once it came).
    #[test]
    fn the_names_read_early_forget_the_oldest_first() {
        let mut arrivals = without_events();
        let name = |k: usize| format!("slice_{k:05}.raw");
        // read, their events lost
        for k in 0..LATE_HELD - 2 {
            arrivals.visible(Path::new(&name(k)));
        }
        // read, their events on their way
        let pending: Vec<String> = (LATE_HELD..LATE_HELD + 5).map(name).collect();
        for n in &pending {
            arrivals.visible(Path::new(n));
        }
        assert_eq!(arrivals.late.len(), LATE_HELD);
        for n in pending {
            arrivals.note(Sighting::Into(n.into(), Instant::now()));
        }
        assert_eq!(arrivals.held(), 0);
    }
}
