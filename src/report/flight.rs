//! What `vrft report` shows, assembled into a [`Document`]: the identification flight with the
//! windows the fits used, the excitation and its spectrum, the fit diagnostics, the SISO and
//! MIMO gain tables, the reference models and their step responses, and the doublets (flown and
//! simulated) scored as in the paper's Figs. 6 and 10. The caller runs the tunings and the
//! simulations and hands over the results; this module only arranges and plots them.

use super::document::{fmt_sig, Block, Document, Section, Table};
use super::plot::{Plot, Scale, Span, SpanKind, PALETTE};
use super::TuneReport;
use crate::signals::{spectrum, Axis, Channel, Signals};
use crate::vrft::eval::{evaluate_flight, DoubletScore, Evaluation};
use crate::vrft::{ControllerClass, ReferenceModel, ReferenceSpec, TuneResult};
use crate::warning::texts;
use crate::window::detect::{DetectOptions, Rejected};
use crate::window::select::Survey;
use crate::window::Window;

/// One tuning mode's outcome: the result and its serialisable report (gains, units, warnings).
#[derive(Clone, Debug)]
pub struct TunedMode {
    /// The library's result (models, gains, windows, fits).
    pub result: TuneResult,
    /// The same as `vrft tune --format json` reports it (warnings from reading included).
    pub report: TuneReport,
}

/// Everything the report shows.
#[derive(Clone, Debug)]
pub struct ReportInput<'a> {
    /// The identification log as the user named it.
    pub file: String,
    /// The command line that made the report (shown so it can be re-run).
    pub command: String,
    /// The identification flight on its grid.
    pub signals: &'a Signals,
    /// The windows offered to the tuner (given with --window, from the log's markers, or found
    /// in the excitation), with what found them.
    pub candidates: Vec<Window>,
    /// The SISO tuning, or why it failed.
    pub siso: Result<TunedMode, String>,
    /// The MIMO tuning, or why it failed.
    pub mimo: Result<TunedMode, String>,
    /// Warnings from reading the log.
    pub read_warnings: Vec<crate::Warning>,
    /// What `vrft windows` finds in the identification flight: its manoeuvres and the spans the
    /// detectors refused, with why.
    pub survey: Survey,
    /// Doublet flights: given with --doublets, and the simulated ones.
    pub doublets: Vec<DoubletFlight>,
}

/// One doublet flight, scored (METHOD §8).
#[derive(Clone, Debug)]
pub struct DoubletFlight {
    /// What flew (e.g. `SISO`, `MIMO`, `baseline`, a file name).
    pub label: String,
    /// Where it came from: the file, or the simulator and its seed.
    pub origin: String,
    /// True for a flight of the simulator.
    pub simulated: bool,
    /// The record and its scores, or why there are none.
    pub data: Result<DoubletData, String>,
}

/// A scored doublet record.
#[derive(Clone, Debug)]
pub struct DoubletData {
    /// The record.
    pub signals: Signals,
    /// `M_o` applied to each axis's set-point (roll, pitch), filtered over the whole record from
    /// a zero state, rad.
    pub model: [Vec<f64>; 2],
    /// `M_o`'s step response from a zero state over the record: with `model`, `M_o` applied to
    /// the set-point's deviation from a trim φ̄ is `model − φ̄ · step` (as `vrft eval` scores).
    pub step: Vec<f64>,
    /// `vrft eval`'s scores: per doublet (trim removed), per-axis means, and the refused spans.
    pub evaluation: Evaluation,
}

impl DoubletFlight {
    /// Scores a doublet record against the outer model `outer` (built at the record's Ts) with
    /// [`evaluate_flight`] and the detector's defaults: the numbers `vrft eval FILE` prints.
    pub fn new(
        label: &str,
        origin: &str,
        simulated: bool,
        signals: Signals,
        outer: &ReferenceSpec,
    ) -> DoubletFlight {
        let data = (|| {
            let mo = outer
                .build(signals.ts)
                .map_err(|e| format!("outer reference model: {e}"))?;
            let evaluation = evaluate_flight(&signals, &mo, &DetectOptions::default())
                .map_err(|e| e.to_string())?;
            let model = [
                mo.filter(signals.get(Channel::RollSp), 0.0),
                mo.filter(signals.get(Channel::PitchSp), 0.0),
            ];
            let step = mo.filter(&vec![1.0; signals.len()], 0.0);
            Ok(DoubletData {
                signals,
                model,
                step,
                evaluation,
            })
        })();
        DoubletFlight {
            label: label.to_string(),
            origin: origin.to_string(),
            simulated,
            data,
        }
    }

    /// A flight that could not be flown or read.
    pub fn failed(label: &str, origin: &str, simulated: bool, why: String) -> DoubletFlight {
        DoubletFlight {
            label: label.to_string(),
            origin: origin.to_string(),
            simulated,
            data: Err(why),
        }
    }
}

const DEG: f64 = 180.0 / std::f64::consts::PI;
const INK: &str = "#222222";
const MEASURED: &str = "#1f77b4";
const EXCITATION: &str = "#ff7f0e";

