//! Tests of the tlog reader and writer (issue 5): byte-exact frames (made with pymavlink 2.4.50,
//! a comment on each byte), resynchronisation, CRC and dialect edge cases, the vehicle choice,
//! the clock mapping, the write → read → grid round trip, corruption sweeps, and the counts of
//! the real logs in `../shared/real-logs` against `counts.json` (skipped when absent).

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::{MavlinkVersion, Message};
use vrft::log::tlog;
use vrft::log::{Autopilot, LogData, LogError, ReadOptions};
use vrft::signals::resample::to_grid;
use vrft::signals::{Channel, Signals};

fn p() -> &'static Path {
    Path::new("test.tlog")
}

fn parse(bytes: &[u8]) -> Result<LogData, LogError> {
    tlog::read_bytes(bytes, p(), &ReadOptions::default())
}

fn parse_ok(bytes: &[u8]) -> LogData {
    match parse(bytes) {
        Ok(d) => d,
        Err(e) => panic!("parse failed: {e}"),
    }
}

fn count(d: &LogData, name: &str) -> u64 {
    d.streams
        .iter()
        .find(|s| s.name == name)
        .map_or(0, |s| s.count)
}

fn has_warning(d: &LogData, needle: &str) -> bool {
    d.warnings
        .iter()
        .map(ToString::to_string)
        .any(|w| w.contains(needle))
}

/// A record: the 8-byte big-endian timestamp, then the frame.
fn record(t_us: u64, frame: &[u8]) -> Vec<u8> {
    let mut v = t_us.to_be_bytes().to_vec();
    v.extend_from_slice(frame);
    v
}

/// MAVLink 1 HEARTBEAT from system 1, component 1 (pymavlink `heartbeat_encode(2, 3, 81, 5, 4, 3)`).
const V1_HEARTBEAT: [u8; 17] = [
    0xFE, // magic, MAVLink 1
    0x09, // payload length 9
    0x00, // sequence 0
    0x01, // system id 1
    0x01, // component id 1
    0x00, // message id 0 = HEARTBEAT
    0x05, 0x00, 0x00, 0x00, // custom_mode = 5 (LOITER), u32 LE
    0x02, // type = MAV_TYPE_QUADROTOR
    0x03, // autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    0x51, // base_mode
    0x04, // system_status = MAV_STATE_ACTIVE
    0x03, // mavlink_version 3
    0xC6, 0x41, // CRC 0x41C6 LE (CRC_EXTRA 50)
];

/// MAVLink 2 ATTITUDE with its trailing zeros trimmed (pitchspeed = yawspeed = 0 not sent).
const V2_ATTITUDE: [u8; 32] = [
    0xFD, // magic, MAVLink 2
    0x14, // payload length 20 (of 28: the last 8 zero bytes trimmed)
    0x00, // incompat flags
    0x00, // compat flags
    0x07, // sequence 7
    0x01, // system id 1
    0x01, // component id 1
    0x1E, 0x00, 0x00, // message id 30 = ATTITUDE, u24 LE
    0x40, 0xE2, 0x01, 0x00, // time_boot_ms = 123456
    0x00, 0x00, 0x80, 0x3E, // roll = 0.25
    0x00, 0x00, 0x00, 0xBF, // pitch = -0.5
    0x00, 0x00, 0x00, 0x00, // yaw = 0
    0x00, 0x00, 0xC0, 0x3F, // rollspeed = 1.5
    0x7D, 0x7D, // CRC 0x7D7D LE (CRC_EXTRA 39)
];

