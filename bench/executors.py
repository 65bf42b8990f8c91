"""Segmentation through the executor seam: serial, local processes, and a Dask LocalCluster,
side by side in one run on the same clips (the 32 CMU clips over 10 s), same rows checked.

    python bench/executors.py [--workers 2] [--reps 1]

Prints a table, writes bench/results/executors.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import environment, write_json  # noqa: E402

import mocapdb  # noqa: E402
from mocapdb.pipeline.executors import Executor, ExecutorSpec  # noqa: E402
from mocapdb.pipeline.ingest import ingest  # noqa: E402
from mocapdb.pipeline.label_sets import import_labels  # noqa: E402
from mocapdb.pipeline.segment import segment_clips, train_ranges  # noqa: E402
from mocapdb.pipeline.train import train_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "executors.json"))
    args = ap.parse_args()
    data = Path(args.data)
    specs = {
        "serial": ExecutorSpec("serial"),
        f"processes ({args.workers})": ExecutorSpec("processes", workers=args.workers),
        f"dask LocalCluster ({args.workers})": ExecutorSpec("dask", workers=args.workers),
    }
    rows, reference = [], None
    with tempfile.TemporaryDirectory() as tmp:
        con = mocapdb.connect(Path(tmp) / "cmu.duckdb")
        ingest(con, [data / "cmu"])
        import_labels(con, data / "cmu" / "labels.csv", label_column="category", source="cmu")
        train_model(con, "m", labels_source="cmu")
        train_ranges(con, "m")
        long = [
            r[0]
            for r in con.execute(
                "SELECT clip_id FROM clips WHERE n_frames / fps > 10 ORDER BY 1"
            ).fetchall()
        ]
        frames = con.execute(
            "SELECT sum(n_frames) FROM clips WHERE clip_id IN (SELECT unnest(?))", [long]
        ).fetchall()[0][0]
        for name, spec in specs.items():
            times = []
            for _ in range(args.reps):
                t = time.perf_counter()
                with Executor(spec) as ex:  # start-up counted: it is paid per run
                    segment_clips(con, "m", long, executor=ex)
                times.append(time.perf_counter() - t)
            got = con.execute(
                "SELECT clip_id, first_frame, last_frame, label, score FROM segments "
                "ORDER BY clip_id, first_frame"
            ).fetchall()
            reference = reference or got
            med = float(np.median(times))
            rows.append(
                {
                    "executor": name,
                    "seconds": med,
                    "frames_per_s": frames / med,
                    "same_rows": got == reference,
                }
            )
            print(f"{name}: {med:.1f} s", file=sys.stderr, flush=True)
        con.close()
    base = rows[0]["seconds"]
    print(
        f"\nSegmenting {len(long)} CMU clips over 10 s ({frames:,} frames), median of {args.reps}"
    )
    print(f"{'executor':28s} {'s':>7s} {'frames/s':>9s} {'speed-up':>9s} same rows")
    for r in rows:
        r["speedup"] = base / r["seconds"]
        print(
            f"{r['executor']:28s} {r['seconds']:7.1f} {r['frames_per_s']:9,.0f} "
            f"{r['speedup']:8.2f}x {r['same_rows']}"
        )
    write_json(args.out, {"environment": environment(), "rows": rows})


if __name__ == "__main__":
    main()
