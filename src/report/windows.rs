//! The report of `vrft windows`: every span found in a flight (excitation windows, marker spans,
//! broadband spans, doublets, pulses, 3-2-1-1s), what was refused and why, what `tune` would use
//! and the `--window` arguments that pin each span; rendered as a table or JSON.

use std::fmt::Write;

use serde::Serialize;

use super::{RejectedReport, RenderError};
use crate::signals::{Axis, Signals};
use crate::window::select::{pin_arg, Survey};

/// One span in the report.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct FoundReport {
    /// `roll`, `pitch`, or null (both).
    pub axis: Option<Axis>,
    /// The rule that found it: `excitation`, `marker`, `broadband`, `doublet`, `pulse`, `3211`.
    pub rule: &'static str,
    /// Where it came from (a channel, or the marker's source).
    pub source: String,
    /// Start, s (the log's clock).
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// First sample.
    pub first: usize,
    /// Last sample.
    pub last: usize,
    /// Samples.
    pub samples: usize,
    /// Amplitude (see `amplitude_unit`).
    pub amplitude: Option<f64>,
    /// `rad` or `normalised moment`.
    pub amplitude_unit: &'static str,
    /// Manoeuvre duration, s.
    pub period_s: Option<f64>,
    /// Set-point trim of a manoeuvre, rad.
    pub trim: Option<f64>,
    /// Confidence of a manoeuvre, in [0, 1].
    pub confidence: Option<f64>,
    /// The instrument valid on the span.
    pub instrument: Option<&'static str>,
    /// `tune` or `eval` when that command uses the span by default.
    pub used_by: Option<&'static str>,
    /// The `--window` argument that pins it.
    pub pin: String,
}

/// What `vrft windows` reports.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct WindowsReport {
    /// Sample time, s.
    pub ts: f64,
    /// First sample's time, s.
    pub start_s: f64,
    /// Last sample's time, s.
    pub end_s: f64,
    /// The rule `tune` would take its windows from: `excitation`, `marker`, `broadband`, `none`.
    pub tune_uses: &'static str,
    /// The instrument `tune` would use by default.
    pub tune_instrument: &'static str,
    /// Every span found.
    pub windows: Vec<FoundReport>,
    /// Every span refused.
    pub rejected: Vec<RejectedReport>,
    /// `--window` arguments that pin what `tune` would use.
    pub pin: Vec<String>,
    /// Warnings.
    pub warnings: Vec<crate::Warning>,
    /// The yaw excitation windows (`yaw_exc != 0`, the rules of METHOD §4, flying samples only),
    /// which `tune` uses for the yaw loop; absent when there are none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub yaw: Vec<YawWindowReport>,
}

/// A yaw excitation window.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct YawWindowReport {
    /// Start, s (the log's clock).
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// First sample.
    pub first: usize,
    /// Last sample.
    pub last: usize,
    /// Samples.
    pub samples: usize,
    /// Peak |yaw_exc|, normalised moment.
    pub amplitude: f64,
}

/// The yaw windows of `s`, as `tune` finds them.
fn yaw_windows(s: &Signals) -> Vec<YawWindowReport> {
    if !s.has_yaw() {
        return Vec::new();
    }
    let exc = s.get(crate::signals::Channel::YawExc);
    let found = crate::window::excitation::find_yaw(s);
    let w = crate::window::select::clip_to_flight(s, found, "excitation", &mut Vec::new());
    let t = |k: usize| s.time_s.get(k).copied().unwrap_or(f64::NAN);
    w.iter()
        .map(|w| YawWindowReport {
            start_s: t(w.first),
            end_s: t(w.last),
            first: w.first,
            last: w.last,
            samples: w.samples(),
            amplitude: exc[w.first..=w.last]
                .iter()
                .fold(0.0, |m, v| m.max(v.abs())),
        })
        .collect()
}

