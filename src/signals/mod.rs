//! The canonical signal set of METHOD §1: the twelve roll/pitch channels every log format is
//! mapped to and the six optional yaw channels, the irregular per-channel time series a log reader
//! produces ([`RawSignals`]), and the uniform-grid record the tuner works on ([`Signals`]).
//!
//! Yaw angles are in rad, wrapped to (−π, π] ([`wrap_pi`]); every heading error is the wrapped
//! difference ([`angle_error`]).
//!
//! Data flows one way: `log` readers fill a [`RawSignals`], [`resample::to_grid`] turns it into a
//! [`Signals`] on one uniform grid, and everything downstream (windows, VRFT, evaluation) reads
//! only [`Signals`].

pub mod csv;
pub mod flight;
pub mod resample;
pub mod spectrum;
pub mod timebase;

use std::sync::Arc;

use crate::units::Seconds;

/// One of the canonical channels (METHOD §1), in CSV column order after `time_s`: the twelve
/// roll/pitch channels every record holds, then the six optional yaw channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    /// Measured roll angle φ, rad.
    Roll,
    /// Measured pitch angle ϑ, rad.
    Pitch,
    /// Roll attitude set-point φ_o, rad.
    RollSp,
    /// Pitch attitude set-point ϑ_o, rad.
    PitchSp,
    /// Measured roll rate p, rad/s.
    RollRate,
    /// Measured pitch rate q, rad/s.
    PitchRate,
    /// Roll-rate set-point (outer-loop output), rad/s.
    RollRateSp,
    /// Pitch-rate set-point (outer-loop output), rad/s.
    PitchRateSp,
    /// Total roll moment command to the mixer (controller output + excitation), normalised.
    RollCmd,
    /// Total pitch moment command to the mixer (controller output + excitation), normalised.
    PitchCmd,
    /// Injected roll excitation alone (0 when none), normalised.
    RollExc,
    /// Injected pitch excitation alone (0 when none), normalised.
    PitchExc,
    /// Measured heading ψ, rad, wrapped to (−π, π] (optional).
    Yaw,
    /// Heading set-point ψ_o, rad, wrapped to (−π, π] (optional).
    YawSp,
    /// Measured yaw rate r, rad/s (optional).
    YawRate,
    /// Yaw-rate set-point (outer-loop output), rad/s (optional).
    YawRateSp,
    /// Total yaw moment command to the mixer (controller output + excitation), normalised
    /// (optional).
    YawCmd,
    /// Injected yaw excitation alone (0 when none), normalised (optional).
    YawExc,
}

/// Wraps an angle to (−π, π] (a non-finite angle is returned as it is).
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::PI;
    let two_pi = 2.0 * PI;
    let w = a - two_pi * ((a + PI) / two_pi).floor();
    if w <= -PI {
        w + two_pi
    } else if w > PI {
        w - two_pi
    } else {
        w
    }
}

/// The heading error `sp − y` as the shorter way round: `wrap_pi(sp − y)`, in (−π, π].
#[inline]
pub fn angle_error(sp: f64, y: f64) -> f64 {
    wrap_pi(sp - y)
}

/// `pair` then `yaw`: [`Channel::ALL`] from the two sets, so each channel is listed once.
const fn concat(pair: [Channel; 12], yaw: [Channel; 6]) -> [Channel; Channel::COUNT] {
    let mut out = [Channel::Roll; Channel::COUNT];
    let mut i = 0;
    while i < pair.len() {
        out[i] = pair[i];
        i += 1;
    }
    let mut j = 0;
    while j < yaw.len() {
        out[pair.len() + j] = yaw[j];
        j += 1;
    }
    out
}

/// How a channel is carried onto the uniform grid (METHOD §1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    /// Measurements: linear interpolation between samples.
    Linear,
    /// Commands and set-points: zero-order hold (the last value sent).
    Hold,
}

