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
