//! Excitation windows without a logged excitation or markers: per axis, the
//! spans where the moment command carries broadband content (a PRBS, a chirp, steps injected at
//! the mixer) that the pilot's set-point does not explain, and which instrument is then valid
//! (METHOD §6: the set-point when it is exciting in the span, otherwise the plant input, with its
//! warning).
//!
//! Per axis:
//! 1. `hp` = the command minus its centred 1 s moving average (trim, slow stick and drift go);
//! 2. `rms(k)` = the RMS of `hp` over a centred 0.5 s window; the flight's quiet floor is its
//!    10th percentile (at least [`BroadbandOptions::min_floor`]);
//! 3. samples with `rms > factor · floor` are active; gaps shorter than 0.5 s are bridged
//!    (METHOD §4's rule), spans shorter than `min_span_s` are dropped (and reported when they last
//!    a second or more, unless the set-point moved there: those are the pilot's inputs, which the
//!    doublet detector reports);
//! 4. the edges are sharpened to the first and last jump of the command (|Δcmd| above 5 σ of its
//!    MAD) within the reach of the two windows from the coarse edges (the moving average leaks
//!    a burst's mean outside it, so the coarse edges can be early or late), where there is one (a PRBS or a step starts and stops with a jump; a chirp's faded edges keep
//!    the coarse ones);
//! 5. the set-point is *exciting* in a span when its own high-passed RMS over the span is above
//!    `factor ·` its floor (at least 0.1°).

use super::detect::{mad_sigma, Rejected};
use crate::signals::{Axis, Signals};
use crate::units::Seconds;

/// Options of the broadband detector; `Default` gives the documented values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BroadbandOptions {
    /// Length of the moving average the high-pass subtracts, s. Default 1.
    pub highpass_s: Seconds,
    /// Length of the short-time RMS window, s. Default 0.5.
    pub rms_s: Seconds,
    /// How far above the quiet floor the RMS must be. Default 3.
    pub factor: f64,
    /// Gaps shorter than this are bridged, s. Default 0.5 (METHOD §4).
    pub bridge_s: Seconds,
    /// Spans shorter than this are dropped, s. Default 3.
    pub min_span_s: Seconds,
    /// Lowest quiet floor of the command's RMS, normalised moment (a noise-free hover has none).
    /// Default 1e-3.
    pub min_floor: f64,
    /// Lowest quiet floor of the set-point's RMS, rad. Default 0.1° (0.001745 rad).
    pub min_setpoint_floor: f64,
}

impl Default for BroadbandOptions {
    fn default() -> Self {
        BroadbandOptions {
            highpass_s: 1.0,
            rms_s: 0.5,
            factor: 3.0,
            bridge_s: 0.5,
            min_span_s: 3.0,
            min_floor: 1e-3,
            min_setpoint_floor: 0.1_f64.to_radians(),
        }
    }
}

/// A span of broadband command content on one axis.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Span {
    /// The axis whose command carries it.
    pub axis: Axis,
    /// First sample (inclusive).
    pub first: usize,
    /// Last sample (inclusive).
    pub last: usize,
    /// RMS of the high-passed command over the span, normalised moment.
    pub rms: f64,
    /// The flight's quiet floor of that RMS.
    pub floor: f64,
    /// True when the set-point is exciting in the span too.
    pub setpoint_exciting: bool,
    /// The instrument that is valid on the span: `setpoint` or `input` (METHOD §6).
    pub instrument: &'static str,
}

/// `x − centred moving average of x` over `2 half + 1` samples (the window shrinks at the ends).
pub fn highpass(x: &[f64], half: usize) -> Vec<f64> {
    let n = x.len();
    let mut pre = Vec::with_capacity(n + 1);
    pre.push(0.0);
    let mut acc = 0.0;
    for v in x {
        acc += if v.is_finite() { *v } else { 0.0 };
        pre.push(acc);
    }
    (0..n)
        .map(|k| {
            let lo = k.saturating_sub(half);
            let hi = (k + half + 1).min(n);
            let mean = (pre[hi] - pre[lo]) / (hi - lo) as f64;
            x[k] - mean
        })
        .collect()
}

/// Centred short-time RMS over `2 half + 1` samples (the window shrinks at the ends).
pub fn short_rms(x: &[f64], half: usize) -> Vec<f64> {
    let sq: Vec<f64> = x
        .iter()
        .map(|v| if v.is_finite() { v * v } else { 0.0 })
        .collect();
    let n = sq.len();
    let mut pre = Vec::with_capacity(n + 1);
    pre.push(0.0);
    let mut acc = 0.0;
    for v in &sq {
        acc += v;
        pre.push(acc);
    }
    (0..n)
        .map(|k| {
            let lo = k.saturating_sub(half);
            let hi = (k + half + 1).min(n);
            ((pre[hi] - pre[lo]) / (hi - lo) as f64).max(0.0).sqrt()
        })
        .collect()
}

