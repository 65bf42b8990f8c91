"""Killing a real process mid-work at a moment chosen by evidence, not by the clock.

A fixed sleep before ``kill -9`` proves nothing on a busy machine (the process may not have
started, or may have finished). These helpers wait for evidence that the work is under way
(files written, rows committed, a step line printed), then kill after a further random delay.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path


def sigint_default() -> None:
    """``preexec_fn`` of a child that must take Ctrl-C as a terminal gives it. A runner that
    starts the suite in the background (a shell without job control) leaves SIGINT ignored,
    children inherit that, and Python then installs no KeyboardInterrupt handler: a test of
    what Ctrl-C does would see a process that never noticed it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def kill_when(
    cmd: list[str],
    ready: Callable[[list[str]], bool],
    *,
    extra_s: float = 0.5,
    timeout_s: float = 300.0,
    seed: int = 0,
) -> tuple[bool, list[str]]:
    """Run ``cmd``; once ``ready(stderr lines so far)`` is true, sleep a random 0..``extra_s``
    seconds and SIGKILL it. Returns (whether it was killed before it ended, stderr lines)."""
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=sigint_default,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    deadline = time.monotonic() + timeout_s
    try:
        while proc.poll() is None and not ready(lines):
            if time.monotonic() > deadline:
                raise AssertionError(f"no evidence of progress in {timeout_s} s: {lines[-5:]}")
            time.sleep(0.02)
        time.sleep(random.Random(seed).uniform(0, extra_s))
        killed = proc.poll() is None
        if killed:
            os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
        reader.join(timeout=5)
    return killed, lines


def rows_at_least(db: Path, table: str, n: int) -> Callable[[list[str]], bool]:
    """Evidence: at least ``n`` rows committed in ``table`` of the database file ``db``
    (opened read-only between the writer's commits; a locked moment counts as not yet)."""
    import duckdb

    def ready(_lines):
        if not db.exists():
            return False
        try:
            with duckdb.connect(str(db), read_only=True) as con:
                return con.execute(f"SELECT count(*) FROM {table}").fetchone()[0] >= n
        except duckdb.Error:  # locked by the writer's commit, or the table not made yet
            return False

    return ready


def line_starting(prefix: str) -> Callable[[list[str]], bool]:
    """Evidence: a stderr line that starts with ``prefix`` (a step of the job)."""
    return lambda lines: any(line.startswith(prefix) for line in list(lines))


def worker_pids(parent: int) -> list[int]:
    """Worker processes a ``spawn`` pool of ``parent`` started (not its resource tracker)."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
        if ppid == parent and b"spawn_main" in cmdline:
            pids.append(int(stat.parent.name))
    return sorted(pids)
