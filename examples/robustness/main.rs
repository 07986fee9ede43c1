//! Robustness of the method on tube shapes the presets do not cover: custom
//! phantoms built with `TubeTruth::from_path`, meshed by the batch pipeline
//! and checked against their analytic truth and the bounds.
//!
//! `cargo run --release --example robustness [FILTER] [OUT_DIR]`
//!
//! One table line per case (the figures of `evaluate`, or the error), then,
//! for every case that misses a bound, where along the tube it goes wrong
//! (worst rings: arc length s, centre error, area vs true area, plane angle,
//! worst wall distance; discarded sections; coverage; where the tracker ran
//! and `result.ended`, why it stopped). After the table: the stop reasons
//! over all cases, and every case whose rings stop short of the part of the
//! tube whose sections fit in the volume. `FILTER` keeps only
//! the cases whose name contains it; `ROBUST_RINGS=1` also prints every
//! ring of every failing case; `ROBUST_ALL=1` prints the details of passing
//! cases too; `ROBUST_FIELD=1` adds the smoothed lumen field (a
//! `SliceWindow` fed every membership slice) across the wall at mid-tube; `ROBUST_RAMP=W` overrides `input.ramp_width` (diagnostic);
//! `ROBUST_THREADS` (default 2) cases run at once, each in its own process
//! (this program with `ROBUST_CHILD=<case>`), stopped after
//! `ROBUST_TIMEOUT` s (default 20; a stopped case is reported from the rings
//! it had emitted). `ROBUST_CHILD=<case> ROBUST_REPLAY=1` replays one case
//! with the slice window and `Tracker` alone (what a case without a mesh
//! also gets), `ROBUST_TRACE=1` printing the tracker's state after each
//! slice.

mod cases;
mod replay;
mod report;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use lumenmesh::Config;
use lumenmesh::phantom::evaluate::{bounds_text, evaluate};
use lumenmesh::phantom::write_series_of;
use lumenmesh::pipeline::run_batch;

use crate::cases::{Case, cases};
use crate::replay::replay;
use crate::report::{details, field_profile, header, row, timed_out, tracking};

/// The default configuration; `ROBUST_RAMP=W` overrides `input.ramp_width`
/// (a diagnostic: W = 270 HU, the phantoms' lumen–tissue contrast, keeps
/// membership equal to the partial-volume fraction).
pub(crate) fn config() -> Config {
    let mut c = Config::default();
    if let Some(w) = std::env::var("ROBUST_RAMP")
        .ok()
        .and_then(|w| w.parse().ok())
    {
        c.input.ramp_width = w;
    }
    c
}

/// One case's table row, its details (empty when it passes) and its
/// tracking line with the short-coverage flag (None on an error).
pub(crate) type CaseOut = (String, String, Option<(String, bool)>);

/// Runs one case in this process: writes its phantom series, meshes it with
/// the batch pipeline and evaluates it (or replays the tracker on an error).
fn run_case(c: &Case, root: &Path, all_rings: bool) -> CaseOut {
    let dir = case_dir(root, c);
    let series = dir.join("series");
    let t0 = Instant::now();
    if let Err(e) = write_series_of(
        &c.spec,
        c.render.as_ref().unwrap_or(&c.truth),
        &series,
        &mut |_| {},
    ) {
        return (
            format!("{:<40} phantom error: {e}", c.name),
            String::new(),
            None,
        );
    }
    let res = run_batch(&series, &dir.join("out"), &config());
    let secs = t0.elapsed().as_secs_f64();
    match res {
        Ok(o) => {
            if let Err(e) = o.result.mesh.sanity_check() {
                eprintln!("{}: mesh sanity check: {e}", c.name);
            }
            let a = evaluate(&o.result, &c.truth);
            let mut d = if a.missed_bounds(c.narrowing).is_empty()
                && std::env::var("ROBUST_ALL").is_err()
            {
                String::new()
            } else {
                details(c, &o.result, &a, all_rings)
            };
            if std::env::var("ROBUST_FIELD").is_ok() {
                if d.is_empty() {
                    d = format!("  {}: ok\n", c.name);
                }
                d.push_str(&field_profile(c, &series, &o.result));
            }
            eprintln!("  done {} in {secs:.1} s", c.name);
            (
                row(&c.name, &a, c.narrowing),
                d,
                Some(tracking(c, &o.result)),
            )
        }
        Err(e) => {
            eprintln!("  done {} in {secs:.1} s (error)", c.name);
            // The error says no mesh; the tracker itself says why it stopped.
            let (d, t) = replay(c, &series);
            (
                format!("{:<40} ERROR: {e}", c.name),
                format!("  {}: error: {e}\n{d}", c.name),
                t,
            )
        }
    }
}

