"""Labels a user can trust: calibration, the open-set rule, dominant-motion labels; synthetic
unit tests first, then one real HDM05 model trained without one class."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import copy_db
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import roc_auc_score
from test_models import PARTS, SMALL_IMPROVED, synthetic_clips

import mocapdb
from mocapdb.models.calibration import (
    ConfidenceCalibrator,
    expected_calibration_error,
    reliability,
)
from mocapdb.models.clips import BODY_PARTS, ClipSet, as_clipset
from mocapdb.models.dominant import slice_clips, trim_ranges
from mocapdb.models.improved import ImprovedClassifier
from mocapdb.models.open_set import (
    DEFAULT_WEIGHTS,
    NoveltyRule,
    ViewSumRule,
    auroc,
    simulate_open_set,
    unit_roots,
)
from mocapdb.models.protocols import folds
from mocapdb.models.registry import METHODS, UNKNOWN
from mocapdb.pipeline.dataset import frames_dataset, load_dataset
from mocapdb.pipeline.frames import Layouts
from mocapdb.pipeline.label_sets import import_labels

# --- calibration -----------------------------------------------------------------------------


def test_platt_map_is_monotone_and_never_certain():
    rng = np.random.default_rng(0)
    s = rng.normal(1.0, 1.0, 500)
    right = rng.random(500) < 1 / (1 + np.exp(-3 * s))
    for method in ("platt", "isotonic"):
        cal = ConfidenceCalibrator(method).fit(s, right)
        p = cal.predict(np.linspace(-3, 5, 50))
        assert np.all(np.diff(p) >= -1e-12) and np.all((p > 0) & (p < 1)), method
        assert expected_calibration_error(cal.predict(s), right) < 0.06, method
    # 200 right answers and none wrong: confident, not certain (Platt's smoothed targets).
    cal = ConfidenceCalibrator().fit(rng.uniform(0.5, 2.0, 200), np.ones(200, bool))
    assert 0.98 < cal.predict(1.0) < 1.0
    assert cal.describe()["n_wrong"] == 0


@pytest.mark.parametrize(
    "kwargs, args, match",
    [
        ({"method": "beta"}, ([1.0], [True]), "'method' must be one of"),
        ({}, ([1.0, 2.0], [True]), "of one length"),
        ({}, ([np.nan], [True]), "finite"),
    ],
)
def test_calibrator_rejects_bad_input(kwargs, args, match):
    with pytest.raises(ValueError, match=match):
        ConfidenceCalibrator(**kwargs).fit(*args)


def test_ece_and_reliability_bins():
    conf = np.array([0.95, 0.95, 0.95, 0.95, 0.55, 0.55])
    right = np.array([1, 1, 1, 0, 1, 0], bool)
    edges, count, mean_p, acc = reliability(conf, right)
    assert count.sum() == 6 and count[9] == 4 and count[5] == 2
    assert acc[9] == 0.75 and mean_p[5] == pytest.approx(0.55)
    # |0.75 - 0.95| weighted 4/6 plus |0.5 - 0.55| weighted 2/6.
    assert expected_calibration_error(conf, right) == pytest.approx((4 * 0.2 + 2 * 0.05) / 6)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.integers(0, 5), min_size=2, max_size=40),
    st.lists(st.booleans(), min_size=2, max_size=40),
)
def test_auroc_equals_scikit_learn_with_ties(scores, labels):
    n = min(len(scores), len(labels))
    s, y = np.array(scores[:n], float), np.array(labels[:n])
    if y.all() or not y.any():
        assert np.isnan(auroc(s, y))
    else:
        assert auroc(s, y) == pytest.approx(roc_auc_score(y, s))


# --- the open-set rule ----------------------------------------------------------------------


def test_novelty_rule_threshold_is_the_known_quantile():
    rng = np.random.default_rng(1)
    d = np.r_[rng.normal(0.2, 0.05, 400), rng.normal(0.5, 0.05, 40)]
    m = np.r_[rng.normal(1.5, 0.3, 400), rng.normal(0.2, 0.3, 40)]
    k = np.r_[rng.normal(-1.0, 0.3, 400), rng.normal(-3.0, 0.3, 40)]
    unknown = np.r_[np.zeros(400, bool), np.ones(40, bool)]
    rule = NoveltyRule(reject_rate=0.1).fit(d, m, k, unknown)
    nov = rule.score(d, m, k)
    assert np.mean(nov[~unknown] > rule.threshold_) == pytest.approx(0.1, abs=0.01)
    assert rule.sim_["auroc"] > 0.99 and rule.sim_["unknown_rejected"] > 0.95
    assert rule.describe()["threshold"] == pytest.approx(rule.threshold_)
    with pytest.raises(ValueError, match="'reject_rate' must be a number in"):
        NoveltyRule(reject_rate=1.5).fit(d, m, k, unknown)


def test_novelty_weights_weigh_each_standardised_feature():
    """novelty = w_d z(distance) - w_m z(tanh(margin)) - w_k z(density), equal weights by
    default; the rule keeps the thresholds of other reject rates, the stored one among them."""
    rng = np.random.default_rng(3)
    d, m, k = rng.normal(0.3, 0.1, 300), rng.normal(1.0, 0.5, 300), rng.normal(-1.0, 0.4, 300)
    unknown = np.zeros(300, bool)
    unknown[:30] = True
    z = [(v - v[~unknown].mean()) / v[~unknown].std() for v in (d, np.tanh(m), k)]
    assert DEFAULT_WEIGHTS == (1.0, 1.0, 1.0)
    for w in (DEFAULT_WEIGHTS, (0.75, 0.75, 1.5), (0.0, 0.0, 1.0)):
        rule = NoveltyRule(0.05, weights=w).fit(d, m, k, unknown)
        want = w[0] * z[0] - w[1] * z[1] - w[2] * z[2]
        np.testing.assert_allclose(rule.score(d, m, k), want, atol=1e-9)
        assert rule.known_quantiles_["0.05"] == pytest.approx(rule.threshold_)
        assert rule.describe()["weights"] == list(w)
    q = rule.known_quantiles_
    assert q["0.025"] >= q["0.05"] >= q["0.1"] >= q["0.15"]  # a higher rate, a lower bar
    for bad in ((1.0, 1.0), (1.0, -1.0, 1.0), (1.0, np.nan, 1.0), "abc", (True, 1.0, 1.0)):
        with pytest.raises(ValueError, match="'weights' must be 3 finite numbers >= 0"):
            NoveltyRule(weights=bad).fit(d, m, k, unknown)
    with pytest.raises(ValueError, match="'weights' must be 3"):
        ImprovedClassifier(novelty_weights=(1.0,)).fit(*synthetic_clips(3, 4)[:2])


def test_view_sum_rule_adds_the_standardised_terms():
    rng = np.random.default_rng(4)
    T = rng.normal(size=(300, 6)) * [1, 2, 3, 0.5, 0.1, 10] + [0, 1, -2, 5, 0, 3]
    unknown = np.zeros(300, bool)
    unknown[:30] = True
    T[unknown] += 2.0
    z = (T - T[~unknown].mean(0)) / T[~unknown].std(0)
    rule = ViewSumRule(0.05).fit(T, unknown)
    np.testing.assert_allclose(rule.score(T), z.sum(1), atol=1e-9)
    assert np.mean(rule.score(T)[~unknown] > rule.threshold_) == pytest.approx(0.05, abs=0.01)
    assert rule.sim_["unknown_rejected"] > 0.9 and rule.describe()["weights"] == [1.0] * 6
    w = (0.0, 1.0, 1.0, 2.0, 0.0, 0.5)
    np.testing.assert_allclose(ViewSumRule(0.05, w).fit(T, unknown).score(T), z @ w, atol=1e-9)
    with pytest.raises(ValueError, match="'weights' must be 6 finite numbers >= 0"):
        ViewSumRule(weights=(1.0,) * 5).fit(T, unknown)
    with pytest.raises(ValueError, match="'terms' must have shape"):
        ViewSumRule().fit(T[:10], unknown)


def test_second_view_joins_the_novelty_and_never_names_a_clip():
    X, y, subjects = synthetic_clips(n_classes=4, n_per_class=6)
    raw, parts = X.features["raw"], X.parts["raw"]
    both = ClipSet(
        {
            "raw": raw,
            "raw+center": [x - x.mean(0) for x in raw],
            "raw+vel4": [
                np.vstack([x[4:] - x[:-4], np.repeat(x[-1:] - x[-5:-4], 4, 0)]) for x in raw
            ],
        },
        {"raw": parts, "raw+center": parts, "raw+vel4": parts},
        X.clip_ids,
    )
    seen = y != "c3"
    params = dict(SMALL_IMPROVED, novelty_view="raw", novelty_view_subsample=1, random_state=0)
    model = ImprovedClassifier(**params).fit(both.subset(seen), y[seen], groups=subjects[seen])
    assert model.view_ is not None and model.threshold_ == model.open_rule_.threshold_
    # The string level, or none, that ranks the simulated unknowns best on the training clips.
    plain = ImprovedClassifier(**dict(params, string_levels=()))
    plain.fit(both.subset(seen), y[seen], groups=subjects[seen])
    assert plain.string_level_ is None and plain.open_rule_.center_.shape == (6,)
    assert model.open_rule_.sim_["auroc"] >= plain.open_rule_.sim_["auroc"]
    if model.string_level_ is None:
        assert model.open_rule_.center_.shape == (6,) and model.strings_ == []
    else:
        assert model.string_level_ == 3 and model.open_rule_.center_.shape == (7,)
        assert len(model.strings_) == len(BODY_PARTS)  # one stream, one set: 5 parts
        assert model.open_rule_.sim_["auroc"] > plain.open_rule_.sim_["auroc"]
    a = model.predict_open(both)
    assert auroc(a.novelty, ~seen) > 0.9 and np.mean(a.labels[~seen] == UNKNOWN) > 0.5
    # Without the second view's features: the per-bone rule, on the same threshold.
    one = model.predict_open(X)
    np.testing.assert_array_equal(a.best_labels, one.best_labels)
    np.testing.assert_array_equal(one.labels == UNKNOWN, model.assess(X).labels == UNKNOWN)
    # Fitted without them: one view, and the first view is the same model either way.
    solo = ImprovedClassifier(**params).fit(X.subset(seen), y[seen], groups=subjects[seen])
    assert solo.view_ is None and solo.open_rule is solo.novelty_
    assert solo.novelty_.threshold_ == model.novelty_.threshold_
    np.testing.assert_array_equal(solo.predict_open(X).best_labels, one.best_labels)


def test_simulation_holds_out_each_class_in_each_fold():
    rng = np.random.default_rng(2)
    H = rng.dirichlet(np.ones(16), size=30)
    y = np.repeat([0, 1, 2], 10)
    H[np.arange(30), y] += 2.0
    H /= H.sum(1, keepdims=True)
    R = unit_roots(H)
    K = np.exp(-((R[:, None] - R[None]) ** 2).sum(-1))
    flds = [
        (np.flatnonzero(np.arange(30) % 3 != f), np.flatnonzero(np.arange(30) % 3 == f))
        for f in range(3)
    ]
    sim = simulate_open_set(K, R @ R.T, y, flds, C=10.0)
    assert len(sim.oof_margin) == 30 and sim.oof_correct.mean() > 0.9
    # Every held-out clip is scored once per class held out of its fold's training clips.
    assert len(sim.distance) == 30 * 3 and sim.unknown.sum() == 30
    assert auroc(sim.distance, sim.unknown) > 0.8


def test_improved_model_rejects_a_class_it_never_saw():
    X, y, subjects = synthetic_clips(n_classes=4, n_per_class=6)
    seen = y != "c3"
    model = ImprovedClassifier(random_state=0, **SMALL_IMPROVED)
    model.fit(X.subset(seen), y[seen], groups=subjects[seen])
    assert model.calibrator_ is not None and model.novelty_ is not None
    assert any(what == "open-set simulation" for what, _ in model.fit_log_)
    a = model.predict_open(X)
    assert set(a.best_labels) <= {"c0", "c1", "c2"}
    assert auroc(a.novelty, ~seen) > 0.9
    assert np.mean(a.labels[~seen] == UNKNOWN) > 0.5
    assert np.mean(a.labels[seen] == y[seen]) > 0.8
    assert np.all((a.confidence > 0) & (a.confidence < 1))
    with pytest.raises(ValueError, match="must not use the name 'unknown'"):
        ImprovedClassifier(**SMALL_IMPROVED).fit(X, np.where(y == "c0", UNKNOWN, y))


# --- dominant-motion labels -----------------------------------------------------------------


def test_trim_ranges_and_recentred_slices():
    assert trim_ranges(10, (0.0, 0.2)) == [(0, 10), (0, 8), (2, 10), (2, 8)]
    assert trim_ranges(2, (0.0, 0.4)) == [(0, 2), (0, 1), (1, 2)]  # no empty range
    with pytest.raises(ValueError, match="'shares' must be numbers in"):
        trim_ranges(10, (0.6,))
    rng = np.random.default_rng(3)
    raw = rng.normal(size=(50, len(PARTS))) + 5.0
    X = ClipSet(
        {"raw+center": [raw - raw.mean(0)], "raw": [raw]},
        {"raw+center": PARTS, "raw": PARTS},
        np.array(["a"]),
    )
    part = slice_clips(X, [(0, 10, 40)])
    np.testing.assert_allclose(part.features["raw+center"][0], raw[10:40] - raw[10:40].mean(0))
    np.testing.assert_array_equal(part.features["raw"][0], raw[10:40])


# --- one real model: HDM05 training actors, every class but the throws ----------------------

HELD_OUT = "throwBasketball"


@pytest.fixture(scope="module")
def hdm05_open(real_db, data_dir, tmp_path_factory):
    """An improved model trained on the training actors' clips of 10 of the 11 classes, the
    test actors' clips with their raw frames, and their skeleton layouts."""
    db = copy_db(real_db, tmp_path_factory.mktemp("open_set"))
    con = mocapdb.connect(db)
    import_labels(con, data_dir / "hdm05" / "labels.csv", source="hdm05")
    model = ImprovedClassifier(random_state=0)
    ds = load_dataset(
        con, METHODS["improved"].representations(model), source="hdm05", keep_frames=True
    )
    layouts = Layouts(con)
    layout = {s: layouts[s] for s in ("mm", "tr")}
    con.close()
    (fold,) = folds("xsub", ds.labels, ds.subjects)
    train = fold.train[ds.labels[fold.train] != HELD_OUT]
    model.fit(ds.subset(train), ds.labels[train], groups=ds.subjects[train])
    return model, ds.subset(fold.test), layout


