"""Tests of the suffix-array motion-string similarity (paper Section III-C)."""

from __future__ import annotations

import os

# libdivsufsort's OpenMP threads spin-wait on a busy machine, making each of the thousands
# of small sorts here 20-100 times slower.  Effective only if this module is the first to
# load pydivsufsort; a conftest.py or the CI environment is the better place for it.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from mocapdb.kernels.similarity import (  # noqa: E402
    Similarity,
    similarity,
    similarity_lines,
    similarity_many,
    similarity_matrix,
    suffix_tables,
)

# ---------------------------------------------------------------------------------------------
# Naive references: explicit sorted suffixes and explicit LCPs, nothing shared with the module.

END = float("inf")  # '$', above every symbol
SEP = float("1e300")  # '#', above every symbol, below '$'


def naive_tables(seq):
    s = [*seq, END]
    suftab = sorted(range(len(s)), key=lambda q: s[q:])
    lcptab = [0] + [naive_lcp(s, suftab[i - 1], suftab[i]) for i in range(1, len(s))]
    bwttab = [s[q - 1] if q > 0 else None for q in suftab]
    return suftab, lcptab, bwttab


def naive_lcp(s, a, b):
    k = 0
    while a + k < len(s) and b + k < len(s) and s[a + k] == s[b + k]:
        k += 1
    return k


def naive_lt(s1, s2):
    """``(l, t)`` straight from Eq. 2 and 3 on ``S1 # S2 $``."""
    f = len(s1)
    if f == 0 or len(s2) == 0:
        return 0, 0
    suftab, lcptab, bwttab = naive_tables([*s1, SEP, *s2])
    counted = [
        lcptab[i]
        for i in range(1, len(suftab))
        if (suftab[i - 1] < f < suftab[i] or suftab[i] < f < suftab[i - 1])
        and bwttab[i - 1] != bwttab[i]
    ]
    return max(counted, default=0), sum(counted)


def longest_common_substring(s1, s2):
    best = 0
    row = [0] * (len(s2) + 1)
    for x in s1:
        new = [0] * (len(s2) + 1)
        for j, y in enumerate(s2):
            if x == y:
                new[j + 1] = row[j] + 1
                best = max(best, new[j + 1])
        row = new
    return best


# Symbols from a tiny alphabet (many repeats) mixed with values at the byte and 16-bit
# boundaries, where a byte-level suffix sort would go wrong.
SYMBOLS = st.one_of(
    st.integers(0, 3),
    st.sampled_from([255, 256, 257, 511, 65535, 65536, 65537, 2**31 + 5, 2**40]),
)
STRINGS = st.lists(SYMBOLS, max_size=14)


# ---------------------------------------------------------------------------------------------
# Table II


def test_table_ii_exactly():
    suftab, lcptab, bwttab = suffix_tables([25, 18, 87, 160, 98, 25, 18])
    assert suftab.tolist() == [1, 6, 0, 5, 2, 4, 3, 7]
    assert lcptab.tolist() == [0, 1, 0, 2, 0, 0, 0, 0]
    assert bwttab.tolist() == [25, 25, -1, 98, 18, 160, 87, 18]  # -1 is the table's '-'


def test_table_ii_unique_repeat_is_25_18():
    # "only one unique repeated sub-sequence ... of length 2": Eq. 2 keeps lcptab[3] alone.
    _, lcptab, bwttab = suffix_tables([25, 18, 87, 160, 98, 25, 18])
    kept = [int(lcptab[i]) for i in range(1, 8) if bwttab[i - 1] != bwttab[i] and lcptab[i]]
    assert kept == [2]


@settings(max_examples=150, deadline=None)
@given(STRINGS)
def test_suffix_tables_match_naive(seq):
    suftab, lcptab, bwttab = suffix_tables(seq)
    ref_suf, ref_lcp, ref_bwt = naive_tables(seq)
    assert suftab.tolist() == ref_suf
    assert lcptab.tolist() == ref_lcp
    assert bwttab.tolist() == [-1 if b is None else b for b in ref_bwt]


def test_suffix_tables_of_empty_string_is_the_terminator():
    assert [a.tolist() for a in suffix_tables([])] == [[0], [0], [-1]]


# ---------------------------------------------------------------------------------------------
# One pair


def test_worked_pair():
    # Sc = 1 2 1 # 1 2 1 $: counted are (S0 of S1, S0 of S2) with 3 and (S2 of S2, S0 of S1)
    # with 1; t exceeds f, so SRP exceeds 10**4.
    res = similarity([1, 2, 1], [1, 2, 1])
    assert res == Similarity(3, 4, 1e4, 4, pytest.approx(1e4 * 16 / 9))


@settings(max_examples=250, deadline=None)
@given(STRINGS, STRINGS)
def test_similarity_matches_naive_reference(s1, s2):
    res = similarity(s1, s2)
    assert (res.l, res.t) == naive_lt(s1, s2)
    assert res.tem == res.t


@settings(max_examples=150, deadline=None)
@given(STRINGS, STRINGS)
def test_l_is_the_longest_common_substring(s1, s2):
    assert similarity(s1, s2).l == longest_common_substring(s1, s2)


