"""The ingest job: new and changed motion files into the database, each clip whole or not
at all.

The driver decides from the database what each file needs (nothing, when its size, mtime
and inode are those recorded; else a :class:`~mocapdb.pipeline.ingest_tasks.ParseTask`),
workers parse and stage files (:func:`~mocapdb.pipeline.ingest_tasks.parse_file`, on any
executor), and the driver commits each batch of manifests in one transaction, with no
database access while workers run.

A new subject's first file defines its bone order. Its files are parsed in parallel, each
in its own order; resolving the manifests in file order, the driver takes the first good
one's skeleton and parses again (with that order) the few files whose order differs, so
the rows are those a serial ingest writes. (A clip id met twice in one run is refused by
the scan's plan, so the files of a run are independent tasks.)
"""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass, field
from pathlib import Path
from stat import S_ISREG

from mocapdb.corpus import Corpus
from mocapdb.errors import ParseError
from mocapdb.ingest.limits import DEFAULT_LIMITS, ReadLimits
from mocapdb.ingest.scan import ClipSource, plan
from mocapdb.pipeline.clip_store import commit_batch, sweep_orphans
from mocapdb.pipeline.edited_asf import adopt, adopted_note, find_edit, refusal
from mocapdb.pipeline.executors import Executor
from mocapdb.pipeline.ingest_tasks import (
    Parsed,
    ParseTask,
    Subject,
    fps_of_frame_time,
    mismatch,
    new_subject_rows,
    parse_file,
    sha256_of,
)
from mocapdb.pipeline.remove import gone_note

__all__ = ["BATCH", "IngestReport", "fps_of_frame_time", "ingest", "sha256_of"]

# Files parsed per transaction: big enough to amortise DuckDB's per-statement cost and the
# reopening of the file after each commit (~50 ms), small enough that a killed run redoes
# little (a second or two of parsing).
BATCH = 128


@dataclass
class IngestReport:
    """What one ingest did. ``failed`` holds (path, line, message) of every file refused."""

    ingested: list[str] = field(default_factory=list)
    replaced: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    failed: list[tuple[str, int | None, str]] = field(default_factory=list)
    frames: int = 0
    notes: list[str] = field(default_factory=list)  # what else changed (an adopted ASF)

    @property
    def ok(self) -> bool:
        return not self.failed

    def summary(self) -> str:
        return (
            f"ingested {len(self.ingested)}, replaced {len(self.replaced)}, "
            f"unchanged {len(self.unchanged)}, failed {len(self.failed)} "
            f"({self.frames:,} frames read)"
        )


@dataclass(frozen=True)
class _Known:
    """What the database holds of a clip id."""

    sha256: str
    frames_file: str
    source_path: str
    fps: float
    file_size: int | None = None
    file_mtime_ns: int | None = None
    file_inode: int | None = None

    def same_file(self, stat) -> bool:
        return (self.file_size, self.file_mtime_ns, self.file_inode) == _stat_key(stat)


def _stat_key(stat) -> tuple[int, int, int]:
    return stat.st_size, stat.st_mtime_ns, stat.st_ino


