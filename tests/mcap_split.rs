//! The MCAP read on two threads (the chunks in two halves) gives the one-pass read exactly:
//! every field of the result (series, streams with their counts, first and last times and
//! fields, markers, flight state, warnings in their order) compared through its `Debug` text,
//! split before every chunk of a `vrft sim` log (zstd, and the same messages uncompressed), of
//! a hand-written log whose channels first appear on both sides of the splits (status, landing
//! and autotune states, unwanted channels, an undecodable one), and before many chunks of the
//! real MCAP logs; and the `vrft` binary gives the same report with `VRFT_THREADS=1`.

mod common;

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions};
use vrft::log::mcap::read_bytes_split;
use vrft::log::ReadOptions;

/// The one-pass read of `d` as text (or its error).
fn one(d: &[u8]) -> String {
    match read_bytes_split(d, Path::new("x.mcap"), &ReadOptions::default(), None) {
        Ok((log, split)) => {
            assert_eq!(split, None);
            format!("{log:?}")
        }
        Err(e) => format!("error {e}"),
    }
}

/// The chunks of `d` in its summary.
fn chunks(d: &[u8]) -> usize {
    mcap::Summary::read(d)
        .ok()
        .flatten()
        .map_or(0, |s| s.chunk_indexes.len())
}

/// Reads `d` split before each chunk in `at` and compares with the one-pass read; returns how
/// many of the reads did run on two threads.
fn same_at(d: &[u8], at: impl IntoIterator<Item = usize>) -> usize {
    let want = one(d);
    let mut split = 0;
    for k in at {
        let got = match read_bytes_split(d, Path::new("x.mcap"), &ReadOptions::default(), Some(k)) {
            Ok((log, s)) => {
                if let Some(s) = s {
                    assert!(s > 8 && s < d.len(), "split at byte {s} for chunk {k}");
                    split += 1;
                }
                format!("{log:?}")
            }
            Err(e) => format!("error {e}"),
        };
        assert!(got == want, "split before chunk {k} differs");
    }
    split
}

