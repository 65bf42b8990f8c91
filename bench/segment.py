"""Segmentation benchmark: clips made by concatenating 2-5 held-out HDM05 test clips of
different classes, so the true boundaries are known.

The model (the default improved one) and its range classifier are trained on the
cross-subject training actors (bd, bk, dg); sequences are built from the test actors' clips
(mm, tr) only. Three methods, side by side on the same sequences:

- ``windowed``: the model labels 1 s windows every 0.25 s, a frame takes the mean score of
  the windows over it, runs under 0.5 s are absorbed (the first method tried);
- ``ranges only``: mocapdb's partition search with the range classifier alone;
- ``two-stage``: mocapdb's segmenter (:mod:`mocapdb.pipeline.segment`), range classifier + model.

Reported: frame accuracy, the mean and median distance from each true boundary to the
nearest predicted label change (frames at 120 fps), and seconds per sequence. Two sequence
sets: ``dev`` (seed 0) is the set the segmenter's constants were chosen on; ``fresh``
(seed 1) was not looked at before this benchmark was written.

Usage: python bench/segment.py [--data ../shared/data] [--sequences 30] [--out ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from common import environment  # noqa: E402

import mocapdb  # noqa: E402
from mocapdb.models import segmentation as seg  # noqa: E402
from mocapdb.models.ranges import RangeClassifier  # noqa: E402
from mocapdb.models.registry import METHODS  # noqa: E402
from mocapdb.pipeline.dataset import frames_dataset, load_dataset  # noqa: E402
from mocapdb.pipeline.frames import Layouts, load_frames  # noqa: E402
from mocapdb.pipeline.ingest import ingest  # noqa: E402
from mocapdb.pipeline.label_sets import import_labels  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FPS = 120.0


def windowed(est, frames, layout, reps, window_s=1.0, hop_s=0.25, min_s=0.5):
    """The baseline: labels of sliding windows, averaged per frame, short runs absorbed."""
    n, w, h = len(frames), int(window_s * FPS), int(hop_s * FPS)
    starts = np.arange(0, max(n - w, 0) + 1, h)
    if starts[-1] != max(n - w, 0):
        starts = np.append(starts, max(n - w, 0))
    ends = np.minimum(starts + w, n)
    windows = [frames[a:b] for a, b in zip(starts, ends, strict=True)]
    soft = est.predict_scores(frames_dataset(windows, layout, reps, starts.astype(str)))[1]
    acc = np.zeros((n + 1, soft.shape[1]))
    np.add.at(acc, starts, soft)
    np.add.at(acc, ends, -soft)
    cover = np.cumsum(np.bincount(starts, minlength=n + 1) - np.bincount(ends, minlength=n + 1))
    S = np.cumsum(acc, axis=0)[:n] / np.maximum(cover[:n], 1)[:, None]
    best = S.argmax(axis=1)
    while True:
        cut = np.flatnonzero(np.r_[True, best[1:] != best[:-1]])
        runs = np.diff(np.r_[cut, n])
        short = np.flatnonzero(runs < min_s * FPS)
        if short.size == 0 or cut.size == 1:
            break
        k = short[np.argmin(runs[short])]
        a, b = cut[k], cut[k] + runs[k]
        left = best[a - 1] if a > 0 else best[b]
        right = best[b] if b < n else left
        best[a:b] = right if S[a:b, right].mean() > S[a:b, left].mean() else left
    return est.classes_[best]


def ranges_only(ranger, frames, layout):
    """The partition search with the range classifier's scores alone."""
    return _labels(seg.segment_frames(None, "ranges", ranger, frames, layout, FPS), len(frames))


def _labels(segments, n):
    out = np.empty(n, dtype=object)
    for s in segments:
        out[s.first_frame - 1 : s.last_frame] = s.label
    return out


def score(pred, truth, bounds):
    change = np.flatnonzero(pred[1:] != pred[:-1]) + 1
    errs = [float(np.min(np.abs(change - b))) if change.size else float(len(pred)) for b in bounds]
    return float(np.mean(pred == truth)), errs


