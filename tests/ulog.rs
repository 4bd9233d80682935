//! Tests of the PX4 ULog reader and writer (issue 6): per-topic counts on the real logs of
//! `../shared/real-logs` against `counts.json` (pyulog's numbers), byte-exact frames, the
//! write → read → grid round trip, multi-instance selection, appended data, truncation and
//! corruption sweeps.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use vrft::log::px4::Px4ControllerParams;
use vrft::log::ulog::{self, Writer};
use vrft::log::{Autopilot, LogData, ReadOptions};
use vrft::signals::resample::to_grid;
use vrft::signals::{Axis, Channel, Signals};

fn real(name: &str) -> Option<PathBuf> {
    common::real_log(name)
}

fn mem(bytes: &[u8]) -> LogData {
    ulog::read_bytes(bytes, Path::new("<test>"), &ReadOptions::default()).unwrap()
}

fn count(d: &LogData, name: &str) -> u64 {
    d.streams
        .iter()
        .find(|s| s.name == name)
        .map_or(0, |s| s.count)
}

// ---------------------------------------------------------------- real logs vs counts.json

#[test]
fn every_real_ulog_has_the_counts_pyulog_reports() {
    let Some(counts) = real("counts.json") else {
        return;
    };
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(counts).unwrap()).unwrap();
    let mut seen = 0;
    for (file, entry) in json.as_object().unwrap() {
        if entry["format"] != "ulog" {
            continue;
        }
        let Some(path) = real(file) else { continue };
        let d = ulog::read(&path, &ReadOptions::default()).unwrap();
        eprintln!(
            "{file}: {} streams, warnings: {:#?}",
            d.streams.len(),
            d.warnings
        );
        assert_eq!(d.autopilot, Autopilot::Px4);
        let want = entry["counts"].as_object().unwrap();
        for (topic, n) in want {
            assert_eq!(count(&d, topic), n.as_u64().unwrap(), "{file}: {topic}");
        }
        // and nothing pyulog does not list (it leaves out topics with no data)
        for s in d.streams.iter().filter(|s| s.count > 0) {
            assert!(
                want.contains_key(&s.name),
                "{file}: extra stream {}",
                s.name
            );
        }
        for s in &d.streams {
            if let (Some(a), Some(b)) = (s.first_s, s.last_s) {
                assert!(a <= b, "{file}: {} spans {a}..{b}", s.name);
            }
        }
        seen += 1;
    }
    eprintln!("{seen} real ULog files checked");
}

#[test]
fn real_log_channels_come_from_the_right_topics() {
    // SITL log with the modern topic set: each channel has one sample per message
    let Some(p) = real("pyulog/sample_px4_events.ulg") else {
        return;
    };
    let d = ulog::read(&p, &ReadOptions::default()).unwrap();
    let n = |c: Channel| d.raw.get(c).map_or(0, |s| s.len());
    // counts.json: vehicle_torque_setpoint 1558, vehicle_angular_velocity 1558,
    // vehicle_attitude 622, vehicle_rates_setpoint 1548, vehicle_attitude_setpoint 624
    assert_eq!(n(Channel::RollCmd), 1558);
    assert_eq!(n(Channel::PitchRate), 1558);
    assert_eq!(n(Channel::Roll), 622);
    assert_eq!(n(Channel::RollRateSp), 1548);
    assert_eq!(n(Channel::PitchSp), 624);
    assert_eq!(n(Channel::RollExc), 0);
    // the controller in the log (values as pyulog 1.3.0 reads them, float32 shown shortest)
    let c = Px4ControllerParams::from_params(&d.params).unwrap();
    assert_eq!(
        (c.roll_rate.p, c.roll_rate.i, c.roll_rate.d),
        (0.15, 0.2, 0.003)
    );
    assert_eq!(
        (c.roll_rate.k, c.roll_p, c.loop_rate_hz),
        (1.05, 6.5, Some(800.0))
    );
    let g = c.gains();
    assert!((g.inner_p[(0, 0)] - 1.05 * 0.15).abs() < 1e-12);
    // the grid: torque set-point stream, 50 Hz
    let grid = to_grid(&d.raw, None).unwrap();
    assert!(
        (grid.signals.ts - 0.02).abs() < 0.002,
        "ts {}",
        grid.signals.ts
    );

    // 2016 log: no vehicle_angular_velocity or vehicle_torque_setpoint
    let Some(p) = real("pyulog/sample.ulg") else {
        return;
    };
    let d = ulog::read(&p, &ReadOptions::default()).unwrap();
    assert_eq!(d.raw.get(Channel::RollCmd).map(|s| s.len()), Some(3269)); // actuator_controls_0
    assert_eq!(d.raw.get(Channel::RollRate).map(|s| s.len()), Some(6461)); // vehicle_attitude
    assert!(d
        .warnings
        .iter()
        .map(ToString::to_string)
        .any(|w| w.contains("rates taken from vehicle_attitude")));
    assert!(d
        .warnings
        .iter()
        .map(ToString::to_string)
        .any(|w| w.contains("moment commands taken from actuator_controls_0")));
    // pyulog: 4 dropouts, 119 ms in all; 6 parameter changes
    assert!(
        d.warnings
            .iter()
            .map(ToString::to_string)
            .any(|w| w.starts_with("4 logging dropouts (119 ms")),
        "{:?}",
        d.warnings
    );
    assert!(d
        .warnings
        .iter()
        .map(ToString::to_string)
        .any(|w| w.contains("parameter") && w.contains("changed")));
    assert_eq!(d.params.get("MC_ROLLRATE_P"), Some(&0.14));
    assert!(Px4ControllerParams::from_params(&d.params).is_some_and(|c| c.roll_rate.k == 1.0));
}

