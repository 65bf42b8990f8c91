"""Encoding clips with a stored codebook set: frame_codes, motion_strings, pose_histograms.

Each clip is an :class:`~mocapdb.pipeline.encode_tasks.EncodeTask` (its Parquet file,
skeleton layout, representation and the set's trees as a file, by path and sha256) run by
:func:`~mocapdb.pipeline.encode_tasks.encode_task` on any executor: each part's deepest
greedy code (the kernel of the ``tsvq_encode`` SQL function, so the same codes) and the
motion strings. The driver stages a batch's codes and strings and derives the histograms in
SQL (GROUP BY) over the one stored deep code. Each batch of clips is replaced in one
transaction, so a killed encode leaves every clip either encoded as before or encoded anew.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from mocapdb.corpus import Corpus
from mocapdb.errors import CodebookError
from mocapdb.kernels.features import Representation
from mocapdb.pipeline.codebooks import codebook_set
from mocapdb.pipeline.encode_tasks import Encoded, EncodeTask, encode_task
from mocapdb.pipeline.executors import Executor
from mocapdb.pipeline.frames import Layouts, all_clips, clip_subjects
from mocapdb.pipeline.train import unreadable_clips, unreadable_note
from mocapdb.pipeline.tree_files import export_trees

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
    skipped_note: str = ""  # clips the codebook cannot read: "N clips (...): why"

    def summary(self) -> str:
        return (
            f"codebook {self.codebook_id}: {self.clips} clips, {self.frames:,} frames "
            f"encoded in {self.seconds:.1f} s; strings at levels "
            f"{_span(self.string_levels)}, histograms at levels {_span(self.histogram_levels)}"
            + (f"; skipped: {self.skipped_note}" if self.skipped_note else "")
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
    # Clips of a rig the codebook cannot read are left out, named, instead of failing all.
    reps = [cb["representation"]]
    skipped = unreadable_clips(corpus, reps, cb["clips"], clip_ids, cb.get("pose_layouts"))
    unread = set(skipped)
    clip_ids = [c for c in clip_ids if c not in unread]
    report = EncodeReport(
        codebook_id,
        string_levels=string_levels,
        histogram_levels=histogram_levels,
        skipped_note=unreadable_note(skipped, reps) if skipped else "",
    )
    t0 = time.perf_counter()
    parts = tuple(cb["parts"])
    strings = (tuple(p for p in string_parts if p in parts), tuple(string_levels))
    tasks = _tasks(corpus, codebook_id, clip_ids, rep, parts, depth, strings)
    executor = executor or Executor()
    corpus.release()  # workers read Parquet files and the tree file: readers may get in
    for batch, encoded in executor.map_batches(encode_task, tasks, CLIP_BATCH):
        ids = [t.clip_id for t in batch]
        _write_batch(corpus, codebook_id, depth, ids, encoded, parts, histogram_levels)
        corpus.release()  # readers may open the file while the next batch is encoded
        report.clips += len(batch)
        report.frames += sum(e.n_frames for e in encoded)
        if progress:
            progress(len(batch))
    report.seconds = time.perf_counter() - t0
    return report


def _tasks(corpus: Corpus, codebook_id, clip_ids, rep, parts, depth, strings) -> list[EncodeTask]:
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
            depth,
            *strings,
        )
        for c in clip_ids
    ]


def _codes_table(ids: list[str], encoded: list[Encoded], part: str) -> pa.Table:
    """(clip_id, frame, code) of one part's codes of a batch."""
    lengths = [e.n_frames for e in encoded]
    clip_col = pa.DictionaryArray.from_arrays(
        pa.array(np.repeat(np.arange(len(ids), dtype=np.int32), lengths)), pa.array(ids)
    )
    frames = np.concatenate([np.arange(1, n + 1, dtype=np.int32) for n in lengths])
    code = np.concatenate([e.codes[part] for e in encoded])
    return pa.table({"clip_id": clip_col, "frame": frames, "code": pa.array(code, pa.uint32())})


def _strings_table(ids: list[str], encoded: list[Encoded]) -> pa.Table:
    """(clip_id, part, level, symbols, run_starts, run_lengths) of a batch's strings."""
    keys, cols = [], ([], [], [])
    for clip_id, e in zip(ids, encoded, strict=True):
        for (part, level), runs in e.strings.items():
            keys.append((clip_id, part, level))
            for col, values in zip(cols, runs, strict=True):
                col.append(values)
    offsets = pa.array(np.concatenate(([0], np.cumsum([len(v) for v in cols[0]]))), pa.int32())

    def lists(values, kind):
        flat = np.concatenate(values) if values else np.empty(0)
        return pa.ListArray.from_arrays(offsets, pa.array(flat, kind))

    return pa.table(
        {
            "clip_id": [k[0] for k in keys],
            "part": [k[1] for k in keys],
            "level": pa.array([k[2] for k in keys], pa.int32()),
            "symbols": lists(cols[0], pa.uint32()),
            "run_starts": lists(cols[1], pa.int32()),
            "run_lengths": lists(cols[2], pa.int32()),
        }
    )


def _write_batch(corpus: Corpus, codebook_id, depth, ids, encoded, parts, histogram_levels):
    q = corpus.q.encode
    staged = {"staged_clip_ids": pa.table({"clip_id": pa.array(ids)})}
    if any(e.strings for e in encoded):
        staged["staged_strings"] = _strings_table(ids, encoded)
    with corpus.staged(**staged), corpus.transaction():
        q.delete_codes(codebook_id=codebook_id)
        for part in parts:
            with corpus.staged(staged_codes=_codes_table(ids, encoded, part)):
                q.insert_staged_codes(codebook_id=codebook_id, part=part, level=depth)
        if "staged_strings" in staged:
            q.insert_staged_strings(codebook_id=codebook_id)
        q.insert_histograms(codebook_id=codebook_id, levels=histogram_levels)
