"""Segmenting long clips with a stored model and its range classifier (``<model>:ranges``)
into the ``segments`` table; the search itself is :mod:`mocapdb.models.segmentation`.

Each clip is a :class:`SegmentTask` (its Parquet file, layout, frame rate and the models'
artefacts by path) run by :func:`segment_task` on any executor
(:mod:`mocapdb.pipeline.executors`); the driver commits every few clips.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from mocapdb import artifacts
from mocapdb.corpus import Corpus
from mocapdb.errors import ModelError
from mocapdb.kernels.features import SkeletonLayout
from mocapdb.models.segmentation import Segment, ranges_model, segment_frames
from mocapdb.pipeline.executors import Executor
from mocapdb.pipeline.frames import Layouts, clip_subjects, read_pose_file
from mocapdb.pipeline.train import (
    FitTask,
    base_of,
    base_representation,
    clips_of_other_rigs,
    model_row,
    plan_training,
    train_model,
    unreadable_note,
)

__all__ = [
    "SegmentTask",
    "plan_ranges",
    "ranges_model",
    "segment_clips",
    "segment_task",
    "train_ranges",
]


def train_ranges(corpus: Corpus, model: str, random_state: int = 0):
    """Fit and store ``<model>:ranges`` on the labelled clips the model was trained on, on
    the model's kind of representation."""
    return train_model(
        corpus,
        ranges_model(model),
        method="ranges",
        labels_source=corpus.q.models.model_labels_source(model=model),
        random_state=random_state,
        representation=base_representation(model_row(corpus, model)),
    )


def plan_ranges(corpus: Corpus, model: str, planned: FitTask, random_state: int = 0) -> FitTask:
    """:func:`train_ranges`' fit, planned beside the model's own (``planned``, not yet
    fitted or stored): the same labelled clips, the same kind of representation."""
    return plan_training(
        corpus,
        ranges_model(model),
        "ranges",
        planned.labels_source,
        random_state,
        base_of(planned.data.representations),
    )


@dataclass(frozen=True)
class SegmentTask:
    """One clip to segment, as a worker needs it: paths and small values, no connection."""

    clip_id: str
    frames_path: str  # the clip's Parquet file
    layout: SkeletonLayout
    fps: float
    method: str
    models_dir: str
    model: tuple[str, str]  # (artefact file, sha256)
    ranger: tuple[str, str]


def segment_task(task: SegmentTask) -> list[Segment]:
    """Segment one clip (a pure function of its task; runs in any worker)."""
    est = _artefact(task.models_dir, *task.model)
    ranger = _artefact(task.models_dir, *task.ranger)
    frames = read_pose_file(task.frames_path)
    return segment_frames(est, task.method, ranger, frames, task.layout, task.fps)


@functools.lru_cache(maxsize=4)
def _artefact(folder: str, file_name: str, sha256: str):
    # Loaded once per worker process, checked by its sha256 like every load.
    return artifacts.load(Path(folder), file_name, sha256)


def segment_clips(
    corpus: Corpus,
    model: str,
    clip_ids,
    *,
    executor: Executor | None = None,
    progress=None,
    batch: int = 8,
) -> int:
    """Segment clips with a stored model and its range classifier into the ``segments``
    table, ``batch`` clips per transaction (a killed run keeps what it committed); return
    the rows written. The clips run on ``executor`` (default: in this process)."""
    clip_ids = list(clip_ids)
    row = model_row(corpus, model)
    other = clips_of_other_rigs(corpus, model, clip_ids)
    if other:
        note = unreadable_note(other, row["representations"])
        raise ModelError(f"model {model!r} cannot segment {note}")
    ranges = model_row(corpus, ranges_model(model))
    subjects = clip_subjects(corpus, clip_ids)
    info = {r[0]: r for r in corpus.q.corpus.clip_files(clip_ids=list(clip_ids))}
    layouts = Layouts(corpus)
    # Longest first: a clip is one task of seconds, and a long clip started last would run
    # alone at the end while the other workers idle.
    clip_ids = sorted(clip_ids, key=lambda c: -info[c][3])
    tasks = [
        SegmentTask(
            clip,
            str(corpus.frames_dir / info[clip][1]),
            layouts[subjects[clip]],
            float(info[clip][2]),
            row["method"],
            str(corpus.models_dir),
            (row["artifact_file"], row["artifact_sha256"]),
            (ranges["artifact_file"], ranges["artifact_sha256"]),
        )
        for clip in clip_ids
    ]
    executor = executor or Executor()
    corpus.release()  # the workers read Parquet files and artefacts, not the database
    written, done = 0, 0
    results = executor.map(segment_task, tasks)
    pending: list[tuple[str, list[Segment]]] = []
    for task, segs in zip(tasks, results, strict=True):
        pending.append((task.clip_id, segs))
        done += 1
        if progress:
            progress(f"segment: {done}/{len(tasks)} clips ({task.clip_id}: {len(segs)} segments)")
        if len(pending) >= batch:
            written += _commit(corpus, model, pending)
            pending = []
    if pending:
        written += _commit(corpus, model, pending)
    return written


def _commit(corpus: Corpus, model: str, done: list[tuple[str, list[Segment]]]) -> int:
    rows = [{"clip_id": clip, **dataclasses.asdict(seg)} for clip, segs in done for seg in segs]
    if rows:
        table = pa.Table.from_pylist(rows)
    else:  # clips with no segment still replace their old ones
        names = ["clip_id", *(f.name for f in dataclasses.fields(Segment))]
        table = pa.table({n: pa.array([], pa.string()) for n in names}).select(["clip_id"])
    clips = pa.table({"clip_id": pa.array([c for c, _ in done], pa.string())})
    with corpus.staged(staged_segments=table, staged_segment_clips=clips), corpus.transaction():
        if rows:
            corpus.q.models.replace_segments(model=model)
        else:
            corpus.q.models.delete_segments(model=model)
    corpus.release()  # readers get in while the next clips are segmented
    return len(rows)
