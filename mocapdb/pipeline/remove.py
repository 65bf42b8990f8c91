"""Taking clips out of a database: by id, or every clip whose source file is gone.

An archive changes under a database: a bad take is deleted, a file is renamed (its stem is
its clip id, so the renamed file comes in as a new clip beside the old one). Ingest never
deletes a clip on its own, since a file missing for a while (an unmounted disk, a folder
being copied) must not cost its labels and predictions. It says which clips' files are
gone (:func:`gone_note`), and :func:`remove_clips` takes them out when the user says so;
not, unless told twice, the clips of a folder that is gone or empty as a whole.

A removal is one transaction: the clip rows and every row derived from them
(``remove.sql``) go together or not at all. The frames Parquet files are deleted after the
commit; a process killed in between leaves files that no clip row points to, which the
``frames`` view never shows and the next ingest sweeps (:func:`sweep_orphans`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import pyarrow as pa

from mocapdb.corpus import Corpus
from mocapdb.errors import MocapdbError
from mocapdb.pipeline.clip_store import sweep_orphans

__all__ = ["Removal", "gone_clips", "gone_note", "remove_clips", "vanished_folders"]

# Clip ids a message names before it says "and N more".
_NAMED = 5


@dataclass
class Removal:
    """What :func:`remove_clips` did (or, with ``dry_run``, would do)."""

    removed: list[str] = field(default_factory=list)
    # Removed clips whose source file is still there: the next ingest of its folder (or
    # `mocapdb run` over it) adds them back.
    file_present: list[str] = field(default_factory=list)
    # Models trained on some of them -> how many: a model keeps what it learnt from them.
    trained_on: dict[str, int] = field(default_factory=dict)
    dry_run: bool = False

    def present_note(self) -> str | None:
        """The line saying which removed clips' files are still there (None: none)."""
        n = len(self.file_present)
        if not n:
            return None
        if n == 1:
            return (
                f"the file of {self.file_present[0]} is still there: the next ingest of its "
                "folder adds it back"
            )
        return (
            f"the files of {n} of them are still there ({_some(self.file_present)}): the next "
            "ingest of their folders adds them back"
        )

    @property
    def verb(self) -> str:
        return "would remove" if self.dry_run else "removed"

    def summary(self) -> str:
        return f"{self.verb} {len(self.removed)} clip{'' if len(self.removed) == 1 else 's'}"


def gone_clips(stored, under=None) -> list[tuple[str, str, str]]:
    """The (clip_id, source_path, sha256) rows of ``stored`` whose source file no longer
    exists, in their order; ``under`` (paths) keeps those whose file was at or below one of
    them."""
    roots = None if under is None else [os.path.realpath(p) for p in under]
    return [
        (clip_id, source, sha)
        for clip_id, source, sha in stored
        if (roots is None or any(_within(source, r) for r in roots)) and not os.path.lexists(source)
    ]


def gone_note(stored, under, new_clips=()) -> str | None:
    """The line an ingest of ``under`` prints when files of ``stored`` clips ((clip_id,
    source_path, sha256) rows, as the ingest knows them after its run) are gone there
    (None: none are); ``new_clips`` (ids ingested in that run) that hold the same bytes as a
    gone clip are named as its rename."""
    stored = list(stored)
    gone = sorted(gone_clips(stored, under))  # by id
    if not gone:
        return None
    new = set(new_clips)
    by_sha = {sha: clip_id for clip_id, _, sha in gone}
    renamed = {by_sha[sha]: c for c, _, sha in stored if c in new and sha in by_sha}
    named = [f"{c} (now {renamed[c]})" if c in renamed else c for c, _, _ in gone]
    return (
        f"{len(gone)} stored clip{'' if len(gone) == 1 else 's'} whose file is gone: "
        f"{_some(named)}; `mocapdb remove --missing` takes them out with their labels and "
        "predictions"
    )


def remove_clips(
    corpus: Corpus,
    clip_ids=(),
    *,
    missing: bool = False,
    gone_folders: bool = False,
    dry_run: bool = False,
):
    """Remove the clips ``clip_ids`` (and, with ``missing``, every clip whose source file is
    gone) with every row derived from them, in one transaction, then their frames files;
    the :class:`Removal` also says whose files are still there and which models were
    trained on them. ``dry_run``: the same report, nothing changed.

    ``missing`` leaves alone the clips whose whole folder is gone or empty, and refuses:
    that is what an unmounted disk or a folder being copied looks like, and removing them
    would cost their labels (:func:`vanished_folders`). ``gone_folders`` removes them too.

    Raises MocapdbError, before anything changes, if an id is not a stored clip, or if
    ``missing`` finds clips in vanished folders without ``gone_folders``.
    """
    ids = list(dict.fromkeys(str(c) for c in clip_ids))
    stored = corpus.q.remove.clip_sources()
    sources = {clip_id: source for clip_id, source, _ in stored}
    unknown = [c for c in ids if c not in sources]
    if unknown:
        named = _some([repr(c) for c in unknown])
        raise MocapdbError(f"no clip {named} in the database (nothing was removed)")
    if missing:
        gone = gone_clips(stored)
        vanished = [] if gone_folders else vanished_folders([source for _, source, _ in gone])
        if vanished:
            n = sum(os.path.dirname(source) in vanished for _, source, _ in gone)
            raise MocapdbError(
                f"the files of {n} clip{'' if n == 1 else 's'} are gone with their whole "
                f"folder ({_some(vanished)}: missing or empty): is a disk unmounted or a "
                "folder being copied? Nothing was removed; `--gone-folders` removes them too"
            )
        ids = list(dict.fromkeys([*ids, *(c for c, _, _ in gone)]))
    report = Removal(
        removed=sorted(ids),
        file_present=sorted(c for c in ids if os.path.lexists(sources[c])),
        trained_on=dict(corpus.q.remove.models_trained_on(ids=ids)) if ids else {},
        dry_run=dry_run,
    )
    if dry_run or not ids:
        return report
    staged = pa.table({"clip_id": pa.array(report.removed, pa.string())})
    with corpus.staged(staged_removals=staged), corpus.transaction():
        corpus.q.remove.drop_derived.format(ids="staged_removals")()
        corpus.q.remove.remove_clips()
    corpus.refresh_frames_view()
    sweep_orphans(corpus)  # the removed clips' frames files, now pointed to by no row
    return report


def vanished_folders(sources) -> list[str]:
    """The folders of ``sources`` (paths of files that are gone) that are missing or hold
    nothing at all, sorted: not a deleted take (its folder still holds the others) but a
    disk that is not mounted, or a folder moved or being copied."""
    out = []
    for folder in sorted({os.path.dirname(s) for s in sources}):
        try:
            with os.scandir(folder) as entries:
                empty = next(entries, None) is None
        except OSError:  # missing, or no longer a folder we can read
            empty = True
        if empty:
            out.append(folder)
    return out


def _some(names: list[str]) -> str:
    """The first few names, and how many more."""
    more = f" and {len(names) - _NAMED} more" if len(names) > _NAMED else ""
    return ", ".join(names[:_NAMED]) + more


def _within(path: str, root: str) -> bool:
    # Stored source paths are resolved (ingest.scan), so the roots are resolved too.
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)
