"""Segmentation of long clips into labelled frame ranges: a two-stage partition search.

Stage 1, cut points: candidate ranges start and end on a grid of ``STEP_S`` seconds and last
``MIN_S`` to ``MAX_S``. The model's range classifier (``<model>:ranges``,
:class:`mocapdb.models.ranges.RangeClassifier`) scores every candidate from one encoding of
the clip, and dynamic programming finds the partition that maximises the sum over its ranges
of ``length * tanh(best margin)`` plus ``CUT_BONUS_S * fps`` per range. The bonus makes it
cut too often: its cut points are candidates, not the answer.

Stage 2, labels: every range between two cut points (at most ``JOIN_MAX`` pieces and
``JOIN_MAX_S`` seconds) is scored by the stored model itself, on the range's own features
(centred per range, as its training clips were), and by the range classifier. The same
dynamic programming, with ``length * (tanh(model margin) + tanh(range margin))`` and a cost
of ``PENALTY_S * fps`` per range, picks the partition; neighbours with one label are merged.
Each merged segment is then judged by the model's open-set rule on its own features, as a
whole clip would be (:meth:`ImprovedClassifier.assess` of its class): one unlike its class
is labelled ``unknown``, its best class and score kept beside the decision.

Why two models: the model alone cannot tell a range that spans a boundary from one that
does not, and the range classifier alone labels less well (both measured, with windowed
labelling, in ``bench/segment.py``). A model whose method has no margins (the paper's
methods) leaves stage 2 to the range classifier.

Cost: both models score their thousands of candidates through a
:class:`~mocapdb.models.range_scores.RangeScorer`, which projects each frame once on every
codebook plane and gets each range's histogram from running sums (each centred range's
codes by a walk on those projections, :mod:`mocapdb.kernels.range_codes`), instead of
encoding every candidate's frames again (``bench/segment_speed.py`` times both). The range
classifier's Hellinger products run in float32: they only rank candidate cuts. The products
skip the codewords a clip never uses, and stage 2 gets the range classifier's margins of the
ranges stage 1 scored (about 70% of them) from the scorer's memo.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mocapdb.kernels.features import features_each
from mocapdb.models.decision import UNKNOWN
from mocapdb.models.range_scores import RangeScorer, uncentred_name
from mocapdb.models.registry import METHODS

STEP_S = 0.2  # grid of candidate cut points (0.1 s: same accuracy, 1.3x slower)
MIN_S = 0.4  # shortest range (HDM05's shortest clips, single hops, are 0.7 s)
MAX_S = 2.5  # longest stage-1 range (its cuts are candidates; stage 2 joins them)
CUT_BONUS_S = 0.083  # stage 1: reward per range, so that it over-segments
PENALTY_S = 0.25  # stage 2: cost per range
JOIN_MAX = 8  # stage 2: a range joins at most this many stage-1 pieces ...
JOIN_MAX_S = 10.0  # ... and lasts at most this long (longer motions are merged runs)


@dataclass(frozen=True)
class Segment:
    first_frame: int  # 1-based, inclusive
    last_frame: int
    label: str  # the decision: best_label, or UNKNOWN when the range is unlike every class
    score: float  # the model's confidence in best_label, in (0, 1)
    best_label: str = ""  # the class the range looks most like ("" before the decision)
    novelty: float = float("nan")  # the model's novelty of the range (NaN: no open-set rule)


def ranges_model(model: str) -> str:
    """Name of a model's range classifier in the ``models`` table."""
    return f"{model}:ranges"


def best_partition(n_points: int, first: np.ndarray, last: np.ndarray, value: np.ndarray):
    """Indices of the candidate ranges ``first[i] -> last[i]`` (grid point indices) that
    partition points ``0 .. n_points - 1`` with the largest total ``value``; None when no
    chain of candidates reaches the last point."""
    order = np.argsort(last, kind="stable")
    first, last, value = first[order], last[order], value[order]
    bounds = np.searchsorted(last, np.arange(n_points + 1))
    best = np.full(n_points, -np.inf)
    best[0] = 0.0
    choice = np.full(n_points, -1)
    for e in range(1, n_points):
        a, b = bounds[e], bounds[e + 1]
        if a == b:
            continue
        total = best[first[a:b]] + value[a:b]
        k = int(np.argmax(total))
        best[e], choice[e] = total[k], a + k
    if not np.isfinite(best[-1]):
        return None
    path, e = [], n_points - 1
    while e > 0:
        path.append(order[choice[e]])
        e = first[choice[e]]
    return path[::-1]


def grid_points(n: int, fps: float) -> np.ndarray:
    """The frames where candidate ranges start and end: every ``STEP_S`` seconds, and ``n``."""
    return np.unique(np.r_[np.arange(0, n, max(1, round(STEP_S * fps))), n])


def _grid_candidates(grid: np.ndarray, min_len: int, max_len: int):
    i, j = np.triu_indices(len(grid), 1)
    length = grid[j] - grid[i]
    keep = ((length >= min_len) & (length <= max_len)) | ((i == 0) & (j == len(grid) - 1))
    return i[keep], j[keep]


