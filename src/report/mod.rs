//! Results as users and programs read them: the serialisable tune and eval reports (the JSON
//! shape of docs/report-schema.md), and their renderings as JSON, TOML, CSV, Markdown and a
//! terminal table. Rendering is pure: `render(&Report, format) -> String`; nothing here computes.

pub mod document;
pub mod flight;
pub mod html;
pub mod markdown_report;
pub mod params;
pub mod plot;
mod text;
pub mod verdict;
mod windows;
pub mod yaw;

pub use windows::{render_windows, FoundReport, WindowsReport};

use serde::Serialize;

use crate::signals::Axis;
use crate::signals::Signals;
use crate::vrft::cascade::{LoopDiagnostics, TuneResult, WindowUse};
use crate::vrft::controller::mat_to_rows;
use crate::vrft::eval::{DoubletScore, Evaluation};
use crate::vrft::ReferenceModel;
use crate::window::detect::Rejected;

/// A list of names as text: `none`, or the names separated by commas.
pub(crate) fn listed(v: &[String]) -> String {
    if v.is_empty() {
        "none".to_string()
    } else {
        v.join(", ")
    }
}

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Terminal table.
    Table,
    /// JSON, pretty-printed.
    Json,
    /// TOML.
    Toml,
    /// CSV.
    Csv,
    /// Markdown.
    Markdown,
}

/// A reference model in a report.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ReferenceReport {
    /// Natural frequency, rad/s (null for a custom model).
    pub omega: Option<f64>,
    /// Damping (null for a custom model).
    pub zeta: Option<f64>,
    /// Extra delay, samples.
    pub delay: usize,
    /// Numerator, coefficients of z^0, z^-1, … (equal length to `den`).
    pub num: Vec<f64>,
    /// Denominator, same convention, `den[0] = 1`.
    pub den: Vec<f64>,
}

impl From<&ReferenceModel> for ReferenceReport {
    fn from(m: &ReferenceModel) -> Self {
        ReferenceReport {
            omega: m.omega,
            zeta: m.zeta,
            delay: m.delay,
            num: m.num.clone(),
            den: m.den.clone(),
        }
    }
}

/// Inner and outer models.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct References {
    /// M_i.
    pub inner: ReferenceReport,
    /// M_o.
    pub outer: ReferenceReport,
}

/// The instrument used.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct InstrumentReport {
    /// `excitation`, `input` or `none`.
    pub signal: &'static str,
    /// Half-length l.
    pub lag: usize,
}

/// A 2x2 matrix, row-major: `[[roll<-roll, roll<-pitch], [pitch<-roll, pitch<-pitch]]`.
pub type Rows = [[f64; 2]; 2];

/// The tuned gains.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct GainsReport {
    /// Outer P, (rad/s)/rad; null when the outer loop is undefined.
    pub outer_p: Option<Rows>,
    /// Inner P, moment/(rad/s).
    pub inner_p: Rows,
    /// Inner I, moment/rad.
    pub inner_i: Rows,
    /// Inner D, moment/(rad/s²).
    pub inner_d: Rows,
    /// The yaw loop's gains (scalars, same units), when yaw was tuned and its outer loop is
    /// defined: the gains file's `gains.yaw`, so `vrft validate --gains` flies them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw: Option<crate::vrft::controller::YawGains>,
}

impl GainsReport {
    /// Cascade gains (the outer loop defined, no yaw) as rows.
    pub fn of(g: &crate::vrft::Gains) -> GainsReport {
        GainsReport {
            outer_p: Some(mat_to_rows(&g.outer_p)),
            inner_p: mat_to_rows(&g.inner_p),
            inner_i: mat_to_rows(&g.inner_i),
            inner_d: mat_to_rows(&g.inner_d),
            yaw: None,
        }
    }
}

/// The 95 % interval of every entry of a gain matrix.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct IntervalRows {
    /// Lower bounds, rows as the gains'.
    pub lower: Rows,
    /// Upper bounds.
    pub upper: Rows,
}

impl IntervalRows {
    fn new(value: &Rows, half: &Rows) -> IntervalRows {
        let f = |sign: f64| {
            let e = |a: usize, b: usize| value[a][b] + sign * half[a][b];
            [[e(0, 0), e(0, 1)], [e(1, 0), e(1, 1)]]
        };
        IntervalRows {
            lower: f(-1.0),
            upper: f(1.0),
        }
    }

    /// The half-widths (upper − lower) / 2.
    pub(crate) fn half_widths(&self) -> Rows {
        let h = |a: usize, b: usize| 0.5 * (self.upper[a][b] - self.lower[a][b]);
        [[h(0, 0), h(0, 1)], [h(1, 0), h(1, 1)]]
    }
}

