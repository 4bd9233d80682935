//! `vrft batch` over a directory of simulated flights in every format vrft writes plus a corrupt
//! log: one line each in input order, the tuned lines equal to `vrft tune --format json`, the
//! corrupt log's line carrying the reader's message, exit 0, and exit 1 with `--strict`.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn vrft(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vrft"))
        .args(args)
        .output()
        .expect("run vrft")
}

fn fleet_dir(name: &str) -> common::Scratch {
    let d = common::tmpdir("batch", name);
    for (i, ext) in ["csv", "ulg", "bin", "tlog", "mcap"].iter().enumerate() {
        let f = d.join(format!("flight{i}.{ext}"));
        let seed = (i + 1).to_string();
        let o = vrft(&[
            "sim",
            "--experiment",
            "prbs",
            "--duration",
            "8",
            "--seed",
            &seed,
            "-q",
            "-o",
            f.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "sim {ext}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    // a ULog whose header is cut short, and a file that is not a log at all (ignored: no extension)
    std::fs::write(d.join("flight9.ulg"), b"ULog\x01\x12\x35\x01junk").unwrap();
    std::fs::write(d.join("notes.txt"), b"not a log").unwrap();
    d
}

fn lines(o: &Output) -> Vec<Value> {
    String::from_utf8(o.stdout.clone())
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect()
}

fn tune_json(f: &Path) -> Value {
    // these flights pass the safety gate, so batch and tune write the same document
    let o = vrft(&["tune", f.to_str().unwrap(), "--format", "json", "-q"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_directory_gives_one_line_per_log_and_a_bad_log_does_not_stop_it() {
    let d = fleet_dir("dir");
    let o = vrft(&["batch", d.to_str().unwrap(), "-j", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got = lines(&o);
    let names: Vec<&str> = got.iter().map(|l| l["file"].as_str().unwrap()).collect();
    let want: Vec<String> = [
        "flight0.csv",
        "flight1.ulg",
        "flight2.bin",
        "flight3.tlog",
        "flight4.mcap",
        "flight9.ulg",
    ]
    .iter()
    .map(|n| d.join(n).display().to_string())
    .collect();
    assert_eq!(names, want);
    let mut ok = 0;
    for l in &got[..5] {
        let f = PathBuf::from(l["file"].as_str().unwrap());
        if l["status"] == "error" {
            // refused by the safety gate, as `vrft tune` refuses it (the ArduPilot-form flight
            // of a .bin saturates on every candidate)
            assert_eq!(l["stage"], "gate", "{l}");
            let t = vrft(&["tune", f.to_str().unwrap(), "--format", "json", "-q"]);
            assert_eq!(t.status.code(), Some(1), "tune must refuse {}", f.display());
            continue;
        }
        ok += 1;
        assert_eq!(l["status"], "ok", "{l}");
        assert_eq!(l["exit"], 0);
        assert_eq!(l["tune"], tune_json(&f), "{}", f.display());
        // the identified plant of the simulated vehicle (METHOD §11): its motor lag near the
        // simulator's 20 ms motor time constant on both axes
        let lag = &l["plant"]["motor_lag_s"];
        for axis in 0..2 {
            let s = lag[axis].as_f64().unwrap_or_else(|| panic!("{l}"));
            assert!(
                (0.015..0.025).contains(&s),
                "motor lag {s} s: {}",
                l["plant"]
            );
        }
    }
    assert!(ok >= 4, "only {ok} of the 5 good flights tuned");
    let bad = &got[5];
    assert_eq!(bad["status"], "error");
    assert_eq!(bad["exit"], 1);
    assert_eq!(bad["stage"], "read");
    let msg = bad["error"].as_str().unwrap();
    assert!(
        msg.contains("flight9.ulg") && msg.contains("at byte 12"),
        "{msg}"
    );
    let err = String::from_utf8_lossy(&o.stderr);
    let summary = format!("6 logs, {ok} tuned, {} failed", 6 - ok);
    assert!(err.contains(&summary), "{err}");
    assert!(err.contains("[6/6]"), "{err}");
}

#[test]
fn strict_exits_1_on_any_failure_after_writing_every_line() {
    let d = fleet_dir("strict");
    let pattern = d.join("flight*.ulg");
    let out = d.join("out.jsonl");
    let o = vrft(&[
        "batch",
        pattern.to_str().unwrap(),
        "--strict",
        "-q",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("1 of 2 logs failed (--strict)"));
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), 2);
    // the file is never overwritten without --force
    let o = vrft(&[
        "batch",
        pattern.to_str().unwrap(),
        "-q",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("pass --force"));
    // a clean set exits 0 with --strict
    let o = vrft(&[
        "batch",
        d.join("flight1.ulg").to_str().unwrap(),
        "--strict",
        "-q",
    ]);
    assert!(o.status.success());
    assert_eq!(lines(&o).len(), 1);
}

#[test]
fn an_input_that_names_no_log_is_an_error() {
    let d = common::tmpdir("batch", "empty");
    let o = vrft(&["batch", d.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("names no log"));
}
