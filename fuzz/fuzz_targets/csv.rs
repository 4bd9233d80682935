//! Fuzz target: `vrft::signals::csv::read` (the entry point tests/mutants.rs reads the seed corpus with). Any panic,
//! abort or allocation past libFuzzer's -rss_limit_mb is a finding.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use vrft::log::ReadOptions;

fuzz_target!(|data: &[u8]| {
    let (path, opts) = (Path::new("fuzz"), ReadOptions::default());
    let _ = (path, &opts);
    let _ = vrft::signals::csv::read(data, path);
});