#[test]
fn real_log_default_params_and_logged_strings() {
    let Some(p) = real("pyulog/sample_logging_tagged_and_default_params.ulg") else {
        return;
    };
    let d = ulog::read(&p, &ReadOptions::default()).unwrap();
    // pyulog: 696 parameters; default-parameter messages only add names that are not there
    assert!(d.params.len() >= 696, "{}", d.params.len());
    assert_eq!(d.params.get("IMU_GYRO_RATEMAX"), Some(&800.0));
    let Some(p) = real("px4-ulog-rs/6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg") else {
        return;
    };
    // two logged strings, levels '3' (error) and '4' (warning): both reported
    let d = ulog::read(&p, &ReadOptions::default()).unwrap();
    let logged: Vec<String> = d
        .warnings
        .iter()
        .map(ToString::to_string)
        .filter(|w| w.starts_with("logged "))
        .collect();
    assert_eq!(logged.len(), 2, "{:?}", d.warnings);
}

#[test]
fn real_appended_log_reads_past_the_appended_offset() {
    let Some(p) = real("pyulog/sample_appended_multiple.ulg") else {
        return;
    };
    let d = ulog::read(&p, &ReadOptions::default()).unwrap();
    common::assert_warned(&d.warnings, &["appended data"]);
    assert_eq!(count(&d, "actuator_outputs#1"), 96);
}

// ---------------------------------------------------------------- byte-exact frames

/// A message: u16 payload size, u8 type, payload.
fn msg(out: &mut Vec<u8>, ty: u8, payload: &[u8]) {
    out.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    out.push(ty);
    out.extend_from_slice(payload);
}

/// Header + flag bits (optionally DATA_APPENDED with one offset).
fn header(out: &mut Vec<u8>, appended: Option<u64>) {
    out.extend_from_slice(b"ULog\x01\x12\x35"); // magic
    out.push(1); // version
    out.extend_from_slice(&1_000_000u64.to_le_bytes()); // start timestamp, µs
    let mut b = vec![0u8; 40]; // compat[8], incompat[8], appended_offsets[3] (u64)
    if let Some(o) = appended {
        b[8] = 1; // incompat bit 0: DATA_APPENDED
        b[16..24].copy_from_slice(&o.to_le_bytes());
    }
    msg(out, b'B', &b);
}

/// vehicle_angular_velocity data: msg_id, timestamp, xyz[3] (float32).
fn av(out: &mut Vec<u8>, id: u16, t_us: u64, x: f32, y: f32) {
    let mut p = id.to_le_bytes().to_vec(); // msg_id
    p.extend_from_slice(&t_us.to_le_bytes()); // timestamp
    for v in [x, y, 0.0] {
        p.extend_from_slice(&v.to_le_bytes()); // xyz[i]
    }
    msg(out, b'D', &p);
}

