//! The MAVLink message → canonical channel mapping (METHOD §1), shared by the tlog reader and
//! MAVLink channels inside MCAP files, and the stream-rate analysis that says whether telemetry
//! is fast enough to tune from.
//!
//! A reader decodes each frame with the `mavlink` crate (ardupilotmega dialect) and hands
//! [`MavlinkMapper::push`] the sender's system and component ids, the message and the time the
//! record carries (the tlog record header, an MCAP `log_time`); or it reads the frequent
//! messages' fields straight from the payload ([`Fields::from_payload`]) and hands them to
//! [`MavlinkMapper::push_fields`]. Two mappers fed with the two parts of one log join into the
//! one a single pass gives ([`MavlinkMapper::join`]), or refuse. The mapper keeps every system
//! apart; [`MavlinkMapper::finish`] picks one vehicle (`--sysid`, or the one autopilot in the log)
//! and ignores the rest, ground stations included.
//!
//! | message | fields | channels |
//! |---|---|---|
//! | `ATTITUDE` | `roll`, `pitch` | roll, pitch |
//! | `ATTITUDE` | `rollspeed`, `pitchspeed` | roll_rate, pitch_rate |
//! | `ATTITUDE_TARGET` | `q` (w, x, y, z; unless type_mask bit 7) | roll_sp, pitch_sp (ZYX Euler) |
//! | `ATTITUDE_TARGET` | `body_roll_rate`, `body_pitch_rate` (unless type_mask bits 0, 1) | roll_rate_sp, pitch_rate_sp |
//! | `ACTUATOR_CONTROL_TARGET` | group 0 `controls[0]`, `controls[1]` | roll_cmd, pitch_cmd |
//! | `PID_TUNING` axis 1, 2 | `desired` / `achieved` / `FF+P+I+D` | rate_sp / rate / cmd |
//! | `HIGHRES_IMU` | `xgyro`, `ygyro` | roll_rate, pitch_rate (when nothing better) |
//! | `NAMED_VALUE_FLOAT` | `VRFT_*` names, see [`NAMED_VALUES`] | any channel, overriding the above |
//! | `HEARTBEAT` | `autopilot`, `type`, `custom_mode` | autopilot, flight modes, SYSTEMID markers |
//! | `PARAM_VALUE` | `param_id`, `param_value` | parameters |
//!
//! When several messages feed a channel the first in this order wins: `NAMED_VALUE_FLOAT`, then
//! for the rates `PID_TUNING`, `ATTITUDE`, `HIGHRES_IMU`; for the rate set-points `PID_TUNING`,
//! `ATTITUDE_TARGET`; for the commands `ACTUATOR_CONTROL_TARGET`, `PID_TUNING` (plus the
//! excitation, held, when one is streamed: ArduPilot's PID output does not contain it).
//! `ACTUATOR_OUTPUT_STATUS` holds motor outputs, not moments: turning them back into roll and
//! pitch moments needs the mixer geometry, so it is counted but not mapped.
//!
//! Time (METHOD §1): a message's own `time_boot_ms` / `time_usec` when it has one and was sent
//! by the vehicle's autopilot component; otherwise the record time, carried onto the vehicle
//! clock by the offset `record time − own time` of the autopilot's time-stamped messages (the
//! smallest offset within ±10 s: the least-delayed message is the best estimate of the clock
//! difference). A `time_usec` larger than 10^14 µs is a Unix time and is treated as absent.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

use super::{Autopilot, Marker};
use crate::signals::flight::{FlightState, StateTrack, VehicleClass};
use crate::signals::{Channel, RawSignals, Series, Stamps};
use crate::units::{Hertz, Seconds};

/// `NAMED_VALUE_FLOAT` names vrft reads, one per canonical channel, in channel order. A user
/// who streams a channel under its name (10 characters at most, case-sensitive) gets it used in
/// preference to every standard message: `VRFT_EXR` / `VRFT_EXP` carry the injected roll /
/// pitch excitation (normalised moment), `VRFT_CMR` / `VRFT_CMP` the total moment command.
pub const NAMED_VALUES: [(&str, Channel); Channel::COUNT] = [
    ("VRFT_ANR", Channel::Roll),
    ("VRFT_ANP", Channel::Pitch),
    ("VRFT_ASR", Channel::RollSp),
    ("VRFT_ASP", Channel::PitchSp),
    ("VRFT_RTR", Channel::RollRate),
    ("VRFT_RTP", Channel::PitchRate),
    ("VRFT_RSR", Channel::RollRateSp),
    ("VRFT_RSP", Channel::PitchRateSp),
    ("VRFT_CMR", Channel::RollCmd),
    ("VRFT_CMP", Channel::PitchCmd),
    ("VRFT_EXR", Channel::RollExc),
    ("VRFT_EXP", Channel::PitchExc),
    ("VRFT_ANY", Channel::Yaw),
    ("VRFT_ASY", Channel::YawSp),
    ("VRFT_RTY", Channel::YawRate),
    ("VRFT_RSY", Channel::YawRateSp),
    ("VRFT_CMY", Channel::YawCmd),
    ("VRFT_EXY", Channel::YawExc),
];

/// The `NAMED_VALUE_FLOAT` name of a channel (see [`NAMED_VALUES`]).
pub fn named_value_name(c: Channel) -> &'static str {
    NAMED_VALUES[c.index()].0
}

/// The channel a `NAMED_VALUE_FLOAT` name carries, if it is one of [`NAMED_VALUES`].
pub fn channel_of_named_value(name: &str) -> Option<Channel> {
    NAMED_VALUES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|&(_, c)| c)
}

/// [`channel_of_named_value`] of a `NAMED_VALUE_FLOAT` name as sent (the bytes before the
/// first NUL), without making it a string: every name of [`NAMED_VALUES`] is 8 ASCII bytes, so
/// the name is one of them exactly when its first 8 bytes are and a NUL (or the end) follows.
fn channel_of_named_bytes(name: &[u8]) -> Option<Channel> {
    const KEYS: [u64; Channel::COUNT] = {
        let mut k = [0u64; Channel::COUNT];
        let mut i = 0;
        while i < Channel::COUNT {
            let b = NAMED_VALUES[i].0.as_bytes();
            assert!(b.len() == 8);
            k[i] = u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]);
            i += 1;
        }
        k
    };
    let head = u64::from_le_bytes(name.get(..8)?.try_into().ok()?);
    if name.get(8).is_some_and(|&b| b != 0) {
        return None;
    }
    let i = KEYS.iter().position(|&k| k == head)?;
    NAMED_VALUES.get(i).map(|&(_, c)| c)
}

/// Message ids the mapper reads; a reader need decode no other.
pub const WANTED_IDS: [u32; 11] = [
    0,   // HEARTBEAT
    2,   // SYSTEM_TIME (clock pairs only)
    22,  // PARAM_VALUE
    30,  // ATTITUDE
    83,  // ATTITUDE_TARGET
    105, // HIGHRES_IMU
    140, // ACTUATOR_CONTROL_TARGET
    148, // AUTOPILOT_VERSION
    194, // PID_TUNING
    245, // EXTENDED_SYS_STATE
    251, // NAMED_VALUE_FLOAT
];

/// True when [`MavlinkMapper::push`] uses messages with this id.
pub fn wants(msgid: u32) -> bool {
    WANTED_IDS.contains(&msgid)
}

/// Where a channel's samples came from, for messages and rate advice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelSource {
    /// MAVLink message name.
    pub message: &'static str,
    /// MAVLink message id (what `MAV_CMD_SET_MESSAGE_INTERVAL` takes as param1).
    pub msgid: u32,
    /// Field(s) read.
    pub field: &'static str,
}

/// The source of every canonical channel, indexed by [`Channel::index`].
pub type ChannelSources = [Option<ChannelSource>; Channel::COUNT];

const fn cs(message: &'static str, msgid: u32, field: &'static str) -> ChannelSource {
    ChannelSource {
        message,
        msgid,
        field,
    }
}

// Source slots: one raw stream per (message, field) the mapping can use.
const S_ATT_ROLL: usize = 0;
const S_ATT_PITCH: usize = 1;
const S_ATT_P: usize = 2;
const S_ATT_Q: usize = 3;
const S_TGT_ROLL: usize = 4;
const S_TGT_PITCH: usize = 5;
const S_TGT_P: usize = 6;
const S_TGT_Q: usize = 7;
const S_ACT_ROLL: usize = 8;
const S_ACT_PITCH: usize = 9;
const S_PID_R_DES: usize = 10;
const S_PID_R_ACH: usize = 11;
const S_PID_R_OUT: usize = 12;
const S_PID_P_DES: usize = 13;
const S_PID_P_ACH: usize = 14;
const S_PID_P_OUT: usize = 15;
const S_IMU_X: usize = 16;
const S_IMU_Y: usize = 17;
const S_NAMED: usize = 18; // + channel index
                           // the yaw slots, after the named values
const S_YAW: usize = S_NAMED + Channel::COUNT;
const S_ATT_YAW: usize = S_YAW;
const S_ATT_R: usize = S_YAW + 1;
const S_TGT_YAW: usize = S_YAW + 2;
const S_TGT_R: usize = S_YAW + 3;
const S_ACT_YAW: usize = S_YAW + 4;
const S_PID_Y_DES: usize = S_YAW + 5;
const S_PID_Y_ACH: usize = S_YAW + 6;
const S_PID_Y_OUT: usize = S_YAW + 7;
const S_IMU_Z: usize = S_YAW + 8;
const N_SRC: usize = S_YAW + YAW_SOURCE_INFO.len();

const YAW_SOURCE_INFO: [ChannelSource; 9] = [
    cs("ATTITUDE", 30, "yaw"),
    cs("ATTITUDE", 30, "yawspeed"),
    cs("ATTITUDE_TARGET", 83, "q"),
    cs("ATTITUDE_TARGET", 83, "body_yaw_rate"),
    cs("ACTUATOR_CONTROL_TARGET", 140, "controls[2]"),
    cs("PID_TUNING", 194, "desired (axis 3)"),
    cs("PID_TUNING", 194, "achieved (axis 3)"),
    cs("PID_TUNING", 194, "FF+P+I+D (axis 3)"),
    cs("HIGHRES_IMU", 105, "zgyro"),
];

