//! `vrft report`: tune an identification flight SISO and MIMO (with `vrft tune`'s reading and
//! option rules), score the doublet flights given and, on request, the simulator's doublets,
//! and write it all as one HTML page or as Markdown with the plots in a sibling directory.
//! Nothing is written until everything is computed; no file is replaced without --force, and
//! every file goes to a temporary name first and is then renamed.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use vrft::pipeline::Prepared;
use vrft::report::document::Document;
use vrft::report::flight::{build, DoubletFlight, ReportInput, TunedMode};
use vrft::report::{html, markdown_report, LogControllerReport, TuneReport};
use vrft::signals::Channel;
use vrft::sim::{simulate_with, Experiment, Vehicle};
use vrft::vrft::{Gains, Mode, TuneOptions};
use vrft::window::excitation;

use super::{load, output, term, tune as tune_cmd};
use crate::cli::{ReportArgs, ReportFormatArg};

/// Runs `vrft report`.
pub fn run(a: ReportArgs, quiet: bool) -> anyhow::Result<()> {
    let format = output_format(&a.output, a.format)?;
    let plot_dir = plot_dir(&a.output);
    // refuse early, before any work, when something would be overwritten
    let doublet_paths: Vec<PathBuf> = a.doublets.iter().map(|s| doublet_spec(s).0).collect();
    let inputs: Vec<&Path> = std::iter::once(&a.file)
        .chain(&doublet_paths)
        .map(PathBuf::as_path)
        .collect();
    let out = output::Output::check(Some(&a.output), a.force, &inputs)?;
    if format == ReportFormatArg::Markdown {
        output::check_dir(&plot_dir, a.force).context("the Markdown report's plot directory")?;
    }
    let prepared = tune_cmd::prepare(&a.file, &a.tuning, Mode::Mimo)?;
    let s = &prepared.loaded.signals;
    let candidates = prepared
        .opts
        .windows
        .clone()
        .unwrap_or_else(|| excitation::find(s));
    let siso = tune_mode(&prepared, Mode::Siso);
    let mimo = tune_mode(&prepared, Mode::Mimo);
    if let (Err(e1), Err(e2)) = (&siso, &mimo) {
        if e1 == e2 {
            bail!(
                "cannot tune from `{}` (SISO and MIMO): {e1}",
                a.file.display()
            );
        }
        bail!(
            "cannot tune from `{}`: SISO: {e1}; MIMO: {e2}",
            a.file.display()
        );
    }
    if !quiet {
        print_warnings(&prepared, &siso, &mimo);
    }
    let mut doublets = read_doublets(&a, &prepared, quiet)?;
    if a.sim_doublets {
        doublets.extend(sim_doublets(&a, &prepared.opts, &siso, &mimo));
    }
    let input = ReportInput {
        file: a.file.display().to_string(),
        command: command_line(),
        signals: s,
        candidates,
        siso,
        mimo,
        read_warnings: prepared.loaded.warnings.clone(),
        survey: vrft::window::select::survey(s, &prepared.loaded.markers),
        doublets,
    };
    let doc = build(&input);
    write(&doc, format, &out, &plot_dir, a.force)?;
    if !quiet {
        eprintln!(
            "vrft report: wrote `{}` ({} plots{})",
            a.output.display(),
            doc.figures().count(),
            if format == ReportFormatArg::Markdown {
                format!(" in `{}`", plot_dir.display())
            } else {
                String::new()
            }
        );
    }
    Ok(())
}

/// One tuning mode, judged as `vrft tune` judges it, or why it failed.
fn tune_mode(prepared: &Prepared, mode: Mode) -> Result<TunedMode, String> {
    let opts = TuneOptions {
        mode,
        ..prepared.opts.clone()
    };
    let s = &prepared.loaded.signals;
    let judged =
        vrft::predict::judge::tune_judged(s, &opts, &prepared.selection, prepared.baseline)
            .map_err(|e| format!("{:#}", anyhow::Error::new(e)))?;
    let mut report = TuneReport::new(&judged.result, &prepared.warnings);
    report.log_controller =
        vrft::log::logged_controller(prepared.loaded.autopilot, &prepared.loaded.params)
            .map(|c| LogControllerReport::new(&c));
    report.judge(&vrft::report::verdict::Judgement::new(&judged, false));
    let result = judged.result;
    Ok(TunedMode { result, report })
}

/// The run's warnings and each mode's, each printed once, then the modes that failed.
fn print_warnings(
    prepared: &Prepared,
    siso: &Result<TunedMode, String>,
    mimo: &Result<TunedMode, String>,
) {
    let mut all: Vec<term::Scoped> = prepared
        .warnings
        .iter()
        .map(|warning| term::Scoped {
            scope: None,
            warning,
        })
        .collect();
    for (name, m) in [("SISO", siso), ("MIMO", mimo)] {
        if let Ok(m) = m {
            all.extend(m.result.warnings.iter().map(|warning| term::Scoped {
                scope: Some(name),
                warning,
            }));
        }
    }
    term::warn_scoped(&all);
    for (name, m) in [("SISO", siso), ("MIMO", mimo)] {
        if let Err(e) = m {
            term::warning(&format!("{name} tuning failed (the report shows why): {e}"));
        }
    }
}

