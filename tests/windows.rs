//! Issue 9: finding the segments of real flights. Flights come from the simulator, flown by the
//! pilot model (trim, slow stick wander, stick noise, ramped steps) through scripted manoeuvres,
//! so the truth is known: the detector must find what was flown (spans within a few samples),
//! refuse what it should (a two-axis input, a saturated vehicle), and tuning from the detected
//! spans must match tuning from the true ones.

mod common;

use common::*;
use vrft::log::Marker;
use vrft::signals::{csv, Axis, Channel, Signals};
use vrft::sim::pilot::{Move, Pilot, Script, Scripted};
use vrft::sim::{simulate_inputs, Experiment, ExperimentKind, Inputs, Prbs, Rng, Vehicle};
use vrft::vrft::eval::evaluate_flight;
use vrft::vrft::{tune, ControllerClass, Gains, Instrument, Mode, ReferenceModel, TuneOptions};
use vrft::window::detect::{detect, DetectOptions, Shape};
use vrft::window::{doublet, select, Origin, Window};

const TS: f64 = 0.004;

fn fly(inputs: &Inputs, seed: u64) -> Signals {
    simulate_inputs(
        &Vehicle::default(),
        &Gains::baseline(),
        ControllerClass::Px4,
        inputs,
        50.0,
        seed,
    )
    .unwrap()
}

/// A script flown by the default pilot: the record and, per axis, the pilot's ramped manoeuvre
/// (the truth).
fn pilot_flight(script: &Script, seed: u64) -> (Signals, [Vec<f64>; 2]) {
    let mut inp = script.inputs(TS, &mut Rng::new(seed)).unwrap();
    let truth = Pilot::default().apply(&mut inp, TS, seed).unwrap();
    (fly(&inp, seed), truth)
}

/// Runs of non-zero samples of a truth signal, as (first, last).
fn truth_runs(x: &[f64]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut k = 0;
    while k < x.len() {
        if x[k] == 0.0 {
            k += 1;
            continue;
        }
        let a = k;
        while k < x.len() && x[k] != 0.0 {
            k += 1;
        }
        out.push((a, k - 1));
    }
    out
}

fn at(axis: Axis, t: f64, what: Move) -> Scripted {
    Scripted { axis, at: t, what }
}

fn deg(x: f64) -> f64 {
    x.to_radians()
}

#[test]
fn simulated_doublets_give_exactly_the_zero_set_point_segments() {
    for (amp, period) in [(5.0, 0.42), (10.0, 0.3), (22.5, 0.42), (15.0, 1.0)] {
        let mut e = Experiment::doublet();
        e.kind = ExperimentKind::Doublet(vrft::sim::Doublet {
            period,
            amplitude: deg(amp),
        });
        let s = vrft::sim::simulate(&Vehicle::default(), &Gains::baseline(), &e, 3).unwrap();
        let d = detect(&s, &DetectOptions::default());
        assert!(d.rejected.is_empty(), "{amp}° {period} s: {:?}", d.rejected);
        assert_eq!(d.manoeuvres.len(), 2);
        for m in &d.manoeuvres {
            let want = doublet::find_axis(&s, m.axis, 0.0).unwrap();
            assert_eq!(
                (m.first, m.last),
                (want.first, want.last),
                "{amp}° {period} s"
            );
            assert_eq!(m.shape, Shape::Doublet);
            assert_eq!(m.trim, 0.0);
            assert!((m.amplitude - deg(amp)).abs() < 1e-12);
            assert_eq!(m.confidence, 1.0);
        }
    }
}

