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

use super::{Channel, RawSignals, Series, Stamps};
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

/// [`clean`] in place: only the streams that lose stamps are changed, and those in their own
/// memory (the dropped samples squeezed out; the streams that shared a stamp vector still
/// share it, cleaned once).
pub fn clean_in_place(raw: &mut RawSignals) -> Vec<Dropped> {
    let (plans, of) = {
        let (groups, of) = unclean_groups(raw);
        let agreed = agreed_span_of(raw, &groups, &of);
        let plans: Vec<Option<Plan>> = groups.iter().map(|g| plan(g, agreed)).collect();
        (plans, of)
    };
    let mut interval = vec![0.0; plans.len()];
    for (g, p) in plans.iter().enumerate() {
        let Some(p) = p else { continue };
        let members: Vec<Channel> = Channel::ALL
            .iter()
            .zip(&of)
            .filter(|(_, o)| **o == Some(g))
            .map(|(&c, _)| c)
            .collect();
        // the vector taken out of every stream that holds it, so that it is changed in place
        let mut t = Stamps::default();
        for &c in &members {
            t = std::mem::take(&mut raw.series_mut(c).t);
        }
        squeeze(t.make_mut(), &p.keep);
        if let Some(i) = interval.get_mut(g) {
            *i = median_interval(&t).unwrap_or(0.0);
        }
        for &c in &members {
            let s = raw.series_mut(c);
            squeeze(&mut s.y, &p.keep);
            s.t = t.clone();
        }
    }
    dropped_list(&plans, &of, &interval)
}

/// Keeps the values of `v` whose `keep` is true, in order, in `v`'s own memory.
fn squeeze(v: &mut Vec<f64>, keep: &[bool]) {
    let mut keep = keep.iter();
    v.retain(|_| keep.next().copied().unwrap_or(true));
}

/// Per channel of [`Channel::ALL`] whose vector (`of`, an index into `plans`) loses stamps, what
/// was dropped; `interval` the kept stamps' median interval per vector.
fn dropped_list(
    plans: &[Option<Plan>],
    of: &[Option<usize>],
    interval: &[Seconds],
) -> Vec<Dropped> {
    Channel::ALL
        .iter()
        .zip(of)
        .filter_map(|(&channel, o)| {
            let g = (*o)?;
            let p = plans.get(g)?.as_ref()?;
            Some(Dropped {
                channel,
                count: p.count,
                first_index: p.first_index,
                first_t: p.first_t,
                interval: interval.get(g).copied().unwrap_or(0.0),
            })
        })
        .collect()
}

/// [`clean`] without copying: per channel of [`Channel::ALL`] (None where `raw` has none), the
/// stream itself when it keeps every stamp (the usual case), else its cleaned copy (the streams
/// that shared a stamp vector share the cleaned one).
pub fn clean_view(raw: &RawSignals) -> (Vec<Option<Cow<'_, Series>>>, Vec<Dropped>) {
    // each distinct stamp vector's one-pass check, and for the others their runs, made once
    // for the agreed span and the cleaning below
    let (groups, of) = unclean_groups(raw);
    let agreed = agreed_span_of(raw, &groups, &of);
    let plans: Vec<Option<Plan>> = groups.iter().map(|g| plan(g, agreed)).collect();
    let kept_t: Vec<Option<Stamps>> = groups
        .iter()
        .zip(&plans)
        .map(|(g, p)| Some(kept(g.stamps, &p.as_ref()?.keep).collect()))
        .collect();
    let interval: Vec<Seconds> = kept_t
        .iter()
        .map(|t| t.as_ref().and_then(|t| median_interval(t)).unwrap_or(0.0))
        .collect();
    let series = Channel::ALL
        .iter()
        .zip(&of)
        .map(|(&c, o)| {
            let s = raw.get(c)?;
            let cleaned = o.and_then(|g| Some((kept_t.get(g)?.as_ref()?, plans.get(g)?.as_ref()?)));
            Some(match cleaned {
                None => Cow::Borrowed(s),
                Some((t, p)) => Cow::Owned(Series {
                    t: t.clone(),
                    y: kept(&s.y, &p.keep).collect(),
                }),
            })
        })
        .collect();
    (series, dropped_list(&plans, &of, &interval))
}

