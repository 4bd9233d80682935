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

/// The roll loop of a noise-free record from a plant for which C* (SISO) is exactly ideal for
/// M_i = (20, 0.4), M_o = (10, 0.7), moved onto the yaw channels (heading wrapped, starting near π).
fn yaw_record() -> Signals {
    let setup = common::ExactSetup::new(common::cstar_siso(), 0);
    let s = common::exact_plant_data(&setup);
    common::as_yaw(&s, 3.0)
}

fn yaw_opts(inner: (f64, f64), outer: (f64, f64)) -> TuneOptions {
    use vrft::vrft::ReferenceSpec::SecondOrder;
    TuneOptions {
        mode: vrft::vrft::Mode::Siso,
        inner: SecondOrder {
            omega: inner.0,
            zeta: inner.1,
            delay: 0,
        },
        outer: SecondOrder {
            omega: outer.0,
            zeta: outer.1,
            delay: 0,
        },
        ..TuneOptions::default()
    }
}

/// The yaw gate: the achieved loop as the yaw models gives C* and passes every check; a yaw
/// model far faster than the plant allows fails checks, and its refusal names them as yaw's.
#[test]
fn an_unsafe_yaw_result_is_refused_and_a_safe_one_passes() {
    use vrft::predict::judge::Selection;
    use vrft::predict::yaw::tune_yaw;
    let s = yaw_record();
    let w = vrft::window::excitation::find_yaw(&s);
    let safe = tune_yaw(
        &s,
        &yaw_opts((20.0, 0.4), (10.0, 0.7)),
        &w,
        &Selection::Manual,
        None,
    )
    .unwrap();
    assert!(safe.failed.is_empty(), "{:?}", safe.failed);
    assert!(safe.refusal().is_none());
    let p = safe.prediction.as_ref().expect("a prediction");
    assert!(p.margins.stable && p.margins.gain_margin >= 2.5, "{p:?}");
    let ci = p.j_r_interval.expect("a J_r interval");
    assert!(
        ci[0] <= p.j_r() && p.j_r() <= ci[1],
        "{ci:?} around {}",
        p.j_r()
    );
    let iv = safe.result.intervals.as_ref().expect("intervals");
    assert!((0..4).all(|k| iv.half_width(k).is_finite()));
    // noise-free data from the ideal plant: on the identified (second-order) yaw plant the
    // predicted heading follows M_o far more closely than the set-point's steps (measured on
    // the yaw doublet: J_M / J_r = 0.06)
    let d = p.doublet.expect("a doublet");
    assert!(d.j_m < 0.1 * d.j_r, "J_M {} against J_r {}", d.j_m, d.j_r);
    let unsafe_ = tune_yaw(
        &s,
        &yaw_opts((150.0, 0.3), (60.0, 0.3)),
        &w,
        &Selection::Manual,
        None,
    )
    .unwrap();
    assert!(!unsafe_.failed.is_empty(), "the fast yaw models pass");
    let why = unsafe_.refusal().expect("a refusal");
    assert!(why.contains("  - yaw: "), "{why}");
    // the choice on the yaw grid picks an admissible candidate on the same data
    let chosen = tune_yaw(
        &s,
        &yaw_opts((20.0, 0.4), (10.0, 0.7)),
        &w,
        &Selection::Choose(vrft::predict::yaw::yaw_grid()),
        None,
    )
    .unwrap();
    let c = chosen.choice.as_ref().expect("a choice");
    assert!(c.admissible > 0 && c.chosen.is_some(), "{c:?}");
    assert!(chosen.failed.is_empty(), "{:?}", chosen.failed);
}

/// J_r of the yaw doublet flown with `yaw` on `v` (roll and pitch on the baseline): the mean of
/// the squared wrapped heading error over the yaw segment, rad².
fn yaw_doublet_j_r(v: &Vehicle, yaw: vrft::vrft::controller::YawGains) -> f64 {
    use vrft::signals::{angle_error, Channel as C};
    use vrft::sim::{experiment_rng, simulate_autopilot, Autopilot};
    let exp = Experiment::doublet().with_yaw();
    let inputs = exp.inputs(v.ts, &mut experiment_rng(1)).unwrap();
    let ap = Autopilot {
        yaw,
        ..Autopilot::new(Gains::baseline(), ControllerClass::Px4)
    };
    let s = simulate_autopilot(v, &ap, &inputs, exp.start_time, 1).unwrap();
    let seg = inputs.yaw_segment.expect("a yaw segment");
    let (y, sp) = (s.get(C::Yaw), s.get(C::YawSp));
    let r = seg.start..seg.start + seg.len;
    r.clone()
        .map(|k| angle_error(sp[k], y[k]).powi(2))
        .sum::<f64>()
        / r.len() as f64
}

