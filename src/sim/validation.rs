//! Validation in the simulator: fly a gain set through the doublet experiment
//! in the controller form it names ([`fly`]), score it the way the paper's Fig. 6 and Table 5 do
//! (J_M, J_r and the coupling per axis, METHOD §8, plus how close the rate loop is to M_i), and
//! judge the flight ([`judge`]): divergence, saturation, a limit cycle in hover, oscillation and
//! settling after each doublet. [`validate_with`] does all three; a [`Validation`] whose
//! [`Validation::passed`] is false holds gains that must not be flown.
//!
//! With a yaw segment in the experiment ([`Experiment::with_yaw`]) the yaw doublet is scored
//! and judged the same way on the wrapped heading error ([`crate::vrft::eval::yaw_view`]), against
//! the yaw loop's own reference models ([`Options::yaw_models`]).

use serde::Serialize;

use super::experiment::{Segment, YawSegment};
use super::{experiment_rng, simulate_autopilot, Autopilot, Experiment, SimError, Vehicle};
use crate::signals::{Axis, Channel, Signals};
use crate::units::Seconds;
use crate::vrft::eval::{evaluate_spans, evaluate_yaw_spans, yaw_view, AxisScore, ScoredAxis};
use crate::vrft::{ControllerClass, Gains, ReferenceModel};
use crate::window::Window;

/// The yaw loop's default inner reference model (ω rad/s, ζ): yaw is about 16 times less
/// responsive to a unit of moment than roll, so its models are slower than roll's 20, 0.4
/// (the yaw tuning's manual-mode default, docs/method.md).
pub const YAW_INNER: (f64, f64) = (10.0, 1.0);
/// The yaw loop's default outer reference model (ω rad/s, ζ).
pub const YAW_OUTER: (f64, f64) = (2.0, 0.8);

/// The limits a flight is judged against. Every default is documented in docs/sim.md
/// ("Judging a flight") with the baseline's own figures beside it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Checks {
    /// Most of the flight an axis's command may spend at the moment limit, as a share (0.01 =
    /// 1 %). Default 0.01 (the ArduPilot baseline's doublet kicks: 0.14 %).
    pub max_saturation_share: f64,
    /// Largest RMS of the attitude error (angle − set-point) over a hover span, rad. Default
    /// 1° (the baseline: 0.08-0.10°, the sensor noise 0.086°).
    pub max_hover_angle_rms: f64,
    /// Largest RMS of the moment command about its mean over a hover span (normalised).
    /// Default 0.1 (the baseline: 0.012-0.018).
    pub max_hover_cmd_rms: f64,
    /// The settling band, a share of the doublet's amplitude. Default 0.05 (5 %).
    pub settle_band: f64,
    /// Longest time after a doublet's end before the angle stays within the band, s. Default
    /// 1.5 (the baseline: 0.34-0.39 s). A hover span starts this long after each segment.
    pub max_settling_s: Seconds,
    /// Most swings across the band (from above +band to below −band or back) after a doublet.
    /// Default 3 (the baseline: 0).
    pub max_swings: usize,
}

impl Default for Checks {
    fn default() -> Checks {
        Checks {
            max_saturation_share: 0.01,
            max_hover_angle_rms: 1f64.to_radians(),
            max_hover_cmd_rms: 0.1,
            settle_band: 0.05,
            max_settling_s: 1.5,
            max_swings: 3,
        }
    }
}

/// How a validation flight is flown and judged.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// Seconds after each doublet included in its costs (`--tail`). Default 0 (the paper's).
    pub tail_s: Seconds,
    /// The limits.
    pub checks: Checks,
    /// The experiment (default: the paper's doublets, roll then pitch).
    pub experiment: Experiment,
    /// The yaw loop's reference models (M_i, M_o) its doublet is scored against; None:
    /// [`YAW_INNER`] and [`YAW_OUTER`] at the vehicle's sample time.
    pub yaw_models: Option<(ReferenceModel, ReferenceModel)>,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            tail_s: 0.0,
            checks: Checks::default(),
            experiment: Experiment::doublet(),
            yaw_models: None,
        }
    }
}

impl Options {
    /// The yaw models to score with at sample time `ts`.
    ///
    /// # Errors
    /// [`SimError::InvalidExperiment`] when the defaults cannot be built at `ts`.
    pub fn yaw_models_at(&self, ts: f64) -> Result<(ReferenceModel, ReferenceModel), SimError> {
        if let Some(m) = &self.yaw_models {
            return Ok(m.clone());
        }
        let build = |(w, z): (f64, f64)| {
            ReferenceModel::second_order(w, z, 0, ts)
                .map_err(|e| SimError::InvalidExperiment(format!("yaw reference model: {e}")))
        };
        Ok((build(YAW_INNER)?, build(YAW_OUTER)?))
    }
}

