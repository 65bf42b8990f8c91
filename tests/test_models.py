"""Tests of mocapdb.models: codebook encoding, Methods A-D, the suite and the improved model."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import copy_db
from sklearn.base import clone
from sklearn.utils.estimator_checks import parametrize_with_checks

import mocapdb
from mocapdb import artifacts
from mocapdb.kernels.tsvq import encode_greedy, fit_tsvq
from mocapdb.models.clips import BODY_PARTS, ClipSet, as_clipset
from mocapdb.models.codebook_encoder import (
    CodebookEncoder,
    FrameStack,
    histograms,
    motion_strings,
)
from mocapdb.models.folds import inner_folds, search_folds
from mocapdb.models.fusion import SVMFusion, hard_vote, score_fusion, svm_fusion
from mocapdb.models.improved import ImprovedClassifier
from mocapdb.models.method_a import MotionStringClassifier, class_means, vote_scores
from mocapdb.models.method_b import PoseHistogramSVM
from mocapdb.models.paper import PaperSuite
from mocapdb.models.protocols import folds
from mocapdb.models.pyramid import coarsen, pyramid
from mocapdb.pipeline.dataset import load_dataset
from mocapdb.pipeline.label_sets import import_labels

# Two columns per body part: enough for per-part codebooks, cheap to quantize.
PARTS = np.repeat(BODY_PARTS, 2)


def synthetic_clips(n_per_class=6, n_classes=3, n_subjects=3, seed=0):
    """Clips that oscillate about a class-specific pose at a class-specific speed, plus noise
    and a per-subject offset; returns (ClipSet, labels, subjects)."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(n_classes, len(PARTS)))
    clips, labels, subjects = [], [], []
    for k in range(n_classes):
        for i in range(n_per_class):
            n = int(rng.integers(40, 80))
            t = np.arange(n)[:, None]
            phase = rng.uniform(0, 2 * np.pi, len(PARTS))
            wave = 0.5 * np.sin(2 * np.pi * (k + 1) * t / 40 + phase)
            subject = i % n_subjects
            x = centres[k] + wave + 0.1 * rng.normal(size=(n, len(PARTS))) + 0.05 * subject
            clips.append(x.astype(np.float32))
            labels.append(f"c{k}")
            subjects.append(f"s{subject}")
    X = ClipSet.from_arrays(clips, PARTS, clip_ids=[f"clip{i:03d}" for i in range(len(clips))])
    return X, np.array(labels), np.array(subjects)


SMALL_SUITE = dict(
    depth=6,
    string_levels=(5, 6),
    hist_levels=(2, 3),
    fusion_string_levels=(5, 6),
    fusion_hist_levels=(2, 3),
    subsample=1,
    n_inner=3,
    C_grid=(1.0, 100.0),
    gamma_grid=(0.1, 1.0),
    n_splits=3,
)
SMALL_IMPROVED = dict(
    pose_representation="raw",
    velocity_representation=None,
    depth=4,
    level_sets=((2, 3),),
    n_codebooks=2,
    subsample=1,
    kernels=("hellinger",),
    C_grid=(1.0, 100.0),
    gamma_grid=(0.5, 2.0),
)


# --- encoding ---------------------------------------------------------------------------


def test_motion_strings_collapse_runs_at_a_level():
    codes = [np.array([4, 5, 5, 2, 3, 4]), np.array([], dtype=np.int64)]
    assert [s.tolist() for s in motion_strings(codes, 3, depth=3)] == [[4, 5, 2, 3, 4], []]
    assert [s.tolist() for s in motion_strings(codes, 2, depth=3)] == [[2, 1, 2], []]


def test_histograms_are_per_part_normalised_and_concatenated():
    codes = {"torso": [np.array([0, 1, 1, 1])], "rleg": [np.array([3, 3])]}
    h = histograms(codes, ["torso", "rleg"], 2, depth=2)
    assert h.tolist() == [[0.25, 0.75, 0, 0, 0, 0, 0, 1.0]]
    assert histograms(codes, ["rleg"], 1, depth={"rleg": 2}).tolist() == [[0.0, 1.0]]


