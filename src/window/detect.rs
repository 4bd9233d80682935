//! Set-point manoeuvres flown by a pilot: per axis, the steps of the attitude
//! set-point, grouped into manoeuvres that leave the trim and return to it (a single pulse, a
//! doublet, a 3-2-1-1), with their segment, amplitude, period, trim and a confidence, and every
//! span that was seen but refused (a two-axis input, a saturated vehicle, a trim change, an
//! unrecognised shape), with why.
//!
//! The detector, per axis:
//! 1. `m` = the set-point through a 5-sample running median (an ideal step passes unchanged;
//!    single-sample spikes go);
//! 2. `c(k) = m(k) − m(k − L)` with `L` = 0.04 s: a step of height A gives |c| = A over L samples,
//!    slow stick drift gives almost nothing;
//! 3. the step threshold is `max(6 σ_c, min_step)`, σ_c = 1.4826 · median|c| (the MAD of the
//!    lagged differences, so the steps themselves barely move it); runs of |c| above it are steps;
//! 4. starting from the trim (the median of `m` over the quiet span before the first step), the
//!    plateaus after each step are followed until one is back at the trim (within half the
//!    threshold); their signs and durations classify the manoeuvre;
//! 5. the segment runs from the first to the last sample of `m` farther than half the threshold
//!    from the trim. On a simulated doublet (set-point exactly 0 outside the manoeuvre) this is
//!    exactly METHOD §8's segment: the first to the last non-zero sample.

use crate::signals::{Axis, Signals};
use crate::units::Seconds;

/// Moment commands at or beyond this fraction of the normalised range count as saturated.
pub const SATURATION: f64 = 0.99;

/// Options of the manoeuvre detector; `Default` gives the documented values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectOptions {
    /// Smallest set-point step that counts as a pilot input, rad. Default 0.5° (0.00873 rad).
    pub min_step: f64,
    /// Longest a plateau may last inside a manoeuvre, s; a step that stays away longer is a trim
    /// change or a held input. Default 3.
    pub max_plateau_s: Seconds,
    /// Quiet span before a manoeuvre the trim is taken from, and after it the level it
    /// returns to, s. Default 0.25 (short, so the stick's slow wander barely moves the median).
    pub quiet_s: Seconds,
    /// Seconds added after each segment (METHOD §8's tail). Default 0.
    pub tail_s: Seconds,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            min_step: 0.5_f64.to_radians(),
            max_plateau_s: 3.0,
            quiet_s: 0.25,
            tail_s: 0.0,
        }
    }
}

/// The shape of a manoeuvre.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Shape {
    /// One way, then the other, then back (two plateaus of opposite sign).
    #[serde(rename = "doublet")]
    Doublet,
    /// One way and back (one plateau).
    #[serde(rename = "pulse")]
    Pulse,
    /// Four alternating plateaus lasting 3, 2, 1 and 1 units.
    #[serde(rename = "3211")]
    M3211,
}

impl Shape {
    /// `doublet`, `pulse` or `3211` (the rule names `vrft windows` prints).
    pub fn name(self) -> &'static str {
        match self {
            Shape::Doublet => "doublet",
            Shape::Pulse => "pulse",
            Shape::M3211 => "3211",
        }
    }
}

/// A manoeuvre found in one axis's set-point.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Manoeuvre {
    /// Axis whose set-point moved.
    pub axis: Axis,
    /// Its shape.
    pub shape: Shape,
    /// First sample of the segment (inclusive).
    pub first: usize,
    /// Last sample of the segment (inclusive, tail included).
    pub last: usize,
    /// Set-point trim before the manoeuvre (median of the quiet span), rad.
    pub trim: f64,
    /// The other axis's set-point trim over the same quiet span, rad.
    pub other_trim: f64,
    /// Amplitude, rad: half the peak-to-peak of the plateaus (doublet, 3-2-1-1), or the plateau's
    /// distance from the trim (pulse).
    pub amplitude: f64,
    /// Duration of the manoeuvre, s (a doublet's full period, a pulse's width, a 3-2-1-1's seven
    /// units), without the tail.
    pub period_s: Seconds,
    /// Confidence in [0, 1]: the product of the amplitude's distance from the noise, the
    /// symmetry of the levels, the regularity of the timing and the flatness of the plateaus (1
    /// for an ideal simulated doublet).
    pub confidence: f64,
}

