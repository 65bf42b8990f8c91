"""Greedy TSVQ codeword counts of many frame ranges of one clip, each range centred on its own
mean, without encoding every range again.

The segmenter scores thousands of candidate ranges of a long clip. A representation with
``center`` subtracts each range's mean pose, so every range has its own vectors and a range
of ``L`` frames used to cost ``L`` greedy encodings (:func:`mocapdb.kernels.tsvq.encode_greedy`);
the candidates overlap, so each frame was encoded some 30 times. Here a greedy decision is
written as a linear test: at node ``k`` with plane ``(w_k, t_k)`` (relative to the root
centroid ``o``) a frame ``x`` of a range with mean ``m`` goes right when
``(x - m - o) . w_k > t_k``, that is when ``z_k(x) - z_k(m) > c_k`` with ``z_k(x) = x . w_k``
and ``c_k = t_k + o . w_k``. ``z(x)`` for every frame and node is one matrix product, and
``z(m)`` is the mean of ``z`` over the range (linearity), a difference of prefix sums.

Each (frame, range) pair is then walked down the tree on these precomputed scalars, one
gather per level, instead of a d-dimensional dot product per level: the cost per range is
its length times the depth, with no per-range encoding call. (Bounding ``z(m)`` over the
ranges that hold a frame, to settle most frames once, was tried: the candidate ranges of a
real clip differ so much that 97% of frames stayed undecided.) The result equals encoding
each centred range on its own, up to the rounding of decisions within ~1e-6 of a plane
(float64 here, float32 there).

Node order is heap order: level ``l``'s node ``i`` is column ``2**l - 1 + i``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["centred_range_counts", "greedy_codes", "range_counts", "tree_planes"]


def tree_planes(centroids, level: int) -> tuple[np.ndarray, np.ndarray]:
    """Decision planes of a TSVQ tree's first ``level`` levels as ``x . W > c`` tests.

    Parameters
    ----------
    centroids : sequence of ndarray
        ``centroids[l]`` of shape ``(2**l, d)`` (:attr:`TSVQTree.centroids`).
    level : int
        Levels of decisions, ``1 <= level < len(centroids)``.

    Returns
    -------
    W : ndarray, shape (d, 2**level - 1), float64
        ``w_k = c[2i+1] - c[2i]`` per node in heap order.
    c : ndarray, shape (2**level - 1,), float64
        The threshold on ``x . w_k`` (the bisector of the two children).
    """
    if not 1 <= level < len(centroids):
        raise ValueError(f"'level' must be in [1, {len(centroids) - 1}] (got {level})")
    # The encoder's own planes (kernels.tsvq._planes): relative to the root, in float64.
    origin = np.asarray(centroids[0][0], dtype=np.float64)
    ws, cs = [], []
    for lvl in range(1, level + 1):
        ch = np.asarray(centroids[lvl], dtype=np.float64) - origin
        a, b = ch[0::2], ch[1::2]
        w = b - a
        t = np.einsum("ij,ij->i", 0.5 * (a + b), w)
        ws.append(w)
        cs.append(t + (w @ origin))
    return np.vstack(ws).T.copy(), np.concatenate(cs)


def greedy_codes(Z: np.ndarray, c: np.ndarray, level: int) -> np.ndarray:
    """Greedy codes at ``level`` of frames with projections ``Z = X @ W`` (n, 2**level - 1):
    ``encode_greedy`` of the uncentred vectors, int64 in ``[0, 2**level)``."""
    n, nodes = Z.shape
    flat = (Z - c).ravel()
    base = np.arange(n, dtype=np.int64) * nodes
    h = np.zeros(n, dtype=np.int64)
    for _ in range(level):
        h = 2 * h + 1 + (flat[base + h] > 0)
    return h - (2**level - 1)


def range_counts(codes: np.ndarray, starts, ends, bins: int) -> np.ndarray:
    """Codeword counts of the frame ranges ``[starts[r], ends[r])``, shape (m, bins), int64:
    differences of running counts, so any number of ranges costs one pass over the codes."""
    running = np.zeros((len(codes) + 1, bins), dtype=np.int64)
    running[np.arange(1, len(codes) + 1), codes] = 1
    np.cumsum(running, axis=0, out=running)
    return running[np.asarray(ends)] - running[np.asarray(starts)]


def centred_range_counts(
    Z: np.ndarray, c: np.ndarray, level: int, starts, ends, *, means=None, chunk: int = 1 << 20
) -> np.ndarray:
    """Codeword counts at ``level`` of every frame range, each centred on its own mean.

    Parameters
    ----------
    Z : ndarray, shape (n_frames, 2**level - 1)
        ``X @ W`` of the clip's uncentred vectors (:func:`tree_planes`).
    c : ndarray, shape (2**level - 1,)
    level : int
    starts, ends : ndarray of int, shape (m,)
        Range ``r`` is frames ``[starts[r], ends[r])``, ``0 <= starts < ends <= n_frames``.
    means : ndarray, shape (m, 2**level - 1), optional
        The ranges' mean ``Z`` rows, if the caller has them (e.g. from running sums it
        keeps); computed here otherwise.
    chunk : int
        Frame-range pairs walked at a time (bounds the memory: ~40 bytes a pair).

    Returns
    -------
    counts : ndarray of int64, shape (m, 2**level)
        Row ``r``: the greedy codes of ``X[a:b] - X[a:b].mean(0)`` counted per codeword.
    """
    starts, ends = np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64)
    n, nodes = Z.shape
    bins = 2**level
    if np.any(starts < 0) or np.any(ends > n) or np.any(ends <= starts):
        raise ValueError(f"ranges must hold at least 1 frame and lie in [0, {n}]")
    if means is None:
        running = np.zeros((n + 1, nodes))
        np.cumsum(Z, axis=0, out=running[1:])
        means = (running[ends] - running[starts]) / (ends - starts)[:, None].astype(np.float64)
    # z(m) of every range is on the other side of the test: z(x) - c > z(m).
    mean = np.asarray(means, dtype=np.float64)
    A = (Z - c).ravel()
    zm = mean.ravel()
    out = np.zeros((len(starts), bins), dtype=np.int64)
    length = ends - starts
    # Ranges in chunks of about ``chunk`` pairs; each chunk walks its pairs range-major
    # (the frames of one range are consecutive, so the gathers stay local).
    bounds = np.searchsorted(np.cumsum(length), np.arange(chunk, length.sum(), chunk))
    for rs in np.split(np.arange(len(starts)), np.unique(bounds)):
        if not len(rs):
            continue
        ln = length[rs]
        r = np.repeat(rs, ln)
        f = np.arange(len(r)) - np.repeat(np.cumsum(ln) - ln, ln) + np.repeat(starts[rs], ln)
        fbase, rbase = f * nodes, r * nodes
        g = np.zeros(len(r), dtype=np.int64)
        for _ in range(level):
            right = A[fbase + g] > zm[rbase + g]
            g *= 2
            g += 1
            g += right
        out += np.bincount(r * bins + g - (bins - 1), minlength=len(starts) * bins).reshape(
            len(starts), bins
        )
    return out
