//! The MCAP writer: a ROS 2 MCAP (CDR, zstd chunks, px4_msgs schema text) of a record plus
//! the `vrft_excitation` channel, and a JSON-encoded variant for tests.

use super::*;

// ---------------------------------------------------------------------------------------------
// Writing

/// px4_msgs definitions of the topics the PX4 mapper reads (the fields vrft fills; PX4's own
/// comments shortened).
pub(super) const VEHICLE_ATTITUDE: &str = "\
uint64 timestamp # time since system start (microseconds)
uint64 timestamp_sample # the timestamp of the raw data (microseconds)
float32[4] q # quaternion (w, x, y, z) rotating FRD body to NED earth
float32[4] delta_q_reset # change of q at the last estimator reset
uint8 quat_reset_counter # incremented at every reset
";
pub(super) const VEHICLE_ATTITUDE_SETPOINT: &str = "\
uint64 timestamp # time since system start (microseconds)
float32 yaw_sp_move_rate # rad/s, commanded by the user
float32[4] q_d # desired quaternion (w, x, y, z)
float32[3] thrust_body # normalised thrust in body FRD [-1, 1]
bool reset_integral # reset roll/pitch/yaw integrals
bool fw_control_yaw_wheel # fixed-wing steering-wheel yaw control
";
pub(super) const VEHICLE_ANGULAR_VELOCITY: &str = "\
uint64 timestamp # time since system start (microseconds)
uint64 timestamp_sample # timestamp of the raw data (microseconds)
float32[3] xyz # body angular rates, FRD, rad/s
float32[3] xyz_derivative # body angular acceleration, FRD, rad/s^2
";
pub(super) const VEHICLE_RATES_SETPOINT: &str = "\
uint64 timestamp # time since system start (microseconds)
float32 roll # body roll-rate set-point, rad/s
float32 pitch # body pitch-rate set-point, rad/s
float32 yaw # body yaw-rate set-point, rad/s
float32[3] thrust_body # normalised thrust in body FRD [-1, 1]
bool reset_integral # reset roll/pitch/yaw integrals
";
pub(super) const VEHICLE_TORQUE_SETPOINT: &str = "\
uint64 timestamp # time since system start (microseconds)
uint64 timestamp_sample # timestamp of the data the set-point was computed from
float32[3] xyz # normalised torque set-point, body FRD [-1, 1]
";
pub(super) const EXCITATION: &str = "\
# The excitation vrft injected on top of the rate controller's output (normalised moment).
uint64 timestamp # time since system start (microseconds)
float32 roll # roll moment excitation
float32 pitch # pitch moment excitation
float32 yaw # yaw moment excitation
";

/// Little-endian CDR (XCDR1) serialiser for the flat messages [`write`] emits.
pub(super) struct Cdr(pub(super) Vec<u8>);

