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