impl Channel {
    /// How many channels there are (roll/pitch and yaw).
    pub const COUNT: usize = 18;

    /// All channels, in canonical CSV order: [`Channel::PAIR`] then [`Channel::YAW`].
    pub const ALL: [Channel; Channel::COUNT] = concat(Channel::PAIR, Channel::YAW);

    /// The six yaw channels, optional in every record.
    pub const YAW: [Channel; 6] = [
        Channel::Yaw,
        Channel::YawSp,
        Channel::YawRate,
        Channel::YawRateSp,
        Channel::YawCmd,
        Channel::YawExc,
    ];

    /// The twelve roll/pitch channels, required in every record.
    pub const PAIR: [Channel; 12] = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollSp,
        Channel::PitchSp,
        Channel::RollRate,
        Channel::PitchRate,
        Channel::RollRateSp,
        Channel::PitchRateSp,
        Channel::RollCmd,
        Channel::PitchCmd,
        Channel::RollExc,
        Channel::PitchExc,
    ];

    /// The six roll/pitch channels every tune reads: angles, rates and moment commands.
    pub const TUNED: [Channel; 6] = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollRate,
        Channel::PitchRate,
        Channel::RollCmd,
        Channel::PitchCmd,
    ];

    /// Position of the channel in [`Channel::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// True for the six optional yaw channels.
    pub fn is_yaw(self) -> bool {
        self.index() >= Channel::PAIR.len()
    }

    /// True for the two heading channels (`yaw`, `yaw_sp`), which are wrapped to (−π, π].
    pub fn is_heading(self) -> bool {
        matches!(self, Channel::Yaw | Channel::YawSp)
    }

    /// The CSV column name.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Roll => "roll",
            Channel::Pitch => "pitch",
            Channel::RollSp => "roll_sp",
            Channel::PitchSp => "pitch_sp",
            Channel::RollRate => "roll_rate",
            Channel::PitchRate => "pitch_rate",
            Channel::RollRateSp => "roll_rate_sp",
            Channel::PitchRateSp => "pitch_rate_sp",
            Channel::RollCmd => "roll_cmd",
            Channel::PitchCmd => "pitch_cmd",
            Channel::RollExc => "roll_exc",
            Channel::PitchExc => "pitch_exc",
            Channel::Yaw => "yaw",
            Channel::YawSp => "yaw_sp",
            Channel::YawRate => "yaw_rate",
            Channel::YawRateSp => "yaw_rate_sp",
            Channel::YawCmd => "yaw_cmd",
            Channel::YawExc => "yaw_exc",
        }
    }

    /// The channel with the given CSV column name.
    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.name() == name)
    }

    /// SI unit of the channel, for tables and docs.
    pub fn unit(self) -> &'static str {
        match self {
            Channel::Roll
            | Channel::Pitch
            | Channel::RollSp
            | Channel::PitchSp
            | Channel::Yaw
            | Channel::YawSp => "rad",
            Channel::RollRate
            | Channel::PitchRate
            | Channel::RollRateSp
            | Channel::PitchRateSp
            | Channel::YawRate
            | Channel::YawRateSp => "rad/s",
            _ => "normalised moment",
        }
    }

    /// Linear for measurements, hold for commands and set-points.
    pub fn interpolation(self) -> Interpolation {
        match self {
            Channel::Roll
            | Channel::Pitch
            | Channel::RollRate
            | Channel::PitchRate
            | Channel::Yaw
            | Channel::YawRate => Interpolation::Linear,
            _ => Interpolation::Hold,
        }
    }

    /// The roll/pitch axis the channel belongs to (a yaw channel has none: `None`).
    pub fn pair_axis(self) -> Option<Axis> {
        (!self.is_yaw()).then(|| self.axis())
    }

    /// The axis the channel belongs to (roll/pitch channels; a yaw channel answers by its index
    /// parity, use [`Channel::pair_axis`] where yaw channels can occur).
    pub fn axis(self) -> Axis {
        if self.index().is_multiple_of(2) {
            Axis::Roll
        } else {
            Axis::Pitch
        }
    }
}

