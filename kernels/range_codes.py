"""Greedy TSVQ codeword counts of many frame ranges of one clip, each range centred on its own
mean, without encoding every range again.

The segmenter scores thousands of candidate ranges of a long clip. A representation with
``center`` subtracts each range's mean pose, so every range has its own vectors and a range
of ``L`` frames used to cost ``L`` greedy encodings (:func:`mocapdb.kernels.tsvq.encode_greedy`);
the candidates overlap, so each frame was encoded some 30 times. Here a greedy decision is
written as a linear test: at node ``k`` with plane ``(w_k, t_k)`` (relative to the root
centroid ``o``) a frame ``x`` of a range with mean ``m`` goes right when
``(x - m - o) . w_k > t_k``, that is when ``z_k(x) - z_k(m) > t_k + o . w_k`` with
``z_k(x) = (x - o) . w_k``. ``z`` for every frame and node is one matrix product
(:func:`project`), and ``z(m)`` is the mean of ``z`` over the range (linearity), a
difference of running sums.

Each (frame, range) pair is then walked down the tree on these precomputed scalars, one
gather per level, instead of a d-dimensional dot product per level: the cost per range is
its length times the depth, with no per-range encoding call. (Bounding ``z(m)`` over the
ranges that hold a frame, to settle most frames once, was tried: the candidate ranges of a
real clip differ so much that 97% of frames stayed undecided.) The result equals encoding
each centred range on its own up to rounding: a decision within ~1e-6 of its plane may
differ (float64 here, float32 in the encoder).

Node order is heap order: level ``l``'s node ``i`` is column ``2**l - 1 + i``.
"""

from __future__ import annotations

import numpy as np

from mocapdb.kernels.tsvq_loops import sibling_planes_of

__all__ = [
    "centred_range_counts",
    "centred_thresholds",
    "greedy_codes",
    "project",
    "range_counts",
    "range_means",
    "tree_planes",
]


def tree_planes(centroids, level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decision planes of a TSVQ tree's first ``level`` levels as ``(x - o) . W > t`` tests.

    Parameters
    ----------
    centroids : sequence of ndarray
        ``centroids[l]`` of shape ``(2**l, d)`` (:attr:`TSVQTree.centroids`).
    level : int
        Levels of decisions, ``1 <= level < len(centroids)``.

    Returns
    -------
    origin : ndarray, shape (d,), float32
        The root centroid ``o``.
    W : ndarray, shape (d, 2**level - 1), float32
        ``w_k = c[2i+1] - c[2i]`` per node in heap order.
    t : ndarray, shape (2**level - 1,), float32
        The threshold on ``(x - o) . w_k`` (the bisector of the two children).
    """
    if not 1 <= level < len(centroids):
        raise ValueError(f"'level' must be in [1, {len(centroids) - 1}] (got {level})")
    # The encoder's own planes (the fit's sibling_planes): float64 relative to the root, then
    # float32 as the encoder keeps them.
    origin = np.asarray(centroids[0][0], dtype=np.float64)
    planes = [sibling_planes_of(centroids[lvl], origin) for lvl in range(1, level + 1)]
    W = np.ascontiguousarray(np.vstack([w for w, _ in planes]).T)
    return origin.astype(np.float32), W, np.concatenate([t for _, t in planes])


def project(X: np.ndarray, origin: np.ndarray, W: np.ndarray, dtype=np.float32) -> np.ndarray:
    """``(X - origin) @ W``, shape (n, 2**level - 1): in float32, the encoder's precision, for
    :func:`greedy_codes`; in float64 for :func:`centred_range_counts`, where a range's mean
    is subtracted from it and float32 would lose the digits the encoder keeps (it centres
    the vectors before the product)."""
    return (np.asarray(X, dtype=dtype) - origin.astype(dtype)) @ W.astype(dtype)


def greedy_codes(Z: np.ndarray, t: np.ndarray, level: int) -> np.ndarray:
    """Greedy codes at ``level`` of frames with projections ``Z`` (n, 2**level - 1), see
    :func:`project`: ``encode_greedy`` of the uncentred vectors, int64 in ``[0, 2**level)``."""
    n, nodes = Z.shape
    flat = np.ravel(Z)
    base = np.arange(n, dtype=np.int64) * nodes
    h = np.zeros(n, dtype=np.int64)
    for _ in range(level):
        # z > t exactly when z - t > 0 (IEEE subtraction is 0 only for equal values): only
        # the nodes each frame reaches are compared, not every node's z - t.
        h = 2 * h + 1 + (flat[base + h] > t[h])
    return h - (2**level - 1)


def range_counts(codes: np.ndarray, starts, ends, bins: int) -> np.ndarray:
    """Codeword counts of the frame ranges ``[starts[r], ends[r])``, shape (m, bins), int64:
    differences of running counts, so any number of ranges costs one pass over the codes."""
    running = np.zeros((len(codes) + 1, bins), dtype=np.int64)
    running[np.arange(1, len(codes) + 1), codes] = 1
    np.cumsum(running, axis=0, out=running)
    return running[np.asarray(ends)] - running[np.asarray(starts)]


def centred_thresholds(origin: np.ndarray, W: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The thresholds on ``z(x) - z(m)`` of a centred range (``t + o . W``), float64; ``o``
    cancels in the difference, so ``z`` may be ``X @ W`` as well as ``(X - o) @ W``."""
    return np.asarray(t, dtype=np.float64) + origin.astype(np.float64) @ W.astype(np.float64)


def range_means(Z: np.ndarray, starts, ends) -> np.ndarray:
    """Mean row of ``Z`` over each range, (m, n_columns), float64, from running sums."""
    starts, ends = np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64)
    running = np.zeros((len(Z) + 1, Z.shape[1]))
    np.cumsum(Z, axis=0, dtype=np.float64, out=running[1:])
    return (running[ends] - running[starts]) / (ends - starts)[:, None].astype(np.float64)