def test_encoder_fits_one_tree_per_part_on_the_training_clips_only():
    X, y, _ = synthetic_clips()
    enc = CodebookEncoder(depth=5, part_depth=3, subsample=2, random_state=0).fit(X.subset([0, 1]))
    codes = enc.transform(X)
    assert set(codes) == {"full", *BODY_PARTS}
    assert enc.depths_ == {"full": 5, **dict.fromkeys(BODY_PARTS, 3)}
    assert all(c.max() < 2**5 for c in codes["full"])
    assert [len(c) for c in codes["torso"]] == [len(c) for c in X.features["raw"]]
    assert [ids.tolist() for _, ids in enc.fit_log_] == [["clip000", "clip001"]] * 6


@pytest.mark.parametrize("parts", [PARTS, np.tile(BODY_PARTS, 2)], ids=["runs", "scattered"])
def test_encoder_trees_and_codes_are_the_kernels_on_each_parts_columns(parts):
    """The encoder takes every k-th stacked frame before a part's columns (and reads a part
    whose columns are one run in place): the trees and codes are still exactly those of the
    kernel on that part's columns, with or without a stack shared between encoders."""
    clips = [c for c in synthetic_clips()[0].features["raw"]]
    X = ClipSet.from_arrays(clips, parts)
    frames = np.concatenate(clips)
    stack = FrameStack(X)
    for shared in (None, stack, stack):
        enc = CodebookEncoder(parts=BODY_PARTS, depth=4, subsample=3, n_iter=3, random_state=5)
        codes = enc.fit(X, stack=shared).transform(X, shared)
        seeds = np.random.RandomState(5).randint(0, 2**31 - 1, size=len(BODY_PARTS))
        for part, seed in zip(BODY_PARTS, seeds, strict=True):
            cols = parts == part
            tree = fit_tsvq(frames[:, cols], 4, n_iter=3, subsample=3, random_state=int(seed))
            for mine, want in zip(enc.trees_[part].centroids, tree.centroids, strict=True):
                np.testing.assert_array_equal(mine, want)
            np.testing.assert_array_equal(
                np.concatenate(codes[part]), encode_greedy(tree, frames[:, cols])
            )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(parts=("full", "nose")), "'parts' must be distinct names"),
        (dict(depth=0), "'depth' must be in \\[1, 31\\] \\(got 0\\)"),
        (dict(subsample=0), "'subsample' must be >= 1 \\(got 0\\)"),
        (dict(representation="rotmat"), "'representation' must be one of"),
    ],
)
def test_encoder_rejects_bad_parameters(kwargs, match):
    X, _, _ = synthetic_clips()
    with pytest.raises(ValueError, match=match):
        CodebookEncoder(**kwargs).fit(X)


def test_clipset_checks_shapes():
    with pytest.raises(ValueError, match=r"must have shape \(n_frames, 2\) \(got \(3, 5\)\)"):
        ClipSet.from_arrays([np.zeros((3, 5))], ["torso", "rleg"])
    with pytest.raises(ValueError, match="'X' must have 'features' and 'parts'"):
        as_clipset(np.zeros((3, 2)))


# --- Method A -----------------------------------------------------------------------------


def test_method_a_identical_strings_of_one_class_win():
    walk = [1, 2, 3, 4, 5, 6]
    train = [walk, walk, [9, 8, 7, 6, 5], [10, 11, 12]]
    y = ["walk", "walk", "run", "jump"]
    for parameter in ("sim", "max"):
        clf = MotionStringClassifier(parameter).fit(train, y)
        assert clf.predict([walk]).tolist() == ["walk"]
        scores = clf.soft_scores([walk])[0]
        assert scores[list(clf.classes_).index("walk")] == scores.max() == 2 / 3
    mx, sim = clf.parameters([walk])
    # MLM of identical strings is (100)(100); the class mean is over its 2 identical strings.
    assert mx[0, list(clf.classes_).index("walk")] == 1e4


