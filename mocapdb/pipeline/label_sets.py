"""Importing class labels from a CSV into ``labels(clip_id, label, source)``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pyarrow.compute as pc

from mocapdb.corpus import Corpus, connect
from mocapdb.errors import MocapdbError
from mocapdb.models.decision import UNKNOWN


@dataclass(frozen=True)
class LabelImport:
    source: str
    imported: int
    unknown: list[str]  # clip ids of the CSV that are not in the corpus
    blank: list[int]  # lines of the CSV without a clip id or a label (left out)

    def blank_note(self) -> str:
        shown = ", ".join(map(str, self.blank[:10])) + (" ..." if len(self.blank) > 10 else "")
        rows = f"{len(self.blank)} row{'s' if len(self.blank) > 1 else ''}"
        return f"{rows} without a clip id or a label left out (line {shown})"


def import_labels(
    corpus: Corpus,
    csv_path,
    *,
    clip_column: str = "clip_id",
    label_column: str = "class",
    source: str | None = None,
) -> LabelImport:
    """Replace the label set ``source`` (default: the CSV's stem) with the CSV's rows.

    Rows of clips not in ``clips`` are left out and returned in ``unknown``, rows without a
    clip id or a label (blank or missing) in ``blank`` (their line numbers): never dropped
    silently. Raises MocapdbError when a named column is missing or a clip has two labels.
    """
    csv_path = Path(csv_path)
    source = source or csv_path.stem
    staged, blank = _read_csv(corpus, csv_path, clip_column, label_column)
    with corpus.staged(staged_labels=staged):
        unknown = corpus.q.labels.unknown_clips()
        with corpus.transaction():
            corpus.q.labels.delete_source(source=source)
            corpus.q.labels.insert_known(source=source)
        n = corpus.q.labels.source_size(source=source)
    return LabelImport(source=source, imported=n, unknown=unknown, blank=[int(b) for b in blank])


def label_changes(
    corpus: Corpus,
    csv_path,
    *,
    clip_column: str = "clip_id",
    label_column: str = "class",
    source: str,
) -> dict[str, int]:
    """How the CSV's labels of the corpus's clips differ from the stored set ``source``,
    without importing them: clips ``added`` (in the CSV only), ``removed`` (stored only) and
    ``changed`` (another label). All 0: the same labels. Raises as :func:`import_labels`."""
    staged, _ = _read_csv(corpus, Path(csv_path), clip_column, label_column)
    with corpus.staged(staged_labels=staged):
        return corpus.q.labels.label_changes(source=source)


def check_labels_csv(
    csv_path, *, clip_column: str = "clip_id", label_column: str = "class", corpus=None
) -> None:
    """Raise as :func:`import_labels` would on this CSV (unreadable, a missing column, the
    reserved label, a clip with two labels), before a job reads any motion file: these
    failed only after the whole ingest. ``corpus`` reads it (default: an in-memory one, so
    that a command can check before it makes its database)."""
    own = corpus is None
    corpus = connect() if own else corpus
    try:
        _read_csv(corpus, Path(csv_path), clip_column, label_column)
    finally:
        if own:
            corpus.close()


def _read_csv(corpus: Corpus, csv_path: Path, clip_column: str, label_column: str):
    """The CSV's (clip_id, label) rows as Arrow, checked (columns, the reserved label, one
    label per clip), and the lines of its blank rows."""
    try:
        columns = corpus.q.labels.csv_columns(path=str(csv_path))
    except MocapdbError as e:
        raise MocapdbError(f"{csv_path}: cannot read as CSV: {e}") from e
    for what, col in (("--clip-column", clip_column), ("--label-column", label_column)):
        if col not in columns:
            raise MocapdbError(
                f"{csv_path}: {what} {col!r} is not a column (columns: {', '.join(columns)})"
            )
    # Column names cannot be bound parameters; they are checked against the CSV's header
    # above and quoted as identifiers here.
    names = {"clip_column": _ident(clip_column), "label_column": _ident(label_column)}
    staged = corpus.q.labels.read_labels.format(**names)(path=str(csv_path))
    blank = corpus.q.labels.blank_label_rows.format(**names)(path=str(csv_path))
    reserved = pc.equal(staged.column("label"), UNKNOWN)
    if pc.any(reserved).as_py():
        clip = staged.filter(reserved).column("clip_id")[0].as_py()
        raise MocapdbError(
            f"{csv_path}: clip {clip!r} is labelled {UNKNOWN!r}, the decision predictions "
            "give a clip unlike every class: name that class otherwise"
        )
    with corpus.staged(staged_labels=staged):
        dup = corpus.q.labels.conflicting_labels()
    if dup:
        raise MocapdbError(f"{csv_path}: clip {dup[0]!r} has more than one label in the CSV")
    return staged, blank


def _ident(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'
