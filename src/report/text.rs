//! Text renderings of reports: the terminal table, Markdown and CSV.

use std::fmt::Write;

use super::{EvalReport, Rows, TuneReport};

fn gain_list(r: &TuneReport) -> Vec<(&'static str, &'static str, Option<Rows>)> {
    vec![
        ("K_P^O", r.units.outer_p, r.gains.outer_p),
        ("K_P^I", r.units.inner_p, Some(r.gains.inner_p)),
        ("K_I^I", r.units.inner_i, Some(r.gains.inner_i)),
        ("K_D^I", r.units.inner_d, Some(r.gains.inner_d)),
    ]
}

/// The 95 % half-widths of the gains in [`gain_list`]'s order (None without intervals).
fn half_widths(r: &TuneReport) -> [Option<Rows>; 4] {
    let Some(iv) = &r.intervals else {
        return [None; 4];
    };
    [
        iv.outer_p.as_ref().map(|x| x.half_widths()),
        Some(iv.inner_p.half_widths()),
        Some(iv.inner_i.half_widths()),
        Some(iv.inner_d.half_widths()),
    ]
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
        let list = |v: &[String]| {
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        out.push(format!(
            "cross terms ({}): kept {}; dropped (interval holds 0, fixed at 0 and refitted) {}",
            c.mode.name(),
            list(&c.kept),
            list(&c.dropped)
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

/// The terminal table of a tune report.
pub fn tune_table(r: &TuneReport) -> String {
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
    let _ = writeln!(
        s,
        "  gain     unit               {:>20} {:>20} {:>20} {:>20}",
        "roll<-roll", "roll<-pitch", "pitch<-roll", "pitch<-pitch"
    );
    let hw = half_widths(r);
    for ((name, unit, m), h) in gain_list(r).into_iter().zip(&hw) {
        match m {
            Some(m) => {
                let c = |a, b| cell(r, name, &m, h.as_ref(), a, b);
                let _ = writeln!(
                    s,
                    "  {name:<8} {unit:<18} {:>20} {:>20} {:>20} {:>20}",
                    c(0, 0),
                    c(0, 1),
                    c(1, 0),
                    c(1, 1)
                );
            }
            None => {
                let _ = writeln!(s, "  {name:<8} {unit:<18} undefined (see warnings)");
            }
        }
    }
    for note in interval_notes(r) {
        let _ = writeln!(s, "  {note}");
    }
    if let Some(y) = &r.yaw {
        let _ = writeln!(s);
        for l in y.lines() {
            let _ = writeln!(s, "  {l}");
        }
    }
    if let Some(lc) = &r.log_controller {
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
    let _ = writeln!(s);
    let _ = writeln!(s, "  windows:");
    for w in &r.windows {
        let _ = writeln!(
            s,
            "    {:<6} {:>10.3} – {:<10.3} s  {:>7} samples",
            w.axis, w.start_s, w.end_s, w.samples
        );
    }
    let _ = writeln!(s, "  fits:");
    for l in &r.diagnostics.loops {
        let _ = writeln!(
            s,
            "    {:<5} {:<6} {:>8} equations  condition {:>10.3e}  residual RMS {:.3e}",
            l.loop_name, l.axis, l.equations, l.condition, l.residual_rms
        );
    }
    s
}

/// Markdown tables of a tune report.
pub fn tune_markdown(r: &TuneReport) -> String {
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
    let _ = writeln!(
        s,
        "| gain | unit | roll←roll | roll←pitch | pitch←roll | pitch←pitch |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|");
    let hw = half_widths(r);
    for ((name, unit, m), h) in gain_list(r).into_iter().zip(&hw) {
        match m {
            Some(m) => {
                let c = |a, b| cell(r, name, &m, h.as_ref(), a, b);
                let _ = writeln!(
                    s,
                    "| {name} | {unit} | {} | {} | {} | {} |",
                    c(0, 0),
                    c(0, 1),
                    c(1, 0),
                    c(1, 1)
                );
            }
            None => {
                let _ = writeln!(s, "| {name} | {unit} | undefined | | | |");
            }
        }
    }
    for note in interval_notes(r) {
        let _ = writeln!(s, "\n{note}.");
    }
    let _ = writeln!(
        s,
        "\n| window axis | start (s) | end (s) | samples |\n|---|---:|---:|---:|"
    );
    for w in &r.windows {
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.3} | {} |",
            w.axis, w.start_s, w.end_s, w.samples
        );
    }
    let _ = writeln!(
        s,
        "\n| fit | axis | equations | condition | residual RMS |\n|---|---|---:|---:|---:|"
    );
    for l in &r.diagnostics.loops {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3e} | {:.3e} |",
            l.loop_name, l.axis, l.equations, l.condition, l.residual_rms
        );
    }
    if !r.warnings.is_empty() {
        let _ = writeln!(s, "\nWarnings:\n");
        for w in &r.warnings {
            let _ = writeln!(s, "- {w}");
        }
    }
    s
}

/// CSV of a tune report: one row per gain entry.
pub fn tune_csv(r: &TuneReport) -> String {
    let mut s = String::from("gain,row,col,value,unit,lower,upper\n");
    let axes = ["roll", "pitch"];
    let hw = half_widths(r);
    for ((name, unit, m), h) in gain_list(r).into_iter().zip(&hw) {
        for (i, row) in axes.iter().enumerate() {
            for (j, col) in axes.iter().enumerate() {
                let v = m.map_or(String::new(), |m| format!("{}", m[i][j]));
                let bounds = match (m, h) {
                    (Some(m), Some(h)) => {
                        format!("{},{}", m[i][j] - h[i][j], m[i][j] + h[i][j])
                    }
                    _ => ",".into(),
                };
                let _ = writeln!(s, "{name},{row},{col},{v},{unit},{bounds}");
            }
        }
    }
    s
}

fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

/// The terminal table of an eval report: one row per manoeuvre, then the mean per axis (the
/// paper's Table 5), then what was refused.
pub fn eval_table(r: &EvalReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "vrft eval: doublet costs against M_o ({})",
        model_line(&r.reference)
    );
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
    let _ = writeln!(
        s,
        "  axis   rule      start (s)    end (s)  samples  amp (°)  period (s)  trim (°)  conf      J_M (rad²)      J_r (rad²)  coupling (rad)"
    );
    for d in &r.doublets {
        let _ = writeln!(
            s,
            "  {:<6} {:<7} {:>10.3} {:>10.3} {:>8} {:>8.2} {:>11.3} {:>9.2} {:>5.2} {:>15.6e} {:>15.6e} {:>15.6e}",
            d.axis.name(),
            d.rule,
            d.start_s,
            d.end_s,
            d.samples,
            deg(d.amplitude),
            d.period_s,
            deg(d.trim),
            d.confidence,
            d.j_m,
            d.j_r,
            d.coupling_rms
        );
    }
    let _ = writeln!(s, "  mean per axis:");
    for a in &r.axes {
        let k = r.doublets.iter().filter(|d| d.axis == a.axis).count();
        let _ = writeln!(
            s,
            "  {:<6} {:<7} {:>10.3} {:>10.3} {:>8} {:>8} {:>11} {:>9} {:>5} {:>15.6e} {:>15.6e} {:>15.6e}",
            a.axis.name(),
            format!("{k}x"),
            a.start_s,
            a.end_s,
            a.samples,
            "",
            "",
            "",
            "",
            a.j_m,
            a.j_r,
            a.coupling_rms
        );
    }
    if !r.rejected.is_empty() {
        let _ = writeln!(s, "  refused:");
        for x in &r.rejected {
            let _ = writeln!(
                s,
                "  {:<6} {:<9} {:>10.3} {:>10.3}  {}",
                x.axis.map_or("both", |a| a.name()),
                x.rule,
                x.start_s,
                x.end_s,
                x.why
            );
        }
    }
    s
}

