"""Method B: an RBF SVM, one-against-one, on concatenated body-part pose histograms
(Eq. 7-10), with the one-versus-rest SVMs that Method D reads its B scores from (Eq. 13).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.svm import SVC
from sklearn.utils import check_random_state
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from mocapdb.models.folds import FitLog, search_folds
from mocapdb.models.svm import (
    KERNELS,
    break_ties,
    class_margins,
    cv_table,
    distances,
    gram,
    kept,
    kernel_scale,
    ovo_votes,
    select_svm,
)

__all__ = ["PoseHistogramSVM"]


class PoseHistogramSVM(ClassifierMixin, BaseEstimator):
    """Kernel SVM on pose histograms with C and gamma chosen by cross-validation.

    Parameters
    ----------
    kernel : {"rbf", "hellinger", "chi2"}, default "rbf"
        "rbf" is the paper's Gaussian kernel; the others are histogram kernels (see
        :mod:`mocapdb.models.svm`).
    C_grid : sequence of float, default (0.1, 1, 10, 100, 1000)
    gamma_grid : sequence of float, default (0.001, 0.01, 0.1, 1, 10)
        Multiples of the data's scale: ``gamma = g / mean pairwise distance`` of the
        training histograms (:func:`mocapdb.models.svm.kernel_scale`); the distance is the
        kernel's (squared Euclidean for "rbf").
    n_splits : int, default 5
        Cross-validation folds for the grid search; fewer when the smallest class has fewer
        clips (or, with ``groups``, when there are fewer groups). Classes of 1 clip are never
        held out (:func:`mocapdb.models.folds.search_folds`); when no class has 2 clips the
        search cannot rank settings and ``(fallback_C, fallback_gamma)`` is used. A
        one-cell grid is used as it is.
    fallback_C, fallback_gamma : float, default 10.0, 1.0
    ovr : bool, default False
        Also fit one-versus-rest SVMs (same kernel, gamma and C) for :meth:`ovr_decision`.
    random_state : None, int or numpy.random.RandomState
        Shuffles the grid-search folds.

    Attributes
    ----------
    classes_ : ndarray, shape (n_classes,)
    C_, gamma_ : float
        The chosen C and the absolute gamma.
    cv_results_ : dict
        Columns ``setting`` (g), ``C``, ``accuracy`` (pooled held-out) and ``margin`` (mean
        held-out margin), one entry per cell of the grid search (empty on the fallback;
        see :func:`mocapdb.models.svm.select_svm`, :func:`mocapdb.models.svm.cv_table`).
    fit_log_ : FitLog
        ``("svm", clip_ids)``; the grid search only ever sees the same clips.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> H = rng.dirichlet(np.ones(8), size=30); y = np.repeat(["a", "b", "c"], 10)
    >>> H[y == "a", 0] += 1; H /= H.sum(1, keepdims=True)
    >>> clf = PoseHistogramSVM(random_state=0).fit(H, y)
    >>> bool(np.allclose(clf.soft_scores(H).sum(1), 1))
    True
    """

    def __init__(
        self,
        kernel="rbf",
        C_grid=(0.1, 1.0, 10.0, 100.0, 1000.0),
        gamma_grid=(0.001, 0.01, 0.1, 1.0, 10.0),
        n_splits=5,
        fallback_C=10.0,
        fallback_gamma=1.0,
        ovr=False,
        random_state=None,
    ):
        self.kernel = kernel
        self.C_grid = C_grid
        self.gamma_grid = gamma_grid
        self.n_splits = n_splits
        self.fallback_C = fallback_C
        self.fallback_gamma = fallback_gamma
        self.ovr = ovr
        self.random_state = random_state

    def fit(self, H, y, clip_ids=None, groups=None, *, distances_=None):
        """Select (C, gamma) by cross-validation on ``H`` only, then fit on all of it.

        Parameters
        ----------
        H : array-like, shape (n_clips, n_bins)
            Pose histograms (:func:`mocapdb.models.codebook_encoder.histograms`).
        y : array-like, shape (n_clips,)
        clip_ids : array-like, shape (n_clips,), optional
            Recorded in ``fit_log_``; default ``0 .. n_clips - 1``.
        groups : array-like, shape (n_clips,), optional
            E.g. subjects: the grid search then holds out whole groups
            (:func:`mocapdb.models.folds.inner_folds`).
        distances_ : ndarray, shape (n_clips, n_clips), optional
            ``distances(H, H, kernel)`` where the caller has it already (the improved model's
            search computed it for the selected levels).
        """
        if self.kernel not in KERNELS:
            raise ValueError(f"'kernel' must be one of {KERNELS} (got {self.kernel!r})")
        for name in ("C_grid", "gamma_grid"):
            grid = np.asarray(getattr(self, name), dtype=np.float64)
            if grid.ndim != 1 or not len(grid) or (grid <= 0).any():
                raise ValueError(
                    f"'{name}' must be a non-empty sequence of numbers > 0 "
                    f"(got {getattr(self, name)!r})"
                )
        H, y = validate_data(self, H, y, dtype=np.float64)
        check_classification_targets(y)
        if self.kernel != "rbf" and (H < 0).any():
            raise ValueError(
                f"'H' must be non-negative for kernel {self.kernel!r} (got min {H.min()})"
            )
        self.classes_, yi = np.unique(y, return_inverse=True)
        if len(self.classes_) < 2:
            raise ValueError(f"'y' must hold at least 2 classes (got {len(self.classes_)} class)")
        rng = check_random_state(self.random_state)
        D = distances(H, H, self.kernel) if distances_ is None else distances_
        scale = kernel_scale(D)
        self.cv_results_ = {}
        if len(self.C_grid) * len(self.gamma_grid) == 1:
            g, C = self.gamma_grid[0], self.C_grid[0]
        elif folds := search_folds(yi, self.n_splits, rng, groups):
            grams = [(g, np.exp(-g * scale * D)) for g in self.gamma_grid]
            g, C, table = select_svm(grams, yi, self.C_grid, folds)
            self.cv_results_ = cv_table(table)
        else:
            g, C = self.fallback_gamma, self.fallback_C
        self.C_, self.gamma_ = float(C), float(g * scale)
        self.H_fit_ = H
        K = np.exp(-self.gamma_ * D)
        self.svc_ = SVC(kernel="precomputed", C=self.C_, decision_function_shape="ovo")
        self.svc_.fit(K, yi)
        if self.ovr:
            self.ovr_ = [
                SVC(kernel="precomputed", C=self.C_).fit(K, yi == k)
                for k in range(len(self.classes_))
            ]
        self.fit_log_ = FitLog()
        self.fit_log_.add("svm", np.arange(len(y)) if clip_ids is None else clip_ids)
        return self

    def _gram(self, H) -> np.ndarray:
        """Kernel values against the training rows; only the support vectors' columns are
        computed (the SVMs read no others), which matters for thousands of rows."""
        check_is_fitted(self, "svc_")
        H = validate_data(self, H, dtype=np.float64, reset=False)
        svcs = [self.svc_, *getattr(self, "ovr_", [])]
        cols = np.unique(np.concatenate([svc.support_ for svc in svcs]))
        K = np.zeros((len(H), len(self.H_fit_)))
        support = kept(self.H_fit_, ("rows", cols.tobytes()), lambda: self.H_fit_[cols])
        K[:, cols] = gram(H, support, self.kernel, self.gamma_, fitted=True)
        return K

    def _votes(self, H):
        K = self._gram(H)  # first: it checks that the estimator is fitted
        return ovo_votes(self.svc_, K)

    def soft_scores(self, H) -> np.ndarray:
        """The paper's soft scores: each class's Eq. 10 votes divided by the number of binary
        classifiers, ``n_classes (n_classes - 1) / 2``; rows sum to 1. Shape (n, n_classes)."""
        votes, _ = self._votes(H)
        return votes / votes.sum(axis=1, keepdims=True)

    def decision_function(self, H) -> np.ndarray:
        """scikit-learn's convention: shape (n, n_classes), the votes plus the squashed summed
        decision values (:func:`mocapdb.models.svm.break_ties`), whose argmax is
        :meth:`predict`; for 2 classes a vector, positive for ``classes_[1]``."""
        votes, conf = self._votes(H)
        scores = break_ties(votes, conf)
        return scores[:, 1] - scores[:, 0] if len(self.classes_) == 2 else scores

    def predict(self, H) -> np.ndarray:
        """The class with the most votes; ties broken by the summed decision values, as
        scikit-learn's ``break_ties=True`` does (which it offers only for "ovr" shape)."""
        votes, conf = self._votes(H)
        return self.classes_[np.argmax(break_ties(votes, conf), axis=1)]

    def predict_scores(self, H) -> tuple[np.ndarray, np.ndarray]:
        """(predict(H), soft_scores(H)) from one kernel evaluation."""
        votes, conf = self._votes(H)
        return (
            self.classes_[np.argmax(break_ties(votes, conf), axis=1)],
            votes / votes.sum(axis=1, keepdims=True),
        )

    def class_margins(self, H) -> np.ndarray:
        """Every class's weakest pairwise win, shape (n, n_classes): the smallest decision
        value of the class's n_classes - 1 one-against-one SVMs, signed towards it. Positive
        only for a class that beat every other one; a row's maximum is its clearest winner
        (the segmenter scores candidate frame ranges with it)."""
        return class_margins(self.svc_, self._gram(H))[1]

    def weakest_margin(self, H) -> tuple[np.ndarray, np.ndarray]:
        """(predicted class index, its weakest pairwise win): the smallest decision value of
        the predicted class's n_classes - 1 one-against-one SVMs, signed towards it. Positive
        when it beat every other class; around 1 or more when no contest was close."""
        pred, M, _ = class_margins(self.svc_, self._gram(H))
        return pred, M[np.arange(len(pred)), pred]

    def ovr_decision(self, H) -> np.ndarray:
        """Eq. 13: ``w^T phi(x) + b`` of each class's one-versus-rest SVM, shape
        (n, n_classes); positive means "class k". Needs ``ovr=True``."""
        if not self.ovr:
            raise ValueError("'ovr' must be True to compute one-versus-rest decisions (got False)")
        K = self._gram(H)
        return np.column_stack([svc.decision_function(K) for svc in self.ovr_])
