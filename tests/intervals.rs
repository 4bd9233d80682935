//! How sure each gain is (issue 18, METHOD §14), on flights generated in-process with the
//! simulator (`vrft sim --experiment prbs`, seeds 1-20): 20-seed coverage of the diagonal
//! intervals, the collapse of the intervals on a noise-free flight with exact recovery, the outer
//! cross terms dropped on a vehicle without roll/pitch coupling, and `--cross-terms all` as the
//! paper's full estimate.

mod common;

use common::*;
use vrft::signals::Axis;
use vrft::sim::validation::validate;
use vrft::sim::{simulate, Experiment, Vehicle};
use vrft::vrft::intervals::MATRICES;
use vrft::vrft::{
    tune, ControllerClass, CrossTerms, Gains, Initial, Mode, ReferenceModel, TuneOptions,
    TuneResult,
};

const SEEDS: std::ops::RangeInclusive<u64> = 1..=20;

fn tuned(vehicle: &Vehicle, seed: u64, mode: Mode, cross: CrossTerms) -> TuneResult {
    let s = simulate(vehicle, &Gains::baseline(), &Experiment::prbs(), seed).unwrap();
    let opts = TuneOptions {
        mode,
        cross_terms: cross,
        ..TuneOptions::default()
    };
    tune(&s, &opts).unwrap()
}

/// Gain k of g = [vec K_P^I; vec K_I^I; vec K_D^I; vec K_P^O].
fn gain(r: &TuneResult, k: usize) -> f64 {
    let g = &r.gains;
    let m = [Some(g.inner_p), Some(g.inner_i), Some(g.inner_d), g.outer_p][k / 4].unwrap();
    m[((k % 4) % 2, (k % 4) / 2)]
}

fn half_width(r: &TuneResult, k: usize) -> f64 {
    r.intervals.as_ref().expect("intervals").half_width(k)
}

/// The diagonal gains' indices in g: K(roll, roll) and K(pitch, pitch) of each matrix.
const DIAGONAL: [usize; 8] = [0, 3, 4, 7, 8, 11, 12, 15];

#[test]
fn each_diagonal_interval_covers_the_20_seed_mean_in_17_of_20() {
    let v = Vehicle::default();
    for mode in [Mode::Siso, Mode::Mimo] {
        let runs: Vec<TuneResult> = SEEDS.map(|s| tuned(&v, s, mode, CrossTerms::All)).collect();
        for k in DIAGONAL {
            let mean = runs.iter().map(|r| gain(r, k)).sum::<f64>() / runs.len() as f64;
            let covered = runs
                .iter()
                .filter(|r| (gain(r, k) - mean).abs() <= half_width(r, k))
                .count();
            let sd = (runs
                .iter()
                .map(|r| (gain(r, k) - mean).powi(2))
                .sum::<f64>()
                / 19.0)
                .sqrt();
            let hw = runs.iter().map(|r| half_width(r, k)).sum::<f64>() / 20.0;
            eprintln!(
                "{mode:?} {}[{k}]: mean {mean:.4e}, spread {sd:.2e}, mean half-width/1.96 {:.2e}, covers {covered}/20",
                MATRICES[k / 4],
                hw / 1.96
            );
            assert!(
                (17..=20).contains(&covered),
                "{mode:?} gain {k}: {covered} of 20"
            );
            // not vacuous: an interval far wider than the spread would also cover
            assert!(
                hw / 1.96 < 2.5 * sd,
                "{mode:?} gain {k}: {hw} vs spread {sd}"
            );
        }
    }
}

#[test]
fn on_a_noise_free_flight_the_intervals_collapse_and_recovery_is_exact() {
    for (mode, cstar) in [(Mode::Mimo, cstar_mimo()), (Mode::Siso, cstar_siso())] {
        let s = exact_plant_data(&ExactSetup::new(cstar, 0));
        let o = TuneOptions {
            mode,
            initial: Initial::Zero,
            ..TuneOptions::default()
        };
        let r = tune(&s, &o).unwrap();
        let g = r.gains.to_gains().unwrap();
        for (got, want) in [
            (g.inner_p, cstar.inner_p),
            (g.inner_i, cstar.inner_i),
            (g.inner_d, cstar.inner_d),
            (g.outer_p, cstar.outer_p),
        ] {
            assert!(rel_err(&got, &want) < 1e-6, "{mode:?}: {got} vs {want}");
        }
        for k in 0..16 {
            let (v, h) = (gain(&r, k), half_width(&r, k));
            assert!(
                h <= 1e-6 * v.abs().max(1e-3),
                "{mode:?} gain {k}: {v} ± {h}"
            );
        }
        // the same flight with noise has real intervals: the collapse is the data's
        let mut noisy = ExactSetup::new(cstar, 0);
        noisy.noise = (0.05, 0.005);
        let rn = tune(&exact_plant_data(&noisy), &o).unwrap();
        assert!(half_width(&rn, 0) > 1e-3 * gain(&rn, 0).abs(), "{mode:?}");
    }
}

