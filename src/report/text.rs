//! Text renderings of reports: the terminal table, Markdown and CSV. Each table is built once
//! as a [`Table`] of formatted cells and rendered per format: as padded columns on the terminal
//! ([`columns`]), as a Markdown table ([`markdown_table`]) and as CSV (the `csv` crate).

use std::fmt::Write;

use super::document::Table;
use super::markdown_report::markdown_table;
use super::{EvalReport, Rows, TuneReport};

/// Renders `t` as fixed-width columns: each line starts with `indent`, each cell is padded to
/// its column's width in `widths` (right-aligned in the table's numeric columns, left-aligned
/// in the others; a longer cell is kept whole), cells are separated by one space, and trailing
/// spaces are dropped. The header line is left out when the table has no header.
pub(crate) fn columns(t: &Table, indent: &str, widths: &[usize]) -> String {
    let line = |cells: &[String]| {
        let mut l = indent.to_string();
        for (c, v) in cells.iter().enumerate() {
            if c > 0 {
                l.push(' ');
            }
            let w = widths.get(c).copied().unwrap_or(0);
            if t.numeric.get(c).copied().unwrap_or(false) {
                let _ = write!(l, "{v:>w$}");
            } else {
                let _ = write!(l, "{v:<w$}");
            }
        }
        l.truncate(l.trim_end().len());
        l.push('\n');
        l
    };
    let mut s = String::new();
    if !t.header.is_empty() {
        s.push_str(&line(&t.header));
    }
    for row in &t.rows {
        s.push_str(&line(row));
    }
    s
}