def test_real_unknown_class_is_rejected_and_known_clips_are_kept(hdm05_open):
    model, test, _ = hdm05_open
    a = model.predict_open(test)
    unknown = test.labels == HELD_OUT
    assert auroc(a.novelty, unknown) > 0.9
    assert np.mean(a.labels[unknown] == UNKNOWN) >= 0.8
    assert np.mean(a.labels[~unknown] == test.labels[~unknown]) >= 0.9
    # The best class is kept beside the decision; the confidence is calibrated.
    assert np.mean(a.best_labels[~unknown] == test.labels[~unknown]) >= 0.97
    right = a.best_labels[~unknown] == test.labels[~unknown]
    assert expected_calibration_error(a.confidence[~unknown], right) < 0.1
    # The map has a slope even when the model was right on every held-out training clip
    # (it learns from the simulation's clips of held-out classes too): confidences differ
    # from clip to clip, and the unseen class's are lower.
    assert len(np.unique(np.round(a.confidence, 6))) > 20
    assert np.median(a.confidence[unknown]) < np.median(a.confidence[~unknown])


def test_whole_clip_label_follows_the_dominant_motion(hdm05_open):
    """Each test squat framed by the start and the end of a jog clip of the same actor, each
    20% of the framed clip (so the squat is 60% of it), is still a squat."""
    model, test, layout = hdm05_open
    squats = np.flatnonzero(test.labels == "squat1Reps")
    jogs = {
        s: np.flatnonzero((test.labels == "jogLeftCircle4StepsRstart") & (test.subjects == s))
        for s in ("mm", "tr")
    }
    clips, owners = [], []
    for k, i in enumerate(squats):
        s = test.subjects[i]
        jog = test.frames[jogs[s][k % len(jogs[s])]]
        core = test.frames[i]
        m = len(core) // 3  # 20% of the framed clip at each end
        clips.append(np.concatenate([jog[:m], core, jog[-m:]]))
        owners.append(s)
    reps = [model.pose_representation, model.velocity_representation]
    labels, whole = [], []
    for s in ("mm", "tr"):
        mine = [c for c, o in zip(clips, owners, strict=True) if o == s]
        X = frames_dataset(mine, layout[s], reps, [f"{s}{j}" for j in range(len(mine))])
        labels += list(model.predict_open(X).best_labels)
        whole += list(model.assess(X).best_labels)
    right, right_whole = (
        np.mean(np.array(labels) == "squat1Reps"),
        np.mean(np.array(whole) == "squat1Reps"),
    )
    # Named from the whole clip, none of the 16 is a squat (measured); with trims 14 are.
    assert right >= 0.85 and right >= right_whole + 0.5, (right, right_whole, labels)


