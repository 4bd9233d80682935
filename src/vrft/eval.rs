//! Doublet evaluation (METHOD §8, paper eqs. 28-29), per manoeuvre the detector finds
//! ([`crate::window::detect`]): over its segment, on the deviation from its trim φ̄ (the
//! set-point's median over the quiet span before it),
//!
//! ```text
//! J_M = mean(((φ − φ̄) − M_o (φ_o − φ̄))²)      J_r = mean(((φ − φ̄) − (φ_o − φ̄))²)    (rad²)
//! ```
//!
//! with `M_o (φ_o − φ̄)` filtered over the whole record from a zero state (computed as
//! `M_o φ_o − φ̄ · step`, one filter per axis however many manoeuvres), and the coupling: the
//! RMS of the other axis's angle, less that axis's set-point trim, over the same segment (rad).
//! With a zero trim this is exactly METHOD §8's computation. Each axis's row is the mean over
//! its manoeuvres (the paper's Table 5).
//!
//! Yaw is scored the same way on the heading ([`yaw_view`]): the heading set-point made
//! continuous (each sample the last plus the wrapped difference) and the heading that
//! set-point less the wrapped error `angle_error(yaw_sp, yaw)`, so every cost is computed on
//! the wrapped heading error and a heading that crosses ±π scores as one that does not. The
//! coupling of a yaw manoeuvre is the RMS tilt error `√((φ − φ_o)² + (ϑ − ϑ_o)²)` over it.

use super::reference::ReferenceModel;
use crate::signals::{angle_error, Axis, Channel, Signals};
use crate::units::Seconds;
use crate::window::detect::{self, DetectOptions, Manoeuvre, Rejected, Shape};

/// The axis a score is for: roll or pitch (the [`Axis`] pair) or yaw (scored on the wrapped
/// heading error). Serialised `"roll"`, `"pitch"`, `"yaw"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ScoredAxis {
    /// Roll.
    Roll,
    /// Pitch.
    Pitch,
    /// Yaw (heading).
    Yaw,
}

impl ScoredAxis {
    /// `"roll"`, `"pitch"` or `"yaw"`.
    pub fn name(self) -> &'static str {
        match self {
            ScoredAxis::Roll => "roll",
            ScoredAxis::Pitch => "pitch",
            ScoredAxis::Yaw => "yaw",
        }
    }

    /// The roll/pitch axis, None for yaw.
    pub fn pair(self) -> Option<Axis> {
        match self {
            ScoredAxis::Roll => Some(Axis::Roll),
            ScoredAxis::Pitch => Some(Axis::Pitch),
            ScoredAxis::Yaw => None,
        }
    }
}

impl From<Axis> for ScoredAxis {
    fn from(a: Axis) -> ScoredAxis {
        match a {
            Axis::Roll => ScoredAxis::Roll,
            Axis::Pitch => ScoredAxis::Pitch,
        }
    }
}

impl PartialEq<Axis> for ScoredAxis {
    fn eq(&self, a: &Axis) -> bool {
        self.pair() == Some(*a)
    }
}

impl PartialEq<ScoredAxis> for Axis {
    fn eq(&self, a: &ScoredAxis) -> bool {
        a == self
    }
}

/// Scores of one axis: the mean over its manoeuvres.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AxisScore {
    /// Axis whose set-point moved.
    pub axis: ScoredAxis,
    /// Start of the first segment, s.
    pub start_s: Seconds,
    /// End of the last segment, s.
    pub end_s: Seconds,
    /// Samples in the segments (summed).
    pub samples: usize,
    /// Model-matching cost, rad² (mean over the manoeuvres).
    pub j_m: f64,
    /// Tracking cost, rad² (mean over the manoeuvres).
    pub j_r: f64,
    /// RMS of the other axis's angle over the segments, rad (mean over the manoeuvres).
    pub coupling_rms: f64,
}

