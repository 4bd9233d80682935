//! Benchmark (issue 15 item 3, issue 19): the cost of the choice of the reference models on the
//! simulator's 48 s PRBS identification flight (12 000 samples): the whole default `tune`
//! (windows, plant model, 192 pairs plus constrained fits, prediction of each) and the time per
//! candidate. Run: `cargo run --release --example bench_choice` (best of 5).

use std::time::Instant;

use vrft::predict::judge::{tune_judged, Baseline, Selection};
use vrft::predict::Grid;
use vrft::sim::{simulate, Experiment, Vehicle};
use vrft::vrft::{tune, ControllerClass, Gains, TuneOptions};

fn main() {
    let s = simulate(
        &Vehicle::default(),
        &Gains::baseline(),
        &Experiment::prbs(),
        1,
    )
    .unwrap();
    let opts = TuneOptions::default();
    let base = Some(Baseline {
        gains: Gains::baseline(),
        class: ControllerClass::Px4,
    });
    let best = |f: &dyn Fn()| {
        (0..5)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let manual = best(&|| {
        tune(&s, &opts).unwrap();
    });
    let mut candidates = 0;
    let chosen = best(&|| {
        tune_judged(&s, &opts, &Selection::Choose(Grid::default()), base).unwrap();
    });
    if let Ok(j) = tune_judged(&s, &opts, &Selection::Choose(Grid::default()), base) {
        candidates = j.choice.map_or(0, |c| c.candidates);
    }
    println!("flight: {} samples at {} s", s.len(), s.ts);
    println!(
        "manual tune (one pair, no prediction): {:.1} ms",
        manual * 1e3
    );
    println!(
        "default tune (choice of {candidates} candidates, predicted): {:.1} ms, {:.2} ms per candidate",
        chosen * 1e3,
        chosen * 1e3 / candidates.max(1) as f64
    );
}