#[test]
fn pilot_doublets_at_several_amplitudes_and_periods_are_found_and_scored() {
    let dbl = |period: f64, a: f64| Move::Doublet {
        period,
        amplitude: deg(a),
    };
    let script = Script {
        moves: vec![
            at(Axis::Roll, 3.0, dbl(0.42, 5.0)),
            at(Axis::Roll, 7.0, dbl(0.8, 10.0)),
            at(Axis::Roll, 11.0, dbl(0.3, 20.0)),
            at(Axis::Pitch, 15.0, dbl(0.42, 22.5)),
            at(Axis::Pitch, 19.0, dbl(0.6, 8.0)),
        ],
        duration: 23.0,
    };
    let (s, truth) = pilot_flight(&script, 11);
    let d = detect(&s, &DetectOptions::default());
    assert!(d.rejected.is_empty(), "{:?}", d.rejected);
    let mut want: Vec<(Axis, usize, usize)> = Vec::new();
    for ax in Axis::BOTH {
        for (a, b) in truth_runs(&truth[ax.index()]) {
            want.push((ax, a, b));
        }
    }
    assert_eq!(d.manoeuvres.len(), want.len(), "{:?}", d.manoeuvres);
    let amps = [5.0, 10.0, 20.0, 22.5, 8.0];
    let pilot = Pilot::default();
    for ((m, (ax, a, b)), amp) in d.manoeuvres.iter().zip(&want).zip(amps) {
        assert_eq!(m.axis, *ax);
        assert_eq!(m.shape, Shape::Doublet);
        // the segment within a few samples of the truth (a 10-sample ramp, 0.05° of noise)
        assert!(
            m.first.abs_diff(*a) <= 5 && m.last.abs_diff(*b) <= 5,
            "{ax:?} {amp}°: found {}..{}, flown {a}..{b}",
            m.first,
            m.last
        );
        assert!(
            (m.amplitude - deg(amp)).abs() < 0.05 * deg(amp),
            "{amp}°: {}",
            m.amplitude.to_degrees()
        );
        // the trim: the pilot's, within the wander
        let t = pilot.trim[ax.index()];
        assert!(
            (m.trim - t).abs() < pilot.wander * 1.01,
            "{} vs {}",
            m.trim,
            t
        );
        assert!(m.confidence > 0.8, "{}", m.confidence);
    }
    // eval: one row per doublet, the mean per axis
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, TS).unwrap();
    let e = evaluate_flight(&s, &mo, &DetectOptions::default()).unwrap();
    assert_eq!(e.doublets.len(), 5);
    let roll: Vec<f64> = e
        .doublets
        .iter()
        .filter(|x| x.axis == Axis::Roll)
        .map(|x| x.j_m)
        .collect();
    assert_eq!(roll.len(), 3);
    let mean = roll.iter().sum::<f64>() / 3.0;
    assert!((e.axes[0].j_m - mean).abs() <= 1e-15 * mean);
    // the trim is removed: the costs are those of the deviation. The same flight without the
    // pilot's trim and wander (noise kept) scores within a few per cent.
    let mut inp = script.inputs(TS, &mut Rng::new(11)).unwrap();
    let centred = Pilot {
        trim: [0.0, 0.0],
        wander: 0.0,
        ..Pilot::default()
    };
    centred.apply(&mut inp, TS, 11).unwrap();
    let s0 = fly(&inp, 11);
    let e0 = evaluate_flight(&s0, &mo, &DetectOptions::default()).unwrap();
    for (x, y) in e.doublets.iter().zip(&e0.doublets) {
        assert!(
            (x.j_r - y.j_r).abs() < 0.05 * y.j_r,
            "J_r with trim {} vs centred {}",
            x.j_r,
            y.j_r
        );
    }
}