/// A simulated flight with the segments of its experiment.
#[derive(Clone, Debug)]
pub struct Flight {
    /// The canonical record.
    pub signals: Signals,
    /// Each axis's segment, in flight order.
    pub segments: Vec<Segment>,
    /// The yaw segment, when yaw flew one.
    pub yaw_segment: Option<YawSegment>,
}

/// What a judgement looks at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Check {
    /// The vehicle stayed within ±80° with a finite state.
    Divergence,
    /// Share of the flight at the moment limit.
    Saturation,
    /// A limit cycle or sustained oscillation while hovering.
    HoverOscillation,
    /// Swings across the settling band after a doublet.
    DoubletOscillation,
    /// Time to settle within the band after a doublet.
    Settling,
    /// Every cost is a finite number.
    Costs,
}

impl Check {
    /// The name printed in a failure line.
    pub fn name(self) -> &'static str {
        match self {
            Check::Divergence => "divergence",
            Check::Saturation => "saturation",
            Check::HoverOscillation => "hover oscillation",
            Check::DoubletOscillation => "oscillation after the doublet",
            Check::Settling => "settling",
            Check::Costs => "costs",
        }
    }
}

/// One check of one flight.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Judgement {
    /// What was checked.
    pub check: Check,
    /// The axis, when the check is per axis.
    pub axis: Option<ScoredAxis>,
    /// True when the flight is within the limit.
    pub passed: bool,
    /// The measured figure (share, rad, s or swings; see `message`), when there is one.
    pub value: Option<f64>,
    /// The limit it was held to, in the same unit.
    pub limit: Option<f64>,
    /// Vehicle clock where it was seen, s (a span's start, a divergence's time).
    pub at_s: Option<Seconds>,
    /// What was measured, in words and units.
    pub message: String,
}

impl Judgement {
    /// The one-line account: `roll hover oscillation: …` (for a failure, the line printed).
    pub fn line(&self) -> String {
        match self.axis {
            Some(a) => format!("{} {}: {}", a.name(), self.check.name(), self.message),
            None => format!("{}: {}", self.check.name(), self.message),
        }
    }
}

/// A controller's scores on the simulated doublets and the judgement of its flight.
#[derive(Clone, Debug, Serialize)]
pub struct Validation {
    /// What flew (`baseline`, a file name, `SISO`, `MIMO`).
    pub label: String,
    /// The controller form that flew.
    pub controller: ControllerClass,
    /// Per-axis doublet scores (empty when the flight diverged).
    pub axes: Vec<AxisScore>,
    /// Per axis (roll, pitch): `Σ (p − M_i p_sp)² / Σ p_sp²` over the flight, the normalised
    /// distance of the rate loop from M_i (NaN, `null` in JSON, when it could not be computed;
    /// a failed `costs` judgement then says so).
    pub rate_loop_error: [f64; 2],
    /// Seconds after each doublet included in the costs.
    pub tail_s: Seconds,
    /// Per axis (roll, pitch): samples whose command is at the moment limit.
    pub saturated_samples: [usize; 2],
    /// The yaw loop's `Σ (r − M_i r_sp)² / Σ r_sp²` (NaN, `null`, when yaw flew no doublet).
    pub yaw_rate_loop_error: f64,
    /// Samples whose yaw command is at the moment limit.
    pub yaw_saturated_samples: usize,
    /// True when every judgement passed.
    pub passed: bool,
    /// Every check, passed or not.
    pub judgements: Vec<Judgement>,
}

impl Validation {
    /// The scores of `axis`'s doublet (roll, pitch or yaw).
    pub fn score(&self, axis: ScoredAxis) -> Option<&AxisScore> {
        self.axes.iter().find(|a| a.axis == axis)
    }

    /// The coupling RMS of the doublet on `axis` (the other axis's angle), rad.
    pub fn coupling(&self, axis: Axis) -> Option<f64> {
        self.axes
            .iter()
            .find(|a| a.axis == axis)
            .map(|a| a.coupling_rms)
    }

    /// The judgements that failed.
    pub fn failures(&self) -> impl Iterator<Item = &Judgement> {
        self.judgements.iter().filter(|j| !j.passed)
    }
}

/// Flies `experiment` with `gains` in form `class` (and the yaw baseline), keeping its segments.
///
/// # Errors
/// As [`super::simulate_inputs`]: [`SimError::Diverged`] when the gains lose the vehicle.
pub fn fly(
    vehicle: &Vehicle,
    gains: &Gains,
    class: ControllerClass,
    experiment: &Experiment,
    seed: u64,
) -> Result<Flight, SimError> {
    fly_autopilot(vehicle, &Autopilot::new(*gains, class), experiment, seed)
}

