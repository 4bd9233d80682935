//! DataFlash reader and writer against independent numbers: the reference counts of
//! `../shared/real-logs/counts.json` (pymavlink), values read by hand from the real logs, a
//! SystemID log built byte by byte, write → read → grid round trips, and corruption sweeps.
//! Tests that need `../shared/real-logs` print a message and return when it is absent.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use vrft::log::ardupilot::ArdupilotParams;
use vrft::log::dataflash::{read, read_bytes, write};
use vrft::log::{Autopilot, ReadOptions};
use vrft::signals::resample::to_grid;
use vrft::signals::{Axis, Channel, Signals};

const MODERN: &str = "MethodicConfigurator/backend_log_80k.bin";
const OLD: &str = "pymavlink/test.BIN";

fn real(name: &str) -> Option<PathBuf> {
    common::real_log(name)
}

fn reference_counts() -> Option<BTreeMap<String, BTreeMap<String, u64>>> {
    let p = real("counts.json")?;
    let text = std::fs::read_to_string(&p).expect("counts.json reads");
    let v: serde_json::Value = serde_json::from_str(&text).expect("counts.json is JSON");
    let mut out = BTreeMap::new();
    for (file, entry) in v.as_object().expect("an object") {
        if entry["format"] != "dataflash" {
            continue;
        }
        let counts = entry["counts"]
            .as_object()
            .expect("dataflash entries have counts")
            .iter()
            .map(|(k, n)| (k.clone(), n.as_u64().expect("a count")))
            .collect();
        out.insert(file.clone(), counts);
    }
    Some(out)
}

#[test]
fn every_real_bin_has_the_reference_counts() {
    let Some(refs) = reference_counts() else {
        return;
    };
    assert!(refs.len() >= 2, "counts.json lists both .bin files");
    for (file, want) in refs {
        let Some(path) = real(&file) else { continue };
        let log = read(&path, &ReadOptions::default()).unwrap();
        let got: BTreeMap<String, u64> = log
            .streams
            .iter()
            .map(|s| (s.name.clone(), s.count))
            .collect();
        assert_eq!(got, want, "{file}");
        assert_eq!(log.autopilot, Autopilot::Ardupilot);
    }
}

#[test]
fn both_real_logs_end_mid_record_and_say_where() {
    let Some(modern) = real(MODERN) else { return };
    let log = read(&modern, &ReadOptions::default()).unwrap();
    // 81,920 bytes; the last complete record ends at 81,918.
    common::assert_warned(
        &log.warnings,
        &["ends at byte 81920", "record at byte 81918"],
    );
    let Some(old) = real(OLD) else { return };
    let log = read(&old, &ReadOptions::default()).unwrap();
    // 65,536 bytes; an AHR2 record (45 bytes) starts at 65,512 and is cut after 24.
    common::assert_warned(
        &log.warnings,
        &["AHR2 record at byte 65512 needs 45 bytes but only 24 remain"],
    );
}

