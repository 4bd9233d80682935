//! Benchmark of the MCAP reader (issue 4, item 8): writes a large PX4-over-ROS 2 MCAP with
//! `vrft::log::mcap::write_with` (uncompressed and zstd), then times `read` + `to_grid`, the
//! extraction of the canonical signals, and reports MB/s and the peak resident memory.
//!
//! Run: `cargo run --release --example bench_mcap [-- SECONDS [DIR]]` (default 2400 s of flight
//! at 250 Hz, about 310 MB uncompressed; files go to DIR, default the system temp dir, and are
//! removed afterwards).
//!
//! Side by side: on the same files, in the same run, the Python `mcap` reader is timed by
//! `benches/python_mcap_side_by_side.py` with the interpreter `VRFT_BENCH_PYTHON` names
//! (default `python3`; `none` skips it; the script itself skips when the package is missing).
//! `VRFT_BENCH_ROS2_LIMIT` (default 200000) bounds the messages its CDR-decoding mode decodes
//! (the time is scaled to the file: that mode is slow).

mod common;

use common::{peak_rss_kb, process_cpu_s};

use std::path::Path;
use std::time::Instant;

use vrft::log::mcap::{read, write_with};
use vrft::log::ReadOptions;
use vrft::signals::resample::to_grid;
use vrft::signals::{Channel, Signals};

fn signals(seconds: f64) -> Signals {
    let ts = 0.004;
    let n = (seconds / ts) as usize;
    let mut s = Signals::zeros(n, ts, 10.0);
    for (i, c) in Channel::ALL.into_iter().enumerate() {
        let f = 0.3 + 0.17 * i as f64;
        let v = s.get_mut(c);
        for (k, x) in v.iter_mut().enumerate() {
            let t = k as f64 * ts;
            *x = 0.2 * (std::f64::consts::TAU * f * t).sin()
                + 0.01 * ((k * 7919 + i) % 101) as f64 / 101.0;
        }
    }
    s
}

/// `--read PATH`: one read + to_grid in this process; prints wall s, CPU s, peak RSS MB.
fn read_once(path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let t = Instant::now();
    let c = process_cpu_s().unwrap_or(f64::NAN);
    let d = read(path, &ReadOptions::default())?;
    let g = to_grid(&d.raw, None)?;
    println!(
        "{} {} {} {}",
        t.elapsed().as_secs_f64(),
        process_cpu_s().unwrap_or(f64::NAN) - c,
        peak_rss_kb().map_or(f64::NAN, |kb| kb as f64 / 1024.0),
        g.signals.len()
    );
    Ok(())
}

