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
    pub warnings: Vec<vrft::Warning>,
    /// Autopilot, when known.
    pub autopilot: Autopilot,
    /// The log's parameters.
    pub params: std::collections::BTreeMap<String, f64>,
    /// Why the log's streams are too slow for the inner loop, if they are (logs only).
    pub inner_refusal: Option<String>,
    /// Why they are too slow for the outer loop, if they are.
    pub outer_refusal: Option<String>,
}

/// Rate check for onboard logs (ULog, DataFlash): the same rule as the telemetry check (20
/// samples per radian of the loop's reference bandwidth), with logging advice.
fn onboard_rates(
    raw: &vrft::signals::RawSignals,
    needs: vrft::log::mavlink_map::RateNeeds,
    format: Format,
) -> (Option<String>, Option<String>) {
    let hz = |c: Channel| {
        raw.get(c)
            .and_then(|s| s.median_interval())
            .filter(|d| *d > 0.0)
            .map(|d| 1.0 / d)
    };
    let advice = match format {
        Format::Dataflash => "log at the loop rate: on ArduPilot enable fast attitude (ATTITUDE_FAST) and PID in LOG_BITMASK",
        _ => "log at the loop rate: on PX4 set SDLOG_PROFILE to include high rate and system identification",
    };
    let check = |omega: f64, chans: &[Channel], which: &str| -> Option<String> {
        let need = 20.0 * omega / (2.0 * std::f64::consts::PI);
        let slow: Vec<String> = chans
            .iter()
            .filter_map(|&c| {
                hz(c)
                    .filter(|r| *r < need)
                    .map(|r| format!("{} at {r:.1} Hz", c.name()))
            })
            .collect();
        (!slow.is_empty()).then(|| {
            format!(
                "the {which} loop cannot be tuned from these signals: its reference model (ω = {omega} rad/s) needs every signal it reads at {need:.0} Hz or more (20 samples per radian of bandwidth), and the log has {}; {advice}",
                slow.join(", ")
            )
        })
    };
    (
        check(
            needs.inner_omega,
            &[
                Channel::RollRate,
                Channel::PitchRate,
                Channel::RollCmd,
                Channel::PitchCmd,
            ],
            "inner (rate)",
        ),
        check(
            needs.outer_omega,
            &[Channel::Roll, Channel::Pitch],
            "outer (attitude)",
        ),
    )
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
    // the progress line (drawn only on a terminal, see term.rs) lives until the read ends
    let progress = vrft::log::progress::Progress::new();
    if let Ok(m) = std::fs::metadata(path) {
        progress.set_total(m.len());
    }
    let line = super::term::ProgressLine::start(&progress, format!("reading {}", path.display()));
    if format == Format::Csv {
        let rec = vrft::signals::csv::read_path_with_progress(path, &|b| progress.set(b));
        line.finish();
        let rec = rec?;
        return Ok(Loaded {
            signals: rec.signals,
            markers: Vec::new(),
            warnings: rec.warnings,
            autopilot: Autopilot::Unknown,
            params: Default::default(),
            inner_refusal: None,
            outer_refusal: None,
        });
    }
    let opts = ReadOptions {
        progress: Some(progress.clone()),
        ..opts.clone()
    };
    let data = log::read(path, format, &opts);
    line.finish();
    let data = data?;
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
    let (inner_refusal, outer_refusal) = match (needs, format) {
        (None, _) => (None, None),
        (Some(n), Format::Tlog | Format::Mcap)
            if data.autopilot != Autopilot::Px4 || format == Format::Tlog =>
        {
            let r = vrft::log::mavlink_map::rate_report(&data.raw, data.autopilot, n, None);
            (r.inner_refusal(), r.outer_refusal())
        }
        (Some(n), _) => onboard_rates(&data.raw, n, format),
    };
    let mut warnings = data.warnings;
    warnings.extend(g.warnings);
    Ok(Loaded {
        inner_refusal,
        outer_refusal,
        signals: g.signals,
        markers: data.markers,
        warnings,
        autopilot: data.autopilot,
        params: data.params,
    })
}

/// Prints warnings on stderr unless quiet.
pub fn warn_all(warnings: &[vrft::Warning], quiet: bool) {
    if quiet {
        return;
    }
    for w in warnings {
        super::term::warning(&w.to_string());
    }
}