const SOURCE_INFO: [ChannelSource; S_NAMED] = [
    cs("ATTITUDE", 30, "roll"),
    cs("ATTITUDE", 30, "pitch"),
    cs("ATTITUDE", 30, "rollspeed"),
    cs("ATTITUDE", 30, "pitchspeed"),
    cs("ATTITUDE_TARGET", 83, "q"),
    cs("ATTITUDE_TARGET", 83, "q"),
    cs("ATTITUDE_TARGET", 83, "body_roll_rate"),
    cs("ATTITUDE_TARGET", 83, "body_pitch_rate"),
    cs("ACTUATOR_CONTROL_TARGET", 140, "controls[0]"),
    cs("ACTUATOR_CONTROL_TARGET", 140, "controls[1]"),
    cs("PID_TUNING", 194, "desired (axis 1)"),
    cs("PID_TUNING", 194, "achieved (axis 1)"),
    cs("PID_TUNING", 194, "FF+P+I+D (axis 1)"),
    cs("PID_TUNING", 194, "desired (axis 2)"),
    cs("PID_TUNING", 194, "achieved (axis 2)"),
    cs("PID_TUNING", 194, "FF+P+I+D (axis 2)"),
    cs("HIGHRES_IMU", 105, "xgyro"),
    cs("HIGHRES_IMU", 105, "ygyro"),
];

/// Candidate slots per channel, best first (the named value always comes first).
fn candidates(c: Channel) -> &'static [usize] {
    match c {
        Channel::Roll => &[S_ATT_ROLL],
        Channel::Pitch => &[S_ATT_PITCH],
        Channel::RollSp => &[S_TGT_ROLL],
        Channel::PitchSp => &[S_TGT_PITCH],
        Channel::RollRate => &[S_PID_R_ACH, S_ATT_P, S_IMU_X],
        Channel::PitchRate => &[S_PID_P_ACH, S_ATT_Q, S_IMU_Y],
        Channel::RollRateSp => &[S_PID_R_DES, S_TGT_P],
        Channel::PitchRateSp => &[S_PID_P_DES, S_TGT_Q],
        Channel::RollCmd => &[S_ACT_ROLL, S_PID_R_OUT],
        Channel::PitchCmd => &[S_ACT_PITCH, S_PID_P_OUT],
        Channel::RollExc | Channel::PitchExc => &[],
        Channel::Yaw => &[S_ATT_YAW],
        Channel::YawSp => &[S_TGT_YAW],
        Channel::YawRate => &[S_PID_Y_ACH, S_ATT_R, S_IMU_Z],
        Channel::YawRateSp => &[S_PID_Y_DES, S_TGT_R],
        Channel::YawCmd => &[S_ACT_YAW, S_PID_Y_OUT],
        Channel::YawExc => &[],
    }
}

/// ArduCopter's SYSTEMID flight mode (custom_mode).
const COPTER_MODE_SYSTEMID: u32 = apm::CopterMode::COPTER_MODE_SYSTEMID as u32;
/// A `time_usec` above this is a Unix time, not time since boot (about 3 years of uptime).
const UNIX_TIME_THRESHOLD_US: u64 = 100_000_000_000_000;
/// An own clock that steps back by more than this means the sender rebooted.
const REBOOT_STEP_S: f64 = 2.0;
/// Half-width of the window over which the clock offset is minimised.
const CLOCK_WINDOW_S: i64 = 10;

/// A value whose time could not be fixed when it was read: a message without its own time,
/// from another component than the autopilot's, or read before the autopilot's heartbeat.
#[derive(Clone, Copy)]
struct Pending {
    pos: u32,
    recv_s: f64,
    own_s: f64, // NaN when the message has no own time
    compid: u8,
}

/// One message's stamps, shared by every source slot it feeds (the six kept fields of an
/// `ATTITUDE` take one time vector, not six): `t` holds the vehicle time of each message where
/// it was known on reading (the autopilot component's own time) and NaN where `pending` says
/// how to resolve it.
#[derive(Default)]
struct Group {
    t: Vec<f64>,
    pending: Vec<Pending>,
}

/// One source stream: its values and, once a message of its group carried no value for it (a
/// non-finite field, a masked target), the row of the group's stamps of each value; without
/// `rows`, value `i` is at row `i`.
#[derive(Default)]
struct Slot {
    y: Vec<f64>,
    rows: Option<Vec<u32>>,
}

/// Message groups: one stamp vector per message (per axis for PID_TUNING); the named values
/// follow, one group per name (`G_NAMED` + channel index).
#[derive(Clone, Copy)]
enum Msg {
    Att,
    Tgt,
    Act,
    PidR,
    PidP,
    PidY,
    Imu,
}
const G_NAMED: usize = Msg::Imu as usize + 1;
const N_GROUPS: usize = G_NAMED + Channel::COUNT;

/// The group of a source slot (`N_GROUPS`, no group, for an index that is no slot).
fn group_of(slot: usize) -> usize {
    match slot {
        S_ATT_ROLL | S_ATT_PITCH | S_ATT_P | S_ATT_Q | S_ATT_YAW | S_ATT_R => Msg::Att as usize,
        S_TGT_ROLL | S_TGT_PITCH | S_TGT_P | S_TGT_Q | S_TGT_YAW | S_TGT_R => Msg::Tgt as usize,
        S_ACT_ROLL | S_ACT_PITCH | S_ACT_YAW => Msg::Act as usize,
        S_PID_R_DES | S_PID_R_ACH | S_PID_R_OUT => Msg::PidR as usize,
        S_PID_P_DES | S_PID_P_ACH | S_PID_P_OUT => Msg::PidP as usize,
        S_PID_Y_DES | S_PID_Y_ACH | S_PID_Y_OUT => Msg::PidY as usize,
        S_IMU_X | S_IMU_Y | S_IMU_Z => Msg::Imu as usize,
        s if (S_NAMED..S_YAW).contains(&s) => G_NAMED + (s - S_NAMED),
        _ => N_GROUPS,
    }
}

#[derive(Clone, Copy)]
struct Beat {
    compid: u8,
    recv_s: f64,
    autopilot: apm::MavAutopilot,
    mav_type: apm::MavType,
    custom_mode: u32,
    armed: bool,
}

/// A heartbeat's component is a vehicle's autopilot (not a ground station or a peripheral).
fn names_autopilot(b: &Beat) -> bool {
    b.autopilot != apm::MavAutopilot::MAV_AUTOPILOT_INVALID
        && b.mav_type != apm::MavType::MAV_TYPE_GCS
}

/// `x.floor() as i64` without the library call (the same for every `x`, NaN and the
/// infinities included: the cast saturates, and truncation is one above the floor exactly when
/// it is above `x`).
#[inline]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// One component's clock: the largest own time seen (reboot detection) and, per 1-s bin of
/// record time, the smallest `record − own` offset. The current bin is kept aside and folded
/// into the map when the bin changes, so most messages touch no map.
struct CompClock {
    compid: u8,
    max_own: f64,
    /// The smallest own time seen (whether a later part of the log, read apart, would have
    /// found a reboot: [`System::can_join`]).
    min_own: f64,
    bins: BTreeMap<i64, f64>,
    cur: Option<(i64, f64)>,
}

impl CompClock {
    fn add(&mut self, recv_s: f64, own_s: f64) {
        let k = floor_i64(recv_s);
        let off = recv_s - own_s;
        match &mut self.cur {
            Some((ck, m)) if *ck == k => *m = m.min(off),
            _ => {
                self.flush();
                self.cur = Some((k, off));
            }
        }
    }

    fn flush(&mut self) {
        if let Some((k, m)) = self.cur.take() {
            let e = self.bins.entry(k).or_insert(f64::INFINITY);
            *e = e.min(m);
        }
    }
}

#[derive(Default)]
struct System {
    messages: u64,
    groups: Vec<Group>,
    slots: Vec<Slot>,
    /// The component of the first heartbeat that names an autopilot: the clock reference,
    /// fixed once seen (it is what `autopilot_beat` returns at the end).
    ref_comp: Option<u8>,
    beats: Vec<Beat>,
    /// Per component clock bins (a handful of components: a linear search).
    comps: Vec<CompClock>,
    frozen_at: Option<(f64, u8)>,
    params: BTreeMap<String, f64>,
    sw_major: Option<u8>,
    /// EXTENDED_SYS_STATE: (record time, landed state, VTOL state), in order.
    ext_states: Vec<(f64, apm::MavLandedState, apm::MavVtolState)>,
}

impl System {
    /// A system with one empty group per message and slot per source (`Default` has none).
    fn with_slots() -> System {
        System {
            groups: (0..N_GROUPS).map(|_| Group::default()).collect(),
            slots: (0..N_SRC).map(|_| Slot::default()).collect(),
            ..System::default()
        }
    }

    fn is_gcs(&self) -> bool {
        !self.beats.is_empty()
            && self
                .beats
                .iter()
                .all(|b| b.mav_type == apm::MavType::MAV_TYPE_GCS)
    }

    fn autopilot_beat(&self) -> Option<&Beat> {
        self.beats.iter().find(|b| names_autopilot(b))
    }

    fn has_data(&self) -> bool {
        self.slots.iter().any(|s| !s.y.is_empty())
    }

    /// Adds one own-time sample to component `compid`'s clock. Returns false, and freezes
    /// the system at `recv_s`, when the own time stepped back (a reboot).
    fn clock_own(&mut self, compid: u8, own: f64, recv_s: f64) -> bool {
        let i = match self.comps.iter().position(|c| c.compid == compid) {
            Some(i) => i,
            None => {
                self.comps.push(CompClock {
                    compid,
                    max_own: own,
                    min_own: own,
                    bins: BTreeMap::new(),
                    cur: None,
                });
                self.comps.len() - 1
            }
        };
        if let Some(c) = self.comps.get_mut(i) {
            if own < c.max_own - REBOOT_STEP_S {
                self.frozen_at = Some((recv_s, compid));
                return false;
            }
            c.max_own = c.max_own.max(own);
            c.min_own = c.min_own.min(own);
            c.add(recv_s, own);
        }
        true
    }

    /// What the messages that feed no slot say: heartbeats, parameters, landed state,
    /// software version.
    fn note(&mut self, compid: u8, recv_s: f64, msg: &MavMessage) {
        match msg {
            MavMessage::HEARTBEAT(h) => {
                let beat = Beat {
                    compid,
                    recv_s,
                    autopilot: h.autopilot,
                    mav_type: h.mavtype,
                    custom_mode: h.custom_mode,
                    armed: h
                        .base_mode
                        .contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                };
                if self.ref_comp.is_none() && names_autopilot(&beat) {
                    self.ref_comp = Some(compid);
                }
                self.beats.push(beat);
            }
            MavMessage::PARAM_VALUE(p) => {
                if let (Ok(name), Some(v)) = (p.param_id.to_str(), finite(p.param_value)) {
                    if !name.is_empty() {
                        self.params.insert(name.to_string(), v);
                    }
                }
            }
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.ext_states.push((recv_s, e.landed_state, e.vtol_state));
            }
            MavMessage::AUTOPILOT_VERSION(v) => {
                self.sw_major = Some((v.flight_sw_version >> 24) as u8);
            }
            _ => {}
        }
    }
}

