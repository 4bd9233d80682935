//! The PX4 topic → canonical channel mapping (METHOD §1), shared by the ULog reader and the MCAP
//! reader (px4_msgs over ROS 2). A reader decodes each message and hands the mapper the topic
//! name, the message time and a field look-up; the mapper keeps only what vrft needs.
//!
//! | topic | fields | channels |
//! |---|---|---|
//! | `vehicle_attitude` | `q[0..4]` (w, x, y, z) | roll, pitch (ZYX Euler) |
//! | `vehicle_attitude_setpoint` | `q_d[0..4]` | roll_sp, pitch_sp |
//! | `vehicle_angular_velocity` | `xyz[0..3]` | roll_rate, pitch_rate |
//! | `vehicle_rates_setpoint` | `roll`, `pitch` | roll_rate_sp, pitch_rate_sp |
//! | `vehicle_torque_setpoint` | `xyz[0..3]` | roll_cmd, pitch_cmd |
//! | `actuator_controls_0` (older) | `control[0..2]` | roll_cmd, pitch_cmd |
//!
//! Older logs without `vehicle_angular_velocity` take the rates from `vehicle_attitude`
//! (`rollspeed`, `pitchspeed`) or `sensor_combined` (`gyro_rad[0..2]`), in that order.

use crate::signals::{Channel, RawSignals, Series};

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

/// Roll and pitch (ZYX Euler, PX4's convention) of a unit quaternion (w, x, y, z).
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

#[derive(Default)]
struct RateSources {
    angular_velocity: [Series; 2],
    attitude_speed: [Series; 2],
    sensor_combined: [Series; 2],
    torque: [Series; 2],
    actuator_controls: [Series; 2],
}

/// Collects PX4 messages into canonical series.
#[derive(Default)]
pub struct Px4Mapper {
    raw: RawSignals,
    src: RateSources,
}

fn get4(field: &dyn Fn(&str) -> Option<f64>, name: &str) -> Option<[f64; 4]> {
    Some([
        field(&format!("{name}[0]"))?,
        field(&format!("{name}[1]"))?,
        field(&format!("{name}[2]"))?,
        field(&format!("{name}[3]"))?,
    ])
}

fn push2(dst: &mut [Series; 2], t: f64, a: Option<f64>, b: Option<f64>) {
    if let (Some(a), Some(b)) = (a, b) {
        dst[0].push(t, a);
        dst[1].push(t, b);
    }
}

impl Px4Mapper {
    /// A mapper with nothing collected.
    pub fn new() -> Px4Mapper {
        Px4Mapper::default()
    }

    /// True when messages of this topic (any prefix or version suffix) feed a channel.
    pub fn wants(topic: &str) -> bool {
        matches!(
            base_topic(topic),
            "vehicle_attitude"
                | "vehicle_attitude_setpoint"
                | "vehicle_angular_velocity"
                | "vehicle_rates_setpoint"
                | "vehicle_torque_setpoint"
                | "actuator_controls_0"
                | "sensor_combined"
        )
    }

    /// Takes one message. `t_s` is the message's own `timestamp` in seconds; `field` looks a
    /// field up by name, arrays as `name[i]`.
    pub fn push(&mut self, topic: &str, t_s: f64, field: &dyn Fn(&str) -> Option<f64>) {
        match base_topic(topic) {
            "vehicle_attitude" => {
                if let Some(q) = get4(field, "q") {
                    let (r, p) = quat_to_roll_pitch(q);
                    self.raw.series_mut(Channel::Roll).push(t_s, r);
                    self.raw.series_mut(Channel::Pitch).push(t_s, p);
                }
                push2(
                    &mut self.src.attitude_speed,
                    t_s,
                    field("rollspeed"),
                    field("pitchspeed"),
                );
            }
            "vehicle_attitude_setpoint" => {
                let q = get4(field, "q_d");
                let (r, p) = match q {
                    Some(q) => {
                        let (r, p) = quat_to_roll_pitch(q);
                        (Some(r), Some(p))
                    }
                    None => (field("roll_body"), field("pitch_body")),
                };
                if let (Some(r), Some(p)) = (r, p) {
                    self.raw.series_mut(Channel::RollSp).push(t_s, r);
                    self.raw.series_mut(Channel::PitchSp).push(t_s, p);
                }
            }
            "vehicle_angular_velocity" => push2(
                &mut self.src.angular_velocity,
                t_s,
                field("xyz[0]"),
                field("xyz[1]"),
            ),
            "vehicle_rates_setpoint" => {
                if let (Some(r), Some(p)) = (field("roll"), field("pitch")) {
                    self.raw.series_mut(Channel::RollRateSp).push(t_s, r);
                    self.raw.series_mut(Channel::PitchRateSp).push(t_s, p);
                }
            }
            "vehicle_torque_setpoint" => {
                push2(&mut self.src.torque, t_s, field("xyz[0]"), field("xyz[1]"))
            }
            "actuator_controls_0" => push2(
                &mut self.src.actuator_controls,
                t_s,
                field("control[0]"),
                field("control[1]"),
            ),
            "sensor_combined" => push2(
                &mut self.src.sensor_combined,
                t_s,
                field("gyro_rad[0]"),
                field("gyro_rad[1]"),
            ),
            _ => {}
        }
    }

    /// The canonical series, with a note of which source fed the rates and the commands.
    pub fn finish(self) -> (RawSignals, Vec<String>) {
        let Px4Mapper { mut raw, src } = self;
        let mut notes = Vec::new();
        let pick = |cands: Vec<(&'static str, [Series; 2])>| cands.into_iter().find(|(_, s)| !s[0].is_empty());
        if let Some((name, [r, p])) = pick(vec![
            ("vehicle_angular_velocity", src.angular_velocity),
            ("vehicle_attitude rollspeed/pitchspeed", src.attitude_speed),
            ("sensor_combined gyro_rad", src.sensor_combined),
        ]) {
            if name != "vehicle_angular_velocity" {
                notes.push(format!("no vehicle_angular_velocity in the log: rates taken from {name}"));
            }
            raw.series[Channel::RollRate.index()] = Some(r);
            raw.series[Channel::PitchRate.index()] = Some(p);
        }
        if let Some((name, [r, p])) = pick(vec![
            ("vehicle_torque_setpoint", src.torque),
            ("actuator_controls_0", src.actuator_controls),
        ]) {
            if name != "vehicle_torque_setpoint" {
                notes.push(format!("no vehicle_torque_setpoint in the log: moment commands taken from {name}"));
            }
            raw.series[Channel::RollCmd.index()] = Some(r);
            raw.series[Channel::PitchCmd.index()] = Some(p);
        }
        (raw, notes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_lose_prefix_and_version() {
        assert_eq!(base_topic("/fmu/out/vehicle_attitude_v1"), "vehicle_attitude");
        assert_eq!(base_topic("vehicle_torque_setpoint"), "vehicle_torque_setpoint");
        assert_eq!(base_topic("/fmu/out/vehicle_angular_velocity"), "vehicle_angular_velocity");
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
    }
}
