//! Resampling of a log's irregular channel series onto the uniform grid of METHOD §1: linear
//! interpolation for measurements, zero-order hold for commands and set-points. Ts defaults to
//! the median interval of the rate-controller output stream (the moment commands), and the grid
//! starts at that stream's first sample, so a log whose messages sit on one grid is reproduced
//! exactly. Stamps that go backwards, repeat or jump far outside their stream's rhythm are
//! dropped first ([`super::timebase`]), and the grid is never longer than
//! [`MAX_GRID_PER_SAMPLE`] times the densest stream's samples (plus [`MAX_GRID_EXTRA`]): one bad
//! stamp cannot make it long.

use std::borrow::Cow;

use super::timebase::{self, Dropped};
use super::{Channel, Interpolation, RawSignals, Series, Signals};
use crate::units::Seconds;
use crate::warning::Warning;

/// The grid holds at most this many instants per sample of the densest stream ...
pub const MAX_GRID_PER_SAMPLE: usize = 4;
/// ... plus this many.
pub const MAX_GRID_EXTRA: usize = 1024;

/// Why a set of series cannot be put on a grid.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ResampleError {
    /// The stream that defines the grid is missing or too short.
    #[error("the log has no usable moment-command stream (roll_cmd or pitch_cmd; {channel} holds {samples} samples, at least 2 are needed), and vrft needs the rate controller's output: ArduPilot RATE.ROut/POut, PX4 vehicle_torque_setpoint or actuator_controls_0, MAVLink ACTUATOR_CONTROL_TARGET or PID_TUNING; `vrft inspect` shows what the log holds")]
    NoGridStream {
        /// Channel that defines the grid.
        channel: &'static str,
        /// Samples it holds.
        samples: usize,
    },
    /// A sample time given by the user is not usable.
    #[error("sample time {0} s is not a positive finite number")]
    BadSampleTime(f64),
    /// The grid stream's span would need far more grid instants than the log holds samples,
    /// and no run of it holding half its samples fits.
    #[error("{channel} holds {samples} samples spread over {span_s:.3} s at a median interval of {ts} s: a grid over them would need {needed} instants, more than {cap} ({MAX_GRID_PER_SAMPLE} per sample of the densest stream); the log's time stamps are irregular or damaged: see `vrft inspect`")]
    SparseGrid {
        /// Channel that defines the grid.
        channel: &'static str,
        /// Its samples.
        samples: usize,
        /// The span the grid would cover, seconds.
        span_s: Seconds,
        /// The step, seconds.
        ts: Seconds,
        /// Instants needed.
        needed: usize,
        /// The bound.
        cap: usize,
    },
}

/// The uniform record and what was noticed on the way.
#[derive(Debug)]
pub struct Gridded {
    /// The record.
    pub signals: Signals,
    /// Channels the log did not have (filled with zeros).
    pub missing: Vec<Channel>,
    /// Human-readable warnings.
    pub warnings: Vec<Warning>,
    /// Stamps dropped per stream (also in `warnings`).
    pub dropped: Vec<Dropped>,
}

/// Rounds a sample time to the nanosecond, so that `t0 + k * ts` does not drift on long records.
pub fn snap_ts(ts: Seconds) -> Seconds {
    let snapped = (ts * 1e9).round() / 1e9;
    if snapped > 0.0 {
        snapped
    } else {
        ts
    }
}

/// Puts every channel of `raw` on one uniform grid.
///
/// Every stream's bad stamps are dropped first ([`timebase::clean`]). The grid is defined by
/// the roll moment command (or the pitch one when roll is absent): it starts at that stream's
/// first sample and ends at its last, with `ts` (or the stream's median interval) as the step;
/// when that span would need more than the bound of the module doc, the stream's longest run
/// (between gaps) is the span. Roll/pitch channels the log lacks are filled with zeros and listed
/// in `missing`; yaw channels it lacks stay absent (empty). The heading channels are
/// interpolated on their unwrapped series and wrapped to (−π, π] after ([`unwrap_headings`],
/// [`wrap_headings`]).
///
/// # Errors
/// [`ResampleError::NoGridStream`] when neither command stream has two samples;
/// [`ResampleError::SparseGrid`] when even the longest run is over the bound.
pub fn to_grid(raw: &RawSignals, ts: Option<Seconds>) -> Result<Gridded, ResampleError> {
    grid_of(raw, ts, false).map(|(g, _)| g)
}

