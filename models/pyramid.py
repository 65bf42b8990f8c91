"""Histogram pyramids from greedy TSVQ codes: every level from one count of the deepest.

Greedy codes have the prefix property (a level-``l`` code is the deepest code shifted right),
so a clip's codeword shares at every level are sums of adjacent bins of its deepest-level
shares: one ``bincount`` per (codebook, part) gives the whole pyramid.
"""

from __future__ import annotations

import numpy as np

from mocapdb.models.clips import BODY_PARTS

__all__ = ["coarsen", "deep_shares", "pyramid"]


def pyramid(deep, levels) -> np.ndarray:
    """The pyramid at ``levels`` of every codebook's per-part deepest shares in ``deep`` (a
    list of dicts part -> (n_clips, 2**depth)), concatenated: part after part, level after
    level, codebook after codebook (the column order of
    :func:`mocapdb.models.codebook_encoder.histograms` per level), shape (n_clips, n_columns).

    Every (codebook, part) block of one depth is halved level by level in one stacked array:
    a handful of array operations per call rather than one small sum per block and level
    (720 of them in a fit; they were 5% of its time)."""
    blocks = [shares[part] for shares in deep for part in BODY_PARTS]
    if not blocks or len({b.shape[1] for b in blocks}) > 1:  # none, or trees of other depths
        return np.hstack(
            [coarsen(shares[part], L) for shares in deep for L in levels for part in BODY_PARTS]
        )
    n, P = len(blocks[0]), len(BODY_PARTS)
    x = np.stack(blocks, axis=1)  # (n_clips, n_codebooks * P, 2**depth)
    at = {}
    for L in sorted(set(levels), reverse=True):  # each level from the one above it
        x = at[L] = coarsen(x, L)
    return np.hstack(
        [at[L][:, c * P : (c + 1) * P].reshape(n, -1) for c in range(len(deep)) for L in levels]
    )


def deep_shares(codes, depth: int) -> np.ndarray:
    """Per-clip shares of each deepest-level codeword, shape (n_clips, 2**depth): row ``i``
    is :func:`histograms` of clip ``i`` at level ``depth`` (0 for a clip with no frames)."""
    bins = 2**depth
    lengths = np.array([len(c) for c in codes], dtype=np.int64)
    if not len(codes):
        return np.zeros((0, bins))
    clip = np.repeat(np.arange(len(codes)), lengths)
    flat = (
        np.concatenate([np.asarray(c, dtype=np.int64) for c in codes])
        if lengths.sum()
        else (np.zeros(0, dtype=np.int64))
    )
    counts = np.bincount(clip * bins + flat, minlength=len(codes) * bins).astype(np.float64)
    return counts.reshape(len(codes), bins) / np.maximum(lengths, 1)[:, None]


def coarsen(shares: np.ndarray, level: int) -> np.ndarray:
    """Shares (or counts) at a shallower ``level``, along the last axis: children ``2i,
    2i+1`` sum into node ``i`` (the greedy codes' prefix property), shape (..., 2**level).
    Halved one level at a time, so the sums are the same from any deeper level."""
    x = shares
    while x.shape[-1] > 2**level:
        x = x[..., 0::2] + x[..., 1::2]
    return x
