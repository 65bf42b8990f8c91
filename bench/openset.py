"""Open-set benchmark: saying "unknown" for a class a model never saw, beside the peers.

Folds (``mocapdb evaluate --protocol openset``): for each HDM05 class in turn, every model is
trained on the training actors' clips (bd, bk, dg) of the *other* classes and tested on every
clip of the test actors (mm, tr); the held-out class's clips are the unknowns. Per held-out
class and overall (mean over classes; pooled over all folds' test clips as well):

- AUROC of the novelty score, known against unknown clips (threshold-free);
- at the threshold the method stored, fitted on its training clips only: known-class
  accuracy (a known clip counts only if it is accepted *and* labelled right) and the share
  of unknown clips rejected.

Methods, in one run on the same folds:

- ``default``: the improved model as ``mocapdb train`` fits it (:mod:`mocapdb.models.open_set`:
  novelty from the nearest training clip's Hellinger distance, the SVM margin and the kernel
  density, of the per-bone view and of the portable one summed, with a motion-string term;
  threshold from a leave-one-class-out simulation on the training clips);
- ``default-one-view``: the same fitted model judged by its per-bone view alone (its rule
  before the second view joined it; labels, trims and fit are the default's, so the row
  costs one more encoding of the test clips and no fit);
- ``default-rotmat``: the same model on per-bone ``rotmat+heading`` with codebooks on every
  4th frame (today's default: the row measures a different default, e.g. the portable one of
  commit e2ea67a, beside it; ``--no-rotmat`` skips it);
- ``minirocket-msp``: MiniRocket features (aeon, 10,000 kernels, clips resampled to 128
  points, ``rotmat+heading``; see ``bench/peers.py``), standardised, multinomial logistic
  regression; novelty = 1 - the maximum softmax probability;
- ``minirocket-nn``: the same standardised features, label and novelty from the nearest
  training clip (cosine distance).

The peers' thresholds follow the default model's rule: the ``1 - reject_rate`` quantile of
the novelty of out-of-fold known clips, with one training actor held out at a time. A second
table gives every method's known accuracy and unknown rejection at the thresholds the other
reject rates of :data:`mocapdb.models.open_set.REPORTED_RATES` would have stored (each still
fitted on the training clips only): the trade-off, not a choice made on the test actors.

Usage: python bench/openset.py [--data ../shared/data] [--seeds 0] [--classes A,B]
       [--out bench/results/openset.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before pydivsufsort loads (see mocapdb/cli.py)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers  # noqa: E402
from common import environment  # noqa: E402

import mocapdb  # noqa: E402
from mocapdb.models.open_set import REPORTED_RATES, auroc  # noqa: E402
from mocapdb.models.protocols import folds  # noqa: E402
from mocapdb.models.registry import METHODS, UNKNOWN  # noqa: E402
from mocapdb.pipeline.dataset import load_dataset  # noqa: E402
from mocapdb.pipeline.evaluate import check_no_leak, fit_predict_fold  # noqa: E402
from mocapdb.pipeline.ingest import ingest  # noqa: E402
from mocapdb.pipeline.label_sets import import_labels  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REJECT_RATE = 0.05  # the default model's reject_rate, used for the peers' thresholds too
METHOD_ORDER = (
    "default",
    "default-one-view",
    "default-rotmat",
    "minirocket-msp",
    "minirocket-nn",
)
# The per-bone representation (today's default), measured beside the registry's default.
ROTMAT = "rotmat+heading"
ROTMAT_SUBSAMPLE = 4  # and its codebooks on every 4th training frame


def log(msg):
    print(msg, file=sys.stderr, flush=True)


# -- the peers ------------------------------------------------------------------------------


def _rocket_features(train_series, test_series, seed):
    """Standardised MiniRocket features of the training and test clips (fitted on train)."""
    from aeon.transformations.collection.convolution_based import MiniRocket
    from sklearn.preprocessing import StandardScaler

    X_tr = peers.resample(train_series, peers.ROCKET_LENGTH)
    X_te = peers.resample(test_series, peers.ROCKET_LENGTH)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rocket = MiniRocket(n_jobs=1, random_state=seed).fit(X_tr)
        F_tr, F_te = rocket.transform(X_tr), rocket.transform(X_te)
    scaler = StandardScaler().fit(F_tr)
    return scaler.transform(F_tr), scaler.transform(F_te)


def _msp(F_tr, y_tr, F_te):
    """(labels, novelty = 1 - max softmax probability) of a logistic regression."""
    from sklearn.linear_model import LogisticRegression

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lr = LogisticRegression(max_iter=500).fit(F_tr, y_tr)
    P = lr.predict_proba(F_te)
    return lr.classes_[P.argmax(axis=1)], 1.0 - P.max(axis=1)


def _nn(F_tr, y_tr, F_te):
    """(labels, novelty = cosine distance) of the nearest training clip."""
    U_tr = F_tr / np.maximum(np.linalg.norm(F_tr, axis=1, keepdims=True), 1e-12)
    U_te = F_te / np.maximum(np.linalg.norm(F_te, axis=1, keepdims=True), 1e-12)
    S = U_te @ U_tr.T
    j = S.argmax(axis=1)
    return np.asarray(y_tr)[j], 1.0 - S[np.arange(len(j)), j]


PEERS = {"minirocket-msp": _msp, "minirocket-nn": _nn}


def peer_fold(train_series, y_tr, groups, test_series, seed):
    """Every peer on one fold: {name: (decisions, best labels, novelty, threshold)} and the
    seconds each took (the MiniRocket transform is shared, its time added to each)."""
    y_tr = np.asarray(y_tr)
    t = time.perf_counter()
    F_tr, F_te = _rocket_features(train_series, test_series, seed)
    shared = time.perf_counter() - t
    out, seconds = {}, {}
    for name, peer in PEERS.items():
        t = time.perf_counter()
        # Threshold from out-of-fold known clips: one training actor held out at a time (the
        # features are the fold's, fitted on all its training clips, as our codebooks are).
        oof = []
        for g in np.unique(groups):
            held = groups == g
            if len(np.unique(y_tr[~held])) < 2:
                continue
            oof.append(peer(F_tr[~held], y_tr[~held], F_tr[held])[1])
        oof = np.concatenate(oof)
        threshold = float(np.quantile(oof, 1 - REJECT_RATE))
        best, novelty = peer(F_tr, y_tr, F_te)
        decision = np.where(novelty > threshold, UNKNOWN, best).astype(object)
        sweep = {f"{r:g}": float(np.quantile(oof, 1 - r)) for r in REPORTED_RATES}
        out[name] = (decision, best, novelty, threshold, sweep)
        seconds[name] = shared + time.perf_counter() - t
    return out, seconds


# -- the run ----------------------------------------------------------------------------------


def rotmat_row(train, test, seed, fold):
    """``default-rotmat``: the model on per-bone ``rotmat+heading`` (codebooks on every 4th
    frame), fitted as ``fit_predict_fold`` fits the default."""
    kind = METHODS["improved"]
    est = kind.build(seed, ROTMAT).set_params(subsample=ROTMAT_SUBSAMPLE)
    t = time.perf_counter()
    est.fit(train, train.labels, groups=train.subjects)
    check_no_leak(est, test.clip_ids)
    a = kind.predict(est, test)
    seconds = time.perf_counter() - t
    return fold_row(
        "default-rotmat",
        seed,
        fold,
        test.labels,
        a.labels,
        a.best,
        a.novelty,
        est.threshold_,
        seconds,
        est.open_rule.known_quantiles_,
    )


def one_view_row(est, test, best, seed, fold):
    """``default-one-view``: the decisions of ``est``'s per-bone rule on the whole clips
    (their novelty shifted onto ``est.threshold_``, which changes no decision), the clips
    named as the default names them (``best``)."""
    t = time.perf_counter()
    novelty = est.assess(test).novelty
    shift = est.threshold_ - est.novelty_.threshold_
    decision = np.where(novelty > est.threshold_, UNKNOWN, best).astype(object)
    sweep = {r: q + shift for r, q in est.novelty_.known_quantiles_.items()}
    seconds = time.perf_counter() - t
    return fold_row(
        "default-one-view",
        seed,
        fold,
        test.labels,
        decision,
        best,
        novelty,
        est.threshold_,
        seconds,
        sweep,
    )


def fold_row(name, seed, fold, truth, decision, best, novelty, threshold, seconds, sweep):
    """One method on one fold; ``sweep`` maps other reject rates to the thresholds the same
    rule would have stored with them (fitted on the training clips, as ``threshold``)."""
    unknown = truth == fold.unknown
    novelty = np.asarray(novelty, float)

    def at(thr):
        d = np.where(novelty > thr, UNKNOWN, best).astype(object)
        return (d[~unknown] == truth[~unknown]).tolist(), (d[unknown] == UNKNOWN).tolist()

    return {
        "_sweep": {r: at(thr) for r, thr in sweep.items()},
        "method": name,
        "seed": seed,
        "held_out": fold.unknown,
        "auroc": auroc(novelty, unknown),
        "known_accuracy": float(np.mean(decision[~unknown] == truth[~unknown])),
        "known_closed_accuracy": float(np.mean(best[~unknown] == truth[~unknown])),
        "unknown_rejected": float(np.mean(decision[unknown] == UNKNOWN)),
        "threshold": threshold,
        "seconds": seconds,
        "_novelty": np.asarray(novelty, float).tolist(),
        "_unknown": unknown.tolist(),
        "_known_right": (decision[~unknown] == truth[~unknown]).tolist(),
        "_unknown_rejected": (decision[unknown] == UNKNOWN).tolist(),
    }


def summarise(rows, seeds):
    results = []
    for name in [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]:
        mine = [r for r in rows if r["method"] == name]
        classes = sorted({r["held_out"] for r in mine})
        per_class = []
        for c in classes:
            rc = [r for r in mine if r["held_out"] == c]
            per_class.append(
                {
                    "held_out": c,
                    **{
                        k: float(np.mean([r[k] for r in rc]))
                        for k in ("auroc", "known_accuracy", "known_closed_accuracy")
                    },
                    "unknown_rejected": float(np.mean([r["unknown_rejected"] for r in rc])),
                }
            )
        by_seed = [[r for r in mine if r["seed"] == s] for s in seeds]

        def pooled(key, by_seed=by_seed):
            return float(np.mean([np.mean(sum((r[key] for r in rs), [])) for rs in by_seed]))

        results.append(
            {
                "method": name,
                "auroc": float(np.mean([e["auroc"] for e in per_class])),
                "auroc_min": float(np.min([e["auroc"] for e in per_class])),
                "auroc_pooled": float(
                    np.mean(
                        [
                            auroc(
                                sum((r["_novelty"] for r in rs), []),
                                sum((r["_unknown"] for r in rs), []),
                            )
                            for rs in by_seed
                        ]
                    )
                ),
                "known_accuracy": pooled("_known_right"),
                "unknown_rejected": pooled("_unknown_rejected"),
                "seconds": float(np.sum([r["seconds"] for r in mine]) / len(seeds)),
                # Pooled known accuracy and unknown rejection at the thresholds other
                # reject rates would have stored (the same training-only rule).
                "sweep": {
                    rate: {
                        "known_accuracy": float(
                            np.mean(sum((r["_sweep"][rate][0] for r in mine), []))
                        ),
                        "unknown_rejected": float(
                            np.mean(sum((r["_sweep"][rate][1] for r in mine), []))
                        ),
                    }
                    for rate in mine[0]["_sweep"]
                },
                "per_class": per_class,
            }
        )
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--classes", help="comma-separated held-out classes (default: every one)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "openset.json"))
    ap.add_argument("--no-rotmat", action="store_true", help="skip default-rotmat")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    t_start = time.perf_counter()
    tmp = tempfile.TemporaryDirectory()
    con = mocapdb.connect(Path(tmp.name) / "bench.duckdb")
    ingest(con, [args.data])
    import_labels(con, Path(args.data) / "hdm05" / "labels.csv", source="hdm05")
    kind = METHODS["improved"]
    extra = [] if args.no_rotmat else kind.representations(kind.build(0, ROTMAT))
    reps = sorted({*kind.representations(kind.build()), *extra, peers.REPRESENTATION})
    ds = load_dataset(con, reps, source="hdm05")
    warm = peers.warm_up("minirocket")
    rows = []
    for seed in seeds:
        for fold in folds("openset", ds.labels, ds.subjects, random_state=seed):
            if args.classes and fold.unknown not in args.classes.split(","):
                continue
            train, test = ds.subset(fold.train), ds.subset(fold.test)
            fitted = fit_predict_fold("improved", train, test, seed, "openset", answer=True)
            a = fitted.answer
            rows.append(
                fold_row(
                    "default",
                    seed,
                    fold,
                    test.labels,
                    a.labels,
                    a.best,
                    a.novelty,
                    fitted.estimator.threshold_,
                    fitted.fit_s + fitted.predict_s,
                    fitted.estimator.open_rule.known_quantiles_,
                )
            )
            rows.append(one_view_row(fitted.estimator, test, a.best, seed, fold))
            if not args.no_rotmat:
                rows.append(rotmat_row(train, test, seed, fold))
            series = ds.features[peers.REPRESENTATION]
            out, seconds = peer_fold(
                [series[i] for i in fold.train],
                train.labels,
                train.subjects,
                [series[i] for i in fold.test],
                seed,
            )
            for name, (decision, best, novelty, threshold, sweep) in out.items():
                rows.append(
                    fold_row(
                        name,
                        seed,
                        fold,
                        test.labels,
                        decision,
                        best,
                        novelty,
                        threshold,
                        seconds[name],
                        sweep,
                    )
                )
            done = {
                r["method"]: r["auroc"]
                for r in rows
                if r["held_out"] == fold.unknown and r["seed"] == seed
            }
            log(
                f"seed {seed} held out {fold.unknown}: AUROC "
                + ", ".join(f"{k} {v:.3f}" for k, v in done.items())
                + f" ({time.perf_counter() - t_start:.0f} s so far)"
            )
    report = {
        "environment": environment(),
        "seeds": seeds,
        "reject_rate": REJECT_RATE,
        "minirocket_warm_up_s": warm,
        "n_clips": len(ds),
        "results": summarise(rows, seeds),
        "folds": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows],
        "total_seconds": time.perf_counter() - t_start,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2))
    print_report(report)
    print(f"wrote {args.out}")


def print_report(report):
    results = report["results"]
    classes = [e["held_out"] for e in results[0]["per_class"]]
    names = [r["method"] for r in results]
    print(f"\nHDM05 open set: each class held out of training in turn (seeds {report['seeds']})")
    print("AUROC, known vs unknown")
    print(f"{'held-out class':28s} " + " ".join(f"{n:>15s}" for n in names))
    for k, c in enumerate(classes):
        print(f"{c[:28]:28s} " + " ".join(f"{r['per_class'][k]['auroc']:15.3f}" for r in results))
    for label, key in (("mean", "auroc"), ("min", "auroc_min"), ("pooled", "auroc_pooled")):
        print(f"{label:28s} " + " ".join(f"{r[key]:15.3f}" for r in results))
    print("\nat the stored threshold (pooled over the folds)")
    print(f"{'method':16s} {'known acc':>9s} {'unknown rejected':>16s} {'seconds':>8s}")
    for r in results:
        print(
            f"{r['method']:16s} {r['known_accuracy']:9.1%} {r['unknown_rejected']:16.1%} "
            f"{r['seconds']:8.1f}"
        )
    print("\nknown accuracy / unknown rejected at the thresholds other reject rates store")
    rates = list(results[0]["sweep"])
    print(f"{'method':16s} " + " ".join(f"{'rate ' + r:>13s}" for r in rates))
    for r in results:
        cells = [
            f"{r['sweep'][k]['known_accuracy']:6.1%}/{r['sweep'][k]['unknown_rejected']:6.1%}"
            for k in rates
        ]
        print(f"{r['method']:16s} " + " ".join(f"{c:>13s}" for c in cells))
    print(f"\ntotal {report['total_seconds']:.0f} s")


if __name__ == "__main__":
    main()