/// Runs the Python reader on `path` and prints its figures and the ratios to vrft's.
fn python_side_by_side(path: &Path, wall: f64, cpu: f64) {
    let python = std::env::var("VRFT_BENCH_PYTHON").unwrap_or_else(|_| "python3".into());
    if python == "none" {
        println!("  Python side by side skipped (VRFT_BENCH_PYTHON=none)");
        return;
    }
    let limit = std::env::var("VRFT_BENCH_ROS2_LIMIT").unwrap_or_else(|_| "200000".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/python_mcap_side_by_side.py");
    let out = match std::process::Command::new(&python)
        .arg(&script)
        .arg("--ros2-limit")
        .arg(&limit)
        .arg(path)
        .output()
    {
        Ok(o) => o,
        Err(e) => {
            println!("  Python side by side skipped: cannot run `{python}`: {e}");
            return;
        }
    };
    for l in String::from_utf8_lossy(&out.stdout).lines() {
        let f: Vec<&str> = l.split_whitespace().collect();
        match f.as_slice() {
            ["python-mcap", mode, _file, _size, n, pw, pc, mbw, mbc] => {
                let (pw, pc): (f64, f64) = (
                    pw.parse().unwrap_or(f64::NAN),
                    pc.parse().unwrap_or(f64::NAN),
                );
                println!(
                    "  Python mcap {mode}: {n} messages, wall {pw:.1} s = {mbw} MB/s, CPU {pc:.1} s = {mbc} MB/s; vrft is {:.0}x (CPU), {:.0}x (wall)",
                    pc / cpu,
                    pw / wall
                );
            }
            _ => println!("  {l}"),
        }
    }
    if !out.status.success() {
        println!(
            "  Python side by side failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
}

/// The chunk compression named on the command line (`none` or absent: uncompressed).
fn compression(name: Option<&str>) -> Option<mcap::Compression> {
    match name {
        Some("zstd") => Some(mcap::Compression::Zstd),
        Some("lz4") => Some(mcap::Compression::Lz4),
        _ => None,
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let first = args.next();
    if first.as_deref() == Some("--read") {
        let p = args.next().ok_or("--read needs a path")?;
        return read_once(Path::new(&p));
    }
    if first.as_deref() == Some("--write") {
        // `--write PATH SECONDS none|zstd|lz4`: only writes the file (for profiling).
        let p = args.next().ok_or("--write needs a path")?;
        let seconds: f64 = args.next().map_or(Ok(2400.0), |a| a.parse())?;
        let comp = compression(args.next().as_deref());
        let f = std::io::BufWriter::new(std::fs::File::create(&p)?);
        write_with(&signals(seconds), f, comp)?;
        return Ok(());
    }
    if first.as_deref() == Some("--convert") {
        // `--convert IN OUT none|zstd|lz4`: rewrites a log (e.g. one `vrft sim` wrote) as MCAP
        // with the chunk compression asked, through the canonical grid.
        let from = args.next().ok_or("--convert needs an input path")?;
        let to = args.next().ok_or("--convert needs an output path")?;
        let comp = compression(args.next().as_deref());
        let from = Path::new(&from);
        let head = vrft::log::read_head(from)?;
        let format = vrft::log::detect(from, &head).ok_or("--convert: unknown input format")?;
        let d = vrft::log::read(from, format, &ReadOptions::default())?;
        let g = to_grid(&d.raw, None)?;
        let f = std::io::BufWriter::new(std::fs::File::create(&to)?);
        write_with(&g.signals, f, comp)?;
        return Ok(());
    }
    let seconds: f64 = first.map_or(Ok(2400.0), |a| a.parse())?;
    let dir = args
        .next()
        .map_or_else(std::env::temp_dir, std::path::PathBuf::from);
    let s = signals(seconds);
    println!(
        "{} samples ({seconds} s at 250 Hz), 6 messages each",
        s.len()
    );
    let exe = std::env::current_exe()?;
    for (label, comp) in [
        ("uncompressed", None),
        ("zstd", Some(mcap::Compression::Zstd)),
    ] {
        let path = dir.join(format!("vrft_bench_{label}.mcap"));
        let t = Instant::now();
        write_with(
            &s,
            std::io::BufWriter::new(std::fs::File::create(&path)?),
            comp,
        )?;
        let size = std::fs::metadata(&path)?.len() as f64 / 1e6;
        println!(
            "{label}: wrote {size:.1} MB in {:.2} s",
            t.elapsed().as_secs_f64()
        );
        // Each read runs in a fresh process, so its peak memory is the reader's alone.
        let (mut best, mut best_cpu, mut rss) = (f64::INFINITY, f64::INFINITY, 0.0f64);
        for _ in 0..3 {
            let out = std::process::Command::new(&exe)
                .arg("--read")
                .arg(&path)
                .output()?;
            let text = String::from_utf8_lossy(&out.stdout);
            let v: Vec<f64> = text
                .split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect();
            let [wall, cpu, peak, n] = v[..] else {
                return Err(format!(
                    "reader failed: {text} {}",
                    String::from_utf8_lossy(&out.stderr)
                )
                .into());
            };
            assert_eq!(n as usize, s.len());
            best = best.min(wall);
            best_cpu = best_cpu.min(cpu);
            rss = rss.max(peak);
        }
        println!(
            "{label}: read + to_grid best of 3: wall {best:.3} s = {:.0} MB/s, CPU {best_cpu:.2} s = {:.0} MB/s; reader peak RSS {rss:.0} MB",
            size / best,
            size / best_cpu,
        );
        python_side_by_side(&path, best, best_cpu);
        std::fs::remove_file(&path)?;
    }
    let kept = s.len() as f64 * 12.0 * 16.0 / 1e6;
    println!(
        "signals kept by the reader: {kept:.0} MB as 12 (t, y) f64 series, plus the {:.0} MB grid",
        s.len() as f64 * 13.0 * 8.0 / 1e6
    );
    Ok(())
}