/// A span that was seen and refused.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Rejected {
    /// Axis, when the span belongs to one.
    pub axis: Option<Axis>,
    /// First sample.
    pub first: usize,
    /// Last sample.
    pub last: usize,
    /// What kind of span it was (`doublet`, `pulse`, `3211`, `step`, `manoeuvre`, `broadband`).
    pub rule: &'static str,
    /// Why it was refused, and what to do.
    pub why: String,
}

/// What the detector found in a record.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Detection {
    /// Accepted manoeuvres, roll first, each axis in time order.
    pub manoeuvres: Vec<Manoeuvre>,
    /// Refused spans.
    pub rejected: Vec<Rejected>,
}

/// A set-point step: a run of lagged differences above the threshold.
#[derive(Clone, Copy, Debug)]
struct Step {
    /// First and last sample of the run of |c| > threshold.
    a: usize,
    b: usize,
}

/// One axis's filtered set-point, lagged differences and thresholds.
struct AxisScan {
    m: Vec<f64>,
    steps: Vec<Step>,
    thr: f64,
    sigma_m: f64,
}

/// The running median of 5 samples (the window shrinks at the ends).
pub fn median5(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let mut out = Vec::with_capacity(n);
    let mut buf = [0.0f64; 5];
    for k in 0..n {
        let lo = k.saturating_sub(2);
        let hi = (k + 3).min(n);
        let w = x.get(lo..hi).unwrap_or(&[]);
        let len = w.len();
        buf[..len].copy_from_slice(w);
        let b = &mut buf[..len];
        b.sort_by(f64::total_cmp);
        out.push(b.get(len / 2).copied().unwrap_or(0.0));
    }
    out
}

