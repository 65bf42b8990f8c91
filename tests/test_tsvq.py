"""Tests of the TSVQ kernel (mocapdb.kernels.tsvq) and its scikit-learn wrapper."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from sklearn.utils.estimator_checks import parametrize_with_checks

from mocapdb.kernels.tsvq import (
    TSVQTree,
    encode_full,
    encode_greedy,
    fit_tsvq,
    quantization_error,
)
from mocapdb.models.tsvq_estimator import TSVQ


def blobs(n=600, d=6, k=12, seed=0):
    """Clustered float32 data: k Gaussian blobs of unequal spread."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=10, size=(k, d))
    labels = rng.integers(0, k, n)
    return (
        centres[labels] + rng.normal(size=(n, d)) * rng.uniform(0.2, 2, k)[labels, None]
    ).astype(np.float32)


def brute_nearest_dist(X, C):
    """Squared distance from each row of X to its nearest row of C, in float64."""
    diff = X.astype(np.float64)[:, None, :] - C.astype(np.float64)[None, :, :]
    return (diff**2).sum(axis=-1).min(axis=1)


def assert_complete(tree, n_train):
    for level in range(tree.depth + 1):
        c, k = tree.centroids[level], tree.counts[level]
        assert c.shape == (2**level, tree.dim) and c.dtype == np.float32
        assert k.shape == (2**level,)
        assert np.isfinite(c).all()
        assert k.sum() == n_train
        if level:
            # A node's count is the sum of its children's.
            assert np.array_equal(tree.counts[level - 1], k[0::2] + k[1::2])


# Small corpora with many duplicates and exact ties, and some spread-out ones.
vectors = st.integers(1, 4).flatmap(
    lambda d: hnp.arrays(
        np.float32,
        st.tuples(st.integers(1, 40), st.just(d)),
        elements=st.one_of(
            st.sampled_from([0.0, 1.0, -1.0, 0.5]),
            st.floats(-1e3, 1e3, width=32, allow_nan=False),
        ),
    )
)


@settings(max_examples=40, deadline=None)
@given(X=vectors, depth=st.integers(1, 5), seed=st.integers(0, 2**16))
def test_codes_in_range_prefix_counts_and_nearest(X, depth, seed):
    tree = fit_tsvq(X, depth, n_iter=5, random_state=seed)
    assert_complete(tree, len(X))
    deepest = encode_greedy(tree, X)
    for level in range(depth + 1):
        greedy = encode_greedy(tree, X, level)
        full = encode_full(tree, X, level)
        for codes in (greedy, full):
            assert codes.dtype == np.int64
            assert ((codes >= 0) & (codes < 2**level)).all()
        assert np.array_equal(greedy, deepest >> (depth - level))
        # counts are the greedy codes of the training vectors.
        assert np.array_equal(np.bincount(greedy, minlength=2**level), tree.counts[level])
        # Full search finds a nearest codeword (ties: any of them).
        C = tree.centroids[level]
        got = ((X.astype(np.float64) - C[full]) ** 2).sum(axis=1)
        np.testing.assert_allclose(got, brute_nearest_dist(X, C), rtol=1e-12, atol=1e-12)


def test_deterministic_for_a_seed():
    X = blobs()
    a = fit_tsvq(X, 5, random_state=7)
    b = fit_tsvq(X, 5, random_state=7)
    c = fit_tsvq(X, 5, random_state=np.random.default_rng(7))
    for level in range(6):
        assert np.array_equal(a.centroids[level], b.centroids[level])
        assert np.array_equal(a.centroids[level], c.centroids[level])
        assert np.array_equal(a.counts[level], b.counts[level])


def test_all_constant_vectors_give_copies():
    X = np.full((10, 3), 2.5, dtype=np.float32)
    tree = fit_tsvq(X, 4, random_state=0)
    assert_complete(tree, 10)
    for level in range(5):
        assert (tree.centroids[level] == 2.5).all()
        # Copies send everything to the first child: node 0 at every level.
        assert tree.counts[level][0] == 10
    assert (encode_greedy(tree, X) == 0).all()
    assert (encode_full(tree, X, 4) == 0).all()