fn small_log() -> Vec<u8> {
    let mut f = Vec::new();
    header(&mut f, None); // 16 + 43 bytes
    msg(
        &mut f,
        b'F',
        b"vehicle_angular_velocity:uint64_t timestamp;float[3] xyz;",
    );
    // nested type: a wrapper holding two vectors and trailing padding
    msg(&mut f, b'F', b"vec2:float a;float b;");
    msg(
        &mut f,
        b'F',
        b"pair_topic:uint64_t timestamp;vec2[2] v;uint8_t x;uint8_t[3] _padding0;",
    );
    // parameter: key length 19, "float MC_ROLLRATE_P", value 0.15f32
    let mut p = vec![19u8];
    p.extend_from_slice(b"float MC_ROLLRATE_P");
    p.extend_from_slice(&0.15f32.to_le_bytes());
    msg(&mut f, b'P', &p);
    // default parameter: flags 1 (system default), "int32_t SYS_AUTOSTART" = 4001
    let mut q = vec![1u8, 21];
    q.extend_from_slice(b"int32_t SYS_AUTOSTART");
    q.extend_from_slice(&4001i32.to_le_bytes());
    msg(&mut f, b'Q', &q);
    // subscriptions: multi_id, msg_id (u16), name
    msg(&mut f, b'A', b"\x00\x00\x00vehicle_angular_velocity");
    msg(&mut f, b'A', b"\x01\x01\x00vehicle_angular_velocity");
    msg(&mut f, b'A', b"\x00\x02\x00pair_topic");
    av(&mut f, 0, 2_000_000, 0.5, -0.25);
    av(&mut f, 1, 2_000_000, 9.0, 9.0);
    av(&mut f, 0, 2_004_000, 0.75, -0.5);
    // pair_topic: msg_id 2, timestamp, v[0].a, v[0].b, v[1].a, v[1].b, x (no trailing padding)
    let mut d = 2u16.to_le_bytes().to_vec();
    d.extend_from_slice(&2_002_000u64.to_le_bytes());
    for v in [1.0f32, 2.0, 3.0, 4.0] {
        d.extend_from_slice(&v.to_le_bytes());
    }
    d.push(7);
    msg(&mut f, b'D', &d);
    msg(&mut f, b'O', &50u16.to_le_bytes()); // dropout, 50 ms
                                             // logged string: level '4' (warning), timestamp, text
    let mut l = vec![b'4'];
    l.extend_from_slice(&2_003_000u64.to_le_bytes());
    l.extend_from_slice(b"low battery");
    msg(&mut f, b'L', &l);
    msg(
        &mut f,
        b'S',
        &[0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12],
    ); // sync
    msg(&mut f, b'R', &1u16.to_le_bytes()); // instance 1 unsubscribed
    av(&mut f, 1, 2_008_000, 9.0, 9.0); // no subscription now: skipped
    f
}

#[test]
fn byte_exact_small_log() {
    let f = small_log();
    let d = mem(&f);
    assert_eq!(count(&d, "vehicle_angular_velocity"), 2);
    assert_eq!(count(&d, "vehicle_angular_velocity#1"), 1);
    assert_eq!(count(&d, "pair_topic"), 1);
    let s = d.streams.iter().find(|s| s.name == "pair_topic").unwrap();
    assert_eq!(
        s.fields,
        ["timestamp", "v[0].a", "v[0].b", "v[1].a", "v[1].b", "x"]
    );
    assert_eq!((s.first_s, s.last_s), (Some(2.002), Some(2.002)));
    let r = d.raw.get(Channel::RollRate).unwrap();
    assert_eq!(
        (r.t.to_vec(), r.y.clone()),
        (vec![2.0, 2.004], vec![0.5, 0.75])
    );
    assert_eq!(d.raw.get(Channel::PitchRate).unwrap().y, vec![-0.25, -0.5]);
    assert_eq!(d.params.get("MC_ROLLRATE_P"), Some(&0.15));
    assert_eq!(d.params.get("SYS_AUTOSTART"), Some(&4001.0));
    let w = vrft::warning::texts(&d.warnings).join("\n");
    assert!(w.contains("1 logging dropout (50 ms"), "{w}");
    assert!(w.contains("logged WARNING at 2.003 s: low battery"), "{w}");
    assert!(w.contains("1 data messages with no subscription"), "{w}");
    assert!(
        w.contains("instances 0, 1 in the log; instance 0 used"),
        "{w}"
    );

    // --instance 1 takes the other instance where the topic has it
    let opts = ReadOptions {
        instance: Some(1),
        ..ReadOptions::default()
    };
    let d = ulog::read_bytes(&f, Path::new("<test>"), &opts).unwrap();
    assert_eq!(d.raw.get(Channel::RollRate).unwrap().y, vec![9.0]);
}

