"""Open-set labelling: saying "unknown" when a clip is unlike every class a model learnt.

A closed-set classifier names one of its classes for every clip, a jumping jack included
when it never saw one. The improved model also scores how *novel* a clip is, from two
measurements that fail in different ways (both measured on HDM05, ``bench/openset.py``):

- ``distance``: 1 - the Hellinger affinity of the clip's histogram pyramid to the nearest
  training clip of the predicted class (0: identical). An unknown motion is far from every
  training clip, but some classes (squats) have near neighbours in others (deposits);
- ``margin``: the predicted class's weakest one-against-one SVM margin, squashed with
  ``tanh``. An unknown motion often splits the pairwise contests, but some land clearly on
  one side;
- ``density``: the log of the mean kernel value (the SVM's own kernel) to the training clips
  of the predicted class: a soft count of near neighbours where ``distance`` sees one.

``novelty = w_d z(distance) - w_m z(tanh(margin)) - w_k z(density)``, each standardised
(``z``) by the held-out *known* clips of the simulation below, and a clip is ``unknown``
when its novelty exceeds the threshold: the ``1 - reject_rate`` quantile of those known
clips' novelty, so about ``reject_rate`` of clips of known classes by new actors are
rejected.

The weights default to equal, ``(1, 1, 1)``. A density counted twice, ``(0.75, 0.75, 1.5)``
(the sum stays 3, so novelty keeps the scale that ``trim_gain`` was set on), did better on
the HDM05 open-set folds (``bench/openset.py``, portable model, seed 0): unknown squats look
like deposits to the nearest-clip distance (AUROC 0.76 on their fold) and to the margin
(0.75) but not to the density (0.98); the equal sum ranks them at 0.88, the weighted one at
0.93. But those weights were chosen by looking at the evaluation folds, and the simulation
on training clips cannot rank weightings (its unknowns were seen by the codebooks and are
rejected either way, AUROC 0.992 for both), so nothing that uses training data only picks
them: they stay an option (``novelty_weights``), not the default.

Two views (:class:`ViewSumRule`): the improved model also fits codebooks, histograms and an
SVM on a second representation (portable joint positions, ``novelty_view``) on the same
clips and inner folds, and a whole clip's novelty is the sum of both views' three terms,
each standardised by the simulated knowns (equal weights, no weight chosen on anything but
the training clips), plus a motion-string term (:mod:`mocapdb.models.string_term`, in
``nearest``). Unseen grabs look like throws to the per-bone terms, not to the portable ones
(HDM05 open set, ``bench/openset.py``, seeds 0-2: unknown clips rejected at the stored
threshold 64.0% with the per-bone rule, 83.8% with both views, 86.2% with the strings; known
accuracy 97.7%, 98.6%, 98.0%). The per-bone rule alone still ranks a clip's trims and decides
on frame ranges (segments), whose features the second view does not have.

The simulation uses the training clips only (:func:`simulate_open_set`). In every inner fold
(whole subjects held out where there are subjects) and for every class ``h`` in turn, an SVM
is fitted on the fold's training clips without class ``h`` and scores the held-out clips:
those of ``h`` play the unknowns, the others the knowns. The SVMs reuse the model's kernel
matrix, so the ~40 fits take a fraction of a second; the codebooks are the model's own (they
saw every training class, so the simulated unknowns are a little easier than real ones).
The same folds with every class give the out-of-fold scores that calibrate the confidence
(:mod:`mocapdb.models.calibration`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from mocapdb.models.decision import UNKNOWN
from mocapdb.models.svm import class_margins, fit_held_out

__all__ = [
    "DEFAULT_WEIGHTS",
    "REPORTED_RATES",
    "UNKNOWN",
    "NoveltyRule",
    "Simulation",
    "ViewSumRule",
    "auroc",
    "class_density",
    "nearest_distance",
    "simulate_open_set",
    "unit_roots",
]


# Weights of z(distance), z(tanh(margin)), z(density) (see the module's docstring).
DEFAULT_WEIGHTS = (1.0, 1.0, 1.0)
# Reject rates whose thresholds a fitted rule also keeps (NoveltyRule.known_quantiles_).
REPORTED_RATES = (0.025, 0.05, 0.075, 0.1, 0.15)


def unit_roots(H: np.ndarray) -> np.ndarray:
    """Square roots of histogram rows scaled to unit length: their dot product is the
    Hellinger affinity of the histograms (1 = identical)."""
    R = np.sqrt(np.maximum(H, 0.0))
    return R / np.maximum(np.linalg.norm(R, axis=1, keepdims=True), 1e-12)


def nearest_distance(R, R_train, y_train, pred) -> np.ndarray:
    """1 - the largest affinity of each row of ``R`` (n, d) to the rows of ``R_train`` (m, d)
    whose class ``y_train`` (m,) is the row's ``pred`` (n,); 1 where that class has no row.
    Rows are :func:`unit_roots`."""
    return nearest_from_affinity(np.asarray(R) @ np.asarray(R_train).T, y_train, pred)


def nearest_from_affinity(A, y_train, pred) -> np.ndarray:
    """:func:`nearest_distance` from the affinities ``A`` (n, m) already computed."""
    same = np.asarray(y_train)[None, :] == np.asarray(pred)[:, None]
    best = np.where(same, A, -np.inf).max(axis=1) if A.shape[1] else np.full(len(A), -np.inf)
    return 1.0 - np.where(np.isfinite(best), best, 0.0)


def class_density(K, y_train, pred) -> np.ndarray:
    """log of the mean kernel value of each row of ``K`` (n, m) over the training clips of
    its ``pred`` class (``y_train``, (m,)); -700 (about log 1e-304) where it has none."""
    same = np.asarray(y_train)[None, :] == np.asarray(pred)[:, None]
    mean = np.where(same, K, 0.0).sum(axis=1) / np.maximum(same.sum(axis=1), 1)
    return np.log(np.maximum(mean, 1e-304))


def auroc(score, positive) -> float:
    """Area under the ROC curve of ``score`` for ``positive`` (bool), ties counted half;
    NaN without both kinds."""
    s = np.asarray(score, dtype=np.float64)
    pos = np.asarray(positive, dtype=bool)
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if not n_pos or not n_neg:
        return float("nan")
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(len(s))
    sorted_s = s[order]
    # Average ranks over ties (1-based).
    _, first, counts = np.unique(sorted_s, return_index=True, return_counts=True)
    avg = first + (counts + 1) / 2.0
    ranks[order] = np.repeat(avg, counts)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


@dataclass(frozen=True)
class Simulation:
    """Scores of held-out training clips (see the module's docstring)."""

    distance: np.ndarray  # (m,) one row per (held-out clip, held-out class)
    margin: np.ndarray  # (m,) weakest margin of the predicted class
    density: np.ndarray  # (m,) log mean kernel value to the predicted class
    unknown: np.ndarray  # (m,) bool: the clip is of the held-out class
    correct: np.ndarray  # (m,) bool: the clip's label was right (never for an unknown one)
    held: np.ndarray  # (m,) int: the row's clip (index into the training clips)
    nearest: np.ndarray  # (m, n_affinities) 1 - the largest of each further affinity
    oof_margin: np.ndarray  # (n_held,) with every class trained: for calibration
    oof_correct: np.ndarray  # (n_held,) bool


def simulate_open_set(K, A, y, folds, C: float, affinities=()) -> Simulation:
    """Leave-one-class-out inside every inner fold, on a precomputed kernel.

    Parameters
    ----------
    K : ndarray, shape (n, n)
        The model's kernel matrix over its training clips.
    A : ndarray, shape (n, n)
        Their histograms' Hellinger affinities (:func:`unit_roots` times its transpose).
    y : ndarray of int, shape (n,)
    folds : sequence of (train_idx, held_idx)
    C : float
        The model's SVM C.
    affinities : sequence of ndarray, shape (n, n) each
        Further affinities between the training clips (e.g. of their motion strings): each
        gives a column of ``nearest``, as ``A`` gives ``distance``.
    """
    y = np.asarray(y)
    dist, marg, dens, unk, right, held, near, oof_m, oof_c = ([] for _ in range(9))
    for tr, ho in folds:
        classes = np.unique(y[tr])
        if len(classes) < 2:
            continue
        pred, M = _fit_score(K, y, tr, ho, C)
        oof_m.append(M[np.arange(len(ho)), pred])
        oof_c.append(classes[pred] == y[ho])
        for h in classes:
            keep = tr[y[tr] != h]
            rest = np.unique(y[keep])
            if len(rest) < 2:
                continue
            pred, M = _fit_score(K, y, keep, ho, C)
            dist.append(nearest_from_affinity(A[np.ix_(ho, keep)], y[keep], rest[pred]))
            marg.append(M[np.arange(len(ho)), pred])
            dens.append(class_density(K[np.ix_(ho, keep)], y[keep], rest[pred]))
            unk.append(y[ho] == h)
            right.append(rest[pred] == y[ho])
            held.append(ho)
            near.append(
                np.column_stack(
                    [
                        nearest_from_affinity(S[np.ix_(ho, keep)], y[keep], rest[pred])
                        for S in affinities
                    ]
                )
                if len(affinities)
                else np.zeros((len(ho), 0))
            )

    def cat(parts, dtype=np.float64):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

    return Simulation(
        cat(dist),
        cat(marg),
        cat(dens),
        cat(unk, bool),
        cat(right, bool),
        cat(held, np.int64),
        np.vstack(near) if near else np.zeros((0, len(affinities))),
        cat(oof_m),
        cat(oof_c, bool),
    )


def _fit_score(K, y, tr, ho, C):
    svc = fit_held_out(K[np.ix_(tr, tr)], y[tr], C)
    pred, M, _ = class_margins(svc, K[np.ix_(ho, tr)])
    return pred, M


class NoveltyRule(BaseEstimator):
    """The novelty score and its threshold (see the module's docstring).

    Parameters
    ----------
    reject_rate : float, default 0.05
        Share of the simulation's known clips the threshold rejects, in (0, 1).
    weights : tuple of 3 float, default (1, 1, 1)
        Weights of z(distance), z(tanh(margin)) and z(density) in the novelty, each >= 0
        (see the module's docstring).

    Attributes
    ----------
    center_, scale_ : ndarray, shape (3,)
        Mean and standard deviation of (distance, tanh(margin), density) over the simulated
        knowns.
    threshold_ : float
        Novelty above it is ``unknown``; ``inf`` when the simulation had no known clip.
    known_quantiles_ : dict of str to float
        The simulated known clips' novelty at the quantiles ``1 - r`` for the reject rates
        ``r`` of :data:`REPORTED_RATES`: the thresholds other rates would have given, so a
        report can show the trade-off without refitting.
    sim_ : dict
        What the simulation measured: clips, AUROC, the share of knowns kept and of
        unknowns rejected at the threshold.
    """

    # Each feature's sign in the novelty: far, narrowly won and in a sparse region is novel.
    SIGNS = (1.0, -1.0, -1.0)

    def __init__(self, reject_rate=0.05, weights=DEFAULT_WEIGHTS):
        self.reject_rate = reject_rate
        self.weights = weights

    def fit(self, distance, margin, density, unknown):
        r = self.reject_rate
        if isinstance(r, bool) or not isinstance(r, int | float) or not 0 < r < 1:
            raise ValueError(f"'reject_rate' must be a number in (0, 1) (got {r!r})")
        self._signed_weights()  # checked before anything is fitted
        F = self._features(distance, margin, density)
        unknown = np.asarray(unknown, dtype=bool)
        known = ~unknown
        if known.sum() >= 2:
            self.center_ = F[known].mean(axis=0)
            self.scale_ = np.maximum(F[known].std(axis=0), 1e-6)
        else:
            self.center_, self.scale_ = np.zeros(3), np.ones(3)
        _set_threshold(self, self.score(distance, margin, density), unknown, r)
        return self

    @staticmethod
    def signed_terms(distance, margin, density) -> np.ndarray:
        """The three terms, each signed so that higher is more novel, shape (n, 3): what
        :class:`ViewSumRule` adds up over views."""
        return NoveltyRule._features(distance, margin, density) * np.asarray(NoveltyRule.SIGNS)

    @staticmethod
    def _features(distance, margin, density) -> np.ndarray:
        return np.column_stack(
            [
                np.asarray(distance, dtype=np.float64),
                np.tanh(np.asarray(margin, dtype=np.float64)),
                np.asarray(density, dtype=np.float64),
            ]
        )

    def score(self, distance, margin, density) -> np.ndarray:
        """Novelty of clips with these distances, margins and densities, shape (n,)."""
        check_is_fitted(self, "center_")
        Z = (self._features(distance, margin, density) - self.center_) / self.scale_
        return Z @ self._signed_weights()

    def _signed_weights(self) -> np.ndarray:
        w = np.asarray(self.weights, dtype=np.float64) if _numbers(self.weights) else None
        if w is None or w.shape != (3,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"'weights' must be 3 finite numbers >= 0 (got {self.weights!r})")
        return w * np.asarray(self.SIGNS)

    def describe(self) -> dict:
        check_is_fitted(self, "center_")
        wd, wm, wk = (float(v) for v in self.weights)
        return {
            "rule": f"{wd:g} z(distance) - {wm:g} z(tanh(margin)) - {wk:g} z(density)",
            "weights": [wd, wm, wk],
            "reject_rate": self.reject_rate,
            "known_quantiles": getattr(self, "known_quantiles_", None),
            "center": self.center_.tolist(),
            "scale": self.scale_.tolist(),
            "threshold": self.threshold_ if np.isfinite(self.threshold_) else None,
            "simulation": self.sim_,
        }


class ViewSumRule(BaseEstimator):
    """The novelty of a clip seen through several views: the sum of every view's terms
    (:meth:`NoveltyRule.signed_terms`), each standardised by the simulated known clips, so
    every term weighs the same; thresholded as :class:`NoveltyRule` is.

    Parameters
    ----------
    reject_rate : float, default 0.05
        Share of the simulation's known clips the threshold rejects, in (0, 1).
    weights : sequence of float or None, default None
        Weight of each standardised term, each >= 0; None: 1 for every term.

    Attributes
    ----------
    center_, scale_ : ndarray, shape (n_terms,)
    threshold_ : float
    known_quantiles_ : dict of str to float
    sim_ : dict
        As :class:`NoveltyRule`'s.
    """

    def __init__(self, reject_rate=0.05, weights=None):
        self.reject_rate = reject_rate
        self.weights = weights

    def fit(self, terms, unknown):
        """``terms`` (m, n_terms): the simulation's rows, higher = more novel; ``unknown``
        (m,) bool: the row's clip is of the class held out."""
        r = self.reject_rate
        if isinstance(r, bool) or not isinstance(r, int | float) or not 0 < r < 1:
            raise ValueError(f"'reject_rate' must be a number in (0, 1) (got {r!r})")
        T = np.asarray(terms, dtype=np.float64)
        unknown = np.asarray(unknown, dtype=bool)
        if T.ndim != 2 or T.shape[0] != len(unknown):
            raise ValueError(
                f"'terms' must have shape (len(unknown), n_terms) = ({len(unknown)}, n) "
                f"(got {T.shape})"
            )
        self.weights_ = self._weights(T.shape[1])
        known = ~unknown
        if known.sum() >= 2:
            self.center_ = T[known].mean(axis=0)
            self.scale_ = np.maximum(T[known].std(axis=0), 1e-6)
        else:
            self.center_, self.scale_ = np.zeros(T.shape[1]), np.ones(T.shape[1])
        _set_threshold(self, self.score(T), unknown, r)
        return self

    def _weights(self, n: int) -> np.ndarray:
        if self.weights is None:
            return np.ones(n)
        w = np.asarray(self.weights, dtype=np.float64) if _numbers(self.weights) else None
        if w is None or w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"'weights' must be {n} finite numbers >= 0 (got {self.weights!r})")
        return w

    def score(self, terms) -> np.ndarray:
        """Novelty of clips with these terms (n, n_terms), shape (n,)."""
        check_is_fitted(self, "center_")
        Z = (np.asarray(terms, dtype=np.float64) - self.center_) / self.scale_
        return Z @ self.weights_

    def describe(self) -> dict:
        check_is_fitted(self, "center_")
        return {
            "rule": "weighted sum of the standardised terms of every view",
            "weights": self.weights_.tolist(),
            "reject_rate": self.reject_rate,
            "known_quantiles": self.known_quantiles_,
            "center": self.center_.tolist(),
            "scale": self.scale_.tolist(),
            "threshold": self.threshold_ if np.isfinite(self.threshold_) else None,
            "simulation": self.sim_,
        }


def _set_threshold(rule, novelty, unknown, r) -> None:
    """The ``1 - r`` quantile of the known rows' novelty as ``rule.threshold_``, the other
    reported rates' as ``known_quantiles_``, and what the simulation measured as ``sim_``."""
    known = ~unknown
    rule.threshold_ = float(np.quantile(novelty[known], 1 - r)) if known.any() else np.inf
    rule.known_quantiles_ = {
        f"{q:g}": float(np.quantile(novelty[known], 1 - q)) if known.any() else None
        for q in REPORTED_RATES
    }
    rule.sim_ = {
        "n_known": int(known.sum()),
        "n_unknown": int(unknown.sum()),
        "auroc": auroc(novelty, unknown),
        "known_kept": _share(novelty[known] <= rule.threshold_),
        "unknown_rejected": _share(novelty[unknown] > rule.threshold_),
    }


def _numbers(v) -> bool:
    try:
        return all(isinstance(x, int | float | np.number) and not isinstance(x, bool) for x in v)
    except TypeError:
        return False


def _share(mask) -> float:
    return float(np.mean(mask)) if len(mask) else float("nan")
