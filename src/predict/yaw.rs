//! The yaw loop judged before it is written (METHOD §11-§14 for the yaw cascade): a SISO ARX
//! model of the yaw-rate loop fitted on the yaw windows by IV (the roll/pitch model's form with
//! one axis), the closed loop of a yaw gain set on it (the 2x2 closed loop of
//! [`super::closed_loop`] with the same yaw loop on both axes, so its spectral radius, margins
//! and responses are the yaw loop's), the predicted yaw doublet, the same safety checks as roll
//! and pitch, and the choice of the yaw reference models on the yaw grid ([`yaw_grid`]).

use nalgebra::DMatrix;

pub use super::choose::Yaw;
use super::choose::{assess, candidates, Choice, Context, Grid, Lane, Spec, Tuner};
use super::closed_loop::{margins, ClosedLoop, Margins, DM_MAX};
use super::doublets::{delta_interval, response, TAIL_S};
use super::gate::{implausible, negative, outer_undefined, Check};
use super::judge::{summarise, Judged, Selection};
use super::plant::{best_delay, instants, scaled_solve, PlantError, PlantModel, INSTRUMENT_LAGS};
use crate::signals::{Channel, Signals};
use crate::sim::{experiment_rng, Experiment};
use crate::units::Seconds;
use crate::vrft::controller::{ControllerClass, Gains, Mat2, YawGains};
use crate::vrft::yaw::{continuous_view, YawInner, YawOuter, YawPrepared, YawResult};
use crate::vrft::{Instrument, ReferenceModel, TuneError, TuneOptions};
use crate::window::Window;

/// The yaw grid's inner ω, rad/s: yaw is driven by the rotors' drag torque, an order of
/// magnitude weaker than the roll/pitch moment, so its loops are slower.
pub const YAW_INNER_OMEGA: [f64; 7] = [4.0, 6.0, 8.0, 10.0, 15.0, 20.0, 30.0];
/// The yaw grid's outer ω, rad/s.
pub const YAW_OUTER_OMEGA: [f64; 5] = [1.0, 1.5, 2.0, 3.0, 5.0];

/// The default yaw grid: inner ω ∈ [`YAW_INNER_OMEGA`], ζ ∈ {0.7, 1}, d ∈ {0, 1}; outer
/// ω ∈ [`YAW_OUTER_OMEGA`], ζ ∈ {0.8, 1}, d = 0 (280 pairs; docs/method.md, "Yaw").
pub fn yaw_grid() -> Grid {
    Grid::product(
        &YAW_INNER_OMEGA,
        &[0.7, 1.0],
        &[0, 1],
        &YAW_OUTER_OMEGA,
        &[0.8, 1.0],
        &[0],
    )
}

/// The identified yaw-rate model `r(k+1) = a1 r(k) + a2 r(k−1) + b1 u(k−d) + b2 u(k−1−d)`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct YawPlant {
    /// Sample time, s.
    pub ts: Seconds,
    /// a1.
    pub a1: f64,
    /// a2.
    pub a2: f64,
    /// b1 (rad/s per normalised yaw moment).
    pub b1: f64,
    /// b2.
    pub b2: f64,
    /// Extra input delay d, samples.
    pub delay: usize,
    /// One-step residual RMS, rad/s.
    pub residual_rms: f64,
    /// Equations of the fit.
    pub equations: usize,
}

impl YawPlant {
    /// The model as a 2x2 plant with the yaw loop on both axes (the closed loop of
    /// [`super::closed_loop`] then has the yaw loop's eigenvalues, each twice).
    pub fn embedded(&self, instrument: Instrument) -> PlantModel {
        let d = |v: f64| Mat2::new(v, 0.0, 0.0, v);
        PlantModel {
            ts: self.ts,
            a1: d(self.a1),
            a2: d(self.a2),
            b1: d(self.b1),
            b2: d(self.b2),
            delay: self.delay,
            residual_rms: self.residual_rms,
            equations: self.equations,
            instrument,
        }
    }

    /// The motor lag (fast time constant plus delay), s, when the poles are real in (0, 1).
    pub fn motor_lag(&self) -> Option<f64> {
        self.embedded(Instrument::Excitation).motor_lag()[0]
    }
}

