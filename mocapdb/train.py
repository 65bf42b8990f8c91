"""Training a model on labelled clips, storing it, and labelling clips with it.

A stored model is: a ``models`` row (method, parameters, classes, training clips, the ids of
its codebook sets), its TSVQ trees as codebook sets in ``codebook_sets`` / ``codebooks``
(so SQL can encode with them), and the fitted estimator pickled beside the database under a
sha256 check (:mod:`mocapdb.artifacts`). Labelling writes ``scores`` (every member's soft
score per class) and ``predictions`` (label, confidence), so a plain DuckDB client can ask
which clips are walks.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import duckdb
import numpy as np
import pyarrow as pa

from mocapdb import artifacts, sqlfiles
from mocapdb.codebooks import store_codebooks
from mocapdb.dataset import load_dataset
from mocapdb.db import one_row, staged, transaction
from mocapdb.errors import ModelError

METHODS = ("improved", "D", "C", "B", "A")
DEFAULT_METHOD = "improved"


def build_estimator(method: str, random_state: int = 0):
    """A fresh, unfitted estimator for ``method``."""
    from mocapdb.models.improved import ImprovedClassifier
    from mocapdb.models.paper import PaperSuite
    from mocapdb.models.ranges import RangeClassifier

    if method == "improved":
        return ImprovedClassifier(random_state=random_state)
    if method == "ranges":  # a model's companion for segmentation (mocapdb.segment)
        return RangeClassifier(random_state=random_state)
    if method in ("A", "B", "C", "D"):
        return PaperSuite(random_state=random_state)
    raise ModelError(f"'method' must be one of {', '.join(METHODS)} (got {method!r})")


def representations_of(est) -> list[str]:
    if hasattr(est, "pose_representation"):
        reps = [est.pose_representation, est.velocity_representation]
        return [r for r in reps if r is not None]
    return [est.representation]


def encoders_of(est) -> dict:
    """name → CodebookEncoder of a fitted estimator (``pose0``, ``pose1``, ``velocity0``...
    for the improved model's codebooks, ``strings`` for the paper suite's)."""
    if not hasattr(est, "encoders_"):
        return {"strings": est.encoder_}
    out, seen = {}, {}
    for stream, enc in est.encoders_:
        k = seen[stream] = seen.get(stream, -1) + 1
        out[f"{stream}{k}"] = enc
    return out


# The paper's settings a Method A/B/C/D model answers with.
PAPER_ANSWER = {"A": "A-SL13", "B": "B-PL06", "C": "C", "D": "D"}


def predict(est, method: str, ds) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """(labels, confidence, {score name: (n, n_classes) soft scores}) for a dataset."""
    labels, confidence, scores, _ = predict_with_vectors(est, method, ds)
    return labels, confidence, scores


def predict_with_vectors(est, method: str, ds):
    """:func:`predict`, plus each clip's ``clip_vectors`` row (the improved model's
    histograms, square-rooted, unit length; None for other methods)."""
    if method == "improved":
        # Vote shares saturate (the winner usually takes all its k-1 contests); the weakest
        # pairwise margin says how close the nearest rival came.
        H = est.transform(ds)
        labels, soft, confidence = est.predict_confidence(ds, histograms=H)
        return labels, confidence, {"improved": soft}, unit_roots(H)
    out = est.predict_scores(ds)
    answer = PAPER_ANSWER[method]
    labels = out.predictions[answer]
    soft = out.scores[answer]
    col = np.searchsorted(out.classes, labels)
    confidence = soft[np.arange(len(labels)), col] / np.maximum(soft.sum(axis=1), 1e-12)
    return labels, confidence, dict(out.scores), None


def unit_roots(H: np.ndarray) -> np.ndarray:
    """Square roots of histogram rows scaled to unit length: their dot product is the
    Hellinger affinity of the histograms (1 = identical)."""
    R = np.sqrt(np.maximum(H, 0.0))
    return R / np.maximum(np.linalg.norm(R, axis=1, keepdims=True), 1e-12)


@dataclass(frozen=True)
class TrainResult:
    model: str
    method: str
    n_clips: int
    classes: list[str]
    fit_seconds: float
    codebook_ids: list[str]


def train_model(
    con: duckdb.DuckDBPyConnection,
    db_path,
    model: str,
    *,
    method=DEFAULT_METHOD,
    labels_source: str | None = None,
    random_state: int = 0,
) -> TrainResult:
    """Fit ``method`` on every labelled clip (of ``labels_source``, or of all sources)."""
    est = build_estimator(method, random_state)
    ds = load_dataset(con, representations_of(est), source=labels_source)
    t0 = time.perf_counter()
    # Inner CV by actor when there are several, so choices generalise to new actors.
    groups = ds.subjects if len(set(ds.subjects)) >= 3 else None
    est.fit(ds, ds.labels, groups=groups)
    fit_seconds = time.perf_counter() - t0
    codebook_ids = []
    for name, enc in encoders_of(est).items():
        cb_id = f"{model}:{name}"
        store_codebooks(
            con,
            {
                "codebook_id": cb_id,
                "representation": enc.representation,
                "parts": list(enc.trees_),
                "depth": max(enc.depths_.values()),
                "n_iter": enc.n_iter,
                "subsample": enc.subsample,
                "random_state": random_state,
                "clips": list(ds.clip_ids),
                "clips_query": None,
                "n_frames": int(sum(len(x) for x in ds.features[enc.representation])),
                "fit_seconds": fit_seconds,
            },
            dict(enc.trees_),
        )
        codebook_ids.append(cb_id)
    file_name, sha = artifacts.save(est, artifacts.models_dir(db_path), model)
    params = {k: _jsonable(v) for k, v in est.get_params().items()}
    model_row = pa.Table.from_pylist(
        [
            {
                "model": model,
                "method": method,
                "labels_source": labels_source,
                "representations": representations_of(est),
                "codebook_ids": codebook_ids,
                "classes": [str(c) for c in est.classes_],
                "training_clips": list(ds.clip_ids),
                "params": json.dumps(params),
                "artifact_file": file_name,
                "artifact_sha256": sha,
                "fit_seconds": fit_seconds,
            }
        ]
    )
    with staged(con, staged_model=model_row), transaction(con):
        sqlfiles.run(con, "models.sql", "replace_model", {"model": model})
    return TrainResult(
        model, method, len(ds), [str(c) for c in est.classes_], fit_seconds, codebook_ids
    )


def model_row(con, model: str) -> dict:
    """A model's ``models`` row as a dict (its estimator not loaded)."""
    row = one_row(con, "SELECT * FROM models WHERE model = ?", [model])
    if row is None:
        known = [r[0] for r in con.execute("SELECT model FROM models ORDER BY 1").fetchall()]
        raise ModelError(
            f"no model {model!r}"
            + (f" (known: {', '.join(known)})" if known else " (run `mocapdb train` first)")
        )
    return row


