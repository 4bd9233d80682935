//! Real flights (METHOD §15 and the one-rule-for-every-command contract): every public log in
//! `../shared/real-logs` through `inspect`, `windows`, `tune --siso/--mimo`, `eval` and `report`
//! with a decided exit code and no gains from unarmed, non-multirotor or one-axis data; the
//! exact `inspect` spans and rates; and `windows`' pins reproducing the tune.
//!
//! Where `../shared/real-logs` is absent the real-log tests skip and say so; where it is present
//! a missing file is a failure.

mod common;

use common::{stderr, vrft};
use std::path::{Path, PathBuf};
use std::process::Output;

use vrft::signals::{csv, Channel};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vrft-real-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn real_root() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/real-logs");
    if root.is_dir() {
        Some(root)
    } else {
        eprintln!(
            "skipped: {} is absent (a user's clone has no ../shared)",
            root.display()
        );
        None
    }
}

/// A named real log; a missing one fails the test.
fn real(root: &Path, rel: &str) -> String {
    let p = root.join(rel);
    assert!(p.is_file(), "{} is missing from the real logs", p.display());
    p.to_str().unwrap().to_string()
}

fn all_real(root: &Path) -> Vec<String> {
    let mut files: Vec<String> = std::fs::read_dir(root)
        .unwrap()
        .flatten()
        .filter(|d| d.path().is_dir())
        .flat_map(|d| std::fs::read_dir(d.path()).into_iter().flatten().flatten())
        .map(|e| e.path())
        .filter(|p| {
            let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
            ["ulg", "bin", "tlog", "mcap"].contains(&ext.to_ascii_lowercase().as_str())
        })
        .map(|p| p.to_str().unwrap().to_string())
        .collect();
    files.sort();
    files
}

/// Exit 0, or exit 1 with one `error:` line first and no panic.
fn decided(o: &Output, what: &str) -> bool {
    let e = stderr(o);
    assert!(!e.contains("panicked"), "{what}: panic: {e}");
    match o.status.code() {
        Some(0) => true,
        Some(1) => {
            assert!(
                e.starts_with("error: ") || e.contains("\nerror: "),
                "{what}: {e}"
            );
            false
        }
        c => panic!("{what}: exit {c:?}: {e}"),
    }
}

/// The logs that must give no gains, and why (a phrase of the error).
const NO_GAINS: [(&str, &str); 5] = [
    ("pyulog/sample.ulg", "never armed"),
    ("pyulog/sample_log_small.ulg", "no excitation found"),
    ("px4-ulog-rs/esc_status_log.ulg", "only pitch was excited"),
    ("pymavlink/test.BIN", "written by a plane"),
    ("rust-mavlink/log.tlog", "written by a sub"),
];

#[test]
fn every_real_log_gets_a_decided_exit_and_no_gains_from_unflown_or_one_axis_data() {
    let Some(root) = real_root() else { return };
    for (rel, _) in NO_GAINS {
        real(&root, rel);
    }
    // every log counts.json lists is present (the folder is, so a missing one is a failure)
    let counts: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("counts.json")).unwrap()).unwrap();
    let listed: Vec<&String> = counts.as_object().unwrap().keys().collect();
    assert!(listed.len() >= 25, "{} logs in counts.json", listed.len());
    for rel in &listed {
        real(&root, rel);
    }
    let d = tmpdir("sweep");
    let files = all_real(&root);
    // and the sweep runs every one of them (the folder listed, not a hard-coded subset)
    for rel in &listed {
        let p = root.join(rel);
        assert!(
            files.iter().any(|f| Path::new(f) == p),
            "{rel} is listed in counts.json but not swept"
        );
    }
    assert!(files.len() >= 25, "{} real logs", files.len());
    for f in &files {
        let out = d.join("gains.params");
        let html = d.join("r.html");
        let o = vrft(&["inspect", f, "-q"]);
        decided(&o, &format!("inspect {f}"));
        for args in [
            vec!["windows", f.as_str(), "-q"],
            vec!["eval", f.as_str(), "-q"],
            vec![
                "report",
                f.as_str(),
                "-o",
                html.to_str().unwrap(),
                "--force",
                "-q",
            ],
        ] {
            let o = vrft(&args);
            decided(&o, &args.join(" "));
        }
        for mode in ["--siso", "--mimo"] {
            let _ = std::fs::remove_file(&out);
            let o = vrft(&[
                "tune",
                f,
                mode,
                "--params",
                "px4",
                "-o",
                out.to_str().unwrap(),
                "-q",
            ]);
            let ok = decided(&o, &format!("tune {f} {mode}"));
            if let Some((_, why)) = NO_GAINS.iter().find(|(r, _)| f.ends_with(r)) {
                assert!(!ok, "tune {f} {mode} gave gains");
                assert!(stderr(&o).contains(why), "tune {f} {mode}: {}", stderr(&o));
            }
            if !ok {
                assert!(
                    !out.exists(),
                    "tune {f} {mode} failed but wrote {}",
                    out.display()
                );
            }
        }
    }
}

