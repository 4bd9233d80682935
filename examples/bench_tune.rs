//! Benchmark (issue 2, item 8): MIMO tuning on 5e5 samples, and how the cost grows with the
//! record length. Run: `cargo run --release --example bench_tune`.
//!
//! The record is a closed-loop flight of a linear 2x2 test plant with PRBS on both axes and
//! measurement noise, built in memory; only `vrft::vrft::tune` is timed (best of 5 runs).

mod common;

use common::uniform;

use std::time::Instant;

use nalgebra::Matrix2;
use vrft::signals::{Channel, Signals};
use vrft::vrft::{tune, CascadeController, ControllerClass, Gains, Mode, TuneOptions};

/// A damped 2x2 rate plant with cross-coupling, flown by the baseline cascade plus PRBS.
fn flight(n: usize) -> Signals {
    let ts = 0.004;
    let mut s = Signals::zeros(n, ts, 50.0);
    let mut ctl = CascadeController::new(Gains::baseline(), ts, ControllerClass::Px4);
    let mut rnd = uniform(42);
    let mut noise = uniform(7);
    let b = Matrix2::new(60.0, 6.0, -4.0, 55.0);
    let (mut rate, mut att) = (nalgebra::Vector2::zeros(), nalgebra::Vector2::zeros());
    let mut u = nalgebra::Vector2::zeros();
    let mut exc = nalgebra::Vector2::new(0.1, -0.1);
    for k in 0..n {
        // roll excited in the first half, pitch in the second: one window per axis
        if k % 7 == 0 {
            if rnd() > 0.0 {
                exc[0] = -exc[0];
            }
            if rnd() > 0.0 {
                exc[1] = -exc[1];
            }
        }
        let rate_m = rate + nalgebra::Vector2::new(noise(), noise()) * 0.02;
        let att_m = att + nalgebra::Vector2::new(noise(), noise()) * 0.002;
        let out = ctl.step(nalgebra::Vector2::zeros(), att_m, rate_m);
        let e = if k < n / 2 {
            nalgebra::Vector2::new(exc[0], 0.0)
        } else {
            nalgebra::Vector2::new(0.0, exc[1])
        };
        let cmd = out.u + e;
        for (c, v) in [
            (Channel::Roll, att_m[0]),
            (Channel::Pitch, att_m[1]),
            (Channel::RollRate, rate_m[0]),
            (Channel::PitchRate, rate_m[1]),
            (Channel::RollRateSp, out.rate_sp[0]),
            (Channel::PitchRateSp, out.rate_sp[1]),
            (Channel::RollCmd, cmd[0]),
            (Channel::PitchCmd, cmd[1]),
            (Channel::RollExc, e[0]),
            (Channel::PitchExc, e[1]),
        ] {
            s.get_mut(c)[k] = v;
        }
        // plant: first-order moment lag then rigid body with rate damping
        u += (cmd - u) * (ts / 0.02);
        let acc = b * u - rate * 2.0;
        att += rate * ts;
        rate += acc * ts;
    }
    s
}

fn time_tune(s: &Signals) -> f64 {
    let o = TuneOptions {
        mode: Mode::Mimo,
        ..TuneOptions::default()
    };
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        let r = tune(s, &o).expect("tune");
        best = best.min(t.elapsed().as_secs_f64());
        std::hint::black_box(r);
    }
    best
}

fn main() {
    println!("vrft tune --mimo, default options (instrument excitation, l = 10), best of 5");
    println!("{:>10} {:>12} {:>14}", "samples", "time (ms)", "ns/sample");
    for n in [62_500, 125_000, 250_000, 500_000, 1_000_000] {
        let s = flight(n);
        let t = time_tune(&s);
        println!("{n:>10} {:>12.1} {:>14.1}", t * 1e3, t * 1e9 / n as f64);
    }
}
