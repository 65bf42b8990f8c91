"""Biovision hierarchy (BVH) reader: the skeleton line by line, the motion vectorised.

A BVH file is a ``HIERARCHY`` (one ``ROOT``, nested ``JOINT`` and ``End Site`` blocks, each
with an ``OFFSET`` and, for joints, a ``CHANNELS`` list) followed by ``MOTION``:
``Frames: n``, ``Frame Time: t`` and n lines holding one number per channel, in the order the
hierarchy declares the channels.

The hierarchy is small and irregular, so Python reads it statement by statement; a run of
blank lines is skipped with one regex search and a statement line may not exceed
``_MAX_LINE`` bytes, so hostile input still costs time linear in its size. The motion body is
large and regular, and Python never loops over its frames: tokens and line breaks are found
with array comparisons over the bytes, Arrow casts (:func:`numbers.parse_floats`, one per 65,536
values) read the numbers, and every check (values per line, frame count, finiteness) is an
array operation. Only when a check fails does Python look at the offending line to write the
message, which names the line, the frame and the channel.

What is accepted beyond the letter of the format, because files in the wild do it: keywords
in any case (``End site``, ``FRAMES:``); tabs and runs of spaces; LF, CRLF and lone-CR line
ends, mixed; a UTF-8 byte-order mark; blank lines anywhere; ``{`` and ``}`` on the line of a
statement (``JOINT Hips {``, ``} }``); ``CHANNELS 0``; channel names in any case (stored in
the canonical spelling, ``Xrotation``). Joint names are kept verbatim, inner spaces included;
an ``End Site`` becomes a joint named ``f"{parent}_end"`` (``_end2``, ``_end3``... if that
name is taken).
"""

from __future__ import annotations

import functools
import gzip
import hashlib
import math
import os
import re
import stat
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocapdb.errors import ParseError

from .numbers import MAX_ABS_VALUE, parse_floats, usable

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CANONICAL = {c.lower(): c for c in CHANNEL_NAMES}
_MAX_LINE = 1 << 16  # bytes in one hierarchy line (real ones have < 100)
_CHUNK = 1 << 20  # gzip is decompressed this many bytes at a time
_SPACE = 32
_BRACES = ("{", "}")
_LINE = re.compile(rb"[^ \t\r\n\v\f][^\r\n]*")  # a line from its first non-blank byte
_LINE_END = re.compile(rb"[\r\n]")
_REGION = 1 << 20  # a hierarchy this short is split into lines in one call


@dataclass(frozen=True)
class BvhJoint:
    """One ``ROOT``, ``JOINT`` or ``End Site`` block.

    ``channels`` are in file order, spelled canonically (``Xposition`` ... ``Zrotation``);
    ``()`` for End Sites, which are named ``f"{parent_name}_end"``.
    """

    name: str
    parent: int  # index into BvhSkeleton.joints, -1 for the root
    offset: tuple[float, float, float]
    channels: tuple[str, ...]
    end_site: bool


@dataclass(frozen=True)
class BvhSkeleton:
    """The hierarchy of a BVH file; ``joints`` in file (depth-first) order, End Sites included,
    so every parent comes before its children."""

    path: str
    joints: tuple[BvhJoint, ...]

    def channel_layout(self) -> list[tuple[str, str]]:
        """(joint name, channel) for every column of :attr:`BvhMotion.values`, in order."""
        return [(j.name, c) for j in self.joints for c in j.channels]

    def stored_layout(self) -> tuple[np.ndarray, list[tuple[str, str]]]:
        """How a BVH pose is stored: (column permutation from file order, (joint, dof) of
        each stored column).

        Each joint keeps its position channels first, then its rotation channels in the
        order they APPLY, the reverse of the file's listing ("Zrotation Yrotation Xrotation"
        means R = Rz Ry Rx, so rx applies first and is stored first): the ASF/AMC
        convention (DOFs "rx ry rz" give M = Rz Ry Rx), so that every per-bone Euler
        representation reads BVH rotations right. DOF names are rx/ry/rz/tx/ty/tz.
        ``values[:, perm]`` is the stored pose; ``np.argsort(perm)`` undoes it.
        """
        perm, names, col = [], [], 0
        layout = self.channel_layout()
        for j in self.joints:
            idx = list(range(col, col + len(j.channels)))
            col += len(j.channels)
            pos = [i for i, c in zip(idx, j.channels, strict=True) if c.endswith("position")]
            rot = [i for i, c in zip(idx, j.channels, strict=True) if c.endswith("rotation")]
            for i in pos + rot[::-1]:
                perm.append(i)
                c = layout[i][1]
                names.append((j.name, ("t" if c.endswith("position") else "r") + c[0].lower()))
        return np.asarray(perm, dtype=np.int64), names

    def content_hash(self) -> str:
        """sha256 of what was parsed (names, parents, offsets, channels), not of the bytes:
        files that differ only in whitespace, line ends or keyword case share a hash."""
        h = hashlib.sha256()
        for j in self.joints:
            h.update(repr((j.name, j.parent, j.offset, j.channels, j.end_site)).encode())
        return h.hexdigest()


