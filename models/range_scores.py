"""An :class:`~mocapdb.models.improved.ImprovedClassifier`'s histograms and margins on many
frame ranges of one clip, from one pass over the clip's frames.

The segmenter asks a model about thousands of overlapping ranges. Asking it clip by clip
(:meth:`ImprovedClassifier.class_margins` on sliced, re-centred ranges) encodes every frame
once per range that holds it, some 30 times. :class:`RangeScorer` projects each frame once
on every decision plane of every codebook tree and gets each range's codeword counts from
prefix sums (:mod:`mocapdb.kernels.range_codes`), centred on the range's mean where the
representation is centred. The histograms equal the model's own on each range's features,
up to floating-point rounding of decisions within ~1e-6 of a plane. The kernel's products run
over the codewords some range of the clip uses (a clip uses about a third of the range
classifier's), and margins already computed for a range are not computed again.
"""

from __future__ import annotations

import dataclasses
import functools
import weakref

import numpy as np

from mocapdb.kernels.features import Representation
from mocapdb.kernels.range_codes import (
    centred_range_counts,
    centred_thresholds,
    greedy_codes,
    project,
    tree_planes,
)
from mocapdb.models.clips import BODY_PARTS
from mocapdb.models.pyramid import coarsen

__all__ = ["RangeScorer", "uncentred_name"]


@functools.lru_cache(maxsize=64)
def uncentred_name(rep: str) -> str:
    """The representation ``rep`` without ``center`` (what a centred range is sliced from)."""
    return str(dataclasses.replace(Representation.parse(rep), center=False))