/// The `p`-quantile (0 ≤ p ≤ 1) of a slice (0 when empty).
pub fn quantile(x: &[f64], p: f64) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let mut v = x.to_vec();
    let k = ((v.len() - 1) as f64 * p.clamp(0.0, 1.0)).round() as usize;
    let (_, q, _) = v.select_nth_unstable_by(k, f64::total_cmp);
    *q
}

/// True when `axis`'s set-point is exciting over samples `first..=last` (step 5 of the module
/// doc): the same test [`find`] applies to each span it finds.
pub fn setpoint_exciting(
    s: &Signals,
    axis: Axis,
    first: usize,
    last: usize,
    opts: &BroadbandOptions,
) -> bool {
    let ts = s.ts;
    if s.len() < 4 || !(ts.is_finite() && ts > 0.0) {
        return false;
    }
    let samples = |t: f64| ((t / ts).round() as usize).max(1);
    let sp_hp = highpass(s.get(axis.angle_sp()), samples(opts.highpass_s / 2.0));
    let sp_rms = short_rms(&sp_hp, samples(opts.rms_s / 2.0));
    let sp_floor = quantile(&sp_rms, 0.1).max(opts.min_setpoint_floor);
    segment_rms(&sp_hp, first, last) > opts.factor * sp_floor
}

/// RMS of `x[first..=last]` (0 when the range is empty).
fn segment_rms(x: &[f64], first: usize, last: usize) -> f64 {
    let seg = x.get(first..=last).unwrap_or(&[]);
    (seg.iter().map(|v| v * v).sum::<f64>() / seg.len().max(1) as f64).sqrt()
}

/// Broadband spans of both axes (roll first, each in time order) and the spans dropped.
pub fn find(s: &Signals, opts: &BroadbandOptions) -> (Vec<Span>, Vec<Rejected>) {
    let mut spans = Vec::new();
    let mut rejected = Vec::new();
    let ts = s.ts;
    if s.len() < 4 || !(ts.is_finite() && ts > 0.0) {
        return (spans, rejected);
    }
    let samples = |t: f64| ((t / ts).round() as usize).max(1);
    let lens = Lengths {
        hp_half: samples(opts.highpass_s / 2.0),
        rms_half: samples(opts.rms_s / 2.0),
        bridge: samples(opts.bridge_s),
        min_len: samples(opts.min_span_s),
    };
    for ax in Axis::BOTH {
        find_axis(s, ax, opts, &lens, &mut spans, &mut rejected);
    }
    (spans, rejected)
}

/// The options' spans in samples.
struct Lengths {
    hp_half: usize,
    rms_half: usize,
    bridge: usize,
    min_len: usize,
}

/// One axis's broadband spans (pushed to `spans`) and refusals.
fn find_axis(
    s: &Signals,
    ax: Axis,
    opts: &BroadbandOptions,
    lens: &Lengths,
    spans: &mut Vec<Span>,
    rejected: &mut Vec<Rejected>,
) {
    let ts = s.ts;
    let cmd = s.get(ax.cmd());
    let hp = highpass(cmd, lens.hp_half);
    let rms = short_rms(&hp, lens.rms_half);
    let floor = quantile(&rms, 0.1).max(opts.min_floor);
    let sp_hp = highpass(s.get(ax.angle_sp()), lens.hp_half);
    let sp_rms = short_rms(&sp_hp, lens.rms_half);
    let sp_floor = quantile(&sp_rms, 0.1).max(opts.min_setpoint_floor);
    let edges = Edges::new(cmd, lens);
    let runs = active_runs(&rms, opts.factor * floor, lens.bridge);
    for (a, b) in flying_only(s, ax, runs, rejected) {
        let (first, last) = edges.sharpen(s, a, b);
        let sp_exc = segment_rms(&sp_hp, first, last) > opts.factor * sp_floor;
        let len = last + 1 - first;
        if len < lens.min_len {
            // under a second is ordinary manoeuvring (a gust, a stick flick): not worth a line
            if !sp_exc && len as f64 * ts >= 1.0 {
                rejected.push(Rejected {
                    axis: Some(ax),
                    first,
                    last,
                    rule: "broadband",
                    why: format!(
                        "broadband {} content for only {:.2} s, under the {} s a window needs to tune from",
                        ax.cmd().name(),
                        len as f64 * ts,
                        opts.min_span_s
                    ),
                });
            }
            continue;
        }
        spans.push(Span {
            axis: ax,
            first,
            last,
            rms: segment_rms(&hp, first, last),
            floor,
            setpoint_exciting: sp_exc,
            instrument: if sp_exc { "setpoint" } else { "input" },
        });
    }
}