/// Scores of one manoeuvre.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DoubletScore {
    /// Axis whose set-point moved.
    pub axis: ScoredAxis,
    /// What found it: `doublet`, `pulse` or `3211`, or `manual` for a `--window` span.
    pub rule: &'static str,
    /// Segment start, s.
    pub start_s: Seconds,
    /// Segment end, s.
    pub end_s: Seconds,
    /// First sample of the segment.
    pub first: usize,
    /// Last sample of the segment.
    pub last: usize,
    /// Samples in the segment.
    pub samples: usize,
    /// Amplitude, rad (see [`Manoeuvre::amplitude`]).
    pub amplitude: f64,
    /// Duration of the manoeuvre, s.
    pub period_s: Seconds,
    /// Set-point trim removed, rad.
    pub trim: f64,
    /// Model-matching cost, rad².
    pub j_m: f64,
    /// Tracking cost, rad².
    pub j_r: f64,
    /// RMS of the other axis's angle (less its trim) over the segment, rad.
    pub coupling_rms: f64,
    /// The detector's confidence in [0, 1].
    pub confidence: f64,
}

/// A whole evaluation: per axis, per manoeuvre, and what was refused.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// Per axis, the mean over its manoeuvres (roll first).
    pub axes: Vec<AxisScore>,
    /// Per manoeuvre, roll first, each axis in time order.
    pub doublets: Vec<DoubletScore>,
    /// Spans refused, with why.
    pub rejected: Vec<Rejected>,
}

/// The text of [`EvalError::NoneUsable`]: with no span refused, the reason alone; with one,
/// that span's; with more, the count and the first.
fn none_usable(count: usize, first: &str) -> String {
    let why = match count {
        0 => first.to_string(),
        1 => format!("1 span refused: {first}"),
        n => format!("{n} spans refused; the first: {first}"),
    };
    format!("no usable doublet, pulse or 3-2-1-1 in the set-points ({why}); see `vrft windows` for every span and why")
}

/// Why a record cannot be scored.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum EvalError {
    /// Neither set-point moves.
    #[error("no doublet: roll_sp and pitch_sp are zero throughout the record; evaluation scores the response to a non-zero attitude set-point (fly or simulate a doublet)")]
    NoDoublet,
    /// The set-points move, but no manoeuvre was usable.
    #[error("{}", none_usable(*count, first))]
    NoneUsable {
        /// Spans refused.
        count: usize,
        /// The first refusal's reason.
        first: String,
    },
    /// Non-finite data.
    #[error("the record has non-finite values in {0}")]
    NotFinite(&'static str),
}

/// Per-axis means of every manoeuvre the detector accepts (tail in seconds after each).
///
/// # Errors
/// As [`evaluate_flight`].
pub fn evaluate(
    s: &Signals,
    mo: &ReferenceModel,
    tail: Seconds,
) -> Result<Vec<AxisScore>, EvalError> {
    let opts = DetectOptions {
        tail_s: tail,
        ..DetectOptions::default()
    };
    Ok(evaluate_flight(s, mo, &opts)?.axes)
}

/// Scores one manoeuvre (see the module doc).
pub fn score(s: &Signals, mo: &ReferenceModel, m: &Manoeuvre) -> DoubletScore {
    let sp = s.get(m.axis.angle_sp());
    let model = mo.filter(sp, 0.0);
    let step = mo.filter(&vec![1.0; sp.len()], 0.0);
    score_with(s, m, &model, &step)
}

/// [`score`] with the set-point's model response `M_o φ_o` and the model's step response, both
/// from a zero state at the record's start, computed once per axis: by linearity
/// `M_o (φ_o − φ̄) = M_o φ_o − φ̄ · step` (exactly `M_o φ_o` for a zero trim).
fn score_with(s: &Signals, m: &Manoeuvre, model_sp: &[f64], step: &[f64]) -> DoubletScore {
    let ax = m.axis;
    let y = s.get(ax.angle());
    let sp = s.get(ax.angle_sp());
    let other = s.get(ax.other().angle());
    let trim = m.trim;
    let last = m.last.min(s.len().saturating_sub(1));
    let r = m.first..last + 1;
    let n = r.len().max(1) as f64;
    let (mut sm, mut sr, mut sc) = (0.0, 0.0, 0.0);
    for k in r.clone() {
        let (Some(yk), Some(spk), Some(mk), Some(stk), Some(ok)) = (
            y.get(k),
            sp.get(k),
            model_sp.get(k),
            step.get(k),
            other.get(k),
        ) else {
            break;
        };
        let yk = yk - trim;
        let dk = spk - trim;
        let mk = mk - trim * stk;
        let ok = ok - m.other_trim;
        sm += (yk - mk).powi(2);
        sr += (yk - dk).powi(2);
        sc += ok * ok;
    }
    DoubletScore {
        axis: ax.into(),
        rule: m.shape.name(),
        start_s: s.time_s.get(m.first).copied().unwrap_or(0.0),
        end_s: s.time_s.get(last).copied().unwrap_or(0.0),
        first: m.first,
        last,
        samples: r.len(),
        amplitude: m.amplitude,
        period_s: m.period_s,
        trim,
        j_m: sm / n,
        j_r: sr / n,
        coupling_rms: (sc / n).sqrt(),
        confidence: m.confidence,
    }
}

