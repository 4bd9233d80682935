//! The DataFlash read on two threads gives the one-thread read exactly: every field of the
//! result (series, streams and their counts, SystemID markers, flight state, parameters,
//! warnings in their order) compared through its `Debug` text, for splits at many points of a
//! `vrft sim` log, of a hand-written log with parameter changes, late definitions, unit
//! records, garbage and a cut end, and of the real DataFlash logs; and the one-thread read
//! gives the read with every record on the full path (no fast path for the kept messages).

mod common;

use std::path::Path;

use vrft::log::dataflash::{read_bytes_plain, read_bytes_split, DfWriter, Value};

/// The one-thread read of `d` as text (or its error); it is also the read with every record on
/// the full path (no fast path for the kept messages, no sizing walk), exactly.
fn one(d: &[u8]) -> String {
    let text = match read_bytes_split(d, Path::new("x.bin"), None) {
        Ok((log, split)) => {
            assert_eq!(split, None);
            format!("{log:?}")
        }
        Err(e) => format!("error {e}"),
    };
    let plain = match read_bytes_plain(d, Path::new("x.bin")) {
        Ok(log) => format!("{log:?}"),
        Err(e) => format!("error {e}"),
    };
    assert!(
        text == plain,
        "the fast path differs from the full path on {} bytes",
        d.len()
    );
    text
}

/// Reads `d` split at every one of `points` and compares with the one-thread read; returns how
/// many of the reads did run on two threads.
fn same_at(d: &[u8], points: impl IntoIterator<Item = usize>) -> usize {
    let want = one(d);
    let mut split = 0;
    for at in points {
        let got = match read_bytes_split(d, Path::new("x.bin"), Some(at)) {
            Ok((log, s)) => {
                if let Some(s) = s {
                    assert!(s >= at && s < d.len(), "split at {s} for {at}");
                    split += 1;
                }
                format!("{log:?}")
            }
            Err(e) => format!("error {e}"),
        };
        assert!(got == want, "split at byte {at} of {} differs", d.len());
    }
    split
}

/// `n` points spread over `d`, plus its first and last bytes.
fn spread(d: &[u8], n: usize) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).map(|k| k * d.len() / n).collect();
    p.extend([1, d.len().saturating_sub(1)]);
    p
}

/// The bytes of a 10 s `vrft sim --experiment prbs` DataFlash log (`name` its scratch folder).
fn sim_log(name: &str) -> Vec<u8> {
    let dir = common::tmpdir("dfsplit", name);
    let path = dir.join("sim.bin");
    common::sim_prbs(&path, &[]);
    std::fs::read(&path).unwrap()
}

#[test]
fn a_sim_log_reads_the_same_split_anywhere() {
    // two SystemID runs (roll, then pitch): many of the splits fall inside one
    let d = sim_log("sim");
    let splits = same_at(&d, spread(&d, 37));
    assert!(splits >= 35, "only {splits} of the reads were split");
    let (log, _) = read_bytes_split(&d, Path::new("sim.bin"), Some(d.len() / 2)).unwrap();
    assert_eq!(log.markers.len(), 2);
}

/// The record boundary the split of `d` at byte `at` starts from (the first record at or
/// after it), with the next one.
fn boundary(d: &[u8], at: usize) -> (usize, usize) {
    let start = |a| {
        read_bytes_split(d, Path::new("x.bin"), Some(a))
            .unwrap()
            .1
            .unwrap()
    };
    let s = start(at);
    (s, start(s + 1))
}

#[test]
fn a_sim_log_edited_at_the_cut_reads_the_same() {
    let d = sim_log("edit");
    // the cut the reader makes (two fifths of the file) and the record there
    let (s, next) = boundary(&d, d.len() / 5 * 2);
    let rec = d[s..next].to_vec();
    // the record just before the cut
    let mut before = boundary(&d, s - 200).0;
    loop {
        let (b, n) = boundary(&d, before);
        if n >= s {
            break;
        }
        before = n.max(b + 1);
    }
    assert!(before < s);
    let with = |at: usize, bytes: &[u8], drop: usize| {
        let mut e = d[..at].to_vec();
        e.extend_from_slice(bytes);
        e.extend_from_slice(&d[at + drop..]);
        e
    };
    // the record again with its first field NaN (a sample left out of one channel)
    let mut nan = rec.clone();
    nan[11..15].copy_from_slice(&f32::NAN.to_le_bytes());
    let edits = [
        ("garbage at the cut", with(s, &[0xA3, 0x95, 0xEE, 1, 2], 0)),
        ("garbage after the first record", with(next, &[0x55; 7], 0)),
        (
            "a record cut short at the cut",
            with(s, &rec[..rec.len() / 2], 0),
        ),
        ("the record at the cut twice", with(s, &rec, 0)),
        ("a NaN field at the cut", with(s, &nan, 0)),
        ("a NaN field just before the cut", with(before, &nan, 0)),
        ("the record at the cut dropped", with(s, &[], rec.len())),
    ];
    for (what, e) in edits {
        let cut = e.len() / 5 * 2;
        let points = [cut - 1, cut, cut + 1, s - 1, s, s + 1, next, next + 3];
        let split = same_at(&e, points.into_iter().chain(spread(&e, 9)));
        assert!(split >= 5, "{what}: only {split} reads were split");
    }
}