@settings(max_examples=150, deadline=None)
@given(STRINGS, STRINGS)
def test_bounds(s1, s2):
    res = similarity(s1, s2)
    f, g = len(s1), len(s2)
    assert 0 <= res.l <= min(f, g)
    assert res.l <= res.t <= 2 * min(f, g) * res.l
    assert 0 <= res.mlm <= 1e4
    assert res.mlm <= res.srp <= 4 * min(f, g) ** 2 * res.mlm + 1e-9
    if f and g:
        assert res.mlm == pytest.approx(res.l / f * 100 * res.l / g * 100)
        assert res.srp == pytest.approx(res.t / f * 100 * res.t / g * 100)


@settings(max_examples=150, deadline=None)
@given(STRINGS, STRINGS)
def test_symmetry(s1, s2):
    ab, ba = similarity(s1, s2), similarity(s2, s1)
    assert ab.l == ba.l
    if not (s1 and s2 and s1[-1] == s2[-1]):
        assert (ab.t, ab.mlm, ab.srp) == (ba.t, pytest.approx(ba.mlm), pytest.approx(ba.srp))


def test_t_is_asymmetric_for_a_shared_tail():
    # '#' < '$' sorts S1's copy of the common tail first; documented, not a bug.
    assert similarity([0, 0, 0, 0], [0, 0]).t == 3
    assert similarity([0, 0], [0, 0, 0, 0]).t == 4


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 50), max_size=12), st.lists(st.integers(51, 99), max_size=12))
def test_disjoint_alphabets_give_zero(s1, s2):
    assert similarity(s1, s2) == Similarity(0, 0, 0.0, 0, 0.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(SYMBOLS, min_size=1, max_size=14))
def test_identical_strings_are_maximal(s):
    res = similarity(s, s)
    assert res.l == len(s)
    assert res.mlm == 1e4


@pytest.mark.parametrize(
    ("s1", "s2", "expected"),
    [
        ([], [], Similarity(0, 0, 0.0, 0, 0.0)),
        ([], [3, 4], Similarity(0, 0, 0.0, 0, 0.0)),
        ([3, 4], [], Similarity(0, 0, 0.0, 0, 0.0)),
        ([7], [7], Similarity(1, 1, 1e4, 1, 1e4)),
        ([7], [8], Similarity(0, 0, 0.0, 0, 0.0)),
        ([7], [8, 7], Similarity(1, 1, 5e3, 1, 5e3)),
    ],
)
def test_empty_and_single_symbol(s1, s2, expected):
    assert similarity(s1, s2) == expected


def test_large_symbols_are_not_truncated_to_bytes():
    # 256 and 512 agree in their low byte; 65536 and 131072 in their low 16 bits.
    assert similarity([256, 1], [512, 1]).l == 1
    assert similarity([65536, 5, 6], [131072, 5, 6]).l == 2
    assert similarity([2**40, 2**40 + 1], [2**40, 2**40 + 1]).l == 2


# ---------------------------------------------------------------------------------------------
# Batched == pairwise


def random_strings(rng, n, alphabet, max_len):
    out = []
    for _ in range(n):
        s = rng.integers(0, alphabet, int(rng.integers(0, max_len + 1)))
        if s.size > 4 and rng.random() < 0.5:
            s[-3:] = [1, 2, 3]  # shared tails exercise the '#' < '$' order
        out.append(s)
    return out


@pytest.mark.parametrize(("alphabet", "max_len"), [(3, 12), (40, 30), (70000, 20)])
def test_matrix_equals_pairwise(alphabet, max_len):
    rng = np.random.default_rng(alphabet)
    queries = random_strings(rng, 6, alphabet, max_len)
    strings = random_strings(rng, 9, alphabet, max_len) + queries[:2]
    res = similarity_matrix(queries, strings)
    assert res.l.shape == res.t.shape == res.mlm.shape == res.srp.shape == (6, 11)
    for i, q in enumerate(queries):
        for j, s in enumerate(strings):
            ref = similarity(q, s)
            got = (res.l[i, j], res.t[i, j], res.mlm[i, j], res.srp[i, j])
            assert got == (ref.l, ref.t, pytest.approx(ref.mlm), pytest.approx(ref.srp))
    assert res.tem is res.t


@pytest.mark.parametrize("alphabet", [2, 50])
def test_matrix_of_a_collection_with_itself(alphabet):
    # Indexed once: every ordered pair and the diagonal (a string against a copy of itself)
    # must still follow '#' < '$', so common tails are the test.
    rng = np.random.default_rng(alphabet)
    strings = random_strings(rng, 9, alphabet, 15)
    strings[3] = strings[2].copy()
    res = similarity_matrix(strings)
    assert res.t.shape == (9, 9)
    for i, a in enumerate(strings):
        for j, b in enumerate(strings):
            ref = similarity(a, b)
            assert (res.l[i, j], res.t[i, j]) == (ref.l, ref.t)
    np.testing.assert_array_equal(similarity_matrix(strings, strings).t, res.t)