impl Cdr {
    pub(super) fn new() -> Cdr {
        Cdr(vec![0x00, 0x01, 0x00, 0x00])
    }
    pub(super) fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    pub(super) fn u64(&mut self, v: u64) -> &mut Self {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub(super) fn f32(&mut self, v: f64) -> &mut Self {
        self.align(4);
        self.0.extend_from_slice(&(v as f32).to_le_bytes());
        self
    }
    pub(super) fn f32s(&mut self, v: &[f64]) -> &mut Self {
        for &x in v {
            self.f32(x);
        }
        self
    }
    pub(super) fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
}

/// Quaternion (w, x, y, z) of roll, pitch and yaw (ZYX, PX4's convention).
pub(super) fn quat(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    crate::log::px4::roll_pitch_yaw_to_quat(roll, pitch, yaw)
}

/// Writes `s` as a ROS 2 MCAP with zstd chunks (see [`write_with`]).
///
/// # Errors
/// As [`write_with`].
pub fn write<W: Write + Seek>(s: &Signals, out: W) -> Result<(), McapError> {
    write_with(s, out, Some(Compression::Zstd))
}

/// The six topics both writers fill, in channel order: schema name, px4_msgs schema text, topic.
const TOPICS: [(&str, &str, &str); 6] = [
    (
        "px4_msgs/msg/VehicleAttitude",
        VEHICLE_ATTITUDE,
        "/fmu/out/vehicle_attitude",
    ),
    (
        "px4_msgs/msg/VehicleAttitudeSetpoint",
        VEHICLE_ATTITUDE_SETPOINT,
        "/fmu/out/vehicle_attitude_setpoint",
    ),
    (
        "px4_msgs/msg/VehicleAngularVelocity",
        VEHICLE_ANGULAR_VELOCITY,
        "/fmu/out/vehicle_angular_velocity",
    ),
    (
        "px4_msgs/msg/VehicleRatesSetpoint",
        VEHICLE_RATES_SETPOINT,
        "/fmu/out/vehicle_rates_setpoint",
    ),
    (
        "px4_msgs/msg/VehicleTorqueSetpoint",
        VEHICLE_TORQUE_SETPOINT,
        "/fmu/out/vehicle_torque_setpoint",
    ),
    (
        "vrft_msgs/msg/Excitation",
        EXCITATION,
        "/vrft/vrft_excitation",
    ),
];

/// A writer with vrft's library string, the given compression and (when given) profile.
fn create<W: Write + Seek>(
    out: W,
    compression: Option<Compression>,
    profile: Option<&str>,
) -> Result<mcap::Writer<W>, McapError> {
    let mut o = WriteOptions::new().compression(compression);
    if let Some(p) = profile {
        o = o.profile(p);
    }
    o.library(concat!("vrft/", env!("CARGO_PKG_VERSION")))
        .create(out)
}

/// Sample `k`'s time `t` (s) in µs; an error for a negative or non-finite time.
fn sample_us(k: usize, t: f64) -> Result<u64, McapError> {
    if !(t.is_finite() && t >= 0.0) {
        return Err(McapError::Io(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("sample {k} has time {t} s; MCAP needs non-negative times"),
        )));
    }
    Ok((t * 1e6).round() as u64)
}

/// Writes one message of the sample at `us` µs (log and publish time the same instant in ns),
/// numbering it after `seq`.
fn put<W: Write + Seek>(
    w: &mut mcap::Writer<W>,
    channel_id: u16,
    seq: &mut u32,
    us: u64,
    data: &[u8],
) -> Result<(), McapError> {
    *seq = seq.wrapping_add(1);
    w.write_to_known_channel(
        &MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: us.saturating_mul(1000),
            publish_time: us.saturating_mul(1000),
        },
        data,
    )
}

/// Sample `k` of `s` at `us` µs as the six CDR messages of [`TOPICS`], in order.
fn cdr_messages(s: &Signals, k: usize, us: u64) -> [Cdr; 6] {
    let g = |c: Channel| s.data[c.index()].get(k).copied().unwrap_or(0.0);
    let q = quat(g(Channel::Roll), g(Channel::Pitch), g(Channel::Yaw));
    let qd = quat(g(Channel::RollSp), g(Channel::PitchSp), g(Channel::YawSp));
    let mut m = [(); 6].map(|_| Cdr::new());
    m[0].u64(us)
        .u64(us)
        .f32s(&q)
        .f32s(&[1.0, 0.0, 0.0, 0.0])
        .u8(0);
    m[1].u64(us)
        .f32(0.0)
        .f32s(&qd)
        .f32s(&[0.0, 0.0, -0.5])
        .u8(0)
        .u8(0);
    m[2].u64(us)
        .u64(us)
        .f32s(&[
            g(Channel::RollRate),
            g(Channel::PitchRate),
            g(Channel::YawRate),
        ])
        .f32s(&[0.0; 3]);
    m[3].u64(us)
        .f32(g(Channel::RollRateSp))
        .f32(g(Channel::PitchRateSp))
        .f32(g(Channel::YawRateSp))
        .f32s(&[0.0, 0.0, -0.5])
        .u8(0);
    m[4].u64(us).u64(us).f32s(&[
        g(Channel::RollCmd),
        g(Channel::PitchCmd),
        g(Channel::YawCmd),
    ]);
    m[5].u64(us)
        .f32(g(Channel::RollExc))
        .f32(g(Channel::PitchExc))
        .f32(g(Channel::YawExc));
    m
}

