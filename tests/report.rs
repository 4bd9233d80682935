//! `vrft report` through the binary (issue 8, item 2): the HTML page is well-formed XHTML-style
//! HTML5 with one SVG per expected plot (each with a viewBox and path data), it carries the
//! gains `vrft tune --format json` gives for the same file and the windows' times; the Markdown
//! report links its plots, which are written beside it; nothing is overwritten without --force.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vrft-report-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn vrft(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vrft"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

fn ok(dir: &Path, args: &[&str]) -> Output {
    let o = vrft(dir, args);
    assert!(
        o.status.success(),
        "vrft {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Runs `vrft report ARGS… -o OUT` in `dir` (asserting success) and returns the report's text.
fn report(dir: &Path, out: &str, args: &[&str]) -> String {
    ok(dir, &[&["report"], args, &["-o", out]].concat());
    std::fs::read_to_string(dir.join(out)).unwrap()
}

/// An identification flight, its SISO and MIMO tunings as JSON, and doublets flown with each.
fn flights(dir: &Path) {
    ok(dir, &["sim", "--experiment", "prbs", "-o", "id.csv"]);
    ok(
        dir,
        &[
            "tune",
            "id.csv",
            "--siso",
            "--format",
            "json",
            "-o",
            "siso.json",
        ],
    );
    ok(
        dir,
        &["tune", "id.csv", "--format", "json", "-o", "mimo.json"],
    );
    for mode in ["siso", "mimo"] {
        let (gains, out) = (format!("{mode}.json"), format!("d_{mode}.csv"));
        ok(
            dir,
            &[
                "sim",
                "--experiment",
                "doublet",
                "--gains",
                &gains,
                "-o",
                &out,
            ],
        );
    }
}

fn parse(text: &str) -> roxmltree::Document<'_> {
    let opts = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..Default::default()
    };
    roxmltree::Document::parse_with_options(text, opts)
        .unwrap_or_else(|e| panic!("not well-formed: {e}"))
}

fn svg_titles(doc: &roxmltree::Document) -> Vec<String> {
    doc.descendants()
        .filter(|n| n.has_tag_name("svg"))
        .map(|svg| {
            let vb = svg.attribute("viewBox").unwrap_or("");
            let nums: Vec<f64> = vb.split(' ').filter_map(|v| v.parse().ok()).collect();
            assert!(
                nums.len() == 4 && nums[2] > 0.0 && nums[3] > 0.0,
                "viewBox `{vb}`"
            );
            let title = svg
                .children()
                .find(|c| c.has_tag_name("title"))
                .and_then(|t| t.text())
                .unwrap_or("")
                .to_string();
            let d: usize = svg
                .descendants()
                .filter(|n| n.has_tag_name("path"))
                .map(|p| p.attribute("d").unwrap_or("").len())
                .sum();
            assert!(d > 20, "plot `{title}` has no path data");
            title
        })
        .collect()
}

