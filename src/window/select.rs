//! Which windows a tuning uses, in one place for `tune`, `windows` and `report`: the user's
//! `--window` spans first, then the logged excitation (METHOD §4), then the log's markers, then
//! the broadband spans of the moment command ([`super::broadband`]); with the instrument that is
//! valid on them (METHOD §6) and the warnings the user must see.

use super::broadband::{self, BroadbandOptions, Span};
use super::detect::Rejected;
use super::{excitation, parse_manual, Window, WindowError};
use crate::log::Marker;
use crate::signals::{Axis, Signals};
use crate::warning::Warning;

/// Which rule gave the windows of a [`Selection`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Origin {
    /// The user's `--window` spans.
    Manual,
    /// The logged excitation (`*_exc != 0`, METHOD §4).
    Excitation,
    /// The log's own markers (ArduPilot SystemID, PX4 autotune).
    Marker,
    /// Broadband spans of the moment command (no excitation logged, no markers).
    Broadband,
    /// Nothing found.
    None,
}

impl Origin {
    /// The rule's name as `vrft windows` prints it.
    pub fn name(self) -> &'static str {
        match self {
            Origin::Manual => "manual",
            Origin::Excitation => "excitation",
            Origin::Marker => "marker",
            Origin::Broadband => "broadband",
            Origin::None => "none",
        }
    }
}

/// The instrument the selection calls for (METHOD §6), by its CLI name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum InstrumentAdvice {
    /// The logged excitation (the consistent default).
    Excitation,
    /// The angle set-point (external, so uncorrelated with the noise): valid when it excites.
    Setpoint,
    /// The plant input, the paper's choice: biased on closed-loop data.
    Input,
}

impl InstrumentAdvice {
    /// `excitation`, `setpoint` or `input`.
    pub fn name(self) -> &'static str {
        match self {
            InstrumentAdvice::Excitation => "excitation",
            InstrumentAdvice::Setpoint => "setpoint",
            InstrumentAdvice::Input => "input",
        }
    }
}

/// What [`select`] decided.
#[derive(Clone, Debug, PartialEq)]
pub struct Selection {
    /// The windows to tune on (each with its axis, or none for both).
    pub windows: Vec<Window>,
    /// The rule that gave them.
    pub origin: Origin,
    /// Every broadband span found (used or not), for `vrft windows` and the report.
    pub broadband: Vec<Span>,
    /// Spans seen and refused.
    pub rejected: Vec<Rejected>,
    /// The instrument valid on these windows.
    pub instrument: InstrumentAdvice,
    /// METHOD §6's warning when the advice is the plant input (shown when the user did not
    /// choose the instrument).
    pub instrument_warning: Option<Warning>,
    /// What the user must be told about the windows.
    pub warnings: Vec<Warning>,
}

/// Windows from the log's markers (on the record's samples; markers outside it are dropped).
pub fn from_markers(s: &Signals, markers: &[Marker]) -> Vec<Window> {
    markers
        .iter()
        .filter_map(|m| {
            let first = s.index_at_or_after(m.start_s);
            let end = s.time_s.partition_point(|&t| t <= m.end_s);
            (end > first).then(|| Window {
                axis: m.axis,
                first,
                last: end - 1,
                source: m.source.clone(),
            })
        })
        .collect()
}

/// The parts of `windows` where the vehicle flew (METHOD §15); the parts where it did not go to
/// `rejected` with why.
pub fn clip_to_flight(
    s: &Signals,
    windows: Vec<Window>,
    rule: &'static str,
    rejected: &mut Vec<Rejected>,
) -> Vec<Window> {
    let mut out = Vec::new();
    for w in windows {
        let runs = super::flying_runs(s, w.first, w.last);
        rejected.extend(runs.refusals(s, w.axis, rule));
        out.extend(runs.flying.into_iter().map(|(first, last)| Window {
            first,
            last,
            ..w.clone()
        }));
    }
    out
}

