"""models/svm: distances to a fitted training matrix, with what depends on it alone kept."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from mocapdb.models import svm


def histograms(rng, n, d=24):
    H = rng.random((n, d)) * (rng.random((n, d)) < 0.4)  # sparse, as codeword counts are
    return H / np.maximum(H.sum(axis=1, keepdims=True), 1e-12)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_distances_to_a_fitted_matrix_are_the_same_values(seed, dtype):
    rng = np.random.default_rng(seed)
    B = histograms(rng, 40)
    for n in (1, 7, 300):  # the kept roots serve every call after the first
        A = histograms(rng, n).astype(dtype)
        want = svm.distances(A, B, "hellinger")
        np.testing.assert_array_equal(svm.distances(A, B, "hellinger", fitted=True), want)
        np.testing.assert_array_equal(
            svm.gram(A, B, "hellinger", 0.3, fitted=True), svm.gram(A, B, "hellinger", 0.3)
        )
    for kernel in ("rbf", "chi2"):  # nothing is kept for these: the same call
        np.testing.assert_array_equal(
            svm.distances(A, B, kernel, fitted=True), svm.distances(A, B, kernel)
        )


def test_kept_computes_once_per_array_and_key_while_the_array_lives():
    calls = []

    def compute(tag):
        calls.append(tag)
        return tag

    B, other = np.ones((3, 2)), np.ones((3, 2))
    assert svm.kept(B, "k", lambda: compute("B")) == "B"
    assert svm.kept(B, "k", lambda: compute("again")) == "B"
    assert svm.kept(B, "other key", lambda: compute("B2")) == "B2"
    assert svm.kept(other, "k", lambda: compute("other")) == "other"  # equal, not the same
    assert calls == ["B", "B2", "other"]
    i = id(B)
    del B
    gc.collect()
    assert i not in svm._KEPT  # nothing outlives its array


@pytest.mark.parametrize("n_classes", [2, 3, 11])
def test_held_out_fits_decide_as_svc_does_bit_for_bit(n_classes):
    # fit_held_out calls libsvm without SVC's checks; its votes, margins and predictions
    # must be SVC's, so that the inner search chooses what it chose with SVC.
    from sklearn.svm import SVC

    rng = np.random.default_rng(n_classes)
    H = rng.random((90, 40))
    y = np.arange(90) % n_classes * 7 + 3  # labels that are not 0..k-1
    K = np.exp(-svm.distances(H, H, "hellinger"))
    tr, ho = np.arange(90) % 4 != 0, np.arange(90) % 4 == 0
    for C in (1.0, 100.0):
        fast = svm.fit_held_out(K[np.ix_(tr, tr)], y[tr], C)
        ref = SVC(kernel="precomputed", C=C, decision_function_shape="ovo").fit(
            K[np.ix_(tr, tr)], y[tr]
        )
        assert not isinstance(fast, SVC)  # the lean path ran
        assert np.array_equal(fast.classes_, ref.classes_)
        Kho = K[np.ix_(ho, tr)]
        assert np.array_equal(fast.decision_function(Kho), ref.decision_function(Kho))
        for a, b in zip(svm.class_margins(fast, Kho), svm.class_margins(ref, Kho), strict=True):
            assert np.array_equal(a, b)


def test_held_out_fit_of_one_class_is_svcs_error():
    K = np.ones((4, 4))
    with pytest.raises(ValueError, match="number of classes"):
        svm.fit_held_out(K, np.zeros(4, dtype=int), 1.0)


def test_held_out_fits_print_nothing(capfd):
    # libsvm's C code prints every solve unless told not to (SVC tells it at each fit, so
    # whether it is on depends on what ran before: turn it on).
    from sklearn.svm import _libsvm

    _libsvm.set_verbosity_wrap(1)
    K = np.exp(-svm.distances(np.eye(6) + 0.1, np.eye(6) + 0.1, "hellinger"))
    svm.fit_held_out(K, np.arange(6) % 2, 1.0)
    assert capfd.readouterr().out == ""


class _Decisions:
    """A fitted SVC's two attributes the tallies read, over given decision values."""

    def __init__(self, n_classes, dec):
        self.classes_ = np.arange(n_classes)
        self._dec = dec

    def decision_function(self, K):
        return self._dec


def _pairwise_reference(dec, k):
    """The tallies as plain loops over the pairs, with numpy columns."""
    M = np.full((len(dec), k, k), np.inf)
    votes, conf = np.zeros((len(dec), k)), np.zeros((len(dec), k))
    p = 0
    for i in range(k):
        for j in range(i + 1, k):
            d = dec[:, p]
            M[:, i, j], M[:, j, i] = d, -d
            votes[:, i] += d > 0
            votes[:, j] += d <= 0
            conf[:, i] += d
            conf[:, j] -= d
            p += 1
    return votes, conf, M.min(axis=2)


