//! Benchmark of the DataFlash reader on a large generated log.
//!
//! `cargo run --release --example bench_dataflash -- [MB] [path]` writes (once) an ArduCopter
//! 4.6-style log of about MB megabytes (default 300) to `path` (default in the temp dir): 400 Hz
//! RATE, ATT, PIDR/PIDP/PIDY and IMU, 10 Hz XKF1-4, BARO, CTUN, RCIN, RCOU, VIBE, MAG, MOTB, PSCD,
//! 5 Hz GPS, 1 Hz POWR and BAT, and a mixer-roll SystemID chirp (MODE 25, SIDS, SIDD) every
//! minute. It then reads it with `vrft::log::dataflash::read` five times and puts it on the grid,
//! printing MB/s for each step. Figures are recorded in docs/formats/dataflash.md.

mod common;

use common::thread_cpu_s;

use std::io::BufWriter;
use std::path::PathBuf;
use std::time::Instant;

use vrft::log::dataflash::{read, DfWriter, Value};
use vrft::log::ReadOptions;

type Def = (u8, &'static str, &'static str, &'static str);

/// ArduCopter 4.6 layouts (from a real 4.6.2 log's FMT records).
const DEFS: [Def; 26] = [
    (
        9,
        "SIDD",
        "Qfffffffff",
        "TimeUS,Time,Targ,F,Gx,Gy,Gz,Ax,Ay,Az",
    ),
    (
        10,
        "SIDS",
        "QBfffffff",
        "TimeUS,Ax,Mag,FSt,FSp,TFin,TC,TR,TFout",
    ),
    (32, "PARM", "QNff", "TimeUS,Name,Value,Default"),
    (
        44,
        "XKF1",
        "QBccCfffffffccce",
        "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH",
    ),
    (
        45,
        "XKF2",
        "QBccccchhhhhhfff",
        "TimeUS,C,AX,AY,AZ,VWN,VWE,MN,ME,MD,MX,MY,MZ,IDX,IDY,IS",
    ),
    (
        46,
        "XKF3",
        "QBcccccchhhccff",
        "TimeUS,C,IVN,IVE,IVD,IPN,IPE,IPD,IMX,IMY,IMZ,IYAW,IVT,RErr,ErSc",
    ),
    (
        47,
        "XKF4",
        "QBcccccfffHBIHb",
        "TimeUS,C,SV,SP,SH,SM,SVT,errRP,OFN,OFE,FS,TS,SS,GPS,PI",
    ),
    (
        0,
        "CTUN",
        "Qffffffefffhh",
        "TimeUS,ThI,ABst,ThO,ThH,DAlt,Alt,BAlt,DSAlt,SAlt,TAlt,DCRt,CRt",
    ),
    (
        60,
        "RCIN",
        "QHHHHHHHHHHHHHH",
        "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8,C9,C10,C11,C12,C13,C14",
    ),
    (
        62,
        "RCOU",
        "QHHHHHHHHHHHHHH",
        "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8,C9,C10,C11,C12,C13,C14",
    ),
    (
        64,
        "BARO",
        "QBfffcfIffB",
        "TimeUS,I,Alt,AltAMSL,Press,Temp,CRt,SMS,Offset,GndTemp,Health",
    ),
    (
        68,
        "POWR",
        "QffHHB",
        "TimeUS,Vcc,VServo,Flags,AccFlags,Safety",
    ),
    (
        72,
        "ATT",
        "QffffffB",
        "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF",
    ),
    (
        75,
        "RATE",
        "Qfffffffffffff",
        "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew",
    ),
    (
        88,
        "BAT",
        "QBfffffcfBBB",
        "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H,SH",
    ),
    (
        94,
        "GPS",
        "QBBIHBcLLeffffB",
        "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
    ),
    (
        105,
        "PIDR",
        "QffffffffffB",
        "TimeUS,Tar,Act,Err,P,I,D,FF,DFF,Dmod,SRate,Flags",
    ),
    (
        106,
        "PIDP",
        "QffffffffffB",
        "TimeUS,Tar,Act,Err,P,I,D,FF,DFF,Dmod,SRate,Flags",
    ),
    (
        107,
        "PIDY",
        "QffffffffffB",
        "TimeUS,Tar,Act,Err,P,I,D,FF,DFF,Dmod,SRate,Flags",
    ),
    (
        113,
        "MAG",
        "QBhhhhhhhhhBI",
        "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S",
    ),
    (122, "MODE", "QMBB", "TimeUS,Mode,ModeNum,Rsn"),
    (
        163,
        "IMU",
        "QBffffffIIfBBHH",
        "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz",
    ),
    (166, "VIBE", "QBfffI", "TimeUS,IMU,VibeX,VibeY,VibeZ,Clip"),
    (
        190,
        "PSCD",
        "Qfffffffff",
        "TimeUS,DPD,TPD,PD,DVD,TVD,VD,DAD,TAD,AD",
    ),
    (
        205,
        "MOTB",
        "QfffffB",
        "TimeUS,LiftMax,BatVolt,ThLimit,ThrAvMx,ThrOut,FailFlags",
    ),
    (59, "MSG", "QZ", "TimeUS,Message"),
];

/// A record of `format` with TimeUS `t` and every other field a small number derived from `x`.
fn filler(format: &str, t: u64, x: f64) -> Vec<Value<'static>> {
    format
        .bytes()
        .enumerate()
        .map(|(i, c)| match (i, c) {
            (0, _) => Value::U(t),
            (_, b'f') | (_, b'd') => Value::F(x * (i as f64 + 1.0)),
            (_, b'Z') | (_, b'N') | (_, b'n') => Value::S(""),
            _ => Value::U((i as u64 + t / 2500) % 100),
        })
        .collect()
}

