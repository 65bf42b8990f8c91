"""Motion strings: a clip's per-frame codes with runs of equal codes collapsed.

The SQL of ``sql/encode.sql`` (``insert_strings``, window functions over ``frame_codes``)
defines the same strings; this is its numpy form for the encode tasks, which run in workers
and hand the driver finished strings.
"""

from __future__ import annotations

import numpy as np


def motion_string(codes: np.ndarray, shift: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collapse runs of equal ``codes >> shift`` (the code ``shift`` levels up the tree).

    Parameters
    ----------
    codes : ndarray of uint32, shape (n_frames,)
        The deepest code of each frame, frames in order.
    shift : int
        Levels above the codes' own (``depth - level``).

    Returns
    -------
    symbols : ndarray of uint32, shape (n_runs,)
    run_starts : ndarray of int32, shape (n_runs,)
        The 1-based frame each run starts at.
    run_lengths : ndarray of int32, shape (n_runs,)

    Examples
    --------
    >>> [a.tolist() for a in motion_string(np.array([4, 5, 5, 2], np.uint32), 1)]
    [[2, 1], [1, 4], [3, 1]]
    """
    sym = np.asarray(codes, dtype=np.uint32) >> np.uint32(shift)
    if sym.size == 0:
        empty = np.empty(0, np.int32)
        return sym, empty, empty
    starts = np.flatnonzero(np.concatenate(([True], sym[1:] != sym[:-1])))
    lengths = np.diff(np.append(starts, sym.size))
    return sym[starts], (starts + 1).astype(np.int32), lengths.astype(np.int32)
