//! The ArduPilot message → canonical channel mapping (METHOD §1), with the unit conversion to SI,
//! the SystemID spans (markers) and ArduPilot's controller parameters. The DataFlash reader
//! decodes each record and hands the mapper the message kind, the time and the field values in
//! the log's own units (after FMTU/MULT scaling); the mapper converts and keeps only what vrft
//! needs.
//!
//! | message | fields (log unit) | channels (SI) |
//! |---|---|---|
//! | `ATT` or `ANG` (the denser) | `Roll`, `Pitch`, `DesRoll`, `DesPitch` (deg) | roll, pitch, roll_sp, pitch_sp (rad) |
//! | `ATT` or `ANG` | `Yaw`, `DesYaw` (deg heading, 0-360) | yaw, yaw_sp (rad, wrapped to (−π, π]) |
//! | `RATE` | `R`, `P`, `Y`, `RDes`, `PDes`, `YDes` (deg/s) | roll_rate, pitch_rate, yaw_rate, roll_rate_sp, pitch_rate_sp, yaw_rate_sp (rad/s) |
//! | `RATE` | `ROut`, `POut`, `YOut` (normalised, excitation included) | roll_cmd, pitch_cmd, yaw_cmd |
//! | `SIDD` | `Targ` (normalised, SID_AXIS 10/11/12 only) | roll_exc, pitch_exc or yaw_exc |
//! | `SIDS` | `Ax`, `Mag`, `FSt`, `FSp`, `TFin`, `TC`, `TR`, `TFout` | which axis a run excites |
//! | `MODE` | `Mode` (25 = SystemID on Copter) | SystemID spans → markers |
//! | `PIDR`, `PIDP`, `PIDY` | `Tar`, `Act` (rad/s), `P+I+D+FF+DFF` | rates and commands when `RATE` is absent |
//!
//! Only a SystemID run on SID_AXIS 10 (mixer roll), 11 (mixer pitch) or 12 (mixer yaw) adds its
//! chirp to the moment command as the paper's experiment does; runs on other axes are reported
//! as not usable, with the reason, and give no excitation. Yaw runs give `yaw_exc` and their
//! spans in [`Mapped::yaw_markers`].

use std::collections::BTreeMap;

use super::Marker;
use crate::signals::flight::{FlightState, StateTrack, VehicleClass};
use crate::signals::{Axis, Channel, RawSignals, Samples, Series, Stamps};
use crate::vrft::controller::{Gains, Mat2};

/// The Copter flight-mode number of SystemID.
pub const MODE_SYSTEMID: u8 = 25;
/// SID_AXIS of the mixer roll excitation (the chirp is added to the roll moment).
pub const SID_AXIS_MIX_ROLL: u8 = 10;
/// SID_AXIS of the mixer pitch excitation.
pub const SID_AXIS_MIX_PITCH: u8 = 11;
/// SID_AXIS of the mixer yaw excitation.
pub const SID_AXIS_MIX_YAW: u8 = 12;

/// The ArduPilot messages the mapper reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Message {
    /// `ATT`: AHRS attitude and the attitude controller's targets.
    Att,
    /// `ANG`: the attitude controller's view of the attitude (4.6+, loop rate).
    Ang,
    /// `RATE`: rate targets, measured rates and the moment outputs.
    Rate,
    /// `SIDD`: SystemID data (the injected waveform).
    Sidd,
    /// `SIDS`: SystemID settings, logged when a run starts.
    Sids,
    /// `MODE`: flight-mode changes.
    Mode,
    /// `PIDR`: roll rate PID state.
    PidRoll,
    /// `PIDP`: pitch rate PID state.
    PidPitch,
    /// `PIDY`: yaw rate PID state.
    PidYaw,
    /// `EV`: events (armed, disarmed, landed, not landed).
    Ev,
    /// `ARM`: arming-state changes (4.0+).
    Arm,
}

/// ArduPilot's `LogEvent` ids that tell the flight state (AP_Logger).
mod event {
    pub const ARMED: u8 = 10;
    pub const DISARMED: u8 = 11;
    pub const AUTO_ARMED: u8 = 15;
    pub const LAND_COMPLETE: u8 = 18;
    pub const NOT_LANDED: u8 = 28;
}

impl Message {
    /// The kind of a message name, None for messages the mapper ignores.
    pub fn from_name(name: &str) -> Option<Message> {
        Some(match name {
            "ATT" => Message::Att,
            "ANG" => Message::Ang,
            "RATE" => Message::Rate,
            "SIDD" => Message::Sidd,
            "SIDS" => Message::Sids,
            "MODE" => Message::Mode,
            "PIDR" => Message::PidRoll,
            "PIDP" => Message::PidPitch,
            "PIDY" => Message::PidYaw,
            "EV" => Message::Ev,
            "ARM" => Message::Arm,
            _ => return None,
        })
    }

    /// The fields the mapper reads, in the order [`ArdupilotMapper::push`] takes them.
    pub fn fields(self) -> &'static [&'static str] {
        match self {
            Message::Att | Message::Ang => {
                &["Roll", "Pitch", "DesRoll", "DesPitch", "Yaw", "DesYaw"]
            }
            Message::Rate => &[
                "R", "P", "RDes", "PDes", "ROut", "POut", "Y", "YDes", "YOut",
            ],
            Message::Sidd => &["Time", "Targ"],
            Message::Sids => &["Ax", "Mag", "FSt", "FSp", "TFin", "TC", "TR", "TFout"],
            Message::Mode => &["Mode"],
            Message::PidRoll | Message::PidPitch | Message::PidYaw => {
                &["Tar", "Act", "P", "I", "D", "FF", "DFF"]
            }
            Message::Ev => &["Id"],
            Message::Arm => &["ArmState"],
        }
    }

    /// The name field `i` of [`Message::fields`] had in ArduCopter 3.3-3.6 logs (`RATE`
    /// `Rll`, `RllDes`, `RllOut`…; `PIDR`/`PIDP` `Des`), where it differs; a reader tries it
    /// when the modern name is absent.
    pub fn older_name(self, i: usize) -> Option<&'static str> {
        match self {
            Message::Rate => [
                "Rll", "Pit", "RllDes", "PitDes", "RllOut", "PitOut", "Yaw", "YawDes", "YawOut",
            ]
            .get(i)
            .copied(),
            Message::PidRoll | Message::PidPitch | Message::PidYaw if i == 0 => Some("Des"),
            _ => None,
        }
    }
}