/// Builds the report document.
pub fn build(input: &ReportInput) -> Document {
    let s = input.signals;
    let (t0, t1) = match (s.time_s.first(), s.time_s.last()) {
        (Some(a), Some(b)) => (*a, *b),
        _ => (0.0, 0.0),
    };
    let mut intro = vec![format!(
        "Identification flight `{}`: {} samples at Ts = {} s ({:.1} Hz), {:.3} s to {:.3} s on the vehicle's clock. Tuned twice with the same options, SISO (diagonal gains, each axis from its own windows) and MIMO (full 2x2 gains, all windows in one regression), so the two can be compared.",
        input.file,
        s.len(),
        s.ts,
        1.0 / s.ts,
        t0,
        t1
    )];
    intro.push(format!("Command: `{}`", input.command));
    let modes: Vec<(&str, Result<&TuneReport, &str>)> = modes(input)
        .into_iter()
        .map(|(n, m)| (n, m.as_ref().map(|t| &t.report).map_err(String::as_str)))
        .collect();
    let mut sections = vec![super::verdict::section(&modes), summary(input)];
    sections.push(flight_section(input));
    sections.push(excitation_section(input));
    sections.push(fit_section(input));
    sections.push(gains_section(input));
    if let Some(sec) = models_section(input) {
        sections.push(sec);
    }
    let yaw = modes.iter().find_map(|(_, m)| m.ok()?.yaw.as_ref());
    sections.extend(super::yaw::section(s, yaw));
    let flown: Vec<&DoubletFlight> = input.doublets.iter().filter(|d| !d.simulated).collect();
    if !flown.is_empty() {
        sections.push(doublet_section(
            "doublets",
            "Doublets (flown)",
            "Doublet flights given with --doublets, scored as `vrft eval` scores them (METHOD §8): J_M = mean((φ − M_o φ_o)²) measures how far the response is from the reference model, J_r = mean((φ − φ_o)²) how far from the set-point, both in rad² over the segment where the set-point is non-zero; the coupling is the RMS of the other axis's angle over that segment. Time is counted from the start of each flight's segment, so flights flown at different times overlay.",
            &flown,
        ));
    }
    let sim: Vec<&DoubletFlight> = input.doublets.iter().filter(|d| d.simulated).collect();
    if !sim.is_empty() {
        sections.push(doublet_section(
            "sim-doublets",
            "Doublets (simulated vehicle)",
            "The simulator's doublets (0.42 s, 22.5°, roll then pitch; `vrft::sim`, the default ADAM-0-like vehicle, not your vehicle) flown with the baseline and the tuned gains, scored as above. This checks the gains on a model before they fly; it says nothing about how well the model matches the real airframe.",
            &sim,
        ));
    }
    Document {
        title: format!("vrft report: {}", input.file),
        intro,
        sections,
    }
}

fn modes<'a>(input: &'a ReportInput) -> [(&'static str, &'a Result<TunedMode, String>); 2] {
    [("SISO", &input.siso), ("MIMO", &input.mimo)]
}

fn summary(input: &ReportInput) -> Section {
    let mut sec = Section::new("summary", "Summary");
    let mut t = Table::new(
        "Tunings",
        &[
            "mode",
            "outcome",
            "windows",
            "inner equations",
            "worst condition",
            "inner residual RMS",
            "outer loop",
        ],
        &[false, false, true, true, true, true, false],
    );
    for (name, m) in modes(input) {
        t.rows.push(match m {
            Ok(m) => {
                let d = &m.report.diagnostics;
                vec![
                    name.into(),
                    "tuned".into(),
                    m.report.windows.len().to_string(),
                    d.equations.to_string(),
                    format!("{:.3e}", d.condition),
                    format!("{:.3e}", d.residual_rms),
                    if m.report.gains.outer_p.is_some() {
                        "tuned".into()
                    } else {
                        "undefined (see warnings)".into()
                    },
                ]
            }
            Err(e) => vec![name.into(), format!("failed: {e}")],
        });
    }
    sec.blocks.push(Block::Table(t));
    sec.para("Read the sections in order: the flight and the windows the fits used, the excitation that makes the fit possible, how well-posed the fits were, the gains, the reference models they aim at, and the doublets that check them.");
    if !input.read_warnings.is_empty() {
        sec.blocks
            .push(Block::Heading("Warnings from reading the log".into()));
        sec.blocks.push(Block::List(texts(&input.read_warnings)));
    }
    sec
}

/// The candidate windows as shaded spans, with whether any fit used them.
fn spans(input: &ReportInput) -> Vec<Span> {
    let s = input.signals;
    let used: Vec<(f64, f64)> = modes(input)
        .iter()
        .filter_map(|(_, m)| m.as_ref().ok())
        .flat_map(|m| m.report.windows.iter().map(|w| (w.start_s, w.end_s)))
        .collect();
    input
        .candidates
        .iter()
        .filter_map(|w| {
            let (a, b) = (*s.time_s.get(w.first)?, *s.time_s.get(w.last)?);
            let kind = if used.iter().any(|u| u.0 == a && u.1 == b) {
                SpanKind::Used
            } else {
                SpanKind::Rejected
            };
            Some(Span {
                x0: a,
                x1: b,
                label: format!("{} · {}", Axis::label(w.axis), w.source),
                kind,
            })
        })
        .chain(refused_spans(s, &input.survey.rejected, 0.0))
        .chain(
            input
                .survey
                .found
                .iter()
                .filter(|f| f.used_by == Some("eval"))
                .filter_map(|f| {
                    Some(Span {
                        x0: *s.time_s.get(f.first)?,
                        x1: *s.time_s.get(f.last)?,
                        label: format!("{} · {}", Axis::label(f.axis), f.rule),
                        kind: SpanKind::Detected,
                    })
                }),
        )
        .collect()
}

/// The refused spans of `s` as hatched spans, their times less `t0`.
fn refused_spans<'a>(
    s: &'a Signals,
    rejected: &'a [Rejected],
    t0: f64,
) -> impl Iterator<Item = Span> + 'a {
    rejected.iter().filter_map(move |r| {
        Some(Span {
            x0: *s.time_s.get(r.first)? - t0,
            x1: *s.time_s.get(r.last)? - t0,
            label: format!("refused: {} {}", Axis::label(r.axis), r.rule),
            kind: SpanKind::Refused,
        })
    })
}

/// The table of refused spans (`flight` names the flight in a first column when given).
fn refused_table(caption: &str, rows: &[(Option<&str>, &Signals, &Rejected)]) -> Table {
    let with_flight = rows.iter().any(|r| r.0.is_some());
    let mut header: Vec<String> = Vec::new();
    if with_flight {
        header.push("flight".into());
    }
    header.extend(
        ["axis", "kind", "span (s)", "samples", "why"]
            .iter()
            .map(|h| h.to_string()),
    );
    let mut numeric = if with_flight { vec![false] } else { Vec::new() };
    numeric.extend([false, false, true, true, false]);
    let mut t = Table {
        caption: caption.into(),
        header,
        numeric,
        ..Table::default()
    };
    for (flight, s, r) in rows {
        let time = |k: usize| s.time_s.get(k).map_or("?".into(), |v| format!("{v:.3}"));
        let mut row = Vec::new();
        if with_flight {
            row.push(flight.unwrap_or("").to_string());
        }
        row.extend([
            Axis::label(r.axis).to_string(),
            r.rule.to_string(),
            format!("{}–{}", time(r.first), time(r.last)),
            (r.last.saturating_sub(r.first) + 1).to_string(),
            r.why.clone(),
        ]);
        t.rows.push(row);
    }
    t
}

