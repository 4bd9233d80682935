//! The PX4 topic → canonical channel mapping (METHOD §1), shared by the ULog reader and the MCAP
//! reader (px4_msgs over ROS 2). A reader decodes each message and hands the mapper the topic
//! name, the message time and a field look-up; the mapper keeps only what vrft needs.
//!
//! | topic | fields | channels |
//! |---|---|---|
//! | `vehicle_attitude` | `q[0..4]` (w, x, y, z) | roll, pitch, yaw (ZYX Euler) |
//! | `vehicle_attitude_setpoint` | `q_d[0..4]` (older: `roll_body`, `pitch_body`, `yaw_body`) | roll_sp, pitch_sp, yaw_sp |
//! | `vehicle_angular_velocity` | `xyz[0..3]` | roll_rate, pitch_rate, yaw_rate |
//! | `vehicle_rates_setpoint` | `roll`, `pitch`, `yaw` | roll_rate_sp, pitch_rate_sp, yaw_rate_sp |
//! | `vehicle_torque_setpoint` | `xyz[0..3]` | roll_cmd, pitch_cmd, yaw_cmd |
//! | `actuator_controls_0` (older) | `control[0..3]` | roll_cmd, pitch_cmd, yaw_cmd |
//! | `vrft_excitation` (written by `vrft sim`) | `roll`, `pitch`, `yaw` | roll_exc, pitch_exc, yaw_exc |
//! | `autotune_attitude_control_status` | `state` | [`Marker`]s (roll / pitch excitation spans; yaw spans apart) |
//!
//! Older logs without `vehicle_angular_velocity` take the rates from `vehicle_attitude`
//! (`rollspeed`, `pitchspeed`, `yawspeed`) or `sensor_combined` (`gyro_rad[0..3]`), in that
//! order. The yaw channels are optional: each is taken where its field is present and finite.
//!
//! Multi-instance topics: a format that knows instances ([`Px4InstanceMapper`]) keeps one
//! collection per instance and picks one instance per topic at the end: the one asked for when
//! that topic has it, else instance 0, else the instance with the most messages.
//!
//! The controller the log flew with is in [`Px4ControllerParams`].

use std::collections::BTreeMap;

use super::mavlink_map::vehicle_class_of_code;
use super::Marker;
use crate::signals::flight::{FlightState, StateTrack, VehicleClass};
use crate::signals::{Axis, Channel, RawSignals, Series};

use axes::Axes;

mod axes;
mod lent;
use crate::units::Hertz;
use crate::vrft::controller::Gains;

/// Strips a ROS 2 prefix (`/fmu/out/`, `/fmu/in/`, any leading `/…/`) and a version suffix
/// (`_v1`, `_v2`…) from a topic name: `/fmu/out/vehicle_attitude_v1` → `vehicle_attitude`.
pub fn base_topic(topic: &str) -> &str {
    let t = topic.rsplit('/').next().unwrap_or(topic);
    if let Some(pos) = t.rfind("_v") {
        let tail = &t[pos + 2..];
        if !tail.is_empty() && tail.bytes().all(|b| b.is_ascii_digit()) {
            return &t[..pos];
        }
    }
    t
}

/// Yaw (heading, ZYX Euler, PX4's convention) of a quaternion (w, x, y, z), in (−π, π].
#[inline]
pub fn quat_to_yaw(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    crate::signals::wrap_pi((2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)))
}

/// Roll and pitch (ZYX Euler, PX4's convention) of a unit quaternion (w, x, y, z).
#[inline]
pub fn quat_to_roll_pitch(q: [f64; 4]) -> (f64, f64) {
    let [w, x, y, z] = q;
    let n = (w * w + x * x + y * y + z * z).sqrt();
    let (w, x, y, z) = if n > 0.0 {
        (w / n, x / n, y / n, z / n)
    } else {
        (1.0, 0.0, 0.0, 0.0)
    };
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// The unit quaternion (w, x, y, z) of a ZYX Euler attitude (roll, pitch, yaw), the inverse of
/// [`quat_to_roll_pitch`] for |pitch| < π/2.
pub fn roll_pitch_yaw_to_quat(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// The topics the mapper reads, one slot each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Src {
    Attitude,
    AttitudeSp,
    AngularVelocity,
    RatesSp,
    Torque,
    ActuatorControls,
    SensorCombined,
    Excitation,
    Autotune,
    Status,
    LandDetected,
}

const N_SRC: usize = 11;

impl Src {
    const ALL: [Src; N_SRC] = [
        Src::Attitude,
        Src::AttitudeSp,
        Src::AngularVelocity,
        Src::RatesSp,
        Src::Torque,
        Src::ActuatorControls,
        Src::SensorCombined,
        Src::Excitation,
        Src::Autotune,
        Src::Status,
        Src::LandDetected,
    ];

    fn of(topic: &str) -> Option<Src> {
        Some(match base_topic(topic) {
            "vehicle_attitude" => Src::Attitude,
            "vehicle_attitude_setpoint" => Src::AttitudeSp,
            "vehicle_angular_velocity" => Src::AngularVelocity,
            "vehicle_rates_setpoint" => Src::RatesSp,
            "vehicle_torque_setpoint" => Src::Torque,
            "actuator_controls_0" => Src::ActuatorControls,
            "sensor_combined" => Src::SensorCombined,
            VRFT_EXCITATION_TOPIC => Src::Excitation,
            "autotune_attitude_control_status" => Src::Autotune,
            "vehicle_status" => Src::Status,
            "vehicle_land_detected" => Src::LandDetected,
            _ => return None,
        })
    }

    fn topic(self) -> &'static str {
        match self {
            Src::Attitude => "vehicle_attitude",
            Src::AttitudeSp => "vehicle_attitude_setpoint",
            Src::AngularVelocity => "vehicle_angular_velocity",
            Src::RatesSp => "vehicle_rates_setpoint",
            Src::Torque => "vehicle_torque_setpoint",
            Src::ActuatorControls => "actuator_controls_0",
            Src::SensorCombined => "sensor_combined",
            Src::Excitation => VRFT_EXCITATION_TOPIC,
            Src::Autotune => "autotune_attitude_control_status",
            Src::Status => "vehicle_status",
            Src::LandDetected => "vehicle_land_detected",
        }
    }
}