/// The values of `v` whose `keep` is true, in order.
fn kept<'a>(v: &'a [f64], keep: &'a [bool]) -> impl Iterator<Item = f64> + 'a {
    v.iter().zip(keep).filter(|(_, k)| **k).map(|(x, _)| *x)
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
    let (groups, of) = unclean_groups(raw);
    agreed_span_of(raw, &groups, &of)
}

/// The distinct stamp vectors of `raw`'s streams that are not [`is_clean`] (each checked and
/// cut into runs once, however many streams hold it), and per channel of [`Channel::ALL`] the
/// index of its vector among them (None where `raw` has none or its vector is clean).
fn unclean_groups(raw: &RawSignals) -> (Vec<Runs<'_>>, Vec<Option<usize>>) {
    // each vector met, and its group (None: clean)
    let mut checked: Vec<(&Stamps, Option<usize>)> = Vec::new();
    let mut groups = Vec::new();
    let of = Channel::ALL
        .iter()
        .map(|&c| {
            let s = raw.get(c)?;
            if let Some(&(_, g)) = checked.iter().find(|(t, _)| t.same(&s.t)) {
                return g;
            }
            let g = (!is_clean(&s.t)).then(|| {
                groups.push(Runs::of(&s.t));
                groups.len() - 1
            });
            checked.push((&s.t, g));
            g
        })
        .collect();
    (groups, of)
}

/// A stream that is not [`is_clean`]: its finite stamps (with their indices in the stream;
/// None when every stamp is finite, the stamps themselves then borrowed), the gap that cuts
/// them and the runs it cuts.
struct Runs<'a> {
    /// The stamps as read.
    stamps: &'a [f64],
    finite: Option<Vec<usize>>,
    t: Cow<'a, [f64]>,
    gap: Seconds,
    runs: Vec<Range<usize>>,
}