def ingest(
    db: Corpus,
    paths,
    *,
    asf=None,
    fps: float | None = None,
    corpus: str | None = None,
    replace: bool = False,
    verify: bool = False,
    limits: ReadLimits = DEFAULT_LIMITS,
    progress=None,
    executor: Executor | None = None,
) -> IngestReport:
    """Ingest every motion file under ``paths`` into ``db``; ``corpus`` names the corpus the
    clips belong to (default: from their folder).

    Unchanged files (same sha256 as the stored clip) are skipped; a changed file replaces its
    clip; a file that cannot be read is reported in ``failed`` (and the ``ingest_failures``
    table) while the others still go in. ``progress`` is an optional callable taking one
    ``ClipSource`` per file done (the CLI passes a progress bar's update).

    A clip id (file stem) already taken by a file at another path is refused, unless
    ``replace``: then the new file's motion replaces it and the old motion's labels go.
    A file whose size, modification time and inode are those recorded is not read again
    (a re-run touches no unchanged byte); ``verify`` hashes every file anyway. ``limits``
    bounds what one file may hold (bytes after decompression, frames, bones). Files are
    parsed on ``executor`` (default: in this process); the rows are the same on any.
    """
    report = IngestReport()
    present = sweep_orphans(db)

    @functools.cache
    def stored_pairings() -> dict:  # read only if some file is not paired otherwise
        return {path: (subject, skel) for path, subject, skel in db.q.ingest.stored_pairings()}

    sources, errors = plan(
        paths,
        asf=Path(asf) if asf else None,
        fps=fps,
        corpus=corpus,
        paired_before=lambda f: stored_pairings().get(str(f)),
        limits=limits,
    )
    if errors:
        commit_batch(db, [], [], failures=[(e.path, e.line, e.reason) for e in errors])
        report.failed += [(e.path, e.line, e.reason) for e in errors]
    run = _Run(db, report, replace, verify, limits, progress, present)
    run.run(sources, executor or Executor())
    if report.ingested or report.replaced:
        db.refresh_frames_view()
    if run.parsed_any:  # a task may have left a file (a clip refused after its write)
        sweep_orphans(db)
    stored = ((c, k.source_path, k.sha256) for c, k in run.known.items())  # as of now
    gone = gone_note(stored, paths, report.ingested)
    if gone:
        report.notes.append(gone)
    return report


@dataclass
class _Job:
    """One file of the run: its stats, the stored clip of its id, and its task (None: the
    file is unchanged by its stats, or could not be stat'ed)."""

    src: ClipSource
    stat: object = None
    old: _Known | None = None
    task: ParseTask | None = None
    error: ParseError | None = None


