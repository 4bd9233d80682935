//! `vrft validate`: fly the simulated doublets with each controller given (and the baseline) and
//! print J_M, J_r, the coupling and the rate-loop distance from M_i side by side.

use anyhow::Context;
use vrft::sim::validation::{comparison_table, validate};
use vrft::sim::Vehicle;
use vrft::vrft::{ControllerClass, Gains, ReferenceModel};

use crate::cli::{OutputFormat, ValidateArgs};

/// Runs `vrft validate`.
pub fn run(a: ValidateArgs, _quiet: bool) -> anyhow::Result<()> {
    let vehicle = match &a.vehicle {
        Some(p) => Vehicle::read(p)?,
        None => Vehicle::default(),
    };
    let mi = ReferenceModel::parse_spec(&a.inner, vehicle.ts).context("--inner")?;
    let mo = ReferenceModel::parse_spec(&a.outer, vehicle.ts).context("--outer")?;
    let mut rows = vec![validate(
        "baseline",
        &vehicle,
        &Gains::baseline(),
        ControllerClass::Px4,
        &mi,
        &mo,
        a.seed,
    )
    .context("the baseline does not fly this vehicle")?];
    for p in &a.gains {
        let g = vrft::sim::read_gains(p)?;
        let label = p
            .file_stem()
            .map_or("gains".into(), |s| s.to_string_lossy().into_owned());
        rows.push(
            validate(&label, &vehicle, &g, ControllerClass::Px4, &mi, &mo, a.seed)
                .with_context(|| format!("flying the gains of `{}`", p.display()))?,
        );
    }
    let text = match a.format {
        OutputFormat::Json => serde_json::to_string_pretty(&rows)? + "\n",
        _ => format!(
            "vrft validate: simulated doublets (0.42 s, 22.5°), roll then pitch\n{}",
            comparison_table(&rows)
        ),
    };
    print!("{text}");
    Ok(())
}
