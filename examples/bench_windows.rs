//! Benchmark (issue 9): the segment detectors on a long flight. Run:
//! `cargo run --release --example bench_windows`.
//!
//! The record (1e6 samples, 66.7 min at 250 Hz) is built in memory: set-points with a trim, slow
//! wander and stick noise, a 10° doublet on one axis every 8 s, and 20 s PRBS bursts on the moment
//! commands every 200 s over command noise. Timed (best of 3): the set-point manoeuvre detector,
//! the broadband detector, `vrft windows`' survey (both plus the logged-excitation windows) and
//! `vrft eval`'s detection plus scoring of every doublet.

mod common;

use common::uniform;

use std::time::Instant;

use vrft::signals::{Axis, Signals};
use vrft::vrft::eval::evaluate_flight;
use vrft::vrft::ReferenceModel;
use vrft::window::broadband::{self, BroadbandOptions};
use vrft::window::detect::{detect, DetectOptions};
use vrft::window::select::survey;

fn flight(n: usize) -> Signals {
    let ts = 0.004;
    let mut s = Signals::zeros(n, ts, 0.0);
    let mut rnd = uniform(3);
    for ax in Axis::BOTH {
        let a = ax.index() as f64;
        let trim = (1.5 - 3.5 * a).to_radians();
        let sp: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * ts;
                // a doublet every 8 s, roll and pitch alternating
                let phase = (t + 4.0 * a) % 16.0;
                let dbl = if (2.0..2.212).contains(&phase) {
                    10f64.to_radians()
                } else if (2.212..2.424).contains(&phase) {
                    -(10f64).to_radians()
                } else {
                    0.0
                };
                trim + (t / 11.0 + a).sin() * 1f64.to_radians() + dbl + 0.05f64.to_radians() * rnd()
            })
            .collect();
        let cmd: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * ts;
                let burst = (t + 100.0 * a) % 200.0 < 20.0;
                let prbs = if burst && (k / 14) % 3 != 1 {
                    0.15
                } else if burst {
                    -0.15
                } else {
                    0.0
                };
                0.02 + 0.02 * rnd() + prbs
            })
            .collect();
        *s.get_mut(ax.angle_sp()) = sp.clone();
        *s.get_mut(ax.angle()) = sp;
        *s.get_mut(ax.cmd()) = cmd;
    }
    s
}

fn best<T>(f: impl Fn() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..3 {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (best, out.expect("three runs"))
}

fn main() {
    let n = 1_000_000;
    let s = flight(n);
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, s.ts).expect("the default M_o");
    let (t_det, d) = best(|| detect(&s, &DetectOptions::default()));
    let (t_bb, (spans, _)) = best(|| broadband::find(&s, &BroadbandOptions::default()));
    let (t_sv, sv) = best(|| survey(&s, &[]));
    let (t_ev, e) = best(|| evaluate_flight(&s, &mo, &DetectOptions::default()));
    let e = e.expect("doublets to score");
    println!("{n} samples ({:.1} min at 250 Hz)", n as f64 * s.ts / 60.0);
    println!(
        "  detect (set-point manoeuvres): {:.3} s, {} manoeuvres, {} refused",
        t_det,
        d.manoeuvres.len(),
        d.rejected.len()
    );
    println!(
        "  broadband::find:               {:.3} s, {} spans",
        t_bb,
        spans.len()
    );
    println!(
        "  survey (vrft windows):         {:.3} s, {} spans found",
        t_sv,
        sv.found.len()
    );
    println!(
        "  evaluate_flight (vrft eval):   {:.3} s, {} doublets scored",
        t_ev,
        e.doublets.len()
    );
}