/// True when the set-point is exciting over every window (METHOD §6: then it is a valid
/// instrument): per window axis (both for a window without one), the high-passed set-point's
/// RMS over the window above the broadband rule's threshold.
fn setpoint_excites(s: &Signals, windows: &[Window]) -> bool {
    let opts = BroadbandOptions::default();
    !windows.is_empty()
        && windows.iter().all(|w| {
            Axis::BOTH
                .iter()
                .filter(|&&a| w.axis.is_none_or(|x| x == a))
                .all(|&a| broadband::setpoint_exciting(s, a, w.first, w.last, &opts))
        })
}

/// True when either axis's `*_exc` is non-zero somewhere.
pub fn excitation_logged(s: &Signals) -> bool {
    Axis::BOTH
        .iter()
        .any(|a| s.get(a.exc()).iter().any(|v| *v != 0.0))
}

/// Chooses the windows: `manual` (`--window [AXIS:]START:END`) if given, else the logged
/// excitation, else the markers, else the broadband spans. Without a logged excitation the
/// instrument is the set-point when it excites every chosen broadband span, otherwise the plant
/// input with METHOD §6's warning.
///
/// # Errors
/// [`WindowError`] when a manual span is malformed or holds no sample.
pub fn select(
    s: &Signals,
    markers: &[Marker],
    manual: &[String],
) -> Result<Selection, WindowError> {
    select_with(s, markers, manual, true)
}

/// True when some axis is served by none of `windows`.
fn leaves_an_axis(windows: &[Window]) -> bool {
    Axis::BOTH
        .into_iter()
        .any(|a| !windows.iter().any(|w| w.serves(a)))
}

/// [`select`] with the broadband search always (`survey`, what `vrft windows` lists) or, for a
/// tuning, only where its spans or refusals are read: no `--window` spans and no logged
/// excitation, or windows that leave an axis unserved (whose refusal [`missing_axis`] names) or
/// none at all. Without the search the windows, origin, instrument and warnings are the same;
/// [`Selection::broadband`] is then empty and [`Selection::rejected`] holds only the spans
/// refused for not flying.
///
/// # Errors
/// As [`select`].
pub fn select_with(
    s: &Signals,
    markers: &[Marker],
    manual: &[String],
    survey: bool,
) -> Result<Selection, WindowError> {
    let logged = excitation_logged(s);
    let mut clipped = Vec::new();
    let early = if !manual.is_empty() {
        let w = manual
            .iter()
            .map(|t| parse_manual(t, s))
            .collect::<Result<Vec<_>, _>>()?;
        Some((w, Origin::Manual))
    } else if logged {
        let w = clip_to_flight(s, excitation::find(s), "excitation", &mut clipped);
        Some((w, Origin::Excitation))
    } else {
        None
    };
    let searched = survey || early.as_ref().is_none_or(|(w, _)| leaves_an_axis(w));
    let (broadband, mut rejected) = if searched {
        broadband::find(s, &BroadbandOptions::default())
    } else {
        (Vec::new(), Vec::new())
    };
    rejected.extend(clipped);
    let (windows, origin) = if let Some(early) = early {
        early
    } else {
        let m = clip_to_flight(s, from_markers(s, markers), "marker", &mut rejected);
        if !m.is_empty() {
            (m, Origin::Marker)
        } else if !broadband.is_empty() {
            let w = broadband
                .iter()
                .map(|b| Window {
                    axis: Some(b.axis),
                    first: b.first,
                    last: b.last,
                    source: "broadband".into(),
                })
                .collect();
            (w, Origin::Broadband)
        } else {
            (Vec::new(), Origin::None)
        }
    };
    let mut warnings = Vec::new();
    let mut instrument_warning = None;
    let instrument = if logged {
        InstrumentAdvice::Excitation
    } else if matches!(origin, Origin::Broadband | Origin::Manual) && setpoint_excites(s, &windows)
    {
        // one rule for found and pinned spans, so that a pin reproduces the tune
        InstrumentAdvice::Setpoint
    } else {
        if origin != Origin::None {
            instrument_warning = Some(Warning::InstrumentFromInput);
        }
        InstrumentAdvice::Input
    };
    if origin == Origin::Broadband {
        let spans = broadband
            .iter()
            .map(|b| {
                format!(
                    "{}:{:.3}:{:.3}",
                    b.axis.name(),
                    s.time_s.get(b.first).copied().unwrap_or(0.0),
                    s.time_s.get(b.last).copied().unwrap_or(0.0)
                )
            })
            .collect();
        warnings.push(Warning::BroadbandSpans { spans });
    }
    Ok(Selection {
        windows,
        origin,
        broadband,
        rejected,
        instrument,
        instrument_warning,
        warnings,
    })
}

