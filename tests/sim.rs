//! Checks of the simulator (`vrft::sim`) against answers derived independently of its code:
//! closed-form step responses of the rate dynamics, conservation of energy and of the inertial
//! angular momentum, rotation matrices for the Euler kinematics, the saturation limit, seeded
//! reproducibility, the baseline closed loop's doublet response, and the `vrft sim` command.

mod common;

use std::path::Path;
use std::process::Command;

use nalgebra::{Matrix3, Vector3};
use vrft::signals::{Axis, Channel, Signals};
use vrft::sim::{
    simulate, simulate_with, Experiment, ExperimentKind, Inertia, Noise, Plant, SimError, Step,
    Vehicle,
};
use vrft::vrft::controller::Mat2;
use vrft::vrft::{ControllerClass, Gains};

const TS: f64 = 0.004;

/// Gains that command nothing: the plant then receives only the excitation.
fn zero_gains() -> Gains {
    Gains {
        outer_p: Mat2::zeros(),
        inner_p: Mat2::zeros(),
        inner_i: Mat2::zeros(),
        inner_d: Mat2::zeros(),
    }
}

/// A vehicle with principal body axes and no noise, so each axis is a decoupled 1-D system.
fn decoupled(lag: f64, damping: f64) -> Vehicle {
    Vehicle {
        inertia: Inertia::default().principal(),
        moment_lag: lag,
        damping: [damping; 3],
        noise: Noise {
            angle: 0.0,
            rate: 0.0,
        },
        ..Vehicle::default()
    }
}

fn step_experiment(amplitude: f64, duration: f64, axes: Vec<Axis>) -> Experiment {
    Experiment {
        axes,
        lead_in: 0.2,
        rest: 0.2,
        ..Experiment::new(ExperimentKind::Step(Step {
            amplitude,
            duration,
        }))
    }
}

fn first_nonzero(v: &[f64]) -> usize {
    v.iter().position(|&x| x != 0.0).unwrap()
}

/// Body-to-inertial rotation of ZYX Euler angles, R = Rz(ψ) Ry(ϑ) Rx(φ), written out here
/// independently of the simulator.
fn rotation(phi: f64, theta: f64, psi: f64) -> Matrix3<f64> {
    let rx = Matrix3::new(
        1.0,
        0.0,
        0.0,
        0.0,
        phi.cos(),
        -phi.sin(),
        0.0,
        phi.sin(),
        phi.cos(),
    );
    let ry = Matrix3::new(
        theta.cos(),
        0.0,
        theta.sin(),
        0.0,
        1.0,
        0.0,
        -theta.sin(),
        0.0,
        theta.cos(),
    );
    let rz = Matrix3::new(
        psi.cos(),
        -psi.sin(),
        0.0,
        psi.sin(),
        psi.cos(),
        0.0,
        0.0,
        0.0,
        1.0,
    );
    rz * ry * rx
}

#[test]
fn pure_roll_moment_integrates_exactly_and_one_sample_late() {
    // No lag, no damping, principal axes: J_xx ṗ = S u, so p(t) = (S u / J_xx) t and
    // φ(t) = ½ (S u / J_xx) t², exactly (RK4 integrates polynomials of degree ≤ 4 exactly).
    let v = decoupled(0.0, 0.0);
    let u = 0.02;
    let rec = simulate(
        &v,
        &zero_gains(),
        &step_experiment(u, 0.4, vec![Axis::Roll]),
        0,
    )
    .unwrap();
    let b = v.moment_scale[0] / v.inertia.xx;
    let exc = rec.get(Channel::RollExc);
    let s = first_nonzero(exc);
    assert_eq!(s, 50); // 0.2 s lead-in
    assert_eq!(rec.get(Channel::RollCmd)[s], u);
    // row s holds the command sent at t_s; the rate it causes first appears at row s + 1
    assert_eq!(rec.get(Channel::RollRate)[s], 0.0);
    for j in 1..=100 {
        let t = j as f64 * TS;
        let p = rec.get(Channel::RollRate)[s + j];
        let phi = rec.get(Channel::Roll)[s + j];
        assert!((p - b * u * t).abs() < 1e-12 * (b * u * t), "p at {j}: {p}");
        assert!(
            (phi - 0.5 * b * u * t * t).abs() < 1e-12,
            "phi at {j}: {phi}"
        );
        assert_eq!(rec.get(Channel::PitchRate)[s + j], 0.0);
        assert_eq!(rec.get(Channel::Pitch)[s + j], 0.0);
    }
}