/// Flies `experiment` with the autopilot `ap` (roll/pitch and yaw gains), keeping its segments.
///
/// # Errors
/// As [`super::simulate_autopilot`].
pub fn fly_autopilot(
    vehicle: &Vehicle,
    ap: &Autopilot,
    experiment: &Experiment,
    seed: u64,
) -> Result<Flight, SimError> {
    let inputs = experiment.inputs(vehicle.ts, &mut experiment_rng(seed))?;
    let signals = simulate_autopilot(vehicle, ap, &inputs, experiment.start_time, seed)?;
    Ok(Flight {
        signals,
        segments: inputs.segments,
        yaw_segment: inputs.yaw_segment,
    })
}

/// Flies the doublets with `gains` and scores them against `mi` and `mo` with the default
/// [`Options`].
///
/// # Errors
/// [`SimError::Diverged`] when the gains lose the vehicle, [`SimError`] for an invalid parameter.
pub fn validate(
    label: &str,
    vehicle: &Vehicle,
    gains: &Gains,
    class: ControllerClass,
    mi: &ReferenceModel,
    mo: &ReferenceModel,
    seed: u64,
) -> Result<Validation, SimError> {
    let v = validate_with(
        label,
        vehicle,
        gains,
        class,
        (mi, mo),
        seed,
        &Options::default(),
    )?;
    match v
        .judgements
        .iter()
        .find(|j| j.check == Check::Divergence && !j.passed)
    {
        Some(j) => Err(SimError::Diverged {
            time: j.at_s.unwrap_or(f64::NAN),
            what: j.message.clone(),
        }),
        None => Ok(v),
    }
}

/// Flies `opts.experiment` with `gains` in form `class` (and the yaw baseline), scores it
/// against `mi` and `mo` and judges it. A divergence is a failed judgement (no costs), not an
/// error.
///
/// # Errors
/// [`SimError`] for an invalid vehicle, gains or experiment.
pub fn validate_with(
    label: &str,
    vehicle: &Vehicle,
    gains: &Gains,
    class: ControllerClass,
    models: (&ReferenceModel, &ReferenceModel),
    seed: u64,
    opts: &Options,
) -> Result<Validation, SimError> {
    let ap = Autopilot::new(*gains, class);
    validate_autopilot(label, vehicle, &ap, models, seed, opts)
}

/// Flies `opts.experiment` with the autopilot `ap`, scores roll and pitch against `models`
/// (M_i, M_o) and yaw against `opts`' yaw models, and judges the flight. A divergence is a
/// failed judgement (no costs), not an error.
///
/// # Errors
/// [`SimError`] for an invalid vehicle, gains or experiment.
pub fn validate_autopilot(
    label: &str,
    vehicle: &Vehicle,
    ap: &Autopilot,
    (mi, mo): (&ReferenceModel, &ReferenceModel),
    seed: u64,
    opts: &Options,
) -> Result<Validation, SimError> {
    let (yaw_mi, yaw_mo) = opts.yaw_models_at(vehicle.ts)?;
    let mut v = Validation {
        label: label.to_string(),
        controller: ap.class,
        axes: Vec::new(),
        rate_loop_error: [f64::NAN; 2],
        tail_s: opts.tail_s,
        saturated_samples: [0; 2],
        yaw_rate_loop_error: f64::NAN,
        yaw_saturated_samples: 0,
        passed: false,
        judgements: Vec::new(),
    };
    let flight = match fly_autopilot(vehicle, ap, &opts.experiment, seed) {
        Ok(f) => f,
        Err(SimError::Diverged { time, what }) => {
            v.judgements.push(Judgement {
                check: Check::Divergence,
                axis: None,
                passed: false,
                value: None,
                limit: None,
                at_s: Some(time),
                message: format!(
                    "the vehicle was lost at t = {time:.3} s ({what}); no cost can be given"
                ),
            });
            return Ok(v);
        }
        Err(e) => return Err(e),
    };
    let s = &flight.signals;
    let lim = vehicle.moment_limit;
    v.axes = doublet_costs(&flight, mo, opts.tail_s)?;
    v.rate_loop_error = rate_loop_error(s, mi);
    v.saturated_samples = Axis::BOTH.map(|a| saturated(s.get(a.cmd()), lim));
    v.yaw_saturated_samples = saturated(s.get(Channel::YawCmd), lim);
    v.judgements.push(Judgement {
        check: Check::Divergence,
        axis: None,
        passed: true,
        value: None,
        limit: None,
        at_s: None,
        message: "within ±80° throughout".into(),
    });
    let busy = busy_segments(&flight);
    v.judgements.extend(judge(s, &busy, lim, &opts.checks));
    let mut flown: Vec<ScoredAxis> = Axis::BOTH
        .into_iter()
        .filter(|a| flight.segments.iter().any(|g| g.axis == *a && moves(s, g)))
        .map(ScoredAxis::from)
        .collect();
    if let Some(y) = flight.yaw_segment.filter(|y| yaw_moves(s, y)) {
        let span = (y.start, y.start + y.len - 1);
        v.axes.extend(yaw_costs(s, &yaw_mo, span, opts.tail_s)?);
        v.yaw_rate_loop_error =
            loop_error(s.get(Channel::YawRateSp), s.get(Channel::YawRate), &yaw_mi);
        v.judgements
            .extend(judge_yaw(s, &busy, y, lim, &opts.checks));
        flown.push(ScoredAxis::Yaw);
    }
    v.judgements.extend(cost_judgements(&v, &flown));
    v.passed = v.judgements.iter().all(|j| j.passed);
    Ok(v)
}

