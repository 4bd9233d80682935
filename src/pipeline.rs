//! One flight file to a tune document: detect the format, read it onto the uniform grid,
//! choose the windows and the options, fit, and assemble the report. The one path that
//! `vrft tune`, `vrft report`, `vrft batch` and the Python package share, so that each of them
//! writes the same document for the same file and options.
//!
//! Errors are `anyhow` chains whose messages name the file and, for a corrupt log, the byte
//! offset ([`crate::log::LogError::Corrupt`] is the root cause there); callers add nothing but
//! their own context.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;

use crate::log::mavlink_map::RateNeeds;
use crate::log::{self, Autopilot, Format, Marker, ReadOptions};
use crate::predict::judge::{tune_judged, Baseline, Judged, Selection};
use crate::report::verdict::Judgement;
use crate::report::{LogControllerReport, TuneReport};
use crate::signals::flight::{FlightState, VehicleClass};
use crate::signals::{resample, Channel, RawSignals, Signals};
use crate::vrft::{
    ControllerClass, CrossTerms, Initial, Instrument, Mode, ReferenceModel, ReferenceSpec,
    TuneOptions, TuneResult, Weight,
};
use crate::window::{select::select_with, InstrumentAdvice, Window};

/// A flight ready for tuning or evaluation.
pub struct Loaded {
    /// The record.
    pub signals: Signals,
    /// Excitation spans marked by the log.
    pub markers: Vec<Marker>,
    /// Warnings from reading.
    pub warnings: Vec<crate::Warning>,
    /// Autopilot, when known.
    pub autopilot: Autopilot,
    /// The log's parameters.
    pub params: BTreeMap<String, f64>,
    /// Why the log's streams are too slow for the inner loop, if they are (logs only).
    pub inner_refusal: Option<String>,
    /// Why they are too slow for the outer loop, if they are.
    pub outer_refusal: Option<String>,
}

impl Loaded {
    /// A flight known only by its signals (a CSV, or arrays in memory): no markers, parameters
    /// or autopilot.
    pub fn from_signals(signals: Signals, warnings: Vec<crate::Warning>) -> Loaded {
        Loaded {
            signals,
            markers: Vec::new(),
            warnings,
            autopilot: Autopilot::Unknown,
            params: Default::default(),
            inner_refusal: None,
            outer_refusal: None,
        }
    }
}

/// The rate (Hz) of each of `chans` in `raw`, from its median interval (None: missing, fewer
/// than 2 samples or no positive interval), each distinct stamp vector measured once.
fn channel_rates(raw: &RawSignals, chans: &[Channel]) -> Vec<(Channel, Option<f64>)> {
    let mut medians = crate::signals::Medians::default();
    chans
        .iter()
        .map(|&c| {
            let median = raw.get(c).and_then(|s| medians.of(s));
            (c, median.filter(|d| *d > 0.0).map(|d| 1.0 / d))
        })
        .collect()
}

fn onboard_rates(
    raw: &RawSignals,
    needs: RateNeeds,
    format: Format,
) -> (Option<String>, Option<String>) {
    let rates = channel_rates(raw, &Channel::TUNED);
    let hz = |c: Channel| rates.iter().find(|(k, _)| *k == c).and_then(|(_, r)| *r);
    let advice = match format {
        Format::Dataflash => "log at the loop rate: on ArduPilot enable fast attitude (ATTITUDE_FAST) and PID in LOG_BITMASK",
        _ => "log at the loop rate: on PX4 set SDLOG_PROFILE to include high rate and system identification",
    };
    let check = |omega: f64, chans: &[Channel], which: &str| -> Option<String> {
        let need = 20.0 * omega / (2.0 * std::f64::consts::PI);
        let slow: Vec<String> = chans
            .iter()
            .filter_map(|&c| {
                hz(c)
                    .filter(|r| *r < need)
                    .map(|r| format!("{} at {r:.1} Hz", c.name()))
            })
            .collect();
        (!slow.is_empty()).then(|| {
            format!(
                "the {which} loop cannot be tuned from these signals: its reference model (ω = {omega} rad/s) needs every signal it reads at {need:.0} Hz or more (20 samples per radian of bandwidth), and the log has {}; {advice}",
                slow.join(", ")
            )
        })
    };
    (
        check(
            needs.inner_omega,
            &[
                Channel::RollRate,
                Channel::PitchRate,
                Channel::RollCmd,
                Channel::PitchCmd,
            ],
            "inner (rate)",
        ),
        check(
            needs.outer_omega,
            &[Channel::Roll, Channel::Pitch],
            "outer (attitude)",
        ),
    )
}

