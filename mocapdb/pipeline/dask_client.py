"""Reaching Dask for the ``dask`` executor: a running cluster's scheduler, checked under a
hard deadline before the client connects, or a ``LocalCluster`` that a Ctrl-C ends with the
driver's one line (its workers never take SIGINT and say nothing as they are closed; its
start and its close are not cut short). ``distributed`` is the ``dask`` extra: it is
imported only here, and only when a command asks for it.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing import resource_tracker

from mocapdb.errors import MocapdbError

_MASKS = hasattr(signal, "pthread_sigmask")  # not on Windows

# Past the connect deadline, for the check as a whole: a refused or unroutable address then
# fails on connect's own deadline first, as "cannot reach", not as "did not answer".
ANSWER_GRACE_S = 2.0
# How long a TCP port may refuse connections before the check says nothing listens there:
# distributed's connect retries a refusal until its whole timeout (20 s by default), which
# suits a scheduler being started, so a starting one still gets this long.
REFUSED_GRACE_S = 3.0


def check_reachable(spec) -> None:
    """Refuse a ``--scheduler`` that does not answer as a Dask scheduler, before a command
    that creates its database makes one (a bad address left an empty database behind);
    nothing to check for other executors. :func:`connect` checks again when it connects."""
    if spec.kind != "dask" or not spec.scheduler:
        return
    _distributed()
    check_scheduler(spec.scheduler, spec.timeout_s)


def _distributed():
    try:
        import distributed  # the dask extra: loaded only if asked
    except ImportError as e:
        raise MocapdbError(
            "--executor dask needs dask.distributed: pip install 'mocapdb[dask]'"
        ) from e
    return distributed


def connect(spec):
    """(a ``distributed.Client``, the ``LocalCluster`` it runs on or None) for an
    :class:`~mocapdb.pipeline.executors.ExecutorSpec` of kind ``dask``."""
    distributed = _distributed()
    Client, LocalCluster = distributed.Client, distributed.LocalCluster
    if spec.scheduler:
        check_scheduler(spec.scheduler, spec.timeout_s)
        try:
            client = Client(spec.scheduler, timeout=f"{spec.timeout_s:g}s")
        except OSError as e:
            raise MocapdbError(f"cannot reach the Dask scheduler {spec.scheduler}: {e}") from e
        return _quiet_after_interrupt(client), None
    if _MASKS:  # POSIX
        # Started here, with this thread's mask: the first spawn starts it otherwise, which
        # unblocks SIGINT in the spawning thread (CPython's resource_tracker): no block.
        resource_tracker.ensure_running()
    cluster = client = None
    try:
        # The cluster's event loop thread is started in the block, so it (and the threads
        # it starts to spawn the workers, and so the workers) never takes SIGINT, not even
        # as a worker starts; a Ctrl-C meanwhile is raised once the cluster is up (which
        # then closes it, below).
        with _ctrl_c_deferred(block=True):
            # No dashboard; the scheduler's HTTP routes (health, metrics) still listen: on
            # a free port of this machine only (by default on :8787 of every interface,
            # where a lab's running cluster already is: a warning, and a port open to the
            # network).
            cluster = LocalCluster(
                n_workers=spec.n_workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address="127.0.0.1:0",
                scheduler_kwargs={"dashboard": False},
                preload=[__name__],  # each worker runs dask_setup below as it starts
            )
            client = _quiet_after_interrupt(Client(cluster))
    except BaseException:
        close(client, cluster)  # an Executor whose __enter__ raised gets no __exit__
        raise
    return client, cluster


def close(client, cluster) -> None:
    """Close ``client``, then ``cluster`` (either may be None), Ctrl-C held back until both
    are closed."""
    with _ctrl_c_deferred():
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


@contextmanager
def _ctrl_c_deferred(block: bool = False) -> Iterator[None]:
    """Ctrl-C (SIGINT) held back until the block ends, then raised; a second one is raised
    at once (a start or a close that hangs can still be left).

    A cluster whose start or close Ctrl-C interrupts is left half done: distributed's exit
    hook then closed it again, waited 10 s and printed an AssertionError traceback. With
    ``block``, SIGINT is also blocked in this thread during the block, and so in the
    threads started there, which inherit the mask, and in the processes those start; a
    signal left pending is delivered to this thread at the end of the block. Nothing
    changes in another thread than the main one (signal handlers are the main thread's),
    or when SIGINT is ignored (under nohup).
    """
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    ):
        yield
        return
    pressed: list[int] = []

    def later(signum, _frame):
        if pressed:
            raise KeyboardInterrupt
        pressed.append(signum)

    previous = signal.signal(signal.SIGINT, later)
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if block and _MASKS else None
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if mask is not None:  # a Ctrl-C pending on this thread goes to previous here
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    if pressed:
        raise KeyboardInterrupt


def dask_setup(worker) -> None:
    """In each worker process of our LocalCluster, as it starts (Dask's preload hook):
    Ctrl-C left to the driver, as the process pool's workers do, and nothing logged while
    the driver closes it.

    SIGINT reaches the whole process group: an interrupted worker printed its
    KeyboardInterrupt traceback twice (its asyncio run, then its process). The driver
    closes the cluster on its way out, which ends the workers; a worker closed mid-task
    then logged the tasks it cancelled and heartbeats that met a closing scheduler (a
    traceback each). A worker is closed only when the driver is done with it (at the end
    of a run, when it has nothing left to say) or leaves early (Ctrl-C, an error: its
    lines were noise after the driver's own message)."""
    from distributed.core import Status

    if threading.current_thread() is threading.main_thread():  # a worker process's own loop
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    def not_closing(_record) -> bool:
        return worker.status not in (Status.closing, Status.closed)

    # On the handlers: a logger's own filters do not see its child loggers' records.
    for handler in logging.getLogger("distributed").handlers:
        handler.addFilter(not_closing)


def _quiet_after_interrupt(client):
    """``client``, its event loop told to drop distributed's ``AllExit`` sentinel.

    Ctrl-C during ``client.gather`` cancels the gather, and ``distributed.utils.All``
    watches its per-key waits only when one of them fails, not when it is cancelled:
    closing the client then ends each orphaned wait with ``AllExit``, and asyncio printed
    "Task exception was never retrieved" and a traceback for every task of the batch (up
    to 128 after one Ctrl-C of an ingest). Any other error of the loop is still printed."""

    def handler(loop, context):
        if type(context.get("exception")).__name__ != "AllExit":
            loop.default_exception_handler(context)

    client.loop.asyncio_loop.set_exception_handler(handler)
    return client


def check_scheduler(address: str, timeout_s: float) -> None:
    """Raise MocapdbError unless a Dask scheduler answers at ``address`` in about
    ``timeout_s`` seconds (at most ``timeout_s + 2 * ANSWER_GRACE_S``).

    distributed's connect bounds only the TCP connection by its timeout; the handshake that
    follows has no deadline (it was taken out of the connect timeout on purpose, dask/
    distributed PR 7698, for slow but live peers). So a server that accepts and never
    answers (an HTTP server waits for a request line that never comes) hung the command
    for ever, and one that answers other bytes failed deep in frame decoding (``HTTP/1.1``
    read as an 8-byte frame length: a MemoryError). Here connect, handshake and an
    ``identity`` call (which tells a scheduler from a worker) run under one deadline, on an
    event loop of their own in a thread that ends with them: it works beside a running
    loop (a notebook) too, and leaves nothing running after an error.
    """
    _check_address(address)
    if _refused(address, min(REFUSED_GRACE_S, timeout_s)):
        raise MocapdbError(
            f"cannot reach the Dask scheduler {address}: connection refused for "
            f"{min(REFUSED_GRACE_S, timeout_s):g} s (nothing listens there: is the scheduler "
            "running, and is this its port?)"
        )
    outcome: dict = {}

    def run():
        try:
            outcome["identity"] = asyncio.run(
                asyncio.wait_for(_identity(address, timeout_s), timeout_s + ANSWER_GRACE_S)
            )
        except BaseException as e:  # handed to the caller's thread
            outcome["error"] = e

    thread = threading.Thread(target=run, daemon=True, name="dask-scheduler-check")
    thread.start()
    # wait_for ends the check at its deadline; the join's own bound covers a blocking call
    # that a deadline cannot cancel (the daemon thread then does not keep the process).
    thread.join(timeout_s + 2 * ANSWER_GRACE_S)
    _raise_unless_scheduler(address, timeout_s, outcome)


def _refused(address: str, grace_s: float) -> bool:
    """Whether every TCP connection to ``address`` is refused for ``grace_s`` seconds (False
    at once when one is accepted, times out or fails otherwise, or the address is not
    tcp://: the check's own connect then decides)."""
    from distributed.comm import get_address_host_port, parse_address

    if parse_address(address)[0] != "tcp":
        return False
    host, port = get_address_host_port(address)
    deadline = time.monotonic() + grace_s
    while True:
        try:
            socket.create_connection((host, port), timeout=max(grace_s, 0.1)).close()
            return False
        except ConnectionRefusedError:
            if time.monotonic() >= deadline:
                return True
            time.sleep(0.2)
        except OSError:  # unroutable, unknown host, timed out: not a plain refusal
            return False


def _check_address(address: str) -> None:
    """A malformed address (an unknown scheme, no port) as a usage error, before any
    connection: inside the check it would read as a server that is not a scheduler."""
    from distributed.comm import get_address_host_port, parse_address
    from distributed.comm.registry import get_backend

    try:
        get_backend(parse_address(address)[0])
        get_address_host_port(address)
    except NotImplementedError:
        pass  # a backend that cannot tell: its connect will
    except ValueError as e:
        raise MocapdbError(
            f"'scheduler' must be a Dask address like tcp://10.0.0.5:8786 (got {address!r}): {e}"
        ) from None


async def _identity(address: str, timeout_s: float) -> dict:
    from distributed.comm import connect
    from distributed.core import send_recv

    comm = await connect(address, timeout=timeout_s)
    try:
        return await send_recv(comm, op="identity")
    finally:
        comm.abort()


def _raise_unless_scheduler(address: str, timeout_s: float, outcome: dict) -> None:
    from distributed.comm import CommClosedError

    error = outcome.get("error")
    silent = (
        f"{address} did not answer as a Dask scheduler in {timeout_s + ANSWER_GRACE_S:g} s: "
        "something listens there, but it is not a Dask scheduler (or it is stuck)"
    )
    if not outcome or isinstance(error, asyncio.TimeoutError):
        raise MocapdbError(silent) from error
    if isinstance(error, CommClosedError):  # it accepted, then hung up on the handshake
        raise MocapdbError(
            f"{address} closed the connection without answering as a Dask scheduler: "
            "is it a Dask scheduler's address?"
        ) from error
    if isinstance(error, OSError):  # refused, unroutable, unknown host: connect's deadline
        raise MocapdbError(f"cannot reach the Dask scheduler {address}: {error}") from error
    if isinstance(error, Exception):  # bytes that do not decode as Dask's messages
        raise MocapdbError(
            f"{address} is not a Dask scheduler: it answered in another protocol than Dask's"
        ) from error
    if error is not None:  # KeyboardInterrupt, SystemExit: not ours to translate
        raise error
    identity = outcome["identity"]
    if not isinstance(identity, dict) or "workers" not in identity:  # a scheduler lists them
        kind = identity.get("type") if isinstance(identity, dict) else None
        raise MocapdbError(f"{address} is not a Dask scheduler (it is a Dask {kind or 'server'})")
