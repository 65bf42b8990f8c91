"""Segmentation speed: this tree's segmenter against a base commit's, side by side in one run
on the same clips (the 32 CMU clips over 10 s that ``mocapdb run`` segments), one core each.

The model and its range classifier are trained as the job trains them (HDM05 labels, the
default method). Each implementation runs ``segment_task`` over every clip in its own
subprocess (``OMP_NUM_THREADS=1``), the base one from a ``git worktree`` of ``--base``;
repetitions alternate base and new, so both see the same machine load. Reported: the median
seconds over repetitions, frames/s, the ratio, and on every clip the share of frames whose
label (and best class) is the same as the base's.

    python bench/segment_speed.py [--base HEAD] [--reps 3] [--db FILE] [--clips N]

Prints a table, writes bench/results/segment_speed.json.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

# How setuptools maps the import packages to the repository's folders (pyproject.toml).
PACKAGE_DIRS = {"models": "models", "kernels": "kernels", "ingest": "ingest", "udfs": "udfs",
                "sql": "sql"}  # fmt: skip


def _worker(args) -> None:
    """In a subprocess: time segment_task on every task, ``--reps`` times in a row is not
    done here (the driver alternates implementations); one warm-up clip loads the models."""
    from mocapdb.pipeline.segment import segment_task

    tasks = pickle.loads(Path(args.tasks).read_bytes())
    segment_task(tasks[0])  # artefacts are loaded once per worker, as in the job
    out = {}
    for t in tasks:
        t0, c0 = time.perf_counter(), time.process_time()
        segs = segment_task(t)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out[t.clip_id] = (wall, [tuple(vars(s).values()) for s in segs], cpu)
    # Peak resident memory of the worker (KiB on Linux), the models and every clip included.
    out["_peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    Path(args.out).write_bytes(pickle.dumps(out))


def _package_of(tree: Path, folder: Path) -> Path:
    """A folder with a ``mocapdb`` package built of symlinks into ``tree`` (a checkout), so
    that a subprocess with it first on PYTHONPATH imports that checkout's code."""
    pkg = folder / "mocapdb"
    pkg.mkdir(parents=True)
    for entry in (tree / "mocapdb").iterdir():
        (pkg / entry.name).symlink_to(entry)
    for name, src in PACKAGE_DIRS.items():
        (pkg / name).symlink_to(tree / src)
    return folder


def _build_db(db: Path, data: Path) -> None:
    import mocapdb
    from mocapdb.pipeline.ingest import ingest
    from mocapdb.pipeline.label_sets import import_labels
    from mocapdb.pipeline.segment import train_ranges
    from mocapdb.pipeline.train import train_model

    con = mocapdb.connect(db)
    ingest(con, [data])
    import_labels(con, data / "hdm05" / "labels.csv", source="hdm05")
    train_model(con, "hdm05", labels_source="hdm05")
    train_ranges(con, "hdm05")
    con.close()


def _tasks(db: Path, model: str = "hdm05", min_s: float = 10.0):
    """The job's segmentation tasks: long clips of the skeletons the model was trained on."""
    import mocapdb
    from mocapdb.pipeline.frames import Layouts, clip_subjects
    from mocapdb.pipeline.segment import SegmentTask, ranges_model
    from mocapdb.pipeline.train import model_row

    corpus = mocapdb.connect(db)
    q = corpus.q
    layout = dict(q.job.clip_layouts())
    trained = {layout[c] for c in q.job.training_clips(model=model) if c in layout}
    clips = [
        c
        for c in q.models.unsegmented_long_clips(model=model, min_s=min_s)
        if layout.get(c) in trained
    ]
    row, ranges = model_row(corpus, model), model_row(corpus, ranges_model(model))
    subjects = clip_subjects(corpus, clips)
    info = {r[0]: r for r in q.corpus.clip_files(clip_ids=clips)}
    layouts = Layouts(corpus)
    tasks = [
        SegmentTask(
            c,
            str(corpus.frames_dir / info[c][1]),
            layouts[subjects[c]],
            float(info[c][2]),
            row["method"],
            str(corpus.models_dir),
            (row["artifact_file"], row["artifact_sha256"]),
            (ranges["artifact_file"], ranges["artifact_sha256"]),
        )
        for c in clips
    ]
    corpus.close()
    return tasks


