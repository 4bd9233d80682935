//! What a log holds, the document `vrft inspect` prints and `vrft.inspect` returns (format,
//! vehicle and flight state, span, streams with counts and rates, the canonical channels found
//! with their real sources and rates, parameters, markers, warnings): [`inspect`], rendered as
//! JSON by serde or as a table by [`table`].
//!
//! The span is the data's: streams stamped 0 and streams far outside the span of the signals
//! vrft reads (GPS time of week, Unix time, a clock the vehicle does not run on) are left out
//! and named in a warning. Each stream has one rate: for a stream that feeds a canonical channel
//! the rule `tune` applies (1 / median interval), for the others count / span. The rate warnings
//! are `tune`'s own ([`crate::pipeline::rate_refusals`]).

use std::fmt::Write as _;

use anyhow::Context;
use serde::Serialize;
use std::path::Path;

use crate::log::mavlink_map::RateNeeds;
use crate::log::{self, Autopilot, Format, LogData, Marker, ReadOptions, StreamInfo};
use crate::signals::flight::{clip, FlightState, TimeSpan};
use crate::signals::{Axis, Channel, RawSignals, Series};

/// A canonical channel as the log holds it.
#[derive(Clone, Debug, Serialize)]
pub struct ChannelInfo {
    /// The channel's name (docs/formats.md).
    pub name: &'static str,
    /// The message field it comes from; None when the log lacks it.
    pub source: Option<String>,
    /// Samples read.
    pub samples: usize,
    /// 1 / median interval, the rule `tune` applies.
    pub rate_hz: Option<f64>,
    /// First and last stamp, without stamps apart from the rest.
    pub first_s: Option<f64>,
    /// See `first_s`.
    pub last_s: Option<f64>,
}

/// A message stream or topic of the log.
#[derive(Clone, Debug, Serialize)]
pub struct MessageInfo {
    /// Message name or topic.
    pub name: String,
    /// Messages read.
    pub count: u64,
    /// The stream's one rate (see `rate_rule`).
    pub rate_hz: Option<f64>,
    /// `median` (1 / median interval, tune's rule) or `mean` (count / span).
    pub rate_rule: Option<&'static str>,
    /// First stamp, s.
    pub first_s: Option<f64>,
    /// Last stamp, s.
    pub last_s: Option<f64>,
    /// True when the stream's times are left out of the span (see the warnings).
    pub outside_span: bool,
    /// The message's schema, where the format names one.
    pub schema: Option<String>,
}

/// The flight state as `inspect` shows it: spans clipped to the log's span.
#[derive(Clone, Debug, Serialize)]
pub struct FlightInfo {
    /// The vehicle type.
    pub vehicle: &'static str,
    /// Where the vehicle type was read.
    pub vehicle_source: Option<String>,
    /// None: the log does not record it.
    pub armed: Option<Vec<TimeSpan>>,
    /// None: the log does not record it.
    pub airborne: Option<Vec<TimeSpan>>,
    /// None: the log does not record it.
    pub multicopter: Option<Vec<TimeSpan>>,
    /// Where vrft takes windows from: armed ∩ airborne ∩ multicopter (None: throughout).
    pub flying: Option<Vec<TimeSpan>>,
    /// The messages the state was read from.
    pub sources: Vec<String>,
}

/// The inspect document (docs/report-schema.md).
#[derive(Clone, Debug, Serialize)]
pub struct Inspection {
    /// The log as given.
    pub file: String,
    /// Its format.
    pub format: Format,
    /// The autopilot that wrote it.
    pub autopilot: Autopilot,
    /// The data's span, s (vehicle clock).
    pub start_s: Option<f64>,
    /// See `start_s`.
    pub end_s: Option<f64>,
    /// Vehicle and flight state.
    pub flight: FlightInfo,
    /// The streams.
    pub messages: Vec<MessageInfo>,
    /// The canonical channels.
    pub signals: Vec<ChannelInfo>,
    /// The controller the parameters describe.
    pub controller: Option<log::LoggedController>,
    /// Parameters in the log.
    pub parameters: usize,
    /// Excitation markers.
    pub markers: Vec<Marker>,
    /// The warnings.
    pub warnings: Vec<crate::Warning>,
}

/// 1 / median interval: the rate rule `tune` applies to a channel.
fn median_rate(median: Option<f64>) -> Option<f64> {
    median.filter(|d| *d > 0.0).map(|d| 1.0 / d)
}

/// Per channel (in [`Channel::ALL`] order): its median interval and its [`robust_span`],
/// computed once.
type Spans = Vec<(Option<f64>, Option<(f64, f64, usize)>)>;

