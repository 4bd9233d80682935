//! The verdict of a tune: fly or not, each check of METHOD §13 passed or failed, and
//! the predicted doublets of the log's controller next to the tuned one's ("log's controller →
//! tuned"). Data only; the table lines are rendered here for `tune` and `report`.

use super::document::{Block, Section, Table};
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
    // "0.1550 ± 0.0040" when the tuned J_r carries its interval
    let jr = |p: &Prediction| match p.j_r_interval {
        Some([lo, hi]) if p.j_r().is_finite() => format!("{} ± {:.4}", f(p.j_r()), (hi - lo) / 2.0),
        _ => f(p.j_r()),
    };
    match base {
        Some(b) => format!(
            "predicted, log's controller → tuned: J_r {} → {}, J_r_tail {} → {}, J_M {} → {}, GM {} → {}, DM {} → {} samples, peak |u| {:.2} → {:.2}{}",
            f(b.j_r()), jr(t), f(b.j_r_tail()), f(t.j_r_tail()), f(b.j_m()), f(t.j_m()),
            gm(b), gm(t), dm(b), dm(t), b.peak_u(), t.peak_u(),
            if crate::predict::choose::comparable(b) {
                ""
            } else {
                " (the log's controller is predicted past the moment limit: it flies clipped, slower than its linear prediction)"
            }
        ),
        None => format!(
            "predicted (the log's controller is unknown): J_r {}, J_r_tail {}, J_M {}, GM {}, DM {} samples, peak |u| {:.2}",
            jr(t), f(t.j_r_tail()), f(t.j_m()), gm(t), dm(t), t.peak_u()
        ),
    }
}

/// One check of METHOD §13 as the verdict lists it: passed or failed, with its number.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct CheckRow {
    /// What is checked (`outer loop defined`, `gain margin`, …).
    pub check: &'static str,
    /// None when it could not be evaluated (no prediction, or no log's controller to compare).
    pub passed: Option<bool>,
    /// The measured number, in words.
    pub value: String,
    /// The limit it is held to.
    pub limit: String,
}

fn failed_any(v: &Verdict, names: &[&str]) -> bool {
    v.failed.iter().any(|c| names.contains(&c.name()))
}

/// Every check of the gate, passed or failed, with its number: the verdict's table in `report`
/// and the `checks:` lines of `tune`. `gains` are the tuned gains the checks were applied to.
pub(crate) fn check_rows(
    v: &Verdict,
    prediction: &PredictionReport,
    gains: &super::GainsReport,
    chosen: bool,
) -> Vec<CheckRow> {
    let row = |check, passed, value: String, limit: &str| CheckRow {
        check,
        passed,
        value,
        limit: limit.to_string(),
    };
    let mut diag: Vec<f64> = [
        Some(gains.inner_p),
        Some(gains.inner_i),
        Some(gains.inner_d),
    ]
    .into_iter()
    .chain([gains.outer_p])
    .flatten()
    .flat_map(|m| [m[0][0], m[1][1]])
    .collect();
    diag.sort_by(f64::total_cmp);
    let mut out = vec![
        row(
            "outer loop defined",
            Some(!failed_any(v, &["outer_undefined"])),
            if gains.outer_p.is_some() {
                "defined"
            } else {
                "undefined"
            }
            .into(),
            "defined",
        ),
        row(
            "diagonal gains positive",
            Some(!failed_any(v, &["negative_gain"])),
            diag.first()
                .map_or("-".into(), |x| format!("smallest {x:.4e}")),
            "> 0 (K_D ≥ 0 in a constrained fit)",
        ),
        row(
            "plausible against the log",
            Some(!failed_any(v, &["implausible", "cross_term"])),
            if failed_any(v, &["implausible", "cross_term"]) {
                "see the failed checks".into()
            } else {
                "within 1/20..20x, cross terms below their diagonal".into()
            },
            "1/20..20x the log's; |cross| ≤ |diagonal|",
        ),
    ];
    let Some(t) = &prediction.tuned else {
        out.push(row(
            "predicted",
            Some(false),
            "no plant model".into(),
            "a plant model",
        ));
        return out;
    };
    let m = &t.margins;
    let stable = m.stable.then_some(());
    out.push(row(
        "predicted stable",
        Some(m.stable),
        format!("ρ = {:.4}", m.rho),
        "ρ < 1",
    ));
    out.push(row(
        "gain margin",
        stable.map(|_| !failed_any(v, &["gain_margin"])),
        stable.map_or("-".into(), |_| format!("{:.2}", m.gain_margin)),
        "≥ 2.5 (20 means at least 20)",
    ));
    out.push(row(
        "delay margin",
        stable.map(|_| !failed_any(v, &["delay_margin"])),
        m.delay_margin
            .map_or("-".into(), |d| format!("{d} samples")),
        "≥ 5 samples",
    ));
    out.push(row(
        "peak moment command",
        Some(!failed_any(v, &["saturation"])),
        format!("{:.2} of the limit", t.peak_u()),
        "≤ 0.9",
    ));
    out.push(better_row(v, t, prediction.log_controller.as_ref(), chosen));
    out
}

