"""The per-query sweep of the batched suffix-array similarity, compiled (numba).

:func:`query_rows` is, for each query string, one pass that gathers the ranks of the
generalized suffix array that start with one of the query's symbols (meeting the query's own
suffixes in rank order), then one pass up and one pass down them
(:func:`mocapdb.kernels.similarity.similarity_matrix` explains why those ranks, and the
tie-group move, give every pair's own array). The numpy form of the same sweep took about
25 whole-array passes and some 60 calls a query: on motion strings of a few dozen symbols,
the calls were most of its time (0.2 ms a query against 8,000 ranks).

Integer arithmetic only: the rows are equal to the numpy sweep's and to the pairwise
reference (``tests/test_similarity.py`` compares every pair). Compiled on first use and
cached beside this file, as :mod:`mocapdb.kernels.tsvq_loops` is.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["query_rows"]

_JIT = {"nogil": True, "cache": True, "boundscheck": False}
_NO_NEXT = np.iinfo(np.int32).max  # "no query suffix below": every rank's next is smaller


@numba.njit(**_JIT)
def query_rows(
    text,
    isa,
    bucket,
    owner,
    lcp,
    lcpf,
    bwt,
    prev,
    nxt,
    tie,
    starts,
    lengths,
    queries,
    l,  # noqa: E741 - the paper's name
    t,
):
    """Largest (``l``) and summed (``t``) counted LCP of each string ``queries[i]`` (as
    ``S1``) against every string of the index, into row ``i`` of ``l`` and ``t`` (int64,
    (len(queries), m)). The entry of the query itself is it against an identical copy.

    The arrays are :class:`mocapdb.kernels.similarity._Index`'s."""
    big = np.int64(lengths.max()) + 1 if lengths.size else np.int64(1)
    n_ranks = owner.size
    orig = np.empty(n_ranks, dtype=np.int32)  # swept position -> rank (for lcp, lcpf)
    at = np.empty(n_ranks, dtype=np.int32)  # swept position -> rank after the moves
    above = np.empty(n_ranks, dtype=np.int32)
    # Marks of the current query's ranks and symbols, cleared after each query. No sort:
    # sweeping the marked symbols' buckets in order meets the query's suffixes in rank
    # order (and argsort / unique would triple the kernel's compile time).
    is_query = np.zeros(n_ranks, dtype=np.bool_)
    used = np.zeros(bucket.size - 1, dtype=np.bool_)
    for i in range(queries.size):
        q = queries[i]
        f = lengths[q]
        if f == 0:
            continue  # an empty string matches nothing, itself included
        start = starts[q]
        for s in range(f):
            is_query[isa[start + s]] = True
            used[text[start + s]] = True
        # The ranks swept: the buckets of the query's symbols, in rank order, and where
        # the query's own suffixes are among them.
        q_ranks = np.empty(f, dtype=np.int64)
        q_pos = np.empty(f, dtype=np.int64)
        size, n_found = 0, 0
        for sym in range(used.size):
            if not used[sym]:
                continue
            for r in range(bucket[sym], bucket[sym + 1]):
                orig[size] = r
                at[size] = r
                if is_query[r]:
                    q_ranks[n_found] = r
                    q_pos[n_found] = size
                    n_found += 1
                size += 1
        for s in range(f):
            is_query[isa[start + s]] = False
            used[text[start + s]] = False
        q_bwt = np.empty(f, dtype=np.int64)
        tie_lo = np.empty(f, dtype=np.int64)
        for s in range(f):
            q_bwt[s] = bwt[q_ranks[s]]
            tie_lo[s] = tie[q_ranks[s]]
        # In the pair's own array the query's copy of a common tail comes first: move it to
        # the front of its tie group (the LCPs stay: within and around a group they are
        # equal; owner, bwt, prev and next move with the rank).
        for s in range(f):
            shift = q_ranks[s] - tie_lo[s]
            if shift > 0:
                lo = q_pos[s] - shift
                for p in range(q_pos[s], lo, -1):
                    at[p] = at[p - 1]
                at[lo] = q_ranks[s]
                q_pos[s] = lo
                q_ranks[s] = tie_lo[s]

        # Up: the query suffix above a rank shares min(lcp) since it (the rank itself
        # included); counted if no suffix of the rank's string lies between them and the
        # preceding symbols differ. Consecutive query suffixes give the self pair's sum.
        self_t = f
        seg, run = 0, big
        a_rank, a_bwt = np.int64(-1), np.int64(-1)
        for p in range(size):
            if seg < f and p == q_pos[seg]:
                if seg > 0 and q_bwt[seg] != q_bwt[seg - 1]:
                    self_t += min(run, np.int64(lcp[orig[p]]))
                a_rank, a_bwt = q_ranks[seg], q_bwt[seg]
                above[p] = 0
                run = big
                seg += 1
                continue
            run = min(run, np.int64(lcp[orig[p]]))
            r = at[p]
            # & rather than "and": no branch to mispredict
            above[p] = run * ((prev[r] < a_rank) & (bwt[r] != a_bwt))

        # Down: the query suffix below shares min(lcpf) from the rank to just above it.
        row_l, row_t = l[i], t[i]
        seg, run = f, big
        b_rank, b_bwt = np.int64(_NO_NEXT), np.int64(-1)
        for p in range(size - 1, -1, -1):
            if seg > 0 and p < q_pos[seg - 1]:
                seg -= 1
                b_rank, b_bwt = q_ranks[seg], q_bwt[seg]
                run = big
            run = min(run, np.int64(lcpf[orig[p]]))
            if seg > 0 and p == q_pos[seg - 1]:
                continue  # the query suffix itself
            r = at[p]
            below = run * ((nxt[r] >= b_rank) & (bwt[r] != b_bwt))
            up = np.int64(above[p])
            k = owner[r]
            row_t[k] += up + below
            row_l[k] = max(row_l[k], max(up, below))
        row_l[q], row_t[q] = f, self_t