#[test]
fn a_3211_and_a_pulse_are_classified() {
    let script = Script {
        moves: vec![
            at(
                Axis::Roll,
                2.0,
                Move::M3211 {
                    unit: 0.15,
                    amplitude: deg(6.0),
                },
            ),
            at(
                Axis::Pitch,
                6.0,
                Move::Pulse {
                    width: 0.5,
                    amplitude: deg(-8.0),
                },
            ),
        ],
        duration: 9.0,
    };
    let (s, truth) = pilot_flight(&script, 5);
    let d = detect(&s, &DetectOptions::default());
    assert!(d.rejected.is_empty(), "{:?}", d.rejected);
    assert_eq!(d.manoeuvres.len(), 2, "{:?}", d.manoeuvres);
    let (r, p) = (&d.manoeuvres[0], &d.manoeuvres[1]);
    assert_eq!((r.axis, r.shape), (Axis::Roll, Shape::M3211));
    assert_eq!((p.axis, p.shape), (Axis::Pitch, Shape::Pulse));
    for (m, t) in [(r, &truth[0]), (p, &truth[1])] {
        let (a, b) = truth_runs(t)[0];
        assert!(
            m.first.abs_diff(a) <= 5 && m.last.abs_diff(b) <= 5,
            "{m:?} vs {a}..{b}"
        );
    }
    assert!((r.amplitude - deg(6.0)).abs() < deg(0.3));
    assert!((p.amplitude - deg(8.0)).abs() < deg(0.3));
    // the pilot's 0.04 s ramp lengthens each manoeuvre by about its length
    assert!((r.period_s - 7.0 * 0.15).abs() < 0.06, "{}", r.period_s);
    assert!((p.period_s - 0.5).abs() < 0.06, "{}", p.period_s);
}

#[test]
fn a_two_axis_input_and_a_saturated_doublet_are_refused() {
    let dbl = |a: f64| Move::Doublet {
        period: 0.42,
        amplitude: deg(a),
    };
    let script = Script {
        moves: vec![
            at(Axis::Roll, 2.0, dbl(10.0)),
            at(Axis::Pitch, 2.05, dbl(10.0)),
            at(Axis::Roll, 6.0, dbl(45.0)),
            at(Axis::Pitch, 10.0, dbl(10.0)),
        ],
        duration: 13.0,
    };
    let (s, _) = pilot_flight(&script, 2);
    let d = detect(&s, &DetectOptions::default());
    // only the lone pitch doublet at 10 s survives
    assert_eq!(d.manoeuvres.len(), 1, "{:?}", d.manoeuvres);
    assert_eq!(d.manoeuvres[0].axis, Axis::Pitch);
    assert!((s.time_s[d.manoeuvres[0].first] - 60.0).abs() < 0.05);
    let two: Vec<_> = d
        .rejected
        .iter()
        .filter(|r| r.why.contains("two-axis"))
        .collect();
    assert_eq!(two.len(), 2, "{:?}", d.rejected);
    let sat: Vec<_> = d
        .rejected
        .iter()
        .filter(|r| r.why.contains("saturated"))
        .collect();
    assert_eq!(sat.len(), 1, "{:?}", d.rejected);
    assert_eq!(sat[0].axis, Some(Axis::Roll));
    assert!((s.time_s[sat[0].first] - 56.0).abs() < 0.05);
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, TS).unwrap();
    let e = evaluate_flight(&s, &mo, &DetectOptions::default()).unwrap();
    assert_eq!(e.axes.len(), 1);
    assert_eq!(e.rejected.len(), 3);
}

/// The paper's PRBS flight (10 s per axis) with the pilot holding the sticks, and the true
/// excitation segments.
/// The flown spans as windows.
fn truth_windows(truth: &[(Axis, usize, usize)]) -> Vec<Window> {
    truth
        .iter()
        .map(|&(ax, a, b)| Window {
            axis: Some(ax),
            first: a,
            last: b,
            source: "truth".into(),
        })
        .collect()
}

/// Tunes `s` on these windows with the plant input as the instrument.
fn tune_input(s: &Signals, mode: Mode, w: Vec<Window>) -> vrft::vrft::TuneResult {
    let opts = TuneOptions {
        mode,
        instrument: Instrument::Input,
        windows: Some(w),
        ..TuneOptions::default()
    };
    tune(s, &opts).unwrap()
}

