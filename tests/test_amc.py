from __future__ import annotations

import math
import re

import numpy as np
import pytest
from factories import SkeletonSpec, amc_text, asf_text, random_frames, write
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mocapdb.errors import ParseError
from mocapdb.ingest import amc as amc_module
from mocapdb.ingest.amc import parse_amc, read_amc
from mocapdb.ingest.asf import read_asf
from mocapdb.ingest.numbers import MAX_ABS_VALUE, parse_fields, parse_floats

SPEC = SkeletonSpec()


@pytest.fixture
def skeleton(tmp_path):
    return read_asf(write(tmp_path / "s.asf", asf_text(SPEC)))


def parse(text, skeleton, **kw):
    return parse_amc(text.encode("latin-1"), skeleton, path="clip.amc", **kw)


# -- real files --------------------------------------------------------------------------


def _real_pairs(data_dir):
    from mocapdb.ingest.scan import plan

    sources, errors = plan([data_dir])
    assert not errors
    return [s for s in sources if s.amc.name.endswith((".amc", ".amc.gz"))]  # not the BVH


def test_every_real_file_frame_count_is_last_frame_number(data_dir):
    sources = _real_pairs(data_dir)
    assert len(sources) == 392
    total = 0
    skeletons = {}
    for src in sources:
        sk = skeletons.setdefault(src.asf, read_asf(src.asf))
        m = read_amc(src.amc, sk)
        # The last frame-number line of the file, read independently of the parser.
        lines = src.amc.read_bytes().split(b"\n")
        last = next(int(ln) for ln in reversed(lines) if ln.strip().isdigit())
        assert m.n_frames == last, src.clip_id
        assert m.values.shape == (last, 62)
        total += m.n_frames
    assert total == 193_962


@pytest.mark.parametrize(
    "rel,frame,bone,expected",
    [
        # Copied by eye from the files: HDM05 (CRLF bone lines, LF frame lines) and CMU.
        (
            "hdm05/amc/HDM_bd_depositFloorR_001_120.amc",
            1,
            "root",
            [5.19708, 17.2839, -4.18609, 248.435, 87.4513, -96.5087],
        ),
        (
            "hdm05/amc/HDM_bd_depositFloorR_001_120.amc",
            1,
            "rclavicle",
            [3.97569e-015, 1.51076e-014],
        ),
        (
            "hdm05/amc/HDM_bd_depositFloorR_001_120.amc",
            2,
            "root",
            [5.28893, 17.294, -4.18958, 246.372, 87.4301, -98.6738],
        ),
        ("cmu/amc/02_01.amc", 1, "lhumerus", [-51.9812, 32.3861, 64.939]),
        ("cmu/amc/02_01.amc", 1, "ltoes", [-10.2227]),
    ],
)
def test_spot_values(data_dir, rel, frame, bone, expected):
    path = data_dir / rel
    asf = (
        path.parent.parent
        / "asf"
        / (
            "_".join(path.stem.split("_")[:2]) + ".asf"
            if path.stem.startswith("HDM")
            else path.stem.split("_")[0] + ".asf"
        )
    )
    sk = read_asf(asf)
    m = read_amc(path, sk)
    layout = sk.dof_layout(m.bone_order)
    cols = [i for i, (b, _, _) in enumerate(layout) if b == bone]
    assert m.values[frame - 1, cols].tolist() == expected  # exact, not approximately


def test_spot_values_against_every_token(data_dir):
    # A whole file cross-checked against Python's float() on every token.
    path = data_dir / "cmu" / "amc" / "09_06.amc"
    sk = read_asf(data_dir / "cmu" / "asf" / "09.asf")
    m = read_amc(path, sk)
    tokens = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if parts and parts[0][0].isalpha():
            tokens.extend(float(t) for t in parts[1:])
    assert np.array_equal(m.values.ravel(), np.array(tokens))