def cut_points(ranger_scores, n: int, fps: float, *, dtype=np.float32) -> np.ndarray:
    """Stage 1: candidate cut frames of one clip, 0 and ``n`` included, from the range
    classifier's scorer of the clip (:meth:`RangeClassifier.range_scorer`)."""
    grid = grid_points(n, fps)
    i, j = _grid_candidates(grid, max(1, round(MIN_S * fps)), round(MAX_S * fps))
    length = (grid[j] - grid[i]).astype(np.float64)
    # Single precision for the one large product (candidates x support vectors x bins).
    M = ranger_scores.margins(grid[i], grid[j], dtype=dtype)
    value = length * np.tanh(M).max(axis=1) + CUT_BONUS_S * fps
    path = best_partition(len(grid), i, j, value)  # never None: 0 -> n is a candidate
    return np.r_[grid[i[path]], n]


def segment_frames(est, method: str, ranger, frames, layout, fps: float) -> list[Segment]:
    """Labelled segments of one clip's raw frames (see the module's docstring); ``est``
    None segments with the range classifier alone."""
    representations_of = METHODS["ranges"].representations
    kind = METHODS[method]
    n = len(frames)
    use_model = est is not None and kind.has_margins and list(est.classes_) == list(ranger.classes_)
    # A model's second view (its portable features) judges whole clips only: segments are
    # decided by the per-bone model, so its features are not computed here (they were:
    # forward kinematics of every long clip, for nothing).
    view = set(getattr(est, "view_representations", list)()) if use_model else set()
    model_reps = [r for r in kind.representations(est) if r not in view] if use_model else []
    # Each uncentred representation once: the range classifier's are those the model's
    # centred ones are centred from, so one pass over the frames serves both.
    names = {uncentred_name(r) for r in [*representations_of(ranger), *model_reps]}
    uncentred = _features(frames, layout, names)
    grid = grid_points(n, fps)  # every range below starts and ends on it
    ranger_scores = ranger.range_scorer(uncentred, grid)
    cuts = cut_points(ranger_scores, n, fps)
    i, j = np.triu_indices(len(cuts), 1)
    length = cuts[j] - cuts[i]
    keep = (j == i + 1) | ((j - i <= JOIN_MAX) & (length <= JOIN_MAX_S * fps))
    i, j = i[keep], j[keep]
    a, b = cuts[i], cuts[j]
    margin = ranger_scores.margins(a, b, dtype=np.float32)  # as in stage 1
    score = np.tanh(margin)
    model_scores = RangeScorer(est, uncentred, grid) if use_model else None
    if use_model:
        margin = model_scores.margins(a, b)  # the model's own, on centred ranges
        score = score + np.tanh(margin)
    value = (b - a) * score.max(axis=1) - PENALTY_S * fps
    path = best_partition(len(cuts), i, j, value)  # never None: consecutive cuts are kept
    label = score.argmax(axis=1)
    if use_model:
        confidence = est.confidence(margin)  # calibrated, as the predictions table's
    else:
        confidence = 1.0 / (1.0 + np.exp(-2.0 * margin))
    out: list[Segment] = []
    for q in path:
        k = label[q]
        conf = float(confidence[q, k])
        name = str(ranger.classes_[k])
        if out and out[-1].label == name:  # merge a run of one label, length-weighted score
            prev = out[-1]
            n1, n2 = prev.last_frame - prev.first_frame + 1, int(b[q] - a[q])
            merged = (prev.score * n1 + conf * n2) / (n1 + n2)
            out[-1] = Segment(prev.first_frame, int(b[q]), name, merged)
        else:
            out.append(Segment(int(a[q]) + 1, int(b[q]), name, conf))
    return _decide(est, out, model_scores) if use_model else _decide(None, out)


def _features(frames, layout, names) -> dict[str, np.ndarray]:
    """The clip's features per representation name (computed together: they share the
    bones' rotations and pose blocks)."""
    names = sorted(names)
    return {r: X for r, (X, _) in zip(names, features_each(frames, layout, names), strict=True)}


def _decide(est, segments, scores=None) -> list[Segment]:
    """Each segment with the open-set decision on its own features (the model's rule for
    its label), or with its label as the decision when there is no rule."""
    if est is None or getattr(est, "novelty_", None) is None:
        return [dataclasses.replace(s, best_label=s.label) for s in segments]
    first = np.array([s.first_frame - 1 for s in segments])
    last = np.array([s.last_frame for s in segments])
    labels = np.array([s.label for s in segments])
    novelty = est.assess(histograms=scores.histograms(first, last), labels=labels).novelty
    out: list[Segment] = []
    for s, v in zip(segments, novelty, strict=True):
        s = dataclasses.replace(
            s,
            label=UNKNOWN if v > est.threshold_ else s.label,
            best_label=s.label,
            novelty=float(v),
        )
        if out and out[-1].label == s.label == UNKNOWN:
            # Neighbours keep different labels: two unknown ones become one, its best class
            # the longer part's, score and novelty length-weighted.
            p = out[-1]
            n1, n2 = p.last_frame - p.first_frame + 1, s.last_frame - s.first_frame + 1
            out[-1] = Segment(
                p.first_frame,
                s.last_frame,
                UNKNOWN,
                (p.score * n1 + s.score * n2) / (n1 + n2),
                p.best_label if n1 >= n2 else s.best_label,
                (p.novelty * n1 + s.novelty * n2) / (n1 + n2),
            )
        else:
            out.append(s)
    return out
