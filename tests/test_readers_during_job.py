"""Readers are never locked out: while `mocapdb run` works, other processes query the database.

The job keeps its writer lock from start to end but closes DuckDB's file between its steps
and batches (Corpus.release), so a read-only open waits at most for one short transaction.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest
from linked_corpus import LABELLED, LONG, job_command, linked_corpus

import mocapdb
from mocapdb.cli.app import READER_WAIT_S
from mocapdb.errors import DatabaseLockedError


class Poller(threading.Thread):
    """Opens the database read-only, counts rows and closes it, again and again."""

    def __init__(self, db):
        super().__init__(daemon=True)
        self.db, self.stop = db, threading.Event()
        self.answers: list[tuple] = []
        self.failures: list[str] = []

    def run(self):
        while not self.stop.is_set():
            try:
                corpus = mocapdb.connect(self.db, read_only=True, wait_s=READER_WAIT_S)
            except DatabaseLockedError as e:
                self.failures.append(str(e))
                continue
            try:
                self.answers.append(
                    corpus.execute(
                        "SELECT (SELECT count(*) FROM clips), (SELECT count(*) FROM models),"
                        " (SELECT count(*) FROM predictions)"
                    ).fetchone()
                )
            finally:
                corpus.close()
            time.sleep(0.1)


@pytest.mark.slow
def test_queries_answer_while_the_job_runs(data_dir, tmp_path):
    src = linked_corpus(data_dir, tmp_path / "cmu")
    db = tmp_path / "job.duckdb"
    cmd = job_command(sys.executable, src, db)
    job = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    poller = Poller(db)
    try:
        # Once the job has ingested, the database exists: poll until the job is done.
        first = job.stderr.readline()
        assert first.startswith("ingest:"), first + job.stderr.read()
        poller.start()
        rest = job.stderr.read()
        assert job.wait(timeout=600) == 0, rest
    finally:
        poller.stop.set()
        job.kill()
        job.wait()
    poller.join(timeout=60)
    assert not poller.failures, poller.failures[:3]
    # The readers saw the job at work (models appear, then predictions), not only its end.
    assert len(poller.answers) >= 5
    assert len(set(poller.answers)) >= 2, poller.answers[:5]
    assert poller.answers[0][0] == len(LABELLED) + len(LONG)  # every clip committed by its ingest


def test_a_second_writer_is_refused_while_the_first_has_released_the_file(tmp_path):
    db = tmp_path / "w.duckdb"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time, mocapdb; c = mocapdb.connect(sys.argv[1]); c.release();"
            " print('released', flush=True); time.sleep(30)",
            str(db),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "released"
        reader = mocapdb.connect(db, read_only=True)  # the file is free to read ...
        assert reader.execute("SELECT count(*) FROM clips").fetchone() == (0,)
        reader.close()
        t = time.perf_counter()
        with pytest.raises(DatabaseLockedError, match=r"locked by another process.*pid"):
            mocapdb.connect(db)  # ... but not to write: at once, naming the holder
        assert time.perf_counter() - t < READER_WAIT_S
    finally:
        holder.kill()
        holder.wait()
    again = mocapdb.connect(db)  # a killed writer leaves no stale lock
    again.close()


def test_a_released_corpus_reopens_on_its_next_statement(tmp_path):
    corpus = mocapdb.connect(tmp_path / "r.duckdb")
    queries = corpus.q.database  # kept across the release: follows the new connection
    corpus.release()
    assert queries.meta_value(key="frames_dir") is not None
    corpus.release()
    assert corpus.q.database.meta_value(key="frames_dir") is not None  # reopened
    udfs = "SELECT count(*) FROM duckdb_functions() WHERE function_name = 'subclip_search'"
    assert corpus.execute(udfs).fetchone() == (1,)  # registered on the new connection
    with corpus.transaction():
        corpus.release()  # a no-op inside a transaction: the transaction still commits
        corpus.execute("INSERT INTO meta VALUES ('k', 'v')")
    corpus.release()
    assert corpus.q.database.meta_value(key="k") == "v"
    corpus.close()
    with pytest.raises(mocapdb.errors.MocapdbError, match="closed"):
        corpus.execute("SELECT 1")


BUSY_WRITER = """
import sys, time
import mocapdb
db = mocapdb.connect(sys.argv[1])
db.execute("CREATE TABLE IF NOT EXISTS ticks (t DOUBLE)")
print("ready", flush=True)
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:  # commit, release, reopen at once: a job a batch ahead
    with db.transaction():
        db.execute("INSERT INTO ticks VALUES (?)", [time.monotonic()])
        time.sleep(0.3)  # a batch's commit at a large scale
    db.release()
