"""Methods C and D: a hard vote of four settings, and what breaks its ties (Eq. 11-15).

Step 1 (both): the settings' predicted classes are counted; a class with strictly more
votes than every other wins ("biased towards a specific category": 4-0, 3-1 and 2-1-1 are
decided). Otherwise (2-2, 1-1-1-1) there is a tie and step 2 decides:

- Method C (Eq. 11-12): the class maximising ``A_soft + w * B_soft``, the summed soft scores
  of the A settings plus ``w`` times those of the B settings (paper: ``w = 1``). As in
  Eq. 12 the maximum is over all classes, not only the tied ones.
- Method D (Eq. 13-15): per class ``k`` a one-versus-rest SVM ``N_k`` on the vector of Eq. 14,
  ``p^k = (A-SL12 normalised SIM of k, A-SL13 ..., B-PL04 one-versus-rest decision of k,
  B-PL06 ...)``; the class with the largest ``N_k(p^k)`` wins (Eq. 15). :class:`SVMFusion`
  holds those SVMs; they must be fitted on out-of-fold vectors of the training clips (see
  :class:`mocapdb.models.paper.PaperSuite`).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.svm import SVC
from sklearn.utils.validation import check_is_fitted

from mocapdb.models.folds import FitLog

__all__ = ["SVMFusion", "hard_vote", "score_fusion", "svm_fusion"]


def hard_vote(predictions, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """Step 1: the class with strictly the most votes.

    Parameters
    ----------
    predictions : array-like of int, shape (n, n_settings)
        Each setting's predicted class index in ``[0, n_classes)``.
    n_classes : int

    Returns
    -------
    winner : ndarray of int64, shape (n,)
        The plurality class (meaningless where ``tie``).
    tie : ndarray of bool, shape (n,)
        True where two or more classes share the largest count.

    Examples
    --------
    >>> hard_vote([[0, 0, 1, 2], [0, 0, 1, 1]], 3)
    (array([0, 0]), array([False,  True]))
    """
    P = np.asarray(predictions, dtype=np.int64)
    if P.ndim != 2 or (P.size and (P.min() < 0 or P.max() >= n_classes)):
        raise ValueError(
            f"'predictions' must be a 2-D array of class indices in "
            f"[0, {n_classes}) (got shape {P.shape})"
        )
    counts = np.zeros((len(P), n_classes), dtype=np.int64)
    np.add.at(counts, (np.repeat(np.arange(len(P)), P.shape[1]), P.ravel()), 1)
    top = counts.max(axis=1, keepdims=True)
    return counts.argmax(axis=1), (counts == top).sum(axis=1) > 1


def score_fusion(predictions, soft_a, soft_b, w: float = 1.0):
    """Method C: hard vote, ties broken by ``argmax(sum(soft_a) + w * sum(soft_b))``.

    Parameters
    ----------
    predictions : array-like of int, shape (n, n_settings)
    soft_a, soft_b : sequence of ndarray, each (n, n_classes)
        Soft scores of the A settings and of the B settings (Eq. 11).
    w : float, default 1.0
        Weight of B (Eq. 12).

    Returns
    -------
    labels : ndarray of int64, shape (n,)
        Class indices.
    tie : ndarray of bool, shape (n,)
    fused : ndarray of float64, shape (n, n_classes)
        ``A + w B`` divided by its row total, so rows sum to 1 when the soft scores do.
    """
    A = np.sum(np.asarray(soft_a, dtype=np.float64), axis=0)
    B = np.sum(np.asarray(soft_b, dtype=np.float64), axis=0)
    fused = A + w * B
    winner, tie = hard_vote(predictions, fused.shape[1])
    labels = np.where(tie, fused.argmax(axis=1), winner)
    total = fused.sum(axis=1, keepdims=True)
    return labels, tie, fused / np.where(total > 0, total, 1)


def svm_fusion(predictions, P, fusion: SVMFusion):
    """Method D: hard vote, ties broken by ``argmax_k N_k(p^k)`` (Eq. 15).

    Parameters
    ----------
    predictions : array-like of int, shape (n, n_settings)
    P : ndarray, shape (n, n_classes, n_settings)
        The Eq. 14 vectors of the test clips.
    fusion : SVMFusion
        Fitted on out-of-fold vectors of the training clips.

    Returns
    -------
    labels : ndarray of int64, shape (n,)
    tie : ndarray of bool, shape (n,)
    scores : ndarray of float64, shape (n, n_classes)
        ``N_k(p^k)`` for every clip (computed for all, used only where ``tie``).
    """
    scores = fusion.decision_function(P)
    winner, tie = hard_vote(predictions, scores.shape[1])
    return np.where(tie, scores.argmax(axis=1), winner), tie, scores


class SVMFusion(BaseEstimator):
    """Method D's per-class one-versus-rest SVMs ``N_k`` on the Eq. 14 vectors.

    Parameters
    ----------
    kernel : str, default "rbf"
        Passed to :class:`sklearn.svm.SVC`; the paper does not name one.
    C : float, default 1.0
    gamma : float or "scale", default "scale"
    class_weight : "balanced" or None, default "balanced"
        Each ``N_k`` sees one positive class against ``n_classes - 1``; balancing keeps the
        positives from being ignored (the paper is silent).

    Attributes
    ----------
    svms_ : list of SVC
        ``svms_[k]`` is ``N_k``, trained on ``P[:, k, :]`` with labels ``y == k``.
    fit_log_ : FitLog
        ``("fusion svms", clip_ids)``: the clips whose (out-of-fold) vectors trained them.
    """

    def __init__(self, kernel="rbf", C=1.0, gamma="scale", class_weight="balanced"):
        self.kernel = kernel
        self.C = C
        self.gamma = gamma
        self.class_weight = class_weight

    def fit(self, P, y, clip_ids=None):
        """Fit ``N_k`` for each class.

        Parameters
        ----------
        P : ndarray, shape (n, n_classes, n_settings)
        y : array-like of int, shape (n,)
            Class indices in ``[0, n_classes)``.
        clip_ids : array-like, shape (n,), optional
        """
        P, y = _check_vectors(P), np.asarray(y)
        if y.shape != (len(P),):
            raise ValueError(
                f"'y' must have shape ({len(P)},), one class per vector (got {y.shape})"
            )
        self.svms_ = []
        for k in range(P.shape[1]):
            target = y == k
            if target.all() or not target.any():
                raise ValueError(
                    f"'y' must hold class {k} and some other class for N_{k} "
                    f"(got {int(target.sum())} of {len(y)} clips in class {k})"
                )
            svc = SVC(
                kernel=self.kernel, C=self.C, gamma=self.gamma, class_weight=self.class_weight
            )
            self.svms_.append(svc.fit(P[:, k, :], target))
        self.fit_log_ = FitLog()
        self.fit_log_.add("fusion svms", np.arange(len(y)) if clip_ids is None else clip_ids)
        return self

    def decision_function(self, P) -> np.ndarray:
        """``N_k(p^k)`` for each vector and class, shape (n, n_classes)."""
        check_is_fitted(self, "svms_")
        P = _check_vectors(P)
        if P.shape[1] != len(self.svms_):
            raise ValueError(
                f"'P' must have {len(self.svms_)} classes on axis 1 (got {P.shape[1]})"
            )
        return np.column_stack(
            [svc.decision_function(P[:, k, :]) for k, svc in enumerate(self.svms_)]
        )

    def predict(self, P) -> np.ndarray:
        """Eq. 15: the class index with the largest ``N_k(p^k)``."""
        return self.decision_function(P).argmax(axis=1)


def _check_vectors(P) -> np.ndarray:
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 3 or not np.isfinite(P).all():
        raise ValueError(
            f"'P' must be a finite array of shape (n, n_classes, n_settings) (got shape {P.shape})"
        )
    return P
