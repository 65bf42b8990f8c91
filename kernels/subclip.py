"""Sub-clip retrieval: where in the corpus does a motion like frames 100-400 of clip Y occur?

Every motion string of a corpus (one codebook, part and level) goes into one generalized
suffix array: the strings are concatenated, each followed by its own separator larger than
every symbol, and the suffixes of that text are sorted once (``divsufsort``).  A query is a
string of symbols (:func:`query_from_frames` cuts one out of a clip), and
:meth:`SubclipIndex.search` reports every *maximal* common substring of the query and a
corpus string of at least ``min_length`` symbols: a query stretch ``Q[i:i+L]`` equal to a
corpus stretch ``T[p:p+L]`` that extends neither to the right (the next symbols differ, or
either string ends) nor to the left (the previous symbols differ, or either string starts).

How a search runs, for a query of ``q`` symbols against a text of ``N`` positions:

1. Every query suffix ``Q[i:]`` is placed among the sorted corpus suffixes by one
   vectorized binary search over all ``i`` at once, started from the bucket of its first
   symbol (the alphabet is dense, so a bucket is two reads): about ``log2(N / alphabet)``
   numpy rounds.  The search keeps the common prefix with both bounds, as Manber and
   Myers' does, so it also yields the LCP of ``Q[i:]`` with its two neighbours, and it
   compares blocks of symbols (8, then 16, 32, ... for the rows still equal).
2. The LCP of ``Q[i:]`` with the suffix ``t`` ranks away is the minimum of its LCP with
   the neighbour and the LCP-array entries in between.  Walking out from the neighbours
   over the LCP array (a growing block per numpy round) while that minimum stays at least
   ``min_length`` visits exactly the corpus suffixes sharing ``min_length`` symbols with
   ``Q[i:]``, each with its common prefix: right-maximal matches, with their lengths.
3. A pair is kept when it is left-maximal: the symbols before differ (a string start is
   preceded by a separator, which no query symbol equals).

A full search costs the binary search plus a few numpy passes per corpus occurrence of the
query's ``min_length``-grams: it grows with the number of true matches, not with ``N``.
With ``limit``, the walks first keep 64 symbols, then 32, ..., and stop at the first length
with ``limit`` matches, which costs about as much as the matches looked at.  Matches are
then deduplicated: one per corpus stretch (the same stretch can match several query
positions when the query repeats itself; the first is kept), and a stretch inside a longer
matched stretch of the same clip is dropped.  Runs map back to frames through the clip's
``run_starts`` / ``run_lengths``: runs ``i..j`` cover frames ``run_starts[i]`` to
``run_starts[j] + run_lengths[j] - 1``.

The index is plain arrays (:meth:`SubclipIndex.to_arrays`), so it can be stored in a table
or a Parquet file and loaded back (:meth:`SubclipIndex.from_arrays`) without sorting again.
:meth:`SubclipIndex.add` rebuilds from scratch: a whole build takes 20-40 ms at 128k
symbols and 3-6 s at 8.2M (``bench/subclip.py``, 2 busy cores), too little to be worth an
incremental suffix array.

Pure numpy and pydivsufsort.  libdivsufsort is built with OpenMP: a process should set
``OMP_NUM_THREADS=1`` before pydivsufsort is imported when its cores are busy (at the
program's edge; this module reads no environment).  Errors are ``ValueError`` naming the
parameter, the constraint and the value.

Examples
--------
>>> strings = {
...     "walk": ([5, 9, 2, 7, 4], [1, 4, 6, 9, 10], [3, 2, 3, 1, 2]),
...     "run": ([8, 9, 2, 7, 3], [1, 2, 5, 6, 8], [1, 3, 1, 2, 2]),
... }
>>> index = SubclipIndex.build(strings)
>>> query = query_from_frames(*strings["walk"], first_frame=4, last_frame=9)
>>> query.tolist()
[9, 2, 7]
>>> index.search(query, exclude_clip="walk")
[Match(clip_id='run', first_frame=2, last_frame=7, length=3, query_start=0)]
"""

from __future__ import annotations

import numbers
from collections.abc import Hashable, Mapping
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from pydivsufsort import divsufsort, kasai

from .intarrays import as_int64_1d

__all__ = ["ARRAY_NAMES", "Match", "Matches", "SubclipIndex", "query_from_frames"]

#: Names of the arrays of :meth:`SubclipIndex.to_arrays`, in order.
ARRAY_NAMES = (
    "clip_ids",
    "alphabet",
    "text",
    "sa",
    "lcp",
    "clip",
    "run",
    "run_start",
    "run_length",
)

