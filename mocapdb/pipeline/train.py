"""Training a model on labelled clips and storing it; reading a stored model back.

A stored model is: a ``models`` row (method, parameters, classes, training clips, the ids of
its codebook sets), its TSVQ trees as codebook sets in ``codebook_sets`` / ``codebooks``
(so SQL can encode with them), and the fitted estimator in the database's models folder
as a skops archive under a sha256 check (:mod:`mocapdb.artifacts`; never a pickle). The row
also shows what the model learnt about its own reliability on its training clips: the
open-set threshold and the calibration map. What a method can do is asked of
:mod:`mocapdb.models.registry`.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass

import pyarrow as pa

from mocapdb import artifacts
from mocapdb.corpus import Corpus
from mocapdb.errors import ModelError, known_or_hint
from mocapdb.kernels.portable import JOINTS as PORTABLE_JOINTS
from mocapdb.models.registry import DEFAULT_METHOD
from mocapdb.models.registry import method as method_of
from mocapdb.pipeline.codebooks import parse_representation, store_codebooks
from mocapdb.pipeline.dataset import labelled_clips, load_dataset
from mocapdb.pipeline.frames import Layouts, clip_subjects

# Model names become file names and codebook ids: no path separators, no leading dot.
_MODEL_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.:+-]{0,127}$")

__all__ = [
    "DEFAULT_METHOD",
    "TrainResult",
    "check_model_name",
    "load_model",
    "model_row",
    "train_model",
]


def check_model_name(model: str) -> str:
    if not _MODEL_NAME.match(model or "") or ".." in model:
        raise ModelError(
            f"'model' must be 1-128 letters, digits or _ . : + - , not starting with . or - "
            f"and without '..' (got {model!r})"
        )
    return model


@dataclass(frozen=True)
class TrainResult:
    model: str
    method: str
    n_clips: int
    classes: list[str]
    fit_seconds: float
    codebook_ids: list[str]


def train_model(
    corpus: Corpus,
    model: str,
    *,
    method: str = DEFAULT_METHOD,
    labels_source: str | None = None,
    random_state: int = 0,
    representation: str | None = None,
) -> TrainResult:
    """Fit ``method`` on every labelled clip (of ``labels_source``, or of all sources);
    ``representation`` (e.g. ``"portable"``: any rig) replaces the method's default
    features."""
    check_model_name(model)
    try:
        kind = method_of(method)
    except ValueError as e:
        raise ModelError(str(e)) from e
    if representation is not None:
        parse_representation(representation)
    est = kind.build(random_state, representation)
    if getattr(est, "novelty_view", None) is not None and not _rigged(corpus, labels_source):
        est.set_params(novelty_view=None)  # the second view poses every training skeleton
    ds = load_dataset(corpus, kind.representations(est), source=labels_source)
    classes = sorted(set(ds.labels.tolist()))
    if len(classes) < 2:
        raise ModelError(
            f"training needs clips of at least 2 classes; the labels"
            f"{'' if labels_source is None else f' of source {labels_source!r}'} have "
            f"{len(classes)} ({', '.join(classes) or 'none'})"
        )
    # load_dataset released the database: the fit reads only ``ds``.
    t0 = time.perf_counter()
    # Inner CV by actor when there are several, so choices generalise to new actors.
    groups = ds.subjects if len(set(ds.subjects)) >= 3 else None
    est.fit(ds, ds.labels, groups=groups)
    fit_seconds = time.perf_counter() - t0
    # The file first: writing it takes a second or two, with the database left to readers.
    file_name, sha = artifacts.save(est, corpus.models_dir, model)
    codebook_ids = _store_encoders(corpus, model, kind, est, ds, random_state, fit_seconds)
    params = {k: _jsonable(v) for k, v in est.get_params().items()}
    trust = kind.trust(est)
    model_row = pa.Table.from_pylist(
        [
            {
                "model": model,
                "method": method,
                "labels_source": labels_source,
                "representations": kind.representations(est),
                "codebook_ids": codebook_ids,
                "classes": [str(c) for c in est.classes_],
                "training_clips": list(ds.clip_ids),
                "params": json.dumps(params),
                "artifact_file": file_name,
                "artifact_sha256": sha,
                "fit_seconds": fit_seconds,
                "novelty_threshold": trust["novelty_threshold"],
                "calibration": None
                if trust["calibration"] is None
                else json.dumps(trust["calibration"]),
            }
        ]
    )
    old = corpus.q.models.model_row(model=model)
    with corpus.staged(staged_model=model_row), corpus.transaction():
        corpus.q.models.replace_model(model=model)
    if old is not None and old["artifact_file"] != file_name:
        artifacts.remove(corpus.models_dir, old["artifact_file"])  # the re-trained one
    return TrainResult(
        model, method, len(ds), [str(c) for c in est.classes_], fit_seconds, codebook_ids
    )


def _store_encoders(corpus, model, kind, est, ds, random_state, fit_seconds) -> list[str]:
    """The estimator's TSVQ trees as codebook sets ``<model>:<name>``; their ids."""
    ids = []
    for name, enc in kind.encoders(est).items():
        cb_id = f"{model}:{name}"
        row = {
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
        }
        store_codebooks(corpus, row, dict(enc.trees_))
        ids.append(cb_id)
    return ids


