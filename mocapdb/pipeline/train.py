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
import time
from dataclasses import dataclass

import pyarrow as pa

from mocapdb import artifacts
from mocapdb.corpus import Corpus
from mocapdb.errors import ModelError, known_or_hint
from mocapdb.kernels.portable import JOINTS as PORTABLE_JOINTS
from mocapdb.models.registry import DEFAULT_METHOD
from mocapdb.models.registry import method as method_of
from mocapdb.pipeline.codebooks import (
    check_name,
    codebook_owner,
    layouts_of,
    parse_representation,
    trained_layouts,
    write_codebooks,
)
from mocapdb.pipeline.dataset import DatasetFiles, dataset_files, labelled_clips
from mocapdb.pipeline.frames import Layouts, clip_subjects
from mocapdb.udfs.tsvq_udf import invalidate

__all__ = [
    "DEFAULT_METHOD",
    "FitTask",
    "Fitted",
    "TrainResult",
    "check_codebooks_free",
    "check_model_name",
    "fit_task",
    "load_model",
    "model_row",
    "plan_training",
    "store_model",
    "train_model",
]


def check_model_name(model: str) -> str:
    return check_name(model, "model", ModelError)


@dataclass(frozen=True)
class TrainResult:
    model: str
    method: str
    n_clips: int
    classes: list[str]
    fit_seconds: float
    codebook_ids: list[str]


@dataclass(frozen=True)
class FitTask:
    """One model to fit, as any worker can: no connection, small picklable values (the
    clips are read from their frames files). :func:`fit_task` runs it."""

    method: str
    labels_source: str | None
    random_state: int
    representation: str | None  # replaces the method's default features
    one_view: bool  # no second view: not every training skeleton has a rig it poses
    data: DatasetFiles

    def estimator(self):
        est = method_of(self.method).build(self.random_state, self.representation)
        if self.one_view:
            est.set_params(novelty_view=None)
        return est


@dataclass(frozen=True)
class Fitted:
    """What :func:`fit_task` returns to the process that stores the model."""

    estimator: object
    fit_seconds: float
    n_frames: dict  # representation -> training frames (the codebook rows record them)


def fit_task(task: FitTask) -> Fitted:
    """Read the training clips and fit (a pure function of its task; runs in any worker)."""
    est = task.estimator()
    ds = task.data.read()
    t0 = time.perf_counter()
    # Inner CV by actor when there are several, so choices generalise to new actors.
    groups = ds.subjects if len(set(ds.subjects)) >= 3 else None
    est.fit(ds, ds.labels, groups=groups)
    n_frames = {r: int(sum(len(x) for x in clips)) for r, clips in ds.features.items()}
    return Fitted(est, time.perf_counter() - t0, n_frames)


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
    task = plan_training(corpus, model, method, labels_source, random_state, representation)
    corpus.release()  # the fit reads only Parquet files
    return store_model(corpus, model, task, fit_task(task))


def plan_training(
    corpus: Corpus,
    model: str,
    method: str = DEFAULT_METHOD,
    labels_source: str | None = None,
    random_state: int = 0,
    representation: str | None = None,
) -> FitTask:
    """What fitting ``model`` needs of the database, checked: the :class:`FitTask`."""
    check_model_name(model)
    try:
        kind = method_of(method)
    except ValueError as e:
        raise ModelError(str(e)) from e
    if representation is not None:
        parse_representation(representation)
    est = kind.build(random_state, representation)
    # Before any fitting: a refusal after minutes of it would waste them.
    check_codebooks_free(corpus, model, [f"{model}:{n}" for n in kind.encoder_names(est)])
    # The second view poses every training skeleton, or is left out.
    one_view = getattr(est, "novelty_view", None) is not None and not _rigged(corpus, labels_source)
    if one_view:
        est.set_params(novelty_view=None)
    data = dataset_files(corpus, kind.representations(est), source=labels_source)
    classes = sorted(set(data.labels))
    if len(classes) < 2:
        raise ModelError(
            f"training needs clips of at least 2 classes; the labels"
            f"{'' if labels_source is None else f' of source {labels_source!r}'} have "
            f"{len(classes)} ({', '.join(classes) or 'none'})"
        )
    return FitTask(method, labels_source, random_state, representation, one_view, data)


