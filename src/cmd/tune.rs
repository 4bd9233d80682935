//! `vrft tune`: read a flight, find (or take) the windows, run the cascade VRFT, and write the
//! gain tables.

use std::path::Path;

use anyhow::Context;
use vrft::log::Autopilot;
use vrft::report::{render_tune, TuneReport};
use vrft::signals::Channel;
use vrft::vrft::{
    tune, ControllerClass, CrossTerms, Initial, Instrument, Mode, TuneOptions, Weight,
};
use vrft::window::{select, InstrumentAdvice, Window};

use super::{load, output, reference_spec, report_format};
use crate::cli::{
    ControllerArg, CrossTermsArg, InitialArg, InstrumentArg, TuneArgs, TuningArgs, WeightArg,
};
use vrft::log::mavlink_map::RateNeeds;
use vrft::vrft::ReferenceSpec;

/// Runs `vrft tune`.
pub fn run(a: TuneArgs, quiet: bool) -> anyhow::Result<()> {
    let Prepared {
        loaded,
        opts,
        warnings: extra_warnings,
    } = prepare(
        &a.file,
        &a.tuning,
        if a.siso { Mode::Siso } else { Mode::Mimo },
    )?;
    let s = &loaded.signals;
    let result =
        tune(s, &opts).with_context(|| format!("cannot tune from `{}`", a.file.display()))?;
    let mut report = TuneReport::new(&result, &extra_warnings);
    report.log_controller = vrft::log::logged_controller(loaded.autopilot, &loaded.params)
        .map(|c| vrft::report::LogControllerReport::new(&c));
    load::warn_all(&report.warnings, quiet);
    if let Some(firmware) = a.params {
        // --params: the autopilot's parameter file instead of the table (issue 8)
        super::params::write(&a, firmware, &result, &loaded.params, quiet)?;
    } else {
        let text = render_tune(&report, report_format(a.out.format))?;
        output::emit(a.out.output.as_deref(), a.out.force, &text)?;
    }
    if let Some(exp) = &a.expect {
        check_expected(&report, exp, a.rtol)?;
        if !quiet {
            eprintln!(
                "vrft tune: gains agree with `{}` (rtol {})",
                exp.display(),
                a.rtol
            );
        }
    }
    Ok(())
}

/// A flight read and the tuning options built from the command line: what `vrft tune` and
/// `vrft report` share.
pub struct Prepared {
    /// The flight.
    pub loaded: load::Loaded,
    /// The options (mode from --siso/--mimo; windows from --window or the log's markers).
    pub opts: TuneOptions,
    /// Warnings from reading and from choosing the options.
    pub warnings: Vec<String>,
}

/// Reads the flight and builds the tuning options from the shared tuning flags: the one place
/// `TuneOptions` is made from the command line (`vrft tune` and `vrft report`).
pub fn prepare(file: &Path, a: &TuningArgs, mode: Mode) -> anyhow::Result<Prepared> {
    let needed = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollRate,
        Channel::PitchRate,
        Channel::RollCmd,
        Channel::PitchCmd,
    ];
    let inner = reference_spec(&a.inner, a.inner_tf.as_deref(), "--inner")?;
    let outer = reference_spec(&a.outer, a.outer_tf.as_deref(), "--outer")?;
    let omega = |r: &ReferenceSpec, dflt: f64| match r {
        ReferenceSpec::SecondOrder { omega, .. } => *omega,
        ReferenceSpec::Tf { .. } => dflt,
    };
    let needs = RateNeeds {
        inner_omega: omega(&inner, 20.0),
        outer_omega: omega(&outer, 10.0),
    };
    let loaded = load::load(file, &needed, Some(needs), &a.select.read_options())?;
    let s = &loaded.signals;
    // windows: --window, else the logged excitation, else markers, else broadband spans
    let sel = select(s, &loaded.markers, &a.windows)?;
    let windows: Option<Vec<Window>> = (!sel.windows.is_empty()).then(|| sel.windows.clone());
    if windows.is_none() {
        anyhow::bail!(
            "cannot tune from `{}`: no excitation found: roll_exc and pitch_exc are zero throughout, the log marks no excitation, and no span of the moment commands carries broadband content (see `vrft windows {}`); log the injected excitation, or give the spans with --window [AXIS:]START:END",
            file.display(),
            file.display()
        );
    }
    let mut extra_warnings = loaded.warnings.clone();
    extra_warnings.extend(sel.warnings.iter().cloned());
    // streams too slow for the inner loop: refuse it, and tune the outer loop alone with the
    // log's inner gains where the outer loop's signals suffice
    let logged = vrft::log::logged_controller(loaded.autopilot, &loaded.params);
    let mut fixed_inner = None;
    if let Some(why) = &loaded.inner_refusal {
        match (&loaded.outer_refusal, logged.as_ref().and_then(|c| c.gains)) {
            (None, Some(g)) => {
                extra_warnings.push(format!("{why}; only the outer loop is tuned, with the log's inner gains held"));
                fixed_inner = Some([g.inner_p, g.inner_i, g.inner_d]);
            }
            (None, None) => anyhow::bail!("{why}; the outer loop alone could be tuned, but the log has no inner-loop parameters to hold"),
            (Some(o), _) => anyhow::bail!("{why}; {o}"),
        }
    }
    let controller = match a.controller {
        Some(ControllerArg::Px4) => ControllerClass::Px4,
        Some(ControllerArg::Ardupilot) => ControllerClass::Ardupilot,
        None if loaded.autopilot == Autopilot::Ardupilot => ControllerClass::Ardupilot,
        None => ControllerClass::Px4,
    };
    let opts = TuneOptions {
        mode,
        inner,
        outer,
        instrument: match a.instrument {
            Some(InstrumentArg::Excitation) => Instrument::Excitation,
            Some(InstrumentArg::Input) => Instrument::Input,
            Some(InstrumentArg::None) => Instrument::None,
            Some(InstrumentArg::Setpoint) => Instrument::Setpoint,
            None if windows.is_none() => Instrument::Excitation,
            None => {
                extra_warnings.extend(sel.instrument_warning.iter().cloned());
                match sel.instrument {
                    InstrumentAdvice::Excitation => Instrument::Excitation,
                    InstrumentAdvice::Setpoint => Instrument::Setpoint,
                    InstrumentAdvice::Input => Instrument::Input,
                }
            }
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
        fixed_inner,
        cross_terms: match a.cross_terms {
            CrossTermsArg::Significant => CrossTerms::Significant,
            CrossTermsArg::All => CrossTerms::All,
        },
    };
    Ok(Prepared {
        loaded,
        opts,
        warnings: extra_warnings,
    })
}

