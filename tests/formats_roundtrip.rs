//! The same flight in every log format gives the same gains as its canonical CSV (issue 3 item 6,
//! issues 5-7 item 4): the fixture flight is written with each format's writer, read back,
//! put on the grid and tuned. The formats store values as float32, so the gains agree to the
//! precision that float32 signals allow (checked at 1e-4 of each matrix's largest entry; the
//! observed differences are printed).

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use vrft::log::ReadOptions;
use vrft::signals::{csv, resample, Signals};
use vrft::vrft::{tune, Mode, TuneOptions, TunedGains};

fn fixture() -> Signals {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/id_prbs.csv");
    csv::read_path(&p).unwrap().signals
}

fn gains(s: &Signals, mode: Mode) -> TunedGains {
    tune(
        s,
        &TuneOptions {
            mode,
            ..TuneOptions::default()
        },
    )
    .unwrap()
    .gains
}

fn max_rel(a: &TunedGains, b: &TunedGains) -> f64 {
    let pairs = [
        (a.outer_p.unwrap(), b.outer_p.unwrap()),
        (a.inner_p, b.inner_p),
        (a.inner_i, b.inner_i),
        (a.inner_d, b.inner_d),
    ];
    pairs
        .iter()
        .map(|(x, y)| {
            let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            (x - y).iter().fold(0.0f64, |m, v| m.max(v.abs())) / scale
        })
        .fold(0.0, f64::max)
}

fn check(name: &str, back: Signals, s: &Signals) {
    assert_eq!(back.len(), s.len(), "{name}: samples");
    assert!((back.ts - s.ts).abs() < 1e-12, "{name}: ts {}", back.ts);
    for mode in [Mode::Mimo, Mode::Siso] {
        let e = max_rel(&gains(&back, mode), &gains(s, mode));
        eprintln!("{name} {mode:?}: largest relative gain difference {e:.2e}");
        assert!(e < 1e-4, "{name} {mode:?}: {e:.2e}");
    }
}

#[test]
fn ulog_gives_the_csv_gains() {
    let s = fixture();
    let mut buf = Vec::new();
    vrft::log::ulog::write(&s, &BTreeMap::new(), &mut buf).unwrap();
    let data =
        vrft::log::ulog::read_bytes(&buf, Path::new("mem.ulg"), &ReadOptions::default()).unwrap();
    let g = resample::to_grid(&data.raw, None).unwrap();
    check("ulog", g.signals, &s);
}

#[test]
fn dataflash_gives_the_csv_gains() {
    let s = fixture();
    let mut buf = Vec::new();
    vrft::log::dataflash::write(&s, &BTreeMap::new(), &mut buf).unwrap();
    let data =
        vrft::log::dataflash::read_bytes(&buf, Path::new("mem.bin"), &Default::default()).unwrap();
    let g = resample::to_grid(&data.raw, None).unwrap();
    check("dataflash", g.signals, &s);
}

#[test]
fn tlog_gives_the_csv_gains() {
    let s = fixture();
    let dir = common::tmpdir("rt", "run");
    let p = dir.join("flight.tlog");
    let mut buf = Vec::new();
    vrft::log::tlog::write(&s, &mut buf).unwrap();
    std::fs::write(&p, &buf).unwrap();
    let data = vrft::log::tlog::read(&p, &ReadOptions::default()).unwrap();
    let g = resample::to_grid(&data.raw, None).unwrap();
    check("tlog", g.signals, &s);
}

