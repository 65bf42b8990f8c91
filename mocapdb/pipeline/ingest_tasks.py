"""Parsing one motion file, as any worker can: hash it, read it, write its staged Parquet file
(atomically), and return a small manifest for the driver to commit.

A :class:`ParseTask` carries all a worker needs (paths and small values decided by the
driver from the database before it fans out); :func:`parse_file` never opens the DuckDB file
and never raises for a bad file: the error travels back in the manifest, because the driver
records it beside the clips that did go in. See :mod:`mocapdb.pipeline.ingest` for how the
driver turns manifests into rows.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocapdb.errors import ParseError
from mocapdb.ingest.amc import Motion, read_amc
from mocapdb.ingest.asf import Skeleton, read_asf
from mocapdb.ingest.bvh import read_bvh
from mocapdb.ingest.limits import ReadLimits, open_regular
from mocapdb.ingest.scan import ClipSource, check_fps
from mocapdb.pipeline.clip_store import (
    bvh_skeleton_rows,
    clip_row,
    frames_file_name,
    skeleton_rows,
    write_frames,
)


@dataclass(frozen=True)
class Subject:
    """A subject's stored (or already decided) skeleton: what its next files must match."""

    content_hash: str
    bone_order: tuple[str, ...]
    stored_from: str  # the skeleton file that defined it, for the mismatch message
    sha256: str | None = None  # of that file's bytes when stored (None: decided in this run)
    # Why a file of the subject is refused when its ASF at ``stored_from`` was edited since
    # (set by the driver, which knows whether --replace can adopt the edit).
    edited: str | None = None


@dataclass(frozen=True)
class ParseTask:
    """One file to parse and what the database already says about it."""

    src: ClipSource
    frames_dir: str
    limits: ReadLimits
    # The stored clip's sha256 and frames file when this path is that clip's own file: an
    # equal hash (a touched file) means unchanged.
    known_sha: str | None = None
    known_frames: str | None = None
    # An AMC's subject as stored or decided in this run; None: a new subject, laid out in
    # this file's own bone order, its skeleton rows returned.
    subject: Subject | None = None
    refuse: str | None = None  # why the file may not go in, reported after it was hashed
    # Whether to return a new subject's skeleton rows: asked of its first file only (if
    # that one cannot go in, the driver builds them for the next, new_subject_rows).
    skeleton_rows: bool = True


@dataclass(frozen=True)
class Parsed:
    """What a worker made of one file. ``error`` is (path, line, reason) of a ParseError."""

    sha256: str | None = None
    unchanged: bool = False
    clip: dict | None = None  # the clip row, without the file stats (the driver has them)
    skeleton: dict | None = None  # rows of the file's skeleton, when it may be new
    subject: str | None = None
    content_hash: str | None = None  # of the file's skeleton, when it could be read
    bone_order: tuple[str, ...] | None = None
    stored_from: str | None = None
    n_frames: int = 0
    error: tuple[str, int | None, str] | None = None


def parse_file(task: ParseTask) -> Parsed:
    """Hash, read and stage one file (a pure function of its task; runs in any worker)."""
    src, seen = task.src, {}
    try:
        sha = sha256_of(src.amc)
        if task.refuse:
            raise ParseError(src.amc, None, task.refuse)
        frames_dir = Path(task.frames_dir)
        if task.known_sha == sha and (frames_dir / task.known_frames).is_file():
            return Parsed(sha, unchanged=True)
        if src.format == "bvh":
            src, motion, rows, seen = _read_bvh(src, sha, task.limits)
        else:
            motion, rows, seen = _read_amc(src, task, seen)
        relpath = frames_file_name(src.subject, src.clip_id, sha)
        write_frames(frames_dir, relpath, src.clip_id, sha, motion)
        return Parsed(
            sha,
            clip=clip_row(src, sha, motion, relpath),
            skeleton=rows,
            subject=src.subject,
            bone_order=tuple(motion.bone_order),
            n_frames=motion.n_frames,
            **seen,
        )
    except ParseError as err:
        # ParseError does not survive pickling (its args are the formatted text): send parts.
        return Parsed(error=(err.path, err.line, err.reason), **seen)


def _read_amc(src: ClipSource, task: ParseTask, seen: dict):
    """(motion, rows of a new skeleton or None, what was seen of the skeleton)."""
    try:
        skeleton = _asf(src.asf, task.limits, *_stat_key(src.asf))
    except ParseError as err:
        if err.path == str(src.amc):
            raise
        # Report the clip that could not go in; the message keeps the ASF's own location.
        raise ParseError(src.amc, None, f"its skeleton cannot be read: {err}") from err
    seen.update(content_hash=skeleton.content_hash(), stored_from=skeleton.path)
    known = task.subject
    if known is not None and skeleton.content_hash() != known.content_hash:
        raise ParseError(src.amc, None, mismatch(src, known))
    order = None if known is None else known.bone_order
    motion = read_amc(src.amc, skeleton, bone_order=order, limits=task.limits)
    if known is not None or not task.skeleton_rows:
        return motion, None, seen
    rows = _skeleton_rows(src.subject, src.asf, task.limits, _stat_key(src.asf), motion.bone_order)
    return motion, rows, seen