/// A topic the mapper reads, resolved once ([`Px4Mapper::topic`]) so that a reader with many
/// messages does not match names per message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Px4Topic(Src);

impl Px4Topic {
    /// True for the topics that feed series (every one but the status, landing and autotune
    /// topics, which feed state tracks and markers): a reader that splits a log over threads
    /// maps these in parts and joins them with [`Px4InstanceMapper::prepend_series`].
    pub(crate) fn is_series(self) -> bool {
        !matches!(self.0, Src::Autotune | Src::Status | Src::LandDetected)
    }
}

/// A part of one topic's final columns, lent to one of the two mappers of a split read so
/// that each writes its samples in place and the join copies nothing ([`lend`]).
pub(crate) struct LentPart(Box<axes::Lent>);

/// The head's and the tail's parts of one topic's columns, room for `head` and `tail`
/// messages; None when the memory cannot be had. Each mapper of the split takes its part
/// ([`Px4InstanceMapper::take_part`]); joined with [`Px4InstanceMapper::prepend_series`] (or
/// [`Px4Mapper::append_series`]) the two parts become the columns without a copy, whatever
/// did not fit being added behind.
pub(crate) fn lend(head: usize, tail: usize) -> Option<(LentPart, LentPart)> {
    let (h, t) = axes::lend(head, tail)?;
    Some((LentPart(h), LentPart(t)))
}

/// `other`'s series put in front of `d`'s (`other_first`) or behind them, `d`'s other fields
/// kept and the counts added; false when the memory cannot be had.
fn join_series(d: &mut TopicData, other: TopicData, other_first: bool) -> bool {
    fn pick<T>(mine: T, other: T, other_first: bool) -> (T, T) {
        if other_first {
            (other, mine)
        } else {
            (mine, other)
        }
    }
    let join = |mine: &mut Axes, other: Axes| {
        let (h, t) = pick(std::mem::take(mine), other, other_first);
        Axes::joined(h, t).map(|j| *mine = j).is_some()
    };
    let ok = join(&mut d.axes, other.axes) && join(&mut d.speed, other.speed);
    d.count += other.count;
    ok
}

/// The topic `vrft sim` writes its injected excitation to (fields `roll`, `pitch`, normalised
/// moment), read back as `roll_exc`, `pitch_exc`.
pub const VRFT_EXCITATION_TOPIC: &str = "vrft_excitation";

/// What one topic (of one instance) gave.
#[derive(Clone, Debug, Default)]
struct TopicData {
    /// The topic's (roll, pitch) pair and its yaw component (heading, yaw rate, yaw moment,
    /// yaw excitation).
    axes: Axes,
    /// `vehicle_attitude` only: `rollspeed`, `pitchspeed` and `yawspeed` (older logs).
    speed: Axes,
    /// `autotune_attitude_control_status` only: (time, state) at each change of state, plus
    /// the last message.
    states: Vec<(f64, u8)>,
    /// `vehicle_status`: armed; `vehicle_land_detected`: airborne.
    track: StateTrack,
    /// `vehicle_status` only: in multicopter flight (rotary wing, not transitioning).
    rotary: StateTrack,
    /// `vehicle_status` only: `system_type` (MAV_TYPE), `is_vtol`, `vehicle_type`.
    kind: Option<(Option<u8>, bool, Option<u8>)>,
    /// Messages taken.
    count: u64,
}

impl TopicData {
    fn is_empty(&self) -> bool {
        self.axes.pair_is_empty()
            && self.speed.pair_is_empty()
            && self.states.is_empty()
            && self.track.is_empty()
    }
}

/// PX4's `vehicle_status.arming_state`: ARMED is 2 in every version (older firmware also has
/// ARMED_ERROR, 3).
fn px4_armed(state: f64) -> bool {
    state == 2.0 || state == 3.0
}

/// Collects PX4 messages into canonical series.
#[derive(Clone, Debug, Default)]
pub struct Px4Mapper {
    topics: [TopicData; N_SRC],
    /// `ver_sw_release` of the firmware, when the log says (selects the autotune state numbers).
    release: Option<u32>,
}

/// The field names of [`Px4Mapper::FIELDS`].
const N_FIELDS: usize = 34;
const FIELDS: [&str; N_FIELDS] = [
    "state",
    "arming_state",
    "system_type",
    "vehicle_type",
    "is_rotary_wing",
    "is_vtol",
    "in_transition_mode",
    "landed",
    "q[0]",
    "q[1]",
    "q[2]",
    "q[3]",
    "q_d[0]",
    "q_d[1]",
    "q_d[2]",
    "q_d[3]",
    "roll_body",
    "pitch_body",
    "rollspeed",
    "pitchspeed",
    "xyz[0]",
    "xyz[1]",
    "roll",
    "pitch",
    "control[0]",
    "control[1]",
    "gyro_rad[0]",
    "gyro_rad[1]",
    "yaw_body",
    "yawspeed",
    "xyz[2]",
    "yaw",
    "control[2]",
    "gyro_rad[2]",
];

/// Equality of two texts, at compile time.
const fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// Index of `name` in [`FIELDS`]; a name not in it fails the build. Called only inside
/// `const` blocks ([`at!`]), so the `panic!` is a compile error, never a run-time one.
const fn field_index(name: &str) -> usize {
    let mut i = 0;
    while i < N_FIELDS {
        if same(FIELDS[i], name) {
            return i;
        }
        i += 1;
    }
    panic!("a field the mapping asks for is missing from FIELDS")
}

/// The index in [`FIELDS`] of a field name, resolved when the code is built.
macro_rules! at {
    ($name:literal) => {
        const { field_index($name) }
    };
}

const Q: [usize; 4] = [at!("q[0]"), at!("q[1]"), at!("q[2]"), at!("q[3]")];
const Q_D: [usize; 4] = [at!("q_d[0]"), at!("q_d[1]"), at!("q_d[2]"), at!("q_d[3]")];

