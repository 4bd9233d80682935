//! The tlog read in two parts side by side gives the one-pass read exactly (every field of the
//! result compared through its `Debug` text) for splits at many points of a `vrft sim` log, of
//! hand-made logs whose mapper state crosses the split (a heartbeat only after it, a ground
//! station, two vehicles, parameter changes, values missing on one side, a reboot across the
//! split, a bad CRC and garbage in either part) and of the real tlogs; and the payload decoding
//! straight from the bytes equals the `mavlink` crate's on random payloads of every length
//! (truncated MAVLink 2 payloads included) and on every frame of the real and simulated logs.

mod common;

use std::path::Path;

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::{MavlinkVersion, Message};
use vrft::log::mavlink_map::Fields;
use vrft::log::tlog::{self, FrameReader};
use vrft::log::ReadOptions;

/// The read of `d` split at `at` (one pass for None) as text, or its error, and where the
/// second part started.
fn read_at(d: &[u8], opts: &ReadOptions, at: Option<usize>) -> (String, Option<usize>) {
    tlog::read_bytes_split(d, Path::new("x.tlog"), opts, at).map_or_else(
        |e| (format!("error {e}"), None),
        |(log, s)| (format!("{log:?}"), s),
    )
}

/// Reads `d` split at every one of `points` and compares with the one-pass read; returns how
/// many of the reads did run in two parts.
fn same_at(d: &[u8], opts: &ReadOptions, points: &[usize]) -> usize {
    let (want, none) = read_at(d, opts, None);
    assert_eq!(none, None);
    let reads = points.iter().map(|&at| (at, read_at(d, opts, Some(at))));
    let mut split = 0;
    for (at, (got, second)) in reads {
        assert!(got == want, "split at byte {at} of {} differs", d.len());
        if let Some(s) = second {
            assert!(s >= at && s < d.len(), "split at {s} for {at}");
            split += 1;
        }
    }
    split
}

/// `n` points spread over `d`, plus its first and last bytes.
fn spread(d: &[u8], n: usize) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).map(|k| k * d.len() / n).collect();
    p.extend([1, d.len().saturating_sub(1)]);
    p
}

fn sim_tlog(tag: &str) -> Vec<u8> {
    let dir = common::tmpdir("tlogsplit", tag);
    let path = dir.join("sim.tlog");
    common::sim(
        &path,
        &[
            "--experiment",
            "prbs",
            "--duration",
            "12",
            "--format",
            "tlog",
        ],
    );
    std::fs::read(&path).unwrap()
}

#[test]
fn a_sim_log_reads_the_same_split_anywhere() {
    let d = sim_tlog("sim");
    let splits = same_at(&d, &ReadOptions::default(), &spread(&d, 41));
    assert!(splits >= 39, "only {splits} of the reads were split");
    // with --sysid, and asking for a system the log does not hold (an error either way)
    for sysid in [1, 7] {
        let opts = ReadOptions {
            sysid: Some(sysid),
            ..ReadOptions::default()
        };
        same_at(&d, &opts, &spread(&d, 7));
    }
}

/// A record: the 8-byte big-endian timestamp, then a MAVLink 2 frame of `m`.
fn rec(t_us: u64, sysid: u8, compid: u8, m: &MavMessage) -> Vec<u8> {
    let mut payload = [0u8; 255];
    let n = m.ser(MavlinkVersion::V2, &mut payload);
    let id = m.message_id();
    let mut f = vec![
        0xFD,
        n as u8,
        0,
        0,
        0,
        sysid,
        compid,
        (id & 0xFF) as u8,
        ((id >> 8) & 0xFF) as u8,
        (id >> 16) as u8,
    ];
    f.extend_from_slice(&payload[..n]);
    let crc = f[1..]
        .iter()
        .chain([MavMessage::extra_crc(id)].iter())
        .fold(0xFFFFu16, |crc, &b| {
            let mut c = crc ^ u16::from(b);
            for _ in 0..8 {
                c = if c & 1 == 1 {
                    (c >> 1) ^ 0x8408
                } else {
                    c >> 1
                };
            }
            c
        });
    f.extend_from_slice(&crc.to_le_bytes());
    let mut r = (1_700_000_000_000_000 + t_us).to_be_bytes().to_vec();
    r.extend(f);
    r
}

fn beat(autopilot: apm::MavAutopilot, mavtype: apm::MavType, mode: u32, armed: bool) -> MavMessage {
    let flags = apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits()
        | if armed {
            apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED.bits()
        } else {
            0
        };
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: mode,
        mavtype,
        autopilot,
        base_mode: apm::MavModeFlag::from_bits_retain(flags),
        ..apm::HEARTBEAT_DATA::default()
    })
}

fn attitude(t_ms: u32, roll: f32) -> MavMessage {
    MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        time_boot_ms: t_ms,
        roll,
        pitch: 0.01 * t_ms as f32,
        yaw: 0.2,
        rollspeed: -0.3,
        pitchspeed: 0.5,
        yawspeed: 0.0,
    })
}

