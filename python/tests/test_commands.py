"""vrft.inspect, vrft.eval and vrft.validate against the CLI's --format json: the same documents
to the last digit on the committed fixtures and on simulated logs in every format, the same
errors, and UnsafeGains where `vrft validate` exits 1."""

import json

import pytest

import vrft
from conftest import ROOT, run_vrft

FIXTURES = ROOT / "fixtures"
FORMATS = ["csv", "ulg", "bin", "tlog", "mcap"]


def cli_json(*args):
    """The JSON document the CLI prints (exit 0)."""
    p = run_vrft(*args, "--format", "json", "-q")
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


@pytest.mark.parametrize("ext", FORMATS)
def test_inspect_equals_the_cli_json(flights, doublet_flights, ext):
    for f in (flights[ext], doublet_flights[ext]):
        assert vrft.inspect(f) == cli_json("inspect", f)
    assert vrft.inspect(str(flights[ext]), instance=0) == cli_json("inspect", flights[ext], "--instance", "0")


@pytest.mark.parametrize("name", ["id_prbs.csv", "id_chirp.csv", "doublet_baseline.csv"])
def test_inspect_equals_the_cli_on_the_committed_fixtures(name):
    doc = vrft.inspect(FIXTURES / name)
    assert doc == cli_json("inspect", FIXTURES / name)
    assert doc["format"] == "csv" and [s["name"] for s in doc["signals"]] == list(
        vrft.CHANNELS + vrft.YAW_CHANNELS)


@pytest.mark.parametrize("ext", FORMATS)
def test_eval_equals_the_cli_json(doublet_flights, ext):
    f = doublet_flights[ext]
    doc = vrft.eval(f)
    assert doc == cli_json("eval", f)
    assert [a["axis"] for a in doc["axes"]] == ["roll", "pitch"]
    got = vrft.eval(f, outer="8,0.8", tail=0.2, windows=["roll:12:12.42"])
    assert got == cli_json("eval", f, "--outer", "8,0.8", "--tail", "0.2", "--window", "roll:12:12.42")


def test_eval_equals_the_cli_on_the_committed_fixture_with_the_flying_gains(tmp_path):
    f = FIXTURES / "doublet_baseline.csv"
    assert vrft.eval(f) == cli_json("eval", f)
    gains = FIXTURES / "id_prbs.mimo.json"
    doc = vrft.eval(f, gains=gains, outer_tf="0,0.02,0.02/1,-1.8,0.84")
    assert doc == cli_json("eval", f, "--gains", gains, "--outer-tf", "0,0.02,0.02/1,-1.8,0.84")
    assert doc["controller"]["source"] == f"--gains {gains}"


def test_eval_errors_are_the_cli_messages(flights, tmp_path):
    for args, kw in [
        ([flights["ulg"]], {}),  # a PRBS flight: no doublets to score
        ([flights["csv"], "--tail=-1"], dict(tail=-1)),
        ([flights["csv"], "--outer", "10"], dict(outer="10")),
    ]:
        p = run_vrft("eval", *args)
        assert p.returncode == 1
        with pytest.raises(vrft.VrftError) as e:
            vrft.eval(args[0], **kw)
        assert p.stderr.strip() == "error: " + e.value.message
    bad = tmp_path / "cut.bin"
    bad.write_bytes(b"\xa3\x95\x80\x80junk")
    with pytest.raises(vrft.VrftError) as e:
        vrft.eval(bad)
    assert run_vrft("eval", bad).stderr.strip() == "error: " + e.value.message
    assert e.value.path == str(bad)


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """A gains file vrft tune wrote (the committed PRBS fixture's MIMO document)."""
    d = tmp_path_factory.mktemp("gains")
    f = d / "prbs_mimo.json"
    f.write_text((FIXTURES / "id_prbs.mimo.json").read_text())
    return f


def test_validate_equals_the_cli_json(tuned, tmp_path):
    rows = vrft.validate(tuned)
    assert rows == cli_json("validate", tuned)
    assert [r["label"] for r in rows] == ["baseline", "prbs_mimo"] and all(r["passed"] for r in rows)
    got = vrft.validate([tuned, str(tuned)], inner="25,0.5", outer="9,0.7", seed=3, controller="px4", tail=0.1)
    want = cli_json("validate", tuned, tuned, "--inner", "25,0.5", "--outer", "9,0.7", "--seed", "3",
                    "--controller", "px4", "--tail", "0.1")
    assert got == want and got[2]["tail_s"] == 0.1


def test_validate_of_a_tune_document_in_memory_equals_the_cli_on_its_file(tmp_path):
    doc = vrft.tune(FIXTURES / "id_chirp.csv", mode="siso")
    f = tmp_path / "gains1.json"  # a dict's row is labelled by its place: gains1
    f.write_text(json.dumps(doc))
    assert vrft.validate(doc) == cli_json("validate", f)


def test_a_failed_validation_raises_unsafe_gains_with_the_cli_rows_and_message(tmp_path):
    doc = json.loads((FIXTURES / "id_prbs.mimo.json").read_text())
    doc["gains"]["inner_p"] = [[20 * x for x in row] for row in doc["gains"]["inner_p"]]
    f = tmp_path / "gains2.json"
    f.write_text(json.dumps(doc))
    p = run_vrft("validate", FIXTURES / "id_prbs.mimo.json", f, "--format", "json", "-q")
    assert p.returncode == 1
    with pytest.raises(vrft.UnsafeGains) as e:
        vrft.validate([FIXTURES / "id_prbs.mimo.json", doc])
    assert e.value.document == json.loads(p.stdout)
    assert p.stderr.strip() == "error: " + e.value.message
    assert not e.value.document[2]["passed"] and e.value.failed
    assert all(line.startswith("gains2: ") and f"\n  {line}" in e.value.message for line in e.value.failed)


def test_validate_errors_are_the_cli_messages(tmp_path):
    absent = tmp_path / "absent.json"
    p = run_vrft("validate", absent)
    with pytest.raises(vrft.VrftError) as e:
        vrft.validate(absent)
    assert p.returncode == 1 and p.stderr.strip() == "error: " + e.value.message
    with pytest.raises(vrft.VrftError, match="--tail 9: must be between 0 and"):
        vrft.validate(FIXTURES / "id_prbs.mimo.json", tail=9)
    with pytest.raises(vrft.VrftError, match='controller="pid": expected one of px4, ardupilot'):
        vrft.validate(FIXTURES / "id_prbs.mimo.json", controller="pid")
    with pytest.raises(vrft.VrftError, match="gains1"):
        vrft.validate({"gains": {"inner_p": 1}})