fn scaled(x: &[f64], k: f64) -> Vec<f64> {
    x.iter().map(|v| v * k).collect()
}

fn flight_section(input: &ReportInput) -> Section {
    let s = input.signals;
    let mut sec = Section::new("flight", "The flight");
    sec.para("Time series of the identification flight on the vehicle's clock. Shaded: the windows offered to the fits, labelled with their axis and what found them (blue: used by a fit; grey: left out, the fit's warnings say why); green: the doublets, pulses and 3-2-1-1s the detector found; hatched grey: the spans the window and doublet detectors refused, listed with why in the table below. Angles and rates are shown in degrees for reading; the fits and the gains use radians.");
    let spans = spans(input);
    sec.blocks.push(Block::Table(windows_table(input)));
    if let Some(t) = detected_table(input) {
        sec.blocks.push(Block::Table(t));
    }
    if !input.survey.rejected.is_empty() {
        let rows: Vec<_> = input.survey.rejected.iter().map(|r| (None, s, r)).collect();
        sec.blocks.push(Block::Table(refused_table(
            "Spans refused (hatched in the plots), as `vrft windows` reports them",
            &rows,
        )));
    }
    series_figures(&mut sec, s, &spans);
    sec
}

/// The candidate windows, with which fits used them.
fn windows_table(input: &ReportInput) -> Table {
    let s = input.signals;
    let mut t = Table::new(
        "Windows",
        &[
            "axis",
            "found by",
            "start (s)",
            "end (s)",
            "samples",
            "SISO",
            "MIMO",
        ],
        &[false, false, true, true, true, false, false],
    );
    for w in &input.candidates {
        let (Some(a), Some(b)) = (s.time_s.get(w.first), s.time_s.get(w.last)) else {
            continue;
        };
        let used_by = |m: &Result<TunedMode, String>| match m {
            Ok(m)
                if m.report
                    .windows
                    .iter()
                    .any(|u| u.start_s == *a && u.end_s == *b) =>
            {
                "used"
            }
            Ok(_) => "left out",
            Err(_) => "-",
        };
        t.rows.push(vec![
            Axis::label(w.axis).to_string(),
            w.source.clone(),
            format!("{a:.3}"),
            format!("{b:.3}"),
            w.samples().to_string(),
            used_by(&input.siso).into(),
            used_by(&input.mimo).into(),
        ]);
    }
    t
}

/// The manoeuvres the detector found, as `vrft windows` lists them (none: `None`).
fn detected_table(input: &ReportInput) -> Option<Table> {
    let s = input.signals;
    let detected: Vec<_> = input
        .survey
        .found
        .iter()
        .filter(|f| f.used_by == Some("eval"))
        .collect();
    if detected.is_empty() {
        return None;
    }
    let mut t = Table::new(
        "Manoeuvres detected (as `vrft windows` lists them; green in the plots)",
        &[
            "axis",
            "shape",
            "span (s)",
            "samples",
            "amplitude (deg)",
            "period (s)",
            "trim (deg)",
            "confidence",
        ],
        &[false, false, true, true, true, true, true, true],
    );
    for f in detected {
        let time = |k: usize| s.time_s.get(k).map_or("?".into(), |v| format!("{v:.3}"));
        let opt =
            |v: Option<f64>, k: f64, p: usize| v.map_or("-".into(), |v| format!("{:.*}", p, v * k));
        t.rows.push(vec![
            Axis::label(f.axis).to_string(),
            f.rule.to_string(),
            format!("{}–{}", time(f.first), time(f.last)),
            (f.last.saturating_sub(f.first) + 1).to_string(),
            opt(f.amplitude, DEG, 2),
            opt(f.period_s, 1.0, 3),
            opt(f.trim, DEG, 2),
            opt(f.confidence, 1.0, 2),
        ]);
    }
    Some(t)
}