/// The row comparing the tuned prediction with the log's controller's.
fn better_row(v: &Verdict, t: &Prediction, log: Option<&Prediction>, chosen: bool) -> CheckRow {
    let row = |check, passed, value: String, limit: &str| CheckRow {
        check,
        passed,
        value,
        limit: limit.to_string(),
    };
    match log {
        Some(b) if !crate::predict::choose::comparable(b) => row(
            "better than the log's controller",
            None,
            format!(
                "J_r_tail {:.4}; the log's controller is predicted past the moment limit (peak |u| {:.2}), so it flies clipped, not as predicted, and is no bar",
                t.j_r_tail(),
                b.peak_u()
            ),
            "below the log's, when its prediction is within the limit",
        ),
        Some(b) => {
            let better = t.j_r_tail() < b.j_r_tail() && !failed_any(v, &["not_better"]);
            row(
                "better than the log's controller",
                // a check of the choice only; the manual mode shows it without judging
                (chosen || better).then_some(better),
                format!("J_r_tail {:.4} against {:.4}", t.j_r_tail(), b.j_r_tail()),
                if chosen {
                    "below the log's"
                } else {
                    "below the log's (a check of the choice only)"
                },
            )
        }
        None => row(
            "better than the log's controller",
            None,
            format!("J_r_tail {:.4}; the log's controller is unknown", t.j_r_tail()),
            "below the log's, when known",
        ),
    }
}

/// `passed`, `FAILED` or `not judged`.
pub fn outcome(passed: Option<bool>) -> &'static str {
    match passed {
        Some(true) => "passed",
        Some(false) => "FAILED",
        None => "not judged",
    }
}

/// The one-line verdict of a tune report: `fly — every check passed` or `do not fly — …`.
pub(crate) fn headline(r: &super::TuneReport) -> String {
    match &r.checks {
        Some(v) if v.fly => "fly — every check passed".into(),
        Some(v) => {
            let names: Vec<&str> = v.failed.iter().map(Check::name).collect();
            format!(
                "do not fly — {} check(s) failed ({}){}",
                v.failed.len(),
                names.join(", "),
                if v.allow_unsafe {
                    "; written only because of --allow-unsafe"
                } else {
                    ""
                }
            )
        }
        None => "not judged".into(),
    }
}

/// The report's opening section: the verdict of each tuning (fly or not), every check passed or
/// failed with its number, the chosen models, and the predicted doublets of the log's
/// controller next to the tuned ones.
pub fn section(modes: &[(&str, Result<&super::TuneReport, &str>)]) -> Section {
    let mut sec = Section::new("verdict", "Verdict");
    let mut lines = Vec::new();
    for (name, m) in modes {
        lines.push(match m {
            Ok(r) => format!("{name}: {}", headline(r)),
            Err(e) => format!("{name}: do not fly — not tuned: {e}"),
        });
    }
    sec.blocks.push(Block::List(lines));
    let tuned: Vec<(&str, &super::TuneReport)> = modes
        .iter()
        .filter_map(|(n, m)| m.as_ref().ok().map(|r| (*n, *r)))
        .collect();
    if tuned.is_empty() {
        return sec;
    }
    sec.blocks.push(Block::Table(checks_table(&tuned)));
    sec.blocks.push(Block::Table(prediction_table(&tuned)));
    let choice: Vec<String> = tuned
        .iter()
        .filter_map(|(n, r)| r.choice.as_ref().map(|c| choice_line(n, c)))
        .collect();
    if choice.is_empty() {
        sec.para("The reference models were given (`--inner`/`--outer`, the paper's manual mode); the same checks apply.");
    } else {
        sec.blocks
            .push(Block::Heading("The chosen reference models".into()));
        sec.blocks.push(Block::List(choice));
    }
    sec.para("vrft writes gains (`vrft tune`) only when every check passed, unless `--allow-unsafe`. The predictions are those of the plant model fitted on the same windows (METHOD §11-§12): the doublets `vrft validate` flies, from rest.");
    sec
}