fn inspect_json(f: &str) -> serde_json::Value {
    let o = vrft(&["inspect", f, "--format", "json", "-q"]);
    assert_eq!(o.status.code(), Some(0), "inspect {f}: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn inspect_spans_come_from_the_data_and_each_stream_has_one_rate() {
    let Some(root) = real_root() else { return };
    // (log, first, last) of the data, seconds (the reference parsers' stream spans)
    let spans = [
        ("pyulog/sample.ulg", 112.47, 181.50),
        (
            "pyulog/sample_px4_events.ulg",
            1_710_773_350.0,
            1_710_773_381.5,
        ),
        ("rust-mavlink/log.tlog", 77_304.89, 77_316.39),
        ("pymavlink/test.BIN", 81.7, 82.8),
    ];
    for (rel, a, b) in spans {
        let v = inspect_json(&real(&root, rel));
        let (t0, t1) = (v["start_s"].as_f64().unwrap(), v["end_s"].as_f64().unwrap());
        assert!(
            t0 >= a && t1 <= b && t1 - t0 > 0.5 * (b - a),
            "{rel}: {t0} – {t1}"
        );
    }
    let v = inspect_json(&real(&root, "pyulog/sample_px4_events.ulg"));
    assert!(v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w["message"].as_str().unwrap().contains("stamped 0")));
    for f in all_real(&root) {
        let o = vrft(&["inspect", &f, "--format", "json", "-q"]);
        if o.status.code() != Some(0) {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let signals = v["signals"].as_array().unwrap();
        for m in v["messages"].as_array().unwrap() {
            if let Some(r) = m["rate_hz"].as_f64() {
                assert!(r < 1e5, "{f}: {m}");
            }
            if m["rate_rule"] == "median" {
                // the rate of a stream that feeds a channel is that channel's, tune's rule
                let name = m["name"].as_str().unwrap();
                let ch = signals
                    .iter()
                    .find(|c| c["source"].as_str().and_then(|s| s.split('.').next()) == Some(name))
                    .unwrap();
                assert_eq!(ch["rate_hz"], m["rate_hz"], "{f}: {name}");
            }
        }
        // the warnings use tune's rule (20 samples per radian), never another threshold
        for w in v["warnings"].as_array().unwrap() {
            assert!(
                !w["message"].as_str().unwrap().contains("about 100 Hz"),
                "{f}: {w}"
            );
        }
    }
}

#[test]
fn inspect_shows_flight_state_vehicle_and_real_sources() {
    let Some(root) = real_root() else { return };
    let v = inspect_json(&real(&root, "pyulog/sample.ulg"));
    assert_eq!(v["flight"]["armed"], serde_json::json!([]));
    assert_eq!(v["flight"]["vehicle"], "multicopter");
    let src = |v: &serde_json::Value, c: &str| {
        v["signals"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["name"] == c)
            .unwrap()["source"]
            .as_str()
            .unwrap()
            .to_string()
    };
    // the 2016 log has no vehicle_angular_velocity: the fallback is named, not the usual topic
    assert_eq!(src(&v, "roll_rate"), "vehicle_attitude.rollspeed");
    assert_eq!(src(&v, "roll_cmd"), "actuator_controls_0.control[0]");
    let v = inspect_json(&real(&root, "pyulog/sample_log_small.ulg"));
    assert_eq!(v["flight"]["vehicle"], "vtol");
    let flying = v["flight"]["flying"].as_array().unwrap();
    assert!(!flying.is_empty());
    let v = inspect_json(&real(&root, "pyulog/sample_px4_events.ulg"));
    let f = &v["flight"]["flying"][0];
    // armed 1710773365.3, airborne 1710773367.1 – 1710773378.5 (vehicle_land_detected)
    assert!(
        (f["start_s"].as_f64().unwrap() - 1_710_773_367.09).abs() < 0.01,
        "{f}"
    );
    assert!(
        (f["end_s"].as_f64().unwrap() - 1_710_773_378.48).abs() < 0.01,
        "{f}"
    );
    // --format takes only what inspect renders
    let o = vrft(&[
        "inspect",
        &real(&root, "pyulog/sample.ulg"),
        "--format",
        "toml",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn eval_refuses_doublets_on_streams_tune_refuses() {
    let Some(root) = real_root() else { return };
    for rel in [
        "px4-ulog-rs/esc_status_log.ulg",
        "pyulog/sample_px4_events.ulg",
    ] {
        let o = vrft(&["eval", &real(&root, rel), "-q"]);
        assert_eq!(o.status.code(), Some(1), "{rel}");
        assert!(
            stderr(&o).contains("32 Hz or more"),
            "{rel}: {}",
            stderr(&o)
        );
    }
}

/// The `--window` arguments `vrft windows` prints for what tune uses.
fn tune_pins(f: &str) -> Option<Vec<String>> {
    let o = vrft(&["windows", f, "--format", "json", "-q"]);
    if o.status.code() != Some(0) {
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let pins: Vec<String> = v["windows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["used_by"] == "tune")
        .map(|w| {
            w["pin"]
                .as_str()
                .unwrap()
                .trim_start_matches("--window ")
                .to_string()
        })
        .collect();
    (!pins.is_empty()).then_some(pins)
}

/// `vrft tune` with and without the pins: the same exit, and the same gains and instrument.
fn pins_reproduce(f: &str, pins: &[String]) -> usize {
    let mut agreed = 0;
    for mode in ["--siso", "--mimo"] {
        let plain = vrft(&["tune", f, mode, "--format", "json", "-q"]);
        let mut args = vec!["tune", f, mode, "--format", "json", "-q"];
        for p in pins {
            args.extend(["--window", p.as_str()]);
        }
        let pinned = vrft(&args);
        assert_eq!(
            plain.status.code(),
            pinned.status.code(),
            "{f} {mode}: {}",
            stderr(&pinned)
        );
        if plain.status.code() == Some(0) {
            let a: serde_json::Value = serde_json::from_slice(&plain.stdout).unwrap();
            let b: serde_json::Value = serde_json::from_slice(&pinned.stdout).unwrap();
            assert_eq!(a["gains"], b["gains"], "{f} {mode}");
            assert_eq!(a["instrument"], b["instrument"], "{f} {mode}");
            agreed += 1;
        }
    }
    agreed
}

#[test]
fn the_pins_windows_prints_reproduce_the_tune_on_every_real_log() {
    let Some(root) = real_root() else { return };
    let mut pinned = 0;
    for f in all_real(&root) {
        if let Some(pins) = tune_pins(&f) {
            pins_reproduce(&f, &pins);
            pinned += 1;
        }
    }
    eprintln!("{pinned} real logs with pins");
    assert!(pinned >= 1);
}

#[test]
fn the_pins_reproduce_a_broadband_tune_exactly() {
    // a simulated PRBS flight with its excitation signal erased: tune falls back to the
    // broadband spans, with the set-point or input instrument; the pins must give the same
    let d = tmpdir("pins");
    let f = d.join("prbs.csv");
    let prbs = ["--experiment", "prbs", "--seed", "4", "--duration", "12"];
    common::sim(&f, &[&prbs[..], &["--force", "-q"]].concat());
    let mut rec = csv::read_path(&f).unwrap().signals;
    for c in [Channel::RollExc, Channel::PitchExc] {
        rec.get_mut(c).iter_mut().for_each(|v| *v = 0.0);
    }
    let mut buf = Vec::new();
    csv::write(&rec, &mut buf).unwrap();
    std::fs::write(&f, buf).unwrap();
    let p = f.to_str().unwrap();
    let pins = tune_pins(p).expect("broadband spans on a PRBS flight");
    assert!(
        pins_reproduce(p, &pins) >= 1,
        "no tune succeeded to compare"
    );
}

/// Each line of stderr appears once.
fn no_line_repeated(e: &str, what: &str) {
    let mut seen = std::collections::HashSet::new();
    for l in e.lines() {
        assert!(seen.insert(l), "{what}: the line `{l}` is repeated:\n{e}");
    }
}

#[test]
fn quiet_by_default_and_verbose_lists_the_informational_lines() {
    let Some(root) = real_root() else { return };
    let f = real(&root, "pyulog/sample.ulg");
    // the lines that do not bear on the result: 4 changes of COM_AUTOS_PAR (not a controller
    // parameter) and 4 logged "no barometer" errors
    let irrelevant = ["COM_AUTOS_PAR", "no barometer"];
    for cmd in ["inspect", "windows", "tune", "eval"] {
        let quiet = vrft(&[cmd, &f]);
        let e = stderr(&quiet);
        for word in irrelevant {
            assert!(!e.contains(word), "{cmd}: default shows `{word}`:\n{e}");
        }
        no_line_repeated(&e, cmd);
        let loud = vrft(&[cmd, &f, "--verbose"]);
        let v = stderr(&loud);
        assert_eq!(quiet.status.code(), loud.status.code(), "{cmd}");
        no_line_repeated(&v, &format!("{cmd} --verbose"));
        if cmd == "inspect" {
            // inspect reads the whole log and prints its warnings: the hidden ones are counted
            assert!(
                e.contains("8 informational warnings not shown (parameter changes, logged messages); --verbose lists them"),
                "{e}"
            );
            assert_eq!(
                v.matches("parameter COM_AUTOS_PAR changed").count(),
                4,
                "{v}"
            );
            assert_eq!(v.matches("no barometer").count(), 4, "{v}");
            // what bears on the result is shown either way: the fallback sources
            for x in [&e, &v] {
                assert!(x.contains("no vehicle_angular_velocity"), "{x}");
            }
            // the JSON document keeps every warning
            let j = inspect_json(&f);
            let codes: Vec<&str> = j["warnings"]
                .as_array()
                .unwrap()
                .iter()
                .map(|w| w["code"].as_str().unwrap())
                .collect();
            assert_eq!(
                codes.iter().filter(|c| **c == "log.param_changed").count(),
                4
            );
            assert_eq!(
                codes.iter().filter(|c| **c == "log.logged_message").count(),
                4
            );
        }
    }
    let o = vrft(&["inspect", &f, "-q", "-v"]);
    assert_eq!(o.status.code(), Some(2), "--quiet and --verbose together");
}

/// The simulator's identification flight with the excitation columns zeroed: no excitation
/// logged, so the instrument is the plant input.
fn flight_without_excitation(d: &Path) -> String {
    let sim = d.join("prbs.csv");
    let o = vrft(&[
        "sim",
        "--experiment",
        "prbs",
        "-o",
        sim.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(&sim).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let exc: Vec<usize> = header
        .split(',')
        .enumerate()
        .filter(|(_, c)| c.ends_with("_exc"))
        .map(|(i, _)| i)
        .collect();
    assert_eq!(exc.len(), 3, "roll_exc, pitch_exc, yaw_exc: {header}");
    let mut out = format!("{header}\n");
    for l in lines {
        let row: Vec<&str> = l
            .split(',')
            .enumerate()
            .map(|(i, v)| if exc.contains(&i) { "0" } else { v })
            .collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    let p = d.join("noexc.csv");
    std::fs::write(&p, out).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn report_and_tune_say_the_instrument_once() {
    let d = tmpdir("once");
    let f = flight_without_excitation(&d);
    let html = d.join("r.html");
    let o = vrft(&["report", &f, "-o", html.to_str().unwrap(), "--force"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{e}");
    let about = |e: &str| e.lines().filter(|l| l.contains("instrument")).count();
    assert_eq!(about(&e), 1, "{e}");
    assert!(
        e.contains("the instrument is built from the plant input"),
        "{e}"
    );
    no_line_repeated(&e, "report");
    let o = vrft(&["tune", &f]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{e}");
    assert_eq!(about(&e), 1, "{e}");
    // the JSON document keeps both warnings (the schema is stable)
    let o = vrft(&["tune", &f, "--format", "json", "-q"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let codes: Vec<String> = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["code"].as_str().unwrap().to_string())
        .collect();
    for c in ["window.instrument_from_input", "tune.input_instrument"] {
        assert!(codes.iter().any(|x| x == c), "{codes:?}");
    }
}

#[test]
fn wording_of_windows_eval_and_a_reversed_window() {
    let d = tmpdir("wording");
    // a doublet flight: no identification window, and `windows` says so in words
    let dbl = d.join("dbl.csv");
    let o = vrft(&[
        "sim",
        "--experiment",
        "doublet",
        "-o",
        dbl.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = vrft(&["windows", dbl.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    let first = out.lines().next().unwrap();
    assert!(first.ends_with("; tune finds no window to use"), "{first}");
    assert!(!out.contains("the none windows"), "{out}");
    // END before START is a window message, not a syntax error
    let f = flight_without_excitation(&d);
    let o = vrft(&["tune", &f, "--window", "pitch:40:35"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("--window `pitch:40:35` ends (35 s) before it starts (40 s): give START before END (`pitch:35:40`)"),
        "{e}"
    );
    assert!(!e.contains("is not [roll:|pitch:]START:END"), "{e}");
    // eval's refusal counts the refused spans in words, and says "first" only of several
    use vrft::vrft::eval::EvalError;
    let none = EvalError::NoneUsable {
        count: 0,
        first: "the set-points move, but by no step larger than the threshold".into(),
    }
    .to_string();
    assert!(
        none.contains("set-points (the set-points move, but by no step"),
        "{none}"
    );
    assert!(
        !none.contains("first") && !none.contains("span(s)"),
        "{none}"
    );
    let one = EvalError::NoneUsable {
        count: 1,
        first: "too short".into(),
    }
    .to_string();
    assert!(one.contains("(1 span refused: too short)"), "{one}");
    let three = EvalError::NoneUsable {
        count: 3,
        first: "too short".into(),
    }
    .to_string();
    assert!(
        three.contains("(3 spans refused; the first: too short)"),
        "{three}"
    );
}
