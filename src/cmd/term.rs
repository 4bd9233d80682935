//! The terminal: what goes to stderr and how it looks. Results go to stdout (the
//! commands write them); warnings, notes and the read-progress line go to stderr here.
//!
//! - Colour (`warning:` yellow, `error:` red) only when stderr is a terminal and `NO_COLOR` is
//!   unset or empty ([`use_colour`], <https://no-color.org>).
//! - The progress line only when stderr is a terminal and not `--quiet`: a `\r` line with the MB
//!   read, the total and the percentage, drawn by a thread from
//!   [`vrft::log::progress::Progress`] and erased when the read ends. Nothing at all otherwise,
//!   so pipes and tests see none of it.
//! - `--quiet` silences warnings, notes and progress, never errors.
//! - Warnings go through [`warn_all`] / [`warn_scoped`], one helper for every subcommand: each
//!   printed once (the same warning from SISO and MIMO is one line), one implied by another
//!   left out ([`vrft::Warning::implied_by`]), several of one kind grouped into one line with
//!   the count and the first ([`vrft::Warning::group_noun`]), and the informational ones
//!   ([`vrft::Warning::informational`]: parameter changes that are not controller gains,
//!   messages the firmware logged, flight modes) left out with a one-line count. `--verbose`
//!   lists every one, still de-duplicated. JSON documents keep every warning.
//!
//! [`init`] is called once by `main` after parsing; before it (and in unit tests) the settings
//! are "not a terminal, not quiet".

use std::ffi::OsStr;
use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vrft::log::progress::Progress;
use vrft::Warning;

/// How stderr behaves for this run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Settings {
    /// `--quiet`: no warnings, notes or progress.
    pub quiet: bool,
    /// `--verbose`: every warning, informational ones too, none grouped.
    pub verbose: bool,
    /// Colour the `warning:` and `error:` prefixes.
    pub colour: bool,
    /// Draw the progress line.
    pub progress: bool,
}

static SETTINGS: OnceLock<Settings> = OnceLock::new();

/// Whether to colour stderr: only on a terminal, and only while `NO_COLOR` is unset or empty.
pub fn use_colour(is_tty: bool, no_color: Option<&OsStr>) -> bool {
    is_tty && no_color.is_none_or(|v| v.is_empty())
}

/// Decides the settings from `--quiet`, whether stderr is a terminal and `NO_COLOR`.
pub fn settings(quiet: bool, is_tty: bool, no_color: Option<&OsStr>) -> Settings {
    Settings {
        quiet,
        verbose: false,
        colour: use_colour(is_tty, no_color),
        progress: is_tty && !quiet,
    }
}

/// Fixes the settings of this run from the real stderr and environment (first call wins).
pub fn init(quiet: bool, verbose: bool) {
    let no_color = std::env::var_os("NO_COLOR");
    let s = settings(quiet, std::io::stderr().is_terminal(), no_color.as_deref());
    let _ = SETTINGS.set(Settings { verbose, ..s });
}

/// The settings of this run.
pub fn current() -> Settings {
    SETTINGS.get().copied().unwrap_or(Settings {
        quiet: false,
        verbose: false,
        colour: false,
        progress: false,
    })
}

const YELLOW: &str = "\x1b[33m";
const RED: &str = "\x1b[31m";
const BOLD: &str = "\x1b[1m";
const RESET: &str = "\x1b[0m";

/// `prefix:` coloured (bold + colour) or plain.
fn label(prefix: &str, colour: &str, on: bool) -> String {
    if on {
        format!("{BOLD}{colour}{prefix}:{RESET}")
    } else {
        format!("{prefix}:")
    }
}

/// The text of a warning line as it is printed.
pub fn warning_line(msg: &str, colour: bool) -> String {
    format!("{} {msg}", label("warning", YELLOW, colour))
}

/// The text of an error line as it is printed.
pub fn error_line(msg: &str, colour: bool) -> String {
    format!("{} {msg}", label("error", RED, colour))
}

/// Prints a warning on stderr unless `--quiet`.
pub fn warning(msg: &str) {
    let s = current();
    if !s.quiet {
        eprintln!("{}", warning_line(msg, s.colour));
    }
}

