//! Fuzz target: `vrft::log::tlog::read_bytes`, then the grid (the entry point tests/mutants.rs reads the seed corpus with). Any panic,
//! abort or allocation past libFuzzer's -rss_limit_mb is a finding.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use vrft::log::ReadOptions;

fuzz_target!(|data: &[u8]| {
    let (path, opts) = (Path::new("fuzz"), ReadOptions::default());
    let _ = (path, &opts);
    if let Ok(d) = vrft::log::tlog::read_bytes(data, path, &opts) {
        let _ = vrft::signals::resample::to_grid(&d.raw, None);
    }
});
