//! Benchmark of the ULog reader (issue 6): writes a large ULog (the vrft topics from
//! `ulog::write`'s payloads plus filler topics at PX4's high-rate-profile rates, several of them
//! multi-instance), then times, each in its own process so peak memory is the reader's own:
//! vrft's `ulog::read` + `to_grid` (the canonical signals), pyulog loading the whole file, and
//! pyulog loading only the topics vrft needs. Warm page cache, best of 3.
//!
//! `cargo run --release --example bench_ulog -- [--mb 300] [--out /tmp/vrft_bench.ulg] [--keep]`

mod common;

use common::{cpu_model, peak_rss_kb, process_cpu_s};

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use vrft::log::ulog::{self, Writer};
use vrft::log::ReadOptions;
use vrft::signals::{Channel, Signals};

/// Filler topics: name, field list, payload size without trailing padding, rate (Hz), instances.
fn filler() -> Vec<(String, String, usize, u32, u8)> {
    let mut v = Vec::new();
    let floats = |n: usize| format!("uint64_t timestamp;float[{n}] data;");
    for (name, n, rate, inst) in [
        ("sensor_combined", 10, 250, 1),
        ("sensor_gyro", 8, 250, 3),
        ("sensor_accel", 8, 250, 3),
        ("vehicle_angular_acceleration", 8, 250, 1),
        ("actuator_motors", 12, 250, 1),
        ("actuator_outputs", 16, 250, 2),
        ("vehicle_imu", 14, 50, 3),
        ("estimator_states", 48, 100, 1),
        ("estimator_status", 30, 100, 1),
        ("estimator_innovations", 36, 100, 1),
        ("vehicle_local_position", 40, 100, 1),
        ("vehicle_global_position", 12, 50, 1),
        ("sensor_mag", 6, 50, 2),
        ("sensor_baro", 4, 50, 2),
        ("vehicle_thrust_setpoint", 4, 250, 1),
        ("rate_ctrl_status", 4, 250, 1),
    ] {
        let fields = if name == "sensor_combined" {
            // the real field names: the PX4 mapping decodes this topic (a rate fallback)
            "uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;uint32_t accelerometer_integral_dt;".to_string()
        } else {
            floats(n)
        };
        let size = if name == "sensor_combined" {
            8 + 12 + 4 + 4 + 12 + 4
        } else {
            8 + 4 * n
        };
        v.push((name.to_string(), fields, size, rate, inst));
    }
    for i in 0..40 {
        // the long tail of low-rate status topics
        v.push((
            format!("status_topic_{i:02}"),
            floats(4 + i % 20),
            8 + 4 * (4 + i % 20),
            [1, 2, 5, 10][i % 4],
            1 + (i % 3 == 0) as u8,
        ));
    }
    v
}

fn signals(n: usize) -> Signals {
    let ts = 0.004;
    let mut s = Signals::zeros(n, ts, 30.0);
    for k in 0..n {
        let t = k as f64 * ts;
        let ch = (t * 3.0).sin();
        for (c, v) in [
            (Channel::Roll, 0.2 * (0.9 * t).sin()),
            (Channel::Pitch, 0.15 * (0.7 * t).cos()),
            (Channel::RollSp, 0.1 * (0.3 * t).sin()),
            (Channel::PitchSp, 0.1 * (0.2 * t).sin()),
            (Channel::RollRate, 1.5 * (3.1 * t).cos()),
            (Channel::PitchRate, 1.1 * (2.3 * t).sin()),
            (Channel::RollRateSp, 0.8 * ch),
            (Channel::PitchRateSp, 0.6 * ch),
            (Channel::RollCmd, 0.05 * ch),
            (Channel::PitchCmd, 0.04 * (5.0 * t).sin()),
            (Channel::RollExc, if k % 9 < 4 { 0.02 } else { -0.02 }),
            (Channel::PitchExc, 0.0),
        ] {
            s.get_mut(c)[k] = v;
        }
    }
    s
}

fn generate(path: &Path, mb: u64) -> std::io::Result<(u64, usize)> {
    let fill = filler();
    // bytes per second of log, to size the flight
    let vrft_bytes: usize = 6 * 3 + 2 * 6 + (49 + 42 + 40 + 33 + 28 + 16);
    let per_s: usize = 250 * vrft_bytes
        + fill
            .iter()
            .map(|f| (f.2 + 5) * f.3 as usize * f.4 as usize)
            .sum::<usize>();
    let seconds = (mb * 1_000_000) as usize / per_s;
    let n = seconds * 250;
    let s = signals(n);
    let params = vrft::log::px4_params(&vrft::vrft::Gains::baseline());
    let file = std::fs::File::create(path)?;
    let mut w = Writer::new(BufWriter::with_capacity(1 << 20, file), 30_000_000)?;
    ulog::write_definitions(&mut w, &params)?;
    for f in &fill {
        w.format(&f.0, &f.1)?;
    }
    let mut ids = Vec::new();
    for (name, _) in ulog::writer::FORMATS {
        ids.push(w.subscribe(name, 0)?);
    }
    let mut fill_ids = Vec::new();
    for f in &fill {
        for inst in 0..f.4 {
            fill_ids.push((w.subscribe(&f.0, inst)?, f.2, 250 / f.3.min(250)));
        }
    }
    let mut buf = Vec::new();
    for k in 0..n {
        let t = 30_000_000 + k as u64 * 4000;
        for (id, p) in ids.iter().zip(ulog::sample_payloads(&s, k, t)) {
            w.data(*id, &p)?;
        }
        for &(id, size, every) in &fill_ids {
            if (k as u32).is_multiple_of(every) {
                buf.clear();
                buf.extend_from_slice(&t.to_le_bytes());
                let x = (k as f32 * 0.001).sin();
                while buf.len() + 4 <= size {
                    buf.extend_from_slice(&x.to_le_bytes());
                }
                buf.resize(size, 0);
                w.data(id, &buf)?;
            }
        }
        if k % 250 == 249 {
            w.sync()?;
        }
    }
    let mut out = w.finish()?;
    out.flush()?;
    Ok((std::fs::metadata(path)?.len(), n))
}

