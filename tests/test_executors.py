"""The executor seam: segmentation gives the same rows in this process, in local worker
processes, on a Dask LocalCluster and on a real Dask scheduler with two workers; batches
stream in order, the next one running while the caller commits."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from dask_cluster import HTTP_ANSWER, http_server, not_a_scheduler, scheduler_with_two_workers

import mocapdb
from mocapdb.errors import MocapdbError
from mocapdb.pipeline.executors import Executor, ExecutorSpec
from mocapdb.pipeline.ingest import ingest
from mocapdb.pipeline.label_sets import import_labels
from mocapdb.pipeline.segment import segment_clips, train_ranges
from mocapdb.pipeline.train import train_model

# The three shortest clips over 10 s: enough for batches of 2 and a partial last one.
LONG = ["06_12", "131_02", "131_05"]


@pytest.fixture(scope="module")
def cmu_db(tmp_path_factory, data_dir):
    db = tmp_path_factory.mktemp("executors") / "cmu.duckdb"
    con = mocapdb.connect(db)
    assert ingest(con, [data_dir / "cmu"]).ok
    import_labels(con, data_dir / "cmu" / "labels.csv", label_column="category", source="cmu")
    train_model(con, "m", labels_source="cmu")
    train_ranges(con, "m")
    con.close()
    return db


def segments_with(db, spec: ExecutorSpec):
    con = mocapdb.connect(db)
    try:
        with Executor(spec) as ex:
            n = segment_clips(con, "m", LONG, executor=ex, batch=2)
        rows = con.execute(
            "SELECT clip_id, first_frame, last_frame, label, score FROM segments "
            "WHERE model = 'm' ORDER BY clip_id, first_frame"
        ).fetchall()
    finally:
        con.close()
    assert n == len(rows) > len(LONG)
    return rows


@pytest.fixture(scope="module")
def serial(cmu_db):
    return segments_with(cmu_db, ExecutorSpec("serial"))


def test_processes_give_the_same_segments_as_serial(cmu_db, serial):
    assert segments_with(cmu_db, ExecutorSpec("processes", workers=2)) == serial


def test_a_dask_local_cluster_gives_the_same_segments(cmu_db, serial):
    pytest.importorskip("distributed")
    assert segments_with(cmu_db, ExecutorSpec("dask", workers=2)) == serial


@pytest.mark.slow
def test_a_real_dask_scheduler_and_two_workers(cmu_db, serial, tmp_path):
    """The job's driver connects to a running cluster by address."""
    pytest.importorskip("distributed")
    with scheduler_with_two_workers(tmp_path) as address:
        assert segments_with(cmu_db, ExecutorSpec("dask", scheduler=address)) == serial


def test_the_spec_checks_its_values():
    with pytest.raises(MocapdbError, match="'executor' must be one of serial, processes, dask"):
        ExecutorSpec("threads")
    with pytest.raises(MocapdbError, match="'workers' must be >= 1"):
        ExecutorSpec("processes", workers=0)
    with pytest.raises(MocapdbError, match="use --executor dask"):
        ExecutorSpec("processes", scheduler="tcp://127.0.0.1:1")


def test_an_unreachable_scheduler_is_one_clear_error(cmu_db):
    pytest.importorskip("distributed")
    with pytest.raises(MocapdbError, match="cannot reach the Dask scheduler"):
        with Executor(ExecutorSpec("dask", scheduler="tcp://127.0.0.1:9", timeout_s=3)):
            pass


def error_entering(spec: ExecutorSpec, within_s: float) -> BaseException | None:
    """What entering an Executor of ``spec`` raises; fails if it has not ended in
    ``within_s`` seconds (in a thread, so that a hang is a failure, not a stuck suite)."""
    outcome = {}

    def enter():
        try:
            with Executor(spec):
                pass
        except BaseException as e:
            outcome["error"] = e

    thread = threading.Thread(target=enter, daemon=True)
    thread.start()
    thread.join(within_s)
    assert not thread.is_alive(), f"still connecting to {spec.scheduler} after {within_s} s"
    return outcome.get("error")


