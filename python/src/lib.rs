//! The native module `vrft._native` behind the Python package `vrft` (python/pysrc/vrft): thin
//! PyO3 wrappers over the library's implementations of the commands (`vrft::pipeline` for tune,
//! `vrft::inspect`, `vrft::evaluate`, `vrft::validate`), so that a document from Python is the
//! one the CLI's `--format json` writes. The GIL is released while a file is read, fitted or
//! flown. Errors become `NativeError(message, path, offset)`, which the Python layer turns into
//! `vrft.VrftError`; a gated result comes back with the gate's message for `vrft.UnsafeGains`.

use std::path::{Path, PathBuf};

use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use vrft::evaluate::EvalRequest;
use vrft::log::{LogError, ReadOptions};
use vrft::pipeline::{self, Loaded, TuningRequest};
use vrft::predict::judge::Selection;
use vrft::predict::Grid;
use vrft::report::{render_eval, render_tune, Format};
use vrft::signals::{Channel, Signals};
use vrft::validate::{GainSource, ValidateRequest};
use vrft::vrft::{ControllerClass, CrossTerms, Initial, Instrument, Mode, Weight};

pyo3::create_exception!(_native, NativeError, PyException);

/// The exception of an error chain: its message, and the file and byte offset it names.
fn to_py(e: anyhow::Error, file: Option<&Path>) -> PyErr {
    let mut path = file.map(Path::to_path_buf);
    let mut offset = None;
    for c in e.chain() {
        if let Some(l) = c.downcast_ref::<LogError>() {
            match l {
                LogError::Corrupt {
                    path: p, offset: o, ..
                } => (path, offset) = (Some(p.clone()), Some(*o)),
                LogError::Io { path: p, .. } | LogError::Unsupported { path: p, .. } => {
                    path = Some(p.clone())
                }
                _ => {}
            }
        }
    }
    let msg = format!("{e:#}");
    NativeError::new_err((msg, path.map(|p| p.display().to_string()), offset))
}

/// A `NativeError` with a message and no file.
fn bad(msg: String) -> PyErr {
    NativeError::new_err((msg, None::<String>, None::<u64>))
}

/// The keyword arguments of one call, as the Python layer passes them (`None` = the CLI's
/// default); each is taken once, and a name left over is a bug of the Python layer.
struct Keywords<'py> {
    d: Bound<'py, PyDict>,
}

impl<'py> Keywords<'py> {
    /// A keyword's value, `None` when absent or `None`.
    fn get<T: for<'a> FromPyObject<'a, 'py>>(&self, key: &str) -> PyResult<Option<T>> {
        match self.d.get_item(key)? {
            Some(v) => {
                self.d.del_item(key)?;
                if v.is_none() {
                    Ok(None)
                } else {
                    v.extract::<T>()
                        .map(Some)
                        .map_err(|e| bad(format!("{key}: {}", Into::<PyErr>::into(e))))
                }
            }
            None => Ok(None),
        }
    }

    /// A keyword given as one of its allowed spellings.
    fn pick<T: Copy>(&self, key: &str, all: &[(&str, T)]) -> PyResult<Option<T>> {
        let Some(v) = self.get::<String>(key)? else {
            return Ok(None);
        };
        match all.iter().find(|(n, _)| *n == v) {
            Some((_, t)) => Ok(Some(*t)),
            None => {
                let names: Vec<&str> = all.iter().map(|(n, _)| *n).collect();
                Err(bad(format!(
                    "{key}={v:?}: expected one of {}",
                    names.join(", ")
                )))
            }
        }
    }

    /// The reader options (`sysid`, `instance`).
    fn read_options(&self) -> PyResult<ReadOptions> {
        Ok(ReadOptions {
            sysid: self.get("sysid")?,
            instance: self.get("instance")?,
            ..Default::default()
        })
    }

    /// Every keyword was taken.
    fn done(self) -> PyResult<()> {
        match self.d.keys().iter().next() {
            Some(k) => Err(bad(format!("unexpected keyword {k}"))),
            None => Ok(()),
        }
    }
}

