//! A tuning judged before it is written (METHOD §11-§13): the manual pair or the choice among
//! candidates, the plant model, the prediction of the tuned gains and of the log's controller,
//! and every check the result fails.

use super::choose::{
    assess, choose_with, outer_models, Candidate, Choice, Context, Grid, Lane, RollPitch,
};
use super::doublets::{predict, Prediction};
use super::gate::{Check, MIN_DELAY_MARGIN};
use super::plant::{self, PlantModel};
use crate::signals::Signals;
use crate::vrft::cascade::{InnerFit, Prepared};
use crate::vrft::{ControllerClass, Gains, TuneError, TuneOptions, TuneResult};

/// How the reference models are set.
#[derive(Clone, Debug, PartialEq)]
pub enum Selection {
    /// The paper's manual mode: the options' `inner` and `outer`.
    Manual,
    /// METHOD §13: the best admissible candidate of the grid.
    Choose(Grid),
}

/// The log's controller, when known.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Baseline {
    /// Its gains.
    pub gains: Gains,
    /// Its derivative form.
    pub class: ControllerClass,
}

/// What the choice found, for the report.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ChoiceSummary {
    /// Pairs of reference models in the grid.
    pub pairs: usize,
    /// Candidates tuned (pairs plus constrained fits).
    pub candidates: usize,
    /// Admissible candidates.
    pub admissible: usize,
    /// The chosen candidate (`--inner … --outer …`), None when none was admissible.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chosen: Option<String>,
    /// The chosen one's constrained fit flag.
    pub constrained: bool,
    /// The runner-up and its predicted J_r.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub runner_up: Option<RunnerUp>,
    /// When none was admissible: the closest candidates and the checks each failed.
    pub closest: Vec<Closest>,
}

/// The second-best admissible candidate.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RunnerUp {
    /// `--inner … --outer …`.
    pub label: String,
    /// Its predicted mean J_r, rad².
    pub j_r: f64,
}

/// A candidate close to admissible, and what it failed.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Closest {
    /// `--inner … --outer …`.
    pub label: String,
    /// The checks it failed.
    pub failed: Vec<String>,
}

/// A tuning of one lane (roll/pitch, or yaw: [`super::yaw::YawJudged`]) with its prediction
/// and checks.
#[derive(Clone, Debug)]
pub struct Judged<L: Lane = RollPitch> {
    /// The tuning (the chosen candidate's, or the closest one when none was admissible).
    pub result: L::Result,
    /// The plant model, or why there is none.
    pub plant: Result<L::Plant, String>,
    /// The prediction of the tuned gains.
    pub prediction: Option<L::Prediction>,
    /// The prediction of the log's controller, against the same M_o.
    pub baseline: Option<L::Prediction>,
    /// The choice, when the models were chosen.
    pub choice: Option<ChoiceSummary>,
    /// Every check the result fails (empty: safe to fly as far as vrft can tell).
    pub failed: Vec<Check>,
    /// For roll/pitch, the yaw loop when it was tuned (its checks are in its own `failed`);
    /// nothing for yaw.
    pub yaw: L::Alongside,
}

impl Judged {
    /// Why the gate refuses the result, for its error message: one line per failed check, the
    /// closest candidates when none was admissible, and what to try (from the identified plant);
    /// `None` when every check passed. `vrft tune` and `vrft.tune` wrap it in their own words.
    pub fn refusal(&self) -> Option<String> {
        let yaw_failed = self.yaw.as_ref().map_or(&[][..], |y| y.failed.as_slice());
        if self.failed.is_empty() {
            return self.yaw.as_ref().and_then(super::yaw::YawJudged::refusal);
        }
        let mut list: Vec<String> = self.failed.iter().map(|c| format!("  - {c}")).collect();
        list.extend(yaw_failed.iter().map(|c| format!("  - yaw: {c}")));
        let closest = self.choice.as_ref().map_or(String::new(), |c| {
            let mut s = format!(
                "\nno admissible candidate among {} ({} pairs of reference models); the closest:",
                c.candidates, c.pairs
            );
            for x in &c.closest {
                s.push_str(&format!("\n  {}: {}", x.label, x.failed.join("; ")));
            }
            s
        });
        let advice = super::gate::advice(&self.failed, self.plant.as_ref().ok());
        Some(format!("{}{closest}\n{advice}", list.join("\n")))
    }

    /// Every failed check, roll/pitch then yaw (`yaw: …`), as the gate counts and prints them.
    pub fn all_failed(&self) -> Vec<String> {
        let mut out: Vec<String> = self.failed.iter().map(ToString::to_string).collect();
        if let Some(y) = &self.yaw {
            out.extend(y.failed.iter().map(|c| format!("yaw: {c}")));
        }
        out
    }
}

