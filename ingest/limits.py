"""Bounds on what the ASF and AMC readers accept, and the bounded read of an input file.

A reader may be handed any file: one too large to hold, a gzip bomb, a FIFO that never ends, a
symlink loop. :func:`read_input` reads at most ``ReadLimits.max_bytes`` (after decompression)
and turns every way of failing into a :class:`ParseError`, so that a caller ingesting a folder
reports the file and goes on. The parsers themselves run in time linear in the input, so
bounding the bytes bounds the time too.
"""

from __future__ import annotations

import gzip
import os
import stat
import zlib
from dataclasses import dataclass
from pathlib import Path

from mocapdb.errors import ParseError

_MiB = 1 << 20
_CHUNK = 4 * _MiB  # decompression step: the most a bomb can overshoot the limit by


@dataclass(frozen=True)
class ReadLimits:
    """What :func:`~mocapdb.ingest.amc.read_amc` and :func:`~mocapdb.ingest.asf.read_asf`
    refuse to read, as a :class:`ParseError` naming the field.

    Parameters
    ----------
    max_bytes : int
        Bytes of one file, after ``.gz`` decompression. The largest AMC file of the shared
        corpus has 4.2 MB; 512 MiB hold about 1.5 hours of its frames at 120 fps (~790 bytes
        a frame). A file over the limit is refused from its size, before it is read.
    max_frames : int
        Frames of one AMC file (2,000,000 frames are 4.6 hours at 120 fps, 1 GB of float64
        values at 62 DOFs).
    max_bones : int
        Bones of one ASF skeleton (real ones have 30). It also bounds the fields of one ASF
        line (a hierarchy line names a parent and its children).
    """

    max_bytes: int = 512 * _MiB
    max_frames: int = 2_000_000
    max_bones: int = 10_000

    def __post_init__(self):
        for name in ("max_bytes", "max_frames", "max_bones"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"'{name}' must be a positive integer (got {value!r})")


DEFAULT_LIMITS = ReadLimits()


def read_input(path, limits: ReadLimits, what: str, *, gz: bool = False) -> bytes:
    """The bytes of the regular file ``path`` (decompressed if ``gz``), at most
    ``limits.max_bytes`` of them.

    Raises
    ------
    ParseError
        Without a line: not a regular file, cannot be read (the OS reason, e.g. "Too many
        levels of symbolic links"), not valid gzip, or over ``limits.max_bytes``.
    """
    path = Path(path)
    fh, info = open_regular(path, what)
    with fh:
        try:
            if gz:
                return _gunzip(fh, path, limits.max_bytes)
            if info.st_size > limits.max_bytes:  # refused before reading any of it
                raise _too_large(path, "file size", limits.max_bytes)
            # The size it has, not the limit: read(n) allocates n bytes before reading.
            data = fh.read(info.st_size + 1)
            if len(data) > info.st_size:  # it grew since fstat (or is a /proc-like file)
                data += fh.read(limits.max_bytes + 1 - len(data))
                if len(data) > limits.max_bytes:
                    raise _too_large(path, "file size", limits.max_bytes)
            return data
        except (OSError, EOFError, zlib.error) as e:  # gzip.BadGzipFile is an OSError
            reason = getattr(e, "strerror", None) or e
            raise ParseError(path, None, f"cannot read file: {reason}") from e


def open_regular(path, what: str):
    """(binary file object, its ``os.stat_result``) of the regular file ``path``, or
    ParseError (without a line) naming ``what`` was expected: a directory, a FIFO, a device
    or a socket is refused without waiting, and an unreadable file with the OS reason."""
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused below. Checking
        # the open descriptor, not the name, leaves no gap for the file to be swapped.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except IsADirectoryError:
        raise ParseError(path, None, f"is a directory, expected {what}") from None
    except OSError as e:
        raise ParseError(path, None, f"cannot read file: {e.strerror or e}") from e
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise ParseError(path, None, f"is a directory, expected {what}")
        if not stat.S_ISREG(info.st_mode):
            raise ParseError(path, None, f"not a regular file, expected {what}")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb"), info  # the file object owns fd from here on
    except BaseException:
        os.close(fd)
        raise


def _gunzip(fh, path, max_bytes: int) -> bytes:
    """Decompress in steps, so that a bomb stops at the limit instead of filling memory."""
    chunks, total = [], 0
    with gzip.GzipFile(fileobj=fh, mode="rb") as gz:
        while True:
            chunk = gz.read(min(_CHUNK, max_bytes + 1 - total))
            if not chunk:
                return b"".join(chunks)
            total += len(chunk)
            if total > max_bytes:
                raise _too_large(path, "decompressed size", max_bytes)
            chunks.append(chunk)


def _too_large(path, what: str, max_bytes: int) -> ParseError:
    return ParseError(
        path, None, f"{what} exceeds limit of {max_bytes} bytes (ReadLimits.max_bytes)"
    )


def excerpt(text: str, limit: int = 40) -> str:
    """``repr(text)``, cut to about ``limit`` characters: a message quotes what it found in a
    file, and a hostile file may hold a token of megabytes."""
    if len(text) <= limit:
        return repr(text)
    return f"{text[:limit]!r}... ({len(text)} characters)"