/// Markdown of an eval report: the manoeuvres, the means per axis, the refusals.
pub fn eval_markdown(r: &EvalReport) -> String {
    let mut s = String::from("| axis | rule | start (s) | end (s) | samples | amplitude (°) | period (s) | trim (°) | confidence | J_M (rad²) | J_r (rad²) | coupling RMS (rad) |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for d in &r.doublets {
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} | {:.3} | {} | {:.2} | {:.3} | {:.2} | {:.2} | {:.6e} | {:.6e} | {:.6e} |",
            d.axis.name(),
            d.rule,
            d.start_s,
            d.end_s,
            d.samples,
            deg(d.amplitude),
            d.period_s,
            deg(d.trim),
            d.confidence,
            d.j_m,
            d.j_r,
            d.coupling_rms
        );
    }
    let _ = writeln!(s, "\n| axis (mean) | start (s) | end (s) | samples | J_M (rad²) | J_r (rad²) | coupling RMS (rad) |\n|---|---:|---:|---:|---:|---:|---:|");
    for a in &r.axes {
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.3} | {} | {:.6e} | {:.6e} | {:.6e} |",
            a.axis.name(),
            a.start_s,
            a.end_s,
            a.samples,
            a.j_m,
            a.j_r,
            a.coupling_rms
        );
    }
    if !r.rejected.is_empty() {
        let _ = writeln!(s, "\nRefused:\n");
        for x in &r.rejected {
            let _ = writeln!(
                s,
                "- {} {} {:.3}–{:.3} s: {}",
                x.axis.map_or("both", |a| a.name()),
                x.rule,
                x.start_s,
                x.end_s,
                x.why
            );
        }
    }
    s
}

/// CSV of an eval report: one `doublet` row per manoeuvre, then one `mean` row per axis; the
/// first seven columns are those of the per-axis CSV of earlier versions.
pub fn eval_csv(r: &EvalReport) -> String {
    let mut s = String::from(
        "axis,start_s,end_s,samples,j_m,j_r,coupling_rms,row,rule,amplitude_rad,period_s,trim_rad,confidence\n",
    );
    for d in &r.doublets {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},doublet,{},{},{},{},{}",
            d.axis.name(),
            d.start_s,
            d.end_s,
            d.samples,
            d.j_m,
            d.j_r,
            d.coupling_rms,
            d.rule,
            d.amplitude,
            d.period_s,
            d.trim,
            d.confidence
        );
    }
    for a in &r.axes {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},mean,,,,,",
            a.axis.name(),
            a.start_s,
            a.end_s,
            a.samples,
            a.j_m,
            a.j_r,
            a.coupling_rms
        );
    }
    s
}