/// Every segment of the flight as a [`Segment`] (the yaw one in the roll slot): what the hover
/// spans leave out.
fn busy_segments(f: &Flight) -> Vec<Segment> {
    let mut all = f.segments.clone();
    all.extend(f.yaw_segment.map(|y| Segment {
        axis: Axis::Roll,
        start: y.start,
        len: y.len,
    }));
    all
}

/// True when the yaw segment's heading set-point moves (a doublet).
fn yaw_moves(s: &Signals, y: &YawSegment) -> bool {
    let sp = s.get(Channel::YawSp);
    sp.get(y.start..y.start + y.len)
        .is_some_and(|seg| seg.iter().any(|x| Some(x) != sp.first()))
}

/// J_M, J_r and the coupling (the tilt error) of the yaw doublet on `span` (plus `tail` s).
fn yaw_costs(
    s: &Signals,
    mo: &ReferenceModel,
    span: (usize, usize),
    tail: Seconds,
) -> Result<Vec<AxisScore>, SimError> {
    let d = evaluate_yaw_spans(s, mo, &[span], tail)
        .map_err(|e| SimError::InvalidExperiment(e.to_string()))?;
    Ok(crate::vrft::eval::axis_means(&d))
}

/// J_M, J_r and the coupling over each doublet segment the experiment flew (plus `tail` s).
fn doublet_costs(
    flight: &Flight,
    mo: &ReferenceModel,
    tail: Seconds,
) -> Result<Vec<AxisScore>, SimError> {
    let s = &flight.signals;
    let spans: Vec<Window> = flight
        .segments
        .iter()
        .filter(|g| moves(s, g))
        .map(|g| Window {
            axis: Some(g.axis),
            first: g.start,
            last: g.start + g.len - 1,
            source: "simulated".into(),
        })
        .collect();
    let e = evaluate_spans(s, mo, &spans, tail)
        .map_err(|e| SimError::InvalidExperiment(e.to_string()))?;
    Ok(e.axes)
}

/// True when the segment's set-point moves (a doublet, not an excitation segment).
fn moves(s: &Signals, g: &Segment) -> bool {
    s.get(g.axis.angle_sp())
        .get(g.start..g.start + g.len)
        .is_some_and(|sp| sp.iter().any(|x| *x != 0.0))
}

/// `Σ (p − M_i p_sp)² / Σ p_sp²` per axis (NaN when the rate set-point never moves).
fn rate_loop_error(s: &Signals, mi: &ReferenceModel) -> [f64; 2] {
    Axis::BOTH.map(|ax| loop_error(s.get(ax.rate_sp()), s.get(ax.rate()), mi))
}

/// `Σ (y − M_i sp)² / Σ sp²` (NaN when `sp` never moves).
fn loop_error(sp: &[f64], y: &[f64], mi: &ReferenceModel) -> f64 {
    let model = mi.filter(sp, 0.0);
    let num: f64 = y.iter().zip(&model).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = sp.iter().map(|v| v * v).sum();
    if den > 0.0 {
        num / den
    } else {
        f64::NAN
    }
}

/// Samples of a command at (or past) the moment limit.
fn saturated(cmd: &[f64], limit: f64) -> usize {
    cmd.iter().filter(|x| x.abs() >= limit).count()
}

/// A failed `costs` judgement for every cost of a doublet axis in `flown` that is not a finite
/// number.
fn cost_judgements(v: &Validation, flown: &[ScoredAxis]) -> Vec<Judgement> {
    let mut out = Vec::new();
    for &ax in flown {
        let rate_error = match ax.pair() {
            Some(a) => v.rate_loop_error[a.index()],
            None => v.yaw_rate_loop_error,
        };
        let bad = match v.score(ax) {
            None => Some("the doublet was not scored".to_string()),
            Some(a) if ![a.j_m, a.j_r, a.coupling_rms].iter().all(|x| x.is_finite()) => {
                Some("J_M, J_r or the coupling is not a finite number".into())
            }
            Some(_) if !rate_error.is_finite() => Some(
                "the rate-loop error could not be computed (the rate set-point never moved)".into(),
            ),
            Some(_) => None,
        };
        if let Some(message) = bad {
            out.push(Judgement {
                check: Check::Costs,
                axis: Some(ax),
                passed: false,
                value: None,
                limit: None,
                at_s: None,
                message,
            });
        }
    }
    out
}