/// The median of a slice (0 when empty), leaving the input untouched.
pub fn median(x: &[f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let mut v = x.to_vec();
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// The robust standard deviation 1.4826 · median|x − median x|.
pub fn mad_sigma(x: &[f64]) -> f64 {
    let med = median(x);
    let dev: Vec<f64> = x.iter().map(|v| (v - med).abs()).collect();
    1.4826 * median(&dev)
}

/// The lag of the step detector at sample time `ts` (0.04 s, at least 2 samples).
pub fn step_lag(ts: Seconds) -> usize {
    ((0.04 / ts).round() as usize).max(2)
}

fn scan(sp: &[f64], ts: Seconds, min_step: f64) -> AxisScan {
    let m = median5(sp);
    let lag = step_lag(ts);
    let c: Vec<f64> = (0..m.len())
        .map(
            |k| match (k.checked_sub(lag).and_then(|j| m.get(j)), m.get(k)) {
                (Some(a), Some(b)) => b - a,
                _ => 0.0,
            },
        )
        .collect();
    let sigma_c = mad_sigma(&c);
    let thr = (6.0 * sigma_c).max(min_step);
    let d: Vec<f64> = sp.windows(2).map(|w| w[1] - w[0]).collect();
    let sigma_m = mad_sigma(&d) / std::f64::consts::SQRT_2;
    let mut steps: Vec<(Step, bool)> = Vec::new();
    let mut k = 0;
    while k < c.len() {
        if c[k].abs() <= thr || !c[k].is_finite() {
            k += 1;
            continue;
        }
        let up = c[k] > 0.0;
        let a = k;
        while k < c.len() && c[k].abs() > thr && (c[k] > 0.0) == up {
            k += 1;
        }
        let b = k - 1;
        match steps.last_mut() {
            // same direction, close behind: one (ramped) step
            Some((s, u)) if *u == up && a <= s.b + lag => s.b = b,
            _ => steps.push((Step { a, b }, up)),
        }
    }
    AxisScan {
        m,
        steps: steps.into_iter().map(|(s, _)| s).collect(),
        thr,
        sigma_m,
    }
}

/// Finds the pilot's manoeuvres on both axes and what was refused (see the module doc).
pub fn detect(s: &Signals, opts: &DetectOptions) -> Detection {
    let ts = s.ts;
    let mut out = Detection::default();
    if s.len() < 8 || !(ts.is_finite() && ts > 0.0) {
        return out;
    }
    let scans = [
        scan(s.get(Axis::Roll.angle_sp()), ts, opts.min_step),
        scan(s.get(Axis::Pitch.angle_sp()), ts, opts.min_step),
    ];
    for ax in Axis::BOTH {
        detect_axis(s, ax, &scans, opts, &mut out);
    }
    // METHOD §15: a manoeuvre flown while disarmed or on the ground is not scored
    let (flying, grounded): (Vec<Manoeuvre>, Vec<Manoeuvre>) = out
        .manoeuvres
        .into_iter()
        .partition(|m| super::flying_runs(s, m.first, m.last).grounded.is_empty());
    out.manoeuvres = flying;
    for m in grounded {
        let runs = super::flying_runs(s, m.first, m.last);
        out.rejected
            .extend(runs.refusals(s, Some(m.axis), m.shape.name()));
    }
    out
}

fn span_median(m: &[f64], lo: usize, hi: usize) -> f64 {
    median(m.get(lo..hi.min(m.len())).unwrap_or(&[]))
}

/// What one axis's detection reads: the scans, the sample counts of the options, the tolerances.
struct AxisCtx<'a> {
    s: &'a Signals,
    ax: Axis,
    sc: &'a AxisScan,
    other: &'a AxisScan,
    ts: f64,
    n: usize,
    lag: usize,
    tol: f64,
    quiet: usize,
    max_plateau: usize,
    tail: usize,
    max_plateau_s: f64,
}

/// How a run of plateaus ended: back at the trim at step `j` (the level there is `after`),
/// or held at `level` from step `j` longer than `--max-plateau`.
enum PlateauEnd {
    Returned { j: usize, after: f64 },
    Held { j: usize, level: f64 },
}

/// The plateaus a manoeuvre went through: (deviation from trim, start, end excl.), and its end.
struct Plateaus {
    levels: Vec<(f64, usize, usize)>,
    end: PlateauEnd,
}

impl<'a> AxisCtx<'a> {
    fn new(s: &'a Signals, ax: Axis, scans: &'a [AxisScan; 2], opts: &DetectOptions) -> Self {
        let ts = s.ts;
        let sc = &scans[ax.index()];
        let samples = |secs: f64| ((secs / ts).round() as usize).max(1);
        AxisCtx {
            s,
            ax,
            sc,
            other: &scans[ax.other().index()],
            ts,
            n: s.len(),
            lag: step_lag(ts),
            tol: 0.5 * sc.thr,
            quiet: samples(opts.quiet_s),
            max_plateau: samples(opts.max_plateau_s),
            tail: if opts.tail_s > 0.0 {
                (opts.tail_s / ts).round() as usize
            } else {
                0
            },
            max_plateau_s: opts.max_plateau_s,
        }
    }

    /// The quiet span before the first step (its start), and the trims of both axes over it.
    fn trims(&self, first_step: Step, prev_end: usize) -> (usize, f64, f64) {
        let m = &self.sc.m;
        let q_hi = first_step.a.saturating_sub(self.lag).max(prev_end);
        let q_lo = q_hi.saturating_sub(self.quiet).max(prev_end);
        if q_hi > q_lo {
            let trim = span_median(m, q_lo, q_hi);
            (q_lo, trim, span_median(&self.other.m, q_lo, q_hi))
        } else {
            let at = |x: &[f64]| x.get(q_hi).copied().unwrap_or(0.0);
            (q_lo, at(m), at(&self.other.m))
        }
    }

    /// Follows the plateaus from step `i` until one is back at the trim or one is held.
    fn follow_plateaus(&self, i: usize, trim: f64) -> Plateaus {
        let (m, steps, n) = (&self.sc.m, &self.sc.steps, self.n);
        let mut levels: Vec<(f64, usize, usize)> = Vec::new();
        for j in i..steps.len() {
            let p_lo = (steps[j].b + 1).saturating_sub(self.lag);
            let next_a = steps.get(j + 1).map(|s| s.a);
            let p_hi = next_a.unwrap_or(n).min(p_lo + self.max_plateau + 1).min(n);
            // back at the trim: the level just after the step (over the quiet span, so the
            // stick's wander does not count) is within tol of the trim, or within a fifth of
            // the manoeuvre's largest deviation
            let near_hi = p_hi.min(p_lo + self.quiet).max(p_lo + 1);
            let near = span_median(m, p_lo, near_hi) - trim;
            let biggest = levels.iter().fold(0.0f64, |b, l| b.max(l.0.abs()));
            if !levels.is_empty() && (near.abs() <= self.tol || near.abs() <= 0.2 * biggest) {
                let end = PlateauEnd::Returned {
                    j,
                    after: near + trim,
                };
                return Plateaus { levels, end };
            }
            let level = span_median(m, p_lo, p_hi.max(p_lo + 1)) - trim;
            let p_len = next_a.map_or(usize::MAX, |a| a.saturating_sub(p_lo));
            if p_len > self.max_plateau {
                return Plateaus {
                    levels,
                    end: PlateauEnd::Held { j, level },
                };
            }
            levels.push((level, p_lo, p_hi));
        }
        let end = PlateauEnd::Held {
            j: steps.len() - 1,
            level: 0.0,
        };
        Plateaus { levels, end }
    }

    fn reject(&self, first: usize, last: usize, rule: &'static str, why: String) -> Rejected {
        Rejected {
            axis: Some(self.ax),
            first,
            last,
            rule,
            why,
        }
    }

    /// The refusal of a step that did not come back within `--max-plateau`.
    fn held_input(&self, first: usize, last: usize, level: f64, trim: f64) -> Rejected {
        let why = format!(
            "the {} set-point stepped {:+.2}° from its trim {:.2}° and did not come back within {} s: a trim change or a held input, not a manoeuvre to score",
            self.ax.name(),
            level.to_degrees(),
            trim.to_degrees(),
            self.max_plateau_s
        );
        self.reject(first, last.max(first), "step", why)
    }

    /// The refusal of plateaus that are not a pulse, a doublet or a 3-2-1-1.
    fn unknown_shape(&self, first: usize, last: usize, devs: &[f64]) -> Rejected {
        let why = format!(
            "the {} set-point left its trim and came back through {} plateaus ({}) that are not a pulse, a doublet or a 3-2-1-1; pin it with --window if it is an excitation",
            self.ax.name(),
            devs.len(),
            devs.iter().map(|d| format!("{:+.1}°", d.to_degrees())).collect::<Vec<_>>().join(", ")
        );
        self.reject(first, last, "manoeuvre", why)
    }

    /// The amplitude and the confidence of a recognised manoeuvre (METHOD's score).
    fn score(&self, shape: Shape, levels: &[(f64, usize, usize)], durations: &[f64]) -> (f64, f64) {
        let m = &self.sc.m;
        let hi = levels.iter().map(|l| l.0).fold(f64::NEG_INFINITY, f64::max);
        let lo = levels.iter().map(|l| l.0).fold(f64::INFINITY, f64::min);
        let amplitude = match shape {
            Shape::Pulse => hi.abs().max(lo.abs()),
            _ => 0.5 * (hi - lo),
        };
        let symmetry = match shape {
            Shape::Pulse => 1.0,
            _ => 1.0 - ((hi + lo).abs() / (hi - lo)).min(1.0),
        };
        let timing = match shape {
            Shape::Pulse => 1.0,
            Shape::Doublet => {
                let (t1, t2) = (durations[0], durations[1]);
                1.0 - ((t1 - t2).abs() / (t1 + t2)).min(1.0)
            }
            Shape::M3211 => 1.0 - ratio_error_3211(durations).min(1.0),
        };
        let flat = levels
            .iter()
            .map(|(d, a, b)| {
                let seg: Vec<f64> = m.get(*a..*b).unwrap_or(&[]).to_vec();
                1.0 - (mad_sigma(&seg) / d.abs()).min(1.0)
            })
            .fold(1.0f64, f64::min);
        let snr = if self.sc.sigma_m > 0.0 {
            1.0 - (-amplitude / (10.0 * self.sc.sigma_m)).exp()
        } else {
            1.0
        };
        (amplitude, (symmetry * timing * flat * snr).clamp(0.0, 1.0))
    }

    /// The refusal of a two-axis input: the other set-point stepped or moved meanwhile.
    fn two_axis(
        &self,
        first: usize,
        last: usize,
        shape: Shape,
        other_trim: f64,
    ) -> Option<Rejected> {
        let other = self.other;
        let touched = other
            .steps
            .iter()
            .any(|o| o.a.saturating_sub(self.lag) <= last && o.b >= first);
        let (olo, ohi) = other
            .m
            .get(first..=last)
            .unwrap_or(&[])
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        let moved = (ohi - olo).max((ohi - other_trim).abs().max((olo - other_trim).abs()));
        if !(touched || moved > 3.0 * other.thr) {
            return None;
        }
        let why = format!(
            "the {} set-point moved {:.2}° at the same time (step threshold {:.2}°): a two-axis input, so the coupling and the response are not this axis's alone; fly one axis at a time",
            self.ax.other().name(),
            moved.to_degrees(),
            other.thr.to_degrees()
        );
        Some(self.reject(first, last, shape.name(), why))
    }

    /// The refusal of a manoeuvre during which a command reached the mixer's limit.
    fn saturated(&self, first: usize, last: usize, shape: Shape) -> Option<Rejected> {
        let mut sat = Vec::new();
        for c in [self.ax.cmd(), self.ax.other().cmd()] {
            let count = self
                .s
                .get(c)
                .get(first..=last)
                .unwrap_or(&[])
                .iter()
                .filter(|v| v.abs() >= SATURATION)
                .count();
            if count > 0 {
                sat.push(format!("{} on {count} samples", c.name()));
            }
        }
        if sat.is_empty() {
            return None;
        }
        let why = format!(
            "the vehicle saturated ({} at ±{SATURATION} of the normalised range or beyond): the response is the mixer's limit, not the controller's; fly a smaller amplitude",
            sat.join(", ")
        );
        Some(self.reject(first, last, shape.name(), why))
    }
}

/// The shape the plateaus' deviations and durations make, if any.
fn classify(devs: &[f64], durations: &[f64]) -> Option<Shape> {
    let alternating = devs.windows(2).all(|w| w[0] * w[1] < 0.0);
    match devs.len() {
        1 => Some(Shape::Pulse),
        2 if alternating => Some(Shape::Doublet),
        4 if alternating && is_3211(durations) => Some(Shape::M3211),
        _ => None,
    }
}

/// Walks one axis's steps: each run of plateaus that leaves the trim and comes back is a
/// manoeuvre, or a refusal saying why it is not scored.
fn detect_axis(
    s: &Signals,
    ax: Axis,
    scans: &[AxisScan; 2],
    opts: &DetectOptions,
    out: &mut Detection,
) {
    let cx = AxisCtx::new(s, ax, scans, opts);
    let (m, steps, n) = (&cx.sc.m, &cx.sc.steps, cx.n);
    let mut prev_end = 0usize; // first sample after the previous manoeuvre
    let mut i = 0;
    while i < steps.len() {
        let first_step = steps[i];
        let (q_lo, trim, other_trim) = cx.trims(first_step, prev_end);
        let plateaus = cx.follow_plateaus(i, trim);
        let first = refine_first(m, trim, cx.tol, first_step.a, q_lo);
        let (jr, after) = match plateaus.end {
            PlateauEnd::Returned { j, after } => (j, after),
            PlateauEnd::Held { j, level } => {
                let last = (steps[j].b + 1).saturating_sub(cx.lag).min(n - 1);
                out.rejected.push(cx.held_input(first, last, level, trim));
                i = j + 1;
                prev_end = last + 1;
                continue;
            }
        };
        let levels = plateaus.levels;
        let ret = steps[jr];
        let last_dev = refine_last(m, after, cx.tol, ret.a, n);
        prev_end = (ret.b + 1).min(n);
        i = jr + 1;
        let last_dev = last_dev.max(first);
        let last = (last_dev + cx.tail).min(n - 1);
        // transitions: where m crosses half-way between consecutive levels
        let mut bounds = vec![first];
        for w in levels.windows(2) {
            bounds.push(crossing(m, trim, w[0].0, w[1].0, w[0].1, w[1].2));
        }
        bounds.push(last_dev + 1);
        let durations: Vec<f64> = bounds
            .windows(2)
            .map(|w| w[1].saturating_sub(w[0]) as f64)
            .collect();
        let devs: Vec<f64> = levels.iter().map(|l| l.0).collect();
        let Some(shape) = classify(&devs, &durations) else {
            out.rejected.push(cx.unknown_shape(first, last, &devs));
            continue;
        };
        let (amplitude, confidence) = cx.score(shape, &levels, &durations);
        let period_s = (last_dev + 1 - first) as f64 * cx.ts;
        let refusal = cx
            .two_axis(first, last, shape, other_trim)
            .or_else(|| cx.saturated(first, last, shape));
        if let Some(r) = refusal {
            out.rejected.push(r);
            continue;
        }
        out.manoeuvres.push(Manoeuvre {
            axis: ax,
            shape,
            first,
            last,
            trim,
            other_trim,
            amplitude,
            period_s,
            confidence,
        });
    }
}

/// Walks back from the first step to the first sample farther than `tol` from the trim.
fn refine_first(m: &[f64], trim: f64, tol: f64, a: usize, lo: usize) -> usize {
    let mut k = a.min(m.len().saturating_sub(1));
    while k > lo {
        match m.get(k - 1) {
            Some(v) if (v - trim).abs() > tol => k -= 1,
            _ => break,
        }
    }
    k
}

/// Walks forward from the return step to the last sample farther than `tol` from the level it
/// returns to.
fn refine_last(m: &[f64], trim: f64, tol: f64, a: usize, n: usize) -> usize {
    let mut k = a.saturating_sub(1);
    while k + 1 < n {
        match m.get(k + 1) {
            Some(v) if (v - trim).abs() > tol => k += 1,
            _ => break,
        }
    }
    k
}

/// The first sample in `[from, to)` where `m − trim` has passed half-way from `d0` to `d1`.
fn crossing(m: &[f64], trim: f64, d0: f64, d1: f64, from: usize, to: usize) -> usize {
    let mid = 0.5 * (d0 + d1);
    let up = d1 > d0;
    (from..to.min(m.len()))
        .find(|&k| {
            let v = m[k] - trim;
            if up {
                v >= mid
            } else {
                v <= mid
            }
        })
        .unwrap_or(from)
}

/// Largest relative error of four durations against 3:2:1:1 of their own unit (total / 7).
fn ratio_error_3211(d: &[f64]) -> f64 {
    let total: f64 = d.iter().sum();
    if d.len() != 4 || total <= 0.0 {
        return f64::INFINITY;
    }
    let unit = total / 7.0;
    d.iter()
        .zip([3.0, 2.0, 1.0, 1.0])
        .map(|(x, r)| (x - r * unit).abs() / (r * unit))
        .fold(0.0, f64::max)
}

fn is_3211(d: &[f64]) -> bool {
    ratio_error_3211(d) < 0.35
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::Channel;

    fn with_sp(n: usize, f: impl Fn(usize) -> f64) -> Signals {
        let mut s = Signals::zeros(n, 0.004, 5.0);
        *s.get_mut(Channel::RollSp) = (0..n).map(f).collect();
        s
    }

    #[test]
    fn an_ideal_doublet_gives_the_zero_set_point_rule() {
        let a = 0.3;
        let s = with_sp(2000, |k| match k {
            500..=552 => a,
            553..=605 => -a,
            _ => 0.0,
        });
        let d = detect(&s, &DetectOptions::default());
        assert_eq!(d.rejected, vec![]);
        assert_eq!(d.manoeuvres.len(), 1);
        let m = &d.manoeuvres[0];
        assert_eq!((m.first, m.last), (500, 605));
        assert_eq!(m.shape, Shape::Doublet);
        assert_eq!(m.trim, 0.0);
        assert!((m.amplitude - a).abs() < 1e-15);
        assert!((m.period_s - 106.0 * 0.004).abs() < 1e-12);
        assert_eq!(m.confidence, 1.0);
    }

    #[test]
    fn pulse_3211_and_a_trim_change_on_a_trim() {
        let t = 0.05;
        let s = with_sp(6000, |k| {
            t + match k {
                1000..=1099 => 0.2,
                2000..=2089 => 0.15,
                2090..=2149 => -0.15,
                2150..=2179 => 0.15,
                2180..=2209 => -0.15,
                4000.. => 0.1,
                _ => 0.0,
            }
        });
        let d = detect(&s, &DetectOptions::default());
        let got: Vec<(Shape, usize, usize)> = d
            .manoeuvres
            .iter()
            .map(|m| (m.shape, m.first, m.last))
            .collect();
        assert_eq!(
            got,
            vec![(Shape::Pulse, 1000, 1099), (Shape::M3211, 2000, 2209)]
        );
        assert!((d.manoeuvres[0].trim - t).abs() < 1e-15);
        assert!((d.manoeuvres[0].amplitude - 0.2).abs() < 1e-12);
        assert!((d.manoeuvres[1].amplitude - 0.15).abs() < 1e-12);
        assert_eq!(d.rejected.len(), 1);
        assert_eq!(d.rejected[0].rule, "step");
        assert_eq!(d.rejected[0].first, 4000);
    }

    #[test]
    fn a_simultaneous_input_and_a_saturation_are_refused() {
        let mut s = with_sp(3000, |k| match k {
            500..=552 => 0.3,
            553..=605 => -0.3,
            1500..=1552 => 0.3,
            1553..=1605 => -0.3,
            _ => 0.0,
        });
        for k in 520..560 {
            s.get_mut(Channel::PitchSp)[k] = 0.1;
        }
        s.get_mut(Channel::RollCmd)[1560] = -1.0;
        let d = detect(&s, &DetectOptions::default());
        assert!(d.manoeuvres.is_empty(), "{:?}", d.manoeuvres);
        let why: Vec<&str> = d.rejected.iter().map(|r| r.why.as_str()).collect();
        assert!(why.iter().any(|w| w.contains("two-axis")), "{why:?}");
        assert!(why.iter().any(|w| w.contains("saturated")), "{why:?}");
    }

    #[test]
    fn empty_and_tiny_records_do_not_panic() {
        let d = detect(&Signals::zeros(0, 0.004, 0.0), &DetectOptions::default());
        assert!(d.manoeuvres.is_empty());
        let s = with_sp(10, |k| if k > 3 { 1.0 } else { 0.0 });
        let _ = detect(&s, &DetectOptions::default());
        let s = with_sp(100, |k| if k % 2 == 0 { f64::NAN } else { 1.0 });
        let _ = detect(&s, &DetectOptions::default());
        assert_eq!(median5(&[]), Vec::<f64>::new());
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
    }
}