/// A controlled axis. Index 0 is roll, 1 is pitch, everywhere (gain matrices, vectors).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Roll (index 0).
    Roll,
    /// Pitch (index 1).
    Pitch,
}

impl Axis {
    /// Both axes, roll first.
    pub const BOTH: [Axis; 2] = [Axis::Roll, Axis::Pitch];

    /// 0 for roll, 1 for pitch.
    pub fn index(self) -> usize {
        match self {
            Axis::Roll => 0,
            Axis::Pitch => 1,
        }
    }

    /// The other axis.
    pub fn other(self) -> Axis {
        match self {
            Axis::Roll => Axis::Pitch,
            Axis::Pitch => Axis::Roll,
        }
    }

    /// The axis's name, or `"both"` for something on no one axis.
    pub fn label(axis: Option<Axis>) -> &'static str {
        axis.map_or("both", Axis::name)
    }

    /// `"roll"` or `"pitch"`.
    pub fn name(self) -> &'static str {
        match self {
            Axis::Roll => "roll",
            Axis::Pitch => "pitch",
        }
    }

    /// Attitude angle channel of this axis.
    pub fn angle(self) -> Channel {
        [Channel::Roll, Channel::Pitch][self.index()]
    }
    /// Attitude set-point channel of this axis.
    pub fn angle_sp(self) -> Channel {
        [Channel::RollSp, Channel::PitchSp][self.index()]
    }
    /// Measured body-rate channel of this axis.
    pub fn rate(self) -> Channel {
        [Channel::RollRate, Channel::PitchRate][self.index()]
    }
    /// Rate set-point channel of this axis.
    pub fn rate_sp(self) -> Channel {
        [Channel::RollRateSp, Channel::PitchRateSp][self.index()]
    }
    /// Total moment command channel of this axis.
    pub fn cmd(self) -> Channel {
        [Channel::RollCmd, Channel::PitchCmd][self.index()]
    }
    /// Excitation channel of this axis.
    pub fn exc(self) -> Channel {
        [Channel::RollExc, Channel::PitchExc][self.index()]
    }
}

/// The sample instants of one message, shared by every channel read from it: a log reader
/// builds the vector once and each [`Series`] of that message holds a handle to it, so that a
/// message with six kept fields keeps its stamps once, not six times. Reads go through `Deref`
/// to a slice; [`Stamps::make_mut`] copies the vector first when another series shares it.
/// The vector's median step is measured once and kept with it ([`Stamps::median_step`]).
#[derive(Clone, Default)]
pub struct Stamps(Arc<StampVec>);

/// The stamps and, once asked for, their median step.
#[derive(Clone, Default)]
struct StampVec {
    t: Vec<Seconds>,
    median: std::sync::OnceLock<Option<Seconds>>,
}

impl std::fmt::Debug for Stamps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("Stamps").field(&self.0.t).finish()
    }
}

impl Stamps {
    /// The vector to change, copied first if another series shares it (its median step is
    /// then measured again when asked for).
    pub fn make_mut(&mut self) -> &mut Vec<Seconds> {
        let v = Arc::make_mut(&mut self.0);
        if v.median.get().is_some() {
            v.median = std::sync::OnceLock::new();
        }
        &mut v.t
    }

    /// The median of the steps between consecutive stamps, every step counted, sorted by
    /// `f64::total_cmp` (None with fewer than 2 stamps): measured on the first call, kept for
    /// every series that shares the vector.
    pub fn median_step(&self) -> Option<Seconds> {
        *(self.0.median).get_or_init(|| timebase::median_step(&self.0.t, timebase::Steps::All))
    }

