"""Where per-clip work runs: in this process, in local worker processes, or on a Dask cluster.

A stage hands :meth:`Executor.map` a pure function and its tasks (small values: paths, a
layout, a frame rate); the results come back in task order whatever the executor, so the
stage commits exactly the same rows. Workers read Parquet files and model artefacts by path
(they share a filesystem with the database folder) and never open the DuckDB file: only the
driver writes, in short transactions.

- ``serial``: the built-in ``map``; nothing to start.
- ``processes``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes
  (``spawn``ed, so no DuckDB handle or lock of the driver is inherited).
- ``dask``: ``dask.distributed``: an existing cluster's scheduler (``scheduler="tcp://..."``,
  e.g. one started by dask-jobqueue on SLURM), else a ``LocalCluster`` of ``workers``
  single-threaded processes (``dask_client`` reaches them).
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass

from mocapdb.errors import MocapdbError
from mocapdb.pipeline import dask_client

KINDS = ("serial", "processes", "dask")


@dataclass(frozen=True)
class ExecutorSpec:
    """Which executor a command asked for (``--executor``, ``--workers``, ``--scheduler``)."""

    kind: str = "serial"
    workers: int | None = None  # None: every core
    scheduler: str | None = None  # a Dask scheduler's address
    timeout_s: float = 20.0  # how long to try reaching that scheduler

    def __post_init__(self):
        if self.kind not in KINDS:
            raise MocapdbError(f"'executor' must be one of {', '.join(KINDS)} (got {self.kind!r})")
        if self.workers is not None and self.workers < 1:
            raise MocapdbError(f"'workers' must be >= 1 (got {self.workers})")
        if self.scheduler and self.kind != "dask":
            raise MocapdbError("'scheduler' is a Dask scheduler's address: use --executor dask")

    @property
    def n_workers(self) -> int:
        return self.workers or os.cpu_count() or 1


SERIAL = ExecutorSpec()


class Executor:
    """Runs ``fn`` over tasks and yields the results in task order. Start it with ``with``."""

    def __init__(self, spec: ExecutorSpec = SERIAL):
        self.spec = spec
        self._pool = None
        self._client = None
        self._cluster = None
        self._warming: list = []  # futures of warm() kept until exit (Dask drops the rest)

    def __enter__(self) -> Executor:
        if self.spec.kind == "dask":
            self._client, self._cluster = dask_client.connect(self.spec)
        return self

    def _processes(self, n_tasks: int) -> ProcessPoolExecutor | None:
        """The worker pool, started on the first map with work for more than one process
        (spawning and importing costs about a second a worker: a command with one clip to
        do, or none, does it here)."""
        if self.spec.kind != "processes" or self.spec.n_workers < 2:
            return None
        if self._pool is None and n_tasks > 1:
            ctx = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(
                max_workers=self.spec.n_workers,
                mp_context=ctx,
                initializer=_worker_init,
                initargs=(os.getpid(),),
            )
        return self._pool

    def warm(self, fn: Callable[[], object]) -> None:
        """Start ``fn`` (no arguments: loading code, say) once in each worker, and return at
        once: the workers load while the driver works alone (training a model) instead of
        at the start of the stage that needs it. On a local pool each idle worker takes
        one call (a best effort: a worker may take two and another none); nothing is
        started for it (a pool not yet started, or serial, does nothing)."""
        if self._pool is not None:
            self._warming += [self._pool.submit(fn) for _ in range(self.spec.n_workers)]
        elif self._client is not None:
            for address in self._client.scheduler_info()["workers"]:
                self._warming.append(
                    self._client.submit(fn, workers=[address], pure=False, key=f"warm-{address}")
                )

    def submit(self, fn: Callable, task) -> Callable[[], object]:
        """Start ``fn(task)`` in a worker now and return the call that waits for its result:
        one long task (fitting a model) beside the driver's own work. In this process
        (serial, or a single worker) the call runs it."""
        # One long task is worth starting the pool for, unlike one clip in map().
        if self._processes(2) is not None:
            future = self._pool.submit(fn, task)
        elif self._client is not None:
            future = self._client.submit(fn, task, pure=False)
        else:
            return lambda: fn(task)

        def wait():
            with _worker_deaths():
                return future.result()

        return wait

    def gather(self, fn: Callable, tasks: Iterable) -> list:
        """Every result of ``fn`` over ``tasks``, in task order, once all are done."""
        tasks = list(tasks)
        return self._gather(fn, tasks) if tasks else []

    def __exit__(self, exc_type, *exc) -> None:
        self._warming.clear()
        if self._pool is not None:
            if exc_type is not None:
                # Interrupted (Ctrl-C) or failed: no result is wanted, and workers never
                # write the database, so they are ended now rather than asked to finish.
                # A pool shut down mid-way could leave the driver joining idle workers at
                # exit for ever (seen after Ctrl-C, 2 runs in 45).
                processes = getattr(self._pool, "_processes", None) or {}  # CPython's pool
                for process in list(processes.values()):
                    process.terminate()
            self._pool.shutdown(cancel_futures=True)
        if self._client is not None:
            dask_client.close(self._client, self._cluster)

    def map(self, fn: Callable, tasks: Iterable) -> Iterator:
        tasks = list(tasks)
        if self._processes(len(tasks)) is not None:
            # One task at a time: a map's tasks are long (a clip to segment is seconds of
            # work, of very uneven lengths), and a chunk of several leaves its worker
            # finishing it alone while the others idle.
            with _worker_deaths():
                yield from self._pool.map(fn, tasks)
        elif self._client is not None:
            futures = self._client.map(fn, tasks, pure=False)
            for future in futures:
                with _worker_deaths():
                    result = future.result()
                yield result
        else:
            yield from map(fn, tasks)

    def map_batches(self, fn: Callable, tasks: Iterable, size: int) -> Iterator[tuple[list, list]]:
        """(tasks, results) of each run of ``size`` tasks, in task order."""
        tasks = list(tasks)
        batches = [tasks[i : i + size] for i in range(0, len(tasks), size)]
        yield from zip(batches, self.stream(fn, batches), strict=True)

    def stream(self, fn: Callable, batches: Iterable[list]) -> Iterator[list]:
        """Every result of each batch, batch after batch. All of a batch is computed before
        it is yielded; on a pool or a cluster the next batch is already running meanwhile,
        so the caller's commit of one batch overlaps the work on the next (workers never
        touch the database, so the driver may release it between batches) instead of
        leaving the workers idle at every batch's end."""
        pending: deque[Callable[[], list]] = deque()
        batches = iter(batches)
        with _worker_deaths():
            for batch in itertools.islice(batches, 2):  # the one to yield and the next
                pending.append(self._submit(fn, list(batch)))
        while pending:
            with _worker_deaths():
                results = pending.popleft()()
                for batch in itertools.islice(batches, 1):
                    pending.append(self._submit(fn, list(batch)))
            yield results

    def _submit(self, fn: Callable, tasks: list) -> Callable[[], list]:
        """Start ``fn`` over ``tasks`` where the executor runs work; returns the call that
        waits for the results (in this process the work itself, run when asked)."""
        if self._processes(len(tasks)) is not None:
            # Small chunks: the batch ends only when its slowest chunk does.
            chunk = max(1, len(tasks) // (8 * self.spec.n_workers))
            results = self._pool.map(fn, tasks, chunksize=chunk)  # submitted here
            return lambda: list(results)
        if self._client is not None:
            futures = self._client.map(fn, tasks, pure=False)
            return lambda: self._client.gather(futures)
        return lambda: [fn(t) for t in tasks]

    def _gather(self, fn: Callable, tasks: list) -> list:
        with _worker_deaths():
            return self._submit(fn, tasks)()


# One BLAS thread per worker: the pool already has a process per core, and OpenBLAS's own
# threads (one per core in each process by default) then contend with the other workers and
# spin while they wait (Dask's nanny sets the same variables for its workers).
_ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _worker_init(driver_pid: int) -> None:
    """In each worker, before its first task: one BLAS thread, Ctrl-C left to the driver,
    and exit with the driver."""
    # Ctrl-C reaches the whole process group. A worker it interrupted printed a traceback
    # and could leave the pool half broken: the driver then sometimes waited at exit for
    # workers that waited for work (a hang). The driver alone handles it and shuts the pool
    # down (Executor.__exit__), which ends the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in _ONE_THREAD:
        os.environ[name] = "1"  # for libraries not loaded yet
    if "numpy" in sys.modules:  # loaded already (by unpickling the initializer's module)
        from threadpoolctl import threadpool_limits  # scikit-learn's dependency

        threadpool_limits(1)
    _exit_with_driver(driver_pid)


def _exit_with_driver(driver_pid: int) -> None:
    """In each worker: exit when the driver is gone. A killed driver (kill -9) cannot shut
    its pool down, and a pool worker waits on its queue for ever: an orphan per core."""

    def watch():
        while os.getppid() == driver_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-driver").start()


@contextmanager
def _worker_deaths():
    """A worker that died, as one clear error. The driver commits every few results, so
    nothing committed is lost and a worker never writes the database: running the command
    again finishes the work."""
    hint = (
        "(killed, or out of memory?): the work committed so far is kept; run the command "
        "again to finish"
    )
    try:
        yield
    except BrokenProcessPool as e:
        raise MocapdbError(f"a worker process died {hint}") from e
    except Exception as e:
        # Dask re-runs the tasks of a lost worker elsewhere; KilledWorker is what it raises
        # when one task has taken several workers down with it.
        if type(e).__name__ != "KilledWorker":
            raise
        raise MocapdbError(f"Dask workers died running a task ({e}) {hint}") from e