_INT32_MAX = np.iinfo(np.int32).max
# First block of symbols compared (or LCP entries walked) per row; doubled for the rows that
# go on, so a stretch of length L costs about log2(L / 8) numpy rounds.
_FIRST_BLOCK = 8
# With a limit, matches of this many symbols are looked for first, then half as many...
_TOP_START = 64


class Match(NamedTuple):
    """One maximal common substring of the query and a corpus clip.

    Attributes
    ----------
    clip_id : hashable
        The corpus clip, as a key of the strings the index was built from.
    first_frame : int
        First frame (1-based) of the clip's first matched run.
    last_frame : int
        Last frame (inclusive) of the clip's last matched run.
    length : int
        Number of matched symbols (runs).
    query_start : int
        Index of the first matched symbol in the query (0-based), so the query side is
        ``query[query_start : query_start + length]``.
    """

    clip_id: Hashable
    first_frame: int
    last_frame: int
    length: int
    query_start: int


@dataclass(frozen=True, eq=False)
class Matches:
    """The matches of one query as arrays: the columnar form of a list of :class:`Match`.

    Attributes
    ----------
    clip_id : ndarray, shape (n,)
        Clip ids, in the dtype of :attr:`SubclipIndex.clip_ids`.
    first_frame, last_frame, length, query_start : ndarray of int64, shape (n,)
        As in :class:`Match`.
    """

    clip_id: np.ndarray
    first_frame: np.ndarray
    last_frame: np.ndarray
    length: np.ndarray
    query_start: np.ndarray

    def __len__(self) -> int:
        return int(self.length.size)

    def head(self, n: int | None) -> Matches:
        """The first ``n`` matches (all when ``n`` is None)."""
        return Matches(*(getattr(self, f.name)[:n] for f in fields(self)))

    def to_list(self) -> list[Match]:
        """One :class:`Match` per match, with Python ints and ids."""
        columns = [getattr(self, f.name).tolist() for f in fields(self)]
        return list(map(Match._make, zip(*columns, strict=True)))


# ---------------------------------------------------------------------------------------------
# Input checking


def _as_ints(values, name: str) -> np.ndarray:
    """Return ``values`` as a 1-D int64 array, or raise naming ``name``."""
    return as_int64_1d(values, name)


def _as_int32(values, name: str) -> np.ndarray:
    """Return ``values`` as a 1-D int32 array of non-negative values (no copy if it is one)."""
    arr = np.asarray(values)
    if arr.size == 0 and arr.ndim == 1:
        return np.zeros(0, dtype=np.int32)
    if arr.ndim != 1 or arr.dtype == bool or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(
            f"'{name}' must be a 1-D integer array (got dtype {arr.dtype}, ndim={arr.ndim})"
        )
    lo, hi = int(arr.min()), int(arr.max())
    if lo < 0 or hi > _INT32_MAX:
        raise ValueError(f"'{name}' must hold values in [0, 2**31) (got {lo} to {hi})")
    return arr.astype(np.int32, copy=False)


def _as_count(value, name: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"'{name}' must be an integer >= {minimum} (got {value!r})")
    return int(value)


def _check_runs(symbols, run_starts, run_lengths, name: str):
    """Validate one motion string; return its three arrays as int64."""
    s = _as_ints(symbols, f"{name} symbols")
    rs = _as_ints(run_starts, f"{name} run_starts")
    rl = _as_ints(run_lengths, f"{name} run_lengths")
    if not s.size == rs.size == rl.size:
        raise ValueError(
            f"{name}: symbols, run_starts and run_lengths must have the same length "
            f"(got {s.size}, {rs.size} and {rl.size})"
        )
    if rl.size and rl.min() < 1:
        raise ValueError(f"{name}: run_lengths must be >= 1 (got {rl.min()})")
    if rs.size and (rs.min() < 0 or (rs + rl).max() > _INT32_MAX):
        raise ValueError(
            f"{name}: run_starts must be >= 0 and runs must end below 2**31 "
            f"(got run_starts from {rs.min()} to {rs.max()})"
        )
    return s, rs, rl


