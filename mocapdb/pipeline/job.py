"""``mocapdb run``: the scheduled ingest-and-label job.

Each step does only what is missing and commits in small transactions, so the job is
idempotent (a re-run with nothing new does nothing) and resumable (after a kill -9 the next
run finds the unfinished work by the same queries):

1. ingest new or changed files (by sha256);
2. if the model does not exist yet and labels are given: import them, train the model, fit
   its full-body string codebook (``<model>:strings``) and train its range classifier for
   segmentation (``<model>:ranges``) on the labelled clips;
3. encode clips that have no codes of the string codebook (motion strings for retrieval);
4. label clips with no prediction of the model newer than their ingest, and segment those
   of them longer than ``SEGMENT_MIN_S`` seconds (mixed clips: frame ranges by label);
5. refresh the neighbours table when anything changed.

DuckDB's file lock is held for the whole job: a second run on the same database exits at
once with "locked by another process".
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from mocapdb.artifacts import import_loader
from mocapdb.corpus import Corpus
from mocapdb.errors import CodebookError, MocapdbError, ModelError
from mocapdb.pipeline.codebooks import (
    FitParams,
    check_name,
    codebook_owner,
    fit_codebooks,
    string_codebook,
)
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.executors import SERIAL, Executor, ExecutorSpec
from mocapdb.pipeline.frames import all_clips
from mocapdb.pipeline.ingest import ingest
from mocapdb.pipeline.label import label_clips
from mocapdb.pipeline.label_sets import check_labels_csv, import_labels, label_changes
from mocapdb.pipeline.search import DEFAULT_LEVEL, build_index, refresh_neighbors
from mocapdb.pipeline.segment import plan_ranges, ranges_model, segment_clips, train_ranges
from mocapdb.pipeline.train import (
    DEFAULT_METHOD,
    base_representation,
    check_codebooks_free,
    check_model_name,
    clips_of_other_rigs,
    fit_task,
    plan_training,
    store_model,
    unreadable_note,
)

STRING_REPRESENTATION = "rotmat+heading+center"
STRING_DEPTH = 13
# Clips shorter than this are one motion (HDM05 cuts are 1-8 s); longer ones get segments.
SEGMENT_MIN_S = 10.0


@dataclass
class JobReport:
    steps: list[str] = field(default_factory=list)
    ingest_ok: bool = True
    seconds: float = 0.0

    def say(self, text: str, progress=None):
        self.steps.append(text)
        if progress:
            progress(text)


def check_user_codebook(corpus: Corpus, codebook_id: str) -> str:
    """``codebook_id`` if ``mocapdb codebook fit`` may (re)fit it: a valid id that no model
    owns. Refitting a model's set would drop the strings, neighbours and index the model and
    the job read; the job fits ``<model>:strings`` itself through ``fit_codebooks``, which
    does not ask this."""
    check_name(codebook_id, "codebook")
    owner = codebook_owner(corpus, codebook_id)
    if owner is not None:
        raise CodebookError(
            f"codebook {codebook_id!r} belongs to model {owner!r} (refitting it would drop what "
            f"the model and `mocapdb run` read): fit your own under another name"
        )
    return codebook_id


@dataclass(frozen=True)
class JobSpec:
    """What a run is asked to do: the model to keep up to date, and how to train it when it
    does not exist yet."""

    model: str
    labels_csv: str | None = None
    label_column: str = "class"
    labels_source: str | None = None
    method: str = DEFAULT_METHOD
    random_state: int = 0
    representation: str | None = None


def run_job(
    corpus: Corpus,
    sources,
    model: str,
    *,
    labels_csv=None,
    label_column="class",
    labels_source=None,
    method=DEFAULT_METHOD,
    random_state=0,
    verify=False,
    representation=None,
    executor: ExecutorSpec = SERIAL,
    progress=None,
) -> JobReport:
    """Every step of the job in order (see the module's docstring); each does only what is
    missing, so the job is idempotent and resumable."""
    t0 = time.perf_counter()
    spec = JobSpec(
        check_model_name(model),
        labels_csv,
        label_column,
        labels_source,
        method,
        random_state,
        representation,
    )
    if not corpus.q.job.model_exists(model=spec.model):
        # Before the ingest (these failed only after every file was read): the labels that
        # will train the model must be there and readable, and its string codebook's name
        # free.
        check_training_labels(spec, corpus)
        _refuse_a_users_string_codebook(corpus, spec.model)
    rep = JobReport()
    # Each step closes the connection before its long computations and after each batch it
    # commits (Corpus.release), so readers in other processes get in; a step with nothing
    # to do keeps it (a reopen costs ~50 ms). The writer lock is held throughout.
    with Executor(executor) as workers:
        _ingest(corpus, sources, rep, progress, verify, workers)
        # Each worker loads the model code (scikit-learn and skops, ~1.7 s of imports) now,
        # while this process trains, rather than all at once when segmentation starts.
        workers.warm(import_loader)
        skip = _invalid_clips(corpus, rep, progress)
        ranges = _train_if_missing(corpus, spec, rep, progress, workers)
        _fit_string_codebook_if_missing(corpus, spec, rep, progress)
        _train_ranges_if_missing(corpus, spec, rep, progress, ranges)
        skip |= _other_layouts(corpus, model, rep, progress)
        usable = [c for c in all_clips(corpus) if c not in skip]
        enc = encode_clips(
            corpus,
            string_codebook(model),
            usable,
            only_new=True,
            histogram_levels=[1],
            executor=workers,
        )
        rep.say(f"encode: {enc.clips} clips" if enc.clips else "encode: nothing new", progress)
        # Segments before labels: a kill between the two leaves the clip unlabelled, so both
        # steps are redone; and long clips without segments (however they got so) get them.
        _segment_long_clips(corpus, model, skip, rep, progress, workers)
        _label_new_clips(corpus, model, skip, rep, progress, workers)
    _refresh_retrieval(corpus, model, enc.clips > 0, rep, progress)
    rep.seconds = time.perf_counter() - t0
    return rep


def _ingest(corpus: Corpus, sources, rep: JobReport, progress, verify=False, workers=None):
    r = ingest(corpus, sources, verify=verify, executor=workers)
    rep.ingest_ok = r.ok
    for path, line, message in r.failed:
        rep.say(f"failed: {path}{f':{line}' if line else ''}: {message}", progress)
    rep.say(f"ingest: {r.summary()}", progress)
    for note in r.notes:  # an adopted ASF edit, clips whose files are gone
        rep.say(f"note: {note}", progress)


def _invalid_clips(corpus: Corpus, rep: JobReport, progress) -> set[str]:
    """Clips a bad value stored earlier makes unusable: skipped by every step, with a line
    each, so one bad clip never stops the job for the others."""
    bad = corpus.q.job.invalid_clips()
    for clip_id, reason in bad:
        rep.say(f"skipped: clip {clip_id!r}: {reason} (re-ingest it with a valid value)", progress)
    return {clip_id for clip_id, _ in bad}


def _other_layouts(corpus: Corpus, model: str, rep: JobReport, progress) -> set[str]:
    """Clips the model and its string codebook cannot read (a BVH rig beside per-bone AMC
    training clips; a rig without the joints a portable model poses): skipped, with one
    line, rather than mislabelled or failing the job on every run."""
    other = clips_of_other_rigs(corpus, model)
    if other:
        reps = corpus.q.models.model_row(model=model)["representations"]
        rep.say(f"skipped: {unreadable_note(other, reps)}", progress)
    return set(other)


def string_representation(corpus: Corpus, model: str) -> str:
    """The representation of ``<model>:strings``: portable for a portable model."""
    if base_representation(corpus.q.models.model_row(model=model)) == "portable":
        return "portable+center"
    return STRING_REPRESENTATION


def _train_if_missing(corpus: Corpus, spec: JobSpec, rep: JobReport, progress, workers):
    """Import the labels and train the model, if it does not exist. Its range classifier,
    which needs only the same labelled clips, is fitted meanwhile in a worker (on two
    cores the two fits take about as long as the longer one); returned as
    (its FitTask, the call that waits for it), or None."""
    if corpus.q.job.model_exists(model=spec.model):
        trained_on = corpus.q.models.model_labels_source(model=spec.model)
        if spec.labels_csv is not None and spec.labels_source not in (None, trained_on):
            # Other labels than the model's: said, not silently dropped (a cron line that
            # always passes the model's own labels stays quiet).
            rep.say(
                f"labels: {Path(spec.labels_csv).name} (source {spec.labels_source!r}) not "
                f"imported: model {spec.model!r} exists, trained on source {trained_on!r} "
                "(to retrain: mocapdb labels import, then mocapdb train)",
                progress,
            )
        elif spec.labels_csv is not None:
            _say_if_labels_changed(corpus, spec, trained_on, rep, progress)
        return None
    # A missing model: run_job checked its labels and its string codebook's name.
    li = import_labels(
        corpus, spec.labels_csv, label_column=spec.label_column, source=spec.labels_source
    )
    rep.say(
        f"labels: {li.imported} from {Path(spec.labels_csv).name} (source {li.source!r})"
        + (f", {len(li.unknown)} unknown clip ids" if li.unknown else "")
        + (f", {li.blank_note()}" if li.blank else ""),
        progress,
    )
    main = plan_training(
        corpus, spec.model, spec.method, li.source, spec.random_state, spec.representation
    )
    ranges = None
    if not corpus.q.job.model_exists(model=ranges_model(spec.model)):
        task = plan_ranges(corpus, spec.model, main, spec.random_state)
        ranges = task, workers.submit(fit_task, task)
    corpus.release()  # both fits read only Parquet files
    tr = store_model(corpus, spec.model, main, fit_task(main))
    rep.say(
        f"train: model {spec.model!r} ({spec.method}) on {tr.n_clips} clips, "
        f"{len(tr.classes)} classes, {tr.fit_seconds:.1f} s",
        progress,
    )
    return ranges


def _refuse_a_users_string_codebook(corpus: Corpus, model: str) -> None:
    """Before a missing model is trained: a set of the user's own named as the job names the
    model's string codebook would be taken for it (the job fits ``<model>:strings`` only if
    it is missing), with whatever settings it was fitted with."""
    check_codebooks_free(
        corpus,
        model,
        [string_codebook(model)],
        f"the job would take it for model {model!r}'s string codebook (it fits "
        "<model>:strings for a new model)",
    )


def _say_if_labels_changed(corpus: Corpus, spec: JobSpec, trained_on: str, rep, progress):
    """The model's own labels passed again: quiet when they are the stored ones (a cron
    line that always passes them), one line when the CSV now says otherwise. The job
    trains a missing model only; a changed label set is the user's call to retrain."""
    name = Path(spec.labels_csv).name
    try:
        changes = label_changes(
            corpus, spec.labels_csv, label_column=spec.label_column, source=trained_on
        )
    except MocapdbError as e:  # the model exists: a broken CSV need not stop the job
        rep.say(f"labels: {name} not read ({e}); model {spec.model!r} is unchanged", progress)
        return
    if any(changes.values()):
        counts = ", ".join(f"{n} {what}" for what, n in changes.items() if n)
        rep.say(
            f"labels: {name} differs from source {trained_on!r}, which model {spec.model!r} "
            f"was trained on (clips: {counts}); not imported, the model is unchanged (to "
            "retrain: mocapdb labels import, then mocapdb train)",
            progress,
        )


