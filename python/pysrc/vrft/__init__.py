"""vrft from Python: closed-loop VRFT of multirotor attitude controllers from flight logs.

The Rust crate is the one implementation; these calls mirror the CLI, its flags (as keywords)
and its JSON schema (docs/report-schema.md), each returning what ``--format json`` prints:

- ``inspect(path)``: what a log holds (``vrft inspect``).
- ``read(path)``: the canonical signals on their uniform grid, a dict of numpy arrays with
  ``time_s`` (``pandas.DataFrame(vrft.read(path))`` is the table).
- ``tune(path_or_signals, mode="mimo", inner=None, outer=None, ...)``: the tune document
  (``vrft tune``); raises :class:`UnsafeGains` when the safety gate refuses, unless
  ``allow_unsafe=True``.
- ``eval(path, outer=None, ...)``: the scores of the flight's manoeuvres (``vrft eval``).
- ``validate(gains, ...)``: the simulated flights of the baseline and each gain set
  (``vrft validate``); raises :class:`UnsafeGains` when a set fails a check.

Errors raise :class:`VrftError` with the CLI's message, and the file and byte offset where known.
The GIL is released while a file is read, fitted or flown, so threads work in parallel.
"""

import json
from os import fspath

import numpy as np

from . import _native

__all__ = ["VrftError", "UnsafeGains", "inspect", "read", "tune", "eval", "validate", "CHANNELS", "YAW_CHANNELS"]

#: The twelve canonical channels, in CSV order after ``time_s`` (docs/formats.md).
CHANNELS = tuple(_native.channels())
# the optional yaw columns, read and written when a log has them
YAW_CHANNELS = tuple(_native.yaw_channels())


class VrftError(Exception):
    """An error of vrft: ``message`` as the CLI prints it, ``path`` and ``offset`` (bytes) where
    known, else ``None``."""

    def __init__(self, message, path=None, offset=None):
        super().__init__(message)
        self.message = message
        self.path = path
        self.offset = offset


class UnsafeGains(VrftError):
    """Gains vrft judges unsafe to fly, where the CLI exits 1: ``tune`` when the safety gate
    refuses (``document`` is the tune document, ``checks.fly`` false; ``allow_unsafe=True``
    returns it instead), ``validate`` when a gain set fails its simulated flight (``document``
    is the list of rows). ``failed`` lists the failed checks, one line each."""

    def __init__(self, message, path=None, document=None, failed=()):
        super().__init__(message, path, None)
        self.document = document
        self.failed = list(failed)


def _call(f, *args, **kwargs):
    try:
        return f(*args, **kwargs)
    except _native.NativeError as e:
        raise VrftError(*e.args) from None


def _path(p):
    return p if isinstance(p, str) else fspath(p)


def inspect(path, *, sysid=None, instance=None):
    """What a log holds: format, vehicle and flight state, span, streams with counts and rates,
    the canonical channels with their sources, parameters, markers and warnings. Returns the
    ``vrft inspect --format json`` document as a dict."""
    return json.loads(_call(_native.inspect, _path(path), dict(sysid=sysid, instance=instance)))