@dataclass(frozen=True)
class BvhMotion:
    """The frames of a BVH file.

    ``values`` is (n_frames, n_channels) float64 laid out as
    :meth:`BvhSkeleton.channel_layout`, in the file's units (positions) and degrees
    (rotations), exactly as written. Frame line ``i`` (1-based) is row ``i - 1``.
    """

    path: str
    values: np.ndarray
    frame_time: float  # seconds

    @property
    def n_frames(self) -> int:
        return self.values.shape[0]

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time


def read_bvh(path, *, max_bytes: int = 512 * 2**20) -> tuple[BvhSkeleton, BvhMotion]:
    """Read a ``.bvh`` file, or a gzip-compressed one (recognised by its magic bytes).

    Parameters
    ----------
    path : path-like
    max_bytes : int
        Largest accepted size, after decompression. Compressed input is decompressed
        ``_CHUNK`` bytes at a time and refused as soon as it passes the limit, so a gzip bomb
        costs at most ``max_bytes`` of memory and the time to inflate that much.

    Returns
    -------
    (BvhSkeleton, BvhMotion)

    Raises
    ------
    ParseError
        ``path:line: what was expected``, for unreadable, oversized or malformed files.
    """
    return parse_bvh(_read_bytes(Path(path), max_bytes), path=str(path))


def parse_bvh(data: bytes, *, path: str = "<bytes>") -> tuple[BvhSkeleton, BvhMotion]:
    """:func:`read_bvh` on (uncompressed) bytes already in memory."""
    return _Parser(bytes(data), path).parse()


def _read_bytes(path: Path, max_bytes: int) -> bytes:
    if path.is_dir():
        raise ParseError(path, None, "is a directory, expected a BVH file")
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # (opening a FIFO would block)
            raise ParseError(path, None, "not a regular file, expected a BVH file")
        with open(path, "rb") as fh:
            compressed = fh.read(2) == b"\x1f\x8b"
            if not compressed:
                size = os.fstat(fh.fileno()).st_size
                if size > max_bytes:
                    raise ParseError(path, None, f"{size} bytes, more than max_bytes={max_bytes}")
                fh.seek(0)
                return fh.read()
        with gzip.open(path, "rb") as gz:
            chunks, total = [], 0
            while chunk := gz.read(min(_CHUNK, max_bytes + 1 - total)):
                total += len(chunk)
                if total > max_bytes:
                    raise ParseError(
                        path, None, f"decompresses to more than max_bytes={max_bytes} bytes"
                    )
                chunks.append(chunk)
            return b"".join(chunks)
    except (OSError, EOFError, zlib.error) as e:  # gzip.BadGzipFile is an OSError
        reason = getattr(e, "strerror", None) or e
        raise ParseError(path, None, f"cannot read file: {reason}") from e


class _Node:
    """A joint while its block is being read."""

    __slots__ = ("name", "parent", "line", "kind", "offset", "channels", "children")

    def __init__(self, name, parent, line, kind):
        self.name, self.parent, self.line, self.kind = name, parent, line, kind
        self.offset = None
        self.channels = None
        self.children = 0

    def describe(self) -> str:
        if self.kind == "End Site":
            return f"the End Site of {self.name!r} (line {self.line})"
        return f"{self.kind} {self.name!r} (line {self.line})"