def _fit_string_codebook_if_missing(corpus: Corpus, spec: JobSpec, rep: JobReport, progress):
    # Its own step, not part of training: a run killed between the two must still fit it.
    codebook_id = string_codebook(spec.model)
    if corpus.q.job.codebook_exists(codebook_id=codebook_id):
        return
    params = FitParams(
        representation=string_representation(corpus, spec.model),
        parts=("full",),
        depth=STRING_DEPTH,
        subsample=4,
        random_state=spec.random_state,
    )
    training = corpus.q.job.training_clips(model=spec.model)
    cb = fit_codebooks(corpus, codebook_id, params, clip_ids=training)
    rep.say(f"codebook: {codebook_id} on {cb['n_frames']:,} frames", progress)


def _train_ranges_if_missing(corpus: Corpus, spec: JobSpec, rep: JobReport, progress, started):
    # Also its own step: the range classifier the segmenter needs beside the model (fitted
    # in a worker since the model's training started, or here if that was an earlier run).
    if started is not None:
        task, wait = started
        tr = store_model(corpus, ranges_model(spec.model), task, wait())
    elif corpus.q.job.model_exists(model=ranges_model(spec.model)):
        return
    else:
        tr = train_ranges(corpus, spec.model, random_state=spec.random_state)
    rep.say(
        f"train: range classifier {tr.model!r} on {tr.n_clips} clips "
        f"(with crops and mixes), {tr.fit_seconds:.1f} s",
        progress,
    )


