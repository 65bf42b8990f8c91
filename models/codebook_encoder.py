"""Per-part TSVQ codebooks fitted on training clips, and the strings and histograms built
from their codes.

:class:`CodebookEncoder` is the unsupervised first stage of every model here: it fits one
balanced TSVQ tree per part ("full" = all columns, for Method A's motion strings, and the
five body parts, for Method B's pose histograms) on the frames of the training clips only,
and encodes clips by greedy descent to the deepest level. Because greedy codes have the
prefix property (the level-``l`` code is the deepest code ``>> (depth - l)``), one encoding
gives every level: :func:`motion_strings` and :func:`histograms` take the deepest codes and a
level.

The paper encodes with the nearest codeword of the level (full search). Greedy descent is
used here because it makes all levels one pass and is what the SQL pipeline stores; the two
differ on a few percent of frames near cell boundaries.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from mocapdb.kernels.tsvq import encode_greedy, fit_tsvq
from mocapdb.models.clips import BODY_PARTS, FULL_BODY, as_clipset

__all__ = ["CodebookEncoder", "FrameStack", "histograms", "motion_strings"]


class FrameStack:
    """Every clip's frames of a representation, stacked once and shared.

    An improved model fits and applies several codebook sets per representation; each used to
    concatenate the clips' frames and copy its part's columns out of them again (on HDM05
    cross-subject about as much CPU as its greedy descent). A stack is made per clip set and
    handed to :meth:`CodebookEncoder.fit` and :meth:`CodebookEncoder.transform`.

    Parameters
    ----------
    X : ClipSet or Dataset

    Examples
    --------
    >>> from mocapdb.models.clips import ClipSet
    >>> stack = FrameStack(ClipSet.from_arrays([np.zeros((5, 2)), np.ones((3, 2))], ["a", "b"]))
    >>> frames, lengths = stack("raw")
    >>> frames.shape, lengths.tolist()
    ((8, 2), [5, 3])
    """

    def __init__(self, X):
        self.X = as_clipset(X)
        self._stacks: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, representation: str) -> tuple[np.ndarray, np.ndarray]:
        """(frames (n_frames_total, n_columns), frames per clip (n_clips,) int64)."""
        if representation not in self._stacks:
            clips = self.X.clips(representation)
            lengths = np.array([len(c) for c in clips], dtype=np.int64)
            frames = np.concatenate(clips) if clips else np.zeros((0, 0), dtype=np.float32)
            self._stacks[representation] = frames, lengths
        return self._stacks[representation]


class CodebookEncoder(BaseEstimator):
    """One TSVQ codebook tree per part, fitted on the frames of the training clips.

    Parameters
    ----------
    representation : str, default "raw"
        Key of ``X.features`` whose frames are quantized (the paper: ``"raw"``).
    parts : sequence of str, default ("full", "torso", "rhand", "lhand", "rleg", "lleg")
        Parts to fit a codebook for; ``"full"`` is every column.
    depth : int, default 13
        Tree depth of the ``"full"`` codebook (the paper's strings use levels 10-13).
    part_depth : int or None, default None
        Tree depth of the body-part codebooks; None means ``depth``. The paper's histograms
        use levels 3-6, so a shallow part tree saves fitting time.
    subsample : int, default 4
        Fit each tree on every ``subsample``-th training frame (the concatenated frames of all
        training clips); encoding always uses every frame.
    n_iter : int, default 20
        Maximum Lloyd iterations per level.
    random_state : None, int or numpy.random.RandomState
        Seeds the split directions; each part gets its own seed drawn from it.

    Attributes
    ----------
    trees_ : dict of str to TSVQTree
        The fitted tree of each part.
    depths_ : dict of str to int
        Depth of each part's tree (the level of the codes :meth:`transform` returns).
    columns_ : dict of str to ndarray of bool
        The columns of the representation each part's tree quantizes.
    fit_log_ : list of (str, ndarray)
        ``("codebook <representation>/<part>", clip_ids)`` for each tree: the clips whose
        frames the tree was fitted on.

    Examples
    --------
    >>> import numpy as np
    >>> from mocapdb.models.clips import ClipSet
    >>> rng = np.random.default_rng(0)
    >>> X = ClipSet.from_arrays([rng.normal(size=(40, 4)) for _ in range(3)],
    ...                         ["torso", "torso", "rleg", "rleg"])
    >>> enc = CodebookEncoder(parts=("full", "rleg"), depth=5, subsample=1, random_state=0)
    >>> codes = enc.fit(X).transform(X)
    >>> sorted(codes), len(codes["full"]), int(codes["full"][0].max()) < 2**5
    (['full', 'rleg'], 3, True)
    """

    def __init__(
        self,
        representation="raw",
        parts=(FULL_BODY, *BODY_PARTS),
        depth=13,
        part_depth=None,
        subsample=4,
        n_iter=20,
        random_state=None,
    ):
        self.representation = representation
        self.parts = parts
        self.depth = depth
        self.part_depth = part_depth
        self.subsample = subsample
        self.n_iter = n_iter
        self.random_state = random_state

    def fit(self, X, y=None, clip_ids=None, stack=None):
        """Fit one tree per part on the frames of the clips in ``X``; ``y`` is ignored.

        Parameters
        ----------
        X : ClipSet or Dataset
            The training clips (see :mod:`mocapdb.models.clips`).
        y : ignored
        clip_ids : array-like, optional
            Overrides ``X.clip_ids`` in ``fit_log_``.
        stack : FrameStack, optional
            ``FrameStack(X)``, shared with other encoders of the same clips.
        """
        X = as_clipset(X, clip_ids)
        parts = _check_parts(self.parts)
        depth = _check_int("depth", self.depth, 1, 31)
        part_depth = (
            depth if self.part_depth is None else _check_int("part_depth", self.part_depth, 1, 31)
        )
        _check_int("subsample", self.subsample, 1)
        rng = check_random_state(self.random_state)
        frames, lengths = (stack or FrameStack(X))(self.representation)
        if not len(lengths):
            raise ValueError("'X' must hold at least 1 clip to fit codebooks (got 0)")
        if not len(frames[:: self.subsample]):
            raise ValueError(
                f"'X' must have at least 1 frame after subsample={self.subsample} (got 0)"
            )
        # Rows picked before columns: each part copies a quarter of the frames, not all.
        frames = frames[:: self.subsample]
        # One seed per part drawn in a fixed order, so adding a part leaves the others alone.
        seeds = rng.randint(0, 2**31 - 1, size=len(parts))
        self.trees_, self.depths_, self.columns_, self.fit_log_ = {}, {}, {}, []
        for part, seed in zip(parts, seeds, strict=True):
            cols = X.part_columns(self.representation, part)
            d = depth if part == FULL_BODY else part_depth
            self.trees_[part] = fit_tsvq(
                frames[:, _columns(cols)], d, n_iter=self.n_iter, random_state=int(seed)
            )
            self.depths_[part] = d
            self.columns_[part] = cols
            self.fit_log_.append((f"codebook {self.representation}/{part}", X.clip_ids.copy()))
        return self

    def transform(self, X, stack=None) -> dict[str, list[np.ndarray]]:
        """Deepest greedy codes of every frame, per part.

        Parameters
        ----------
        X : ClipSet or Dataset
        stack : FrameStack, optional
            ``FrameStack(X)``, shared with other encoders of the same clips.

        Returns
        -------
        dict of str to list of ndarray
            ``codes[part][i]`` is clip ``i``'s int64 codes, shape ``(n_frames_i,)``, in
            ``[0, 2**depths_[part])``.
        """
        check_is_fitted(self, "trees_")
        # One encoder call over all frames: the per-call overhead dominates short clips.
        frames, lengths = (stack or FrameStack(X))(self.representation)
        if not len(lengths):
            return {part: [] for part in self.trees_}
        splits = np.cumsum(lengths)[:-1]
        return {
            part: np.split(encode_greedy(tree, frames[:, _columns(self.columns_[part])]), splits)
            for part, tree in self.trees_.items()
        }

    def fit_transform(self, X, y=None, clip_ids=None):
        return self.fit(X, y, clip_ids).transform(X)


def motion_strings(codes: Sequence[np.ndarray], level: int, *, depth: int) -> list[np.ndarray]:
    """The paper's motion strings: codes at ``level`` with runs of equal codes collapsed.

    Parameters
    ----------
    codes : sequence of ndarray of int
        Per-clip deepest codes, shape ``(n_frames_i,)``, at level ``depth``.
    level : int
        String level, ``0 <= level <= depth``.
    depth : int
        Level of ``codes``.

    Returns
    -------
    list of ndarray of int64
        One string per clip: the level-``level`` code of each run of equal codes.

    Examples
    --------
    >>> [s.tolist() for s in motion_strings([np.array([4, 5, 5, 2, 3, 4])], 2, depth=3)]
    [[2, 1, 2]]
    """
    shift = _check_level(level, depth)
    out = []
    for c in codes:
        c = np.asarray(c, dtype=np.int64) >> shift
        keep = np.ones(len(c), dtype=bool)
        keep[1:] = c[1:] != c[:-1]
        out.append(c[keep])
    return out


def histograms(
    codes_by_part: Mapping[str, Sequence[np.ndarray]],
    parts: Sequence[str],
    level: int,
    *,
    depth: int | Mapping[str, int],
) -> np.ndarray:
    """Concatenated normalised codeword histograms of the parts (Eq. 7).

    Parameters
    ----------
    codes_by_part : mapping of str to sequence of ndarray
        ``codes_by_part[part][i]``: clip ``i``'s deepest codes for ``part``.
    parts : sequence of str
        Parts to concatenate, in order (Eq. 7: torso, rhand, lhand, rleg, lleg).
    level : int
        Histogram level: ``2**level`` bins per part.
    depth : int or mapping of str to int
        Level of the codes (per part when a mapping, e.g. ``CodebookEncoder.depths_``).

    Returns
    -------
    ndarray of float64, shape (n_clips, len(parts) * 2**level)
        Each part's block sums to 1 (0 for a clip with no frames).

    Examples
    --------
    >>> h = histograms({"rleg": [np.array([0, 1, 3, 3])]}, ["rleg"], 1, depth=2)
    >>> h.tolist()
    [[0.5, 0.5]]
    """
    blocks = []
    for part in parts:
        if part not in codes_by_part:
            raise ValueError(f"'parts' entry {part!r} has no codes (got {sorted(codes_by_part)})")
        d = depth[part] if isinstance(depth, Mapping) else depth
        shift = _check_level(level, d)
        bins = 2**level
        rows = []
        for c in codes_by_part[part]:
            h = np.bincount(np.asarray(c, dtype=np.int64) >> shift, minlength=bins)
            rows.append(h / max(len(c), 1))
        blocks.append(np.array(rows, dtype=np.float64).reshape(-1, bins))
    return np.concatenate(blocks, axis=1)


def _columns(mask: np.ndarray):
    """A part's columns as a slice when they are one run (a view, not a copy), else the
    boolean mask itself."""
    idx = np.flatnonzero(mask)
    if len(idx) and idx[-1] - idx[0] + 1 == len(idx):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return mask


def _check_parts(parts) -> tuple[str, ...]:
    if isinstance(parts, str) or not isinstance(parts, Sequence) or not parts:
        raise ValueError(f"'parts' must be a non-empty sequence of part names (got {parts!r})")
    allowed = (FULL_BODY, *BODY_PARTS)
    bad = [p for p in parts if p not in allowed]
    if bad or len(set(parts)) != len(parts):
        raise ValueError(f"'parts' must be distinct names from {allowed} (got {tuple(parts)})")
    return tuple(parts)


def _check_int(name: str, value, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"'{name}' must be an int (got {value!r})")
    if value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"'{name}' must be {bound} (got {value})")
    return int(value)


def _check_level(level, depth: int) -> int:
    """Shift that turns depth-``depth`` codes into level-``level`` codes."""
    return depth - _check_int("level", level, 0, depth)
