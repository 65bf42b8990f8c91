"""Segmentation: the partition search, range histograms, the range classifier, and the
two-stage segmenter on a real sequence of held-out HDM05 clips."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import copy_db

import mocapdb
from mocapdb.models import segmentation as seg
from mocapdb.models.clips import BODY_PARTS, ClipSet
from mocapdb.models.improved import ImprovedClassifier
from mocapdb.models.range_scores import RangeScorer
from mocapdb.models.ranges import MIXED, RangeClassifier
from mocapdb.models.registry import METHODS
from mocapdb.pipeline.dataset import load_dataset
from mocapdb.pipeline.frames import Layouts, load_frames
from mocapdb.pipeline.label_sets import import_labels


def brute_force_partition(n_points, first, last, value):
    best, best_path = -np.inf, None
    for r in range(1, n_points):
        for path in itertools.permutations(range(len(first)), r):
            if first[path[0]] != 0 or last[path[-1]] != n_points - 1:
                continue
            if any(last[a] != first[b] for a, b in itertools.pairwise(path)):
                continue
            total = sum(value[p] for p in path)
            if total > best:
                best, best_path = total, list(path)
    return best, best_path


@pytest.mark.parametrize("seed", range(20))
def test_best_partition_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n_points = int(rng.integers(2, 6))
    pairs = [(i, j) for i in range(n_points) for j in range(i + 1, n_points)]
    pick = rng.permutation(len(pairs))[: int(rng.integers(1, len(pairs) + 1))]
    first = np.array([pairs[k][0] for k in pick])
    last = np.array([pairs[k][1] for k in pick])
    value = rng.normal(size=len(pick))
    want, _ = brute_force_partition(n_points, first, last, value)
    path = seg.best_partition(n_points, first, last, value)
    if want == -np.inf:
        assert path is None
    else:
        assert path is not None
        assert first[path[0]] == 0 and last[path[-1]] == n_points - 1
        assert all(last[a] == first[b] for a, b in itertools.pairwise(path))
        assert np.isclose(value[path].sum(), want)


def synthetic_clips(rng, n_clips=24, n_cols=10):
    parts = np.array([BODY_PARTS[k % len(BODY_PARTS)] for k in range(n_cols)])
    y = np.array(["a", "b", "c"] * (n_clips // 3))
    clips = [rng.normal(size=(int(rng.integers(30, 60)), n_cols)) + (ord(c) - 97) for c in y]
    vel = [np.diff(c, axis=0, prepend=c[:1]) for c in clips]
    X = ClipSet({"p": clips, "v": vel}, {"p": parts, "v": parts}, np.arange(n_clips))
    return X, y


def test_range_histograms_equal_encoding_each_slice():
    rng = np.random.default_rng(0)
    X, y = synthetic_clips(rng)
    clf = ImprovedClassifier(
        pose_representation="p",
        velocity_representation="v",
        depth=4,
        level_sets=((2, 4),),
        n_codebooks=2,
        subsample=1,
        frame_step=1,  # its clips' histograms count every frame, as a range's always do
        C_grid=(10.0,),
        gamma_grid=(1.0,),
        random_state=0,
    ).fit(X, y)
    one = X.subset([5])
    n = len(one.features["p"][0])
    starts, ends = np.array([0, 3, 10, 0]), np.array([n, 9, 31, 1])
    H = clf.range_histograms(one, starts, ends)
    sliced = ClipSet(
        {
            k: [v[0][a:b] for a, b in zip(starts, ends, strict=True)]
            for k, v in one.features.items()
        },
        one.parts,
        np.arange(len(starts)),
    )
    np.testing.assert_allclose(H, clf._histograms(sliced), atol=1e-12)
    np.testing.assert_allclose(
        clf.range_margins(one, starts, ends), clf.class_margins(sliced), atol=1e-9
    )
    with pytest.raises(ValueError, match="at least 1 frame"):
        clf.range_histograms(one, [4], [4])
    with pytest.raises(ValueError, match="exactly 1 clip"):
        clf.range_histograms(X, [0], [4])


def test_range_classifier_refuses_centred_features_and_reserved_label():
    rng = np.random.default_rng(1)
    X, y = synthetic_clips(rng)
    with pytest.raises(ValueError, match="uncentred"):
        RangeClassifier(pose_representation="rotmat+heading+center").fit(X, y)
    with pytest.raises(ValueError, match="reserved"):
        RangeClassifier(pose_representation="p", velocity_representation="v").fit(
            X, np.where(y == "a", MIXED, y)
        )


def test_range_classifier_learns_mixes_and_keeps_real_classes():
    rng = np.random.default_rng(2)
    X, y = synthetic_clips(rng, n_clips=30)
    groups = np.repeat(["s1", "s2", "s3"], 10)
    clf = RangeClassifier(pose_representation="p", velocity_representation="v", random_state=0)
    clf.fit(X, y, groups=groups)
    assert list(clf.classes_) == ["a", "b", "c"]
    assert MIXED in clf.clf_.classes_  # mixes were made and learnt as a class
    assert (clf.predict(X) == y).mean() > 0.9
    # A range across a join of an "a" clip and a "c" clip scores lower than either half.
    joined = {k: [np.concatenate([v[0], v[2]])] for k, v in X.features.items()}
    one = ClipSet(joined, X.parts, np.array([0]))
    n0, n = len(X.features["p"][0]), len(joined["p"][0])
    M = clf.range_margins(one, [0, n0, 0], [n0, n, n])
    assert M[0].argmax() == 0 and M[1].argmax() == 2
    assert M[2].max() < min(M[0].max(), M[1].max())


@pytest.fixture(scope="module")
def hdm05(real_db, data_dir, tmp_path_factory):
    db = copy_db(real_db, tmp_path_factory.mktemp("segment"))
    con = mocapdb.connect(db)
    import_labels(con, data_dir / "hdm05" / "labels.csv", source="hdm05")
    yield con
    con.close()


def test_two_stage_segmenter_finds_the_clips_of_a_real_sequence(hdm05, kinematics_calls):
    """Four classes, trained on the training actors; a sequence of three test-actor clips."""
    classes = ["squat1Reps", "jogLeftCircle4StepsRstart", "lieDownFloor", "kickLFront1Reps"]
    est = METHODS["improved"].build(0)
    ranger = RangeClassifier(random_state=0)
    reps = sorted(
        set(METHODS["improved"].representations(est))
        | set(METHODS["improved"].representations(ranger))
    )
    ds = load_dataset(hdm05, reps, source="hdm05")
    keep = np.isin(ds.labels, classes)
    train = np.flatnonzero(keep & np.isin(ds.subjects, ["bd", "bk", "dg"]))
    for m in (est, ranger):
        m.fit(ds.subset(train), ds.labels[train], groups=ds.subjects[train])
    picked = [
        np.flatnonzero(keep & (ds.subjects == "mm") & (ds.labels == c))[0] for c in classes[:3]
    ]
    frames = load_frames(hdm05, [ds.clip_ids[i] for i in picked])
    raw = np.concatenate([frames[ds.clip_ids[i]] for i in picked])
    truth = np.concatenate([[ds.labels[i]] * len(frames[ds.clip_ids[i]]) for i in picked])
    kinematics_calls.clear()  # the training clips' portable features above ran it
    segs = seg.segment_frames(est, "improved", ranger, raw, Layouts(hdm05)["mm"], 120.0)
    # The second view's portable features (forward kinematics) are for whole clips only.
    assert est.view_ is not None and not kinematics_calls
    # The segments tile the clip, 1-based and inclusive, and neighbours differ in label.
    assert segs[0].first_frame == 1 and segs[-1].last_frame == len(raw)
    assert all(a.last_frame + 1 == b.first_frame for a, b in itertools.pairwise(segs))
    assert all(a.label != b.label for a, b in itertools.pairwise(segs))
    assert all(0 < s.score < 1 for s in segs)
    pred = np.concatenate([[s.label] * (s.last_frame - s.first_frame + 1) for s in segs])
    assert (pred == truth).mean() > 0.85
    bounds = np.cumsum([len(frames[ds.clip_ids[i]]) for i in picked])[:-1]
    cuts = np.array([s.first_frame - 1 for s in segs[1:]])
    for b in bounds:  # each true boundary has a predicted cut within half a second
        assert np.abs(cuts - b).min() <= 60


def test_range_scorer_equals_the_model_on_each_centred_range():
    """RangeScorer (one projection of the clip, running sums) against the model's own
    histograms and margins of every range's sliced, re-centred features."""
    rng = np.random.default_rng(3)
    pose, vel = "rotmat+heading+center", "rotmat+heading+vel4"
    parts = np.array([BODY_PARTS[k % len(BODY_PARTS)] for k in range(10)])
    y = np.array(["a", "b", "c"] * 8)
    raw = [np.cumsum(rng.normal(size=(int(rng.integers(30, 60)), 10)), 0) * 0.2 for _ in y]
    raw = [(r + (ord(c) - 97)).astype(np.float32) for r, c in zip(raw, y, strict=True)]
    diff = [np.diff(r, axis=0, prepend=r[:1]) for r in raw]
    X = ClipSet(
        {pose: [r - r.mean(axis=0) for r in raw], vel: diff},
        {pose: parts, vel: parts},
        np.arange(len(y)),
    )
    est = ImprovedClassifier(
        depth=5,
        level_sets=((2, 3),),
        n_codebooks=2,
        subsample=1,
        frame_step=1,  # as the scorer, which counts every frame of a range
        random_state=0,
    ).fit(X, y)
    long = np.concatenate([raw[0], raw[1], raw[2]])
    uncentred = {"rotmat+heading": long, vel: np.diff(long, axis=0, prepend=long[:1])}
    points = np.r_[np.arange(0, len(long), 7), len(long)]
    i, j = np.triu_indices(len(points), 1)
    keep = j - i <= 6
    starts, ends = points[i[keep]], points[j[keep]]
    scorer = RangeScorer(est, uncentred, points)
    sliced = ClipSet(
        {
            pose: [long[a:b] - long[a:b].mean(axis=0) for a, b in zip(starts, ends, strict=True)],
            vel: [uncentred[vel][a:b] for a, b in zip(starts, ends, strict=True)],
        },
        X.parts,
        np.arange(len(starts)),
    )
    np.testing.assert_allclose(scorer.histograms(starts, ends), est._histograms(sliced), atol=1e-12)
    want = est.class_margins(sliced)
    np.testing.assert_allclose(scorer.margins(starts, ends), want, atol=1e-9)
    np.testing.assert_allclose(scorer.margins(starts, ends, dtype=np.float32), want, atol=1e-4)
    # Ranges asked about again, in another order beside new ones, keep their margins.
    again = RangeScorer(est, uncentred, points)
    half = len(starts) // 2
    np.testing.assert_allclose(again.margins(starts[:half], ends[:half]), want[:half], atol=1e-9)
    np.testing.assert_allclose(again.margins(starts[::-1], ends[::-1]), want[::-1], atol=1e-9)
    for ask in (scorer.histograms, scorer.margins):
        with pytest.raises(ValueError, match="'points'"):
            ask([1], [7])
