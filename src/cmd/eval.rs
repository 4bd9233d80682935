//! `vrft eval`: score the doublets, pulses and 3-2-1-1s of a flight ([`vrft::evaluate`]) and
//! render the document, with a progress line while the file is read.

use vrft::evaluate::{evaluate, EvalRequest};
use vrft::report::render_eval;

use super::{load, output, report_format};
use crate::cli::EvalArgs;

/// Runs `vrft eval`.
pub fn run(a: EvalArgs, quiet: bool) -> anyhow::Result<()> {
    let inputs: Vec<&std::path::Path> = std::iter::once(&a.file)
        .chain(a.gains.as_ref())
        .map(|p| p.as_path())
        .collect();
    let out = output::Output::check(a.out.output.as_deref(), a.out.force, &inputs)?;
    let progress = vrft::log::progress::Progress::new();
    let req = EvalRequest {
        outer: a.outer.clone(),
        outer_tf: a.outer_tf.clone(),
        yaw_outer: a.yaw_outer.clone(),
        tail: a.tail,
        gains: a.gains.clone(),
        windows: a.windows.clone(),
        read: vrft::log::ReadOptions {
            progress: Some(progress.clone()),
            ..a.select.read_options()
        },
    };
    let line = super::term::ProgressLine::start(&progress, format!("reading {}", a.file.display()));
    let report = evaluate(&a.file, &req);
    line.finish();
    let report = report?;
    load::warn_all(&report.warnings, quiet);
    let text = render_eval(&report, report_format(a.out.format))?;
    out.write(text.as_bytes())
}
