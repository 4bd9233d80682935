//! Scoring a flight's manoeuvres, the document `vrft eval` prints and `vrft.eval` returns: the
//! doublets, pulses and 3-2-1-1s of a log (or the spans given), each scored with J_M and J_r
//! (METHOD §8) on the deviation from its trim, with the mean per axis (the paper's Table 5).
//! Yaw set-point manoeuvres are scored too, on the wrapped heading error, when the log has the
//! heading and its set-point.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::log::ReadOptions;
use crate::report::{EvalReport, FlyingController};
use crate::signals::Channel;
use crate::vrft::eval::{evaluate_spans, evaluate_with_yaw};
use crate::vrft::ReferenceModel;
use crate::window::detect::DetectOptions;

/// What to score, as the user gives it (the flags of `vrft eval`, the keywords of `vrft.eval`).
/// [`EvalRequest::default`] is the CLI's defaults.
#[derive(Clone, Debug)]
pub struct EvalRequest {
    /// Outer reference model `W,ZETA[,DELAY]` the response is scored against.
    pub outer: String,
    /// Custom discrete outer model `NUM/DEN` (overrides `outer`).
    pub outer_tf: Option<String>,
    /// The yaw loop's outer model `W,ZETA[,DELAY]` (yaw set-point manoeuvres are scored against
    /// it when the log has `yaw` and `yaw_sp`).
    pub yaw_outer: String,
    /// Seconds added after each manoeuvre.
    pub tail: f64,
    /// The controller that was flying, when the log does not say: a `vrft tune` JSON.
    pub gains: Option<PathBuf>,
    /// `[AXIS:]START:END` spans to score instead of the detected manoeuvres.
    pub windows: Vec<String>,
    /// Vehicle and topic instance to read (and where to report progress).
    pub read: ReadOptions,
}

impl Default for EvalRequest {
    fn default() -> Self {
        EvalRequest {
            outer: "10,0.7".into(),
            outer_tf: None,
            yaw_outer: "2,0.8".into(),
            tail: 0.0,
            gains: None,
            windows: Vec::new(),
            read: ReadOptions::default(),
        }
    }
}

/// Reads a flight and scores its manoeuvres: the eval document (render it with
/// [`crate::report::render_eval`]).
///
/// # Errors
/// A bad option, an unreadable log or gains file, streams too slow for M_o, or nothing to score
/// (each message names the file).
pub fn evaluate(file: &Path, r: &EvalRequest) -> anyhow::Result<EvalReport> {
    if !(r.tail.is_finite() && r.tail >= 0.0) {
        anyhow::bail!("--tail {} must be a number of seconds ≥ 0", r.tail);
    }
    let needed = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollSp,
        Channel::PitchSp,
    ];
    let spec = crate::pipeline::reference_spec(&r.outer, r.outer_tf.as_deref(), "--outer")?;
    let given = match &r.gains {
        Some(p) => Some((
            format!("--gains {}", p.display()),
            crate::sim::read_gains(p)?,
        )),
        None => None,
    };
    let needs = crate::pipeline::needs_of(None, Some(&spec));
    let loaded = crate::pipeline::load(file, &needed, Some(needs), &r.read)?;
    if let Some(why) = &loaded.outer_refusal {
        // the same rule as tune's: M_o cannot be followed on streams too slow for it
        anyhow::bail!(
            "cannot evaluate `{}`: the doublets cannot be scored against M_o: {why}",
            file.display()
        );
    }
    let s = &loaded.signals;
    let mo = spec.build(s.ts).context("--outer reference model")?;
    let opts = DetectOptions {
        tail_s: r.tail,
        ..DetectOptions::default()
    };
    let yaw_mo = match s.has_yaw() && s.has(Channel::YawSp) {
        true => Some(ReferenceModel::parse_spec(&r.yaw_outer, s.ts).context("--yaw-outer")?),
        false => None,
    };
    let e = if r.windows.is_empty() {
        evaluate_with_yaw(s, &mo, yaw_mo.as_ref(), &opts)
    } else {
        let spans = r
            .windows
            .iter()
            .map(|t| crate::window::parse_manual(t, s))
            .collect::<Result<Vec<_>, _>>()?;
        evaluate_spans(s, &mo, &spans, r.tail)
    }
    .with_context(|| format!("cannot evaluate `{}`", file.display()))?;
    let mut report = EvalReport::new(&e, s, &mo, &loaded.warnings);
    let logged = crate::log::logged_controller(loaded.autopilot, &loaded.params)
        .and_then(|c| c.gains)
        .map(|g| ("log".to_string(), g));
    report.controller = given
        .or(logged)
        .map(|(src, g)| FlyingController::new(src, &g));
    Ok(report)
}