/// Child mode: read once, print wall seconds, peak RSS, samples, CPU seconds.
fn read_once(path: &Path) {
    let t = Instant::now();
    let d = match ulog::read(path, &ReadOptions::default()) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let g = vrft::signals::resample::to_grid(&d.raw, None);
    let secs = t.elapsed().as_secs_f64();
    let samples = g.map(|g| g.signals.len()).unwrap_or(0);
    println!(
        "{secs} {} {samples} {}",
        peak_rss_kb().unwrap_or(0),
        process_cpu_s().unwrap_or(f64::NAN)
    );
}

const PY: &str = r#"
import sys, time, resource
from pyulog import ULog
names = None if sys.argv[2] == 'all' else sys.argv[2].split(',')
r0 = resource.getrusage(resource.RUSAGE_SELF)
t0 = r0.ru_utime + r0.ru_stime
t = time.time()
u = ULog(sys.argv[1], names)
r = resource.getrusage(resource.RUSAGE_SELF)
print(time.time() - t, r.ru_maxrss, len(u.data_list), r.ru_utime + r.ru_stime - t0)
"#;

/// Best wall time, largest peak RSS, best CPU time over `n` runs.
fn best_of(n: usize, mut run: impl FnMut() -> Option<(f64, u64, f64)>) -> Option<(f64, u64, f64)> {
    let mut best: Option<(f64, u64, f64)> = None;
    for _ in 0..n {
        let r = run()?;
        best = Some(match best {
            Some(b) => (b.0.min(r.0), b.1.max(r.1), b.2.min(r.2)),
            None => r,
        });
    }
    best
}

/// Parses "wall kb _ cpu" from a child's stdout.
fn parse_child(out: &[u8]) -> Option<(f64, u64, f64)> {
    let s = String::from_utf8_lossy(out).to_string();
    let f: Vec<&str> = s.split_whitespace().collect();
    Some((
        f.first()?.parse().ok()?,
        f.get(1)?.parse().ok()?,
        f.get(3)?.parse().ok()?,
    ))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--read-once") {
        if let Some(p) = args.get(i + 1) {
            read_once(Path::new(p));
        }
        return;
    }
    let get = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
    };
    let mb: u64 = get("--mb").and_then(|s| s.parse().ok()).unwrap_or(300);
    let path = PathBuf::from(get("--out").map_or("/tmp/vrft_bench.ulg", |s| s.as_str()));
    let keep = args.iter().any(|a| a == "--keep");

    let t = Instant::now();
    let (bytes, n) = match generate(&path, mb) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("error: cannot write {}: {e}", path.display());
            std::process::exit(1);
        }
    };
    let size_mb = bytes as f64 / 1e6;
    println!(
        "nproc {}, {}",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        cpu_model()
    );
    println!(
        "generated {} ({size_mb:.1} MB, {} topic instances, {n} samples at 250 Hz = {:.0} s) in {:.1} s",
        path.display(),
        6 + filler().iter().map(|f| f.4 as usize).sum::<usize>(),
        n as f64 / 250.0,
        t.elapsed().as_secs_f64()
    );
    let Ok(exe) = std::env::current_exe() else {
        eprintln!("error: cannot find this executable to run the timed reads in a child");
        std::process::exit(1);
    };
    let _ = std::fs::read(&path); // warm the page cache
    let vrft = best_of(3, || {
        let out = Command::new(&exe)
            .arg("--read-once")
            .arg(&path)
            .output()
            .ok()?;
        parse_child(&out.stdout)
    });
    let report = |name: &str, r: Option<(f64, u64, f64)>| match r {
        Some((secs, kb, cpu)) => {
            println!(
                "{name:<36} wall {secs:7.3} s {:7.1} MB/s | cpu {cpu:7.2} s {:7.1} MB/s | peak RSS {:7.1} MB",
                size_mb / secs,
                size_mb / cpu,
                kb as f64 / 1024.0
            );
            Some((secs, cpu))
        }
        None => {
            println!("{name:<40} not run (python3 with pyulog not found?)");
            None
        }
    };
    let v = report("vrft ulog::read + to_grid", vrft);
    let wanted = "vehicle_attitude,vehicle_attitude_setpoint,vehicle_angular_velocity,vehicle_rates_setpoint,vehicle_torque_setpoint,vrft_excitation";
    for (name, filt) in [
        ("pyulog ULog(file)", "all"),
        ("pyulog ULog(file, 6 vrft topics)", wanted),
    ] {
        let r = best_of(
            if args.iter().any(|a| a == "--quick") {
                1
            } else {
                3
            },
            || {
                let out = Command::new("python3")
                    .args(["-c", PY])
                    .arg(&path)
                    .arg(filt)
                    .output()
                    .ok()?;
                if !out.status.success() {
                    return None;
                }
                parse_child(&out.stdout)
            },
        );
        if let (Some(p), Some(v)) = (report(name, r), v) {
            println!(
                "  vrft speed-up: {:.1}x wall, {:.1}x cpu",
                p.0 / v.0,
                p.1 / v.1
            );
        }
    }
    if !keep {
        let _ = std::fs::remove_file(&path);
    }
}
