"""Representations computed together (features_each: a pose representation and its
velocity twin share their bones' matrices and pose blocks) against one features() call
each, on one real clip of each corpus and every angle encoding."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mocapdb.ingest.amc import read_amc
from mocapdb.ingest.asf import read_asf
from mocapdb.kernels.features import ANGLES, ROOTS, SkeletonLayout, features, features_each
from mocapdb.pipeline.rigs import rig_of_skeleton, with_rig

CLIPS = {"hdm05": ("HDM_mm.asf", "HDM_mm_squat1Reps_037_120.amc"), "cmu": ("02.asf", "02_01.amc")}


@pytest.fixture(scope="module", params=sorted(CLIPS))
def clip(request, data_dir):
    asf, amc = CLIPS[request.param]
    sk = read_asf(data_dir / request.param / "asf" / asf)
    m = read_amc(data_dir / request.param / "amc" / amc, sk)
    layout = SkeletonLayout.from_skeleton(sk, m.bone_order)
    return m.values, with_rig(layout, rig_of_skeleton(sk, m.bone_order))


PAIRS = [
    (f"{a}+{r}", f"{a}+{r}{c}+vel{k}")
    for a, r, c, k in itertools.product(
        [a for a in ANGLES if a != "portable"], ROOTS, ("", "+center"), (1, 4)
    )
]


@pytest.mark.parametrize(("pose", "velocity"), PAIRS)
def test_pair_equals_two_features_calls(clip, pose, velocity):
    frames, layout = clip
    got = features_each(frames, layout, [pose, velocity])
    for rep, (X, parts) in zip((pose, velocity), got, strict=True):
        want, want_parts = features(frames, layout, rep)
        np.testing.assert_array_equal(X, want)
        np.testing.assert_array_equal(parts, want_parts)


def test_unrelated_and_repeated_representations_too(clip):
    frames, layout = clip
    reps = ["rotmat+heading", "raw+vel4", "rotmat+heading+vel1", "rotmat+heading+vel4",
            "sincos+drop", "rotmat+heading"]  # fmt: skip
    for rep, (X, parts) in zip(reps, features_each(frames, layout, reps), strict=True):
        want, want_parts = features(frames, layout, rep)
        np.testing.assert_array_equal(X, want)
        np.testing.assert_array_equal(parts, want_parts)


def test_the_default_models_representations_share_one_forward_kinematics(clip, kinematics_calls):
    """What the default model reads (per-bone pose and velocity, portable pose and
    velocity): the same arrays as one features() call each, with the joint positions of
    the clip computed once."""
    frames, layout = clip
    reps = ["rotmat+heading+center", "rotmat+heading+vel4", "portable+center", "portable+vel4"]
    want = [features(frames, layout, rep) for rep in reps]
    kinematics_calls.clear()  # the two portable features() calls above ran it twice
    got = features_each(frames, layout, reps)
    assert len(kinematics_calls) == 1
    for (X, parts), (want_X, want_parts) in zip(got, want, strict=True):
        np.testing.assert_array_equal(X, want_X)
        np.testing.assert_array_equal(parts, want_parts)