impl WindowsReport {
    /// The report of a survey of record `s`, with `extra` warnings (from reading).
    pub fn new(sv: &Survey, s: &Signals, extra: &[crate::Warning]) -> WindowsReport {
        let t = |k: usize| s.time_s.get(k).copied().unwrap_or(f64::NAN);
        let windows = sv
            .found
            .iter()
            .map(|f| FoundReport {
                axis: f.axis,
                rule: f.rule,
                source: f.source.clone(),
                start_s: t(f.first),
                end_s: t(f.last),
                first: f.first,
                last: f.last,
                samples: f.last + 1 - f.first.min(f.last),
                amplitude: f.amplitude,
                amplitude_unit: f.amplitude_unit,
                period_s: f.period_s,
                trim: f.trim,
                confidence: f.confidence,
                instrument: f.instrument,
                used_by: f.used_by,
                pin: format!("--window {}", pin_arg(s, f.axis, f.first, f.last)),
            })
            .collect();
        let pin = sv
            .selection
            .windows
            .iter()
            .map(|w| format!("--window {}", pin_arg(s, w.axis, w.first, w.last)))
            .collect();
        let mut warnings = extra.to_vec();
        warnings.extend(sv.selection.warnings.iter().cloned());
        warnings.extend(sv.selection.instrument_warning.iter().cloned());
        WindowsReport {
            ts: s.ts,
            start_s: s.time_s.first().copied().unwrap_or(f64::NAN),
            end_s: s.time_s.last().copied().unwrap_or(f64::NAN),
            tune_uses: sv.selection.origin.name(),
            tune_instrument: sv.selection.instrument.name(),
            windows,
            rejected: sv
                .rejected
                .iter()
                .map(|r| RejectedReport::new(r, s))
                .collect(),
            pin,
            warnings,
            yaw: yaw_windows(s),
        }
    }
}

/// Renders a windows report: `json` true for JSON, else the terminal table.
///
/// # Errors
/// [`RenderError`] when serialisation fails (it does not for finite reports).
pub fn render_windows(r: &WindowsReport, json: bool) -> Result<String, RenderError> {
    if json {
        return Ok(serde_json::to_string_pretty(r)? + "\n");
    }
    let mut s = String::new();
    let uses = if r.tune_uses == "none" {
        "tune finds no window to use".to_string()
    } else {
        format!(
            "tune would use the {} windows with instrument {}",
            r.tune_uses, r.tune_instrument
        )
    };
    let _ = writeln!(
        s,
        "vrft windows: {:.3}–{:.3} s at Ts = {} s; {uses}",
        r.start_s, r.end_s, r.ts
    );
    let _ = writeln!(
        s,
        "  axis   rule        start (s)    end (s)  samples       amplitude  period (s)  conf  used   pin"
    );
    for w in &r.windows {
        let amp = match (w.amplitude, w.amplitude_unit) {
            (Some(a), "rad") => format!("{:.2}°", a.to_degrees()),
            (Some(a), _) => format!("{a:.3}"),
            (None, _) => "-".into(),
        };
        let _ = writeln!(
            s,
            "  {:<6} {:<10} {:>10.3} {:>10.3} {:>8} {:>15} {:>11} {:>5} {:<6} {}",
            Axis::label(w.axis),
            w.rule,
            w.start_s,
            w.end_s,
            w.samples,
            amp,
            w.period_s.map_or("-".into(), |p| format!("{p:.3}")),
            w.confidence.map_or("-".into(), |c| format!("{c:.2}")),
            w.used_by.unwrap_or("-"),
            w.pin
        );
    }
    if r.windows.is_empty() {
        let _ = writeln!(s, "  (nothing found)");
    }
    for w in &r.yaw {
        let _ = writeln!(
            s,
            "  {:<6} {:<10} {:>10.3} {:>10.3} {:>8} {:>15} {:>11} {:>5} {:<6} -",
            "yaw",
            "excitation",
            w.start_s,
            w.end_s,
            w.samples,
            format!("{:.3}", w.amplitude),
            "-",
            "-",
            "tune"
        );
    }
    if !r.rejected.is_empty() {
        let _ = writeln!(s, "  refused:");
        for x in &r.rejected {
            let _ = writeln!(s, "{}", x.line(10));
        }
    }
    if !r.pin.is_empty() {
        let _ = writeln!(s, "  to pin what tune uses: {}", r.pin.join(" "));
    }
    Ok(s)
}
