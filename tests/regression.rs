//! Regression on the committed fixtures (issue 3, items 6-7): the simulator reproduces them, the
//! tuner gives the committed gains, MIMO cuts the simulated coupling against SISO, the tuned rate
//! loop is closer to M_i than the baseline, and `--expect` passes and fails as it should.

mod common;

use std::path::Path;
use std::process::Command;

use vrft::signals::{csv, Axis};
use vrft::sim::validation::validate;
use vrft::sim::Vehicle;
use vrft::vrft::{tune, ControllerClass, CrossTerms, Gains, Mode, ReferenceModel, TuneOptions};

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn json(name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(fixture(name)).unwrap()).unwrap()
}

fn gains_of(v: &serde_json::Value) -> Gains {
    let m = |k: &str| {
        let g = &v["gains"][k];
        let c = |i: usize, j: usize| g[i][j].as_f64().unwrap();
        nalgebra::Matrix2::new(c(0, 0), c(0, 1), c(1, 0), c(1, 1))
    };
    Gains {
        outer_p: m("outer_p"),
        inner_p: m("inner_p"),
        inner_i: m("inner_i"),
        inner_d: m("inner_d"),
    }
}

#[test]
fn tuning_the_fixtures_gives_the_committed_gains() {
    for f in ["id_prbs", "id_chirp"] {
        let s = csv::read_path(&fixture(&format!("{f}.csv")))
            .unwrap()
            .signals;
        for (mode, tag) in [(Mode::Mimo, "mimo"), (Mode::Siso, "siso")] {
            let r = tune(
                &s,
                &TuneOptions {
                    mode,
                    // the committed MIMO numbers are the paper's full estimate
                    cross_terms: CrossTerms::All,
                    ..TuneOptions::default()
                },
            )
            .unwrap();
            let got = r.gains.to_gains().unwrap();
            let want = gains_of(&json(&format!("{f}.{tag}.json")));
            for (name, g, w) in [
                ("outer_p", got.outer_p, want.outer_p),
                ("inner_p", got.inner_p, want.inner_p),
                ("inner_i", got.inner_i, want.inner_i),
                ("inner_d", got.inner_d, want.inner_d),
            ] {
                let scale = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let err = (g - w).iter().fold(0.0f64, |m, v| m.max(v.abs())) / scale;
                assert!(
                    err < 1e-9,
                    "{f} {tag} {name}: {err:.2e}\n got {g}\nwant {w}"
                );
            }
        }
    }
}

#[test]
fn the_simulator_reproduces_the_fixtures() {
    let dir = common::tmpdir("regen", "run");
    for (args, name) in [
        (
            vec!["--experiment", "prbs", "--seed", "1", "--duration", "10"],
            "id_prbs.csv",
        ),
        (
            vec!["--experiment", "chirp", "--seed", "2", "--duration", "15"],
            "id_chirp.csv",
        ),
        (
            vec!["--experiment", "doublet", "--seed", "3"],
            "doublet_baseline.csv",
        ),
    ] {
        let out = dir.join(name);
        let st = Command::new(env!("CARGO_BIN_EXE_vrft"))
            .arg("sim")
            .args(&args)
            .arg("-o")
            .arg(&out)
            .arg("--force")
            .arg("-q")
            .status()
            .unwrap();
        assert!(st.success());
        assert!(
            std::fs::read(&out).unwrap() == std::fs::read(fixture(name)).unwrap(),
            "{name} no longer matches `vrft sim {}`",
            args.join(" ")
        );
    }
}

#[test]
fn eval_of_the_doublet_fixture_gives_the_committed_costs() {
    let s = csv::read_path(&fixture("doublet_baseline.csv"))
        .unwrap()
        .signals;
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, s.ts).unwrap();
    let sc = vrft::vrft::eval::evaluate(&s, &mo, 0.0).unwrap();
    let want = json("doublet_baseline.eval.json");
    for (i, a) in sc.iter().enumerate() {
        let w = &want["axes"][i];
        assert_eq!(w["axis"], a.axis.name());
        for (k, v) in [
            ("j_m", a.j_m),
            ("j_r", a.j_r),
            ("coupling_rms", a.coupling_rms),
        ] {
            let e = w[k].as_f64().unwrap();
            assert!(((v - e) / e).abs() < 1e-12, "{k}: {v} vs {e}");
        }
    }
}