#[test]
fn a_file_cut_mid_message_keeps_what_came_before() {
    let f = small_log();
    // cut inside the third angular-velocity message: find its start by writing the log up to it
    let whole = mem(&f);
    assert_eq!(count(&whole, "vehicle_angular_velocity"), 2);
    let mut cut = f.clone();
    let last_av_len = 3 + 2 + 8 + 12;
    cut.truncate(f.len() - 5); // inside the last message
    let d = mem(&cut);
    common::assert_warned(&d.warnings, &["truncated"]);
    assert_eq!(count(&d, "vehicle_angular_velocity"), 2);
    cut.truncate(f.len() - last_av_len - 2); // inside the R message's payload
    let d = mem(&cut);
    assert!(d
        .warnings
        .iter()
        .map(ToString::to_string)
        .any(|w| w.contains("ends inside a message at byte")));
}

#[test]
fn not_a_ulog_is_a_clear_error() {
    let e = ulog::read_bytes(b"ULog\x01\x12", Path::new("x.ulg"), &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("16-byte header"), "{e}");
    let e = ulog::read_bytes(&[0u8; 64], Path::new("x.ulg"), &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`x.ulg` is not a valid ULog file at byte 0"),
        "{e}"
    );
    // an incompatible flag this reader does not know
    let mut f = Vec::new();
    header(&mut f, None);
    f[16 + 3 + 8] = 0x02;
    let e = ulog::read_bytes(&f, Path::new("x.ulg"), &ReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("incompatible flags"), "{e}");
}

#[test]
fn appended_data_after_an_unfinished_message() {
    // main section ends with half a message; the appended section starts at a known offset
    let mut f = Vec::new();
    header(&mut f, Some(0)); // offset patched below
    msg(
        &mut f,
        b'F',
        b"vehicle_angular_velocity:uint64_t timestamp;float[3] xyz;",
    );
    msg(&mut f, b'A', b"\x00\x00\x00vehicle_angular_velocity");
    av(&mut f, 0, 1_000_000, 1.0, 1.0);
    let mut half = Vec::new();
    av(&mut half, 0, 1_004_000, 2.0, 2.0);
    f.extend_from_slice(&half[..10]); // the writer stopped here
    let offset = f.len() as u64;
    f[16 + 3 + 16..16 + 3 + 24].copy_from_slice(&offset.to_le_bytes());
    av(&mut f, 0, 1_008_000, 3.0, 3.0);
    av(&mut f, 0, 1_012_000, 4.0, 4.0);
    let d = mem(&f);
    assert_eq!(count(&d, "vehicle_angular_velocity"), 3);
    assert_eq!(d.raw.get(Channel::RollRate).unwrap().y, vec![1.0, 3.0, 4.0]);
    common::assert_warned(&d.warnings, &["10 bytes before the appended data"]);
}

#[test]
fn corrupt_bytes_are_skipped_to_the_next_message() {
    let mut f = small_log();
    // overwrite the type byte of the first data message with 0 (no such type)
    let pos = f.windows(3).position(|w| w == [22, 0, b'D']).unwrap();
    f[pos + 2] = 0;
    let d = mem(&f);
    common::assert_warned(&d.warnings, &["corrupt data at byte"]);
    assert_eq!(count(&d, "vehicle_angular_velocity"), 1); // the damaged one is lost
    assert_eq!(count(&d, "pair_topic"), 1);
}

// ---------------------------------------------------------------- writer round trip

