//! The choice of the reference models (METHOD §13): every candidate pair of the grid tuned on the
//! same checked windows (the inner fit once per inner model, reused across the outer models,
//! every MIMO cross term kept), the constrained fit where a diagonal gain comes out negative,
//! each candidate predicted on the plant model and judged admissible or not; the admissible ones
//! ranked by predicted J_r (ties: the slower inner ω). The judge then tunes the first of them in
//! full (the cross-term test, the intervals) and falls back to the next when that one fails.

use std::fmt::Debug;

use super::doublets::{predict, Prediction};
use super::gate::{
    gain_checks, plausibility_checks, prediction_checks, Check, Predicted, MIN_DELAY_MARGIN,
};
use super::plant::PlantModel;
use crate::vrft::cascade::{InnerFit, OuterFit, OuterParts, Prepared};
use crate::vrft::{Gains, ReferenceModel, ReferenceSpec, TuneError, TuneResult};

/// A loop the gate judges and the choice tunes: roll/pitch ([`RollPitch`], the 2x2 cascade) or
/// yaw ([`super::yaw::Yaw`]). The checks, the ranking and the summary are the same for both;
/// a lane says what its tuning, plant model, gains and prediction are.
pub trait Lane {
    /// The identified plant model.
    type Plant: Clone + Debug + Sync;
    /// A flyable gain set (the log's, or a tuning's with its outer loop).
    type Gains: Clone + Debug + Sync;
    /// A tuning.
    type Result: Clone + Debug + Send;
    /// What a gain set is predicted to do.
    type Prediction: Predicted + Clone + Debug + Send + Sync;
    /// The judged loops tuned alongside this one ([`super::judge::Judged::yaw`]).
    type Alongside: Clone + Debug;
    /// The options that spell a candidate's inner and outer model.
    const FLAGS: [&'static str; 2];
    /// The checks on the tuned gains alone (sign, outer loop defined, plausibility against the
    /// log's gains), in the order the lane reports them.
    fn gain_checks(
        r: &Self::Result,
        outer_why: Option<&str>,
        logged: Option<&Self::Gains>,
    ) -> Vec<Check>;
    /// The tuning's gains, None when its outer loop is undefined.
    fn gains(r: &Self::Result) -> Option<Self::Gains>;
    /// The prediction of `g` (the gains of `r`) on `plant`, delay margin searched to `dm_max`.
    fn predict(
        plant: &Self::Plant,
        g: &Self::Gains,
        r: &Self::Result,
        dm_max: usize,
    ) -> Self::Prediction;
}

/// The roll/pitch lane: the 2x2 cascade, its plant model of METHOD §11.
#[derive(Clone, Copy, Debug)]
pub struct RollPitch;

/// The yaw lane (METHOD §13 on the yaw cascade): its SISO plant model, gains, tuning and
/// prediction ([`super::yaw`]).
#[derive(Clone, Copy, Debug)]
pub struct Yaw;

impl Lane for RollPitch {
    type Plant = PlantModel;
    type Gains = Gains;
    type Result = TuneResult;
    type Prediction = Prediction;
    /// The yaw loop, when the axes tuned name yaw.
    type Alongside = Option<super::yaw::YawJudged>;
    const FLAGS: [&'static str; 2] = ["--inner", "--outer"];

    fn gain_checks(r: &TuneResult, outer_why: Option<&str>, logged: Option<&Gains>) -> Vec<Check> {
        let mut failed = gain_checks(&r.gains, outer_why);
        failed.extend(plausibility_checks(&r.gains, logged));
        failed
    }

    fn gains(r: &TuneResult) -> Option<Gains> {
        r.gains.to_gains()
    }

    fn predict(plant: &PlantModel, g: &Gains, r: &TuneResult, dm_max: usize) -> Prediction {
        predict(plant, g, r.controller, &r.outer, dm_max)
    }
}

/// A second-order model `(ω, ζ, d)`.
pub type Spec = (f64, f64, usize);

/// The default grid's inner ω, rad/s.
pub const INNER_OMEGA: [f64; 8] = [15.0, 20.0, 30.0, 35.0, 40.0, 50.0, 60.0, 80.0];

/// The candidate grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Inner models.
    pub inner: Vec<Spec>,
    /// Outer models.
    pub outer: Vec<Spec>,
}

impl Default for Grid {
    /// METHOD §13's grid with a finer inner ω: inner ω ∈ {15, 20, 30, 35, 40, 50, 60, 80},
    /// ζ ∈ {0.7, 1}, d ∈ {0, 1}; outer ω ∈ {5, 7, 10, 15}, ζ ∈ {0.8, 1}, d = 0 (256 pairs). The
    /// 35 and 50 rad/s models are where the peak command binds on slow-motor vehicles (measured:
    /// motor lag 40 ms, seed 3, flown J_r 0.926 of the baseline's with the 192 pairs of METHOD
    /// §13, 0.895 with these; docs/benchmarks.md).
    fn default() -> Grid {
        Grid::product(
            &INNER_OMEGA,
            &[0.7, 1.0],
            &[0, 1],
            &[5.0, 7.0, 10.0, 15.0],
            &[0.8, 1.0],
            &[0],
        )
    }
}

impl Grid {
    /// Every `(ω, ζ, d)` of the given inner axes, and of the outer ones, ω slowest-varying.
    pub(super) fn product(
        iw: &[f64],
        iz: &[f64],
        id: &[usize],
        ow: &[f64],
        oz: &[f64],
        od: &[usize],
    ) -> Grid {
        let prod = |w: &[f64], z: &[f64], d: &[usize]| {
            let mut v = Vec::new();
            for &a in w {
                for &b in z {
                    for &c in d {
                        v.push((a, b, c));
                    }
                }
            }
            v
        };
        Grid {
            inner: prod(iw, iz, id),
            outer: prod(ow, oz, od),
        }
    }