const CONTROLLERS: [(&str, ControllerClass); 2] = [
    ("px4", ControllerClass::Px4),
    ("ardupilot", ControllerClass::Ardupilot),
];

/// The tuning request from the keywords of `vrft.tune` (the CLI's tuning flags), and
/// `allow_unsafe`: the one place they become one.
fn request(k: &Keywords<'_>) -> PyResult<(TuningRequest, bool)> {
    let d = TuningRequest::default();
    let (inner, outer) = (k.get::<String>("inner")?, k.get::<String>("outer")?);
    let (inner_tf, outer_tf) = (k.get::<String>("inner_tf")?, k.get::<String>("outer_tf")?);
    // as the CLI: without inner/outer (or their -tf forms) the models are chosen (METHOD §13)
    let manual = inner.is_some() || outer.is_some() || inner_tf.is_some() || outer_tf.is_some();
    let candidates = k.get::<String>("candidates")?;
    let selection = match (manual, candidates) {
        (true, Some(_)) => {
            return Err(bad(
                "candidates: not with inner, outer, inner_tf or outer_tf (those are the manual mode; candidates narrow the choice)".into(),
            ))
        }
        (true, None) => Selection::Manual,
        (false, None) => d.selection.clone(),
        (false, Some(c)) => {
            Selection::Choose(Grid::parse(&c).map_err(|e| bad(format!("candidates: {e}")))?)
        }
    };
    let req = TuningRequest {
        selection,
        baseline: k.get::<PathBuf>("baseline")?,
        cross_terms: k
            .pick(
                "cross_terms",
                &[
                    ("significant", CrossTerms::Significant),
                    ("all", CrossTerms::All),
                ],
            )?
            .unwrap_or(d.cross_terms),
        mode: k
            .pick("mode", &[("mimo", Mode::Mimo), ("siso", Mode::Siso)])?
            .unwrap_or(d.mode),
        inner: inner.unwrap_or(d.inner),
        outer: outer.unwrap_or(d.outer),
        inner_tf,
        outer_tf,
        instrument: k.pick(
            "instrument",
            &[
                ("excitation", Instrument::Excitation),
                ("input", Instrument::Input),
                ("none", Instrument::None),
                ("setpoint", Instrument::Setpoint),
            ],
        )?,
        lag: k.get("lag")?.unwrap_or(d.lag),
        discard: k.get("discard")?.unwrap_or(d.discard),
        weight: k
            .pick(
                "weight",
                &[
                    ("identity", Weight::Identity),
                    ("residual", Weight::Residual),
                ],
            )?
            .unwrap_or(d.weight),
        initial: k
            .pick(
                "initial",
                &[("steady", Initial::Steady), ("zero", Initial::Zero)],
            )?
            .unwrap_or(d.initial),
        controller: k.pick("controller", &CONTROLLERS)?,
        windows: k.get("windows")?.unwrap_or_default(),
        yaw: k.get("yaw")?,
        yaw_inner: k.get("yaw_inner")?,
        yaw_outer: k.get("yaw_outer")?,
        read: k.read_options()?,
    };
    let allow_unsafe = k.get("allow_unsafe")?.unwrap_or(false);
    Ok((req, allow_unsafe))
}

/// A tune document as JSON text (what `vrft tune --format json` prints, `--allow-unsafe`
/// recorded as given), with the gate's refusal when it refuses and `allow_unsafe` is false.
type Tuned = (String, Vec<String>, Option<String>);

fn document(
    file: &Path,
    prepared: anyhow::Result<pipeline::Prepared>,
    allow_unsafe: bool,
) -> anyhow::Result<Tuned> {
    let mut tuned = pipeline::tune_prepared(file, prepared?)?;
    if let Some(c) = tuned.report.checks.as_mut() {
        c.allow_unsafe = allow_unsafe;
    }
    if let Some(y) = tuned.report.yaw.as_mut() {
        y.checks.allow_unsafe = allow_unsafe;
    }
    let failed: Vec<String> = tuned.judged.all_failed();
    let refusal = tuned.judged.refusal().filter(|_| !allow_unsafe).map(|why| {
        format!(
            "the tuned gains fail {} safety check(s), so vrft.tune returns none:\n{why}; allow_unsafe=True returns them anyway (not for flight)",
            failed.len()
        )
    });
    Ok((render_tune(&tuned.report, Format::Json)?, failed, refusal))
}

