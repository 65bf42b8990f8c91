"""Acclaim motion (AMC) reader, vectorized over the whole file.

An AMC body is ``frame number`` lines each followed by one line per bone
(``name v1 v2 ...``). Python never loops over frames or lines: the body is one uint8 array,
lines and tokens are found with array comparisons, bone names are blanked out so that one
numeric parse reads every value, and the values are scattered into an (n_frames, n_dofs)
matrix laid out in a fixed bone order. Every check (names, value counts, frame numbering,
finiteness) is an array operation too; only when one fails does Python look at the offending
line to write the message.

The work is linear in the file's size whatever the file holds: millions of blank or comment
lines, a whitespace run of megabytes between frames or inside a line, a line of millions of
values. No step scans a run of bytes once per byte in it (no backtracking regular expression,
no per-line Python loop over the header), and a token quoted in a message is cut short.
:class:`~.limits.ReadLimits` bounds the bytes (a ``.gz`` is decompressed only up to the limit)
and the frames.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocapdb.errors import ParseError

from .asf import Skeleton
from .limits import DEFAULT_LIMITS, ReadLimits, excerpt, read_input
from .numbers import MAX_ABS_VALUE, parse_fields, parse_floats, usable

_SPACE = 32
_PAD = 16  # bone names longer than this are not supported (CMU's longest has 9 bytes)
_HEADER_KEYWORDS = (":FULLY-SPECIFIED", ":DEGREES", ":RADIANS")
_STRIPPED = np.zeros(256, bool)  # the bytes that bytes.strip() removes
_STRIPPED[list(b" \t\n\v\f\r")] = True
_EVENT = ~_STRIPPED  # the bytes _scan_header looks at: solid ones and newlines
_EVENT[10] = True
_HEADER_WINDOW = 1024  # first bytes looked at for the header (real headers have ~100)


@dataclass(frozen=True)
class Motion:
    """The frames of one AMC file.

    ``values`` is (n_frames, n_dofs) float64, in degrees for angles and file units for
    translations, columns laid out as ``bone_order`` with each bone's DOFs in ASF order.
    Frame ``i`` of the file is row ``i - 1``.
    """

    path: str
    values: np.ndarray
    bone_order: tuple[str, ...]
    angle_unit: str  # as the file declared it ("deg" or "rad"); values are always degrees

    @property
    def n_frames(self) -> int:
        return self.values.shape[0]


def read_bytes(path, limits: ReadLimits = DEFAULT_LIMITS) -> bytes:
    """The bytes of an AMC file, ``.gz`` decompressed, at most ``limits.max_bytes`` of them;
    errors as :class:`ParseError`."""
    path = Path(path)
    return read_input(path, limits, "an AMC file", gz=path.name.endswith(".gz"))


def read_amc(
    path,
    skeleton: Skeleton,
    bone_order: tuple[str, ...] | None = None,
    *,
    limits: ReadLimits = DEFAULT_LIMITS,
) -> Motion:
    """Read an AMC file against its skeleton.

    Parameters
    ----------
    path : path-like
        ``.amc`` or ``.amc.gz``.
    skeleton : Skeleton
        The ASF the motion was captured with; every bone with DOFs must appear in every frame
        with exactly as many values as the ASF declares.
    bone_order : tuple of str, optional
        Column layout of the result. Default: the order of the first frame of this file.
    limits : ReadLimits
        Files over ``limits.max_bytes`` (decompressed) or with more than ``limits.max_frames``
        frames are refused; a ``.gz`` file is decompressed only up to the limit.

    Raises
    ------
    ParseError
        With the file, the 1-based line number and what was expected.
    """
    data = read_bytes(path, limits)
    return parse_amc(data, skeleton, path=str(path), bone_order=bone_order, limits=limits)


def parse_amc(
    data: bytes,
    skeleton: Skeleton,
    *,
    path: str = "<bytes>",
    bone_order=None,
    limits: ReadLimits = DEFAULT_LIMITS,
) -> Motion:
    """:func:`read_amc` on bytes already in memory."""
    if len(data) > limits.max_bytes:
        raise ParseError(
            path, None, f"size exceeds limit of {limits.max_bytes} bytes (ReadLimits.max_bytes)"
        )
    return _AmcParser(data, skeleton, path, limits).parse(bone_order)


class _AmcParser:
    def __init__(self, data: bytes, skeleton: Skeleton, path: str, limits=DEFAULT_LIMITS):
        self.data = data
        self.skeleton = skeleton
        self.path = path
        self.limits = limits
        self.counts = skeleton.dof_counts()
        self.names = ("root",) + tuple(b.name for b in skeleton.bones)
        self.index = {nm: i for i, nm in enumerate(self.names)}
        if not _names_hash_apart(self.names):
            raise self.fail(
                None,
                f"the ASF {Path(skeleton.path).name} has bone names that this reader cannot "
                f"tell apart (it compares the first {_PAD} bytes of a name)",
            )

    def fail(self, line, msg):
        return ParseError(self.path, line, msg)

    # -- header -------------------------------------------------------------------------

    def header(self):
        """Parse the header lines; return (angle unit, body offset, lines before the body)."""
        data = self.data
        # (Both tests without copying the data: it may be large.)
        if not data or data.isspace():
            raise self.fail(None, "empty file, expected an AMC motion")
        if data.find(b"\x00", 0, 65536) >= 0 or data.find(b"\x00", max(len(data) - 65536, 0)) >= 0:
            raise self.fail(None, "binary data (NUL bytes), expected a text AMC motion")
        text, body_start, body_line, keyword_at = _scan_header(data)
        seen = self._header_keywords(text, keyword_at)
        lineno = body_line + 1
        if body_start is None:
            raise self.fail(body_line, "no frames: expected a frame number line after the header")
        if ":FULLY-SPECIFIED" not in seen:
            raise self.fail(lineno, "missing header ':FULLY-SPECIFIED' before the first frame")
        units = seen & {":DEGREES", ":RADIANS"}
        if len(units) != 1:
            raise self.fail(
                lineno, "expected exactly one of ':DEGREES' or ':RADIANS' before the first frame"
            )
        return ("rad" if ":RADIANS" in units else "deg"), body_start, body_line

    def _header_keywords(self, text: np.ndarray, at: np.ndarray) -> set[str]:
        """The keywords of the header lines that start with ``:`` at ``text[at]``; raises on
        the first unknown or repeated one, so that a header of a million keyword lines costs
        no more than four Python steps."""
        seen: set[str] = set()
        for pos in at.tolist():
            word = bytes(text[pos : pos + 64]).split()[0]
            key = word.decode("latin-1").upper()
            if key not in _HEADER_KEYWORDS:
                word = bytes(text[pos : _line_end(text, pos)]).split()[0].decode("latin-1")
                raise self.fail(
                    self._line_at(text, pos),
                    f"unknown header {excerpt(word)}, expected one of "
                    f"{', '.join(_HEADER_KEYWORDS)} or a frame number",
                )
            if key in seen:
                raise self.fail(self._line_at(text, pos), f"header {key!r} appears twice")
            seen.add(key)
        return seen

    @staticmethod
    def _line_at(text: np.ndarray, pos: int) -> int:
        return int(np.count_nonzero(text[:pos] == 10)) + 1

    # -- body ---------------------------------------------------------------------------

    def parse(self, bone_order) -> Motion:
        unit, offset, first_line = self.header()
        # Real files repeat frame 1's layout in every frame, which the fast path reads with
        # fewer, cheaper passes. It returns None on anything else, valid or not, and the
        # general path below (the reference behaviour, messages included) takes over.
        result = _read_repeated_frames(self, offset, bone_order)
        if result is None:
            result = self._read_body(offset, first_line, bone_order)
        out, order = result
        if unit == "rad":
            rot = [
                i
                for i, (_, dof, _) in enumerate(self.skeleton.dof_layout(order))
                if dof.startswith("r")
            ]
            out[:, rot] *= 180.0 / math.pi
        return Motion(path=self.path, values=out, bone_order=order, angle_unit=unit)

    def _read_body(self, offset, first_line, bone_order):
        """The general path: any layout, every check with its message; (values, bone order)."""
        n = len(self.data) - offset
        # A writable copy (names get blanked) framed by a leading space, so that token edges
        # always pair up, and _PAD trailing zeros, so that word reads never run off the end.
        buf = np.zeros(n + 1 + _PAD, np.uint8)
        buf[0] = _SPACE
        buf[1 : n + 1] = np.frombuffer(self.data, np.uint8, offset=offset)
        body, padded = buf[1 : n + 1], buf[1:]
        if n == 0 or body.max() > 126:
            bad = int(np.argmax(body > 126)) if n else 0
            raise self.fail(self._line_of(body, bad, first_line), "binary data, expected text")
        # CR, tab and LF are all <= 32: one comparison finds the tokens whatever the line ends.
        # Edge e of buf is between buf[e] and buf[e+1], i.e. just before body[e].
        nonspace = buf[: n + 2] > _SPACE
        edges = np.flatnonzero(nonspace[1:] != nonspace[:-1])
        tok_start, tok_end = edges[0::2], edges[1::2]
        # Lines are found from the tokens, not the other way round: blank lines carry
        # nothing, and a file may hold millions of them.
        tok_line = np.searchsorted(np.flatnonzero(body == 10), tok_start)  # 0-based
        first_tok = np.flatnonzero(np.diff(tok_line, prepend=-1))
        n_tok = np.diff(first_tok, append=tok_start.size)
        line_no = tok_line[first_tok] + first_line + 1
        head = body[tok_start[first_tok]]
        is_frame = (head >= 48) & (head <= 57)
        is_bone = ((head | 32) >= 97) & ((head | 32) <= 122)
        if not np.all(is_frame | is_bone):
            i = int(np.flatnonzero(~(is_frame | is_bone))[0])
            tok = self._tok(body, tok_start, tok_end, first_tok[i])
            raise self.fail(
                line_no[i], f"expected a bone name or a frame number, got {excerpt(tok)}"
            )
        if np.any(is_frame & (n_tok != 1)):
            i = int(np.flatnonzero(is_frame & (n_tok != 1))[0])
            raise self.fail(line_no[i], "a frame number line must hold the frame number alone")
        if not is_frame[0]:
            raise self.fail(line_no[0], "expected frame number 1 before the first bone line")
        max_frames = self.limits.max_frames
        if np.count_nonzero(is_frame) > max_frames:
            line = line_no[np.flatnonzero(is_frame)[max_frames]]
            raise self.fail(line, f"more than {max_frames} frames (ReadLimits.max_frames)")

        name_tok = first_tok[is_bone]
        bone_ids, names = self._bone_ids(
            padded, tok_start[name_tok], tok_end[name_tok], is_bone, line_no
        )
        frame_of_line = np.cumsum(is_frame) - 1
        n_frames = int(frame_of_line[-1]) + 1

        # Structure before numbers: a line of a million values is refused without parsing them.
        n_vals = n_tok - is_bone  # values on each line
        self._check_counts(bone_ids, is_bone, n_vals, frame_of_line, names, line_no)

        # Numbers: blank the bone names, then parse every remaining token at once.
        self._blank(padded, tok_start[name_tok], tok_end[name_tok])
        numeric_tok = np.ones(tok_start.size, bool)
        numeric_tok[name_tok] = False
        ends = tok_end[numeric_tok]
        values = parse_floats(body, ends)
        if values is None:
            numeric = np.flatnonzero(numeric_tok)
            self._raise_bad_number(body, ends, numeric, first_tok, line_no)
        bad = ~usable(values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            line = np.searchsorted(np.cumsum(n_vals), i, side="right")
            raise self.fail(
                line_no[line],
                f"value {values[i]} is not a finite number of magnitude <= {MAX_ABS_VALUE:g}",
            )

        self._check_frame_numbers(values, is_frame, n_vals, line_no)
        order = self._layout(bone_order, bone_ids, is_bone, frame_of_line, names)
        self._check_frames_complete(bone_ids, is_bone, frame_of_line, n_frames, names, line_no)

        out = self._regular(values, bone_ids, is_bone, n_frames, names, order)
        if out is None:
            out = self._scatter(
                values, is_bone, n_vals, bone_ids, frame_of_line, n_frames, names, order
            )
        return out, order

    @staticmethod
    def _blank(padded, starts, ends):
        """Overwrite the names with spaces, eight bytes at a time through unaligned words."""
        words = _words(padded)
        lengths = ends - starts
        for k in range(0, int(lengths.max(initial=0)), 8):
            sel = lengths > k
            at = starts[sel] + k
            mask = _MASKS[np.minimum(lengths[sel] - k, 8)]
            words[at] = (words[at] & ~mask) | (_SPACES & mask)

    def _regular(self, values, bone_ids, is_bone, n_frames, names, order):
        """Values as (n_frames, n_dofs) without a scatter, when every frame lists exactly the
        layout's bones in the layout's order (true of real files); else None."""
        ids = bone_ids[is_bone]
        want = np.array([self.index[nm] for nm in order])
        if ids.size != n_frames * want.size:
            return None
        if not np.array_equal(
            ids.reshape(n_frames, want.size), np.broadcast_to(want, (n_frames, want.size))
        ):
            return None
        return values.reshape(n_frames, -1)[:, 1:].copy()

    def _line_of(self, body, pos, first_line):
        return int(np.count_nonzero(body[:pos] == 10)) + first_line + 1

    @staticmethod
    def _tok(body, tok_start, tok_end, i):
        return body[tok_start[i] : tok_end[i]].tobytes().decode("latin-1")

    def _bone_ids(self, body, starts, ends, is_bone, line_no):
        """Index of each bone line's name in ``names`` (the ASF bones + root)."""
        names = list(self.names)
        table = _name_keys([nm.encode("latin-1") for nm in names])
        lengths = ends - starts
        # Each name becomes two uint64 words (its first 16 bytes, zero padded), read as
        # unaligned words; the body has _PAD spare zero bytes, so no read runs off its end.
        words = _words(body)
        lo = words[starts] & _MASKS[np.minimum(lengths, 8)]
        hi = words[starts + 8] & _MASKS[np.clip(lengths - 8, 0, 8)]
        words = (lo, hi)
        hashed = _mix(words[0], words[1])
        order = np.argsort(table["hash"])
        pos = order[np.searchsorted(table["hash"][order], hashed).clip(0, len(names) - 1)]
        unknown = (table["lo"][pos] != words[0]) | (table["hi"][pos] != words[1]) | (lengths > _PAD)
        if unknown.any():
            i = int(np.flatnonzero(unknown)[0])
            line = line_no[np.flatnonzero(is_bone)[i]]
            name = body[starts[i] : ends[i]].tobytes().decode("latin-1")
            asf = Path(self.skeleton.path).name
            if name in self.index:
                raise self.fail(
                    line, f"bone {excerpt(name)}: names over {_PAD} bytes are not supported"
                )
            raise self.fail(line, f"unknown bone {excerpt(name)}: the ASF {asf} has no such bone")
        full = np.full(is_bone.size, -1, np.int64)
        full[is_bone] = pos
        return full, names

    def _raise_bad_number(self, body, ends, numeric, first_tok, line_no):
        """Find the first number that parse_floats rejects (``ends`` are the numbers' ends,
        ``numeric`` their token indices) by bisection: each step parses the first half of what
        is left, so the search costs about one more parse of the file, where a float() per
        token would take seconds on a large file."""

        def text_before(k):  # where parse_floats' string for number k starts
            return 0 if k == 0 else int(ends[k - 1])

        lo, hi = 0, ends.size  # numbers lo to hi hold the first bad one
        while hi - lo > 1:
            mid = (lo + hi) // 2
            start = text_before(lo)
            if parse_floats(body[start:], ends[lo:mid] - start) is not None:
                lo = mid
            else:
                hi = mid
        # The string as parse_floats saw it: the token and the bytes before it that Arrow's
        # trim keeps (control bytes), bone names being blanked.
        text = body[text_before(lo) : ends[lo]].tobytes().decode("latin-1").strip()
        line = line_no[np.searchsorted(first_tok, numeric[lo], side="right") - 1]
        raise self.fail(line, f"expected a number, got {excerpt(text)}")

    def _check_counts(self, bone_ids, is_bone, n_vals, frame_of_line, names, line_no):
        declared = np.array([self.counts.get(nm, 0) for nm in names])
        expected = np.where(is_bone, declared[np.maximum(bone_ids, 0)], 1)
        wrong = np.flatnonzero(is_bone & (n_vals != expected))
        if wrong.size:
            i = int(wrong[0])
            name = names[bone_ids[i]]
            raise self.fail(
                line_no[i],
                f"frame {frame_of_line[i] + 1}: bone {name!r} has {n_vals[i]} values, "
                f"the ASF declares {expected[i]}",
            )

    def _check_frame_numbers(self, values, is_frame, n_vals, line_no):
        first_val = np.concatenate(([0], np.cumsum(n_vals)[:-1]))
        numbers = values[first_val[is_frame]]
        lines = line_no[is_frame]
        expected = np.arange(1, numbers.size + 1)
        if np.array_equal(numbers, expected):
            return
        i = int(np.flatnonzero(numbers != expected)[0])
        got = numbers[i]
        shown = int(got) if got == int(got) else got
        if got != int(got):
            why = "is not an integer"
        elif i == 0:
            why = "the first frame must be 1"
        elif got == numbers[i - 1]:
            why = f"duplicate frame number (frame {shown} appears twice)"
        elif got < numbers[i - 1]:
            why = f"frames out of order (after frame {int(numbers[i - 1])})"
        else:
            why = f"frame-number gap (expected {i + 1} after frame {i})"
        raise self.fail(lines[i], f"frame number {shown}: {why}")

    def _layout(self, bone_order, bone_ids, is_bone, frame_of_line, names):
        needed = {nm for nm, c in self.counts.items() if c > 0}
        if bone_order is None:
            first = bone_ids[is_bone & (frame_of_line == 0)]
            bone_order = tuple(names[i] for i in first if names[i] in needed)
        got = set(bone_order)
        if got != needed:
            extra = sorted(got - needed)
            missing = sorted(needed - got)
            msg = f"the bones of frame 1 do not match the ASF {Path(self.skeleton.path).name}"
            if missing:
                msg += f": missing {', '.join(missing)}"
            if extra:
                msg += f"; not in the ASF's DOF bones: {', '.join(extra)}"
            raise self.fail(None, msg)
        return tuple(bone_order)

    def _check_frames_complete(self, bone_ids, is_bone, frame_of_line, n_frames, names, line_no):
        """Every bone with DOFs exactly once in every frame. (By sorting (frame, bone) keys:
        a table of n_frames x n_bones counts could be huge for a hostile skeleton.)"""
        needed = np.array([self.counts.get(nm, 0) > 0 for nm in names])
        ids = bone_ids[is_bone]
        sel = needed[ids]
        ids, frames, lines = ids[sel], frame_of_line[is_bone][sel], line_no[is_bone][sel]
        key = frames * len(names) + ids
        order = np.argsort(key, kind="stable")  # equal keys stay in file order
        ranked = key[order]
        twice = np.flatnonzero(ranked[1:] == ranked[:-1])
        if twice.size:
            k = int(twice[0])  # the first (frame, bone) that repeats; its second line
            f, b = divmod(int(ranked[k]), len(names))
            raise self.fail(lines[order[k + 1]], f"frame {f + 1}: bone {names[b]!r} appears twice")
        per_frame = np.bincount(frames, minlength=n_frames)
        short = np.flatnonzero(per_frame < np.count_nonzero(needed))
        if short.size:
            f = int(short[0])
            present = set(ids[frames == f].tolist())
            name = next(nm for i, nm in enumerate(names) if needed[i] and i not in present)
            frame_line = line_no[~is_bone][f]
            what = f"frame {f + 1}: bone {name!r} is missing"
            if f == n_frames - 1:
                what += " (truncated last frame?)"
            raise self.fail(frame_line, what)

    def _scatter(self, values, is_bone, n_vals, bone_ids, frame_of_line, n_frames, names, order):
        n_dofs = sum(self.counts[nm] for nm in order)
        offset = np.zeros(len(names), np.int64)
        start = 0
        for nm in order:
            offset[self.index[nm]] = start
            start += self.counts[nm]
        line_of_val = np.repeat(np.arange(n_vals.size), n_vals)
        first_val = np.concatenate(([0], np.cumsum(n_vals)[:-1]))
        within = np.arange(values.size) - first_val[line_of_val]
        on_bone = is_bone[line_of_val]
        lines = line_of_val[on_bone]
        dest = frame_of_line[lines] * n_dofs + offset[bone_ids[lines]] + within[on_bone]
        out = np.empty(n_frames * n_dofs, np.float64)
        out[dest] = values[on_bone]
        return out.reshape(n_frames, n_dofs)