/// Prints an error on stderr (always, `--quiet` or not).
pub fn error(msg: &str) {
    eprintln!("{}", error_line(msg, current().colour));
}

/// Prints an informational line on stderr unless `--quiet`.
pub fn note(msg: &str) {
    if !current().quiet {
        eprintln!("{msg}");
    }
}

/// A warning with the part of the run that raised it (`SISO`, `MIMO`, a doublet file), or
/// none for the run as a whole.
#[derive(Clone, Copy, Debug)]
pub struct Scoped<'a> {
    /// The part, printed before the text.
    pub scope: Option<&'a str>,
    /// The warning.
    pub warning: &'a Warning,
}

/// What [`warning_lines`] decided to print.
#[derive(Debug, Default, PartialEq)]
pub struct Lines {
    /// The warning texts, each printed once after `warning:`.
    pub warnings: Vec<String>,
    /// The count of informational warnings left out, as a note (None: none left out).
    pub hidden: Option<String>,
}

/// One warning text with the scopes it came from (None: from the run as a whole).
struct Entry<'a> {
    scopes: Vec<Option<&'a str>>,
    warning: &'a Warning,
    text: String,
}

impl Entry<'_> {
    /// `SISO: `, `SISO and MIMO: `, or nothing when one instance is the run's own.
    fn prefix(&self) -> String {
        let mut names: Vec<&str> = Vec::new();
        for s in &self.scopes {
            match s {
                None => return String::new(),
                Some(n) if !names.contains(n) => names.push(n),
                Some(_) => {}
            }
        }
        if names.is_empty() {
            String::new()
        } else {
            format!("{}: ", names.join(" and "))
        }
    }
}

/// The lines to print for `ws`: each distinct warning once, those implied by another left
/// out, and, unless `verbose`, the informational ones counted in `hidden` and several of one
/// groupable kind as one line (`3 parameter changes (first: ATC_RAT_RLL_P at 12.300 s);
/// --verbose lists them`).
pub fn warning_lines(ws: &[Scoped], verbose: bool) -> Lines {
    let codes: Vec<&str> = ws.iter().map(|w| w.warning.code()).collect();
    let mut entries: Vec<Entry> = Vec::new();
    for w in ws {
        if w.warning.implied_by().is_some_and(|c| codes.contains(&c)) {
            continue;
        }
        let text = w.warning.to_string();
        let code = w.warning.code();
        match entries
            .iter_mut()
            .find(|e| e.warning.code() == code && e.text == text)
        {
            Some(e) => e.scopes.push(w.scope),
            None => entries.push(Entry {
                scopes: vec![w.scope],
                warning: w.warning,
                text,
            }),
        }
    }
    let mut out = Lines::default();
    if verbose {
        out.warnings = entries.iter().map(|e| e.prefix() + &e.text).collect();
        return out;
    }
    let (info, shown): (Vec<&Entry>, Vec<&Entry>) =
        entries.iter().partition(|e| e.warning.informational());
    let mut done: Vec<&str> = Vec::new();
    for e in &shown {
        let code = e.warning.code();
        let same: Vec<&&Entry> = match e.warning.group_noun() {
            Some(_) => shown.iter().filter(|x| x.warning.code() == code).collect(),
            None => Vec::new(),
        };
        if same.len() > 1 {
            if !done.contains(&code) {
                done.push(code);
                let noun = e.warning.group_noun().unwrap_or(code);
                out.warnings.push(format!(
                    "{}{} {noun} (first: {}); --verbose lists them",
                    e.prefix(),
                    same.len(),
                    e.warning.brief()
                ));
            }
        } else {
            out.warnings.push(e.prefix() + &e.text);
        }
    }
    if !info.is_empty() {
        let mut kinds: Vec<&str> = Vec::new();
        for e in &info {
            let k = match e.warning {
                Warning::FlightModes { .. } => "flight modes",
                Warning::MoreNotListed { kind, .. } => kind,
                w => w.group_noun().unwrap_or("log details"),
            };
            if !kinds.contains(&k) {
                kinds.push(k);
            }
        }
        out.hidden = Some(format!(
            "{} informational warning{} not shown ({}); --verbose lists them",
            info.len(),
            if info.len() == 1 { "" } else { "s" },
            kinds.join(", ")
        ));
    }
    out
}

