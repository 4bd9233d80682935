//! MCAP reader and writer tests: the public sample files in `../shared/real-logs` against the
//! counts the Python mcap reader gives (`counts.json`), concrete CDR values of rosbag2's
//! `cdr_test_0.mcap`, the writer's round trip through `read` and `to_grid`, and corruption
//! sweeps (truncation at many offsets, flipped bytes, a record claiming a huge length).

mod common;

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use vrft::log::mcap::{read, read_bytes, write, write_json, write_with};
use vrft::log::{LogData, LogError, ReadOptions, StreamInfo};
use vrft::signals::resample::to_grid;
use vrft::signals::{Channel, Signals};

fn real(rel: &str) -> Option<PathBuf> {
    common::real_log(rel)
}

fn stream<'a>(d: &'a LogData, name: &str) -> &'a StreamInfo {
    d.streams
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| {
            panic!(
                "no stream {name}: {:?}",
                d.streams.iter().map(|s| &s.name).collect::<Vec<_>>()
            )
        })
}

#[test]
fn counts_match_counts_json_for_every_mcap() {
    let Some(counts) = real("counts.json") else {
        return;
    };
    let text = std::fs::read_to_string(&counts).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut checked = 0;
    for (file, entry) in json.as_object().unwrap() {
        if entry["format"] != "mcap" {
            continue;
        }
        let path = counts.with_file_name(file);
        let got = read(&path, &ReadOptions::default());
        match entry.get("counts") {
            Some(c) => {
                let d = got.unwrap_or_else(|e| panic!("{file}: {e}"));
                let want = c.as_object().unwrap();
                assert_eq!(d.streams.len(), want.len(), "{file}: {:?}", d.streams);
                for (topic, n) in want {
                    assert_eq!(
                        stream(&d, topic).count,
                        n.as_u64().unwrap(),
                        "{file} {topic}"
                    );
                }
            }
            None => {
                // The Python reader failed: we must say so clearly (an error, or warnings) and
                // not panic.
                match got {
                    Err(e) => assert!(!e.to_string().is_empty()),
                    Ok(d) => assert!(!d.warnings.is_empty(), "{file}: no warning"),
                }
            }
        }
        checked += 1;
    }
    assert!(checked >= 16, "{checked} MCAP files in counts.json");
}

#[test]
fn chunk_not_closed_is_refused_without_allocating() {
    let Some(p) = real("mcap/chunk_not_closed.mcap") else {
        return;
    };
    match read(&p, &ReadOptions::default()) {
        Err(LogError::Corrupt {
            offset, message, ..
        }) => {
            assert!(message.contains("18446744073709551615"), "{message}");
            assert!(offset > 8 && offset < 92, "{offset}");
        }
        other => panic!("expected a Corrupt error, got {other:?}"),
    }
}

#[test]
fn zstd_chunk_with_padding_says_what_is_wrong() {
    let Some(p) = real("mcap/zstd_chunk_with_padding.mcap") else {
        return;
    };
    let d = read(&p, &ReadOptions::default()).unwrap();
    common::assert_warned(&d.warnings, &["channel id 0"]);
}

#[test]
fn cdr_test_basic_types_and_arrays_decode_to_known_values() {
    let Some(p) = real("rosbag2/cdr_test_0.mcap") else {
        return;
    };
    let d = read(&p, &ReadOptions::default()).unwrap();
    let basic = stream(&d, "/test_topic");
    assert_eq!(basic.schema.as_deref(), Some("test_msgs/msg/BasicTypes"));
    assert_eq!(basic.count, 3);
    // The 13 primitives of BasicTypes, in order; strings none.
    let names: Vec<&str> = basic.fields.iter().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "bool_value",
            "byte_value",
            "char_value",
            "float32_value",
            "float64_value",
            "int8_value",
            "uint8_value",
            "int16_value",
            "uint16_value",
            "int32_value",
            "uint32_value",
            "int64_value",
            "uint64_value"
        ]
    );
    let arrays = stream(&d, "/array_topic");
    assert_eq!(arrays.count, 4);
    // 13 x 3 primitive arrays, 3 BasicTypes x 13, Constants has no fields (1 pad byte on the
    // wire, no numbers), 3 Defaults x 13, 13 x 3 defaults arrays, alignment_check.
    assert_eq!(arrays.fields.len(), 13 * 3 + 3 * 13 + 3 * 13 + 13 * 3 + 1);
    assert!(arrays
        .fields
        .contains(&"basic_types_values[2].uint64_value".to_string()));
    assert!(arrays
        .fields
        .contains(&"defaults_values[1].int64_value".to_string()));
    assert_eq!(
        arrays.fields.last().map(String::as_str),
        Some("alignment_check")
    );
}

