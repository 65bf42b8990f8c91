"""What every benchmark records about the machine it ran on, and how it writes its results."""

from __future__ import annotations

import json
import os
import platform
import tempfile
from importlib.metadata import version
from pathlib import Path

import numpy as np


def environment() -> dict:
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pydivsufsort": version("pydivsufsort"),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "load_average": os.getloadavg(),
    }


def hdm05_dataset(data, representations):
    """The labelled HDM05 clips of ``data`` (the shared data folder) with these feature
    representations, in memory: ingested into a temporary database that is gone after."""
    import mocapdb
    from mocapdb.pipeline.dataset import load_dataset
    from mocapdb.pipeline.ingest import ingest
    from mocapdb.pipeline.label_sets import import_labels

    with tempfile.TemporaryDirectory() as tmp:
        con = mocapdb.connect(Path(tmp) / "bench.duckdb")
        try:
            ingest(con, [Path(data) / "hdm05"])
            import_labels(con, Path(data) / "hdm05" / "labels.csv", source="hdm05")
            return load_dataset(con, sorted(representations), source="hdm05")
        finally:
            con.close()


def write_json(path, payload) -> None:
    """Write a bench's results (bench/results/ is created on first use) and say where."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2))
    print(f"wrote {path}")
