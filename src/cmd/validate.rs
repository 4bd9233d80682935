//! `vrft validate`: fly the simulated doublets with each gain file given (and the baseline), each
//! in the controller form its file names (or `--controller`), print J_M, J_r, the coupling and
//! the rate-loop distance from M_i side by side, and judge each flight (divergence, saturation,
//! hover oscillation, oscillation and settling after each doublet). Exit 1 when a file's flight
//! fails a check, with one line per failed check.

use anyhow::{bail, Context};
use vrft::sim::validation::{comparison_table, validate_with, Options, Validation};
use vrft::sim::Vehicle;
use vrft::vrft::{ControllerClass, Gains, ReferenceModel};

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
    let vehicle = match &a.vehicle {
        Some(p) => Vehicle::read(p)?,
        None => Vehicle::default(),
    };
    let mi = ReferenceModel::parse_spec(&a.inner, vehicle.ts).context("--inner")?;
    let mo = ReferenceModel::parse_spec(&a.outer, vehicle.ts).context("--outer")?;
    let opts = Options {
        tail_s: a.tail,
        ..Options::default()
    };
    if !(a.tail.is_finite() && (0.0..=opts.experiment.rest).contains(&a.tail)) {
        bail!(
            "--tail {}: must be between 0 and {} s (the hover after each doublet)",
            a.tail,
            opts.experiment.rest
        );
    }
    let forced = class_of(a.controller);
    let fly = |label: &str, g: &Gains, class| {
        validate_with(label, &vehicle, g, class, &mi, &mo, a.seed, &opts)
    };
    let mut rows = vec![
        fly("baseline", &Gains::baseline(), forced.unwrap_or_default())
            .context("flying the baseline")?,
    ];
    for p in &a.gains {
        let set = vrft::sim::read_gain_set(p)?;
        let label = p
            .file_stem()
            .map_or("gains".into(), |s| s.to_string_lossy().into_owned());
        rows.push(
            fly(&label, &set.gains, set.form(forced))
                .with_context(|| format!("flying the gains of `{}`", p.display()))?,
        );
    }
    let json = matches!(a.format, OutputFormat::Json);
    let text = if json {
        serde_json::to_string_pretty(&rows)? + "\n"
    } else {
        format!(
            "vrft validate: simulated doublets (0.42 s, 22.5°), roll then pitch\n{}",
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
    let failed: Vec<&Validation> = rows.iter().skip(1).filter(|v| !v.passed).collect();
    if failed.is_empty() {
        return Ok(());
    }
    let lines = if json {
        let all: Vec<String> = failed
            .iter()
            .flat_map(|v| {
                v.failures()
                    .map(move |j| format!("\n  {}: {}", v.label, j.line()))
            })
            .collect();
        all.concat()
    } else {
        " (the FAIL lines above)".to_string()
    };
    bail!(
        "{} of {} gain file(s) failed the flight checks{lines}; do not fly them: tune again (another reference model, `vrft tune --help`) or check the vehicle file",
        failed.len(),
        rows.len() - 1
    )
}
