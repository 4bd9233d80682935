//! Hostile input end to end: one damaged time stamp in a real-format log cannot make the grid
//! long (it is dropped and reported; `tune` still gives the gains of the undamaged flight).

use std::path::Path;
use std::process::{Command, Output};

fn vrft(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vrft"))
        .args(args)
        .output()
        .expect("run vrft")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Offsets of the timestamps of the ULog data messages ('D': u16 msg_id, then the u64
/// timestamp) of `bytes`, walking the ULog framing (16-byte header, then u16 size, u8 type).
fn ulog_data_stamps(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut at = 16;
    while at + 3 <= bytes.len() {
        let size = u16::from_le_bytes([bytes[at], bytes[at + 1]]) as usize;
        if bytes[at + 2] == b'D' {
            out.push(at + 3 + 2);
        }
        at += 3 + size;
    }
    out
}

/// Every number under `gains` of a `vrft tune --format json` output, in order.
fn gains(json: &[u8]) -> Vec<f64> {
    fn walk(v: &serde_json::Value, out: &mut Vec<f64>) {
        match v {
            serde_json::Value::Number(n) => out.extend(n.as_f64()),
            serde_json::Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            serde_json::Value::Object(m) => m.values().for_each(|x| walk(x, out)),
            _ => {}
        }
    }
    let v: serde_json::Value = serde_json::from_slice(json).unwrap();
    let mut out = Vec::new();
    walk(&v["gains"], &mut out);
    out
}

#[test]
fn a_u64_max_or_far_stamp_in_a_ulog_is_dropped_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let clean = dir.path().join("clean.ulg");
    let c = |p: &Path| p.to_str().unwrap().to_string();
    let o = vrft(&[
        "sim",
        "--experiment",
        "prbs",
        "--duration",
        "10",
        "-q",
        "-o",
        &c(&clean),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&clean).unwrap();
    let stamps = ulog_data_stamps(&bytes);
    assert!(stamps.len() > 40_000, "{} data messages", stamps.len());
    let tune = |p: &Path| vrft(&["tune", &c(p), "--format", "json"]);
    let want = tune(&clean);
    assert!(want.status.success(), "{}", stderr(&want));
    let far =
        1e11_f64 as u64 + u64::from_le_bytes(bytes[stamps[20_000]..][..8].try_into().unwrap());
    let max = (0..6).map(|j| ("max", stamps[20_000 + j], u64::MAX));
    for (name, at, stamp) in max.chain([
        ("last", *stamps.last().unwrap(), far), // +1e5 s
        ("flipped", stamps[30_000], 1 << 40),
    ]) {
        let mut bad = bytes.clone();
        bad[at..at + 8].copy_from_slice(&stamp.to_le_bytes());
        let p = dir.path().join(format!("{name}.ulg"));
        std::fs::write(&p, &bad).unwrap();
        let got = tune(&p);
        assert_eq!(got.status.code(), Some(0), "{name}: {}", stderr(&got));
        assert!(
            stderr(&got).contains("time stamp(s) dropped"),
            "{name}: {}",
            stderr(&got)
        );
        // one sample of one stream is gone: the gains barely move
        let (g, w) = (gains(&got.stdout), gains(&want.stdout));
        assert!(
            w.len() >= 12 && g.len() == w.len(),
            "{name}: {g:?} vs {w:?}"
        );
        let scale = w.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        for (a, b) in g.iter().zip(&w) {
            assert!((a - b).abs() <= 1e-3 * scale, "{name}: {g:?} vs {w:?}");
        }
        let i = vrft(&["inspect", &c(&p)]);
        assert!(
            stderr(&i).contains("dropped"),
            "{name}: inspect: {}",
            stderr(&i)
        );
    }
}
