"""The ingest job: new and changed AMC files into the database, each clip whole or not at all."""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mocapdb.corpus import Corpus
from mocapdb.errors import ParseError
from mocapdb.ingest.amc import Motion, read_amc
from mocapdb.ingest.asf import Skeleton, read_asf
from mocapdb.ingest.bvh import read_bvh
from mocapdb.ingest.limits import DEFAULT_LIMITS, ReadLimits
from mocapdb.ingest.scan import ClipSource, check_fps, plan
from mocapdb.pipeline.clip_store import (
    bvh_skeleton_rows,
    clip_row,
    commit_batch,
    frames_file_name,
    skeleton_rows,
    sweep_orphans,
    write_frames,
)

# Clips per transaction: big enough to amortise DuckDB's per-statement cost, small enough
# that a killed run redoes little.
BATCH = 64


@dataclass
class IngestReport:
    """What one ingest did. ``failed`` holds (path, line, message) of every file refused."""

    ingested: list[str] = field(default_factory=list)
    replaced: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    failed: list[tuple[str, int | None, str]] = field(default_factory=list)
    frames: int = 0

    @property
    def ok(self) -> bool:
        return not self.failed

    def summary(self) -> str:
        return (
            f"ingested {len(self.ingested)}, replaced {len(self.replaced)}, "
            f"unchanged {len(self.unchanged)}, failed {len(self.failed)} "
            f"({self.frames:,} frames read)"
        )


def sha256_of(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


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
) -> IngestReport:
    """Ingest every AMC file under ``paths`` into ``db``; ``corpus`` names the corpus the
    clips belong to (default: from their folder).

    Unchanged files (same sha256 as the stored clip) are skipped; a changed file replaces its
    clip; a file that cannot be read is reported in ``failed`` (and the ``ingest_failures``
    table) while the others still go in. ``progress`` is an optional callable taking one
    ``ClipSource`` per file done (the CLI passes a progress bar's update).

    A clip id (file stem) already taken by a file at another path is refused, unless
    ``replace``: then the new file's motion replaces it and the old motion's labels go.
    A file whose size, modification time and inode are those recorded is not read again
    (a re-run touches no unchanged byte); ``verify`` hashes every file anyway. ``limits``
    bounds what one file may hold (bytes after decompression, frames, bones).
    """
    report = IngestReport()
    root = db.frames_dir
    sweep_orphans(db)
    sources, errors = plan(paths, asf=Path(asf) if asf else None, fps=fps, corpus=corpus)
    for err in errors:
        _fail(db, report, err)
    known = {r[0]: _Known(*r[1:]) for r in db.q.ingest.clip_state()}
    skeletons = _SkeletonCache(db, limits)
    batch = _Batch(db, root, report)
    for src in sources:
        try:
            _ingest_one(db, src, known, skeletons, batch, report, replace, verify, limits)
        except ParseError as err:
            _fail(db, report, err)
        if len(batch.clips) >= BATCH:
            batch.commit()
        if progress is not None:
            progress(src)
    batch.commit()
    if report.ingested or report.replaced:
        db.refresh_frames_view()
    sweep_orphans(db)
    return report


def _ingest_one(
    db: Corpus, src: ClipSource, known, skeletons, batch, report, replace, verify, limits
) -> None:
    root = db.frames_dir
    old = known.get(src.clip_id)
    stat = _stat(src.amc)
    if (
        not verify
        and old is not None
        and old.source_path == str(src.amc)
        and old.same_file(stat)
        and (root / old.frames_file).is_file()
    ):
        _keep_unchanged(db, src, old, report)
        return
    sha = _hash(src.amc)
    other_file = old is not None and old.source_path != str(src.amc)
    if other_file and not replace:
        raise ParseError(
            src.amc,
            None,
            f"clip id {src.clip_id!r} is already the clip of {old.source_path}; rename one of "
            "the files, or pass --replace to make this one replace it",
        )
    if old is not None and not other_file and old.sha256 == sha:
        if (root / old.frames_file).is_file():
            # Touched, same bytes: remember how it looks now, so the next run skips the hash.
            _keep_unchanged(db, src, old, report, stat)
            return
    if src.format == "bvh":
        src, motion, rows = _read_bvh(src, skeletons, limits)
    else:
        motion, rows = _read_amc(src, skeletons, limits)
    relpath = frames_file_name(src.subject, src.clip_id, sha)
    write_frames(root, relpath, src.clip_id, sha, motion)
    if rows is not None:
        batch.skeletons.append(rows)
    batch.clips.append(clip_row(src, sha, motion, relpath) | _stat_row(stat))
    if other_file:
        batch.forget_labels.append(src.clip_id)
    if old is not None and old.frames_file != relpath:
        batch.obsolete.append(root / old.frames_file)
    known[src.clip_id] = _Known(sha, relpath, str(src.amc), src.fps, *_stat_key(stat))
    batch.done.append(
        (report.replaced if old is not None else report.ingested, src.clip_id, motion.n_frames)
    )


def _keep_unchanged(db: Corpus, src: ClipSource, old: _Known, report, stat=None) -> None:
    """An unchanged file: only its frame rate (from --fps or a CSV) and, after a hash, its
    file stats may need recording."""
    if src.fps is not None and old.fps != src.fps:
        db.q.ingest.set_fps(clip_id=src.clip_id, fps=src.fps)
    if stat is not None:
        row = _stat_row(stat)
        db.q.ingest.set_file_stats(
            clip_id=src.clip_id,
            size=row["file_size"],
            mtime_ns=row["file_mtime_ns"],
            inode=row["file_inode"],
        )
    report.unchanged.append(src.clip_id)