/// Tunes `s` with `opts` as `selection` says, fits the plant model on the same windows and judges
/// the result.
///
/// # Errors
/// [`TuneError`] as [`crate::vrft::tune`].
pub fn tune_judged(
    s: &Signals,
    opts: &TuneOptions,
    selection: &Selection,
    baseline: Option<Baseline>,
) -> Result<Judged, TuneError> {
    let prepared = Prepared::new(s, opts)?;
    let fit_plant = || {
        plant::fit(s, prepared.windows(), opts.discard, opts.instrument).map_err(|e| e.to_string())
    };
    // the manual pair is tuned beside the plant model's fit (neither reads the other); the
    // choice's outer models (their shared moments) are made while the plant model is fitted
    let mut manual = None;
    let (plant, outer) = match selection {
        Selection::Manual => {
            let (plant, pair) =
                crate::parallel::join(fit_plant, || tune_manual(&prepared, opts, s.ts));
            manual = Some(pair);
            (plant, Vec::new())
        }
        Selection::Choose(grid) => std::thread::scope(|sc| {
            let h = sc.spawn(fit_plant);
            let outer = outer_models(&prepared, &grid.outer);
            (h.join().unwrap_or_else(|_| fit_plant()), outer)
        }),
    };
    let logged = baseline.map(|b| b.gains);
    let predict_baseline = |mo: &crate::vrft::ReferenceModel| {
        let (p, b) = (plant.as_ref().ok()?, baseline?);
        Some(predict(
            p,
            &b.gains,
            b.class,
            mo,
            super::closed_loop::DM_MAX,
        ))
    };
    match selection {
        Selection::Manual => {
            let (result, why) = manual.unwrap_or_else(|| tune_manual(&prepared, opts, s.ts))?;
            let cx: Context = Context::new(&plant, None, logged.as_ref());
            let (prediction, failed) =
                assess(&result, why.as_deref(), &cx, super::closed_loop::DM_MAX);
            let prediction = prediction.map(|p| with_interval(p, cx.plant, &result));
            let baseline = predict_baseline(&result.outer);
            Ok(Judged {
                result,
                plant,
                prediction,
                baseline,
                choice: None,
                failed,
                yaw: None,
            })
        }
        Selection::Choose(grid) => {
            let default_mo = crate::vrft::ReferenceModel::second_order(10.0, 0.7, 0, s.ts)
                .map_err(|source| TuneError::Reference {
                    which: "outer",
                    source,
                })?;
            let base_for_choice = predict_baseline(&default_mo);
            let cx = Context::new(&plant, base_for_choice.as_ref(), logged.as_ref());
            let choice = choose_with(&prepared, grid, &outer, &cx)?;
            let (choice, c) = settle(&prepared, choice, &cx)?;
            let baseline = predict_baseline(&c.result.outer);
            Ok(Judged {
                result: c.result,
                plant,
                prediction: c.prediction,
                baseline,
                choice: Some(summarise(&choice)),
                failed: c.failed,
                yaw: None,
            })
        }
    }
}

/// At most this many of the ranked candidates are tuned in full before the choice gives up on
/// the admissible ones failing their full tuning.
pub const MAX_FULL_TUNES: usize = 4;

/// The chosen pair tuned in full (the cross-term test and the intervals of METHOD §14) and
/// judged again on what is written; when that fails, the next ranked candidate (at most
/// [`MAX_FULL_TUNES`]), each failed one marked with the checks it failed. None admissible: the
/// closest candidate, tuned in full, with what it fails.
fn settle(
    prepared: &Prepared,
    mut choice: Choice,
    cx: &Context,
) -> Result<(Choice, Candidate), TuneError> {
    let full = |c: &Candidate| -> Result<Candidate, TuneError> {
        let (mi, mo) = (c.result.inner.clone(), c.result.outer.clone());
        let (result, why) = tune_pair(prepared, &mi, mo, c.constrained)?;
        let (prediction, failed) = assess(&result, why.as_deref(), cx, super::closed_loop::DM_MAX);
        Ok(Candidate {
            prediction: prediction.map(|p| with_interval(p, cx.plant, &result)),
            result,
            failed,
            ..c.clone()
        })
    };
    let ranked = std::mem::take(&mut choice.ranked);
    let mut first_failure = None;
    for (k, &i) in ranked.iter().take(MAX_FULL_TUNES).enumerate() {
        let c = full(&choice.candidates[i])?;
        if c.failed.is_empty() {
            choice.chosen = Some(i);
            choice.runner_up = ranked.get(k + 1).copied();
            choice.ranked = ranked[k..].to_vec();
            if let Some(j) = choice.runner_up {
                exact_outer(prepared, &mut choice.candidates[j], cx);
            }
            return Ok((choice, c));
        }
        choice.candidates[i].failed.clone_from(&c.failed);
        first_failure.get_or_insert(c);
    }
    choice.chosen = None;
    choice.runner_up = None;
    if let Some(c) = first_failure {
        return Ok((choice, c));
    }
    let best = choice
        .closest(1)
        .first()
        .map(|c| (c.inner, c.outer, c.constrained));
    let i = choice
        .candidates
        .iter()
        .position(|c| Some((c.inner, c.outer, c.constrained)) == best)
        .ok_or(TuneError::NoExcitation)?;
    let c = full(&choice.candidates[i])?;
    Ok((choice, c))
}