/// A writer with ArduPilot's `ATT` (type 1) and `RATE` (type 2) defined.
fn att_and_rate() -> DfWriter<Vec<u8>> {
    let mut w = DfWriter::new(Vec::new()).unwrap();
    w.define(
        1,
        "ATT",
        "Qffffff",
        "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw",
    )
    .unwrap();
    w.define(
        2,
        "RATE",
        "Qfffffffff",
        "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut",
    )
    .unwrap();
    w
}

/// A log whose `ATT` records are eight times denser after `n / 2` than before: the estimate of
/// the records after a cut in the first half falls short.
fn denser_later(n: u64) -> Vec<u8> {
    let mut w = att_and_rate();
    for k in 0..n {
        let x = (k as f64 * 0.01).sin();
        let t = Value::U(1_000_000 + 2500 * k);
        if k >= n / 2 || k % 8 == 0 {
            w.record(1, &[vec![t], f(&[x, x, -x, -x, 10.0, 12.0])].concat())
                .unwrap();
        }
        w.record(2, &[vec![t], f(&[x; 9])].concat()).unwrap();
    }
    w.into_inner()
}

/// `d` holds `rolls` roll samples and reads the same split at 31 points (29 or more on two
/// threads).
fn same_with_rolls(d: &[u8], rolls: usize) {
    let log = read_bytes_split(d, Path::new("d.bin"), None).unwrap().0;
    let roll = log.raw.get(vrft::signals::Channel::Roll).unwrap();
    assert_eq!(roll.len(), rolls);
    let split = same_at(d, spread(d, 31));
    assert!(split >= 29, "only {split} of the reads were split");
}

#[test]
fn a_short_estimate_after_the_cut_reads_the_same() {
    same_with_rolls(&denser_later(40_000), 20_000 + 2_500);
}

/// A log whose type 1 is an `ATT` without time (counted, never a sample) up to `n / 2`, then
/// is defined again with `TimeUS`: before a cut after the redefinition, the sizing walk
/// counts more `ATT` records than the first part's walk writes.
fn untimed_then_timed(n: u64) -> Vec<u8> {
    let mut w = DfWriter::new(Vec::new()).unwrap();
    w.define(1, "ATT", "ff", "Roll,Pitch").unwrap();
    w.define(2, "RATE", "Qfff", "TimeUS,R,P,ROut").unwrap();
    for k in 0..n {
        let t = Value::U(1_000_000 + 2500 * k);
        if k == n / 2 {
            w.define(1, "ATT", "Qff", "TimeUS,Roll,Pitch").unwrap();
        }
        let att = if k < n / 2 {
            f(&[1.0, 2.0])
        } else {
            [vec![t], f(&[1.0, 2.0])].concat()
        };
        w.record(1, &att).unwrap();
        w.record(2, &[vec![t], f(&[0.5; 3])].concat()).unwrap();
    }
    w.into_inner()
}

#[test]
fn records_counted_but_not_kept_before_the_cut_read_the_same() {
    same_with_rolls(&untimed_then_timed(20_000), 10_000);
}

/// Field values of one record.
fn f(v: &[f64]) -> Vec<Value<'static>> {
    v.iter().map(|&x| Value::F(x)).collect()
}