#[test]
fn lagged_damped_rate_matches_the_closed_form_solution() {
    // τ ṁ = u − m, ṗ = b m − a p from rest, u held from t = 0:
    // p(t) = (b u / a)(1 − e^{−a t}) − b u (e^{−t/τ} − e^{−a t}) / (a − 1/τ).
    let (tau, d) = (0.02, 0.03);
    let v = decoupled(tau, d);
    let u = -0.002; // small enough to stay under the 80° tilt limit
    let rec = simulate(
        &v,
        &zero_gains(),
        &step_experiment(u, 0.8, vec![Axis::Pitch]),
        0,
    )
    .unwrap();
    let b = v.moment_scale[1] / v.inertia.yy;
    let a = d / v.inertia.yy;
    let exact = |t: f64| {
        b * u / a * (1.0 - (-a * t).exp())
            - b * u * ((-t / tau).exp() - (-a * t).exp()) / (a - 1.0 / tau)
    };
    let s = first_nonzero(rec.get(Channel::PitchExc));
    let q = rec.get(Channel::PitchRate);
    let mut worst: f64 = 0.0;
    for j in 0..=200 {
        worst = worst.max((q[s + j] - exact(j as f64 * TS)).abs());
    }
    let scale = exact(0.8).abs();
    // the damping shows: 15 % below the undamped b u (t − τ) at 0.8 s
    assert!(scale < 0.9 * (b * u * (0.8 - tau)).abs(), "{scale}");
    assert!(worst < 1e-8 * scale, "worst error {worst} against {scale}");
    // roll is untouched
    assert!(rec.get(Channel::RollRate).iter().all(|&x| x == 0.0));
}

#[test]
fn free_rotation_conserves_energy_and_inertial_angular_momentum() {
    // Torque-free rigid body with the full (coupled) tensor: ½ωᵀJω is constant and so is the
    // angular momentum R(φ,ϑ,ψ) J ω in inertial axes. A wrong sign of ω × Jω keeps the energy and
    // |Jω| but turns the inertial vector, so the second check tests the gyroscopic term and the
    // ZYX kinematics together.
    let mut v = decoupled(0.0, 0.0);
    v.inertia = Inertia::default();
    v.initial.rates = [0.3, -0.2, 5.0];
    v.initial.attitude = [0.1, -0.05, 0.4];
    let mut plant = Plant::new(&v).unwrap();
    let j = v.inertia.matrix();
    let h_inertial = |p: &Plant| {
        let a = p.state.attitude;
        rotation(a[0], a[1], a[2]) * (j * p.state.rates)
    };
    let e0 = plant.kinetic_energy();
    let h0 = h_inertial(&plant);
    let w0 = plant.state.rates;
    for _ in 0..1250 {
        plant.step(Vector3::zeros(), TS, v.substeps);
    }
    let e1 = plant.kinetic_energy();
    let h1 = h_inertial(&plant);
    assert!(((e1 - e0) / e0).abs() < 1e-9, "energy {e0} -> {e1}");
    assert!((h1 - h0).norm() < 1e-8 * h0.norm(), "h {h0} -> {h1}");
    // the body rates did move (nutation from the products of inertia)
    assert!(
        (plant.state.rates - w0).norm() > 0.05,
        "{}",
        plant.state.rates
    );
}