/// [`to_grid`] of a record that is not needed after: the value vector of every channel whose
/// stamps are the grid's instants ([`Plan`]'s identity) becomes its column as it is, neither
/// copied nor sampled (the same values: on a stamp a channel is its value there).
///
/// # Errors
/// As [`to_grid`].
pub fn to_grid_owned(mut raw: RawSignals, ts: Option<Seconds>) -> Result<Gridded, ResampleError> {
    let (mut g, on_grid) = grid_of(&raw, ts, true)?;
    for c in on_grid {
        let taken = raw.series.get_mut(c.index()).and_then(Option::take);
        if let (Some(s), Some(column)) = (taken, g.signals.data.get_mut(c.index())) {
            *column = s.y;
        }
    }
    Ok(g)
}

/// [`to_grid`]; with `take`, the columns of the channels on the grid's instants read unchanged
/// from `raw` (not headings, not cleaned) are left empty and listed, for the caller to move in.
fn grid_of(
    raw: &RawSignals,
    ts: Option<Seconds>,
    take: bool,
) -> Result<(Gridded, Vec<Channel>), ResampleError> {
    // the streams as cleaned: borrowed where no stamp is dropped, so no copy of the log (the
    // headings, unwrapped in place, are copies)
    let (mut view, dropped) = timebase::clean_view(raw);
    // the two headings side by side (each its own serial chain)
    if let Ok([yaw, yaw_sp]) = view.get_disjoint_mut(HEADINGS.map(Channel::index)) {
        let unwrap = |s: &mut Option<Cow<Series>>| {
            if let Some(s) = s {
                unwrap_series(s.to_mut());
            }
        };
        if yaw.as_ref().map_or(0, |s| s.len()) < SIDE_BY_SIDE_FROM {
            unwrap(yaw);
            unwrap(yaw_sp);
        } else {
            crate::parallel::join(|| unwrap(yaw), || unwrap(yaw_sp));
        }
    }
    let series: Vec<Option<&Series>> = view
        .iter()
        .map(|s| s.as_deref().filter(|s| !s.is_empty()))
        .collect();
    let get = |c: Channel| series.get(c.index()).copied().flatten();
    let grid_ch = if get(Channel::RollCmd).map_or(0, Series::len) >= 2 {
        Channel::RollCmd
    } else {
        Channel::PitchCmd
    };
    let grid = match get(grid_ch) {
        Some(s) if s.len() >= 2 => s,
        other => {
            return Err(ResampleError::NoGridStream {
                channel: grid_ch.name(),
                samples: other.map_or(0, Series::len),
            })
        }
    };
    let ts = match ts {
        Some(ts) if ts.is_finite() && ts > 0.0 => ts,
        Some(ts) => return Err(ResampleError::BadSampleTime(ts)),
        None => snap_ts(grid.median_interval().unwrap_or(0.0)),
    };
    if !(ts.is_finite() && ts > 0.0) {
        return Err(ResampleError::BadSampleTime(ts));
    }
    let mut warnings: Vec<Warning> = dropped
        .iter()
        .cloned()
        .map(Warning::DroppedStamps)
        .collect();
    let densest = series.iter().flatten().map(|s| s.len()).max().unwrap_or(0);
    let (t0, t_end, n) = span(densest, grid, grid_ch, ts, &mut warnings)?;
    let time_s: Vec<Seconds> = (0..n).map(|k| t0 + k as f64 * ts).collect();
    let mut missing = Vec::new();
    for &c in &Channel::ALL {
        match get(c) {
            None => missing.push(c),
            Some(s) => edge_warnings(c, s, t0, t_end, &mut warnings),
        }
    }
    // one merge pass of each distinct stamp vector with the grid (the channels of one message
    // share theirs), then each channel read through its vector's plan, side by side
    let shared: Vec<&Series> = stamp_groups(&series);
    let plans = crate::parallel::map(&shared, |s| Plan::new(&s.t, &time_s, ts));
    let plan_of = |s: &Series| {
        let k = shared
            .iter()
            .position(|g| g.t.same(&s.t) && s.y.len() == s.t.len())?;
        plans[k].as_ref()
    };
    // a channel on the grid is moved in, not copied: from `raw` by the caller when it is read
    // from there as it is, from `view` when it is a copy made here (an unwrapped heading)
    let moved = |c: Channel, p: &Plan| match view.get(c.index()) {
        Some(Some(Cow::Borrowed(_))) => take && p.identity,
        Some(Some(Cow::Owned(_))) => p.identity,
        _ => false,
    };
    let mut sampled = crate::parallel::map(&Channel::ALL, |&c| match get(c) {
        None if c.is_yaw() => Vec::new(), // absent, not zero-filled ([`wrap_headings`])
        None => vec![0.0; n],
        Some(s) => match plan_of(s) {
            Some(p) if moved(c, p) => Vec::new(),
            Some(p) => p.sample(s, &time_s, c.interpolation()),
            None => sample_series(s, &time_s, ts, c.interpolation()),
        },
    })
    .into_iter();
    let moved: Vec<Channel> = Channel::ALL
        .into_iter()
        .filter(|&c| get(c).and_then(plan_of).is_some_and(|p| moved(c, p)))
        .collect();
    let mut data: [Vec<f64>; Channel::COUNT] =
        std::array::from_fn(|_| sampled.next().unwrap_or_default());
    let mut on_grid = Vec::new();
    for c in moved {
        let taken = view.get_mut(c.index()).and_then(Option::take);
        match (taken, data.get_mut(c.index())) {
            (Some(Cow::Owned(s)), Some(column)) => *column = s.y,
            _ => on_grid.push(c),
        }
    }
    let mut g = Gridded {
        signals: Signals {
            ts,
            time_s,
            data,
            flight: raw.flight.clone(),
        },
        missing,
        warnings,
        dropped,
    };
    wrap_headings(&mut g);
    Ok((g, on_grid))
}