def store_model(corpus: Corpus, model: str, task: FitTask, fitted: Fitted) -> TrainResult:
    """Store a fitted model: its artefact file, then its codebook sets and its ``models`` row
    in one transaction (replacing an older model, whose file is then removed)."""
    kind, est = method_of(task.method), fitted.estimator
    layouts = layouts_of(corpus, task.data.clip_ids)  # read before anything is written
    sets = _encoder_sets(model, kind, est, task, fitted)
    for row, _ in sets:
        row["pose_layouts"] = layouts
    codebook_ids = [row["codebook_id"] for row, _ in sets]
    # Checked again on the names the fit gave, where they are written.
    check_codebooks_free(corpus, model, codebook_ids)
    # The file first: writing it takes a second or two, with the database left to readers
    # (the check above reopened it).
    corpus.release()
    file_name, sha = artifacts.save(est, corpus.models_dir, model)
    params = {k: _jsonable(v) for k, v in est.get_params().items()}
    trust = kind.trust(est)
    model_row = pa.Table.from_pylist(
        [
            {
                "model": model,
                "method": task.method,
                "labels_source": task.labels_source,
                "representations": kind.representations(est),
                "codebook_ids": codebook_ids,
                "classes": [str(c) for c in est.classes_],
                "training_clips": list(task.data.clip_ids),
                "pose_layouts": layouts,
                "params": json.dumps(params),
                "artifact_file": file_name,
                "artifact_sha256": sha,
                "fit_seconds": fitted.fit_seconds,
                "novelty_threshold": trust["novelty_threshold"],
                "calibration": None
                if trust["calibration"] is None
                else json.dumps(trust["calibration"]),
            }
        ]
    )
    old = corpus.q.models.model_row(model=model)
    # The old model's sets the new one does not have (another method, fewer codebooks) go
    # with it: left behind, nothing would own them and they would pass for a user's own.
    dropped = [] if old is None else [c for c in old["codebook_ids"] if c not in codebook_ids]
    # One transaction: sets stored without their row (a kill between the two) would be
    # owned by no model, and the next training of the model would refuse them.
    with corpus.staged(staged_model=model_row), corpus.transaction():
        for row, trees in sets:
            write_codebooks(corpus, row, trees)
        for codebook_id in dropped:
            corpus.q.codebooks.drop_set(codebook_id=codebook_id)
        corpus.q.models.replace_model(model=model)
    for codebook_id in codebook_ids + dropped:
        invalidate(codebook_id)
    if old is not None and old["artifact_file"] != file_name:
        artifacts.remove(corpus.models_dir, old["artifact_file"])  # the re-trained one
    return TrainResult(
        model,
        task.method,
        len(task.data.clip_ids),
        [str(c) for c in est.classes_],
        fitted.fit_seconds,
        codebook_ids,
    )


def check_codebooks_free(corpus: Corpus, model: str, codebook_ids, consequence=None) -> None:
    """Refuse to train ``model`` if it would replace one of ``codebook_ids`` that exists and
    is not its own: a user's set named like a model's tree (``mocapdb codebook fit --codebook
    X:pose0``) would be overwritten, with what was encoded with it. Its own sets (a re-train
    under the same name) are replaced as before. ``consequence`` says what would happen to
    the set instead, where it is not replaced (the job's string codebook: taken as it is)."""
    consequence = consequence or (
        f"training model {model!r} would replace it (a model stores its trees as "
        "<model>:pose0, <model>:velocity0, ...)"
    )
    for codebook_id in codebook_ids:
        if not corpus.q.job.codebook_exists(codebook_id=codebook_id):
            continue
        owner = codebook_owner(corpus, codebook_id)
        if owner == model:
            continue
        whose = "a codebook of your own" if owner is None else f"model {owner!r}'s"
        way_out = "" if owner is not None else f", or drop it: mocapdb codebook drop {codebook_id}"
        raise ModelError(
            f"codebook {codebook_id!r} exists and is {whose}: {consequence}; pick another "
            f"--model name{way_out}"
        )