/// A PRBS flight with yaw excitation on the untuned yaw baseline; the default yaw tune (the
/// choice on the yaw grid, judged against that baseline) passes every check with positive
/// gains, and its gains, flown in the simulator's yaw doublet, track the heading better than
/// the baseline (J_r).
#[test]
fn the_default_yaw_tune_flies_the_yaw_doublet_better_than_the_baseline() {
    use vrft::predict::judge::Selection;
    use vrft::predict::yaw::{tune_yaw, yaw_grid};
    use vrft::sim::{experiment_rng, simulate_autopilot, Autopilot};
    use vrft::vrft::controller::YawGains;
    let v = Vehicle::default();
    let exp = Experiment::prbs().with_yaw();
    let inputs = exp.inputs(v.ts, &mut experiment_rng(3)).unwrap();
    let ap = Autopilot::new(Gains::baseline(), ControllerClass::Px4);
    assert_eq!(ap.yaw, YawGains::baseline());
    let s = simulate_autopilot(&v, &ap, &inputs, exp.start_time, 3).unwrap();
    let w = vrft::window::excitation::find_yaw(&s);
    assert_eq!(w.len(), 1, "one yaw window");
    let opts = TuneOptions {
        mode: vrft::vrft::Mode::Siso,
        ..TuneOptions::default()
    };
    let j = tune_yaw(&s, &opts, &w, &Selection::Choose(yaw_grid()), Some(ap.yaw)).unwrap();
    assert!(j.failed.is_empty(), "{:?}", j.failed);
    let g = j
        .result
        .gains
        .to_gains()
        .expect("the yaw outer loop is defined");
    assert!(
        g.outer_p > 0.0 && g.inner_p > 0.0 && g.inner_i > 0.0 && g.inner_d >= 0.0,
        "{g:?}"
    );
    let (tuned, base) = (
        yaw_doublet_j_r(&v, g),
        yaw_doublet_j_r(&v, YawGains::baseline()),
    );
    assert!(
        tuned < base,
        "tuned yaw J_r {tuned:.4e} not below the baseline's {base:.4e} ({g:?})"
    );
    eprintln!("yaw doublet J_r: tuned {tuned:.4e}, baseline {base:.4e}, gains {g:?}");
}

/// Through the binary: a yaw model far faster than the yaw plant allows refuses the whole tune
/// (exit 1, no file, the yaw checks named); `--allow-unsafe` writes it with them; `--axes`
/// naming yaw on a flight without yaw excitation, or leaving out roll or pitch, is refused.
#[test]
fn an_unsafe_yaw_model_refuses_the_tune_unless_allow_unsafe() {
    let d = common::tmpdir("gate", "yaw");
    let id = d.join("id.csv");
    sim_prbs(&id, &["--axes", "roll,pitch,yaw"]);
    let out = d.join("yaw.params");
    let fast = [
        "tune",
        id.to_str().unwrap(),
        "--axes",
        "roll,pitch,yaw",
        "--yaw-inner",
        "150,0.3",
        "--yaw-outer",
        "60,0.3",
        "--params",
        "px4",
        "-o",
        out.to_str().unwrap(),
    ];
    let o = vrft(&fast);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!out.exists(), "a refused tune wrote {}", out.display());
    assert!(
        err.contains("  - yaw: ") && err.contains("--yaw-inner"),
        "{err}"
    );
    let o = vrft(&[&fast[..], &["--allow-unsafe"]].concat());
    assert!(o.status.success(), "{}", text(&o.stderr));
    let file = std::fs::read_to_string(&out).unwrap();
    assert!(
        file.contains("MC_YAWRATE_P") && file.contains("yaw: "),
        "{file}"
    );
    // yaw asked for where it was not excited; roll or pitch left out
    let pair = d.join("pair.csv");
    sim_prbs(&pair, &[]);
    let o = vrft(&["tune", pair.to_str().unwrap(), "--axes", "roll,pitch,yaw"]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("cannot tune yaw") && err.contains("yaw_exc"),
        "{err}"
    );
    let o = vrft(&["tune", id.to_str().unwrap(), "--axes", "yaw"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("roll and pitch are tuned together"));
}