    /// The default grid with some of its axes replaced: `KEY=V,V,…` items separated by `;`,
    /// keys `inner-omega`, `inner-zeta`, `inner-delay`, `outer-omega`, `outer-zeta`,
    /// `outer-delay` (e.g. `inner-omega=30,40;outer-zeta=1`).
    ///
    /// # Errors
    /// A message naming the item that is not understood.
    pub fn parse(spec: &str) -> Result<Grid, String> {
        let mut iw = INNER_OMEGA.to_vec();
        let (mut iz, mut id) = (vec![0.7, 1.0], vec![0usize, 1]);
        let (mut ow, mut oz, mut od) = (vec![5.0, 7.0, 10.0, 15.0], vec![0.8, 1.0], vec![0usize]);
        for item in spec.split(';').map(str::trim).filter(|s| !s.is_empty()) {
            let (key, vals) = item
                .split_once('=')
                .ok_or_else(|| format!("`{item}` is not KEY=V,V,… (keys inner-omega, inner-zeta, inner-delay, outer-omega, outer-zeta, outer-delay)"))?;
            let floats = || {
                values(
                    vals,
                    item,
                    |x: &f64| x.is_finite() && *x > 0.0,
                    "a positive number",
                )
            };
            let ints = || {
                values(
                    vals,
                    item,
                    |d: &usize| *d <= 10,
                    "a delay of 0 to 10 samples",
                )
            };
            match key.trim() {
                "inner-omega" => iw = floats()?,
                "inner-zeta" => iz = floats()?,
                "inner-delay" => id = ints()?,
                "outer-omega" => ow = floats()?,
                "outer-zeta" => oz = floats()?,
                "outer-delay" => od = ints()?,
                other => return Err(format!("unknown key `{other}` in --candidates (keys inner-omega, inner-zeta, inner-delay, outer-omega, outer-zeta, outer-delay)")),
            }
        }
        Ok(Grid::product(&iw, &iz, &id, &ow, &oz, &od))
    }