impl System {
    /// True when one pass over this system's messages and then `later`'s would give what
    /// [`System::join`] gives: neither part froze, no later own time steps back more than
    /// [`REBOOT_STEP_S`] below an earlier one of its component, both parts' clock references
    /// agree, and the rows fit the `u32` row numbers.
    fn can_join(&self, later: &System) -> bool {
        let no_reboot = later.comps.iter().all(|b| {
            self.comps
                .iter()
                .find(|a| a.compid == b.compid)
                .is_none_or(|a| b.min_own >= a.max_own - REBOOT_STEP_S)
        });
        let refs_agree = match (self.ref_comp, later.ref_comp) {
            (Some(a), Some(b)) => a == b,
            _ => true,
        };
        let rows_fit = self
            .groups
            .iter()
            .zip(&later.groups)
            .all(|(a, b)| a.t.len() + b.t.len() <= u32::MAX as usize);
        self.frozen_at.is_none()
            && later.frozen_at.is_none()
            && no_reboot
            && refs_agree
            && rows_fit
            && self.groups.len() == later.groups.len()
            && self.slots.len() == later.slots.len()
    }

    /// Appends a later part's messages (see [`System::can_join`]): the state one pass over
    /// both would have left. A message the later part stamped as pending because it had not
    /// yet seen the autopilot's heartbeat resolves, at the end, to what one pass stamped it
    /// with on reading (its own time when it came from the reference component).
    fn join(&mut self, later: System) {
        self.messages += later.messages;
        for (i, (slot, b)) in self.slots.iter_mut().zip(later.slots).enumerate() {
            let rows = self.groups.get(group_of(i)).map_or(0, |g| g.t.len());
            join_slot(slot, b, rows);
        }
        for (a, b) in self.groups.iter_mut().zip(later.groups) {
            let base = u32::try_from(a.t.len()).unwrap_or(u32::MAX);
            a.pending.extend(b.pending.into_iter().map(|p| Pending {
                pos: p.pos.saturating_add(base),
                ..p
            }));
            a.t.extend_from_slice(&b.t);
        }
        self.ref_comp = self.ref_comp.or(later.ref_comp);
        self.beats.extend(later.beats);
        for mut b in later.comps {
            b.flush();
            match self.comps.iter_mut().find(|a| a.compid == b.compid) {
                Some(a) => {
                    a.flush();
                    a.max_own = a.max_own.max(b.max_own);
                    a.min_own = a.min_own.min(b.min_own);
                    for (k, v) in b.bins {
                        let e = a.bins.entry(k).or_insert(f64::INFINITY);
                        *e = e.min(v);
                    }
                }
                None => self.comps.push(b),
            }
        }
        self.params.extend(later.params);
        self.sw_major = later.sw_major.or(self.sw_major);
        self.ext_states.extend(later.ext_states);
    }
}

/// Appends a later part's slot to `a`, whose group held `rows` rows: the row numbers one pass
/// would have kept (none while every row so far has a value).
fn join_slot(a: &mut Slot, b: Slot, rows: usize) {
    if b.y.is_empty() {
        return;
    }
    let contiguous = a.rows.is_none() && b.rows.is_none() && a.y.len() == rows;
    if !contiguous {
        let base = u32::try_from(rows).unwrap_or(u32::MAX);
        let n = u32::try_from(a.y.len()).unwrap_or(u32::MAX);
        let mut r = a.rows.take().unwrap_or_else(|| (0..n).collect());
        match b.rows {
            Some(br) => r.extend(br.iter().map(|&x| x.saturating_add(base))),
            None => {
                let m = u32::try_from(b.y.len()).unwrap_or(u32::MAX);
                r.extend((0..m).map(|x| x.saturating_add(base)));
            }
        }
        a.rows = Some(r);
    }
    a.y.extend_from_slice(&b.y);
}

/// A system seen in the log, for `--sysid` choices and messages.
#[derive(Clone, Debug, PartialEq)]
pub struct SystemSummary {
    /// MAVLink system id.
    pub sysid: u8,
    /// Messages the mapper read from it (the ids in [`WANTED_IDS`]).
    pub messages: u64,
    /// Autopilot its heartbeat names.
    pub autopilot: Autopilot,
    /// `MAV_TYPE` of its autopilot heartbeat, if any.
    pub mav_type: Option<apm::MavType>,
    /// True when all its heartbeats say `MAV_TYPE_GCS`.
    pub ground_station: bool,
}

/// A flight mode and the span it was active, vehicle clock.
#[derive(Clone, Debug, PartialEq)]
pub struct ModeSpan {
    /// Mode name (`STABILIZE`, `POSCTL`, … or `mode N`).
    pub name: String,
    /// Raw `custom_mode` of the heartbeat.
    pub custom_mode: u32,
    /// First heartbeat in the mode, seconds.
    pub start_s: Seconds,
    /// First heartbeat in the next mode (or the last heartbeat), seconds.
    pub end_s: Seconds,
}

/// What the mapper found for the chosen vehicle.
#[derive(Clone, Debug, Default)]
pub struct MappedVehicle {
    /// System id read (None when the log holds no vehicle).
    pub sysid: Option<u8>,
    /// Autopilot from its heartbeat.
    pub autopilot: Autopilot,
    /// `MAV_TYPE` from its heartbeat.
    pub mav_type: Option<apm::MavType>,
    /// The canonical channels, vehicle clock.
    pub raw: RawSignals,
    /// Which message fed each channel.
    pub sources: ChannelSources,
    /// Flight modes from the heartbeats.
    pub modes: Vec<ModeSpan>,
    /// SYSTEMID-mode spans (ArduCopter).
    pub markers: Vec<Marker>,
    /// Parameters (`PARAM_VALUE`), name → value.
    pub params: BTreeMap<String, f64>,
    /// What the user should know about the mapping.
    pub notes: Vec<String>,
    clock: BTreeMap<i64, f64>,
}

impl MappedVehicle {
    /// Carries a record time (tlog header, MCAP log_time) onto the vehicle clock, with the
    /// same offset the mapper used for messages without their own time. Returns the time
    /// unchanged when no message carried the vehicle clock.
    pub fn to_vehicle_time(&self, recv_s: f64) -> Seconds {
        match offset_near(&self.clock, recv_s) {
            Some(off) => recv_s - off,
            None => recv_s,
        }
    }
}

fn offset_near(bins: &BTreeMap<i64, f64>, recv_s: f64) -> Option<f64> {
    if bins.is_empty() || !recv_s.is_finite() {
        return None;
    }
    let k = recv_s.floor() as i64;
    let lo = k.saturating_sub(CLOCK_WINDOW_S);
    let hi = k.saturating_add(CLOCK_WINDOW_S);
    let near = bins.range(lo..=hi).map(|(_, &v)| v).reduce(f64::min);
    near.or_else(|| {
        let below = bins.range(..lo).next_back();
        let above = bins.range(hi..).next();
        match (below, above) {
            (Some((kb, vb)), Some((ka, va))) => Some(if k - kb <= ka - k { *vb } else { *va }),
            (Some((_, v)), None) | (None, Some((_, v))) => Some(*v),
            (None, None) => None,
        }
    })
}

/// Collects MAVLink messages of every system into per-system source streams; `finish` picks
/// the vehicle and builds its canonical channels.
pub struct MavlinkMapper {
    only: Option<u8>,
    /// Indexed by system id.
    systems: Vec<Option<System>>,
}

fn finite(v: f32) -> Option<f64> {
    let v = f64::from(v);
    v.is_finite().then_some(v)
}

/// The fields the mapping reads of one message: the messages that feed source slots, field by
/// field, and every other wanted message as the `mavlink` crate decoded it. A reader fills it
/// from a decoded message ([`Fields::of`]) or straight from a frame's payload
/// ([`Fields::from_payload`]); both give the same fields for the same payload.
#[derive(Clone, Copy, Debug)]
pub enum Fields<'a> {
    /// `ATTITUDE` (30).
    Attitude {
        /// `time_boot_ms`.
        time_boot_ms: u32,
        /// `roll`, `pitch`, `yaw`, rad.
        angles: [f32; 3],
        /// `rollspeed`, `pitchspeed`, `yawspeed`, rad/s.
        rates: [f32; 3],
    },
    /// `ATTITUDE_TARGET` (83).
    AttitudeTarget {
        /// `time_boot_ms`.
        time_boot_ms: u32,
        /// `q` (w, x, y, z).
        q: [f32; 4],
        /// `body_roll_rate`, `body_pitch_rate`, `body_yaw_rate`, rad/s.
        rates: [f32; 3],
        /// `type_mask`.
        type_mask: u8,
    },
    /// `ACTUATOR_CONTROL_TARGET` (140).
    ActuatorControlTarget {
        /// `time_usec`.
        time_usec: u64,
        /// `controls[0..3]`.
        controls: [f32; 3],
        /// `group_mlx`.
        group_mlx: u8,
    },
    /// `PID_TUNING` (194).
    PidTuning {
        /// `axis`.
        axis: apm::PidTuningAxis,
        /// `desired`, `achieved`.
        desired_achieved: [f32; 2],
        /// `FF`, `P`, `I`, `D`.
        terms: [f32; 4],
    },
    /// `HIGHRES_IMU` (105).
    HighresImu {
        /// `time_usec`.
        time_usec: u64,
        /// `xgyro`, `ygyro`, `zgyro`, rad/s.
        gyro: [f32; 3],
    },
    /// `NAMED_VALUE_FLOAT` (251).
    NamedValueFloat {
        /// `time_boot_ms`.
        time_boot_ms: u32,
        /// `value`.
        value: f32,
        /// `name`, as sent.
        name: [u8; 10],
    },
    /// Any other message (heartbeats, parameters, states, versions), as the crate decoded it.
    Other(&'a MavMessage),
}

/// `N` bytes of a payload from `offset`, the bytes past its end read as zeros: MAVLink 2 senders
/// trim a payload's trailing zero bytes, and a receiver puts them back.
#[inline]
fn bytes_at<const N: usize>(payload: &[u8], offset: usize) -> [u8; N] {
    let mut out = [0u8; N];
    if let Some(b) = payload.get(offset..offset + N) {
        out.copy_from_slice(b);
    } else {
        for (o, b) in out.iter_mut().zip(payload.iter().skip(offset)) {
            *o = *b;
        }
    }
    out
}

#[inline]
fn f32_at(payload: &[u8], offset: usize) -> f32 {
    f32::from_le_bytes(bytes_at(payload, offset))
}

#[inline]
fn f32s_at<const N: usize>(payload: &[u8], offset: usize) -> [f32; N] {
    std::array::from_fn(|i| f32_at(payload, offset + 4 * i))
}

#[inline]
fn u8_at(payload: &[u8], offset: usize) -> u8 {
    payload.get(offset).copied().unwrap_or(0)
}

