"""The motion-string novelty term: strings per (encoder, part), their mean log(1 + SRP)
affinity, and the packed form a model stores them in."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before pydivsufsort loads (see kernels)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from mocapdb.kernels.similarity import similarity  # noqa: E402
from mocapdb.models.string_term import pack, string_affinity, string_sets, unpack  # noqa: E402

strings = st.lists(st.lists(st.integers(0, 7), max_size=12).map(np.array), max_size=6)


@given(strings)
def test_pack_then_unpack_gives_the_strings_back(ss):
    flat, offsets = pack(ss)
    assert flat.dtype == np.int64 and offsets.shape == (len(ss) + 1,)
    back = unpack(flat, offsets)
    assert len(back) == len(ss)
    for a, b in zip(back, ss, strict=True):
        np.testing.assert_array_equal(a, b)


def test_string_sets_collapse_runs_per_encoder_and_part():
    codes = [{"torso": [np.array([4, 5, 5, 2, 3, 4])], "rleg": [np.array([0, 1, 1, 7])]}]
    depths = [{"torso": 3, "rleg": 3}]
    sets = string_sets(codes, depths, 2)
    assert [s[0].tolist() for s in sets] == [[2, 1, 2], [0, 3]]
    # A part shallower than the level gives its deepest level.
    assert string_sets(codes, [{"torso": 1, "rleg": 1}], 2)[1][0].tolist() == [0, 1, 7]


@given(st.integers(1, 3), st.integers(1, 4), st.data())
def test_affinity_is_the_mean_log_srp_over_pairs(n_pairs, n_queries, data):
    one = st.lists(st.integers(0, 5), max_size=10).map(np.array)
    q = [data.draw(st.lists(one, min_size=n_queries, max_size=n_queries)) for _ in range(n_pairs)]
    t = [data.draw(st.lists(one, min_size=2, max_size=2)) for _ in range(n_pairs)]
    S = string_affinity(q, t)
    want = np.mean(
        [
            [[np.log1p(similarity(a, b).srp) for b in ts] for a in qs]
            for qs, ts in zip(q, t, strict=True)
        ],
        axis=0,
    )
    np.testing.assert_allclose(S, want, atol=1e-9)
    assert np.all(S >= 0)
    np.testing.assert_allclose(string_affinity(q), string_affinity(q, q), atol=1e-12)


def test_affinity_needs_a_pair():
    with pytest.raises(ValueError, match="'queries' must hold the strings of at least one"):
        string_affinity([])