    /// Number of (inner, outer) pairs.
    pub fn pairs(&self) -> usize {
        self.inner.len() * self.outer.len()
    }
}

/// The comma-separated values `vals` of the `--candidates` item `item`, each one that `ok`
/// accepts, or which is not `what`.
fn values<T: std::str::FromStr>(
    vals: &str,
    item: &str,
    ok: impl Fn(&T) -> bool,
    what: &str,
) -> Result<Vec<T>, String> {
    vals.split(',')
        .map(|v| {
            v.trim()
                .parse::<T>()
                .ok()
                .filter(&ok)
                .ok_or_else(|| format!("`{v}` in `{item}` is not {what}"))
        })
        .collect()
}

/// One tuned candidate.
#[derive(Clone, Debug)]
pub struct Candidate<L: Lane = RollPitch> {
    /// Inner model.
    pub inner: Spec,
    /// Outer model.
    pub outer: Spec,
    /// The constrained fit (diagonal gains held ≥ 0).
    pub constrained: bool,
    /// The tuning.
    pub result: L::Result,
    /// The prediction (None when a gain check failed first or there is no plant model).
    pub prediction: Option<L::Prediction>,
    /// The checks it failed (empty: admissible).
    pub failed: Vec<Check>,
}

impl<L: Lane> Candidate<L> {
    /// Predicted mean J_r (infinite without a prediction).
    pub fn j_r(&self) -> f64 {
        self.prediction
            .as_ref()
            .map_or(f64::INFINITY, Predicted::j_r)
    }

    /// `--inner ω,ζ,d --outer ω,ζ,d` (the lane's options; and `constrained`).
    pub fn label(&self) -> String {
        let f = |s: &Spec| format!("{},{},{}", s.0, s.1, s.2);
        format!(
            "{} {} {} {}{}",
            L::FLAGS[0],
            f(&self.inner),
            L::FLAGS[1],
            f(&self.outer),
            if self.constrained {
                " (constrained fit)"
            } else {
                ""
            }
        )
    }
}

/// What the choice found.
#[derive(Clone, Debug)]
pub struct Choice<L: Lane = RollPitch> {
    /// Every candidate tuned.
    pub candidates: Vec<Candidate<L>>,
    /// Index of the chosen one.
    pub chosen: Option<usize>,
    /// Index of the runner-up.
    pub runner_up: Option<usize>,
    /// The admissible candidates, best first (`chosen` and `runner_up` are its first two).
    pub ranked: Vec<usize>,
    /// Pairs of the grid.
    pub pairs: usize,
}

impl<L: Lane> Choice<L> {
    /// The candidates ranked (METHOD §13): the admissible ones by predicted J_r, ties (within
    /// 1e-9 relative) to the slower inner ω; the first two chosen and runner-up.
    pub fn ranked(candidates: Vec<Candidate<L>>, pairs: usize) -> Choice<L> {
        let mut ranked: Vec<usize> = (0..candidates.len())
            .filter(|&i| candidates[i].failed.is_empty())
            .collect();
        ranked.sort_by(|&x, &y| {
            let (cx_, cy) = (&candidates[x], &candidates[y]);
            let (jx, jy) = (cx_.j_r(), cy.j_r());
            if (jx - jy).abs() <= 1e-9 * jx.abs().max(jy.abs()) {
                cx_.inner.0.total_cmp(&cy.inner.0)
            } else {
                jx.total_cmp(&jy)
            }
        });
        Choice {
            pairs,
            candidates,
            chosen: ranked.first().copied(),
            runner_up: ranked.get(1).copied(),
            ranked,
        }
    }

    /// Number of admissible candidates.
    pub fn admissible(&self) -> usize {
        self.candidates
            .iter()
            .filter(|c| c.failed.is_empty())
            .count()
    }

    /// The candidates that failed the fewest checks, best predicted J_r first (at most `n`).
    pub fn closest(&self, n: usize) -> Vec<&Candidate<L>> {
        self.closest_indices(n)
            .into_iter()
            .map(|i| &self.candidates[i])
            .collect()
    }