def _labels(segs, field: int) -> np.ndarray:
    n = segs[-1][1]
    out = np.empty(n, dtype=object)
    for s in segs:
        out[s[0] - 1 : s[1]] = s[field]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument(
        "--base", help="The commit to compare with (default: where this branch left main)."
    )
    ap.add_argument(
        "--new", help="A commit to time as the new segmenter (default: this working tree)."
    )
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--db", help="A database built by an earlier run (kept); default: a new one.")
    ap.add_argument("--clips", type=int, default=0, help="Only the first N clips (0: all).")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "segment_speed.json"))
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--tasks", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return _worker(args)

    from common import environment

    tmp = Path(tempfile.mkdtemp(prefix="seg-speed-"))
    db = Path(args.db) if args.db else tmp / "job.duckdb"
    if not db.exists():
        t = time.perf_counter()
        _build_db(db, Path(args.data))
        print(f"database built in {time.perf_counter() - t:.0f} s", file=sys.stderr)
    tasks = _tasks(db)
    if args.clips:
        tasks = tasks[: args.clips]
    import pyarrow.parquet as pq

    frames = {t.clip_id: pq.read_metadata(t.frames_path).num_rows for t in tasks}
    total = sum(frames.values())
    (tmp / "tasks.pkl").write_bytes(pickle.dumps(tasks))
    base = tmp / "base"
    if args.base is None:
        args.base = subprocess.run(
            ["git", "-C", str(ROOT), "merge-base", "HEAD", "main"], capture_output=True, text=True
        ).stdout.strip()
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.base],
        check=True,
        capture_output=True,
    )
    commit = subprocess.run(
        ["git", "-C", str(base), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    trees = [base]
    impls = {"base": _package_of(base, tmp / "base-pkg"), "new": None}
    if args.new:
        trees.append(tmp / "new")
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(trees[1]), args.new],
            check=True,
            capture_output=True,
        )
        impls["new"] = _package_of(trees[1], tmp / "new-pkg")
    runs = {name: [] for name in impls}
    rss = {name: [] for name in impls}
    try:
        for rep in range(args.reps):
            for name, path in impls.items():
                env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
                if path is not None:
                    env["PYTHONPATH"] = os.pathsep.join([str(path), env.get("PYTHONPATH", "")])
                out = tmp / f"{name}-{rep}.pkl"
                cmd = [sys.executable, __file__, "--worker", "--tasks", str(tmp / "tasks.pkl")]
                subprocess.run([*cmd, "--out", str(out)], env=env, check=True)
                runs[name].append(pickle.loads(out.read_bytes()))
                rss[name].append(runs[name][-1].pop("_peak_rss_mib"))
                secs = sum(v[0] for v in runs[name][-1].values())
                print(f"rep {rep} {name}: {secs:.1f} s", file=sys.stderr, flush=True)
    finally:
        for tree in trees:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)])

    cpu = {
        n: float(np.median([sum(v[2] for v in r.values()) for r in rs])) for n, rs in runs.items()
    }

    def median_total(field):
        return {
            n: float(np.median([sum(v[field] for v in r.values()) for r in rs]))
            for n, rs in runs.items()
        }

    seconds, cpu = median_total(0), median_total(2)
    same_label, same_best, clips = [], [], []
    for t in tasks:
        old, new = runs["base"][0][t.clip_id][1], runs["new"][0][t.clip_id][1]
        a, b = _labels(old, 2), _labels(new, 2)
        ab, bb = _labels(old, 4), _labels(new, 4)
        same_label.append(float(np.sum(a == b)))
        same_best.append(float(np.sum(ab == bb)))
        clips.append({
            "clip": t.clip_id, "frames": frames[t.clip_id],
            "base_s": float(np.median([r[t.clip_id][0] for r in runs["base"]])),
            "new_s": float(np.median([r[t.clip_id][0] for r in runs["new"]])),
            "base_cpu_s": float(np.median([r[t.clip_id][2] for r in runs["base"]])),
            "new_cpu_s": float(np.median([r[t.clip_id][2] for r in runs["new"]])),
            "same_label": same_label[-1] / frames[t.clip_id],
            "base_segments": len(old), "new_segments": len(new),
        })  # fmt: skip
    report = {
        "environment": environment(),
        "base_commit": commit,
        "reps": args.reps,
        "clips": len(tasks),
        "frames": total,
        "seconds": seconds,
        "frames_per_s": {n: total / s for n, s in seconds.items()},
        "speedup": seconds["base"] / seconds["new"],
        # CPU time of the worker process: what a core spends, less sensitive to other load.
        "cpu_seconds": cpu,
        "cpu_frames_per_s": {n: total / s for n, s in cpu.items()},
        "cpu_speedup": cpu["base"] / cpu["new"],
        "all_seconds": {n: [sum(v[0] for v in r.values()) for r in rs] for n, rs in runs.items()},
        "peak_rss_mib": {n: max(v) for n, v in rss.items()},
        "same_label_frames": sum(same_label) / total,
        "same_best_label_frames": sum(same_best) / total,
        "per_clip": clips,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"\nsegment_task on {len(tasks)} long clips ({total:,} frames), one core, median of "
          f"{args.reps}; base {commit[:10]}")  # fmt: skip
    print(
        f"{'segmenter':10s} {'wall s':>7s} {'frames/s':>9s} {'speed-up':>9s} "
        f"{'CPU s':>7s} {'frames/s':>9s} {'speed-up':>9s}"
    )
    for n in impls:
        print(
            f"{n:10s} {seconds[n]:7.1f} {total / seconds[n]:9,.0f} "
            f"{seconds['base'] / seconds[n]:8.2f}x {cpu[n]:7.1f} {total / cpu[n]:9,.0f} "
            f"{cpu['base'] / cpu[n]:8.2f}x"
        )
    print("peak RSS of a worker: " + ", ".join(f"{n} {max(v):.0f} MiB" for n, v in rss.items()))
    print(
        f"frames with the same label as base: {report['same_label_frames']:.2%} "
        f"(same best class: {report['same_best_label_frames']:.2%}); worst clip "
        f"{min(c['same_label'] for c in clips):.2%}"
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