    /// True when both handles hold the one same vector (not merely equal values).
    pub fn same(&self, other: &Stamps) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl std::ops::Deref for Stamps {
    type Target = [Seconds];
    fn deref(&self) -> &[Seconds] {
        &self.0.t
    }
}

impl From<Vec<Seconds>> for Stamps {
    fn from(t: Vec<Seconds>) -> Stamps {
        Stamps(Arc::new(StampVec {
            t,
            median: std::sync::OnceLock::new(),
        }))
    }
}

impl FromIterator<Seconds> for Stamps {
    fn from_iter<I: IntoIterator<Item = Seconds>>(it: I) -> Stamps {
        Stamps::from(it.into_iter().collect::<Vec<_>>())
    }
}

impl PartialEq for Stamps {
    fn eq(&self, other: &Stamps) -> bool {
        self.same(other) || self[..] == other[..]
    }
}

impl PartialEq<Vec<Seconds>> for Stamps {
    fn eq(&self, other: &Vec<Seconds>) -> bool {
        self[..] == other[..]
    }
}

/// One channel sampled at irregular instants, as a log reader produces it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Sample instants, vehicle clock, seconds, non-decreasing; shared with the other
    /// channels of the same message.
    pub t: Stamps,
    /// Values in the channel's SI unit.
    pub y: Vec<f64>,
}

/// True when `ok(t[i], t[i + 1])` holds for every step of `t`: checked a block at a time with
/// no exit inside a block, so that the compiler can use vector instructions on the long
/// streams of a log.
#[inline]
pub(crate) fn all_steps(t: &[f64], ok: impl Fn(f64, f64) -> bool) -> bool {
    let (Some(a), Some(b)) = (t.get(..t.len().saturating_sub(1)), t.get(1..)) else {
        return true;
    };
    a.chunks(256)
        .zip(b.chunks(256))
        .all(|(x, y)| x.iter().zip(y).fold(true, |all, (&p, &q)| all & ok(p, q)))
}

/// Room for `n` more values in a column that is then filled front to back (a log's kept
/// series, the grid's columns): reserved once, and on Linux the kernel asked to back the whole
/// 2 MiB stretches of it with huge pages, so that filling a 4 MB column takes a few page
/// faults instead of a thousand. The advice changes how the memory is mapped, never what it
/// holds; where the kernel does not follow it nothing changes.
pub(crate) fn reserve_column(v: &mut Vec<f64>, n: usize) {
    v.reserve(n);
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let start = v.as_ptr() as usize;
        let end = start.saturating_add(v.capacity().saturating_mul(std::mem::size_of::<f64>()));
        let lo = start.div_ceil(HUGE).saturating_mul(HUGE);
        let hi = end / HUGE * HUGE;
        if hi > lo {
            // SAFETY: [lo, hi) lies inside the buffer `v` owns, and MADV_HUGEPAGE is advice on
            // how its pages are backed: it neither reads, writes nor frees them, and an error
            // (a kernel without transparent huge pages) leaves the memory as it was.
            unsafe {
                let _ = libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE);
            }
        }
    }
}

/// True when two stamp vectors hold the same values bit for bit (compared a block at a time,
/// as [`all_steps`]).
#[inline]
pub(crate) fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len()
        && a.chunks(256).zip(b.chunks(256)).all(|(x, y)| {
            x.iter()
                .zip(y)
                .fold(true, |all, (p, q)| all & (p.to_bits() == q.to_bits()))
        })
}

/// Median intervals of series ([`Series::median_interval`]), each distinct stamp vector
/// measured once: the channels of one message share their stamps, compared bit for bit
/// ([`same_bits`]).
#[derive(Default)]
pub(crate) struct Medians<'a> {
    seen: Vec<(&'a [f64], Option<Seconds>)>,
}