    /// The indices of [`Choice::closest`].
    pub fn closest_indices(&self, n: usize) -> Vec<usize> {
        let c = &self.candidates;
        let mut v: Vec<usize> = (0..c.len()).collect();
        v.sort_by(|&a, &b| {
            c[a].failed
                .len()
                .cmp(&c[b].failed.len())
                .then(c[a].j_r().total_cmp(&c[b].j_r()))
        });
        v.truncate(n);
        v
    }
}

/// What the choice judges a candidate against.
pub struct Context<'a, L: Lane = RollPitch> {
    /// The plant model (None: nothing can be predicted, nothing is admissible).
    pub plant: Option<&'a L::Plant>,
    /// Why there is no plant model.
    pub plant_error: Option<String>,
    /// The log's controller's prediction (for the J_r_tail comparison).
    pub baseline: Option<&'a L::Prediction>,
    /// The log's controller's gains (plausibility).
    pub logged: Option<&'a L::Gains>,
}

impl<'a, L: Lane> Context<'a, L> {
    /// The context of the plant model fitted (or why not), the log's controller's prediction
    /// and its gains.
    pub fn new(
        plant: &'a Result<L::Plant, String>,
        baseline: Option<&'a L::Prediction>,
        logged: Option<&'a L::Gains>,
    ) -> Context<'a, L> {
        Context {
            plant: plant.as_ref().ok(),
            plant_error: plant.as_ref().err().cloned(),
            baseline,
            logged,
        }
    }
}

/// Judges one result: the gain checks, then (when they pass) its prediction.
pub fn assess<L: Lane>(
    result: &L::Result,
    outer_why: Option<&str>,
    cx: &Context<L>,
    dm_max: usize,
) -> (Option<L::Prediction>, Vec<Check>) {
    let mut failed = L::gain_checks(result, outer_why, cx.logged);
    let Some(g) = L::gains(result) else {
        return (None, failed);
    };
    let Some(plant) = cx.plant else {
        failed.push(Check::NoPrediction {
            reason: cx.plant_error.clone().unwrap_or_default(),
        });
        return (None, failed);
    };
    if !failed.is_empty() && dm_max <= MIN_DELAY_MARGIN {
        return (None, failed); // the choice: no need to predict what already failed
    }
    let p = L::predict(plant, &g, result, dm_max);
    failed.extend(prediction_checks(&p));
    if let Some(b) = cx.baseline.filter(|b| comparable(*b)) {
        if p.margins().stable && p.j_r_tail() >= b.j_r_tail() {
            failed.push(Check::NotBetter {
                tuned: p.j_r_tail(),
                baseline: b.j_r_tail(),
            });
        }
    }
    (Some(p), failed)
}

/// Whether the log's controller's prediction is what it flies: the plant model is linear, so a
/// controller predicted past the moment limit (peak |u| > 1; e.g. the derivative on the error of
/// the ArduPilot form kicking at each set-point step) flies clipped and slower than predicted.
/// Its predicted J_r_tail is then no bar to hold a candidate to, and the comparison is left out
/// (the safety checks still apply).
pub fn comparable<P: Predicted>(baseline: &P) -> bool {
    baseline.margins().stable && baseline.peak_u() <= 1.0
}

fn second_order(s: &Spec, ts: f64) -> Option<ReferenceModel> {
    ReferenceModel::second_order(s.0, s.1, s.2, ts).ok()
}

