//! `vrft demo`: the controller it tunes by default (the reference models chosen, METHOD §13) has
//! every diagonal gain positive and, flown again here in the simulator independently of the
//! demo, beats the Table 1 baseline in J_r; the demo's printed flown and predicted numbers are
//! the ones this re-flight and the JSON give.

use std::process::Command;

use vrft::sim::{read_gain_set, simulate_with, Experiment, Vehicle};
use vrft::vrft::eval::evaluate;
use vrft::vrft::{ControllerClass, Gains, ReferenceModel};

/// Mean over the axes of J_r of the simulator's doublets flown with `g`.
fn flown_j_r(g: &Gains, class: ControllerClass) -> f64 {
    let v = Vehicle::default();
    let sig = simulate_with(&v, g, class, &Experiment::doublet(), 1).unwrap();
    // J_r does not depend on M_o; any model serves the evaluation
    let mo = ReferenceModel::second_order(10.0, 0.7, 0, v.ts).unwrap();
    let ax = evaluate(&sig, &mo, 0.0).unwrap();
    ax.iter().map(|a| a.j_r).sum::<f64>() / ax.len() as f64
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
    let tuned = flown_j_r(&set.gains, class);
    let base = flown_j_r(&Gains::baseline(), ControllerClass::Px4);
    assert!(tuned < 0.95 * base, "tuned J_r {tuned} baseline {base}");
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