/// Why the selection cannot support a tuning: an axis no window serves. SISO tunes each axis
/// from its own windows and MIMO fits the full 2x2 coupling, so both need both axes excited.
/// None when every axis has a window (or when there is no window at all, which the caller
/// reports on its own).
pub fn missing_axis(s: &Signals, sel: &Selection) -> Option<String> {
    if sel.windows.is_empty() {
        return None;
    }
    let missing = Axis::BOTH
        .into_iter()
        .find(|&a| !sel.windows.iter().any(|w| w.serves(a)))?;
    let have: Vec<String> = sel
        .windows
        .iter()
        .map(|w| pin_arg(s, w.axis, w.first, w.last))
        .collect();
    let refused = sel
        .rejected
        .iter()
        .find(|r| r.axis == Some(missing))
        .map_or(String::new(), |r| format!(" (refused: {})", r.why));
    Some(format!(
        "only {} was excited ({} window{}: {}); {} has none{refused}. SISO tunes each axis from its own windows and MIMO fits the full 2x2 coupling, so both need both axes excited: fly a {} excitation too (a window of at least {} s), or pin a {} span with --window {}:START:END",
        missing.other().name(),
        sel.origin.name(),
        if have.len() == 1 { "" } else { "s" },
        have.join(", "),
        missing.name(),
        missing.name(),
        BroadbandOptions::default().min_span_s,
        missing.name(),
        missing.name(),
    ))
}

/// One span `vrft windows` lists.
#[derive(Clone, Debug, PartialEq)]
pub struct Found {
    /// Axis; None serves both (a marker or manual span without one).
    pub axis: Option<Axis>,
    /// The rule that found it: `excitation`, `marker`, `broadband`, `manual`, `doublet`,
    /// `pulse` or `3211`.
    pub rule: &'static str,
    /// Where it came from (the marker's source, `*_exc`, the set-point, the command).
    pub source: String,
    /// First sample (inclusive).
    pub first: usize,
    /// Last sample (inclusive).
    pub last: usize,
    /// Amplitude: rad for set-point manoeuvres, normalised moment (peak |exc|, or the RMS of the
    /// high-passed command for broadband spans) for excitation.
    pub amplitude: Option<f64>,
    /// Unit of `amplitude`.
    pub amplitude_unit: &'static str,
    /// Duration of a manoeuvre (doublet period, pulse width, 3-2-1-1 total), s.
    pub period_s: Option<f64>,
    /// The detector's confidence of a manoeuvre, in [0, 1].
    pub confidence: Option<f64>,
    /// The set-point trim of a manoeuvre, rad.
    pub trim: Option<f64>,
    /// The instrument valid on a broadband span (`setpoint` or `input`).
    pub instrument: Option<&'static str>,
    /// Which command uses it by default: `tune`, `eval`, or None (found, not used).
    pub used_by: Option<&'static str>,
}

/// Everything found in a record: the windows, the manoeuvres, the refusals, and what `tune`
/// would choose.
#[derive(Clone, Debug, PartialEq)]
pub struct Survey {
    /// Every span, tune's candidates first (excitation, markers, broadband), then the
    /// manoeuvres, each group roll first and in time order.
    pub found: Vec<Found>,
    /// Every span refused (broadband and manoeuvre detectors), with why.
    pub rejected: Vec<Rejected>,
    /// What `tune` without `--window` would use.
    pub selection: Selection,
}