/// The default vehicle with a diagonal inertia: roll and pitch do not couple at all.
fn uncoupled() -> Vehicle {
    let mut v = Vehicle::default();
    v.inertia.xy = 0.0;
    v.inertia.xz = 0.0;
    v.inertia.yz = 0.0;
    v
}

#[test]
fn without_coupling_the_default_mimo_drops_the_outer_cross_terms_and_flies_like_siso() {
    let v = uncoupled();
    let mi = ReferenceModel::second_order(20.0, 0.4, 0, v.ts).unwrap();
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, v.ts).unwrap();
    let coupling = |r: &TuneResult, seed: u64| {
        let g = r.gains.to_gains().unwrap();
        let val = validate("t", &v, &g, ControllerClass::Px4, &mi, &mo, seed).unwrap();
        Axis::BOTH.map(|ax| val.coupling(ax).unwrap())
    };
    let (mut dropped, mut all_dropped) = (0, 0);
    let (mut mimo_c, mut siso_c, mut all_c) = ([0.0; 2], [0.0; 2], [0.0; 2]);
    for seed in SEEDS {
        let mimo = tuned(&v, seed, Mode::Mimo, CrossTerms::Significant);
        let ct = mimo.cross_terms.as_ref().unwrap();
        dropped += ct.dropped.iter().filter(|n| n.starts_with("K_P^O")).count();
        let full = tuned(&v, seed, Mode::Mimo, CrossTerms::All);
        all_dropped += full.cross_terms.as_ref().unwrap().dropped.len();
        let siso = tuned(&v, seed, Mode::Siso, CrossTerms::Significant);
        for (acc, r) in [
            (&mut mimo_c, &mimo),
            (&mut siso_c, &siso),
            (&mut all_c, &full),
        ] {
            let c = coupling(r, seed);
            acc[0] += c[0] / 20.0;
            acc[1] += c[1] / 20.0;
        }
    }
    eprintln!(
        "outer cross terms dropped: {dropped}/40; coupling (rad, roll/pitch doublet) significant {mimo_c:?}, siso {siso_c:?}, all {all_c:?}"
    );
    assert!(dropped >= 34, "{dropped} of 40 outer cross terms dropped");
    assert_eq!(all_dropped, 0, "--cross-terms all drops nothing");
    for i in 0..2 {
        assert!(
            mimo_c[i] <= siso_c[i] * 1.02,
            "axis {i}: MIMO {} vs SISO {}",
            mimo_c[i],
            siso_c[i]
        );
    }
}

#[test]
fn cross_terms_all_keeps_every_term_and_significant_refits_without_the_dropped_ones() {
    let v = Vehicle::default();
    let all = tuned(&v, 3, Mode::Mimo, CrossTerms::All);
    let ct = all.cross_terms.as_ref().unwrap();
    assert_eq!((ct.kept.len(), ct.dropped.len()), (8, 0));
    let sig = tuned(&v, 3, Mode::Mimo, CrossTerms::Significant);
    let ct = sig.cross_terms.as_ref().unwrap();
    assert_eq!(ct.kept.len() + ct.dropped.len(), 8);
    // a dropped term is exactly 0 with a zero-width interval; a kept one excludes 0
    let names = |k: usize| {
        let axes = ["roll", "pitch"];
        format!(
            "{}[{}<-{}]",
            MATRICES[k / 4],
            axes[(k % 4) % 2],
            axes[(k % 4) / 2]
        )
    };
    for k in [1, 2, 5, 6, 9, 10, 13, 14] {
        let (v, h) = (gain(&sig, k), half_width(&sig, k));
        if ct.dropped.contains(&names(k)) {
            assert_eq!((v, h), (0.0, 0.0), "{}", names(k));
        } else {
            assert!(ct.kept.contains(&names(k)));
        }
    }
}

/// The judged manual tune (plant model, prediction with its J_r interval) of `s`.
fn judged(s: &vrft::signals::Signals, opts: &TuneOptions) -> vrft::predict::judge::Judged {
    use vrft::predict::judge::{tune_judged, Selection};
    tune_judged(s, opts, &Selection::Manual, None).unwrap()
}

fn predicted_j_r(j: &vrft::predict::judge::Judged) -> (f64, [f64; 2]) {
    let p = j.prediction.as_ref().expect("a prediction");
    (p.j_r(), p.j_r_interval.expect("a J_r interval"))
}

