"""Codeword counts of many ranges from one projection (kernels/range_codes) against encoding
every range on its own with the TSVQ encoder."""

from __future__ import annotations

import numpy as np
import pytest

from mocapdb.kernels import range_codes as rc
from mocapdb.kernels.tsvq import encode_greedy, fit_tsvq


def clip(seed, n=600, d=12):
    """A random walk: neighbouring frames alike, the mean drifting, as in a real clip."""
    rng = np.random.default_rng(seed)
    return (np.cumsum(rng.normal(size=(n, d)), axis=0) * 0.1).astype(np.float32), rng


def ranges(rng, n, k=40, max_pieces=6):
    cuts = np.unique(np.r_[0, rng.choice(np.arange(1, n), k, replace=False), n])
    i, j = np.triu_indices(len(cuts), 1)
    keep = j - i <= max_pieces
    a, b = cuts[i[keep]], cuts[j[keep]]
    # Single frames and the whole clip too.
    return np.r_[a, 0, n - 1, 5], np.r_[b, n, n, 6]


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("level", [1, 4, 6])
def test_greedy_codes_equal_the_encoder(seed, level):
    X, _ = clip(seed)
    tree = fit_tsvq(X[::2], 6, random_state=seed)
    origin, W, t = rc.tree_planes(tree.centroids, level)
    assert W.shape == (X.shape[1], 2**level - 1) and t.shape == (2**level - 1,)
    codes = rc.greedy_codes(rc.project(X, origin, W), t, level)
    np.testing.assert_array_equal(codes, encode_greedy(tree, X, level))


@pytest.mark.parametrize("seed", range(3))
def test_range_counts_equal_counting_each_range(seed):
    rng = np.random.default_rng(seed)
    codes = rng.integers(0, 16, size=300)
    a, b = ranges(rng, 300)
    got = rc.range_counts(codes, a, b, 16)
    want = np.array([np.bincount(codes[s:e], minlength=16) for s, e in zip(a, b, strict=True)])
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("chunk", [1 << 20, 997])
def test_centred_range_counts_equal_encoding_each_centred_range(seed, chunk):
    X, rng = clip(seed)
    level = 5
    tree = fit_tsvq(X[::3], 6, random_state=seed)
    origin, W, t = rc.tree_planes(tree.centroids, level)
    Z = rc.project(X, origin, W, np.float64)
    a, b = ranges(rng, len(X))
    A, means = Z - rc.centred_thresholds(origin, W, t), rc.range_means(Z, a, b)
    (got,) = rc.centred_range_counts([A], [means], level, a, b, chunk=chunk)
    want = np.array(
        [
            np.bincount(encode_greedy(tree, X[s:e] - X[s:e].mean(axis=0), level), minlength=32)
            for s, e in zip(a, b, strict=True)
        ]
    )
    # Equal but for decisions within rounding of a plane (float64 here, float32 in the
    # encoder, which centres before its product): one code in ~100,000 here.
    np.testing.assert_array_equal(got.sum(axis=1), b - a)
    assert np.abs(got - want).sum() / 2 <= 1e-4 * (b - a).sum()
    # Several trees at once give each tree's counts.
    for counts in rc.centred_range_counts([A, A], [means, means], level, a, b, chunk=chunk):
        np.testing.assert_array_equal(counts, got)


def test_centring_changes_the_codes():
    """The test above is not vacuous: a range's own mean moves its frames to other codes."""
    X, rng = clip(0)
    tree = fit_tsvq(X[::3], 6, random_state=0)
    origin, W, t = rc.tree_planes(tree.centroids, 5)
    a, b = ranges(rng, len(X))
    plain = rc.range_counts(rc.greedy_codes(rc.project(X, origin, W), t, 5), a, b, 32)
    Z = rc.project(X, origin, W, np.float64)
    A, means = Z - rc.centred_thresholds(origin, W, t), rc.range_means(Z, a, b)
    (centred,) = rc.centred_range_counts([A], [means], 5, a, b)
    assert (centred != plain).any(axis=1).mean() > 0.5


@pytest.mark.parametrize(
    ("a", "b", "match"),
    [([3], [3], "at least 1 frame"), ([-1], [4], "lie in"), ([0], [11], "lie in")],
)
def test_bad_ranges_are_refused(a, b, match):
    with pytest.raises(ValueError, match=match):
        rc.centred_range_counts([np.zeros((10, 3))], [np.zeros((len(a), 3))], 2, a, b)


def test_tree_planes_refuses_a_level_beyond_the_tree():
    X, _ = clip(0, n=100)
    tree = fit_tsvq(X, 3, random_state=0)
    with pytest.raises(ValueError, match="'level' must be in"):
        rc.tree_planes(tree.centroids, 4)