@pytest.mark.parametrize("k", [3, 5, 11])
def test_vote_tallies_equal_the_pairwise_loops_bit_for_bit(k):
    rng = np.random.default_rng(k)
    dec = rng.normal(size=(40, k * (k - 1) // 2)) * 10.0 ** rng.integers(-8, 3, (40, 1))
    dec[::7] = 0.0  # exact zeros: a vote for the second class
    votes, conf, weakest = _pairwise_reference(dec, k)
    svc = _Decisions(k, dec)
    got_votes, got_conf = svm.ovo_votes(svc, None)
    np.testing.assert_array_equal(got_votes, votes)
    assert got_conf.tobytes() == conf.tobytes()
    pred, got_weakest, got_votes = svm.class_margins(svc, None)
    np.testing.assert_array_equal(got_votes, votes)
    np.testing.assert_array_equal(got_weakest, weakest)  # equal values (0.0 and -0.0 alike)
    np.testing.assert_array_equal(pred, np.argmax(svm.break_ties(votes, conf), axis=1))


def test_two_class_tallies_follow_scikit_learns_sign():
    # decision_function > 0 means classes_[1] for two classes (the binary shape); 0 goes
    # to classes_[1] too (libsvm's "> 0" for the first class, after the flip).
    dec = np.array([2.0, -1.0, 0.0])
    votes, conf = svm.ovo_votes(_Decisions(2, dec), None)
    np.testing.assert_array_equal(votes, [[0, 1], [1, 0], [0, 1]])
    np.testing.assert_array_equal(conf, [[-2, 2], [1, -1], [0, 0]])
    pred, weakest, _ = svm.class_margins(_Decisions(2, dec), None)
    np.testing.assert_array_equal(pred, [1, 0, 1])
    np.testing.assert_array_equal(weakest, [[-2, 2], [1, -1], [0, 0]])


def _separable(n=60, k=3, seed=0):
    rng = np.random.default_rng(seed)
    y = np.arange(n) % k
    H = rng.random((n, 12))
    H[:, :k] += 3 * np.eye(k)[y]  # each class far from the others
    held = [np.arange(n) % 4 == f for f in range(4)]
    folds = [(np.flatnonzero(~h), np.flatnonzero(h)) for h in held]
    return np.exp(-svm.distances(H, H, "hellinger")), y, folds


def test_search_takes_a_solution_below_its_bound_for_every_larger_C(monkeypatch):
    K, y, folds = _separable()
    real = svm.fit_held_out
    # Every fold's solution at C = 10 has its multipliers below 10 (checked here) ...
    assert all(svm._below_bound(real(K[np.ix_(tr, tr)], y[tr], 10.0), 10.0) for tr, _ in folds)
    solved = []
    monkeypatch.setattr(svm, "fit_held_out", lambda K, y, C: solved.append(C) or real(K, y, C))
    key, C, table = svm.select_svm([("k", K)], y, (1000.0, 10.0, 100.0), folds)
    # ... so 100 and 1000 cost no solve and tie with it, and the smaller C is chosen.
    assert solved == [10.0] * len(folds)
    assert table["k", 10.0] == table["k", 100.0] == table["k", 1000.0]
    assert (key, C) == ("k", 10.0)
    # Solving again at every C answers the same, with margins within libsvm's tolerance.
    monkeypatch.setattr(svm, "_below_bound", lambda svc, C: False)
    _, _, again = svm.select_svm([("k", K)], y, (10.0, 100.0, 1000.0), folds)
    assert len(solved) == 4 * len(folds)
    for C in (100.0, 1000.0):
        assert again["k", C][0] == table["k", C][0] == 1.0
        assert np.isclose(again["k", C][1], table["k", C][1], rtol=1e-2)


def test_search_solves_again_where_a_multiplier_is_at_its_bound(monkeypatch):
    K, y, folds = _separable()
    real = svm.fit_held_out
    tr = folds[0][0]
    assert not svm._below_bound(real(K[np.ix_(tr, tr)], y[tr], 1e-3), 1e-3)  # all at 1e-3
    solved = []
    monkeypatch.setattr(svm, "fit_held_out", lambda K, y, C: solved.append(C) or real(K, y, C))
    _, _, table = svm.select_svm([("k", K)], y, (1e-3, 10.0), folds)
    assert solved == [1e-3] * len(folds) + [10.0] * len(folds)
    assert table["k", 1e-3] != table["k", 10.0]