impl<'a> Runs<'a> {
    fn of(stamps: &'a [f64]) -> Runs<'a> {
        let (finite, t) = if stamps.iter().fold(true, |all, x| all & x.is_finite()) {
            (None, Cow::Borrowed(stamps))
        } else {
            let finite: Vec<usize> = (stamps.iter().enumerate())
                .filter(|(_, x)| x.is_finite())
                .map(|(i, _)| i)
                .collect();
            let t = stamps.iter().copied().filter(|x| x.is_finite()).collect();
            (Some(finite), Cow::Owned(t))
        };
        let gap = gap_of(&t);
        let runs = runs(&t, gap);
        Runs {
            stamps,
            finite,
            t,
            gap,
            runs,
        }
    }

    /// The index in the stream of finite stamp `k`.
    fn index(&self, k: usize) -> usize {
        self.finite
            .as_ref()
            .map_or(k, |f| f.get(k).copied().unwrap_or(k))
    }
}

/// [`agreed_span`] with the [`Runs`] of `raw`'s unclean vectors and each channel's group
/// (`of`, in [`Channel::ALL`] order) known.
fn agreed_span_of(
    raw: &RawSignals,
    groups: &[Runs<'_>],
    of: &[Option<usize>],
) -> Option<(Seconds, Seconds)> {
    Channel::ALL
        .iter()
        .zip(of)
        .filter_map(|(c, g)| Some((raw.get(*c)?, g.and_then(|g| groups.get(g)))))
        .filter_map(|(s, g)| {
            let Some(Runs { t, runs, .. }) = g else {
                return Some((s.t[0], s.t[s.len() - 1]));
            };
            let r = runs.iter().max_by_key(|r| r.len())?;
            (r.len() >= MIN_RUN).then(|| (t[r.start], t[r.end - 1]))
        })
        .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
}

/// One stream with its bad stamps dropped, and (count, first index) of what was dropped;
/// `agreed` is the span of [`agreed_span`] (None: no such check).
pub fn clean_series(
    s: &Series,
    agreed: Option<(Seconds, Seconds)>,
) -> (Series, Option<(usize, usize)>) {
    match plan(&Runs::of(&s.t), agreed) {
        Some(p) => (
            Series {
                t: kept(&s.t, &p.keep).collect(),
                y: kept(&s.y, &p.keep).collect(),
            },
            Some((p.count, p.first_index)),
        ),
        None => (s.clone(), None),
    }
}

/// The samples one stamp vector keeps, when it loses some.
struct Plan {
    /// Per sample, whether it is kept.
    keep: Vec<bool>,
    /// How many are dropped.
    count: usize,
    /// The first dropped sample's index and stamp.
    first_index: usize,
    first_t: f64,
}

/// What a stream with these [`Runs`] keeps: None when it keeps every stamp; `agreed` as in
/// [`clean_series`].
fn plan(runs: &Runs<'_>, agreed: Option<(Seconds, Seconds)>) -> Option<Plan> {
    let Runs {
        t, gap, runs: rs, ..
    } = runs;
    let gap = *gap;
    let outside = |r: &Range<usize>| {
        agreed.is_some_and(|(lo, hi)| t[r.clone()].iter().all(|x| *x < lo - gap || *x > hi + gap))
    };
    let mut keep = vec![false; runs.stamps.len()];
    // the last stamp kept and its sample's index in the stream
    let mut last: Option<(f64, usize)> = None;
    for (i, r) in rs.iter().enumerate() {
        if r.len() < MIN_RUN && (out_of_order(t, rs, i) || outside(r)) {
            continue;
        }
        for (k, &x) in t.get(r.clone()).unwrap_or_default().iter().enumerate() {
            match last {
                Some((p, _)) if x < p => continue,
                // a repeated stamp: the later sample supersedes the earlier one
                Some((p, j)) if x == p => {
                    if let Some(kj) = keep.get_mut(j) {
                        *kj = false;
                    }
                }
                _ => {}
            }
            let at = runs.index(r.start + k);
            last = Some((x, at));
            if let Some(ka) = keep.get_mut(at) {
                *ka = true;
            }
        }
    }
    let first_index = keep.iter().position(|k| !k)?;
    let count = keep.iter().filter(|k| !**k).count();
    Some(Plan {
        keep,
        count,
        first_index,
        // as read, finite or not
        first_t: runs.stamps.get(first_index).copied().unwrap_or(f64::NAN),
    })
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
    median_step(t, Steps::Positive)
}

/// Which steps `t[i + 1] - t[i]` between consecutive stamps [`median_step`] takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Steps {
    /// Every step, whatever its sign or value.
    All,
    /// The positive finite steps only.
    Positive,
}

/// The key of `x` in the order of `f64::total_cmp`, as an integer (its own inverse).
#[inline(always)]
fn order_key(bits: i64) -> i64 {
    bits ^ ((((bits >> 63) as u64) >> 1) as i64)
}

/// The key of step `b - a` ([`order_key`]), or `i64::MAX` when `steps` leaves it out (no step
/// [`Steps::Positive`] takes has that key: it is above +∞'s).
#[inline(always)]
fn step_key(a: f64, b: f64, steps: Steps) -> i64 {
    let d = b - a;
    let key = order_key(d.to_bits() as i64);
    match steps {
        Steps::All => key,
        Steps::Positive => {
            if (d > 0.0) & (d < f64::INFINITY) {
                key
            } else {
                i64::MAX
            }
        }
    }
}

/// Distinct steps [`median_step`] counts exactly in its pass.
const CANDIDATES: usize = 6;
/// Steps sampled, evenly over the stamps, to choose the candidates.
const SAMPLED: usize = 63;
/// Slots of [`count_slots`]: each candidate, and the open ranges around them.
const SLOTS: usize = 2 * CANDIDATES + 1;

/// The element at index `n / 2` of the `n` steps of `t` that `steps` takes, sorted by
/// `f64::total_cmp` (None when there is none): the value [`middle`] gives for them, found
/// without a copy. A few candidate values, the distinct steps around the middle of an even
/// sample, split the steps into the candidates and the open ranges between them; one pass
/// without branches counts each (a logged clock's steps take few values, so the middle is
/// usually a candidate); when the middle lies in a range, only that range's steps are
/// collected and the element selected.
pub(crate) fn median_step(t: &[f64], steps: Steps) -> Option<Seconds> {
    let taken = move |k: &i64| steps == Steps::All || *k != i64::MAX;
    let keys = || {
        t.iter()
            .zip(t.iter().skip(1))
            .map(move |(&a, &b)| step_key(a, b, steps))
    };
    let m = t.len().saturating_sub(1);
    let mut sample: Vec<i64> = if m < 4 * SAMPLED {
        Vec::new()
    } else {
        (0..SAMPLED)
            .filter_map(|j| {
                let i = j * (m - 1) / (SAMPLED - 1);
                Some(step_key(*t.get(i)?, *t.get(i + 1)?, steps))
            })
            .filter(taken)
            .collect()
    };
    sample.sort_unstable();
    let Some(&mid) = sample.get(sample.len() / 2) else {
        return select_keys(keys().filter(taken), m, None);
    };
    if let Some(v) = confirm(t, steps, mid) {
        return Some(v);
    }
    sample.dedup();
    // the distinct sampled steps around the middle, the last repeated if there are fewer
    let at = sample.partition_point(|&k| k < mid);
    let lo = at
        .saturating_sub(CANDIDATES / 2)
        .min(sample.len().saturating_sub(CANDIDATES));
    let mut cand = [mid; CANDIDATES];
    let mut last = mid;
    for (j, c) in cand.iter_mut().enumerate() {
        last = sample.get(lo + j).copied().unwrap_or(last);
        *c = last;
    }
    let (slots, left_out) = count_slots(t, steps, &cand);
    let rank = (m - left_out) / 2;
    let mut below = 0;
    for (slot, &count) in slots.iter().enumerate() {
        if rank < below + count {
            let j = slot / 2;
            if slot % 2 == 1 {
                return cand.get(j).map(|&k| f64::from_bits(order_key(k) as u64));
            }
            // strictly between candidates j - 1 and j (below the first, above the last)
            let after = j.checked_sub(1).and_then(|i| cand.get(i)).copied();
            let before = cand.get(j).copied();
            let inside = move |k: &i64| {
                after.is_none_or(|a| *k > a) && before.is_none_or(|b| *k < b) && taken(k)
            };
            return select_keys(keys().filter(inside), count, Some(rank - below));
        }
        below += count;
    }
    None
}

/// The step of key `mid` when it is the middle of the steps of `t` that `steps` takes, found
/// by counting the steps below and equal to it in one pass of float comparisons (the compiler
/// makes them vector instructions); None when it is not, or is not a positive finite step
/// (whose float order is then not `total_cmp`'s).
fn confirm(t: &[f64], steps: Steps, mid: i64) -> Option<Seconds> {
    let c = f64::from_bits(order_key(mid) as u64);
    if !((c > 0.0) & (c < f64::INFINITY)) {
        return None;
    }
    let (a, b) = (t.get(..t.len().checked_sub(1)?)?, t.get(1..)?);
    let (mut below, mut equal, mut out) = (0u64, 0u64, 0u64);
    match steps {
        Steps::Positive => {
            for (&p, &q) in a.iter().zip(b) {
                let d = q - p;
                below += u64::from((d > 0.0) & (d < c));
                equal += u64::from(d == c);
                out += u64::from(!((d > 0.0) & (d < f64::INFINITY)));
            }
        }
        Steps::All => {
            for (&p, &q) in a.iter().zip(b) {
                let d = q - p;
                // below `c` in `total_cmp`'s order: smaller, or a NaN with its sign bit set
                below += u64::from(d < c) | (u64::from(d.is_nan()) & (d.to_bits() >> 63));
                equal += u64::from(d == c);
            }
        }
    }
    let rank = (a.len() as u64 - out) / 2;
    (below <= rank && rank < below + equal).then_some(c)
}

/// Per slot, the steps of `t` counted: slot `2j + 1` holds those equal to candidate `j`
/// (`cand` is sorted; a repeated candidate's second slot stays empty), slot `2j` those between
/// candidates `j - 1` and `j`, slot `2 CANDIDATES` those above the last; with the number of
/// steps `steps` leaves out, which are not in any slot.
fn count_slots(t: &[f64], steps: Steps, cand: &[i64; CANDIDATES]) -> ([usize; SLOTS], usize) {
    // four tallies side by side, so that consecutive equal steps do not wait on each other
    let mut tally = [[0usize; SLOTS]; 4];
    let mut left_out = 0usize;
    let mut count = |tl: &mut [usize; SLOTS], k: i64| {
        let mut above = 0usize;
        let mut equal = 0usize;
        for c in cand {
            above += usize::from(k > *c);
            equal |= usize::from(k == *c);
        }
        // a left-out step (i64::MAX) is above every candidate: counted apart, not in a slot
        let out = usize::from(steps == Steps::Positive && k == i64::MAX);
        left_out += out;
        if let Some(c) = tl.get_mut(2 * above + equal) {
            *c += 1 - out;
        }
    };
    let (Some(a), Some(b)) = (t.get(..t.len().saturating_sub(1)), t.get(1..)) else {
        return ([0; SLOTS], 0);
    };
    let mut blocks = a.chunks_exact(4).zip(b.chunks_exact(4));
    for (x, y) in blocks.by_ref() {
        for ((tl, &p), &q) in tally.iter_mut().zip(x).zip(y) {
            count(tl, step_key(p, q, steps));
        }
    }
    let done = a.len() / 4 * 4;
    let [first, ..] = &mut tally;
    for (&p, &q) in a.iter().zip(b).skip(done) {
        count(first, step_key(p, q, steps));
    }
    let mut slots = [0usize; SLOTS];
    for tl in &tally {
        for (s, c) in slots.iter_mut().zip(tl) {
            *s += c;
        }
    }
    (slots, left_out)
}

/// The key at index `rank` (None: the middle, `n / 2`) of `keys` sorted, as its f64; `n` is
/// at most `hint`. The keys are collected and the element selected, or, where the memory for
/// them is refused, found by halving the key range (one pass per halving, nothing kept).
fn select_keys(
    keys: impl Iterator<Item = i64> + Clone,
    hint: usize,
    rank: Option<usize>,
) -> Option<Seconds> {
    let value = |k: i64| f64::from_bits(order_key(k) as u64);
    let mut v: Vec<i64> = Vec::new();
    if v.try_reserve_exact(hint).is_err() {
        let n = keys.clone().count();
        let rank = rank.unwrap_or(n / 2);
        if rank >= n {
            return None;
        }
        // the least key with more than `rank` keys at or below it
        let (mut lo, mut hi) = (i64::MIN, i64::MAX);
        while lo < hi {
            let mid = lo + ((hi as i128 - lo as i128) / 2) as i64;
            if keys.clone().filter(|&k| k <= mid).count() > rank {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        return Some(value(lo));
    }
    v.extend(keys);
    let rank = rank.unwrap_or(v.len() / 2);
    if rank >= v.len() {
        return None;
    }
    Some(value(*v.select_nth_unstable(rank).1))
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

    /// The cleaning in its first form, the independent route: every stream on its own (its
    /// finite stamps copied with their indices, its runs, a keep flag per sample, the kept
    /// samples copied), the agreed span over the streams' longest runs.
    fn first_form(raw: &RawSignals) -> (Vec<Option<Series>>, Vec<Dropped>) {
        let cut = |s: &Series| {
            let finite: Vec<usize> = (0..s.len()).filter(|&i| s.t[i].is_finite()).collect();
            let t: Vec<f64> = finite.iter().map(|&i| s.t[i]).collect();
            let gap = gap_of(&t);
            let r = runs(&t, gap);
            (finite, t, gap, r)
        };
        let agreed = Channel::ALL
            .iter()
            .filter_map(|&c| raw.get(c))
            .filter_map(|s| {
                if is_clean(&s.t) {
                    return Some((s.t[0], s.t[s.len() - 1]));
                }
                let (_, t, _, r) = cut(s);
                let r = r.iter().max_by_key(|r| r.len())?;
                (r.len() >= MIN_RUN).then(|| (t[r.start], t[r.end - 1]))
            })
            .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)));
        let mut dropped = Vec::new();
        let series = Channel::ALL
            .iter()
            .map(|&c| {
                let s = raw.get(c)?;
                if is_clean(&s.t) {
                    return Some(s.clone());
                }
                let (finite, t, gap, rs) = cut(s);
                let outside = |r: &Range<usize>| {
                    agreed.is_some_and(|(lo, hi)| {
                        t[r.clone()].iter().all(|x| *x < lo - gap || *x > hi + gap)
                    })
                };
                let mut keep = vec![false; s.len()];
                let mut last: Option<usize> = None;
                for (i, r) in rs.iter().enumerate() {
                    if r.len() < MIN_RUN && (out_of_order(&t, &rs, i) || outside(r)) {
                        continue;
                    }
                    for k in r.clone() {
                        match last {
                            Some(j) if t[k] < t[j] => continue,
                            Some(j) if t[k] == t[j] => keep[finite[j]] = false,
                            _ => {}
                        }
                        last = Some(k);
                        keep[finite[k]] = true;
                    }
                }
                let Some(first) = keep.iter().position(|k| !k) else {
                    return Some(s.clone());
                };
                let kept = Series {
                    t: (0..s.len()).filter(|&i| keep[i]).map(|i| s.t[i]).collect(),
                    y: (0..s.len()).filter(|&i| keep[i]).map(|i| s.y[i]).collect(),
                };
                dropped.push(Dropped {
                    channel: c,
                    count: keep.iter().filter(|k| !**k).count(),
                    first_index: first,
                    first_t: s.t[first],
                    interval: median_interval(&kept.t).unwrap_or(0.0),
                });
                Some(kept)
            })
            .collect();
        (series, dropped)
    }