/// The cells of the table whose caption is `caption`, row by row.
fn table(doc: &roxmltree::Document, caption: &str) -> Vec<Vec<String>> {
    let t = doc
        .descendants()
        .filter(|n| n.has_tag_name("table"))
        .find(|t| {
            t.children()
                .any(|c| c.has_tag_name("caption") && c.text() == Some(caption))
        })
        .unwrap_or_else(|| panic!("no table `{caption}`"));
    t.descendants()
        .filter(|n| n.has_tag_name("tbody"))
        .flat_map(|b| b.children().filter(|r| r.has_tag_name("tr")))
        .map(|r| {
            r.children()
                .filter(|c| c.has_tag_name("td"))
                .map(|c| c.text().unwrap_or("").to_string())
                .collect()
        })
        .collect()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn html_report_is_well_formed_and_carries_the_tunings() {
    let dir = tmpdir("html");
    flights(&dir);
    let o = ok(
        &dir,
        &[
            "report",
            "id.csv",
            "--doublets",
            "d_siso.csv=SISO",
            "--doublets",
            "d_mimo.csv=MIMO",
            "--sim-doublets",
            "-o",
            "report.html",
        ],
    );
    assert!(
        o.stdout.is_empty(),
        "the report goes to the file, not stdout"
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("wrote `report.html` (21 plots)"));
    let text = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(text.starts_with("<!DOCTYPE html>\n"));
    assert!(!text.contains("<script"), "no scripts");
    // the only URLs are XML namespaces: nothing is fetched
    for (i, _) in text.match_indices("http") {
        let near = &text[i..(i + 40).min(text.len())];
        assert!(
            near.starts_with("http://www.w3.org/1999/xhtml")
                || near.starts_with("http://www.w3.org/2000/svg"),
            "unexpected URL near `{near}`"
        );
    }
    let doc = parse(&text);
    assert!(doc.root_element().has_tag_name("html"));
    let titles = svg_titles(&doc);
    let mut want: Vec<String> = Vec::new();
    for ax in ["roll", "pitch"] {
        for p in ["attitude", "body rate", "moment command"] {
            want.push(format!("{ax}: {p}"));
        }
    }
    for ax in ["roll", "pitch"] {
        want.push(format!("{ax}: excitation ū"));
        want.push(format!("{ax}: spectrum"));
    }
    for mode in ["SISO", "MIMO"] {
        want.push(format!("{mode}: 95 % intervals of the diagonal gains"));
    }
    want.push("Reference models: unit-step responses".into());
    for tag in ["", " (simulated vehicle)"] {
        want.push(format!("roll doublets: response less trim{tag}"));
        want.push(format!("roll doublets: coupling, pitch angle{tag}"));
        want.push(format!("pitch doublets: response less trim{tag}"));
        want.push(format!("pitch doublets: coupling, roll angle{tag}"));
    }
    assert_eq!(titles, want);

    // the gains of `vrft tune --format json` on the same file, to the printed 6 digits
    for (mode, file) in [("SISO", "siso.json"), ("MIMO", "mimo.json")] {
        let j = json(&dir.join(file));
        let rows = table(&doc, &format!("{mode} gains"));
        for (name, key) in [
            ("K_P^O", "outer_p"),
            ("K_P^I", "inner_p"),
            ("K_I^I", "inner_i"),
            ("K_D^I", "inner_d"),
        ] {
            let row = rows
                .iter()
                .find(|r| r.first().map(String::as_str) == Some(name))
                .unwrap_or_else(|| panic!("{mode}: no row {name}"));
            let m = &j["gains"][key];
            for (c, (i, k)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                let want = m[i][k].as_f64().unwrap();
                // `value ± half-width`: the value before the ±
                let got: f64 = row[2 + c].split(" ± ").next().unwrap().parse().unwrap();
                assert!(
                    (got - want).abs() <= 5e-6 * want.abs() + 1e-300,
                    "{mode} {name}[{i}][{k}]: html {got}, json {want}"
                );
            }
        }
        assert_eq!(j["mode"], mode.to_lowercase());
    }
    // SISO has no cross terms; MIMO does
    let siso = json(&dir.join("siso.json"));
    assert_eq!(siso["gains"]["inner_p"][0][1].as_f64(), Some(0.0));

    // the windows' times, as the tunings report them
    let windows = table(&doc, "Windows");
    let mimo = json(&dir.join("mimo.json"));
    let ws = mimo["windows"].as_array().unwrap();
    assert_eq!(windows.len(), ws.len());
    for (row, w) in windows.iter().zip(ws) {
        assert_eq!(row[0], w["axis"].as_str().unwrap());
        assert_eq!(row[1], "excitation");
        assert_eq!(row[2], format!("{:.3}", w["start_s"].as_f64().unwrap()));
        assert_eq!(row[3], format!("{:.3}", w["end_s"].as_f64().unwrap()));
        assert_eq!(row[4], w["samples"].to_string());
        assert_eq!((row[5].as_str(), row[6].as_str()), ("used", "used"));
    }
    // the sim's flight: roll PRBS from 12 s, pitch from 35 s (2 s lead-in, 20 s, 3 s rest)
    assert_eq!(windows[0][2], "12.000");
    assert_eq!(windows[1][2], "35.000");
    // the doublet tables: flown and simulated, every controller and both axes
    let scores: Vec<Vec<String>> = doc
        .descendants()
        .filter(|n| n.has_tag_name("caption") && n.text() == Some("Doublet scores"))
        .count()
        .eq(&2)
        .then(|| table(&doc, "Doublet scores"))
        .expect("two doublet tables");
    // per flight and axis: one row per detected doublet, then the axis mean
    assert_eq!(scores.len(), 8);
    assert_eq!(scores[0][0], "SISO");
    assert_eq!(scores[4][0], "MIMO");
    // the flown doublets scored as `vrft eval` scores them: its `doublets` rows, then `axes`
    for (k, (file, label)) in [("d_siso.csv", "SISO"), ("d_mimo.csv", "MIMO")]
        .into_iter()
        .enumerate()
    {
        let ev = ok(&dir, &["eval", file, "--format", "json"]);
        let ev: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
        let ds = ev["doublets"].as_array().unwrap();
        assert_eq!(ds.len(), 2, "{file}: a roll and a pitch doublet");
        for (i, ax) in ["roll", "pitch"].into_iter().enumerate() {
            let row = &scores[4 * k + 2 * i];
            let mean = &scores[4 * k + 2 * i + 1];
            let d = &ds[i];
            assert_eq!(d["axis"], ax);
            assert_eq!((row[0].as_str(), row[2].as_str()), (label, ax));
            assert_eq!(row[3], format!("{} 1", d["rule"].as_str().unwrap()));
            assert_eq!(row[8], format!("{:.4e}", d["j_m"].as_f64().unwrap()));
            assert_eq!(row[9], format!("{:.4e}", d["j_r"].as_f64().unwrap()));
            assert_eq!(mean[3], "mean of 1");
            let a = &ev["axes"][i];
            assert_eq!(mean[8], format!("{:.4e}", a["j_m"].as_f64().unwrap()));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn markdown_report_writes_its_plots_beside_it() {
    let dir = tmpdir("md");
    ok(&dir, &["sim", "--experiment", "prbs", "-o", "id.csv"]);
    ok(&dir, &["report", "id.csv", "-o", "r.md"]);
    let md = std::fs::read_to_string(dir.join("r.md")).unwrap();
    let mut files: Vec<String> = std::fs::read_dir(dir.join("r_plots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files.len(), 13, "{files:?}"); // 6 flight, 4 excitation, 2 gain intervals, 1 models; no doublets
    for f in &files {
        assert!(md.contains(&format!("](r_plots/{f})")), "{f} not linked");
        let svg = std::fs::read_to_string(dir.join("r_plots").join(f)).unwrap();
        let doc = parse(&svg);
        assert!(doc.root_element().attribute("viewBox").is_some());
    }
    assert!(md.contains("## Gains"));
    assert!(md.contains("| K\\_P\\^I |"));
    // no temporary files or directories left behind
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".vrft-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");

    // never overwrite without --force; with it, both are replaced
    let o = vrft(&dir, &["report", "id.csv", "-o", "r.md"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    std::fs::write(dir.join("r_plots").join("stale.svg"), "x").unwrap();
    ok(&dir, &["report", "id.csv", "-o", "r.md", "--force"]);
    assert!(!dir.join("r_plots").join("stale.svg").exists());
    // the plot directory alone also blocks a new report of that name
    std::fs::remove_file(dir.join("r.md")).unwrap();
    let o = vrft(&dir, &["report", "id.csv", "-o", "r.md"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!dir.join("r.md").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_requests_fail_cleanly_and_write_nothing() {
    let dir = tmpdir("bad");
    ok(&dir, &["sim", "--experiment", "prbs", "-o", "id.csv"]);
    // an extension that says no format
    let o = vrft(&dir, &["report", "id.csv", "-o", "r.pdf"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains(".html or .md"));
    // a doublet file that is not there
    let o = vrft(
        &dir,
        &[
            "report",
            "id.csv",
            "--doublets",
            "nope.csv=SISO",
            "-o",
            "r.html",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.csv"));
    assert!(!dir.join("r.html").exists());
    // a flight with no excitation: neither tuning can run
    ok(&dir, &["sim", "--experiment", "doublet", "-o", "d.csv"]);
    let o = vrft(&dir, &["report", "d.csv", "-o", "r.html"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    // (`vrft tune`'s window selection refuses it before either mode runs)
    assert!(
        err.contains("cannot tune from `d.csv`") && err.contains("no excitation"),
        "{err}"
    );
    assert!(!dir.join("r.html").exists());
    // a usage error is exit 2
    assert_eq!(vrft(&dir, &["report", "id.csv"]).status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn spans_and_sources_follow_manual_windows() {
    let dir = tmpdir("manual");
    ok(&dir, &["sim", "--experiment", "prbs", "-o", "id.csv"]);
    // one window per axis, and one too short to use (left out, shaded grey)
    let pins = ["--window", "roll:12:32", "--window", "pitch:35:55"];
    let short = ["--window", "roll:33:33.1", "-q"];
    let text = report(&dir, "m.html", &[&["id.csv"], &pins[..], &short].concat());
    let doc = parse(&text);
    let w = table(&doc, "Windows");
    assert_eq!(w.len(), 3);
    assert_eq!(w[0][..5], ["roll", "manual", "12.000", "32.000", "5001"]);
    assert_eq!(w[2][5], "left out");
    assert!(text.contains("roll · manual"));
    assert!(
        text.contains(">left out</text>"),
        "the legend names the grey spans"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A doublet flight with a two-axis input: the simulator's doublets with the roll doublet's
/// set-point copied onto pitch 0.05 s later. The detector refuses both halves of that span
/// ("two-axis"), scores the lone pitch doublet, and the report lists the refusals, hatches
/// them on the plots, and scores what `vrft eval` scores.
#[test]
fn a_refused_span_of_a_doublet_flight_is_listed_with_why() {
    use vrft::signals::Channel;
    let dir = tmpdir("refused");
    ok(&dir, &["sim", "--experiment", "prbs", "-o", "id.csv"]);
    let mut s = vrft::sim::simulate_with(
        &vrft::sim::Vehicle::default(),
        &vrft::vrft::Gains::baseline(),
        Default::default(),
        &vrft::sim::Experiment::doublet(),
        1,
    )
    .unwrap();
    let lag = (0.05 / s.ts).round() as usize;
    let roll_sp = s.get(Channel::RollSp).to_vec();
    let pitch_sp = s.get_mut(Channel::PitchSp);
    for (k, v) in roll_sp.iter().enumerate() {
        if let Some(p) = pitch_sp.get_mut(k + lag) {
            *p += *v;
        }
    }
    let f = std::fs::File::create(dir.join("two.csv")).unwrap();
    vrft::signals::csv::write(&s, std::io::BufWriter::new(f)).unwrap();
    let ev = ok(&dir, &["eval", "two.csv", "--format", "json"]);
    let ev: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
    let ds = ev["doublets"].as_array().unwrap();
    assert_eq!(ds.len(), 1, "only the pitch doublet is scored: {ev}");
    assert_eq!(ds[0]["axis"], "pitch");
    let text = report(&dir, "r.html", &["id.csv", "--doublets", "two.csv=two"]);
    let doc = parse(&text);
    let scores = table(&doc, "Doublet scores");
    assert_eq!(scores.len(), 2, "{scores:?}");
    assert_eq!(scores[0][2], "pitch");
    assert_eq!(
        scores[0][8],
        format!("{:.4e}", ds[0]["j_m"].as_f64().unwrap())
    );
    let refused = table(
        &doc,
        "Spans the detector refused in these flights (not scored; hatched in the plots)",
    );
    let two: Vec<_> = refused
        .iter()
        .filter(|r| r.get(5).is_some_and(|w| w.contains("two-axis")))
        .collect();
    assert_eq!(two.len(), 2, "{refused:?}");
    assert!(two.iter().all(|r| r[0] == "two"));
    let axes: Vec<&str> = two.iter().map(|r| r[1].as_str()).collect();
    assert!(
        axes.contains(&"roll") && axes.contains(&"pitch"),
        "{axes:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The cells of the first row of `t` whose first cell is `first`.
fn row<'a>(t: &'a [Vec<String>], first: &str) -> &'a [String] {
    t.iter()
        .find(|r| r.first().map(String::as_str) == Some(first))
        .unwrap_or_else(|| panic!("no row `{first}` in {t:?}"))
}

#[test]
fn the_report_opens_with_the_verdict_in_every_format() {
    let dir = tmpdir("verdict");
    // the controller that flew (Table 1), given as --baseline
    ok(&dir, &["sim", "--experiment", "prbs", "-o", "id.csv"]);
    let d = |x: f64| format!("[[{x}, 0], [0, {x}]]");
    std::fs::write(
        dir.join("b.json"),
        format!(
            r#"{{"gains": {{"outer_p": {}, "inner_p": {}, "inner_i": {}, "inner_d": {}}}, "controller": "px4"}}"#,
            d(6.5),
            d(0.15),
            d(0.05),
            d(0.003)
        ),
    )
    .unwrap();
    ok(
        &dir,
        &["report", "id.csv", "--baseline", "b.json", "-o", "r.html"],
    );
    ok(
        &dir,
        &[
            "tune",
            "id.csv",
            "--baseline",
            "b.json",
            "--mimo",
            "--format",
            "json",
            "-o",
            "m.json",
        ],
    );
    let html = std::fs::read_to_string(dir.join("r.html")).unwrap();
    let doc = parse(&html);
    let first = doc
        .descendants()
        .find(|n| n.has_tag_name("h2"))
        .and_then(|n| n.text());
    assert_eq!(first, Some("Verdict"));
    let items: Vec<String> = doc
        .descendants()
        .filter(|n| n.has_tag_name("li"))
        .filter_map(|n| n.text().map(str::to_string))
        .collect();
    assert!(
        items.iter().any(|t| t == "MIMO: fly — every check passed"),
        "{items:?}"
    );
    // each check with its number: the numbers are those `vrft tune --format json` gives
    let m = json(&dir.join("m.json"));
    let pt = &m["prediction"]["tuned"];
    let checks = table(
        &doc,
        "Every check of the gate (METHOD §13), passed or failed, with its number",
    );
    let mimo = |name: &str| row(&checks, name)[3].clone();
    assert_eq!(
        mimo("gain margin"),
        format!("passed: {:.2}", pt["gain_margin"].as_f64().unwrap())
    );
    assert_eq!(
        mimo("delay margin"),
        format!("passed: {} samples", pt["delay_margin"])
    );
    assert_eq!(
        mimo("predicted stable"),
        format!("passed: ρ = {:.4}", pt["rho"].as_f64().unwrap())
    );
    for name in [
        "outer loop defined",
        "diagonal gains positive",
        "peak moment command",
        "better than the log's controller",
    ] {
        assert!(mimo(name).starts_with("passed: "), "{name}: {}", mimo(name));
    }
    // predicted, the log's controller next to the tuned gains
    let mean = |p: &serde_json::Value, k: &str| {
        let a = p["axes"].as_array().unwrap();
        a.iter().map(|x| x[k].as_f64().unwrap()).sum::<f64>() / a.len() as f64
    };
    let pred = table(
        &doc,
        "Predicted doublets (plant model): the log's controller next to the tuned gains",
    );
    let jr = row(&pred, "J_r, rad² (mean of the axes)");
    assert_eq!(
        jr[1],
        format!("{:.4}", mean(&m["prediction"]["log_controller"], "j_r"))
    );
    assert_eq!(jr[3], format!("{:.4}", mean(pt, "j_r")));
    assert!(mean(pt, "j_r") < mean(&m["prediction"]["log_controller"], "j_r"));

    // the paper's fixed models fail the gate: the Markdown report says so first
    ok(
        &dir,
        &[
            "report",
            "id.csv",
            "--baseline",
            "b.json",
            "--inner",
            "20,0.4",
            "--outer",
            "10,0.7",
            "-o",
            "p.md",
        ],
    );
    let md = std::fs::read_to_string(dir.join("p.md")).unwrap();
    let first = md.lines().find(|l| l.starts_with("## "));
    assert_eq!(first, Some("## Verdict"));
    let verdict = &md[md.find("## Verdict").unwrap()..md.find("## Summary").unwrap()];
    assert!(verdict.contains("- MIMO: do not fly — "), "{verdict}");
    assert!(verdict.contains("negative\\_gain"), "{verdict}");
    assert!(verdict.contains("| diagonal gains positive |"), "{verdict}");
    assert!(verdict.contains("FAILED: smallest -"), "{verdict}");
    assert!(verdict.contains("the same checks apply"), "{verdict}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A flight with a yaw excitation: the report carries the yaw section, its three plots with data,
/// and the yaw gains `vrft tune --format json` gives for the same file; a flight without yaw
/// excitation has no yaw section.
#[test]
fn a_yaw_flight_reports_its_yaw_plots_and_gains() {
    let dir = tmpdir("yaw");
    ok(
        &dir,
        &[
            "sim",
            "--experiment",
            "prbs",
            "--axes",
            "roll,pitch,yaw",
            "-o",
            "yaw.csv",
        ],
    );
    ok(
        &dir,
        &["tune", "yaw.csv", "--format", "json", "-o", "yaw.json"],
    );
    let tuned = json(&dir.join("yaw.json"));
    let inner_p = tuned["gains"]["yaw"]["inner_p"]
        .as_f64()
        .expect("the tune has yaw gains");
    assert!(inner_p > 0.0);
    // the CSV and Markdown outputs carry the same yaw gains as the JSON, to the last digit
    let csv = ok(&dir, &["tune", "yaw.csv", "--format", "csv"]);
    let csv = String::from_utf8_lossy(&csv.stdout).to_string();
    for (name, key) in [
        ("K_P^O", "outer_p"),
        ("K_P^I", "inner_p"),
        ("K_I^I", "inner_i"),
    ] {
        let want = tuned["gains"]["yaw"][key].as_f64().unwrap();
        let row = csv
            .lines()
            .find(|l| l.starts_with(&format!("{name},yaw,yaw,")))
            .unwrap_or_else(|| panic!("no yaw {name} row in\n{csv}"));
        let got: f64 = row.split(',').nth(3).unwrap().parse().unwrap();
        assert_eq!(got, want, "{name}");
    }
    let md = ok(&dir, &["tune", "yaw.csv", "--format", "markdown"]);
    let md = String::from_utf8_lossy(&md.stdout).to_string();
    assert!(
        md.contains(&format!("| K_P^I | moment/(rad/s) | {inner_p} |")),
        "{md}"
    );
    let text = report(&dir, "yaw.html", &["yaw.csv"]);
    let doc = parse(&text);
    let titles = svg_titles(&doc);
    for t in ["yaw: heading", "yaw: rate", "yaw: moment command"] {
        assert!(titles.iter().any(|x| x == t), "no plot `{t}` in {titles:?}");
    }
    // each yaw plot draws data: a path with many points
    for svg in doc.descendants().filter(|n| n.has_tag_name("svg")) {
        let title = svg
            .descendants()
            .find(|n| n.has_tag_name("title"))
            .and_then(|n| n.text())
            .unwrap_or("");
        if title.starts_with("yaw: ") {
            let longest = svg
                .descendants()
                .filter_map(|n| n.attribute("d"))
                .map(|d| d.split([' ', 'M', 'L']).filter(|v| !v.is_empty()).count() / 2)
                .max()
                .unwrap_or(0);
            assert!(longest > 50, "plot `{title}` draws {longest} points");
        }
    }
    // the report writes gains with five significant digits, as `{:.4e}` does
    let shown = format!("{inner_p:.4e}");
    assert!(
        text.contains(&shown),
        "the report shows the yaw K_P^I {shown} of the tune"
    );
    flights(&dir);
    ok(&dir, &["report", "id.csv", "-o", "plain.html"]);
    let plain = std::fs::read_to_string(dir.join("plain.html")).unwrap();
    assert!(!svg_titles(&parse(&plain))
        .iter()
        .any(|t| t.starts_with("yaw")));
}
