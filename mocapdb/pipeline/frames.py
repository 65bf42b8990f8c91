"""Reading the corpus back out of the database: clip selections, skeleton layouts, frames."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import duckdb
import numpy as np
import pyarrow.parquet as pq

from mocapdb.corpus import Corpus
from mocapdb.errors import MocapdbError
from mocapdb.kernels.features import SkeletonLayout, features
from mocapdb.pipeline.rigs import stored_rig, with_rig


def all_clips(corpus: Corpus) -> list[str]:
    """Every clip id of the corpus, in order."""
    return corpus.q.corpus.all_clip_ids()


@dataclass(frozen=True)
class ClipSelection:
    """Which clips a command works on: structured options (all must hold) and, optionally,
    a user's read-only query returning ``clip_id``. Empty: every clip."""

    clips: tuple[str, ...] | None = None
    corpus: str | None = None
    subject: str | None = None
    label: str | None = None
    query: str | None = None

    def is_empty(self) -> bool:
        return not (self.clips or self.corpus or self.subject or self.label or self.query)


def select_clips(corpus: Corpus, sel: ClipSelection) -> list[str]:
    """The clip ids a selection names, in order; ids that are not clips are an error."""
    ids = corpus.q.corpus.select_clips(
        ids=list(sel.clips) if sel.clips else None,
        corpus=sel.corpus,
        subject=sel.subject,
        label=sel.label,
    )
    if sel.clips:
        missing = sorted(set(sel.clips) - set(corpus.q.corpus.all_clip_ids()))
        if missing:
            raise MocapdbError(f"--clips: no such clip: {', '.join(missing[:5])}")
    if sel.query:
        wanted = set(clips_from_query(corpus, sel.query))
        ids = [c for c in ids if c in wanted]
    return ids


def clips_from_query(corpus: Corpus, user_sql: str | None) -> list[str]:
    """Clip ids selected by a user's SQL (a ``clip_id`` column), or every clip when None.

    The text must be one read-only query (SELECT, WITH, VALUES, FROM ...); anything that
    writes, attaches or configures is refused before it runs.
    """
    if not user_sql:
        return all_clips(corpus)
    check_read_only_query(corpus, user_sql, "--clips-query")
    try:
        return corpus.q.corpus.user_clip_ids.format(user_query=user_sql)()
    except MocapdbError as e:
        raise MocapdbError(f"--clips-query failed: {e}") from e


# Scalar functions that reach outside the database (the environment, settings, files).
_OUTSIDE_FUNCTIONS = {"getenv", "current_setting", "read_text", "read_blob", "glob"}


def check_read_only_query(corpus: Corpus, text: str, what: str) -> None:
    """Refuse ``text`` unless it is one SELECT that reads only this database's tables.

    A flag's SQL fragment is wrapped in a template, so it must not be able to close the
    wrapper (one statement), write (a SELECT), or read files, the environment or other
    databases (no table functions, no file paths as tables, no ``getenv``): an error message
    that quotes a file's contents would leak it.
    """
    try:
        statements = corpus.con.extract_statements(text)
    except duckdb.Error as e:
        raise MocapdbError(f"{what} is not valid SQL: {e}") from e
    kinds = [s.type for s in statements]
    if kinds != [duckdb.StatementType.SELECT]:
        got = ", ".join(k.name for k in kinds) or "nothing"
        raise MocapdbError(f"{what} must be one SELECT query (got {got})")
    tree = json.loads(corpus.q.corpus.parse_tree(query=text))
    allowed = set(corpus.q.corpus.relation_names()) | _cte_names(tree)
    for node in _nodes(tree):
        kind = node.get("type")
        if kind == "TABLE_FUNCTION":
            name = node.get("function", {}).get("function_name", "?")
            raise MocapdbError(f"{what} may read only this database's tables (got {name}())")
        if kind == "BASE_TABLE":
            name = node.get("table_name", "")
            if node.get("catalog_name") or name.lower() not in allowed:
                raise MocapdbError(f"{what} may read only this database's tables (got {name!r})")
        if node.get("class") == "FUNCTION" and node.get("function_name") in _OUTSIDE_FUNCTIONS:
            raise MocapdbError(f"{what} may not call {node['function_name']}()")


def _nodes(tree):
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            yield node
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)


def _cte_names(tree) -> set[str]:
    out = set()
    for node in _nodes(tree):
        for entry in node.get("cte_map", {}).get("map", []) if "cte_map" in node else []:
            out.add(str(entry.get("key", "")).lower())
    return out


def clip_subjects(corpus: Corpus, clip_ids=None) -> dict[str, str]:
    """clip_id -> subject, for the given clips (default: all), ordered by clip_id."""
    if clip_ids is None:
        return dict(corpus.q.corpus.all_clip_subjects())
    rows = corpus.q.corpus.clip_subjects(ids=list(clip_ids))
    missing = set(clip_ids) - {r[0] for r in rows}
    if missing:
        raise MocapdbError(f"no such clip: {', '.join(sorted(missing)[:5])}")
    return dict(rows)