impl<'a> Fields<'a> {
    /// The fields of a decoded message.
    pub fn of(msg: &'a MavMessage) -> Fields<'a> {
        match msg {
            MavMessage::ATTITUDE(a) => Fields::Attitude {
                time_boot_ms: a.time_boot_ms,
                angles: [a.roll, a.pitch, a.yaw],
                rates: [a.rollspeed, a.pitchspeed, a.yawspeed],
            },
            MavMessage::ATTITUDE_TARGET(a) => Fields::AttitudeTarget {
                time_boot_ms: a.time_boot_ms,
                q: a.q,
                rates: [a.body_roll_rate, a.body_pitch_rate, a.body_yaw_rate],
                type_mask: a.type_mask.bits(),
            },
            MavMessage::ACTUATOR_CONTROL_TARGET(a) => {
                let [c0, c1, c2, ..] = a.controls;
                Fields::ActuatorControlTarget {
                    time_usec: a.time_usec,
                    controls: [c0, c1, c2],
                    group_mlx: a.group_mlx,
                }
            }
            MavMessage::PID_TUNING(p) => Fields::PidTuning {
                axis: p.axis,
                desired_achieved: [p.desired, p.achieved],
                terms: [p.FF, p.P, p.I, p.D],
            },
            MavMessage::HIGHRES_IMU(m) => Fields::HighresImu {
                time_usec: m.time_usec,
                gyro: [m.xgyro, m.ygyro, m.zgyro],
            },
            MavMessage::NAMED_VALUE_FLOAT(n) => Fields::NamedValueFloat {
                time_boot_ms: n.time_boot_ms,
                value: n.value,
                name: *n.name,
            },
            other => Fields::Other(other),
        }
    }

    /// The fields of a message that feeds source slots, read from its payload (as sent, MAVLink 1
    /// or 2) at the offsets of the MAVLink definition (fields in wire order: sorted by size,
    /// largest first); None for every other id, and for a `PID_TUNING` whose axis is not one of
    /// the dialect's (the crate refuses it too). Bytes past the payload's end are zeros.
    #[inline]
    pub fn from_payload(msgid: u32, p: &[u8]) -> Option<Fields<'static>> {
        let u32_at = |o: usize| u32::from_le_bytes(bytes_at(p, o));
        let u64_at = |o: usize| u64::from_le_bytes(bytes_at(p, o));
        Some(match msgid {
            30 => Fields::Attitude {
                time_boot_ms: u32_at(0),
                angles: f32s_at(p, 4),
                rates: f32s_at(p, 16),
            },
            83 => Fields::AttitudeTarget {
                time_boot_ms: u32_at(0),
                q: f32s_at(p, 4),
                rates: f32s_at(p, 20),
                type_mask: u8_at(p, 36),
            },
            140 => Fields::ActuatorControlTarget {
                time_usec: u64_at(0),
                controls: f32s_at(p, 8),
                group_mlx: u8_at(p, 40),
            },
            194 => {
                use num_traits::FromPrimitive;
                Fields::PidTuning {
                    axis: apm::PidTuningAxis::from_u8(u8_at(p, 24))?,
                    desired_achieved: f32s_at(p, 0),
                    terms: f32s_at(p, 8),
                }
            }
            105 => Fields::HighresImu {
                time_usec: u64_at(0),
                gyro: f32s_at(p, 20),
            },
            251 => Fields::NamedValueFloat {
                time_boot_ms: u32_at(0),
                value: f32_at(p, 4),
                name: bytes_at(p, 8),
            },
            _ => return None,
        })
    }
}

/// When and from where one message came: what its samples are stamped with.
struct Stamp {
    /// The vehicle time, when it is final already.
    known: Option<f64>,
    recv_s: f64,
    own_s: Option<f64>,
    compid: u8,
}

/// One message's row of its group's stamps, into which its fields' values are put.
struct Row<'a> {
    slots: &'a mut [Slot],
    row: u32,
}

impl<'a> Row<'a> {
    /// Stamps a new row of group `g`, now or pending the clock (module doc); None when the
    /// group holds 2^32 rows already.
    fn open(groups: &mut [Group], slots: &'a mut [Slot], g: usize, stamp: &Stamp) -> Option<Self> {
        let group = groups.get_mut(g)?;
        let row = u32::try_from(group.t.len()).ok()?;
        match stamp.known {
            Some(t) => group.t.push(t),
            None => {
                group.pending.push(Pending {
                    pos: row,
                    recv_s: stamp.recv_s,
                    own_s: stamp.own_s.unwrap_or(f64::NAN),
                    compid: stamp.compid,
                });
                group.t.push(f64::NAN);
            }
        }
        Some(Row { slots, row })
    }

    /// Appends one value to a source slot of the row's group, if there is one.
    #[inline(always)]
    fn put(&mut self, slot: usize, v: Option<f64>) {
        let (Some(v), Some(s)) = (v, self.slots.get_mut(slot)) else {
            return;
        };
        match &mut s.rows {
            Some(rows) => rows.push(self.row),
            // every row so far holds a value: the value's index is its row
            None if s.y.len() == self.row as usize => {}
            None => s.rows = Some(rows_until(s.y.len(), self.row)),
        }
        s.y.push(v);
    }
}

/// The rows of a slot's first `n` values (each at its own row so far) and then `row`, for the
/// first message of its group that left the slot without a value.
#[inline(never)]
fn rows_until(n: usize, row: u32) -> Vec<u32> {
    // below `row`, so it fits
    let n = u32::try_from(n).unwrap_or(row);
    let mut rows: Vec<u32> = (0..n).collect();
    rows.push(row);
    rows
}

/// The samples of the messages that feed source slots (attitude, targets, actuators, PIDs,
/// gyro, named values), one row of the message's group each.
fn put_channels(groups: &mut [Group], slots: &mut [Slot], stamp: &Stamp, msg: &Fields<'_>) {
    match *msg {
        Fields::Attitude { angles, rates, .. } => {
            let Some(mut r) = Row::open(groups, slots, Msg::Att as usize, stamp) else {
                return;
            };
            let [roll, pitch, yaw] = angles;
            let [p, q, yr] = rates;
            r.put(S_ATT_ROLL, finite(roll));
            r.put(S_ATT_PITCH, finite(pitch));
            r.put(S_ATT_P, finite(p));
            r.put(S_ATT_Q, finite(q));
            r.put(S_ATT_YAW, finite(yaw).map(crate::signals::wrap_pi));
            r.put(S_ATT_R, finite(yr));
        }
        Fields::AttitudeTarget {
            q,
            rates,
            type_mask: mask,
            ..
        } => {
            let Some(mut r) = Row::open(groups, slots, Msg::Tgt as usize, stamp) else {
                return;
            };
            let q = q.map(f64::from);
            let norm2: f64 = q.iter().map(|v| v * v).sum();
            if mask & 0x80 == 0 && norm2.is_finite() && norm2 > 0.25 {
                let (roll, pitch) = super::px4::quat_to_roll_pitch(q);
                r.put(S_TGT_ROLL, Some(roll));
                r.put(S_TGT_PITCH, Some(pitch));
                r.put(S_TGT_YAW, Some(super::px4::quat_to_yaw(q)));
            }
            let [p, qr, yr] = rates;
            if mask & 0x01 == 0 {
                r.put(S_TGT_P, finite(p));
            }
            if mask & 0x02 == 0 {
                r.put(S_TGT_Q, finite(qr));
            }
            if mask & 0x04 == 0 {
                r.put(S_TGT_R, finite(yr));
            }
        }
        Fields::ActuatorControlTarget {
            controls: [c0, c1, c2],
            group_mlx: 0,
            ..
        } => {
            let Some(mut r) = Row::open(groups, slots, Msg::Act as usize, stamp) else {
                return;
            };
            r.put(S_ACT_ROLL, finite(c0));
            r.put(S_ACT_PITCH, finite(c1));
            r.put(S_ACT_YAW, finite(c2));
        }
        Fields::PidTuning {
            axis,
            desired_achieved: [desired, achieved],
            terms: [ff, p, i, d],
        } => {
            let out = f64::from(ff) + f64::from(p) + f64::from(i) + f64::from(d);
            let out = out.is_finite().then_some(out);
            let (g, des, ach, o) = match axis {
                apm::PidTuningAxis::PID_TUNING_ROLL => {
                    (Msg::PidR as usize, S_PID_R_DES, S_PID_R_ACH, S_PID_R_OUT)
                }
                apm::PidTuningAxis::PID_TUNING_PITCH => {
                    (Msg::PidP as usize, S_PID_P_DES, S_PID_P_ACH, S_PID_P_OUT)
                }
                apm::PidTuningAxis::PID_TUNING_YAW => {
                    (Msg::PidY as usize, S_PID_Y_DES, S_PID_Y_ACH, S_PID_Y_OUT)
                }
                _ => return,
            };
            let Some(mut r) = Row::open(groups, slots, g, stamp) else {
                return;
            };
            r.put(des, finite(desired));
            r.put(ach, finite(achieved));
            r.put(o, out);
        }
        Fields::HighresImu {
            gyro: [x, y, z], ..
        } => {
            let Some(mut r) = Row::open(groups, slots, Msg::Imu as usize, stamp) else {
                return;
            };
            r.put(S_IMU_X, finite(x));
            r.put(S_IMU_Y, finite(y));
            r.put(S_IMU_Z, finite(z));
        }
        Fields::NamedValueFloat { value, name, .. } => {
            let Some(c) = channel_of_named_bytes(&name) else {
                return;
            };
            let (slot, v) = (S_NAMED + c.index(), finite(value));
            if let (Some(_), Some(mut r)) = (v, Row::open(groups, slots, group_of(slot), stamp)) {
                r.put(slot, v);
            }
        }
        _ => {}
    }
}

impl MavlinkMapper {
    /// A mapper that keeps data from every system (`only = None`) or from one system id
    /// (heartbeats of all systems are still noted, to list them).
    pub fn new(only: Option<u8>) -> MavlinkMapper {
        MavlinkMapper {
            only,
            systems: (0..=u8::MAX).map(|_| None).collect(),
        }
    }

    /// Takes one message. `recv_s` is the record time in seconds (tlog header, MCAP
    /// log_time); the message's own time field is used where it has one (module doc).
    pub fn push(&mut self, sysid: u8, compid: u8, msg: &MavMessage, recv_s: f64) {
        self.push_fields(sysid, compid, &Fields::of(msg), recv_s);
    }

