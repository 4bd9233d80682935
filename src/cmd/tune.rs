//! `vrft tune`: read a flight, find (or take) the windows, run the cascade VRFT, and write the
//! gain tables.

use std::path::Path;

use anyhow::Context;
use vrft::pipeline::{self, Prepared, Tuned, TuningRequest};
use vrft::predict::judge::{Judged, Selection};
use vrft::predict::Grid;
use vrft::report::{render_tune, TuneReport};
use vrft::vrft::{ControllerClass, CrossTerms, Initial, Instrument, Mode, Weight};

use super::{load, output, report_format};
use crate::cli::{
    ControllerArg, CrossTermsArg, InitialArg, InstrumentArg, TuneArgs, TuningArgs, WeightArg,
};

/// Runs `vrft tune`.
pub fn run(a: TuneArgs, quiet: bool) -> anyhow::Result<()> {
    let inputs: Vec<&std::path::Path> = [Some(&a.file), a.expect.as_ref(), a.vehicle.as_ref()]
        .into_iter()
        .flatten()
        .map(|p| p.as_path())
        .collect();
    let out = output::Output::check(a.out.output.as_deref(), a.out.force, &inputs)?;
    let prepared = prepare(&a.file, &a.tuning, a.mode.mode())?;
    let Tuned {
        loaded,
        result,
        mut report,
        judged,
    } = pipeline::tune_prepared(&a.file, prepared)?;
    if let Some(c) = report.checks.as_mut() {
        c.allow_unsafe = a.allow_unsafe;
    }
    if let Some(y) = report.yaw.as_mut() {
        y.checks.allow_unsafe = a.allow_unsafe;
    }
    load::warn_all(&report.warnings, quiet);
    gate(&judged, a.allow_unsafe)?;
    if let Some(firmware) = a.params {
        // --params: the autopilot's parameter file instead of the table
        super::params::write(&a, &out, firmware, &result, &loaded.params, &judged, quiet)?;
    } else {
        let text = render_tune(&report, report_format(a.out.format))?;
        out.write(text.as_bytes())?;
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

/// The gate: every failed check is an error unless `--allow-unsafe`; the message names each
/// check and what to try, from the identified plant.
///
/// # Errors
/// The failed checks, when there are any and `allow_unsafe` is false.
pub fn gate(j: &Judged, allow_unsafe: bool) -> anyhow::Result<()> {
    let Some(why) = j.refusal() else {
        return Ok(());
    };
    let failed = j.all_failed();
    if allow_unsafe {
        let list: Vec<String> = failed.iter().map(|c| format!("  - {c}")).collect();
        super::term::warning(&format!(
            "--allow-unsafe: writing gains that fail {} check(s):\n{}",
            failed.len(),
            list.join("\n")
        ));
        return Ok(());
    }
    anyhow::bail!(
        "the tuned gains fail {} safety check(s), so nothing was written:\n{why}; --allow-unsafe writes them anyway (not for flight)",
        failed.len()
    )
}

/// The tuning flags as a library request (the one place they become one). Without
/// --inner/--outer (or their -tf forms) the models are chosen (METHOD §13).
pub fn request(a: &TuningArgs, mode: Mode) -> TuningRequest {
    let manual =
        a.inner.is_some() || a.outer.is_some() || a.inner_tf.is_some() || a.outer_tf.is_some();
    TuningRequest {
        mode,
        inner: a.inner.clone().unwrap_or_else(|| "20,0.4".into()),
        outer: a.outer.clone().unwrap_or_else(|| "10,0.7".into()),
        selection: if manual {
            Selection::Manual
        } else {
            // a bad --candidates is reported by `candidates` before any file is read
            Selection::Choose(
                Grid::parse(a.candidates.as_deref().unwrap_or("")).unwrap_or_default(),
            )
        },
        baseline: a.baseline.clone(),
        inner_tf: a.inner_tf.clone(),
        outer_tf: a.outer_tf.clone(),
        instrument: a.instrument.map(|i| match i {
            InstrumentArg::Excitation => Instrument::Excitation,
            InstrumentArg::Input => Instrument::Input,
            InstrumentArg::None => Instrument::None,
            InstrumentArg::Setpoint => Instrument::Setpoint,
        }),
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
        controller: a.controller.map(|c| match c {
            ControllerArg::Px4 => ControllerClass::Px4,
            ControllerArg::Ardupilot => ControllerClass::Ardupilot,
        }),
        windows: a.windows.clone(),
        read: a.select.read_options(),
        cross_terms: match a.cross_terms {
            CrossTermsArg::Significant => CrossTerms::Significant,
            CrossTermsArg::All => CrossTerms::All,
        },
        yaw: a.axes.axes.map(|x| x.yaw),
        yaw_inner: a.yaw_inner.clone(),
        yaw_outer: a.yaw_outer.clone(),
    }
}

/// Reads the flight and builds the tuning options from the shared tuning flags
/// ([`vrft::pipeline::prepare`]), with a progress line while the file is read (`vrft tune` and
/// `vrft report`).
pub fn prepare(file: &Path, a: &TuningArgs, mode: Mode) -> anyhow::Result<Prepared> {
    if let Some(c) = &a.candidates {
        Grid::parse(c).map_err(|e| anyhow::anyhow!("--candidates: {e}"))?;
    }
    if let Some(x) = a.axes.axes.filter(|x| !(x.roll && x.pitch)) {
        anyhow::bail!(
            "--axes {x}: roll and pitch are tuned together (one 2x2 cascade, or --siso), so --axes names both; give --axes roll,pitch,yaw to tune yaw too, or --axes roll,pitch to leave it out"
        );
    }
    let mut req = request(a, mode);
    let progress = vrft::log::progress::Progress::new();
    req.read.progress = Some(progress.clone());
    let line = super::term::ProgressLine::start(&progress, format!("reading {}", file.display()));
    let prepared = pipeline::prepare(file, &req);
    line.finish();
    prepared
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

#[cfg(test)]
mod tests {
    use clap::Parser;

    /// The library's default request (what the Python package uses) is what `vrft tune` does
    /// with no flags.
    #[test]
    fn default_request_is_the_cli_defaults() {
        let cli = crate::cli::Cli::try_parse_from(["vrft", "tune", "f.csv"]).unwrap();
        let crate::cli::Command::Tune(t) = cli.command else {
            panic!("not tune")
        };
        let got = super::request(&t.tuning, t.mode.mode());
        let want = vrft::pipeline::TuningRequest::default();
        assert_eq!(format!("{got:?}"), format!("{want:?}"));
    }
}