/// Detects the manoeuvres (METHOD §8's segments: on a simulated doublet, exactly the first to
/// the last non-zero set-point sample) and scores each; the axis rows are the means. Roll and
/// pitch only: [`evaluate_with_yaw`] scores yaw too.
///
/// # Errors
/// [`EvalError::NotFinite`] for non-finite angles or set-points, [`EvalError::NoDoublet`] when
/// both set-points are zero throughout, [`EvalError::NoneUsable`] when they move but every span
/// was refused.
pub fn evaluate_flight(
    s: &Signals,
    mo: &ReferenceModel,
    opts: &DetectOptions,
) -> Result<Evaluation, EvalError> {
    evaluate_with_yaw(s, mo, None, opts)
}

/// [`evaluate_flight`], and with `yaw_mo` (the yaw loop's M_o) the heading set-point's
/// manoeuvres too, when the record has `yaw` and `yaw_sp` (rows `"yaw"`, refusals prefixed
/// `yaw:`).
///
/// # Errors
/// As [`evaluate_flight`]; a record whose only manoeuvres are yaw ones is scored, not refused.
pub fn evaluate_with_yaw(
    s: &Signals,
    mo: &ReferenceModel,
    yaw_mo: Option<&ReferenceModel>,
    opts: &DetectOptions,
) -> Result<Evaluation, EvalError> {
    check_finite(s)?;
    let det = detect::detect(s, opts);
    let mut doublets = score_detected(s, mo, &det.manoeuvres);
    let mut rejected = det.rejected;
    let (mut yaw_moves, mut yaw_refused) = (false, false);
    if let (Some(ymo), Some(view)) = (yaw_mo, yaw_view(s)) {
        let yd = detect::detect(&view, opts);
        yaw_moves = !yd.manoeuvres.is_empty();
        yaw_refused = !yd.rejected.is_empty();
        doublets.extend(
            score_detected(&view, ymo, &yd.manoeuvres)
                .into_iter()
                .map(as_yaw),
        );
        rejected.extend(yd.rejected.into_iter().map(|mut r| {
            r.axis = None;
            r.why = format!("yaw: {}", r.why);
            r
        }));
    }
    let axes = means(&doublets);
    if axes.is_empty() {
        let still = !yaw_moves
            && !yaw_refused
            && Axis::BOTH
                .iter()
                .all(|a| s.get(a.angle_sp()).iter().all(|v| *v == 0.0));
        return Err(match rejected.first() {
            _ if still => EvalError::NoDoublet,
            Some(r) => EvalError::NoneUsable {
                count: rejected.len(),
                first: r.why.clone(),
            },
            None => EvalError::NoneUsable {
                count: 0,
                first: "the set-points move, but by no step larger than the detector's threshold (0.5° or 6 σ of the noise)".into(),
            },
        });
    }
    Ok(Evaluation {
        axes,
        doublets,
        rejected,
    })
}

/// Every angle and set-point the scores read is finite (yaw's when present).
fn check_finite(s: &Signals) -> Result<(), EvalError> {
    let pair = Axis::BOTH
        .into_iter()
        .flat_map(|a| [a.angle(), a.angle_sp()]);
    for c in pair.chain([Channel::Yaw, Channel::YawSp]) {
        if s.get(c).iter().any(|v| !v.is_finite()) {
            return Err(EvalError::NotFinite(c.name()));
        }
    }
    Ok(())
}

