//! The plant model and the prediction (METHOD §11-§12, issue 15): exact recovery of a known ARX
//! plant from noise-free closed-loop data, the identified motor lag of simulated vehicles, and
//! the predicted doublets against the simulator flown with the same gains.

use nalgebra::{Matrix2, Vector2};
use vrft::predict::{plant, predict};
use vrft::signals::{Channel, Signals};
use vrft::sim::validation::validate;
use vrft::sim::{simulate, Experiment, Vehicle};
use vrft::vrft::{CascadeController, ControllerClass, Gains, Instrument, ReferenceModel};
use vrft::window::excitation;

/// A closed-loop flight of a known 2x2 ARX plant (delay 1), baseline cascade, PRBS on both axes.
fn arx_flight(a1: Matrix2<f64>, a2: Matrix2<f64>, b1: Matrix2<f64>, b2: Matrix2<f64>) -> Signals {
    let (n, ts, d) = (8000, 0.004, 1);
    let mut s = Signals::zeros(n, ts, 0.0);
    let mut ctl = CascadeController::new(Gains::baseline(), ts, ControllerClass::Px4);
    let mut x = 0x9e3779b97f4a7c15u64;
    let mut bit = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        if x & 1 == 1 {
            0.1
        } else {
            -0.1
        }
    };
    let (mut y, mut att) = (vec![Vector2::zeros(); n + 1], Vector2::zeros());
    let mut u = vec![Vector2::zeros(); n];
    let mut exc = Vector2::new(0.1, -0.1);
    for k in 0..n {
        if k % 5 == 0 {
            exc = Vector2::new(bit(), bit());
        }
        u[k] = ctl.step_excited(Vector2::zeros(), att, y[k], exc).cmd;
        let at = |j: usize| if k >= j { u[k - j] } else { Vector2::zeros() };
        let y1 = if k >= 1 { y[k - 1] } else { Vector2::zeros() };
        y[k + 1] = a1 * y[k] + a2 * y1 + b1 * at(d) + b2 * at(d + 1);
        for (c, v) in [
            (Channel::Roll, att[0]),
            (Channel::Pitch, att[1]),
            (Channel::RollRate, y[k][0]),
            (Channel::PitchRate, y[k][1]),
            (Channel::RollCmd, u[k][0]),
            (Channel::PitchCmd, u[k][1]),
            (Channel::RollExc, exc[0]),
            (Channel::PitchExc, exc[1]),
        ] {
            s.get_mut(c)[k] = v;
        }
        att += ts * (y[k] + y[k + 1]) / 2.0;
    }
    s
}

#[test]
fn a_known_arx_plant_is_recovered_exactly_from_noise_free_closed_loop_data() {
    let a1 = Matrix2::new(1.80, 0.02, -0.01, 1.78);
    let a2 = Matrix2::new(-0.81, -0.01, 0.005, -0.79);
    let b1 = Matrix2::new(0.20, 0.01, -0.02, 0.18);
    let b2 = Matrix2::new(0.15, 0.0, 0.01, 0.14);
    let s = arx_flight(a1, a2, b1, b2);
    let w = vec![vrft::window::Window {
        axis: None,
        first: 0,
        last: s.len() - 1,
        source: "manual".into(),
    }];
    let m = plant::fit(&s, &w, 50, Instrument::Excitation).unwrap();
    assert_eq!(m.delay, 1);
    for (got, want) in [(m.a1, a1), (m.a2, a2), (m.b1, b1), (m.b2, b2)] {
        assert!((got - want).abs().max() < 1e-9, "{got} vs {want}");
    }
    assert!(m.residual_rms < 1e-10);
}

fn prbs(vehicle: &Vehicle, seed: u64) -> Signals {
    simulate(vehicle, &Gains::baseline(), &Experiment::prbs(), seed).unwrap()
}

fn vehicle_with_lag(lag: f64) -> Vehicle {
    Vehicle {
        moment_lag: lag,
        ..Vehicle::default()
    }
}

#[test]
fn the_identified_motor_lag_is_the_vehicles() {
    for lag in [0.01, 0.02, 0.04, 0.06] {
        let s = prbs(&vehicle_with_lag(lag), 1);
        let m = plant::fit(&s, &excitation::find(&s), 50, Instrument::Excitation).unwrap();
        for (i, got) in m.motor_lag().iter().enumerate() {
            let got = got.expect("real poles");
            assert!(
                (got - lag).abs() < 0.25 * lag + 0.004,
                "lag {lag}: axis {i} identified {got} (delay {})",
                m.delay
            );
        }
    }
}

#[test]
fn the_predicted_baseline_doublets_match_the_simulator() {
    let v = Vehicle::default();
    let s = prbs(&v, 1);
    let m = plant::fit(&s, &excitation::find(&s), 50, Instrument::Excitation).unwrap();
    let mi = ReferenceModel::second_order(20.0, 0.4, 0, 0.004).unwrap();
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap();
    let g = Gains::baseline();
    let p = predict(&m, &g, ControllerClass::Px4, &mo, 40);
    let flown = validate("b", &v, &g, ControllerClass::Px4, &mi, &mo, 1).unwrap();
    assert!(p.margins.stable);
    for (pa, fa) in p.axes.iter().zip(&flown.axes) {
        assert_eq!(pa.axis, fa.axis);
        assert!((pa.j_r - fa.j_r).abs() < 0.1 * fa.j_r, "{pa:?} vs {fa:?}");
        assert!(
            (pa.j_m - fa.j_m).abs() < 0.1 * fa.j_m + 1e-4,
            "{pa:?} vs {fa:?}"
        );
    }
    eprintln!("{p:?}");
}

#[test]
fn scratch_choice() {
    use vrft::predict::choose::Context;
    let v = Vehicle::default();
    let s = prbs(&v, 1);
    let opts = vrft::vrft::TuneOptions::default();
    let t0 = std::time::Instant::now();
    let prepared = vrft::vrft::cascade::Prepared::new(&s, &opts).unwrap();
    let m = plant::fit(&s, prepared.windows(), 50, Instrument::Excitation).unwrap();
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap();
    let base = predict(&m, &Gains::baseline(), ControllerClass::Px4, &mo, 40);
    let cx = Context {
        plant: Some(&m),
        plant_error: None,
        baseline: Some(&base),
        logged: Some(&Gains::baseline()),
    };
    let c = vrft::predict::choose(&prepared, &vrft::predict::Grid::default(), &cx).unwrap();
    eprintln!(
        "time {:?} candidates {} admissible {}",
        t0.elapsed(),
        c.candidates.len(),
        c.admissible()
    );
    let ch = &c.candidates[c.chosen.unwrap()];
    eprintln!(
        "chosen {} {:?} {:?}",
        ch.label(),
        ch.result.gains,
        ch.prediction
    );
    eprintln!("baseline jr {} tail {}", base.j_r(), base.j_r_tail());
    let g = ch.result.gains.to_gains().unwrap();
    let mi = ReferenceModel::second_order(20.0, 0.4, 0, 0.004).unwrap();
    let flown = validate("b", &v, &g, ControllerClass::Px4, &mi, &ch.result.outer, 1).unwrap();
    eprintln!("flown {:?}", flown.axes);
    for cc in c.closest(5) {
        eprintln!(
            "{} {:?}",
            cc.label(),
            cc.failed.iter().map(|f| f.to_string()).collect::<Vec<_>>()
        );
    }
}
