//! The terminal rules through the binary (issue 8, item 3): results on stdout, warnings on
//! stderr, `--quiet`, no escape codes and no progress line when stderr is not a terminal, colour
//! on a terminal unless `NO_COLOR`, exit codes 0 / 1 / 2, and a broken pipe exiting quietly
//! with 0.
//!
//! The pty cases run the binary under util-linux `script` (stdout and stderr on a pseudo
//! terminal); they skip with a message where `script` is not installed.

mod common;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_vrft");

fn vrft(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .env_remove("NO_COLOR")
        .output()
        .expect("run vrft")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn tmpdir(name: &str) -> common::Scratch {
    common::tmpdir("term", name)
}

/// The id_prbs fixture with one extra column, which gives a warning when read.
fn csv_with_a_warning(d: &Path) -> PathBuf {
    let src = std::fs::read_to_string("fixtures/id_prbs.csv").unwrap();
    let mut out = String::new();
    for (k, line) in src.lines().enumerate() {
        out.push_str(line);
        out.push_str(if k == 0 { ",extra\n" } else { ",0\n" });
    }
    let p = d.join("flight.csv");
    std::fs::write(&p, out).unwrap();
    p
}

#[test]
fn piped_stderr_has_warnings_without_escape_codes_or_progress() {
    let d = tmpdir("pipe");
    let f = csv_with_a_warning(&d);
    let o = vrft(&["tune", f.to_str().unwrap(), "--format", "json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("warning: `"), "{err}");
    assert!(
        err.contains("columns not in the canonical set are ignored: extra"),
        "{err}"
    );
    assert!(!err.contains('\x1b'), "escape code on a pipe: {err:?}");
    assert!(!err.contains('\r'), "progress line on a pipe: {err:?}");
    assert!(!err.contains("MB"), "progress line on a pipe: {err:?}");
    // stdout holds the result only
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["mode"], "mimo");

    // --quiet: no warnings, the same result
    let q = vrft(&["--quiet", "tune", f.to_str().unwrap(), "--format", "json"]);
    assert!(q.status.success());
    assert!(q.stderr.is_empty(), "{}", text(&q.stderr));
    assert_eq!(q.stdout, o.stdout);
    // the flag is global: after the subcommand as well
    let q = vrft(&["tune", f.to_str().unwrap(), "--format", "json", "-q"]);
    assert!(q.stderr.is_empty(), "{}", text(&q.stderr));
}

#[test]
fn errors_survive_quiet_and_exit_codes_are_0_1_2() {
    let o = vrft(&["--quiet", "tune", "/nonexistent/flight.csv"]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(err.starts_with("error: "), "{err}");
    assert!(!err.contains('\x1b'), "{err:?}");
    assert_eq!(vrft(&["tune"]).status.code(), Some(2)); // missing FILE: usage
    assert_eq!(vrft(&["frobnicate"]).status.code(), Some(2));
    let h = vrft(&["--help"]);
    assert_eq!(h.status.code(), Some(0));
    assert!(
        text(&h.stdout).contains("Exit codes: 0 success, 1 error"),
        "{}",
        text(&h.stdout)
    );
    assert_eq!(vrft(&["--version"]).status.code(), Some(0));
}

#[test]
fn a_pipe_closed_early_exits_quietly_with_0() {
    // `vrft sim --experiment prbs -o -` writes ~2 MB of CSV; the reader takes 100 bytes and
    // closes its end, as `| head -c 100` does
    let mut child = Command::new(BIN)
        .args(["sim", "--experiment", "prbs", "-o", "-", "--quiet"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn vrft");
    let mut stdout = child.stdout.take().unwrap();
    let mut first = [0u8; 100];
    stdout.read_exact(&mut first).unwrap();
    assert!(first.starts_with(b"time_s,roll,pitch"));
    drop(stdout);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(
        out.stderr.is_empty(),
        "a broken pipe printed: {}",
        text(&out.stderr)
    );

    // and through a real shell pipeline: with pipefail the pipeline fails if vrft does
    let sh = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "set -o pipefail; '{BIN}' sim --experiment prbs -o - | head -c 10 >/dev/null"
        ))
        .output()
        .expect("run bash");
    assert!(sh.status.success(), "{}", text(&sh.stderr));
    assert!(!text(&sh.stderr).contains("error"), "{}", text(&sh.stderr));
}

/// Runs `vrft ARGS` under `script` (a pty on stdin, stdout and stderr), returning what the
/// terminal showed, or None when `script` is missing.
fn on_a_pty(args: &str, no_color: Option<&str>) -> Option<String> {
    let probe = Command::new("script").arg("--version").output();
    if !probe.is_ok_and(|o| o.status.success()) {
        eprintln!("skipped: util-linux `script` is not installed");
        return None;
    }
    let mut c = Command::new("script");
    c.args(["-qec", &format!("'{BIN}' {args}"), "/dev/null"])
        .env_remove("NO_COLOR")
        .stdin(Stdio::null());
    if let Some(v) = no_color {
        c.env("NO_COLOR", v);
    }
    let o = c.output().expect("run script");
    Some(text(&o.stdout))
}

#[test]
fn colour_on_a_terminal_unless_no_color() {
    let d = tmpdir("pty");
    let f = csv_with_a_warning(&d);
    let args = format!("tune '{}' --format json", f.display());
    let Some(coloured) = on_a_pty(&args, None) else {
        return;
    };
    assert!(
        coloured.contains("\x1b[33mwarning:\x1b[0m"),
        "no yellow warning on a terminal: {coloured:?}"
    );
    let plain = on_a_pty(&args, Some("1")).unwrap();
    assert!(plain.contains("warning: `"), "{plain:?}");
    assert!(
        !plain.contains("\x1b[33m"),
        "NO_COLOR=1 still coloured: {plain:?}"
    );
    // an empty NO_COLOR counts as unset (no-color.org)
    let empty = on_a_pty(&args, Some("")).unwrap();
    assert!(empty.contains("\x1b[33mwarning:"), "{empty:?}");
    // errors are red
    let e = on_a_pty("tune /nonexistent.csv", None).unwrap();
    assert!(e.contains("\x1b[31merror:\x1b[0m"), "{e:?}");
}
