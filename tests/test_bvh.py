from __future__ import annotations

import csv
import gzip
import os
import re
import time
import tracemalloc
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mocapdb.errors import ParseError
from mocapdb.ingest import bvh as bvh_module
from mocapdb.ingest.bvh import CHANNEL_NAMES, BvhJoint, parse_bvh, read_bvh
from mocapdb.ingest.numbers import MAX_ABS_VALUE

# -- a small writer ----------------------------------------------------------------------


def bvh_text(joints, values, frame_time, *, eol="\n", indent="  ", sep=" ") -> str:
    """BVH text for ``joints`` (BvhJoint-like, in preorder) and ``values`` (n_frames,
    n_channels). ``eol`` may be a list, cycled through line by line (mixed line ends)."""
    children = {i: [] for i in range(len(joints))}
    for i, j in enumerate(joints):
        if j.parent >= 0:
            children[j.parent].append(i)
    out = ["HIERARCHY"]

    def emit(i, depth):
        j, pad = joints[i], indent * depth
        kind = "End Site" if j.end_site else ("ROOT " if j.parent < 0 else "JOINT ") + j.name
        out.extend(
            [pad + kind, pad + "{", pad + indent + "OFFSET " + sep.join(map(repr, j.offset))]
        )
        if not j.end_site:
            out.append(pad + indent + f"CHANNELS {len(j.channels)} " + sep.join(j.channels))
        for c in children[i]:
            emit(c, depth + 1)
        out.append(pad + "}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {frame_time!r}"]
    out += [sep.join(repr(float(v)) for v in row) for row in values]
    eols = [eol] if isinstance(eol, str) else eol
    return "".join(line + eols[k % len(eols)] for k, line in enumerate(out))


def parse(text, **kw):
    data = text.encode("utf-8") if isinstance(text, str) else text
    return parse_bvh(data, path="clip.bvh", **kw)


GOOD = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
1 2 3 4 5 6 7 8 9
9 8 7 6 5 4 3 2 1
"""


def test_good_file():
    sk, m = parse(GOOD)
    assert [j.name for j in sk.joints] == ["Hips", "Chest", "Chest_end"]
    assert [j.parent for j in sk.joints] == [-1, 0, 1]
    assert sk.joints[2] == BvhJoint("Chest_end", 1, (0.0, 5.0, 0.0), (), True)
    assert sk.channel_layout()[3:6] == [
        ("Hips", "Zrotation"),
        ("Hips", "Xrotation"),
        ("Hips", "Yrotation"),
    ]
    assert m.values.tolist() == [list(range(1, 10)), list(range(9, 0, -1))]
    assert m.values.dtype == np.float64 and m.values.flags.writeable
    assert (m.n_frames, m.frame_time, m.fps) == (2, 0.04, 25.0)
    assert sk.path == m.path == "clip.bvh"


# -- features ----------------------------------------------------------------------------


def test_any_channel_count_and_order():
    text = """HIERARCHY