@pytest.mark.parametrize("answer", [None, HTTP_ANSWER], ids=["silent", "http bytes"])
def test_a_server_that_is_not_a_scheduler_is_one_clear_error_in_time(answer):
    """distributed bounds only the TCP connect by its timeout, not the handshake: a server
    that accepts and never answers hung the driver for ever, and one that answers HTTP
    bytes raised a MemoryError from Dask's frame decoding."""
    pytest.importorskip("distributed")
    with not_a_scheduler(answer) as address:
        error = error_entering(ExecutorSpec("dask", scheduler=address, timeout_s=2), 2 + 15)
    assert isinstance(error, MocapdbError), repr(error)
    assert address in str(error) and "not a Dask scheduler" in str(error)


def test_a_port_where_nothing_listens_is_one_clear_error_in_seconds():
    """distributed retries a refused connection until its whole timeout (20 s by default):
    a mistyped port or a scheduler not started kept the command waiting that long."""
    pytest.importorskip("distributed")
    import socket

    from mocapdb.pipeline.dask_client import REFUSED_GRACE_S

    with socket.socket() as s:  # a port that was free a moment ago: nothing listens now
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    t = time.monotonic()
    error = error_entering(ExecutorSpec("dask", scheduler=address), REFUSED_GRACE_S + 10)
    assert time.monotonic() - t < REFUSED_GRACE_S + 10
    assert isinstance(error, MocapdbError), repr(error)
    assert str(error).startswith(f"cannot reach the Dask scheduler {address}: connection refused")


def test_a_scheduler_started_just_after_the_command_is_still_reached():
    """The refusal grace is for a scheduler still starting: one that listens within it is
    used (the command does not fail on the first refused connection)."""
    pytest.importorskip("distributed")
    import socket

    from mocapdb.pipeline.dask_client import _refused

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    listener = socket.socket()

    def listen_soon():
        time.sleep(0.8)
        listener.bind(("127.0.0.1", port))
        listener.listen()

    thread = threading.Thread(target=listen_soon)
    thread.start()
    try:
        assert _refused(f"tcp://127.0.0.1:{port}", 3.0) is False
    finally:
        thread.join()
        listener.close()
    assert _refused(f"tcp://127.0.0.1:{port}", 0.5) is True  # closed again: refused


@pytest.mark.parametrize(
    "server",
    [
        pytest.param(http_server, id="http.server", marks=pytest.mark.slow),  # the 20 s wait
        pytest.param(lambda: not_a_scheduler(HTTP_ANSWER), id="http bytes"),
    ],
)
def test_the_cli_at_a_server_that_is_not_a_scheduler_ends_with_one_error_line(server, tmp_path):
    """The real command, at its default timeout (no option sets it): it ends in time with
    exit status 1 and one line naming the address, never a traceback."""
    pytest.importorskip("distributed")
    (tmp_path / "src").mkdir()
    cmd = [sys.executable, "-m", "mocapdb", "ingest", str(tmp_path / "src"), "-q"]
    cmd += ["--db", str(tmp_path / "m.duckdb")]
    limit = ExecutorSpec().timeout_s + 15
    with server() as address:
        t = time.monotonic()
        try:
            done = subprocess.run(
                [*cmd, "--scheduler", address], capture_output=True, text=True, timeout=limit
            )
        except subprocess.TimeoutExpired:
            pytest.fail(f"mocapdb still waiting for {address} after {limit:g} s")
    assert time.monotonic() - t < limit
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), done.stderr
    assert address in lines[0] and "not a Dask scheduler" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src"]  # no database made


def test_a_ctrl_c_while_a_cluster_starts_or_closes_is_raised_once_it_has(sigint_raises):
    """A LocalCluster whose start or close Ctrl-C cut short was left half done: Dask's exit
    hook closed it again, 10 s later, with an AssertionError traceback. So the first SIGINT
    waits for the end of the block; a second one is raised at once (a hang can be left)."""
    from mocapdb.pipeline.dask_client import _ctrl_c_deferred

    steps = []
    with pytest.raises(KeyboardInterrupt):
        with _ctrl_c_deferred(block=True):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)  # a signal handled now would raise here
            thread = threading.Thread(
                target=lambda: steps.append(signal.pthread_sigmask(signal.SIG_BLOCK, []))
            )
            thread.start()
            thread.join()
            steps.append("the block ended")
    assert signal.SIGINT in steps[0], "a thread started in the block takes SIGINT"
    assert steps[1:] == ["the block ended"]
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])  # restored
    with pytest.raises(KeyboardInterrupt):
        with _ctrl_c_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
            steps.append("not reached")
    assert "not reached" not in steps