/// The same ATTITUDE 4 ms later, signed (key 0..31, link 0, timestamp 1000).
const V2_SIGNED_ATTITUDE: [u8; 45] = [
    0xFD, // magic
    0x14, // length 20
    0x01, // incompat flags: MAVLINK_IFLAG_SIGNED
    0x00, // compat flags
    0x08, // sequence 8
    0x01, 0x01, // system 1, component 1
    0x1E, 0x00, 0x00, // ATTITUDE
    0x44, 0xE2, 0x01, 0x00, // time_boot_ms = 123460
    0x00, 0x00, 0x80, 0x3E, // roll = 0.25
    0x00, 0x00, 0x00, 0xBF, // pitch = -0.5
    0x00, 0x00, 0x00, 0x00, // yaw = 0
    0x00, 0x00, 0xC0, 0x3F, // rollspeed = 1.5
    0x77, 0x6C, // CRC
    0x00, // signature: link id 0
    0xE8, 0x03, 0x00, 0x00, 0x00, 0x00, // signature timestamp 1000 (48-bit LE)
    0x66, 0x63, 0xD7, 0x6E, 0xBA, 0xEB, // signature (first 6 bytes of SHA-256)
];

#[test]
fn byte_exact_v1_v2_and_signed_frames() {
    let mut b = record(1_000_000, &V1_HEARTBEAT);
    b.extend(record(1_000_100, &V2_ATTITUDE));
    b.extend(record(1_000_200, &V2_SIGNED_ATTITUDE));
    let frames: Vec<_> = tlog::FrameReader::new(&b).collect();
    assert_eq!(frames.len(), 3);
    assert_eq!(frames[0].msgid, 0);
    assert_eq!(frames[0].version, MavlinkVersion::V1);
    assert_eq!(frames[0].time_us, 1_000_000);
    assert_eq!(frames[1].name, Some("ATTITUDE"));
    assert_eq!(frames[1].payload.len(), 20);
    assert_eq!(frames[1].offset, 8 + 17);
    assert!(frames[2].signed());
    assert_eq!(frames[2].record_len, 8 + 45);
    let d = parse_ok(&b);
    assert_eq!(count(&d, "HEARTBEAT"), 1);
    assert_eq!(count(&d, "ATTITUDE"), 2);
    assert_eq!(d.autopilot, Autopilot::Ardupilot);
    let roll = d.raw.get(Channel::Roll).expect("roll");
    assert_eq!(roll.t, vec![123.456, 123.460]);
    assert_eq!(roll.y, vec![0.25, 0.25]);
    // The trimmed pitchspeed comes back as 0.
    assert_eq!(d.raw.get(Channel::PitchRate).expect("q").y, vec![0.0, 0.0]);
    assert_eq!(d.raw.get(Channel::RollRate).expect("p").y, vec![1.5, 1.5]);
    assert!(has_warning(&d, "1 frame(s) are signed"));
    assert!(has_warning(&d, "LOITER"));
    assert!(!has_warning(&d, "skipped"));
}

#[test]
fn garbage_is_skipped_and_counted() {
    let mut b = record(1, &V1_HEARTBEAT);
    b.extend_from_slice(&[0x00, 0xFE, 0x13, 0xFD, 0x55, 0xAA, 0x01]); // 7 bytes of garbage, two fake magics
    b.extend(record(2, &V2_ATTITUDE));
    b.extend_from_slice(b"xyz"); // 3 more at the end
    let d = parse_ok(&b);
    assert_eq!(count(&d, "HEARTBEAT"), 1);
    assert_eq!(count(&d, "ATTITUDE"), 1);
    assert!(
        has_warning(&d, "7 byte(s) in 1 run(s) held no valid frame"),
        "{:?}",
        d.warnings
    );
    assert!(has_warning(&d, "the first at byte 25"));
    // Three bytes after a valid frame: too short for a record, so a cut one.
    assert!(has_warning(&d, "ends inside a record at byte 72 (3 bytes"));
}

#[test]
fn a_bad_crc_is_reported_and_the_next_frame_read() {
    let mut bad = V2_ATTITUDE;
    bad[14] ^= 0x01; // a bit of roll
    let mut b = record(1, &V1_HEARTBEAT);
    b.extend(record(2, &bad));
    b.extend(record(3, &V2_ATTITUDE));
    let d = parse_ok(&b);
    assert_eq!(count(&d, "ATTITUDE"), 1);
    assert!(
        has_warning(&d, "1 frame(s) failed the CRC check"),
        "{:?}",
        d.warnings
    );
    assert!(
        has_warning(&d, "40 byte(s) in 1 run(s)"),
        "{:?}",
        d.warnings
    );
}

