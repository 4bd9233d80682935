//! The `yaw` section of a tune document: the yaw cascade's gains with their intervals, the
//! reference models, windows, fits and warnings, the yaw plant model, the prediction of the
//! tuned and the log's yaw gains, the choice and the verdict (docs/report-schema.md, "yaw").

use serde::Serialize;

use super::verdict::Verdict;
use super::{ReferenceReport, References};
use crate::predict::judge::ChoiceSummary;
use crate::predict::yaw::{YawJudged, YawPlant, YawPrediction};
use crate::vrft::cascade::{LoopDiagnostics, WindowUse};

/// The yaw gains (null outer_p: the outer loop is undefined, see the warnings).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct YawGainsReport {
    /// K_P^O, (rad/s) per rad of heading error.
    pub outer_p: Option<f64>,
    /// K_P^I, yaw moment per (rad/s).
    pub inner_p: f64,
    /// K_I^I, yaw moment per rad.
    pub inner_i: f64,
    /// K_D^I, yaw moment per (rad/s²).
    pub inner_d: f64,
}

/// The 95 % half-widths of the yaw gains (METHOD §14).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct YawIntervalsReport {
    /// K_P^O's (null when undefined).
    pub outer_p: Option<f64>,
    /// K_P^I's.
    pub inner_p: f64,
    /// K_I^I's.
    pub inner_i: f64,
    /// K_D^I's.
    pub inner_d: f64,
    /// Newey-West bandwidth, samples.
    pub bandwidth: usize,
    /// Equations.
    pub equations: usize,
}

/// The yaw section.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct YawReport {
    /// Gains.
    pub gains: YawGainsReport,
    /// 95 % half-widths (absent when they could not be computed; a warning says why).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub intervals: Option<YawIntervalsReport>,
    /// The yaw reference models.
    pub reference: References,
    /// The constrained fit (gains held ≥ 0).
    pub constrained: bool,
    /// Yaw windows used.
    pub windows: Vec<WindowUse>,
    /// One entry per fit.
    pub diagnostics: Vec<LoopDiagnostics>,
    /// Warnings of the yaw fits.
    pub warnings: Vec<crate::Warning>,
    /// The yaw-rate model, when it could be fitted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant: Option<YawPlant>,
    /// The predicted yaw doublet and margins of the tuned gains.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prediction: Option<YawPrediction>,
    /// The same for the log's yaw controller, when known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline: Option<YawPrediction>,
    /// The choice of the yaw models, when they were chosen.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub choice: Option<ChoiceSummary>,
    /// The yaw verdict.
    pub checks: Verdict,
}

impl YawReport {
    /// The section of a judged yaw tuning.
    pub fn new(j: &YawJudged, allow_unsafe: bool) -> YawReport {
        let r = &j.result;
        let g = &r.gains;
        YawReport {
            gains: YawGainsReport {
                outer_p: g.outer_p,
                inner_p: g.inner_p,
                inner_i: g.inner_i,
                inner_d: g.inner_d,
            },
            intervals: r.intervals.as_ref().map(|iv| YawIntervalsReport {
                outer_p: g.outer_p.map(|_| iv.half_width(3)),
                inner_p: iv.half_width(0),
                inner_i: iv.half_width(1),
                inner_d: iv.half_width(2),
                bandwidth: iv.bandwidth,
                equations: iv.equations,
            }),
            reference: References {
                inner: ReferenceReport::from(&r.inner),
                outer: ReferenceReport::from(&r.outer),
            },
            constrained: r.constrained,
            windows: r.windows.clone(),
            diagnostics: r.loops.clone(),
            warnings: r.warnings.clone(),
            plant: j.plant.as_ref().ok().cloned(),
            prediction: j.prediction.clone(),
            baseline: j.baseline.clone(),
            choice: j.choice.clone(),
            checks: Verdict {
                fly: j.failed.is_empty(),
                failed: j.failed.clone(),
                allow_unsafe,
            },
        }
    }