def _check_strings(strings, name: str):
    """Split a ``{clip_id: (symbols, run_starts, run_lengths)}`` mapping into four lists."""
    if not isinstance(strings, Mapping):
        raise ValueError(
            f"'{name}' must be a mapping clip_id -> (symbols, run_starts, run_lengths) "
            f"(got {type(strings).__name__})"
        )
    ids, syms, starts, lengths = [], [], [], []
    for clip_id, value in strings.items():
        if not isinstance(value, tuple | list) or len(value) != 3:
            raise ValueError(
                f"'{name}[{clip_id!r}]' must be a (symbols, run_starts, run_lengths) triple "
                f"(got {type(value).__name__})"
            )
        s, rs, rl = _check_runs(*value, name=f"'{name}[{clip_id!r}]'")
        ids.append(clip_id)
        syms.append(s)
        starts.append(rs)
        lengths.append(rl)
    return ids, syms, starts, lengths


def _clip_id_array(ids: list) -> np.ndarray:
    """Clip ids as a 1-D integer or string array, so that they can be stored as data."""
    arr = np.array(ids) if ids else np.zeros(0, dtype=np.int64)
    # np.array would silently turn a mix of ints and strings into strings.
    kinds = {isinstance(c, str) for c in ids}
    if arr.ndim != 1 or arr.dtype.kind not in "iuU" or len(kinds) > 1:
        raise ValueError(
            f"clip ids must be all integers or all strings (got {ids[:3]!r}... "
            f"as dtype {arr.dtype}, ndim={arr.ndim})"
        )
    return arr


# ---------------------------------------------------------------------------------------------
# Kernels