#[test]
fn a_frame_cut_by_the_end_of_the_file_is_reported() {
    let mut b = record(1, &V1_HEARTBEAT);
    let whole = record(2, &V2_ATTITUDE);
    b.extend_from_slice(&whole[..20]);
    let d = parse_ok(&b);
    assert_eq!(count(&d, "HEARTBEAT"), 1);
    assert!(
        has_warning(
            &d,
            "ends inside a record at byte 25 (20 bytes of it present)"
        ),
        "{:?}",
        d.warnings
    );
    // Cut inside the timestamp.
    let d = parse_ok(&[record(1, &V1_HEARTBEAT), vec![0, 0, 0]].concat());
    assert!(has_warning(&d, "at byte 25 (3 bytes"));
}

/// Bitwise MCRF4XX, written independently of the library's table form.
fn crc_bitwise(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0x8408
            } else {
                crc >> 1
            };
        }
    }
    crc
}

/// A MAVLink 2 frame of any message id, payload and CRC_EXTRA.
fn v2_frame(sysid: u8, compid: u8, msgid: u32, payload: &[u8], extra: u8) -> Vec<u8> {
    let mut f = vec![
        0xFD,
        payload.len() as u8,
        0,
        0,
        0,
        sysid,
        compid,
        (msgid & 0xFF) as u8,
        ((msgid >> 8) & 0xFF) as u8,
        (msgid >> 16) as u8,
    ];
    f.extend_from_slice(payload);
    let mut body = f[1..].to_vec();
    body.push(extra);
    f.extend_from_slice(&crc_bitwise(&body).to_le_bytes());
    f
}

fn msg_frame(sysid: u8, compid: u8, m: &MavMessage) -> Vec<u8> {
    let mut payload = [0u8; 255];
    let n = m.ser(MavlinkVersion::V2, &mut payload);
    let id = m.message_id();
    v2_frame(sysid, compid, id, &payload[..n], MavMessage::extra_crc(id))
}

#[test]
fn ids_outside_the_dialect_are_counted_when_their_crc_can_be_valid() {
    let mut b = record(1, &V1_HEARTBEAT);
    b.extend(record(2, &v2_frame(1, 1, 0xFF_FFFE, &[1, 2, 3], 0x5A)));
    b.extend(record(3, &V1_HEARTBEAT));
    let d = parse_ok(&b);
    assert_eq!(count(&d, "UNKNOWN_16777214"), 1);
    assert_eq!(count(&d, "HEARTBEAT"), 2);
    assert!(has_warning(
        &d,
        "outside the ardupilotmega dialect (16777214)"
    ));
}

#[test]
fn a_frame_the_crate_cannot_decode_is_still_counted() {
    // HEARTBEAT with type 200: no MAV_TYPE has that value.
    let payload = [5, 0, 0, 0, 200, 3, 0x51, 4, 3];
    let mut b = record(1, &v2_frame(1, 1, 0, &payload, 50));
    b.extend(record(2, &V2_ATTITUDE));
    let d = parse_ok(&b);
    assert_eq!(count(&d, "HEARTBEAT"), 1);
    assert!(has_warning(
        &d,
        "1 HEARTBEAT frame(s) have a valid CRC but the mavlink crate cannot decode them"
    ));
}

fn heartbeat(autopilot: apm::MavAutopilot, mavtype: apm::MavType, mode: u32) -> MavMessage {
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: mode,
        mavtype,
        autopilot,
        base_mode: apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: apm::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn attitude(t_ms: u32, roll: f32) -> MavMessage {
    MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        time_boot_ms: t_ms,
        roll,
        pitch: 0.0,
        yaw: 0.0,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: 0.0,
    })
}