/// Renders `t` as CSV: the header, then the rows, quoted where a cell needs it.
fn csv_text(t: &Table) -> String {
    let mut w = csv::WriterBuilder::new()
        .flexible(true)
        .from_writer(Vec::new());
    // writing to memory cannot fail; a record that could not be written is left out
    for row in std::iter::once(&t.header).chain(&t.rows) {
        let _ = w.write_record(row);
    }
    let bytes = w.into_inner().unwrap_or_default();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Whether entry (a, b) of gain `name` was fixed at 0 by `--cross-terms significant`.
fn dropped(r: &TuneReport, name: &str, a: usize, b: usize) -> bool {
    let axes = ["roll", "pitch"];
    let key = format!("{name}[{}<-{}]", axes[a], axes[b]);
    r.cross_terms
        .as_ref()
        .is_some_and(|c| c.dropped.contains(&key))
}

/// One table cell: `value ± half-width`, `0 (dropped)`, or the value alone.
fn cell(r: &TuneReport, name: &str, m: &Rows, h: Option<&Rows>, a: usize, b: usize) -> String {
    if dropped(r, name, a, b) {
        return "0 (dropped)".into();
    }
    match h {
        Some(h) if h[a][b] > 0.0 => format!("{:.6} ± {:.1e}", m[a][b], h[a][b]),
        _ => format!("{:.6}", m[a][b]),
    }
}

/// The kept and dropped cross terms and how the intervals were made, for the text outputs.
fn interval_notes(r: &TuneReport) -> Vec<String> {
    let mut out = Vec::new();
    if r.intervals.is_some() {
        out.push("± is the 95 % half-width (Newey-West covariance of the IV estimate; K_P^O's includes the inner gains' uncertainty)".into());
    }
    if let Some(c) = &r.cross_terms {
        out.push(format!(
            "cross terms ({}): kept {}; dropped (interval holds 0, fixed at 0 and refitted) {}",
            c.mode.name(),
            super::listed(&c.kept),
            super::listed(&c.dropped)
        ));
    }
    out
}

fn model_line(m: &super::ReferenceReport) -> String {
    match (m.omega, m.zeta) {
        (Some(w), Some(z)) => format!("ω = {w} rad/s, ζ = {z}, delay {} samples", m.delay),
        _ => format!("custom: num {:?} / den {:?}", m.num, m.den),
    }
}

/// The gain matrices, one row each: `header` names the columns (the terminal spells the
/// arrows `<-`, Markdown `←`), `undefined` fills the row of a gain that is not defined.
fn gains_table(r: &TuneReport, header: [&str; 6], undefined: &str) -> Table {
    let mut t = Table::new("", &header, &[false, false, true, true, true, true]);
    let hw = r.half_widths();
    for ((name, unit, m), h) in r.gain_list().into_iter().zip(&hw) {
        t.rows.push(match m {
            Some(m) => {
                let c = |a, b| cell(r, name, &m, h.as_ref(), a, b);
                vec![name.into(), unit.into(), c(0, 0), c(0, 1), c(1, 0), c(1, 1)]
            }
            None => vec![name.into(), unit.into(), undefined.into()],
        });
    }
    t
}

/// The windows the fits used.
fn windows_table(r: &TuneReport) -> Table {
    let mut t = Table::new(
        "",
        &["window axis", "start (s)", "end (s)", "samples"],
        &[false, true, true, true],
    );
    for w in &r.windows {
        t.rows.push(vec![
            w.axis.to_string(),
            format!("{:.3}", w.start_s),
            format!("{:.3}", w.end_s),
            w.samples.to_string(),
        ]);
    }
    t
}

/// The fits: equations, condition number and residual of each loop (`first` heads the loop's
/// column).
pub(crate) fn fits_table(r: &TuneReport, first: &str) -> Table {
    let mut t = Table::new(
        "",
        &[first, "axis", "equations", "condition", "residual RMS"],
        &[false, false, true, true, true],
    );
    for l in &r.diagnostics.loops {
        t.rows.push(vec![
            l.loop_name.to_string(),
            l.axis.to_string(),
            l.equations.to_string(),
            format!("{:.3e}", l.condition),
            format!("{:.3e}", l.residual_rms),
        ]);
    }
    t
}

/// The terminal table of a tune report.
pub(crate) fn tune_table(r: &TuneReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "vrft tune: {} cascade, Ts = {} s, instrument {} (l = {}), {} controller",
        r.mode.to_uppercase(),
        r.ts,
        r.instrument.signal,
        r.instrument.lag,
        match r.controller {
            crate::vrft::ControllerClass::Px4 => "PX4-form",
            crate::vrft::ControllerClass::Ardupilot => "ArduPilot-form",
        }
    );
    let _ = writeln!(s, "  inner model M_i: {}", model_line(&r.reference.inner));
    let _ = writeln!(s, "  outer model M_o: {}", model_line(&r.reference.outer));
    for l in r.verdict_lines() {
        let _ = writeln!(s, "  {l}");
    }
    let _ = writeln!(s);
    let arrows = GAINS_HEADER.map(|h| h.replace('←', "<-"));
    let gains = gains_table(
        r,
        arrows.each_ref().map(String::as_str),
        "undefined (see warnings)",
    );
    s.push_str(&columns(&gains, "  ", &[8, 18, 20, 20, 20, 20]));
    for note in interval_notes(r) {
        let _ = writeln!(s, "  {note}");
    }
    if let Some(y) = &r.yaw {
        let _ = writeln!(s);
        for l in y.lines() {
            let _ = writeln!(s, "  {l}");
        }
    }
    log_controller_lines(&mut s, r);
    let _ = writeln!(s);
    let _ = writeln!(s, "  windows:");
    for row in &windows_table(r).rows {
        if let [axis, a, b, n] = row.as_slice() {
            let _ = writeln!(s, "    {axis:<6} {a:>10} – {b:<10} s  {n:>7} samples");
        }
    }
    let _ = writeln!(s, "  fits:");
    for row in &fits_table(r, "fit").rows {
        if let [fit, axis, n, cond, res] = row.as_slice() {
            let _ = writeln!(
                s,
                "    {fit:<5} {axis:<6} {n:>8} equations  condition {cond:>10}  residual RMS {res}"
            );
        }
    }
    s
}

