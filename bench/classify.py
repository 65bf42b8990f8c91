"""Classification benchmark: the paper's Methods A-D (every level), the improved model and the
peers a user would pick instead (aeon MiniRocket, MultiRocket, 1-NN DTW), on the same folds,
in one run.

Protocols: HDM05 cross-subject (train bd, bk, dg; test mm, tr), HDM05 leave-one-subject-out,
HDM05 5-fold CV, and 5-fold CV on the 36 CMU clips of the paper's list (three of its six
classes have fewer than 5 clips: each class is dealt round-robin over the folds, so a class
of n < 5 clips is tested in n folds and trained on in all others; see
mocapdb.models.protocols.stratified_folds).

``improved`` is the product's answer (each clip judged on its most class-like trimmed
range, with the open-set score); ``improved-whole`` the same fit's whole-clip ``predict``.
``improved-rotmat`` is the model on per-bone ``rotmat+heading`` with codebooks on every 4th
frame (today's default), fitted in the same run so that a different default (e.g. the
portable one of commit e2ea67a) is measured beside it (``--no-rotmat`` skips it).

Seeds: where a seed matters (fold assignment of cv5, TSVQ initialisation, ROCKET kernels),
``--seeds`` runs repeat and the table gives mean ± std; DTW is deterministic given the folds.

Usage: python bench/classify.py [--data ../shared/data] [--seeds 0,1,2]
       [--protocols hdm05-xsub,hdm05-loso,hdm05-cv5,cmu-cv5] [--peers minirocket,...]
       [--no-rotmat] [--out bench/results/classify.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before pydivsufsort loads (see mocapdb/cli.py)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers  # noqa: E402

import mocapdb  # noqa: E402
from mocapdb.kernels.similarity import similarity_matrix  # noqa: E402
from mocapdb.models.codebook_encoder import motion_strings  # noqa: E402
from mocapdb.models.protocols import folds  # noqa: E402
from mocapdb.models.registry import METHODS  # noqa: E402
from mocapdb.pipeline.dataset import load_dataset  # noqa: E402
from mocapdb.pipeline.evaluate import check_no_leak, fit_predict_fold  # noqa: E402
from mocapdb.pipeline.ingest import ingest  # noqa: E402
from mocapdb.pipeline.label_sets import import_labels  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# The per-bone representation (today's default), measured beside the registry's default.
ROTMAT = "rotmat+heading"
ROTMAT_SUBSAMPLE = 4  # and its codebooks on every 4th training frame
PROTOCOLS = {  # name: (label source, protocol)
    "hdm05-xsub": ("hdm05", "xsub"),
    "hdm05-loso": ("hdm05", "loso"),
    "hdm05-cv5": ("hdm05", "cv5"),
    "cmu-cv5": ("cmu", "cv5"),
}


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def string_pair_cost(suite, train, test) -> dict:
    """µs per string pair of Method A's comparison at level 13 on these clips."""
    enc = suite.encoder_
    s_train = motion_strings(enc.transform(train)["full"], 13, depth=enc.depths_["full"])
    s_test = motion_strings(enc.transform(test)["full"], 13, depth=enc.depths_["full"])
    t = time.perf_counter()
    similarity_matrix(s_test, s_train)
    dt = time.perf_counter() - t
    pairs = len(s_test) * len(s_train)
    return {
        "pairs": pairs,
        "us_per_pair": dt / pairs * 1e6,
        "mean_length": float(np.mean([len(s) for s in s_train + s_test])),
    }


def fit_rotmat(train, test, seed, protocol):
    """The improved model on :data:`ROTMAT` as ``fit_predict_fold`` fits the default: (the
    product's best labels, fit seconds, predict seconds)."""
    kind = METHODS["improved"]
    est = kind.build(seed, ROTMAT).set_params(subsample=ROTMAT_SUBSAMPLE)
    groups = train.subjects if protocol in ("xsub", "loso", "openset") else None
    t0 = time.perf_counter()
    est.fit(train, train.labels, groups=groups)
    t1 = time.perf_counter()
    check_no_leak(est, test.clip_ids)
    best = kind.predict(est, test).best
    return best, t1 - t0, time.perf_counter() - t1


