//! `vrft eval`: find the doublets, pulses and 3-2-1-1s of a flight and score each with J_M and
//! J_r (METHOD §8) on the deviation from its trim, with the mean per axis (the paper's Table 5).

use anyhow::Context;
use vrft::report::{render_eval, EvalReport, FlyingController};
use vrft::signals::Channel;
use vrft::vrft::eval::{evaluate_flight, evaluate_spans};
use vrft::window::detect::DetectOptions;

use super::{load, output, reference_spec, report_format};
use crate::cli::EvalArgs;

/// Runs `vrft eval`.
pub fn run(a: EvalArgs, quiet: bool) -> anyhow::Result<()> {
    if !(a.tail.is_finite() && a.tail >= 0.0) {
        anyhow::bail!("--tail {} must be a number of seconds ≥ 0", a.tail);
    }
    let inputs: Vec<&std::path::Path> = std::iter::once(&a.file)
        .chain(a.gains.as_ref())
        .map(|p| p.as_path())
        .collect();
    let out = output::Output::check(a.out.output.as_deref(), a.out.force, &inputs)?;
    let needed = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollSp,
        Channel::PitchSp,
    ];
    let spec = reference_spec(&a.outer, a.outer_tf.as_deref(), "--outer")?;
    let given = match &a.gains {
        Some(p) => Some((
            format!("--gains {}", p.display()),
            vrft::sim::read_gains(p)?,
        )),
        None => None,
    };
    let ropts = a.select.read_options();
    let loaded = load::load(&a.file, &needed, None, &ropts)?;
    let s = &loaded.signals;
    let mo = spec.build(s.ts).context("--outer reference model")?;
    let opts = DetectOptions {
        tail_s: a.tail,
        ..DetectOptions::default()
    };
    let e = if a.windows.is_empty() {
        evaluate_flight(s, &mo, &opts)
    } else {
        let spans = a
            .windows
            .iter()
            .map(|t| vrft::window::parse_manual(t, s))
            .collect::<Result<Vec<_>, _>>()?;
        evaluate_spans(s, &mo, &spans, a.tail)
    }
    .with_context(|| format!("cannot evaluate `{}`", a.file.display()))?;
    let mut report = EvalReport::new(&e, s, &mo, &loaded.warnings);
    let logged = vrft::log::logged_controller(loaded.autopilot, &loaded.params)
        .and_then(|c| c.gains)
        .map(|g| ("log".to_string(), g));
    report.controller = given
        .or(logged)
        .map(|(src, g)| FlyingController::new(src, &g));
    load::warn_all(&report.warnings, quiet);
    let text = render_eval(&report, report_format(a.out.format))?;
    out.write(text.as_bytes())
}