    /// A stream's stamps and values, bit for bit.
    type Bits = (Vec<u64>, Vec<u64>);

    /// The streams' stamps and values bit for bit, and the drops' texts (which carry every field).
    fn shown(series: &[Option<Series>], dropped: &[Dropped]) -> (Vec<Option<Bits>>, Vec<String>) {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        (
            series
                .iter()
                // an emptied stream and none alike
                .map(|s| {
                    s.as_ref()
                        .filter(|s| !s.is_empty())
                        .map(|s| (bits(&s.t), bits(&s.y)))
                })
                .collect(),
            dropped
                .iter()
                .map(|d| format!("{d} {:?} {}", d.channel, d.first_t.to_bits()))
                .collect(),
        )
    }

    #[test]
    fn the_shared_cleaning_is_the_first_form_on_edge_cases() {
        let mut cases: Vec<Vec<f64>> = vec![
            vec![],
            vec![3.0],
            vec![f64::NAN],
            vec![1.0, f64::NAN, 2.0],
            vec![5.0, 4.0, 3.0, 2.0],
            vec![0.0, 0.0, 0.0, 0.0],
        ];
        let mut t = regular(600);
        t[50] = f64::NAN;
        t[51] = f64::INFINITY;
        t[300] = t[299] - 0.001; // back
        t[301] = t[300]; // a repeat
        cases.push(t);
        let mut t = vec![0.0]; // an anchor
        t.extend(regular(300));
        t.extend(regular(300).iter().map(|x| x + 40.0)); // a gap
        t.push(1.8e13);
        cases.push(t);
        let mut t = regular(400);
        t[0] = f64::NAN;
        t[200] = -1e9; // a spike back
        cases.push(t);
        for (i, a) in cases.iter().enumerate() {
            for b in [regular(500), cases[(i + 3) % cases.len()].clone()] {
                // two streams share `a`'s vector (one message's fields), one holds `b`
                let mut raw = RawSignals::default();
                let ta = Stamps::from(a.clone());
                for (k, c) in [Channel::Roll, Channel::Pitch].into_iter().enumerate() {
                    *raw.series_mut(c) = Series {
                        t: ta.clone(),
                        y: (0..a.len()).map(|j| (j * 10 + k) as f64).collect(),
                    };
                }
                *raw.series_mut(Channel::RollRate) = Series {
                    y: (0..b.len()).map(|j| -(j as f64)).collect(),
                    t: b.into(),
                };
                let want = {
                    let (s, d) = first_form(&raw);
                    shown(&s, &d)
                };
                let (view, d) = clean_view(&raw);
                let view: Vec<Option<Series>> =
                    view.into_iter().map(|s| s.map(Cow::into_owned)).collect();
                assert_eq!(shown(&view, &d), want, "case {i}: the view");
                let (out, d) = clean(&raw);
                let out: Vec<Option<Series>> = Channel::ALL
                    .iter()
                    .map(|&c| out.series[c.index()].clone())
                    .collect();
                assert_eq!(shown(&out, &d), want, "case {i}: the copy");
                let d = clean_in_place(&mut raw);
                let inplace: Vec<Option<Series>> = Channel::ALL
                    .iter()
                    .map(|&c| raw.series[c.index()].clone())
                    .collect();
                assert_eq!(shown(&inplace, &d), want, "case {i}: in place");
                let (r, p) = (raw.get(Channel::Roll), raw.get(Channel::Pitch));
                if let (Some(r), Some(p)) = (r, p) {
                    assert!(
                        r.t.same(&p.t),
                        "case {i}: the cleaned vector is still shared"
                    );
                }
            }
        }
    }

