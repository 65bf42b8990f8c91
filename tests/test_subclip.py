"""Tests of sub-clip retrieval over one generalized suffix array (``udfs/subclip.py``)."""

from __future__ import annotations

import os
from unittest import mock

# libdivsufsort's OpenMP threads spin-wait on a busy machine; effective only if this module
# is the first to load pydivsufsort (conftest.py sets it too).
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from mocapdb.kernels import subclip  # noqa: E402
from mocapdb.kernels.subclip import ARRAY_NAMES, Match, SubclipIndex, query_from_frames  # noqa: E402

# ---------------------------------------------------------------------------------------------
# Factories and the brute-force reference


def runs_of(symbols, rng, *, first_frame=1, max_run=6):
    """A motion string triple with random run lengths, frames counted from ``first_frame``."""
    symbols = np.asarray(symbols, dtype=np.int64)
    lengths = rng.integers(1, max_run + 1, size=symbols.size)
    starts = first_frame + np.cumsum(lengths) - lengths
    return symbols, starts, lengths


def random_string(n, alphabet, rng, *, offset=0):
    """``n`` symbols from ``offset + [0, alphabet)`` without two equal neighbours."""
    s = offset + rng.integers(0, alphabet, size=n)
    for i in range(1, n):
        while s[i] == s[i - 1]:
            s[i] = offset + rng.integers(0, alphabet)
    return s


def last_frame_of(triple, run):
    _, starts, lengths = triple
    return int(starts[run] + lengths[run] - 1)


def brute_force(strings, query, min_length, exclude_clip=None):
    """Every maximal common substring by direct comparison, deduplicated like the index."""
    query = [int(x) for x in query]
    out = []
    for order, (clip_id, (symbols, starts, lengths)) in enumerate(strings.items()):
        if clip_id == exclude_clip:
            continue
        s = [int(x) for x in symbols]
        found = {}  # (p, length) -> first query position
        for i in range(len(query)):
            for p in range(len(s)):
                if i > 0 and p > 0 and query[i - 1] == s[p - 1]:
                    continue  # not left-maximal
                n = 0
                while i + n < len(query) and p + n < len(s) and query[i + n] == s[p + n]:
                    n += 1
                if n >= min_length and (p, n) not in found:
                    found[(p, n)] = i
        for (p, n), i in found.items():
            contained = any((p2, n2) != (p, n) and p2 <= p and p2 + n2 >= p + n for p2, n2 in found)
            if not contained:
                last = int(starts[p + n - 1] + lengths[p + n - 1] - 1)
                out.append((order, Match(clip_id, int(starts[p]), last, n, i)))
    out.sort(key=lambda x: (-x[1].length, x[0], x[1].first_frame))
    return [m for _, m in out]


@pytest.fixture(scope="module")
def copied():
    """Clip 'B' holds runs 120..300 of clip 'A' at runs 200..380; alphabet 8192."""
    rng = np.random.default_rng(7)
    a = random_string(400, 8192, rng)
    b = random_string(500, 8192, rng)
    b[200:381] = a[120:301]
    # Neighbours that differ keep the copy exactly maximal (and the strings run-collapsed).
    for i, ref in ((199, a[119]), (381, a[301])):
        while b[i] in (ref, b[i - 1], b[i + 1]):
            b[i] = rng.integers(0, 8192)
    strings = {
        "A": runs_of(a, rng),
        "B": runs_of(b, rng, first_frame=11),
        "C": runs_of(random_string(300, 8192, rng), rng),
    }
    return strings, SubclipIndex.build(strings)


# ---------------------------------------------------------------------------------------------
# Retrieval


def test_copied_range_is_the_longest_match_at_the_right_frames(copied):
    strings, index = copied
    a, b = strings["A"], strings["B"]
    query = query_from_frames(*a, int(a[1][120]), last_frame_of(a, 300))
    assert query.size == 181
    matches = index.search(query, exclude_clip="A")
    assert matches[0] == Match("B", int(b[1][200]), last_frame_of(b, 380), 181, 0)
    # Random symbols from 8192 codewords match by accident in short stretches only.
    assert all(m.length < 5 for m in matches[1:])
    # The clip itself is the best match when it is not excluded.
    own = index.search(query)[0]
    assert own == Match("A", int(a[1][120]), last_frame_of(a, 300), 181, 0)