/// One series of a time plot: label, values, colour, dashed.
type Trace = (String, Vec<f64>, &'static str, bool);

/// The attitude, rate and moment plots of each axis, with the windows shaded.
fn series_figures(sec: &mut Section, s: &Signals, spans: &[Span]) {
    let time = s.time_s.clone();
    for ax in Axis::BOTH {
        let name = ax.name();
        let sym = if ax == Axis::Roll { "φ" } else { "ϑ" };
        let rate = if ax == Axis::Roll { "p" } else { "q" };
        let deg = |c: Channel| scaled(s.get(c), DEG);
        let raw = |c: Channel| s.get(c).to_vec();
        // two traces per figure, in figure order
        let traces: [Trace; 6] = [
            (format!("{name}_sp {sym}_o"), deg(ax.angle_sp()), INK, true),
            (format!("{name} {sym}"), deg(ax.angle()), MEASURED, false),
            (format!("{name}_rate_sp"), deg(ax.rate_sp()), INK, true),
            (
                format!("{name}_rate {rate}"),
                deg(ax.rate()),
                MEASURED,
                false,
            ),
            (format!("{name}_cmd u"), raw(ax.cmd()), MEASURED, false),
            (format!("{name}_exc ū"), raw(ax.exc()), EXCITATION, false),
        ];
        let figures = [
            ("attitude", "attitude", "angle (deg)"),
            ("rate", "body rate", "rate (deg/s)"),
            ("moment", "moment command", "moment (normalised)"),
        ];
        let captions = [
            format!("Measured {name} angle and its set-point (outer loop: y_o and r_o)."),
            format!("Measured {name} rate and the rate set-point the outer loop sent (inner loop: y_i and r_i)."),
            format!("Total {name} moment command to the mixer (controller output plus excitation; 1 = the largest moment the mixer gives) and the injected excitation alone."),
        ];
        let mut traces = traces.into_iter();
        for ((stem, what, unit), caption) in figures.into_iter().zip(captions) {
            let mut p = Plot::new(&format!("{name}: {what}"), "time (s)", unit);
            for (label, y, color, dashed) in traces.by_ref().take(2) {
                p = p.styled_line(&label, time.clone(), y, color, dashed);
            }
            p.spans = spans.to_vec();
            sec.figure(&format!("{name}_{stem}"), p, caption);
        }
    }
}

fn excitation_section(input: &ReportInput) -> Section {
    let s = input.signals;
    let mut sec = Section::new("excitation", "The excitation");
    sec.para("VRFT identifies the controller from how the loop answered the excitation, so the gains are only as good as the band the excitation covered. Per axis: the injected excitation around the axis's windows, then its power spectral density with that of the total moment command (Welch: Hann windows, 50 % overlap, mean removed; one-sided, so the area under the curve is the signal's mean square). The gains are trustworthy up to about the frequency where the excitation's spectrum falls into the noise; the reference models' bandwidths (ω in rad/s, divide by 2π for Hz) should sit well inside that band.");
    let spans = spans(input);
    let mut t = Table::new(
        "Excitation per axis (over the axis's windows)",
        &[
            "axis",
            "windows",
            "samples",
            "excitation RMS",
            "command RMS",
            "PSD segments",
            "resolution (Hz)",
        ],
        &[false, true, true, true, true, true, true],
    );
    for ax in Axis::BOTH {
        let (ranges, whole) = axis_ranges(input, ax);
        let (exc, cmd) = (s.get(ax.exc()), s.get(ax.cmd()));
        let longest = ranges.iter().map(|(a, b)| b + 1 - a).max().unwrap_or(0);
        let seg = spectrum::default_segment_len(longest);
        let pe = spectrum::welch_spans(exc, &ranges, s.ts, seg);
        let pc = spectrum::welch_spans(cmd, &ranges, s.ts, seg);
        let (segments, res) = match &pc {
            Ok(p) => (p.segments.to_string(), format!("{:.3}", p.resolution())),
            Err(e) => (e.to_string(), "-".into()),
        };
        t.rows.push(vec![
            ax.name().into(),
            if whole {
                "none: whole record".into()
            } else {
                (ranges.len()).to_string()
            },
            ranges
                .iter()
                .map(|(a, b)| b + 1 - a)
                .sum::<usize>()
                .to_string(),
            fmt_sig(rms_over(exc, &ranges), 4),
            fmt_sig(rms_over(cmd, &ranges), 4),
            segments,
            res,
        ]);
        excitation_figure(&mut sec, s, ax, &ranges, &spans);
        spectrum_figure(&mut sec, ax, exc, &pe, &pc);
    }
    sec.blocks.insert(1, Block::Table(t));
    sec
}

/// The sample ranges of the windows serving `ax`, or the whole record (then `true`) when none do.
fn axis_ranges(input: &ReportInput, ax: Axis) -> (Vec<(usize, usize)>, bool) {
    let mut ranges: Vec<(usize, usize)> = input
        .candidates
        .iter()
        .filter(|w| w.serves(ax))
        .map(|w| (w.first, w.last))
        .collect();
    let whole = ranges.is_empty();
    if whole {
        ranges.push((0, input.signals.len().saturating_sub(1)));
    }
    (ranges, whole)
}

/// The RMS of `x` over the sample ranges (NaN when they hold no sample).
fn rms_over(x: &[f64], ranges: &[(usize, usize)]) -> f64 {
    let (mut ss, mut n) = (0.0, 0usize);
    for &(a, b) in ranges {
        if let Some(v) = x.get(a..=b.min(x.len().saturating_sub(1))) {
            ss += v.iter().map(|x| x * x).sum::<f64>();
            n += v.len();
        }
    }
    if n > 0 {
        (ss / n as f64).sqrt()
    } else {
        f64::NAN
    }
}

/// The time series of `ax`'s excitation over the span of its windows, a second either side.
fn excitation_figure(
    sec: &mut Section,
    s: &Signals,
    ax: Axis,
    ranges: &[(usize, usize)],
    spans: &[Span],
) {
    let name = ax.name();
    let exc = s.get(ax.exc());
    let (a, b) = ranges
        .iter()
        .fold((usize::MAX, 0), |acc, r| (acc.0.min(r.0), acc.1.max(r.1)));
    let b = b.min(s.len().saturating_sub(1));
    let pad = ((1.0 / s.ts) as usize).min(s.len());
    let (a, b) = (
        a.saturating_sub(pad),
        (b + pad).min(s.len().saturating_sub(1)),
    );
    let (xs, ys) = match (s.time_s.get(a..=b), exc.get(a..=b)) {
        (Some(x), Some(y)) => (x.to_vec(), y.to_vec()),
        _ => (Vec::new(), Vec::new()),
    };
    let mut p = Plot::new(
        &format!("{name}: excitation ū"),
        "time (s)",
        "moment (normalised)",
    )
    .styled_line(&format!("{name}_exc"), xs, ys, EXCITATION, false);
    p.spans = spans
        .iter()
        .filter(|sp| sp.label.starts_with(name) || sp.label.starts_with("both"))
        .cloned()
        .collect();
    sec.figure(
        &format!("{name}_excitation"),
        p,
        format!("The {name} excitation injected at the mixer, around this axis's windows."),
    );
}

/// The spectra of `ax`'s excitation (`pe`) and moment command (`pc`) on log-log axes.
fn spectrum_figure(
    sec: &mut Section,
    ax: Axis,
    exc: &[f64],
    pe: &Result<spectrum::Psd, spectrum::SpectrumError>,
    pc: &Result<spectrum::Psd, spectrum::SpectrumError>,
) {
    let name = ax.name();
    let mut p = Plot::new(
        &format!("{name}: spectrum"),
        "frequency (Hz)",
        "PSD (moment²/Hz)",
    );
    p.x_scale = Scale::Log;
    p.y_scale = Scale::Log;
    if let Ok(pc) = pc {
        p = p.styled_line(
            &format!("{name}_cmd u"),
            pc.freq_hz.clone(),
            pc.density.clone(),
            MEASURED,
            false,
        );
    }
    let silent = exc.iter().all(|v| *v == 0.0);
    if let (Ok(pe), false) = (pe, silent) {
        p = p.styled_line(
            &format!("{name}_exc ū"),
            pe.freq_hz.clone(),
            pe.density.clone(),
            EXCITATION,
            false,
        );
    }
    let note = match (pe, silent) {
        (_, true) => {
            " The log has no excitation signal on this axis, so only the command is shown."
                .to_string()
        }
        (Err(e), _) => format!(" No spectrum: {e}."),
        _ => String::new(),
    };
    sec.figure(&format!("{name}_spectrum"), p, format!("Power spectral density of the {name} excitation and of the total {name} moment command over the same samples.{note}"));
}

fn fit_section(input: &ReportInput) -> Section {
    let mut sec = Section::new("fit", "Fit diagnostics");
    let class = modes(input)
        .iter()
        .find_map(|(_, m)| m.as_ref().ok().map(|m| m.result.controller))
        .unwrap_or(ControllerClass::Px4);
    let deriv = match class {
        ControllerClass::Px4 => {
            "− K_D^I Δ²y_L(t) / Ts   (derivative on the measured rate, PX4 form)"
        }
        ControllerClass::Ardupilot => {
            "+ K_D^I Δ²e_L(t) / Ts   (derivative on the rate error, ArduPilot form)"
        }
    };
    sec.blocks.push(Block::Code(format!(
        "inner loop (METHOD §5, velocity form), per window:\n  Δu_L(t) = K_P^I Δe_L(t) + K_I^I Ts e_L(t) {deriv}\n  u_L = M_i u,  y_L = M_i y_i,  e_L = (1 − M_i) y_i\nouter loop (METHOD §7, position form), inner gains held:\n  M_o r_i = K_P^O (1 − M_o) y_o,  r_i = e_i + y_i  (e_i from the inverse inner controller)\nextended instrumental variable (METHOD §6):\n  ζ(t) = [s_L(t+l); …; s_L(t−l)],  θ = (Rᵀ W⁻¹ R)⁻¹ Rᵀ W⁻¹ r,  R = (1/N) Σ ζ φᵀ,  r = (1/N) Σ ζ Δu_L"
    )));
    sec.para("How to read: equations N is the number of time instants in the regression; the condition number is that of the column-scaled system (below about 1e4 the gains are well determined; far above, the excitation did not separate the gains); the residual RMS is what the controller class could not explain (normalised moment for the inner loop, rad/s for the outer).");
    for (name, m) in modes(input) {
        sec.blocks.push(Block::Heading(name.to_string()));
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                sec.para(format!("{name} tuning failed: {e}"));
                continue;
            }
        };
        let r = &m.report;
        sec.para(format!(
            "Instrument `{}` with l = {}; {} samples left out at the start of each window; {} controller form; {} window(s).",
            r.instrument.signal,
            r.instrument.lag,
            r.discard,
            match r.controller {
                ControllerClass::Px4 => "PX4",
                ControllerClass::Ardupilot => "ArduPilot",
            },
            r.windows.len()
        ));
        let mut t = super::text::fits_table(r, "loop");
        t.caption = format!("{name} fits");
        sec.blocks.push(Block::Table(t));
        if r.warnings.is_empty() {
            sec.para(format!("{name}: no warnings."));
        } else {
            sec.para(format!("{name} warnings:"));
            sec.blocks.push(Block::List(texts(&r.warnings)));
        }
    }
    sec
}

