//! What every fuzz target does with its input: read it as one log format through
//! `vrft::log::read_bytes`, and put what was read on the grid. A panic, an abort or an allocation past
//! libFuzzer's `-rss_limit_mb` on the way is a finding; an error is the expected answer to most inputs.

use std::path::Path;

use vrft::log::{Format, ReadOptions};

/// Reads `data` as a log of `format` (named "fuzz" in messages) and, when it reads, builds the grid.
pub fn read_then_grid(data: &[u8], format: Format) {
    let opts = ReadOptions::default();
    if let Ok(log) = vrft::log::read_bytes(data, format, Path::new("fuzz"), &opts) {
        let _ = vrft::signals::resample::to_grid(&log.raw, None);
    }
}