/// `tune(path, keywords)`: the tune document of a log, its failed checks and the refusal.
#[pyfunction]
fn tune(py: Python<'_>, path: PathBuf, keywords: Bound<'_, PyDict>) -> PyResult<Tuned> {
    let k = Keywords { d: keywords };
    let (req, allow_unsafe) = request(&k)?;
    k.done()?;
    py.detach(|| document(&path, pipeline::prepare(&path, &req), allow_unsafe))
        .map_err(|e| to_py(e, Some(&path)))
}

/// `tune_signals(time_s, columns, label, keywords)`: as `tune`, of signals in memory
/// (`columns`: the twelve required canonical channels in order, then optionally the six yaw
/// channels, each empty when absent; little-endian f64 bytes each).
#[pyfunction]
fn tune_signals(
    py: Python<'_>,
    time_s: Vec<u8>,
    columns: Vec<Vec<u8>>,
    label: PathBuf,
    keywords: Bound<'_, PyDict>,
) -> PyResult<Tuned> {
    let k = Keywords { d: keywords };
    let (req, allow_unsafe) = request(&k)?;
    k.done()?;
    if columns.len() != Channel::PAIR.len() && columns.len() != Channel::COUNT {
        return Err(bad(format!(
            "{} columns, expected {} (or {} with the yaw channels)",
            columns.len(),
            Channel::PAIR.len(),
            Channel::COUNT
        )));
    }
    let t = floats(&time_s);
    let data: [Vec<f64>; Channel::COUNT] =
        std::array::from_fn(|i| columns.get(i).map_or_else(Vec::new, |c| floats(c)));
    if let Some(c) = Channel::YAW
        .into_iter()
        .find(|c| !data[c.index()].is_empty() && data[c.index()].len() != t.len())
    {
        return Err(bad(format!(
            "column {} has {} values, time_s {}",
            c.name(),
            data[c.index()].len(),
            t.len()
        )));
    }
    py.detach(|| {
        let rec = vrft::signals::csv::from_columns(t, data, &label).map_err(anyhow::Error::from)?;
        let loaded = Loaded::from_signals(rec.signals, rec.warnings);
        document(
            &label,
            pipeline::prepare_loaded(&label, loaded, &req),
            allow_unsafe,
        )
    })
    .map_err(|e| to_py(e, Some(&label)))
}

/// Little-endian f64 bytes to numbers.
fn floats(b: &[u8]) -> Vec<f64> {
    b.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect()
}

/// `inspect(path, keywords)`: the `vrft inspect --format json` document, as JSON text.
#[pyfunction]
fn inspect(py: Python<'_>, path: PathBuf, keywords: Bound<'_, PyDict>) -> PyResult<String> {
    let k = Keywords { d: keywords };
    let opts = k.read_options()?;
    k.done()?;
    py.detach(|| {
        let ins = vrft::inspect::inspect(&path, &opts)?;
        Ok(serde_json::to_string_pretty(&ins)?)
    })
    .map_err(|e| to_py(e, Some(&path)))
}

/// `eval(path, keywords)`: the `vrft eval --format json` document, as JSON text.
#[pyfunction]
fn eval(py: Python<'_>, path: PathBuf, keywords: Bound<'_, PyDict>) -> PyResult<String> {
    let k = Keywords { d: keywords };
    let d = EvalRequest::default();
    let req = EvalRequest {
        outer: k.get("outer")?.unwrap_or(d.outer),
        outer_tf: k.get("outer_tf")?,
        tail: k.get("tail")?.unwrap_or(d.tail),
        gains: k.get("gains")?,
        windows: k.get("windows")?.unwrap_or_default(),
        yaw_outer: k.get("yaw_outer")?.unwrap_or(d.yaw_outer),
        read: k.read_options()?,
    };
    k.done()?;
    py.detach(|| {
        let report = vrft::evaluate::evaluate(&path, &req)?;
        Ok(render_eval(&report, Format::Json)?)
    })
    .map_err(|e| to_py(e, Some(&path)))
}