/// `d`'s messages written again, uncompressed, in chunks of about `chunk` bytes (schemas and
/// channels as they were).
fn rewritten(d: &[u8], compression: Option<Compression>, chunk: u64) -> Vec<u8> {
    let mut w = WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(chunk))
        .profile("ros2")
        .create(Cursor::new(Vec::new()))
        .unwrap();
    for m in mcap::MessageStream::new(d).unwrap() {
        w.write(&m.unwrap()).unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn a_sim_log_reads_the_same_split_before_every_chunk() {
    let dir = common::tmpdir("mcapsplit", "sim");
    let path = dir.join("sim.mcap");
    common::sim_prbs(&path, &[]);
    let zstd = std::fs::read(&path).unwrap();
    // Small chunks, so that the splits fall all over the flight.
    for (name, d) in [
        ("zstd", rewritten(&zstd, Some(Compression::Zstd), 64 << 10)),
        ("uncompressed", rewritten(&zstd, None, 64 << 10)),
        ("as written", zstd),
    ] {
        let n = chunks(&d);
        assert!(n >= 2, "{name}: {n} chunks");
        let splits = same_at(&d, 0..n);
        assert_eq!(splits, n, "{name}: only {splits} of {n} reads were split");
    }
}

/// One JSON message.
fn put(w: &mut mcap::Writer<Cursor<Vec<u8>>>, id: u16, us: u64, v: serde_json::Value) {
    let header = MessageHeader {
        channel_id: id,
        sequence: 0,
        log_time: us * 1000,
        publish_time: us * 1000,
    };
    w.write_to_known_channel(&header, &serde_json::to_vec(&v).unwrap())
        .unwrap();
}

/// A log of 2000 samples at 250 Hz in chunks of 4 KiB: the attitude throughout, the rates
/// from sample 700 on, arming, landing and autotune states changing on both sides of the
/// splits, an unwanted channel with no `timestamp` from the start and one with a `timestamp`
/// from sample 1500 on, and a CDR channel whose schema does not parse.
fn handmade(compression: Option<Compression>) -> Vec<u8> {
    let mut w = WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(4096))
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let meta = BTreeMap::new();
    let json = |w: &mut mcap::Writer<_>, topic: &str| w.add_channel(0, topic, "json", &meta);
    let att = json(&mut w, "/fmu/out/vehicle_attitude").unwrap();
    let rate = json(&mut w, "/fmu/out/vehicle_angular_velocity").unwrap();
    let status = json(&mut w, "/fmu/out/vehicle_status").unwrap();
    let land = json(&mut w, "/fmu/out/vehicle_land_detected").unwrap();
    let tune = json(&mut w, "/fmu/out/autotune_attitude_control_status").unwrap();
    let other = json(&mut w, "/other").unwrap();
    let late = json(&mut w, "/late_with_time").unwrap();
    let sid = w
        .add_schema(
            "bad/msg/Bad",
            "ros2msg",
            b"this is not a message definition",
        )
        .unwrap();
    let bad = w.add_channel(sid, "/bad", "cdr", &meta).unwrap();
    for k in 0..2000u64 {
        let us = 1_000_000 + k * 4000;
        let a = (k as f64 * 0.01).sin() * 0.2;
        let q = [(a / 2.0).cos(), (a / 2.0).sin(), 0.0, 0.0];
        put(
            &mut w,
            att,
            us,
            serde_json::json!({"timestamp": us, "q": q}),
        );
        if k >= 700 {
            let xyz = [a, -a, 0.5 * a];
            put(
                &mut w,
                rate,
                us,
                serde_json::json!({"timestamp": us, "xyz": xyz}),
            );
        }
        if k % 25 == 0 {
            let armed = if (200..1800).contains(&k) { 2 } else { 1 };
            let st = serde_json::json!({"timestamp": us, "arming_state": armed, "vehicle_type": 1});
            put(&mut w, status, us, st);
            let landed = u8::from(!(300..1700).contains(&k));
            put(
                &mut w,
                land,
                us,
                serde_json::json!({"timestamp": us, "landed": landed}),
            );
            let state = [1, 2, 2, 3, 4, 4, 5, 6, 11][(k / 250) as usize % 9];
            put(
                &mut w,
                tune,
                us,
                serde_json::json!({"timestamp": us, "state": state}),
            );
            put(&mut w, other, us, serde_json::json!({"value": k}));
            let header = MessageHeader {
                channel_id: bad,
                sequence: 0,
                log_time: us * 1000,
                publish_time: us * 1000,
            };
            w.write_to_known_channel(&header, &[0, 1, 0, 0, 1, 2, 3, 4])
                .unwrap();
        }
        if k >= 1500 {
            put(
                &mut w,
                late,
                us,
                serde_json::json!({"timestamp": us + 7, "v": 1}),
            );
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn a_handmade_log_reads_the_same_split_before_every_chunk() {
    for comp in [None, Some(Compression::Zstd), Some(Compression::Lz4)] {
        let d = handmade(comp);
        let n = chunks(&d);
        assert!(n >= 20, "{comp:?}: {n} chunks");
        let log =
            vrft::log::mcap::read_bytes(&d, Path::new("x.mcap"), &ReadOptions::default()).unwrap();
        let f = &log.raw.flight;
        assert!(f.armed.is_some() && f.airborne.is_some(), "{f:?}");
        assert!(!log.markers.is_empty(), "no autotune markers");
        let splits = same_at(&d, 0..n);
        // The splits after the first message of `/late_with_time` are read in one pass (its
        // first message in the tail gives its own time, which the head's state would not).
        assert!(
            splits >= n * 6 / 10,
            "{comp:?}: only {splits} of {n} reads were split"
        );
        assert!(splits < n, "{comp:?}: every read was split");
    }
}

#[test]
fn the_real_mcaps_read_the_same_split() {
    let Some(root) = common::real_logs() else {
        return;
    };
    let files = common::files_with(&root, "mcap");
    let (mut split, mut tried) = (0, 0);
    for f in &files {
        let d = std::fs::read(f).unwrap();
        let n = chunks(&d);
        let mut at: Vec<usize> = (0..9)
            .map(|i| i * n / 9)
            .chain([n.saturating_sub(1)])
            .collect();
        at.dedup();
        tried += at.len();
        let s = same_at(&d, at);
        eprintln!("{}: {n} chunks, {s} reads split", f.display());
        split += s;
    }
    eprintln!("{} real MCAPs: {split} of {tried} reads split", files.len());
    assert!(
        split >= 9,
        "only {split} reads of the real MCAPs were split"
    );
}

#[test]
fn the_binary_reports_the_same_on_one_thread_and_two() {
    let dir = common::tmpdir("mcapsplit", "cli");
    let path = dir.join("f.mcap");
    // 60 s of flight: about 6 MB, over the size the read splits at.
    common::sim(&path, &["--experiment", "prbs", "--duration", "60"]);
    assert!(std::fs::metadata(&path).unwrap().len() >= 4 << 20);
    let run = |threads: &str| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_vrft"))
            .args(["inspect", "--format", "json"])
            .arg(&path)
            .env("VRFT_THREADS", threads)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", common::stderr(&o));
        (o.stdout, o.stderr)
    };
    assert_eq!(run("1"), run("2"));
}

#[test]
fn a_chunk_index_that_points_inside_a_record_is_read_in_one_pass() {
    let d = handmade(None);
    let summary = mcap::Summary::read(&d).unwrap().unwrap();
    let k = summary.chunk_indexes.len() / 2;
    let real = summary.chunk_indexes[k].chunk_start_offset;
    // A byte inside the chunk before that reads as a chunk opcode (0x06), not a record start.
    let prev = &summary.chunk_indexes[k - 1];
    let fake = (prev.chunk_start_offset + 40..real)
        .find(|&p| d[p as usize] == 0x06)
        .expect("a 0x06 byte inside the chunk");
    let mut bad = d.clone();
    let want = real.to_le_bytes();
    let summary_start = summary.chunk_indexes.last().unwrap().chunk_start_offset as usize;
    let at = (summary_start..bad.len() - 8)
        .find(|&i| bad[i..i + 8] == want)
        .expect("the chunk index's offset");
    bad[at..at + 8].copy_from_slice(&fake.to_le_bytes());
    // No summary CRC, so that the summary is still read.
    let crc = bad.len() - 8 - 4;
    bad[crc..crc + 4].copy_from_slice(&[0; 4]);
    let read = mcap::Summary::read(&bad).unwrap().unwrap();
    assert_eq!(read.chunk_indexes[k].chunk_start_offset, fake);
    let (log, split) =
        read_bytes_split(&bad, Path::new("x.mcap"), &ReadOptions::default(), Some(k)).unwrap();
    assert_eq!(split, None, "split at a byte that starts no record");
    assert_eq!(format!("{log:?}"), one(&bad));
    assert_eq!(format!("{log:?}"), one(&d));
}

/// `d` with the entry count of every message index record of the chunks from `from` on
/// changed by `delta` entries (the records' own lengths kept, so the file reads as before):
/// the counts the split read sizes its columns from, wrong.
fn miscounted(d: &[u8], from: usize, delta: i64) -> Vec<u8> {
    let mut d = d.to_vec();
    let summary = mcap::Summary::read(&d).unwrap().unwrap();
    for c in summary.chunk_indexes.iter().skip(from) {
        for &off in c.message_index_offsets.values() {
            let at = off as usize + 11;
            let len = u32::from_le_bytes(d[at..at + 4].try_into().unwrap());
            let len = (len as i64 + 16 * delta).max(0) as u32;
            d[at..at + 4].copy_from_slice(&len.to_le_bytes());
        }
    }
    d
}

#[test]
fn message_indexes_that_miscount_still_read_the_same() {
    let dir = common::tmpdir("mcapsplit", "miscount");
    let path = dir.join("sim.mcap");
    common::sim_prbs(&path, &[]);
    let d = rewritten(&std::fs::read(&path).unwrap(), None, 64 << 10);
    let n = chunks(&d);
    // each count one or many over or under, on both sides of the splits or after one
    for (from, delta) in [(0, 1), (0, -1), (0, 40), (0, -40), (n / 2, 3), (n / 2, -3)] {
        let bad = miscounted(&d, from, delta);
        assert_eq!(
            one(&bad),
            one(&d),
            "{from} {delta}: the file reads otherwise"
        );
        let at = [1, n / 3, n / 2, n - 1];
        assert_eq!(same_at(&bad, at), 4, "{from} {delta}: a read was not split");
    }
}