/// Fits the yaw-rate model on the windows of the yaw tuning `p` (its continuous heading view,
/// each window's first `opts.discard` samples left out) for d = 0..3 and keeps the smallest
/// one-step residual (METHOD §11 with one axis: instrument ū(k) … ū(k−11) of the yaw lane, or as
/// `opts.instrument` says).
///
/// # Errors
/// [`PlantError`] when the windows are too short or the data do not determine the model.
pub fn fit_plant(p: &YawPrepared, opts: &TuneOptions) -> Result<YawPlant, PlantError> {
    let instants: Vec<usize> = instants(p.windows(), opts.discard).collect();
    best_delay(
        |d| fit_delay(p.signals(), &instants, opts.instrument, d),
        |m| m.residual_rms,
    )
}

/// The fit of one extra input delay `d` on the equation `instants`.
fn fit_delay(
    s: &Signals,
    instants: &[usize],
    instrument: Instrument,
    d: usize,
) -> Result<YawPlant, PlantError> {
    let (y, u) = (s.get(Channel::YawRate), s.get(Channel::YawCmd));
    let src = match instrument {
        Instrument::Excitation => Some(s.get(Channel::YawExc)),
        Instrument::Setpoint => Some(s.get(Channel::YawSp)),
        Instrument::Input => Some(u),
        Instrument::None => None,
    };
    let q = if src.is_some() { INSTRUMENT_LAGS } else { 4 };
    let mut big_r = DMatrix::<f64>::zeros(q, 4);
    let mut r = DMatrix::<f64>::zeros(q, 1);
    let mut zeta = vec![0.0; q];
    let mut n = 0usize;
    for &k in instants {
        let psi = [y[k], y[k - 1], u[k - d], u[k - 1 - d]];
        match src {
            Some(sv) => (0..q).for_each(|j| zeta[j] = sv[k - j]),
            None => zeta.copy_from_slice(&psi),
        }
        for (i, &z) in zeta.iter().enumerate() {
            for (j, &p) in psi.iter().enumerate() {
                big_r[(i, j)] += z * p;
            }
            r[(i, 0)] += z * y[k + 1];
        }
        n += 1;
    }
    if n < 4 * 8 {
        return Err(PlantError::TooFewEquations { equations: n });
    }
    let th = scaled_solve(&big_r, &r)?;
    let (a1, a2, b1, b2) = (th[(0, 0)], th[(1, 0)], th[(2, 0)], th[(3, 0)]);
    let ss: f64 = instants
        .iter()
        .map(|&k| {
            (a1 * y[k] + a2 * y[k - 1] + b1 * u[k - d] + b2 * u[k - 1 - d] - y[k + 1]).powi(2)
        })
        .sum();
    Ok(YawPlant {
        ts: s.ts,
        a1,
        a2,
        b1,
        b2,
        delay: d,
        residual_rms: (ss / n as f64).sqrt(),
        equations: n,
    })
}

/// The predicted yaw doublet.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct YawDoublet {
    /// Tracking cost over the segment, rad².
    pub j_r: f64,
    /// Model-matching cost against M_o, rad².
    pub j_m: f64,
    /// J_r over the segment and the 1 s after it, rad².
    pub j_r_tail: f64,
    /// Peak |u| over the segment and the tail, normalised moment.
    pub peak_u: f64,
}

/// What a yaw gain set is predicted to do.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct YawPrediction {
    /// ρ, GM, DM of the yaw loop.
    #[serde(flatten)]
    pub margins: Margins,
    /// The yaw doublet (None when unstable).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub doublet: Option<YawDoublet>,
    /// 95 % interval of J_r from the gains' covariance (delta method).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub j_r_interval: Option<[f64; 2]>,
}

impl YawPrediction {
    /// Predicted J_r (infinite when unstable).
    pub fn j_r(&self) -> f64 {
        self.doublet.map_or(f64::INFINITY, |d| d.j_r)
    }

    /// Predicted J_r_tail (infinite when unstable).
    pub fn j_r_tail(&self) -> f64 {
        self.doublet.map_or(f64::INFINITY, |d| d.j_r_tail)
    }

    /// Predicted peak |u| (0 when unstable).
    pub fn peak_u(&self) -> f64 {
        self.doublet.map_or(0.0, |d| d.peak_u)
    }
}