def test_eq5_class_means_and_eq6_votes():
    values = np.array([[1.0, 3.0, 5.0, 7.0]])
    assert class_means(values, ["a", "b", "a", "b"], ["a", "b", "c"]).tolist() == [[3, 5, 0]]
    # Equal values win no vote against each other; all-equal rows become uniform.
    assert vote_scores(np.array([[2.0, 2.0, 1.0]])).tolist() == [[0.5, 0.5, 0.0]]
    assert vote_scores(np.zeros((1, 4))).tolist() == [[0.25] * 4]


# --- Method B -----------------------------------------------------------------------------


def histogram_data(n=48, bins=8, n_classes=4, seed=0):
    rng = np.random.default_rng(seed)
    y = np.arange(n) % n_classes
    H = rng.dirichlet(np.ones(bins), size=n) + np.eye(bins)[y] * 0.5
    return H / H.sum(axis=1, keepdims=True), y


def test_method_b_soft_scores_are_normalised_votes():
    H, y = histogram_data()
    clf = PoseHistogramSVM(C_grid=(1.0, 10.0), gamma_grid=(0.1, 1.0), ovr=True, random_state=0).fit(
        H, y
    )
    scores = clf.soft_scores(H)
    assert scores.shape == (len(H), 4)
    np.testing.assert_allclose(scores.sum(axis=1), 1.0)
    # Votes come in whole units of 1 / (number of binary SVMs = 6).
    np.testing.assert_allclose(scores * 6, np.round(scores * 6), atol=1e-12)
    assert (clf.predict(H) == y).mean() > 0.9
    np.testing.assert_array_equal(clf.decision_function(H).argmax(axis=1), clf.predict(H))
    assert clf.ovr_decision(H).shape == (len(H), 4)
    assert len(clf.cv_results_["C"]) == 4 and set(clf.cv_results_["setting"]) == {0.1, 1.0}


def test_method_b_never_holds_out_a_single_clip_class_and_falls_back_without_any_pair():
    H, y = histogram_data()
    y = y.copy()
    y[0] = 9  # a class of one clip: always trained on, never validated
    folds = search_folds(y, 5, np.random.RandomState(0))
    assert all(0 in tr and 0 not in ho for tr, ho in folds) and len(folds) == 5
    assert len(PoseHistogramSVM(random_state=0).fit(H, y).cv_results_["accuracy"]) == 25
    clf = PoseHistogramSVM(fallback_C=3.0, random_state=0).fit(H[:4], [0, 1, 2, 3])
    assert clf.cv_results_ == {} and clf.C_ == 3.0


@parametrize_with_checks([PoseHistogramSVM(C_grid=(1.0, 10.0), gamma_grid=(1.0,))])
def test_method_b_is_a_scikit_learn_classifier(estimator, check):
    check(estimator)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(kernel="linear"), "'kernel' must be one of"),
        (dict(C_grid=()), "'C_grid' must be a non-empty sequence of numbers > 0"),
        (dict(gamma_grid=(0.0,)), "'gamma_grid' must be a non-empty sequence"),
    ],
)
def test_method_b_rejects_bad_parameters(kwargs, match):
    H, y = histogram_data()
    with pytest.raises(ValueError, match=match):
        PoseHistogramSVM(**kwargs).fit(H, y)


# --- Methods C and D --------------------------------------------------------------------


def test_hard_vote_decides_a_strict_plurality_only():
    winner, tie = hard_vote([[0, 0, 0, 1], [2, 2, 0, 1], [0, 0, 1, 1], [0, 1, 2, 3]], 4)
    assert winner[:2].tolist() == [0, 2]
    assert tie.tolist() == [False, False, True, True]


def onehot(k, n=3):
    return np.eye(n)[k]