# -- synthetic: round trip and variants ---------------------------------------------------


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n=st.integers(1, 30),
    seed=st.integers(0, 10_000),
    crlf=st.booleans(),
    shuffle=st.booleans(),
)
def test_round_trip(skeleton, n, seed, crlf, shuffle):
    frames = random_frames(SPEC, n, seed)
    order = SPEC.amc_order()
    if shuffle:
        order = list(np.random.default_rng(seed).permutation(order))
    text = amc_text(SPEC, frames, newline="\r\n" if crlf else "\n", order=order)
    m = parse(text, skeleton, bone_order=tuple(SPEC.amc_order()))
    assert np.array_equal(m.values, frames)


@settings(max_examples=30, deadline=None)
@given(
    values=st.lists(st.floats(-MAX_ABS_VALUE, MAX_ABS_VALUE, width=64), min_size=62, max_size=62)
)
def test_any_double_round_trips_exactly(values):
    sk = _small_skeleton_cache()
    spec = SkeletonSpec()
    frames = np.array([values[: spec.total_dofs()]])
    m = parse(amc_text(spec, frames), sk)
    assert np.array_equal(m.values, frames)


_SK = {}


def _small_skeleton_cache():
    if "sk" not in _SK:
        import tempfile
        from pathlib import Path

        d = Path(tempfile.mkdtemp())
        _SK["sk"] = read_asf(write(d / "s.asf", asf_text(SPEC)))
    return _SK["sk"]


def test_bones_in_any_order_inside_frames(skeleton):
    frames = random_frames(SPEC, 4, 1)
    text = amc_text(SPEC, frames)
    # Swap two bone lines in frame 3 only.
    lines = text.split("\n")
    i = lines.index("3")
    lines[i + 1], lines[i + 4] = lines[i + 4], lines[i + 1]
    m = parse("\n".join(lines), skeleton)
    assert np.array_equal(m.values, frames)


def test_mixed_line_endings(skeleton):
    frames = random_frames(SPEC, 3, 2)
    text = amc_text(SPEC, frames, newline="\r\n")
    text = text.replace("\r\n2\r\n", "\n2\n")  # HDM05: LF frame lines among CRLF bone lines
    assert np.array_equal(parse(text, skeleton).values, frames)


def test_radians_are_stored_as_degrees(skeleton):
    frames = random_frames(SPEC, 2, 3)
    m = parse(amc_text(SPEC, frames, header=(":FULLY-SPECIFIED", ":RADIANS")), skeleton)
    layout = skeleton.dof_layout(m.bone_order)
    rot = np.array([d.startswith("r") for _, d, _ in layout])
    assert m.angle_unit == "rad"
    assert np.allclose(m.values[:, rot], frames[:, rot] * 180 / math.pi)
    assert np.array_equal(m.values[:, ~rot], frames[:, ~rot])  # translations untouched


def test_gzip(tmp_path, skeleton):
    frames = random_frames(SPEC, 3, 4)
    path = write(tmp_path / "c.amc.gz", amc_text(SPEC, frames), gz=True)
    assert np.array_equal(read_amc(path, skeleton).values, frames)


def test_bone_without_dofs_and_blank_lines_tolerated(skeleton):
    frames = random_frames(SPEC, 2, 5)
    text = amc_text(SPEC, frames).replace("\n2\n", "\n\nlhipjoint\n\n2\n")
    assert np.array_equal(parse(text, skeleton).values, frames)


# -- the bad-input matrix -----------------------------------------------------------------


def _text(n=4):
    return amc_text(SPEC, random_frames(SPEC, n, 7))


def _replace_line(text, old_prefix, new, occurrence=1):
    lines = text.split("\n")
    hits = [i for i, ln in enumerate(lines) if ln.startswith(old_prefix)]
    lines[hits[occurrence - 1]] = new
    return "\n".join(lines)


