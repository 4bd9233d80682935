//! Validation of gain sets in the simulator, the document `vrft validate` prints and
//! `vrft.validate` returns: the baseline and each gain set flown through the simulated doublets
//! (roll, pitch, then yaw with the set's yaw gains or the yaw baseline) in the controller form it
//! names ([`crate::sim::validation::validate_autopilot`]), one [`Validation`] each, and the
//! verdict ([`failure`]) that makes the CLI exit 1.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use crate::sim::validation::{validate_autopilot, Options, Validation};
use crate::sim::{Autopilot, Experiment, GainSet, Vehicle};
use crate::vrft::{ControllerClass, ReferenceModel};

/// How the flights are flown and judged (the flags of `vrft validate`, the keywords of
/// `vrft.validate`). [`ValidateRequest::default`] is the CLI's defaults.
#[derive(Clone, Debug)]
pub struct ValidateRequest {
    /// Vehicle parameters (TOML, docs/sim.md); `None`: the built-in vehicle.
    pub vehicle: Option<PathBuf>,
    /// Inner reference model `W,ZETA[,DELAY]` the rate loop is compared with.
    pub inner: String,
    /// Outer reference model `W,ZETA[,DELAY]` J_M is computed against.
    pub outer: String,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// The derivative form every set (and the baseline) flies in; `None`: each file's, else PX4.
    pub controller: Option<ControllerClass>,
    /// Seconds after each doublet included in its costs.
    pub tail: f64,
    /// Fly the yaw doublet too (after roll and pitch): each set's `gains.yaw`, else the yaw
    /// baseline.
    pub yaw: bool,
    /// The yaw loop's inner reference model `W,ZETA[,DELAY]` (its rate loop is compared with).
    pub yaw_inner: String,
    /// The yaw loop's outer reference model `W,ZETA[,DELAY]` (its J_M).
    pub yaw_outer: String,
}

impl Default for ValidateRequest {
    fn default() -> Self {
        ValidateRequest {
            vehicle: None,
            inner: "20,0.4".into(),
            outer: "10,0.7".into(),
            seed: 1,
            controller: None,
            tail: 0.0,
            yaw: true,
            yaw_inner: "10,1.0".into(),
            yaw_outer: "2,0.8".into(),
        }
    }
}

/// A gain set to fly: a file `vrft tune --format json` wrote (labelled by its stem), or that
/// JSON as text with a label of its own.
#[derive(Clone, Debug)]
pub enum GainSource {
    /// A gains file.
    File(PathBuf),
    /// Gains JSON in memory.
    Json {
        /// The row's label (also the name in messages).
        label: String,
        /// The JSON text.
        text: String,
    },
}

impl GainSource {
    fn read(&self) -> anyhow::Result<(String, GainSet, String)> {
        Ok(match self {
            GainSource::File(p) => (
                p.file_stem()
                    .map_or("gains".into(), |s| s.to_string_lossy().into_owned()),
                crate::sim::read_gain_set(p)?,
                format!("`{}`", p.display()),
            ),
            GainSource::Json { label, text } => (
                label.clone(),
                crate::sim::gain_set_from_json(text, Path::new(label))?,
                format!("`{label}`"),
            ),
        })
    }
}

/// Flies the baseline, then each gain set, and judges every flight: the rows of the document,
/// the baseline first. A failed check is a row with `passed` false, not an error.
///
/// # Errors
/// A bad option or vehicle file, an unreadable gains file, or a simulation that cannot run.
pub fn validate(sets: &[GainSource], r: &ValidateRequest) -> anyhow::Result<Vec<Validation>> {
    let vehicle = match &r.vehicle {
        Some(p) => Vehicle::read(p)?,
        None => Vehicle::default(),
    };
    let mi = ReferenceModel::parse_spec(&r.inner, vehicle.ts).context("--inner")?;
    let mo = ReferenceModel::parse_spec(&r.outer, vehicle.ts).context("--outer")?;
    let yaw_mi = ReferenceModel::parse_spec(&r.yaw_inner, vehicle.ts).context("--yaw-inner")?;
    let yaw_mo = ReferenceModel::parse_spec(&r.yaw_outer, vehicle.ts).context("--yaw-outer")?;
    let experiment = match r.yaw {
        true => Experiment::doublet().with_yaw(),
        false => Experiment::doublet(),
    };
    let opts = Options {
        tail_s: r.tail,
        experiment,
        yaw_models: Some((yaw_mi, yaw_mo)),
        ..Options::default()
    };
    if !(r.tail.is_finite() && (0.0..=opts.experiment.rest).contains(&r.tail)) {
        bail!(
            "--tail {}: must be between 0 and {} s (the hover after each doublet)",
            r.tail,
            opts.experiment.rest
        );
    }
    let fly = |label: &str, set: &GainSet, class| {
        let ap = Autopilot::new(set.gains, class).with_yaw(set.yaw_or_baseline());
        validate_autopilot(label, &vehicle, &ap, (&mi, &mo), r.seed, &opts)
    };
    let mut rows = vec![fly(
        "baseline",
        &GainSet::baseline(),
        r.controller.unwrap_or_default(),
    )
    .context("flying the baseline")?];
    for src in sets {
        let (label, set, name) = src.read()?;
        rows.push(
            fly(&label, &set, set.form(r.controller))
                .with_context(|| format!("flying the gains of {name}"))?,
        );
    }
    Ok(rows)
}

/// The verdict on the rows [`validate`] returns: the error message when a gain set (not the
/// baseline) failed a check, else `None`. `detailed` lists each failed check (for JSON output,
/// where no table shows the FAIL lines).
pub fn failure(rows: &[Validation], detailed: bool) -> Option<String> {
    let failed: Vec<&Validation> = rows.iter().skip(1).filter(|v| !v.passed).collect();
    if failed.is_empty() {
        return None;
    }
    let lines = if detailed {
        failed
            .iter()
            .flat_map(|v| {
                v.failures()
                    .map(move |j| format!("\n  {}: {}", v.label, j.line()))
            })
            .collect::<Vec<String>>()
            .concat()
    } else {
        " (the FAIL lines above)".to_string()
    };
    Some(format!(
        "{} of {} gain file(s) failed the flight checks{lines}; do not fly them: tune again (another reference model, `vrft tune --help`) or check the vehicle file",
        failed.len(),
        rows.len() - 1
    ))
}