def read(path, sysid=None, instance=None):
    """The canonical signals of a log (.csv, .ulg, .bin, .tlog, .mcap) on their uniform grid:
    ``{"time_s": array, "roll": array, ...}`` (SI units, docs/formats.md); channels a log lacks
    are zeros, as ``vrft sim`` and the CSV writer have them."""
    _ts, cols, _warnings = _call(_native.read, _path(path), dict(sysid=sysid, instance=instance))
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
         windows=(), candidates=None, baseline=None, cross_terms=None, sysid=None,
         instance=None, yaw=None, yaw_inner=None, yaw_outer=None, allow_unsafe=False):
    """Tune the cascade from an identification flight: a log path, or a signals mapping (what
    :func:`read` returns, or a DataFrame with those columns). Keywords are the CLI's flags
    (``inner="20,0.4"``, ``windows=["roll:2:12"]``, ``instrument="setpoint"``,
    ``baseline=path``; ``None`` = the CLI's default; ``yaw=True`` tunes yaw or fails,
    ``yaw=False`` never, ``None`` when the log excites it, as ``--axes``; ``yaw_inner`` /
    ``yaw_outer`` as ``--yaw-inner`` / ``--yaw-outer``). Returns the ``vrft tune --format json``
    document as a dict. When the gains fail a safety check, raises :class:`UnsafeGains` (with
    the document and the checks), unless ``allow_unsafe=True`` (as ``--allow-unsafe``: the
    document is returned, ``checks.allow_unsafe`` true)."""
    kw = dict(mode=mode, inner=inner, outer=outer, inner_tf=inner_tf, outer_tf=outer_tf,
              instrument=instrument, lag=lag, discard=discard, weight=weight, initial=initial,
              controller=controller, windows=list(windows), candidates=candidates,
              baseline=None if baseline is None else _path(baseline), cross_terms=cross_terms,
              yaw=yaw, yaw_inner=yaw_inner, yaw_outer=yaw_outer, allow_unsafe=bool(allow_unsafe))
    if isinstance(path_or_signals, (str, bytes)) or hasattr(path_or_signals, "__fspath__"):
        label = fspath(path_or_signals)
        if isinstance(label, bytes):
            label = label.decode()
        kw.update(sysid=sysid, instance=instance)
        text, failed, refusal = _call(_native.tune, label, kw)
    else:
        if sysid is not None or instance is not None:
            raise VrftError("sysid and instance select what is read from a log; signals in memory have none")
        cols = _columns(path_or_signals)
        label = "<signals>"
        text, failed, refusal = _call(_native.tune_signals, cols["time_s"],
                                      [cols[c] for c in CHANNELS], label, kw)
    doc = json.loads(text)
    if refusal is not None:
        raise UnsafeGains(refusal, label, doc, failed)
    return doc


def eval(path, *, outer=None, outer_tf=None, yaw_outer=None, tail=None, gains=None, windows=(),
         sysid=None, instance=None):
    """Score the doublets, pulses and 3-2-1-1s of a flight (or the ``windows`` given,
    ``[roll:|pitch:]START:END``) with J_M and J_r against the outer model (``outer="10,0.7"``
    or ``outer_tf``; yaw set-point manoeuvres against ``yaw_outer="2,0.8"``), ``tail`` seconds
    added after each; ``gains``: the ``vrft tune`` JSON of the controller that flew, when the
    log does not say. Returns the ``vrft eval --format json`` document as a dict."""
    kw = dict(outer=outer, outer_tf=outer_tf, yaw_outer=yaw_outer,
              tail=None if tail is None else float(tail),
              gains=None if gains is None else _path(gains), windows=list(windows),
              sysid=sysid, instance=instance)
    return json.loads(_call(_native.eval, _path(path), kw))


def _gain_sets(gains):
    """``(path, None)`` for a file, ``(label, json text)`` for a tune document in memory."""
    if isinstance(gains, (str, bytes, dict)) or hasattr(gains, "__fspath__"):
        gains = [gains]
    sets = []
    for i, g in enumerate(gains, start=1):
        if isinstance(g, dict):
            sets.append((f"gains{i}", json.dumps(g)))
        else:
            p = fspath(g)
            sets.append((p.decode() if isinstance(p, bytes) else p, None))
    return sets


def validate(gains, *, vehicle=None, inner=None, outer=None, yaw_inner=None, yaw_outer=None,
             yaw=None, seed=None, controller=None, tail=None):
    """Fly the simulated doublets with the baseline and each gain set (a path to the JSON
    ``vrft tune`` writes, a tune document as a dict, or a list of them; a file's row is
    labelled by its stem, a dict's ``gainsN`` by its place), each in its controller form (or
    ``controller``), and judge each flight. Returns the ``vrft validate --format json`` rows
    (the baseline first) as a list of dicts; raises :class:`UnsafeGains` (``document``: the
    rows) when a gain set fails a check, where the CLI exits 1. The yaw doublet follows roll
    and pitch (``yaw=False``: ``--no-yaw``), scored against ``yaw_inner`` and ``yaw_outer``."""
    kw = dict(vehicle=None if vehicle is None else _path(vehicle), inner=inner, outer=outer,
              yaw_inner=yaw_inner, yaw_outer=yaw_outer,
              yaw=None if yaw is None else bool(yaw), seed=seed, controller=controller,
              tail=None if tail is None else float(tail))
    text, failure, failed = _call(_native.validate, _gain_sets(gains), kw)
    rows = json.loads(text)
    if failure is not None:
        raise UnsafeGains(failure, None, rows, failed)
    return rows
