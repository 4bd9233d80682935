//! `vrft validate`: fly the simulated doublets with each gain file given and the baseline
//! ([`vrft::validate`]), print J_M, J_r, the coupling and the rate-loop distance from M_i side
//! by side with each flight's checks, and exit 1 when a file's flight fails a check, with one
//! line per failed check.

use vrft::sim::validation::{comparison_table, Validation};
use vrft::validate::{failure, validate, GainSource, ValidateRequest};
use vrft::vrft::ControllerClass;

use crate::cli::{ControllerArg, OutputFormat, ValidateArgs};

/// The form a `--controller` flag names.
pub fn class_of(a: Option<ControllerArg>) -> Option<ControllerClass> {
    a.map(|c| match c {
        ControllerArg::Px4 => ControllerClass::Px4,
        ControllerArg::Ardupilot => ControllerClass::Ardupilot,
    })
}

/// Runs `vrft validate`.
pub fn run(a: ValidateArgs, quiet: bool) -> anyhow::Result<()> {
    let req = ValidateRequest {
        vehicle: a.vehicle.clone(),
        inner: a.inner.clone(),
        outer: a.outer.clone(),
        seed: a.seed,
        controller: class_of(a.controller),
        tail: a.tail,
        yaw: !a.no_yaw,
        yaw_inner: a.yaw_inner.clone(),
        yaw_outer: a.yaw_outer.clone(),
    };
    let sets: Vec<GainSource> = a.gains.iter().cloned().map(GainSource::File).collect();
    let rows = validate(&sets, &req)?;
    let json = matches!(a.format, OutputFormat::Json);
    let text = if json {
        serde_json::to_string_pretty(&rows)? + "\n"
    } else {
        format!(
            "vrft validate: simulated doublets (0.42 s, 22.5°), roll then pitch{}\n{}",
            if req.yaw {
                ", then yaw (2 s, 10°)"
            } else {
                ""
            },
            comparison_table(&rows)
        )
    };
    print!("{text}");
    verdict(&rows, json, quiet)
}

/// Exit 1 when a gain file's flight failed a check; a failing baseline is only noted.
fn verdict(rows: &[Validation], json: bool, quiet: bool) -> anyhow::Result<()> {
    if let Some(b) = rows.first().filter(|b| !b.passed) {
        if !quiet {
            super::term::note(&format!(
                "the baseline itself fails on this vehicle: {}",
                b.failures()
                    .map(|j| j.line())
                    .collect::<Vec<_>>()
                    .join("; ")
            ));
        }
    }
    match failure(rows, json) {
        Some(message) => anyhow::bail!(message),
        None => Ok(()),
    }
}