def sequences(ds, test_idx, frames, n_seq, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_seq):
        n = int(rng.integers(2, 6))
        picked, classes = [], set()
        for i in rng.permutation(test_idx):
            if ds.labels[i] not in classes:
                picked.append(i)
                classes.add(ds.labels[i])
            if len(picked) == n:
                break
        raw = [frames[ds.clip_ids[i]] for i in picked]
        truth = np.concatenate([[ds.labels[i]] * len(r) for i, r in zip(picked, raw, strict=True)])
        out.append((np.concatenate(raw), truth, np.cumsum([len(r) for r in raw])[:-1]))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--sequences", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--ranger-seeds",
        default="1,2",
        help="Further range-classifier seeds for the two-stage method (spread over seeds).",
    )
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "segment.json"))
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    con = mocapdb.connect(Path(tmp.name) / "seg.duckdb")
    ingest(con, [args.data])
    import_labels(con, Path(args.data) / "hdm05" / "labels.csv", source="hdm05")
    est = METHODS["improved"].build(args.seed)
    ranger = RangeClassifier(random_state=args.seed)
    reps = sorted(
        set(METHODS["improved"].representations(est))
        | set(METHODS["improved"].representations(ranger))
    )
    ds = load_dataset(con, reps, source="hdm05")
    train = np.flatnonzero(np.isin(ds.subjects, ["bd", "bk", "dg"]))
    fit = {}
    for name, m in (("model", est), ("range classifier", ranger)):
        t = time.perf_counter()
        m.fit(ds.subset(train), ds.labels[train], groups=ds.subjects[train])
        fit[name] = time.perf_counter() - t
        print(f"{name} fitted on {len(train)} training clips in {fit[name]:.1f} s", file=sys.stderr)
    test_idx = np.setdiff1d(np.arange(len(ds)), train)
    frames = load_frames(con, list(ds.clip_ids[test_idx]))
    layout = Layouts(con)["mm"]  # HDM05 skeletons share one layout
    model_reps = METHODS["improved"].representations(est)
    methods = {
        "windowed": lambda raw: windowed(est, raw, layout, model_reps),
        "ranges only": lambda raw: ranges_only(ranger, raw, layout),
        "two-stage": lambda raw: _labels(
            seg.segment_frames(est, "improved", ranger, raw, layout, FPS), len(raw)
        ),
    }
    results = []
    for set_name, seed in (("dev", 0), ("fresh", 1)):
        seqs = sequences(ds, test_idx, frames, args.sequences, seed)
        for name, run in methods.items():
            accs, errs, secs = [], [], []
            for raw, truth, bounds in seqs:
                t = time.perf_counter()
                pred = run(raw)
                secs.append(time.perf_counter() - t)
                a, e = score(pred, truth, bounds)
                accs.append(a)
                errs += e
            results.append(
                {
                    "set": set_name,
                    "method": name,
                    "frame_accuracy": float(np.mean(accs)),
                    "worst_sequence_accuracy": float(np.min(accs)),
                    "boundary_error_frames": float(np.mean(errs)),
                    "median_boundary_error_frames": float(np.median(errs)),
                    "seconds_per_sequence": float(np.mean(secs)),
                    "mean_frames": float(np.mean([len(s[0]) for s in seqs])),
                }
            )
            r = results[-1]
            print(f"{set_name} {name}: {r['frame_accuracy']:.1%}", file=sys.stderr)

    # The two-stage method's spread over range-classifier seeds (the model stays as it is).
    spread = {"dev": [], "fresh": []}
    for r in results:
        if r["method"] == "two-stage":
            spread[r["set"]].append(r["frame_accuracy"])
    for seed in [int(x) for x in args.ranger_seeds.split(",") if x.strip()]:
        other = RangeClassifier(random_state=seed)
        other.fit(ds.subset(train), ds.labels[train], groups=ds.subjects[train])
        for set_name, s in (("dev", 0), ("fresh", 1)):
            accs = []
            for raw, truth, bounds in sequences(ds, test_idx, frames, args.sequences, s):
                segs = seg.segment_frames(est, "improved", other, raw, layout, FPS)
                accs.append(score(_labels(segs, len(raw)), truth, bounds)[0])
            spread[set_name].append(float(np.mean(accs)))
    report = {
        "environment": environment(),
        "sequences_per_set": args.sequences,
        "fit_seconds": fit,
        "results": results,
        "two_stage_over_ranger_seeds": {
            "seeds": [args.seed] + [int(x) for x in args.ranger_seeds.split(",") if x.strip()],
            **spread,
        },
        "goal_frame_accuracy": 0.9,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2))
    print(f"\n{args.sequences} sequences per set of 2-5 held-out HDM05 clips (120 fps)")
    head = f"{'set':5s} {'method':12s} {'frame acc':>9s} {'worst':>6s} {'bound err':>9s}"
    print(head + f" {'median':>6s} {'s/seq':>6s}")
    for r in results:
        print(
            f"{r['set']:5s} {r['method']:12s} {r['frame_accuracy']:9.1%} "
            f"{r['worst_sequence_accuracy']:6.1%} {r['boundary_error_frames']:9.1f} "
            f"{r['median_boundary_error_frames']:6.1f} {r['seconds_per_sequence']:6.2f}"
        )
    for set_name, accs in spread.items():
        print(
            f"two-stage over {len(accs)} range-classifier seeds, {set_name}: "
            f"mean {np.mean(accs):.1%}, min {np.min(accs):.1%}, max {np.max(accs):.1%}"
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
