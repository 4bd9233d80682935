//! `vrft demo`: the controller it tunes by default (the reference models chosen, METHOD §13) has
//! every diagonal gain positive and, flown again here in the simulator independently of the
//! demo, beats the Table 1 baseline in J_r; the demo's printed flown and predicted numbers are
//! the ones this re-flight and the JSON give.

use std::process::Command;

use vrft::signals::Channel;
use vrft::sim::{read_gain_set, Autopilot, Experiment, Vehicle};
use vrft::vrft::eval::evaluate;
use vrft::vrft::{ControllerClass, Gains, ReferenceModel, YawGains};

/// The simulator's doublets (roll, pitch, then yaw) flown with `g` and `yaw`: the mean over roll
/// and pitch of J_r, and the yaw doublet's J_r (the mean squared wrapped heading error over it).
fn flown_j_r(g: &Gains, yaw: YawGains, class: ControllerClass) -> (f64, f64) {
    let v = Vehicle::default();
    let e = Experiment::doublet().with_yaw();
    let inputs = e.inputs(v.ts, &mut vrft::sim::experiment_rng(1)).unwrap();
    let ap = Autopilot::new(*g, class).with_yaw(yaw);
    let sig = vrft::sim::simulate_autopilot(&v, &ap, &inputs, e.start_time, 1).unwrap();
    // J_r does not depend on M_o; any model serves the evaluation
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, v.ts).unwrap();
    let ax = evaluate(&sig, &mo, 0.0).unwrap();
    let pair = ax.iter().map(|a| a.j_r).sum::<f64>() / ax.len() as f64;
    let seg = inputs.yaw_segment.unwrap();
    let (y, sp) = (sig.get(Channel::Yaw), sig.get(Channel::YawSp));
    let yaw_j_r = (seg.start..seg.start + seg.len)
        .map(|k| vrft::signals::angle_error(sp[k], y[k]).powi(2))
        .sum::<f64>()
        / seg.len as f64;
    (pair, yaw_j_r)
}

/// The number in the column `col` (0-based, after the label) of the line starting with `label`.
fn column(text: &str, label: &str, col: usize) -> f64 {
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with(label))
        .unwrap_or_else(|| panic!("no line `{label}` in\n{text}"));
    let rest = line.trim_start()[label.len()..].split_whitespace();
    rest.filter_map(|w| w.parse::<f64>().ok())
        .nth(col)
        .unwrap_or_else(|| panic!("no number {col} in `{line}`"))
}

#[test]
fn the_demo_tunes_a_positive_controller_that_flies_better_than_the_baseline() {
    let dir = std::env::temp_dir().join(format!("vrft-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let gains = dir.join("demo.json");
    let out = Command::new(env!("CARGO_BIN_EXE_vrft"))
        .args(["demo", "--gains", gains.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // what the demo shows: the chosen models, the admissible count, the runner-up, the verdict,
    // the prediction next to the log's controller, and the paper's manual mode
    for want in [
        "chosen models: --inner ",
        "candidates admissible",
        "runner-up: --inner ",
        "verdict: fly",
        "predicted, log's controller → tuned: J_r",
        "the paper's manual mode",
    ] {
        assert!(text.contains(want), "`{want}` missing from\n{text}");
    }
    // the manual mode's failed checks: each name once, counted where it fails on both axes
    let manual = text
        .lines()
        .find(|l| l.contains("the paper's manual mode"))
        .unwrap();
    if let Some(list) = manual.split(" check(s) (").nth(1) {
        let list = list.split(')').next().unwrap();
        let names: Vec<&str> = list
            .split(", ")
            .map(|n| n.split(' ').next().unwrap())
            .collect();
        let mut unique = names.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(names.len(), unique.len(), "{manual}");
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&gains).unwrap()).unwrap();
    assert_eq!(doc["checks"]["fly"], true, "{}", doc["checks"]);
    assert!(doc["choice"]["admissible"].as_u64().unwrap() >= 1);
    for m in ["outer_p", "inner_p", "inner_i", "inner_d"] {
        for i in 0..2 {
            let x = doc["gains"][m][i][i].as_f64().unwrap();
            assert!(x > 0.0, "{m}[{i}][{i}] = {x}");
        }
    }
    // flown again here, from the file, against the baseline
    let set = read_gain_set(&gains).unwrap();
    let class = set.form(None);
    assert_eq!(class, ControllerClass::Px4);
    let (tuned, tuned_yaw) = flown_j_r(&set.gains, set.yaw_or_baseline(), class);
    let (base, base_yaw) = flown_j_r(
        &Gains::baseline(),
        YawGains::baseline(),
        ControllerClass::Px4,
    );
    assert!(tuned < 0.95 * base, "tuned J_r {tuned} baseline {base}");
    // yaw: excited in the identification flight; tuned, its gains are positive and fly the yaw
    // doublet better than the yaw baseline, else the demo says it flew the baseline
    match set.yaw {
        Some(y) => {
            assert!(
                y.outer_p > 0.0 && y.inner_p > 0.0 && y.inner_i > 0.0,
                "{y:?}"
            );
            assert!(
                tuned_yaw < 0.9 * base_yaw,
                "yaw J_r {tuned_yaw} baseline {base_yaw}"
            );
            assert!(text.contains(&format!("{tuned_yaw:.4}")), "{text}");
        }
        None => {
            // the same yaw baseline under other roll/pitch gains: the same to the coupling
            assert!(
                (tuned_yaw - base_yaw).abs() < 0.01 * base_yaw,
                "{tuned_yaw} {base_yaw}"
            );
            assert!(text.contains("yaw was not tuned"), "{text}");
        }
    }
    assert!(text.contains(&format!("{base_yaw:.4}")), "{text}");
    // the demo's printed numbers are these: flown (column 1) and predicted (column 0)
    assert!(
        (column(&text, "tuned MIMO", 1) - tuned).abs() < 1e-4,
        "{text}"
    );
    assert!((column(&text, "baseline (log's controller)", 1) - base).abs() < 1e-4);
    let axes = doc["prediction"]["tuned"]["axes"].as_array().unwrap();
    let predicted = axes.iter().map(|a| a["j_r"].as_f64().unwrap()).sum::<f64>() / 2.0;
    assert!((column(&text, "tuned MIMO", 0) - predicted).abs() < 1e-4);
    // and the prediction is close to the flight
    assert!(
        (predicted - tuned).abs() < 0.05 * tuned,
        "{predicted} {tuned}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
