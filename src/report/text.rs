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
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "  gain     unit               roll<-roll   roll<-pitch  pitch<-roll  pitch<-pitch"
    );
    for (name, unit, m) in gain_list(r) {
        match m {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "  {name:<8} {unit:<18} {:>12.6} {:>12.6} {:>12.6} {:>12.6}",
                    m[0][0], m[0][1], m[1][0], m[1][1]
                );
            }
            None => {
                let _ = writeln!(s, "  {name:<8} {unit:<18} undefined (see warnings)");
            }
        }
    }
    if let Some(lc) = &r.log_controller {
        let _ = writeln!(s, "\n  controller in the log ({:?} parameters):", lc.autopilot);
        if let Some(g) = &lc.gains {
            let list = [
                ("K_P^O", g.outer_p, r.gains.outer_p),
                ("K_P^I", Some(g.inner_p), Some(r.gains.inner_p)),
                ("K_I^I", Some(g.inner_i), Some(r.gains.inner_i)),
                ("K_D^I", Some(g.inner_d), Some(r.gains.inner_d)),
            ];
            let _ = writeln!(s, "  gain       roll: log → tuned (ratio)            pitch: log → tuned (ratio)");
            for (name, old, new) in list {
                if let (Some(o), Some(n)) = (old, new) {
                    let cell = |i: usize| {
                        let ratio = if o[i][i] != 0.0 { format!("{:.2}x", n[i][i] / o[i][i]) } else { "-".into() };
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
    for (name, unit, m) in gain_list(r) {
        match m {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "| {name} | {unit} | {:.6} | {:.6} | {:.6} | {:.6} |",
                    m[0][0], m[0][1], m[1][0], m[1][1]
                );
            }
            None => {
                let _ = writeln!(s, "| {name} | {unit} | undefined | | | |");
            }
        }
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
    let mut s = String::from("gain,row,col,value,unit\n");
    let axes = ["roll", "pitch"];
    for (name, unit, m) in gain_list(r) {
        for (i, row) in axes.iter().enumerate() {
            for (j, col) in axes.iter().enumerate() {
                let v = m.map_or(String::new(), |m| format!("{}", m[i][j]));
                let _ = writeln!(s, "{name},{row},{col},{v},{unit}");
            }
        }
    }
    s
}

/// The terminal table of an eval report.
pub fn eval_table(r: &EvalReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "vrft eval: doublet costs against M_o ({})",
        model_line(&r.reference)
    );
    let _ = writeln!(
        s,
        "  axis    start (s)    end (s)  samples        J_M (rad²)        J_r (rad²)   coupling RMS (rad)"
    );
    for a in &r.axes {
        let _ = writeln!(
            s,
            "  {:<6} {:>10.3} {:>10.3} {:>8} {:>17.6e} {:>17.6e} {:>20.6e}",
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

/// Markdown of an eval report.
pub fn eval_markdown(r: &EvalReport) -> String {
    let mut s = String::from("| axis | start (s) | end (s) | samples | J_M (rad²) | J_r (rad²) | coupling RMS (rad) |\n|---|---:|---:|---:|---:|---:|---:|\n");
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
    s
}

/// CSV of an eval report.
pub fn eval_csv(r: &EvalReport) -> String {
    let mut s = String::from("axis,start_s,end_s,samples,j_m,j_r,coupling_rms\n");
    for a in &r.axes {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}",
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