/// Sample `k` of `s` at `us` µs as the six JSON messages of [`TOPICS`], in order.
fn json_messages(s: &Signals, k: usize, us: u64) -> [serde_json::Value; 6] {
    let g = |c: Channel| s.data[c.index()].get(k).copied().unwrap_or(0.0);
    let q = quat(g(Channel::Roll), g(Channel::Pitch), g(Channel::Yaw));
    let qd = quat(g(Channel::RollSp), g(Channel::PitchSp), g(Channel::YawSp));
    [
        serde_json::json!({"timestamp": us, "timestamp_sample": us, "q": q}),
        serde_json::json!({"timestamp": us, "q_d": qd}),
        serde_json::json!({"timestamp": us, "timestamp_sample": us,
            "xyz": [g(Channel::RollRate), g(Channel::PitchRate), g(Channel::YawRate)]}),
        serde_json::json!({"timestamp": us, "roll": g(Channel::RollRateSp),
            "pitch": g(Channel::PitchRateSp), "yaw": g(Channel::YawRateSp)}),
        serde_json::json!({"timestamp": us, "timestamp_sample": us,
            "xyz": [g(Channel::RollCmd), g(Channel::PitchCmd), g(Channel::YawCmd)]}),
        serde_json::json!({"timestamp": us, "roll": g(Channel::RollExc),
            "pitch": g(Channel::PitchExc), "yaw": g(Channel::YawExc)}),
    ]
}

/// Writes `s` as a ROS 2 MCAP: profile `ros2`, CDR messages with embedded px4_msgs schema text
/// on `/fmu/out/vehicle_attitude`, `vehicle_attitude_setpoint`, `vehicle_angular_velocity`,
/// `vehicle_rates_setpoint`, `vehicle_torque_setpoint`, plus `/vrft/vrft_excitation`
/// (`timestamp`, `roll`, `pitch`). One message per topic per sample; `timestamp` is the
/// sample time in µs and log_time the same instant in ns. Yaw is written as 0.
///
/// # Errors
/// [`McapError::Io`] on a write failure or when a sample time is negative or not finite
/// (MCAP times are unsigned); any other [`McapError`] the writer raises.
pub fn write_with<W: Write + Seek>(
    s: &Signals,
    out: W,
    compression: Option<Compression>,
) -> Result<(), McapError> {
    let mut w = create(out, compression, Some("ros2"))?;
    let meta = BTreeMap::new();
    let mut ids = [0u16; 6];
    for (id, (schema, text, topic)) in ids.iter_mut().zip(TOPICS) {
        let sid = w.add_schema(schema, "ros2msg", text.as_bytes())?;
        *id = w.add_channel(sid, topic, "cdr", &meta)?;
    }
    let mut seq = 0u32;
    for (k, &t) in s.time_s.iter().enumerate() {
        let us = sample_us(k, t)?;
        for (&channel_id, m) in ids.iter().zip(cdr_messages(s, k, us)) {
            put(&mut w, channel_id, &mut seq, us, &m.0)?;
        }
    }
    w.finish()?;
    Ok(())
}

/// Writes `s` as an MCAP with JSON messages (no schema records) on the same topics and fields as
/// [`write_with`]; numbers are written as f64, so they round-trip exactly.
///
/// # Errors
/// As [`write_with`].
pub fn write_json<W: Write + Seek>(
    s: &Signals,
    out: W,
    compression: Option<Compression>,
) -> Result<(), McapError> {
    let mut w = create(out, compression, None)?;
    let meta = BTreeMap::new();
    let mut ids = [0u16; 6];
    for (id, (_, _, topic)) in ids.iter_mut().zip(TOPICS) {
        *id = w.add_channel(0, topic, "json", &meta)?;
    }
    let mut seq = 0u32;
    for (k, &t) in s.time_s.iter().enumerate() {
        let us = sample_us(k, t)?;
        for (&channel_id, m) in ids.iter().zip(json_messages(s, k, us)) {
            let bytes = serde_json::to_vec(&m).map_err(|e| McapError::Io(e.into()))?;
            put(&mut w, channel_id, &mut seq, us, &bytes)?;
        }
    }
    w.finish()?;
    Ok(())
}
