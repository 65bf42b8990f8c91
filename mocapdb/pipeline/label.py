"""Labelling clips with a stored model: the ``scores``, ``predictions`` and ``clip_vectors``
tables, so a plain DuckDB client can ask which clips are walks.

``predictions.label`` is the model's decision: one of its classes, or ``'unknown'`` when
the clip is unlike all of them (the improved model's open-set rule); ``best_label`` is the
class it would name anyway, ``confidence`` the calibrated probability that ``best_label`` is
right, and ``novelty`` the score the decision compared with the model's
``novelty_threshold``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from mocapdb.corpus import Corpus
from mocapdb.errors import ModelError
from mocapdb.models.registry import method as method_of
from mocapdb.pipeline.dataset import load_dataset
from mocapdb.pipeline.frames import all_clips
from mocapdb.pipeline.train import load_model


@dataclass(frozen=True)
class LabelResult:
    model: str
    n_clips: int
    counts: dict[str, int]


def label_clips(corpus: Corpus, model: str, clip_ids=None, *, batch: int = 128) -> LabelResult:
    """Predict every clip (default: all clips of the corpus) and store scores and predictions,
    one transaction per ``batch`` clips."""
    row, est = load_model(corpus, model)
    kind = method_of(row["method"])
    if not kind.labels_clips:
        base = model.removesuffix(":ranges")
        raise ModelError(
            f"model {model!r} is the range classifier the segmenter uses beside {base!r}; "
            f"label clips with {base!r}"
        )
    if clip_ids is None:
        clip_ids = all_clips(corpus)
    classes = [str(c) for c in est.classes_]
    counts: dict[str, int] = {}
    for i in range(0, len(clip_ids), batch):
        ds = load_dataset(corpus, row["representations"], clip_ids=list(clip_ids[i : i + batch]))
        corpus.release()  # predicting reads only ``ds``: readers may open the file meanwhile
        p = kind.predict(est, ds)
        with (
            corpus.staged(
                staged_scores=_score_rows(ds.clip_ids, classes, p.scores),
                staged_predictions=_prediction_rows(ds.clip_ids, p),
            ),
            corpus.transaction(),
        ):
            corpus.q.models.replace_labels(model=model)
        for v in p.labels:
            counts[str(v)] = counts.get(str(v), 0) + 1
    return LabelResult(model, len(clip_ids), dict(sorted(counts.items())))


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