def test_frame_range_inside_runs_maps_to_whole_runs(copied):
    strings, index = copied
    a, b = strings["A"], strings["B"]
    # One frame into run 150 up to one frame before the end of run 250 (runs >= 2 frames
    # would put both ends mid-run; with 1-frame runs the range still overlaps them).
    first, last = int(a[1][150]) + int(a[2][150] > 1), last_frame_of(a, 250) - int(a[2][250] > 1)
    query = query_from_frames(*a, first, last)
    assert query.tolist() == a[0][150:251].tolist()
    top = index.search(query, exclude_clip="A", limit=1)
    assert top == [Match("B", int(b[1][230]), last_frame_of(b, 330), 101, 0)]


def test_no_common_substring_returns_nothing(copied):
    _, index = copied
    rng = np.random.default_rng(1)
    assert index.search(random_string(200, 8192, rng, offset=10_000)) == []
    assert index.search([]) == []
    assert SubclipIndex.build({}).search([1, 2, 3]) == []


def test_min_length_is_respected_and_only_filters(copied):
    strings, index = copied
    a = strings["A"]
    query = np.concatenate([a[0][:60], random_string(40, 8192, np.random.default_rng(2))])
    loose = index.search(query, min_length=1)
    assert min(m.length for m in loose) == 1
    for min_length in (2, 3, 10, 60, 61):
        strict = index.search(query, min_length=min_length)
        assert all(m.length >= min_length for m in strict)
        assert strict == [m for m in loose if m.length >= min_length]


def test_exclude_clip_drops_exactly_that_clip(copied):
    strings, index = copied
    query = query_from_frames(*strings["A"], 1, 10_000)
    every = index.search(query, min_length=1)
    for clip_id in ("A", "B", "C"):
        assert index.search(query, min_length=1, exclude_clip=clip_id) == [
            m for m in every if m.clip_id != clip_id
        ]
    assert index.search(query, min_length=1, exclude_clip="not indexed") == every


@pytest.mark.parametrize("top_start", [subclip._TOP_START, 4])
def test_limit_keeps_the_longest(copied, monkeypatch, top_start):
    # A limit looks for long matches first, from _TOP_START symbols down.
    monkeypatch.setattr(subclip, "_TOP_START", top_start)
    strings, index = copied
    query = query_from_frames(*strings["B"], 1, 10_000)
    every = index.search(query, min_length=1)
    for limit in (0, 1, 2, 5, 50, len(every), len(every) + 1):
        assert index.search(query, min_length=1, limit=limit) == every[:limit]
    assert index.search(query, limit=1, exclude_clip="B") == every[1:2]
    lengths = [m.length for m in every]
    assert lengths == sorted(lengths, reverse=True)


def test_search_arrays_is_search_as_columns(copied):
    strings, index = copied
    query = query_from_frames(*strings["A"], 1, 10_000)
    found = index.search_arrays(query, min_length=1)
    assert found.clip_id.dtype == index.clip_ids.dtype
    assert len(found) == found.length.size > 3
    assert found.to_list() == index.search(query, min_length=1)
    assert found.head(3).to_list() == index.search(query, min_length=1, limit=3)


# ---------------------------------------------------------------------------------------------
# The index as data


def test_arrays_round_trip_through_parquet(copied, tmp_path):
    strings, index = copied
    arrays = index.to_arrays()
    assert tuple(arrays) == ARRAY_NAMES
    table = pa.table({name: [arr] for name, arr in arrays.items()})
    pq.write_table(table, tmp_path / "index.parquet")
    back = pq.read_table(tmp_path / "index.parquet")
    loaded = SubclipIndex.from_arrays(
        {name: back.column(name)[0].values.to_numpy(zero_copy_only=False) for name in ARRAY_NAMES}
    )
    for name, arr in loaded.to_arrays().items():
        assert arr.dtype == arrays[name].dtype, name
        np.testing.assert_array_equal(arr, arrays[name], err_msg=name)
    for clip_id in strings:
        query = query_from_frames(*strings[clip_id], 1, 10_000)
        assert loaded.search(query, min_length=2) == index.search(query, min_length=2)


