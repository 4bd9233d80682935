//! A ULog writer: the header and flag bits, then definitions (formats, info, parameters), then
//! subscriptions and data. [`Writer`] is the general tool (the benchmark adds filler topics
//! with it); [`write`] turns a canonical [`Signals`] record into the PX4 topics vrft reads.
//!
//! Messages are written as PX4 writes them: fields in the format's order, the trailing padding
//! of a format left out of each data message (pyulog rejects data messages that carry it).

use std::collections::BTreeMap;
use std::io::{self, Write};

use super::reader::{MAGIC, SYNC_MAGIC};
use crate::log::px4::{roll_pitch_yaw_to_quat, VRFT_EXCITATION_TOPIC};
use crate::signals::{Channel, Signals};

fn invalid(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

/// Writes a ULog file message by message. Definitions (`format`, `info`, `param`) come first;
/// the first `subscribe` starts the data section, after which only parameters may still be
/// written (as changes).
pub struct Writer<W: Write> {
    out: W,
    next_id: u16,
    in_data: bool,
    scratch: Vec<u8>,
}

impl<W: Write> Writer<W> {
    /// Writes the 16-byte header (`start_us`: the log's start time, µs since boot) and a flag-
    /// bits message with no flags set.
    ///
    /// # Errors
    /// Whatever `out` returns.
    pub fn new(mut out: W, start_us: u64) -> io::Result<Writer<W>> {
        let mut head = Vec::with_capacity(16 + 43);
        head.extend_from_slice(MAGIC);
        head.push(1); // version
        head.extend_from_slice(&start_us.to_le_bytes());
        head.extend_from_slice(&40u16.to_le_bytes());
        head.push(b'B');
        head.extend_from_slice(&[0; 40]); // compat, incompat flags, 3 appended offsets
        out.write_all(&head)?;
        Ok(Writer {
            out,
            next_id: 0,
            in_data: false,
            scratch: Vec::with_capacity(512),
        })
    }

    fn message(&mut self, ty: u8, parts: &[&[u8]]) -> io::Result<()> {
        let len: usize = parts.iter().map(|p| p.len()).sum();
        let size = u16::try_from(len).map_err(|_| {
            invalid(format!(
                "a ULog message holds at most 65535 bytes, not {len}"
            ))
        })?;
        self.scratch.clear();
        self.scratch.extend_from_slice(&size.to_le_bytes());
        self.scratch.push(ty);
        for p in parts {
            self.scratch.extend_from_slice(p);
        }
        self.out.write_all(&self.scratch)
    }

    fn definitions_only(&self, what: &str) -> io::Result<()> {
        if self.in_data {
            return Err(invalid(format!(
                "{what} must be written before the first subscription"
            )));
        }
        Ok(())
    }

    /// Defines a message format: `fields` as ULog writes them, `"uint64_t timestamp;float[4] q;"`.
    ///
    /// # Errors
    /// `InvalidInput` after the first subscription or when too long; else whatever `out`
    /// returns.
    pub fn format(&mut self, name: &str, fields: &str) -> io::Result<()> {
        self.definitions_only("formats")?;
        let text = format!("{name}:{fields}");
        self.message(b'F', &[text.as_bytes()])
    }

    /// Writes a string info message (`char[n] key`).
    ///
    /// # Errors
    /// `InvalidInput` after the first subscription; else whatever `out` returns.
    pub fn info(&mut self, key: &str, value: &str) -> io::Result<()> {
        self.definitions_only("info messages")?;
        let k = format!("char[{}] {key}", value.len());
        self.key_value(b'I', &[], &k, value.as_bytes())
    }

    /// Writes a `uint32_t` info message (such as `ver_sw_release`).
    ///
    /// # Errors
    /// `InvalidInput` after the first subscription; else whatever `out` returns.
    pub fn info_u32(&mut self, key: &str, value: u32) -> io::Result<()> {
        self.definitions_only("info messages")?;
        self.key_value(b'I', &[], &format!("uint32_t {key}"), &value.to_le_bytes())
    }

    fn key_value(&mut self, ty: u8, pre: &[u8], key: &str, value: &[u8]) -> io::Result<()> {
        let klen = u8::try_from(key.len())
            .map_err(|_| invalid(format!("key `{key}` is longer than 255 bytes")))?;
        self.message(ty, &[pre, &[klen], key.as_bytes(), value])
    }

    /// Writes a float parameter (a change of it once data has started).
    ///
    /// # Errors
    /// Whatever `out` returns.
    pub fn param_f32(&mut self, name: &str, value: f32) -> io::Result<()> {
        self.key_value(b'P', &[], &format!("float {name}"), &value.to_le_bytes())
    }

    /// Writes an int32 parameter (a change of it once data has started).
    ///
    /// # Errors
    /// Whatever `out` returns.
    pub fn param_i32(&mut self, name: &str, value: i32) -> io::Result<()> {
        self.key_value(b'P', &[], &format!("int32_t {name}"), &value.to_le_bytes())
    }

    /// Subscribes to topic `name` (a defined format), instance `multi_id`; returns the msg_id
    /// to write its data with.
    ///
    /// # Errors
    /// `InvalidInput` after 65536 subscriptions; else whatever `out` returns.
    pub fn subscribe(&mut self, name: &str, multi_id: u8) -> io::Result<u16> {
        let id = self.next_id;
        self.next_id = id
            .checked_add(1)
            .ok_or_else(|| invalid("more than 65535 subscriptions".into()))?;
        self.in_data = true;
        self.message(b'A', &[&[multi_id], &id.to_le_bytes(), name.as_bytes()])?;
        Ok(id)
    }

    /// Ends the subscription `msg_id` (a remove message, `R`): later data with that id is not
    /// the topic's any more.
    ///
    /// # Errors
    /// Whatever `out` returns.
    pub fn unsubscribe(&mut self, msg_id: u16) -> io::Result<()> {
        self.message(b'R', &[&msg_id.to_le_bytes()])
    }

    /// Writes one data message: `payload` is the message's bytes without the msg_id (and
    /// without the format's trailing padding).
    ///
    /// # Errors
    /// `InvalidInput` for a payload over 65533 bytes; else whatever `out` returns.
    pub fn data(&mut self, msg_id: u16, payload: &[u8]) -> io::Result<()> {
        self.message(b'D', &[&msg_id.to_le_bytes(), payload])
    }

    /// Writes a logged string, `level` from 0 (emergency) to 7 (debug).
    ///
    /// # Errors
    /// Whatever `out` returns.
    pub fn logged_string(&mut self, level: u8, t_us: u64, text: &str) -> io::Result<()> {
        self.message(
            b'L',
            &[&[b'0' + level.min(7)], &t_us.to_le_bytes(), text.as_bytes()],
        )
    }

    /// Writes a sync marker (lets a reader find its way after corrupt bytes).
    ///
    /// # Errors
    /// Whatever `out` returns.
    pub fn sync(&mut self) -> io::Result<()> {
        self.message(b'S', &[&SYNC_MAGIC])
    }

    /// Writes a dropout of `ms` milliseconds.
    ///
    /// # Errors
    /// Whatever `out` returns.
    pub fn dropout(&mut self, ms: u16) -> io::Result<()> {
        self.message(b'O', &[&ms.to_le_bytes()])
    }

    /// Flushes and returns the output.
    ///
    /// # Errors
    /// Whatever `out`'s flush returns.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// The formats [`write`] uses: PX4's own field order (v1.14) with the fields vrft reads.
pub const FORMATS: [(&str, &str); 6] = [
    (
        "vehicle_attitude",
        "uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;uint8_t quat_reset_counter;uint8_t[7] _padding0;",
    ),
    (
        "vehicle_attitude_setpoint",
        "uint64_t timestamp;float yaw_sp_move_rate;float[4] q_d;float[3] thrust_body;bool reset_integral;bool fw_control_yaw_wheel;uint8_t[6] _padding0;",
    ),
    (
        "vehicle_angular_velocity",
        "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;float[3] xyz_derivative;",
    ),
    (
        "vehicle_rates_setpoint",
        "uint64_t timestamp;float roll;float pitch;float yaw;float[3] thrust_body;bool reset_integral;uint8_t[3] _padding0;",
    ),
    (
        "vehicle_torque_setpoint",
        "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;uint8_t[4] _padding0;",
    ),
    (
        VRFT_EXCITATION_TOPIC,
        "uint64_t timestamp;float roll;float pitch;float yaw;",
    ),
];

/// PX4 parameters that are integers; every other parameter is written as a float.
const INT_PARAMS: [&str; 6] = [
    "IMU_GYRO_RATEMAX",
    "SDLOG_PROFILE",
    "SYS_AUTOSTART",
    "MAV_TYPE",
    "MC_AT_EN",
    "CA_AIRFRAME",
];

struct Msg(Vec<u8>);

impl Msg {
    fn new(t_us: u64) -> Msg {
        let mut v = Vec::with_capacity(64);
        v.extend_from_slice(&t_us.to_le_bytes());
        Msg(v)
    }
    fn u64(mut self, x: u64) -> Msg {
        self.0.extend_from_slice(&x.to_le_bytes());
        self
    }
    fn f32s(mut self, xs: &[f64]) -> Msg {
        for &x in xs {
            self.0.extend_from_slice(&(x as f32).to_le_bytes());
        }
        self
    }
    fn bytes(mut self, b: &[u8]) -> Msg {
        self.0.extend_from_slice(b);
        self
    }
}

/// The data payloads [`write`] writes for sample `k` of `s` at time `t_us`, in [`FORMATS`]
/// order (without msg_id and trailing padding). A sample index past the end, or a yaw channel
/// the record lacks, gives zeros.
pub fn sample_payloads(s: &Signals, k: usize, t_us: u64) -> [Vec<u8>; 6] {
    let g = |c: Channel| s.get(c).get(k).copied().unwrap_or(0.0);
    let t = t_us;
    let q = roll_pitch_yaw_to_quat(g(Channel::Roll), g(Channel::Pitch), g(Channel::Yaw));
    let q_d = roll_pitch_yaw_to_quat(g(Channel::RollSp), g(Channel::PitchSp), g(Channel::YawSp));
    [
        // timestamp, timestamp_sample, q, delta_q_reset, quat_reset_counter
        Msg::new(t).u64(t).f32s(&q).f32s(&[0.0; 4]).bytes(&[0]).0,
        // timestamp, yaw_sp_move_rate, q_d, thrust_body, reset_integral, fw_control_yaw_wheel
        Msg::new(t)
            .f32s(&[0.0])
            .f32s(&q_d)
            .f32s(&[0.0, 0.0, -0.5])
            .bytes(&[0, 0])
            .0,
        // timestamp, timestamp_sample, xyz, xyz_derivative
        Msg::new(t)
            .u64(t)
            .f32s(&[
                g(Channel::RollRate),
                g(Channel::PitchRate),
                g(Channel::YawRate),
            ])
            .f32s(&[0.0; 3])
            .0,
        // timestamp, roll, pitch, yaw, thrust_body, reset_integral
        Msg::new(t)
            .f32s(&[
                g(Channel::RollRateSp),
                g(Channel::PitchRateSp),
                g(Channel::YawRateSp),
            ])
            .f32s(&[0.0, 0.0, -0.5])
            .bytes(&[0])
            .0,
        // timestamp, timestamp_sample, xyz
        Msg::new(t)
            .u64(t)
            .f32s(&[
                g(Channel::RollCmd),
                g(Channel::PitchCmd),
                g(Channel::YawCmd),
            ])
            .0,
        // timestamp, roll, pitch, yaw
        Msg::new(t)
            .f32s(&[
                g(Channel::RollExc),
                g(Channel::PitchExc),
                g(Channel::YawExc),
            ])
            .0,
    ]
}

/// Writes the definitions [`write`] uses ([`FORMATS`], info, `params`) to a fresh writer.
///
/// # Errors
/// Whatever `w` returns.
pub fn write_definitions<W: Write>(
    w: &mut Writer<W>,
    params: &BTreeMap<String, f64>,
) -> io::Result<()> {
    for (name, fields) in FORMATS {
        w.format(name, fields)?;
    }
    w.info("sys_name", "vrft")?;
    w.info("ver_sw", env!("CARGO_PKG_VERSION"))?;
    w.info("ver_hw", "VRFT_SIM")?;
    for (k, &v) in params {
        if INT_PARAMS.contains(&k.as_str()) && v.fract() == 0.0 && v.abs() < 2e9 {
            w.param_i32(k, v as i32)?;
        } else {
            w.param_f32(k, v as f32)?;
        }
    }
    Ok(())
}

/// Writes `s` as a PX4 ULog: `vehicle_attitude.q` (roll, pitch, yaw 0), `vehicle_attitude_setpoint.q_d`,
/// `vehicle_angular_velocity.xyz`, `vehicle_rates_setpoint`, `vehicle_torque_setpoint.xyz`
/// (the total moment command) and `vrft_excitation` (`roll`, `pitch`), one message of each per
/// sample with the sample's time as `timestamp` (µs, rounded), a sync marker every second, and
/// `params` as parameters (float, except PX4's integer ones).
///
/// Values are stored as float32, so a read-back matches to float32 precision.
///
/// # Errors
/// `InvalidInput` when a sample time is negative or not finite; else whatever `out` returns.
pub fn write<W: Write>(s: &Signals, params: &BTreeMap<String, f64>, out: W) -> io::Result<()> {
    let to_us = |t: f64| -> io::Result<u64> {
        if (0.0..1.8e13).contains(&t) {
            Ok((t * 1e6).round() as u64)
        } else {
            Err(invalid(format!(
                "sample time {t} s cannot be a ULog timestamp (µs since boot, ≥ 0)"
            )))
        }
    };
    let start = s.time_s.first().map_or(Ok(0), |&t| to_us(t))?;
    let mut w = Writer::new(out, start)?;
    write_definitions(&mut w, params)?;
    let mut ids = [0u16; 6];
    for (i, (name, _)) in FORMATS.iter().enumerate() {
        ids[i] = w.subscribe(name, 0)?;
    }
    let per_second = if s.ts > 0.0 {
        (1.0 / s.ts).round().max(1.0) as usize
    } else {
        250
    };
    for k in 0..s.len() {
        let t = to_us(s.time_s.get(k).copied().unwrap_or(0.0))?;
        let msgs = sample_payloads(s, k, t);
        for (id, m) in ids.iter().zip(msgs) {
            w.data(*id, &m)?;
        }
        if (k + 1) % per_second == 0 {
            w.sync()?;
        }
    }
    w.finish().map(|_| ())
}
