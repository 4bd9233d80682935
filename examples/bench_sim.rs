//! Benchmark of issue 3 item 8: 60 s of closed-loop flight at 250 Hz (15 000 control steps, RK4
//! with 4 sub-steps, noise on) must simulate in under 0.5 s. Run with
//! `cargo run --release --example bench_sim`; figures are recorded in docs/sim.md.

use std::time::Instant;

use vrft::sim::{simulate, Experiment, Prbs, Vehicle};
use vrft::vrft::Gains;

fn main() {
    let vehicle = Vehicle::default();
    let gains = Gains::baseline();
    // PRBS on roll then pitch, 27.5 s each with 2 s lead-in and 1.5 s rests: exactly 60 s
    let mut e = Experiment::prbs();
    e.kind = vrft::sim::ExperimentKind::Prbs(Prbs {
        duration: 27.5,
        ..Prbs::default()
    });
    e.rest = 1.5;
    let runs = 20;
    let mut times = Vec::with_capacity(runs);
    let mut samples = 0;
    for seed in 0..runs as u64 {
        let t = Instant::now();
        let rec = match simulate(&vehicle, &gains, &e, seed) {
            Ok(r) => r,
            Err(err) => {
                eprintln!("error: {err}");
                std::process::exit(1);
            }
        };
        times.push(t.elapsed().as_secs_f64());
        samples = rec.len();
    }
    times.sort_by(f64::total_cmp);
    let flight = samples as f64 * vehicle.ts;
    let median = times[runs / 2];
    println!(
        "bench_sim: {flight:.1} s of flight ({samples} samples at 250 Hz), {runs} runs: median {:.2} ms, min {:.2} ms, max {:.2} ms ({:.0}x real time; budget 500 ms)",
        median * 1e3,
        times[0] * 1e3,
        times[runs - 1] * 1e3,
        flight / median
    );
}
