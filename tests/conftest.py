from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before pydivsufsort loads: see mocapdb/cli.py

import pytest

import mocapdb

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(Path(__file__).parent))  # tests/factories.py


def pytest_report_header(config):
    return f"real data: {DATA} ({'present' if DATA.is_dir() else 'MISSING'})"


@pytest.fixture
def sigint_raises():
    """SIGINT raises KeyboardInterrupt in this process during the test, as it does in a
    terminal: a runner that starts the suite in the background leaves it ignored."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.fixture
def con():
    c = mocapdb.connect()
    yield c
    c.close()


@pytest.fixture(scope="session")
def data_dir() -> Path:
    # The real corpus is part of the test contract (CI has it beside the clone): a missing
    # folder is an error, not a skip, so that no real-data test passes vacuously.
    assert DATA.is_dir(), f"real data folder {DATA} is missing"
    return DATA


@pytest.fixture(scope="session")
def real_db(tmp_path_factory, data_dir):
    """Every AMC clip of the shared corpus (HDM05 and CMU: 392 clips, one DOF layout) ingested
    once into a file database (read-only use); the BVH trials are tests/test_formats.py's."""
    from mocapdb.pipeline.ingest import ingest

    path = tmp_path_factory.mktemp("real") / "corpus.duckdb"
    c = mocapdb.connect(path)
    report = ingest(c, [data_dir / "hdm05", data_dir / "cmu"])
    c.close()
    assert report.ok, report.failed
    return path


@pytest.fixture
def kinematics_calls(monkeypatch):
    """A list that grows by one at each forward kinematics call the feature code makes (the
    portable representation's cost), for tests that count them."""
    from mocapdb.kernels import features as features_module

    calls = []
    fk = features_module.forward_kinematics
    monkeypatch.setattr(features_module, "forward_kinematics", lambda *a: calls.append(1) or fk(*a))
    return calls


def copy_db(src, folder):
    """A writable copy of a database file and its folders (frames, models), as a user would
    copy them: the copy finds its own folders through the paths recorded relative to it."""
    import shutil

    folder.mkdir(parents=True, exist_ok=True)
    dst = folder / src.name
    shutil.copy(src, dst)
    for side in src.parent.glob(src.name + ".*"):
        if side.is_dir():
            shutil.copytree(side, folder / side.name)
    return dst
