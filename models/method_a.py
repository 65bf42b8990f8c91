"""Method A: motion-string similarity to the training clips of each class (Eq. 5-6).

For a test string and each class ``k``, MAX is the mean MLM and SIM the mean SRP over the
training strings of ``k`` (Eq. 5); the class with the largest value wins. The soft scores
are the one-against-one votes of Eq. 6 (class ``k`` gets a vote for every class ``m`` with a
strictly smaller value), normalised to sum to 1.

The similarities come from :func:`mocapdb.kernels.similarity.similarity_matrix` with the test
string as ``S1`` and the training string as ``S2``, the paper's convention (TEM, and so SRP,
is not symmetric when two strings end alike).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.validation import check_is_fitted

from mocapdb.kernels.similarity import similarity_matrix
from mocapdb.models.folds import FitLog

__all__ = ["MotionStringClassifier", "class_means", "normalise_rows", "vote_scores"]

_PARAMETERS = ("sim", "max")


def class_means(values: np.ndarray, train_labels, classes) -> np.ndarray:
    """Eq. 5: the mean of ``values`` over the training strings of each class.

    Parameters
    ----------
    values : ndarray, shape (n_test, n_train)
        MLM (for MAX) or SRP (for SIM) of each test string against each training string.
    train_labels : array-like, shape (n_train,)
    classes : array-like, shape (n_classes,)

    Returns
    -------
    ndarray of float64, shape (n_test, n_classes)
        0 for a class with no training string (no evidence for it).
    """
    values = np.asarray(values, dtype=np.float64)
    train_labels = np.asarray(train_labels)
    onehot = (train_labels[:, None] == np.asarray(classes)[None, :]).astype(np.float64)
    counts = onehot.sum(axis=0)
    return (values @ onehot) / np.maximum(counts, 1)


def vote_scores(values: np.ndarray) -> np.ndarray:
    """Eq. 6: one-against-one votes of per-class values, normalised to sum to 1.

    Class ``k`` gets one vote for every other class whose value is strictly smaller. Rows
    where every class has the same value (no votes at all) get uniform scores.

    Parameters
    ----------
    values : ndarray, shape (n, n_classes)

    Returns
    -------
    ndarray of float64, shape (n, n_classes)

    Examples
    --------
    >>> vote_scores(np.array([[3.0, 1.0, 2.0]])).tolist()
    [[0.6666666666666666, 0.0, 0.3333333333333333]]
    """
    values = np.asarray(values, dtype=np.float64)
    votes = (values[:, :, None] > values[:, None, :]).sum(axis=2).astype(np.float64)
    return normalise_rows(votes)


def normalise_rows(values: np.ndarray) -> np.ndarray:
    """Each row divided by its sum; a row summing to 0 becomes uniform.

    Method D's "normalized SIM parameter values" (Sec. III-D): the paper does not say how it
    normalises; dividing by the row sum puts SIM on the same 0-1 scale as the votes.
    """
    values = np.asarray(values, dtype=np.float64)
    total = values.sum(axis=1, keepdims=True)
    uniform = np.full_like(values, 1.0 / max(values.shape[1], 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, values / np.where(total > 0, total, 1), uniform)


class MotionStringClassifier(ClassifierMixin, BaseEstimator):
    """Standalone Method A over motion strings of one level.

    Parameters
    ----------
    parameter : {"sim", "max"}, default "sim"
        Which Eq. 5 value :meth:`predict`, :meth:`decision_function` and :meth:`soft_scores`
        use: SIM (mean SRP) or MAX (mean MLM).

    Attributes
    ----------
    classes_ : ndarray, shape (n_classes,)
    strings_ : list of ndarray
        The training strings (Method A's "fit" is keeping them, by class).
    labels_ : ndarray, shape (n_train,)
    fit_log_ : FitLog
        ``("A class sets", clip_ids)``.

    Examples
    --------
    >>> clf = MotionStringClassifier().fit([[1, 2, 3, 4], [7, 8, 9]], ["walk", "run"])
    >>> clf.predict([[1, 2, 3, 4]]).tolist()
    ['walk']
    """

    def __init__(self, parameter="sim"):
        self.parameter = parameter

    def fit(self, strings, y, clip_ids=None):
        """Keep the training strings of each class.

        Parameters
        ----------
        strings : sequence of array-like of int, length n_train
        y : array-like, shape (n_train,)
        clip_ids : array-like, shape (n_train,), optional
            Recorded in ``fit_log_``; default ``0 .. n_train - 1``.
        """
        if self.parameter not in _PARAMETERS:
            raise ValueError(f"'parameter' must be one of {_PARAMETERS} (got {self.parameter!r})")
        y = np.asarray(y)
        if len(strings) != len(y) or len(y) == 0:
            raise ValueError(
                f"'strings' and 'y' must have the same length >= 1 "
                f"(got {len(strings)} and {len(y)})"
            )
        self.strings_ = [np.asarray(s, dtype=np.int64) for s in strings]
        self.labels_ = y
        self.classes_ = np.unique(y)
        self.fit_log_ = FitLog()
        self.fit_log_.add("A class sets", np.arange(len(y)) if clip_ids is None else clip_ids)
        return self

    def parameters(self, strings) -> tuple[np.ndarray, np.ndarray]:
        """MAX and SIM (Eq. 5) of each string, from one similarity pass.

        Returns
        -------
        max, sim : ndarray of float64, shape (n, n_classes)
        """
        check_is_fitted(self, "strings_")
        batch = similarity_matrix(list(strings), self.strings_)
        return (
            class_means(batch.mlm, self.labels_, self.classes_),
            class_means(batch.srp, self.labels_, self.classes_),
        )

    def _values(self, strings) -> np.ndarray:
        mx, sim = self.parameters(strings)
        return sim if self.parameter == "sim" else mx

    def decision_function(self, strings) -> np.ndarray:
        """The chosen Eq. 5 parameter per class, shape (n, n_classes); its argmax is
        :meth:`predict`."""
        return self._values(strings)

    def soft_scores(self, strings) -> np.ndarray:
        """Normalised Eq. 6 votes of the chosen parameter, shape (n, n_classes)."""
        return vote_scores(self._values(strings))

    def predict(self, strings) -> np.ndarray:
        """The class with the largest parameter value (the lowest class on a tie)."""
        return self.classes_[np.argmax(self._values(strings), axis=1)]