def pid_of_worker(_task):
    return os.getpid()


@pytest.mark.parametrize("kind", ["serial", "processes", "dask"])
def test_submit_runs_one_task_beside_the_driver(kind):
    """The job fits its range classifier in a worker while the driver fits the model: a
    submitted task runs in another process at once (serial: in this one, when waited)."""
    if kind == "dask":
        pytest.importorskip("distributed")
    with Executor(ExecutorSpec(kind, workers=2)) as ex:
        wait = ex.submit(pid_of_worker, None)
        assert (wait() == os.getpid()) == (kind == "serial")


def mark_started(task):
    """A task that leaves a file saying it ran, then returns its number (for the pool)."""
    folder, i = task
    (folder / f"{i}.started").touch()
    return i


@pytest.mark.parametrize("kind", ["serial", "processes"])
def test_stream_yields_batches_in_order_and_runs_the_next_meanwhile(tmp_path, kind):
    """While the caller holds one batch's results (committing them), a pool is already at
    work on the next batch; in this process the work runs only when asked for."""
    batches = [[(tmp_path, i) for i in range(b * 4, b * 4 + 4)] for b in range(3)]
    with Executor(ExecutorSpec(kind, workers=2)) as ex:
        stream = ex.stream(mark_started, batches)
        assert next(stream) == [0, 1, 2, 3]
        next_batch = [tmp_path / f"{i}.started" for i in range(4, 8)]
        if kind == "processes":
            deadline = time.monotonic() + 60
            while not all(f.exists() for f in next_batch) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert all(f.exists() for f in next_batch)
        else:
            assert not any(f.exists() for f in next_batch)
        assert list(stream) == [[4, 5, 6, 7], [8, 9, 10, 11]]


def mark_warm(folder):
    """A warm-up that says which process ran it, and takes long enough that an idle
    worker picks up the next one."""
    import os

    (folder / f"{os.getpid()}.warm").touch()
    time.sleep(0.5)


def worker_pids(ex: Executor) -> set[int]:
    import os

    if ex._pool is not None:
        return set(ex._pool._processes)
    return set(ex._client.run(os.getpid).values())


@pytest.mark.parametrize("kind", ["serial", "processes", "dask"])
def test_warm_runs_once_in_each_worker_without_waiting(tmp_path, kind):
    import functools

    with Executor(ExecutorSpec(kind, workers=2)) as ex:
        ex.gather(abs, range(8))  # a pool is started by work
        t = time.monotonic()
        ex.warm(functools.partial(mark_warm, tmp_path))
        assert time.monotonic() - t < 0.5  # it returned before any warm-up ended
        if kind == "serial":
            assert not list(tmp_path.glob("*.warm"))
            return
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("*.warm"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        warmed = {int(f.stem) for f in tmp_path.glob("*.warm")}
        assert len(warmed) == 2 and warmed == worker_pids(ex)


def test_warm_starts_no_pool(tmp_path):
    import functools

    with Executor(ExecutorSpec("processes", workers=2)) as ex:
        ex.warm(functools.partial(mark_warm, tmp_path))
        assert ex._pool is None


def test_a_local_cluster_serves_http_on_this_machine_only_and_not_on_8787():
    """Its scheduler's HTTP routes take a free loopback port: never the 8787 of a lab's
    running cluster (a warning, then another port), never every interface."""
    from urllib.parse import urlsplit

    with Executor(ExecutorSpec("dask", workers=1)) as ex:
        where = urlsplit(ex._cluster.dashboard_link)
    assert where.hostname == "127.0.0.1" and where.port != 8787