/// One message's fields, each asked by its index in [`Px4Mapper::FIELDS`] (None: the message
/// has no such field). A closure `Fn(usize) -> Option<f64>` is one; a reader's own type with
/// an `#[inline(always)]` method has each read put in place in the mapping.
pub trait Fields {
    /// The value of field `i`.
    fn field(&self, i: usize) -> Option<f64>;
}

impl<F: Fn(usize) -> Option<f64>> Fields for F {
    #[inline(always)]
    fn field(&self, i: usize) -> Option<f64> {
        self(i)
    }
}

const XYZ: [usize; 3] = [at!("xyz[0]"), at!("xyz[1]"), at!("xyz[2]")];
const RPY: [usize; 3] = [at!("roll"), at!("pitch"), at!("yaw")];
const CONTROL: [usize; 3] = [at!("control[0]"), at!("control[1]"), at!("control[2]")];
const GYRO: [usize; 3] = [at!("gyro_rad[0]"), at!("gyro_rad[1]"), at!("gyro_rad[2]")];
const SPEED: [usize; 3] = [at!("rollspeed"), at!("pitchspeed"), at!("yawspeed")];

#[inline(always)]
fn get4(msg: &impl Fields, names: &[usize; 4]) -> Option<[f64; 4]> {
    Some([
        msg.field(names[0])?,
        msg.field(names[1])?,
        msg.field(names[2])?,
        msg.field(names[3])?,
    ])
}

/// A finite value, or None.
#[inline]
fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|v| v.is_finite())
}

/// The pair when both values are there.
#[inline]
fn both(a: Option<f64>, b: Option<f64>) -> Option<[f64; 2]> {
    Some([a?, b?])
}

/// A (roll, pitch) pair and its yaw from three fields of a message, asked in order.
#[inline(always)]
fn push3(axes: &mut Axes, t: f64, msg: &impl Fields, [r, p, y]: [usize; 3]) {
    let pair = both(msg.field(r), msg.field(p));
    axes.push(t, pair, finite(msg.field(y)));
}

/// Each kind of channel (its roll, pitch and yaw channels) and the topics it may come from, in
/// the order [`Px4Mapper::finish`] prefers them: the topic, whether it is `vehicle_attitude`'s
/// older `rollspeed`/`pitchspeed`/`yawspeed`, and the roll, pitch and yaw fields.
type SourceList = &'static [(Src, bool, [&'static str; 3])];
const SOURCES: [([Channel; 3], SourceList); 6] = [
    (
        [Channel::Roll, Channel::Pitch, Channel::Yaw],
        &[(Src::Attitude, false, ["q", "q", "q"])],
    ),
    (
        [Channel::RollSp, Channel::PitchSp, Channel::YawSp],
        &[(Src::AttitudeSp, false, ["q_d", "q_d", "q_d"])],
    ),
    (
        [
            Channel::RollRateSp,
            Channel::PitchRateSp,
            Channel::YawRateSp,
        ],
        &[(Src::RatesSp, false, ["roll", "pitch", "yaw"])],
    ),
    (
        [Channel::RollExc, Channel::PitchExc, Channel::YawExc],
        &[(Src::Excitation, false, ["roll", "pitch", "yaw"])],
    ),
    (
        [Channel::RollRate, Channel::PitchRate, Channel::YawRate],
        &[
            (Src::AngularVelocity, false, ["xyz[0]", "xyz[1]", "xyz[2]"]),
            (Src::Attitude, true, ["rollspeed", "pitchspeed", "yawspeed"]),
            (
                Src::SensorCombined,
                false,
                ["gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"],
            ),
        ],
    ),
    (
        [Channel::RollCmd, Channel::PitchCmd, Channel::YawCmd],
        &[
            (Src::Torque, false, ["xyz[0]", "xyz[1]", "xyz[2]"]),
            (
                Src::ActuatorControls,
                false,
                ["control[0]", "control[1]", "control[2]"],
            ),
        ],
    ),
];

/// The axis an autotune state excites, given the (roll, pitch) states of the numbering in
/// use; None for the other states.
pub(crate) fn roll_or_pitch<T: PartialEq>(s: T, (roll, pitch): (T, T)) -> Option<Axis> {
    if s == roll {
        Some(Axis::Roll)
    } else if s == pitch {
        Some(Axis::Pitch)
    } else {
        None
    }
}

impl Px4Mapper {
    /// A mapper with nothing collected.
    pub fn new() -> Px4Mapper {
        Px4Mapper::default()
    }

    /// True when messages of this topic (any prefix or version suffix) feed a channel or a
    /// marker.
    pub fn wants(topic: &str) -> bool {
        Src::of(topic).is_some()
    }

    /// The handle of a topic the mapper reads, None for the others.
    pub fn topic(topic: &str) -> Option<Px4Topic> {
        Src::of(topic).map(Px4Topic)
    }