impl Message {
    /// The unit the mapping takes field `i` of [`Message::fields`] in, where the log labels it
    /// (FMTU/UNIT); None for unitless or unlabelled fields.
    pub fn unit(self, i: usize) -> Option<&'static str> {
        match self {
            Message::Att | Message::Ang if i < 4 => Some("deg"),
            Message::Att | Message::Ang if i < 6 => Some("degheading"),
            Message::Rate if i < 4 || i == 6 || i == 7 => Some("deg/s"),
            Message::Sidd if i == 0 => Some("s"),
            _ => None,
        }
    }
}

/// What SID_AXIS value `ax` excites, in words.
pub fn sid_axis_name(ax: u8) -> &'static str {
    match ax {
        0 => "none",
        1 => "input roll angle",
        2 => "input pitch angle",
        3 => "input yaw angle",
        4 => "recovery roll angle",
        5 => "recovery pitch angle",
        6 => "recovery yaw angle",
        7 => "rate roll",
        8 => "rate pitch",
        9 => "rate yaw",
        10 => "mixer roll",
        11 => "mixer pitch",
        12 => "mixer yaw",
        13 => "mixer throttle",
        14 => "disturbance lateral position",
        15 => "disturbance longitudinal position",
        16 => "disturbance lateral velocity",
        17 => "disturbance longitudinal velocity",
        18 => "input lateral velocity",
        19 => "input longitudinal velocity",
        20 => "fixed-wing input roll angle",
        21 => "fixed-wing input pitch angle",
        22 => "fixed-wing mixer roll",
        23 => "fixed-wing mixer pitch",
        _ => "unknown",
    }
}

/// Why a SystemID run on `ax` gives no moment excitation for this method.
fn why_not_usable(ax: u8) -> &'static str {
    match ax {
        1..=6 => "the chirp is added to the attitude target, so it reaches the moment only through the controllers being tuned",
        7..=9 => "the chirp is added to the rate target, so the moment command carries it only through the rate controller being tuned",
        13 => "the chirp excites thrust, which this attitude method does not tune",
        14..=19 => "the chirp disturbs the position/velocity loops, far from the attitude loops",
        20..=23 => "this is a fixed-wing axis",
        _ => "it is not a moment excitation",
    }
}

/// The SystemID settings one SIDS record carries.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SystemIdSettings {
    /// SID_AXIS.
    pub axis: Option<u8>,
    /// SID_MAGNITUDE, in the axis's unit (normalised moment for 10/11).
    pub magnitude: Option<f64>,
    /// SID_F_START_HZ, Hz.
    pub f_start_hz: Option<f64>,
    /// SID_F_STOP_HZ, Hz.
    pub f_stop_hz: Option<f64>,
    /// SID_T_FADE_IN, s.
    pub t_fade_in: Option<f64>,
    /// SID_T_REC (chirp duration), s.
    pub t_record: Option<f64>,
    /// SID_T_FADE_OUT, s.
    pub t_fade_out: Option<f64>,
}

#[derive(Debug, Default)]
struct Run {
    settings: Option<SystemIdSettings>,
    mode_start: Option<f64>,
    mode_end: Option<f64>,
    last_time: f64,
    samples: Samples<1>,
}

/// Collects ArduPilot messages into canonical series, markers and notes.
#[derive(Debug, Default)]
pub struct ArdupilotMapper {
    att: Columns<6>,
    ang: Columns<6>,
    rate: Columns<9>,
    pid: [[Series; 3]; 3],
    rate_seen: bool,
    current: Option<Run>,
    runs: Vec<Run>,
    last_settings: Option<SystemIdSettings>,
    in_systemid: bool,
    not_copter: Option<String>,
    /// The vehicle class and the banner that told it.
    vehicle: Option<(VehicleClass, String)>,
    /// Armed, from `ARM` and the `EV` arming events.
    armed: StateTrack,
    /// Airborne, from the `EV` landing events (on the ground at arming and disarming).
    airborne: StateTrack,
    /// `SIDD` samples still expected ([`ArdupilotMapper::reserve`]): a run makes room for them
    /// at its first sample, so that it grows once.
    sidd_left: usize,
}

/// What the mapper found.
#[derive(Debug, Default)]
pub struct Mapped {
    /// Canonical series in SI units.
    pub raw: RawSignals,
    /// One marker per usable SystemID run (SID_AXIS 10 or 11).
    pub markers: Vec<Marker>,
    /// One marker (axis None) per usable yaw SystemID run (SID_AXIS 12).
    pub yaw_markers: Vec<Marker>,
    /// Which source fed which channel, and the SystemID runs that are not usable (with why).
    pub notes: Vec<String>,
    /// The message and the index in its [`Message::fields`] each channel came from, indexed by
    /// [`Channel::index`] (a reader turns it into the field name the log used).
    pub sources: [Option<(Message, usize)>; Channel::COUNT],
}

/// Degrees to radians.
const DEG: f64 = std::f64::consts::PI / 180.0;

/// The samples of one message with one time vector: `y[k]` holds field k of every record, NaN
/// where the record gave none or a non-finite one (a finite value times a finite scale is never
/// NaN), so a record costs one time and N values; [`Columns::into_series`] makes the series.
/// The second field, where known, has bit k set when column k holds a NaN (None: look).
#[derive(Debug, Default)]
struct Columns<const N: usize>(Samples<N>, Option<u32>);

impl<const N: usize> Columns<N> {
    fn reserve(&mut self, n: usize) {
        let Samples { t, y } = &mut self.0;
        let _ = t.try_reserve_exact(n.saturating_sub(t.len()));
        for y in y {
            let _ = y.try_reserve_exact(n.saturating_sub(y.len()));
        }
    }

    /// One record at `t` of `msg`, its fields given by `f` ([`column_row`]).
    #[inline]
    fn push(&mut self, msg: Message, t: f64, f: impl Fn(usize) -> Option<f64>) {
        self.0.push(t, column_row(msg, f));
    }