ROOT r
{
  OFFSET 1 2 3
  CHANNELS 3 Yrotation Xrotation Zrotation
  JOINT six
  {
    OFFSET 0 1 0
    CHANNELS 6 Zrotation Yposition Xrotation Xposition Yrotation Zposition
    JOINT slider
    {
      OFFSET 0 1 0
      CHANNELS 3 Xposition Yposition Zposition
      End Site
      {
        OFFSET 0 0 1
      }
    }
  }
  JOINT fixed
  {
    OFFSET 0 -1 0
    CHANNELS 0
    JOINT one
    {
      OFFSET 0 -1 0
      CHANNELS 1 Zrotation
      End Site
      {
        OFFSET 0 0 0
      }
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.01
1 2 3 4 5 6 7 8 9 10 11 12 13
"""
    sk, m = parse(text)
    assert [j.name for j in sk.joints] == [
        "r",
        "six",
        "slider",
        "slider_end",
        "fixed",
        "one",
        "one_end",
    ]
    assert [j.parent for j in sk.joints] == [-1, 0, 1, 2, 0, 4, 5]
    assert sk.joints[1].channels == (
        "Zrotation",
        "Yposition",
        "Xrotation",
        "Xposition",
        "Yrotation",
        "Zposition",
    )
    assert sk.joints[4].channels == ()
    layout = sk.channel_layout()
    assert len(layout) == 13 and layout[-1] == ("one", "Zrotation")
    assert layout[9:12] == [
        ("slider", "Xposition"),
        ("slider", "Yposition"),
        ("slider", "Zposition"),
    ]
    assert m.values.shape == (1, 13) and m.values[0, 12] == 13


def test_whitespace_tabs_case_braces_and_names_verbatim():
    text = (
        "\ufeff  \n\n  hierarchy\t \n"
        "ROOT\t\tmixamorig:Hips {\n"
        "\tOFFSET\t0.5   -1e-3\t+2\n"
        "\tchannels  3\tzrotation  XROTATION Yrotation   \n"
        "\tJOINT   Bip01 L.Hand  {\n"
        "\t\tOFFSET 0 1 0\n\t\tCHANNELS 1 Xrotation\n"
        "\t\tEnd   site {\n\t\t\tOFFSET 0 0 0\n"
        "} } }\n"
        "\n  Motion\n  frames:\t2 \nFrame   Time:\t 0.5\n\n"
        "  1\t2   3\t\t4 \n\n\n 5 6 7 8\n\n\t \n"
    )
    sk, m = parse(text)
    assert [j.name for j in sk.joints] == ["mixamorig:Hips", "Bip01 L.Hand", "Bip01 L.Hand_end"]
    assert sk.joints[0].offset == (0.5, -0.001, 2.0)
    assert sk.joints[0].channels == ("Zrotation", "Xrotation", "Yrotation")
    assert m.values.tolist() == [[1, 2, 3, 4], [5, 6, 7, 8]]
    assert m.fps == 2.0


def _with_eol(text, eol):
    eols = [eol] if isinstance(eol, str) else eol
    return "".join(line + eols[k % len(eols)] for k, line in enumerate(text.splitlines()))


@pytest.mark.parametrize("eol", ["\n", "\r\n", "\r", ["\r\n", "\n"], ["\n", "\r", "\r\n"]])
def test_line_endings(eol):
    sk, m = parse(GOOD)
    sk2, m2 = parse(_with_eol(GOOD, eol))
    assert sk2.joints == sk.joints
    assert np.array_equal(m2.values, m.values)


@pytest.mark.parametrize("eol", [["\r\n", "\n"], ["\r", "\n"], ["\r\n", "\r"]])
def test_line_numbers_with_mixed_line_endings(eol):
    bad = GOOD.replace("9 8 7 6 5", "9 8 7 x 5")  # line 20
    with pytest.raises(ParseError, match=r"^clip\.bvh:20: frame 2, value 4 "):
        parse(_with_eol(bad, eol))
    bad = GOOD.replace("OFFSET 0 10 0", "OFFSTE 0 10 0")  # line 8
    with pytest.raises(ParseError, match=r"^clip\.bvh:8: unknown keyword 'OFFSTE'"):
        parse(_with_eol(bad, eol))


def test_end_site_names_avoid_taken_names():
    text = """HIERARCHY
ROOT a
{
  OFFSET 0 0 0
  CHANNELS 0
  End Site
  {
    OFFSET 1 0 0
  }
  End Site
  {
    OFFSET 2 0 0
  }
  JOINT a_end
  {
    OFFSET 0 0 0
    CHANNELS 0
  }
}
MOTION
Frames: 1
Frame Time: 1
"""
    sk, m = parse(text)
    assert [j.name for j in sk.joints] == ["a", "a_end2", "a_end3", "a_end"]
    assert [j.end_site for j in sk.joints] == [False, True, True, False]
    assert m.values.shape == (1, 0)


@pytest.mark.parametrize("tail", ["\n", "", "\r", "\r\n", "\n\n  \t\n"])
def test_zero_frames_are_refused(tail):
    # A clip without frames went in and broke every later stage; refused like an AMC's.
    text = GOOD.replace("Frames: 2", "Frames: 0").split("\n1 2 3")[0] + tail
    with pytest.raises(ParseError, match=r"^clip\.bvh:17: no frames: 'Frames: 0', expected at "):
        parse(text)


@pytest.mark.parametrize("tail", ["", "\r", "\r\n", "\n\n", " \t"])
def test_last_frame_line_ends_anyhow(tail):
    _, m = parse(GOOD.rstrip("\n") + tail)
    assert m.values[-1].tolist() == list(range(9, 0, -1))


def test_content_hash_is_of_the_hierarchy():
    sk, _ = parse(GOOD)
    reformatted = (
        GOOD.replace("  ", "\t")
        .replace("\n", "\r\n")
        .replace("OFFSET 0 10 0", "OFFSET 0.0 1e1 0.00")
    )
    assert parse(reformatted.replace("1 2 3 4", "0 0 0 0"))[0].content_hash() == sk.content_hash()
    assert (
        parse(GOOD.replace("OFFSET 0 5 0", "OFFSET 0 5 1"))[0].content_hash() != sk.content_hash()
    )
    assert parse(GOOD.replace("Chest", "Neck"))[0].content_hash() != sk.content_hash()


def test_read_plain_and_gzip(tmp_path):
    (tmp_path / "a.bvh").write_text(GOOD)
    (tmp_path / "a.bvh.gz").write_bytes(gzip.compress(GOOD.encode()))
    sk, m = read_bvh(tmp_path / "a.bvh")
    skz, mz = read_bvh(tmp_path / "a.bvh.gz")
    assert skz.joints == sk.joints and np.array_equal(mz.values, m.values)
    assert mz.path == str(tmp_path / "a.bvh.gz")
    with pytest.raises(ParseError, match=r"a\.bvh: .* more than max_bytes=100"):
        read_bvh(tmp_path / "a.bvh", max_bytes=100)
    with pytest.raises(ParseError, match=r"a\.bvh\.gz: decompresses to more than max_bytes=100"):
        read_bvh(tmp_path / "a.bvh.gz", max_bytes=100)


def test_gzip_bomb_fails_fast_in_bounded_memory(tmp_path):
    path = tmp_path / "bomb.bvh.gz"
    member = gzip.compress(b" " * 2**24, compresslevel=9)  # 16 MB of spaces in ~16 kB
    path.write_bytes(gzip.compress(GOOD.encode()[:30]) + member * 64)  # 1 GB, multi-member
    assert path.stat().st_size < 2**21
    tracemalloc.start()
    t = time.perf_counter()
    with pytest.raises(ParseError, match=r"decompresses to more than max_bytes=4194304"):
        read_bvh(path, max_bytes=4 * 2**20)
    elapsed = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert elapsed < 1.0
    assert peak < 16 * 2**20


@pytest.mark.parametrize(
    "content,match",
    [
        (b"\x1f\x8b\x08\x00garbage", r"cannot read file"),
        (gzip.compress(GOOD.encode())[:-20], r"cannot read file"),
    ],
)
def test_broken_gzip(tmp_path, content, match):
    path = tmp_path / "x.bvh.gz"
    path.write_bytes(content)
    with pytest.raises(ParseError, match=match):
        read_bvh(path)


def test_unreadable_paths(tmp_path):
    with pytest.raises(ParseError, match=r"is a directory"):
        read_bvh(tmp_path)
    with pytest.raises(ParseError, match=r"cannot read file"):
        read_bvh(tmp_path / "missing.bvh")


def test_a_fifo_is_refused_not_waited_for(tmp_path):
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    with pytest.raises(ParseError, match=r"pipe\.bvh: not a regular file"):
        read_bvh(fifo)


def parse_searched(text):
    """:func:`parse` with the hierarchy read one regex search per line, as a hierarchy too long
    to split in one call is (and one with no "MOTION" in capitals)."""
    with mock.patch.object(bvh_module, "_REGION", 0):
        return parse(text)


@pytest.mark.parametrize(
    "text",
    [
        GOOD,
        _with_eol(GOOD, "\r\n"),
        _with_eol(GOOD, "\r"),
        _with_eol(GOOD, ["\r", "\n", "\r\n"]),
        GOOD.replace("Chest", "MOTION_capture"),
        GOOD.replace("MOTION", "\n\n  MOTION\r\n\r"),
        GOOD.replace("CHANNELS 3 Z", "\n\nCHANNELS 3 Z"),
    ],
    ids=["LF", "CRLF", "CR", "mixed", "MOTION in a name", "blank lines", "more blank lines"],
)
def test_both_ways_of_reading_lines_agree(text):
    sk, m = parse(text)
    sk2, m2 = parse_searched(text)
    assert sk2 == sk and np.array_equal(m2.values, m.values)
    bad = text.replace("0.04", "-1")
    assert _error(parse, bad) == _error(parse_searched, bad)


def _error(fn, text) -> str:
    with pytest.raises(ParseError) as e:
        fn(text)
    return str(e.value)


# -- bad input ---------------------------------------------------------------------------


def _without_line(text, n):
    lines = text.splitlines(keepends=True)
    return "".join(lines[: n - 1] + lines[n:])


BAD = [
    ("empty", "", r"^clip\.bvh: empty file, expected a BVH file"),
    ("blank", " \r\n\t\n", r"^clip\.bvh: empty file"),
    ("nul", GOOD.replace("OFFSET 0 10 0", "OFFSET 0\x0010 0"), r"^clip\.bvh:8: binary data"),
    ("gzip bytes", gzip.compress(GOOD.encode()), r"gzip-compressed data: read it with read_bvh"),
    (
        "no hierarchy",
        GOOD.replace("HIERARCHY", "HIERARCHX"),
        r"^clip\.bvh:1: expected 'HIERARCHY' as the first line, got 'HIERARCHX'",
    ),
    ("png", b"\x89PNG\r\n\x1a\n" + bytes(range(1, 200)), r"^clip\.bvh:1: expected 'HIERARCHY'"),
    (
        "no root brace",
        _without_line(GOOD, 15),
        r"^clip\.bvh:15: MOTION inside ROOT 'Hips' \(line 2\): expected '}' first",
    ),
    (
        "truncated",
        GOOD[: GOOD.index("    }")],
        r"^clip\.bvh:12: file ends inside the End Site of 'Chest' \(line 10\): expected '}'",
    ),
    (
        "no brace after joint",
        _without_line(GOOD, 7),
        r"^clip\.bvh:7: expected '{' after JOINT 'Chest' \(line 6\), got OFFSET",
    ),
    ("stray close", GOOD.replace("MOTION", "}\nMOTION"), r"^clip\.bvh:16: unexpected '}'"),
    (
        "stray open",
        GOOD.replace("    OFFSET 0 10 0", "    {"),
        r"^clip\.bvh:8: unexpected '{': expected one only after ROOT, JOINT or End Site",
    ),
    (
        "unknown keyword",
        GOOD.replace("OFFSET 0 10 0", "OFFSTE 0 10 0"),
        r"^clip\.bvh:8: unknown keyword 'OFFSTE' in JOINT 'Chest' \(line 6\): expected OFFSET, "
        r"CHANNELS, JOINT, End Site or '}'",
    ),
    (
        "unknown top keyword",
        GOOD.replace("MOTION", "MOTOIN"),
        r"^clip\.bvh:16: unknown keyword 'MOTOIN' in the hierarchy: expected ROOT or MOTION",
    ),
    ("end what", GOOD.replace("End Site", "End Sight"), r"^clip\.bvh:10: expected 'End Site'"),
    (
        "channel count",
        GOOD.replace("CHANNELS 3 Z", "CHANNELS 4 Z"),
        r"^clip\.bvh:9: CHANNELS declares 4 channels but names 3",
    ),
    (
        "channel count word",
        GOOD.replace("CHANNELS 3 Z", "CHANNELS three Z"),
        r"^clip\.bvh:9: CHANNELS: expected a channel count, got 'three'",
    ),
    (
        "channel name",
        GOOD.replace("3 Zrotation X", "3 Wrotation X"),
        r"^clip\.bvh:9: unknown channel 'Wrotation', expected one of Xposition Yposition "
        r"Zposition Xrotation Yrotation Zrotation",
    ),
    (
        "channel twice",
        GOOD.replace("3 Zrotation Xrotation", "3 Zrotation zrotation"),
        r"^clip\.bvh:9: CHANNELS names 'Zrotation' twice",
    ),
    (
        "channels in end site",
        GOOD.replace("OFFSET 0 5 0", "CHANNELS 0"),
        r"^clip\.bvh:12: the End Site of 'Chest' \(line 10\) takes no CHANNELS",
    ),
    (
        "end site without offset",
        _without_line(GOOD, 12),
        r"^clip\.bvh:12: the End Site of 'Chest' \(line 10\) closes without an OFFSET",
    ),
    (
        "joint without channels",
        GOOD.replace(
            "    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 5 0\n"
            "    }\n",
            "",
        ),
        r"^clip\.bvh:9: JOINT 'Chest' \(line 6\) closes without CHANNELS",
    ),
    (
        "child before channels",
        _without_line(GOOD, 5),
        r"^clip\.bvh:5: JOINT before the CHANNELS of ROOT 'Hips' \(line 2\): expected OFFSET and "
        r"CHANNELS before its first child",
    ),
    (
        "offset after child",
        GOOD.replace("  }\n}", "  }\n  OFFSET 1 1 1\n}"),
        r"^clip\.bvh:15: OFFSET after the first child of ROOT 'Hips'",
    ),
    (
        "two offsets",
        GOOD.replace("OFFSET 0 10 0", "OFFSET 0 10 0\nOFFSET 0 10 0"),
        r"^clip\.bvh:9: second OFFSET in JOINT 'Chest'",
    ),
    (
        "offset count",
        GOOD.replace("OFFSET 0 10 0", "OFFSET 0 10"),
        r"^clip\.bvh:8: OFFSET: expected 3 numbers, got 2: '0 10'",
    ),
    (
        "offset word",
        GOOD.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"),
        r"^clip\.bvh:8: OFFSET: expected a finite number, got 'ten'",
    ),
    (
        "offset nan",
        GOOD.replace("OFFSET 0 10 0", "OFFSET 0 nan 0"),
        r"^clip\.bvh:8: OFFSET: expected a finite number, got 'nan'",
    ),
    (
        "offset overflow",
        GOOD.replace("OFFSET 0 10 0", "OFFSET 0 1e999 0"),
        r"^clip\.bvh:8: OFFSET: expected a finite number, got '1e999'",
    ),
    (
        "offset underscore",
        GOOD.replace("OFFSET 0 10 0", "OFFSET 0 1_0 0"),
        r"^clip\.bvh:8: OFFSET: expected a finite number, got '1_0'",
    ),
    (
        "unnamed joint",
        GOOD.replace("JOINT Chest", "JOINT"),
        r"^clip\.bvh:6: expected a joint name after JOINT",
    ),
    (
        "duplicate joint",
        GOOD.replace("JOINT Chest", "JOINT Hips"),
        r"^clip\.bvh:6: joint 'Hips' is defined twice \(first at line 2\)",
    ),
    (
        "second root",
        GOOD.replace("MOTION", "ROOT Prop\n{\n OFFSET 0 0 0\n CHANNELS 0\n}\nMOTION"),
        r"^clip\.bvh:16: second ROOT 'Prop': only one skeleton per file is supported \(the first, "
        r"'Hips', is at line 2\)",
    ),
    (
        "root inside",
        GOOD.replace("JOINT Chest", "ROOT Chest"),
        r"^clip\.bvh:6: ROOT inside ROOT 'Hips' \(line 2\): expected JOINT",
    ),
    (
        "joint outside",
        GOOD.replace("MOTION", "JOINT Prop\nMOTION"),
        r"^clip\.bvh:16: JOINT outside any joint: expected ROOT or MOTION",
    ),
    (
        "motion and more",
        GOOD.replace("MOTION", "MOTION 2"),
        r"^clip\.bvh:16: expected MOTION alone",
    ),
    (
        "motion and brace",
        GOOD.replace("MOTION", "MOTION }"),
        r"^clip\.bvh:16: expected MOTION alone",
    ),
    (
        "no motion",
        GOOD[: GOOD.index("MOTION")],
        r"^clip\.bvh:15: file ends after the hierarchy: expected MOTION",
    ),
    ("only hierarchy", "HIERARCHY\n", r"^clip\.bvh:1: file ends before any ROOT"),
    (
        "long line",
        GOOD.replace("JOINT Chest", "JOINT " + "x" * 70_000),
        r"^clip\.bvh:6: line longer than 65536 bytes",
    ),
    (
        "no frames line",
        GOOD[: GOOD.index("Frames")],
        r"^clip\.bvh:16: file ends: expected 'Frames: <count>' after MOTION",
    ),
    (
        "frames word",
        GOOD.replace("Frames: 2", "Frame: 2"),
        r"^clip\.bvh:17: expected 'Frames: <count>' after MOTION, got 'Frame: 2'",
    ),
    (
        "frames negative",
        GOOD.replace("Frames: 2", "Frames: -2"),
        r"^clip\.bvh:17: Frames: expected a whole number of frames, got '-2'",
    ),
    (
        "frames fraction",
        GOOD.replace("Frames: 2", "Frames: 2.5"),
        r"^clip\.bvh:17: Frames: expected a whole number of frames, got '2.5'",
    ),
    (
        "no frame time",
        GOOD.replace("Frame Time: 0.04\n", ""),
        r"^clip\.bvh:18: expected 'Frame Time: <seconds>' after Frames, got '1 2 3",
    ),
    (
        "frame time zero",
        GOOD.replace("Time: 0.04", "Time: 0"),
        r"^clip\.bvh:18: Frame Time: expected a positive number of seconds, got '0'",
    ),
    (
        "frame time negative",
        GOOD.replace("Time: 0.04", "Time: -0.04"),
        r"^clip\.bvh:18: Frame Time",
    ),
    ("frame time nan", GOOD.replace("Time: 0.04", "Time: nan"), r"^clip\.bvh:18: Frame Time"),
    ("frame time inf", GOOD.replace("Time: 0.04", "Time: inf"), r"^clip\.bvh:18: Frame Time"),
    ("frame time 1e999", GOOD.replace("Time: 0.04", "Time: 1e999"), r"^clip\.bvh:18: Frame Time"),
    ("frame time word", GOOD.replace("Time: 0.04", "Time: fast"), r"got 'fast'"),
    (
        "word value",
        GOOD.replace("1 2 3 4 5", "1 2 3 4 x"),
        r"^clip\.bvh:19: frame 1, value 5 \(Hips Xrotation\): expected a number, got 'x'",
    ),
    (
        "comma value",
        GOOD.replace("3 2 1\n", "3 2,5 1\n"),
        r"^clip\.bvh:20: frame 2, value 8 \(Chest Xrotation\): expected a number, got '2,5'",
    ),
    (
        "double dot",
        GOOD.replace("3 2 1\n", "3 2 1.0.\n"),
        r"^clip\.bvh:20: frame 2, value 9 \(Chest Yrotation\): expected a number, got '1\.0\.'",
    ),
    ("non-ascii value", GOOD.replace("3 2 1\n", "3 2 1é\n"), r"^clip\.bvh:20: frame 2, value 9"),
    (
        "control byte",
        GOOD.replace("3 2 1\n", "3 2\x01 1\n"),
        r"^clip\.bvh:20: control byte 0x01, expected numbers and spaces",
    ),
    (
        "nan value",
        GOOD.replace("9 8 7 6", "9 8 7 NaN"),
        r"^clip\.bvh:20: frame 2, value 4 \(Hips Zrotation\): 'NaN' is not a finite number",
    ),
    ("inf value", GOOD.replace("9 8 7 6", "9 8 7 -inf"), r"'-inf' is not a finite number"),
    ("overflow value", GOOD.replace("9 8 7 6", "9 8 7 1e400"), r"'1e400' is not a finite number"),
    (
        "huge value",
        GOOD.replace("9 8 7 6", "9 8 7 1e308"),
        r"'1e308' is not a finite number of magnitude <= 1e\+09",
    ),
    (
        "too few values",
        GOOD.replace("3 2 1\n", "3 2\n"),
        r"^clip\.bvh:20: frame 2: 8 values, expected 9 \(one per channel of the hierarchy\)",
    ),
    (
        "too many values",
        GOOD.replace("7 8 9\n", "7 8 9 10\n"),
        r"^clip\.bvh:19: frame 1: 10 values, expected 9",
    ),
    (
        "fewer frames",
        GOOD.replace("Frames: 2", "Frames: 3"),
        r"^clip\.bvh:17: 'Frames:' declares 3 frames, but the file has only 2 frame lines \(the "
        r"last at line 20\)",
    ),
    (
        "more frames",
        GOOD.replace("Frames: 2", "Frames: 1"),
        r"^clip\.bvh:20: frame line 2, but 'Frames:' \(line 17\) declares only 1",
    ),
    (
        "values without channels",
        GOOD.replace("6 Xposition Yposition Zposition Zrotation Xrotation Yrotation", "0").replace(
            "3 Zrotation Xrotation Yrotation", "0"
        ),
        r"^clip\.bvh:19: values in MOTION, but the hierarchy has no channels",
    ),
]


@pytest.mark.parametrize("text,match", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input(text, match):
    with pytest.raises(ParseError, match=match):
        parse(text)


def test_bad_line_is_reported_before_a_later_count_error():
    text = GOOD.replace("1 2 3 4 5", "1 2 3 4 x").replace("3 2 1\n", "3 2\n")
    with pytest.raises(ParseError, match=r":19: frame 1, value 5"):
        parse(text)
    text = GOOD.replace("7 8 9\n", "7 8\n").replace("9 8 7", "9 x 7")
    with pytest.raises(ParseError, match=r":19: frame 1: 8 values"):
        parse(text)


# -- time linear in the input ------------------------------------------------------------

TEN_MB = 10 * 2**20
_BIG = [
    (
        "spaces in hierarchy",
        GOOD.replace("{\n  OFFSET 0 0 0", "{" + " " * TEN_MB + "\nOFFSET 0 0 0"),
        None,
    ),
    ("blank lines in hierarchy", GOOD.replace("MOTION", "\n" * TEN_MB + "MOTION"), None),
    (
        "CR lines in hierarchy",
        GOOD.replace("MOTION", "\r" * TEN_MB + "MOTOIN"),
        rf"^clip\.bvh:{16 + TEN_MB}: unknown keyword 'MOTOIN'",
    ),
    (
        "CRLF lines then error",
        GOOD.replace("\n", "\r\n").replace("MOTION", "\r\n" * (TEN_MB // 2) + "}"),
        rf"^clip\.bvh:{16 + TEN_MB // 2}: unexpected '}}'",
    ),
    ("spaces in motion", GOOD.replace("1 2 3", "1" + " " * TEN_MB + "2 3"), None),
    ("blank lines in motion", GOOD.replace("9\n9 8", "9" + "\n" * TEN_MB + "9 8"), None),
    ("tabs after motion", GOOD + "\t" * TEN_MB, None),
    (
        "long frame line",
        GOOD.replace("3 2 1\n", "3 2 1" + " 1.5" * (TEN_MB // 4) + "\n"),
        rf":20: frame 2: {9 + TEN_MB // 4} values, expected 9",
    ),
    (
        "long token",
        GOOD.replace("3 2 1\n", "3 2 1" + "1" * TEN_MB + "x\n"),
        r":20: frame 2, value 9 \(Chest Yrotation\): expected a number, got '1111",
    ),
    (
        "many bad tokens",
        GOOD.replace("3 2 1\n", "3 2 1\n" + "x " * (TEN_MB // 2)),
        r":21: frame 3, value 1 \(Hips Xposition\): expected a number, got 'x'",
    ),
    (
        "long hierarchy line",
        GOOD.replace("JOINT Chest", "JOINT " + "C" * TEN_MB),
        r":6: line longer than",
    ),
    (
        "long offset line",
        GOOD.replace("OFFSET 0 10 0", "OFFSET" + " 1" * (TEN_MB // 2)),
        r":8: line longer than",
    ),
    ("opening braces", GOOD.replace("MOTION", "{\n" * (TEN_MB // 2)), r":16: unexpected '\{'"),
]


@pytest.mark.parametrize("text,match", [b[1:] for b in _BIG], ids=[b[0] for b in _BIG])
def test_large_runs_take_linear_time(text, match):
    data = text.encode()
    t = time.perf_counter()
    if match is None:
        sk, m = parse(data)
        assert m.n_frames == 2 and len(sk.joints) == 3
    else:
        with pytest.raises(ParseError, match=match):
            parse(data)
    # Linear: about 0.1-0.8 s for these 10 MB runs; quadratic would take hours. The margin is
    # for a machine whose other core is busy (0.75 s became 1.02 s under a full suite's load).
    assert time.perf_counter() - t < 3.0


# -- properties --------------------------------------------------------------------------

_NAMES = st.text(alphabet="abcXYZ019_:.- ", min_size=1, max_size=12).filter(
    lambda s: s == s.strip()
)
_CHANNELS = st.permutations(CHANNEL_NAMES).flatmap(
    lambda p: st.integers(0, 6).map(lambda k: tuple(p[:k]))
)
_FLOATS = st.floats(-MAX_ABS_VALUE, MAX_ABS_VALUE, width=64)


@st.composite
def skeletons(draw):
    """Random joints in preorder: each new one hangs off the path from the root to the last."""
    n = draw(st.integers(1, 8))
    names = draw(st.lists(_NAMES, min_size=n, max_size=n, unique=True))
    joints, path = [], []
    for i in range(n):
        end = i > 0 and draw(st.booleans())
        parent = -1 if i == 0 else draw(st.sampled_from(path))
        offset = tuple(draw(_FLOATS) for _ in range(3))
        channels = () if end else draw(_CHANNELS)
        joints.append(BvhJoint(names[i], parent, offset, channels, end))
        path = path[: path.index(parent) + 1] if parent >= 0 else []
        if not end:
            path.append(i)
    return _with_end_names(joints)


def _with_end_names(joints):
    """The reader's End Site names: parent name + "_end", numbered past names taken."""
    taken = {j.name for j in joints if not j.end_site}
    out = []
    for j in joints:
        if j.end_site:
            base, k = joints[j.parent].name + "_end", 1
            name = base
            while name in taken:
                k += 1
                name = f"{base}{k}"
            taken.add(name)
            j = BvhJoint(name, j.parent, j.offset, (), True)
        out.append(j)
    return out


_STYLES = st.fixed_dictionaries(
    {
        "eol": st.sampled_from(["\n", "\r\n", "\r", ["\n", "\r\n"], ["\r", "\n", "\r\n"]]),
        "indent": st.sampled_from(["  ", "\t", " \t "]),
        "sep": st.sampled_from([" ", "\t", "  \t"]),
    }
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(joints=skeletons(), data=st.data(), style=_STYLES, frame_time=st.floats(1e-6, 10.0))
def test_round_trip(joints, data, style, frame_time):
    n_channels = sum(len(j.channels) for j in joints)
    n_frames = data.draw(st.integers(1, 5))  # (0 frames are refused)
    values = np.array(
        data.draw(
            st.lists(_FLOATS, min_size=n_frames * n_channels, max_size=n_frames * n_channels)
        ),
        np.float64,
    ).reshape(n_frames, n_channels)
    text = bvh_text(joints, values, frame_time, **style)
    sk, m = parse(text)
    sk2, m2 = parse_searched(text)
    assert sk2 == sk and m2.values.tobytes() == m.values.tobytes()
    assert list(sk.joints) == joints
    assert m.values.shape == (n_frames, n_channels)
    assert m.values.tobytes() == values.tobytes()  # bit for bit, -0.0 included
    assert m.frame_time == frame_time


@settings(max_examples=100, deadline=None)
@given(rows=st.integers(1, 30), cols=st.integers(1, 12), data=st.data())
def test_a_bad_value_is_reported_at_its_line(rows, cols, data):
    joints = [BvhJoint("r", -1, (0.0, 0.0, 0.0), CHANNEL_NAMES[: min(cols, 6)], False)]
    if cols > 6:
        joints.append(BvhJoint("c", 0, (0.0, 0.0, 0.0), CHANNEL_NAMES[: cols - 6], False))
    values = np.arange(rows * cols, dtype=float).reshape(rows, cols)
    text = bvh_text(joints, values, 0.1)
    row, col = data.draw(st.integers(0, rows - 1)), data.draw(st.integers(0, cols - 1))
    word = data.draw(st.sampled_from(["x", "1..2", "--1", "e", "1e", "0x1", "nan?"]))
    lines = text.split("\n")
    first = lines.index("Frame Time: 0.1") + 1
    fields = lines[first + row].split(" ")
    fields[col] = word
    lines[first + row] = " ".join(fields)
    with pytest.raises(
        ParseError,
        match=rf"^clip\.bvh:{first + row + 1}: frame {row + 1}, "
        rf"value {col + 1} \(.*\): expected a number",
    ):
        parse("\n".join(lines))


_PIECES = [
    "{",
    "}",
    "\n",
    "\r",
    " ",
    "\t",
    "0",
    "-",
    ".",
    "e",
    "x",
    "\x01",
    "\xff",
    "MOTION",
    "JOINT J",
    "End Site",
    "OFFSET 1 2 3",
    "CHANNELS 1 Xrotation",
    "Frames: 1",
    "nan",
]


@settings(max_examples=300, deadline=None)
@given(
    edits=st.lists(
        st.tuples(st.integers(0, len(GOOD)), st.integers(0, 3), st.sampled_from(_PIECES)),
        min_size=1,
        max_size=4,
    )
)
def test_damaged_files_raise_parse_error_or_parse(edits):
    """Cut bytes out of a good file and splice pieces in: the reader either reads the result
    or raises ParseError, never anything else."""
    text = GOOD
    for at, cut, piece in edits:
        text = text[:at] + piece + text[at + cut :]
    try:
        sk, m = parse(text.encode("latin-1"))
    except ParseError as e:
        assert e.line is None or e.line >= 1
    else:
        assert m.values.shape == (m.n_frames, len(sk.channel_layout()))


# -- real files --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real(data_dir):
    folder = data_dir / "bvh" / "cmu-iclone"
    with open(folder / "clips.csv") as fh:
        clips = {row["clip_id"]: row for row in csv.DictReader(fh)}
    return folder, clips


def test_every_real_file(real):
    folder, clips = real
    files = sorted(folder.glob("*.bvh"))
    assert len(files) == 40 and {f.stem for f in files} == set(clips)
    hashes = set()
    for f in files:
        sk, m = read_bvh(f)
        declared = int(re.search(rb"Frames:\s*(\d+)", f.read_bytes()).group(1))
        assert m.n_frames == declared == int(clips[f.stem]["frames"]), f.name
        assert m.frame_time == float(clips[f.stem]["frame_time"]) == 0.016667
        assert round(m.fps) == 60
        joints = [j for j in sk.joints if not j.end_site]
        cc = [j.name for j in joints if j.name.startswith("CC_Base_")]
        assert len(cc) == 100 and {j.name for j in joints} - set(cc) <= {"RL_BoneRoot"}, f.name
        assert sk.joints[0].parent == -1 and len(sk.joints[0].channels) == 6
        assert all(len(j.channels) == 3 for j in joints[1:])
        assert m.values.shape == (declared, 6 + 3 * (len(joints) - 1))
        assert np.isfinite(m.values).all()
        hashes.add(sk.content_hash())
    assert len(hashes) < 40  # some trials share a rig


def test_real_spot_values(real):
    folder, _ = real
    sk, m = read_bvh(folder / "01_01.bvh")
    assert sk.joints[0].name == "CC_Base_Hip" and sk.joints[0].offset == (0.0, 105.214226, 2.1e-05)
    assert sk.joints[0].channels == (
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Yrotation",
        "Xrotation",
    )
    assert m.values[0, :4].tolist() == [0.056791, 7.151138, 0.213898, -2.139018]
    assert m.values[-1, -3:].tolist() == [0.0, -0.0, 0.0]


@pytest.mark.parametrize("name", ["07_12.bvh", "02_02.bvh"])  # the two smallest files
def test_real_files_match_the_bvh_package(real, name):
    bvh = pytest.importorskip("bvh")  # PyPI: bvh
    folder, _ = real
    path = folder / name
    sk, m = read_bvh(path)
    ref = bvh.Bvh(path.read_text())
    joints = [j for j in sk.joints if not j.end_site]
    assert [j.name for j in joints] == ref.get_joints_names()
    for j in joints:
        assert j.offset == pytest.approx(ref.joint_offset(j.name), abs=1e-9)
        assert list(j.channels) == ref.joint_channels(j.name)
        parent = ref.joint_parent(j.name)
        assert (sk.joints[j.parent].name if j.parent >= 0 else None) == (parent and parent.name)
    assert (m.n_frames, m.frame_time) == (ref.nframes, ref.frame_time)
    frames = np.array(ref.frames, np.float64)
    np.testing.assert_allclose(m.values, frames, rtol=0, atol=1e-9)