/// A lane's tuning prepared for the choice (the windows checked, the signals filtered once):
/// the inner fits of an inner model, plain and constrained, and the outer fit of each outer model
/// on an inner fit's virtual rate set-point.
pub trait Tuner: Sync {
    /// The lane tuned.
    type Lane: Lane;
    /// An inner fit.
    type Inner: Clone + Send;
    /// An outer fit (K_P^O, or why it is undefined).
    type Outer;
    /// What the outer fits of one outer model share across the inner fits.
    type Parts: Sync + Send;
    /// The virtual rate set-point of an inner fit.
    type RateSetpoint;
    /// Sample time, s.
    fn ts(&self) -> f64;
    /// The unconstrained inner fit, every cross term kept.
    fn inner_free(&self, mi: &ReferenceModel) -> Result<Self::Inner, TuneError>;
    /// Whether an inner fit has a negative diagonal gain.
    fn has_negative(fit: &Self::Inner) -> bool;
    /// The inner fit with each diagonal gain held ≥ 0.
    fn inner_constrained(&self, mi: &ReferenceModel) -> Result<Self::Inner, TuneError>;
    /// The unconstrained inner fit and, where it has a negative diagonal gain, the constrained
    /// one (by default each on its own).
    ///
    /// # Errors
    /// The unconstrained fit's; the constrained fit's is returned beside it.
    #[allow(clippy::type_complexity)]
    fn inner_fits(
        &self,
        mi: &ReferenceModel,
    ) -> Result<(Self::Inner, Option<Result<Self::Inner, TuneError>>), TuneError> {
        let free = self.inner_free(mi)?;
        let constrained = Self::has_negative(&free).then(|| self.inner_constrained(mi));
        Ok((free, constrained))
    }
    /// What the outer fits of `mo` share.
    fn outer_parts(&self, mo: &ReferenceModel) -> Self::Parts;
    /// The virtual rate set-point of `fit`, or why there is none.
    fn rate_setpoint(&self, fit: &Self::Inner) -> Result<Self::RateSetpoint, String>;
    /// [`Tuner::rate_setpoint`] of each of `fits` (by default one at a time).
    fn rate_setpoints(&self, fits: &[&Self::Inner]) -> Vec<Result<Self::RateSetpoint, String>> {
        fits.iter().map(|f| self.rate_setpoint(f)).collect()
    }
    /// The outer fit of `mo` (with its `parts`) on `ri`.
    fn outer(
        &self,
        ri: &Self::RateSetpoint,
        mo: &ReferenceModel,
        parts: &Self::Parts,
    ) -> Result<Self::Outer, TuneError>;
    /// The outer fits of each of `models` on `ri` (by default one at a time).
    fn outers(
        &self,
        ri: &Self::RateSetpoint,
        models: &[OuterModel<Self>],
    ) -> Vec<Result<Self::Outer, TuneError>>
    where
        Self: Sized,
    {
        models
            .iter()
            .map(|(_, mo, parts)| self.outer(ri, mo, parts))
            .collect()
    }
    /// [`Tuner::outers`] on each of `ris` (`[set-point][model]`; by default one set-point at a
    /// time).
    fn outers_on(
        &self,
        ris: &[&Self::RateSetpoint],
        models: &[OuterModel<Self>],
    ) -> Vec<Vec<Result<Self::Outer, TuneError>>>
    where
        Self: Sized,
    {
        ris.iter().map(|ri| self.outers(ri, models)).collect()
    }
    /// The outer loop left undefined, and why.
    fn undefined_outer(why: String) -> Self::Outer;
    /// Why the outer loop is undefined, when it is.
    fn outer_why(outer: &Self::Outer) -> Option<String>;
    /// The tuning of the inner and the outer fit.
    fn finish(
        &self,
        fit: Self::Inner,
        outer: Self::Outer,
        mo: ReferenceModel,
    ) -> <Self::Lane as Lane>::Result;
}