/// The folder of a case under the output root.
fn case_dir(root: &Path, c: &Case) -> PathBuf {
    root.join(c.name.replace(':', "_"))
}

/// Runs one case in a child process (this program with `ROBUST_CHILD`),
/// stopping it after `timeout` s: a case that never ends cannot hold up the
/// rest, and what it emitted is still reported.
fn run_child(c: &Case, exe: &Path, root: &Path, timeout: f64) -> CaseOut {
    let dir = case_dir(root, c);
    let result = dir.join("result.txt");
    let _ = std::fs::remove_file(&result);
    let mut child = match std::process::Command::new(exe)
        .arg("")
        .arg(root)
        .env("ROBUST_CHILD", &c.name)
        .stdin(std::process::Stdio::null())
        .spawn()
    {
        Ok(ch) => ch,
        Err(e) => return (format!("{:<40} ERROR: {e}", c.name), String::new(), None),
    };
    let t0 = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(st)) => break Some(st),
            Ok(None) if t0.elapsed().as_secs_f64() > timeout => {
                // our own child, by its handle
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            Ok(None) => std::thread::sleep(std::time::Duration::from_millis(20)),
            Err(e) => {
                return (format!("{:<40} ERROR: {e}", c.name), String::new(), None);
            }
        }
    };
    let Some(status) = status else {
        eprintln!("  TIMEOUT {} after {timeout} s", c.name);
        return timed_out(c, &dir, t0.elapsed().as_secs_f64());
    };
    let text = std::fs::read_to_string(&result).unwrap_or_default();
    let mut lines = text.splitn(3, '\n');
    let (Some(row), Some(track)) = (lines.next(), lines.next()) else {
        return (
            format!("{:<40} ERROR: the case process ended with {status}", c.name),
            format!("  {}: the case process ended with {status}\n", c.name),
            None,
        );
    };
    let d = lines.next().unwrap_or("").to_string();
    let t = track
        .split_once('\t')
        .filter(|(_, l)| !l.is_empty())
        .map(|(f, l)| (l.to_string(), f == "1"));
    (row.to_string(), d, t)
}

/// Runs the cases that match `FILTER`, each in a child process, and prints
/// the table and the summaries; or, as a child, runs one case.
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let filter = args.get(1).cloned().unwrap_or_default();
    let root = PathBuf::from(
        args.get(2)
            .cloned()
            .unwrap_or_else(|| "/tmp/lumenmesh-robustness".into()),
    );
    let all_rings = std::env::var("ROBUST_RINGS").is_ok();
    let threads: usize = std::env::var("ROBUST_THREADS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(2)
        .max(1);
    // A child: one case, its output into the case folder.
    if let Ok(name) = std::env::var("ROBUST_CHILD") {
        child(&name, &root, all_rings);
        return;
    }
    let timeout: f64 = std::env::var("ROBUST_TIMEOUT")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(20.0);
    let cases: Vec<Case> = cases()
        .into_iter()
        .filter(|c| c.name.contains(&filter))
        .collect();
    eprintln!(
        "{} cases, {threads} at a time (each in its own process, stopped after {timeout} s), in {}",
        cases.len(),
        root.display()
    );
    let exe = copy_self(&root);
    let t0 = Instant::now();
    let results = run_all(&cases, &exe, &root, threads, timeout);
    print_summary(&cases, &results, t0);
}