/// `value ± half-width` to six significant digits (the value alone without an interval).
fn interval_cell(v: f64, h: Option<f64>) -> String {
    match h {
        Some(h) if h > 0.0 => format!("{} ± {}", fmt_sig(v, 6), fmt_sig(h, 2)),
        _ => fmt_sig(v, 6),
    }
}

/// Error bars of the diagonal gains, in % of each value: one vertical bar per gain.
fn error_bars(r: &TuneReport, mode: &str) -> Option<Plot> {
    let hw = r.half_widths();
    let mut p = Plot::new(
        &format!("{mode}: 95 % intervals of the diagonal gains"),
        "gain (K_P^O, K_P^I, K_I^I, K_D^I; roll then pitch)",
        "half-width (% of the value)",
    );
    let mut x = 0.0;
    for ((name, _, rows), h) in r.gain_list().into_iter().zip(hw) {
        let (Some(v), Some(h)) = (rows, h) else {
            continue;
        };
        for (a, axis) in ["roll", "pitch"].iter().enumerate() {
            x += 1.0;
            if v[a][a] != 0.0 {
                let pct = 100.0 * h[a][a] / v[a][a].abs();
                p = p.line(&format!("{name}[{axis}]"), vec![x, x], vec![-pct, pct]);
            }
        }
    }
    (x > 0.0).then_some(p)
}

fn gains_section(input: &ReportInput) -> Section {
    let mut sec = Section::new("gains", "Gains");
    sec.para("The tuned cascade (METHOD §3): outer rate_sp = K_P^O (att_sp − att); inner PID on the rate error. Entry row←column: e.g. roll←pitch is the roll moment produced by a pitch error. SISO gains are diagonal; MIMO adds the cross terms, which stock PX4 and ArduPilot firmware cannot fly (a MIMO parameter file keeps the diagonal). Values to six significant digits, as `vrft tune --format json` gives them in full.");
    for (name, m) in modes(input) {
        let mut t = Table::new(
            format!("{name} gains"),
            &super::text::GAINS_HEADER,
            &[false, false, true, true, true, true],
        );
        match m {
            Ok(m) => {
                let hw = m.report.half_widths();
                for ((g, unit, rows), h) in m.report.gain_list().into_iter().zip(hw) {
                    let mut row = vec![g.to_string(), unit.to_string()];
                    match rows {
                        Some(v) => row.extend(
                            [(0, 0), (0, 1), (1, 0), (1, 1)]
                                .map(|(a, b)| interval_cell(v[a][b], h.map(|h| h[a][b]))),
                        ),
                        None => row.push("undefined (see the fit warnings)".into()),
                    }
                    t.rows.push(row);
                }
            }
            Err(e) => t
                .rows
                .push(vec!["-".into(), format!("{name} tuning failed: {e}")]),
        }
        sec.blocks.push(Block::Table(t));
        if let Ok(m) = m {
            if let Some(c) = &m.report.cross_terms {
                sec.para(format!(
                    "{name} cross terms (`--cross-terms {}`): kept {}; fixed at 0 (interval held 0) {}.",
                    c.mode.name(),
                    super::listed(&c.kept),
                    super::listed(&c.dropped)
                ));
            }
            if let Some(p) = error_bars(&m.report, name) {
                sec.figure(&format!("{}_intervals", name.to_lowercase()), p, format!("{name}: each diagonal gain's 95 % interval relative to its value (value ± half-width, in % of the value; docs/method.md §7c). A bar beyond ±10 % means the flight was too short or too weak for that gain (the warnings say how much longer to fly)."));
            }
        }
    }
    let logged = modes(input).iter().find_map(|(_, m)| {
        m.as_ref()
            .ok()
            .and_then(|m| m.report.log_controller.clone())
    });
    if let Some(lc) = logged {
        if let Some(g) = &lc.gains {
            let mut t = Table::new(
                format!(
                    "The controller in the log ({:?} parameters), as cascade gains",
                    lc.autopilot
                ),
                &["gain", "roll", "pitch"],
                &[false, true, true],
            );
            for (name, v) in [
                ("K_P^O", g.outer_p),
                ("K_P^I", Some(g.inner_p)),
                ("K_I^I", Some(g.inner_i)),
                ("K_D^I", Some(g.inner_d)),
            ] {
                if let Some(v) = v {
                    t.rows
                        .push(vec![name.into(), fmt_sig(v[0][0], 6), fmt_sig(v[1][1], 6)]);
                }
            }
            sec.blocks.push(Block::Table(t));
        }
    }
    sec
}