def test_add_equals_a_full_rebuild(copied):
    strings, index = copied
    rng = np.random.default_rng(3)
    more = {
        "D": runs_of(np.concatenate([strings["C"][0][:50], random_string(30, 9000, rng)]), rng),
        "E": runs_of(np.zeros(0, dtype=np.int64), rng),  # an empty motion string
    }
    grown = index.add(more)
    rebuilt = SubclipIndex.build({**strings, **more})
    for name, arr in rebuilt.to_arrays().items():
        np.testing.assert_array_equal(grown.to_arrays()[name], arr, err_msg=name)
    query = query_from_frames(*more["D"], 1, 10_000)
    assert grown.search(query) == rebuilt.search(query)
    assert grown.search(query, exclude_clip="D")[0] == Match(
        "C", 1, last_frame_of(strings["C"], 49), 50, 0
    )
    assert SubclipIndex.build({}).add(more).search(query)[0].clip_id == "D"


def test_build_flat_equals_build(copied):
    strings, index = copied
    strings = {**strings, "E": runs_of(np.zeros(0, dtype=np.int64), np.random.default_rng(0))}
    flat = SubclipIndex.build_flat(
        list(strings),
        [len(v[0]) for v in strings.values()],
        *(np.concatenate([v[i] for v in strings.values()]) for i in range(3)),
    )
    for name, arr in SubclipIndex.build(strings).to_arrays().items():
        np.testing.assert_array_equal(flat.to_arrays()[name], arr, err_msg=name)
    empty = SubclipIndex.build_flat([], [], [], [], [])
    assert empty.n_clips == 0 and empty.search([1, 2, 3]) == []


@pytest.mark.parametrize(
    "args, match",
    [
        ((["a"], [2, 1], [1, 2], [1, 2], [1, 1]), r"'sizes' must hold one count >= 0 per clip"),
        ((["a"], [3], [1, 2], [1, 2], [1, 1]), "'sizes' must add up to the 2 symbols"),
        ((["a"], [2], [1, 2], [1, 2], [1, 0]), "run_lengths must be >= 1"),
        ((["a"], [2], [1, 2], [1], [1, 1]), "must have the same length"),
    ],
)
def test_bad_build_flat(args, match):
    with pytest.raises(ValueError, match=match):
        SubclipIndex.build_flat(*args)


def test_suffix_and_lcp_arrays_are_those_of_the_text():
    rng = np.random.default_rng(4)
    strings = {i: runs_of(rng.integers(0, 3, size=int(rng.integers(0, 12))), rng) for i in range(5)}
    index = SubclipIndex.build(strings)
    text = index.text.tolist()
    naive = sorted(range(len(text)), key=lambda i: text[i:])
    assert index.sa.tolist() == naive

    def lcp(a, b):
        n = 0
        while a + n < len(text) and b + n < len(text) and text[a + n] == text[b + n]:
            n += 1
        return n

    assert index.lcp.tolist() == [0] + [lcp(naive[r - 1], naive[r]) for r in range(1, len(text))]
    assert index.alphabet[index.text[index.clip == 2][:-1]].tolist() == strings[2][0].tolist()


# ---------------------------------------------------------------------------------------------
# Agreement with brute force


def test_symbols_beyond_16_bits():
    rng = np.random.default_rng(5)
    base = np.array([65536, 70000, 2**31 + 5, 2**32 - 1, 10**12], dtype=np.int64)
    strings = {c: runs_of(base[rng.integers(0, 5, size=40)], rng) for c in range(4)}
    query = base[rng.integers(0, 5, size=30)]
    index = SubclipIndex.build(strings)
    assert index.search(query, min_length=2) == brute_force(strings, query, 2)
    uint32 = {0: runs_of(np.array([2**32 - 1, 65536, 2**32 - 2], dtype=np.uint32), rng)}
    found = SubclipIndex.build(uint32).search(
        np.array([65536, 2**32 - 2], dtype=np.uint32), min_length=2
    )
    assert [(m.first_frame, m.length) for m in found] == [(int(uint32[0][1][1]), 2)]