def centred_range_counts(
    frame_sides, range_sides, level: int, starts, ends, *, chunk: int = 1 << 14
) -> list[np.ndarray]:
    """Codeword counts at ``level`` of every frame range, each centred on its own mean, for
    several trees over the same frames (the (frame, range) pairs are built once for all).

    A frame ``x`` of range ``r`` goes right at node ``k`` when ``(x - m_r - o) . w_k > t_k``,
    i.e. when ``z_k(x) - t'_k > z_k(m_r)``: the two sides of that test are the inputs.

    Parameters
    ----------
    frame_sides : sequence of ndarray, shape (n_frames, 2**level - 1) each, float64
        Per tree, ``Z - centred_thresholds(...)`` with ``Z`` the :func:`project` (float64)
        of the clip's uncentred vectors.
    range_sides : sequence of ndarray, shape (m, 2**level - 1) each, float64
        Per tree, :func:`range_means` of ``Z`` (or the same from the caller's running sums).
    level : int
    starts, ends : ndarray of int, shape (m,)
        Range ``r`` is frames ``[starts[r], ends[r])``, ``0 <= starts < ends <= n_frames``.
    chunk : int
        Frame-range pairs walked at a time: small enough that a chunk's arrays stay in the
        cache (16,384 walked 2.4x faster than 1M on a 1,932-frame clip's 60,696 pairs).

    Returns
    -------
    counts : list of ndarray of int64, shape (m, 2**level)
        Per tree, row ``r``: the greedy codes of ``X[a:b] - X[a:b].mean(0)`` per codeword.
    """
    starts, ends = np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64)
    n = len(frame_sides[0]) if len(frame_sides) else 0
    bins = 2**level
    if np.any(starts < 0) or np.any(ends > n) or np.any(ends <= starts):
        raise ValueError(f"ranges must hold at least 1 frame and lie in [0, {n}]")
    sides = [
        (np.ravel(A), np.ravel(np.asarray(zm, dtype=np.float64)))
        for A, zm in zip(frame_sides, range_sides, strict=True)
    ]
    nodes = 2**level - 1
    out = [np.zeros((len(starts), bins), dtype=np.int64) for _ in sides]
    length = ends - starts
    # Ranges in chunks of about ``chunk`` pairs (a longer range is a chunk of its own); each
    # chunk walks its pairs range-major (a range's frames are consecutive: local gathers).
    bounds = np.searchsorted(np.cumsum(length), np.arange(chunk, length.sum(), chunk))
    for rs in np.split(np.arange(len(starts)), np.unique(bounds)):
        if not len(rs):
            continue
        ln = length[rs]
        r = np.repeat(rs, ln)
        f = np.arange(len(r)) - np.repeat(np.cumsum(ln) - ln, ln) + np.repeat(starts[rs], ln)
        fbase, rbase = f * nodes, r * nodes
        key = (r - rs[0]) * bins - (bins - 1)  # the chunk's ranges are consecutive
        g = np.empty(len(r), dtype=np.int64)
        for (A, zm), counts in zip(sides, out, strict=True):
            g[:] = 0
            for _ in range(level):
                right = A[fbase + g] > zm[rbase + g]
                g *= 2
                g += 1
                g += right
            counts[rs[0] : rs[-1] + 1] += np.bincount(key + g, minlength=len(rs) * bins).reshape(
                -1, bins
            )
    return out