fn models_section(input: &ReportInput) -> Option<Section> {
    let m = input.mimo.as_ref().or(input.siso.as_ref()).ok()?;
    let mut sec = Section::new("models", "Reference models");
    sec.para("The closed-loop responses the tuning aims at (METHOD §2): M(z) is the zero-order-hold discretisation of ω²/(s² + 2ζωs + ω²) times z^-d, unit DC gain. M_i is the rate loop's target, M_o the attitude loop's. Coefficients are of z^0, z^-1, … .");
    let mut t = Table::new(
        "Models",
        &[
            "model",
            "ω (rad/s)",
            "ζ",
            "delay (samples)",
            "numerator",
            "denominator",
        ],
        &[false, true, true, true, false, false],
    );
    let coeffs = |v: &[f64]| {
        v.iter()
            .map(|x| fmt_sig(*x, 7))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let models: [(&str, &ReferenceModel); 2] = [
        ("M_i (inner)", &m.result.inner),
        ("M_o (outer)", &m.result.outer),
    ];
    for (name, rm) in models {
        t.rows.push(vec![
            name.into(),
            rm.omega.map_or("custom".into(), |w| fmt_sig(w, 6)),
            rm.zeta.map_or("custom".into(), |z| fmt_sig(z, 6)),
            rm.delay.to_string(),
            coeffs(&rm.num),
            coeffs(&rm.den),
        ]);
    }
    sec.blocks.push(Block::Table(t));
    let horizon = models
        .iter()
        .filter_map(|(_, rm)| Some(8.0 / (rm.omega? * rm.zeta?)))
        .fold(0.0f64, f64::max);
    let horizon = if horizon > 0.0 {
        horizon.clamp(0.2, 10.0)
    } else {
        1.0
    };
    let ts = m.result.ts;
    let n = ((horizon / ts).ceil() as usize).clamp(2, 100_000);
    let t_axis: Vec<f64> = (0..n).map(|k| k as f64 * ts).collect();
    let ones = vec![1.0; n];
    let mut p = Plot::new(
        "Reference models: unit-step responses",
        "time since the step (s)",
        "response",
    );
    for (i, (name, rm)) in models.iter().enumerate() {
        p = p.styled_line(
            name,
            t_axis.clone(),
            rm.filter(&ones, 0.0),
            PALETTE[i],
            false,
        );
    }
    sec.figure("reference_steps", p, "Unit-step responses of M_i and M_o, sampled at Ts: what the rate loop and the attitude loop should do after a set-point step once the tuned gains fly.");
    Some(sec)
}

/// The same colour for the same controller in every plot: SISO blue, MIMO red, the baseline
/// purple; other labels take the rest of the palette in order.
fn flight_color(label: &str, i: usize) -> &'static str {
    match label.to_ascii_lowercase().as_str() {
        "siso" => PALETTE[0],
        "mimo" => PALETTE[1],
        "baseline" => PALETTE[4],
        _ => [PALETTE[2], PALETTE[3], PALETTE[5], PALETTE[6], PALETTE[7]][i % 5],
    }
}

fn doublet_section(id: &str, title: &str, explain: &str, flights: &[&DoubletFlight]) -> Section {
    let mut sec = Section::new(id, title);
    sec.para(explain);
    sec.para("The table has one row per doublet, pulse or 3-2-1-1 the detector found in each flight, scored on the deviation from its trim φ̄ (the set-point's median over the quiet span before it), then each axis's mean over its manoeuvres: the numbers `vrft eval FILE` prints.");
    sec.blocks.push(Block::Table(doublet_table(flights)));
    let refused: Vec<(Option<&str>, &Signals, &Rejected)> = flights
        .iter()
        .filter_map(|f| Some((f, f.data.as_ref().ok()?)))
        .flat_map(|(f, d)| {
            d.evaluation
                .rejected
                .iter()
                .map(move |r| (Some(f.label.as_str()), &d.signals, r))
        })
        .collect();
    if !refused.is_empty() {
        sec.blocks.push(Block::Table(refused_table(
            "Spans the detector refused in these flights (not scored; hatched in the plots)",
            &refused,
        )));
    }
    if let Some(lines) = siso_against_mimo(flights) {
        sec.para("SISO against MIMO: the MIMO gains' cross terms are there to cancel the coupling between the axes, so the other axis should move less during each doublet.");
        sec.blocks.push(Block::List(lines));
    }
    let (prefix, tag) = if id == "doublets" {
        ("", "")
    } else {
        ("sim_", " (simulated vehicle)")
    };
    for ax in Axis::BOTH {
        doublet_figures(&mut sec, ax, flights, prefix, tag);
    }
    sec
}

/// The doublet scores: one row per manoeuvre and one per axis mean, for every flight.
fn doublet_table(flights: &[&DoubletFlight]) -> Table {
    let mut numeric = [true; 12];
    numeric[..4].fill(false);
    let mut t = Table::new(
        "Doublet scores",
        &[
            "controller",
            "source",
            "axis",
            "manoeuvre",
            "segment (s)",
            "samples",
            "amplitude (deg)",
            "trim (deg)",
            "J_M (rad²)",
            "J_r (rad²)",
            "coupling RMS (rad)",
            "coupling RMS (deg)",
        ],
        &numeric,
    );
    for f in flights {
        match &f.data {
            Ok(d) => score_rows(&mut t.rows, f, &d.evaluation),
            Err(e) => t.rows.push(vec![
                f.label.clone(),
                f.origin.clone(),
                "-".into(),
                format!("not scored: {e}"),
            ]),
        }
    }
    t
}