/// Prints `ws` on stderr as [`warning_lines`] decides, unless `--quiet`.
pub fn warn_scoped(ws: &[Scoped]) {
    let s = current();
    if s.quiet {
        return;
    }
    let lines = warning_lines(ws, s.verbose);
    for l in &lines.warnings {
        eprintln!("{}", warning_line(l, s.colour));
    }
    if let Some(h) = lines.hidden {
        eprintln!("{h}");
    }
}

/// Prints warnings of the run as a whole (see [`warn_scoped`]).
pub fn warn_all(ws: &[Warning]) {
    let scoped: Vec<Scoped> = ws
        .iter()
        .map(|warning| Scoped {
            scope: None,
            warning,
        })
        .collect();
    warn_scoped(&scoped);
}

/// The progress line's text: `label: 12.3 / 300.0 MB (4%)`, or without a total when it is not
/// known.
pub fn progress_text(label: &str, done: u64, total: u64) -> String {
    let mb = |b: u64| b as f64 / 1e6;
    if total > 0 {
        let pct = (done.min(total) as f64 / total as f64 * 100.0).floor();
        format!("{label}: {:.1} / {:.1} MB ({pct:.0}%)", mb(done), mb(total))
    } else {
        format!("{label}: {:.1} MB", mb(done))
    }
}

/// A progress line being drawn on stderr by a thread; [`ProgressLine::finish`] (or drop) stops
/// it and erases the line.
pub struct ProgressLine {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl ProgressLine {
    /// Starts drawing `progress` under `label` when this run draws progress (stderr a
    /// terminal, not `--quiet`); a read that ends within 300 ms never shows a line.
    pub fn start(progress: &Progress, label: String) -> ProgressLine {
        let stop = Arc::new(AtomicBool::new(false));
        if !current().progress {
            return ProgressLine { stop, handle: None };
        }
        let (p, flag) = (progress.clone(), stop.clone());
        let handle = std::thread::Builder::new()
            .name("vrft-progress".into())
            .spawn(move || draw(&p, &label, &flag))
            .ok();
        ProgressLine { stop, handle }
    }

    /// Stops the thread and erases the line.
    pub fn finish(mut self) {
        self.stop_now();
    }