#[test]
fn modern_log_values_parameters_and_units() {
    let Some(path) = real(MODERN) else { return };
    let log = read(&path, &ReadOptions::default()).unwrap();
    assert_eq!(log.params.len(), 1077);
    // First RATE: TimeUS 140184892, R 0.09067144989967346 deg/s, ROut 0.03667907416820526.
    let rate = log.raw.get(Channel::RollRate).unwrap();
    assert_eq!(rate.t[0], 140.184892);
    assert!((rate.y[0] - 0.09067144989967346f64.to_radians()).abs() < 1e-15);
    assert_eq!(
        log.raw.get(Channel::RollCmd).unwrap().y[0],
        0.03667907416820526
    );
    // First ATT: TimeUS 140186526, Roll -3.9143731594085693 deg.
    let roll = log.raw.get(Channel::Roll).unwrap();
    assert_eq!(roll.t[0], 140.186526);
    assert!((roll.y[0] - (-3.9143731594085693f64).to_radians()).abs() < 1e-15);
    assert_eq!(roll.len(), 5);
    let p = ArdupilotParams::from_params(&log.params);
    assert_eq!(p.rate_roll.p, Some(f64::from(0.121f32)));
    assert_eq!(p.rate_roll.d, Some(f64::from(0.0036f32)));
    assert_eq!(p.rate_roll.filt_d_hz, Some(21.0));
    assert_eq!((p.angle_roll_p, p.angle_pitch_p), (Some(4.5), Some(4.5)));
    assert_eq!(
        (p.loop_rate_hz, p.gyro_filter_hz),
        (Some(400.0), Some(42.0))
    );
    assert!(p.gains().is_some());
    assert!(log.markers.is_empty(), "no SystemID in this log");
    // The only warning is the cut at the end: every unit of ATT/RATE is what the mapping takes.
    assert_eq!(log.warnings.len(), 1, "{:?}", log.warnings);
    let fmt = log.streams.iter().find(|s| s.name == "RATE").unwrap();
    assert_eq!(fmt.fields.len(), 14);
    assert_eq!(fmt.first_s, Some(140.184892));
}

#[test]
fn old_log_centidegrees_without_fmtu() {
    let Some(path) = real(OLD) else { return };
    let log = read(&path, &ReadOptions::default()).unwrap();
    // ArduPlane 3.8 ATT "QccccCCCC": first Roll -718 centidegrees at TimeUS 81795644.
    let roll = log.raw.get(Channel::Roll).unwrap();
    assert_eq!(roll.t[0], 81.795644);
    assert!((roll.y[0] - (-7.18f64).to_radians()).abs() < 1e-12);
    assert_eq!(roll.len(), 24);
    assert_eq!(log.params.len(), 809);
    // The plane's PIDR has no Tar/Act, and there is no RATE: no rate channels.
    assert!(log.raw.get(Channel::RollRate).is_none());
    assert_eq!(log.warnings.len(), 1, "only the cut: {:?}", log.warnings);
}

#[test]
fn a_real_log_cut_anywhere_keeps_what_came_before() {
    let Some(path) = real(MODERN) else { return };
    let bytes = std::fs::read(&path).unwrap();
    let full = read_bytes(&bytes, &path, &ReadOptions::default()).unwrap();
    let total = |l: &vrft::log::LogData| l.streams.iter().map(|s| s.count).sum::<u64>();
    let boundaries = record_ends(&bytes);
    assert_eq!(boundaries.last(), Some(&81918));
    let mut prev = 0;
    let start = Instant::now();
    for cut in (1..bytes.len()).step_by(331) {
        match read_bytes(&bytes[..cut], &path, &ReadOptions::default()) {
            Ok(log) => {
                let n = total(&log);
                assert!(n >= prev && n <= total(&full), "cut {cut}: {n} records");
                prev = n;
                let warned = log
                    .warnings
                    .iter()
                    .map(ToString::to_string)
                    .any(|w| w.contains("the file ends"));
                assert_eq!(
                    warned,
                    !boundaries.contains(&cut),
                    "cut {cut}: {:?}",
                    log.warnings
                );
            }
            Err(e) => assert!(cut < 89, "cut {cut}: {e}"),
        }
    }
    assert!(start.elapsed() < Duration::from_secs(20));
}

/// Where each record of a clean log ends, by a minimal independent framer: FMT (type 128,
/// 89 bytes) carries the defined type at byte 3 and its length at byte 4.
fn record_ends(bytes: &[u8]) -> Vec<usize> {
    let mut len = [0usize; 256];
    len[128] = 89;
    let (mut pos, mut ends) = (0, Vec::new());
    while pos + 3 <= bytes.len() && bytes[pos] == 0xA3 && bytes[pos + 1] == 0x95 {
        let l = len[usize::from(bytes[pos + 2])];
        if l == 0 || pos + l > bytes.len() {
            break;
        }
        if bytes[pos + 2] == 128 {
            len[usize::from(bytes[pos + 3])] = usize::from(bytes[pos + 4]);
        }
        pos += l;
        ends.push(pos);
    }
    ends
}