/// The rows of one scored flight: each manoeuvre per axis, then the axis's mean.
fn score_rows(rows: &mut Vec<Vec<String>>, f: &DoubletFlight, e: &Evaluation) {
    for ax in Axis::BOTH {
        let mine: Vec<&DoubletScore> = e.doublets.iter().filter(|x| x.axis == ax).collect();
        for (k, sc) in mine.iter().enumerate() {
            rows.push(vec![
                f.label.clone(),
                f.origin.clone(),
                ax.name().into(),
                format!("{} {}", sc.rule, k + 1),
                format!("{:.3}–{:.3}", sc.start_s, sc.end_s),
                sc.samples.to_string(),
                format!("{:.2}", sc.amplitude * DEG),
                format!("{:.2}", sc.trim * DEG),
                format!("{:.4e}", sc.j_m),
                format!("{:.4e}", sc.j_r),
                format!("{:.4e}", sc.coupling_rms),
                format!("{:.3}", sc.coupling_rms * DEG),
            ]);
        }
        if let Some(m) = e.axes.iter().find(|a| a.axis == ax) {
            rows.push(vec![
                f.label.clone(),
                f.origin.clone(),
                ax.name().into(),
                format!("mean of {}", mine.len()),
                format!("{:.3}–{:.3}", m.start_s, m.end_s),
                m.samples.to_string(),
                "-".into(),
                "-".into(),
                format!("{:.4e}", m.j_m),
                format!("{:.4e}", m.j_r),
                format!("{:.4e}", m.coupling_rms),
                format!("{:.3}", m.coupling_rms * DEG),
            ]);
        }
    }
}

/// SISO's coupling and J_M against MIMO's, per axis, when both flights were scored.
fn siso_against_mimo(flights: &[&DoubletFlight]) -> Option<Vec<String>> {
    let find = |label: &str| {
        flights
            .iter()
            .find(|f| f.label.eq_ignore_ascii_case(label))
            .and_then(|f| f.data.as_ref().ok())
    };
    let (si, mi) = (find("SISO")?, find("MIMO")?);
    let mut lines = Vec::new();
    for ax in Axis::BOTH {
        let c = |d: &DoubletData| {
            d.evaluation
                .axes
                .iter()
                .find(|s| s.axis == ax)
                .map(|s| (s.coupling_rms, s.j_m))
        };
        if let (Some((cs, js)), Some((cm, jm))) = (c(si), c(mi)) {
            let ratio = |a: f64, b: f64| {
                if b > 0.0 {
                    format!("{:.1}x", a / b)
                } else {
                    "-".into()
                }
            };
            lines.push(format!(
                "{} doublets: coupling SISO {:.3}° vs MIMO {:.3}° (MIMO {} lower); J_M SISO {:.3e} vs MIMO {:.3e} rad² (means over the manoeuvres).",
                ax.name(),
                cs * DEG,
                cm * DEG,
                ratio(cs, cm),
                js,
                jm
            ));
        }
    }
    (!lines.is_empty()).then_some(lines)
}

/// One manoeuvre of one flight: the flight, its record, the score, and its number in the flight.
type Scored<'a> = (&'a DoubletFlight, &'a DoubletData, &'a DoubletScore, usize);

/// Every manoeuvre of axis `ax`, each flight's in time order.
fn scored_manoeuvres<'a>(flights: &[&'a DoubletFlight], ax: Axis) -> Vec<Scored<'a>> {
    flights
        .iter()
        .filter_map(|f| Some((*f, f.data.as_ref().ok()?)))
        .flat_map(|(f, d)| {
            d.evaluation
                .doublets
                .iter()
                .filter(move |x| x.axis == ax)
                .enumerate()
                .map(move |(k, sc)| (f, d, sc, k + 1))
        })
        .collect()
}

/// The samples plotted around a manoeuvre: from 0.25 s before its segment to 1.5 s (or twice
/// the segment) after it.
fn cut(d: &DoubletData, sc: &DoubletScore) -> (usize, usize) {
    let s = &d.signals;
    let seg = (sc.end_s - sc.start_s).max(0.0);
    let a = s.index_at_or_after(sc.start_s - 0.25 - 1e-9);
    let end = s.index_at_or_after(sc.end_s + (1.5f64).max(2.0 * seg) + 1e-9);
    (a, end.min(s.len()).max(a))
}

/// The times of samples `a..b` from the manoeuvre's segment start.
fn cut_time(d: &DoubletData, sc: &DoubletScore, a: usize, b: usize) -> Vec<f64> {
    d.signals
        .time_s
        .get(a..b)
        .unwrap_or(&[])
        .iter()
        .map(|t| t - sc.start_s)
        .collect()
}

/// M_o (φ_o − φ̄) over samples `a..b`, in degrees.
fn model_of(ax: Axis, d: &DoubletData, sc: &DoubletScore, a: usize, b: usize) -> Vec<f64> {
    let (Some(m), Some(st)) = (
        d.model.get(ax.index()).and_then(|m| m.get(a..b)),
        d.step.get(a..b),
    ) else {
        return Vec::new();
    };
    m.iter()
        .zip(st)
        .map(|(m, st)| (m - sc.trim * st) * DEG)
        .collect()
}

/// The label of a manoeuvre: the flight's, numbered when the flight has several.
fn manoeuvre_tag(scored: &[Scored], (f, _, _, k): &Scored) -> String {
    if scored.iter().filter(|x| std::ptr::eq(x.0, *f)).count() > 1 {
        format!("{} #{k}", f.label)
    } else {
        f.label.clone()
    }
}