/// Scores detected manoeuvres, each axis's M_o response filtered once.
fn score_detected(s: &Signals, mo: &ReferenceModel, ms: &[Manoeuvre]) -> Vec<DoubletScore> {
    if ms.is_empty() {
        return Vec::new();
    }
    let step = mo.filter(&vec![1.0; s.len()], 0.0);
    let models: Vec<Vec<f64>> = Axis::BOTH
        .iter()
        .map(|a| {
            if ms.iter().any(|m| m.axis == *a) {
                mo.filter(s.get(a.angle_sp()), 0.0)
            } else {
                Vec::new()
            }
        })
        .collect();
    ms.iter()
        .map(|m| score_with(s, m, &models[m.axis.index()], &step))
        .collect()
}

/// A score of the [`yaw_view`]'s roll slot relabelled as yaw.
fn as_yaw(mut d: DoubletScore) -> DoubletScore {
    d.axis = ScoredAxis::Yaw;
    d
}

/// The record with yaw in the roll slots, for the detector and the scorer: `roll_sp` the heading
/// set-point made continuous (each sample the last plus the wrapped difference), `roll` that
/// set-point less `angle_error(yaw_sp, yaw)`, `roll_cmd` the yaw command; `pitch` the tilt error
/// `√((φ − φ_o)² + (ϑ − ϑ_o)²)` (the coupling of a yaw manoeuvre) with `pitch_sp` and
/// `pitch_cmd` 0. None when the record has no `yaw` or no `yaw_sp`.
pub fn yaw_view(s: &Signals) -> Option<Signals> {
    let (y, sp) = (s.get(Channel::Yaw), s.get(Channel::YawSp));
    let n = s.len();
    if y.len() != n || sp.len() != n || n == 0 {
        return None;
    }
    let mut sp_c = Vec::with_capacity(n);
    for (k, &x) in sp.iter().enumerate() {
        let next = match k.checked_sub(1) {
            Some(j) => sp_c[j] + angle_error(x, sp[j]),
            None => x,
        };
        sp_c.push(next);
    }
    let y_c: Vec<f64> = (0..n).map(|k| sp_c[k] - angle_error(sp[k], y[k])).collect();
    let err = |a: Axis, k: usize| s.get(a.angle())[k] - s.get(a.angle_sp())[k];
    let tilt: Vec<f64> = (0..n)
        .map(|k| err(Axis::Roll, k).hypot(err(Axis::Pitch, k)))
        .collect();
    let cmd = match s.get(Channel::YawCmd) {
        c if c.len() == n => c.to_vec(),
        _ => vec![0.0; n],
    };
    let mut v = s.clone();
    *v.get_mut(Channel::Roll) = y_c;
    *v.get_mut(Channel::RollSp) = sp_c;
    *v.get_mut(Channel::RollCmd) = cmd;
    *v.get_mut(Channel::Pitch) = tilt;
    *v.get_mut(Channel::PitchSp) = vec![0.0; n];
    *v.get_mut(Channel::PitchCmd) = vec![0.0; n];
    Some(v)
}

/// Scores the yaw spans `(first, last)` of `s` (sample indices, plus `tail` s) against the yaw
/// M_o `mo`, as [`evaluate_spans`] scores roll and pitch ones, on the wrapped heading error.
/// Empty when the record has no `yaw` or `yaw_sp`.
///
/// # Errors
/// [`EvalError::NotFinite`] for a non-finite heading or set-point.
pub fn evaluate_yaw_spans(
    s: &Signals,
    mo: &ReferenceModel,
    spans: &[(usize, usize)],
    tail: Seconds,
) -> Result<Vec<DoubletScore>, EvalError> {
    check_finite(s)?;
    let Some(view) = yaw_view(s) else {
        return Ok(Vec::new());
    };
    let windows: Vec<crate::window::Window> = spans
        .iter()
        .map(|&(first, last)| crate::window::Window {
            axis: Some(Axis::Roll),
            first,
            last,
            source: "yaw".into(),
        })
        .collect();
    let e = evaluate_spans(&view, mo, &windows, tail)?;
    Ok(e.doublets.into_iter().map(as_yaw).collect())
}

/// Per-axis means of scored manoeuvres, roll, pitch then yaw (one manoeuvre: its own numbers).
pub fn axis_means(doublets: &[DoubletScore]) -> Vec<AxisScore> {
    means(doublets)
}

