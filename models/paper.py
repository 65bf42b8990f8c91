"""The paper's classifiers, every method and setting from one fit (Kadu & Kuo 2014, Table III).

:class:`PaperSuite` fits, on the training clips only:

1. the codebooks (:class:`~mocapdb.models.codebook_encoder.CodebookEncoder`): a full-body tree to
   ``depth`` for Method A's motion strings and five body-part trees for Method B;
2. Method A (:mod:`~mocapdb.models.method_a`) at every string level: the training strings by
   class, scored as MAX (A-ML*n*) and SIM (A-SL*n*);
3. Method B (:class:`~mocapdb.models.method_b.PoseHistogramSVM`) at every histogram level
   (B-PL*n*), each with its own cross-validated C and gamma;
4. for Method D, out-of-fold scores of the training clips: the training clips are split into
   ``n_inner`` folds; on each, Method A's class sets and the B SVMs (with their own grid
   search) are refitted on the other folds and score the held-out one. The fusion SVMs are
   trained on these scores, so no fusion SVM ever sees a score of a clip that the member
   producing it was fitted on. The codebooks are fitted once on all training clips and
   shared by the inner folds: they are unsupervised (no label reaches them) and refitting a
   depth-13 tree per inner fold would multiply the fit time by ``n_inner``;
5. optionally (``select_levels=True``) the fusion levels, chosen from the same out-of-fold
   predictions instead of the paper's A-SL12, A-SL13, B-PL04, B-PL06.

Setting names follow the paper: ``A-MLn`` (MAX at string level n), ``A-SLn`` (SIM), ``B-PLn``
(pose histograms at level n), ``C`` (score fusion) and ``D`` (SVM fusion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from mocapdb.kernels.similarity import similarity_matrix
from mocapdb.models.clips import BODY_PARTS, FULL_BODY, as_clipset
from mocapdb.models.codebook_encoder import CodebookEncoder, histograms, motion_strings
from mocapdb.models.folds import FitLog, inner_folds
from mocapdb.models.fusion import SVMFusion, score_fusion, svm_fusion
from mocapdb.models.method_a import class_means, normalise_rows, vote_scores
from mocapdb.models.method_b import PoseHistogramSVM

__all__ = ["PaperSuite", "SuiteOutput"]

# The value of an inner-fold one-versus-rest score for a class that fold's training clips do
# not contain (only with classes smaller than n_inner): a confident "not this class".
_ABSENT_OVR = -1.0


@dataclass(frozen=True)
class SuiteOutput:
    """Predictions and soft scores of every method and setting for a set of clips.

    Attributes
    ----------
    classes : ndarray, shape (n_classes,)
        Column order of every score array.
    predictions : dict of str to ndarray, shape (n,)
        Predicted labels by setting name.
    scores : dict of str to ndarray, shape (n, n_classes)
        ``A-MLn``/``A-SLn``: normalised Eq. 6 votes of MAX/SIM. ``B-PLn``: normalised Eq. 10
        votes. ``C``: the Eq. 12 score ``A + w B`` over the fusion settings, divided by its
        row total (what breaks a vote tie). ``D``: ``N_k(p^k)`` of Eq. 15 (unbounded; used
        where the vote ties). Every row of the vote scores sums to 1.
    tie : ndarray of bool, shape (n,)
        Where the hard vote of the fusion settings tied (C and D then used step 2).
    fusion_settings : tuple of str
        The four settings C and D fuse, in Eq. 14 order.
    """

    classes: np.ndarray
    predictions: dict
    scores: dict
    tie: np.ndarray
    fusion_settings: tuple


class PaperSuite(ClassifierMixin, BaseEstimator):
    """Methods A, B, C and D of the paper, at every level, from one fit.

    Parameters
    ----------
    representation : str, default "raw"
        Key of ``X.features`` to quantize (the paper: the raw 59 angles).
    depth : int, default 13
        Depth of the full-body codebook; every string level must be <= depth.
    subsample : int, default 4
        Codebooks are fitted on every ``subsample``-th training frame.
    string_levels : sequence of int, default (10, 11, 12, 13)
        Levels at which A-MLn and A-SLn are reported.
    hist_levels : sequence of int, default (2, 3, 4, 5, 6)
        Levels at which B-PLn is reported; the part codebooks are grown to the deepest.
    fusion_string_levels : pair of int, default (12, 13)
        The A-SL settings fused by C and D (paper: SL12, SL13).
    fusion_hist_levels : pair of int, default (4, 6)
        The B-PL settings fused by C and D (paper: PL04, PL06).
    select_levels : bool, default False
        Choose the fusion levels instead by out-of-fold accuracy on the training clips: the
        best ``len(fusion_string_levels)`` A-SL settings among ``string_levels`` and the
        best B-PL settings among ``hist_levels`` (ties to the paper's levels, then lower).
    w : float, default 1.0
        Weight of B in Method C (Eq. 12; the paper uses 1).
    fit_fusion : bool, default True
        Fit Method D (needs the inner cross-validation). False skips D and, unless
        ``select_levels``, the inner cross-validation.
    n_inner : int, default 5
        Folds of the inner cross-validation that gives the out-of-fold fusion scores.
    C_grid, gamma_grid, n_splits :
        Method B's grid search (see :class:`~mocapdb.models.method_b.PoseHistogramSVM`).
    fusion : SVMFusion or None, default None
        Template of Method D's fusion SVMs (cloned); None means ``SVMFusion()``.
    random_state : None, int or numpy.random.RandomState

    Attributes
    ----------
    classes_ : ndarray, shape (n_classes,)
    encoder_ : CodebookEncoder
    fusion_settings_ : tuple of str
        The four fused settings, e.g. ``("A-SL12", "A-SL13", "B-PL04", "B-PL06")``.
    b_svms_ : dict of int to PoseHistogramSVM
    fusion_ : SVMFusion
        Method D's ``N_k`` (when ``fit_fusion``).
    oof_accuracy_ : dict of str to float
        Out-of-fold accuracy of each setting the inner cross-validation scored.
    fit_log_ : FitLog
        Every fit and the clip ids it saw: the codebooks, the A class sets, each B SVM, each
        inner-fold refit, the level selection and the fusion SVMs.
    """

    def __init__(
        self,
        representation="raw",
        depth=13,
        subsample=4,
        string_levels=(10, 11, 12, 13),
        hist_levels=(2, 3, 4, 5, 6),
        fusion_string_levels=(12, 13),
        fusion_hist_levels=(4, 6),
        select_levels=False,
        w=1.0,
        fit_fusion=True,
        n_inner=5,
        C_grid=(0.1, 1.0, 10.0, 100.0, 1000.0),
        gamma_grid=(0.001, 0.01, 0.1, 1.0, 10.0),
        n_splits=5,
        fusion=None,
        random_state=None,
    ):
        self.representation = representation
        self.depth = depth
        self.subsample = subsample
        self.string_levels = string_levels
        self.hist_levels = hist_levels
        self.fusion_string_levels = fusion_string_levels
        self.fusion_hist_levels = fusion_hist_levels
        self.select_levels = select_levels
        self.w = w
        self.fit_fusion = fit_fusion
        self.n_inner = n_inner
        self.C_grid = C_grid
        self.gamma_grid = gamma_grid
        self.n_splits = n_splits
        self.fusion = fusion
        self.random_state = random_state

    # --- fit --------------------------------------------------------------------------

    def fit(self, X, y, clip_ids=None, groups=None):
        """Fit codebooks, every A and B setting and the fusion on the training clips.

        Parameters
        ----------
        X : ClipSet or Dataset
            Training clips with ``X.features[representation]``.
        y : array-like, shape (n_clips,)
            Class labels; at least 2 classes.
        clip_ids : array-like, optional
            Overrides ``X.clip_ids`` in ``fit_log_``.
        groups : array-like, shape (n_clips,), optional
            E.g. subjects: the inner folds (fusion scores, level selection) and the B grid
            searches then hold out whole groups. None: stratified folds, as the paper's
            5-fold protocol.
        """
        X = as_clipset(X, clip_ids)
        ids = X.clip_ids
        y = np.asarray(y)
        groups = None if groups is None else np.asarray(groups)
        if y.shape != (len(X),) or (groups is not None and groups.shape != y.shape):
            raise ValueError(
                f"'y' and 'groups' must have one entry per clip, shape "
                f"({len(X)},) (got {y.shape}"
                f"{'' if groups is None else f' and {groups.shape}'})"
            )
        self.classes_, yi = np.unique(y, return_inverse=True)
        if len(self.classes_) < 2:
            raise ValueError(f"'y' must hold at least 2 classes (got {len(self.classes_)})")
        a_levels, b_levels = self._levels()
        rng = check_random_state(self.random_state)
        seeds = rng.randint(0, 2**31 - 1, size=3 + len(b_levels))
        log = FitLog()

        self.encoder_ = CodebookEncoder(
            self.representation,
            (FULL_BODY, *BODY_PARTS),
            depth=self.depth,
            part_depth=max(b_levels),
            subsample=self.subsample,
            random_state=int(seeds[0]),
        ).fit(X)
        log.extend_from("", self.encoder_.fit_log_)
        codes = self.encoder_.transform(X)
        strings = {L: self._strings(codes, L) for L in a_levels}
        hists = {L: self._hists(codes, L) for L in b_levels}

        self.oof_accuracy_ = {}
        oof = {}
        if self.fit_fusion or self.select_levels:
            a_cand = a_levels if self.select_levels else tuple(self.fusion_string_levels)
            b_cand = b_levels if self.select_levels else tuple(self.fusion_hist_levels)
            folds = inner_folds(yi, self.n_inner, np.random.RandomState(seeds[1]), groups)
            oof = self._out_of_fold(
                strings, hists, yi, ids, groups, folds, a_cand, b_cand, int(seeds[2]), log
            )
            self.oof_accuracy_ = {k: float((v[0] == yi).mean()) for k, v in oof.items()}
        if self.select_levels:
            fa = self._best("A-SL", a_levels, self.fusion_string_levels)
            fb = self._best("B-PL", b_levels, self.fusion_hist_levels)
            log.add("level selection", ids)
        else:
            fa, fb = tuple(self.fusion_string_levels), tuple(self.fusion_hist_levels)
        self.fusion_levels_ = (fa, fb)
        self.fusion_settings_ = (*(f"A-SL{L:02d}" for L in fa), *(f"B-PL{L:02d}" for L in fb))

        self.a_strings_, self.a_labels_ = strings, yi
        log.add("A class sets", ids)
        self.b_svms_ = {}
        for L, seed in zip(b_levels, seeds[3:], strict=True):
            svm = self._b_svm(ovr=self.fit_fusion and L in fb, seed=int(seed))
            self.b_svms_[L] = svm.fit(hists[L], yi, ids, groups)
            log.extend_from(f"B-PL{L:02d} ", svm.fit_log_)
        if self.fit_fusion:
            P = np.stack([oof[s][1] for s in self.fusion_settings_], axis=2)
            template = SVMFusion() if self.fusion is None else self.fusion
            self.fusion_ = clone(template).fit(P, yi, ids)
            log.extend_from("D ", self.fusion_.fit_log_)
        self.fit_log_ = log
        return self

    def _levels(self):
        for name in ("string_levels", "hist_levels", "fusion_string_levels", "fusion_hist_levels"):
            v = getattr(self, name)
            if (
                isinstance(v, str)
                or not hasattr(v, "__len__")
                or not len(v)
                or not all(isinstance(L, int | np.integer) and L >= 0 for L in v)
            ):
                raise ValueError(f"'{name}' must be a non-empty sequence of ints >= 0 (got {v!r})")
        a = tuple(sorted(set(self.string_levels) | set(self.fusion_string_levels)))
        b = tuple(sorted(set(self.hist_levels) | set(self.fusion_hist_levels)))
        if max(a) > self.depth:
            raise ValueError(
                f"'string_levels' and 'fusion_string_levels' must be <= depth "
                f"= {self.depth} (got {max(a)})"
            )
        if max(b) < 1:
            raise ValueError(f"'hist_levels' must include a level >= 1 (got {b})")
        return a, b

    def _strings(self, codes, level):
        return motion_strings(codes[FULL_BODY], level, depth=self.encoder_.depths_[FULL_BODY])

    def _hists(self, codes, level):
        return histograms(codes, BODY_PARTS, level, depth=self.encoder_.depths_)

    def _b_svm(self, *, ovr: bool, seed: int) -> PoseHistogramSVM:
        return PoseHistogramSVM(
            C_grid=self.C_grid,
            gamma_grid=self.gamma_grid,
            n_splits=self.n_splits,
            ovr=ovr,
            random_state=seed,
        )

    def _out_of_fold(self, strings, hists, yi, ids, groups, folds, a_cand, b_cand, seed, log):
        """Out-of-fold (prediction, Eq. 14 score) of each candidate setting, per training
        clip: A-SL -> normalised SIM, B-PL -> one-versus-rest decision, both (n, K)."""
        n, K = len(yi), len(self.classes_)
        oof = {}
        for L in a_cand:
            srp = similarity_matrix(strings[L]).srp  # training clips against each other
            pred, score = np.empty(n, np.int64), np.empty((n, K))
            for f, (tr, ho) in enumerate(folds):
                sim = class_means(srp[np.ix_(ho, tr)], yi[tr], np.arange(K))
                pred[ho], score[ho] = sim.argmax(axis=1), normalise_rows(sim)
                log.add(f"inner {f}: A-SL{L:02d} class sets", ids[tr])
            oof[f"A-SL{L:02d}"] = (pred, score)
        for L in b_cand:
            pred, score = np.empty(n, np.int64), np.full((n, K), _ABSENT_OVR)
            for f, (tr, ho) in enumerate(folds):
                svm = self._b_svm(ovr=True, seed=seed + f)
                svm.fit(hists[L][tr], yi[tr], ids[tr], None if groups is None else groups[tr])
                pred[ho] = svm.predict(hists[L][ho])
                score[np.ix_(ho, svm.classes_)] = svm.ovr_decision(hists[L][ho])
                log.extend_from(f"inner {f}: B-PL{L:02d} ", svm.fit_log_)
            oof[f"B-PL{L:02d}"] = (pred, score)
        return oof

    def _best(self, prefix, candidates, paper):
        """The ``len(paper)`` candidate levels with the best out-of-fold accuracy; ties to
        the paper's levels, then to the lower level."""
        ranked = sorted(
            candidates, key=lambda L: (-self.oof_accuracy_[f"{prefix}{L:02d}"], L not in paper, L)
        )
        return tuple(sorted(ranked[: len(paper)]))

    # --- predict ----------------------------------------------------------------------

    def predict_scores(self, X) -> SuiteOutput:
        """Predictions and soft scores of every setting, A, B, C and D, for clips ``X``."""
        check_is_fitted(self, "fit_log_")
        X = as_clipset(X)
        codes = self.encoder_.transform(X)
        K = len(self.classes_)
        preds, scores, fused = {}, {}, {}
        for L, train in self.a_strings_.items():
            batch = similarity_matrix(self._strings(codes, L), train)
            for name, values in (("ML", batch.mlm), ("SL", batch.srp)):
                means = class_means(values, self.a_labels_, np.arange(K))
                preds[f"A-{name}{L:02d}"] = means.argmax(axis=1)
                scores[f"A-{name}{L:02d}"] = vote_scores(means)
                if name == "SL":
                    fused[f"A-SL{L:02d}"] = normalise_rows(means)
        for L, svm in self.b_svms_.items():
            H = self._hists(codes, L)
            preds[f"B-PL{L:02d}"], scores[f"B-PL{L:02d}"] = svm.predict_scores(H)
            if svm.ovr:
                fused[f"B-PL{L:02d}"] = svm.ovr_decision(H)
        members = np.column_stack([preds[s] for s in self.fusion_settings_])
        n_a = len(self.fusion_levels_[0])
        soft = [scores[s] for s in self.fusion_settings_]
        preds["C"], tie, scores["C"] = score_fusion(members, soft[:n_a], soft[n_a:], self.w)
        if self.fit_fusion:
            P = np.stack([fused[s] for s in self.fusion_settings_], axis=2)
            preds["D"], _, scores["D"] = svm_fusion(members, P, self.fusion_)
        labels = {k: self.classes_[v] for k, v in preds.items()}
        return SuiteOutput(self.classes_, labels, scores, tie, self.fusion_settings_)

    def predict(self, X) -> np.ndarray:
        """Method D's labels (Method C's when ``fit_fusion=False``)."""
        out = self.predict_scores(X)
        return out.predictions["D" if self.fit_fusion else "C"]