/// Compares the report's gains with an expected `vrft tune --format json` output.
fn check_expected(report: &TuneReport, path: &std::path::Path, rtol: f64) -> anyhow::Result<()> {
    if !(rtol.is_finite() && rtol >= 0.0) {
        anyhow::bail!("--rtol {rtol} must be a number ≥ 0");
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read `{}`", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| {
        format!(
            "`{}` is not JSON; --expect takes what `vrft tune --format json` wrote",
            path.display()
        )
    })?;
    let got = serde_json::to_value(&report.gains)?;
    let axes = ["roll", "pitch"];
    let mut drift = Vec::new();
    for name in ["outer_p", "inner_p", "inner_i", "inner_d"] {
        let want = v.get("gains").and_then(|g| g.get(name)).with_context(|| {
            format!(
                "`{}` has no gains.{name}; --expect takes what `vrft tune --format json` wrote",
                path.display()
            )
        })?;
        let g = &got[name];
        match (want.is_null(), g.is_null()) {
            (true, true) => continue,
            (true, false) => {
                drift.push(format!("{name}: expected undefined (null), got a value"));
                continue;
            }
            (false, true) => {
                drift.push(format!(
                    "{name}: expected a value, got undefined (see the warnings)"
                ));
                continue;
            }
            _ => {}
        }
        let cell = |m: &serde_json::Value, i: usize, j: usize| {
            m.get(i).and_then(|r| r.get(j)).and_then(|x| x.as_f64())
        };
        let mut scale = 0.0f64;
        for i in 0..2 {
            for j in 0..2 {
                let w = cell(want, i, j).with_context(|| {
                    format!(
                        "`{}`: gains.{name}[{i}][{j}] is not a number",
                        path.display()
                    )
                })?;
                scale = scale.max(w.abs());
            }
        }
        for i in 0..2 {
            for j in 0..2 {
                let (w, x) = (
                    cell(want, i, j).unwrap_or(0.0),
                    cell(g, i, j).unwrap_or(f64::NAN),
                );
                let tol = rtol * scale;
                if (x - w).abs() > tol || (x - w).is_nan() {
                    drift.push(format!(
                        "{name}[{}<-{}]: expected {w}, got {x} (moved {:+.3e}, {:.2e} of the matrix's largest entry; tolerance {rtol:.1e})",
                        axes[i],
                        axes[j],
                        x - w,
                        if scale > 0.0 { (x - w).abs() / scale } else { f64::INFINITY }
                    ));
                }
            }
        }
    }
    if !drift.is_empty() {
        anyhow::bail!(
            "the gains drifted from `{}`:\n  {}",
            path.display(),
            drift.join("\n  ")
        );
    }
    Ok(())
}
