//! Autopilot parameter files from tuned gains: ArduPilot `.param` (Mission Planner,
//! MAVProxy) and PX4 QGroundControl `.params`. Pure: [`build`] turns the gains, the tune's
//! settings and the log's parameters into a [`ParamFile`] (the entries, each with the log's old
//! value, and the notes a user must read), [`render`] writes it as the ground station parses it,
//! and [`summary_lines`] gives the same notes for the terminal. Nothing here reads a file or
//! runs the simulator: the command layer flies the MIMO comparison and passes the figures in.
//!
//! Units: the canonical gains (METHOD §1, §3) are continuous-time, rate error in rad/s, angle
//! error in rad, output a normalised moment. ArduPilot's `ATC_RAT_*` and PX4's `MC_*RATE_*` use
//! exactly these units and apply the loop time themselves, so the values are the gains
//! unchanged, except PX4's overall gain K: PX4 runs `u = K (P e + I ∫e dt − D dy/dt) + FF r`, so
//! P, I, D are written divided by the K they are loaded with.

use std::collections::BTreeMap;
use std::fmt::Write;

use crate::vrft::cascade::TunedGains;
use crate::vrft::controller::Mat2;
use crate::vrft::{ControllerClass, Mode};
use crate::Warning;

/// The longest parameter name MAVLink carries (`PARAM_SET.param_id`, 16 characters).
pub(crate) const MAX_NAME_LEN: usize = 16;

/// The autopilot a file is written for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Firmware {
    /// ArduPilot `.param`: `NAME,VALUE` lines and full-line `#` comments.
    Ardupilot,
    /// PX4 QGroundControl `.params`: `1\t1\tNAME\tVALUE\t9` lines after QGC's header.
    Px4,
}

impl Firmware {
    /// `ArduPilot` or `PX4`.
    pub fn name(self) -> &'static str {
        match self {
            Firmware::Ardupilot => "ArduPilot",
            Firmware::Px4 => "PX4",
        }
    }
}

/// One doublet flight in the simulator, as the MIMO note shows it.
#[derive(Clone, Debug, PartialEq)]
pub struct FlownCost {
    /// What flew (`full MIMO`, `diagonal`).
    pub label: String,
    /// J_M per axis (roll, pitch), rad².
    pub j_m: [f64; 2],
    /// Coupling (roll → pitch: pitch RMS during the roll doublet; pitch → roll), rad.
    pub coupling: [f64; 2],
}

/// What dropping the cross-axis terms costs, flown in the simulator.
#[derive(Clone, Debug, PartialEq)]
pub enum MimoCost {
    /// Both controllers flew the doublets on `vehicle`.
    Flown {
        /// Which vehicle (`the default vehicle` or a file name).
        vehicle: String,
        /// The full 2x2 gains.
        full: FlownCost,
        /// Their diagonal, as the file sets it.
        diagonal: FlownCost,
    },
    /// The comparison could not be flown, and why.
    NotFlown(String),
}

/// Everything [`build`] needs.
#[derive(Clone, Debug)]
pub struct ParamInput<'a> {
    /// The target autopilot.
    pub firmware: Firmware,
    /// The tuned gains.
    pub gains: &'a TunedGains,
    /// MIMO or SISO tune.
    pub mode: Mode,
    /// The inner PID form the gains were tuned for.
    pub controller: ControllerClass,
    /// The log's parameters (empty for a CSV).
    pub log_params: &'a BTreeMap<String, f64>,
    /// Why the outer loop is undefined, when it is (METHOD §7).
    pub outer_undefined: Option<&'a str>,
    /// Where the gains came from (the log's file name), for the header.
    pub source: &'a str,
    /// The MIMO comparison (None for SISO).
    pub mimo_cost: Option<&'a MimoCost>,
    /// The yaw loop's gains, when yaw was tuned (its outer P None when undefined).
    pub yaw: Option<&'a crate::vrft::yaw::YawTuned>,
}

/// One parameter of the file.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamEntry {
    /// The autopilot's name (at most [`MAX_NAME_LEN`] characters).
    pub name: &'static str,
    /// The value written.
    pub value: f64,
    /// The log's value, when the log had the parameter.
    pub old: Option<f64>,
}

