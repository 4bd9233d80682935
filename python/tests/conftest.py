"""Fixtures: flights simulated by the project's own ``vrft sim`` (the binary of the root crate,
``$VRFT_BIN`` or ``target/release/vrft``), and the committed ``fixtures/`` CSVs."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
VRFT = os.environ.get("VRFT_BIN", str(ROOT / "target" / "release" / "vrft"))


def run_vrft(*args):
    """Runs the CLI; returns the completed process."""
    return subprocess.run([VRFT, *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="session")
def flights(tmp_path_factory):
    """A PRBS identification flight in every format vrft writes, seeds 1..5."""
    return _simulate(tmp_path_factory.mktemp("flights"), "prbs", "--duration", "12")


@pytest.fixture(scope="session")
def doublet_flights(tmp_path_factory):
    """A doublet flight (the baseline flying) in every format vrft writes, seeds 1..5."""
    return _simulate(tmp_path_factory.mktemp("doublets"), "doublet")


def _simulate(d, experiment, *flags):
    out = {}
    for seed, ext in enumerate(["csv", "ulg", "bin", "tlog", "mcap"], start=1):
        f = d / f"flight{seed}.{ext}"
        p = run_vrft("sim", "--experiment", experiment, *flags, "--seed", seed, "-q", "-o", f)
        assert p.returncode == 0, p.stderr
        out[ext] = f
    return out