    /// [`MavlinkMapper::push`] of a message's fields.
    pub fn push_fields(&mut self, sysid: u8, compid: u8, msg: &Fields<'_>, recv_s: f64) {
        if !recv_s.is_finite() {
            return;
        }
        let is_beat = matches!(msg, Fields::Other(MavMessage::HEARTBEAT(_)));
        if let Some(only) = self.only {
            if sysid != only && !is_beat {
                return;
            }
        }
        let Some(entry) = self.systems.get_mut(usize::from(sysid)) else {
            return;
        };
        let sys = entry.get_or_insert_with(System::with_slots);
        if let Some((t, _)) = sys.frozen_at {
            if recv_s >= t {
                return;
            }
        }
        let own_s = own_time(msg);
        if let Some(own) = own_s {
            if !sys.clock_own(compid, own, recv_s) {
                return;
            }
        }
        sys.messages += 1;
        // The vehicle time, when it is final already: the autopilot component's own time.
        let known = match (sys.ref_comp, own_s) {
            (Some(r), Some(own)) if r == compid => Some(own),
            _ => None,
        };
        let stamp = Stamp {
            known,
            recv_s,
            own_s,
            compid,
        };
        put_channels(&mut sys.groups, &mut sys.slots, &stamp, msg);
        if let Fields::Other(m) = msg {
            sys.note(compid, recv_s, m);
        }
    }

    /// The mapper one pass over this mapper's messages and then `later`'s would have left, for
    /// a log read in two parts side by side; None when that cannot be told from the two parts
    /// (a reboot in either part or across the join, two autopilot components as the clock
    /// reference; the caller then reads the log in one pass).
    pub fn join(mut self, later: MavlinkMapper) -> Option<MavlinkMapper> {
        if self.only != later.only {
            return None;
        }
        let ok = self
            .systems
            .iter()
            .zip(&later.systems)
            .all(|(a, b)| match (a, b) {
                (Some(a), Some(b)) => a.can_join(b),
                _ => true,
            });
        if !ok {
            return None;
        }
        for (a, b) in self.systems.iter_mut().zip(later.systems) {
            match (a.as_mut(), b) {
                (Some(a), Some(b)) => a.join(b),
                (None, Some(b)) => *a = Some(b),
                (_, None) => {}
            }
        }
        Some(self)
    }

    fn system(&self, sysid: u8) -> Option<&System> {
        self.systems.get(usize::from(sysid))?.as_ref()
    }

    /// The systems seen so far.
    pub fn systems(&self) -> Vec<SystemSummary> {
        (0..=u8::MAX)
            .zip(&self.systems)
            .filter_map(|(sysid, s)| s.as_ref().map(|s| (sysid, s)))
            .map(|(sysid, s)| {
                let beat = s.autopilot_beat();
                SystemSummary {
                    sysid,
                    messages: s.messages,
                    autopilot: beat.map_or(Autopilot::Unknown, |b| autopilot_of(b.autopilot)),
                    mav_type: beat.map(|b| b.mav_type),
                    ground_station: s.is_gcs(),
                }
            })
            .collect()
    }

    /// Picks the vehicle and builds its channels. `sysid` chooses it; without one, the system
    /// whose heartbeat names an autopilot is read (the one with most messages when there are
    /// several, with a note), ground stations never.
    ///
    /// # Errors
    /// A message saying which systems the log holds, when `sysid` names none of them.
    pub fn finish(mut self, sysid: Option<u8>) -> Result<MappedVehicle, String> {
        let summaries = self.systems();
        let list = describe_systems(&summaries);
        let mut notes = Vec::new();
        let chosen = match sysid.or(self.only) {
            Some(id) => {
                let found = self
                    .system(id)
                    .is_some_and(|s| s.messages > 0 && (s.has_data() || !s.beats.is_empty()));
                if !found {
                    return Err(format!(
                        "no messages from system id {id} in the log; the systems in it are: {list}; pass one of them with --sysid"
                    ));
                }
                id
            }
            None => {
                let mut cands: Vec<&SystemSummary> = summaries
                    .iter()
                    .filter(|s| s.autopilot != Autopilot::Unknown || s.mav_type.is_some())
                    .collect();
                if cands.is_empty() {
                    cands = summaries
                        .iter()
                        .filter(|s| {
                            !s.ground_station && self.system(s.sysid).is_some_and(System::has_data)
                        })
                        .collect();
                }
                cands.sort_by(|a, b| b.messages.cmp(&a.messages).then(a.sysid.cmp(&b.sysid)));
                match cands.first() {
                    Some(c) => {
                        if cands.len() > 1 {
                            notes.push(format!(
                                "the log holds several vehicles ({list}); read system {} (most messages); choose another with --sysid",
                                c.sysid
                            ));
                        }
                        c.sysid
                    }
                    None => {
                        return Ok(MappedVehicle {
                            notes: vec![format!(
                                "no vehicle found: no heartbeat names an autopilot and no system sent attitude data (systems: {list})"
                            )],
                            ..MappedVehicle::default()
                        })
                    }
                }
            }
        };
        let Some(sys) = self
            .systems
            .get_mut(usize::from(chosen))
            .and_then(Option::take)
        else {
            return Err(format!("system id {chosen} vanished from the mapper"));
        };
        Ok(build_vehicle(chosen, sys, notes))
    }
}

fn describe_systems(s: &[SystemSummary]) -> String {
    if s.is_empty() {
        return "none".into();
    }
    let mut out = String::new();
    for (i, x) in s.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        let what = if x.ground_station {
            "ground station".to_string()
        } else {
            match x.autopilot {
                Autopilot::Ardupilot => "ArduPilot".into(),
                Autopilot::Px4 => "PX4".into(),
                Autopilot::Unknown => "no autopilot heartbeat".into(),
            }
        };
        let _ = write!(out, "{} ({what}, {} messages)", x.sysid, x.messages);
    }
    out
}

fn autopilot_of(code: apm::MavAutopilot) -> Autopilot {
    match code {
        apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Autopilot::Ardupilot,
        apm::MavAutopilot::MAV_AUTOPILOT_PX4 => Autopilot::Px4,
        _ => Autopilot::Unknown,
    }
}

/// The class of a MAVLink `MAV_TYPE` (also PX4's `vehicle_status.system_type`).
pub fn vehicle_class(t: apm::MavType) -> VehicleClass {
    use apm::MavType as T;
    match t {
        T::MAV_TYPE_QUADROTOR
        | T::MAV_TYPE_HEXAROTOR
        | T::MAV_TYPE_OCTOROTOR
        | T::MAV_TYPE_TRICOPTER
        | T::MAV_TYPE_COAXIAL
        | T::MAV_TYPE_DODECAROTOR
        | T::MAV_TYPE_DECAROTOR => VehicleClass::Multicopter,
        T::MAV_TYPE_VTOL_TAILSITTER_DUOROTOR
        | T::MAV_TYPE_VTOL_TAILSITTER_QUADROTOR
        | T::MAV_TYPE_VTOL_TILTROTOR
        | T::MAV_TYPE_VTOL_FIXEDROTOR
        | T::MAV_TYPE_VTOL_TAILSITTER
        | T::MAV_TYPE_VTOL_TILTWING
        | T::MAV_TYPE_VTOL_RESERVED5 => VehicleClass::Vtol,
        T::MAV_TYPE_FIXED_WING | T::MAV_TYPE_FLAPPING_WING | T::MAV_TYPE_KITE => {
            VehicleClass::Plane
        }
        T::MAV_TYPE_HELICOPTER => VehicleClass::Helicopter,
        T::MAV_TYPE_GROUND_ROVER | T::MAV_TYPE_SURFACE_BOAT => VehicleClass::Rover,
        T::MAV_TYPE_SUBMARINE => VehicleClass::Sub,
        T::MAV_TYPE_GENERIC => VehicleClass::Unknown,
        _ => VehicleClass::Other,
    }
}

/// The class of a raw `MAV_TYPE` number ([`VehicleClass::Unknown`] when the dialect has no such
/// type).
pub fn vehicle_class_of_code(code: u8) -> VehicleClass {
    use num_traits::FromPrimitive;
    apm::MavType::from_u8(code).map_or(VehicleClass::Unknown, vehicle_class)
}

fn own_time(msg: &Fields<'_>) -> Option<f64> {
    let usec = |t: u64| (t < UNIX_TIME_THRESHOLD_US).then(|| t as f64 / 1e6);
    match *msg {
        Fields::Attitude { time_boot_ms, .. }
        | Fields::AttitudeTarget { time_boot_ms, .. }
        | Fields::NamedValueFloat { time_boot_ms, .. } => Some(f64::from(time_boot_ms) / 1e3),
        Fields::Other(MavMessage::SYSTEM_TIME(m)) => Some(f64::from(m.time_boot_ms) / 1e3),
        Fields::ActuatorControlTarget { time_usec, .. } | Fields::HighresImu { time_usec, .. } => {
            usec(time_usec)
        }
        _ => None,
    }
}

/// ArduCopter's vehicle types (its modes are Copter's): multirotors and helicopters.
fn is_copter(mav_type: apm::MavType) -> bool {
    matches!(
        vehicle_class(mav_type),
        VehicleClass::Multicopter | VehicleClass::Helicopter
    )
}

/// The name of a flight mode from a heartbeat's `custom_mode`: ArduPilot's from the dialect's
/// `CopterMode` / `SubMode`, PX4's from its main and sub mode.
pub fn mode_name(autopilot: Autopilot, mav_type: apm::MavType, custom_mode: u32) -> String {
    use num_traits::FromPrimitive;
    let strip = |name: String, prefix: &str| name.trim_start_matches(prefix).to_string();
    let name = match autopilot {
        Autopilot::Ardupilot if mav_type == apm::MavType::MAV_TYPE_SUBMARINE => {
            apm::SubMode::from_u32(custom_mode).map(|m| strip(format!("{m:?}"), "SUB_MODE_"))
        }
        Autopilot::Ardupilot if is_copter(mav_type) => {
            apm::CopterMode::from_u32(custom_mode).map(|m| strip(format!("{m:?}"), "COPTER_MODE_"))
        }
        Autopilot::Px4 => {
            let main = (custom_mode >> 16) & 0xFF;
            let sub_mode = (custom_mode >> 24) & 0xFF;
            let auto = [
                (1, "READY"),
                (2, "TAKEOFF"),
                (3, "LOITER"),
                (4, "MISSION"),
                (5, "RTL"),
                (6, "LAND"),
                (8, "FOLLOW_TARGET"),
                (9, "PRECLAND"),
            ];
            match main {
                1 => Some("MANUAL".into()),
                2 => Some("ALTCTL".into()),
                3 => Some("POSCTL".into()),
                4 => Some(match auto.iter().find(|(k, _)| *k == sub_mode) {
                    Some((_, s)) => format!("AUTO.{s}"),
                    None => "AUTO".into(),
                }),
                5 => Some("ACRO".into()),
                6 => Some("OFFBOARD".into()),
                7 => Some("STABILIZED".into()),
                8 => Some("RATTITUDE".into()),
                _ => None,
            }
        }
        _ => None,
    };
    name.unwrap_or_else(|| format!("mode {custom_mode}"))
}