class _Parser:
    def __init__(self, data: bytes, path: str):
        self.data = data
        self.path = path
        self.nodes: list[_Node] = []
        self.stack: list[int] = []  # open blocks
        self.pending: int | None = None  # declared, waiting for its '{'
        self.lines_of: dict[str, int] = {}  # joint name -> line of its definition
        self.last_line = 1

    def fail(self, line, msg):
        return ParseError(self.path, line, msg)

    def parse(self) -> tuple[BvhSkeleton, BvhMotion]:
        start = self._check_text()
        lines = self._lines(start)
        self._hierarchy(lines)
        joints = self._joints()
        n_frames, frame_time, frames_line, body_start, body_line = self._motion_header(lines)
        skeleton = BvhSkeleton(path=self.path, joints=joints)
        layout = skeleton.channel_layout()
        values = self._body(body_start, body_line, n_frames, layout, frames_line)
        return skeleton, BvhMotion(path=self.path, values=values, frame_time=frame_time)

    # -- text and lines -----------------------------------------------------------------

    def _check_text(self) -> int:
        """Refuse empty and binary input; the offset where the text starts (after a BOM)."""
        data = self.data
        if not data or data.isspace():
            raise self.fail(None, "empty file, expected a BVH file starting with HIERARCHY")
        if data.startswith(b"\x1f\x8b"):
            raise self.fail(None, "gzip-compressed data: read it with read_bvh")
        nul = data.find(b"\x00")
        if nul >= 0:
            line = _breaks(data, 0, nul) + 1
            raise self.fail(line, "binary data (a NUL byte), expected a text BVH file")
        return 3 if data.startswith(b"\xef\xbb\xbf") else 0

    def _lines(self, pos: int):
        """(line number, text, offset of its line break) of each non-blank line from ``pos``,
        which starts line 1; the text is stripped and decoded (UTF-8, else Latin-1)."""
        data, lineno = self.data, 1
        # The lines up to the first "MOTION" are split in one call when they are few bytes,
        # as a real hierarchy is; the rest with one regex search per line.
        motion = data.find(b"MOTION", pos, pos + _REGION)
        if motion >= 0:
            cut = _LINE_END.search(data, motion)
            cut = cut.start() if cut else len(data)
            for lineno, raw in enumerate(data[pos:cut].splitlines(keepends=True), 1):
                text = raw.strip()
                if text:
                    self.last_line = lineno
                    yield lineno, self._decode(text, lineno), pos + len(raw.rstrip(b"\r\n"))
                pos += len(raw)
        yield from self._searched_lines(pos, lineno)

    def _searched_lines(self, pos: int, lineno: int):
        """:meth:`_lines` from ``pos``, which is on line ``lineno``, in time linear in the
        bytes: one regex search per line, a scan to the next non-blank byte (the pattern starts
        with a character class, so nothing is retried) and on to the line end."""
        data, prev = self.data, pos
        lf_only = data.find(b"\r", pos) < 0
        for m in _LINE.finditer(data, pos):
            start, end = m.span()
            lineno += data.count(b"\n", prev, start) if lf_only else _breaks(data, prev, start)
            prev = end
            self.last_line = lineno
            yield lineno, self._decode(m.group().rstrip(), lineno), end

    def _decode(self, raw: bytes, lineno: int) -> str:
        if len(raw) > _MAX_LINE:
            raise self.fail(lineno, f"line longer than {_MAX_LINE} bytes, expected a BVH statement")
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            return raw.decode("latin-1")

    # -- hierarchy ----------------------------------------------------------------------

    def _hierarchy(self, lines) -> None:
        """Read from HIERARCHY through MOTION."""
        first = next(lines, None)
        if first is None:  # a byte-order mark alone
            raise self.fail(None, "empty file, expected a BVH file starting with HIERARCHY")
        lineno, text, _ = first
        if text.upper().split() != ["HIERARCHY"]:
            raise self.fail(lineno, f"expected 'HIERARCHY' as the first line, got {_short(text)!r}")
        for lineno, text, _ in lines:
            if text == "{" or text == "}":  # (most lines: a shortcut)
                self._brace(text, lineno)
                continue
            toks = text.split()
            i, j = 0, len(toks)
            while i < j and toks[i] in _BRACES:
                self._brace(toks[i], lineno)
                i += 1
            while j > i and toks[j - 1] in _BRACES:
                j -= 1
            if i < j and self._statement(toks[i:j], text, i, len(toks) - j, lineno):
                return
            for brace in toks[j:]:
                self._brace(brace, lineno)
        self._fail_at_end()

    def _fail_at_end(self):
        last = self.last_line
        if self.pending is not None:
            node = self.nodes[self.pending]
            raise self.fail(last, f"file ends after {node.describe()}: expected '{{'")
        if self.stack:
            node = self.nodes[self.stack[-1]]
            raise self.fail(
                last, f"file ends inside {node.describe()}: expected '}}' (truncated hierarchy)"
            )
        if not self.nodes:
            raise self.fail(last, "file ends before any ROOT: expected the hierarchy")
        raise self.fail(last, "file ends after the hierarchy: expected MOTION")

    def _statement(self, stmt, text, lead, trail, lineno) -> bool:
        """Apply one statement; True for MOTION (the end of the hierarchy)."""
        kw = stmt[0].upper()
        if kw in ("ROOT", "JOINT"):
            # The name verbatim: the text after the keyword, less the braces around it.
            name = text.split(None, lead + 1)[lead + 1] if len(stmt) > 1 else ""
            name = name.rsplit(None, trail)[0] if trail else name
            self._declare(name, kw, lineno)
        elif kw == "END":
            if len(stmt) != 2 or stmt[1].upper() != "SITE":
                raise self.fail(lineno, f"expected 'End Site', got {_short(' '.join(stmt))!r}")
            self._declare(None, "End Site", lineno)
        elif kw == "OFFSET":
            node = self._open_block("OFFSET", lineno)
            if node.offset is not None:
                raise self.fail(lineno, f"second OFFSET in {node.describe()}")
            node.offset = self._offset(stmt[1:], lineno)
        elif kw == "CHANNELS":
            node = self._open_block("CHANNELS", lineno)
            if node.kind == "End Site":
                raise self.fail(lineno, f"{node.describe()} takes no CHANNELS, only an OFFSET")
            if node.channels is not None:
                raise self.fail(lineno, f"second CHANNELS in {node.describe()}")
            node.channels = self._channels(stmt[1:], lineno)
        elif kw == "MOTION":
            if len(stmt) > 1 or trail:
                raise self.fail(lineno, "expected MOTION alone on its line")
            if self.pending is not None or self.stack or not self.nodes:
                self._fail_motion(lineno)
            return True
        else:
            where = self.nodes[self.stack[-1]].describe() if self.stack else "the hierarchy"
            raise self.fail(
                lineno,
                f"unknown keyword {_short(stmt[0])!r} in {where}: expected "
                + ("OFFSET, CHANNELS, JOINT, End Site or '}'" if self.stack else "ROOT or MOTION"),
            )
        return False

    def _fail_motion(self, lineno):
        if self.pending is not None:
            node = self.nodes[self.pending]
            raise self.fail(lineno, f"expected '{{' after {node.describe()}, got MOTION")
        if self.stack:
            node = self.nodes[self.stack[-1]]
            raise self.fail(lineno, f"MOTION inside {node.describe()}: expected '}}' first")
        raise self.fail(lineno, "MOTION before any ROOT: expected the hierarchy first")

    def _declare(self, name, kind, lineno):
        if self.pending is not None:
            node = self.nodes[self.pending]
            raise self.fail(lineno, f"expected '{{' after {node.describe()}, got {kind}")
        if kind == "ROOT":
            if self.stack:
                node = self.nodes[self.stack[-1]]
                raise self.fail(lineno, f"ROOT inside {node.describe()}: expected JOINT")
            if self.nodes:
                first = self.nodes[0]
                raise self.fail(
                    lineno,
                    f"second ROOT {name!r}: only one skeleton per file is supported "
                    f"(the first, {first.name!r}, is at line {first.line})",
                )
            parent = -1
        else:
            if not self.stack:
                raise self.fail(lineno, f"{kind} outside any joint: expected ROOT or MOTION")
            parent = self.stack[-1]
            owner = self.nodes[parent]
            if owner.kind == "End Site":
                raise self.fail(lineno, f"{kind} inside {owner.describe()}: expected OFFSET")
            missing = [k for k in ("OFFSET", "CHANNELS") if getattr(owner, k.lower()) is None]
            if missing:
                raise self.fail(
                    lineno,
                    f"{kind} before the {' and '.join(missing)} of {owner.describe()}: "
                    "expected OFFSET and CHANNELS before its first child",
                )
            owner.children += 1
        if kind == "End Site":
            name = self.nodes[parent].name
        else:
            if not name:
                raise self.fail(lineno, f"expected a joint name after {kind}")
            if name in self.lines_of:
                raise self.fail(
                    lineno, f"joint {name!r} is defined twice (first at line {self.lines_of[name]})"
                )
            self.lines_of[name] = lineno
        self.nodes.append(_Node(name, parent, lineno, kind))
        self.pending = len(self.nodes) - 1

    def _brace(self, brace, lineno):
        if brace == "{":
            if self.pending is None:
                raise self.fail(
                    lineno, "unexpected '{': expected one only after ROOT, JOINT or End Site"
                )
            self.stack.append(self.pending)
            self.pending = None
            return
        if self.pending is not None:
            node = self.nodes[self.pending]
            raise self.fail(lineno, f"expected '{{' after {node.describe()}, got '}}'")
        if not self.stack:
            raise self.fail(lineno, "unexpected '}': no joint is open")
        node = self.nodes[self.stack.pop()]
        if node.offset is None:
            raise self.fail(lineno, f"{node.describe()} closes without an OFFSET")
        if node.channels is None and node.kind != "End Site":
            raise self.fail(lineno, f"{node.describe()} closes without CHANNELS")

    def _open_block(self, kw, lineno) -> _Node:
        if self.pending is not None:
            node = self.nodes[self.pending]
            raise self.fail(lineno, f"expected '{{' after {node.describe()}, got {kw}")
        if not self.stack:
            raise self.fail(lineno, f"{kw} outside any joint: expected ROOT or MOTION")
        node = self.nodes[self.stack[-1]]
        if node.children:
            raise self.fail(
                lineno, f"{kw} after the first child of {node.describe()}: expected it before"
            )
        return node

    def _offset(self, toks, lineno) -> tuple[float, float, float]:
        if len(toks) != 3:
            raise self.fail(
                lineno, f"OFFSET: expected 3 numbers, got {len(toks)}: {_short(' '.join(toks))!r}"
            )
        return tuple(self._number(t, lineno, "OFFSET") for t in toks)

    def _number(self, tok, lineno, what) -> float:
        try:
            value = float(tok)
        except ValueError:
            value = math.nan
        # (float() also takes "1_000" and non-ASCII digits, which no BVH writer means.)
        if not math.isfinite(value) or "_" in tok or not tok.isascii():
            raise self.fail(lineno, f"{what}: expected a finite number, got {_short(tok)!r}")
        return value

    def _channels(self, toks, lineno) -> tuple[str, ...]:
        channels = _channel_list(tuple(toks))
        if isinstance(channels, str):
            raise self.fail(lineno, channels)
        return channels

    def _joints(self) -> tuple[BvhJoint, ...]:
        taken = set(self.lines_of)
        joints = []
        for node in self.nodes:
            name = node.name
            if node.kind == "End Site":
                name, k = f"{node.name}_end", 1
                while name in taken:
                    k += 1
                    name = f"{node.name}_end{k}"
                taken.add(name)
            joints.append(
                BvhJoint(
                    name=name,
                    parent=node.parent,
                    offset=node.offset,
                    channels=node.channels or (),
                    end_site=node.kind == "End Site",
                )
            )
        return tuple(joints)

    # -- motion -------------------------------------------------------------------------

    def _motion_header(self, lines):
        """(n_frames, frame_time, line of Frames:, offset and line number of the body)."""
        frames_line, value, _ = self._keyed(lines, "frames", "'Frames: <count>' after MOTION")
        if not (value.isdigit() and value.isascii()):
            raise self.fail(
                frames_line, f"Frames: expected a whole number of frames, got {_short(value)!r}"
            )
        n_frames = int(value)
        if n_frames == 0:
            # A clip of no frames has no motion to store, encode or show (and broke every
            # later stage); refused like an AMC without frames.
            raise self.fail(frames_line, "no frames: 'Frames: 0', expected at least one frame")
        time_line, value, end = self._keyed(
            lines, "frame time", "'Frame Time: <seconds>' after Frames"
        )
        body_start = min(end + (2 if self.data.startswith(b"\r\n", end) else 1), len(self.data))
        try:
            seconds = float(value) if value.isascii() and "_" not in value else math.nan
        except ValueError:
            seconds = math.nan
        if not math.isfinite(seconds) or seconds <= 0:
            raise self.fail(
                time_line,
                f"Frame Time: expected a positive number of seconds, got {_short(value)!r}",
            )
        return n_frames, seconds, frames_line, body_start, time_line + 1

    def _keyed(self, lines, key, expected) -> tuple[int, str, int]:
        """(line number, value, offset of the line break) of a ``key: value`` line."""
        item = next(lines, None)
        if item is None:
            raise self.fail(self.last_line, f"file ends: expected {expected}")
        lineno, text, after = item
        head, colon, value = text.partition(":")
        if not colon or " ".join(head.split()).lower() != key:
            raise self.fail(lineno, f"expected {expected}, got {_short(text)!r}")
        return lineno, value.strip(), after

    def _body(self, start, first_line, n_frames, layout, frames_line) -> np.ndarray:
        """The frame lines of ``data[start:]`` (which starts line ``first_line``) as
        (n_frames, n_channels) float64."""
        n_channels = len(layout)
        body = _Body(self.data, start, first_line, layout)
        lines, counts = body.lines, body.counts
        if n_channels == 0:
            if lines.size:
                raise self.fail(
                    first_line + lines[0], "values in MOTION, but the hierarchy has no channels"
                )
            return np.zeros((n_frames, 0))
        wrong = np.flatnonzero(counts[:n_frames] != n_channels)
        values = np.empty(body.ends.size)
        failed = _parse_into(values, body.text, body.ends)
        if failed is not None:
            line, msg = body.bad_text(*failed)
            if not wrong.size or line - first_line <= lines[wrong[0]]:
                raise self.fail(line, msg)
        if wrong.size:
            i = int(wrong[0])
            raise self.fail(
                first_line + lines[i],
                f"frame {i + 1}: {counts[i]} values, expected {n_channels} "
                "(one per channel of the hierarchy)",
            )
        if lines.size > n_frames:
            raise self.fail(
                first_line + lines[n_frames],
                f"frame line {n_frames + 1}, but 'Frames:' (line {frames_line}) declares "
                f"only {n_frames}",
            )
        if lines.size < n_frames:
            has = (
                f"only {lines.size} frame lines (the last at line {first_line + lines[-1]})"
                if lines.size
                else "no frame lines"
            )
            raise self.fail(
                frames_line, f"'Frames:' declares {n_frames} frames, but the file has {has}"
            )
        finite = usable(values)
        if not finite.all():
            t = int(np.argmin(finite))
            line, what = body.where(t)
            raise self.fail(
                line,
                f"{what}: {_short(body.token(t))!r} is not a finite number of magnitude "
                f"<= {MAX_ABS_VALUE:g}",
            )
        return values.reshape(n_frames, n_channels)