impl<'a> Medians<'a> {
    /// The median interval of `s`, taken from an earlier series with the same stamps if any.
    pub(crate) fn of(&mut self, s: &'a Series) -> Option<Seconds> {
        let same = |t: &[f64]| std::ptr::eq(t, &s.t[..]) || same_bits(t, &s.t);
        if let Some(&(_, m)) = self.seen.iter().find(|(t, _)| same(t)) {
            return m;
        }
        let m = s.median_interval();
        self.seen.push((&s.t, m));
        m
    }
}

/// Samples a log reader is collecting: one time vector and `N` value vectors filled side by
/// side, made into `N` series sharing one [`Stamps`] when the reader is done.
#[derive(Clone, Debug)]
pub struct Samples<const N: usize> {
    /// Sample instants, seconds.
    pub t: Vec<Seconds>,
    /// Values, `y[k][i]` of field k at `t[i]`.
    pub y: [Vec<f64>; N],
}

impl<const N: usize> Default for Samples<N> {
    fn default() -> Self {
        Samples {
            t: Vec::new(),
            y: std::array::from_fn(|_| Vec::new()),
        }
    }
}

impl<const N: usize> Samples<N> {
    /// Appends one sample of each field.
    #[inline(always)]
    pub fn push(&mut self, t: Seconds, y: [f64; N]) {
        self.t.push(t);
        for (c, v) in self.y.iter_mut().zip(y) {
            c.push(v);
        }
    }

    /// True when no sample was collected.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Room for `n` more samples ([`reserve_column`]).
    pub fn reserve(&mut self, n: usize) {
        reserve_column(&mut self.t, n);
        for c in &mut self.y {
            reserve_column(c, n);
        }
    }

    /// The `N` series, all holding the one time vector.
    pub fn into_series(self) -> [Series; N] {
        let t = Stamps::from(self.t);
        self.y.map(|y| Series { t: t.clone(), y })
    }
}

impl RawSignals {
    /// Makes every series whose stamps equal an earlier series' stamps (bit for bit) hold that
    /// series' vector, so that each distinct stamp vector is kept once.
    pub fn share_stamps(&mut self) {
        let mut kept: Vec<Stamps> = Vec::new();
        // each vector met, with the kept one it became: the channels of one message hold one
        // vector, compared once
        let mut met: Vec<(Stamps, Stamps)> = Vec::new();
        for s in self.series.iter_mut().flatten() {
            if let Some((_, k)) = met.iter().find(|(m, _)| m.same(&s.t)) {
                s.t = k.clone();
                continue;
            }
            let k = match kept.iter().find(|k| k.same(&s.t) || same_bits(k, &s.t)) {
                Some(k) => k.clone(),
                None => {
                    kept.push(s.t.clone());
                    s.t.clone()
                }
            };
            met.push((std::mem::replace(&mut s.t, k.clone()), k));
        }
    }
}

impl Series {
    /// Appends one sample.
    #[inline]
    pub fn push(&mut self, t: Seconds, y: f64) {
        self.t.make_mut().push(t);
        self.y.push(y);
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True when the series holds no sample.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Median interval between samples, seconds (None with fewer than 2 samples).
    pub fn median_interval(&self) -> Option<Seconds> {
        self.t.median_step()
    }
}

/// The canonical channels as a log reader found them: each channel its own irregular series, or
/// absent. `to_grid` puts them on one uniform grid.
#[derive(Clone, Debug, Default)]
pub struct RawSignals {
    /// Indexed by [`Channel::index`].
    pub series: [Option<Series>; Channel::COUNT],
    /// Where the vehicle flew, as the log's status messages say (METHOD §15).
    pub flight: flight::FlightState,
}

impl RawSignals {
    /// Mutable access to a channel's series, created empty on first use.
    pub fn series_mut(&mut self, c: Channel) -> &mut Series {
        self.series[c.index()].get_or_insert_with(Series::default)
    }

