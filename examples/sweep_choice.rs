//! The sweep of the default `tune` (the choice of the reference models, METHOD §13) over five
//! simulated vehicles (built-in, inertia x2, motor lag 10, 40 and 60 ms) and seeds of the
//! identification flight: per run, whether the written result is admissible, the chosen models,
//! whether every diagonal gain is positive, and, flown on the doublets `vrft validate` flies, J_r
//! and J_r_tail against the baseline's, the peak moment command and the predicted J_r.
//! Run: `cargo run --release --example sweep_choice [-- SEEDS]` (default seeds 1-3; e.g. `1-5`).
//! Exits 1 when a run misses a requirement (admissible, diagonal gains > 0, flown J_r ≤ 0.9 of the
//! baseline's, J_r_tail below it, peak |u| < 1).

use std::time::Instant;

use vrft::predict::judge::{tune_judged, Baseline, Selection};
use vrft::predict::Grid;
use vrft::sim::{simulate, simulate_with, Experiment, Inertia, Vehicle};
use vrft::vrft::eval::evaluate;
use vrft::vrft::{ControllerClass, Gains, ReferenceModel, TuneOptions};

fn vehicles() -> Vec<(&'static str, Vehicle)> {
    let d = Vehicle::default();
    let heavy = Vehicle {
        inertia: Inertia {
            xx: d.inertia.xx * 2.0,
            yy: d.inertia.yy * 2.0,
            ..d.inertia
        },
        ..d.clone()
    };
    let lag = |l: f64| Vehicle {
        moment_lag: l,
        ..d.clone()
    };
    vec![
        ("built-in", d.clone()),
        ("inertia x2", heavy),
        ("lag 10 ms", lag(0.01)),
        ("lag 40 ms", lag(0.04)),
        ("lag 60 ms", lag(0.06)),
    ]
}

/// Flown mean J_r over the doublets (with `tail` s after each) and the peak |u|.
fn fly(v: &Vehicle, g: &Gains, mo: &ReferenceModel, tail: f64) -> (f64, f64) {
    let Ok(sig) = simulate_with(v, g, ControllerClass::Px4, &Experiment::doublet(), 1) else {
        return (f64::INFINITY, f64::INFINITY);
    };
    let ax = evaluate(&sig, mo, tail).unwrap();
    let peak = vrft::signals::Axis::BOTH
        .iter()
        .flat_map(|a| sig.get(a.cmd()).iter())
        .fold(0.0f64, |p, x| p.max(x.abs()));
    (ax.iter().map(|a| a.j_r).sum::<f64>() / 2.0, peak)
}

fn seeds() -> Vec<u64> {
    let arg = std::env::args().nth(1).unwrap_or_else(|| "1-3".into());
    match arg.split_once('-') {
        Some((a, b)) => (a.parse().unwrap()..=b.parse().unwrap()).collect(),
        None => arg.split(',').map(|x| x.parse().unwrap()).collect(),
    }
}

fn main() {
    let base = Baseline {
        gains: Gains::baseline(),
        class: ControllerClass::Px4,
    };
    let opts = TuneOptions::default();
    let mut misses = 0;
    println!("vehicle     seed  admissible  chosen                                     J_r/base  tail/base  peak|u|  predicted J_r  flown J_r  time");
    for (name, v) in vehicles() {
        for seed in seeds() {
            let s = simulate(&v, &Gains::baseline(), &Experiment::prbs(), seed).unwrap();
            let t = Instant::now();
            let j = tune_judged(&s, &opts, &Selection::Choose(Grid::default()), Some(base));
            let secs = t.elapsed().as_secs_f64();
            let Ok(j) = j else {
                println!("{name:<11} {seed:>4}  tune failed");
                misses += 1;
                continue;
            };
            let c = j.choice.clone().unwrap();
            let chosen = c.chosen.clone().unwrap_or_else(|| "none".into());
            let Some(g) = j.result.gains.to_gains() else {
                println!("{name:<11} {seed:>4}  outer loop undefined");
                misses += 1;
                continue;
            };
            let positive = [g.outer_p, g.inner_p, g.inner_i]
                .iter()
                .all(|m| m[(0, 0)] > 0.0 && m[(1, 1)] > 0.0)
                && g.inner_d[(0, 0)] >= 0.0
                && g.inner_d[(1, 1)] >= 0.0;
            let mo = &j.result.outer;
            let (jr, peak) = fly(&v, &g, mo, 0.0);
            let (jr_b, _) = fly(&v, &Gains::baseline(), mo, 0.0);
            let (tail, _) = fly(&v, &g, mo, 1.0);
            let (tail_b, _) = fly(&v, &Gains::baseline(), mo, 1.0);
            let pred = j.prediction.as_ref().map_or(f64::NAN, |p| p.j_r());
            let ok = j.failed.is_empty()
                && positive
                && jr <= 0.9 * jr_b
                && tail < tail_b
                && peak < 0.999;
            misses += usize::from(!ok);
            println!(
                "{name:<11} {seed:>4}  {:>4} of {:<3} {chosen:<42} {:>8.3}  {:>9.3}  {peak:>7.3}  {pred:>13.4}  {jr:>9.4}  {secs:.2} s{}",
                c.admissible,
                c.candidates,
                jr / jr_b,
                tail / tail_b,
                if ok { "" } else { "  MISS" }
            );
        }
    }
    println!("{misses} run(s) missed a requirement");
    if misses > 0 {
        std::process::exit(1);
    }
}
