//! The binary end to end (issue 2): tuning and evaluating canonical CSVs, the JSON interface,
//! output files (never overwritten without --force), and every bad-input case giving a clear
//! message with exit code 1 and no panic.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::*;
use vrft::signals::{csv, Channel, Signals};

fn tmpdir(name: &str) -> common::Scratch {
    common::tmpdir("cli", name)
}

fn write_csv(path: &Path, s: &Signals) {
    let mut buf = Vec::new();
    csv::write(s, &mut buf).unwrap();
    std::fs::write(path, buf).unwrap();
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn exact_csv(dir: &Path) -> PathBuf {
    let s = exact_plant_data(&ExactSetup::new(cstar_mimo(), 0));
    let p = dir.join("flight.csv");
    write_csv(&p, &s);
    p
}

/// `vrft tune FILE EXTRA… --inner 20,0.4 --outer 10,0.7 --initial zero --format json`: the
/// paper's models, the exact regression.
fn tune_json(f: &Path, extra: &[&str]) -> Output {
    let file = f.to_str().unwrap();
    let models = [
        "--inner",
        "20,0.4",
        "--outer",
        "10,0.7",
        "--initial",
        "zero",
        "--format",
        "json",
    ];
    vrft(&[&["tune", file], extra, &models].concat())
}

#[test]
fn tune_json_has_the_documented_shape_and_recovers_cstar() {
    let d = tmpdir("json");
    let f = exact_csv(&d);
    let o = tune_json(&f, &["--mimo"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["mode"], "mimo");
    assert_eq!(v["ts"], 0.004);
    for k in ["omega", "zeta", "delay", "num", "den"] {
        assert!(
            v["reference"]["inner"].get(k).is_some(),
            "reference.inner.{k}"
        );
        assert!(
            v["reference"]["outer"].get(k).is_some(),
            "reference.outer.{k}"
        );
    }
    assert_eq!(v["reference"]["inner"]["omega"], 20.0);
    assert_eq!(v["instrument"]["signal"], "excitation");
    assert_eq!(v["instrument"]["lag"], 10);
    for k in ["equations", "condition", "residual_rms"] {
        assert!(v["diagnostics"][k].is_number(), "diagnostics.{k}");
    }
    let w = &v["windows"].as_array().unwrap()[0];
    for k in ["axis", "start_s", "end_s", "samples"] {
        assert!(w.get(k).is_some(), "windows[].{k}");
    }
    for w in v["warnings"].as_array().unwrap() {
        let code = w["code"].as_str().unwrap();
        assert!(
            code.contains('.') && !w["message"].as_str().unwrap().is_empty(),
            "{w}"
        );
    }
    let c = cstar_mimo();
    let m = |name: &str, r: usize, col: usize| v["gains"][name][r][col].as_f64().unwrap();
    for (name, want) in [
        ("inner_p", c.inner_p),
        ("inner_i", c.inner_i),
        ("inner_d", c.inner_d),
        ("outer_p", c.outer_p),
    ] {
        for r in 0..2 {
            for col in 0..2 {
                let got = m(name, r, col);
                let w = want[(r, col)];
                assert!(
                    ((got - w) / w).abs() < 1e-6,
                    "{name}[{r}][{col}] = {got}, want {w}"
                );
            }
        }
    }
}

#[test]
fn every_output_format_renders() {
    let d = tmpdir("formats");
    let f = exact_csv(&d);
    for fmt in ["table", "toml", "csv", "markdown"] {
        let o = vrft(&[
            "tune",
            f.to_str().unwrap(),
            "--siso",
            "--inner",
            "20,0.4",
            "--outer",
            "10,0.7",
            "--format",
            fmt,
        ]);
        assert!(o.status.success(), "{fmt}: {}", stderr(&o));
        let out = String::from_utf8(o.stdout).unwrap();
        assert!(!out.is_empty());
        match fmt {
            "toml" => {
                let t: toml::Table = out.parse().unwrap();
                assert_eq!(t["mode"].as_str(), Some("siso"));
            }
            "csv" => assert_eq!(out.lines().count(), 17),
            "markdown" => assert!(out.contains("| K_P^I |")),
            _ => assert!(out.contains("K_D^I")),
        }
    }
}

#[test]
fn output_file_is_not_overwritten_without_force() {
    let d = tmpdir("force");
    let f = exact_csv(&d);
    let out = d.join("gains.json");
    std::fs::write(&out, "precious").unwrap();
    let to_out = [
        "tune",
        f.to_str().unwrap(),
        "--format",
        "json",
        "-o",
        out.to_str().unwrap(),
    ];
    let o = vrft(&to_out);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("already exists; pass --force"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious");
    let o = vrft(&[&to_out[..], &["--force"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(o.stdout.is_empty(), "result goes to the file, not stdout");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["mode"], "mimo");
    // no temporary files left behind
    let left: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(left.is_empty());
}

#[test]
fn eval_scores_a_doublet() {
    let d = tmpdir("eval");
    let mut s = Signals::zeros(1000, 0.004, 10.0);
    let mo = vrft::vrft::ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap();
    for k in 200..253 {
        s.get_mut(Channel::PitchSp)[k] = 0.39;
    }
    for k in 253..305 {
        s.get_mut(Channel::PitchSp)[k] = -0.39;
    }
    let resp = mo.filter(s.get(Channel::PitchSp), 0.0);
    *s.get_mut(Channel::Pitch) = resp.iter().map(|v| v * 1.1).collect();
    s.get_mut(Channel::Roll)[250] = 0.05;
    let f = d.join("doublet.csv");
    write_csv(&f, &s);
    let o = vrft(&["eval", f.to_str().unwrap(), "--format", "json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let a = &v["axes"].as_array().unwrap();
    assert_eq!(a.len(), 1);
    assert_eq!(a[0]["axis"], "pitch");
    assert_eq!(a[0]["samples"], 105);
    let jm: f64 = (200..305).map(|k| (0.1 * resp[k]).powi(2)).sum::<f64>() / 105.0;
    assert!((a[0]["j_m"].as_f64().unwrap() - jm).abs() < 1e-15);
    let cr = (0.05f64 * 0.05 / 105.0).sqrt();
    assert!((a[0]["coupling_rms"].as_f64().unwrap() - cr).abs() < 1e-15);
    for k in ["start_s", "end_s", "j_r"] {
        assert!(a[0][k].is_number());
    }
}

/// A valid canonical CSV text of a few rows.
fn good_text(rows: usize) -> String {
    let mut s = Signals::zeros(rows, 0.004, 1.0);
    for (k, v) in s.get_mut(Channel::RollExc).iter_mut().enumerate() {
        *v = if k % 3 == 0 { 0.1 } else { -0.1 };
    }
    let mut buf = Vec::new();
    csv::write(&s, &mut buf).unwrap();
    String::from_utf8(buf).unwrap()
}

fn bad_case(name: &str, text: &str, args: &[&str], expect: &[&str]) {
    let d = tmpdir(name);
    let f = d.join("bad.csv");
    std::fs::write(&f, text).unwrap();
    let before = std::fs::read(&f).unwrap();
    let mut a = vec!["tune", f.to_str().unwrap()];
    a.extend_from_slice(args);
    let o = vrft(&a);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{name}: exit code, stderr: {e}");
    assert!(!e.contains("panicked"), "{name}: panic: {e}");
    assert!(e.starts_with("error: "), "{name}: {e}");
    for x in expect {
        assert!(e.contains(x), "{name}: expected `{x}` in: {e}");
    }
    assert_eq!(std::fs::read(&f).unwrap(), before, "{name}: input changed");
}

#[test]
fn bad_input_gives_a_clear_error_and_exit_code_1() {
    let good = good_text(400);
    let header = good.lines().next().unwrap().to_string();
    bad_case(
        "missing",
        &good.replace(",pitch_exc", ""),
        &[],
        &["bad.csv", "line 1", "column `pitch_exc` is missing"],
    );
    bad_case(
        "dup",
        &good.replacen(",roll_cmd,", ",roll_rate,", 1),
        &[],
        &["column `roll_rate` appears twice", "columns 6 and 10"],
    );
    let mut lines: Vec<String> = good.lines().map(String::from).collect();
    let mut text_field = lines.clone();
    let mut cells: Vec<String> = text_field[3].split(',').map(String::from).collect();
    cells[5] = "abc".into();
    text_field[3] = cells.join(",");
    bad_case(
        "text",
        &(text_field.join("\n") + "\n"),
        &[],
        &["line 4", "column `roll_rate` (6)", "`abc` is not a number"],
    );
    for (n, bad) in [("nan", "NaN"), ("inf", "inf")] {
        let mut t = lines.clone();
        let mut c: Vec<String> = t[7].split(',').map(String::from).collect();
        c[9] = bad.into();
        t[7] = c.join(",");
        bad_case(
            n,
            &(t.join("\n") + "\n"),
            &[],
            &["line 8", "column `roll_cmd` (10)", "not a finite number"],
        );
    }
    bad_case("empty", "", &[], &["bad.csv", "is empty"]);
    bad_case(
        "header-only",
        &(header.clone() + "\n"),
        &[],
        &["is empty: header only"],
    );
    let mut back = lines.clone();
    back.swap(10, 11);
    bad_case(
        "backwards",
        &(back.join("\n") + "\n"),
        &[],
        &["line 12", "time goes from", "increasing time order"],
    );
    // a gap of 10 samples: too irregular to trust
    let gap: Vec<String> = lines
        .iter()
        .enumerate()
        .filter(|(i, _)| !(50..60).contains(i))
        .map(|(_, l)| l.clone())
        .collect();
    bad_case(
        "irregular",
        &(gap.join("\n") + "\n"),
        &[],
        &["line 51", "too irregular"],
    );
    let short_row = {
        let mut t = lines.clone();
        t[5] = "1.0,2.0".into();
        t.join("\n") + "\n"
    };
    bad_case("short-row", &short_row, &[], &["line 6", "fields"]);
    // no excitation at all
    let zero_exc = good.replace("0.1", "0").replace("-0", "0");
    bad_case(
        "no-excitation",
        &zero_exc,
        &[],
        &["no excitation found", "--window"],
    );
    // only roll excited: the MIMO fit has no pitch information
    let d = tmpdir("rank");
    let mut setup = ExactSetup::new(cstar_siso(), 0);
    setup.excite = [true, false];
    let s = exact_plant_data(&setup);
    let mut buf = Vec::new();
    csv::write(&s, &mut buf).unwrap();
    let _ = d;
    lines.clear();
    bad_case(
        "rank",
        &String::from_utf8(buf).unwrap(),
        &["--mimo"],
        &[
            "only roll was excited",
            "pitch has none",
            "--window pitch:START:END",
        ],
    );
    // the same flight tuned SISO: refused the same way, and neither refusal advises the other
    // mode, which the data cannot support either
    bad_case(
        "siso-axis",
        &String::from_utf8({
            let mut b = Vec::new();
            csv::write(&s, &mut b).unwrap();
            b
        })
        .unwrap(),
        &["--siso"],
        &["only roll was excited", "pitch has none"],
    );
    for mode in ["--siso", "--mimo"] {
        let d = tmpdir("one-axis-advice");
        let f = d.join("one.csv");
        let mut b = Vec::new();
        csv::write(&s, &mut b).unwrap();
        std::fs::write(&f, b).unwrap();
        let e = stderr(&vrft(&["tune", f.to_str().unwrap(), mode]));
        assert!(!e.contains("or tune --"), "{mode}: advises a mode: {e}");
    }
    bad_case(
        "bad-model",
        &good,
        &["--inner", "0,0.4"],
        &["--inner", "must be positive"],
    );
    bad_case(
        "bad-model-zeta",
        &good,
        &["--outer", "10,-1"],
        &["--outer", "damping"],
    );
    bad_case(
        "bad-tf",
        &good,
        &["--inner-tf", "0,0.5/1,-1.5"],
        &["unstable"],
    );
    bad_case(
        "bad-dc",
        &good,
        &["--inner-tf", "0,0.003131,0.003065/1,-1.932,0.938"],
        &["DC gain", "must be 1"],
    );
    bad_case(
        "bad-window",
        &good,
        &["--window", "5:x"],
        &["--window `5:x`"],
    );
    bad_case(
        "empty-window",
        &good,
        &["--window", "500:600"],
        &["holds no samples"],
    );
}

#[test]
fn jittered_grid_is_resampled_with_a_warning() {
    let d = tmpdir("jitter");
    let s = exact_plant_data(&ExactSetup::new(cstar_mimo(), 0));
    let mut buf = Vec::new();
    csv::write(&s, &mut buf).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let out: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i > 0 && i % 7 == 0 {
                let (t, rest) = l.split_once(',').unwrap();
                let t: f64 = t.parse().unwrap();
                format!("{},{rest}", t + 0.0004)
            } else {
                l.to_string()
            }
        })
        .collect();
    let f = d.join("jitter.csv");
    std::fs::write(&f, out.join("\n") + "\n").unwrap();
    let o = vrft(&["tune", f.to_str().unwrap(), "--format", "json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("not uniform"), "{}", stderr(&o));
}

#[test]
fn missing_file_and_unknown_format() {
    let o = vrft(&["tune", "/nonexistent/flight.csv"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("cannot read `/nonexistent/flight.csv`"),
        "{}",
        stderr(&o)
    );
    let d = tmpdir("unknown");
    let f = d.join("notes.txt");
    std::fs::write(&f, "hello").unwrap();
    let o = vrft(&["tune", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("cannot tell the format"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn usage_errors_exit_2() {
    let o = vrft(&["tune"]);
    assert_eq!(o.status.code(), Some(2));
    let o = vrft(&["tune", "x.csv", "--mimo", "--siso"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_log_without_excitation_falls_back_to_the_input_instrument_with_a_warning() {
    let d = tmpdir("noexc");
    let mut s = exact_plant_data(&ExactSetup::new(cstar_mimo(), 0));
    s.get_mut(Channel::RollExc)
        .iter_mut()
        .for_each(|v| *v = 0.0);
    s.get_mut(Channel::PitchExc)
        .iter_mut()
        .for_each(|v| *v = 0.0);
    let f = d.join("noexc.csv");
    write_csv(&f, &s);
    let t1 = s.time_s[s.len() - 1];
    let span = format!("{}:{}", s.time_s[0], t1);
    let o = tune_json(&f, &["--window", &span]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("no excitation signal"),
        "{}",
        stderr(&o)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["instrument"]["signal"], "input");
    // noise-free data: the input instrument is exact too
    let got = v["gains"]["inner_p"][0][1].as_f64().unwrap();
    let want = cstar_mimo().inner_p[(0, 1)];
    assert!(((got - want) / want).abs() < 1e-6, "{got} vs {want}");
    // asking for the excitation instrument explicitly is an error that says why
    let o = vrft(&[
        "tune",
        f.to_str().unwrap(),
        "--window",
        &span,
        "--instrument",
        "excitation",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("needs the logged excitation"),
        "{}",
        stderr(&o)
    );
}