def _segment_long_clips(corpus: Corpus, model: str, skip, rep: JobReport, progress, workers):
    long = corpus.q.models.unsegmented_long_clips(model=model, min_s=SEGMENT_MIN_S)
    long = [c for c in long if c not in skip]
    if long:
        n = segment_clips(corpus, model, long, executor=workers, progress=progress)
        rep.say(
            f"segment: {n} segments in {len(long)} clips longer than {SEGMENT_MIN_S:.0f} s",
            progress,
        )


def _label_new_clips(corpus: Corpus, model: str, skip, rep: JobReport, progress, workers=None):
    todo = [c for c in corpus.q.models.unlabelled_clips(model=model) if c not in skip]
    if not todo:
        rep.say("label: nothing new", progress)
        return
    lr = label_clips(corpus, model, todo, executor=workers)
    counts = ", ".join(f"{k} {v}" for k, v in lr.counts.items())
    rep.say(f"label: {lr.n_clips} clips ({counts})", progress)


def _refresh_retrieval(corpus: Corpus, model: str, encoded: bool, rep: JobReport, progress):
    q = corpus.q.job
    where = {"codebook_id": string_codebook(model), "level": DEFAULT_LEVEL}
    if encoded or q.clips_without_neighbors(**where):
        n = refresh_neighbors(corpus, string_codebook(model), level=DEFAULT_LEVEL)
        rep.say(f"neighbors: {n} rows refreshed", progress)
    else:
        rep.say("neighbors: up to date", progress)
    # The index knows its clips; it is stale when they are not the clips with strings.
    strings = q.clips_with_strings(**where)
    if encoded or q.indexed_clips(**where) != strings:
        build_index(corpus, string_codebook(model), DEFAULT_LEVEL)
        rep.say(f"sub-clip index: rebuilt over {strings} clips", progress)
    else:
        rep.say("sub-clip index: up to date", progress)


def check_training_labels(spec: JobSpec, corpus: Corpus | None = None) -> None:
    """Refuse, before any work, a job that must train its model without labels, or with a
    CSV that ``import_labels`` would refuse (``corpus`` reads it; None: an in-memory one)."""
    if spec.labels_csv is None:
        raise_no_model(spec.model)
    check_labels_csv(spec.labels_csv, label_column=spec.label_column, corpus=corpus)


def raise_no_model(model):
    raise ModelError(f"no model {model!r} in the database: pass --labels FILE.csv to train it")