    /// One series per field, the records without a value left out.
    fn into_series(self) -> [Series; N] {
        let Columns(Samples { t, y }, known) = self;
        let t = Stamps::from(t);
        let mut out: [Series; N] = std::array::from_fn(|_| Series::default());
        for (k, (s, y)) in out.iter_mut().zip(y).enumerate() {
            // one pass without an exit, which the compiler turns into vector instructions
            let gaps = match known {
                Some(mask) => (mask >> k) & 1 == 1,
                None => y
                    .chunks(1024)
                    .any(|c| c.iter().fold(false, |a, v| a | v.is_nan())),
            };
            *s = if gaps {
                let (t, y): (Vec<f64>, _) = t.iter().zip(&y).filter(|(_, v)| !v.is_nan()).unzip();
                Series { t: t.into(), y }
            } else {
                Series { t: t.clone(), y }
            };
        }
        out
    }
}

/// The values of one `ATT`/`ANG` (`N` = 6) or `RATE` (`N` = 9) record as its columns hold
/// them: field k of [`Message::fields`] is `f(k)` in SI units (degrees to radians, the outputs
/// as they are) where it is finite, NaN otherwise.
#[inline(always)]
pub(crate) fn column_row<const N: usize>(
    msg: Message,
    f: impl Fn(usize) -> Option<f64>,
) -> [f64; N] {
    column_row_gaps(msg, f).0
}

/// [`column_row`], with the mask of the fields that are NaN (bit k: field k).
#[inline(always)]
pub(crate) fn column_row_gaps<const N: usize>(
    msg: Message,
    f: impl Fn(usize) -> Option<f64>,
) -> ([f64; N], u32) {
    let (mut row, mut gaps) = ([f64::NAN; N], 0u32);
    for (k, r) in row.iter_mut().enumerate() {
        match f(k) {
            Some(v) if v.is_finite() => *r = v * column_scale(msg, k),
            _ => gaps |= 1 << k,
        }
    }
    (row, gaps)
}

/// The factor field k of an `ATT`/`ANG`/`RATE` record takes in [`column_row`]: degrees to
/// radians, except `RATE`'s outputs (`ROut`, `POut`, `YOut`), which are normalised.
#[inline(always)]
pub(crate) fn column_scale(msg: Message, k: usize) -> f64 {
    if msg == Message::Rate && !(k < 4 || k == 6 || k == 7) {
        1.0
    } else {
        DEG
    }
}

/// The samples of the messages kept in columns (`ATT`, `ANG`, `RATE`), each row as
/// [`column_row`] gives it.
#[derive(Debug, Default)]
pub(crate) struct MessageColumns {
    att: Columns<6>,
    ang: Columns<6>,
    rate: Columns<9>,
}

impl MessageColumns {
    /// The columns of `ATT`, `ANG` and `RATE` samples made elsewhere (rows of [`column_row`]),
    /// each with the mask of its columns that hold a NaN (bit k: field k).
    pub(crate) fn new(
        (att, att_gaps): (Samples<6>, u32),
        (ang, ang_gaps): (Samples<6>, u32),
        (rate, rate_gaps): (Samples<9>, u32),
    ) -> MessageColumns {
        MessageColumns {
            att: Columns(att, Some(att_gaps)),
            ang: Columns(ang, Some(ang_gaps)),
            rate: Columns(rate, Some(rate_gaps)),
        }
    }
}

fn push_some(s: &mut Series, t: f64, v: Option<f64>, scale: f64) {
    if let Some(v) = v {
        if v.is_finite() {
            s.push(t, v * scale);
        }
    }
}

fn axis_of(ax: u8) -> Option<Axis> {
    match ax {
        SID_AXIS_MIX_ROLL => Some(Axis::Roll),
        SID_AXIS_MIX_PITCH => Some(Axis::Pitch),
        _ => None,
    }
}

fn as_u8(v: Option<f64>) -> Option<u8> {
    v.filter(|x| x.is_finite() && *x >= 0.0 && *x <= 255.0)
        .map(|x| x as u8)
}

impl ArdupilotMapper {
    /// A mapper with nothing collected.
    pub fn new() -> ArdupilotMapper {
        ArdupilotMapper::default()
    }

    /// Takes the firmware banner (a `MSG` text or `VER` string). On a vehicle other than Copter
    /// mode 25 is not SystemID.
    pub fn note_firmware(&mut self, text: &str) {
        let t = text.trim_start();
        let class = if t.starts_with("ArduCopter") || t.starts_with("APM:Copter") {
            Some(VehicleClass::Multicopter)
        } else if t.starts_with("Frame: HELI") {
            Some(VehicleClass::Helicopter)
        } else if t.starts_with("ArduPlane") || t.starts_with("APM:Plane") {
            Some(VehicleClass::Plane)
        } else if t.starts_with("ArduRover") || t.starts_with("APM:Rover") || t.starts_with("Rover")
        {
            Some(VehicleClass::Rover)
        } else if t.starts_with("ArduSub") {
            Some(VehicleClass::Sub)
        } else if t.starts_with("AntennaTracker") || t.starts_with("Blimp") {
            Some(VehicleClass::Other)
        } else {
            None
        };
        if let Some(c) = class {
            // a helicopter frame line refines the Copter banner; the first banner wins otherwise
            if self.vehicle.is_none() || c == VehicleClass::Helicopter {
                let banner: String = t.chars().take(40).collect();
                self.vehicle = Some((c, format!("MSG `{banner}`")));
            }
        }
        for other in [
            "ArduPlane",
            "ArduRover",
            "Rover",
            "ArduSub",
            "AntennaTracker",
            "Blimp",
        ] {
            if t.starts_with(other) {
                self.not_copter = Some(other.to_string());
            }
        }
    }

    /// Makes room for `n` records of `msg` in the series it feeds, so that they grow once. A
    /// reservation the allocator refuses is skipped (the series then grow as they fill).
    pub fn reserve(&mut self, msg: Message, n: usize) {
        let series: &mut [Series] = match msg {
            Message::Att => return self.att.reserve(n),
            Message::Ang => return self.ang.reserve(n),
            Message::Rate => return self.rate.reserve(n),
            Message::PidRoll => &mut self.pid[0],
            Message::PidPitch => &mut self.pid[1],
            Message::PidYaw => &mut self.pid[2],
            Message::Sidd => {
                self.sidd_left = n;
                return;
            }
            _ => &mut [],
        };
        for s in series {
            let t = s.t.make_mut();
            let _ = t.try_reserve_exact(n.saturating_sub(t.len()));
            let _ = s.y.try_reserve_exact(n.saturating_sub(s.y.len()));
        }
    }

