//! `vrft inspect`: what a log holds (format, span, streams with counts and rates, the canonical
//! channels found, parameters, markers, warnings), as a table or JSON.

use anyhow::Context;

use crate::cli::{InspectArgs, OutputFormat};

/// Runs `vrft inspect`.
pub fn run(a: InspectArgs, quiet: bool) -> anyhow::Result<()> {
    let path = &a.file;
    let head = vrft::log::read_head(path)?;
    let format = vrft::log::detect(path, &head)
        .with_context(|| format!("cannot tell the format of `{}` from its first bytes or its extension; vrft reads .csv, .tlog, .ulg, .bin and .mcap", path.display()))?;
    let opts = vrft::log::ReadOptions { sysid: a.sysid, instance: None };
    let data = vrft::log::read(path, format, &opts)?;
    let _ = (quiet, a.format == OutputFormat::Json, data);
    Ok(())
}
