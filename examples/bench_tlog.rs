//! Benchmark of the tlog reader (issue 5 item 6): writes a large tlog with `vrft::log::tlog::write`
//! (the messages `vrft sim --format tlog` writes: ATTITUDE, ATTITUDE_TARGET,
//! ACTUATOR_CONTROL_TARGET, two NAMED_VALUE_FLOAT and a 1 Hz HEARTBEAT per 4 ms sample), then
//! times `vrft::log::tlog::read` on it (file in the page cache, best of 3), in wall time and in
//! CPU time of this process (user + system, from `/proc/self/stat`, Linux only), which is less
//! disturbed by other work on a shared machine.
//!
//! ```text
//! cargo run --release --example bench_tlog -- [SIZE_MB] [PATH]
//! ```
//! SIZE_MB defaults to 300, PATH to `$TMPDIR/vrft-bench.tlog` (kept, so pymavlink can be timed
//! on the same file: see docs/formats/tlog.md).
//!
//! `-- --file PATH [ROUNDS]` times an existing tlog instead (e.g. one `vrft sim --output F.tlog`
//! wrote): the framing alone, `tlog::read` and the whole `vrft::inspect::inspect`, each the
//! median of ROUNDS (default 5) in this process.

mod common;

use common::process_cpu_s;

use std::path::PathBuf;
use std::time::Instant;

use vrft::log::{tlog, ReadOptions};
use vrft::signals::{Channel, Signals};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1).peekable();
    if args.peek().map(String::as_str) == Some("--file") {
        let path = PathBuf::from(args.nth(1).ok_or("--file needs a path")?);
        let rounds = args.next().map(|s| s.parse()).transpose()?.unwrap_or(5);
        return time_file(&path, rounds);
    }
    let size_mb: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(300.0);
    let path = args
        .next()
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("vrft-bench.tlog"));

    // About 217 bytes per sample (measured on a short file first).
    let probe = make_signals(1000);
    let mut buf = Vec::new();
    tlog::write(&probe, &mut buf)?;
    let per_sample = buf.len() as f64 / 1000.0;
    let n = (size_mb * 1e6 / per_sample).ceil() as usize;
    let t = Instant::now();
    let s = make_signals(n);
    let reuse = std::env::var_os("VRFT_BENCH_REUSE").is_some() && path.exists();
    if !reuse {
        let file = std::fs::File::create(&path)?;
        tlog::write(&s, file)?;
    }
    let bytes = std::fs::metadata(&path)?.len() as f64;
    println!(
        "wrote {} ({:.1} MB, {n} samples, {:.1} s of flight at 250 Hz) in {:.2} s",
        path.display(),
        bytes / 1e6,
        n as f64 * 0.004,
        t.elapsed().as_secs_f64()
    );
    drop(s);

    let data = std::fs::read(&path)?;
    let mut best_framing = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let k = tlog::FrameReader::new(&data).count();
        best_framing = best_framing.min(t.elapsed().as_secs_f64());
        assert!(k > n);
    }
    drop(data);
    println!(
        "framing + CRC only (in memory): {:.0} MB/s",
        bytes / 1e6 / best_framing
    );
    let mut best = f64::INFINITY;
    let mut best_cpu = f64::INFINITY;
    let mut frames = 0;
    for _ in 0..3 {
        let c0 = process_cpu_s();
        let t = Instant::now();
        let d = tlog::read(&path, &ReadOptions::default())?;
        best = best.min(t.elapsed().as_secs_f64());
        if let (Some(a), Some(b)) = (c0, process_cpu_s()) {
            best_cpu = best_cpu.min(b - a);
        }
        frames = d.streams.iter().map(|s| s.count).sum::<u64>();
        assert!(d.raw.get(Channel::RollCmd).is_some_and(|c| c.len() == n));
    }
    println!(
        "tlog::read: {frames} frames in {best:.3} s = {:.0} MB/s, {:.2} M frames/s (best of 3)",
        bytes / 1e6 / best,
        frames as f64 / 1e6 / best
    );
    if best_cpu.is_finite() {
        println!(
            "tlog::read CPU time (user + system): {best_cpu:.2} s = {:.0} MB/s (best of 3, 10 ms ticks)",
            bytes / 1e6 / best_cpu.max(0.01)
        );
    }
    Ok(())
}

/// Median wall seconds of `rounds` calls of `f`.
fn median_s(rounds: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..rounds.max(1))
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// The framing, the read and the whole inspect of an existing tlog, median of `rounds` each.
fn time_file(path: &std::path::Path, rounds: usize) -> Result<(), Box<dyn std::error::Error>> {
    let data = std::fs::read(path)?;
    let mb = data.len() as f64 / 1e6;
    let framing = median_s(rounds, || {
        std::hint::black_box(tlog::FrameReader::new(&data).count());
    });
    let opts = ReadOptions::default();
    let read = median_s(rounds, || {
        std::hint::black_box(tlog::read(path, &opts).map(|d| d.streams.len()).ok());
    });
    let inspect = median_s(rounds, || {
        std::hint::black_box(
            vrft::inspect::inspect(path, &opts)
                .map(|i| i.warnings.len())
                .ok(),
        );
    });
    for (what, s) in [
        ("framing + CRC", framing),
        ("tlog::read", read),
        ("inspect", inspect),
    ] {
        println!(
            "{what:>14}: {s:.3} s = {:.0} MB/s (median of {rounds})",
            mb / s
        );
    }
    Ok(())
}

/// A record with every channel moving (sines and a ±0.05 square excitation).
fn make_signals(n: usize) -> Signals {
    let mut s = Signals::zeros(n, 0.004, 30.0);
    for c in Channel::ALL {
        let f = 0.3 + 0.1 * c.index() as f64;
        for (k, y) in s.get_mut(c).iter_mut().enumerate() {
            *y = 0.2 * (k as f64 * 0.004 * f).sin();
        }
    }
    for (k, y) in s.get_mut(Channel::RollExc).iter_mut().enumerate() {
        *y = if (k / 25) % 2 == 0 { 0.05 } else { -0.05 };
    }
    s
}