fn test_signals(n: usize) -> Signals {
    let ts = 0.004;
    let mut s = Signals::zeros(n, ts, 123.456);
    for k in 0..n {
        let t = k as f64 * ts;
        let chirp = (t * (1.0 + 4.0 * t)).sin();
        for (c, v) in [
            (Channel::Roll, 0.3 * (1.3 * t).sin()),
            (Channel::Pitch, -0.25 * (0.7 * t).cos()),
            (Channel::RollSp, 0.2 * (0.5 * t).sin()),
            (
                Channel::PitchSp,
                if (k / 200) % 2 == 0 { 0.1 } else { -0.1 },
            ),
            (Channel::RollRate, 1.5 * (3.1 * t).cos()),
            (Channel::PitchRate, -2.0 * (2.3 * t).sin()),
            (Channel::RollRateSp, 0.8 * chirp),
            (Channel::PitchRateSp, -0.6 * chirp),
            (Channel::RollCmd, 0.05 * chirp + 0.01),
            (Channel::PitchCmd, -0.04 * (5.0 * t).sin()),
            (Channel::RollExc, if k % 7 < 3 { 0.02 } else { -0.02 }),
            (Channel::PitchExc, 0.0),
        ] {
            s.get_mut(c)[k] = v;
        }
    }
    s
}

#[test]
fn write_then_read_gives_the_signals_back_to_float32_precision() {
    let s = test_signals(5000);
    let mut params = vrft::log::px4_params(&vrft::vrft::Gains::baseline());
    params.insert("IMU_GYRO_RATEMAX".into(), 250.0);
    let mut bytes = Vec::new();
    ulog::write(&s, &params, &mut bytes).unwrap();
    let d = mem(&bytes);
    assert!(d.warnings.is_empty(), "{:?}", d.warnings);
    assert_eq!(d.params, params);
    let c = Px4ControllerParams::from_params(&d.params).unwrap();
    assert_eq!(c.gains(), vrft::vrft::controller::Gains::baseline());
    assert_eq!(count(&d, "vrft_excitation"), 5000);
    let g = to_grid(&d.raw, None).unwrap();
    assert!(g.missing.is_empty(), "{:?}", g.missing);
    assert_eq!(g.signals.ts, s.ts);
    assert_eq!(g.signals.len(), s.len());
    for (a, b) in g.signals.time_s.iter().zip(&s.time_s) {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}"); // µs timestamps
    }
    for c in Channel::ALL {
        // float32: 2^-24 relative; roll and pitch also pass through a float32 quaternion
        let tol = if matches!(
            c,
            Channel::Roll | Channel::Pitch | Channel::RollSp | Channel::PitchSp
        ) {
            4e-7
        } else {
            6e-8
        };
        for (k, (a, b)) in g.signals.get(c).iter().zip(s.get(c)).enumerate() {
            assert!(
                (a - b).abs() <= tol * b.abs().max(1.0),
                "{} at {k}: {a} vs {b}",
                c.name()
            );
        }
    }
    // pyulog-compatible framing: every data message of vehicle_attitude is 2 + 49 bytes
    assert!(bytes.windows(3).any(|w| w == [51, 0, b'D']));
}

#[test]
fn writer_rejects_what_ulog_cannot_hold() {
    let mut w = Writer::new(Vec::new(), 0).unwrap();
    w.format("a", "uint64_t timestamp;").unwrap();
    w.subscribe("a", 0).unwrap();
    assert!(w.format("b", "uint64_t timestamp;").is_err());
    assert!(w.data(0, &vec![0u8; 70_000]).is_err());
    let mut s = test_signals(3);
    s.time_s[1] = f64::NAN;
    assert!(ulog::write(&s, &BTreeMap::new(), Vec::new()).is_err());
}

