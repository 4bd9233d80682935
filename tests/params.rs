//! Parameter files, completions and man pages through the binary (issue 8, items 1, 4 and 5).
//!
//! The files are parsed the way the ground stations parse them: ArduPilot `.param` as Mission
//! Planner (split on comma, space or tab, skip `#` lines, exactly two tokens) and MAVProxy
//! (commas to spaces, split on whitespace); PX4 `.params` as QGroundControl (skip `#` lines,
//! split on tabs, five tokens: vehicle id, component id, name, value, MAV_PARAM_TYPE). The
//! values are checked against the JSON gains of the same tune (`--format json`), the
//! independent machine interface.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{sim_prbs, text, vrft};

fn tmpdir(name: &str) -> common::Scratch {
    common::tmpdir("params", name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The tune's gains as `vrft tune --format json` reports them.
fn json_gains(file: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["tune", s(file), "--format", "json"];
    args.extend_from_slice(extra);
    let o = vrft(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["gains"].clone()
}

fn cell(g: &serde_json::Value, m: &str, i: usize) -> f64 {
    g[m][i][i]
        .as_f64()
        .unwrap_or_else(|| panic!("gains.{m}[{i}][{i}]"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1e-300)
}

/// Mission Planner's reading: skip `#` lines, split on comma/space/tab, exactly two tokens.
/// Also checks MAVProxy's reading (commas to spaces, whitespace split) gives the same.
fn parse_ardupilot(file: &str) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for line in file.lines() {
        if line.starts_with('#') {
            continue;
        }
        let mp: Vec<&str> = line
            .split([',', ' ', '\t'])
            .filter(|t| !t.is_empty())
            .collect();
        assert_eq!(mp.len(), 2, "Mission Planner needs two tokens: {line:?}");
        let mavproxy = line.replace(',', " ");
        let mv: Vec<&str> = mavproxy.split_whitespace().collect();
        assert_eq!(mv, mp, "MAVProxy reads {line:?} differently");
        assert!(mp[0].len() <= 16, "name longer than 16: {}", mp[0]);
        assert!(
            mp[0]
                .bytes()
                .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_'),
            "{}",
            mp[0]
        );
        let v: f64 = mp[1]
            .parse()
            .unwrap_or_else(|_| panic!("value of {line:?}"));
        assert!(
            out.insert(mp[0].to_string(), v).is_none(),
            "duplicate {}",
            mp[0]
        );
    }
    out
}

/// QGroundControl's reading: skip `#` lines, five tab-separated tokens, ids 1 1, type 9.
fn parse_qgc(file: &str) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for line in file.lines() {
        if line.starts_with('#') {
            continue;
        }
        let t: Vec<&str> = line.split('\t').collect();
        assert_eq!(t.len(), 5, "QGC needs five tab-separated tokens: {line:?}");
        assert_eq!(
            (t[0], t[1]),
            ("1", "1"),
            "vehicle and component id: {line:?}"
        );
        assert_eq!(t[4], "9", "MAV_PARAM_TYPE_REAL32: {line:?}");
        assert!(t[2].len() <= 16, "name longer than 16: {}", t[2]);
        let v: f64 = t[3].parse().unwrap_or_else(|_| panic!("value of {line:?}"));
        assert!(
            out.insert(t[2].to_string(), v).is_none(),
            "duplicate {}",
            t[2]
        );
    }
    out
}

#[test]
fn ardupilot_file_from_the_csv_fixture_loads_as_the_ground_stations_read_it() {
    let d = tmpdir("ap-csv");
    let fixture = Path::new("fixtures/id_prbs.csv");
    let out = d.join("tuned.param");
    let o = vrft(&["tune", s(fixture), "--params", "ardupilot", "-o", s(&out)]);
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(o.stdout.is_empty(), "the file goes to -o, not stdout");
    let file = std::fs::read_to_string(&out).unwrap();
    let p = parse_ardupilot(&file);
    let g = json_gains(fixture, &[]);
    let want = [
        ("ATC_RAT_RLL_P", cell(&g, "inner_p", 0)),
        ("ATC_RAT_RLL_I", cell(&g, "inner_i", 0)),
        ("ATC_RAT_RLL_D", cell(&g, "inner_d", 0)),
        ("ATC_RAT_PIT_P", cell(&g, "inner_p", 1)),
        ("ATC_RAT_PIT_I", cell(&g, "inner_i", 1)),
        ("ATC_RAT_PIT_D", cell(&g, "inner_d", 1)),
        ("ATC_ANG_RLL_P", cell(&g, "outer_p", 0)),
        ("ATC_ANG_PIT_P", cell(&g, "outer_p", 1)),
    ];
    assert_eq!(p.len(), want.len(), "{file}");
    for (name, v) in want {
        let got = p[name];
        assert!(close(got, v), "{name}: file {got}, JSON {v}");
    }
    // every other line is a full-line comment; the file says its units and what MIMO dropped
    assert!(file.lines().all(|l| l.starts_with('#') || l.contains(',')));
    assert!(file.contains("per rad/s"), "{file}");
    assert!(file.contains("roll<-pitch"), "{file}");
    assert!(
        file.contains("simulated doublets on the default vehicle"),
        "{file}"
    );
    assert!(
        file.contains("the log has none of these parameters"),
        "{file}"
    );
    // the CSV's gains are of the PX4 form: the ArduPilot file warns about the derivative
    assert!(
        err.contains("warning: the gains were tuned for the PX4 form"),
        "{err}"
    );
    assert!(
        err.contains("dropping the cross terms multiplies the coupling by"),
        "{err}"
    );
    assert!(
        err.contains("full MIMO") && err.contains("diagonal"),
        "{err}"
    );

    // never overwritten without --force; the refused run leaves the file as it was
    std::fs::write(&out, "ATC_RAT_RLL_P,1\n").unwrap();
    let o = vrft(&["tune", s(fixture), "--params", "ardupilot", "-o", s(&out)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("--force"), "{}", text(&o.stderr));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "ATC_RAT_RLL_P,1\n");
    let o = vrft(&[
        "tune",
        s(fixture),
        "--params",
        "ardupilot",
        "-o",
        s(&out),
        "--force",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(o.stderr.is_empty(), "--quiet: {}", text(&o.stderr));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), file);
    // without -o the file goes to stdout
    let o = vrft(&["tune", s(fixture), "--params", "ardupilot", "--quiet"]);
    assert!(o.status.success());
    assert_eq!(text(&o.stdout), file);
}

#[test]
fn ardupilot_file_from_a_simulated_bin_shows_the_change_against_its_parameters() {
    let d = tmpdir("ap-bin");
    let bin = d.join("id.bin");
    sim_prbs(&bin, &[]);
    let out = d.join("tuned.param");
    let tune = ["--siso", "--controller", "px4"];
    let mut args = vec!["tune", s(&bin), "--params", "ardupilot", "-o", s(&out)];
    args.extend_from_slice(&tune);
    let o = vrft(&args);
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    // SISO: no MIMO note; PX4-form gains for ArduPilot: the derivative warning
    assert!(!err.contains("cross terms"), "{err}");
    assert!(
        err.contains("warning: the gains were tuned for the PX4 form"),
        "{err}"
    );
    let file = std::fs::read_to_string(&out).unwrap();
    let p = parse_ardupilot(&file);
    assert_eq!(p.len(), 8, "{file}");
    let g = json_gains(&bin, &tune);
    assert!(close(p["ATC_RAT_RLL_P"], cell(&g, "inner_p", 0)));
    assert!(close(p["ATC_RAT_PIT_I"], cell(&g, "inner_i", 1)));
    assert!(close(p["ATC_RAT_PIT_D"], cell(&g, "inner_d", 1)));
    assert!(close(p["ATC_ANG_PIT_P"], cell(&g, "outer_p", 1)));
    // the simulator flew (and logged, as float32 PARM values) the Table 1 baseline
    for (name, old) in [
        ("ATC_RAT_RLL_P", 0.15f32),
        ("ATC_RAT_PIT_I", 0.05),
        ("ATC_RAT_RLL_D", 0.003),
        ("ATC_ANG_PIT_P", 6.5),
    ] {
        let new = p[name];
        let ratio = new / f64::from(old);
        let line = format!("{name:<16} {old} -> {new} ({ratio:.3}x)");
        assert!(err.contains(&line), "stderr lacks {line:?}:\n{err}");
        assert!(
            file.contains(&format!("#   {line}")),
            "file lacks {line:?}:\n{file}"
        );
    }
}

#[test]
fn an_undefined_outer_loop_leaves_the_angle_gains_out_and_says_why() {
    // a flight whose inner fit has an unstable inverse gives no outer loop (METHOD §7); the
    // ArduPilot-form tune of the simulator's ArduPilot-form flight is one today. Whichever way
    // the fit goes, the file must agree with the JSON: angle gains exactly when they exist.
    let d = tmpdir("outer");
    let bin = d.join("id.bin");
    sim_prbs(&bin, &["--controller", "ardupilot"]);
    // the paper's models (manual mode); an undefined outer loop fails the gate, so the file is
    // written only with --allow-unsafe (tests/gate.rs checks the refusal)
    let manual = [
        "--siso",
        "--inner",
        "20,0.4",
        "--outer",
        "10,0.7",
        "--allow-unsafe",
    ];
    let mut args = vec!["tune", s(&bin), "--params", "ardupilot"];
    args.extend_from_slice(&manual);
    let o = vrft(&args);
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    let file = text(&o.stdout);
    let p = parse_ardupilot(&file);
    let g = json_gains(&bin, &manual);
    if g["outer_p"].is_null() {
        assert_eq!(p.len(), 6, "{file}");
        assert!(!p.contains_key("ATC_ANG_RLL_P") && !p.contains_key("ATC_ANG_PIT_P"));
        let why = "ATC_ANG_RLL_P and ATC_ANG_PIT_P are not in the file: the outer (angle) loop is undefined";
        assert!(err.contains(&format!("warning: {why}")), "{err}");
        assert!(file.contains(&format!("# WARNING: {why}")), "{file}");
    } else {
        eprintln!("note: the outer loop is defined on this flight; checked the 8 gains instead");
        assert_eq!(p.len(), 8, "{file}");
        assert!(close(p["ATC_ANG_RLL_P"], cell(&g, "outer_p", 0)));
    }
    assert!(close(p["ATC_RAT_RLL_I"], cell(&g, "inner_i", 0)));
}

#[test]
fn px4_file_from_a_ulog_keeps_the_logs_k_and_divides_by_it() {
    use vrft::sim::{simulate, Experiment, ExperimentKind, Vehicle};
    let d = tmpdir("px4");
    let mut e = Experiment::prbs();
    if let ExperimentKind::Prbs(p) = &mut e.kind {
        p.duration = 10.0;
    }
    let g0 = vrft::vrft::Gains::baseline();
    let sig = simulate(&Vehicle::default(), &g0, &e, 1).unwrap();
    // the log's controller: roll with K = 2 (P, I, D halved), pitch without K (firmware < 1.12)
    let mut params = vrft::log::px4_params(&g0);
    for (k, v) in [
        ("MC_ROLLRATE_K", 2.0),
        ("MC_ROLLRATE_P", 0.075),
        ("MC_ROLLRATE_I", 0.025),
        ("MC_ROLLRATE_D", 0.0015),
    ] {
        params.insert(k.to_string(), v);
    }
    let ulg = d.join("id.ulg");
    let mut bytes = Vec::new();
    vrft::log::ulog::write(&sig, &params, &mut bytes).unwrap();
    std::fs::write(&ulg, bytes).unwrap();

    let out = d.join("tuned.params");
    let o = vrft(&["tune", s(&ulg), "--params", "px4", "-o", s(&out)]);
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    let file = std::fs::read_to_string(&out).unwrap();
    let mut lines = file.lines();
    assert_eq!(lines.next(), Some("# Onboard parameters for Vehicle 1"));
    assert!(file.contains("\n# Vehicle-Id Component-Id Name Value Type\n1\t1\t"));
    let p = parse_qgc(&file);
    // no MC_PITCHRATE_K line: the log's firmware has no pitch K (K = 1 on board)
    assert_eq!(p.len(), 9, "{file}");
    assert!(!p.contains_key("MC_PITCHRATE_K"));
    let g = json_gains(&ulg, &[]);
    assert_eq!(p["MC_ROLLRATE_K"], 2.0);
    for (ax, i, k) in [("ROLL", 0, 2.0), ("PITCH", 1, 1.0)] {
        for (suffix, m) in [("P", "inner_p"), ("I", "inner_i"), ("D", "inner_d")] {
            let name = format!("MC_{ax}RATE_{suffix}");
            let got = p[&name] * k;
            let written_k = p.get(&format!("MC_{ax}RATE_K")).copied().unwrap_or(1.0);
            assert_eq!(written_k, k);
            assert!(
                close(got, cell(&g, m, i)),
                "{name} x K = {got}, JSON {}",
                cell(&g, m, i)
            );
        }
        assert!(close(p[&format!("MC_{ax}_P")], cell(&g, "outer_p", i)));
    }
    assert!(err.contains("MC_ROLLRATE_K = 2 kept from the log"), "{err}");
    let new = p["MC_ROLLRATE_P"];
    assert!(
        err.contains(&format!(
            "MC_ROLLRATE_P    0.075 -> {new} ({:.3}x)",
            new / 0.075
        )),
        "{err}"
    );
    assert!(err.contains("MC_PITCHRATE_K is not written"), "{err}");
    // PX4-form gains into a PX4 file: no derivative warning
    assert!(!err.contains("warning: the gains were tuned"), "{err}");
}

#[test]
fn the_mimo_cost_is_flown_on_the_vehicle_given() {
    let d = tmpdir("vehicle");
    let v = d.join("heavy.toml");
    let mut veh = vrft::sim::Vehicle::default();
    veh.inertia.xx *= 1.5;
    veh.inertia.yy *= 1.5;
    std::fs::write(&v, veh.to_toml_string().unwrap()).unwrap();
    let fixture = "fixtures/id_prbs.csv";
    let o = vrft(&["tune", fixture, "--params", "px4", "--vehicle", s(&v)]);
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("simulated doublets on the vehicle of `heavy.toml`"),
        "{err}"
    );
    let other = vrft(&["tune", fixture, "--params", "px4"]);
    let line = |e: &str| {
        e.lines()
            .find(|l| l.trim_start().starts_with("full MIMO"))
            .map(str::to_string)
    };
    assert_ne!(
        line(&err),
        line(&text(&other.stderr)),
        "the vehicle changed nothing"
    );
    // a vehicle file that is not there is an error, not a silent default
    let o = vrft(&[
        "tune",
        fixture,
        "--params",
        "px4",
        "--vehicle",
        "/nonexistent.toml",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("nonexistent.toml"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn completions_name_the_subcommands_and_flags() {
    let o = vrft(&["completions", "bash"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let b = text(&o.stdout);
    for w in [
        "tune",
        "eval",
        "inspect",
        "sim",
        "validate",
        "demo",
        "completions",
        "man",
    ] {
        assert!(b.contains(w), "bash completion lacks {w}");
    }
    for f in [
        "--params",
        "--mimo",
        "--instrument",
        "--experiment",
        "--quiet",
        "ardupilot",
    ] {
        assert!(b.contains(f), "bash completion lacks {f}");
    }
    for shell in ["zsh", "fish", "powershell", "elvish"] {
        let o = vrft(&["completions", shell]);
        assert!(o.status.success(), "{shell}: {}", text(&o.stderr));
        assert!(text(&o.stdout).contains("--params"), "{shell}");
    }
    assert_eq!(vrft(&["completions", "tcsh"]).status.code(), Some(2));
}

#[test]
fn man_pages_are_roff_with_one_per_subcommand() {
    let o = vrft(&["man"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let page = text(&o.stdout);
    assert!(
        page.contains(".TH VRFT 1"),
        "{}",
        &page[..page.len().min(300)]
    );
    assert!(page.contains(".SH NAME") && page.contains(".SH SUBCOMMANDS"));
    let d = tmpdir("man");
    let o = vrft(&["man", "-o", s(&d), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for name in [
        "vrft.1",
        "vrft-tune.1",
        "vrft-eval.1",
        "vrft-completions.1",
        "vrft-man.1",
    ] {
        let t = std::fs::read_to_string(d.join(name)).unwrap_or_else(|_| panic!("{name}"));
        assert!(t.starts_with(".ie") || t.contains(".TH "), "{name}");
    }
    let tune = std::fs::read_to_string(d.join("vrft-tune.1")).unwrap();
    assert!(
        tune.contains(".TH VRFT-TUNE 1") && tune.contains("params"),
        "{tune}"
    );
    // existing pages are kept unless --force
    let o = vrft(&["man", "-o", s(&d)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("--force"));
    assert!(vrft(&["man", "-o", s(&d), "--force", "--quiet"])
        .status
        .success());
}

/// Yaw tuned from a simulated flight with yaw excitation: both files carry the yaw rows, equal
/// to the JSON's `gains.yaw` (PX4 with K = 1: the CSV has no parameters), and a tune with yaw left
/// out (`--axes roll,pitch`) writes none.
#[test]
fn yaw_rows_in_both_files_equal_the_json_yaw_gains() {
    let d = tmpdir("yaw");
    let csv = d.join("id.csv");
    sim_prbs(&csv, &["--axes", "roll,pitch,yaw"]);
    let g = json_gains(&csv, &["--axes", "roll,pitch,yaw"]);
    let y = |k: &str| {
        g["yaw"][k]
            .as_f64()
            .unwrap_or_else(|| panic!("gains.yaw.{k}"))
    };
    for (fw, rows) in [
        (
            "px4",
            [
                ("MC_YAWRATE_P", "inner_p"),
                ("MC_YAWRATE_I", "inner_i"),
                ("MC_YAWRATE_D", "inner_d"),
                ("MC_YAW_P", "outer_p"),
            ],
        ),
        (
            "ardupilot",
            [
                ("ATC_RAT_YAW_P", "inner_p"),
                ("ATC_RAT_YAW_I", "inner_i"),
                ("ATC_RAT_YAW_D", "inner_d"),
                ("ATC_ANG_YAW_P", "outer_p"),
            ],
        ),
    ] {
        let out = d.join(format!("{fw}.params"));
        let o = vrft(&[
            "tune",
            s(&csv),
            "--axes",
            "roll,pitch,yaw",
            "--params",
            fw,
            "-o",
            s(&out),
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let file = std::fs::read_to_string(&out).unwrap();
        let p = if fw == "px4" {
            parse_qgc(&file)
        } else {
            parse_ardupilot(&file)
        };
        for (name, key) in rows {
            assert!(
                close(p[name], y(key)),
                "{name} = {} against gains.yaw.{key} = {}",
                p[name],
                y(key)
            );
        }
        if fw == "px4" {
            assert_eq!(p["MC_YAWRATE_K"], 1.0);
        }
        let none = d.join(format!("{fw}-pair.params"));
        let o = vrft(&[
            "tune",
            s(&csv),
            "--axes",
            "roll,pitch",
            "--params",
            fw,
            "-o",
            s(&none),
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let file = std::fs::read_to_string(&none).unwrap();
        assert!(!file.contains("YAW"), "{file}");
    }
}