/// Judges a flight against `checks`: per axis, the share of samples at the moment limit, the
/// attitude-error and command RMS over each hover span (outside the segments and the
/// `max_settling_s` after each), and after each doublet segment the swings across and the time
/// to settle within the band. `segments` are the experiment's (a flight's doublets may be found
/// with [`crate::window::detect`] instead).
pub fn judge(
    s: &Signals,
    segments: &[Segment],
    moment_limit: f64,
    checks: &Checks,
) -> Vec<Judgement> {
    let mut out = Vec::new();
    for ax in Axis::BOTH {
        out.push(saturation_judgement(s, ax, moment_limit, checks));
        out.push(hover_judgement(s, ax, segments, checks));
    }
    judge_doublets(s, segments, checks, &mut out);
    out
}

/// Judges the yaw loop of a flight as [`judge`] does roll and pitch, on the wrapped heading
/// error ([`yaw_view`]): the yaw command's saturation, the hover outside `segments` (every
/// segment, the yaw one included), and swings and settling after the yaw doublet `yaw`.
/// Empty when the record has no heading or heading set-point.
pub fn judge_yaw(
    s: &Signals,
    segments: &[Segment],
    yaw: YawSegment,
    moment_limit: f64,
    checks: &Checks,
) -> Vec<Judgement> {
    let Some(view) = yaw_view(s) else {
        return Vec::new();
    };
    let mut out = vec![
        saturation_judgement(&view, Axis::Roll, moment_limit, checks),
        hover_judgement(&view, Axis::Roll, segments, checks),
    ];
    let g = Segment {
        axis: Axis::Roll,
        start: yaw.start,
        len: yaw.len,
    };
    if moves(&view, &g) {
        let end = (g.start + g.len).min(view.len());
        let next = segments
            .iter()
            .map(|x| x.start)
            .filter(|&st| st >= end)
            .min()
            .unwrap_or(view.len());
        out.extend(after_doublet(&view, &g, end, next, checks));
    }
    for j in &mut out {
        j.axis = Some(ScoredAxis::Yaw);
    }
    out
}

/// Swings and settling after each doublet segment, up to the next segment.
fn judge_doublets(s: &Signals, segments: &[Segment], checks: &Checks, out: &mut Vec<Judgement>) {
    for (i, g) in segments.iter().enumerate() {
        if !moves(s, g) {
            continue;
        }
        let end = (g.start + g.len).min(s.len());
        if g.start >= end {
            continue;
        }
        let next = segments
            .get(i + 1)
            .map_or(s.len(), |n| n.start.min(s.len()));
        out.extend(after_doublet(s, g, end, next.max(end), checks));
    }
}

fn saturation_judgement(s: &Signals, ax: Axis, limit: f64, c: &Checks) -> Judgement {
    let n = saturated(s.get(ax.cmd()), limit);
    let share = n as f64 / s.len().max(1) as f64;
    Judgement {
        check: Check::Saturation,
        axis: Some(ax.into()),
        passed: share <= c.max_saturation_share,
        value: Some(share),
        limit: Some(c.max_saturation_share),
        at_s: None,
        message: format!(
            "the command is at the moment limit (±{limit}) on {n} of {} samples ({:.2} %; limit {:.2} %)",
            s.len(),
            100.0 * share,
            100.0 * c.max_saturation_share
        ),
    }
}

/// The hover spans: the record outside every segment and the `max_settling_s` after it, each at
/// least 0.5 s long.
fn hover_spans(s: &Signals, segments: &[Segment], c: &Checks) -> Vec<(usize, usize)> {
    let n = s.len();
    let settle = (c.max_settling_s / s.ts).round() as usize;
    let min_len = (0.5 / s.ts).round() as usize;
    let mut busy: Vec<(usize, usize)> = segments
        .iter()
        .map(|g| (g.start, (g.start + g.len + settle).min(n)))
        .collect();
    busy.sort_unstable();
    let mut spans = Vec::new();
    let mut from = 0;
    for (a, b) in busy {
        if a > from {
            spans.push((from, a));
        }
        from = from.max(b);
    }
    spans.push((from, n));
    spans.retain(|(a, b)| b > a && b - a >= min_len);
    spans
}

fn rms_about(x: &[f64], centre: f64) -> f64 {
    (x.iter().map(|v| (v - centre).powi(2)).sum::<f64>() / x.len().max(1) as f64).sqrt()
}