/// The log's controller against the tuned one, diagonal by diagonal, for the terminal.
fn log_controller_lines(s: &mut String, r: &TuneReport) {
    let Some(lc) = &r.log_controller else {
        return;
    };
    let _ = writeln!(
        s,
        "\n  controller in the log ({:?} parameters):",
        lc.autopilot
    );
    if let Some(g) = &lc.gains {
        let list = [
            ("K_P^O", g.outer_p, r.gains.outer_p),
            ("K_P^I", Some(g.inner_p), Some(r.gains.inner_p)),
            ("K_I^I", Some(g.inner_i), Some(r.gains.inner_i)),
            ("K_D^I", Some(g.inner_d), Some(r.gains.inner_d)),
        ];
        let _ = writeln!(
            s,
            "  gain       roll: log → tuned (ratio)            pitch: log → tuned (ratio)"
        );
        for (name, old, new) in list {
            if let (Some(o), Some(n)) = (old, new) {
                let cell = |i: usize| {
                    let ratio = if o[i][i] != 0.0 {
                        format!("{:.2}x", n[i][i] / o[i][i])
                    } else {
                        "-".into()
                    };
                    format!("{:>10.5} → {:<10.5} ({ratio})", o[i][i], n[i][i])
                };
                let _ = writeln!(s, "  {name:<8} {}   {}", cell(0), cell(1));
            }
        }
    }
    let names: Vec<String> = lc.params.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let _ = writeln!(s, "  {}", names.join(" "));
}

/// Markdown tables of a tune report.
pub(crate) fn tune_markdown(r: &TuneReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "## vrft tune ({})\n", r.mode.to_uppercase());
    let _ = writeln!(
        s,
        "Ts = {} s; instrument `{}`, l = {}; inner M_i: {}; outer M_o: {}.\n",
        r.ts,
        r.instrument.signal,
        r.instrument.lag,
        model_line(&r.reference.inner),
        model_line(&r.reference.outer)
    );
    let plain = |c: &str| c.to_string();
    s.push_str(&markdown_table(
        &gains_table(r, GAINS_HEADER, "undefined"),
        plain,
    ));
    for note in interval_notes(r) {
        let _ = writeln!(s, "\n{note}.");
    }
    if let Some(y) = &r.yaw {
        let _ = writeln!(s, "\nYaw (SISO cascade; 95 % intervals):\n");
        s.push_str(&markdown_table(&yaw_table(r, y), plain));
    }
    s.push('\n');
    s.push_str(&markdown_table(&windows_table(r), plain));
    s.push('\n');
    s.push_str(&markdown_table(&fits_table(r, "fit"), plain));
    if !r.warnings.is_empty() {
        let _ = writeln!(s, "\nWarnings:\n");
        for w in &r.warnings {
            let _ = writeln!(s, "- {w}");
        }
    }
    s
}

/// CSV of a tune report: one row per gain entry.
pub(crate) fn tune_csv(r: &TuneReport) -> String {
    let mut t = Table::new(
        "",
        &["gain", "row", "col", "value", "unit", "lower", "upper"],
        &[],
    );
    let axes = ["roll", "pitch"];
    let hw = r.half_widths();
    for ((name, unit, m), h) in r.gain_list().into_iter().zip(&hw) {
        for (i, row) in axes.iter().enumerate() {
            for (j, col) in axes.iter().enumerate() {
                let v = m.map_or(String::new(), |m| format!("{}", m[i][j]));
                let (lower, upper) = match (m, h) {
                    (Some(m), Some(h)) => (
                        format!("{}", m[i][j] - h[i][j]),
                        format!("{}", m[i][j] + h[i][j]),
                    ),
                    _ => (String::new(), String::new()),
                };
                t.rows.push(vec![
                    name.into(),
                    row.to_string(),
                    col.to_string(),
                    v,
                    unit.into(),
                    lower,
                    upper,
                ]);
            }
        }
    }
    if let Some(y) = &r.yaw {
        for row in yaw_table(r, y).rows {
            if let [name, unit, value, lower, upper] = row.as_slice() {
                let cells = [name, "yaw", "yaw", value, unit, lower, upper];
                t.rows.push(cells.map(|c| c.to_string()).to_vec());
            }
        }
    }
    csv_text(&t)
}

