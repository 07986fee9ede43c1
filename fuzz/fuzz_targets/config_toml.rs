#![no_main]
//! `cargo fuzz run config_toml`: see `fuzz/README.md` and `lumenmesh_fuzz::config_toml`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // An Err is the right answer to bad input; only a panic, an abort or a
    // blown memory or time limit is a finding.
    let _ = lumenmesh_fuzz::config_toml(std::path::Path::new("fuzz-input"), data);
});
