//! `vrft tune`: read a flight, find (or take) the windows, run the cascade VRFT, and write the
//! gain tables.

use anyhow::Context;
use vrft::log::Autopilot;
use vrft::report::{render_tune, TuneReport};
use vrft::signals::Channel;
use vrft::vrft::{tune, ControllerClass, Initial, Instrument, Mode, TuneOptions, Weight};
use vrft::window::{parse_manual, Window};

use super::{load, output, report_format, reference_spec};
use crate::cli::{ControllerArg, InitialArg, InstrumentArg, TuneArgs, WeightArg};

/// Runs `vrft tune`.
pub fn run(a: TuneArgs, quiet: bool) -> anyhow::Result<()> {
    let needed = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollRate,
        Channel::PitchRate,
        Channel::RollCmd,
        Channel::PitchCmd,
    ];
    let loaded = load::load(&a.file, &needed)?;
    let s = &loaded.signals;
    let mut windows: Option<Vec<Window>> = None;
    if !a.windows.is_empty() {
        let w = a
            .windows
            .iter()
            .map(|t| parse_manual(t, s))
            .collect::<Result<Vec<_>, _>>()?;
        windows = Some(w);
    } else if s.get(Channel::RollExc).iter().all(|v| *v == 0.0)
        && s.get(Channel::PitchExc).iter().all(|v| *v == 0.0)
        && !loaded.markers.is_empty()
    {
        let w: Vec<Window> = loaded
            .markers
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
            .collect();
        if !w.is_empty() {
            windows = Some(w);
        }
    }
    let controller = match a.controller {
        Some(ControllerArg::Px4) => ControllerClass::Px4,
        Some(ControllerArg::Ardupilot) => ControllerClass::Ardupilot,
        None if loaded.autopilot == Autopilot::Ardupilot => ControllerClass::Ardupilot,
        None => ControllerClass::Px4,
    };
    let opts = TuneOptions {
        mode: if a.siso { Mode::Siso } else { Mode::Mimo },
        inner: reference_spec(&a.inner, a.inner_tf.as_deref(), "--inner")?,
        outer: reference_spec(&a.outer, a.outer_tf.as_deref(), "--outer")?,
        instrument: match a.instrument {
            InstrumentArg::Excitation => Instrument::Excitation,
            InstrumentArg::Input => Instrument::Input,
            InstrumentArg::None => Instrument::None,
        },
        lag: a.lag,
        discard: a.discard,
        weight: match a.weight {
            WeightArg::Identity => Weight::Identity,
            WeightArg::Residual => Weight::Residual,
        },
        initial: match a.initial {
            InitialArg::Steady => Initial::Steady,
            InitialArg::Zero => Initial::Zero,
        },
        controller,
        windows,
    };
    let result = tune(s, &opts).with_context(|| format!("cannot tune from `{}`", a.file.display()))?;
    let report = TuneReport::new(&result, &loaded.warnings);
    load::warn_all(&report.warnings, quiet);
    let text = render_tune(&report, report_format(a.out.format))?;
    output::emit(a.out.output.as_deref(), a.out.force, &text)
}