/// Values, decoded through the public decoder on the raw payloads of cdr_test_0.mcap.
#[test]
fn cdr_test_values() {
    use vrft::log::ros2msg::{Schema, Wire};
    let Some(p) = real("rosbag2/cdr_test_0.mcap") else {
        return;
    };
    let bytes = std::fs::read(&p).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut checked = 0;
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        let sch = msg.channel.schema.as_ref().unwrap();
        let schema = Schema::parse(&sch.name, std::str::from_utf8(&sch.data).unwrap()).unwrap();
        let mut v = Vec::new();
        let mut n = Vec::new();
        schema
            .decode(&msg.data, Wire::Cdr, &mut v, Some(&mut n))
            .unwrap();
        let get = |name: &str| v[n.iter().position(|x| x == name).unwrap()];
        if msg.channel.topic == "/test_topic" {
            // Bytes 28..32 of the payload (body offset 24, after float64 at 8 and the 2-byte
            // pad that aligns int32) hold 0x7b: int32_value = 123, every other field 0.
            assert_eq!(get("int32_value"), 123.0);
            for name in &n {
                if name != "int32_value" {
                    assert_eq!(get(name), 0.0, "{name}");
                }
            }
        } else {
            assert_eq!(get("bool_values[0]"), 1.0);
            assert_eq!(get("bool_values[1]"), 0.0);
            assert_eq!(get("bool_values[2]"), 1.0);
            // Defaults: the values the schema text gives as defaults, serialised by rosbag2.
            for i in 0..3 {
                let d = |f: &str| get(&format!("defaults_values[{i}].{f}"));
                assert_eq!(d("bool_value"), 1.0);
                assert_eq!(d("byte_value"), 50.0);
                assert_eq!(d("char_value"), 100.0);
                assert_eq!(d("float32_value"), 1.125);
                assert_eq!(d("float64_value"), 1.125);
                assert_eq!(d("int8_value"), -50.0);
                assert_eq!(d("uint8_value"), 200.0);
                assert_eq!(d("int16_value"), -1000.0);
                assert_eq!(d("uint16_value"), 2000.0);
                assert_eq!(d("int32_value"), -30000.0);
                assert_eq!(d("uint32_value"), 60000.0);
                assert_eq!(d("int64_value"), -40000000.0);
                assert_eq!(d("uint64_value"), 50000000.0);
            }
            // The *_default arrays hold the defaults of the schema text.
            assert_eq!(get("float32_values_default[2]"), -1.125);
            // 3.1415 as the schema text writes it (not π).
            assert_eq!(
                get("float64_values_default[0]"),
                "3.1415".parse::<f64>().unwrap()
            );
            assert_eq!(get("int8_values_default[2]"), -128.0);
            assert_eq!(get("int16_values_default[1]"), 32767.0);
            assert_eq!(get("uint16_values_default[2]"), 65535.0);
            assert_eq!(get("int32_values_default[2]"), -2147483648.0);
            assert_eq!(get("uint32_values_default[2]"), 4294967295.0);
            assert_eq!(get("int64_values_default[1]"), 9223372036854775807.0);
            assert_eq!(get("uint64_values_default[2]"), 18446744073709551615.0);
            assert_eq!(get("alignment_check"), 0.0);
        }
        checked += 1;
    }
    assert_eq!(checked, 7);
    assert_eq!(summary.channels.len(), 2);
}

