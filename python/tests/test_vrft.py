"""The Python package against the CLI: the same documents to the last digit, the CSV's numbers,
errors as exceptions with the CLI's message and offset, and threads tuning in parallel."""

import json
import threading
import time

import numpy as np
import pytest

import vrft
from conftest import ROOT, run_vrft

FIXTURES = ROOT / "fixtures"


def cli_tune(path, *flags):
    """The CLI's document, or None where the safety gate refuses (exit 1, nothing written)."""
    p = run_vrft("tune", path, "--format", "json", "-q", *flags)
    if p.returncode == 0:
        return json.loads(p.stdout)
    assert p.returncode == 1 and "safety check" in p.stderr, p.stderr
    return None


def py_tune(path, **kw):
    """What vrft.tune returns, or None where it raises UnsafeGains (checked against the
    document allow_unsafe=True returns: the same but for checks.allow_unsafe)."""
    try:
        return vrft.tune(path, **kw)
    except vrft.UnsafeGains as e:
        allowed = vrft.tune(path, allow_unsafe=True, **kw)
        assert allowed["checks"]["allow_unsafe"] is True and e.document["checks"]["allow_unsafe"] is False
        e.document["checks"]["allow_unsafe"] = True
        assert e.document == allowed
        return None


@pytest.mark.parametrize("ext", ["csv", "ulg", "bin", "tlog", "mcap"])
def test_tune_equals_the_cli_json(flights, ext):
    assert py_tune(flights[ext]) == cli_tune(flights[ext])


@pytest.mark.parametrize("name", ["id_prbs.csv", "id_chirp.csv"])
def test_tune_equals_the_cli_on_the_committed_fixtures_with_options(name):
    f = FIXTURES / name
    assert py_tune(f, mode="siso") == cli_tune(f, "--siso")
    got = py_tune(str(f), inner="25,0.5", outer="8,0.8", discard=30, lag=8)
    assert got == cli_tune(f, "--inner", "25,0.5", "--outer", "8,0.8", "--discard", "30", "--lag", "8")
    got = py_tune(f, candidates="inner-omega=20,30;outer-zeta=0.7", cross_terms="all", initial="zero")
    assert got == cli_tune(f, "--candidates", "inner-omega=20,30;outer-zeta=0.7", "--cross-terms", "all", "--initial", "zero")


@pytest.mark.parametrize("name", ["id_prbs.csv", "id_chirp.csv"])
def test_a_refused_tune_raises_with_the_checks_and_allow_unsafe_returns_the_cli_document(name):
    f = FIXTURES / name
    flags = ["--inner", "25,0.5", "--outer", "8,0.8"]
    assert cli_tune(f, *flags) is None  # the CLI refuses these (negative K_D, gain margin)
    p = run_vrft("tune", f, "--format", "json", "-q", *flags)
    with pytest.raises(vrft.UnsafeGains) as e:
        vrft.tune(f, inner="25,0.5", outer="8,0.8")
    assert isinstance(e.value, vrft.VrftError) and e.value.path == str(f)
    # the CLI's reasons, in the Python words (no file is written, allow_unsafe instead of the flag)
    cli_reasons = p.stderr.split("so nothing was written:\n", 1)[1].rsplit("; --allow-unsafe", 1)[0]
    py_reasons = e.value.message.split("so vrft.tune returns none:\n", 1)[1].rsplit("; allow_unsafe=True", 1)[0]
    assert py_reasons == cli_reasons
    doc = e.value.document
    assert doc["checks"]["fly"] is False and doc["checks"]["allow_unsafe"] is False
    assert len(e.value.failed) == len(doc["checks"]["failed"]) >= 1
    assert all(f"  - {c}" in cli_reasons for c in e.value.failed)
    allowed = vrft.tune(f, inner="25,0.5", outer="8,0.8", allow_unsafe=True)
    assert allowed == cli_tune(f, *flags, "--allow-unsafe")
    assert allowed["checks"]["failed"] == doc["checks"]["failed"]


def test_read_returns_the_csv_numbers():
    f = FIXTURES / "id_prbs.csv"
    s = vrft.read(f)
    with open(f) as fh:
        header = next(l for l in fh if not l.startswith("#")).strip().split(",")
    table = np.loadtxt(f, delimiter=",", comments="#", skiprows=1)
    assert list(s) == ["time_s", *vrft.CHANNELS, *vrft.YAW_CHANNELS] == header
    for i, name in enumerate(header):
        np.testing.assert_array_equal(s[name], table[:, i], err_msg=name)


