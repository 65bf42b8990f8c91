"""A labelled clip set read from the database, as per-clip arrays for the models."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocapdb.corpus import Corpus
from mocapdb.errors import MocapdbError
from mocapdb.kernels.features import Representation, SkeletonLayout, features_each
from mocapdb.pipeline.frames import Layouts, clip_subjects, frame_files, read_frames


@dataclass
class Dataset:
    """Clips with labels, and their feature arrays per representation.

    ``features[rep][i]`` is clip i's (n_frames_i, n_columns) float32 array for representation
    ``rep``; ``parts[rep]`` names the body part of each column.
    """

    clip_ids: np.ndarray
    subjects: np.ndarray
    labels: np.ndarray
    features: dict[str, list[np.ndarray]]
    parts: dict[str, np.ndarray]
    frames: list[np.ndarray] | None = None  # raw values, when asked for

    def __len__(self) -> int:
        return len(self.clip_ids)

    def subset(self, idx) -> Dataset:
        idx = np.asarray(idx)
        return Dataset(
            self.clip_ids[idx],
            self.subjects[idx],
            self.labels[idx],
            {k: [v[i] for i in idx] for k, v in self.features.items()},
            self.parts,
            None if self.frames is None else [self.frames[i] for i in idx],
        )


def labelled_clips(corpus: Corpus, source: str | None) -> list[tuple[str, str]]:
    """(clip_id, label) of every labelled clip of a source (or of all sources)."""
    if source is None:
        rows = corpus.q.corpus.labelled_clips_all()
    else:
        rows = corpus.q.corpus.labelled_clips_of(source=source)
    # A clip stored with a value no step can use (see job.invalid_clips) trains nothing.
    invalid = {clip_id for clip_id, _ in corpus.q.job.invalid_clips()}
    rows = [r for r in rows if r[0] not in invalid]
    if not rows:
        raise MocapdbError(
            f"no labels{'' if source is None else f' of source {source!r}'} "
            "(run `mocapdb labels import` first)"
        )
    return rows


@dataclass(frozen=True)
class DatasetFiles:
    """What reading a :class:`Dataset` needs once the database has been asked: each clip's
    frames file and skeleton layout, small picklable values, so that a worker process (or
    a Dask worker) reads and featurizes the clips without the database."""

    clip_ids: tuple[str, ...]
    subjects: tuple[str, ...]
    labels: tuple[str, ...]
    files: tuple[Path, ...]
    layouts: tuple[SkeletonLayout, ...]
    representations: tuple[str, ...]
    keep_frames: bool = False

    def read(self, batch: int = 64) -> Dataset:
        """The Dataset: frames read ``batch`` clips' files at a time (bounds memory)."""
        reps = [Representation.parse(r) for r in self.representations]
        feats = {str(r): [] for r in reps}
        parts = {}
        raw = [] if self.keep_frames else None
        for i in range(0, len(self.clip_ids), batch):
            chunk = dict(zip(self.clip_ids[i : i + batch], self.files[i : i + batch], strict=True))
            frames = read_frames(chunk)
            for clip_id, layout in zip(chunk, self.layouts[i : i + batch], strict=True):
                for r, (X, p) in zip(
                    reps, features_each(frames[clip_id], layout, reps), strict=True
                ):
                    feats[str(r)].append(X)
                    parts.setdefault(str(r), p)
                if raw is not None:
                    raw.append(frames[clip_id])
        return Dataset(
            np.array(self.clip_ids),
            np.array(self.subjects),
            np.array(self.labels),
            feats,
            parts,
            raw,
        )


def dataset_files(
    corpus: Corpus,
    representations,
    *,
    source: str | None = None,
    clip_ids=None,
    keep_frames: bool = False,
) -> DatasetFiles:
    """What :func:`load_dataset` reads of the database: the labelled clips (or ``clip_ids``,
    unlabelled: label ''), their frames files and layouts."""
    if clip_ids is None:
        rows = labelled_clips(corpus, source)
    else:
        rows = [(c, "") for c in clip_ids]
    ids = [r[0] for r in rows]
    subjects = clip_subjects(corpus, ids)
    files = frame_files(corpus, ids)
    layouts = Layouts(corpus)
    return DatasetFiles(
        tuple(ids),
        tuple(subjects[c] for c in ids),
        tuple(r[1] for r in rows),
        tuple(files[c] for c in ids),
        tuple(layouts[subjects[c]] for c in ids),
        tuple(str(Representation.parse(r)) for r in representations),
        keep_frames,
    )


def load_dataset(
    corpus: Corpus,
    representations,
    *,
    source: str | None = None,
    clip_ids=None,
    keep_frames: bool = False,
) -> Dataset:
    """Features of the labelled clips (or of ``clip_ids``, unlabelled: label '') for each
    representation name in ``representations``. What it needs of the database is read
    first; then the database is released (readers get in): the rest reads Parquet files."""
    files = dataset_files(
        corpus, representations, source=source, clip_ids=clip_ids, keep_frames=keep_frames
    )
    corpus.release()
    return files.read()


def frames_dataset(frames, layout, representations, clip_ids) -> Dataset:
    """Features of one or more raw frame arrays that are not clips of the database (a query
    file, windows of a clip), all with one skeleton layout; no subjects, no labels."""
    if not len(frames):
        raise ValueError("'frames' must hold at least one frame array")
    ids = np.asarray(clip_ids)
    feats, parts = {}, {}
    representations = list(representations)
    computed = [features_each(f, layout, representations) for f in frames]
    for k, r in enumerate(representations):
        feats[r] = [each[k][0] for each in computed]
        parts[r] = computed[0][k][1]
    blank = np.array([""] * len(ids))
    return Dataset(ids, blank, blank, feats, parts)