def _encoder_sets(model, kind, est, task: FitTask, fitted: Fitted) -> list[tuple[dict, dict]]:
    """The estimator's TSVQ trees as codebook sets ``<model>:<name>``: (codebook_sets row,
    part -> tree) each."""
    sets = []
    # The frames of a clip the trees were fitted on: the model reads every frame_step-th
    # (its second view reads what it reads), the encoder every subsample-th of those.
    step = int(getattr(est, "frame_step", 1))
    for name, enc in kind.encoders(est).items():
        row = {
            "codebook_id": f"{model}:{name}",
            "representation": enc.representation,
            "parts": list(enc.trees_),
            "depth": max(enc.depths_.values()),
            "n_iter": enc.n_iter,
            "subsample": enc.subsample * step,
            "random_state": task.random_state,
            "clips": list(task.data.clip_ids),
            "clips_query": None,
            "n_frames": fitted.n_frames[enc.representation],
            "fit_seconds": fitted.fit_seconds,
        }
        sets.append((row, dict(enc.trees_)))
    return sets


def _rigged(corpus: Corpus, labels_source: str | None) -> bool:
    """Whether every skeleton of the training clips has a rig with every joint the portable
    features (the improved model's second view) pose."""
    ids = [c for c, _ in labelled_clips(corpus, labels_source)]
    layouts = Layouts(corpus)
    return all(_posable(layouts[s]) for s in set(clip_subjects(corpus, ids).values()))


def _posable(layout) -> bool:
    return layout.rig is not None and set(PORTABLE_JOINTS) <= {j for j, _ in layout.joint_map}


def base_representation(row: dict) -> str | None:
    """``"portable"`` for a model trained on the portable representation (its companions,
    the range classifier and the string codebook, follow it), None for the defaults."""
    return base_of(row["representations"])


def base_of(representations) -> str | None:
    """:func:`base_representation` of a model's feature representations."""
    reps = list(representations or ())
    return "portable" if reps and all(r.startswith("portable") for r in reps) else None


def clips_of_other_rigs(corpus: Corpus, model: str, clip_ids=None) -> list[str]:
    """Clips (of ``clip_ids``, default every clip) the model cannot read, sorted (see
    :func:`unreadable_clips`)."""
    row = model_row(corpus, model)
    return unreadable_clips(
        corpus, row["representations"], row["training_clips"], clip_ids, row.get("pose_layouts")
    )


def unreadable_clips(
    corpus: Corpus, representations, training_clips, clip_ids=None, pose_layouts=None
) -> list[str]:
    """Clips (of ``clip_ids``, default every clip) that a model or codebook of these
    ``representations``, fitted on ``training_clips``, cannot read, sorted. Per-bone
    features mean nothing to a model trained on other bones: clips whose pose layout none
    of the training clips has (a BVH rig beside AMC training clips); ``pose_layouts``, the
    layouts stored with it, count whether or not those clips are still stored
    (:func:`~mocapdb.pipeline.codebooks.trained_layouts`). The portable
    features read any rig that has every canonical joint: clips of other rigs (a two-joint
    BVH)."""
    layout = dict(corpus.q.job.clip_layouts())
    wanted = [c for c in (layout if clip_ids is None else clip_ids) if c in layout]
    if base_of(representations) == "portable":
        subjects = clip_subjects(corpus, wanted)
        layouts = Layouts(corpus)
        posable = {s: _posable(layouts[s]) for s in set(subjects.values())}
        return sorted({c for c in wanted if not posable[subjects[c]]})
    trained = trained_layouts(corpus, training_clips, pose_layouts, layout)
    return sorted({c for c in wanted if layout[c] not in trained})


def unreadable_note(clips, representations) -> str:
    """``N clips (a, b, c and k more): why``, for a line about :func:`unreadable_clips`."""
    shown = ", ".join(clips[:3]) + (f" and {len(clips) - 3} more" if len(clips) > 3 else "")
    return f"{len(clips)} clips ({shown}): {why_unreadable(representations)}"


def why_unreadable(representations) -> str:
    """Why :func:`unreadable_clips` of a model or codebook of these representations are
    left out, and what to do, for a message about them."""
    if base_of(representations) == "portable":
        return (
            "their skeletons lack joints the portable features pose (a rig needs every "
            "canonical joint: pelvis, spine, chest, neck, head, arms, legs, toes)"
        )
    return (
        "they are of skeletons the model was not trained on, which its per-bone features "
        "cannot read (a model trained with --representation portable reads any rig)"
    )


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