/// Why each loop cannot be tuned from the log's streams (inner, outer), if it cannot: the one
/// rate rule of `tune`, `report`, `eval`, `windows` and `inspect` (20 samples per radian of the
/// loop's reference bandwidth, METHOD §10), with the telemetry or logging advice of the format.
pub fn rate_refusals(
    data: &log::LogData,
    format: Format,
    needs: RateNeeds,
) -> (Option<String>, Option<String>) {
    let telemetry =
        format == Format::Tlog || (format == Format::Mcap && data.autopilot != Autopilot::Px4);
    if telemetry {
        let r = log::mavlink_map::rate_report(&data.raw, data.autopilot, needs, None);
        (r.inner_refusal(), r.outer_refusal())
    } else {
        onboard_rates(&data.raw, needs, format)
    }
}

/// The rates a command needs: those of its reference models (the defaults for a model given as a
/// transfer function, which has no single ω).
pub fn needs_of(inner: Option<&ReferenceSpec>, outer: Option<&ReferenceSpec>) -> RateNeeds {
    let d = RateNeeds::default();
    let omega = |r: Option<&ReferenceSpec>, dflt: f64| match r {
        Some(ReferenceSpec::SecondOrder { omega, .. }) => *omega,
        _ => dflt,
    };
    RateNeeds {
        inner_omega: omega(inner, d.inner_omega),
        outer_omega: omega(outer, d.outer_omega),
    }
}

/// Refuses a log whose vehicle cannot be tuned or never flew (METHOD §15), and says what else
/// the user must know about its flight state.
///
/// # Errors
/// A vehicle that is not a multirotor (or VTOL), or one never armed or never airborne.
pub fn check_flight(path: &Path, flight: &FlightState) -> anyhow::Result<Vec<String>> {
    let what = |f: &FlightState| {
        f.vehicle_source
            .as_deref()
            .map_or(String::new(), |s| format!(" ({s})"))
    };
    if !flight.vehicle.tunable() {
        anyhow::bail!(
            "`{}` was written by a {}{}: vrft tunes the attitude loops of multirotors (and of VTOLs in multicopter flight) only",
            path.display(),
            flight.vehicle.name(),
            what(flight)
        );
    }
    if flight.armed.as_ref().is_some_and(|a| a.is_empty()) {
        anyhow::bail!(
            "`{}`: the vehicle was never armed in this log ({} never says armed), so it never flew and there is nothing to tune or score; use the log of a flight",
            path.display(),
            flight.sources.first().map_or("the log", String::as_str)
        );
    }
    if flight.flying().is_some_and(|f| f.is_empty()) {
        anyhow::bail!(
            "`{}`: the vehicle was armed but never airborne{} ({}), so there is nothing to tune or score; use the log of a flight",
            path.display(),
            if flight.vehicle == VehicleClass::Vtol {
                " in multicopter flight"
            } else {
                ""
            },
            flight.sources.join(", ")
        );
    }
    let mut notes = Vec::new();
    if flight.vehicle == VehicleClass::Vtol {
        notes.push(format!(
            "the vehicle is a VTOL{}: only its multicopter phases are used",
            what(flight)
        ));
    }
    if flight.unknown() {
        notes.push(
            "the log records no arming or landing state: every sample is treated as flying (check the spans with `vrft windows`)"
                .into(),
        );
    }
    Ok(notes)
}