/// The yaw doublet `vrft validate` flies (the doublet experiment with yaw, its heading
/// set-point offset and the yaw segment), at `ts`: the set-point and the segment (first sample,
/// length).
pub fn yaw_doublet(ts: f64) -> Option<(Vec<f64>, usize, usize)> {
    let inp = Experiment::doublet()
        .with_yaw()
        .inputs(ts, &mut experiment_rng(0))
        .ok()?;
    let seg = inp.yaw_segment?;
    Some((inp.yaw_sp, seg.start, seg.len))
}

fn as_gains(g: &YawGains) -> Gains {
    Gains::diagonal(
        [g.outer_p; 2],
        [g.inner_p; 2],
        [g.inner_i; 2],
        [g.inner_d; 2],
    )
}

fn fly(
    plant: &PlantModel,
    g: &YawGains,
    class: ControllerClass,
    mo: &ReferenceModel,
) -> Option<YawDoublet> {
    let (sp, start, len) = yaw_doublet(plant.ts)?;
    let cl = ClosedLoop::new(plant, &as_gains(g), class, 1.0, 0);
    let zeros = vec![0.0; sp.len()];
    let resp = response(&cl, &[sp.clone(), zeros]);
    let model = mo.filter(&sp, 0.0);
    let tail = (TAIL_S / plant.ts).round() as usize;
    let y = &resp.att[0];
    let ms = |r: std::ops::Range<usize>, f: &dyn Fn(usize) -> f64| {
        let n = r.len().max(1) as f64;
        r.map(|k| f(k).powi(2)).sum::<f64>() / n
    };
    let r = start..start + len;
    let rt = start..(start + len + tail).min(sp.len());
    Some(YawDoublet {
        j_r: ms(r.clone(), &|k| y[k] - sp[k]),
        j_m: ms(r, &|k| y[k] - model[k]),
        j_r_tail: ms(rt.clone(), &|k| y[k] - sp[k]),
        peak_u: rt.map(|k| resp.u[0][k].abs()).fold(0.0, f64::max),
    })
}

/// Predicts the yaw gains `g` on `plant` (delay margin searched up to `dm_max`).
pub fn predict_yaw(
    plant: &YawPlant,
    g: &YawGains,
    class: ControllerClass,
    mo: &ReferenceModel,
    dm_max: usize,
) -> YawPrediction {
    let m = plant.embedded(Instrument::Excitation);
    let margins = margins(&m, &as_gains(g), class, dm_max);
    YawPrediction {
        margins,
        doublet: if margins.stable {
            fly(&m, g, class, mo)
        } else {
            None
        },
        j_r_interval: None,
    }
}

/// The 95 % interval of the predicted J_r from the 4 × 4 covariance of (K_P^I, K_I^I, K_D^I,
/// K_P^O), by the delta method as for roll and pitch (central differences, step 1 % of each
/// gain's standard deviation).
pub fn yaw_j_r_interval(
    plant: &YawPlant,
    g: &YawGains,
    class: ControllerClass,
    mo: &ReferenceModel,
    cov: &DMatrix<f64>,
) -> Option<[f64; 2]> {
    let m = plant.embedded(Instrument::Excitation);
    let j_r = |g: &YawGains| fly(&m, g, class, mo).map_or(f64::INFINITY, |d| d.j_r);
    let j = j_r(g);
    if !j.is_finite() || cov.shape() != (4, 4) {
        return None;
    }
    let moved = |k: usize, h: f64| {
        let mut m = *g;
        *[
            &mut m.inner_p,
            &mut m.inner_i,
            &mut m.inner_d,
            &mut m.outer_p,
        ][k] += h;
        j_r(&m)
    };
    let entry = |k: usize| [g.inner_p, g.inner_i, g.inner_d, g.outer_p][k];
    delta_interval(j, cov, entry, moved)
}

