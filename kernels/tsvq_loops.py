"""The TSVQ fit's and descent's inner loops, compiled (numba).

Both are a d-dimensional dot product per vector and level, which numpy can only write as a
gather of each vector's plane row followed by a row-wise ``einsum``, with temporaries of the
whole block at every step. On HDM05's part features (11,185 x 12-63 float32 rows per tree,
depth 7, 5 Lloyd iterations) the numpy fit took 12-44 ms a tree and these loops 6-16 ms, with
the same trees; the descent of 44,740 frames 3.7-14.7 ms against 1.2-3.8 ms, with the same codes
(kernels/tsvq.py has the measurements' context; bench/fit_profile.py the model's).

One dot product, :func:`_dot`, is every decision the fit and the encoder make: the fit's
sides (:func:`plane_sides`) and the descent (:func:`descend`) call it, so a tree's training
vectors get exactly the codes the encoder gives them (tests compare, ties included). It is
compiled with ``reassoc`` and ``contract`` only: the sum may be vectorized and fused, but
NaN and inf keep their IEEE meaning, which the encoder's finiteness check reads.

Compiled on first use and cached beside this file (numba's ``cache=True``; a read-only
install falls back to the user's cache folder): about 3 s once per install, 10-30 ms per
process after. ``nogil``: DuckDB's threads run the encoding UDF side by side.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["descend", "move_vectors", "node_spread", "plane_sides"]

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
