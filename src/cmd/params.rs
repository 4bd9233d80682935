//! `vrft tune --params ardupilot|px4`: the command side of the parameter files. Flies
//! the MIMO comparison (full against diagonal gains) in the simulator, builds the file with
//! `vrft::report::params`, writes it (`-o FILE` atomically and never over a file without
//! --force, else stdout), and tells the terminal what changed and what was left out.

use std::collections::BTreeMap;

use anyhow::Context;
use vrft::report::params::{self, Firmware, FlownCost, MimoCost, ParamInput};
use vrft::signals::Axis;
use vrft::sim::validation::{validate, Validation};
use vrft::sim::Vehicle;
use vrft::vrft::cascade::TuneResult;
use vrft::vrft::{Mode, ReferenceModel};

use super::{output, term};
use crate::cli::{ParamsArg, TuneArgs};

/// Seed of the simulated doublets (the `vrft validate` default).
const SEED: u64 = 1;

/// Writes the parameter file of a tune and prints its notes on stderr.
///
/// # Errors
/// A non-finite gain, an unreadable `--vehicle`, or the output file (exists without --force,
/// cannot be written).
pub fn write(
    a: &TuneArgs,
    out: &output::Output,
    firmware: ParamsArg,
    result: &TuneResult,
    log_params: &BTreeMap<String, f64>,
    judged: &vrft::predict::judge::Judged,
    quiet: bool,
) -> anyhow::Result<()> {
    let failed = judged.all_failed();
    let yaw = judged.yaw.as_ref().map(|y| y.result.gains);
    let yaw = yaw.as_ref();
    let firmware = match firmware {
        ParamsArg::Ardupilot => Firmware::Ardupilot,
        ParamsArg::Px4 => Firmware::Px4,
    };
    let outer_undefined = result.warnings.iter().find_map(|w| match w {
        vrft::Warning::OuterUndefined { why } => Some(why.as_str()),
        _ => None,
    });
    let cost = match result.mode {
        Mode::Mimo => Some(mimo_cost(result, a.vehicle.as_deref())?),
        Mode::Siso => None,
    };
    let source = a.file.file_name().map_or_else(
        || a.file.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let file = params::build(&ParamInput {
        firmware,
        gains: &result.gains,
        mode: result.mode,
        controller: result.controller,
        log_params,
        outer_undefined,
        source: &source,
        mimo_cost: cost.as_ref(),
        yaw,
    })
    .with_context(|| format!("cannot write {} parameters", firmware.name()))?;
    let mut file = file;
    // --allow-unsafe: the failed checks head the file's comments
    let unsafe_notes = failed.iter().map(|c| vrft::Warning::UnsafeWritten {
        check: c.to_string(),
    });
    file.warnings.splice(0..0, unsafe_notes);
    let text = params::render(&file);
    out.write(text.as_bytes())?;
    if !quiet {
        term::warn_all(&file.warnings);
        let dest = match a.out.output.as_deref() {
            Some(p) if !out.is_stdout() => format!("`{}`", p.display()),
            _ => "stdout".to_string(),
        };
        term::note(&format!(
            "vrft tune: {} parameters ({} values) written to {dest}",
            firmware.name(),
            file.entries.len()
        ));
        for l in params::summary_lines(&file) {
            term::note(&format!("  {l}"));
        }
    }
    Ok(())
}

/// The reference model rebuilt at the simulator's sample time (the gains are continuous-time,
/// the discrete model is not).
fn at_ts(m: &ReferenceModel, ts: f64) -> Result<ReferenceModel, String> {
    match (m.omega, m.zeta) {
        (Some(w), Some(z)) => {
            ReferenceModel::second_order(w, z, m.delay, ts).map_err(|e| e.to_string())
        }
        _ if (m.ts - ts).abs() <= 1e-12 * ts => Ok(m.clone()),
        _ => Err(format!(
            "a custom reference model at Ts = {} s cannot be moved to the simulator's Ts = {ts} s",
            m.ts
        )),
    }
}

fn flown(label: &str, v: &Validation) -> FlownCost {
    let j = |ax: Axis| {
        v.axes
            .iter()
            .find(|a| a.axis == ax)
            .map_or(f64::NAN, |a| a.j_m)
    };
    FlownCost {
        label: label.to_string(),
        j_m: [j(Axis::Roll), j(Axis::Pitch)],
        coupling: [
            v.coupling(Axis::Roll).unwrap_or(f64::NAN),
            v.coupling(Axis::Pitch).unwrap_or(f64::NAN),
        ],
    }
}

/// Flies the doublets with the full gains and with their diagonal.
fn mimo_cost(result: &TuneResult, vehicle: Option<&std::path::Path>) -> anyhow::Result<MimoCost> {
    let (v, name) = match vehicle {
        Some(p) => (
            Vehicle::read(p)?,
            format!(
                "the vehicle of `{}`",
                p.file_name().map_or(p.display().to_string(), |n| n
                    .to_string_lossy()
                    .into_owned())
            ),
        ),
        None => (Vehicle::default(), "the default vehicle".to_string()),
    };
    let Some(full) = result.gains.to_gains() else {
        return Ok(MimoCost::NotFlown(
            "the outer loop is undefined, so the cascade cannot fly".into(),
        ));
    };
    let (mi, mo) = match (at_ts(&result.inner, v.ts), at_ts(&result.outer, v.ts)) {
        (Ok(i), Ok(o)) => (i, o),
        (Err(e), _) | (_, Err(e)) => return Ok(MimoCost::NotFlown(e)),
    };
    let fly = |label: &str, g: &vrft::vrft::Gains| {
        validate(label, &v, g, result.controller, &mi, &mo, SEED)
            .map(|r| flown(label, &r))
            .map_err(|e| format!("the {label} gains do not fly {name}: {e}"))
    };
    Ok(
        match (
            fly("full MIMO", &full),
            fly("diagonal", &full.diagonal_part()),
        ) {
            (Ok(f), Ok(d)) => MimoCost::Flown {
                vehicle: name,
                full: f,
                diagonal: d,
            },
            (Err(e), _) | (_, Err(e)) => MimoCost::NotFlown(e),
        },
    )
}
