"""The second view of a whole clip: a portable model beside the per-bone one, for novelty.

The improved model's per-bone histograms take some unseen motions for known ones: grabs for
throws, squats for deposits (HDM05 open set, ``bench/openset.py``). A second
:class:`~mocapdb.models.improved.ImprovedClassifier` on the portable representation
(``novelty_view``: its own codebooks, on every ``novelty_view_subsample``-th frame, and its
own SVM), fitted on the same clips and simulated on the same inner folds, tells those apart;
the rule that decides whole clips sums both views' z-scored terms
(:class:`mocapdb.models.open_set.ViewSumRule`), with a motion-string term
(:mod:`mocapdb.models.string_term`) when the training-only simulation ranks unknowns better
with it.

The second view never names a clip by itself: labels, confidence and trims stay the
per-bone model's. It has one say in naming: a trimmed range names a clip only if the view
sees the same class in it (:meth:`TwoViews._view_agrees`). Segments have no portable
features and are judged by the per-bone rule alone.

:class:`TwoViews` is a mixin of ``ImprovedClassifier`` (its attributes ``view_``,
``open_rule_``, ``string_level_`` and ``strings_`` are the model's, so stored models keep
their layout).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mocapdb.models.dominant import slice_clips
from mocapdb.models.open_set import UNKNOWN, NoveltyRule, ViewSumRule, nearest_from_affinity
from mocapdb.models.string_term import pack, string_affinity, string_sets, unpack

__all__ = ["TwoViews"]


class TwoViews:
    """Fitting and applying the second view (mixed into ``ImprovedClassifier``)."""

    def view_representations(self) -> list[str]:
        """The keys of ``X.features`` the second view reads (none without one)."""
        if self.novelty_view is None:
            return []
        return [f"{self.novelty_view}+center", f"{self.novelty_view}+vel4"]

    def _pick_string_level(self, sim, two, levels, sets) -> None:
        """The motion-string level (or none) whose two-view rule ranks the simulated
        unknowns best (training clips only; ties keep the rule with fewer terms); ``two``:
        the simulation's two-view terms."""
        best = self.open_rule_
        for k, L in enumerate(levels):
            terms = np.column_stack([two, sim.nearest[:, k]])
            rule = ViewSumRule(self.reject_rate, (*best.weights[:6], 1.0)).fit(terms, sim.unknown)
            if rule.sim_["auroc"] > best.sim_["auroc"]:
                best, self.string_level_ = rule, L
        self.open_rule_ = best
        if self.string_level_ is not None:
            self.strings_ = [pack(s) for s in sets[self.string_level_]]

    def _fit_view(self, X, y, groups, folds, sim, seed, log):
        """The second view on the same clips and inner folds, and the rule that sums both
        views' terms; returns the simulation's terms (None: one view)."""
        pose, velocity = self.view_representations()
        view = type(self)(
            pose_representation=pose,
            velocity_representation=velocity,
            depth=self.depth,
            level_sets=self.level_sets,
            n_codebooks=self.n_codebooks,
            subsample=self.novelty_view_subsample,
            frame_step=1,  # X is read already: every frame_step-th frame of the clips
            n_iter=self.n_iter,
            kernels=self.kernels,
            C_grid=self.C_grid,
            gamma_grid=self.gamma_grid,
            n_splits=self.n_splits,
            calibration=self.calibration,
            reject_rate=self.reject_rate,
            trim=(0.0,),
            novelty_view=None,
            random_state=seed,
        )
        other = view._fit(view._check_params(), X, y, groups, folds)
        if view.novelty_ is None or not (
            np.array_equal(other.held, sim.held) and np.array_equal(other.unknown, sim.unknown)
        ):
            return None  # cannot happen on the same folds and labels; one view then
        terms = np.hstack(
            [
                NoveltyRule.signed_terms(sim.distance, sim.margin, sim.density),
                NoveltyRule.signed_terms(other.distance, other.margin, other.density),
            ]
        )
        weights = (*self.novelty_weights, 1.0, 1.0, 1.0)
        self.view_ = view
        self.open_rule_ = ViewSumRule(self.reject_rate, weights).fit(terms, sim.unknown)
        log.extend_from("novelty view ", view.fit_log_)
        return terms

    def _view_terms(self, X) -> np.ndarray:
        """The terms of the clips of ``X`` as this model sees them (the second view's own
        class, distance, margin and density), shape (n, 3)."""
        H = self._histograms(X)
        K = self._gram_to_fit(H)
        pred, M, _ = self._class_margins(H, K)
        margin = M[np.arange(len(pred)), pred]
        return NoveltyRule.signed_terms(*self._novelty_terms(H, pred, margin, K))

    def _view_agrees(self, X, spans, labels) -> np.ndarray:
        """Whether the second view, judging each range ``(i, a, b)`` of ``spans`` as a clip,
        names it ``labels`` (all True without a view or its features): a trim names a clip
        only if both views see its class in it. The middle of a deposit looks like a squat
        to the per-bone view, not to the portable one; a squat framed by two jogs is a squat
        to both (HDM05, README)."""
        view = self._view_for(X)
        if view is None or not len(spans):
            return np.ones(len(spans), dtype=bool)
        return view.predict(slice_clips(X, spans)) == np.asarray(labels)

    def _view_for(self, X):
        """The second view, if there is one and ``X`` holds its features (else None)."""
        view = getattr(self, "view_", None)
        if view is None:
            return None
        reps = (view.pose_representation, view.velocity_representation)
        return view if all(r in X.features for r in reps if r is not None) else None

    def _both_views(self, X, whole, first, first_terms):
        """``whole`` with the novelty and decision of both views' rule, where there is a
        second view and ``X`` holds its features (``first``: the codes of the first
        codebook set, for the motion-string term; ``first_terms``: the per-bone view's
        novelty terms of ``whole``)."""
        view = self._view_for(X)
        if view is None or first_terms is None:  # no view, or no rule to join it
            return whole
        pred = np.searchsorted(self.classes_, whole.best_labels)
        terms = [NoveltyRule.signed_terms(*first_terms), view._view_terms(X)]
        if getattr(self, "string_level_", None) is not None:
            queries = string_sets(first, self._first_depths(), self.string_level_)
            S = string_affinity(queries, [unpack(*s) for s in self.strings_])
            terms.append(nearest_from_affinity(S, self.y_fit_, pred)[:, None])
        novelty = self.open_rule_.score(np.hstack(terms))
        labels = np.where(novelty > self.threshold_, UNKNOWN, whole.best_labels).astype(object)
        return dataclasses.replace(whole, labels=labels, novelty=novelty)