/// 95 % intervals of the tuned gains (METHOD §14; docs/method.md says how they are computed).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct IntervalsReport {
    /// 0.95.
    pub confidence: f64,
    /// `newey-west`: the IV estimate's asymptotic covariance with a Bartlett-kernel long-run
    /// covariance of the moments.
    pub method: &'static str,
    /// Outer P; its intervals include the uncertainty of the inner gains it was built on.
    pub outer_p: Option<IntervalRows>,
    /// Outer P's intervals with the inner gains taken as exact (what the propagation adds).
    pub outer_p_given_inner: Option<IntervalRows>,
    /// Inner P.
    pub inner_p: IntervalRows,
    /// Inner I.
    pub inner_i: IntervalRows,
    /// Inner D.
    pub inner_d: IntervalRows,
    /// Per regression: Newey-West bandwidth (samples) and equations.
    pub fits: Vec<crate::vrft::intervals::IntervalFit>,
}

impl IntervalsReport {
    /// From the intervals of a tuning result and its gains.
    pub fn new(iv: &crate::vrft::intervals::GainIntervals, g: &GainsReport) -> IntervalsReport {
        IntervalsReport {
            confidence: 0.95,
            method: "newey-west",
            outer_p: g
                .outer_p
                .as_ref()
                .map(|v| IntervalRows::new(v, &iv.half_widths(3))),
            outer_p_given_inner: g
                .outer_p
                .as_ref()
                .zip(iv.outer_half_widths_given_inner())
                .map(|(v, h)| IntervalRows::new(v, &h)),
            inner_p: IntervalRows::new(&g.inner_p, &iv.half_widths(0)),
            inner_i: IntervalRows::new(&g.inner_i, &iv.half_widths(1)),
            inner_d: IntervalRows::new(&g.inner_d, &iv.half_widths(2)),
            fits: iv.fits.clone(),
        }
    }
}

/// Fit diagnostics: the inner loop pooled, plus every fit.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Diagnostics {
    /// Inner-loop equations (time instants, summed over fits).
    pub equations: usize,
    /// Worst condition number of the column-scaled inner systems.
    pub condition: f64,
    /// Pooled inner-loop residual RMS (normalised moment).
    pub residual_rms: f64,
    /// Every fit (inner and outer, per axis for SISO).
    pub loops: Vec<LoopDiagnostics>,
}

/// What `vrft tune` reports (the stable JSON interface).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TuneReport {
    /// `mimo` or `siso`.
    pub mode: &'static str,
    /// Sample time, s.
    pub ts: f64,
    /// Reference models.
    pub reference: References,
    /// Instrument.
    pub instrument: InstrumentReport,
    /// Gains.
    pub gains: GainsReport,
    /// Windows used.
    pub windows: Vec<WindowUse>,
    /// Diagnostics.
    pub diagnostics: Diagnostics,
    /// Warnings.
    pub warnings: Vec<crate::Warning>,
    /// Inner PID derivative form: `px4` (on the measurement) or `ardupilot` (on the error).
    pub controller: crate::vrft::ControllerClass,
    /// Samples left out at the start of each window.
    pub discard: usize,
    /// Units of the gains.
    pub units: Units,
    /// The controller found in the log's parameters, to compare with (absent for a CSV).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_controller: Option<LogControllerReport>,
    /// The identified plant model (METHOD §11), when it could be fitted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant: Option<crate::predict::PlantReport>,
    /// The predicted doublets and margins of the tuned gains and the log's controller (§12).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prediction: Option<verdict::PredictionReport>,
    /// The choice of the reference models (§13), when they were chosen.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub choice: Option<crate::predict::judge::ChoiceSummary>,
    /// The verdict: every failed check (§13), and whether `--allow-unsafe` wrote it anyway.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checks: Option<verdict::Verdict>,
    /// 95 % intervals on every gain (absent when they could not be computed; a warning says
    /// why).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub intervals: Option<IntervalsReport>,
    /// MIMO: the cross terms kept and those fixed at 0 (`--cross-terms`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cross_terms: Option<crate::vrft::intervals::CrossTermChoice>,
    /// The yaw cascade (`--axes …,yaw`, or yaw excited in the log), when it was tuned.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw: Option<yaw::YawReport>,
}

impl TuneReport {
    /// The gain matrices with their names and units, outer first: `(name, unit, gains)`,
    /// the gains None where the outer loop is undefined.
    pub(crate) fn gain_list(&self) -> [(&'static str, &'static str, Option<Rows>); 4] {
        [
            ("K_P^O", self.units.outer_p, self.gains.outer_p),
            ("K_P^I", self.units.inner_p, Some(self.gains.inner_p)),
            ("K_I^I", self.units.inner_i, Some(self.gains.inner_i)),
            ("K_D^I", self.units.inner_d, Some(self.gains.inner_d)),
        ]
    }