/// Reads any supported file into a uniform record, reporting the bytes read to
/// `opts.progress` when it is set (its total is set to the file's size). The vehicle must have
/// flown ([`check_flight`]); `needs` are the reference models the command uses (None: the
/// defaults), for the one rate rule ([`rate_refusals`]) every command applies.
///
/// # Errors
/// The file cannot be read, its format is unknown or corrupt, the vehicle cannot be tuned or
/// never flew, or the log lacks a `needed` channel.
pub fn load(
    path: &Path,
    needed: &[Channel],
    needs: Option<RateNeeds>,
    opts: &ReadOptions,
) -> anyhow::Result<Loaded> {
    let head = log::read_head(path)?;
    let format = log::detect(path, &head).with_context(|| {
        format!(
            "cannot tell the format of `{}` from its first bytes or its extension; vrft reads the canonical .csv, .tlog, .ulg, .bin and .mcap",
            path.display()
        )
    })?;
    if let (Some(p), Ok(m)) = (&opts.progress, std::fs::metadata(path)) {
        p.set_total(m.len());
    }
    if format == Format::Csv {
        let rec = match &opts.progress {
            Some(p) => crate::signals::csv::read_path_with_progress(path, &|b| p.set(b))?,
            None => crate::signals::csv::read_path(path)?,
        };
        return Ok(Loaded::from_signals(rec.signals, rec.warnings));
    }
    let mut data = log::read(path, format, opts)?;
    let flight_notes = check_flight(path, &data.raw.flight)?;
    let (inner_refusal, outer_refusal) = rate_refusals(&data, format, needs.unwrap_or_default());
    // the record is not read again: its columns on the grid's instants become the grid's
    let raw = std::mem::take(&mut data.raw);
    let g = resample::to_grid_owned(raw, None).with_context(|| {
        format!(
            "cannot build the canonical signals from `{}`",
            path.display()
        )
    })?;
    let missing: Vec<&str> = needed
        .iter()
        .filter(|c| g.missing.contains(c))
        .map(|c| c.name())
        .collect();
    if !missing.is_empty() {
        anyhow::bail!(
            "`{}` ({}) has no data for {}; see `vrft inspect {}` and docs/formats.md for the messages each channel comes from",
            path.display(),
            format.name(),
            missing.join(", "),
            path.display()
        );
    }
    let mut warnings = data.warnings;
    warnings.extend(
        flight_notes
            .into_iter()
            .map(|detail| crate::Warning::FlightNote { detail }),
    );
    warnings.extend(g.warnings);
    Ok(Loaded {
        inner_refusal,
        outer_refusal,
        signals: g.signals,
        markers: data.markers,
        warnings,
        autopilot: data.autopilot,
        params: data.params,
    })
}

/// A reference model from `W,ZETA[,DELAY]` or a custom `NUM/DEN` (which wins), checked at a
/// nominal Ts so that syntax errors show before any file is read; `flag` names the option in
/// the error (`--inner`, `--outer`).
///
/// # Errors
/// The specification does not parse or is not a valid model.
pub fn reference_spec(spec: &str, tf: Option<&str>, flag: &str) -> anyhow::Result<ReferenceSpec> {
    if let Some(tf) = tf {
        let m = ReferenceModel::parse_tf(tf, 0.004).with_context(|| format!("{flag}-tf"))?;
        return Ok(ReferenceSpec::Tf {
            num: m.num,
            den: m.den,
        });
    }
    let m = ReferenceModel::parse_spec(spec, 0.004).with_context(|| flag.to_string())?;
    Ok(ReferenceSpec::SecondOrder {
        omega: m.omega.unwrap_or(0.0),
        zeta: m.zeta.unwrap_or(0.0),
        delay: m.delay,
    })
}

