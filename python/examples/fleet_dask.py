"""A fleet on Dask: ``vrft.tune`` mapped over many logs with ``dask.bag``, one row per log
(the identified plant, the gains and the diagnostics, or the error) written as Parquet. A log
whose gains the safety gate refuses is an ``unsafe`` row: its plant and diagnostics, the gate's
message, and no gains (as ``vrft batch``, refused gains are never a result).

    python fleet_dask.py OUT.parquet LOG [LOG ...]

``tune_row`` is a plain function of one path, so the same map runs unchanged on a remote Dask
cluster (``dask.distributed.Client("tcp://scheduler:8786")``), Ray (``ray.data`` ``map``) or
Spark (``rdd.map``) over paths the engine resolves (fetch object-storage logs to a local file
first, e.g. with ``fsspec.open_local``). No scheduler of vrft's own.
"""

import json
import sys

import dask.bag as db
import pandas as pd

import vrft


def tune_row(path, **options):
    """One log's row: file, status (``ok``, ``unsafe`` or ``error``), the plant and gains as
    JSON text, or the error."""
    try:
        doc = vrft.tune(path, **options)
    except vrft.UnsafeGains as e:
        return {"file": str(path), "status": "unsafe", "error": e.message, "offset": None,
                "plant": json.dumps(e.document.get("plant")), "gains": None,
                "condition": e.document["diagnostics"]["condition"]}
    except vrft.VrftError as e:
        return {"file": str(path), "status": "error", "error": e.message, "offset": e.offset,
                "plant": None, "gains": None, "condition": None}
    return {"file": str(path), "status": "ok", "error": None, "offset": None,
            "plant": json.dumps(doc.get("plant")), "gains": json.dumps(doc["gains"]),
            "condition": doc["diagnostics"]["condition"]}


def fleet(paths, out, scheduler="threads", **options):
    """Tunes every log on Dask and writes the table to ``out`` (Parquet); returns it."""
    bag = db.from_sequence(list(paths), npartitions=max(1, len(paths)))
    rows = bag.map(tune_row, **options).compute(scheduler=scheduler)
    table = pd.DataFrame(rows)
    table.to_parquet(out, index=False)
    return table


if __name__ == "__main__":
    print(fleet(sys.argv[2:], sys.argv[1]).to_string())