/// The candidate's outer gain fitted again on the blocks of its virtual rate set-point (the
/// choice's shared outer fits sum Σ y ζᵀ in another order) and its prediction made again, so that
/// the runner-up's J_r in the report is that of [`Prepared::outer`] to the last digit. Left as it
/// is when the refit changes what it fails (it cannot, but for rounding at a threshold).
fn exact_outer(prepared: &Prepared, c: &mut Candidate, cx: &Context) {
    let g = &c.result.gains;
    let fit = InnerFit {
        model: c.result.inner.clone(),
        p: g.inner_p,
        i: g.inner_i,
        d: g.inner_d,
        loops: Vec::new(),
        warnings: Vec::new(),
        fixed: Vec::new(),
    };
    let Ok(ri) = prepared.rate_setpoint(&fit) else {
        return;
    };
    let Ok(Ok(k)) = prepared.outer(&ri, &c.result.outer).map(|o| o.p) else {
        return;
    };
    let mut result = c.result.clone();
    result.gains.outer_p = Some(k);
    let (prediction, failed) = assess(&result, None, cx, MIN_DELAY_MARGIN);
    if failed == c.failed {
        c.result = result;
        c.prediction = prediction;
    }
}

/// The prediction with the interval of its J_r from the gains' covariance, when both exist.
fn with_interval(mut p: Prediction, plant: Option<&PlantModel>, r: &TuneResult) -> Prediction {
    if let (true, Some(m), Some(iv), Some(g)) = (
        p.margins.stable,
        plant,
        r.intervals.as_ref(),
        r.gains.to_gains(),
    ) {
        p.j_r_interval =
            super::doublets::j_r_interval(m, &g, r.controller, &r.outer, &iv.covariance);
    }
    p
}

/// The options' pair of reference models tuned in full ([`tune_pair`]).
fn tune_manual(
    prepared: &Prepared,
    opts: &TuneOptions,
    ts: f64,
) -> Result<(TuneResult, Option<String>), TuneError> {
    let (mi, mo) = crate::vrft::cascade::build_models(opts, ts)?;
    tune_pair(prepared, &mi, mo, false)
}

/// One pair tuned in full (inner fit, plain or constrained; outer loop with its cross-term test;
/// the intervals of METHOD §14), and why the outer loop is undefined when it is.
fn tune_pair(
    prepared: &Prepared,
    mi: &crate::vrft::ReferenceModel,
    mo: crate::vrft::ReferenceModel,
    constrained: bool,
) -> Result<(TuneResult, Option<String>), TuneError> {
    let (inner, outer) = prepared.inner_and_outer(mi, &mo, constrained)?;
    let why = outer.p.as_ref().err().cloned();
    let intervals = prepared.intervals(&inner, &outer, &mo);
    let mut result = prepared.finish(inner, outer, mo);
    result.attach_intervals(intervals);
    Ok((result, why))
}

/// What the choice found, for the report (either lane).
pub(super) fn summarise<L: Lane>(c: &Choice<L>) -> ChoiceSummary {
    let chosen = c.chosen.map(|i| &c.candidates[i]);
    ChoiceSummary {
        pairs: c.pairs,
        candidates: c.candidates.len(),
        admissible: c.admissible(),
        chosen: chosen.map(|x| x.label()),
        constrained: chosen.is_some_and(|x| x.constrained),
        runner_up: c.runner_up.map(|i| RunnerUp {
            label: c.candidates[i].label(),
            j_r: c.candidates[i].j_r(),
        }),
        closest: if chosen.is_some() {
            Vec::new()
        } else {
            c.closest(3)
                .iter()
                .map(|x| Closest {
                    label: x.label(),
                    failed: x.failed.iter().map(ToString::to_string).collect(),
                })
                .collect()
        },
    }
}