DEPOSIT = "HDM_tr_depositFloorR_031_120"  # its middle 60% looks like a squat (per bone)


@pytest.fixture(scope="module")
def hdm05_without_tr(real_db, data_dir, tmp_path_factory):
    """The registry's default model (seed 1) trained as leave-one-subject-out trains it for
    actor tr (every other actor's clips, inner folds by subject), and tr's clips."""
    db = copy_db(real_db, tmp_path_factory.mktemp("loso_tr"))
    model = METHODS["improved"].build(1)
    ds = hdm05_dataset(model, db, data_dir)
    train, test = np.flatnonzero(ds.subjects != "tr"), np.flatnonzero(ds.subjects == "tr")
    model.fit(ds.subset(train), ds.labels[train], groups=ds.subjects[train])
    return model, ds.subset(test)


def test_a_trim_names_a_clip_only_if_the_second_view_sees_its_class(hdm05_without_tr):
    """The deposit's middle (20% cut off each end) is a squat to the per-bone view, by more
    than ``trim_gain`` over the whole clip, but a deposit to the portable one: the clip stays a
    deposit (it was named squat before the second view had a say: LOSO seeds 1 and 2)."""
    model, test = hdm05_without_tr
    i = list(test.clip_ids).index(DEPOSIT)
    clip = test.subset([i])
    n = len(clip.features[model.pose_representation][0])
    middle = slice_clips(as_clipset(clip), [(0, round(0.2 * n), n - round(0.2 * n))])
    per_bone, whole = model.assess(middle), model.assess(clip)
    assert per_bone.best_labels[0] == "squat1Reps"
    assert per_bone.novelty[0] < whole.novelty[0] - model.trim_gain  # the trim would win
    assert model.view_.predict(middle)[0] == "depositFloorR"
    a = model.predict_open(clip)
    assert a.best_labels[0] == "depositFloorR" and a.spans[0].tolist() == [0, n]
    # Every other clip of tr is named as before: right.
    assert np.all(model.predict_open(test).best_labels == test.labels)