/// What to tune with, as the user gives it (the CLI's tuning flags, the Python keywords); `None`
/// fields are chosen from the log. [`TuningRequest::default`] is the CLI's defaults.
#[derive(Clone, Debug)]
pub struct TuningRequest {
    /// MIMO or SISO.
    pub mode: Mode,
    /// Inner reference model `W,ZETA[,DELAY]`.
    pub inner: String,
    /// Outer reference model `W,ZETA[,DELAY]`.
    pub outer: String,
    /// Custom discrete inner model `NUM/DEN` (overrides `inner`).
    pub inner_tf: Option<String>,
    /// Custom discrete outer model `NUM/DEN` (overrides `outer`).
    pub outer_tf: Option<String>,
    /// Instrument; `None`: the logged excitation, else what the window selection advises.
    pub instrument: Option<Instrument>,
    /// Instrument half-length l, samples.
    pub lag: usize,
    /// Samples left out at the start of each window.
    pub discard: usize,
    /// IV weight.
    pub weight: Weight,
    /// Filter state before each window.
    pub initial: Initial,
    /// Inner PID derivative form; `None`: the log's autopilot, PX4 for a CSV.
    pub controller: Option<ControllerClass>,
    /// `[AXIS:]START:END` spans instead of the detected windows.
    pub windows: Vec<String>,
    /// Vehicle and topic instance to read (and where to report progress).
    pub read: ReadOptions,
    /// The paper's manual mode (`inner`/`outer` as given) or the choice of METHOD §13.
    pub selection: Selection,
    /// The controller that flew the log, as a gains JSON, when the log carries no parameters.
    pub baseline: Option<std::path::PathBuf>,
    /// Which MIMO cross terms to keep (METHOD §14).
    pub cross_terms: CrossTerms,
    /// Tune the yaw loop: `Some(true)` required (refused when the log has no yaw excitation),
    /// `Some(false)` never, `None` when the log excites yaw (`--axes`).
    pub yaw: Option<bool>,
    /// Yaw inner reference model `W,ZETA[,DELAY]`; with `yaw_outer`, the yaw loop's manual
    /// mode (either one given: the other is [`YAW_INNER`]/[`YAW_OUTER`]); neither: chosen on
    /// the yaw grid.
    pub yaw_inner: Option<String>,
    /// Yaw outer reference model `W,ZETA[,DELAY]`.
    pub yaw_outer: Option<String>,
}

/// The yaw inner model of the manual mode when only `--yaw-outer` is given.
pub const YAW_INNER: &str = "10,1.0";
/// The yaw outer model of the manual mode when only `--yaw-inner` is given.
pub const YAW_OUTER: &str = "2,0.8";

impl Default for TuningRequest {
    fn default() -> Self {
        TuningRequest {
            mode: Mode::Mimo,
            inner: "20,0.4".into(),
            outer: "10,0.7".into(),
            inner_tf: None,
            outer_tf: None,
            instrument: None,
            lag: 10,
            discard: 50,
            weight: Weight::Identity,
            initial: Initial::Steady,
            controller: None,
            windows: Vec::new(),
            read: ReadOptions::default(),
            selection: Selection::Choose(crate::predict::Grid::default()),
            baseline: None,
            cross_terms: CrossTerms::Significant,
            yaw: None,
            yaw_inner: None,
            yaw_outer: None,
        }
    }
}

/// A flight read and the tuning options chosen for it.
pub struct Prepared {
    /// The flight.
    pub loaded: Loaded,
    /// The options (windows from the request or the log).
    pub opts: TuneOptions,
    /// Warnings from reading and from choosing the options.
    pub warnings: Vec<crate::Warning>,
    /// Manual models or the choice.
    pub selection: Selection,
    /// The log's controller (the request's baseline file, else the log's parameters).
    pub baseline: Option<Baseline>,
    /// The yaw loop, when it is tuned.
    pub yaw: Option<YawPlan>,
}

/// How the yaw loop of a flight is tuned: its windows, options, models and baseline.
#[derive(Clone, Debug)]
pub struct YawPlan {
    /// The yaw excitation windows (flying samples only).
    pub windows: Vec<Window>,
    /// The options (`inner`/`outer`: the yaw models of the manual mode).
    pub opts: TuneOptions,
    /// Manual yaw models or the choice on the yaw grid.
    pub selection: Selection,
    /// The log's yaw controller, when known.
    pub baseline: Option<crate::vrft::controller::YawGains>,
}

/// The channels a tune reads.
const TUNE_CHANNELS: [Channel; 6] = Channel::TUNED;

