//! `vrft validate` tells the truth about a controller (issue 14): it flies the form the gains
//! file names, judges the flight and exits 1 on a limit cycle, a divergence or a bad `--tail`,
//! never printing NaN as a cost. The numbers it prints are checked against the library's own
//! flight (`vrft::sim::validation`), flown independently in the test.

mod common;

use std::path::Path;

use common::{assert_has, text, vrft};

use vrft::signals::Axis;
use vrft::sim::validation::{validate_with, Check, Options};
use vrft::sim::Vehicle;
use vrft::vrft::{ControllerClass, Gains, ReferenceModel};

fn tmpdir(name: &str) -> common::Scratch {
    common::tmpdir("validate", name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn fixture(name: &str) -> String {
    format!("{}/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// Softer diagonal gains (K_P^I 0.1, K_D^I 0.0015): the two forms fly them measurably apart.
fn soft() -> Gains {
    Gains::diagonal([6.5; 2], [0.1; 2], [0.05; 2], [0.0015; 2])
}

fn gains_json(g: &Gains, controller: Option<&str>) -> String {
    let m = |m: &vrft::vrft::controller::Mat2| vrft::vrft::controller::mat_to_rows(m);
    let mut v = serde_json::json!({"gains": {
        "outer_p": m(&g.outer_p), "inner_p": m(&g.inner_p),
        "inner_i": m(&g.inner_i), "inner_d": m(&g.inner_d)}});
    if let Some(c) = controller {
        v["controller"] = serde_json::json!(c);
    }
    v.to_string()
}

fn models() -> (ReferenceModel, ReferenceModel) {
    (
        ReferenceModel::second_order(20.0, 0.4, 0, 0.004).unwrap(),
        ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap(),
    )
}

fn j_m(row: &serde_json::Value, axis: usize) -> f64 {
    row["axes"][axis]["j_m"].as_f64().unwrap()
}

#[test]
fn ardupilot_form_gains_are_scored_in_their_form() {
    let d = tmpdir("form");
    let ap = d.join("ap.json");
    let plain = d.join("plain.json");
    std::fs::write(&ap, gains_json(&soft(), Some("ardupilot"))).unwrap();
    std::fs::write(&plain, gains_json(&soft(), None)).unwrap();
    let o = vrft(&["validate", s(&ap), s(&plain), "--format", "json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows[0]["controller"], "px4");
    assert_eq!(rows[1]["controller"], "ardupilot");
    assert_eq!(rows[2]["controller"], "px4");
    // the library flying each form on its own gives the same numbers
    let (mi, mo) = models();
    let v = Vehicle::default();
    let lib =
        |class| validate_with("x", &v, &soft(), class, (&mi, &mo), 1, &Options::default()).unwrap();
    let (a, p) = (lib(ControllerClass::Ardupilot), lib(ControllerClass::Px4));
    for ax in Axis::BOTH {
        let i = ax.index();
        assert_eq!(j_m(&rows[1], i), a.axes[i].j_m);
        assert_eq!(j_m(&rows[2], i), p.axes[i].j_m);
        // and the forms differ: the file's form is what was scored (measured: 2.5e-4 vs
        // 6.0e-4 on roll, 6.1e-4 vs 1.2e-3 on pitch)
        assert!(p.axes[i].j_m > 1.8 * a.axes[i].j_m, "{ax:?}");
    }
    // --controller overrides the file; the table names the form that flew
    for (extra, form, score) in [
        (&["--controller", "px4"][..], " px4 ", &p),
        (&[][..], " ardupilot ", &a),
    ] {
        let mut args = vec!["validate", s(&ap)];
        args.extend_from_slice(extra);
        let o = vrft(&args);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let t = text(&o.stdout);
        let line = t
            .lines()
            .find(|l| l.trim_start().starts_with("ap "))
            .unwrap();
        assert_has(line, &[form, &format!("{:.3e}", score.axes[0].j_m)]);
    }
    // a form vrft does not know is refused, naming it
    std::fs::write(&ap, gains_json(&soft(), Some("betaflight"))).unwrap();
    let o = vrft(&["validate", s(&ap)]);
    assert_eq!(o.status.code(), Some(1));
    assert_has(&text(&o.stderr), &["betaflight"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn sim_flies_the_form_of_the_gains_file() {
    let d = tmpdir("sim");
    let ap = d.join("ap.json");
    std::fs::write(&ap, gains_json(&Gains::baseline(), Some("ardupilot"))).unwrap();
    let run = |args: &[&str], out: &Path| {
        let mut a = vec!["sim", "--experiment", "doublet", "--force", "-o", s(out)];
        a.extend_from_slice(args);
        let o = vrft(&a);
        assert!(o.status.success(), "{}", text(&o.stderr));
        (std::fs::read(out).unwrap(), text(&o.stderr))
    };
    let (from_file, note) = run(&["--gains", s(&ap)], &d.join("a.csv"));
    let (flag, _) = run(&["--controller", "ardupilot"], &d.join("b.csv"));
    let (px4, _) = run(
        &["--gains", s(&ap), "--controller", "px4"],
        &d.join("c.csv"),
    );
    let (base, _) = run(&[], &d.join("d.csv"));
    assert!(note.contains("ardupilot controller"), "{note}");
    assert_eq!(from_file, flag);
    assert_eq!(px4, base);
    assert_ne!(from_file, base);
    std::fs::remove_dir_all(&d).unwrap();
}

/// Issue 14's third case: the MIMO fixture's gains on a vehicle with 1.5x the moment scale
/// oscillate at 13-16° RMS with the command saturated; validate used to give a better J_r than
/// the baseline and NaN for pitch, with no warning.
#[test]
fn the_limit_cycle_vehicle_exits_1_naming_the_oscillation() {
    let d = tmpdir("limit-cycle");
    let veh = d.join("strong.toml");
    std::fs::write(&veh, "moment_scale = [4.65, 4.65, 0.525]\n").unwrap();
    let g = fixture("id_prbs.mimo.json");
    let o = vrft(&["validate", &g, "--vehicle", s(&veh)]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stdout));
    let out = text(&o.stdout);
    let err = text(&o.stderr);
    assert!(!out.contains("NaN") && !err.contains("NaN"), "{out}");
    for axis in ["roll", "pitch"] {
        assert!(
            out.contains(&format!(
                "FAIL id_prbs.mimo: {axis} hover oscillation: a limit cycle"
            )),
            "{out}"
        );
        assert!(
            out.contains(&format!("FAIL id_prbs.mimo: {axis} saturation")),
            "{out}"
        );
    }
    assert!(
        err.contains("1 of 1 gain file(s) failed the flight checks"),
        "{err}"
    );
    let base = out
        .lines()
        .find(|l| l.trim_start().starts_with("baseline"))
        .unwrap();
    assert!(base.ends_with("pass"), "{base}");
    // the JSON carries the judgements, and the hover RMS is what the flight shows
    let o = vrft(&["validate", &g, "--vehicle", s(&veh), "--format", "json"]);
    assert_eq!(o.status.code(), Some(1));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows[0]["passed"], true);
    assert_eq!(rows[1]["passed"], false);
    let hover: Vec<&serde_json::Value> = rows[1]["judgements"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|j| j["check"] == "hover_oscillation" && j["axis"] != "yaw")
        .collect();
    assert_eq!(hover.len(), 2);
    for h in hover {
        assert_eq!(h["passed"], false);
        let rms = h["value"].as_f64().unwrap().to_degrees();
        assert!((10.0..25.0).contains(&rms), "{h}");
    }
    assert_has(&text(&o.stderr), &["hover oscillation"]);
    // on the default vehicle the same gains pass every check
    let o = vrft(&["validate", &g]);
    assert!(o.status.success(), "{}", text(&o.stdout));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_divergence_is_a_failed_check_with_no_cost_and_the_others_still_fly() {
    let d = tmpdir("diverge");
    let bad = d.join("bad.json");
    let mut g = Gains::baseline();
    g.inner_p *= -1.0;
    std::fs::write(&bad, gains_json(&g, None)).unwrap();
    let good = fixture("id_chirp.mimo.json");
    let o = vrft(&["validate", s(&bad), &good]);
    assert_eq!(o.status.code(), Some(1));
    let out = text(&o.stdout);
    assert!(!out.contains("NaN"), "{out}");
    let row = out
        .lines()
        .find(|l| l.trim_start().starts_with("bad "))
        .unwrap();
    assert!(row.contains('—') && row.ends_with("FAIL (1)"), "{row}");
    assert!(
        out.contains("FAIL bad: divergence: the vehicle was lost at t = "),
        "{out}"
    );
    let chirp = out.lines().find(|l| l.contains("id_chirp.mimo")).unwrap();
    assert!(chirp.ends_with("pass"), "{chirp}");
    let o = vrft(&["validate", s(&bad), "--format", "json"]);
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows[1]["axes"].as_array().unwrap().len(), 0);
    assert_eq!(rows[1]["judgements"][0]["check"], "divergence");
    assert_has(&text(&o.stderr), &["bad: divergence"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn tail_extends_the_scored_segment() {
    let g = fixture("id_prbs.mimo.json");
    let run = |tail: &str| {
        let o = vrft(&["validate", &g, "--format", "json", "--tail", tail]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let (t0, t1) = (run("0"), run("1"));
    assert_eq!(t1[1]["tail_s"], 1.0);
    // the library's scores with the same tail, and a tail of 1 s adds 250 samples per doublet
    let (mi, mo) = models();
    let set = vrft::sim::read_gain_set(Path::new(&g)).unwrap();
    let opts = Options {
        tail_s: 1.0,
        experiment: vrft::sim::Experiment::doublet().with_yaw(),
        ..Options::default()
    };
    let lib = validate_with(
        "x",
        &Vehicle::default(),
        &set.gains,
        set.form(None),
        (&mi, &mo),
        1,
        &opts,
    )
    .unwrap();
    for i in 0..2 {
        // the same to rounding (the CLI's yaw models and file gains take another route)
        assert!((j_m(&t1[1], i) - lib.axes[i].j_m).abs() < 1e-12 * lib.axes[i].j_m);
        let n0 = t0[1]["axes"][i]["samples"].as_u64().unwrap();
        assert_eq!(t1[1]["axes"][i]["samples"].as_u64().unwrap(), n0 + 250);
        assert_ne!(j_m(&t1[1], i), j_m(&t0[1], i));
    }
    assert!(lib
        .judgements
        .iter()
        .any(|j| j.check == Check::Settling && j.passed));
    for bad in ["-1", "NaN", "5"] {
        let o = vrft(&["validate", &g, &format!("--tail={bad}")]);
        assert_eq!(o.status.code(), Some(1), "--tail {bad}");
        assert_has(&text(&o.stderr), &["--tail"]);
    }
}

/// A hand-tuned yaw loop: 1.5 times the heading P of the baseline, a stiffer rate loop (K_P^I
/// 0.6 against 0.5) and twice its integral.
fn hand_tuned_yaw() -> vrft::vrft::YawGains {
    vrft::vrft::YawGains {
        outer_p: 3.0,
        inner_p: 0.6,
        inner_i: 0.2,
        inner_d: 0.0,
    }
}

#[test]
fn yaw_doublets_fly_the_files_yaw_gains_and_a_tuned_yaw_loop_tracks_better() {
    let d = tmpdir("yaw");
    let with = d.join("with.json");
    let without = d.join("without.json");
    let mut doc: serde_json::Value =
        serde_json::from_str(&gains_json(&Gains::baseline(), None)).unwrap();
    std::fs::write(&without, doc.to_string()).unwrap();
    doc["gains"]["yaw"] = serde_json::to_value(hand_tuned_yaw()).unwrap();
    std::fs::write(&with, doc.to_string()).unwrap();
    let o = vrft(&["validate", s(&with), s(&without), "--format", "json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let yaw = |r: &serde_json::Value, key: &str| {
        let a = r["axes"].as_array().unwrap();
        let y = a.iter().find(|a| a["axis"] == "yaw").expect("a yaw row");
        y[key].as_f64().unwrap()
    };
    for r in rows.as_array().unwrap() {
        assert_eq!(r["passed"], true, "{}", r["judgements"]);
        assert!(r["yaw_rate_loop_error"].as_f64().unwrap().is_finite());
    }
    let (base, tuned, plain) = (
        yaw(&rows[0], "j_r"),
        yaw(&rows[1], "j_r"),
        yaw(&rows[2], "j_r"),
    );
    // measured: 0.0267 (baseline) against 0.0201 (tuned): 25 % lower
    assert!(tuned < 0.9 * base, "tuned {tuned} baseline {base}");
    assert_eq!(plain, base, "a file without yaw flies the yaw baseline");
    // the roll/pitch doublets come first: the same flight as without the yaw segment
    let (mi, mo) = models();
    let v = Vehicle::default();
    let pair = validate_with(
        "x",
        &v,
        &Gains::baseline(),
        ControllerClass::Px4,
        (&mi, &mo),
        1,
        &Options::default(),
    )
    .unwrap();
    for i in 0..2 {
        // the same to rounding (M_o filters a longer record)
        assert!((j_m(&rows[0], i) - pair.axes[i].j_m).abs() < 1e-12 * pair.axes[i].j_m);
    }
    // the yaw J_r is the mean squared wrapped heading error over the yaw segment of the flight
    let ap = vrft::sim::Autopilot::new(Gains::baseline(), ControllerClass::Px4)
        .with_yaw(hand_tuned_yaw());
    let f = vrft::sim::validation::fly_autopilot(
        &v,
        &ap,
        &vrft::sim::Experiment::doublet().with_yaw(),
        1,
    )
    .unwrap();
    let g = f.yaw_segment.unwrap();
    let (y, sp) = (
        f.signals.get(vrft::signals::Channel::Yaw),
        f.signals.get(vrft::signals::Channel::YawSp),
    );
    let want = (g.start..g.start + g.len)
        .map(|k| vrft::signals::angle_error(sp[k], y[k]).powi(2))
        .sum::<f64>()
        / g.len as f64;
    assert!((tuned - want).abs() < 1e-12 * want, "{tuned} vs {want}");
    // the table shows the yaw columns; --no-yaw flies roll and pitch only
    let o = vrft(&["validate", s(&with)]);
    assert_has(&text(&o.stdout), &["J_r yaw", "then yaw (2 s, 10°)"]);
    let o = vrft(&["validate", s(&with), "--no-yaw", "--format", "json"]);
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows[1]["axes"].as_array().unwrap().len(), 2);
    std::fs::remove_dir_all(&d).unwrap();
}