fn build_vehicle(sysid: u8, mut sys: System, mut notes: Vec<String>) -> MappedVehicle {
    sys.comps.iter_mut().for_each(CompClock::flush);
    let beat = sys.autopilot_beat().copied();
    let autopilot = beat.map_or(Autopilot::Unknown, |b| autopilot_of(b.autopilot));
    let mav_type = beat.map(|b| b.mav_type);
    let (ref_comp, clock) = reference_clock(&mut sys, beat);
    if clock.is_empty() && sys.has_data() {
        notes.push(format!(
            "no message of system {sysid} carries the vehicle clock (time_boot_ms/time_usec): times are the recording computer's clock"
        ));
    }
    if let Some((t, c)) = sys.frozen_at {
        notes.push(format!(
            "component {c} of system {sysid} rebooted (its clock stepped back) at record time {t:.3} s: only the messages before it are read; split the log to read the rest"
        ));
    }
    resolve_pending(&mut sys.groups, ref_comp, &clock);
    // ArduSub and pre-4.0 ArduPilot send PID_TUNING in deg/s with unnormalised terms.
    let legacy_pid = autopilot == Autopilot::Ardupilot
        && (mav_type == Some(apm::MavType::MAV_TYPE_SUBMARINE)
            || sys.sw_major.is_some_and(|m| m < 4));
    let has_pid = [S_PID_R_OUT, S_PID_P_OUT]
        .iter()
        .any(|&s| sys.slots.get(s).is_some_and(|x| !x.y.is_empty()));
    if legacy_pid && has_pid {
        notes.push("PID_TUNING of this firmware (ArduSub or ArduPilot before 4.0) is in deg/s with unnormalised P/I/D terms: rates converted to rad/s, its output not used as the moment command".into());
    }
    let stamps: Vec<Stamps> = std::mem::take(&mut sys.groups)
        .into_iter()
        .map(|g| Stamps::from(g.t))
        .collect();
    let (mut raw, sources) = pick_channels(&mut sys.slots, &stamps, legacy_pid);
    add_back_excitation(&mut raw, &sources, &mut notes);
    let to_vehicle = |recv: f64| recv - offset_near(&clock, recv).unwrap_or(0.0);
    let modes = mode_spans(&sys, beat, autopilot, &to_vehicle);
    raw.flight = flight_state(&sys, beat, &to_vehicle);
    let markers = if autopilot == Autopilot::Ardupilot && mav_type.is_some_and(is_copter) {
        systemid_markers(&modes)
    } else {
        Vec::new()
    };
    MappedVehicle {
        sysid: Some(sysid),
        autopilot,
        mav_type,
        raw,
        sources,
        modes,
        markers,
        params: sys.params,
        notes,
        clock,
    }
}

/// The clock reference — the autopilot component, else the component with most clock bins —
/// and its clock bins (taken out of the system).
fn reference_clock(sys: &mut System, beat: Option<Beat>) -> (Option<u8>, BTreeMap<i64, f64>) {
    let ref_comp = beat.map(|b| b.compid).or_else(|| {
        sys.comps
            .iter()
            .max_by_key(|c| (c.bins.len(), std::cmp::Reverse(c.compid)))
            .map(|c| c.compid)
    });
    let clock = ref_comp
        .and_then(|id| sys.comps.iter_mut().find(|c| c.compid == id))
        .map(|c| std::mem::take(&mut c.bins))
        .unwrap_or_default();
    (ref_comp, clock)
}

/// Resolves the times left open on reading (the offset needs the clock bins on both sides).
fn resolve_pending(groups: &mut [Group], ref_comp: Option<u8>, clock: &BTreeMap<i64, f64>) {
    let mut cache: Option<(i64, Option<f64>)> = None;
    for group in groups {
        for p in std::mem::take(&mut group.pending) {
            let t = if Some(p.compid) == ref_comp && p.own_s.is_finite() {
                p.own_s
            } else {
                let k = p.recv_s.floor() as i64;
                let off = match cache {
                    Some((ck, off)) if ck == k => off,
                    _ => {
                        let off = offset_near(clock, p.recv_s);
                        cache = Some((k, off));
                        off
                    }
                };
                p.recv_s - off.unwrap_or(0.0)
            };
            if let Some(x) = group.t.get_mut(p.pos as usize) {
                *x = t;
            }
        }
    }
}

/// Takes a slot's samples as a series, scaled, in time order. `stamps` are its group's: a slot
/// with a value in every row holds them (shared with the group's other such slots), another
/// takes the rows of its values.
fn series_of(slot: &mut Slot, stamps: &Stamps, scale: f64) -> Series {
    let y = std::mem::take(&mut slot.y);
    let t = match slot.rows.take() {
        None if y.len() == stamps.len() => stamps.clone(),
        None => Stamps::from(stamps.get(..y.len()).unwrap_or(&[]).to_vec()),
        Some(rows) => rows
            .iter()
            .map(|&r| stamps.get(r as usize).copied().unwrap_or(f64::NAN))
            .collect(),
    };
    let mut out = Series { t, y };
    if scale != 1.0 {
        out.y.iter_mut().for_each(|y| *y *= scale);
    }
    if !crate::signals::all_steps(&out.t, |a, b| a <= b) {
        let mut pairs: Vec<(f64, f64)> = out.t.iter().copied().zip(out.y.iter().copied()).collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let t: Vec<f64>;
        (t, out.y) = pairs.into_iter().unzip();
        out.t = t.into();
    }
    out
}

/// Each channel from the first source slot with data: the named value, then the candidates.
fn pick_channels(
    slots: &mut [Slot],
    stamps: &[Stamps],
    legacy_pid: bool,
) -> (RawSignals, ChannelSources) {
    let mut raw = RawSignals::default();
    let mut sources: ChannelSources = [None; Channel::COUNT];
    for c in Channel::ALL {
        let named = S_NAMED + c.index();
        let mut order: Vec<usize> = vec![named];
        order.extend_from_slice(candidates(c));
        for slot in order {
            let Some(s) = slots.get_mut(slot) else {
                continue;
            };
            if s.y.is_empty() {
                continue;
            }
            let is_pid_rate = matches!(
                slot,
                S_PID_R_DES | S_PID_R_ACH | S_PID_P_DES | S_PID_P_ACH | S_PID_Y_DES | S_PID_Y_ACH
            );
            let is_pid_out = matches!(slot, S_PID_R_OUT | S_PID_P_OUT | S_PID_Y_OUT);
            if is_pid_out && legacy_pid {
                continue;
            }
            let scale = if is_pid_rate && legacy_pid {
                std::f64::consts::PI / 180.0
            } else {
                1.0
            };
            let none = Stamps::default();
            let group = stamps.get(group_of(slot)).unwrap_or(&none);
            if let Some(slot) = raw.series.get_mut(c.index()) {
                *slot = Some(series_of(s, group, scale));
            }
            sources[c.index()] = Some(if slot >= S_YAW {
                YAW_SOURCE_INFO[slot - S_YAW]
            } else if slot >= S_NAMED {
                cs("NAMED_VALUE_FLOAT", 251, named_value_name(c))
            } else {
                SOURCE_INFO[slot]
            });
            break;
        }
    }
    (raw, sources)
}

/// ArduPilot's PID output excludes a mixer-level excitation: adds it back, held.
fn add_back_excitation(raw: &mut RawSignals, sources: &ChannelSources, notes: &mut Vec<String>) {
    for (cmd_c, exc_c) in [
        (Channel::RollCmd, Channel::RollExc),
        (Channel::PitchCmd, Channel::PitchExc),
        (Channel::YawCmd, Channel::YawExc),
    ] {
        let from_pid = sources[cmd_c.index()].is_some_and(|s| s.message == "PID_TUNING");
        let exc = raw.get(exc_c).cloned();
        if let (true, Some(exc)) = (from_pid, exc) {
            if let Some(cmd) = raw.series[cmd_c.index()].as_mut() {
                for (t, y) in cmd.t.iter().zip(cmd.y.iter_mut()) {
                    *y += hold_at(&exc, *t);
                }
                notes.push(format!(
                    "{} = PID_TUNING FF+P+I+D + {} (held): the PID output does not contain a mixer-level excitation",
                    cmd_c.name(),
                    named_value_name(exc_c)
                ));
            }
        }
    }
}

/// Flight modes from the autopilot's heartbeats, vehicle clock.
fn mode_spans(
    sys: &System,
    beat: Option<Beat>,
    autopilot: Autopilot,
    to_vehicle: &dyn Fn(f64) -> f64,
) -> Vec<ModeSpan> {
    let mut modes: Vec<ModeSpan> = Vec::new();
    let Some(b0) = beat else {
        return modes;
    };
    for b in sys.beats.iter().filter(|b| b.compid == b0.compid) {
        let t = to_vehicle(b.recv_s);
        match modes.last_mut() {
            Some(m) if m.custom_mode == b.custom_mode => m.end_s = t,
            other => {
                if let Some(m) = other {
                    m.end_s = t;
                }
                modes.push(ModeSpan {
                    name: mode_name(autopilot, b0.mav_type, b.custom_mode),
                    custom_mode: b.custom_mode,
                    start_s: t,
                    end_s: t,
                });
            }
        }
    }
    modes
}

/// The SYSTEMID-mode spans of an ArduCopter, as markers.
fn systemid_markers(modes: &[ModeSpan]) -> Vec<Marker> {
    modes
        .iter()
        .filter(|m| m.custom_mode == COPTER_MODE_SYSTEMID)
        .map(|m| Marker {
            axis: None,
            start_s: m.start_s,
            end_s: m.end_s,
            source: "HEARTBEAT custom_mode 25 (SYSTEMID)".into(),
        })
        .collect()
}

/// Flight state (METHOD §15) from the autopilot's heartbeats (`base_mode` armed bit, `type`) and
/// EXTENDED_SYS_STATE (`landed_state`, `vtol_state`).
fn flight_state(sys: &System, beat: Option<Beat>, to_vehicle: &dyn Fn(f64) -> f64) -> FlightState {
    use apm::{MavLandedState as L, MavVtolState as V};
    let mut f = FlightState::default();
    let Some(b0) = beat else {
        return f;
    };
    f.vehicle = vehicle_class(b0.mav_type);
    f.vehicle_source = Some(format!("HEARTBEAT type {:?}", b0.mav_type));
    let mut armed = StateTrack::default();
    for b in sys.beats.iter().filter(|b| b.compid == b0.compid) {
        armed.push(to_vehicle(b.recv_s), b.armed);
    }
    f.armed = armed.spans();
    f.sources.push("HEARTBEAT base_mode (armed bit)".into());
    let (mut air, mut mc) = (StateTrack::default(), StateTrack::default());
    for &(recv, landed, vtol) in &sys.ext_states {
        let t = to_vehicle(recv);
        if landed != L::MAV_LANDED_STATE_UNDEFINED {
            air.push(t, landed != L::MAV_LANDED_STATE_ON_GROUND);
        }
        if vtol != V::MAV_VTOL_STATE_UNDEFINED {
            mc.push(t, vtol == V::MAV_VTOL_STATE_MC);
        }
    }
    if !air.is_empty() {
        f.airborne = air.spans();
        f.sources.push("EXTENDED_SYS_STATE landed_state".into());
    }
    if !mc.is_empty() {
        f.vehicle = VehicleClass::Vtol;
        f.multicopter = mc.spans();
        f.sources.push("EXTENDED_SYS_STATE vtol_state".into());
    }
    f
}

