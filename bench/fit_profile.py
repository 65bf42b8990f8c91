"""Where the improved model's fit + predict time goes, beside MiniRocket's, on HDM05
cross-subject folds (the fit-time goal of issue 12: the model's fit + predict no slower
than MiniRocket's).

Each stage is the exclusive time of the functions that make it, timed by wrapping them
where the model calls them (no profiler: its per-call cost would distort the many small
numpy calls of the descent); "other" is the rest of the fit or the prediction. The stages
do not nest.

- ``tsvq fit``: every codebook tree (3 sets x pose and velocity x 5 parts, per view);
- ``tsvq encode``: greedy descent of the training clips (fit) and of the test clips and
  their trims (predict);
- ``model selection``: the inner cross-validation over level sets, gamma and C;
- ``open-set simulation``: the leave-one-class-out simulation and the out-of-fold margins;
- ``motion strings``: the suffix-array similarity of the string term.

Usage: python bench/fit_profile.py [--data ../shared/data] [--seeds 0,1,2]
       [--out bench/results/fit_profile.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before pydivsufsort loads (see mocapdb/cli.py)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers  # noqa: E402
from common import environment, hdm05_dataset, write_json  # noqa: E402

import mocapdb.models.codebook_encoder as codebook_encoder  # noqa: E402
import mocapdb.models.improved as improved  # noqa: E402
import mocapdb.models.string_term as string_term  # noqa: E402
from mocapdb.models.protocols import folds  # noqa: E402
from mocapdb.models.registry import METHODS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# stage -> (module, name) of the functions it is made of, as the model calls them.
STAGES = {
    "tsvq fit": [(codebook_encoder, "fit_tsvq")],
    "tsvq encode": [(codebook_encoder, "encode_greedy")],
    "model selection": [(improved, "select_svm")],
    "open-set simulation": [(improved, "simulate_open_set")],
    "motion strings": [(string_term, "similarity_matrix")],
}
SPENT: dict[str, float] = defaultdict(float)  # stage -> seconds, for the phase being timed


def _timed(stage, fn):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            SPENT[stage] += time.perf_counter() - t

    return wrapper


def _instrument():
    for stage, places in STAGES.items():
        for module, name in places:
            setattr(module, name, _timed(stage, getattr(module, name)))


def _phase(fn, *args, **kwargs):
    """(what ``fn(*args, **kwargs)`` returns, its seconds, {stage: seconds, 'other': rest})."""
    SPENT.clear()
    t = time.perf_counter()
    out = fn(*args, **kwargs)
    total = time.perf_counter() - t
    stages = {s: SPENT.get(s, 0.0) for s in STAGES}
    stages["other"] = total - sum(stages.values())
    return out, total, stages


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "fit_profile.json"))
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]

    kind = METHODS["improved"]
    ds = hdm05_dataset(args.data, {*kind.representations(kind.build()), peers.REPRESENTATION})
    peers.warm_up("minirocket")
    _instrument()

    runs = []
    for seed in seeds:
        (fold,) = folds("xsub", ds.labels, ds.subjects, random_state=seed)
        train, test = ds.subset(fold.train), ds.subset(fold.test)
        est = kind.build(seed)
        _, fit_s, fit_stages = _phase(est.fit, train, train.labels, groups=train.subjects)
        pred, pred_s, pred_stages = _phase(kind.predict, est, test)
        series = ds.features[peers.REPRESENTATION]
        mr_pred, mr_fit, mr_predict = peers.minirocket(
            [series[i] for i in fold.train],
            train.labels,
            [series[i] for i in fold.test],
            random_state=seed,
        )
        runs.append(
            {
                "seed": seed,
                "improved": {
                    "fit_s": fit_s,
                    "predict_s": pred_s,
                    "accuracy": float(np.mean(pred.best == test.labels)),
                    "fit_stages": fit_stages,
                    "predict_stages": pred_stages,
                },
                "minirocket": {
                    "fit_s": mr_fit,
                    "predict_s": mr_predict,
                    "accuracy": float(np.mean(mr_pred == test.labels)),
                },
            }
        )
        print(f"seed {seed} done", file=sys.stderr, flush=True)
    report = {"environment": environment(), "seeds": seeds, "runs": runs}
    print_report(report)
    write_json(args.out, report)


def print_report(report):
    runs = report["runs"]

    def med(get):
        return float(np.median([get(r) for r in runs]))

    print(f"HDM05 cross-subject, median over seeds {report['seeds']} (seconds)")
    print(f"{'stage':<22}{'fit':>8}{'predict':>9}{'total':>8}{'share':>7}")
    total = med(lambda r: r["improved"]["fit_s"] + r["improved"]["predict_s"])
    for stage in [*STAGES, "other"]:
        f = med(lambda r, s=stage: r["improved"]["fit_stages"][s])
        p = med(lambda r, s=stage: r["improved"]["predict_stages"][s])
        print(f"{stage:<22}{f:8.2f}{p:9.2f}{f + p:8.2f}{(f + p) / total:7.0%}")
    fit, pred = med(lambda r: r["improved"]["fit_s"]), med(lambda r: r["improved"]["predict_s"])
    print(f"{'improved':<22}{fit:8.2f}{pred:9.2f}{total:8.2f}")
    mr_fit, mr_pred = (
        med(lambda r: r["minirocket"]["fit_s"]),
        med(lambda r: r["minirocket"]["predict_s"]),
    )
    mr_total = med(lambda r: r["minirocket"]["fit_s"] + r["minirocket"]["predict_s"])
    print(f"{'minirocket':<22}{mr_fit:8.2f}{mr_pred:9.2f}{mr_total:8.2f}")
    ratio = med(
        lambda r: (
            (r["improved"]["fit_s"] + r["improved"]["predict_s"])
            / (r["minirocket"]["fit_s"] + r["minirocket"]["predict_s"])
        )
    )
    accs = [(r["improved"]["accuracy"], r["minirocket"]["accuracy"]) for r in runs]
    print(f"improved / minirocket: {ratio:.2f}x (median of the seeds' ratios); accuracy {accs}")


if __name__ == "__main__":
    main()