impl Lane for Yaw {
    type Plant = YawPlant;
    type Gains = YawGains;
    type Result = YawResult;
    type Prediction = YawPrediction;
    type Alongside = ();
    const FLAGS: [&'static str; 2] = ["--yaw-inner", "--yaw-outer"];

    /// The checks of roll and pitch on the yaw gains: none negative, each plausible against the
    /// log's yaw gains, then the outer loop defined.
    fn gain_checks(
        r: &YawResult,
        outer_why: Option<&str>,
        logged: Option<&YawGains>,
    ) -> Vec<Check> {
        let g = &r.gains;
        let vals = [
            ("K_P^O[yaw]", g.outer_p),
            ("K_P^I[yaw]", Some(g.inner_p)),
            ("K_I^I[yaw]", Some(g.inner_i)),
            ("K_D^I[yaw]", Some(g.inner_d)),
        ];
        let mut failed = Vec::new();
        for (k, (name, v)) in vals.iter().enumerate() {
            let Some(v) = *v else { continue };
            failed.extend(negative(|| name.to_string(), v));
            let logged = logged.map(|l| [l.outer_p, l.inner_p, l.inner_i, l.inner_d][k]);
            if let Some(l) = logged {
                failed.extend(implausible(|| name.to_string(), v, l));
            }
        }
        failed.extend(outer_undefined(g.outer_p.is_some(), outer_why));
        failed
    }

    fn gains(r: &YawResult) -> Option<YawGains> {
        r.gains.to_gains()
    }

    fn predict(plant: &YawPlant, g: &YawGains, r: &YawResult, dm_max: usize) -> YawPrediction {
        predict_yaw(plant, g, r.controller, &r.outer, dm_max)
    }
}

/// What a yaw result is judged against: the yaw plant model, the log's yaw controller's
/// prediction and its yaw gains.
pub type YawContext<'a> = Context<'a, Yaw>;

/// The checks of roll and pitch (METHOD §13) on a yaw result: no negative gain, the outer loop
/// defined, plausible against the log's yaw gains, predicted stable with GM ≥ 2.5, DM ≥ 5 and
/// peak |u| ≤ 0.9, and (against a comparable baseline) J_r_tail below the baseline's.
pub fn assess_yaw(
    r: &YawResult,
    outer_why: Option<&str>,
    cx: &YawContext,
    dm_max: usize,
) -> (Option<YawPrediction>, Vec<Check>) {
    assess(r, outer_why, cx, dm_max)
}

/// A yaw tuning with its prediction and checks.
pub type YawJudged = Judged<Yaw>;

impl Judged<Yaw> {
    /// Why the gate refuses the yaw result (one line per failed check, the closest yaw
    /// candidates when none was admissible, what to try); None when every check passed.
    pub fn refusal(&self) -> Option<String> {
        if self.failed.is_empty() {
            return None;
        }
        let mut s: Vec<String> = self
            .failed
            .iter()
            .map(|c| format!("  - yaw: {c}"))
            .collect();
        if let Some(c) = &self.choice {
            if c.chosen.is_none() {
                s.push(format!(
                    "no admissible yaw candidate among {} ({} pairs of yaw reference models); the closest:",
                    c.candidates, c.pairs
                ));
                s.extend(
                    c.closest
                        .iter()
                        .map(|x| format!("  {}: {}", x.label, x.failed.join("; "))),
                );
            }
        }
        let lag = self.plant.as_ref().ok().and_then(YawPlant::motor_lag);
        s.push(match lag {
            Some(t) => format!("try slower yaw models (--yaw-inner, --yaw-outer; the identified yaw motor lag is {:.0} ms), or more yaw excitation", t * 1e3),
            None => "try slower yaw models (--yaw-inner, --yaw-outer), or more yaw excitation".into(),
        });
        Some(s.join("\n"))
    }
}

impl Tuner for YawPrepared<'_> {
    type Lane = Yaw;
    type Inner = YawInner;
    type Outer = YawOuter;
    type Parts = ();
    type RateSetpoint = Vec<f64>;

