"""The temporal order of a clip as a novelty term: its motion strings against the training
clips'.

The histogram pyramids count codewords and forget their order: a squat and a deposit share
poses, not necessarily their sequence. The paper's motion strings keep it (Sec. III-B: the
codes at one level with runs collapsed) and its suffix-array SRP scores two strings by the
matching runs they share (:func:`mocapdb.kernels.similarity.similarity_matrix`, the query
as ``S1``). The improved model's term is, per clip, the affinity

    ``S[i, j] = mean over (stream, part) of log(1 + SRP(string_i, string_j))``

over the first codebook set's per-part strings (pose and velocity codebooks, 5 parts each),
and the novelty term is ``1 - max S[i, j]`` over the training clips ``j`` of the clip's class
(:func:`mocapdb.models.open_set.nearest_from_affinity`): high when no training clip of that
class moves in the same order. ``log(1 + SRP)`` because SRP spans orders of magnitude (it
grows with the square of the share of matched runs).

The string level is chosen among candidates by the AUROC of the open-set simulation on the
training clips (:mod:`mocapdb.models.improved`), with "no string term" among them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mocapdb.kernels.similarity import similarity_matrix
from mocapdb.models.codebook_encoder import motion_strings

__all__ = ["pack", "string_affinity", "string_sets", "unpack"]


def string_sets(codes: Sequence[dict], depths: Sequence[dict], level: int) -> list[list]:
    """Motion strings at ``level`` of every (encoder, part): one list of per-clip strings per
    pair, in encoder order then part order.

    Parameters
    ----------
    codes : sequence of dict of str to list of ndarray
        Per encoder, :meth:`CodebookEncoder.transform` of the clips (deepest codes).
    depths : sequence of dict of str to int
        Per encoder, its parts' depths (``depths_``).
    level : int
        String level (parts shallower than it give their deepest level).
    """
    return [
        motion_strings(c[part], min(level, d[part]), depth=d[part])
        for c, d in zip(codes, depths, strict=True)
        for part in c
    ]


def string_affinity(queries: Sequence[list], targets: Sequence[list] | None = None) -> np.ndarray:
    """``mean over pairs of log(1 + SRP)`` of every query clip (as ``S1``) against every
    target clip, shape (n_queries, n_targets); ``targets`` omitted: the queries against
    themselves. Both are :func:`string_sets` of the same (encoder, part) pairs."""
    pairs = list(zip(queries, queries if targets is None else targets, strict=True))
    if not pairs:
        raise ValueError("'queries' must hold the strings of at least one (encoder, part)")
    total = None
    for q, t in pairs:
        srp = np.log1p(similarity_matrix(q, q if targets is None else t).srp)
        total = srp if total is None else total + srp
    return total / len(pairs)


def pack(strings: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-clip strings as one int64 array and the (n_clips + 1,) offsets into it (what a
    model stores: arrays, no Python lists of arrays)."""
    lengths = np.array([len(s) for s in strings], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    flat = np.concatenate([np.asarray(s, np.int64) for s in strings]) if len(strings) else []
    return np.asarray(flat, dtype=np.int64), offsets


def unpack(flat: np.ndarray, offsets: np.ndarray) -> list[np.ndarray]:
    """Inverse of :func:`pack`."""
    return [flat[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