/// The value of `s` held at `t` (its first value before it starts).
fn hold_at(s: &Series, t: f64) -> f64 {
    let i = s.t.partition_point(|&x| x <= t);
    match i.checked_sub(1).and_then(|j| s.y.get(j)) {
        Some(&v) => v,
        None => s.y.first().copied().unwrap_or(0.0),
    }
}

// ---------------------------------------------------------------------------------------------
// Rates

/// Samples per radian of closed-loop bandwidth a loop needs: `f_s >= 20 * omega / (2 pi)`, the
/// rule of thumb for a sampled loop to follow its continuous design (Franklin, Powell and
/// Workman, *Digital Control of Dynamic Systems*, ch. 11: sample at 20 times the bandwidth).
pub const SAMPLES_PER_BANDWIDTH: f64 = 20.0;

/// The natural frequencies of the reference models a tuning run uses, which fix the stream
/// rates it needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateNeeds {
    /// Inner (rate) loop reference-model ω, rad/s.
    pub inner_omega: f64,
    /// Outer (attitude) loop reference-model ω, rad/s.
    pub outer_omega: f64,
}

impl Default for RateNeeds {
    /// METHOD §2 defaults: inner 20 rad/s, outer 10 rad/s.
    fn default() -> RateNeeds {
        RateNeeds {
            inner_omega: 20.0,
            outer_omega: 10.0,
        }
    }
}

impl RateNeeds {
    /// Lowest stream rate for the inner loop, Hz.
    pub fn inner_hz(&self) -> Hertz {
        SAMPLES_PER_BANDWIDTH * self.inner_omega / std::f64::consts::TAU
    }
    /// Lowest stream rate for the outer loop, Hz.
    pub fn outer_hz(&self) -> Hertz {
        SAMPLES_PER_BANDWIDTH * self.outer_omega / std::f64::consts::TAU
    }
}

/// One channel's stream rate and what it is good for.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelRate {
    /// The channel.
    pub channel: Channel,
    /// The message that fed it, where known.
    pub source: Option<ChannelSource>,
    /// Samples.
    pub samples: usize,
    /// 1 / median sample interval, Hz (None below 2 samples).
    pub rate_hz: Option<Hertz>,
    /// The inner-loop regression reads this channel (rates, commands, excitation).
    pub inner_needed: bool,
    /// The outer-loop regression reads this channel (also the angles).
    pub outer_needed: bool,
    /// Fast enough for the inner loop.
    pub inner_ok: bool,
    /// Fast enough for the outer loop.
    pub outer_ok: bool,
}

/// Per-channel rates against the needs of both loops.
#[derive(Clone, Debug, PartialEq)]
pub struct RateReport {
    /// The reference models judged against.
    pub needs: RateNeeds,
    /// Autopilot (for the advice).
    pub autopilot: Autopilot,
    /// Every channel the log has, plus the required ones it lacks.
    pub channels: Vec<ChannelRate>,
}

fn inner_channel(c: Channel) -> bool {
    matches!(
        c,
        Channel::RollRate
            | Channel::PitchRate
            | Channel::RollCmd
            | Channel::PitchCmd
            | Channel::RollExc
            | Channel::PitchExc
    )
}

fn outer_channel(c: Channel) -> bool {
    inner_channel(c) || matches!(c, Channel::Roll | Channel::Pitch)
}

/// The usual MAVLink source of a channel when the reader did not say.
fn default_source(c: Channel, ap: Autopilot) -> ChannelSource {
    match c {
        Channel::Roll | Channel::Pitch | Channel::RollRate | Channel::PitchRate => {
            cs("ATTITUDE", 30, "")
        }
        Channel::RollSp | Channel::PitchSp | Channel::RollRateSp | Channel::PitchRateSp => {
            cs("ATTITUDE_TARGET", 83, "")
        }
        Channel::RollCmd | Channel::PitchCmd if ap == Autopilot::Ardupilot => {
            cs("PID_TUNING", 194, "")
        }
        Channel::RollCmd | Channel::PitchCmd => cs("ACTUATOR_CONTROL_TARGET", 140, ""),
        Channel::RollExc | Channel::PitchExc | Channel::YawExc => cs("NAMED_VALUE_FLOAT", 251, ""),
        Channel::Yaw | Channel::YawRate => cs("ATTITUDE", 30, ""),
        Channel::YawSp | Channel::YawRateSp => cs("ATTITUDE_TARGET", 83, ""),
        Channel::YawCmd if ap == Autopilot::Ardupilot => cs("PID_TUNING", 194, ""),
        Channel::YawCmd => cs("ACTUATOR_CONTROL_TARGET", 140, ""),
    }
}

/// Judges every channel's stream rate against what each loop needs.
///
/// A channel is fast enough for a loop when `1 / median interval >= RateNeeds::*_hz()`. The
/// inner loop reads the rates, the commands and the excitation; the outer loop those plus the
/// angles (METHOD §5, §7). An absent excitation is not required (the instrument may be the
/// input); absent rates or commands are listed with no rate. `sources` names the message of
/// each channel (from [`MappedVehicle::sources`]); without it the usual one is assumed.
pub fn rate_report(
    raw: &RawSignals,
    autopilot: Autopilot,
    needs: RateNeeds,
    sources: Option<&ChannelSources>,
) -> RateReport {
    let (inner_hz, outer_hz) = (needs.inner_hz(), needs.outer_hz());
    let mut channels = Vec::new();
    let mut medians = crate::signals::Medians::default();
    for c in Channel::ALL {
        let s = raw.get(c);
        let is_exc = matches!(c, Channel::RollExc | Channel::PitchExc);
        let (inner_needed, outer_needed) = (inner_channel(c), outer_channel(c));
        if s.is_none() && (is_exc || !outer_needed) {
            continue;
        }
        let rate_hz = s
            .and_then(|s| medians.of(s))
            .filter(|d| *d > 0.0)
            .map(|d| 1.0 / d);
        let r = rate_hz.unwrap_or(0.0);
        channels.push(ChannelRate {
            channel: c,
            source: sources
                .and_then(|x| x.get(c.index()).copied().flatten())
                .or_else(|| s.map(|_| default_source(c, autopilot))),
            samples: s.map_or(0, Series::len),
            rate_hz,
            inner_needed,
            outer_needed,
            inner_ok: r >= inner_hz,
            outer_ok: r >= outer_hz,
        });
    }
    RateReport {
        needs,
        autopilot,
        channels,
    }
}

impl RateReport {
    /// True when every channel the inner loop reads is fast enough.
    pub fn inner_ok(&self) -> bool {
        self.channels
            .iter()
            .filter(|c| c.inner_needed)
            .all(|c| c.inner_ok)
    }

    /// True when every channel the outer loop reads is fast enough.
    pub fn outer_ok(&self) -> bool {
        self.channels
            .iter()
            .filter(|c| c.outer_needed)
            .all(|c| c.outer_ok)
    }

    fn refusal(&self, inner: bool) -> Option<String> {
        let (need, omega, name) = if inner {
            (
                self.needs.inner_hz(),
                self.needs.inner_omega,
                "inner (rate)",
            )
        } else {
            (
                self.needs.outer_hz(),
                self.needs.outer_omega,
                "outer (attitude)",
            )
        };
        let slow: Vec<&ChannelRate> = self
            .channels
            .iter()
            .filter(|c| {
                if inner {
                    c.inner_needed && !c.inner_ok
                } else {
                    c.outer_needed && !c.outer_ok
                }
            })
            .collect();
        if slow.is_empty() {
            return None;
        }
        let mut s = format!(
            "the {name} loop cannot be tuned from these signals: its reference model (ω = {omega} rad/s) needs every signal it reads at {need:.0} Hz or more ({SAMPLES_PER_BANDWIDTH} samples per radian of bandwidth), and "
        );
        for (i, c) in slow.iter().enumerate() {
            if i > 0 {
                s.push_str(", ");
            }
            let src = c
                .source
                .map(|x| {
                    format!(
                        " ({}{}{})",
                        x.message,
                        if x.field.is_empty() { "" } else { "." },
                        x.field
                    )
                })
                .unwrap_or_default();
            match c.rate_hz {
                Some(r) => {
                    let _ = write!(s, "{}{src} streams at {r:.1} Hz", c.channel.name());
                }
                None if c.samples == 0 => {
                    let usual = default_source(c.channel, self.autopilot);
                    let _ = write!(
                        s,
                        "{} is missing (stream {} or NAMED_VALUE_FLOAT {})",
                        c.channel.name(),
                        usual.message,
                        named_value_name(c.channel)
                    );
                }
                None => {
                    let _ = write!(s, "{}{src} has {} sample(s)", c.channel.name(), c.samples);
                }
            }
        }
        s.push_str(". ");
        s.push_str(&self.advice(need, &slow));
        Some(s)
    }

    /// The explanation for refusing the inner loop, or None when its signals suffice.
    pub fn inner_refusal(&self) -> Option<String> {
        self.refusal(true)
    }

    /// The explanation for refusing the outer loop, or None when its signals suffice.
    pub fn outer_refusal(&self) -> Option<String> {
        self.refusal(false)
    }