impl Tuner for Prepared<'_> {
    type Lane = RollPitch;
    type Inner = InnerFit;
    type Outer = OuterFit;
    type Parts = OuterParts;
    type RateSetpoint = [Vec<f64>; 2];

    fn ts(&self) -> f64 {
        self.signals().ts
    }
    fn inner_free(&self, mi: &ReferenceModel) -> Result<InnerFit, TuneError> {
        self.inner_all(mi)
    }
    fn has_negative(fit: &InnerFit) -> bool {
        [fit.p, fit.i, fit.d]
            .iter()
            .any(|m| m[(0, 0)] < 0.0 || m[(1, 1)] < 0.0)
    }
    fn inner_constrained(&self, mi: &ReferenceModel) -> Result<InnerFit, TuneError> {
        Prepared::inner_constrained(self, mi)
    }
    fn inner_fits(
        &self,
        mi: &ReferenceModel,
    ) -> Result<(InnerFit, Option<Result<InnerFit, TuneError>>), TuneError> {
        self.inner_free_and_constrained(mi, &<Self as Tuner>::has_negative)
    }
    fn outer_parts(&self, mo: &ReferenceModel) -> OuterParts {
        Prepared::outer_parts(self, mo)
    }
    fn rate_setpoint(&self, fit: &InnerFit) -> Result<[Vec<f64>; 2], String> {
        Prepared::rate_setpoint(self, fit)
    }
    fn rate_setpoints(&self, fits: &[&InnerFit]) -> Vec<Result<[Vec<f64>; 2], String>> {
        Prepared::rate_setpoints(self, fits)
    }
    fn outer(
        &self,
        ri: &[Vec<f64>; 2],
        _: &ReferenceModel,
        parts: &OuterParts,
    ) -> Result<OuterFit, TuneError> {
        self.outer_with(ri, parts)
    }
    fn outers(
        &self,
        ri: &[Vec<f64>; 2],
        models: &[OuterModel<Self>],
    ) -> Vec<Result<OuterFit, TuneError>> {
        let parts: Vec<&OuterParts> = models.iter().map(|(_, _, p)| p).collect();
        self.outer_with_many(ri, &parts)
    }
    fn outers_on(
        &self,
        ris: &[&[Vec<f64>; 2]],
        models: &[OuterModel<Self>],
    ) -> Vec<Vec<Result<OuterFit, TuneError>>> {
        let parts: Vec<&OuterParts> = models.iter().map(|(_, _, p)| p).collect();
        self.outer_with_many_on(ris, &parts)
    }
    fn undefined_outer(why: String) -> OuterFit {
        OuterFit {
            p: Err(why),
            loops: Vec::new(),
            fixed: Vec::new(),
        }
    }
    fn outer_why(outer: &OuterFit) -> Option<String> {
        outer.p.as_ref().err().cloned()
    }
    fn finish(&self, fit: InnerFit, outer: OuterFit, mo: ReferenceModel) -> TuneResult {
        Prepared::finish(self, fit, outer, mo)
    }
}

/// Every candidate of the inner models `inner` with the outer models `outer` (those that make a
/// reference model at the tuning's sample time), each judged against `cx`; the inner models
/// shared out over the threads.
pub fn candidates<T: Tuner>(
    t: &T,
    inner: &[Spec],
    outer: &[Spec],
    cx: &Context<T::Lane>,
) -> Vec<Candidate<T::Lane>> {
    candidates_with(t, inner, &outer_models(t, outer), cx)
}

/// The outer models of `outer` that make a reference model at the tuning's sample time, each
/// with what its outer fits share ([`Tuner::outer_parts`]), the models shared out over the
/// threads.
pub fn outer_models<T: Tuner>(t: &T, outer: &[Spec]) -> Vec<OuterModel<T>> {
    let ts = t.ts();
    crate::parallel::map_each(outer, |o| {
        second_order(o, ts).map(|mo| (*o, mo.clone(), t.outer_parts(&mo)))
    })
    .into_iter()
    .flatten()
    .collect()
}

/// [`candidates`] with the outer models of [`outer_models`].
pub fn candidates_with<T: Tuner>(
    t: &T,
    inner: &[Spec],
    outer: &[OuterModel<T>],
    cx: &Context<T::Lane>,
) -> Vec<Candidate<T::Lane>> {
    let groups: Vec<&[Spec]> = inner.chunks(SPECS_PER_TASK).collect();
    crate::parallel::map_each(&groups, |g| inner_candidates(t, g, outer, cx))
        .into_iter()
        .flatten()
        .collect()
}

/// Inner models taken together by one thread: their inner fits' outer fits share the passes
/// over the outer models' columns ([`Tuner::outers_on`]).
const SPECS_PER_TASK: usize = 2;

/// An outer model of the grid with the parts of its outer blocks that every inner fit shares.
pub type OuterModel<T> = (Spec, ReferenceModel, <T as Tuner>::Parts);