    /// Every field name the mapper may ask a message for: a reader may keep only these. A
    /// reader that resolves them once per topic hands [`Px4InstanceMapper::push_fields`] a
    /// look-up by index into this table.
    pub const FIELDS: [&'static str; N_FIELDS] = FIELDS;

    /// The index in [`Px4Mapper::FIELDS`] of `state` (the autotune status's state).
    pub const STATE: usize = at!("state");

    /// Tells the mapper the firmware's `ver_sw_release` (ULog info message): PX4 1.17 renumbered
    /// the autotune states. Without it the numbering is guessed from the states seen.
    pub fn set_firmware_release(&mut self, ver_sw_release: u32) {
        self.release = Some(ver_sw_release);
    }

    /// Reserves room for `n` more messages of `topic` in the series it feeds (a reader that
    /// knows its message counts up front, such as MCAP from its summary, avoids regrowing them).
    /// The caller bounds `n` by what its input can hold.
    pub fn reserve(&mut self, topic: Px4Topic, n: usize) {
        let d = &mut self.topics[topic.0 as usize];
        d.axes.reserve(n);
    }

    /// Writes `topic`'s (roll, pitch, yaw) samples into `part` while it has room (see [`lend`]);
    /// false when the topic feeds no series or has samples already (the part is dropped).
    pub(crate) fn take_part(&mut self, topic: Px4Topic, part: LentPart) -> bool {
        let d = self.topics.get_mut(topic.0 as usize);
        topic.is_series() && d.is_some_and(|d| d.axes.take(part.0))
    }

    /// Takes one message. `t_s` is the message's own `timestamp` in seconds; `field` looks a
    /// field up by name, arrays as `name[i]`.
    pub fn push(&mut self, topic: &str, t_s: f64, field: &dyn Fn(&str) -> Option<f64>) {
        if let Some(t) = Px4Mapper::topic(topic) {
            self.push_topic(t, t_s, field);
        }
    }

    /// [`Px4Mapper::push`] with the topic already resolved. Each message of a topic asks the
    /// same names in the same order (a reader may remember its answers by call position).
    pub fn push_topic(&mut self, topic: Px4Topic, t_s: f64, field: &dyn Fn(&str) -> Option<f64>) {
        self.push_fields(topic, t_s, |i: usize| FIELDS.get(i).and_then(|n| field(n)));
    }

    /// [`Px4Mapper::push_topic`] with each field asked by its index in [`Px4Mapper::FIELDS`]
    /// (a reader that resolved the fields once reads each straight from its place).
    #[inline]
    pub fn push_fields(&mut self, topic: Px4Topic, t_s: f64, msg: impl Fields) {
        let src = topic.0;
        let d = &mut self.topics[src as usize];
        d.count += 1;
        match src {
            Src::Attitude => {
                if let Some(q) = get4(&msg, &Q) {
                    let (r, p) = quat_to_roll_pitch(q);
                    d.axes.push(t_s, Some([r, p]), finite(Some(quat_to_yaw(q))));
                }
                push3(&mut d.speed, t_s, &msg, SPEED);
            }
            Src::AttitudeSp => {
                let (r, p, y) = match get4(&msg, &Q_D) {
                    Some(q) => {
                        let (r, p) = quat_to_roll_pitch(q);
                        (Some(r), Some(p), Some(quat_to_yaw(q)))
                    }
                    None => (
                        msg.field(at!("roll_body")),
                        msg.field(at!("pitch_body")),
                        msg.field(at!("yaw_body")).map(crate::signals::wrap_pi),
                    ),
                };
                d.axes.push(t_s, both(r, p), finite(y));
            }
            Src::AngularVelocity | Src::Torque => {
                push3(&mut d.axes, t_s, &msg, XYZ);
            }
            Src::RatesSp | Src::Excitation => {
                push3(&mut d.axes, t_s, &msg, RPY);
            }
            Src::ActuatorControls => {
                push3(&mut d.axes, t_s, &msg, CONTROL);
            }
            Src::SensorCombined => {
                push3(&mut d.axes, t_s, &msg, GYRO);
            }
            Src::Status => {
                if let Some(a) = msg.field(at!("arming_state")) {
                    d.track.push(t_s, px4_armed(a));
                }
                // VEHICLE_TYPE_ROTARY_WING = 1 (newer); is_rotary_wing (older)
                let rotary = msg
                    .field(at!("vehicle_type"))
                    .map(|v| v == 1.0)
                    .or(msg.field(at!("is_rotary_wing")).map(|v| v != 0.0));
                if let Some(r) = rotary {
                    let moving = msg
                        .field(at!("in_transition_mode"))
                        .is_some_and(|v| v != 0.0);
                    d.rotary.push(t_s, r && !moving);
                }
                let code = |n: usize| {
                    msg.field(n)
                        .filter(|v| (0.0..=255.0).contains(v))
                        .map(|v| v as u8)
                };
                let vtol = msg.field(at!("is_vtol")).is_some_and(|v| v != 0.0);
                let prev_vtol = d.kind.is_some_and(|k| k.1);
                d.kind = Some((
                    code(at!("system_type")),
                    vtol || prev_vtol,
                    code(at!("vehicle_type")),
                ));
            }
            Src::LandDetected => {
                if let Some(l) = msg.field(at!("landed")) {
                    d.track.push(t_s, l == 0.0);
                }
            }
            Src::Autotune => {
                if let Some(s) = msg.field(at!("state")) {
                    if (0.0..=255.0).contains(&s) {
                        let s = s as u8;
                        // keep changes of state only, plus the latest message of the current one
                        match d.states.len() {
                            n if n >= 2 && d.states[n - 1].1 == s && d.states[n - 2].1 == s => {
                                d.states[n - 1].0 = t_s;
                            }
                            _ => d.states.push((t_s, s)),
                        }
                    }
                }
            }
        }
    }

    /// Puts the series topics' samples of `head` (the messages before those this mapper took)
    /// in front of this mapper's; the other topics are left as they are. False when the memory
    /// cannot be had (this mapper is then incomplete).
    fn prepend_series(&mut self, head: Px4Mapper) -> bool {
        self.join_series_of(head, true)
    }

    /// Puts the series topics' samples of `tail` (the messages after those this mapper took)
    /// behind this mapper's, in this mapper's room where it has it; the other topics are left
    /// as they are. False when the memory cannot be had (this mapper is then incomplete).
    pub(crate) fn append_series(&mut self, tail: Px4Mapper) -> bool {
        self.join_series_of(tail, false)
    }

    /// [`join_series`] for each series topic of `other` and this mapper, side by side.
    fn join_series_of(&mut self, other: Px4Mapper, other_first: bool) -> bool {
        self.topics
            .iter_mut()
            .zip(other.topics)
            .zip(Src::ALL)
            .filter(|(_, s)| Px4Topic(*s).is_series())
            .all(|((mine, theirs), _)| join_series(mine, theirs, other_first))
    }

    /// True when the autotune states are numbered as from PX4 1.17 (the release the log
    /// names, else guessed from the states seen).
    fn new_numbering(&self) -> bool {
        let states = &self.topics[Src::Autotune as usize].states;
        match self.release {
            // 1.17.0 = 0x01110000: amplitude-detection states inserted (PX4 PR #25508)
            Some(r) if r != 0 => r >= 0x0111_0000,
            _ => states.windows(2).any(|w| w[0].1 == 1 && w[1].1 == 3),
        }
    }

    /// Each run of one autotune state: the state, its first message and the first message of
    /// the next state (or the run's last message when the log ends in it).
    fn state_runs(&self) -> Vec<(u8, f64, f64)> {
        let states = &self.topics[Src::Autotune as usize].states;
        let mut out = Vec::new();
        let mut i = 0;
        while i < states.len() {
            let (t0, s) = states[i];
            let mut j = i + 1;
            while j < states.len() && states[j].1 == s {
                j += 1;
            }
            let end = states.get(j).or(states.get(j - 1)).map_or(t0, |e| e.0);
            out.push((s, t0, end));
            i = j;
        }
        out
    }

    /// The spans where PX4's autotune excited roll or pitch (`autotune_attitude_control_status`
    /// in state ROLL or PITCH): from the first message in the state to the first message in the
    /// next state (or the last message when the log ends in it).
    pub fn markers(&self) -> Vec<Marker> {
        let states = if self.new_numbering() { (3, 6) } else { (2, 4) };
        self.state_runs()
            .into_iter()
            .filter_map(|(s, t0, end)| {
                let axis = roll_or_pitch(s, states)?;
                Some(Marker {
                    axis: Some(axis),
                    start_s: t0,
                    end_s: end,
                    source: format!(
                        "autotune_attitude_control_status state {s} ({})",
                        axis.name()
                    ),
                })
            })
            .collect()
    }

    /// The spans where PX4's autotune excited yaw (state YAW: 6, or 9 from PX4 1.17), as
    /// [`Px4Mapper::markers`] finds roll and pitch; each marker's axis is None.
    pub fn yaw_markers(&self) -> Vec<Marker> {
        let yaw = if self.new_numbering() { 9 } else { 6 };
        self.state_runs()
            .into_iter()
            .filter(|r| r.0 == yaw)
            .map(|(s, t0, end)| Marker {
                axis: None,
                start_s: t0,
                end_s: end,
                source: format!("autotune_attitude_control_status state {s} (yaw)"),
            })
            .collect()
    }

    /// Where each canonical channel comes from (`topic.field`, after the fallbacks of
    /// [`Px4Mapper::finish`]), indexed by [`Channel::index`]; call it before `finish`.
    pub fn sources(&self) -> [Option<String>; Channel::COUNT] {
        let mut out: [Option<String>; Channel::COUNT] = Default::default();
        for (chans, from) in SOURCES {
            // the roll/pitch pair from the first source that has it; the yaw channel from the
            // same source (a kind with one source: that one), where it carries yaw
            let has = |&(src, speed, _): &(Src, bool, _)| {
                let d = &self.topics[src as usize];
                let axes = if speed { &d.speed } else { &d.axes };
                !axes.pair_is_empty()
            };
            let found = from.iter().find(|f| has(f));
            if let Some((src, _, fields)) = found {
                for (c, f) in chans.iter().take(2).zip(fields) {
                    out[c.index()] = Some(format!("{}.{f}", src.topic()));
                }
            }
            if let Some(&(src, speed, fields)) = found.or(from.first().filter(|_| from.len() == 1))
            {
                let d = &self.topics[src as usize];
                let axes = if speed { &d.speed } else { &d.axes };
                if !axes.yaw_is_empty() {
                    out[chans[2].index()] = Some(format!("{}.{}", src.topic(), fields[2]));
                }
            }
        }
        out
    }

    /// The canonical series, with a note of which source fed the rates and the commands.
    pub fn finish(self) -> (RawSignals, Vec<String>) {
        let Px4Mapper { topics, .. } = self;
        let [mut att, att_sp, ang_vel, rates_sp, torque, act, sensor, exc, _autotune, status, land] =
            topics;
        let mut raw = RawSignals {
            flight: flight_state(&status, &land),
            ..RawSignals::default()
        };
        let mut notes = Vec::new();
        let att_speed = std::mem::take(&mut att.speed).into_series();
        let [att, att_sp, ang_vel, rates_sp, torque, act, sensor, exc] =
            [att, att_sp, ang_vel, rates_sp, torque, act, sensor, exc]
                .map(|d| d.axes.into_series());
        let mut put_yaw = |c: Channel, s: Series| {
            if !s.is_empty() {
                raw.series[c.index()] = Some(s);
            }
        };
        put_yaw(Channel::Yaw, att.1);
        put_yaw(Channel::YawSp, att_sp.1);
        put_yaw(Channel::YawRateSp, rates_sp.1);
        put_yaw(Channel::YawExc, exc.1);
        // the yaw rate and moment from the same source as roll and pitch
        let rate_yaw = [ang_vel.1, att_speed.1, sensor.1];
        let cmd_yaw = [torque.1, act.1];
        let rate_i = [&ang_vel.0, &att_speed.0, &sensor.0]
            .iter()
            .position(|[r, _]| !r.is_empty());
        let cmd_i = [&torque.0, &act.0].iter().position(|[r, _]| !r.is_empty());
        if let Some(s) = rate_i.and_then(|i| rate_yaw.into_iter().nth(i)) {
            put_yaw(Channel::YawRate, s);
        }
        if let Some(s) = cmd_i.and_then(|i| cmd_yaw.into_iter().nth(i)) {
            put_yaw(Channel::YawCmd, s);
        }
        let mut put = |dst: [Channel; 2], [a, b]: [Series; 2]| {
            if !a.is_empty() {
                raw.series[dst[0].index()] = Some(a);
                raw.series[dst[1].index()] = Some(b);
            }
        };
        put([Channel::Roll, Channel::Pitch], att.0);
        put([Channel::RollSp, Channel::PitchSp], att_sp.0);
        put([Channel::RollRateSp, Channel::PitchRateSp], rates_sp.0);
        put([Channel::RollExc, Channel::PitchExc], exc.0);
        // rates and moment commands: the first source that has them, noted when not the first
        let rates = vec![
            ("vehicle_angular_velocity", ang_vel.0),
            ("vehicle_attitude rollspeed/pitchspeed", att_speed.0),
            ("sensor_combined gyro_rad", sensor.0),
        ];
        let cmds = vec![
            ("vehicle_torque_setpoint", torque.0),
            ("actuator_controls_0", act.0),
        ];
        for (cands, chans, what) in [
            (rates, [Channel::RollRate, Channel::PitchRate], "rates"),
            (
                cmds,
                [Channel::RollCmd, Channel::PitchCmd],
                "moment commands",
            ),
        ] {
            let first = cands.first().map_or("", |c| c.0);
            if let Some((name, s)) = cands.into_iter().find(|(_, [r, _])| !r.is_empty()) {
                if name != first {
                    notes.push(format!("no {first} in the log: {what} taken from {name}"));
                }
                put(chans, s);
            }
        }
        (raw, notes)
    }
}

/// Flight state (METHOD §15) from `vehicle_status` (arming, vehicle type, VTOL phase) and
/// `vehicle_land_detected` (landed).
fn flight_state(status: &TopicData, land: &TopicData) -> FlightState {
    let mut f = FlightState {
        armed: status.track.spans(),
        airborne: land.track.spans(),
        ..FlightState::default()
    };
    if f.armed.is_some() {
        f.sources.push("vehicle_status.arming_state".into());
    }
    if f.airborne.is_some() {
        f.sources.push("vehicle_land_detected.landed".into());
    }
    if let Some((system_type, vtol, vehicle_type)) = status.kind {
        let (class, source) = match (vtol, system_type, vehicle_type) {
            (true, _, _) => (VehicleClass::Vtol, "vehicle_status.is_vtol".to_string()),
            (false, Some(t), _) if vehicle_class_of_code(t) != VehicleClass::Unknown => (
                vehicle_class_of_code(t),
                format!("vehicle_status.system_type {t}"),
            ),
            (false, _, Some(v)) => (
                match v {
                    1 => VehicleClass::Multicopter,
                    2 => VehicleClass::Plane,
                    3 => VehicleClass::Rover,
                    _ => VehicleClass::Unknown,
                },
                format!("vehicle_status.vehicle_type {v}"),
            ),
            _ => (VehicleClass::Unknown, "vehicle_status".to_string()),
        };
        f.vehicle = class;
        f.vehicle_source = Some(source);
        if vtol {
            f.multicopter = status.rotary.spans();
            f.sources
                .push("vehicle_status.vehicle_type / in_transition_mode (VTOL phase)".into());
        }
    }
    f
}

/// One [`Px4Mapper`] per instance of the multi-instance topics, and the choice of one instance
/// per topic (see the module doc).
#[derive(Clone, Debug, Default)]
pub struct Px4InstanceMapper {
    instances: Vec<(u8, Px4Mapper)>,
    prefer: Option<u8>,
    release: Option<u32>,
}

impl Px4InstanceMapper {
    /// A mapper that prefers instance `prefer` (`--instance`) where a topic has it.
    pub fn new(prefer: Option<u8>) -> Px4InstanceMapper {
        Px4InstanceMapper {
            prefer,
            ..Px4InstanceMapper::default()
        }
    }