/// Reads the flight and builds the tuning options: the one place `TuneOptions` is made from
/// what a user asked for.
///
/// # Errors
/// A bad reference model, an unreadable file, no excitation, or streams too slow to tune.
pub fn prepare(file: &Path, a: &TuningRequest) -> anyhow::Result<Prepared> {
    let (_, _, needs) = reference_models(a)?;
    let loaded = load(file, &TUNE_CHANNELS, Some(needs), &a.read)?;
    prepare_loaded(file, loaded, a)
}

/// The two reference models of a request and the stream rates they need.
fn reference_models(
    a: &TuningRequest,
) -> anyhow::Result<(ReferenceSpec, ReferenceSpec, RateNeeds)> {
    let inner = reference_spec(&a.inner, a.inner_tf.as_deref(), "--inner")?;
    let outer = reference_spec(&a.outer, a.outer_tf.as_deref(), "--outer")?;
    let omega = |r: &ReferenceSpec, dflt: f64| match r {
        ReferenceSpec::SecondOrder { omega, .. } => *omega,
        ReferenceSpec::Tf { .. } => dflt,
    };
    let needs = RateNeeds {
        inner_omega: omega(&inner, 20.0),
        outer_omega: omega(&outer, 10.0),
    };
    Ok((inner, outer, needs))
}

/// Builds the tuning options for a flight already read (`file` names it in messages): what
/// [`prepare`] does after reading, and what the Python package does with signals in memory.
///
/// # Errors
/// A bad reference model, no excitation, or streams too slow to tune.
pub fn prepare_loaded(file: &Path, loaded: Loaded, a: &TuningRequest) -> anyhow::Result<Prepared> {
    let (inner, outer, _) = reference_models(a)?;
    let s = &loaded.signals;
    // windows: --window, else the logged excitation, else markers, else broadband spans
    // the broadband search only where the tuning reads it
    let sel = select_with(s, &loaded.markers, &a.windows, false)?;
    let windows: Option<Vec<Window>> = (!sel.windows.is_empty()).then(|| sel.windows.clone());
    if windows.is_none() {
        let grounded = sel
            .rejected
            .iter()
            .filter(|r| r.why.contains("METHOD §15"))
            .count();
        let flight = if grounded > 0 {
            format!(
                "; {grounded} span(s) were found where the vehicle was not flying and are refused (it flew {})",
                crate::window::flying_text(s)
            )
        } else {
            String::new()
        };
        anyhow::bail!(
            "cannot tune from `{}`: no excitation found: roll_exc and pitch_exc are zero throughout, the log marks no excitation, and no span of the moment commands carries broadband content{flight} (see `vrft windows {}`); log the injected excitation, or give the spans with --window [AXIS:]START:END",
            file.display(),
            file.display()
        );
    }
    if let Some(why) = crate::window::select::missing_axis(s, &sel) {
        anyhow::bail!("cannot tune from `{}`: {why}", file.display());
    }
    let mut warnings = loaded.warnings.clone();
    warnings.extend(sel.warnings.iter().cloned());
    let fixed_inner = held_inner(&loaded, &mut warnings)?;
    let controller = a.controller.unwrap_or(match loaded.autopilot {
        Autopilot::Ardupilot => ControllerClass::Ardupilot,
        _ => ControllerClass::Px4,
    });
    let instrument = a.instrument.unwrap_or_else(|| {
        warnings.extend(sel.instrument_warning.iter().cloned());
        match sel.instrument {
            InstrumentAdvice::Excitation => Instrument::Excitation,
            InstrumentAdvice::Setpoint => Instrument::Setpoint,
            InstrumentAdvice::Input => Instrument::Input,
        }
    });
    let opts = TuneOptions {
        mode: a.mode,
        inner,
        outer,
        instrument,
        lag: a.lag,
        discard: a.discard,
        weight: a.weight,
        initial: a.initial,
        controller,
        windows,
        fixed_inner,
        cross_terms: a.cross_terms,
    };
    let logged = log::logged_controller(loaded.autopilot, &loaded.params).and_then(|c| c.gains);
    let baseline = match &a.baseline {
        Some(path) => Some(crate::sim::read_gains(path)?),
        None => logged,
    }
    .map(|gains| Baseline {
        gains,
        class: controller,
    });
    let yaw = yaw_plan(file, &loaded, a, &opts)?;
    Ok(Prepared {
        loaded,
        opts,
        warnings,
        selection: a.selection.clone(),
        baseline,
        yaw,
    })
}