/// The candidates of the inner models `specs`, in their order: for each, the unconstrained fit
/// and, where it has a negative diagonal gain, the constrained fit, each with every outer model.
fn inner_candidates<T: Tuner>(
    t: &T,
    specs: &[Spec],
    outer: &[OuterModel<T>],
    cx: &Context<T::Lane>,
) -> Vec<Candidate<T::Lane>> {
    let mut fits = Vec::new();
    for spec in specs {
        let Some(mi) = second_order(spec, t.ts()) else {
            continue;
        };
        let Ok((free, constrained)) = t.inner_fits(&mi) else {
            continue;
        };
        fits.push((*spec, free, false));
        if let Some(Ok(c)) = constrained {
            fits.push((*spec, c, true));
        }
    }
    let ris = t.rate_setpoints(&fits.iter().map(|(_, f, _)| f).collect::<Vec<_>>());
    let ok: Vec<&T::RateSetpoint> = ris.iter().filter_map(|r| r.as_ref().ok()).collect();
    let mut fitted = t.outers_on(&ok, outer).into_iter();
    // the set-points are done with: only whether each was made is read on
    let made: Vec<Result<(), String>> = ris.into_iter().map(|r| r.map(|_| ())).collect();
    let mut out = Vec::new();
    for ((spec, fit, constrained), ri) in fits.iter().zip(&made) {
        let outers: Vec<Option<T::Outer>> = match ri {
            Ok(_) => fitted
                .next()
                .unwrap_or_default()
                .into_iter()
                .map(Result::ok)
                .collect(),
            Err(why) => outer
                .iter()
                .map(|_| Some(T::undefined_outer(why.clone())))
                .collect(),
        };
        out.extend(outer_candidates(
            t,
            fit,
            (*spec, *constrained),
            outer,
            outers,
            cx,
        ));
    }
    out
}

/// The candidates of one inner fit with each outer model and its fit (None: none to judge).
fn outer_candidates<T: Tuner>(
    t: &T,
    fit: &T::Inner,
    (spec, constrained): (Spec, bool),
    outer_models: &[OuterModel<T>],
    outers: Vec<Option<T::Outer>>,
    cx: &Context<T::Lane>,
) -> Vec<Candidate<T::Lane>> {
    let mut out = Vec::new();
    for ((o, mo, _), outer) in outer_models.iter().zip(outers) {
        let Some(outer) = outer else {
            continue;
        };
        let why = T::outer_why(&outer);
        let result = t.finish(fit.clone(), outer, mo.clone());
        let (prediction, failed) = assess(&result, why.as_deref(), cx, MIN_DELAY_MARGIN);
        out.push(Candidate {
            inner: spec,
            outer: *o,
            constrained,
            result,
            prediction,
            failed,
        });
    }
    out
}

/// Tunes every candidate of `grid` and ranks the admissible ones (METHOD §13), each with every
/// MIMO cross term kept; the inner specs are shared out over the threads.
///
/// # Errors
/// [`TuneError`] only when no candidate could be tuned at all (the first inner fit's error).
pub fn choose(prepared: &Prepared, grid: &Grid, cx: &Context) -> Result<Choice, TuneError> {
    choose_with(prepared, grid, &outer_models(prepared, &grid.outer), cx)
}

/// [`choose`] with the grid's outer models from [`outer_models`] (computed while something else
/// runs, e.g. the plant model's fit).
///
/// # Errors
/// As [`choose`].
pub fn choose_with(
    prepared: &Prepared,
    grid: &Grid,
    outer: &[OuterModel<Prepared>],
    cx: &Context,
) -> Result<Choice, TuneError> {
    let inner: Vec<Spec> = if prepared.options().fixed_inner.is_some() {
        grid.inner.iter().take(1).copied().collect()
    } else {
        grid.inner.clone()
    };
    let candidates = candidates_with(prepared, &inner, outer, cx);
    if candidates.is_empty() {
        // surface the reason with the paper's default models
        let mi = second_order(&grid.inner[0], prepared.signals().ts);
        if let Some(mi) = mi {
            prepared.inner(&mi)?;
        }
        return Err(TuneError::NoExcitation);
    }
    Ok(Choice::ranked(candidates, inner.len() * grid.outer.len()))
}

/// The spec of a candidate as tune options spell it.
pub fn spec_of(s: &Spec) -> ReferenceSpec {
    ReferenceSpec::SecondOrder {
        omega: s.0,
        zeta: s.1,
        delay: s.2,
    }
}