def _drop_line(text, prefix, occurrence=1):
    lines = text.split("\n")
    hits = [i for i, ln in enumerate(lines) if ln.startswith(prefix)]
    del lines[hits[occurrence - 1]]
    return "\n".join(lines)


BAD = {
    "missing header": (
        lambda: _text().replace(":FULLY-SPECIFIED\n", ""),
        r"clip\.amc:\d+: missing header ':FULLY-SPECIFIED'",
    ),
    "missing angle unit": (
        lambda: _text().replace(":DEGREES\n", ""),
        r"clip\.amc:\d+: expected exactly one of ':DEGREES' or ':RADIANS'",
    ),
    "unknown header": (
        lambda: _text().replace(":DEGREES", ":DEGREES\n:SOMETHING-ELSE"),
        r"clip\.amc:4: unknown header ':SOMETHING-ELSE'",
    ),
    "repeated header": (
        lambda: _text().replace(":DEGREES", ":DEGREES\n:degrees"),
        r"clip\.amc:4: header ':DEGREES' appears twice",
    ),
    "unknown bone": (
        lambda: _replace_line(_text(), "ltibia", "lknee 1.0", 2),
        r"clip\.amc:\d+: unknown bone 'lknee': the ASF s\.asf has no such bone",
    ),
    "bone missing from a frame": (
        lambda: _drop_line(_text(), "rfemur", 2),
        r"clip\.amc:\d+: frame 2: bone 'rfemur' is missing",
    ),
    "too few values": (
        lambda: _replace_line(_text(), "lfemur", "lfemur 1.0 2.0", 3),
        r"clip\.amc:\d+: frame 3: bone 'lfemur' has 2 values, the ASF declares 3",
    ),
    "too many values": (
        lambda: _replace_line(_text(), "ltibia", "ltibia 1.0 2.0", 1),
        r"clip\.amc:\d+: frame 1: bone 'ltibia' has 2 values, the ASF declares 1",
    ),
    "non-numeric token": (
        lambda: _replace_line(_text(), "ltibia", "ltibia 1.2.3", 2),
        r"clip\.amc:\d+: expected a number, got '1\.2\.3'",
    ),
    "nan": (
        lambda: _replace_line(_text(), "ltibia", "ltibia nan", 2),
        r"clip\.amc:\d+: value nan is not a finite number",
    ),
    "inf": (
        lambda: _replace_line(_text(), "rhand", "rhand 1.0 -inf", 1),
        r"clip\.amc:\d+: value -inf is not a finite number",
    ),
    "frame-number gap": (
        lambda: _replace_line(_text(), "3", "4"),
        r"clip\.amc:\d+: frame number 4: frame-number gap \(expected 3 after frame 2\)",
    ),
    "duplicate frame number": (
        lambda: _replace_line(_text(), "3", "2"),
        r"clip\.amc:\d+: frame number 2: duplicate frame number",
    ),
    "frames out of order": (
        lambda: _replace_line(_replace_line(_text(), "3", "x"), "2", "3").replace("\nx\n", "\n2\n"),
        r"clip\.amc:\d+: frame number 3: frame-number gap|frames out of order",
    ),
    "first frame not 1": (
        lambda: amc_text(SPEC, random_frames(SPEC, 2, 1), first_frame=5),
        r"clip\.amc:4: frame number 5: the first frame must be 1",
    ),
    "truncated last frame": (
        lambda: _text().rsplit("rhipjoint", 1)[0].rsplit("\nrfemur", 1)[0] + "\n",
        r"clip\.amc:\d+: frame 4: bone '\w+' is missing \(truncated last frame\?\)",
    ),
    "truncated last line": (
        lambda: _text()[:-8],
        r"clip\.amc:\d+: frame 4: bone 'lhumerus' has \d values, the ASF declares 3|expected a number",
    ),
    "empty file": (lambda: "", r"clip\.amc: empty file"),
    "header only": (lambda: ":FULLY-SPECIFIED\n:DEGREES\n", r"no frames"),
    "binary garbage": (
        lambda: bytes(range(256)).decode("latin-1") * 4,
        r"clip\.amc: binary data",
    ),
    "binary after header": (
        lambda: ":FULLY-SPECIFIED\n:DEGREES\n1\nroot \xff\xfe\x80\n",
        r"clip\.amc:4: binary data",
    ),
    "bone line before any frame": (
        lambda: _text().replace("\n1\n", "\n", 1),
        r"clip\.amc:\d+: expected frame number 1 before the first bone line|first frame",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input(skeleton, case):
    make, message = BAD[case]
    with pytest.raises(ParseError, match=message):
        parse(make(), skeleton)


def test_out_of_order_frames_message(skeleton):
    text = _text(5)
    lines = text.split("\n")
    i3, i4 = lines.index("3"), lines.index("4")
    lines[i3], lines[i4] = "4", "3"
    with pytest.raises(ParseError, match=r"frame number 4: frame-number gap"):
        parse("\n".join(lines), skeleton)
    lines[i3], lines[i4] = "3", "2"
    with pytest.raises(ParseError, match=r"frame number 2: frames out of order \(after frame 3\)"):
        parse("\n".join(lines), skeleton)


def test_amc_of_another_skeleton(tmp_path, skeleton):
    other = SkeletonSpec(bones=(("hips", "root", ("rx", "ry", "rz")), ("spine", "hips", ("rx",))))
    text = amc_text(other, random_frames(other, 2, 1))
    with pytest.raises(ParseError, match=r"unknown bone 'hips'"):
        parse(text, skeleton)


def test_amc_missing_a_bone_everywhere(skeleton):
    text = "\n".join(ln for ln in _text().split("\n") if not ln.startswith("rhand"))
    with pytest.raises(
        ParseError, match=r"the bones of frame 1 do not match the ASF s\.asf: missing rhand"
    ):
        parse(text, skeleton)


def test_error_line_numbers_are_file_lines(skeleton):
    text = _replace_line(_text(), "ltibia", "ltibia abc", 2)
    expected = text.split("\n").index("ltibia abc") + 1
    with pytest.raises(ParseError) as info:
        parse(text, skeleton)
    assert info.value.line == expected
    assert str(info.value).startswith(f"clip.amc:{expected}: ")


def test_unreadable_and_directory(tmp_path, skeleton):
    with pytest.raises(ParseError, match="is a directory"):
        read_amc(tmp_path, skeleton)
    with pytest.raises(ParseError, match="cannot read file"):
        read_amc(tmp_path / "nope.amc", skeleton)
    bad_gz = write(tmp_path / "x.amc.gz", b"not gzip at all")
    with pytest.raises(ParseError, match="cannot read file"):
        read_amc(bad_gz, skeleton)


# -- the fast path (frames that repeat frame 1) against the general path --------------------
#
# parse_amc first tries amc._read_repeated_frames, which gives up (None) on anything but a file
# whose frames all repeat frame 1's layout; the general path (_AmcParser._read_body) then reads
# the file or raises. The fast path must never return anything the general path would not.


def _both_paths(data: bytes, sk, bone_order=None):
    """(fast path result or None, general path result or its error message)."""
    parser = amc_module._AmcParser(data, sk, "clip.amc")
    _, offset, first_line = parser.header()
    fast = amc_module._read_repeated_frames(parser, offset, bone_order)
    try:
        general = parser._read_body(offset, first_line, bone_order)
    except ParseError as e:
        general = str(e)
    return fast, general


def _assert_fast_agrees(data: bytes, sk, bone_order=None):
    fast, general = _both_paths(data, sk, bone_order)
    if fast is not None:
        assert not isinstance(general, str), (
            f"fast path read a file the general path rejects: {general}"
        )
        assert fast[1] == general[1]
        assert fast[0].dtype == general[0].dtype and fast[0].flags.c_contiguous
        # Bitwise, so that -0.0 and 0.0 count as different.
        assert np.array_equal(fast[0].view(np.uint64), general[0].view(np.uint64))
    return fast, general


def _real_asf(amc_path):
    stem = amc_path.name.split(".")[0]
    name = "_".join(stem.split("_")[:2]) if stem.startswith("HDM") else stem.split("_")[0]
    return amc_path.parent.parent / "asf" / f"{name}.asf"


@pytest.mark.parametrize(
    "rel",
    [
        "hdm05/amc/HDM_bd_depositFloorR_001_120.amc",  # CRLF bone lines, LF frame lines
        "cmu/amc/02_01.amc",  # CRLF
        "cmu/amc/09_06.amc",
        "cmu/amc/09_11.amc",  # no newline at the end of the file
    ],
)
def test_real_files_take_the_fast_path(data_dir, rel, monkeypatch):
    path = data_dir / rel
    sk = read_asf(_real_asf(path))
    fast, general = _assert_fast_agrees(path.read_bytes(), sk)
    assert fast is not None

    def no_general_path(*args):
        raise AssertionError("the general path was used")

    monkeypatch.setattr(amc_module._AmcParser, "_read_body", no_general_path)
    assert np.array_equal(read_amc(path, sk).values, general[0])


def _spec_text(newline="\n", n=5, seed=3, order=None, **kw):
    return amc_text(SPEC, random_frames(SPEC, n, seed), newline=newline, order=order, **kw)


def _shuffled():
    return list(np.random.default_rng(4).permutation(SPEC.amc_order()))


# Layouts that repeat in every frame, however odd: the fast path reads them all.
REPEATING = {
    "lf": lambda: _spec_text(),
    "crlf": lambda: _spec_text("\r\n"),
    "hdm05 line ends": lambda: re.sub(r"\r\n(\d+)\r\n", r"\n\1\n", _spec_text("\r\n")),
    "tabs": lambda: _spec_text().replace(" ", "\t"),
    "double spaces": lambda: _spec_text().replace(" ", "  "),
    "trailing spaces": lambda: _spec_text().replace("\n", " \n"),
    "blank line after every line": lambda: _spec_text().replace("\n", "\n\n"),
    "no final newline": lambda: _spec_text().rstrip("\n"),
    "trailing blank lines": lambda: _spec_text() + "\n \n\t\n",
    "shuffled bone order": lambda: _spec_text(order=_shuffled()),
    "bone without dofs in every frame": lambda: _spec_text().replace(
        "\nlfemur", "\nlhipjoint\nlfemur"
    ),
    "odd but plain numbers": lambda: _replace_line(
        _replace_line(
            _replace_line(_spec_text(), "ltibia", "ltibia -0", 2), "ltibia", "ltibia 1e5", 3
        ),
        "ltibia",
        "ltibia 007.50",
        4,
    ),
    "frame number 2.0": lambda: _replace_line(_spec_text(), "2", "2.0"),
    "radians": lambda: _spec_text(header=(":FULLY-SPECIFIED", ":RADIANS")),
}


@pytest.mark.parametrize("case", sorted(REPEATING))
def test_fast_path_reads_repeating_layouts(skeleton, case):
    data = REPEATING[case]().encode("latin-1")
    fast, general = _assert_fast_agrees(data, skeleton)
    assert fast is not None and not isinstance(general, str)
    m = parse_amc(data, skeleton, path="clip.amc")
    if case != "radians":  # (parse_amc converts radians to degrees afterwards)
        assert np.array_equal(m.values, general[0])


def test_fast_path_with_a_given_bone_order(skeleton):
    data = _spec_text(order=_shuffled()).encode()
    order = tuple(SPEC.amc_order())
    fast, general = _assert_fast_agrees(data, skeleton, order)
    assert fast is not None and fast[1] == order


# Valid files the fast path leaves to the general path; both must give the same values.
IRREGULAR = {
    "blank line once": lambda: _spec_text().replace("\n3\n", "\n\n3\n"),
    "leading spaces once": lambda: _spec_text().replace("\nrhand", "\n  rhand", 1),
    "leading spaces on the first line": lambda: _spec_text().replace("\n1\n", "\n 1\n"),
    "trailing space once": lambda: _spec_text().replace("\n3\n", " \n3\n"),
    "one frame in another bone order": lambda: "\n".join(_swap(_spec_text().split("\n"), "3")),
    "single frame": lambda: _spec_text(n=1),
    "long trailing whitespace": lambda: _spec_text() + " " * 200,
    "number with leading dot": lambda: _replace_line(_spec_text(), "ltibia", "ltibia .5", 2),
    "negative with leading dot": lambda: _replace_line(_spec_text(), "ltibia", "ltibia -.5", 2),
    "plus sign": lambda: _replace_line(_spec_text(), "ltibia", "ltibia +1.5", 2),
    "bone without dofs in one frame": lambda: _spec_text().replace("\n3\n", "\n3\nlhipjoint\n"),
    "mixed line ends": lambda: _spec_text("\r\n").replace("\r\n3\r\n", "\n3\n"),
}


def _swap(lines, frame):
    i = lines.index(frame)
    lines[i + 1], lines[i + 2] = lines[i + 2], lines[i + 1]
    return lines


@pytest.mark.parametrize("case", sorted(IRREGULAR))
def test_general_path_reads_irregular_layouts(skeleton, case):
    data = IRREGULAR[case]().encode("latin-1")
    fast, general = _assert_fast_agrees(data, skeleton)
    assert fast is None, "expected the general path"
    assert not isinstance(general, str), general
    assert np.array_equal(parse_amc(data, skeleton).values, general[0])


def test_control_bytes_between_tokens_are_reported_at_their_line(skeleton):
    # Bytes < 32 other than ASCII whitespace split tokens, but Arrow's trim keeps them: the
    # general path reports the first value they stand before, and the fast path must not read
    # the file instead.
    data = _spec_text().replace(" ", "\x01").encode()
    fast, general = _both_paths(data, skeleton)
    assert fast is None and isinstance(general, str)
    with pytest.raises(ParseError, match=r"^<bytes>:5: expected a number, got '\\x01"):
        parse_amc(data, skeleton)


@pytest.mark.parametrize("case", sorted(BAD))
def test_fast_path_rejects_every_bad_input(skeleton, case):
    make, _ = BAD[case]
    data = make().encode("latin-1")
    parser = amc_module._AmcParser(data, skeleton, "clip.amc")
    try:
        _, offset, _ = parser.header()
    except ParseError:
        return  # the header is shared by both paths
    assert amc_module._read_repeated_frames(parser, offset, None) is None


_ODD_TOKENS = [
    "+1",
    ".5",
    "-.5",
    "-",
    "1e5",
    "1E-3",
    "nan",
    "inf",
    "-inf",
    "1.2.3",
    "0x10",
    "e5",
    "1e",
    "--1",
    "2.0",
    "007",
    "-0",
    "1e999",
    "lfemur",
    "rhand",
    "abc",
    "1.",
    "-1.",
    "\x01",
    "3",
    "1",
    "root",
]
_EDITS = [
    "token",
    "blank",
    "lead",
    "trail",
    "tab",
    "double",
    "swap",
    "drop",
    "dup",
    "cr",
    "eof",
    "join",
]


def _mutate(text: str, edits) -> str:
    lines = text.split("\n")
    head, body = lines[:3], lines[3:]
    for kind, at, token in edits:
        i = at % len(body)
        line = body[i]
        if kind == "token":
            parts = line.split(" ")
            parts[at % len(parts)] = token
            body[i] = " ".join(parts)
        elif kind == "blank":
            body.insert(i, "")
        elif kind == "lead":
            body[i] = " " + line
        elif kind == "trail":
            body[i] = line + token[:1].replace("r", " ")
        elif kind == "tab":
            body[i] = line.replace(" ", "\t", 1)
        elif kind == "double":
            body[i] = line.replace(" ", "  ", 1)
        elif kind == "swap" and i + 1 < len(body):
            body[i], body[i + 1] = body[i + 1], line
        elif kind == "drop" and len(body) > 1:
            del body[i]
        elif kind == "dup":
            body.insert(i, line)
        elif kind == "cr":
            body[i] = line + "\r"
        elif kind == "eof":
            body[-1] = body[-1] + token
        elif kind == "join" and i + 1 < len(body):
            body[i : i + 2] = [line + " " + body[i + 1]]
    return "\n".join(head + body)


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 1000),
    n=st.integers(1, 4),
    crlf=st.booleans(),
    shuffle=st.booleans(),
    edits=st.lists(
        st.tuples(st.sampled_from(_EDITS), st.integers(0, 10_000), st.sampled_from(_ODD_TOKENS)),
        max_size=3,
    ),
)
def test_fast_path_agrees_with_general_path_on_mutated_files(
    skeleton, seed, n, crlf, shuffle, edits
):
    order = list(np.random.default_rng(seed).permutation(SPEC.amc_order())) if shuffle else None
    text = amc_text(
        SPEC, random_frames(SPEC, n, seed), newline="\r\n" if crlf else "\n", order=order
    )
    data = _mutate(text, edits).encode("latin-1")
    fast, general = _assert_fast_agrees(data, skeleton)
    if not edits and n > 1:
        assert fast is not None
    # And the public function: the fast result, or exactly the general path's error.
    try:
        got = parse_amc(data, skeleton, path="clip.amc")
    except ParseError as e:
        assert str(e) == general
    else:
        assert np.array_equal(got.values, general[0])


