"""kill -9 of the job's driver and of one of its worker processes mid-segmentation; Ctrl-C
of an ingest on a pool and on a Dask LocalCluster.

Workers never write the database; the driver commits every few results. So whichever
process dies, the database opens, holds no partial or duplicated rows, and the next run
finishes the work (issue 11). The kills come after evidence (a step line, workers alive) and
a random further delay, not after a fixed sleep.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from linked_corpus import LABELLED, job_command, linked_corpus
from processes import kill_when, line_starting, rows_at_least, sigint_default, worker_pids

import mocapdb

# Four clips over 10 s: segmentation has several tasks for two workers.
LONG = ("14_06", "06_12", "131_02", "131_05")


def state(db):
    """What a consistent database must show; opens it (a killed job leaves it openable)."""
    con = mocapdb.connect(db, read_only=True)
    try:
        return con.execute("""
            SELECT (SELECT count(*) FROM clips),
                   -- every clip's Parquet file reads whole
                   (SELECT count(*) FROM (SELECT clip_id, count(*) AS n FROM frames
                        GROUP BY clip_id) f JOIN clips c USING (clip_id) WHERE f.n = c.n_frames),
                   (SELECT count(*) - count(DISTINCT clip_id) FROM predictions),
                   (SELECT count(DISTINCT clip_id) FROM segments),
                   -- segments tile each segmented clip: no gap, no overlap, no duplicate
                   (SELECT count(*) FROM (SELECT clip_id, first_frame,
                        lag(last_frame) OVER (PARTITION BY clip_id ORDER BY first_frame) AS prev
                        FROM segments) WHERE prev IS NOT NULL AND first_frame <> prev + 1),
                   (SELECT count(*) FROM (SELECT clip_id, max(last_frame) AS last FROM segments
                        GROUP BY clip_id) s JOIN clips c USING (clip_id)
                        WHERE s.last <> c.n_frames)
        """).fetchone()
    finally:
        con.close()


def kill_a_worker(cmd, seed=0, timeout_s=600):
    """Run ``cmd``; once its pool's workers are alive, wait a random 0-2 s and SIGKILL one.
    Returns (the job's exit code, its stderr, whether a worker was killed)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    killed = False
    try:
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None and time.monotonic() < deadline:
            workers = worker_pids(proc.pid)
            if len(workers) >= 2:
                time.sleep(random.Random(seed).uniform(0, 2.0))
                try:
                    os.kill(workers[0], signal.SIGKILL)
                    killed = True
                except ProcessLookupError:
                    pass  # the pool ended meanwhile
                break
            time.sleep(0.05)
        err = proc.stderr.read()
        return proc.wait(timeout=timeout_s), err, killed
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.slow
def test_kill_of_the_driver_then_of_a_worker_then_a_run_that_finishes(data_dir, tmp_path):
    src = linked_corpus(data_dir, tmp_path / "cmu", long=LONG)
    db = tmp_path / "job.duckdb"
    cmd = job_command(sys.executable, src, db) + ["--executor", "processes", "--workers", "2"]
    n = len(LABELLED) + len(LONG)

    # 1. The driver, while it segments (its first clip is done).
    killed, lines = kill_when(cmd, line_starting("segment: 1/"), extra_s=1.0)
    assert killed, f"the job ended before it could be killed: {lines[-3:]}"
    clips, files, dup_predictions, _, gaps, short = state(db)
    assert (clips, files, dup_predictions, gaps, short) == (n, n, 0, 0, 0)

    # 2. One worker, while the pool runs: a clear one-line error (or nothing, if the pool
    # had finished its clips), never a traceback or a half-written row.
    rc, err, worker_killed = kill_a_worker(cmd, seed=1)
    assert worker_killed
    assert "Traceback" not in err, err
    if rc != 0:
        assert "a worker process died" in err and "run the command again" in err, err
    clips, files, dup_predictions, _, gaps, short = state(db)
    assert (clips, files, dup_predictions, gaps, short) == (n, n, 0, 0, 0)

    # 3. A run that finishes: every clip labelled once, every long clip segmented.
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert state(db) == (n, n, 0, len(LONG), 0, 0)
    con = mocapdb.connect(db, read_only=True)
    assert con.execute("SELECT count(*) FROM predictions").fetchone() == (n,)
    con.close()


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("group", [True, False], ids=["ctrl-c", "driver only"])
def test_ctrl_c_of_an_ingest_on_a_pool_ends_it_and_its_workers(data_dir, tmp_path, seed, group):
    """SIGINT to the process group (Ctrl-C) or to the driver alone (timeout -s INT): the
    driver sometimes waited for ever at exit for idle workers (2 runs in 45). Workers leave
    SIGINT to the driver, which ends them on its way out."""
    db = tmp_path / "m.duckdb"
    proc = _ingest_in_its_own_group(data_dir, db, ["--workers", "2"], subprocess.DEVNULL)
    try:
        workers = _two_workers(proc, time.monotonic() + 120, "the pool never started")
        time.sleep(random.Random(seed).uniform(0, 1.5))
        with contextlib.suppress(ProcessLookupError):  # it may have ended meanwhile
            (os.killpg if group else os.kill)(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)  # a hang fails here
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    # Any exit code (0 when the ingest ended before the signal): what matters is that it
    # ended. Before the fix, 2 of these 6 runs hung past the timeout with the machine's
    # other core busy; on a quiet machine all 6 ended either way (a timing-dependent hang).
    _assert_workers_gone(workers)
    con = mocapdb.connect(db, read_only=True)
    con.close()


@pytest.mark.parametrize("phase", ["starting", "working"])
@pytest.mark.parametrize("group", [True, False], ids=["ctrl-c", "driver only"])
def test_ctrl_c_of_an_ingest_on_a_dask_local_cluster_is_one_line(data_dir, tmp_path, phase, group):
    """Before the fix, Dask's workers printed their KeyboardInterrupt tracebacks and, closed
    mid-task, their cancelled tasks and failed heartbeats; the driver printed asyncio's "Task
    exception was never retrieved" for each task of the batch; a Ctrl-C as the cluster
    started or closed left it half done (10 s more at exit, an AssertionError traceback).
    Now, as on a pool: "Aborted!" and exit 1, soon, no worker left, every clip whole or
    absent. The signal comes while the workers start, or once a batch is committed (the
    next ones under way: about 1 s of work is left on a quiet machine)."""
    pytest.importorskip("distributed")
    db = tmp_path / "m.duckdb"
    options = ["--executor", "dask", "--workers", "2"]
    proc = _ingest_in_its_own_group(data_dir, db, options, subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        workers = _two_workers(proc, deadline, "the cluster's workers never started")
        committed = rows_at_least(db, "clips", 1)
        while phase == "working" and not committed([]) and proc.poll() is None:
            assert time.monotonic() < deadline, "no clip committed"
            time.sleep(0.02)
        time.sleep(0.3 if phase == "starting" else 0.1)
        with contextlib.suppress(ProcessLookupError):  # it may have ended meanwhile
            (os.killpg if group else os.kill)(proc.pid, signal.SIGINT)
        signalled = time.monotonic()
        err = proc.communicate(timeout=60)[1]  # a hang fails here
        took = time.monotonic() - signalled
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err, err
    # Interrupted: click's one line and 1, as on a pool. Ended before the signal (a quiet
    # machine): 0, or -SIGINT for a signal that met the interpreter's own exit.
    assert (proc.returncode, lines) in [(1, ["Aborted!"]), (0, []), (-signal.SIGINT, [])], err
    # Typically 0.3-0.7 s; the bound is for a suite on two busy cores (a hang is minutes).
    assert took < 30, f"{took:.1f} s from the signal to the exit"
    _assert_workers_gone(workers)
    clips, whole = whole_clips(db)
    assert clips == whole, f"{clips - whole} of {clips} committed clips do not read whole"


def _ingest_in_its_own_group(data_dir, db, options, stderr):
    """``mocapdb ingest`` of HDM05 with ``options``, in its own process group, as a
    terminal's foreground job (a Ctrl-C reaches the group)."""
    cmd = [sys.executable, "-m", "mocapdb", "ingest", str(data_dir / "hdm05"), "--db", str(db)]
    return subprocess.Popen(
        [*cmd, *options, "-q"],
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        text=True,
        start_new_session=True,
        preexec_fn=sigint_default,  # as a terminal's foreground job takes Ctrl-C
    )


def _two_workers(proc, deadline, never) -> list[int]:
    """The pids of ``proc``'s workers once two run (or it ended first)."""
    while len(worker_pids(proc.pid)) < 2 and proc.poll() is None:
        assert time.monotonic() < deadline, never
        time.sleep(0.05)
    return worker_pids(proc.pid)


def _assert_workers_gone(workers) -> None:
    """No worker outlives its driver by more than 10 s (the pool's shutdown, or the
    exit-with-driver watch)."""
    gone = time.monotonic() + 10
    while [p for p in workers if Path(f"/proc/{p}").exists()] and time.monotonic() < gone:
        time.sleep(0.1)
    assert not [p for p in workers if Path(f"/proc/{p}").exists()], "orphan workers"


def whole_clips(db) -> tuple[int, int]:
    """(clips committed, those the ``frames`` view reads whole): an ingest interrupted on
    its first batches has made the view over the files already (it used to make it at its
    end only, so the committed clips of a first ingest cut short were invisible there)."""
    con = mocapdb.connect(db, read_only=True)
    try:
        return con.execute("""
            SELECT (SELECT count(*) FROM clips),
                   (SELECT count(*) FROM (SELECT clip_id, count(*) AS n FROM frames
                        GROUP BY clip_id) f JOIN clips c USING (clip_id) WHERE f.n = c.n_frames)
        """).fetchone()
    finally:
        con.close()