/// The yaw loop of a request, or None when it is not tuned (not asked for, or not excited
/// when `yaw` is left to the log).
///
/// # Errors
/// Yaw asked for (`--axes …,yaw`) and not excited in the log, or a bad yaw model.
fn yaw_plan(
    file: &Path,
    loaded: &Loaded,
    a: &TuningRequest,
    pair: &TuneOptions,
) -> anyhow::Result<Option<YawPlan>> {
    if a.yaw == Some(false) {
        return Ok(None);
    }
    let s = &loaded.signals;
    let mut rejected = Vec::new();
    let windows = if s.has_yaw() {
        crate::window::select::clip_to_flight(
            s,
            crate::window::excitation::find_yaw(s),
            "excitation",
            &mut rejected,
        )
    } else {
        Vec::new()
    };
    if windows.is_empty() {
        if a.yaw != Some(true) {
            return Ok(None);
        }
        let why = if !s.has_yaw() {
            "the log has no yaw channels (yaw, yaw_rate and yaw_cmd are needed; see `vrft inspect` and docs/formats.md)".to_string()
        } else if !rejected.is_empty() {
            format!(
                "yaw_exc is non-zero only where the vehicle was not flying (it flew {})",
                crate::window::flying_text(s)
            )
        } else {
            "yaw_exc is zero throughout: the yaw loop was not excited".to_string()
        };
        anyhow::bail!(
            "cannot tune yaw from `{}`: {why}; fly a yaw excitation (`vrft sim --axes roll,pitch,yaw` shows one), or leave yaw out of --axes",
            file.display()
        );
    }
    let manual = a.yaw_inner.is_some() || a.yaw_outer.is_some();
    let inner = reference_spec(
        a.yaw_inner.as_deref().unwrap_or(YAW_INNER),
        None,
        "--yaw-inner",
    )?;
    let outer = reference_spec(
        a.yaw_outer.as_deref().unwrap_or(YAW_OUTER),
        None,
        "--yaw-outer",
    )?;
    let opts = TuneOptions {
        mode: Mode::Siso,
        inner,
        outer,
        instrument: a.instrument.unwrap_or(Instrument::Excitation),
        windows: Some(windows.clone()),
        fixed_inner: None,
        ..pair.clone()
    };
    let baseline = match &a.baseline {
        Some(path) => crate::sim::read_gain_set(path)?.yaw,
        None => log::logged_yaw_controller(loaded.autopilot, &loaded.params),
    };
    Ok(Some(YawPlan {
        windows,
        opts,
        selection: if manual {
            Selection::Manual
        } else {
            Selection::Choose(crate::predict::yaw::yaw_grid())
        },
        baseline,
    }))
}

/// Streams too slow for the inner loop: refuse it, and hold the log's inner gains so that the
/// outer loop alone is tuned where the outer loop's signals suffice.
fn held_inner(
    loaded: &Loaded,
    warnings: &mut Vec<crate::Warning>,
) -> anyhow::Result<Option<[crate::vrft::controller::Mat2; 3]>> {
    let Some(why) = &loaded.inner_refusal else {
        return Ok(None);
    };
    let logged = log::logged_controller(loaded.autopilot, &loaded.params);
    match (&loaded.outer_refusal, logged.as_ref().and_then(|c| c.gains)) {
        (None, Some(g)) => {
            warnings.push(crate::Warning::InnerRefused { why: why.clone() });
            Ok(Some([g.inner_p, g.inner_i, g.inner_d]))
        }
        (None, None) => anyhow::bail!("{why}; the outer loop alone could be tuned, but the log has no inner-loop parameters to hold"),
        (Some(o), _) => anyhow::bail!("{why}; {o}"),
    }
}

/// A tuned flight: the fit and the document `vrft tune --format json` writes.
pub struct Tuned {
    /// The flight that was read.
    pub loaded: Loaded,
    /// The fit.
    pub result: TuneResult,
    /// The tune document (render it with [`crate::report::render_tune`]).
    pub report: TuneReport,
    /// The plant model, the prediction, the choice and the failed checks (METHOD §11-§13).
    pub judged: Judged,
}