/// Scores the user's spans (`vrft eval --window`) instead of the detected manoeuvres: each span
/// on each axis it serves, the trim taken as the median set-point over the 0.25 s before it
/// (the record's first sample when it starts there), rule `manual`, confidence 1.
///
/// # Errors
/// [`EvalError::NotFinite`] for non-finite angles or set-points.
pub fn evaluate_spans(
    s: &Signals,
    mo: &ReferenceModel,
    spans: &[crate::window::Window],
    tail: Seconds,
) -> Result<Evaluation, EvalError> {
    for ax in Axis::BOTH {
        for c in [ax.angle(), ax.angle_sp()] {
            if s.get(c).iter().any(|v| !v.is_finite()) {
                return Err(EvalError::NotFinite(c.name()));
            }
        }
    }
    let n = s.len();
    let quiet = ((0.25 / s.ts).round() as usize).max(1);
    let extra = if tail > 0.0 {
        (tail / s.ts).round() as usize
    } else {
        0
    };
    let step = mo.filter(&vec![1.0; n], 0.0);
    let models: Vec<Vec<f64>> = Axis::BOTH
        .iter()
        .map(|a| mo.filter(s.get(a.angle_sp()), 0.0))
        .collect();
    let mut doublets = Vec::new();
    for ax in Axis::BOTH {
        for w in spans.iter().filter(|w| w.serves(ax)) {
            if w.first >= n {
                continue;
            }
            let trim_of = |c: crate::signals::Channel| {
                let x = s.get(c);
                let lo = w.first.saturating_sub(quiet);
                if w.first > lo {
                    detect::median(x.get(lo..w.first).unwrap_or(&[]))
                } else {
                    x.get(w.first).copied().unwrap_or(0.0)
                }
            };
            let trim = trim_of(ax.angle_sp());
            let seg = s
                .get(ax.angle_sp())
                .get(w.first..=w.last.min(n - 1))
                .unwrap_or(&[]);
            let (lo, hi) = seg
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v - trim), b.max(v - trim))
                });
            let m = Manoeuvre {
                axis: ax,
                shape: Shape::Doublet,
                first: w.first,
                last: (w.last + extra).min(n - 1),
                trim,
                other_trim: trim_of(ax.other().angle_sp()),
                amplitude: if hi >= lo { 0.5 * (hi - lo) } else { 0.0 },
                period_s: (w.last.min(n - 1) + 1 - w.first) as f64 * s.ts,
                confidence: 1.0,
            };
            let mut d = score_with(s, &m, &models[ax.index()], &step);
            d.rule = "manual";
            doublets.push(d);
        }
    }
    Ok(Evaluation {
        axes: means(&doublets),
        doublets,
        rejected: Vec::new(),
    })
}

/// Per-axis means of scored manoeuvres (one manoeuvre: its own numbers).
fn means(doublets: &[DoubletScore]) -> Vec<AxisScore> {
    let mut axes = Vec::new();
    for ax in [ScoredAxis::Roll, ScoredAxis::Pitch, ScoredAxis::Yaw] {
        let own: Vec<&DoubletScore> = doublets.iter().filter(|d| d.axis == ax).collect();
        let (Some(first), Some(last)) = (own.first(), own.last()) else {
            continue;
        };
        let k = own.len() as f64;
        let mean = |f: fn(&DoubletScore) -> f64| {
            if own.len() == 1 {
                f(own[0])
            } else {
                own.iter().map(|d| f(d)).sum::<f64>() / k
            }
        };
        axes.push(AxisScore {
            axis: ax,
            start_s: first.start_s,
            end_s: last.end_s,
            samples: own.iter().map(|d| d.samples).sum(),
            j_m: mean(|d| d.j_m),
            j_r: mean(|d| d.j_r),
            coupling_rms: mean(|d| d.coupling_rms),
        });
    }
    axes
}

