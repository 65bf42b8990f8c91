"""A classifier of frame ranges that knows what a range across a boundary looks like.

Segmenting a long clip means choosing frame ranges and a label for each. A whole-clip
classifier is a poor judge of candidate ranges for two reasons, both measured in
``bench/segment.py``:

1. It is as confident on a range that spans two motions as on one that does not, so a
   partition that maximises its scores has no reason to cut there.
2. Its pose features are centred per clip (each clip's mean pose subtracted): every candidate
   range would need its own encoding, and centring over the whole long clip instead drops
   its accuracy on the true ranges of HDM05 test sequences from 100% to 61%.

:class:`RangeClassifier` fixes both. It is an :class:`ImprovedClassifier` on *uncentred*
``rotmat+heading`` pose and ``rotmat+heading+vel4`` velocity codebooks, so a range's
features are a slice of the clip's and one encoding gives every candidate's histogram
(:meth:`ImprovedClassifier.range_histograms`). It is trained on

- the whole training clips, with their class;
- ``n_crops`` random crops of each (40-100% of its frames, at least ``min_frames``), with
  its class: segments are often parts of a motion;
- mixes: the tail of one training clip joined to the head of a clip of another class by the
  same actor (25-75% of each), as the extra class :data:`MIXED`, ``mix_ratio`` of them per
  training clip. A range across a boundary then loses its contest against :data:`MIXED`.

Crops and mixes are slices and joins of the feature arrays; at a join the 4-frame velocity
differences straddle the two clips, as they do at a real boundary.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from mocapdb.models.clips import ClipSet, as_clipset
from mocapdb.models.folds import FitLog
from mocapdb.models.improved import ImprovedClassifier
from mocapdb.models.range_scores import RangeScorer

__all__ = ["MIXED", "RangeClassifier"]

MIXED = "~mixed"  # sorts after letters, so the real classes keep their order


class RangeClassifier(ClassifierMixin, BaseEstimator):
    """Scores candidate frame ranges of a clip per class, ranges across boundaries low.

    Parameters
    ----------
    pose_representation, velocity_representation : str
        Uncentred representations (``center`` would make every range need its own
        encoding), default ``"rotmat+heading"`` and ``"rotmat+heading+vel4"``.
    n_crops : int, default 2
        Random crops per training clip.
    mix_ratio : float, default 0.5
        Mixes per training clip.
    min_frames : int, default 48
        Shortest crop.
    n_codebooks : int, default 1
        Independent codebook sets (see :class:`ImprovedClassifier`). One set: as accurate in
        ``bench/segment.py`` as three (fresh set over seeds 0-2: 90.2-92.2% against 90.5%
        for three, seeds 0-1), and a third of the histograms to score per candidate range.
    random_state : None, int or numpy.random.RandomState

    Attributes
    ----------
    classes_ : ndarray
        The real classes (without :data:`MIXED`), sorted.
    clf_ : ImprovedClassifier
        Fitted on the whole clips, crops and mixes (Hellinger kernel only: its Gram matrix
        is one matrix product, which matters for thousands of candidate ranges).
    encoders_ : list of (str, CodebookEncoder)
        ``clf_``'s codebooks.
    fit_log_ : FitLog

    Examples
    --------
    >>> clf = RangeClassifier(random_state=0)  # doctest: +SKIP
    >>> clf.fit(train, train.labels, groups=train.subjects)  # doctest: +SKIP
    >>> clf.range_margins(one_long_clip, [0, 120], [120, 480])  # doctest: +SKIP
    """

    def __init__(
        self,
        pose_representation="rotmat+heading",
        velocity_representation="rotmat+heading+vel4",
        n_crops=2,
        mix_ratio=0.5,
        min_frames=48,
        n_codebooks=1,
        random_state=None,
    ):
        self.pose_representation = pose_representation
        self.velocity_representation = velocity_representation
        self.n_crops = n_crops
        self.mix_ratio = mix_ratio
        self.min_frames = min_frames
        self.n_codebooks = n_codebooks
        self.random_state = random_state

    @property
    def encoders_(self):
        check_is_fitted(self, "clf_")
        return self.clf_.encoders_

    def fit(self, X, y, clip_ids=None, groups=None):
        """Fit on the clips of ``X``, their crops and mixes; ``groups`` (e.g. subjects)
        keep mixes within an actor and make the inner cross-validation hold out actors."""
        X = as_clipset(X, clip_ids)
        y = np.asarray(y)
        if y.shape != (len(X),):
            raise ValueError(f"'y' must have one label per clip, shape ({len(X)},) (got {y.shape})")
        if MIXED in set(y.tolist()):
            raise ValueError(f"'y' must not use the reserved class name {MIXED!r}")
        for name, rep in (
            ("pose", self.pose_representation),
            ("velocity", self.velocity_representation),
        ):
            if rep is not None and "center" in str(rep).split("+"):
                raise ValueError(f"'{name}_representation' must be uncentred (got {rep!r})")
        rng = check_random_state(self.random_state)
        g = np.asarray(groups) if groups is not None else np.zeros(len(X), dtype=int)
        A, ya, ga = self._augment(X, y, g, rng)
        self.clf_ = ImprovedClassifier(
            pose_representation=self.pose_representation,
            velocity_representation=self.velocity_representation,
            kernels=("hellinger",),
            n_codebooks=self.n_codebooks,
            n_iter=20,  # the segmenter's constants were tuned with these codebooks
            frame_step=1,  # ... and histograms of every frame
            novelty_view=None,  # it only scores ranges: no open-set decision
            random_state=int(rng.randint(0, 2**31 - 1)),
        )
        self.clf_.fit(A, ya, groups=ga if groups is not None else None)
        self.classes_ = self.clf_.classes_[self.clf_.classes_ != MIXED]
        self.fit_log_ = FitLog()
        self.fit_log_.extend_from("range classifier ", self.clf_.fit_log_)
        return self

    def _augment(self, X: ClipSet, y, groups, rng):
        reps = [r for r in (self.pose_representation, self.velocity_representation) if r]
        missing = [r for r in reps if r not in X.features]
        if missing:
            raise ValueError(f"'X' lacks the representations {missing} (has {sorted(X.features)})")
        lengths = np.array([len(c) for c in X.features[reps[0]]])
        pieces = []  # (source clip ids, [(clip index, first, end), ...], label, group)
        for i, n in enumerate(lengths):
            pieces.append(([i], [(i, 0, n)], y[i], groups[i]))
            for _ in range(self.n_crops):
                m = min(n, max(self.min_frames, int(n * rng.uniform(0.4, 1.0))))
                a = int(rng.randint(0, n - m + 1))
                pieces.append(([i], [(i, a, a + m)], y[i], groups[i]))
        by_group = {}
        for i, gr in enumerate(groups):
            by_group.setdefault(gr, []).append(i)
        for _ in range(int(round(self.mix_ratio * len(X)))):
            members = by_group[list(by_group)[rng.randint(len(by_group))]]
            if len(members) < 2:
                continue
            i, j = rng.choice(members, 2, replace=False)
            if y[i] == y[j]:
                continue  # a draw of one class is no mix; the count is approximate
            la = max(1, int(lengths[i] * rng.uniform(0.25, 0.75)))
            lb = max(1, int(lengths[j] * rng.uniform(0.25, 0.75)))
            pieces.append(
                ([i, j], [(i, lengths[i] - la, lengths[i]), (j, 0, lb)], MIXED, groups[i])
            )
        features = {
            rep: [
                np.concatenate([X.features[rep][k][a:b] for k, a, b in spans])
                for _, spans, _, _ in pieces
            ]
            for rep in reps
        }
        ids = np.array([X.clip_ids[src[0]] for src, _, _, _ in pieces])
        A = ClipSet(features, {r: X.parts[r] for r in reps}, ids)
        return A, np.array([p[2] for p in pieces]), np.array([p[3] for p in pieces])

    def range_margins(self, X, starts, ends) -> np.ndarray:
        """Each real class's weakest pairwise win (its contest against :data:`MIXED`
        included) on frame ranges ``[starts[i], ends[i])`` of the single clip in ``X``,
        shape (n_ranges, len(classes_))."""
        check_is_fitted(self, "clf_")
        M = self.clf_.range_margins(X, starts, ends)
        return M[:, self.clf_.classes_ != MIXED]

    def range_scorer(self, uncentred, points=None) -> RangeScorer:
        """:meth:`range_margins` for many ranges of one clip whose features per
        representation are ``uncentred`` (name -> (n_frames, n_columns)), ranges ending on
        ``points`` (default: any frame): see
        :class:`mocapdb.models.range_scores.RangeScorer`."""
        check_is_fitted(self, "clf_")
        return RangeScorer(self.clf_, uncentred, points, columns=self.clf_.classes_ != MIXED)

    def predict(self, X) -> np.ndarray:
        """The best real class of each whole clip."""
        check_is_fitted(self, "clf_")
        M = self.clf_.class_margins(as_clipset(X))[:, self.clf_.classes_ != MIXED]
        return self.classes_[M.argmax(axis=1)]