    /// False for messages the mapper would drop unread (PIDR/PIDP once RATE has been seen), so
    /// that a reader can skip decoding them.
    pub fn wants(&self, msg: Message) -> bool {
        ArdupilotMapper::takes(self.rate_seen, msg)
    }

    /// [`ArdupilotMapper::wants`] for a reader that hands the mapper its records elsewhere (on
    /// another thread) and keeps `rate_seen` itself: true until a `RATE` record has been pushed,
    /// then false for PIDR/PIDP/PIDY.
    pub fn takes(rate_seen: bool, msg: Message) -> bool {
        !(rate_seen && matches!(msg, Message::PidRoll | Message::PidPitch | Message::PidYaw))
    }

    /// True once a `RATE` record has been pushed (or [`ArdupilotMapper::saw_rate`] called).
    pub fn rate_seen(&self) -> bool {
        self.rate_seen
    }

    /// What the first `RATE` record does besides its samples: from here on the PIDR/PIDP/PIDY
    /// series are dropped. A reader that reads the later part of a log on another thread calls
    /// it where that part's first `RATE` record falls.
    pub fn saw_rate(&mut self) {
        if !self.rate_seen {
            self.rate_seen = true;
            self.pid = Default::default();
        }
    }

    /// Puts in the `ATT`, `ANG` and `RATE` samples a reader collected itself, in place of the
    /// mapper's own (a reader that writes them straight into their final columns, from two
    /// threads; no other message touches them).
    pub(crate) fn put_columns(&mut self, c: MessageColumns) {
        self.att = c.att;
        self.ang = c.ang;
        self.rate = c.rate;
    }

    /// Takes one message: `t_s` its TimeUS in seconds, `v` the values of
    /// [`Message::fields`] in that order (None where the log lacks the field), in the log's
    /// units after FMTU/MULT scaling.
    pub fn push(&mut self, msg: Message, t_s: f64, v: &[Option<f64>]) {
        self.push_with(msg, t_s, |i| v.get(i).copied().flatten());
    }

    /// [`ArdupilotMapper::push`] with the values given by `f` (field `i` of
    /// [`Message::fields`]), so that a reader can decode each field as the mapper asks for it.
    #[inline]
    pub fn push_with(&mut self, msg: Message, t_s: f64, f: impl Fn(usize) -> Option<f64>) {
        match msg {
            Message::Att | Message::Ang => {
                let dst = if msg == Message::Att {
                    &mut self.att
                } else {
                    &mut self.ang
                };
                dst.push(msg, t_s, f);
            }
            Message::Rate => self.rate(t_s, f),
            Message::PidRoll => self.pid(0, t_s, f),
            Message::PidPitch => self.pid(1, t_s, f),
            Message::PidYaw => self.pid(2, t_s, f),
            Message::Sids => self.sids(t_s, f),
            Message::Mode => {
                if let Some(m) = as_u8(f(0)) {
                    self.mode(t_s, m);
                }
            }
            Message::Ev => self.event(t_s, as_u8(f(0))),
            Message::Arm => {
                if let Some(a) = f(0) {
                    self.armed.push(t_s, a != 0.0);
                    self.airborne.push(t_s, false);
                }
            }
            Message::Sidd => {
                if let (Some(time), Some(targ)) = (f(0), f(1)) {
                    self.sidd(t_s, time, targ);
                }
            }
        }
    }

    /// A `RATE` record: the rates, their targets and the outputs; from the first one on the
    /// PIDR/PIDP/PIDY series are dropped.
    #[inline]
    fn rate(&mut self, t_s: f64, f: impl Fn(usize) -> Option<f64>) {
        self.saw_rate();
        (self.rate).push(Message::Rate, t_s, f);
    }

    /// A `PIDR`/`PIDP`/`PIDY` record of axis `a` (0 roll, 1 pitch, 2 yaw), unless `RATE` is in
    /// the log: Act, Tar, and the P+I+D+FF+DFF sum.
    fn pid(&mut self, a: usize, t_s: f64, f: impl Fn(usize) -> Option<f64>) {
        if self.rate_seen {
            return;
        }
        let (Some(tar), Some(act)) = (f(0), f(1)) else {
            return;
        };
        let out: f64 = (2..7).filter_map(&f).sum();
        let dst = &mut self.pid[a];
        push_some(&mut dst[0], t_s, Some(act), 1.0);
        push_some(&mut dst[1], t_s, Some(tar), 1.0);
        push_some(&mut dst[2], t_s, Some(out), 1.0);
    }

    /// A `SIDS` record: the SystemID settings, for the run open (before its first sample) or
    /// a new one.
    fn sids(&mut self, t_s: f64, f: impl Fn(usize) -> Option<f64>) {
        let s = SystemIdSettings {
            axis: as_u8(f(0)),
            magnitude: f(1),
            f_start_hz: f(2),
            f_stop_hz: f(3),
            t_fade_in: f(4),
            t_record: f(6),
            t_fade_out: f(7),
        };
        self.last_settings = Some(s);
        let mode_start = if self.in_systemid { Some(t_s) } else { None };
        match self.current.take() {
            Some(mut run) if run.samples.is_empty() => {
                run.settings = Some(s);
                self.current = Some(run);
            }
            other => {
                self.close(other);
                self.current = Some(Run {
                    settings: Some(s),
                    mode_start,
                    ..Run::default()
                });
            }
        }
    }

    /// A `MODE` record (mode number `m`): entering SystemID opens a run, leaving it closes one.
    fn mode(&mut self, t_s: f64, m: u8) {
        let sysid = m == MODE_SYSTEMID && self.not_copter.is_none();
        if sysid {
            match self.current.as_mut() {
                Some(run) if run.samples.is_empty() && run.mode_start.is_none() => {
                    run.mode_start = Some(t_s);
                }
                _ => {
                    let prev = self.current.take();
                    self.close(prev);
                    self.current = Some(Run {
                        settings: self.last_settings,
                        mode_start: Some(t_s),
                        ..Run::default()
                    });
                }
            }
        } else if let Some(mut run) = self.current.take() {
            run.mode_end = Some(t_s);
            self.close(Some(run));
        }
        self.in_systemid = sysid;
    }

