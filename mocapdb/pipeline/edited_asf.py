"""An ASF edited in place (the same path, another skeleton) after its subject was stored.

A subject has one skeleton: ``skeletons`` is keyed by subject, and every reader of a clip's
frames (the long view, features, forward kinematics) finds its layout by the clip's subject.
So the edited file can neither be stored beside the old one nor silently replace it, since
the subject's stored clips were read with the old one. What an ingest does instead loses
nothing and never mixes two skeletons under one subject:

- By default a new or changed AMC file of that subject is refused, with a message saying the
  ASF was edited and what to do; the stored clips keep their skeleton, frames and all that
  was computed from them. Adopting the edit silently would change every stored clip's
  features and drop what was computed from them, which only the user may decide.
- With ``--replace`` the edited skeleton is adopted, if the stored clips' frames do not
  depend on the edit: every bone keeps its DOFs (the root its order), which is all an AMC
  reader takes from an ASF, so reading the clips again would give the same values. Its rows
  replace the subject's in one transaction, together with dropping what was computed from
  the clips' features with the old skeleton (codes, strings, histograms, predictions,
  segments, neighbours: bone axes and lengths feed the features).
- An edit that changes DOFs is refused even with ``--replace``: the stored clips would have
  to be read again, and a clip's frames file is keyed by its AMC's sha256 alone, so frames
  read under the new skeleton could not be told apart from the old ones (a reader would see
  both until the commit, and a kill between would leave both).

Giving the edited skeleton a subject id of its own was ruled out: the subject is also the
actor, which the cross-subject protocols split on and ``--subject`` selects; a new id would
put a held-out actor's new clips in the training set.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from mocapdb.corpus import Corpus
from mocapdb.errors import ParseError
from mocapdb.ingest.asf import Skeleton, read_asf
from mocapdb.ingest.limits import ReadLimits
from mocapdb.pipeline.clip_store import skeleton_rows
from mocapdb.pipeline.ingest_tasks import Subject, sha256_of


@dataclass(frozen=True)
class Edit:
    """A stored subject whose ASF, at the path it was stored from, now holds another
    skeleton."""

    subject: str
    asf: Path
    skeleton: Skeleton
    sha256: str
    n_clips: int  # the subject's stored clips, read with the old skeleton
    dof_change: str | None  # the first bone whose DOFs changed (None: adoptable)


def find_edit(db: Corpus, subject: str, known: Subject, limits: ReadLimits) -> Edit | None:
    """The :class:`Edit` of ``subject`` if its ASF at ``known.stored_from`` was edited since
    it was stored, else None (also when the file cannot be read now: the files that need it
    report that)."""
    asf = Path(known.stored_from)
    try:
        sha = sha256_of(asf)
        if sha == known.sha256:
            return None
        skeleton = read_asf(asf, limits=limits)
    except ParseError:
        return None
    if skeleton.content_hash() == known.content_hash:
        return None  # line endings or comments only
    return Edit(
        subject,
        asf,
        skeleton,
        sha,
        db.q.ingest.subject_clip_count(subject=subject),
        _dof_change(db, subject, skeleton),
    )


def _dof_change(db: Corpus, subject: str, skeleton: Skeleton) -> str | None:
    """How the DOFs an AMC reader takes from the ASF differ from the stored skeleton's."""
    old = {"root": tuple(db.q.corpus.root_order(subject=subject))}
    old |= {bone: tuple(d) for bone, _, _, d in db.q.corpus.skeleton_bones(subject=subject) if d}
    new = {"root": tuple(skeleton.root_order)} | {b.name: b.dofs for b in skeleton.bones if b.dofs}
    for bone in sorted(old.keys() | new.keys()):
        before, after = old.get(bone, ()), tuple(new.get(bone, ()))
        if before != after:
            return f"bone {bone!r}: {' '.join(before) or 'none'} -> {' '.join(after) or 'none'}"
    return None


def refusal(edit: Edit, replace: bool) -> str:
    """Why the subject's new and changed files are refused, and what to do."""
    head = (
        f"its skeleton {edit.asf} was edited since subject {edit.subject!r} was stored from "
        f"it, and the subject's {edit.n_clips} stored clips were read with the old one"
    )
    if edit.dof_change is not None:
        return (
            f"{head}; the edit changes DOFs ({edit.dof_change}), so those clips cannot adopt "
            f"it{', even with --replace' if replace else ''}: restore the file, or ingest the "
            "edited skeleton's clips into another database"
        )
    return (
        f"{head}: ingest again with --replace to adopt the edited one for them too, or "
        "restore the file"
    )


def adopt(db: Corpus, edit: Edit, known: Subject) -> Subject:
    """Replace the subject's skeleton by the edited one (see the module's docstring), in one
    transaction; the subject as its next files must match it."""
    rows = skeleton_rows(edit.subject, edit.skeleton, edit.sha256, known.bone_order)
    staged = {
        f"staged_{key}": pa.Table.from_pylist(rows[key]) for key in ("skeletons", "bones", "dofs")
    }
    with db.staged(**staged), db.transaction():
        db.q.ingest.replace_skeleton(subject=edit.subject)
    return dataclasses.replace(
        known, content_hash=edit.skeleton.content_hash(), sha256=edit.sha256, edited=None
    )


def adopted_note(edit: Edit) -> str:
    return (
        f"subject {edit.subject!r}: adopted the edited skeleton {edit.asf} for its "
        f"{edit.n_clips} stored clips; what was computed from them with the old one (codes, "
        "strings, histograms, predictions, segments, neighbours) was dropped"
    )