    /// The sorted list's middle element, the independent route.
    fn sorted_middle(v: &[f64]) -> Option<f64> {
        let mut d = v.to_vec();
        d.sort_by(f64::total_cmp);
        d.get(d.len() / 2).copied()
    }

    /// The sorted steps' middle element, by the definition: every step (`All`) or the positive
    /// finite ones, sorted by `total_cmp`, the element at index n / 2.
    fn sorted_step_middle(t: &[f64], steps: Steps) -> Option<u64> {
        let d: Vec<f64> = t
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| steps == Steps::All || (*d > 0.0 && d.is_finite()))
            .collect();
        sorted_middle(&d).map(f64::to_bits)
    }

    #[test]
    fn the_median_step_is_the_sorted_middle_on_random_repeated_unsorted_and_odd_stamps() {
        let mut rng = crate::sim::Rng::new(19);
        let mut cases: Vec<Vec<f64>> = Vec::new();
        for n in [0usize, 1, 2, 3, 251, 252, 253, 254, 1000, 4099, 20_000] {
            // a logged µs clock as seconds (steps a few ulps apart), with jitter, repeats
            // and a few steps back
            let mut us = 10_000_000u64;
            let mut clock = Vec::new();
            for k in 0..n {
                us += 4000 + u64::from(rng.uniform() < 0.1) * (rng.uniform() * 9.0) as u64;
                clock.push(us as f64 / 1e6);
                if k % 97 == 5 {
                    clock.push(us as f64 / 1e6); // a repeated stamp
                }
                if k % 501 == 7 {
                    clock.push((us - 9000) as f64 / 1e6); // one behind
                }
            }
            cases.push(clock);
            // uniform random stamps, not sorted: every step distinct (the selection)
            cases.push((0..n).map(|_| rng.uniform() * 100.0 - 50.0).collect());
            // a handful of values, repeated, in random order
            cases.push(
                (0..n)
                    .map(|_| (rng.uniform() * 7.0).floor() * 0.5)
                    .collect(),
            );
            // two clocks interleaved: the middle falls between sampled values
            cases.push(
                (0..n)
                    .map(|k| k as f64 * 0.004 + if k % 3 == 0 { 1e-9 * k as f64 } else { 0.0 })
                    .collect(),
            );
        }
        let mut odd: Vec<f64> = (0..2000).map(|k| k as f64 * 0.01).collect();
        odd[10] = f64::NAN;
        odd[500] = f64::INFINITY;
        odd[501] = f64::NEG_INFINITY;
        odd[900] = -0.0;
        odd[901] = 0.0;
        cases.push(odd);
        cases.push(vec![1.0; 5000]);
        for (i, t) in cases.iter().enumerate() {
            for steps in [Steps::All, Steps::Positive] {
                assert_eq!(
                    median_step(t, steps).map(f64::to_bits),
                    sorted_step_middle(t, steps),
                    "case {i} ({} stamps), {steps:?}",
                    t.len()
                );
            }
            let all: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
            assert_eq!(
                median_step(t, Steps::All).map(f64::to_bits),
                middle(all.iter().copied()).map(f64::to_bits),
                "case {i}: the same value as the counting route"
            );
        }
    }

    #[test]
    fn selecting_by_halving_the_key_range_gives_the_collected_selection() {
        let keys: Vec<i64> = [3.5, -1.0, 0.0, -0.0, 2.0, 2.0, 7.25, f64::NAN, 1e-300]
            .iter()
            .map(|x: &f64| order_key(x.to_bits() as i64))
            .collect();
        for rank in 0..keys.len() + 1 {
            // a hint no allocator grants takes the halving route
            let halved = select_keys(keys.iter().copied(), usize::MAX, Some(rank));
            let collected = select_keys(keys.iter().copied(), keys.len(), Some(rank));
            assert_eq!(
                halved.map(f64::to_bits),
                collected.map(f64::to_bits),
                "{rank}"
            );
            assert_eq!(halved.is_some(), rank < keys.len());
        }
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