class _Body:
    """The tokens and the frame lines of a MOTION body, and where in the file they are.

    A token is known by its end alone (``ends``), its text running from the previous end:
    the parse trims the blanks in front, and the tokens of a line are those that end in it."""

    def __init__(self, data: bytes, start: int, first_line: int, layout):
        n = len(data) - start
        self.text = text = np.frombuffer(data, np.uint8, n, start)
        self.first_line, self.layout = first_line, layout
        nonspace = np.empty(n + 1, bool)
        np.greater(text, _SPACE, out=nonspace[:-1])
        nonspace[-1] = False
        self.ends = np.flatnonzero(nonspace[:-1] > nonspace[1:])  # last byte of a token, +1
        self.ends += 1
        # Line ends: each LF, and each CR not followed by LF.
        self.breaks = text == 10
        if data.find(b"\r", start) >= 0:
            lone_cr = text == 13
            lone_cr[:-1] &= ~self.breaks[1:]
            self.breaks |= lone_cr
        self.lines, self.first, self.counts = _frame_lines(self.ends, self.breaks)

    def token(self, t: int) -> str:
        return self.text[_origin(self.ends, t) : self.ends[t]].tobytes().strip().decode("latin-1")

    def where(self, t: int) -> tuple[int, str]:
        """(line number, "frame k, value j (joint channel)") of token t."""
        k = int(np.searchsorted(self.first, t, side="right")) - 1
        col = int(t - self.first[k])
        what = f" ({' '.join(self.layout[col])})" if col < len(self.layout) else ""
        return self.first_line + self.lines[k], f"frame {k + 1}, value {col + 1}{what}"

    def bad_text(self, lo: int, hi: int) -> tuple[int, str]:
        """(line number, message) for the first control byte or non-number among tokens
        [lo, hi), whose parse failed (so every byte before token lo is fine)."""
        span = self.text[: self.ends[hi - 1]]
        control = np.flatnonzero((span < _SPACE) & ~np.isin(span, _WHITESPACE))
        if control.size:
            at = int(control[0])
            line = self.first_line + int(np.count_nonzero(self.breaks[:at]))
            return line, f"control byte 0x{span[at]:02x}, expected numbers and spaces"
        t = _first_bad_token(self.text, self.ends, lo, hi)
        line, what = self.where(t)
        return line, f"{what}: expected a number, got {_short(self.token(t))!r}"