#[test]
fn ground_station_messages_are_ignored() {
    let gcs = heartbeat(
        apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
        apm::MavType::MAV_TYPE_GCS,
        0,
    );
    let veh = heartbeat(
        apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        apm::MavType::MAV_TYPE_QUADROTOR,
        0,
    );
    let mut b = Vec::new();
    for k in 0..20u32 {
        let t = 1_700_000_000_000_000 + u64::from(k) * 20_000;
        if k % 5 == 0 {
            b.extend(record(t, &msg_frame(255, 190, &gcs)));
            b.extend(record(t, &msg_frame(1, 1, &veh)));
        }
        b.extend(record(t, &msg_frame(1, 1, &attitude(1000 + 20 * k, 0.1))));
        // Something at sysid 255 that looks like attitude data must not leak in.
        b.extend(record(t, &msg_frame(255, 190, &attitude(50 + 20 * k, 0.9))));
    }
    let d = parse_ok(&b);
    assert_eq!(count(&d, "ATTITUDE"), 40);
    assert_eq!(count(&d, "HEARTBEAT"), 8);
    assert_eq!(d.autopilot, Autopilot::Ardupilot);
    let roll = d.raw.get(Channel::Roll).expect("roll");
    assert_eq!(roll.len(), 20);
    assert!(roll.y.iter().all(|&y| (y - 0.1).abs() < 1e-7));
    assert!((roll.t[0] - 1.0).abs() < 1e-12);
    assert!(!has_warning(&d, "several vehicles"));
}