#[test]
fn euler_kinematics_match_a_body_axis_rotation() {
    // Spin about the principal z axis (no gyroscopic moment): the attitude after t is
    // R0 · Rz(r t) in body axes. Compare the integrated ZYX angles' rotation with it.
    let mut v = decoupled(0.0, 0.0);
    v.yaw_hold.angle_p = 0.0;
    v.yaw_hold.rate_p = 0.0;
    let r = 2.0;
    v.initial.rates = [0.0, 0.0, r];
    v.initial.attitude = [0.3, 0.2, -0.1];
    let mut plant = Plant::new(&v).unwrap();
    let r0 = rotation(0.3, 0.2, -0.1);
    for k in 1..=250 {
        plant.step(Vector3::zeros(), TS, v.substeps);
        let t = k as f64 * TS;
        let expect = r0 * rotation(0.0, 0.0, r * t);
        let a = plant.state.attitude;
        let got = rotation(a[0], a[1], a[2]);
        assert!((got - expect).norm() < 1e-9, "at {t}: {got} vs {expect}");
    }
}

#[test]
fn saturation_holds_on_the_command_and_the_plant() {
    // A step 5x the limit: the log shows what the plant gets (the limit), and the rate grows at
    // b · limit, not b · 5.
    let v = decoupled(0.0, 0.0);
    let rec = simulate(
        &v,
        &zero_gains(),
        &step_experiment(5.0, 0.02, vec![Axis::Roll]),
        0,
    )
    .unwrap();
    let s = first_nonzero(rec.get(Channel::RollExc));
    assert_eq!(rec.get(Channel::RollExc)[s], 5.0);
    assert_eq!(rec.get(Channel::RollCmd)[s], 1.0);
    let b = v.moment_scale[0] / v.inertia.xx;
    let p = rec.get(Channel::RollRate)[s + 5];
    assert!((p - b * 5.0 * TS).abs() < 1e-9, "{p}");
    // closed loop with a violent PRBS: every logged command within the limit
    let mut e = Experiment::prbs();
    if let ExperimentKind::Prbs(ref mut pr) = e.kind {
        pr.amplitude = 0.9;
        pr.duration = 2.0;
    }
    let rec = simulate(&Vehicle::default(), &Gains::baseline(), &e, 3).unwrap();
    for c in [Channel::RollCmd, Channel::PitchCmd] {
        let max = rec.get(c).iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert_eq!(max, 1.0);
    }
}

