//! A time base that outliers cannot move: each stream's stamps are checked against the
//! stream's own rhythm before anything is put on a grid (`resample::to_grid` and `vrft inspect`
//! use the same rule).
//!
//! Per stream, in this order:
//! 1. a stamp that is not a finite number is dropped;
//! 2. the stream is cut into runs wherever consecutive stamps are more than
//!    [`GAP_INTERVALS`] median intervals (and at least [`GAP_MIN_S`]) apart, in either direction;
//!    a run of fewer than [`MIN_RUN`] samples that does not fit in time order between the runs
//!    beside it (a flipped bit, a u64::MAX stamp in the middle of a stream) is an outlier and is
//!    dropped; so is a short run more than the gap outside the span the streams agree on (from
//!    the first to the last instant of any stream's longest run: a stray first or last stamp,
//!    or one a reader sorted to the end). A short run that fits (an anchor sample a log mapper
//!    put at the start) is kept;
//! 3. a stamp behind the last one kept (it goes backwards) is dropped; of samples with the same
//!    stamp the last is kept (a later sample supersedes, as the grid's sampling always took it).
//!
//! What was dropped is named in one warning per stream with the count and the first sample.

use std::borrow::Cow;
use std::ops::Range;

use super::{Channel, RawSignals, Series};
use crate::units::Seconds;

/// A gap longer than this many median intervals cuts a stream into runs.
pub const GAP_INTERVALS: f64 = 50.0;
/// ... and never a gap shorter than this (seconds).
pub const GAP_MIN_S: Seconds = 0.5;
/// Runs shorter than this (samples) between two gaps are outliers.
pub const MIN_RUN: usize = 3;

/// The stamps dropped from one stream.
#[derive(Clone, Debug, PartialEq)]
pub struct Dropped {
    /// The stream.
    pub channel: Channel,
    /// How many stamps were dropped.
    pub count: usize,
    /// Index of the first dropped sample in the stream as read.
    pub first_index: usize,
    /// Its stamp, seconds (may be non-finite).
    pub first_t: f64,
    /// The stream's median interval, seconds.
    pub interval: Seconds,
}

impl std::fmt::Display for Dropped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} time stamp(s) dropped (not finite, going backwards, repeated, or far outside the stream's rhythm of {:.3} ms); the first is sample {} at t = {} s",
            self.channel.name(),
            self.count,
            self.interval * 1e3,
            self.first_index,
            self.first_t
        )
    }
}

/// Every stream of `raw` with its bad stamps dropped, and what was dropped.
pub fn clean(raw: &RawSignals) -> (RawSignals, Vec<Dropped>) {
    let (series, dropped) = clean_view(raw);
    let mut out = RawSignals {
        flight: raw.flight.clone(),
        ..RawSignals::default()
    };
    for (&c, s) in Channel::ALL.iter().zip(series) {
        if let Some(s) = s {
            *out.series_mut(c) = s.into_owned();
        }
    }
    (out, dropped)
}

/// [`clean`] in place: only the streams that lose stamps are rewritten.
pub fn clean_in_place(raw: &mut RawSignals) -> Vec<Dropped> {
    let (series, dropped) = clean_view(raw);
    let changed: Vec<(Channel, Series)> = Channel::ALL
        .iter()
        .zip(series)
        .filter_map(|(&c, s)| match s? {
            Cow::Owned(s) => Some((c, s)),
            Cow::Borrowed(_) => None,
        })
        .collect();
    for (c, s) in changed {
        *raw.series_mut(c) = s;
    }
    dropped
}

/// [`clean`] without copying: per channel of [`Channel::ALL`] (None where `raw` has none), the
/// stream itself when it keeps every stamp (the usual case), else its cleaned copy.
pub fn clean_view(raw: &RawSignals) -> (Vec<Option<Cow<'_, Series>>>, Vec<Dropped>) {
    let mut dropped = Vec::new();
    // each stream's one-pass check, made once for the agreed span and the choice below
    let clean: Vec<bool> = Channel::ALL
        .iter()
        .map(|&c| raw.get(c).is_some_and(|s| is_clean(&s.t)))
        .collect();
    let agreed = agreed_span_of(raw, &clean);
    let series = Channel::ALL
        .iter()
        .zip(&clean)
        .map(|(&c, &clean)| {
            let s = raw.get(c)?;
            if clean {
                return Some(Cow::Borrowed(s));
            }
            let (kept, d) = clean_series(s, agreed);
            if let Some((count, first_index)) = d {
                dropped.push(Dropped {
                    channel: c,
                    count,
                    first_index,
                    first_t: s.t[first_index],
                    interval: median_interval(&kept.t).unwrap_or(0.0),
                });
            }
            Some(Cow::Owned(kept))
        })
        .collect();
    (series, dropped)
}

/// True when `t` keeps every stamp whatever the other streams: at least [`MIN_RUN`] finite
/// stamps, each after the one before by at most [`GAP_MIN_S`] (so one run, in order, no
/// repeats). One pass, no copy: the usual log takes this path.
fn is_clean(t: &[f64]) -> bool {
    t.len() >= MIN_RUN
        && t[0].is_finite()
        && super::all_steps(t, |a, b| {
            let d = b - a;
            (d > 0.0) & (d <= GAP_MIN_S)
        })
}