fn hover_judgement(s: &Signals, ax: Axis, segments: &[Segment], c: &Checks) -> Judgement {
    let (y, sp, cmd) = (s.get(ax.angle()), s.get(ax.angle_sp()), s.get(ax.cmd()));
    let mut worst: Option<(f64, f64, usize, usize)> = None;
    for (a, b) in hover_spans(s, segments, c) {
        let err: Vec<f64> = (a..b).map(|k| y[k] - sp[k]).collect();
        let u = &cmd[a..b];
        let mean = u.iter().sum::<f64>() / u.len() as f64;
        let (ang, com) = (rms_about(&err, 0.0), rms_about(u, mean));
        let score = (ang / c.max_hover_angle_rms).max(com / c.max_hover_cmd_rms);
        if worst
            .is_none_or(|w| score > (w.0 / c.max_hover_angle_rms).max(w.1 / c.max_hover_cmd_rms))
        {
            worst = Some((ang, com, a, b));
        }
    }
    let t = |k: usize| {
        s.time_s
            .get(k.min(s.len().saturating_sub(1)))
            .copied()
            .unwrap_or(0.0)
    };
    let Some((ang, com, a, b)) = worst else {
        return Judgement {
            check: Check::HoverOscillation,
            axis: Some(ax.into()),
            passed: true,
            value: None,
            limit: Some(c.max_hover_angle_rms),
            at_s: None,
            message: "no hover span of 0.5 s or more to judge".into(),
        };
    };
    let passed = ang <= c.max_hover_angle_rms && com <= c.max_hover_cmd_rms;
    Judgement {
        check: Check::HoverOscillation,
        axis: Some(ax.into()),
        passed,
        value: Some(ang),
        limit: Some(c.max_hover_angle_rms),
        at_s: Some(t(a)),
        message: format!(
            "{}attitude error {:.2}° RMS and command {:.3} RMS over the hover at {:.2}-{:.2} s (limits {:.2}° and {:.3})",
            if passed { "" } else { "a limit cycle or sustained oscillation: " },
            ang.to_degrees(),
            com,
            t(a),
            t(b - 1),
            c.max_hover_angle_rms.to_degrees(),
            c.max_hover_cmd_rms
        ),
    }
}

/// Swings across the band and the settling time over `[end, next)`, after the doublet `g`.
fn after_doublet(s: &Signals, g: &Segment, end: usize, next: usize, c: &Checks) -> [Judgement; 2] {
    let ax = g.axis;
    let (y, sp) = (s.get(ax.angle()), s.get(ax.angle_sp()));
    let amp = sp[g.start..end].iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let band = c.settle_band * amp;
    let err: Vec<f64> = (end..next).map(|k| y[k] - sp[k]).collect();
    let mut swings = 0;
    let mut side = 0i8;
    for e in &err {
        let now = if *e > band {
            1
        } else if *e < -band {
            -1
        } else {
            0
        };
        if now != 0 && now != side {
            swings += usize::from(side != 0);
            side = now;
        }
    }
    let outside = err.iter().rposition(|e| e.abs() > band);
    let span_s = err.len() as f64 * s.ts;
    let settle_s = outside.map_or(0.0, |k| (k + 1) as f64 * s.ts);
    let settled = outside.is_none_or(|k| k + 1 < err.len());
    let t_end = s
        .time_s
        .get(end.min(s.len().saturating_sub(1)))
        .copied()
        .unwrap_or(0.0);
    let band_text = format!(
        "±{:.0} % of the {:.1}° step",
        100.0 * c.settle_band,
        amp.to_degrees()
    );
    [
        Judgement {
            check: Check::DoubletOscillation,
            axis: Some(ax.into()),
            passed: swings <= c.max_swings,
            value: Some(swings as f64),
            limit: Some(c.max_swings as f64),
            at_s: Some(t_end),
            message: format!(
                "{swings} swings across {band_text} in the {span_s:.2} s after the doublet ending at {t_end:.2} s (limit {})",
                c.max_swings
            ),
        },
        Judgement {
            check: Check::Settling,
            axis: Some(ax.into()),
            passed: settled && settle_s <= c.max_settling_s,
            value: Some(settle_s),
            limit: Some(c.max_settling_s),
            at_s: Some(t_end),
            message: if settled {
                format!("within {band_text} {settle_s:.2} s after the doublet ending at {t_end:.2} s (limit {:.2} s)", c.max_settling_s)
            } else {
                format!("never within {band_text} to stay in the {span_s:.2} s after the doublet ending at {t_end:.2} s (limit {:.2} s)", c.max_settling_s)
            },
        },
    ]
}

/// Formats a cost: `1.234e-4`, or `—` for a value that is not a finite number.
fn cost(x: f64, width: usize) -> String {
    if x.is_finite() {
        format!("{:>width$}", format!("{x:.3e}"))
    } else {
        format!("{:>width$}", "—")
    }
}