fn generate(path: &PathBuf, mb: u64) -> std::io::Result<()> {
    let file = std::fs::File::create(path)?;
    let mut w = DfWriter::new(BufWriter::with_capacity(1 << 20, file))?;
    for (id, name, fmt, cols) in DEFS {
        w.define(id, name, fmt, cols)?;
    }
    let fmt_of = |name: &str| DEFS.iter().find(|d| d.1 == name).map_or("", |d| d.2);
    let t0: u64 = 30_000_000;
    w.record(59, &[Value::U(t0), Value::S("ArduCopter V4.6.2 (bench)")])?;
    for (name, v) in [
        ("SCHED_LOOP_RATE", 400.0),
        ("ATC_RAT_RLL_P", 0.135),
        ("ATC_RAT_PIT_P", 0.135),
    ] {
        w.record(
            32,
            &[Value::U(t0), Value::S(name), Value::F(v), Value::F(v)],
        )?;
    }
    w.record(122, &[Value::U(t0), Value::U(2), Value::U(2), Value::U(1)])?;
    let target = mb * 1_000_000;
    let mut written: u64 = 0;
    let mut k: u64 = 0;
    let every10 = [
        "XKF1", "XKF2", "XKF3", "XKF4", "BARO", "CTUN", "RCIN", "RCOU", "VIBE", "MAG", "MOTB",
        "PSCD",
    ];
    let len = |f: &str| {
        3 + f
            .bytes()
            .map(|c| match c {
                b'b' | b'B' | b'M' => 1,
                b'h' | b'H' | b'c' | b'C' => 2,
                b'i' | b'I' | b'f' | b'e' | b'E' | b'L' => 4,
                b'q' | b'Q' | b'd' => 8,
                b'n' => 4,
                b'N' => 16,
                _ => 64,
            })
            .sum::<u64>()
    };
    while written < target {
        let t = t0 + k * 2500;
        let ts = k as f64 * 0.0025;
        // One SystemID mixer-roll chirp of 20 s in every minute.
        let cycle = ts % 60.0;
        let chirp = if (20.0..40.0).contains(&cycle) {
            let tau = cycle - 20.0;
            0.05 * (2.0 * std::f64::consts::PI * (0.5 + 0.5 * tau) * tau).sin()
        } else {
            0.0
        };
        if (cycle - 20.0).abs() < 1e-9 {
            w.record(
                10,
                &[
                    Value::U(t),
                    Value::U(10),
                    Value::F(0.05),
                    Value::F(0.5),
                    Value::F(20.0),
                    Value::F(0.0),
                    Value::F(0.0),
                    Value::F(20.0),
                    Value::F(0.0),
                ],
            )?;
            w.record(122, &[Value::U(t), Value::U(25), Value::U(25), Value::U(1)])?;
            written += 40 + 14;
        }
        if (cycle - 40.0).abs() < 1e-9 {
            w.record(122, &[Value::U(t), Value::U(2), Value::U(2), Value::U(1)])?;
            written += 14;
        }
        let s = (ts * 3.0).sin();
        let rate = [
            10.0 * s,
            9.0 * s,
            0.02 * s + chirp,
            -8.0 * s,
            -7.5 * s,
            -0.01 * s,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ];
        let mut v = vec![Value::U(t)];
        v.extend(rate.iter().map(|&x| Value::F(x)));
        w.record(75, &v)?;
        w.record(
            72,
            &[
                Value::U(t),
                Value::F(2.0 * s),
                Value::F(1.9 * s),
                Value::F(-s),
                Value::F(-0.9 * s),
                Value::F(90.0),
                Value::F(90.1),
                Value::U(3),
            ],
        )?;
        for id in [105u8, 106, 107] {
            w.record(id, &filler("QffffffffffB", t, s * 0.01))?;
        }
        w.record(163, &filler(fmt_of("IMU"), t, s))?;
        written += 63 + 36 + 3 * 52 + 54;
        if chirp != 0.0 || (20.0..40.0).contains(&cycle) {
            w.record(
                9,
                &[
                    Value::U(t),
                    Value::F(cycle - 20.0),
                    Value::F(chirp),
                    Value::F(0.5),
                    Value::F(9.0 * s),
                    Value::F(-7.5 * s),
                    Value::F(0.0),
                    Value::F(0.0),
                    Value::F(0.0),
                    Value::F(-9.8),
                ],
            )?;
            written += 47;
        }
        if k.is_multiple_of(40) {
            for name in every10 {
                let f = fmt_of(name);
                let id = DEFS.iter().find(|d| d.1 == name).map_or(0, |d| d.0);
                w.record(id, &filler(f, t, s))?;
                written += len(f);
            }
        }
        if k.is_multiple_of(80) {
            w.record(94, &filler(fmt_of("GPS"), t, s))?;
            written += len(fmt_of("GPS"));
        }
        if k.is_multiple_of(400) {
            w.record(68, &filler(fmt_of("POWR"), t, s))?;
            w.record(88, &filler(fmt_of("BAT"), t, s))?;
            written += len(fmt_of("POWR")) + len(fmt_of("BAT"));
        }
        k += 1;
    }
    use std::io::Write;
    w.into_inner().flush()
}

