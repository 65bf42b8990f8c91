"""Ingest, encode, label and segment through the executor seam: serial, local processes and a
Dask LocalCluster side by side in one run, the executors interleaved in every repetition (the
machine is shared: each repetition sees the same load for all three), rows checked equal.

- ingest: every AMC and BVH file of the shared corpus into a fresh database;
- encode: every AMC clip with the job's string codebook (``m:strings``, depth 13);
- label: every AMC clip with a model trained on the CMU labels;
- segment: the CMU clips over 10 s with that model and its range classifier.

    python bench/seam.py [--workers 2] [--reps 3] [--steps ingest,encode,label,segment]

Executor start-up (spawning workers, a LocalCluster) is timed apart, once per repetition;
each step's time includes the driver's commits. Prints a table, writes bench/results/seam.json.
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
import psutil  # noqa: E402 (a dependency of dask.distributed)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import environment, write_json  # noqa: E402

import mocapdb  # noqa: E402
from mocapdb.pipeline.codebooks import FitParams, fit_codebooks  # noqa: E402
from mocapdb.pipeline.encode import encode_clips  # noqa: E402
from mocapdb.pipeline.executors import Executor, ExecutorSpec  # noqa: E402
from mocapdb.pipeline.ingest import ingest  # noqa: E402
from mocapdb.pipeline.ingest_tasks import fps_of_frame_time  # noqa: E402
from mocapdb.pipeline.job import STRING_DEPTH, STRING_REPRESENTATION  # noqa: E402
from mocapdb.pipeline.label import label_clips  # noqa: E402
from mocapdb.pipeline.label_sets import import_labels  # noqa: E402
from mocapdb.pipeline.segment import segment_clips, train_ranges  # noqa: E402
from mocapdb.pipeline.train import train_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STEPS = ("ingest", "encode", "label", "segment")


def prepare(folder: Path, data: Path, steps) -> tuple[object, dict]:
    """The reference database (ingested serially) with model 'm', its string codebook and
    range classifier; the clip lists of each step."""
    con = mocapdb.connect(folder / "ref.duckdb")
    assert ingest(con, sources(data)).ok
    import_labels(con, data / "cmu" / "labels.csv", label_column="category", source="cmu")
    train_model(con, "m", labels_source="cmu")
    q = "SELECT clip_id FROM clips WHERE format = 'amc' ORDER BY 1"
    amc = [r[0] for r in con.execute(q).fetchall()]
    training = con.execute("SELECT training_clips FROM models WHERE model = 'm'").fetchone()[0]
    if "encode" in steps:
        params = FitParams(STRING_REPRESENTATION, ("full",), STRING_DEPTH, subsample=4)
        fit_codebooks(con, "m:strings", params, clip_ids=list(training))
    if "segment" in steps:
        train_ranges(con, "m")
    long = [
        r[0]
        for r in con.execute(
            "SELECT clip_id FROM clips WHERE corpus LIKE 'cmu%' AND format = 'amc' "
            "AND n_frames / fps > 10 ORDER BY 1"
        ).fetchall()
    ]
    return con, {"ingest": None, "encode": amc, "label": amc, "segment": long}


def sources(data: Path) -> list[Path]:
    return [data / "hdm05", data / "cmu", data / "bvh"]


def frames_of(con, clips) -> int:
    if clips is None:
        return con.execute("SELECT sum(n_frames) FROM clips").fetchone()[0]
    q = "SELECT sum(n_frames) FROM clips WHERE clip_id IN (SELECT unnest(?))"
    return con.execute(q, [clips]).fetchone()[0]


def run_step(step, ex, ref, clips, data, folder):
    """(seconds, rows to compare) of one step on one executor."""
    t = time.perf_counter()
    if step == "ingest":
        con = mocapdb.connect(folder / "ingest.duckdb")
        report = ingest(con, sources(data), executor=ex)
        seconds = time.perf_counter() - t
        assert report.ok, report.failed[:3]
        rows = con.execute(
            "SELECT clip_id, subject, sha256, n_frames, n_dofs, frames_file FROM clips ORDER BY 1"
        ).fetchall()
        q = "SELECT list(bone_order ORDER BY subject) FROM skeletons"
        rows.append(con.execute(q).fetchall())
        con.close()
        return seconds, rows
    if step == "encode":
        encode_clips(ref, "m:strings", clips, histogram_levels=[1], executor=ex)
        seconds = time.perf_counter() - t
        rows = ref.execute(
            "SELECT clip_id, level, hash(symbols), hash(run_starts), hash(run_lengths) "
            "FROM motion_strings WHERE codebook_id = 'm:strings' ORDER BY 1, 2"
        ).fetchall()
        rows.append(ref.execute("SELECT sum(hash(code)), count(*) FROM frame_codes").fetchall())
        return seconds, rows
    if step == "label":
        label_clips(ref, "m", clips, executor=ex)
        seconds = time.perf_counter() - t
        rows = ref.execute(
            "SELECT clip_id, label, best_label, confidence, novelty FROM predictions "
            "WHERE model = 'm' ORDER BY 1"
        ).fetchall()
        return seconds, rows
    segment_clips(ref, "m", clips, executor=ex)
    seconds = time.perf_counter() - t
    rows = ref.execute(
        "SELECT clip_id, first_frame, last_frame, label, score FROM segments "
        "WHERE model = 'm' ORDER BY clip_id, first_frame"
    ).fetchall()
    return seconds, rows


def cpu_seconds() -> tuple[float, float]:
    """(this process's CPU seconds, those of its live descendants: pool or cluster workers)."""
    me = psutil.Process()
    workers = 0.0
    for child in me.children(recursive=True):
        try:
            t = child.cpu_times()
            workers += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    t = me.cpu_times()
    return t.user + t.system, workers


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--steps", default=",".join(STEPS))
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "seam.json"))
    args = ap.parse_args()
    data = Path(args.data)
    steps = [s for s in args.steps.split(",") if s]
    specs = {
        "serial": ExecutorSpec("serial"),
        f"processes ({args.workers})": ExecutorSpec("processes", workers=args.workers),
        f"dask LocalCluster ({args.workers})": ExecutorSpec("dask", workers=args.workers),
    }
    times = {(s, n): [] for s in [*steps, "start-up"] for n in specs}
    same = {(s, n): True for s in steps for n in specs}
    cpu = {(s, n): [] for s in steps for n in specs}
    reference = {}
    with tempfile.TemporaryDirectory(prefix="seam-bench-") as tmp:
        tmp = Path(tmp)
        t = time.perf_counter()
        ref, clips = prepare(tmp, data, steps)
        print(f"prepared in {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
        frames = {s: frames_of(ref, clips[s]) for s in steps if s != "ingest"}
        for rep in range(args.reps):
            for name, spec in specs.items():
                t = time.perf_counter()
                with Executor(spec) as ex:
                    # Start the workers (and import the ingest task's modules in them).
                    list(ex.map(fps_of_frame_time, [0.01] * 4 * args.workers))
                    times["start-up", name].append(time.perf_counter() - t)
                    for step in steps:
                        folder = tmp / f"{rep}-{name.split()[0]}"
                        folder.mkdir(exist_ok=True)
                        c0 = cpu_seconds()
                        seconds, rows = run_step(step, ex, ref, clips[step], data, folder)
                        c1 = cpu_seconds()
                        times[step, name].append(seconds)
                        cpu[step, name].append((c1[0] - c0[0], c1[1] - c0[1]))
                        reference.setdefault(step, rows)
                        same[step, name] &= rows == reference[step]
                        print(f"rep {rep} {name} {step}: {seconds:.1f} s", file=sys.stderr)
        if "ingest" in steps:
            frames["ingest"] = frames_of(ref, None)
        ref.close()
    rows = []
    for step in [*steps, "start-up"]:
        base = float(np.median(times[step, "serial"]))
        for name in specs:
            med = float(np.median(times[step, name]))
            used = cpu.get((step, name)) or [(0.0, 0.0)]
            driver = float(np.median([u[0] for u in used]))
            workers = float(np.median([u[1] for u in used]))
            rows.append(
                {
                    "step": step,
                    "executor": name,
                    "seconds": med,
                    "all_seconds": times[step, name],
                    "frames": frames.get(step),
                    "speedup": base / med if med else None,
                    "same_rows": same.get((step, name)),
                    # CPU seconds, load-independent: the driver's is the serial share
                    # (planning, commits); the workers' the parallel one.
                    "driver_cpu_s": driver,
                    "workers_cpu_s": workers,
                }
            )
    print(f"\nMedian of {args.reps} repetitions, executors interleaved; {os.cpu_count()} cores")
    print(f"load average at the end: {os.getloadavg()}")
    print(
        f"{'step':9s} {'executor':26s} {'s':>7s} {'frames/s':>10s} {'speed-up':>9s} "
        f"{'driver cpu':>10s} {'worker cpu':>10s} same rows"
    )
    for r in rows:
        fps = f"{r['frames'] / r['seconds']:10,.0f}" if r["frames"] else " " * 10
        same_rows = "" if r["same_rows"] is None else str(r["same_rows"])
        print(
            f"{r['step']:9s} {r['executor']:26s} {r['seconds']:7.2f} {fps} "
            f"{r['speedup']:8.2f}x {r['driver_cpu_s']:10.2f} {r['workers_cpu_s']:10.2f} {same_rows}"
        )
    write_json(args.out, {"environment": environment(), "rows": rows})


if __name__ == "__main__":
    main()