@settings(max_examples=40, deadline=None)
@given(STRINGS, st.lists(STRINGS, min_size=1, max_size=5))
def test_many_equals_pairwise(query, strings):
    res = similarity_many(query, strings)
    assert res.l.tolist() == [similarity(query, s).l for s in strings]
    assert res.t.tolist() == [similarity(query, s).t for s in strings]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.lists(st.integers(0, 3), max_size=10), min_size=1, max_size=8))
def test_matrix_equals_pairwise_on_tiny_alphabets(strings):
    # Four symbols: common tails (tie groups the query's suffix moves to the front of),
    # copies, empty strings and buckets that hold most ranks, in one index.
    res = similarity_matrix(strings)
    for i, a in enumerate(strings):
        for j, b in enumerate(strings):
            ref = similarity(a, b)
            assert (res.l[i, j], res.t[i, j]) == (ref.l, ref.t)


def test_matrix_with_no_strings():
    assert similarity_matrix([[1, 2]], []).l.shape == (1, 0)
    assert similarity_matrix([], [[1, 2]]).srp.shape == (0, 1)


def test_matrix_on_motion_like_strings():
    # Long run-collapsed strings over a big alphabet with shared chunks, as in bench/.
    rng = np.random.default_rng(3)
    pool = rng.integers(0, 8192, 400)
    strings = []
    for _ in range(6):
        parts = [pool[o : o + 30] for o in rng.integers(0, 370, 8)]
        parts.insert(int(rng.integers(0, 9)), pool[:30])  # one chunk every string shares
        strings.append(np.concatenate([*parts, rng.integers(0, 8192, 40)]))
    res = similarity_matrix(strings[:3], strings[3:])
    for i in range(3):
        for j in range(3):
            ref = similarity(strings[i], strings[3 + j])
            assert (res.l[i, j], res.t[i, j]) == (ref.l, ref.t)
            assert ref.l >= 30  # the shared chunk is found


# ---------------------------------------------------------------------------------------------
# Bad input


@pytest.mark.parametrize(
    ("s1", "match"),
    [
        ([[1, 2], [3, 4]], r"'s1' must be a 1-D sequence .*ndim=2"),
        ([1.5, 2.0], r"'s1' must hold integer symbols \(got dtype float64\)"),
        ([True, False], r"'s1' must hold integer symbols \(got dtype bool\)"),
        (np.array([2**63], dtype=np.uint64), r"'s1' symbols must fit in int64"),
    ],
)
def test_bad_strings_are_rejected(s1, match):
    with pytest.raises(ValueError, match=match):
        similarity(s1, [1, 2])


@pytest.mark.parametrize(
    ("strings", "match"),
    [
        ("abc", r"'strings' must be a sequence of 1-D integer arrays \(got str\)"),
        (5, r"'strings' must be a sequence of 1-D integer arrays \(got int\)"),
        ([[1, 2], [0.5]], r"'strings\[1\]' must hold integer symbols"),
    ],
)
def test_bad_collections_are_rejected(strings, match):
    with pytest.raises(ValueError, match=match):
        similarity_matrix([[1, 2]], strings)


# -- rows and columns of the matrix for a changed corpus (incremental neighbour lists) ----

CORPORA = st.lists(st.lists(st.integers(0, 3), max_size=8), min_size=1, max_size=10)


@settings(max_examples=150, deadline=None)
@given(CORPORA, st.data())
def test_similarity_lines_equal_the_matrix(strings, data):
    # A 4-symbol alphabet makes strings that end alike (t asymmetric) and exact copies.
    m = len(strings)
    lines = data.draw(st.lists(st.integers(0, m - 1), min_size=1, unique=True))
    against = sorted(data.draw(st.lists(st.integers(0, m - 1), unique=True)))
    chunk = data.draw(st.integers(1, 3))
    full = similarity_matrix(strings)
    seen = []
    for part, rows, cols in similarity_lines(strings, lines, against=against, chunk=chunk):
        seen += part.tolist()
        for got, want in zip(rows, full, strict=True):
            np.testing.assert_array_equal(got, want[part])
        for got, want in zip(cols, full, strict=True):
            np.testing.assert_array_equal(got, want[against][:, part])
    assert seen == lines


def test_similarity_lines_on_shared_tails():
    # t of [0, 0, 0, 0] against [0, 0] is 3, the other way 4 (module docstring).
    ((part, rows, cols),) = similarity_lines([[0, 0, 0, 0], [0, 0]], [1])
    assert rows.t.tolist() == [[4, 3]] and cols.t.tolist() == [[3], [3]]


@pytest.mark.parametrize(
    "lines, kwargs, match",
    [
        ([2], {}, r"'lines' must be distinct indices in \[0, 2\)"),
        ([0, 0], {}, "'lines' must be distinct"),
        ([0.5], {}, "'lines' must be 1-D integer indices"),
        ([0], {"against": [-1]}, "'against' must be distinct"),
        ([0], {"chunk": 0}, "'chunk' must be an integer >= 1"),
    ],
)
def test_similarity_lines_rejects(lines, kwargs, match):
    with pytest.raises(ValueError, match=match):
        list(similarity_lines([[1, 2], [2, 3]], lines, **kwargs))