    /// The 95 % half-widths of the gains in [`TuneReport::gain_list`]'s order (None without
    /// intervals).
    pub(crate) fn half_widths(&self) -> [Option<Rows>; 4] {
        let Some(iv) = &self.intervals else {
            return [None; 4];
        };
        [
            iv.outer_p.as_ref().map(|x| x.half_widths()),
            Some(iv.inner_p.half_widths()),
            Some(iv.inner_i.half_widths()),
            Some(iv.inner_d.half_widths()),
        ]
    }

    /// Attaches the plant model, the prediction, the choice and the verdict.
    pub fn judge(&mut self, j: &verdict::Judgement) {
        self.plant = j.plant.clone();
        self.prediction = Some(j.prediction.clone());
        self.choice = j.choice.clone();
        self.checks = Some(j.verdict.clone());
    }

    /// The verdict section as the table shows it.
    pub(crate) fn verdict_lines(&self) -> Vec<String> {
        match (&self.checks, &self.prediction) {
            (Some(v), Some(p)) => verdict::lines(&verdict::Judgement {
                plant: self.plant.clone(),
                prediction: p.clone(),
                choice: self.choice.clone(),
                verdict: v.clone(),
            }),
            _ => Vec::new(),
        }
    }
}

/// The controller found in the log, as the autopilot names it and as cascade gains.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LogControllerReport {
    /// `ardupilot` or `px4`.
    pub autopilot: crate::log::Autopilot,
    /// The parameters, by the autopilot's names.
    pub params: std::collections::BTreeMap<String, f64>,
    /// The same as cascade gains (diagonal), when every needed parameter was logged.
    pub gains: Option<GainsReport>,
}

impl LogControllerReport {
    /// From what the log reader found.
    pub fn new(c: &crate::log::LoggedController) -> LogControllerReport {
        LogControllerReport {
            autopilot: c.autopilot,
            params: c.params.clone(),
            gains: c.gains.as_ref().map(GainsReport::of),
        }
    }
}

/// Units of the gain matrices.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Units {
    /// Outer P.
    pub outer_p: &'static str,
    /// Inner P.
    pub inner_p: &'static str,
    /// Inner I.
    pub inner_i: &'static str,
    /// Inner D.
    pub inner_d: &'static str,
}

impl TuneReport {
    /// The report of a tuning run, with the run's warnings plus `extra` ones (from reading).
    pub fn new(r: &TuneResult, extra: &[crate::Warning]) -> TuneReport {
        let (equations, condition, residual_rms) = r.inner_summary();
        let mut warnings = extra.to_vec();
        warnings.extend(r.warnings.iter().cloned());
        let gains = GainsReport {
            outer_p: r.gains.outer_p.as_ref().map(mat_to_rows),
            inner_p: mat_to_rows(&r.gains.inner_p),
            inner_i: mat_to_rows(&r.gains.inner_i),
            inner_d: mat_to_rows(&r.gains.inner_d),
            yaw: r.yaw,
        };
        TuneReport {
            intervals: r
                .intervals
                .as_ref()
                .map(|iv| IntervalsReport::new(iv, &gains)),
            cross_terms: r.cross_terms.clone(),
            mode: match r.mode {
                crate::vrft::Mode::Mimo => "mimo",
                crate::vrft::Mode::Siso => "siso",
            },
            ts: r.ts,
            reference: References {
                inner: (&r.inner).into(),
                outer: (&r.outer).into(),
            },
            instrument: InstrumentReport {
                signal: r.instrument.name(),
                lag: r.lag,
            },
            gains,
            windows: r.windows.clone(),
            diagnostics: Diagnostics {
                equations,
                condition,
                residual_rms,
                loops: r.loops.clone(),
            },
            warnings,
            controller: r.controller,
            discard: r.discard,
            units: Units {
                outer_p: "(rad/s)/rad",
                inner_p: "moment/(rad/s)",
                inner_i: "moment/rad",
                inner_d: "moment/(rad/s^2)",
            },
            log_controller: None,
            plant: None,
            prediction: None,
            choice: None,
            checks: None,
            yaw: None,
        }
    }
}

/// One axis of `vrft eval`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EvalAxis {
    /// `roll`, `pitch` or `yaw`.
    pub axis: crate::vrft::eval::ScoredAxis,
    /// Segment start, s.
    pub start_s: f64,
    /// Segment end, s.
    pub end_s: f64,
    /// Samples.
    pub samples: usize,
    /// J_M, rad².
    pub j_m: f64,
    /// J_r, rad².
    pub j_r: f64,
    /// Coupling RMS, rad.
    pub coupling_rms: f64,
}

/// One manoeuvre of `vrft eval` (a row of the paper's Table 5).
pub type EvalDoublet = DoubletScore;