def test_fewer_vectors_than_leaves():
    X = np.array([[0, 0], [1, 0], [0, 1]], dtype=np.float32)
    tree = fit_tsvq(X, 6, random_state=0)
    assert_complete(tree, 3)
    leaves = encode_greedy(tree, X)
    assert len(set(leaves)) == 3
    # Each training vector ends on a leaf equal to itself.
    assert np.array_equal(tree.centroids[6][leaves], X)
    assert quantization_error(tree, X, leaves, 6) == 0.0


def test_single_vector():
    tree = fit_tsvq(np.array([[3.0, -1.0]]), 3, random_state=0)
    assert_complete(tree, 1)
    assert (tree.centroids[3] == np.float32([3, -1])).all()


def test_constant_zero_column_stays_zero():
    X = blobs(n=300, d=4)
    X[:, 2] = 0
    tree = fit_tsvq(X, 6, random_state=0)
    assert_complete(tree, 300)
    for level in range(7):
        assert (tree.centroids[level][:, 2] == 0).all()


def test_ties_in_the_first_split_are_reseeded():
    # Two points symmetric about the mean in both dimensions: a +-delta split whose direction
    # is orthogonal to their difference puts both on one side; re-seeding must still split them.
    X = np.array([[1, 0], [0, 1]], dtype=np.float32)
    for seed in range(8):
        tree = fit_tsvq(X, 1, random_state=seed)
        assert sorted(tree.counts[1]) == [1, 1]


def test_full_search_is_exact_nearest():
    X = blobs(n=400, d=5)
    tree = fit_tsvq(X, 6, random_state=0)
    queries = blobs(n=300, d=5, seed=1) * 1.5
    for level in (1, 3, 6):
        C = tree.centroids[level]
        codes = encode_full(tree, queries, level)
        best = brute_nearest_dist(queries, C)
        got = ((queries.astype(np.float64) - C[codes]) ** 2).sum(axis=1)
        np.testing.assert_allclose(got, best, rtol=1e-12, atol=0)


def test_full_search_exact_with_large_offset():
    # Large, nearly equal coordinates make the ||c||^2 - 2 x.c expansion lose digits in float32.
    rng = np.random.default_rng(3)
    X = (1000 + rng.normal(scale=0.05, size=(500, 8))).astype(np.float32)
    tree = fit_tsvq(X, 6, random_state=0)
    codes = encode_full(tree, X, 6)
    got = ((X.astype(np.float64) - tree.centroids[6][codes]) ** 2).sum(axis=1)
    np.testing.assert_array_equal(got, brute_nearest_dist(X, tree.centroids[6]))


def test_rows_round_trip_encodes_identically():
    X = blobs(n=500, d=7)
    tree = fit_tsvq(X, 7, random_state=1)
    rows = tree.to_rows()
    assert rows["centroid"].shape == (2**8 - 1, 7) and rows["centroid"].dtype == np.float32
    # As from a database: shuffled, centroids as float lists (FLOAT[] read back as DOUBLE).
    perm = np.random.default_rng(0).permutation(len(rows["level"]))
    back = TSVQTree.from_rows(
        level=rows["level"][perm].tolist(),
        node=rows["node"][perm].tolist(),
        centroid=[list(map(float, c)) for c in rows["centroid"][perm]],
        n_vectors=rows["n_vectors"][perm].tolist(),
    )
    assert back.depth == 7 and back.dim == 7
    for level in range(8):
        assert np.array_equal(back.counts[level], tree.counts[level])
        assert np.array_equal(encode_greedy(back, X, level), encode_greedy(tree, X, level))
        assert np.array_equal(encode_full(back, X, level), encode_full(tree, X, level))


def test_tree_is_immutable():
    tree = fit_tsvq(blobs(n=50), 2, random_state=0)
    with pytest.raises(ValueError):
        tree.centroids[1][0, 0] = 1.0
    with pytest.raises(AttributeError):
        tree.depth = 3