fn spans(raw: &RawSignals) -> Spans {
    let series: Vec<Option<&Series>> = Channel::ALL.iter().map(|&c| raw.get(c)).collect();
    // the channels of one message share its stamps: each distinct stamp vector is measured
    // once, the distinct ones side by side on the machine's cores
    let mut distinct: Vec<&Series> = Vec::new();
    let slot: Vec<Option<usize>> = series
        .iter()
        .map(|s| {
            let s = (*s)?;
            let at = distinct
                .iter()
                .position(|d| d.t.same(&s.t) || crate::signals::same_bits(&d.t, &s.t));
            Some(at.unwrap_or_else(|| {
                distinct.push(s);
                distinct.len() - 1
            }))
        })
        .collect();
    let measured = crate::parallel::map(&distinct, |s| {
        let m = s.median_interval();
        (m, robust_span(s, m))
    });
    slot.iter()
        .map(|k| k.map_or((None, None), |k| measured[k]))
        .collect()
}

/// The span of a series without the few samples at either end that lie apart from the rest (a
/// gap over 1 s and over 100 median intervals): stamps from another clock. Returns the span and
/// the samples left out.
fn robust_span(s: &Series, median: Option<f64>) -> Option<(f64, f64, usize)> {
    let (n, m) = (s.len(), median.unwrap_or(0.0));
    if n == 0 {
        return None;
    }
    let gap = (100.0 * m).max(1.0);
    let most = n / 100 + 1;
    let mut a = 0;
    while a + 1 < n && a < most && s.t[a + 1] - s.t[a] > gap {
        a += 1;
    }
    let mut b = n - 1;
    while b > a && n - 1 - b < most && s.t[b] - s.t[b - 1] > gap {
        b -= 1;
    }
    Some((s.t[a], s.t[b], a + (n - 1 - b)))
}

fn channels(data: &LogData, format: Format, spans: &Spans) -> Vec<ChannelInfo> {
    Channel::ALL
        .iter()
        .zip(spans)
        .filter(|(c, _)| !c.is_yaw() || data.raw.get(**c).is_some())
        .map(|(&c, &(median, span))| {
            let s = data.raw.get(c);
            ChannelInfo {
                name: c.name(),
                source: s.and(
                    data.sources[c.index()].clone().or_else(|| {
                        log::default_source(data.autopilot, format, c).map(String::from)
                    }),
                ),
                samples: s.map_or(0, Series::len),
                rate_hz: s.and(median_rate(median)),
                first_s: span.map(|r| r.0),
                last_s: span.map(|r| r.1),
            }
        })
        .collect()
}

/// The channels with stamps apart from the rest, for the warning.
fn stray_stamps(spans: &Spans) -> Vec<String> {
    Channel::ALL
        .iter()
        .zip(spans)
        .filter_map(|(&c, &(_, span))| {
            let (_, _, k) = span?;
            (k > 0).then(|| {
                format!(
                    "{} ({k} sample{} stamped apart from the rest)",
                    c.name(),
                    if k == 1 { "" } else { "s" }
                )
            })
        })
        .collect()
}

/// Why a stream's times are left out of the span, given the span of the signals (or of the
/// largest stream).
fn outside(st: &StreamInfo, reference: Option<(f64, f64)>) -> Option<&'static str> {
    let (a, b) = (st.first_s?, st.last_s?);
    if a == 0.0 && b == 0.0 {
        return Some("stamped 0");
    }
    let (r0, r1) = reference?;
    let slack = (0.25 * (r1 - r0)).max(5.0);
    (a < r0 - slack || b > r1 + slack).then_some("outside the vehicle clock of the data")
}