    fn stop_now(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

impl Drop for ProgressLine {
    fn drop(&mut self) {
        self.stop_now();
    }
}

/// The drawing loop: wait 300 ms, then redraw every 100 ms until stopped; erase what was drawn.
fn draw(p: &Progress, label: &str, stop: &AtomicBool) {
    let start = Instant::now();
    let mut width = 0usize;
    let mut err = std::io::stderr();
    while !stop.load(Ordering::Relaxed) {
        std::thread::park_timeout(Duration::from_millis(100));
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if start.elapsed() < Duration::from_millis(300) {
            continue;
        }
        let (done, total) = p.get();
        let text = progress_text(label, done, total);
        width = width.max(text.chars().count());
        let _ = write!(err, "\r{text:<width$}");
        let _ = err.flush();
    }
    if width > 0 {
        let _ = write!(err, "\r{:width$}\r", "");
        let _ = err.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_only_on_a_terminal_without_no_color() {
        assert!(use_colour(true, None));
        assert!(use_colour(true, Some(OsStr::new(""))));
        assert!(!use_colour(true, Some(OsStr::new("1"))));
        assert!(!use_colour(true, Some(OsStr::new("0")))); // any non-empty value disables
        assert!(!use_colour(false, None));
        assert!(!use_colour(false, Some(OsStr::new(""))));
    }

    #[test]
    fn quiet_and_pipes_draw_no_progress() {
        assert!(settings(false, true, None).progress);
        assert!(!settings(true, true, None).progress);
        assert!(!settings(false, false, None).progress);
        let s = settings(true, true, Some(OsStr::new("yes")));
        assert!(s.quiet && !s.colour);
    }

    #[test]
    fn lines_have_escape_codes_only_with_colour() {
        assert_eq!(warning_line("x", false), "warning: x");
        assert_eq!(error_line("bad", false), "error: bad");
        assert_eq!(warning_line("x", true), "\x1b[1m\x1b[33mwarning:\x1b[0m x");
        assert!(error_line("bad", true).contains("\x1b[31m"));
    }

    fn change(name: &str, at: f64) -> Warning {
        Warning::ParamChanged {
            format: "ULog",
            name: name.into(),
            at_s: Some(at),
            from: "0.1".into(),
            to: "0.2".into(),
        }
    }

    fn run(ws: &[Warning]) -> Vec<Scoped<'_>> {
        ws.iter()
            .map(|warning| Scoped {
                scope: None,
                warning,
            })
            .collect()
    }

    #[test]
    fn controller_changes_are_grouped_and_others_hidden_unless_verbose() {
        let ws = vec![
            change("ATC_RAT_RLL_P", 12.3),
            change("COM_AUTOS_PAR", 13.0),
            change("ATC_RAT_RLL_I", 14.0),
            change("ATC_RAT_PIT_P", 15.0),
            Warning::LoggedMessage {
                level: "ERROR",
                at_s: 1.0,
                text: "no barometer".into(),
            },
        ];
        let l = warning_lines(&run(&ws), false);
        assert_eq!(
            l.warnings,
            ["3 parameter changes (first: ATC_RAT_RLL_P at 12.300 s); --verbose lists them"]
        );
        assert_eq!(
            l.hidden.as_deref(),
            Some("2 informational warnings not shown (parameter changes, logged messages); --verbose lists them")
        );
        let v = warning_lines(&run(&ws), true);
        assert_eq!(v.warnings.len(), 5);
        assert!(v.hidden.is_none());
        assert!(v.warnings[1].contains("COM_AUTOS_PAR changed at 13.000 s: 0.1 → 0.2"));
        // one controller change alone is printed in full
        let one = warning_lines(&run(&ws[..1]), false);
        assert_eq!(one.warnings, [ws[0].to_string()]);
    }

    #[test]
    fn one_warning_from_two_parts_is_printed_once_and_an_implied_one_not_at_all() {
        let (a, b) = (Warning::InputInstrument, Warning::ConstrainedFit);
        let ws = [
            Scoped {
                scope: Some("SISO"),
                warning: &a,
            },
            Scoped {
                scope: Some("SISO"),
                warning: &b,
            },
            Scoped {
                scope: Some("MIMO"),
                warning: &b,
            },
        ];
        let l = warning_lines(&ws, false);
        assert_eq!(
            l.warnings,
            [format!("SISO: {a}"), format!("SISO and MIMO: {b}")]
        );
        let c = Warning::InstrumentFromInput;
        let mut with = ws.to_vec();
        with.insert(
            0,
            Scoped {
                scope: None,
                warning: &c,
            },
        );
        let l = warning_lines(&with, true);
        assert_eq!(l.warnings, [c.to_string(), format!("SISO and MIMO: {b}")]);
        // distinct warnings of a kind that is not grouped are each printed
        let d = [
            Warning::LogDetail {
                format: "ULog",
                detail: "x".into(),
            },
            Warning::LogDetail {
                format: "ULog",
                detail: "y".into(),
            },
            Warning::LogDetail {
                format: "ULog",
                detail: "x".into(),
            },
        ];
        assert_eq!(warning_lines(&run(&d), false).warnings, ["x", "y"]);
    }

    #[test]
    fn progress_text_shows_mb_and_percent() {
        assert_eq!(
            progress_text("reading a.bin", 150_000_000, 300_000_000),
            "reading a.bin: 150.0 / 300.0 MB (50%)"
        );
        assert_eq!(progress_text("r", 5_000_000, 0), "r: 5.0 MB");
        // a reader past its estimated total never shows more than 100 %
        assert!(progress_text("r", 20, 10).ends_with("(100%)"));
    }

    #[test]
    fn a_line_that_is_not_drawn_stops_at_once() {
        let p = Progress::new();
        let l = ProgressLine::start(&p, "x".into());
        assert!(l.handle.is_none()); // not initialised: not a terminal
        l.finish();
    }
}