#[test]
fn vrft_sim_writes_every_format_and_tune_reads_each_to_the_same_gains() {
    let dir = common::tmpdir("simfmt", "run");
    let bin = env!("CARGO_BIN_EXE_vrft");
    let mut reference: Option<Vec<f64>> = None;
    for ext in ["csv", "ulg", "bin", "tlog", "mcap"] {
        let f = dir.join(format!("flight.{ext}"));
        let st = std::process::Command::new(bin)
            .args([
                "sim",
                "--experiment",
                "prbs",
                "--duration",
                "6",
                "--force",
                "-q",
                "-o",
            ])
            .arg(&f)
            .status()
            .unwrap();
        assert!(st.success(), "sim {ext}");
        let f = f.to_str().unwrap();
        let out = common::vrft_ok(&["tune", f, "--controller", "px4", "--format", "json", "-q"]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let flat: Vec<f64> = ["outer_p", "inner_p", "inner_i", "inner_d"]
            .iter()
            .flat_map(|k| (0..4).map(move |i| (k, i)))
            .map(|(k, i)| v["gains"][*k][i / 2][i % 2].as_f64().unwrap())
            .collect();
        match &reference {
            None => reference = Some(flat),
            Some(r) => {
                for (a, b) in flat.iter().zip(r) {
                    let scale = r.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                    assert!((a - b).abs() < 1e-4 * scale.max(1e-3), "{ext}: {a} vs {b}");
                }
            }
        }
    }
}

#[test]
fn telemetry_too_slow_for_the_inner_loop_is_refused_with_the_reason() {
    // the fixture flight decimated to 25 Hz, as a telemetry link might stream it
    let s = fixture();
    let keep: Vec<usize> = (0..s.len()).step_by(10).collect();
    let mut slow = Signals::zeros(keep.len(), s.ts * 10.0, s.time_s[0]);
    for c in s.channels() {
        let src = s.get(c);
        *slow.get_mut(c) = keep.iter().map(|&k| src[k]).collect();
    }
    let dir = common::tmpdir("slow", "run");
    let p = dir.join("slow.tlog");
    let mut buf = Vec::new();
    vrft::log::tlog::write(&slow, &mut buf).unwrap();
    std::fs::write(&p, &buf).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vrft"))
        .arg("tune")
        .arg(&p)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{e}");
    assert!(e.contains("inner"), "{e}");
    assert!(e.contains("Hz"), "the refusal names the rates: {e}");
}

/// The fixture's first 2500 samples (10 s) with yaw channels that vary: the heading turns at
/// 0.8 rad/s from 3.0 rad, so it crosses +π into −π after 0.18 s and again later; the others are
/// sines of different frequencies, the excitation a square wave over the first 1.8 s.
fn yaw_flight() -> Signals {
    use vrft::signals::{wrap_pi, Channel};
    let full = fixture();
    let n = 2500;
    let mut s = Signals::zeros_with_yaw(n, full.ts, full.time_s[0]);
    s.time_s = full.time_s[..n].to_vec();
    for c in Channel::PAIR {
        *s.get_mut(c) = full.get(c)[..n].to_vec();
    }
    for k in 0..n {
        let t = k as f64 * s.ts;
        let heading = wrap_pi(3.0 + 0.8 * t + 0.05 * (7.0 * t).sin());
        s.get_mut(Channel::Yaw)[k] = heading;
        s.get_mut(Channel::YawSp)[k] = wrap_pi(heading + 0.1 * (1.3 * t).sin());
        s.get_mut(Channel::YawRate)[k] = 0.8 + 0.35 * (7.0 * t).cos();
        s.get_mut(Channel::YawRateSp)[k] = 0.8 + 0.2 * (2.1 * t).sin();
        // before the fixture's roll excitation starts at 2 s (DataFlash: one SystemID run at a
        // time)
        let exc = match k {
            0..450 if (k / 9) % 2 == 0 => 0.04,
            0..450 => -0.04,
            _ => 0.0,
        };
        s.get_mut(Channel::YawExc)[k] = exc;
        s.get_mut(Channel::YawCmd)[k] = 0.05 * (3.3 * t).sin() + exc;
    }
    s
}

/// Every yaw channel of `back` equals `s`'s to `tol` (relative above 1), headings compared on
/// the wrapped difference and checked inside (−π, π].
fn assert_yaw_equal(name: &str, back: &Signals, s: &Signals, tol: f64) {
    use vrft::signals::{angle_error, Channel};
    assert_eq!(back.len(), s.len(), "{name}: samples");
    assert!(back.has_yaw(), "{name}: yaw channels lost");
    for c in Channel::YAW {
        assert!(back.has(c), "{name}: {} lost", c.name());
        for (k, (a, b)) in back.get(c).iter().zip(s.get(c)).enumerate() {
            let d = if c.is_heading() {
                assert!(*a > -std::f64::consts::PI && *a <= std::f64::consts::PI);
                angle_error(*a, *b).abs()
            } else {
                (a - b).abs()
            };
            assert!(
                d <= tol * b.abs().max(1.0),
                "{name} {} [{k}]: {a} vs {b}",
                c.name()
            );
        }
    }
    let crossings = s
        .get(Channel::Yaw)
        .windows(2)
        .filter(|w| (w[1] - w[0]).abs() > 3.0)
        .count();
    assert!(crossings >= 1, "the heading crosses ±π");
}

/// The yaw channels through every format and back: float32 formats to 2e-6 (headings through
/// a float32 quaternion or float32 degrees), the CSV and JSON MCAP exactly or nearly.
#[test]
fn yaw_channels_round_trip_through_every_format() {
    let s = yaw_flight();
    let grid = |d: vrft::log::LogData| resample::to_grid(&d.raw, None).unwrap().signals;
    let opts = ReadOptions::default();
    let mut buf = Vec::new();
    csv::write(&s, &mut buf).unwrap();
    let back = csv::read(&buf[..], Path::new("mem.csv")).unwrap().signals;
    assert_eq!(back, s, "csv");

    let mut buf = Vec::new();
    vrft::log::ulog::write(&s, &BTreeMap::new(), &mut buf).unwrap();
    let d = vrft::log::ulog::read_bytes(&buf, Path::new("mem.ulg"), &opts).unwrap();
    assert_yaw_equal("ulog", &grid(d), &s, 2e-6);

    let mut cur = std::io::Cursor::new(Vec::new());
    vrft::log::mcap::write(&s, &mut cur).unwrap();
    let d = vrft::log::mcap::read_bytes(cur.get_ref(), Path::new("mem.mcap"), &opts).unwrap();
    assert_yaw_equal("mcap", &grid(d), &s, 2e-6);

    let mut cur = std::io::Cursor::new(Vec::new());
    vrft::log::mcap::write_json(&s, &mut cur, None).unwrap();
    let d = vrft::log::mcap::read_bytes(cur.get_ref(), Path::new("json.mcap"), &opts).unwrap();
    assert_yaw_equal("mcap json", &grid(d), &s, 1e-9);

    let mut buf = Vec::new();
    vrft::log::dataflash::write(&s, &BTreeMap::new(), &mut buf).unwrap();
    let d = vrft::log::dataflash::read_bytes(&buf, Path::new("mem.bin"), &opts).unwrap();
    assert_yaw_equal("dataflash", &grid(d), &s, 2e-6);

    let mut buf = Vec::new();
    vrft::log::tlog::write(&s, &mut buf).unwrap();
    let d = vrft::log::tlog::read_bytes(&buf, Path::new("mem.tlog"), &opts).unwrap();
    assert_yaw_equal("tlog", &grid(d), &s, 2e-6);
}

/// `vrft inspect` lists the yaw channels with their sources when the log has them, and not at
/// all when it does not.
#[test]
fn inspect_lists_the_yaw_channels_when_present() {
    use vrft::signals::Channel;
    let dir = common::tmpdir("inspect_yaw", "run");
    let s = yaw_flight();
    let ulg = dir.join("yaw.ulg");
    let mut buf = Vec::new();
    vrft::log::ulog::write(&s, &BTreeMap::new(), &mut buf).unwrap();
    std::fs::write(&ulg, &buf).unwrap();
    let bin = dir.join("yaw.bin");
    let mut buf = Vec::new();
    vrft::log::dataflash::write(&s, &BTreeMap::new(), &mut buf).unwrap();
    std::fs::write(&bin, &buf).unwrap();
    let mut plain = s.clone();
    for c in Channel::YAW {
        plain.get_mut(c).clear();
    }
    let csv_path = dir.join("plain.csv");
    let mut buf = Vec::new();
    csv::write(&plain, &mut buf).unwrap();
    std::fs::write(&csv_path, &buf).unwrap();
    let signals = |p: &Path| -> Vec<(String, Option<String>, u64)> {
        let out = common::vrft_ok(&["inspect", p.to_str().unwrap(), "--format", "json"]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["signals"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c["name"].as_str().unwrap().to_string(),
                    c["source"].as_str().map(String::from),
                    c["samples"].as_u64().unwrap(),
                )
            })
            .collect()
    };
    let find = |list: &[(String, Option<String>, u64)], name: &str| {
        list.iter().find(|c| c.0 == name).cloned()
    };
    let u = signals(&ulg);
    assert_eq!(
        find(&u, "yaw"),
        Some(("yaw".into(), Some("vehicle_attitude.q".into()), 2500))
    );
    assert_eq!(
        find(&u, "yaw_cmd").and_then(|c| c.1),
        Some("vehicle_torque_setpoint.xyz[2]".into())
    );
    assert_eq!(find(&u, "yaw_exc").map(|c| c.2), Some(2500));
    let b = signals(&bin);
    assert_eq!(find(&b, "yaw_rate").map(|c| c.2), Some(2500));
    assert!(find(&b, "yaw_sp")
        .and_then(|c| c.1)
        .is_some_and(|s| s.contains("DesYaw")));
    let c = signals(&csv_path);
    assert_eq!(c.len(), Channel::PAIR.len(), "{c:?}");
    assert!(c.iter().all(|x| !x.0.starts_with("yaw")));
}
