//! The canonical signal set of METHOD §1: the twelve channels every log format is mapped to, the
//! irregular per-channel time series a log reader produces ([`RawSignals`]), and the uniform-grid
//! record the tuner works on ([`Signals`]).
//!
//! Data flows one way: `log` readers fill a [`RawSignals`], [`resample::to_grid`] turns it into a
//! [`Signals`] on one uniform grid, and everything downstream (windows, VRFT, evaluation) reads
//! only [`Signals`].

pub mod csv;
pub mod flight;
pub mod resample;
pub mod spectrum;
pub mod timebase;

use crate::units::Seconds;

/// One of the twelve canonical channels (METHOD §1), in CSV column order after `time_s`.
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
    /// All channels, in canonical CSV order.
    pub const ALL: [Channel; 12] = [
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

    /// Position of the channel in [`Channel::ALL`].
    pub fn index(self) -> usize {
        self as usize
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
        }
    }

    /// The channel with the given CSV column name.
    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.name() == name)
    }

    /// SI unit of the channel, for tables and docs.
    pub fn unit(self) -> &'static str {
        match self {
            Channel::Roll | Channel::Pitch | Channel::RollSp | Channel::PitchSp => "rad",
            Channel::RollRate | Channel::PitchRate | Channel::RollRateSp | Channel::PitchRateSp => {
                "rad/s"
            }
            _ => "normalised moment",
        }
    }

    /// Linear for measurements, hold for commands and set-points.
    pub fn interpolation(self) -> Interpolation {
        match self {
            Channel::Roll | Channel::Pitch | Channel::RollRate | Channel::PitchRate => {
                Interpolation::Linear
            }
            _ => Interpolation::Hold,
        }
    }

    /// The axis the channel belongs to.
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

/// One channel sampled at irregular instants, as a log reader produces it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Sample instants, vehicle clock, seconds, non-decreasing.
    pub t: Vec<Seconds>,
    /// Values in the channel's SI unit.
    pub y: Vec<f64>,
}

impl Series {
    /// Appends one sample.
    pub fn push(&mut self, t: Seconds, y: f64) {
        self.t.push(t);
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
        if self.t.len() < 2 {
            return None;
        }
        timebase::middle(self.t.windows(2).map(|w| w[1] - w[0]))
    }
}

/// The canonical channels as a log reader found them: each channel its own irregular series, or
/// absent. `to_grid` puts them on one uniform grid.
#[derive(Clone, Debug, Default)]
pub struct RawSignals {
    /// Indexed by [`Channel::index`].
    pub series: [Option<Series>; 12],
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
    /// Channel data, indexed by [`Channel::index`], each `time_s.len()` long.
    pub data: [Vec<f64>; 12],
    /// Where the vehicle flew (METHOD §15): windows use only those samples.
    pub flight: flight::FlightState,
}

impl Signals {
    /// An all-zero record of `n` samples at `ts`, starting at `t0`.
    pub fn zeros(n: usize, ts: Seconds, t0: Seconds) -> Signals {
        Signals {
            ts,
            time_s: (0..n).map(|k| t0 + k as f64 * ts).collect(),
            data: std::array::from_fn(|_| vec![0.0; n]),
            flight: flight::FlightState::default(),
        }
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