/// The runs where `rms` exceeds `threshold`, gaps shorter than `bridge` bridged.
fn active_runs(rms: &[f64], threshold: f64, bridge: usize) -> Vec<(usize, usize)> {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let active = |k: usize| rms.get(k).is_some_and(|r| *r > threshold);
    let mut k = 0;
    while k < rms.len() {
        if !active(k) {
            k += 1;
            continue;
        }
        let a = k;
        while k < rms.len() && active(k) {
            k += 1;
        }
        let b = k - 1;
        match runs.last_mut() {
            Some(r) if a - r.1 - 1 < bridge => r.1 = b,
            _ => runs.push((a, b)),
        }
    }
    runs
}

/// METHOD §15: only where the vehicle flew; grounded parts of a second or more are refused.
fn flying_only(
    s: &Signals,
    ax: Axis,
    runs: Vec<(usize, usize)>,
    rejected: &mut Vec<Rejected>,
) -> Vec<(usize, usize)> {
    runs.into_iter()
        .flat_map(|(a, b)| {
            let fr = super::flying_runs(s, a, b);
            rejected.extend(
                fr.refusals(s, Some(ax), "broadband")
                    .into_iter()
                    .filter(|r| (r.last + 1 - r.first) as f64 * s.ts >= 1.0),
            );
            fr.flying
        })
        .collect()
}

/// The command's jumps, to sharpen a run's coarse edges to.
struct Edges {
    dcmd: Vec<f64>,
    jump: f64,
    hp_half: usize,
    rms_half: usize,
}

impl Edges {
    fn new(cmd: &[f64], lens: &Lengths) -> Edges {
        let dcmd: Vec<f64> = cmd.windows(2).map(|w| w[1] - w[0]).collect();
        let jump = 5.0 * mad_sigma(&dcmd);
        Edges {
            dcmd,
            jump,
            hp_half: lens.hp_half,
            rms_half: lens.rms_half,
        }
    }

    fn is_jump(&self, j: usize) -> bool {
        self.jump > 0.0 && j >= 1 && self.dcmd.get(j - 1).is_some_and(|d| d.abs() > self.jump)
    }

    /// Sharpens the run `a..=b` to the command's first and last jump near its edges.
    fn sharpen(&self, s: &Signals, a: usize, b: usize) -> (usize, usize) {
        // the moving average spreads a burst's mean over hp_half samples either side, the
        // RMS window over rms_half more: the true edge is within that reach
        let (rms_half, reach) = (self.rms_half, self.hp_half + self.rms_half);
        let first = (a.saturating_sub(rms_half)..=(a + reach).min(b))
            .find(|&j| self.is_jump(j))
            .unwrap_or(a);
        let last = (b.saturating_sub(reach).max(first)..=(b + rms_half).min(s.len() - 1))
            .rev()
            .find(|&j| self.is_jump(j))
            .map_or(b, |j| j.saturating_sub(1).max(first));
        // the sharpened edges stay inside the flying run
        if super::flying_runs(s, first, last).grounded.is_empty() {
            (first, last)
        } else {
            (first.max(a), last.min(b))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::Channel;

    #[test]
    fn a_burst_on_a_noisy_hover_is_found_with_sharp_edges() {
        let n = 10_000;
        let mut s = Signals::zeros(n, 0.004, 0.0);
        let mut x = 12345u64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let cmd = s.get_mut(Channel::PitchCmd);
        for (k, c) in cmd.iter_mut().enumerate() {
            *c = 0.05 + 0.01 * rnd();
            if (3000..6000).contains(&k) {
                *c += if (k / 14) % 3 == 0 { 0.15 } else { -0.15 };
            }
        }
        let (spans, rej) = find(&s, &BroadbandOptions::default());
        assert!(rej.is_empty(), "{rej:?}");
        assert_eq!(spans.len(), 1, "{spans:?}");
        assert_eq!(spans[0].axis, Axis::Pitch);
        assert_eq!((spans[0].first, spans[0].last), (3000, 5999));
        assert_eq!(spans[0].instrument, "input");
        assert!(
            find(&Signals::zeros(3, 0.004, 0.0), &BroadbandOptions::default())
                .0
                .is_empty()
        );
    }

    #[test]
    fn helpers() {
        assert_eq!(quantile(&[5.0, 1.0, 3.0, 2.0, 4.0], 0.5), 3.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
        let h = highpass(&[1.0; 10], 2);
        assert!(h.iter().all(|v| v.abs() < 1e-15));
        let r = short_rms(&[3.0, -3.0, 3.0], 1);
        assert!(r.iter().all(|v| (v - 3.0).abs() < 1e-12));
    }
}