#[test]
fn autotune_status_gives_markers() {
    let mut w = Writer::new(Vec::new(), 0).unwrap();
    w.format(
        "autotune_attitude_control_status",
        "uint64_t timestamp;float[5] coeff;uint8_t state;uint8_t[3] _padding0;",
    )
    .unwrap();
    w.info_u32("ver_sw_release", 0x010E_00FF).unwrap(); // 1.14.0 release: ROLL 2, PITCH 4
    let id = w.subscribe("autotune_attitude_control_status", 0).unwrap();
    for (k, state) in [0u8, 1, 2, 2, 2, 3, 4, 4, 5, 11].iter().enumerate() {
        let mut p = (1_000_000 + k as u64 * 100_000).to_le_bytes().to_vec();
        p.extend_from_slice(&[0; 20]);
        p.push(*state);
        w.data(id, &p).unwrap();
    }
    let d = mem(&w.finish().unwrap());
    assert_eq!(d.markers.len(), 2, "{:?}", d.markers);
    assert_eq!(d.markers[0].axis, Some(Axis::Roll));
    assert_eq!((d.markers[0].start_s, d.markers[0].end_s), (1.2, 1.5));
    assert_eq!(d.markers[1].axis, Some(Axis::Pitch));
    assert_eq!((d.markers[1].start_s, d.markers[1].end_s), (1.6, 1.8));
}

// ---------------------------------------------------------------- corruption sweeps

fn sweep(f: &[u8], what: &str) {
    let started = Instant::now();
    let opts = ReadOptions::default();
    let n = f.len();
    let step = (n / 300).max(1);
    let mut ok = 0;
    for cut in (0..n).step_by(step) {
        if ulog::read_bytes(&f[..cut], Path::new("<cut>"), &opts).is_ok() {
            ok += 1;
        }
    }
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    for _ in 0..300 {
        let mut g = f.to_vec();
        for _ in 0..8 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let i = (state % n as u64) as usize;
            g[i] ^= 1 << (state >> 61);
        }
        let _ = ulog::read_bytes(&g, Path::new("<flipped>"), &opts);
    }
    let took = started.elapsed();
    eprintln!("{what}: {ok} truncations read, sweep took {took:?}");
    assert!(ok > 0);
    assert!(
        took < Duration::from_secs(60),
        "{what}: sweep took {took:?}"
    );
}

#[test]
fn corruption_sweep_synthetic() {
    let mut bytes = Vec::new();
    ulog::write(&test_signals(800), &BTreeMap::new(), &mut bytes).unwrap();
    sweep(&bytes, "written log");
    sweep(&small_log(), "small log");
}

#[test]
fn corruption_sweep_real() {
    let Some(p) = real("px4-ulog-rs/esc_status_log.ulg") else {
        return;
    };
    sweep(&std::fs::read(p).unwrap(), "esc_status_log.ulg");
}

#[test]
fn late_subscription_and_tagged_logged_string() {
    let mut f = Vec::new();
    header(&mut f, None);
    msg(
        &mut f,
        b'F',
        b"vehicle_angular_velocity:uint64_t timestamp;float[3] xyz;",
    );
    msg(
        &mut f,
        b'F',
        b"vehicle_torque_setpoint:uint64_t timestamp;float[3] xyz;",
    );
    msg(&mut f, b'A', b"\x00\x00\x00vehicle_angular_velocity"); // multi_id 0, msg_id 0
    av(&mut f, 0, 5_000_000, 0.1, 0.2);
    // subscribed only now, after data has started: multi_id 0, msg_id 7
    msg(&mut f, b'A', b"\x00\x07\x00vehicle_torque_setpoint");
    av(&mut f, 7, 5_004_000, 0.01, 0.02); // same layout as angular velocity
    av(&mut f, 0, 5_004_000, 0.3, 0.4);
    // tagged logged string: level '3' (error), tag 0x0102, timestamp, text
    let mut c = vec![b'3', 0x02, 0x01];
    c.extend_from_slice(&5_005_000u64.to_le_bytes());
    c.extend_from_slice(b"motor failure");
    msg(&mut f, b'C', &c);
    // info-level string: not reported
    let mut l = vec![b'6'];
    l.extend_from_slice(&5_006_000u64.to_le_bytes());
    l.extend_from_slice(b"takeoff");
    msg(&mut f, b'L', &l);
    let d = mem(&f);
    assert_eq!(count(&d, "vehicle_torque_setpoint"), 1);
    assert_eq!(count(&d, "vehicle_angular_velocity"), 2);
    assert_eq!(
        d.raw.get(Channel::PitchCmd).unwrap().y,
        vec![0.02f32 as f64]
    );
    let logged: Vec<String> = d
        .warnings
        .iter()
        .map(ToString::to_string)
        .filter(|w| w.starts_with("logged"))
        .collect();
    assert_eq!(logged, ["logged ERROR at 5.005 s: motor failure"]);
}