    /// A `SIDD` sample at `t_s` (`time` the chirp's own clock, `targ` its target; a
    /// non-finite one is left out): a clock that runs back starts a new run. The same as
    /// [`ArdupilotMapper::push`] of a `SIDD` record with both fields.
    pub(crate) fn sidd(&mut self, t_s: f64, time: f64, targ: f64) {
        if !(targ.is_finite() && time.is_finite()) {
            return;
        }
        let restart =
            matches!(&self.current, Some(r) if !r.samples.is_empty() && time + 1e-6 < r.last_time);
        if restart || self.current.is_none() {
            let prev = self.current.take();
            self.close(prev);
            self.current = Some(Run {
                settings: self.last_settings,
                ..Run::default()
            });
        }
        if let Some(run) = self.current.as_mut() {
            if run.samples.is_empty() && self.sidd_left > 0 {
                // room for the samples still expected, the zero after the run and the zero
                // before the first (a refusal only means the run grows)
                let n = self.sidd_left.saturating_add(2);
                let Samples { t, y: [y] } = &mut run.samples;
                let _ = t.try_reserve_exact(n).and_then(|()| y.try_reserve_exact(n));
            }
            self.sidd_left = self.sidd_left.saturating_sub(1);
            run.samples.push(t_s, [targ]);
            run.last_time = time;
        }
    }

    /// `SIDD` samples at `t` with targets `targ`, each of which [`ArdupilotMapper::sidd`] would
    /// add to the open run (finite, the chirp's clock not running back from the sample before,
    /// the first right after that run's last sample), the last one's clock `last_time`.
    pub(crate) fn more_sidd(&mut self, t: &[f64], targ: &[f64], last_time: f64) {
        if let Some(run) = self.current.as_mut() {
            let Samples { t: rt, y: [ry] } = &mut run.samples;
            rt.extend_from_slice(t);
            ry.extend_from_slice(targ);
            run.last_time = last_time;
            self.sidd_left = self.sidd_left.saturating_sub(t.len());
        }
    }

    fn event(&mut self, t_s: f64, id: Option<u8>) {
        // an event is a change: before the first one the state was the opposite (disarmed
        // before ARMED, on the ground before NOT_LANDED)
        if matches!(id, Some(event::ARMED | event::AUTO_ARMED)) && self.armed.is_empty() {
            self.armed.push(t_s, false);
        }
        if id == Some(event::NOT_LANDED) && self.airborne.is_empty() {
            self.airborne.push(t_s, false);
        }
        match id {
            Some(event::ARMED | event::AUTO_ARMED) => {
                self.armed.push(t_s, true);
                self.airborne.push(t_s, false);
            }
            Some(event::DISARMED) => {
                self.armed.push(t_s, false);
                self.airborne.push(t_s, false);
            }
            Some(event::LAND_COMPLETE) => self.airborne.push(t_s, false),
            Some(event::NOT_LANDED) => self.airborne.push(t_s, true),
            _ => {}
        }
    }

    /// Flight state (METHOD §15) from the banner, `ARM` and `EV`.
    fn flight_state(&self) -> FlightState {
        let mut f = FlightState {
            armed: self.armed.spans(),
            airborne: self.airborne.spans(),
            ..FlightState::default()
        };
        if let Some((c, src)) = &self.vehicle {
            f.vehicle = *c;
            f.vehicle_source = Some(src.clone());
        }
        if f.armed.is_some() {
            f.sources.push("ARM / EV arming events".into());
        }
        if self.airborne.has(true) {
            f.sources
                .push("EV landing events (NOT_LANDED, LAND_COMPLETE)".into());
        } else {
            // only arming events: the log does not say when the vehicle left the ground
            f.airborne = None;
        }
        f
    }

    fn close(&mut self, run: Option<Run>) {
        if let Some(run) = run {
            if !run.samples.is_empty() || run.mode_start.is_some() {
                self.runs.push(run);
            }
        }
    }

    /// The canonical series, the SystemID markers and the notes.
    pub fn finish(mut self) -> Mapped {
        let cur = self.current.take();
        self.close(cur);
        let mut out = Mapped::default();
        out.raw.flight = self.flight_state();
        let ArdupilotMapper {
            att,
            ang,
            rate,
            pid,
            runs,
            ..
        } = self;
        attitude(&mut out, att.into_series(), ang.into_series());
        rates(&mut out, rate.into_series(), pid);
        excitation(&mut out, runs);
        out
    }
}

/// Attitude: the denser of ATT and ANG.
fn attitude(out: &mut Mapped, att: [Series; 6], ang: [Series; 6]) {
    // Attitude: the denser of ATT and ANG.
    let (att_src, att_name) = if ang[0].len() > att[0].len() {
        (ang, "ANG")
    } else {
        (att, "ATT")
    };
    if !att_src[0].is_empty() && att_name == "ANG" {
        out.notes.push(format!(
            "attitude taken from ANG ({} samples) rather than ATT",
            att_src[0].len()
        ));
    }
    let att_msg = if att_name == "ANG" {
        Message::Ang
    } else {
        Message::Att
    };
    let [roll, pitch, roll_sp, pitch_sp, mut yaw, mut yaw_sp] = att_src;
    // ArduPilot logs headings in 0-360 degrees; the two headings side by side when long
    let wrap = |h: &mut Series| {
        h.y.iter_mut()
            .for_each(|y| *y = crate::signals::wrap_pi(*y));
    };
    if yaw.len().min(yaw_sp.len()) >= 1 << 16 {
        crate::parallel::join(|| wrap(&mut yaw), || wrap(&mut yaw_sp));
    } else {
        wrap(&mut yaw);
        wrap(&mut yaw_sp);
    }
    // the fields in the order of `Message::fields`: the roll/pitch angles and targets, then
    // the heading and its target
    let chans = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollSp,
        Channel::PitchSp,
        Channel::Yaw,
        Channel::YawSp,
    ];
    let series = [roll, pitch, roll_sp, pitch_sp, yaw, yaw_sp];
    put_series(
        out,
        chans
            .into_iter()
            .zip(series)
            .enumerate()
            .map(|(i, (c, s))| (c, att_msg, i, s)),
    );
}

/// Puts each non-empty series in its channel, with the message and field slot it came from.
fn put_series(
    out: &mut Mapped,
    items: impl IntoIterator<Item = (Channel, Message, usize, Series)>,
) {
    for (c, msg, slot, s) in items {
        if !s.is_empty() {
            out.sources[c.index()] = Some((msg, slot));
            out.raw.series[c.index()] = Some(s);
        }
    }
}