def _scan_header(data: bytes):
    """Find where the body starts: (text, start, line, keywords).

    ``text`` is a uint8 view of the bytes looked at, ``start`` the offset of the first line
    that is neither blank, nor a ``#`` comment, nor a ``:`` keyword (None if there is none),
    ``line`` its 0-based line number (if none, the number of lines in the file) and
    ``keywords`` the offsets of the ``:`` of the keyword lines before it.

    The window looked at grows by 4x until it holds the first body line, so that the work is
    linear in the header's size however many blank or comment lines it has, and small for a
    real file."""
    size = _HEADER_WINDOW
    while True:
        size = min(size, len(data))
        text = np.frombuffer(data, np.uint8, size)
        # The newlines and the solid (non-blank) bytes in file order: a line's first solid
        # byte is one that comes first or right after a newline.
        events = np.flatnonzero(_EVENT[text])
        newline = text[events] == 10
        first = ~newline & np.concatenate(([True], newline[:-1]))
        heads = events[first]
        kind = text[heads]
        body = (kind != ord("#")) & (kind != ord(":"))
        if body.any():
            k = int(np.argmax(body))
            start = data.rfind(b"\n", 0, int(heads[k])) + 1
            keywords = heads[:k][kind[:k] == ord(":")]
            return text, start, int(np.count_nonzero(text[:start] == 10)), keywords
        if size == len(data):
            n_lines = int(np.count_nonzero(newline)) + (not data.endswith(b"\n"))
            return text, None, n_lines, heads[kind == ord(":")]
        size *= 4


