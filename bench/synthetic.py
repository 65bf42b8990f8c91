"""Synthetic motion strings for the kernel benchmarks: mosaics of shared prototypes."""

from __future__ import annotations

import numpy as np


def chunk_mosaic(protos, length: int, own: int, rng, *, pad: int, noise: float, draw):
    """A string made of 5-40 symbol chunks of prototype ``own`` (80% of chunks) or of any
    other, at least ``length + pad`` symbols long, with a ``noise`` share of its symbols
    replaced by ``draw(count)``: motions of one class share long runs, others share some."""
    parts, total = [], 0
    while total < length + pad:
        proto = protos[own] if rng.random() < 0.8 else protos[int(rng.integers(len(protos)))]
        size = int(rng.integers(5, 41))
        start = int(rng.integers(0, proto.size - size))
        parts.append(proto[start : start + size])
        total += size
    s = np.concatenate(parts)
    hit = rng.random(s.size) < noise
    s[hit] = draw(int(hit.sum()))
    return s
