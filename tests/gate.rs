//! The safety gate and the choice (issue 15 items 3, 4 and 7): gains that diverge, or with a
//! negative D, exit 1 and write nothing; `--allow-unsafe` writes them with the failed checks in
//! the file; the default `tune` chooses admissible models that, flown in the simulator, beat the
//! baseline (the prediction against the simulator on manual pairs is in tests/predict.rs).

mod common;

use common::{sim_prbs, text, vrft};
use std::path::{Path, PathBuf};

use vrft::predict::choose::Context;
use vrft::predict::{choose, plant, predict, Grid};
use vrft::signals::Signals;
use vrft::sim::validation::validate;
use vrft::sim::{simulate, simulate_with, Experiment, Vehicle};
use vrft::vrft::cascade::Prepared;
use vrft::vrft::{ControllerClass, Gains, ReferenceModel, TuneOptions};

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vrft-gate-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn sim(d: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let f = d.join(name);
    sim_prbs(&f, extra);
    f
}

#[test]
fn diverging_gains_exit_1_and_write_nothing_unless_allow_unsafe() {
    let d = tmpdir("div");
    let id = sim(&d, "id.csv", &[]);
    let out = d.join("div.params");
    let base = [
        "--mimo", "--inner", "10,0.7,0", "--outer", "4,0.8,0", "--params", "px4", "-o",
    ];
    let mut args = vec!["tune", s(&id)];
    args.extend_from_slice(&base);
    args.push(s(&out));
    let o = vrft(&args);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!out.exists(), "a refused tune wrote {}", out.display());
    assert!(
        err.contains("predicted unstable") && err.contains("is negative"),
        "{err}"
    );
    assert!(
        err.contains("identified motor lag is 2"),
        "advice from the data: {err}"
    );
    args.push("--allow-unsafe");
    let o = vrft(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let file = std::fs::read_to_string(&out).unwrap();
    assert!(
        file.contains("UNSAFE (written with --allow-unsafe)"),
        "{file}"
    );
    assert!(file.contains("predicted unstable"), "{file}");
}

#[test]
fn negative_d_and_an_undefined_outer_loop_exit_1_in_ardupilot_form() {
    let d = tmpdir("ap");
    let bin = sim(&d, "id.bin", &["--controller", "ardupilot"]);
    let out = d.join("ap.param");
    let manual = [
        "tune",
        s(&bin),
        "--siso",
        "--inner",
        "20,0.4",
        "--outer",
        "10,0.7",
    ];
    let mut args = [&manual[..], &["--params", "ardupilot", "-o", s(&out)]].concat();
    let o = vrft(&args);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!out.exists());
    assert!(err.contains("safety check"), "{err}");
    args.push("--allow-unsafe");
    let o = vrft(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(std::fs::read_to_string(&out).unwrap().contains("UNSAFE"));
    // the JSON records the failed checks too
    let args = [&manual[..], &["--allow-unsafe", "--format", "json"]].concat();
    let o = vrft(&args);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["checks"]["fly"], false);
    assert_eq!(v["checks"]["allow_unsafe"], true);
    assert!(!v["checks"]["failed"].as_array().unwrap().is_empty());
}

fn prbs(v: &Vehicle, seed: u64) -> Signals {
    simulate(v, &Gains::baseline(), &Experiment::prbs(), seed).unwrap()
}

/// The default tune (the choice) of a simulated flight, flown with `validate`.
fn choose_and_fly(v: &Vehicle, seed: u64) -> (f64, f64, f64, f64, Gains) {
    let s = prbs(v, seed);
    let opts = TuneOptions::default();
    let prepared = Prepared::new(&s, &opts).unwrap();
    let m = plant::fit(&s, prepared.windows(), 50, opts.instrument).unwrap();
    let mo10 = ReferenceModel::second_order(10.0, 0.7, 0, s.ts).unwrap();
    let base = predict(&m, &Gains::baseline(), ControllerClass::Px4, &mo10, 40);
    let cx = Context {
        plant: Some(&m),
        plant_error: None,
        baseline: Some(&base),
        logged: Some(&Gains::baseline()),
    };
    let c = choose(&prepared, &Grid::default(), &cx).unwrap();
    let ch = &c.candidates[c.chosen.expect("an admissible candidate")];
    let g = ch.result.gains.to_gains().unwrap();
    for m in [g.inner_p, g.inner_i, g.outer_p] {
        assert!(m[(0, 0)] > 0.0 && m[(1, 1)] > 0.0, "{}", ch.label());
    }
    assert!(g.inner_d[(0, 0)] >= 0.0 && g.inner_d[(1, 1)] >= 0.0);
    let mi = ReferenceModel::second_order(20.0, 0.4, 0, s.ts).unwrap();
    let mo = &ch.result.outer;
    let fly = |g: &Gains, tail: f64| {
        let sig = simulate_with(v, g, ControllerClass::Px4, &Experiment::doublet(), 1).unwrap();
        let ax = vrft::vrft::eval::evaluate(&sig, mo, tail).unwrap();
        let peak = vrft::signals::Axis::BOTH
            .iter()
            .flat_map(|a| sig.get(a.cmd()).iter())
            .fold(0.0f64, |p, x| p.max(x.abs()));
        (ax.iter().map(|a| a.j_r).sum::<f64>() / 2.0, peak)
    };
    let _ = validate("t", v, &g, ControllerClass::Px4, &mi, mo, 1).unwrap();
    let (jr, peak) = fly(&g, 0.0);
    let (jr_b, _) = fly(&Gains::baseline(), 0.0);
    let (tail, _) = fly(&g, 1.0);
    let (tail_b, _) = fly(&Gains::baseline(), 1.0);
    assert!(peak < 0.999, "saturated: {peak}");
    (jr / jr_b, tail / tail_b, ch.j_r(), jr, g)
}