/// The shape of a scored manoeuvre from its rule name.
pub fn shape_of(rule: &str) -> Option<Shape> {
    [Shape::Doublet, Shape::Pulse, Shape::M3211]
        .into_iter()
        .find(|s| s.name() == rule)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::Channel;

    #[test]
    fn a_response_equal_to_the_model_has_zero_j_m() {
        let mo = ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap();
        let mut s = Signals::zeros(500, 0.004, 3.0);
        for k in 100..150 {
            s.get_mut(Channel::RollSp)[k] = 0.3;
        }
        for k in 150..200 {
            s.get_mut(Channel::RollSp)[k] = -0.3;
        }
        let resp = mo.filter(s.get(Channel::RollSp), 0.0);
        *s.get_mut(Channel::Roll) = resp.clone();
        s.get_mut(Channel::Pitch)[120] = 0.1;
        let sc = evaluate(&s, &mo, 0.0).unwrap();
        assert_eq!(sc.len(), 1);
        assert_eq!(sc[0].axis, Axis::Roll);
        assert_eq!(sc[0].samples, 100);
        assert!(sc[0].j_m < 1e-30);
        let jr: f64 = (100..200)
            .map(|k| (resp[k] - s.get(Channel::RollSp)[k]).powi(2))
            .sum::<f64>()
            / 100.0;
        assert!((sc[0].j_r - jr).abs() < 1e-15);
        assert!((sc[0].coupling_rms - (0.01f64 / 100.0).sqrt()).abs() < 1e-15);
        // a tail extends the segment
        let sc = evaluate(&s, &mo, 0.2).unwrap();
        assert_eq!(sc[0].samples, 150);
        assert_eq!(
            evaluate(&Signals::zeros(10, 0.004, 0.0), &mo, 0.0),
            Err(EvalError::NoDoublet)
        );
    }

    #[test]
    fn a_trim_is_removed_and_several_doublets_are_averaged() {
        let mo = ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap();
        let n = 3000;
        let trim = 0.04;
        let mut s = Signals::zeros(n, 0.004, 0.0);
        let dbl = |k: usize, at: usize, a: f64| match k.wrapping_sub(at) {
            0..=52 => a,
            53..=105 => -a,
            _ => 0.0,
        };
        let dev: Vec<f64> = (0..n)
            .map(|k| dbl(k, 500, 0.3) + dbl(k, 1800, 0.1))
            .collect();
        *s.get_mut(Channel::RollSp) = dev.iter().map(|v| v + trim).collect();
        // the vehicle follows the model on the deviation, with 10 % more on the second doublet
        let resp = mo.filter(&dev, 0.0);
        *s.get_mut(Channel::Roll) = resp
            .iter()
            .enumerate()
            .map(|(k, v)| trim + if k >= 1700 { 1.1 * v } else { *v })
            .collect();
        let e = evaluate_flight(&s, &mo, &DetectOptions::default()).unwrap();
        assert_eq!(e.doublets.len(), 2);
        assert_eq!((e.doublets[0].first, e.doublets[0].last), (500, 605));
        assert_eq!((e.doublets[1].first, e.doublets[1].last), (1800, 1905));
        assert!((e.doublets[0].trim - trim).abs() < 1e-15);
        assert!(e.doublets[0].j_m < 1e-28, "{}", e.doublets[0].j_m);
        let jm2: f64 = (1800..1906).map(|k| (0.1 * resp[k]).powi(2)).sum::<f64>() / 106.0;
        assert!((e.doublets[1].j_m - jm2).abs() < 1e-12 * jm2.max(1e-30) + 1e-18);
        assert!((e.axes[0].j_m - 0.5 * (e.doublets[0].j_m + e.doublets[1].j_m)).abs() < 1e-18);
        assert_eq!(e.axes[0].samples, 212);
        // the same spans given by hand score the same
        let spans: Vec<crate::window::Window> = e
            .doublets
            .iter()
            .map(|d| crate::window::Window {
                axis: d.axis.pair(),
                first: d.first,
                last: d.last,
                source: "manual".into(),
            })
            .collect();
        let m = evaluate_spans(&s, &mo, &spans, 0.0).unwrap();
        assert_eq!(m.doublets.len(), 2);
        for (a, b) in m.doublets.iter().zip(&e.doublets) {
            assert_eq!(a.rule, "manual");
            assert_eq!((a.first, a.last), (b.first, b.last));
            assert!(
                (a.j_m - b.j_m).abs() <= 1e-12 * b.j_m.max(1e-20),
                "{} vs {}",
                a.j_m,
                b.j_m
            );
            assert!((a.amplitude - b.amplitude).abs() < 1e-12);
        }
    }
}