#[test]
fn bad_schema_keeps_the_good_channel() {
    let Some(p) = real("pj-official-plugins/test_bad_schema.mcap") else {
        return;
    };
    let d = read(&p, &ReadOptions::default()).unwrap();
    assert_eq!(stream(&d, "/good/data").count, 10);
    assert_eq!(stream(&d, "/good/data").fields, vec!["data".to_string()]);
    assert_eq!(stream(&d, "/bad/data").count, 10);
    assert!(stream(&d, "/bad/data").fields.is_empty());
    common::assert_warned(&d.warnings, &["`/bad/data`", "schema"]);
}

#[test]
fn unsupported_encoding_is_named() {
    let Some(p) = real("pj-official-plugins/test_unsupported_encoding.mcap") else {
        return;
    };
    let d = read(&p, &ReadOptions::default()).unwrap();
    assert_eq!(stream(&d, "/ros2/data").count, 10);
    assert!(d
        .warnings
        .iter()
        .map(ToString::to_string)
        .any(|w| w.contains("`/proto/data`") && w.contains("protobuf")));
}

fn demo_signals(n: usize) -> Signals {
    let ts = 0.004;
    let mut s = Signals::zeros(n, ts, 12.5);
    for k in 0..n {
        let t = k as f64 * ts;
        for (i, c) in Channel::PAIR.into_iter().enumerate() {
            let amp = match c.unit() {
                "rad" => 0.3,
                "rad/s" => 2.0,
                _ => 0.2,
            };
            s.get_mut(c)[k] = amp * (t * (1.0 + i as f64 * 0.37) + i as f64).sin();
        }
    }
    s
}

fn round_trip(compression: Option<mcap::Compression>, json: bool) {
    let s = demo_signals(1000);
    let mut buf = Cursor::new(Vec::new());
    if json {
        write_json(&s, &mut buf, compression).unwrap();
    } else {
        write_with(&s, &mut buf, compression).unwrap();
    }
    let bytes = buf.into_inner();
    let d = read_bytes(&bytes, Path::new("memory.mcap"), &ReadOptions::default()).unwrap();
    for s in &d.streams {
        assert_eq!(s.count, 1000, "{}", s.name);
    }
    let g = to_grid(&d.raw, None).unwrap();
    assert!(g.missing.is_empty(), "{:?}", g.missing);
    assert_eq!(g.signals.ts, 0.004);
    assert_eq!(g.signals.len(), s.len());
    for (a, b) in g.signals.time_s.iter().zip(&s.time_s) {
        assert!((a - b).abs() < 1e-6);
    }
    for c in Channel::ALL {
        for (k, (a, b)) in g.signals.get(c).iter().zip(s.get(c)).enumerate() {
            // float32 on the wire; angles also pass through a float32 quaternion.
            assert!(
                (a - b).abs() <= 2e-6 * b.abs().max(1.0),
                "{} [{k}]: {a} vs {b}",
                c.name()
            );
        }
    }
}

#[test]
fn writer_round_trips_zstd() {
    round_trip(Some(mcap::Compression::Zstd), false);
}

#[test]
fn json_writer_round_trips() {
    round_trip(Some(mcap::Compression::Lz4), true);
}

#[test]
fn writer_round_trips_uncompressed() {
    round_trip(None, false);
}

#[test]
fn write_gives_zstd_chunks_and_px4_names() {
    let s = demo_signals(50);
    let mut buf = Cursor::new(Vec::new());
    write(&s, &mut buf).unwrap();
    let bytes = buf.into_inner();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| c.compression == "zstd"));
    let mut topics: Vec<_> = summary.channels.values().map(|c| c.topic.clone()).collect();
    topics.sort();
    assert_eq!(
        topics,
        [
            "/fmu/out/vehicle_angular_velocity",
            "/fmu/out/vehicle_attitude",
            "/fmu/out/vehicle_attitude_setpoint",
            "/fmu/out/vehicle_rates_setpoint",
            "/fmu/out/vehicle_torque_setpoint",
            "/vrft/vrft_excitation"
        ]
    );
}

