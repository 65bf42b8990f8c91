"""Reaching Dask for the ``dask`` executor: a running cluster's scheduler, checked under a
hard deadline before the client connects, or a ``LocalCluster``. ``distributed`` is the
``dask`` extra: it is imported only here, and only when a command asks for it.
"""

from __future__ import annotations

import asyncio
import threading

from mocapdb.errors import MocapdbError

# Past the connect deadline, for the check as a whole: a refused or unroutable address then
# fails on connect's own deadline first, as "cannot reach", not as "did not answer".
ANSWER_GRACE_S = 2.0


def dask_client(spec):
    """(a ``distributed.Client``, the ``LocalCluster`` it runs on or None) for an
    :class:`~mocapdb.pipeline.executors.ExecutorSpec` of kind ``dask``."""
    try:
        from distributed import Client, LocalCluster  # the dask extra: loaded only if asked
    except ImportError as e:
        raise MocapdbError(
            "--executor dask needs dask.distributed: pip install 'mocapdb[dask]'"
        ) from e
    if spec.scheduler:
        check_scheduler(spec.scheduler, spec.timeout_s)
        try:
            client = Client(spec.scheduler, timeout=f"{spec.timeout_s:g}s")
        except OSError as e:
            raise MocapdbError(f"cannot reach the Dask scheduler {spec.scheduler}: {e}") from e
        return client, None
    # No dashboard; the scheduler's HTTP routes (health, metrics) still listen: on a free
    # port of this machine only (by default on :8787 of every interface, where a lab's
    # running cluster already is: a warning, and a port open to the network).
    cluster = LocalCluster(
        n_workers=spec.n_workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address="127.0.0.1:0",
        scheduler_kwargs={"dashboard": False},
    )
    return Client(cluster), cluster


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