def _rigged(corpus: Corpus, labels_source: str | None) -> bool:
    """Whether every skeleton of the training clips has a rig with every joint the portable
    features (the improved model's second view) pose."""
    ids = [c for c, _ in labelled_clips(corpus, labels_source)]
    layouts = Layouts(corpus)
    return all(
        layouts[s].rig is not None and set(PORTABLE_JOINTS) <= {j for j, _ in layouts[s].joint_map}
        for s in set(clip_subjects(corpus, ids).values())
    )


def base_representation(row: dict) -> str | None:
    """``"portable"`` for a model trained on the portable representation (its companions,
    the range classifier and the string codebook, follow it), None for the defaults."""
    reps = row["representations"]
    return "portable" if reps and all(r.startswith("portable") for r in reps) else None


def clips_of_other_rigs(corpus: Corpus, model: str, clip_ids=None) -> list[str]:
    """Clips (of ``clip_ids``, default every clip) whose pose layout none of the model's
    training clips has (a BVH rig beside AMC training clips), sorted: features per bone
    mean nothing to a model trained on other bones. None for a portable model, which
    reads every rig."""
    if base_representation(model_row(corpus, model)) == "portable":
        return []
    layout = dict(corpus.q.job.clip_layouts())
    trained = layouts_of(corpus, corpus.q.job.training_clips(model=model), layout)
    wanted = layout if clip_ids is None else set(clip_ids)
    return sorted(c for c in wanted if c in layout and layout[c] not in trained)


def layouts_of(corpus: Corpus, clip_ids, layout: dict | None = None) -> set[str]:
    """The pose layouts (``clip_layouts`` keys) of the skeletons of ``clip_ids``."""
    layout = dict(corpus.q.job.clip_layouts()) if layout is None else layout
    return {layout[c] for c in clip_ids if c in layout}


def model_row(corpus: Corpus, model: str) -> dict:
    """A model's ``models`` row as a dict (its estimator not loaded)."""
    row = corpus.q.models.model_row(model=model)
    if row is None:
        known = corpus.q.models.model_names()
        raise ModelError(f"no model {model!r}{known_or_hint(known, 'run `mocapdb train` first')}")
    return row


def load_model(corpus: Corpus, model: str):
    """(models row as a dict, the fitted estimator), the artifact checked by sha256."""
    row = model_row(corpus, model)
    est = artifacts.load(
        corpus.models_dir, row["artifact_file"], row["artifact_sha256"], model=model
    )
    return row, est


def _jsonable(v):
    if isinstance(v, tuple | list):
        return [_jsonable(x) for x in v]
    if isinstance(v, int | float | str | bool) or v is None:
        return v
    return repr(v)
