//! `vrft inspect` on every real log in `../shared/real-logs` (issues 4-7): the JSON shape of
//! issue 4 item 5, and per-message counts equal to what the Python reference parsers report in
//! `counts.json`; where they failed, a clear error (exit 1) or a warning, never a panic.

mod common;

use std::process::Command;

#[test]
fn inspect_counts_match_the_reference_parsers_on_every_real_log() {
    let Some(root) = common::real_logs() else {
        return;
    };
    let text = std::fs::read_to_string(root.join("counts.json"))
        .expect("counts.json, since ../shared/real-logs is present");
    let counts: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut checked = 0;
    for (file, want) in counts.as_object().unwrap() {
        let out = Command::new(env!("CARGO_BIN_EXE_vrft"))
            .arg("inspect")
            .arg(root.join(file))
            .args(["--format", "json"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{file}: {stderr}");
        if want.get("error").is_some() {
            // the reference parser failed: a clear error, or a result with a warning
            if out.status.success() {
                let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
                assert!(
                    !v["warnings"].as_array().unwrap().is_empty(),
                    "{file}: no warning"
                );
            } else {
                assert_eq!(out.status.code(), Some(1), "{file}");
                assert!(stderr.starts_with("error: "), "{file}: {stderr}");
            }
            continue;
        }
        assert!(out.status.success(), "{file}: {stderr}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        for k in [
            "format", "start_s", "end_s", "messages", "signals", "warnings",
        ] {
            assert!(v.get(k).is_some(), "{file}: key {k}");
        }
        let got: std::collections::BTreeMap<String, u64> = v["messages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| {
                (
                    m["name"].as_str().unwrap().to_string(),
                    m["count"].as_u64().unwrap(),
                )
            })
            .collect();
        for (name, n) in want["counts"].as_object().unwrap() {
            assert_eq!(got.get(name).copied(), n.as_u64(), "{file}: {name}");
        }
        checked += 1;
    }
    assert!(checked >= 20, "only {checked} logs checked");
}
