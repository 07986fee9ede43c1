//! Simulated acquisition at real pace: `lumenmesh simulate` writes a series
//! while `lumenmesh watch` meshes it. Correctness only (never a timing):
//! every slice consumed, the ring log complete, rings in the log before the
//! acquisition ended, and the live mesh equal to the batch mesh of the same
//! slices, vertex by vertex.

mod common;
use common::vtk_points;

use std::path::Path;
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(common::BIN)
}

fn run_ok(cmd: &mut Command) {
    let out = cmd.output().expect("run lumenmesh");
    assert!(
        out.status.success(),
        "{:?} failed: {}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `lumenmesh mesh SRC --out OUT`, which must succeed.
fn mesh_batch(src: &Path, out: &Path) {
    run_ok(bin().arg("mesh").arg(src).arg("--out").arg(out));
}

fn report(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("report.json")).expect("json")
}

/// Returns the live run's report.
fn live_equals_batch(preset: &str, extra: &[&str], rate: &str) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("source");
    let live = dir.path().join("live");
    run_ok(
        bin()
            .args(["phantom", preset, "--out"])
            .arg(&src)
            .args(extra),
    );
    // The watcher starts first and waits for the scanner.
    let watcher = bin()
        .arg("watch")
        .arg(&live)
        .arg("--out")
        .arg(dir.path().join("out_live"))
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn watch");
    run_ok(
        bin()
            .args(["simulate", "--from"])
            .arg(&src)
            .arg("--to")
            .arg(&live)
            .args(["--rate", rate, "--jitter-ms", "3"]),
    );
    assert_watch_ok(watcher);
    mesh_batch(&src, &dir.path().join("out_batch"));

    let (rl, rb) = (
        report(&dir.path().join("out_live/report.json")),
        report(&dir.path().join("out_batch/report.json")),
    );
    let n_slices = std::fs::read_dir(&src)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".raw")
        })
        .count();
    assert_eq!(
        rl["slices"].as_u64().unwrap() as usize,
        n_slices,
        "every slice consumed"
    );
    assert_eq!(rl["mode"], "live");
    assert_eq!(rb["mode"], "batch");
    // Arrival is when a slice became visible (file-system events, or the
    // polling loop where there are none); the writer's part before it is
    // reported apart, per slice, and is never negative.
    assert_eq!(rb["arrival_stamp"], "modification time");
    assert!(rb["writer_ms"].is_null());
    let stamp = rl["arrival_stamp"].as_str().unwrap();
    assert!(
        stamp == "file-system events" || stamp == "polling",
        "{stamp}"
    );
    let writer = rl["slice_writer_ms"].as_array().unwrap();
    assert_eq!(writer.len(), n_slices);
    assert!(
        writer.iter().all(|w| w.as_f64().is_some_and(|w| w >= 0.0)),
        "{writer:?}"
    );
    assert!(rl["writer_ms"]["p50"].as_f64().is_some());

    // The ring log is complete: one valid line per ring, in order.
    let log = std::fs::read_to_string(dir.path().join("out_live/rings.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).expect("ring line"))
        .collect();
    let rings = rl["rings"].as_array().unwrap();
    assert_eq!(lines.len(), rings.len());
    for (i, l) in lines.iter().enumerate() {
        assert_eq!(l["index"].as_u64().unwrap() as usize, i);
    }
    // Rings were in the log before the acquisition ended.
    let last_arrival = rl["slice_arrival_ms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .fold(0.0, f64::max);
    let early = rings
        .iter()
        .filter(|r| r["emitted_ms"].as_f64().unwrap() < last_arrival)
        .count();
    assert!(
        early * 2 > rings.len(),
        "only {early} of {} rings emitted before the last slice arrived",
        rings.len()
    );

    // The live mesh is the batch mesh.
    let (pl, pb) = (
        vtk_points(&dir.path().join("out_live/mesh.vtk")),
        vtk_points(&dir.path().join("out_batch/mesh.vtk")),
    );
    assert_eq!(pl.len(), pb.len(), "vertex count");
    assert!(!pl.is_empty());
    for (a, b) in pl.iter().zip(&pb) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-6, "vertex {a:?} vs {b:?}");
        }
    }
    rl
}

/// The pelvis at 50 slices/s: the candidates' rings are held until the
/// urethra leaving the bladder is chosen, then sent; live = batch, and the
/// start lag (slices between a first ring's centre and the slice that let
/// it out) stays within 40 slices.
#[test]
fn live_pelvis_holds_rings_only_until_the_choice() {
    let rl = live_equals_batch("pelvis", &["--slices", "70"], "50");
    let start_lag = rl["start_lag_slices"].as_u64().unwrap();
    assert!(start_lag <= 40, "start lag {start_lag} slices");
    let chosen: Vec<_> = rl["selection"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["state"] == "chosen")
        .collect();
    assert_eq!(chosen.len(), 1);
    assert!(chosen[0]["bladder_neck"].is_array(), "{chosen:?}");
}