/// A small deterministic generator for the sweeps (xorshift64*).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

fn sweep_flips(bytes: &[u8], path: &Path, trials: usize, seed: u64) {
    let mut rng = Rng(seed);
    let start = Instant::now();
    for _ in 0..trials {
        let mut b = bytes.to_vec();
        for _ in 0..1 + rng.next() % 8 {
            let i = (rng.next() % b.len() as u64) as usize;
            b[i] ^= 1 << (rng.next() % 8);
        }
        if rng.next().is_multiple_of(4) {
            let i = (rng.next() % b.len() as u64) as usize;
            b.truncate(i);
        }
        // Ok or a clear error: either way no panic.
        match read_bytes(&b, path, &ReadOptions::default()) {
            Ok(log) => assert!(log.streams.iter().all(|s| s.count > 0)),
            Err(e) => assert!(!e.to_string().is_empty()),
        }
    }
    assert!(
        start.elapsed() < Duration::from_secs(30),
        "{trials} corrupted reads took {:?}",
        start.elapsed()
    );
}

#[test]
fn flipped_bytes_in_real_logs_never_panic() {
    for (name, seed) in [(MODERN, 7), (OLD, 11)] {
        let Some(path) = real(name) else { return };
        let bytes = std::fs::read(&path).unwrap();
        sweep_flips(&bytes, &path, 300, seed);
    }
}

/// A closed-loop-looking record: attitude, rates, commands, and a roll then a pitch chirp.
fn synthetic(n: usize, ts: f64, t0: f64) -> Signals {
    let mut s = Signals::zeros(n, ts, t0);
    for k in 0..n {
        let t = k as f64 * ts;
        let chirp = |a: f64, b: f64| {
            if t >= a && t < b {
                let tau = t - a;
                0.05 * (2.0 * std::f64::consts::PI * (0.5 + 2.0 * tau) * tau).sin()
            } else {
                0.0
            }
        };
        let er = chirp(2.0, 6.0);
        let ep = chirp(8.0, 12.0);
        let vals = [
            0.1 * (0.7 * t).sin(),
            -0.05 * (0.9 * t).cos(),
            0.12 * (0.7 * t).sin(),
            -0.04 * (0.9 * t).cos(),
            0.8 * (3.1 * t).sin(),
            -0.6 * (2.3 * t).cos(),
            0.7 * (3.0 * t).sin(),
            -0.5 * (2.2 * t).cos(),
            0.02 * (5.0 * t).sin() + er,
            -0.03 * (4.0 * t).cos() + ep,
            er,
            ep,
        ];
        for (c, v) in Channel::ALL.into_iter().zip(vals) {
            s.get_mut(c)[k] = v;
        }
    }
    s
}

fn assert_close(a: &Signals, b: &Signals) {
    assert_eq!(a.len(), b.len());
    assert!((a.ts - b.ts).abs() < 1e-12, "ts {} vs {}", a.ts, b.ts);
    for (x, y) in a.time_s.iter().zip(&b.time_s) {
        assert!((x - y).abs() < 1e-9, "time {x} vs {y}");
    }
    for c in Channel::ALL {
        for (k, (x, y)) in a.get(c).iter().zip(b.get(c)).enumerate() {
            // f32 storage, and degrees for angles: a relative 1.2e-7 plus rounding of tiny values.
            let tol = 2e-7 * x.abs().max(1e-3);
            assert!((x - y).abs() <= tol, "{} sample {k}: {x} vs {y}", c.name());
        }
    }
}

