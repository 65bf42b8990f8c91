"""A pose representation and its velocity twin in one pass (kernels/feature_pairs) against
two features() calls, on one real clip of each corpus and every angle encoding."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mocapdb.ingest.amc import read_amc
from mocapdb.ingest.asf import read_asf
from mocapdb.kernels.feature_pairs import pose_and_velocity, velocity_twin
from mocapdb.kernels.features import ANGLES, ROOTS, SkeletonLayout, features

CLIPS = {"hdm05": ("HDM_mm.asf", "HDM_mm_squat1Reps_037_120.amc"), "cmu": ("02.asf", "02_01.amc")}


@pytest.fixture(scope="module", params=sorted(CLIPS))
def clip(request, data_dir):
    asf, amc = CLIPS[request.param]
    sk = read_asf(data_dir / request.param / "asf" / asf)
    m = read_amc(data_dir / request.param / "amc" / amc, sk)
    return m.values, SkeletonLayout.from_skeleton(sk, m.bone_order)


PAIRS = [
    (f"{a}+{r}", f"{a}+{r}{c}+vel{k}")
    for a, r, c, k in itertools.product(
        [a for a in ANGLES if a != "portable"], ROOTS, ("", "+center"), (1, 4)
    )
]


@pytest.mark.parametrize(("pose", "velocity"), PAIRS)
def test_pair_equals_two_features_calls(clip, pose, velocity):
    frames, layout = clip
    assert velocity_twin(pose, velocity)
    got = pose_and_velocity(frames, layout, pose, velocity)
    for rep, (X, parts) in zip((pose, velocity), got, strict=True):
        want, want_parts = features(frames, layout, rep)
        np.testing.assert_array_equal(X, want)
        np.testing.assert_array_equal(parts, want_parts)


def test_other_pairs_are_computed_one_by_one(clip):
    frames, layout = clip
    assert not velocity_twin("rotmat+heading", "raw+vel4")
    assert not velocity_twin("rotmat+heading+vel1", "rotmat+heading+vel4")
    (X, _), (V, _) = pose_and_velocity(frames, layout, "rotmat+heading", "raw+vel4")
    np.testing.assert_array_equal(X, features(frames, layout, "rotmat+heading")[0])
    np.testing.assert_array_equal(V, features(frames, layout, "raw+vel4")[0])