fn named(t_ms: u32, name: &str, value: f32) -> MavMessage {
    MavMessage::NAMED_VALUE_FLOAT(apm::NAMED_VALUE_FLOAT_DATA {
        time_boot_ms: t_ms,
        value,
        name: name.into(),
    })
}

fn param(name: &str, value: f32) -> MavMessage {
    MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
        param_value: value,
        param_count: 2,
        param_index: 0,
        param_id: name.into(),
        param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

fn pid(axis: apm::PidTuningAxis, k: f32) -> MavMessage {
    MavMessage::PID_TUNING(apm::PID_TUNING_DATA {
        desired: k,
        achieved: 0.9 * k,
        FF: 0.1,
        P: 0.2 * k,
        I: -0.0,
        D: 0.01,
        axis,
        SRate: 0.0,
        PDmod: 0.0,
    })
}

/// A hand-made log of `n` samples at 100 Hz from system 1 (an ArduCopter, component 1), with
/// the messages of `extra` added at sample k.
fn hand_log(n: u32, extra: impl Fn(u32) -> Vec<(u8, u8, MavMessage)>) -> Vec<u8> {
    let mut b = Vec::new();
    for k in 0..n {
        let t = u64::from(k) * 10_000 + u64::from(k % 3) * 700;
        for (sys, comp, m) in extra(k) {
            b.extend(rec(t, sys, comp, &m));
        }
    }
    b
}

#[test]
fn hand_made_logs_whose_state_crosses_the_split_read_the_same() {
    use apm::MavAutopilot::{MAV_AUTOPILOT_ARDUPILOTMEGA as APM, MAV_AUTOPILOT_INVALID as NONE};
    use apm::MavType::{MAV_TYPE_GCS as GCS, MAV_TYPE_QUADROTOR as QUAD};
    let n = 300;
    // the autopilot's first heartbeat only after the middle; a ground station all along; a
    // value missing (NaN roll) that a split may end the first part with; parameters changed on
    // both sides; PID terms and a named excitation; a companion computer's attitude without its
    // own clock
    let late_beat = hand_log(n, |k| {
        let mut v = vec![(
            1,
            1,
            attitude(k * 10, if k == 150 { f32::NAN } else { 0.1 }),
        )];
        if k % 25 == 0 {
            v.push((255, 190, beat(NONE, GCS, 0, false)));
        }
        if k >= 200 && k % 50 == 0 {
            v.push((1, 1, beat(APM, QUAD, if k < 250 { 0 } else { 25 }, k > 225)));
        }
        if k % 75 == 7 {
            v.push((1, 1, param("ATC_RAT_RLL_P", k as f32 / 1000.0)));
        }
        v.push((
            1,
            1,
            pid(apm::PidTuningAxis::PID_TUNING_ROLL, k as f32 * 1e-3),
        ));
        v.push((1, 1, named(k * 10, "VRFT_EXR", (k % 7) as f32)));
        if k % 4 == 0 {
            v.push((1, 191, attitude(999_000, 0.2)));
        }
        v
    });
    // the clock steps back (a reboot) in the second half: the join is refused, one pass read
    let reboot = hand_log(n, |k| {
        let t = if k < 225 { k * 10 } else { (k - 225) * 10 };
        let mut v = vec![(1, 1, attitude(t, 0.1))];
        if k % 50 == 0 {
            v.push((1, 1, beat(APM, QUAD, 0, true)));
        }
        v
    });
    // two vehicles, the second heard only in the second half, and two autopilot components
    // (the second's attitude stamped by its own clock only where it is the reference)
    let two = hand_log(n, |k| {
        let mut v = vec![(1, 1, attitude(k * 10, 0.1))];
        if k % 50 == 0 {
            v.push((1, if k < 150 { 1 } else { 2 }, beat(APM, QUAD, 0, true)));
        }
        if k >= 150 {
            v.push((1, 2, attitude(k * 10 + 3, 0.2)));
        }
        if k > 175 {
            v.push((2, 1, attitude(k * 10, 0.3)));
        }
        if k == 180 {
            v.push((2, 1, beat(APM, QUAD, 0, true)));
        }
        v
    });
    for (name, d) in [
        ("late beat", &late_beat),
        ("reboot", &reboot),
        ("two", &two),
    ] {
        // every record's first byte
        let every: Vec<usize> = FrameReader::new(d).map(|f| f.offset).collect();
        let splits = same_at(d, &ReadOptions::default(), &every);
        // the reboot refuses every join but the one at byte 0 (an empty first part)
        let joined = if name == "reboot" { 1 } else { every.len() / 3 };
        assert!(splits >= joined, "{name}: {splits} splits");
        let points = spread(d, 23);
        let opts = ReadOptions {
            sysid: Some(2),
            ..ReadOptions::default()
        };
        same_at(d, &opts, &points);
    }
    // a bad CRC in the first part, garbage in the second, a cut end: read in one pass
    let mut bad = late_beat.clone();
    let q = bad.len() / 4;
    bad[q] ^= 0x20;
    bad.splice(3 * q..3 * q, [0x55u8; 37]);
    bad.truncate(bad.len() - 5);
    let splits = same_at(&bad, &ReadOptions::default(), &spread(&bad, 17));
    assert_eq!(splits, 0, "a damaged file was joined");
}

#[test]
fn the_real_tlogs_read_the_same_split_anywhere() {
    let Some(root) = common::real_logs() else {
        return;
    };
    let mut n = 0;
    for entry in common::files_with(&root, "tlog") {
        let d = std::fs::read(&entry).unwrap();
        same_at(&d, &ReadOptions::default(), &spread(&d, 29));
        n += 1;
    }
    assert!(n >= 2, "{n} real tlogs");
}

/// The fields as bit patterns, so that NaNs compare by their bits.
fn bits(f: &Fields<'_>) -> Vec<u64> {
    let b = |v: &[f32]| v.iter().map(|x| u64::from(x.to_bits())).collect::<Vec<_>>();
    match *f {
        Fields::Attitude {
            time_boot_ms,
            angles,
            rates,
        } => [vec![30, u64::from(time_boot_ms)], b(&angles), b(&rates)].concat(),
        Fields::AttitudeTarget {
            time_boot_ms,
            q,
            rates,
            type_mask,
        } => [
            vec![83, u64::from(time_boot_ms), u64::from(type_mask)],
            b(&q),
            b(&rates),
        ]
        .concat(),
        Fields::ActuatorControlTarget {
            time_usec,
            controls,
            group_mlx,
        } => [vec![140, time_usec, u64::from(group_mlx)], b(&controls)].concat(),
        Fields::PidTuning {
            axis,
            desired_achieved,
            terms,
        } => [vec![194, axis as u64], b(&desired_achieved), b(&terms)].concat(),
        Fields::HighresImu { time_usec, gyro } => [vec![105, time_usec], b(&gyro)].concat(),
        Fields::NamedValueFloat {
            time_boot_ms,
            value,
            name,
        } => [
            vec![251, u64::from(time_boot_ms)],
            b(&[value]),
            name.iter().map(|&c| u64::from(c)).collect(),
        ]
        .concat(),
        Fields::Other(m) => vec![u64::from(m.message_id()), u64::MAX],
    }
}

/// The byte decoding of one payload against the crate's: both refuse it, or both give the same
/// fields; ids the byte decoding does not take are left to the crate.
fn check_payload(version: MavlinkVersion, id: u32, payload: &[u8]) -> bool {
    let crate_fields = MavMessage::parse(version, id, payload).ok();
    let crate_bits = crate_fields.as_ref().map(|m| bits(&Fields::of(m)));
    match Fields::from_payload(id, payload) {
        Some(f) => {
            assert_eq!(Some(bits(&f)), crate_bits, "id {id}, payload {payload:?}");
            true
        }
        None => {
            // not taken: another id, or a PID_TUNING the crate refuses too
            assert!(id != 194 || crate_bits.is_none(), "PID_TUNING {payload:?}");
            false
        }
    }
}

#[test]
fn payload_decoding_equals_the_crates_on_random_and_truncated_payloads() {
    // a 64-bit linear congruential generator's high bytes (Knuth's MMIX constants)
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut byte = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 56) as u8
    };
    let ids = [30u32, 83, 140, 194, 105, 251];
    let mut taken = 0;
    for &id in &ids {
        for len in 0..=70usize {
            for round in 0..40 {
                let mut p: Vec<u8> = (0..len).map(|_| byte()).collect();
                if id == 194 && len > 24 && round % 2 == 0 {
                    p[24] = 1 + round % 3; // a valid axis half the time
                }
                for version in [MavlinkVersion::V1, MavlinkVersion::V2] {
                    taken += usize::from(check_payload(version, id, &p));
                }
            }
        }
    }
    assert!(taken > 20_000, "{taken}");
    // ids the byte decoding leaves to the crate
    for id in [0u32, 2, 22, 148, 245, 31, 65_000] {
        assert!(Fields::from_payload(id, &[0; 40]).is_none());
    }
}

#[test]
fn payload_decoding_equals_the_crates_on_every_frame_of_real_and_simulated_logs() {
    let mut files = vec![sim_tlog("frames")];
    if let Some(root) = common::real_logs() {
        for p in common::files_with(&root, "tlog") {
            files.push(std::fs::read(&p).unwrap());
        }
    }
    let mut taken = 0;
    for d in &files {
        for f in FrameReader::new(d) {
            if f.name.is_some() {
                taken += usize::from(check_payload(f.version, f.msgid, f.payload));
            }
        }
    }
    assert!(taken > 5_000, "{taken}");
}
