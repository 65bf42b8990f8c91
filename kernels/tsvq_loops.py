"""The TSVQ fit's levels and the greedy descent, compiled (numba).

Both are a d-dimensional dot product per vector and level, which numpy can only write as a
gather of each vector's plane row followed by a row-wise ``einsum``, with temporaries of the
whole block at every step. On HDM05's part features (11,185 x 12-63 float32 rows per tree,
depth 7, 5 Lloyd iterations) the numpy fit took 12-44 ms a tree and these loops 6-16 ms, with
the same trees; the descent of 44,740 frames 3.7-14.7 ms against 1.2-3.8 ms, with the same codes
(kernels/tsvq.py has the measurements' context; bench/fit_profile.py the model's). A whole
level's Lloyd iterations are one call (:func:`grow_level`): the numpy steps around these
loops, some 35 small calls an iteration, had become half of the fit's time. Grown that way,
90 HDM05 trees (10 part features, 3 seeds, every 4th and 8th frame) and 200 synthetic ones
(ties, duplicates, reseeds, scales from 1e-6 to 1e6) came out equal to the numpy level's in
every centroid, count and plane, in 0.48 s against 1.07 s for the HDM05 ones.

One dot product, :func:`_dot`, is every decision the fit and the encoder make: the fit's
sides (:func:`plane_sides`) and the descent (:func:`descend`) call it, so a tree's training
vectors get exactly the codes the encoder gives them (tests compare, ties included). It is
compiled with ``reassoc`` and ``contract`` only: the sum may be vectorized and fused, but
NaN and inf keep their IEEE meaning, which the encoder's finiteness check reads.

Compiled on first use and cached beside this file (numba's ``cache=True``; a read-only
install falls back to the user's cache folder): once per install, about 4 s for the fit's
kernels and 0.7 s for the descent (1.4 s for the similarity sweep, 0.2 s for the vote
tally), 10-30 ms per process after. ``nogil``: DuckDB's threads run the encoding UDF side
by side.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "descend",
    "grow_level",
    "move_vectors",
    "node_spread",
    "plane_sides",
    "sibling_planes",
    "sibling_planes_of",
]

# The dot product may be reassociated (vectorized) and fused; no flag that assumes finite
# values (nnan, ninf), so a NaN row still yields a NaN dot.
_FASTMATH = {"reassoc", "contract"}
_JIT = {"nogil": True, "cache": True, "boundscheck": False}


@numba.njit(fastmath=_FASTMATH, inline="always", **_JIT)
def _dot(x, w):
    """``x . w`` of two float32 vectors, in float32."""
    s = np.float32(0.0)
    for j in range(x.shape[0]):
        s += x[j] * w[j]
    return s


@numba.njit(fastmath=_FASTMATH, **_JIT)
def plane_sides(xc, W, t, node, out):
    """``out[r] = xc[r] . W[node[r]] > t[node[r]]`` (1 or 0) for every row of the centred
    vectors ``xc`` (n, d) float32; returns True when a dot is NaN or inf."""
    bad = False
    for r in range(xc.shape[0]):
        k = node[r]
        s = _dot(xc[r], W[k])
        out[r] = 1 if s > t[k] else 0
        bad |= not np.isfinite(s)
    return bad


@numba.njit(fastmath=_FASTMATH, **_JIT)
def descend(X, root, W, t, level, codes):
    """Greedy codes at ``level`` of the rows of ``X`` (n, d) float32 into ``codes`` (n,):
    ``W`` (2**level - 1, d) and ``t`` are the planes in heap order (level ``l``'s node ``i``
    is row ``2**l - 1 + i``), relative to ``root``. Returns True when a first-level dot is
    NaN or inf (a row that is not finite, or beyond float32 range).

    Four rows descend together: their dot products are independent, so the core overlaps
    them (2x the speed of one row at a time on HDM05's parts)."""
    n, d = X.shape
    xc = np.zeros((4, d), dtype=np.float32)
    c = np.zeros(4, dtype=np.int64)
    bad = False
    for r0 in range(0, n, 4):
        m = min(4, n - r0)
        for q in range(m):
            for j in range(d):
                xc[q, j] = X[r0 + q, j] - root[j]
        c[:] = 0
        for lvl in range(level):
            base = (1 << lvl) - 1
            for q in range(4):
                k = base + c[q]
                s = _dot(xc[q], W[k])
                if lvl == 0 and q < m:
                    bad |= not np.isfinite(s)
                c[q] = 2 * c[q] + (1 if s > t[k] else 0)
        for q in range(m):
            codes[r0 + q] = c[q]
    return bad


@numba.njit(**_JIT)
def move_vectors(bit, new_bit, node, X, n1, S1, Q1):
    """Move the rows of ``X`` whose side changed from ``bit`` to ``new_bit``, updating the
    count ``n1``, sum ``S1`` and sum of squares ``Q1`` (float64) of each node's ``2i+1``
    child. In place; returns how many rows moved."""
    moved = 0
    for r in range(X.shape[0]):
        if new_bit[r] == bit[r]:
            continue
        k = node[r]
        sign = 1.0 if new_bit[r] else -1.0
        n1[k] += 1 if new_bit[r] else -1
        for j in range(X.shape[1]):
            x = np.float64(X[r, j])
            S1[k, j] += sign * x
            Q1[k, j] += sign * (x * x)
        bit[r] = new_bit[r]
        moved += 1
    return moved


@numba.njit(**_JIT)
def node_spread(X, node, n_nodes):
    """Largest per-dimension range (max - min) of each node's rows of ``X``, (n_nodes,)
    float64; 0 for an empty node."""
    d = X.shape[1]
    lo = np.full((n_nodes, d), np.inf)
    hi = np.full((n_nodes, d), -np.inf)
    for r in range(X.shape[0]):
        k = node[r]
        for j in range(d):
            x = np.float64(X[r, j])
            lo[k, j] = min(lo[k, j], x)
            hi[k, j] = max(hi[k, j], x)
    out = np.zeros(n_nodes)
    for k in range(n_nodes):
        for j in range(d):
            out[k] = max(out[k], hi[k, j] - lo[k, j])
    return out


# --- the fit's levels -------------------------------------------------------------------
# Float64 arithmetic in a fixed order and without fastmath: what numpy's elementwise steps
# computed before, with the sums over a row (a plane's threshold, a node's squared sum) taken
# left to right rather than in einsum's order. On HDM05 the trees are the numpy fit's
# (kernels/tsvq.py says how that was checked).

_SPLIT_FACTOR = 1e-2  # a split moves each child by this many standard deviations ...
_SPLIT_FLOOR = 1e-6  # ... plus this, so that a node of constant rows still splits apart


@numba.njit(**_JIT)
def sibling_planes(children, origin, w, t):
    """The decision planes of the sibling pairs of ``children`` (2K, d), float32 or float64:
    ``x`` goes to child ``2i+1`` iff ``(x - origin) . w[i] > t[i]``, with ``w = b - a`` and
    ``t = ((a + b) / 2 - origin) . w`` for siblings ``a, b`` (the perpendicular bisector
    without the difference of two large squared norms). In float64, stored as float32 into
    ``w`` (K, d) and ``t`` (K,)."""
    for i in range(children.shape[0] // 2):
        s = 0.0
        for j in range(children.shape[1]):
            a = np.float64(children[2 * i, j]) - origin[j]
            b = np.float64(children[2 * i + 1, j]) - origin[j]
            wj = b - a
            w[i, j] = np.float32(wj)
            s += (0.5 * (a + b)) * wj
        t[i] = np.float32(s)


def sibling_planes_of(children, origin) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sibling_planes` into new arrays: ``w`` (K, d) and ``t`` (K,) float32 of the
    sibling pairs of ``children`` (2K, d) relative to ``origin`` (d,); the planes the fit's
    last pass used, for the encoder (``TSVQTree``) and ``range_codes``."""
    children = np.ascontiguousarray(children)
    K, d = len(children) // 2, children.shape[1]
    w, t = np.empty((K, d), dtype=np.float32), np.empty(K, dtype=np.float32)
    sibling_planes(children, np.asarray(origin, dtype=np.float64), w, t)
    return w, t


@numba.njit(**_JIT)
def _reseed(children, empty, n0, X, node, mean):
    """Move the empty child of each ``empty`` node onto the node's row of ``X`` farthest from
    the node mean (the first such row on ties), as the other child holds every row."""
    K, d = mean.shape
    best = np.full(K, -1.0)
    arg = np.full(K, -1, dtype=np.int64)
    for r in range(X.shape[0]):
        k = node[r]
        if not empty[k]:
            continue
        dist = 0.0
        for j in range(d):
            diff = np.float64(X[r, j]) - mean[k, j]
            dist += diff * diff
        if dist > best[k]:
            best[k], arg[k] = dist, r
    for k in range(K):
        if empty[k] and arg[k] >= 0:
            side = 0 if n0[k] == 0 else 1
            for j in range(d):
                children[2 * k + side, j] = np.float64(X[arg[k], j])


@numba.njit(**_JIT)
def grow_level(X, Xc, node, parent, cnt, S, Q, origin, signs, n_iter, tol):
    """Split every node of one level and refine each pair of children by Lloyd iterations.

    ``X`` (n, d) float32 are the training vectors, ``Xc`` the same centred on ``origin``
    (d,) float64, ``node`` (n,) each vector's node. ``parent`` (K, d) holds the level's
    float32 codewords; ``cnt`` (K,), ``S`` and ``Q`` (K, d) the count, sum and sum of squares
    of each node's vectors; ``signs`` (K, d) the random signs of the split directions.

    Returns the children (2K, d) float32, each vector's side (n,) int64 under the children's
    float32 planes (what the encoder computes), and the children's count, sum and sum of
    squares. A level stops early when no vector changes side, or when an iteration lowers
    the total squared error by at most ``tol`` times its previous value; an empty child is
    moved onto its sibling's farthest vector (that iteration is not a convergence test).
    """
    n = X.shape[0]
    K, d = parent.shape
    spread = node_spread(X, node, K)
    splittable = (cnt >= 2) & (spread > 0)
    mean = np.empty((K, d))
    children = np.empty((2 * K, d))
    for k in range(K):
        safe = max(cnt[k], 1)
        for j in range(d):
            p = np.float64(parent[k, j])
            m = S[k, j] / safe if cnt[k] > 0 else p
            std = np.sqrt(max(Q[k, j] / safe - m * m, 0.0))
            delta = signs[k, j] * (_SPLIT_FACTOR * std + _SPLIT_FLOOR)
            mean[k, j] = m
            children[2 * k, j] = m - delta if splittable[k] else p
            children[2 * k + 1, j] = m + delta if splittable[k] else p

    # Running statistics of the 2i+1 children; every vector starts on the 2i side.
    bit = np.zeros(n, dtype=np.int64)
    new_bit = np.zeros(n, dtype=np.int64)
    n1 = np.zeros(K, dtype=np.int64)
    S1 = np.zeros((K, d))
    Q1 = np.zeros((K, d))
    w = np.empty((K, d), dtype=np.float32)
    t = np.empty(K, dtype=np.float32)
    total_sq = 0.0
    for k in range(K):
        for j in range(d):
            total_sq += Q[k, j]
    sse_prev = np.inf
    for it in range(n_iter):
        sibling_planes(children, origin, w, t)
        plane_sides(Xc, w, t, node, new_bit)
        moved = move_vectors(bit, new_bit, node, X, n1, S1, Q1)
        if it and not moved:
            break
        n0 = cnt - n1
        empty = np.zeros(K, dtype=np.bool_)
        any_empty = False
        explained = 0.0
        for k in range(K):
            for side in range(2):
                m = n0[k] if side == 0 else n1[k]
                if splittable[k] and m > 0:
                    for j in range(d):
                        sums = S[k, j] - S1[k, j] if side == 0 else S1[k, j]
                        children[2 * k + side, j] = sums / m
            empty[k] = splittable[k] and (n0[k] == 0 or n1[k] == 0)
            any_empty |= empty[k]
            sq0, sq1 = 0.0, 0.0
            for j in range(d):
                s0 = S[k, j] - S1[k, j]
                sq0 += s0 * s0
                sq1 += S1[k, j] * S1[k, j]
            explained += sq0 / max(n0[k], 1) + sq1 / max(n1[k], 1)
        if any_empty:
            _reseed(children, empty, n0, X, node, mean)
            continue
        sse = total_sq - explained
        if np.isfinite(sse_prev) and sse_prev - sse <= tol * sse_prev:
            break
        sse_prev = sse

    out = np.empty((2 * K, d), dtype=np.float32)
    for c in range(2 * K):
        for j in range(d):
            out[c, j] = np.float32(children[c, j])
    sibling_planes(out, origin, w, t)
    plane_sides(Xc, w, t, node, new_bit)
    move_vectors(bit, new_bit, node, X, n1, S1, Q1)
    cnt2 = np.empty(2 * K, dtype=np.int64)
    S2 = np.empty((2 * K, d))
    Q2 = np.empty((2 * K, d))
    for k in range(K):
        cnt2[2 * k], cnt2[2 * k + 1] = cnt[k] - n1[k], n1[k]
        for j in range(d):
            S2[2 * k, j], S2[2 * k + 1, j] = S[k, j] - S1[k, j], S1[k, j]
            Q2[2 * k, j], Q2[2 * k + 1, j] = Q[k, j] - Q1[k, j], Q1[k, j]
    return out, bit, cnt2, S2, Q2
