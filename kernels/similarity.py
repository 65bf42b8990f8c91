"""Motion-string similarity by suffix arrays (Section III-C, Eq. 2-4 and Table II of the paper).

Two motion strings ``S1`` (length ``f``) and ``S2`` (length ``g``) are compared through the
suffix array of ``Sc = S1 # S2 $``, where ``$`` is the largest symbol and ``#`` the second
largest.  An entry of the LCP array is *counted* when the two adjacent suffixes start on
different sides of ``#`` (Eq. 3) and are preceded by different symbols (Eq. 2, the BWT
condition).  ``l`` is the largest counted entry, ``t`` the sum of the counted entries, and

    MLM = (l/f*100)(l/g*100),   TEM = t,   SRP = (t/f*100)(t/g*100)        (Eq. 4)

Conventions (Table II): ``suftab`` lists the suffixes of ``S$`` including the suffix ``$``
itself, which sorts last; ``lcptab[i]`` is the LCP of the suffixes at ranks ``i - 1`` and ``i``
(the backward form; ``lcptab[0] = 0``); ``bwttab[i] = S[suftab[i] - 1]`` and the suffix
starting at 0, which has no preceding symbol ('-' in the table), gets ``-1``.  In ``S1 # S2 $``
the suffix starting after ``#`` has ``#`` as its BWT symbol; both start symbols are unique,
so Eq. 2 always holds for them.  Because ``#`` and ``$`` occur once, no common prefix of two
different suffixes can contain them: an LCP never runs across ``#``.

Properties (each checked in ``tests/test_similarity.py``):

* ``l`` is the length of the longest common substring of ``S1`` and ``S2``: the suffixes
  starting with that substring hold an adjacent cross pair, and equal preceding symbols
  would extend the substring.  So ``l <= min(f, g)``, ``l = f`` when ``S1 == S2``, ``l = 0``
  for disjoint alphabets, and ``0 <= MLM <= 10**4``.
* ``t`` is not bounded by ``min(f, g)``: a suffix can be counted against both of its
  neighbours (``S1 = S2 = [1, 2, 1]`` gives ``l = 3``, ``t = 4``, ``SRP = 17778``).  At most
  ``2 min(f, g)`` entries are counted (the sorted suffixes change side at most that often),
  so ``l <= t <= 2 min(f, g) l`` and ``MLM <= SRP <= 4 min(f, g)**2 MLM``; there is no
  constant upper bound on SRP (a search over binary strings of length 32 finds
  ``t = 3.7 min(f, g)``).
* ``l`` is symmetric in the two strings; ``t`` is symmetric whenever their last symbols
  differ.  When they end alike, ``#`` < ``$`` sorts the ``S1`` copy of a common tail first and
  swapping the strings changes which suffixes are adjacent (``[0, 0, 0, 0]`` against
  ``[0, 0]`` gives ``t = 3``, the other way ``t = 4``).  Pass the test string as ``S1``, as
  the paper does.
* An empty string matches nothing: ``l = t = 0`` and MLM = SRP = 0 (not NaN).

The batched functions build one generalized suffix array over all strings, each followed by
its own separator (larger than every symbol).  Restricted to the suffixes of one query and
one target, its order is the order of the pair's own array of ``S1 # S2 $`` except inside a
tie group (suffixes equal up to their separators, i.e. common tails), which sorts by
separator where the pair puts ``S1``'s copy first; the query's member is moved to the front
of each such group, which changes no LCP value.  The LCP of two suffixes is the minimum of
the LCP array between their ranks and the preceding symbols are the same (string starts are
preceded by unique separators), so every pair is read off the one array without sorting
again.

pydivsufsort's libdivsufsort is built with OpenMP.  On a machine whose cores are busy its
threads spin-wait and one sort of a short string takes 5-30 ms instead of 0.25 ms; a
process that sorts many short strings should set ``OMP_NUM_THREADS=1`` before pydivsufsort
is imported (at the program's edge; this module reads no environment).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from pydivsufsort import divsufsort, kasai

from .intarrays import as_int64_1d
from .similarity_loops import query_rows

__all__ = [
    "Similarity",
    "SimilarityBatch",
    "similarity",
    "similarity_lines",
    "similarity_many",
    "similarity_matrix",
    "suffix_tables",
]


class Similarity(NamedTuple):
    """Similarity of one pair of motion strings (Eq. 4).

    Attributes
    ----------
    l : int
        Largest counted LCP entry: the length of the longest common substring.
    t : int
        Sum of the counted LCP entries.
    mlm : float
        ``(l/f*100)(l/g*100)``, in ``[0, 10**4]``.
    tem : int
        Equal to ``t`` (the paper's name for it).
    srp : float
        ``(t/f*100)(t/g*100)``, ``>= 0``; may exceed ``10**4``.
    """

    l: int  # noqa: E741 - the paper's name
    t: int
    mlm: float
    tem: int
    srp: float


class SimilarityBatch(NamedTuple):
    """Similarities of many pairs; every array has the same shape.

    Attributes
    ----------
    l : ndarray of int64
        Longest counted match per pair.
    t : ndarray of int64
        Sum of counted entries per pair (the paper's TEM).
    mlm : ndarray of float64
        MLM per pair.
    srp : ndarray of float64
        SRP per pair.
    """

    l: np.ndarray  # noqa: E741 - the paper's name
    t: np.ndarray
    mlm: np.ndarray
    srp: np.ndarray

    @property
    def tem(self) -> np.ndarray:
        """TEM, which is ``t``."""
        return self.t


# ---------------------------------------------------------------------------------------------
# Input checking and the dense alphabet


def _as_string(seq, name: str) -> np.ndarray:
    """Return ``seq`` as a 1-D int64 array, or raise naming ``name``."""
    return as_int64_1d(seq, name, items="integer symbols", unit="symbols")


def _dense_ranks(symbols: np.ndarray) -> tuple[np.ndarray, int]:
    """Map int64 symbols to ``0..K-1`` preserving order; return the ranks and ``K``.

    pydivsufsort sorts an integer array as a big-endian byte string whose width follows the
    range of the values, so a dense alphabet keeps the width at 1 or 2 bytes (each byte of
    width makes the sort slower) and leaves room above for the separators.
    """
    if symbols.size == 0:
        return np.zeros(0, dtype=np.int32), 0
    lo, hi = int(symbols.min()), int(symbols.max())
    if hi - lo < 4 * symbols.size + 65536:
        # Codeword indices are small: a presence table avoids np.unique's sort.
        present = np.zeros(hi - lo + 1, dtype=bool)
        present[symbols - lo] = True
        rank = np.cumsum(present, dtype=np.int32) - 1
        return rank[symbols - lo], int(rank[-1]) + 1
    uniq, inv = np.unique(symbols, return_inverse=True)
    return inv.astype(np.int32, copy=False), int(uniq.size)


def _sort_suffixes(text: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Suffix array and backward LCP array of a non-negative int32 text.

    Returns
    -------
    sa : ndarray of intp, shape (n,)
    lcp : ndarray of int32, shape (n,)
        ``lcp[i] = LCP(sa[i-1], sa[i])``, ``lcp[0] = 0``.  pydivsufsort's ``kasai`` gives the
        forward form ``LCP(sa[i], sa[i+1])``; Table II uses the backward one.
    """
    sa = divsufsort(text)
    forward = kasai(text, sa)
    lcp = np.empty(text.size, dtype=np.int32)
    lcp[0] = 0
    lcp[1:] = forward[:-1]
    return sa.astype(np.intp, copy=False), lcp


# ---------------------------------------------------------------------------------------------
# One string, one pair


def suffix_tables(seq) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Suffix array, LCP and BWT tables of ``S$`` in the convention of Table II.

    Parameters
    ----------
    seq : array_like of int, shape (n,)
        The string ``S``; any integer symbols (they are compared by value).  ``$`` is
        appended as a symbol larger than all of them.

    Returns
    -------
    suftab : ndarray of int64, shape (n + 1,)
        Start positions of the suffixes of ``S$`` in ascending order; the suffix ``$``
        (position ``n``) is last.
    lcptab : ndarray of int64, shape (n + 1,)
        ``lcptab[i]`` = length of the longest common prefix of the suffixes at ranks
        ``i - 1`` and ``i``; ``lcptab[0] = 0``.
    bwttab : ndarray of int64, shape (n + 1,)
        ``S[suftab[i] - 1]``, the original symbol; ``-1`` for the suffix starting at 0
        (the table's '-'; if ``S`` itself holds -1, tell them apart by ``suftab == 0``).
        The suffix ``$`` has ``S[n - 1]``.

    Examples
    --------
    >>> suftab, lcptab, bwttab = suffix_tables([25, 18, 87, 160, 98, 25, 18])
    >>> suftab.tolist()
    [1, 6, 0, 5, 2, 4, 3, 7]
    >>> lcptab.tolist()
    [0, 1, 0, 2, 0, 0, 0, 0]
    >>> bwttab.tolist()
    [25, 25, -1, 98, 18, 160, 87, 18]
    """
    s = _as_string(seq, "seq")
    ranks, k = _dense_ranks(s)
    text = np.append(ranks, np.int32(k))  # '$' = k, above every rank
    sa, lcp = _sort_suffixes(text)
    bwt = np.where(sa > 0, np.append(s, -1)[sa - 1], -1)
    return sa.astype(np.int64), lcp.astype(np.int64), bwt.astype(np.int64)


def _eq4(l, t, f, g):  # noqa: E741 - the paper's name
    """Eq. 4 for scalars or arrays; 0 where a string is empty."""
    denom = np.asarray(f, dtype=np.float64) * np.asarray(g, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        mlm = np.where(denom > 0, 1e4 * np.square(l, dtype=np.float64) / denom, 0.0)
        srp = np.where(denom > 0, 1e4 * np.square(t, dtype=np.float64) / denom, 0.0)
    return mlm, srp


def similarity(s1, s2) -> Similarity:
    """Similarity of two motion strings, straight from the suffix array of ``S1 # S2 $``.

    This is the reference: one suffix sort per call, 0.3-0.5 ms on 50-600 symbols, most of
    it the fixed cost of a ``divsufsort`` call.  Use :func:`similarity_matrix` for many pairs.

    Parameters
    ----------
    s1 : array_like of int, shape (f,)
        First string (the paper's test string).  Symbols are any integers.
    s2 : array_like of int, shape (g,)
        Second string (the training string).

    Returns
    -------
    Similarity
        ``l``, ``t``, ``mlm``, ``tem`` (= ``t``) and ``srp``.  All 0 when ``f`` or ``g``
        is 0.

    Examples
    --------
    >>> similarity([1, 2, 3], [2, 3, 9])
    Similarity(l=2, t=2, mlm=4444.444444444444, tem=2, srp=4444.444444444444)
    """
    a = _as_string(s1, "s1")
    b = _as_string(s2, "s2")
    f, g = a.size, b.size
    if f == 0 or g == 0:
        return Similarity(0, 0, 0.0, 0, 0.0)
    ranks, k = _dense_ranks(np.concatenate([a, b]))
    # Sc = S1 # S2 $ with '#' = k and '$' = k + 1.
    text = np.concatenate([ranks[:f], [k], ranks[f:], [k + 1]]).astype(np.int32)
    sa, lcp = _sort_suffixes(text)
    # text[-1] is '$', which precedes no suffix, so it stands in for the '-' of position 0.
    bwt = text[sa - 1]
    prev, cur = sa[:-1], sa[1:]
    counted = ((prev < f) != (cur < f)) & (prev != f) & (cur != f) & (bwt[:-1] != bwt[1:])
    values = lcp[1:][counted]
    l = int(values.max(initial=0))  # noqa: E741
    t = int(values.sum())
    mlm, srp = _eq4(l, t, f, g)
    return Similarity(l, t, float(mlm), t, float(srp))


# ---------------------------------------------------------------------------------------------
# Many pairs: one generalized suffix array


@dataclass(frozen=True)
class _Index:
    """Generalized suffix array of ``m`` strings, string ``i`` followed by separator ``k + i``.

    ``N`` is the total length plus ``m``; per-rank arrays have shape (N,).
    """

    lengths: np.ndarray  # (m,) int64, string lengths
    starts: np.ndarray  # (m,) int64, text position of each string
    text: np.ndarray  # (N,) int32, dense symbols 0..k-1 and the separators
    isa: np.ndarray  # (N,) int32, rank of the suffix starting at each text position
    bucket: np.ndarray  # (k + 1,) int64, first rank of the suffixes starting with each symbol
    owner: np.ndarray  # (N,) intp, string of the suffix at each rank
    lcp: np.ndarray  # (N,) int32, LCP with the suffix one rank up (lcp[0] = 0)
    lcpf: np.ndarray  # (N,) int32, LCP with the suffix one rank down (lcpf[-1] = 0)
    bwt: np.ndarray  # (N,) int32, symbol before the suffix at each rank
    prev: np.ndarray  # (N,) int32, rank of the same string's next smaller suffix, or -1
    next: np.ndarray  # (N,) int32, rank of the same string's next larger suffix, or N
    tie: np.ndarray  # (N,) int32, first rank of the suffixes equal to this one up to the end


def _build_index(strings: list[np.ndarray]) -> _Index:
    """Sort the suffixes of all ``strings`` (each a 1-D int64 array) at once."""
    m = len(strings)
    lengths = np.array([s.size for s in strings], dtype=np.int64)
    total = int(lengths.sum())
    ranks, k = _dense_ranks(np.concatenate(strings))
    if k + m >= np.iinfo(np.int32).max or total + m >= np.iinfo(np.int32).max:
        raise ValueError(
            f"'strings' too large: symbols + strings and total length must stay below 2**31 "
            f"(got {k + m} and {total + m})"
        )
    ends = np.cumsum(lengths + 1)
    starts = ends - lengths - 1
    n = total + m
    text = np.empty(n, dtype=np.int32)
    is_sep = np.zeros(n, dtype=bool)
    is_sep[ends - 1] = True
    # Unique separators keep every common prefix inside one string, as '#' and '$' do.
    text[is_sep] = k + np.arange(m, dtype=np.int32)
    text[~is_sep] = ranks
    sa, lcp = _sort_suffixes(text)
    isa = np.empty(n, dtype=np.int32)
    isa[sa] = np.arange(n, dtype=np.int32)
    string_of = np.repeat(np.arange(m, dtype=np.intp), lengths + 1)
    owner = string_of[sa]
    lcpf = np.append(lcp[1:], np.int32(0))
    # sa == 0 reads text[-1], the last separator, which precedes no other suffix: it is as
    # unique as the paper's '-'.  Other string starts read their predecessor's separator.
    bwt = text[sa - 1]
    # A target suffix sits next to a query suffix in the pair's own array only if none of
    # the target's other suffixes lies between them: keep each string's neighbouring ranks.
    # A stable sort of 16-bit keys is a radix sort, several times faster than on intp.
    keys = owner.astype(np.uint16) if m <= 1 << 16 else owner
    order = np.argsort(keys, kind="stable").astype(np.int32)
    # Sorted by owner, string i holds lengths[i] + 1 consecutive entries ending at ends[i].
    same = np.ones(n - 1, dtype=bool)
    same[ends[:-1] - 1] = False
    prev = np.full(n, -1, dtype=np.int32)
    prev[order[1:][same]] = order[:-1][same]
    nxt = np.full(n, n, dtype=np.int32)
    nxt[order[:-1][same]] = order[1:][same]
    # Suffixes equal up to their separators (common tails) sort by separator here, while in
    # a pair's own array S1's copy comes first ('#' < '$'): mark these tie groups.
    rest = (ends[owner] - 1 - sa).astype(np.int32)  # symbols left before the separator
    tied = np.zeros(n, dtype=bool)
    tied[1:] = (lcp[1:] == rest[1:]) & (rest[1:] == rest[:-1]) & (rest[1:] > 0)
    tie = np.maximum.accumulate(np.where(tied, 0, np.arange(n, dtype=np.int32)))
    bucket = np.zeros(k + 1, dtype=np.int64)
    np.cumsum(np.bincount(ranks, minlength=k), out=bucket[1:])
    return _Index(
        lengths=lengths,
        starts=starts,
        text=text,
        isa=isa,
        bucket=bucket,
        owner=owner,
        lcp=lcp,
        lcpf=lcpf,
        bwt=bwt,
        prev=prev,
        next=nxt,
        tie=tie,
    )


def _query_rows(ix: _Index, queries) -> tuple[np.ndarray, np.ndarray]:
    """Largest and summed counted LCP of each string ``queries[i]`` (as ``S1``) against every
    string of ``ix``: ``l, t``, int64 arrays of shape (len(queries), m), entry ``[i,
    queries[i]]`` the query against an identical copy of itself
    (:func:`mocapdb.kernels.similarity_loops.query_rows`)."""
    queries = np.asarray(queries, dtype=np.int64)
    shape = (queries.size, ix.lengths.size)
    l, t = np.zeros(shape, dtype=np.int64), np.zeros(shape, dtype=np.int64)  # noqa: E741
    query_rows(
        ix.text,
        ix.isa,
        ix.bucket,
        ix.owner,
        ix.lcp,
        ix.lcpf,
        ix.bwt,
        ix.prev,
        ix.next,
        ix.tie,
        ix.starts,
        ix.lengths,
        queries,
        l,
        t,
    )
    return l, t


def _as_strings(strings, name: str) -> list[np.ndarray]:
    if isinstance(strings, np.ndarray) and strings.ndim == 2:
        strings = list(strings)
    if isinstance(strings, (str, bytes)) or not isinstance(strings, Sequence | np.ndarray):
        raise ValueError(
            f"'{name}' must be a sequence of 1-D integer arrays (got {type(strings).__name__})"
        )
    return [_as_string(s, f"{name}[{i}]") for i, s in enumerate(strings)]


def similarity_matrix(queries, strings=None) -> SimilarityBatch:
    """Similarity of every query (as ``S1``) against every string (as ``S2``).

    One generalized suffix array is built over all the strings (a ``divsufsort`` call on
    their total length, ~0.15 us a symbol), then each query costs two compiled passes over
    the suffixes that start with one of its symbols (:mod:`.similarity_loops`).  The result
    equals :func:`similarity` pair by pair.  On motion-like strings (50-600 symbols,
    8-8192 codewords) it takes 0.4-3 us a pair; see ``bench/similarity_kernel.py``.  Memory
    is about 50 bytes a symbol.

    Parameters
    ----------
    queries : sequence of array_like of int, length n_queries
        Test strings, each of shape (f_i,).
    strings : sequence of array_like of int, length n_strings, optional
        Training strings, each of shape (g_j,).  Omitted, or the very object passed as
        ``queries``: all pairs of one collection, indexed once (the diagonal compares each
        string with a copy of itself).

    Returns
    -------
    SimilarityBatch
        Arrays of shape (n_queries, n_strings).

    Examples
    --------
    >>> res = similarity_matrix([[1, 2, 3]], [[2, 3, 9], [7, 8]])
    >>> res.l.tolist(), res.t.tolist()
    ([[2, 0]], [[2, 0]])
    >>> similarity_matrix([[1, 2, 1], [2, 1]]).t.tolist()
    [[4, 2], [3, 2]]
    """
    qs = _as_strings(queries, "queries")
    same = strings is None or strings is queries
    ts = qs if same else _as_strings(strings, "strings")
    shape = (len(qs), len(ts))
    l = np.zeros(shape, dtype=np.int64)  # noqa: E741
    t = np.zeros(shape, dtype=np.int64)
    if shape[0] and shape[1]:
        ix = _build_index(qs if same else qs + ts)
        first = 0 if same else len(qs)
        rows_l, rows_t = _query_rows(ix, np.arange(len(qs)))
        l[:], t[:] = rows_l[:, first:], rows_t[:, first:]
    f = np.array([s.size for s in qs], dtype=np.int64)[:, None]
    g = np.array([s.size for s in ts], dtype=np.int64)[None, :]
    mlm, srp = _eq4(l, t, f, g)
    return SimilarityBatch(l, t, mlm, srp)


def similarity_many(query, strings) -> SimilarityBatch:
    """Similarity of one query (as ``S1``) against many strings (as ``S2``).

    Parameters
    ----------
    query : array_like of int, shape (f,)
    strings : sequence of array_like of int, length n_strings

    Returns
    -------
    SimilarityBatch
        Arrays of shape (n_strings,).  One suffix sort over all strings per call: to compare
        many queries with the same strings, :func:`similarity_matrix` shares that sort.
    """
    res = similarity_matrix([_as_string(query, "query")], strings)
    return SimilarityBatch(*(a[0] for a in res))


def _check_lines(lines, m: int, name: str) -> np.ndarray:
    idx = np.asarray(lines)
    if idx.size == 0:
        return np.zeros(0, dtype=np.intp)
    if idx.ndim != 1 or idx.dtype == bool or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"'{name}' must be 1-D integer indices (got dtype {idx.dtype})")
    if idx.min() < 0 or idx.max() >= m or np.unique(idx).size != idx.size:
        raise ValueError(
            f"'{name}' must be distinct indices in [0, {m}) (got {idx.min()} to {idx.max()})"
        )
    return idx.astype(np.intp)


# Strings indexed together when pairs that end alike are compared the other way round: a
# query's pass sweeps its bin, so bins stay small, but large enough that one suffix sort
# serves many pairs (a sort has a fixed cost of about a millisecond).
_BIN_SYMBOLS = 16384


def _pairs_t(strings: list[np.ndarray], queries: np.ndarray, targets: np.ndarray):
    """``t`` of each pair ``(strings[queries[p]]`` as ``S1``, ``strings[targets[p]]``), shape (p,).

    Pairs are sorted by query and packed into bins of about ``_BIN_SYMBOLS`` symbols (the
    bin's distinct queries and targets); each bin is one generalized suffix array, and each
    of its queries one pass over it.
    """
    out = np.zeros(queries.size, dtype=np.int64)
    if not queries.size:
        return out
    order = np.argsort(queries, kind="stable")
    q, t = queries[order], targets[order]
    new_q = np.r_[True, q[1:] != q[:-1]]
    # A bin closes before the query whose pairs would take it past the budget.
    size = np.array([s.size for s in strings], dtype=np.int64)
    cost = np.where(new_q, size[q], 0) + size[t]
    total, current = 0, 0
    starts = np.flatnonzero(new_q)
    ends = np.r_[starts[1:], q.size]
    bin_of = np.zeros(q.size, dtype=np.int64)
    for lo, hi in zip(starts.tolist(), ends.tolist(), strict=True):
        c = int(cost[lo:hi].sum())
        if total and total + c > _BIN_SYMBOLS:
            current, total = current + 1, 0
        total += c
        bin_of[lo:hi] = current
    for b in range(current + 1):
        sel = np.flatnonzero(bin_of == b)
        bq, inv_q = np.unique(q[sel], return_inverse=True)
        bt, inv_t = np.unique(t[sel], return_inverse=True)
        ix = _build_index([strings[i] for i in bq] + [strings[j] for j in bt])
        rows = _query_rows(ix, np.arange(bq.size))[1]
        out[order[sel]] = rows[inv_q, bq.size + inv_t]
    return out


def _ending_alike(strings, last, contents, part, rows_of, outside, ct) -> None:
    """Fill ``ct`` (shape (a, c)) with ``t`` of the pairs ``(rows_of[i], part[j])`` that end
    with the same symbol, where the transposed value may differ (module docstring).

    Identical strings need nothing (swapping equal strings changes no suffix), and a query
    that is a copy of another is compared once: a corpus that grows by copies is full of
    both.
    """
    qs, ts = [], []
    for sym in np.unique(last[part][last[part] >= 0]):
        targets = np.flatnonzero(last[part] == sym)
        queries = np.flatnonzero(outside & (last[rows_of] == sym))
        if queries.size:
            qs.append(np.repeat(queries, targets.size))
            ts.append(np.tile(targets, queries.size))
    if not qs:
        return
    qi, tj = np.concatenate(qs), np.concatenate(ts)
    differ = contents[rows_of[qi]] != contents[part[tj]]
    qi, tj = qi[differ], tj[differ]
    # One computation per (query content, target): ``contents`` holds the first string
    # with the same symbols.
    rep = contents[rows_of[qi]]
    key = rep.astype(np.int64) * part.size + tj
    uniq, inv = np.unique(key, return_inverse=True)
    ct[qi, tj] = _pairs_t(strings, uniq // part.size, part[uniq % part.size])[inv]


def _contents(strings: list[np.ndarray]) -> np.ndarray:
    """For each string, the index of the first string with the same symbols, shape (m,)."""
    first: dict[bytes, int] = {}
    return np.array([first.setdefault(s.tobytes(), i) for i, s in enumerate(strings)], np.intp)


def similarity_lines(strings, lines, *, against=None, chunk: int = 256):
    """Rows and columns ``lines`` of ``similarity_matrix(strings)``, a chunk at a time.

    What a changed corpus needs: the similarities of new strings to all (rows) and of the
    others to the new ones (columns), without the pairs of old strings, which have not
    changed.  One generalized suffix array over all strings serves every chunk.  Columns are
    the rows transposed, except ``t`` of pairs whose strings end with the same symbol (the
    only pairs where ``t`` depends on the order, see the module docstring): those are
    computed with the other string as ``S1``, on small indexes of the strings ending alike.

    Parameters
    ----------
    strings : sequence of array_like of int, length m
    lines : array_like of int, shape (n,)
        Distinct indices into ``strings``.
    against : array_like of int, shape (a,), optional
        The strings whose entries of the columns are wanted (default: all ``m``).
    chunk : int, default 256
        Lines per yielded chunk (memory is about 64 bytes times ``chunk * m``).

    Yields
    ------
    part : ndarray of intp, shape (c,)
        The lines of this chunk (a slice of ``lines``, in order).
    rows : SimilarityBatch, arrays of shape (c, m)
        ``similarity_matrix(strings)[part, :]``.
    cols : SimilarityBatch, arrays of shape (a, c)
        ``similarity_matrix(strings)[against][:, part]``.

    Examples
    --------
    >>> s = [[1, 2, 1], [2, 1], [3, 4]]
    >>> [(part.tolist(), rows.t.tolist(), cols.t.tolist())
    ...  for part, rows, cols in similarity_lines(s, [1])]
    [([1], [[3, 2, 0]], [[4], [2], [0]])]
    """
    ss = _as_strings(strings, "strings")
    m = len(ss)
    idx = _check_lines(lines, m, "lines")
    rows_of = np.arange(m) if against is None else _check_lines(against, m, "against")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"'chunk' must be an integer >= 1 (got {chunk!r})")
    if idx.size == 0:
        return
    ix = _build_index(ss)
    sizes = ix.lengths
    # The last symbol of each string, -1 for an empty one (which matches nothing anyway).
    last = np.where(sizes > 0, ix.text[np.maximum(ix.starts + sizes - 1, 0)], -1)
    contents = _contents(ss)
    for lo in range(0, idx.size, chunk):
        part = idx[lo : lo + chunk]
        rl, rt = _query_rows(ix, part)
        cl, ct = rl.T[rows_of], rt.T[rows_of]
        in_part = np.full(m, -1, dtype=np.intp)
        in_part[part] = np.arange(part.size)
        # Pairs inside the chunk are known both ways already.
        inside = np.flatnonzero(in_part[rows_of] >= 0)
        ct[inside] = rt[in_part[rows_of[inside]]][:, part]
        outside = in_part[rows_of] < 0
        _ending_alike(ss, last, contents, part, rows_of, outside, ct)
        f = sizes[part][:, None]
        mlm, srp = _eq4(rl, rt, f, sizes[None, :])
        rows = SimilarityBatch(rl, rt, mlm, srp)
        mlm, srp = _eq4(cl, ct, sizes[rows_of][:, None], f.T)
        yield part, rows, SimilarityBatch(cl, ct, mlm, srp)