def test_method_c_breaks_a_2_2_tie_by_a_plus_w_b_and_ignores_it_on_a_majority():
    # Row 0: A-SL12, A-SL13 say 0; B-PL04, B-PL06 say 1: a 2-2 tie.
    # Row 1: 3-1 for class 2, with soft scores that all favour class 0.
    preds = np.array([[0, 0, 1, 1], [2, 2, 2, 0]])
    a = np.array([[0.6, 0.4, 0.0], [1.0, 0.0, 0.0]])
    b = np.array([[0.0, 0.9, 0.1], [1.0, 0.0, 0.0]])
    labels, tie, fused = score_fusion(preds, [a, a], [b, b], w=1.0)
    assert labels.tolist() == [1, 2] and tie.tolist() == [True, False]  # 1.2 + 1.8 > 1.2
    np.testing.assert_allclose(fused.sum(axis=1), 1.0)
    labels, _, _ = score_fusion(preds, [a, a], [b, b], w=0.1)
    assert labels.tolist() == [0, 2]  # a small w lets A decide the tie


def fusion_vectors(n_per_class=8, n_classes=3, seed=0):
    """Eq. 14 vectors where the true class's four scores are high."""
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(n_classes), n_per_class)
    P = rng.uniform(0, 0.3, size=(len(y), n_classes, 4))
    P[np.arange(len(y)), y] += 0.6
    return P, y


def test_method_d_breaks_ties_with_the_fusion_svms_and_ignores_them_on_a_majority():
    P, y = fusion_vectors()
    fusion = SVMFusion().fit(P, y)
    assert (fusion.predict(P) == y).all()
    test = np.full((2, 3, 4), 0.1)
    test[:, 2] = 0.9  # the fusion SVMs point at class 2 for both rows
    preds = np.array([[0, 0, 1, 1], [1, 1, 1, 0]])
    labels, tie, scores = svm_fusion(preds, test, fusion)
    assert tie.tolist() == [True, False]
    assert scores.argmax(axis=1).tolist() == [2, 2]
    assert labels.tolist() == [2, 1]


def test_fusion_svms_need_every_class():
    P, y = fusion_vectors()
    with pytest.raises(ValueError, match="'y' must hold class 2 and some other class"):
        SVMFusion().fit(P, np.minimum(y, 1))


# --- the suite and the improved model on synthetic clips ------------------------------------


def test_suite_reports_every_setting_and_is_deterministic():
    X, y, _ = synthetic_clips()
    tr, te = np.arange(len(y)) % 3 != 0, np.arange(len(y)) % 3 == 0
    outs = [
        PaperSuite(random_state=7, **SMALL_SUITE)
        .fit(X.subset(tr), y[tr])
        .predict_scores(X.subset(te))
        for _ in range(2)
    ]
    out = outs[0]
    assert set(out.predictions) == {
        "A-ML05",
        "A-SL05",
        "A-ML06",
        "A-SL06",
        "B-PL02",
        "B-PL03",
        "C",
        "D",
    }
    assert out.fusion_settings == ("A-SL05", "A-SL06", "B-PL02", "B-PL03")
    for name, scores in out.scores.items():
        assert scores.shape == (te.sum(), 3)
        if name != "D":
            np.testing.assert_allclose(scores.sum(axis=1), 1.0)
        np.testing.assert_array_equal(scores, outs[1].scores[name])
        np.testing.assert_array_equal(out.predictions[name], outs[1].predictions[name])
    assert (out.predictions["D"] == y[te]).mean() >= 0.8


def test_suite_level_selection_picks_from_the_candidates():
    X, y, subjects = synthetic_clips()
    suite = PaperSuite(random_state=0, select_levels=True, **SMALL_SUITE).fit(X, y, groups=subjects)
    assert set(suite.oof_accuracy_) == {"A-SL05", "A-SL06", "B-PL02", "B-PL03"}
    assert suite.fusion_levels_ == ((5, 6), (2, 3))
    assert any(what == "level selection" for what, _ in suite.fit_log_)