/// A child process (`ROBUST_CHILD=<case>`): runs the case and writes its row,
/// tracking line and details to `result.txt` in the case folder, or with
/// `ROBUST_REPLAY` replays it with the tracker alone, printing the replay.
fn child(name: &str, root: &Path, all_rings: bool) {
    let Some(c) = cases().into_iter().find(|c| c.name == name) else {
        eprintln!("no case {name}");
        std::process::exit(2);
    };
    if std::env::var("ROBUST_REPLAY").is_ok() {
        replay_child(&c, root);
        return;
    }
    let (row, d, t) = run_case(&c, root, all_rings);
    let (short, line) = t.map_or((false, String::new()), |(l, s)| (s, l));
    let text = format!("{row}\n{}\t{line}\n{d}", u8::from(short));
    let path = case_dir(root, &c).join("result.txt");
    if let Err(e) = std::fs::write(&path, text) {
        eprintln!("{}: {e}", path.display());
        std::process::exit(1);
    }
}

/// `ROBUST_REPLAY=1`: the tracker alone on the case's series (written if
/// missing), the replay printed on stdout.
fn replay_child(c: &Case, root: &Path) {
    let series = case_dir(root, c).join("series");
    if !series.join("series.toml").is_file()
        && let Err(e) = write_series_of(
            &c.spec,
            c.render.as_ref().unwrap_or(&c.truth),
            &series,
            &mut |_| {},
        )
    {
        eprintln!("{e}");
        std::process::exit(1);
    }
    let (d, t) = replay(c, &series);
    print!("{d}");
    if let Some((line, _)) = t {
        println!("    {line}");
    }
}

/// Copies this program into the output root, for the children to run: a
/// private copy, so that a rebuild of the example while we run (which
/// replaces the file) changes nothing. Exits when it cannot.
fn copy_self(root: &Path) -> PathBuf {
    let exe = root.join("robustness-bin");
    let copied = std::fs::create_dir_all(root)
        .and_then(|_| std::fs::copy("/proc/self/exe", &exe))
        .or_else(|_| std::fs::copy(std::env::current_exe()?, &exe));
    if let Err(e) = copied {
        eprintln!("cannot copy this program to {}: {e}", exe.display());
        std::process::exit(1);
    }
    exe
}

/// Runs every case in its own child process, `threads` at a time: the
/// outputs in the order of `cases`.
fn run_all(
    cases: &[Case],
    exe: &Path,
    root: &Path,
    threads: usize,
    timeout: f64,
) -> Vec<Option<CaseOut>> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<CaseOut>>> = Mutex::new(vec![None; cases.len()]);
    std::thread::scope(|sc| {
        for _ in 0..threads {
            sc.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    if k >= cases.len() {
                        break;
                    }
                    let r = run_child(&cases[k], exe, root, timeout);
                    results.lock().unwrap()[k] = Some(r);
                }
            });
        }
    });
    results.into_inner().unwrap()
}

/// Prints the table, the bounds and the count of failing cases (with the
/// time since `t0`), the stop reasons, the short cases, and the details of
/// every failing case.
fn print_summary(cases: &[Case], results: &[Option<CaseOut>], t0: Instant) {
    println!("{}", header());
    for (line, _, _) in results.iter().flatten() {
        println!("{line}");
    }
    let failing: Vec<&String> = results
        .iter()
        .flatten()
        .map(|(_, d, _)| d)
        .filter(|d| !d.is_empty())
        .collect();
    println!(
        "\nbounds: {}\n{} of {} cases miss a bound or error out ({:.0} s)",
        bounds_text(),
        failing.len(),
        results.len(),
        t0.elapsed().as_secs_f64()
    );
    print_tracking_summary(cases, results);
    for d in failing {
        print!("\n{d}");
    }
}

/// Why the tracking stopped, over every case; and every case whose rings
/// stop short of the sectionable part of the tube.
fn print_tracking_summary(cases: &[Case], results: &[Option<CaseOut>]) {
    let mut why: Vec<(String, usize)> = Vec::new();
    for (_, _, t) in results.iter().flatten() {
        if let Some((line, _)) = t {
            let reason = line.split("ended: ").nth(1).unwrap_or("").to_string();
            match why.iter_mut().find(|(r, _)| *r == reason) {
                Some((_, n)) => *n += 1,
                None => why.push((reason, 1)),
            }
        }
    }
    println!("\ntracking ended (cases per reason):");
    for (r, n) in &why {
        println!("  {n:4} × {r}");
    }
    println!("cases whose rings stop > 2 mm short of the sectionable tube (short at start / end):");
    for (r, c) in results.iter().zip(cases) {
        if let Some((_, _, Some((line, true)))) = r {
            println!("  {:<40} {line}", c.name);
        }
    }
}
