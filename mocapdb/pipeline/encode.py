"""Encoding clips with a stored codebook set: frame_codes, motion_strings, pose_histograms.

Each clip is an :class:`EncodeTask` (its Parquet file, skeleton layout, representation and
the set's trees as a file, by path and sha256) run by :func:`encode_task` on any executor:
features in numpy, then each part's deepest greedy code, the same kernel (and so the same
codes) as the ``tsvq_encode`` SQL function. The driver stages a batch's codes and derives
run lengths and histograms in SQL (window functions, GROUP BY) over the one stored deep
code. Each batch of clips is replaced in one transaction, so a killed encode leaves every
clip either encoded as before or encoded anew.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mocapdb.corpus import Corpus
from mocapdb.errors import CodebookError
from mocapdb.kernels.features import Representation, SkeletonLayout, features
from mocapdb.kernels.tsvq import encode_greedy
from mocapdb.pipeline.codebooks import codebook_set, part_columns
from mocapdb.pipeline.executors import Executor
from mocapdb.pipeline.frames import Layouts, all_clips, clip_subjects
from mocapdb.pipeline.tree_files import export_trees, load_trees

# Clips encoded per transaction: bounds memory, and what a killed encode redoes.
CLIP_BATCH = 64

HISTOGRAM_MAX_LEVEL = 8  # histograms deeper than this are mostly empty bins


@dataclass
class EncodeReport:
    codebook_id: str
    clips: int = 0
    frames: int = 0
    seconds: float = 0.0
    string_levels: list[int] = field(default_factory=list)
    histogram_levels: list[int] = field(default_factory=list)

    def summary(self) -> str:
        return (
            f"codebook {self.codebook_id}: {self.clips} clips, {self.frames:,} frames "
            f"encoded in {self.seconds:.1f} s; strings at levels "
            f"{_span(self.string_levels)}, histograms at levels {_span(self.histogram_levels)}"
        )


def _span(levels) -> str:
    return f"{min(levels)}-{max(levels)}" if levels else "none"


def encode_clips(
    corpus: Corpus,
    codebook_id: str,
    clip_ids=None,
    *,
    string_levels=None,
    histogram_levels=None,
    string_parts=("full",),
    only_new: bool = False,
    progress=None,
    executor: Executor | None = None,
) -> EncodeReport:
    """Encode clips (default: every clip) with a stored codebook set.

    ``string_levels`` defaults to every level of the set, ``histogram_levels`` to
    1..min(depth, 8); motion strings are built for ``string_parts`` (the paper uses the
    full-body codebook). ``only_new`` skips clips that already have codes of this set.
    ``progress`` is called with the number of clips done after each batch. Clips are encoded
    on ``executor`` (default: in this process); the rows are the same on any.
    """
    cb = codebook_set(corpus, codebook_id)
    rep = Representation.parse(cb["representation"])
    depth = cb["depth"]
    string_levels = list(string_levels or range(1, depth + 1))
    histogram_levels = list(histogram_levels or range(1, min(depth, HISTOGRAM_MAX_LEVEL) + 1))
    for lv in string_levels + histogram_levels:
        if not 1 <= lv <= depth:
            raise CodebookError(
                f"levels must be in [1, {depth}] for codebook {codebook_id!r} (got {lv})"
            )
    if clip_ids is None:
        clip_ids = all_clips(corpus)
    if only_new:
        done = set(corpus.q.encode.encoded_clips(codebook_id=codebook_id))
        clip_ids = [c for c in clip_ids if c not in done]
    report = EncodeReport(
        codebook_id, string_levels=string_levels, histogram_levels=histogram_levels
    )
    t0 = time.perf_counter()
    parts = tuple(cb["parts"])
    tasks = _tasks(corpus, codebook_id, clip_ids, rep, parts)
    executor = executor or Executor()
    for batch, codes in executor.map_batches(encode_task, tasks, CLIP_BATCH):
        staged = _stage(batch, codes, parts)
        _write_batch(
            corpus,
            codebook_id,
            depth,
            [t.clip_id for t in batch],
            staged,
            string_levels,
            histogram_levels,
            [p for p in string_parts if p in parts],
        )
        report.clips += len(batch)
        report.frames += staged["_frames"]
        if progress:
            progress(len(batch))
    report.seconds = time.perf_counter() - t0
    return report


@dataclass(frozen=True)
class EncodeTask:
    """One clip to encode, as a worker needs it: paths and small values, no connection."""

    clip_id: str
    frames_path: str  # the clip's Parquet file
    layout: SkeletonLayout
    representation: str
    parts: tuple[str, ...]
    trees: tuple[str, str, str]  # (folder, file, sha256) of the set's trees


def encode_task(task: EncodeTask) -> dict[str, np.ndarray]:
    """part -> (n_frames,) uint32 deepest codes of one clip (a pure function of its task;
    runs in any worker)."""
    trees = load_trees(*task.trees)
    pose = pq.read_table(task.frames_path, columns=["pose"]).column("pose").combine_chunks()
    frames = pose.flatten().to_numpy(zero_copy_only=False).reshape(len(pose), -1)
    X, col_parts = features(frames, task.layout, Representation.parse(task.representation))
    out = {}
    for p in task.parts:
        # float32 as the SQL path sees the staged vectors: the same codes bit for bit.
        V = np.ascontiguousarray(X[:, part_columns(col_parts, p)], dtype=np.float32)
        out[p] = encode_greedy(trees[p], V).astype(np.uint32)
    return out


def _tasks(corpus: Corpus, codebook_id: str, clip_ids, rep, parts) -> list[EncodeTask]:
    if not len(clip_ids):
        return []
    subjects = clip_subjects(corpus, clip_ids)
    files = {r[0]: r[1] for r in corpus.q.corpus.clip_files(clip_ids=list(clip_ids))}
    layouts = Layouts(corpus)
    trees = export_trees(corpus, codebook_id, parts)
    return [
        EncodeTask(
            c,
            str(corpus.frames_dir / files[c]),
            layouts[subjects[c]],
            str(rep),
            parts,
            trees,
        )
        for c in clip_ids
    ]


def _stage(batch: list[EncodeTask], codes: list[dict], parts) -> dict:
    """Per part, an Arrow table (clip_id, frame, code) of the batch's codes."""
    lengths = [len(c[parts[0]]) for c in codes]
    clip_col = pa.DictionaryArray.from_arrays(
        pa.array(np.repeat(np.arange(len(batch), dtype=np.int32), lengths)),
        pa.array([t.clip_id for t in batch]),
    )
    frame_col = pa.array(np.concatenate([np.arange(1, n + 1, dtype=np.int32) for n in lengths]))
    out = {"_frames": int(sum(lengths))}
    for p in parts:
        code = pa.array(np.concatenate([c[p] for c in codes]), pa.uint32())
        out[p] = pa.table({"clip_id": clip_col, "frame": frame_col, "code": code})
    return out


def _write_batch(
    corpus: Corpus, codebook_id, depth, batch, staged, string_levels, histogram_levels, string_parts
):
    ids = pa.table({"clip_id": pa.array(batch)})
    q = corpus.q.encode
    with corpus.staged(staged_clip_ids=ids), corpus.transaction():
        q.delete_codes(codebook_id=codebook_id)
        for part, table in staged.items():
            if part == "_frames":
                continue
            with corpus.staged(staged_codes=table):
                q.insert_staged_codes(codebook_id=codebook_id, part=part, level=depth)
        if string_parts:
            q.insert_strings(codebook_id=codebook_id, levels=string_levels, parts=string_parts)
        q.insert_histograms(codebook_id=codebook_id, levels=histogram_levels)
