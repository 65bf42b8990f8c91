"""Retrieval benchmark on HDM05: each clip queried against all others (same class = relevant).

Compared in one run: the paper's string similarity (SRP, and MLM) at each level on the paper's
raw angles and on this project's representation (rotmat+heading+center), the improved
model's representation (pose + velocity histogram pyramids), 1-NN DTW distances
(aeon, 64 resampled points, 10% band) and cosine similarity over MiniRocket features. The
codebooks and MiniRocket are fitted on all HDM05 clips without labels (retrieval is
unsupervised), so no label reaches any ranking.

Also timed: `mocapdb run` on the whole shared corpus from an empty database, and a re-run
with nothing new.

Usage: python bench/retrieve.py [--data ../shared/data] [--out bench/results/retrieve.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers  # noqa: E402
from common import environment  # noqa: E402

import mocapdb  # noqa: E402
from mocapdb.kernels.similarity import similarity_matrix  # noqa: E402
from mocapdb.models.clips import (
    BODY_PARTS,  # noqa: E402
    as_clipset,  # noqa: E402
)
from mocapdb.models.codebook_encoder import CodebookEncoder, histograms, motion_strings  # noqa: E402
from mocapdb.pipeline.dataset import load_dataset  # noqa: E402
from mocapdb.pipeline.ingest import ingest  # noqa: E402
from mocapdb.pipeline.label_sets import import_labels  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def retrieval_scores(S: np.ndarray, labels: np.ndarray) -> dict:
    """P@1, P@5 and mAP of a (n, n) similarity matrix (higher = more similar); self excluded."""
    S = S.astype(float).copy()
    np.fill_diagonal(S, -np.inf)
    order = np.argsort(-S, axis=1, kind="stable")[:, :-1]  # drop self (ranked last)
    rel = labels[order] == labels[:, None]
    p1 = rel[:, 0].mean()
    p5 = rel[:, :5].mean()
    hits = np.cumsum(rel, axis=1)
    ranks = np.arange(1, rel.shape[1] + 1)
    ap = (rel * hits / ranks).sum(axis=1) / np.maximum(rel.sum(axis=1), 1)
    return {"p_at_1": float(p1), "p_at_5": float(p5), "map": float(ap.mean())}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--levels", default="8,9,10,11,12,13")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "retrieve.json"))
    args = ap.parse_args()
    levels = [int(x) for x in args.levels.split(",")]
    tmp = tempfile.TemporaryDirectory()
    con = mocapdb.connect(Path(tmp.name) / "r.duckdb")
    ingest(con, [args.data])
    import_labels(con, Path(args.data) / "hdm05" / "labels.csv", source="hdm05")
    reps = ["raw", "rotmat+heading+center", "rotmat+heading+vel4", peers.REPRESENTATION]
    ds = load_dataset(con, reps, source="hdm05")
    labels = np.asarray(ds.labels)
    n = len(labels)
    rows = []
    for rep in ("raw", "rotmat+heading+center"):
        enc = CodebookEncoder(rep, ("full",), depth=13, subsample=4, random_state=0)
        t = time.perf_counter()
        codes = enc.fit(as_clipset(ds)).transform(as_clipset(ds))["full"]
        fit_s = time.perf_counter() - t
        for level in levels:
            strings = motion_strings(codes, level, depth=13)
            t = time.perf_counter()
            res = similarity_matrix(strings)
            dt = time.perf_counter() - t
            for measure in ("srp", "mlm"):
                rows.append(
                    {
                        "method": f"strings {rep} L{level} {measure.upper()}",
                        **retrieval_scores(getattr(res, measure), labels),
                        "ms_per_query": dt / n * 1e3,
                        "codebook_fit_s": fit_s,
                    }
                )
        print(f"strings {rep}: done", file=sys.stderr, flush=True)

    # The improved model's representation: pose and velocity codeword-histogram pyramids of
    # three seeded part-codebook sets (its defaults), compared by the Hellinger affinity
    # (cosine of square-rooted histograms) or the chi-square distance.
    t = time.perf_counter()
    blocks = []
    for seed in (0, 1, 2):
        for rep in ("rotmat+heading+center", "rotmat+heading+vel4"):
            enc = CodebookEncoder(rep, BODY_PARTS, depth=7, subsample=4, random_state=seed)
            codes = enc.fit(as_clipset(ds)).transform(as_clipset(ds))
            blocks += [histograms(codes, BODY_PARTS, L, depth=7) for L in (3, 4, 5, 6, 7)]
    H = np.hstack(blocks)
    fit_s = time.perf_counter() - t
    t = time.perf_counter()
    R = np.sqrt(H)
    R /= np.linalg.norm(R, axis=1, keepdims=True)
    S = R @ R.T
    dt = time.perf_counter() - t
    rows.append(
        {
            "method": "improved model's histograms, Hellinger",
            **retrieval_scores(S, labels),
            "ms_per_query": dt / n * 1e3,
            "codebook_fit_s": fit_s,
        }
    )
    from sklearn.metrics.pairwise import additive_chi2_kernel

    t = time.perf_counter()
    S = additive_chi2_kernel(H, H)
    dt = time.perf_counter() - t
    rows.append(
        {
            "method": "improved model's histograms, chi-square",
            **retrieval_scores(S, labels),
            "ms_per_query": dt / n * 1e3,
            "codebook_fit_s": fit_s,
        }
    )
    print("histograms: done", file=sys.stderr, flush=True)

    from aeon.distances import dtw_pairwise_distance
    from aeon.transformations.collection.convolution_based import MiniRocket

    X = peers.resample(ds.features[peers.REPRESENTATION], peers.DTW_LENGTH).astype(np.float64)
    dtw_pairwise_distance(X[:3], window=peers.DTW_WINDOW)  # numba warm-up, not timed
    t = time.perf_counter()
    D = dtw_pairwise_distance(X, window=peers.DTW_WINDOW)
    dt = time.perf_counter() - t
    rows.append(
        {"method": "1-NN DTW", **retrieval_scores(-D, labels), "ms_per_query": dt / n * 1e3}
    )
    print("dtw: done", file=sys.stderr, flush=True)
    Xr = peers.resample(ds.features[peers.REPRESENTATION], peers.ROCKET_LENGTH)
    mr = MiniRocket(random_state=0, n_jobs=1)
    mr.fit(Xr[:4])  # warm-up
    t = time.perf_counter()
    F = np.asarray(mr.fit_transform(Xr), float)
    F /= np.linalg.norm(F, axis=1, keepdims=True) + 1e-12
    C = F @ F.T
    dt = time.perf_counter() - t
    rows.append(
        {"method": "MiniRocket cosine", **retrieval_scores(C, labels), "ms_per_query": dt / n * 1e3}
    )

    # The job on the whole corpus, from an empty database, then with nothing new.
    job = {}
    with tempfile.TemporaryDirectory() as d:
        cmd = [
            sys.executable,
            "-m",
            "mocapdb",
            "run",
            args.data,
            "--db",
            f"{d}/j.duckdb",
            "--model",
            "hdm05",
            "--labels",
            str(Path(args.data) / "hdm05" / "labels.csv"),
            "--labels-source",
            "hdm05",
            "-q",
        ]
        for key in ("fresh_s", "rerun_s"):
            t = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            job[key] = time.perf_counter() - t

    best = {
        k: max(
            rows,
            key=lambda r: (
                r["map"] if k == "all" else (r["map"] if r["method"].startswith(k) else -1)
            ),
        )
        for k in ("strings", "improved", "1-NN DTW", "MiniRocket", "all")
    }
    report = {"environment": environment(), "n_clips": n, "results": rows, "best": best, "job": job}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2))
    print(f"\nHDM05 retrieval, {n} clips, each against all others")
    print(f"{'method':44s} {'P@1':>6s} {'P@5':>6s} {'mAP':>6s} {'ms/query':>9s}")
    for r in rows:
        print(
            f"{r['method']:44s} {r['p_at_1']:6.1%} {r['p_at_5']:6.1%} {r['map']:6.1%} "
            f"{r['ms_per_query']:9.2f}"
        )
    print(
        f"\nmocapdb run on the whole corpus: fresh {job['fresh_s']:.1f} s, "
        f"re-run {job['rerun_s']:.1f} s"
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
