"""`vrft.tune`'s yaw keywords: a flight without yaw excitation tunes no yaw by default, and
``yaw=True`` on it fails with the CLI's message (as ``--axes roll,pitch,yaw``)."""

import os

import pytest

import vrft

HERE = os.path.dirname(os.path.abspath(__file__))
FIXTURE = os.path.join(HERE, "..", "..", "fixtures", "id_prbs.csv")


def test_default_tune_has_no_yaw_without_yaw_excitation():
    doc = vrft.tune(FIXTURE, inner="20,0.4", outer="10,0.7", allow_unsafe=True)
    assert "yaw" not in doc["gains"] or doc["gains"]["yaw"] is None


def test_yaw_true_without_yaw_excitation_raises():
    with pytest.raises(Exception) as e:
        vrft.tune(FIXTURE, inner="20,0.4", outer="10,0.7", yaw=True, allow_unsafe=True)
    assert "yaw" in str(e.value)