_WHITESPACE = np.frombuffer(b" \t\n\v\f\r", np.uint8)
_TOKENS_PER_CAST = 1 << 16


def _frame_lines(ends: np.ndarray, breaks: np.ndarray):
    """The lines that hold tokens: (line index, first token, token count), each (n_lines,).

    ``breaks`` marks the line ends. Whichever of tokens and lines are fewer is looked up among
    the others, so that a flood of either (a body of blank lines) costs one pass over the bytes,
    not one binary search per element."""
    n_tok = ends.size
    if n_tok == 0:
        return np.zeros((3, 0), np.intp)
    n_breaks = np.count_nonzero(breaks)
    if n_breaks < n_tok:
        line_start = np.empty(n_breaks + 1, np.intp)
        line_start[0] = 0
        line_start[1:] = np.flatnonzero(breaks)
        line_start[1:] += 1
        first = np.searchsorted(ends, line_start, side="right")
        count = np.diff(first, append=n_tok)
        lines = np.flatnonzero(count)
        return lines, first[lines], count[lines]
    # The line of each token, from the breaks between it and the next, counted in one pass
    # without listing them.
    line_of = np.empty(n_tok, np.intp)
    line_of[0] = np.count_nonzero(breaks[: ends[0]])
    if n_tok > 1:
        between = np.add.reduceat(breaks[: ends[-1]].view(np.uint8), ends[:-1], dtype=np.intp)
        np.cumsum(between, out=line_of[1:])
        line_of[1:] += line_of[0]
    first = np.flatnonzero(np.diff(line_of, prepend=-1))
    return line_of[first], first, np.diff(first, append=n_tok)


