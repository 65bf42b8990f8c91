"""Encoding one clip, as any worker can: its frames from its Parquet file, the codebook set's
trees from their file (by path and sha256), never the DuckDB file.

:func:`encode_task` returns each part's deepest greedy codes (the kernel of the
``tsvq_encode`` SQL function, on the same float32 vectors, so the same codes) and the motion
strings of the requested parts and levels (the runs ``insert_strings`` would derive in SQL,
which was two thirds of a serial encode's time in the driver; here it runs in the workers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocapdb.kernels.features import Representation, SkeletonLayout, features
from mocapdb.kernels.runs import motion_string
from mocapdb.kernels.tsvq import encode_greedy
from mocapdb.pipeline.codebooks import part_columns
from mocapdb.pipeline.frames import read_pose_file
from mocapdb.pipeline.tree_files import load_trees


@dataclass(frozen=True)
class EncodeTask:
    """One clip to encode, as a worker needs it: paths and small values, no connection."""

    clip_id: str
    frames_path: str  # the clip's Parquet file
    layout: SkeletonLayout
    representation: str
    parts: tuple[str, ...]
    trees: tuple[str, str, str]  # (folder, file, sha256) of the set's trees
    depth: int  # the level of the stored codes
    string_parts: tuple[str, ...]
    string_levels: tuple[int, ...]


@dataclass(frozen=True)
class Encoded:
    """One clip's codes: part -> (n_frames,) uint32 codes at ``depth``, and
    (part, level) -> (symbols, run_starts, run_lengths)."""

    codes: dict[str, np.ndarray]
    strings: dict[tuple[str, int], tuple[np.ndarray, np.ndarray, np.ndarray]]

    @property
    def n_frames(self) -> int:
        return len(next(iter(self.codes.values()))) if self.codes else 0


def encode_task(task: EncodeTask) -> Encoded:
    """Codes and motion strings of one clip (a pure function of its task; runs in any
    worker)."""
    trees = load_trees(*task.trees)
    frames = read_pose_file(task.frames_path)
    X, col_parts = features(frames, task.layout, Representation.parse(task.representation))
    codes = {}
    for p in task.parts:
        # float32 as the SQL path sees the staged vectors: the same codes bit for bit.
        V = np.ascontiguousarray(X[:, part_columns(col_parts, p)], dtype=np.float32)
        codes[p] = encode_greedy(trees[p], V).astype(np.uint32)
    strings = {
        (p, lv): motion_string(codes[p], task.depth - lv)
        for p in task.string_parts
        for lv in task.string_levels
    }
    return Encoded(codes, strings)
