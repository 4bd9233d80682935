//! `vrft batch`: many logs tuned in parallel on every core with the options of `vrft tune`, one
//! JSON line per log in input order (the tune document and the identified plant, or the error
//! and its exit code), progress and a summary table on stderr. One bad log never stops the
//! batch; `--strict` makes any failure exit 1. The line schema is in docs/report-schema.md.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{bail, Context};
use serde_json::{json, Value};
use vrft::pipeline::{self, TuningRequest};
use vrft::report::{render_tune, Format};

use super::output;
use crate::cli::BatchArgs;

/// Extensions of the logs a directory contributes.
const LOG_EXTENSIONS: [&str; 5] = ["csv", "tlog", "ulg", "bin", "mcap"];

/// Runs `vrft batch`.
pub fn run(a: BatchArgs, quiet: bool) -> anyhow::Result<()> {
    let files = resolve_inputs(&a.inputs)?;
    let inputs: Vec<&Path> = files.iter().map(|p| p.as_path()).collect();
    let out = output::Output::check(a.output.as_deref(), a.force, &inputs)?;
    // the reference models are checked once, before any file is read
    let req = super::tune::request(&a.tuning, a.mode.mode());
    pipeline::reference_spec(&req.inner, req.inner_tf.as_deref(), "--inner")?;
    pipeline::reference_spec(&req.outer, req.outer_tf.as_deref(), "--outer")?;
    let jobs = a.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    if jobs == 0 {
        bail!("--jobs 0: give at least 1 (or leave it out to use every core)");
    }
    let mut sink = Sink::new(out.is_stdout());
    let outcomes = run_parallel(&files, &req, jobs.min(files.len()), quiet, &mut sink)?;
    if !out.is_stdout() {
        out.write(sink.buffer.as_bytes())?;
    }
    if !quiet {
        eprint!("{}", summary(&outcomes));
    }
    let failed = outcomes.iter().filter(|o| !o.ok).count();
    if a.strict && failed > 0 {
        bail!(
            "{failed} of {} logs failed (--strict); their lines say why",
            outcomes.len()
        );
    }
    Ok(())
}

/// Where the lines go: stdout as they come, or a buffer written at the end through
/// [`output::Output`] (atomically for a file).
struct Sink {
    to_stdout: bool,
    buffer: String,
}

impl Sink {
    fn new(to_stdout: bool) -> Sink {
        Sink {
            to_stdout,
            buffer: String::new(),
        }
    }

    fn line(&mut self, line: &str) -> anyhow::Result<()> {
        if self.to_stdout {
            let mut out = std::io::stdout().lock();
            out.write_all(line.as_bytes())?;
            out.write_all(b"\n")?;
            out.flush()?;
        } else {
            self.buffer.push_str(line);
            self.buffer.push('\n');
        }
        Ok(())
    }
}

/// The files the inputs name, in order, each once.
fn resolve_inputs(inputs: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for input in inputs {
        let found = if input.is_dir() {
            list_dir(input, |name| {
                Path::new(name)
                    .extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| LOG_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
            })?
        } else if let Some(pattern) = glob_pattern(input) {
            let dir = match input.parent() {
                Some(d) if !d.as_os_str().is_empty() => d,
                _ => Path::new("."),
            };
            list_dir(dir, |name| wildcard_match(pattern, name))?
        } else {
            vec![input.clone()]
        };
        if found.is_empty() {
            bail!(
                "`{}` names no log (a directory contributes its .csv, .tlog, .ulg, .bin and .mcap files; a pattern matches file names in one directory)",
                input.display()
            );
        }
        for f in found {
            if !files.contains(&f) {
                files.push(f);
            }
        }
    }
    Ok(files)
}

/// The last component of `p` when it holds a wildcard.
fn glob_pattern(p: &Path) -> Option<&str> {
    p.file_name()
        .and_then(|n| n.to_str())
        .filter(|n| n.contains(['*', '?']))
}

/// The files in `dir` (not its subdirectories) whose names `keep` accepts, sorted.
fn list_dir(dir: &Path, keep: impl Fn(&str) -> bool) -> anyhow::Result<Vec<PathBuf>> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot list `{}`", dir.display()))?;
    let mut files = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("cannot list `{}`", dir.display()))?;
        let name = e.file_name();
        let keep_it = name.to_str().is_some_and(&keep);
        if keep_it && e.path().is_file() {
            files.push(e.path());
        }
    }
    files.sort();
    Ok(files)
}

