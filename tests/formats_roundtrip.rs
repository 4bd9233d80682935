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
        let out = std::process::Command::new(bin)
            .arg("tune")
            .arg(&f)
            .args(["--controller", "px4", "--format", "json", "-q"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "tune {ext}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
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