def test_error_decreases_with_level():
    X = np.random.default_rng(5).normal(size=(2000, 6)).astype(np.float32)
    tree = fit_tsvq(X, 8, random_state=0)
    greedy = [quantization_error(tree, X, encode_greedy(tree, X, lvl), lvl) for lvl in range(9)]
    full = [quantization_error(tree, X, encode_full(tree, X, lvl), lvl) for lvl in range(9)]
    # On the training vectors each Lloyd split can only lower the error.
    assert all(b <= a * (1 + 1e-6) for a, b in zip(greedy, greedy[1:], strict=False))
    # Full search is optimal for a given codebook.
    assert all(f <= g * (1 + 1e-9) for f, g in zip(full, greedy, strict=True))
    assert greedy[-1] < 0.5 * greedy[0]


def test_subsample_fits_every_kth_row():
    X = blobs(n=1001)
    a = fit_tsvq(X, 5, subsample=4, random_state=2)
    b = fit_tsvq(X[::4], 5, random_state=2)
    assert a.counts[0][0] == 251
    for level in range(6):
        assert np.array_equal(a.centroids[level], b.centroids[level])


def test_batch_and_single_row_encoding_agree():
    X = blobs(n=200)
    tree = fit_tsvq(X, 6, random_state=0)
    batch = encode_greedy(tree, X)
    single = np.concatenate([encode_greedy(tree, X[i : i + 1]) for i in range(len(X))])
    assert np.array_equal(batch, single)
    assert np.array_equal(encode_greedy(tree, X[:0]), np.empty(0, dtype=np.int64))


@pytest.mark.parametrize("n", [1, 2, 3, 2047, 2048, 2049, 4097])
def test_greedy_descent_keeps_the_fits_decisions(n):
    # encode_greedy descends four rows at a time (a tail of 1-3 rows at the end); its codes
    # must stay those of the fit's own side decisions (_greater_side over the whole array),
    # at every level, with duplicated rows and a node that cannot split.
    from mocapdb.kernels.tsvq import _greater_side

    X = np.concatenate([blobs(n=n, seed=n)[: n - n // 4], np.repeat(blobs(n=4)[:1], n // 4, 0)])
    tree = fit_tsvq(X, 7, random_state=0)
    assert (tree.counts[7] == 0).any()  # some node went unsplit: ties to 2i were taken
    xc = X - tree.centroids[0][0]
    code = np.zeros(n, dtype=np.int64)
    for level, (w, t) in enumerate(tree._planes, start=1):
        code = 2 * code + _greater_side(xc, code, w, t)
        assert np.array_equal(encode_greedy(tree, X, level), code), level
    assert np.array_equal(np.bincount(code, minlength=2**7), tree.counts[7])


@pytest.mark.parametrize("K", [1, 2, 5, 16])
def test_sides_break_ties_to_the_first_child_and_leave_empty_nodes_alone(K):
    # The fit's side of each row is its own node's plane test, rows in any order (they are
    # no longer sorted by node). Integer vectors make every dot exact, whatever order the
    # compiled sum takes, so a row on its plane is a true tie: it goes to 2i, as does every
    # row of a node with two equal children (w = 0, t = 0).
    from mocapdb.kernels.tsvq import _greater_side

    rng = np.random.default_rng(K)
    n, d = 3000, 37
    xc = rng.integers(-8, 9, size=(n, d)).astype(np.float32)
    node = rng.integers(0, K, n)
    if K > 2:
        node[node == K - 1] = K - 2  # the last node empty
    w = rng.integers(-3, 4, size=(K, d)).astype(np.float32)
    t = rng.integers(-20, 21, size=K).astype(np.float32)
    w[0], t[0] = 0.0, 0.0
    dots = np.einsum("ij,ij->i", xc.astype(np.float64), w[node].astype(np.float64))
    if K > 1:  # node 1's plane through one of its rows
        t[1] = dots[np.flatnonzero(node == 1)[0]]
    sides = _greater_side(xc, node, w, t)
    assert np.array_equal(sides, (dots > t[node]).astype(np.int64))
    assert not sides[node == 0].any()
    if K > 1:
        assert sides[np.flatnonzero(node == 1)[0]] == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"depth": 0}, r"'depth' must be >= 1 \(got 0\)"),
        ({"depth": 32}, r"'depth' must be <= 31 \(got 32\)"),
        ({"depth": 2.0}, r"'depth' must be an int \(got 2.0\)"),
        ({"n_iter": 0}, r"'n_iter' must be >= 1 \(got 0\)"),
        ({"subsample": 0}, r"'subsample' must be >= 1 \(got 0\)"),
        ({"tol": -1.0}, r"'tol' must be a finite number >= 0 \(got -1.0\)"),
        ({"random_state": "seed"}, r"'random_state' must be None, an int or"),
        ({"X": np.zeros(5)}, r"'X' must be a 2-D array .* \(got 1-D\)"),
        ({"X": np.zeros((0, 3))}, r"'X' must have at least 1 row after subsample=1 \(got 0\)"),
        ({"X": [[0.0, np.nan]]}, r"'X' must be finite"),
        ({"X": [["a", "b"]]}, r"'X' must hold real numbers"),
    ],
)
def test_fit_rejects_bad_parameters(kwargs, match):
    args = {"X": np.zeros((4, 3)), "depth": 2} | kwargs
    X, depth = args.pop("X"), args.pop("depth")
    with pytest.raises(ValueError, match=match):
        fit_tsvq(X, depth, **args)


