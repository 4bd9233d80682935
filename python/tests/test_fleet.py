"""The Dask fleet example on a local scheduler: one row per log, the good ones equal to
``vrft.tune`` (an ``unsafe`` row, without gains, where it raises UnsafeGains), the corrupt one
an error row."""

import json
import pathlib
import sys

import pytest

pytest.importorskip("dask")
pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "examples"))
import fleet_dask  # noqa: E402

import vrft  # noqa: E402


def test_the_fleet_example_writes_one_row_per_log(flights, tmp_path):
    bad = tmp_path / "cut.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35\x01junk")
    paths = [str(p) for p in flights.values()] + [str(bad)]
    out = tmp_path / "fleet.parquet"
    fleet_dask.fleet(paths, out)
    table = pd.read_parquet(out)
    assert list(table["file"]) == paths
    assert list(table["status"])[5] == "error"
    for p, row in zip(paths[:5], table.itertuples()):
        try:
            doc = vrft.tune(p)
            assert row.status == "ok" and json.loads(row.gains) == doc["gains"]
        except vrft.UnsafeGains as e:  # refused gains are never a result: the plant stays
            assert row.status == "unsafe" and pd.isna(row.gains) and row.error == e.message
            doc = e.document
        assert json.loads(row.plant) == doc.get("plant")
        assert row.condition == doc["diagnostics"]["condition"]
    assert table["offset"].iloc[5] == 12
    assert "at byte 12" in table["error"].iloc[5]
