//! Benchmark of the choice of the reference models (METHOD §13) on the simulator's PRBS
//! identification flights: the whole default `tune` (windows, plant model, every candidate pair
//! plus the constrained fits, the prediction of each, the chosen pair tuned in full with its
//! intervals) and the time per candidate, next to the manual tune of one pair. Wall time and
//! process CPU time (user + system, both threads; read from /proc/self/stat, 10 ms ticks), best
//! of the runs, since on a loaded machine the wall time says more about the load than the code.
//! Run: `cargo run --release --example bench_choice [-- DURATION_S]` (default 48 s, the
//! identification flight; `1000` for the 502,000-sample flight of `vrft sim --duration 1000`).

mod common;

use common::process_cpu_s;

use std::time::Instant;

use vrft::predict::judge::{tune_judged, Baseline, Selection};
use vrft::predict::Grid;
use vrft::sim::{simulate, Experiment, ExperimentKind, Vehicle};
use vrft::vrft::{tune, ControllerClass, Gains, TuneOptions};

/// Best wall and best CPU time of `n` runs of `f`.
fn best(n: usize, f: &dyn Fn()) -> (f64, f64) {
    (0..n)
        .map(|_| {
            let (t, c) = (Instant::now(), process_cpu_s().unwrap_or(f64::NAN));
            f();
            (
                t.elapsed().as_secs_f64(),
                process_cpu_s().unwrap_or(f64::NAN) - c,
            )
        })
        .fold((f64::INFINITY, f64::INFINITY), |a, b| {
            (a.0.min(b.0), a.1.min(b.1))
        })
}

fn main() {
    let duration: f64 = std::env::args()
        .nth(1)
        .map_or(48.0, |d| d.parse().expect("DURATION_S"));
    let mut exp = Experiment::prbs();
    if duration != 48.0 {
        // as `vrft sim --duration`: the PRBS segment of each axis
        if let ExperimentKind::Prbs(p) = &mut exp.kind {
            p.duration = duration;
        }
    }
    let s = simulate(&Vehicle::default(), &Gains::baseline(), &exp, 1).unwrap();
    let runs = if s.len() > 100_000 { 2 } else { 5 };
    let opts = TuneOptions::default();
    let base = Some(Baseline {
        gains: Gains::baseline(),
        class: ControllerClass::Px4,
    });
    let (manual, manual_cpu) = best(runs, &|| {
        tune(&s, &opts).unwrap();
    });
    let (chosen, chosen_cpu) = best(runs, &|| {
        tune_judged(&s, &opts, &Selection::Choose(Grid::default()), base).unwrap();
    });
    let j = tune_judged(&s, &opts, &Selection::Choose(Grid::default()), base).unwrap();
    let c = j.choice.expect("the choice ran");
    println!(
        "flight: {} samples at {} s ({:.0} s)",
        s.len(),
        s.ts,
        s.len() as f64 * s.ts
    );
    println!(
        "manual tune (one pair, intervals, no prediction): wall {:.1} ms, CPU {:.0} ms",
        manual * 1e3,
        manual_cpu * 1e3
    );
    println!(
        "default tune (choice of {} candidates from {} pairs, each predicted): wall {:.1} ms, CPU {:.0} ms; per candidate wall {:.2} ms, CPU {:.2} ms",
        c.candidates,
        c.pairs,
        chosen * 1e3,
        chosen_cpu * 1e3,
        chosen * 1e3 / c.candidates.max(1) as f64,
        chosen_cpu * 1e3 / c.candidates.max(1) as f64
    );
    println!(
        "chosen {} ({} admissible)",
        c.chosen.unwrap_or_else(|| "none".into()),
        c.admissible
    );
}
