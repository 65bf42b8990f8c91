"""The scheduled job: idempotent, resumable after kill -9, one run at a time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import mocapdb


def job_cmd(data_dir, db):
    return [
        sys.executable,
        "-m",
        "mocapdb",
        "run",
        str(data_dir / "cmu"),
        "--db",
        str(db),
        "--model",
        "cmu",
        "--labels",
        str(data_dir / "cmu" / "labels.csv"),
        "--label-column",
        "category",
        "--labels-source",
        "cmu",
        "-q",
    ]


def job_counts(db):
    con = mocapdb.connect(db)
    try:
        return con.execute("""
            SELECT (SELECT count(*) FROM clips), (SELECT count(*) FROM predictions),
                   (SELECT count(DISTINCT clip_id) FROM predictions),
                   (SELECT count(*) FROM motion_strings WHERE level = 12),
                   (SELECT count(*) FROM neighbors), (SELECT count(*) FROM models),
                   (SELECT max(len(texts)) FROM subclip_index WHERE name = 'clip_ids'),
                   (SELECT count(DISTINCT clip_id) FROM segments)
                       = (SELECT count(*) FROM clips WHERE n_frames / fps > 10)
        """).fetchall()[0]
    finally:
        con.close()


def test_kill_minus_9_then_rerun_completes(data_dir, tmp_path):
    db = tmp_path / "job.duckdb"
    states = []
    for delay in (2.0, 9.0):
        proc = subprocess.Popen(
            job_cmd(data_dir, db), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        time.sleep(delay)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        states.append(job_counts(db))  # the database opens after every kill
    assert states[0] != (105, 105, 105, 105, 1050, 2, 105, True), (
        "the first kill landed after the end"
    )
    done = subprocess.run(job_cmd(data_dir, db), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    # 105 clips (36 labelled + 69 extra), each predicted once, one string, 10 neighbours;
    # two models: the classifier and its range classifier for segmentation.
    assert job_counts(db) == (105, 105, 105, 105, 1050, 2, 105, True)
    again = subprocess.run(job_cmd(data_dir, db), capture_output=True, text=True)
    assert again.returncode == 0
    assert "ingested 0, replaced 0, unchanged 105" in again.stdout
    assert (
        "encode: nothing new; label: nothing new; neighbors: up to date; sub-clip index: up to date"
        in again.stdout
    )
    con = mocapdb.connect(db)
    long = con.execute("SELECT count(*) FROM clips WHERE n_frames / fps > 10").fetchall()[0][0]
    assert long > 0  # the mixed CMU clips (13_30, 14_06, ...) were segmented
    gaps = con.execute("""
        SELECT count(*) FROM (SELECT clip_id, first_frame,
               lag(last_frame) OVER (PARTITION BY clip_id ORDER BY first_frame) AS prev_last
               FROM segments) WHERE prev_last IS NOT NULL AND first_frame <> prev_last + 1
    """).fetchall()[0][0]
    assert gaps == 0  # segments tile each clip
    con.close()
    assert job_counts(db) == (105, 105, 105, 105, 1050, 2, 105, True)


def test_second_concurrent_run_exits_at_once(data_dir, tmp_path):
    db = tmp_path / "job.duckdb"
    first = subprocess.Popen(
        job_cmd(data_dir, db), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        time.sleep(1.5)
        t = time.perf_counter()
        second = subprocess.run(job_cmd(data_dir, db), capture_output=True, text=True)
        assert second.returncode == 1
        assert "locked by another process" in second.stderr
        assert time.perf_counter() - t < 10
    finally:
        first.kill()
        first.wait()
