//! Diagnostic sweep: predicted against flown stability on manual pairs.
#[path = "../tests/common/flown.rs"]
mod flown;

use vrft::predict::{plant, predict};
use vrft::sim::{simulate, simulate_with, Experiment, Vehicle};
use vrft::vrft::cascade::Prepared;
use vrft::vrft::{ControllerClass, Gains, ReferenceSpec, TuneOptions};

fn main() {
    let v = Vehicle::default();
    let idv = if std::env::var("NOISELESS").is_ok() {
        Vehicle::noiseless()
    } else {
        Vehicle::default()
    };
    let seed: u64 = std::env::var("SEED")
        .ok()
        .and_then(|x| x.parse().ok())
        .unwrap_or(2);
    let only: Option<Vec<f64>> = std::env::var("PAIR")
        .ok()
        .map(|x| x.split(',').map(|y| y.parse().unwrap()).collect());
    let s = simulate(&idv, &Gains::baseline(), &Experiment::prbs(), seed).unwrap();
    let mut opts = TuneOptions::default();
    let prepared = Prepared::new(&s, &opts).unwrap();
    let m = plant::fit(&s, prepared.windows(), 50, opts.instrument).unwrap();
    let ids = simulate(&v, &Gains::baseline(), &Experiment::prbs(), seed).unwrap();
    let s = if std::env::var("TUNE_NOISY").is_ok() {
        ids
    } else {
        s
    };
    let t0 = std::time::Instant::now();
    for wi in [10.0, 15.0, 20.0, 30.0, 40.0, 60.0] {
        for zi in [0.4, 0.7, 1.0] {
            for di in [0, 1] {
                for wo in [4.0, 7.0, 10.0, 15.0, 20.0] {
                    for zo in [0.7, 1.0] {
                        if let Some(o) = &only {
                            if o[..] != [wi, zi, di as f64, wo, zo] {
                                continue;
                            }
                        }
                        opts.inner = ReferenceSpec::SecondOrder {
                            omega: wi,
                            zeta: zi,
                            delay: di,
                        };
                        opts.outer = ReferenceSpec::SecondOrder {
                            omega: wo,
                            zeta: zo,
                            delay: 0,
                        };
                        let Ok(r) = vrft::vrft::tune(&s, &opts) else {
                            continue;
                        };
                        let Some(g) = r.gains.to_gains() else {
                            continue;
                        };
                        let p = predict(&m, &g, ControllerClass::Px4, &r.outer, 0);
                        let sim =
                            simulate_with(&v, &g, ControllerClass::Px4, &Experiment::doublet(), 1);
                        let old = sim.as_ref().is_ok_and(|x| {
                            let n = x.len();
                            let y = x.get(vrft::signals::Channel::Roll);
                            y[n - 250..].iter().all(|a| a.abs() < 0.2)
                        });
                        let f = flown::free_response(&v, &g, ControllerClass::Px4, 1.0);
                        let flag = if f.stable != p.margins.stable {
                            "MISS"
                        } else {
                            ""
                        };
                        let t = std::time::Instant::now();
                        let gm = if f.stable && std::env::var("GM").is_ok() {
                            flown::gain_margin(&v, &g, ControllerClass::Px4)
                        } else {
                            0.0
                        };
                        println!(
                            "{wi} {zi} {di} {wo} {zo}: rho_pred {:.5} old {old} free {} rho_sim {:?} gm_pred {:.3} gm_sim {gm:.3} {:.3}s {flag}",
                            p.margins.rho, f.stable, f.rho, p.margins.gain_margin, t.elapsed().as_secs_f64()
                        );
                    }
                }
            }
        }
    }
    eprintln!("{:.1} s", t0.elapsed().as_secs_f64());
}