/// From the first to the last instant of any stream's longest run (of at least [`MIN_RUN`]
/// samples; None when there is none).
pub fn agreed_span(raw: &RawSignals) -> Option<(Seconds, Seconds)> {
    let clean: Vec<bool> = Channel::ALL
        .iter()
        .map(|&c| raw.get(c).is_some_and(|s| is_clean(&s.t)))
        .collect();
    agreed_span_of(raw, &clean)
}

/// [`agreed_span`] with each stream's [`is_clean`] (in [`Channel::ALL`] order) known.
fn agreed_span_of(raw: &RawSignals, clean: &[bool]) -> Option<(Seconds, Seconds)> {
    Channel::ALL
        .iter()
        .zip(clean)
        .filter_map(|(c, &clean)| Some((raw.get(*c)?, clean)))
        .filter_map(|(s, clean)| {
            if clean {
                return Some((s.t[0], s.t[s.len() - 1]));
            }
            let t = finite_stamps(s).1;
            let r = runs(&t, gap_of(&t)).into_iter().max_by_key(|r| r.len())?;
            (r.len() >= MIN_RUN).then(|| (t[r.start], t[r.end - 1]))
        })
        .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
}

fn finite_stamps(s: &Series) -> (Vec<usize>, Vec<f64>) {
    let finite: Vec<usize> = (0..s.len()).filter(|&i| s.t[i].is_finite()).collect();
    let t = finite.iter().map(|&i| s.t[i]).collect();
    (finite, t)
}

/// One stream with its bad stamps dropped, and (count, first index) of what was dropped;
/// `agreed` is the span of [`agreed_span`] (None: no such check).
pub fn clean_series(
    s: &Series,
    agreed: Option<(Seconds, Seconds)>,
) -> (Series, Option<(usize, usize)>) {
    let (finite, t) = finite_stamps(s);
    let gap = gap_of(&t);
    let runs = runs(&t, gap);
    let outside = |r: &Range<usize>| {
        agreed.is_some_and(|(lo, hi)| t[r.clone()].iter().all(|x| *x < lo - gap || *x > hi + gap))
    };
    let mut keep = vec![false; s.len()];
    let mut last: Option<usize> = None;
    for (i, r) in runs.iter().enumerate() {
        if r.len() < MIN_RUN && (out_of_order(&t, &runs, i) || outside(r)) {
            continue;
        }
        let r = r.clone();
        for k in r {
            match last {
                Some(j) if t[k] < t[j] => continue,
                // a repeated stamp: the later sample supersedes the earlier one
                Some(j) if t[k] == t[j] => keep[finite[j]] = false,
                _ => {}
            }
            last = Some(k);
            keep[finite[k]] = true;
        }
    }
    let first_dropped = keep.iter().position(|k| !k);
    let count = keep.iter().filter(|k| !**k).count();
    let kept = Series {
        t: (0..s.len()).filter(|&i| keep[i]).map(|i| s.t[i]).collect(),
        y: (0..s.len()).filter(|&i| keep[i]).map(|i| s.y[i]).collect(),
    };
    (kept, first_dropped.map(|i| (count, i)))
}

/// Whether run `i` of `t` lies outside the time between the end of the run before it and the
/// start of the run after it.
fn out_of_order(t: &[f64], runs: &[Range<usize>], i: usize) -> bool {
    let r = &runs[i];
    let (lo, hi) = t[r.clone()]
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(*x), b.max(*x))
        });
    let before = i.checked_sub(1).map(|j| t[runs[j].end - 1]);
    let after = runs.get(i + 1).map(|n| t[n.start]);
    before.is_some_and(|p| lo < p) || after.is_some_and(|n| hi > n)
}

/// The gap that cuts a stream of stamps `t` into runs.
pub fn gap_of(t: &[f64]) -> Seconds {
    (GAP_INTERVALS * median_interval(t).unwrap_or(0.0)).max(GAP_MIN_S)
}

/// The runs of `t` between jumps (forward or back) longer than `gap`.
pub fn runs(t: &[f64], gap: Seconds) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..t.len() {
        if (t[i] - t[i - 1]).abs() > gap {
            out.push(start..i);
            start = i;
        }
    }
    if !t.is_empty() {
        out.push(start..t.len());
    }
    out
}

/// Median of the positive intervals between consecutive stamps (None when there is none).
pub fn median_interval(t: &[f64]) -> Option<Seconds> {
    middle(
        t.windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| *d > 0.0 && d.is_finite()),
    )
}

/// Distinct values [`middle`] counts before it falls back to a selection.
const FEW: usize = 32;

