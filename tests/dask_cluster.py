"""A real Dask cluster for tests: a scheduler and two single-threaded worker processes
started as a lab would (`dask scheduler`, `dask worker`), on 127.0.0.1 only; and servers
that are not a Dask scheduler, for the driver to tell apart from one."""

from __future__ import annotations

import contextlib
import json
import re
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

# The dask CLI of this interpreter (not whatever `dask` is first on PATH).
DASK = [sys.executable, "-m", "dask"]
QUIET = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}


@contextmanager
def scheduler_with_two_workers(tmp_path: Path):
    """Yields the scheduler's address once both workers have joined; stops them all."""
    info = tmp_path / "scheduler.json"
    procs = [
        subprocess.Popen(
            [*DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)],
            **QUIET,
        )
    ]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [*DASK, "worker", address, "--nworkers", "1", "--nthreads", "1",
                     "--host", "127.0.0.1", "--no-dashboard"],
                    **QUIET,
                )
            )  # fmt: skip
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


# What an HTTP server says to bytes that are not a request: the first 8 bytes ("HTTP/1.0")
# read as a Dask frame length of 3.5e18.
HTTP_ANSWER = b"HTTP/1.0 400 Bad request\r\nContent-Length: 0\r\n\r\n"


@contextmanager
def not_a_scheduler(answer: bytes | None):
    """Yields the tcp:// address of a server on 127.0.0.1 that accepts every connection and
    sends ``answer`` on it (None: nothing, ever), keeping it open until the block ends."""
    server = socket.create_server(("127.0.0.1", 0))
    accepted: list[socket.socket] = []

    def serve():
        with contextlib.suppress(OSError):  # the listening socket closed at the end
            while True:
                conn, _ = server.accept()
                accepted.append(conn)
                if answer is not None:
                    conn.sendall(answer)

    thread = threading.Thread(target=serve, daemon=True, name="not-a-scheduler")
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        with contextlib.suppress(OSError):
            server.shutdown(socket.SHUT_RDWR)  # wakes accept()
        server.close()
        for conn in accepted:
            conn.close()
        thread.join(timeout=5)


@contextmanager
def http_server():
    """Yields the tcp:// address of a real ``python -m http.server`` on 127.0.0.1: it waits
    for a request line, so to Dask's handshake it says nothing."""
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "http.server", "0", "--bind", "127.0.0.1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        line = proc.stdout.readline()  # "Serving HTTP on 127.0.0.1 port N (http://...) ..."
        port = re.search(r" port (\d+)", line)
        assert port, f"http.server did not say its port: {line!r}"
        yield f"tcp://127.0.0.1:{port[1]}"
    finally:
        proc.terminate()
        proc.wait(timeout=20)