/// A parameter file ready to render.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamFile {
    /// The target autopilot.
    pub firmware: Firmware,
    /// The parameters, sorted by name (as the ground stations write them).
    pub entries: Vec<ParamEntry>,
    /// What the file is and its units (comment lines, file only).
    pub header: Vec<String>,
    /// What the user must know (outer loop omitted, derivative form, dropped cross terms, K):
    /// comments in the file and lines on the terminal.
    pub notes: Vec<String>,
    /// Notes that are warnings (a mismatch the user should fix), printed as `warning:`.
    pub warnings: Vec<Warning>,
    /// True when the log had none of the parameters written.
    pub log_had_none: bool,
}

/// Why a parameter file cannot be written.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ParamError {
    /// A gain is NaN or infinite.
    #[error("{name} would be {value}: the tune gave a non-finite gain, so no parameter file is written; see the fit diagnostics and warnings")]
    NotFinite {
        /// Parameter name.
        name: &'static str,
        /// The value.
        value: f64,
    },
}

/// Formats a value so that it parses back to the same f64 (Rust's shortest round-trip form,
/// never in exponent notation, which every ground station reads).
pub(crate) fn format_value(v: f64) -> String {
    let s = format!("{v}");
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

/// Formats a value read from a log: autopilots store parameters as float32, so a value that is
/// exactly a float32 is shown as the float32's shortest form (`0.15`, not `0.15000000596046448`).
pub(crate) fn format_logged(v: f64) -> String {
    let f = v as f32;
    if f64::from(f) == v && f.is_finite() {
        let s = format!("{f}");
        if s == "-0" {
            "0".into()
        } else {
            s
        }
    } else {
        format_value(v)
    }
}

/// The cross-axis terms of a matrix relative to the diagonal of their row:
/// `(K[roll<-pitch], |K[roll<-pitch] / K[roll<-roll]|, K[pitch<-roll], |K[pitch<-roll] / K[pitch<-pitch]|)`.
fn off_diagonal(m: &Mat2) -> (f64, f64, f64, f64) {
    let rel = |x: f64, d: f64| {
        if d != 0.0 {
            (x / d).abs()
        } else {
            f64::INFINITY
        }
    };
    (
        m[(0, 1)],
        rel(m[(0, 1)], m[(0, 0)]),
        m[(1, 0)],
        rel(m[(1, 0)], m[(1, 1)]),
    )
}

fn pct(r: f64) -> String {
    if r.is_finite() {
        format!("{:.1}%", 100.0 * r)
    } else {
        "the diagonal is 0".into()
    }
}

/// The log's K for a PX4 rate axis, or 1 with the reason when it cannot be used.
fn px4_k(log: &BTreeMap<String, f64>, name: &str, notes: &mut Vec<String>) -> f64 {
    match log.get(name) {
        Some(&k) if k.is_finite() && k > 0.0 => k,
        Some(&k) => {
            notes.push(format!(
                "the log's {name} = {k} is not a usable gain (it must be > 0); {name} = 1 is written and P, I, D carry the whole gain"
            ));
            1.0
        }
        None => 1.0,
    }
}

/// The yaw rows, when yaw was tuned: ArduPilot `ATC_RAT_YAW_P/I/D` and `ATC_ANG_YAW_P`; PX4
/// `MC_YAWRATE_P/I/D/K` (divided by the log's `MC_YAWRATE_K`, as for roll and pitch) and
/// `MC_YAW_P`.
fn yaw_values(input: &ParamInput, notes: &mut Vec<String>) -> Vec<(&'static str, f64)> {
    let Some(y) = input.yaw else {
        return Vec::new();
    };
    let angle = match input.firmware {
        Firmware::Ardupilot => "ATC_ANG_YAW_P",
        Firmware::Px4 => "MC_YAW_P",
    };
    if y.outer_p.is_none() {
        notes.push(format!("{angle} is not in the file: the yaw outer loop is undefined (see the tune's warnings), so the log's value stays"));
    }
    let outer = y.outer_p.map(|k| (angle, k));
    match input.firmware {
        Firmware::Ardupilot => [
            ("ATC_RAT_YAW_P", y.inner_p),
            ("ATC_RAT_YAW_I", y.inner_i),
            ("ATC_RAT_YAW_D", y.inner_d),
        ]
        .into_iter()
        .chain(outer)
        .collect(),
        Firmware::Px4 => {
            let log = input.log_params;
            let k = px4_k(log, "MC_YAWRATE_K", notes);
            if k != 1.0 {
                notes.push(format!(
                    "MC_YAWRATE_K = {} kept from the log: PX4 multiplies P, I and D by it, so they are written divided by it",
                    format_value(k)
                ));
            }
            let mut v = vec![
                ("MC_YAWRATE_P", y.inner_p / k),
                ("MC_YAWRATE_I", y.inner_i / k),
                ("MC_YAWRATE_D", y.inner_d / k),
            ];
            if log.contains_key("MC_YAWRATE_P") && !log.contains_key("MC_YAWRATE_K") {
                notes.push("MC_YAWRATE_K is not written: the log has MC_YAWRATE_P but no MC_YAWRATE_K, so its firmware predates K (the gain is then P, I, D alone)".into());
            } else {
                v.push(("MC_YAWRATE_K", k));
            }
            v.extend(outer);
            v
        }
    }
}

/// Builds the parameter file: the diagonal of the tuned gains under the autopilot's names, the
/// log's old values, and the notes (outer loop omitted, derivative form, dropped cross terms, K).
///
/// # Errors
/// [`ParamError::NotFinite`] when a value to write is NaN or infinite.
pub fn build(input: &ParamInput) -> Result<ParamFile, ParamError> {
    let g = input.gains;
    let mut notes = Vec::new();
    let mut warnings = Vec::new();
    let mut raw = match input.firmware {
        Firmware::Ardupilot => ardupilot_values(input, &mut warnings),
        Firmware::Px4 => px4_values(input, &mut notes, &mut warnings),
    };
    raw.extend(yaw_values(input, &mut notes));
    if g.outer_p.is_none() {
        let names = match input.firmware {
            Firmware::Ardupilot => "ATC_ANG_RLL_P and ATC_ANG_PIT_P are",
            Firmware::Px4 => "MC_ROLL_P and MC_PITCH_P are",
        };
        let why = input
            .outer_undefined
            .unwrap_or("the outer loop could not be tuned");
        warnings.push(Warning::OuterGainsOmitted {
            names,
            why: why.to_string(),
        });
    }
    if input.mode == Mode::Mimo {
        notes.push(mimo_note(input));
    }
    let entries = entries(raw, input.log_params)?;
    let log_had_none = entries.iter().all(|e| e.old.is_none());
    Ok(ParamFile {
        firmware: input.firmware,
        entries,
        header: header(input),
        notes,
        warnings,
        log_had_none,
    })
}

/// The diagonal of a gain matrix, axis `i` (0 roll, 1 pitch).
fn diag(m: &Mat2, i: usize) -> f64 {
    m[(i, i)]
}

/// ArduPilot's names and values: `ATC_RAT_*_P/I/D` and, when the outer loop is tuned,
/// `ATC_ANG_*_P`; a warning when the gains were tuned for PX4's derivative form.
fn ardupilot_values(input: &ParamInput, warnings: &mut Vec<Warning>) -> Vec<(&'static str, f64)> {
    let g = input.gains;
    let mut raw = Vec::new();
    let axes = [
        [
            "ATC_RAT_RLL_P",
            "ATC_RAT_RLL_I",
            "ATC_RAT_RLL_D",
            "ATC_ANG_RLL_P",
        ],
        [
            "ATC_RAT_PIT_P",
            "ATC_RAT_PIT_I",
            "ATC_RAT_PIT_D",
            "ATC_ANG_PIT_P",
        ],
    ];
    for (i, [p, ii, dd, ang]) in axes.into_iter().enumerate() {
        raw.push((p, diag(&g.inner_p, i)));
        raw.push((ii, diag(&g.inner_i, i)));
        raw.push((dd, diag(&g.inner_d, i)));
        if let Some(o) = &g.outer_p {
            raw.push((ang, diag(o, i)));
        }
    }
    if input.controller == ControllerClass::Px4 {
        warnings.push(Warning::DerivativeForm {
            firmware: "ArduPilot",
        });
    }
    raw
}

/// PX4's names and values: `MC_*RATE_P/I/D` divided by the log's `MC_*RATE_K` (written too,
/// unless the log's firmware predates it) and, when the outer loop is tuned, `MC_*_P`; a
/// warning when the gains were tuned for ArduPilot's derivative form.
fn px4_values(
    input: &ParamInput,
    notes: &mut Vec<String>,
    warnings: &mut Vec<Warning>,
) -> Vec<(&'static str, f64)> {
    let (g, log) = (input.gains, input.log_params);
    let mut raw = Vec::new();
    let axes = [
        [
            "MC_ROLLRATE_P",
            "MC_ROLLRATE_I",
            "MC_ROLLRATE_D",
            "MC_ROLLRATE_K",
            "MC_ROLL_P",
        ],
        [
            "MC_PITCHRATE_P",
            "MC_PITCHRATE_I",
            "MC_PITCHRATE_D",
            "MC_PITCHRATE_K",
            "MC_PITCH_P",
        ],
    ];
    for (i, names) in axes.into_iter().enumerate() {
        let k = px4_k(log, names[3], notes);
        if k != 1.0 {
            notes.push(format!(
                "{} = {} kept from the log: PX4 multiplies P, I and D by it, so they are written divided by it",
                names[3],
                format_value(k)
            ));
        }
        raw.push((names[0], diag(&g.inner_p, i) / k));
        raw.push((names[1], diag(&g.inner_i, i) / k));
        raw.push((names[2], diag(&g.inner_d, i) / k));
        if log.contains_key(names[0]) && !log.contains_key(names[3]) {
            // the log's firmware has the PID but not K (PX4 before 1.12): a K line would
            // only make QGC report an unknown parameter
            notes.push(format!(
                "{} is not written: the log has {} but no {}, so its firmware predates K (the gain is then P, I, D alone)",
                names[3], names[0], names[3]
            ));
        } else {
            raw.push((names[3], k));
        }
        if let Some(o) = &g.outer_p {
            raw.push((names[4], diag(o, i)));
        }
    }
    if input.controller == ControllerClass::Ardupilot {
        warnings.push(Warning::DerivativeForm { firmware: "PX4" });
    }
    raw
}

/// The MIMO note: the cross terms the file drops, relative to the diagonal, and what dropping
/// them costs in the simulator when that was flown.
fn mimo_note(input: &ParamInput) -> String {
    let g = input.gains;
    let mut lines = vec![format!(
        "MIMO tune: stock {} has no cross-axis gains, so the file sets the diagonal and drops the cross terms:",
        input.firmware.name()
    )];
    let mats: [(&str, Option<&Mat2>); 4] = [
        ("K_P^O", g.outer_p.as_ref()),
        ("K_P^I", Some(&g.inner_p)),
        ("K_I^I", Some(&g.inner_i)),
        ("K_D^I", Some(&g.inner_d)),
    ];
    for (label, m) in mats {
        if let Some(m) = m {
            let (rp, rpr, pr, prr) = off_diagonal(m);
            lines.push(format!(
                "  {label}: roll<-pitch {} ({} of roll<-roll), pitch<-roll {} ({} of pitch<-pitch)",
                format_value(rp),
                pct(rpr),
                format_value(pr),
                pct(prr)
            ));
        }
    }
    match input.mimo_cost {
        Some(MimoCost::Flown {
            vehicle,
            full,
            diagonal,
        }) => flown_cost_lines(&mut lines, vehicle, full, diagonal),
        Some(MimoCost::NotFlown(why)) => {
            lines.push(format!("  the cost of dropping them was not flown: {why}"))
        }
        None => {}
    }
    lines.join("\n")
}

/// The simulated doublets of the full and the diagonal gains, side by side.
fn flown_cost_lines(
    lines: &mut Vec<String>,
    vehicle: &str,
    full: &FlownCost,
    diagonal: &FlownCost,
) {
    lines.push(format!(
        "  simulated doublets on {vehicle} (J_M in rad^2, coupling = RMS of the other axis's angle, rad):"
    ));
    lines.push(format!(
        "  {:<10} {:>11} {:>11} {:>13} {:>13}",
        "", "J_M roll", "J_M pitch", "roll->pitch", "pitch->roll"
    ));
    for c in [full, diagonal] {
        lines.push(format!(
            "  {:<10} {:>11.3e} {:>11.3e} {:>13.3e} {:>13.3e}",
            c.label, c.j_m[0], c.j_m[1], c.coupling[0], c.coupling[1]
        ));
    }
    let ratio = |a: f64, b: f64| {
        if a > 0.0 && b.is_finite() {
            format!("{:.2}x", b / a)
        } else {
            "-".into()
        }
    };
    lines.push(format!(
        "  dropping the cross terms multiplies the coupling by {} (roll->pitch) and {} (pitch->roll)",
        ratio(full.coupling[0], diagonal.coupling[0]),
        ratio(full.coupling[1], diagonal.coupling[1])
    ));
}

/// The entries sorted by name, each with the log's old value.
///
/// # Errors
/// [`ParamError::NotFinite`] when a value is NaN or infinite.
fn entries(
    mut raw: Vec<(&'static str, f64)>,
    log: &BTreeMap<String, f64>,
) -> Result<Vec<ParamEntry>, ParamError> {
    raw.sort_by(|a, b| a.0.cmp(b.0));
    let mut entries = Vec::with_capacity(raw.len());
    for (name, value) in raw {
        assert!(
            name.len() <= MAX_NAME_LEN,
            "parameter name {name} is longer than MAVLink's {MAX_NAME_LEN} characters"
        );
        if !value.is_finite() {
            return Err(ParamError::NotFinite { name, value });
        }
        entries.push(ParamEntry {
            name,
            value,
            old: log.get(name).copied(),
        });
    }
    Ok(entries)
}

/// The file's header comments: what wrote it, from what, how to load it and the units.
fn header(input: &ParamInput) -> Vec<String> {
    let form = match input.controller {
        ControllerClass::Px4 => "PX4 form (derivative on the measured rate)",
        ControllerClass::Ardupilot => "ArduPilot form (derivative on the rate error)",
    };
    let mode = match input.mode {
        Mode::Mimo => "MIMO",
        Mode::Siso => "SISO",
    };
    let mut header = vec![
        format!(
            "{} attitude controller parameters written by vrft {}",
            input.firmware.name(),
            env!("CARGO_PKG_VERSION")
        ),
        format!(
            "from `{}`: {mode} cascade VRFT, inner PID in the {form}",
            input.source
        ),
    ];
    match input.firmware {
        Firmware::Ardupilot => header.extend([
            "load: Mission Planner > Config > Full Parameter List > Load from file, then Write Params;".to_string(),
            "      MAVProxy `param load FILE`".to_string(),
            "units: ATC_RAT_*_P moment per rad/s, _I moment per rad, _D moment per rad/s^2".to_string(),
            "       (moment normalised: 1 = the full moment the mixer gives; errors in rad/s),".to_string(),
            "       ATC_ANG_*_P (rad/s) per rad; continuous-time: ArduPilot applies its loop time".to_string(),
            kept_line(input.yaw.is_some(), "filters, FF, IMAX", " and the rest"),
        ]),
        Firmware::Px4 => header.extend([
            "load: QGroundControl > Vehicle Setup > Parameters > Tools > Load from file".to_string(),
            "units: MC_*RATE_P moment per rad/s, _I moment per rad, _D moment per rad/s^2 (moment".to_string(),
            "       normalised: 1 = the full torque set-point), each multiplied by MC_*RATE_K on board:".to_string(),
            "       u = K (P e + I int(e) - D d(rate)/dt) + FF rate_sp; MC_ROLL_P/MC_PITCH_P (rad/s) per rad".to_string(),
            kept_line(input.yaw.is_some(), "FF, integrator limits, filters", ""),
        ]),
    }
    header
}

/// The header line that says what the file leaves alone: `kept` then `tail`, with yaw among them
/// unless `yaw_set`.
fn kept_line(yaw_set: bool, kept: &str, tail: &str) -> String {
    let (set, yaw) = if yaw_set {
        (" (yaw included)", "")
    } else {
        ("", ", yaw")
    };
    format!("only these parameters are set{set}: {kept}{yaw}{tail} keep their values")
}

/// The change against the log, one line per parameter: `NAME  old -> new (ratio)`.
fn change_lines(f: &ParamFile) -> Vec<String> {
    if f.log_had_none {
        return vec![
            "the log has none of these parameters (a CSV, or parameters not logged): no comparison"
                .into(),
        ];
    }
    let mut v = vec!["change against the log's parameters (old -> new, ratio):".to_string()];
    for e in &f.entries {
        let new = format_value(e.value);
        v.push(match e.old {
            Some(o) if o != 0.0 => format!(
                "  {:<16} {} -> {} ({:.3}x)",
                e.name,
                format_logged(o),
                new,
                e.value / o
            ),
            Some(o) => format!("  {:<16} {} -> {} (was 0)", e.name, format_logged(o), new),
            None => format!("  {:<16} not in the log -> {}", e.name, new),
        });
    }
    v
}

/// What the terminal shows after writing a file: the change against the log and the notes
/// (warnings are separate, in [`ParamFile::warnings`]).
pub fn summary_lines(f: &ParamFile) -> Vec<String> {
    let mut v = change_lines(f);
    for n in &f.notes {
        v.extend(n.lines().map(str::to_string));
    }
    v
}

/// Renders the file as the ground station reads it: ArduPilot `NAME,VALUE` lines, PX4 QGC's
/// header then `1\t1\tNAME\tVALUE\t9` lines; every other line is a full-line `#` comment.
pub fn render(f: &ParamFile) -> String {
    let mut comments: Vec<String> = f.header.clone();
    comments.push(String::new());
    comments.extend(change_lines(f));
    for w in &f.warnings {
        comments.push(String::new());
        comments.push(format!("WARNING: {w}"));
    }
    for e in f.entries.iter().filter(|e| e.value < 0.0) {
        comments.push(String::new());
        comments.push(format!(
            "WARNING: {} is negative: the autopilot's range for it starts at 0, so a ground station may refuse or clamp it; see the tune's warnings (a reference model faster than the vehicle allows)",
            e.name
        ));
    }
    for n in &f.notes {
        comments.push(String::new());
        comments.extend(n.lines().map(str::to_string));
    }
    let mut s = String::new();
    let comment = |s: &mut String, line: &str| {
        // one `#` line per line of text, in UTF-8 as every file vrft writes (`≥`, `±`, `ω`
        // are kept: the loaders skip `#` lines)
        let clean: String = line
            .chars()
            .map(|c| match c {
                '\n' | '\r' => ' ',
                c => c,
            })
            .collect();
        if clean.is_empty() {
            s.push_str("#\n");
        } else {
            let _ = writeln!(s, "# {clean}");
        }
    };
    match f.firmware {
        Firmware::Ardupilot => {
            for c in &comments {
                comment(&mut s, c);
            }
            for e in &f.entries {
                let _ = writeln!(s, "{},{}", e.name, format_value(e.value));
            }
        }
        Firmware::Px4 => {
            for c in [
                "Onboard parameters for Vehicle 1",
                "",
                "Stack: PX4 Pro",
                "Vehicle: Multi-Rotor",
                "Version: (not known: written by vrft, not read from a vehicle)",
                "Git Revision: ",
                "",
            ] {
                comment(&mut s, c);
            }
            for c in &comments {
                comment(&mut s, c);
            }
            comment(&mut s, "");
            comment(&mut s, "Vehicle-Id Component-Id Name Value Type");
            for e in &f.entries {
                // type 9 = MAV_PARAM_TYPE_REAL32: every one of these is a float parameter
                let _ = writeln!(s, "1\t1\t{}\t{}\t9", e.name, format_value(e.value));
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vrft::Gains;

    fn tuned(g: &Gains, outer: bool) -> TunedGains {
        TunedGains {
            outer_p: outer.then_some(g.outer_p),
            inner_p: g.inner_p,
            inner_i: g.inner_i,
            inner_d: g.inner_d,
        }
    }

    fn input<'a>(
        fw: Firmware,
        g: &'a TunedGains,
        log: &'a BTreeMap<String, f64>,
        mode: Mode,
    ) -> ParamInput<'a> {
        ParamInput {
            firmware: fw,
            gains: g,
            mode,
            controller: match fw {
                Firmware::Ardupilot => ControllerClass::Ardupilot,
                Firmware::Px4 => ControllerClass::Px4,
            },
            log_params: log,
            outer_undefined: None,
            source: "f.bin",
            mimo_cost: None,
            yaw: None,
        }
    }

    /// Parses the data lines the way MAVProxy does (comma → space, split on whitespace).
    fn ardupilot_lines(text: &str) -> Vec<(String, f64)> {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let t: Vec<&str> = l
                    .split([',', ' ', '\t'])
                    .filter(|t| !t.is_empty())
                    .collect();
                assert_eq!(t.len(), 2, "{l}");
                (t[0].to_string(), t[1].parse().unwrap())
            })
            .collect()
    }

    #[test]
    fn ardupilot_file_has_the_eight_gains_and_only_comment_lines_besides() {
        let mut g = Gains::baseline();
        g.inner_p[(1, 1)] = 0.1234567890123;
        let t = tuned(&g, true);
        let mut log = BTreeMap::new();
        log.insert("ATC_RAT_RLL_P".to_string(), 0.1);
        let f = build(&input(Firmware::Ardupilot, &t, &log, Mode::Siso)).unwrap();
        let text = render(&f);
        let lines = ardupilot_lines(&text);
        assert_eq!(lines.len(), 8);
        let get = |n: &str| lines.iter().find(|(k, _)| k == n).map(|(_, v)| *v);
        assert_eq!(get("ATC_RAT_PIT_P"), Some(0.1234567890123));
        assert_eq!(get("ATC_RAT_RLL_D"), Some(0.003));
        assert_eq!(get("ATC_ANG_PIT_P"), Some(6.5));
        assert!(
            text.contains("#   ATC_RAT_RLL_P    0.1 -> 0.15 (1.500x)"),
            "{text}"
        );
        assert!(text.contains("ATC_RAT_PIT_P    not in the log -> 0.1234567890123"));
        assert!(text.is_ascii());
        assert!(f.warnings.is_empty());
    }

    #[test]
    fn undefined_outer_loop_is_omitted_and_said() {
        let t = tuned(&Gains::baseline(), false);
        let log = BTreeMap::new();
        let mut i = input(Firmware::Px4, &t, &log, Mode::Siso);
        i.outer_undefined = Some("the inner controller's inverse is unstable");
        let f = build(&i).unwrap();
        assert!(f.entries.iter().all(|e| !e.name.starts_with("MC_ROLL_P")));
        assert_eq!(f.entries.len(), 8);
        assert!(f.warnings[0]
            .to_string()
            .contains("MC_ROLL_P and MC_PITCH_P are not in the file"));
        assert!(render(&f).contains("# WARNING: MC_ROLL_P and MC_PITCH_P"));
        assert!(f.log_had_none);
    }

    #[test]
    fn comments_are_utf8_with_the_signs_kept() {
        let t = tuned(&Gains::baseline(), false);
        let log = BTreeMap::new();
        for fw in [Firmware::Px4, Firmware::Ardupilot] {
            let mut f = build(&input(fw, &t, &log, Mode::Siso)).unwrap();
            f.warnings.push(crate::Warning::FlyLonger {
                advice: "K_P^I[roll] ± 12 %: fly ≥ 30 s more\nat ω = 20 rad/s".into(),
            });
            let text = render(&f);
            assert!(
                text.contains("# WARNING: K_P^I[roll] ± 12 %: fly ≥ 30 s more at ω = 20 rad/s"),
                "{text}"
            );
            assert!(!text.contains('?'), "{text}");
        }
    }

    #[test]
    fn px4_keeps_the_logs_k_and_divides_by_it() {
        let t = tuned(&Gains::baseline(), true);
        let mut log = BTreeMap::new();
        log.insert("MC_ROLLRATE_K".to_string(), 2.0);
        log.insert("MC_PITCHRATE_K".to_string(), -1.0);
        let f = build(&input(Firmware::Px4, &t, &log, Mode::Siso)).unwrap();
        let text = render(&f);
        assert!(text.starts_with("# Onboard parameters for Vehicle 1\n#\n# Stack: PX4 Pro\n"));
        assert!(text.contains("\n# Vehicle-Id Component-Id Name Value Type\n1\t1\t"));
        assert!(text.contains("1\t1\tMC_ROLLRATE_P\t0.075\t9\n"));
        assert!(text.contains("1\t1\tMC_ROLLRATE_K\t2\t9\n"));
        assert!(text.contains("1\t1\tMC_PITCHRATE_P\t0.15\t9\n"));
        assert!(text.contains("1\t1\tMC_PITCHRATE_K\t1\t9\n"));
        assert!(f
            .notes
            .iter()
            .any(|n| n.contains("MC_PITCHRATE_K = -1 is not a usable gain")));
        // a log with the PID but no K: a firmware before K, no K line
        log.remove("MC_PITCHRATE_K");
        log.insert("MC_PITCHRATE_P".to_string(), 0.2);
        let f = build(&input(Firmware::Px4, &t, &log, Mode::Siso)).unwrap();
        assert!(f.entries.iter().all(|e| e.name != "MC_PITCHRATE_K"));
        assert!(f
            .notes
            .iter()
            .any(|n| n.contains("MC_PITCHRATE_K is not written")));
        assert!(render(&f).contains("1\t1\tMC_PITCHRATE_P\t0.15\t9\n"));
        for l in text.lines().filter(|l| !l.starts_with('#')) {
            assert_eq!(l.split('\t').count(), 5, "{l}");
        }
    }

    #[test]
    fn mimo_notes_give_the_cross_terms_and_the_flown_cost() {
        let mut g = Gains::baseline();
        g.inner_p[(0, 1)] = 0.015; // 10 % of roll<-roll
        let t = tuned(&g, true);
        let log = BTreeMap::new();
        let cost = MimoCost::Flown {
            vehicle: "the default vehicle".into(),
            full: FlownCost {
                label: "full MIMO".into(),
                j_m: [1e-4, 2e-4],
                coupling: [1e-3, 2e-3],
            },
            diagonal: FlownCost {
                label: "diagonal".into(),
                j_m: [1.1e-4, 2.1e-4],
                coupling: [8e-3, 1e-2],
            },
        };
        let mut i = input(Firmware::Ardupilot, &t, &log, Mode::Mimo);
        i.mimo_cost = Some(&cost);
        i.controller = ControllerClass::Px4;
        let f = build(&i).unwrap();
        let n = f.notes.join("\n");
        assert!(
            n.contains("K_P^I: roll<-pitch 0.015 (10.0% of roll<-roll)"),
            "{n}"
        );
        assert!(
            n.contains("8.00x (roll->pitch) and 5.00x (pitch->roll)"),
            "{n}"
        );
        assert!(f
            .warnings
            .iter()
            .map(ToString::to_string)
            .any(|w| w.contains("ArduPilot differentiates the rate error")));
        // the diagonal only
        let lines = ardupilot_lines(&render(&f));
        assert_eq!(
            lines.iter().find(|(k, _)| k == "ATC_RAT_RLL_P").unwrap().1,
            0.15
        );
    }

    #[test]
    fn non_finite_gains_are_refused_and_values_round_trip() {
        let mut g = Gains::baseline();
        g.inner_d[(0, 0)] = f64::NAN;
        let t = tuned(&g, true);
        let log = BTreeMap::new();
        let e = build(&input(Firmware::Ardupilot, &t, &log, Mode::Siso)).unwrap_err();
        assert!(matches!(
            e,
            ParamError::NotFinite {
                name: "ATC_RAT_RLL_D",
                ..
            }
        ));
        for v in [0.1, 1.0 / 3.0, 1e-12, 123456.789, -2.5e-7, 6.5] {
            let s = format_value(v);
            assert!(!s.contains('e'), "{s}");
            assert_eq!(s.parse::<f64>().unwrap(), v);
        }
        assert_eq!(format_value(-0.0), "0");
        assert_eq!(format_logged(f64::from(0.15f32)), "0.15");
        assert_eq!(format_logged(0.15), "0.15");
        assert_eq!(format_logged(0.1234567890123), "0.1234567890123");
    }
    #[test]
    fn yaw_rows_in_both_files_with_px4_k_divided_out() {
        let y = crate::vrft::yaw::YawTuned {
            outer_p: Some(2.8),
            inner_p: 0.6,
            inner_i: 0.2,
            inner_d: 0.01,
        };
        let g = Gains::baseline();
        let t = tuned(&g, true);
        let mut log = BTreeMap::new();
        log.insert("MC_YAWRATE_K".to_string(), 2.0);
        log.insert("MC_YAWRATE_P".to_string(), 0.2);
        let mut px4 = input(Firmware::Px4, &t, &log, Mode::Siso);
        px4.yaw = Some(&y);
        let f = build(&px4).unwrap();
        let get = |n: &str| {
            f.entries
                .iter()
                .find(|e| e.name == n)
                .map(|e| (e.value, e.old))
        };
        assert_eq!(get("MC_YAWRATE_P"), Some((0.3, Some(0.2))));
        assert_eq!(get("MC_YAWRATE_I"), Some((0.1, None)));
        assert_eq!(get("MC_YAWRATE_D"), Some((0.005, None)));
        assert_eq!(get("MC_YAWRATE_K"), Some((2.0, Some(2.0))));
        assert_eq!(get("MC_YAW_P"), Some((2.8, None)));
        assert!(render(&f).contains("1\t1\tMC_YAW_P\t2.8\t9\n"));
        let empty = BTreeMap::new();
        let mut ap = input(Firmware::Ardupilot, &t, &empty, Mode::Siso);
        ap.yaw = Some(&y);
        let text = render(&build(&ap).unwrap());
        let lines = ardupilot_lines(&text);
        for (n, v) in [
            ("ATC_RAT_YAW_P", 0.6),
            ("ATC_RAT_YAW_I", 0.2),
            ("ATC_RAT_YAW_D", 0.01),
            ("ATC_ANG_YAW_P", 2.8),
        ] {
            assert!(lines.contains(&(n.to_string(), v)), "{n} in\n{text}");
        }
        // without yaw, no yaw row
        let plain = render(&build(&input(Firmware::Ardupilot, &t, &empty, Mode::Siso)).unwrap());
        assert!(!plain.contains("YAW"), "{plain}");
    }
}