    /// A channel's series, if the log had it.
    pub fn get(&self, c: Channel) -> Option<&Series> {
        self.series[c.index()].as_ref().filter(|s| !s.is_empty())
    }
}

/// The canonical record on one uniform grid: what windows, VRFT and evaluation read.
#[derive(Clone, Debug, PartialEq)]
pub struct Signals {
    /// Sample time, seconds.
    pub ts: Seconds,
    /// Sample instants (vehicle clock), seconds.
    pub time_s: Vec<Seconds>,
    /// Channel data, indexed by [`Channel::index`]: each roll/pitch channel `time_s.len()` long,
    /// each yaw channel that long or empty (absent).
    pub data: [Vec<f64>; Channel::COUNT],
    /// Where the vehicle flew (METHOD §15): windows use only those samples.
    pub flight: flight::FlightState,
}

impl Signals {
    /// An all-zero record of `n` samples at `ts`, starting at `t0`, without yaw channels.
    pub fn zeros(n: usize, ts: Seconds, t0: Seconds) -> Signals {
        Signals {
            ts,
            time_s: (0..n).map(|k| t0 + k as f64 * ts).collect(),
            data: std::array::from_fn(|i| {
                if Channel::ALL[i].is_yaw() {
                    Vec::new()
                } else {
                    vec![0.0; n]
                }
            }),
            flight: flight::FlightState::default(),
        }
    }

    /// [`Signals::zeros`] with the six yaw channels present (all zero) too.
    pub fn zeros_with_yaw(n: usize, ts: Seconds, t0: Seconds) -> Signals {
        let mut s = Signals::zeros(n, ts, t0);
        for c in Channel::YAW {
            *s.get_mut(c) = vec![0.0; n];
        }
        s
    }

    /// True when the record holds channel `c` (every roll/pitch channel; a yaw channel when the
    /// log had it).
    pub fn has(&self, c: Channel) -> bool {
        !c.is_yaw() || !self.data[c.index()].is_empty()
    }

    /// True when the record holds the yaw channels a yaw tuning needs: `yaw`, `yaw_rate` and
    /// `yaw_cmd`.
    pub fn has_yaw(&self) -> bool {
        !self.is_empty()
            && [Channel::Yaw, Channel::YawRate, Channel::YawCmd]
                .into_iter()
                .all(|c| self.has(c))
    }

    /// The channels the record holds, in canonical order.
    pub fn channels(&self) -> impl Iterator<Item = Channel> + '_ {
        Channel::ALL.into_iter().filter(|&c| self.has(c))
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// True when there is no sample.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    /// One channel's samples.
    pub fn get(&self, c: Channel) -> &[f64] {
        &self.data[c.index()]
    }

    /// One channel's samples, mutable.
    pub fn get_mut(&mut self, c: Channel) -> &mut Vec<f64> {
        &mut self.data[c.index()]
    }