    /// See [`Px4Mapper::set_firmware_release`].
    pub fn set_firmware_release(&mut self, ver_sw_release: u32) {
        self.release = Some(ver_sw_release);
    }

    /// Reserves room for `n` more messages of `topic` in instance `instance` (see
    /// [`Px4Mapper::reserve`]).
    pub fn reserve(&mut self, topic: Px4Topic, instance: u8, n: usize) {
        let i = self.instance(instance);
        if let Some((_, m)) = self.instances.get_mut(i) {
            m.reserve(topic, n);
        }
    }

    /// [`Px4Mapper::take_part`] for instance `instance`.
    pub(crate) fn take_part(&mut self, topic: Px4Topic, instance: u8, part: LentPart) -> bool {
        let i = self.instance(instance);
        self.instances
            .get_mut(i)
            .is_some_and(|(_, m)| m.take_part(topic, part))
    }

    /// The index of instance `instance`'s mapper, made when it is new; it stays the same for
    /// the mapper's life (a reader may resolve it once per subscription, for
    /// [`Px4InstanceMapper::push_fields`]).
    pub fn instance(&mut self, instance: u8) -> usize {
        match self.instances.iter().position(|(k, _)| *k == instance) {
            Some(i) => i,
            None => {
                self.instances.push((instance, Px4Mapper::default()));
                self.instances.len() - 1
            }
        }
    }