@pytest.fixture(scope="module")
def hdm05_no_grabs(real_db, data_dir, tmp_path_factory):
    """The registry's default model trained on the training actors' clips without the grabs
    (which the per-bone view takes for throws), and the test actors' clips."""
    db = copy_db(real_db, tmp_path_factory.mktemp("open_set_grabs"))
    return fit_without(METHODS["improved"].build(0), "grabHighR", db, data_dir)


def hdm05_dataset(model, db, data_dir):
    """The labelled HDM05 clips of the database ``db`` with the features ``model`` reads."""
    con = mocapdb.connect(db)
    import_labels(con, data_dir / "hdm05" / "labels.csv", source="hdm05")
    ds = load_dataset(con, METHODS["improved"].representations(model), source="hdm05")
    con.close()
    return ds


def fit_without(model, held_out, db, data_dir):
    """``model`` fitted on the HDM05 training actors' clips of every class but ``held_out``
    (inner folds by subject), and the test actors' clips."""
    ds = hdm05_dataset(model, db, data_dir)
    (fold,) = folds("xsub", ds.labels, ds.subjects)
    train = fold.train[ds.labels[fold.train] != held_out]
    model.fit(ds.subset(train), ds.labels[train], groups=ds.subjects[train])
    return model, ds.subset(fold.test)