def new_subject_rows(src: ClipSource, parsed: Parsed, limits: ReadLimits) -> dict:
    """The skeleton rows of ``parsed``'s new subject, for a file parsed without them."""
    rows = _skeleton_rows(src.subject, src.asf, limits, _stat_key(src.asf), parsed.bone_order)
    if rows["skeletons"][0]["content_hash"] != parsed.content_hash:
        raise ParseError(src.amc, None, f"its skeleton {src.asf} changed while it was read")
    return rows


def mismatch(src: ClipSource, known: Subject) -> str:
    """Why ``src``, whose ASF is not the skeleton ``known`` of its subject, is refused."""
    if known.stored_from == str(src.asf):  # the same file, edited in place
        return known.edited or (
            f"its skeleton {src.asf} was edited since subject {src.subject!r} was stored from "
            "it; ingest again to learn whether --replace can adopt the edit"
        )
    return (
        f"subject {src.subject!r} already has a different skeleton ({known.stored_from}); "
        f"{src.asf} does not match it"
    )


@functools.lru_cache(maxsize=64)
def _asf(path: Path, limits: ReadLimits, *stat_key) -> Skeleton:
    # Parsed once per worker for all of a subject's files; the file's stats are in the key,
    # so an edited ASF is read again (a serial executor keeps this cache across runs).
    return read_asf(path, limits=limits)


@functools.lru_cache(maxsize=64)
def _skeleton_rows(subject: str, asf: Path, limits: ReadLimits, stat_key, bone_order) -> dict:
    # Built and the ASF hashed once per worker and subject (a subject's first file, and the
    # driver's new_subject_rows). The rows are never modified, so the cached dicts may be
    # shared.
    return skeleton_rows(subject, _asf(asf, limits, *stat_key), sha256_of(asf), bone_order)


def _stat_key(path: Path):
    try:
        st = path.stat()
    except OSError:
        return ()  # read_asf reports the missing file
    return st.st_size, st.st_mtime_ns, st.st_ino


def _read_bvh(src: ClipSource, sha: str, limits: ReadLimits):
    """(the source with its subject and fps filled in, motion in stored layout, rows of its
    skeleton, what was seen) of a BVH file: the hierarchy is the skeleton, keyed by its
    hash; the driver keeps the rows only for a subject it does not have yet."""
    skeleton, bvh = read_bvh(src.amc, max_bytes=limits.max_bytes)
    if not bvh.values.shape[1]:
        # The reader parses such a file; as a clip it is no motion (the frames table's
        # pose lists would be empty, which DuckDB refuses, failing the whole batch).
        raise ParseError(src.amc, None, "no channels: the hierarchy moves no joint")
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
    rows = _bvh_rows(subject, skeleton, sha)
    return src, motion, rows, {"content_hash": skeleton.content_hash(), "stored_from": str(src.amc)}


_BVH_ROWS: dict[str, dict] = {}  # skeleton content hash -> rows (a worker meets few rigs)


def _bvh_rows(subject: str, skeleton, sha: str) -> dict:
    """The rows of a BVH file's skeleton, built once per hierarchy (they depend on nothing
    else but the file's path and hash, patched in)."""
    key = skeleton.content_hash()
    if key not in _BVH_ROWS:
        if len(_BVH_ROWS) >= 64:
            _BVH_ROWS.clear()
        _BVH_ROWS[key] = bvh_skeleton_rows(subject, skeleton, sha)
    rows = _BVH_ROWS[key]
    own = rows["skeletons"][0] | {"source_path": skeleton.path, "sha256": sha}
    return rows | {"skeletons": [own]}


def fps_of_frame_time(frame_time: float) -> float:
    """1 / Frame Time, snapped to a whole rate when the file rounded it (0.016667 -> 60)."""
    fps = 1.0 / frame_time
    whole = round(fps)
    return float(whole) if whole and abs(fps - whole) < 1e-3 * fps else fps


def sha256_of(path: Path) -> str:
    """The sha256 of a regular file's bytes, or ParseError (a FIFO is refused, not waited
    for: the file may have been swapped since the driver checked it)."""
    fh, _ = open_regular(path, "a motion or skeleton file")
    with fh:
        try:
            return hashlib.file_digest(fh, "sha256").hexdigest()
        except OSError as e:
            raise ParseError(path, None, f"cannot read file: {e.strerror or e}") from None