class _Run:
    """One ingest's state: what the database holds, updated as batches commit."""

    def __init__(self, db: Corpus, report, replace, verify, limits, progress, present):
        self.db, self.report, self.progress = db, report, progress
        self.replace, self.verify, self.limits = replace, verify, limits
        self.root = db.frames_dir
        self.present = present  # the frames files on disk (relative) when the run began
        self.parsed_any = False
        self.known = {r[0]: _Known(*r[1:]) for r in db.q.ingest.clip_state()}
        self.subjects = {
            s: Subject(h, tuple(o), f, sha) for s, h, o, f, sha in db.q.ingest.stored_subjects()
        }
        self.rows_asked: set[str] = set()  # new subjects whose first file returns its rows
        self.failed_paths = set(db.q.ingest.failed_paths())  # (few: cleared as files go in)
        self.view_reads_files = bool(self.known)  # a database with clips has its view

    def run(self, sources: list[ClipSource], executor: Executor) -> None:
        jobs = [self._job(src) for src in sources]
        self._edited_skeletons(jobs)
        self.parsed_any = any(j.task is not None for j in jobs)
        if self.parsed_any:
            self.db.release()  # workers parse files: readers may open the database meanwhile
        batches = list(_batches(jobs, BATCH))
        tasks_of = [[j.task for j in batch if j.task is not None] for batch in batches]
        parsed = executor.stream(parse_file, tasks_of)
        for batch, tasks, results in zip(batches, tasks_of, parsed, strict=True):
            by_job = iter(results)
            out, redo = _Out(), []
            for job in batch:
                res = next(by_job) if job.task is not None else None
                self._resolve(job, res, out, redo)
            if redo:
                again = executor.gather(parse_file, [j.task for j in redo])
                for job, res in zip(redo, again, strict=True):
                    self._resolve(job, res, out, None)
            self._commit(out)
            if tasks:  # (a batch of unchanged files committed next to nothing: keep the file)
                self.db.release()  # readers may open it while the next files are parsed
            if self.progress is not None:
                for job in batch:
                    self.progress(job.src)

    def _edited_skeletons(self, jobs: list[_Job]) -> None:
        """Notice stored subjects whose ASF was edited in place (see
        :mod:`mocapdb.pipeline.edited_asf`): adopt the edit under --replace when the stored
        clips can take it, else give the subject's files to read the reason they are refused.
        Only the ASFs of subjects with a file to read are hashed (under --replace, of every
        subject of the run): a re-run with nothing new reads no skeleton."""
        wanted = {
            j.src.subject
            for j in jobs
            if j.src.format != "bvh"
            and (j.task is not None or self.replace)
            and j.src.subject in self.subjects
            and self.subjects[j.src.subject].stored_from == str(j.src.asf)
        }
        for subject in sorted(wanted):
            known = self.subjects[subject]
            edit = find_edit(self.db, subject, known, self.limits)
            if edit is None:
                continue
            if self.replace and edit.dof_change is None:
                self.subjects[subject] = adopt(self.db, edit, known)
                self.report.notes.append(adopted_note(edit))
            else:
                self.subjects[subject] = dataclasses.replace(
                    known, edited=refusal(edit, self.replace)
                )
        for j in jobs:
            if j.task is not None and j.task.subject is not None:
                j.task = _with_subject(j.task, self.subjects[j.src.subject])

    def _job(self, src: ClipSource) -> _Job:
        old = self.known.get(src.clip_id)
        try:
            stat = _stat(src.amc)
        except ParseError as err:
            return _Job(src, error=err)
        if not S_ISREG(stat.st_mode):  # a FIFO named on the command line: opening it waits
            what = "a BVH" if src.format == "bvh" else "an AMC"
            return _Job(
                src, error=ParseError(src.amc, None, f"not a regular file, expected {what} file")
            )
        if (
            not self.verify
            and old is not None
            and old.source_path == str(src.amc)
            and old.same_file(stat)
            and old.frames_file in self.present
        ):
            return _Job(src, stat, old)
        other_file = old is not None and old.source_path != str(src.amc)
        refuse = None
        # A clip whose file is gone from its old path has moved (a folder renamed, a file
        # moved): its new path takes the clip over, as --replace would. Otherwise every
        # later run failed on it, and `mocapdb run` has no --replace.
        moved = other_file and not os.path.lexists(old.source_path)
        if other_file and not self.replace and not moved:
            refuse = (
                f"clip id {src.clip_id!r} is already the clip of {old.source_path}; rename "
                "one of the files, or pass --replace to make this one replace it"
            )
        same = old if old is not None and not other_file else None
        task = ParseTask(
            src,
            str(self.root),
            self.limits,
            known_sha=same.sha256 if same else None,
            known_frames=same.frames_file if same else None,
            subject=self.subjects.get(src.subject) if src.format != "bvh" else None,
            refuse=refuse,
            skeleton_rows=src.subject not in self.rows_asked,
        )
        if src.format != "bvh" and task.subject is None:
            self.rows_asked.add(src.subject)
        return _Job(src, stat, old, task)

    def _resolve(self, job: _Job, res: Parsed | None, out: _Out, redo: list | None) -> None:
        """Turn one manifest into rows, in file order; a new subject's files that must be
        parsed again in its decided bone order go to ``redo``."""
        src, old = job.src, job.old
        if job.error is not None:
            out.fail(job.error.path, job.error.line, job.error.reason)
            return
        if res is None or res.unchanged:
            self._unchanged(src, old, out, None if res is None else job.stat)
            return
        if job.task.subject is None and src.format != "bvh" and res.content_hash is not None:
            decided = self.subjects.get(src.subject)
            if decided is not None:  # decided by an earlier file of this run
                if res.content_hash != decided.content_hash:
                    out.fail(str(src.amc), None, mismatch(src, decided))
                    return
                if res.error is not None or res.bone_order != decided.bone_order:
                    if redo is None:  # cannot happen: a redo task has its subject
                        raise AssertionError(f"{src.amc}: parsed twice without a layout")
                    job.task = _with_subject(job.task, decided)
                    redo.append(job)
                    return
                res = _without_skeleton(res)
        if res.error is not None:
            out.fail(*res.error)
            return
        if res.skeleton is None and _new_subject(job, self.subjects):
            # The first good file of a new subject, parsed without its rows (the file asked
            # for them could not go in): build them here, from its ASF.
            try:
                res = dataclasses.replace(res, skeleton=new_subject_rows(src, res, self.limits))
            except ParseError as err:
                out.fail(err.path, err.line, err.reason)
                return
        if res.skeleton is not None:
            if res.subject in self.subjects:
                res = _without_skeleton(res)
            else:
                self.subjects[res.subject] = Subject(
                    res.content_hash, res.bone_order, res.stored_from
                )
        self._accept(job, res, out)

    def _accept(self, job: _Job, res: Parsed, out: _Out) -> None:
        src, old = job.src, job.old
        clip = res.clip | _stat_row(job.stat)
        relpath = clip["frames_file"]
        out.clips.append(clip)
        if res.skeleton is not None:
            out.skeletons.append(res.skeleton)
        # A different motion under the clip id loses the labels that named the old one; the
        # same bytes from another path (a moved folder) keep them.
        if old is not None and old.source_path != str(src.amc) and old.sha256 != res.sha256:
            out.forget_labels.append(src.clip_id)
        if old is not None and old.frames_file != relpath:
            out.obsolete.append(self.root / old.frames_file)
        self.known[src.clip_id] = _Known(
            res.sha256, relpath, str(src.amc), clip["fps"], *_stat_key(job.stat)
        )
        bucket = self.report.replaced if old is not None else self.report.ingested
        out.done.append((bucket, src.clip_id, res.n_frames))

    def _unchanged(self, src: ClipSource, old: _Known, out: _Out, stat) -> None:
        """An unchanged file: only its frame rate (from --fps or a CSV) and, after a hash,
        its file stats may need recording."""
        if src.fps is not None and old.fps != src.fps:
            out.fps.append((src.clip_id, src.fps))
        if stat is not None:
            out.file_stats.append((src.clip_id, *_stat_key(stat)))
        if str(src.amc) in self.failed_paths:  # e.g. a run that could not pair it
            out.cleared.append(str(src.amc))
        out.done.append((self.report.unchanged, src.clip_id, 0))

    def _commit(self, out: _Out) -> None:
        commit_batch(
            self.db,
            out.clips,
            out.skeletons,
            out.forget_labels,
            fps=out.fps,
            file_stats=out.file_stats,
            failures=out.failures,
            cleared=out.cleared,
        )
        for f in out.obsolete:
            f.unlink(missing_ok=True)  # a replaced clip's old file, invisible since the commit
        if out.clips and not self.view_reads_files:
            # The first clips of a database: the frames view was the empty one until now.
            # Made at the end of the run only, a run killed before it left committed clips
            # that `frames` did not show until the next ingest. The view over the files is
            # right at any moment (it joins on committed clip rows), so it is made now.
            self.db.refresh_frames_view()
            self.view_reads_files = True
        for bucket, clip_id, n in out.done:
            bucket.append(clip_id)
            self.report.frames += n
        self.report.failed += out.failures


