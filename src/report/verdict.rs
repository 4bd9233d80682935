//! The verdict of a tune: fly or not, each check of METHOD §13 passed or failed, and
//! the predicted doublets of the log's controller next to the tuned one's ("log's controller →
//! tuned"). Data only; the table lines are rendered here for `tune` and `report`.

use crate::predict::judge::{ChoiceSummary, Judged};
use crate::predict::{Check, PlantReport, Prediction};

/// What the JSON carries under `prediction`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PredictionReport {
    /// The tuned gains on the plant model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tuned: Option<Prediction>,
    /// The log's controller on the same model, when its gains are known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_controller: Option<Prediction>,
}

/// Whether the result may be flown, as far as vrft can tell (`checks`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// True when every check passed.
    pub fly: bool,
    /// The checks that failed.
    pub failed: Vec<Check>,
    /// True when the result was written anyway with `--allow-unsafe`.
    pub allow_unsafe: bool,
}

/// The prediction, plant, choice and verdict of a judged tune.
#[derive(Clone, Debug, PartialEq)]
pub struct Judgement {
    /// `plant`.
    pub plant: Option<PlantReport>,
    /// `prediction`.
    pub prediction: PredictionReport,
    /// `choice`.
    pub choice: Option<ChoiceSummary>,
    /// `checks`.
    pub verdict: Verdict,
}

impl Judgement {
    /// From a judged tune.
    pub fn new(j: &Judged, allow_unsafe: bool) -> Judgement {
        Judgement {
            plant: j.plant.as_ref().ok().map(PlantReport::new),
            prediction: PredictionReport {
                tuned: j.prediction.clone(),
                log_controller: j.baseline.clone(),
            },
            choice: j.choice.clone(),
            verdict: Verdict {
                fly: j.failed.is_empty(),
                failed: j.failed.clone(),
                allow_unsafe,
            },
        }
    }
}

fn ms(x: f64) -> String {
    if x.is_finite() {
        format!("{:.1} ms", x * 1e3)
    } else {
        "unknown".into()
    }
}

/// The lines of the verdict for the terminal table: verdict, checks, the side-by-side
/// prediction, the choice and the plant model.
pub fn lines(j: &Judgement) -> Vec<String> {
    let mut out = Vec::new();
    let v = &j.verdict;
    out.push(if v.fly {
        "verdict: fly — every check passed (defined, positive gains, predicted stable, GM ≥ 2.5, DM ≥ 5, no saturation, plausible against the log)".to_string()
    } else if v.allow_unsafe {
        format!("verdict: DO NOT FLY — {} check(s) failed, written only because of --allow-unsafe:", v.failed.len())
    } else {
        format!("verdict: do not fly — {} check(s) failed:", v.failed.len())
    });
    out.extend(v.failed.iter().map(|c| format!("  failed: {c}")));
    if let Some(t) = &j.prediction.tuned {
        out.push(side_by_side(j.prediction.log_controller.as_ref(), t));
    }
    if let Some(c) = &j.choice {
        out.push(match &c.chosen {
            // the label names a constrained fit itself
            Some(l) => format!(
                "chosen models: {l} — {} of {} candidates admissible ({} pairs)",
                c.admissible, c.candidates, c.pairs
            ),
            None => format!(
                "no admissible candidate among {} ({} pairs); closest:",
                c.candidates, c.pairs
            ),
        });
        if let Some(r) = &c.runner_up {
            out.push(format!(
                "runner-up: {} (predicted J_r {:.4})",
                r.label, r.j_r
            ));
        }
        for x in &c.closest {
            out.push(format!("  {}: {}", x.label, x.failed.join("; ")));
        }
    }
    if let Some(p) = &j.plant {
        out.push(format!(
            "plant model: delay {} samples, motor lag roll {} / pitch {}, one-step residual RMS {:.3e} rad/s",
            p.delay_samples,
            ms(p.motor_lag_s[0]),
            ms(p.motor_lag_s[1]),
            p.residual_rms
        ));
    }
    out
}

/// "log's controller → tuned: J_r 0.179 → 0.161, …" (tuned alone when the log's is unknown).
pub fn side_by_side(base: Option<&Prediction>, t: &Prediction) -> String {
    let gm = |p: &Prediction| {
        if p.margins.stable {
            format!("{:.1}", p.margins.gain_margin)
        } else {
            "unstable".into()
        }
    };
    let dm = |p: &Prediction| p.margins.delay_margin.map_or("-".into(), |d| d.to_string());
    let f = |x: f64| {
        if x.is_finite() {
            format!("{x:.4}")
        } else {
            "-".into()
        }
    };
    match base {
        Some(b) => format!(
            "predicted, log's controller → tuned: J_r {} → {}, J_r_tail {} → {}, J_M {} → {}, GM {} → {}, DM {} → {} samples, peak |u| {:.2} → {:.2}",
            f(b.j_r()), f(t.j_r()), f(b.j_r_tail()), f(t.j_r_tail()), f(b.j_m()), f(t.j_m()),
            gm(b), gm(t), dm(b), dm(t), b.peak_u(), t.peak_u()
        ),
        None => format!(
            "predicted (the log's controller is unknown): J_r {}, J_r_tail {}, J_M {}, GM {}, DM {} samples, peak |u| {:.2}",
            f(t.j_r()), f(t.j_r_tail()), f(t.j_m()), gm(t), dm(t), t.peak_u()
        ),
    }
}