fn choice_line(name: &str, c: &ChoiceSummary) -> String {
    let runner = c.runner_up.as_ref().map_or(String::new(), |r| {
        format!("; runner-up `{}` (predicted J_r {:.4})", r.label, r.j_r)
    });
    match &c.chosen {
        Some(l) => format!(
            "{name}: `{l}`, {} of {} candidates admissible ({} pairs){runner}",
            c.admissible, c.candidates, c.pairs
        ),
        None => {
            let closest: Vec<String> = c
                .closest
                .iter()
                .map(|x| format!("`{}` ({})", x.label, x.failed.join("; ")))
                .collect();
            format!(
                "{name}: none of {} candidates admissible ({} pairs); the closest: {}",
                c.candidates,
                c.pairs,
                closest.join(", ")
            )
        }
    }
}

fn checks_table(tuned: &[(&str, &super::TuneReport)]) -> Table {
    let mut header = vec!["check".to_string(), "limit".to_string()];
    header.extend(tuned.iter().map(|(n, _)| n.to_string()));
    let per: Vec<Vec<CheckRow>> = tuned
        .iter()
        .map(|(_, r)| match (&r.checks, &r.prediction) {
            (Some(v), Some(p)) => check_rows(v, p, &r.gains, r.choice.is_some()),
            _ => Vec::new(),
        })
        .collect();
    let longest = per
        .iter()
        .max_by_key(|v| v.len())
        .cloned()
        .unwrap_or_default();
    let rows = longest
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut row = vec![c.check.to_string(), c.limit.clone()];
            row.extend(per.iter().map(|v| {
                v.get(i).map_or("-".into(), |x| {
                    format!("{}: {}", outcome(x.passed), x.value)
                })
            }));
            row
        })
        .collect();
    Table {
        caption: "Every check of the gate (METHOD §13), passed or failed, with its number".into(),
        header,
        rows,
        numeric: Vec::new(),
    }
}

fn prediction_table(tuned: &[(&str, &super::TuneReport)]) -> Table {
    let log = tuned
        .iter()
        .find_map(|(_, r)| r.prediction.as_ref()?.log_controller.clone());
    let mut header = vec!["predicted".to_string(), "log's controller".to_string()];
    header.extend(tuned.iter().map(|(n, _)| format!("tuned {n}")));
    let cols: Vec<Option<Prediction>> = std::iter::once(log)
        .chain(
            tuned
                .iter()
                .map(|(_, r)| r.prediction.as_ref().and_then(|p| p.tuned.clone())),
        )
        .collect();
    type Get = fn(&Prediction) -> String;
    let quantities: [(&str, Get); 7] = [
        ("J_r, rad² (mean of the axes)", |p| {
            format!("{:.4}", p.j_r())
        }),
        ("J_r_tail, rad²", |p| format!("{:.4}", p.j_r_tail())),
        ("J_M, rad²", |p| format!("{:.4}", p.j_m())),
        ("spectral radius ρ", |p| format!("{:.4}", p.margins.rho)),
        ("gain margin", |p| {
            if p.margins.stable {
                format!("{:.2}", p.margins.gain_margin)
            } else {
                "unstable".into()
            }
        }),
        ("delay margin, samples", |p| {
            p.margins.delay_margin.map_or("-".into(), |d| d.to_string())
        }),
        ("peak |u|, of the limit", |p| format!("{:.2}", p.peak_u())),
    ];
    let rows = quantities
        .iter()
        .map(|(name, get)| {
            let mut row = vec![name.to_string()];
            row.extend(
                cols.iter()
                    .map(|c| c.as_ref().map_or("unknown".into(), get)),
            );
            row
        })
        .collect();
    Table {
        caption: "Predicted doublets (plant model): the log's controller next to the tuned gains"
            .into(),
        header,
        rows,
        numeric: vec![false, true, true, true],
    }
}