fn prbs_flight(seed: u64) -> (Signals, Vec<(Axis, usize, usize)>) {
    let mut e = Experiment::prbs();
    e.kind = ExperimentKind::Prbs(Prbs {
        duration: 10.0,
        ..Prbs::default()
    });
    let mut inp = e.inputs(TS, &mut vrft::sim::experiment_rng(seed)).unwrap();
    Pilot::default().apply(&mut inp, TS, seed).unwrap();
    let truth = inp
        .segments
        .iter()
        .map(|g| (g.axis, g.start, g.start + g.len - 1))
        .collect();
    let s = simulate_inputs(
        &Vehicle::default(),
        &Gains::baseline(),
        ControllerClass::Px4,
        &inp,
        e.start_time,
        seed,
    )
    .unwrap();
    (s, truth)
}

fn zero_exc(s: &mut Signals) {
    for c in [Channel::RollExc, Channel::PitchExc] {
        s.get_mut(c).iter_mut().for_each(|v| *v = 0.0);
    }
}

fn gains_close(
    a: &vrft::vrft::TunedGains,
    b: &vrft::vrft::TunedGains,
    rtol: f64,
) -> Result<(), String> {
    let (a, b) = (
        a.to_gains().ok_or("a: no outer")?,
        b.to_gains().ok_or("b: no outer")?,
    );
    for (name, x, y) in [
        ("outer_p", a.outer_p, b.outer_p),
        ("inner_p", a.inner_p, b.inner_p),
        ("inner_i", a.inner_i, b.inner_i),
        ("inner_d", a.inner_d, b.inner_d),
    ] {
        for i in 0..2 {
            let err = (x[(i, i)] - y[(i, i)]).abs() / y[(i, i)].abs();
            if err > rtol {
                return Err(format!(
                    "{name}[{i}][{i}]: {} vs {} ({err:.2e})",
                    x[(i, i)],
                    y[(i, i)]
                ));
            }
        }
    }
    Ok(())
}

#[test]
fn excitation_windows_with_and_without_markers() {
    let (mut s, truth) = prbs_flight(4);
    // logged excitation: exactly METHOD §4's windows
    let sel = select(&s, &[], &[]).unwrap();
    assert_eq!(sel.origin, Origin::Excitation);
    let got: Vec<(Axis, usize, usize)> = sel
        .windows
        .iter()
        .map(|w| (w.axis.unwrap(), w.first, w.last))
        .collect();
    assert_eq!(got, truth);
    // PX4: no excitation logged, but markers
    zero_exc(&mut s);
    let markers: Vec<Marker> = truth
        .iter()
        .map(|&(ax, a, b)| Marker {
            axis: Some(ax),
            start_s: s.time_s[a],
            end_s: s.time_s[b],
            source: "autotune".into(),
        })
        .collect();
    let sel = select(&s, &markers, &[]).unwrap();
    assert_eq!(sel.origin, Origin::Marker);
    assert_eq!(sel.windows.len(), 2);
    assert_eq!(
        (sel.windows[1].first, sel.windows[1].last),
        (truth[1].1, truth[1].2)
    );
    assert_eq!(sel.instrument.name(), "input");
    // neither: the broadband spans of the command
    let sel = select(&s, &[], &[]).unwrap();
    assert_eq!(sel.origin, Origin::Broadband, "{:?}", sel.rejected);
    assert_eq!(sel.windows.len(), 2, "{:?}", sel.windows);
    for (w, &(ax, a, b)) in sel.windows.iter().zip(&truth) {
        assert_eq!(w.axis, Some(ax));
        assert!(
            w.first.abs_diff(a) <= 3 && w.last.abs_diff(b) <= 3,
            "{ax:?}: found {}..{}, flown {a}..{b}",
            w.first,
            w.last
        );
    }
    assert_eq!(sel.instrument.name(), "input");
    assert!(sel.instrument_warning.is_some());
    // tuning from the detected spans matches tuning from the true spans
    let true_windows = truth_windows(&truth);
    for mode in [Mode::Mimo, Mode::Siso] {
        let found = tune_input(&s, mode, sel.windows.clone());
        let want = tune_input(&s, mode, true_windows.clone());
        gains_close(&found.gains, &want.gains, 0.01).unwrap_or_else(|e| panic!("{mode:?}: {e}"));
    }
}

