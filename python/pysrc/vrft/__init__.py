"""vrft from Python: closed-loop VRFT of multirotor attitude controllers from flight logs.

The Rust crate is the one implementation; these calls mirror the CLI and its JSON schema:

- ``read(path)``: the canonical signals on their uniform grid, a dict of numpy arrays with
  ``time_s`` (``pandas.DataFrame(vrft.read(path))`` is the table).
- ``tune(path_or_signals, mode="mimo", inner=None, outer=None, ...)``: the document
  ``vrft tune --format json`` writes, as a dict (equal to the CLI's to the last digit).

Errors raise :class:`VrftError` with the CLI's message, and the file and byte offset where known.
The GIL is released while a file is read and fitted, so threads tune logs in parallel.
"""

import json
import math
from os import fspath

import numpy as np

from . import _native

__all__ = ["VrftError", "read", "tune", "CHANNELS"]

#: The twelve canonical channels, in CSV order after ``time_s`` (docs/formats.md).
CHANNELS = tuple(_native.channels())


class VrftError(Exception):
    """An error of vrft: ``message`` as the CLI prints it, ``path`` and ``offset`` (bytes) where
    known, else ``None``."""

    def __init__(self, message, path=None, offset=None):
        super().__init__(message)
        self.message = message
        self.path = path
        self.offset = offset


def _call(f, *args, **kwargs):
    try:
        return f(*args, **kwargs)
    except _native.NativeError as e:
        raise VrftError(*e.args) from None


def read(path, sysid=None, instance=None):
    """The canonical signals of a log (.csv, .ulg, .bin, .tlog, .mcap) on their uniform grid:
    ``{"time_s": array, "roll": array, ...}`` (SI units, docs/formats.md); channels a log lacks
    are zeros, as ``vrft sim`` and the CSV writer have them."""
    _ts, cols, _warnings = _call(_native.read, fspath(path), sysid, instance)
    return {k: np.frombuffer(v, dtype="<f8").copy() for k, v in cols.items()}


def _columns(signals):
    """Checked little-endian columns of a signals mapping (``time_s`` and the 12 channels)."""
    missing = [c for c in ("time_s",) + CHANNELS if c not in signals]
    if missing:
        raise VrftError("signals: missing column(s) " + ", ".join(missing) + "; give time_s and every one of " + ", ".join(CHANNELS))
    cols = {}
    n = len(signals["time_s"])
    for name in ("time_s",) + CHANNELS:
        a = np.asarray(signals[name], dtype=np.float64)
        if a.ndim != 1 or len(a) != n:
            raise VrftError(f"signals: column `{name}` has shape {a.shape}; every column must be 1-D and as long as time_s ({n})")
        bad = np.flatnonzero(~np.isfinite(a))
        if len(bad):
            raise VrftError(f"signals: column `{name}` row {bad[0]}: {a[bad[0]]} is not a finite number; fill or cut the gap before tuning")
        cols[name] = a.astype("<f8").tobytes()
    t = np.asarray(signals["time_s"], dtype=np.float64)
    step = np.flatnonzero(np.diff(t) <= 0)
    if len(step):
        i = step[0] + 1
        raise VrftError(f"signals: time_s row {i}: time goes from {t[i - 1]} s to {t[i]} s; rows must be in increasing time order")
    return cols


def tune(path_or_signals, mode="mimo", inner=None, outer=None, *, inner_tf=None, outer_tf=None,
         instrument=None, lag=None, discard=None, weight=None, initial=None, controller=None,
         windows=(), sysid=None, instance=None):
    """Tune the cascade from an identification flight: a log path, or a signals mapping (what
    :func:`read` returns, or a DataFrame with those columns). Keywords are the CLI's flags
    (``inner="20,0.4"``, ``windows=["roll:2:12"]``, ``instrument="setpoint"``; ``None`` = the
    CLI's default). Returns the ``vrft tune --format json`` document as a dict."""
    common = dict(mode=mode, inner=inner, outer=outer, inner_tf=inner_tf, outer_tf=outer_tf,
                  instrument=instrument, lag=lag, discard=discard, weight=weight,
                  initial=initial, controller=controller, windows=list(windows))
    if isinstance(path_or_signals, (str, bytes)) or hasattr(path_or_signals, "__fspath__"):
        text = _call(_native.tune, fspath(path_or_signals), sysid=sysid, instance=instance, **common)
    else:
        cols = _columns(path_or_signals)
        text = _call(_native.tune_signals, cols["time_s"], [cols[c] for c in CHANNELS],
                     "<signals>", **common)
    return json.loads(text)