def load_frames(corpus: Corpus, clip_ids) -> dict[str, np.ndarray]:
    """clip_id -> (n_frames, n_dofs) float64 raw values, frames in order.

    Each clip's own Parquet file is read by the path its row names (written frame 1..N in
    order, one clip per file), not through the ``frames`` view: the view globs every file of
    the corpus, which for a few clips of a large corpus costs more than reading them (and
    would hold the database for it)."""
    return read_frames(frame_files(corpus, clip_ids))


def frame_files(corpus: Corpus, clip_ids) -> dict[str, Path]:
    """clip_id -> its Parquet file, for :func:`read_frames`; clips with no file stored are
    an error."""
    clip_ids = list(clip_ids)
    if not clip_ids:
        return {}
    files = {r[0]: r[1] for r in corpus.q.corpus.clip_files(clip_ids=clip_ids)}
    missing = [c for c in clip_ids if c not in files]
    if missing:
        raise _no_frames(missing)
    return {c: corpus.frames_dir / files[c] for c in clip_ids}


def read_frames(files: dict[str, Path]) -> dict[str, np.ndarray]:
    """:func:`load_frames` of the files :func:`frame_files` named: it reads them only, not
    the database (which a long read may then leave to other processes)."""
    out: dict[str, np.ndarray] = {}
    missing = []
    for clip_id, path in files.items():
        if not path.is_file():
            missing.append(clip_id)
            continue
        out[clip_id] = read_pose_file(path)
    if missing:
        raise _no_frames(missing)
    return out


def read_pose_file(path) -> np.ndarray:
    """One clip's frames file as its pose matrix (n_frames, n_columns) float64: the
    ``pose`` list column flattened in one piece, no Python object per value (what every
    worker task and :func:`read_frames` read)."""
    pose = pq.read_table(path, columns=["pose"]).column("pose").combine_chunks()
    flat = pose.flatten().to_numpy(zero_copy_only=False)
    return flat.reshape(len(pose), -1).astype(np.float64, copy=False)


def _no_frames(missing) -> MocapdbError:
    return MocapdbError(
        f"no frames for clip(s) {', '.join(sorted(missing)[:5])} "
        "(is the frames folder beside the database?)"
    )


def layout_of(corpus: Corpus, subject: str) -> SkeletonLayout:
    """The feature layout of a subject's skeleton, from skeleton_dofs / skeleton_bones, with
    its rig for the portable representation (None if no rig can be built)."""
    dofs = corpus.q.corpus.skeleton_dofs(subject=subject)
    bones = corpus.q.corpus.skeleton_bones(subject=subject)
    head = corpus.q.corpus.skeleton_header(subject=subject)
    if not dofs or head is None:
        raise MocapdbError(f"no skeleton stored for subject {subject!r}")
    if head["format"] == "bvh":
        # The features know the root by its ASF name; a BVH root keeps its own in the tables.
        name = head["name"]
        dofs = [(o, "root" if b == name else b, d, p) for o, b, d, p in dofs]
        bones = [("root" if r[0] == name else r[0], *r[1:]) for r in bones]
    layout = SkeletonLayout.from_rows(dofs, bones, tuple(head["root_order"]))
    try:
        rig = stored_rig(corpus, subject, corpus.q.corpus.bone_order(subject=subject))
    except MocapdbError:
        return layout
    return with_rig(layout, rig)


class Layouts(dict):
    """subject -> SkeletonLayout, read from the database on first use."""

    def __init__(self, corpus: Corpus):
        super().__init__()
        self.corpus = corpus

    def __missing__(self, subject):
        self[subject] = layout = layout_of(self.corpus, subject)
        return layout


def iter_clip_features(corpus: Corpus, clip_ids, rep, batch: int = 64):
    """Yield (clip_id, X (n_frames, n_features) float32, parts of columns) per clip, reading
    ``batch`` clips' frames at a time (bounds memory, not speed); the database is released
    before the Parquet files are read (see :func:`iter_clip_frames`)."""
    subjects = clip_subjects(corpus, clip_ids)
    for clip_id, frames, layout in iter_clip_frames(corpus, list(subjects), subjects, batch):
        X, parts = features(frames, layout, rep)
        yield clip_id, X, parts


def iter_clip_frames(corpus: Corpus, ids: list[str], subjects: dict, batch: int = 64):
    """Yield (clip_id, raw frames, layout) per clip of ``ids`` (``subjects``: clip ->
    subject), ``batch`` clips' files at a time. What it needs of the database is read
    first; then the database is released (readers get in): the rest reads Parquet files."""
    files = frame_files(corpus, ids)
    layouts = Layouts(corpus)
    layout_of_clip = {c: layouts[subjects[c]] for c in ids}
    corpus.release()
    for i in range(0, len(ids), batch):
        chunk = ids[i : i + batch]
        frames = read_frames({c: files[c] for c in chunk})
        for clip_id in chunk:
            yield clip_id, frames[clip_id], layout_of_clip[clip_id]