    /// The yaw gains as (name, value, 95 % half-width), outer P first (value None: undefined).
    pub(crate) fn gain_list(&self) -> [(&'static str, Option<f64>, Option<f64>); 4] {
        let g = &self.gains;
        let iv = self.intervals.as_ref();
        [
            ("K_P^O", g.outer_p, iv.and_then(|i| i.outer_p)),
            ("K_P^I", Some(g.inner_p), iv.map(|i| i.inner_p)),
            ("K_I^I", Some(g.inner_i), iv.map(|i| i.inner_i)),
            ("K_D^I", Some(g.inner_d), iv.map(|i| i.inner_d)),
        ]
    }

    /// The lines the terminal table shows under `yaw`.
    pub fn lines(&self) -> Vec<String> {
        let g = &self.gains;
        let pm = |v: f64, h: Option<f64>| match h {
            Some(h) => format!("{v:.4e} ± {h:.1e}"),
            None => format!("{v:.4e}"),
        };
        let iv = self.intervals.as_ref();
        let mut out = vec![
            format!(
                "yaw (SISO cascade, inner ω {} rad/s, outer ω {} rad/s):",
                self.reference
                    .inner
                    .omega
                    .map_or("custom".into(), |w| w.to_string()),
                self.reference
                    .outer
                    .omega
                    .map_or("custom".into(), |w| w.to_string())
            ),
            match g.outer_p {
                Some(k) => format!("  K_P^O[yaw] = {}", pm(k, iv.and_then(|i| i.outer_p))),
                None => "  K_P^O[yaw] undefined (see the warnings)".into(),
            },
            format!("  K_P^I[yaw] = {}", pm(g.inner_p, iv.map(|i| i.inner_p))),
            format!("  K_I^I[yaw] = {}", pm(g.inner_i, iv.map(|i| i.inner_i))),
            format!("  K_D^I[yaw] = {}", pm(g.inner_d, iv.map(|i| i.inner_d))),
        ];
        if let Some(p) = &self.prediction {
            out.push(match p.doublet {
                Some(d) => format!(
                    "  predicted: ρ {:.3}, GM {:.2}, DM {} samples, yaw doublet J_r {:.3e} rad², peak |u| {:.2}",
                    p.margins.rho,
                    p.margins.gain_margin,
                    p.margins.delay_margin.unwrap_or(0),
                    d.j_r,
                    d.peak_u
                ),
                None => format!("  predicted unstable (ρ {:.3})", p.margins.rho),
            });
        }
        if let Some(b) = self.baseline.as_ref().and_then(|b| b.doublet) {
            out.push(format!(
                "  the log's yaw controller: J_r {:.3e} rad²",
                b.j_r
            ));
        }
        if self.checks.failed.is_empty() {
            out.push("  yaw checks: all passed".into());
        } else {
            for c in &self.checks.failed {
                out.push(format!("  yaw check failed: {c}"));
            }
        }
        out
    }
}

/// The report document's yaw section: the yaw gains and their checks, and the heading, yaw rate
/// and yaw moment of the identification flight with the yaw windows shaded; None when yaw was
/// not tuned.
pub fn section(
    s: &crate::signals::Signals,
    yaw: Option<&YawReport>,
) -> Option<super::document::Section> {
    use super::plot::{Plot, Span, SpanKind};
    use crate::signals::Channel as C;
    let y = yaw?;
    let deg = 180.0 / std::f64::consts::PI;
    let mut sec = super::document::Section::new("yaw", "Yaw");
    sec.para("The yaw loop, tuned as a SISO cascade (outer P on the wrapped heading error, inner PID on the yaw rate; docs/method.md §7e) with its own reference models, from the yaw excitation windows (shaded). The same checks as roll and pitch apply; roll and pitch are tuned apart, so SISO and MIMO share this yaw result.");
    for l in y.lines() {
        sec.para(format!("`{}`", l.trim()));
    }
    let spans: Vec<Span> = y
        .windows
        .iter()
        .map(|w| Span {
            x0: w.start_s,
            x1: w.end_s,
            label: "yaw · excitation".into(),
            kind: SpanKind::Used,
        })
        .collect();
    let t = s.time_s.clone();
    let sc = |c: C, k: f64| s.get(c).iter().map(|v| v * k).collect::<Vec<f64>>();
    let plots = [
        ("yaw_heading", "yaw: heading", "angle (deg)", [(C::YawSp, "yaw_sp ψ_o", deg), (C::Yaw, "yaw ψ", deg)], "Measured heading and its set-point, wrapped to (−180°, 180°] as the log holds them (the fits read the continuous heading)."),
        ("yaw_rate", "yaw: rate", "rate (deg/s)", [(C::YawRateSp, "yaw_rate_sp", deg), (C::YawRate, "yaw_rate r", deg)], "Measured yaw rate and the yaw-rate set-point the heading loop sent."),
        ("yaw_moment", "yaw: moment command", "moment (normalised)", [(C::YawCmd, "yaw_cmd u", 1.0), (C::YawExc, "yaw_exc ū", 1.0)], "Total yaw moment command (controller output plus excitation) and the injected excitation alone."),
    ];
    for (name, title, unit, lines, caption) in plots {
        let mut p = Plot::new(title, "time (s)", unit);
        for (c, label, k) in lines {
            p = p.line(label, t.clone(), sc(c, k));
        }
        p.spans = spans.clone();
        sec.figure(name, p, caption);
    }
    Some(sec)
}