def _read_amc(src: ClipSource, skeletons, limits: ReadLimits):
    """(motion, rows of a new skeleton or None) of an AMC file."""
    try:
        skeleton, bone_order, new_skeleton = skeletons.get(src)
    except ParseError as err:
        if err.path == str(src.amc):
            raise
        # Report the clip that could not go in; the message keeps the ASF's own location.
        raise ParseError(src.amc, None, f"its skeleton cannot be read: {err}") from err
    motion = read_amc(src.amc, skeleton, bone_order=bone_order, limits=limits)
    if not new_skeleton:
        return motion, None
    skeletons.stored(src.subject, skeleton, motion.bone_order)
    return motion, skeleton_rows(src.subject, skeleton, _hash(src.asf), motion.bone_order)


def _read_bvh(src: ClipSource, skeletons, limits: ReadLimits):
    """(the source with its subject and fps filled in, motion in stored layout, rows of a
    new skeleton or None) of a BVH file: the hierarchy is the skeleton, keyed by its hash."""
    skeleton, bvh = read_bvh(src.amc, max_bytes=limits.max_bytes)
    if bvh.n_frames > limits.max_frames:
        raise ParseError(
            src.amc, None, f"more than {limits.max_frames} frames (ReadLimits.max_frames)"
        )
    subject = "bvh-" + skeleton.content_hash()[:12]
    fps = src.fps if src.fps is not None else fps_of_frame_time(bvh.frame_time)
    try:
        check_fps(fps)
    except ValueError as e:
        raise ParseError(src.amc, None, f"Frame Time {bvh.frame_time!r}: {e}") from None
    src = dataclasses.replace(src, subject=subject, fps=fps)
    perm, layout = skeleton.stored_layout()
    order = tuple(dict.fromkeys(name for name, _ in layout))
    values = np.ascontiguousarray(bvh.values[:, perm])
    motion = Motion(path=str(src.amc), values=values, bone_order=order, angle_unit="deg")
    if skeletons.has(subject):
        return src, motion, None
    skeletons.layout[subject] = (skeleton.content_hash(), order, str(src.amc))
    return src, motion, bvh_skeleton_rows(subject, skeleton, _hash(src.amc))


def fps_of_frame_time(frame_time: float) -> float:
    """1 / Frame Time, snapped to a whole rate when the file rounded it (0.016667 -> 60)."""
    fps = 1.0 / frame_time
    whole = round(fps)
    return float(whole) if whole and abs(fps - whole) < 1e-3 * fps else fps


class _Batch:
    """Clips parsed and written to Parquet, waiting for their rows to be committed."""

    def __init__(self, db: Corpus, root, report):
        self.db, self.root, self.report = db, root, report
        self.clips, self.skeletons, self.obsolete, self.done = [], [], [], []
        self.forget_labels: list[str] = []

    def commit(self):
        if not self.clips:
            return
        commit_batch(self.db, self.clips, self.skeletons, self.forget_labels)
        self.db.release()  # readers may open the file while the next files are parsed
        for f in self.obsolete:
            f.unlink(missing_ok=True)  # a replaced clip's old file, invisible since the commit
        for bucket, clip_id, n in self.done:
            bucket.append(clip_id)
            self.report.frames += n
        self.clips, self.skeletons, self.obsolete, self.done = [], [], [], []
        self.forget_labels = []


def _stat(path: Path):
    try:
        return path.stat()
    except OSError as e:
        raise ParseError(path, None, f"cannot read file: {e.strerror or e}") from None


def _stat_row(stat) -> dict:
    size, mtime_ns, inode = _stat_key(stat)
    return {"file_size": size, "file_mtime_ns": mtime_ns, "file_inode": inode}


def _hash(path: Path) -> str:
    try:
        return sha256_of(path)
    except IsADirectoryError:
        raise ParseError(path, None, "is a directory, expected a file") from None
    except OSError as e:
        raise ParseError(path, None, f"cannot read file: {e.strerror or e}") from None


def _fail(db: Corpus, report: IngestReport, err: ParseError) -> None:
    report.failed.append((err.path, err.line, err.reason))
    db.q.ingest.record_failure(source_path=err.path, line=err.line, message=err.reason)


class _SkeletonCache:
    """Skeletons by subject: parsed once per run, checked against what the database holds."""

    def __init__(self, db: Corpus, limits: ReadLimits):
        self.db, self.limits = db, limits
        self.parsed: dict[Path, Skeleton] = {}
        self.layout: dict[str, tuple[str, tuple[str, ...]]] = {}

    def get(self, src: ClipSource):
        """(skeleton, bone order to lay frames out in or None, whether the subject is new)."""
        if src.asf not in self.parsed:
            self.parsed[src.asf] = read_asf(src.asf, limits=self.limits)
        skeleton = self.parsed[src.asf]
        if src.subject not in self.layout:
            rows = self.db.q.ingest.skeleton_of(subject=src.subject)
            if not rows:
                return skeleton, None, True
            content_hash, order, stored_from = rows[0]
            self.layout[src.subject] = (content_hash, tuple(order), stored_from)
        content_hash, order, stored_from = self.layout[src.subject]
        if skeleton.content_hash() != content_hash:
            raise ParseError(
                src.amc,
                None,
                f"subject {src.subject!r} already has a different skeleton ({stored_from}); "
                f"{src.asf} does not match it",
            )
        return skeleton, order, False

    def has(self, subject: str) -> bool:
        """Whether the subject's skeleton is stored (or about to be, in this batch)."""
        if subject not in self.layout:
            rows = self.db.q.ingest.skeleton_of(subject=subject)
            if not rows:
                return False
            self.layout[subject] = tuple(rows[0])
        return True

    def stored(self, subject: str, skeleton: Skeleton, order) -> None:
        self.layout[subject] = (skeleton.content_hash(), tuple(order), skeleton.path)