#[test]
fn siso_uses_each_axis_own_manual_windows() {
    let (s, truth) = prbs_flight(6);
    let t = |k: usize| s.time_s[k];
    let roll = format!("roll:{}:{}", t(truth[0].1), t(truth[0].2));
    let pitch = format!("pitch:{}:{}", t(truth[1].1), t(truth[1].2));
    // an extra pitch span (a second look at part of pitch's flight) changes pitch's gains,
    // never roll's
    let extra = format!("pitch:{}:{}", t(truth[1].1), t(truth[1].1 + 1500));
    let run = |spans: &[&String]| {
        let spans: Vec<String> = spans.iter().map(|x| x.to_string()).collect();
        let sel = select(&s, &[], &spans).unwrap();
        assert_eq!(sel.origin, Origin::Manual);
        tune(
            &s,
            &TuneOptions {
                mode: Mode::Siso,
                windows: Some(sel.windows),
                ..TuneOptions::default()
            },
        )
        .unwrap()
        .gains
    };
    let a = run(&[&roll, &pitch]);
    let b = run(&[&roll, &pitch, &extra]);
    assert_eq!(a.inner_p[(0, 0)], b.inner_p[(0, 0)]);
    assert_eq!(a.inner_i[(0, 0)], b.inner_i[(0, 0)]);
    // the outer loop's virtual signal runs the 2x2 inverse of the (diagonal) inner controller,
    // so pitch's gains reach roll's only through rounding
    let (x, y) = (a.outer_p.unwrap()[(0, 0)], b.outer_p.unwrap()[(0, 0)]);
    assert!((x - y).abs() < 1e-12 * y.abs(), "{x} vs {y}");
    assert_ne!(a.inner_p[(1, 1)], b.inner_p[(1, 1)]);
    // a span without an axis serves both axes: SISO tunes both from it
    let both = format!("{}:{}", t(truth[0].1), t(truth[1].2));
    let c = run(&[&both]);
    assert!(c.inner_p[(0, 0)] > 0.0 && c.inner_p[(1, 1)] > 0.0);
}

#[test]
fn the_setpoint_instrument_recovers_exact_gains() {
    // noise-free data from a plant for which C* is ideal: with the excitation copied into the
    // set-point columns (which the regressions never read) and *_exc zeroed, the set-point
    // instrument is the excitation instrument, and must return C* as exactly.
    let s = exact_plant_data(&ExactSetup::new(cstar_mimo(), 0));
    let mut sp = s.clone();
    for ax in Axis::BOTH {
        let e = s.get(ax.exc()).to_vec();
        *sp.get_mut(ax.angle_sp()) = e;
        sp.get_mut(ax.exc()).iter_mut().for_each(|v| *v = 0.0);
    }
    let w = vec![Window {
        axis: None,
        first: 0,
        last: s.len() - 1,
        source: "manual".into(),
    }];
    let opts = |instrument| TuneOptions {
        instrument,
        windows: Some(w.clone()),
        initial: vrft::vrft::Initial::Zero,
        ..TuneOptions::default()
    };
    let by_exc = tune(&s, &opts(Instrument::Excitation)).unwrap();
    let by_sp = tune(&sp, &opts(Instrument::Setpoint)).unwrap();
    assert_eq!(by_sp.gains, by_exc.gains);
    let g = by_sp.gains.to_gains().unwrap();
    let c = cstar_mimo();
    for (got, want) in [
        (g.inner_p, c.inner_p),
        (g.inner_i, c.inner_i),
        (g.inner_d, c.inner_d),
        (g.outer_p, c.outer_p),
    ] {
        assert!(rel_err(&got, &want) < 1e-6, "{got} vs {want}");
    }
    // a window where the set-point never moves is refused, saying why
    let e = tune(&s, &opts(Instrument::Setpoint)).unwrap_err();
    assert!(e.to_string().contains("set-point"), "{e}");
}