@dataclass
class _Out:
    """A batch's rows and actions, waiting for its one transaction."""

    clips: list = field(default_factory=list)
    skeletons: list = field(default_factory=list)
    forget_labels: list = field(default_factory=list)
    obsolete: list = field(default_factory=list)
    fps: list = field(default_factory=list)
    file_stats: list = field(default_factory=list)
    failures: list = field(default_factory=list)
    cleared: list = field(default_factory=list)  # paths whose stored failure no longer holds
    done: list = field(default_factory=list)

    def fail(self, path, line, message) -> None:
        self.failures.append((str(path), line, message))


def _batches(jobs: list[_Job], size: int):
    """Runs of jobs holding ``size`` files to parse each (files skipped ride along)."""
    batch, n = [], 0
    for job in jobs:
        batch.append(job)
        n += job.task is not None
        if n >= size:
            yield batch
            batch, n = [], 0
    if batch:
        yield batch


def _new_subject(job: _Job, subjects: dict) -> bool:
    """Whether ``job`` is an AMC file of a subject not stored nor decided yet."""
    return job.src.format != "bvh" and job.task.subject is None and job.src.subject not in subjects


def _with_subject(task: ParseTask, subject: Subject) -> ParseTask:
    return dataclasses.replace(task, subject=subject)


def _without_skeleton(res: Parsed) -> Parsed:
    return dataclasses.replace(res, skeleton=None)


def _stat(path: Path):
    try:
        return path.stat()
    except OSError as e:
        raise ParseError(path, None, f"cannot read file: {e.strerror or e}") from None


def _stat_row(stat) -> dict:
    size, mtime_ns, inode = _stat_key(stat)
    return {"file_size": size, "file_mtime_ns": mtime_ns, "file_inode": inode}