def test_second_view_rejects_unseen_grabs_the_per_bone_view_accepts(hdm05_no_grabs):
    """Unseen grabs look like throws to the per-bone view (its rule alone rejected 5 of 13,
    seed 0 of bench/openset.py), not to both views summed (13 of 13); known clips stay
    accepted and right."""
    model, test = hdm05_no_grabs
    assert model.view_ is not None and model.open_rule is model.open_rule_
    assert METHODS["improved"].representations(model)[2:] == model.view_representations()
    assert any(what.startswith("novelty view ") for what, _ in model.fit_log_)
    grab = test.labels == "grabHighR"
    a = model.predict_open(test)
    per_bone = model.assess(test)  # the per-bone rule, on the same threshold
    assert np.mean(per_bone.labels[grab] == UNKNOWN) <= 0.5
    assert np.mean(a.labels[grab] == UNKNOWN) >= 0.8
    assert auroc(a.novelty, grab) > auroc(per_bone.novelty, grab)
    assert np.mean(a.labels[~grab] == test.labels[~grab]) >= 0.95
    # The second view never names a clip: the best classes are the per-bone view's, and
    # clips without the second view's features are judged by the per-bone rule.
    one = dataclasses.replace(
        test, features={r: test.features[r] for r in METHODS["improved"].representations(model)[:2]}
    )
    b = model.predict_open(one)
    np.testing.assert_array_equal(a.best_labels, b.best_labels)
    np.testing.assert_array_equal(b.labels == UNKNOWN, per_bone.labels == UNKNOWN)