/// `validate(sets, keywords)`: the `vrft validate --format json` rows as JSON text, the
/// verdict's message when a set failed, and each failed check of the sets (`label: line`). `sets`: `(path, None)` for a file, `(label, text)` for
/// gains JSON in memory.
#[pyfunction]
fn validate(
    py: Python<'_>,
    sets: Vec<(PathBuf, Option<String>)>,
    keywords: Bound<'_, PyDict>,
) -> PyResult<(String, Option<String>, Vec<String>)> {
    let k = Keywords { d: keywords };
    let d = ValidateRequest::default();
    let req = ValidateRequest {
        vehicle: k.get("vehicle")?,
        inner: k.get("inner")?.unwrap_or(d.inner),
        outer: k.get("outer")?.unwrap_or(d.outer),
        seed: k.get("seed")?.unwrap_or(d.seed),
        controller: k.pick("controller", &CONTROLLERS)?,
        tail: k.get("tail")?.unwrap_or(d.tail),
        yaw: k.get("yaw")?.unwrap_or(d.yaw),
        yaw_inner: k.get("yaw_inner")?.unwrap_or(d.yaw_inner),
        yaw_outer: k.get("yaw_outer")?.unwrap_or(d.yaw_outer),
    };
    k.done()?;
    let sources: Vec<GainSource> = sets
        .into_iter()
        .map(|(p, text)| match text {
            None => GainSource::File(p),
            Some(text) => GainSource::Json {
                label: p.display().to_string(),
                text,
            },
        })
        .collect();
    py.detach(|| {
        let rows = vrft::validate::validate(&sources, &req)?;
        let failure = vrft::validate::failure(&rows, true);
        let failed = rows
            .iter()
            .skip(1)
            .flat_map(|v| v.failures().map(|j| format!("{}: {}", v.label, j.line())))
            .collect();
        Ok((serde_json::to_string_pretty(&rows)?, failure, failed))
    })
    .map_err(|e| to_py(e, None))
}

/// `read(path, keywords)`: `(ts, {"time_s": bytes, channel: bytes, ...}, warnings)`, the
/// canonical signals on their uniform grid as little-endian f64 bytes.
#[pyfunction]
fn read<'py>(
    py: Python<'py>,
    path: PathBuf,
    keywords: Bound<'py, PyDict>,
) -> PyResult<(f64, Bound<'py, PyDict>, Vec<String>)> {
    let k = Keywords { d: keywords };
    let opts = k.read_options()?;
    k.done()?;
    let loaded = py
        .detach(|| pipeline::load(&path, &[], None, &opts))
        .map_err(|e| to_py(e, Some(&path)))?;
    let s: &Signals = &loaded.signals;
    let d = PyDict::new(py);
    let bytes = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    d.set_item("time_s", PyBytes::new(py, &bytes(&s.time_s)))?;
    for c in s.channels() {
        d.set_item(c.name(), PyBytes::new(py, &bytes(&s.data[c.index()])))?;
    }
    let warnings = loaded.warnings.iter().map(|w| w.to_string()).collect();
    Ok((s.ts, d, warnings))
}

/// The required canonical channel names, in CSV order after `time_s` (the optional yaw
/// channels follow them in a record that has them).
#[pyfunction]
fn channels() -> Vec<&'static str> {
    Channel::PAIR.iter().map(|c| c.name()).collect()
}

/// The optional yaw channels, in canonical column order after the required ones.
#[pyfunction]
fn yaw_channels() -> Vec<&'static str> {
    Channel::YAW.iter().map(|c| c.name()).collect()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("NativeError", m.py().get_type::<NativeError>())?;
    m.add_function(wrap_pyfunction!(tune, m)?)?;
    m.add_function(wrap_pyfunction!(yaw_channels, m)?)?;
    m.add_function(wrap_pyfunction!(tune_signals, m)?)?;
    m.add_function(wrap_pyfunction!(inspect, m)?)?;
    m.add_function(wrap_pyfunction!(eval, m)?)?;
    m.add_function(wrap_pyfunction!(validate, m)?)?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(channels, m)?)?;
    Ok(())
}