/// The yaw gains: name, unit (one axis's), value and the 95 % interval's ends (empty when
/// undefined or without intervals).
fn yaw_table(r: &TuneReport, y: &super::yaw::YawReport) -> Table {
    let mut t = Table::new(
        "",
        &["gain", "unit", "yaw", "lower", "upper"],
        &[false, false, true, true, true],
    );
    let units = r.gain_list().map(|(_, unit, _)| unit);
    for ((name, v, h), unit) in y.gain_list().into_iter().zip(units) {
        let show = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x}"));
        let (lower, upper) = match (v, h) {
            (Some(v), Some(h)) => (show(Some(v - h)), show(Some(v + h))),
            _ => (String::new(), String::new()),
        };
        t.rows
            .push(vec![name.into(), unit.into(), show(v), lower, upper]);
    }
    t
}

fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

/// The manoeuvres, one row each: `header` names the columns (the terminal's are shorter).
fn doublets_table(r: &EvalReport, header: [&str; 12]) -> Table {
    let mut numeric = vec![true; 12];
    numeric[..2].fill(false);
    let mut t = Table::new("", &header, &numeric);
    for d in &r.doublets {
        t.rows.push(vec![
            d.axis.name().into(),
            d.rule.to_string(),
            format!("{:.3}", d.start_s),
            format!("{:.3}", d.end_s),
            d.samples.to_string(),
            format!("{:.2}", deg(d.amplitude)),
            format!("{:.3}", d.period_s),
            format!("{:.2}", deg(d.trim)),
            format!("{:.2}", d.confidence),
            format!("{:.6e}", d.j_m),
            format!("{:.6e}", d.j_r),
            format!("{:.6e}", d.coupling_rms),
        ]);
    }
    t
}

/// The mean per axis over its manoeuvres.
fn means_table(r: &EvalReport) -> Table {
    let mut t = Table::new(
        "",
        &[
            "axis (mean)",
            "start (s)",
            "end (s)",
            "samples",
            "J_M (rad²)",
            "J_r (rad²)",
            "coupling RMS (rad)",
        ],
        &[false, true, true, true, true, true, true],
    );
    for a in &r.axes {
        t.rows.push(vec![
            a.axis.name().into(),
            format!("{:.3}", a.start_s),
            format!("{:.3}", a.end_s),
            a.samples.to_string(),
            format!("{:.6e}", a.j_m),
            format!("{:.6e}", a.j_r),
            format!("{:.6e}", a.coupling_rms),
        ]);
    }
    t
}

/// The columns of a gains table: the gain, its unit, then the matrix entries row←column.
pub(crate) const GAINS_HEADER: [&str; 6] = [
    "gain",
    "unit",
    "roll←roll",
    "roll←pitch",
    "pitch←roll",
    "pitch←pitch",
];

/// The columns of the evaluated manoeuvres (Markdown's; the terminal shortens three).
const EVAL_HEADER: [&str; 12] = [
    "axis",
    "rule",
    "start (s)",
    "end (s)",
    "samples",
    "amplitude (°)",
    "period (s)",
    "trim (°)",
    "confidence",
    "J_M (rad²)",
    "J_r (rad²)",
    "coupling RMS (rad)",
];

