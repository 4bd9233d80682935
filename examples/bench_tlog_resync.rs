//! Benchmark of the tlog framing on adversarial bytes: [`vrft::log::tlog::FrameReader`] over
//! SIZE_MB of all-0xFD, all-0xFE, random bytes and a repeated `FD FF` pair (every candidate a
//! full-length frame), best of 3, in wall time and in CPU time of this thread (from
//! `/proc/thread-self/schedstat`, Linux only; the figure that other work on a shared machine
//! disturbs least).
//!
//! ```text
//! cargo run --release --example bench_tlog_resync -- [SIZE_MB]
//! ```
//! SIZE_MB defaults to 50.

mod common;

use common::thread_cpu_s;

use std::time::Instant;

use vrft::log::tlog::FrameReader;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let size_mb: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(50.0);
    let n = (size_mb * 1e6) as usize;
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let random: Vec<u8> = (0..n)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 24) as u8
        })
        .collect();
    let pair: Vec<u8> = (0..n)
        .map(|i| if i % 2 == 0 { 0xFD } else { 0xFF })
        .collect();
    let cases: [(&str, Vec<u8>); 4] = [
        ("all 0xFD", vec![0xFD; n]),
        ("all 0xFE", vec![0xFE; n]),
        ("random", random),
        ("FD FF repeated", pair),
    ];
    for (name, bytes) in &cases {
        let (mut wall, mut cpu) = (f64::INFINITY, f64::INFINITY);
        let mut frames = 0;
        for _ in 0..3 {
            let (t, c) = (Instant::now(), thread_cpu_s());
            let mut r = FrameReader::new(bytes);
            frames = r.by_ref().count();
            std::hint::black_box(r.stats());
            wall = wall.min(t.elapsed().as_secs_f64());
            cpu = cpu.min(thread_cpu_s().map_or(f64::NAN, |e| e - c.unwrap_or(0.0)));
        }
        println!(
            "{name:>15}: {size_mb} MB, wall {wall:.3} s = {:.0} MB/s, CPU {cpu:.3} s = {:.0} MB/s ({frames} frames)",
            size_mb / wall,
            size_mb / cpu
        );
    }
    Ok(())
}