/// Rates and moment commands: RATE, else PIDR/PIDP.
fn rates(out: &mut Mapped, rate: [Series; 9], pid: [[Series; 3]; 3]) {
    // Rates and moment commands: RATE, else PIDR/PIDP.
    if rate[0].is_empty() && rate[4].is_empty() && !pid[0][0].is_empty() {
        out.notes.push(
            "no RATE in the log: rates from PIDR/PIDP Act and Tar, moment commands from P+I+D+FF+DFF (which leave out any SystemID excitation)".into(),
        );
        let [roll, pitch, yaw] = pid;
        let axes = [
            (Message::PidRoll, roll, [4, 6, 8].map(|i| Channel::PAIR[i])),
            (
                Message::PidPitch,
                pitch,
                [5, 7, 9].map(|i| Channel::PAIR[i]),
            ),
            (Message::PidYaw, yaw, [2, 3, 4].map(|i| Channel::YAW[i])),
        ];
        for (msg, [act, tar, sum], [rate, rate_sp, cmd]) in axes {
            // Act, Tar, and the P+I+D+FF+DFF sum (named by its first term)
            put_series(
                out,
                [
                    (rate, msg, 1, act),
                    (rate_sp, msg, 0, tar),
                    (cmd, msg, 2, sum),
                ],
            );
        }
    } else {
        // the fields in the order of `Message::fields`: the roll/pitch rates, targets and
        // outputs, then yaw's
        let chans = [
            Channel::RollRate,
            Channel::PitchRate,
            Channel::RollRateSp,
            Channel::PitchRateSp,
            Channel::RollCmd,
            Channel::PitchCmd,
            Channel::YawRate,
            Channel::YawRateSp,
            Channel::YawCmd,
        ];
        put_series(
            out,
            chans
                .into_iter()
                .zip(rate)
                .enumerate()
                .map(|(i, (c, s))| (c, Message::Rate, i, s)),
        );
    }
}

/// SystemID runs → excitation and markers: each usable run (SID_AXIS 10, 11 or 12) is a marker and
/// its SIDD samples the axis's excitation, zero outside the runs; the others are noted.
fn excitation(out: &mut Mapped, runs: Vec<Run>) {
    // SystemID runs → excitation and markers.
    let Mapped {
        raw,
        markers,
        yaw_markers,
        notes,
        ..
    } = out;
    let cmd_t: &[f64] = raw
        .get(Channel::RollCmd)
        .or(raw.get(Channel::PitchCmd))
        .map_or(&[], |s| &s.t);
    // roll, pitch, yaw
    let mut exc: [Series; 3] = Default::default();
    let mut usable = 0usize;
    for run in runs {
        let ax = run.settings.and_then(|s| s.axis);
        let (start, end) = match (run.samples.t.first(), run.samples.t.last()) {
            (Some(&a), Some(&b)) => (a, b),
            _ => match run.mode_start {
                Some(a) => (a, run.mode_end.unwrap_or(a)),
                None => continue,
            },
        };
        let span = format!("{start:.3}–{end:.3} s");
        let Some(ax) = ax else {
            notes.push(format!(
                "SystemID run {span}: no SIDS record says which axis it excites, so it is not used as an excitation window"
            ));
            continue;
        };
        let slot = match (axis_of(ax), ax) {
            (Some(axis), _) => Some((axis.index(), Some(axis))),
            (None, SID_AXIS_MIX_YAW) => Some((2, None)),
            _ => None,
        };
        let Some((slot, axis)) = slot else {
            notes.push(format!(
                "SystemID run {span} on SID_AXIS {ax} ({}) is not usable for this method: {}; use SID_AXIS 10 (mixer roll), 11 (mixer pitch) or 12 (mixer yaw), which add the chirp to the moment command",
                sid_axis_name(ax),
                why_not_usable(ax)
            ));
            continue;
        };
        usable += 1;
        let marker = Marker {
            axis,
            start_s: start,
            end_s: end,
            source: format!("SIDS axis {ax} ({}), MODE 25, SIDD", sid_axis_name(ax)),
        };
        if axis.is_some() {
            markers.push(marker);
        } else {
            yaw_markers.push(marker);
        }
        if run.samples.is_empty() {
            notes.push(format!(
                "SystemID run {span} on SID_AXIS {ax} has no SIDD records: the excitation signal is missing (use the command as instrument)"
            ));
            continue;
        }
        let dst = &mut exc[slot];
        let first = run.samples.t.first().copied().unwrap_or(start);
        if dst.t.last().is_some_and(|&l| l >= first) {
            notes.push(format!(
                "SystemID run {span} overlaps the previous {} run; its samples are skipped",
                axis.map_or("yaw", Axis::name)
            ));
            continue;
        }
        if dst.is_empty() {
            let [s] = run.samples.into_series();
            *dst = s;
        } else {
            let [y] = &run.samples.y;
            dst.t.make_mut().extend_from_slice(&run.samples.t);
            dst.y.extend_from_slice(y);
        }
        // The chirp ends with the run: zero from the mode change, or from the first command
        // sample after the last SIDD.
        let next_cmd = cmd_t.get(cmd_t.partition_point(|&x| x <= end)).copied();
        let zero_at = run.mode_end.filter(|&m| m > end).or(next_cmd);
        if let Some(z) = zero_at {
            dst.push(z, 0.0);
        }
    }
    let t0 = cmd_t.first().copied();
    if usable > 0 {
        let chans = [Channel::RollExc, Channel::PitchExc, Channel::YawExc];
        for (c, s) in chans.into_iter().zip(exc) {
            // a yaw excitation only when a yaw run gave samples; roll/pitch only when one of
            // theirs was usable
            if (c.is_yaw() && s.is_empty()) || (!c.is_yaw() && markers.is_empty()) {
                continue;
            }
            let lead = match (t0, s.t.first()) {
                (Some(t0), Some(&f)) if t0 < f => Some(t0),
                (Some(t0), None) => Some(t0),
                _ => None,
            };
            let mut series = s;
            if let Some(t0) = lead {
                // in place: the run made room for it
                series.t.make_mut().insert(0, t0);
                series.y.insert(0, 0.0);
            }
            if !series.is_empty() {
                raw.series[c.index()] = Some(series);
            }
        }
    }
}