def _line_end(text: np.ndarray, at: int) -> int:
    """End (exclusive) of the line that holds ``text[at]``."""
    ends = np.flatnonzero(text[at:] == 10)
    return at + int(ends[0]) if ends.size else text.size


_MASKS = np.array([(1 << (8 * k)) - 1 for k in range(9)], np.uint64)
_SPACES = np.uint64(0x2020202020202020)


def _words(buf: np.ndarray) -> np.ndarray:
    """uint64 view of ``buf`` starting at every byte (unaligned, overlapping, writable)."""
    return np.ndarray((buf.size - 8,), np.uint64, buffer=buf, strides=(1,))


def _mix(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        return lo ^ (hi * np.uint64(0x9E3779B97F4A7C15))


def _name_keys(names: list[bytes]) -> dict[str, np.ndarray]:
    padded = [nm[:_PAD].ljust(_PAD, b"\0") for nm in names]
    lo = np.array([int.from_bytes(p[:8], "little") for p in padded], np.uint64)
    hi = np.array([int.from_bytes(p[8:], "little") for p in padded], np.uint64)
    keys = {"lo": lo, "hi": hi, "hash": _mix(lo, hi)}
    if np.unique(keys["hash"]).size != len(names):
        raise ValueError("two bone names of the ASF hash alike or repeat")  # astronomically rare
    return keys


# -- fast path: every frame repeats the layout of frame 1 ----------------------------------
#
# The body is split at *every* separator byte (<= 32), so a field is the possibly empty run of
# text after one separator: "\n1\nroot 5.1 -2\r\n" is fields "1", "root", "5.1", "-2", ""
# after separators "\n", "\n", " ", " ", "\r". When each frame has the same separator bytes,
# the same empty fields and the same bone names as frame 1, the fields form an
# (n_frames, n_fields) grid whose columns mean the same in every row: frame 1 is read in
# Python, the other rows only compared with it, and the numbers parsed in place
# (numbers.parse_fields). This needs neither token ends, nor line starts, nor name lookups.

# A newline, then a digit: where frame 2's number starts. Fixed width, so a search is linear
# (an earlier "[\x00- ]*\n[0-9]" rescanned a whitespace run from each of its bytes: quadratic).
_LINE_DIGIT = re.compile(rb"\n[0-9]")
_WHITESPACE = bytes(range(_SPACE + 1))
_TRIMMED = frozenset(b" \t\n\v\f\r")  # the whitespace Arrow's ascii_ltrim_whitespace removes
_TAIL = 64  # trailing whitespace looked at; a longer run is left to the general path


@dataclass(frozen=True)
class _Template:
    """Frame 1 as fields, the layout every frame must repeat."""

    numeric: np.ndarray  # (n_fields,) bool: the frame number and the values
    frame_field: int
    columns: list[int]  # the value fields in output order
    empty: np.ndarray  # (n_fields,) bool: the fields with no text
    names: np.ndarray  # fields holding a bone name, longest name first
    name_bytes: np.ndarray  # (longest + 1, n_names) uint8: each name, then its separator
    name_counts: list[int]  # per byte j: how many names have a byte j (separator included)
    order: tuple[str, ...]


def _read_repeated_frames(parser: _AmcParser, offset: int, bone_order):
    """(values, bone order) when every frame repeats frame 1's layout and the file is valid;
    else None (the general path then reads it, or says what is wrong)."""
    # _template reads frame 1 field by field in Python: a frame padded with a long run of
    # whitespace (a field per byte) is left to the general path, which is vectorized.
    max_fields = 4 * (2 + len(parser.names) + sum(parser.counts.values()))
    framed = _framed_body(parser.data, offset, max_fields)
    if framed is None:
        return None
    buf, size, frame_2 = framed
    seps = np.flatnonzero(buf[:size] <= _SPACE)
    n_fields = int(np.searchsorted(seps, frame_2))
    n_frames, rest = divmod(seps.size - 1, n_fields)
    if rest or n_frames > parser.limits.max_frames:
        return None
    template = _template(parser, buf, seps[: n_fields + 1], bone_order)
    if template is None:
        return None
    grid = seps[:-1].reshape(n_frames, n_fields)  # the separator before each field
    heads = buf[1:][grid]  # the first byte of each field (a separator if the field is empty)
    if not _repeats(buf, grid, heads, template):
        return None
    values = parse_fields(buf, seps, np.tile(template.numeric, n_frames), heads.reshape(-1))
    if values is None:
        return None
    values = values.reshape(n_frames, n_fields)
    if not np.array_equal(values[:, template.frame_field], np.arange(1, n_frames + 1)):
        return None
    out = np.take(values, template.columns, axis=1)
    if not usable(out).all():
        return None
    return out, template.order


def _framed_body(data: bytes, offset: int, max_fields: int):
    """(buf, size, i): a writable copy of the body as n_frames copies of frame 1's layout,
    ``buf[i]`` being the newline before frame 2; None if there is no frame 2 (or the file ends
    in a long run of whitespace).

    buf[0] is a newline, like the one before every later frame number; then the body without
    its trailing whitespace, then frame 1's line break, which is what would precede frame
    n + 1; then spare zero bytes up from ``size``, as parse_fields reads past the end."""
    found = _LINE_DIGIT.search(data, offset)
    if found is None:
        return None
    digit = found.end() - 1
    frame_1 = np.frombuffer(data, np.uint8, digit - offset, offset)
    if np.count_nonzero(frame_1 <= _SPACE) > max_fields:
        return None  # (see _read_repeated_frames)
    # Frame 1's line break: the whitespace run that ends in that newline (a copy of frame 1,
    # linear like the search).
    last = offset + len(data[offset : found.start()].rstrip(_WHITESPACE))
    tail = data[max(offset, len(data) - _TAIL) :]
    kept = tail.rstrip(_WHITESPACE)
    if not kept:
        return None
    line_break = np.frombuffer(data, np.uint8, digit - last, last)
    n = len(data) - (len(tail) - len(kept)) - offset
    size = 1 + n + line_break.size
    buf = np.empty(size + 8, np.uint8)
    buf[0] = 10
    buf[1 : n + 1] = np.frombuffer(data, np.uint8, n, offset)
    buf[n + 1 : size] = line_break
    buf[size:] = 0
    return buf, size, digit - offset  # data[j] is buf[j - offset + 1]


def _template(parser: _AmcParser, buf, seps, bone_order) -> _Template | None:
    """Frame 1 (the fields after ``seps[:-1]``) read field by field; None unless it is a plain
    valid frame: the frame number alone on its line, then bone lines, each bone known, once,
    with as many values as the ASF declares, and every bone with DOFs present."""
    names = parser.names  # (told apart by the name table: _AmcParser checks)
    before = buf[seps].tolist()  # the separator byte before each field (and after the last)
    if not _TRIMMED.issuperset(before):
        return None  # other control bytes: parse_floats does not trim them, so it fails there
    starts, ends = (seps[:-1] + 1).tolist(), seps[1:].tolist()
    text = buf[: ends[-1]].tobytes()
    lines = _lines(before, starts, ends)
    if not lines or len(lines[0]) != 1 or not 48 <= text[starts[lines[0][0]]] <= 57:
        return None
    frame, *bone_lines = lines
    counts, known = parser.counts, set(names)
    values_of: dict[str, list[int]] = {}  # value fields of each bone line
    for k, *vals in bone_lines:
        word = text[starts[k] : ends[k]]
        name = word.decode("latin-1")
        if not (
            97 <= word[0] | 32 <= 122
            and name in known
            and name not in values_of
            and len(word) <= _PAD
            and max(word) <= 126
            and len(vals) == counts.get(name, 0)
        ):
            return None
        values_of[name] = vals
    needed = {nm for nm, c in counts.items() if c > 0}
    if bone_order is None:
        bone_order = tuple(nm for nm in values_of if nm in needed)
    order = tuple(bone_order)
    if len(set(order)) != len(order) or set(order) != needed or not needed <= values_of.keys():
        return None
    numeric = np.zeros(len(starts), bool)
    numeric[frame[0]] = True
    numeric[[k for vals in values_of.values() for k in vals]] = True
    # Each name with the separator after it: matching those bytes also pins the name's length.
    name_fields = sorted((line[0] for line in bone_lines), key=lambda k: starts[k] - ends[k])
    words = [text[starts[k] : ends[k]] + bytes([before[k + 1]]) for k in name_fields]
    longest = len(words[0]) if words else 0
    name_bytes = np.frombuffer(b"".join(w.ljust(longest, b"\0") for w in words), np.uint8)
    lengths = np.array([len(w) for w in words])
    return _Template(
        numeric=numeric,
        frame_field=frame[0],
        columns=[k for nm in order for k in values_of[nm]],
        empty=seps[1:] - seps[:-1] == 1,
        names=np.array(name_fields, np.intp),
        name_bytes=name_bytes.reshape(len(words), longest).T.copy(),
        name_counts=(lengths[:, None] > np.arange(longest)).sum(0).tolist(),
        order=order,
    )


def _lines(before: list[int], starts: list[int], ends: list[int]) -> list[list[int]]:
    """The non-empty fields of each line: a line starts at the first field after a newline.
    (A plain loop: a frame has about a hundred fields, too few for numpy to pay off.)"""
    lines: list[list[int]] = []
    new_line = True
    for k, (sep, start, end) in enumerate(zip(before[:-1], starts, ends, strict=True)):
        new_line = new_line or sep == 10
        if start < end:
            if new_line:
                lines.append([])
                new_line = False
            lines[-1].append(k)
    return lines


@functools.lru_cache(maxsize=64)
def _names_hash_apart(names: tuple[str, ...]) -> bool:
    """Whether the general path's name table accepts these names (it raises otherwise)."""
    try:
        _name_keys([nm.encode("latin-1") for nm in names])
    except ValueError:  # UnicodeEncodeError included
        return False
    return True


def _repeats(buf, grid, heads, t: _Template) -> bool:
    """Whether every row of ``grid`` (the separators before one frame's fields) repeats the
    template: the same separator bytes, the same empty fields and the same bone names. The
    values are not compared; parse_fields checks them."""
    seps = buf[grid]
    if not (seps == seps[0]).all():
        return False
    if t.empty.any() and not ((heads <= _SPACE) == t.empty).all():
        return False
    # One row per name, so that the names still long enough for byte j are a contiguous block.
    at = np.ascontiguousarray(grid[:, t.names].T)
    for j, k in enumerate(t.name_counts):  # byte j of the k names that have one
        if not (buf[1 + j :][at[:k]] == t.name_bytes[j, :k, None]).all():
            return False
    return True