    fn ts(&self) -> f64 {
        self.signals().ts
    }
    fn inner_free(&self, mi: &ReferenceModel) -> Result<YawInner, TuneError> {
        self.inner(mi)
    }
    fn has_negative(fit: &YawInner) -> bool {
        fit.gains.iter().any(|g| *g < 0.0)
    }
    fn inner_constrained(&self, mi: &ReferenceModel) -> Result<YawInner, TuneError> {
        YawPrepared::inner_constrained(self, mi)
    }
    fn outer_parts(&self, _: &ReferenceModel) {}
    fn rate_setpoint(&self, fit: &YawInner) -> Result<Vec<f64>, String> {
        YawPrepared::rate_setpoint(self, fit.gains, &fit.model)
    }
    fn outer(&self, ri: &Vec<f64>, mo: &ReferenceModel, _: &()) -> Result<YawOuter, TuneError> {
        YawPrepared::outer(self, ri, mo)
    }
    fn undefined_outer(why: String) -> YawOuter {
        YawOuter {
            p: Err(why),
            loops: Vec::new(),
        }
    }
    fn outer_why(outer: &YawOuter) -> Option<String> {
        outer.p.as_ref().err().cloned()
    }
    fn finish(&self, fit: YawInner, outer: YawOuter, mo: ReferenceModel) -> YawResult {
        YawPrepared::finish(self, fit, outer, mo)
    }
}

/// Tunes the yaw loop of `s` on the yaw `windows` with `opts` (its `inner`/`outer` the yaw
/// models in manual mode) as `selection` says, fits the yaw plant model and judges the result.
///
/// # Errors
/// [`TuneError`] when the windows are unusable or no candidate could be tuned.
pub fn tune_yaw(
    s: &Signals,
    opts: &TuneOptions,
    windows: &[Window],
    selection: &Selection,
    baseline: Option<YawGains>,
) -> Result<YawJudged, TuneError> {
    let view = continuous_view(s);
    let p = YawPrepared::new(&view, opts, windows)?;
    let plant = fit_plant(&p, opts).map_err(|e| e.to_string());
    let predict_base = |mo: &ReferenceModel| {
        let (m, b) = (plant.as_ref().ok()?, baseline?);
        Some(predict_yaw(m, &b, opts.controller, mo, DM_MAX))
    };
    let (mi, mo, constrained, choice, base_for_choice) = match selection {
        Selection::Manual => {
            let (mi, mo) = crate::vrft::cascade::build_models(opts, s.ts)?;
            (mi, mo, false, None, None)
        }
        Selection::Choose(grid) => {
            let default_mo = ReferenceModel::second_order(2.0, 0.8, 0, s.ts).map_err(|source| {
                TuneError::Reference {
                    which: "yaw outer",
                    source,
                }
            })?;
            let base = predict_base(&default_mo);
            let cx = YawContext::new(&plant, base.as_ref(), baseline.as_ref());
            let cands = candidates(&p, &grid.inner, &grid.outer, &cx);
            if cands.is_empty() {
                let mi = ReferenceModel::second_order(4.0, 1.0, 0, s.ts).ok();
                if let Some(mi) = mi {
                    p.inner(&mi)?;
                }
                return Err(TuneError::NoWindowForAxis { axis: "yaw" });
            }
            let choice = Choice::ranked(cands, grid.pairs());
            let pick = choice.chosen.or(choice.closest_indices(1).first().copied());
            let summary = summarise(&choice);
            let c = &choice.candidates[pick.unwrap_or(0)];
            let m = |x: &Spec| ReferenceModel::second_order(x.0, x.1, x.2, s.ts);
            let (Ok(mi), Ok(mo)) = (m(&c.inner), m(&c.outer)) else {
                return Err(TuneError::NoWindowForAxis { axis: "yaw" });
            };
            (mi, mo, c.constrained, Some(summary), base)
        }
    };
    let (result, why) = p.tune_pair(&mi, mo, constrained)?;
    let cx = YawContext::new(&plant, base_for_choice.as_ref(), baseline.as_ref());
    let (mut prediction, failed) = assess_yaw(&result, why.as_deref(), &cx, DM_MAX);
    if let (Some(pr), Some(m), Some(iv), Some(g)) = (
        prediction.as_mut(),
        plant.as_ref().ok(),
        result.intervals.as_ref(),
        result.gains.to_gains(),
    ) {
        if pr.margins.stable {
            pr.j_r_interval = yaw_j_r_interval(m, &g, result.controller, &result.outer, &iv.matrix);
        }
    }
    let baseline_pred = predict_base(&result.outer);
    Ok(YawJudged {
        result,
        plant,
        prediction,
        baseline: baseline_pred,
        choice,
        failed,
        yaw: (),
    })
}