    /// Takes one message of instance `instance` (see [`Px4Mapper::push`]).
    pub fn push(
        &mut self,
        topic: &str,
        instance: u8,
        t_s: f64,
        field: &dyn Fn(&str) -> Option<f64>,
    ) {
        if let Some(t) = Px4Mapper::topic(topic) {
            self.push_topic(t, instance, t_s, field);
        }
    }

    /// [`Px4InstanceMapper::push`] with the topic already resolved.
    pub fn push_topic(
        &mut self,
        topic: Px4Topic,
        instance: u8,
        t_s: f64,
        field: &dyn Fn(&str) -> Option<f64>,
    ) {
        let i = self.instance(instance);
        if let Some((_, m)) = self.instances.get_mut(i) {
            m.push_topic(topic, t_s, field);
        }
    }

    /// [`Px4Mapper::push_fields`] for the mapper at `index` ([`Px4InstanceMapper::instance`]).
    #[inline]
    pub fn push_fields(&mut self, index: usize, topic: Px4Topic, t_s: f64, msg: impl Fields) {
        if let Some((_, m)) = self.instances.get_mut(index) {
            m.push_fields(topic, t_s, msg);
        }
    }

    /// Joins a read split in two at a message: `head` mapped the series topics' messages
    /// before the split (and nothing else), this mapper every other message. Its series are
    /// then what one pass over all the messages gives. False when `head` has an instance this
    /// mapper lacks (the two did not see the same subscriptions) or the memory cannot be had.
    pub(crate) fn prepend_series(&mut self, head: Px4InstanceMapper) -> bool {
        for (k, m) in head.instances {
            let Some((_, mine)) = self.instances.iter_mut().find(|(j, _)| *j == k) else {
                return false;
            };
            if !mine.prepend_series(m) {
                return false;
            }
        }
        true
    }

