//! Measurement (docs/method.md, "Measured prediction accuracy"): the prediction of METHOD §12
//! against the simulator on 360 manual reference pairs, tuned on the built-in vehicle's PRBS
//! flight of each seed given: stable/unstable agreement (the simulator's verdict from its
//! noise-free free response, `tests/common/flown.rs`), |ρ_pred − ρ_sim|, the gain margin within
//! 10 % (the simulator's by bisection on the moment effectiveness), and J_r within 10 % on the
//! doublets where nothing saturates.
//! Run: `cargo run --release --example predict_accuracy -- 1 2 3` (seeds; default 1).
#[path = "../tests/common/flown.rs"]
mod flown;

use vrft::signals::Channel;
use vrft::sim::{simulate, simulate_with, Experiment, Vehicle};
use vrft::vrft::{ControllerClass, Gains};

fn main() {
    let seeds: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let v = Vehicle::default();
    for seed in if seeds.is_empty() { vec![1] } else { seeds } {
        let t0 = std::time::Instant::now();
        let s = simulate(&v, &Gains::baseline(), &Experiment::prbs(), seed).unwrap();
        let checks = flown::sweep(&s, &v, &flown::manual_pairs());
        let (mut agree, mut drho, mut gm_n, mut gm_ok, mut jr_n, mut jr_ok) =
            (0, 0.0f64, 0, 0, 0, 0);
        for c in &checks {
            let p = &c.predicted;
            if p.margins.stable == c.flown.stable {
                agree += 1;
            } else {
                println!(
                    "seed {seed} {}: predicted ρ {:.5}, flown ρ {:?}",
                    c.label, p.margins.rho, c.flown.rho
                );
            }
            if let Some(r) = c.flown.rho.filter(|r| *r > 0.0) {
                drho = drho.max((r - p.margins.rho).abs());
            }
            if !(p.margins.stable && c.flown.stable) {
                continue;
            }
            let gm = flown::gain_margin(&v, &c.gains, ControllerClass::Px4);
            gm_n += 1;
            gm_ok += usize::from((p.margins.gain_margin - gm).abs() <= 0.1 * gm);
            let sig = simulate_with(
                &v,
                &c.gains,
                ControllerClass::Px4,
                &Experiment::doublet(),
                1,
            );
            if let Ok(sig) = sig {
                let peak = [Channel::RollCmd, Channel::PitchCmd]
                    .iter()
                    .flat_map(|ch| sig.get(*ch).iter())
                    .fold(0.0f64, |a, x| a.max(x.abs()));
                if peak < 0.999 {
                    let ax = vrft::vrft::eval::evaluate(&sig, &c.outer, 0.0).unwrap();
                    let flown = ax.iter().map(|a| a.j_r).sum::<f64>() / 2.0;
                    jr_n += 1;
                    jr_ok += usize::from((p.j_r() - flown).abs() < 0.1 * flown);
                }
            }
        }
        println!(
            "seed {seed}: {} pairs, stable/unstable agree {agree}; max |ρ_pred − ρ_sim| {drho:.1e}; GM within 10 % {gm_ok} of {gm_n}; J_r within 10 % {jr_ok} of {jr_n} (unsaturated); {:.0} s",
            checks.len(),
            t0.elapsed().as_secs_f64()
        );
    }
}