def test_tune_of_signals_in_memory_equals_tune_of_the_file(flights):
    s = vrft.read(flights["csv"])
    assert vrft.tune(s) == vrft.tune(flights["csv"])
    pd = pytest.importorskip("pandas")
    assert vrft.tune(pd.DataFrame(s)) == vrft.tune(flights["csv"])


def test_errors_are_exceptions_with_the_message_and_offset(tmp_path):
    bad = tmp_path / "cut.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35\x01junk")
    with pytest.raises(vrft.VrftError) as e:
        vrft.tune(bad)
    p = run_vrft("tune", bad)
    assert p.returncode == 1
    assert p.stderr.strip() == "error: " + e.value.message
    assert e.value.offset == 12 and e.value.path == str(bad)
    with pytest.raises(vrft.VrftError, match="cannot read"):
        vrft.read(tmp_path / "absent.csv")
    with pytest.raises(vrft.VrftError, match="mode=\"both\": expected one of mimo, siso"):
        vrft.tune(bad, mode="both")
    s = vrft.read(FIXTURES / "id_prbs.csv")
    s["roll"][5] = np.nan
    with pytest.raises(vrft.VrftError, match="column `roll` row 5"):
        vrft.tune(s)


def _repeat(call, arg, n):
    for _ in range(n):
        call(arg)


def _tune_n(path, n):
    _repeat(lambda f: vrft.tune(f, allow_unsafe=True), path, n)


def test_two_threads_tune_two_logs_faster_than_one_after_the_other(flights, monkeypatch):
    # one thread per tune (VRFT_THREADS=1): otherwise each tune already spreads its candidates
    # over both cores and two Python threads have no core left to gain
    monkeypatch.setenv("VRFT_THREADS", "1")
    a, b = flights["ulg"], flights["mcap"]
    t0 = time.perf_counter()
    _tune_n(a, 1)
    one = time.perf_counter() - t0
    n = max(1, int(0.6 / max(one, 1e-3)))  # about 0.6 s of work per log
    ratios = []
    for _ in range(3):
        t0 = time.perf_counter()
        _tune_n(a, n)
        _tune_n(b, n)
        serial = time.perf_counter() - t0
        threads = [threading.Thread(target=_tune_n, args=(p, n)) for p in (a, b)]
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        ratios.append((time.perf_counter() - t0) / serial)
    # two cores: ideal 0.5; a held GIL gives 1.0 or more. Best of three against a generous 0.85.
    print(f"parallel/serial wall time ratios: {ratios}")
    assert min(ratios) < 0.85, ratios


def _spin(done):
    """Python loop iterations per second until the event ``done`` is set (needs the GIL)."""
    count, t0 = 0, time.perf_counter()
    while not done.is_set():
        count += 1
    return count / (time.perf_counter() - t0)


def _then_set(done, call, arg, n):
    _repeat(call, arg, n)
    done.set()


CALLS = {
    "tune": (lambda f: vrft.tune(f, allow_unsafe=True), "flights", "ulg"),
    "eval": (vrft.eval, "doublet_flights", "bin"),
    "inspect": (vrft.inspect, "flights", "mcap"),
    "validate": (vrft.validate, None, FIXTURES / "id_prbs.mimo.json"),
}


@pytest.mark.parametrize("name", sorted(CALLS))
def test_python_runs_while_a_call_works(name, request):
    """The GIL is released while the call works: a Python loop in this thread keeps most of its
    pace while another thread runs the call (a held GIL stops it until the call returns). A
    ratio of paces, so a loaded machine slows both alike."""
    call, fixture, arg = CALLS[name]
    arg = arg if fixture is None else request.getfixturevalue(fixture)[arg]
    t0 = time.perf_counter()
    call(arg)
    n = max(1, int(0.5 / max(time.perf_counter() - t0, 1e-3)))  # about 0.5 s of calls
    shares = []
    for _ in range(3):
        alone = threading.Event()
        threading.Timer(0.3, alone.set).start()
        pace_alone = _spin(alone)
        beside = threading.Event()
        worker = threading.Thread(target=_then_set, args=(beside, call, arg, n))
        worker.start()
        pace_beside = _spin(beside)
        worker.join()
        shares.append(pace_beside / pace_alone)
    print(f"{name}: Python's pace beside the call / alone: {shares}")
    # released: 0.6-1.2 here; a C call holding the GIL (re.match on a catastrophic pattern): 0.2-0.3
    assert max(shares) > 0.45, shares