#[test]
fn write_then_read_reproduces_the_record_and_the_parameters() {
    let s = synthetic(4000, 0.004, 1234.5);
    let params = ArdupilotParams::params_for(&vrft::vrft::controller::Gains::baseline(), 0.004);
    let mut bytes = Vec::new();
    write(&s, &params, &mut bytes).unwrap();
    let log = read_bytes(&bytes, Path::new("sim.bin"), &ReadOptions::default()).unwrap();
    assert!(log.warnings.is_empty(), "{:?}", log.warnings);
    let g = to_grid(&log.raw, None).unwrap();
    assert!(g.missing.is_empty(), "{:?}", g.missing);
    assert_close(&s, &g.signals);
    // The excitation is exactly zero outside the runs, and each run is one marker.
    assert_eq!(log.markers.len(), 2);
    assert_eq!(log.markers[0].axis, Some(Axis::Roll));
    assert_eq!(log.markers[1].axis, Some(Axis::Pitch));
    let k0 = s.index_at_or_after(1234.5 + 2.0);
    assert!(
        (log.markers[0].start_s - s.time_s[k0 + 1]).abs() < 1e-9,
        "first non-zero sample"
    );
    let p = ArdupilotParams::from_params(&log.params);
    let gains = p.gains().unwrap();
    assert!((gains.inner_p[(0, 0)] - 0.15).abs() < 1e-8);
    assert!((gains.inner_d[(1, 1)] - 0.003).abs() < 1e-9);
    assert_eq!(p.loop_rate_hz, Some(250.0));
    let rate = log.streams.iter().find(|s| s.name == "RATE").unwrap();
    assert_eq!(rate.count, 4000);
    let sidd = log.streams.iter().find(|s| s.name == "SIDD").unwrap();
    assert!(sidd.count > 1900 && sidd.count < 2001, "{}", sidd.count);
}

