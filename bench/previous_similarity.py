"""The numpy sweep of the batched similarity, as it was before the compiled one
(:mod:`mocapdb.kernels.similarity_loops`): the same run's baseline of
``bench/similarity_kernel.py``. About 25 whole-array numpy passes and 60 calls a query."""

from __future__ import annotations

import numpy as np

from mocapdb.kernels import similarity as sim


def numpy_matrix(queries, strings):
    """``similarity_matrix(queries, strings)``'s ``(l, t)`` through the numpy sweep."""
    qs = [np.asarray(s, dtype=np.int64) for s in queries]
    ts = [np.asarray(s, dtype=np.int64) for s in strings]
    ix = sim._build_index(qs + ts)
    rows = [_query_row(ix, i) for i in range(len(qs))]
    l = np.stack([r[0][len(qs) :] for r in rows])  # noqa: E741
    t = np.stack([r[1][len(qs) :] for r in rows])
    return l, t


# Above this share of all ranks, gathering the query's buckets costs more than sweeping
# every rank (a gather is ~3 ns an element, the sweep ~13 ns over the extra ranks).
_FULL_SWEEP_SHARE = 0.45


def _ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(lo[i], hi[i])``, shape (sum(hi - lo),)."""
    counts = hi - lo
    out = np.arange(int(counts.sum()), dtype=np.int64)
    out += np.repeat(lo - (np.cumsum(counts) - counts), counts)
    return out


def _query_row(ix, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Largest and summed counted LCP of string ``q`` (as ``S1``) against every string.

    Returns
    -------
    l, t : ndarray of int64, shape (m,)
        Entry ``q`` is ``q`` against an identical copy of itself.
    """
    m = ix.lengths.size
    f = int(ix.lengths[q])
    if f == 0:
        return np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64)
    start = int(ix.starts[q])
    q_sym = ix.text[start : start + f]
    q_ranks = ix.isa[start : start + f]
    order = np.argsort(q_ranks)
    q_ranks = q_ranks[order]
    q_sym = q_sym[order]
    q_bwt = ix.bwt[q_ranks]
    # In the pair's array the query's copy of a common tail comes first: move it to the
    # front of its tie group.  LCPs within and around a tie group are all equal, so the
    # LCP arrays stay; owner, bwt, prev and next of the group's ranks move.
    tie_lo = ix.tie[q_ranks]
    moved = tie_lo < q_ranks
    symbols = np.sort(q_sym)
    symbols = symbols[np.diff(symbols, prepend=-1) != 0]
    lo = ix.bucket[symbols]
    counts = ix.bucket[symbols + 1] - lo
    size = int(counts.sum())
    no_patch = np.zeros(0, dtype=np.intp)
    patch, src = no_patch, no_patch
    if size > _FULL_SWEEP_SHARE * ix.owner.size:
        # Ranks outside the query's buckets are harmless: a bucket starts with LCP 0, so
        # their running minimum to any query suffix is 0 and they add nothing.
        q_pos = q_ranks.astype(np.intp)
        size = ix.owner.size
        lcp, lcpf = ix.lcp, ix.lcpf
        owner, bwt, prev, nxt = ix.owner, ix.bwt, ix.prev, ix.next
        if moved.any():
            # Copying four whole columns to move a few ranks would cost more than the
            # sweep's cheaper passes: compute with the columns as they are, then redo the
            # moved ranks with the values that belong there (taken from ``src``).
            dst = _ranges(tie_lo[moved] + 1, q_ranks[moved] + 1)
            patch = np.concatenate([dst, tie_lo[moved]])
            src = np.concatenate([dst - 1, q_ranks[moved]])
    else:
        # Only suffixes starting with a symbol of the query can share a prefix with one of
        # its suffixes; gather those buckets, still in rank order.
        idx = _ranges(lo, lo + counts)
        j = np.searchsorted(symbols, q_sym)
        q_pos = q_ranks - lo[j] + (np.cumsum(counts) - counts)[j]
        lcp, lcpf = ix.lcp.take(idx), ix.lcpf.take(idx)
        if moved.any():
            lo_pos = q_pos[moved] - (q_ranks[moved] - tie_lo[moved])
            dst = _ranges(lo_pos + 1, q_pos[moved] + 1)
            idx[dst] = idx[dst - 1]  # fancy indexing reads before it writes
            idx[lo_pos] = q_ranks[moved]
        owner, bwt, prev, nxt = (c.take(idx) for c in (ix.owner, ix.bwt, ix.prev, ix.next))
    q_pos = np.where(moved, q_pos - (q_ranks - tie_lo), q_pos)
    q_ranks = np.where(moved, tie_lo, q_ranks)  # ranks in the query's order

    # Segment s of the swept ranks runs from query suffix s - 1 (inclusive) to query suffix
    # s; within it every rank has the same query neighbours above and below.
    seglen = np.diff(q_pos, prepend=0, append=size)
    big = int(ix.lengths.max(initial=0)) + 1
    width = big + 1
    small = width * (f + 2) < 2**31 and 2 * big * big < 2**31
    dtype = np.int32 if small else np.int64
    # Lowering segment s by s * width makes one minimum.accumulate restart at every segment
    # (numpy has no segmented accumulate).
    shift = np.repeat(np.arange(f + 1, dtype=dtype) * dtype(width), seglen)
    no_rank = np.array([-1], dtype=np.int32)
    no_next = np.array([np.iinfo(np.int32).max], dtype=np.int32)

    # Query suffix above r: LCP = min(lcp[a+1..r]); the query rank itself must not count.
    above = np.subtract(lcp, shift, dtype=dtype)
    above[q_pos] = big - shift[q_pos]
    np.minimum.accumulate(above, out=above)
    above += shift
    # The pair (q, identical copy of q): a block per suffix, q's copy first; only the
    # whole string is counted inside a block, and consecutive blocks meet with the LCP of
    # consecutive query suffixes.
    between = np.minimum(above[q_pos[1:] - 1], lcp[q_pos[1:]])
    self_t = f + int((between * (q_bwt[1:] != q_bwt[:-1])).sum())
    # A query suffix moved up a tie group precedes its old neighbours: '<' on the old
    # ranks of prev still decides "before the query suffix" correctly, and '>=' for next.
    a_rank = np.repeat(np.concatenate([no_rank, q_ranks]), seglen)
    a_bwt = np.repeat(np.concatenate([no_rank, q_bwt]), seglen)
    ok = prev < a_rank
    ok &= bwt != a_bwt
    ok[patch] = (prev[src] < a_rank[patch]) & (bwt[src] != a_bwt[patch])
    above *= ok

    # Query suffix below r: LCP = min(lcpf[r..b-1]), a running minimum from the right.
    below = np.add(lcpf, shift, dtype=dtype)
    np.minimum.accumulate(below[::-1], out=below[::-1])
    below -= shift
    b_rank = np.repeat(np.concatenate([q_ranks, no_next]), seglen)
    b_bwt = np.repeat(np.concatenate([q_bwt, no_rank]), seglen)
    ok = nxt >= b_rank
    ok &= bwt != b_bwt
    ok[patch] = (nxt[src] >= b_rank[patch]) & (bwt[src] != b_bwt[patch])
    below *= ok
    above[q_pos] = 0
    below[q_pos] = 0

    # The ufunc.at fast path needs matching dtypes; it beats bincount's float weights here.
    total = above + below
    best = np.maximum(above, below, out=above)
    moved_owner, moved_total, moved_best = owner[src], total[patch], best[patch]
    total[patch] = 0
    best[patch] = 0
    t = np.zeros(m, dtype=dtype)
    np.add.at(t, owner, total)
    np.add.at(t, moved_owner, moved_total)
    l = np.zeros(m, dtype=dtype)  # noqa: E741
    np.maximum.at(l, owner, best)
    np.maximum.at(l, moved_owner, moved_best)
    l, t = l.astype(np.int64), t.astype(np.int64)  # noqa: E741
    l[q], t[q] = f, self_t
    return l, t