#[test]
fn sysid_chooses_among_several_vehicles() {
    let veh = heartbeat(
        apm::MavAutopilot::MAV_AUTOPILOT_PX4,
        apm::MavType::MAV_TYPE_QUADROTOR,
        3 << 16,
    );
    let mut b = Vec::new();
    for k in 0..10u32 {
        let t = 1_000_000 + u64::from(k) * 10_000;
        b.extend(record(t, &msg_frame(1, 1, &veh)));
        b.extend(record(t, &msg_frame(2, 1, &veh)));
        b.extend(record(t, &msg_frame(1, 1, &attitude(20 * k, 0.1))));
        b.extend(record(t, &msg_frame(2, 1, &attitude(20 * k, 0.2))));
        b.extend(record(t, &msg_frame(2, 1, &attitude(20 * k + 10, 0.2))));
    }
    let d = parse_ok(&b);
    assert!(has_warning(&d, "several vehicles"), "{:?}", d.warnings);
    assert!(has_warning(&d, "read system 2"));
    assert!(has_warning(&d, "POSCTL"));
    assert_eq!(d.autopilot, Autopilot::Px4);
    assert!(d
        .raw
        .get(Channel::Roll)
        .expect("roll")
        .y
        .iter()
        .all(|&y| (y - 0.2).abs() < 1e-7));
    let one = tlog::read_bytes(
        &b,
        p(),
        &ReadOptions {
            sysid: Some(1),
            instance: None,
            ..Default::default()
        },
    )
    .expect("sysid 1");
    let roll = one.raw.get(Channel::Roll).expect("roll");
    assert_eq!(roll.len(), 10);
    assert!(roll.y.iter().all(|&y| (y - 0.1).abs() < 1e-7));
    assert!(!has_warning(&one, "several vehicles"));
    let err = tlog::read_bytes(
        &b,
        p(),
        &ReadOptions {
            sysid: Some(7),
            instance: None,
            ..Default::default()
        },
    );
    match err {
        Err(LogError::Unsupported { message, .. }) => {
            assert!(
                message.contains("no messages from system id 7"),
                "{message}"
            );
            assert!(message.contains("1 (PX4"), "{message}");
        }
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

#[test]
fn messages_without_a_time_field_are_put_on_the_vehicle_clock() {
    let veh = heartbeat(
        apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        apm::MavType::MAV_TYPE_QUADROTOR,
        0,
    );
    let base_us: u64 = 1_700_000_000_000_000;
    let mut b = Vec::new();
    for k in 0..200u64 {
        let boot_ms = 5000 + 20 * k; // vehicle clock
                                     // Link latency 50 ms, plus 0-7 ms of jitter on most messages.
        let jitter = if k % 10 == 0 {
            0
        } else {
            (k * 7919) % 8 * 1000
        };
        let recv = base_us + boot_ms * 1000 + 50_000 + jitter;
        if k % 50 == 0 {
            b.extend(record(recv, &msg_frame(1, 1, &veh)));
        }
        b.extend(record(
            recv,
            &msg_frame(1, 1, &attitude(boot_ms as u32, 0.0)),
        ));
        let pid = MavMessage::PID_TUNING(apm::PID_TUNING_DATA {
            desired: 0.5,
            achieved: 0.25,
            FF: 0.01,
            P: 0.02,
            I: 0.03,
            D: 0.04,
            axis: apm::PidTuningAxis::PID_TUNING_ROLL,
            SRate: 0.0,
            PDmod: 0.0,
        });
        // PID_TUNING has no time field: it arrives 10 ms after the ATTITUDE, with no jitter.
        b.extend(record(
            base_us + boot_ms * 1000 + 60_000,
            &msg_frame(1, 1, &pid),
        ));
    }
    let d = parse_ok(&b);
    let cmd = d
        .raw
        .get(Channel::RollCmd)
        .expect("roll_cmd from PID_TUNING");
    assert_eq!(cmd.len(), 200);
    for (k, (&t, &y)) in cmd.t.iter().zip(&cmd.y).enumerate() {
        let want = 5.0 + 0.02 * k as f64 + 0.010;
        assert!((t - want).abs() < 1e-6, "sample {k}: {t} vs {want}");
        assert!((y - 0.10).abs() < 1e-6);
    }
    let rate = d
        .raw
        .get(Channel::RollRate)
        .expect("rate from PID_TUNING.achieved");
    assert!((rate.y[0] - 0.25).abs() < 1e-9);
    let sp = d.raw.get(Channel::RollRateSp).expect("rate sp");
    assert!((sp.y[0] - 0.5).abs() < 1e-9);
    // 50 Hz: the inner loop is refused with the ArduPilot advice.
    assert!(
        has_warning(&d, "inner (rate) loop cannot be tuned"),
        "{:?}",
        d.warnings
    );
    assert!(has_warning(&d, "SRn_EXTRA1"));
}

fn record_signals(n: usize) -> Signals {
    let mut s = Signals::zeros(n, 0.004, 12.0);
    for c in Channel::ALL {
        let i = c.index() as f64;
        for (k, y) in s.get_mut(c).iter_mut().enumerate() {
            let t = k as f64 * 0.004;
            *y = 0.3 * (t * (1.0 + i) + i).sin() + 0.01 * i;
        }
    }
    for (k, y) in s.get_mut(Channel::RollExc).iter_mut().enumerate() {
        *y = if (k / 7) % 2 == 0 { 0.05 } else { -0.05 };
    }
    s
}

#[test]
fn write_read_grid_round_trip_within_float32() {
    let s = record_signals(2500);
    let mut bytes = Vec::new();
    tlog::write(&s, &mut bytes).expect("write");
    let d = parse_ok(&bytes);
    assert_eq!(count(&d, "ATTITUDE"), 2500);
    assert_eq!(count(&d, "ATTITUDE_TARGET"), 2500);
    assert_eq!(count(&d, "ACTUATOR_CONTROL_TARGET"), 2500);
    assert_eq!(count(&d, "NAMED_VALUE_FLOAT"), 5000);
    assert_eq!(count(&d, "HEARTBEAT"), 10); // 10 s at 1 Hz
    assert!(
        d.warnings
            .iter()
            .map(ToString::to_string)
            .all(|w| !w.contains("skipped") && !w.contains("CRC")),
        "{:?}",
        d.warnings
    );
    // 250 Hz on every channel: fast enough for both loops, so no rate warning.
    assert!(!has_warning(&d, "cannot be tuned"), "{:?}", d.warnings);
    let g = to_grid(&d.raw, None).expect("grid").signals;
    assert_eq!(g.ts, 0.004);
    assert_eq!(g.len(), s.len());
    for (a, b) in g.time_s.iter().zip(&s.time_s) {
        assert!((a - b).abs() < 1e-9);
    }
    for c in Channel::ALL {
        for (k, (a, b)) in g.get(c).iter().zip(s.get(c)).enumerate() {
            assert!(
                (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                "{} sample {k}: {a} vs {b}",
                c.name()
            );
        }
    }
    // Through a file, as a user reads it.
    let path =
        std::env::temp_dir().join(format!("vrft-tlog-roundtrip-{}.tlog", std::process::id()));
    std::fs::write(&path, &bytes).expect("temp file");
    let from_file = tlog::read(&path, &ReadOptions::default());
    let _ = std::fs::remove_file(&path);
    assert_eq!(
        from_file.expect("read").raw.get(Channel::RollCmd),
        d.raw.get(Channel::RollCmd)
    );
}

#[test]
fn writer_refuses_times_a_tlog_cannot_hold() {
    let mut s = Signals::zeros(3, 0.004, 0.0);
    s.time_s[1] = -1.0;
    let mut out = Vec::new();
    let e = tlog::write(&s, &mut out).expect_err("negative time");
    assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
}

fn sweep(bytes: &[u8], label: &str) {
    let start = Instant::now();
    let n = bytes.len();
    let step = (n / 300).max(1);
    for cut in (0..n).step_by(step) {
        let _ = parse(&bytes[..cut]);
    }
    let mut flipped = bytes.to_vec();
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    for _ in 0..300 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let i = (x % n as u64) as usize;
        flipped[i] ^= 1 << (x >> 61);
        let _ = parse(&flipped);
    }
    assert!(
        start.elapsed() < Duration::from_secs(30),
        "{label}: corruption sweep took {:?}",
        start.elapsed()
    );
}

#[test]
fn corruption_sweep_on_a_written_log() {
    let s = record_signals(300);
    let mut bytes = Vec::new();
    tlog::write(&s, &mut bytes).expect("write");
    sweep(&bytes, "written");
    // A file of magic bytes only: every byte a candidate, none a frame.
    let fe = vec![0xFEu8; 100_000];
    let t = Instant::now();
    assert!(matches!(parse(&fe), Err(LogError::Corrupt { .. })));
    assert!(t.elapsed() < Duration::from_secs(5));
    assert!(matches!(parse(&[]), Err(LogError::Corrupt { .. })));
}

fn real_tlogs() -> Option<Vec<(String, BTreeMap<String, u64>)>> {
    let counts = common::real_logs()?.join("counts.json");
    let text = std::fs::read_to_string(&counts)
        .unwrap_or_else(|e| panic!("{}: {e} (../shared/real-logs is present)", counts.display()));
    let json: serde_json::Value = serde_json::from_str(&text).expect("counts.json parses");
    let mut out = Vec::new();
    for (name, entry) in json.as_object().expect("object") {
        if entry.get("format").and_then(|f| f.as_str()) != Some("tlog") {
            continue;
        }
        let counts = entry
            .get("counts")
            .and_then(|c| c.as_object())
            .map(|o| {
                o.iter()
                    .map(|(k, v)| (k.clone(), v.as_u64().unwrap_or(0)))
                    .collect()
            })
            .unwrap_or_default();
        out.push((name.clone(), counts));
    }
    Some(out)
}

#[test]
fn real_tlogs_match_counts_json() {
    let Some(logs) = real_tlogs() else { return };
    assert!(!logs.is_empty());
    for (name, want) in logs {
        let path = common::real_log(&name).expect("the folder is present");
        let d =
            tlog::read(&path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
        let got: BTreeMap<String, u64> = d
            .streams
            .iter()
            .map(|s| (s.name.clone(), s.count))
            .collect();
        assert_eq!(got, want, "{name}");
    }
}

#[test]
fn real_ardusub_log_reads_the_vehicle_not_the_gcs() {
    let Some(path) = common::real_log("rust-mavlink/log.tlog") else {
        return;
    };
    let d = tlog::read(&path, &ReadOptions::default()).expect("read");
    // Vehicle: sysid 1, ArduSub (MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA) in MANUAL;
    // the 34 GCS heartbeats from sysid 255 (MAV_AUTOPILOT_INVALID) are counted, not used.
    assert_eq!(d.autopilot, Autopilot::Ardupilot);
    assert_eq!(count(&d, "HEARTBEAT"), 46);
    assert!(
        has_warning(&d, "flight modes (HEARTBEAT): MANUAL"),
        "{:?}",
        d.warnings
    );
    assert!(!has_warning(&d, "several vehicles"));
    let roll = d.raw.get(Channel::Roll).expect("ATTITUDE roll");
    assert_eq!(roll.len(), 36);
    // Vehicle clock (time_boot_ms), not the recording computer's Unix time (1632843970 s).
    // This SITL clock jumps 631 s forward after the first ATTITUDE (pymavlink shows the same
    // time_boot_ms: 76673990, then 77305506 … 77315797).
    assert_eq!(roll.t[0], 76673.990);
    assert_eq!(roll.t[1], 77305.506);
    assert_eq!(roll.t[35], 77315.797);
    assert!(roll.t.windows(2).all(|w| w[0] <= w[1]));
    // Streams on the same clock.
    let att = d
        .streams
        .iter()
        .find(|s| s.name == "ATTITUDE")
        .expect("stream");
    assert!((att.last_s.unwrap_or(0.0) - roll.t[35]).abs() < 1.0);
    // ~3 Hz ATTITUDE: too slow for either loop, with the advice.
    assert!(has_warning(&d, "inner (rate) loop cannot be tuned"));
    assert!(has_warning(&d, "outer (attitude) loop cannot be tuned"));
    assert!(has_warning(&d, "MAV_CMD_SET_MESSAGE_INTERVAL"));
    // Choosing the GCS gives no channels; an absent sysid is an error naming the systems.
    let gcs = tlog::read(
        &path,
        &ReadOptions {
            sysid: Some(255),
            instance: None,
            ..Default::default()
        },
    )
    .expect("gcs");
    assert!(gcs.raw.get(Channel::Roll).is_none());
    match tlog::read(
        &path,
        &ReadOptions {
            sysid: Some(42),
            instance: None,
            ..Default::default()
        },
    ) {
        Err(LogError::Unsupported { message, .. }) => {
            assert!(message.contains("1 (ArduPilot"), "{message}");
            assert!(message.contains("255 (ground station"), "{message}");
        }
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

#[test]
fn real_battery_status_capture_reports_its_trailing_bytes() {
    let Some(path) = common::real_log("pymavlink/capture.mav2.battery_status.tlog") else {
        return;
    };
    let d = tlog::read(&path, &ReadOptions::default()).expect("read");
    assert_eq!(count(&d, "BATTERY_STATUS"), 1);
    // 70 bytes = one 56-byte record + 14 bytes pymavlink reports as BAD_DATA.
    assert!(
        has_warning(&d, "14 byte(s) in 1 run(s)"),
        "{:?}",
        d.warnings
    );
}

#[test]
fn a_real_log_cut_mid_frame_gives_the_frames_before_the_cut() {
    let Some(path) = common::real_log("rust-mavlink/log.tlog") else {
        return;
    };
    let bytes = std::fs::read(&path).expect("the real log reads");
    let whole = parse_ok(&bytes);
    let half = parse_ok(&bytes[..bytes.len() / 2]);
    let total = |d: &LogData| d.streams.iter().map(|s| s.count).sum::<u64>();
    assert!(total(&half) > 0 && total(&half) < total(&whole));
    assert!(
        has_warning(&half, "ends inside a record at byte"),
        "{:?}",
        half.warnings
    );
    assert!(!has_warning(&whole, "ends inside a record"));
    // And through the format dispatch of `log::read`.
    let via =
        vrft::log::read(&path, vrft::log::Format::Tlog, &ReadOptions::default()).expect("read");
    assert_eq!(total(&via), total(&whole));
}

#[test]
fn corruption_sweep_on_the_real_log() {
    let Some(path) = common::real_log("rust-mavlink/log.tlog") else {
        return;
    };
    let bytes = std::fs::read(&path).expect("the real log reads");
    sweep(&bytes, "log.tlog");
}
