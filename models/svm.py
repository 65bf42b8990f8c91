"""SVM plumbing shared by Method B and the improved model: kernels, grid search over
precomputed kernels, and one-against-one votes (Eq. 10).

Grid search runs on precomputed kernel matrices: the training kernel is computed once per
kernel setting and sliced per fold, which makes a 25-cell, 5-fold search over ~200 clips a
fraction of a second. An RBF SVM on a precomputed ``exp(-gamma ||x - x'||^2)`` is the same
optimisation problem as ``SVC(kernel="rbf", gamma=gamma)``. The inner folds' SVMs, which
nothing keeps, are fitted by :func:`fit_held_out` (libsvm called as ``SVC`` calls it,
without its per-call checks).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Iterable, Sequence

import numpy as np
from sklearn.metrics.pairwise import additive_chi2_kernel, euclidean_distances
from sklearn.svm import SVC
from sklearn.utils.extmath import row_norms

from mocapdb.kernels.ovo_loops import tally

try:  # scikit-learn's own libsvm binding (private; see fit_held_out)
    from sklearn.svm import _libsvm
except ImportError:  # pragma: no cover - a scikit-learn without it: SVC itself is used
    _libsvm = None

__all__ = [
    "KERNELS",
    "break_ties",
    "class_margins",
    "cv_table",
    "distances",
    "fit_held_out",
    "gram",
    "kept",
    "kernel_scale",
    "ovo_votes",
    "select_svm",
]

_NO_MARGINS = np.empty((0, 0))  # tally() without the weakest wins

# "rbf": the paper's Gaussian kernel on the histograms. "hellinger": RBF on the square roots
# (the Hellinger distance between histograms). "chi2": exp(-gamma * chi-square distance).
KERNELS = ("rbf", "hellinger", "chi2")


def distances(A: np.ndarray, B: np.ndarray, kernel: str, *, fitted: bool = False) -> np.ndarray:
    """The distance inside ``kernel`` between the rows of ``A`` (m, d) and ``B`` (n, d), (m, n).

    Squared Euclidean for "rbf", squared Euclidean between square roots for "hellinger"
    (twice the summed squared Hellinger distances of the part histograms), chi-square
    ``sum (a - b)^2 / (a + b)`` for "chi2". The kernel is ``exp(-gamma * distance)``.
    ``fitted=True`` says ``B`` is a fitted model's training matrix: what the distance needs
    of ``B`` alone (for "hellinger", its square roots and their squared norms) is
    :func:`kept`, not computed again for every call (the same values).
    """
    if kernel not in KERNELS:
        raise ValueError(f"'kernel' must be one of {KERNELS} (got {kernel!r})")
    if kernel == "chi2":
        return np.maximum(-additive_chi2_kernel(A, B), 0.0)
    if kernel == "hellinger":
        if fitted:
            # euclidean_distances' own float64 steps, without its checks of B every call.
            root, norms = kept(B, "hellinger", lambda: _roots_and_norms(B))
            A = np.sqrt(A).astype(np.float64, copy=False)
            D = -2 * (A @ root.T)
            D += row_norms(A, squared=True)[:, None]
            D += norms[None, :]
            return np.maximum(D, 0.0, out=D)
        A, B = np.sqrt(A), np.sqrt(B)
    return euclidean_distances(A, B, squared=True)


def _roots_and_norms(B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    root = np.sqrt(B).astype(np.float64, copy=False)
    return root, row_norms(root, squared=True)  # what euclidean_distances computes of it


# Per fitted training matrix, by id while it lives (arrays are not hashable): the matrix
# itself (to tell a new array at a reused id apart) and what kept() derived from it.
_KEPT: dict[int, tuple[weakref.ref, dict]] = {}


def kept(B: np.ndarray, key, compute: Callable[[], object]):
    """``compute()``, a value derived from the array ``B`` alone, computed once per ``key``
    and kept while ``B`` lives. For a fitted model's training matrix, which nothing writes
    after the fit: a worker that labels or segments clip after clip with one model would
    otherwise take the same square roots and norms of it for every clip."""
    i, table = id(B), _KEPT  # the callback holds the dict, not the module's name for it:
    entry = table.get(i)  # at interpreter exit the module's globals are gone first
    if entry is None or entry[0]() is not B:
        entry = table[i] = (weakref.ref(B, lambda _: table.pop(i, None)), {})
    values = entry[1]
    if key not in values:
        values[key] = compute()
    return values[key]


def kernel_scale(D: np.ndarray) -> float:
    """The unit for ``gamma``: 1 / mean off-diagonal entry of the training distance matrix
    ``D`` (n, n), so one grid of multiples suits any level and number of parts. For "rbf"
    it is half scikit-learn's ``gamma="scale"`` (the mean squared distance is
    ``2 d var(X)``)."""
    mean = D[np.triu_indices(len(D), 1)].mean() if len(D) > 1 else 0.0
    return 1.0 / mean if mean > 0 else 1.0


def gram(
    A: np.ndarray, B: np.ndarray, kernel: str, gamma: float, *, fitted: bool = False
) -> np.ndarray:
    """Kernel matrix ``exp(-gamma * distances(A, B, kernel))``, shape (m, n) (``fitted``: see
    :func:`distances`)."""
    return np.exp(-gamma * distances(A, B, kernel, fitted=fitted))


class _HeldOutSVC:
    """The two things :func:`ovo_votes` and :func:`class_margins` read of a fitted
    ``SVC(kernel="precomputed", decision_function_shape="ovo")``: ``classes_`` and
    ``decision_function``, the same numbers, from libsvm's own arrays."""

    def __init__(self, classes, model):
        self.classes_ = classes
        self._model = model  # support, SVs, n per class, dual coefs, intercepts, probA/B

    @property
    def dual_coef_(self):
        return self._model[3]

    def decision_function(self, K):
        support, sv, n_class_sv, dual, intercept, prob_a, prob_b = self._model
        dec = _libsvm.decision_function(
            np.ascontiguousarray(K, dtype=np.float64),
            support,
            sv,
            n_class_sv,
            dual,
            intercept,
            prob_a,
            prob_b,
            svm_type=0,
            kernel="precomputed",
        )
        # SVC's sign convention for two classes (its decision_function flips libsvm's).
        return -dec.ravel() if len(self.classes_) == 2 else dec