# -- numbers.parse_fields against parse_floats ------------------------------------------------

_PLAIN = st.floats(allow_nan=False, allow_infinity=False, width=64).map(repr)
_ANY_TOKEN = st.one_of(
    _PLAIN, st.sampled_from(_ODD_TOKENS[:19]), st.text("0123456789.eE+-x", min_size=1, max_size=6)
)


@settings(max_examples=300, deadline=None)
@given(
    tokens=st.lists(_ANY_TOKEN, min_size=1, max_size=20),
    seps=st.lists(st.sampled_from([" ", "\t", "\n", "\r"]), min_size=20, max_size=20),
)
def test_parse_fields_is_parse_floats_or_gives_up(tokens, seps):
    text = "".join(s + t for s, t in zip(seps, tokens, strict=False)).encode()
    buf = np.frombuffer(text + b"\n\0", np.uint8).copy()
    positions = np.flatnonzero(buf[:-1] <= 32)  # one before each token, one after the last
    expected = parse_floats(buf.copy(), positions[1:])
    got = parse_fields(buf, positions, np.ones(len(tokens), bool))
    if got is not None:
        assert expected is not None
        assert np.array_equal(got.view(np.uint64), expected.view(np.uint64))  # -0.0 too
    if all(re.fullmatch(r"-?[0-9]+(\.[0-9]*)?(e[-+]?[0-9]+)?", t) for t in tokens):
        assert got is not None  # repr() of a float never needs the fallback


def test_parse_fields_skips_fields_not_flagged():
    text = b"\n1 root -2.5\r\n"
    buf = np.frombuffer(text + b"\0", np.uint8).copy()
    seps = np.flatnonzero(buf[:-1] <= 32)  # fields "1", "root", "-2.5", ""
    got = parse_fields(buf, seps, np.array([True, False, True, False]))
    assert got[[0, 2]].tolist() == [1.0, -2.5]