/// Surveys a record for `vrft windows` and the report: every excitation window, marker span,
/// broadband span and manoeuvre, and every refusal.
pub fn survey(s: &Signals, markers: &[Marker]) -> Survey {
    // no manual spans: select cannot fail
    let selection = select(s, markers, &[]).unwrap_or_else(|_| Selection {
        windows: Vec::new(),
        origin: Origin::None,
        broadband: Vec::new(),
        rejected: Vec::new(),
        instrument: InstrumentAdvice::Input,
        instrument_warning: None,
        warnings: Vec::new(),
    });
    let used = |o: Origin| (selection.origin == o).then_some("tune");
    let mut grounded = Vec::new();
    let exc_windows = clip_to_flight(s, excitation::find(s), "excitation", &mut grounded);
    let marker_windows = clip_to_flight(s, from_markers(s, markers), "marker", &mut grounded);
    let mut found: Vec<Found> = exc_windows
        .iter()
        .map(|w| excitation_found(s, w, used(Origin::Excitation)))
        .collect();
    found.extend(
        marker_windows
            .iter()
            .map(|w| marker_found(w, used(Origin::Marker))),
    );
    found.extend(
        selection
            .broadband
            .iter()
            .map(|b| broadband_found(b, used(Origin::Broadband))),
    );
    let det = super::detect::detect(s, &super::detect::DetectOptions::default());
    found.extend(det.manoeuvres.iter().map(manoeuvre_found));
    let mut rejected = selection.rejected.clone();
    for r in grounded {
        if !rejected.contains(&r) {
            rejected.push(r);
        }
    }
    rejected.extend(det.rejected);
    Survey {
        found,
        rejected,
        selection,
    }
}

/// An excitation window, with the peak of its excitation.
fn excitation_found(s: &Signals, w: &Window, used_by: Option<&'static str>) -> Found {
    let peak = w.axis.map(|a| {
        s.get(a.exc())
            .get(w.first..=w.last)
            .unwrap_or(&[])
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()))
    });
    Found {
        axis: w.axis,
        rule: "excitation",
        source: w
            .axis
            .map_or("*_exc".into(), |a| a.exc().name().to_string()),
        first: w.first,
        last: w.last,
        amplitude: peak,
        amplitude_unit: "normalised moment",
        period_s: None,
        confidence: None,
        trim: None,
        instrument: Some("excitation"),
        used_by,
    }
}

/// A marker span.
fn marker_found(w: &Window, used_by: Option<&'static str>) -> Found {
    Found {
        axis: w.axis,
        rule: "marker",
        source: w.source.clone(),
        first: w.first,
        last: w.last,
        amplitude: None,
        amplitude_unit: "",
        period_s: None,
        confidence: None,
        trim: None,
        instrument: None,
        used_by,
    }
}

/// A broadband span, with its command's RMS.
fn broadband_found(b: &Span, used_by: Option<&'static str>) -> Found {
    Found {
        axis: Some(b.axis),
        rule: "broadband",
        source: b.axis.cmd().name().to_string(),
        first: b.first,
        last: b.last,
        amplitude: Some(b.rms),
        amplitude_unit: "normalised moment",
        period_s: None,
        confidence: None,
        trim: None,
        instrument: Some(b.instrument),
        used_by,
    }
}

/// A pilot's manoeuvre, scored for the evaluation.
fn manoeuvre_found(m: &super::detect::Manoeuvre) -> Found {
    Found {
        axis: Some(m.axis),
        rule: m.shape.name(),
        source: m.axis.angle_sp().name().to_string(),
        first: m.first,
        last: m.last,
        amplitude: Some(m.amplitude),
        amplitude_unit: "rad",
        period_s: Some(m.period_s),
        confidence: Some(m.confidence),
        trim: Some(m.trim),
        instrument: None,
        used_by: Some("eval"),
    }
}