def test_encoders_reject_bad_input():
    tree = fit_tsvq(blobs(n=40, d=3), 3, random_state=0)
    X = blobs(n=5, d=3)
    for encode in (encode_greedy, encode_full):
        with pytest.raises(ValueError, match=r"'level' must be <= 3 \(got 4\)"):
            encode(tree, X, 4)
        with pytest.raises(ValueError, match=r"'level' must be >= 0 \(got -1\)"):
            encode(tree, X, -1)
        with pytest.raises(ValueError, match=r"'X' must have 3 columns.*\(got 2\)"):
            encode(tree, X[:, :2])
    with pytest.raises(ValueError, match=r"'codes' must be in \[0, 8\) at level 3 \(got 0..8\)"):
        quantization_error(tree, X, np.array([0, 1, 2, 3, 8]), 3)
    with pytest.raises(ValueError, match=r"'codes' must be 5 integers"):
        quantization_error(tree, X, np.zeros(4, dtype=int), 3)


def test_from_rows_rejects_incomplete_tree():
    rows = fit_tsvq(blobs(n=40, d=3), 3, random_state=0).to_rows()
    keep = np.ones(len(rows["level"]), dtype=bool)
    keep[5] = False
    with pytest.raises(ValueError, match=r"rows must form one complete tree"):
        TSVQTree.from_rows(**{k: v[keep] for k, v in rows.items()})
    dup = dict(rows, node=np.where(np.arange(15) == 4, 3, rows["node"]))
    with pytest.raises(ValueError, match=r"rows must form one complete tree"):
        TSVQTree.from_rows(**dup)


# --- scikit-learn wrapper ---------------------------------------------------------------


@parametrize_with_checks([TSVQ(depth=3), TSVQ(depth=3, encoding="full")])
def test_sklearn_compatible(estimator, check):
    check(estimator)


def test_estimator_matches_kernel():
    X = blobs(n=300)
    est = TSVQ(depth=6, level=4, random_state=3).fit(X)
    assert est.tree_.depth == 6 and est.n_features_in_ == X.shape[1]
    kernel_tree = fit_tsvq(X, 6, random_state=3)
    for a, b in zip(est.tree_.centroids, kernel_tree.centroids, strict=True):
        assert np.array_equal(a, b)
    codes = est.transform(X)
    assert codes.shape == (300, 1) and codes.dtype == np.int64
    assert np.array_equal(codes[:, 0], encode_greedy(est.tree_, X, 4))
    full = est.set_params(encoding="full").transform(X)
    assert np.array_equal(full[:, 0], encode_full(est.tree_, X, 4))
    assert est.score(X) == -quantization_error(est.tree_, X, full[:, 0], 4)
    assert list(est.get_feature_names_out()) == ["tsvq0"]


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"encoding": "exact"}, r"'encoding' must be one of \('greedy', 'full'\) \(got 'exact'\)"),
        ({"level": 5}, r"'level' must be in \[0, depth=3\] \(got 5\)"),
        ({"level": 1.5}, r"'level' must be None or an int \(got 1.5\)"),
        ({"depth": 0}, r"'depth' must be >= 1 \(got 0\)"),
    ],
)
def test_estimator_rejects_bad_parameters(params, match):
    with pytest.raises(ValueError, match=match):
        TSVQ(**({"depth": 3} | params)).fit(blobs(n=20))