def test_improved_is_deterministic_and_clonable():
    X, y, subjects = synthetic_clips()
    tr, te = subjects != "s0", subjects == "s0"
    model = ImprovedClassifier(random_state=3, **SMALL_IMPROVED)
    runs = [
        clone(model).fit(X.subset(tr), y[tr], groups=subjects[tr]).predict_scores(X.subset(te))
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    np.testing.assert_allclose(runs[0][1].sum(axis=1), 1.0)
    assert (runs[0][0] == y[te]).mean() >= 0.8


def test_frame_step_reads_every_kth_frame_and_reports_frames_of_the_clips(tmp_path):
    """A model at frame_step k is a frame_step 1 model of every k-th frame of the clips; the
    spans it names clips by are frames of the clips as given."""
    X, y, subjects = synthetic_clips()
    step = 3
    # trim_gain far below 0: a trim names every clip, so their spans are mapped back.
    kw = dict(SMALL_IMPROVED, trim=(0.0, 0.2), trim_gain=-1e9, random_state=0)
    model = ImprovedClassifier(frame_step=step, **kw).fit(X, y, groups=subjects)
    strided = X.every(step)
    assert all(
        len(a) == -(-len(b) // step)
        for a, b in zip(strided.features["raw"], X.features["raw"], strict=True)
    )
    ref = ImprovedClassifier(frame_step=1, **kw).fit(strided, y, groups=subjects)
    got, want = model.predict_open(X), ref.predict_open(strided)
    for field in ("labels", "best_labels", "confidence", "novelty", "margin", "histograms"):
        np.testing.assert_array_equal(getattr(got, field), getattr(want, field), err_msg=field)
    n = np.array([len(x) for x in X.features["raw"]])
    np.testing.assert_array_equal(got.spans, np.minimum(want.spans * step, n[:, None]))
    assert (got.spans[:, 0] > 0).any() and (got.spans[:, 1] < n).any()  # trims named clips
    np.testing.assert_array_equal(model.transform(X), ref.transform(strided))
    np.testing.assert_array_equal(model.predict(X), ref.predict(strided))
    # A model file written before the parameter existed holds no such attribute: loaded, the
    # model reads every frame, as it was trained to.
    every = clone(model).set_params(frame_step=1)
    every.__dict__.update({k: v for k, v in model.__dict__.items() if k.endswith("_")})
    old = clone(model)
    old.__dict__.update({k: v for k, v in model.__dict__.items() if k.endswith("_")})
    del old.frame_step
    name, sha = artifacts.save(old, tmp_path, "old")
    legacy = artifacts.load(tmp_path, name, sha)
    assert legacy.frame_step == 1 and "frame_step=1" in repr(legacy)
    np.testing.assert_array_equal(legacy.transform(X), every.transform(X))
    assert not np.array_equal(legacy.transform(X), model.transform(X))


@pytest.mark.parametrize("step", [0, -1, 1.5, True, "2"])
def test_improved_rejects_a_bad_frame_step(step):
    X, y, _ = synthetic_clips()
    with pytest.raises(ValueError, match="'frame_step' must be an int >= 1"):
        ImprovedClassifier(frame_step=step, **SMALL_IMPROVED).fit(X, y)


def test_pyramid_halves_each_block_as_a_sum_of_adjacent_bins():
    rng = np.random.default_rng(0)
    deep = [{p: rng.random((5, 32)) for p in BODY_PARTS} for _ in range(2)]
    levels = (2, 3, 5)

    def by_block(deep, levels):  # the layout, block by block, from sums of adjacent bins
        return np.hstack(
            [
                sh[p].reshape(len(sh[p]), 2**L, -1).sum(axis=2)
                for sh in deep
                for L in levels
                for p in BODY_PARTS
            ]
        )

    H = pyramid(deep, levels)
    np.testing.assert_allclose(H, by_block(deep, levels), rtol=0, atol=1e-14)
    want = [coarsen(sh[p], L) for sh in deep for L in levels for p in BODY_PARTS]
    np.testing.assert_array_equal(H, np.hstack(want))
    deep[1]["rleg"] = rng.random((5, 16))  # a tree of another depth: block by block
    np.testing.assert_allclose(pyramid(deep, (2, 3)), by_block(deep, (2, 3)), rtol=0, atol=1e-14)


def test_inner_folds_hold_out_whole_groups():
    rng = np.random.RandomState(0)
    groups = np.repeat(["a", "b", "c", "d"], 3)
    for tr, ho in inner_folds(np.arange(12) % 2, 3, rng, groups):
        assert not set(groups[tr]) & set(groups[ho])


# --- real data ----------------------------------------------------------------------------

REPS = ["raw", "rotmat+heading+center", "rotmat+heading+vel4"]


@pytest.fixture(scope="module")
def hdm05(real_db, data_dir, tmp_path_factory):
    """The labelled HDM05 clips (287 clips, 11 classes, 5 subjects) in three representations."""
    path = copy_db(real_db, tmp_path_factory.mktemp("models"))
    con = mocapdb.connect(path)
    import_labels(con, data_dir / "hdm05" / "labels.csv", source="hdm05")
    ds = load_dataset(con, REPS, source="hdm05")
    con.close()
    return ds


def fold_of(ds, protocol):
    return folds(protocol, ds.labels, ds.subjects)[0]


# Inner folds of a quarter of the training clips leave ~3 clips per class: scikit-learn's
# "more than 50% unique classes" heuristic fires, harmlessly.
@pytest.mark.filterwarnings("ignore:The number of unique classes")
@pytest.mark.parametrize("protocol", ["xsub", "cv5"])
def test_no_test_clip_reaches_any_fit(hdm05, protocol):
    fold = fold_of(hdm05, protocol)
    # Every 4th training clip keeps the fits small; the test clips are the fold's own.
    train = fold.train[::4]
    test_ids = set(hdm05.clip_ids[fold.test].tolist())
    train_ids = set(hdm05.clip_ids[train].tolist())
    ds = hdm05.subset(train)
    groups = ds.subjects if protocol == "xsub" else None
    suite = PaperSuite(random_state=0, select_levels=True, **SMALL_SUITE)
    suite.fit(ds, ds.labels, groups=groups)
    improved = ImprovedClassifier(
        depth=5,
        level_sets=((3, 4), (4, 5)),
        n_codebooks=1,
        C_grid=(1.0, 100.0),
        gamma_grid=(0.5, 2.0),
        random_state=0,
    ).fit(ds, ds.labels, groups=groups)
    for model in (suite, improved):
        whats = [what for what, _ in model.fit_log_]
        assert any("codebook" in w for w in whats)
        assert any("svm" in w for w in whats)
        for what, ids in model.fit_log_:
            seen = set(ids.tolist())
            assert not seen & test_ids, f"{what} saw test clips"
            assert seen <= train_ids, what
    whats = [what for what, _ in suite.fit_log_]
    assert {"A class sets", "level selection", "D fusion svms"} <= set(whats)
    # The fusion SVMs are trained on out-of-fold scores: every inner refit of a member
    # left out the clips it then scored, and all of them together covered the training set.
    inner = [ids for what, ids in suite.fit_log_ if what.startswith("inner 0: B-PL02")]
    assert inner and len(inner[0]) < len(train)
    predictions = suite.predict_scores(hdm05.subset(fold.test)).predictions
    assert set(predictions["D"]) <= set(ds.labels)


def test_improved_beats_raw_method_b_on_hdm05_cross_subject(hdm05):
    fold = fold_of(hdm05, "xsub")
    train, test = hdm05.subset(fold.train), hdm05.subset(fold.test)
    enc = CodebookEncoder("raw", BODY_PARTS, depth=6, random_state=0).fit(train)
    raw_b = PoseHistogramSVM(random_state=0).fit(
        histograms(enc.transform(train), BODY_PARTS, 6, depth=6), train.labels
    )
    raw_acc = (
        raw_b.predict(histograms(enc.transform(test), BODY_PARTS, 6, depth=6)) == test.labels
    ).mean()
    improved = ImprovedClassifier(
        depth=6, level_sets=((3, 4, 5, 6),), n_codebooks=1, kernels=("hellinger",), random_state=0
    )
    improved.fit(train, train.labels, groups=train.subjects)
    acc = (improved.predict(test) == test.labels).mean()
    assert acc >= 0.9 and acc > raw_acc + 0.1, (acc, raw_acc)