/// Fits a prepared flight and assembles its tune document.
///
/// # Errors
/// The fit fails (the message names the file).
pub fn tune_prepared(file: &Path, p: Prepared) -> anyhow::Result<Tuned> {
    let mut judged = tune_judged(&p.loaded.signals, &p.opts, &p.selection, p.baseline)
        .with_context(|| format!("cannot tune from `{}`", file.display()))?;
    judged.yaw = tune_yaw_plan(file, &p.loaded.signals, p.yaw.as_ref())?;
    let mut result = judged.result.clone();
    result.yaw = judged.yaw.as_ref().and_then(|y| y.result.gains.to_gains());
    let mut report = TuneReport::new(&result, &p.warnings);
    report.log_controller = log::logged_controller(p.loaded.autopilot, &p.loaded.params)
        .map(|c| LogControllerReport::new(&c));
    report.judge(&Judgement::new(&judged, false));
    report.yaw = judged
        .yaw
        .as_ref()
        .map(|y| crate::report::yaw::YawReport::new(y, false));
    Ok(Tuned {
        loaded: p.loaded,
        result,
        report,
        judged,
    })
}

/// Tunes and judges the yaw loop of `plan` on `s` (None: yaw is not tuned).
///
/// # Errors
/// The yaw fit fails (the message names the file).
pub fn tune_yaw_plan(
    file: &Path,
    s: &Signals,
    plan: Option<&YawPlan>,
) -> anyhow::Result<Option<crate::predict::yaw::YawJudged>> {
    let Some(y) = plan else {
        return Ok(None);
    };
    crate::predict::yaw::tune_yaw(s, &y.opts, &y.windows, &y.selection, y.baseline)
        .map(Some)
        .with_context(|| format!("cannot tune yaw from `{}`", file.display()))
}

/// Reads, prepares and tunes one flight: [`prepare`] then [`tune_prepared`].
///
/// # Errors
/// As [`prepare`] and [`tune_prepared`].
pub fn tune_file(file: &Path, request: &TuningRequest) -> anyhow::Result<Tuned> {
    tune_prepared(file, prepare(file, request)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::Series;

    fn series(t: Vec<f64>) -> Series {
        let y = vec![0.0; t.len()];
        Series { t: t.into(), y }
    }

    #[test]
    fn channel_rates_take_each_channels_own_median_whether_or_not_stamps_are_shared() {
        // roll and pitch on one 250 Hz clock, the roll rate at 500 Hz, the pitch rate on a clock
        // of the same length as roll's but 100 Hz, the roll command with one sample
        let at = |hz: f64, n: usize| (0..n).map(|k| 1.0 + k as f64 / hz).collect::<Vec<f64>>();
        let mut raw = RawSignals::default();
        *raw.series_mut(Channel::Roll) = series(at(250.0, 1000));
        *raw.series_mut(Channel::Pitch) = series(at(250.0, 1000));
        *raw.series_mut(Channel::RollRate) = series(at(500.0, 1000));
        *raw.series_mut(Channel::PitchRate) = series(at(100.0, 1000));
        *raw.series_mut(Channel::RollCmd) = series(vec![1.0]);
        let rates = channel_rates(&raw, &Channel::TUNED);
        for (c, r) in &rates {
            let own = raw
                .get(*c)
                .and_then(|s| s.median_interval())
                .filter(|d| *d > 0.0)
                .map(|d| 1.0 / d);
            assert_eq!(r.map(f64::to_bits), own.map(f64::to_bits), "{c:?}");
        }
        let hz = |c: Channel| rates.iter().find(|(k, _)| *k == c).unwrap().1;
        assert!((hz(Channel::Roll).unwrap() - 250.0).abs() < 1e-6);
        assert!((hz(Channel::RollRate).unwrap() - 500.0).abs() < 1e-6);
        assert!((hz(Channel::PitchRate).unwrap() - 100.0).abs() < 1e-6);
        assert_eq!(hz(Channel::RollCmd), None);
        assert_eq!(hz(Channel::PitchCmd), None);
    }
}