def _origin(ends: np.ndarray, t: int) -> int:
    """Where token t's text starts: the end of the previous one."""
    return int(ends[t - 1]) if t else 0


def _parse_into(out, body, ends) -> tuple[int, int] | None:
    """Parse every token into ``out``; None, or the token range of the first cast that failed.

    One Arrow cast per ``_TOKENS_PER_CAST`` tokens: a cast whose values fail costs far more per
    value than one that succeeds, and this bounds what a file of junk costs."""
    for lo in range(0, ends.size, _TOKENS_PER_CAST):
        hi = min(lo + _TOKENS_PER_CAST, ends.size)
        origin = _origin(ends, lo)
        values = parse_floats(body[origin:], ends[lo:hi] - origin)
        if values is None:
            return lo, hi
        out[lo:hi] = values
    return None


def _first_bad_token(body, ends, lo: int, hi: int) -> int:
    """The first token in [lo, hi) that is not a number (one is), by bisection: each probe is
    one cast over halves that shrink, so the search costs about two casts of the range.
    (Only whitespace stands between these tokens: control bytes were looked for first.)"""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        origin = _origin(ends, lo)
        if parse_floats(body[origin:], ends[lo:mid] - origin) is None:
            hi = mid
        else:
            lo = mid
    return lo


@functools.lru_cache(maxsize=1024)
def _channel_list(toks: tuple[str, ...]) -> tuple[str, ...] | str:
    """The channels of ``CHANNELS <toks>``, spelled canonically, or what is wrong with them.
    (Cached: a file repeats a handful of channel lists hundreds of times.)"""
    if not toks or not toks[0].isdigit() or not toks[0].isascii():
        return f"CHANNELS: expected a channel count, got {_short(toks[0]) if toks else ''!r}"
    count, names = int(toks[0]), toks[1:]
    if count != len(names):
        return f"CHANNELS declares {count} channels but names {len(names)}"
    out = []
    for name in names:
        canonical = _CANONICAL.get(name.lower())
        if canonical is None:
            return f"unknown channel {_short(name)!r}, expected one of {' '.join(CHANNEL_NAMES)}"
        if canonical in out:
            return f"CHANNELS names {canonical!r} twice"
        out.append(canonical)
    return tuple(out)


def _breaks(data: bytes, a: int, b: int) -> int:
    """Line breaks in ``data[a:b]``: LF, CRLF and lone CR each count once."""
    return data.count(b"\n", a, b) + data.count(b"\r", a, b) - data.count(b"\r\n", a, b)


def _short(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[:limit] + "..."