class RangeScorer:
    """One fitted ImprovedClassifier on ranges of one clip.

    Parameters
    ----------
    est : ImprovedClassifier
        Fitted.
    uncentred : mapping of str to ndarray
        The clip's features per uncentred representation name, (n_frames, n_columns) each:
        every ``uncentred_name`` of the model's representations must be there.
    points : array-like of int, optional
        The frames where ranges may start or end (the segmenter's grid), increasing; running
        counts are kept at these only. Default: every frame ``0 .. n_frames``.
    columns : ndarray of bool, optional
        The classes (columns of the margins) to keep; default all.
    """

    def __init__(self, est, uncentred, points=None, columns=None):
        self.est = est
        self.columns = columns
        self.levels = tuple(est.selected_["levels"])
        self._top = max(self.levels)  # deeper codes are never read: walk no further
        n = len(next(iter(uncentred.values())))
        self.points = np.arange(n + 1) if points is None else np.asarray(points, dtype=np.int64)
        gaps = np.diff(self.points)
        if self.points[0] < 0 or self.points[-1] > n or np.any(gaps <= 0):
            raise ValueError(f"'points' must increase within [0, {n}]")
        segment = np.repeat(np.arange(len(gaps)), gaps)  # frame -> interval between points
        a, b = self.points[0], self.points[-1]
        bins = 2**self._top
        # Per encoder: ("centred", None, None) (its trees are in ``_centred``), or
        # ("uncentred", running pyramid counts at the points of the columns the clip uses, in
        # the histogram's column order, and those columns).
        self._encoders = []
        self._centred = self._centred_groups(uncentred)
        for _, enc in est.encoders_:
            if _is_centred(enc.representation):
                self._encoders.append(("centred", None, None))
                continue
            X = uncentred[uncentred_name(enc.representation)]
            per_part = []
            for part in BODY_PARTS:
                origin, W, t = _planes(enc.trees_[part], self._top)
                codes = greedy_codes(
                    project(X[:, enc.columns_[part]], origin, W)[a:b], t, self._top
                )
                # float32 holds these integer counts exactly (n_frames < 2**24).
                run = np.zeros((len(self.points), bins), dtype=np.float32)
                run[1:] = np.bincount(segment * bins + codes, minlength=len(gaps) * bins).reshape(
                    -1, bins
                )
                per_part.append(np.cumsum(run, axis=0, out=run))
            pyramid = np.hstack([coarsen(x, L) for L in self.levels for x in per_part])
            # Codewords the clip never uses are zero in every range: left out of the products
            # (a clip uses about a third of the range classifier's).
            used = np.flatnonzero(pyramid[-1] != pyramid[0])
            self._encoders.append(("uncentred", np.ascontiguousarray(pyramid[:, used]), used))
        # Where each encoder's block starts in the histogram (every block is as wide).
        width = len(BODY_PARTS) * sum(2**L for L in self.levels)
        self._offsets = width * np.arange(len(self._encoders) + 1)
        self._margins_seen: dict = {}  # dtype -> (sorted range keys, their margins)

    def _centred_groups(self, uncentred) -> list[tuple[list, list, list]]:
        """The centred encoders' trees, grouped by the columns they read: per group and tree,
        the frames' side of every test (``Z - t'``, (n, nodes), float64) and ``Z`` summed up
        to each point ((n_points, nodes); a range's side is a mean of ``Z``), and the trees'
        ``(encoder, part)``. ``Z = X @ W``: the root centroid cancels in ``z(x) - z(m)``, so
        the trees of all sets and parts on the same columns share one product, and the sums
        of ``Z`` are those of ``X`` times ``W``."""
        groups = {}
        for k, (_, enc) in enumerate(self.est.encoders_):
            if _is_centred(enc.representation):
                for part in BODY_PARTS:
                    cols = np.asarray(enc.columns_[part])
                    key = (uncentred_name(enc.representation), cols.tobytes())
                    groups.setdefault(key, (cols, []))[1].append((k, part))
        a, b = self.points[0], self.points[-1]
        out = []
        for (name, _), (cols, members) in groups.items():
            planes = [
                _planes(self.est.encoders_[k][1].trees_[part], self._top) for k, part in members
            ]
            W = np.hstack([w for _, w, _ in planes]).astype(np.float64)
            X = np.asarray(uncentred[name][:, cols], dtype=np.float64)
            run = np.zeros((len(self.points), X.shape[1]))
            run[1:] = np.add.reduceat(X[a:b], self.points[:-1] - a, axis=0)
            Z, run = X @ W, np.cumsum(run, axis=0, out=run) @ W
            nodes = W.shape[1] // len(members)
            blocks = [slice(i, i + nodes) for i in range(0, W.shape[1], nodes)]
            # Each tree's block of Z, less its thresholds, in an array of its own (as the
            # walk reads it): one pass.
            sides = [
                np.subtract(Z[:, c], centred_thresholds(*p))
                for c, p in zip(blocks, planes, strict=True)
            ]
            out.append((sides, [run[:, c] for c in blocks], members))
        return out

    def histograms(self, starts, ends, *, dtype=np.float64, roots=False) -> np.ndarray:
        """The model's histograms of the frame ranges ``[starts[r], ends[r])`` (ends and starts
        among ``points``), shape (m, n_features), in the column order of
        :meth:`ImprovedClassifier.transform`; ``roots`` gives their square roots (what the
        Hellinger kernel reads), in ``dtype``."""
        H, cols = self._used_histograms(starts, ends, dtype, roots)
        out = np.zeros((len(H), self._offsets[-1]), dtype=dtype)
        out[:, cols] = H
        return out

    def _on_points(self, starts, ends):
        """``starts, ends`` as int64 arrays and their indices in ``points``."""
        starts, ends = np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64)
        si, ei = np.searchsorted(self.points, starts), np.searchsorted(self.points, ends)
        last = len(self.points) - 1
        if np.any(self.points[np.minimum(si, last)] != starts) or np.any(
            self.points[np.minimum(ei, last)] != ends
        ):
            raise ValueError("every range must start and end at one of the scorer's 'points'")
        return starts, ends, si, ei

    def _used_histograms(self, starts, ends, dtype, roots) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`histograms` on the columns some range uses, (m, n_used), and those columns
        (increasing): the others are zero."""
        starts, ends, si, ei = self._on_points(starts, ends)
        inv_length = 1.0 / (ends - starts).astype(np.float64)[:, None]
        blocks, cols, trees = [], [], None
        for k, ((kind, data, used), offset) in enumerate(
            zip(self._encoders, self._offsets[:-1], strict=True)
        ):
            if kind == "uncentred":
                # Exact counts, then one product in the precision the kernel's product wants.
                blocks.append(np.multiply(data[ei] - data[si], inv_length.astype(dtype)))
                cols.append(offset + used)
                continue
            if trees is None:  # every centred tree at once: one walk over the pairs
                counts = centred_range_counts(
                    [A for As, _, _ in self._centred for A in As],
                    [
                        (run[ei] - run[si]) * inv_length
                        for _, runs, _ in self._centred
                        for run in runs
                    ],
                    self._top,
                    starts,
                    ends,
                )
                trees = dict(zip([t for *_, ts in self._centred for t in ts], counts, strict=True))
            counts = [trees[k, part] for part in BODY_PARTS]
            # ImprovedClassifier._hist's order: level after level, part after part, per set.
            col = offset
            for L in self.levels:
                for block in (coarsen(x, L) for x in counts):
                    used = np.flatnonzero(block.any(axis=0))
                    blocks.append(block[:, used] * inv_length)
                    cols.append(col + used)
                    col += block.shape[1]
        H = np.concatenate(blocks, axis=1, dtype=dtype)
        return (np.sqrt(H, out=H) if roots else H), np.concatenate(cols)

    def margins(self, starts, ends, *, dtype=np.float64) -> np.ndarray:
        """Every class's weakest pairwise win on each range, (m, n_classes) (see
        :meth:`ImprovedClassifier.class_margins`). ``dtype=np.float32`` computes the
        Hellinger kernel's matrix product in single precision (twice as fast). Ranges scored
        before (in this dtype) are not scored again: the segmenter's second stage asks again
        about most of the first stage's."""
        starts, ends, _, _ = self._on_points(starts, ends)
        span = int(self.points[-1]) + 1
        key = starts * span + ends
        keys, rows = self._margins_seen.get(np.dtype(dtype).str, (key[:0], None))
        new = np.setdiff1d(key, keys)  # sorted, unique
        if len(new):
            M = self._keep(self._margins(new // span, new % span, dtype))
            keys = np.r_[keys, new]
            rows = M if rows is None else np.vstack([rows, M])
            order = np.argsort(keys, kind="stable")
            keys, rows = keys[order], rows[order]
            self._margins_seen[np.dtype(dtype).str] = (keys, rows)
        if rows is None:  # no range asked, none seen
            return self._keep(self._margins(starts, ends, dtype))
        return rows[np.searchsorted(keys, key)]

    def _margins(self, starts, ends, dtype) -> np.ndarray:
        svm = self.est.svm_
        svc = svm.svc_
        if svm.kernel != "hellinger" or getattr(svm, "ovr_", None) or len(svc.classes_) < 3:
            return svm.class_margins(self.histograms(starts, ends))
        root_sv, norm_sv, coef, intercepts, firsts = _ovo_coefficients(svc, svm.H_fit_, dtype)
        R, cols = self._used_histograms(starts, ends, dtype, roots=True)
        # ||sqrt(h) - sqrt(s)||^2 = sum(h) + sum(s) - 2 sqrt(h) . sqrt(s): one product, on the
        # columns the ranges use. Every part-level block of a histogram sums to 1, so sum(h)
        # is the number of blocks. The kernel in place, all in ``dtype``.
        blocks = len(self._encoders) * len(BODY_PARTS) * len(self.levels)
        K = R @ root_sv[cols]
        K *= -2.0
        K += blocks + norm_sv
        np.maximum(K, 0.0, out=K)
        K *= -svm.gamma_
        np.exp(K, out=K)
        # libsvm's one-against-one decision values (as SVC.decision_function gives them),
        # signed towards each class in turn: its weakest win is the smallest of its run.
        dec = K @ coef
        dec += intercepts
        return np.minimum.reduceat(dec, firsts, axis=1)

    def _keep(self, M: np.ndarray) -> np.ndarray:
        return M if self.columns is None else M[:, self.columns]


def _ovo_coefficients(svc, H_fit: np.ndarray, dtype):
    """:func:`_ovo_coefficients_of` once per fitted SVC and dtype (a worker scores many
    clips with one model)."""
    key = np.dtype(dtype).str
    cached = _DERIVED.setdefault(svc, {})
    if key not in cached:
        cached[key] = _ovo_coefficients_of(svc, H_fit, dtype)
    return cached[key]


def _ovo_coefficients_of(svc, H_fit: np.ndarray, dtype):
    """What :meth:`RangeScorer.margins` needs of a fitted SVC, in ``dtype``: the support
    vectors' square roots (d, n_sv), their sums (n_sv,), and the dual coefficients and
    intercepts of every class's pairwise contests signed towards it, as one
    (n_sv, n_classes * (n_classes - 1)) matrix and a vector, class after class (where each
    class's columns start: the third and last values). Contest ``(i, j)`` weighs class ``i``'s
    support vectors by ``dual_coef_[j - 1]`` and class ``j``'s by ``dual_coef_[i]`` (libsvm's
    layout): all signed decision values are one product, each class's weakest a reduceat."""
    S = H_fit[svc.support_]
    k = len(svc.classes_)
    edges = np.r_[0, np.cumsum(svc.n_support_)]
    coef = np.zeros((len(S), k * (k - 1) // 2))
    p = 0
    for i in range(k):
        for j in range(i + 1, k):
            si, sj = slice(edges[i], edges[i + 1]), slice(edges[j], edges[j + 1])
            coef[si, p] = svc.dual_coef_[j - 1, si]
            coef[sj, p] = svc.dual_coef_[i, sj]
            p += 1
    i, j = np.triu_indices(k, 1)  # libsvm's pair order
    # Class c's contests: the pairs (c, j) as they are, the pairs (i, c) negated.
    towards = [np.r_[np.flatnonzero(i == c), len(i) + np.flatnonzero(j == c)] for c in range(k)]
    order = np.concatenate(towards)
    signed = np.hstack([coef, -coef])[:, order]
    intercepts = np.r_[svc.intercept_, -svc.intercept_][order]
    firsts = np.r_[0, np.cumsum([len(t) for t in towards])[:-1]]
    # Rows of the square roots are gathered per call (the columns a clip uses): C order.
    return (
        np.ascontiguousarray(np.sqrt(S).T, dtype=dtype),
        S.sum(axis=1).astype(dtype),
        np.asarray(signed, dtype=dtype),
        intercepts.astype(dtype),
        firsts,
    )


# What scorers derive from a fitted model, kept while the model lives: SVCs by weak key;
# trees (unhashable dataclasses) by id, each entry holding its tree so the id stays its own.
_DERIVED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_TREE_PLANES: dict[tuple[int, int], tuple] = {}


def _planes(tree, level: int):
    key = (id(tree), level)
    hit = _TREE_PLANES.get(key)
    if hit is None or hit[0] is not tree:
        if len(_TREE_PLANES) > 4096:  # many models loaded in turn: start again
            _TREE_PLANES.clear()
        hit = _TREE_PLANES[key] = (tree, tree_planes(tree.centroids, level))
    return hit[1]


@functools.lru_cache(maxsize=64)
def _is_centred(rep: str) -> bool:
    return Representation.parse(rep).center
