"""Peer classifiers for the classification benchmark: what a user would pick instead of ours.

Each peer is a plain function in :data:`PEERS`, called on the same folds as our models::

    fit_predict(train_series, y_train, test_series, *, random_state=0)
        -> (predicted labels, fit_seconds, predict_seconds)

where a series is one clip's (n_frames_i, n_channels) array (``Dataset.features[rep][i]``).

The peers (aeon 1.6, its documented estimators, ``n_jobs=1``):

- ``minirocket``: ``aeon.classification.convolution_based.MiniRocketClassifier`` (10,000
  kernels, then StandardScaler and RidgeClassifierCV, the aeon defaults);
- ``multirocket``: ``MultiRocketClassifier`` (the same, 4 pooling features per kernel);
- ``dtw-1nn``: ``aeon.classification.distance_based.KNeighborsTimeSeriesClassifier(
  distance="dtw", n_neighbors=1)``, with a Sakoe-Chiba window of 10% of the length.

Input. The ROCKETs need equal lengths: every clip is resampled to :data:`ROCKET_LENGTH` = 128
time points by linear interpolation along time, per channel (:func:`resample`; HDM05 clips have
56-901 frames, median 206). 256 points cost MiniRocket 1.5-2x the time for the same or lower
xsub accuracy. DTW costs O(length^2 * window) per pair, so it gets :data:`DTW_LENGTH` = 64
points and a 10% band: the full band (1.0) or 128 points changed xsub accuracy by at most one
test clip, at 3.5x / 2.3x the time. The channels are the clip's feature columns in
:data:`REPRESENTATION` = ``rotmat+heading`` (261 columns: every bone's rotation matrix, the
root's tilt without its heading), which inner validation on the xsub training subjects only
(leave one of bd, bk, dg out) picks for all three peers over ``wrapped`` (59) and ``sincos``
(118):

==============  ==================  ==================  ==================
inner / xsub    wrapped             sincos              rotmat+heading
==============  ==================  ==================  ==================
minirocket      98.9% / 98.0%       98.9% / 100%        100% / 100%
multirocket     96.8% / 98.0%       97.9% / 100%        98.9% / 100%
dtw-1nn         35.4% / 44.4%       67.0% / 88.9%       82.8% / 91.9%
==============  ==================  ==================  ==================

(``python bench/peers.py --select`` and plain runs; 2 shared cores, so times vary. On
rotmat+heading, xsub: MiniRocket fit 1.0-1.6 s, predict 0.4-0.9 s; MultiRocket 5-6 s,
1.3-1.9 s; DTW predict 9-11 s for 188 x 99 pairs, 500-600 µs per pair, about 0.1 s per query.
The ROCKETs give 100% for random_state 0-3.)
DTW on ``wrapped`` fails, presumably because the angles jump at +-180 degrees and the root's
heading (which rotmat+heading removes) enters the distance.

numba compiles aeon's kernels on the first call in a process: 33 s for MiniRocket, 34 s for
MultiRocket and 7 s for DTW on a cold cache, 0.1-3 s to load them from numba's on-disk cache
afterwards. Each peer therefore warms up once per process on tiny random data before its
timers start (:func:`warm_up`); that time is kept in :data:`WARM_UP_SECONDS`, and the first
timed fit after it is as fast as the later ones (nothing is left to compile).

Usage: python bench/peers.py [--data /work/shared/data] [--db /tmp/peers/m.duckdb] [--select]
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np

import mocapdb
from mocapdb.models.protocols import folds
from mocapdb.pipeline.dataset import load_dataset
from mocapdb.pipeline.ingest import ingest
from mocapdb.pipeline.label_sets import import_labels

ROCKET_LENGTH = 128
DTW_LENGTH = 64
DTW_WINDOW = 0.1  # Sakoe-Chiba band, fraction of the series length
# Input representation for the peers (a mocapdb.kernels.features name), chosen by inner
# validation on the xsub training subjects only (`--select`).
REPRESENTATION = "rotmat+heading"

WARM_UP_SECONDS: dict[str, float] = {}


def resample(series, length: int) -> np.ndarray:
    """Clips of (n_i, C) resampled to ``length`` time points by linear interpolation along
    time, per channel; returns the (n_clips, C, length) float32 array aeon takes.

    The first and last frames are kept; a 1-frame clip becomes constant.
    """
    out = np.empty((len(series), series[0].shape[1], length), np.float32)
    for k, x in enumerate(series):
        x = np.asarray(x, np.float64)
        t = np.linspace(0.0, len(x) - 1, length)
        i0 = np.floor(t).astype(np.int64)
        i1 = np.minimum(i0 + 1, len(x) - 1)
        w = (t - i0)[:, None]
        out[k] = ((1.0 - w) * x[i0] + w * x[i1]).T
    return out


def _minirocket(random_state, **_):
    from aeon.classification.convolution_based import MiniRocketClassifier

    return MiniRocketClassifier(n_jobs=1, random_state=random_state)


def _multirocket(random_state, **_):
    from aeon.classification.convolution_based import MultiRocketClassifier

    return MultiRocketClassifier(n_jobs=1, random_state=random_state)


def _dtw(random_state, window=DTW_WINDOW):  # deterministic: random_state unused
    from aeon.classification.distance_based import KNeighborsTimeSeriesClassifier

    return KNeighborsTimeSeriesClassifier(
        distance="dtw", distance_params={"window": window}, n_neighbors=1, n_jobs=1
    )


_MAKE = {"minirocket": _minirocket, "multirocket": _multirocket, "dtw-1nn": _dtw}


def warm_up(name: str) -> float:
    """Fit and predict peer ``name`` once on tiny data so numba compiles (or loads from its
    cache) outside the timers; once per process. Returns the seconds it took."""
    if name not in WARM_UP_SECONDS:
        rng = np.random.default_rng(0)
        X = rng.normal(size=(6, 3, 32)).astype(np.float32)
        y = np.array(["a", "b"] * 3)
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numba type-safety warnings from aeon's DTW
            _MAKE[name](0).fit(X, y).predict(X)
        WARM_UP_SECONDS[name] = time.perf_counter() - t
    return WARM_UP_SECONDS[name]


def _fit_predict(name, train_series, y_train, test_series, length, random_state, **params):
    warm_up(name)
    X_train, X_test = resample(train_series, length), resample(test_series, length)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        clf = _MAKE[name](random_state, **params).fit(X_train, np.asarray(y_train))
        fit_s = time.perf_counter() - t
        t = time.perf_counter()
        pred = clf.predict(X_test)
        predict_s = time.perf_counter() - t
    return np.asarray(pred), fit_s, predict_s


def minirocket(train_series, y_train, test_series, *, random_state=0, length=ROCKET_LENGTH):
    """MiniRocket (aeon MiniRocketClassifier) on clips resampled to ``length`` points."""
    return _fit_predict("minirocket", train_series, y_train, test_series, length, random_state)


def multirocket(train_series, y_train, test_series, *, random_state=0, length=ROCKET_LENGTH):
    """MultiRocket (aeon MultiRocketClassifier) on clips resampled to ``length`` points."""
    return _fit_predict("multirocket", train_series, y_train, test_series, length, random_state)


def dtw_1nn(
    train_series, y_train, test_series, *, random_state=0, length=DTW_LENGTH, window=DTW_WINDOW
):
    """1-NN DTW (aeon KNeighborsTimeSeriesClassifier) on clips resampled to ``length``
    points, Sakoe-Chiba band ``window`` (a fraction of the length; 1.0 = unconstrained)."""
    return _fit_predict(
        "dtw-1nn", train_series, y_train, test_series, length, random_state, window=window
    )


PEERS = {"minirocket": minirocket, "multirocket": multirocket, "dtw-1nn": dtw_1nn}


def _accuracy(peer, series, labels, train, test, **kw):
    pred, fit_s, predict_s = peer(
        [series[i] for i in train], labels[train], [series[i] for i in test], **kw
    )
    return float(np.mean(pred == labels[test])), fit_s, predict_s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="/work/shared/data")
    ap.add_argument("--db", default="/tmp/peers/m.duckdb", help="rebuilt from --data")
    ap.add_argument(
        "--select",
        action="store_true",
        help="also compare representations: inner leave-one-training-subject-out "
        "validation (train subjects only) beside the xsub test accuracy",
    )
    args = ap.parse_args(argv)

    os.makedirs(os.path.dirname(args.db) or ".", exist_ok=True)
    if os.path.exists(args.db):
        os.remove(args.db)
    con = mocapdb.connect(args.db)
    ingest(con, [args.data])
    import_labels(con, os.path.join(args.data, "hdm05", "labels.csv"), source="hdm05")
    reps = ["wrapped", "sincos", "rotmat+heading"] if args.select else [REPRESENTATION]
    ds = load_dataset(con, reps, source="hdm05")
    (fold,) = folds("xsub", ds.labels, ds.subjects)
    print(
        f"HDM05 xsub: {fold.train.size} train / {fold.test.size} test clips; "
        f"rocket length {ROCKET_LENGTH}, DTW length {DTW_LENGTH} window {DTW_WINDOW}"
    )
    for name, peer in PEERS.items():
        print(f"{name}: numba warm-up {warm_up(name):.1f} s (outside the timers)", flush=True)
        for rep in reps:
            series = ds.features[rep]
            acc, fit_s, predict_s = _accuracy(peer, series, ds.labels, fold.train, fold.test)
            line = (
                f"  {rep:15s} C={series[0].shape[1]:3d}  xsub {100 * acc:6.2f}%  "
                f"fit {fit_s:6.2f} s  predict {predict_s:6.2f} s"
            )
            if name == "dtw-1nn":
                line += f"  ({1e6 * predict_s / fold.train.size / fold.test.size:.0f} µs/pair)"
            if args.select:
                tr = fold.train
                inner = [
                    _accuracy(
                        peer, series, ds.labels, tr[ds.subjects[tr] != s], tr[ds.subjects[tr] == s]
                    )[0]
                    for s in sorted(set(ds.subjects[tr]))
                ]
                line += f"  inner {100 * np.mean(inner):6.2f}%"
            print(line, flush=True)


if __name__ == "__main__":
    main()