/// Streams left out of the span: (name, why).
type LeftOut = Vec<(String, &'static str)>;

/// The data span and the streams left out of it.
fn data_span(data: &LogData, chans: &[ChannelInfo]) -> (Option<(f64, f64)>, LeftOut) {
    let fold = |it: &mut dyn Iterator<Item = (f64, f64)>| {
        it.fold(None, |acc: Option<(f64, f64)>, (a, b)| {
            Some(acc.map_or((a, b), |(x, y)| (x.min(a), y.max(b))))
        })
    };
    let from_chans = fold(&mut chans.iter().filter_map(|c| Some((c.first_s?, c.last_s?))));
    let reference = from_chans.or_else(|| {
        data.streams
            .iter()
            .filter(|s| outside(s, None).is_none())
            .max_by_key(|s| s.count)
            .and_then(|s| Some((s.first_s?, s.last_s?)))
    });
    let mut left_out = Vec::new();
    let mut kept = Vec::new();
    for st in &data.streams {
        match outside(st, reference) {
            Some(why) => left_out.push((st.name.clone(), why)),
            None => kept.extend(st.first_s.zip(st.last_s)),
        }
    }
    let span = fold(&mut kept.into_iter().chain(from_chans));
    (span, left_out)
}

/// Each stream's one rate: the channel's (tune's rule) where the stream feeds one, else the
/// mean; none for a stream whose messages all share (about) one instant.
fn stream_rate(st: &StreamInfo, chans: &[ChannelInfo]) -> (Option<f64>, Option<&'static str>) {
    let fed = chans.iter().find(|c| {
        c.source
            .as_deref()
            .and_then(|s| s.split('.').next())
            .is_some_and(|m| m == st.name)
    });
    if let Some(r) = fed.and_then(|c| c.rate_hz) {
        return (Some(r), Some("median"));
    }
    match (st.first_s, st.last_s) {
        (Some(a), Some(b)) if b - a >= 1e-3 => (st.rate_hz(), Some("mean")),
        _ => (None, None),
    }
}

fn flight_info(f: &FlightState, span: Option<(f64, f64)>) -> FlightInfo {
    let (t0, t1) = span.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    let c = |l: &Option<Vec<TimeSpan>>| l.as_ref().map(|v| clip(v, t0, t1));
    FlightInfo {
        vehicle: f.vehicle.name(),
        vehicle_source: f.vehicle_source.clone(),
        armed: c(&f.armed),
        airborne: c(&f.airborne),
        multicopter: c(&f.multicopter),
        flying: c(&f.flying()),
        sources: f.sources.clone(),
    }
}

fn read(path: &Path, opts: &ReadOptions) -> anyhow::Result<(Format, LogData)> {
    let head = log::read_head(path)?;
    let format = log::detect(path, &head).with_context(|| {
        format!(
            "cannot tell the format of `{}` from its first bytes or its extension; vrft reads .csv, .tlog, .ulg, .bin and .mcap",
            path.display()
        )
    })?;
    if format != Format::Csv {
        return Ok((format, log::read(path, format, opts)?));
    }
    let mut rec = crate::signals::csv::read_path(path)?;
    let mut raw = RawSignals::default();
    let present: Vec<Channel> = rec.signals.channels().collect();
    let t = crate::signals::Stamps::from(std::mem::take(&mut rec.signals.time_s));
    for c in present {
        let s = raw.series_mut(c);
        s.t = t.clone();
        // the record is not used again: its columns are moved, not copied
        s.y = std::mem::take(&mut rec.signals.data[c.index()]);
    }
    Ok((
        format,
        LogData {
            raw,
            warnings: rec.warnings,
            ..LogData::default()
        },
    ))
}

/// Reads a log and describes what it holds: the document `vrft inspect --format json` prints.
///
/// # Errors
/// The log cannot be read (the message names the file, and the byte offset of a corrupt one).
pub fn inspect(path: &Path, opts: &ReadOptions) -> anyhow::Result<Inspection> {
    let (format, mut data) = read(path, opts)?;
    // the grid's rule: stamps out of their stream's rhythm are dropped and reported
    let dropped = crate::signals::timebase::clean_in_place(&mut data.raw);
    data.warnings
        .extend(dropped.into_iter().map(crate::Warning::DroppedStamps));
    let spans = spans(&data.raw);
    let chans = channels(&data, format, &spans);
    let (span, left_out) = data_span(&data, &chans);
    let mut warnings = data.warnings.clone();
    let stray = stray_stamps(&spans);
    if !left_out.is_empty() || !stray.is_empty() {
        let mut list: Vec<String> = left_out
            .iter()
            .map(|(n, why)| format!("{n} ({why})"))
            .collect();
        list.extend(stray);
        warnings.push(crate::Warning::SpanLeftOut {
            list: list.join(", "),
        });
    }
    if format != Format::Csv {
        warnings.extend(readiness(path, &data, format));
    }
    let out_names: Vec<&str> = left_out.iter().map(|(n, _)| n.as_str()).collect();
    Ok(Inspection {
        file: path.display().to_string(),
        format,
        autopilot: data.autopilot,
        start_s: span.map(|s| s.0),
        end_s: span.map(|s| s.1),
        flight: flight_info(&data.raw.flight, span),
        messages: data
            .streams
            .iter()
            .map(|st| {
                let (rate_hz, rate_rule) = stream_rate(st, &chans);
                MessageInfo {
                    name: st.name.clone(),
                    count: st.count,
                    rate_hz,
                    rate_rule,
                    first_s: st.first_s,
                    last_s: st.last_s,
                    outside_span: out_names.contains(&st.name.as_str()),
                    schema: st.schema.clone(),
                }
            })
            .collect(),
        signals: chans,
        controller: log::logged_controller(data.autopilot, &data.params),
        parameters: data.params.len(),
        markers: data.markers,
        warnings,
    })
}

/// What `tune` would say of a log's streams and flight state: its rate warnings and its
/// flight-state notes or refusal.
fn readiness(path: &Path, data: &LogData, format: Format) -> Vec<crate::Warning> {
    let mut warnings = Vec::new();
    // the tlog reader reports the same rule itself, with the fields it read
    if format != Format::Tlog {
        let (inner, outer) = crate::pipeline::rate_refusals(data, format, RateNeeds::default());
        warnings.extend(
            inner
                .into_iter()
                .chain(outer)
                .map(|detail| crate::Warning::SlowStreams { detail }),
        );
    }
    match crate::pipeline::check_flight(path, &data.raw.flight) {
        Ok(notes) => warnings.extend(
            notes
                .into_iter()
                .map(|detail| crate::Warning::FlightNote { detail }),
        ),
        Err(e) => warnings.push(crate::Warning::WillRefuse {
            commands: "tune, eval and windows",
            why: format!("{e:#}"),
        }),
    }
    warnings
}

fn spans_text(l: &Option<Vec<TimeSpan>>) -> String {
    match l {
        None => "not recorded".into(),
        Some(v) if v.is_empty() => "never".into(),
        Some(v) => v
            .iter()
            .map(|s| format!("{:.3} – {:.3} s", s.start_s, s.end_s))
            .collect::<Vec<_>>()
            .join(", "),
    }
}

fn flight_table(s: &mut String, f: &FlightInfo) {
    let src = f
        .vehicle_source
        .as_deref()
        .map_or(String::new(), |v| format!(" ({v})"));
    let _ = writeln!(s, "  vehicle {}{src}", f.vehicle);
    let _ = writeln!(s, "  armed       {}", spans_text(&f.armed));
    let _ = writeln!(s, "  airborne    {}", spans_text(&f.airborne));
    if f.multicopter.is_some() {
        let _ = writeln!(s, "  multicopter {}", spans_text(&f.multicopter));
    }
    let flying = match &f.flying {
        None => "throughout (the log records no arming or landing state)".to_string(),
        Some(_) => spans_text(&f.flying),
    };
    let _ = writeln!(
        s,
        "  flying      {flying}  (windows and doublets come only from here)"
    );
}

/// The inspection as the table `vrft inspect` prints.
pub fn table(i: &Inspection) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} log, autopilot {:?}",
        i.file,
        i.format.name(),
        i.autopilot
    );
    if let (Some(a), Some(b)) = (i.start_s, i.end_s) {
        let _ = writeln!(
            s,
            "  time span {a:.3} – {b:.3} s ({:.3} s, vehicle clock)",
            b - a
        );
    }
    flight_table(&mut s, &i.flight);
    let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    if !i.messages.is_empty() {
        let _ = writeln!(
            s,
            "\n  {:<40} {:>9} {:>10} {:>12} {:>12}",
            "message / topic", "count", "rate (Hz)", "first (s)", "last (s)"
        );
        for st in &i.messages {
            let rate = match (st.rate_hz, st.rate_rule) {
                (Some(r), Some("median")) => format!("{r:.1}*"),
                (Some(r), _) => format!("{r:.1}"),
                _ => "-".into(),
            };
            let _ = writeln!(
                s,
                "  {:<40} {:>9} {:>10} {:>12} {:>12}{}",
                st.name,
                st.count,
                rate,
                f(st.first_s),
                f(st.last_s),
                if st.outside_span {
                    "  (left out of the span)"
                } else {
                    ""
                }
            );
        }
        let _ = writeln!(
            s,
            "  * 1 / median interval, the rule tune applies; the others count / span"
        );
    }
    let _ = writeln!(
        s,
        "\n  {:<16} {:>9} {:>10}  source",
        "signal", "samples", "rate (Hz)"
    );
    for c in &i.signals {
        let _ = writeln!(
            s,
            "  {:<16} {:>9} {:>10}  {}",
            c.name,
            c.samples,
            c.rate_hz.map_or("-".into(), |r| format!("{r:.1}")),
            c.source.as_deref().unwrap_or("-")
        );
    }
    if !i.markers.is_empty() {
        let _ = writeln!(s, "\n  excitation markers:");
        for m in &i.markers {
            let _ = writeln!(
                s,
                "    {:<6} {:.3} – {:.3} s  ({})",
                Axis::label(m.axis),
                m.start_s,
                m.end_s,
                m.source
            );
        }
    }
    if let Some(c) = &i.controller {
        let _ = writeln!(s, "\n  controller in the log ({:?}):", c.autopilot);
        for (k, v) in &c.params {
            let _ = writeln!(s, "    {k:<18} {v}");
        }
    }
    if i.parameters > 0 {
        let _ = writeln!(s, "\n  {} parameters in all", i.parameters);
    }
    s
}