#[test]
fn the_default_tune_beats_the_baseline_on_five_vehicles() {
    // a subset in the suite (seed 1 of each vehicle, and seed 3 of the 40 ms motor lag, the
    // closest to the 10 % bar: 0.894); the full sweep, seeds 1-3 (15 of 15 pass), is `cargo run
    // --release --example sweep_choice` (docs/benchmarks.md)
    let mut vehicles = vec![Vehicle::default()];
    let mut heavy = Vehicle::default();
    heavy.inertia = vrft::sim::Inertia {
        xx: heavy.inertia.xx * 2.0,
        yy: heavy.inertia.yy * 2.0,
        ..heavy.inertia
    };
    vehicles.push(heavy);
    for lag in [0.01, 0.04, 0.06] {
        vehicles.push(Vehicle {
            moment_lag: lag,
            ..Vehicle::default()
        });
    }
    let lag40 = vehicles[3].clone();
    let runs = vehicles.iter().map(|v| (v, 1)).chain([(&lag40, 3)]);
    for (i, (v, seed)) in runs.enumerate() {
        let (jr, tail, predicted, flown, _) = choose_and_fly(v, seed);
        assert!(
            jr <= 0.9,
            "vehicle {i}: flown J_r {jr:.3} of the baseline's"
        );
        assert!(
            tail < 1.0,
            "vehicle {i}: J_r_tail {tail:.3} of the baseline's"
        );
        assert!(
            (predicted - flown).abs() < 0.1 * flown,
            "vehicle {i}: predicted {predicted} flown {flown}"
        );
    }
}

#[test]
fn the_default_tune_in_ardupilot_form_is_admissible_and_flies_better() {
    // the ArduPilot form differentiates the error, so the baseline kicks at each set-point step
    // (predicted peak |u| 4.6, flown clipped at the limit); its linear prediction is no bar for
    // J_r_tail, the safety checks still apply (METHOD §13, docs/method.md)
    let v = Vehicle::default();
    let ap = ControllerClass::Ardupilot;
    let s = simulate_with(&v, &Gains::baseline(), ap, &Experiment::prbs(), 1).unwrap();
    let opts = TuneOptions {
        controller: ap,
        ..TuneOptions::default()
    };
    let base = vrft::predict::judge::Baseline {
        gains: Gains::baseline(),
        class: ap,
    };
    let j = vrft::predict::judge::tune_judged(
        &s,
        &opts,
        &vrft::predict::judge::Selection::Choose(Grid::default()),
        Some(base),
    )
    .unwrap();
    assert!(j.failed.is_empty(), "{:?}", j.failed);
    let b = j.baseline.as_ref().unwrap();
    assert!(b.peak_u() > 1.0, "the baseline's kick: {}", b.peak_u());
    let g = j.result.gains.to_gains().unwrap();
    for m in [g.outer_p, g.inner_p, g.inner_i, g.inner_d] {
        assert!(m[(0, 0)] > 0.0 && m[(1, 1)] > 0.0, "{g:?}");
    }
    let (mi, mo) = (&j.result.inner, &j.result.outer);
    let tuned = validate("tuned", &v, &g, ap, mi, mo, 1).unwrap();
    let baseline = validate("baseline", &v, &Gains::baseline(), ap, mi, mo, 1).unwrap();
    let jr =
        |x: &vrft::sim::validation::Validation| x.axes.iter().map(|a| a.j_r).sum::<f64>() / 2.0;
    assert_eq!(tuned.saturated_samples, [0, 0], "the tuned gains saturate");
    assert!(baseline.saturated_samples.iter().sum::<usize>() > 0);
    assert!(
        jr(&tuned) < 0.97 * jr(&baseline),
        "flown J_r tuned {} baseline {}",
        jr(&tuned),
        jr(&baseline)
    );
    let predicted = j.prediction.as_ref().unwrap().j_r();
    eprintln!(
        "ArduPilot form: chosen {:?}, flown J_r {} (baseline {}), predicted {predicted}",
        j.choice.as_ref().and_then(|c| c.chosen.clone()),
        jr(&tuned),
        jr(&baseline)
    );
    assert!((predicted - jr(&tuned)).abs() < 0.05 * jr(&tuned));
}
