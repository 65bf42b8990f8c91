"""One writer per database, across processes, for as long as it keeps the database open.

DuckDB's own file lock is not enough once a long job closes its connection between
transactions (:meth:`mocapdb.Corpus.release`) to let readers in: in such a gap a second
``mocapdb run`` could open the file and the two jobs would interleave. So every read-write
:func:`mocapdb.connect` of a file also takes an exclusive ``flock`` on ``<db file>.lock``
beside it and keeps it until the Corpus is closed. The kernel drops a flock when its
process dies, so a killed job never leaves a stale lock behind. Readers take no lock.

Within one process the lock is shared (counted): DuckDB shares one database instance
between the connections of a process anyway, and a notebook or a test may open a file twice.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from mocapdb.errors import DatabaseLockedError

try:
    import fcntl
except ImportError:  # Windows: DuckDB's own lock is the only guard there
    fcntl = None

_HELD: dict[str, list] = {}  # lock file -> [fd, users in this process]


def lock_path(db_file: Path) -> Path:
    return db_file.with_name(db_file.name + ".lock")


class WriterLock:
    """The exclusive writer lock of one database file; see the module's docstring."""

    def __init__(self, db_file: Path):
        self.path = str(lock_path(db_file))
        self.db_file = db_file
        self._held = False

    def acquire(self) -> WriterLock:
        """Take the lock at once, or raise DatabaseLockedError naming who holds it."""
        if fcntl is None:
            return self
        held = _HELD.get(self.path)
        if held is not None:
            held[1] += 1
            self._held = True
            return self
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise DatabaseLockedError(
                f"database {self.db_file} is locked by another process (is an ingest or job "
                f"running?{holder}): one writer at a time"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        # Who holds it, for the message a second writer gets (the lock is the flock, not this).
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} since {time.strftime('%H:%M:%S')}\n".encode(), 0)
        _HELD[self.path] = [fd, 1]
        self._held = True
        return self

    def release(self) -> None:
        if not self._held:
            return
        self._held = False
        held = _HELD[self.path]
        held[1] -= 1
        if held[1] == 0:
            del _HELD[self.path]
            os.close(held[0])  # closing the descriptor drops the flock


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
    except OSError:
        return ""
    return f": {text}" if text else ""


# -- readers first ---------------------------------------------------------------------------
#
# A job releases the file between its transactions, but with its workers a batch ahead it
# reopens it at once after each commit: a reader that retries every so often could miss
# every such gap for many seconds. So a reader waiting for the file says so, with a shared
# flock on ``<db file>.readers`` held while it tries to open; a writer about to reopen the
# file lets any such reader in first (bounded). No reader waiting: no cost.


def readers_path(db_file: Path) -> Path:
    return db_file.with_name(db_file.name + ".readers")


class ReaderWaiting:
    """Held by a reader while it waits to open ``db_file`` (a context manager)."""

    def __init__(self, db_file: Path):
        self.path = readers_path(db_file)
        self._fd = None

    def __enter__(self) -> ReaderWaiting:
        if fcntl is None:
            return self
        try:
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            fcntl.flock(self._fd, fcntl.LOCK_SH)
        except OSError:  # a read-only folder: the reader just waits its turn
            self.__exit__()
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def let_readers_in(db_file: Path, timeout_s: float) -> None:
    """Before a writer reopens ``db_file``: wait (at most ``timeout_s``) while readers are
    waiting to open it; they hold the file briefly, then the writer's open waits for them."""
    if fcntl is None:
        return
    path = readers_path(db_file)
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return  # no reader ever waited here
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return  # nobody waiting (closing the descriptor drops the lock)
            except BlockingIOError:
                if time.monotonic() > deadline:
                    return
                time.sleep(0.01)
    finally:
        os.close(fd)