/// The side-by-side comparison table of several validations, then one line per failed
/// judgement. The yaw columns appear when a row flew a yaw doublet.
pub fn comparison_table(rows: &[Validation]) -> String {
    use std::fmt::Write;
    let yaw = rows.iter().any(|v| v.score(ScoredAxis::Yaw).is_some());
    let mut s = String::new();
    let _ = write!(
        s,
        "  {:<12} {:<9} {:>11} {:>11} {:>11} {:>11} {:>13} {:>13} {:>11} {:>11}",
        "controller",
        "form",
        "J_M roll",
        "J_M pitch",
        "J_r roll",
        "J_r pitch",
        "coupling r→p",
        "coupling p→r",
        "rate err r",
        "rate err p",
    );
    if yaw {
        let _ = write!(
            s,
            " {:>11} {:>11} {:>11}",
            "J_M yaw", "J_r yaw", "rate err y"
        );
    }
    let _ = writeln!(s, "  checks");
    for v in rows {
        let get = |ax: ScoredAxis, f: fn(&AxisScore) -> f64| v.score(ax).map_or(f64::NAN, f);
        let failed = v.failures().count();
        let _ = write!(
            s,
            "  {:<12} {:<9} {} {} {} {} {} {} {} {}",
            v.label,
            form_name(v.controller),
            cost(get(ScoredAxis::Roll, |a| a.j_m), 11),
            cost(get(ScoredAxis::Pitch, |a| a.j_m), 11),
            cost(get(ScoredAxis::Roll, |a| a.j_r), 11),
            cost(get(ScoredAxis::Pitch, |a| a.j_r), 11),
            cost(get(ScoredAxis::Roll, |a| a.coupling_rms), 13),
            cost(get(ScoredAxis::Pitch, |a| a.coupling_rms), 13),
            cost(v.rate_loop_error[0], 11),
            cost(v.rate_loop_error[1], 11),
        );
        if yaw {
            let _ = write!(
                s,
                " {} {} {}",
                cost(get(ScoredAxis::Yaw, |a| a.j_m), 11),
                cost(get(ScoredAxis::Yaw, |a| a.j_r), 11),
                cost(v.yaw_rate_loop_error, 11),
            );
        }
        let verdict = if failed == 0 {
            "pass".to_string()
        } else {
            format!("FAIL ({failed})")
        };
        let _ = writeln!(s, "  {verdict}");
    }
    let tail = rows.first().map_or(0.0, |v| v.tail_s);
    let _ = writeln!(
        s,
        "  (J in rad² over each doublet{}; coupling r→p = pitch RMS during the roll doublet, rad; rate err = Σ(p − M_i p_sp)²/Σ p_sp²{}; form = the inner PID's derivative: px4 on the rate, ardupilot on the error)",
        if tail > 0.0 { format!(" plus {tail} s") } else { String::new() },
        if yaw { "; yaw on the wrapped heading error, against the yaw loop's M_i and M_o" } else { "" }
    );
    for v in rows {
        for j in v.failures() {
            let _ = writeln!(s, "  FAIL {}: {}", v.label, j.line());
        }
    }
    s
}