def _dense(symbols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sorted distinct symbols, each symbol's rank among them), like ``np.unique`` with
    ``return_inverse``, in linear time when the symbols span a small range (codewords do):
    a presence table instead of a sort, which grows as N log N."""
    if symbols.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    lo, hi = int(symbols.min()), int(symbols.max())
    if hi - lo >= 4 * symbols.size + 65536:
        return np.unique(symbols, return_inverse=True)
    present = np.zeros(hi - lo + 1, dtype=bool)
    present[symbols - lo] = True
    rank = np.cumsum(present, dtype=np.int64) - 1
    return np.flatnonzero(present).astype(np.int64) + lo, rank[symbols - lo]


def _first_difference(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column of the first difference of each row pair, and whether there is one.

    Parameters
    ----------
    a, b : ndarray, shape (r, w)

    Returns
    -------
    col : ndarray of intp, shape (r,)
        First column where the rows differ; ``w`` when they are equal.
    differs : ndarray of bool, shape (r,)
    """
    ne = a != b
    col = ne.argmax(axis=1)
    differs = ne[np.arange(ne.shape[0]), col]
    return np.where(differs, col, a.shape[1]), differs


class SubclipIndex:
    """Generalized suffix array over the motion strings of a corpus, for sub-clip search.

    Build it with :meth:`build` (or :meth:`build_flat` from columns), load it with
    :meth:`from_arrays`; the constructor takes the arrays as :meth:`to_arrays` returns them
    and checks nothing.  ``m`` is the number of clips, ``k`` the number of distinct symbols,
    ``N`` the total length plus ``m``.

    Attributes
    ----------
    clip_ids : ndarray, shape (m,)
        Clip ids (integers or strings) in build order; clip ``c`` is ``clip_ids[c]``.
    alphabet : ndarray of int64, shape (k,)
        Sorted distinct symbols; the text holds their ranks.
    text : ndarray of int32, shape (N,)
        The strings as ranks into ``alphabet``, clip ``c`` followed by separator ``k + c``.
    sa : ndarray of int32, shape (N,)
        Suffix array: start positions of the suffixes of ``text`` in ascending order.
    lcp : ndarray of int32, shape (N,)
        ``lcp[r]`` = longest common prefix of the suffixes at ranks ``r - 1`` and ``r``
        (the backward form of ``similarity.suffix_tables``; ``lcp[0] = 0``).
    clip : ndarray of int32, shape (N,)
        Clip of each text position (a separator belongs to the clip it ends).
    run : ndarray of int32, shape (N,)
        Run index of each text position within its clip (a separator gets the clip's
        number of runs).
    run_start, run_length : ndarray of int32, shape (N,)
        First frame (1-based) and length in frames of each position's run; 0 at separators.
    """

    def __init__(self, clip_ids, alphabet, text, sa, lcp, clip, run, run_start, run_length):
        self.clip_ids = clip_ids
        self.alphabet = alphabet
        self.text = text
        self.sa = sa
        self.lcp = lcp
        self.clip = clip
        self.run = run
        self.run_start = run_start
        self.run_length = run_length
        k = alphabet.size
        # Suffixes starting with symbol c hold ranks bucket[c]..bucket[c + 1] - 1: the first
        # step of every search, without a binary search over the whole array.
        self._bucket = np.zeros(k + 1, dtype=np.int64)
        np.cumsum(np.bincount(text[text < k], minlength=k), out=self._bucket[1:])
        self._ids = clip_ids.tolist()
        self._clip_of_id = {c: i for i, c in enumerate(self._ids)}

    # -- construction and storage -------------------------------------------------------------

    @classmethod
    def build(cls, strings: Mapping) -> SubclipIndex:
        """Index the motion strings of a corpus.

        Parameters
        ----------
        strings : mapping clip_id -> (symbols, run_starts, run_lengths)
            One motion string per clip, three integer arrays of shape (n_runs,): the
            codeword of each run, its first frame (1-based) and its length in frames.
            Clip ids are all integers or all strings; symbols are any integers (they are
            compared by value).

        Returns
        -------
        SubclipIndex

        Raises
        ------
        ValueError
            When an array is not 1-D integers, the three arrays of a clip differ in length,
            a run length is below 1, or the corpus exceeds 2**31 positions.
        """
        ids, syms, starts, lengths = _check_strings(strings, "strings")
        return cls._from_parts(ids, syms, starts, lengths)

    @classmethod
    def build_flat(cls, clip_ids, sizes, symbols, run_starts, run_lengths) -> SubclipIndex:
        """:meth:`build` from the strings laid end to end, checked as whole arrays.

        The columnar form a table hands over: no Python object per clip besides its id, so
        the build costs the suffix sort and a few passes over the symbols.

        Parameters
        ----------
        clip_ids : sequence, shape (m,)
            All integers or all strings.
        sizes : array_like of int, shape (m,)
            Runs of each clip; clip ``c`` holds entries ``sum(sizes[:c])`` onwards.
        symbols, run_starts, run_lengths : array_like of int, shape (sum(sizes),)

        Returns
        -------
        SubclipIndex
            Equal, array by array, to :meth:`build` of the same strings.
        """
        ids = list(clip_ids)
        n_runs = _as_ints(sizes, "sizes")
        if n_runs.size != len(ids) or (n_runs.size and n_runs.min() < 0):
            raise ValueError(
                f"'sizes' must hold one count >= 0 per clip ({len(ids)}) (got {n_runs.size})"
            )
        s, rs, rl = _check_runs(symbols, run_starts, run_lengths, name="'symbols'")
        if s.size != int(n_runs.sum()):
            raise ValueError(f"'sizes' must add up to the {s.size} symbols (got {n_runs.sum()})")
        return cls._from_flat(ids, n_runs, s, rs, rl)

    @classmethod
    def _from_parts(cls, ids, syms, starts, lengths) -> SubclipIndex:
        sizes = np.array([s.size for s in syms], dtype=np.int64)
        if not ids:
            return cls._from_flat(ids, sizes, *(np.zeros(0, dtype=np.int64),) * 3)
        flat = (np.concatenate(x) for x in (syms, starts, lengths))
        return cls._from_flat(ids, sizes, *flat)

    @classmethod
    def _from_flat(cls, ids, sizes, flat, flat_starts, flat_lengths) -> SubclipIndex:
        clip_ids = _clip_id_array(ids)
        m = len(ids)
        n = int(sizes.sum()) + m
        alphabet, ranks = _dense(flat)
        k = alphabet.size
        if n >= _INT32_MAX or k + m >= _INT32_MAX:
            raise ValueError(
                f"'strings' too large: total length + clips and distinct symbols + clips must "
                f"stay below 2**31 (got {n} and {k + m})"
            )
        ends = np.cumsum(sizes + 1)  # one past each clip's separator
        is_sep = np.zeros(n, dtype=bool)
        is_sep[ends - 1] = True
        text = np.empty(n, dtype=np.int32)
        # Unique separators above every symbol: no common prefix of two suffixes runs past
        # the end of a clip, and a query (which holds no separator) never matches one.
        text[is_sep] = k + np.arange(m, dtype=np.int32)
        text[~is_sep] = ranks.reshape(-1)
        if n:
            sa = divsufsort(text).astype(np.int32, copy=False)
            lcp = np.zeros(n, dtype=np.int32)
            lcp[1:] = kasai(text, sa)[:-1]  # kasai's forward form: LCP(sa[r], sa[r + 1])
        else:
            sa = np.zeros(0, dtype=np.int32)
            lcp = np.zeros(0, dtype=np.int32)
        clip = np.repeat(np.arange(m, dtype=np.int32), sizes + 1)
        run = (np.arange(n, dtype=np.int64) - np.repeat(ends - sizes - 1, sizes + 1)).astype(
            np.int32
        )
        run_start = np.zeros(n, dtype=np.int32)
        run_length = np.zeros(n, dtype=np.int32)
        run_start[~is_sep] = flat_starts
        run_length[~is_sep] = flat_lengths
        return cls(clip_ids, alphabet, text, sa, lcp, clip, run, run_start, run_length)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The index as plain arrays, keyed by :data:`ARRAY_NAMES`.

        Returns
        -------
        dict of str -> ndarray
            ``clip_ids`` (m,), ``alphabet`` (k,) int64, and ``text``, ``sa``, ``lcp``,
            ``clip``, ``run``, ``run_start``, ``run_length`` (N,) int32; see the class
            attributes.  Store them as list columns of one row (Parquet, DuckDB) or as
            separate columns; :meth:`from_arrays` reads them back.
        """
        return {name: getattr(self, name) for name in ARRAY_NAMES}

    @classmethod
    def from_arrays(cls, arrays: Mapping) -> SubclipIndex:
        """Load an index from the arrays of :meth:`to_arrays`, without sorting again.

        Parameters
        ----------
        arrays : mapping str -> array_like
            Every name of :data:`ARRAY_NAMES`; integer arrays may come back in any integer
            dtype (they are cast to the stored ones).

        Returns
        -------
        SubclipIndex
            Equal, array by array, to the index that was stored.

        Raises
        ------
        ValueError
            When an array is missing or the arrays do not fit together.  The check is
            linear in ``N``; it does not re-verify the suffix order.
        """
        missing = [name for name in ARRAY_NAMES if name not in arrays]
        if missing:
            raise ValueError(f"'arrays' must hold {list(ARRAY_NAMES)} (missing {missing})")
        clip_ids = np.asarray(arrays["clip_ids"])
        if clip_ids.size == 0:
            clip_ids = np.zeros(0, dtype=np.int64)
        clip_ids = _clip_id_array(clip_ids.tolist()) if clip_ids.dtype.kind == "O" else clip_ids
        if clip_ids.ndim != 1 or clip_ids.dtype.kind not in "iuU":
            raise ValueError(
                f"'arrays[\"clip_ids\"]' must be 1-D integers or strings "
                f"(got dtype {clip_ids.dtype}, ndim={clip_ids.ndim})"
            )
        if np.unique(clip_ids).size != clip_ids.size:
            raise ValueError("'arrays[\"clip_ids\"]' must not repeat an id")
        alphabet = _as_ints(arrays["alphabet"], 'arrays["alphabet"]')
        if alphabet.size > 1 and not (np.diff(alphabet) > 0).all():
            raise ValueError("'arrays[\"alphabet\"]' must be strictly increasing")
        per_position = {}
        n = None
        for name in ARRAY_NAMES[2:]:
            arr = _as_int32(arrays[name], f'arrays["{name}"]')
            if n is None:
                n = arr.size
            if arr.size != n:
                raise ValueError(
                    f"'arrays[\"{name}\"]' must have the length of 'text' ({n}) (got {arr.size})"
                )
            per_position[name] = arr
        m, k = clip_ids.size, alphabet.size
        text, sa = per_position["text"], per_position["sa"]
        if int((text >= k).sum()) != m or (n and (text.min() < 0 or text.max() >= k + m)):
            raise ValueError(
                f"'arrays[\"text\"]' must hold ranks below {k} and one separator per clip "
                f"({m}) (got {int((text >= k).sum())} values >= {k})"
            )
        if n and (sa.min() < 0 or sa.max() >= n or np.bincount(sa, minlength=n).max() != 1):
            raise ValueError(f"'arrays[\"sa\"]' must be a permutation of 0..{n - 1}")
        return cls(clip_ids, alphabet, **per_position)

    def add(self, strings: Mapping) -> SubclipIndex:
        """A new index holding this one's clips followed by ``strings``.

        The suffix array is rebuilt from scratch: a whole build of the 128k-symbol
        corpus takes 20-40 ms, so an incremental update would save little.

        Parameters
        ----------
        strings : mapping clip_id -> (symbols, run_starts, run_lengths)
            As for :meth:`build`; no id may already be in the index.

        Returns
        -------
        SubclipIndex
            Equal, array by array, to ``build`` of all the clips in that order.
        """
        ids, syms, starts, lengths = _check_strings(strings, "strings")
        dup = [c for c in ids if c in self._clip_of_id]
        if dup:
            raise ValueError(f"'strings' must hold new clip ids only (got {dup[:5]!r} again)")
        ends = np.flatnonzero(self.text >= self.alphabet.size)
        begins = np.r_[0, ends + 1][:-1]
        old = [slice(b, e) for b, e in zip(begins.tolist(), ends.tolist(), strict=True)]
        return self._from_parts(
            self._ids + ids,
            [self.alphabet[self.text[s]] for s in old] + syms,
            [self.run_start[s].astype(np.int64) for s in old] + starts,
            [self.run_length[s].astype(np.int64) for s in old] + lengths,
        )

    @property
    def n_clips(self) -> int:
        """Number of indexed clips."""
        return int(self.clip_ids.size)

    def __len__(self) -> int:
        """Number of indexed symbols (text positions other than separators)."""
        return int(self.text.size - self.clip_ids.size)

    def __repr__(self) -> str:
        return (
            f"SubclipIndex(n_clips={self.n_clips}, n_symbols={len(self)}, "
            f"alphabet={self.alphabet.size})"
        )

    # -- search -------------------------------------------------------------------------------

    def search(
        self,
        query_symbols,
        *,
        min_length: int = 3,
        exclude_clip: Hashable | None = None,
        limit: int | None = None,
    ) -> list[Match]:
        """Every maximal common substring of the query and a corpus clip, longest first.

        Parameters
        ----------
        query_symbols : array_like of int, shape (q,)
            The query motion string, e.g. from :func:`query_from_frames`.
        min_length : int, default 3
            Shortest match reported, in symbols (runs); at least 1.
        exclude_clip : hashable, optional
            A clip id whose matches are left out, typically the clip the query was cut
            from.  An id that is not in the index excludes nothing.
        limit : int, optional
            Return at most this many matches (the longest).  On a large corpus this is
            much faster than slicing the full result: see :meth:`search_arrays`.

        Returns
        -------
        list of Match
            Sorted by length (descending), then clip (build order), then first frame.  Each
            corpus stretch appears once, with the first query position it matches; a stretch
            inside a longer match in the same clip is left out.

        Examples
        --------
        >>> index = SubclipIndex.build({7: ([1, 2, 3, 4], [1, 2, 3, 4], [1, 1, 1, 1])})
        >>> index.search([9, 2, 3, 4, 8], min_length=2)
        [Match(clip_id=7, first_frame=2, last_frame=4, length=3, query_start=1)]
        """
        return self.search_arrays(
            query_symbols, min_length=min_length, exclude_clip=exclude_clip, limit=limit
        ).to_list()

    def search_arrays(
        self,
        query_symbols,
        *,
        min_length: int = 3,
        exclude_clip: Hashable | None = None,
        limit: int | None = None,
    ) -> Matches:
        """:meth:`search` with the matches as arrays, without a Python object per match.

        Parameters and order are those of :meth:`search`.  A full search costs a binary
        search (``log2(N / alphabet)`` numpy rounds) plus a few numpy passes over the
        corpus suffixes sharing ``min_length`` symbols with a query suffix, so it grows
        with the number of matches.  With ``limit``, the suffixes sharing 64, 32, ...
        symbols are collected first, and the search stops at the first length that yields
        ``limit`` matches: the matches of at least ``L`` symbols are the same whatever the
        minimum below ``L``, so the result equals the full one cut to ``limit``, and it
        costs about as much as the matches it looks at.

        Returns
        -------
        Matches
            Arrays of shape (n_matches,).
        """
        query = _as_ints(query_symbols, "query_symbols")
        min_length = _as_count(min_length, "min_length", minimum=1)
        if limit is not None:
            limit = _as_count(limit, "limit", minimum=0)
        excluded = self._clip_of_id.get(exclude_clip, -1) if exclude_clip is not None else -1
        qd = np.append(self._dense_query(query), -1)
        if limit == 0:
            qd = qd[-1:]  # the empty query, which matches nothing
        starts, rank, above, below = self._locate(qd)
        length = _TOP_START
        while limit is not None and length > min_length:
            found = self._collect(qd, starts, rank, above, below, length, excluded)
            if len(found) >= limit:
                return found.head(limit)
            length //= 2
        return self._collect(qd, starts, rank, above, below, min_length, excluded).head(limit)

    def _dense_query(self, query: np.ndarray) -> np.ndarray:
        """Query symbols as ranks into the alphabet; -1 for symbols not in the corpus."""
        k = self.alphabet.size
        if k == 0:
            return np.full(query.size, -1, dtype=np.int64)
        rank = np.searchsorted(self.alphabet, query)
        found = self.alphabet[np.minimum(rank, k - 1)] == query
        return np.where(found, rank, -1)

    def _common_prefix(self, pos, qd, qs, known) -> np.ndarray:
        """Length of the common prefix of ``text[pos:]`` and ``qd[qs:]``.

        Compares blocks of symbols, the next (twice as wide) only for the rows still equal,
        so that a long match costs a few rounds.  The pair always differs somewhere: the
        text's separators and the query's trailing -1 occur in no other string.

        Parameters
        ----------
        pos, qs : ndarray of int64, shape (r,)
            Text and query positions.
        qd : ndarray of int64, shape (q + 1,)
            Dense query ending with -1.
        known : ndarray of int64, shape (r,)
            Symbols known to be equal already.

        Returns
        -------
        ndarray of int64, shape (r,)
        """
        n = self.text.size
        length = np.array(known, dtype=np.int64)
        active = np.arange(pos.size)
        block = _FIRST_BLOCK
        while active.size:
            offset = length[active][:, None] + np.arange(block)
            # Reads past the end of either string come after the difference.
            got = self.text[np.minimum(pos[active, None] + offset, n - 1)]
            want = qd[np.minimum(qs[active, None] + offset, qd.size - 1)]
            col, differs = _first_difference(got, want)
            length[active] += col
            active = active[~differs]
            block *= 2
        return length

    def _locate(self, qd: np.ndarray):
        """Rank of every query suffix among the corpus suffixes, and LCPs with its neighbours.

        Parameters
        ----------
        qd : ndarray of int64, shape (q + 1,)
            Dense query ending with -1.

        Returns
        -------
        starts : ndarray of int64, shape (w,)
            Query positions whose symbol is indexed (the others match nothing).
        rank : ndarray of int64, shape (w,)
            Number of corpus suffixes smaller than ``qd[starts:]`` (none equals it).
        above, below : ndarray of int64, shape (w,)
            LCP of the query suffix with the corpus suffixes at ranks ``rank - 1`` and
            ``rank`` (0 where there is none).
        """
        starts = np.flatnonzero(qd >= 0)
        if self.text.size == 0:
            starts = starts[:0]
        first = qd[starts]
        lo, hi = self._bucket[first], self._bucket[first + 1]
        a, b = lo.copy(), hi.copy()
        # Every suffix between ranks a and b shares min(la, lb) symbols with the query
        # suffix (all of the bucket share the first), so comparisons start there.
        la = np.ones(starts.size, dtype=np.int64)
        lb = la.copy()
        for _ in range(int((hi - lo).max(initial=0)).bit_length()):
            j = np.flatnonzero(a < b)
            mid = (a[j] + b[j]) >> 1
            pos = self.sa[mid].astype(np.int64)
            qs = starts[j]
            common = self._common_prefix(pos, qd, qs, np.minimum(la[j], lb[j]))
            smaller = self.text[pos + common] < qd[qs + common]
            a[j] = np.where(smaller, mid + 1, a[j])
            la[j] = np.where(smaller, common, la[j])
            b[j] = np.where(smaller, b[j], mid)
            lb[j] = np.where(smaller, lb[j], common)
        # A bound that never moved is a suffix outside the bucket: nothing in common.
        return starts, a, np.where(a > lo, la, 0), np.where(b < hi, lb, 0)

    def _walk(self, rank, common, m: int, step: int):
        """The ranks from ``rank`` on (by ``step``) that keep ``m`` symbols of the query.

        The LCP of a query suffix with the suffix ``t`` ranks away is the minimum of its
        LCP with the first one and the ``lcp`` entries in between, so the walk reads the
        LCP array only, a growing block per round, and stops where it drops below ``m``.

        Parameters
        ----------
        rank, common : ndarray of int64, shape (w,)
            First rank of each walk and the query suffix's LCP with it.
        m : int
            Shortest common prefix kept.
        step : {1, -1}
            Down (larger suffixes) or up.

        Returns
        -------
        rows, ranks, lengths : ndarray of int64, shape (n_pairs,)
            Walk (index into ``rank``), corpus rank and common prefix of each pair.
        """
        n = self.text.size
        rows = np.flatnonzero(common >= m)
        out = [(rows, rank[rows], common[rows])]
        cur, low = rank[rows], common[rows]
        block = _FIRST_BLOCK
        while rows.size:
            nxt = cur[:, None] + step * np.arange(1, block + 1)
            # lcp[r] links ranks r - 1 and r: the step into nxt going down, out of it going up.
            link = self.lcp[np.clip(nxt + (step < 0), 0, n - 1)]
            link = np.where((nxt >= 0) & (nxt < n), link, -1)
            run = np.minimum(np.minimum.accumulate(link, axis=1), low[:, None])
            kept = run >= m
            r, c = np.nonzero(kept)
            out.append((rows[r], nxt[r, c], run[r, c]))
            go = kept[:, -1]
            rows, cur, low = rows[go], nxt[go, -1], run[go, -1]
            block *= 2
        return tuple(np.concatenate(parts).astype(np.int64) for parts in zip(*out, strict=True))

    def _collect(self, qd, starts, rank, above, below, m: int, excluded: int) -> Matches:
        """The deduplicated, sorted matches of at least ``m`` symbols (see :meth:`search`)."""
        down = self._walk(rank, below, m, 1)
        up = self._walk(rank - 1, above, m, -1)
        rows, ranks, length = (np.concatenate(pair) for pair in zip(down, up, strict=True))
        qi = starts[rows]
        p = self.sa[ranks].astype(np.int64)
        # Common prefixes are right-maximal; keep the left-maximal ones, whose previous
        # symbols differ.  p - 1 = -1 reads the last separator and a clip start reads the
        # previous clip's separator, neither equal to a query symbol; qi - 1 = -1 reads the
        # query's trailing -1, which equals no text symbol.
        keep = self.text[p - 1] != qd[qi - 1]
        if excluded >= 0:
            keep &= self.clip[p] != excluded
        qi, p, length = self._deduplicate(qi[keep], p[keep], length[keep])
        first = self.run_start[p].astype(np.int64)
        last_pos = p + length - 1
        last = self.run_start[last_pos].astype(np.int64) + self.run_length[last_pos] - 1
        clip = self.clip[p]
        order = np.lexsort((first, clip, -length))
        return Matches(
            self.clip_ids[clip[order]], first[order], last[order], length[order], qi[order]
        )

    @staticmethod
    def _deduplicate(qi: np.ndarray, p: np.ndarray, length: np.ndarray):
        """One match per corpus stretch; drop stretches inside a longer one of the same clip."""
        # By start, longest first, then earliest query position.
        order = np.lexsort((qi, -length, p))
        qi, p, length = qi[order], p[order], length[order]
        new = np.ones(p.size, dtype=bool)
        new[1:] = (p[1:] != p[:-1]) | (length[1:] != length[:-1])
        qi, p, length = qi[new], p[new], length[new]
        # Sorted by start, a stretch lies inside an earlier one iff some earlier stretch ends
        # at or after its end.  Clips occupy disjoint, ordered spans of the text, so the
        # running maximum never carries a stretch of one clip into the next.
        end = p + length
        inside = np.zeros(p.size, dtype=bool)
        inside[1:] = np.maximum.accumulate(end)[:-1] >= end[1:]
        keep = ~inside
        return qi[keep], p[keep], length[keep]


def query_from_frames(symbols, run_starts, run_lengths, first_frame: int, last_frame: int):
    """The symbols of the runs of a motion string that overlap a frame range.

    Parameters
    ----------
    symbols, run_starts, run_lengths : array_like of int, shape (n_runs,)
        A clip's motion string: codeword, first frame (1-based) and length of each run,
        runs in frame order.
    first_frame, last_frame : int
        The frame range, inclusive, in the clip's frame numbering.

    Returns
    -------
    ndarray of int64, shape (n_overlapping,)
        The symbols of the runs that share at least one frame with the range.  The first
        and last of them may extend beyond it.

    Raises
    ------
    ValueError
        When ``first_frame > last_frame`` or no run overlaps the range.

    Examples
    --------
    >>> query_from_frames([4, 8, 6], [1, 3, 7], [2, 4, 5], 4, 7).tolist()
    [8, 6]
    """
    s, rs, rl = _check_runs(symbols, run_starts, run_lengths, name="the motion string")
    for name, value in (("first_frame", first_frame), ("last_frame", last_frame)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"'{name}' must be an integer frame number (got {value!r})")
    if first_frame > last_frame:
        raise ValueError(
            f"'first_frame' must be <= 'last_frame' (got {first_frame} > {last_frame})"
        )
    overlaps = (rs <= last_frame) & (rs + rl - 1 >= first_frame)
    if not overlaps.any():
        extent = f"{rs.min()}-{(rs + rl).max() - 1}" if rs.size else "none, the string is empty"
        raise ValueError(
            f"frames {first_frame}-{last_frame} overlap no run of the motion string "
            f"(its frames: {extent})"
        )
    return s[overlaps]
