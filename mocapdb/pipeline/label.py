"""Labelling clips with a stored model: the ``scores``, ``predictions`` and ``clip_vectors``
tables, so a plain DuckDB client can ask which clips are walks.

``predictions.label`` is the model's decision: one of its classes, or ``'unknown'`` when
the clip is unlike all of them (the improved model's open-set rule); ``best_label`` is the
class it would name anyway, ``confidence`` the calibrated probability that ``best_label`` is
right, and ``novelty`` the score the decision compared with the model's
``novelty_threshold``."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from mocapdb import artifacts
from mocapdb.corpus import Corpus
from mocapdb.errors import ModelError
from mocapdb.kernels.features import Representation, SkeletonLayout, features_each
from mocapdb.models.registry import method as method_of
from mocapdb.pipeline.dataset import Dataset
from mocapdb.pipeline.executors import Executor
from mocapdb.pipeline.frames import Layouts, all_clips, clip_subjects, read_pose_file
from mocapdb.pipeline.train import clips_of_other_rigs, model_row, unreadable_note

# Clips per task: a fixed size whatever the executor, so every executor predicts the same
# groups of clips (and so the same bits); several tasks per commit keep workers busy.
CHUNK = 16


@dataclass(frozen=True)
class LabelResult:
    model: str
    n_clips: int
    counts: dict[str, int]
    skipped: list[str] = field(default_factory=list)  # clips the model cannot read
    skipped_note: str = ""  # "N clips (...): why", for a line about them


@dataclass(frozen=True)
class LabelTask:
    """A few clips to label, as a worker needs them: paths and small values, no connection."""

    clip_ids: tuple[str, ...]
    subjects: tuple[str, ...]
    frames_paths: tuple[str, ...]  # each clip's Parquet file
    layouts: tuple[SkeletonLayout, ...]
    representations: tuple[str, ...]
    method: str
    model: tuple[str, str, str, str]  # (models folder, artefact file, sha256, model name)


def label_task(task: LabelTask) -> tuple[pa.Table, pa.Table, list[str]]:
    """(score rows, prediction rows, decided labels) of a few clips: features, then the
    stored model's prediction (a pure function of its task; runs in any worker)."""
    est = _artefact(*task.model)
    kind = method_of(task.method)
    reps = [Representation.parse(r) for r in task.representations]
    feats = {str(r): [] for r in reps}
    parts = {}
    for path, layout in zip(task.frames_paths, task.layouts, strict=True):
        frames = read_pose_file(path)
        for r, (X, p) in zip(reps, features_each(frames, layout, reps), strict=True):
            feats[str(r)].append(X)
            parts.setdefault(str(r), p)
    ids = np.array(task.clip_ids)
    ds = Dataset(ids, np.array(task.subjects), np.array([""] * len(ids)), feats, parts)
    p = kind.predict(est, ds)
    classes = [str(c) for c in est.classes_]
    return _score_rows(ids, classes, p.scores), _prediction_rows(ids, p), [str(v) for v in p.labels]


@functools.lru_cache(maxsize=4)
def _artefact(folder: str, file_name: str, sha256: str, model: str | None = None):
    # Loaded once per worker process, checked by its sha256 like every load.
    return artifacts.load(Path(folder), file_name, sha256, model=model)


def label_clips(
    corpus: Corpus,
    model: str,
    clip_ids=None,
    *,
    batch: int = 128,
    executor: Executor | None = None,
) -> LabelResult:
    """Predict every clip (default: all clips of the corpus) and store scores and predictions,
    one transaction per ``batch`` clips. Clips are labelled on ``executor`` (default: in
    this process), ``CHUNK`` clips per task; the rows are the same on any."""
    row = model_row(corpus, model)
    kind = method_of(row["method"])
    if not kind.labels_clips:
        base = model.removesuffix(":ranges")
        raise ModelError(
            f"model {model!r} is the range classifier the segmenter uses beside {base!r}; "
            f"label clips with {base!r}"
        )
    artefact = (str(corpus.models_dir), row["artifact_file"], row["artifact_sha256"], model)
    _artefact(*artefact)  # a bad artefact fails here, once, before any task is sent
    if clip_ids is None:
        clip_ids = all_clips(corpus)
    # A clip of a rig the model cannot read is left out (and named), not mislabelled, and
    # does not stop the others.
    skipped = clips_of_other_rigs(corpus, model, clip_ids)
    unread = set(skipped)
    clip_ids = [c for c in clip_ids if c not in unread]
    tasks = _tasks(corpus, clip_ids, row, artefact)
    executor = executor or Executor()
    counts: dict[str, int] = {}
    corpus.release()  # workers read Parquet files and the artefact: readers may get in
    for _, results in executor.map_batches(label_task, tasks, max(1, batch // CHUNK)):
        with (
            corpus.staged(
                staged_scores=pa.concat_tables([r[0] for r in results]),
                staged_predictions=pa.concat_tables([r[1] for r in results]),
            ),
            corpus.transaction(),
        ):
            corpus.q.models.replace_labels(model=model)
        corpus.release()
        for r in results:
            for v in r[2]:
                counts[v] = counts.get(v, 0) + 1
    note = unreadable_note(skipped, row["representations"]) if skipped else ""
    return LabelResult(model, len(clip_ids), dict(sorted(counts.items())), skipped, note)


def _tasks(corpus: Corpus, clip_ids: list[str], row: dict, artefact) -> list[LabelTask]:
    if not clip_ids:
        return []
    subjects = clip_subjects(corpus, clip_ids)
    files = {r[0]: r[1] for r in corpus.q.corpus.clip_files(clip_ids=clip_ids)}
    layouts = Layouts(corpus)
    reps = tuple(row["representations"])
    tasks = []
    for i in range(0, len(clip_ids), CHUNK):
        chunk = clip_ids[i : i + CHUNK]
        tasks.append(
            LabelTask(
                tuple(chunk),
                tuple(subjects[c] for c in chunk),
                tuple(str(corpus.frames_dir / files[c]) for c in chunk),
                tuple(layouts[subjects[c]] for c in chunk),
                reps,
                row["method"],
                artefact,
            )
        )
    return tasks


def _score_rows(clip_ids: np.ndarray, classes: list[str], scores: dict) -> pa.Table:
    parts = []
    for name, S in scores.items():
        n, k = S.shape
        parts.append(
            pa.table(
                {
                    "clip_id": np.repeat(clip_ids, k).astype(str),
                    "method": np.full(n * k, name),
                    "label": np.tile(np.asarray(classes), n),
                    "score": S.ravel().astype(float),
                }
            )
        )
    return pa.concat_tables(parts)


def _prediction_rows(clip_ids: np.ndarray, p) -> pa.Table:
    n = len(clip_ids)
    return pa.table(
        {
            "clip_id": clip_ids.astype(str),
            "label": [str(v) for v in p.labels],
            "best_label": [str(v) for v in p.best],
            "confidence": np.asarray(p.confidence, float),
            "novelty": pa.array(
                [None] * n if p.novelty is None else [_finite(v) for v in p.novelty],
                type=pa.float64(),
            ),
            "vector": pa.array(
                [None] * n if p.vectors is None else list(p.vectors.astype(np.float32)),
                type=pa.list_(pa.float32()),
            ),
        }
    )


def _finite(v) -> float | None:
    return float(v) if np.isfinite(v) else None