/// A log with what the second thread must leave to the first: parameter changes (more than
/// are detailed), a firmware banner, arming events, SystemID runs on roll and on a rate axis,
/// a FMTU that changes the unit of ATT.Roll part-way, a type defined late, a late PIDR (dropped,
/// RATE is there), a mapped type without time, and garbage.
fn hand_log(n: u64) -> Vec<u8> {
    let mut w = att_and_rate();
    w.define(3, "PARM", "QNf", "TimeUS,Name,Value").unwrap();
    w.define(4, "MSG", "QZ", "TimeUS,Message").unwrap();
    w.define(5, "EV", "QB", "TimeUS,Id").unwrap();
    w.define(6, "MODE", "QB", "TimeUS,Mode").unwrap();
    w.define(7, "SIDS", "QBf", "TimeUS,Ax,Mag").unwrap();
    w.define(8, "SIDD", "Qff", "TimeUS,Time,Targ").unwrap();
    w.define(9, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
        .unwrap();
    let us = |k: u64| Value::U(1_000_000 + 2500 * k);
    w.record(4, &[us(0), Value::S("ArduCopter V4.5.1")])
        .unwrap();
    w.record(3, &[us(0), Value::S("ATC_RAT_RLL_P"), Value::F(0.1)])
        .unwrap();
    w.record(5, &[us(0), Value::U(10)]).unwrap();
    w.record(5, &[us(1), Value::U(28)]).unwrap();
    for k in 0..n {
        let x = (k as f64 * 0.01).sin();
        w.record(1, &[vec![us(k)], f(&[x, x, -x, -x, 10.0, 12.0])].concat())
            .unwrap();
        w.record(2, &[vec![us(k)], f(&[x; 9])].concat()).unwrap();
        // SystemID on roll from n/5 to 2n/5, on rate roll (not usable) from 3n/5 to 4n/5
        for (start, ax) in [(n / 5, 10u64), (3 * n / 5, 7)] {
            if k == start {
                w.record(7, &[us(k), Value::U(ax), Value::F(0.1)]).unwrap();
                w.record(6, &[us(k), Value::U(25)]).unwrap();
            }
            if k >= start && k < start + n / 5 {
                let time = (k - start) as f64 * 0.0025;
                w.record(8, &[us(k), Value::F(time), Value::F(0.05 * x)])
                    .unwrap();
            }
            if k == start + n / 5 {
                w.record(6, &[us(k), Value::U(2)]).unwrap();
            }
        }
        if k % (n / 20) == n / 40 {
            let p = 0.1 + k as f64 * 1e-4;
            w.record(3, &[us(k), Value::S("ATC_RAT_RLL_P"), Value::F(p)])
                .unwrap();
        }
        if k == n / 2 {
            // ATT.Roll in rad from here; a new type; PIDR after RATE; ANG without time
            let fmtu = [us(k), Value::U(1), Value::S("s-r"), Value::S("F00")];
            w.record(9, &fmtu).unwrap();
            w.define(20, "XYZ", "Qh", "TimeUS,V").unwrap();
            w.define(21, "PIDR", "Qfffffff", "TimeUS,Tar,Act,P,I,D,FF,DFF")
                .unwrap();
            w.define(22, "ANG", "ff", "Roll,Pitch").unwrap();
        }
        if k > n / 2 && k % 7 == 0 {
            w.record(20, &[us(k), Value::I(-3)]).unwrap();
            w.record(21, &[vec![us(k)], f(&[0.1; 7])].concat()).unwrap();
            w.record(22, &f(&[1.0, 2.0])).unwrap();
        }
        if k == 3 * n / 4 {
            w.get_mut().extend([0xA3, 0x95, 1, 0xA3, 0x00, 0x11, 0x42]);
        }
    }
    w.record(5, &[us(n), Value::U(18)]).unwrap();
    w.record(5, &[us(n + 1), Value::U(11)]).unwrap();
    w.into_inner()
}

#[test]
fn a_log_with_state_in_both_parts_reads_the_same_split_anywhere() {
    let d = hand_log(4000);
    let log = read_bytes_split(&d, Path::new("h.bin"), None).unwrap().0;
    let text: Vec<String> = log.warnings.iter().map(ToString::to_string).collect();
    // the log holds what the test is about
    assert!(text.iter().any(|w| w.contains("ATC_RAT_RLL_P")), "{text:?}");
    assert!(
        text.iter().any(|w| w.contains("skipped 7 byte(s)")),
        "{text:?}"
    );
    assert_eq!(log.markers.len(), 1);
    assert!(log.raw.flight.armed.is_some());
    let splits = same_at(&d, spread(&d, 61));
    // the points after the garbage are read on one thread (the first walk stops there)
    assert!(splits >= 40, "only {splits} of the reads were split");
}

#[test]
fn a_cut_or_damaged_log_reads_the_same_split_anywhere() {
    let d = hand_log(2000);
    for cut in [d.len() - 1, d.len() - 30, 2 * d.len() / 3 + 5] {
        let c = &d[..cut];
        assert!(one(c).contains("Truncated"), "cut at {cut}");
        assert!(same_at(c, spread(c, 23)) >= 15);
    }
    // flipped bytes in either part: a damaged first part is read on one thread
    let mut x = 7u64;
    for _ in 0..6 {
        let mut c = d.clone();
        for _ in 0..4 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let i = (x >> 33) as usize % c.len();
            c[i] ^= 0x5A;
        }
        same_at(&c, spread(&c, 11));
    }
}

#[test]
fn the_real_logs_read_the_same_split_anywhere() {
    for name in [
        "MethodicConfigurator/backend_log_80k.bin",
        "pymavlink/test.BIN",
    ] {
        let Some(path) = common::real_log(name) else {
            return;
        };
        let d = std::fs::read(&path).unwrap();
        let splits = same_at(&d, spread(&d, 97));
        assert!(
            splits >= 90,
            "{name}: only {splits} of the reads were split"
        );
    }
}
