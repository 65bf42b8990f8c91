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

from mocapdb import sqlfiles
from mocapdb.codebooks import FitParams, fit_codebooks
from mocapdb.encode import encode_clips
from mocapdb.ingest.job import ingest
from mocapdb.labels import import_labels
from mocapdb.retrieval import DEFAULT_LEVEL, refresh_neighbors
from mocapdb.segment import ranges_model, segment_clips, train_ranges
from mocapdb.subclips import build_index
from mocapdb.train import DEFAULT_METHOD, label_clips, train_model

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


def string_codebook(model: str) -> str:
    return f"{model}:strings"


def run_job(
    con,
    db_path,
    sources,
    model: str,
    *,
    labels_csv=None,
    label_column="class",
    labels_source=None,
    method=DEFAULT_METHOD,
    random_state=0,
    progress=None,
) -> JobReport:
    t0 = time.perf_counter()
    rep = JobReport()
    r = ingest(con, sources)
    rep.ingest_ok = r.ok
    for path, line, message in r.failed:
        rep.say(f"failed: {path}{f':{line}' if line else ''}: {message}", progress)
    rep.say(f"ingest: {r.summary()}", progress)

    if not _count(con, "model_exists", model=model):
        if labels_csv is None:
            raise_no_model(model)
        li = import_labels(con, labels_csv, label_column=label_column, source=labels_source)
        rep.say(
            f"labels: {li.imported} from {Path(labels_csv).name} (source {li.source!r})"
            + (f", {len(li.unknown)} unknown clip ids" if li.unknown else ""),
            progress,
        )
        tr = train_model(
            con, db_path, model, method=method, labels_source=li.source, random_state=random_state
        )
        rep.say(
            f"train: model {model!r} ({method}) on {tr.n_clips} clips, "
            f"{len(tr.classes)} classes, {tr.fit_seconds:.1f} s",
            progress,
        )
    # Its own step, not part of training: a run killed between the two must still fit it.
    has_strings = _count(con, "codebook_exists", codebook_id=string_codebook(model))
    if not has_strings:
        training = sqlfiles.run(con, "job.sql", "training_clips", {"model": model})[0][0]
        cb = fit_codebooks(
            con,
            string_codebook(model),
            FitParams(
                representation=STRING_REPRESENTATION,
                parts=("full",),
                depth=STRING_DEPTH,
                subsample=4,
                random_state=random_state,
            ),
            clip_ids=training,
        )
        rep.say(f"codebook: {string_codebook(model)} on {cb['n_frames']:,} frames", progress)

    # Also its own step: the range classifier the segmenter needs beside the model.
    if not _count(con, "model_exists", model=ranges_model(model)):
        tr = train_ranges(con, db_path, model, random_state=random_state)
        rep.say(
            f"train: range classifier {tr.model!r} on {tr.n_clips} clips "
            f"(with crops and mixes), {tr.fit_seconds:.1f} s",
            progress,
        )

    enc = encode_clips(con, string_codebook(model), only_new=True, histogram_levels=[1])
    rep.say(f"encode: {enc.clips} clips" if enc.clips else "encode: nothing new", progress)

    # Segments before labels: a kill between the two leaves the clip unlabelled, so both
    # steps are redone; and long clips without segments (however they got so) get them.
    long = [
        r[0]
        for r in sqlfiles.run(
            con, "models.sql", "unsegmented_long_clips", {"model": model, "min_s": SEGMENT_MIN_S}
        )
    ]
    if long:
        n = segment_clips(con, db_path, model, long, progress=progress)
        rep.say(
            f"segment: {n} segments in {len(long)} clips longer than {SEGMENT_MIN_S:.0f} s",
            progress,
        )
    todo = [r[0] for r in sqlfiles.run(con, "models.sql", "unlabelled_clips", {"model": model})]
    if todo:
        lr = label_clips(con, db_path, model, todo)
        rep.say(
            f"label: {lr.n_clips} clips ("
            + ", ".join(f"{k} {v}" for k, v in lr.counts.items())
            + ")",
            progress,
        )
    else:
        rep.say("label: nothing new", progress)

    where = {"codebook_id": string_codebook(model), "level": DEFAULT_LEVEL}
    stale = _count(con, "clips_without_neighbors", **where)
    if stale or enc.clips:
        n = refresh_neighbors(con, string_codebook(model), level=DEFAULT_LEVEL)
        rep.say(f"neighbors: {n} rows refreshed", progress)
    else:
        rep.say("neighbors: up to date", progress)
    # The index knows its clips; it is stale when they are not the clips with strings.
    indexed = _count(con, "indexed_clips", **where)
    strings = _count(con, "clips_with_strings", **where)
    if enc.clips or indexed != strings:
        build_index(con, string_codebook(model), DEFAULT_LEVEL)
        rep.say(f"sub-clip index: rebuilt over {strings} clips", progress)
    else:
        rep.say("sub-clip index: up to date", progress)
    rep.seconds = time.perf_counter() - t0
    return rep


def _count(con, name: str, **params) -> int:
    return int(sqlfiles.run(con, "job.sql", name, params)[0][0])


def raise_no_model(model):
    from mocapdb.errors import ModelError

    raise ModelError(f"no model {model!r} in the database: pass --labels FILE.csv to train it")