/// Truncation keeps the messages before the cut and says where the file ended, for
/// uncompressed and zstd chunks (the cut chunk's complete records are read too).
#[test]
fn truncated_file_keeps_messages_before_the_cut() {
    let s = demo_signals(2000);
    for comp in [None, Some(mcap::Compression::Zstd)] {
        let mut buf = Cursor::new(Vec::new());
        write_with(&s, &mut buf, comp).unwrap();
        let bytes = buf.into_inner();
        let cut = &bytes[..bytes.len() / 2];
        let d = read_bytes(cut, Path::new("cut.mcap"), &ReadOptions::default()).unwrap();
        let n = d.streams.iter().map(|s| s.count).sum::<u64>();
        assert!(n > 1000 && n < 6 * 2000, "{comp:?}: {n}");
        assert!(
            d.warnings
                .iter()
                .map(ToString::to_string)
                .any(|w| w.contains("ends inside") && w.contains(&cut.len().to_string())),
            "{:?}",
            d.warnings
        );
        assert!(to_grid(&d.raw, None).is_ok());
    }
}

fn sweep(name: &str, bytes: &[u8]) {
    let start = Instant::now();
    let step = (bytes.len() / 300).max(1);
    for cut in (0..bytes.len()).step_by(step) {
        let _ = read_bytes(&bytes[..cut], Path::new(name), &ReadOptions::default());
    }
    let mut state = 0x2545_f491_4f6c_dd1du64;
    for _ in 0..300 {
        let mut b = bytes.to_vec();
        for _ in 0..4 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let i = (state % b.len() as u64) as usize;
            b[i] ^= 1 << (state % 8);
        }
        let _ = read_bytes(&b, Path::new(name), &ReadOptions::default());
    }
    assert!(
        start.elapsed() < Duration::from_secs(60),
        "{name}: sweep too slow"
    );
}

#[test]
fn corruption_sweeps_never_panic() {
    let s = demo_signals(300);
    for comp in [
        None,
        Some(mcap::Compression::Zstd),
        Some(mcap::Compression::Lz4),
    ] {
        let mut buf = Cursor::new(Vec::new());
        write_with(&s, &mut buf, comp).unwrap();
        sweep("synthetic.mcap", &buf.into_inner());
    }
    for f in [
        "rosbag2/cdr_test_0.mcap",
        "rosbag2/talker.mcap",
        "pj-official-plugins/test_bad_schema.mcap",
        "pj-official-plugins/test_large_arrays.mcap",
        "mcap/zstd_chunk_with_padding.mcap",
    ] {
        if let Some(p) = real(f) {
            sweep(f, &std::fs::read(p).unwrap());
        }
    }
}

/// A record claiming u64::MAX bytes, built here byte by byte.
#[test]
fn huge_record_length_is_refused() {
    let mut b = Vec::new();
    b.extend_from_slice(b"\x89MCAP0\r\n"); // magic
    b.push(0x01); // opcode: header
    b.extend_from_slice(&8u64.to_le_bytes()); // record length 8
    b.extend_from_slice(&0u32.to_le_bytes()); // profile: empty string
    b.extend_from_slice(&0u32.to_le_bytes()); // library: empty string
    b.push(0x05); // opcode: message
    b.extend_from_slice(&u64::MAX.to_le_bytes()); // record length: u64::MAX
    b.extend_from_slice(&[0; 16]); // a few bytes of "body"
    match read_bytes(&b, Path::new("huge.mcap"), &ReadOptions::default()) {
        Err(LogError::Corrupt { offset, .. }) => assert_eq!(offset, 25),
        other => panic!("{other:?}"),
    }
}

#[test]
fn not_mcap_is_an_error_with_offset_zero() {
    assert!(matches!(
        read_bytes(b"hello world", Path::new("x.mcap"), &ReadOptions::default()),
        Err(LogError::Corrupt { offset: 0, .. })
    ));
}

#[test]
fn embedded_timestamp_payloads_with_4_byte_alignment_decode() {
    let Some(p) = real("pj-official-plugins/test_embedded_timestamp.mcap") else {
        return;
    };
    let d = read(&p, &ReadOptions::default()).unwrap();
    let s = stream(&d, "/stamped/value");
    assert_eq!(s.count, 50);
    assert_eq!(s.fields, ["header.sec", "header.nanosec", "value"]);
    common::assert_warned(&d.warnings, &["XCDR2"]);
}

