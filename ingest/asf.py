"""Acclaim skeleton (ASF) reader.

An ASF file declares units, the root and every bone (name, direction, length, the local axis
with its Euler order, the DOFs and their limits) and a hierarchy. Sections may come in any order,
lines may end in CRLF and comments may hold Latin-1 bytes (HDM05 headers do), so the file is
decoded as Latin-1, which never fails, and every reported line number is 1-based in the file.

Any file is read in time linear in its size. numpy finds the lines that hold something, so
blank lines, comments and the sections nothing reads (``:documentation``, writers' own) cost no
Python step each. The lines Python does read are bounded by the bones
(``ReadLimits.max_bones``): a keyword may appear once in a bone block, a unit, a root keyword
and a hierarchy parent once in their sections, and a line holds at most ``max_bones + 1``
fields. The hierarchy is checked in linear time, a chain of thousands of bones included. Every
number must be finite, but for the ``inf`` that limits may spell (``(-inf inf)``).
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mocapdb.errors import ParseError

from .limits import DEFAULT_LIMITS, ReadLimits, excerpt, read_input
from .parts import part_of

VALID_DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
_KNOWN_SECTIONS = {
    ":version",
    ":name",
    ":units",
    ":documentation",
    ":root",
    ":bonedata",
    ":hierarchy",
}


@dataclass(frozen=True)
class Bone:
    """One ``begin ... end`` block of ``:bonedata``."""

    name: str
    id: int | None
    direction: tuple[float, float, float]
    length: float
    axis: tuple[float, float, float]
    axis_order: str
    dofs: tuple[str, ...]
    limits: tuple[tuple[float, float], ...]
    parent: str | None = None


@dataclass(frozen=True)
class Skeleton:
    """A parsed ASF file.

    ``root_order`` lists the root DOFs in the order the AMC root line gives them,
    e.g. ``('tx', 'ty', 'tz', 'rx', 'ry', 'rz')``; ``bones`` keeps the ``:bonedata`` order,
    bones without DOFs (``lhipjoint``) included.
    """

    path: str
    name: str
    version: str | None
    units: dict = field(hash=False)
    root_order: tuple[str, ...]
    root_axis: str
    root_position: tuple[float, float, float]
    root_orientation: tuple[float, float, float]
    bones: tuple[Bone, ...]

    @property
    def angle_unit(self) -> str:
        return self.units.get("angle", "deg")

    def bone(self, name: str) -> Bone:
        return self._by_name[name]

    @functools.cached_property
    def _by_name(self) -> dict[str, Bone]:
        # (A dict, not a scan: dof_layout looks up every bone, quadratic on a large skeleton.)
        return {b.name: b for b in self.bones}

    def dof_counts(self) -> dict[str, int]:
        """DOFs per AMC line name, the root included; bones without DOFs left out."""
        counts = {"root": len(self.root_order)}
        counts.update({b.name: len(b.dofs) for b in self.bones if b.dofs})
        return counts

    def children(self) -> dict[str, tuple[str, ...]]:
        out: dict[str, list[str]] = {"root": []}
        for b in self.bones:
            out.setdefault(b.name, [])
        for b in self.bones:
            out.setdefault(b.parent or "root", []).append(b.name)
        return {k: tuple(v) for k, v in out.items()}

    def dof_layout(self, bone_order: tuple[str, ...]) -> list[tuple[str, str, str]]:
        """(bone, dof, part) for every value of a pose vector laid out in ``bone_order``."""
        out = []
        for name in bone_order:
            dofs = self.root_order if name == "root" else self.bone(name).dofs
            out.extend((name, d, part_of(name, d)) for d in dofs)
        return out

    def content_hash(self) -> str:
        """sha256 of what was parsed, so CRLF and comment differences do not count."""
        h = hashlib.sha256()
        h.update(repr((self.units, self.root_order, self.root_axis)).encode())
        for b in self.bones:
            h.update(repr((b.name, b.direction, b.length, b.axis, b.axis_order, b.dofs)).encode())
            h.update(repr((b.limits, b.parent)).encode())
        return h.hexdigest()


def read_asf(path, *, limits: ReadLimits = DEFAULT_LIMITS) -> Skeleton:
    """Parse an ASF file; raise :class:`ParseError` (path:line: reason) on anything malformed.

    ``limits`` bounds the file's size (``max_bytes``) and its bones (``max_bones``).
    """
    path = Path(path)
    data = read_input(path, limits, "an ASF file")
    if not data.strip():
        raise ParseError(path, None, "empty file, expected an ASF skeleton")
    if b"\x00" in data:
        raise ParseError(path, None, "binary data (NUL bytes), expected a text ASF skeleton")
    return _Parser(path, data, limits).parse()


_MAX_SECTIONS = 64  # ASF has seven; writers add a few of their own, never dozens
_MAX_UNITS = 64  # real files declare mass, length and angle
_READ_WHOLE = {":units", ":root", ":bonedata", ":hierarchy"}  # sections read line by line
_FIRST_LINE_ONLY = {":name", ":version"}
# What str.split() splits Latin-1 text at, so that numpy and Python agree on a line's start.
_WHITE = np.array([chr(i).isspace() for i in range(256)])


def _live_lines(data: bytes):
    """(heads, breaks): the offset of the first character of every line that holds something
    before its ``#`` comment, and the offsets of all line breaks, as arrays.

    Lines end at LF, CRLF or a lone CR, and nowhere else: str.splitlines would also break at
    0x85 and 0x0c, which a Latin-1 (or cp1252) comment may hold, and shift every line number
    after it."""
    text = np.frombuffer(data, np.uint8)
    is_break = text == 10
    lone_cr = text == 13
    lone_cr[:-1] &= ~is_break[1:]  # a CRLF breaks at its LF
    is_break |= lone_cr
    # Breaks and solid (non-blank) bytes in file order: a line's first solid byte is the first
    # event or follows a break. (Blank lines cost one element each and need no search.)
    events = np.flatnonzero(is_break | ~_WHITE[text])
    brk = is_break[events]
    first = ~brk
    first[1:] &= brk[:-1]
    heads = events[first]
    return heads[text[heads] != ord("#")], events[brk]


class _Parser:
    def __init__(self, path: Path, data: bytes, limits: ReadLimits):
        self.path = path
        self.limits = limits
        self.text = data.decode("latin-1")  # one character per byte: offsets carry over
        self.heads, self.breaks = _live_lines(data)
        self.most_fields = limits.max_bones + 1
        self.sections = np.flatnonzero(np.frombuffer(data, np.uint8)[self.heads] == ord(":"))

    def _where(self, lo: int, hi: int) -> tuple[list[int], list[int], list[int]]:
        """(line numbers, starts, ends) of live lines lo to hi. (Computed for the lines read
        only: the others may be millions.)"""
        heads, breaks = self.heads[lo:hi], self.breaks
        after = np.searchsorted(breaks, heads)  # breaks before: the 0-based line
        ends = breaks[np.minimum(after, breaks.size - 1)] if breaks.size else after
        ends = np.where(after < breaks.size, ends, len(self.text))
        return (after + 1).tolist(), heads.tolist(), ends.tolist()

    def _line_no(self, k: int) -> int:
        return self._where(k, k + 1)[0][0]

    def error(self, lineno, msg):
        return ParseError(self.path, lineno, msg)

    def _tokens(self, k: int) -> list[str]:
        """Tokens of live line k (never empty: the line starts with a character, not '#')."""
        (lineno,), (start,), (end,) = self._where(k, k + 1)
        return self._split(lineno, self.text[start:end])

    def _lines(self, lo: int, hi: int):
        """(line number, tokens) of live lines lo to hi, lazily: a section whose first lines
        are wrong costs nothing for its other lines."""
        text = self.text
        for chunk in range(lo, hi, 4096):
            where = self._where(chunk, min(chunk + 4096, hi))
            for lineno, start, end in zip(*where, strict=True):
                toks = self._split(lineno, text[start:end])
                if toks:
                    yield lineno, toks

    def _split(self, lineno: int, line: str) -> list[str]:
        """The tokens of a line before its comment. The longest line a skeleton needs is a
        hierarchy line (a parent and its children): a line of more tokens than that is
        refused before making millions of them."""
        most = self.most_fields
        toks = line.split("#", 1)[0].split(None, most)
        if len(toks) > most:
            raise self.error(lineno, f"more than {most} fields on one line")
        return toks

    def parse(self) -> Skeleton:
        n_live, at = self.heads.size, self.sections.tolist()
        if n_live and (not at or at[0] > 0):
            got = excerpt(self._tokens(0)[0])
            raise self.error(self._line_no(0), f"expected a ':section' keyword, got {got}")
        if len(at) > _MAX_SECTIONS:
            raise self.error(
                self._line_no(at[_MAX_SECTIONS]), f"more than {_MAX_SECTIONS} ':sections'"
            )
        sections: dict[str, object] = {}
        starts: dict[str, int] = {}
        for j, k in enumerate(at):
            toks = self._tokens(k)
            head, lineno = toks[0].lower(), self._line_no(k)
            if head not in _KNOWN_SECTIONS:
                # Writers add their own sections (CMU's ':namespace'); nothing here depends
                # on them, so they are skipped rather than refused.
                continue
            if head in sections:
                raise self.error(lineno, f"section {excerpt(toks[0])} appears twice")
            starts[head] = lineno
            inline = [(lineno, toks[1:])] if len(toks) > 1 else []
            body_end = at[j + 1] if j + 1 < len(at) else n_live
            if head in _READ_WHOLE:
                sections[head] = itertools.chain(inline, self._lines(k + 1, body_end))
            elif head in _FIRST_LINE_ONLY:
                sections[head] = inline or list(self._lines(k + 1, min(k + 2, body_end)))
            else:
                sections[head] = []  # :documentation: free text
        if ":bonedata" not in sections:
            raise ParseError(self.path, None, "no ':bonedata' section, expected the bone list")
        if ":root" not in sections:
            raise ParseError(self.path, None, "no ':root' section, expected the root definition")
        units = self._units(sections.get(":units", []))
        angle = units.get("angle", "deg")
        root = self._root(sections[":root"], starts[":root"])
        bones = self._bonedata(sections[":bonedata"], angle)
        bones = self._hierarchy(sections.get(":hierarchy"), starts.get(":hierarchy"), bones)
        name = " ".join(sections[":name"][0][1]) if sections.get(":name") else self.path.stem
        version = " ".join(sections[":version"][0][1]) if sections.get(":version") else None
        return Skeleton(
            path=str(self.path),
            name=name,
            version=version,
            units=units,
            bones=tuple(bones),
            **root,
        )

    def _floats(self, lineno, toks, n, what):
        if len(toks) < n:
            raise self.error(lineno, f"{what}: expected {n} numbers, got {len(toks)}")
        try:
            values = tuple(float(t) for t in toks[:n])
        except ValueError:
            got = excerpt(" ".join(toks))
            raise self.error(lineno, f"{what}: expected {n} numbers, got {got}") from None
        if not all(map(math.isfinite, values)):  # nan, inf, or a literal too large for a float
            tok = next(t for t, v in zip(toks, values, strict=False) if not math.isfinite(v))
            raise self.error(lineno, f"{what}: {excerpt(tok)} is not a finite number")
        return values

    def _once(self, seen: set, lineno, key: str, where: str):
        """Refuse a keyword given twice: it would silently override the first, and it bounds
        the lines this reader steps through by the bones, whatever the file's size."""
        if key in seen:
            raise self.error(lineno, f"{where}: {excerpt(key)} given twice")
        seen.add(key)

    def _units(self, body):
        units = {}
        for lineno, toks in body:
            if len(toks) != 2:
                got = excerpt(" ".join(toks))
                raise self.error(lineno, f"units: expected 'name value', got {got}")
            key, value = toks[0].lower(), toks[1]
            if key in units:
                raise self.error(lineno, f"units: {excerpt(key)} given twice")
            if len(units) == _MAX_UNITS:
                raise self.error(lineno, f"units: more than {_MAX_UNITS} entries")
            if key == "angle":
                value = value.lower()
                if value not in ("deg", "rad"):
                    got = excerpt(value)
                    raise self.error(lineno, f"units: angle must be 'deg' or 'rad', got {got}")
                units[key] = value
            else:
                units[key] = float(self._floats(lineno, [value], 1, f"units {key}")[0])
        return units

    def _root(self, body, start):
        root = {
            "root_order": ("tx", "ty", "tz", "rx", "ry", "rz"),
            "root_axis": "XYZ",
            "root_position": (0.0, 0.0, 0.0),
            "root_orientation": (0.0, 0.0, 0.0),
        }
        seen: set[str] = set()
        for lineno, toks in body:
            key = toks[0].lower()
            if key == "order":
                if len(toks) == 1:
                    raise self.error(lineno, "root order: expected DOFs among tx ty tz rx ry rz")
                root["root_order"] = self._dofs(lineno, toks[1:], VALID_DOFS[:6], "root order")
            elif key == "axis":
                root["root_axis"] = self._axis_order(lineno, toks[1] if len(toks) > 1 else "")
            elif key == "position":
                root["root_position"] = self._floats(lineno, toks[1:], 3, "root position")
            elif key == "orientation":
                root["root_orientation"] = self._floats(lineno, toks[1:], 3, "root orientation")
            else:
                raise self.error(
                    lineno,
                    f"root: unknown keyword {excerpt(toks[0])}, "
                    "expected order/axis/position/orientation",
                )
            self._once(seen, lineno, key, "root")
        return root

    def _dofs(self, lineno, toks, valid, what) -> tuple[str, ...]:
        """DOF names, each among ``valid`` and given once (checked in order, so that a line
        of a million names stops at the first wrong one)."""
        dofs: list[str] = []
        for tok in toks:
            d = tok.lower()
            if d not in valid:
                raise self.error(lineno, f"{what} {excerpt(tok)} is not one of {' '.join(valid)}")
            if d in dofs:
                raise self.error(lineno, f"{what} repeats a DOF: {excerpt(' '.join(toks))}")
            dofs.append(d)
        return tuple(dofs)

    def _axis_order(self, lineno, text):
        order = text.upper()
        if sorted(order) != ["X", "Y", "Z"]:
            raise self.error(
                lineno, f"axis order must be a permutation of XYZ, got {excerpt(text)}"
            )
        return order

    def _bonedata(self, body, angle):
        bones = []
        block = None
        pending_limits = 0
        max_bones = self.limits.max_bones
        for lineno, toks in body:
            key = toks[0].lower()
            if key == "begin":
                if block is not None:
                    raise self.error(lineno, "'begin' inside a bone block, expected 'end' first")
                if len(bones) == max_bones:
                    raise self.error(lineno, f"more than {max_bones} bones (ReadLimits.max_bones)")
                block = {"start": lineno, "limits": [], "seen": set()}
                pending_limits = 0
                continue
            if block is None:
                got = excerpt(toks[0])
                raise self.error(lineno, f"expected 'begin' of a bone block, got {got}")
            if key == "end":
                bones.append(self._bone(block, angle))
                block = None
                continue
            if pending_limits and toks[0].startswith("("):
                block["limits"].append(self._limit(lineno, toks))
                pending_limits -= 1
                continue
            if key == "id":
                value = self._floats(lineno, toks[1:], 1, "bone id")[0]
                if value != int(value):
                    raise self.error(lineno, f"bone id: expected an integer, got {toks[1]!r}")
                block["id"] = int(value)
            elif key == "name":
                if len(toks) != 2:
                    raise self.error(lineno, "bone name: expected one name")
                block["name"] = toks[1]
            elif key == "direction":
                block["direction"] = self._floats(lineno, toks[1:], 3, "bone direction")
                block["direction_line"] = lineno
            elif key == "length":
                block["length"] = self._floats(lineno, toks[1:], 1, "bone length")[0]
            elif key == "axis":
                block["axis"] = self._floats(lineno, toks[1:], 3, "bone axis")
                block["axis_order"] = self._axis_order(lineno, toks[4] if len(toks) > 4 else "")
            elif key == "dof":
                block["dofs"] = self._dofs(lineno, toks[1:], VALID_DOFS, "dof")
                block["dof_line"] = lineno
            elif key == "limits":
                block["limits"].append(self._limit(lineno, toks[1:]))
                # One '(min max)' per DOF; with no DOFs declared, no continuation line.
                pending_limits = max(len(block.get("dofs", ())) - 1, 0)
            elif key == "bodymass" or key == "cofmass":
                pass  # optional per-bone mass properties: nothing downstream uses them
            else:
                raise self.error(lineno, f"bone: unknown keyword {excerpt(toks[0])}")
            self._once(block["seen"], lineno, key, "bone")
        if block is not None:
            raise self.error(block["start"], "bone block has no 'end'")
        if not bones:
            raise ParseError(self.path, None, "':bonedata' holds no bones")
        return bones

    def _limit(self, lineno, toks):
        text = " ".join(toks).replace("(", " ").replace(")", " ").split()
        if len(text) != 2:
            got = excerpt(" ".join(toks))
            raise self.error(lineno, f"limits: expected '(min max)', got {got}")
        lo, hi = (self._limit_value(lineno, t) for t in text)
        return (lo, hi)

    def _limit_value(self, lineno, tok):
        # The Acclaim format spells an unbounded DOF "(-inf inf)": the one place where an
        # infinity is a value. Any other non-finite number (nan, 1e999) is refused.
        t = tok.lower()
        if t in ("-inf", "inf", "+inf"):
            return float(t)
        return self._floats(lineno, [tok], 1, "limits")[0]

    def _bone(self, block, angle):
        start = block["start"]
        for key in ("name", "direction", "length"):
            if key not in block:
                raise self.error(start, f"bone block has no '{key}'")
        # A bone of some length points somewhere: a zero direction (the Acclaim format's is a
        # unit vector) would put its end on its start whatever its length says, a skeleton
        # no file meant. (A bone of length 0 may have any direction: it has no extent.)
        if block["length"] != 0 and math.hypot(*block["direction"]) < 1e-6:
            raise self.error(
                block.get("direction_line", start),
                f"bone {excerpt(block['name'])} has length {block['length']:g} but direction "
                f"0 0 0: expected a unit vector",
            )
        dofs = block.get("dofs", ())
        limits = tuple(block["limits"])
        if dofs and limits and len(limits) != len(dofs):
            raise self.error(
                block.get("dof_line", start),
                f"bone {excerpt(block['name'])} has {len(dofs)} dofs but {len(limits)} limits",
            )
        axis = block.get("axis", (0.0, 0.0, 0.0))
        if angle == "rad":
            # Axis angles are stored in degrees like every angle downstream.
            axis = tuple(a * 57.29577951308232 for a in axis)
            if not all(math.isfinite(a) for a in axis):
                raise self.error(start, "bone axis: too large to convert to degrees")
        return Bone(
            name=block["name"],
            id=block.get("id"),
            direction=block["direction"],
            length=block["length"],
            axis=axis,
            axis_order=block.get("axis_order", "XYZ"),
            dofs=dofs,
            limits=limits,
        )

    def _hierarchy(self, body, start, bones):
        names = [b.name for b in bones]
        counts = Counter(names)
        if len(counts) != len(names):
            dup = next(n for n in names if counts[n] > 1)
            raise ParseError(self.path, start, f"bone {excerpt(dup)} is defined twice")
        if body is None:
            raise ParseError(self.path, None, "no ':hierarchy' section, expected the bone tree")
        known = set(names) | {"root"}
        parent: dict[str, str] = {}
        seen: set[str] = set()  # begin, end and the parents: each on one line
        for lineno, toks in body:
            key = toks[0].lower()
            if key in ("begin", "end"):
                self._once(seen, lineno, key, "hierarchy")
                continue
            if toks[0] not in known:
                got = excerpt(toks[0])
                raise self.error(lineno, f"hierarchy: parent {got} is not a bone of the ASF")
            if toks[0] in seen:
                got = excerpt(toks[0])
                raise self.error(lineno, f"hierarchy: parent {got} is listed on two lines")
            seen.add(toks[0])
            for child in toks[1:]:
                if child not in known or child == "root":
                    got = excerpt(child)
                    raise self.error(lineno, f"hierarchy: child {got} is not a bone of the ASF")
                if child in parent:
                    raise self.error(lineno, f"hierarchy: bone {excerpt(child)} has two parents")
                parent[child] = toks[0]
        reaches_root = {"root"}
        for name in names:
            if name not in parent:
                got = excerpt(name)
                raise ParseError(self.path, start, f"hierarchy: bone {got} has no parent")
            # Walk up until a bone already known to reach the root: each bone is walked
            # through once in all, so a chain of n bones costs n steps, not n**2 / 2. A walk
            # that comes back to itself never reaches the root: a cycle.
            path, on_path, node = [], set(), name
            while node not in reaches_root:
                if node in on_path:
                    got = excerpt(name)
                    raise ParseError(self.path, start, f"hierarchy: cycle through bone {got}")
                path.append(node)
                on_path.add(node)
                node = parent[node]
            reaches_root.update(path)
        return [_with_parent(b, parent[b.name]) for b in bones]


def _with_parent(bone: Bone, parent: str) -> Bone:
    from dataclasses import replace

    return replace(bone, parent=None if parent == "root" else parent)