/// One ArduPilot rate PID (`ATC_RAT_RLL_*` or `ATC_RAT_PIT_*`). Units as ArduPilot uses them:
/// error in rad/s, output a normalised moment, so P is moment per rad/s, I moment per rad, D
/// moment per rad/s² — the same units as the canonical inner gains.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RatePid {
    /// `_P`.
    pub p: Option<f64>,
    /// `_I`.
    pub i: Option<f64>,
    /// `_D`.
    pub d: Option<f64>,
    /// `_FF`, feed-forward on the rate target.
    pub ff: Option<f64>,
    /// `_IMAX`, integrator limit (normalised moment).
    pub imax: Option<f64>,
    /// `_FLTT`, target filter cut-off, Hz.
    pub filt_target_hz: Option<f64>,
    /// `_FLTE` (`_FILT` before 4.0), error filter cut-off, Hz.
    pub filt_error_hz: Option<f64>,
    /// `_FLTD`, derivative filter cut-off, Hz.
    pub filt_d_hz: Option<f64>,
    /// `_SMAX`, slew-rate limit.
    pub slew_max: Option<f64>,
}

impl RatePid {
    fn from_params(p: &BTreeMap<String, f64>, prefix: &str) -> RatePid {
        let g = |s: &str| p.get(&format!("{prefix}_{s}")).copied();
        RatePid {
            p: g("P"),
            i: g("I"),
            d: g("D"),
            ff: g("FF"),
            imax: g("IMAX"),
            filt_target_hz: g("FLTT"),
            filt_error_hz: g("FLTE").or_else(|| g("FILT")),
            filt_d_hz: g("FLTD"),
            slew_max: g("SMAX"),
        }
    }
}

/// ArduPilot's attitude controller parameters, as the log's PARM records give them.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ArdupilotParams {
    /// Roll rate PID (`ATC_RAT_RLL_*`).
    pub rate_roll: RatePid,
    /// Pitch rate PID (`ATC_RAT_PIT_*`).
    pub rate_pitch: RatePid,
    /// `ATC_ANG_RLL_P`, roll angle P, (rad/s) per rad.
    pub angle_roll_p: Option<f64>,
    /// `ATC_ANG_PIT_P`, pitch angle P, (rad/s) per rad.
    pub angle_pitch_p: Option<f64>,
    /// `INS_GYRO_FILTER`, gyro low-pass cut-off, Hz.
    pub gyro_filter_hz: Option<f64>,
    /// `SCHED_LOOP_RATE`, main loop (and rate controller) rate, Hz.
    pub loop_rate_hz: Option<f64>,
}

impl ArdupilotParams {
    /// Picks the controller parameters out of a log's parameters.
    pub fn from_params(p: &BTreeMap<String, f64>) -> ArdupilotParams {
        ArdupilotParams {
            rate_roll: RatePid::from_params(p, "ATC_RAT_RLL"),
            rate_pitch: RatePid::from_params(p, "ATC_RAT_PIT"),
            angle_roll_p: p.get("ATC_ANG_RLL_P").copied(),
            angle_pitch_p: p.get("ATC_ANG_PIT_P").copied(),
            gyro_filter_hz: p.get("INS_GYRO_FILTER").copied(),
            loop_rate_hz: p.get("SCHED_LOOP_RATE").copied(),
        }
    }

    /// True when the log had none of these parameters.
    pub fn is_empty(&self) -> bool {
        self == &ArdupilotParams::default()
    }

    /// The rate-controller period `1 / SCHED_LOOP_RATE`, s.
    pub fn loop_ts(&self) -> Option<f64> {
        self.loop_rate_hz.filter(|r| *r > 0.0).map(|r| 1.0 / r)
    }

    /// The cascade gains the parameters set (diagonal: ArduPilot has no cross-axis terms), None
    /// when any of the eight P/I/D/angle-P parameters is missing.
    pub fn gains(&self) -> Option<Gains> {
        let (r, p) = (&self.rate_roll, &self.rate_pitch);
        Some(Gains::diagonal(
            [self.angle_roll_p?, self.angle_pitch_p?],
            [r.p?, p.p?],
            [r.i?, p.i?],
            [r.d?, p.d?],
        ))
    }

    /// The parameters as (name, value) rows in ArduPilot's names, for showing next to tuned
    /// gains; missing ones are None.
    pub fn rows(&self) -> Vec<(&'static str, Option<f64>)> {
        let (r, p) = (&self.rate_roll, &self.rate_pitch);
        vec![
            ("ATC_ANG_RLL_P", self.angle_roll_p),
            ("ATC_ANG_PIT_P", self.angle_pitch_p),
            ("ATC_RAT_RLL_P", r.p),
            ("ATC_RAT_RLL_I", r.i),
            ("ATC_RAT_RLL_D", r.d),
            ("ATC_RAT_RLL_FF", r.ff),
            ("ATC_RAT_RLL_IMAX", r.imax),
            ("ATC_RAT_RLL_FLTT", r.filt_target_hz),
            ("ATC_RAT_RLL_FLTE", r.filt_error_hz),
            ("ATC_RAT_RLL_FLTD", r.filt_d_hz),
            ("ATC_RAT_RLL_SMAX", r.slew_max),
            ("ATC_RAT_PIT_P", p.p),
            ("ATC_RAT_PIT_I", p.i),
            ("ATC_RAT_PIT_D", p.d),
            ("ATC_RAT_PIT_FF", p.ff),
            ("ATC_RAT_PIT_IMAX", p.imax),
            ("ATC_RAT_PIT_FLTT", p.filt_target_hz),
            ("ATC_RAT_PIT_FLTE", p.filt_error_hz),
            ("ATC_RAT_PIT_FLTD", p.filt_d_hz),
            ("ATC_RAT_PIT_SMAX", p.slew_max),
            ("INS_GYRO_FILTER", self.gyro_filter_hz),
            ("SCHED_LOOP_RATE", self.loop_rate_hz),
        ]
    }