/// Samples from which the two headings are unwrapped and wrapped on two threads.
const SIDE_BY_SIDE_FROM: usize = 1 << 16;

/// The heading channels: angles that wrap at ±π.
const HEADINGS: [Channel; 2] = [Channel::Yaw, Channel::YawSp];

/// Before gridding: each heading series (`yaw`, `yaw_sp`) made continuous, every step between
/// samples taken the short way round, so that interpolation across ±π does not sweep through 0.
pub fn unwrap_headings(raw: &mut RawSignals) {
    for c in HEADINGS {
        if let Some(s) = raw.series[c.index()].as_mut() {
            unwrap_series(s);
        }
    }
}

/// `f` on each value of `v` in order, compiled for SSE4.1 where the processor has it, so that
/// the `floor` of [`super::wrap_pi`] is one instruction rather than a call (the same value:
/// `floor` is exact either way).
fn for_each_value(v: &mut [f64], f: impl FnMut(&mut f64)) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("sse4.1") {
        // SAFETY: the processor has SSE4.1.
        unsafe { for_each_sse41(v, f) };
        return;
    }
    v.iter_mut().for_each(f);
}

/// [`for_each_value`] compiled for SSE4.1.
///
/// # Safety
/// The processor has SSE4.1.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse4.1")]
unsafe fn for_each_sse41(v: &mut [f64], f: impl FnMut(&mut f64)) {
    v.iter_mut().for_each(f);
}

/// One heading series made continuous (see [`unwrap_headings`]).
fn unwrap_series(s: &mut Series) {
    let mut prev: Option<(f64, f64)> = None; // (raw, unwrapped)
    for_each_value(&mut s.y, |y| {
        if !y.is_finite() {
            return;
        }
        let u = match prev {
            Some((r, u)) => u + super::angle_error(*y, r),
            None => *y,
        };
        prev = Some((*y, u));
        *y = u;
    });
}

/// After gridding: the heading channels wrapped back to (−π, π], and the yaw channels the log
/// lacks left absent (empty) rather than zero-filled and reported missing.
pub fn wrap_headings(g: &mut Gridded) {
    let wrap = |v: &mut Vec<f64>| for_each_value(v, |y| *y = super::wrap_pi(*y));
    if let Ok([yaw, yaw_sp]) = g
        .signals
        .data
        .get_disjoint_mut(HEADINGS.map(Channel::index))
    {
        if yaw.len() < SIDE_BY_SIDE_FROM {
            wrap(yaw);
            wrap(yaw_sp);
        } else {
            crate::parallel::join(|| wrap(yaw), || wrap(yaw_sp));
        }
    }
    for c in Channel::YAW {
        if g.missing.contains(&c) {
            g.signals.get_mut(c).clear();
        }
    }
    g.missing.retain(|c| !c.is_yaw());
}

/// The warnings of a stream that starts late or ends early against the grid's span.
fn edge_warnings(c: Channel, s: &Series, t0: Seconds, t_end: Seconds, out: &mut Vec<Warning>) {
    if s.t[0] > t0 + 0.5 {
        out.push(Warning::LateStart {
            channel: c.name(),
            by_s: s.t[0] - t0,
        });
    }
    if s.t[s.len() - 1] < t_end - 0.5 {
        out.push(Warning::EarlyEnd {
            channel: c.name(),
            by_s: t_end - s.t[s.len() - 1],
        });
    }
}