#[test]
fn mimo_cuts_the_coupling_to_a_fifth_of_siso_and_beats_the_baseline_rate_loop() {
    let vehicle = Vehicle::default();
    let mi = ReferenceModel::second_order(20.0, 0.4, 0, vehicle.ts).unwrap();
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, vehicle.ts).unwrap();
    let fly = |label: &str, g: &Gains| {
        validate(label, &vehicle, g, ControllerClass::Px4, &mi, &mo, 5).unwrap()
    };
    let base = fly("baseline", &Gains::baseline());
    for f in ["id_prbs", "id_chirp"] {
        let mimo = fly("mimo", &gains_of(&json(&format!("{f}.mimo.json"))));
        let siso = fly("siso", &gains_of(&json(&format!("{f}.siso.json"))));
        for ax in Axis::BOTH {
            let (m, s) = (mimo.coupling(ax).unwrap(), siso.coupling(ax).unwrap());
            assert!(
                m * 5.0 <= s,
                "{f} {ax:?}: MIMO coupling {m:.3e} vs SISO {s:.3e}"
            );
            let i = ax.index();
            assert!(
                mimo.rate_loop_error[i] < base.rate_loop_error[i]
                    && siso.rate_loop_error[i] < base.rate_loop_error[i],
                "{f} {ax:?}: rate loop error MIMO {:.3e} SISO {:.3e} baseline {:.3e}",
                mimo.rate_loop_error[i],
                siso.rate_loop_error[i],
                base.rate_loop_error[i]
            );
        }
    }
}

#[test]
fn expect_passes_on_the_reference_and_names_a_drifted_gain() {
    // the fixture's command (fixtures/regenerate.sh): the paper's models, named
    let run = |extra: &[&str]| {
        let inner = if extra.is_empty() { "20,0.4" } else { "18,0.4" };
        Command::new(env!("CARGO_BIN_EXE_vrft"))
            .arg("tune")
            .arg(fixture("id_prbs.csv"))
            .args([
                "--mimo",
                "--inner",
                inner,
                "--outer",
                "10,0.7",
                "--allow-unsafe",
                "--cross-terms",
                "all",
            ])
            .args(["--format", "json", "--expect"])
            .arg(fixture("id_prbs.mimo.json"))
            .args(extra)
            .output()
            .unwrap()
    };
    let ok = run(&[]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let drift = run(&["--rtol", "1e-6"]);
    assert_eq!(drift.status.code(), Some(1));
    let e = String::from_utf8_lossy(&drift.stderr);
    assert!(
        e.contains("the gains drifted") && e.contains("inner_p[roll<-roll]: expected"),
        "{e}"
    );
    let loose = run(&["--rtol", "10"]);
    assert!(loose.status.success());
}

#[test]
fn the_demo_runs_and_shows_mimo_cutting_the_coupling() {
    let out = common::vrft_ok(&["demo"]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("vrft tune: SISO cascade") && text.contains("vrft tune: MIMO cascade"));
    let line = text
        .lines()
        .find(|l| l.contains("cuts the cross-axis coupling"))
        .expect("the comparison line");
    let ratios: Vec<f64> = line
        .split_whitespace()
        .filter_map(|w| w.strip_suffix('x').and_then(|n| n.parse().ok()))
        .collect();
    assert_eq!(ratios.len(), 2, "{line}");
    // with the reference models chosen for each mode (not the paper's fixed ones, whose MIMO
    // K_D comes out negative) the cut is far smaller than the paper's 7-15x: measured 2.0x
    // (roll doublet) and 1.1x (pitch doublet); MIMO is still the less coupled on both
    assert!(ratios.iter().all(|r| *r > 1.0), "{line}");
}