/// One channel for [`build`]: topic, message encoding, (log_time ns, payload) messages.
type TestChannel<'a> = (&'a str, &'a str, Vec<(u64, Vec<u8>)>);

/// Builds an MCAP in memory with the given channels.
fn build(channels: &[TestChannel]) -> Vec<u8> {
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    for (topic, enc, msgs) in channels {
        let ch = w
            .add_channel(0, topic, enc, &std::collections::BTreeMap::new())
            .unwrap();
        for (i, (t_ns, data)) in msgs.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: *t_ns,
                publish_time: *t_ns,
            };
            w.write_to_known_channel(&header, data).unwrap();
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn json_px4_topics_are_mapped_by_field_name() {
    let torque: Vec<(u64, Vec<u8>)> = (0..10)
        .map(|k| {
            let t_us = 5_000_000 + k * 4000;
            let text = format!(
                r#"{{"timestamp": {t_us}, "xyz": [{}, {}, 0.0], "note": "x"}}"#,
                0.01 * k as f64,
                -0.02 * k as f64
            );
            // log_time deliberately far from the timestamp: the timestamp field wins.
            (k * 1_000_000, text.into_bytes())
        })
        .collect();
    let bytes = build(&[("/fmu/out/vehicle_torque_setpoint", "json", torque)]);
    let d = read_bytes(&bytes, Path::new("json.mcap"), &ReadOptions::default()).unwrap();
    let s = stream(&d, "/fmu/out/vehicle_torque_setpoint");
    assert_eq!(s.count, 10);
    // Keys in serde_json order; the string `note` gives no number.
    assert_eq!(s.fields, ["timestamp", "xyz[0]", "xyz[1]", "xyz[2]"]);
    let cmd = d.raw.get(Channel::RollCmd).unwrap();
    assert_eq!(cmd.len(), 10);
    assert!((cmd.t[3] - 5.012).abs() < 1e-12);
    assert!((cmd.y[3] - 0.03).abs() < 1e-12);
    let pitch = d.raw.get(Channel::PitchCmd).unwrap();
    assert!((pitch.y[9] + 0.18).abs() < 1e-12);
    // A PX4 log with no excitation channel: the instrument choice is explained.
    common::assert_warned(&d.warnings, &["no excitation signal", "--window"]);
}

/// CRC-16/MCRF4XX as MAVLink defines it, written here independently of the mavlink crate.
fn x25(bytes: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for &b in bytes {
        let mut tmp = b ^ (crc & 0xFF) as u8;
        tmp ^= tmp << 4;
        crc = (crc >> 8) ^ (u16::from(tmp) << 8) ^ (u16::from(tmp) << 3) ^ (u16::from(tmp) >> 4);
    }
    crc
}

#[test]
fn mavlink_channels_are_decoded_and_counted() {
    let heartbeat = |seq: u8| {
        let mut f = vec![
            0xFE, // STX: MAVLink 1
            0x09, // payload length 9
            seq,  // sequence
            0x01, // system id 1
            0x01, // component id 1
            0x00, // message id 0: HEARTBEAT
            0x00, 0x00, 0x00, 0x00, // custom_mode u32 = 0
            0x02, // type: MAV_TYPE_QUADROTOR
            0x03, // autopilot: MAV_AUTOPILOT_ARDUPILOTMEGA
            0x51, // base_mode
            0x04, // system_status: MAV_STATE_ACTIVE
            0x03, // mavlink_version 3
        ];
        let mut crc_in = f[1..].to_vec();
        crc_in.push(50); // CRC_EXTRA of HEARTBEAT
        f.extend_from_slice(&x25(&crc_in).to_le_bytes()); // checksum, little-endian
        f
    };
    let mut bad = heartbeat(9);
    let last = bad.len() - 1;
    bad[last] ^= 0xFF; // broken checksum: not a frame
    let msgs = vec![
        (1_000, heartbeat(0)),
        (2_000, heartbeat(1)),
        (3_000, [heartbeat(2), heartbeat(3)].concat()),
        (4_000, bad),
    ];
    let bytes = build(&[("/mavlink/from", "mavlink", msgs)]);
    let d = read_bytes(&bytes, Path::new("mav.mcap"), &ReadOptions::default()).unwrap();
    assert_eq!(stream(&d, "/mavlink/from").count, 4);
    // the frames go through the tlog reader's MAVLink mapping: the heartbeats name the autopilot
    assert_eq!(
        d.autopilot,
        vrft::log::Autopilot::Ardupilot,
        "{:?}",
        d.warnings
    );
}

#[test]
fn sources_name_the_topic_each_signal_came_from_after_the_fallbacks() {
    // no vehicle_angular_velocity: the rates come from vehicle_attitude rollspeed/pitchspeed,
    // and the source says so (as `inspect` shows it)
    let att: Vec<(u64, Vec<u8>)> = (0..20)
        .map(|k| {
            let t_us = 1_000_000 + k * 4000;
            let text = format!(
                r#"{{"timestamp": {t_us}, "q": [1.0, 0.0, 0.0, 0.0], "rollspeed": {}, "pitchspeed": 0.0, "yawspeed": 0.0}}"#,
                0.01 * k as f64
            );
            (k * 1_000_000, text.into_bytes())
        })
        .collect();
    let bytes = build(&[("/fmu/out/vehicle_attitude", "json", att)]);
    let d = read_bytes(&bytes, Path::new("att.mcap"), &ReadOptions::default()).unwrap();
    assert_eq!(d.raw.get(Channel::RollRate).map(|s| s.len()), Some(20));
    let src = |c: Channel| d.sources[c.index()].as_deref();
    assert_eq!(src(Channel::RollRate), Some("vehicle_attitude.rollspeed"));
    assert_eq!(src(Channel::PitchRate), Some("vehicle_attitude.pitchspeed"));
    assert_eq!(src(Channel::Roll), Some("vehicle_attitude.q"));
    assert_eq!(src(Channel::RollCmd), None);
    // every real MCAP: a signal with samples names a source, and a source names a read topic
    for rel in [
        "mcap/compressed.mcap",
        "rosbag2/cdr_test_0.mcap",
        "rosbag2/multiple_files_0.mcap",
        "pj-official-plugins/test_embedded_timestamp.mcap",
        "pj-official-plugins/test_publish_vs_log_time.mcap",
    ] {
        let Some(p) = real(rel) else { return };
        let d = read(&p, &ReadOptions::default()).unwrap();
        for c in Channel::ALL {
            let has = d.raw.get(c).is_some_and(|s| !s.is_empty());
            assert_eq!(has, d.sources[c.index()].is_some(), "{rel}: {}", c.name());
        }
    }
}

#[test]
fn the_declared_array_cap_is_configurable() {
    // one cdr channel whose ros2msg schema declares 2,000,000 floats: above the default cap of
    // 2^20 elements (refused, named), below a raised one (parsed and decoded)
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let schema = w
        .add_schema("a/msg/Big", "ros2msg", b"float32[2000000] big\n")
        .unwrap();
    let ch = w
        .add_channel(schema, "/big", "cdr", &std::collections::BTreeMap::new())
        .unwrap();
    let mut payload = vec![0u8, 1, 0, 0]; // CDR little-endian encapsulation header
    payload.extend(std::iter::repeat_n(0u8, 4 * 2_000_000));
    let header = mcap::records::MessageHeader {
        channel_id: ch,
        sequence: 0,
        log_time: 1_000,
        publish_time: 1_000,
    };
    w.write_to_known_channel(&header, &payload).unwrap();
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let path = Path::new("big.mcap");
    let d = read_bytes(&bytes, path, &ReadOptions::default()).unwrap();
    let said: Vec<String> = d.warnings.iter().map(ToString::to_string).collect();
    assert!(
        said.iter()
            .any(|w| w.contains("declares 2000000 elements") && w.contains("--max-array-elements")),
        "{said:?}"
    );
    assert!(stream(&d, "/big").fields.is_empty());
    let raised = ReadOptions {
        max_array_elements: Some(4_000_000),
        ..ReadOptions::default()
    };
    let d = read_bytes(&bytes, path, &raised).unwrap();
    assert_eq!(stream(&d, "/big").count, 1);
    assert!(!stream(&d, "/big").fields.is_empty());
}
