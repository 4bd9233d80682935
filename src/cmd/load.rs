//! Loading a flight for `tune` and `eval`: detect the format, read it, put it on the uniform
//! grid, and collect what the user should be told. The one place where a file becomes a
//! `Signals` record.

use std::path::Path;

use anyhow::Context;
use vrft::log::{self, Autopilot, Format, Marker, ReadOptions};
use vrft::signals::{resample, Channel, Signals};

/// A flight ready for tuning or evaluation.
pub struct Loaded {
    /// The record.
    pub signals: Signals,
    /// Excitation spans marked by the log.
    pub markers: Vec<Marker>,
    /// Warnings from reading.
    pub warnings: Vec<String>,
    /// Autopilot, when known.
    pub autopilot: Autopilot,
    /// The log's parameters.
    pub params: std::collections::BTreeMap<String, f64>,
    /// Whether the log's streams are fast enough for each loop (logs only, not the CSV).
    pub rates: Option<vrft::log::mavlink_map::RateReport>,
}

/// Reads any supported file into a uniform record.
pub fn load(
    path: &Path,
    needed: &[Channel],
    needs: Option<vrft::log::mavlink_map::RateNeeds>,
    opts: &ReadOptions,
) -> anyhow::Result<Loaded> {
    let head = log::read_head(path)?;
    let format = log::detect(path, &head).with_context(|| {
        format!(
            "cannot tell the format of `{}` from its first bytes or its extension; vrft reads the canonical .csv, .tlog, .ulg, .bin and .mcap",
            path.display()
        )
    })?;
    if format == Format::Csv {
        let rec = vrft::signals::csv::read_path(path)?;
        return Ok(Loaded {
            signals: rec.signals,
            markers: Vec::new(),
            warnings: rec.warnings,
            autopilot: Autopilot::Unknown,
            params: Default::default(),
            rates: None,
        });
    }
    let data = log::read(path, format, opts)?;
    let g = resample::to_grid(&data.raw, None).with_context(|| {
        format!(
            "cannot build the canonical signals from `{}`",
            path.display()
        )
    })?;
    let missing: Vec<&str> = needed
        .iter()
        .filter(|c| g.missing.contains(c))
        .map(|c| c.name())
        .collect();
    if !missing.is_empty() {
        anyhow::bail!(
            "`{}` ({}) has no data for {}; see `vrft inspect {}` and docs/formats.md for the messages each channel comes from",
            path.display(),
            format.name(),
            missing.join(", "),
            path.display()
        );
    }
    let rates = needs.map(|n| vrft::log::mavlink_map::rate_report(&data.raw, data.autopilot, n, None));
    let mut warnings = data.warnings;
    warnings.extend(g.warnings);
    Ok(Loaded {
        rates,
        signals: g.signals,
        markers: data.markers,
        warnings,
        autopilot: data.autopilot,
        params: data.params,
    })
}

/// Prints warnings on stderr unless quiet.
pub fn warn_all(warnings: &[String], quiet: bool) {
    if quiet {
        return;
    }
    for w in warnings {
        eprintln!("warning: {w}");
    }
}