def greedy_reference(tree, X, level):
    """The descent written with the fit's own side decisions, level by level."""
    from mocapdb.kernels.tsvq import _greater_side

    xc = np.asarray(X, np.float32) - tree.centroids[0][0]
    code = np.zeros(len(xc), dtype=np.int64)
    for w, t in tree._planes[:level]:
        code = 2 * code + _greater_side(xc, code, w, t)
    return code


def on_planes(tree, n, seed=0):
    """float32 vectors projected onto the decision planes of the top levels (each row onto
    the plane of the node it reaches), so their dots equal the thresholds to rounding."""
    rng = np.random.default_rng(seed)
    root = tree.centroids[0][0].astype(np.float64)
    Y = rng.normal(size=(n, tree.dim)) * 5 + 20
    for level in range(5):
        code = greedy_reference(tree, Y.astype(np.float32), level)
        mine = rng.random(n) < 0.5  # half the rows land on this level's plane
        w, t = tree._planes[level]
        w64, t64 = w[code].astype(np.float64), t[code].astype(np.float64)
        dist = (np.einsum("ij,ij->i", Y - root, w64) - t64) / np.einsum("ij,ij->i", w64, w64)
        Y[mine] -= dist[mine, None] * w64[mine]
    return Y.astype(np.float32)


@pytest.mark.parametrize("n", [1, 2047, 2048, 2049, 5000])
def test_greedy_gives_the_fits_decisions_on_the_planes(n):
    # Rows lying on the planes, where a dot summed in another order or layout (the root's
    # plane is broadcast, not gathered) would fall on the other side of its threshold.
    X0 = np.random.default_rng(1).normal(size=(3000, 59)) * 5 + 20
    tree = fit_tsvq(X0, 8, random_state=0)
    X = on_planes(tree, n, seed=n)
    want = greedy_reference(tree, X, 8)
    for level in (1, 3, 8):
        assert np.array_equal(encode_greedy(tree, X, level), want >> (8 - level))


@settings(max_examples=30, deadline=None)
@given(X=vectors, depth=st.integers(1, 7), seed=st.integers(0, 2**16))
def test_greedy_is_the_level_by_level_descent(X, depth, seed):
    tree = fit_tsvq(X, depth, random_state=seed)
    assert np.array_equal(encode_greedy(tree, X), greedy_reference(tree, X, depth))


@pytest.mark.parametrize("level", [0, 1, 5, 8])
@pytest.mark.parametrize(("row", "value"), [(0, np.nan), (4000, np.inf), (2047, -np.inf)])
def test_greedy_rejects_a_non_finite_row_in_any_block(level, row, value):
    tree = fit_tsvq(blobs(n=500, d=4), 8, random_state=0)
    X = np.tile(blobs(n=500, d=4), (10, 1))
    X[row, 2] = value
    with pytest.raises(ValueError, match=r"'X' must be finite"):
        encode_greedy(tree, X, level)


def test_greedy_accepts_finite_rows_whose_dots_overflow():
    # Finite rows whose dots overflow float32 are not mistaken for NaN or inf rows.
    tree = fit_tsvq(blobs(n=500, d=4), 6, random_state=0)
    X = blobs(n=3000, d=4)
    X[100:3000:7] *= np.float32(1e37)
    assert not np.isfinite(
        np.einsum("ij,j->i", X - tree.centroids[0][0], tree._planes[0][0][0])
    ).all()
    assert np.array_equal(encode_greedy(tree, X), greedy_reference(tree, X, 6))


def test_greedy_checks_only_the_columns_of_a_slice_it_reads():
    # A part's column slice of wider frames is read in place: a NaN in another column is not
    # its business, one in its own columns is.
    tree = fit_tsvq(blobs(n=500, d=4), 5, random_state=0)
    wide = np.concatenate([blobs(n=3000, d=4), np.zeros((3000, 2), np.float32)], axis=1)
    wide[2500, 5] = np.nan
    assert np.array_equal(encode_greedy(tree, wide[:, :4]), greedy_reference(tree, wide[:, :4], 5))
    wide[2600, 1] = np.inf
    with pytest.raises(ValueError, match=r"'X' must be finite"):
        encode_greedy(tree, wide[:, :4])
