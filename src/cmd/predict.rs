//! `vrft predict LOG GAINS.json`: fit the plant model on the flight's windows (METHOD §11) and
//! predict the gains the user brings (§12) next to the log's controller, with every check of the
//! gate (§13).

use anyhow::Context;
use vrft::predict::gate::{gain_checks, plausibility_checks, prediction_checks};
use vrft::predict::{plant, predict, PlantReport};
use vrft::report::verdict::{side_by_side, PredictionReport};
use vrft::vrft::cascade::Prepared;
use vrft::vrft::{Mode, TunedGains};

use super::{load, output, tune};
use crate::cli::{OutputFormat, PredictArgs};

/// Runs `vrft predict`.
pub fn run(a: PredictArgs, quiet: bool) -> anyhow::Result<()> {
    let g = vrft::sim::read_gains(&a.gains)?;
    let p = tune::prepare(&a.file, &a.tuning, Mode::Mimo)?;
    load::warn_all(&p.warnings, quiet);
    let s = &p.loaded.signals;
    let prepared = Prepared::new(s, &p.opts)
        .with_context(|| format!("cannot use the windows of `{}`", a.file.display()))?;
    let m = plant::fit(s, prepared.windows(), p.opts.discard, p.opts.instrument)
        .with_context(|| format!("cannot fit the plant model on `{}`", a.file.display()))?;
    let mo = p.opts.outer.build(s.ts).context("--outer")?;
    let class = p.opts.controller;
    let tuned = predict(&m, &g, class, &mo, vrft::predict::closed_loop::DM_MAX);
    let base = p.baseline.map(|b| {
        predict(
            &m,
            &b.gains,
            b.class,
            &mo,
            vrft::predict::closed_loop::DM_MAX,
        )
    });
    let tg = TunedGains {
        outer_p: Some(g.outer_p),
        inner_p: g.inner_p,
        inner_i: g.inner_i,
        inner_d: g.inner_d,
    };
    let mut failed = gain_checks(&tg, None);
    failed.extend(plausibility_checks(
        &tg,
        p.baseline.as_ref().map(|b| &b.gains),
    ));
    failed.extend(prediction_checks(&tuned));
    let text = match a.out.format {
        OutputFormat::Json => {
            let v = serde_json::json!({
                "plant": PlantReport::new(&m),
                "prediction": PredictionReport { tuned: Some(tuned.clone()), log_controller: base.clone() },
                "checks": { "fly": failed.is_empty(), "failed": failed },
            });
            serde_json::to_string_pretty(&v)? + "\n"
        }
        _ => {
            let mut t = format!(
                "vrft predict: `{}` on the plant model of `{}`\n  {}\n",
                a.gains.display(),
                a.file.display(),
                side_by_side(base.as_ref(), &tuned)
            );
            if failed.is_empty() {
                t.push_str("  verdict: every check passed\n");
            }
            for c in &failed {
                t.push_str(&format!("  failed: {c}\n"));
            }
            t
        }
    };
    output::emit(a.out.output.as_deref(), a.out.force, &text)?;
    Ok(())
}