db.close()
"""


def test_a_waiting_reader_gets_in_between_commits_made_back_to_back(tmp_path):
    """A writer that reopens the file the moment it released it leaves gaps of microseconds;
    a reader that has to wait says so, and the writer lets it in at its next reopen."""
    db = tmp_path / "busy.duckdb"
    writer = subprocess.Popen(
        [sys.executable, "-c", BUSY_WRITER, str(db), "40"], stdout=subprocess.PIPE, text=True
    )
    try:
        assert writer.stdout.readline().strip() == "ready"
        waits = []
        for _ in range(5):
            t = time.monotonic()
            corpus = mocapdb.connect(db, read_only=True, wait_s=10)
            n = corpus.execute("SELECT count(*) FROM ticks").fetchone()[0]
            corpus.close()
            waits.append(time.monotonic() - t)
            assert n >= 1
        assert writer.poll() is None, "the writer ended before the readers were done"
        assert max(waits) < 3, waits  # a commit is 0.3 s; a reader waits for about one
    finally:
        writer.kill()
        writer.wait()


def test_training_reads_its_clips_and_writes_its_file_with_the_database_closed(
    real_db, data_dir, tmp_path, monkeypatch
):
    """Training's long parts (reading the training clips' frames and features, writing the
    model file) run with the file closed, so another process may open it: while they ran,
    a read-only open of the same file (refused while this process has it open for
    writing) succeeds."""
    import duckdb
    from conftest import copy_db

    from mocapdb import artifacts
    from mocapdb.pipeline import dataset, frames
    from mocapdb.pipeline.codebooks import FitParams, fit_codebooks
    from mocapdb.pipeline.label_sets import import_labels
    from mocapdb.pipeline.train import train_model

    db = copy_db(real_db, tmp_path)
    opened: list[tuple[str, bool]] = []
    step = ["labels"]  # what runs now: the training clips' reads are told apart by it

    def could_open(what):
        try:
            duckdb.connect(str(db), read_only=True).close()
            opened.append((what, True))
        except duckdb.Error:
            opened.append((what, False))

    def probed(what, fn):
        def call(*args, **kwargs):
            could_open(what)
            return fn(*args, **kwargs)

        return call

    def read_frames(*args, **kwargs):
        could_open(f"{step[0]}: frames")
        return real_read_frames(*args, **kwargs)

    real_read_frames = frames.read_frames
    monkeypatch.setattr(frames, "read_frames", read_frames)
    monkeypatch.setattr(dataset, "read_frames", read_frames)  # a training set's reader
    monkeypatch.setattr(artifacts, "save", probed("model file", artifacts.save))
    con = mocapdb.connect(db)
    try:
        import_labels(con, data_dir / "cmu" / "labels.csv", label_column="category", source="cmu")
        step[0] = "train"
        train_model(con, "m", labels_source="cmu")
        step[0] = "codebook"
        cmu = [
            r[0] for r in con.execute("SELECT clip_id FROM clips WHERE corpus = 'cmu'").fetchall()
        ]
        fit_codebooks(con, "cb", FitParams(parts=("full",), depth=4, n_iter=2), clip_ids=cmu)
    finally:
        con.close()
    assert {what for what, _ in opened} == {"train: frames", "codebook: frames", "model file"}
    assert all(ok for _, ok in opened), opened
