//! Loading a flight for `tune` and `eval`: detect the format, read it, put it on the uniform
//! grid, and collect what the user should be told. The one place where a file becomes a
//! `Signals` record.

use std::path::Path;

use anyhow::Context;
use vrft::log::mavlink_map::RateNeeds;
use vrft::log::{self, Autopilot, Format, Marker, ReadOptions};
use vrft::signals::flight::{FlightState, VehicleClass};
use vrft::signals::{resample, Channel, Signals};
use vrft::vrft::ReferenceSpec;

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
    /// Why the log's streams are too slow for the inner loop, if they are (logs only).
    pub inner_refusal: Option<String>,
    /// Why they are too slow for the outer loop, if they are.
    pub outer_refusal: Option<String>,
}

/// Why each loop cannot be tuned from the log's streams (inner, outer), if it cannot: the one
/// rate rule of `tune`, `report`, `eval`, `windows` and `inspect` (20 samples per radian of the
/// loop's reference bandwidth, METHOD §10), with the telemetry or logging advice of the format.
pub fn rate_refusals(
    data: &vrft::log::LogData,
    format: Format,
    needs: RateNeeds,
) -> (Option<String>, Option<String>) {
    let telemetry =
        format == Format::Tlog || (format == Format::Mcap && data.autopilot != Autopilot::Px4);
    if telemetry {
        let r = vrft::log::mavlink_map::rate_report(&data.raw, data.autopilot, needs, None);
        (r.inner_refusal(), r.outer_refusal())
    } else {
        onboard_rates(&data.raw, needs, format)
    }
}

/// The rates a command needs: those of its reference models (the defaults for a model given as a
/// transfer function, which has no single ω).
pub fn needs_of(inner: Option<&ReferenceSpec>, outer: Option<&ReferenceSpec>) -> RateNeeds {
    let d = RateNeeds::default();
    let omega = |r: Option<&ReferenceSpec>, dflt: f64| match r {
        Some(ReferenceSpec::SecondOrder { omega, .. }) => *omega,
        _ => dflt,
    };
    RateNeeds {
        inner_omega: omega(inner, d.inner_omega),
        outer_omega: omega(outer, d.outer_omega),
    }
}

/// Refuses a log whose vehicle cannot be tuned or never flew (METHOD §15), and says what else
/// the user must know about its flight state.
pub fn check_flight(path: &Path, flight: &FlightState) -> anyhow::Result<Vec<String>> {
    let what = |f: &FlightState| {
        f.vehicle_source
            .as_deref()
            .map_or(String::new(), |s| format!(" ({s})"))
    };
    if !flight.vehicle.tunable() {
        anyhow::bail!(
            "`{}` was written by a {}{}: vrft tunes the attitude loops of multirotors (and of VTOLs in multicopter flight) only",
            path.display(),
            flight.vehicle.name(),
            what(flight)
        );
    }
    if flight.armed.as_ref().is_some_and(|a| a.is_empty()) {
        anyhow::bail!(
            "`{}`: the vehicle was never armed in this log ({} never says armed), so it never flew and there is nothing to tune or score; use the log of a flight",
            path.display(),
            flight.sources.first().map_or("the log", String::as_str)
        );
    }
    if flight.flying().is_some_and(|f| f.is_empty()) {
        anyhow::bail!(
            "`{}`: the vehicle was armed but never airborne{} ({}), so there is nothing to tune or score; use the log of a flight",
            path.display(),
            if flight.vehicle == VehicleClass::Vtol { " in multicopter flight" } else { "" },
            flight.sources.join(", ")
        );
    }
    let mut notes = Vec::new();
    if flight.vehicle == VehicleClass::Vtol {
        notes.push(format!(
            "the vehicle is a VTOL{}: only its multicopter phases are used",
            what(flight)
        ));
    }
    if flight.unknown() {
        notes.push(
            "the log records no arming or landing state: every sample is treated as flying (check the spans with `vrft windows`)"
                .into(),
        );
    }
    Ok(notes)
}

/// Rate check for onboard logs (ULog, DataFlash): the same rule as the telemetry check (20
/// samples per radian of the loop's reference bandwidth), with logging advice.
fn onboard_rates(
    raw: &vrft::signals::RawSignals,
    needs: RateNeeds,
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

/// Reads any supported file into a uniform record. `needs` are the reference models the command
/// uses (the defaults where it has none), for the one rate rule ([`rate_refusals`]).
pub fn load(
    path: &Path,
    needed: &[Channel],
    needs: RateNeeds,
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
    let flight_notes = check_flight(path, &data.raw.flight)?;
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
    let (inner_refusal, outer_refusal) = rate_refusals(&data, format, needs);
    let mut warnings = data.warnings;
    warnings.extend(flight_notes);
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
pub fn warn_all(warnings: &[String], quiet: bool) {
    if quiet {
        return;
    }
    for w in warnings {
        super::term::warning(w);
    }
}