#[test]
fn noise_has_the_configured_spread_and_the_seed_decides_everything() {
    // No gains, no excitation: the vehicle stays exactly at rest, so what is logged is the noise.
    let v = Vehicle::default();
    let e = Experiment {
        lead_in: 0.0,
        rest: 0.0,
        ..Experiment::new(ExperimentKind::Hover(40.0))
    };
    let rec = simulate(&v, &zero_gains(), &e, 11).unwrap();
    let std = |x: &[f64]| {
        let m = x.iter().sum::<f64>() / x.len() as f64;
        (x.iter().map(|y| (y - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
    };
    // 10 000 samples: the standard deviation is within 2 % of the true value (7 sigma)
    let sr = std(rec.get(Channel::RollRate));
    let sa = std(rec.get(Channel::Pitch));
    assert!((sr / v.noise.rate - 1.0).abs() < 0.02, "{sr}");
    assert!((sa / v.noise.angle - 1.0).abs() < 0.02, "{sa}");

    let prbs = Experiment::prbs();
    let a = simulate(&v, &Gains::baseline(), &prbs, 5).unwrap();
    let b = simulate(&v, &Gains::baseline(), &prbs, 5).unwrap();
    let c = simulate(&v, &Gains::baseline(), &prbs, 6).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.get(Channel::RollRate), c.get(Channel::RollRate));
    assert_ne!(a.get(Channel::RollExc), c.get(Channel::RollExc));
    // noise off: the seed changes only the PRBS sequence
    let quiet = Vehicle::noiseless();
    let d = simulate(&quiet, &Gains::baseline(), &Experiment::doublet(), 1).unwrap();
    let f = simulate(&quiet, &Gains::baseline(), &Experiment::doublet(), 2).unwrap();
    assert_eq!(d, f);
}

#[test]
fn prbs_record_follows_the_paper_and_method() {
    let rec = simulate(
        &Vehicle::default(),
        &Gains::baseline(),
        &Experiment::prbs(),
        1,
    )
    .unwrap();
    assert_eq!(rec.ts, 0.004);
    assert_eq!(rec.len(), 12_000);
    assert_eq!(rec.time_s[0], 10.0);
    for axis in Axis::BOTH {
        let exc = rec.get(axis.exc());
        let nz: Vec<usize> = (0..exc.len()).filter(|&k| exc[k] != 0.0).collect();
        // one window of exactly 20 s per axis, roll first
        assert_eq!(nz.len(), 5000);
        assert_eq!(nz[nz.len() - 1] - nz[0] + 1, 5000);
        assert_eq!(nz[0], if axis == Axis::Roll { 500 } else { 6250 });
        // the command is the controller output plus the excitation: it moves with it
        let cmd = rec.get(axis.cmd());
        let corr: f64 = nz.iter().map(|&k| cmd[k] * exc[k]).sum::<f64>() / nz.len() as f64;
        assert!(corr > 0.3 * 0.15 * 0.15, "{corr}");
        // attitude stays in the linear region (the paper's amplitude choice)
        let max = nz
            .iter()
            .map(|&k| rec.get(axis.angle())[k].abs())
            .fold(0.0, f64::max);
        assert!(max < 15f64.to_radians() && max > 3f64.to_radians(), "{max}");
        assert!(rec.get(axis.angle_sp()).iter().all(|&x| x == 0.0));
    }
}

#[test]
fn baseline_doublet_tracks_with_the_right_sign_and_settles() {
    let v = Vehicle::default();
    let rec = simulate(&v, &Gains::baseline(), &Experiment::doublet(), 1).unwrap();
    let a = 22.5f64.to_radians();
    for axis in Axis::BOTH {
        let sp = rec.get(axis.angle_sp());
        let y = rec.get(axis.angle());
        let s = first_nonzero(sp);
        let half = 53;
        assert_eq!(sp[s], a);
        assert_eq!(sp[s + half], -a);
        // With a fast inner loop the angle follows a first-order lag of rate K_P^O = 6.5 /s:
        // after the 0.212 s first half it reaches about 1 − e^{−6.5·0.212} = 75 % of A.
        let peak = y[s..s + half + 2].iter().fold(f64::MIN, |m, &x| m.max(x));
        assert!(
            peak > 0.65 * a && peak < 0.85 * a,
            "peak {}",
            peak.to_degrees()
        );
        let trough = y[s + half..s + 2 * half + 10]
            .iter()
            .fold(f64::MAX, |m, &x| m.min(x));
        assert!(trough < -0.4 * a, "trough {}", trough.to_degrees());
        // settled 1.5 s after the doublet: within 0.5° (the angle noise is 0.086°)
        let settled = s + 2 * half + 375;
        for &x in &y[settled..settled + 100] {
            assert!(x.abs() < 0.5f64.to_radians(), "{}", x.to_degrees());
        }
        // the other axis moves only a little (inertial coupling)
        let other = rec.get(axis.other().angle());
        let rms =
            (other[s..s + 2 * half].iter().map(|x| x * x).sum::<f64>() / (2 * half) as f64).sqrt();
        assert!(rms > 0.0 && rms < 0.1 * a, "coupling {}", rms.to_degrees());
    }
}

/// Issue 14: a doublet whose P or D kick saturates the command must not corrupt the controller.
/// Before the fix the ArduPilot-form baseline rolled to −44.9° for a +22.5° doublet, and a 35°
/// PX4-form doublet left 25 % of its amplitude 1.5 s later.
#[test]
fn saturated_doublets_peak_near_the_set_point_and_settle_in_both_forms() {
    let v = Vehicle::default();
    for (class, deg) in [
        (ControllerClass::Ardupilot, 22.5),
        (ControllerClass::Ardupilot, 10.0),
        (ControllerClass::Px4, 35.0),
    ] {
        let mut e = Experiment::doublet();
        if let ExperimentKind::Doublet(ref mut d) = e.kind {
            d.amplitude = f64::to_radians(deg);
        }
        let rec = simulate_with(&v, &Gains::baseline(), class, &e, 1).unwrap();
        let a = f64::to_radians(deg);
        for axis in Axis::BOTH {
            let sp = rec.get(axis.angle_sp());
            let y = rec.get(axis.angle());
            let s = first_nonzero(sp);
            let end = s + 106;
            let cmd = rec.get(axis.cmd());
            assert!(
                cmd[s..end].iter().any(|x| x.abs() == 1.0),
                "{class:?} {deg}°: no saturation to test"
            );
            let peak = y[s..end].iter().fold(f64::MIN, |m, &x| m.max(x));
            let trough = y[s..end + 25].iter().fold(f64::MAX, |m, &x| m.min(x));
            let what = format!(
                "{class:?} {deg}° {}: peak {:.2}°, trough {:.2}°",
                axis.name(),
                peak.to_degrees(),
                trough.to_degrees()
            );
            assert!((peak - a).abs() < 0.3 * a, "{what}");
            assert!(trough < -0.4 * a && trough > -1.3 * a, "{what}");
            // within 5 % of the step from 0.6 s after the doublet to the next segment
            let late = y[end + 150..end + 700]
                .iter()
                .fold(0.0f64, |m, &x| m.max(x.abs()));
            assert!(late < 0.05 * a, "{what}: {:.2}° late", late.to_degrees());
        }
    }
}

#[test]
fn destabilising_gains_are_reported_as_divergence() {
    let mut g = Gains::baseline();
    g.inner_p *= -1.0;
    let e = simulate(&Vehicle::default(), &g, &Experiment::doublet(), 1).unwrap_err();
    assert!(matches!(e, SimError::Diverged { .. }), "{e}");
    let mut g = Gains::baseline();
    g.inner_d[(0, 0)] = f64::NAN;
    assert!(matches!(
        simulate(&Vehicle::default(), &g, &Experiment::doublet(), 1),
        Err(SimError::InvalidGains { .. })
    ));
}

#[test]
fn csv_round_trip_is_exact() {
    let rec = simulate(
        &Vehicle::default(),
        &Gains::baseline(),
        &Experiment::doublet(),
        9,
    )
    .unwrap();
    let mut buf = Vec::new();
    vrft::signals::csv::write(&rec, &mut buf).unwrap();
    let back = vrft::signals::csv::read(&buf[..], Path::new("mem.csv")).unwrap();
    assert!(back.warnings.is_empty(), "{:?}", back.warnings);
    let back: Signals = back.signals;
    assert_eq!(back.data, rec.data);
    assert_eq!(back.ts, rec.ts);
}

/// `vrft sim` end to end: exit codes, no clobbering, the gains and vehicle files' errors.
#[test]
fn sim_command() {
    let dir = common::tmpdir("tests-sim", "run");
    let out = dir.join("d.csv");
    let vrft = env!("CARGO_BIN_EXE_vrft");
    let run = |args: &[&str]| Command::new(vrft).args(args).output().unwrap();
    let o = out.to_str().unwrap();
    // a doublet flight over `o` with these options
    let doublet = |extra: &[&str]| {
        let args = [
            &["sim", "--experiment", "doublet"],
            extra,
            &["--force", "-o", o],
        ]
        .concat();
        run(&args)
    };

    let r = run(&["sim", "--experiment", "doublet", "--seed", "4", "-o", o]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rec = vrft::signals::csv::read_path(&out).unwrap().signals;
    let direct = simulate(
        &Vehicle::default(),
        &Gains::baseline(),
        &Experiment::doublet(),
        4,
    )
    .unwrap();
    assert_eq!(rec.data, direct.data);

    let r = run(&["sim", "--experiment", "doublet", "-o", o]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--force"));
    let r = run(&[
        "sim",
        "--experiment",
        "prbs",
        "--duration",
        "2",
        "--force",
        "-o",
        o,
    ]);
    assert!(r.status.success());
    assert_eq!(
        vrft::signals::csv::read_path(&out).unwrap().signals.len(),
        500 + 2 * (500 + 750)
    );

    // gains as `vrft tune` writes them, MIMO, with extra fields
    let g = dir.join("g.json");
    std::fs::write(
        &g,
        r#"{"gains": {"outer_p": [[6.0, 0.1], [0.1, 6.0]], "inner_p": [[0.15, 0.01], [0.01, 0.15]],
           "inner_i": [[0.05, 0], [0, 0.05]], "inner_d": [[0.003, 0], [0, 0.003]]}, "units": {}}"#,
    )
    .unwrap();
    let r = doublet(&["--gains", g.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let std::result::Result::Ok(text) = std::fs::read_to_string(&g) else {
        panic!()
    };
    std::fs::write(&g, text.replace("[[6.0, 0.1], [0.1, 6.0]]", "null")).unwrap();
    let r = doublet(&["--gains", g.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("no outer loop"));

    let vf = dir.join("v.toml");
    std::fs::write(&vf, "moment_lag = 0.02\n[inertia]\nxx = -1.0\n").unwrap();
    let r = doublet(&["--vehicle", vf.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("inertia.xx"));

    let r = run(&[
        "sim",
        "--experiment",
        "doublet",
        "-o",
        dir.join("x.dat").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1), "an unknown extension is refused");
    let r = run(&[
        "sim",
        "--experiment",
        "doublet",
        "--duration",
        "3",
        "-o",
        dir.join("y.csv").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert!(!dir.join("y.csv").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Truncated and corrupted vehicle and gains files give Ok or a clear Err, never a panic.
#[test]
fn corrupted_vehicle_and_gains_files_never_panic() {
    let toml_text = Vehicle::default().to_toml_string().unwrap();
    let json_text = r#"{"gains": {"outer_p": [[5.2, 0.01], [0.011, 5.18]], "inner_p": [[0.146, 0.009], [0.0094, 0.1275]], "inner_i": [[0.26, 0.0038], [0.0038, 0.2555]], "inner_d": [[0.0005, 0], [0, 0.0004]]}}"#;
    let p = Path::new("x");
    let mut rng = vrft::sim::Rng::new(99);
    for text in [toml_text.as_str(), json_text] {
        let bytes = text.as_bytes();
        for cut in 0..=bytes.len() {
            let s = String::from_utf8_lossy(&bytes[..cut]);
            let _ = Vehicle::from_toml_str(&s, p);
            let _ = vrft::sim::gains_from_json(&s, p);
        }
        for _ in 0..2000 {
            let mut b = bytes.to_vec();
            for _ in 0..3 {
                let i = (rng.next_u64() % b.len() as u64) as usize;
                b[i] = (rng.next_u64() & 0x7f) as u8;
            }
            let s = String::from_utf8_lossy(&b);
            if let Ok(v) = Vehicle::from_toml_str(&s, p) {
                // whatever parsed is in range: a short flight runs or reports divergence
                let e = Experiment {
                    lead_in: 0.0,
                    rest: 0.0,
                    ..Experiment::new(ExperimentKind::Hover(0.05))
                };
                let _ = simulate(&v, &Gains::baseline(), &e, 1);
            }
            if let Ok(g) = vrft::sim::gains_from_json(&s, p) {
                let _ = simulate(&Vehicle::default(), &g, &Experiment::doublet(), 1);
            }
        }
    }
}

#[test]
fn chirp_windows_are_found_by_nonzero_excitation() {
    let rec = simulate(
        &Vehicle::default(),
        &Gains::baseline(),
        &Experiment::chirp(),
        1,
    )
    .unwrap();
    for (axis, start) in [(Axis::Roll, 500), (Axis::Pitch, 6250)] {
        let exc = rec.get(axis.exc());
        let nz: Vec<usize> = (0..exc.len()).filter(|&k| exc[k] != 0.0).collect();
        assert_eq!(nz[0], start);
        assert_eq!(*nz.last().unwrap(), start + 4999);
        // zero runs inside the window are far shorter than the 0.5 s METHOD §4 bridges
        let longest_gap = nz.windows(2).map(|w| w[1] - w[0] - 1).max().unwrap();
        assert!(longest_gap < 125, "{longest_gap}");
        // full magnitude between the fades, and the other axis is quiet meanwhile
        let peak = exc[start + 1000..start + 4500]
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs()));
        assert!((peak - 0.15).abs() < 1e-3, "{peak}");
        assert!(rec.get(axis.other().exc())[start..start + 5000]
            .iter()
            .all(|&x| x == 0.0));
    }
}