    /// The PARM entries that set these gains on ArduPilot (the diagonal of each matrix; the
    /// cross-axis terms have no ArduPilot parameter), plus `SCHED_LOOP_RATE` from `ts`.
    pub fn params_for(gains: &Gains, ts: f64) -> BTreeMap<String, f64> {
        let d = |m: &Mat2, i: usize| m[(i, i)];
        let mut p = BTreeMap::new();
        for (i, ax) in ["RLL", "PIT"].into_iter().enumerate() {
            p.insert(format!("ATC_ANG_{ax}_P"), d(&gains.outer_p, i));
            p.insert(format!("ATC_RAT_{ax}_P"), d(&gains.inner_p, i));
            p.insert(format!("ATC_RAT_{ax}_I"), d(&gains.inner_i, i));
            p.insert(format!("ATC_RAT_{ax}_D"), d(&gains.inner_d, i));
        }
        if ts > 0.0 && ts.is_finite() {
            p.insert("SCHED_LOOP_RATE".into(), (1.0 / ts).round());
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed_rate(m: &mut ArdupilotMapper, t: f64, rout: f64) {
        m.push(
            Message::Rate,
            t,
            &[
                Some(1.0),
                Some(2.0),
                Some(3.0),
                Some(4.0),
                Some(rout),
                Some(0.0),
            ],
        );
    }

    #[test]
    fn degrees_become_radians_and_outputs_stay_normalised() {
        let mut m = ArdupilotMapper::new();
        m.push(
            Message::Att,
            1.0,
            &[Some(90.0), Some(-45.0), Some(180.0), None],
        );
        feed_rate(&mut m, 1.0, 0.25);
        let out = m.finish();
        let g = |c: Channel| out.raw.get(c).map(|s| s.y[0]);
        assert!((g(Channel::Roll).unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((g(Channel::Pitch).unwrap() + std::f64::consts::FRAC_PI_4).abs() < 1e-15);
        assert!((g(Channel::RollSp).unwrap() - std::f64::consts::PI).abs() < 1e-15);
        assert_eq!(g(Channel::PitchSp), None);
        assert!((g(Channel::RollRate).unwrap() - 1f64.to_radians()).abs() < 1e-15);
        assert_eq!(g(Channel::RollCmd), Some(0.25));
    }

    #[test]
    fn a_mixer_roll_run_gives_roll_excitation_and_a_marker() {
        let mut m = ArdupilotMapper::new();
        m.push(Message::Mode, 0.5, &[Some(2.0)]);
        for k in 0..10 {
            feed_rate(&mut m, 1.0 + 0.1 * f64::from(k), 0.0);
        }
        m.push(Message::Sids, 1.2, &[Some(10.0), Some(0.1)]);
        m.push(Message::Mode, 1.2, &[Some(25.0)]);
        m.push(Message::Sidd, 1.2, &[Some(0.0), Some(0.05)]);
        m.push(Message::Sidd, 1.3, &[Some(0.1), Some(-0.05)]);
        m.push(Message::Mode, 1.45, &[Some(2.0)]);
        let out = m.finish();
        assert_eq!(out.markers.len(), 1);
        assert_eq!(out.markers[0].axis, Some(Axis::Roll));
        assert_eq!((out.markers[0].start_s, out.markers[0].end_s), (1.2, 1.3));
        let e = out.raw.get(Channel::RollExc).unwrap();
        assert_eq!(e.t[..], [1.0, 1.2, 1.3, 1.45]);
        assert_eq!(e.y, vec![0.0, 0.05, -0.05, 0.0]);
        let p = out.raw.get(Channel::PitchExc).unwrap();
        assert_eq!((p.t.to_vec(), p.y.clone()), (vec![1.0], vec![0.0]));
    }

    #[test]
    fn a_rate_axis_run_is_reported_not_used() {
        let mut m = ArdupilotMapper::new();
        feed_rate(&mut m, 1.0, 0.0);
        m.push(Message::Sids, 1.0, &[Some(7.0)]);
        m.push(Message::Mode, 1.0, &[Some(25.0)]);
        m.push(Message::Sidd, 1.1, &[Some(0.0), Some(5.0)]);
        let out = m.finish();
        assert!(out.markers.is_empty());
        assert!(out.raw.get(Channel::RollExc).is_none());
        assert!(out
            .notes
            .iter()
            .any(|n| n.contains("SID_AXIS 7 (rate roll)") && n.contains("rate target")));
    }

    #[test]
    fn pidr_feeds_the_channels_only_without_rate() {
        let pid = |m: &mut ArdupilotMapper, msg, t| {
            // Tar, Act (rad/s), P, I, D, FF, DFF: the command is their sum (0.1+0.2+0.3+0.4+0.5).
            m.push(
                msg,
                t,
                &[
                    Some(0.5),
                    Some(0.25),
                    Some(0.1),
                    Some(0.2),
                    Some(0.3),
                    Some(0.4),
                    Some(0.5),
                ],
            );
        };
        let mut m = ArdupilotMapper::new();
        pid(&mut m, Message::PidRoll, 1.0);
        pid(&mut m, Message::PidPitch, 1.0);
        let out = m.finish();
        assert_eq!(out.raw.get(Channel::RollRateSp).unwrap().y, vec![0.5]);
        assert_eq!(out.raw.get(Channel::PitchRate).unwrap().y, vec![0.25]);
        assert!((out.raw.get(Channel::RollCmd).unwrap().y[0] - 1.5).abs() < 1e-12);
        assert!(out.notes.iter().any(|n| n.contains("no RATE")));

        let mut m = ArdupilotMapper::new();
        pid(&mut m, Message::PidRoll, 1.0);
        feed_rate(&mut m, 1.0, 0.3);
        assert!(!m.wants(Message::PidRoll) && m.wants(Message::Att));
        pid(&mut m, Message::PidRoll, 1.1);
        let out = m.finish();
        assert_eq!(out.raw.get(Channel::RollCmd).unwrap().y, vec![0.3]);
        assert!(out.notes.is_empty(), "{:?}", out.notes);
    }

    #[test]
    fn plane_mode_25_is_not_systemid() {
        let mut m = ArdupilotMapper::new();
        m.note_firmware("ArduPlane V4.5.0");
        m.push(Message::Mode, 1.0, &[Some(25.0)]);
        assert!(m.finish().notes.is_empty());
    }

    #[test]
    fn params_round_trip_through_gains() {
        let g = Gains::baseline();
        let p = ArdupilotParams::params_for(&g, 0.0025);
        let back = ArdupilotParams::from_params(&p);
        assert_eq!(back.gains(), Some(g));
        assert_eq!(back.loop_rate_hz, Some(400.0));
        assert_eq!(back.loop_ts(), Some(0.0025));
        assert_eq!(ArdupilotParams::default().gains(), None);
    }
}