#[test]
fn a_written_file_reads_back_through_the_file_path() {
    let s = synthetic(500, 0.0025, 10.0);
    let dir = std::env::temp_dir().join(format!("vrft-df-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("roundtrip.bin");
    write(&s, &BTreeMap::new(), std::fs::File::create(&path).unwrap()).unwrap();
    let head = vrft::log::read_head(&path).unwrap();
    assert_eq!(
        vrft::log::detect(&path, &head),
        Some(vrft::log::Format::Dataflash)
    );
    let log = read(&path, &ReadOptions::default()).unwrap();
    let g = to_grid(&log.raw, None).unwrap();
    assert_close(&s, &g.signals);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn garbage_inside_a_written_log_is_skipped_and_reading_resumes() {
    let s = synthetic(1000, 0.004, 50.0);
    let mut bytes = Vec::new();
    write(&s, &BTreeMap::new(), &mut bytes).unwrap();
    let clean = read_bytes(&bytes, Path::new("a.bin"), &ReadOptions::default()).unwrap();
    // Overwrite 200 bytes in the middle with a pattern full of false headers.
    let mid = bytes.len() / 2;
    for (i, b) in bytes[mid..mid + 200].iter_mut().enumerate() {
        *b = [0xA3, 0x95, 75, 0x00][i % 4];
    }
    let log = read_bytes(&bytes, Path::new("a.bin"), &ReadOptions::default()).unwrap();
    let count = |l: &vrft::log::LogData, n: &str| {
        l.streams
            .iter()
            .find(|s| s.name == n)
            .map_or(0, |s| s.count)
    };
    // 200 bytes hold at most 200/36 + 2 ATT/RATE records of 36 and 63 bytes.
    let lost =
        count(&clean, "RATE") + count(&clean, "ATT") - count(&log, "RATE") - count(&log, "ATT");
    assert!(lost <= 8, "lost {lost} records to 200 bytes of garbage");
    common::assert_warned(&log.warnings, &["skipped"]);
}

#[test]
fn flipped_bytes_in_a_written_log_never_panic() {
    let s = synthetic(600, 0.004, 3.0);
    let mut bytes = Vec::new();
    write(&s, &BTreeMap::new(), &mut bytes).unwrap();
    sweep_flips(&bytes, Path::new("sim.bin"), 300, 3);
    for cut in (0..bytes.len()).step_by(173) {
        let _ = read_bytes(&bytes[..cut], Path::new("sim.bin"), &ReadOptions::default());
    }
}

/// A SystemID log built byte by byte: FMT for FMT, FMTU and RATE, SIDS, MODE and SIDD, then the
/// records of a mixer-pitch run.
#[test]
fn a_hand_built_systemid_log_maps_to_pitch_excitation() {
    fn fmt(id: u8, len: u8, name: &str, format: &str, cols: &str) -> Vec<u8> {
        let mut r = vec![0xA3, 0x95, 0x80]; // header, FMT
        r.push(id); // Type
        r.push(len); // Length, header included
        for (s, n) in [(name, 4), (format, 16), (cols, 64)] {
            let mut v = s.as_bytes().to_vec(); // NUL-padded char[n]
            v.resize(n, 0);
            r.extend(v);
        }
        r
    }
    let mut d = fmt(0x80, 89, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns");
    // RATE reduced to what the mapper reads: 3 + 8 + 6*4 = 35 bytes.
    d.extend(fmt(
        75,
        35,
        "RATE",
        "Qffffff",
        "TimeUS,R,P,RDes,PDes,ROut,POut",
    ));
    d.extend(fmt(10, 12, "SIDS", "QB", "TimeUS,Ax")); // 3 + 8 + 1
    d.extend(fmt(122, 12, "MODE", "QM", "TimeUS,Mode")); // 3 + 8 + 1
    d.extend(fmt(9, 19, "SIDD", "Qff", "TimeUS,Time,Targ")); // 3 + 8 + 4 + 4
    let rate = |d: &mut Vec<u8>, t: u64, pout: f32| {
        d.extend([0xA3, 0x95, 75]); // RATE header
        d.extend(t.to_le_bytes()); // TimeUS
        for v in [0.0f32, 0.0, 0.0, 0.0, 0.0, pout] {
            d.extend(v.to_le_bytes()); // R, P, RDes, PDes, ROut, POut
        }
    };
    rate(&mut d, 1_000_000, 0.0);
    d.extend([0xA3, 0x95, 10]); // SIDS header
    d.extend(1_002_500u64.to_le_bytes()); // TimeUS 1.0025 s
    d.push(11); // Ax = 11, mixer pitch
    d.extend([0xA3, 0x95, 122]); // MODE header
    d.extend(1_002_500u64.to_le_bytes()); // TimeUS
    d.push(25); // Mode 25 = SystemID
    for (k, targ) in [0.01f32, -0.02].into_iter().enumerate() {
        let t = 1_002_500 + 2500 * k as u64;
        rate(&mut d, t, 0.1 + targ);
        d.extend([0xA3, 0x95, 9]); // SIDD header
        d.extend(t.to_le_bytes()); // TimeUS
        d.extend((0.0025f32 * k as f32).to_le_bytes()); // Time since start, s
        d.extend(targ.to_le_bytes()); // Targ
    }
    d.extend([0xA3, 0x95, 122]); // MODE header
    d.extend(1_007_500u64.to_le_bytes()); // TimeUS 1.0075 s
    d.push(2); // Mode 2 = ALT_HOLD: the run ends
    rate(&mut d, 1_007_500, 0.1);

    let log = read_bytes(&d, Path::new("hand.bin"), &ReadOptions::default()).unwrap();
    assert!(log.warnings.is_empty(), "{:?}", log.warnings);
    assert_eq!(log.markers.len(), 1);
    let m = &log.markers[0];
    assert_eq!(
        (m.axis, m.start_s, m.end_s),
        (Some(Axis::Pitch), 1.0025, 1.005)
    );
    let exc = log.raw.get(Channel::PitchExc).unwrap();
    assert_eq!(exc.t, vec![1.0, 1.0025, 1.005, 1.0075]);
    assert_eq!(
        exc.y,
        vec![0.0, f64::from(0.01f32), f64::from(-0.02f32), 0.0]
    );
    let roll_exc = log.raw.get(Channel::RollExc).unwrap();
    assert_eq!(
        (roll_exc.t.to_vec(), roll_exc.y.clone()),
        (vec![1.0], vec![0.0])
    );
    let g = to_grid(&log.raw, None).unwrap();
    assert_eq!(g.signals.ts, 0.0025);
    assert_eq!(
        g.signals.get(Channel::PitchExc),
        &[0.0, f64::from(0.01f32), f64::from(-0.02f32), 0.0]
    );
    assert_eq!(
        g.signals.get(Channel::PitchCmd)[1],
        f64::from(0.1f32 + 0.01)
    );
}

/// The PRBS fixture written with ArduCopter 3.3-3.6 field names by the project's own writer
/// (`fixtures/regenerate.sh`: `cargo run --release --example convert -- fixtures/id_prbs.csv
/// fixtures/id_prbs_copter33.bin --copter33`).
#[test]
fn a_copter33_log_reads_with_its_counts_and_tunes_like_the_modern_log() {
    use vrft::log::dataflash::{write_named, FieldNames};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let csv = root.join("fixtures/id_prbs.csv");
    let old = root.join("fixtures/id_prbs_copter33.bin");
    assert!(
        old.is_file(),
        "{} is missing: run fixtures/regenerate.sh",
        old.display()
    );
    let s = vrft::signals::csv::read_path(&csv).unwrap().signals;
    let n = s.len() as u64;
    // the committed bytes are what the writer writes today
    let mut again = Vec::new();
    write_named(&s, &BTreeMap::new(), &mut again, FieldNames::Copter33).unwrap();
    let bytes = std::fs::read(&old).unwrap();
    assert!(
        bytes == again,
        "the fixture differs from the writer's output: run fixtures/regenerate.sh"
    );
    let log = read(&old, &ReadOptions::default()).unwrap();
    let stream = |name: &str| log.streams.iter().find(|x| x.name == name);
    let rate = stream("RATE").expect("RATE");
    assert_eq!(rate.count, n);
    for f in ["RllDes", "Rll", "RllOut", "PitDes", "Pit", "PitOut"] {
        assert!(rate.fields.iter().any(|x| x == f), "{:?}", rate.fields);
    }
    assert!(
        !rate.fields.iter().any(|x| x == "R" || x == "RDes"),
        "{:?}",
        rate.fields
    );
    assert_eq!(stream("ATT").map(|x| x.count), Some(n));
    assert!(stream("FMTU").is_none(), "a 3.3-era log has no FMTU");
    let (rates, sp) = (
        Channel::TUNED[2..].iter(),
        [Channel::Roll, Channel::PitchSp],
    );
    let rate_sp = [Channel::RollRateSp, Channel::PitchRateSp];
    for &c in rates.chain(&rate_sp).chain(&sp) {
        assert_eq!(
            log.raw.get(c).map(|x| x.len() as u64),
            Some(n),
            "{}",
            c.name()
        );
    }
    assert_eq!(
        log.sources[Channel::RollRate.index()].as_deref(),
        Some("RATE.Rll")
    );
    assert_eq!(
        log.sources[Channel::PitchCmd.index()].as_deref(),
        Some("RATE.PitOut")
    );
    // the same flight with today's names: the same signals, the same gains
    let dir = std::env::temp_dir().join(format!("vrft-df33-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let modern = dir.join("id_prbs.bin");
    write(
        &s,
        &BTreeMap::new(),
        std::fs::File::create(&modern).unwrap(),
    )
    .unwrap();
    let new = read(&modern, &ReadOptions::default()).unwrap();
    for c in Channel::ALL {
        assert_eq!(log.raw.get(c), new.raw.get(c), "{}", c.name());
    }
    let tune = |f: &Path, mode: &str| -> serde_json::Value {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_vrft"))
            .args(["tune", f.to_str().unwrap(), mode, "--format", "json", "-q"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v.as_object_mut().unwrap().remove("file");
        v
    };
    for mode in ["--siso", "--mimo"] {
        let (a, b) = (tune(&old, mode), tune(&modern, mode));
        assert!(a["gains"].is_object(), "{a}");
        assert_eq!(a, b, "{mode}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