def fit_held_out(K: np.ndarray, y: np.ndarray, C: float):
    """``SVC(kernel="precomputed", C=C, decision_function_shape="ovo").fit(K, y)`` for an
    inner fold: the same libsvm call with SVC's defaults (tol 1e-3, shrinking, no class
    weights), so the same decision values bit for bit (tests compare), at 0.6 ms instead of
    1.5 ms on a 125-clip fold: the checks of its arguments cost more than the solve, and an
    inner search fits some 300 of these. A real SVC where the binding is missing or its
    signature changed, or with fewer than two classes (SVC's own error)."""
    classes, yi = np.unique(y, return_inverse=True)
    if _libsvm is not None and len(classes) >= 2:
        try:
            _libsvm.set_verbosity_wrap(0)  # libsvm's own default prints every solve
            out = _libsvm.fit(
                np.ascontiguousarray(K, dtype=np.float64),
                yi.astype(np.float64),
                svm_type=0,
                kernel="precomputed",
                C=float(C),
                tol=1e-3,
                cache_size=200,
                class_weight=np.ones(len(classes)),
                sample_weight=np.empty(0),
                shrinking=True,
                probability=False,
                max_iter=-1,
                random_seed=0,  # only libsvm's probability estimates draw from it
            )
        except TypeError:  # pragma: no cover - another scikit-learn's binding
            pass
        else:
            support, sv, n_class_sv, dual, intercept, prob_a, prob_b = out[:7]
            return _HeldOutSVC(classes, (support, sv, n_class_sv, dual, intercept, prob_a, prob_b))
    return SVC(kernel="precomputed", C=C, decision_function_shape="ovo").fit(K, y)


def select_svm(
    grams: Iterable[tuple[object, np.ndarray]],
    y: np.ndarray,
    C_grid: Sequence[float],
    folds: Sequence[tuple[np.ndarray, np.ndarray]],
) -> tuple[object, float, dict]:
    """Choose a kernel setting and C by the pooled held-out accuracy over ``folds``.

    Accuracy is coarse (one clip is 0.5% of 200) and several cells often tie, at 100% when
    the folds are easy; ties are broken by the mean held-out margin of the true class (the
    mean, over the binary SVMs that involve it, of the decision value signed towards it):
    the cell that separates the held-out clips most confidently. Remaining ties go to the
    earliest key, then the smallest C. A fold whose solution has no multiplier at its bound
    is not solved again for a larger C (:func:`_below_bound`).

    Parameters
    ----------
    grams : iterable of (key, ndarray)
        Candidate kernel settings and their training Gram matrices, each (n, n); may be a
        generator, so that one matrix at a time is in memory.
    y : ndarray of int, shape (n,)
        Class indices.
    C_grid : sequence of float
    folds : sequence of (train_idx, held_idx)

    Returns
    -------
    key, C, table
        The best setting, its C and ``{(key, C): (accuracy, margin)}``.
    """
    n_held = sum(len(ho) for _, ho in folds)
    table = {}
    for key, K in grams:
        # A fold's (correct, margin) under a C whose solution no larger C changes.
        final: list[tuple[int, float] | None] = [None] * len(folds)
        for C in sorted(C_grid):
            correct, margin = 0, 0.0
            for f, (tr, ho) in enumerate(folds):
                if final[f] is None:
                    svc = fit_held_out(K[np.ix_(tr, tr)], y[tr], C)
                    scored = _held_out_score(svc, K[np.ix_(ho, tr)], y[ho])
                    if _below_bound(svc, C):
                        final[f] = scored
                else:
                    scored = final[f]
                correct += scored[0]
                margin += scored[1]
            table[key, C] = (correct / n_held, margin / n_held)
    best = max(table.values())
    key, C = next(k for k, v in table.items() if v == best)
    return key, C, table