    /// One mapper holding, for each topic, the instance chosen, and a note for each topic that
    /// had several instances or lacked the one asked for.
    pub fn select(self) -> (Px4Mapper, Vec<String>) {
        let mut out = Px4Mapper {
            release: self.release,
            ..Px4Mapper::default()
        };
        let mut notes = Vec::new();
        let mut instances = self.instances;
        instances.sort_by_key(|(k, _)| *k);
        for src in Src::ALL {
            let i = src as usize;
            let have: Vec<(u8, u64)> = instances
                .iter()
                .filter(|(_, m)| !m.topics[i].is_empty())
                .map(|(k, m)| (*k, m.topics[i].count))
                .collect();
            let chosen = match self.prefer {
                Some(p) if have.iter().any(|h| h.0 == p) => Some(p),
                _ => have
                    .iter()
                    .find(|h| h.0 == 0)
                    .or_else(|| have.iter().max_by_key(|h| (h.1, std::cmp::Reverse(h.0))))
                    .map(|h| h.0),
            };
            let Some(chosen) = chosen else {
                continue;
            };
            let list = have
                .iter()
                .map(|h| h.0.to_string())
                .collect::<Vec<_>>()
                .join(", ");
            if let Some(p) = self.prefer.filter(|&p| p != chosen) {
                notes.push(format!(
                    "{}: instance {p} asked for but the log has only {list}; instance {chosen} used",
                    src.topic()
                ));
            } else if have.len() > 1 {
                notes.push(format!(
                    "{}: instances {list} in the log; instance {chosen} used (choose with --instance)",
                    src.topic()
                ));
            }
            if let Some((_, m)) = instances.iter_mut().find(|(k, _)| *k == chosen) {
                out.topics[i] = std::mem::take(&mut m.topics[i]);
            }
        }
        (out, notes)
    }
}

/// One axis of PX4's rate controller (`MC_ROLLRATE_*` or `MC_PITCHRATE_*`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Px4RatePid {
    /// `*_P`, moment per (rad/s), before the K scaling.
    pub p: f64,
    /// `*_I`, moment per rad, before the K scaling.
    pub i: f64,
    /// `*_D`, moment per (rad/s²), before the K scaling.
    pub d: f64,
    /// `*_K`, the overall gain (1 when the firmware predates it).
    pub k: f64,
    /// `*_FF`, rate feed-forward (not part of the paper's controller class).
    pub ff: f64,
}

impl Px4RatePid {
    fn from_params(params: &BTreeMap<String, f64>, prefix: &str) -> Option<Px4RatePid> {
        let get = |s: &str| params.get(&format!("{prefix}_{s}")).copied();
        Some(Px4RatePid {
            p: get("P")?,
            i: get("I")?,
            d: get("D")?,
            k: get("K").unwrap_or(1.0),
            ff: get("FF").unwrap_or(0.0),
        })
    }
}

/// PX4's multicopter attitude controller as the log's parameters give it.
///
/// PX4's rate PID is the paper's controller class (METHOD §3): parallel form with an overall
/// gain K, `u = K (P e + I ∫e dt − D dy/dt) + FF r`, backward-Euler integral and derivative on
/// the measured rate. So K_P^I = K·P, K_I^I = K·I, K_D^I = K·D (diagonal), K_P^O =
/// `MC_ROLL_P` / `MC_PITCH_P`; the feed-forward is outside the class and is reported apart.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Px4ControllerParams {
    /// `MC_ROLLRATE_P/I/D/K/FF`.
    pub roll_rate: Px4RatePid,
    /// `MC_PITCHRATE_P/I/D/K/FF`.
    pub pitch_rate: Px4RatePid,
    /// `MC_ROLL_P`, (rad/s) per rad.
    pub roll_p: f64,
    /// `MC_PITCH_P`, (rad/s) per rad.
    pub pitch_p: f64,
    /// Rate-loop rate, Hz: `IMU_GYRO_RATEMAX` where the firmware has it.
    pub loop_rate_hz: Option<Hertz>,
}

impl Px4ControllerParams {
    /// Reads the gains from a log's parameters; None when any of the rate P/I/D or attitude P
    /// parameters is missing (not a multicopter log, or parameters not logged).
    pub fn from_params(params: &BTreeMap<String, f64>) -> Option<Px4ControllerParams> {
        Some(Px4ControllerParams {
            roll_rate: Px4RatePid::from_params(params, "MC_ROLLRATE")?,
            pitch_rate: Px4RatePid::from_params(params, "MC_PITCHRATE")?,
            roll_p: *params.get("MC_ROLL_P")?,
            pitch_p: *params.get("MC_PITCH_P")?,
            loop_rate_hz: params.get("IMU_GYRO_RATEMAX").copied().filter(|&r| r > 0.0),
        })
    }

