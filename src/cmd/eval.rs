//! `vrft eval`: score doublet flights with J_M and J_r (METHOD §8).

use anyhow::Context;
use vrft::report::{render_eval, EvalReport};
use vrft::signals::Channel;
use vrft::vrft::eval::evaluate;

use super::{load, output, reference_spec, report_format};
use crate::cli::EvalArgs;

/// Runs `vrft eval`.
pub fn run(a: EvalArgs, quiet: bool) -> anyhow::Result<()> {
    if !(a.tail.is_finite() && a.tail >= 0.0) {
        anyhow::bail!("--tail {} must be a number of seconds ≥ 0", a.tail);
    }
    let needed = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollSp,
        Channel::PitchSp,
    ];
    let ropts = vrft::log::ReadOptions {
        sysid: a.sysid,
        instance: a.instance,
        ..Default::default()
    };
    let loaded = load::load(&a.file, &needed, None, &ropts)?;
    let s = &loaded.signals;
    let spec = reference_spec(&a.outer, a.outer_tf.as_deref(), "--outer")?;
    let mo = spec.build(s.ts).context("--outer reference model")?;
    let scores = evaluate(s, &mo, a.tail)
        .with_context(|| format!("cannot evaluate `{}`", a.file.display()))?;
    let report = EvalReport::new(&scores, &mo, &loaded.warnings);
    load::warn_all(&report.warnings, quiet);
    let text = render_eval(&report, report_format(a.out.format))?;
    output::emit(a.out.output.as_deref(), a.out.force, &text)
}