/// A span that was refused, with why.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RejectedReport {
    /// `roll`, `pitch`, or null.
    pub axis: Option<Axis>,
    /// What kind of span (`doublet`, `pulse`, `3211`, `step`, `manoeuvre`, `broadband`).
    pub rule: &'static str,
    /// Start, s (the log's clock).
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// First sample.
    pub first: usize,
    /// Last sample.
    pub last: usize,
    /// Why, and what to do.
    pub why: String,
}

impl RejectedReport {
    /// A refusal on the record's clock.
    pub fn new(r: &Rejected, s: &Signals) -> RejectedReport {
        let t = |k: usize| s.time_s.get(k).copied().unwrap_or(f64::NAN);
        RejectedReport {
            axis: r.axis,
            rule: r.rule,
            start_s: t(r.first),
            end_s: t(r.last),
            first: r.first,
            last: r.last,
            why: r.why.clone(),
        }
    }

    /// Axis, rule and span, as a list item names the refusal: `roll doublet 1.000–2.000 s`.
    pub(crate) fn span(&self) -> String {
        format!(
            "{} {} {:.3}–{:.3} s",
            Axis::label(self.axis),
            self.rule,
            self.start_s,
            self.end_s
        )
    }

    /// The refusal as a terminal line: axis, rule (padded to `rule_width`), span and why.
    pub(crate) fn line(&self, rule_width: usize) -> String {
        format!(
            "  {:<6} {:<rule_width$} {:>10.3} {:>10.3}  {}",
            Axis::label(self.axis),
            self.rule,
            self.start_s,
            self.end_s,
            self.why
        )
    }
}

/// The controller that was flying during an evaluated flight.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct FlyingController {
    /// Where it came from: `log` (the log's parameters) or `--gains FILE`.
    pub source: String,
    /// Its gains.
    pub gains: GainsReport,
}

impl FlyingController {
    /// From gains and where they came from.
    pub fn new(source: String, g: &crate::vrft::Gains) -> FlyingController {
        FlyingController {
            source,
            gains: GainsReport::of(g),
        }
    }
}

/// What `vrft eval` reports.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EvalReport {
    /// Per axis: the mean over its manoeuvres (one manoeuvre: its own scores).
    pub axes: Vec<EvalAxis>,
    /// Per manoeuvre, roll first, each axis in time order.
    pub doublets: Vec<EvalDoublet>,
    /// Spans refused, with why.
    pub rejected: Vec<RejectedReport>,
    /// The controller that was flying, when the log or `--gains` says.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller: Option<FlyingController>,
    /// The outer model scored against.
    pub reference: ReferenceReport,
    /// Warnings.
    pub warnings: Vec<crate::Warning>,
}

impl EvalReport {
    /// The report of an evaluation of record `s`.
    pub fn new(
        e: &Evaluation,
        s: &Signals,
        mo: &ReferenceModel,
        warnings: &[crate::Warning],
    ) -> EvalReport {
        EvalReport {
            axes: e
                .axes
                .iter()
                .map(|a| EvalAxis {
                    axis: a.axis,
                    start_s: a.start_s,
                    end_s: a.end_s,
                    samples: a.samples,
                    j_m: a.j_m,
                    j_r: a.j_r,
                    coupling_rms: a.coupling_rms,
                })
                .collect(),
            doublets: e.doublets.clone(),
            rejected: e
                .rejected
                .iter()
                .map(|r| RejectedReport::new(r, s))
                .collect(),
            controller: None,
            reference: mo.into(),
            warnings: warnings.to_vec(),
        }
    }
}

/// Why a report could not be rendered.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// JSON serialisation failed.
    #[error("cannot render JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// TOML serialisation failed.
    #[error("cannot render TOML: {0}")]
    Toml(#[from] toml::ser::Error),
}

/// Renders a tune report.
///
/// # Errors
/// [`RenderError`] when serialisation fails (it does not for finite reports).
pub fn render_tune(r: &TuneReport, f: Format) -> Result<String, RenderError> {
    render(
        r,
        f,
        [text::tune_csv, text::tune_markdown, text::tune_table],
    )
}

/// `r` in format `f`: JSON and TOML by serde, CSV, Markdown and the terminal table by `text`'s
/// three renderers (in that order).
fn render<T: Serialize>(
    r: &T,
    f: Format,
    text: [fn(&T) -> String; 3],
) -> Result<String, RenderError> {
    Ok(match f {
        Format::Json => serde_json::to_string_pretty(r)? + "\n",
        Format::Toml => toml::to_string(r)?,
        Format::Csv => text[0](r),
        Format::Markdown => text[1](r),
        Format::Table => text[2](r),
    })
}

/// Renders an eval report.
///
/// # Errors
/// [`RenderError`] when serialisation fails.
pub fn render_eval(r: &EvalReport, f: Format) -> Result<String, RenderError> {
    render(
        r,
        f,
        [text::eval_csv, text::eval_markdown, text::eval_table],
    )
}