@settings(max_examples=120, deadline=None)
@given(
    sizes=st.lists(st.integers(0, 25), min_size=1, max_size=5),
    query_size=st.integers(0, 25),
    alphabet=st.integers(1, 4),
    min_length=st.integers(1, 4),
    exclude=st.sampled_from([None, 0, 2]),
    limit=st.sampled_from([None, 1, 3]),
    seed=st.integers(0, 2**32 - 1),
)
def test_agrees_with_brute_force(sizes, query_size, alphabet, min_length, exclude, limit, seed):
    rng = np.random.default_rng(seed)
    strings = {c: runs_of(rng.integers(0, alphabet, size=n), rng) for c, n in enumerate(sizes)}
    query = rng.integers(0, alphabet + 1, size=query_size)  # may hold an unindexed symbol
    index = SubclipIndex.build(strings)
    expected = brute_force(strings, query, min_length, exclude)[:limit]
    # Long matches first from 8 symbols down, so that small strings take every step.
    with mock.patch.object(subclip, "_TOP_START", 8):
        found = index.search(query, min_length=min_length, exclude_clip=exclude, limit=limit)
    assert found == expected


# ---------------------------------------------------------------------------------------------
# Bad input


@pytest.mark.parametrize(
    ("strings", "match"),
    [
        ([(1, 2, 3)], "'strings' must be a mapping"),
        ({"a": ([1, 2], [1, 2])}, r"'strings\['a'\]' must be a \(symbols"),
        ({"a": ([1, 2], [1], [1, 1])}, "same length"),
        ({"a": ([1, 2], [1, 2], [1, 0])}, "run_lengths must be >= 1"),
        ({"a": ([1.5], [1], [1])}, "must hold integers"),
        ({"a": ([[1]], [1], [1])}, "must be a 1-D"),
        ({"a": ([1], [1], [1]), 2: ([1], [1], [1])}, "all integers or all strings"),
    ],
)
def test_bad_strings(strings, match):
    with pytest.raises(ValueError, match=match):
        SubclipIndex.build(strings)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"min_length": 0}, r"'min_length' must be an integer >= 1 \(got 0\)"),
        ({"min_length": 2.0}, "'min_length' must be an integer"),
        ({"limit": -1}, r"'limit' must be an integer >= 0 \(got -1\)"),
    ],
)
def test_bad_search_arguments(copied, kwargs, match):
    _, index = copied
    with pytest.raises(ValueError, match=match):
        index.search([1, 2, 3], **kwargs)
    with pytest.raises(ValueError, match="'query_symbols' must hold integers"):
        index.search([0.5])


def test_bad_add_and_from_arrays(copied):
    strings, index = copied
    with pytest.raises(ValueError, match="new clip ids only"):
        index.add({"A": strings["A"]})
    arrays = index.to_arrays()
    with pytest.raises(ValueError, match=r"missing \['lcp'\]"):
        SubclipIndex.from_arrays({k: v for k, v in arrays.items() if k != "lcp"})
    with pytest.raises(ValueError, match="must have the length of 'text'"):
        SubclipIndex.from_arrays({**arrays, "run": arrays["run"][:-1]})
    with pytest.raises(ValueError, match="must be a permutation"):
        SubclipIndex.from_arrays({**arrays, "sa": np.zeros_like(arrays["sa"])})
    with pytest.raises(ValueError, match="must not repeat an id"):
        SubclipIndex.from_arrays({**arrays, "clip_ids": np.array(["A", "B", "A"])})
    with pytest.raises(ValueError, match="one separator per clip"):
        SubclipIndex.from_arrays({**arrays, "clip_ids": arrays["clip_ids"][:2]})


def test_query_from_frames():
    triple = ([4, 8, 6], [1, 3, 7], [2, 4, 5])  # frames 1-2, 3-6, 7-11
    assert query_from_frames(*triple, 2, 3).tolist() == [4, 8]
    assert query_from_frames(*triple, 7, 7).tolist() == [6]
    assert query_from_frames(*triple, -5, 100).tolist() == [4, 8, 6]
    with pytest.raises(ValueError, match=r"'first_frame' must be <= 'last_frame' \(got 5 > 4\)"):
        query_from_frames(*triple, 5, 4)
    with pytest.raises(ValueError, match=r"overlap no run .*its frames: 1-11"):
        query_from_frames(*triple, 12, 20)
    with pytest.raises(ValueError, match="'last_frame' must be an integer"):
        query_from_frames(*triple, 1, 2.5)