/// The grid's first and last instants and its length: the grid stream's span, or its longest
/// run (when that holds at least half the stream's samples) when the span is over the bound.
fn span(
    densest: usize,
    grid: &Series,
    channel: Channel,
    ts: Seconds,
    warnings: &mut Vec<Warning>,
) -> Result<(Seconds, Seconds, usize), ResampleError> {
    let cap = densest
        .saturating_mul(MAX_GRID_PER_SAMPLE)
        .saturating_add(MAX_GRID_EXTRA);
    let length = |a: f64, b: f64| ((b - a) / ts + 1e-6).floor() + 1.0;
    let (t0, t1) = (grid.t[0], grid.t[grid.len() - 1]);
    if length(t0, t1) <= cap as f64 {
        return Ok((t0, t1, length(t0, t1) as usize));
    }
    let runs = timebase::runs(&grid.t, timebase::gap_of(&grid.t));
    let best = runs
        .iter()
        .max_by_key(|r| r.len())
        .cloned()
        .unwrap_or(0..grid.len());
    let (a, b) = (grid.t[best.start], grid.t[best.end - 1]);
    let needed = length(a, b);
    // the longest run must hold most of the stream, or the grid would not be the flight
    if needed > cap as f64 || best.len() < 2 || 2 * best.len() < grid.len() {
        return Err(ResampleError::SparseGrid {
            channel: channel.name(),
            samples: grid.len(),
            span_s: t1 - t0,
            ts,
            needed: needed.min(usize::MAX as f64) as usize,
            cap,
        });
    }
    warnings.push(Warning::GridLongestRun {
        channel: channel.name(),
        span_s: t1 - t0,
        cap,
        ts,
        from_s: a,
        to_s: b,
        kept: best.len(),
        samples: grid.len(),
    });
    Ok((a, b, needed as usize))
}

/// The series of `series` with distinct stamp vectors (the first of each, by identity), each
/// with as many values as stamps.
fn stamp_groups<'a>(series: &[Option<&'a Series>]) -> Vec<&'a Series> {
    let mut out: Vec<&Series> = Vec::new();
    for s in series.iter().flatten() {
        if s.y.len() == s.t.len() && !out.iter().any(|g| g.t.same(&s.t)) {
            out.push(s);
        }
    }
    out
}

/// Where each grid instant reads a stream with stamps `t`: the index i of [`sample_series`]'s
/// merge and what it takes there, the same for every channel on those stamps.
struct Plan {
    /// i per grid instant (0 before the stream's first stamp); empty for the identity.
    index: Vec<u32>,
    /// [`AT`], [`BETWEEN`] or [`NEXT`] per grid instant; empty for the identity.
    how: Vec<u8>,
    /// Grid instant k reads stamp k, on it ([`AT`]), for every k: the stream's values are the
    /// column.
    identity: bool,
}

/// The value at i (on a stamp, before the first or after the last).
const AT: u8 = 0;
/// Between stamps i and i + 1: interpolated (linear) or the value at i (hold).
const BETWEEN: u8 = 1;
/// Between two equal stamps: the value at i + 1 (linear) or at i (hold).
const NEXT: u8 = 2;

impl Plan {
    /// [`sample_series`]'s merge of `t` with `grid`, once; None for an empty or over-long `t`.
    fn new(t: &[f64], grid: &[Seconds], ts: Seconds) -> Option<Plan> {
        if t.is_empty() || t.len() > u32::MAX as usize {
            return None;
        }
        if on_stamps(t, grid, 1e-3 * ts) {
            return Some(Plan {
                index: Vec::new(),
                how: Vec::new(),
                identity: true,
            });
        }
        Plan::merge(t, grid, ts)
    }

    /// The merge itself, index and kind per grid instant (None as [`Plan::new`]).
    fn merge(t: &[f64], grid: &[Seconds], ts: Seconds) -> Option<Plan> {
        let (&t_first, n) = (t.first()?, t.len());
        if n > u32::MAX as usize {
            return None;
        }
        let tol = 1e-3 * ts;
        let before = grid.iter().take_while(|&&g| g + tol < t_first).count();
        let mut plan = Plan {
            index: vec![0; before],
            how: vec![AT; before],
            identity: false,
        };
        plan.index.reserve(grid.len() - before);
        plan.how.reserve(grid.len() - before);
        let (mut i, last) = (0usize, n - 1);
        for &g in grid.get(before..).unwrap_or_default() {
            let gt = g + tol;
            while i < last && t[i + 1] <= gt {
                i += 1;
            }
            let how = if i == last || (t[i] - g).abs() <= tol {
                AT
            } else if t[i + 1] > t[i] {
                BETWEEN
            } else {
                NEXT
            };
            plan.index.push(i as u32);
            plan.how.push(how);
        }
        Some(plan)
    }