/// The response and coupling plots of axis `ax`'s manoeuvres in these flights, if any.
fn doublet_figures(
    sec: &mut Section,
    ax: Axis,
    flights: &[&DoubletFlight],
    prefix: &str,
    tag: &str,
) {
    let scored = scored_manoeuvres(flights, ax);
    if scored.is_empty() {
        return;
    }
    let name = ax.name();
    let other = ax.other().name();
    let resp = Plot::new(
        &format!("{name} doublets: response less trim{tag}"),
        "time from the segment start (s)",
        &format!("{name} − trim (deg)"),
    );
    let coup = Plot::new(
        &format!("{name} doublets: coupling, {other} angle{tag}"),
        "time from the segment start (s)",
        &format!("{other} (deg)"),
    );
    let (resp, mut coup, spans, models_differ) = flown_lines(resp, coup, ax, &scored);
    let mut resp = model_lines(resp, ax, &scored, models_differ);
    resp.spans = spans.clone();
    coup.spans = spans;
    sec.figure(&format!("{prefix}{name}_doublet"), resp, format!("Each {name} manoeuvre the detector found (numbered per flight when there are several), less its trim φ̄, against M_o applied to the set-point's deviation from the trim (dashed): the closer, the better the loop matches the reference model (J_M). Grey: the set-point less its trim. Hatched: spans the detector refused."));
    sec.figure(&format!("{prefix}{name}_coupling"), coup, format!("The {other} angle during each {name} manoeuvre: ideally flat; its RMS (less its trim) over the segment is the coupling in the table."));
}

/// Adds each manoeuvre's response (less trim) and the other axis's angle to the plots, the
/// first one's set-point too; gives back the refused spans near the manoeuvres and whether the
/// model responses differ between manoeuvres.
fn flown_lines(
    mut resp: Plot,
    mut coup: Plot,
    ax: Axis,
    scored: &[Scored],
) -> (Plot, Plot, Vec<Span>, bool) {
    let name = ax.name();
    let other = ax.other().name();
    let mut first_model: Option<Vec<f64>> = None;
    let mut models_differ = false;
    let mut spans = Vec::new();
    for (i, m) in scored.iter().enumerate() {
        let (f, d, sc, _) = *m;
        let (a, b) = cut(d, sc);
        let s = &d.signals;
        let x = cut_time(d, sc, a, b);
        let less = |v: &[f64], off: f64| {
            v.get(a..b)
                .map_or(Vec::new(), |v| v.iter().map(|y| (y - off) * DEG).collect())
        };
        let model = model_of(ax, d, sc, a, b);
        match &first_model {
            None => first_model = Some(model),
            Some(m0) => {
                models_differ |= m0.len() != model.len()
                    || m0.iter().zip(&model).any(|(p, q)| (p - q).abs() > 1e-6);
            }
        }
        let tagk = manoeuvre_tag(scored, m);
        if i == 0 {
            resp = resp.styled_line(
                &format!("set-point {name}_sp − trim"),
                x.clone(),
                less(s.get(ax.angle_sp()), sc.trim),
                "#999999",
                false,
            );
        }
        let color = flight_color(&f.label, i);
        resp = resp.styled_line(
            &format!("{tagk} {name}"),
            x.clone(),
            less(s.get(ax.angle()), sc.trim),
            color,
            false,
        );
        coup = coup.styled_line(
            &format!("{tagk} {other}"),
            x.clone(),
            less(s.get(ax.other().angle()), 0.0),
            color,
            false,
        );
        // refused spans of this flight near the manoeuvre, on its time axis
        if let (Some(x0), Some(x1)) = (x.first(), x.last()) {
            spans.extend(
                refused_spans(s, &d.evaluation.rejected, sc.start_s)
                    .filter(|sp| sp.x1 >= *x0 && sp.x0 <= *x1),
            );
        }
    }
    (resp, coup, spans, models_differ)
}

/// Adds the model responses: one line when the set-points were the same, else one per manoeuvre.
fn model_lines(mut resp: Plot, ax: Axis, scored: &[Scored], models_differ: bool) -> Plot {
    let name = ax.name();
    for (i, m) in scored.iter().enumerate() {
        if i > 0 && !models_differ {
            break;
        }
        let (f, d, sc, _) = *m;
        let (a, b) = cut(d, sc);
        let x = cut_time(d, sc, a, b);
        let y = model_of(ax, d, sc, a, b);
        let (label, color) = if models_differ {
            (
                format!("M_o ({name}_sp − trim) ({})", manoeuvre_tag(scored, m)),
                flight_color(&f.label, i),
            )
        } else {
            (format!("M_o ({name}_sp − trim) (reference)"), INK)
        };
        resp = resp.styled_line(&label, x, y, color, true);
    }
    resp
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::html::render_html;
    use crate::report::markdown_report::render_markdown;

    fn parse_ok(html: &str) {
        let opts = roxmltree::ParsingOptions {
            allow_dtd: true,
            ..Default::default()
        };
        if let Err(e) = roxmltree::Document::parse_with_options(html, opts) {
            panic!("not well-formed: {e}");
        }
    }

    #[test]
    fn degenerate_inputs_still_give_a_page() {
        // empty, one-sample and short records; failed tunings; windows past the end; a doublet
        // record without a doublet
        for n in [0usize, 1, 5, 300] {
            let mut s = Signals::zeros(n, 0.004, 100.0);
            if n > 2 {
                s.get_mut(Channel::RollExc)[1] = f64::NAN;
                s.get_mut(Channel::RollCmd)[2] = f64::INFINITY;
            }
            let input = ReportInput {
                file: "x.csv".into(),
                command: "vrft report x.csv -o r.html".into(),
                signals: &s,
                candidates: vec![Window {
                    axis: Some(Axis::Roll),
                    first: 3,
                    last: 10_000,
                    source: "manual".into(),
                }],
                siso: Err("no excitation <found> & \"quoted\"".into()),
                mimo: Err("no excitation".into()),
                read_warnings: vec![crate::Warning::NoCanonicalChannel],
                survey: crate::window::select::survey(&s, &[]),
                doublets: vec![
                    DoubletFlight::new(
                        "SISO",
                        "d.csv",
                        false,
                        Signals::zeros(n, 0.004, 0.0),
                        &ReferenceSpec::SecondOrder {
                            omega: 10.0,
                            zeta: 0.7,
                            delay: 0,
                        },
                    ),
                    DoubletFlight::failed("MIMO", "sim", true, "diverged".into()),
                ],
            };
            let doc = build(&input);
            let html = render_html(&doc);
            parse_ok(&html);
            assert!(html.contains("no excitation &lt;found&gt; &amp; &quot;quoted&quot;"));
            assert!(html.contains("not scored"));
            let md = render_markdown(&doc, "r_plots");
            assert_eq!(md.plots.len(), doc.figures().count());
            for (_, svg) in &md.plots {
                parse_ok(svg);
            }
        }
    }
}
