//! `vrft inspect`: what a log holds (format, span, streams with counts and rates, the canonical
//! channels found with their rates, parameters, markers, warnings), as a table or JSON.

use std::fmt::Write as _;

use anyhow::Context;
use serde::Serialize;
use vrft::log::{self, Autopilot, Format, LogData, Marker};
use vrft::signals::{Channel, RawSignals, Series};

use super::output;
use crate::cli::{InspectArgs, OutputFormat};

#[derive(Serialize)]
struct ChannelInfo {
    name: &'static str,
    source: Option<String>,
    samples: usize,
    rate_hz: Option<f64>,
    first_s: Option<f64>,
    last_s: Option<f64>,
}

#[derive(Serialize)]
struct MessageInfo<'a> {
    name: &'a str,
    count: u64,
    rate_hz: Option<f64>,
    first_s: Option<f64>,
    last_s: Option<f64>,
    schema: &'a Option<String>,
}

#[derive(Serialize)]
struct Inspection<'a> {
    file: String,
    format: Format,
    autopilot: Autopilot,
    start_s: Option<f64>,
    end_s: Option<f64>,
    messages: Vec<MessageInfo<'a>>,
    signals: Vec<ChannelInfo>,
    controller: Option<log::LoggedController>,
    parameters: usize,
    markers: &'a [Marker],
    warnings: Vec<vrft::Warning>,
}

/// Rate under which a channel cannot feed the inner (rate) loop (issue 4: about 100 Hz).
const INNER_MIN_HZ: f64 = 100.0;

fn channels(data: &LogData, format: Format) -> Vec<ChannelInfo> {
    Channel::ALL
        .iter()
        .map(|&c| {
            let s = data.raw.get(c);
            ChannelInfo {
                name: c.name(),
                source: s.and(
                    data.sources[c.index()].clone().or_else(|| {
                        log::default_source(data.autopilot, format, c).map(String::from)
                    }),
                ),
                samples: s.map_or(0, Series::len),
                rate_hz: s
                    .and_then(|s| s.median_interval())
                    .filter(|d| *d > 0.0)
                    .map(|d| 1.0 / d),
                first_s: s.and_then(|s| s.t.first().copied()),
                last_s: s.and_then(|s| s.t.last().copied()),
            }
        })
        .collect()
}

/// Runs `vrft inspect`.
pub fn run(a: InspectArgs, quiet: bool) -> anyhow::Result<()> {
    let path = &a.file;
    let head = log::read_head(path)?;
    let format = log::detect(path, &head).with_context(|| {
        format!(
            "cannot tell the format of `{}` from its first bytes or its extension; vrft reads .csv, .tlog, .ulg, .bin and .mcap",
            path.display()
        )
    })?;
    let data = if format == Format::Csv {
        let rec = vrft::signals::csv::read_path(path)?;
        let mut raw = RawSignals::default();
        for c in Channel::ALL {
            let s = raw.series_mut(c);
            s.t = rec.signals.time_s.clone();
            s.y = rec.signals.get(c).to_vec();
        }
        LogData {
            raw,
            warnings: rec.warnings,
            ..LogData::default()
        }
    } else {
        log::read(path, format, &a.select.read_options())?
    };
    // the grid's rule: stamps out of their stream's rhythm are dropped and reported
    let mut data = data;
    let (raw, dropped) = vrft::signals::timebase::clean(&data.raw);
    data.raw = raw;
    data.warnings
        .extend(dropped.into_iter().map(vrft::Warning::DroppedStamps));
    let chans = channels(&data, format);
    // the span of the checked channels; the raw message streams only when no channel is there
    let streams = if chans.iter().any(|c| c.first_s.is_some()) {
        &[][..]
    } else {
        &data.streams[..]
    };
    let firsts = streams
        .iter()
        .filter_map(|s| s.first_s)
        .chain(chans.iter().filter_map(|c| c.first_s));
    let lasts = streams
        .iter()
        .filter_map(|s| s.last_s)
        .chain(chans.iter().filter_map(|c| c.last_s));
    let t0 = firsts.fold(f64::INFINITY, f64::min);
    let t1 = lasts.fold(f64::NEG_INFINITY, f64::max);
    let mut warnings = data.warnings.clone();
    for c in &chans {
        let inner = matches!(
            c.name,
            "roll_rate" | "pitch_rate" | "roll_cmd" | "pitch_cmd" | "roll_exc" | "pitch_exc"
        );
        if let (true, Some(r)) = (inner, c.rate_hz) {
            if r < INNER_MIN_HZ {
                warnings.push(vrft::Warning::SlowChannel {
                    channel: c.name.to_string(),
                    rate_hz: r,
                    needed_hz: INNER_MIN_HZ,
                });
            }
        }
    }
    let ins = Inspection {
        file: path.display().to_string(),
        format,
        autopilot: data.autopilot,
        start_s: t0.is_finite().then_some(t0),
        end_s: t1.is_finite().then_some(t1),
        messages: data
            .streams
            .iter()
            .map(|st| MessageInfo {
                name: &st.name,
                count: st.count,
                rate_hz: st.rate_hz(),
                first_s: st.first_s,
                last_s: st.last_s,
                schema: &st.schema,
            })
            .collect(),
        signals: chans,
        controller: log::logged_controller(data.autopilot, &data.params),
        parameters: data.params.len(),
        markers: &data.markers,
        warnings,
    };
    let text = match a.format {
        OutputFormat::Json => serde_json::to_string_pretty(&ins)? + "\n",
        _ => {
            super::load::warn_all(&ins.warnings, quiet);
            table(&ins)
        }
    };
    output::emit(None, false, &text)
}

fn table(i: &Inspection) -> String {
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
    let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    if !i.messages.is_empty() {
        let _ = writeln!(
            s,
            "\n  {:<40} {:>9} {:>10} {:>12} {:>12}",
            "message / topic", "count", "rate (Hz)", "first (s)", "last (s)"
        );
        for st in &i.messages {
            let _ = writeln!(
                s,
                "  {:<40} {:>9} {:>10} {:>12} {:>12}",
                st.name,
                st.count,
                st.rate_hz.map_or("-".into(), |r| format!("{r:.1}")),
                f(st.first_s),
                f(st.last_s)
            );
        }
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
        for m in i.markers {
            let _ = writeln!(
                s,
                "    {:<6} {:.3} – {:.3} s  ({})",
                m.axis.map_or("both", |a| a.name()),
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
