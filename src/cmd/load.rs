//! Loading a flight for `tune`, `eval`, `windows` and `report`: [`vrft::pipeline::load`] with a
//! progress line on the terminal while the file is read, and the warnings printed.

use std::path::Path;

use vrft::log::ReadOptions;
use vrft::signals::Channel;

pub use vrft::pipeline::Loaded;

/// Reads any supported file into a uniform record, drawing a progress line while it reads.
pub fn load(
    path: &Path,
    needed: &[Channel],
    needs: Option<vrft::log::mavlink_map::RateNeeds>,
    opts: &ReadOptions,
) -> anyhow::Result<Loaded> {
    let progress = vrft::log::progress::Progress::new();
    let opts = ReadOptions {
        progress: Some(progress.clone()),
        ..opts.clone()
    };
    let line = super::term::ProgressLine::start(&progress, format!("reading {}", path.display()));
    let loaded = vrft::pipeline::load(path, needed, needs, &opts);
    line.finish();
    loaded
}

/// Prints warnings on stderr unless quiet (de-duplicated and grouped: [`super::term::warn_all`]).
pub fn warn_all(warnings: &[vrft::Warning], quiet: bool) {
    if !quiet {
        super::term::warn_all(warnings);
    }
}