/// The doublet flights given with --doublets, read and scored against the outer model.
fn read_doublets(
    a: &ReportArgs,
    prepared: &Prepared,
    quiet: bool,
) -> anyhow::Result<Vec<DoubletFlight>> {
    let mut doublets = Vec::new();
    for spec in &a.doublets {
        let (path, label) = doublet_spec(spec);
        let ropts = a.tuning.select.read_options();
        let needed = [
            Channel::Roll,
            Channel::Pitch,
            Channel::RollSp,
            Channel::PitchSp,
        ];
        let needs = Some(vrft::pipeline::needs_of(None, Some(&prepared.opts.outer)));
        let loaded = load::load(&path, &needed, needs, &ropts)
            .with_context(|| format!("--doublets `{spec}`"))?;
        if let Some(why) = &loaded.outer_refusal {
            bail!("--doublets `{spec}`: the doublets cannot be scored: {why}");
        }
        load::warn_all(&loaded.warnings, quiet);
        let origin = path.display().to_string();
        let f = DoubletFlight::new(&label, &origin, false, loaded.signals, &prepared.opts.outer);
        if let Err(e) = &f.data {
            if !quiet {
                term::warning(&format!("--doublets `{spec}` is not scored: {e}"));
            }
        }
        doublets.push(f);
    }
    Ok(doublets)
}

/// The command line as typed, each argument quoted when the shell would split or unquote it.
fn command_line() -> String {
    std::env::args()
        .map(|x| {
            if x.contains(|c: char| c.is_whitespace() || c == '"' || c == '\'') {
                format!("'{}'", x.replace('\'', "'\\''"))
            } else {
                x
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The simulator's doublets flown with the baseline and each defined tuning.
fn sim_doublets(
    a: &ReportArgs,
    opts: &TuneOptions,
    siso: &Result<TunedMode, String>,
    mimo: &Result<TunedMode, String>,
) -> Vec<DoubletFlight> {
    let vehicle = Vehicle::default();
    let origin = format!("simulated vehicle (default, seed {})", a.seed);
    let mut out = Vec::new();
    let mut fly = |label: &str, gains: Option<Gains>, why: Option<String>| {
        let f = match (gains, why) {
            (Some(g), _) => {
                match simulate_with(
                    &vehicle,
                    &g,
                    opts.controller,
                    &Experiment::doublet(),
                    a.seed,
                ) {
                    Ok(sig) => DoubletFlight::new(label, &origin, true, sig, &opts.outer),
                    Err(e) => DoubletFlight::failed(label, &origin, true, e.to_string()),
                }
            }
            (None, why) => DoubletFlight::failed(
                label,
                &origin,
                true,
                why.unwrap_or_else(|| "no gains".into()),
            ),
        };
        out.push(f);
    };
    fly("baseline", Some(Gains::baseline()), None);
    for (label, m) in [("SISO", siso), ("MIMO", mimo)] {
        match m {
            Ok(m) => match m.result.gains.to_gains() {
                Some(g) => fly(label, Some(g), None),
                None => fly(
                    label,
                    None,
                    Some("the outer loop is undefined, so the cascade cannot fly".into()),
                ),
            },
            Err(e) => fly(label, None, Some(format!("the tuning failed: {e}"))),
        }
    }
    out
}

/// `FILE[=LABEL]`: a path that exists is taken whole; otherwise the text after the last `=`
/// is the label. The label defaults to the file name.
fn doublet_spec(spec: &str) -> (PathBuf, String) {
    let whole = PathBuf::from(spec);
    let (path, label) = match spec.rsplit_once('=') {
        Some((p, l)) if !whole.exists() && !p.is_empty() && !l.is_empty() => {
            (PathBuf::from(p), l.to_string())
        }
        _ => {
            let label = whole
                .file_name()
                .map_or(spec.to_string(), |n| n.to_string_lossy().into_owned());
            (whole, label)
        }
    };
    (path, label)
}

/// The format from --format or the file's extension.
fn output_format(path: &Path, given: Option<ReportFormatArg>) -> anyhow::Result<ReportFormatArg> {
    if let Some(f) = given {
        return Ok(f);
    }
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "html" | "htm" | "xhtml" => Ok(ReportFormatArg::Html),
        "md" | "markdown" => Ok(ReportFormatArg::Markdown),
        _ => bail!(
            "cannot tell the report format from `{}`: name it .html or .md, or give --format html|markdown",
            path.display()
        ),
    }
}

/// `<dir>/<stem>_plots` beside the output file.
fn plot_dir(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or("report".into(), |s| s.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}_plots"))
}

fn write(
    doc: &Document,
    format: ReportFormatArg,
    out: &output::Output,
    plot_dir: &Path,
    force: bool,
) -> anyhow::Result<()> {
    match format {
        ReportFormatArg::Html => out.write(html::render_html(doc).as_bytes()),
        ReportFormatArg::Markdown => {
            let dir_name = plot_dir
                .file_name()
                .map_or("report_plots".into(), |n| n.to_string_lossy().into_owned());
            let md = markdown_report::render_markdown(doc, &dir_name);
            output::write_dir(plot_dir, force, &md.plots)?;
            out.write(md.text.as_bytes())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doublet_labels_and_plot_dirs() {
        assert_eq!(
            doublet_spec("flights/a.csv=SISO"),
            (PathBuf::from("flights/a.csv"), "SISO".to_string())
        );
        assert_eq!(
            doublet_spec("flights/b.csv"),
            (PathBuf::from("flights/b.csv"), "b.csv".to_string())
        );
        assert_eq!(
            plot_dir(Path::new("out/report.md")),
            PathBuf::from("out/report_plots")
        );
        assert!(output_format(Path::new("r.pdf"), None).is_err());
        assert_eq!(
            output_format(Path::new("r.HTML"), None).unwrap(),
            ReportFormatArg::Html
        );
    }
}
