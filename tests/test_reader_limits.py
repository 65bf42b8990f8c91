"""The ASF and AMC readers against hostile input: linear time, bounded reads, clean errors.

Each hostile file must be read, or refused with a ParseError, within a time budget: 1 s of user
CPU time for 10 MB, with a looser wall-clock bound beside it. User time is the readers' own
work: other processes on a busy machine do not count against it, nor do the kernel's page
faults, whose cost varies several-fold from run to run with the machine's memory pressure. A
quadratic step breaks both bounds by orders of magnitude (a whitespace run of 64k newlines took
26 s before the readers were made linear).
"""

from __future__ import annotations

import gc
import gzip
import os
import re
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from factories import SkeletonSpec, amc_text, asf_text, random_frames, write

from mocapdb.errors import ParseError
from mocapdb.ingest.amc import parse_amc, read_amc
from mocapdb.ingest.asf import read_asf
from mocapdb.ingest.limits import ReadLimits

MB = 1 << 20
BIG = 10 * MB
CPU_BUDGET = 1.0  # seconds for 10 MB, per case
WALL_BUDGET = 5.0
SPEC = SkeletonSpec()


def _user_time() -> float:
    """User CPU seconds of this process, to the microsecond (os.times ticks in 10 ms)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_utime


@pytest.fixture(scope="module")
def skeleton(tmp_path_factory):
    return read_asf(write(tmp_path_factory.mktemp("sk") / "s.asf", asf_text(SPEC)))


def timed(fn):
    """(result or ParseError, user CPU seconds, wall seconds); other exceptions propagate.
    The collector is off meanwhile: a pause for the test harness's garbage is not the reader's."""
    gc.disable()
    cpu, wall = _user_time(), time.perf_counter()
    try:
        out = fn()
    except ParseError as e:
        out = e
    finally:
        cpu, wall = _user_time() - cpu, time.perf_counter() - wall
        gc.enable()
    return out, cpu, wall


def assert_fast(cpu, wall, what):
    assert cpu < CPU_BUDGET and wall < WALL_BUDGET, f"{what}: {cpu:.2f} s CPU, {wall:.2f} s wall"


def check(out, expected):
    """``expected`` is a (n_frames, n_dofs) shape, a bone count, or an error regex."""
    if isinstance(expected, str):
        assert isinstance(out, ParseError), f"expected an error matching {expected!r}"
        assert re.search(expected, str(out)), str(out)
        assert len(str(out)) < 400  # tokens in messages are cut, however long
    else:
        assert not isinstance(out, ParseError), str(out)
        got = out.values.shape if hasattr(out, "values") else len(out.bones)
        assert got == expected
        if hasattr(out, "values"):
            assert np.isfinite(out.values).all()


# -- AMC: whitespace runs, long lines, many lines ------------------------------------------

HEADER = b":FULLY-SPECIFIED\n:DEGREES\n"


def _frames(n):
    return amc_text(SPEC, random_frames(SPEC, n, 0)).encode()


def _first_value(data, token):
    """``data`` with the first value of its first root line replaced by ``token``."""
    i = data.index(b"\nroot ") + 6
    return data[:i] + token + data[data.index(b" ", i) :]


def _dense(size):
    """Valid frames of zeros, ``size`` bytes or more: the most tokens a file can hold."""
    frame = "".join(f"{b}{' 0' * SPEC.n_dofs(b)}\n" for b in SPEC.amc_order()).encode()
    n = size // len(frame) + 1
    return HEADER + b"".join(b"%d\n%s" % (i, frame) for i in range(1, n + 1))


def _body(n):  # the frames without the header
    return _frames(n).split(b":DEGREES\n", 1)[1]


AMC_CASES = {
    "newlines between frames": (lambda: _frames(2).replace(b"\n2\n", b"\n" * BIG + b"\n2\n"), 2),
    "spaces between frames": (lambda: _frames(2).replace(b"\n2\n", b" " * BIG + b"\n2\n"), 2),
    "blank CRLF lines between frames": (
        lambda: _frames(3).replace(b"\n2\n", b"\n" + b" \r\n" * (BIG // 3) + b"2\n"),
        3,
    ),
    "spaces inside frame 1's root line": (
        lambda: _frames(1).replace(b"root ", b"root " + b" " * BIG, 1),
        1,
    ),
    "spaces inside a line, 2 frames": (
        lambda: _frames(2).replace(b"root ", b"root " + b" " * BIG, 1),
        2,
    ),
    "tabs inside frame 2": (
        lambda: _frames(3).replace(b"\n2\nroot ", b"\n2\nroot " + b"\t" * BIG, 1),
        3,
    ),
    "whitespace at file end": (lambda: _frames(3) + b" \n\t\r" * (BIG // 4), 3),
    "newlines after one frame": (lambda: _frames(1) + b"\n" * BIG, 1),
    "lone CRs at file end": (lambda: _frames(3) + b"\r" * BIG, 3),
    "blank lines inside every frame": (
        lambda: _frames(3).replace(b"\nlfemur", b"\n" * (BIG // 3) + b"lfemur"),
        3,
    ),
    "blank lines in the header": (lambda: HEADER + b"\n" * BIG + _body(3), 3),
    "comment lines in the header": (lambda: HEADER + b"#\n" * (BIG // 2) + _body(3), 3),
    "one long comment in the header": (lambda: b"#" * BIG + b"\n" + _frames(3), 3),
    "header of newlines only": (lambda: HEADER + b"\n" * BIG, r"x\.amc:\d+: no frames"),
    "a keyword repeated a million times": (
        lambda: b":DEGREES\n" * (BIG // 9) + _frames(3),
        r"x\.amc:2: header ':DEGREES' appears twice",
    ),
    "one long keyword": (
        lambda: b":" + b"D" * BIG + b"\n" + _frames(3),
        r"x\.amc:1: unknown header ':DDDD.*\(10485761 characters\)",
    ),
    "a line of 5 million values": (
        lambda: _frames(1).replace(b"\nroot ", b"\nroot " + b"1 " * (BIG // 2), 1),
        r"x\.amc:5: frame 1: bone 'root' has 5242886 values, the ASF declares 6",
    ),
    "a line of 5 million values in frame 2": (
        lambda: _frames(3).replace(b"\n2\nroot ", b"\n2\nroot " + b"1 " * (BIG // 2), 1),
        r"x\.amc:\d+: frame 2: bone 'root' has 5242886 values",
    ),
    "a bad value after 5 million good ones": (
        lambda: _frames(1).replace(b"\nroot ", b"\nroot " + b"1 " * (BIG // 2) + b"x ", 1),
        r"x\.amc:5: frame 1: bone 'root' has 5242887 values",  # (counts before numbers)
    ),
    "a bad value at the end of 10 MB of dense frames": (
        lambda: _dense(BIG)[:-2] + b"x\n",
        r"x\.amc:\d+: expected a number, got 'x'",
    ),
    "a number of 10 million digits": (
        lambda: _first_value(_frames(1), b"1" * BIG),
        r"x\.amc:5: value inf is not a finite number",
    ),
    "a fraction of 10 million digits": (
        lambda: _frames(2).replace(b"\nroot ", b"\nroot 0." + b"1" * BIG, 1),
        r"x\.amc:5: (expected a number|frame 1: bone 'root' has)",
    ),
    "a bone name of 10 MB": (
        lambda: _frames(1).replace(b"\nroot ", b"\n" + b"a" * BIG + b" 1\nroot ", 1),
        r"x\.amc:5: unknown bone 'aaaa.*\(10485760 characters\)",
    ),
    "a token of 10 MB": (
        lambda: _first_value(_frames(1), b"x" * BIG),
        r"x\.amc:5: expected a number, got 'xxxx",
    ),
    "a million frame numbers and no bones": (
        lambda: HEADER + b"".join(b"%d\n" % i for i in range(1, 1_200_000)),
        r"x\.amc: the bones of frame 1 do not match the ASF s\.asf: missing",
    ),
    "NUL bytes after 64 KB": (
        lambda: _frames(3).replace(b"\n2\n", b"\n" + b" " * 70_000 + b"\0" * BIG + b"\n2\n"),
        r"x\.amc:\d+: expected a number, got '\\x00|x\.amc: binary data",
    ),
}


@pytest.mark.parametrize("case", sorted(AMC_CASES))
def test_hostile_amc_is_read_in_linear_time(skeleton, case):
    make, expected = AMC_CASES[case]
    data = make()
    assert len(data) >= 5 * MB
    out, cpu, wall = timed(lambda: parse_amc(data, skeleton, path="x.amc"))
    check(out, expected if isinstance(expected, str) else (expected, 27))
    assert_fast(cpu, wall, case)


def test_a_large_valid_file_is_fast_and_exact(skeleton):
    frames = random_frames(SPEC, 15_000, 1)
    data = amc_text(SPEC, frames).encode()
    out, cpu, wall = timed(lambda: parse_amc(data, skeleton))
    assert np.array_equal(out.values, frames)
    assert_fast(cpu, wall, f"{len(data) / MB:.1f} MB valid")


# -- ASF: the same, and big skeletons ---------------------------------------------------------


def _asf(old, new):
    text = asf_text(SPEC)
    assert old in text, old
    return text.replace(old, new, 1)


ASF_CASES = {
    "blank lines": ((":bonedata", "\n" * BIG + ":bonedata"), 10),
    "whitespace lines": ((":bonedata", " \t\r\n" * (BIG // 4) + ":bonedata"), 10),
    "comment lines": ((":bonedata", "#\n" * (BIG // 2) + ":bonedata"), 10),
    "one long comment": ((":bonedata", "#" * BIG + "\n:bonedata"), 10),
    "long documentation": (("  test skeleton", "x\n" * (BIG // 2)), 10),
    "a long unknown section": (
        (":bonedata", ":namespace\n" + "x y\n" * (BIG // 4) + ":bonedata"),
        10,
    ),
    "a million sections": (
        (":bonedata", ":s\n" * (BIG // 3) + ":bonedata"),
        r"more than 64 ':sections'",
    ),
    "spaces inside a line": (("direction 0 -1 0", "direction 0 " + " " * BIG + "-1 0"), 10),
    "a line of 5 million numbers": (
        ("direction 0 -1 0", "direction 0 -1 0" + " 1" * (BIG // 2)),
        r"x\.asf:\d+: more than 10001 fields on one line",
    ),
    "a dof line of 3 million names": (
        ("dof rx ry rz", "dof" + " rx" * (BIG // 3)),
        r"x\.asf:\d+: more than 10001 fields on one line",
    ),
    "a hierarchy line of a million children": (
        ("    lowerback thorax", "    lowerback" + " thorax" * (BIG // 7)),
        r"x\.asf:\d+: more than 10001 fields on one line",
    ),
    "a limits line of 10 MB": (("limits (-90.0 90.0)", "limits (-90.0" + " " * BIG + "90.0)"), 10),
    "a bone name of 10 MB": (("name ltibia", "name " + "a" * BIG), r"child 'ltibia' is not a bone"),
    "a number of 10 million digits": (
        ("length 4.5", "length " + "1" * BIG),
        r"x\.asf:\d+: bone length: '1111.*\(10485760 characters\) is not a finite number",
    ),
    "a bone key repeated": (
        ("     length 4.5", "     length 4.5\n" * (BIG // 16)),
        r"x\.asf:\d+: bone: 'length' given twice",
    ),
    "a unit repeated": (("  mass 1.0", "  mass 1.0\n" * (BIG // 11)), r"units: 'mass' given twice"),
    "a million units": (
        ("  mass 1.0", "".join(f"  m{i} 1\n" for i in range(BIG // 10))),
        r"units: more than 64 entries",
    ),
    "a hierarchy parent on many lines": (
        ("    lowerback thorax", "    lowerback thorax\n" + "    root\n" * (BIG // 9)),
        r"hierarchy: parent 'root' is listed on two lines",
    ),
    "hierarchy 'begin' repeated": (
        (":hierarchy\n  begin", ":hierarchy\n" + "  begin\n" * (BIG // 8)),
        r"hierarchy: 'begin' given twice",
    ),
    "limits continuation lines without dofs": (
        (
            "     axis 0 0 20  XYZ\n  end",
            "     axis 0 0 20  XYZ\n    limits (0 1)\n" + "  (0 1)\n" * (BIG // 8) + "  end",
        ),
        r"bone: unknown keyword '\(0'",
    ),
}


@pytest.mark.parametrize("case", sorted(ASF_CASES))
def test_hostile_asf_is_read_in_linear_time(tmp_path, case):
    edit, expected = ASF_CASES[case]
    path = write(tmp_path / "x.asf", _asf(*edit))
    assert path.stat().st_size >= 5 * MB
    out, cpu, wall = timed(lambda: read_asf(path))
    check(out, expected)
    assert_fast(cpu, wall, case)


def _big_asf(bones) -> str:
    """An ASF for ``bones`` [(name, parent, dofs)]; written directly, as factories.asf_text
    spends quadratic time on thousands of bones."""
    out = [
        ":version 1.10",
        ":name BIG",
        ":units",
        "  angle deg",
        ":root",
        "   order TX TY TZ RX RY RZ",
    ]
    out += ["   axis XYZ", "   position 0 0 0", "   orientation 0 0 0", ":bonedata"]
    for i, (name, _, dofs) in enumerate(bones, 1):
        out += ["  begin", f"     id {i}", f"     name {name}", "     direction 0 -1 0"]
        out += ["     length 1", "     axis 0 0 0  XYZ"]
        if dofs:
            out += ["    dof " + " ".join(dofs), "    limits (-180 180)"]
            out += ["           (-inf inf)"] * (len(dofs) - 1)
        out.append("  end")
    kids: dict[str, list[str]] = {}
    for name, parent, _ in bones:
        kids.setdefault(parent, []).append(name)
    out += [":hierarchy", "  begin"] + [f"    {p} {' '.join(c)}" for p, c in kids.items()]
    return "\n".join(out + ["  end"]) + "\n"


def _big_amc(bones, n_frames, unit=b":DEGREES") -> bytes:
    frame = ["root 1 2 3 4 5 6"] + [f"{n} " + " ".join(["1.5"] * len(d)) for n, _, d in bones if d]
    body = "\n".join(frame) + "\n"
    return (
        b":FULLY-SPECIFIED\n"
        + unit
        + b"\n"
        + "".join(f"{f}\n{body}" for f in range(1, n_frames + 1)).encode()
    )


def _chain(n):
    return [(f"b{i}", "root" if i == 0 else f"b{i - 1}", ("rx",)) for i in range(n)]


def _flat(n, dofs=("rx", "ry", "rz")):
    return [(f"b{i}", "root", dofs) for i in range(n)]


@pytest.mark.parametrize(
    "label,bones",
    [("chain of 5,000 bones", _chain(5000)), ("10,000 bones under the root", _flat(10_000))],
)
@pytest.mark.parametrize("unit", [b":DEGREES", b":RADIANS"])
def test_deep_and_wide_skeletons(tmp_path, label, bones, unit):
    path = write(tmp_path / "big.asf", _big_asf(bones))
    sk, cpu, wall = timed(lambda: read_asf(path))
    check(sk, len(bones))
    assert_fast(cpu, wall, f"{label}: ASF")
    name, parent, dofs = bones[-1]
    assert sk.bone(name).parent == (None if parent == "root" else parent)
    assert sk.bone(name).limits == ((-180.0, 180.0),) + ((-np.inf, np.inf),) * (len(dofs) - 1)
    data = _big_amc(bones, 20, unit)
    motion, cpu, wall = timed(lambda: parse_amc(data, sk))
    n_dofs = 6 + sum(len(d) for _, _, d in bones)
    check(motion, (20, n_dofs))
    assert_fast(cpu, wall, f"{label}: AMC {len(data) / MB:.1f} MB")


def test_cycle_in_a_long_chain_is_found_in_linear_time(tmp_path):
    bones = _chain(5000)
    text = _big_asf(bones).replace("    root b0\n", "    b4999 b0\n")  # b0 under the last
    path = write(tmp_path / "cycle.asf", text)
    out, cpu, wall = timed(lambda: read_asf(path))
    check(out, r"hierarchy: (cycle through bone 'b\d+'|parent 'b4999' is listed on two lines)")
    assert_fast(cpu, wall, "cycle")


def test_more_bones_than_the_limit(tmp_path):
    path = write(tmp_path / "wide.asf", _big_asf(_flat(30, ("rx",))))
    with pytest.raises(
        ParseError, match=r"wide\.asf:\d+: more than 29 bones \(ReadLimits\.max_bones\)"
    ):
        read_asf(path, limits=ReadLimits(max_bones=29))
    assert len(read_asf(path, limits=ReadLimits(max_bones=30)).bones) == 30
    path = write(tmp_path / "wider.asf", _big_asf(_flat(10_001, ("rx",))))
    out, cpu, wall = timed(lambda: read_asf(path))  # the default limit
    check(out, r"more than 10000 bones \(ReadLimits\.max_bones\)")
    assert_fast(cpu, wall, "10,001 bones")


# -- ReadLimits -------------------------------------------------------------------------


def test_read_limits_defaults_and_validation():
    limits = ReadLimits()
    assert (limits.max_bytes, limits.max_frames, limits.max_bones) == (512 * MB, 2_000_000, 10_000)
    with pytest.raises(AttributeError):
        limits.max_bytes = 1  # frozen
    for bad in (0, -1, 1.5, True, "1"):
        with pytest.raises(ValueError, match=r"'max_frames' must be a positive integer \(got "):
            ReadLimits(max_frames=bad)


@pytest.mark.parametrize("layout", ["regular", "irregular"])
def test_max_frames(tmp_path, skeleton, layout):
    text = amc_text(SPEC, random_frames(SPEC, 5, 2))
    if layout == "irregular":  # the general path, not the repeated-frames one
        text = text.replace("\n3\n", "\n\n3\n")
    path = write(tmp_path / "five.amc", text)
    assert read_amc(path, skeleton, limits=ReadLimits(max_frames=5)).n_frames == 5
    line = text.split("\n").index("4") + 1
    with pytest.raises(ParseError) as info:
        read_amc(path, skeleton, limits=ReadLimits(max_frames=3))
    assert str(info.value) == f"{path}:{line}: more than 3 frames (ReadLimits.max_frames)"


def test_plain_file_over_the_limit_is_refused_before_reading(tmp_path, skeleton):
    path = tmp_path / "huge.amc"
    with open(path, "wb") as fh:  # sparse: 1 GiB on paper, nothing on disk
        fh.write(HEADER)
        fh.truncate(1 << 30)
    tracemalloc.start()
    try:
        out, cpu, wall = timed(lambda: read_amc(path, skeleton))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    check(
        out,
        rf"^{re.escape(str(path))}: file size exceeds limit of 536870912 bytes \(ReadLimits\.max_bytes\)$",
    )
    assert cpu < 0.1 and peak < MB
    small = write(tmp_path / "small.amc", _frames(2))
    with pytest.raises(
        ParseError, match=r"file size exceeds limit of 100 bytes \(ReadLimits\.max_bytes\)"
    ):
        read_amc(small, skeleton, limits=ReadLimits(max_bytes=100))
    with pytest.raises(ParseError, match=r"small\.asf: file size exceeds limit of 100 bytes"):
        read_asf(write(tmp_path / "small.asf", asf_text(SPEC)), limits=ReadLimits(max_bytes=100))
    with pytest.raises(ParseError, match=r"<bytes>: size exceeds limit of 100 bytes"):
        parse_amc(_frames(2), skeleton, limits=ReadLimits(max_bytes=100))


def test_a_read_allocates_what_the_file_holds_not_the_limit(tmp_path, skeleton):
    path = write(tmp_path / "two.amc", _frames(2))
    tracemalloc.start()
    try:
        read_amc(path, skeleton)
        read_asf(write(tmp_path / "s.asf", asf_text(SPEC)))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * MB  # (read(max_bytes) would reserve 512 MiB for a 1 kB file)


def _bomb_streamed(path, n_mb):
    """A .amc.gz whose body is n_mb MiB of spaces, written through gzip a MiB at a time."""
    with gzip.open(path, "wb", compresslevel=1) as fh:  # (the fastest to write)
        fh.write(HEADER + b"1\nroot")
        block = b" " * MB
        for _ in range(n_mb):
            fh.write(block)
    return path


def _bomb_members(path, n_gib):
    """A gzip of concatenated members (valid gzip, and what gzip.open reads back as one
    stream): 1 GiB of spaces from a 1 MB file, written in a fraction of a second."""
    member = gzip.compress(b" " * (16 * MB), 9)
    with open(path, "wb") as fh:
        fh.write(gzip.compress(HEADER + b"1\nroot"))
        for _ in range(64 * n_gib):
            fh.write(member)
    return path


def _read_bounded(path, skeleton, limits):
    tracemalloc.start()
    try:
        out, cpu, wall = timed(lambda: read_amc(path, skeleton, limits=limits))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return out, cpu, wall, peak


@pytest.mark.parametrize("make,size_mb", [(_bomb_streamed, 300), (_bomb_members, 1)])
def test_gzip_bomb_stops_at_the_limit(tmp_path, skeleton, make, size_mb):
    path = make(tmp_path / "bomb.amc.gz", size_mb)
    assert path.stat().st_size < 2 * MB
    limit = 32 * MB
    out, cpu, wall, peak = _read_bounded(path, skeleton, ReadLimits(max_bytes=limit))
    check(
        out,
        rf"bomb\.amc\.gz: decompressed size exceeds limit of {limit} bytes \(ReadLimits\.max_bytes\)",
    )
    assert wall < 3 and peak < 2 * limit, f"{wall:.2f} s, peak {peak / MB:.0f} MiB"


def test_gzip_bomb_of_a_gigabyte_with_the_default_limit(tmp_path, skeleton):
    path = _bomb_members(tmp_path / "bomb.amc.gz", 1)
    out, cpu, wall, peak = _read_bounded(path, skeleton, ReadLimits())
    check(out, r"decompressed size exceeds limit of 536870912 bytes \(ReadLimits\.max_bytes\)")
    # Memory is bounded by the limit (the bytes read so far), not by the bomb.
    assert wall < 10 and peak < 600 * MB, f"{wall:.2f} s, peak {peak / MB:.0f} MiB"


def test_gzip_within_the_limit_and_broken_gzip(tmp_path, skeleton):
    frames = random_frames(SPEC, 3, 4)
    data = amc_text(SPEC, frames).encode()
    path = write(tmp_path / "ok.amc.gz", data, gz=True)
    assert np.array_equal(
        read_amc(path, skeleton, limits=ReadLimits(max_bytes=len(data))).values, frames
    )
    with pytest.raises(ParseError, match="decompressed size exceeds limit"):
        read_amc(path, skeleton, limits=ReadLimits(max_bytes=len(data) - 1))
    packed = path.read_bytes()
    broken = {
        "truncated": packed[: len(packed) // 2],
        "corrupt deflate data": packed[:12] + bytes(range(256)) * 4 + packed[-8:],
        "bad CRC": packed[:-8] + bytes(8),
        "not gzip": b"not gzip at all",
    }
    for name, blob in broken.items():
        bad = write(tmp_path / "bad.amc.gz", blob)
        with pytest.raises(ParseError, match=r"bad\.amc\.gz: cannot read file: "):
            read_amc(bad, skeleton)
        assert name


# -- files that cannot be read ------------------------------------------------------------


def _readers(skeleton):
    return {"amc": lambda p: read_amc(p, skeleton), "asf": read_asf}


@pytest.mark.parametrize("reader", ["amc", "asf"])
def test_symlink_loop(tmp_path, skeleton, reader):
    loop = tmp_path / f"loop.{reader}"
    os.symlink(loop, loop)
    with pytest.raises(ParseError) as info:
        _readers(skeleton)[reader](loop)
    assert str(info.value) == f"{loop}: cannot read file: Too many levels of symbolic links"


@pytest.mark.parametrize("reader", ["amc", "asf"])
def test_files_that_cannot_be_read(tmp_path, skeleton, reader, monkeypatch):
    read = _readers(skeleton)[reader]
    fifo = tmp_path / f"fifo.{reader}"
    os.mkfifo(fifo)
    cases = {
        tmp_path / f"missing.{reader}": "cannot read file: No such file or directory",
        write(tmp_path / "plain", b"x") / f"below.{reader}": "cannot read file: Not a directory",
        tmp_path: "is a directory",
        fifo: "not a regular file",  # refused at once: opening it must not wait for a writer
        Path("/dev/zero"): "not a regular file",
    }
    for path, message in cases.items():
        with pytest.raises(ParseError, match=re.escape(f"{path}: {message}")):
            read(path)
    readable = write(tmp_path / f"locked.{reader}", b"x")

    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "open", denied)  # (root reads any file, so chmod cannot show it)
    with pytest.raises(ParseError, match=r"locked\.\w+: cannot read file: Permission denied"):
        read(readable)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a file whatever its mode")
def test_unreadable_file(tmp_path, skeleton):
    path = write(tmp_path / "locked.amc", _frames(2))
    path.chmod(0)
    with pytest.raises(ParseError, match="cannot read file: Permission denied"):
        read_amc(path, skeleton)


# -- every number finite ------------------------------------------------------------------

NON_FINITE_ASF = {
    "axis nan": ("axis 0 0 20", "axis nan nan nan", r"bone axis: 'nan' is not a finite number"),
    "length inf": ("length 4.5", "length inf", r"bone length: 'inf' is not a finite number"),
    "direction overflow": (
        "direction 0 -1 0",
        "direction 1e999 0 0",
        r"bone direction: '1e999' is not a finite number",
    ),
    "position nan": ("position 0 0 0", "position 0 NaN 0", r"root position: 'NaN' is not a finite"),
    "orientation -inf": (
        "orientation 0 0 0",
        "orientation -Infinity 0 0",
        r"root orientation: '-Infinity' is not a finite number",
    ),
    "limit nan": ("(-90.0 90.0)", "(nan 90.0)", r"limits: 'nan' is not a finite number"),
    "limit overflow": ("(-90.0 90.0)", "(-1e999 90.0)", r"limits: '-1e999' is not a finite"),
    "limit infinity spelled out": ("(-90.0 90.0)", "(-infinity 90)", r"limits: '-infinity' is not"),
    "units nan": ("mass 1.0", "mass nan", r"units mass: 'nan' is not a finite number"),
    "id nan": ("id 1\n", "id nan\n", r"bone id: 'nan' is not a finite number"),
    "id overflow": ("id 1\n", "id 1e999\n", r"bone id: '1e999' is not a finite number"),
    "id not an integer": ("id 1\n", "id 1.5\n", r"bone id: expected an integer, got '1\.5'"),
}


@pytest.mark.parametrize("case", sorted(NON_FINITE_ASF))
def test_non_finite_asf_values_are_refused_with_their_line(tmp_path, case):
    old, new, message = NON_FINITE_ASF[case]
    text = asf_text(SPEC)
    line = text[: text.index(old)].count("\n") + 1
    path = write(tmp_path / "bad.asf", text.replace(old, new, 1))
    with pytest.raises(ParseError, match=rf"^{re.escape(str(path))}:{line}: {message}"):
        read_asf(path)


def test_infinite_limits_are_legal(tmp_path):
    text = (
        asf_text(SPEC)
        .replace("(-90.0 90.0)", "(-inf inf)", 1)
        .replace("(-91.0 91.0)", "(-INF +inf)", 1)
    )
    sk = read_asf(write(tmp_path / "free.asf", text))
    assert sk.bone("lfemur").limits[:2] == ((-np.inf, np.inf), (-np.inf, np.inf))


def test_radians_too_large_for_degrees(tmp_path):
    text = asf_text(SkeletonSpec(angle="rad")).replace("axis 0 0 20", "axis 1e307 0 0", 1)
    with pytest.raises(
        ParseError, match=r"bad\.asf:\d+: bone axis: too large to convert to degrees"
    ):
        read_asf(write(tmp_path / "bad.asf", text))


@pytest.mark.parametrize(
    "token",
    ["nan", "NaN", "-nan", "inf", "-Infinity", "1e999", "-1e400", "9" * 400, "1e308", "-2e9"],
)
@pytest.mark.parametrize("frame", [1, 3])
def test_non_finite_amc_values_are_refused_with_their_line(skeleton, token, frame):
    # Finite but huge values (1e308) ingested, then overflowed the float32 features.
    lines = amc_text(SPEC, random_frames(SPEC, 3, 0)).split("\n")
    i = [k for k, ln in enumerate(lines) if ln.startswith("ltibia")][frame - 1]
    lines[i] = "ltibia " + token
    with pytest.raises(
        ParseError,
        match=rf"^c\.amc:{i + 1}: value -?(nan|inf|1e\+308|2000000000\.0) is not a finite "
        r"number of magnitude <= 1e\+09$",
    ):
        parse_amc("\n".join(lines).encode(), skeleton, path="c.amc")
