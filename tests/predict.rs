//! The plant model and the prediction (METHOD §11-§12, issue 15): exact recovery of a known ARX
//! plant from noise-free closed-loop data, the identified motor lag of simulated vehicles, the
//! predicted doublets against the simulator flown with the same gains, and the prediction's
//! stability, gain margin and J_r against the simulator's on 360 manual reference pairs.

#[path = "common/flown.rs"]
mod flown;

use nalgebra::{Matrix2, Vector2};
use vrft::predict::{plant, predict};
use vrft::signals::{Channel, Signals};
use vrft::sim::validation::validate;
use vrft::sim::{simulate_with, Experiment, Vehicle};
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

/// The identification flight, with the stiff yaw loop the free responses fly.
fn prbs(vehicle: &Vehicle, seed: u64) -> Signals {
    let e = Experiment::prbs();
    let inputs = e
        .inputs(vehicle.ts, &mut vrft::sim::experiment_rng(seed))
        .unwrap();
    let ap = vrft::sim::Autopilot::new(Gains::baseline(), ControllerClass::Px4)
        .with_yaw(flown::stiff_yaw());
    vrft::sim::simulate_autopilot(vehicle, &ap, &inputs, e.start_time, seed).unwrap()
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

/// Peak |moment command| of a flight.
fn peak_cmd(sig: &Signals) -> f64 {
    [Channel::RollCmd, Channel::PitchCmd]
        .iter()
        .flat_map(|c| sig.get(*c).iter())
        .fold(0.0f64, |a, x| a.max(x.abs()))
}

#[test]
fn the_prediction_agrees_with_the_simulator_on_manual_pairs() {
    // the identification flight of seed 1; seeds 2 and 3 are measured by
    // `cargo run --release --example predict_accuracy -- 1 2 3` (docs/method.md)
    let v = Vehicle::default();
    let s = prbs(&v, 1);
    let checks = flown::sweep(&s, &v, &flown::manual_pairs());
    assert!(checks.len() >= 200, "{} pairs", checks.len());
    // stable/unstable: every pair, against the simulator's free response (no margin for ρ ≈ 1)
    let wrong: Vec<String> = checks
        .iter()
        .filter(|c| c.predicted.margins.stable != c.flown.stable)
        .map(|c| {
            format!(
                "{}: ρ {} flown {:?}",
                c.label, c.predicted.margins.rho, c.flown.rho
            )
        })
        .collect();
    assert!(
        wrong.is_empty(),
        "{} of {} disagree: {wrong:?}",
        wrong.len(),
        checks.len()
    );
    let unstable = checks.iter().filter(|c| !c.flown.stable).count();
    assert!(
        unstable >= 20,
        "the sweep crosses the stability boundary: {unstable} unstable"
    );
    // the dominant pole itself near the boundary, where the simulator measures it
    for c in &checks {
        if let Some(r) = c.flown.rho.filter(|r| (0.995..1.005).contains(r)) {
            let d = (r - c.predicted.margins.rho).abs();
            assert!(
                d < 1e-3,
                "{}: ρ predicted {} flown {r}",
                c.label,
                c.predicted.margins.rho
            );
        }
    }
    let both: Vec<&flown::PairCheck> = checks
        .iter()
        .filter(|c| c.predicted.margins.stable && c.flown.stable)
        .collect();
    // the gain margin on every fourth stable pair (the simulator's bisection costs ~10 flights)
    let (mut gm_n, mut gm_ok) = (0, 0);
    for c in both.iter().step_by(4) {
        let flown_gm = flown::gain_margin(&v, &c.gains, ControllerClass::Px4);
        gm_n += 1;
        gm_ok += usize::from((c.predicted.margins.gain_margin - flown_gm).abs() <= 0.1 * flown_gm);
    }
    // J_r on the doublets `vrft validate` flies, where nothing saturates
    let (mut jr_n, mut jr_ok) = (0, 0);
    for c in &both {
        let sig = simulate_with(
            &v,
            &c.gains,
            ControllerClass::Px4,
            &Experiment::doublet(),
            1,
        );
        let Some(sig) = sig.ok().filter(|x| peak_cmd(x) < 0.999) else {
            continue;
        };
        let ax = vrft::vrft::eval::evaluate(&sig, &c.outer, 0.0).unwrap();
        let flown = ax.iter().map(|a| a.j_r).sum::<f64>() / 2.0;
        jr_n += 1;
        jr_ok += usize::from((c.predicted.j_r() - flown).abs() < 0.1 * flown);
    }
    eprintln!(
        "{} pairs ({unstable} unstable) agree; GM within 10 %: {gm_ok} of {gm_n}; J_r within 10 %: {jr_ok} of {jr_n}",
        checks.len()
    );
    assert!(
        gm_n >= 50 && gm_ok as f64 >= 0.95 * gm_n as f64,
        "GM within 10 %: {gm_ok} of {gm_n}"
    );
    assert!(
        jr_n >= 100 && jr_ok as f64 >= 0.95 * jr_n as f64,
        "J_r within 10 %: {jr_ok} of {jr_n}"
    );
}

#[test]
fn tune_carries_the_j_r_interval_in_the_json_and_the_text() {
    let d = std::env::temp_dir().join(format!("vrft-predict-jr-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let id = d.join("id.csv");
    let bin = env!("CARGO_BIN_EXE_vrft");
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).output().unwrap();
    let idp = id.to_str().unwrap();
    assert!(run(&["sim", "--experiment", "prbs", "-o", idp])
        .status
        .success());
    let o = run(&["tune", idp, "--format", "json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let t = &v["prediction"]["tuned"];
    let axes = t["axes"].as_array().unwrap();
    let j_r = axes.iter().map(|a| a["j_r"].as_f64().unwrap()).sum::<f64>() / axes.len() as f64;
    let lo = t["j_r_interval"][0].as_f64().expect("j_r_interval");
    let hi = t["j_r_interval"][1].as_f64().unwrap();
    assert!(
        lo < j_r && j_r < hi && hi - lo < 0.5 * j_r,
        "{lo} {j_r} {hi}"
    );
    let o = run(&["tune", idp]);
    let text = String::from_utf8_lossy(&o.stdout);
    let want = format!("J_r {j_r:.4} ± {:.4}", (hi - lo) / 2.0);
    assert!(text.contains(&want), "{want} not in {text}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_j_r_interval_matches_the_spread_of_gains_drawn_from_their_covariance() {
    // independent route: draw gains from N(g, Σ) and predict each; the delta method's
    // half-width / 1.96 must match the spread of those predictions
    let v = Vehicle::default();
    let s = prbs(&v, 1);
    let m = plant::fit(&s, &excitation::find(&s), 50, Instrument::Excitation).unwrap();
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap();
    let g = Gains::baseline();
    // K_P^I[roll] ± 3 %, K_I^I[pitch] ± 5 %, K_P^O[roll] ± 5 % (1 sd), the first two correlated
    let (k, sd) = ([0usize, 7, 12], [0.03 * 0.146, 0.05 * 0.2555, 0.05 * 5.2]);
    let mut cov = nalgebra::DMatrix::<f64>::zeros(16, 16);
    for a in 0..3 {
        cov[(k[a], k[a])] = sd[a] * sd[a];
    }
    cov[(0, 7)] = 0.5 * sd[0] * sd[1];
    cov[(7, 0)] = cov[(0, 7)];
    let [lo, hi] = vrft::predict::j_r_interval(&m, &g, ControllerClass::Px4, &mo, &cov).unwrap();
    let j = predict(&m, &g, ControllerClass::Px4, &mo, 0).j_r();
    assert!(((lo + hi) / 2.0 - j).abs() < 1e-12 * j);
    let mut rng = vrft::sim::Rng::new(7);
    let n = 400;
    let draws: Vec<f64> = (0..n)
        .map(|_| {
            let (z0, z1, z2) = (rng.normal(), rng.normal(), rng.normal());
            let mut gd = g;
            gd.inner_p[(0, 0)] += sd[0] * z0;
            gd.inner_i[(1, 1)] += sd[1] * (0.5 * z0 + 0.75f64.sqrt() * z1);
            gd.outer_p[(0, 0)] += sd[2] * z2;
            predict(&m, &gd, ControllerClass::Px4, &mo, 0).j_r()
        })
        .collect();
    let mean = draws.iter().sum::<f64>() / n as f64;
    let spread = (draws.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let delta = (hi - lo) / 2.0 / 1.959_964;
    // the sample SD of 400 draws is within ±10 % of the truth at 2.8 sd
    assert!(
        (delta / spread - 1.0).abs() < 0.12,
        "delta method {delta:.3e}, drawn {spread:.3e}"
    );
}