/// `px4` or `ardupilot`.
pub fn form_name(c: ControllerClass) -> &'static str {
    match c {
        ControllerClass::Px4 => "px4",
        ControllerClass::Ardupilot => "ardupilot",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 0.004;

    /// 8 s at 250 Hz with one roll doublet segment at samples 500..606 (amplitude 0.2 rad), the
    /// roll angle after it decaying as 0.2·e^(−t/τ) from the segment's end.
    fn record(tau: f64) -> (Signals, Vec<Segment>) {
        let n = 2000;
        let mut s = Signals::zeros(n, TS, 10.0);
        let g = Segment {
            axis: Axis::Roll,
            start: 500,
            len: 106,
        };
        for k in g.start..g.start + g.len {
            s.get_mut(Axis::Roll.angle_sp())[k] = if k < 553 { 0.2 } else { -0.2 };
        }
        for k in 606..n {
            let t = (k - 606) as f64 * TS;
            s.get_mut(Axis::Roll.angle())[k] = -0.2 * (-t / tau).exp();
        }
        (s, vec![g])
    }

    fn find(js: &[Judgement], c: Check, ax: Axis) -> &Judgement {
        js.iter()
            .find(|j| j.check == c && j.axis == Some(ax.into()))
            .expect("judgement")
    }

    #[test]
    fn settling_time_of_an_exponential_is_tau_ln_20() {
        for tau in [0.1, 0.3] {
            let (s, segs) = record(tau);
            let js = judge(&s, &segs, 1.0, &Checks::default());
            let st = find(&js, Check::Settling, Axis::Roll);
            // |e| ≤ 5 % of 0.2 from t = τ ln 20 on: the first sample inside, one sample of rounding
            let want = tau * 20f64.ln();
            let got = st.value.unwrap();
            assert!((got - want).abs() <= TS, "τ {tau}: {got} vs {want}");
            assert!(st.passed);
            assert_eq!(
                find(&js, Check::DoubletOscillation, Axis::Roll).value,
                Some(0.0)
            );
        }
        // τ = 0.8 s settles after 2.4 s: past the 1.5 s limit
        let (s, segs) = record(0.8);
        let js = judge(&s, &segs, 1.0, &Checks::default());
        assert!(!find(&js, Check::Settling, Axis::Roll).passed);
    }

    #[test]
    fn a_sine_in_hover_is_its_rms_and_its_swings_are_counted() {
        let (mut s, segs) = record(0.1);
        // 3 Hz sine of 3° on pitch everywhere, and on roll after the doublet: RMS = A/√2
        let a = 3f64.to_radians();
        let w = 2.0 * std::f64::consts::PI * 3.0;
        for k in 0..s.len() {
            let x = a * (w * k as f64 * TS).sin();
            s.get_mut(Axis::Pitch.angle())[k] = x;
            if k >= 606 {
                s.get_mut(Axis::Roll.angle())[k] += x;
            }
            s.get_mut(Axis::Pitch.cmd())[k] = 0.5 + 0.2 * (w * k as f64 * TS).cos();
        }
        let js = judge(&s, &segs, 1.0, &Checks::default());
        let h = find(&js, Check::HoverOscillation, Axis::Pitch);
        assert!(!h.passed);
        // whole periods in the 2 s lead-in: exactly A/√2 to the sampling's rounding
        assert!(
            (h.value.unwrap() - a / 2f64.sqrt()).abs() < 1e-3 * a,
            "{h:?}"
        );
        assert!(h.message.contains("command 0.141 RMS"), "{}", h.message);
        // the roll doublet's 5.58 s after it hold 16 periods: 2 swings a period across ±0.01 rad
        let sw = find(&js, Check::DoubletOscillation, Axis::Roll);
        assert!(
            !sw.passed && (31.0..=34.0).contains(&sw.value.unwrap()),
            "{sw:?}"
        );
        assert!(!find(&js, Check::Settling, Axis::Roll).passed);
        // 4 of 2000 command samples at the limit: 0.2 %, passes; 40 do not
        for k in 0..4 {
            s.get_mut(Axis::Roll.cmd())[k] = -1.0;
        }
        let js = judge(&s, &segs, 1.0, &Checks::default());
        let sat = find(&js, Check::Saturation, Axis::Roll);
        assert!(sat.passed && sat.value == Some(0.002), "{sat:?}");
        for k in 0..40 {
            s.get_mut(Axis::Roll.cmd())[k] = 1.0;
        }
        let js = judge(&s, &segs, 1.0, &Checks::default());
        assert!(!find(&js, Check::Saturation, Axis::Roll).passed);
    }

    #[test]
    fn the_baseline_passes_in_both_forms_and_destabilising_gains_diverge() {
        let v = Vehicle::default();
        let mi = ReferenceModel::second_order(20.0, 0.4, 0, v.ts).unwrap();
        let mo = ReferenceModel::second_order(10.0, 0.7, 0, v.ts).unwrap();
        for class in [ControllerClass::Px4, ControllerClass::Ardupilot] {
            let r = validate_with(
                "b",
                &v,
                &Gains::baseline(),
                class,
                (&mi, &mo),
                1,
                &Options::default(),
            )
            .unwrap();
            assert!(
                r.passed,
                "{class:?}: {:?}",
                r.failures().collect::<Vec<_>>()
            );
            assert_eq!(r.controller, class);
        }
        // a hover flight has no doublet to score: judged, not failed for its missing costs
        let hover = Options {
            experiment: Experiment::new(super::super::ExperimentKind::Hover(4.0)),
            ..Options::default()
        };
        let r = validate_with(
            "h",
            &v,
            &Gains::baseline(),
            ControllerClass::Px4,
            (&mi, &mo),
            1,
            &hover,
        )
        .unwrap();
        assert!(
            r.passed && r.axes.is_empty(),
            "{:?}",
            r.failures().collect::<Vec<_>>()
        );
        let h = r
            .judgements
            .iter()
            .find(|j| j.check == Check::HoverOscillation)
            .unwrap();
        assert!(h.value.unwrap() < 0.3f64.to_radians(), "{h:?}");
        let mut g = Gains::baseline();
        g.inner_p *= -1.0;
        let r = validate_with(
            "bad",
            &v,
            &g,
            ControllerClass::Px4,
            (&mi, &mo),
            1,
            &Options::default(),
        )
        .unwrap();
        assert!(!r.passed && r.axes.is_empty());
        assert_eq!(r.judgements.len(), 1);
        assert_eq!(r.judgements[0].check, Check::Divergence);
        assert!(matches!(
            validate("bad", &v, &g, ControllerClass::Px4, &mi, &mo, 1),
            Err(SimError::Diverged { .. })
        ));
        let table = comparison_table(&[r]);
        assert!(
            !table.contains("NaN") && table.contains("FAIL bad: divergence"),
            "{table}"
        );
    }
}
