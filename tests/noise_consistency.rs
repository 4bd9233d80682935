//! Measurement noise on closed-loop data (issue 2, item 7; METHOD §6): with the excitation
//! instrument the error of the estimate falls as the record grows (consistent); with the input
//! instrument it does not (biased by the noise the controller feeds back).

mod common;

use common::*;
use vrft::vrft::{tune, Initial, Instrument, Mode, TuneOptions};

/// Mean over seeds of the largest entry-wise relative error of the inner P and I gains.
fn error(instrument: Instrument, n: usize, seeds: &[u64]) -> f64 {
    let cstar = cstar_mimo();
    let mut total = 0.0;
    for &seed in seeds {
        let mut setup = ExactSetup::new(cstar, 0);
        setup.n = n;
        setup.seed = seed;
        setup.noise = (0.05, 0.005);
        let s = exact_plant_data(&setup);
        let o = TuneOptions {
            mode: Mode::Mimo,
            instrument,
            initial: Initial::Zero,
            ..TuneOptions::default()
        };
        let r = tune(&s, &o).unwrap();
        let diag = |m: &nalgebra::Matrix2<f64>, w: &nalgebra::Matrix2<f64>| {
            ((m[(0, 0)] - w[(0, 0)]) / w[(0, 0)])
                .abs()
                .max(((m[(1, 1)] - w[(1, 1)]) / w[(1, 1)]).abs())
        };
        total += diag(&r.gains.inner_p, &cstar.inner_p).max(diag(&r.gains.inner_i, &cstar.inner_i));
    }
    total / seeds.len() as f64
}

#[test]
fn excitation_instrument_is_consistent_input_instrument_is_biased() {
    let seeds = [11, 12, 13];
    let (short, long) = (20_000, 320_000);
    let exc_short = error(Instrument::Excitation, short, &seeds);
    let exc_long = error(Instrument::Excitation, long, &seeds);
    let inp_short = error(Instrument::Input, short, &seeds);
    let inp_long = error(Instrument::Input, long, &seeds);
    eprintln!(
        "excitation: {exc_short:.4} -> {exc_long:.4}; input: {inp_short:.4} -> {inp_long:.4}"
    );
    // 16x the data: a consistent estimator's error falls by about 4x
    assert!(
        exc_long < 0.5 * exc_short,
        "excitation: {exc_short} -> {exc_long}"
    );
    // the biased one stays where it was
    assert!(
        inp_long > 0.6 * inp_short,
        "input: {inp_short} -> {inp_long}"
    );
    assert!(
        inp_long > 3.0 * exc_long,
        "input {inp_long} vs excitation {exc_long}"
    );
}
