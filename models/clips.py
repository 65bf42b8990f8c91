"""The input every model takes: a set of clips, each a variable-length array per representation.

Clips have different lengths, so they do not fit scikit-learn's ``(n_samples, n_features)``
array. Every estimator in :mod:`mocapdb.models` takes instead an object with

- ``features``: a mapping from a representation name (``"raw"``, ``"rotmat+heading+center"``)
  to a sequence of per-clip float arrays of shape ``(n_frames_i, n_columns)``;
- ``parts``: a mapping from the same names to an array of shape ``(n_columns,)`` naming the
  body part of each column (``torso``, ``rhand``, ``lhand``, ``rleg``, ``lleg``);
- ``clip_ids`` (optional): one id per clip, recorded in every estimator's ``fit_log_``.

:class:`mocapdb.pipeline.dataset.Dataset` has these attributes and is accepted as it is; for arrays
that do not come from the database, build a :class:`ClipSet`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["BODY_PARTS", "FULL_BODY", "ClipSet", "as_clipset"]

# Eq. 7 concatenates the part histograms torso first, then right hand, left hand, right leg,
# left leg; this order is used wherever parts are concatenated.
BODY_PARTS = ("torso", "rhand", "lhand", "rleg", "lleg")
# The pseudo-part "full" is every column: the full-body codebook of Method A.
FULL_BODY = "full"


@dataclass(frozen=True, eq=False)
class ClipSet:
    """Clips as per-representation lists of frame arrays.

    Parameters
    ----------
    features : mapping of str to sequence of ndarray
        ``features[rep][i]`` is clip ``i``'s array of shape ``(n_frames_i, n_columns)``.
    parts : mapping of str to ndarray
        ``parts[rep]`` has shape ``(n_columns,)``: the body part of each column.
    clip_ids : ndarray, shape (n_clips,)
        One id per clip; ``0 .. n_clips - 1`` when built by :func:`as_clipset` from an
        object without ids.

    Examples
    --------
    >>> import numpy as np
    >>> clips = ClipSet.from_arrays([np.zeros((5, 2)), np.ones((3, 2))], ["torso", "rleg"])
    >>> len(clips), clips.subset([1]).clip_ids.tolist()
    (2, [1])
    """

    features: Mapping[str, Sequence[np.ndarray]]
    parts: Mapping[str, np.ndarray]
    clip_ids: np.ndarray

    def __len__(self) -> int:
        return len(self.clip_ids)

    @classmethod
    def from_arrays(cls, clips, parts, *, representation: str = "raw", clip_ids=None) -> ClipSet:
        """One representation's clips, e.g. ``ClipSet.from_arrays(frames, parts)``."""
        return as_clipset(cls({representation: list(clips)}, {representation: parts}, clip_ids))

    def subset(self, idx) -> ClipSet:
        """The clips at positions ``idx`` (an int array or a boolean mask), every
        representation."""
        idx = np.arange(len(self))[np.asarray(idx)]
        return ClipSet(
            {rep: [clips[i] for i in idx] for rep, clips in self.features.items()},
            self.parts,
            self.clip_ids[idx],
        )

    def every(self, step: int) -> ClipSet:
        """Every ``step``-th frame of each clip (frames ``0, step, 2 step, ...``), every
        representation, as views of the arrays (nothing is copied); ``self`` for 1."""
        if step == 1:
            return self
        return ClipSet(
            {
                rep: [np.asarray(clip)[::step] for clip in clips]
                for rep, clips in self.features.items()
            },
            self.parts,
            self.clip_ids,
        )

    def clips(self, representation: str) -> list[np.ndarray]:
        """The per-clip arrays of one representation, or a ValueError naming the ones there
        are."""
        if representation not in self.features:
            raise ValueError(
                f"'representation' must be one of the clip set's representations "
                f"{sorted(self.features)} (got {representation!r})"
            )
        return list(self.features[representation])

    def part_columns(self, representation: str, part: str) -> np.ndarray:
        """Boolean mask of the columns of ``part`` (``"full"``: all columns)."""
        parts = np.asarray(self.parts[representation])
        if part == FULL_BODY:
            return np.ones(len(parts), dtype=bool)
        mask = parts == part
        if not mask.any():
            raise ValueError(
                f"'parts' entry {part!r} has no column in representation {representation!r} "
                f"(its parts are {sorted(set(parts.tolist()))})"
            )
        return mask


def as_clipset(X, clip_ids=None) -> ClipSet:
    """Check ``X`` (a :class:`ClipSet`, a ``Dataset`` or anything with ``features`` and
    ``parts``) and return it as a :class:`ClipSet`.

    Parameters
    ----------
    X : object with ``features``, ``parts`` and optionally ``clip_ids``
    clip_ids : array-like, shape (n_clips,), optional
        Overrides ``X.clip_ids``.

    Raises
    ------
    ValueError
        If the representations disagree on the number of clips, a clip is not a 2-D array
        with one column per entry of ``parts``, or the ids are not one per clip.
    """
    features = getattr(X, "features", None)
    parts = getattr(X, "parts", None)
    if not isinstance(features, Mapping) or not isinstance(parts, Mapping) or not features:
        raise ValueError(
            f"'X' must have 'features' and 'parts' mappings keyed by representation, like "
            f"mocapdb.models.ClipSet or mocapdb.pipeline.dataset.Dataset (got {type(X).__name__})"
        )
    sizes = {rep: len(clips) for rep, clips in features.items()}
    if len(set(sizes.values())) != 1:
        raise ValueError(
            f"'X.features' must hold the same clips for every representation "
            f"(got clip counts {sizes})"
        )
    n = next(iter(sizes.values()))
    for rep, clips in features.items():
        if rep not in parts:
            raise ValueError(f"'X.parts' must name the columns of {rep!r} (got {sorted(parts)})")
        width = len(parts[rep])
        for i, clip in enumerate(clips):
            shape = np.shape(clip)
            if len(shape) != 2 or shape[1] != width:
                raise ValueError(
                    f"'X.features[{rep!r}][{i}]' must have shape (n_frames, {width}) (got {shape})"
                )
    if clip_ids is None:
        clip_ids = getattr(X, "clip_ids", None)
    clip_ids = np.arange(n) if clip_ids is None else np.asarray(clip_ids)
    if clip_ids.shape != (n,):
        raise ValueError(
            f"'clip_ids' must hold one id per clip, shape ({n},) (got {clip_ids.shape})"
        )
    return ClipSet(dict(features), {rep: np.asarray(p) for rep, p in parts.items()}, clip_ids)