def run_fold(ds, fold, protocol, seed, peer_names, with_rotmat, acc):
    train, test = ds.subset(fold.train), ds.subset(fold.test)
    rows = {}
    if with_rotmat:
        rows["improved-rotmat"] = fit_rotmat(train, test, seed, protocol)
    for method in ("D", "improved"):
        fitted = fit_predict_fold(method, train, test, seed, protocol)
        if method == "D":
            acc.setdefault("_pairs", []).append(string_pair_cost(fitted.estimator, train, test))
        for name, p in fitted.predictions.items():
            rows[name] = (p, fitted.fit_s, fitted.predict_s)
        if method == "improved":
            # The classifier alone: whole clips, no trims, no open-set scoring (what
            # `predict` answers; the product's labels above add both).
            t = time.perf_counter()
            p = fitted.estimator.predict(test)
            rows["improved-whole"] = (p, fitted.fit_s, time.perf_counter() - t)
    for name in peer_names:
        series = ds.features[peers.REPRESENTATION]
        p, fit_s, pred_s = peers.PEERS[name](
            [series[i] for i in fold.train],
            train.labels,
            [series[i] for i in fold.test],
            random_state=seed,
        )
        rows[name] = (p, fit_s, pred_s)
    for name, (p, fit_s, pred_s) in rows.items():
        a = acc.setdefault(name, {}).setdefault(
            seed, {"truth": [], "pred": [], "fit": 0.0, "predict": 0.0}
        )
        a["truth"] += list(test.labels)
        a["pred"] += list(p)
        a["fit"] += fit_s
        a["predict"] += pred_s


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--protocols", default=",".join(PROTOCOLS))
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--peers", default=",".join(peers.PEERS), help="comma-separated peers to run")
    ap.add_argument("--no-rotmat", action="store_true", help="skip improved-rotmat")
    ap.add_argument(
        "--dtw-seeds",
        type=int,
        default=1,
        help="seeds to run DTW on (it is deterministic given the folds)",
    )
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "classify.json"))
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    t_start = time.perf_counter()

    tmp = tempfile.TemporaryDirectory()
    con = mocapdb.connect(Path(tmp.name) / "bench.duckdb")
    ingest(con, [args.data])
    import_labels(con, Path(args.data) / "hdm05" / "labels.csv", source="hdm05")
    import_labels(
        con, Path(args.data) / "cmu" / "labels.csv", label_column="category", source="cmu"
    )
    reps = sorted(
        {
            *METHODS["D"].representations(METHODS["D"].build()),
            *METHODS["improved"].representations(METHODS["improved"].build()),
            *METHODS["improved"].representations(METHODS["improved"].build(0, ROTMAT)),
            peers.REPRESENTATION,
        }
    )
    chosen = [] if args.no_peers else [p for p in args.peers.split(",") if p]
    unknown_peers = set(chosen) - set(peers.PEERS)
    if unknown_peers:
        ap.error(f"--peers: no peer {sorted(unknown_peers)} (choose from {list(peers.PEERS)})")
    warm = {p: peers.warm_up(p) for p in chosen}
    report = {"seeds": seeds, "peer_warm_up_s": warm, "protocols": {}}
    for pname in args.protocols.split(","):
        source, protocol = PROTOCOLS[pname]
        ds = load_dataset(con, reps, source=source)
        acc: dict = {}
        for k, seed in enumerate(seeds):
            fs = folds(protocol, ds.labels, ds.subjects, random_state=seed)
            for fold in fs:
                names = [p for p in chosen if p != "dtw-1nn" or k < args.dtw_seeds]
                run_fold(ds, fold, protocol, seed, names, not args.no_rotmat, acc)
            log(
                f"{pname} seed {seed}: {len(fs)} folds done "
                f"({time.perf_counter() - t_start:.0f} s so far)"
            )
        pairs = acc.pop("_pairs")
        results = []
        for name, by_seed in acc.items():
            accs = [
                float(np.mean(np.array(v["truth"]) == np.array(v["pred"])))
                for v in by_seed.values()
            ]
            results.append(
                {
                    "method": name,
                    "accuracy": float(np.mean(accs)),
                    "std": float(np.std(accs)),
                    "per_seed": accs,
                    "n_seeds": len(accs),
                    "n_test": len(next(iter(by_seed.values()))["truth"]),
                    "fit_s": float(np.mean([v["fit"] for v in by_seed.values()])),
                    "predict_s": float(np.mean([v["predict"] for v in by_seed.values()])),
                    # Fit + predict seconds of each seed (its folds summed), and their median.
                    "seconds_per_seed": [v["fit"] + v["predict"] for v in by_seed.values()],
                    "seconds_median": float(
                        np.median([v["fit"] + v["predict"] for v in by_seed.values()])
                    ),
                }
            )
        report["protocols"][pname] = {
            "n_clips": len(ds),
            "n_classes": len(set(ds.labels)),
            "results": results,
            "string_pairs": {
                "us_per_pair_median": float(np.median([p["us_per_pair"] for p in pairs])),
                "mean_length": float(np.mean([p["mean_length"] for p in pairs])),
                "pairs": int(sum(p["pairs"] for p in pairs)),
            },
        }
    report["total_seconds"] = time.perf_counter() - t_start
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2))
    print_report(report)
    print(f"wrote {args.out}")


def print_report(report):
    order = [
        "improved",
        "improved-whole",
        "improved-rotmat",
        "minirocket",
        "multirocket",
        "dtw-1nn",
        "D",
        "C",
        "A-SL12",
        "A-SL13",
        "A-ML12",
        "A-ML13",
        "B-PL04",
        "B-PL06",
    ]
    for pname, p in report["protocols"].items():
        print(
            f"\n{pname}: {p['n_clips']} clips, {p['n_classes']} classes; string comparison "
            f"{p['string_pairs']['us_per_pair_median']:.1f} µs per pair (level 13, mean "
            f"length {p['string_pairs']['mean_length']:.0f})"
        )
        print(
            f"{'method':12s} {'accuracy':>9s} {'± std':>7s} {'seeds':>5s} {'fit s':>8s} "
            f"{'predict s':>9s}"
        )
        rows = sorted(
            p["results"],
            key=lambda r: (order.index(r["method"]) if r["method"] in order else 99, r["method"]),
        )
        for r in rows:
            print(
                f"{r['method']:12s} {r['accuracy']:9.1%} {r['std']:7.1%} {r['n_seeds']:5d} "
                f"{r['fit_s']:8.1f} {r['predict_s']:9.1f}"
            )
        ref = {r["method"]: r["seconds_median"] for r in p["results"]}.get("minirocket")
        if ref:
            print("fit + predict, median over seeds, against MiniRocket's in the same run:")
            for r in rows:
                t = r["seconds_median"]
                print(f"  {r['method']:14s} {t:7.1f} s  {t / ref:5.2f}x")
    print(f"\ntotal {report['total_seconds']:.0f} s")


if __name__ == "__main__":
    main()
