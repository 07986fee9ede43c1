#![no_main]
//! `cargo fuzz run slice_intake`: see `fuzz/README.md` and `lumenmesh_fuzz::slice_intake`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // An Err is the right answer to bad input; only a panic, an abort or a
    // blown memory or time limit is a finding.
    let _ = lumenmesh_fuzz::slice_intake(std::path::Path::new("fuzz-input"), data);
});