/// The `--window` argument that pins samples `first..=last` of `s` for `axis` (None: both),
/// with the fewest decimals (3 to 9) that give back exactly those samples.
pub fn pin_arg(s: &Signals, axis: Option<Axis>, first: usize, last: usize) -> String {
    let (Some(&a), Some(&b)) = (s.time_s.get(first), s.time_s.get(last)) else {
        return String::new();
    };
    let prefix = axis.map_or(String::new(), |ax| format!("{}:", ax.name()));
    let mut text = String::new();
    for d in 3..=9 {
        text = format!("{prefix}{a:.d$}:{b:.d$}");
        if parse_manual(&text, s).is_ok_and(|w| w.first == first && w.last == last) {
            break;
        }
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::Channel;

    #[test]
    fn the_order_is_manual_excitation_markers_broadband() {
        let mut s = Signals::zeros(3000, 0.004, 100.0);
        let marker = Marker {
            axis: Some(Axis::Pitch),
            start_s: 102.0,
            end_s: 104.0,
            source: "test".into(),
        };
        let sel = select(&s, std::slice::from_ref(&marker), &[]).unwrap();
        assert_eq!(sel.origin, Origin::Marker);
        assert_eq!((sel.windows[0].first, sel.windows[0].last), (500, 1000));
        assert_eq!(sel.instrument, InstrumentAdvice::Input);
        assert!(sel.instrument_warning.is_some());
        s.get_mut(Channel::RollExc)[700] = 0.1;
        let sel = select(&s, std::slice::from_ref(&marker), &[]).unwrap();
        assert_eq!(sel.origin, Origin::Excitation);
        assert_eq!(sel.instrument, InstrumentAdvice::Excitation);
        let sel = select(&s, &[marker], &["roll:101:102".into()]).unwrap();
        assert_eq!(sel.origin, Origin::Manual);
        assert_eq!(sel.windows[0].axis, Some(Axis::Roll));
        assert!(select(&s, &[], &["nonsense".into()]).is_err());
        let none = select(&Signals::zeros(3000, 0.004, 0.0), &[], &[]).unwrap();
        assert_eq!(none.origin, Origin::None);
        assert!(none.windows.is_empty() && none.instrument_warning.is_none());
    }

    /// The tune's selection skips the broadband search only where nothing reads it: with both
    /// axes served by the logged excitation it agrees with [`select`] in all but the broadband
    /// spans; with an axis unserved it is [`select`]'s whole.
    #[test]
    fn the_tunes_selection_is_selects_where_it_is_read() {
        let n = 10_000;
        let mut s = Signals::zeros(n, 0.004, 0.0);
        for (k, c) in s.get_mut(Channel::PitchCmd).iter_mut().enumerate() {
            if (3000..6000).contains(&k) {
                *c = if (k / 14) % 3 == 0 { 0.15 } else { -0.15 };
            }
        }
        s.get_mut(Channel::RollExc)[700..1500].fill(0.1);
        let full = select(&s, &[], &[]).unwrap();
        assert_eq!(full.broadband.len(), 1, "{:?}", full.broadband);
        assert_eq!(select_with(&s, &[], &[], false).unwrap(), full);
        s.get_mut(Channel::PitchExc)[3000..6000].fill(0.1);
        let full = select(&s, &[], &[]).unwrap();
        let tune = select_with(&s, &[], &[], false).unwrap();
        assert_eq!(full.broadband.len(), 1);
        assert!(tune.broadband.is_empty());
        assert_eq!(
            Selection {
                broadband: Vec::new(),
                ..full
            },
            tune
        );
        let pins = ["roll:1:2".to_string(), "pitch:13:20".to_string()];
        let full = select(&s, &[], &pins).unwrap();
        assert_eq!(full.origin, Origin::Manual);
        assert_eq!(
            Selection {
                broadband: Vec::new(),
                ..full.clone()
            },
            select_with(&s, &[], &pins, false).unwrap()
        );
        assert_eq!(
            select_with(&s, &[], &pins[..1], false).unwrap(),
            select(&s, &[], &pins[..1]).unwrap()
        );
    }

    #[test]
    fn pins_round_trip() {
        let s = Signals::zeros(1000, 0.0025, 7.0);
        for (f, l) in [(0, 999), (3, 17), (401, 402)] {
            let p = pin_arg(&s, Some(Axis::Pitch), f, l);
            let w = parse_manual(&p, &s).unwrap();
            assert_eq!((w.first, w.last), (f, l), "{p}");
        }
        assert_eq!(pin_arg(&s, None, 0, 4), "7.000:7.010");
        assert_eq!(pin_arg(&s, None, 0, 2000), "");
    }
}
