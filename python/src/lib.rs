//! The native module `vrft._native` behind the Python package `vrft` (python/pysrc/vrft): thin
//! PyO3 wrappers over the library's one pipeline (`vrft::pipeline`), so that a tune document
//! from Python is the one `vrft tune --format json` writes. The GIL is released while a file
//! is read and fitted. Errors become `NativeError(message, path, offset)`, which the Python
//! layer turns into `vrft.VrftError`.

use std::path::{Path, PathBuf};

use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use vrft::log::{LogError, ReadOptions};
use vrft::pipeline::{self, Loaded, TuningRequest};
use vrft::predict::judge::Selection;
use vrft::report::{render_tune, Format};
use vrft::signals::{Channel, Signals};
use vrft::vrft::{ControllerClass, Initial, Instrument, Mode, Weight};

pyo3::create_exception!(_native, NativeError, PyException);

/// The exception of an error chain: its message, and the file and byte offset it names.
fn to_py(e: anyhow::Error, file: &Path) -> PyErr {
    let mut path = Some(file.to_path_buf());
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

/// Parses a keyword's value against its allowed spellings.
fn pick<T: Copy>(what: &str, v: Option<&str>, all: &[(&str, T)]) -> PyResult<Option<T>> {
    let Some(v) = v else { return Ok(None) };
    all.iter()
        .find(|(n, _)| *n == v)
        .map(|(_, t)| Some(*t))
        .ok_or_else(|| {
            let names: Vec<&str> = all.iter().map(|(n, _)| *n).collect();
            NativeError::new_err((
                format!("{what}={v:?}: expected one of {}", names.join(", ")),
                None::<String>,
                None::<u64>,
            ))
        })
}

/// The request from the Python keywords (the CLI's flag names, `None` = the CLI's default).
#[allow(clippy::too_many_arguments)]
fn request(
    mode: &str,
    inner: Option<String>,
    outer: Option<String>,
    inner_tf: Option<String>,
    outer_tf: Option<String>,
    instrument: Option<&str>,
    lag: Option<usize>,
    discard: Option<usize>,
    weight: Option<&str>,
    initial: Option<&str>,
    controller: Option<&str>,
    windows: Vec<String>,
    sysid: Option<u8>,
    instance: Option<u8>,
) -> PyResult<TuningRequest> {
    let d = TuningRequest::default();
    // as the CLI: without inner/outer (or their -tf forms) the models are chosen (METHOD §13)
    let manual = inner.is_some() || outer.is_some() || inner_tf.is_some() || outer_tf.is_some();
    let selection = if manual {
        Selection::Manual
    } else {
        d.selection.clone()
    };
    Ok(TuningRequest {
        selection,
        baseline: None,
        cross_terms: d.cross_terms,
        mode: pick(
            "mode",
            Some(mode),
            &[("mimo", Mode::Mimo), ("siso", Mode::Siso)],
        )?
        .unwrap_or(d.mode),
        inner: inner.unwrap_or(d.inner),
        outer: outer.unwrap_or(d.outer),
        inner_tf,
        outer_tf,
        instrument: pick(
            "instrument",
            instrument,
            &[
                ("excitation", Instrument::Excitation),
                ("input", Instrument::Input),
                ("none", Instrument::None),
                ("setpoint", Instrument::Setpoint),
            ],
        )?,
        lag: lag.unwrap_or(d.lag),
        discard: discard.unwrap_or(d.discard),
        weight: pick(
            "weight",
            weight,
            &[
                ("identity", Weight::Identity),
                ("residual", Weight::Residual),
            ],
        )?
        .unwrap_or(d.weight),
        initial: pick(
            "initial",
            initial,
            &[("steady", Initial::Steady), ("zero", Initial::Zero)],
        )?
        .unwrap_or(d.initial),
        controller: pick(
            "controller",
            controller,
            &[
                ("px4", ControllerClass::Px4),
                ("ardupilot", ControllerClass::Ardupilot),
            ],
        )?,
        windows,
        read: ReadOptions {
            sysid,
            instance,
            ..Default::default()
        },
    })
}

/// The tune document of a prepared flight as JSON text (what `vrft tune --format json` prints).
fn document(file: &Path, prepared: anyhow::Result<pipeline::Prepared>) -> anyhow::Result<String> {
    let tuned = pipeline::tune_prepared(file, prepared?)?;
    Ok(render_tune(&tuned.report, Format::Json)?)
}

/// `tune(path, mode, ...)`: the tune document of a log, as JSON text.
#[pyfunction]
#[pyo3(signature = (path, mode="mimo", inner=None, outer=None, inner_tf=None, outer_tf=None, instrument=None, lag=None, discard=None, weight=None, initial=None, controller=None, windows=Vec::new(), sysid=None, instance=None))]
#[allow(clippy::too_many_arguments)]
fn tune(
    py: Python<'_>,
    path: PathBuf,
    mode: &str,
    inner: Option<String>,
    outer: Option<String>,
    inner_tf: Option<String>,
    outer_tf: Option<String>,
    instrument: Option<&str>,
    lag: Option<usize>,
    discard: Option<usize>,
    weight: Option<&str>,
    initial: Option<&str>,
    controller: Option<&str>,
    windows: Vec<String>,
    sysid: Option<u8>,
    instance: Option<u8>,
) -> PyResult<String> {
    let req = request(
        mode, inner, outer, inner_tf, outer_tf, instrument, lag, discard, weight, initial,
        controller, windows, sysid, instance,
    )?;
    py.detach(|| document(&path, pipeline::prepare(&path, &req)))
        .map_err(|e| to_py(e, &path))
}

/// `tune_signals(time_s, columns, label, mode, ...)`: the tune document of signals in memory
/// (`columns`: the twelve canonical channels in order, little-endian f64 bytes each).
#[pyfunction]
#[pyo3(signature = (time_s, columns, label, mode="mimo", inner=None, outer=None, inner_tf=None, outer_tf=None, instrument=None, lag=None, discard=None, weight=None, initial=None, controller=None, windows=Vec::new()))]
#[allow(clippy::too_many_arguments)]
fn tune_signals(
    py: Python<'_>,
    time_s: Vec<u8>,
    columns: Vec<Vec<u8>>,
    label: PathBuf,
    mode: &str,
    inner: Option<String>,
    outer: Option<String>,
    inner_tf: Option<String>,
    outer_tf: Option<String>,
    instrument: Option<&str>,
    lag: Option<usize>,
    discard: Option<usize>,
    weight: Option<&str>,
    initial: Option<&str>,
    controller: Option<&str>,
    windows: Vec<String>,
) -> PyResult<String> {
    let req = request(
        mode, inner, outer, inner_tf, outer_tf, instrument, lag, discard, weight, initial,
        controller, windows, None, None,
    )?;
    let t = floats(&time_s);
    let data: [Vec<f64>; 12] = std::array::from_fn(|i| floats(&columns[i]));
    py.detach(|| {
        let rec = vrft::signals::csv::from_columns(t, data, &label).map_err(anyhow::Error::from)?;
        let loaded = Loaded::from_signals(rec.signals, rec.warnings);
        document(&label, pipeline::prepare_loaded(&label, loaded, &req))
    })
    .map_err(|e| to_py(e, &label))
}

/// Little-endian f64 bytes to numbers.
fn floats(b: &[u8]) -> Vec<f64> {
    b.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect()
}

/// `read(path, sysid, instance)`: `(ts, {"time_s": bytes, channel: bytes, ...}, warnings)`, the
/// canonical signals on their uniform grid as little-endian f64 bytes.
#[pyfunction]
#[pyo3(signature = (path, sysid=None, instance=None))]
fn read<'py>(
    py: Python<'py>,
    path: PathBuf,
    sysid: Option<u8>,
    instance: Option<u8>,
) -> PyResult<(f64, Bound<'py, PyDict>, Vec<String>)> {
    let opts = ReadOptions {
        sysid,
        instance,
        ..Default::default()
    };
    let loaded = py
        .detach(|| pipeline::load(&path, &[], None, &opts))
        .map_err(|e| to_py(e, &path))?;
    let s: &Signals = &loaded.signals;
    let d = PyDict::new(py);
    let bytes = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    d.set_item("time_s", PyBytes::new(py, &bytes(&s.time_s)))?;
    for c in Channel::ALL {
        d.set_item(c.name(), PyBytes::new(py, &bytes(&s.data[c.index()])))?;
    }
    let warnings = loaded.warnings.iter().map(|w| w.to_string()).collect();
    Ok((s.ts, d, warnings))
}

/// The canonical channel names, in CSV order after `time_s`.
#[pyfunction]
fn channels() -> Vec<&'static str> {
    Channel::ALL.iter().map(|c| c.name()).collect()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("NativeError", m.py().get_type::<NativeError>())?;
    m.add_function(wrap_pyfunction!(tune, m)?)?;
    m.add_function(wrap_pyfunction!(tune_signals, m)?)?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(channels, m)?)?;
    Ok(())
}