    /// `s` (on the plan's stamps) at the grid instants: [`sample_series`], bit for bit.
    fn sample(&self, s: &Series, grid: &[Seconds], how: Interpolation) -> Vec<f64> {
        let (t, y) = (&s.t[..], &s.y[..]);
        let mut out = Vec::new();
        super::reserve_column(&mut out, grid.len());
        if self.identity {
            // the identity plan has a stamp, and so a value, at every grid instant
            out.extend_from_slice(y.get(..grid.len()).unwrap_or(y));
            return out;
        }
        match how {
            Interpolation::Hold => out.extend(self.index.iter().map(|&i| y[i as usize])),
            Interpolation::Linear => {
                let at = self.index.iter().zip(&self.how).zip(grid);
                out.extend(at.map(|((&i, &h), &g)| {
                    let i = i as usize;
                    match h {
                        AT => y[i],
                        BETWEEN => y[i] + (y[i + 1] - y[i]) * (g - t[i]) / (t[i + 1] - t[i]),
                        _ => y[i + 1],
                    }
                }));
            }
        }
        out
    }
}

/// True when [`sample_series`]'s merge of `t` with `grid` reads stamp k, on it, at every grid
/// instant k: the same lengths, no instant before the first stamp, and at instant k the merge
/// reaches stamp k, stops there and finds it within `tol` (its own comparisons, so its own
/// answer). Checked a block at a time with no exit inside a block.
fn on_stamps(t: &[f64], grid: &[Seconds], tol: f64) -> bool {
    let (Some(&t0), Some(&g0)) = (t.first(), grid.first()) else {
        return false;
    };
    if t.len() != grid.len() || g0 + tol < t0 {
        return false;
    }
    const BLOCK: usize = 256;
    let (t1, g1) = (
        t.get(1..).unwrap_or_default(),
        grid.get(1..).unwrap_or_default(),
    );
    // instant k of those below n − 1: stamp k within tol, and stamp k + 1 not reached (the
    // merge's test negated as it is, so that a NaN stamp answers as it does there)
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    let inner = |((&a, &b), &g): ((&f64, &f64), &f64)| ((a - g).abs() <= tol) & !(b <= g + tol);
    // instant k ≥ 1: stamp k reached from stamp k − 1
    let reached = |(&a, &g): (&f64, &f64)| a <= g + tol;
    let blocks = t
        .chunks(BLOCK)
        .zip(t1.chunks(BLOCK))
        .zip(grid.chunks(BLOCK));
    blocks
        .into_iter()
        .all(|((a, b), g)| a.iter().zip(b).zip(g).fold(true, |all, x| all & inner(x)))
        && t1
            .chunks(BLOCK)
            .zip(g1.chunks(BLOCK))
            .all(|(a, g)| a.iter().zip(g).fold(true, |all, x| all & reached(x)))
}