/// The terminal table of an eval report: one row per manoeuvre, then the mean per axis (the
/// paper's Table 5), then what was refused.
pub(crate) fn eval_table(r: &EvalReport) -> String {
    let model = model_line(&r.reference);
    let mut s = format!("vrft eval: doublet costs against M_o ({model})\n");
    if let Some(c) = &r.controller {
        let g = &c.gains;
        let d = |m: &Rows| format!("{:.4}/{:.4}", m[0][0], m[1][1]);
        let _ = writeln!(
            s,
            "  flying ({}): K_P^O {}  K_P^I {}  K_I^I {}  K_D^I {} (roll/pitch)",
            c.source,
            g.outer_p.as_ref().map_or("-".into(), d),
            d(&g.inner_p),
            d(&g.inner_i),
            d(&g.inner_d)
        );
    }
    let mut header = EVAL_HEADER;
    // the terminal's narrow columns
    header[5] = "amp (°)";
    header[8] = "conf";
    header[11] = "coupling (rad)";
    let widths = [6, 7, 10, 10, 8, 8, 11, 9, 5, 15, 15, 15];
    let mut t = doublets_table(r, header);
    s.push_str(&columns(&t, "  ", &widths));
    let _ = writeln!(s, "  mean per axis:");
    // the means in the manoeuvres' columns, the count where the rule stands
    t.header.clear();
    t.rows = means_table(r)
        .rows
        .into_iter()
        .zip(&r.axes)
        .map(|(m, a)| {
            let k = r.doublets.iter().filter(|d| d.axis == a.axis).count();
            let mut row = vec![m[0].clone(), format!("{k}x")];
            row.extend(m[1..4].iter().cloned());
            row.extend(std::iter::repeat_n(String::new(), 4));
            row.extend(m[4..].iter().cloned());
            row
        })
        .collect();
    s.push_str(&columns(&t, "  ", &widths));
    if !r.rejected.is_empty() {
        let _ = writeln!(s, "  refused:");
        for x in &r.rejected {
            let _ = writeln!(s, "{}", x.line(9));
        }
    }
    s
}

/// Markdown of an eval report: the manoeuvres, the means per axis, the refusals.
pub(crate) fn eval_markdown(r: &EvalReport) -> String {
    let plain = |c: &str| c.to_string();
    let mut s = markdown_table(&doublets_table(r, EVAL_HEADER), plain);
    s.push('\n');
    s.push_str(&markdown_table(&means_table(r), plain));
    if !r.rejected.is_empty() {
        let _ = writeln!(s, "\nRefused:\n");
        for x in &r.rejected {
            let _ = writeln!(s, "- {}: {}", x.span(), x.why);
        }
    }
    s
}

/// CSV of an eval report: one `doublet` row per manoeuvre, then one `mean` row per axis; the
/// first seven columns are those of the per-axis CSV of earlier versions.
pub(crate) fn eval_csv(r: &EvalReport) -> String {
    let mut t = Table::new(
        "",
        &[
            "axis",
            "start_s",
            "end_s",
            "samples",
            "j_m",
            "j_r",
            "coupling_rms",
            "row",
            "rule",
            "amplitude_rad",
            "period_s",
            "trim_rad",
            "confidence",
        ],
        &[],
    );
    // the seven cost columns, from a manoeuvre or an axis mean (same field names)
    macro_rules! costs {
        ($x:expr) => {{
            let x = $x;
            let mut row = vec![x.axis.name().to_string()];
            row.extend([x.start_s, x.end_s].map(|v| v.to_string()));
            row.push(x.samples.to_string());
            row.extend([x.j_m, x.j_r, x.coupling_rms].map(|v| v.to_string()));
            row
        }};
    }
    for d in &r.doublets {
        let mut row = costs!(d);
        row.extend(["doublet".to_string(), d.rule.to_string()]);
        row.extend([d.amplitude, d.period_s, d.trim, d.confidence].map(|x| x.to_string()));
        t.rows.push(row);
    }
    for a in &r.axes {
        let mut row = costs!(a);
        row.push("mean".into());
        row.extend(std::iter::repeat_n(String::new(), 5));
        t.rows.push(row);
    }
    csv_text(&t)
}