/// The element at index `n / 2` of the `n` values sorted by `f64::total_cmp` (None when there
/// is none). The intervals of a logged stream take few distinct values, so one pass counting
/// them (at most [`FEW`]) finds it without a copy; otherwise the values are collected and the
/// element selected.
pub(crate) fn middle(values: impl Iterator<Item = f64> + Clone) -> Option<f64> {
    let mut few: Vec<(u64, usize)> = Vec::with_capacity(FEW);
    let mut n = 0usize;
    for v in values.clone() {
        n += 1;
        let (bits, room) = (v.to_bits(), few.len() < FEW);
        match few.iter().position(|(x, _)| *x == bits) {
            Some(0) => few[0].1 += 1,
            // one step to the front: the common intervals are then found first
            Some(j) => {
                few[j].1 += 1;
                few.swap(j, j - 1);
            }
            None if room => few.push((bits, 1)),
            None => {
                let mut d: Vec<f64> = values.collect();
                let mid = d.len() / 2;
                return Some(*d.select_nth_unstable_by(mid, f64::total_cmp).1);
            }
        }
    }
    few.sort_by(|a, b| f64::from_bits(a.0).total_cmp(&f64::from_bits(b.0)));
    let mut below = 0;
    for (x, k) in few {
        below += k;
        if below > n / 2 {
            return Some(f64::from_bits(x));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(t: &[f64]) -> Series {
        Series {
            t: t.to_vec().into(),
            y: (0..t.len()).map(|i| i as f64).collect(),
        }
    }

    fn regular(n: usize) -> Vec<f64> {
        (0..n).map(|k| 10.0 + k as f64 * 0.004).collect()
    }

    #[test]
    fn a_clean_stream_is_kept_whole() {
        let s = stream(&regular(1000));
        let (kept, dropped) = clean_series(&s, None);
        assert_eq!(kept.t, s.t);
        assert_eq!(dropped, None);
    }

    #[test]
    fn spikes_backward_steps_repeats_and_nan_are_dropped() {
        let mut t = regular(1000);
        t[100] = 1.8e13; // a u64::MAX µs stamp
        t[200] += 33.554432; // bit 25 of a µs stamp
        t[300] = 0.0; // far in the past
        t[400] = t[399]; // a repeat
        t[500] = t[498]; // a small step back
        t[600] = f64::NAN;
        let s = stream(&t);
        let (kept, dropped) = clean_series(&s, None);
        assert_eq!(dropped, Some((6, 100)));
        assert_eq!(kept.len(), 994);
        assert!(kept.t.windows(2).all(|w| w[1] > w[0]));
        assert_eq!(kept.t[kept.len() - 1], t[999]);
        // the values travel with their stamps
        assert!(kept
            .t
            .iter()
            .zip(&kept.y)
            .all(|(t, y)| s.t[*y as usize] == *t));
    }

    #[test]
    fn a_real_gap_and_an_anchor_sample_are_kept() {
        let mut t = vec![0.0]; // a mapper's zero at the start of the log
        t.extend(regular(500));
        t.extend(regular(500).iter().map(|x| x + 30.0)); // a 28 s logging dropout
        let (kept, dropped) = clean_series(&stream(&t), None);
        assert_eq!(kept.t[..], t[..]);
        assert_eq!(dropped, None);
    }

    #[test]
    fn a_stray_first_or_last_stamp_outside_the_agreed_span_is_dropped() {
        let mut t = vec![-5.0e3];
        t.extend(regular(1000));
        t.push(1.8e13);
        let agreed = Some((10.0, t[1000]));
        let (kept, dropped) = clean_series(&stream(&t), agreed);
        assert_eq!(kept.t[..], regular(1000)[..]);
        assert_eq!(dropped, Some((2, 0)));
    }

    #[test]
    fn tiny_streams_are_not_emptied() {
        let (kept, dropped) = clean_series(&stream(&[0.0, 100.0]), None);
        assert_eq!(kept.len(), 2);
        assert_eq!(dropped, None);
    }

    /// The sorted list's middle element, the independent route.
    fn sorted_middle(v: &[f64]) -> Option<f64> {
        let mut d = v.to_vec();
        d.sort_by(f64::total_cmp);
        d.get(d.len() / 2).copied()
    }

    #[test]
    fn middle_is_the_sorted_middle_for_few_and_many_values() {
        // a logged clock: µs stamps as seconds give intervals a few ulps apart
        let t: Vec<f64> = (0..5001)
            .map(|k| (10_000_000 + 4000 * k) as f64 / 1e6)
            .collect();
        let d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        assert_eq!(middle(d.iter().copied()), sorted_middle(&d));
        // many distinct values (the fallback), -0.0 and 0.0 told apart as total_cmp does
        let mut x = 1u64;
        let many: Vec<f64> = (0..1001)
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        assert_eq!(middle(many.iter().copied()), sorted_middle(&many));
        for v in [
            vec![0.0, -0.0, -0.0],
            vec![-0.0, 0.0, 0.0, 1.0],
            vec![3.0],
            vec![2.0, 1.0],
            vec![1.0, 1.0, 2.0, 2.0, 2.0, 0.5],
        ] {
            assert_eq!(
                middle(v.iter().copied()).map(f64::to_bits),
                sorted_middle(&v).map(f64::to_bits),
                "{v:?}"
            );
        }
        assert_eq!(middle(std::iter::empty()), None);
    }
}