/// Samples one series at the grid instants. Outside its span the nearest value is held. The
/// series is in time order and the grid increasing (as [`to_grid`] hands them, after the
/// time-base check).
pub fn sample_series(s: &Series, grid: &[Seconds], ts: Seconds, how: Interpolation) -> Vec<f64> {
    let tol = 1e-3 * ts;
    let mut out = Vec::new();
    super::reserve_column(&mut out, grid.len());
    // one length for both (a reader keeps them equal), so the indexing below is checked once
    let n = s.t.len().min(s.y.len());
    let (t, y) = (
        s.t.get(..n).unwrap_or_default(),
        s.y.get(..n).unwrap_or_default(),
    );
    let (Some(&t_first), Some(&y_first)) = (t.first(), y.first()) else {
        return out;
    };
    // before the series: its first value held
    let before = grid.iter().take_while(|&&g| g + tol < t_first).count();
    out.resize(before, y_first);
    let mut i = 0usize; // t[i] <= g + tol
    let last = n - 1;
    for &g in grid.get(before..).unwrap_or_default() {
        let gt = g + tol;
        while i < last && t[i + 1] <= gt {
            i += 1;
        }
        let v = if i == last || (t[i] - g).abs() <= tol {
            y[i]
        } else {
            match how {
                Interpolation::Hold => y[i],
                Interpolation::Linear => {
                    let (ta, tb) = (t[i], t[i + 1]);
                    if tb > ta {
                        y[i] + (y[i + 1] - y[i]) * (g - ta) / (tb - ta)
                    } else {
                        y[i + 1]
                    }
                }
            }
        };
        out.push(v);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(t: &[f64], y: &[f64]) -> Series {
        Series {
            t: t.to_vec().into(),
            y: y.to_vec(),
        }
    }

    #[test]
    fn a_plan_samples_every_channel_on_its_stamps_as_sample_series_does() {
        // irregular stamps with a repeat, starting after and ending before the grid
        let t = [0.013, 0.02, 0.02, 0.031, 0.0405, 0.05, 0.071, 0.08];
        let ts = 0.004;
        let grid: Vec<f64> = (0..30).map(|k| k as f64 * ts).collect();
        let plan = Plan::new(&t, &grid, ts).unwrap();
        for y in [
            [1.0, -2.0, 3.5, 0.25, 7.0, -1.0, 2.0, 0.5],
            [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8],
        ] {
            let s = series(&t, &y);
            for how in [Interpolation::Linear, Interpolation::Hold] {
                let want = sample_series(&s, &grid, ts, how);
                let got = plan.sample(&s, &grid, how);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "{how:?}");
            }
        }
        // one stamp: its value everywhere
        let one = series(&[0.05], &[4.0]);
        let p = Plan::new(&one.t, &grid, ts).unwrap();
        assert!(p
            .sample(&one, &grid, Interpolation::Linear)
            .iter()
            .all(|&v| v == 4.0));
    }

    /// Stamps on a 4 ms grid with the jitter `jitter(k)` (s), and the grid.
    fn jittered(n: usize, jitter: impl Fn(usize) -> f64) -> (Vec<f64>, Vec<f64>) {
        let ts = 0.004;
        let grid: Vec<f64> = (0..n).map(|k| 3.0 + k as f64 * ts).collect();
        let t = grid
            .iter()
            .enumerate()
            .map(|(k, g)| g + jitter(k))
            .collect();
        (t, grid)
    }

    #[test]
    fn the_identity_plan_is_taken_exactly_where_the_merge_reads_stamp_k_at_instant_k() {
        let ts = 0.004;
        let tol = 1e-3 * ts;
        type Case = (&'static str, (Vec<f64>, Vec<f64>));
        let cases: Vec<Case> = vec![
            ("on the grid", jittered(1000, |_| 0.0)),
            (
                "within the tolerance",
                jittered(777, |k| tol * ((k % 7) as f64 / 3.5 - 1.0)),
            ),
            (
                "at the tolerance",
                jittered(600, |k| if k % 2 == 0 { tol } else { -tol }),
            ),
            (
                "one stamp past it",
                jittered(513, |k| if k == 300 { 1.5 * tol } else { 0.0 }),
            ),
            (
                "the first late",
                jittered(300, |k| if k == 0 { 2.0 * tol } else { 0.0 }),
            ),
            (
                "the last far off",
                jittered(257, |k| if k == 256 { 0.5 * ts } else { 0.0 }),
            ),
            (
                "a repeat",
                jittered(400, |k| if k == 10 { -ts } else { 0.0 }),
            ),
            (
                "a NaN",
                jittered(400, |k| if k == 99 { f64::NAN } else { 0.0 }),
            ),
            ("one sample", jittered(1, |_| 0.0)),
        ];
        for (what, (t, grid)) in cases {
            let merged = Plan::merge(&t, &grid, ts).unwrap();
            let reads_k = merged.index.len() == grid.len()
                && merged
                    .index
                    .iter()
                    .enumerate()
                    .all(|(k, &i)| i as usize == k)
                && merged.how.iter().all(|&h| h == AT);
            // the identity only where the merge reads stamp k at instant k, and there except
            // where the first stamp is late (the merge holds it before, on no stamp)
            let late = what == "the first late";
            assert_eq!(on_stamps(&t, &grid, tol), reads_k && !late, "{what}");
            let plan = Plan::new(&t, &grid, ts).unwrap();
            assert_eq!(plan.identity, reads_k && !late, "{what}");
            let y: Vec<f64> = (0..t.len()).map(|k| (k as f64 * 0.37).sin()).collect();
            let s = series(&t, &y);
            for how in [Interpolation::Linear, Interpolation::Hold] {
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let want = sample_series(&s, &grid, ts, how);
                assert_eq!(bits(&plan.sample(&s, &grid, how)), bits(&want), "{what}");
            }
        }
        // a grid of another length is never the identity
        let (t, grid) = jittered(100, |_| 0.0);
        assert!(!on_stamps(&t[..99], &grid, tol) && !on_stamps(&t, &grid[..99], tol));
    }

    #[test]
    fn the_grid_of_an_owned_record_is_that_of_a_borrowed_one() {
        // channels on the grid's stamps, one on other stamps, a heading, one cleaned
        let mut raw = flight(3000);
        let t: Vec<f64> = (0..1500).map(|k| 5.0 + k as f64 * 0.008).collect();
        let y: Vec<f64> = (0..1500).map(|k| (k as f64 * 0.01).cos()).collect();
        *raw.series_mut(Channel::Roll) = series(&t, &y);
        // the heading turns through ±π
        let mut turning = raw.get(Channel::RollCmd).unwrap().clone();
        for (k, v) in turning.y.iter_mut().enumerate() {
            *v = crate::signals::wrap_pi(3.0 + 0.01 * k as f64);
        }
        *raw.series_mut(Channel::Yaw) = turning.clone();
        let mut bad = raw.get(Channel::RollCmd).unwrap().clone();
        bad.t.make_mut()[1200] = f64::NAN;
        *raw.series_mut(Channel::PitchRate) = bad;
        let want = to_grid(&raw, None).unwrap();
        // moved: the channels on the grid's stamps read as they are; not the others
        let (_, moved) = grid_of(&raw, None, true).unwrap();
        assert_eq!(
            moved,
            [Channel::RollRate, Channel::RollCmd, Channel::PitchCmd]
        );
        let got = to_grid_owned(raw, None).unwrap();
        assert_eq!(got.signals.time_s, want.signals.time_s);
        for c in Channel::ALL {
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(got.signals.get(c)), bits(want.signals.get(c)), "{c:?}");
        }
        // the heading on the grid (its unwrapped copy moved in) as sampled and wrapped
        let mut yaw = turning;
        unwrap_series(&mut yaw);
        assert!(yaw.y.iter().any(|&v| v > 4.0));
        let grid = &want.signals.time_s;
        let sampled = sample_series(&yaw, grid, want.signals.ts, Channel::Yaw.interpolation());
        let wrapped: Vec<u64> = sampled
            .iter()
            .map(|&v| crate::signals::wrap_pi(v).to_bits())
            .collect();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(got.signals.get(Channel::Yaw)), wrapped);
        assert_eq!(got.missing, want.missing);
        assert_eq!(
            format!("{:?}", got.warnings),
            format!("{:?}", want.warnings)
        );
    }

    #[test]
    fn a_log_on_the_grid_is_reproduced_exactly() {
        let mut raw = RawSignals::default();
        let t: Vec<f64> = (0..100).map(|k| 12.0 + k as f64 * 0.004).collect();
        let y: Vec<f64> = (0..100).map(|k| (k as f64 * 0.37).sin()).collect();
        *raw.series_mut(Channel::RollCmd) = series(&t, &y);
        *raw.series_mut(Channel::RollRate) = series(&t, &y);
        let g = to_grid(&raw, None).unwrap();
        assert_eq!(g.signals.ts, 0.004);
        assert_eq!(g.signals.len(), 100);
        assert_eq!(g.signals.get(Channel::RollCmd), &y[..]);
        for (a, b) in g.signals.get(Channel::RollRate).iter().zip(&y) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(g.missing.contains(&Channel::PitchExc));
        assert!(!g.missing.contains(&Channel::Yaw) && !g.signals.has(Channel::Yaw));
    }

    #[test]
    fn long_headings_on_two_threads_are_those_of_one_after_the_other() {
        // past SIDE_BY_SIDE_FROM the two headings are unwrapped and wrapped side by side: each
        // the numbers of its own serial pass (unwrap, sample, wrap)
        let n = SIDE_BY_SIDE_FROM + 1000;
        let mut raw = RawSignals::default();
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.004).collect();
        *raw.series_mut(Channel::RollCmd) = series(&t, &vec![0.0; n]);
        let ts: Vec<f64> = (0..n / 2).map(|k| 0.001 + k as f64 * 0.008).collect();
        let turn = |rate: f64| -> Vec<f64> {
            ts.iter()
                .map(|&t| crate::signals::wrap_pi(3.0 + rate * t))
                .collect()
        };
        *raw.series_mut(Channel::Yaw) = series(&ts, &turn(1.0));
        *raw.series_mut(Channel::YawSp) = series(&ts, &turn(-0.7));
        let g = to_grid(&raw, None).unwrap().signals;
        for c in HEADINGS {
            let mut s = raw.series[c.index()].clone().unwrap();
            unwrap_series(&mut s);
            let want: Vec<u64> = sample_series(&s, &g.time_s, g.ts, c.interpolation())
                .into_iter()
                .map(|v| crate::signals::wrap_pi(v).to_bits())
                .collect();
            let got: Vec<u64> = g.get(c).iter().map(|v| v.to_bits()).collect();
            assert_eq!(got, want, "{}", c.name());
        }
    }

    #[test]
    fn heading_interpolates_across_pi_the_short_way() {
        let mut raw = RawSignals::default();
        let t: Vec<f64> = (0..50).map(|k| k as f64 * 0.008).collect();
        let cmd: Vec<f64> = (0..100).map(|k| k as f64 * 0.004).collect();
        *raw.series_mut(Channel::RollCmd) = series(&cmd, &vec![0.0; 100]);
        // the heading turns at 1 rad/s through +π into -π
        let y: Vec<f64> = t
            .iter()
            .map(|&t| crate::signals::wrap_pi(3.0 + t))
            .collect();
        *raw.series_mut(Channel::Yaw) = series(&t, &y);
        *raw.series_mut(Channel::YawSp) = series(&t, &y);
        let g = to_grid(&raw, None).unwrap().signals;
        for (k, (&v, &sp)) in g
            .get(Channel::Yaw)
            .iter()
            .zip(g.get(Channel::YawSp))
            .enumerate()
        {
            let t = g.time_s[k].min(t[49]);
            let want = crate::signals::wrap_pi(3.0 + t);
            assert!(
                crate::signals::angle_error(v, want).abs() < 1e-9,
                "{k}: {v} vs {want}"
            );
            assert!(v > -std::f64::consts::PI && v <= std::f64::consts::PI);
            // held: the last sample at or before the instant
            let held = crate::signals::wrap_pi(3.0 + (t / 0.008 + 1e-6).floor() * 0.008);
            assert!(
                crate::signals::angle_error(sp, held).abs() < 1e-9,
                "{k}: {sp} vs {held}"
            );
        }
        assert!(g.get(Channel::Yaw).iter().any(|&v| v < -3.0));
        assert!(!g.has(Channel::YawRate));
    }

    #[test]
    fn hold_and_linear_differ_between_samples() {
        let s = series(&[0.0, 1.0], &[0.0, 10.0]);
        let grid = [0.0, 0.25, 0.5, 1.0, 2.0];
        assert_eq!(
            sample_series(&s, &grid, 0.25, Interpolation::Hold),
            vec![0.0, 0.0, 0.0, 10.0, 10.0]
        );
        assert_eq!(
            sample_series(&s, &grid, 0.25, Interpolation::Linear),
            vec![0.0, 2.5, 5.0, 10.0, 10.0]
        );
    }

    /// A clean 250 Hz flight of `n` samples on every channel of the inner loop.
    fn flight(n: usize) -> RawSignals {
        let mut raw = RawSignals::default();
        let t: Vec<f64> = (0..n).map(|k| 5.0 + k as f64 * 0.004).collect();
        let y: Vec<f64> = (0..n).map(|k| (k as f64 * 0.1).sin()).collect();
        for c in [Channel::RollCmd, Channel::PitchCmd, Channel::RollRate] {
            *raw.series_mut(c) = series(&t, &y);
        }
        raw
    }

    #[test]
    fn one_bad_stamp_cannot_move_the_grid() {
        let clean = to_grid(&flight(2000), None).unwrap().signals;
        for (k, bad) in [
            (1000, 1.844_674_407_370_955e13), // u64::MAX µs
            (1000, -1.0e5),
            (1999, 5.0 + 1.0e5), // the last stamp 1e5 s away
            (0, -1.0e5),         // the first
            (700, f64::NAN),
        ] {
            let mut raw = flight(2000);
            raw.series_mut(Channel::RollCmd).t.make_mut()[k] = bad;
            raw.series_mut(Channel::RollRate).t.make_mut()[k] = bad;
            let g = to_grid(&raw, None).unwrap();
            assert_eq!(g.signals.ts, clean.ts, "{k} {bad}");
            assert!(
                g.signals.len() <= clean.len() && g.signals.len() >= clean.len() - 2,
                "stamp {bad} at {k}: {} grid instants",
                g.signals.len()
            );
            assert!(!g.warnings.is_empty(), "stamp {bad} at {k} is not reported");
        }
    }

    #[test]
    fn a_grid_stream_too_sparse_for_its_span_is_refused() {
        // pairs of samples 1 µs apart, a second between pairs: the median step is 1 µs
        let mut raw = RawSignals::default();
        let t: Vec<f64> = (0..200)
            .map(|k| (k / 2) as f64 + (k % 2) as f64 * 1e-6)
            .collect();
        *raw.series_mut(Channel::RollCmd) = series(&t, &vec![0.0; 200]);
        let e = to_grid(&raw, None).unwrap_err();
        assert!(matches!(e, ResampleError::SparseGrid { .. }), "{e}");
        assert!(e.to_string().contains("vrft inspect"));
    }

    #[test]
    fn no_command_stream_is_an_error() {
        let raw = RawSignals::default();
        assert!(matches!(
            to_grid(&raw, None),
            Err(ResampleError::NoGridStream { .. })
        ));
    }
}