#[test]
fn live_urethra_at_50_slices_per_s_equals_batch() {
    live_equals_batch(
        "urethra",
        &[
            "--width",
            "64",
            "--height",
            "64",
            "--slices",
            "40",
            "--spacing",
            "0.7,0.7,1.5",
        ],
        "50",
    );
}

#[test]
fn live_ct_curved_tube_equals_batch() {
    live_equals_batch(
        "curved",
        &[
            "--width", "72", "--height", "72", "--slices", "45", "--dtype", "i16",
        ],
        "80",
    );
}

/// Ctrl-C (SIGINT) mid-acquisition: watch finishes what is in flight and
/// writes every output for the slices that arrived.
#[test]
fn sigint_during_acquisition_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("source");
    let live = dir.path().join("live");
    let out = dir.path().join("out");
    run_ok(
        bin()
            .args([
                "phantom", "straight", "--width", "64", "--height", "64", "--slices", "80", "--out",
            ])
            .arg(&src),
    );
    let watcher = bin()
        .arg("watch")
        .arg(&live)
        .arg("--out")
        .arg(&out)
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn watch");
    let mut sim = bin()
        .args(["simulate", "--from"])
        .arg(&src)
        .arg("--to")
        .arg(&live)
        .args(["--rate", "40"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until about half the slices are written, then interrupt.
    let t = std::time::Instant::now();
    while !live.join("slice_00040.raw").exists() && t.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let kill = Command::new("kill")
        .args(["-INT", &watcher.id().to_string()])
        .status()
        .expect("kill");
    assert!(kill.success());
    let res = watcher.wait_with_output().unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    assert!(
        res.status.success(),
        "watch after SIGINT: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    for f in lumenmesh::OUTPUT_FILES {
        assert!(out.join(f).is_file(), "{f} missing after SIGINT");
    }
    let r = report(&out.join("report.json"));
    let slices = r["slices"].as_u64().unwrap();
    assert!((30..80).contains(&slices), "{slices} slices consumed");
    assert!(r["rings"].as_array().unwrap().len() > 10);
}

/// Every line of a ring log checked (CRC) and parsed; the ring indices.
fn log_indices(path: &Path) -> Vec<usize> {
    let text = std::fs::read_to_string(path).expect("rings.jsonl");
    assert!(text.is_empty() || text.ends_with('\n'), "log ends torn");
    text.lines()
        .map(|l| {
            lumenmesh::decode_line(l)
                .unwrap_or_else(|e| panic!("bad log line: {e}"))
                .ring
                .index
        })
        .collect()
}

/// SIGKILL mid-acquisition (no chance to flush or write anything), a torn
/// half line at the log's end as a crash mid-write leaves it, then
/// `watch --resume` while the scanner goes on: every complete ring kept,
/// the torn line dropped, no ring twice, and exactly the mesh of a run
/// that was never interrupted.
#[test]
fn sigkill_then_resume_gives_the_uninterrupted_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("source");
    let live = dir.path().join("live");
    let out = dir.path().join("out");
    run_ok(
        bin()
            .args(["phantom", "urethra", "--slices", "90", "--out"])
            .arg(&src),
    );
    let watcher = bin()
        .arg("watch")
        .arg(&live)
        .arg("--out")
        .arg(&out)
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn watch");
    let mut sim = bin()
        .args(["simulate", "--from"])
        .arg(&src)
        .arg("--to")
        .arg(&live)
        .args(["--rate", "40"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill once a dozen rings are in the log and the scan is still going.
    let log = out.join("rings.jsonl");
    let before = kill_after_rings(watcher, &log, 12, &live, &out);
    // A crash mid-write leaves half a line.
    let text = std::fs::read_to_string(&log).unwrap();
    let first = text.lines().next().unwrap();
    std::fs::write(&log, format!("{text}{}", &first[..first.len() / 2])).unwrap();

    let resumed = bin()
        .arg("watch")
        .arg(&live)
        .arg("--out")
        .arg(&out)
        .arg("--resume")
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn watch --resume");
    let sim_status = sim.wait().unwrap();
    assert!(sim_status.success());
    let res = resumed.wait_with_output().unwrap();
    assert!(
        res.status.success(),
        "watch --resume: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    run_ok(
        bin()
            .arg("mesh")
            .arg(&src)
            .arg("--out")
            .arg(dir.path().join("ref")),
    );

    assert_resumed_is_uninterrupted(&out, &dir.path().join("ref"), before);
}

/// SIGKILLs `watcher` once `rings` rings are in its `log` (the scan into
/// `live` still going), and checks that it left no report; the rings the
/// log holds.
fn kill_after_rings(
    mut watcher: std::process::Child,
    log: &Path,
    rings: usize,
    live: &Path,
    out: &Path,
) -> usize {
    let t = std::time::Instant::now();
    let count = || {
        std::fs::read_to_string(log)
            .map(|s| s.lines().count())
            .unwrap_or(0)
    };
    while count() < rings && t.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    watcher.kill().expect("SIGKILL"); // std's kill is SIGKILL on Unix
    watcher.wait().unwrap();
    assert!(
        !live.join("slice_00089.raw").exists(),
        "the scan ended before the kill: the test proves nothing"
    );
    assert!(!out.join("report.json").exists(), "killed: no report yet");
    let before = log_indices(log).len();
    assert!(before >= rings, "{before} rings before the kill");
    before
}

/// The resumed run's outputs in `out` are those of the uninterrupted run
/// in `reference`: each ring once, in order, the mesh vertex by vertex,
/// and the report says how many rings were recovered and checked.
fn assert_resumed_is_uninterrupted(out: &Path, reference: &Path, before: usize) {
    let log = out.join("rings.jsonl");
    let got = log_indices(&log);
    let want = log_indices(&reference.join("rings.jsonl"));
    assert_eq!(
        got,
        (0..want.len()).collect::<Vec<_>>(),
        "each ring once, in order"
    );
    let r = report(&out.join("report.json"));
    assert_eq!(
        r["resumed"]["rings_recovered"].as_u64().unwrap() as usize,
        before
    );
    assert_eq!(
        r["resumed"]["rings_verified"].as_u64().unwrap() as usize,
        before
    );
    assert!(
        r["resumed"]["dropped"].as_str().unwrap().contains("torn"),
        "{}",
        r["resumed"]
    );
    assert_eq!(r["rings"].as_array().unwrap().len(), want.len());
    let (a, b) = (
        vtk_points(&out.join("mesh.vtk")),
        vtk_points(&reference.join("mesh.vtk")),
    );
    assert_eq!(a.len(), b.len());
    assert!(!a.is_empty());
    assert_eq!(a, b, "the resumed mesh is the uninterrupted one, exactly");
}

/// A small straight phantom in `DIR/source`, an empty `DIR/live`, and
/// `watch` already waiting on it (meshing into `DIR/out_live`).
fn phantom_and_waiting_watch(
    dir: &Path,
) -> (std::path::PathBuf, std::path::PathBuf, std::process::Child) {
    let src = dir.join("source");
    let live = dir.join("live");
    run_ok(
        bin()
            .args(["phantom", "straight", "--out"])
            .arg(&src)
            .args(["--slices", "30", "--width", "64", "--height", "64"]),
    );
    std::fs::create_dir(&live).unwrap();
    let watcher = bin()
        .arg("watch")
        .arg(&live)
        .arg("--out")
        .arg(dir.join("out_live"))
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn watch");
    (src, live, watcher)
}

/// Writes `bytes` to `path` in place (no rename), in two parts `pause_ms`
/// apart, as a writer that does not follow the series contract would.
fn write_in_two_parts(path: &Path, bytes: &[u8], pause_ms: u64) {
    use std::io::Write;
    let mut f = std::fs::File::create(path).unwrap();
    let half = bytes.len() / 2;
    f.write_all(&bytes[..half]).unwrap();
    f.flush().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(pause_ms));
    f.write_all(&bytes[half..]).unwrap();
}

fn assert_watch_ok(watcher: std::process::Child) {
    let out = watcher.wait_with_output().expect("watch");
    assert!(
        out.status.success(),
        "watch failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A writer that writes each raw slice in place (in two halves, 30 ms
/// apart) instead of renaming it into place: watch waits for each file to
/// be whole and gives the batch mesh of the same slices, vertex by vertex.
#[test]
fn slices_written_in_place_are_read_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (src, live, watcher) = phantom_and_waiting_watch(dir.path());
    std::fs::copy(src.join("series.toml"), live.join("series.toml")).unwrap();
    for k in 0..30 {
        let name = format!("slice_{k:05}.raw");
        write_in_two_parts(
            &live.join(&name),
            &std::fs::read(src.join(&name)).unwrap(),
            30,
        );
    }
    assert_watch_ok(watcher);
    mesh_batch(&src, &dir.path().join("out_batch"));
    let live_pts = vtk_points(&dir.path().join("out_live/mesh.vtk"));
    let batch_pts = vtk_points(&dir.path().join("out_batch/mesh.vtk"));
    assert!(!batch_pts.is_empty());
    assert_eq!(live_pts, batch_pts);
    assert_eq!(
        report(&dir.path().join("out_live/report.json"))["slices"],
        30
    );
}

/// A writer that writes `series.toml` in place, in two parts 150 ms apart
/// (the first not yet valid TOML): watch, already waiting, reads it once
/// whole and meshes the series.
#[test]
fn a_series_description_written_in_place_is_read_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (src, live, watcher) = phantom_and_waiting_watch(dir.path());
    std::thread::sleep(std::time::Duration::from_millis(200));
    write_in_two_parts(
        &live.join("series.toml"),
        &std::fs::read(src.join("series.toml")).unwrap(),
        150,
    );
    for k in 0..30 {
        let name = format!("slice_{k:05}.raw");
        std::fs::copy(src.join(&name), live.join(&name)).unwrap();
    }
    assert_watch_ok(watcher);
    assert_eq!(
        report(&dir.path().join("out_live/report.json"))["slices"],
        30
    );
}