#[test]
fn the_windows_eval_and_tune_commands_on_a_pilot_flown_log() {
    let d = common::tmpdir("windows", "run");
    let dbl = d.join("pilot_doublet.csv");
    sim(&dbl, &["--experiment", "doublet", "--pilot", "-q"]);
    let rec = csv::read_path(&dbl).unwrap().signals;
    assert!(rec.get(Channel::RollSp).iter().all(|v| *v != 0.0));
    // vrft windows: the two doublets, their pins
    let o = vrft(&["windows", dbl.to_str().unwrap(), "--format", "json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let w = v["windows"].as_array().unwrap();
    let doublets: Vec<&serde_json::Value> = w.iter().filter(|x| x["rule"] == "doublet").collect();
    assert_eq!(doublets.len(), 2, "{v:#}");
    assert_eq!(doublets[0]["axis"], "roll");
    assert!(doublets[0]["pin"]
        .as_str()
        .unwrap()
        .starts_with("--window roll:"));
    assert_eq!(doublets[0]["used_by"], "eval");
    let o = vrft(&["windows", dbl.to_str().unwrap()]);
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("doublet") && table.contains("--window pitch:"),
        "{table}"
    );
    // vrft eval --gains: the flying controller is recorded
    let g = d.join("g.json");
    std::fs::write(
        &g,
        r#"{"gains": {"outer_p": [[6.5, 0], [0, 6.5]], "inner_p": [[0.15, 0], [0, 0.15]],
            "inner_i": [[0.05, 0], [0, 0.05]], "inner_d": [[0.003, 0], [0, 0.003]]}}"#,
    )
    .unwrap();
    let o = vrft(&[
        "eval",
        dbl.to_str().unwrap(),
        "--gains",
        g.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["doublets"].as_array().unwrap().len(), 2);
    assert_eq!(v["axes"].as_array().unwrap().len(), 2);
    assert!(v["controller"]["source"]
        .as_str()
        .unwrap()
        .starts_with("--gains"));
    assert_eq!(v["controller"]["gains"]["inner_p"][0][0], 0.15);
    assert!(v["doublets"][0]["trim"].as_f64().unwrap().abs() > 0.01);
    // the pins `vrft windows` printed score the same segments by hand
    let pin = doublets[0]["pin"]
        .as_str()
        .unwrap()
        .trim_start_matches("--window ");
    let o = vrft(&[
        "eval",
        dbl.to_str().unwrap(),
        "--window",
        pin,
        "--format",
        "json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(m["doublets"].as_array().unwrap().len(), 1);
    assert_eq!(m["doublets"][0]["rule"], "manual");
    assert_eq!(m["doublets"][0]["first"], v["doublets"][0]["first"]);
    assert_eq!(m["doublets"][0]["last"], v["doublets"][0]["last"]);
    let (jm, jd) = (
        m["doublets"][0]["j_m"].as_f64().unwrap(),
        v["doublets"][0]["j_m"].as_f64().unwrap(),
    );
    assert!((jm - jd).abs() < 0.05 * jd, "{jm} vs {jd}");
    // vrft tune on a PRBS flight with *_exc zeroed (a PX4 log): the broadband spans
    let (mut s, _) = prbs_flight(8);
    zero_exc(&mut s);
    let f = d.join("px4_like.csv");
    let mut buf = Vec::new();
    csv::write(&s, &mut buf).unwrap();
    std::fs::write(&f, buf).unwrap();
    let o = vrft(&["tune", f.to_str().unwrap(), "--format", "json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("broadband") && err.contains("no excitation signal"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["instrument"]["signal"], "input");
    assert_eq!(v["windows"].as_array().unwrap().len(), 2);
    // a hover with nothing to tune from says so
    let hover = vrft::sim::simulate(
        &Vehicle::default(),
        &Gains::baseline(),
        &Experiment::new(ExperimentKind::Hover(8.0)),
        1,
    )
    .unwrap();
    let h = d.join("hover.csv");
    let mut buf = Vec::new();
    csv::write(&hover, &mut buf).unwrap();
    std::fs::write(&h, buf).unwrap();
    let o = vrft(&["tune", h.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("vrft windows"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_chirp_without_its_excitation_signal_is_found_from_its_faster_part() {
    let mut e = Experiment::chirp();
    if let ExperimentKind::Chirp(c) = &mut e.kind {
        c.duration = 15.0;
        c.fade_in = 1.5;
        c.fade_out = 0.75;
        c.const_freq = 1.5;
    }
    let mut s = vrft::sim::simulate(&Vehicle::default(), &Gains::baseline(), &e, 2).unwrap();
    let truth: Vec<(Axis, usize, usize)> = vrft::window::excitation::find(&s)
        .iter()
        .map(|w| (w.axis.unwrap(), w.first, w.last))
        .collect();
    zero_exc(&mut s);
    let sel = select(&s, &[], &[]).unwrap();
    assert_eq!(sel.origin, Origin::Broadband);
    assert_eq!(sel.windows.len(), 2, "{:?}", sel.windows);
    for (w, &(ax, a, b)) in sel.windows.iter().zip(&truth) {
        assert_eq!(w.axis, Some(ax));
        // inside the true span; the end within the fade-out, the start late: at the sweep's low
        // frequencies the loop cancels the injected moment, so the total command hardly moves
        assert!(
            w.first >= a && w.last <= b,
            "{ax:?} {}..{} vs {a}..{b}",
            w.first,
            w.last
        );
        assert!(b - w.last <= 190 + 125, "{ax:?} end {} vs {b}", w.last);
    }
    let found = tune_input(&s, Mode::Mimo, sel.windows.clone());
    let want = tune_input(&s, Mode::Mimo, truth_windows(&truth));
    // the inner loop's information is in the sweep's high end, which is found: within 2 %; the
    // outer loop's P leans on the low end, which is not: within 15 % (pin a chirp's span with
    // --window for better)
    let (f, w) = (found.gains, want.gains);
    for (name, x, y, tol) in [
        ("inner_p", f.inner_p, w.inner_p, 0.02),
        ("inner_i", f.inner_i, w.inner_i, 0.02),
        ("inner_d", f.inner_d, w.inner_d, 0.02),
        ("outer_p", f.outer_p.unwrap(), w.outer_p.unwrap(), 0.15),
    ] {
        for i in 0..2 {
            let err = (x[(i, i)] - y[(i, i)]).abs() / y[(i, i)].abs();
            assert!(
                err < tol,
                "{name}[{i}][{i}]: {} vs {} ({err:.2e})",
                x[(i, i)],
                y[(i, i)]
            );
        }
    }
}

#[test]
fn set_point_steps_flown_for_long_make_the_set_point_the_instrument() {
    // a pilot flying 3-2-1-1s back to back for 8 s on each axis: broadband command content that
    // the set-point explains, so the set-point is the valid instrument there
    let mut moves = Vec::new();
    for (ax, t0) in [(Axis::Roll, 2.0), (Axis::Pitch, 14.0)] {
        for i in 0..7 {
            moves.push(at(
                ax,
                t0 + 1.2 * i as f64,
                Move::M3211 {
                    unit: 0.12,
                    amplitude: deg(if i % 2 == 0 { 6.0 } else { -6.0 }),
                },
            ));
        }
    }
    let script = Script {
        moves,
        duration: 26.0,
    };
    let (s, _) = pilot_flight(&script, 9);
    let sel = select(&s, &[], &[]).unwrap();
    assert_eq!(sel.origin, Origin::Broadband, "{:?}", sel.rejected);
    assert_eq!(sel.windows.len(), 2, "{:?}", sel.windows);
    assert!(sel.broadband.iter().all(|b| b.setpoint_exciting));
    assert_eq!(sel.instrument.name(), "setpoint");
    assert!(sel.instrument_warning.is_none());
    let r = tune(
        &s,
        &TuneOptions {
            mode: Mode::Siso,
            instrument: Instrument::Setpoint,
            windows: Some(sel.windows.clone()),
            ..TuneOptions::default()
        },
    )
    .unwrap();
    let g = r.gains.to_gains().unwrap();
    for i in 0..2 {
        assert!(g.inner_p[(i, i)] > 0.0 && g.outer_p[(i, i)] > 0.0, "{g:?}");
    }
}

#[test]
fn the_detectors_never_panic_on_odd_records() {
    let mut x = 99u64;
    let mut rnd = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    for n in [0usize, 1, 2, 5, 9, 64, 700, 3000] {
        let mut s = Signals::zeros(n, TS, 0.0);
        for c in Channel::ALL {
            for v in s.get_mut(c).iter_mut() {
                let u = rnd();
                *v = match (u * 10.0) as u32 {
                    0 => f64::NAN,
                    1 => f64::INFINITY,
                    2 => 1e300,
                    3 => 0.0,
                    _ => u - 0.5,
                };
            }
        }
        let _ = detect(&s, &DetectOptions::default());
        let _ = select(&s, &[], &[]);
        let _ = vrft::window::select::survey(&s, &[]);
        let mo = ReferenceModel::second_order(10.0, 0.7, 0, TS).unwrap();
        let _ = evaluate_flight(&s, &mo, &DetectOptions::default());
    }
}

#[test]
fn windows_and_eval_on_every_real_log_exit_cleanly() {
    let Some(root) = common::real_logs() else {
        return;
    };
    let dirs = std::fs::read_dir(&root).expect("../shared/real-logs is readable");
    let mut files: Vec<std::path::PathBuf> = dirs
        .flatten()
        .filter(|d| d.path().is_dir())
        .flat_map(|d| std::fs::read_dir(d.path()).into_iter().flatten().flatten())
        .map(|e| e.path())
        .filter(|p| {
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("")
                .to_ascii_lowercase();
            ["ulg", "bin", "tlog", "mcap"].contains(&ext.as_str())
        })
        .collect();
    files.sort();
    assert!(!files.is_empty());
    let mut scanned = 0;
    for f in &files {
        let p = f.to_str().unwrap();
        for args in [
            vec!["windows", p, "--format", "json", "-q"],
            vec!["eval", p, "--format", "json", "-q"],
        ] {
            let o = vrft(&args);
            let code = o.status.code();
            assert!(
                code == Some(0) || code == Some(1),
                "vrft {} exited {code:?}: {}",
                args.join(" "),
                String::from_utf8_lossy(&o.stderr)
            );
            if code == Some(1) {
                // an error says what, once, on stderr
                assert!(String::from_utf8_lossy(&o.stderr).starts_with("error: "));
                continue;
            }
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            if args[0] == "windows" {
                scanned += 1;
                for w in v["windows"].as_array().unwrap() {
                    assert!(w["first"].as_u64() <= w["last"].as_u64(), "{w}");
                    assert!(w["pin"].as_str().unwrap().starts_with("--window "), "{w}");
                }
            } else {
                assert!(!v["doublets"].as_array().unwrap().is_empty());
            }
        }
    }
    eprintln!("{} real logs, {scanned} surveyed", files.len());
}