def load_model(con, db_path, model: str):
    """(models row as a dict, the fitted estimator), the artifact checked by sha256."""
    row = model_row(con, model)
    est = artifacts.load(
        artifacts.models_dir(db_path), row["artifact_file"], row["artifact_sha256"]
    )
    return row, est


@dataclass(frozen=True)
class LabelResult:
    model: str
    n_clips: int
    counts: dict[str, int]


def label_clips(con, db_path, model: str, clip_ids=None, *, batch: int = 128) -> LabelResult:
    """Predict every clip (default: all clips of the corpus) and store scores and predictions."""
    row, est = load_model(con, db_path, model)
    if row["method"] == "ranges":
        base = model.removesuffix(":ranges")
        raise ModelError(
            f"model {model!r} is the range classifier the segmenter uses beside {base!r}; "
            f"label clips with {base!r}"
        )
    if clip_ids is None:
        clip_ids = [r[0] for r in con.execute("SELECT clip_id FROM clips ORDER BY 1").fetchall()]
    counts: dict[str, int] = {}
    for i in range(0, len(clip_ids), batch):
        chunk = list(clip_ids[i : i + batch])
        ds = load_dataset(con, row["representations"], clip_ids=chunk)
        labels, confidence, scores, vectors = predict_with_vectors(est, row["method"], ds)
        classes = [str(c) for c in est.classes_]
        score_rows = {"clip_id": [], "method": [], "label": [], "score": []}
        for name, S in scores.items():
            n, k = S.shape
            score_rows["clip_id"] += np.repeat(ds.clip_ids, k).tolist()
            score_rows["method"] += [name] * (n * k)
            score_rows["label"] += classes * n
            score_rows["score"] += S.ravel().astype(float).tolist()
        predictions = pa.table(
            {
                "clip_id": ds.clip_ids.tolist(),
                "label": [str(v) for v in labels],
                "confidence": np.asarray(confidence, float),
                "vector": pa.array(
                    [None] * len(ds) if vectors is None else list(vectors.astype(np.float32)),
                    type=pa.list_(pa.float32()),
                ),
            }
        )
        with (
            staged(con, staged_scores=pa.table(score_rows), staged_predictions=predictions),
            transaction(con),
        ):
            sqlfiles.run(con, "models.sql", "replace_labels", {"model": model})
        for v in labels:
            counts[str(v)] = counts.get(str(v), 0) + 1
    return LabelResult(model, len(clip_ids), dict(sorted(counts.items())))


def _jsonable(v):
    if isinstance(v, tuple | list):
        return [_jsonable(x) for x in v]
    if isinstance(v, int | float | str | bool) or v is None:
        return v
    return repr(v)