    /// The index of the first sample at or after `t` (len() when none).
    pub fn index_at_or_after(&self, t: Seconds) -> usize {
        self.time_s.partition_point(|&x| x < t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_are_the_middle_of_the_sorted_intervals_for_new_and_seen_stamps() {
        let mut rng = crate::sim::Rng::new(7);
        let mut medians = Medians::default();
        let mut series = Vec::new();
        for n in [0usize, 1, 2, 3, 10, 101, 1000] {
            let mut t = 0.0;
            let s = Series {
                t: (0..n)
                    .map(|_| {
                        t += 0.004 + 0.001 * (rng.uniform() * 40.0).floor();
                        t
                    })
                    .collect(),
                y: vec![0.0; n],
            };
            series.push(s);
        }
        for s in series.iter().chain(series.iter()) {
            let mut d: Vec<f64> = s.t.windows(2).map(|w| w[1] - w[0]).collect();
            d.sort_by(f64::total_cmp);
            let want = d.get(d.len() / 2).copied();
            assert_eq!(medians.of(s), want);
        }
    }
    #[test]
    fn a_kept_median_step_is_measured_again_after_the_stamps_change() {
        let mut a = Series {
            t: vec![0.0, 1.0, 2.0, 3.0].into(),
            y: vec![0.0; 4],
        };
        let b = a.clone();
        assert_eq!(
            (a.median_interval(), b.median_interval()),
            (Some(1.0), Some(1.0))
        );
        for k in 0..4 {
            a.push(3.5 + 0.5 * f64::from(k), 0.0);
        }
        // a's vector was copied when it changed: b keeps its own stamps and median
        assert_eq!(
            (a.median_interval(), b.median_interval()),
            (Some(0.5), Some(1.0))
        );
        assert!(!a.t.same(&b.t));
    }

    #[test]
    fn samples_share_one_time_vector_and_share_stamps_keeps_each_distinct_vector_once() {
        let mut s = Samples::<2>::default();
        for k in 0..5 {
            s.push(k as f64 * 0.004, [k as f64, -(k as f64)]);
        }
        let [a, b] = s.into_series();
        assert!(a.t.same(&b.t));
        assert_eq!((a.y.clone(), b.y[4]), (vec![0.0, 1.0, 2.0, 3.0, 4.0], -4.0));
        let mut raw = RawSignals::default();
        let own: Stamps = (0..5).map(|k| k as f64 * 0.004).collect();
        let other: Stamps = (0..5).map(|k| k as f64 * 0.005).collect();
        raw.series[Channel::Roll.index()] = Some(a.clone());
        raw.series[Channel::RollRate.index()] = Some(Series {
            t: own,
            y: a.y.clone(),
        });
        raw.series[Channel::RollCmd.index()] = Some(Series {
            t: other,
            y: b.y.clone(),
        });
        raw.share_stamps();
        let t = |c: Channel| raw.get(c).map(|s| s.t.clone()).unwrap_or_default();
        assert!(t(Channel::Roll).same(&t(Channel::RollRate)));
        assert!(!t(Channel::Roll).same(&t(Channel::RollCmd)));
        assert_eq!(t(Channel::RollCmd)[4], 0.02);
        // a change to one series copies its stamps first: the other keeps its own
        let mut c = raw.get(Channel::Roll).cloned().unwrap_or_default();
        c.push(1.0, 9.0);
        assert_eq!((c.len(), t(Channel::RollRate).len()), (6, 5));
    }

    use std::f64::consts::PI;

    #[test]
    fn wrap_pi_range() {
        for i in -2000..2000 {
            let a = i as f64 * 0.0137;
            let w = wrap_pi(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            let turns = (a - w) / (2.0 * PI);
            assert!((turns - turns.round()).abs() < 1e-9, "{a} -> {w}");
        }
        assert_eq!(wrap_pi(-PI), PI);
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(3.0 * PI), PI);
        assert_eq!(wrap_pi(0.25), 0.25);
    }

    #[test]
    fn angle_error_takes_the_short_way() {
        // from 179° to -179° is +2°, not -358°
        let e = angle_error((-179.0f64).to_radians(), 179.0f64.to_radians());
        assert!((e - 2.0f64.to_radians()).abs() < 1e-12, "{e}");
        let e = angle_error(179.0f64.to_radians(), (-179.0f64).to_radians());
        assert!((e + 2.0f64.to_radians()).abs() < 1e-12, "{e}");
    }

    #[test]
    fn channel_sets() {
        assert_eq!(Channel::ALL.len(), Channel::COUNT);
        for (i, c) in Channel::ALL.iter().enumerate() {
            assert_eq!(c.index(), i);
            assert_eq!(Channel::from_name(c.name()), Some(*c));
            assert_eq!(c.is_yaw(), Channel::YAW.contains(c));
            assert_eq!(!c.is_yaw(), Channel::PAIR.contains(c));
        }
        let s = Signals::zeros(4, 0.004, 0.0);
        assert!(!s.has_yaw() && s.has(Channel::RollCmd) && !s.has(Channel::Yaw));
        assert!(Signals::zeros_with_yaw(4, 0.004, 0.0).has_yaw());
    }
}
