//! Fuzz target: `vrft::signals::csv::read` (tests/mutants.rs reads the same seed corpus). Any panic,
//! abort or allocation past libFuzzer's -rss_limit_mb is a finding.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = vrft::signals::csv::read(data, Path::new("fuzz"));
});