def _held_out_score(svc, K: np.ndarray, y: np.ndarray) -> tuple[int, float]:
    """(right answers, summed margin of the true class) of a fold's SVM on its held-out
    clips (kernel rows ``K`` against the fold's training clips, classes ``y``)."""
    votes, conf = ovo_votes(svc, K)
    pred = svc.classes_[break_ties(votes, conf).argmax(axis=1)]
    # Column of each held-out clip's true class; a class missing from the fold's training
    # clips (possible with tiny classes) contributes no margin.
    col = np.minimum(np.searchsorted(svc.classes_, y), len(svc.classes_) - 1)
    rows = np.flatnonzero(svc.classes_[col] == y)
    margin = float(conf[rows, col[rows]].sum()) / max(len(svc.classes_) - 1, 1)
    return int((pred == y).sum()), margin


def _below_bound(svc, C: float) -> bool:
    """Whether every multiplier of ``svc``'s binary SVMs is below its bound ``C``. Such a
    solution is one libsvm stops at for every larger C too: with no multiplier at the
    bound, its optimality test, and the free vectors that set each intercept, do not
    depend on C. :func:`select_svm` then scores it for the larger Cs rather than solving
    again (a new solve would stop at another point within libsvm's tolerance, not at a
    better one), so those cells tie with it and the smaller C is kept. On HDM05's inner
    folds every solution at C = 10 is below the bound: 100 and 1000 cost no solve."""
    return bool(np.all(np.abs(svc.dual_coef_) < C))


def ovo_votes(svc: SVC, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 10: one-against-one votes of a fitted multi-class SVC, and their confidence.

    Parameters
    ----------
    svc : SVC
        Fitted with ``decision_function_shape="ovo"`` (any shape for 2 classes).
    K : ndarray
        Its input for the test rows (a kernel matrix when ``kernel="precomputed"``).

    Returns
    -------
    votes : ndarray of float64, shape (n, n_classes)
        Binary classifiers won by each class; every row sums to ``n_classes (n_classes-1)/2``.
    confidence : ndarray of float64, shape (n, n_classes)
        Sum of the decision values of each class's binary SVMs, signed towards the class.
    """
    votes, conf, _ = _tally(svc, K, margins=False)
    return votes, conf


def _tally(svc: SVC, K: np.ndarray, *, margins: bool):
    """(votes, conf, weakest wins or None) of ``svc``'s decision values on ``K``
    (kernels/ovo_loops.py). A NaN decision is a vote for the pair's second class without
    ``margins`` (ovo_votes' ``not d > 0``), for neither with them (``d <= 0``)."""
    k = len(svc.classes_)
    dec = np.asarray(svc.decision_function(K), dtype=np.float64)
    n = len(dec)
    if k == 2:
        # scikit-learn flips the sign for two classes: positive means classes_[1].
        dec = -dec.reshape(n, 1)
    votes, conf = np.zeros((n, k)), np.zeros((n, k))
    weakest = np.full((n, k), np.inf) if margins else _NO_MARGINS  # smallest win over any j
    # libsvm's one-against-one convention: a positive value is a vote for the pair's first
    # class.
    tally(np.ascontiguousarray(dec), votes, conf, weakest, not margins)
    return votes, conf, weakest if margins else None


def break_ties(votes: np.ndarray, conf: np.ndarray) -> np.ndarray:
    """``votes`` plus the confidence squashed into (-1/3, 1/3), as scikit-learn's
    ``break_ties=True`` does (which it offers only for the "ovr" shape): its argmax is the
    class with most votes, ties going to the larger summed decision value."""
    return votes + conf / (3 * (np.abs(conf) + 1))


def class_margins(svc: SVC, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(predicted class index, every class's weakest pairwise win, votes) of a fitted
    multi-class SVC on its input ``K``: shapes (n,), (n, n_classes), (n, n_classes).

    A class's weakest win is the smallest decision value of its n_classes - 1
    one-against-one SVMs, signed towards it: positive only for a class that beat every other
    one. The prediction is :func:`ovo_votes` with :func:`break_ties`, from the same decision
    values (one kernel evaluation for both).
    """
    votes, conf, weakest = _tally(svc, K, margins=True)
    return np.argmax(break_ties(votes, conf), axis=1), weakest, votes


def cv_table(table: dict) -> dict[str, list]:
    """:func:`select_svm`'s ``{(key, C): (accuracy, margin)}`` as columns, the shape of
    scikit-learn's ``cv_results_`` (string keys, one list entry per cell; a model file
    stores it as data)."""
    return {
        "setting": [k for k, _ in table],
        "C": [float(c) for _, c in table],
        "accuracy": [float(v[0]) for v in table.values()],
        "margin": [float(v[1]) for v in table.values()],
    }