# --- the portable model without squats --------------------------------------------------------


# An option of the rule: density counted twice (see models/open_set.py on why not default).
DENSITY_TWICE = (0.75, 0.75, 1.5)


@pytest.fixture(scope="module")
def hdm05_no_squats(real_db, data_dir, tmp_path_factory):
    """The registry's improved model on the portable representation (``--representation
    portable``) trained on the training actors' clips without squats, and the test actors'
    clips."""
    db = copy_db(real_db, tmp_path_factory.mktemp("open_set_portable"))
    model = METHODS["improved"].build(0, "portable").set_params(novelty_weights=DENSITY_TWICE)
    return fit_without(model, "squat1Reps", db, data_dir)


def test_portable_model_ranks_unseen_squats_as_novel(hdm05_no_squats):
    """Squats look like deposits to the nearest-clip distance and the margin, not to the
    density: with the density counted twice (an option: the default is equal weights) the
    unseen squats rank above the known clips (AUROC 0.93 in bench/openset.py, 0.88 with
    equal weights), and the known clips stay right."""
    model, test = hdm05_no_squats
    assert model.novelty_.describe()["weights"] == list(DENSITY_TWICE)
    a = model.predict_open(test)
    squat = test.labels == "squat1Reps"
    assert auroc(a.novelty, squat) >= 0.9
    assert np.mean(a.best_labels[~squat] == test.labels[~squat]) >= 0.99
    assert np.mean(a.labels[~squat] == test.labels[~squat]) >= 0.95
