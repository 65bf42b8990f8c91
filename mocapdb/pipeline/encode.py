"""Encoding clips with a stored codebook set: frame_codes, motion_strings, pose_histograms.

Features are computed per clip in numpy (a pure function of the frames and the skeleton);
the codes come from the ``tsvq_encode`` SQL function over the staged feature vectors; run
lengths and histograms are SQL (window functions, GROUP BY) over the one stored deep code.
Each batch of clips is replaced in one transaction, so a killed encode leaves every clip
either encoded as before or encoded anew.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from mocapdb.corpus import Corpus
from mocapdb.errors import CodebookError
from mocapdb.kernels.features import Representation
from mocapdb.pipeline.codebooks import codebook_set, part_columns
from mocapdb.pipeline.frames import all_clips, iter_clip_features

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
) -> EncodeReport:
    """Encode clips (default: every clip) with a stored codebook set.

    ``string_levels`` defaults to every level of the set, ``histogram_levels`` to
    1..min(depth, 8); motion strings are built for ``string_parts`` (the paper uses the
    full-body codebook). ``only_new`` skips clips that already have codes of this set.
    ``progress`` is called with the number of clips done after each batch.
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
    parts = [p for p in cb["parts"]]
    for i in range(0, len(clip_ids), CLIP_BATCH):
        batch = clip_ids[i : i + CLIP_BATCH]
        staged = _stage(corpus, batch, rep, parts)
        _write_batch(
            corpus,
            codebook_id,
            depth,
            batch,
            staged,
            string_levels,
            histogram_levels,
            [p for p in string_parts if p in parts],
        )
        corpus.release()  # between batches, readers may open the file
        report.clips += len(batch)
        report.frames += staged["_frames"]
        if progress:
            progress(len(batch))
    report.seconds = time.perf_counter() - t0
    return report


def _stage(corpus: Corpus, batch, rep, parts) -> dict:
    """Per part, an Arrow table (clip_id, frame, vector FLOAT[]) of the batch's features."""
    cols = {p: [] for p in parts}
    ids, frames, n = [], [], 0
    for clip_id, X, col_parts in iter_clip_features(corpus, batch, rep):
        ids.append(np.full(X.shape[0], clip_id, dtype=object))
        frames.append(np.arange(1, X.shape[0] + 1, dtype=np.int32))
        for p in parts:
            cols[p].append(X[:, part_columns(col_parts, p)])
        n += X.shape[0]
    clip_col = pa.array(np.concatenate(ids)).dictionary_encode()
    frame_col = pa.array(np.concatenate(frames))
    out = {"_frames": n}
    for p in parts:
        V = np.ascontiguousarray(np.concatenate(cols[p]), dtype=np.float32)
        vec = pa.FixedSizeListArray.from_arrays(pa.array(V.ravel()), V.shape[1])
        out[p] = pa.table({"clip_id": clip_col, "frame": frame_col, "vector": vec})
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
            with corpus.staged(staged_features=table):
                q.insert_codes(codebook_id=codebook_id, part=part, level=depth)
        if string_parts:
            q.insert_strings(codebook_id=codebook_id, levels=string_levels, parts=string_parts)
        q.insert_histograms(codebook_id=codebook_id, levels=histogram_levels)