/// Shell wildcard match of a whole name: `*` any run of characters, `?` one character.
fn wildcard_match(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    let (mut i, mut j) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while j < n.len() {
        if i < p.len() && (p[i] == '?' || p[i] == n[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some((i, j));
            i += 1;
        } else if let Some((si, sj)) = star {
            i = si + 1;
            j = sj + 1;
            star = Some((si, sj + 1));
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

/// What one log gave, for the summary.
struct Outcome {
    file: PathBuf,
    ok: bool,
    stage: &'static str,
    seconds: f64,
}

/// Tunes every file on `jobs` threads; writes each line in input order as soon as it and all
/// lines before it are done.
fn run_parallel(
    files: &[PathBuf],
    req: &TuningRequest,
    jobs: usize,
    quiet: bool,
    sink: &mut Sink,
) -> anyhow::Result<Vec<Outcome>> {
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<(usize, String, Outcome)>();
    std::thread::scope(|scope| -> anyhow::Result<Vec<Outcome>> {
        for _ in 0..jobs.max(1) {
            let (tx, next) = (tx.clone(), &next);
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(file) = files.get(i) else { break };
                let (line, outcome) = one_log(file, req);
                if tx.send((i, line, outcome)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        let mut pending = BTreeMap::new();
        let mut outcomes = Vec::with_capacity(files.len());
        for (done, (i, line, outcome)) in rx.into_iter().enumerate() {
            if !quiet {
                progress(done + 1, files.len(), &outcome);
            }
            pending.insert(i, (line, outcome));
            while let Some((line, outcome)) = pending.remove(&outcomes.len()) {
                sink.line(&line)?;
                outcomes.push(outcome);
            }
        }
        Ok(outcomes)
    })
}

/// One progress line on stderr.
fn progress(done: usize, total: usize, o: &Outcome) {
    let status = if o.ok { "ok" } else { o.stage };
    eprintln!(
        "[{done}/{total}] {status:<7} {} ({:.2} s)",
        o.file.display(),
        o.seconds
    );
}

/// Tunes one log: its JSON line and its outcome. A panic is caught and reported as that log's
/// error so that the batch goes on.
fn one_log(file: &Path, req: &TuningRequest) -> (String, Outcome) {
    let start = Instant::now();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| tune_line(file, req)))
        .unwrap_or_else(|p| {
            let what = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            Err((
                "internal",
                anyhow::anyhow!(
                    "internal error (a bug in vrft, please report it with the log): {what}"
                ),
            ))
        });
    let file_str = file.display().to_string();
    let (ok, stage, line) = match result {
        Ok(v) => (true, "ok", v),
        Err((stage, e)) => (false, stage, error_line(&file_str, stage, &e)),
    };
    let outcome = Outcome {
        file: file.to_path_buf(),
        ok,
        stage,
        seconds: start.elapsed().as_secs_f64(),
    };
    (line, outcome)
}

/// The line of a tuned log: the same document `vrft tune --format json` writes, under `tune`,
/// with the identified plant lifted beside it.
fn tune_line(file: &Path, req: &TuningRequest) -> Result<String, (&'static str, anyhow::Error)> {
    let prepared = pipeline::prepare(file, req).map_err(|e| ("read", e))?;
    let tuned = pipeline::tune_prepared(file, prepared).map_err(|e| ("fit", e))?;
    let text = render_tune(&tuned.report, Format::Json).map_err(|e| ("fit", e.into()))?;
    let doc: Value = serde_json::from_str(&text).map_err(|e| ("fit", e.into()))?;
    let plant = doc.get("plant").cloned().unwrap_or(Value::Null);
    let line = json!({
        "file": file.display().to_string(),
        "status": "ok",
        "exit": 0,
        "plant": plant,
        "tune": doc,
    });
    Ok(line.to_string())
}

/// The line of a log that failed: the message `vrft tune` would print and its exit code.
fn error_line(file: &str, stage: &str, e: &anyhow::Error) -> String {
    json!({
        "file": file,
        "status": "error",
        "exit": 1,
        "stage": stage,
        "error": format!("{e:#}"),
    })
    .to_string()
}

/// The summary table: counts by status, then the failed logs.
fn summary(outcomes: &[Outcome]) -> String {
    let ok = outcomes.iter().filter(|o| o.ok).count();
    let secs: f64 = outcomes.iter().map(|o| o.seconds).sum();
    let mut s = format!(
        "vrft batch: {} logs, {ok} tuned, {} failed ({secs:.1} s of work)\n",
        outcomes.len(),
        outcomes.len() - ok
    );
    let failed: Vec<&Outcome> = outcomes.iter().filter(|o| !o.ok).collect();
    if !failed.is_empty() {
        s.push_str("  stage     log\n");
        for o in failed {
            s.push_str(&format!("  {:<9} {}\n", o.stage, o.file.display()));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards_match_whole_names() {
        assert!(wildcard_match("*.ulg", "a.ulg"));
        assert!(wildcard_match("*.ulg", ".ulg"));
        assert!(!wildcard_match("*.ulg", "a.ulg.bak"));
        assert!(wildcard_match("f?_*.bin", "f1_x.bin"));
        assert!(!wildcard_match("f?_*.bin", "f12_x.bin"));
        assert!(wildcard_match("*a*b*", "xxaYYbzz"));
        assert!(!wildcard_match("*a*b*", "xxbYYazz"));
        assert!(wildcard_match("*", ""));
    }

    #[test]
    fn summary_lists_the_failed_logs() {
        let o = |f: &str, ok, stage| Outcome {
            file: f.into(),
            ok,
            stage,
            seconds: 0.5,
        };
        let s = summary(&[o("a.csv", true, "ok"), o("b.bin", false, "read")]);
        assert!(s.starts_with("vrft batch: 2 logs, 1 tuned, 1 failed (1.0 s of work)"));
        assert!(s.contains("read      b.bin"));
    }
}
