//! `-o` end to end: checked before any work, never the input (even with --force), devices and
//! FIFOs written through and never replaced, symbolic links followed, dangling ones refused, and
//! no temporary file left behind by an error or by SIGTERM/SIGINT in the middle of a write.

mod common;

use common::{stderr, vrft};
use std::os::unix::fs::FileTypeExt;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The committed identification flight, copied into `dir`.
fn flight(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("flight.csv");
    std::fs::copy("fixtures/id_prbs.csv", &p).unwrap();
    p
}

#[test]
fn the_input_is_never_overwritten_even_with_force() {
    let dir = tempfile::tempdir().unwrap();
    let log = flight(dir.path());
    let before = std::fs::read(&log).unwrap();
    let link = dir.path().join("link.csv");
    std::os::unix::fs::symlink(&log, &link).unwrap();
    for args in [
        vec!["tune", s(&log), "-o", s(&log), "--force"],
        vec!["tune", s(&log), "-o", s(&link), "--force"],
        vec!["windows", s(&log), "-o", s(&log), "--force"],
        vec!["eval", s(&log), "-o", s(&link), "--force"],
        vec![
            "report",
            s(&log),
            "-o",
            s(&log),
            "--force",
            "--format",
            "html",
        ],
    ] {
        let o = vrft(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("never writes over its input"),
            "{}",
            stderr(&o)
        );
    }
    assert_eq!(std::fs::read(&log).unwrap(), before);
}

#[test]
fn output_is_checked_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    // the log does not exist: the refusal names the output, so it came first
    let missing = dir.path().join("missing.csv");
    let o = vrft(&["tune", s(&missing), "-o", s(dir.path())]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("is a directory"), "{}", stderr(&o));
    let o = vrft(&[
        "windows",
        s(&missing),
        "-o",
        s(&dir.path().join("no/x.json")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("does not exist; create it first"),
        "{}",
        stderr(&o)
    );
    let dangling = dir.path().join("dangling.txt");
    std::os::unix::fs::symlink(dir.path().join("gone.txt"), &dangling).unwrap();
    let o = vrft(&["eval", s(&missing), "-o", s(&dangling), "--force"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("dangling"), "{}", stderr(&o));
    assert!(!dir.path().join("gone.txt").exists());
}

#[test]
fn devices_and_fifos_are_written_through_not_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let log = flight(dir.path());
    // /dev/full: the write fails (no space), the device node stays a device
    let o = vrft(&["tune", s(&log), "-o", "/dev/full", "--force", "-q"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(std::fs::metadata("/dev/full")
        .unwrap()
        .file_type()
        .is_char_device());
    let o = vrft(&["tune", s(&log), "-o", "/dev/null", "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = vrft(&[
        "tune",
        s(&log),
        "-o",
        "/dev/stdout",
        "-q",
        "--format",
        "json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("\"gains\""));
    // a FIFO: read on the other side, still a FIFO afterwards
    let fifo = dir.path().join("pipe.json");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).unwrap())
    };
    let o = vrft(&["tune", s(&log), "-o", s(&fifo), "--format", "json", "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let got = reader.join().unwrap();
    assert!(String::from_utf8_lossy(&got).contains("\"gains\""));
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
}

#[test]
fn a_symlink_is_followed_and_its_target_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let log = flight(dir.path());
    let real = dir.path().join("gains.json");
    std::fs::write(&real, "old").unwrap();
    let link = dir.path().join("latest.json");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let o = vrft(&["tune", s(&log), "-o", s(&link), "--format", "json", "-q"]);
    assert_eq!(o.status.code(), Some(1), "no --force: {}", stderr(&o));
    assert_eq!(std::fs::read(&real).unwrap(), b"old");
    let o = vrft(&[
        "tune",
        s(&log),
        "-o",
        s(&link),
        "--format",
        "json",
        "-q",
        "--force",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(std::fs::read_to_string(&real)
        .unwrap()
        .contains("\"gains\""));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
}

/// Kills `vrft sim -o` with `signal` while its temporary file is being written: the temporary
/// file goes, the output never appears, and the exit code is 128 + the signal.
fn interrupted_write(signal: &str, code: i32) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("long.csv");
    let mut child = Command::new(env!("CARGO_BIN_EXE_vrft"))
        .args([
            "sim",
            "--experiment",
            "prbs",
            "--duration",
            "600",
            "-q",
            "-o",
        ])
        .arg(&out)
        .spawn()
        .unwrap();
    let start = Instant::now();
    let tmp_seen = loop {
        let tmp = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(Result::ok)
            .any(|e| e.file_name().to_string_lossy().ends_with(".vrft.tmp"));
        if tmp || child.try_wait().unwrap().is_some() || start.elapsed() > Duration::from_secs(60) {
            break tmp;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    assert!(
        tmp_seen,
        "the write finished before it could be interrupted"
    );
    let killed = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(code));
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn sigterm_and_sigint_remove_the_temporary_file() {
    interrupted_write("-TERM", 143);
    interrupted_write("-INT", 130);
}
