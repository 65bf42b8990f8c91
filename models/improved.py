"""An improved pose-histogram classifier: the paper's structure with better inputs.

Same pipeline as Method B (per-part TSVQ codebooks, normalised codeword histograms
concatenated, kernel SVM one-against-one), with these changes:

1. Pose codebooks over ``rotmat+heading+center`` features instead of raw Euler angles: bone
   rotation matrices (no ±180° jumps, no gimbal branches), the turn about the vertical
   removed (a walk facing north and one facing east look alike) and each clip's mean pose
   subtracted (per-actor offsets cancel).
2. A second set of per-part codebooks over ``rotmat+heading+vel4`` (4-frame differences of
   the same features): velocity histograms, concatenated with the pose histograms. They
   carry the temporal information that Method A's strings were meant to add.
3. A histogram pyramid: the histograms of several levels concatenated (3-7 by default), so
   that coarse and fine codewords both count and no single level has to be right.
4. Several independent codebook sets (``n_codebooks``, different seeds), their histograms
   concatenated: the kernel then averages over quantizations, which removes most of the
   run-to-run spread that one random tree set gives (HDM05 cross-subject over codebook seeds:
   98-100% with one set, 100% for each of 6 seeds with three).
5. Histogram kernels: the Hellinger kernel (RBF on square roots) or the exponential
   chi-square kernel, instead of the RBF on raw frequencies.

The level set (among ``level_sets``), the kernel, gamma and C are chosen jointly by the
pooled held-out accuracy of an inner cross-validation over the training clips (stratified,
or by subject when ``fit`` gets ``groups``), ties broken by the held-out margin.

Labels a user can trust (:meth:`ImprovedClassifier.predict_open`): the same inner folds
give out-of-fold margins, from which a calibration map turns a margin into the probability
that the label is right (:mod:`mocapdb.models.calibration`), and a leave-one-class-out
simulation from which a novelty score and its threshold say "unknown" for a clip unlike
every class (:mod:`mocapdb.models.open_set`). A whole clip's novelty also looks at it
through a second view (``novelty_view``, :mod:`mocapdb.models.two_views`: codebooks,
histograms and an SVM on the portable representation, fitted on the same clips and
simulated on the same folds, with a motion-string term, :mod:`mocapdb.models.string_term`).
A clip is named after its most class-like trimmed range, so that its label follows the
motion filling most of it (:mod:`mocapdb.models.dominant`), if the second view sees the same
class in that range. Histogram pyramids: :mod:`mocapdb.models.pyramid`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sklearn
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted, validate_data

from mocapdb.kernels.features import Representation
from mocapdb.models.calibration import METHODS as CALIBRATIONS
from mocapdb.models.calibration import ConfidenceCalibrator
from mocapdb.models.clips import BODY_PARTS, ClipSet, as_clipset
from mocapdb.models.codebook_encoder import CodebookEncoder, FrameStack
from mocapdb.models.dominant import TRIM, slice_clips, trim_ranges
from mocapdb.models.folds import FitLog, search_folds
from mocapdb.models.method_b import PoseHistogramSVM
from mocapdb.models.open_set import (
    DEFAULT_WEIGHTS,
    UNKNOWN,
    NoveltyRule,
    class_density,
    nearest_distance,
    simulate_open_set,
    unit_roots,
)
from mocapdb.models.pyramid import deep_shares, pyramid
from mocapdb.models.string_term import string_affinity, string_sets
from mocapdb.models.svm import (
    KERNELS,
    class_margins,
    cv_table,
    distances,
    gram,
    kept,
    kernel_scale,
    select_svm,
)
from mocapdb.models.two_views import TwoViews

__all__ = ["Assessment", "ImprovedClassifier"]


@dataclass(frozen=True)
class Assessment:
    """What the model says about each of n clips (or frame ranges)."""

    labels: np.ndarray  # (n,) the decision: a class, or UNKNOWN
    best_labels: np.ndarray  # (n,) the best class, whatever the decision
    confidence: np.ndarray  # (n,) calibrated probability that best_labels is right
    novelty: np.ndarray  # (n,) higher = less like any class; NaN without a rule
    soft: np.ndarray  # (n, n_classes) one-against-one vote shares
    margin: np.ndarray  # (n,) weakest pairwise win of the best class
    spans: np.ndarray  # (n, 2) the frames [a, b) judged (the whole clip: [0, n_frames))
    histograms: np.ndarray  # (n, d) the whole clips' pyramids (what retrieval ranks by)


class ImprovedClassifier(TwoViews, ClassifierMixin, BaseEstimator):
    """Pose + velocity codeword-histogram pyramids and a histogram-kernel SVM.

    Parameters
    ----------
    pose_representation : str, default "rotmat+heading+center"
        Key of ``X.features`` for the pose codebooks.
    velocity_representation : str or None, default "rotmat+heading+vel4"
        Key of ``X.features`` for the velocity codebooks; None uses pose histograms only.
    depth : int, default 7
        Depth of every part codebook; every level must be in ``[1, depth]``.
    level_sets : sequence of sequence of int, default ((3, 4, 5, 6, 7), (4, 5, 6))
        Candidate pyramids: the histograms of every level of a set are concatenated (for
        the pose and the velocity codebooks alike). The inner cross-validation picks one.
    n_codebooks : int, default 3
        Independent codebook sets per representation (seeds drawn from ``random_state``).
    subsample : int, default 4
        Codebooks are fitted on every ``subsample``-th training frame the model reads (so on
        every ``frame_step * subsample``-th frame of a clip).
    frame_step : int, default 2
        The model reads every ``frame_step``-th frame of each clip, for everything it does
        with a clip: codebooks, histograms, motion strings, trims. At HDM05's and CMU's 120
        Hz, neighbouring frames are nearly one pose, and every second frame is as accurate
        as every frame (HDM05 cross-subject seeds 0-9: 1 error in 990 against 2;
        leave-one-subject-out: 5 in 2,870 as before; open set on seeds 0-2: the same
        AUROC, 98.0% known against 98.2%, 86.2% of unknown clips rejected as before) in
        60% of the fit + predict time. The histograms of frame ranges
        (:meth:`range_histograms`, the segments' :mod:`mocapdb.models.range_scores`) count
        every frame of a range: a range may be shorter than the step, and a share is a
        share either way. Models stored before this parameter read every frame, as
        ``frame_step=1``.
    n_iter : int, default 5
        Maximum Lloyd iterations per codebook level (:func:`mocapdb.kernels.tsvq.fit_tsvq`).
        5 is as accurate as 20 on HDM05 (cross-subject 100% for seeds 0-2 with both;
        leave-one-subject-out 1, 1 and 0 errors in 287 with 20, 0, 1 and 1 with 5) at half
        the codebook time.
    kernels : sequence of {"hellinger", "chi2", "rbf"}, default ("hellinger",)
        Candidate kernels, in order of preference on ties. ("hellinger", "chi2") is as
        accurate on HDM05 and costs 1.5 s more per fit: the chi-square distance has no
        matrix-product form.
    C_grid : sequence of float, default (1, 10, 100, 1000)
    gamma_grid : sequence of float, default (0.25, 0.5, 1, 2, 4)
        Multiples of ``1 / mean pairwise distance`` of the training histograms.
    n_splits : int, default 5
        Inner cross-validation folds: stratified (fewer when the smallest class is smaller;
        classes of a single clip are never held out; when no class has 2 clips the first
        candidate is used with C = 10, gamma = 1), or whole groups when ``fit`` gets
        ``groups``.
    calibration : {"platt", "isotonic"}, default "platt"
        The map from the weakest margin to a probability of being right, fitted on the
        inner folds' out-of-fold margins.
    reject_rate : float, default 0.05
        Share of held-out clips of *known* classes the novelty threshold rejects in the
        inner simulation (:class:`mocapdb.models.open_set.NoveltyRule`).
    novelty_weights : tuple of 3 float, default (1, 1, 1)
        Weights of the distance, margin and density in the novelty
        (:class:`mocapdb.models.open_set.NoveltyRule`).
    novelty_view : str or None, default "portable"
        Representation of a second view whose distance, margin and density join a whole
        clip's novelty (``X.features`` must then hold ``"<view>+center"`` and
        ``"<view>+vel4"``; where it does not, in ``fit`` or in ``predict_open``, the clip is
        judged by the per-bone view alone). It never names a clip: labels, confidence and
        trims stay this model's own. None: one view.
    novelty_view_subsample : int, default 8
        ``subsample`` of the second view's codebooks (every 8th frame read, so every 16th of
        a clip at the default ``frame_step``: its codebooks are a third of the fit time they
        would be on every 4th).
    string_levels : sequence of int, default (3,)
        Candidate levels of a motion-string term in the two-view rule
        (:mod:`mocapdb.models.string_term`): the level, or no term, whose rule ranks the
        simulated unknowns best (AUROC on the training clips) is kept. ``()``: no term.
        Among (3, 4, 5) the HDM05 simulations chose 3 in 21 of 22 open-set folds and no
        term in the other; each candidate costs about 0.5 s of a 190-clip fit.
    trim : sequence of float, default (0.0, 0.2)
        Shares cut off each end of a clip to form the candidate ranges of
        :meth:`predict_open` (``(0.0,)``: the whole clip only).
    trim_gain : float, default 4.0
        A trimmed range names the clip only when its novelty is lower than the whole
        clip's by more than this (the middle of a deposit looks like a squat; a squat framed
        by two jogs looks like one much more than the whole does). 2.0 names 95% of framed
        HDM05 clips right against 87-93% with 4.0, but a plain deposit clip of HDM05's test
        actors as a squat (cross-subject, 2 seeds in 3). With a second view, the range must
        also be of that class to the view (a deposit's middle is a squat per bone, not to
        the portable view).
    random_state : None, int or numpy.random.RandomState

    Attributes
    ----------
    classes_ : ndarray, shape (n_classes,)
    encoders_ : list of (str, CodebookEncoder)
        ``("pose", encoder)`` and ``("velocity", encoder)`` pairs, ``n_codebooks`` of each.
    selected_ : dict
        ``levels``, ``kernel``, ``gamma`` (multiple of the scale), ``C`` and
        ``cv_accuracy`` (pooled inner held-out accuracy; NaN when no search ran).
    cv_results_ : dict
        Columns ``setting`` ((levels, kernel, g)), ``C``, ``accuracy`` (pooled held-out)
        and ``margin`` (see :func:`mocapdb.models.svm.cv_table`).
    svm_ : PoseHistogramSVM
        The final SVM on all training clips.
    y_fit_ : ndarray of int, shape (n_train,)
        Class index of each training clip (the rows of ``svm_.H_fit_``).
    calibrator_ : ConfidenceCalibrator or None
        None when the inner cross-validation could not run (then confidence is the plain
        logistic squash of the margin).
    novelty_ : NoveltyRule or None
        The per-bone view's rule: it ranks a clip's trims, and decides on frame ranges
        (segments), whose novelty :meth:`assess` shifts onto :attr:`threshold_`. None when
        there was nothing to simulate (then no clip is ``unknown``).
    view_ : ImprovedClassifier or None
        The second view (``novelty_view``), or None.
    open_rule_ : ViewSumRule or None
        Both views' terms summed: the rule that decides whole clips (None without a view).
    string_level_ : int or None
        The level of the motion-string term in ``open_rule_`` (None: no such term).
    strings_ : list of (ndarray, ndarray)
        The training clips' strings at that level, per (encoder, part) of the first codebook
        set, packed (:func:`mocapdb.models.string_term.pack`).
    fit_log_ : FitLog
        The codebooks, the model selection and the final SVM, with the clip ids each saw.

    Examples
    --------
    >>> clf = ImprovedClassifier(random_state=0)  # doctest: +SKIP
    >>> clf.fit(train, train.labels, groups=train.subjects).predict(test)  # doctest: +SKIP
    """

    def __init__(
        self,
        pose_representation="rotmat+heading+center",
        velocity_representation="rotmat+heading+vel4",
        depth=7,
        level_sets=((3, 4, 5, 6, 7), (4, 5, 6)),
        n_codebooks=3,
        subsample=4,
        frame_step=2,
        n_iter=5,
        kernels=("hellinger",),
        C_grid=(1.0, 10.0, 100.0, 1000.0),
        gamma_grid=(0.25, 0.5, 1.0, 2.0, 4.0),
        n_splits=5,
        calibration="platt",
        reject_rate=0.05,
        novelty_weights=DEFAULT_WEIGHTS,
        trim=TRIM,
        trim_gain=4.0,
        novelty_view="portable",
        novelty_view_subsample=8,
        string_levels=(3,),
        random_state=None,
    ):
        self.pose_representation = pose_representation
        self.velocity_representation = velocity_representation
        self.depth = depth
        self.level_sets = level_sets
        self.n_codebooks = n_codebooks
        self.subsample = subsample
        self.frame_step = frame_step
        self.n_iter = n_iter
        self.kernels = kernels
        self.C_grid = C_grid
        self.gamma_grid = gamma_grid
        self.n_splits = n_splits
        self.calibration = calibration
        self.reject_rate = reject_rate
        self.novelty_weights = novelty_weights
        self.trim = trim
        self.trim_gain = trim_gain
        self.novelty_view = novelty_view
        self.novelty_view_subsample = novelty_view_subsample
        self.string_levels = string_levels
        self.random_state = random_state

    def _check_params(self) -> list[tuple[int, ...]]:
        sets = self.level_sets
        ok = not isinstance(sets, str) and hasattr(sets, "__len__") and len(sets) > 0
        ok = ok and all(
            hasattr(s, "__len__")
            and len(s) > 0
            and all(isinstance(L, int | np.integer) and 1 <= L <= self.depth for L in s)
            for s in sets
        )
        if not ok:
            raise ValueError(
                f"'level_sets' must be a non-empty sequence of non-empty "
                f"sequences of ints in [1, depth={self.depth}] (got {sets!r})"
            )
        bad = [k for k in self.kernels if k not in KERNELS]
        if isinstance(self.kernels, str) or not len(self.kernels) or bad:
            raise ValueError(
                f"'kernels' must be a non-empty sequence from {KERNELS} (got {self.kernels!r})"
            )
        if (
            isinstance(self.n_codebooks, bool)
            or not isinstance(self.n_codebooks, int)
            or self.n_codebooks < 1
        ):
            raise ValueError(f"'n_codebooks' must be an int >= 1 (got {self.n_codebooks!r})")
        step = self.frame_step
        if isinstance(step, bool) or not isinstance(step, int | np.integer) or step < 1:
            raise ValueError(f"'frame_step' must be an int >= 1 (got {step!r})")
        if self.calibration not in CALIBRATIONS:
            raise ValueError(
                f"'calibration' must be one of {CALIBRATIONS} (got {self.calibration!r})"
            )
        trim_ranges(10, self.trim)  # raises on bad shares
        NoveltyRule(self.reject_rate, self.novelty_weights)._signed_weights()  # raises too
        if self.novelty_view is not None and not isinstance(self.novelty_view, str):
            raise ValueError(
                f"'novelty_view' must be a representation name or None (got {self.novelty_view!r})"
            )
        levels = self.string_levels
        if isinstance(levels, str) or not all(
            isinstance(L, int | np.integer) and not isinstance(L, bool) and L >= 1 for L in levels
        ):
            raise ValueError(f"'string_levels' must be a sequence of ints >= 1 (got {levels!r})")
        return [tuple(int(L) for L in s) for s in sets]

    def __setstate__(self, state):
        # Models stored before frame_step existed read every frame (skops and pickle both
        # restore an estimator through here).
        super().__setstate__({"frame_step": 1, **state})

    def _read(self, X) -> ClipSet:
        """The clips of ``X`` as the model reads them: every ``frame_step``-th frame."""
        return as_clipset(X).every(int(self.frame_step))

    def _encode(self, X, stack=None, first=None) -> list[dict[str, np.ndarray]]:
        """Every codebook's deepest-level codeword shares per part, (n_clips, 2**depth) each:
        one ``bincount`` over all clips, from which every level is a sum of adjacent bins.
        ``first``, a list, receives the codes of the first codebook set's encoders."""
        out = []
        stack = stack or FrameStack(X)
        for k, (_, enc) in enumerate(self.encoders_):
            codes = enc.transform(X, stack)
            if first is not None and k < self._set_size():
                first.append(codes)
            out.append({part: deep_shares(codes[part], enc.depths_[part]) for part in BODY_PARTS})
        return out

    def _set_size(self) -> int:
        """Encoders per codebook set (pose, and velocity if any)."""
        return len(self.encoders_) // self.n_codebooks

    def _encode_with_spans(self, X, spans, first=None):
        """:meth:`_encode` of the clips of ``X`` and of their ranges ``(i, a, b)``. A range of
        an uncentred representation is a slice of the clip's codes; a centred one is
        re-centred on its own mean and encoded again. ``first``: as :meth:`_encode`'s."""
        whole, ranges = [], []
        stack, sliced = FrameStack(X), None
        for k, (_, enc) in enumerate(self.encoders_):
            codes = enc.transform(X, stack)
            if first is not None and k < self._set_size():
                first.append(codes)
            whole.append({p: deep_shares(codes[p], enc.depths_[p]) for p in BODY_PARTS})
            if Representation.parse(enc.representation).center:
                if sliced is None:
                    sliced = FrameStack(slice_clips(X, spans))
                codes = enc.transform(sliced.X, sliced)
            else:
                codes = {p: [codes[p][i][a:b] for i, a, b in spans] for p in BODY_PARTS}
            ranges.append({p: deep_shares(codes[p], enc.depths_[p]) for p in BODY_PARTS})
        return whole, ranges

    def fit(self, X, y, clip_ids=None, groups=None):
        """Fit codebooks on the training clips, select the level set, kernel, gamma and C by
        inner cross-validation on them, and fit the final SVM.

        Parameters
        ----------
        X : ClipSet or Dataset
            Training clips with both representations.
        y : array-like, shape (n_clips,)
        clip_ids : array-like, optional
            Overrides ``X.clip_ids`` in ``fit_log_``.
        groups : array-like, shape (n_clips,), optional
            E.g. the training clips' subjects: the inner cross-validation then holds out whole
            subjects, which matches a cross-subject outer protocol (xsub, loso).
        """
        level_sets = self._check_params()
        with _internal_arrays():
            self._fit(level_sets, self._read(as_clipset(X, clip_ids)), y, groups)
        return self

    def _fit(self, level_sets, X, y, groups, folds=None):
        """The fit, on the inner ``folds`` given (the second view's: its simulation's rows
        must be the first view's) or drawn; returns the open-set simulation (or None)."""
        ids, y = X.clip_ids, np.asarray(y)
        if y.shape != (len(X),):
            raise ValueError(f"'y' must have one label per clip, shape ({len(X)},) (got {y.shape})")
        self.classes_, yi = np.unique(y, return_inverse=True)
        if len(self.classes_) < 2:
            raise ValueError(f"'y' must hold at least 2 classes (got {len(self.classes_)})")
        if UNKNOWN in set(self.classes_.tolist()):
            raise ValueError(f"'y' must not use the name {UNKNOWN!r}: it is the open-set decision")
        streams = [("pose", self.pose_representation)]
        if self.velocity_representation is not None:
            streams.append(("velocity", self.velocity_representation))
        rng = check_random_state(self.random_state)
        seeds = rng.randint(0, 2**31 - 1, size=(self.n_codebooks, len(streams)))
        log = FitLog()
        self.encoders_ = []
        stack = FrameStack(X)
        for j in range(self.n_codebooks):
            for (stream, rep), seed in zip(streams, seeds[j], strict=True):
                enc = CodebookEncoder(
                    rep,
                    BODY_PARTS,
                    depth=self.depth,
                    subsample=self.subsample,
                    n_iter=self.n_iter,
                    random_state=int(seed),
                )
                self.encoders_.append((stream, enc.fit(X, stack=stack)))
                log.extend_from(f"set {j} ", enc.fit_log_)
        first = []
        deep = self._encode(X, stack, first)
        del stack

        candidates = [(levels, k) for k in self.kernels for levels in level_sets]
        self.cv_results_ = {}
        if folds is None:
            folds = search_folds(yi, self.n_splits, rng, groups)
        dist = {}  # candidate -> its training distances (n x n), for the final fit
        if folds:

            def grams():
                # A generator: one candidate's Gram matrices in memory at a time.
                for levels, kernel in candidates:
                    H = pyramid(deep, levels)
                    D = dist[levels, kernel] = distances(H, H, kernel)
                    scale = kernel_scale(D)
                    for g in self.gamma_grid:
                        yield (levels, kernel, g), np.exp(-g * scale * D)

            (levels, kernel, g), C, table = select_svm(grams(), yi, self.C_grid, folds)
            self.cv_results_ = cv_table(table)
            log.add("model selection", ids)
            accuracy = table[(levels, kernel, g), C][0]
        else:
            (levels, kernel), g, C, accuracy = candidates[0], 1.0, 10.0, float("nan")
        self.selected_ = {
            "levels": levels,
            "kernel": kernel,
            "gamma": g,
            "C": C,
            "cv_accuracy": accuracy,
        }
        H = pyramid(deep, levels)
        D = dist.get((levels, kernel))
        dist.clear()  # the other candidates' matrices
        self.svm_ = PoseHistogramSVM(kernel, C_grid=(C,), gamma_grid=(g,))
        self.svm_.fit(H, yi, ids, distances_=D)
        self.y_fit_ = yi
        log.extend_from("final ", self.svm_.fit_log_)
        two_views = bool(self.view_representations()) and all(
            r in X.features for r in self.view_representations()
        )
        levels = list(self.string_levels) if (two_views and folds) else []
        sets = {L: string_sets(first, self._first_depths(), L) for L in levels}
        affinities = [string_affinity(sets[L]) for L in levels]
        sim = self._fit_trust(H, D, yi, folds, ids, log, affinities)
        self.view_, self.open_rule_, self.string_level_, self.strings_ = None, None, None, []
        if self.novelty_ is not None and two_views:
            # Drawn after everything else: the first view is the same with or without it.
            terms = self._fit_view(X, y, groups, folds, sim, int(rng.randint(0, 2**31 - 1)), log)
            if terms is not None and levels:
                self._pick_string_level(sim, terms, levels, sets)
        self.fit_log_ = log
        return sim

    def _first_depths(self) -> list[dict]:
        return [enc.depths_ for _, enc in self.encoders_[: self._set_size()]]

    def _fit_trust(self, H, D, yi, folds, ids, log, affinities=()):
        """The calibration map and the novelty rule, from the inner folds (training clips
        only; see :mod:`mocapdb.models.open_set`); returns the simulation (or None).
        ``D``: the distances of ``H`` to itself (the search's)."""
        self.calibrator_, self.novelty_ = None, None
        if not folds:
            return None
        K = np.exp(-self.svm_.gamma_ * D)
        R = unit_roots(H)
        sim = simulate_open_set(K, R @ R.T, yi, folds, self.svm_.C_, affinities)
        log.add("open-set simulation", ids)
        if len(sim.oof_margin):
            # Wrong answers teach the map its slope: a model right on every held-out training
            # clip (the job's, on HDM05) would otherwise give every clip one confidence. The
            # simulation's clips of a held-out class are wrong by construction, as a clip of
            # a motion the model never learnt is.
            self.calibrator_ = ConfidenceCalibrator(self.calibration)
            self.calibrator_.fit(
                np.concatenate([sim.oof_margin, sim.margin]),
                np.concatenate([sim.oof_correct, sim.correct]),
            )
        if len(sim.distance) and not sim.unknown.all():
            self.novelty_ = NoveltyRule(self.reject_rate, self.novelty_weights).fit(
                sim.distance, sim.margin, sim.density, sim.unknown
            )
        return sim

    def _histograms(self, X) -> np.ndarray:
        check_is_fitted(self, "svm_")
        return pyramid(self._encode(self._read(X)), self.selected_["levels"])

    def range_histograms(self, X, starts, ends) -> np.ndarray:
        """Histograms of frame ranges ``[starts[i], ends[i])`` of the single clip in ``X``,
        shape (n_ranges, n_features): the clip is encoded once and each range's codeword
        counts are differences of running counts, so thousands of candidate ranges cost
        about as much as one clip. Equal to encoding each range's slice of the features
        (which is the range's own features only for representations without ``center``).
        Every frame of a range counts, whatever ``frame_step``."""
        check_is_fitted(self, "svm_")
        X = as_clipset(X)
        if len(X) != 1:
            raise ValueError(f"'X' must hold exactly 1 clip (got {len(X)})")
        starts, ends = np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64)
        n = len(next(iter(X.features.values()))[0])
        if starts.shape != ends.shape or np.any(starts < 0) or np.any(ends > n):
            raise ValueError(f"ranges must lie in [0, {n}] with one end per start")
        if np.any(ends <= starts):
            raise ValueError("every range must hold at least 1 frame (ends > starts)")
        inv_length = 1.0 / (ends - starts).astype(np.float64)[:, None]
        deep, stack = [], FrameStack(X)
        for _, enc in self.encoders_:
            codes = enc.transform(X, stack)
            shares = {}  # each part's codeword shares per range, at the tree's depth
            for part in BODY_PARTS:
                c = codes[part][0]
                running = np.zeros((len(c) + 1, 2 ** enc.depths_[part]))
                running[np.arange(1, len(c) + 1), c] = 1.0
                np.cumsum(running, axis=0, out=running)
                shares[part] = (running[ends] - running[starts]) * inv_length
            deep.append(shares)
        return pyramid(deep, self.selected_["levels"])

    def range_margins(self, X, starts, ends) -> np.ndarray:
        """Every class's weakest pairwise win on each frame range of the clip in ``X``,
        shape (n_ranges, n_classes) (see :meth:`range_histograms`,
        :meth:`PoseHistogramSVM.class_margins`)."""
        return self.svm_.class_margins(self.range_histograms(X, starts, ends))

    def class_margins(self, X) -> np.ndarray:
        """Every class's weakest pairwise win on each clip, shape (n_clips, n_classes)."""
        return self.svm_.class_margins(self._histograms(X))

    def transform(self, X) -> np.ndarray:
        """The selected histogram pyramids of every clip, shape (n_clips, n_features): the
        model's representation (query by example ranks clips by it, see
        :mod:`mocapdb.pipeline.search`)."""
        return self._histograms(X)

    def soft_scores(self, X) -> np.ndarray:
        """Soft scores per class, shape (n, n_classes): the one-against-one votes divided by
        the number of binary SVMs (rows sum to 1), columns in ``classes_`` order."""
        return self.svm_.soft_scores(self._histograms(X))

    def decision_function(self, X) -> np.ndarray:
        """Votes plus squashed decision values, (n, n_classes) (a vector for 2 classes):
        their argmax is :meth:`predict` (see :meth:`PoseHistogramSVM.decision_function`)."""
        return self.svm_.decision_function(self._histograms(X))

    def predict(self, X) -> np.ndarray:
        """Labels: most one-against-one votes, ties broken by the summed decision values."""
        return self.classes_[self.svm_.predict(self._histograms(X))]

    def confidence(self, margin) -> np.ndarray:
        """Calibrated probability that a label with this weakest margin is right (the
        logistic squash ``1 / (1 + exp(-2 margin))`` where no calibration could be fitted)."""
        check_is_fitted(self, "svm_")
        m = np.asarray(margin, dtype=np.float64)
        if self.calibrator_ is None:
            return 1.0 / (1.0 + np.exp(-2.0 * m))
        return self.calibrator_.predict(m)

    @property
    def open_rule(self):
        """The rule that decides whole clips: both views' (``open_rule_``) or the per-bone
        one's (``novelty_``, None: never ``unknown``)."""
        check_is_fitted(self, "svm_")
        two = getattr(self, "open_rule_", None)
        return self.novelty_ if two is None else two

    @property
    def threshold_(self) -> float:
        """The novelty above which a clip (or a segment) is ``unknown`` (inf: never)."""
        rule = self.open_rule
        return np.inf if rule is None else rule.threshold_

    def _shift(self) -> float:
        """What moves the per-bone novelty onto :attr:`threshold_`: a range judged by the
        per-bone view alone is ``unknown`` exactly when the per-bone rule says so."""
        rule = self.open_rule
        if rule is None or rule is self.novelty_ or not np.isfinite(rule.threshold_):
            return 0.0
        return rule.threshold_ - self.novelty_.threshold_

    def _class_margins(self, H, K=None):
        """:func:`class_margins` of histograms ``H``; ``K``: their kernel values against every
        training clip, if computed (else only the support vectors' columns are)."""
        with _internal_arrays():
            return class_margins(self.svm_.svc_, self.svm_._gram(H) if K is None else K)

    def _gram_to_fit(self, H):
        """Kernel values of histograms ``H`` against every training clip: the density term
        reads them all, and the SVM the support vectors' among them (one evaluation)."""
        svm = self.svm_
        H = validate_data(svm, H, dtype=np.float64, reset=False)
        return gram(H, svm.H_fit_, svm.kernel, svm.gamma_, fitted=True)

    def _novelty_terms(self, H, pred, margin, K):
        """(distance, margin, density) of histograms ``H`` to the training clips of ``pred``
        (``K``: :meth:`_gram_to_fit` of ``H``)."""
        svm = self.svm_
        fit_roots = kept(svm.H_fit_, "unit roots", lambda: unit_roots(svm.H_fit_))
        dist = nearest_distance(unit_roots(H), fit_roots, self.y_fit_, pred)
        return dist, margin, class_density(K, self.y_fit_, pred)

    def assess(self, X=None, labels=None, *, histograms=None) -> Assessment:
        """Judge every clip of ``X`` (or ``histograms``, :meth:`transform` of it) as a
        whole: best class, calibrated confidence, novelty and the decision, by the per-bone
        view (its novelty shifted onto :attr:`threshold_`; :meth:`predict_open` adds the
        second view). ``labels`` (class names, one per clip) judges that class instead of
        the best one."""
        return self._assess(X, labels, histograms)[0]

    def _assess(self, X, labels, histograms):
        """(:meth:`assess`, the per-bone novelty terms it scored or None without a rule)."""
        check_is_fitted(self, "svm_")
        H = self._histograms(X) if histograms is None else np.asarray(histograms)
        K = None if self.novelty_ is None else self._gram_to_fit(H)
        pred, M, votes = self._class_margins(H, K)
        if labels is not None:
            labels = np.asarray(labels)
            pred = np.minimum(np.searchsorted(self.classes_, labels), len(self.classes_) - 1)
            if labels.shape != pred.shape or np.any(self.classes_[pred] != labels):
                raise ValueError(f"'labels' must be classes of the model {list(self.classes_)}")
        rows = np.arange(len(pred))
        margin = M[rows, pred]
        best = self.classes_[pred]
        terms = None
        if self.novelty_ is None:
            novelty = np.full(len(pred), np.nan)
            decision = best.astype(object)
        else:
            terms = self._novelty_terms(H, pred, margin, K)
            novelty = self.novelty_.score(*terms) + self._shift()
            decision = np.where(novelty > self.threshold_, UNKNOWN, best).astype(object)
        n = (
            np.array([len(x) for x in next(iter(as_clipset(X).features.values()))])
            if (X is not None)
            else np.zeros(len(pred), dtype=np.int64)
        )
        judged = Assessment(
            decision,
            best,
            self.confidence(margin),
            novelty,
            votes / np.maximum(votes.sum(axis=1, keepdims=True), 1e-12),
            margin,
            np.column_stack([np.zeros(len(pred), dtype=np.int64), n]),
            H,
        )
        return judged, terms

    def predict_open(self, X) -> Assessment:
        """:meth:`assess` of each clip, named after its most class-like range among the
        whole clip and its trims (:mod:`mocapdb.models.dominant`): the trim of lowest
        novelty (largest margin without a novelty rule) if that beats the whole clip's by
        more than ``trim_gain``. Its best class, confidence, soft scores, margin and span
        replace the whole clip's; the novelty, and so whether the clip is ``unknown``, stay
        the whole clip's."""
        check_is_fitted(self, "svm_")
        X = as_clipset(X)
        n_frames = np.array([len(x) for x in next(iter(X.features.values()))], dtype=np.int64)
        # Everything below reads the frames the model reads; the spans it returns are
        # frames of the clips as given (a range read as frames a..b-1 covers the clip's
        # frames up to the next one read).
        X = self._read(X)
        step = int(self.frame_step)
        lengths = np.array([len(x) for x in next(iter(X.features.values()))], dtype=np.int64)
        spans = [(i, a, b) for i, n in enumerate(lengths) for a, b in trim_ranges(n, self.trim)[1:]]
        first = []
        deep, deep_spans = self._encode_with_spans(X, spans, first)
        levels = self.selected_["levels"]
        whole, terms = self._assess(None, None, pyramid(deep, levels))
        whole.spans[:, 1] = n_frames
        # The trims are ranked by the per-bone view, which scores them (the whole clip too).
        key_whole = whole.novelty if self.novelty_ is not None else -whole.margin
        whole = self._both_views(X, whole, first, terms)
        if not spans:
            return whole
        part = self.assess(histograms=pyramid(deep_spans, levels))
        owner = np.array([i for i, _, _ in spans])
        key_part = part.novelty if self.novelty_ is not None else -part.margin
        pick = np.full(len(lengths), -1)
        best = key_whole - self.trim_gain
        for j in np.argsort(key_part, kind="stable"):
            i = owner[j]
            if key_part[j] < best[i]:
                best[i], pick[i] = key_part[j], j
        take = pick >= 0
        take[take] = self._view_agrees(
            X, [spans[j] for j in pick[take]], part.best_labels[pick[take]]
        )
        out = {f: np.array(getattr(whole, f), copy=True) for f in Assessment.__dataclass_fields__}
        # A trim only ever names the clip; the novelty, and so whether the clip is accepted
        # at all, stays the whole clip's (the middle of an unknown motion can look known).
        for f in ("best_labels", "confidence", "soft", "margin"):
            out[f][take] = getattr(part, f)[pick[take]]
        accepted = out["labels"] != UNKNOWN
        out["labels"][accepted] = out["best_labels"][accepted]
        read = np.array([[spans[j][1], spans[j][2]] for j in pick[take]]).reshape(-1, 2)
        out["spans"][take] = np.minimum(read * step, n_frames[take, None])
        return Assessment(**out)

    def predict_scores(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(labels, soft scores) from one encoding pass."""
        pred, soft = self.svm_.predict_scores(self._histograms(X))
        return self.classes_[pred], soft


def _internal_arrays():
    """scikit-learn without its per-call checks, for the ~200 SVC fits and decision
    functions of a fit on kernel matrices this module computed (finite by construction) with
    parameters it chose: the checks (finiteness, parameter and target validation) cost about
    as much as libsvm itself on ~200 clips (measured: 60 fit + decision pairs on a 127-clip
    kernel, 0.45-0.87x the time with them skipped). The user's own inputs are checked before
    (:meth:`ImprovedClassifier._check_params`, the label checks in ``fit``)."""
    return sklearn.config_context(assume_finite=True, skip_parameter_validation=True)