    /// How to raise the rates of the given slow channels.
    fn advice(&self, need: f64, slow: &[&ChannelRate]) -> String {
        let interval_us = (1e6 / need.max(1.0)).floor() as u64;
        let mut msgs: Vec<(&str, u32)> = slow
            .iter()
            .filter_map(|c| c.source.map(|s| (s.message, s.msgid)))
            .collect();
        msgs.sort();
        msgs.dedup();
        let ids: Vec<String> = msgs.iter().map(|(m, id)| format!("{m} = {id}")).collect();
        let set_interval = format!(
            "send MAV_CMD_SET_MESSAGE_INTERVAL (511) with param1 = the message id ({}) and param2 = {interval_us} µs",
            if ids.is_empty() {
                "see the MAVLink common set".to_string()
            } else {
                ids.join(", ")
            }
        );
        let mut s = String::from("To raise it: ");
        match self.autopilot {
            Autopilot::Ardupilot => {
                let _ = write!(
                    s,
                    "on ArduPilot, ATTITUDE and PID_TUNING are in the EXTRA1 stream: set SRn_EXTRA1 (n = the MAVLink port: 0 USB, 1 TELEM1, 2 TELEM2…) to {need:.0} or more, PID_TUNING also needs GCS_PID_MASK = 3 (roll, pitch); ArduPilot caps SRn_* at 50 Hz, so for more {set_interval}, on a link that can carry it (USB, Ethernet, a companion computer's UART at 921600 baud); NAMED_VALUE_FLOAT values come from a Lua script (gcs:send_named_float), whose update period must be {:.1} ms or less",
                    1e3 / need.max(1.0)
                );
            }
            Autopilot::Px4 => {
                let _ = write!(
                    s,
                    "on PX4, {set_interval}, or in the shell `mavlink stream -d <port> -s <MESSAGE> -r {need:.0}`; use an Onboard or Config link mode (MAV_n_MODE) on USB or a fast UART and raise MAV_n_RATE"
                );
            }
            Autopilot::Unknown => {
                let _ = write!(
                    s,
                    "{set_interval} (ArduPilot: the SRn_* stream-rate parameters, 50 Hz at most; PX4: `mavlink stream -s <MESSAGE> -r {need:.0}`)"
                );
            }
        }
        s.push('.');
        s
    }

    /// One line per problem, for `LogData.warnings`: each loop whose signals are too slow,
    /// with the rates and how to raise them.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let outer = self.outer_refusal();
        if let Some(r) = self.inner_refusal() {
            // An outer refusal names the same slow streams; give the fuller one first.
            w.push(r);
        }
        if let Some(r) = outer {
            w.push(r);
        }
        w
    }

    /// A table line per channel: name, source, samples, rate, inner/outer verdict.
    pub fn table(&self) -> String {
        let mut s = format!(
            "channel        source                      samples     rate   inner ≥{:.0} Hz  outer ≥{:.0} Hz\n",
            self.needs.inner_hz(),
            self.needs.outer_hz()
        );
        for c in &self.channels {
            let src = c.source.map_or("-".to_string(), |x| x.message.to_string());
            let rate = c.rate_hz.map_or("-".to_string(), |r| format!("{r:.1} Hz"));
            let verdict = |needed: bool, ok: bool| match (needed, ok) {
                (false, _) => "-",
                (true, true) => "ok",
                (true, false) => "too slow",
            };
            let _ = writeln!(
                s,
                "{:<14} {:<27} {:>7} {:>9}   {:<13} {}",
                c.channel.name(),
                src,
                c.samples,
                rate,
                verdict(c.inner_needed, c.inner_ok),
                verdict(c.outer_needed, c.outer_ok)
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_values_fit_mavlink_and_round_trip() {
        for (name, c) in NAMED_VALUES {
            assert!(
                name.len() <= 10,
                "{name} does not fit NAMED_VALUE_FLOAT.name"
            );
            assert_eq!(channel_of_named_value(name), Some(c));
            assert_eq!(named_value_name(c), name);
        }
        assert_eq!(channel_of_named_value("RollPitch"), None);
        // the bytes as sent: up to the first NUL, what follows it ignored
        for (name, c) in NAMED_VALUES {
            let mut b = [0u8; 10];
            b[..8].copy_from_slice(name.as_bytes());
            assert_eq!(channel_of_named_bytes(&b), Some(c));
            b[9] = 0xFF;
            assert_eq!(channel_of_named_bytes(&b), Some(c));
            b[8] = b'X';
            assert_eq!(channel_of_named_bytes(&b), None);
            assert_eq!(channel_of_named_bytes(&b[..7]), None);
            assert_eq!(channel_of_named_bytes(&b[..8]), Some(c));
        }
        assert_eq!(channel_of_named_bytes(b"VRFT_EX\0R\0"), None);
    }

    fn beat(autopilot: apm::MavAutopilot) -> MavMessage {
        MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: apm::MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: apm::MavModeFlag::empty(),
            system_status: apm::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn attitude(time_boot_ms: u32, roll: f32) -> MavMessage {
        let v = time_boot_ms as f32 * 1e-4;
        MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
            time_boot_ms,
            roll,
            pitch: v,
            yaw: 2.0 * v,
            rollspeed: 3.0 * v,
            pitchspeed: 4.0 * v,
            yawspeed: 5.0 * v,
        })
    }

    #[test]
    fn the_channels_of_one_message_hold_one_time_vector_and_are_retimed_exactly() {
        let mut m = MavlinkMapper::new(None);
        // before the autopilot's heartbeat: stamped on resolution, by its own time
        m.push(1, 1, &attitude(0, 0.5), 1000.25);
        m.push(
            1,
            1,
            &beat(apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA),
            1000.5,
        );
        let mut offsets = vec![1000.25 - 0.0];
        for k in 1..10u32 {
            let r = 1000.25 + f64::from(k) * 0.004 + [0.03, 0.01, 0.02][k as usize % 3];
            let roll = if k == 5 { f32::NAN } else { 0.5 };
            m.push(1, 1, &attitude(4 * k, roll), r);
            offsets.push(r - f64::from(4 * k) / 1e3);
        }
        // another component's message (a companion computer): record time less the
        // autopilot's smallest offset
        let late = 1000.25 + 0.07;
        m.push(1, 191, &attitude(999_000, 0.5), late);
        let v = m.finish(None).unwrap();
        let get = |c: Channel| v.raw.get(c).unwrap();
        let own: Vec<f64> = (0..10).map(|k| f64::from(4 * k) / 1e3).collect();
        let min_off = offsets.iter().copied().fold(f64::INFINITY, f64::min);
        let mut all = own.clone();
        all.push(late - min_off);
        let pitch = get(Channel::Pitch);
        assert_eq!(pitch.t, all);
        for c in [
            Channel::PitchRate,
            Channel::Yaw,
            Channel::RollRate,
            Channel::YawRate,
        ] {
            assert!(get(c).t.same(&pitch.t), "{c:?} has its own time vector");
            assert_eq!(get(c).y.len(), 11);
        }
        // the roll missing at row 5 has the other rows' stamps, its own vector
        let roll = get(Channel::Roll);
        assert!(!roll.t.same(&pitch.t));
        let mut want = all.clone();
        want.remove(5);
        assert_eq!(roll.t, want);
        assert_eq!(roll.y, vec![0.5; 10]);
        assert_eq!(
            get(Channel::RollRate).y[3],
            f64::from(3.0 * (12.0f32 * 1e-4))
        );
    }

    #[test]
    fn required_rates_follow_the_reference_models() {
        let n = RateNeeds::default();
        // 20 * 20 / 2π and 20 * 10 / 2π
        assert!((n.inner_hz() - 63.661977).abs() < 1e-5);
        assert!((n.outer_hz() - 31.830989).abs() < 1e-5);
    }

    fn series_at(hz: f64, n: usize) -> Series {
        let mut s = Series::default();
        for k in 0..n {
            s.push(100.0 + k as f64 / hz, 0.0);
        }
        s
    }

    #[test]
    fn fifty_hz_telemetry_tunes_the_outer_loop_only() {
        let mut raw = RawSignals::default();
        for c in Channel::TUNED {
            *raw.series_mut(c) = series_at(50.0, 200);
        }
        let r = rate_report(&raw, Autopilot::Ardupilot, RateNeeds::default(), None);
        assert!(!r.inner_ok());
        assert!(r.outer_ok());
        let why = r.inner_refusal().unwrap_or_default();
        assert!(
            why.contains("roll_rate (ATTITUDE) streams at 50.0 Hz"),
            "{why}"
        );
        assert!(why.contains("SRn_EXTRA1") && why.contains("MAV_CMD_SET_MESSAGE_INTERVAL"));
        assert!(why.contains("15707 µs"), "{why}"); // 1e6 / 63.66 Hz
        assert_eq!(r.outer_refusal(), None);
        assert_eq!(r.warnings().len(), 1);
        // 250 Hz passes both.
        for c in Channel::ALL {
            if raw.get(c).is_some() {
                *raw.series_mut(c) = series_at(250.0, 500);
            }
        }
        let r = rate_report(&raw, Autopilot::Px4, RateNeeds::default(), None);
        assert!(r.inner_ok() && r.outer_ok() && r.warnings().is_empty());
    }

    #[test]
    fn a_missing_command_refuses_both_loops() {
        let mut raw = RawSignals::default();
        *raw.series_mut(Channel::Roll) = series_at(250.0, 100);
        let r = rate_report(&raw, Autopilot::Unknown, RateNeeds::default(), None);
        assert!(!r.inner_ok() && !r.outer_ok());
        assert!(r.inner_refusal().unwrap_or_default().contains(
            "roll_cmd is missing (stream ACTUATOR_CONTROL_TARGET or NAMED_VALUE_FLOAT VRFT_CMR)"
        ));
    }

    #[test]
    fn clock_offset_takes_the_least_delayed_message_nearby() {
        let mut bins = BTreeMap::new();
        bins.insert(100, 50.2);
        bins.insert(101, 50.1);
        bins.insert(200, 40.0);
        assert_eq!(offset_near(&bins, 100.5), Some(50.1));
        assert_eq!(offset_near(&bins, 150.0), Some(50.1)); // nearest bin 101 (49 s) vs 200 (50 s)
        assert_eq!(offset_near(&bins, 195.0), Some(40.0));
        assert_eq!(offset_near(&BTreeMap::new(), 1.0), None);
    }

    #[test]
    fn mode_names() {
        use apm::MavType as T;
        assert_eq!(
            mode_name(Autopilot::Ardupilot, T::MAV_TYPE_QUADROTOR, 25),
            "SYSTEMID"
        );
        assert_eq!(
            mode_name(Autopilot::Ardupilot, T::MAV_TYPE_HEXAROTOR, 21),
            "SMART_RTL"
        );
        assert_eq!(
            mode_name(Autopilot::Ardupilot, T::MAV_TYPE_SUBMARINE, 19),
            "MANUAL"
        );
        assert_eq!(
            mode_name(Autopilot::Px4, T::MAV_TYPE_QUADROTOR, 3 << 16),
            "POSCTL"
        );
        assert_eq!(
            mode_name(Autopilot::Px4, T::MAV_TYPE_QUADROTOR, (4 << 16) | (4 << 24)),
            "AUTO.MISSION"
        );
        assert_eq!(
            mode_name(Autopilot::Unknown, T::MAV_TYPE_QUADROTOR, 7),
            "mode 7"
        );
        assert_eq!(vehicle_class_of_code(2), VehicleClass::Multicopter);
        assert_eq!(vehicle_class_of_code(1), VehicleClass::Plane);
        assert_eq!(vehicle_class_of_code(12), VehicleClass::Sub);
        assert_eq!(vehicle_class_of_code(22), VehicleClass::Vtol);
        assert_eq!(vehicle_class_of_code(250), VehicleClass::Unknown);
    }
}