    /// The controller as the paper's diagonal gain matrices (K folded into P, I and D).
    pub fn gains(&self) -> Gains {
        let (r, p) = (&self.roll_rate, &self.pitch_rate);
        Gains::diagonal(
            [self.roll_p, self.pitch_p],
            [r.k * r.p, p.k * p.p],
            [r.k * r.i, p.k * p.i],
            [r.k * r.d, p.k * p.d],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_lose_prefix_and_version() {
        assert_eq!(
            base_topic("/fmu/out/vehicle_attitude_v1"),
            "vehicle_attitude"
        );
        assert_eq!(
            base_topic("vehicle_torque_setpoint"),
            "vehicle_torque_setpoint"
        );
        assert_eq!(
            base_topic("/fmu/out/vehicle_angular_velocity"),
            "vehicle_angular_velocity"
        );
        assert_eq!(base_topic("foo_vx"), "foo_vx");
    }

    #[test]
    fn quaternion_of_a_known_attitude() {
        // roll 0.3, pitch -0.2, yaw 1.0 composed as ZYX
        let (r, p, y) = (0.3f64, -0.2f64, 1.0f64);
        let (cr, sr) = ((r / 2.0).cos(), (r / 2.0).sin());
        let (cp, sp) = ((p / 2.0).cos(), (p / 2.0).sin());
        let (cy, sy) = ((y / 2.0).cos(), (y / 2.0).sin());
        let q = [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ];
        let (rr, pp) = quat_to_roll_pitch(q);
        assert!((rr - r).abs() < 1e-12 && (pp - p).abs() < 1e-12);
        let q2 = roll_pitch_yaw_to_quat(r, p, y);
        for k in 0..4 {
            assert!((q[k] - q2[k]).abs() < 1e-15);
        }
    }

    fn fields<'a>(kv: &'a [(&'a str, f64)]) -> impl Fn(&str) -> Option<f64> + 'a {
        move |n: &str| kv.iter().find(|(k, _)| *k == n).map(|(_, v)| *v)
    }

    #[test]
    fn excitation_topic_feeds_the_excitation_channels() {
        let mut m = Px4Mapper::new();
        assert!(Px4Mapper::wants("vrft_excitation"));
        m.push(
            "vrft_excitation",
            1.0,
            &fields(&[("roll", 0.1), ("pitch", -0.2)]),
        );
        let (raw, _) = m.finish();
        assert_eq!(
            raw.get(Channel::RollExc).map(|s| s.y.clone()),
            Some(vec![0.1])
        );
        assert_eq!(
            raw.get(Channel::PitchExc).map(|s| s.y.clone()),
            Some(vec![-0.2])
        );
    }

    /// The autotune markers of a status stream of (time, state), with the firmware release
    /// when one is known: (axis, start, end) each.
    fn autotune_markers(
        release: Option<u32>,
        states: &[(f64, f64)],
    ) -> Vec<(Option<Axis>, f64, f64)> {
        let mut m = Px4Mapper::new();
        if let Some(r) = release {
            m.set_firmware_release(r);
        }
        for &(t, s) in states {
            m.push(
                "autotune_attitude_control_status",
                t,
                &fields(&[("state", s)]),
            );
        }
        m.markers()
            .iter()
            .map(|k| (k.axis, k.start_s, k.end_s))
            .collect()
    }

    #[test]
    fn autotune_states_become_markers_in_both_numberings() {
        // PX4 ≤ 1.16: INIT 1, ROLL 2, ROLL_PAUSE 3, PITCH 4, PITCH_PAUSE 5
        let old = [
            (0.0, 1.0),
            (1.0, 2.0),
            (1.5, 2.0),
            (2.0, 2.0),
            (3.0, 3.0),
            (4.0, 4.0),
            (5.0, 4.0),
        ];
        assert_eq!(
            autotune_markers(None, &old),
            [(Some(Axis::Roll), 1.0, 3.0), (Some(Axis::Pitch), 4.0, 5.0)]
        );
        // PX4 ≥ 1.17: ROLL 3, PITCH 6, told by the firmware version
        let new = [(0.0, 1.0), (1.0, 3.0), (2.0, 4.0), (3.0, 6.0), (4.0, 7.0)];
        assert_eq!(
            autotune_markers(Some(0x0111_00ff), &new),
            [(Some(Axis::Roll), 1.0, 2.0), (Some(Axis::Pitch), 3.0, 4.0)]
        );
    }

    #[test]
    fn instance_choice_prefers_the_asked_one_then_zero() {
        let av = |x: f64| [("xyz[0]", x), ("xyz[1]", x)];
        let mut m = Px4InstanceMapper::new(Some(1));
        m.push("vehicle_angular_velocity", 0, 0.0, &fields(&av(0.0)));
        m.push("vehicle_angular_velocity", 1, 0.0, &fields(&av(1.0)));
        m.push("vehicle_torque_setpoint", 0, 0.0, &fields(&av(5.0)));
        let (m, notes) = m.select();
        let (raw, _) = m.finish();
        assert_eq!(raw.get(Channel::RollRate).map(|s| s.y[0]), Some(1.0));
        assert_eq!(raw.get(Channel::RollCmd).map(|s| s.y[0]), Some(5.0));
        assert!(notes
            .iter()
            .any(|n| n.contains("vehicle_torque_setpoint: instance 1 asked for")));
        let mut m = Px4InstanceMapper::new(None);
        m.push("vehicle_angular_velocity", 2, 0.0, &fields(&av(2.0)));
        m.push("vehicle_angular_velocity", 0, 0.0, &fields(&av(0.0)));
        let (raw, _) = m.select().0.finish();
        assert_eq!(raw.get(Channel::RollRate).map(|s| s.y[0]), Some(0.0));
    }

    #[test]
    fn controller_params_fold_k_into_the_pid() {
        let mut p = BTreeMap::new();
        for (k, v) in [
            ("MC_ROLLRATE_P", 0.15),
            ("MC_ROLLRATE_I", 0.2),
            ("MC_ROLLRATE_D", 0.003),
            ("MC_ROLLRATE_K", 2.0),
            ("MC_PITCHRATE_P", 0.1),
            ("MC_PITCHRATE_I", 0.3),
            ("MC_PITCHRATE_D", 0.004),
            ("MC_ROLL_P", 6.5),
            ("MC_PITCH_P", 6.0),
            ("IMU_GYRO_RATEMAX", 400.0),
        ] {
            p.insert(k.to_string(), v);
        }
        let c = Px4ControllerParams::from_params(&p).unwrap();
        assert_eq!(c.pitch_rate.k, 1.0);
        assert_eq!(c.loop_rate_hz, Some(400.0));
        let g = c.gains();
        assert_eq!(g.inner_p[(0, 0)], 0.3);
        assert_eq!(g.inner_i[(0, 0)], 0.4);
        assert_eq!(g.inner_d[(1, 1)], 0.004);
        assert_eq!(g.outer_p[(1, 1)], 6.0);
        p.remove("MC_PITCH_P");
        assert!(Px4ControllerParams::from_params(&p).is_none());
    }
}