#[test]
fn the_predicted_j_r_interval_covers_the_20_seed_mean_in_17_of_20() {
    // the models the default tune chooses on this vehicle, given by hand so that every seed
    // predicts the same thing
    let opts = TuneOptions {
        inner: vrft::vrft::ReferenceSpec::SecondOrder {
            omega: 40.0,
            zeta: 0.7,
            delay: 0,
        },
        outer: vrft::vrft::ReferenceSpec::SecondOrder {
            omega: 5.0,
            zeta: 0.8,
            delay: 0,
        },
        ..TuneOptions::default()
    };
    let v = Vehicle::default();
    let runs: Vec<(f64, [f64; 2])> = SEEDS
        .map(|seed| {
            let s = simulate(&v, &Gains::baseline(), &Experiment::prbs(), seed).unwrap();
            predicted_j_r(&judged(&s, &opts))
        })
        .collect();
    let mean = runs.iter().map(|r| r.0).sum::<f64>() / 20.0;
    let sd = (runs.iter().map(|r| (r.0 - mean).powi(2)).sum::<f64>() / 19.0).sqrt();
    let covered = runs
        .iter()
        .filter(|(_, [lo, hi])| (*lo..=*hi).contains(&mean))
        .count();
    let hw = runs
        .iter()
        .map(|(_, [lo, hi])| (hi - lo) / 2.0)
        .sum::<f64>()
        / 20.0;
    eprintln!(
        "predicted J_r: mean {mean:.5}, spread {sd:.2e}, mean half-width/1.96 {:.2e}, covers {covered}/20",
        hw / 1.96
    );
    for (j, [lo, hi]) in &runs {
        assert!(
            lo < j && j < hi,
            "the interval is centred on the prediction"
        );
    }
    assert!((17..=20).contains(&covered), "{covered} of 20");
    // conservative, not vacuous: measured 5.2x the spread, all of it from K_P^O, whose
    // Newey-West interval is about 3.4x its 20-seed spread at ω_o = 5 (docs/method.md)
    assert!(hw > 0.0 && hw / 1.96 < 8.0 * sd, "{hw} vs spread {sd}");
}

#[test]
fn on_a_noise_free_flight_the_predicted_j_r_interval_collapses() {
    let o = TuneOptions {
        initial: Initial::Zero,
        ..TuneOptions::default()
    };
    let (j, [lo, hi]) = predicted_j_r(&judged(
        &exact_plant_data(&ExactSetup::new(cstar_mimo(), 0)),
        &o,
    ));
    assert!(hi - lo <= 1e-6 * j, "{j}: [{lo}, {hi}]");
    let mut noisy = ExactSetup::new(cstar_mimo(), 0);
    noisy.noise = (0.01, 0.001);
    let (j, [lo, hi]) = predicted_j_r(&judged(&exact_plant_data(&noisy), &o));
    assert!(
        hi - lo > 1e-4 * j,
        "with noise the interval is real: {j}: [{lo}, {hi}]"
    );
}

#[test]
fn the_cross_term_test_beside_the_outer_loop_gives_the_fits_of_one_after_the_other() {
    use vrft::sim::experiment::{ExperimentKind, Prbs};
    use vrft::vrft::cascade::Prepared;
    let bits = |m: &nalgebra::Matrix2<f64>| m.map(f64::to_bits);
    let mut dropped_inner = Vec::new();
    let long = Experiment::new(ExperimentKind::Prbs(Prbs {
        duration: 60.0,
        ..Prbs::default()
    }));
    for (v, seed, e) in [
        (Vehicle::default(), 1, &long),
        (uncoupled(), 1, &Experiment::prbs()),
    ] {
        let s = simulate(&v, &Gains::baseline(), e, seed).unwrap();
        let opts = TuneOptions::default();
        let mi = ReferenceModel::second_order(20.0, 0.4, 0, s.ts).unwrap();
        let mo = ReferenceModel::second_order(10.0, 0.7, 0, s.ts).unwrap();
        // one after the other, then side by side on a fresh Prepared (nothing kept)
        let p = Prepared::new(&s, &opts).unwrap();
        let inner = p.inner(&mi).unwrap();
        let outer = p.outer_loop(&inner, &mo).unwrap();
        let q = Prepared::new(&s, &opts).unwrap();
        let (inner2, outer2) = q.inner_and_outer(&mi, &mo, false).unwrap();
        for (a, b) in [
            (&inner.p, &inner2.p),
            (&inner.i, &inner2.i),
            (&inner.d, &inner2.d),
        ] {
            assert_eq!(bits(a), bits(b), "seed {seed}");
        }
        assert_eq!(inner.fixed, inner2.fixed, "seed {seed}");
        assert_eq!(
            bits(outer.p.as_ref().unwrap()),
            bits(outer2.p.as_ref().unwrap()),
            "seed {seed}"
        );
        assert_eq!(outer.fixed, outer2.fixed, "seed {seed}");
        dropped_inner.push(inner.fixed.iter().filter(|&&f| f).count());
    }
    eprintln!("inner cross terms dropped: {dropped_inner:?}");
    // both paths: the outer loop of the full fit kept, and made again on the tested fit
    assert_eq!(dropped_inner[0], 0);
    assert!(dropped_inner.iter().any(|&d| d > 0), "{dropped_inner:?}");
}
