"""An :class:`~mocapdb.models.improved.ImprovedClassifier`'s histograms and margins on many
frame ranges of one clip, from one pass over the clip's frames.

The segmenter asks a model about thousands of overlapping ranges. Asking it clip by clip
(:meth:`ImprovedClassifier.class_margins` on sliced, re-centred ranges) encodes every frame
once per range that holds it, some 30 times. :class:`RangeScorer` projects each frame once
on every decision plane of every codebook tree and gets each range's codeword counts from
prefix sums (:mod:`mocapdb.kernels.range_codes`), centred on the range's mean where the
representation is centred. The histograms equal the model's own on each range's features,
up to floating-point rounding of decisions within ~1e-6 of a plane.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mocapdb.kernels.features import Representation
from mocapdb.kernels.range_codes import centred_range_counts, greedy_codes, tree_planes
from mocapdb.models.clips import BODY_PARTS
from mocapdb.models.svm import class_margins

__all__ = ["RangeScorer", "uncentred_name"]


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
        # Per encoder: ("centred", [(Z, c, Z summed up to each point)] per part), or
        # ("uncentred", running pyramid counts at the points in the histogram's column order).
        self._encoders = []
        for _, enc in est.encoders_:
            X = uncentred[uncentred_name(enc.representation)]
            centred = Representation.parse(enc.representation).center
            per_part = []
            for part in BODY_PARTS:
                W, c = tree_planes(enc.trees_[part].centroids, self._top)
                Z = np.asarray(X[:, enc.columns_[part]], dtype=np.float64) @ W
                if centred:
                    run = np.zeros((len(self.points), W.shape[1]))
                    run[1:] = np.add.reduceat(Z[a:b], self.points[:-1] - a, axis=0)
                    per_part.append((Z, c, np.cumsum(run, axis=0, out=run)))
                else:
                    codes = greedy_codes(Z[a:b], c, self._top)
                    run = np.zeros((len(self.points), bins))
                    run[1:] = np.bincount(
                        segment * bins + codes, minlength=len(gaps) * bins
                    ).reshape(-1, bins)
                    per_part.append(np.cumsum(run, axis=0, out=run))
            if centred:
                self._encoders.append(("centred", per_part))
            else:
                pyramid = [_coarsen(per_part, L) for L in self.levels]
                self._encoders.append(("uncentred", np.hstack([b for p in pyramid for b in p])))
        self._sv = None

    def histograms(self, starts, ends) -> np.ndarray:
        """The model's histograms of the frame ranges ``[starts[r], ends[r])`` (ends and starts
        among ``points``), shape (m, n_features), in the column order of
        :meth:`ImprovedClassifier.transform`."""
        starts, ends = np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64)
        si, ei = np.searchsorted(self.points, starts), np.searchsorted(self.points, ends)
        last = len(self.points) - 1
        if np.any(self.points[np.minimum(si, last)] != starts) or np.any(
            self.points[np.minimum(ei, last)] != ends
        ):
            raise ValueError("every range must start and end at one of the scorer's 'points'")
        inv_length = 1.0 / (ends - starts).astype(np.float64)[:, None]
        blocks = []
        for kind, data in self._encoders:
            if kind == "uncentred":
                blocks.append((data[ei] - data[si]) * inv_length)
                continue
            counts = []
            for Z, c, run in data:
                means = (run[ei] - run[si]) * inv_length
                counts.append(
                    centred_range_counts(Z, c, self._top, starts, ends, means=means) * inv_length
                )
            # ImprovedClassifier._hist's order: level after level, part after part, per set.
            blocks += [b for L in self.levels for b in _coarsen(counts, L)]
        return np.hstack(blocks)

    def margins(self, starts, ends, *, dtype=np.float64) -> np.ndarray:
        """Every class's weakest pairwise win on each range, (m, n_classes) (see
        :meth:`ImprovedClassifier.class_margins`). ``dtype=np.float32`` computes the
        Hellinger kernel's matrix product in single precision (twice as fast)."""
        H = self.histograms(starts, ends)
        svm = self.est.svm_
        if svm.kernel != "hellinger" or getattr(svm, "ovr_", None):
            return self._keep(svm.class_margins(H))
        if self._sv is None:
            cols = np.unique(svm.svc_.support_)
            S = svm.H_fit_[cols]
            self._sv = (cols, np.sqrt(S), S.sum(axis=1))
        cols, root_sv, norm_sv = self._sv
        # ||sqrt(h) - sqrt(s)||^2 = sum(h) + sum(s) - 2 sqrt(h) . sqrt(s): one product.
        dot = np.sqrt(H).astype(dtype) @ root_sv.T.astype(dtype)
        D = np.maximum(H.sum(axis=1)[:, None] + norm_sv[None, :] - 2.0 * dot, 0.0)
        K = np.zeros((len(H), len(svm.H_fit_)))
        K[:, cols] = np.exp(-svm.gamma_ * D)
        return self._keep(class_margins(svm.svc_, K)[1])

    def _keep(self, M: np.ndarray) -> np.ndarray:
        return M if self.columns is None else M[:, self.columns]


def _coarsen(per_part, level: int) -> list[np.ndarray]:
    """Each part's counts (rows, 2**depth) summed into the ``level`` codewords (children
    ``2i, 2i+1`` of node ``i``, the greedy codes' prefix property)."""
    out = []
    for x in per_part:
        while x.shape[1] > 2**level:
            x = x[:, 0::2] + x[:, 1::2]
        out.append(x)
    return out