fn main() -> std::io::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let mb: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(300);
    let path = args
        .get(2)
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join(format!("vrft-bench-{mb}MB.bin")));
    if !path.exists() {
        let t = Instant::now();
        generate(&path, mb)?;
        eprintln!(
            "generated {} in {:.1} s",
            path.display(),
            t.elapsed().as_secs_f64()
        );
    }
    let size = std::fs::metadata(&path)?.len() as f64 / 1e6;
    println!("file: {} ({size:.1} MB)", path.display());
    let mut best = f64::INFINITY;
    let mut best_cpu = f64::INFINITY;
    for run in 1..=5 {
        let t = Instant::now();
        let c0 = thread_cpu_s();
        let log = read(&path, &ReadOptions::default()).map_err(std::io::Error::other)?;
        let dt = t.elapsed().as_secs_f64();
        let cpu = match (c0, thread_cpu_s()) {
            (Some(a), Some(b)) => b - a,
            _ => f64::NAN,
        };
        best = best.min(dt);
        best_cpu = best_cpu.min(cpu);
        let records: u64 = log.streams.iter().map(|s| s.count).sum();
        let t2 = Instant::now();
        let g = vrft::signals::resample::to_grid(&log.raw, None).map_err(std::io::Error::other)?;
        println!(
            "run {run}: read {dt:.3} s wall = {:.0} MB/s, {cpu:.3} s CPU = {:.0} MB/s ({records} records, {} markers); to_grid {:.3} s ({} samples at {} s)",
            size / dt,
            size / cpu,
            log.markers.len(),
            t2.elapsed().as_secs_f64(),
            g.signals.len(),
            g.signals.ts
        );
    }
    println!(
        "best: {:.0} MB/s wall = {:.0}x pymavlink's 7 MB/s; {:.0} MB/s of CPU time = {:.0}x",
        size / best,
        size / best / 7.0,
        size / best_cpu,
        size / best_cpu / 7.0
    );
    Ok(())
}
