//! Fuzz regressions: every file under `tests/fuzz_cases/<target>/` is run
//! through the same harness function as the `cargo fuzz` target of that name
//! (`fuzz/src/lib.rs`), and must come back as `Ok` or as a typed error that
//! names the file, never as a panic.
//!
//! The name of a case says what it must give: `ok_*` must be accepted,
//! `bad_*` must be refused (hand-made nasty inputs); anything else — the
//! `crash-*`, `oom-*` and `timeout-*` files that `fuzz/run.sh` copies here —
//! only must not panic.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

#[allow(dead_code)]
#[path = "../fuzz/src/lib.rs"]
mod harness;

type Harness = fn(&Path, &[u8]) -> lumenmesh::Result<()>;

/// The cases of one target, sorted; the folder must exist and hold some.
fn cases(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz_cases")
        .join(target);
    let entries =
        std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()));
    let mut files: Vec<PathBuf> = entries
        .map(|e| e.expect("readable folder entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{} holds no case", dir.display());
    files
}

/// Runs every case of `target` and fails with the list of those that did
/// not give what they must.
fn replay(target: &str, run: Harness) {
    let files = cases(target);
    let mut failures = Vec::new();
    for file in &files {
        let name = file.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let data =
            std::fs::read(file).unwrap_or_else(|e| panic!("cannot read {}: {e}", file.display()));
        // The file itself is the label, so every error must name it.
        let outcome = match catch_unwind(AssertUnwindSafe(|| run(file, &data))) {
            Err(_) => Err("panicked (message above)".to_string()),
            Ok(Ok(())) if name.starts_with("bad_") => Err("was accepted".to_string()),
            Ok(Err(e)) if name.starts_with("ok_") => Err(format!("was refused: {e}")),
            Ok(Err(e)) if !e.to_string().contains(&file.display().to_string()) => {
                Err(format!("error does not name the file: {e}"))
            }
            Ok(_) => Ok(()),
        };
        if let Err(why) = outcome {
            failures.push(format!("{}: {why}", file.display()));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} {target} cases failed:\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
}

#[test]
fn series_toml_cases() {
    replay("series_toml", harness::series_toml);
}

#[test]
fn slice_intake_cases() {
    replay("slice_intake", harness::slice_intake);
}

#[test]
fn config_toml_cases() {
    replay("config_toml", harness::config_toml);
}
