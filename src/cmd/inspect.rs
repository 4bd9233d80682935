//! `vrft inspect`: what a log holds (format, span, streams with counts and rates, the canonical
//! channels found with their rates, parameters, markers, warnings), as a table or JSON.

use std::fmt::Write as _;

use anyhow::Context;
use serde::Serialize;
use vrft::log::{self, Autopilot, Format, LogData, Marker, ReadOptions, StreamInfo};
use vrft::signals::{Channel, RawSignals, Series};

use super::output;
use crate::cli::{InspectArgs, OutputFormat};

#[derive(Serialize)]
struct ChannelInfo {
    name: &'static str,
    samples: usize,
    rate_hz: Option<f64>,
    first_s: Option<f64>,
    last_s: Option<f64>,
}

#[derive(Serialize)]
struct Inspection<'a> {
    file: String,
    format: Format,
    autopilot: Autopilot,
    span_s: Option<[f64; 2]>,
    streams: &'a [StreamInfo],
    channels: Vec<ChannelInfo>,
    params: &'a std::collections::BTreeMap<String, f64>,
    markers: &'a [Marker],
    warnings: &'a [String],
}

fn channels(raw: &RawSignals) -> Vec<ChannelInfo> {
    Channel::ALL
        .iter()
        .map(|&c| {
            let s = raw.get(c);
            ChannelInfo {
                name: c.name(),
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
        let opts = ReadOptions {
            sysid: a.sysid,
            instance: None,
        };
        log::read(path, format, &opts)?
    };
    let chans = channels(&data.raw);
    let firsts = data
        .streams
        .iter()
        .filter_map(|s| s.first_s)
        .chain(chans.iter().filter_map(|c| c.first_s));
    let lasts = data
        .streams
        .iter()
        .filter_map(|s| s.last_s)
        .chain(chans.iter().filter_map(|c| c.last_s));
    let t0 = firsts.fold(f64::INFINITY, f64::min);
    let t1 = lasts.fold(f64::NEG_INFINITY, f64::max);
    let ins = Inspection {
        file: path.display().to_string(),
        format,
        autopilot: data.autopilot,
        span_s: (t0.is_finite() && t1.is_finite()).then_some([t0, t1]),
        streams: &data.streams,
        channels: chans,
        params: &data.params,
        markers: &data.markers,
        warnings: &data.warnings,
    };
    let text = match a.format {
        OutputFormat::Json => serde_json::to_string_pretty(&ins)? + "\n",
        _ => {
            if !quiet {
                for w in ins.warnings {
                    eprintln!("warning: {w}");
                }
            }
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
    if let Some([a, b]) = i.span_s {
        let _ = writeln!(
            s,
            "  time span {a:.3} – {b:.3} s ({:.3} s, vehicle clock)",
            b - a
        );
    }
    if !i.streams.is_empty() {
        let _ = writeln!(
            s,
            "\n  {:<40} {:>9} {:>10} {:>12} {:>12}",
            "stream", "count", "rate (Hz)", "first (s)", "last (s)"
        );
        for st in i.streams {
            let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
            let _ = writeln!(
                s,
                "  {:<40} {:>9} {:>10} {:>12} {:>12}",
                st.name,
                st.count,
                st.rate_hz().map_or("-".into(), |r| format!("{r:.1}")),
                f(st.first_s),
                f(st.last_s)
            );
        }
    }
    let _ = writeln!(
        s,
        "\n  {:<16} {:>9} {:>10}",
        "channel", "samples", "rate (Hz)"
    );
    for c in &i.channels {
        let _ = writeln!(
            s,
            "  {:<16} {:>9} {:>10}",
            c.name,
            c.samples,
            c.rate_hz.map_or("-".into(), |r| format!("{r:.1}"))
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
    if !i.params.is_empty() {
        let _ = writeln!(s, "\n  {} parameters", i.params.len());
    }
    s
}
